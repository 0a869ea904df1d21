"""connect(), the Backend protocol, the simulator's physics and the tool calibration."""
from __future__ import annotations

import numpy as np
import pinocchio as pin
import pytest

from hw_interfaces import (BACKENDS, Backend, CRTKArm, SensorMount, SetupError, SimBackend,
                           SimClock, SimParams, ToolCalibration, connect, register_backend)
from robots.load import load_robot
from robots.scene import Scene

from hwkit import UniformTissue, ik_position, press_config, quintic_trajectory


def test_unknown_platform_and_backend_list_the_valid_names():
    with pytest.raises(SetupError, match="unknown platform 'kuka'.*dvrk_psm, irep, ur5"):
        connect("kuka")
    with pytest.raises(SetupError, match="unknown backend 'canbus'.*valid backends: .*sim"):
        connect("ur5", backend="canbus")


def test_protocols_and_a_backend_instance_drop_in():
    robot = load_robot("dvrk_psm")
    sim = SimBackend(robot, SimClock(), period=1e-3)
    assert isinstance(sim, Backend)
    with connect("dvrk_psm", backend=sim, robot=robot) as arm:
        assert isinstance(arm, CRTKArm) and arm.measured_js()[0].shape == (6,)
    with pytest.raises(SetupError, match="servo rate"):
        connect("ur5", backend=SimBackend(load_robot("ur5"), SimClock(), period=1e-3))
    made = []

    def factory(cls, robot, **kw):
        made.append(cls.spec.name)
        return SimBackend(robot, kw["clock"], period=1.0 / cls.spec.servo_rate)
    register_backend("loopback-test", factory)
    try:
        connect("irep", backend="loopback-test").close()
    finally:
        BACKENDS.pop("loopback-test")
    assert made == ["irep"]


def test_step_response_is_delay_plus_first_order_lag():
    robot = load_robot("ur5")
    clock = SimClock()
    params = SimParams(delay_periods=3, tau=0.01, encoder_sd=0.0)
    T = 0.002
    sim = SimBackend(robot, clock, period=T, params=params)
    sim.open()
    sim.set_enabled(True)
    q0 = robot.q_home.copy()
    step = np.zeros(6)
    step[0] = 0.01
    sim.send_joint_command(q0 + step)  # at tick 0
    alpha = 1 - np.exp(-T / params.tau)
    for k in range(1, 30):
        clock.sleep_until(k * T)
        q = sim.read_state().q
        n_active = max(0, k - params.delay_periods + 1)  # ticks with the new setpoint
        expected = 0.01 * (1 - (1 - alpha) ** n_active)
        assert q[0] - q0[0] == pytest.approx(expected, abs=1e-12)


def test_contact_force_is_stiffness_times_indentation_along_the_normal():
    k, depth = 800.0, 0.002
    with connect("dvrk_psm", tissue=UniformTissue(k)) as arm:
        q_press = press_config(arm, depth)
        traj = quintic_trajectory(arm.robot.q_home, q_press, arm.robot, arm.period, 0.3, hold=0.2)
        for q in traj.q:
            arm.servo_jp(q)
            arm.clock.sleep(arm.period)
        ws = []
        for _ in range(200):
            arm.servo_jp(q_press)
            arm.clock.sleep(arm.period)
            ws.append(arm.measured_cf()[0])
        w = np.mean(ws, axis=0)
        surf = arm.scene.surface
        uv, h = surf.project(arm.robot.fk(arm.safety._backend.true_q)[:3, 3][None])
        n = surf.normal(uv)[0]
        delta = arm.robot.tip_radius - h[0]
        assert delta == pytest.approx(depth, rel=0.02)
        np.testing.assert_allclose(w[:3], k * delta * n, atol=0.02)  # bias residual + noise
        np.testing.assert_allclose(w[3:], 0.0, atol=2e-3)  # no torque about the tip centre
        assert np.std(np.array(ws)[:, 2]) == pytest.approx(0.03, rel=0.25)  # sensor noise sd


def test_same_seed_same_run_different_seed_different():
    def run(seed):
        with connect("irep", tissue=UniformTissue(300.0), seed=seed) as arm:
            return np.array([arm.measured_cf()[0] for _ in range(3)
                             if arm.clock.sleep(arm.period) is None])
    np.testing.assert_array_equal(run(4), run(4))
    assert not np.allclose(run(4), run(5))


def test_calibration_recovers_the_contact_wrench():
    rng = np.random.default_rng(0)
    for _ in range(20):
        R = np.linalg.qr(rng.normal(size=(3, 3)))[0]
        R *= np.sign(np.linalg.det(R))
        T = np.eye(4)
        T[:3, :3], T[:3, 3] = R, rng.normal(size=3)
        mount = SensorMount(pin.exp3(rng.uniform(-1.8, 1.8, 3)), rng.normal(scale=0.1, size=3))
        bias = rng.normal(size=6)
        f = rng.normal(size=3)
        c = T[:3, 3] + rng.normal(scale=0.01, size=3)  # contact point near the tip
        raw = mount.raw_from_contact(T, f, c) + bias
        w = ToolCalibration(mount, bias).tip_wrench(raw, T)
        np.testing.assert_allclose(w[:3], f, atol=1e-12)
        np.testing.assert_allclose(w[3:], np.cross(c - T[:3, 3], f), atol=1e-12)


@pytest.mark.parametrize("curved", [False, True])
def test_contact_model_follows_the_surface(curved):
    """The simulator's contact (through Surface.project_point / normal_at, closed form on
    a flat patch) is k * max(0, r - h) along the normal at the projected point."""
    robot = load_robot("dvrk_psm")
    scene = Scene.default(robot, curved=curved)
    surf, k, r = scene.surface, 700.0, robot.tip_radius
    sim = SimBackend(robot, SimClock(), period=1e-3, scene=scene, tissue=UniformTissue(k))
    e = np.array(surf.extent)
    rng = np.random.default_rng(2)
    n_contact = 0
    for uv in rng.uniform(0.1, 0.9, (20, 2)) * e:
        for height in (r - 0.002, r - 0.0005, r + 0.001):  # pressed in, grazing, clear
            p = surf.point(uv) + height * surf.normal(uv)
            q = ik_position(robot, robot.q_home, p)
            force, point, delta, T = sim.contact(q)
            uv_p, h = surf.project(T[:3, 3][None])
            n = surf.normal(uv_p)[0]
            d = max(0.0, r - h[0])
            assert delta == pytest.approx(d, abs=1e-15)
            np.testing.assert_allclose(force, k * d * n, atol=1e-12)
            if d > 0:
                n_contact += 1
                np.testing.assert_allclose(point, T[:3, 3] - r * n, atol=1e-15)
    assert n_contact >= 20
