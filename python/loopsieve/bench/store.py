"""The results store: one SQLite row per run, committed as it finishes.

A run's ``key`` is the SHA-256 of what determines its result — the dataset's content hash, the
scheme and its parameters, the percentage, the seed, the method and its parameters — so re-running a
sweep skips finished rows, and the same run under another experiment name is not repeated.
Schema: docs/experiments.md.
"""

from __future__ import annotations

import hashlib
import json
import pathlib
import sqlite3
import time
from typing import Any, Callable, Optional, Union

SCHEMA = """
CREATE TABLE IF NOT EXISTS runs (
    key TEXT PRIMARY KEY,
    experiment TEXT NOT NULL,
    study TEXT NOT NULL,
    dataset TEXT NOT NULL,
    dataset_sha256 TEXT NOT NULL,
    scheme TEXT NOT NULL,
    scheme_params TEXT NOT NULL,
    percent REAL NOT NULL,
    seed INTEGER NOT NULL,
    method TEXT NOT NULL,
    method_config TEXT NOT NULL,
    method_params TEXT NOT NULL,
    status TEXT NOT NULL,
    error TEXT,
    n_inliers INTEGER,
    n_outliers INTEGER,
    ate REAL,
    ate_rmse REAL,
    rotation_rmse_deg REAL,
    ape_umeyama_rmse REAL,
    rpe_rmse REAL,
    accepted_outliers INTEGER,
    rejected_inliers INTEGER,
    precision REAL,
    recall REAL,
    f1 REAL,
    iterations INTEGER,
    seconds REAL,
    stage_seconds TEXT,
    truth_source TEXT,
    loopsieve_version TEXT,
    host TEXT,
    finished_at TEXT
);
"""

COLUMNS = [
    "key",
    "experiment",
    "study",
    "dataset",
    "dataset_sha256",
    "scheme",
    "scheme_params",
    "percent",
    "seed",
    "method",
    "method_config",
    "method_params",
    "status",
    "error",
    "n_inliers",
    "n_outliers",
    "ate",
    "ate_rmse",
    "rotation_rmse_deg",
    "ape_umeyama_rmse",
    "rpe_rmse",
    "accepted_outliers",
    "rejected_inliers",
    "precision",
    "recall",
    "f1",
    "iterations",
    "seconds",
    "stage_seconds",
    "truth_source",
    "loopsieve_version",
    "host",
    "finished_at",
]


def run_key(
    dataset_sha256: str,
    scheme: str,
    scheme_params: dict,
    percent: float,
    seed: int,
    method: str,
    method_params: dict,
    truth: str = "optimum",
) -> str:
    """The identity of one run. ``truth``: what its ATE is measured against; ``optimum`` (the
    default of most datasets) leaves the key as it always was, any other truth (bicocca's GPS)
    makes a run of its own, so a store never mixes ATEs against different truths."""
    parts = [
        dataset_sha256,
        scheme,
        sorted(scheme_params.items()),
        float(percent),
        int(seed),
        method,
        sorted(method_params.items()),
    ]
    if truth != "optimum":
        parts.append(["truth", truth])
    what = json.dumps(parts, sort_keys=True, default=str)
    return hashlib.sha256(what.encode()).hexdigest()


class StoreError(ValueError):
    """The file is not a loopsieve results store (or not readable as one); it was not changed."""


def _check_store(path: pathlib.Path) -> bool:
    """True when ``path`` is a loopsieve store, False when it is an empty file or an empty SQLite
    database (one may be made of it); raises :class:`StoreError` for anything else, opening it
    read-only so that it is never changed."""
    if path.stat().st_size == 0:
        return False
    try:
        db = sqlite3.connect(f"file:{path}?mode=ro", uri=True)
        try:
            tables = {t for (t,) in db.execute("SELECT name FROM sqlite_master WHERE type = 'table'")}
            cols = {c[1] for c in db.execute("PRAGMA table_info(runs)")} if "runs" in tables else set()
        finally:
            db.close()
    except sqlite3.Error as e:
        raise StoreError(
            f"{path} is not a loopsieve results store ({e}); give --db a new file or an existing store"
        ) from None
    if not tables:
        return False
    missing = set(COLUMNS) - cols
    if missing:
        what = (
            "has no table 'runs'"
            if "runs" not in tables
            else f"lacks the columns {', '.join(sorted(missing))}"
        )
        raise StoreError(
            f"{path} is an SQLite file that {what}: not a loopsieve results store; it was not changed "
            "(give --db a new file or an existing store)"
        )
    return True


def check_store_path(path: Union[str, pathlib.Path]) -> None:
    """Raises :class:`StoreError` unless ``path`` is missing, empty or a loopsieve store (read-only
    check: nothing is created or changed)."""
    path = pathlib.Path(path)
    if path.is_dir():
        raise StoreError(f"{path} is a folder; give --db a file")
    if path.exists():
        _check_store(path)


def _retry_locked(fn: Callable[[], Any], seconds: float = 60.0) -> Any:
    """Runs ``fn``, again after a short pause while SQLite says the database is locked, for at most
    ``seconds``. The busy timeout covers ordinary locks; a journal-mode change by another sweep that
    closes (WAL back to DELETE) can answer "locked" at once, without waiting, to one that opens."""
    deadline = time.monotonic() + seconds
    pause = 0.02
    while True:
        try:
            return fn()
        except sqlite3.OperationalError as e:
            if ("locked" not in str(e) and "busy" not in str(e)) or time.monotonic() > deadline:
                raise
        time.sleep(pause)
        pause = min(2 * pause, 0.5)


class Store:
    """A SQLite results file: created when missing; an existing file is used only when it is a
    loopsieve store (anything else is refused, unchanged). ``readonly``: opened for reading only,
    never created or changed (what ``report`` uses)."""

    def __init__(self, path: Union[str, pathlib.Path], *, readonly: bool = False) -> None:
        self.path = pathlib.Path(path)
        self.readonly = readonly
        if readonly:
            if not self.path.is_file():
                raise FileNotFoundError(f"results store {self.path} not found")
            if not _check_store(self.path):
                raise StoreError(f"{self.path} is an empty file, not a loopsieve results store")
            self.db = sqlite3.connect(f"file:{self.path}?mode=ro", uri=True, timeout=60)
            return
        check_store_path(self.path)
        self.path.parent.mkdir(parents=True, exist_ok=True)
        self.db = sqlite3.connect(self.path, timeout=60)
        _retry_locked(self._open_schema)

    def _open_schema(self) -> None:
        self.db.execute("PRAGMA journal_mode=WAL")
        self.db.executescript(SCHEMA)
        self.db.commit()

    def close(self) -> None:
        if not self.readonly:
            # back to a plain journal when the last writer leaves: the file is then one file again,
            # and a read-only open (`report`) creates no -wal/-shm beside it
            try:
                self.db.execute("PRAGMA busy_timeout = 200")
                self.db.execute("PRAGMA journal_mode=DELETE")
            except sqlite3.OperationalError:
                pass  # another sweep still writes to it; it switches back when it closes
        self.db.close()

    def __enter__(self) -> Store:
        return self

    def __exit__(self, *exc) -> None:
        self.close()

    def finished(self) -> set[str]:
        """Keys of the runs already stored (failed ones included: they are not retried unless
        ``retry_failed`` is passed to the sweep)."""
        return {k for (k,) in self.db.execute("SELECT key FROM runs")}

    def failed(self) -> set[str]:
        return {k for (k,) in self.db.execute("SELECT key FROM runs WHERE status != 'ok'")}

    def put(self, row: dict[str, Any]) -> None:
        """Inserts (or replaces) one run and commits."""
        values = [_sql(row.get(c)) for c in COLUMNS]
        marks = ", ".join("?" for _ in COLUMNS)
        sql = f"INSERT OR REPLACE INTO runs ({', '.join(COLUMNS)}) VALUES ({marks})"

        def once() -> None:
            try:
                self.db.execute(sql, values)
                self.db.commit()
            except sqlite3.OperationalError:
                self.db.rollback()
                raise

        _retry_locked(once)

    def rows(self, where: str = "", args: tuple = ()) -> list[dict[str, Any]]:
        cur = self.db.execute(f"SELECT {', '.join(COLUMNS)} FROM runs {where} ORDER BY key", args)
        return [dict(zip(COLUMNS, r)) for r in cur.fetchall()]

    def count(self) -> int:
        return int(self.db.execute("SELECT COUNT(*) FROM runs").fetchone()[0])


def _sql(v: Any) -> Any:
    if isinstance(v, (dict, list)):
        return json.dumps(v, sort_keys=True)
    if v is None or isinstance(v, (str, int, float)):
        return v
    try:  # numpy scalars
        return v.item()
    except AttributeError:
        return str(v)


def read_rows(path: Union[str, pathlib.Path], status: Optional[str] = "ok") -> list[dict[str, Any]]:
    with Store(path, readonly=True) as s:
        return s.rows("WHERE status = ?", (status,)) if status else s.rows()
