"""Placing z-up motion (e.g. the exp-map release) in a camera rig, for ``dwbench prepare motion --rig``.

The rig's frame is estimated from the cameras alone, so any calibration works:

* centre: the point nearest (least squares) to all optical axes, where the cameras look;
* up: the mean of the cameras' ``-y`` axes in the world (image "up"; rigs are mounted roughly upright);
* floor: ``CAMERA_HEIGHT_MM`` below the cameras' mean height along up. 1400 mm is the mean height of the
  MPI-INF-3DHP chest-height cameras 0, 2, 7, 8 above its floor (1166-1535 mm); Human3.6M's cameras hang at
  1.56-1.63 m, so there the floor is estimated ~0.2 m too high — use the real per-subject H36M world instead.

:func:`place_in_rig` rotates each sequence's +z onto that up, puts its floor (z = 0) on the rig's floor and
centres its root x/y bounding box below the rig centre, then checks every joint projects inside every image.
"""

from __future__ import annotations

import json
from pathlib import Path

import numpy as np

from ...errors import DwbenchError
from ...geometry.camera import Camera, data_specs_dir, project, world_to_camera
from .expmap import _rotation_between

CAMERA_HEIGHT_MM = 1400.0
RIGS = ("h36m", "3dhp")


def rig_frame(cameras: list[Camera]) -> tuple[np.ndarray, np.ndarray, float]:
    """(centre (3,) world mm, unit up (3,), floor height along up, mm) of a rig of >= 2 cameras."""
    if len(cameras) < 2:
        raise DwbenchError(f"a rig needs at least 2 cameras, got {len(cameras)}")
    C = np.stack([c.centre for c in cameras])                                  # (V, 3)
    d = np.stack([c.R[2] for c in cameras])                                    # optical axes in world, (V, 3)
    P = np.eye(3) - d[:, :, None] * d[:, None, :]                              # projectors orthogonal to axes
    A, b = P.sum(0), np.einsum("vij,vj->i", P, C)
    if np.linalg.cond(A) > 1e8:
        raise DwbenchError("the cameras' optical axes are parallel: no point they all look at")
    centre = np.linalg.solve(A, b)
    up = -np.stack([c.R[1] for c in cameras]).mean(0)
    if np.linalg.norm(up) < 0.5:
        raise DwbenchError("the cameras do not agree on an up direction (their image y axes cancel out)")
    up /= np.linalg.norm(up)
    return centre, up, float((C @ up).mean() - CAMERA_HEIGHT_MM)


def place_in_rig(gt3d_sequences: list[np.ndarray], cameras: list[Camera]) -> list[np.ndarray]:
    """Each z-up motion (T, J, 3) mm (floor at z = 0, root = joint 0) moved into the rig's world frame.

    Returns a list of (T, J, 3) float32 mm arrays; raises DwbenchError if some joint of some frame falls
    outside an image or behind a camera.
    """
    centre, up, floor = rig_frame(cameras)
    M = _rotation_between(np.array([0.0, 0.0, 1.0]), up)
    base = centre - (centre @ up - floor) * up                                 # the centre's foot on the floor
    out = []
    for i, X in enumerate(gt3d_sequences):
        X = np.asarray(X, dtype=np.float64)
        if X.ndim != 3 or X.shape[-1] != 3 or not np.all(np.isfinite(X)):
            raise DwbenchError(f"motion sequence {i}: must be finite (T, J, 3), got {X.shape}")
        root = X[:, 0, :2]
        shift = np.r_[0.5 * (root.min(0) + root.max(0)), 0.0]
        Y = (X - shift) @ M.T + base
        for c in cameras:
            behind = world_to_camera(Y, c.R, c.t)[..., 2] <= 0
            uv = project(c, Y)
            w, h = c.image_size
            outside = behind | (uv[..., 0] < 0) | (uv[..., 0] > w - 1) | (uv[..., 1] < 0) | (uv[..., 1] > h - 1)
            if outside.any():
                raise DwbenchError(f"motion sequence {i}: {outside.any(-1).mean():.0%} of frames leave the image "
                                   f"of camera {c.name!r} (the motion does not fit this rig)")
        out.append(Y.astype(np.float32))
    return out


def load_rig(name_or_path: str | Path, subject: str | None = None) -> list[Camera]:
    """Cameras of a rig: ``"h36m"`` (the real cameras of ``subject``), ``"3dhp"`` (MPI-INF-3DHP cameras
    0, 2, 7, 8, ``data_specs/mpi_inf_3dhp_cameras.json``, world turned z-up) or a ``camera.calibration`` path."""
    from ...geometry.camera import load_h36m_cameras
    from .calibration import read_calibration
    from .mpi_inf_3dhp import Y_UP_TO_Z_UP, rotate_world

    if str(name_or_path) == "h36m":
        if subject is None:
            raise DwbenchError("rig 'h36m' has per-subject cameras: give a subject")
        return load_h36m_cameras(subject)
    if str(name_or_path) == "3dhp":
        spec = json.loads((data_specs_dir() / "mpi_inf_3dhp_cameras.json").read_text())
        return rotate_world([Camera.from_dict(d) for d in spec["cameras"]], Y_UP_TO_Z_UP)
    path = Path(name_or_path)
    if not path.is_file():
        raise DwbenchError(f"rig must be one of {', '.join(RIGS)} or a camera.calibration file", path)
    return read_calibration(path)
