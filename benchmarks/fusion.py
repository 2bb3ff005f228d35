"""Epipolar fusion speed: per-pixel reference vs the binned-fan fast version, one group, real S9 cameras.

Prints JSON measured in one run: reference and fast times, the speed-up (target >= 10x at 17 joints, 64x64,
4 views) and their max abs difference; and, for scale, a vectorised gather of every pixel's exact (unbinned)
line, with its time and mean difference to the binned result.

    .venv/bin/python benchmarks/fusion.py [--quick] [--threads 2]
"""

from __future__ import annotations

import argparse
import json
import time

import numpy as np
import torch

from dwbench.geometry.camera import apply_affine, crop_affine, load_h36m_cameras, project
from dwbench.geometry.epipolar import fundamental_from_cameras
from dwbench.methods.densewarper.fusion import (clip_sample_indices, default_samples, epipolar_max,
                                                epipolar_max_reference, heatmap_cameras)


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


def main() -> None:
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("--quick", action="store_true", help="24x24 heatmaps (CI smoke run)")
    ap.add_argument("--threads", type=int, default=2)
    args = ap.parse_args()
    torch.set_num_threads(args.threads)
    size = 24 if args.quick else 64
    h, cams = group(size)
    t = time.perf_counter()
    E_ref = epipolar_max_reference(h, cams)
    t_ref = time.perf_counter() - t
    t_fast = t_exact = float("inf")
    for _ in range(3 if args.quick else 5):
        t = time.perf_counter()
        E = epipolar_max(h, cams)
        t_fast = min(t_fast, time.perf_counter() - t)
        t = time.perf_counter()
        E_exact = exact_lines(h, cams)
        t_exact = min(t_exact, time.perf_counter() - t)
    print(json.dumps({
        "benchmark": "fusion", "heatmap": size, "joints": int(h.shape[1]), "views": int(h.shape[0]),
        "threads": args.threads, "reference_s": t_ref, "fast_s": t_fast, "speedup": t_ref / t_fast,
        "max_abs_diff": float((E - E_ref).abs().max()),
        "exact_lines_vectorised_s": t_exact, "speedup_vs_exact_lines": t_exact / t_fast,
        "mean_abs_diff_vs_exact_lines": float((E - E_exact).abs().mean()),
        "groups_per_second": 1.0 / t_fast}, indent=2))


if __name__ == "__main__":
    main()
