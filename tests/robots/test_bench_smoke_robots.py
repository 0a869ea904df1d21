"""The robot benchmarks run in --quick mode and end with one JSON line carrying a verdict
per target (value, comparison, bound) whose "pass" agrees with its own figures."""
import json
import operator
import subprocess
import sys
from pathlib import Path

import pytest

ROOT = Path(__file__).resolve().parents[2]
OPS = {"<=": operator.le, ">=": operator.ge, "<": operator.lt, ">": operator.gt}


@pytest.mark.parametrize("args", [["ik_step.py"], ["lift_path.py"], ["ik_success.py", "--poses", "20"]])
def test_benchmark_quick(args):
    r = subprocess.run([sys.executable, str(ROOT / "benchmarks" / args[0]), "--quick", *args[1:]],
                       capture_output=True, text=True, timeout=300, cwd=ROOT)
    assert r.returncode == 0, r.stderr
    last = json.loads(r.stdout.strip().splitlines()[-1])
    assert last["benchmark"] == args[0][:-3]
    assert last["verdicts"], "every robot benchmark has targets"
    for v in last["verdicts"]:
        assert v["pass"] is OPS[v["op"]](v["value"], v["bound"]), v
        assert ("met" if v["pass"] else "MISSED") in r.stdout
    assert last["pass"] is all(v["pass"] for v in last["verdicts"])
