"""The in-memory form of one multi-view sequence, between a converter and the store.

Every converter (``dwbench/data/converters/``) yields :class:`SequenceData`; the prepare pipeline adds
2D sources and heatmaps and writes it with :class:`dwbench.data.store.StoreWriter`.
"""

from __future__ import annotations

from dataclasses import dataclass, field

import numpy as np

from ..errors import DwbenchError
from ..geometry.camera import Camera


@dataclass
class Source2D:
    """One 2D source of a sequence.

    Attributes:
        keypoints: (V, T, J, 2) float32 pixels in each view's original image (distorted image coordinates).
        confidence: (V, T, J) float32 in [0, 1] (a synthetic detector's heatmap peak can exceed 1 by a few %
            where two modes overlap, as a real detector's maxval can).
        modes: optional (V, T, J, 2, 4) float32 description of the detector's heatmap as two Gaussian
            modes in the ORIGINAL image: ``[x_px, y_px, sigma_scale, amplitude]`` for the main mode and a
            second mode (amplitude 0 = none). ``sigma_scale`` multiplies the store's base heatmap sigma.
            ``None`` means one clean mode at the keypoint with amplitude 1 (GT-like).
        heatmaps: optional (V, T, J, H, W) float16 heatmaps given as such (e.g. SimpleBaseline output),
            with their ``heatmap_affine``: an array, or a lazy one with ``.shape`` whose ``[v, t0:t1]`` gives
            a block (:class:`dwbench.data.heatmap_import.ImportedHeatmaps`: an import never held whole).
        heatmap_affine: optional (V, T, 2, 3) float32 image px -> heatmap px affine of each crop (only with
            ``heatmaps``; otherwise the prepare pipeline computes the crops).
        attrs: free-form JSON-able attributes (profile name, seed, detector name, ...).
        answer_is_heatmap: the keypoints and confidence are to be read out of the rendered ``modes`` once the
            crops are known (a synthetic detector from version 2 on: its keypoint is the decode of its own
            heatmap, its confidence that heatmap's peak; :func:`dwbench.data.synthetic.read_out`).

    Confidence 0 means "not seen" (a missed detection): every method ignores that joint of that view and frame.
    A NaN keypoint (either coordinate) is a missed detection too: on construction it becomes confidence 0 with
    the finite placeholder (0, 0) px (COCO's convention for a keypoint without a label), so a store never
    holds NaN (:func:`mark_missing`).
    """

    keypoints: np.ndarray
    confidence: np.ndarray
    modes: np.ndarray | None = None
    heatmaps: np.ndarray | None = None
    heatmap_affine: np.ndarray | None = None
    attrs: dict = field(default_factory=dict)
    answer_is_heatmap: bool = False

    def __post_init__(self):
        self.keypoints, self.confidence = mark_missing(self.keypoints, self.confidence)


def mark_missing(keypoints: np.ndarray, confidence: np.ndarray) -> tuple[np.ndarray, np.ndarray]:
    """Missed detections as the store holds them: where a keypoint (*, J, 2) px has a NaN coordinate, confidence
    (*, J) 0 and keypoint (0, 0) px. Arrays without NaN (or whose shapes do not pair up: ``validate`` names
    those) are returned as given, the same objects."""
    kp, cf = np.asarray(keypoints), np.asarray(confidence)
    if kp.dtype.kind != "f" or kp.ndim < 1 or kp.shape[-1] != 2 or kp.shape[:-1] != cf.shape:
        return keypoints, confidence
    missing = np.isnan(kp).any(axis=-1)
    if not missing.any():
        return keypoints, confidence
    kp = np.where(missing[..., None], kp.dtype.type(0), kp)
    cf = np.where(missing, np.zeros((), dtype=cf.dtype if cf.dtype.kind == "f" else np.float32), cf)
    return kp, cf


@dataclass
class SequenceData:
    """One sequence of one subject seen by V cameras.

    Attributes:
        subject: e.g. ``"S9"``.
        action: one of the 15 canonical actions (:func:`dwbench.data.specs.actions`), or a free label for
            datasets without them (MPI-INF-3DHP: ``"Seq1"``...).
        subaction: sub-action number (0 if none).
        gt3d: (T, J, 3) float32, mm, world frame, h36m17 joint order.
        cameras: V cameras (world -> camera, mm, pixels of the original images).
        fps: frame rate in Hz.
        sources: 2D sources by name (``"gt"``, ``"cpn"``, ``"synthetic:sb-like"``, ...).
        split: ``"train"``, ``"test"`` or ``"other"``.
        has_gt3d: False for a recording without 3D ground truth: ``gt3d`` is then all NaN and only gives the
            shape (T, J, 3); nothing is scored against it.
    """

    subject: str
    action: str
    subaction: int
    gt3d: np.ndarray
    cameras: list[Camera]
    fps: float = 50.0
    sources: dict[str, Source2D] = field(default_factory=dict)
    split: str = "other"
    has_gt3d: bool = True

    @property
    def name(self) -> str:
        """Unique key in a store: ``"S9/Walking_1"``."""
        return f"{self.subject}/{self.action}_{self.subaction}"

    @property
    def n_frames(self) -> int:
        return int(self.gt3d.shape[0])

    @property
    def n_views(self) -> int:
        return len(self.cameras)

    def validate(self, where: str = "") -> None:
        """Check shapes and values; raise :class:`DwbenchError` naming the problem."""
        g = np.asarray(self.gt3d)
        ctx = where or self.name
        if g.ndim != 3 or g.shape[2] != 3 or g.shape[0] < 1:
            raise DwbenchError(f"{ctx}: gt3d must be (T, J, 3) with T >= 1, got {g.shape}")
        if not self.has_gt3d:
            if not np.all(np.isnan(g)):
                raise DwbenchError(f"{ctx}: a sequence without ground truth must have gt3d all NaN")
        elif not np.all(np.isfinite(g)):
            raise DwbenchError(f"{ctx}: gt3d has NaN or inf coordinates")
        elif np.abs(g).max() > 1e6:
            raise DwbenchError(f"{ctx}: gt3d has coordinates beyond 1 km ({np.abs(g).max():.3g} mm)")
        if not (np.isfinite(self.fps) and self.fps > 0):
            raise DwbenchError(f"{ctx}: frame rate must be positive, got {self.fps}")
        if self.n_views < 1:
            raise DwbenchError(f"{ctx}: no cameras")
        T, J = g.shape[:2]
        for name, s in self.sources.items():
            kp = np.asarray(s.keypoints)
            if kp.shape != (self.n_views, T, J, 2):
                raise DwbenchError(f"{ctx}: source {name!r} keypoints must be (V={self.n_views}, T={T}, J={J}, 2), "
                                   f"got {kp.shape}")
            if not np.all(np.isfinite(kp)):  # NaN ones were missed detections (Source2D), inf is an error
                raise DwbenchError(f"{ctx}: source {name!r} has infinite keypoints")
            if np.asarray(s.confidence).shape != (self.n_views, T, J):
                raise DwbenchError(f"{ctx}: source {name!r} confidence must be (V, T, J), "
                                   f"got {np.asarray(s.confidence).shape}")
