"""Self-occlusion of joints by the body, per view: how hidden each joint is from each camera.

The body is approximated by capsules (a bone segment with a radius in mm). A joint is hidden in a view when
the camera's ray to it passes through a capsule *in front of* it. This is what makes a joint hard for a 2D
detector in one view and easy in another at the same instant, so the synthetic detector profiles
(:mod:`dwbench.data.synthetic`) scale their errors and confidences with it.

The test is done in the image: the joint's pixel must lie within the capsule's projected radius of the
projected segment, and the segment point nearest to it (in the image) must be closer to the camera.
Both are softened (logistic ramps) so that occlusion varies smoothly with the pose.
"""

from __future__ import annotations

import numpy as np

from ..errors import DwbenchError
from ..geometry.camera import Camera, world_to_camera


def _sigmoid(x: np.ndarray) -> np.ndarray:
    return 0.5 * (1.0 + np.tanh(0.5 * x))


def capsule_occlusion(uv: np.ndarray, depth_mm: np.ndarray, focal_px: float, capsules, *,
                      softness: float = 0.25, depth_softness_mm: float = 40.0,
                      inside_mm: np.ndarray | None = None) -> np.ndarray:
    """Soft occlusion of every joint by capsules, in one view.

    Args:
        uv: (*, J, 2) joint pixels in the view.
        depth_mm: (*, J) joint depths along the camera's optical axis (camera-frame z, mm).
        focal_px: focal length (px) that turns a radius in mm at depth z into pixels (``r * f / z``).
        capsules: sequence of ``(a, b, radius_mm)``: joint indices of the segment's ends and its radius.
        softness: width of the image-distance ramp as a fraction of the projected radius.
        depth_softness_mm: width of the in-front ramp, mm.
        inside_mm: optional (*, J, C) 3D distance (mm) of each joint to each capsule's axis; a joint inside a
            capsule (distance < radius) is part of that body part and is not occluded by it.

    Returns:
        (*, J) occlusion in [0, 1]: the largest over capsules (0 = visible, 1 = hidden).
    """
    uv = np.asarray(uv, dtype=np.float64)
    z = np.asarray(depth_mm, dtype=np.float64)
    occ = np.zeros(uv.shape[:-1])
    for c, (a, b, radius) in enumerate(capsules):
        pa, pb = uv[..., a:a + 1, :], uv[..., b:b + 1, :]          # (*, 1, 2)
        seg = pb - pa
        length2 = np.maximum(np.sum(seg * seg, axis=-1), 1e-9)      # (*, 1)
        s = np.clip(np.sum((uv - pa) * seg, axis=-1) / length2, 0.0, 1.0)   # (*, J) nearest point parameter
        nearest = pa + s[..., None] * seg
        dist_px = np.linalg.norm(uv - nearest, axis=-1)
        z_seg = (1 - s) * z[..., a:a + 1] + s * z[..., b:b + 1]
        r_px = radius * focal_px / np.maximum(z_seg, 1.0)
        covered = _sigmoid((r_px - dist_px) / np.maximum(softness * r_px, 1e-6))
        behind = _sigmoid((z - z_seg) / depth_softness_mm)
        o = covered * behind
        o[..., [a, b]] = 0.0                                          # a bone never hides its own ends
        if inside_mm is not None:
            o = np.where(inside_mm[..., c] < radius, 0.0, o)
        occ = np.maximum(occ, o)
    return occ


def segment_distance(X: np.ndarray, A: np.ndarray, B: np.ndarray) -> np.ndarray:
    """3D distance of points to segments: ``X`` (*, J, 3), ``A``/``B`` (*, 1, 3) mm -> (*, J) mm."""
    d = B - A
    s = np.clip(np.sum((X - A) * d, axis=-1) / np.maximum(np.sum(d * d, axis=-1), 1e-9), 0.0, 1.0)
    return np.linalg.norm(X - (A + s[..., None] * d), axis=-1)


def self_occlusion(gt3d: np.ndarray, cameras: list[Camera], capsules, *, uv: np.ndarray | None = None,
                   chunk: int = 2048, **kwargs) -> np.ndarray:
    """Self-occlusion of every joint in every view.

    Args:
        gt3d: (T, J, 3) joints, mm, world frame.
        cameras: V cameras.
        capsules: ``(a, b, radius_mm)`` triples (see :func:`capsule_occlusion`).
        uv: optional (V, T, J, 2) pixels of the joints (default: pinhole projection of ``gt3d``).
        chunk: frames per batch (bounds memory).

    Returns:
        (V, T, J) occlusion in [0, 1].
    """
    X = np.asarray(gt3d, dtype=np.float64)
    if X.ndim != 3 or X.shape[-1] != 3:
        raise DwbenchError(f"gt3d must be (T, J, 3), got {X.shape}")
    T, J = X.shape[:2]
    caps = [(int(a), int(b), float(r)) for a, b, r in capsules]
    inside = np.stack([segment_distance(X, X[:, a:a + 1], X[:, b:b + 1]) for a, b, _ in caps], axis=-1)
    out = np.zeros((len(cameras), T, J))
    for v, cam in enumerate(cameras):
        Xc = world_to_camera(X, cam.R, cam.t)
        pix = Xc[..., :2] / Xc[..., 2:3] @ cam.K[:2, :2].T + cam.K[:2, 2] if uv is None else np.asarray(uv[v])
        f = float(np.sqrt(abs(np.linalg.det(cam.K[:2, :2]))))
        for t0 in range(0, T, chunk):
            sl = slice(t0, t0 + chunk)
            out[v, sl] = capsule_occlusion(pix[sl], Xc[sl, :, 2], f, caps, inside_mm=inside[sl], **kwargs)
    return out
