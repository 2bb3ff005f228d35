"""The dwbench HDF5 store, schema version 1 (``data_specs/store.md``): the one reader and the one writer.

Reader: :func:`open_store` -> :class:`Store` -> :class:`Sequence` (lazy, h5py underneath).
Writer: :class:`StoreWriter`, crash-safe: one part file per sequence under ``<out>.parts/``, assembled into
``<out>.partial`` and renamed onto ``<out>`` only when complete.
"""

from __future__ import annotations

import json
import os
import re
import shutil
from dataclasses import dataclass
from pathlib import Path
from typing import Iterable

import h5py
import hdf5plugin  # noqa: F401  (registers the Blosc filter the dense heatmaps are compressed with)
import numpy as np

from ..errors import ENVIRONMENT_ERRNOS, DwbenchError, EnvironmentFault, write_error
from ..geometry.camera import Camera
from ..outputs import fsync_path
from .heatmaps import DEFAULT_TRUNCATE, render_heatmaps, to_float16
from .sequence import SequenceData, mark_missing

SCHEMA = "dwbench-store"
SCHEMA_VERSION = 1
HEATMAP_MODES = ("none", "dense", "params")
DENSE_FRAMES_PER_CHUNK = 8


def _json(value) -> str:
    return json.dumps(value, sort_keys=True, default=str)


def _str(value) -> str:
    return value.decode() if isinstance(value, bytes) else str(value)


# -- validation of what the reader hands out: every value is checked where it enters, named by file,
# -- sequence and field (a store edited by hand, or written by another tool, fails here, not deep in a method)

def _text(attrs, key: str, where: str, path) -> str:
    """A text attribute."""
    if key not in attrs:
        raise DwbenchError(f"{where}: attribute {key!r} is missing", path)
    v = attrs[key]
    if isinstance(v, np.ndarray) and v.ndim == 0:
        v = v.item()
    if not isinstance(v, (str, bytes)):
        raise DwbenchError(f"{where}: attribute {key!r} must be text, got {type(v).__name__}", path)
    return _str(v)


def _whole(attrs, key: str, where: str, path, minimum: int | None = None, below: int | None = None) -> int:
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


def _json_list(attrs, key: str, where: str, path, kind: type) -> list:
    """A JSON list of ``kind`` stored as text."""
    try:
        out = json.loads(_text(attrs, key, where, path))
    except ValueError:
        raise DwbenchError(f"{where}: attribute {key!r} is not valid JSON", path) from None
    if not isinstance(out, list) or not all(isinstance(x, kind) and not isinstance(x, bool) for x in out):
        raise DwbenchError(f"{where}: attribute {key!r} must be a JSON list of {kind.__name__}", path)
    return out


def checked_array(value: np.ndarray, where: str, path, *, finite: bool = True, lo: float | None = None,
                  hi: float | None = None) -> np.ndarray:
    """A numeric array read from a store: numeric dtype, finite (where it matters), inside [lo, hi]; the first bad
    value's index is named."""
    a = np.asarray(value)
    if a.dtype.kind not in "iuf":
        raise DwbenchError(f"{where} must be numeric, got dtype {a.dtype}", path)
    bad = ~np.isfinite(a) if finite else np.zeros(a.shape, bool)
    if lo is not None:
        bad |= a < lo
    if hi is not None:
        bad |= a > hi
    if bad.any():
        idx = tuple(int(i) for i in np.argwhere(bad)[0])
        what = "NaN or inf" if finite and not np.isfinite(a[idx]) else \
            f"below {lo}" if hi is None else f"outside [{lo}, {hi}]"
        raise DwbenchError(f"{where} has {what} values ({int(bad.sum())}; first at index {list(idx)}: "
                           f"{a[idx]!r})", path)
    return a


# ==== reader ===================================================================================

def is_store_file(path: str | os.PathLike) -> bool:
    """Whether ``path`` is an HDF5 file with the dwbench store schema attribute (what ``prepare`` may replace)."""
    try:
        if not h5py.is_hdf5(path):
            return False
        with h5py.File(path, "r") as f:
            return _str(f.attrs.get("schema", "")) == SCHEMA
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
        schema = _str(f.attrs["schema"]) if "schema" in f.attrs else None
        if schema != SCHEMA:
            raise DwbenchError("not a dwbench store (no 'schema' attribute 'dwbench-store'); "
                               "create one with `dwbench prepare`", p)
        version = _whole(f.attrs, "schema_version", "store", p) if "schema_version" in f.attrs else -1
        if version != SCHEMA_VERSION:
            raise DwbenchError(f"store schema version {version} is not supported (this dwbench reads version "
                               f"{SCHEMA_VERSION}); rerun `dwbench prepare`", p)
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
        self.attrs: dict = {k: (_str(v) if isinstance(v, (bytes, str)) else v.item() if hasattr(v, "item") else v)
                            for k, v in a.items()}
        self.dataset: str = _text(a, "dataset", "store", path)
        fps = np.asarray(a["fps"]) if "fps" in a else np.asarray(np.nan)
        if fps.ndim != 0 or fps.dtype.kind not in "iuf" or not (np.isfinite(fps) and fps > 0):
            raise DwbenchError(f"store: attribute 'fps' must be a positive frame rate in Hz, got {a.get('fps')!r}",
                               self.path)
        self.fps: float = float(fps)
        self.n_views: int = _whole(a, "n_views", "store", path, minimum=1)
        self.joint_names: list[str] = _json_list(a, "joint_names", "store", path, str)
        self.joint_parents: list[int] = _json_list(a, "joint_parents", "store", path, int)
        J = len(self.joint_names)
        if not J or len(self.joint_parents) != J or any(not -1 <= q < J for q in self.joint_parents):
            raise DwbenchError(f"store: {J} joint names and joint parents {self.joint_parents} do not describe a "
                               f"skeleton (one parent in [-1, J) per joint)", self.path)
        self.root_joint: int = _whole(a, "root_joint", "store", path, minimum=0, below=J)
        try:
            self.provenance: dict = json.loads(_str(a.get("provenance", "{}")))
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
                self._meta[name] = {k: _text(g.attrs, k, name, path) for k in ("subject", "action", "split")}
                _whole(g.attrs, "n_frames", name, path, minimum=1)
                _whole(g.attrs, "subaction", name, path)
                self._check_shapes(name, g)
        self._cache: dict[str, Sequence] = {}

    def _check_shapes(self, name: str, g: h5py.Group) -> None:
        """Shapes only (no data read): a store edited by hand must fail here, not deep inside a method."""
        V, J, T = self.n_views, len(self.joint_names), _whole(g.attrs, "n_frames", name, self.path, minimum=1)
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


class Sequence:
    """One sequence of a store; datasets are read on first access, the small ones cached."""

    def __init__(self, store: Store, name: str, group: h5py.Group):
        self._store = store
        self._g = group
        a = group.attrs
        self.name: str = name
        path = store.path
        self.subject: str = _text(a, "subject", name, path)
        self.action: str = _text(a, "action", name, path)
        self.subaction: int = _whole(a, "subaction", name, path)
        self.split: str = _text(a, "split", name, path)
        self.n_frames: int = _whole(a, "n_frames", name, path, minimum=1)
        self.n_views: int = store.n_views
        self.fps: float = store.fps
        #: False for a recording without 3D ground truth (``gt3d`` is all NaN: nothing can be scored)
        self.has_gt3d: bool = bool(_whole(a, "has_gt3d", name, path, minimum=0, below=2)) if "has_gt3d" in a \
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
            K, R, t, dist, size = (checked_array(c[k][()], f"{self.name}/cameras/{k}", self._store.path)
                                   for k in ("K", "R", "t", "dist", "image_size"))
            model = _str(c.attrs["dist_model"])
            names = json.loads(_str(c.attrs["names"]))
            try:
                self._cameras = [Camera(K=K[v], R=R[v], t=t[v], dist=dist[v], dist_model=model,
                                        image_size=(int(size[v, 0]), int(size[v, 1])), name=names[v])
                                 for v in range(len(K))]
            except DwbenchError as e:
                raise DwbenchError(f"{self.name}: {e.message}", self._store.path) from None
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
            out = json.loads(_str(raw)) if raw is not None else {}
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

    def keypoints(self, source: str) -> tuple[np.ndarray, np.ndarray]:
        """2D joints (V, T, J, 2) px in the original images, and confidence (V, T, J) in [0, 1]; confidence 0 is a
        joint not seen (a NaN keypoint, which another tool's store may hold for it, reads as that: Source2D)."""
        where = f"{self.name}/sources/{source}"
        kp, conf = mark_missing(self._read_small(source, "keypoints"), self._read_small(source, "confidence"))
        # the writer never stores non-finite values: a damaged or hand-edited store
        kp = checked_array(kp, f"{where}/keypoints", self._store.path)
        # >= 0 (a detector's heatmap peak may exceed 1 by a few % where two modes overlap: Source2D)
        conf = checked_array(conf, f"{where}/confidence", self._store.path, lo=0.0)
        return kp, conf

    def heatmap_mode(self, source: str) -> str:
        """``none``, ``dense`` or ``params``."""
        return _str(self._source(source).attrs.get("heatmap_mode", "none"))

    def has_heatmaps(self, source: str) -> bool:
        return self.heatmap_mode(source) != "none"

    def heatmap_size(self, source: str) -> int:
        """H = W of the source's heatmaps, px."""
        return int(self._source(source).attrs["heatmap_size"])

    def heatmap_truncate(self, source: str) -> float | None:
        """Half-width in sigmas of the window each rendered mode is cut to; None for whole Gaussians (stores
        written before dwbench cut them, and heatmaps given as such)."""
        t = self._source(source).attrs.get("heatmap_truncate")
        return None if t is None else float(t)

    def heatmap_affine(self, source: str) -> np.ndarray:
        """(V, T, 2, 3) float32 image px -> heatmap px affine of each crop."""
        return self._read_small(source, "heatmap_affine")

    def heatmap_cameras(self, source: str, view: int, frame: int) -> Camera:
        """The camera of the heatmap crop of ``view`` at ``frame`` (pixels = heatmap px)."""
        s = self.heatmap_size(source)
        return self.cameras[view].with_affine(self.heatmap_affine(source)[view, frame], image_size=(s, s))

    def heatmaps(self, source: str, views=None, frames=None) -> np.ndarray:
        """Heatmaps (len(views), len(frames), J, H, W) float32; ``views``/``frames`` int index arrays, None = all.

        In ``params`` mode they are rendered on the fly and rounded through float16, bit-identical to ``dense``.
        """
        views = np.arange(self.n_views) if views is None else np.asarray(views, dtype=np.int64).reshape(-1)
        frames = np.arange(self.n_frames) if frames is None else np.asarray(frames, dtype=np.int64).reshape(-1)
        vv, ff = np.meshgrid(views, frames, indexing="ij")
        return self.heatmaps_at(source, vv.reshape(-1), ff.reshape(-1)).reshape(
            (len(views), len(frames)) + self._hm_shape(source))

    def _hm_shape(self, source: str) -> tuple[int, int, int]:
        s = self.heatmap_size(source)
        return (len(self._store.joint_names), s, s)

    def heatmaps_at(self, source: str, views, frames) -> np.ndarray:
        """Heatmaps of paired (view, frame) indices: ``views``, ``frames`` (N,) int -> (N, J, H, W) float32."""
        views = np.asarray(views, dtype=np.int64).reshape(-1)
        frames = np.asarray(frames, dtype=np.int64).reshape(-1)
        if views.shape != frames.shape:
            raise DwbenchError(f"heatmaps_at: views {views.shape} and frames {frames.shape} must pair up")
        if views.size and (views.min() < 0 or views.max() >= self.n_views
                           or frames.min() < 0 or frames.max() >= self.n_frames):
            raise DwbenchError(f"{self.name}: view/frame index out of range "
                               f"(V={self.n_views}, T={self.n_frames})", self._store.path)
        mode = self.heatmap_mode(source)
        # a joint not seen (confidence 0) has an empty heatmap, whatever its placeholder would render
        unseen = ~(self._read_small(source, "confidence")[views, frames] > 0) if mode != "none" else None
        if mode == "params":
            params = self._read_small(source, "heatmap_params")[views, frames]
            if unseen.any():
                params[unseen, :, 3] = 0.0   # (a copy: fancy indexing)
            return to_float16(render_heatmaps(params, self.heatmap_size(source),
                                              self.heatmap_truncate(source))).astype(np.float32)
        if mode == "dense":
            ds = self._source(source)["heatmaps"]
            out = np.empty((len(views),) + ds.shape[2:], dtype=np.float32)
            for v in np.unique(views):
                sel = np.flatnonzero(views == v)
                fr = frames[sel]
                lo, hi = int(fr.min()), int(fr.max()) + 1
                if hi - lo <= 4 * len(fr):  # a contiguous read beats h5py's point selection
                    out[sel] = ds[int(v), lo:hi][fr - lo]
                else:
                    uniq, inv = np.unique(fr, return_inverse=True)
                    out[sel] = ds[int(v), uniq][inv]
            out[unseen] = 0.0
            return out
        raise DwbenchError(f"{self.name}: source {source!r} has no heatmaps (mode 'none'); "
                           f"prepare the store with --heatmaps params or dense", self._store.path)

    def __repr__(self) -> str:
        return f"Sequence({self.name!r}, T={self.n_frames}, V={self.n_views}, sources={self.sources})"


# ==== writer ===================================================================================

@dataclass
class SourceHeatmaps:
    """What to store about one source's heatmaps.

    Attributes:
        mode: ``none``, ``dense`` or ``params``.
        size: H = W px.
        crop_size: side of the (notional) image crop the heatmap is a stride of, px (metadata).
        affine: (V, T, 2, 3) image px -> heatmap px.
        params: (V, T, J, 2, 4) float32 ``[x, y, sigma, amp]`` heatmap px (modes ``params``/``dense``); in
            ``dense`` mode the writer renders them chunk by chunk, so a long sequence never sits in memory.
        dense: (V, T, J, H, W) heatmaps given as such (a detector's output); stored in ``dense`` mode as is.
        truncate: half-width of each mode's window in sigmas when rendering ``params`` (None: untruncated).
    """

    mode: str
    size: int
    crop_size: int
    affine: np.ndarray
    params: np.ndarray | None = None
    dense: np.ndarray | None = None
    truncate: float | None = DEFAULT_TRUNCATE


def _pid_alive(pid: str) -> bool:
    """Whether process ``pid`` (text) still runs (a name that is not a pid counts as gone)."""
    try:
        os.kill(int(pid), 0)
    except (ValueError, ProcessLookupError, OverflowError):
        return False
    except PermissionError:
        return True
    return True


def _dense_compression() -> dict:
    try:
        return dict(hdf5plugin.Blosc(cname="lz4", clevel=5, shuffle=hdf5plugin.Blosc.SHUFFLE))
    except Exception:  # pragma: no cover - plugin missing: plain HDF5 still reads gzip
        return {"compression": "gzip", "compression_opts": 1, "shuffle": True}


def _create(g: h5py.Group, name: str, data: np.ndarray) -> h5py.Dataset:
    data = np.ascontiguousarray(data)
    if data.size < 1024:
        return g.create_dataset(name, data=data, track_times=False)
    # gzip + shuffle, not a plugin codec: every HDF5 reader (MATLAB, pandas) decodes the non-heatmap arrays.
    return g.create_dataset(name, data=data, track_times=False, chunks=True, compression="gzip",
                            compression_opts=4, shuffle=True)


def _part_bytes(seq: SequenceData, heatmaps: dict[str, SourceHeatmaps]) -> int:
    """Upper bound of a part's size in bytes: every array uncompressed (dense heatmaps as float16)."""
    V, T, J = seq.n_views, seq.n_frames, seq.gt3d.shape[1]
    n = 4 * T * J * 3 + len(seq.sources) * 4 * V * T * J * 3
    for hm in heatmaps.values():
        n += 4 * V * T * 6 + (4 * V * T * J * 8 if hm.params is not None else 0)
        n += 2 * V * T * J * hm.size * hm.size if hm.mode == "dense" else 0
    return n


def _check_free_space(out: Path, n_bytes: int) -> None:
    """Refuse a write of about ``n_bytes`` for the store ``out`` that cannot fit, in free space (of its folder) or
    under the process's file-size limit (``ulimit -f``): libhdf5 can crash the process (segfault) when a write
    fails mid-file, so the fault is reported before it starts, with exit status 3."""
    free = shutil.disk_usage(out.parent).free
    need = int(n_bytes) + (1 << 20)
    if free < need:
        raise EnvironmentFault(f"not enough free space on the device: about {need / 2**20:.1f} MiB needed, "
                               f"{free / 2**20:.1f} MiB free (writing the store)", out)
    try:
        import resource

        limit = resource.getrlimit(resource.RLIMIT_FSIZE)[0]
    except (ImportError, OSError, ValueError):
        return
    if limit != resource.RLIM_INFINITY and limit < need:
        raise EnvironmentFault(f"file too large for the file-size limit (ulimit -f): about {need / 2**20:.1f} MiB "
                               f"needed, the limit is {limit / 2**20:.2f} MiB (writing the store)", out)


def _environment_fault(e: BaseException, path: Path) -> DwbenchError | None:
    """The one-line error (exit status 3) a failed HDF5 or OS write of the store ``path`` stands for when the
    machine caused it (a full disk, a file-size limit, a failing device), else None. libhdf5 reports the system's
    errno only inside its message ("... errno = 27, error message = 'File too large' ...")."""
    if not isinstance(e, (OSError, RuntimeError)):
        return None
    code = getattr(e, "errno", None)
    if code not in ENVIRONMENT_ERRNOS:
        found = re.search(r"errno = (\d+)", str(e))
        code = int(found.group(1)) if found else None
    if code not in ENVIRONMENT_ERRNOS:
        return None
    return write_error(OSError(code, os.strerror(code)), path, "the store")


def _part_name(seq_name: str) -> str:
    return seq_name.replace("/", "__") + ".h5"


class StoreWriter:
    """Writes a store crash-safely, one sequence at a time.

    Args:
        out: the store path; its folder must exist and be writable.
        dataset, fps, n_views, joint_names, joint_parents, root_joint, provenance: the file attributes.
        part_key: configuration hash; part files of an earlier run with another key are discarded, those with
            this key are reused (:meth:`has_part`).
    """

    def __init__(self, out: str | os.PathLike, *, dataset: str, fps: float, n_views: int, joint_names: list[str],
                 joint_parents: list[int], root_joint: int, provenance: dict, part_key: str):
        self.out = Path(out)
        folder = self.out.parent
        if not folder.is_dir():
            raise DwbenchError("output folder does not exist", folder)
        self.parts_dir = self.out.with_name(self.out.name + ".parts")
        self.partial = self.out.with_name(self.out.name + ".partial")
        try:  # probe beside the output: <out>.parts/ only appears with the first part written
            probe = folder / f".{self.out.name}.write-probe"
            probe.write_bytes(b"")
            probe.unlink()
        except OSError as e:
            raise DwbenchError(f"cannot write to the output folder: {e.strerror}", folder) from None
        self.attrs = {"schema": SCHEMA, "schema_version": SCHEMA_VERSION, "dataset": dataset, "fps": float(fps),
                      "joint_names": json.dumps(list(joint_names)), "joint_parents": json.dumps(
                          [int(p) for p in joint_parents]),
                      "root_joint": int(root_joint), "n_views": int(n_views), "provenance": _json(provenance)}
        self.part_key = str(part_key)
        self._names: list[str] = []
        self._discard_foreign_parts()

    def _discard_foreign_parts(self) -> None:
        """Remove what is not a complete part with this writer's key (stale partial parts included)."""
        if not self.parts_dir.is_dir():
            return
        for p in sorted(self.parts_dir.iterdir()):
            keep = False
            if p.suffix == ".h5":
                try:
                    with h5py.File(p, "r") as f:
                        keep = _str(f.attrs.get("part_key", "")) == self.part_key
                except OSError:
                    keep = False
            if not keep:
                p.unlink() if p.is_file() else shutil.rmtree(p)

    def abandon(self) -> None:
        """After a failed write: drop partial parts (this process's, and those of processes that are gone), and
        ``<out>.parts/`` if no complete part is left (complete parts stay for the rerun to reuse). A partial part
        of a live process is left alone: a worker orphaned by a killed prepare must not delete the rerun's."""
        for p in self.parts_dir.glob("*.tmp-*"):
            if not _pid_alive(p.name.rsplit("-", 1)[1]) or p.name.endswith(f"-{os.getpid()}"):
                p.unlink(missing_ok=True)
        if self.parts_dir.is_dir() and not any(self.parts_dir.iterdir()):
            self.parts_dir.rmdir()

    def has_part(self, seq_name: str) -> bool:
        """Whether a complete part of ``seq_name`` with this key exists; if so it goes into the store as is."""
        if (self.parts_dir / _part_name(seq_name)).is_file():
            self._names.append(seq_name)
            return True
        return False

    def adopt_part(self, seq_name: str) -> None:
        """Take into the store the part of ``seq_name`` that another process wrote with this writer's key."""
        if not (self.parts_dir / _part_name(seq_name)).is_file():
            raise DwbenchError(f"{seq_name}: its part was not written", self.parts_dir)
        self._names.append(seq_name)

    def write_sequence(self, seq: SequenceData, heatmaps: dict[str, SourceHeatmaps] | None = None) -> None:
        """Write ``seq`` (ground truth, cameras, its 2D sources) and the heatmaps of its sources into a part."""
        seq.validate()
        if seq.n_views != int(self.attrs["n_views"]):
            raise DwbenchError(f"{seq.name}: {seq.n_views} cameras, the store has {self.attrs['n_views']} views")
        final = self.parts_dir / _part_name(seq.name)
        tmp = final.with_name(f"{final.name}.tmp-{os.getpid()}")   # one per writer: no two share a partial part
        _check_free_space(self.out, _part_bytes(seq, heatmaps or {}))
        try:
            self.parts_dir.mkdir(exist_ok=True)
            with h5py.File(tmp, "w", track_order=False) as f:
                f.attrs["part_key"] = self.part_key
                f.attrs["name"] = seq.name
                self._write_group(f.create_group("seq"), seq, heatmaps or {})
            fsync_path(tmp)
            os.replace(tmp, final)
        except BaseException as e:
            self.abandon()
            fault = _environment_fault(e, self.out)
            if fault is not None:  # complete parts stay: freeing space and rerunning resumes
                raise fault from None
            raise
        self._names.append(seq.name)

    def _write_group(self, g: h5py.Group, seq: SequenceData, heatmaps: dict[str, SourceHeatmaps]) -> None:
        g.attrs["subject"] = seq.subject
        g.attrs["action"] = seq.action
        g.attrs["subaction"] = int(seq.subaction)
        g.attrs["split"] = seq.split
        g.attrs["n_frames"] = int(seq.n_frames)
        if not seq.has_gt3d:  # only then, so that stores with ground truth keep their bytes
            g.attrs["has_gt3d"] = 0
        _create(g, "gt3d", np.asarray(seq.gt3d, dtype=np.float32))
        c = g.create_group("cameras")
        cams = seq.cameras
        if len({cam.dist_model for cam in cams}) != 1:
            raise DwbenchError(f"{seq.name}: all cameras of a sequence must share one distortion model")
        _create(c, "K", np.stack([cam.K for cam in cams]))
        _create(c, "R", np.stack([cam.R for cam in cams]))
        _create(c, "t", np.stack([cam.t for cam in cams]))
        _create(c, "dist", np.stack([cam.dist for cam in cams]))
        _create(c, "image_size", np.array([cam.image_size for cam in cams], dtype=np.int32))
        c.attrs["dist_model"] = cams[0].dist_model
        c.attrs["names"] = json.dumps([cam.name for cam in cams])
        srcs = g.create_group("sources")
        for name in sorted(seq.sources):
            self._write_source(srcs.create_group(name), seq, name, heatmaps.get(name))

    def _write_source(self, g: h5py.Group, seq: SequenceData, name: str, hm: SourceHeatmaps | None) -> None:
        s = seq.sources[name]
        _create(g, "keypoints", np.asarray(s.keypoints, dtype=np.float32))
        _create(g, "confidence", np.asarray(s.confidence, dtype=np.float32))
        g.attrs["attrs"] = _json(s.attrs)
        mode = "none" if hm is None else hm.mode
        if mode not in HEATMAP_MODES:
            raise DwbenchError(f"unknown heatmap mode {mode!r} (known: {', '.join(HEATMAP_MODES)})")
        g.attrs["heatmap_mode"] = mode
        if hm is None:
            return
        g.attrs["heatmap_size"] = int(hm.size)
        g.attrs["crop_size"] = int(hm.crop_size)
        V, T, J = seq.n_views, seq.n_frames, seq.gt3d.shape[1]
        _create(g, "heatmap_affine", np.asarray(hm.affine, dtype=np.float32).reshape(V, T, 2, 3))
        if hm.params is not None:
            params = np.asarray(hm.params, dtype=np.float32)
            if params.shape != (V, T, J, 2, 4):
                raise DwbenchError(f"{seq.name}: source {name!r} heatmap params must be (V, T, J, 2, 4), "
                                   f"got {params.shape}")
            _create(g, "heatmap_params", params)
            if hm.truncate is not None:
                g.attrs["heatmap_truncate"] = float(hm.truncate)
        if mode != "dense":
            return
        shape = (V, T, J, hm.size, hm.size)
        chunks = (1, min(DENSE_FRAMES_PER_CHUNK, T), J, hm.size, hm.size)
        ds = g.create_dataset("heatmaps", shape=shape, dtype=np.float16, chunks=chunks, track_times=False,
                              **_dense_compression())
        step = 8 * DENSE_FRAMES_PER_CHUNK  # frames per block: whole chunks, a few MB in memory
        for v in range(V):
            for t0 in range(0, T, step):
                t1 = min(T, t0 + step)
                if hm.dense is not None:
                    block = to_float16(np.asarray(hm.dense[v, t0:t1], dtype=np.float32))
                elif hm.params is not None:
                    block = to_float16(render_heatmaps(params[v, t0:t1], hm.size, hm.truncate))
                else:
                    raise DwbenchError(f"{seq.name}: source {name!r}: dense mode needs heatmaps or params")
                ds[v, t0:t1] = block

    def finish(self) -> Path:
        """Assemble the parts written or reused in this run (sorted by name) into ``<out>``; remove the parts."""
        if not self._names:
            raise DwbenchError("no sequences to write", self.out)
        if self.partial.exists():
            self.partial.unlink()
        _check_free_space(self.out, sum((self.parts_dir / _part_name(n)).stat().st_size
                                               for n in set(self._names)))
        try:
            with h5py.File(self.partial, "w") as f:
                for k in ("schema", "schema_version", "dataset", "fps", "joint_names", "joint_parents",
                          "root_joint", "n_views", "provenance"):
                    f.attrs[k] = self.attrs[k]
                seqs = f.create_group("sequences")
                for name in sorted(set(self._names)):
                    subject, rest = name.split("/", 1)
                    sg = seqs.require_group(subject)
                    with h5py.File(self.parts_dir / _part_name(name), "r") as part:
                        part.copy(part["seq"], sg, name=rest)
            fsync_path(self.partial)
            os.replace(self.partial, self.out)
        except (OSError, RuntimeError) as e:
            fault = _environment_fault(e, self.out)
            if fault is None:
                raise
            self.partial.unlink(missing_ok=True)  # the parts stay: a rerun assembles the store from them
            raise fault from None
        shutil.rmtree(self.parts_dir, ignore_errors=True)
        return self.out
