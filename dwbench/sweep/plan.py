"""Sweep configuration -> cells and the trainings they need (content-hashed job folders)."""

from __future__ import annotations

import itertools
import os
from dataclasses import dataclass, field
from pathlib import Path
from typing import Any, Callable

from .. import __version__
from ..errors import DwbenchError
from ..options import check_options
from ..provenance import code_hash, config_hash, git_hash  # noqa: F401  (git_hash: tests patch it here)
from ..run_spec import RunSpec, check_renamed
from ..train_config import TRAIN_FIELDS, TrainConfig


# `dwbench run` options of a cell (RunSpec's fields), typed, with their defaults; every cell records all of them
# so that its hash does not depend on whether the YAML spelled a default out.
RUN_OPTIONS = RunSpec.options()
RUN_DEFAULTS: dict[str, Any] = RunSpec.defaults()
#: top-level keys of a sweep configuration (``tables``/``quick`` are reproduce.yaml's, ``_base`` is set on load)
CONFIG_KEYS = ("store", "stores", "run", "train", "grid", "out", "train_cpus", "_base")
#: a grid larger than this is refused before it is expanded
MAX_CELLS = 100_000
FAILED = "FAILED"
LOG = "log.txt"


@dataclass
class Job:
    """One unit of work: a training (``kind="train"``) or a run (``kind="run"``) in folder ``dir``.

    ``config`` is what was hashed; ``work`` is what the worker needs (``config`` plus paths); ``needs`` the hash
    of the training a run waits for; ``cpus`` the CPUs (threads) it is given; ``tables`` the report tables it
    belongs to.
    """

    kind: str
    hash: str
    dir: Path
    config: dict
    work: dict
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
    check_renamed(values, "a sweep cell's run")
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


def _training_job(cls, method: str, run: dict, train: dict, sid: dict, store: Path, out: Path, stamp: dict,
                  train_cpus: int) -> Job:
    """The training a learned cell needs: its schedule (source, input, interval, window) and the training options
    that apply to it (``train``: shared, per-method and the cell's ``train.`` keys), checked before anything
    starts; hashed by that configuration alone, so cells that need the same model share it."""
    task = {"source": run["source"], "input": run["input"], "interval": run["interval"],
            **{k: v for k, v in train.items() if k not in TRAIN_FIELDS}}
    if run["window"] is not None:  # a non-uniform cell needs a model of its own window
        task.update(window=run["window"], seed=run["seed"])
    cls.check_train_options(task)
    check_options(f"a sweep's {method} training", TrainConfig.options(),
                  {k: v for k, v in train.items() if k in TRAIN_FIELDS})
    config = {"method": method, "store": sid, "train": {k: train[k] for k in sorted(train) if k in TRAIN_FIELDS},
              "options": task}
    h = config_hash({**config, **stamp})
    d = out / "train" / f"{method}-{h}"
    return Job("train", h, d, config, {**config, "kind": "train", "store_path": str(store), "dir": str(d)},
               cpus=train_cpus)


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
        Every cell's run, method and training options are checked here, so that a typo stops the sweep before
        anything starts.
    """
    from ..methods import METHODS, available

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
    stores = {st: store_identity(st) for st in _stores(config)}
    for store, grid, values in ((st, g, v) for st in stores for g in grids
                                for v in expand_grid({k: x for k, x in g.items() if k != "table"})):
        sid = stores[store]
        tables = grid.get("table", [])
        tables = tables if isinstance(tables, list) else [tables]
        run, opts, cell_train = _split_cell({**fixed_run, **values})
        method = run.pop("method", None)
        if method is None:
            raise DwbenchError("every grid needs a `method:` list")
        run = check_options("a sweep cell's run", RUN_OPTIONS, {k: v for k, v in run.items() if k != "store"})
        if method not in registry:
            notes.append(f"skipped {method}: not in the method registry (available: {', '.join(sorted(registry))})")
            continue
        cls = METHODS[method]
        # a typo or a bad value is refused here, before anything starts (the checkpoint is planned)
        cls.check_options({**opts, "checkpoint": "planned"} if cls.learned else opts)
        why = _fits(cls, run, opts)
        if why:
            notes.append(f"skipped {method} input={run['input']} window={run['window']}: {why}")
            continue
        training = None
        if cls.needs_training(run["input"], opts):
            training = _training_job(cls, method, run, {**_train_section(train_opts, method), **cell_train}, sid,
                                     store, out, stamp, train_cpus)
            training = trains.setdefault(training.hash, training)
        cconf = {"method": method, "store": sid, **run, "options": opts,
                 "train": training.config if training else None}
        h = config_hash({**cconf, **stamp})
        tables = sorted(set(tables) | set(tables_of(cconf) if tables_of else []))
        if h in cells:
            cells[h].tables = sorted(set(cells[h].tables) | set(tables))
            continue
        d = out / "cells" / f"{method}-{h}"
        options = {**opts, **({"checkpoint": str(training.dir / "model.pt")} if training else {})}
        work = {"kind": "run", "store_path": str(store), "method": method, "run": run, "options": options,
                "dir": str(d)}
        cells[h] = Job("run", h, d, cconf, work, cpus=1, needs=training.hash if training else None, tables=tables)
    if not cells:
        raise DwbenchError("the sweep has no cell to run" + (f" ({notes[0]})" if notes else ""))
    return Plan(out, list(cells.values()), trains, sorted(set(notes)), config)
