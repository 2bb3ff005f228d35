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

from pathlib import Path

import numpy as np

from ...errors import DwbenchError
from ...geometry.camera import Camera, project, world_to_camera
from ..specs import load_json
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


def _outside_fraction(Y: np.ndarray, cameras: list[Camera], margin_px: float = 0.0) -> tuple[float, str]:
    """Largest fraction of frames of ``Y`` (T, J, 3) world mm with a joint behind a camera or outside its image
    (shrunk by ``margin_px``), and that camera's name."""
    worst, name = 0.0, ""
    for c in cameras:
        behind = world_to_camera(Y, c.R, c.t)[..., 2] <= 0
        uv = project(c, Y)
        w, h = c.image_size
        m = margin_px
        outside = behind | (uv[..., 0] < m) | (uv[..., 0] > w - 1 - m) | (uv[..., 1] < m) | (uv[..., 1] > h - 1 - m)
        frac = float(outside.any(-1).mean())
        if frac > worst:
            worst, name = frac, c.name
    return worst, name


def fit_in_view(X: np.ndarray, cameras: list[Camera], up: np.ndarray = np.array([0.0, 0.0, 1.0]),
                margin_px: float = 8.0, yaws_deg=tuple(range(0, 360, 30)),
                shifts_mm=(0.0, 250.0, 500.0, 750.0, 1000.0, 1500.0)) -> tuple[np.ndarray, dict]:
    """The first rigid placement (yaw about ``up`` through the motion's centre, then a shift in the floor
    plane) that keeps every joint of ``X`` (T, J, 3) world mm inside every image with ``margin_px`` to spare.

    Candidates are tried in a fixed order (no shift and no yaw first, then growing shifts on an 8-direction
    ring, each with every yaw), so the result is deterministic and the motion is moved as little as needed.
    Returns the placed motion (T, J, 3) float32 and ``{"yaw_deg", "shift_mm"}``; raises DwbenchError if no
    candidate fits (the motion's path is larger than what all cameras see).
    """
    X = np.asarray(X, dtype=np.float64)
    up = up / np.linalg.norm(up)
    centre = X[:, 0].mean(0)
    e1 = np.cross(up, [1.0, 0.0, 0.0] if abs(up[0]) < 0.9 else [0.0, 1.0, 0.0])
    e1 /= np.linalg.norm(e1)
    e2 = np.cross(up, e1)
    probe = X[:: max(1, len(X) // 200)]  # a cheap first check on ~200 frames
    worst = (1.0, "")
    for shift in shifts_mm:
        directions = [0.0] if shift == 0 else np.arange(0, 360, 45)
        for d in directions:
            offset = shift * (np.cos(np.radians(d)) * e1 + np.sin(np.radians(d)) * e2)
            for yaw in yaws_deg:
                R = _rotation_about(up, np.radians(yaw))
                def place(A, R=R, offset=offset):
                    return (A - centre) @ R.T + centre + offset
                frac, name = _outside_fraction(place(probe), cameras, margin_px)
                if frac > 0:
                    worst = min(worst, (frac, name))
                    continue
                Y = place(X)
                frac, name = _outside_fraction(Y, cameras, margin_px)
                if frac == 0:
                    return Y.astype(np.float32), {"yaw_deg": float(yaw), "shift_mm": offset.tolist()}
                worst = min(worst, (frac, name))
    raise DwbenchError(f"the motion does not fit this rig: at best {worst[0]:.0%} of frames leave the image of "
                       f"camera {worst[1]!r} (tried yaws and shifts up to {max(shifts_mm):.0f} mm)")


def _rotation_about(axis: np.ndarray, angle: float) -> np.ndarray:
    """Rodrigues rotation matrix (3, 3) about unit ``axis`` by ``angle`` rad."""
    k = np.array([[0.0, -axis[2], axis[1]], [axis[2], 0.0, -axis[0]], [-axis[1], axis[0], 0.0]])
    return np.eye(3) + np.sin(angle) * k + (1 - np.cos(angle)) * k @ k


def place_in_rig(gt3d_sequences: list[np.ndarray], cameras: list[Camera]) -> list[np.ndarray]:
    """Each z-up motion (T, J, 3) mm (floor at z = 0, root = joint 0) moved into the rig's world frame.

    The motion's root path is centred on the floor point below the rig centre, turned so its up matches the
    rig's, then :func:`fit_in_view` finds the smallest yaw/shift that keeps the person in every image.
    Returns a list of (T, J, 3) float32 mm arrays; raises DwbenchError if no placement fits.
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
        try:
            Y, _ = fit_in_view(Y, cameras, up=up, margin_px=0.0)
        except DwbenchError as e:
            raise DwbenchError(f"motion sequence {i}: {e}") from None
        out.append(Y)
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
        doc = load_json("mpi_inf_3dhp_cameras.json")
        return rotate_world([Camera.from_dict(d) for d in doc["cameras"]], Y_UP_TO_Z_UP)
    path = Path(name_or_path)
    if not path.is_file():
        raise DwbenchError(f"rig must be one of {', '.join(RIGS)} or a camera.calibration file", path)
    return read_calibration(path)
