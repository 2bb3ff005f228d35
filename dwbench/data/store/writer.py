"""Writing a store: :class:`StoreWriter`, crash-safe: one part file per sequence under ``<out>.parts/``, assembled
into ``<out>.partial`` and renamed onto ``<out>`` only when complete."""

from __future__ import annotations

import json
import os
import re
import shutil
from dataclasses import dataclass
from pathlib import Path
from typing import Any

import h5py
import hdf5plugin  # noqa: F401  (registers the Blosc filter the dense heatmaps are compressed with)
import numpy as np

from ...errors import ENVIRONMENT_ERRNOS, DwbenchError, EnvironmentFault, write_error
from ...outputs import fsync_path
from ..heatmaps import DEFAULT_TRUNCATE, render_heatmaps, to_float16
from ..prepare_spec import HEATMAP_MODES
from ..reading import camera_arrays
from ..sequence import SequenceData
from .layout import DENSE_FRAMES_PER_CHUNK, SCHEMA, SCHEMA_VERSION, as_str, json_text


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


def environment_fault(e: BaseException, path: Path) -> DwbenchError | None:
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
        self.attrs: dict[str, Any] = {
            "schema": SCHEMA, "schema_version": SCHEMA_VERSION, "dataset": dataset, "fps": float(fps),
            "joint_names": json.dumps(list(joint_names)), "joint_parents": json.dumps([int(p) for p in joint_parents]),
            "root_joint": int(root_joint), "n_views": int(n_views), "provenance": json_text(provenance)}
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
                        keep = as_str(f.attrs.get("part_key", "")) == self.part_key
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
            fault = environment_fault(e, self.out)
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
        arrays, dist_model, names = camera_arrays(seq.cameras, seq.name)
        for key, value in arrays.items():
            _create(c, key, value)
        c.attrs["dist_model"] = dist_model
        c.attrs["names"] = json.dumps(names)
        srcs = g.create_group("sources")
        for name in sorted(seq.sources):
            self._write_source(srcs.create_group(name), seq, name, heatmaps.get(name))

    def _write_source(self, g: h5py.Group, seq: SequenceData, name: str, hm: SourceHeatmaps | None) -> None:
        s = seq.sources[name]
        _create(g, "keypoints", np.asarray(s.keypoints, dtype=np.float32))
        _create(g, "confidence", np.asarray(s.confidence, dtype=np.float32))
        g.attrs["attrs"] = json_text(s.attrs)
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
            fault = environment_fault(e, self.out)
            if fault is None:
                raise
            self.partial.unlink(missing_ok=True)  # the parts stay: a rerun assembles the store from them
            raise fault from None
        shutil.rmtree(self.parts_dir, ignore_errors=True)
        return self.out
