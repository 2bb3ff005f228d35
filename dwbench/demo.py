"""``dwbench demo``: the whole benchmark, small, on the embedded sample.

prepare the sample store (real Human3.6M motion of S1 = train, S9 = test, seen by the four real cameras; GT 2D
and the synthetic ``sb-like`` detector) -> the grid of ``data_specs/demo.yaml`` through the sweep engine (the
brief trainings of the learned methods, then every run, each in its cell folder) -> report (per-action, interval
and ablation tables in the terminal; LaTeX, Markdown, CSV and figures in the folder).

The demo is a sweep like ``dwbench reproduce``: a rerun skips finished cells and resumes trainings from their
checkpoints. Everything is computed here and now: the numbers are what this run measured, with briefly trained
models (minutes, not the paper's 50 epochs), so they show how the methods compare on this small sample, not what
a full training reaches.

Layout of ``OUT``: ``sample.h5`` (the store), ``cells/`` and ``train/`` (the sweep's job folders),
``report.*`` and ``sweep.json`` (the sweep's report and index), ``table_<kind>.{tex,md,csv}``, ``figures/`` and
``demo_summary.json`` (each run's method, input, interval, source, ablation, MPJPE and cell folder).
"""

from __future__ import annotations

import json
import time
from pathlib import Path
from typing import Callable

from .errors import DwbenchError

RECIPE = "demo.yaml"
SOURCES = ["gt", "synthetic:sb-like"]


def demo_config(store: str | Path) -> tuple[dict, dict, list[str]]:
    """The demo's sweep configuration on ``store``: (loaded ``demo.yaml``, sweep config, notes)."""
    from .geometry.camera import data_specs_dir
    from .reproduce import load_recipe, reproduce_config

    recipe = load_recipe(data_specs_dir() / RECIPE)
    config, notes = reproduce_config(store, recipe=recipe)
    return recipe, config, notes


def _write_tables(recipe: dict, built: dict, out: Path, echo: Callable[[str], None]) -> list:
    """``table_<kind>.{tex,md,csv}`` of each table of the recipe, in its first metric: the tables the sweep's
    report built (``built``: :func:`dwbench.sweep.write_report`'s ``{title: Table or why not built}``, none
    for a table without a finished cell); the Markdown is echoed, a table that was not built is one line."""
    from .report import render
    from .reproduce import table_title

    written = []
    for t in recipe["tables"]:
        table = built.get(table_title(t, (t.get("metrics") or ["mpjpe"])[0]))
        if table is None:
            continue
        if isinstance(table, str):
            echo(f"  {t['name']} table: {table}")
            continue
        for fmt, ext in (("latex", "tex"), ("markdown", "md"), ("csv", "csv")):
            path = out / f"table_{t['name']}.{ext}"
            path.write_text(render(table, fmt, standalone=fmt == "latex"))
            written.append(path)
        echo(f"\n## {t['name']} (MPJPE mm, root-relative)\n")
        echo(render(table, "markdown"))
    return written


def run_demo(out: str | Path = "demo_out", *, max_frames: int | None = 200, quiet: bool = False,
             max_parallel: int | None = None, echo: Callable[[str], None] = print) -> dict:
    """Run the demo into ``out``; returns ``{"store", "seconds", "counts", "failed": [log paths],
    "runs": {cell: summary}, "tables", "plots"}`` (also written to ``demo_summary.json``). A failed job does not
    stop the others; the tables and figures show what finished.

    Args:
        out: the demo folder (module doc for its layout).
        max_frames: frames kept of each sample sequence (``None``: all 500).
        quiet: no progress bars.
        max_parallel: CPUs used at once by the sweep (default: all).
        echo: where the step lines and tables go.
    """
    from .data.prepare import prepare_sample
    from .report import write_plots
    from .reproduce import report_tables
    from .sweep import is_done, metrics_path, run_sweep

    out = Path(out)
    try:
        out.mkdir(parents=True, exist_ok=True)
    except OSError as e:
        raise DwbenchError(f"cannot create the demo folder: {e.strerror}", out) from None
    t0 = time.time()
    store = out / "sample.h5"
    if not store.exists():
        echo("[1/3] preparing the embedded sample (S1 train, S9 test; GT and synthetic sb-like 2D) ...")
        prepare_sample(store, sources=SOURCES, max_frames=max_frames, quiet=quiet)
    recipe, config, notes = demo_config(store)
    echo("[2/3] training the learned methods briefly and running every method (the demo's grid) ...")
    # a rerun continues: finished cells are kept, failed ones are tried again
    result = run_sweep(config, out, max_parallel=max_parallel, retry_failed=True, progress=not quiet, paper=True,
                       tables=report_tables(recipe), notes=notes, echo=echo)
    done = [c for c in result["plan"].cells if is_done(c)]
    echo("[3/3] report ...")
    written = _write_tables(recipe, result["tables"], out, echo)
    plots = write_plots([metrics_path(c).parent for c in done], out / "figures")
    runs = {}
    for c in done:
        m = json.loads(metrics_path(c).read_text())
        runs[c.dir.name] = {"method": m["method"], "input": m["input"], "interval": m["interval"],
                            "source": m["source"], "ablation": m.get("ablation"), "mpjpe_mm": m["mpjpe_mm"]["avg"],
                            "dir": str(metrics_path(c).parent)}
    summary = {"store": str(store), "seconds": round(time.time() - t0, 1), "counts": result["counts"],
               "failed": result["failed"], "runs": runs, "tables": [str(p) for p in written],
               "plots": [str(p) for p in plots]}
    (out / "demo_summary.json").write_text(json.dumps(summary, indent=2))
    echo(f"\nwrote {len(written)} tables and {len(plots)} figures to {out} in {summary['seconds']} s")
    return summary
