"""A sweep's index (``sweep.json``) and report (``report.md``/``.tex``/``.csv``)."""

from __future__ import annotations

import json
from pathlib import Path
from typing import Iterable

from .. import __version__
from ..errors import DwbenchError
from ..outputs import write_output
from ..provenance import git_hash
from .jobs import is_done, metrics_path
from .plan import RUN_DEFAULTS, Job, Plan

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
    write_output(path, json.dumps(index, indent=2, default=str) + "\n", "the sweep index")
    return path


def _protocol(cell: Job) -> tuple:
    """What a per-action row does not show: the schedule and scoring parameters of a cell."""
    c = cell.config
    return tuple((k, c[k]) for k in RUN_DEFAULTS if k not in ("input", "source"))


def _protocol_title(protocol: tuple) -> str:
    return ", ".join(f"{k} {v}" for k, v in protocol if v != RUN_DEFAULTS[k] or k == "interval")


def default_tables(cells: list[Job]) -> list[tuple[str, str, str, list[Job]]]:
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


def _cell_of(run: str, dirs: list[str]) -> str:
    """The cell folder name (``method-hash``) of a report row's run: the tables name a run by its folder, which
    in a sweep is ``cells/<cell>/run`` (by the whole path where several share the name)."""
    if run in ("", "paper"):
        return run
    if run == "run" and len(dirs) == 1:
        return Path(dirs[0]).parent.name
    p = Path(run)
    return p.parent.name if p.name == "run" else run


def write_report(plan: Plan, tables: Iterable[tuple[str, str, str, list[Job]]], *, paper: bool = False,
                 notes: Iterable[str] = ()) -> tuple[list[Path], dict]:
    """``OUT/report.md``, ``report.tex`` and ``report.csv`` (tidy, with a ``table`` column) of the finished
    cells, one table per (title, kind, metric, cells); a table no finished cell fits is listed with the
    reason. Returns the three paths and ``{title: Table, or why it was not built}`` for every table with a
    finished cell (the demo renders the same tables into its own files)."""
    import csv
    import io

    from ..report import build_table, render
    from ..report.formats import TIDY_COLUMNS

    md = ["# dwbench sweep report", ""]
    tex = ["% dwbench sweep report: one table per section; \\input{} it into a document with booktabs", ""]
    buf = io.StringIO()
    w = csv.DictWriter(buf, fieldnames=["table", *TIDY_COLUMNS], lineterminator="\n", extrasaction="ignore")
    w.writeheader()
    built: dict = {}
    for title, kind, metric, cells in tables:
        dirs = [str(metrics_path(c).parent) for c in cells if is_done(c)]
        md += [f"## {title}", ""]
        if not dirs:
            md += ["_no finished cell for this table_", ""]
            continue
        try:
            table = built[title] = build_table(dirs, kind, metric, paper)
        except DwbenchError as e:
            md += [f"_not built: {e}_", ""]
            built[title] = f"not built: {e}"
            continue
        md += [render(table, "markdown"), ""]
        tex += [f"% {title}", render(table, "latex"), ""]
        for row in table.tidy():  # every row names its cell folder (the run folders are all called `run`)
            w.writerow({"table": title, **row, "run": _cell_of(row["run"], dirs)})
    if plan.notes or notes:
        md += ["## Notes", ""] + [f"- {n}" for n in [*notes, *plan.notes]] + [""]
    paths = [plan.out / "report.md", plan.out / "report.tex", plan.out / "report.csv"]
    for p, text in zip(paths, ["\n".join(md), "\n".join(tex), buf.getvalue()]):
        write_output(p, text, "the sweep report")  # whole or not at all: a full disk keeps the last report
    return paths, built
