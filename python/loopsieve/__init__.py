"""loopsieve: robust pose-graph optimization.

>>> import loopsieve
>>> g = loopsieve.read("manhattan")          # a bundled dataset, or any g2o / TORO file
>>> r = loopsieve.optimize(g, method="l2")
>>> r.graph.write("manhattan_opt.g2o")

Outlier injection and evaluation (docs/evaluation.md):

>>> bad, labels = loopsieve.inject(g, scheme="mixed", outliers="30%", seed=1)
>>> r = loopsieve.optimize(bad)
>>> loopsieve.evaluate(r, loopsieve.truth("manhattan"), labels)["acceptance"]["accepted_outliers"]
1.0
"""

from . import datasets
from ._core import GraphError, LoopsieveError, ParameterError, ParseError, SolverError, __version__
from .graph import PoseGraph, read
from .inject import Labels, LabelsError, clean, inject, write_injected
from .interop import from_gtsam, from_open3d, to_gtsam, to_open3d
from .metrics import acceptance, ate, ate_umeyama, evaluate, rpe
from .online import Online, Replay, Update, replay
from .optimize import Result, methods, optimize, set_threads, threads
from .synthetic import generate
from .truth import Truth, load_trajectory, truth

__all__ = [
    "GraphError",
    "Labels",
    "LabelsError",
    "LoopsieveError",
    "Online",
    "ParameterError",
    "ParseError",
    "PoseGraph",
    "Replay",
    "Result",
    "SolverError",
    "Truth",
    "Update",
    "__version__",
    "acceptance",
    "ate",
    "ate_umeyama",
    "clean",
    "datasets",
    "evaluate",
    "from_gtsam",
    "from_open3d",
    "generate",
    "inject",
    "load_trajectory",
    "methods",
    "optimize",
    "read",
    "replay",
    "rpe",
    "set_threads",
    "threads",
    "to_gtsam",
    "to_open3d",
    "truth",
    "write_injected",
]
