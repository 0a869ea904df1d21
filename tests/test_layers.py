"""The layers of DESIGN.md are checked by import-linter (the contracts in pyproject.toml,
run by `make test`); here: the contracts hold, and a throw-away import that breaks a
layer, function-level included, makes `lint-imports` fail."""
import shutil
import subprocess
import sys
from pathlib import Path

import pytest

ROOT = Path(__file__).resolve().parents[1]
LINT = Path(sys.executable).parent / "lint-imports"


def _lint(root: Path) -> subprocess.CompletedProcess:
    return subprocess.run([str(LINT), "--config", str(root / "pyproject.toml"), "--no-cache"],
                          cwd=root, env={"PYTHONPATH": str(root), "PATH": "/usr/bin:/bin"},
                          capture_output=True, text=True, timeout=120)


@pytest.fixture()
def tree(tmp_path):
    for pkg in ("palpation", "robots", "hw_interfaces"):
        shutil.copytree(ROOT / pkg, tmp_path / pkg, ignore=shutil.ignore_patterns("__pycache__", "data"))
    shutil.copy(ROOT / "pyproject.toml", tmp_path)
    return tmp_path


def test_the_contracts_hold(tree):
    out = _lint(tree)
    assert out.returncode == 0, out.stdout + out.stderr
    assert "4 kept, 0 broken" in out.stdout


@pytest.mark.parametrize("module, line", [
    ("palpation/grid.py", "def _throwaway():\n    from robots import load_robot\n"),       # core -> robots
    ("palpation/loop.py", "import hw_interfaces\n"),                                        # core -> hardware
    ("palpation/search.py", "def _throwaway():\n    import palpation.app.session\n"),        # core -> app
    ("robots/ik.py", "def _throwaway():\n    from palpation.grid import Grid\n"),           # robots -> palpation
    ("robots/lift.py", "import hw_interfaces.errors\n"),                                     # robots -> hardware
    ("hw_interfaces/sim.py", "def _throwaway():\n    import palpation\n"),                 # hardware -> palpation
])
def test_breaking_a_layer_fails(tree, module, line):
    with open(tree / module, "a") as f:
        f.write("\n\n" + line)
    out = _lint(tree)
    assert out.returncode != 0 and "BROKEN" in out.stdout, out.stdout + out.stderr
