"""DenseWarper training step: today's implementation against the slower reference step, side by side.

Reference = the step as it was: :class:`WarperStrided` Warpers one after another, every batch's heatmaps read
and fused anew. New = the default: :class:`Warper` with its compiled kernel (``kernel`` in the JSON says whether
it built; the fused warp forward, the backward only where the loss has a gradient), the 12 Warpers side by side
on the cores (``concurrent.py``), training items cached in memory after their first use (``cache_mb``). Both
start from the same weights (offsets and deformable weights perturbed so the warps are not the identity) and
take the same batches, interleaved step by step so that a load spike on a shared machine hits both. Prints
JSON: median step seconds of the reference, of the new step in its first epoch (the cache filling) and in later
epochs (cached), their ratios, the largest inference difference of the two models, the largest norm-relative
difference of their gradients on the first batch, and of their parameters after the steps (same results, to
float rounding).

    .venv/bin/python benchmarks/train_step.py [--quick] [--threads 2] [--store S --source SRC] [--interval K]
        [--compile]
"""

from __future__ import annotations

import argparse
import json
import statistics
import tempfile
import time
from pathlib import Path

import numpy as np
import torch


def main() -> None:
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("--quick", action="store_true", help="a tiny store and 2 steps per epoch (CI smoke run)")
    ap.add_argument("--threads", type=int, default=2)
    ap.add_argument("--store", help="a store with heatmaps and a train split (default: the embedded sample)")
    ap.add_argument("--source", default="synthetic:sb-like")
    ap.add_argument("--interval", type=int, default=1)
    ap.add_argument("--steps", type=int, default=6, help="steps per epoch measured (2 epochs)")
    ap.add_argument("--fusion", default="paper", choices=["paper", "official"])
    ap.add_argument("--compile", action="store_true",
                    help="new = today's Warpers through torch.compile (inductor; compiling is in the first epoch)")
    ap.add_argument("--profile", action="store_true",
                    help="also profile 2 cached steps of the new model: share of self CPU time per operator")
    args = ap.parse_args()
    torch.set_num_threads(args.threads)
    steps = 2 if args.quick else args.steps

    from dwbench.data.prepare import prepare_sample
    from dwbench.methods.densewarper import kernel
    from dwbench.methods.densewarper.method import DenseWarperTask
    from dwbench.methods.densewarper.model import DenseWarperModel

    with tempfile.TemporaryDirectory() as tmp:
        store = args.store or prepare_sample(Path(tmp) / "s.h5", sources=[args.source],
                                             max_frames=60 if args.quick else 400, quiet=True)
        opts = dict(source=args.source, interval=args.interval, fusion=args.fusion, group_stride=1)
        ref_task = DenseWarperTask(store, cache_mb=0, **opts)
        new_task = DenseWarperTask(store, **opts)
        torch.manual_seed(0)
        new = new_task.build_model()
        with torch.no_grad():  # warps that move: the identity start would make sampling a copy
            for w in new.warpers:
                for conv in w.offset_convs:
                    conv.weight.normal_(0, 0.01)
                w.deform_weight.add_(torch.randn_like(w.deform_weight) * 0.02)
        ref = DenseWarperModel(**{**new_task.arch, "warper_impl": "strided"})
        ref.run_concurrently = False  # the step as it was: the Warpers one after another
        ref.load_state_dict(new.state_dict())
        bs = 4
        n = min(new_task.n_items() // bs, steps)
        if n < 1:
            raise SystemExit("the store has fewer than 4 training groups")
        with torch.no_grad():
            b = new_task.batch(np.arange(bs))
            ref.eval(), new.eval()
            infer_diff = (ref(b[0], b[1]) - new(b[0], b[1])).abs().max().item()
        # the gradients of one training step, before any step: the same to float rounding (norm-relative, per tensor)
        grads = []
        for task, model in ((ref_task, ref), (new_task, new)):
            model.train()
            model.zero_grad(set_to_none=True)
            task.loss(model, task.batch(np.arange(bs))).backward()
            grads.append([p.grad.clone() for p in model.parameters()])
            model.zero_grad(set_to_none=True)
        grad_diff = max(((a - b).norm() / a.norm().clamp_min(1e-20)).item() for a, b in zip(*grads))
        if args.compile:  # the same modules (parameters shared), each Warper's forward compiled
            for i, w in enumerate(new.warpers):
                new.warpers[i] = torch.compile(w)
        opt = {"ref": torch.optim.Adam(ref.parameters(), 1e-3), "new": torch.optim.Adam(new.parameters(), 1e-3)}
        times: dict[str, list[float]] = {"ref": [], "new_first_epoch": [], "new_cached": []}
        losses = {"ref": [], "new": []}
        for epoch in range(2):
            for i in range(n):
                idx = np.arange(i * bs, (i + 1) * bs)
                for name, task, model in (("ref", ref_task, ref), ("new", new_task, new)):
                    model.train()
                    t = time.perf_counter()
                    loss = task.loss(model, task.batch(idx))
                    opt[name].zero_grad(set_to_none=True)
                    loss.backward()
                    opt[name].step()
                    dt = time.perf_counter() - t
                    losses[name].append(loss.item())
                    key = name if name == "ref" else ("new_first_epoch" if epoch == 0 else "new_cached")
                    times[key].append(dt)
        param_diff = max((p - q).abs().max().item() for p, q in zip(ref.parameters(), new.parameters()))
        # after the comparison: the profiled steps move the new model on
        profile = _profile(new_task, new, opt["new"], bs) if args.profile else None
        med = {k: statistics.median(v) for k, v in times.items()}
        print(json.dumps({
            "benchmark": "train_step", "threads": args.threads, "batch": bs, "interval": args.interval,
            "fusion": args.fusion, "compiled": args.compile, "kernel": kernel.status(),
            "arch": {k: new_task.arch[k] for k in ("channels", "blocks", "offset_stride")},
            "steps_per_epoch": n, "step_s_median": med,
            "ratio_first_epoch": med["ref"] / med["new_first_epoch"], "ratio_cached": med["ref"] / med["new_cached"],
            "inference_max_abs_diff": infer_diff, "grad_max_rel_diff": grad_diff,
            "params_max_abs_diff_after_steps": param_diff,
            "loss_max_abs_diff": max(abs(a - b) for a, b in zip(losses["ref"], losses["new"])),
            "profile_self_cpu_share": profile,
            "note": "ref = WarperStrided one after another + batches recomputed; new = Warper (kernel) side by side "
                    "on the cores + items cached after first use; medians over interleaved steps; parameters differ "
                    "after Adam steps by up to a few lr where a gradient is ~0 and its float rounding differs",
        }, indent=1))


def _profile(task, model, optimizer, bs: int) -> dict[str, float]:
    """Share of self CPU time per operator over 2 training steps (items already cached), largest first."""
    from torch.profiler import ProfilerActivity, profile

    with profile(activities=[ProfilerActivity.CPU]) as prof:
        for i in range(2):
            loss = task.loss(model, task.batch(np.arange(i * bs, (i + 1) * bs)))
            optimizer.zero_grad(set_to_none=True)
            loss.backward()
            optimizer.step()
    rows = [(e.key, e.self_cpu_time_total) for e in prof.key_averages()]
    total = sum(t for _, t in rows)
    return {k: round(t / total, 3) for k, t in sorted(rows, key=lambda r: -r[1])[:12]}


if __name__ == "__main__":
    main()
