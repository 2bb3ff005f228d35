"""Does a trained DenseWarper fit its training data, and does the fit transfer?.

Evaluates the training task's own loss (the 2D loss on the soft-argmax of every warped view-frame heatmap), with
no gradient, for a trained checkpoint and for its untrained start (the Warpers are the identity: fusion only), on
three sets of block groups: training groups it saw (every ``group_stride``-th), groups of the training subjects it
never saw (the same stride, offset by half of it) and test-split groups (S9), plus the seen groups with BatchNorm
in train mode (a batch-statistics mismatch would show there). Prints JSON.

    .venv/bin/python benchmarks/warper_fit.py --store runs/motion.h5 --checkpoint runs/dw_k6_paper --interval 6
    .venv/bin/python benchmarks/warper_fit.py --quick      # CI smoke run: the embedded sample, an untrained model
"""

from __future__ import annotations

import json
import tempfile
from pathlib import Path

import click
import numpy as np
import torch

from dwbench.methods.densewarper.groups import schedule_groups
from dwbench.methods.densewarper.method import DenseWarperTask, load_densewarper


def mean_loss(task: DenseWarperTask, model, items: list, batch: int = 4, train_bn: bool = False) -> float:
    """The task's loss averaged over ``items`` ((sequence, group) pairs), without gradient."""
    saved = task.items
    task.items = items
    try:
        model.train(train_bn)
        with torch.no_grad():
            losses = [float(task.loss(model, task.batch(np.arange(i, min(i + batch, len(items))))))
                      for i in range(0, len(items), batch)]
    finally:
        task.items = saved
        model.eval()
    return float(np.mean(losses))


def group_set(task: DenseWarperTask, split: str, offset: int, n: int, seed: int) -> list:
    """``n`` random groups of ``split``, every ``group_stride``-th from ``offset`` in each sequence."""
    items = [(name, g) for name in task.store.sequence_names(split=split)
             for g in schedule_groups(task._schedule_for(task.sequence(name)), "block")[offset::task.group_stride]]
    pick = np.random.default_rng(seed).choice(len(items), min(n, len(items)), replace=False)
    return [items[i] for i in sorted(pick)]


@click.command()
@click.option("--store", type=click.Path(exists=True, dir_okay=False), default=None)
@click.option("--checkpoint", type=click.Path(exists=True), default=None, help="Training folder or model.pt.")
@click.option("--source", default="synthetic:sb-like", show_default=True)
@click.option("--interval", type=int, default=6, show_default=True)
@click.option("--items", type=int, default=64, show_default=True, help="Groups per set.")
@click.option("--quick", is_flag=True, help="CI smoke run: the embedded sample, an untrained model, 4 groups.")
def main(store, checkpoint, source, interval, items, quick):
    torch.set_num_threads(max(1, torch.get_num_threads()))
    tmp = None
    if quick or store is None:
        from dwbench.data.prepare import prepare_sample

        tmp = tempfile.TemporaryDirectory()
        store = prepare_sample(Path(tmp.name) / "s.h5", sources=["gt"], max_frames=100, quiet=True)
        source, items, checkpoint = "gt", 4, None
        opts_quick = {"group_stride": 2}
    else:
        opts_quick = {}
    trained, config = (load_densewarper(checkpoint) if checkpoint else (None, None))
    opts = {"fusion": config["arch"]["fusion"], "lam": config["arch"]["lam"],
            "group_stride": config.get("group_stride", 20), "loss": config.get("loss", "robust"),
            "warp_input": config["arch"].get("warp_input", "own"), "channels": config["arch"]["channels"],
            "blocks": config["arch"]["blocks"], "offset_stride": config["arch"]["offset_stride"]} if config else {}
    task = DenseWarperTask(store, source=source, interval=interval, cache_mb=0, **{**opts, **opts_quick})
    start = task.build_model().eval()
    stride = task.group_stride
    sets = {"seen_train_groups": group_set(task, "train", 0, items, 0),
            "unseen_train_subject_groups": group_set(task, "train", stride // 2, items, 0),
            "test_groups": group_set(task, "test", stride // 4, items, 0)}
    out = {"store": str(store), "checkpoint": str(checkpoint) if checkpoint else None, "interval": interval,
           "source": source, "loss": task.loss_name, "items_per_set": items, "quick": quick, "sets": {}}
    for name, its in sets.items():
        row = {"untrained": mean_loss(task, start, its)}
        if trained is not None:
            row["trained"] = mean_loss(task, trained, its)
            row["trained_over_untrained"] = row["trained"] / row["untrained"]
        out["sets"][name] = row
    if trained is not None:
        out["sets"]["seen_train_groups"]["trained_train_mode_bn"] = mean_loss(task, trained, sets["seen_train_groups"],
                                                                              train_bn=True)
    print(json.dumps(out, indent=2))
    if tmp is not None:
        tmp.cleanup()


if __name__ == "__main__":
    main()
