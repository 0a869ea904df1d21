"""Differential inverse kinematics as one small QP per step, the solver kept alive.

Per step, for the joint step dq (robot joint units)::

    min  sum_k w_k |A_k dq - b_k|^2 + damping |dq|^2
    s.t. lb <= dq <= ub                  joint position limits (q + dq in [q_min, q_max])
                                         and velocity limits |dq| <= v_max dt
         G dq <= h                       robot.config_constraints(q) (IREP discs) and
                                         collision dampers -J_d dq <= gain (d - d_s)

Tasks (``robots.tasks``): tip position, tool z axis along a target direction
(-surface normal for palpation), roll about it free (or lightly weighted when a
full 4x4 target is given), posture towards ``robot.q_home``, and damping. Their rows
sqrt(w_k) (A_k, b_k) are stacked into one (A, b), as mink stacks task Jacobians and
errors, so H = A^T A and f = -A^T b (the damping task adds damping * I to H).

Solver: DAQP (dual active set, dense) by default, OSQP as the option the design
card names. ``benchmarks/ik_step.py`` measured both kept alive on the UR5 step
(6 variables, 18 damper rows): DAQP solves the QP several times faster than an
updated OSQP (REFERENCE section 9: 9.5 us vs 42 us for a 6-variable box QP) and
returns the exact active-set solution instead of an ADMM approximation. Both solvers
are created once and updated per step.

Per-step cost (the UR5 step is ~100 us, most of it Python-to-C calls): one kinematics
pass serves the tip task and the dampers; the QP arrays are preallocated and refilled
in place (each task writes its slice; the tip tasks' rows come from one W J product and
constant rows are written once); coal evaluates only the pairs the broad phase cannot rule out, and only pairs
whose row could bind within v_max dt get one (``robots.collision.CollisionBarrier``);
none of this changes the QP's solution.

Frames: base frame of the robot for every target and Jacobian.
"""
from __future__ import annotations

import math

import numpy as np
import pinocchio as pin

from .collision import CollisionBarrier, DistanceModel
from .errors import CollisionError, UnreachableError
from .limits import ConfigLimit, JointPositionLimit, JointVelocityLimit, StepBox
from .robot import Robot
from .tasks import AxisTask, DampingTask, PositionTask, PostureTask, RollTask

__all__ = ["DiffIK", "solve_ik", "as_target", "DaqpSolver", "OsqpSolver"]

_INF = 1e30   # "no bound" for DAQP (and OSQP)


def as_target(target) -> tuple[np.ndarray, np.ndarray, np.ndarray | None]:
    """(p (3,), z (3,) unit, x (3,) or None) from a 4x4 pose or a (p, z_axis) pair (base frame, m)."""
    p, z, x = _parse_target(target)
    return p, np.array(z), x


def _parse_target(target) -> tuple[np.ndarray, tuple[float, float, float], np.ndarray | None]:
    """``as_target`` with the unit z axis as three floats."""
    if isinstance(target, np.ndarray) and target.shape == (4, 4):
        T = np.asarray(target, float)
        if not np.all(np.isfinite(T)):
            raise ValueError("IK target pose contains NaN/inf: pass a finite 4x4 pose")
        z0, z1, z2 = (T[:3, 2] / np.linalg.norm(T[:3, 2])).tolist()
        return T[:3, 3].copy(), (z0, z1, z2), T[:3, 0].copy()
    try:
        p, z = target
        p = np.asarray(p, dtype=float)
        z = np.asarray(z, dtype=float)
        if p.shape != (3,) or z.shape != (3,):
            p, z = p.reshape(3), z.reshape(3)
    except (TypeError, ValueError) as exc:
        raise ValueError(f"IK target must be a 4x4 pose or a (position (3,), z_axis (3,)) pair, "
                         f"got {type(target).__name__}") from exc
    z0, z1, z2 = z.tolist()
    p0, p1, p2 = p.tolist()
    nz = math.sqrt(z0 * z0 + z1 * z1 + z2 * z2)
    if not (nz > 1e-12 and math.isfinite(nz) and math.isfinite(p0 + p1 + p2)):
        raise ValueError(f"IK target must be finite with a non-zero z axis, got p={p}, z={z}")
    return p, (z0 / nz, z1 / nz, z2 / nz), None


class DaqpSolver:
    """DAQP workspace kept alive: ``setup`` once, then ``update`` + ``solve`` per step.

    DAQP's Model keeps pointers to the C-contiguous float64 arrays given to ``setup``
    (no copies). A caller that refills the same arrays in place (the IK does) therefore
    only tells DAQP that H and the rows changed: ``update(H=H, A=G)`` refactorises H and
    rebuilds DAQP's transformed problem from all five arrays, f and the bounds included
    (half the Python overhead of passing every array). New arrays or shapes go through
    ``setup`` again.
    """

    def __init__(self) -> None:
        import daqp
        self._model = daqp.Model()
        self._bound: tuple[np.ndarray, ...] = ()   # the arrays DAQP points to

    def solve(self, H: np.ndarray, f: np.ndarray, G: np.ndarray, lo: np.ndarray, hi: np.ndarray) -> np.ndarray | None:
        """min 0.5 x'Hx + f'x s.t. lo <= [x; G x] <= hi; None when infeasible."""
        b = self._bound
        if b and H is b[0] and f is b[1] and G is b[2] and lo is b[3] and hi is b[4]:
            self._model.update(H=H, A=G)
        else:
            self._model.setup(H, f, G, hi, lo)
            arrays = (H, f, G, lo, hi)
            in_place = all(a.dtype == np.float64 and a.flags.c_contiguous for a in arrays)
            self._bound = arrays if in_place else ()
        x, _, flag, _ = self._model.solve()
        return x if flag >= 1 else None


class OsqpSolver:
    """OSQP kept alive: created once with the dense sparsity pattern, then ``update`` + warm start."""

    def __init__(self, eps: float = 1e-7) -> None:
        self._prob = None
        self._eps = eps

    def solve(self, H, f, G, lo, hi):
        import osqp
        from scipy import sparse
        n = H.shape[0]
        A = np.vstack([np.eye(n), G])
        if self._prob is None or self._shape != A.shape:
            P = sparse.csc_matrix(np.triu(np.ones((n, n))))      # dense pattern, fixed
            Ac = sparse.csc_matrix(np.ones_like(A))
            P.data[:] = _triu_csc_data(H)
            Ac.data[:] = A.T.ravel()
            self._prob = osqp.OSQP()
            self._prob.setup(P, f, Ac, lo, hi, eps_abs=self._eps, eps_rel=self._eps, verbose=False,
                             polishing=False, warm_starting=True)
            self._shape = A.shape
        else:
            self._prob.update(q=f, l=lo, u=hi, Px=_triu_csc_data(H), Ax=A.T.ravel())
        res = self._prob.solve(raise_error=False)
        if res.info.status_val not in (1, 2):  # solved, solved inaccurate
            return None
        return res.x


def _triu_csc_data(H: np.ndarray) -> np.ndarray:
    """Upper-triangle entries of H in CSC order (column by column, rows 0..j)."""
    n = H.shape[0]
    return np.concatenate([H[:j + 1, j] for j in range(n)])


class DiffIK:
    """Streaming differential IK: one QP kept alive, ``step(q) -> dq`` towards the target.

    Parameters
    ----------
    robot : the Robot (through its interface only: fk, jacobian, limits, config_constraints).
    scene : a ``robots.scene.Scene`` (collision dampers on its pairs) or None.
    dt : step duration (s); velocity limits bound |dq| <= v_max dt. Default 1 / servo_rate.
    solver : "daqp" (default) or "osqp".
    position_weight, axis_weight, roll_weight, posture_weight, damping : cost weights
        (m^-2, rad^-2); roll is only tracked for 4x4 targets and when roll_weight > 0.
    gain : fraction of the task error removed per step (1 = Gauss-Newton).
    limit_margin : keep joints this far (rad or m) inside their limits.
    margin : collision safety distance d_s (m), default ``scene.margin``.
    influence : distance d_i (m) below which a pair gets a damper row.
    collision_gain : damper gain in (0, 1].

    The QP arrays are allocated once and filled in place every step: the cost as the
    stacked rows ``A dq ~ b`` of the tasks (``robots.tasks``), each writing
    ``sqrt(weight) * (A_k, b_k)`` into its slice: the tip tasks (position, axis, roll;
    roll's rows stay zero unless a 4x4 target uses it) through one product ``W J`` of
    their stacked factors, then posture and damping; ``H = A^T A`` and ``f = -A^T b``
    (the tasks return the residuals ``r = -b``, so ``f = A^T r``).
    The bounds are one (2, n + m) array whose rows are the lower and upper bounds of
    [dq; G dq].
    """

    def __init__(self, robot: Robot, scene=None, *, dt: float | None = None, solver: str = "daqp",
                 position_weight: float = 1.0, axis_weight: float = 0.01, roll_weight: float = 0.0,
                 posture_weight: float = 1e-6, damping: float = 1e-9, gain: float = 1.0,
                 limit_margin: float = 0.0, margin: float | None = None, influence: float = 0.05,
                 collision_gain: float = 0.5, distance_model: DistanceModel | None = None) -> None:
        self.robot = robot
        self.dt = 1.0 / robot.servo_rate if dt is None else float(dt)
        n = robot.nq
        self.position = PositionTask(weight=position_weight, gain=gain)
        self.axis = AxisTask(weight=axis_weight, gain=gain)
        self.roll = RollTask(weight=roll_weight, gain=gain)
        self.posture = PostureTask(robot.q_home, weight=posture_weight, gain=gain)
        self.damping = DampingTask(n, weight=damping)
        self.limit_margin = float(limit_margin)
        self.position_limit = JointPositionLimit(robot, margin=limit_margin)
        self.velocity_limit = JointVelocityLimit(robot, self.dt)
        self.step_box = StepBox(self.position_limit, self.velocity_limit)
        self.config_limit = ConfigLimit(robot)
        self.barrier: CollisionBarrier | None = None
        if scene is not None or distance_model is not None:
            dm = distance_model if distance_model is not None else DistanceModel.from_scene(robot, scene)
            d_s = (scene.margin if scene is not None else 0.005) if margin is None else float(margin)
            self.barrier = CollisionBarrier(dm, margin=d_s, influence=influence, gain=collision_gain,
                                            max_step=robot.v_max * self.dt)
        if solver == "daqp":
            self.solver = DaqpSolver()
        elif solver == "osqp":
            self.solver = OsqpSolver()
        else:
            raise ValueError(f"unknown QP solver {solver!r}: use 'daqp' or 'osqp'")
        self.solver_name = solver
        self._n = n
        # Cost rows [position 3; axis 3; roll 1 | posture n; damping n] and their residuals
        # r = -b, filled in place; the tip tasks' rows are W J with W their stacked (7, 6) factors.
        self._W = np.zeros((7, 6))
        self._W_rows = (self._W[:3], self._W[3:6], self._W[6:])
        self._A = np.zeros((7 + 2 * n, n))
        self._A_tip, self._A_post, self._A_damp = self._A[:7], self._A[7:7 + n], self._A[7 + n:]
        self._A_T = self._A.T
        self._r = np.zeros(len(self._A))
        self._H = np.zeros((n, n))
        self._f = np.zeros(n)
        # Constraints: config rows, then one damper row per collision pair.
        r = self.config_limit.n_rows
        m = r + (self.barrier.n_rows if self.barrier is not None else 0)
        self._G = np.zeros((max(m, 1), n))    # DAQP needs >= 1 general row: a zero row, no bounds
        self._bounds = np.empty((2, n + len(self._G)))
        self._bounds[0], self._bounds[1] = -_INF, _INF
        self._lo, self._hi = self._bounds[0], self._bounds[1]
        self._box = self._bounds[:, :n]
        self._G_barrier, self._h_barrier = self._G[r:], self._hi[n + r:]
        # Rigid robots (q = Pinocchio q): one kinematics pass serves the tip and the dampers.
        self._fast = (type(robot).fk is Robot.fk and type(robot).jacobian is Robot.jacobian
                      and type(robot).pin_q is Robot.pin_q and robot.model.nq == robot.nq)
        self._data = self.barrier.distance_model.data if self.barrier is not None else robot.model.createData()
        self._use_roll = False
        self.T: np.ndarray | None = None      # tip pose at the last step's q

    def set_posture_weight(self, weight: float) -> None:
        """Posture-task weight (rad^-2); 0 removes its bias on the task solution."""
        self.posture.weight = float(weight)

    # ------------------------------------------------------------------ targets
    def set_target(self, target) -> None:
        """Target: a 4x4 tip pose, or (p (3,), z_axis (3,)) in the base frame (m)."""
        p, z, x = _parse_target(target)
        self.position.target = p
        self.axis.target = np.array(z)
        use_roll = x is not None and self.roll.weight > 0
        if x is not None:
            self.roll.target = x
        if self._use_roll and not use_roll:
            self._W_rows[2][:] = 0.0         # an unused roll task keeps a zero row
        self._use_roll = use_roll

    def errors(self, q: np.ndarray) -> tuple[float, float]:
        """(tip position error (m), tool-axis angle error (rad)) at q."""
        T = self.robot.fk(q)
        return float(np.linalg.norm(self.position.error(T))), self.axis.angle(T)

    # ------------------------------------------------------------------ step
    def _pose_jacobian(self, q: np.ndarray) -> tuple[np.ndarray, np.ndarray]:
        """Tip pose (4x4) and Jacobian (6, nq); one shared kinematics pass for rigid robots."""
        rob = self.robot
        if self._fast:
            data = self._data
            pin.computeJointJacobians(rob.model, data, q)
            T = pin.updateFramePlacement(rob.model, data, rob.tip_id).homogeneous
            J = pin.getFrameJacobian(rob.model, data, rob.tip_id, pin.ReferenceFrame.LOCAL_WORLD_ALIGNED)
            return T, J
        if self.barrier is not None:
            self.barrier.distance_model.kinematics(q)
        return rob.fk(q).copy(), rob.jacobian(q)

    def _fill_cost(self, ql: list[float], Tl: list[list[float]], J: np.ndarray) -> None:
        """H = A^T A and f = A^T r (r = -b) of the stacked task rows at q (``ql``: q as a list; ``Tl``:
        the tip pose as nested lists; J the tip Jacobian), in place."""
        sqrt = math.sqrt
        W_p, W_a, W_r = self._W_rows
        pos, axis, roll, post, damp = self.position, self.axis, self.roll, self.posture, self.damping
        r = (pos.factor(Tl, W_p, sqrt(pos.weight)) + axis.factor(Tl, W_a, sqrt(axis.weight))
             + (roll.factor(Tl, W_r, sqrt(roll.weight)) if self._use_roll else [0.0]))
        np.dot(self._W, J, out=self._A_tip)
        r += post.fill(ql, Tl, J, self._A_post, sqrt(post.weight))
        r += damp.fill(ql, Tl, J, self._A_damp, sqrt(damp.weight))
        self._r[:] = r
        np.dot(self._A_T, self._A, out=self._H)      # np.dot: less call overhead than matmul here
        np.dot(self._r, self._A, out=self._f)

    def step(self, q: np.ndarray) -> np.ndarray:
        """Joint step dq (nq,) from q towards the target within all limits (q + dq is the next q).

        Raises CollisionError when the collision dampers and limits admit no step
        (the robot is already inside the margin and cannot back out within v_max dt).
        """
        q = np.asarray(q, dtype=float)
        ql = q.tolist()
        T, J = self._pose_jacobian(q)
        self.T = T
        Tl = T.tolist()
        self._fill_cost(ql, Tl, J)
        self.step_box.fill(q, ql, self._box)
        n, r = self._n, self.config_limit.n_rows
        G, lo, hi = self._G, self._lo, self._hi
        if r:
            G[:r], hi[n:n + r] = self.config_limit.rows(q)
        if self.barrier is not None:
            self.barrier.fill(q, self._G_barrier, self._h_barrier, kinematics=False, inf=_INF,
                              tip_pose=Tl, tip_jacobian=J, ql=ql)
        dq = self.solver.solve(self._H, self._f, G, lo, hi)
        if dq is None and self.barrier is not None:
            # Inside the margin and cannot recover at once: only forbid getting closer.
            np.maximum(self._h_barrier, 0.0, out=self._h_barrier)
            dq = self.solver.solve(self._H, self._f, G, lo, hi)
            if dq is None:
                k = int(np.argmin(self.barrier.last_distances))
                a, bname = self.barrier.distance_model.pair_names[k]
                raise CollisionError(f"IK step infeasible: {a!r}-{bname!r} at "
                                     f"{self.barrier.last_distances[k] * 1e3:.2f} mm (margin "
                                     f"{self.barrier.margin * 1e3:.2f} mm) and no step within the joint "
                                     f"limits backs out; start from a collision-free configuration")
        if dq is None:
            raise UnreachableError("IK QP infeasible at q = "
                                   f"{np.array2string(q, precision=4)}: the joint/configuration limits admit no "
                                   "step; start from a configuration within the limits")
        return dq

    @property
    def last_distances(self) -> np.ndarray:
        """Pair distances (m) at the last step's q (empty without a scene)."""
        return self.barrier.last_distances if self.barrier is not None else np.zeros(0)


def solve_ik(robot: Robot, scene, target, q0: np.ndarray | None = None, tol_pos: float = 1e-4,
             tol_ang: float = float(np.deg2rad(1.0)), max_iters: int = 200, ik: DiffIK | None = None,
             step_dt: float = 0.2, check_collision: bool = True, restarts: int = 0,
             rng: np.random.Generator | int | None = None, seeds: bool = True) -> np.ndarray:
    """Joint vector reaching ``target`` (4x4 pose or (p, z_axis), base frame) from ``q0``.

    Iterates ``DiffIK.step`` (Gauss-Newton steps within the joint limits, velocity
    limits as a trust region of v_max * step_dt, and collision dampers) until the
    tip is within ``tol_pos`` (m) and the tool axis within ``tol_ang`` (rad); roll
    about the tool axis is free. Pass a kept-alive ``ik`` to reuse its solver
    (then ``step_dt`` is ignored).

    ``restarts`` > 0: when an attempt stalls in a local minimum (joint limits, the
    redundancy), try again from up to ``restarts`` joint vectors drawn uniformly within
    the limits from ``rng`` (a Generator or seed), TRAC-IK's remedy; an attempt that
    others may follow is abandoned sooner (6 iterations without progress instead of 20).
    On the TRAC-IK protocol (benchmarks/ik_success.py, UR5) one seed solves ~73 % of
    random reachable poses and restarts ~99.8 %.

    ``seeds`` (default True): first try the robot's closed-form solutions
    (``robot.ik_seeds``, e.g. Hawkins' UR closed form in robots/ur_ik.py) nearest ``q0``
    first, so that a caller tracking a path stays on its branch; each is polished by the
    same DiffIK iterations and, with collision dampers, must keep the safety margin; a
    ``q0`` already on target (and keeping the margin) is returned as it is, so a move
    from there starts there. The numeric attempts above follow only when nothing
    qualifies (and are all there is for a robot without a closed form). The roll is kept
    from ``q0`` unless the kept-alive ``ik`` tracks the roll of a 4x4 target.

    Raises UnreachableError naming the target and the residual after ``max_iters`` per
    attempt or when progress stalls (on every attempt); CollisionError when the solution
    is closer to the scene than the margin.
    """
    if ik is None:
        ik = DiffIK(robot, scene, dt=step_dt)
    ik.set_target(target)
    q = np.array(robot.q_home if q0 is None else q0, dtype=float)
    if q.shape != (robot.nq,) or not np.all(np.isfinite(q)):
        raise ValueError(f"q0 must be {robot.nq} finite joint values, got {q0}")
    if int(restarts) != restarts or restarts < 0:
        raise ValueError(f"restarts must be a whole number >= 0, got {restarts!r}")
    gen = np.random.default_rng(rng) if restarts else None
    q = np.clip(q, robot.q_min, robot.q_max)
    w_post = ik.posture.weight
    try:
        if seeds and robot.ik_seeder is not None:
            q_seed = _seeded(robot, ik, q, tol_pos, tol_ang, max_iters, w_post)
            if q_seed is not None:
                return q_seed
        for attempt in range(int(restarts) + 1):
            if attempt:
                q = robot.q_min + (robot.q_max - robot.q_min) * gen.random(robot.nq)
            polish, give_up = (3, 6) if attempt < restarts else (10, 20)
            q, solved, e_p, e_a, it = _attempt(ik, q, tol_pos, tol_ang, max_iters, w_post, polish, give_up)
            if solved:
                if check_collision and ik.barrier is not None:
                    ik.barrier.check(q, where=f"IK solution for target p={np.round(ik.position.target, 4)}: ")
                return q
    finally:
        ik.set_posture_weight(w_post)
    tries = f" ({int(restarts) + 1} attempts)" if restarts else ""
    raise UnreachableError(
        f"IK cannot reach target p={np.round(ik.position.target, 5)} m, z={np.round(ik.axis.target, 4)}: "
        f"residual {e_p * 1e3:.3f} mm / {np.rad2deg(e_a):.2f} deg after {it + 1} iterations{tries} "
        f"(tolerance {tol_pos * 1e3:.3f} mm / {np.rad2deg(tol_ang):.2f} deg); the target is outside the "
        f"workspace, blocked by joint limits or obstacles: move it or start from a closer q0")


def _seeded(robot: Robot, ik: DiffIK, q0: np.ndarray, tol_pos: float, tol_ang: float, max_iters: int,
            w_post: float) -> np.ndarray | None:
    """solve_ik's closed-form stage: q0 itself when already on target and keeping the margin (a move
    from there starts there), else the first qualifying closed-form solution; None when none."""
    e_p, e_a = ik.errors(q0)
    if e_p <= tol_pos and e_a <= tol_ang and _keeps_margin(ik, q0):
        return q0
    return _from_seeds(robot, ik, q0, tol_pos, tol_ang, min(max_iters, 30), w_post)


def _from_seeds(robot: Robot, ik: DiffIK, q0: np.ndarray, tol_pos: float, tol_ang: float, max_iters: int,
                w_post: float) -> np.ndarray | None:
    """The first closed-form solution (nearest q0 first) that ``_attempt`` holds within tolerance and,
    with collision dampers, at least the safety margin from the scene; None when none does."""
    x = ik.roll.target if ik._use_roll else None
    for q in robot.ik_seeds(ik.position.target, ik.axis.target, q0, x, margin=ik.limit_margin):
        q, solved, _, _, _ = _attempt(ik, q, tol_pos, tol_ang, max_iters, w_post, 3, 6)
        if solved and _keeps_margin(ik, q):
            return q
    return None


def _keeps_margin(ik: DiffIK, q: np.ndarray) -> bool:
    """True without collision dampers or when every pair is at least their margin apart at q."""
    if ik.barrier is None:
        return True
    d = ik.barrier.distance_model.distances(q)
    return not d.size or float(d.min()) >= ik.barrier.margin - 1e-9


def _attempt(ik: DiffIK, q: np.ndarray, tol_pos: float, tol_ang: float, max_iters: int, w_post: float,
             polish_after: int, give_up_after: int) -> tuple[np.ndarray, bool, float, float, int]:
    """One local solve from q: (q, solved, position error m, axis error rad, last iteration).
    After `polish_after` iterations without progress the posture term (which biases the
    fixed point) is dropped; after `give_up_after` more the attempt ends."""
    ik.set_posture_weight(w_post)
    best = np.inf
    stall = 0
    e_p = e_a = np.inf
    polishing = False
    it = 0
    for it in range(max_iters):
        e_p, e_a = ik.errors(q)
        if e_p <= tol_pos and e_a <= tol_ang:
            return q, True, e_p, e_a, it
        score = e_p + 0.1 * e_a
        if score < best * 0.999:
            best, stall = score, 0
        else:
            stall += 1
            if stall >= polish_after and not polishing and w_post > 0:
                ik.set_posture_weight(0.0)
                polishing, stall = True, 0
            elif stall >= give_up_after:
                break
        q = q + ik.step(q)
    return q, False, e_p, e_a, it
