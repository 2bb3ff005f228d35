"""VideoPose3D's preprocessed Human3.6M files (formats.md A).

``data_3d_h36m.npz``: ``positions_3d`` = dict[subject][action] -> (T, 32, 3) float32 **metres, world frame**,
50 fps. ``data_2d_h36m_<detector>.npz``: ``positions_2d`` = dict[subject][action] -> list of 4 (T_cam, J, 2) px
(camera order 54138969, 55011271, 58860488, 60457274) and ``metadata`` (``layout_name`` may be missing, e.g.
in the GT file).

Conventions of this converter:

* 3D is reduced 32 -> h36m17 (``h36m32.to_h36m17``) and scaled to mm; cameras are the real Human3.6M ones of
  the subject (:func:`load_h36m_cameras`: the npz files carry none);
* 2D is truncated to the mocap length (some videos have extra frames); if a camera has *fewer* frames than
  the mocap, the whole sequence (3D and every source) is cut to the shortest length;
* action keys are canonicalised with :func:`split_action` (``"TakingPhoto 1"`` -> ``Photo_1``, an un-numbered
  key is sub-action 0); S11 ``Directions`` is absent from the release and simply not produced;
* source names: ``cpn`` (cpn_ft_h36m_dbb), ``detectron`` (detectron_ft_h36m), ``detectron_coco``
  (detectron_pt_coco, COCO layout mapped approximately, see ``skeletons.yaml``), ``gt2d`` (the GT file);
  any other suffix becomes its own name. All keypoints have confidence 1 (the release drops the scores),
  except COCO joints without a counterpart (``coco17.interpolate_h36m17``).
"""

from __future__ import annotations

import re
from pathlib import Path
from typing import Sequence

import numpy as np

from ...errors import DwbenchError
from ...geometry.camera import load_h36m_cameras
from ..sequence import SequenceData
from ..specs import default_split, joint_mapping, split_action
from .common import check_finite, load_npz, make_source, select_subjects, to_h36m17_2d

FPS = 50.0
_SOURCE_NAMES = {"cpn_ft_h36m_dbb": "cpn", "detectron_ft_h36m": "detectron", "detectron_pt_coco": "detectron_coco",
                 "gt": "gt2d"}
# VideoPose3D's data_utils layout names -> dwbench skeletons.
_LAYOUTS = {"h36m": "h36m17", "coco": "coco17"}


def _dict_item(z: dict, key: str, path) -> dict:
    if key not in z:
        raise DwbenchError(f"not a VideoPose3D file: no {key!r} key (has {', '.join(z) or 'nothing'})", path)
    try:
        d = z[key].item()
    except (ValueError, AttributeError):
        d = None
    if not isinstance(d, dict):
        raise DwbenchError(f"not a VideoPose3D file: {key!r} is not a pickled dict", path)
    if key != "metadata" and not all(isinstance(k, str) for k in d):
        raise DwbenchError(f"not a VideoPose3D file: {key!r} must map subject names (str) to actions", path)
    return d


def source_name(path: str | Path) -> str:
    """Store source name of ``data_2d_h36m_<suffix>.npz`` (``cpn``, ``detectron``, ``gt2d``, ...)."""
    stem = Path(path).name.removesuffix(".npz")
    suffix = stem.removeprefix("data_2d_h36m_").removeprefix("data_2d_")
    return _SOURCE_NAMES.get(suffix, suffix)


def detect_layout(metadata: dict, path: str | Path, n_joints: int) -> str:
    """dwbench skeleton of a 2D file: ``metadata['layout_name']``, else the file-name suffix as in
    VideoPose3D (first of mpii/coco/h36m/humaneva found), else h36m17 when the file has 17 joints and a
    ``gt`` suffix (the GT file has no ``layout_name``)."""
    name = metadata.get("layout_name") if isinstance(metadata, dict) else None
    if name is None:
        stem = Path(path).name
        for cand in ("mpii", "coco", "h36m", "humaneva"):
            if cand in stem.removeprefix("data_2d_h36m_"):
                name = cand
                break
    if name is None and n_joints == 17:
        name = "h36m"
    if name not in _LAYOUTS:
        raise DwbenchError(f"2D layout {name!r} with {n_joints} joints is not supported "
                           f"(known: {', '.join(_LAYOUTS)})", path)
    return _LAYOUTS[name]


def _canonical(actions: dict, path) -> dict[tuple[str, int], str]:
    out: dict[tuple[str, int], str] = {}
    for raw in actions:
        try:
            key = split_action(re.sub(r"\s+", " ", str(raw)))
        except DwbenchError as e:
            raise DwbenchError(e.message, path) from None
        if key in out:
            raise DwbenchError(f"actions {out[key]!r} and {raw!r} both map to {key[0]}_{key[1]}", path)
        out[key] = raw
    return out


def load_videopose3d(positions_3d: str | Path, positions_2d: Sequence[str | Path] = (), *,
                     subjects: list[str] | None = None) -> list[SequenceData]:
    """Sequences of a VideoPose3D ``data_3d_h36m.npz`` with the 2D files as sources.

    Returns one :class:`SequenceData` per (subject, action) with gt3d (T, 17, 3) mm world, the 4 Human3.6M
    cameras and one ``Source2D`` (4, T, 17, 2) px per 2D file.
    """
    p3 = Path(positions_3d)
    data3d = _dict_item(load_npz(p3, allow_pickle=True), "positions_3d", p3)
    sources = []
    for p in positions_2d:
        p = Path(p)
        z = load_npz(p, allow_pickle=True)
        pos = _dict_item(z, "positions_2d", p)
        meta = _dict_item(z, "metadata", p) if "metadata" in z else {}
        sources.append((source_name(p), p, pos, meta))
    names = [s[0] for s in sources]
    if len(set(names)) != len(names):
        raise DwbenchError(f"two 2D files give the same source name ({', '.join(names)})")
    to17 = joint_mapping("h36m32")
    seqs = []
    for subject in select_subjects(sorted(data3d), subjects, p3):
        cameras = load_h36m_cameras(subject)
        if not isinstance(data3d[subject], dict):
            raise DwbenchError(f"positions_3d[{subject!r}] is not a dict of actions", p3)
        for (action, sub), raw in sorted(_canonical(data3d[subject], p3).items()):
            X = check_finite(data3d[subject][raw], f"3D positions of {subject} {raw!r}", p3)
            if X.ndim != 3 or X.shape[1:] != (32, 3):
                raise DwbenchError(f"3D positions of {subject} {raw!r} must be (T, 32, 3), got {X.shape}", p3)
            gt3d = X[:, to17] * 1000.0
            T = len(gt3d)
            seq_sources = {}
            for name, p, pos, meta in sources:
                cams = _find_action(pos, subject, action, sub, p)
                if len(cams) != len(cameras):
                    raise DwbenchError(f"{subject} {raw!r}: {len(cams)} camera arrays, expected {len(cameras)}", p)
                arrs = [np.asarray(c) for c in cams]
                for a in arrs:
                    if a.ndim != 3 or a.shape[-1] != 2:
                        raise DwbenchError(f"{subject} {raw!r}: 2D arrays must be (T, J, 2), got {a.shape}", p)
                layout = detect_layout(meta, p, arrs[0].shape[1])
                T = min([T] + [len(a) for a in arrs])
                kp, conf = zip(*(to_h36m17_2d(a, layout, p) for a in arrs))
                seq_sources[name] = (kp, conf, {"file": p.name, "layout": layout})
            seqs.append(SequenceData(
                subject=subject, action=action, subaction=sub, gt3d=gt3d[:T].astype(np.float32), cameras=cameras,
                fps=FPS, split=default_split(subject),
                sources={n: make_source(np.stack([k[:T] for k in kp]), np.stack([c[:T] for c in conf]), **attrs)
                         for n, (kp, conf, attrs) in seq_sources.items()}))
    return seqs


def _find_action(pos: dict, subject: str, action: str, sub: int, path):
    if subject not in pos:
        raise DwbenchError(f"subject {subject} is missing from the 2D file", path)
    for raw, cams in pos[subject].items():
        if split_action(re.sub(r"\s+", " ", str(raw))) == (action, sub):
            return cams
    raise DwbenchError(f"{subject} {action}_{sub} is missing from the 2D file", path)
