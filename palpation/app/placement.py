"""Where the organ is and how the phantom's chart maps onto it.

The scene's organ chart may be smaller than the phantom (the IREP's patch is 0.02 x 0.02
m, the bundled phantom 0.078 x 0.084 m). The phantom chart is mapped onto the scene chart
by one uniform scale s = max(1, u_ph / u_scene, v_ph / v_scene) (u_scene, v_scene: the
robot's default patch): the scene chart is built with extent (u_ph / s, v_ph / s) and
uv_scene = uv_phantom / s. The tissue the simulated backend touches is
:class:`ScaledTissue`, stiffness_at(uv_scene) = phantom.stiffness_at(s * uv_scene) in N/m.
"""
from __future__ import annotations

import numpy as np

from robots import FlatSurface, Scene

from ..phantom import Phantom

__all__ = ["ScaledTissue", "build_scene"]


class ScaledTissue:
    """The phantom seen through the scene chart: stiffness_at(uv_scene) =
    phantom.stiffness_at(scale * uv_scene), N/m (the sim backend's tissue)."""

    def __init__(self, phantom: Phantom, scale: float) -> None:
        self.phantom = phantom
        self.scale = float(scale)

    def stiffness_at(self, uv: np.ndarray) -> np.ndarray:
        return self.phantom.stiffness_at(np.atleast_2d(uv) * self.scale)


def build_scene(robot, phantom_extent: tuple[float, float], organ_offset=(0.0, 0.0, 0.0),
                margin: float | None = None):
    """(scene, scale): the robot's default scene with the organ chart sized to the
    phantom by the uniform scale s (module docstring), shifted by `organ_offset` (m, base)."""
    kw = {} if margin is None else {"margin": margin}
    ref = Scene.default(robot, **kw).surface.extent
    ext = np.asarray(phantom_extent, dtype=float)
    scale = float(max(1.0, ext[0] / ref[0], ext[1] / ref[1]))
    scene = Scene.default(robot, extent=(ext[0] / scale, ext[1] / scale), **kw)
    off = np.asarray(organ_offset, dtype=float)
    if np.any(off != 0):
        T = scene.surface.origin.copy()
        T[:3, 3] += off
        scene = Scene(FlatSurface(T, scene.surface.extent), scene.obstacles, margin=scene.margin)
    return scene, scale
