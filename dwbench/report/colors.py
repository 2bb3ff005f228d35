"""One colour per method, the same in every figure of a report.

A method's hue is fixed by its place in the method registry (:func:`dwbench.methods.available`), so a method
keeps its colour whatever else a report holds; the variants of one registered method (DenseWarper's ablations,
any other label a run of it carries) are shades of that hue, the method's own configuration (ablation ``full`` or
none) the plain hue; a method the registry does not know (a run folder written by a method since renamed) takes
the hues after the registry's, in name order. The input type picks the marker, so the Full and Sparse runs of one
method share a colour and still differ.
"""

from __future__ import annotations

from typing import cast

from .runs import Run

#: 20 hues far enough apart to name: tab10 with brown and grey last (a darkened orange or any shade reads as
#: them), then the dark ends of tab20b and tab20c
_HUES = ["#1f77b4", "#ff7f0e", "#2ca02c", "#d62728", "#9467bd", "#17becf", "#e377c2", "#bcbd22", "#8c564b",
         "#7f7f7f", "#393b79", "#637939", "#8c6d31", "#843c39", "#7b4173", "#3182bd", "#e6550d", "#31a354",
         "#756bb1", "#636363"]
#: shade of the n-th variant of a method: < 0 towards black, > 0 towards white (light enough to tell, dark
#: enough to see as a thin line on white)
_SHADES = [0.0, -0.4, 0.45, -0.65, 0.7]
#: input type (lower case, as metrics.json's ``input``) -> marker
_MARKERS = {"full": "s", "sparse": "o", "sync": "^", "interp": "^"}
_OTHER_MARKERS = ["D", "v", "P", "X", "*", "<", ">", "h"]


def method_of(run: Run) -> str:
    """The registered method name of a run (metrics.json's ``method``; its label where that is missing)."""
    return str(run.get("method") or run.label).lower()


def variant_key(run: Run) -> tuple[str, str]:
    """What one colour stands for: (registered method, the run's label)."""
    return method_of(run), run.label


def _registry() -> list[str]:
    try:
        from ..methods import available

        return list(available())
    except Exception:  # a figure is drawn from metrics.json alone: a registry that cannot load costs only hues
        return []


def _shade(hex_colour: str, amount: float) -> tuple[float, float, float]:
    from matplotlib.colors import to_rgb

    rgb = to_rgb(hex_colour)
    target = 1.0 if amount > 0 else 0.0
    return cast("tuple[float, float, float]", tuple(c + (target - c) * abs(amount) for c in rgb))  # rgb: 3


def _is_plain(run: Run) -> bool:
    """The method as configured by default: DenseWarper with its full model, any method without an ablation."""
    return run.get("ablation") in (None, "full")


class Palette:
    """Colour and marker of every run of a report, fixed once for all its figures.

    ``Palette(runs)``: hues from the registry order (independent of ``runs``); shades by the variants of each
    method present in ``runs`` (the plain configuration first, then by label), so every figure drawn with one
    palette shows a variant in one colour.
    """

    def __init__(self, runs: list[Run]):
        registry = _registry()
        known = set(registry)
        unknown = sorted({method_of(r) for r in runs} - known)
        self._hue = {m: _HUES[i % len(_HUES)] for i, m in enumerate(registry + unknown)}
        variants: dict[str, list[tuple[bool, str]]] = {}
        for r in runs:
            entry = (not _is_plain(r), r.label)
            if entry not in variants.setdefault(method_of(r), []):
                variants[method_of(r)].append(entry)
        self._colour = {}
        for m, entries in variants.items():
            seen_labels: list[str] = []
            for _, label in sorted(entries):
                if label not in seen_labels:
                    seen_labels.append(label)
            for j, label in enumerate(seen_labels):
                self._colour[(m, label)] = _shade(self._hue[m], _SHADES[j % len(_SHADES)])

    def colour(self, run: Run) -> tuple[float, float, float]:
        key = variant_key(run)
        if key not in self._colour:  # a run the palette was not built from: its method's plain hue
            return _shade(self._hue.get(key[0], _HUES[-1]), 0.0)
        return self._colour[key]

    @staticmethod
    def marker(run: Run) -> str:
        kind = str(run.get("input") or run.input_type).lower()
        if kind in _MARKERS:
            return _MARKERS[kind]
        return _OTHER_MARKERS[sum(map(ord, kind)) % len(_OTHER_MARKERS)]

    def style(self, run: Run) -> dict:
        return {"color": self.colour(run), "marker": self.marker(run)}


def distinct(styles: list[dict]) -> list[dict]:
    """``styles`` with every (colour, marker) pair once: a series that would look like an earlier one of the same
    figure (two intervals of one method and input in the validation curves) keeps its colour and takes the next
    free marker."""
    out, used = [], set()
    for s in styles:
        s = dict(s)
        key = (tuple(s["color"]) if not isinstance(s["color"], str) else s["color"], s["marker"])
        if key in used:
            for m in _OTHER_MARKERS + list(_MARKERS.values()):
                if (key[0], m) not in used:
                    s["marker"], key = m, (key[0], m)
                    break
        used.add(key)
        out.append(s)
    return out
