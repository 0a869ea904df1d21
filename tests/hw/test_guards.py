"""Tick guards (hw_interfaces.guards) on the simulated backends: the press guard's force
bound (and that it is tight), the depth admittance over a stiff patch, and their set-up.

The press guard's bound, derived from the simulator (hw_interfaces/sim.py)
-----------------------------------------------------------------------------
Tick j (period T): the setpoint in effect is s_j = c_{j-D}, the command sent D =
max(1, delay_periods) ticks earlier; the joints follow with a first-order lag,
x_j = x_{j-1} + alpha (s_j - x_{j-1}), alpha = 1 - exp(-T / tau). On a flat surface
along the normal this holds for the tip depth x too (a press straight down the normal
is, to first order, one joint-space direction). The force is f_j = k (x_j - x_0)+ and
the sensor reads f_j + e_j, e_j ~ N(0, sd^2) along the normal (the bias is removed by
bias_sensor to sd / sqrt(50)).

dry_run prepares each command a period ahead: it asks the guard for command k with the
reading of tick k-1, taken right after c_{k-1} was sent. Let k be the first armed tick
whose reading f_{k-1} >= f_target: nothing is sent at k, the last command is c_{k-1}, and
the arm settles on it (a first-order lag does not overshoot), so the largest true force
is k_t (c_{k-1} - x_0) (k_t the stiffness). With the command moving at tip speed <= v,
the tip lags the command sent at its tick by at most v T (D + (1 - alpha) / alpha)
<= v (D T + tau) = v t_lag, because (1 - alpha) / alpha = 1 / (exp(T / tau) - 1) <=
tau / T, and c_{k-1} is one step (<= v T) past c_{k-2}. c_{k-1} was decided on
f_{k-2} < f_target - e_{k-2}. Hence

    f(c_{k-1}) <= f_{k-2} + k_t v (T + t_lag) < f_target + k_t v (T + t_lag) - e_{k-2},

and the largest reading is that plus the largest e_j after it: two noise terms, 4 sd in
all. With t_sensor = T (the period of preparing ahead; a real arm's force sample, up to a
period old, adds one more) the claim is

    max measured normal force <= f_target + k_t v (t_sensor + t_lag) + 4 sd.

The simulator's lag is 1 / (exp(T / tau) - 1) periods rather than tau / T, so it sits
under the bound by about k_t v T (tau / T - 1 / (exp(T / tau) - 1)) plus up to a period's
rise: the worst case over 20 seeds is within a factor of 2 of the bound (checked; about
0.87 of it on the dVRK, 0.81 on the UR5, 0.95 on the IREP).
"""
from __future__ import annotations

import math
from types import SimpleNamespace

import numpy as np
import pytest

from hw_interfaces import (CommandError, DepthAdmittance, ForceCapStop, ForceGuard,
                           SetupError, TickGuard, connect, dry_run)
from robots import lift_path

from hwkit import PatchTissue, UniformTissue, normal_forces, press_trajectory

# platform: (tissue stiffness k N/m, force target N, press depth limit m). The stiffness
# is the k_max the claim is made for; the speed is chosen so that the bound is the cap.
PRESS = {"dvrk_psm": (20000.0, 2.0, 0.0035), "ur5": (20000.0, 6.0, 0.0035),
         "irep": (9700.0, 1.5, 0.0015)}
SEEDS = range(20)


def _platform(platform):
    arm = connect(platform)
    try:
        p, T, cap = arm.spec.sim, arm.period, arm.robot.force_cap
        return SimpleNamespace(T=T, t_lag=max(1, p.delay_periods) * T + p.tau,
                               sd=p.ft_noise_sd, cap=cap, arm=arm)
    finally:
        arm.close()


def _bound(P, k, f_target, v):
    """The claim: f_target + k v (t_sensor + t_lag) + 4 sd, t_sensor one period."""
    return f_target + k * v * (P.T + P.t_lag) + 4.0 * P.sd


def _press(platform, k, f_target, depth, v, seed):
    """One guarded press: (largest measured normal force over the run and the settling
    after it, DryRunReport, adapter)."""
    with connect(platform, tissue=UniformTissue(k), seed=seed) as arm:
        traj = press_trajectory(arm, depth=depth, speed=v, approach_height=0.003)
        n = arm.scene.surface.normal(traj.uv)
        guard = ForceGuard(n, f_target, active=traj.mask("approach"))
        rep = dry_run(arm, traj, guard=guard)
        f_run = np.einsum("ij,ij->i", rep.wrench[:, :3], n[:rep.n_ticks])
        f_after = normal_forces(arm, 0.1)  # the arm settles on its last setpoint
        return max(f_run.max(), f_after.max()), rep, arm, guard


@pytest.mark.parametrize("platform", ["dvrk_psm", "ur5", pytest.param("irep", marks=pytest.mark.slow)])
def test_press_guard_keeps_the_force_under_the_bound_and_the_bound_is_tight(platform):
    k, f_t, depth = PRESS[platform]
    P = _platform(platform)
    v = (P.cap - f_t - 4.0 * P.sd) / (k * (P.T + P.t_lag))  # the bound equals the cap
    assert _bound(P, k, f_t, v) == pytest.approx(P.cap)
    assert depth > 2 * f_t / k  # the depth limit is not what stops the press
    over = []
    for seed in SEEDS:
        f_max, rep, arm, guard = _press(platform, k, f_t, depth, v, seed)
        assert rep.ok and rep.guard_tripped and rep.stop is None
        assert arm.safety.events == [] and arm.safety.max_force <= P.cap  # never capped
        assert guard.f_trip >= f_t and rep.k_trip == guard.k_trip == rep.n_ticks
        assert f_max <= _bound(P, k, f_t, v)
        over.append((f_max - f_t) / (_bound(P, k, f_t, v) - f_t))
    # tight: the worst overshoot over the seeds is within a factor 2 of the bound's (each
    # seed's varies with where in a period the force crosses the target and the noise)
    assert max(over) >= 0.5, over


@pytest.mark.parametrize("platform", list(PRESS))
def test_at_three_times_the_speed_the_bound_is_above_the_cap(platform):
    k, f_t, depth = PRESS[platform]
    P = _platform(platform)
    v = 3 * (P.cap - f_t - 4.0 * P.sd) / (k * (P.T + P.t_lag))
    bound = _bound(P, k, f_t, v)
    assert bound > P.cap  # the claim says nothing about the cap here
    f_max, rep, arm, guard = _press(platform, k, f_t, depth, v, seed=0)
    assert rep.guard_tripped and f_max <= bound  # the bound itself still holds
    # above the cap it is the safety layer that stops the arm, not the guard
    assert (f_max <= P.cap + 4 * P.sd) or isinstance(arm.safety.fault, ForceCapStop)


def test_force_guard_law_and_setup():
    n = np.array([[0.0, 0.0, 1.0]] * 4)
    g = ForceGuard(n, 1.0, active=np.array([False, True, True, True]))
    assert isinstance(g, TickGuard) and g.n_ticks == 4
    q = np.arange(6.0)
    push = np.array([0.0, 0.0, 1.5, 0.0, 0.0, 0.0])
    assert g.command(0, q, push) is q          # not armed there
    assert g.command(1, q, push * 0.5) is q    # 0.75 N < 1 N
    assert g.command(2, q, np.r_[5.0, 0.0, 0.9, 0, 0, 0]) is q  # tangential force ignored
    assert g.command(3, q, push) is None and g.tripped and g.k_trip == 3
    assert g.f_trip == pytest.approx(1.5)
    g.reset()
    assert not g.tripped and g.k_trip is None
    one = ForceGuard([0.0, 0.0, 1.0], 1.0)      # one direction for every tick
    assert one.n_ticks is None and one.command(10_000, q, push) is None
    with pytest.raises(SetupError, match="unit"):
        ForceGuard([0.0, 0.0, 2.0], 1.0)
    with pytest.raises(SetupError, match="zero"):
        ForceGuard([[0.0, 0.0, 1.0], [0.0, 0.0, 0.0]], 1.0)
    with pytest.raises(SetupError, match="f_target"):
        ForceGuard([0.0, 0.0, 1.0], -1.0)
    with pytest.raises(SetupError, match="active has 3"):
        ForceGuard(n, 1.0, active=np.ones(3, bool))
    with pytest.raises(SetupError, match="bool"):
        ForceGuard(n, 1.0, active=np.ones(4))


def test_dry_run_refuses_a_guard_built_for_another_trajectory():
    with connect("dvrk_psm") as arm:
        r = arm.robot
        t = np.arange(50) * arm.period
        traj = SimpleNamespace(t=t, q=np.repeat(r.q_home[None], 50, axis=0))
        with pytest.raises(CommandError, match="built for 40 ticks"):
            dry_run(arm, traj, guard=ForceGuard([[0.0, 0.0, 1.0]] * 40, 1.0))
        g = DepthAdmittance(r, traj.q, [0.0, 0.0, 1.0], 1.0, max_offset=1e-3,
                            max_rate=5e-3, period=2e-3)
        with pytest.raises(CommandError, match="period"):
            dry_run(arm, traj, guard=g)
        with pytest.raises(CommandError, match="command"):
            dry_run(arm, traj, guard=object())
        rep = dry_run(arm, traj, guard=ForceGuard([0.0, 0.0, 1.0], 1.0))  # out of contact
        assert rep.ok and rep.completed and not rep.guard_tripped and rep.k_trip is None
        np.testing.assert_array_equal(rep.q_cmd, rep.q_plan)


def test_depth_admittance_law_rate_acceleration_and_bounds():
    """The offset law on synthetic readings, against its closed form."""
    from robots.load import load_robot
    r = load_robot("dvrk_psm")
    m, T = 4000, 1e-3
    q = np.repeat(r.q_home[None], m, axis=0)
    n = r.fk(r.q_home)[:3, 2] * -1.0  # outward normal: against the tool axis
    g = DepthAdmittance(r, q, n, f_target=1.0, max_offset=2e-3, max_rate=5e-3, period=T,
                        max_accel=10.0)
    assert g.admittance == 0.1 and g.n_ticks == m

    def wrench(f):
        return np.r_[f * n, 0.0, 0.0, 0.0]
    # small error: o += T a (f - f_target) exactly (rate 1 mm/s, under every limit)
    for k in range(10):
        g.command(k, q[k], wrench(1.01))
    np.testing.assert_allclose(g.offsets, T * 0.1 * 0.01 * np.arange(1, 11), rtol=1e-9)
    # the command moves the tip by o along n (g_k = pinv(J_pos) n)
    qc = g.command(10, q[10], wrench(1.01))
    dp = r.fk(qc)[:3, 3] - r.fk(q[10])[:3, 3]
    np.testing.assert_allclose(dp, g.offset * n, atol=1e-9)
    # large error: the rate saturates at max_rate, reached at max_accel, and the offset
    # stops at max_offset without exceeding either limit
    g = DepthAdmittance(r, q, n, f_target=1.0, max_offset=2e-3, max_rate=5e-3, period=T,
                        max_accel=0.5)
    for k in range(m // 2):
        g.command(k, q[k], wrench(50.0))
    o = g.offsets
    rate = np.diff(np.r_[0.0, o]) / T
    acc = np.diff(np.r_[0.0, rate]) / T
    assert rate.max() == pytest.approx(5e-3) and np.all(rate <= 5e-3 * (1 + 1e-9))
    assert np.all(np.abs(acc) <= 0.5 * (1 + 1e-6)) and np.abs(acc).max() == pytest.approx(0.5)
    assert o.max() == pytest.approx(2e-3, abs=1e-12) and o[-1] == pytest.approx(2e-3)
    # below the target it comes back to the planned depth (0), as gently
    for k in range(m // 2, m):
        g.command(k, q[k], wrench(0.0))
    o = g.offsets
    rate = np.diff(np.r_[0.0, o]) / T
    acc = np.diff(np.r_[0.0, rate]) / T
    assert o[-1] == 0.0 and o.min() >= 0.0
    assert np.all(np.abs(rate) <= 5e-3 * (1 + 1e-9)) and np.all(np.abs(acc) <= 0.5 * (1 + 1e-6))
    assert len(g.forces) == len(g.rates) == m


def test_depth_admittance_setup_errors():
    from robots.load import load_robot
    r = load_robot("dvrk_psm")
    q = np.repeat(r.q_home[None], 5, axis=0)
    with pytest.raises(SetupError, match="max_rate"):
        DepthAdmittance(r, q, [0.0, 0.0, 1.0], 1.0, max_offset=1e-3, max_rate=1.0)
    with pytest.raises(SetupError, match="directions for 5 samples"):
        DepthAdmittance(r, q, [[0.0, 0.0, 1.0]] * 3, 1.0, max_offset=1e-3, max_rate=5e-3)
    with pytest.raises(SetupError, match=r"\(M, 6\)"):
        DepthAdmittance(r, q[:, :4], [0.0, 0.0, 1.0], 1.0, max_offset=1e-3, max_rate=5e-3)
    with pytest.raises(SetupError, match="max_offset"):
        DepthAdmittance(r, q, [0.0, 0.0, 1.0], 1.0, max_offset=0.0, max_rate=5e-3)
    g = DepthAdmittance(r, q, [0.0, 0.0, 1.0], 1.0, max_offset=1e-3, max_rate=5e-3)
    assert g.period == pytest.approx(1e-3)  # the robot's servo period by default
    # half of the insertion joint's a_max (the tip moves along it)
    assert g.max_accel == pytest.approx(0.5 * r.a_max[2], rel=1e-6)


# platform: (depth m, path half-length m, patch radius m, ramp m, max_rate m/s)
PATCH = {"dvrk_psm": (0.0025, 0.018, 0.006, 0.004, 0.01),
         "ur5": (0.0025, 0.018, 0.006, 0.004, 0.01),
         "irep": (0.0015, 0.008, 0.003, 0.002, 0.005)}


@pytest.mark.parametrize("platform", list(PATCH))
def test_depth_admittance_holds_the_target_over_a_stiff_patch(platform):
    depth, half, rad, ramp, max_rate = PATCH[platform]
    k0, k1, f_t = 200.0, 1000.0, 1.0   # host under the target, patch well above it
    probe = connect(platform)
    r, scene = probe.robot, probe.scene
    probe.close()
    c = np.array(scene.surface.extent) / 2
    tissue = PatchTissue(k0, k1, c, rad, ramp)
    traj = lift_path(r, scene, np.array([[c[0] - half, c[1]], [c[0] + half, c[1]]]),
                     depth=depth, speed=min(0.01, r.palpation_speed), approach_height=0.002)
    n = scene.surface.normal(traj.uv)
    on_patch = traj.mask("palpate") & (tissue.blend(traj.uv) >= 1.0)
    off_after = traj.mask("palpate") & (traj.uv[:, 0] > c[0] + rad + ramp)
    assert on_patch.sum() > 200 and off_after.sum() > 200

    def normal_force(rep):
        return np.einsum("ij,ij->i", rep.wrench[:, :3], n[:rep.n_ticks])

    # without the guard the force on the patch rises to k1 * depth
    with connect(platform, tissue=tissue) as arm:
        plain = dry_run(arm, traj)
    assert plain.ok
    assert np.median(normal_force(plain)[on_patch]) == pytest.approx(k1 * depth, rel=0.05)
    # with it, it stays near the target, and comes back to the planned depth after
    with connect(platform, tissue=tissue) as arm:
        sent = []
        guard = DepthAdmittance(r, traj.q, n, f_t, max_offset=depth, max_rate=max_rate,
                                period=arm.period)
        rep = dry_run(arm, traj, guard=guard)
        assert rep.ok and rep.completed and rep.stop is None  # every command passed
        assert arm.safety.events == []
        sent = rep.q_cmd
    f = normal_force(rep)
    assert abs(np.median(f[on_patch]) - f_t) < 0.05
    assert np.all(np.abs(f[on_patch] - f_t) < 0.25)
    o = guard.offsets
    assert len(o) == len(traj.t)
    assert o[on_patch].min() > 0.5 * (depth - f_t / k1)   # it did back off
    assert np.all(o[off_after] == 0.0) and o[-1] == 0.0    # back at the planned depth
    # the commanded tip relative to the plan, along the normal: that offset, and its
    # finite-difference rate within max_rate
    tip_cmd = np.array([r.fk(q)[:3, 3] for q in sent])
    tip_plan = np.array([r.fk(q)[:3, 3] for q in rep.q_plan])
    o_cmd = np.einsum("ij,ij->i", tip_cmd - tip_plan, n)
    np.testing.assert_allclose(o_cmd, o, atol=2e-6)
    rate = np.abs(np.diff(o_cmd)) / arm.period
    assert rate.max() <= max_rate * 1.01 + 1e-9
    assert math.isclose(rate.max(), max_rate, rel_tol=0.05)  # the limit was reached


@pytest.mark.parametrize("platform, k1", [("dvrk_psm", 4000.0), ("ur5", 4000.0), ("ur5", 16000.0)])
def test_depth_admittance_tracks_stiff_tissue_with_its_gain_scheduled(platform, k1):
    """On a patch 4-16 x stiffer than stiffness_ref, the constant admittance oscillates
    (the loop gain admittance x k against the arm's lag); scheduled on the tick's
    f_n / (depth - o), the force stays within 0.25 N of the target, as at 1000 N/m."""
    depth, half, rad, ramp, max_rate = PATCH[platform]
    probe = connect(platform)
    r, scene = probe.robot, probe.scene
    probe.close()
    c = np.array(scene.surface.extent) / 2
    tissue = PatchTissue(200.0, k1, c, rad, ramp)
    traj = lift_path(r, scene, np.array([[c[0] - half, c[1]], [c[0] + half, c[1]]]),
                     depth=depth, speed=min(0.01, r.palpation_speed), approach_height=0.002)
    n = scene.surface.normal(traj.uv)
    on_patch = traj.mask("palpate") & (tissue.blend(traj.uv) >= 1.0)
    err = {}
    for ref in (None, 1000.0):
        with connect(platform, tissue=tissue) as arm:
            guard = DepthAdmittance(r, traj.q, n, 1.0, max_offset=depth, max_rate=max_rate,
                                    period=arm.period, stiffness_ref=ref)
            rep = dry_run(arm, traj, guard=guard)
            assert rep.ok and arm.safety.events == []
        f = np.einsum("ij,ij->i", rep.wrench[:, :3], n[:rep.n_ticks])
        err[ref] = np.abs(f[on_patch] - 1.0)
    assert err[None].max() > 0.5                  # the constant gain oscillates
    assert err[1000.0].max() < 0.25 and np.median(err[1000.0]) < 0.05


def test_depth_admittance_schedule_in_closed_form():
    """The rate of one tick: admittance x (f - f_target), the admittance scaled by
    stiffness_ref / (f / (depth - o)) only where f / (depth - o) > stiffness_ref."""
    from robots.load import load_robot
    r = load_robot("dvrk_psm")
    q = np.repeat(r.q_home[None], 3, axis=0)
    n = -r.fk(r.q_home)[:3, 2]
    o0 = 5e-4                                               # the commanded indentation 0.5 mm
    for f, want in ((0.3, 0.01 * (0.3 - 1.0)),              # 600 N/m: the plain admittance
                    (2.0, 0.01 * 1000.0 / 4000.0 * (2.0 - 1.0))):   # 4000 N/m: scaled by 1/4
        g = DepthAdmittance(r, q, n, f_target=1.0, admittance=0.01, max_offset=1e-3, max_rate=0.04,
                            period=1e-3, max_accel=1e6, offset0=1e-3 - o0, stiffness_ref=1000.0)
        g.command(0, q[0], np.r_[f * n, 0.0, 0.0, 0.0])
        assert g.rates[0] == pytest.approx(want, rel=1e-12)
    with pytest.raises(SetupError, match="stiffness_ref"):
        DepthAdmittance(r, q, n, 1.0, max_offset=1e-3, max_rate=1e-2, stiffness_ref=-1.0)


def test_depth_admittance_starts_from_a_carried_offset():
    """offset0: the run starts at q0 + g_0 offset0 (the tip offset0 along the normal, a
    finite-difference check through the forward kinematics), reset() returns there, the
    first command moves it by at most one tick's acceleration, and an offset0 outside
    [0, max_offset] is refused."""
    from robots.load import load_robot
    r = load_robot("dvrk_psm")
    T, o0 = 1e-3, 4e-4
    q = np.repeat(r.q_home[None], 20, axis=0)
    n = -r.fk(r.q_home)[:3, 2]
    g = DepthAdmittance(r, q, n, f_target=1.0, max_offset=1e-3, max_rate=5e-3, period=T,
                        max_accel=2.0, offset0=o0)
    q_start = g.start(q[0])
    np.testing.assert_allclose(r.fk(q_start)[:3, 3] - r.fk(q[0])[:3, 3], o0 * n, atol=1e-9)
    on_target = np.r_[1.0 * n, 0.0, 0.0, 0.0]          # at the target: the offset stays
    for k in range(5):
        g.command(k, q[k], on_target)
    np.testing.assert_allclose(g.offsets, o0, atol=1e-15)
    g.reset()
    assert g.offset == o0 and g.rate == 0.0
    qc = g.command(0, q[0], np.r_[50.0 * n, 0.0, 0.0, 0.0])
    assert abs(g.offset - o0) <= 2.0 * T * T * (1 + 1e-9)
    np.testing.assert_allclose(qc, q_start + g.g[0] * (g.offset - o0), atol=1e-12)
    for bad in (-1e-6, 1.1e-3, float("nan")):
        with pytest.raises(SetupError, match="offset0"):
            DepthAdmittance(r, q, n, 1.0, max_offset=1e-3, max_rate=5e-3, offset0=bad)
