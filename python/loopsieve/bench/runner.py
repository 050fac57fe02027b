"""Runs an experiment's cases into a results store: local worker processes or a Dask cluster.

Every case is one task: inject (cached by content hash), optimise, evaluate against the dataset's
truth, return one row. The parent process writes each row to the store as it arrives, so killing a
sweep loses at most the runs in flight, and the next sweep skips every stored key.
"""

from __future__ import annotations

import concurrent.futures
import datetime
import os
import pathlib
import platform
import time
from typing import Any, Callable, Optional, Union

from .experiment import Case, Experiment
from .store import Store, run_key


def default_cache() -> pathlib.Path:
    base = os.environ.get("LOOPSIEVE_CACHE") or os.path.join(
        os.environ.get("XDG_CACHE_HOME", os.path.expanduser("~/.cache")), "loopsieve"
    )
    return pathlib.Path(base) / "injected"


def _dataset_sha(name: str, memo: dict[str, str]) -> str:
    if name not in memo:
        from ..graph import read

        memo[name] = read(name).sha256()
    return memo[name]


def task_of(exp: Experiment, case: Case, sha: str, cache: pathlib.Path) -> dict[str, Any]:
    """The picklable description of one run (what workers receive)."""
    from ..truth import default_source

    scheme_params = case.scheme.kwargs
    percent = 0.0 if case.scheme.name == "none" else case.percent
    truth_kind = default_source(case.dataset)
    return {
        "key": run_key(
            sha,
            case.scheme.name,
            scheme_params,
            percent,
            case.seed,
            case.method.name,
            case.method.kwargs,
            truth=truth_kind,
        ),
        "experiment": exp.name,
        "study": case.study,
        "dataset": case.dataset,
        "dataset_sha256": sha,
        "scheme": case.scheme.name,
        "scheme_params": scheme_params,
        "percent": percent,
        "seed": case.seed,
        "method": case.method.name,
        "method_config": str(case.method),
        "method_kwargs": case.method.kwargs,
        "cache": str(cache),
    }


def _injected(task: dict):
    """The injected graph and labels, from the cache when present (keyed by content hash)."""
    import hashlib
    import json

    from ..graph import read
    from ..inject import Labels, inject, labels_path_for, write_injected

    if task["scheme"] == "none":
        return read(task["dataset"]), None
    what = json.dumps(
        [
            task["dataset_sha256"],
            task["scheme"],
            sorted(task["scheme_params"].items()),
            task["percent"],
            task["seed"],
        ],
        default=str,
    )
    key = hashlib.sha256(what.encode()).hexdigest()[:24]
    cache = pathlib.Path(task["cache"])
    # named by the dataset's file name only: a dataset given by path (absolute or with folders) is
    # cached inside the cache folder, never beside the dataset; the key holds its content hash
    stem = "".join(c if c.isalnum() or c in "-_." else "_" for c in pathlib.Path(task["dataset"]).stem)
    path = cache / f"{stem}-{task['scheme']}-{task['percent']:g}-{task['seed']}-{key}.g2o"
    if path.exists() and labels_path_for(path).exists():
        try:
            g = read(path)
            labels = Labels.read(labels_path_for(path))
            labels.check(g)
            return g, labels
        except Exception:  # a damaged cache entry is rebuilt
            pass
    # the dataset is read only when the cache does not hold the injection
    g, labels = inject(
        read(task["dataset"]),
        scheme=task["scheme"],
        outliers=task["percent"],
        seed=task["seed"],
        **task["scheme_params"],
    )
    cache.mkdir(parents=True, exist_ok=True)
    tmp = cache / f".{os.getpid()}-{path.name}"
    try:
        write_injected(g, labels, tmp, overwrite=True)
        os.replace(labels_path_for(tmp), labels_path_for(path))  # the graph last: it marks a whole entry
        os.replace(tmp, path)
    except OSError:
        pass  # the cache is an optimisation
    finally:
        for leftover in (tmp, labels_path_for(tmp)):
            leftover.unlink(missing_ok=True)
    return g, labels


def execute(task: dict) -> dict[str, Any]:
    """Runs one task; never raises (a failure becomes a row with status ``error``)."""
    from .. import __version__
    from ..metrics import evaluate
    from ..optimize import optimize
    from ..truth import truth

    row = {k: v for k, v in task.items() if k not in ("method_kwargs", "cache")}
    row.update(loopsieve_version=__version__, host=platform.node())
    try:
        g, labels = _injected(task)
        t0 = time.perf_counter()
        r = optimize(g, task["method"], **task["method_kwargs"])
        seconds = time.perf_counter() - t0
        t = truth(task["dataset"])
        e = evaluate(r, t, labels)
        tr, acc = e["trajectory"] or {}, e["acceptance"] or {}
        row.update(
            status="ok",
            method_params=r.params,
            n_inliers=acc.get("n_in"),
            n_outliers=acc.get("n_out"),
            ate=tr.get("ate"),
            ate_rmse=tr.get("ate_rmse"),
            rotation_rmse_deg=tr.get("ate_rotation_rmse_deg"),
            ape_umeyama_rmse=tr.get("ape_rmse"),
            rpe_rmse=tr.get("rpe_translation_rmse"),
            accepted_outliers=acc.get("accepted_outliers_count"),
            rejected_inliers=acc.get("rejected_inliers_count"),
            precision=acc.get("precision"),
            recall=acc.get("recall"),
            f1=acc.get("f1"),
            iterations=r.iterations,
            seconds=seconds,
            stage_seconds=(r.diagnostics or {}).get("stage_seconds") or dict(r.timings),
            truth_source=f"{t.kind}: {t.description}",
        )
    except Exception as ex:  # recorded, the sweep goes on
        row.update(status="error", error=f"{type(ex).__name__}: {ex}", method_params=task["method_kwargs"])
    row["finished_at"] = datetime.datetime.now(datetime.timezone.utc).isoformat(timespec="seconds")
    return row


def pending_tasks(
    exp: Experiment,
    store: Store,
    cache: pathlib.Path,
    retry_failed: bool = False,
    memo: Optional[dict[str, str]] = None,
) -> tuple[list[dict], int]:
    """The tasks not in the store yet, and how many cases the experiment has (``memo``: dataset
    content hashes already computed, by name)."""
    memo = {} if memo is None else memo
    done = store.finished() - (store.failed() if retry_failed else set())
    tasks, seen = [], set()
    cases = exp.cases()
    for c in cases:
        t = task_of(exp, c, _dataset_sha(c.dataset, memo), cache)
        if t["key"] not in done and t["key"] not in seen:
            seen.add(t["key"])
            tasks.append(t)
    return tasks, len(cases)


def sweep(
    exp: Experiment,
    db: Union[str, pathlib.Path],
    *,
    jobs: int = 1,
    scheduler: Optional[str] = None,
    cache: Optional[Union[str, pathlib.Path]] = None,
    retry_failed: bool = False,
    on_row: Optional[Callable[[dict, int, int], None]] = None,
    on_start: Optional[Callable[[int], None]] = None,
) -> dict[str, int]:
    """Runs the experiment's unfinished cases into the store ``db``.

    ``jobs``: local worker processes (1: in this process). ``scheduler``: a Dask scheduler address
    (``tcp://host:port``) or a ``distributed.Client``; then the cases run on that cluster.
    ``on_start(tasks)`` is called once everything was checked (the store, every dataset, the cache),
    before the first run; ``on_row(row, done, total)`` after every stored row. Returns counts.

    Bad input (an unreadable dataset, ``jobs < 1``, a cache that is not a folder) raises before the
    store is created or changed.
    """
    if not isinstance(jobs, int) or jobs < 1:
        raise ValueError(f"jobs must be a whole number ≥ 1, got {jobs!r}")
    cache = pathlib.Path(cache) if cache else default_cache()
    if cache.exists() and not cache.is_dir():
        raise ValueError(f"the cache {cache} is a file, not a folder; choose another --cache")
    memo: dict[str, str] = {}
    for name in dict.fromkeys(c.dataset for c in exp.cases()):  # every dataset read before the store
        _dataset_sha(name, memo)
    with Store(db) as store:
        tasks, total = pending_tasks(exp, store, cache, retry_failed, memo)
        skipped = total - len(tasks)
        if on_start:
            on_start(len(tasks))
        done = failed = 0

        def store_row(row: dict) -> None:
            nonlocal done, failed
            store.put(row)
            done += 1
            failed += row["status"] != "ok"
            if on_row:
                on_row(row, done, len(tasks))

        if scheduler is not None:
            _run_dask(tasks, scheduler, store_row)
        elif jobs <= 1:
            for t in tasks:
                store_row(execute(t))
        else:
            with concurrent.futures.ProcessPoolExecutor(
                max_workers=jobs, initializer=_worker_start, initargs=(os.getpid(), jobs)
            ) as pool:
                futures = [pool.submit(execute, t) for t in tasks]
                for f in concurrent.futures.as_completed(futures):
                    store_row(f.result())
    return {"cases": total, "skipped": skipped, "ran": done, "failed": failed}


def _worker_start(parent: int, jobs: int) -> None:
    """A local worker: follows the sweep's process (below) and shares the cores with the other
    workers (its large factorisations get cores ÷ jobs threads, at least one)."""
    from ..optimize import set_threads

    set_threads(max(1, (os.cpu_count() or 1) // jobs))
    _follow_parent(parent)


def _follow_parent(parent: int) -> None:
    """In a local worker: exit as soon as the sweep's process is gone (killed, even with SIGKILL,
    which runs no clean-up), instead of waiting forever for tasks that will not come. The store
    keeps every row committed so far; a rerun resumes from there."""
    import threading

    def watch() -> None:
        while os.getppid() == parent:
            time.sleep(0.5)
        os._exit(3)

    threading.Thread(target=watch, name="loopsieve-follow-parent", daemon=True).start()


def _run_dask(tasks: list[dict], scheduler: Any, store_row: Callable[[dict], None]) -> None:
    try:
        from distributed import Client, as_completed
    except ImportError:
        raise RuntimeError("--scheduler needs Dask distributed: pip install 'loopsieve[cluster]'") from None
    own = isinstance(scheduler, str)
    client = Client(scheduler) if own else scheduler
    try:
        futures = client.map(execute, tasks, pure=False)
        for f in as_completed(futures):
            store_row(f.result())
    finally:
        if own:
            client.close()
