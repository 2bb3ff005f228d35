"""``dwbench sweep``: a grid of runs (and the trainings they need), each in its own content-hashed cell folder.

A sweep configuration (YAML) names the store(s), fixed run/train options and a ``grid`` of option lists::

    store: runs/sample.h5            # or stores: [a.h5, b.h5]
    run: {split: test}               # fixed run options (any `dwbench run` option)
    train: {max_steps: 20, adafuse: {width: cpu}}   # TrainConfig fields / task options; per-method sub-maps
    grid:                            # or a list of such maps (their cells are united)
      method: [triangulate, interp-slerp]
      input: [sparse, sync]
      interval: [1, 6]
      fill: [hold]                   # a key that is no run option is a method option
      train.max_steps: [10, 20]      # `train.` keys vary the training

Cells are the product of the grid lists in sorted-key order (itertools.product), minus the combinations a method
cannot run (an ``--input`` it does not support, a window without sparse input) and methods absent from the
registry (both listed as notes, never faked). A cell's folder ``OUT/cells/<hash>`` is named by
:func:`dwbench.provenance.config_hash` of its whole configuration, the dwbench version and git hash included,
so a rerun skips finished cells (``run/metrics.json`` present and valid) and a changed option reruns only the
cells it changes. A learned method's cell depends on a training job in ``OUT/train/<hash>`` hashed by the
training configuration alone, shared by every cell that needs the same model.

Every job (training or run) runs in a fresh process (``python -m dwbench.sweep JOB.json``) with
``OMP_NUM_THREADS`` and ``torch.set_num_threads`` set to the CPUs it was given, started by a local process pool
or as a Ray task. A failed job leaves ``FAILED`` (and its ``log.txt``) in its folder and does not stop the others;
``retry_failed`` reruns only those. A killed sweep rerun resumes: finished cells are skipped, trainings resume
from their checkpoints, and a job folder is locked (``flock``) while a process works in it.
"""

from __future__ import annotations

import fcntl
import itertools
import json
import os
import shutil
import subprocess
import sys
import time
from dataclasses import dataclass, field
from pathlib import Path
from typing import Any, Callable, Iterable

from . import __version__
from .errors import DwbenchError
from .options import check_options
from .provenance import code_hash, config_hash, git_hash
from .train_config import TRAIN_FIELDS  # noqa: F401  (a `train:` key that is no TrainConfig field is a task option)

from .run_spec import RunSpec

# `dwbench run` options of a cell (RunSpec's fields), typed, with their defaults; every cell records all of them
# so that its hash does not depend on whether the YAML spelled a default out.
RUN_OPTIONS = RunSpec.options()
RUN_DEFAULTS: dict[str, Any] = RunSpec.defaults()
#: top-level keys of a sweep configuration (``tables``/``quick`` are reproduce.yaml's, ``_base`` is set on load)
CONFIG_KEYS = ("store", "stores", "run", "train", "grid", "out", "train_cpus", "_base")
#: a grid larger than this is refused before it is expanded
MAX_CELLS = 100_000
EXECUTORS = ("local", "ray")
FAILED = "FAILED"
LOG = "log.txt"


# -- configuration -> cells ----------------------------------------------------------------------------------

@dataclass
class Job:
    """One unit of work: a training (``kind="train"``) or a run (``kind="run"``) in folder ``dir``.

    ``config`` is what was hashed; ``spec`` is what the worker needs (``config`` plus paths); ``needs`` the hash
    of the training a run waits for; ``cpus`` the CPUs (threads) it is given; ``tables`` the report tables it
    belongs to.
    """

    kind: str
    hash: str
    dir: Path
    config: dict
    spec: dict
    cpus: int = 1
    needs: str | None = None
    tables: list[str] = field(default_factory=list)

    @property
    def log(self) -> Path:
        return self.dir / LOG


@dataclass
class Plan:
    """The expanded sweep: run cells (in grid order), the trainings they need and notes on cells left out."""

    out: Path
    cells: list[Job]
    trains: dict[str, Job]
    notes: list[str]
    config: dict


def load_config(path: str | os.PathLike) -> dict:
    """A sweep configuration from a YAML file (module doc); raises :class:`DwbenchError` when unreadable."""
    import yaml

    path = Path(path)
    try:
        config = yaml.safe_load(path.read_text())
    except OSError as e:
        raise DwbenchError(f"cannot read the sweep configuration: {e.strerror}", path) from None
    except UnicodeDecodeError:
        raise DwbenchError("cannot read the sweep configuration: not UTF-8 text", path) from None
    except yaml.YAMLError as e:
        raise DwbenchError(f"not valid YAML: {str(e).splitlines()[0]}", path) from None
    if not isinstance(config, dict) or "grid" not in config:
        raise DwbenchError("a sweep configuration is a mapping with a `grid:` of option lists", path)
    config["_base"] = str(path.resolve().parent)
    try:
        check_config(config)
    except DwbenchError as e:
        raise DwbenchError(str(e), path) from None
    return config


def check_config(config: dict) -> None:
    """The shape of a sweep configuration: known top-level keys, mappings where mappings belong, a store path
    (or list), a grid of at most :data:`MAX_CELLS` cells. Option names and values are checked per cell by
    :func:`plan_sweep`, before anything starts."""
    unknown = sorted(k for k in config if k not in CONFIG_KEYS)
    if unknown:
        raise DwbenchError(f"unknown key {unknown[0]!r} in the sweep configuration "
                           f"(known: {', '.join(k for k in CONFIG_KEYS if not k.startswith('_'))})")
    for key in ("run", "train"):
        if config.get(key) is not None and not isinstance(config[key], dict):
            raise DwbenchError(f"`{key}:` is a mapping of options, got {config[key]!r}")
    for key, value in (config.get("train") or {}).items():
        if isinstance(value, dict) and any(isinstance(v, dict) for v in value.values()):
            raise DwbenchError(f"`train: {key}:` is a mapping of options, not of mappings")
    stores = config.get("stores", config.get("store"))
    for s in stores if isinstance(stores, list) else [stores]:
        if s is not None and not isinstance(s, str):
            raise DwbenchError(f"a store is a path, got {s!r}")
    grids = config["grid"] if isinstance(config["grid"], list) else [config["grid"]]
    for grid in grids:
        if not isinstance(grid, dict) or not grid:
            raise DwbenchError(f"a grid is a non-empty mapping of option -> list of values, got {grid!r}")
        n = 1
        for v in grid.values():
            n *= len(v) if isinstance(v, list) else 1
        if n > MAX_CELLS:
            raise DwbenchError(f"a grid of {n:,} cells (at most {MAX_CELLS:,}): split the sweep")


def expand_grid(grid: dict[str, Any]) -> list[dict[str, Any]]:
    """The cells of one grid: every combination of its lists (a scalar is a list of one), keys in sorted order,
    the last key varying fastest (``itertools.product``)."""
    if not isinstance(grid, dict) or not grid:
        raise DwbenchError(f"a grid is a non-empty mapping of option -> list of values, got {grid!r}")
    keys = sorted(grid)
    values = [v if isinstance(v, list) else [v] for v in (grid[k] for k in keys)]
    for k, v in zip(keys, values):
        if not v:
            raise DwbenchError(f"grid option {k!r} has an empty list of values")
    return [dict(zip(keys, combo)) for combo in itertools.product(*values)]


def store_identity(path: Path) -> dict:
    """What identifies a store's content cheaply in a hash: resolved path, size and modification time (a store
    rewritten by ``prepare`` reruns its cells)."""
    try:
        st = path.stat()
    except OSError:
        raise DwbenchError("store not found", path) from None
    return {"path": str(path), "size": st.st_size, "mtime_ns": st.st_mtime_ns}


def _stores(config: dict) -> list[Path]:
    base = Path(config.get("_base", "."))
    stores = config.get("stores", config.get("store"))
    if stores is None:
        raise DwbenchError("the sweep configuration names no `store:` (or `stores:`)")
    stores = stores if isinstance(stores, list) else [stores]
    return [(base / s).resolve() if not Path(s).is_absolute() else Path(s) for s in stores]


def _train_section(train: dict, method: str) -> dict:
    """The training options that apply to ``method``: the shared ones, overridden by its own sub-map."""
    shared = {k: v for k, v in train.items() if not isinstance(v, dict)}
    return {**shared, **(train.get(method) or {})}


def _split_cell(values: dict) -> tuple[dict, dict, dict]:
    """Grid values -> (run options, method options, training options)."""
    run, opts, train = {}, {}, {}
    for k, v in values.items():
        if k.startswith("train."):
            train[k[len("train."):]] = v
        elif k == "options":
            if not isinstance(v, dict):
                raise DwbenchError(f"grid `options` values are mappings of method options, got {v!r}")
            opts.update(v)
        elif k in RUN_DEFAULTS or k in ("method", "store"):
            run[k] = v
        else:
            opts[k] = v
    return run, opts, train


def _fits(cls, run: dict, opts: dict) -> str | None:
    """Why a method cannot run a cell, or ``None``."""
    why = cls.cannot_run(run["input"], opts)
    if why:
        return why
    if run["window"] is not None and run["input"] != "sparse":  # RunSpec refuses it: the cell is left out
        return "a window needs --input sparse"
    return None


def plan_sweep(config: dict, out: str | os.PathLike, *, train_cpus: int = 1,
               tables_of: Callable[[dict], list[str]] | None = None) -> Plan:
    """Expand a sweep configuration (module doc) into cells and trainings under ``out``.

    Args:
        config: the loaded YAML (:func:`load_config`); ``grid`` a mapping or a list of mappings; a grid
            mapping may carry ``table: NAME`` (or a list) naming the report tables its cells belong to.
        out: the sweep folder.
        train_cpus: CPUs (threads) given to each training job; run cells get one each.
        tables_of: optional hook giving extra table names of a cell from its configuration.

    Returns:
        the :class:`Plan`; cells with the same hash (from overlapping grids) appear once, their tables united.
    """
    from .methods import METHODS, available

    check_config(config)
    registry = set(available())
    out = Path(out).resolve()
    # the code version of a cell: the source it runs, not the commit (a README-only commit keeps every cell)
    stamp = {"dwbench": __version__, "code": code_hash()}
    grids = config["grid"] if isinstance(config["grid"], list) else [config["grid"]]
    fixed_run = dict(config.get("run") or {})
    train_opts = dict(config.get("train") or {})
    cells: dict[str, Job] = {}
    trains: dict[str, Job] = {}
    notes: list[str] = []
    for store in _stores(config):
        sid = store_identity(store)
        for grid in grids:
            grid = dict(grid)
            tables = grid.pop("table", [])
            tables = tables if isinstance(tables, list) else [tables]
            for values in expand_grid(grid):
                run, opts, cell_train = _split_cell({**fixed_run, **values})
                method = run.pop("method", None)
                if method is None:
                    raise DwbenchError("every grid needs a `method:` list")
                run = check_options("a sweep cell's run", RUN_OPTIONS,
                                    {k: v for k, v in run.items() if k != "store"})
                if method not in registry:
                    notes.append(f"skipped {method}: not in the method registry "
                                 f"(available: {', '.join(sorted(registry))})")
                    continue
                cls = METHODS[method]
                # a typo or a bad value is refused here, before anything starts (the checkpoint is planned)
                cls.check_options({**opts, "checkpoint": "planned"} if cls.learned else opts)
                why = _fits(cls, run, opts)
                if why:
                    notes.append(f"skipped {method} input={run['input']} window={run['window']}: {why}")
                    continue
                train_hash = None
                if cls.needs_training(run["input"], opts):
                    t = {**_train_section(train_opts, method), **cell_train}
                    task = {"source": run["source"], "input": run["input"], "interval": run["interval"],
                            **{k: v for k, v in t.items() if k not in TRAIN_FIELDS}}
                    if run["window"] is not None:  # a non-uniform cell needs a model of its own window
                        task.update(window=run["window"], seed=run["seed"])
                    cls.check_train_options(task)
                    tconf = {"method": method, "store": sid, "train": {k: t[k] for k in sorted(t) if k in TRAIN_FIELDS},
                             "options": task}
                    train_hash = config_hash({**tconf, **stamp})
                    if train_hash not in trains:
                        d = out / "train" / f"{method}-{train_hash}"
                        trains[train_hash] = Job("train", train_hash, d, tconf,
                                                 {**tconf, "kind": "train", "store_path": str(store), "dir": str(d)},
                                                 cpus=train_cpus)
                cconf = {"method": method, "store": sid, **run, "options": opts,
                         "train": trains[train_hash].config if train_hash else None}
                h = config_hash({**cconf, **stamp})
                extra = tables_of(cconf) if tables_of else []
                if h in cells:
                    cells[h].tables = sorted(set(cells[h].tables) | set(tables) | set(extra))
                    continue
                d = out / "cells" / f"{method}-{h}"
                options = dict(opts)
                if train_hash:
                    options["checkpoint"] = str(trains[train_hash].dir / "model.pt")
                spec = {"kind": "run", "store_path": str(store), "method": method, "run": run, "options": options,
                        "dir": str(d)}
                cells[h] = Job("run", h, d, cconf, spec, cpus=1, needs=train_hash,
                               tables=sorted(set(tables) | set(extra)))
    if not cells:
        raise DwbenchError("the sweep has no cell to run" + (f" ({notes[0]})" if notes else ""))
    return Plan(out, list(cells.values()), trains, sorted(set(notes)), config)


# -- job state on disk ------------------------------------------------------------------------------------------

def metrics_path(job: Job) -> Path:
    return job.dir / "run" / "metrics.json"


def is_done(job: Job) -> bool:
    """Whether a job finished: a training's ``model.pt`` exists, a run's ``metrics.json`` is valid JSON for the
    cell's method with an MPJPE."""
    if job.kind == "train":
        return (job.dir / "model.pt").is_file()
    try:
        m = json.loads(metrics_path(job).read_text())
    except (OSError, ValueError):
        return False
    return isinstance(m, dict) and m.get("method") == job.config["method"] and isinstance(m.get("mpjpe_mm"), dict)


def is_failed(job: Job) -> bool:
    return (job.dir / FAILED).exists()


def _prepare_dir(job: Job) -> None:
    """Make the job folder ready for a fresh attempt: config written, stale partial run output removed."""
    job.dir.mkdir(parents=True, exist_ok=True)
    (job.dir / FAILED).unlink(missing_ok=True)
    (job.dir / "config.json").write_text(json.dumps(job.config, indent=2, sort_keys=True, default=str) + "\n")
    (job.dir / "job.json").write_text(json.dumps(job.spec, indent=2, sort_keys=True, default=str) + "\n")


# -- executing one job ----------------------------------------------------------------------------------------

def execute(spec: dict, cpus: int) -> dict:
    """Run one job in a fresh Python process (``python -m dwbench.sweep DIR/job.json``) with ``cpus`` threads,
    its output in ``DIR/log.txt``. Returns ``{"rc": int, "seconds": float}``; used by both executors (inside a
    Ray task for ``ray``)."""
    d = Path(spec["dir"])
    env = {**os.environ, "OMP_NUM_THREADS": str(cpus), "MKL_NUM_THREADS": str(cpus),
           "DWBENCH_THREADS": str(cpus)}
    t0 = time.perf_counter()
    with open(d / LOG, "w") as log:
        rc = subprocess.run([sys.executable, "-m", "dwbench.sweep", str(d / "job.json")], stdout=log,
                            stderr=subprocess.STDOUT, env=env, cwd=str(d)).returncode
    return {"rc": rc, "seconds": time.perf_counter() - t0}


def _worker(job_file: str) -> int:
    """Entry point of a job process: take the folder's lock, then train or run (skipping what is done)."""
    spec = json.loads(Path(job_file).read_text())
    d = Path(spec["dir"])
    threads = int(os.environ.get("DWBENCH_THREADS", "1"))
    import torch

    torch.set_num_threads(threads)
    with open(d / ".lock", "w") as lock:
        # An orphan of a killed sweep may still work here: wait for it, then see what it left.
        fcntl.flock(lock, fcntl.LOCK_EX)
        if spec["kind"] == "train":
            from .methods import train_method

            t = spec["train"]
            train_method(spec["method"], spec["store_path"], d, quiet=True, options=spec["options"],
                         **{k: t[k] for k in t})
            return 0
        from .runner import run

        out = d / "run"
        job = Job("run", "", d, {"method": spec["method"]}, spec)
        if is_done(job):
            print(f"already finished: {out / 'metrics.json'}")
            return 0
        shutil.rmtree(out, ignore_errors=True)  # a run folder without valid metrics is a leftover
        for stale in d.glob(".run.tmp-*"):
            shutil.rmtree(stale, ignore_errors=True)
        m = run(spec["store_path"], spec["method"], out=out, options=spec["options"], **spec["run"])
        print(f"{m['label']} ({m['input_type']}): MPJPE {m['mpjpe_mm']['avg']:.3f} mm -> {out}")
    return 0


# -- executors ------------------------------------------------------------------------------------------------

class LocalExecutor:
    """A pool of ``capacity`` CPUs; each job a subprocess started from a thread."""

    name = "local"

    def __init__(self, capacity: int):
        from concurrent.futures import ThreadPoolExecutor

        self.capacity = capacity
        self._pool = ThreadPoolExecutor(max_workers=capacity)

    def submit(self, job: Job):
        return self._pool.submit(execute, job.spec, job.cpus)

    def wait(self, handles: list, timeout: float) -> list:
        from concurrent.futures import FIRST_COMPLETED, wait

        return list(wait(handles, timeout=timeout, return_when=FIRST_COMPLETED)[0]) if handles else []

    def result(self, handle) -> dict:
        return handle.result()

    def close(self) -> None:
        self._pool.shutdown(wait=True)


def import_ray():
    """The ``ray`` module, or a :class:`DwbenchError` saying how to install the optional extra."""
    try:
        import ray
    except ImportError:
        raise DwbenchError("--executor ray needs Ray: pip install -e .[ray]  (or pip install 'ray>=2.9')") from None
    return ray


class RayExecutor:
    """Each job a Ray task declaring its CPUs, on a local Ray started for the sweep (loopback only, no dashboard)
    or on the cluster at ``address`` (whose nodes must see the sweep folder and the store at the same paths)."""

    name = "ray"

    def __init__(self, capacity: int, address: str | None = None):
        ray = self.ray = import_ray()
        self._started = not ray.is_initialized()
        if self._started:
            if address:
                ray.init(address=address, include_dashboard=False, log_to_driver=False)
            else:
                ray.init(address=None, include_dashboard=False, num_cpus=capacity, log_to_driver=False,
                         _node_ip_address="127.0.0.1")
        total = int(ray.cluster_resources().get("CPU", capacity))
        self.capacity = total if address else min(capacity, total)
        self._task = ray.remote(execute)

    def submit(self, job: Job):
        return self._task.options(num_cpus=job.cpus, max_retries=0).remote(job.spec, job.cpus)

    def wait(self, handles: list, timeout: float) -> list:
        if not handles:
            return []
        return self.ray.wait(handles, num_returns=1, timeout=timeout)[0]

    def result(self, handle) -> dict:
        try:
            return self.ray.get(handle)
        except Exception as e:  # a task lost with its worker: report it as a failed job
            return {"rc": -1, "seconds": 0.0, "error": f"{type(e).__name__}: {e}"}

    def close(self) -> None:
        if self._started:
            self.ray.shutdown()


def make_executor(name: str, capacity: int, address: str | None = None):
    if name == "local":
        if address:
            raise DwbenchError("--address applies to --executor ray only")
        return LocalExecutor(capacity)
    if name == "ray":
        return RayExecutor(capacity, address)
    raise DwbenchError(f"unknown executor {name!r} (one of {', '.join(EXECUTORS)})")


# -- the scheduling loop ----------------------------------------------------------------------------------------

def _progress(enabled: bool):
    if not enabled:
        return None
    from rich.console import Console
    from rich.progress import BarColumn, MofNCompleteColumn, Progress, TextColumn, TimeElapsedColumn, \
        TimeRemainingColumn

    return Progress(TextColumn("{task.description}"), BarColumn(), MofNCompleteColumn(), TimeElapsedColumn(),
                    TextColumn("ETA"), TimeRemainingColumn(), console=Console(stderr=True))


def _last_line(log: Path) -> str:
    try:
        lines = [ln for ln in log.read_text(errors="replace").splitlines() if ln.strip()]
    except OSError:
        return ""
    return lines[-1][:200] if lines else ""


def execute_plan(plan: Plan, executor, *, retry_failed: bool = False, progress: bool = True,
                 echo: Callable[[str], None] = print) -> dict[str, dict]:
    """Run every job of ``plan`` not finished yet on ``executor``; a run waits for its training.

    Returns ``{hash: {"status", "seconds", "log", "error"}}`` for trainings and cells; status is ``cached``
    (finished before), ``done``, ``failed`` (this time or before, without ``retry_failed``) or ``blocked`` (its
    training failed).
    """
    state: dict[str, dict] = {}
    jobs = {**{h: j for h, j in plan.trains.items()}, **{c.hash: c for c in plan.cells}}
    todo: list[Job] = []
    for job in [*plan.trains.values(), *plan.cells]:
        if is_done(job):
            state[job.hash] = {"status": "cached", "seconds": None}
        elif is_failed(job) and not retry_failed:
            state[job.hash] = {"status": "failed", "seconds": None, "error": "failed before (--retry-failed)"}
        else:
            todo.append(job)
    bar = _progress(progress)
    n_cells = len(plan.cells)
    task = None

    def describe():
        c = [state.get(j.hash, {}).get("status") for j in plan.cells]
        return (f"cells done {sum(s in ('done', 'cached') for s in c)}/{n_cells} running {len(running)} "
                f"failed {sum(s in ('failed', 'blocked') for s in c)}")

    running: dict[Any, Job] = {}
    used = 0
    if bar:
        bar.start()
        task = bar.add_task(describe(), total=sum(j.kind == "run" for j in todo))
    try:
        while todo or running:
            waiting = []
            for job in todo:  # trainings come first in `todo`, so they start before the cells
                dep = state.get(job.needs, {}).get("status") if job.needs else "done"
                if dep in ("failed", "blocked"):
                    state[job.hash] = {"status": "blocked", "seconds": None,
                                       "error": f"its training failed: {jobs[job.needs].log}"}
                    echo(f"blocked {job.dir.name}: training {jobs[job.needs].dir.name} failed, see "
                         f"{jobs[job.needs].log}")
                    if bar:
                        bar.advance(task)
                elif dep not in ("done", "cached") or (running and used + job.cpus > executor.capacity):
                    waiting.append(job)
                else:
                    _prepare_dir(job)
                    running[executor.submit(job)] = job
                    used += job.cpus
            todo = waiting
            if bar:
                bar.update(task, description=describe())
            for handle in executor.wait(list(running), timeout=0.5):
                job = running.pop(handle)
                used -= job.cpus
                res = executor.result(handle)
                ok = res["rc"] == 0 and is_done(job)
                entry = {"status": "done" if ok else "failed", "seconds": res["seconds"]}
                if not ok:
                    entry["error"] = res.get("error") or _last_line(job.log)
                    (job.dir / FAILED).write_text(f"exit status {res['rc']}: {entry['error']}\n")
                    echo(f"failed {job.kind} {job.dir.name} ({entry['error']}); log: {job.log}")
                state[job.hash] = entry
                if bar and job.kind == "run":
                    bar.advance(task)
            if bar:
                bar.update(task, description=describe())
    finally:
        if bar:
            bar.stop()
    return state


# -- report and index ---------------------------------------------------------------------------------------------

def write_index(plan: Plan, state: dict[str, dict], executor_name: str) -> Path:
    """``OUT/sweep.json``: every training and cell (hash -> config, status, folder, metrics path, log)."""
    def entry(job: Job) -> dict:
        s = state.get(job.hash, {})
        e = {"kind": job.kind, "config": job.config, "status": s.get("status"), "seconds": s.get("seconds"),
             "dir": str(job.dir), "log": str(job.log)}
        if job.kind == "run":
            e.update(metrics=str(metrics_path(job)) if is_done(job) else None, train=job.needs, tables=job.tables)
        if s.get("error"):
            e["error"] = s["error"]
        return e

    index = {"dwbench": __version__, "git": git_hash(), "executor": executor_name, "notes": plan.notes,
             "cells": {c.hash: entry(c) for c in plan.cells},
             "trains": {h: entry(j) for h, j in plan.trains.items()}}
    path = plan.out / "sweep.json"
    tmp = path.with_suffix(".json.tmp")
    tmp.write_text(json.dumps(index, indent=2, default=str) + "\n")
    os.replace(tmp, path)
    return path


def _protocol(cell: Job) -> tuple:
    """What a per-action row does not show: the schedule and scoring parameters of a cell."""
    c = cell.config
    return tuple((k, c[k]) for k in RUN_DEFAULTS if k not in ("input", "source"))


def _protocol_title(protocol: tuple) -> str:
    return ", ".join(f"{k} {v}" for k, v in protocol if v != RUN_DEFAULTS[k] or k == "interval")


def default_tables(cells: list[Job]) -> list[tuple[str, str, list[Job]]]:
    """Report tables of a plain sweep: (title, kind, metric, cells). Per-action MPJPE and P-MPJPE, one table per
    schedule/scoring protocol (interval, window, seed...; a row shows only method, input type and 2D source),
    plus the interval, non-uniform and ablation tables when the grid varies what they compare."""
    groups: dict[tuple, list[Job]] = {}
    for c in cells:
        groups.setdefault(_protocol(c), []).append(c)
    tables = []
    for metric in ("mpjpe", "p-mpjpe"):
        for protocol, group in groups.items():
            tables.append((f"per-action ({metric}; {_protocol_title(protocol)})", "per-action", metric, group))
    uniform = [c for c in cells if c.config["window"] is None]
    if len({c.config["interval"] for c in uniform}) > 1:
        tables.append(("interval (mpjpe)", "interval", "mpjpe", uniform))
    if any(c.config["window"] is not None for c in cells):
        tables.append(("nonuniform (mpjpe)", "nonuniform", "mpjpe", cells))
    if any("ablation" in c.config["options"] for c in cells):
        tables.append(("ablation (mpjpe)", "ablation", "mpjpe", cells))
    return tables


def write_report(plan: Plan, tables: Iterable[tuple[str, str, str, list[Job]]], *, paper: bool = False,
                 notes: Iterable[str] = ()) -> list[Path]:
    """``OUT/report.md``, ``report.tex`` and ``report.csv`` (tidy, with a ``table`` column) of the finished
    cells, one table per (title, kind, metric, cells); a table no finished cell fits is listed with the
    reason."""
    import csv
    import io

    from .report import build_table, render
    from .report.formats import TIDY_COLUMNS

    md = ["# dwbench sweep report", ""]
    tex = ["% dwbench sweep report: one table per section; \\input{} it into a document with booktabs", ""]
    buf = io.StringIO()
    w = csv.DictWriter(buf, fieldnames=["table", *TIDY_COLUMNS], lineterminator="\n", extrasaction="ignore")
    w.writeheader()
    for title, kind, metric, cells in tables:
        dirs = [str(metrics_path(c).parent) for c in cells if is_done(c)]
        md += [f"## {title}", ""]
        if not dirs:
            md += ["_no finished cell for this table_", ""]
            continue
        try:
            table = build_table(dirs, kind, metric, paper)
        except DwbenchError as e:
            md += [f"_not built: {e}_", ""]
            continue
        md += [render(table, "markdown"), ""]
        tex += [f"% {title}", render(table, "latex"), ""]
        for row in table.tidy():
            w.writerow({"table": title, **row})
    if plan.notes or notes:
        md += ["## Notes", ""] + [f"- {n}" for n in [*notes, *plan.notes]] + [""]
    paths = [plan.out / "report.md", plan.out / "report.tex", plan.out / "report.csv"]
    for p, text in zip(paths, ["\n".join(md), "\n".join(tex), buf.getvalue()]):
        p.write_text(text)
    return paths


# -- the whole sweep ------------------------------------------------------------------------------------------------

def default_parallel(max_parallel: int | None = None) -> int:
    """Cells run at once: the machine's CPUs, capped by ``max_parallel``."""
    n = os.cpu_count() or 1
    return max(1, min(n, max_parallel) if max_parallel else n)


def run_sweep(config: dict | str | os.PathLike, out: str | os.PathLike | None = None, *, executor: str = "local",
              address: str | None = None, max_parallel: int | None = None, retry_failed: bool = False,
              progress: bool = True, paper: bool = False, tables=None, tables_of=None, notes: Iterable[str] = (),
              echo: Callable[[str], None] = print) -> dict:
    """Plan and run a sweep, then write ``report.*`` and ``sweep.json`` into ``out``.

    Args:
        config: a configuration mapping or the path of its YAML (module doc).
        out: the sweep folder (default: the configuration's ``out:``).
        executor: ``local`` (process pool) or ``ray``; address: an existing Ray cluster.
        max_parallel: cap on the CPUs used at once (default: all of them).
        retry_failed: rerun the jobs that failed before (others that finished are skipped anyway).
        paper: add the paper's rows to the report tables.
        tables: ``callable(plan) -> [(title, kind, metric, cells)]`` choosing the report tables (default
            :func:`default_tables`); tables_of: see :func:`plan_sweep`; notes: extra lines for the report.

    Returns:
        ``{"out", "index", "report", "counts": {status: n}, "failed": [log paths]}``.
    """
    if not isinstance(config, dict):
        config = load_config(config)
    out = out or config.get("out")
    if not out:
        raise DwbenchError("no sweep folder: pass --out or set `out:` in the configuration")
    out = Path(out)
    if not out.parent.is_dir():
        raise DwbenchError("the sweep folder's parent does not exist", out.parent)
    capacity = default_parallel(max_parallel)
    train_cpus = int(config.get("train_cpus") or capacity)
    plan = plan_sweep(config, out, train_cpus=min(train_cpus, capacity), tables_of=tables_of)
    plan.out.mkdir(exist_ok=True)
    for n in plan.notes:
        echo(f"note: {n}")
    ex = make_executor(executor, capacity, address)
    try:
        state = execute_plan(plan, ex, retry_failed=retry_failed, progress=progress, echo=echo)
    finally:
        ex.close()
    index = write_index(plan, state, executor)
    chosen = tables(plan) if tables else default_tables(plan.cells)
    report = write_report(plan, chosen, paper=paper, notes=notes)
    counts: dict[str, int] = {}
    for c in plan.cells:
        s = state[c.hash]["status"]
        counts[s] = counts.get(s, 0) + 1
    failed = [str(j.log) for j in [*plan.trains.values(), *plan.cells]
              if state.get(j.hash, {}).get("status") == "failed"]
    return {"out": str(plan.out), "index": str(index), "report": [str(p) for p in report], "counts": counts,
            "failed": failed, "notes": plan.notes}


if __name__ == "__main__":  # a job process started by :func:`execute`
    sys.exit(_worker(sys.argv[1]))
