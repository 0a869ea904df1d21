"""UR over ROS 2 as ur_robot_driver publishes it (joint_states, the F/T broadcaster's
wrench, forward_position_controller commands): our fake driver
(tests/fakes/ur_node_ros2.py, the simulated UR5 at 500 Hz) in another process, on the
loopback interface only (ros2kit)."""
from __future__ import annotations

from dataclasses import replace

import numpy as np
import pytest

import conformance as C
from ros2kit import NodeProcess, loopback_env, tolerant_safety
from hw_interfaces import (BackendTimeout, OperatingState, SafetyStop, SetupError,
                           StaleDataStop, StateError, connect, dry_run)
from hw_interfaces.transports import PeerRestartedError
from hwkit import quintic_trajectory
from robots import Scene, lift_path

STIFFNESS = 2000.0  # N/m


@pytest.fixture(scope="module")
def dds():
    with loopback_env() as env:
        yield env.other(4)  # away from the dVRK tests' domains (their module uses 0-3 of the slot)


@pytest.fixture(scope="module")
def ur(dds):
    node = NodeProcess(dds, "fakes.ur_node_ros2", "--stiffness", str(STIFFNESS))
    yield node
    node.kill()


def _arm(dds, tmp_path, **kw):
    return connect("ur5", backend="ros2", domain_id=dds.domain_id, log=tmp_path / "log.mcap",
                   safety=tolerant_safety("ur5"), **kw)


def test_conformance_readings_move_stream_by_joint_name(ur, dds, tmp_path):
    with _arm(dds, tmp_path) as arm:
        C.check_readings(arm, window=arm.safety.config.stale_periods * arm.period)
        # each joint moves its own way: joint_states lists them alphabetically, so a
        # mapping by position would send the arm elsewhere and never settle
        C.check_move_and_stream(arm, tmp_path / "log.mcap")


def test_lifted_palpation_path_over_ros2(ur, dds, tmp_path):
    with _arm(dds, tmp_path) as arm:
        r = arm.robot
        scene = Scene.default(r)
        u, v = scene.surface.extent
        traj = lift_path(r, scene, np.array([[u / 2 - 0.005, v / 2], [u / 2 + 0.005, v / 2]]),
                         depth=0.001, speed=0.03, approach_height=0.003)
        rep = dry_run(arm, traj)
        assert rep.ok, rep.stop
        # the contact force came back over the wrench topic: 1 mm into 2000 N/m ~ 2 N
        assert 1.0 < rep.max_force < r.force_cap
        arm.move_jp(r.q_home).wait()  # the next test's homing starts at home (homing from
        # the end of a lifted path trips the acceleration check, with the sim backend too)


def test_conformance_bad_commands_watchdog_estop(ur, dds, tmp_path):
    with _arm(dds, tmp_path) as arm:
        C.check_bad_commands(arm)
        arm.enable()
        C.check_watchdog(arm)
        arm.enable()
        arm.estop()
        assert arm.operating_state is OperatingState.FAULT
        assert not arm.safety._backend.commanding  # nothing is streamed to the robot


def test_program_not_running_is_refused(dds, tmp_path):
    dds = dds.other(1)
    node = NodeProcess(dds, "fakes.ur_node_ros2", "--program-stopped")
    try:
        arm = _arm(dds, tmp_path, auto_enable=False)
        with pytest.raises(StateError, match="External Control"):
            arm.enable()
        arm.close()
    finally:
        node.kill()


def test_driver_stops_then_restarts_and_drops(dds, tmp_path):
    dds = dds.other(2)
    node = NodeProcess(dds, "fakes.ur_node_ros2", "--drop", "0.2")
    try:
        with _arm(dds, tmp_path) as arm:
            be = arm.safety._backend
            q0, _ = arm.measured_js()
            n_lost0 = be.feedback.n_lost
            rep = dry_run(arm, quintic_trajectory(q0, q0 + 0.01, arm.robot, arm.period, 0.3,
                                                  hold=0.05))
            assert rep.ok, rep.stop
            assert be.feedback.n_lost - n_lost0 > 10  # 20 % of the ~150 joint_states
            arm.safety.config = replace(arm.safety.config, stale_periods=250)  # 0.5 s
            q0, _ = arm.measured_js()
            traj = quintic_trajectory(q0, q0, arm.robot, arm.period, 0.3, hold=2.0)
            node.stop_answering()
            rep = dry_run(arm, traj)
            assert isinstance(rep.stop, StaleDataStop)
            node.restart()
            assert C.wait_until(lambda: be.n_peer_restarts >= 1, 10.0)
            # its ticks come once its wrench topic is matched too: re-arming needs them
            assert C.wait_fresh(arm)
            with pytest.raises(PeerRestartedError, match="restarted"):
                be.send_joint_command(q0)
            arm.enable()
            arm.move_jp(arm.measured_js()[0]).wait()
            node.kill()
            with pytest.raises(SafetyStop):
                dry_run(arm, traj, raise_on_stop=True)
    finally:
        node.kill()


def test_no_driver_is_a_timeout_and_bad_options(dds):
    with pytest.raises(BackendTimeout, match="joint_states"):
        connect("ur5", backend="ros2", domain_id=dds.other(3).domain_id, connect_timeout=0.3)
    with pytest.raises(SetupError, match="unknown options"):
        connect("ur5", backend="ros2", arm_name="PSM1")
