"""``dwbench inspect STORE``: what a store holds, and how far each 2D source is from the ground truth."""

from __future__ import annotations

import os
from pathlib import Path
from typing import TYPE_CHECKING

import numpy as np

from ..geometry.camera import project
from .store import open_store

if TYPE_CHECKING:
    from rich.console import JustifyMethod, RenderableType


def inspect_store(path: str | os.PathLike) -> dict:
    """Summary of a store.

    Returns:
        dict with ``path``, ``dataset``, ``fps``, ``n_views``, ``size_bytes``, ``subjects`` (name -> split),
        ``actions`` (sorted), ``n_sequences``, ``n_frames`` (total), ``sources``: name -> ``{"mean_error_px",
        "heatmap_mode", "heatmap_size", "reference"}`` where the error is the mean 2D distance (px, original
        images, every view and frame where the source saw the joint: confidence > 0) to the ``gt`` source, or to
        the projection of ``gt3d`` when there is none;
        ``cameras`` (the camera names in view order) and ``sequences``: one ``{"name", "subject", "action",
        "split", "n_frames"}`` per sequence, what a file of one's own heatmaps or detections must match.
    """
    p = Path(path)
    with open_store(p) as store:
        subjects: dict[str, str] = {}
        actions: set[str] = set()
        n_frames = 0
        err_sum: dict[str, float] = {}
        err_n: dict[str, int] = {}
        modes: dict[str, tuple[str, int | None]] = {}
        sequences: list[dict] = []
        cameras: list[str] = []
        for name in store.sequence_names():
            seq = store.sequence(name)
            sequences.append({"name": name, "subject": seq.subject, "action": seq.action, "split": seq.split,
                              "n_frames": int(seq.n_frames)})
            cameras = cameras or [c.name for c in seq.cameras]
            subjects[seq.subject] = seq.split
            actions.add(seq.action)
            n_frames += seq.n_frames
            if "gt" in seq.sources:
                ref = seq.keypoints("gt")[0]
            else:
                ref = np.stack([project(cam, seq.gt3d) for cam in seq.cameras])
            for src in seq.sources:
                kp, conf = seq.keypoints(src)
                # a joint not seen has no 2D error, nor has a recording without ground truth
                seen = (conf > 0) & np.all(np.isfinite(ref), axis=-1)
                d = np.where(seen, np.linalg.norm(kp.astype(np.float64) - ref, axis=-1), 0.0)
                err_sum[src] = err_sum.get(src, 0.0) + float(d.sum())
                err_n[src] = err_n.get(src, 0) + int(seen.sum())
                mode = seq.heatmap_mode(src)
                modes[src] = (mode, seq.heatmap_size(src) if mode != "none" else None)
        reference = "gt source" if "gt" in err_sum else "projected gt3d"
        return {
            "path": str(p), "dataset": store.dataset, "fps": store.fps, "n_views": store.n_views,
            "size_bytes": p.stat().st_size, "subjects": dict(sorted(subjects.items())),
            "actions": sorted(actions), "n_sequences": len(store.sequence_names()), "n_frames": n_frames,
            "sources": {s: {"mean_error_px": err_sum[s] / err_n[s] if err_n[s] else None, "heatmap_mode": modes[s][0],
                            "heatmap_size": modes[s][1], "reference": reference} for s in sorted(err_sum)},
            "cameras": cameras, "sequences": sequences,
        }


def _human_bytes(n: float) -> str:
    for unit in ("B", "KiB", "MiB", "GiB"):
        if n < 1024 or unit == "GiB":
            return f"{n:.0f} {unit}" if unit == "B" else f"{n:.1f} {unit}"
        n /= 1024
    return f"{n} B"


def inspect_table(info: dict, sequences: bool = False):
    """A rich renderable of :func:`inspect_store`'s summary (with ``sequences``, a row per sequence too)."""
    from rich.console import Group
    from rich.table import Table

    head = Table(show_header=False, box=None, title=f"[bold]{info['path']}[/]", title_justify="left")
    head.add_row("dataset", f"{info['dataset']} ({info['fps']:g} Hz, {info['n_views']} views)")
    head.add_row("cameras", ", ".join(f"view {i}: {c or '-'}" for i, c in enumerate(info["cameras"])))
    head.add_row("subjects", ", ".join(f"{s} ({split})" for s, split in info["subjects"].items()))
    head.add_row("actions", f"{len(info['actions'])}: " + ", ".join(info["actions"]))
    head.add_row("sequences", f"{info['n_sequences']} ({info['n_frames']:,} frames, "
                              f"{info['n_frames'] * info['n_views']:,} frame-views)")
    head.add_row("size on disk", _human_bytes(info["size_bytes"]))
    src = Table(title="2D sources", title_justify="left")
    src.add_column("source")
    src.add_column("mean 2D error (px)", justify="right")
    src.add_column("heatmaps")
    for name, s in info["sources"].items():
        hm = s["heatmap_mode"] if s["heatmap_mode"] == "none" else f"{s['heatmap_mode']} {s['heatmap_size']} px"
        src.add_row(name, "–" if s["mean_error_px"] is None else f"{s['mean_error_px']:.2f}", hm)
    first: dict = next(iter(info["sources"].values()), {})
    ref = first.get("reference", "gt source")
    parts: list[RenderableType] = [head, src, f"[dim]errors against the {ref}, over all views and frames[/]"]
    if sequences:
        seqs = Table(title="sequences", title_justify="left")
        just: JustifyMethod
        for col, just in (("name", "left"), ("subject", "left"), ("action", "left"), ("split", "left"),
                          ("frames", "right")):
            seqs.add_column(col, justify=just)
        for q in info["sequences"]:
            seqs.add_row(q["name"], q["subject"], q["action"], q["split"], str(q["n_frames"]))
        parts.append(seqs)
    return Group(*parts)
