"""Run folders as the report reads them: :class:`Run` (a folder's name and its ``metrics.json``), checked against
``data_specs/metrics.schema.json`` and migrated from older versions on load."""

from __future__ import annotations

import json
import os
from dataclasses import dataclass
from pathlib import Path

from ..data.specs import load_json
from ..errors import DwbenchError
from ..versions import migrate
from .sources import source_key

#: what a table shows where a run has no value
MISSING = "–"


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
    """Read ``RUN_DIR/metrics.json`` (an older schema version migrated: :func:`dwbench.versions.migrate`); raises
    :class:`DwbenchError` if it is missing, not JSON, or of a version this dwbench does not read."""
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
    metrics = migrate("metrics", metrics, f)  # an older version brought to this one; a newer one refused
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
