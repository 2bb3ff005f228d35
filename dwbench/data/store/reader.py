"""Reading a store: :func:`open_store` -> :class:`Store` -> :class:`Sequence` (lazy, h5py underneath), every
attribute validated on open."""

from __future__ import annotations

import json
import os
from pathlib import Path
from typing import Iterable

import h5py
import hdf5plugin  # noqa: F401  (registers the Blosc filter the dense heatmaps are compressed with)
import numpy as np

from ...errors import DwbenchError
from ...geometry.camera import Camera
from ...versions import migrate
from ..reading import CAMERA_ARRAYS, SequenceReading, cameras_from_arrays, checked_array
from .layout import SCHEMA, as_str, attr_json_list, attr_text, attr_whole


def is_store_file(path: str | os.PathLike) -> bool:
    """Whether ``path`` is an HDF5 file with the dwbench store schema attribute (what ``prepare`` may replace)."""
    try:
        if not h5py.is_hdf5(path):
            return False
        with h5py.File(path, "r") as f:
            return as_str(f.attrs.get("schema", "")) == SCHEMA
    except (OSError, ValueError):
        return False


def open_store(path: str | os.PathLike) -> "Store":
    """Open a store for reading (also a context manager).

    Raises:
        DwbenchError naming the file: missing, empty, not HDF5, truncated, not a dwbench store, or another
        schema version.
    """
    p = Path(path)
    if not p.exists():
        raise DwbenchError("no such store file", p)
    if p.is_dir():
        raise DwbenchError("is a folder, not a store file", p)
    if p.stat().st_size == 0:
        raise DwbenchError("empty file (0 bytes): not a dwbench store", p)
    if not h5py.is_hdf5(p):
        raise DwbenchError("not an HDF5 file: not a dwbench store", p)
    try:
        f = h5py.File(p, "r")
    except OSError as e:
        if "unable to lock file" in str(e):  # HDF5 file locking: another process has it open for writing
            raise DwbenchError("the store is open for writing in another process (HDF5 file lock); retry when it "
                               "has finished", p) from None
        raise DwbenchError(f"cannot read the HDF5 file (truncated or corrupt?): {e}", p) from None
    try:
        schema = as_str(f.attrs["schema"]) if "schema" in f.attrs else None
        if schema != SCHEMA:
            raise DwbenchError("not a dwbench store (no 'schema' attribute 'dwbench-store'); "
                               "create one with `dwbench prepare`", p)
        if "schema_version" in f.attrs:
            attr_whole(f.attrs, "schema_version", "store", p)  # 1.5 or an array: named as such, not as a version
        migrate("store", dict(f.attrs), p)  # another version is refused; the store has no older one to read
        return Store(p, f)
    except DwbenchError:
        f.close()
        raise
    except (OSError, KeyError, ValueError) as e:
        f.close()
        raise DwbenchError(f"cannot read the store (truncated or corrupt?): {e}", p) from None


class Store:
    """An open store. Attributes mirror the file attributes of ``data_specs/store.md``."""

    def __init__(self, path: Path, f: h5py.File):
        self.path = Path(path)
        self._f = f
        a = f.attrs
        self.attrs: dict = {k: (as_str(v) if isinstance(v, (bytes, str)) else v.item() if hasattr(v, "item") else v)
                            for k, v in a.items()}
        self.dataset: str = attr_text(a, "dataset", "store", path)
        fps = np.asarray(a["fps"]) if "fps" in a else np.asarray(np.nan)
        if fps.ndim != 0 or fps.dtype.kind not in "iuf" or not (np.isfinite(fps) and fps > 0):
            raise DwbenchError(f"store: attribute 'fps' must be a positive frame rate in Hz, got {a.get('fps')!r}",
                               self.path)
        self.fps: float = float(fps)
        self.n_views: int = attr_whole(a, "n_views", "store", path, minimum=1)
        self.joint_names: list[str] = attr_json_list(a, "joint_names", "store", path, str)
        self.joint_parents: list[int] = attr_json_list(a, "joint_parents", "store", path, int)
        J = len(self.joint_names)
        if not J or len(self.joint_parents) != J or any(not -1 <= q < J for q in self.joint_parents):
            raise DwbenchError(f"store: {J} joint names and joint parents {self.joint_parents} do not describe a "
                               f"skeleton (one parent in [-1, J) per joint)", self.path)
        self.root_joint: int = attr_whole(a, "root_joint", "store", path, minimum=0, below=J)
        try:
            self.provenance: dict = json.loads(as_str(a.get("provenance", "{}")))
        except ValueError:
            raise DwbenchError("store: attribute 'provenance' is not valid JSON", self.path) from None
        self._meta: dict[str, dict] = {}
        seqs = f.get("sequences", {})
        if not isinstance(seqs, (h5py.Group, dict)):
            raise DwbenchError("store: 'sequences' must be a group", self.path)
        for subject in sorted(seqs):
            if not isinstance(seqs[subject], h5py.Group):
                raise DwbenchError(f"store: sequences/{subject} must be a group of sequences, not a dataset",
                                   self.path)
            for seq in sorted(seqs[subject]):
                g = seqs[subject][seq]
                name = f"{subject}/{seq}"
                if not isinstance(g, h5py.Group):
                    raise DwbenchError(f"{name}: must be a group, not a dataset", self.path)
                self._meta[name] = {k: attr_text(g.attrs, k, name, path) for k in ("subject", "action", "split")}
                attr_whole(g.attrs, "n_frames", name, path, minimum=1)
                attr_whole(g.attrs, "subaction", name, path)
                self._check_shapes(name, g)
        self._cache: dict[str, Sequence] = {}

    def _check_shapes(self, name: str, g: h5py.Group) -> None:
        """Shapes only (no data read): a store edited by hand must fail here, not deep inside a method."""
        V, J, T = self.n_views, len(self.joint_names), attr_whole(g.attrs, "n_frames", name, self.path, minimum=1)
        want = {"gt3d": (T, J, 3), "cameras/K": (V, 3, 3), "cameras/R": (V, 3, 3), "cameras/t": (V, 3)}
        for src in g.get("sources", {}):
            want.update({f"sources/{src}/keypoints": (V, T, J, 2), f"sources/{src}/confidence": (V, T, J)})
        for key, shape in want.items():
            node = g.get(key)
            if not isinstance(node, h5py.Dataset) or node.shape != shape:
                got = node.shape if isinstance(node, h5py.Dataset) else "nothing" if node is None else "a group"
                raise DwbenchError(f"{name}/{key} must be {shape} (V={V} views, T={T} frames, J={J} joints), "
                                   f"got {got}", self.path)
            if node.dtype.kind not in "iuf":
                raise DwbenchError(f"{name}/{key} must be numeric, got dtype {node.dtype}", self.path)

    def sequence_names(self, split: str | None = None, subjects: Iterable[str] | None = None,
                       actions: Iterable[str] | None = None) -> list[str]:
        """Sorted sequence names (``"S9/Walking_1"``), optionally filtered by split, subjects, actions."""
        subjects = None if subjects is None else set(subjects)
        actions = None if actions is None else set(actions)
        return [n for n, m in self._meta.items()
                if (split is None or m["split"] == split) and (subjects is None or m["subject"] in subjects)
                and (actions is None or m["action"] in actions)]

    def sequence(self, name: str) -> "Sequence":
        """The sequence ``name`` (e.g. ``"S9/Walking_1"``)."""
        if name not in self._meta:
            raise DwbenchError(f"no sequence {name!r} in the store ({len(self._meta)} sequences)", self.path)
        if name not in self._cache:
            self._cache[name] = Sequence(self, name, self._f["sequences"][name])
        return self._cache[name]

    def sources(self) -> list[str]:
        """Sorted names of the 2D sources present in any sequence."""
        names: set[str] = set()
        for n in self._meta:
            names.update(self._f["sequences"][n].get("sources", {}).keys())
        return sorted(names)

    @property
    def has_gt3d(self) -> bool:
        """Whether every sequence has 3D ground truth (a recording prepared without one has attribute
        ``has_gt3d`` = 0)."""
        return all(self.sequence(n).has_gt3d for n in self._meta)

    def close(self) -> None:
        self._cache.clear()
        if self._f.id.valid:
            self._f.close()

    def __enter__(self) -> "Store":
        return self

    def __exit__(self, *exc) -> None:
        self.close()

    def __repr__(self) -> str:
        return f"Store({str(self.path)!r}, dataset={self.dataset!r}, {len(self._meta)} sequences)"


class Sequence(SequenceReading):
    """One sequence of a store; datasets are read on first access, the small ones cached (the reading methods:
    :class:`dwbench.data.reading.SequenceReading`)."""

    def __init__(self, store: Store, name: str, group: h5py.Group):
        self._store = store
        self._g = group
        a = group.attrs
        self.name: str = name
        path = store.path
        self.subject: str = attr_text(a, "subject", name, path)
        self.action: str = attr_text(a, "action", name, path)
        self.subaction: int = attr_whole(a, "subaction", name, path)
        self.split: str = attr_text(a, "split", name, path)
        self.n_frames: int = attr_whole(a, "n_frames", name, path, minimum=1)
        self.n_views: int = store.n_views
        self.fps: float = store.fps
        #: False for a recording without 3D ground truth (``gt3d`` is all NaN: nothing can be scored)
        self.has_gt3d: bool = bool(attr_whole(a, "has_gt3d", name, path, minimum=0, below=2)) if "has_gt3d" in a \
            else True
        self._cameras: list[Camera] | None = None
        self._gt3d: np.ndarray | None = None
        self._small: dict[tuple[str, str], np.ndarray] = {}

    # -- ground truth ---------------------------------------------------------------------------
    @property
    def cameras(self) -> list[Camera]:
        """The V original-image cameras (world -> camera, mm, px)."""
        if self._cameras is None:
            c = self._g["cameras"]
            self._cameras = cameras_from_arrays({k: c[k][()] for k in CAMERA_ARRAYS}, as_str(c.attrs["dist_model"]),
                                                json.loads(as_str(c.attrs["names"])), self.name, self._store.path)
        return self._cameras

    @property
    def gt3d(self) -> np.ndarray:
        """(T, J, 3) float32 ground-truth joints, mm, world frame (all NaN where ``has_gt3d`` is False)."""
        if self._gt3d is None:
            self._gt3d = checked_array(self._g["gt3d"][()], f"{self.name}/gt3d", self._store.path,
                                       finite=self.has_gt3d)
        return self._gt3d

    @property
    def n_joints(self) -> int:
        """J, the store's skeleton joints."""
        return len(self._store.joint_names)

    @property
    def _path(self) -> Path:
        return self._store.path

    # -- 2D sources -----------------------------------------------------------------------------
    @property
    def sources(self) -> list[str]:
        return sorted(self._g.get("sources", {}).keys())

    def _source(self, source: str) -> h5py.Group:
        if source not in self._g.get("sources", {}):
            raise DwbenchError(f"sequence {self.name} has no 2D source {source!r} "
                               f"(has: {', '.join(self.sources) or 'none'})", self._store.path)
        return self._g["sources"][source]

    def source_attrs(self, source: str) -> dict:
        """The attributes a source was written with (``{"kind": "synthetic", "profile": "synthetic:sb-like@2",
        "seed": 0, "version": 2}`` for a synthetic detector); ``{}`` where none were recorded."""
        raw = self._source(source).attrs.get("attrs")
        try:
            out = json.loads(as_str(raw)) if raw is not None else {}
        except ValueError:
            raise DwbenchError(f"{self.name}: source {source!r} has unreadable attrs", self._store.path) from None
        return out if isinstance(out, dict) else {}

    def _read_small(self, source: str, key: str) -> np.ndarray:
        if (source, key) not in self._small:
            g = self._source(source)
            if key not in g:
                raise DwbenchError(f"{self.name}: source {source!r} has no {key!r} "
                                   f"(heatmap mode {self.heatmap_mode(source)!r})", self._store.path)
            self._small[(source, key)] = g[key][()]
        return self._small[(source, key)]

    def heatmap_mode(self, source: str) -> str:
        """``none``, ``dense`` or ``params``."""
        return as_str(self._source(source).attrs.get("heatmap_mode", "none"))

    def heatmap_size(self, source: str) -> int:
        """H = W of the source's heatmaps, px."""
        return int(self._source(source).attrs["heatmap_size"])

    def heatmap_truncate(self, source: str) -> float | None:
        """Half-width in sigmas of the window each rendered mode is cut to; None for whole Gaussians (stores
        written before dwbench cut them, and heatmaps given as such)."""
        t = self._source(source).attrs.get("heatmap_truncate")
        return None if t is None else float(t)

    def _dense(self, source: str) -> h5py.Dataset:
        """The (V, T, J, H, W) float16 heatmaps of a ``dense`` source, read lazily."""
        return self._source(source)["heatmaps"]

    def __repr__(self) -> str:
        return f"Sequence({self.name!r}, T={self.n_frames}, V={self.n_views}, sources={self.sources})"


# ==== writer ===================================================================================
