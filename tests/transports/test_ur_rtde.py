"""UR over ur_rtde: the mapping layer against a fake of the ur_rtde Python API (the
real RTDE needs a robot or URSim), with the F/T from the Net F/T client over real UDP."""
from __future__ import annotations

import numpy as np
import pytest

import conformance as C
from fakes import FakeNetFT, FakeRtde
from wirekit import tolerant
from hw_interfaces import (OperatingState, SetupError, StaleDataStop, StateError, connect,
                           dry_run, read_log)
from hw_interfaces.platforms import IndustrialArm
from hwkit import UniformTissue
from robots import Scene, load_robot, lift_path


def _rodrigues(rotvec: np.ndarray) -> np.ndarray:
    """Rotation matrix of a rotation vector (UR's axis-angle): I + sin th K + (1 - cos th) K^2."""
    th = np.linalg.norm(rotvec)
    x, y, z = rotvec / th
    K = np.array([[0.0, -z, y], [z, 0.0, -x], [-y, x, 0.0]])
    return np.eye(3) + np.sin(th) * K + (1.0 - np.cos(th)) * K @ K


@pytest.fixture
def rig():
    robot = load_robot("ur5")
    scene = Scene.default(robot)
    spec = IndustrialArm.spec
    fake = FakeRtde(robot, scene=scene, tissue=UniformTissue(2000.0), params=spec.sim,
                    mount=spec.mount, period=1.0 / spec.servo_rate)
    with FakeNetFT(fake.raw_wrench, rate=1000.0) as ft:
        yield fake, ft


def _arm(rig, tmp_path, **kw):
    fake, ft = rig
    return tolerant(connect("ur5", backend="ur_rtde", host="127.0.0.1", netft_host="127.0.0.1",
                            netft_port=ft.port, rtde_modules=(fake.rtde_control,
                                                              fake.rtde_receive),
                            log=tmp_path / "log.mcap", lookahead=0.05, gain=500, **kw))


def test_servoj_mapping_and_lifted_dry_run(rig, tmp_path):
    fake, ft = rig
    with _arm(rig, tmp_path) as arm:
        be = arm.safety._backend
        r = arm.robot
        scene = Scene.default(r)
        u, v = scene.surface.extent
        traj = lift_path(r, scene, np.array([[u / 2 - 0.005, v / 2], [u / 2 + 0.005, v / 2]]),
                         depth=0.001, speed=0.03, approach_height=0.003)
        n0 = len(fake.servo_calls())
        rep = dry_run(arm, traj)
        assert rep.ok, rep.stop
        calls = fake.servo_calls()[n0:]
        assert len(calls) >= rep.n_ticks
        q_sent = np.array([c[0] for c in calls[-rep.n_ticks:]])
        np.testing.assert_allclose(q_sent, rep.q_cmd, atol=0)  # setpoints go out unchanged
        assert {c[1:] for c in calls} == {(0.5, 0.5, 0.002, 0.05, 500.0)}  # time = 1/500 Hz
        # the contact force came back through the Net F/T wire: 1 mm into 2000 N/m ~ 2 N
        assert 1.0 < rep.max_force < r.force_cap
        assert be.netft.n_received > rep.n_ticks
        pose = be.tcp_pose()
        T = r.fk(arm.measured_js()[0])
        np.testing.assert_allclose(pose[:3], T[:3, 3], atol=1e-4)
        np.testing.assert_allclose(_rodrigues(pose[3:]), T[:3, :3], atol=1e-4)  # axis-angle
    names = [n for n, _ in fake.calls]
    assert names[-4:] == ["servoStop", "stopScript", "disconnect_control", "disconnect_receive"]
    assert read_log(tmp_path / "log.mcap").complete


def test_conformance_states_and_bad_commands(rig, tmp_path):
    fake, _ = rig

    class Peer:
        def enabled(self):
            return fake.script_running

    holder = {}

    def make(**kw):
        holder["arm"] = _arm(rig, tmp_path, **kw)
        return holder["arm"]

    C.check_states(make, tmp_path / "log.mcap", Peer())
    fake.script_running = True
    with _arm(rig, tmp_path) as arm:
        C.check_bad_commands(arm)


def test_robot_not_running_is_refused(rig, tmp_path):
    fake, _ = rig
    fake.robot_mode = 5  # idle: brakes on
    arm = _arm(rig, tmp_path, auto_enable=False)
    with pytest.raises(StateError, match="RUNNING"):
        arm.enable()
    arm.close()


def test_frozen_controller_and_silent_sensor_end_in_stale_stops(rig, tmp_path):
    fake, ft = rig
    with _arm(rig, tmp_path) as arm:
        from dataclasses import replace
        # 0.5 s; the age checks under test (a silent sensor's repeated wrench would trip the
        # stuck-sensor check first, 50 ticks)
        arm.safety.config = replace(arm.safety.config, stale_periods=250, stuck_periods=None)
        q0, _ = arm.measured_js()
        traj = C.quintic_trajectory(q0, q0, arm.robot, arm.period, 0.3, hold=2.0)
        fake.frozen = True  # RTDE samples stop updating
        rep = dry_run(arm, traj)
        assert isinstance(rep.stop, StaleDataStop) and arm.operating_state is OperatingState.FAULT
        assert ("servoStop", (2.0,)) in fake.calls  # held on the robot
        fake.frozen = False
        be = arm.safety._backend
        assert C.wait_fresh(arm)  # fresh again
        arm.enable()
        ft.paused = True  # the F/T sensor goes silent
        rep = dry_run(arm, traj)
        assert isinstance(rep.stop, StaleDataStop) and "force reading" in str(rep.stop)
        ft.paused = False


def test_link_drop_reconnects(rig, tmp_path):
    fake, _ = rig
    with _arm(rig, tmp_path) as arm:
        be = arm.safety._backend
        fake.connected = False
        assert C.wait_until(lambda: be.n_reconnects >= 1 and fake.connected, 2.0)
        arm.move_jp(arm.measured_js()[0]).wait()


def test_missing_ur_rtde_and_bad_options():
    import importlib.util
    if importlib.util.find_spec("rtde_control") is None:
        with pytest.raises(SetupError, match="pip install"):
            connect("ur5", backend="ur_rtde", host="10.0.0.2")
    with pytest.raises(SetupError, match="host"):
        connect("ur5", backend="ur_rtde")
    with pytest.raises(SetupError, match="lookahead"):
        connect("ur5", backend="ur_rtde", host="x", lookahead=0.5, rtde_modules=(1, 2))
