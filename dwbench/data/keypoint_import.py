"""A researcher's own 2D keypoints as a 2D source of ``dwbench prepare`` (``--source keypoints:PATH``).

The twin of the heatmap import (:mod:`dwbench.data.heatmap_import`, whose file locating and checks it shares:
:func:`~dwbench.data.heatmap_import.open_sequence`); the format is ``data_specs/heatmaps.md``, section
"Keypoints instead of heatmaps". Per sequence: ``keypoints`` (V, T, J, 2) px in the original images,
optionally ``confidence`` (V, T, J) in [0, 1] (default 1), the channel names ``joints`` (joined to h36m17 by
name, :func:`dwbench.data.joints.map_keypoints`) and optionally ``frames`` (T,). A NaN keypoint is a joint not
seen: confidence 0 (the store's rule, ``data_specs/store.md``). The store renders this source's heatmaps from the
keypoints as it does for any keypoint source.

Or, in a folder import, a sequence is a folder of one detector JSON file per view (same section,
"Detector JSON files"): ``<sequence>/<view>.json`` with ``<view>`` the 0-based view index or the camera's name,
each a COCO results list or an mmpose inferencer file read by :func:`dwbench.data.converters.detections.read_detections`
(COCO-17 channels, the highest-scoring person of a frame). A JSON frame id is the sequence's frame (0..T-1); a
frame without a detection has confidence 0 and NaN keypoints. One view's file is read at a time, so memory holds
one sequence's (V, T, 17) arrays and one parsed file.
"""

from __future__ import annotations

from pathlib import Path

import numpy as np

from ..errors import DwbenchError
from .heatmap_import import SUFFIXES, open_sequence
from .joints import map_keypoints

JSON_SUFFIX = ".json"


def imported_keypoints(path: str | Path, seq_name: str, n_views: int, n_frames: int,
                       cameras=None) -> tuple[np.ndarray, np.ndarray]:
    """The h36m17 keypoints of sequence ``seq_name`` in the import at ``path``.

    Args:
        path: the import (one .h5/.hdf5 with a group per sequence, a folder of per-sequence files or of
            per-sequence folders of per-view JSON files, one .npz).
        seq_name: the sequence (``"S9/Walking_1"``).
        n_views, n_frames: V and T of the sequence as the converter yields it.
        cameras: the sequence's V cameras (:class:`dwbench.geometry.camera.Camera`), whose ``name`` may name a
            view's JSON file; None: views are named by index only.

    Returns:
        keypoints (V, T, 17, 2) float32 px in each view's original image, NaN where a joint (or a source of a
        derived one) was not seen, and confidence (V, T, 17) float32 in [0, 1], 0 there. A derived joint is the
        midpoint of its sources with the lower of their confidences.
    """
    folder = json_folder(Path(path), seq_name)
    if folder is not None:
        cam_names = None if cameras is None else [str(getattr(c, "name", "") or "") for c in cameras]
        return json_keypoints(folder, seq_name, n_views, n_frames, cam_names)
    r, names, rows = open_sequence(path, seq_name, n_views, n_frames, main="keypoints",
                                   layout="(V, T, J, 2)")
    where = seq_name
    V, T_file, J, two = r.shape
    if two != 2:
        raise DwbenchError(f"{where}: keypoints must be (V, T, J, 2) px (x, y), got {r.shape}", r.path)
    kp = np.asarray(r.small("keypoints"), dtype=np.float64)[:, rows]
    if np.isinf(kp).any():
        raise DwbenchError(f"{where}: keypoints have inf values (NaN marks a joint not seen)", r.path)
    conf = r.small("confidence")
    if conf is None:
        conf = np.ones(kp.shape[:-1])
    else:
        conf = np.asarray(conf)
        if conf.dtype.kind not in "iuf" or conf.shape != (V, T_file, J):
            raise DwbenchError(f"{where}: confidence must be (V={V}, T={T_file}, J={J}) numbers like the "
                               f"keypoints, got {conf.dtype} {conf.shape}", r.path)
        conf = conf[:, rows].astype(np.float64)
    seen = ~np.isnan(kp).any(axis=-1)
    if not np.all(np.isfinite(conf[seen])) or np.any(conf[seen] < 0):
        raise DwbenchError(f"{where}: confidence of a seen keypoint must be a number in [0, 1] (NaN, inf or "
                           f"negative values found)", r.path)
    # above 1 is clipped as the heatmap import clips a peak: some detectors' scores exceed 1 slightly
    conf = np.where(seen, np.clip(np.nan_to_num(conf), 0, 1), 0.0)
    kp17, conf17 = map_keypoints(kp, conf, names)
    return kp17.astype(np.float32), conf17.astype(np.float32)


# -- a sequence as a folder of per-view detector JSON files ----------------------------------------------------

def json_folder(path: Path, seq_name: str) -> Path | None:
    """The folder of per-view JSON files of ``seq_name`` in the import folder ``path`` (``path/S9/Walking_1/`` or
    flat ``path/S9__Walking_1/``), or None where the sequence is an array file or ``path`` is a file.

    Raises:
        DwbenchError where both a folder and an array file (or both folder spellings) exist for the sequence, or
        neither does.
    """
    if not path.is_dir():
        return None
    subject, _, rest = seq_name.partition("/")
    stems = (Path(subject) / rest, Path(f"{subject}__{rest}"))
    dirs = [path / s for s in stems if (path / s).is_dir()]
    files = [path / s.with_name(s.name + x) for s in stems for x in SUFFIXES
             if (path / s.with_name(s.name + x)).is_file()]
    found = [*dirs, *files]
    if len(found) > 1:
        shown = " and ".join(f"{p.relative_to(path)}{'/' if p.is_dir() else ''}" for p in found[:3])
        raise DwbenchError(f"{seq_name}: {shown} both give this sequence; keep one", path)
    if not found:
        raise DwbenchError(f"no file or folder for sequence {seq_name} (looked for {stems[0]}.h5/.hdf5/.npz, "
                           f"{stems[1]}.h5/.hdf5/.npz and the folders {stems[0]}/ or {stems[1]}/ of per-view "
                           f".json files; names as `dwbench inspect STORE --sequences` prints them)", path)
    return dirs[0] if dirs else None


def view_files(folder: Path, seq_name: str, n_views: int, cameras: list[str] | None = None) -> list[Path]:
    """The JSON file of each view (V,) in a sequence folder, every file named one way: ``<v>.json`` (v the 0-based
    view index in the store's camera order) or ``<camera name>.json``. Files with other suffixes are ignored.

    Args:
        folder: the sequence's folder.
        seq_name: the sequence, named in refusals.
        n_views: V.
        cameras: the V camera names (store order), or None; an empty or repeated name names no file.

    Raises:
        DwbenchError naming the file: a JSON file that names no view, a folder that mixes indices and camera
        names or whose names are both and disagree (cameras named like other views' indices), two files for
        one view, a view without a file.
    """
    names = (list(cameras or []) + [""] * n_views)[:n_views]
    by_index = {str(v): v for v in range(n_views)}
    by_camera = {n: v for v, n in enumerate(names) if n and names.count(n) == 1}
    files: dict[str, Path] = {}
    for f in sorted(p for p in folder.iterdir() if p.suffix.lower() == JSON_SUFFIX and p.is_file()):
        stem = f.name[:-len(JSON_SUFFIX)]
        if stem not in by_index and stem not in by_camera:
            known = f" or <camera name>.json ({', '.join(by_camera)})" if by_camera else ""
            raise DwbenchError(f"{seq_name}: {f.name} names no view: a view's file is <view index "
                               f"0..{n_views - 1}>.json{known}", f)
        if stem in files:
            raise DwbenchError(f"{seq_name}: {files[stem].name} and {f.name} are both view {stem}; keep one", f)
        files[stem] = f
    if all(s in by_index for s in files) and all(s in by_camera for s in files):
        clash = [s for s in files if by_index[s] != by_camera[s]]
        if clash:
            s = clash[0]
            raise DwbenchError(f"{seq_name}: {files[s].name} is ambiguous: view {by_index[s]} by index, view "
                               f"{by_camera[s]} by camera name", files[s])
    if all(s in by_index for s in files):
        view_of, how = by_index, "index"
    elif all(s in by_camera for s in files):
        view_of, how = by_camera, "camera name"
    else:
        a = next(s for s in files if s not in by_camera)
        b = next(s for s in files if s not in by_index)
        raise DwbenchError(f"{seq_name}: {files[a].name} names a view by index and {files[b].name} by camera "
                           f"name; name every view's file one way", folder)
    of_view = {view_of[s]: f for s, f in files.items()}       # one view per name in either way
    for v in range(n_views):
        if v not in of_view:
            want = f"{v}.json" if how == "index" else f"{names[v]}.json" if names[v] in by_camera else \
                f"a file named by camera, but camera {v} has no name of its own"
            raise DwbenchError(f"{seq_name}: no JSON file for view {v} of {n_views} (looked for {want}: this "
                               f"folder names views by {how})", folder)
    return [of_view[v] for v in range(n_views)]


def json_keypoints(folder: Path, seq_name: str, n_views: int, n_frames: int,
                   cameras: list[str] | None = None) -> tuple[np.ndarray, np.ndarray]:
    """The h36m17 keypoints of a sequence given as a folder of per-view detector JSON files.

    Args:
        folder: the sequence's folder (:func:`view_files` names its files).
        seq_name: the sequence, named in refusals.
        n_views, n_frames: V and T of the sequence.
        cameras: the V camera names (store order), or None.

    Returns:
        keypoints (V, T, 17, 2) float32 px in each view's original image and confidence (V, T, 17) float32 in
        [0, 1]: a frame with a detection (its highest-scoring person) has the detector's keypoints joined to
        h36m17 (:func:`dwbench.data.joints.map_keypoints`, COCO-17 -> derived pelvis, thorax, spine, head); a
        frame without one has NaN keypoints and confidence 0.

    Raises:
        DwbenchError naming the file: what :func:`~dwbench.data.converters.detections.read_detections` refuses
        (wrong joint count, NaN values, not a known format), a frame id that is not a whole number in
        0..T-1 or that the file lists twice.
    """
    from .converters.detections import read_detections

    files = view_files(folder, seq_name, n_views, cameras)
    kp = np.full((n_views, n_frames, 17, 2), np.nan, np.float32)
    conf = np.zeros((n_views, n_frames, 17), np.float32)
    for v, f in enumerate(files):
        det = read_detections(f, timing="frame", allow_empty=True)[0]
        frames = _json_frames(det.keys, n_frames, seq_name, f)
        try:
            k17, c17 = map_keypoints(det.keypoints, det.confidence, det.names)
        except DwbenchError as e:
            raise DwbenchError(f"{seq_name}: {e.message}", f) from None
        kp[v, frames] = k17
        conf[v, frames] = np.clip(c17, 0, 1)
    return kp, conf


def _json_frames(keys: np.ndarray, n_frames: int, seq_name: str, path: Path) -> np.ndarray:
    """The sequence frame (N,) int64 of each detection of one view: its frame id, a whole number in 0..T-1 that
    the file lists once."""
    f = np.rint(keys).astype(np.int64)
    bad = np.flatnonzero((f != keys) | (f < 0) | (f >= n_frames))
    if bad.size:
        raise DwbenchError(f"{seq_name}: frame id {keys[bad[0]]:g} is not a frame of the sequence (its {n_frames} "
                           f"frames are 0..{n_frames - 1}, `dwbench inspect STORE --sequences`)", path)
    uniq, count = np.unique(f, return_counts=True)
    if np.any(count > 1):
        raise DwbenchError(f"{seq_name}: frame id {uniq[count > 1][0]} is listed twice", path)
    return f
