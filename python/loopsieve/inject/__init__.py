"""Cleaning pose graphs and injecting labelled synthetic outlier loop closures.

The protocol is that of the CPS paper and its supplement (``docs/evaluation.md`` has the full
specification, including the exact order of the random draws)::

    import loopsieve as ls
    g, removed = ls.clean(ls.read("manhattan"))            # 145 duplicate pose pairs removed
    bad, labels = ls.inject(ls.read("manhattan"), scheme="mixed", outliers="30%", seed=1)
    ls.write_injected(bad, labels, "m.g2o")                # m.g2o and m.labels.json

Every random number comes from one ``numpy.random.default_rng(seed)`` (PCG64) in a fixed order, so the
same seed and parameters give the same file on any machine with the same numpy stream (numpy keeps the
PCG64 stream and the ``integers``/``normal``/``random`` algorithms of ``Generator`` stable; the numpy
version is recorded in the labels).

The package: :mod:`.labels` (:class:`Labels`, their file and checks), :mod:`.common` (cleaning, the
outlier count, the draws, the information matrix, the free pose pairs), :mod:`.schemes` (one function
per scheme behind :data:`SCHEMES`, name → function, and :data:`SCHEME_DEFAULTS`) and :mod:`.core`
(:func:`inject`, the dispatcher; :func:`resolve_options`, the checked options of a scheme).
"""

from .common import clean, outlier_count, parse_outliers
from .core import OPTION_NAMES as OPTION_NAMES
from .core import inject, resolve_options
from .labels import GENERATOR as GENERATOR
from .labels import LABELS_FORMAT as LABELS_FORMAT
from .labels import (
    Labels,
    LabelsError,
    edges_sha256,
    labels_path_for,
    write_injected,
)
from .schemes import MIXED_EDGE_TRIES as MIXED_EDGE_TRIES
from .schemes import SCHEME_DEFAULTS as SCHEME_DEFAULTS
from .schemes import SCHEMES

__all__ = [
    "SCHEMES",
    "Labels",
    "LabelsError",
    "clean",
    "edges_sha256",
    "inject",
    "labels_path_for",
    "outlier_count",
    "parse_outliers",
    "resolve_options",
    "write_injected",
]
