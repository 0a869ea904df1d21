"""Organ surfaces as 2-D charts (u, v) -> point and outward normal in the robot base frame.

The chart domain is [0, u_max] x [0, v_max] metres (`extent`). The organ frame
`origin` (= T_base_organ, 4x4) has its x, y axes along the chart's u, v and its
z axis pointing out of the tissue (towards the robot); chart point (u, v) lies
above the organ-frame point (u, v, 0).

- `FlatSurface`: the organ-frame plane z = 0.
- `DomeSurface`: a spherical cap over the chart, `height` above the organ plane at
  the chart centre and 0 at the chart corners (a height-field chart: u, v are
  the organ-frame x, y of the point, not arc length).

All methods are vectorised: uv (N, 2) -> (N, 3); a single (2,) uv gives (3,).
`project(p)` returns the chart coordinates of the nearest surface point and the
signed height of p along the normal (negative = inside the tissue).
"""
from __future__ import annotations

from abc import ABC, abstractmethod

import coal
import numpy as np

from robots.errors import PathError

DEFAULT_EXTENT = (0.08, 0.085)   # m, the bundled phantom's size


def _as_points(x: np.ndarray, dim: int, what: str) -> tuple[np.ndarray, bool]:
    """(N, dim) float array from x ((dim,) or (N, dim)); PathError on bad shape or non-finite values."""
    a = np.asarray(x, dtype=float)
    single = a.ndim == 1
    if single:
        a = a[None, :]
    if a.ndim != 2 or a.shape[1] != dim:
        raise PathError(f"{what} must have shape (N, {dim}) or ({dim},), got {np.shape(x)}")
    if not np.all(np.isfinite(a)):
        bad = int(np.argwhere(~np.isfinite(a).all(axis=1))[0, 0])
        raise PathError(f"{what} row {bad} is not finite ({a[bad]}): remove NaN/inf entries")
    return a, single


def _check_pose(T: np.ndarray) -> np.ndarray:
    T = np.asarray(T, dtype=float)
    if T.shape != (4, 4) or not np.all(np.isfinite(T)):
        raise PathError(f"organ origin must be a finite 4x4 pose, got shape {T.shape}")
    R = T[:3, :3]
    if not np.allclose(R.T @ R, np.eye(3), atol=1e-9) or np.linalg.det(R) < 0:
        raise PathError("organ origin rotation is not a proper rotation matrix (orthonormal, det +1)")
    return T.copy()


class Surface(ABC):
    """Base class of organ-surface charts (see module docstring for frames and units)."""

    def __init__(self, origin: np.ndarray, extent: tuple[float, float] = DEFAULT_EXTENT) -> None:
        self.origin = _check_pose(origin)
        ext = tuple(float(e) for e in extent)
        if len(ext) != 2 or not all(np.isfinite(e) and e > 0 for e in ext):
            raise PathError(f"surface extent must be two positive lengths (m), got {extent}")
        self._extent = ext
        self._R = self.origin[:3, :3]
        self._t = self.origin[:3, 3]

    @property
    def extent(self) -> tuple[float, float]:
        """Chart size (u_max, v_max) in metres."""
        return self._extent

    @property
    def T_base_organ(self) -> np.ndarray:
        """4x4 pose of the organ frame in the robot base frame (same as `origin`)."""
        return self.origin

    @property
    def centre_uv(self) -> np.ndarray:
        """Chart coordinates of the chart's centre."""
        return 0.5 * np.array(self._extent)

    def contains(self, uv: np.ndarray, tol: float = 0.0) -> np.ndarray:
        """Boolean (N,): uv inside [0, u_max] x [0, v_max] grown by tol (m)."""
        a, single = _as_points(uv, 2, "uv")
        ok = np.all((a >= -tol) & (a <= np.array(self._extent) + tol), axis=1)
        return ok[0] if single else ok

    def grid(self, n_u: int, n_v: int, inset: float = 0.0) -> np.ndarray:
        """(n_u * n_v, 2) regular grid of chart points, `inset` m inside the border."""
        u = np.linspace(inset, self._extent[0] - inset, n_u)
        v = np.linspace(inset, self._extent[1] - inset, n_v)
        U, V = np.meshgrid(u, v, indexing="ij")
        return np.column_stack([U.ravel(), V.ravel()])

    # -- chart maps, in organ-frame coordinates (implemented by subclasses) --
    @abstractmethod
    def _local_point(self, uv: np.ndarray) -> np.ndarray: ...

    @abstractmethod
    def _local_normal(self, uv: np.ndarray) -> np.ndarray: ...

    @abstractmethod
    def _local_tangents(self, uv: np.ndarray) -> tuple[np.ndarray, np.ndarray]: ...

    @abstractmethod
    def _local_project(self, p: np.ndarray) -> tuple[np.ndarray, np.ndarray]: ...

    @abstractmethod
    def body(self) -> tuple[coal.CollisionGeometry, np.ndarray]:
        """The tissue volume under the surface as (coal geometry, 4x4 pose in the base frame)."""

    # -- public, base-frame maps --
    def point(self, uv: np.ndarray) -> np.ndarray:
        """Surface points (N, 3) in the base frame for chart coordinates uv (N, 2), metres."""
        a, single = _as_points(uv, 2, "uv")
        p = self._local_point(a) @ self._R.T + self._t
        return p[0] if single else p

    def normal(self, uv: np.ndarray) -> np.ndarray:
        """Unit outward normals (N, 3) in the base frame (out of the tissue, towards the robot)."""
        a, single = _as_points(uv, 2, "uv")
        n = self._local_normal(a) @ self._R.T
        return n[0] if single else n

    def tangents(self, uv: np.ndarray) -> tuple[np.ndarray, np.ndarray]:
        """(dp/du, dp/dv), each (N, 3) in base axes (not normalised)."""
        a, single = _as_points(uv, 2, "uv")
        tu, tv = self._local_tangents(a)
        tu, tv = tu @ self._R.T, tv @ self._R.T
        return (tu[0], tv[0]) if single else (tu, tv)

    def project(self, p: np.ndarray) -> tuple[np.ndarray, np.ndarray]:
        """Chart coordinates (N, 2) of the nearest surface point and signed height (N,) of p (N, 3).

        height > 0 outside the tissue (on the normal's side), < 0 inside.
        """
        a, single = _as_points(p, 3, "p")
        uv, h = self._local_project((a - self._t) @ self._R)
        return (uv[0], h[0]) if single else (uv, h)

    def project_point(self, p: np.ndarray) -> tuple[float, float, float]:
        """(u, v, height) of one point p (3,) in the base frame (m): `project` as floats,
        for callers asking once per servo tick (the simulated contact)."""
        uv, h = self._local_project((np.asarray(p, dtype=float).reshape(1, 3) - self._t) @ self._R)
        u, v = uv[0].tolist()
        return u, v, float(h[0])

    def normal_at(self, u: float, v: float) -> np.ndarray:
        """Unit outward normal (3,) at one chart point (u, v) (m), base frame."""
        return self.normal(np.array([[u, v]]))[0]

    def tool_poses(self, uv: np.ndarray, height: float | np.ndarray = 0.0) -> np.ndarray:
        """(N, 4, 4) tool poses: origin at point(uv) + height * normal, z along -normal.

        x is the organ's u direction projected onto the tangent plane (roll is arbitrary for palpation).
        """
        a, single = _as_points(uv, 2, "uv")
        p = self.point(a)
        n = self.normal(a)
        z = -n
        x = np.broadcast_to(self._R[:, 0], z.shape) - np.sum(self._R[:, 0] * z, axis=1)[:, None] * z
        x /= np.linalg.norm(x, axis=1)[:, None]
        y = np.cross(z, x)
        T = np.zeros((len(a), 4, 4))
        T[:, :3, 0], T[:, :3, 1], T[:, :3, 2] = x, y, z
        T[:, :3, 3] = p + np.asarray(height, float).reshape(-1, 1) * n
        T[:, 3, 3] = 1.0
        return T[0] if single else T

    def mesh(self, n_u: int = 41, n_v: int = 43) -> tuple[np.ndarray, np.ndarray, np.ndarray]:
        """Triangle mesh of the chart: vertices (M, 3) base frame, faces (K, 3) int, vertex uv (M, 2)."""
        uv = self.grid(n_u, n_v)
        idx = np.arange(n_u * n_v).reshape(n_u, n_v)
        a, b = idx[:-1, :-1].ravel(), idx[1:, :-1].ravel()
        c, d = idx[1:, 1:].ravel(), idx[:-1, 1:].ravel()
        faces = np.concatenate([np.column_stack([a, b, c]), np.column_stack([a, c, d])])
        return self.point(uv), faces, uv


class FlatSurface(Surface):
    """A flat organ patch: the organ-frame plane z = 0; body = a slab `thickness` m deep."""

    def __init__(self, origin: np.ndarray, extent: tuple[float, float] = DEFAULT_EXTENT,
                 thickness: float = 0.02) -> None:
        super().__init__(origin, extent)
        if not (np.isfinite(thickness) and thickness > 0):
            raise PathError(f"FlatSurface thickness must be a positive length (m), got {thickness}")
        self.thickness = float(thickness)
        self._R_rows, self._t_list = self._R.tolist(), self._t.tolist()

    def _local_point(self, uv):
        return np.column_stack([uv, np.zeros(len(uv))])

    def _local_normal(self, uv):
        return np.tile([0.0, 0.0, 1.0], (len(uv), 1))

    def _local_tangents(self, uv):
        return np.tile([1.0, 0.0, 0.0], (len(uv), 1)), np.tile([0.0, 1.0, 0.0], (len(uv), 1))

    def _local_project(self, p):
        return p[:, :2].copy(), p[:, 2].copy()

    def project_point(self, p: np.ndarray) -> tuple[float, float, float]:
        """`Surface.project_point` in closed form on floats: the organ-frame coordinates
        R^T (p - t) are (u, v, height) (a fraction of the vectorised call's cost)."""
        (r00, r01, r02), (r10, r11, r12), (r20, r21, r22) = self._R_rows
        x, y, z = (a - b for a, b in zip(np.asarray(p, dtype=float).tolist(), self._t_list))
        return (x * r00 + y * r10 + z * r20, x * r01 + y * r11 + z * r21,
                x * r02 + y * r12 + z * r22)

    def normal_at(self, u: float, v: float) -> np.ndarray:
        """The organ frame's z axis (3,), the normal everywhere on a flat patch."""
        return self._R[:, 2].copy()

    def body(self) -> tuple[coal.CollisionGeometry, np.ndarray]:
        """A box (u_max x v_max x thickness) whose top face is the chart."""
        T = self.origin.copy()
        T[:3, 3] = self.origin[:3, :3] @ np.array([self._extent[0] / 2, self._extent[1] / 2,
                                                    -self.thickness / 2]) + self._t
        return coal.Box(self._extent[0], self._extent[1], self.thickness), T

    def __repr__(self) -> str:
        return f"FlatSurface(extent={self._extent}, centre={self.point(self.centre_uv).round(4)})"


class DomeSurface(Surface):
    """A spherical cap: `height` m above the organ plane at the chart centre, 0 at the corners.

    Sphere radius R = (c^2 + h^2) / (2 h), c = half the chart diagonal. Normals are
    the sphere's radial directions (analytic); `project` is exact (radial projection).
    The body is the whole sphere (it extends below the organ plane; conservative).
    """

    def __init__(self, origin: np.ndarray, extent: tuple[float, float] = DEFAULT_EXTENT,
                 height: float = 0.012) -> None:
        super().__init__(origin, extent)
        c = 0.5 * float(np.hypot(*self._extent))
        if not (np.isfinite(height) and 0 < height <= c):
            raise PathError(f"DomeSurface height must be in (0, {c:.4f}] m (half the chart diagonal), got {height}")
        self.height = float(height)
        self.radius = (c * c + self.height ** 2) / (2 * self.height)
        self._c = np.array([self._extent[0] / 2, self._extent[1] / 2, self.height - self.radius])

    def _z(self, uv):
        x, y = uv[:, 0] - self._c[0], uv[:, 1] - self._c[1]
        s = self.radius ** 2 - x * x - y * y
        if np.any(s <= 0):
            i = int(np.argmax(s <= 0))
            raise PathError(f"uv row {i} ({uv[i]}) is beyond the dome's sphere (radius {self.radius:.4f} m)")
        return x, y, np.sqrt(s)

    def _local_point(self, uv):
        x, y, w = self._z(uv)
        return np.column_stack([uv, w + self._c[2]])

    def _local_normal(self, uv):
        x, y, w = self._z(uv)
        return np.column_stack([x, y, w]) / self.radius

    def _local_tangents(self, uv):
        x, y, w = self._z(uv)
        one, zero = np.ones(len(uv)), np.zeros(len(uv))
        return np.column_stack([one, zero, -x / w]), np.column_stack([zero, one, -y / w])

    def _local_project(self, p):
        d = p - self._c
        r = np.linalg.norm(d, axis=1)
        if np.any(r == 0):
            raise PathError("point at the dome's sphere centre has no unique projection")
        foot = self._c + d * (self.radius / r)[:, None]
        return foot[:, :2], r - self.radius

    def body(self) -> tuple[coal.CollisionGeometry, np.ndarray]:
        """The cap's full sphere (radius R) centred below the chart."""
        T = self.origin.copy()
        T[:3, 3] = self.origin[:3, :3] @ self._c + self._t
        return coal.Sphere(self.radius), T

    def __repr__(self) -> str:
        return (f"DomeSurface(extent={self._extent}, height={self.height}, radius={self.radius:.4f}, "
                f"centre={self.point(self.centre_uv).round(4)})")
