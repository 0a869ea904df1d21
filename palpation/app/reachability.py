"""What the robot cannot reach becomes a restricted region of the planner's chart.

`robots.reachability.probe_reachability` asks the robot's IK to press the tip into
the surface at the centres of a grid of cells over the scene chart; here the cells
it cannot press become a :class:`palpation.obstacles.Mask` in the phantom chart
(scene chart times `scale`), which the planner keeps the tool footprint out of and
the discrete loop excludes from its candidates.
"""
from __future__ import annotations

from typing import Optional

from robots.reachability import Reachability

from ..obstacles import Mask

__all__ = ["reach_mask"]


def reach_mask(reach: Reachability, scale: float = 1.0) -> Optional[Mask]:
    """The unreachable cells of `reach` as a Mask over the chart scaled by `scale`
    (phantom chart = scene chart x scale); None when every cell is reachable."""
    if reach.ok.all():
        return None
    return Mask(~reach.ok, (0.0, reach.extent[0] * scale, 0.0, reach.extent[1] * scale))
