"""The store's fixed names and its validated attribute readers (``data_specs/store.md``): what the reader and the
writer agree on."""

from __future__ import annotations

import json

import numpy as np

from ...errors import DwbenchError
from ...versions import current


SCHEMA = "dwbench-store"
SCHEMA_VERSION = current("store")
DENSE_FRAMES_PER_CHUNK = 8

# What a store holds, by name: data_specs/store.md documents each, and tests/test_store_layout.py checks that the
# document and a written store hold exactly these.
#: attributes of the file (``/``)
FILE_ATTRS = ("schema", "schema_version", "dataset", "fps", "joint_names", "joint_parents", "root_joint", "n_views",
              "provenance")
#: attributes of a sequence (``/sequences/<subject>/<action>_<subaction>``); ``has_gt3d`` only without a 3D truth
SEQUENCE_ATTRS = ("subject", "action", "subaction", "split", "n_frames")
OPTIONAL_SEQUENCE_ATTRS = ("has_gt3d",)
#: datasets of a sequence, and the attributes of its ``cameras`` group
SEQUENCE_DATASETS = ("gt3d", "cameras/K", "cameras/R", "cameras/t", "cameras/dist", "cameras/image_size")
CAMERA_ATTRS = ("dist_model", "names")
#: datasets and attributes of a 2D source (``sources/<name>/``); which datasets are present depends on its mode
SOURCE_DATASETS = ("keypoints", "confidence", "heatmap_affine", "heatmaps", "heatmap_params")
SOURCE_ATTRS = ("heatmap_mode", "heatmap_size", "crop_size", "heatmap_truncate", "attrs")


def json_text(value) -> str:
    """``value`` as the JSON text a string attribute holds (keys sorted, anything else as its str)."""
    return json.dumps(value, sort_keys=True, default=str)


def as_str(value) -> str:
    """A string attribute as str (h5py gives bytes for some)."""
    return value.decode() if isinstance(value, bytes) else str(value)


# -- validation of what the reader hands out: every value is checked where it enters, named by file,
# -- sequence and field (a store edited by hand, or written by another tool, fails here, not deep in a method)

def attr_text(attrs, key: str, where: str, path) -> str:
    """A text attribute."""
    if key not in attrs:
        raise DwbenchError(f"{where}: attribute {key!r} is missing", path)
    v = attrs[key]
    if isinstance(v, np.ndarray) and v.ndim == 0:
        v = v.item()
    if not isinstance(v, (str, bytes)):
        raise DwbenchError(f"{where}: attribute {key!r} must be text, got {type(v).__name__}", path)
    return as_str(v)


def attr_whole(attrs, key: str, where: str, path, minimum: int | None = None, below: int | None = None) -> int:
    """An integral scalar attribute (``1.5`` or an array is refused, not truncated), optionally in a range."""
    if key not in attrs:
        raise DwbenchError(f"{where}: attribute {key!r} is missing", path)
    v = attrs[key]
    arr = np.asarray(v)
    if arr.ndim != 0 or arr.dtype.kind not in "iuf" or (arr.dtype.kind == "f" and not
                                                        (np.isfinite(arr) and float(arr) == int(arr))):
        shown = arr.tolist() if arr.dtype.kind in "iuf" else v
        raise DwbenchError(f"{where}: attribute {key!r} must be a whole number, got {shown!r}", path)
    out = int(arr)
    if (minimum is not None and out < minimum) or (below is not None and out >= below):
        rng = f">= {minimum}" if below is None else f"in [{minimum}, {below})"
        raise DwbenchError(f"{where}: attribute {key!r} must be {rng}, got {out}", path)
    return out


def attr_json_list(attrs, key: str, where: str, path, kind: type) -> list:
    """A JSON list of ``kind`` stored as text."""
    try:
        out = json.loads(attr_text(attrs, key, where, path))
    except ValueError:
        raise DwbenchError(f"{where}: attribute {key!r} is not valid JSON", path) from None
    if not isinstance(out, list) or not all(isinstance(x, kind) and not isinstance(x, bool) for x in out):
        raise DwbenchError(f"{where}: attribute {key!r} must be a JSON list of {kind.__name__}", path)
    return out


# ==== reader ===================================================================================
