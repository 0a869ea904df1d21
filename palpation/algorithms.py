"""The registry of acquisitions by name: the built-in five, and any a user registers.

    import palpation as pp
    pp.register_acquisition("mine", MyAcquisition)   # a palpation.acquisition.Acquisition
    pp.run_search(phantom, algorithm="mine")

`make_acquisition(name, belief, **params)` builds one; the search passes `tau` (and
`theta` to AAS) and `seed` (a Generator, to "random") when the class takes them.
"""
from __future__ import annotations

import inspect

from .aas import ActiveAreaSearch
from .acquisition import Acquisition
from .belief import Belief
from .ei import ExpectedImprovement
from .errors import ConfigError
from .lse import LevelSetEstimation
from .random_search import RandomSearch
from .unc import UncertaintySampling

__all__ = ["ALGORITHMS", "register_acquisition", "make_acquisition", "algorithm_names"]

#: name -> Acquisition subclass
ALGORITHMS: dict[str, type[Acquisition]] = {
    c.name: c for c in (ActiveAreaSearch, LevelSetEstimation, UncertaintySampling,
                        ExpectedImprovement, RandomSearch)}


def register_acquisition(name: str, cls: type[Acquisition], *, replace: bool = False) -> None:
    """Make `cls` (a subclass of palpation.acquisition.Acquisition, built as
    cls(belief, **params)) available as algorithm `name`."""
    if not isinstance(name, str) or not name:
        raise ConfigError(f"an acquisition name must be a non-empty string, got {name!r}")
    if not (inspect.isclass(cls) and issubclass(cls, Acquisition)):
        raise ConfigError(f"acquisition {name!r} must be a subclass of palpation.acquisition.Acquisition, "
                          f"got {cls!r}")
    if name in ALGORITHMS and not replace and ALGORITHMS[name] is not cls:
        raise ConfigError(f"acquisition {name!r} is already registered ({ALGORITHMS[name].__name__}); "
                          "pass replace=True to override it")
    ALGORITHMS[name] = cls


def algorithm_names() -> list[str]:
    """The registered algorithm names."""
    return list(ALGORITHMS)


def make_acquisition(name: str, belief: Belief, **params) -> Acquisition:
    """Build the registered acquisition `name` on `belief` with `params`."""
    if name not in ALGORITHMS:
        raise ConfigError(f"unknown algorithm {name!r}; choose one of {algorithm_names()}")
    try:
        return ALGORITHMS[name](belief, **params)
    except TypeError as e:
        raise ConfigError(f"bad option for algorithm {name!r}: {e}") from None


def accepts(name: str, param: str) -> bool:
    """True when the acquisition `name` takes keyword `param` in its constructor."""
    sig = inspect.signature(ALGORITHMS[name].__init__)
    return param in sig.parameters or any(p.kind is p.VAR_KEYWORD for p in sig.parameters.values())
