"""Retraction after a safety stop or a guard trip: planned, then streamed through the checks.

`retract(arm, height)`:

1. a stopped arm (FAULT) holds for `settle` seconds (fresh readings of the held arm, not
   the sample that stopped it), then is re-armed (`enable()`; into recovery while the
   contact force is still over the cap, see `hw_interfaces.safety`);
2. the retraction is planned from where the arm holds, off the servo tick, while the
   arm keeps holding (`arm.planner.retraction`: up the tool axis, IK with the joint
   limits and the collision dampers, timed like any trajectory);
3. it is streamed by `dry_run`, through every check of the safety layer.

When there is no safe retraction (re-arming refused, no plan or a planner that does not
answer in time, the retraction stopped too, a backend that stops answering), the arm
holds where it is and says so: a `NoSafeRetraction` stop, logged on /<arm>/safety and
recorded in `arm.safety.events`, is raised with the reason.
"""
from __future__ import annotations

from typing import Any, Optional

from .dryrun import DryRunReport, dry_run
from .errors import HardwareError, NoSafeRetraction, PlanningError, StateError

__all__ = ["retract"]


def retract(arm: Any, height: float, speed: Optional[float] = None,
            settle: float = 0.2) -> DryRunReport:
    """Retract the tip `height` (m) up the tool axis from where `arm` (an Adapter) holds,
    at `speed` (m/s, default the planner's), re-armed after `settle` s when stopped.
    Returns the retraction's DryRunReport (ok); raises NoSafeRetraction (the arm held)
    as the module docstring says."""
    safety = arm.safety
    try:
        if safety.fault is not None:
            arm.clock.sleep(settle)
            arm.enable()
        q_hold, _ = arm.setpoint_js()
        if arm.planner is None:
            raise PlanningError("the adapter has no scene to plan in (connect with a scene)")
        traj = arm.planner.retraction(q_hold, height, speed)
        rep = dry_run(arm, traj)
    except NoSafeRetraction:
        raise
    except (StateError, PlanningError) as exc:
        raise _hold(arm, f"no safe retraction: {' '.join(str(exc).split())}") from exc
    except HardwareError as exc:  # a stop during the approach, a backend that stops answering
        raise _hold(arm, f"no safe retraction: {type(exc).__name__}: {' '.join(str(exc).split())}") from exc
    if rep.stop is not None:
        raise _hold(arm, f"no safe retraction: the retraction was stopped too ({rep.stop.cause}: "
                         f"{rep.stop.message})") from rep.stop
    return rep


def _hold(arm: Any, message: str) -> NoSafeRetraction:
    """Hold and record a NoSafeRetraction stop (logged even when the backend is gone)."""
    return arm.safety.stop(NoSafeRetraction(
        f"{message}; the arm holds where it is (FAULT): clear the cause, then enable() and "
        "retract, or unload the arm by hand", arm.clock.now()))
