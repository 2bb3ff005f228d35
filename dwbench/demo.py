"""``dwbench demo``: the whole benchmark, small, on the embedded sample.

prepare the sample store (real Human3.6M motion of S1 = train, S9 = test, seen by the four real cameras; GT 2D
and the synthetic ``sb-like`` detector) -> train the learned methods briefly -> run every method -> report
(per-action, interval and ablation tables in the terminal; LaTeX, Markdown, CSV and figures in the folder).

Everything is computed here and now: the numbers are what this run measured, with briefly trained models
(minutes, not the paper's 50 epochs), so they show how the methods compare on this small sample, not what a full
training reaches.
"""

from __future__ import annotations

import json
import time
from dataclasses import dataclass, field
from pathlib import Path

from .errors import DwbenchError

SB = "synthetic:sb-like"


@dataclass
class DemoRun:
    """One ``dwbench run`` of the demo."""

    name: str
    method: str
    input: str
    interval: int = 1
    source: str = SB
    window: int | None = None
    options: dict = field(default_factory=dict)
    train: str | None = None          # name of the training the run needs (its checkpoint)
    eval_stride: int = 1


@dataclass
class DemoTraining:
    name: str
    method: str
    options: dict
    max_steps: int
    batch_size: int | None = None


TRAININGS = [
    DemoTraining("mcc1", "interp-mcc", {"source": SB, "input": "sync", "interval": 1}, max_steps=100),
    DemoTraining("adafuse", "adafuse", {"source": SB, "input": "full"}, max_steps=10),
    DemoTraining("adafuse_sparse1", "adafuse", {"source": SB, "input": "sparse", "interval": 1}, max_steps=10),
    DemoTraining("densewarper1", "densewarper", {"source": SB, "input": "sparse", "interval": 1,
                                                 "group_stride": 2, "val_stride": 16, "max_val_sequences": 2},
                 max_steps=12, batch_size=2),
]

RUNS = [
    DemoRun("gt_full", "triangulate", "full", source="gt"),
    DemoRun("gt_sparse1", "triangulate", "sparse", 1, source="gt"),
    DemoRun("gt_sparse6", "triangulate", "sparse", 6, source="gt"),
    DemoRun("full", "triangulate", "full"),
    DemoRun("sparse1", "triangulate", "sparse", 1),
    DemoRun("sparse6", "triangulate", "sparse", 6),
    DemoRun("sparse12", "triangulate", "sparse", 12),
    DemoRun("linear1", "interp-linear", "sync", 1),
    DemoRun("slerp1", "interp-slerp", "sync", 1),
    DemoRun("slerp6", "interp-slerp", "sync", 6),
    DemoRun("mcc1", "interp-mcc", "sync", 1, train="mcc1"),
    DemoRun("adafuse_full", "adafuse", "full", train="adafuse", eval_stride=16),
    DemoRun("adafuse_sparse", "adafuse", "sparse", 1, train="adafuse_sparse1", eval_stride=16),
    DemoRun("dw_none", "densewarper", "sparse", 1, options={"ablation": "none"}, eval_stride=16),
    DemoRun("dw_fusion", "densewarper", "sparse", 1, options={"ablation": "fusion"}, eval_stride=16),
    DemoRun("dw_full", "densewarper", "sparse", 1, options={"ablation": "full"}, train="densewarper1",
            eval_stride=16),
    # the Full references of the same pipeline: four times the images, same decoder and DLT
    DemoRun("dw_ref_none", "densewarper", "full", options={"ablation": "none"}, eval_stride=16),
    DemoRun("dw_ref_fusion", "densewarper", "full", options={"ablation": "fusion"}, eval_stride=16),
]


def run_demo(out: str | Path = "demo_out", *, max_frames: int | None = 200, quiet: bool = False,
             echo=print) -> dict:
    """Run the demo into ``out``; returns ``{"store", "runs": {name: metrics}, "tables": [...], "plots": [...]}``.

    Finished steps are kept: rerunning continues (a run folder with metrics.json is not redone, a training
    resumes from its checkpoint).
    """
    from .data.prepare import prepare_sample
    from .methods import available, train_method
    from .report import build_table, render, write_plots
    from .runner import run

    out = Path(out)
    try:
        out.mkdir(parents=True, exist_ok=True)
    except OSError as e:
        raise DwbenchError(f"cannot create the demo folder: {e.strerror}", out) from None
    t0 = time.time()
    store = out / "sample.h5"
    if not store.exists():
        echo("[1/4] preparing the embedded sample (S1 train, S9 test; GT and synthetic sb-like 2D) ...")
        prepare_sample(store, sources=["gt", SB], max_frames=max_frames, quiet=quiet)
    have = set(available())
    checkpoints = {}
    for tr in TRAININGS:
        if tr.method not in have:
            continue
        folder = out / "train" / tr.name
        if not (folder / "model.pt").exists():
            echo(f"[2/4] training {tr.method} briefly ({tr.max_steps} steps) ...")
            train_method(tr.method, store, folder, quiet=quiet, max_steps=tr.max_steps, batch_size=tr.batch_size,
                         options=dict(tr.options))
        checkpoints[tr.name] = folder / "model.pt"
    results, run_dirs = {}, []
    (out / "runs").mkdir(exist_ok=True)
    for r in RUNS:
        if r.method not in have or (r.train and r.train not in checkpoints):
            continue
        folder = out / "runs" / r.name
        if not (folder / "metrics.json").exists():
            echo(f"[3/4] {r.method} --input {r.input} --interval {r.interval} {r.options or ''}"
                 f" ({'GT' if r.source == 'gt' else 'sb-like'} 2D) ...")
            opts = dict(r.options)
            if r.train:
                opts["checkpoint"] = str(checkpoints[r.train])
            run(store, r.method, input=r.input, interval=r.interval, window=r.window, source=r.source,
                split="test", out=folder, eval_stride=r.eval_stride, options=opts, progress=not quiet)
        results[r.name] = json.loads((folder / "metrics.json").read_text())
        run_dirs.append(folder)
    echo("[4/4] report ...")
    tables = []
    # per-action rows at interval 1 only (the paper's per-action tables); the interval table shows the rest
    for kind, names in (("per-action", [n for n in results if results[n]["interval"] == 1]),
                        ("interval", [n for n in results if results[n]["source"] == SB]),
                        ("ablation", [n for n in results if n.startswith("dw_")])):
        dirs = [out / "runs" / n for n in names]
        if not dirs:
            continue
        try:
            table = build_table(dirs, kind=kind, metric="mpjpe", paper=True)
        except DwbenchError as e:
            echo(f"  {kind} table: {e}")
            continue
        for fmt, ext in (("latex", "tex"), ("markdown", "md"), ("csv", "csv")):
            path = out / f"table_{kind}.{ext}"
            path.write_text(render(table, fmt, standalone=fmt == "latex"))
            tables.append(path)
        echo(f"\n## {kind} (MPJPE mm, root-relative)\n")
        echo(render(table, "markdown"))
    plots = write_plots(run_dirs, out / "figures")
    summary = {"store": str(store), "seconds": round(time.time() - t0, 1),
               "runs": {n: {"method": m["method"], "input": m["input"], "interval": m["interval"],
                            "source": m["source"], "ablation": m.get("ablation"),
                            "mpjpe_mm": m["mpjpe_mm"]["avg"]} for n, m in results.items()},
               "tables": [str(p) for p in tables], "plots": [str(p) for p in plots]}
    (out / "demo_summary.json").write_text(json.dumps(summary, indent=2))
    echo(f"\nwrote {len(tables)} tables and {len(plots)} figures to {out} in {summary['seconds']} s")
    return summary
