"""dwbench: multi-view 3D human pose from sparse interleaved cameras.

Reproduces DenseWarper (ICLR 2026) and its baselines on one store format, one camera model and one metric
module. The Python surface (imported on first use, so ``import dwbench`` stays light)::

    import dwbench
    seq = next(dwbench.sample_sequences(max_frames=200, subjects=["S9"]))      # real S9 motion and cameras
    kp = dwbench.project_views(seq.cameras, seq.gt3d)                         # (V, T, J, 2) px
    out = dwbench.predict("triangulate", cameras=seq.cameras, keypoints=kp, input="sparse", interval=6)
    print(dwbench.mpjpe_root_relative(out.poses, seq.gt3d[out.frames]).mean())  # mm

``predict`` (any method on arrays), ``Prediction``, ``Camera``, ``project``, ``project_views``, ``RunSpec``,
``make_schedule``, ``open_store``, ``run`` (a whole store, as ``dwbench run``), ``sample_sequences``,
``skeleton``, the metrics (``mpjpe``, ``mpjpe_root_relative``, ``p_mpjpe``, ``n_mpjpe``, ``mpjve``, ``pck``,
``auc``) and ``DwbenchError``.
"""

from __future__ import annotations

from importlib import import_module

__version__ = "0.1.0"

_EXPORTS = {
    "predict": "api", "Prediction": "api",
    "Camera": "geometry.camera", "project": "geometry.camera",
    "RunSpec": "run_spec", "make_schedule": "schedule", "open_store": "data.store", "run": "runner",
    "sample_sequences": "data.sample", "skeleton": "data.specs", "DwbenchError": "errors",
    "mpjpe": "metrics", "mpjpe_root_relative": "metrics", "p_mpjpe": "metrics", "n_mpjpe": "metrics",
    "mpjve": "metrics", "pck": "metrics", "auc": "metrics",
}
__all__ = sorted([*_EXPORTS, "project_views", "__version__"])


def project_views(cameras, points_3d):
    """World joints (T, J, 3) mm seen by each camera: (V, T, J, 2) px with lens distortion."""
    import numpy as np

    from .geometry.camera import project

    return np.stack([project(c, np.asarray(points_3d, dtype=np.float64)) for c in cameras]).astype(np.float32)


def __getattr__(name: str):
    if name in _EXPORTS:
        value = getattr(import_module(f".{_EXPORTS[name]}", __name__), name)
        globals()[name] = value
        return value
    raise AttributeError(f"module 'dwbench' has no attribute {name!r}")


def __dir__():
    return __all__
