"""Tiny procedural stores for the learned-method tests (seeded; not a test module).

Motion: an h36m17 rest pose walking a slow circle, every joint swinging sinusoidally (0.8-1.5 Hz, limb ends
most), so that linear interpolation over a few hundred ms has a visible, learnable curvature error. Cameras: the
real Human3.6M S9 cameras (with their distortion). Sources: ``gt`` (projected joints, clean Gaussian heatmaps) and
optionally ``outlier`` (view ``outlier_view``'s joints moved far off in a fraction of frames, heatmaps following).
"""

from __future__ import annotations

from pathlib import Path

import numpy as np

from dwbench.data.heatmaps import crop_boxes, default_sigma, gt_modes, heatmap_affines, heatmap_params
from dwbench.data.sequence import SequenceData, Source2D
from dwbench.data.specs import skeleton
from dwbench.data.store import SourceHeatmaps, StoreWriter
from dwbench.geometry.camera import load_h36m_cameras, project

REST_MM = np.array([[0, 0, 0], [-130, 0, 0], [-130, 0, -440], [-130, 0, -890], [130, 0, 0], [130, 0, -440],
                    [130, 0, -890], [0, 0, 230], [0, 0, 490], [0, 30, 610], [0, 0, 725], [150, 0, 490],
                    [150, 0, 210], [150, 0, -40], [-150, 0, 490], [-150, 0, 210], [-150, 0, -40]], dtype=np.float64)
SWING_MM = np.array([0, 20, 60, 120, 20, 60, 120, 20, 30, 30, 30, 20, 80, 150, 20, 80, 150], dtype=np.float64)


def motion(n_frames: int, seed: int, fps: float = 50.0) -> np.ndarray:
    """(T, 17, 3) mm world poses (z up, root about 950 mm high)."""
    rng = np.random.default_rng(seed)
    t = np.arange(n_frames) / fps
    freq = rng.uniform(0.8, 1.5, size=(17, 3))
    phase = rng.uniform(0, 2 * np.pi, size=(17, 3))
    swing = SWING_MM[None, :, None] * np.sin(2 * np.pi * freq * t[:, None, None] + phase)
    swing[:, 0] = 0.0
    w = 2 * np.pi * 0.1
    root = np.stack([400 * np.cos(w * t + seed), 400 * np.sin(w * t + seed), 950 + 0 * t], axis=-1)
    return (root[:, None, :] + REST_MM[None] + swing).astype(np.float32)


def make_store(path: Path, *, n_train: int = 2, n_test: int = 1, n_frames: int = 300, n_frames_test: int | None = None,
               heatmap_size: int = 32, heatmaps: bool = True, outlier_view: int | None = None,
               outlier_fraction: float = 0.5, seed: int = 0) -> Path:
    """Write a tiny params-mode store (no heatmaps with ``heatmaps=False``) and return its path."""
    sk = skeleton("h36m17")
    cams = load_h36m_cameras("S9")
    writer = StoreWriter(path, dataset="synthetic-test", fps=50.0, n_views=4, joint_names=list(sk.names),
                         joint_parents=list(sk.parents), root_joint=sk.root, provenance={"test": True},
                         part_key="learned-cases")
    rng = np.random.default_rng(seed + 1000)
    for i in range(n_train + n_test):
        T = n_frames if i < n_train or n_frames_test is None else n_frames_test
        gt3d = motion(T, seed + i)
        kp = np.stack([project(c, gt3d.astype(np.float64)) for c in cams]).astype(np.float32)  # (V, T, J, 2)
        centres, sides = crop_boxes(kp)
        affine = heatmap_affines(centres, sides, heatmap_size).astype(np.float32)
        sources, hms = {}, {}

        def add(name, keypoints, sources=sources, hms=hms, affine=affine):
            sources[name] = Source2D(keypoints=keypoints, confidence=np.ones(keypoints.shape[:-1], np.float32))
            params = heatmap_params(gt_modes(keypoints), affine, default_sigma(heatmap_size))
            if heatmaps:
                hms[name] = SourceHeatmaps(mode="params", size=heatmap_size, crop_size=4 * heatmap_size,
                                                affine=affine, params=params)

        add("gt", kp)
        if outlier_view is not None:
            bad = kp.copy()
            hit = rng.random((T, 17)) < outlier_fraction
            # Far off the joint but inside the crop: 35% of the box side away, random direction.
            ang = rng.uniform(0, 2 * np.pi, size=(T, 17))
            shift = 0.35 * sides[outlier_view][:, None, None] * np.stack([np.cos(ang), np.sin(ang)], axis=-1)
            bad[outlier_view] = np.where(hit[..., None], kp[outlier_view] + shift, kp[outlier_view])
            add("outlier", bad)
        split = "train" if i < n_train else "test"
        writer.write_sequence(SequenceData(subject=f"S{i + 1}", action="Walking", subaction=1, gt3d=gt3d,
                                           cameras=cams, fps=50.0, sources=sources, split=split), hms)
    return writer.finish()
