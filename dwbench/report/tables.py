"""Result tables built from run folders (``RUN_DIR/metrics.json``) and the paper's published numbers.

A :class:`Table` is format-free: columns, sections (one per 2D source) and rows of cells; the renderers in
:mod:`dwbench.report.formats` turn it into LaTeX, Markdown, CSV or JSON. Table kinds follow the paper:

- ``per-action``: one row per run, the 15 Human3.6M actions and their average;
- ``interval``: one row per method, one column per frame interval k (with its ms);
- ``nonuniform``: one row per method, one column per non-uniform window x (4 = uniform interleaving);
- ``ablation``: spatial fusion / Warper switched on or off (metrics.json ``ablation``: none / fusion / full);
- ``efficiency``: parameters, model size, FLOPs per group, latency and the error (metrics.json ``model``);
- ``3dhp``: MPJPE, PCK@150 mm and AUC.

With ``paper=True`` the paper's rows (``data_specs/paper_results.yaml``) for the same dataset, 2D source and
metric are added, marked ``(paper)``, and our rows that match a paper row (same method, input type and, where
the table varies it, interval / window / ablation) get the difference ours − paper. Best values are bold per
column within a section, over our rows and the paper's alike (ties all bold; deltas never).
"""

from __future__ import annotations

import json
import os
import re
from dataclasses import dataclass, field
from pathlib import Path

from ..data.specs import action_short, actions, load_json, load_yaml
from ..errors import DwbenchError

TABLE_KINDS = ("per-action", "interval", "nonuniform", "ablation", "efficiency", "3dhp")

#: --metric name -> (metrics.json key, header text).
METRICS = {
    "mpjpe": ("mpjpe_mm", "MPJPE (mm)"),
    "mpjpe-abs": ("mpjpe_abs_mm", "absolute MPJPE (mm)"),
    "p-mpjpe": ("p_mpjpe_mm", "P-MPJPE (mm)"),
    "n-mpjpe": ("n_mpjpe_mm", "N-MPJPE (mm)"),
    "mpjve": ("mpjve_mm", "MPJVE (mm/frame)"),
}

_SOURCE_ALIASES = {"sb": "sb", "simplebaseline": "sb", "simple-baseline": "sb", "simple_baseline": "sb",
                   "gt": "gt", "cpn": "cpn"}
_SOURCE_TITLES = {"gt": "GT", "cpn": "CPN", "sb": "SimpleBaseline"}
_ABLATION_MARKS = {"none": (False, False), "fusion": (True, False), "warper": (False, True), "full": (True, True)}

CHECK, CROSS, MISSING = "✓", "✗", "–"


# -- runs ------------------------------------------------------------------------------------

@dataclass(frozen=True)
class Run:
    """One run folder: its name in tables and its parsed ``metrics.json``."""

    path: Path
    name: str
    metrics: dict

    def get(self, key: str, default=None):
        return self.metrics.get(key, default)

    @property
    def label(self) -> str:
        return str(self.metrics.get("label") or self.metrics.get("method") or self.name)

    @property
    def input_type(self) -> str:
        return str(self.metrics.get("input_type") or self.metrics.get("input") or MISSING)

    @property
    def source(self) -> str:
        """The 2D source's key; for a synthetic detector its versioned profile (``synthetic:sb-like@2``), so
        that runs of different profile versions never share a section."""
        return source_key(str(self.metrics.get("source_profile") or self.metrics.get("source") or "unknown"))

    @property
    def frame_ms(self) -> float:
        """Duration of one frame, ms (``interval_ms / interval``; 20 ms, Human3.6M's 50 fps, if unknown)."""
        k, ms = self.metrics.get("interval"), self.metrics.get("interval_ms")
        return float(ms) / float(k) if k and ms else 20.0

    @property
    def n_views(self) -> int:
        sched = self.metrics.get("schedule") or {}
        return int(sched.get("n_views", 4)) if isinstance(sched, dict) else 4

    def value(self, metric_key: str, action: str = "avg") -> float | None:
        """``metrics[metric_key]["avg"]`` or the per-action mean of ``action``; None where absent."""
        block = self.metrics.get(metric_key)
        if not isinstance(block, dict):
            return None
        v = block.get("avg") if action == "avg" else (block.get("per_action") or {}).get(action)
        return None if v is None else float(v)


def load_run(run_dir: str | os.PathLike) -> Run:
    """Read ``RUN_DIR/metrics.json``; raises :class:`DwbenchError` if it is missing or not JSON."""
    path = Path(run_dir)
    f = path / "metrics.json" if path.is_dir() else path
    try:
        metrics = json.loads(f.read_text())
    except FileNotFoundError:
        raise DwbenchError("no metrics.json here (is this a run folder of `dwbench run`?)", path) from None
    except UnicodeDecodeError:
        raise DwbenchError("cannot read metrics.json: not UTF-8 text", f) from None
    except (OSError, json.JSONDecodeError) as e:
        raise DwbenchError(f"cannot read metrics.json: {e}", f) from None
    if not isinstance(metrics, dict):
        raise DwbenchError("metrics.json is not a JSON object", f)
    _check_metrics(metrics, f)
    return Run(path=f.parent, name=f.parent.name, metrics=metrics)


#: JSON Schema type -> how an error line names it
_TYPE_WORDS = {"string": "text", "integer": "a whole number", "number": "a number", "object": "an object",
               "array": "a list", "boolean": "true or false", "null": "null"}


def _is_type(v, t: str) -> bool:
    if t == "integer":
        return isinstance(v, int) and not isinstance(v, bool)
    if t == "number":
        return isinstance(v, (int, float)) and not isinstance(v, bool)
    return isinstance(v, {"string": str, "object": dict, "array": list, "boolean": bool, "null": type(None)}[t])


def _check_metrics(m: dict, f: Path) -> None:
    """Every field present has the JSON type data_specs/metrics.schema.json gives it, nested objects included
    (a hand-edited or foreign metrics.json fails here with the field named, not with a TypeError deep in a
    table). Only types are checked, read from the schema itself; null is accepted anywhere (a value an older
    run did not record: the tables show "–"), and missing fields are the tables' business."""
    schema = load_json("metrics.schema.json")
    for k, v in m.items():
        if k in schema["properties"]:
            _check_value(v, schema["properties"][k], schema, k, f)


def _check_value(v, sub: dict, schema: dict, where: str, f: Path) -> None:
    if v is None:
        return
    if "oneOf" in sub:  # "X or null" (null is accepted above)
        alternatives = [a for a in sub["oneOf"] if a.get("type") != "null"]
        sub = alternatives[0] if len(alternatives) == 1 else {}
    if "$ref" in sub:  # only local refs: "#/$defs/NAME"
        sub = schema["$defs"][sub["$ref"].rsplit("/", 1)[-1]]
    types = sub.get("type", [])
    types = [types] if isinstance(types, str) else types
    if types and not any(_is_type(v, t) for t in types):
        want = " or ".join(_TYPE_WORDS[t] for t in types if t != "null")
        raise DwbenchError(f"metrics.json field {where!r} must be {want}, got {v!r:.80}", f)
    if isinstance(v, dict):
        for k, x in v.items():
            child = sub.get("properties", {}).get(k, sub.get("additionalProperties"))
            if isinstance(child, dict):
                _check_value(x, child, schema, f"{where}.{k}", f)


def load_runs(run_dirs) -> list[Run]:
    """Load several run folders, refusing mixed datasets or splits (their numbers are not comparable)."""
    runs = [load_run(d) for d in run_dirs]
    if not runs:
        raise DwbenchError("no run folder given")
    names = [r.name for r in runs]
    if len(set(names)) < len(names):  # same folder name in different places: use the paths as given
        runs = [Run(r.path, str(d), r.metrics) for r, d in zip(runs, run_dirs)]
    for field_name in ("dataset", "split"):
        values = {str(r.get(field_name)) for r in runs}
        if len(values) > 1:
            listing = ", ".join(f"{r.name}={r.get(field_name)}" for r in runs)
            raise DwbenchError(f"runs disagree on {field_name} ({listing}); report them in separate tables")
    return runs


def source_key(source: str) -> str:
    """Canonical 2D-source key: ``SimpleBaseline`` / ``simple_baseline`` -> ``sb``; others lower-cased."""
    s = source.strip().lower()
    return _SOURCE_ALIASES.get(s, s)


def source_title(source: str) -> str:
    """Section title of a 2D source: ``gt`` -> ``2D = GT``, ``synthetic:sb-like@2`` ->
    ``2D = synthetic (sb-like@2)``."""
    s = source_key(source)
    if s.startswith("synthetic:"):
        return f"2D = synthetic ({s.split(':', 1)[1]})"
    return f"2D = {_SOURCE_TITLES.get(s, s)}"


#: The real detector a synthetic profile stands in for: its paper rows go beside the profile's runs.
_STANDS_IN_FOR = {"sb-like": "sb", "sb-systematic": "sb", "cpn-like": "cpn"}


def paper_source_of(source: str) -> str:
    """The paper's source whose rows go into a section: itself, or for ``synthetic:sb-like[@N]`` the real
    SimpleBaseline rows (``sb``), for ``synthetic:cpn-like[@N]`` the CPN rows."""
    s = source_key(source)
    if s.startswith("synthetic:"):
        return _STANDS_IN_FOR.get(s.split(":", 1)[1].split("@")[0].split(",")[0], s)
    return s


def _source_order(sources: list[str]) -> list[str]:
    first = [s for s in ("gt", "cpn", "sb") if s in sources]
    return first + [s for s in dict.fromkeys(sources) if s not in first]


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
    title: str
    source: str | None
    rows: list[Row]


@dataclass
class Table:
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


# -- the paper's numbers ---------------------------------------------------------------------

def paper_results() -> dict:
    """``data_specs/paper_results.yaml`` (methods with aliases, results, training setup)."""
    return load_yaml("paper_results.yaml")


def _norm(text: str) -> str:
    return re.sub(r"[\s_]", "", str(text)).lower()


def paper_method(label: str) -> str | None:
    """The paper's method label that ``label`` names (case- and space-insensitive, aliases), or None."""
    k = _norm(label)
    for name, spec in paper_results()["methods"].items():
        if k == _norm(name) or k in {_norm(a) for a in spec.get("aliases", [])}:
            return name
    return None


def _paper_entries(table: str, dataset: str | None, metric: str | None) -> list[dict]:
    family = "3dhp" if str(dataset).lower() in ("3dhp", "mpi-inf-3dhp", "mpii3dhp") else "h36m"
    return [e for e in paper_results()["results"]
            if e["table"] in ((table,) if table != "main" else ("main", "3dhp"))
            and e.get("dataset") == family and (metric is None or e.get("metric") == metric)]


def _paper_key(run: Run) -> str | None:
    """The paper method a run is compared with: its label's (``Algebraic``, ``Adafuse``), or for DenseWarper
    rows, whose labels carry their variant (``DenseWarper (fusion only)``), DenseWarper's: the tables match
    the ablation, interval and window themselves."""
    direct = paper_method(run.label)
    if direct is None and run.get("method") == "densewarper":
        return paper_method(run.label.split(" (")[0])
    return direct


def _main_protocol(run: Run) -> bool:
    """Whether a run is under the paper's main-table protocol (interval 1, uniform, nothing ablated), the
    only runs that may be compared with the paper's main-table rows."""
    return (run.get("interval") in (None, 1) and run.get("window") is None
            and run.get("ablation") in (None, "full"))


def _meta(run: Run) -> dict:
    return {"method": run.label, "input_type": run.input_type, "ablation": run.get("ablation"),
            "interval": run.get("interval"), "window": run.get("window")}


def _paper_meta(e: dict) -> dict:
    return {"method": f"{e['method']} (paper)", "input_type": e.get("input_type", MISSING),
            "ablation": e.get("ablation"), "interval": e.get("interval"), "window": e.get("window")}


# -- kinds -----------------------------------------------------------------------------------

def _text_columns() -> list[Column]:
    return [Column("method", "Method", kind="text", best=None), Column("input_type", "Input type", kind="text",
                                                                       best=None)]


def _per_action(runs, metric, mkey, paper):
    names = list(actions()) if any(r.get("dataset") != "3dhp" for r in runs) else []
    extra = sorted({a for r in runs for a in ((r.get(mkey) or {}).get("per_action") or {}) if a not in names})
    cols = _text_columns() + [Column(a, action_short(a), group="Action", action=a, metric=metric)
                              for a in names + extra]
    cols.append(Column("avg", "Avg", metric=metric))
    rows = []
    for r in runs:
        cells = {"method": r.label, "input_type": r.input_type, "avg": r.value(mkey)}
        cells.update({a: r.value(mkey, a) for a in names + extra})
        rows.append((r.source, Row(cells, runs={c.key: r.name for c in cols}, meta=_meta(r),
                                   match=(_paper_key(r), r.input_type.lower()) if _main_protocol(r)
                                   else None)))
    prow = []
    if paper:
        for e in _paper_entries("main", runs[0].get("dataset"), metric):
            cells = {"method": f"{e['method']} (paper)", "input_type": e["input_type"], "avg": float(e["avg"])}
            cells.update(dict(zip(actions(), map(float, e.get("per_action", [])))))
            prow.append((e["source"], Row(cells, "paper", meta=_paper_meta(e),
                                          match=(e["method"], e["input_type"].lower()))))
    return cols, rows, prow, ["avg"]


def _interval(runs, metric, mkey, paper):
    runs = [r for r in runs if r.get("window") is None and r.get("interval") is not None]
    if not runs:
        raise DwbenchError("no run with a uniform interval (metrics.json `interval`, `window` null)")
    entries = _paper_entries("interval", runs[0].get("dataset"), metric) if paper else []
    ms = {int(e["interval"]): float(e["interval_ms"]) for e in entries}
    ms.update({int(r.get("interval")): r.frame_ms * int(r.get("interval")) for r in runs})
    cols = _text_columns() + [Column(f"k{k}", f"{k} ({ms[k]:g} ms)", digits=2, group="Interval k",
                                     metric=metric, interval=k) for k in sorted(ms)]
    return cols, *_by_key(runs, entries, mkey, lambda r: f"k{int(r.get('interval'))}",
                          lambda e: f"k{int(e['interval'])}"), [c.key for c in cols[2:]]


def _window_of(run: Run) -> int:
    return int(run.get("window") or run.n_views)


def _nonuniform(runs, metric, mkey, paper):
    runs = [r for r in runs if r.get("window") is not None
            or (r.input_type.lower() == "sparse" and r.get("interval") == 1)]
    if not runs:
        raise DwbenchError("no run with a non-uniform window (metrics.json `window`) or uniform interval 1")
    entries = _paper_entries("nonuniform", runs[0].get("dataset"), metric) if paper else []
    # The paper's "max non-uniform interval" of window x with M views is (x - M) frames (one frame if uniform).
    ms = {int(e["window"]): float(e["max_interval_ms"]) for e in entries}
    ms.update({_window_of(r): max(_window_of(r) - r.n_views, 1) * r.frame_ms for r in runs})
    cols = _text_columns() + [Column(f"x{x}", f"{x} ({ms[x]:g} ms)", digits=2, group="Window x (max interval)",
                                     metric=metric, window=x) for x in sorted(ms)]
    return cols, *_by_key(runs, entries, mkey, lambda r: f"x{_window_of(r)}", lambda e: f"x{int(e['window'])}"), \
        [c.key for c in cols[2:]]


def _by_key(runs, entries, mkey, run_col, entry_col):
    """Rows of one method (label, input type, ablation, source) gathering one column per run."""
    rows: dict[tuple, Row] = {}
    for r in runs:
        ablation = r.get("ablation") or "full"  # no ablation field means nothing switched off
        label = r.label  # a method's label names its ablation (``DenseWarper (fusion only)``)
        key = (r.source, label, r.input_type, ablation)
        row = rows.setdefault(key, Row({"method": label, "input_type": r.input_type}, meta=_meta(r),
                                       match=(_paper_key(r), r.input_type.lower())
                                       if ablation == "full" else None))
        col = run_col(r)
        if col in row.runs:
            raise DwbenchError(f"runs {row.runs[col]} and {r.name} both give {r.label} ({r.input_type}) at "
                               f"{col}; report them separately")
        row.cells[col] = r.value(mkey)
        row.runs[col] = r.name
    prows: dict[tuple, Row] = {}
    for e in entries:
        key = (e["source"], e["method"], e["input_type"])
        row = prows.setdefault(key, Row({"method": f"{e['method']} (paper)", "input_type": e["input_type"]},
                                        "paper", meta=_paper_meta(e), match=(e["method"], e["input_type"].lower())))
        row.cells[entry_col(e)] = float(e["avg"])
    return [(k[0], v) for k, v in rows.items()], [(k[0], v) for k, v in prows.items()]


def _ablation(runs, metric, mkey, paper):
    runs = [r for r in runs if r.get("ablation") is not None]
    if not runs:
        raise DwbenchError("no run has an `ablation` (none / fusion / full) in its metrics.json")
    cols = [Column("method", "Method", kind="text", best=None),
            Column("input_type", "Input type", kind="text", best=None),
            Column("fusion", "Spatial fusion", kind="text", best=None),
            Column("warper", "Warper", kind="text", best=None), Column("avg", METRICS[metric][1], digits=2,
                                                                       metric=metric)]

    def marks(ablation, where):
        if ablation not in _ABLATION_MARKS:
            raise DwbenchError(f"unknown ablation {ablation!r} (expected none, fusion, warper or full)", where)
        return [CHECK if m else CROSS for m in _ABLATION_MARKS[ablation]]

    rows = []
    for r in runs:
        fusion, warper = marks(r.get("ablation"), r.path / "metrics.json")
        rows.append((r.source, Row({"method": r.label, "input_type": r.input_type, "fusion": fusion,
                                    "warper": warper, "avg": r.value(mkey)},
                                   runs={"avg": r.name}, meta=_meta(r),
                                   match=(_paper_key(r), r.get("ablation"), r.input_type.lower()))))
    prow = []
    for e in (_paper_entries("ablation", runs[0].get("dataset"), metric) if paper else []):
        fusion, warper = marks(e["ablation"], "paper_results.yaml")
        label = f"{e['method']} (paper)" if e["ablation"] == "full" else f"{e['method']} (paper, {e['ablation']})"
        prow.append((e["source"], Row({"method": label, "input_type": e.get("input_type", "Sparse"),
                                       "fusion": fusion, "warper": warper, "avg": float(e["avg"])}, "paper",
                                      meta=_paper_meta(e),
                                      match=(e["method"], e["ablation"], e.get("input_type", "Sparse").lower()))))
    return cols, rows, prow, ["avg"]


def _efficiency(runs, metric, mkey, paper):
    cols = _text_columns() + [
        Column("params_m", "Params (M)", digits=2, metric="params_m"),
        Column("size_mb", "Size (MB)", digits=1, metric="size_mb"),
        Column("gflops", "GFLOPs / group", digits=2, metric="gflops"),
        Column("latency_ms", "Latency (ms)", digits=2, metric="latency_ms"),
        Column("avg", METRICS[metric][1], digits=2, metric=metric)]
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
                 "avg": r.value(mkey)}
        rows.append((r.source, Row(cells, runs={c.key: r.name for c in cols}, meta=_meta(r))))
    prow = []
    first = _source_order([s for s, _ in rows])[0]
    for e in (_paper_entries("efficiency", runs[0].get("dataset"), None) if paper else []):
        cells = {"method": f"{e['method']} (paper)", "input_type": e["input_type"], "params_m": e["params_m"],
                 "size_mb": e["params_m"] * 4.0, "gflops": e["gflops"], "latency_ms": e["latency_ms"], "avg": None}
        prow.append((first, Row({k: float(v) if isinstance(v, (int, float)) else v for k, v in cells.items()},
                                "paper", meta=_paper_meta(e))))
    return cols, rows, prow, []


def _3dhp(runs, metric, mkey, paper):
    cols = _text_columns() + [Column("avg", METRICS[metric][1].replace(" (mm)", ""), digits=2, metric=metric),
                              Column("pck150", "PCK", digits=1, best="max", metric="pck150"),
                              Column("auc", "AUC", digits=1, best="max", metric="auc")]
    rows = [(r.source, Row({"method": r.label, "input_type": r.input_type, "avg": r.value(mkey),
                            "pck150": r.value("pck150"), "auc": r.value("auc")},
                           runs={c.key: r.name for c in cols}, meta=_meta(r),
                           match=(_paper_key(r), r.input_type.lower()) if _main_protocol(r) else None))
            for r in runs]
    prow = [(e["source"], Row({"method": f"{e['method']} (paper)", "input_type": e["input_type"],
                               "avg": float(e["avg"])}, "paper", meta=_paper_meta(e),
                              match=(e["method"], e["input_type"].lower())))
            for e in (_paper_entries("3dhp", runs[0].get("dataset"), metric) if paper else [])]
    return cols, rows, prow, ["avg"]


_KINDS = {"per-action": _per_action, "interval": _interval, "nonuniform": _nonuniform, "ablation": _ablation,
          "efficiency": _efficiency, "3dhp": _3dhp}


def build_table(run_dirs, kind: str = "per-action", metric: str = "mpjpe", paper: bool = False) -> Table:
    """The table ``kind`` of the runs in ``run_dirs`` for ``metric`` (a key of :data:`METRICS`).

    Rows are grouped in sections by 2D source (GT, CPN, SimpleBaseline, then others as they appear). With
    ``paper`` the paper's rows for the sections' sources are added and matching rows get ours − paper.
    Raises :class:`DwbenchError` for unknown kinds or metrics, unreadable run folders, runs of different
    datasets or splits, and tables no run fits.
    """
    if kind not in _KINDS:
        raise DwbenchError(f"unknown table kind {kind!r} (one of {', '.join(TABLE_KINDS)})")
    if metric not in METRICS:
        raise DwbenchError(f"unknown metric {metric!r} (one of {', '.join(METRICS)})")
    runs = load_runs(run_dirs)
    mkey, mtitle = METRICS[metric]
    if all(r.get("no_gt3d") for r in runs):  # recordings without ground truth: poses, but no error to tabulate
        raise DwbenchError(str(runs[0].get("no_gt3d")), runs[0].path if len(runs) == 1 else None)
    if all(r.get(mkey) is None for r in runs) and kind != "efficiency":
        raise DwbenchError(f"no run has {mkey} in its metrics.json")
    cols, rows, prows, delta_keys = _KINDS[kind](runs, metric, mkey, paper)
    sources = _source_order([s for s, _ in rows])
    sections = []
    for s in sources:
        ours = _unique_labels([row for src, row in rows if src == s], runs)
        theirs = [row for src, row in prows if src == paper_source_of(s)]
        if paper_source_of(s) != s:   # a synthetic stand-in: say whose numbers these are
            real = _SOURCE_TITLES.get(paper_source_of(s), paper_source_of(s))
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
                d.target.cells["delta"] = d.cells[delta_keys[0]]
                if delta_keys[0] in d.target.runs:
                    d.target.runs["delta"] = d.target.runs[delta_keys[0]]
    dataset = runs[0].get("dataset") or "?"
    caption = f"{mtitle}, {kind} table; dataset {dataset}, split {runs[0].get('split') or '?'}"
    notes = _notes(runs, mkey, kind)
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
        return by_name.get(next(iter(row.runs.values()), None))

    tells = [
        lambda row: "" if (row.meta.get("ablation") or "full") == "full" else str(row.meta.get("ablation")),
        lambda row: (f"k={row.meta.get('interval')}" if row.meta.get("window") is None
                     else f"window {row.meta.get('window')}"),
        lambda row: str(row.cells.get("input_type")),
        lambda row: Path(str((run_of(row).get("store") if run_of(row) else None) or "?")).name,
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
