"""A researcher's own 2D keypoints as a 2D source of ``dwbench prepare`` (``--source keypoints:PATH``).

The twin of the heatmap import (:mod:`dwbench.data.heatmap_import`, whose file locating and checks it shares:
:func:`~dwbench.data.heatmap_import.open_sequence`); the format is ``data_specs/heatmaps.md``, section
"Keypoints instead of heatmaps". Per sequence: ``keypoints`` (V, T, J, 2) px in the original images,
optionally ``confidence`` (V, T, J) in [0, 1] (default 1), the channel names ``joints`` (joined to h36m17 by
name, :func:`dwbench.data.joints.map_keypoints`) and optionally ``frames`` (T,). A NaN keypoint is a joint not
seen: confidence 0 (the store's rule, ``data_specs/store.md``). The store renders this source's heatmaps from the
keypoints as it does for any keypoint source.
"""

from __future__ import annotations

from pathlib import Path

import numpy as np

from ..errors import DwbenchError
from .heatmap_import import open_sequence
from .joints import map_keypoints


def imported_keypoints(path: str | Path, seq_name: str, n_views: int,
                       n_frames: int) -> tuple[np.ndarray, np.ndarray]:
    """The h36m17 keypoints of sequence ``seq_name`` in the import at ``path``.

    Args:
        path: the import (one .h5/.hdf5 with a group per sequence, a folder of per-sequence files, one .npz).
        seq_name: the sequence (``"S9/Walking_1"``).
        n_views, n_frames: V and T of the sequence as the converter yields it.

    Returns:
        keypoints (V, T, 17, 2) float32 px in each view's original image, NaN where a joint (or a source of a
        derived one) was not seen, and confidence (V, T, 17) float32 in [0, 1], 0 there. A derived joint is the
        midpoint of its sources with the lower of their confidences.
    """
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
