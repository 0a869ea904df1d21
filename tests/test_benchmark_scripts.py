"""Every benchmark script loads and answers --help: its imports (of the package and of its
sibling benchmark modules) resolve, so a renamed or moved name breaks here, not when a
long run is started."""
import subprocess
import sys
from pathlib import Path

import pytest

ROOT = Path(__file__).resolve().parents[1]
SCRIPTS = sorted(p.name for p in (ROOT / "benchmarks").glob("[a-z]*.py"))


def test_the_benchmarks_are_found():
    assert {"time_to_find.py", "discrete_defaults.py", "tune_defaults.py"} <= set(SCRIPTS)


@pytest.mark.parametrize("script", SCRIPTS)
def test_benchmark_script_answers_help(script):
    r = subprocess.run([sys.executable, str(ROOT / "benchmarks" / script), "--help"], capture_output=True,
                       text=True, timeout=120, cwd=ROOT / "benchmarks")
    assert r.returncode == 0, r.stderr
    assert "usage" in r.stdout.lower()
