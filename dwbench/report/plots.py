"""Figures of run folders (matplotlib, Agg backend, each saved as PNG and PDF).

- per-action grouped bars across runs (``per_action_<metric>``);
- error vs frame interval (ms) and vs non-uniform window, when runs vary them;
- training curves of runs with ``train_log.jsonl`` (in the run folder, metrics.json's ``train_dir`` or the
  folder of the checkpoint the run read), and the validation curves of all of them in one figure;
- :func:`plot_error_over_time`: per-output error of one sequence over time with the capture schedule below;
- :func:`plot_skeleton`: a 3D pose (ground truth and prediction) and its projection into every view.
"""

from __future__ import annotations

import json
import os
from pathlib import Path

import numpy as np

from ..data.specs import action_short, actions
from ..errors import DwbenchError
from .tables import METRICS, Run, load_runs, source_title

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
    if any(px == x for px, _ in series.get(name, [])):
        name = f"{name} ({run.name})"
    series.setdefault(name, []).append((x, y))


def _styles(n: int) -> list[dict]:
    """``n`` distinct (colour, marker) styles: 20 colours of tab20 (pairs split so neighbours differ), then the
    same colours with the next marker; no two series of one panel share both."""
    import matplotlib

    cmap = matplotlib.colormaps["tab20"]
    colours = [cmap(i) for i in list(range(0, 20, 2)) + list(range(1, 20, 2))]
    markers = ["o", "s", "^", "D", "v", "P", "X", "*"]
    return [{"color": colours[i % 20], "marker": markers[(i // 20) % len(markers)]} for i in range(n)]


def plot_per_action(runs: list[Run], out: Path, metric: str = "mpjpe") -> list[Path]:
    """Error per action (paper order) and Avg: one panel per 2D source (different detectors never share an
    axis), one line of markers per run in a colour + marker no other run of its panel has, the legend beside
    each panel. At most ~2000 px wide at the default DPI, whatever the number of runs. Returns the files."""
    plt = _plt()
    mkey, mtitle = METRICS[metric]
    names = [a for a in actions() if any(r.value(mkey, a) is not None for r in runs)]
    if not names:
        names = sorted({a for r in runs for a in ((r.get(mkey) or {}).get("per_action") or {})})
    labels = [action_short(a) for a in names] + ["Avg"]
    panels: dict[str, list[tuple[Run, str]]] = {}
    for r, lab in zip(runs, _unique_run_labels(runs)):
        panels.setdefault(source_title(r.source), []).append((r, lab))
    n_rows = max(len(panels), 1)
    tallest = max((len(v) for v in panels.values()), default=1)
    fig, axes = plt.subplots(n_rows, 1, figsize=(9.0, max(3.2, 0.2 * tallest + 1.2) * n_rows), squeeze=False)
    x = np.arange(len(labels))
    for ax, (title, members) in zip(axes[:, 0], sorted(panels.items())):
        for (r, lab), style in zip(members, _styles(len(members))):
            vals = [r.value(mkey, a) for a in names] + [r.value(mkey)]
            ax.plot(x, [np.nan if v is None else v for v in vals], linestyle="-", linewidth=0.8, markersize=5,
                    label=lab.replace(f" [{title[5:]}]", ""), **style)
        ax.axvspan(len(labels) - 1.5, len(labels) - 0.5, color="0.92", zorder=0)   # the Avg column
        ax.set_xticks(x, labels, rotation=45, ha="right")
        ax.set_xlim(-0.5, len(labels) - 0.5)
        ax.set_ylabel(mtitle)
        ax.set_title(f"{mtitle} per action, {title}", fontsize=10)
        ax.grid(axis="y", alpha=0.3)
        ax.legend(fontsize=7, loc="upper left", bbox_to_anchor=(1.01, 1.0), borderaxespad=0.0,
                  ncol=1 if len(members) <= 18 else 2)
    fig.tight_layout()
    return _save(fig, out)


def _line_plot(series: dict[str, list[tuple[float, float]]], xlabel: str, ylabel: str, title: str,
               out: Path) -> list[Path]:
    plt = _plt()
    fig, ax = plt.subplots(figsize=(6.4, 4.2))
    for (name, pts), style in zip(series.items(), _styles(len(series))):
        pts = sorted(pts)
        ax.plot([p[0] for p in pts], [p[1] for p in pts], label=name, **style)
    ax.set_xlabel(xlabel)
    ax.set_ylabel(ylabel)
    ax.set_title(title)
    ax.grid(alpha=0.3)
    # beside the axes, never over the lines (the series names are long: they say what tells them apart)
    ax.legend(fontsize=8, loc="upper left", bbox_to_anchor=(1.02, 1.0), borderaxespad=0.0)
    return _save(fig, out)


def plot_vs_interval(runs: list[Run], out: Path, metric: str = "mpjpe") -> list[Path]:
    """Error against the frame interval in ms, one line per method (uniform schedules only)."""
    mkey, mtitle = METRICS[metric]
    series: dict[str, list[tuple[float, float]]] = {}
    for r in runs:
        v = r.value(mkey)
        if r.get("window") is None and r.get("interval") is not None and v is not None:
            name = f"{r.label} {r.input_type} [{source_title(r.source)[5:]}]"
            _add_point(series, name, r.frame_ms * int(r.get("interval")), v, r)
    return _line_plot(series, "interval between captures (ms)", mtitle, f"{mtitle} vs interval", out)


def plot_vs_window(runs: list[Run], out: Path, metric: str = "mpjpe") -> list[Path]:
    """Error against the non-uniform window x (uniform interval-1 interleaving counts as x = number of views)."""
    mkey, mtitle = METRICS[metric]
    series: dict[str, list[tuple[float, float]]] = {}
    for r in runs:
        v = r.value(mkey)
        if v is not None and (r.get("window") is not None or
                              (r.input_type.lower() == "sparse" and r.get("interval") == 1)):
            name = f"{r.label} [{source_title(r.source)[5:]}]"
            _add_point(series, name, float(r.get("window") or r.n_views), v, r)
    return _line_plot(series, "non-uniform window x (frames)", mtitle, f"{mtitle} vs window", out)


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


def plot_validation_curves(curves: dict[str, list[tuple[float, float]]], out: Path) -> list[Path]:
    """The validation curves of several trainings in one figure, each as its change (%) from its first
    validation, so that curves tens of mm apart share one axis and a flat one reads as flat; the legend gives
    each curve's first and last value (mm). ``curves``: label -> [(step, validation MPJPE mm)]."""
    series = {}
    for name, pts in curves.items():
        pts = sorted(pts)
        first, last = pts[0][1], pts[-1][1]
        label = f"{name}: {first:.2f} -> {last:.2f} mm"
        series[label] = [(step, 100.0 * (v - first) / max(abs(first), 1e-9)) for step, v in pts]
    return _line_plot(series, "step", "validation MPJPE, change from the first validation (%)",
                      "validation curves", out)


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

    Per-action bars always; error vs interval when the runs hold two or more intervals; error vs window when a
    run has a non-uniform window; a training curve per run with a training log, and their validation curves in
    one figure when two or more have one; error over time of the first sequence of each run with
    ``predictions.h5``. ``progress``: a bar over the figures (seconds each).
    """
    from ..console import progress_bar

    runs = load_runs(run_dirs)
    out_dir = Path(out_dir)
    mkey = METRICS[metric][0]
    with progress_bar(progress, "runs", transient=True) as bar:
        task = bar.add_task("figures", total=len(runs) + 1)
        files = plot_per_action(runs, out_dir / f"per_action_{metric.replace('-', '_')}", metric)
        intervals = {r.get("interval") for r in runs if r.get("window") is None and r.value(mkey) is not None}
        if len(intervals - {None}) >= 2:
            files += plot_vs_interval(runs, out_dir / "vs_interval", metric)
        if any(r.get("window") is not None for r in runs):
            files += plot_vs_window(runs, out_dir / "vs_window", metric)
        bar.advance(task)
        # a run folder's own name, except a sweep's (all called `run`): what the run is
        names = [_figure_name(r) if r.path.name == "run" else r.name.replace(os.sep, "_") for r in runs]
        curves = {}
        for r, label, safe in zip(runs, _unique_run_labels(runs), names):
            if names.count(safe) > 1:  # two runs that the slug does not tell apart: add their cell folder
                safe += "_" + r.path.parent.name
            log = train_log_path(r)
            if log is not None:
                rows = read_train_log(log)  # read once for both figures
                files += _plot_training_rows(rows, log, out_dir / f"train_{safe}", f"training: {label}")
                if len(val := _validation(rows)) >= 2:
                    curves[label] = val
            if (r.path / "predictions.h5").is_file():
                files += plot_error_over_time(r.path, out_dir / f"error_over_time_{safe}")
            bar.advance(task)
        if len(curves) >= 2:
            files += plot_validation_curves(curves, out_dir / "validation_curves")
    return files
