"""dVRK over CRTK / ROS 1: a real roscore on 127.0.0.1 (a free port) and our fake PSM node
(tests/fakes/psm_node.py, the simulated PSM) as subprocesses.

ROS 1 comes from Debian's packages; when rospy is missing the session fixture runs
scripts/install-ros.sh if CI or PALPATE_INSTALL_SYSTEM=1 is set, and skips otherwise."""
from __future__ import annotations

import os
import socket
import subprocess
import sys
import time
import xmlrpc.client

import numpy as np
import pytest

import conformance as C
from wirekit import ROOT, tolerant
from hw_interfaces import (BackendTimeout, OperatingState, SetupError, StaleDataStop,
                           connect, dry_run)
from hwkit import quintic_trajectory


def _rospy_available() -> bool:
    from hw_interfaces.transports.dvrk_ros import import_rospy
    try:
        import_rospy()
        return True
    except SetupError:
        return False


@pytest.fixture(scope="session")
def ros_installed():
    if _rospy_available() and subprocess.run(["which", "roscore"],
                                             capture_output=True).returncode == 0:
        return
    if not (os.environ.get("CI") or os.environ.get("PALPATE_INSTALL_SYSTEM") == "1"):
        pytest.skip("ROS 1 (rospy, roscore) not installed: run scripts/install-ros.sh, or set "
                    "PALPATE_INSTALL_SYSTEM=1 (CI does) to let the tests install it")
    r = subprocess.run(["bash", str(ROOT / "scripts" / "install-ros.sh")], capture_output=True,
                       text=True)
    if r.returncode != 0 or not _rospy_available():
        pytest.fail(f"scripts/install-ros.sh failed:\n{r.stdout}\n{r.stderr}")


def _free_port() -> int:
    s = socket.socket()
    s.bind(("127.0.0.1", 0))
    port = s.getsockname()[1]
    s.close()
    return port


class Ros:
    """roscore + the fake PSM node, with the environment pointing at them."""

    def __init__(self, tmp) -> None:
        self.port = _free_port()
        self.env = dict(os.environ, ROS_MASTER_URI=f"http://127.0.0.1:{self.port}",
                        ROS_IP="127.0.0.1", ROS_HOME=str(tmp), ROS_LOG_DIR=str(tmp),
                        PYTHONPATH=os.pathsep.join([str(ROOT), str(ROOT / "tests")]),
                        OPENBLAS_NUM_THREADS="1")
        self.core = subprocess.Popen(["roscore", "-p", str(self.port)], env=self.env,
                                     stdout=subprocess.DEVNULL, stderr=subprocess.DEVNULL)
        master = xmlrpc.client.ServerProxy(self.env["ROS_MASTER_URI"])
        t_end = time.monotonic() + 20
        while True:
            try:
                master.getPid("/test")
                break
            except OSError:
                if time.monotonic() > t_end:
                    self.close()
                    raise RuntimeError("roscore did not come up within 20 s")
                time.sleep(0.1)
        self.node = None
        self.start_node()

    def start_node(self) -> None:
        self.node = subprocess.Popen(
            [sys.executable, "-m", "fakes.psm_node", "--duration", "60"],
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


@pytest.fixture(scope="module")
def ros(ros_installed, tmp_path_factory):
    r = Ros(tmp_path_factory.mktemp("ros"))
    old = {k: os.environ.get(k) for k in ("ROS_MASTER_URI", "ROS_IP")}
    os.environ["ROS_MASTER_URI"] = r.env["ROS_MASTER_URI"]
    os.environ["ROS_IP"] = "127.0.0.1"
    yield r
    r.close()
    for k, v in old.items():
        if v is None:
            os.environ.pop(k, None)
        else:
            os.environ[k] = v


def _arm(tmp_path, **kw):
    return tolerant(connect("dvrk_psm", backend="dvrk_ros", log=tmp_path / "log.mcap", **kw))


class Peer:
    def __init__(self, holder):
        self.holder = holder

    def enabled(self):
        return self.holder["arm"].safety._backend.state == "ENABLED"

    def __repr__(self):
        return repr(self.holder["arm"].safety._backend.state)


def test_conformance_states_over_ros(ros, tmp_path):
    holder = {}

    def make(**kw):
        holder["arm"] = _arm(tmp_path, **kw)
        return holder["arm"]

    p = Peer(holder)
    try:
        C.check_states(make, tmp_path / "log.mcap", p)
    except AssertionError:
        raise AssertionError(repr(p))


def test_dry_run_bad_commands_and_estop_over_ros(ros, tmp_path):
    with _arm(tmp_path) as arm:
        C.check_readings(arm, window=arm.safety.config.stale_periods * arm.period)
        r = arm.robot
        q0, _ = arm.measured_js()
        goal = q0 + 0.003 * (r.q_max - r.q_min)
        rep = dry_run(arm, quintic_trajectory(q0, goal, r, arm.period, 0.3, hold=0.05))
        assert rep.ok, rep.stop
        assert C.wait_until(lambda: np.max(np.abs(arm.measured_js()[0] - goal)) < 2e-4)
        assert arm.safety._backend.measured_cp_dvrk()[0].shape == (4, 4)
        C.check_bad_commands(arm)
        arm.enable()
        C.check_estop(arm, Peer({"arm": arm}))


def test_node_dies_then_comes_back(ros, tmp_path):
    with _arm(tmp_path) as arm:
        from dataclasses import replace
        arm.safety.config = replace(arm.safety.config, stale_periods=500)  # 0.5 s
        q0, _ = arm.measured_js()
        ros.kill_node()
        rep = dry_run(arm, quintic_trajectory(q0, q0, arm.robot, arm.period, 0.3, hold=2.0))
        assert isinstance(rep.stop, StaleDataStop)
        assert arm.operating_state is OperatingState.FAULT
        ros.start_node()  # rospy reconnects to the new publisher by itself
        be = arm.safety._backend
        assert C.wait_until(lambda: arm.clock.now() - be.read_state().t < 0.05, 10.0)
        arm.enable()
        arm.move_jp(arm.robot.q_home).wait()


def test_no_node_is_a_timeout(ros, tmp_path):
    with pytest.raises(BackendTimeout, match="measured_js"):
        connect("dvrk_psm", backend="dvrk_ros", arm_name="PSM9", connect_timeout=0.3)
