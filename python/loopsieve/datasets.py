"""Bundled public pose graphs.

The package ships a set of public 2D and 3D pose graphs (g2o format) in its ``data/`` folder, described
by ``data/manifest.toml`` (one ``[[dataset]]`` table per graph, one ``[[groundtruth]]`` table per ground-truth
file) with provenance and licence notes in ``data/SOURCES.md``.

This module is pure Python (it does not import the compiled extension), so it can be used before the Rust
core is built::

    from loopsieve import datasets

    datasets.get("manhattan").path      # -> .../data/manhattan.g2o
    datasets.resolve("intel")           # a bundled name ...
    datasets.resolve("my_graph.g2o")    # ... or any existing file
    datasets.verify("csail")            # True if the file's sha256 matches the manifest

The data folder is ``$LOOPSIEVE_DATA`` if that variable is set, else the package's ``loopsieve/data``
folder (package data, installed with the wheel; the repository's ``data/`` is a link to it).
"""

from __future__ import annotations

import difflib
import hashlib
import os
import pathlib
from dataclasses import dataclass, field, fields
from functools import lru_cache
from typing import Any

try:  # Python >= 3.11
    import tomllib as _toml
except ModuleNotFoundError:  # pragma: no cover - exercised on Python < 3.11 only
    try:
        import tomli as _toml  # type: ignore[no-redef]
    except ModuleNotFoundError:
        _toml = None  # type: ignore[assignment]

__all__ = [
    "ENV_VAR",
    "MANIFEST",
    "Dataset",
    "GroundTruth",
    "UnknownDatasetError",
    "bundled",
    "data_dir",
    "get",
    "get_groundtruth",
    "groundtruths",
    "manifest",
    "names",
    "resolve",
    "sha256",
    "verify",
]

#: Environment variable that overrides the location of the data folder.
ENV_VAR = "LOOPSIEVE_DATA"
#: File name of the manifest inside the data folder.
MANIFEST = "manifest.toml"


@dataclass(frozen=True)
class Dataset:
    """One bundled pose graph, as described by a ``[[dataset]]`` table of ``data/manifest.toml``.

    Counts are computed from the file: ``vertices`` is the number of ``VERTEX_*`` lines, ``poses`` the number
    of distinct pose ids used by vertices or edges (edges-only files have ``vertices == 0``), ``odometry`` the
    number of edges with ``to == from + 1`` and ``loop_closures`` all other edges.
    """

    name: str
    file: str
    dimension: int
    vertices: int
    poses: int
    edges: int
    odometry: int
    loop_closures: int
    sha256: str
    source: str
    source_commit: str
    license: str
    attribution: str
    notes: str
    root: pathlib.Path = field(repr=False, compare=False)
    groundtruth: str | None = None
    timestamps: str | None = None
    #: The file needs ``read(..., repair_information=True)`` (some information matrices are indefinite).
    repair_information: bool = False

    @property
    def path(self) -> pathlib.Path:
        """Absolute path of the graph file."""
        return self.root / self.file

    @property
    def groundtruth_path(self) -> pathlib.Path | None:
        """Path of the ground-truth poses file, or ``None`` if the dataset has none."""
        return None if self.groundtruth is None else self.root / self.groundtruth

    @property
    def timestamps_path(self) -> pathlib.Path | None:
        """Path of the per-pose timestamps file (needed to match non-aligned ground truth), or ``None``."""
        return None if self.timestamps is None else self.root / self.timestamps

    @property
    def source_url(self) -> str:
        """Permanent GitHub link to the original file at the snapshot commit."""
        return _github_url(self.source, self.source_commit)


@dataclass(frozen=True)
class GroundTruth:
    """One ground-truth file, as described by a ``[[groundtruth]]`` table of ``data/manifest.toml``.

    ``kind`` is ``poses``, ``edges``, ``graph`` (true poses and noise-free measurements), ``gps-poses`` or
    ``timestamps``; ``aligned`` tells whether line/vertex *i* belongs to graph pose *i*; ``datasets`` lists
    the dataset names the file belongs to.
    """

    name: str
    file: str
    sha256: str
    kind: str
    format: str
    aligned: bool
    datasets: tuple[str, ...]
    source: str
    source_commit: str
    description: str
    root: pathlib.Path = field(repr=False, compare=False)

    @property
    def path(self) -> pathlib.Path:
        """Absolute path of the ground-truth file."""
        return self.root / self.file

    @property
    def source_url(self) -> str:
        """Permanent GitHub link to the original file at the snapshot commit."""
        return _github_url(self.source, self.source_commit)


class UnknownDatasetError(KeyError):
    """Raised by :func:`get` for a name that is not in the manifest (a :class:`KeyError`)."""

    def __str__(self) -> str:
        """Return the plain message (a bare KeyError would show its repr, quotes and escapes included)."""
        return str(self.args[0]) if self.args else ""


def _github_url(source: str, commit: str) -> str:
    repo, _, path = source.partition(":")
    return f"https://github.com/{repo}/blob/{commit}/{path}"


def _default_data_dir() -> pathlib.Path:
    """The package's own ``data`` folder (package data: in the wheel and in the checkout, where the
    repository's ``data/`` links to it)."""
    from importlib.resources import files

    return pathlib.Path(str(files("loopsieve") / "data"))


def data_dir() -> pathlib.Path:
    """Return the folder holding the bundled datasets and ``manifest.toml``.

    This is ``$LOOPSIEVE_DATA`` if the variable is set (and not empty), otherwise the package's own
    ``loopsieve/data`` folder (installed with the wheel; in the repository ``data/`` links to it).

    Raises:
        FileNotFoundError: if that folder does not exist; the message names where it looked.
    """
    env = os.environ.get(ENV_VAR)
    if env:
        path = pathlib.Path(env).expanduser()
        if not path.is_dir():
            raise FileNotFoundError(f"{ENV_VAR}={env!r} is set but {path} is not a directory")
        return path.resolve()
    path = _default_data_dir()
    if not path.is_dir():
        raise FileNotFoundError(
            f"bundled data folder not found at {path}; set {ENV_VAR} to a folder containing {MANIFEST}"
        )
    return path


_DATASET_FIELDS = {f.name for f in fields(Dataset)} - {"root"}
_GROUNDTRUTH_FIELDS = {f.name for f in fields(GroundTruth)} - {"root"}
_DATASET_OPTIONAL = {"groundtruth", "timestamps", "repair_information"}


def _pick(table: dict[str, Any], wanted: set[str], optional: set[str], what: str) -> dict[str, Any]:
    missing = sorted(wanted - optional - table.keys())
    if missing:
        label = table.get("name", "<unnamed>")
        raise ValueError(f"{MANIFEST}: {what} {label!r} lacks key(s) {', '.join(missing)}")
    # Unknown keys are ignored so that an older module can read a newer manifest.
    return {k: v for k, v in table.items() if k in wanted}


@lru_cache(maxsize=8)
def _load(path: str, mtime_ns: int) -> tuple[tuple[Dataset, ...], tuple[GroundTruth, ...]]:
    del mtime_ns  # only part of the cache key, so that edits to the manifest are picked up
    if _toml is None:  # pragma: no cover - Python < 3.11 without tomli
        raise ImportError("reading the dataset manifest needs Python >= 3.11 or the `tomli` package")
    manifest_path = pathlib.Path(path)
    with open(manifest_path, "rb") as fh:
        doc = _toml.load(fh)
    root = manifest_path.parent
    datasets = tuple(
        Dataset(root=root, **_pick(t, _DATASET_FIELDS, _DATASET_OPTIONAL, "dataset"))
        for t in doc.get("dataset", [])
    )
    truths = []
    for t in doc.get("groundtruth", []):
        kw = _pick(t, _GROUNDTRUTH_FIELDS, set(), "groundtruth")
        kw["datasets"] = tuple(kw["datasets"])
        truths.append(GroundTruth(root=root, **kw))
    seen: dict[str, str] = {}
    for entry in (*datasets, *truths):
        if entry.name in seen:
            raise ValueError(f"{MANIFEST}: name {entry.name!r} is used twice")
        seen[entry.name] = entry.file
    return datasets, tuple(truths)


def _tables() -> tuple[tuple[Dataset, ...], tuple[GroundTruth, ...]]:
    path = data_dir() / MANIFEST
    try:
        mtime_ns = path.stat().st_mtime_ns
    except FileNotFoundError:
        raise FileNotFoundError(f"dataset manifest not found: {path}") from None
    return _load(str(path), mtime_ns)


def manifest() -> list[Dataset]:
    """Return every bundled pose graph listed in ``manifest.toml``, in manifest order."""
    return list(_tables()[0])


def groundtruths() -> list[GroundTruth]:
    """Return every ground-truth file listed in ``manifest.toml``, in manifest order."""
    return list(_tables()[1])


def names() -> list[str]:
    """Return the names of the bundled pose graphs, in manifest order."""
    return [d.name for d in manifest()]


def _normalise(name: str) -> str:
    return name.strip().lower().replace("_", "-")


def _suggest(name: str, candidates: list[str]) -> list[str]:
    by_norm = {_normalise(c): c for c in candidates}
    return [by_norm[m] for m in difflib.get_close_matches(_normalise(name), list(by_norm), n=3, cutoff=0.6)]


def _lookup(name: str, entries: list[Any], what: str) -> Any:
    for entry in entries:  # exact name first
        if entry.name == name:
            return entry
    key = _normalise(name)  # then ignore case, surrounding blanks and '_' vs '-'
    for entry in entries:
        if _normalise(entry.name) == key:
            return entry
    valid = [e.name for e in entries]
    close = _suggest(name, valid)
    hint = f" Did you mean {' or '.join(repr(c) for c in close)}?" if close else ""
    raise UnknownDatasetError(f"unknown {what} {name!r}.{hint} Valid names: {', '.join(valid)}")


def get(name: str) -> Dataset:
    """Return the bundled pose graph called ``name`` (case and ``_``/``-`` are not significant).

    Raises:
        UnknownDatasetError: (a :class:`KeyError`) if there is no such dataset; the message suggests close
            matches and lists the valid names.
        FileNotFoundError: if the data folder or its manifest is missing.
    """
    return _lookup(name, manifest(), "dataset")


def get_groundtruth(name: str) -> GroundTruth:
    """Return the ground-truth file called ``name`` (see :func:`get` for the matching rules and errors)."""
    return _lookup(name, groundtruths(), "ground-truth file")


def resolve(name_or_path: str | os.PathLike[str]) -> pathlib.Path:
    """Turn a command-line style argument into a graph file path.

    An existing file path wins; otherwise the argument is looked up as a bundled dataset name (so a local
    file called ``ring`` shadows the bundled ``ring``).

    Raises:
        FileNotFoundError: if it is neither an existing file nor a bundled dataset, or if the bundled file
            is missing from the data folder.
    """
    path = pathlib.Path(os.fspath(name_or_path)).expanduser()
    if path.is_file():
        return path
    text = os.fspath(name_or_path)
    message = f"no file or bundled dataset named {text!r}; run `loopsieve datasets` to list them"
    try:
        dataset = get(text)
    except UnknownDatasetError:
        same_file = [d.name for d in manifest() if pathlib.PurePath(d.file).name == path.name]
        if same_file:  # e.g. "intel.g2o" is the file of "intel-vertigo", not of "intel"
            hint = f" (the bundled file {path.name!r} is dataset {same_file[0]!r})"
        else:
            close = _suggest(text, names())
            hint = f" (did you mean {' or '.join(repr(c) for c in close)}?)" if close else ""
        raise FileNotFoundError(message + hint) from None
    except FileNotFoundError as err:
        raise FileNotFoundError(f"{message} ({err})") from None
    if not dataset.path.is_file():
        raise FileNotFoundError(
            f"bundled dataset {dataset.name!r} should be at {dataset.path}, which is missing"
        )
    return dataset.path


def bundled(path: str | os.PathLike[str]) -> Dataset | None:
    """The manifest entry whose file is ``path``, or ``None`` (also when there is no data folder)."""
    try:
        target = pathlib.Path(path).resolve()
        return next((d for d in manifest() if d.path.resolve() == target), None)
    except (FileNotFoundError, ImportError):
        return None


def sha256(path: str | os.PathLike[str]) -> str:
    """Return the hex SHA-256 digest of the file at ``path``."""
    digest = hashlib.sha256()
    with open(path, "rb") as fh:
        for chunk in iter(lambda: fh.read(1 << 20), b""):
            digest.update(chunk)
    return digest.hexdigest()


def verify(name: str) -> bool:
    """Check a bundled file against the manifest.

    ``name`` is a dataset name or a ground-truth name. Returns ``True`` if the file exists and its SHA-256
    matches the manifest, ``False`` otherwise.

    Raises:
        UnknownDatasetError: if ``name`` is neither a dataset nor a ground-truth file.
    """
    try:
        entry: Dataset | GroundTruth = get(name)
    except UnknownDatasetError:
        try:
            entry = get_groundtruth(name)
        except UnknownDatasetError:
            valid = names() + [g.name for g in groundtruths()]
            close = _suggest(name, valid)
            hint = f" Did you mean {' or '.join(repr(c) for c in close)}?" if close else ""
            raise UnknownDatasetError(
                f"unknown dataset or ground-truth file {name!r}.{hint} Valid names: {', '.join(valid)}"
            ) from None
    return entry.path.is_file() and sha256(entry.path) == entry.sha256.lower()
