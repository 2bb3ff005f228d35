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
training configuration alone, shared by every cell that needs the same model. A job folder's ``config.json``
(what was hashed) and ``job.json`` (what its process reads) carry the sweep cell ``schema_version``, which is not
hashed (:mod:`dwbench.versions`).

Every job (training or run) runs in a fresh process (``python -m dwbench.sweep JOB.json``) with
``OMP_NUM_THREADS`` and ``torch.set_num_threads`` set to the CPUs it was given, started by a local process pool
or as a Ray task. A failed job leaves ``FAILED`` (and its ``log.txt``) in its folder and does not stop the others;
``retry_failed`` reruns only those. A job stopped by a fault of the machine (exit status 3: a full disk) leaves
no ``FAILED``: the same command retries it once space is freed. A killed sweep rerun resumes: finished cells are
skipped, trainings resume from their checkpoints, and a job folder is locked (``flock``) while a process works in
it. A job process ends with the process that started it (:func:`.jobs.start`).
"""

from __future__ import annotations

import os
from pathlib import Path
from typing import Callable, Iterable

from ..errors import DwbenchError
from ..train_config import TRAIN_FIELDS
from .executors import EXECUTORS, LocalExecutor, RayExecutor, import_ray, make_executor
from .jobs import execute, is_done, is_failed, metrics_path, stop_children
from .loop import execute_plan
from .plan import (CONFIG_KEYS, FAILED, LOG, MAX_CELLS, RUN_DEFAULTS, RUN_OPTIONS, Job, Plan, check_config,
                   expand_grid, load_config, plan_sweep, store_identity)
from .report import default_tables, write_index, write_report

__all__ = ["CONFIG_KEYS", "EXECUTORS", "FAILED", "LOG", "MAX_CELLS", "RUN_DEFAULTS", "RUN_OPTIONS", "TRAIN_FIELDS",
           "Job", "LocalExecutor", "Plan", "RayExecutor", "check_config", "default_parallel", "default_tables",
           "execute", "execute_plan", "expand_grid", "import_ray", "is_done", "is_failed", "load_config",
           "make_executor", "metrics_path", "plan_sweep", "run_sweep", "store_identity", "write_index",
           "write_report"]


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
        ``{"out", "index", "report", "counts": {status: n}, "failed": [log paths], "faults", "notes", "plan",
        "tables"}`` (``faults``: ``{log path: its error line}`` of the failed jobs a fault of the machine stopped,
        exit status 3, which a rerun retries; ``plan``: the :class:`Plan` that ran, whose cells are the job
        folders; ``tables``: the report's
        ``{title: dwbench.report.Table, or why it was not built}`` of the tables with a finished cell).
    """
    path = None
    if not isinstance(config, dict):
        path = Path(config)
        config = load_config(path)
    out = out or config.get("out")
    if not out:
        raise DwbenchError("no sweep folder: pass --out or set `out:` in the configuration")
    out = Path(out)
    if not out.parent.is_dir():
        raise DwbenchError("the sweep folder's parent does not exist", out.parent)
    capacity = default_parallel(max_parallel)
    train_cpus = int(config.get("train_cpus") or capacity)
    try:
        plan = plan_sweep(config, out, train_cpus=min(train_cpus, capacity), tables_of=tables_of)
    except DwbenchError as e:  # a cell's bad option: name the file it came from
        if path is None or e.path is not None:
            raise
        raise DwbenchError(e.message, path) from None
    plan.out.mkdir(exist_ok=True)
    for n in plan.notes:
        echo(f"note: {n}")
    ex = make_executor(executor, capacity, address)
    try:
        state = execute_plan(plan, ex, retry_failed=retry_failed, progress=progress, echo=echo)
    except BaseException:  # Ctrl-C, SIGTERM or a bug: stop the job processes (trainings checkpoint) and go
        stop_children()
        raise
    finally:
        ex.close()
    index = write_index(plan, state, executor)
    chosen = tables(plan) if tables else default_tables(plan.cells)
    report, built = write_report(plan, chosen, paper=paper, notes=notes)
    counts: dict[str, int] = {}
    for c in plan.cells:
        s = state[c.hash]["status"]
        counts[s] = counts.get(s, 0) + 1
    jobs = [*plan.trains.values(), *plan.cells]
    failed = [str(j.log) for j in jobs if state.get(j.hash, {}).get("status") == "failed"]
    faults = {str(j.log): state[j.hash].get("error", "") for j in jobs
              if state.get(j.hash, {}).get("status") == "failed" and state[j.hash].get("fault")}
    return {"out": str(plan.out), "index": str(index), "report": [str(p) for p in report], "counts": counts,
            "failed": failed, "faults": faults, "notes": plan.notes, "plan": plan, "tables": built}
