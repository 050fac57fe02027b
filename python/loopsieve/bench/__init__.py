"""The experiment harness: sweeps of injected graphs × methods into a SQLite store (``loopsieve bench``),
and the report drawn from it (``loopsieve report``). See docs/experiments.md."""

from .experiment import (
    PRESETS,
    Case,
    Config,
    Experiment,
    ExperimentError,
    load,
    parse_method,
    parse_scheme,
    preset,
)
from .runner import default_cache, execute, sweep
from .store import Store, read_rows

__all__ = [
    "PRESETS",
    "Case",
    "Config",
    "Experiment",
    "ExperimentError",
    "Store",
    "default_cache",
    "execute",
    "load",
    "parse_method",
    "parse_scheme",
    "preset",
    "read_rows",
    "sweep",
]
