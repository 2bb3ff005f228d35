"""Epipolar fusion speed: today's numpy/torch pass vs the compiled pass, one run, real S9 cameras.

Prints JSON measured in one run, per heatmap size (64 and 96 px; 17 joints, 4 views): today's vectorised pass
(``epipolar_max(..., compiled=False)``: every fan of the group in one batched numpy pass, the line maxima as torch
gathers), the compiled one (``epipolar_max``: the bins, line maxima and lookups in ``epipolar_fan.c``) and, for
reference, the per-pair implementation it all started from (``epipolar_max_per_pair``), timed alternately so that
they see the same machine; ms per group for one group and for a batch of groups in one call, the ratio today /
compiled (target: <= 2.5 ms per group at 64 px) and whether the outputs are identical (bit for bit). The load
average before and after the run is part of the JSON: the timings mean little without it on a shared machine.
For scale, at 64 px: the explicit per-pixel reference (timed once) and a vectorised gather of every pixel's exact
(unbinned) line, with its mean difference to the binned result.

    .venv/bin/python benchmarks/fusion.py [--quick] [--threads 2] [--repeats 15] [--batch 4]
"""

from __future__ import annotations

import argparse
import json
import os
import time

import numpy as np
import torch

from dwbench.geometry.camera import apply_affine, crop_affine, load_h36m_cameras, project
from dwbench.geometry.epipolar import fundamental_from_cameras
from dwbench.methods.densewarper import fusion_kernel
from dwbench.methods.densewarper.fusion import (clip_sample_indices, default_samples, epipolar_max,
                                                epipolar_max_per_pair, epipolar_max_reference, heatmap_cameras)
from _timing import best_ms

TARGET_MS = 2.5


def group(size: int, joints: int = 17, sigma: float = 2.0, seed: int = 0):
    """Gaussian heatmaps (4, J, size, size) of a random pose in tight crops of the S9 cameras."""
    rng = np.random.default_rng(seed)
    cams = load_h36m_cameras("S9")
    X = rng.uniform([-400, -400, 100], [400, 400, 1700], size=(joints, 3))
    yy, xx = np.mgrid[0:size, 0:size]
    hms, affs = [], []
    for c in cams:
        uv = project(c, X)
        A = crop_affine((uv.min(0) + uv.max(0)) / 2, (uv.max(0) - uv.min(0)).max() * 1.3, size)
        q = apply_affine(A, uv)
        hms.append(np.exp(-((xx - q[:, :1, None]) ** 2 + (yy - q[:, 1:, None]) ** 2) / (2 * sigma ** 2)))
        affs.append(A)
    return torch.tensor(np.array(hms), dtype=torch.float32), heatmap_cameras(cams, np.array(affs), (size, size))


def exact_lines(h: torch.Tensor, cams) -> torch.Tensor:
    """Every pixel's exact epipolar line sampled and gathered at once (vectorised, no binning)."""
    V, J, H, W = h.shape
    S = default_samples(H, W)
    rows, cols = np.mgrid[0:H, 0:W]
    x = np.stack([cols.ravel(), rows.ravel(), np.ones(H * W)], axis=1)
    E = h.unsqueeze(1).repeat(1, V, 1, 1, 1)
    for u in range(V):
        table = torch.cat([h[u].reshape(J, H * W), h.new_zeros(J, 1)], dim=1)
        for v in range(V):
            if u != v:
                idx = torch.from_numpy(clip_sample_indices(x @ fundamental_from_cameras(cams[v], cams[u]).T, H, W, S))
                E[v, u] = table.index_select(1, idx.reshape(-1)).view(J, H * W, S).amax(2).view(J, H, W)
    return E


def side_by_side(fns: dict, repeats: int) -> dict:
    """Best ms of each function, the functions called in turn ``repeats`` times (so a noisy machine slows
    them alike)."""
    best = {k: float("inf") for k in fns}
    for _ in range(repeats):
        for k, fn in fns.items():
            best[k] = min(best[k], best_ms(fn, 1))
    return best


def one_size(size: int, repeats: int, batch: int) -> dict:
    groups = [group(size, seed=s) for s in range(batch)]
    h, cams = groups[0]
    hb, camsb = torch.stack([g[0] for g in groups]), [g[1] for g in groups]
    E_today, E_new = epipolar_max(h, cams, compiled=False), epipolar_max(h, cams)
    B_today, B_new = epipolar_max(hb, camsb, compiled=False), epipolar_max(hb, camsb)
    identical = (torch.equal(E_today, E_new) and torch.equal(B_today, B_new)
                 and torch.equal(epipolar_max_per_pair(h, cams), E_new))
    ms = side_by_side({"today": lambda: epipolar_max(h, cams, compiled=False),
                       "new": lambda: epipolar_max(h, cams),
                       "today_batch": lambda: epipolar_max(hb, camsb, compiled=False),
                       "new_batch": lambda: epipolar_max(hb, camsb),
                       "per_pair": lambda: epipolar_max_per_pair(h, cams)}, repeats)
    return {"heatmap": size, "today_ms": ms["today"], "new_ms": ms["new"], "ratio": ms["today"] / ms["new"],
            "batch": batch, "today_batch_ms_per_group": ms["today_batch"] / batch,
            "new_batch_ms_per_group": ms["new_batch"] / batch, "ratio_batch": ms["today_batch"] / ms["new_batch"],
            "per_pair_ms": ms["per_pair"], "identical": bool(identical),
            "max_abs_diff": float((E_today - E_new).abs().max()), "groups_per_second": 1000.0 / ms["new"]}


def main() -> None:
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("--quick", action="store_true", help="24 and 32 px heatmaps, few repeats (CI smoke run)")
    ap.add_argument("--threads", type=int, default=2)
    ap.add_argument("--repeats", type=int, default=None, help="alternating rounds (default 15, quick 3)")
    ap.add_argument("--batch", type=int, default=4, help="groups per call in the batched timing")
    args = ap.parse_args()
    torch.set_num_threads(args.threads)
    repeats = args.repeats or (3 if args.quick else 15)
    sizes = (24, 32) if args.quick else (64, 96)
    res = {"benchmark": "fusion", "quick": args.quick, "threads": args.threads, "joints": 17, "views": 4,
           "repeats": repeats, "target_ms_at_64": TARGET_MS, "compiled": fusion_kernel.status(),
           "load_average_before": os.getloadavg(), "cpus": os.cpu_count()}
    res["sizes"] = {str(s): one_size(s, repeats, args.batch) for s in sizes}
    res["load_average_after"] = os.getloadavg()
    main_size = res["sizes"][str(sizes[0])]
    res["meets_target"] = bool(main_size["identical"] and (args.quick or main_size["new_ms"] <= TARGET_MS))
    # for scale, at the first size: the per-pixel reference and every pixel's exact (unbinned) line
    h, cams = group(sizes[0])
    E = epipolar_max(h, cams)
    t = time.perf_counter()
    E_ref = epipolar_max_reference(h, cams)
    ref_ms = (time.perf_counter() - t) * 1000.0
    exact_ms = best_ms(lambda: exact_lines(h, cams), 3)
    res["per_pixel_reference"] = {"heatmap": sizes[0], "ms": ref_ms, "speedup_of_new": ref_ms / main_size["new_ms"],
                                  "max_abs_diff": float((E - E_ref).abs().max())}
    res["exact_lines_vectorised"] = {"heatmap": sizes[0], "ms": exact_ms,
                                     "speedup_of_new": exact_ms / main_size["new_ms"],
                                     "mean_abs_diff": float((E - exact_lines(h, cams)).abs().mean())}
    print(json.dumps(res, indent=2))


if __name__ == "__main__":
    main()
