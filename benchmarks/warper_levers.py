"""Two levers of a 4x faster training step, measured against today's step and rejected (they stay here, not in
the package, so the measurement can be repeated).

* ``grouped``: the 12 temporal modes' residual and offset convolutions as ONE convolution with ``groups=12``
  (weights concatenated at call time, the BatchNorms as one ``F.batch_norm`` over the concatenated channels),
  the sampling per mode as today.
* ``windowed``: the loss reads each joint's warped map only in its soft-argmax window (~80 of 64x64 px), so the
  warp is computed without autograd to find the hard argmax, then again with autograd at the window pixels alone
  (offsets upsampled there by ``grid_sample``, the 9 taps of every input joint there by ``grid_sample``, the
  (J, 9J) weights per output joint by an einsum): the same loss and gradients, no full-size backward.

All three compute the training loss's input (windowed soft-argmax of the 12 warped maps) of one batch of 4
random groups with the CPU model and backpropagate; they share one parameter set and run interleaved (median of
``--repeats`` each). Prints JSON: seconds per forward + backward, ratios to today's, and the largest difference
of their coordinates and gradients from today's.

    .venv/bin/python benchmarks/warper_levers.py [--threads 2] [--repeats 4] [--quick]
"""

from __future__ import annotations

import argparse
import json
import statistics
import time

import torch
import torch.nn as nn
import torch.nn.functional as F

from dwbench.data.heatmaps import disc_offsets, soft_argmax_windowed, window_softargmax
from dwbench.methods.densewarper.deform import tap_base
from dwbench.methods.densewarper.model import DenseWarperModel
from dwbench.methods.densewarper.warper import Warper


# -- lever 1: the modes' convolutions grouped ---------------------------------------------------------------
def _batch_norm(x: torch.Tensor, bns: list[nn.BatchNorm2d]) -> torch.Tensor:
    """G training-mode BatchNorms on their channel blocks of ``x`` in one call (running statistics copied back)."""
    mean, var = torch.cat([b.running_mean for b in bns]), torch.cat([b.running_var for b in bns])
    y = F.batch_norm(x, mean, var, torch.cat([b.weight for b in bns]), torch.cat([b.bias for b in bns]),
                     True, bns[0].momentum, bns[0].eps)
    with torch.no_grad():
        for b, m, v in zip(bns, mean.chunk(len(bns)), var.chunk(len(bns))):
            b.running_mean.copy_(m), b.running_var.copy_(v), b.num_batches_tracked.add_(1)
    return y


def _conv(x, convs, weights=None):
    w = torch.cat([c.weight for c in convs] if weights is None else weights)
    return F.conv2d(x, w, padding=convs[0].padding, dilation=convs[0].dilation, groups=len(convs))


def grouped_offsets(warpers: list[Warper], phi: torch.Tensor, H: int, W: int) -> list[list[torch.Tensor]]:
    """phi (B, G, J, H, W) -> offsets[g][i] (B, 18J, h, w), every layer of the G modes as one grouped conv."""
    B, G, J = phi.shape[:3]
    f = phi.reshape(B, G * J, H, W)
    for layer in range(len(warpers[0].features)):
        blocks = [w.features[layer] for w in warpers]
        y = F.relu(_batch_norm(_conv(f, [b.conv1 for b in blocks]), [b.bn1 for b in blocks]))
        y = _batch_norm(_conv(y, [b.conv2 for b in blocks]), [b.bn2 for b in blocks])
        skip = f if isinstance(blocks[0].skip, nn.Identity) else _batch_norm(
            _conv(f, [b.skip[0] for b in blocks]), [b.skip[1] for b in blocks])
        f = F.relu(y + skip)
    if warpers[0].offset_stride > 1:
        f = F.avg_pool2d(f, warpers[0].offset_stride, ceil_mode=True)
    per_branch = []
    for i in range(len(warpers[0].offset_convs)):
        o = _conv(f, [w.offset_convs[i] for w in warpers], [w.offset_weight(i, H, W) for w in warpers])
        per_branch.append(o.view(B, G, -1, *o.shape[-2:]).unbind(1))
    return [list(m) for m in zip(*per_branch)]


# -- lever 2: the backward at the soft-argmax windows only ----------------------------------------------------
def warp_windows(w: Warper, offsets, x, py, px) -> torch.Tensor:
    """``w.warp(offsets, x)[b, j]`` at pixels ``(py, px)[b, j]`` (B, J, K) only -> (B, J, K)."""
    B, J, H, W = x.shape
    K, D = py.shape[-1], len(offsets)
    P = J * K
    fy, fx = py.reshape(B, 1, P).to(x.dtype), px.reshape(B, 1, P).to(x.dtype)
    at = torch.stack([(2 * fx + 1) / W - 1, (2 * fy + 1) / H - 1], dim=-1)      # align_corners=False centres
    sx, sy = 2.0 / max(W - 1, 1), 2.0 / max(H - 1, 1)
    out = 0
    for d, o, wd in zip(w.dilations, offsets, w.deform_weight):
        o_at = F.grid_sample(o, at, mode="bilinear", padding_mode="border", align_corners=False).view(B, J, 9, 2, P)
        tap = tap_base(3, 3, 1, 1, d, d, x.device, x.dtype).view(9, 2)
        gx = (fx.view(B, 1, 1, P) + tap[:, 1].view(1, 1, 9, 1)) * sx - 1 + o_at[:, :, :, 0]
        gy = (fy.view(B, 1, 1, P) + tap[:, 0].view(1, 1, 9, 1)) * sy - 1 + o_at[:, :, :, 1]
        smp = F.grid_sample(x.reshape(B * J, 1, H, W), torch.stack([gx, gy], -1).view(B * J, 9 * P, 1, 2),
                            mode="bilinear", padding_mode="zeros", align_corners=True)
        out = out + torch.einsum("jik,bikjq->bjq", (wd / D).reshape(J, J, 9), smp.view(B, J, 9, J, K))
    return out


def coords(model: DenseWarperModel, h, fused, lever: str) -> torch.Tensor:
    """Windowed soft-argmax (B, 12, J, 2) of the 12 warped maps, the training loss's input."""
    V = model.n_views
    modes = [(v, n) for v in range(V) for n in range(V) if n != v]
    if lever == "today":
        off = ~torch.eye(V, dtype=torch.bool)
        return soft_argmax_windowed(model(h, fused)[:, off])[0]
    warpers = [model.warpers[model.mode_index(v, n)] for v, n in modes]
    phi = torch.stack([fused[:, v, n] - h[:, v] for v, n in modes], 1)
    x = torch.stack([fused[:, v, n] for v, n in modes], 1)
    H, W = h.shape[-2:]
    offs = grouped_offsets(warpers, phi, H, W)
    if lever == "grouped":
        maps = [w.warp(o, x[:, g]) for g, (w, o) in enumerate(zip(warpers, offs))]
        return soft_argmax_windowed(torch.stack(maps, 1))[0]
    out = []
    dy, dx = disc_offsets(W)
    for g, (w, o) in enumerate(zip(warpers, offs)):
        with torch.no_grad():
            full = w.warp([t.detach() for t in o], x[:, g])
        maxval, arg = full.flatten(-2).max(-1)
        py, px = (arg // W)[..., None] + dy, (arg % W)[..., None] + dx
        inside = (py >= 0) & (py < H) & (px >= 0) & (px < W)
        vals = warp_windows(w, o, x[:, g], py.clamp(0, H - 1), px.clamp(0, W - 1))
        out.append(window_softargmax(vals, inside, px, py, maxval))
    return torch.stack(out, 1)


def main() -> None:
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("--threads", type=int, default=2)
    ap.add_argument("--repeats", type=int, default=4)
    ap.add_argument("--quick", action="store_true", help="a small model and 1 repeat (CI smoke run)")
    args = ap.parse_args()
    torch.set_num_threads(args.threads)
    torch.manual_seed(0)
    size, J, ch = (24, 5, 4) if args.quick else (64, 17, 16)
    model = DenseWarperModel(n_joints=J, heatmap_size=size, channels=ch, blocks=2, offset_stride=4).train()
    with torch.no_grad():  # warps that move: the identity start would make sampling a copy
        for w in model.warpers:
            for conv in w.offset_convs:
                conv.weight.normal_(0, 0.01)
            w.deform_weight.add_(torch.randn_like(w.deform_weight) * 0.02)
    h, fused = torch.rand(4, 4, J, size, size), torch.rand(4, 4, 4, J, size, size)
    levers = ("today", "grouped", "windowed")
    times = {k: [] for k in levers}
    result = {}
    for rep in range(1 if args.quick else args.repeats):
        for lever in levers:
            model.zero_grad(set_to_none=True)
            t = time.perf_counter()
            c = coords(model, h, fused, lever)
            c.square().sum().backward()
            times[lever].append(time.perf_counter() - t)
            if rep == 0:
                result[lever] = (c.detach(), [p.grad.clone() for p in model.parameters()])
    med = {k: statistics.median(v) for k, v in times.items()}
    ref_c, ref_g = result["today"]
    print(json.dumps({
        "benchmark": "warper_levers", "threads": args.threads, "batch": 4, "heatmap": size, "joints": J,
        "fwd_bwd_s_median": med, "ratio_to_today": {k: med["today"] / med[k] for k in levers[1:]},
        "coords_max_abs_diff_px": {k: (result[k][0] - ref_c).abs().max().item() for k in levers[1:]},
        "grad_max_rel_diff": {k: max(((a - b).abs().max() / b.abs().max().clamp_min(1e-12)).item()
                                     for a, b in zip(result[k][1], ref_g)) for k in levers[1:]},
    }, indent=1))


if __name__ == "__main__":
    main()
