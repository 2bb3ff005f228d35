"""Does the DenseWarper reproduction learn what there is to learn? Three probes with a planted, known signal.

* ``mode-shift``: own-frame targets (the official code's supervision) of GT heatmaps displaced by ``--shift-px``
  in a direction unique to each of the 12 temporal modes; every mode must learn its displacement on held-out
  groups (ratio of learned to planted 0.9-1.1, residual < 0.3 px).
* ``overfit``: ``--groups`` training groups of ``synthetic:sb-like`` at interval 6 (target-frame loss): the
  training loss must fall below half its start, for the CPU model and for a wider one (32 channels, 4 blocks,
  offset stride 2); the difference says whether capacity binds.
* ``bias``: every ``synthetic:sb-like`` heatmap read through a fixed ``--bias-px`` shift per (view, joint) (a
  stand-in for a backbone's systematic error); MPJPE and 2D error of none / fusion / trained on held-out
  groups of the training subject, with and without the bias.

Each trains with the one training loop (``dwbench.train.train``: Adam, batch 4, the CPU model unless said) on
the embedded sample's training subject S1 and scores groups it did not train on (between its training groups).
Prints JSON. Minutes on 2 cores:

    .venv/bin/python benchmarks/learnability.py                      # all three, the README's numbers
    .venv/bin/python benchmarks/learnability.py --probe bias --steps 300
    .venv/bin/python benchmarks/learnability.py --quick              # CI smoke run: a few steps each
"""

from __future__ import annotations

import json
import tempfile
import time
from pathlib import Path

import click
import torch

from dwbench.data.prepare import prepare_sample
from dwbench.methods.densewarper.probes import SB, probe_bias, probe_mode_shift, probe_overfit


@click.command()
@click.option("--probe", "probes", multiple=True, type=click.Choice(["mode-shift", "overfit", "bias"]),
              help="which probes (default: all three)")
@click.option("--steps", type=int, default=None, help="training steps of each probe (default: its own)")
@click.option("--shift-px", type=float, default=2.5, show_default=True, help="mode-shift displacement")
@click.option("--bias-px", type=float, default=0.5, show_default=True, help="heatmap bias per (view, joint)")
@click.option("--groups", type=int, default=8, show_default=True, help="overfit: training groups")
@click.option("--eval-groups", type=int, default=48, show_default=True, help="held-out groups scored")
@click.option("--threads", type=int, default=None, help="torch threads (default: torch's)")
@click.option("--quick", is_flag=True, help="CI smoke run: 100 frames per clip, 3 steps each")
def main(probes, steps, shift_px, bias_px, groups, eval_groups, threads, quick):
    if threads:
        torch.set_num_threads(threads)
    probes = probes or ("mode-shift", "overfit", "bias")
    defaults = {"mode-shift": 200, "overfit": 50, "bias": 300}
    with tempfile.TemporaryDirectory() as tmp:
        work = Path(tmp)
        store = prepare_sample(work / "sample.h5", sources=["gt", SB], max_frames=100 if quick else None,
                               quiet=True, jobs=0)
        out = {"quick": quick, "threads": torch.get_num_threads(), "probes": {}}
        for p in probes:
            n = 3 if quick else (steps or defaults[p])
            t0 = time.perf_counter()
            if p == "mode-shift":
                r = probe_mode_shift(store, work, n, shift_px, 8 if quick else eval_groups, 1e-3)
            elif p == "overfit":
                r = probe_overfit(store, work, n, groups, 1e-3)
            else:
                r = probe_bias(store, work, n, bias_px, 8 if quick else eval_groups, 1e-3)
            r["seconds"] = round(time.perf_counter() - t0, 1)
            out["probes"][p] = r
    print(json.dumps(out, indent=2))


if __name__ == "__main__":
    main()
