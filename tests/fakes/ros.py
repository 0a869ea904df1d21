"""A real roscore on 127.0.0.1 (a free port) and the fake PSM node (`fakes.psm_node`), as
subprocesses, for the ROS 1 tests.

    ros = RosCore(tmp_dir)                      # roscore up, ros.env points at it
    ros.start_node("--phantom", "2tumors")      # the fake PSM, READY
    ...
    ros.close()
"""
from __future__ import annotations

import os
import socket
import subprocess
import sys
import time
import xmlrpc.client
from pathlib import Path

ROOT = Path(__file__).resolve().parents[2]


def ensure_ros() -> None:
    """Return when rospy and roscore are there; else run scripts/install-ros.sh if CI or
    PALPATE_INSTALL_SYSTEM=1 is set (pytest.fail if that fails), or pytest.skip."""
    import pytest

    from hw_interfaces.errors import SetupError
    from hw_interfaces.transports.dvrk_ros import import_rospy

    def available() -> bool:
        try:
            import_rospy()
        except SetupError:
            return False
        return subprocess.run(["which", "roscore"], capture_output=True).returncode == 0

    if available():
        return
    if not (os.environ.get("CI") or os.environ.get("PALPATE_INSTALL_SYSTEM") == "1"):
        pytest.skip("ROS 1 (rospy, roscore) not installed: run scripts/install-ros.sh, or set "
                    "PALPATE_INSTALL_SYSTEM=1 (CI does) to let the tests install it")
    r = subprocess.run(["bash", str(ROOT / "scripts" / "install-ros.sh")], capture_output=True, text=True)
    if r.returncode != 0 or not available():
        pytest.fail(f"scripts/install-ros.sh failed:\n{r.stdout}\n{r.stderr}")


def free_port() -> int:
    s = socket.socket()
    s.bind(("127.0.0.1", 0))
    port = s.getsockname()[1]
    s.close()
    return port


class RosCore:
    """roscore + (optionally) the fake PSM node, `env` pointing at them."""

    def __init__(self, tmp: Path, timeout: float = 20.0) -> None:
        self.port = free_port()
        self.uri = f"http://127.0.0.1:{self.port}"
        self.env = dict(os.environ, ROS_MASTER_URI=self.uri,
                        ROS_IP="127.0.0.1", ROS_HOME=str(tmp), ROS_LOG_DIR=str(tmp),
                        PYTHONPATH=os.pathsep.join([str(ROOT), str(ROOT / "tests")]),
                        OPENBLAS_NUM_THREADS="1")
        self.core = subprocess.Popen(["roscore", "-p", str(self.port)], env=self.env,
                                     stdout=subprocess.DEVNULL, stderr=subprocess.DEVNULL)
        self.node = None
        self.node_args: tuple[str, ...] = ()
        master = xmlrpc.client.ServerProxy(self.uri)
        t_end = time.monotonic() + timeout
        while True:
            try:
                master.getPid("/test")
                break
            except OSError:
                if time.monotonic() > t_end:
                    self.close()
                    raise RuntimeError(f"roscore did not come up within {timeout:.0f} s")
                time.sleep(0.1)

    def start_node(self, *args: str, duration: float = 120.0) -> None:
        """Start the fake PSM node (`fakes.psm_node` with `args`; the last args again when
        none are given) and wait for its READY."""
        self.node_args = args or self.node_args
        self.node = subprocess.Popen(
            [sys.executable, "-m", "fakes.psm_node", "--duration", str(duration), *self.node_args],
            env=self.env, cwd=str(ROOT), stdout=subprocess.PIPE, text=True)
        if not self.node.stdout.readline().startswith("READY"):
            raise RuntimeError("fake PSM node did not start")

    def kill_node(self) -> None:
        if self.node is not None and self.node.poll() is None:
            self.node.kill()
            self.node.wait(timeout=5)

    def close(self) -> None:
        self.kill_node()
        self.core.terminate()
        try:
            self.core.wait(timeout=5)
        except subprocess.TimeoutExpired:
            self.core.kill()
