"""The robot benchmarks run in --quick mode and end with one JSON line."""
import json
import subprocess
import sys
from pathlib import Path

import pytest

ROOT = Path(__file__).resolve().parents[2]


@pytest.mark.parametrize("script", ["ik_step.py", "lift_path.py"])
def test_benchmark_quick(script):
    r = subprocess.run([sys.executable, str(ROOT / "benchmarks" / script), "--quick"],
                       capture_output=True, text=True, timeout=120, cwd=ROOT)
    assert r.returncode == 0, r.stderr
    last = json.loads(r.stdout.strip().splitlines()[-1])
    assert last["benchmark"] == script[:-3]
