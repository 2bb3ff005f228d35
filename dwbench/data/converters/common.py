"""Small helpers shared by the converters: safe file loading, frame intersection, 2D sources."""

from __future__ import annotations

import builtins
import codecs
import importlib
import pickle
import zipfile
from functools import reduce
from math import gcd
from pathlib import Path

import numpy as np

from ...errors import DwbenchError
from ..sequence import Source2D
from ..specs import joint_mapping, load_yaml, skeleton


def load_npz(path: str | Path, allow_pickle: bool = False) -> dict:
    """All arrays of an ``.npz`` file as a dict; unreadable/truncated files raise :class:`DwbenchError`."""
    path = Path(path)
    if not path.is_file():
        raise DwbenchError("file not found", path)
    try:
        with np.load(path, allow_pickle=allow_pickle) as z:
            return {k: z[k] for k in z.files}
    except (OSError, ValueError, EOFError, zipfile.BadZipFile, pickle.UnpicklingError) as e:
        raise DwbenchError(f"cannot read npz file ({type(e).__name__}: {e})", path) from None


class _Disallowed(Exception):
    """A pickle names a global outside :data:`_PICKLE_GLOBALS`."""


def _numpy_internal(name: str):
    for module in ("numpy._core.multiarray", "numpy.core.multiarray", "numpy._core.numeric", "numpy.core.numeric"):
        try:
            return getattr(importlib.import_module(module), name)
        except (ImportError, AttributeError):
            continue
    return None


# What a pickle of numpy arrays and builtin containers names, under numpy 1 and 2 and pickle protocols 0-5:
# these rebuild an array, a dtype, a scalar or a container and call nothing else. Any other global (os.system,
# a class with its own __reduce__) is refused before it is looked up, so a downloaded file cannot run code.
_PICKLE_GLOBALS = {
    **{(m, n): _numpy_internal(n) for m in ("numpy.core.multiarray", "numpy._core.multiarray")
       for n in ("_reconstruct", "scalar")},
    **{(m, "_frombuffer"): _numpy_internal("_frombuffer") for m in ("numpy.core.numeric", "numpy._core.numeric")},
    ("numpy", "ndarray"): np.ndarray, ("numpy", "dtype"): np.dtype,
    ("_codecs", "encode"): codecs.encode,  # protocol 0-2 pickles store bytes as latin-1 text
    **{(m, n): getattr(builtins, n) for m in ("builtins", "__builtin__")
       for n in ("set", "frozenset", "list", "dict", "tuple", "complex", "bytearray", "slice", "range")},
}


class _DataUnpickler(pickle.Unpickler):
    """An unpickler that admits numpy arrays, dtypes and scalars and builtin containers only."""

    def find_class(self, module: str, name: str):
        found = _PICKLE_GLOBALS.get((module, name))
        if found is None and module == "numpy.dtypes" and name.endswith("DType"):
            found = getattr(np.dtypes, name, None)  # the class of a dtype (numpy 2 pickles)
        if found is None:
            raise _Disallowed(f"{module}.{name}")
        return found


def load_pickle(path: str | Path):
    """Unpickle ``path`` (``latin1`` so Python-2 pickles of the releases load), admitting numpy arrays and builtin
    containers only: a pickle that names anything else (code) is refused before it runs; errors -> DwbenchError."""
    path = Path(path)
    if not path.is_file():
        raise DwbenchError("file not found", path)
    try:
        with open(path, "rb") as f:
            return _DataUnpickler(f, encoding="latin1").load()
    except _Disallowed as e:
        raise DwbenchError(f"refused: the pickle holds code, not only numpy arrays and containers (first "
                           f"disallowed type: {e})", path) from None
    except Exception as e:  # junk bytes make the unpickler raise almost anything (KeyError, OverflowError, ...)
        raise DwbenchError(f"cannot read pickle ({type(e).__name__}: {e})", path) from None


def check_finite(arr: np.ndarray, what: str, path) -> np.ndarray:
    """``arr`` as float64, or DwbenchError naming ``what`` if it has NaN/inf values or is not numeric."""
    try:
        a = np.asarray(arr, dtype=np.float64)
    except (TypeError, ValueError):
        raise DwbenchError(f"{what} is not a numeric array", path) from None
    if not np.all(np.isfinite(a)):
        raise DwbenchError(f"{what} has NaN or inf coordinates", path)
    return a


def select_subjects(available, subjects, path) -> list[str]:
    """The requested ``subjects`` (all ``available`` if None), each checked to exist in the data."""
    available = list(available)
    if subjects is None:
        return available
    missing = [s for s in subjects if s not in available]
    if missing:
        raise DwbenchError(f"subject(s) {', '.join(missing)} not in the data (has: {', '.join(available)})", path)
    return list(subjects)


def longest_uniform_run(frames: np.ndarray) -> tuple[np.ndarray, int]:
    """The longest run of ``frames`` (sorted unique ints (N,)) with a constant step, and that step.

    The step is the gcd of all differences (the release's subsampling, e.g. 5 for mmpose's 10 fps files);
    frames missing in the middle split the run, because a store's frames must be equally spaced.
    """
    frames = np.unique(np.asarray(frames, dtype=np.int64))
    if frames.size <= 1:
        return frames, 1
    diffs = np.diff(frames)
    step = int(reduce(gcd, diffs.tolist()))
    breaks = np.flatnonzero(diffs != step)
    starts = np.concatenate([[0], breaks + 1])
    ends = np.concatenate([breaks + 1, [frames.size]])
    k = int(np.argmax(ends - starts))
    return frames[starts[k]:ends[k]], step


def frames_seen_by_all(views: dict, where: str, path) -> tuple[list, np.ndarray, int]:
    """Views (sorted) and the frames every one of them has, kept as their longest equally spaced run.

    ``views`` maps a view id to its frame numbers. Returns ``(view_ids, frames, step)``; raises DwbenchError naming
    ``where`` when no frame is seen by every view.
    """
    view_ids = sorted(views)
    common = sorted(set.intersection(*(set(views[v]) for v in view_ids)))
    frames, step = longest_uniform_run(np.array(common))
    if frames.size == 0:
        raise DwbenchError(f"{where}: no frame is seen by every camera", path)
    return view_ids, frames, step


def to_h36m17_2d(kp: np.ndarray, layout: str, path) -> tuple[np.ndarray, np.ndarray]:
    """2D keypoints (*, J, 2) px in ``layout`` -> ((*, 17, 2) px in h36m17 order, (*, 17) confidence).

    Layouts with a ``to_h36m17`` list in ``data_specs/skeletons.yaml`` are mapped by index; entries ``-1``
    are joints without a counterpart, which the layout's ``interpolate_h36m17`` table fills with the mean
    of listed source joints at a given confidence (e.g. COCO has no pelvis: mean of the two hips).
    """
    kp = check_finite(kp, "2D keypoints", path)
    if layout == "h36m17":
        if kp.shape[-2] != 17:
            raise DwbenchError(f"2D keypoints have {kp.shape[-2]} joints, layout h36m17 has 17", path)
        return kp, np.ones(kp.shape[:-1])
    n_src = len(skeleton(layout).names)
    if kp.shape[-2] != n_src:
        raise DwbenchError(f"2D keypoints have {kp.shape[-2]} joints, layout {layout} has {n_src}", path)
    mapping = joint_mapping(layout)
    interp = load_yaml("skeletons.yaml")[layout].get("interpolate_h36m17", {})
    out = np.zeros(kp.shape[:-2] + (17, 2))
    conf = np.ones(kp.shape[:-2] + (17,))
    for j, src in enumerate(mapping):
        if src >= 0:
            out[..., j, :] = kp[..., src, :]
            continue
        rule = interp.get(skeleton("h36m17").names[j])
        if rule is None:
            conf[..., j] = 0.0
            continue
        out[..., j, :] = kp[..., rule["from"], :].mean(axis=-2)
        conf[..., j] = float(rule["confidence"])
    return out, conf


def make_source(kp: np.ndarray, conf: np.ndarray, **attrs) -> Source2D:
    """A :class:`Source2D` from keypoints (V, T, 17, 2) px and confidence (V, T, 17)."""
    return Source2D(keypoints=np.asarray(kp, dtype=np.float32),
                    confidence=np.clip(np.asarray(conf, dtype=np.float32), 0.0, 1.0), attrs=dict(attrs))
