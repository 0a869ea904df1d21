"""Helpers of the ROS 2 transport tests (a module of its own, imported by a unique name).

`loopback_env()`: for the duration of a `with`, this process and its children talk DDS
on the loopback interface only (CYCLONEDDS_URI = `ros2_node.loopback_config()`) on a
domain id of this test worker's own: a slot of `SLOT` domains per worker (pytest-xdist's
workers of one run take consecutive slots, so none meets another's nodes; the slots
start from the run's process id, so two test runs on one machine rarely meet).
`tolerant_safety(platform)`: the platform's safety config with the test windows of
wirekit (stale data 2000 periods, watchdog 500) from the moment the adapter opens (a
fake node on a loaded 2-core machine can stall for tens of ms while the adapter
connects). `NodeProcess`: a fake node (`python -m fakes.<module>`) on that
domain as a child process: started, SIGSTOPped, resumed, killed, restarted.
"""
from __future__ import annotations

import os
import subprocess
import sys
from contextlib import contextmanager
from dataclasses import dataclass
from typing import Iterator

from wirekit import ROOT, STALE_PERIODS, WATCHDOG_PERIODS, PeerProcess
from hw_interfaces import PLATFORMS, SafetyConfig
from hw_interfaces.base import default_workspace
from hw_interfaces.transports.ros2_node import loopback_config
from robots import Scene, load_robot

TEST_DOMAINS = (120, 230)  # test domain ids are drawn from [120, 230): Cyclone allows <= 232
SLOT = 8                   # domains per test worker: its own and other(1) ... other(7)


@dataclass(frozen=True)
class DdsEnv:
    domain_id: int
    env: dict

    def other(self, k: int) -> "DdsEnv":
        """The same environment on another domain (k = 1, 2, ...): a second fake node
        that must not meet the first."""
        if not 0 < k < SLOT:
            raise ValueError(f"other({k}): a worker's slot has {SLOT} domains, k must be in 1..{SLOT - 1}")
        first = self.domain_id - (self.domain_id - TEST_DOMAINS[0]) % SLOT
        domain = first + (self.domain_id - first + k) % SLOT
        return DdsEnv(domain, dict(self.env, ROS_DOMAIN_ID=str(domain)))


def worker_domain() -> int:
    """The first domain id of this test worker's slot."""
    lo, hi = TEST_DOMAINS
    worker = os.environ.get("PYTEST_XDIST_WORKER")            # "gw0", "gw1", ... under xdist
    run = os.getppid() if worker else os.getpid()             # an xdist worker's parent is the run
    index = int(worker[2:]) if worker else 0
    return lo + SLOT * ((run + index) % ((hi - lo) // SLOT))


@contextmanager
def loopback_env() -> Iterator[DdsEnv]:
    domain = worker_domain()
    old = os.environ.get("CYCLONEDDS_URI")
    os.environ["CYCLONEDDS_URI"] = loopback_config()
    env = dict(os.environ, ROS_DOMAIN_ID=str(domain), OPENBLAS_NUM_THREADS="1",
               PYTHONPATH=os.pathsep.join([str(ROOT), str(ROOT / "tests")]))
    try:
        yield DdsEnv(domain, env)
    finally:
        if old is None:
            os.environ.pop("CYCLONEDDS_URI", None)
        else:
            os.environ["CYCLONEDDS_URI"] = old


def tolerant_safety(platform: str) -> SafetyConfig:
    spec = PLATFORMS[platform].spec
    robot = load_robot(platform)
    return SafetyConfig(force_cap=robot.force_cap,
                        workspace=default_workspace(robot, Scene.default(robot),
                                                    spec.workspace_margin),
                        watchdog_periods=WATCHDOG_PERIODS, stale_periods=STALE_PERIODS)


class NodeProcess(PeerProcess):
    """`python -m <module> --domain D <args>` as a child process; waits for its READY."""

    def __init__(self, dds: DdsEnv, module: str, *args: str, duration: float = 120.0) -> None:
        self.cmd = [sys.executable, "-m", module, "--domain", str(dds.domain_id),
                    "--duration", str(duration), *args]
        self.env = dds.env
        self.proc = None
        self.start()

    def start(self) -> None:
        self.proc = subprocess.Popen(self.cmd, env=self.env, cwd=str(ROOT),
                                     stdout=subprocess.PIPE, text=True)
        line = self.proc.stdout.readline()
        if not line.startswith("READY"):
            self.kill()
            raise RuntimeError(f"{self.cmd[2]} did not start: {line!r}")

