"""The IREP UDP peer (hw_interfaces.transports.irep_server) touching a phantom placed as
`palpate run` places it, as a process of its own: the robot side of a loopback session.

    PYTHONPATH=<repo>:<repo>/tests python -m fakes.irep_peer --phantom 2tumors
        [--platform irep] [--organ-offset DX DY DZ] [--port 0] [--duration 120]

`irep_server` knows no phantom (hw_interfaces never imports palpation): this runs its
server loop with the simulated arm's organ surface and tissue replaced by the session's
(`fakes.world`). Prints `READY <port>` once it listens.
"""
from __future__ import annotations

import argparse
import os


def main(argv=None) -> None:
    ap = argparse.ArgumentParser()
    ap.add_argument("--platform", default="irep")
    ap.add_argument("--phantom", required=True)
    ap.add_argument("--organ-offset", type=float, nargs=3, default=(0.0, 0.0, 0.0))
    ap.add_argument("--port", type=int, default=0)
    ap.add_argument("--seed", type=int, default=0)
    ap.add_argument("--duration", type=float, default=120.0)
    a = ap.parse_args(argv)

    from hw_interfaces.transports.irep_server import IrepServer

    from fakes.world import session_world

    _, scene, tissue = session_world(a.platform, a.phantom, a.organ_offset)
    srv = IrepServer(a.platform, "127.0.0.1", a.port, seed=a.seed)
    srv.sim.surface, srv.sim.tissue = scene.surface, tissue    # the session's organ
    print(f"READY {srv.port}", flush=True)
    srv.run(a.duration)


if __name__ == "__main__":
    os.environ.setdefault("OPENBLAS_NUM_THREADS", "1")
    main()
