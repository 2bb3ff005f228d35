"""Measure a synthetic 2D detector profile on real Human3.6M motion (the calibration of noise_profiles.yaml).

For every sequence of a subject in shared/data/h36m_motion, placed in the 4 real Human3.6M cameras as
``dwbench prepare motion`` places it: run the profile as the prepare pipeline does (for version 2, the keypoints
are the decode of the rendered heatmaps in the GT crops), triangulate all four views at every frame (DLT after
undistortion, unweighted and confidence-weighted) and Sparse interleaved input at interval 1 (last capture held),
and score the root-relative MPJPE. For a profile with a systematic part, at each ``--share``: the measured share
(mean square of the systematic part over that of the ordinary error) and the oracle, the Full DLT of the same
detector with its systematic part removed (what a perfect refiner of each single view could reach). Prints one
JSON line per profile and share.

    .venv/bin/python benchmarks/calibrate_noise.py --profile sb-like
    .venv/bin/python benchmarks/calibrate_noise.py --profile sb-systematic --share 0 --share 0.25 --share 0.5
    .venv/bin/python benchmarks/calibrate_noise.py --quick          # CI smoke run: 300 frames per sequence
"""

from __future__ import annotations

import json
import sys
import time
from pathlib import Path

import click
import numpy as np

from dwbench.data.heatmaps import DEFAULT_TRUNCATE, crop_boxes, default_sigma, heatmap_affines
from dwbench.data.motion import motion_sequences
from dwbench.data.prepare import gt_keypoints
from dwbench.data.specs import skeleton
from dwbench.data.synthetic import (canonical_profile, list_profiles, profile_params, read_out, sequence_seed, simulate,
                                    systematic_share)
from dwbench.geometry.triangulation import triangulate_cameras
from dwbench.methods.observations import capture_keypoints, views_at_frames
from dwbench.schedule import make_schedule

MOTION = Path(__file__).resolve().parents[2] / "shared" / "data" / "h36m_motion"


def root_relative_mpjpe(pred: np.ndarray, gt: np.ndarray, root: int = 0) -> np.ndarray:
    """Per-frame root-relative MPJPE: (T, J, 3) mm, (T, J, 3) mm -> (T,) mm."""
    return np.linalg.norm((pred - pred[:, root:root + 1]) - (gt - gt[:, root:root + 1]), axis=-1).mean(-1)


def pooled_acf(err: np.ndarray, valid: np.ndarray, max_lag: int) -> np.ndarray:
    """Autocorrelation of zero-mean errors along axis 1 pooled over all other axes and both coordinates.

    ``err`` (V, T, J, 2), ``valid`` (V, T, J) -> (max_lag + 1,), lag 0 first (= 1)."""
    e = np.where(valid[..., None], err, 0.0)
    m = valid[..., None].astype(float) * np.ones_like(err)
    out = []
    for k in range(max_lag + 1):
        num = (e[:, k:] * e[:, :e.shape[1] - k]).sum()
        cnt = (m[:, k:] * m[:, :e.shape[1] - k]).sum()
        out.append(num / max(cnt, 1))
    acf = np.array(out)
    return acf / acf[0]


def fit_ar1_plus_white(acf: np.ndarray, fps: float, lags=range(1, 16)) -> tuple[float, float]:
    """Fit ``acf(k) = rho exp(-k / n_tau)`` for k >= 1: returns (correlated variance fraction rho, tau in ms)."""
    k = np.array(list(lags))
    slope, intercept = np.polyfit(k, np.log(np.clip(acf[k], 1e-6, None)), 1)
    return float(np.exp(intercept)), float(-1000.0 / (slope * fps))


def rising_edges(mask: np.ndarray) -> int:
    """Number of events in a (*, T) bool mask."""
    m = mask.astype(np.int8)
    return int((np.diff(m, axis=-1) == 1).sum() + m[..., 0].sum())


def sparse_keypoints(kp: np.ndarray, conf: np.ndarray, interval: int, fps: float):
    """Sparse interleaved input at ``interval``: each view's last capture held at every output frame
    (as ``dwbench run --method triangulate --input sparse``). kp (V, T, J, 2) -> (V, N, J, 2), conf, frames."""
    sched = make_schedule("interleaved", kp.shape[1], kp.shape[0], interval=interval, fps=fps)
    uv_cap, cf_cap = capture_keypoints(kp, conf, sched)
    uv, cf = views_at_frames(sched, uv_cap, cf_cap, sched.output_frames, "hold")
    return uv, cf, sched.output_frames


def calibrate(profile: str, subject: str = "S9", seed: int = 0, max_frames: int | None = None,
              motion: Path = MOTION, size: int = 64, truncate: float | None = DEFAULT_TRUNCATE,
              only_actions: tuple[str, ...] = (), share: float | None = None) -> dict:
    """Measure a profile on ``subject``'s motion placed in the Human3.6M rig exactly as ``dwbench prepare motion``
    does (GT crops, ``size`` px heatmaps, default sigma, ``truncate``): the keypoints and confidences measured are
    the ones a store holds (for version 2 the decode of the rendered heatmaps, :func:`read_out`)."""
    name = canonical_profile(profile)
    params = profile_params(name)
    share = systematic_share(name, share)
    names = skeleton().names
    unit_heads = [names.index(pairs[0][0]) for pairs in params["swaps"]["units"].values()]
    out_joints = [names.index(n) for n in params["outliers"]["joints"]]
    joint_scale = np.array([float(params["joint_scale"][n]) for n in names])
    per_action: dict[str, dict[str, list[np.ndarray]]] = {}
    err2d, acfs, weights, gross_near, ratio_at_truth = [], [], [], [], []
    swap_events = swap_frames = out_events = out_frames = 0
    sys_ms = ord_ms = 0.0
    n_frames_total = 0
    t0 = time.perf_counter()
    for seq in motion_sequences(motion, [subject], max_frames=max_frames):
        if only_actions and seq.action not in only_actions:
            continue
        X, cams, fps = seq.gt3d, seq.cameras, seq.fps
        gt2d = gt_keypoints(seq).astype(np.float64)
        det = simulate(gt2d, cams, params, sequence_seed(name, seed, seq.name), fps=fps, action=seq.action,
                       gt3d=X, share=share)
        kp, conf = det.keypoints, det.confidence
        affine = heatmap_affines(*crop_boxes(gt2d), size)
        if int(params.get("model", 1)) >= 2:
            kp, conf, _ = read_out(det.modes, affine, size, default_sigma(size), truncate)
            kp, conf = kp.astype(np.float64), conf.astype(np.float64)
        rows = per_action.setdefault(seq.action, {"full": [], "full_w": [], "sparse": [], "sparse_w": [],
                                                  "oracle": []})
        if share is not None:
            ok = ~(det.swapped | det.outlier)
            sys_ms += float((det.systematic[ok] ** 2).sum())
            ord_ms += float((det.ordinary[ok] ** 2).sum())
            clean = simulate(gt2d, cams, params, sequence_seed(name, seed, seq.name), fps=fps, action=seq.action,
                             gt3d=X, share=share, systematic_removed=True)
            kp_o, _, _ = read_out(clean.modes, affine, size, default_sigma(size), truncate)
            rows["oracle"].append(root_relative_mpjpe(triangulate_cameras(cams, kp_o.astype(np.float64)), X))
        rows["full"].append(root_relative_mpjpe(triangulate_cameras(cams, kp), X))
        rows["full_w"].append(root_relative_mpjpe(triangulate_cameras(cams, kp, conf), X))
        uv, cf, frames = sparse_keypoints(kp, conf, 1, fps)
        rows["sparse"].append(root_relative_mpjpe(triangulate_cameras(cams, uv, (cf > 0).astype(float)), X[frames]))
        rows["sparse_w"].append(root_relative_mpjpe(triangulate_cameras(cams, uv, cf), X[frames]))
        err = kp - gt2d
        err2d.append(np.linalg.norm(err, axis=-1).ravel())
        gross = det.swapped | det.outlier
        nominal = float(params["sigma_box"]) * det.box_px[..., None] * joint_scale        # (V, T, J) px
        gross_near.append((np.linalg.norm(err, axis=-1) <= 2 * nominal)[gross])
        if gross.any():   # the mode at the true joint during a gross failure, relative to the main mode
            amp = det.modes[..., 3]
            ratio_at_truth.append((amp[..., 1] / np.maximum(amp[..., 0], 1e-9))[gross])
        acfs.append(pooled_acf(err, ~gross, 15))
        weights.append(X.shape[0])
        swap_events += rising_edges(det.swapped[:, :, unit_heads].transpose(0, 2, 1))
        swap_frames += int(det.swapped[:, :, unit_heads].sum())
        out_events += rising_edges(det.outlier[:, :, out_joints].transpose(0, 2, 1))
        out_frames += int(det.outlier[:, :, out_joints].sum())
        n_frames_total += X.shape[0]
    V = 4
    seconds = n_frames_total / 50.0
    acf = np.average(np.stack(acfs), axis=0, weights=weights)
    rho, tau = fit_ar1_plus_white(acf, 50.0)
    e2d = np.concatenate(err2d)

    def score(kind: str) -> dict | None:
        if not all(r[kind] for r in per_action.values()):
            return None
        means = {a: float(np.nanmean(np.concatenate(r[kind]))) for a, r in per_action.items()}
        return {"avg": round(float(np.mean(list(means.values()))), 2),
                "all": round(float(np.nanmean(np.concatenate([np.concatenate(r[kind])
                                                              for r in per_action.values()]))), 2),
                "per_action": {a: round(m, 1) for a, m in sorted(means.items())}}

    ratios = np.concatenate(ratio_at_truth) if ratio_at_truth else np.zeros(0)
    return {
        "profile": name, "share": share, "subject": subject, "seed": seed, "frames": n_frames_total,
        "systematic_share_measured": sys_ms / ord_ms if ord_ms else None,
        "frames_per_sequence": max_frames, "n_sequences": len(weights),
        "mean_2d_error_px": float(e2d.mean()), "median_2d_error_px": float(np.median(e2d)),
        "gross_within_2sigma_fraction": float(np.concatenate(gross_near).mean()) if gross_near else None,
        "truth_mode_ratio_in_gross": {"mean": float(ratios.mean()) if ratios.size else None,
                                      "p90": float(np.percentile(ratios, 90)) if ratios.size else None},
        "temporal": {"lag1_acf": float(acf[1]), "lag5_acf": float(acf[5]), "correlated_fraction": rho,
                     "tau_ms": tau},
        "swaps": {"events_per_s_per_view_unit": swap_events / (seconds * V * len(unit_heads)),
                  "frame_fraction": swap_frames / (n_frames_total * V * len(unit_heads)),
                  "mean_duration_frames": swap_frames / max(swap_events, 1)},
        "outliers": {"events_per_s_per_view_joint": out_events / (seconds * V * len(out_joints)),
                     "frame_fraction": out_frames / (n_frames_total * V * len(out_joints)),
                     "mean_duration_frames": out_frames / max(out_events, 1)},
        "mpjpe_root_relative_mm": {"full_unweighted": score("full"), "full_weighted": score("full_w"),
                                   "sparse_k1_unweighted": score("sparse"), "sparse_k1_weighted": score("sparse_w"),
                                   "full_unweighted_systematic_removed": score("oracle")},
        "seconds": time.perf_counter() - t0,
    }


@click.command()
@click.option("--profile", "profiles", multiple=True, help="profile(s) to measure (default: all)")
@click.option("--quick", is_flag=True, help="300 frames per sequence (CI smoke run)")
@click.option("--frames", type=int, default=None, help="frames per sequence (default: all)")
@click.option("--subject", default="S9")
@click.option("--seed", type=int, default=0)
@click.option("--action", "only_actions", multiple=True, help="measure these actions only (calibration work)")
@click.option("--motion", type=click.Path(path_type=Path), default=MOTION)
@click.option("--share", "shares", type=click.FloatRange(0, 1), multiple=True,
              help="systematic share(s) of a profile that has one (default: the profile's)")
def main(profiles, quick, frames, subject, seed, only_actions, motion, shares):
    if not (motion / f"{subject}.npz").exists():
        sys.exit(f"no motion for {subject} under {motion}")
    n = 300 if quick else frames
    profiles = profiles or [q for q in list_profiles() if "@" not in q]
    runs = [(p, sh) for p in profiles for sh in (shares if shares and systematic_share(p) is not None else [None])]
    for p, sh in runs:   # one JSON document per line as each finishes (a full subject takes minutes)
        print(json.dumps(calibrate(p, subject, seed, n, motion, only_actions=tuple(only_actions), share=sh)),
              flush=True)


if __name__ == "__main__":
    main()
