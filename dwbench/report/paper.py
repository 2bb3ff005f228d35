"""The paper's published numbers (``data_specs/paper_results.yaml``) and how a run is matched with them."""

from __future__ import annotations

import re

from ..data.specs import load_yaml
from .runs import MISSING, Run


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


def paper_entries(table: str, dataset: str | None, metric: str | None) -> list[dict]:
    """The paper's result entries of ``table`` for the dataset family of ``dataset`` (and ``metric``, if given)."""
    family = "3dhp" if str(dataset).lower() in ("3dhp", "mpi-inf-3dhp", "mpii3dhp") else "h36m"
    return [e for e in paper_results()["results"]
            if e["table"] in ((table,) if table != "main" else ("main", "3dhp"))
            and e.get("dataset") == family and (metric is None or e.get("metric") == metric)]


def paper_key(run: Run) -> str | None:
    """The paper method a run is compared with: its label's (``Algebraic``, ``Adafuse``), or for DenseWarper
    rows, whose labels carry their variant (``DenseWarper (fusion only)``), DenseWarper's: the tables match
    the ablation, interval and window themselves."""
    direct = paper_method(run.label)
    if direct is None and run.get("method") == "densewarper":
        return paper_method(run.label.split(" (")[0])
    return direct


def main_protocol(run: Run) -> bool:
    """Whether a run is under the paper's main-table protocol (interval 1, uniform, nothing ablated), the
    only runs that may be compared with the paper's main-table rows."""
    return (run.get("interval") in (None, 1) and run.get("window") is None
            and run.get("ablation") in (None, "full"))


def paper_meta(e: dict) -> dict:
    """A paper entry's row metadata (method marked ``(paper)``, input type, ablation, interval, window)."""
    return {"method": f"{e['method']} (paper)", "input_type": e.get("input_type", MISSING),
            "ablation": e.get("ablation"), "interval": e.get("interval"), "window": e.get("window")}
