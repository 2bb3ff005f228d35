"""Any method on plain arrays: your own cameras and 2D detections (or heatmaps) in, 3D poses out.

:func:`predict` holds the arrays in memory as a one-sequence store would hold them
(:class:`dwbench.data.arrays.ArraySequence`: the same checks as ``dwbench prepare``, shapes, finiteness, camera
sanity; the same crops and heatmaps as ``build_store(..., heatmaps="params", crop_from="source")``) and writes
nothing to disk. It builds the schedule of the input regime and runs the method exactly as ``dwbench run`` would,
so an array-level result and a CLI result of the same data are the same, bit for bit. Errors are
:class:`dwbench.errors.DwbenchError`, as from the CLI.
"""

from __future__ import annotations

from dataclasses import dataclass
from typing import Any, Sequence

import numpy as np

from .errors import DwbenchError
from .run_spec import RunSpec


@dataclass(frozen=True)
class Prediction:
    """What :func:`predict` returns.

    Attributes:
        frames: (N,) int, the output frames (the schedule's ``output_frames``).
        poses: (N, J, 3) float32, mm, world frame, h36m17 joint order; NaN for a joint the method could not
            estimate (fewer than 2 views saw it).
        schedule: the :class:`dwbench.schedule.Schedule` the method saw (which view captured which frame).
    """

    frames: np.ndarray
    poses: np.ndarray
    schedule: Any


def predict(method: str, *, cameras: Sequence, keypoints: np.ndarray, confidence: np.ndarray | None = None,
            heatmaps: np.ndarray | None = None, heatmap_affine: np.ndarray | None = None, input: str = "sparse",
            interval: int = 1, window: int | None = None, seed: int = 0, fps: float = 50.0,
            checkpoint: str | None = None, heatmap_size: int = 64, **options: Any) -> Prediction:
    """Run ``method`` on one multi-view sequence given as arrays.

    Args:
        method: a registered method (``triangulate``, ``interp-slerp``, ``densewarper``, ...).
        cameras: V :class:`dwbench.Camera` (world -> camera, mm, original-image px), in view order.
        keypoints: (V, T, J, 2) px in each view's original image (h36m17 joints), one row per frame of every
            view: the schedule decides which of them the method may read. NaN marks a missed detection.
        confidence: (V, T, J) in [0, 1] (default 1); 0 marks a missed detection (data_specs/store.md).
        heatmaps: optional (V, T, J, H, H) heatmaps with ``heatmap_affine`` (V, T, 2, 3) image px -> heatmap px;
            without them, heatmap methods read Gaussians rendered at the keypoints in crops around them.
        input, interval, window, seed: the schedule (:class:`dwbench.RunSpec`); fps: the frame rate (Hz).
        checkpoint: a trained model (``dwbench train --out`` folder) for learned methods.
        heatmap_size: H = W of the rendered heatmaps (when ``heatmaps`` is not given).
        options: method options (``weighted=False``, ``ablation="fusion"``, ...).

    Returns:
        :class:`Prediction` (output frames, poses in mm, the schedule).
    """
    from .data.arrays import ArraySequence
    from .geometry.camera import Camera
    from .data.sequence import Source2D
    from .methods import get_method
    from .methods.observations import Observations

    cams = list(cameras)
    if not cams or not all(isinstance(c, Camera) for c in cams):
        raise DwbenchError("cameras must be a list of dwbench.Camera (world -> camera, mm, px)")
    kp = np.asarray(keypoints, dtype=np.float32)
    if kp.ndim != 4 or kp.shape[0] != len(cams) or kp.shape[-1] != 2:
        raise DwbenchError(f"keypoints must be (V, T, J, 2) with V = {len(cams)} cameras, got {kp.shape}")
    V, T, J, _ = kp.shape
    conf = np.ones((V, T, J), np.float32) if confidence is None else np.asarray(confidence, dtype=np.float32)
    if conf.shape != (V, T, J):
        raise DwbenchError(f"confidence must be (V, T, J) = {(V, T, J)}, got {conf.shape}")
    if (heatmaps is None) != (heatmap_affine is None):
        raise DwbenchError("heatmaps and heatmap_affine go together")
    spec = RunSpec(input=input, interval=interval, window=window, seed=seed, source="given")
    src = Source2D(keypoints=kp, confidence=conf, attrs={"kind": "given"},
                   heatmaps=None if heatmaps is None else np.asarray(heatmaps, dtype=np.float16),
                   heatmap_affine=None if heatmap_affine is None else np.asarray(heatmap_affine, np.float32))
    opts = dict(options, **({"checkpoint": checkpoint} if checkpoint is not None else {}))
    m = get_method(method, **opts)
    if spec.input not in m.inputs:
        raise DwbenchError(f"method {method!r} does not take --input {spec.input} (takes: {', '.join(m.inputs)})")
    # no ground truth here: crops come from the 2D given, and the methods never read one
    seq = ArraySequence(subject="S0", action="given", subaction=0, cameras=cams, fps=float(fps),
                        sources={"given": src}, heatmap_size=heatmap_size)
    schedule = spec.schedule(T, V, float(fps))
    poses = np.asarray(m.predict(Observations(seq, "given"), "given", schedule), dtype=np.float32)
    return Prediction(frames=np.asarray(schedule.output_frames), poses=poses, schedule=schedule)
