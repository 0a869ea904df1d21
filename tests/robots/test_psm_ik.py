"""dVRK PSM closed-form IK (robots/psm_ik.py): every solution reproduces the tip position and
tool axis (checked with Pinocchio's fk), the original joint vector comes first when it is
the seed, unreachable targets give none, a model that is not the PSM chain is refused,
and solve_ik starts from the nearest solution."""
import dataclasses

import numpy as np
import pinocchio as pin
import pytest

from robots.errors import ModelError
from robots.ik import solve_ik
from robots.load import load_robot
from robots.psm_ik import PSMClosedFormIK


@pytest.fixture(scope="module")
def psm():
    return load_robot("dvrk_psm")


def test_constants_are_the_dh_numbers(psm):
    ik = psm.ik_seeder
    # REFERENCE section 5: insertion offset 0.4318 - 0.4162, wrist link 9.1 mm, jaw tips 10.2 mm + the sphere
    assert (ik.s0, ik.a5, ik.L) == pytest.approx((0.4318 - 0.4162, 0.0091, 0.0102 + psm.tip_radius), abs=1e-12)


def test_every_solution_reproduces_the_tip_and_the_seed_comes_first(psm):
    rng = np.random.default_rng(4)
    nominal = 0.5 * (psm.q_min + psm.q_max)
    found = 0
    for q in psm.q_min + (psm.q_max - psm.q_min) * rng.random((150, 6)):
        T = psm.fk(q).copy()
        own = psm.ik_seeds(T[:3, 3], T[:3, 2], q)
        assert own and np.abs(own[0] - q).max() < 1e-9              # the seed's own wrist link gives q back
        sols = psm.ik_seeds(T[:3, 3], T[:3, 2], nominal)
        found += bool(sols)
        for s in own[1:] + sols:
            assert psm.within_limits(s)
            Ts = psm.fk(s)
            assert np.abs(Ts[:3, 3] - T[:3, 3]).max() < 1e-9 and np.abs(Ts[:3, 2] - T[:3, 2]).max() < 1e-9
        d = [np.sum((s - nominal) ** 2) for s in sols]
        assert d == sorted(d)
    assert found >= 140                                              # from the nominal seed: nearly all


def test_unreachable_targets_give_none(psm):
    up = np.array([0.0, 0.0, 1.0])
    assert psm.ik_seeds(np.array([0.0, 0.0, 0.3]), up, psm.q_home) == []     # above the RCM
    assert psm.ik_seeds(np.array([0.0, 0.0, -0.5]), -up, psm.q_home) == []   # beyond the insertion
    T = psm.fk(psm.q_home)
    assert psm.ik_seeds(T[:3, 3], T[:3, 2], psm.q_home, x=T[:3, 0]) == []    # roll tracked: the numeric IK's


def test_a_model_that_is_not_the_psm_chain_is_refused(psm):
    model = pin.Model(psm.model)
    model.jointPlacements[5] = model.jointPlacements[5] * pin.SE3(pin.exp3(np.array([0.0, 0.01, 0.0])), np.zeros(3))
    with pytest.raises(ModelError, match="not the PSM's RCM chain"):
        PSMClosedFormIK.from_robot(dataclasses.replace(psm, model=model))
    with pytest.raises(ModelError, match="not the PSM's RCM chain"):
        PSMClosedFormIK.from_robot(load_robot("ur5"))


def test_solve_ik_starts_from_the_nearest_solution(psm):
    q = np.array([0.4, -0.3, 0.15, 1.0, 0.5, -0.6])
    T = psm.fk(q).copy()
    q0 = q + np.array([0.02, -0.02, 0.005, 0.1, -0.05, 0.05])
    sol = solve_ik(psm, None, (T[:3, 3], T[:3, 2]), q0, tol_pos=1e-7, tol_ang=1e-7)
    assert np.allclose(sol, psm.ik_seeds(T[:3, 3], T[:3, 2], q0)[0], atol=1e-9)
    assert np.linalg.norm(psm.fk(sol)[:3, 3] - T[:3, 3]) < 1e-7
