"""Typed errors of the palpation package. Each message says what was wrong and what to do."""


class PalpationError(Exception):
    """Base class of every error raised by `palpation`."""


class ConfigError(PalpationError, ValueError):
    """A setting or option is unknown, missing or out of range."""


class PhantomError(PalpationError, ValueError):
    """A phantom (stiffness map) is malformed: not a grid, missing cells, NaN, negative."""


class InfeasiblePlanError(PalpationError):
    """No plan satisfies the constraints (start inside an obstacle, no free space)."""


class ObservationOrderError(PalpationError, RuntimeError):
    """An acquisition was told an observation that is not the belief's next one."""
