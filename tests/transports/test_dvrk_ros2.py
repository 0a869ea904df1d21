"""dVRK over CRTK / ROS 2 (plain DDS through cyclonedds): our fake PSM node
(tests/fakes/psm_node_ros2.py, the simulated PSM at 1 kHz) in another process, on the
loopback interface only (ros2kit: Cyclone DDS configured for lo, a domain id of this test
run's own)."""
from __future__ import annotations

import subprocess
import sys
from dataclasses import replace

import numpy as np
import pytest

import conformance as C
from ros2kit import NodeProcess, loopback_env, tolerant_safety
from wirekit import ROOT
from hw_interfaces import (BackendTimeout, OperatingState, SafetyStop, SetupError,
                           StaleDataStop, StateError, connect, dry_run, read_log)
from hw_interfaces.transports import PeerRestartedError
from hwkit import quintic_trajectory

STIFFNESS = 800.0  # N/m, the fake's tissue everywhere on the default organ


@pytest.fixture(scope="module")
def dds():
    with loopback_env() as env:
        yield env


@pytest.fixture(scope="module")
def psm(dds):
    node = NodeProcess(dds, "fakes.psm_node_ros2", "--stiffness", str(STIFFNESS))
    yield node
    node.kill()


def _arm(dds, tmp_path, **kw):
    return connect("dvrk_psm", backend="ros2", domain_id=dds.domain_id,
                   log=tmp_path / "log.mcap", safety=tolerant_safety("dvrk_psm"), **kw)


class Peer:
    """The arm's side as its operating_state reports it."""

    def __init__(self, holder):
        self.holder = holder

    def enabled(self):
        return self.holder["arm"].safety._backend.state == "ENABLED"

    def __repr__(self):
        return repr(self.holder["arm"].safety._backend.state)


def test_conformance_states_over_ros2(psm, dds, tmp_path):
    holder = {}

    def make(**kw):
        holder["arm"] = _arm(dds, tmp_path, **kw)
        return holder["arm"]

    C.check_states(make, tmp_path / "log.mcap", Peer(holder))


def test_conformance_readings_move_stream_and_getters(psm, dds, tmp_path):
    with _arm(dds, tmp_path) as arm:
        be = arm.safety._backend
        C.check_readings(arm, window=arm.safety.config.stale_periods * arm.period)
        C.check_move_and_stream(arm, tmp_path / "log.mcap")
        # getters like dvrk_python: (value, header stamp); measured_cp arrives in the dVRK's
        # tool-tip frame and is converted to the model's tip frame at the edge
        assert C.wait_until(lambda: np.max(np.abs(arm.measured_js()[0] - be.measured_js()[0]))
                            < 1e-4)
        q, stamp = be.measured_js()
        T, stamp_cp = be.measured_cp()
        np.testing.assert_allclose(T[:3, 3], arm.robot.fk(q)[:3, 3], atol=2e-5)
        T_dvrk, _ = be.measured_cp_dvrk()
        assert np.linalg.norm(T[:3, 3] - T_dvrk[:3, 3]) == pytest.approx(
            0.0102 + arm.robot.tip_radius, abs=1e-4)  # the jaw length plus the sphere radius
        assert be.operating_state()[0] == "ENABLED"
        q_sp, _ = be.setpoint_js()
        np.testing.assert_allclose(q_sp, arm.setpoint_js()[0], atol=1e-3)
        assert abs(stamp - stamp_cp) < 0.5 and stamp > 1e9  # wall-clock ROS 2 time
    log = read_log(tmp_path / "log.mcap")
    assert np.all(np.diff(log["/PSM1/measured_js"]["t"]) > 0)


def test_conformance_bad_commands_watchdog_estop(psm, dds, tmp_path):
    with _arm(dds, tmp_path) as arm:
        C.check_bad_commands(arm)
        arm.enable()
        C.check_watchdog(arm)
        arm.enable()
        C.check_estop(arm, Peer({"arm": arm}))


def test_force_cap_over_ros2(psm, dds, tmp_path):
    with _arm(dds, tmp_path) as arm:
        C.check_force_cap(arm, stiffness=STIFFNESS)


def test_dropped_samples(dds, tmp_path):
    dds = dds.other(1)  # away from the module's node
    node = NodeProcess(dds, "fakes.psm_node_ros2", "--drop", "0.2")
    try:
        with _arm(dds, tmp_path) as arm:
            be = arm.safety._backend
            r = arm.robot
            q0, _ = arm.measured_js()
            goal = q0 + 0.003 * (r.q_max - r.q_min)
            n_lost0 = be.feedback.n_lost
            rep = dry_run(arm, quintic_trajectory(q0, goal, r, arm.period, 0.3, hold=0.05))
            assert rep.ok, rep.stop
            assert be.feedback.n_lost - n_lost0 > 20  # 20 % of ~350 ticks never sent
            assert C.wait_until(lambda: np.max(np.abs(arm.measured_js()[0] - goal)) < 2e-4)
    finally:
        node.kill()


def test_peer_stops_answering_then_restarts(dds, tmp_path):
    dds = dds.other(2)
    node = NodeProcess(dds, "fakes.psm_node_ros2")
    try:
        with _arm(dds, tmp_path) as arm:
            arm.safety.config = replace(arm.safety.config, stale_periods=500)  # 0.5 s
            q0, _ = arm.measured_js()
            traj = quintic_trajectory(q0, q0, arm.robot, arm.period, 0.3, hold=2.0)
            node.stop_answering()
            rep = dry_run(arm, traj)
            assert isinstance(rep.stop, StaleDataStop)
            assert arm.operating_state is OperatingState.FAULT
            with pytest.raises(StateError, match="FAULT"):
                arm.servo_jp(q0)
            # the console comes back as a new process: DDS discovery finds it by itself
            node.restart()
            be = arm.safety._backend
            assert C.wait_until(lambda: be.n_peer_restarts >= 1, 10.0)
            assert C.wait_fresh(arm)
            with pytest.raises(PeerRestartedError, match="restarted"):
                be.send_joint_command(q0)  # even below the safety layer
            arm.enable()  # re-arm on purpose
            arm.move_jp(arm.robot.q_home).wait()
            assert arm.operating_state is OperatingState.ENABLED
            node.kill()  # gone for good: a typed stop
            with pytest.raises(SafetyStop):
                dry_run(arm, traj, raise_on_stop=True)
    finally:
        node.kill()


def test_no_node_is_a_timeout_and_bad_options(dds):
    with pytest.raises(BackendTimeout, match="measured_js"):
        connect("dvrk_psm", backend="ros2", domain_id=dds.domain_id, arm_name="PSM9",
                connect_timeout=0.3)
    with pytest.raises(SetupError, match="domain id"):
        connect("dvrk_psm", backend="ros2", domain_id=500)
    with pytest.raises(SetupError, match="valid ROS 2 name"):
        connect("dvrk_psm", backend="ros2", namespace="/9lab")
    with pytest.raises(SetupError, match="unknown options"):
        connect("dvrk_psm", backend="ros2", master_uri="http://x:11311")
    with pytest.raises(SetupError, match="ur5"):
        connect("irep", backend="ros2")


def test_palpate_dryrun_over_ros2_against_the_fake_psm_node(dds, tmp_path):
    """The full short session: `palpate dryrun --robot dvrk_psm --backend ros2` (its own
    process) against the fake PSM node touching the phantom on the organ the session
    places, checked like the other transports' dry runs (tests/app/test_dryrun_wire.py)."""
    sys.path.insert(0, str(ROOT / "tests" / "app"))
    from test_dryrun_wire import TOLERANT, check_wire_run  # the other transports' checks
    dds = dds.other(3)
    node = NodeProcess(dds, "fakes.psm_node_ros2", "--phantom", "2tumors", duration=240)
    try:
        cfg = tmp_path / "wire.toml"
        cfg.write_text(TOLERANT)
        out = tmp_path / "runs"
        env = {k: v for k, v in dds.env.items() if k != "ROS_DOMAIN_ID"}  # the address says
        r = subprocess.run([sys.executable, "-m", "palpation.app.cli", "dryrun", "--robot",
                            "dvrk_psm", "--backend", "ros2", "--address", str(dds.domain_id),
                            "--config", str(cfg), "--out", str(out)], env=env, cwd=str(tmp_path),
                           capture_output=True, text=True, timeout=300)
    finally:
        node.kill()
    assert r.returncode == 0, r.stdout + r.stderr[-3000:]
    assert "dry run passed over" in r.stdout, r.stdout
    check_wire_run((out / "latest").resolve(), "dvrk_psm", "ros2")


def test_address_is_domain_and_namespace():
    from hw_interfaces.transports.ros2 import parse_address
    assert parse_address("42:/lab") == {"domain_id": 42, "namespace": "/lab"}
    assert parse_address(" 0 ") == {"domain_id": 0}
    for bad in ("x", "500", "-1:/a"):
        with pytest.raises(ValueError, match="domain id"):
            parse_address(bad)
