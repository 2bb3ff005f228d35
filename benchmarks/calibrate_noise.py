"""Measure a synthetic 2D detector profile on real Human3.6M motion (the calibration of noise_profiles.yaml).

For every sequence of a subject in shared/data/h36m_motion: project the GT through the 4 real Human3.6M cameras,
run the profile exactly as ``dwbench.data.synthetic.synthesize`` does, triangulate all four views at every frame
(unweighted DLT after undistortion) and score the root-relative MPJPE. Prints JSON.

    .venv/bin/python benchmarks/calibrate_noise.py --profile sb-like
    .venv/bin/python benchmarks/calibrate_noise.py --quick          # CI smoke run: 300 frames per sequence
"""

from __future__ import annotations

import json
import sys
import time
from pathlib import Path

import click
import numpy as np

from dwbench.data.specs import skeleton, split_action
from dwbench.data.synthetic import canonical_profile, list_profiles, profile_params, sequence_seed, simulate
from dwbench.geometry.camera import load_h36m_cameras, project
from dwbench.geometry.triangulation import triangulate_cameras

MOTION = Path(__file__).resolve().parents[2] / "shared" / "data" / "h36m_motion"


def load_motion(path: Path, subject: str, max_frames: int | None = None):
    """Yield ``(action, subaction, X)`` with X (T, 17, 3) mm world frame for every sequence of ``subject``."""
    z = np.load(path / f"{subject}.npz")
    for seq in sorted({k.split("/")[0] for k in z.files}):
        X = z[seq + "/rel"].astype(np.float32) * 0.1 + z[seq + "/root"][:, None, :]
        action, sub = split_action(seq)
        yield action, sub, X[:max_frames]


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


def calibrate(profile: str, subject: str = "S9", seed: int = 0, max_frames: int | None = None,
              motion: Path = MOTION, fps: float = 50.0) -> dict:
    name = canonical_profile(profile)
    params = profile_params(name)
    cams = load_h36m_cameras(subject)
    names = skeleton().names
    unit_heads = [names.index(pairs[0][0]) for pairs in params["swaps"]["units"].values()]
    out_joints = [names.index(n) for n in params["outliers"]["joints"]]
    per_action: dict[str, list[np.ndarray]] = {}
    err2d, acfs, weights = [], [], []
    swap_events = swap_frames = out_events = out_frames = 0
    n_frames_total = 0
    t0 = time.perf_counter()
    for action, sub, X in load_motion(motion, subject, max_frames):
        gt2d = np.stack([project(c, X) for c in cams])
        det = simulate(gt2d, cams, params, sequence_seed(name, seed, f"{subject}/{action}_{sub}"), fps=fps,
                       action=action, gt3d=X)
        pred = triangulate_cameras(cams, det.keypoints)
        per_action.setdefault(action, []).append(root_relative_mpjpe(pred, X))
        err = det.keypoints - gt2d
        err2d.append(np.linalg.norm(err, axis=-1).ravel())
        clean = ~(det.swapped | det.outlier)
        acfs.append(pooled_acf(err, clean, 15))
        weights.append(X.shape[0])
        swap_events += rising_edges(det.swapped[:, :, unit_heads].transpose(0, 2, 1))
        swap_frames += int(det.swapped[:, :, unit_heads].sum())
        out_events += rising_edges(det.outlier[:, :, out_joints].transpose(0, 2, 1))
        out_frames += int(det.outlier[:, :, out_joints].sum())
        n_frames_total += X.shape[0]
    V = len(cams)
    seconds = n_frames_total / fps
    acf = np.average(np.stack(acfs), axis=0, weights=weights)
    rho, tau = fit_ar1_plus_white(acf, fps)
    action_means = {a: float(np.concatenate(v).mean()) for a, v in per_action.items()}
    all_frames = np.concatenate([np.concatenate(v) for v in per_action.values()])
    e2d = np.concatenate(err2d)
    return {
        "profile": name, "subject": subject, "seed": seed, "frames": n_frames_total,
        "frames_per_sequence": max_frames, "n_sequences": len(weights),
        "mean_2d_error_px": float(e2d.mean()), "median_2d_error_px": float(np.median(e2d)),
        "temporal": {"lag1_acf": float(acf[1]), "lag5_acf": float(acf[5]), "correlated_fraction": rho,
                     "tau_ms": tau},
        "swaps": {"events_per_s_per_view_unit": swap_events / (seconds * V * len(unit_heads)),
                  "frame_fraction": swap_frames / (n_frames_total * V * len(unit_heads)),
                  "mean_duration_frames": swap_frames / max(swap_events, 1)},
        "outliers": {"events_per_s_per_view_joint": out_events / (seconds * V * len(out_joints)),
                     "frame_fraction": out_frames / (n_frames_total * V * len(out_joints)),
                     "mean_duration_frames": out_frames / max(out_events, 1)},
        "mpjpe_root_relative_mm": {"avg": float(np.mean(list(action_means.values()))),
                                   "all": float(all_frames.mean()),
                                   "per_action": dict(sorted(action_means.items()))},
        "seconds": time.perf_counter() - t0,
    }


@click.command()
@click.option("--profile", "profiles", multiple=True, help="profile(s) to measure (default: all)")
@click.option("--quick", is_flag=True, help="300 frames per sequence (CI smoke run)")
@click.option("--frames", type=int, default=None, help="frames per sequence (default: all)")
@click.option("--subject", default="S9")
@click.option("--seed", type=int, default=0)
@click.option("--motion", type=click.Path(path_type=Path), default=MOTION)
def main(profiles, quick, frames, subject, seed, motion):
    if not (motion / f"{subject}.npz").exists():
        sys.exit(f"no motion for {subject} under {motion}")
    n = 300 if quick else frames
    results = [calibrate(p, subject, seed, n, motion) for p in (profiles or list_profiles())]
    print(json.dumps(results if len(results) > 1 else results[0], indent=2))


if __name__ == "__main__":
    main()
