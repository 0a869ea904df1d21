"""Unicycle (Dubins-like) motion primitives in the surface chart.

A plan is ``z = (v1, w1, ..., vm, wm)``: m primitives, each holding a forward
speed ``v`` (m/s, along the heading) and a turn rate ``w`` (rad/s) for a fixed
duration ``tau`` (s). The pose ``(x, y, theta)`` lives in the organ's 2-D chart
(metres, heading in radians from the chart's +u axis).

Closed form of one primitive started at ``(x0, y0, th0)``, after local time s,
with ``a = w s``::

    x = x0 + v s (cos th0 S(a) - sin th0 C(a))
    y = y0 + v s (sin th0 S(a) + cos th0 C(a))
    th = th0 + a

with ``S(a) = sin(a)/a`` and ``C(a) = (1 - cos a)/a = sin(a/2) S(a/2)``. Both are
evaluated through ``np.sinc`` so ``w -> 0`` gives the straight line smoothly,
without any division by ``w`` (REFERENCE section 4 writes the same thing as
``v/w (sin(th + w t) - sin th)``).

Defaults are the original's (map units = mm) scaled to SI: v in
[0.1, 5] mm/s = [1e-4, 5e-3] m/s, w in [-0.3, 0.3] rad/s, m = 5 primitives of 1 s.
"""
from __future__ import annotations

from dataclasses import dataclass, field

import numpy as np

from .errors import ConfigError

__all__ = ["UnicycleModel", "Rollout", "sinc_terms"]


def sinc_terms(a: np.ndarray) -> tuple[np.ndarray, np.ndarray]:
    """Return ``S(a) = sin(a)/a`` and ``C(a) = (1 - cos a)/a``, smooth at a = 0."""
    s = np.sinc(a / np.pi)
    c = np.sin(0.5 * a) * np.sinc(a / (2.0 * np.pi))
    return s, c


@dataclass(frozen=True)
class Rollout:
    """Samples of a batch of plans.

    Attributes:
        times: (M,) sample times since the plan start (s), increasing, all > 0.
        xy: (B, M, 2) chart positions at ``times`` (m).
        heading: (B, M) headings at ``times`` (rad, unwrapped); None if rolled out
            with ``headings=False``.
        seg_length: (B, M) arc length (m) travelled between consecutive samples,
            the first entry measured from the start pose.
    """

    times: np.ndarray
    xy: np.ndarray
    heading: np.ndarray | None
    seg_length: np.ndarray


@dataclass(frozen=True)
class UnicycleModel:
    """m constant-(v, w) primitives of ``duration`` seconds each.

    Args:
        n_primitives: m, the number of primitives in a plan.
        duration: time each primitive is held (s).
        v_bounds: (min, max) forward speed (m/s); min > 0 keeps the tool moving.
        w_bounds: (min, max) turn rate (rad/s).
    """

    n_primitives: int = 5
    duration: float = 1.0
    v_bounds: tuple[float, float] = (1e-4, 5e-3)
    w_bounds: tuple[float, float] = (-0.3, 0.3)
    _lo: np.ndarray = field(init=False, repr=False, compare=False)
    _hi: np.ndarray = field(init=False, repr=False, compare=False)

    def __post_init__(self) -> None:
        if int(self.n_primitives) != self.n_primitives or self.n_primitives < 1:
            raise ConfigError(f"n_primitives must be a positive integer, got {self.n_primitives!r}")
        if not (np.isfinite(self.duration) and self.duration > 0):
            raise ConfigError(f"duration must be a positive number of seconds, got {self.duration!r}")
        for name, (lo, hi) in (("v_bounds", self.v_bounds), ("w_bounds", self.w_bounds)):
            if not (np.isfinite(lo) and np.isfinite(hi) and lo < hi):
                raise ConfigError(f"{name} must be finite (min, max) with min < max, got {(lo, hi)!r}")
        if self.v_bounds[0] < 0:
            raise ConfigError(f"v_bounds min must be >= 0 m/s (the tool moves forward), got {self.v_bounds[0]!r}")
        m = int(self.n_primitives)
        object.__setattr__(self, "n_primitives", m)
        object.__setattr__(self, "_lo", np.tile([self.v_bounds[0], self.w_bounds[0]], m).astype(float))
        object.__setattr__(self, "_hi", np.tile([self.v_bounds[1], self.w_bounds[1]], m).astype(float))

    # ------------------------------------------------------------------ bounds
    @property
    def dim(self) -> int:
        """Dimension 2m of a plan vector."""
        return 2 * self.n_primitives

    @property
    def horizon(self) -> float:
        """Total plan duration m * tau (s)."""
        return self.n_primitives * self.duration

    @property
    def lower(self) -> np.ndarray:
        """(2m,) lower bounds of z = (v1, w1, ...)."""
        return self._lo.copy()

    @property
    def upper(self) -> np.ndarray:
        """(2m,) upper bounds of z."""
        return self._hi.copy()

    def sample_times(self, rate: float, horizon: float | None = None) -> np.ndarray:
        """Times ``k / rate`` for k = 1..floor(horizon * rate) (s), excluding the start."""
        if not (np.isfinite(rate) and rate > 0):
            raise ConfigError(f"sampling rate must be a positive number of samples per second, got {rate!r}")
        h = self.horizon if horizon is None else float(horizon)
        n = int(np.floor(h * rate + 1e-9))
        return np.arange(1, n + 1, dtype=float) / rate

    def samples_per_primitive(self, times: np.ndarray) -> int:
        """S if ``times`` are k tau / S for k = 1..S m (evenly spaced, aligned with the primitives' ends), else 0."""
        return _regular_samples_per_primitive(np.asarray(times, dtype=float).reshape(-1), self.n_primitives,
                                              self.duration)

    # ----------------------------------------------------------------- roll-out
    def rollout(self, z: np.ndarray, start: np.ndarray, times: np.ndarray, headings: bool = True) -> Rollout:
        """Closed-form samples of a batch of plans.

        Args:
            z: (B, 2m) or (2m,) plans (v1, w1, ..., vm, wm) in m/s and rad/s.
            start: (3,) start pose (x, y, heading) in the chart (m, m, rad).
            times: (M,) sample times in (0, m * tau] (s), increasing.
            headings: False skips the headings (``Rollout.heading`` is None): a cost
                that reads only positions saves a pass over the samples.

        Returns:
            Rollout with ``xy`` (B, M, 2), ``heading`` (B, M) and the arc length
            of each inter-sample segment.
        """
        z = np.asarray(z, dtype=float)
        single = z.ndim == 1
        z2 = np.atleast_2d(z)
        m, tau = self.n_primitives, self.duration
        if z2.shape[-1] != 2 * m:
            raise ConfigError(f"plans must have 2m = {2 * m} entries (v, w per primitive), got shape {z.shape}")
        start = np.asarray(start, dtype=float).reshape(-1)
        if start.shape != (3,) or not np.all(np.isfinite(start)):
            raise ConfigError(f"start pose must be finite (x, y, heading), got {start!r}")
        t = np.asarray(times, dtype=float).reshape(-1)
        if t.size == 0 or np.any(t <= 0) or np.any(t > m * tau * (1 + 1e-12)) or np.any(np.diff(t) <= 0):
            raise ConfigError(f"sample times must be increasing in (0, {m * tau}] s")
        v = z2[:, 0::2]
        w = z2[:, 1::2]
        x0, y0, th0 = start
        per = _regular_samples_per_primitive(t, m, tau)
        if per:
            return _rollout_regular(v, w, start, t, tau, per, single, headings)
        # Pose at the start of each primitive: heading by cumulative sum, position by
        # summing the closed-form displacement of each full primitive.
        th_start = th0 + np.concatenate([np.zeros((z2.shape[0], 1)), np.cumsum(w[:, :-1] * tau, axis=1)], axis=1)
        s_full, c_full = sinc_terms(w * tau)
        ct, st = np.cos(th_start), np.sin(th_start)
        dx = v * tau * (ct * s_full - st * c_full)
        dy = v * tau * (st * s_full + ct * c_full)
        px = x0 + np.concatenate([np.zeros((z2.shape[0], 1)), np.cumsum(dx[:, :-1], axis=1)], axis=1)
        py = y0 + np.concatenate([np.zeros((z2.shape[0], 1)), np.cumsum(dy[:, :-1], axis=1)], axis=1)
        # Each sample: the primitive it falls in (a boundary sample closes the earlier one).
        idx = np.minimum(np.ceil(t / tau - 1e-12).astype(int) - 1, m - 1)
        idx = np.maximum(idx, 0)
        s = t - idx * tau
        vk, wk = v[:, idx], w[:, idx]
        a = wk * s
        sk, ck = sinc_terms(a)
        ctk, stk = ct[:, idx], st[:, idx]
        xs = px[:, idx] + vk * s * (ctk * sk - stk * ck)
        ys = py[:, idx] + vk * s * (stk * sk + ctk * ck)
        heading = th_start[:, idx] + a if headings else None
        # Arc length between consecutive samples: time spent in each primitive times v.
        overlap = _segment_overlap(t, m, tau)  # (M, m)
        seg = v @ overlap.T
        xy = np.stack([xs, ys], axis=-1)
        if single:
            return Rollout(t, xy[0], None if heading is None else heading[0], seg[0])
        return Rollout(t, xy, heading, seg)

    def end_pose(self, z: np.ndarray, start: np.ndarray) -> np.ndarray:
        """Pose (x, y, heading) at the end of plan z (m, m, rad)."""
        r = self.rollout(np.asarray(z, dtype=float).reshape(1, -1), start, np.array([self.horizon]))
        return np.array([r.xy[0, 0, 0], r.xy[0, 0, 1], r.heading[0, 0]])


def _regular_samples_per_primitive(t: np.ndarray, m: int, tau: float) -> int:
    """S if t = k tau / S for k = 1..S m (samples aligned with primitive ends), else 0."""
    per = t.size // m
    if per * m != t.size:
        return 0
    ref = np.arange(1, t.size + 1) * (tau / per)
    return per if np.allclose(t, ref, rtol=0.0, atol=1e-12 * max(tau, 1.0)) else 0


def _rollout_regular(v: np.ndarray, w: np.ndarray, start: np.ndarray, t: np.ndarray, tau: float, per: int,
                     single: bool, headings: bool = True) -> Rollout:
    """Roll-out at S = ``per`` evenly spaced samples per primitive.

    Exact step by step: from sample k-1 to k (step dt = tau / S inside one primitive)
    the displacement is v dt [cos th S(w dt) - sin th C(w dt), sin th S(w dt) + cos th C(w dt)]
    with th the heading at sample k-1; positions are the cumulative sum of the steps.
    """
    B, m = v.shape
    dt = tau / per
    b = w * dt                                          # heading change per step (B, m)
    s_b, c_b = sinc_terms(b)
    th_start = start[2] + np.concatenate([np.zeros((B, 1)), np.cumsum(b[:, :-1] * per, axis=1)], axis=1)
    # unit heading vectors (as complex numbers) at the start of every step:
    # e^{i th_start} R^j with R = e^{i b}, j = 0..S-1, powers by repeated products
    rot = np.empty((B, m, per), dtype=complex)
    rot[:, :, 0] = np.exp(1j * th_start)
    r = np.exp(1j * b)
    for k in range(1, per):
        np.multiply(rot[:, :, k - 1], r, out=rot[:, :, k])
    vdt = v * dt
    rot *= (vdt * (s_b + 1j * c_b))[:, :, None]          # the step itself
    pos = np.cumsum(rot.reshape(B, m * per), axis=1)
    pos += complex(start[0], start[1])
    xy = pos.view(float).reshape(B, m * per, 2)
    heading = None
    if headings:
        heading = (th_start[:, :, None] + b[:, :, None] * np.arange(1, per + 1)).reshape(B, m * per)
    step = np.repeat(vdt, per, axis=1)
    if single:
        return Rollout(t, xy[0], None if heading is None else heading[0], step[0])
    return Rollout(t, xy, heading, step)


def _segment_overlap(t: np.ndarray, m: int, tau: float) -> np.ndarray:
    """(M, m) time (s) each segment [t_{k-1}, t_k] (t_{-1} = 0) spends in each primitive."""
    t0 = np.concatenate([[0.0], t[:-1]])
    edges_lo = np.arange(m) * tau
    edges_hi = edges_lo + tau
    return np.clip(np.minimum(t[:, None], edges_hi[None, :]) - np.maximum(t0[:, None], edges_lo[None, :]), 0.0, None)
