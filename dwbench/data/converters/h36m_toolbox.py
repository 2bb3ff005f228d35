"""H36M-Toolbox label pickles (formats.md B): ``h36m_train.pkl`` / ``h36m_validation.pkl``.

Each file is a list of dicts, one per (image = subject, action, subaction, camera, frame), with 17 joints
(32-indices ``h36m32.to_h36m17_toolbox``, already in h36m17 order), 3D in the **camera frame, mm**.
``camera_data.pkl`` maps ``(subject, camera 1..4)`` -> ``(R world->camera, T centre mm, f, c, k, p, id)``.

Conventions of this converter:

* sequences are grouped by (subject, action, subaction), views by ``camera_id`` (0..3), frames by
  ``image_id`` (1-based 50 fps frame); frames missing in some camera are dropped (the intersection is kept,
  then its longest equally spaced run, see :func:`longest_uniform_run`);
* world 3D = ``camera_to_world`` of the first view's 3D; ``joints_3d_camera`` (actual subject) is used when
  present, else ``joints_3d`` (the "universal", height-normalised skeleton); the other views must agree to
  ``VIEW_TOLERANCE_MM``, else the cameras and labels do not belong together and DwbenchError is raised;
* cameras from ``camera_data.pkl`` when given, else from each entry's ``camera`` dict; the tangential
  coefficients are reversed into dwbench's ``h36m`` order (``dist = [k1, k2, k3, p[1], p[0]]``);
  image size from the Human3.6M camera table (the pickles do not carry it);
* ``joints_2d`` becomes source ``gt2d`` (confidence 1).
"""

from __future__ import annotations

from collections import defaultdict
from pathlib import Path

import numpy as np

from ...errors import DwbenchError
from ...geometry.camera import Camera, camera_to_world, load_h36m_cameras
from ..sequence import SequenceData
from ..specs import action_from_id, default_split
from .common import check_finite, frames_seen_by_all, load_pickle, make_source

FPS = 50.0
VIEW_TOLERANCE_MM = 5.0
_KEYS = ("joints_2d", "image_id", "subject", "action", "subaction", "camera_id")


def _camera(R, T_centre, f, c, k, p, subject: int, cam_index: int, path) -> Camera:
    size = load_h36m_cameras(f"S{subject}")[cam_index]
    f = np.asarray(f, dtype=np.float64).reshape(2)
    c = np.asarray(c, dtype=np.float64).reshape(2)
    k = np.asarray(k, dtype=np.float64).reshape(3)
    p = np.asarray(p, dtype=np.float64).reshape(2)
    try:
        return Camera.from_centre(K=[[f[0], 0, c[0]], [0, f[1], c[1]], [0, 0, 1]], R=np.asarray(R, dtype=np.float64),
                                  centre=np.asarray(T_centre, dtype=np.float64).reshape(3),
                                  dist=[*k, p[1], p[0]], dist_model="h36m", image_size=size.image_size,
                                  name=size.name)
    except DwbenchError as e:
        raise DwbenchError(f"camera of S{subject} view {cam_index}: {e.message}", path) from None


def load_camera_data(path: str | Path) -> dict[tuple[int, int], Camera]:
    """``camera_data.pkl`` -> {(subject, view 0..3): Camera}."""
    d = load_pickle(path)
    if not isinstance(d, dict) or not d:
        raise DwbenchError("not an H36M-Toolbox camera_data.pkl: expected a dict (subject, camera) -> tuple", path)
    out = {}
    for key, val in d.items():
        if not (isinstance(key, tuple) and len(key) == 2 and isinstance(val, (tuple, list)) and len(val) == 7):
            raise DwbenchError("not an H36M-Toolbox camera_data.pkl: entries must be "
                               "(subject, camera) -> (R, T, f, c, k, p, id)", path)
        R, T, f, c, k, p, _ = val
        out[(int(key[0]), int(key[1]) - 1)] = _camera(R, T, f, c, k, p, int(key[0]), int(key[1]) - 1, path)
    return out


def _entry_camera(e: dict, path) -> Camera:
    c = e["camera"]
    return _camera(c["R"], c["T"], [c["fx"], c["fy"]], [c["cx"], c["cy"]], c["k"], c["p"],
                   int(e["subject"]), int(e["camera_id"]), path)


def load_toolbox(labels: str | Path, cameras: str | Path | None = None, *,
                 subjects: list[str] | None = None) -> list[SequenceData]:
    """Sequences of an H36M-Toolbox label pickle; ``cameras`` is ``camera_data.pkl`` (optional)."""
    path = Path(labels)
    entries = load_pickle(path)
    if not isinstance(entries, list) or not entries or not all(isinstance(e, dict) for e in entries):
        raise DwbenchError("not an H36M-Toolbox label file: expected a non-empty list of dicts", path)
    missing = [k for k in _KEYS if k not in entries[0]]
    if missing or not ("joints_3d" in entries[0] or "joints_3d_camera" in entries[0]):
        raise DwbenchError(f"not an H36M-Toolbox label file: entries lack {', '.join(missing) or 'joints_3d'}", path)
    cams = load_camera_data(cameras) if cameras is not None else None
    key3d = "joints_3d_camera" if "joints_3d_camera" in entries[0] else "joints_3d"
    groups: dict = defaultdict(lambda: defaultdict(dict))
    for e in entries:
        groups[(int(e["subject"]), int(e["action"]), int(e["subaction"]))][int(e["camera_id"])][int(e["image_id"])] = e
    have = sorted({f"S{s}" for s, _, _ in groups})
    if subjects is not None:
        bad = [s for s in subjects if s not in have]
        if bad:
            raise DwbenchError(f"subject(s) {', '.join(bad)} not in the data (has: {', '.join(have)})", path)
    seqs = []
    for (s, a, sa), views in sorted(groups.items()):
        subject = f"S{s}"
        if subjects is not None and subject not in subjects:
            continue
        view_ids, frames, step = frames_seen_by_all(views, f"{subject} action {a} subaction {sa}", path)
        cam_list = []
        for v in view_ids:
            if cams is not None:
                if (s, v) not in cams:
                    raise DwbenchError(f"no camera for {subject} view {v} in the camera file", cameras)
                cam_list.append(cams[(s, v)])
            else:
                if "camera" not in views[v][int(frames[0])]:
                    raise DwbenchError(f"{subject} view {v}: entries have no 'camera' dict; pass camera_data.pkl",
                                       path)
                cam_list.append(_entry_camera(views[v][int(frames[0])], path))
        ctx = f"{subject} action {a} subaction {sa}"
        X_cam = np.stack([[check_finite(views[v][f][key3d], f"{ctx} {key3d}", path).reshape(17, 3)
                           for f in frames] for v in view_ids])                       # (V, T, 17, 3) mm camera
        kp = np.stack([[check_finite(views[v][f]["joints_2d"], f"{ctx} joints_2d", path).reshape(17, 2)
                        for f in frames] for v in view_ids])                          # (V, T, 17, 2) px
        X_world = np.stack([camera_to_world(X_cam[i], c.R, c.t) for i, c in enumerate(cam_list)])
        spread = np.abs(X_world - X_world[:1]).max()
        if spread > VIEW_TOLERANCE_MM:
            raise DwbenchError(f"{ctx}: the views' 3D disagree by {spread:.1f} mm in the world frame "
                               f"(cameras do not match the labels?)", path)
        action = action_from_id(a)
        seqs.append(SequenceData(
            subject=subject, action=action, subaction=sa, gt3d=X_world[0].astype(np.float32), cameras=cam_list,
            fps=FPS / step, split=default_split(subject),
            sources={"gt2d": make_source(kp, np.ones(kp.shape[:-1]), file=path.name,
                                         first_frame=int(frames[0]), frame_step=step)}))
    return seqs
