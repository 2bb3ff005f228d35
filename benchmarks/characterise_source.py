"""Characterise a 2D source of a prepared store the way the synthetic profiles are calibrated.

Against the store's ``gt`` source (the ground truth projected through each real camera), on one test subject:

* per-joint 2D error (mean and median, px in the original image);
* the systematic share: the part of the mean square error that the (view, joint) mean explains,
  ``sum_vj N_vj |m_vj|^2 / sum |e|^2``, on all errors and on the errors below 3x the median (outliers dominate
  a real detector's mean square);
* cross-subject agreement: the cosine between the test subject's (view, joint) mean error and the training
  subjects' (pooled), median over (view, joint), and the same per training subject;
* Full DLT (4 views at every frame, after undistortion), unweighted and confidence-weighted, root-relative MPJPE
  (average over actions and over all frames), and the learnable cross-subject part: the same after removing the
  *training* subjects' (view, joint) mean (or median) 2D error from the test subject's keypoints (what a 2D
  refiner that learned only a per-(view, joint) offset could reach).

Prints one JSON object. Run from the repository root on a store with a ``gt`` source, e.g.:

    .venv/bin/python benchmarks/characterise_source.py --store runs/blazepose.h5 --source render:blazepose
"""

from __future__ import annotations

import json
import time

import click
import numpy as np

from dwbench.data.specs import skeleton
from dwbench.data.store import open_store
from dwbench.geometry.triangulation import triangulate_cameras


def root_relative_mpjpe(pred: np.ndarray, gt: np.ndarray, root: int = 0) -> np.ndarray:
    """Per-frame root-relative MPJPE (T,) mm of poses (T, J, 3) mm."""
    p = pred - pred[:, root:root + 1]
    g = gt - gt[:, root:root + 1]
    return np.linalg.norm(p - g, axis=-1).mean(axis=-1)


def _errors(store, names: list[str], source: str) -> np.ndarray:
    """2D errors of ``source`` against the ``gt`` source, (V, sum T, J, 2) px over the sequences ``names``."""
    errs = []
    for n in names:
        seq = store.sequence(n)
        kp, _ = seq.keypoints(source)
        gt, _ = seq.keypoints("gt")
        errs.append(kp.astype(np.float64) - gt.astype(np.float64))
    return np.concatenate(errs, axis=1)


def _share(e: np.ndarray, robust: bool) -> float:
    """Mean-square share of the (view, joint) mean of errors ``e`` (V, T, J, 2) px over the total; ``robust``
    drops errors above 3x the median."""
    d = np.linalg.norm(e, axis=-1)
    keep = d <= 3 * np.median(d) if robust else np.ones_like(d, dtype=bool)
    n = keep.sum(axis=1)                                                       # (V, J)
    m = (e * keep[..., None]).sum(axis=1) / np.maximum(n, 1)[..., None]        # (V, J, 2) px
    return float((n[..., None] * m ** 2).sum() / (e[keep] ** 2).sum())


def _cosines(a: np.ndarray, b: np.ndarray) -> np.ndarray:
    """Cosine per (view, joint) between two (V, J, 2) mean errors."""
    return (a * b).sum(-1) / np.maximum(np.linalg.norm(a, axis=-1) * np.linalg.norm(b, axis=-1), 1e-12)


@click.command()
@click.option("--store", "store_path", required=True, help="a store with a gt source and the source to measure")
@click.option("--source", required=True, help="the 2D source to characterise, e.g. render:blazepose")
@click.option("--subject", default="S9", show_default=True, help="the test subject")
def main(store_path: str, source: str, subject: str) -> None:
    t0 = time.perf_counter()
    names = skeleton().names
    with open_store(store_path) as store:
        test = store.sequence_names(subjects=[subject])
        others = sorted({store.sequence(n).subject for n in store.sequence_names()} - {subject})
        e_test = _errors(store, test, source)
        m_test = e_test.mean(axis=1)                                             # (V, J, 2) px
        e_subj = {o: _errors(store, store.sequence_names(subjects=[o]), source) for o in others}
        e_train = np.concatenate(list(e_subj.values()), axis=1)
        m_train = e_train.mean(axis=1)
        med_train = np.median(e_train, axis=1)
        d = np.linalg.norm(e_test, axis=-1)                                      # (V, T, J) px
        full, full_w, learned, learned_med = {}, {}, {}, {}
        for n in test:
            seq = store.sequence(n)
            kp, conf = seq.keypoints(source)
            kp, conf = kp.astype(np.float64), conf.astype(np.float64)
            X = seq.gt3d
            cams = seq.cameras
            full.setdefault(seq.action, []).append(root_relative_mpjpe(triangulate_cameras(cams, kp), X))
            full_w.setdefault(seq.action, []).append(root_relative_mpjpe(triangulate_cameras(cams, kp, conf), X))
            for rows, bias in ((learned, m_train), (learned_med, med_train)):
                rows.setdefault(seq.action, []).append(
                    root_relative_mpjpe(triangulate_cameras(cams, kp - bias[:, None]), X))

    def score(rows: dict) -> dict:
        per_action = {a: float(np.nanmean(np.concatenate(r))) for a, r in sorted(rows.items())}
        return {"avg": round(float(np.mean(list(per_action.values()))), 2),
                "all": round(float(np.nanmean(np.concatenate([np.concatenate(r) for r in rows.values()]))), 2),
                "per_action": {a: round(m, 1) for a, m in per_action.items()}}

    cos_train = _cosines(m_test, m_train)
    out = {
        "store": store_path, "source": source, "subject": subject, "training_subjects": others,
        "sequences": len(test), "frames": int(d.shape[1]),
        "mean_2d_error_px": round(float(d.mean()), 2), "median_2d_error_px": round(float(np.median(d)), 2),
        "over_3x_median_fraction": round(float((d > 3 * np.median(d)).mean()), 4),
        "per_joint_2d_px": {names[j]: {"mean": round(float(d[:, :, j].mean()), 1),
                                       "median": round(float(np.median(d[:, :, j])), 1),
                                       "bias": round(float(np.linalg.norm(m_test[:, j], axis=-1).mean()), 1)}
                            for j in range(len(names))},
        "systematic_share": round(_share(e_test, robust=False), 3),
        "systematic_share_below_3x_median": round(_share(e_test, robust=True), 3),
        "cross_subject_cosine_median": round(float(np.median(cos_train)), 3),
        "cross_subject_cosine_per_subject": {o: round(float(np.median(_cosines(m_test, e.mean(axis=1)))), 3)
                                             for o, e in e_subj.items()},
        "mpjpe_root_relative_mm": {"full_unweighted": score(full), "full_weighted": score(full_w),
                                   "full_unweighted_training_bias_removed": score(learned),
                                   "full_unweighted_training_median_bias_removed": score(learned_med)},
        "seconds": round(time.perf_counter() - t0, 1),
    }
    click.echo(json.dumps(out))


if __name__ == "__main__":
    main()
