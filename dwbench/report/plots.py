"""Figures of run folders (matplotlib, Agg backend, each saved as PNG and PDF).

- per-action heatmap, methods x actions with the values printed, one panel per 2D source (``per_action_<metric>``);
- error vs frame interval (ms) and vs non-uniform window, when runs vary them: lines for the methods measured at
  two or more settings, labelled reference lines for the rest;
- training curves of runs with ``train_log.jsonl`` (in the run folder, metrics.json's ``train_dir`` or the
  folder of the checkpoint the run read), and the validation curves of all of them in one figure;
- :func:`plot_error_over_time`: per-output error of one sequence over time with the capture schedule below;
- :func:`plot_skeleton`: a 3D pose (ground truth and prediction) and its projection into every view.

A method has one colour in every figure of a report (:class:`dwbench.report.colors.Palette`).
"""

from __future__ import annotations

import json
import os
from pathlib import Path

import numpy as np

from ..data.specs import action_short, actions
from ..errors import DwbenchError
from .colors import Palette, distinct, variant_key
from .runs import Run, load_runs
from .sources import source_title
from .tables import METRICS

_DPI = 150


def _plt():
    import matplotlib

    matplotlib.use("Agg", force=True)
    import matplotlib.pyplot as plt

    return plt


def _save(fig, out: Path) -> list[Path]:
    """Save ``fig`` as ``out.png`` and ``out.pdf``; returns both paths."""
    import io

    from ..errors import write_error
    from ..outputs import write_output

    try:
        out.parent.mkdir(parents=True, exist_ok=True)
    except OSError as e:
        raise write_error(e, out.parent, "the figures") from None
    paths = [out.with_suffix(".png"), out.with_suffix(".pdf")]
    try:
        for p in paths:  # rendered in memory, then written whole or not at all (a full disk is one line)
            buf = io.BytesIO()
            fig.savefig(buf, format=p.suffix[1:], dpi=_DPI, bbox_inches="tight")
            write_output(p, buf.getvalue(), what="the figures")
    finally:
        _plt().close(fig)
    return paths


def _run_label(r: Run) -> str:
    parts = [r.label, r.input_type]
    if r.get("interval") not in (None, 1):
        parts.append(f"k={r.get('interval')}")
    if r.get("window") is not None:
        parts.append(f"x={r.get('window')}")
    if r.get("ablation") not in (None, "full") and r.get("method") != "densewarper":  # DenseWarper's label names it
        parts.append(str(r.get("ablation")))
    return f"{' '.join(parts)} [{source_title(r.source)[5:]}]"


def _unique_run_labels(runs: list[Run]) -> list[str]:
    """:func:`_run_label` of each run, with the run folder appended where two runs would read alike."""
    labels = [_run_label(r) for r in runs]
    return [f"{lab} ({r.name})" if labels.count(lab) > 1 else lab for lab, r in zip(labels, runs)]


def _add_point(series: dict, name: str, x: float, y: float, run: Run) -> None:
    """Add (x, y) to the series ``name``; a second run at the same x is another series (named by its run),
    never a vertical jump inside one line."""
    if any(px == x for px, *_ in series.get(name, [])):
        name = f"{name} ({run.name})"
    series.setdefault(name, []).append((x, y, run))


def _styles(n: int) -> list[dict]:
    """``n`` distinct (colour, marker) styles for series that are not runs of a method: 20 colours of tab20
    (pairs split so neighbours differ), then the same colours with the next marker."""
    import matplotlib

    cmap = matplotlib.colormaps["tab20"]
    colours = [cmap(i) for i in list(range(0, 20, 2)) + list(range(1, 20, 2))]
    markers = ["o", "s", "^", "D", "v", "P", "X", "*"]
    return [{"color": colours[i % 20], "marker": markers[(i // 20) % len(markers)]} for i in range(n)]


def _gid(run: Run) -> str:
    """The id of a run's method variant on every artist drawn in its colour (tests read colours through it; SVG
    output would carry it as the element id)."""
    m, label = variant_key(run)
    return f"variant:{m}|{label}"


def _panels(runs: list[Run]) -> list[tuple[str, list[tuple[Run, str]]]]:
    """(2D source title, [(run, its label without the source)]) in title order: different detectors never share
    an axis or a colour scale."""
    panels: dict[str, list[tuple[Run, str]]] = {}
    for r, lab in zip(runs, _unique_run_labels(runs)):
        title = source_title(r.source)
        panels.setdefault(title, []).append((r, lab.replace(f" [{title[5:]}]", "")))
    return sorted(panels.items())


#: heatmap geometry, inches: one cell, the gap between panels (their title and column labels)
_CELL_W, _CELL_H, _HEADER_H = 0.52, 0.26, 0.8


def _text_colour(rgba) -> str:
    """Black on a light cell, white on a dark one."""
    r, g, b = rgba[:3]
    return "white" if 0.299 * r + 0.587 * g + 0.114 * b < 0.5 else "black"


def _heatmap_panel(ax, cax, rows: list[tuple[Run, str, list]], columns: list[str], title: str, mtitle: str,
                   palette: Palette) -> None:
    """One source's methods x actions: the values printed, the best of each column bold, each row's method
    swatch (colour and input marker) between its label and the cells."""
    import matplotlib
    from matplotlib.colors import Normalize
    from matplotlib.transforms import blended_transform_factory

    m = np.array([[np.nan if v is None else v for v in vals] for _, _, vals in rows], float).reshape(
        len(rows), len(columns))
    cmap = matplotlib.colormaps["YlOrRd"].with_extremes(bad="0.93")
    finite = m[np.isfinite(m)]
    lo = float(finite.min()) if finite.size else 0.0
    # the 95th percentile tops the scale: one diverged run must not wash every other cell out to one colour
    hi = float(np.percentile(finite, 95)) if finite.size else 1.0
    norm = Normalize(lo, max(hi, lo + 1e-6), clip=True)
    im = ax.imshow(np.ma.masked_invalid(m), cmap=cmap, norm=norm, aspect="auto", interpolation="nearest")
    for j in range(len(columns)):
        col = m[:, j]
        best = np.nanmin(col) if np.isfinite(col).sum() >= 2 else None
        for i, v in enumerate(col):
            if not np.isfinite(v):
                ax.text(j, i, "–", ha="center", va="center", fontsize=7, color="0.45")
                continue
            ax.text(j, i, f"{v:.1f}", ha="center", va="center", fontsize=7, color=_text_colour(cmap(norm(v))),
                    fontweight="bold" if best is not None and v == best else "normal")
    ax.set_xticks(np.arange(len(columns)), columns, fontsize=8)
    ax.xaxis.tick_top()
    ax.tick_params(axis="x", length=0, pad=2)
    ax.get_xticklabels()[-1].set_fontweight("bold")
    ax.set_yticks(np.arange(len(rows)), [lab for _, lab, _ in rows], fontsize=8)
    ax.tick_params(axis="y", length=0, pad=13)
    # white lines between the cells and a wider one before Avg
    ax.set_xticks(np.arange(len(columns) + 1) - 0.5, minor=True)
    ax.set_yticks(np.arange(len(rows) + 1) - 0.5, minor=True)
    ax.tick_params(which="minor", length=0)
    ax.grid(which="minor", color="white", linewidth=0.8)
    ax.axvline(len(columns) - 1.5, color="white", linewidth=4)
    for s in ax.spines.values():
        s.set_visible(False)
    beside = blended_transform_factory(ax.transAxes, ax.transData)
    for i, (r, _, _) in enumerate(rows):
        ax.plot([-6.5 / 72 / ax.figure.get_size_inches()[0] / ax.get_position().width], [i], ls="none",
                transform=beside, clip_on=False, markersize=6, gid=_gid(r), **palette.style(r))
    ax.set_title(f"{mtitle} per action, {title} (sorted by Avg)", fontsize=10, loc="left")
    cb = ax.figure.colorbar(im, cax=cax)
    cb.ax.tick_params(labelsize=7)
    cb.outline.set_visible(False)


def plot_per_action(runs: list[Run], out: Path, metric: str = "mpjpe", palette: Palette | None = None
                    ) -> list[Path]:
    """Error per action (paper order) and Avg as a methods x actions heatmap with every value printed: one panel
    per 2D source (different detectors never share a colour scale), its rows sorted by Avg (best on top), the
    best value of each column bold, each row's method colour (the same in every figure) and input marker beside
    its label. At most ~2000 px wide at the default DPI. Returns the files."""
    plt = _plt()
    palette = palette or Palette(runs)
    mkey, mtitle = METRICS[metric]
    names = [a for a in actions() if any(r.value(mkey, a) is not None for r in runs)]
    if not names:
        names = sorted({a for r in runs for a in ((r.get(mkey) or {}).get("per_action") or {})})
    columns = [action_short(a) for a in names] + ["Avg"]
    panels = []
    for title, members in _panels(runs):
        rows = [(r, lab, [r.value(mkey, a) for a in names] + [r.value(mkey)]) for r, lab in members]
        rows.sort(key=lambda t: (t[2][-1] is None, t[2][-1] or 0.0, t[1]))
        panels.append((title, rows))
    longest = max((len(lab) for _, rows in panels for _, lab, _ in rows), default=10)
    label_w = 0.25 + 0.062 * longest   # 8 pt labels and the swatch
    cell_w = min(_CELL_W, (12.6 - label_w - 0.9) / len(columns))  # wide reports stay within a page
    width = label_w + cell_w * len(columns) + 0.9
    heights = [_HEADER_H + _CELL_H * max(len(rows), 1) for _, rows in panels]
    height = sum(heights) + 0.15
    fig = plt.figure(figsize=(width, height))
    top = height
    for (title, rows), h in zip(panels, heights):
        top -= h
        box = [label_w / width, (top + 0.05) / height, cell_w * len(columns) / width, (h - _HEADER_H) / height]
        ax = fig.add_axes(box)
        cax = fig.add_axes([box[0] + box[2] + 0.1 / width, box[1], 0.1 / width, box[3]])
        _heatmap_panel(ax, cax, rows, columns, title, mtitle, palette)
    return _save(fig, out)


def _line_plot(series: dict[str, list[tuple[float, float]]], xlabel: str, ylabel: str, title: str,
               out: Path, styles: list[dict] | None = None) -> list[Path]:
    """Lines with their legend beside the axes; ``styles``: one (colour, marker) per series (method colours),
    by default distinct colours."""
    plt = _plt()
    fig, ax = plt.subplots(figsize=(6.4, 4.2))
    for (name, pts), style in zip(series.items(), distinct(styles) if styles else _styles(len(series))):
        pts = sorted(pts)
        ax.plot([p[0] for p in pts], [p[1] for p in pts], label=name, **style)
    ax.set_xlabel(xlabel)
    ax.set_ylabel(ylabel)
    ax.set_title(title)
    ax.grid(alpha=0.3)
    # beside the axes, never over the lines (the series names are long: they say what tells them apart)
    ax.legend(fontsize=8, loc="upper left", bbox_to_anchor=(1.02, 1.0), borderaxespad=0.0)
    return _save(fig, out)


def _spread(ys: list[float], gap: float) -> list[float]:
    """Positions as close to ``ys`` as they can be with at least ``gap`` between any two, order kept (labels
    beside an axes: overlapping ones are pushed apart about their mean, never further than needed)."""
    order = sorted(range(len(ys)), key=lambda i: ys[i])
    clusters: list[list[int]] = []   # runs of labels that touch, each placed about the mean of its wishes

    def bottom(c):
        return float(np.mean([ys[i] - k * gap for k, i in enumerate(c)]))

    for i in order:
        clusters.append([i])
        while len(clusters) > 1 and bottom(clusters[-2]) + len(clusters[-2]) * gap > bottom(clusters[-1]):
            last = clusters.pop()
            clusters[-1].extend(last)
    out = [0.0] * len(ys)
    for c in clusters:
        b = bottom(c)
        for k, i in enumerate(c):
            out[i] = b + k * gap
    return out


#: measured-against figures, inches: one panel, the space above and below it
_VS_W, _VS_H, _VS_PAD = 5.4, 3.0, 0.95


def _readable(colour) -> tuple:
    """``colour`` darkened until text in it reads on white (a light variant shade keeps its line colour)."""
    from matplotlib.colors import to_rgb

    rgb = to_rgb(colour)
    lum = 0.299 * rgb[0] + 0.587 * rgb[1] + 0.114 * rgb[2]
    return tuple(c * min(1.0, 0.55 / lum) for c in rgb) if lum > 0.55 else rgb


def _direct_labels(ax, labels: list[tuple[float, float, str, tuple]]) -> None:
    """Each (x, y, text, colour) written beside the axes' right edge at the height of y, pushed apart so none
    overlaps; a short elbow in the margin leads from the edge at y to its label (a line that ends at the right
    edge reaches it, a reference line is already there), so no leader crosses a label or the data."""
    from matplotlib.lines import Line2D

    fig = ax.figure
    box = ax.get_position()
    height_pt = box.height * fig.get_size_inches()[1] * 72
    to_frac = ax.transAxes.inverted()
    wish = [to_frac.transform(ax.transData.transform((x, y)))[1] for x, y, _, _ in labels]
    placed = _spread([w * height_pt for w in wish], 9.5)
    for (x, y, text, colour), w, p in zip(labels, wish, placed):
        p /= height_pt
        x0 = to_frac.transform(ax.transData.transform((x, y)))[0]
        ax.add_line(Line2D([x0, 1.0, 1.035, 1.06], [w, w, p, p], transform=ax.transAxes, clip_on=False,
                           color=colour, linewidth=0.7, alpha=0.8, gid="leader"))
        ax.text(1.07, p, text, transform=ax.transAxes, fontsize=7.5, color=_readable(colour), va="center",
                ha="left", clip_on=False)


def _vs_figure(points: list[tuple[str, str, Run, float, float]], xlabel: str, what: str, metric: str,
               out: Path, palette: Palette, unit: str) -> list[Path]:
    """Error against a setting: ``points`` are (panel title, series name, run, x, error). One panel per 2D
    source; a series measured at two or more x is a line, one measured at a single x a dashed reference line
    across the panel (with a marker where it was measured), each labelled at the right with its name (a
    reference line also with its value): no legend to decode. Panels without any line are left out unless no
    panel has one."""
    plt = _plt()
    _, mtitle = METRICS[metric]
    if not points:
        raise DwbenchError(f"no run with a {what} and a {mtitle} to draw against it")
    panels: dict[str, dict[str, list]] = {}
    for title, name, r, x, y in points:
        _add_point(panels.setdefault(title, {}), name, x, y, r)
    lined = {t: s for t, s in panels.items() if any(len(p) >= 2 for p in s.values())}
    panels = dict(sorted((lined or panels).items()))
    n_labels = max((len(s) for s in panels.values()), default=1)
    panel_h = max(_VS_H, 0.15 * n_labels)   # room for every label beside the panel
    longest = max((len(n) for s in panels.values() for n in s), default=10) + 8
    width = 0.8 + _VS_W + 0.45 + 0.056 * longest
    height = len(panels) * (panel_h + _VS_PAD) + 0.2
    # one x axis for all panels, ticked at the settings measured: they read against each other
    xs = sorted({x for series in panels.values() for pts in series.values() for x, _, _ in pts})
    span = (xs[-1] - xs[0]) or max(abs(xs[0]), 1.0)
    # where every reference was measured at one setting, the note says it once instead of every label
    ref_xs = {pts[0][0] for series in panels.values() for pts in series.values() if len(pts) == 1}
    fig = plt.figure(figsize=(width, height))
    for k, (title, series) in enumerate(panels.items()):
        y0 = height - (k + 1) * (panel_h + _VS_PAD) + 0.55
        ax = fig.add_axes([0.8 / width, y0 / height, _VS_W / width, panel_h / height])
        ax.set_xlim(xs[0] - 0.05 * span, xs[-1] + 0.05 * span)
        labels = []
        for name, pts in series.items():
            pts = sorted(pts, key=lambda p: p[0])
            r = pts[0][2]
            style = palette.style(r)
            if len(pts) >= 2:
                ax.plot([p[0] for p in pts], [p[1] for p in pts], linewidth=1.6, markersize=5, label=name,
                        gid=_gid(r), **style)
                if pts[-1][0] == xs[-1]:
                    labels.append((pts[-1][0], pts[-1][1], name, style["color"]))
                else:  # ends inside the panel: labelled at its end, where nothing else is drawn yet
                    ax.annotate(name, (pts[-1][0], pts[-1][1]), xytext=(6, 0), textcoords="offset points",
                                fontsize=7.5, color=_readable(style["color"]), va="center", ha="left",
                                bbox={"boxstyle": "square,pad=0.1", "facecolor": "white", "edgecolor": "none",
                                      "alpha": 0.75})
            else:
                x, y = pts[0][0], pts[0][1]
                ax.axhline(y, color=style["color"], linewidth=1.0, linestyle=(0, (5, 3)), alpha=0.85,
                           label=f"_ref {name}", gid=_gid(r))
                ax.plot([x], [y], linestyle="none", markersize=4.5, gid=_gid(r), **style)
                at = "" if len(ref_xs) == 1 else f" at {x:g} {unit}"
                labels.append((ax.get_xlim()[1], y, f"{name}: {y:.1f}{at}", style["color"]))
        ax.set_xticks(xs, [f"{x:g}" for x in xs])
        ax.margins(y=0.08)
        ax.autoscale_view()
        ax.set_xlabel(xlabel, fontsize=9)
        ax.set_ylabel(mtitle, fontsize=9)
        ax.set_title(f"{mtitle} vs {what}, {title}", fontsize=10, loc="left")
        ax.grid(alpha=0.3)
        _direct_labels(ax, labels)
    where = f"at {next(iter(ref_xs)):g} {unit}" if len(ref_xs) == 1 else f"at one {what}"
    fig.text(0.8 / width, 0.05 / height, f"solid: measured at two or more {what}s; dashed: measured {where} only "
             "(its value across the panel, a marker where it was measured)", fontsize=7.5, color="0.35")
    return _save(fig, out)


def plot_vs_interval(runs: list[Run], out: Path, metric: str = "mpjpe", palette: Palette | None = None
                     ) -> list[Path]:
    """Error against the frame interval in ms (uniform schedules only), one panel per 2D source: a line per
    method measured at two or more intervals, a labelled reference line per method measured at one."""
    mkey, _ = METRICS[metric]
    points = []
    for r in runs:
        v = r.value(mkey)
        if r.get("window") is None and r.get("interval") is not None and v is not None:
            points.append((source_title(r.source), f"{r.label} {r.input_type}", r,
                           r.frame_ms * int(r.get("interval")), v))
    return _vs_figure(points, "interval between captures (ms)", "interval", metric, out,
                      palette or Palette(runs), "ms")


def plot_vs_window(runs: list[Run], out: Path, metric: str = "mpjpe", palette: Palette | None = None
                   ) -> list[Path]:
    """Error against the non-uniform window x (uniform interval-1 interleaving counts as x = number of views),
    drawn like :func:`plot_vs_interval`."""
    mkey, _ = METRICS[metric]
    points = []
    for r in runs:
        v = r.value(mkey)
        if v is not None and (r.get("window") is not None or
                              (r.input_type.lower() == "sparse" and r.get("interval") == 1)):
            points.append((source_title(r.source), r.label, r, float(r.get("window") or r.n_views), v))
    return _vs_figure(points, "non-uniform window x (frames)", "window", metric, out,
                      palette or Palette(runs), "frames")


def train_log_path(run: Run) -> Path | None:
    """``train_log.jsonl`` of a run folder, else of the training folder metrics.json names (``train_dir``), else
    of the folder of the checkpoint the run read (``model.options.checkpoint``: a training folder or a file in
    one; runs written before ``train_dir`` was recorded for a stopped training name only that). A relative path
    is tried against the run folder, then the current directory."""
    from ..train_config import LOG, training_folder

    model = run.get("model")
    ckpt = model.get("options", {}).get("checkpoint") if isinstance(model, dict) else None
    named = [training_folder(p) for p in (run.get("train_dir"), ckpt) if isinstance(p, str) and p]
    folders = [run.path] + [f for p in named for f in ([p] if p.is_absolute() else [run.path / p, p])]
    return next((f / LOG for f in folders if (f / LOG).is_file()), None)


def read_train_log(log: Path) -> list[dict]:
    """The rows of a ``train_log.jsonl``; a line that is not JSON is refused with its number."""
    rows = []
    for n, line in enumerate(Path(log).read_text().splitlines(), 1):
        if line.strip():
            try:
                rows.append(json.loads(line))
            except json.JSONDecodeError:
                raise DwbenchError(f"line {n} is not JSON", log) from None
    return rows


def _validation(rows: list[dict]) -> list[tuple[float, float]]:
    return [(r["step"], r["val_mpjpe_mm"]) for r in rows if "step" in r and r.get("val_mpjpe_mm") is not None]


def plot_validation_curves(curves: dict[str, list[tuple[float, float]]], out: Path,
                           styles: dict[str, dict] | None = None) -> list[Path]:
    """The validation curves of several trainings in one figure, each as its change (%) from its first
    validation, so that curves tens of mm apart share one axis and a flat one reads as flat; the legend gives
    each curve's first and last value (mm). ``curves``: label -> [(step, validation MPJPE mm)]; ``styles``:
    label -> (colour, marker) of its method."""
    series = {}
    for name, pts in curves.items():
        pts = sorted(pts)
        first, last = pts[0][1], pts[-1][1]
        label = f"{name}: {first:.2f} -> {last:.2f} mm"
        series[label] = [(step, 100.0 * (v - first) / max(abs(first), 1e-9)) for step, v in pts]
    return _line_plot(series, "step", "validation MPJPE, change from the first validation (%)",
                      "validation curves", out, styles=[styles[n] for n in curves] if styles else None)


def plot_training_curve(log: Path, out: Path, title: str = "") -> list[Path]:
    """Loss (log scale) against step and, where logged, validation MPJPE (mm) on a second axis."""
    return _plot_training_rows(read_train_log(log), log, out, title)


def _plot_training_rows(rows: list[dict], log: Path, out: Path, title: str) -> list[Path]:
    """:func:`plot_training_curve` of the rows read from ``log``."""
    plt = _plt()
    loss = [(r["step"], r["loss"]) for r in rows if "step" in r and r.get("loss") is not None]
    val = _validation(rows)
    if not loss and not val:
        raise DwbenchError("no line with `step` and `loss`", log)
    fig, ax = plt.subplots(figsize=(6.4, 4.2))
    handles = []
    if loss:
        from matplotlib.ticker import FuncFormatter, LogLocator, MaxNLocator

        steps, values = (np.asarray(a, float) for a in zip(*loss))
        if len(values) >= 20:  # batch-to-batch noise hides the trend: the raw loss faint, its running mean bold
            w = max(5, len(values) // 20)
            smooth = np.convolve(values, np.ones(w) / w, mode="valid")
            ax.plot(steps, values, color="tab:blue", alpha=0.25, linewidth=0.8)
            handles += ax.plot(steps[w - 1:], smooth, color="tab:blue", label=f"training loss (mean of {w} steps)")
        else:
            handles += ax.plot(steps, values, color="tab:blue", label="training loss")
        ax.xaxis.set_major_locator(MaxNLocator(integer=True))
        ax.set_yscale("log")
        # plain numbers (3, 10, 30), not 3x10^0; minor labels only where a decade has no major one to read
        plain = FuncFormatter(lambda v, _: f"{v:g}")
        ax.yaxis.set_major_formatter(plain)
        if values.max() / max(values.min(), 1e-12) < 100:
            ax.yaxis.set_minor_locator(LogLocator(subs=(2.0, 3.0, 5.0)))
            ax.yaxis.set_minor_formatter(plain)
        else:
            ax.yaxis.set_minor_formatter(FuncFormatter(lambda v, _: ""))
    ax.set_xlabel("step")
    ax.set_ylabel("loss", color="tab:blue")
    if val:
        ax2 = ax.twinx()
        handles += ax2.plot(*zip(*val), color="tab:red", marker="o", label="validation MPJPE (mm)")
        ax2.set_ylabel("validation MPJPE (mm)", color="tab:red")
        ax2.ticklabel_format(axis="y", style="plain", useOffset=False)  # 13.2 mm, not "+1.32e1" and 0.0014
    ax.set_title(title or "training")
    ax.grid(alpha=0.3)
    # above the axes: the curves fill the plot area
    ax.legend(handles=handles, fontsize=8, loc="lower left", bbox_to_anchor=(0.0, 1.08), ncol=2,
              borderaxespad=0.0)
    return _save(fig, out)


def _captures(run_dir: Path, n_frames: int | None) -> tuple[np.ndarray, np.ndarray] | None:
    """(frame, view) arrays of the schedule used for a sequence of ``n_frames`` (``schedule.json``)."""
    p = run_dir / "schedule.json"
    if not p.is_file():
        return None
    d = json.loads(p.read_text())
    sched = d.get(str(n_frames)) if n_frames is not None else None
    sched = sched or (d if "captures" in d else next(iter(d.values()), None))
    if not isinstance(sched, dict) or "captures" not in sched:
        return None
    return np.asarray(sched["captures"]["frame"]), np.asarray(sched["captures"]["view"])


def plot_error_over_time(run_dir: str | os.PathLike, out: str | os.PathLike, sequence: str | None = None,
                         fps: float = 50.0) -> list[Path]:
    """Root-relative MPJPE (mm) of each output of one sequence over time, its capture schedule underneath.

    Args:
        run_dir: a run folder with ``predictions.h5`` (and ``schedule.json`` for the lower panel).
        out: file path without suffix; PNG and PDF are written.
        sequence: ``"S9/Walking_1"``; default the first sequence in the file.
        fps: frame rate for the time axis (the run's ``interval_ms / interval`` where metrics.json has it).
    """
    import h5py

    from .. import metrics

    run_dir, out = Path(run_dir), Path(out)
    p = run_dir / "predictions.h5"
    if not p.is_file():
        raise DwbenchError("no predictions.h5 in this run folder", run_dir)
    with h5py.File(p, "r") as f:
        names = [f"{s}/{a}" for s in f["sequences"] for a in f["sequences"][s]]
        name = sequence or (names[0] if names else None)
        if name not in names:
            raise DwbenchError(f"no sequence {name!r} in predictions.h5 ({len(names)} sequences)", p)
        g = f["sequences"][name]
        frames, pred, gt = g["frames"][()], g["pred3d"][()], g["gt3d"][()]
        n_frames = int(g.attrs["n_frames"]) if "n_frames" in g.attrs else None
    if (run_dir / "metrics.json").is_file():
        fps = 1000.0 / Run(run_dir, run_dir.name, json.loads((run_dir / "metrics.json").read_text())).frame_ms
    err = metrics.mpjpe_root_relative(pred.astype(np.float64), gt.astype(np.float64))
    caps = _captures(run_dir, n_frames)
    plt = _plt()
    fig, axes = plt.subplots(2 if caps else 1, 1, figsize=(9, 4.8 if caps else 3.2), sharex=True, squeeze=False,
                             gridspec_kw={"height_ratios": [3, 1]} if caps else None)
    t = frames * 1000.0 / fps
    axes[0, 0].plot(t, err, lw=1.0, marker=".", ms=3)
    axes[0, 0].set_ylabel("MPJPE (mm)")
    axes[0, 0].set_title(f"{run_dir.name}: {name}")
    axes[0, 0].grid(alpha=0.3)
    if caps:
        cf, cv = caps
        keep = cf <= frames.max() if frames.size else np.ones_like(cf, bool)
        ax = axes[1, 0]
        ax.scatter(cf[keep] * 1000.0 / fps, cv[keep], marker="|", s=60, c=cv[keep], cmap="tab10", vmin=0, vmax=9)
        views = np.unique(cv)
        ax.set_yticks(views, [f"view {v + 1}" for v in views])
        ax.set_ylim(views.min() - 0.5, views.max() + 0.5)
        ax.set_ylabel("captures")
    axes[-1, 0].set_xlabel("time (ms)")
    return _save(fig, out)


def plot_skeleton(run_dir: str | os.PathLike, store_path: str | os.PathLike, sequence: str, frame: int,
                  out: str | os.PathLike) -> list[Path]:
    """Ground-truth and predicted 3D pose (mm, world) at ``frame`` and their projections into every view (px).

    ``frame`` must be one of the sequence's output frames in ``predictions.h5``.
    """
    import h5py

    from ..data.specs import skeleton
    from ..data.store import open_store
    from ..geometry.camera import project

    run_dir, out = Path(run_dir), Path(out)
    with h5py.File(run_dir / "predictions.h5", "r") as f:
        if f"sequences/{sequence}" not in f:
            raise DwbenchError(f"no sequence {sequence!r} in predictions.h5", run_dir)
        g = f["sequences"][sequence]
        hit = np.flatnonzero(g["frames"][()] == frame)
        if hit.size == 0:
            raise DwbenchError(f"frame {frame} is not an output frame of {sequence}", run_dir)
        pred = g["pred3d"][int(hit[0])].astype(np.float64)
    with open_store(store_path) as store:
        seq = store.sequence(sequence)
        gt = np.asarray(seq.gt3d[frame], dtype=np.float64)
        cams = seq.cameras
    bones = skeleton("h36m17").bones if gt.shape[0] == 17 else []
    plt = _plt()
    fig = plt.figure(figsize=(4 * (len(cams) + 1), 4))
    ax = fig.add_subplot(1, len(cams) + 1, 1, projection="3d")
    for pose, colour, lab in ((gt, "tab:green", "ground truth"), (pred, "tab:red", "prediction")):
        for a, b in bones:
            ax.plot(*pose[[a, b]].T, color=colour, lw=2)
        ax.scatter(*pose.T, color=colour, s=8, label=lab)
    centre, half = gt.mean(0), max(np.ptp(gt, axis=0).max() / 2, 1.0)
    for setlim, c in zip((ax.set_xlim, ax.set_ylim, ax.set_zlim), centre):
        setlim(c - half, c + half)
    ax.set_xlabel("x (mm)")
    ax.set_ylabel("y (mm)")
    ax.set_zlabel("z (mm)")
    ax.legend(fontsize=8)
    ax.set_title(f"{sequence} frame {frame}")
    for v, cam in enumerate(cams):
        a2 = fig.add_subplot(1, len(cams) + 1, v + 2)
        for pose, colour in ((gt, "tab:green"), (pred, "tab:red")):
            uv = project(cam, pose)
            for a, b in bones:
                a2.plot(*uv[[a, b]].T, color=colour, lw=1.5)
            a2.scatter(*uv.T, color=colour, s=6)
        w, h = cam.image_size if cam.image_size else (None, None)
        if w:
            a2.set_xlim(0, w)
            a2.set_ylim(h, 0)
        else:
            a2.invert_yaxis()
        a2.set_aspect("equal")
        a2.set_title(f"view {v + 1}")
    return _save(fig, out)


def _figure_name(run: Run) -> str:
    """A file-name slug of what a run is: label, input, interval or window, 2D source, e.g.
    ``densewarper-fusion-only_sparse_k1_sb-like`` (for a sweep's run folders, which are all called ``run``)."""
    import re

    m = run.metrics
    parts = [run.label, m.get("input")]
    if m.get("input") != "full":
        parts.append(f"w{m['window']}" if m.get("window") is not None else f"k{m.get('interval')}")
    parts.append(str(m.get("source") or "").split(":", 1)[-1].split("@", 1)[0])
    slugs = [re.sub(r"[^a-z0-9]+", "-", str(p).lower()).strip("-") for p in parts if p not in (None, "")]
    return "_".join(s for s in slugs if s)


def write_plots(run_dirs, out_dir: str | os.PathLike, metric: str = "mpjpe", *, progress: bool = False) -> list[Path]:
    """Every figure the runs support into ``out_dir``; returns the files written (PNG and PDF each).

    Per-action heatmap always; error vs interval when a method was measured at two or more intervals; error vs
    window when a run has a non-uniform window; a training curve per run with a training log, and their
    validation curves in one figure when two or more have one; error over time of the first sequence of each run with
    ``predictions.h5``. ``progress``: a bar over the figures (seconds each).
    """
    from ..console import progress_bar

    runs = load_runs(run_dirs)
    out_dir = Path(out_dir)
    mkey = METRICS[metric][0]
    with progress_bar(progress, "runs", transient=True) as bar:
        task = bar.add_task("figures", total=len(runs) + 1)
        palette = Palette(runs)  # one for every figure: a method keeps its colour across them
        files = plot_per_action(runs, out_dir / f"per_action_{metric.replace('-', '_')}", metric, palette)
        measured: dict[tuple, set] = {}
        for r in runs:
            if r.get("window") is None and r.get("interval") is not None and r.value(mkey) is not None:
                measured.setdefault((r.source, r.label, r.input_type), set()).add(r.get("interval"))
        if any(len(k) >= 2 for k in measured.values()):  # else the figure would hold reference lines only
            files += plot_vs_interval(runs, out_dir / "vs_interval", metric, palette)
        if any(r.get("window") is not None for r in runs):
            files += plot_vs_window(runs, out_dir / "vs_window", metric, palette)
        bar.advance(task)
        # a run folder's own name, except a sweep's (all called `run`): what the run is
        names = [_figure_name(r) if r.path.name == "run" else r.name.replace(os.sep, "_") for r in runs]
        curves, curve_styles = {}, {}
        for r, label, safe in zip(runs, _unique_run_labels(runs), names):
            if names.count(safe) > 1:  # two runs that the slug does not tell apart: add their cell folder
                safe += "_" + r.path.parent.name
            log = train_log_path(r)
            if log is not None:
                rows = read_train_log(log)  # read once for both figures
                files += _plot_training_rows(rows, log, out_dir / f"train_{safe}", f"training: {label}")
                if len(val := _validation(rows)) >= 2:
                    curves[label], curve_styles[label] = val, palette.style(r)
            if (r.path / "predictions.h5").is_file():
                files += plot_error_over_time(r.path, out_dir / f"error_over_time_{safe}")
            bar.advance(task)
        if len(curves) >= 2:
            files += plot_validation_curves(curves, out_dir / "validation_curves", curve_styles)
    return files
