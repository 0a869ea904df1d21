"""Active search for stiff inclusions by palpation (Salman et al., ICRA 2018).

    import palpation as pp
    ph = pp.Phantom.load("2tumors")
    res = pp.run_search(ph, algorithm="aas", mode="discrete", budget=30, seed=0)
    res.recall[-1]
"""
from .errors import ConfigError, InfeasiblePlanError, PalpationError, PhantomError
from .gp import GaussianProcess
from .grid import Grid
from .phantom import Phantom
from .regions import Regions
from .search import SearchResult, run_search

__all__ = ["ConfigError", "GaussianProcess", "Grid", "InfeasiblePlanError", "PalpationError",
           "Phantom", "PhantomError", "Regions", "SearchResult", "run_search"]
