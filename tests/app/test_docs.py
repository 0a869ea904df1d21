"""The README's Python blocks and the example scripts run as written, on this checkout
only (no file outside the repository), from a scratch working directory."""
import re
import subprocess
import sys
from pathlib import Path

import pytest

ROOT = Path(__file__).resolve().parents[2]
EXAMPLES = sorted((ROOT / "examples").glob("[0-9][0-9]_*.py"))


def _blocks() -> list[str]:
    return re.findall(r"```python\n(.*?)```", (ROOT / "README.md").read_text(), re.S)


def test_readme_has_python_blocks():
    assert _blocks() and all("import" in b for b in _blocks())


@pytest.mark.parametrize("i", range(len(_blocks())))
def test_readme_python_block_runs_as_written(i, tmp_path, monkeypatch):
    monkeypatch.chdir(tmp_path)
    ns: dict = {"__name__": "__readme__"}
    exec(compile(_blocks()[i], f"README.md block {i}", "exec"), ns)
    if "out" in ns:                          # the session block wrote its run directory here
        assert Path(ns["out"].run_dir).resolve().is_relative_to(tmp_path.resolve())


@pytest.mark.parametrize("script", EXAMPLES, ids=lambda p: p.name)
def test_example_runs(script, tmp_path):
    args = [] if script.name.startswith("00") else ["3"]        # a short budget per robot
    out = subprocess.run([sys.executable, str(script), *args], cwd=tmp_path, capture_output=True,
                         text=True, timeout=300)
    assert out.returncode == 0, out.stderr[-2000:]
    assert "recall" in out.stdout
    assert "sys.path" not in script.read_text()          # examples use the installed package
