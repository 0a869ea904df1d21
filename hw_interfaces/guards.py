"""Tick guards: per-tick command filters that `dry_run` asks before every `servo_jp`.

A guard sees, at tick k of a streamed trajectory, the planned joints q_k and the latest
calibrated wrench (the one `measured_cf` returns: environment on tool, base axes) and
returns the joints to command, or None to end the stream (the arm then holds its last
setpoint). Guards are set up once, vectorised, for the whole trajectory (one row per
servo tick); the per-tick work is a handful of Python float operations, because it runs
inside the 500 Hz - 1 kHz servo tick.

Directions are the outward surface normal at each trajectory sample, in the base frame:
the direction in which the tissue pushes the tool, so that the measured normal force
f_n = n . f is positive in contact.

- `ForceGuard`: end the stream once f_n reaches a target on an armed tick (a press to a
  force target, the trajectory's depth being the depth limit).
- `DepthAdmittance`: back the tip off along the normal when f_n exceeds a target and
  return to the planned depth when it falls below (continuous palpation), within an
  offset range, a rate and an acceleration limit so that every command it makes passes
  the safety layer's checks.

Neither guard generates motion of its own beyond an offset of the planned sample: what
they command goes through every check of the safety layer.
"""
from __future__ import annotations

import math
from typing import Optional, Protocol, runtime_checkable

import numpy as np

from robots.robot import Robot

from .errors import SetupError

__all__ = ["TickGuard", "ForceGuard", "DepthAdmittance"]


@runtime_checkable
class TickGuard(Protocol):
    """What `dry_run(..., guard=...)` asks every tick.

    `n_ticks`: the number of trajectory ticks the guard was built for (None: any).
    `reset()`: forget the state of a previous run (dry_run calls it before streaming).
    `command(k, q_k, wrench)`: joints to send at tick k (q_k: the planned sample (nq,),
    wrench: the latest calibrated wrench (6,) [f N; tau N m], base axes), or None to end
    the stream. Optional `start(q0)`: where the stream starts when the trajectory's first
    sample is q0 (dry_run brings the arm there first; default q0).
    """

    n_ticks: Optional[int]

    def reset(self) -> None: ...

    def command(self, k: int, q_k: np.ndarray, wrench: np.ndarray) -> Optional[np.ndarray]: ...


def _unit_directions(directions: object, what: str) -> np.ndarray:
    """(M, 3) unit rows of `directions` ((M, 3) or (3,)); SetupError if not finite/nonzero."""
    n = np.asarray(directions, dtype=float)
    if n.ndim == 1:
        n = n[None, :]
    if n.ndim != 2 or n.shape[1] != 3 or n.shape[0] < 1:
        raise SetupError(f"{what}: directions must be (M, 3) or (3,) unit vectors in the base "
                         f"frame (the outward surface normal per sample), got shape {n.shape}")
    norm = np.linalg.norm(n, axis=1)
    bad = ~np.isfinite(norm) | (norm < 1e-9)
    if bad.any():
        raise SetupError(f"{what}: direction {int(np.flatnonzero(bad)[0])} is zero or not finite; "
                         "pass the outward surface normal (e.g. scene.surface.normal(traj.uv))")
    if np.max(np.abs(norm - 1.0)) > 1e-6:
        raise SetupError(f"{what}: directions must be unit vectors (norms "
                         f"{norm.min():.4g}..{norm.max():.4g}); normalise them first")
    return n


def _positive(x: float, name: str, what: str, allow_zero: bool = False) -> float:
    x = float(x)
    if not math.isfinite(x) or x < 0.0 or (x == 0.0 and not allow_zero):
        raise SetupError(f"{what}: {name} must be a {'non-negative' if allow_zero else 'positive'} "
                         f"finite number (SI units), got {x}")
    return x


class ForceGuard:
    """End the stream once the measured force along the outward normal reaches `f_target`.

    `directions` (M, 3) or (3,): unit outward normals (base frame) per trajectory tick
    (or one for all). `f_target` (N, > 0). `active` (M,) bool: the ticks where the guard
    is armed (e.g. `traj.mask("approach")` for the press only); None: every tick.

    `command(k, q_k, wrench)` returns q_k, or None on the first armed tick whose measured
    normal force n_k . f >= f_target. After a trip: `tripped` True, `k_trip` the tick,
    `f_trip` the normal force that tripped it (N).

    What it guarantees (docs/hardware.md, "Force guard and recovery"): pressing at tip
    speed <= v into tissue of normal stiffness <= k, the largest measured normal force is
    at most f_target + k v (t_sensor + t_lag) + 4 sd, t_sensor the age of the force
    sample when the command goes out (one period in dry_run, which prepares each command
    a period ahead, plus the sensor's own sample age), t_lag the arm's delay and lag (the commands already sent are
    still carried out: the arm settles on the last setpoint).
    """

    def __init__(self, directions: object, f_target: float,
                 active: Optional[object] = None) -> None:
        n = _unit_directions(directions, "ForceGuard")
        self.f_target = _positive(f_target, "f_target", "ForceGuard")
        self.directions = n
        self._n = [tuple(row) for row in n.tolist()]
        self._single = len(self._n) == 1
        m = None if self._single else len(self._n)
        if active is None:
            self._active: Optional[list[bool]] = None
            self.active = None
        else:
            a = np.asarray(active)
            if a.ndim != 1 or a.dtype != bool:
                raise SetupError(f"ForceGuard: active must be an (M,) bool array, got "
                                 f"shape {a.shape} dtype {a.dtype}")
            if m is not None and len(a) != m:
                raise SetupError(f"ForceGuard: active has {len(a)} ticks but directions {m}; "
                                 "give one of each per trajectory tick")
            m = len(a)
            self.active = a.copy()
            self._active = a.tolist()
        self.n_ticks: Optional[int] = m
        self.reset()

    def reset(self) -> None:
        """Re-arm for a new run."""
        self.tripped = False
        self.k_trip: Optional[int] = None
        self.f_trip = math.nan

    def command(self, k: int, q_k: np.ndarray, wrench: np.ndarray) -> Optional[np.ndarray]:
        act = self._active
        if act is not None and not act[k]:
            return q_k
        nx, ny, nz = self._n[0] if self._single else self._n[k]
        fx, fy, fz, *_ = wrench.tolist()
        f = nx * fx + ny * fy + nz * fz
        if f >= self.f_target:
            self.tripped = True
            self.k_trip = k
            self.f_trip = f
            return None
        return q_k

    def __repr__(self) -> str:
        return (f"ForceGuard(f_target={self.f_target:g} N, ticks={self.n_ticks}, "
                f"tripped={self.tripped}, k_trip={self.k_trip})")


class DepthAdmittance:
    """A depth offset o >= 0 along the outward normal, driven by the normal force.

    Every tick k: f_n = n_k . f (the latest calibrated force), the offset rate
    r = admittance * (f_n - f_target) (m/s; positive: out of the tissue), clipped to
    [-max_rate, max_rate], its change per tick to max_accel * period and so that the
    offset can stop at a bound of [0, max_offset] within max_accel; o += r * period.
    The command is q_k + g_k * o with g_k = pinv(J_pos(q_k)) @ n_k (J_pos: the tip's
    linear Jacobian in base axes), precomputed at construction. It eases off when the
    force exceeds the target and comes back to the planned depth when it falls below.
    It never returns None.

    `robot`: the arm's model. `q` (M, nq): the trajectory's samples at the servo rate.
    `directions` (M, 3) or (3,): unit outward normals (base frame). `f_target` (N).
    `admittance` ((m/s)/N; 0.1 is the Vanderbilt dVRK continuous-palpation controller's).
    `max_offset` (m), `max_rate` (m/s). `period` (s, default 1 / robot.servo_rate).
    `stiffness_ref` (N/m; None: a constant admittance): the loop gain admittance x k
    against the arm's lag oscillates on stiff tissue (at 4000 N/m, +-0.6 N sd on the
    dVRK), so on tissue stiffer than this, as seen by the tick (f_n over the commanded
    indentation max_offset - o: the offset lifts the tip at most to the surface, so
    max_offset is the plan's depth), the admittance is scaled by stiffness_ref / (f_n /
    (max_offset - o)), which holds admittance x k at admittance x stiffness_ref.
    `offset0` (m, in [0, max_offset]): the offset a run starts from, at rate 0 (reset()
    returns there); a plan that continues the previous one in contact starts from the
    previous guard's last `offset`, so the command is continuous across the two (the arm
    is at rest between them).
    `max_accel` (m/s^2): default half of the smallest a_max_j / |g_kj| over the samples
    and joints, the other half being the plan's (robots.timing uses half of each limit);
    the offset's own velocity must stay within half of v_max as well (SetupError).

    History of the last run (one entry per command): `offsets` (m), `forces` (the normal
    force the tick saw, N), `rates` (m/s).
    """

    def __init__(self, robot: Robot, q: object, directions: object, f_target: float,
                 admittance: float = 0.1, *, max_offset: float, max_rate: float,
                 period: Optional[float] = None, max_accel: Optional[float] = None,
                 offset0: float = 0.0, stiffness_ref: Optional[float] = 1000.0) -> None:
        what = "DepthAdmittance"
        Q = np.asarray(q, dtype=float)
        if Q.ndim != 2 or Q.shape[1] != robot.nq or len(Q) < 1 or not np.all(np.isfinite(Q)):
            raise SetupError(f"{what}: q must be a finite (M, {robot.nq}) array of the "
                             f"trajectory's samples, got shape {Q.shape}")
        n = _unit_directions(directions, what)
        if len(n) == 1:
            n = np.repeat(n, len(Q), axis=0)
        if len(n) != len(Q):
            raise SetupError(f"{what}: {len(n)} directions for {len(Q)} samples; give one "
                             "per sample or one for all")
        self.f_target = _positive(f_target, "f_target", what, allow_zero=True)
        self.admittance = _positive(admittance, "admittance", what)
        self.max_offset = _positive(max_offset, "max_offset", what)
        self.max_rate = _positive(max_rate, "max_rate", what)
        self.period = _positive(1.0 / robot.servo_rate if period is None else period,
                                "period", what)
        # g_k = pinv(J_pos(q_k)) n_k: the joint motion that moves the tip along n_k
        J = np.stack([robot.jacobian(qk)[:3] for qk in Q])              # (M, 3, nq)
        G = np.einsum("mjc,mc->mj", np.linalg.pinv(J), n)               # (M, nq)
        resid = np.linalg.norm(np.einsum("mcj,mj->mc", J, G) - n, axis=1)
        if resid.max() > 1e-6:
            k = int(np.argmax(resid))
            raise SetupError(f"{what}: at sample {k} the arm cannot move the tip along the "
                             f"normal (residual {resid[k]:.2e}); the pose is singular")
        with np.errstate(divide="ignore"):
            a_room = np.where(np.abs(G) > 1e-12, robot.a_max / np.abs(G), np.inf)
            v_room = np.where(np.abs(G) > 1e-12, robot.v_max / np.abs(G), np.inf)
        a_default = 0.5 * float(a_room.min())
        self.max_accel = (a_default if max_accel is None
                          else _positive(max_accel, "max_accel", what))
        v_allowed = 0.5 * float(v_room.min())
        if self.max_rate > v_allowed:
            raise SetupError(f"{what}: max_rate {self.max_rate * 1e3:.2f} mm/s needs more than "
                             f"half of a joint's v_max along the normal (allowed "
                             f"{v_allowed * 1e3:.2f} mm/s); lower max_rate")
        # stopping distance from max_rate at max_accel (plus a tick): no braking beyond it
        self._d_brake = (self.max_rate ** 2 / (2.0 * self.max_accel)
                         + 2.0 * self.max_rate * self.period)
        if not (math.isfinite(offset0) and 0.0 <= offset0 <= self.max_offset):
            raise SetupError(f"{what}: offset0 must lie in [0, max_offset = {self.max_offset * 1e3:g} mm], "
                             f"got {offset0!r} m")
        self._offset0 = float(offset0)
        self.stiffness_ref = (None if stiffness_ref is None
                              else _positive(stiffness_ref, "stiffness_ref", what))
        self.directions = n
        self.g = G
        self.n_ticks: Optional[int] = len(Q)
        self._n = [tuple(row) for row in n.tolist()]
        self._g = list(G)                                               # (nq,) rows
        self.reset()

    def reset(self) -> None:
        """Back to offset0 at rate 0; clear the history."""
        self.offset, self.rate = self._offset0, 0.0
        self._o: list[float] = []
        self._f: list[float] = []
        self._r: list[float] = []

    @staticmethod
    def _stop_rate(d: float, a_t: float, T: float) -> float:
        """Largest rate (>= 0) from which steps decreasing by a_t per tick stop within
        distance d: D(r) = T ((n + 1) r - a_t n (n + 1) / 2), n = floor(r / a_t)."""
        if d <= 0.0:
            return 0.0
        x = d / (a_t * T)
        n = math.floor((-1.0 + math.sqrt(1.0 + 8.0 * x)) / 2.0)  # n (n + 1) / 2 <= x
        r = (d / T + a_t * n * (n + 1) / 2.0) / (n + 1)
        return min(r, (n + 1) * a_t)

    def start(self, q0: np.ndarray) -> np.ndarray:
        """Where the run starts for the first sample q0 (rad): q0 + g_0 offset0."""
        return np.asarray(q0, dtype=float) + self.g[0] * self._offset0

    def command(self, k: int, q_k: np.ndarray, wrench: np.ndarray) -> np.ndarray:
        nx, ny, nz = self._n[k]
        fx, fy, fz, *_ = wrench.tolist()
        f = nx * fx + ny * fy + nz * fz
        T = self.period
        a_t = self.max_accel * T
        o, r0, v = self.offset, self.rate, self.max_rate
        # a non-finite reading (the safety layer stops on it) asks for no offset motion
        gain = self.admittance
        if self.stiffness_ref is not None:
            i_cmd = self.max_offset - o               # the commanded indentation (m)
            if f > self.stiffness_ref * i_cmd > 0.0:
                gain *= self.stiffness_ref * i_cmd / f    # admittance x stiffness_ref / (f / i_cmd)
        r = gain * (f - self.f_target) if math.isfinite(f) else 0.0
        # braking curves only near a bound (beyond the stopping distance of max_rate)
        room = self.max_offset - o
        hi = v if room > self._d_brake else min(v, self._stop_rate(room, a_t, T))
        lo = -v if o > self._d_brake else -min(v, self._stop_rate(o, a_t, T))
        if r0 + a_t < hi:
            hi = r0 + a_t
        if r0 - a_t > lo:
            lo = r0 - a_t
        if lo > hi:  # not on the braking curves: the rate nearest 0 the acceleration allows
            lo = hi = min(max(0.0, r0 - a_t), r0 + a_t)
        r = hi if r > hi else (lo if r < lo else r)
        o_new = o + r * T
        if o_new < 0.0:
            o_new = 0.0
        elif o_new > self.max_offset:
            o_new = self.max_offset
        r = (o_new - o) / T
        self.offset, self.rate = o_new, r
        self._o.append(o_new)
        self._f.append(f)
        self._r.append(r)
        if o_new == 0.0:
            return q_k
        return q_k + self._g[k] * o_new

    @property
    def offsets(self) -> np.ndarray:
        """Offset (m, along the outward normal) commanded at each tick of the last run."""
        return np.array(self._o)

    @property
    def forces(self) -> np.ndarray:
        """Normal force (N) each tick of the last run saw."""
        return np.array(self._f)

    @property
    def rates(self) -> np.ndarray:
        """Offset rate (m/s) of each tick of the last run."""
        return np.array(self._r)

    def __repr__(self) -> str:
        return (f"DepthAdmittance(f_target={self.f_target:g} N, admittance="
                f"{self.admittance:g} (m/s)/N, max_offset={self.max_offset * 1e3:g} mm, "
                f"max_rate={self.max_rate * 1e3:g} mm/s, max_accel={self.max_accel:.3g} m/s^2, "
                f"ticks={self.n_ticks})")
