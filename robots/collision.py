"""Signed distances between robot links and the scene, their joint Jacobians, and the
distance-velocity damper that keeps them above a safety margin in the IK QP.

Frames: everything in the robot base frame (Pinocchio's world). Distances come from
coal (through Pinocchio's GeometryModel) between the robot's collision geometries
(capsules / convex hulls) and fixed scene obstacles (attached to the universe joint).

The damper (Faverjon & Tournassoux 1987; the discrete form used by mink) limits the
joint step ``dq`` so that for every pair ``i`` closer than the influence distance
``d_i``::

    J_d dq >= -gain * (d - d_s)          <=>      -J_d dq <= gain * (d - d_s)

with ``J_d = dd/dq`` and ``d_s`` the safety margin. In velocity form this is
``d_dot >= -xi (d - d_s) / (d_i - d_s)`` with ``xi = gain (d_i - d_s) / dt``: the
distance may shrink at most by a fraction ``gain`` of its slack per step, so it
approaches ``d_s`` exponentially and never crosses it (to first order).
"""
from __future__ import annotations

import math
from operator import mul, sub
from typing import Sequence

import numpy as np
import pinocchio as pin

from .errors import CollisionError, ModelError
from .robot import Robot

__all__ = ["DistanceModel", "CollisionBarrier"]


class DistanceModel:
    """Signed distances d (m) between robot collision geometries and fixed scene bodies, and dd/dq.

    Parameters
    ----------
    robot : the Robot (its ``collision_model`` geometries are the robot side).
    bodies : fixed bodies in the base frame, objects with ``name``, ``geometry``
        (coal.CollisionGeometry) and ``pose`` (4x4), e.g. ``robots.scene.Obstacle``.
    pairs : (robot geometry index, body index) pairs; default every robot geometry
        not fixed to the base against every body.

    ``compute(q)`` returns ``(d (m,), J (m, nq))`` with ``J = dd/dq`` of the robot's
    joint vector (through ``robot.pin_q_jacobian`` for coupled/continuum robots).
    The brute-force reference it is tested against is ``tests/robots/scene_reference.py``.
    ``speed_bounds`` (m, nq) and ``tip_reach`` (m,) bound how fast each distance can
    change (see ``CollisionBarrier``).
    """

    def __init__(self, robot: Robot, bodies: Sequence = (),
                 pairs: Sequence[tuple[int, int]] | None = None,
                 gjk_tolerance: float = 1e-6) -> None:
        self.robot = robot
        gm = pin.GeometryModel()
        robot_geoms = list(robot.collision_model.geometryObjects)
        for go in robot_geoms:
            gm.addGeometryObject(pin.GeometryObject(go))
        n_robot = len(robot_geoms)
        bodies = list(bodies)
        for b in bodies:
            T = np.asarray(b.pose, dtype=float)
            if T.shape != (4, 4) or not np.all(np.isfinite(T)):
                raise ModelError(f"body {b.name!r}: pose must be a finite 4x4 matrix, got shape {T.shape}")
            gm.addGeometryObject(pin.GeometryObject(f"scene/{b.name}", 0, 0, pin.SE3(T[:3, :3], T[:3, 3]),
                                                    b.geometry))
        if pairs is None:
            pairs = [(i, j) for i, g in enumerate(robot_geoms) if g.parentJoint > 0 for j in range(len(bodies))]
        pairs = [(int(i), int(j)) for i, j in pairs]
        for i, j in pairs:
            if not (0 <= i < n_robot and 0 <= j < len(bodies)):
                raise ModelError(f"collision pair ({i}, {j}): need robot geometry index < {n_robot} "
                                 f"and body index < {len(bodies)}")
            gm.addCollisionPair(pin.CollisionPair(i, n_robot + j))
        self.geom_model = gm
        self.geom_data = pin.GeometryData(gm)
        for req in self.geom_data.distanceRequests:
            req.enable_signed_distance = True
            req.gjk_tolerance = gjk_tolerance
        self.data = robot.model.createData()
        self.pairs = tuple(pairs)
        self.pair_names: tuple[tuple[str, str], ...] = tuple(
            (robot_geoms[i].name, bodies[j].name) for i, j in pairs)
        m, model = len(pairs), robot.model
        # mask[k, c] = 1 when velocity column c moves pair k's robot geometry.
        self._mask = np.zeros((m, model.nv))
        for k, (i, _) in enumerate(pairs):
            j = robot_geoms[i].parentJoint
            while j > 0:
                jm = model.joints[j]
                self._mask[k, jm.idx_v:jm.idx_v + jm.nv] = 1.0
                j = model.parents[j]
        self._rigid = type(robot).pin_q_jacobian is Robot.pin_q_jacobian and model.nv == robot.nq
        geoms = [robot_geoms[i] for i, _ in pairs]
        self.speed_bounds = self._speed_bounds(robot, geoms)
        self.tip_reach = self._tip_reach(robot, geoms)
        # Live references to the C++ results (iterating the bound vector copies them).
        self._results = [self.geom_data.distanceResults[k] for k in range(m)]
        self._witness = np.zeros((m, 6))      # per pair -[n, p x n] (see jacobian)

    def _speed_bounds(self, robot: Robot, geoms: list) -> np.ndarray:
        """(m, nq) bounds on |dp/dq_j| over all configurations, p any point of pair k's robot geometry.

        m/rad for a revolute joint j (the distance from its axis is at most the distance
        from its origin: the link lengths to the geometry's joint plus the geometry's
        bounding sphere), 1 for a prismatic one, 0 for joints not moving the geometry;
        +inf where no such bound holds (coupled/continuum robots, other joint types).
        """
        model = robot.model
        S = np.zeros((len(geoms), robot.nq))
        if not (self._rigid and model.nq == robot.nq):
            S[:] = np.inf
            return S
        # Longest reach of each joint's origin from its parent's (a prismatic joint adds its travel).
        hop = np.zeros(model.njoints)
        for j in range(1, model.njoints):
            hop[j] = np.linalg.norm(model.jointPlacements[j].translation)
            if _joint_kind(model.joints[j]) == "prismatic":
                i = model.joints[j].idx_q
                hop[j] += max(abs(robot.q_min[i]), abs(robot.q_max[i]))
        for k, go in enumerate(geoms):
            centre, radius = _bounding_sphere(go)
            reach = np.linalg.norm(centre) + radius
            j = go.parentJoint
            while j > 0:
                jm = model.joints[j]
                kind = _joint_kind(jm)
                S[k, jm.idx_v] = 1.0 if kind == "prismatic" else reach if kind == "revolute" else np.inf
                reach += hop[j]
                j = model.parents[j]
        return S

    def _tip_reach(self, robot: Robot, geoms: list) -> np.ndarray:
        """(m,) largest distance (m) from the tip point of pair k's robot geometry when that
        geometry is fixed to the tip frame's joint, else +inf (rigid robots only)."""
        R = np.full(len(geoms), np.inf)
        if self._rigid and robot.model.nq == robot.nq:
            tip = robot.model.frames[robot.tip_id]
            for k, go in enumerate(geoms):
                if go.parentJoint == tip.parentJoint:
                    centre, radius = _bounding_sphere(go)
                    R[k] = np.linalg.norm(centre - tip.placement.translation) + radius
        return R

    @classmethod
    def from_scene(cls, robot: Robot, scene, **kw) -> "DistanceModel":
        """The pairs of ``scene.collision_pairs(robot)`` against ``scene.bodies``."""
        return cls(robot, scene.bodies, [tuple(p) for p in scene.collision_pairs(robot)], **kw)

    @property
    def n_pairs(self) -> int:
        """Number of distance pairs."""
        return len(self.pair_names)

    def distances(self, q: np.ndarray) -> np.ndarray:
        """Signed distances (m) of every pair at joint vector q (negative = penetration)."""
        pin.computeDistances(self.robot.model, self.data, self.geom_model, self.geom_data,
                             self.robot.pin_q(q))
        return np.array([r.min_distance for r in self._results])

    def kinematics(self, q: np.ndarray) -> None:
        """Forward kinematics and world joint Jacobians of ``robot.pin_q(q)`` into ``self.data``."""
        pin.computeJointJacobians(self.robot.model, self.data, self.robot.pin_q(q))

    def raw_distances(self, pairs: Sequence[int] | None = None) -> list[float]:
        """Distances (m) of every pair, or of ``pairs`` only (in that order), for the kinematics
        last computed by ``kinematics``."""
        pin.updateGeometryPlacements(self.robot.model, self.data, self.geom_model, self.geom_data)
        if pairs is None:
            pin.computeDistances(self.geom_model, self.geom_data)
            return [r.min_distance for r in self._results]
        return [pin.computeDistance(self.geom_model, self.geom_data, k).min_distance for k in pairs]

    def jacobian(self, q: np.ndarray, rows: Sequence[int], out: np.ndarray | None = None) -> np.ndarray:
        """dd/dq (m, nq) of the pairs in ``rows`` for the last ``raw_distances`` call; other rows 0.

        Written into ``out`` when given.
        """
        res = self._results
        W = self._witness
        W.fill(0.0)
        # coal: p2 - p1 = d n (n from robot to body), so dd/dq = -n . v(p1) for the robot
        # witness point p1; with the world-frame Jacobian (spatial velocity at the world
        # origin, v(p) = v + w x p): -n . v(p) = -[n, p x n] @ J_world.
        for k in rows:
            r = res[k]
            nx, ny, nz = r.normal.tolist()      # tolist: 3x cheaper than unpacking
            px, py, pz = r.getNearestPoint1().tolist()
            W[k] = (-nx, -ny, -nz, pz * ny - py * nz, px * nz - pz * nx, py * nx - px * ny)
        if self._rigid:
            J = np.dot(W, self.data.J) if out is None else np.dot(W, self.data.J, out=out)
            J *= self._mask
            return J
        return np.matmul((W @ self.data.J) * self._mask, self.robot.pin_q_jacobian(q), out=out)

    def compute(self, q: np.ndarray) -> tuple[np.ndarray, np.ndarray]:
        """Signed distances d (m,) and their Jacobian dd/dq (m, nq) at q."""
        self.kinematics(q)
        d = np.array(self.raw_distances())
        return d, self.jacobian(q, range(self.n_pairs))


def _bounding_sphere(geometry_object) -> tuple[np.ndarray, float]:
    """(centre (3,) in the parent joint's frame, radius) bounding a geometry object (m)."""
    g = geometry_object.geometry
    g.computeLocalAABB()
    return geometry_object.placement.act(g.aabb_center), float(g.aabb_radius)


def _joint_kind(joint) -> str:
    """"revolute", "prismatic" or "other" for a Pinocchio joint model (one velocity, axis-type joints)."""
    name = joint.shortname()      # JointModelRZ, JointModelRUBX, JointModelRevoluteUnaligned, JointModelPY, ...
    if name.startswith("JointModelR") and joint.nv == 1:
        return "revolute"
    if name.startswith("JointModelP") and not name.startswith("JointModelPlanar"):
        return "prismatic"
    return "other"


class CollisionBarrier:
    """Distance-velocity damper rows ``G dq <= h`` for the IK QP.

    Parameters: ``margin`` d_s (m), ``influence`` d_i (m, pairs farther away give no
    row: their h is +inf), ``gain`` in (0, 1] (fraction of the slack d - d_s the
    distance may lose per step), ``max_step`` (nq,) the largest |dq_j| a step may take
    (v_max dt in the IK), or None. Shapes are fixed (one row per pair) so a solver can
    keep its sparsity pattern.

    Rows that no admissible step can violate are left out (the QP and its solution do
    not change). With ``max_step``, a pair's distance changes by at most
    ``reach_k = speed_bounds[k] @ max_step`` in one step, so pair k gets a row only below
    its activation distance ``min(d_i, d_s + reach_k / gain)``. For pairs fixed to the
    tip's body, ``fill`` given the tip Jacobian tightens reach_k to
    ``sum_j max_step_j (|J_lin[:, j]| + tip_reach_k)`` at the current q.

    Broad phase (rigid robots): coal evaluates a pair again only once its robot
    geometry may have moved far enough since its last evaluation to come within the
    activation distance (a distance changes no more than the geometry moves); the other
    pairs give no row. The motion is bounded by the joint travel ``sum_j w_j |dq_j|``
    (w the column maxima of ``speed_bounds``) and, for tip-body pairs given the tip
    pose, by the tip's own displacement ``|dp| + tip_reach_k |dR|_F / sqrt(2)``.
    """

    def __init__(self, distance_model: DistanceModel, margin: float = 0.005,
                 influence: float = 0.05, gain: float = 0.5, max_step: np.ndarray | None = None) -> None:
        if not (0.0 <= margin < influence):
            raise ValueError(f"need 0 <= margin < influence, got margin={margin}, influence={influence}")
        if not (0.0 < gain <= 1.0):
            raise ValueError(f"gain must lie in (0, 1], got {gain}")
        self.distance_model = distance_model
        self.margin = float(margin)
        self.influence = float(influence)
        self.gain = float(gain)
        m = distance_model.n_pairs
        act = np.full(m, self.influence)
        self._step: list[float] = []
        tip_pairs = [k for k, r in enumerate(distance_model.tip_reach) if np.isfinite(r)]
        self._reach = np.where(np.isfinite(distance_model.tip_reach), distance_model.tip_reach, 0.0).tolist()
        base = np.full(m, np.inf)            # tip-body pairs: activation before the tip's motion
        if max_step is not None:
            step = np.abs(np.asarray(max_step, dtype=float))
            # Joints that cannot move (max_step 0) add nothing, also where the bound is inf.
            reach = np.where(step > 0, distance_model.speed_bounds, 0.0) @ step
            act = np.minimum(act, self.margin + reach / self.gain)
            self._step = step.tolist()
            base = self.margin + distance_model.tip_reach * step.sum() / self.gain
        self.activation: list[float] = act.tolist()
        self._act = list(self.activation)    # this step's activation distances (m)
        # (pair, tip_reach, activation before the tip's motion, static activation)
        self._tip = [(k, self._reach[k], float(base[k]), self.activation[k]) for k in tip_pairs]
        self._others = [k for k in range(m) if k not in set(tip_pairs)]
        # Broad-phase state: the motion so far and at each pair's last evaluation.
        w = distance_model.speed_bounds.max(axis=0) if m else np.zeros(0)
        self._w: list[float] | None = w.tolist() if np.all(np.isfinite(w)) else None
        self._q_last: list[float] | None = None
        self._travel = 0.0                   # sum of w . |dq| over the q given to fill (m)
        self._T_last: tuple[list[float], list[float]] | None = None   # tip (R row-major, p)
        self._shift = self._turn = 0.0       # sums of |dp| (m) and |dR|_F / sqrt(2) of the tip pose
        self._d: list[float] = [np.inf] * m  # distance at each pair's last evaluation (m)
        self._t_eval = [0.0] * m             # travel then
        self._t_next = [0.0] * m             # travel that may bring a pair within self.activation
        self._others_next = 0.0              # the smallest t_next of the other (non tip-body) pairs
        self._tip_slack = [0.0] * m          # d + shift + turn * tip_reach then (tip-body pairs)
        self._tip_known = False              # the tip's motion since those evaluations is bounded
        self._cleared: tuple[np.ndarray, ...] = ()    # (G, h) the last fill left without rows

    @property
    def n_rows(self) -> int:
        """Number of rows (one per pair)."""
        return self.distance_model.n_pairs

    def rows(self, q: np.ndarray) -> tuple[np.ndarray, np.ndarray]:
        """(G (m, nq), h (m,)) with G dq <= h; inactive pairs have G = 0, h = +inf."""
        G = np.zeros((self.n_rows, self.distance_model.robot.nq))
        h = np.empty(self.n_rows)
        self.fill(q, G, h)
        return G, h

    def fill(self, q: np.ndarray, G: np.ndarray, h: np.ndarray, kinematics: bool = True,
             inf: float = np.inf, tip_pose: np.ndarray | Sequence[Sequence[float]] | None = None,
             tip_jacobian: np.ndarray | None = None, ql: list[float] | None = None) -> int:
        """Write the rows into G (m, nq) and h (m,) in place (h = ``inf`` for inactive pairs);
        returns the number of pairs with a row.

        ``kinematics=False`` reuses the kinematics already computed into
        ``distance_model.data`` for this q (the IK shares one pass with the tip task).
        ``tip_pose`` (4x4, an array or its ``tolist()``) and ``tip_jacobian`` (6, nq)
        [linear; angular] at q serve the pairs on the tip's body (broad phase, activation
        distances). G and h left without rows by the previous call are not rewritten when
        passed again without rows (the caller must not change them in between). ``ql``: q as
        a list of floats, when the caller has it.
        """
        dm = self.distance_model
        if kinematics:
            dm.kinematics(q)
        need, act = self._broad_phase(q.tolist() if ql is None else ql, tip_pose, tip_jacobian)
        m, d = self.n_rows, self._d
        if len(need) > m // 2:              # coal once for all pairs, else pair by pair
            need = range(m)
        if need:
            t, s, u = self._travel, self._shift, self._turn
            static, reach = self.activation, self._reach
            others_seen = False
            for k, dk in zip(need, dm.raw_distances(None if len(need) == m else need)):
                d[k] = dk
                self._t_eval[k] = t
                self._t_next[k] = t + dk - static[k]
                self._tip_slack[k] = dk + s + u * reach[k]
                others_seen = others_seen or not reach[k]
            if others_seen and self._others:
                self._others_next = min([self._t_next[k] for k in self._others])
        rows = [k for k in need if d[k] < act[k]]
        if rows:
            g, d_s = self.gain, self.margin
            h.fill(inf)
            for k in rows:
                h[k] = g * (d[k] - d_s)
            dm.jacobian(q, rows, out=G)
            np.negative(G, out=G)
            self._cleared = ()
        elif not (self._cleared and self._cleared[0] is G and self._cleared[1] is h):
            G.fill(0.0)
            h.fill(inf)
            self._cleared = (G, h)
        return len(rows)

    def _broad_phase(self, ql: list[float], tip_pose: np.ndarray | Sequence[Sequence[float]] | None,
                     tip_jacobian: np.ndarray | None) -> tuple[list[int], list[float]]:
        """The pairs whose distance may now be below this step's activation distance, and those
        distances (m): every pair on the first call."""
        w, q_last = self._w, self._q_last
        self._q_last = ql
        if w is None or q_last is None:
            need = list(self._others)
        else:
            self._travel = t = self._travel + sum(map(mul, w, map(abs, map(sub, ql, q_last))))
            need = [k for k in self._others if t >= self._t_next[k]] if t >= self._others_next else []
        act = self._act
        if not self._tip:
            return need, act
        # Tip-body pairs. Activation: the tip point moves at most sum_j max_step_j |J_lin[:, j]|
        # in this step. Distance: |x' - x| <= |dp| + |(R' - R) c| <= |dp| + |dR|_F |c| / sqrt(2)
        # for x = p + R c since their last evaluation (when the tip pose is known throughout).
        tip = np.inf
        if tip_jacobian is not None and self._step:
            jx, jy, jz = tip_jacobian[:3].tolist()
            tip = sum(map(mul, self._step, map(math.hypot, jx, jy, jz))) / self.gain
        known = False
        if tip_pose is not None:
            (r0, r1, r2, x), (r3, r4, r5, y), (r6, r7, r8, z), _ = (
                tip_pose.tolist() if isinstance(tip_pose, np.ndarray) else tip_pose)
            T_last, self._T_last = self._T_last, ([r0, r1, r2, r3, r4, r5, r6, r7, r8], [x, y, z])
            if T_last is not None and self._tip_known:
                self._shift += math.dist(self._T_last[1], T_last[1])
                self._turn += math.dist(self._T_last[0], T_last[0]) / math.sqrt(2.0)
                known = True
        else:
            self._T_last = None
        s, u, slack = self._shift, self._turn, self._tip_slack
        for k, r, base, top in self._tip:
            a = base + tip
            act[k] = a = a if a < top else top
            if not known or slack[k] - s - u * r < a:
                need.append(k)
        # Every tip-body pair is evaluated when the motion was unknown, so it is known from here on.
        self._tip_known = tip_pose is not None
        return need, act

    @property
    def last_distances(self) -> np.ndarray:
        """Pair distances (m) at the q of the last ``fill`` / ``rows`` (+inf before the first).

        Exact for the pairs evaluated there (every pair within its activation distance);
        for the others the broad phase's lower bound (at least the activation distance).
        """
        t = self._travel
        d = [dk - (t - tk) for dk, tk in zip(self._d, self._t_eval)]
        if self._tip_known:
            s, u = self._shift, self._turn
            for k, r, _, _ in self._tip:
                d[k] = max(d[k], self._tip_slack[k] - s - u * r)
        return np.array(d)

    def check(self, q: np.ndarray, where: str = "") -> float:
        """Minimum distance at q; raises CollisionError if below the margin."""
        d = self.distance_model.distances(q)
        k = int(np.argmin(d)) if d.size else -1
        if d.size and d[k] < self.margin - 1e-9:
            a, b = self.distance_model.pair_names[k]
            raise CollisionError(f"{where}distance {a!r}-{b!r} is {d[k] * 1e3:.2f} mm, below the safety "
                                 f"margin {self.margin * 1e3:.2f} mm: move the target away from the obstacle "
                                 f"or lower the margin")
        return float(d[k]) if d.size else np.inf
