"""The Python API example of DESIGN.md, run as written (the names it leaves undefined,
`path`, `q`, `path_uv`, `q_goal`, are given values first)."""
import re
from pathlib import Path

import numpy as np

DESIGN = Path("/work/shared/DESIGN.md")
LOCAL = Path(__file__).resolve().parents[2] / "docs" / "api_example.py"


def _example() -> str:
    if DESIGN.is_file():
        text = DESIGN.read_text()
        block = re.search(r"## Public API.*?```python\n(.*?)```", text, re.S).group(1)
        return block
    return LOCAL.read_text()


def test_design_api_example_runs(tmp_path):
    import palpation as pp
    from robots import load_robot
    code = _example()
    assert "run_search" in code and "lift_path" in code and "connect" in code
    src = pp.Phantom.load("2tumors")
    path = tmp_path / "map.csv"
    xs, ys = np.meshgrid(src.grid.x * 1e3, src.grid.y * 1e3)
    rows = np.column_stack([xs.ravel(), ys.ravel(), src.values.ravel()])
    path.write_text("x_mm,y_mm,stiffness\n" + "\n".join(f"{a:.6f},{b:.6f},{c:.6f}" for a, b, c in rows))
    psm = load_robot("dvrk_psm")
    ns = {"path": path, "q": load_robot("ur5").q_home, "path_uv": np.array([[0.03, 0.04], [0.05, 0.04]]),
          "q_goal": psm.q_home + np.r_[0.02, np.zeros(psm.nq - 1)]}
    exec(compile(code, "DESIGN.md", "exec"), ns)
    res, traj, robot = ns["res"], ns["traj"], ns["robot"]
    assert res.recall.shape == (30,) and res.points.shape == (30, 2)
    assert np.all(np.diff(traj.t) > 0) and traj.q.shape[1] == robot.nq
    assert np.all((traj.q >= robot.q_min - 1e-9) & (traj.q <= robot.q_max + 1e-9))
    assert ns["pose"].shape == (4, 4) and ns["wrench"].shape == (6,)
