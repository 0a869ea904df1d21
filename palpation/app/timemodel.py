"""The robot time of the loop's actions, from the same code that moves the robot.

`robot_time_model(robot, scene, settings)` gives the
:class:`~palpation.options.TimeModel` a simulated search (`run_search(...,
time_model=...)`) uses to count a robot's time:

- probe_cycle: the duration of the guarded probe's own trajectory, lifted by
  `robots.lift_path` exactly as :class:`~palpation.app.executor.RobotExecutor` lifts it
  (approach at the press speed from `approach_height` down to the depth limit, the
  rest at the bottom, the retraction), trimmed as it is streamed; the press to the
  depth limit is the longest a guarded press can take (it stops earlier on tissue stiff
  enough to reach the force target first);
- transfer_speed and transfer_overhead: the line through the durations of two hovers
  between probe tops (`robots.transfer.lift_hover`, as the executor plans it), a
  quarter of `transfer` and `transfer` apart: the slope's inverse and the intercept
  (speeding up and slowing down);
- palpation_speed: the executor's tip speed along the organ; plan_overhead: what a
  continuous plan that continues the previous one in contact costs beyond its arc at
  that speed (at rest at both ends, speeding up and slowing down), from a sample plan (a
  straight line `plan_length` long across the patch's centre) lifted and trimmed as the
  executor does, plus the settling of the move between plans; contact_overhead: what
  the same plan costs more when it starts out of contact (the indentation before it).

`chart_time_model(robot_name, extent)` is that model for a phantom chart of `extent`, the
robot simulated on its default scene (what `palpate run` builds), with its speeds in chart
metres (the scene's chart is the phantom's scaled to the robot's patch: the IREP's).
"""
from __future__ import annotations

from dataclasses import replace

import numpy as np

from robots import lift_path
from robots.transfer import lift_hover

from ..options import TimeModel
from .executor import ExecutorSettings, trim_final_rest

__all__ = ["robot_time_model", "chart_time_model", "in_phantom_chart"]


def robot_time_model(robot, scene, settings: ExecutorSettings, transfer: float = 0.02,
                     plan_length: float = 0.03, settle: float = 0.0) -> TimeModel:
    """TimeModel of `robot` in `scene` carrying out actions with `settings` (module
    docstring); `transfer`, `plan_length`: chart distances (m, scene chart) of the sample
    transfer and plan, clipped to the patch; `settle`: s the move between plans waits."""
    surf = scene.surface
    c = np.asarray(surf.extent, dtype=float) / 2.0
    a = np.clip(c - [transfer / 2, 0.0], 0.0, surf.extent)
    b = np.clip(c + [transfer / 2, 0.0], 0.0, surf.extent)
    depth = settings.depth_limit if settings.guarded else settings.depth
    speed = settings.press_speed if settings.guarded else settings.probe_speed
    probes = [trim_final_rest(lift_path(robot, scene, p[None], depth=depth,
                                        approach_height=settings.approach_height,
                                        speed=settings.probe_speed, approach_speed=speed))
              for p in (a, b)]
    cycle = float(np.mean([p.t[-1] - p.t[0] for p in probes]))
    durations = []
    for end in (a + 0.25 * (b - a), b):
        hover = lift_hover(robot, scene, np.vstack([a, end]), settings.approach_height,
                           settings.transfer_speed, q0=probes[0].q[-1])
        durations.append(float(hover.t[-1] - hover.t[0]))
    d1, d2 = 0.25 * float(np.linalg.norm(b - a)), float(np.linalg.norm(b - a))
    speed = (d2 - d1) / max(durations[1] - durations[0], 1e-9)
    over = max(0.0, durations[0] - d1 / speed)
    half = min(plan_length, 0.8 * float(min(surf.extent))) / 2
    line = np.linspace(c - [half, 0.0], c + [half, 0.0], 16)
    plan = {approach: trim_final_rest(lift_path(robot, scene, line, depth=settings.depth, approach_height=0.0,
                                                speed=settings.palpation_speed, approach=approach,
                                                retract=False))
            for approach in (False, True)}
    took = {k: float(p.t[-1] - p.t[0]) for k, p in plan.items()}
    overhead = took[False] - 2 * half / settings.palpation_speed + settle
    return TimeModel(probe_cycle=cycle, transfer_speed=speed, transfer_overhead=over,
                     palpation_speed=settings.palpation_speed, plan_overhead=max(overhead, 0.0),
                     contact_overhead=max(took[True] - took[False], 0.0))


def chart_time_model(robot_name: str, extent: tuple[float, float]) -> tuple[TimeModel, float]:
    """(TimeModel in the phantom chart, scale) of `robot_name` ("ur5", "dvrk_psm", "irep")
    on a phantom of `extent` (m), pressing the session's depth on the bundled 2tumors map:
    robot_time_model on the robot's default scene and executor
    settings over the simulated backend, its speeds times the chart scale (phantom chart
    m per scene chart m); the durations are the robot's own."""
    from hw_interfaces import connect
    from robots import load_robot

    from ..phantom import Phantom
    from .session import SESSION_SEARCH, build_scene, default_depth, executor_settings
    from .settings import Settings

    robot = load_robot(robot_name)
    scene, scale = build_scene(robot, extent)
    depth = default_depth(robot, Phantom.load("2tumors"))
    with connect(robot_name, backend="sim", scene=scene, robot=robot) as arm:
        ex = executor_settings(Settings(robot=robot_name), robot, arm, depth, SESSION_SEARCH["position_sd"])
    return in_phantom_chart(robot_time_model(robot, scene, ex), scale), scale


def in_phantom_chart(tm: TimeModel, scale: float) -> TimeModel:
    """`tm` (scene chart) for the phantom chart, `scale` phantom chart m per scene chart m:
    its speeds times scale, its durations the robot's own."""
    return replace(tm, transfer_speed=tm.transfer_speed * scale, palpation_speed=tm.palpation_speed * scale)
