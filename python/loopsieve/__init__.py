"""loopsieve: robust pose-graph optimization.

>>> import loopsieve
>>> g = loopsieve.read("manhattan")          # a bundled dataset, or any g2o / TORO file
>>> r = loopsieve.optimize(g, method="l2")
>>> r.graph.write("manhattan_opt.g2o")
"""

from . import datasets
from ._core import GraphError, LoopsieveError, ParameterError, ParseError, SolverError, __version__
from .graph import PoseGraph, read
from .optimize import Result, methods, optimize

__all__ = [
    "GraphError",
    "LoopsieveError",
    "ParameterError",
    "ParseError",
    "PoseGraph",
    "Result",
    "SolverError",
    "__version__",
    "datasets",
    "methods",
    "optimize",
    "read",
]
