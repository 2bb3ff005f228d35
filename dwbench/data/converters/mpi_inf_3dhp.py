"""MPI-INF-3DHP (formats.md C): training ``S*/Seq*/annot.mat`` + ``camera.calibration``; test ``TS*/annot_data.mat``.

Training (multi-view): ``annot.mat`` is MATLAB v5 (``scipy.io.loadmat``); ``annot2`` / ``annot3`` are (14, 1)
cells of (F, 56) px / (F, 84) mm **camera frame** arrays, 28 joints. Conventions of this converter:

* views 0, 2, 7, 8 by default (any subset of the calibration's cameras); frames = the shortest selected cell;
* world 3D = ``camera_to_world`` of the first selected view's ``annot3``, mapped 28 -> h36m17
  (``mpi_inf_3dhp28.to_h36m17``); the other views must agree to ``VIEW_TOLERANCE_MM``;
* the dataset's world is y-up; dwbench's is z-up, so world points and cameras are turned by the proper
  rotation ``(x, y, z) -> (x, -z, y)`` (cameras: ``R' = R M^T``, so projections are unchanged);
* ``annot2`` becomes source ``gt2d``; fps 25 (the training videos; a loader comment in formats.md C.6 —
  not in the dataset's own documentation we could read); split ``train``.

Test set (monocular): ``annot_data.mat`` is MATLAB v7.3 = HDF5 (``h5py``): ``annot2`` (F, 1, 17, 2),
``annot3`` (F, 1, 17, 3) camera frame mm, ``valid_frame`` (F, 1), 17 joints in the 3DHP test order
(``mpi_inf_3dhp17.to_h36m17``). There is no calibration: the camera is fitted by least squares from
``u = fx X/Z + cx``, ``v = fy Y/Z + cy`` over the valid frames (as mmpose does), ``R = I``, ``t = 0``, so the
world frame is the camera frame. Each run of consecutive valid frames becomes one sequence (subject ``TS<k>``,
action ``Test``, subaction = run index), because a store's frames must be consecutive. fps 25 for TS1-TS4
and 50 for TS5-TS6 [unconfirmed, formats.md C.6]; image size 2048x2048 (TS1-TS4) / 1920x1080 (TS5-TS6).
"""

from __future__ import annotations

import os
import re
from pathlib import Path

import numpy as np

from ...errors import DwbenchError
from ...geometry.camera import Camera, camera_to_world
from ..sequence import SequenceData
from ..specs import joint_mapping
from .calibration import read_calibration
from .common import check_finite, make_source

TRAIN_FPS = 25.0
TEST_FPS = {"TS1": 25.0, "TS2": 25.0, "TS3": 25.0, "TS4": 25.0, "TS5": 50.0, "TS6": 50.0}
TEST_SIZE = {"TS5": (1920, 1080), "TS6": (1920, 1080)}
DEFAULT_VIEWS = (0, 2, 7, 8)
VIEW_TOLERANCE_MM = 20.0
Y_UP_TO_Z_UP = np.array([[1.0, 0.0, 0.0], [0.0, 0.0, -1.0], [0.0, 1.0, 0.0]])


def rotate_world(cameras: list[Camera], M: np.ndarray) -> list[Camera]:
    """The same cameras after the world is rotated by ``M`` (3, 3) (``X' = M X``): ``R' = R M^T``."""
    return [Camera(K=c.K, R=c.R @ M.T, t=c.t, dist=c.dist, dist_model=c.dist_model, image_size=c.image_size,
                   name=c.name) for c in cameras]


def _cell(mat: dict, key: str, view: int, width: int, path) -> np.ndarray:
    cell = mat[key]
    if cell.dtype != object or cell.ndim != 2 or cell.shape[1] != 1:
        raise DwbenchError(f"{key} must be a (n_cameras, 1) cell array, got {cell.dtype} {cell.shape}", path)
    if view >= cell.shape[0]:
        raise DwbenchError(f"view {view} not in {key} (has {cell.shape[0]} cameras)", path)
    a = np.asarray(cell[view, 0])
    if a.ndim != 2 or a.shape[1] != width:
        n = a.shape[1] if a.ndim == 2 else a.shape
        raise DwbenchError(f"{key}[{view}] has {n} columns, expected {width} (28 joints; no known layout "
                           f"otherwise)", path)
    return check_finite(a, f"{key}[{view}]", path)


def load_train_sequence(seq_dir: str | Path, views=DEFAULT_VIEWS) -> SequenceData:
    """One training sequence ``<root>/S<k>/Seq<n>`` (``annot.mat`` + ``camera.calibration``)."""
    import scipy.io

    seq_dir = Path(seq_dir)
    ann, cal = seq_dir / "annot.mat", seq_dir / "camera.calibration"
    if not ann.is_file():
        raise DwbenchError("annot.mat not found", ann)
    all_cams = read_calibration(cal)
    try:
        mat = scipy.io.loadmat(str(ann))
    except (OSError, ValueError, TypeError, NotImplementedError, IndexError, EOFError,
            scipy.io.matlab.MatReadError) as e:
        # scipy raises a variety of errors on truncated or foreign files (IndexError on a short header)
        raise DwbenchError(f"cannot read MATLAB v5 file ({type(e).__name__}: {e})", ann) from None
    for key in ("annot2", "annot3"):
        if key not in mat:
            raise DwbenchError(f"not an MPI-INF-3DHP annot.mat: no {key!r}", ann)
    views = [int(v) for v in views]
    for v in views:
        if not 0 <= v < len(all_cams):
            raise DwbenchError(f"view {v} has no camera in the calibration file ({len(all_cams)} cameras)", cal)
    a3 = [_cell(mat, "annot3", v, 84, ann) for v in views]
    a2 = [_cell(mat, "annot2", v, 56, ann) for v in views]
    T = min(len(a) for a in a3 + a2)
    to17 = joint_mapping("mpi_inf_3dhp28")
    cams = [all_cams[v] for v in views]
    X_cam = np.stack([a[:T].reshape(T, 28, 3)[:, to17] for a in a3])           # (V, T, 17, 3) mm camera
    kp = np.stack([a[:T].reshape(T, 28, 2)[:, to17] for a in a2])              # (V, T, 17, 2) px
    X_world = np.stack([camera_to_world(X_cam[i], c.R, c.t) for i, c in enumerate(cams)])
    spread = np.abs(X_world - X_world[:1]).max()
    if spread > VIEW_TOLERANCE_MM:
        raise DwbenchError(f"views {views} disagree by {spread:.1f} mm in the world frame "
                           f"(calibration does not match annot.mat?)", seq_dir)
    subject, action = seq_dir.parent.name, seq_dir.name
    return SequenceData(subject=subject, action=action, subaction=0,
                        gt3d=(X_world[0] @ Y_UP_TO_Z_UP.T).astype(np.float32),
                        cameras=rotate_world(cams, Y_UP_TO_Z_UP), fps=TRAIN_FPS, split="train",
                        sources={"gt2d": make_source(kp, np.ones(kp.shape[:-1]), file="annot.mat",
                                                     views=views)})


def fit_intrinsics(uv: np.ndarray, X_cam: np.ndarray) -> np.ndarray:
    """Pinhole K (3, 3) by least squares from 2D (N, 2) px and camera-frame 3D (N, 3): ``u = fx X/Z + cx``."""
    x = X_cam[:, :2] / X_cam[:, 2:3]
    K = np.eye(3)
    for a in range(2):
        A = np.c_[x[:, a], np.ones(len(x))]
        (K[a, a], K[a, 2]), *_ = np.linalg.lstsq(A, uv[:, a], rcond=None)
    return K


def _runs(mask: np.ndarray) -> list[tuple[int, int]]:
    idx = np.flatnonzero(np.diff(np.r_[0, mask.astype(np.int8), 0]))
    return list(zip(idx[::2].tolist(), idx[1::2].tolist()))


def load_test_sequence(ts_dir: str | Path) -> list[SequenceData]:
    """The runs of valid frames of one test sequence ``TS<k>/annot_data.mat`` (single view)."""
    import h5py

    ts_dir = Path(ts_dir)
    path = ts_dir / "annot_data.mat"
    if not path.is_file():
        raise DwbenchError("annot_data.mat not found", path)
    try:
        with h5py.File(path, "r") as f:
            missing = [k for k in ("annot2", "annot3", "valid_frame") if k not in f]
            if missing:
                raise DwbenchError(f"not an MPI-INF-3DHP annot_data.mat: no {', '.join(missing)}", path)
            a2, a3, valid = np.asarray(f["annot2"]), np.asarray(f["annot3"]), np.asarray(f["valid_frame"])
    except OSError as e:
        raise DwbenchError(f"cannot read MATLAB v7.3 (HDF5) file ({e})", path) from None
    F = a3.shape[0]
    if a3.shape[1:] != (1, 17, 3) or a2.shape != (F, 1, 17, 2) or valid.size != F:
        raise DwbenchError(f"annot3 must be (F, 1, 17, 3), annot2 (F, 1, 17, 2), valid_frame (F, 1); got "
                           f"{a3.shape}, {a2.shape}, {valid.shape}", path)
    valid = valid.reshape(F) > 0
    if not valid.any():
        raise DwbenchError("no valid frame", path)
    to17 = joint_mapping("mpi_inf_3dhp17")
    X = check_finite(a3[valid, 0][:, to17], "annot3 (valid frames)", path)
    uv = check_finite(a2[valid, 0][:, to17], "annot2 (valid frames)", path)
    if np.any(X[..., 2] <= 0):
        raise DwbenchError("annot3 has points at or behind the camera (Z <= 0)", path)
    name = ts_dir.name
    cam = Camera(K=fit_intrinsics(uv.reshape(-1, 2), X.reshape(-1, 3)), R=np.eye(3), t=np.zeros(3),
                 image_size=TEST_SIZE.get(name, (2048, 2048)), name=name)
    X_all = a3[:, 0][:, to17]
    uv_all = a2[:, 0][:, to17]
    seqs = []
    for k, (s, end) in enumerate(_runs(valid)):
        kp = uv_all[None, s:end].astype(np.float64)
        seqs.append(SequenceData(subject=name, action="Test", subaction=k, gt3d=X_all[s:end].astype(np.float32),
                                 cameras=[cam], fps=TEST_FPS.get(name, 25.0), split="test",
                                 sources={"gt2d": make_source(kp, np.ones(kp.shape[:-1]), file=path.name,
                                                              first_frame=int(s))}))
    return seqs


def _test_dirs(root: Path) -> list[Path]:
    for sub in ("mpi_inf_3dhp_test_set", "test", "."):
        dirs = sorted(d for d in (root / sub).glob("TS*") if (d / "annot_data.mat").is_file())
        if dirs:
            return dirs
    return []


def load_mpi_inf_3dhp(root: str | os.PathLike, *, views=DEFAULT_VIEWS, test: bool = False,
                      subjects: list[str] | None = None) -> list[SequenceData]:
    """All training sequences ``<root>/S*/Seq*`` (or, with ``test``, the test set ``TS*``) of MPI-INF-3DHP.

    ``subjects`` selects e.g. ``["S1", "S2"]`` or ``["TS1"]``.
    """
    root = Path(root)
    if not root.is_dir():
        raise DwbenchError("MPI-INF-3DHP root directory not found", root)
    if test:
        dirs = _test_dirs(root)
        if not dirs:
            raise DwbenchError("no TS*/annot_data.mat under mpi_inf_3dhp_test_set/, test/ or the root", root)
    else:
        dirs = sorted((d for d in root.glob("S*/Seq*") if (d / "annot.mat").is_file()),
                      key=lambda d: [int(n) for n in re.findall(r"\d+", str(d.relative_to(root)))])
        if not dirs:
            raise DwbenchError("no S*/Seq*/annot.mat under the root", root)
    subj = (lambda d: d.name) if test else (lambda d: d.parent.name)
    have = sorted({subj(d) for d in dirs})
    if subjects is not None:
        bad = [s for s in subjects if s not in have]
        if bad:
            raise DwbenchError(f"subject(s) {', '.join(bad)} not in the data (has: {', '.join(have)})", root)
        dirs = [d for d in dirs if subj(d) in subjects]
    if test:
        return [s for d in dirs for s in load_test_sequence(d)]
    return [load_train_sequence(d, views) for d in dirs]
