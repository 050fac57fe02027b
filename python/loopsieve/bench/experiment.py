"""What a sweep runs: datasets × injection schemes × outlier percentages × seeds × method configurations.

An experiment comes from a TOML file, from flags, or from a named preset (:data:`PRESETS`)::

    name = "my-sweep"
    datasets = ["csail", "intel"]
    schemes = ["random", "mixed", "group(group_size=5)"]
    percents = [10, 30, 50]
    seeds = [1, 2, 3]                      # or seeds = "1-10"
    methods = ["cps", "cps(sigma_pro=0.02)", "sc(sigma=0.1)", "dcs(phi=5)", "ofcc"]

A scheme or method is ``name`` or ``name(key=value, …)``; method parameters are checked against the
registry (``loopsieve methods``), scheme parameters against :func:`loopsieve.inject`'s keywords.
Percentages are of all loop closures after injection (the paper's definition). ``studies`` adds extra
method configurations for some datasets only (the paper's σ_ip study)::

    [[studies]]
    name = "sigma_ip"
    datasets = ["csail", "intel", "bicocca"]
    schemes = ["mixed"]
    methods = ["cps(sigma_pro=0.01)", "cps(sigma_pro=0.1)", "cps(sigma_pro=1)"]
"""

from __future__ import annotations

import dataclasses
import inspect
import pathlib
import re
import sys
from typing import Any, Union

from .. import _core
from ..optimize import method_names, parse_param

if sys.version_info >= (3, 11):
    import tomllib
else:  # pragma: no cover
    import tomli as tomllib

_CALL = re.compile(r"^\s*([A-Za-z0-9_+\-]+)\s*(?:\((.*)\))?\s*$")


class ExperimentError(_core.ParameterError):
    """An experiment file or flag that cannot be understood."""


@dataclasses.dataclass(frozen=True)
class Config:
    """A method or scheme with parameters, written ``name(key=value, …)``."""

    name: str
    params: tuple[tuple[str, Any], ...] = ()

    @property
    def kwargs(self) -> dict[str, Any]:
        return dict(self.params)

    def __str__(self) -> str:
        if not self.params:
            return self.name
        return f"{self.name}({', '.join(f'{k}={_fmt(v)}' for k, v in self.params)})"


def _fmt(v: Any) -> str:
    if isinstance(v, bool):
        return "true" if v else "false"
    if isinstance(v, float):
        return f"{v:g}"
    return str(v)


def _split_args(text: str) -> list[str]:
    return [a.strip() for a in text.split(",") if a.strip()] if text else []


def parse_method(text: str) -> Config:
    """``"sc(sigma=0.1)"`` → ``Config("sc", (("sigma", 0.1),))``, typed and checked by the registry."""
    m = _CALL.match(text)
    if not m:
        raise ExperimentError(f"cannot read method configuration {text!r}; write name or name(key=value, …)")
    name = m.group(1)
    if name not in method_names():
        raise ExperimentError(f"unknown method {name!r} in {text!r}; available: {', '.join(method_names())}")
    params = tuple(sorted(parse_param(name, a) for a in _split_args(m.group(2) or "")))
    return Config(name, params)


def _schemes() -> tuple[str, ...]:
    from ..inject import SCHEMES as INJECT_SCHEMES

    return (*INJECT_SCHEMES, "none")


#: The injection schemes (:data:`loopsieve.inject.SCHEMES`) and ``none`` (the dataset as it is).
SCHEMES = _schemes()


def _inject_keywords() -> dict[str, Any]:
    from ..inject import inject

    sig = inspect.signature(inject)
    skip = {"graph", "scheme", "outliers", "count", "seed"}
    return {k: p.default for k, p in sig.parameters.items() if k not in skip}


def parse_scheme(text: str) -> Config:
    """``"group(group_size=5)"`` → ``Config("group", (("group_size", 5),))``."""
    m = _CALL.match(text)
    if not m or m.group(1) not in SCHEMES:
        raise ExperimentError(f"unknown injection scheme {text!r}; available: {', '.join(SCHEMES)}")
    known = _inject_keywords()
    params = []
    for a in _split_args(m.group(2) or ""):
        if "=" not in a:
            raise ExperimentError(f"scheme parameter {a!r} in {text!r}: expected key=value")
        k, v = (s.strip() for s in a.split("=", 1))
        if k not in known:
            raise ExperimentError(f"scheme {m.group(1)!r} has no parameter {k!r}; known: {', '.join(known)}")
        params.append((k, _coerce_like(v, known[k], k)))
    if m.group(1) != "none":
        from ..inject import resolve_options

        try:  # a sweep is checked whole before it runs: values, and options the scheme does not take
            resolve_options(m.group(1), **dict(params))
        except _core.ParameterError as e:
            raise ExperimentError(f"scheme {text!r}: {e}") from None
    return Config(m.group(1), tuple(sorted(params)))


def _coerce_like(v: str, default: Any, name: str) -> Any:
    try:
        if isinstance(default, bool):
            if v.lower() not in ("true", "false"):
                raise ValueError
            return v.lower() == "true"
        if isinstance(default, int):
            return int(v)
        if isinstance(default, float):
            return float(v)
        if default is None:  # a scheme's own default (inject's None): a number if it reads as one
            for kind in (int, float):
                try:
                    return kind(v)
                except ValueError:
                    pass
            return v
    except ValueError:
        raise ExperimentError(f"scheme parameter {name}: {v!r} is not a {type(default).__name__}") from None
    return v


#: Most seeds one sweep may ask for (a typo such as 1-1000000 is refused before anything is built).
MAX_SEEDS = 100_000


def parse_seeds(value: Union[str, int, list]) -> list[int]:
    """``[1, 2]``, ``3`` or ``"1-10"``: integers in [0, 2^63), at most :data:`MAX_SEEDS`."""
    if isinstance(value, bool):
        raise ExperimentError(f"seeds {value!r}: expected 1-10, 1,2,3 or a list")
    if isinstance(value, int):
        seeds = [value]
    elif isinstance(value, list):
        try:
            seeds = [int(v) for v in value]
        except (TypeError, ValueError):
            raise ExperimentError(f"seeds {value!r}: expected a list of integers") from None
    else:
        text = str(value).strip()
        m = re.fullmatch(r"(\d+)\s*-\s*(\d+)", text)
        if m:
            lo, hi = int(m.group(1)), int(m.group(2))
            if hi < lo:
                raise ExperimentError(f"seeds {text!r}: the range is empty")
            if hi - lo + 1 > MAX_SEEDS:
                raise ExperimentError(f"seeds {text!r}: {hi - lo + 1} seeds; at most {MAX_SEEDS} per sweep")
            seeds = list(range(lo, hi + 1))
        else:
            try:
                seeds = [int(s) for s in text.split(",")]
            except ValueError:
                raise ExperimentError(f"seeds {text!r}: expected 1-10, 1,2,3 or a list") from None
    bad = [x for x in seeds if not 0 <= x < 2**63]
    if bad:
        raise ExperimentError(f"seed {bad[0]}: seeds are integers in [0, 2^63)")
    if len(seeds) > MAX_SEEDS:
        raise ExperimentError(f"{len(seeds)} seeds; at most {MAX_SEEDS} per sweep")
    return seeds


@dataclasses.dataclass(frozen=True)
class Case:
    """One run: a dataset, an injection, a seed and a method configuration."""

    dataset: str
    scheme: Config
    percent: float
    seed: int
    method: Config
    study: str = ""


@dataclasses.dataclass
class Experiment:
    name: str
    datasets: list[str]
    schemes: list[Config]
    percents: list[float]
    seeds: list[int]
    methods: list[Config]
    studies: list[dict] = dataclasses.field(default_factory=list)

    def cases(self) -> list[Case]:
        out = [
            Case(d, s, p, seed, m)
            for d in self.datasets
            for s in self.schemes
            for p in self.percents
            for seed in self.seeds
            for m in self.methods
        ]
        for st in self.studies:
            out += [
                Case(d, s, p, seed, m, st["name"])
                for d in st["datasets"]
                for s in st["schemes"]
                for p in st["percents"]
                for seed in st["seeds"]
                for m in st["methods"]
            ]
        # a configuration listed twice runs once
        seen, unique = set(), []
        for c in out:
            key = (c.dataset, c.scheme, c.percent, c.seed, c.method)
            if key not in seen:
                seen.add(key)
                unique.append(c)
        return unique


def _percents(values) -> list[float]:
    """Outlier percentages; 0 only makes sense with the scheme ``none`` (the dataset as it is)."""
    from ..inject import parse_outliers

    out = []
    for v in values if isinstance(values, list) else [values]:
        if v in (0, "0", "0%"):
            out.append(0.0)
            continue
        out.append(parse_outliers(f"{v}%" if isinstance(v, (int, float)) else str(v)))
    return out


def from_dict(d: dict, *, where: str = "experiment") -> Experiment:
    known = {"name", "datasets", "schemes", "percents", "seeds", "methods", "studies"}
    unknown = sorted(set(d) - known)
    if unknown:
        raise ExperimentError(
            f"{where}: unknown key(s) {', '.join(unknown)}; known: {', '.join(sorted(known))}"
        )
    for key in ("datasets", "methods"):
        if not d.get(key):
            raise ExperimentError(f"{where}: {key!r} is required and must not be empty")
    base = Experiment(
        name=str(d.get("name", "sweep")),
        datasets=[str(x) for x in d["datasets"]],
        schemes=[parse_scheme(s) for s in d.get("schemes", ["random"])],
        percents=_percents(d.get("percents", [10, 20, 30, 40, 50])),
        seeds=parse_seeds(d.get("seeds", [1])),
        methods=[parse_method(m) for m in d["methods"]],
    )
    _check_percents(base.schemes, base.percents, where)
    _check_datasets(base.datasets, where)
    for k, st in enumerate(d.get("studies", [])):
        w = f"{where}: studies[{k}]"
        if "methods" not in st or "name" not in st:
            raise ExperimentError(f"{w}: needs name and methods")
        base.studies.append(
            {
                "name": str(st["name"]),
                "datasets": [str(x) for x in st.get("datasets", base.datasets)],
                "schemes": [parse_scheme(s) for s in st.get("schemes", [str(s) for s in base.schemes])],
                "percents": _percents(st.get("percents", base.percents)),
                "seeds": parse_seeds(st.get("seeds", base.seeds)),
                "methods": [parse_method(m) for m in st["methods"]],
            }
        )
        _check_percents(base.studies[-1]["schemes"], base.studies[-1]["percents"], w)
        _check_datasets(base.studies[-1]["datasets"], w)
    return base


def _check_datasets(names: list[str], where: str) -> None:
    """Every dataset is a bundled name or an existing file (read when the sweep runs)."""
    from .. import datasets

    for name in names:
        try:
            path = datasets.resolve(name)
        except (FileNotFoundError, KeyError) as e:
            raise ExperimentError(f"{where}: {str(e).strip(chr(39) + chr(34))}") from None
        if not path.is_file():
            raise ExperimentError(f"{where}: dataset {name!r} is not a file")


def _check_percents(schemes: list[Config], percents: list[float], where: str) -> None:
    """0 % outliers means the dataset as it is: only with the scheme ``none``."""
    injecting = [s.name for s in schemes if s.name != "none"]
    if 0.0 in percents and injecting:
        raise ExperimentError(
            f"{where}: 0 % outliers with scheme {injecting[0]!r}; "
            "use the scheme 'none' for a dataset as it is"
        )


def load(path: Union[str, pathlib.Path]) -> Experiment:
    """Reads a TOML experiment file."""
    path = pathlib.Path(path)
    try:
        d = tomllib.loads(path.read_text())
    except FileNotFoundError:
        raise ExperimentError(f"experiment file {path} not found") from None
    except tomllib.TOMLDecodeError as e:
        raise ExperimentError(f"{path}: {e}") from None
    return from_dict(d, where=str(path))


PAPER_METHODS = ["cps", "ofcc", "sc(sigma=0.1)", "sc(sigma=1)", "dcs(phi=1)", "dcs(phi=5)"]
SIGMA_IP = [f"cps(sigma_pro={s})" for s in (0.01, 0.02, 0.05, 0.1, 0.2, 0.5, 1.0)]
#: The robustness preset's methods: every registered robust method at its defaults (the M-estimators by
#: cauchy, the pcm pipelines by pcm).
ROBUSTNESS_METHODS = ["cps+", "cps", "dcs", "sc", "gnc", "maxmix", "pcm", "ofcc", "cauchy", "l2"]
#: Its 3D study's: gnc and ofcc left out (gnc takes minutes per sphere2500 run, docs/methods.md 'Pruning').
ROBUSTNESS_3D_METHODS = ["cps+", "cps", "dcs", "sc", "maxmix", "pcm", "cauchy", "l2"]

#: Named experiments. ``paper``: the CPS paper's protocol (../docs/experiments.md); ``robustness``: every
#: outlier generator and the real Bicocca files (docs/evaluation.md); ``demo``: a small sweep for
#: ``make demo``.
PRESETS: dict[str, dict] = {
    "paper": {
        "name": "paper",
        "datasets": ["csail", "manhattan", "intel"],
        "schemes": ["random", "mixed"],
        "percents": [10, 20, 30, 40, 50],
        "seeds": "1-10",
        "methods": PAPER_METHODS,
        "studies": [
            {
                "name": "sigma_ip",
                "datasets": ["csail", "intel"],
                "schemes": ["mixed"],
                "percents": [10, 30, 50],
                "seeds": "1-3",
                "methods": SIGMA_IP,
            },
            {
                # Bicocca with its own (real) false loop closures: the Bicocca table and σ_ip study
                "name": "sigma_ip",
                "datasets": ["bicocca"],
                "schemes": ["none"],
                "percents": [0],
                "seeds": [1],
                "methods": SIGMA_IP + PAPER_METHODS[1:],
            },
        ],
    },
    "robustness": {
        # issue 12: every outlier generator, 2D graphs of 1k–3.5k poses, the real Bicocca files, sphere2500
        # and garage at 20 % (one seed); 31 min on 2 cores (2026-12-17)
        "name": "robustness",
        "datasets": ["csail", "intel", "manhattan", "m3500"],
        "schemes": ["random", "mixed", "vertigo", "risam", "aliasing"],
        "percents": [10, 30, 50],
        "seeds": "1-2",
        "methods": ROBUSTNESS_METHODS,
        "studies": [
            {
                "name": "bicocca",
                "datasets": ["bicocca", "bicocca-0.25", "bicocca-0.5", "bicocca-0.75", "bicocca-strict"],
                "schemes": ["none"],
                "percents": [0],
                "seeds": [1],
                "methods": ROBUSTNESS_METHODS,
            },
            {
                # torus3d and cubicle are left out: 1–4 min per run, and on torus3d every robust method
                # ends ≈ 5 m from its least-squares truth (from the file's poses), which none reaches
                "name": "3d",
                "datasets": ["sphere2500", "garage"],
                "schemes": ["random", "mixed", "aliasing"],
                "percents": [20],
                "seeds": [1],
                "methods": ROBUSTNESS_3D_METHODS,
            },
        ],
    },
    "demo": {
        "name": "demo",
        "datasets": ["csail", "intel"],
        "schemes": ["random", "mixed"],
        "percents": [10, 30, 50],
        "seeds": "1-2",
        "methods": PAPER_METHODS,
    },
}


def preset(name: str) -> Experiment:
    if name not in PRESETS:
        raise ExperimentError(f"unknown preset {name!r}; available: {', '.join(PRESETS)}")
    return from_dict(PRESETS[name], where=f"preset {name}")
