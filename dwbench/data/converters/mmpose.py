"""mmpose's Human3.6M annotation files (``preprocess_h36m.py`` output, ``*_h36m_body3d.npz``) + ``cameras.pkl``.

npz keys: ``imgname`` (N,) ``S1/S1_Directions_1.54138969/S1_Directions_1.54138969_000001.jpg``, ``center``,
``scale``, ``part`` (N, 17, 3) px + visibility (distorted image coordinates), ``S`` (N, 17, 4) **camera frame,
metres** + visibility. ``cameras.pkl``: {(subject, camera id): {R camera->world, T centre metres, f, c, k, p
(H36M metadata order), w, h}} (see ``shared/fixtures/mmpose/README.md``).

Conventions of this converter:

* entries are grouped by (subject, sequence name) into sequences, by camera id into views (sorted by id, the
  standard Human3.6M order) and by the 1-based frame number of ``imgname``; frames missing in some camera are
  dropped (intersection, then the longest equally spaced run); fps = 50 / frame step (10 for mmpose's default
  ``--sample-rate 5``);
* world 3D = ``R @ S + T`` of the first view, in mm; the other views must agree to ``VIEW_TOLERANCE_MM``;
* ``part`` becomes source ``gt2d`` with its visibility as confidence;
* ``dist = [k1, k2, k3, p[1], p[0]]`` (dwbench's ``h36m`` order is VideoPose3D's, the reverse of ``p``).
"""

from __future__ import annotations

import re
from collections import defaultdict
from pathlib import Path

import numpy as np

from ...errors import DwbenchError
from ...geometry.camera import Camera, camera_to_world
from ..sequence import SequenceData
from ..specs import default_split, split_action
from .common import check_finite, frames_seen_by_all, load_npz, load_pickle, make_source

FPS = 50.0
VIEW_TOLERANCE_MM = 5.0
_IMGNAME = re.compile(r"(?:.*/)?(S\d+)_(.+)\.(\d+)_(\d+)\.\w+$")


def parse_imgname(name: str) -> tuple[str, str, str, int]:
    """``"S1/S1_Directions_1.54138969/S1_Directions_1.54138969_000001.jpg"`` ->
    ``("S1", "Directions_1", "54138969", 1)`` (subject, sequence, camera id, 1-based frame)."""
    m = _IMGNAME.match(str(name))
    if not m:
        raise DwbenchError(f"image name {name!r} is not <subject>/<subject>_<sequence>.<camera>/..._<frame>.jpg")
    return m.group(1), m.group(2), m.group(3), int(m.group(4))


def camera_from_mmpose(d: dict, name: str, path) -> Camera:
    """One ``cameras.pkl`` entry (R camera->world, T centre metres) -> :class:`Camera` (world->camera, mm)."""
    try:
        R_c2w = np.asarray(d["R"], dtype=np.float64)
        T = np.asarray(d["T"], dtype=np.float64).reshape(3) * 1000.0
        f = np.asarray(d["f"], dtype=np.float64).reshape(2)
        c = np.asarray(d["c"], dtype=np.float64).reshape(2)
        k = np.asarray(d.get("k", np.zeros(3)), dtype=np.float64).reshape(3)
        p = np.asarray(d.get("p", np.zeros(2)), dtype=np.float64).reshape(2)
        size = (int(d["w"]), int(d["h"]))
    except (KeyError, TypeError, ValueError) as e:
        raise DwbenchError(f"camera {name}: not an mmpose camera dict ({type(e).__name__}: {e})", path) from None
    try:
        return Camera.from_centre(K=[[f[0], 0, c[0]], [0, f[1], c[1]], [0, 0, 1]], R=R_c2w.T, centre=T,
                                  dist=[*k, p[1], p[0]], dist_model="h36m", image_size=size, name=name)
    except DwbenchError as e:
        raise DwbenchError(e.message, path) from None


def load_mmpose_h36m(npz: str | Path, cameras: str | Path, *, subjects: list[str] | None = None
                     ) -> list[SequenceData]:
    """Sequences of an mmpose Human3.6M ``.npz`` with the cameras of ``cameras.pkl``."""
    path, cpath = Path(npz), Path(cameras)
    z = load_npz(path)
    for key in ("imgname", "part", "S"):
        if key not in z:
            raise DwbenchError(f"not an mmpose Human3.6M file: no {key!r} key (has {', '.join(z)})", path)
    N = len(z["imgname"])
    if z["S"].shape[1:] != (17, 4) or z["part"].shape[1:] != (17, 3) or len(z["S"]) != N or len(z["part"]) != N:
        raise DwbenchError(f"S must be (N, 17, 4) and part (N, 17, 3) with N = {N}, got {z['S'].shape}, "
                           f"{z['part'].shape}", path)
    S = check_finite(z["S"], "S (3D joints)", path)
    part = check_finite(z["part"], "part (2D joints)", path)
    cam_dict = load_pickle(cpath)
    if not isinstance(cam_dict, dict):
        raise DwbenchError("not an mmpose cameras.pkl: expected a dict (subject, camera id) -> dict", cpath)
    groups: dict = defaultdict(lambda: defaultdict(dict))
    for i, name in enumerate(z["imgname"]):
        try:
            subject, seq, cam, frame = parse_imgname(name)
        except DwbenchError as e:
            raise DwbenchError(e.message, path) from None
        groups[(subject, seq)][cam][frame] = i
    have = sorted({s for s, _ in groups})
    if subjects is not None:
        bad = [s for s in subjects if s not in have]
        if bad:
            raise DwbenchError(f"subject(s) {', '.join(bad)} not in the data (has: {', '.join(have)})", path)
    seqs = []
    for (subject, seq), views in sorted(groups.items()):
        if subjects is not None and subject not in subjects:
            continue
        cam_ids, frames, step = frames_seen_by_all(views, f"{subject} {seq}", path)
        cams = []
        for c in cam_ids:
            if (subject, c) not in cam_dict:
                raise DwbenchError(f"no camera ({subject!r}, {c!r}) in the camera file", cpath)
            cams.append(camera_from_mmpose(cam_dict[(subject, c)], c, cpath))
        idx = np.array([[views[c][f] for f in frames] for c in cam_ids])          # (V, T)
        X_world = np.stack([camera_to_world(S[idx[v], :, :3] * 1000.0, cam.R, cam.t) for v, cam in enumerate(cams)])
        spread = np.abs(X_world - X_world[:1]).max()
        if spread > VIEW_TOLERANCE_MM:
            raise DwbenchError(f"{subject} {seq}: the views' 3D disagree by {spread:.1f} mm in the world frame "
                               f"(wrong camera file?)", path)
        action, sub = split_action(seq.replace("_", " "))
        seqs.append(SequenceData(
            subject=subject, action=action, subaction=sub, gt3d=X_world[0].astype(np.float32), cameras=cams,
            fps=FPS / step, split=default_split(subject),
            sources={"gt2d": make_source(part[idx][..., :2], part[idx][..., 2], file=path.name,
                                         first_frame=int(frames[0]), frame_step=step)}))
    return seqs
