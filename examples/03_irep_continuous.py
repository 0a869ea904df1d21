"""03: the closed loop on the simulated irep: IREP continuum arm, 2 N cap; the phantom is mapped onto its 2 x 2 cm patch (scale 4.2).

AAS, continuous palpation (CE-optimised Dubins paths lifted to joint space by the IK,
executed through the simulated adapter with its safety layer), bundled phantom.
Writes runs/<id>/ (report.html, scene.html, log.mcap, ...).

    python examples/03_irep_continuous.py [budget]
"""
import sys

from palpation.app.session import run_session

budget = int(sys.argv[1]) if len(sys.argv) > 1 else 20
res = run_session(robot="irep", algorithm="aas", mode="continuous", budget=budget, seed=0,
                  out="runs", progress=True)
print(res.describe())
print(f"report: {res.run_dir / 'report.html'}")
