"""Cost of the learned baselines on CPU: AdaFuse's parts per 4-view frame, and the MCC interpolator.

Prints JSON. Everything runs in one process on the same inputs (min over repeats); the ratios are the numbers to
read. AdaFuse per frame: the epipolar warps of the 4 views (weight-independent, computed once per frame), the
ViewWeightNet forward at the CPU width and at the official width, a training step (forward + backward) at the CPU
width. MCC: forward for 1000 query frames.

    .venv/bin/python benchmarks/learned_baselines.py [--quick] [--threads 2] [--size 64]
"""

from __future__ import annotations

import argparse
import json

import numpy as np
import torch

from dwbench.data.heatmaps import crop_boxes, default_sigma, gt_modes, heatmap_affines, heatmap_params, render_heatmaps
from dwbench.geometry.camera import load_h36m_cameras, project
from dwbench.methods.adafuse_net import (CPU_WIDTHS, OFFICIAL_WIDTHS, ViewWeightNet, count_parameters, fuse_heatmaps,
                                         normalise_heatmaps, weightnet_macs)
from dwbench.methods.densewarper.fusion import epipolar_max, heatmap_cameras
from dwbench.methods.mcc_net import MCCNet
from _timing import best_ms


def main() -> None:
    parser = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    parser.add_argument("--quick", action="store_true", help="32 px heatmaps, one repeat (CI smoke run)")
    parser.add_argument("--threads", type=int, default=2)
    parser.add_argument("--size", type=int, default=64, help="heatmap size H = W px")
    args = parser.parse_args()
    torch.set_num_threads(args.threads)
    size = 32 if args.quick else args.size
    repeats = 1 if args.quick else 3

    cams = load_h36m_cameras("S9")
    pose = np.array([[0, 0, 950.0]]) + np.random.default_rng(0).normal(0, 300, size=(17, 3))
    kp = np.stack([project(c, pose) for c in cams])                               # (V, J, 2)
    centres, sides = crop_boxes(kp)
    affines = heatmap_affines(centres, sides, size)
    hm = torch.from_numpy(render_heatmaps(heatmap_params(gt_modes(kp), affines, default_sigma(size)), size))
    own, maxv = normalise_heatmaps(hm[None])
    hcams = heatmap_cameras(cams, affines, (size, size))
    cons = torch.rand(1, 4, 17, 3, 2)

    def warp():
        return epipolar_max(own[0], hcams)

    warped = warp()[None]
    res = {"threads": args.threads, "heatmap_size": size, "quick": args.quick}
    res["warp_ms_per_frame"] = best_ms(warp, repeats)
    for name, widths in (("cpu", CPU_WIDTHS), ("official", OFFICIAL_WIDTHS)):
        net = ViewWeightNet(widths).eval()
        with torch.no_grad():
            res[f"weightnet_{name}_ms_per_frame"] = best_ms(lambda net=net: net(hm[None], cons, maxv), repeats)
        res[f"weightnet_{name}_params"] = count_parameters(net)
        res[f"weightnet_{name}_gmac_per_frame"] = weightnet_macs(widths, size, 4, 17) / 1e9
    net = ViewWeightNet(CPU_WIDTHS).train()
    opt = torch.optim.Adam(net.parameters(), lr=1e-4)
    batch = 4
    hb, cb, mb, ob, wb = (t.expand(batch, *t.shape[1:]).contiguous() for t in (hm[None], cons, maxv, own, warped))

    def step():
        fused = fuse_heatmaps(ob, wb, net(hb, cb, mb))
        loss = fused.square().mean()
        opt.zero_grad()
        loss.backward()
        opt.step()

    res["train_step_cpu_ms_batch4"] = best_ms(step, repeats)
    mcc = MCCNet().eval()
    keys, s = torch.randn(1000, 4, 17, 3) * 300, torch.rand(1000)
    with torch.no_grad():
        res["mcc_ms_per_1000_queries"] = best_ms(lambda: mcc(keys, s), repeats)
    res["mcc_params"] = sum(p.numel() for p in mcc.parameters())
    cpu_ms = res["weightnet_cpu_ms_per_frame"]
    res["ratio_official_over_cpu_weightnet"] = res["weightnet_official_ms_per_frame"] / cpu_ms
    res["ratio_warp_over_cpu_weightnet"] = res["warp_ms_per_frame"] / cpu_ms
    print(json.dumps(res, indent=2))


if __name__ == "__main__":
    main()
