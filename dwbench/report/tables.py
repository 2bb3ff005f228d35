"""Result tables built from run folders (``RUN_DIR/metrics.json``) and the paper's published numbers.

A :class:`Table` is format-free: columns, sections (one per 2D source) and rows of cells; the renderers in
:mod:`dwbench.report.formats` turn it into LaTeX, Markdown, CSV or JSON. Table kinds follow the paper:

- ``per-action``: one row per run, the 15 Human3.6M actions and their average;
- ``interval``: one row per method, one column per frame interval k (with its ms);
- ``nonuniform``: one row per method, one column per non-uniform window x (4 = uniform interleaving);
- ``ablation``: spatial fusion / Warper switched on or off (metrics.json ``ablation``: none / fusion / full);
- ``efficiency``: parameters, model size, FLOPs per group, latency and the error (metrics.json ``model``);
- ``3dhp``: MPJPE, PCK@150 mm and AUC.

:data:`TABLE_KINDS` maps each kind to the function that builds it (``dwbench report --table`` offers its keys);
metric names, metrics.json keys and titles come from the registry :data:`dwbench.metrics.METRICS`.

With ``paper=True`` the paper's rows (``data_specs/paper_results.yaml``) for the same dataset, 2D source and
metric are added, marked ``(paper)``, and our rows that match a paper row (same method, input type and, where
the table varies it, interval / window / ablation) get the difference ours − paper. Best values are bold per
column within a section, over our rows and the paper's alike (ties all bold; deltas never).
"""

from __future__ import annotations

from dataclasses import dataclass, field
from pathlib import Path
from typing import Callable

from ..data.specs import action_short, actions
from ..errors import DwbenchError
from ..metrics import METRICS as METRIC_REGISTRY
from ..metrics import Metric, metric_by_key
from .paper import main_protocol, paper_entries, paper_key, paper_meta
from .runs import Run, load_runs
from .sources import paper_source_of, source_name, source_order, source_title

#: the metrics a table can show, by ``--metric`` name
_REPORTED = {m.name: m for m in METRIC_REGISTRY if m.report}
#: --metric name -> (metrics.json key, header text), read from the registry.
METRICS = {name: (m.key, m.title) for name, m in _REPORTED.items()}

_ABLATION_MARKS = {"none": (False, False), "fusion": (True, False), "warper": (False, True), "full": (True, True)}

CHECK, CROSS = "✓", "✗"


# -- the table -------------------------------------------------------------------------------

@dataclass
class Column:
    """One table column. ``kind``: ``text``, ``number`` or ``delta``; ``best``: ``min``/``max``/None.

    ``group`` names a header spanning consecutive columns (LaTeX cmidrule); ``action`` / ``metric`` /
    ``interval`` / ``window`` say what a number in this column is, for the tidy CSV/JSON output.
    """

    key: str
    header: str
    kind: str = "number"
    best: str | None = "min"
    digits: int = 1
    group: str | None = None
    action: str | None = None
    metric: str | None = None
    interval: int | None = None
    window: int | None = None


@dataclass
class Row:
    """One row: ``cells`` maps column keys to str (text), float or None (missing).

    ``origin`` is ``run``, ``paper`` or ``delta``; ``runs`` names the run behind each number (a row of the
    interval table gathers several runs); ``meta`` holds method, input_type, source, ablation for tidy output.
    """

    cells: dict
    origin: str = "run"
    runs: dict = field(default_factory=dict)
    meta: dict = field(default_factory=dict)
    match: tuple | None = None
    target: "Row | None" = field(default=None, repr=False)  # for a delta row: the row it is the delta of


@dataclass
class Section:
    """The rows of one 2D source, under its title."""

    title: str
    source: str | None
    rows: list[Row]


@dataclass
class Table:
    """A format-free table: its kind, metric, caption, columns and one section per 2D source."""

    kind: str
    metric: str
    caption: str
    columns: list[Column]
    sections: list[Section]

    def best_cells(self, section: Section) -> dict[str, set[int]]:
        """For each number column: the indices of the section's rows holding its best value (ties included).

        Values are compared as displayed (rounded to the column's digits) so that equal-looking cells agree.
        """
        out: dict[str, set[int]] = {}
        for col in self.columns:
            if col.kind != "number" or col.best is None:
                continue
            vals = {i: round(r.cells[col.key], col.digits) for i, r in enumerate(section.rows)
                    if r.origin != "delta" and isinstance(r.cells.get(col.key), float)}
            if len(vals) < 2:
                continue
            best = min(vals.values()) if col.best == "min" else max(vals.values())
            out[col.key] = {i for i, v in vals.items() if v == best}
        return out

    def tidy(self) -> list[dict]:
        """One record per row x number column: run, method, input_type, source, interval, window, action,
        metric, value, ablation (pandas-friendly; missing cells are left out)."""
        records = []
        for section in self.sections:
            for row in section.rows:
                for col in self.columns:
                    v = row.cells.get(col.key)
                    if col.kind == "text" or not isinstance(v, float):
                        continue
                    delta = col.kind == "delta" or row.origin == "delta"
                    metric = f"{col.metric}_delta" if delta else col.metric
                    records.append({
                        "run": row.runs.get(col.key, "paper" if row.origin == "paper" else ""),
                        "method": row.meta.get("method"), "input_type": row.meta.get("input_type"),
                        "source": section.source, "interval": col.interval or row.meta.get("interval"),
                        "window": col.window or row.meta.get("window"), "action": col.action or "Avg",
                        "metric": metric, "value": round(v, 6), "ablation": row.meta.get("ablation"),
                    })
        return records


# -- kinds -----------------------------------------------------------------------------------

def _meta(run: Run) -> dict:
    return {"method": run.label, "input_type": run.input_type, "ablation": run.get("ablation"),
            "interval": run.get("interval"), "window": run.get("window")}


def _text_columns() -> list[Column]:
    return [Column("method", "Method", kind="text", best=None), Column("input_type", "Input type", kind="text",
                                                                       best=None)]


def _best(metric: Metric) -> str:
    """A number column's ``best``: ``min`` for an error, ``max`` for a score (PCK, AUC)."""
    return "min" if metric.lower_is_better else "max"


def _per_action(runs, metric: Metric, paper):
    names = list(actions()) if any(r.get("dataset") != "3dhp" for r in runs) else []
    extra = sorted({a for r in runs for a in ((r.get(metric.key) or {}).get("per_action") or {})
                    if a not in names})
    cols = _text_columns() + [Column(a, action_short(a), best=_best(metric), group="Action", action=a,
                                     metric=metric.name) for a in names + extra]
    cols.append(Column("avg", "Avg", best=_best(metric), metric=metric.name))
    rows = []
    for r in runs:
        cells = {"method": r.label, "input_type": r.input_type, "avg": r.value(metric.key)}
        cells.update({a: r.value(metric.key, a) for a in names + extra})
        rows.append((r.source, Row(cells, runs={c.key: r.name for c in cols}, meta=_meta(r),
                                   match=(paper_key(r), r.input_type.lower()) if main_protocol(r)
                                   else None)))
    prow = []
    if paper:
        for e in paper_entries("main", runs[0].get("dataset"), metric.name):
            cells = {"method": f"{e['method']} (paper)", "input_type": e["input_type"], "avg": float(e["avg"])}
            cells.update(dict(zip(actions(), map(float, e.get("per_action", [])))))
            prow.append((e["source"], Row(cells, "paper", meta=paper_meta(e),
                                          match=(e["method"], e["input_type"].lower()))))
    return cols, rows, prow, ["avg"]


def _interval(runs, metric: Metric, paper):
    runs = [r for r in runs if r.get("window") is None and r.get("interval") is not None]
    if not runs:
        raise DwbenchError("no run with a uniform interval (metrics.json `interval`, `window` null)")
    entries = paper_entries("interval", runs[0].get("dataset"), metric.name) if paper else []
    ms = {int(e["interval"]): float(e["interval_ms"]) for e in entries}
    ms.update({int(r.get("interval")): r.frame_ms * int(r.get("interval")) for r in runs})
    cols = _text_columns() + [Column(f"k{k}", f"{k} ({ms[k]:g} ms)", best=_best(metric), digits=2,
                                     group="Interval k", metric=metric.name, interval=k) for k in sorted(ms)]
    return cols, *_by_key(runs, entries, metric.key, lambda r: f"k{int(r.get('interval'))}",
                          lambda e: f"k{int(e['interval'])}"), [c.key for c in cols[2:]]


def _window_of(run: Run) -> int:
    return int(run.get("window") or run.n_views)


def _nonuniform(runs, metric: Metric, paper):
    runs = [r for r in runs if r.get("window") is not None
            or (r.input_type.lower() == "sparse" and r.get("interval") == 1)]
    if not runs:
        raise DwbenchError("no run with a non-uniform window (metrics.json `window`) or uniform interval 1")
    entries = paper_entries("nonuniform", runs[0].get("dataset"), metric.name) if paper else []
    # The paper's "max non-uniform interval" of window x with M views is (x - M) frames (one frame if uniform).
    ms = {int(e["window"]): float(e["max_interval_ms"]) for e in entries}
    ms.update({_window_of(r): max(_window_of(r) - r.n_views, 1) * r.frame_ms for r in runs})
    cols = _text_columns() + [Column(f"x{x}", f"{x} ({ms[x]:g} ms)", best=_best(metric), digits=2,
                                     group="Window x (max interval)", metric=metric.name, window=x)
                              for x in sorted(ms)]
    return cols, *_by_key(runs, entries, metric.key, lambda r: f"x{_window_of(r)}",
                          lambda e: f"x{int(e['window'])}"), [c.key for c in cols[2:]]


def _by_key(runs: list[Run], entries: list[dict], mkey: str, run_col: Callable[[Run], str],
            entry_col: Callable[[dict], str]) -> tuple[list[tuple[str, Row]], list[tuple[str, Row]]]:
    """Rows of one method (label, input type, ablation, source) gathering one column per run."""
    rows: dict[tuple, Row] = {}
    for r in runs:
        ablation = r.get("ablation") or "full"  # no ablation field means nothing switched off
        label = r.label  # a method's label names its ablation (``DenseWarper (fusion only)``)
        key = (r.source, label, r.input_type, ablation)
        row = rows.setdefault(key, Row({"method": label, "input_type": r.input_type}, meta=_meta(r),
                                       match=(paper_key(r), r.input_type.lower())
                                       if ablation == "full" else None))
        col = run_col(r)
        if col in row.runs:
            raise DwbenchError(f"runs {row.runs[col]} and {r.name} both give {r.label} ({r.input_type}) at "
                               f"{col}; report them separately")
        row.cells[col] = r.value(mkey)
        row.runs[col] = r.name
    prows: dict[tuple, Row] = {}
    for e in entries:
        pkey = (e["source"], e["method"], e["input_type"])
        row = prows.setdefault(pkey, Row({"method": f"{e['method']} (paper)", "input_type": e["input_type"]},
                                        "paper", meta=paper_meta(e), match=(e["method"], e["input_type"].lower())))
        row.cells[entry_col(e)] = float(e["avg"])
    return [(k[0], v) for k, v in rows.items()], [(k[0], v) for k, v in prows.items()]


def _ablation(runs, metric: Metric, paper):
    runs = [r for r in runs if r.get("ablation") is not None]
    if not runs:
        raise DwbenchError("no run has an `ablation` (none / fusion / full) in its metrics.json")
    cols = [Column("method", "Method", kind="text", best=None),
            Column("input_type", "Input type", kind="text", best=None),
            Column("fusion", "Spatial fusion", kind="text", best=None),
            Column("warper", "Warper", kind="text", best=None),
            Column("avg", metric.title, best=_best(metric), digits=2, metric=metric.name)]

    def marks(ablation, where):
        if ablation not in _ABLATION_MARKS:
            raise DwbenchError(f"unknown ablation {ablation!r} (expected none, fusion, warper or full)", where)
        return [CHECK if m else CROSS for m in _ABLATION_MARKS[ablation]]

    rows = []
    for r in runs:
        fusion, warper = marks(r.get("ablation"), r.path / "metrics.json")
        rows.append((r.source, Row({"method": r.label, "input_type": r.input_type, "fusion": fusion,
                                    "warper": warper, "avg": r.value(metric.key)},
                                   runs={"avg": r.name}, meta=_meta(r),
                                   match=(paper_key(r), r.get("ablation"), r.input_type.lower()))))
    prow = []
    for e in (paper_entries("ablation", runs[0].get("dataset"), metric.name) if paper else []):
        fusion, warper = marks(e["ablation"], "paper_results.yaml")
        label = f"{e['method']} (paper)" if e["ablation"] == "full" else f"{e['method']} (paper, {e['ablation']})"
        prow.append((e["source"], Row({"method": label, "input_type": e.get("input_type", "Sparse"),
                                       "fusion": fusion, "warper": warper, "avg": float(e["avg"])}, "paper",
                                      meta=paper_meta(e),
                                      match=(e["method"], e["ablation"], e.get("input_type", "Sparse").lower()))))
    return cols, rows, prow, ["avg"]


def _efficiency(runs, metric: Metric, paper):
    cols = _text_columns() + [
        Column("params_m", "Params (M)", digits=2, metric="params_m"),
        Column("size_mb", "Size (MB)", digits=1, metric="size_mb"),
        Column("gflops", "GFLOPs / group", digits=2, metric="gflops"),
        Column("latency_ms", "Latency (ms)", digits=2, metric="latency_ms"),
        Column("avg", metric.title, best=_best(metric), digits=2, metric=metric.name)]
    rows = []
    for r in runs:
        model = r.get("model") or {}
        params, flops = model.get("params"), model.get("flops_per_group")
        # float32 weights, 4 bytes a parameter, unless the method reports its own size
        size = model.get("size_mb", None if params is None else params * 4 / 1e6)
        cells = {"method": r.label, "input_type": r.input_type,
                 "params_m": None if params is None else params / 1e6,
                 "size_mb": None if size is None else float(size),
                 "gflops": None if flops is None else flops / 1e9,
                 "latency_ms": None if model.get("latency_ms") is None else float(model["latency_ms"]),
                 "avg": r.value(metric.key)}
        rows.append((r.source, Row(cells, runs={c.key: r.name for c in cols}, meta=_meta(r))))
    prow = []
    first = source_order([s for s, _ in rows])[0]
    for e in (paper_entries("efficiency", runs[0].get("dataset"), None) if paper else []):
        cells = {"method": f"{e['method']} (paper)", "input_type": e["input_type"], "params_m": e["params_m"],
                 "size_mb": e["params_m"] * 4.0, "gflops": e["gflops"], "latency_ms": e["latency_ms"], "avg": None}
        prow.append((first, Row({k: float(v) if isinstance(v, (int, float)) else v for k, v in cells.items()},
                                "paper", meta=paper_meta(e))))
    return cols, rows, prow, []


def _3dhp(runs, metric: Metric, paper):
    scores = [metric_by_key("pck150"), metric_by_key("auc")]  # MPI-INF-3DHP's: PCK@150 mm and its AUC
    cols = _text_columns() + [Column("avg", metric.title.replace(" (mm)", ""), best=_best(metric), digits=2,
                                     metric=metric.name)]
    cols += [Column(s.key, s.title, digits=1, best=_best(s), metric=s.name) for s in scores]
    rows = [(r.source, Row({"method": r.label, "input_type": r.input_type, "avg": r.value(metric.key),
                            **{s.key: r.value(s.key) for s in scores}},
                           runs={c.key: r.name for c in cols}, meta=_meta(r),
                           match=(paper_key(r), r.input_type.lower()) if main_protocol(r) else None))
            for r in runs]
    prow = [(e["source"], Row({"method": f"{e['method']} (paper)", "input_type": e["input_type"],
                               "avg": float(e["avg"])}, "paper", meta=paper_meta(e),
                              match=(e["method"], e["input_type"].lower())))
            for e in (paper_entries("3dhp", runs[0].get("dataset"), metric.name) if paper else [])]
    return cols, rows, prow, ["avg"]


#: The table kinds (``dwbench report --table``), each with the function that builds its columns and rows:
#: ``(runs, metric, paper) -> (columns, our rows, the paper's rows, keys of the columns that get deltas)``, rows as
#: ``(source, Row)`` pairs.
TABLE_KINDS = {"per-action": _per_action, "interval": _interval, "nonuniform": _nonuniform, "ablation": _ablation,
               "efficiency": _efficiency, "3dhp": _3dhp}


def build_table(run_dirs, kind: str = "per-action", metric: str = "mpjpe", paper: bool = False) -> Table:
    """The table ``kind`` (a key of :data:`TABLE_KINDS`) of the runs in ``run_dirs`` for ``metric`` (the
    ``--metric`` name of a registered metric that tables show: :data:`dwbench.metrics.REPORT_METRICS`).

    Rows are grouped in sections by 2D source (GT, CPN, SimpleBaseline, then others as they appear). With
    ``paper`` the paper's rows for the sections' sources are added and matching rows get ours − paper.
    Raises :class:`DwbenchError` for unknown kinds or metrics, unreadable run folders, runs of different
    datasets or splits, and tables no run fits.
    """
    if kind not in TABLE_KINDS:
        raise DwbenchError(f"unknown table kind {kind!r} (one of {', '.join(TABLE_KINDS)})")
    if metric not in _REPORTED:
        raise DwbenchError(f"unknown metric {metric!r} (one of {', '.join(_REPORTED)})")
    runs = load_runs(run_dirs)
    chosen = _REPORTED[metric]
    if all(r.get("no_gt3d") for r in runs):  # recordings without ground truth: poses, but no error to tabulate
        raise DwbenchError(str(runs[0].get("no_gt3d")), runs[0].path if len(runs) == 1 else None)
    if all(r.get(chosen.key) is None for r in runs) and kind != "efficiency":
        raise DwbenchError(f"no run has {chosen.key} in its metrics.json")
    cols, rows, prows, delta_keys = TABLE_KINDS[kind](runs, chosen, paper)
    sources = source_order([s for s, _ in rows])
    sections = []
    for s in sources:
        ours = _unique_labels([row for src, row in rows if src == s], runs)
        theirs = [row for src, row in prows if src == paper_source_of(s)]
        if paper_source_of(s) != s:   # a synthetic stand-in: say whose numbers these are
            real = source_name(paper_source_of(s))
            theirs = [Row({**r.cells, "method": r.cells["method"].replace("(paper", f"(paper, real {real}", 1)},
                          r.origin, dict(r.runs), dict(r.meta), r.match) for r in theirs]
        sections.append(Section(source_title(s), s, ours + theirs + _deltas(ours, theirs, cols, delta_keys)))
    if paper and delta_keys and len(delta_keys) == 1:
        # One number per row: the difference goes into a column; with several (interval, window) into rows.
        cols.append(Column("delta", "Δ paper", kind="delta", best=None, digits=cols[-1].digits,
                           metric=next(c.metric for c in cols if c.key == delta_keys[0])))
        for sec in sections:
            deltas = [r for r in sec.rows if r.origin == "delta"]
            sec.rows = [r for r in sec.rows if r.origin != "delta"]
            for d in deltas:
                target = d.target
                assert target is not None  # _deltas gives every delta row the row it is the delta of
                target.cells["delta"] = d.cells[delta_keys[0]]
                if delta_keys[0] in target.runs:
                    target.runs["delta"] = target.runs[delta_keys[0]]
    dataset = runs[0].get("dataset") or "?"
    caption = f"{chosen.title}, {kind} table; dataset {dataset}, split {runs[0].get('split') or '?'}"
    notes = _notes(runs, chosen.key, kind)
    if notes:
        caption += ". " + " ".join(notes)
    return Table(kind, metric, caption, cols, sections)


def _notes(runs: list[Run], mkey: str, kind: str) -> list[str]:
    """What a reader must know to compare the rows: runs from different stores, or averages over another
    number of actions than the paper's 15."""
    notes = []
    stores = sorted({str(r.get("store")) for r in runs if r.get("store")})
    if len(stores) > 1:
        notes.append(f"Note: the runs come from {len(stores)} different stores ({', '.join(stores)}).")
    blind = [r.name for r in runs if r.get("no_gt3d")]
    if blind:
        notes.append(f"Note: {', '.join(blind)} had no ground truth 3D: no error can be computed for them.")
    counts = sorted({len((r.get(mkey) or {}).get("per_action") or {}) for r in runs
                     if isinstance(r.get(mkey), dict)} - {0})
    if counts and counts != [len(actions())] and kind != "3dhp":
        n = "/".join(str(c) for c in counts)
        notes.append(f"Avg is over the {n} actions present, the paper's over {len(actions())}.")
    return notes


def _unique_labels(rows: list[Row], runs: list[Run]) -> list[Row]:
    """Make the method labels of a section's rows unique: rows sharing a label get what tells them apart
    appended, trying in turn the ablation (runs written before DenseWarper labels named it), the interval /
    window, the input type, the store and the run folder, until every row of the group reads differently."""
    by_name = {r.name: r for r in runs}

    def run_of(row: Row) -> Run | None:
        first = next(iter(row.runs.values()), None)
        return None if first is None else by_name.get(first)

    def store_of(row: Row) -> str:
        run = run_of(row)
        return Path(str((run.get("store") if run is not None else None) or "?")).name

    tells = [
        lambda row: "" if (row.meta.get("ablation") or "full") == "full" else str(row.meta.get("ablation")),
        lambda row: (f"k={row.meta.get('interval')}" if row.meta.get("window") is None
                     else f"window {row.meta.get('window')}"),
        lambda row: str(row.cells.get("input_type")),
        store_of,
        lambda row: str(next(iter(row.runs.values()), "?")),
    ]
    for label in {row.cells["method"] for row in rows}:
        group = [row for row in rows if row.cells["method"] == label]
        if len(group) < 2:
            continue
        extra: list[list[str]] = [[] for _ in group]
        for tell in tells:
            values = [tell(row) for row in group]
            if len(set(values)) > 1:          # this one separates some of them: keep it
                for e, v in zip(extra, values):
                    e.append(v)
            if len({tuple(e) for e in extra}) == len(group):
                break
        for row, e in zip(group, extra):
            shown = [x for x in e if x]
            if shown:
                row.cells["method"] = f"{label} [{', '.join(shown)}]"
    return rows


def _deltas(ours: list[Row], theirs: list[Row], cols: list[Column], keys: list[str]) -> list[Row]:
    out = []
    for row in ours:
        match = next((p for p in theirs if row.match is not None and row.match[0] is not None
                      and p.match == row.match), None)
        if match is None:
            continue
        cells = {"method": f"{row.cells['method']} − paper", "input_type": row.cells.get("input_type", "")}
        for k in keys:
            a, b = row.cells.get(k), match.cells.get(k)
            cells[k] = a - b if isinstance(a, float) and isinstance(b, float) else None
        out.append(Row(cells, "delta", runs=dict(row.runs), meta=row.meta, target=row))
    return out
