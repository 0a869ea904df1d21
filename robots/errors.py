"""Typed errors of the robot layer. Each message says what was wrong and what to do."""


class RobotError(Exception):
    """Base class of every error raised by `robots`."""


class ModelError(RobotError, ValueError):
    """A robot description (URDF, parameters) is malformed or inconsistent."""


class UnreachableError(RobotError):
    """A target pose or surface point cannot be reached within tolerance."""


class JointLimitError(RobotError, ValueError):
    """A joint configuration or motion is beyond the robot's limits."""


class CollisionError(RobotError):
    """A configuration or path brings the robot closer to the scene than the margin."""


class PathError(RobotError, ValueError):
    """A surface path is malformed (NaN, wrong shape) or crosses a restricted region."""
