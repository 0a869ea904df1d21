"""dVRK over CRTK / ROS 1: a real roscore on 127.0.0.1 (a free port) and our fake PSM node
(tests/fakes/psm_node.py, the simulated PSM) as subprocesses.

ROS 1 comes from Debian's packages; when rospy is missing the session fixture runs
scripts/install-ros.sh if CI or PALPATE_INSTALL_SYSTEM=1 is set, and skips otherwise.
The dVRK's conventions are checked against independent statements of them: crtk_msgs's
type names and ROS's MD5 rule, the official modified-DH tables of the PSM and the Large
Needle Driver 400006 (sawIntuitiveResearchKit share/kinematic/PSM.json,
share/tool/LARGE_NEEDLE_DRIVER_400006.json) for measured_cp."""
from __future__ import annotations

import hashlib
import os
import time
import xmlrpc.client

import numpy as np
import pytest

import conformance as C
from fakes.ros import RosCore, ensure_ros
from wirekit import STALE_PERIODS, WATCHDOG_PERIODS
from hw_interfaces import (BackendTimeout, OperatingState, PsmArm, SafetyConfig, StaleDataStop, connect,
                           dry_run)
from hw_interfaces.base import default_workspace
from robots import Scene, load_robot
from hwkit import quintic_trajectory


@pytest.fixture(scope="session")
def ros_installed():
    ensure_ros()


@pytest.fixture(scope="module")
def ros(ros_installed, tmp_path_factory):
    r = RosCore(tmp_path_factory.mktemp("ros"))
    r.start_node(duration=900)   # the whole module, however loaded the machine (it also ends with us)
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
    """The PSM over ROS with wirekit's tolerant windows from the first tick on (set after
    connect(), a stall of the loaded machine while connecting would already be a stop)."""
    robot = load_robot("dvrk_psm")
    scene = Scene.default(robot)
    cfg = SafetyConfig(force_cap=robot.force_cap,
                       workspace=default_workspace(robot, scene, PsmArm.spec.workspace_margin),
                       stale_periods=STALE_PERIODS, watchdog_periods=WATCHDOG_PERIODS)
    return connect("dvrk_psm", backend="dvrk_ros", log=tmp_path / "log.mcap", robot=robot, scene=scene,
                   safety=cfg, **kw)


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
        assert C.wait_fresh(arm)
        arm.enable()
        arm.move_jp(arm.robot.q_home).wait()


def test_no_node_is_a_timeout(ros, tmp_path):
    with pytest.raises(BackendTimeout, match="measured_js"):
        connect("dvrk_psm", backend="dvrk_ros", arm_name="PSM9", connect_timeout=0.3)


# ---- the dVRK's own conventions (#16 item 2) ------------------------------------------------
#: (alpha, a, d, offset, prismatic) of PSM.json (yaw, pitch, insertion) and
#: LARGE_NEEDLE_DRIVER_400006.json (roll, wrist_pitch, wrist_yaw), modified DH, pi/2 exact
LND_MDH = ((np.pi / 2, 0.0, 0.0, np.pi / 2, False), (-np.pi / 2, 0.0, 0.0, -np.pi / 2, False),
           (np.pi / 2, 0.0, 0.0, -0.4318, True), (0.0, 0.0, 0.4162, 0.0, False),
           (-np.pi / 2, 0.0, 0.0, -np.pi / 2, False), (-np.pi / 2, 0.0091, 0.0, -np.pi / 2, False))
LND_TOOLTIP_OFFSET = np.array([[0.0, -1.0, 0.0, 0.0], [0.0, 0.0, 1.0, 0.0],
                               [-1.0, 0.0, 0.0, 0.0], [0.0, 0.0, 0.0, 1.0]])


def dvrk_measured_cp(q):
    """What a dVRK with the LND 400006 reports as measured_cp: the modified-DH chain
    (Craig: RotX(alpha) TransX(a) RotZ(theta) TransZ(d)) times the tool's tooltip_offset."""
    T = np.eye(4)
    for qi, (alpha, a, d, off, prismatic) in zip(q, LND_MDH):
        theta, dd = (0.0, qi + off) if prismatic else (qi + off, d)
        ca, sa, ct, st = np.cos(alpha), np.sin(alpha), np.cos(theta), np.sin(theta)
        T = T @ np.array([[ct, -st, 0.0, a], [st * ca, ct * ca, -sa, -sa * dd],
                          [st * sa, ct * sa, ca, ca * dd], [0.0, 0.0, 0.0, 1.0]])
    return T @ LND_TOOLTIP_OFFSET


def test_crtk_types_are_crtk_msgs_own(ros, tmp_path):
    """operating_state and state_command go over the wire as crtk_msgs/OperatingState and
    crtk_msgs/StringStamped with crtk_msgs's MD5 sums (ROS's rule: md5 of the field lines,
    a nested type replaced by its own md5), so a real console accepts them."""
    from std_msgs.msg import Header

    from hw_interfaces.transports.crtk_types import crtk_classes
    O, S = crtk_classes()
    assert (O._type, S._type) == ("crtk_msgs/OperatingState", "crtk_msgs/StringStamped")
    md5 = lambda text: hashlib.md5(text.encode()).hexdigest()  # noqa: E731
    assert O._md5sum == md5(f"{Header._md5sum} header\nstring state\nbool is_homed\nbool is_busy")
    assert S._md5sum == md5(f"{Header._md5sum} header\nstring string")
    with _arm(tmp_path) as arm:
        assert arm.operating_state is OperatingState.ENABLED   # the node took our StringStamped
        types = dict(xmlrpc.client.ServerProxy(ros.uri).getTopicTypes("/test")[2])
        assert types["/PSM1/operating_state"] == "crtk_msgs/OperatingState"
        assert types["/PSM1/state_command"] == "crtk_msgs/StringStamped"


def test_getters_return_value_and_stamp(ros, tmp_path):
    with _arm(tmp_path) as arm:
        be = arm.safety._backend
        assert C.wait_until(lambda: be._cp is not None)
        now = time.time()                       # the node stamps with wall-clock ROS time
        for value, stamp in (be.measured_js(), be.measured_cp(), be.measured_cf()):
            assert np.all(np.isfinite(value)) and abs(stamp - now) < 2.0
        assert be.measured_js()[0].shape == (6,) and be.measured_cf()[0].shape == (6,)
        state, stamp = be.operating_state()
        assert state == "ENABLED" and abs(stamp - now) < 2.0


def test_measured_cp_is_the_lnd_tool_tip_frame(ros, tmp_path):
    """The node publishes measured_cp where a real dVRK would (the official DH chain and
    tool-tip rotation, no translation), and the backend converts it at the edge to the
    model's tip frame: the adapter's measured_cp, 10.2 mm + tip radius along the jaw axis."""
    with _arm(tmp_path) as arm:
        r = arm.robot
        goal = r.q_home + np.array([0.2, -0.15, 0.01, 0.5, 0.3, -0.4])
        arm.move_jp(goal).wait()
        be = arm.safety._backend
        assert C.wait_until(lambda: np.max(np.abs(arm.measured_js()[0] - goal)) < 1e-5, 5.0)
        arm.clock.sleep(0.05)                   # a measured_cp (every 10th tick) at rest
        q, _ = arm.measured_js()
        T_dvrk, _ = be.measured_cp_dvrk()
        expected = dvrk_measured_cp(q)
        np.testing.assert_allclose(T_dvrk[:3, 3], expected[:3, 3], atol=2e-5)
        np.testing.assert_allclose(T_dvrk[:3, :3], expected[:3, :3], atol=2e-4)
        T_tip, _ = arm.measured_cp()
        np.testing.assert_allclose(be.measured_cp()[0][:3, 3], T_tip[:3, 3], atol=2e-5)
        offset = T_dvrk[:3, :3].T @ (T_tip[:3, 3] - T_dvrk[:3, 3])   # in the dVRK's tool-tip frame
        np.testing.assert_allclose(offset, [0.0, 0.0, 0.0102 + r.tip_radius], atol=2e-5)
