"""Human3.6M motion files (``../shared/data/h36m_motion/S*.npz``) -> SequenceData seen by a camera rig.

npz layout (``<seq>`` e.g. ``walking_1``, or ``S9/walking_1`` in the embedded sample):
``<seq>/rel`` int16 (T, 17, 3) joint minus root, 0.1 mm; ``<seq>/root`` float32 (T, 3) root trajectory, mm;
world frame mm, z up, 50 Hz, h36m17 joint order. The motion is centred where the Human3.6M cameras look.
"""

from __future__ import annotations

import os
import re
import zipfile
import warnings
from pathlib import Path
from typing import Callable, Iterable, Iterator

import numpy as np

from ..errors import DwbenchError
from ..geometry.camera import Camera, load_h36m_cameras, world_to_camera, project
from .specs import default_split, split_action
from .sequence import SequenceData

MOTION_FPS = 50.0


def load_motion(path: str | os.PathLike) -> dict[str, np.ndarray]:
    """Decode a motion npz: ``{seq_key: (T, 17, 3) float32 mm world}`` (keys without the ``/rel`` suffix)."""
    p = Path(path)
    try:
        z = np.load(p)
    except (OSError, ValueError, EOFError, zipfile.BadZipFile) as e:
        raise DwbenchError(f"cannot read the motion file: {e}", p) from None
    with z:
        keys = sorted(k[: -len("/rel")] for k in z.files if k.endswith("/rel"))
        if not keys:
            raise DwbenchError("no '<seq>/rel' arrays: not a motion file (see ../shared/data/h36m_motion)", p)
        out = {}
        for k in keys:
            if f"{k}/root" not in z.files:
                raise DwbenchError(f"sequence {k!r} has 'rel' but no 'root'", p)
            rel, root = z[f"{k}/rel"], z[f"{k}/root"]
            if rel.ndim != 3 or rel.shape[1:] != (17, 3) or root.shape != (rel.shape[0], 3):
                raise DwbenchError(f"sequence {k!r}: rel must be (T, 17, 3) and root (T, 3), "
                                   f"got {rel.shape}, {root.shape}", p)
            for name, a in (("rel", rel), ("root", root)):
                # refused here, naming the array: a NaN or inf would otherwise surface frames later as numpy
                # warnings from the camera placement before the sequence's own check
                bad = ~np.isfinite(a) if a.dtype.kind == "f" else None
                if a.dtype.kind not in "iuf" or (bad is not None and bad.any()):
                    what = (f"is {a.dtype}, not numbers" if bad is None else
                            f"has {int(bad.any(axis=-1).sum())} frame(s) with NaN or inf values (first: frame "
                            f"{int(np.argwhere(bad)[0][0])})")
                    raise DwbenchError(f"array '{k}/{name}' {what}", p)
            # int16 in 0.1 mm -> float32 mm (README of the motion release)
            out[k] = rel.astype(np.float32) * np.float32(0.1) + root.astype(np.float32)[:, None, :]
    return out


def place_in_rig(gt3d: np.ndarray, subject: str, rig: str = "h36m") -> tuple[np.ndarray, list[Camera]]:
    """Put a motion (T, J, 3) world mm in front of a camera rig -> (moved motion (T, J, 3) mm, cameras).

    ``h36m`` uses the subject's real Human3.6M cameras; the motion is already centred in their capture volume,
    but its horizontal placement is not the original one (the exp-map release lost it), so a path that leaves
    an image is moved by the smallest rigid yaw + floor shift that keeps it in every image
    (:func:`dwbench.data.converters.rig.fit_in_view`). ``3dhp`` (MPI-INF-3DHP cameras 0, 2, 7, 8) or a
    ``camera.calibration`` path: the motion is placed where the cameras look
    (:func:`dwbench.data.converters.rig.place_in_rig`).
    """
    from .converters.rig import fit_in_view, load_rig
    from .converters.rig import place_in_rig as place_in_other_rig

    if rig == "h36m":
        cams = load_h36m_cameras(subject)
        try:
            check_in_view(gt3d, cams, "motion")
            return gt3d, cams
        except DwbenchError:
            placed, _ = fit_in_view(gt3d, cams)
            return placed, cams
    cams = load_rig(rig)
    return place_in_other_rig([gt3d], cams)[0], cams


def check_in_view(gt3d: np.ndarray, cameras: list[Camera], where: str) -> None:
    """Raise DwbenchError naming ``where`` and the view if a joint of ``gt3d`` (T, J, 3) world mm is behind a
    camera or projects outside its image."""
    for v, cam in enumerate(cameras):
        z = world_to_camera(gt3d, cam.R, cam.t)[..., 2]
        uv = project(cam, gt3d)
        w, h = cam.image_size
        bad = (z <= 0) | (uv[..., 0] < -0.5) | (uv[..., 0] > w - 0.5) | (uv[..., 1] < -0.5) | (uv[..., 1] > h - 0.5)
        if bad.any():
            t, j = np.argwhere(bad)[0]
            raise DwbenchError(f"{where}: joint {j} at frame {t} is outside the image of view {v} "
                               f"(camera {cam.name}, {int(bad.any(axis=1).sum())} frames affected)")


def motion_to_sequences(motion: dict[str, np.ndarray], subject_of: Callable[[str], tuple], *,
                        subjects: Iterable[str] | None, rig: str = "h36m", max_frames: int | None = None,
                        skip_outside: bool = False) -> Iterator[SequenceData]:
    """SequenceData for each motion clip (sorted by key): ``subject_of(key) -> (subject, raw action name)``.

    A clip with a joint outside a camera image raises :class:`DwbenchError`, or with ``skip_outside`` is left
    out with a warning. On the h36m rig every clip is first re-placed if needed (see :func:`place_in_rig`):
    17 of the 159 full clips leave an H36M image at some frame where the release centred them."""
    wanted = None if subjects is None else set(subjects)
    for key in sorted(motion):
        subject, raw = subject_of(key)
        if wanted is not None and subject not in wanted:
            continue
        action, sub = split_action(raw)
        name = f"{subject}/{action}_{sub}"
        try:
            try:
                # placed as a whole clip, then cut: a frame's pose (and so its synthetic noise) must not
                # depend on how much of the clip is prepared
                gt, cams = place_in_rig(motion[key], subject, rig)
            except DwbenchError as e:
                raise DwbenchError(f"{name}: {e}") from None
            gt = gt[:max_frames] if max_frames else gt
            seq = SequenceData(subject=subject, action=action, subaction=sub,
                               gt3d=np.ascontiguousarray(gt, np.float32), cameras=cams, fps=MOTION_FPS,
                               split=default_split(subject))
            check_in_view(seq.gt3d, cams, seq.name)
        except DwbenchError as e:
            if not skip_outside:
                raise
            warnings.warn(f"skipped: {e}", stacklevel=2)
            continue
        yield seq


def motion_files(motion_dir: str | os.PathLike, subjects: Iterable[str] | None = None) -> list[Path]:
    """The ``S<k>.npz`` files of ``motion_dir`` (sorted by subject number), optionally only ``subjects``."""
    d = Path(motion_dir)
    if not d.is_dir():
        raise DwbenchError("motion folder does not exist", d)
    files = sorted((p for p in d.glob("S*.npz") if re.fullmatch(r"S\d+", p.stem)), key=lambda p: int(p.stem[1:]))
    if subjects is not None:
        subjects = list(subjects)
        missing = [s for s in subjects if not (d / f"{s}.npz").is_file()]
        if missing:
            raise DwbenchError(f"no motion file for {', '.join(missing)} "
                               f"(have: {', '.join(p.stem for p in files) or 'none'})", d)
        files = [p for p in files if p.stem in subjects]
    if not files:
        raise DwbenchError("no S<k>.npz motion files", d)
    return files


def motion_sequences(motion_dir: str | os.PathLike, subjects: Iterable[str] | None = None, rig: str = "h36m",
                     max_frames: int | None = None, skip_outside: bool = False) -> Iterator[SequenceData]:
    """SequenceData of every clip of the ``S<k>.npz`` files in ``motion_dir`` (subjects in numeric order, clips
    sorted), 50 Hz, split by :func:`dwbench.data.specs.default_split`, cameras from ``rig``; ``skip_outside``
    as in :func:`motion_to_sequences`."""
    for path in motion_files(motion_dir, subjects):
        yield from motion_to_sequences(load_motion(path), _subject_is(path.stem), subjects=None, rig=rig,
                                       max_frames=max_frames, skip_outside=skip_outside)


def _subject_is(subject: str) -> Callable[[str], tuple]:
    """``subject_of`` for the clips of one ``S<k>.npz``: every key is a raw action of the file's subject."""
    return lambda key: (subject, key)
