"""The embedded sample: 10 s of every action of S1 (train) and S9 (test), shipped in the package.

``dwbench/resources/sample_motion.npz`` has the motion-file layout with keys prefixed by the subject
(``S9/walking_1/rel``, ``S9/walking_1/root``); ``dwbench/resources/SAMPLE.md`` records where it comes from.
"""

from __future__ import annotations

import os
from importlib import resources
from pathlib import Path
from typing import Any, Iterator

import numpy as np

from ..errors import DwbenchError
from ..geometry.camera import load_h36m_cameras
from .motion import check_in_view, load_motion, motion_files, motion_to_sequences
from .sequence import SequenceData
from .specs import split_action

SAMPLE_SUBJECTS = ("S1", "S9")
SAMPLE_FRAMES = 500


def sample_path() -> Path:
    """Path of the embedded ``sample_motion.npz``."""
    return Path(str(resources.files("dwbench") / "resources" / "sample_motion.npz"))


def pick_sample(motion: dict[str, np.ndarray], subject: str, n_frames: int = SAMPLE_FRAMES
                ) -> dict[str, np.ndarray]:
    """One clip per action of ``subject``: the lowest-numbered sub-action whose first ``n_frames`` frames stay
    inside every Human3.6M camera's image; ``{raw key: (n_frames, 17, 3) mm}``."""
    cams = load_h36m_cameras(subject)
    chosen: dict[str, tuple[int, str]] = {}
    for key in sorted(motion, key=lambda k: split_action(k)[1]):
        action, sub = split_action(key)
        if action in chosen:
            continue
        clip = motion[key][:n_frames]
        try:
            check_in_view(clip, cams, f"{subject}/{key}")
        except DwbenchError:
            continue
        chosen[action] = (sub, key)
    return {key: motion[key][:n_frames] for _, key in sorted(chosen.values(), key=lambda sk: sk[1])}


def make_sample(motion_dir: str | os.PathLike, out_npz: str | os.PathLike,
                subjects: tuple[str, ...] = SAMPLE_SUBJECTS, n_frames: int = SAMPLE_FRAMES) -> dict[str, int]:
    """Write the sample npz from the full motion files; returns ``{"S9/walking_1": n_frames, ...}``."""
    arrays: dict[str, Any] = {}     # Any: numpy's stubs check savez's **kwds against its allow_pickle flag
    picked: dict[str, int] = {}
    for path in motion_files(motion_dir, subjects):
        for key, clip in pick_sample(load_motion(path), path.stem, n_frames).items():
            root = clip[:, 0].astype(np.float32)
            # Back to the release's int16 0.1 mm relative encoding (exact: the clips were decoded from it).
            rel = np.round((clip - root[:, None]) * 10.0).astype(np.int16)
            arrays[f"{path.stem}/{key}/rel"] = rel
            arrays[f"{path.stem}/{key}/root"] = root
            picked[f"{path.stem}/{key}"] = len(clip)
    np.savez_compressed(out_npz, **arrays)
    return picked


def sample_sequences(max_frames: int | None = None, subjects=None, rig: str = "h36m") -> Iterator[SequenceData]:
    """SequenceData of the embedded sample (S1 train, S9 test; 50 Hz; real Human3.6M cameras)."""
    motion = load_motion(sample_path())
    yield from motion_to_sequences(motion, lambda k: tuple(k.split("/", 1)), subjects=subjects, rig=rig,
                                   max_frames=max_frames)
