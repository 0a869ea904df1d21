"""Active search for stiff inclusions by palpation (Salman et al., ICRA 2018).

    import palpation as pp
    ph = pp.Phantom.load("2tumors")
    res = pp.run_search(ph, algorithm="aas", mode="discrete", budget=30, seed=0)
    res.recall[-1], res.t[-1]            # recall, and robot time (s) of the last measurement

The core (this package but `palpation.app`) knows no robot: the search loop
(`palpation.loop`) runs against an Executor (`palpation.executor`); `palpation.app`
puts a robot behind it.
"""
from .algorithms import register_acquisition
from .errors import ConfigError, InfeasiblePlanError, PalpationError, PhantomError
from .executor import Executor, Measurements, PhantomExecutor
from .gp import GaussianProcess
from .grid import Grid
from .options import PlannerOptions, SearchOptions, TimeModel
from .phantom import Phantom
from .regions import Regions
from .search import SearchResult, run_search

__all__ = ["ConfigError", "Executor", "GaussianProcess", "Grid", "InfeasiblePlanError", "Measurements",
           "PalpationError", "Phantom", "PhantomError", "PhantomExecutor", "PlannerOptions", "Regions",
           "SearchOptions", "SearchResult", "TimeModel", "register_acquisition", "run_search"]
