"""Benchmark of the render:blazepose source: render and detect time per view-frame, and its 2D error.

Prints JSON: the split per view-frame (ray-cast crop, network, landmarks -> h36m17 heatmaps, decode; the once-per-
sequence set-up amortised over the frames), the end-to-end prepare rate with one process and with one worker per
CPU, and the source's 2D error against the projected ground truth (per joint, px in the original image) on the
embedded sample. Run from the repository root; every number comes from this one run (the machine's load varies).

    python benchmarks/render_blazepose.py                      # 4 sequences x 50 frames x 4 views
    python benchmarks/render_blazepose.py --quick              # a smoke run
    python benchmarks/render_blazepose.py --png out/           # also write a few crops as PNG
    python benchmarks/render_blazepose.py --input-range -1 1   # the network fed [-1, 1] instead of [0, 1]
    python benchmarks/render_blazepose.py --error-stride 50     # also the 2D error on every sample sequence,
                                                               # every 50th frame
"""

from __future__ import annotations

import argparse
import json
import os
import tempfile
import time
from pathlib import Path

import numpy as np

from dwbench.data import blazepose
from dwbench.data.heatmaps import crop_boxes, to_float16
from dwbench.data.prepare import build_store, gt_keypoints, n_jobs
from dwbench.data.render_source import CROP_SIZE, decode, render_views
from dwbench.data.sample import sample_sequences
from dwbench.data.specs import skeleton
from dwbench.geometry.camera import crop_affine

SEQUENCES = ("S9/Walking_1", "S9/Directions_1", "S1/Eating_1", "S1/Posing_1")


def _stats(ms: list[float]) -> dict:
    a = np.asarray(ms)
    return {"median_ms": round(float(np.median(a)), 3), "mean_ms": round(float(a.mean()), 3),
            "best_ms": round(float(a.min()), 3)}


def split_times(seqs, det, png: Path | None) -> tuple[dict, np.ndarray]:
    """Per view-frame times of each stage, and the 2D errors (N, 17) px of the frames rendered."""
    render, first, detect, mapping, decode_ms, errors = [], [], [], [], [], []
    cpu = {"render": [], "detect": [], "to_h36m17": []}      # process CPU time: what the load does not inflate
    n_fv = 0
    for seq in seqs:
        gt2d = gt_keypoints(seq)
        a64 = crop_affine(*crop_boxes(gt2d), 64)
        hms, where = [], []
        t, c = time.perf_counter(), time.process_time()
        for v, f, img in render_views(seq, gt2d, seed=0):
            # the first frame of each view also pays the set-up (the mannequin, the view's primitives and room)
            (first if f == 0 else render).append((time.perf_counter() - t) * 1e3)
            if f:
                cpu["render"].append((time.process_time() - c) * 1e3)
            t0, c0 = time.perf_counter(), time.process_time()
            logits = det.heatmap_logits(img[None])
            t1, c1 = time.perf_counter(), time.process_time()
            hms.append(to_float16(blazepose.h36m17_heatmaps(logits))[0])
            t2, c2 = time.perf_counter(), time.process_time()
            detect.append((t1 - t0) * 1e3)
            mapping.append((t2 - t1) * 1e3)
            cpu["detect"].append((c1 - c0) * 1e3)
            cpu["to_h36m17"].append((c2 - c1) * 1e3)
            where.append((v, f))
            if png is not None and f in (0, seq.n_frames // 2):
                import cv2

                png.mkdir(parents=True, exist_ok=True)
                cv2.imwrite(str(png / f"{seq.name.replace('/', '_')}_v{v}_f{f}.png"),
                            (img[..., ::-1] * 255).round().astype(np.uint8))
            n_fv += 1
            t, c = time.perf_counter(), time.process_time()
        vv, ff = (np.array(x) for x in zip(*where))
        t0 = time.perf_counter()
        kp, _ = decode(np.stack(hms), a64[vv, ff])
        decode_ms.append((time.perf_counter() - t0) * 1e3 / len(where))
        errors.append(np.linalg.norm(kp - gt2d[vv, ff], axis=-1))
    out = {"view_frames": n_fv, "render": _stats(render), "detect": _stats(detect), "to_h36m17": _stats(mapping),
           "decode_per_view_frame_ms": round(float(np.mean(decode_ms)), 3),
           "view_setup_ms": round(float(np.median(first) - np.median(render)), 3)}
    out["render_plus_detect_median_ms"] = round(out["render"]["median_ms"] + out["detect"]["median_ms"]
                                                + out["to_h36m17"]["median_ms"], 3)
    out["cpu_median_ms"] = {k: round(float(np.median(v)), 3) for k, v in cpu.items()}
    out["cpu_render_plus_detect_median_ms"] = round(sum(out["cpu_median_ms"].values()), 3)
    return out, np.concatenate(errors)


def error_summary(err: np.ndarray) -> dict:
    """Mean, median, 90th percentile, outlier share and per-joint mean and median of 2D errors (N, 17) px."""
    names = skeleton("h36m17").names
    med = float(np.median(err))
    return {"view_frames": len(err), "mean": round(float(err.mean()), 2), "median": round(med, 2),
            "p90": round(float(np.percentile(err, 90)), 2),
            "share_over_3x_median": round(float((err > 3 * med).mean()), 4),
            "per_joint_mean": {j: round(float(e), 1) for j, e in zip(names, err.mean(0))},
            "per_joint_median": {j: round(float(e), 1) for j, e in zip(names, np.median(err, 0))}}


def swap_rates(seq, gt2d, kp, vv, ff) -> np.ndarray:
    """Per view-frame (N, 4) bool: facing the camera, in profile, shoulders swapped, hips swapped. Facing: the
    body's forward (:func:`dwbench.data.render.mannequin.body_frame`) against the camera's optical axis (|cos| >=
    0.5: facing or facing away; else profile); swapped: the detector's left/right pair is nearer the other side."""
    from dwbench.data.render.mannequin import body_frame

    _, fwd, _ = body_frame(seq.gt3d.astype(np.float64))
    fz = np.array([(seq.cameras[v].R @ fwd[f])[2] for v, f in zip(vv, ff)])
    g = gt2d[vv, ff]

    def swapped(a, b):
        same = np.linalg.norm(kp[:, a] - g[:, a], axis=-1) + np.linalg.norm(kp[:, b] - g[:, b], axis=-1)
        cross = np.linalg.norm(kp[:, a] - g[:, b], axis=-1) + np.linalg.norm(kp[:, b] - g[:, a], axis=-1)
        return cross < same

    names = skeleton("h36m17").names
    sh = swapped(names.index("l_shoulder"), names.index("r_shoulder"))
    hip = swapped(names.index("l_hip"), names.index("r_hip"))
    return np.stack([fz <= -0.5, np.abs(fz) < 0.5, sh, hip], -1)


def swap_summary(rows: np.ndarray) -> dict:
    """Left/right swap rates of the shoulders and hips by how the person faces the camera."""
    out = {}
    for name, m in (("facing_camera", rows[:, 0]), ("facing_away", ~rows[:, 0] & ~rows[:, 1]),
                    ("profile", rows[:, 1])):
        out[name] = {"view_frames": int(m.sum()), "shoulders_swapped": round(float(rows[m, 2].mean()), 3),
                     "hips_swapped": round(float(rows[m, 3].mean()), 3)} if m.any() else {"view_frames": 0}
    return out


def sample_error(det, stride: int) -> tuple[np.ndarray, np.ndarray]:
    """2D errors (N, 17) px of the source on every sample sequence, every ``stride``-th frame, all views, and
    :func:`swap_rates` (N, 4) of the same view-frames."""
    errors, swaps = [], []
    for seq in sample_sequences():
        gt2d = gt_keypoints(seq)
        a64 = crop_affine(*crop_boxes(gt2d), 64)
        frames = np.arange(0, seq.n_frames, stride)
        hms, where = [], []
        for v, f, img in render_views(seq, gt2d, seed=0, frames=frames):
            hms.append(to_float16(blazepose.h36m17_heatmaps(det.heatmap_logits(img[None])))[0])
            where.append((v, f))
        vv, ff = (np.array(x) for x in zip(*where))
        kp, _ = decode(np.stack(hms), a64[vv, ff])
        errors.append(np.linalg.norm(kp - gt2d[vv, ff], axis=-1))
        swaps.append(swap_rates(seq, gt2d, kp, vv, ff))
    return np.concatenate(errors), np.concatenate(swaps)


def prepare_rate(n_frames: int, jobs: int) -> dict:
    """End to end: ``build_store`` of the sample's first ``n_frames`` frames with the source (and gt)."""
    seqs = [s for s in sample_sequences(max_frames=n_frames) if s.name in SEQUENCES]
    fv = sum(s.n_frames * s.n_views for s in seqs)
    with tempfile.TemporaryDirectory() as d:
        t = time.perf_counter()
        build_store(seqs, Path(d) / "s.h5", dataset="sample", sources=["gt", "render:blazepose"], quiet=True,
                    jobs=jobs)
        wall = time.perf_counter() - t
        size = (Path(d) / "s.h5").stat().st_size
    return {"jobs": jobs, "view_frames": fv, "wall_s": round(wall, 2), "ms_per_view_frame": round(wall * 1e3 / fv, 2),
            "store_bytes_per_view_frame": round(size / fv)}


def main() -> None:
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("--quick", action="store_true", help="tiny sizes, for a smoke run")
    ap.add_argument("--frames", type=int, default=50, help="frames per sequence (default 50)")
    ap.add_argument("--png", type=Path, default=None, help="write the crops of two frames per view here")
    ap.add_argument("--input-range", type=float, nargs=2, default=None, help="feed the network this range")
    ap.add_argument("--no-prepare", action="store_true", help="skip the end-to-end prepare rates")
    ap.add_argument("--error-stride", type=int, default=0,
                    help="also measure the 2D error on every sample sequence at this frame stride (0: no)")
    args = ap.parse_args()
    n = 4 if args.quick else args.frames
    seqs = [s for s in sample_sequences(max_frames=n) if s.name in SEQUENCES]
    det = blazepose.detector(1)
    if args.input_range:
        det.lo, det.hi = args.input_range
    result = {"quick": args.quick, "cpu_count": os.cpu_count(), "cpus_usable": n_jobs(0),
              "load_average_1min": round(os.getloadavg()[0], 2), "sequences": list(SEQUENCES), "frames": n,
              "crop_px": CROP_SIZE, "network_threads": 1, "input_range": [det.lo, det.hi],
              "model_sha256": det.sha256}
    result["split"], err = split_times(seqs, det, args.png)
    result["error_2d_px"] = error_summary(err)
    if args.error_stride:
        err, swaps = sample_error(det, args.error_stride)
        result["error_2d_px_sample"] = {"frame_stride": args.error_stride, **error_summary(err),
                                        "left_right_swaps": swap_summary(swaps)}
    if not args.no_prepare:
        m = 4 if args.quick else min(n, 25)
        result["prepare"] = [prepare_rate(m, 1), prepare_rate(m, n_jobs(0))]
    result["load_average_1min_after"] = round(os.getloadavg()[0], 2)
    print(json.dumps(result, indent=1))


if __name__ == "__main__":
    main()
