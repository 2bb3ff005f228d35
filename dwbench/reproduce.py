"""``dwbench reproduce``: the built-in sweep (``data_specs/reproduce.yaml``) that fills every table of the paper a
store allows (per-action MPJPE / P-MPJPE for each 2D source, interval, non-uniform, ablation, efficiency), reported
with the paper's numbers beside ours.

It is a plain :func:`dwbench.sweep.run_sweep` whose grids are taken from the YAML with the store's sources filled
in; methods missing from the registry (or left out by ``methods``) are skipped with a note, never faked.
"""

from __future__ import annotations

import math
import os
from pathlib import Path
from typing import Any, Callable, Iterable

from .errors import DwbenchError
from .geometry.camera import data_specs_dir
from .sweep import Plan, run_sweep

RECIPE = "reproduce.yaml"


def load_recipe(path: str | os.PathLike | None = None) -> dict:
    """The built-in reproduce configuration (``data_specs/reproduce.yaml``) or the one at ``path``."""
    import yaml

    path = Path(path) if path else data_specs_dir() / RECIPE
    try:
        recipe = yaml.safe_load(path.read_text())
    except (OSError, yaml.YAMLError) as e:
        raise DwbenchError(f"cannot read the reproduce configuration ({type(e).__name__})", path) from None
    if not isinstance(recipe, dict) or not isinstance(recipe.get("tables"), list):
        raise DwbenchError("a reproduce configuration needs a `tables:` list", path)
    return recipe


def main_source(sources: list[str]) -> str:
    """The 2D source of the paper's interval, non-uniform and ablation tables: SimpleBaseline where the store has
    it (``sb``, ``synthetic:sb-like``...), else CPN, else the first non-GT source, else ``gt``."""
    from .report.sources import source_key

    keys = {s: source_key(s) for s in sources}
    for want in ("sb", "cpn"):
        hit = [s for s, k in keys.items() if k == want or k.split(":", 1)[-1].split(",")[0] == f"{want}-like"]
        if hit:
            return sorted(hit)[0]
    others = [s for s in sources if s != "gt"]
    return others[0] if others else (sources[0] if sources else "gt")


def _merge(base: dict, extra: dict) -> dict:
    """``base`` updated by ``extra``, per-method sub-maps merged one level deep."""
    out = dict(base)
    for k, v in (extra or {}).items():
        out[k] = {**(out.get(k) or {}), **v} if isinstance(v, dict) else v
    return out


def reproduce_config(store: str | os.PathLike, *, quick: bool = False, methods: Iterable[str] | None = None,
                     recipe: dict | None = None) -> tuple[dict, list[str]]:
    """The sweep configuration of ``dwbench reproduce`` on ``store`` and notes on what it leaves out.

    Args:
        store: the store path; its 2D sources replace ``source: all`` / ``source: main``.
        quick: apply the recipe's ``quick`` overrides (few training steps, ``eval_stride``, raised so that about
            ``eval_frames`` frames of the split are scored per cell).
        methods: restrict to these methods (default: every one in the registry).
        recipe: a loaded reproduce YAML (default :func:`load_recipe`).
    Returns:
        (config for :func:`dwbench.sweep.run_sweep`, notes). Every grid carries ``table: <kind>``.
    """
    from .data.store import open_store
    from .methods import available

    recipe = recipe or load_recipe()
    with open_store(store) as s:
        sources = s.sources()
        split = (recipe.get("run") or {}).get("split", "test")
        # only --quick sizes its stride by the split (reading every sequence's length)
        test_frames = sum(s.sequence(n).n_frames for n in s.sequence_names(split=split)) if quick else 0
    main = main_source(sources)
    registry = set(available())
    allowed = registry if methods is None else set(methods)
    unknown = sorted(allowed - registry)
    notes = [f"skipped {m}: not in the method registry" for m in unknown]
    grids, dropped = [], set()
    for table in recipe["tables"]:
        for grid in table["grid"] if isinstance(table["grid"], list) else [table["grid"]]:
            grid = dict(grid)
            wanted = grid["method"] if isinstance(grid["method"], list) else [grid["method"]]
            grid["method"] = [m for m in wanted if m in registry and m in allowed]
            dropped |= {m for m in wanted if m not in registry or m not in allowed}
            src = grid.get("source", "all")
            grid["source"] = sources if src == "all" else [main] if src == "main" else src
            grid["table"] = table["name"]
            if grid["method"]:
                grids.append(grid)
    notes += [f"skipped {m}: {'not in the method registry' if m not in registry else 'left out by --methods'}"
              for m in sorted(dropped) if m not in unknown]
    if not grids:
        raise DwbenchError("no method of the reproduce configuration is available", store)
    config: dict[str, Any] = {"store": str(Path(store).resolve()), "run": dict(recipe.get("run") or {}),
              "train": dict(recipe.get("train") or {}), "grid": grids}
    if recipe.get("train_cpus"):
        config["train_cpus"] = int(recipe["train_cpus"])
    if quick:
        q = recipe.get("quick") or {}
        config["run"].update(q.get("run") or {})
        config["train"] = _merge(config["train"], q.get("train") or {})
        if q.get("train_cpus"):
            config["train_cpus"] = int(q["train_cpus"])
        if q.get("eval_frames"):  # a big store gets a larger stride, so that --quick stays minutes
            config["run"]["eval_stride"] = max(int(config["run"].get("eval_stride", 1)),
                                               math.ceil(test_frames / int(q["eval_frames"])))
    return config, sorted(set(notes))


def table_title(table: dict, metric: str) -> str:
    """The report's title of a recipe table in ``metric``."""
    return f"{table['name']} ({metric})"


def report_tables(recipe: dict) -> Callable[[Plan], list]:
    """``tables`` hook of :func:`dwbench.sweep.run_sweep`: each table of the recipe, for each of its metrics, over
    the cells its grids produced."""
    def tables(plan: Plan) -> list:
        return [(table_title(t, metric), t["name"], metric, [c for c in plan.cells if t["name"] in c.tables])
                for t in recipe["tables"] for metric in t.get("metrics", ["mpjpe"])]
    return tables


def reproduce(store: str | os.PathLike, out: str | os.PathLike, *, quick: bool = False, executor: str = "local",
              address: str | None = None, max_parallel: int | None = None, retry_failed: bool = False,
              methods: Iterable[str] | None = None, progress: bool = True,
              echo: Callable[[str], None] = print) -> dict:
    """Run the built-in sweep on ``store`` into ``out`` and write its report with the paper's rows
    (:func:`dwbench.sweep.run_sweep`'s result, plus ``notes``)."""
    recipe = load_recipe()
    config, notes = reproduce_config(store, quick=quick, methods=methods, recipe=recipe)
    for n in notes:
        echo(f"note: {n}")
    return run_sweep(config, out, executor=executor, address=address, max_parallel=max_parallel,
                     retry_failed=retry_failed, progress=progress, paper=True, tables=report_tables(recipe),
                     notes=notes, echo=echo)
