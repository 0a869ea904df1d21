"""The robot side of a loopback session: the organ a `palpate run` places (its scene) with
the phantom's tissue on it, so that a fake peer touches what the session plans on.

    robot, scene, tissue = session_world("dvrk_psm", "2tumors", organ_offset=(0, 0, 0))
"""
from __future__ import annotations

from typing import Any, Optional, Sequence

from palpation.app.placement import ScaledTissue, build_scene
from palpation.app.session import load_phantom
from robots import Scene, load_robot


def session_world(robot_name: str, phantom: Optional[str] = None,
                  organ_offset: Sequence[float] = (0.0, 0.0, 0.0), margin: Optional[float] = None
                  ) -> tuple[Any, Any, Any]:
    """(robot, scene, tissue): the scene and chart scale `palpation.app.session` builds for
    `phantom` (a bundled name or CSV), tissue = the phantom's stiffness (N/m) on it; no
    phantom: the robot's default scene and no tissue."""
    robot = load_robot(robot_name)
    if phantom is None:
        return robot, Scene.default(robot), None
    ph = load_phantom(phantom)
    scene, scale = build_scene(robot, ph.extent, tuple(organ_offset), margin)
    return robot, scene, ScaledTissue(ph, scale)
