"""Constant-curvature continuum kinematics: closed forms, arc geometry, Jacobians, actuation."""
import numpy as np
import pinocchio as pin
import pytest
from scipy.integrate import quad

from robots import continuum as cc
from robots.errors import JointLimitError, ModelError

L = 0.025
RNG_SEED = 7


def rz(t):
    c, s = np.cos(t), np.sin(t)
    return np.array([[c, -s, 0], [s, c, 0], [0, 0, 1.0]])


def ry(t):
    c, s = np.cos(t), np.sin(t)
    return np.array([[c, 0, s], [0, 1, 0], [-s, 0, c]])


def simaan_pose(theta_L, delta, length):
    """REFERENCE section 7 closed form, written independently of the module."""
    t0 = np.pi / 2
    p = length / (theta_L - t0) * np.array([np.cos(delta) * (np.sin(theta_L) - 1),
                                            -np.sin(delta) * (np.sin(theta_L) - 1),
                                            -np.cos(theta_L)])
    R = rz(-delta) @ ry(t0 - theta_L) @ rz(delta)
    return p, R


def fd_jacobian(pose_fn, x, h=1e-6):
    """Central-difference LOCAL_WORLD_ALIGNED Jacobian of a 4x4 pose function of x."""
    x = np.asarray(x, float)
    J = np.zeros((6, x.size))
    for i in range(x.size):
        e = np.zeros_like(x)
        e[i] = h
        Tp, Tm = pose_fn(x + e), pose_fn(x - e)
        J[:3, i] = (Tp[:3, 3] - Tm[:3, 3]) / (2 * h)
        J[3:, i] = pin.log3(Tp[:3, :3] @ Tm[:3, :3].T) / (2 * h)
    return J


def to_frame(J_lwa, T, frame):
    R, p = T[:3, :3], T[:3, 3]
    if frame == "local":
        return np.vstack([R.T @ J_lwa[:3], R.T @ J_lwa[3:]])
    if frame == "world":
        return np.vstack([J_lwa[:3] - np.cross(J_lwa[3:].T, p).T, J_lwa[3:]])
    return J_lwa


AB_CASES = [np.zeros(2), np.array([1e-9, -2e-9]), np.array([3e-7, 1e-7]),
            np.array([1e-4, -2e-4]), np.array([0.0316, 0.0]), np.array([0.0, 0.0317]),
            np.array([0.02, 0.025]), np.array([0.3, -0.2]), np.array([-1.0, 0.9]),
            np.array([1.4, 0.0]), np.array([0.0, -1.4])]


# ------------------------------------------------------------------ closed forms
def test_straight_pose():
    T = cc.segment_pose(np.zeros(2), L)
    np.testing.assert_allclose(T[:3, 3], [0, 0, L], atol=1e-15)
    np.testing.assert_allclose(T[:3, :3], np.eye(3), atol=1e-15)


def test_pose_matches_simaan_closed_form():
    rng = np.random.default_rng(RNG_SEED)
    for _ in range(200):
        phi = rng.uniform(1e-3, 1.5)
        delta = rng.uniform(-np.pi, np.pi)
        theta_L = np.pi / 2 - phi
        p, R = simaan_pose(theta_L, delta, L)
        T = cc.segment_pose(cc.psi_to_ab(theta_L, delta), L)
        np.testing.assert_allclose(T[:3, 3], p, atol=1e-15)
        np.testing.assert_allclose(T[:3, :3], R, atol=1e-14)
        tl, d = cc.ab_to_psi(cc.psi_to_ab(theta_L, delta))
        assert tl == pytest.approx(theta_L) and np.cos(d - delta) == pytest.approx(1.0)


def test_pose_is_the_exponential_of_a_constant_twist():
    """Independent reference: Pinocchio's exp6 of (v = L e_z, w = (b, a, 0))."""
    for ab in AB_CASES:
        M = pin.exp6(pin.Motion(np.array([0, 0, L]), np.array([ab[1], ab[0], 0.0])))
        np.testing.assert_allclose(cc.segment_pose(ab, L), M.homogeneous, atol=1e-15)


#: Bending angles phi for the closed forms vs Pinocchio: 0, small (series branch, both sides of
#: its switch at phi^2 = 1e-3), large, and pi (a half turn).
PHI_CASES = [0.0, 1e-12, 1e-8, 1e-4, np.sqrt(cc._S_SERIES) * (1 - 1e-6), np.sqrt(cc._S_SERIES) * (1 + 1e-6),
             0.5, 1.4, np.pi - 1e-6, np.pi]


@pytest.mark.parametrize("phi", PHI_CASES)
@pytest.mark.parametrize("delta", [0.0, 0.9, -2.4])
def test_rotation_closed_form_matches_pin_exp3_and_jexp3(phi, delta):
    """The hand-written exp (R = I + c0 K + c1 K^2, kept: irep fk runs in the servo tick, 5 us
    against 17 us through pin.exp3 and SE3 products) and its left Jacobian (angular rows of the
    segment Jacobian, base axes) against Pinocchio's exp3 and Jexp3 at 0, small angles and pi."""
    a, b = phi * np.cos(delta), phi * np.sin(delta)
    w = np.array([b, a, 0.0])
    T = cc.segment_pose(np.array([a, b]), L)
    np.testing.assert_allclose(T[:3, :3], pin.exp3(w), atol=1e-15)
    dw = np.array([[0.0, 1.0], [1.0, 0.0], [0.0, 0.0]])          # d w / d(a, b)
    J_left = pin.Jexp3(-w)                                         # left Jacobian Jl(w) = Jr(-w)
    np.testing.assert_allclose(cc.segment_jacobian(np.array([a, b]), L)[3:], J_left @ dw, atol=1e-12)


@pytest.mark.parametrize("delta", [0.0, 0.7, -2.1])
def test_quarter_turn_arc_by_integrating_the_tangent(delta):
    """A 90 degree bend: tip = integral of the unit tangent of a circle of radius rho."""
    phi = np.pi / 2
    rho = L / phi
    u = np.array([np.cos(delta), -np.sin(delta), 0.0])  # bending direction (Simaan's sign)
    ez = np.array([0, 0, 1.0])

    def tangent(s, k):
        t = np.cos(s / rho) * ez + np.sin(s / rho) * u
        return t[k]

    p_int = np.array([quad(tangent, 0.0, L, args=(k,), epsabs=1e-14)[0] for k in range(3)])
    T = cc.segment_pose(cc.psi_to_ab(np.pi / 2 - phi, delta), L)
    np.testing.assert_allclose(T[:3, 3], p_int, atol=1e-12)
    np.testing.assert_allclose(T[:3, 3], rho * u + rho * ez, atol=1e-15)
    np.testing.assert_allclose(T[:3, 2], u, atol=1e-15)        # tip tangent along u
    assert np.linalg.norm(T[:3, 3]) == pytest.approx(2 * rho * np.sin(phi / 2))  # chord


def test_backbone_is_a_circular_arc_of_unit_speed():
    """Sub-arcs p(s) = pose(ab s / L, s): unit speed and constant curvature phi / L."""
    ab = np.array([0.6, -0.8])
    phi = np.hypot(*ab)
    for s in np.linspace(0.2, 0.8, 4) * L:
        h = 1e-6
        p = [cc.segment_pose(ab * t / L, t)[:3, 3] for t in (s - h, s, s + h)]
        v = (p[2] - p[0]) / (2 * h)
        h = 1e-4
        p = [cc.segment_pose(ab * t / L, t)[:3, 3] for t in (s - h, s, s + h)]
        acc = (p[2] - 2 * p[1] + p[0]) / h ** 2
        assert np.linalg.norm(v) == pytest.approx(1.0, abs=1e-8)
        assert np.linalg.norm(acc) == pytest.approx(phi / L, rel=1e-4)


def test_coefficients_continuous_across_the_series_switch():
    s0 = cc._S_SERIES
    lo = np.array(cc._coeffs(s0 * (1 - 1e-12)))
    hi = np.array(cc._coeffs(s0 * (1 + 1e-12)))
    np.testing.assert_allclose(lo, hi, atol=1e-11)


# ------------------------------------------------------------------ Jacobians
@pytest.mark.parametrize("frame", cc.FRAMES)
@pytest.mark.parametrize("k", range(len(AB_CASES)))
def test_segment_jacobian_vs_finite_differences(frame, k):
    ab = AB_CASES[k]
    J = cc.segment_jacobian(ab, L, frame)
    Jfd = to_frame(fd_jacobian(lambda x: cc.segment_pose(x, L), ab), cc.segment_pose(ab, L), frame)
    np.testing.assert_allclose(J, Jfd, atol=1e-8)  # brief: 1e-6


def test_segment_jacobian_matches_pinocchio_jexp6():
    """Body Jacobian = Jexp6 (right Jacobian of SE(3) exp) times d twist / d(a, b)."""
    dxi = np.zeros((6, 2))
    dxi[3, 1] = dxi[4, 0] = 1.0
    for ab in AB_CASES:
        Jr = pin.Jexp6(pin.Motion(np.array([0, 0, L]), np.array([ab[1], ab[0], 0.0])))
        # Pinocchio's own small-angle branch is accurate to ~1e-11 here
        np.testing.assert_allclose(cc.segment_jacobian(ab, L, "local"), Jr @ dxi, atol=1e-10)


def test_straight_jacobian_closed_form():
    """At a = b = 0: dp/da = (L/2, 0, 0), dp/db = (0, -L/2, 0); omega = (b, a, 0) rates."""
    J = cc.segment_jacobian(np.zeros(2), L)
    np.testing.assert_allclose(J[:3], [[L / 2, 0], [0, -L / 2], [0, 0]], atol=1e-16)
    np.testing.assert_allclose(J[3:], [[0, 1], [1, 0], [0, 0]], atol=1e-16)


def test_bad_frame_and_bad_configuration():
    with pytest.raises(ValueError, match="frame must be one of"):
        cc.segment_jacobian(np.zeros(2), L, "body")
    with pytest.raises(JointLimitError, match="2 finite numbers"):
        cc.segment_pose(np.array([np.nan, 0.0]), L)
    with pytest.raises(JointLimitError, match="2 finite numbers"):
        cc.segment_pose(np.zeros(3), L)


# ------------------------------------------------------------------ actuation
def backbone_length_by_integration(chain, x, seg_index, sigma, r, n=4001):
    """Length of the backbone at angle sigma on radius r through segments 0..seg_index."""
    ab = np.asarray(x, float).reshape(-1, 2)
    off = np.array([r * np.cos(sigma), r * np.sin(sigma), 0.0, 1.0])
    pts, base = [], np.eye(4)
    for j in range(seg_index + 1):
        Lj = chain.segments[j].length
        for t in np.linspace(0.0, Lj, n):
            pts.append((base @ cc.segment_pose(ab[j] * t / Lj, t) @ off)[:3])
        base = base @ cc.segment_pose(ab[j], Lj)
    pts = np.array(pts)
    return float(np.sum(np.linalg.norm(np.diff(pts, axis=0), axis=1)))


def test_backbone_length_change_formula_and_geometry():
    rng = np.random.default_rng(RNG_SEED)
    r, n = 0.0018, 4
    seg = cc.ContinuumSegment(L, r, n, 0.3)
    for _ in range(20):
        phi, delta = rng.uniform(0.05, 1.4), rng.uniform(-np.pi, np.pi)
        tl = np.pi / 2 - phi
        ab = cc.psi_to_ab(tl, delta)
        q = seg.actuation(ab)
        sig = 0.3 + np.arange(n) * 2 * np.pi / n
        np.testing.assert_allclose(q, r * np.cos(delta + sig) * (tl - np.pi / 2), atol=1e-16)
        assert abs(q.sum()) < 1e-17                         # equally spaced: zero sum
        np.testing.assert_allclose(seg.actuation_jacobian() @ ab, q, atol=1e-17)  # linear
    # independent geometry: integrate the offset backbone curve along the arc
    chain = cc.ContinuumChain([seg])
    ab = np.array([0.7, -0.9])
    for i, s in enumerate(cc.backbone_angles(n, 0.3)):
        length = backbone_length_by_integration(chain, ab, 0, s, r)
        assert length - L == pytest.approx(seg.actuation(ab)[i], abs=1e-9)


def test_inner_backbone_shortens():
    """Bending towards backbone 1 (its angle sigma_1 = -delta in Simaan's sign) shortens it."""
    seg = cc.ContinuumSegment(L, 0.0018, 4)
    ab = cc.psi_to_ab(np.pi / 2 - 1.0, 0.0)  # bends towards +x, where backbone 1 sits
    q = seg.actuation(ab)
    assert q[0] == pytest.approx(-0.0018 * 1.0) and q[2] == pytest.approx(0.0018 * 1.0)
    assert q[1] == pytest.approx(0.0, abs=1e-18) and q[3] == pytest.approx(0.0, abs=1e-18)


def test_actuation_jacobians_vs_finite_differences():
    r, n, off = 0.0018, 4, 0.2
    ab = np.array([0.4, -0.3])
    h = 1e-6
    Jfd = np.column_stack([(cc.segment_actuation(ab + e, r, n, off) - cc.segment_actuation(ab - e, r, n, off)) / (2 * h)
                           for e in np.eye(2) * h])
    np.testing.assert_allclose(cc.segment_actuation_jacobian(r, n, off), Jfd, atol=1e-12)
    tl, d = 0.9, 1.1

    def q_psi(x):
        return cc.segment_actuation(cc.psi_to_ab(*x), r, n, off)

    x0 = np.array([tl, d])
    Jfd = np.column_stack([(q_psi(x0 + e) - q_psi(x0 - e)) / (2 * h) for e in np.eye(2) * h])
    np.testing.assert_allclose(cc.segment_actuation_jacobian_psi(tl, d, r, n, off), Jfd, atol=1e-10)


# ------------------------------------------------------------------ two segments
def make_chain():
    return cc.ContinuumChain([cc.ContinuumSegment(0.025, 0.0018, 4, 0.0),
                              cc.ContinuumSegment(0.020, 0.0018, 4, np.pi / 4)])


def test_chain_pose_is_product_of_segments():
    ch = make_chain()
    x = np.array([0.3, -0.5, 1.0, 0.2])
    T = cc.segment_pose(x[:2], 0.025) @ cc.segment_pose(x[2:], 0.020)
    np.testing.assert_allclose(ch.pose(x), T, atol=1e-16)
    np.testing.assert_allclose(ch.poses(x)[-1], T, atol=1e-16)
    np.testing.assert_allclose(ch.pose(np.zeros(4))[:3, 3], [0, 0, 0.045], atol=1e-16)


@pytest.mark.parametrize("frame", cc.FRAMES)
def test_chain_jacobian_vs_finite_differences(frame):
    ch = make_chain()
    tip = np.eye(4)
    tip[:3, 3] = [0.001, 0.0, 0.006]
    rng = np.random.default_rng(RNG_SEED)
    xs = [np.zeros(4), np.array([1e-8, 0, 0, -1e-8]), np.array([0.0, 0.0, 0.5, 0.5])]
    xs += [rng.uniform(-1.0, 1.0, 4) for _ in range(10)]
    for x in xs:
        T, J = ch.jacobian(x, tip, frame)
        np.testing.assert_allclose(T, ch.pose(x) @ tip, atol=1e-16)
        Jfd = to_frame(fd_jacobian(lambda y: ch.pose(y) @ tip, x), T, frame)
        np.testing.assert_allclose(J, Jfd, atol=1e-8)  # brief: 1e-6


def test_chain_actuation_block_lower_triangular_and_routed():
    ch = make_chain()
    A = ch.actuation_jacobian()
    assert A.shape == (8, 4)
    assert np.all(A[:4, 2:] == 0.0)                      # segment 1's backbones ignore segment 2
    assert np.abs(A[:4, :2]).max() > 0 and np.abs(A[4:, 2:]).max() > 0
    np.testing.assert_allclose(A[4:, :2], A[4:, 2:])     # segment 2's run through segment 1
    x = np.array([0.6, -0.4, -0.9, 0.5])
    q = ch.actuation(x)
    assert abs(q[:4].sum()) < 1e-17 and abs(q[4:].sum()) < 1e-17
    # independent geometry: integrate each backbone through the segments it spans
    for j, seg in enumerate(ch.segments):
        for i, s in enumerate(cc.backbone_angles(seg.n_backbones, seg.backbone_offset)):
            length = backbone_length_by_integration(ch, x, j, s, seg.pitch_radius, n=2001)
            nominal = sum(ch.segments[k].length for k in range(j + 1))
            assert length - nominal == pytest.approx(q[4 * j + i], abs=2e-9)


def test_bad_segment_parameters():
    with pytest.raises(ModelError, match="segment length"):
        cc.ContinuumSegment(-0.01, 0.0018)
    with pytest.raises(ModelError, match="pitch radius"):
        cc.ContinuumSegment(0.02, 0.0)
    with pytest.raises(ModelError, match="n_backbones >= 3"):
        cc.ContinuumSegment(0.02, 0.0018, 2)
    with pytest.raises(ModelError, match="at least one segment"):
        cc.ContinuumChain([])
    with pytest.raises(JointLimitError, match="4 finite numbers"):
        make_chain().pose(np.zeros(3))
