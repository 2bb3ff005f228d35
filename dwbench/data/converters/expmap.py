"""The Human3.6M exponential-map text release (99 values per frame, 50 Hz) -> 3D joint positions.

Follows ``shared/data/h36m_motion/README.md`` (skeleton and channels in ``data_specs/expmap_skeleton.yaml``):

* root integration (row-vector convention): ``R[t] = Rod(d_rot[t]) @ R[t-1]``,
  ``T[t] = T[t-1] + R[t-1].T @ d_pos[t]``, ``R[-1] = I``, ``T[-1] = 0``;
* forward kinematics: ``R_g[0] = R[t]``, ``R_g[j] = Rod(e_j) @ R_g[parent]``,
  ``p[j] = offset[j] @ R_g[parent] + p[parent]``, ``p[0] = T[t]``;
* y-up -> z-up by ``(x, y, z) -> (x, -z, y)``;
* levelling (:func:`level_and_centre`): the root channels are deltas, so frame 0's tilt w.r.t. gravity is lost.
  We fit the floor plane to the lowest foot/toe joint of every 0.5 s window (least squares, then refit on the
  80 % closest points) and rotate its normal onto +z when it is well constrained (RMS residual <= 10 mm and
  tilt standard error <= 1 deg; method ``floor-fit``); else we use the mean ankle-midpoint -> pelvis direction
  over straight-legged frames (``leg-fallback``); else nothing (``none``). Then z is shifted so the 2nd
  percentile of foot/toe height is 0 and the root's x/y bounding box is centred on (0, 0).
  The heading is left as integrated (it is not the original Human3.6M world heading, which the release lost).
"""

from __future__ import annotations

from functools import lru_cache
from pathlib import Path

import numpy as np

from ...errors import DwbenchError
from ..sequence import SequenceData
from ..specs import default_split, load_yaml, split_action

WINDOW_S = 0.5
MAX_RESIDUAL_MM = 10.0
MAX_TILT_SIGMA_DEG = 1.0


@lru_cache(maxsize=1)
def expmap_skeleton() -> dict:
    """``data_specs/expmap_skeleton.yaml`` with ``parents`` (32,) int and ``offsets`` (32, 3) mm as arrays."""
    d = dict(load_yaml("expmap_skeleton.yaml"))
    d["parents"] = np.asarray(d["parents"], dtype=np.int64)
    d["offsets"] = np.asarray(d["offsets"], dtype=np.float64)
    return d


def rodrigues(e: np.ndarray) -> np.ndarray:
    """Exp-maps (*, 3) (axis * angle, rad) -> rotation matrices (*, 3, 3): ``I + sin(a) K + (1 - cos(a)) K^2``
    with ``K`` the skew matrix of the unit axis (the release's ``expmap2rotmat``)."""
    e = np.asarray(e, dtype=np.float64)
    theta = np.linalg.norm(e, axis=-1, keepdims=True)
    k = e / np.maximum(theta, 1e-12)
    Kx = np.zeros(e.shape[:-1] + (3, 3))
    Kx[..., 0, 1], Kx[..., 0, 2] = -k[..., 2], k[..., 1]
    Kx[..., 1, 0], Kx[..., 1, 2] = k[..., 2], -k[..., 0]
    Kx[..., 2, 0], Kx[..., 2, 1] = -k[..., 1], k[..., 0]
    s, c = np.sin(theta)[..., None], np.cos(theta)[..., None]
    return np.eye(3) + s * Kx + (1 - c) * (Kx @ Kx)


def integrate_root(d_pos: np.ndarray, d_rot: np.ndarray) -> tuple[np.ndarray, np.ndarray]:
    """Root deltas -> absolute root. ``d_pos`` (T, 3) mm, ``d_rot`` (T, 3) exp-map -> R (T, 3, 3), T (T, 3) mm
    in frame 0's root frame (FK y-up). Sequential by nature (a running product of rotations)."""
    dR = rodrigues(d_rot)
    n = len(d_pos)
    R = np.empty((n, 3, 3))
    T = np.empty((n, 3))
    R_prev, T_prev = np.eye(3), np.zeros(3)
    for i in range(n):
        T_prev = T_prev + R_prev.T @ d_pos[i]
        R_prev = dR[i] @ R_prev
        R[i], T[i] = R_prev, T_prev
    return R, T


def forward_kinematics(channels: np.ndarray) -> np.ndarray:
    """Exp-map channels (T, 99) -> 32 joint positions (T, 32, 3), mm, FK frame (y-up), root integrated."""
    sk = expmap_skeleton()
    parents, offsets = sk["parents"], sk["offsets"]
    R_root, T_root = integrate_root(channels[:, 0:3], channels[:, 3:6])
    local = rodrigues(channels[:, 3:].reshape(len(channels), 32, 3))          # (T, 32, 3, 3)
    R_g = np.empty_like(local)
    p = np.empty((len(channels), 32, 3))
    R_g[:, 0], p[:, 0] = R_root, T_root
    for j in range(1, 32):
        q = parents[j]
        R_g[:, j] = local[:, j] @ R_g[:, q]
        p[:, j] = np.einsum("k,tkl->tl", offsets[j], R_g[:, q]) + p[:, q]
    return p


def _rotation_between(a: np.ndarray, b: np.ndarray) -> np.ndarray:
    """The smallest rotation (3, 3) taking unit vector ``a`` (3,) onto unit vector ``b`` (3,)."""
    v = np.cross(a, b)
    s, c = np.linalg.norm(v), float(a @ b)
    if s < 1e-12:
        return np.eye(3) if c > 0 else np.diag([1.0, -1.0, -1.0])
    return rodrigues(v / s * np.arctan2(s, c))


def fit_floor(feet: np.ndarray, fps: float, iterations: int = 3) -> tuple[np.ndarray, float, float] | None:
    """Floor plane from foot/toe joints ``feet`` (T, F, 3) mm, z roughly up.

    Returns (unit normal (3,), RMS residual mm, tilt standard error deg), or None with too few windows.
    The lowest point of each window is re-picked after levelling by the previous estimate, because in a
    tilted frame "lowest" favours the downhill end of a walking path over actual floor contacts.
    """
    w = max(1, int(round(WINDOW_S * fps)))
    n_win = len(feet) // w
    if n_win < 4:
        return None
    win = feet[: n_win * w].reshape(n_win, w * feet.shape[1], 3)
    normal = np.array([0.0, 0.0, 1.0])
    for _ in range(iterations):
        R = _rotation_between(normal, np.array([0.0, 0.0, 1.0]))
        pts = win[np.arange(n_win), np.argmin(win @ R[2], axis=1)]          # lowest point per window
        keep = np.ones(n_win, bool)
        for _ in range(2):                   # fit, then refit on the 80 % best (contacts, not swings)
            A = np.c_[pts[keep, :2], np.ones(keep.sum())]
            coef, *_ = np.linalg.lstsq(A, pts[keep, 2], rcond=None)
            res = pts[:, 2] - np.c_[pts[:, :2], np.ones(n_win)] @ coef
            keep = np.abs(res) <= np.quantile(np.abs(res), 0.8)
        normal = np.array([-coef[0], -coef[1], 1.0])
        normal /= np.linalg.norm(normal)
    A = np.c_[pts[keep, :2], np.ones(keep.sum())]
    # residuals measured along the normal (the vertical residual overstates them on a tilted plane)
    rms = float(np.sqrt(np.mean(res[keep] ** 2)) * normal[2])
    cov = np.linalg.pinv(A.T @ A) * max(rms, 1e-3) ** 2
    tilt_sigma = float(np.degrees(np.arctan(np.sqrt(cov[0, 0] + cov[1, 1]))))
    return normal, rms, tilt_sigma


def _leg_up(p32: np.ndarray) -> np.ndarray | None:
    """Mean ankle-midpoint -> pelvis direction over frames with both knees straight (> 170 deg), or None."""
    def knee_angle(h, k, a):
        u, v = p32[:, h] - p32[:, k], p32[:, a] - p32[:, k]
        cos = np.sum(u * v, -1) / (np.linalg.norm(u, axis=-1) * np.linalg.norm(v, axis=-1))
        return np.degrees(np.arccos(np.clip(cos, -1, 1)))
    straight = (knee_angle(1, 2, 3) > 170) & (knee_angle(6, 7, 8) > 170)
    if straight.sum() < 25:
        return None
    d = p32[straight, 0] - 0.5 * (p32[straight, 3] + p32[straight, 8])
    up = (d / np.linalg.norm(d, axis=-1, keepdims=True)).mean(0)
    return up / np.linalg.norm(up)


def level_and_centre(p32: np.ndarray, fps: float) -> tuple[np.ndarray, str]:
    """Level (floor-fit / leg-fallback / none, see module doc), put the floor at z = 0 and centre the root's
    x/y bounding box. ``p32`` (T, 32, 3) mm z-up -> ((T, 32, 3) mm, method)."""
    feet = p32[:, expmap_skeleton()["foot_joints"]]
    fit = fit_floor(feet, fps)
    up, method = None, "none"
    if fit is not None and fit[1] <= MAX_RESIDUAL_MM and fit[2] <= MAX_TILT_SIGMA_DEG:
        up, method = fit[0], "floor-fit"
    else:
        up = _leg_up(p32)
        method = "leg-fallback" if up is not None else "none"
    if up is not None:
        p32 = p32 @ _rotation_between(up, np.array([0.0, 0.0, 1.0])).T
    p32 = p32.copy()
    p32[..., 2] -= np.percentile(p32[:, expmap_skeleton()["foot_joints"], 2], 2)
    root = p32[:, 0, :2]
    p32[..., :2] -= 0.5 * (root.min(0) + root.max(0))
    return p32, method


def read_expmap(path: str | Path) -> np.ndarray:
    """One exp-map text file -> channels (T, 99) float64."""
    path = Path(path)
    if not path.is_file():
        raise DwbenchError("file not found", path)
    try:
        rows = [line.split(",") for line in path.read_text().splitlines() if line.strip()]
        arr = np.array(rows, dtype=np.float64)
    except (ValueError, UnicodeDecodeError) as e:
        raise DwbenchError(f"not an exp-map file: rows must be 99 comma-separated numbers ({e})", path) from None
    n = expmap_skeleton()["channels"]["n_values"]
    if arr.ndim != 2 or arr.shape[1] != n or len(arr) == 0:
        raise DwbenchError(f"not an exp-map file: expected {n} values per frame, got shape {arr.shape}", path)
    if not np.all(np.isfinite(arr)):
        raise DwbenchError("exp-map file has NaN or inf values", path)
    return arr


def expmap_to_h36m17(channels: np.ndarray, fps: float = 50.0) -> tuple[np.ndarray, str]:
    """Channels (T, 99) -> (h36m17 joints (T, 17, 3) mm, z-up world, levelled and centred; levelling method)."""
    sk = expmap_skeleton()
    p = forward_kinematics(channels) @ np.asarray(sk["y_up_to_z_up"], dtype=np.float64).T
    p, method = level_and_centre(p, fps)
    return p[:, sk["to_h36m17"]], method


def load_expmap_dir(root: str | Path, *, subjects: list[str] | None = None) -> list[SequenceData]:
    """Every ``<root>/S*/<action>_<n>.txt`` (the DMGNN layout) or ``<root>/S*_<action>_<n>.txt`` file, as
    sequences with the subject's real Human3.6M cameras and no 2D source (the prepare pipeline projects GT)."""
    from ...geometry.camera import load_h36m_cameras

    root = Path(root)
    if not root.is_dir():
        raise DwbenchError("exp-map directory not found", root)
    files = []
    for f in sorted(root.glob("S*/*.txt")):
        files.append((f.parent.name, f.stem, f))
    for f in sorted(root.glob("S*_*.txt")):
        subject, stem = f.stem.split("_", 1)
        files.append((subject, stem, f))
    if not files:
        raise DwbenchError("no exp-map files (S*/<action>_<n>.txt or S*_<action>_<n>.txt)", root)
    have = sorted({s for s, _, _ in files})
    if subjects is not None:
        bad = [s for s in subjects if s not in have]
        if bad:
            raise DwbenchError(f"subject(s) {', '.join(bad)} not in the data (has: {', '.join(have)})", root)
    fps = float(expmap_skeleton()["fps"])
    seqs = []
    for subject, stem, f in files:
        if subjects is not None and subject not in subjects:
            continue
        action, sub = split_action(stem)
        X, _ = expmap_to_h36m17(read_expmap(f), fps)
        seqs.append(SequenceData(subject=subject, action=action, subaction=sub, gt3d=X.astype(np.float32),
                                 cameras=load_h36m_cameras(subject), fps=fps, split=default_split(subject)))
    return seqs
