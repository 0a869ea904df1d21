"""The robot interface every model implements (UR5, dVRK PSM, IREP).

Frames: `base` is the robot's base frame (the RCM for the dVRK PSM); the tool
frame `tip` sits at the centre of the palpation sphere with z along the tool axis,
pointing out of the tool (towards the tissue).
"""
from __future__ import annotations

import dataclasses
from dataclasses import dataclass, field

import numpy as np
import pinocchio as pin


@dataclass
class Robot:
    """A Pinocchio model plus the limits and tool data the planner needs.

    `q` is the robot's own joint vector (the order its controller reports). For
    rigid robots the Pinocchio configuration is `q` itself; a continuum robot
    overrides `pin_q` / `pin_q_jacobian` / `fk` / `jacobian` (surrogate model).

    Units: metres, radians, seconds. Limits are per joint of `q`:
    q_min, q_max (rad or m), v_max (/s), a_max (/s^2), j_max (/s^3).

    Per-robot palpation facts: `palpation_speed` (m/s) is the tip speed along the organ
    for continuous palpation, `probe_speed` (m/s) the approach and retract speed of a
    discrete probe, `max_depth` (m) the deepest indentation the planner asks for;
    `tip_radius` (m) the palpation sphere's radius, `force_cap` (N) the contact-force cap.
    """

    name: str
    model: pin.Model
    collision_model: pin.GeometryModel
    visual_model: pin.GeometryModel
    tip_frame: str
    joint_names: tuple[str, ...]
    q_min: np.ndarray
    q_max: np.ndarray
    v_max: np.ndarray
    a_max: np.ndarray
    j_max: np.ndarray
    q_home: np.ndarray
    servo_rate: float = 500.0      # Hz
    tip_radius: float = 0.003      # m, radius of the palpation sphere
    force_cap: float = 10.0        # N, safety cap on the contact force
    palpation_speed: float = 0.005  # m/s, tip speed along the organ (continuous palpation)
    probe_speed: float = 0.005     # m/s, approach and retract speed of a discrete probe
    max_depth: float = 0.003       # m, deepest indentation the planner asks for
    ik_seeder: object | None = field(default=None, repr=False)  # closed-form IK (e.g. robots.ur_ik), or None
    data: pin.Data = field(init=False, repr=False)
    collision_data: pin.GeometryData = field(init=False, repr=False)

    def __post_init__(self) -> None:
        self.data = self.model.createData()
        self.collision_data = pin.GeometryData(self.collision_model)
        self.tip_id = self.model.getFrameId(self.tip_frame)

    def thread_copy(self) -> "Robot":
        """The same robot (model, limits, tool data shared) with Pinocchio data of its own.

        `fk` and `jacobian` write the robot's Pinocchio data and then read it, so two
        threads calling them on one Robot can read each other's pose: give each thread
        that computes kinematics (a transport's tick thread, a planner) its own copy."""
        return dataclasses.replace(self)

    @property
    def nq(self) -> int:
        """Number of joints of `q`."""
        return len(self.joint_names)

    def pin_q(self, q: np.ndarray) -> np.ndarray:
        """Pinocchio configuration for joint vector `q` (identity for rigid robots)."""
        return np.asarray(q, dtype=float)

    def pin_q_jacobian(self, q: np.ndarray) -> np.ndarray:
        """d pin_q / d q, shape (model.nv, nq) (identity for rigid robots)."""
        return np.eye(self.model.nv, self.nq)

    def fk(self, q: np.ndarray) -> np.ndarray:
        """4x4 pose of the tip frame in the base frame."""
        pin.framesForwardKinematics(self.model, self.data, self.pin_q(q))
        return self.data.oMf[self.tip_id].homogeneous

    def jacobian(self, q: np.ndarray) -> np.ndarray:
        """(6, nq) tip Jacobian [linear; angular] in base-frame axes (LOCAL_WORLD_ALIGNED)."""
        qp = self.pin_q(q)
        J = pin.computeFrameJacobian(self.model, self.data, qp, self.tip_id,
                                     pin.ReferenceFrame.LOCAL_WORLD_ALIGNED)
        return J @ self.pin_q_jacobian(q)

    def within_limits(self, q: np.ndarray, tol: float = 1e-9) -> bool:
        """True when every joint of `q` lies within [q_min - tol, q_max + tol]."""
        q = np.asarray(q, dtype=float)
        return bool(np.all(q >= self.q_min - tol) and np.all(q <= self.q_max + tol))

    def ik_seeds(self, p: np.ndarray, z: np.ndarray, q0: np.ndarray, x: np.ndarray | None = None,
                 margin: float = 0.0) -> list[np.ndarray]:
        """Closed-form joint vectors putting the tip at p (m) with its z along z (and its x along x
        when given; base frame), within the limits shrunk by `margin`, nearest q0 first.

        Empty for a robot without a closed form (`ik_seeder` None): solve_ik then iterates from q0."""
        if self.ik_seeder is None:
            return []
        return self.ik_seeder.solutions(p, z, q0, x, margin=margin)

    def config_constraints(self, q: np.ndarray) -> tuple[np.ndarray, np.ndarray]:
        """Linearised configuration constraints G @ dq <= h on a joint step dq.

        Beyond the box limits (for example the IREP's bending-angle discs).
        Rigid robots have none: shapes (0, nq) and (0,).
        """
        return np.zeros((0, self.nq)), np.zeros(0)
