"""Triangulation speed and accuracy: batched DLT (eigh of A^T A) vs SVD solvers and a cv2 per-point loop.

Prints JSON. All variants run in one process on the same points (min over repeats); ratios are the numbers
to read. Accuracy is the max error on noise-free projections through the 4 Human3.6M S9 cameras.

    .venv/bin/python benchmarks/triangulation.py [--quick] [--threads 2]
"""

from __future__ import annotations

import argparse
import json

import cv2
import numpy as np
import torch

from dwbench.geometry.camera import load_h36m_cameras, project
from dwbench.geometry.triangulation import _dlt_normal_matrix, triangulate_cameras, triangulate_dlt
from _timing import best_ms


def _svd_of_A(P: torch.Tensor, uv: torch.Tensor) -> torch.Tensor:
    """The textbook route: stack A (*, 2V, 4) and take its SVD (no normal matrix, no scaling)."""
    A = torch.cat([uv[..., 0:1] * P[..., 2, :] - P[..., 0, :], uv[..., 1:2] * P[..., 2, :] - P[..., 1, :]], -2)
    X = torch.linalg.svd(A, full_matrices=False)[2][..., 3, :]
    return X[..., :3] / X[..., 3:]


def _raw_eigh(P: torch.Tensor, uv: torch.Tensor) -> torch.Tensor:
    """eigh of A^T A without the Jacobi scaling: what the scaling buys in accuracy."""
    M = _dlt_normal_matrix(P, uv, torch.ones(uv.shape[:-1], dtype=uv.dtype))
    X = torch.linalg.eigh(M)[1][..., :, 0]
    return X[..., :3] / X[..., 3:]


def main() -> None:
    parser = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    parser.add_argument("--quick", action="store_true", help="small sizes, one repeat (CI smoke run)")
    parser.add_argument("--threads", type=int, default=2)
    args = parser.parse_args()
    torch.set_num_threads(args.threads)
    n_frames, repeats, n_cv2 = (50, 1, 200) if args.quick else (3000, 3, 5000)

    cams = load_h36m_cameras("S9")
    rng = np.random.default_rng(0)
    X = rng.uniform(-1000, 1000, (n_frames, 17, 3)) + [0.0, 0.0, 1000.0]
    uv_dist = np.stack([project(c, X) for c in cams])                      # (V, T, J, 2)
    uv = np.stack([project(c, X, distortion=False) for c in cams], axis=-2)  # (T, J, V, 2)
    P = np.stack([c.P for c in cams])
    P_t, uv_t = torch.tensor(P), torch.tensor(uv)
    P32, uv32 = P_t.float(), uv_t.float()
    X_t = torch.tensor(X)

    def err(Y) -> float:
        return float((torch.as_tensor(Y).double() - X_t).abs().max())

    variants = {
        "dlt_eigh_f64": lambda: triangulate_dlt(P_t, uv_t),
        "dlt_svd_f64": lambda: triangulate_dlt(P_t, uv_t, solver="svd"),
        "svd_of_A_f64": lambda: _svd_of_A(P_t, uv_t),
        "raw_eigh_f64": lambda: _raw_eigh(P_t, uv_t),
        "dlt_eigh_f32": lambda: triangulate_dlt(P32, uv32),
        "raw_eigh_f32": lambda: _raw_eigh(P32, uv32),
    }
    result = {"points": n_frames * 17, "views": len(cams), "threads": args.threads, "ms": {}, "max_err_mm": {}}
    for name, fn in variants.items():
        result["max_err_mm"][name] = err(fn())
        result["ms"][name] = best_ms(fn, repeats)

    # OpenCV has no multi-view DLT; its 2-view triangulatePoints per call is the baseline for views 0 and 1.
    flat = uv.reshape(-1, 4, 2)[:n_cv2]
    two = lambda: triangulate_dlt(P_t[:2], uv_t.reshape(-1, 4, 2)[:n_cv2, :2])  # noqa: E731
    cv2_loop = lambda: [cv2.triangulatePoints(P[0], P[1], p[0].reshape(2, 1), p[1].reshape(2, 1))  # noqa: E731
                        for p in flat]
    result["two_view_points"] = len(flat)
    result["ms"]["two_view_dlt_eigh"] = best_ms(two, repeats)
    result["ms"]["two_view_cv2_loop"] = best_ms(cv2_loop, repeats)

    result["ms"]["triangulate_cameras_undistort"] = best_ms(lambda: triangulate_cameras(cams, uv_dist), repeats)
    result["ms"]["triangulate_cameras_refine5"] = best_ms(
        lambda: triangulate_cameras(cams, uv_dist, refine=True), repeats)
    result["max_err_mm"]["triangulate_cameras_undistort"] = err(triangulate_cameras(cams, uv_dist))

    ms = result["ms"]
    result["ratios"] = {
        "svd_of_A_over_eigh": ms["svd_of_A_f64"] / ms["dlt_eigh_f64"],
        "dlt_svd_over_eigh": ms["dlt_svd_f64"] / ms["dlt_eigh_f64"],
        "cv2_loop_over_two_view_eigh": ms["two_view_cv2_loop"] / ms["two_view_dlt_eigh"],
        "refine5_over_undistort_only": ms["triangulate_cameras_refine5"] / ms["triangulate_cameras_undistort"],
    }
    print(json.dumps(result, indent=1))


if __name__ == "__main__":
    main()
