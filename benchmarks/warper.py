"""Warper speed: reference (per-branch, per-tap) vs fast, forward per warp and one training-step estimate.

"fast" is :class:`Warper` as it runs by default (its compiled kernel where it builds, ``kernel`` says which);
"fast_torch" is the same Warper through its PyTorch code (``use_kernel = False``), timed alongside.

Prints JSON. Both versions run interleaved in one process with the same parameters (min over repeats, so
background load on a shared machine hurts both alike); the ratio is the number to read.

    .venv/bin/python benchmarks/warper.py [--quick] [--threads 2]
"""

from __future__ import annotations

import argparse
import json

import torch

from dwbench.methods.densewarper.warper import Warper, WarperReference
from _timing import best_ms


def bench(channels: int, blocks: int, offset_stride: int, batch: int, joints: int, size: int, repeats: int,
          backward: bool) -> dict:
    torch.manual_seed(0)
    ref = WarperReference(joints, channels, blocks, offset_stride=offset_stride)
    with torch.no_grad():  # non-trivial offsets so sampling is not a copy
        for conv in ref.offset_convs:
            conv.weight.normal_(0, 0.02)
    fast = Warper(joints, channels, blocks, offset_stride=offset_stride)
    fast.load_state_dict(ref.state_dict())
    fast_torch = Warper(joints, channels, blocks, offset_stride=offset_stride)
    fast_torch.load_state_dict(ref.state_dict())
    fast_torch.use_kernel = False
    x = torch.rand(batch, joints, size, size)
    phi = torch.randn(batch, joints, size, size)
    ref.eval(), fast.eval(), fast_torch.eval()
    with torch.no_grad():
        diff = (ref(phi, x) - fast(phi, x)).abs().max().item()
    res = {"channels": channels, "blocks": blocks, "offset_stride": offset_stride,
           "params": sum(p.numel() for p in fast.parameters()), "max_abs_diff": diff}
    times = {"ref": float("inf"), "fast": float("inf"), "fast_torch": float("inf")}
    for _ in range(repeats):  # interleave so a load spike hits all three
        for name, m in (("ref", ref), ("fast", fast), ("fast_torch", fast_torch)):
            with torch.no_grad():
                times[name] = min(times[name], best_ms(lambda m=m: m(phi, x), 1))
    res["forward_ms_ref"], res["forward_ms_fast"] = times["ref"], times["fast"]
    res["forward_ms_fast_torch"] = times["fast_torch"]
    res["speedup_forward"] = times["ref"] / times["fast"]
    res["speedup_forward_kernel_vs_torch"] = times["fast_torch"] / times["fast"]
    if backward:
        fast.train()
        xs = x.clone().requires_grad_(False)

        def step():
            fast(phi, xs).square().mean().backward()

        res["fwd_bwd_ms_fast"] = best_ms(step, max(2, repeats // 2))
        # cpu-budget.md: a training step with batch 4 groups runs 48 warps (12 modes x batch 4).
        res["train_step_s_est"] = res["fwd_bwd_ms_fast"] / batch * 48 / 1000.0
    return res


def main() -> None:
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("--quick", action="store_true", help="one small configuration, few repeats (CI smoke run)")
    ap.add_argument("--threads", type=int, default=2)
    args = ap.parse_args()
    torch.set_num_threads(args.threads)
    if args.quick:
        configs, size, repeats = [(16, 2, 1), (16, 2, 4)], 32, 2
    else:
        configs, size, repeats = [(32, 4, 1), (64, 8, 1), (128, 20, 1), (32, 4, 4), (64, 8, 4)], 64, 5
    from dwbench.methods.densewarper import kernel

    out = {"threads": args.threads, "kernel": kernel.status(), "batch": 3, "joints": 17, "heatmap": size,
           "note": "forward_ms_* and fwd_bwd_ms_fast are per Warper call on a batch of 3 heatmap stacks; "
                   "train_step_s_est = 48 warps (batch 4 groups x 12 modes) forward+backward",
           "results": [bench(c, b, s, 3, 17, size, repeats, backward=True) for c, b, s in configs]}
    print(json.dumps(out, indent=1))


if __name__ == "__main__":
    main()
