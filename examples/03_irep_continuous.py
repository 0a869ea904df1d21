"""03: the closed loop on the simulated irep: IREP continuum arm, 2 N cap; the phantom is mapped onto its 2 x 2 cm patch (scale 4.2).

AAS, continuous palpation (CE-optimised Dubins paths lifted to joint space by the IK,
executed through the simulated adapter with its safety layer), bundled phantom.
Writes runs/<id>/ (report.html, scene.html, log.mcap, ...).

    python examples/03_irep_continuous.py [budget]
"""
import sys
from pathlib import Path

sys.path.insert(0, str(Path(__file__).resolve().parents[1]))

from palpation.app.session import run_session  # noqa: E402

budget = int(sys.argv[1]) if len(sys.argv) > 1 else 20
res = run_session(robot="irep", algorithm="aas", mode="continuous", budget=budget, seed=0,
                  out="runs", progress=True)

s = res.summary
print(f"irep: recall {s['recall']:.2f}, precision {s['precision']:.2f} after {s['measurements']} measurements")
print(f"  max force {s['max_force_N']:.2f} N (cap {s['force_cap_N']:.0f} N), depth {s['depth_m'] * 1e3:.2f} mm, "
      f"chart scale {s['chart_scale']:.2f}")
print(f"  joint-limit violations {s['joint_limit_violations']}, collision violations {s['collision_violations']}, "
      f"safety events {s['n_safety_events']}")
print(f"  {s['duration_s']:.0f} s of robot time; report: {res.run_dir / 'report.html'}")
