"""Whole-file comparison of HDF5 outputs for the resume and determinism tests."""

from __future__ import annotations

import json
from pathlib import Path

import h5py
import numpy as np

# Provenance fields that legitimately differ between two runs of the same command: where and how it was
# started (the command line names the output path) and the tree's dirty flag, which others' edits change.
VOLATILE_PROVENANCE = ("command", "git", "python", "platform")


def _attr(key: str, value):
    if isinstance(value, bytes):
        value = value.decode()
    if key == "provenance" and isinstance(value, str):
        prov = json.loads(value)
        return {k: v for k, v in prov.items() if k not in VOLATILE_PROVENANCE}
    if isinstance(value, np.ndarray):
        return (value.dtype.str, value.shape, value.tobytes())
    return value


def snapshot(path: str | Path) -> dict:
    """{object path: attributes, and (dtype, shape, bytes) for datasets} of every object in an HDF5 file."""
    out: dict = {}
    with h5py.File(path, "r") as f:
        def visit(name, obj):
            entry = {"attrs": {k: _attr(k, v) for k, v in obj.attrs.items()}}
            if isinstance(obj, h5py.Dataset):
                data = obj[()]
                entry["data"] = (data.dtype.str, data.shape, np.asarray(data).tobytes())
            out[name] = entry
        out["/"] = {"attrs": {k: _attr(k, v) for k, v in f.attrs.items()}}
        f.visititems(visit)
    return out


def differences(a: dict, b: dict) -> list[str]:
    """Human-readable differences between two :func:`snapshot` results (empty when equal)."""
    diffs = [f"only in first: {k}" for k in sorted(set(a) - set(b))]
    diffs += [f"only in second: {k}" for k in sorted(set(b) - set(a))]
    for k in sorted(set(a) & set(b)):
        if a[k].get("data") != b[k].get("data"):
            diffs.append(f"data differs: {k}")
        if a[k]["attrs"] != b[k]["attrs"]:
            keys = {n for n in set(a[k]["attrs"]) | set(b[k]["attrs"])
                    if a[k]["attrs"].get(n) != b[k]["attrs"].get(n)}
            diffs.append(f"attributes differ: {k}: {sorted(keys)}")
    return diffs
