"""A researcher's own heatmaps as a 2D source of ``dwbench prepare`` (``--source heatmaps:PATH``).

The import format is ``data_specs/heatmaps.md``: one HDF5 file with a group per sequence, a folder of one
``.h5``/``.npz`` file per sequence, or one ``.npz`` with keys ``<sequence>/heatmaps``... Per sequence:
``heatmaps`` (V, T, J, H, W), ``affine`` (V, T, 2, 3) image px -> heatmap px, the channel names ``joints``
(joined to h36m17 by name, :mod:`dwbench.data.joints`) and optionally ``frames`` (T,) the sequence frames the
rows stand for. HDF5 is read with h5py and npz without pickle; object data is refused. Locating a sequence's
arrays and checking its views, frames and channel names (:func:`open_sequence`) is shared with the keypoint
import (``--source keypoints:PATH``, :mod:`dwbench.data.keypoint_import`).

A sequence is never held whole: :class:`ImportedHeatmaps` reads, maps and pads blocks of
:data:`BLOCK_FRAMES` frames of one view, once to decode the keypoints and again while the store writer
compresses them, so a worker's memory does not grow with the clip's length. Non-square maps are padded to
square (S = max(H, W)) with zeros at the bottom or right: heatmap px keep their coordinates, so the affine is
unchanged, and every consumer of the store sees S x S maps.
"""

from __future__ import annotations

import zipfile
from pathlib import Path

import numpy as np

from ..errors import DwbenchError
from .joints import channel_plan, map_heatmaps
from .specs import skeleton

#: frames of one view read, mapped and decoded at a time (~10 MB per 17 x 64 x 64 float32 block of 128 frames)
BLOCK_FRAMES = 128
SUFFIXES = (".h5", ".hdf5", ".npz")


def _text_list(value, what: str, where: str, path) -> list[str]:
    """Channel names stored as an array or list of text (HDF5 attribute or npz array of str)."""
    arr = np.asarray(value)
    if arr.ndim == 0 and arr.dtype.kind in "SU":          # one text: comma separated names
        return [s.strip() for s in str(arr.item() if arr.dtype.kind == "U" else arr.item().decode()).split(",")]
    if arr.ndim != 1 or not all(isinstance(x, (str, bytes, np.str_, np.bytes_)) for x in arr.tolist()):
        raise DwbenchError(f"{where}: {what} must be a list of channel names (text), got {arr.dtype} {arr.shape}",
                           path)
    return [x.decode() if isinstance(x, bytes) else str(x) for x in arr.tolist()]


# -- readers: rows of one view of the heatmaps array, and the small arrays whole --------------------------------

class _H5Reader:
    """A sequence's arrays in an HDF5 group (the ``main`` array, e.g. ``heatmaps``, the ``required`` ones such as
    ``affine``, optional ones such as ``frames``; attribute ``joints``)."""

    def __init__(self, path: Path, group: str | None, where: str, main: str = "heatmaps",
                 required: tuple[str, ...] = ("affine",)):
        import h5py

        self.path, self.group, self.where, self.main, self.required = path, group, where, main, required
        try:
            self.f = h5py.File(path, "r")
        except OSError as e:
            raise DwbenchError(f"cannot read the HDF5 file (truncated or not HDF5?): {e}", path) from None
        node = self.f if group is None else self.f.get(group)
        if not isinstance(node, h5py.Group):
            have = ", ".join(_h5_sequences(self.f, main)[:6]) or "none"
            raise DwbenchError(f"no group {group!r} for sequence {where} (sequence groups found: {have}; names as "
                               f"`dwbench inspect STORE --sequences` prints them)", path)
        self.g = node
        self.hm = self._dataset(main, required=True)

    def _dataset(self, key: str, required: bool = False):
        import h5py

        node = self.g.get(key)
        if node is None and not required:
            return None
        if not isinstance(node, h5py.Dataset):
            raise DwbenchError(f"{self.where}: no {key!r} array in the group", self.path)
        if node.dtype.kind not in "iuf":
            raise DwbenchError(f"{self.where}: {key!r} holds {node.dtype} data, not numbers (object, text or "
                               f"compound arrays are refused)", self.path)
        return node

    @property
    def shape(self) -> tuple[int, ...]:
        return tuple(self.hm.shape)

    def small(self, key: str):
        ds = self._dataset(key, required=key in self.required)
        return None if ds is None else ds[()]

    def joints(self):
        for attrs in (self.g.attrs, self.f.attrs):
            if "joints" in attrs:
                return attrs["joints"]
        return None

    def rows(self, v: int, r0: int, r1: int) -> np.ndarray:
        return self.hm[v, r0:r1]


def _h5_sequences(f, main: str = "heatmaps") -> list[str]:
    import h5py

    out = []
    f.visit(lambda name: out.append(name.rsplit("/", 1)[0]) if name.endswith(f"/{main}")
            and isinstance(f[name], h5py.Dataset) else None)
    return sorted(out)


class _NpzReader:
    """A sequence's arrays in an npz (keys ``<prefix>heatmaps``...): the small ones through ``np.load`` without
    pickle, the ``main`` array (the heatmaps) streamed row by row out of its zip member (an npz member cannot be
    memory-mapped) or read whole through ``small``."""

    def __init__(self, path: Path, prefix: str, where: str, main: str = "heatmaps",
                 required: tuple[str, ...] = ("affine",)):
        self.path, self.prefix, self.where, self.main, self.required = path, prefix, where, main, required
        try:
            self.z = np.load(path, allow_pickle=False)
            self.zip = zipfile.ZipFile(path)
        except (OSError, ValueError, zipfile.BadZipFile, EOFError) as e:
            raise DwbenchError(f"cannot read the npz file (truncated, or not an npz?): {e}", path) from None
        if f"{prefix}{main}" not in self.z.files:
            raise DwbenchError(f"no '{prefix}{main}' array for sequence {where}", path)
        self.member = self.zip.open(f"{prefix}{main}.npy")
        try:
            version = np.lib.format.read_magic(self.member)
            read = np.lib.format.read_array_header_1_0 if version == (1, 0) else np.lib.format.read_array_header_2_0
            self._shape, fortran, self.dtype = read(self.member)
        except ValueError as e:
            raise DwbenchError(f"{where}: cannot read the '{main}' array header: {e}", path) from None
        if self.dtype.hasobject or self.dtype.kind not in "iuf":
            raise DwbenchError(f"{where}: '{main}' holds {self.dtype} data, not numbers (pickled object arrays "
                               f"are refused)", path)
        self.fortran = fortran                  # only streaming needs C order: np.load reads either
        self.offset = self.member.tell()

    @property
    def shape(self) -> tuple[int, ...]:
        return tuple(self._shape)

    def small(self, key: str):
        k = f"{self.prefix}{key}"
        if k not in self.z.files:
            if key in self.required:
                raise DwbenchError(f"no '{k}' array for sequence {self.where}", self.path)
            return None
        try:
            return self.z[k]
        except ValueError:
            raise DwbenchError(f"{self.where}: '{k}' contains pickled (object) data, which is refused", self.path) \
                from None

    def joints(self):
        for k in (f"{self.prefix}joints", "joints"):
            if k in self.z.files:
                try:
                    return self.z[k]
                except ValueError:
                    raise DwbenchError(f"{self.where}: '{k}' contains pickled (object) data, which is refused "
                                       f"(save the names as a str array)", self.path) from None
        return None

    def rows(self, v: int, r0: int, r1: int) -> np.ndarray:
        if self.fortran:
            raise DwbenchError(f"{self.where}: '{self.main}' is stored in Fortran order; save it C-contiguous "
                               f"(np.ascontiguousarray)", self.path)
        V, T = self._shape[:2]
        row = int(np.prod(self._shape[2:], dtype=np.int64))
        # a seek forward in a deflated member decompresses up to it; the blocks come in file order, so each
        # byte is decompressed about once per pass
        self.member.seek(self.offset + (v * T + r0) * row * self.dtype.itemsize)
        n = (r1 - r0) * row
        data = self.member.read(n * self.dtype.itemsize)
        if len(data) != n * self.dtype.itemsize:
            raise DwbenchError(f"{self.where}: the '{self.main}' array is truncated", self.path)
        return np.frombuffer(data, dtype=self.dtype).reshape((r1 - r0,) + tuple(self._shape[2:]))


def _reader(path: Path, seq_name: str, main: str = "heatmaps", required: tuple[str, ...] = ("affine",)):
    """The reader of sequence ``seq_name`` (``"S9/Walking_1"``) in the import at ``path`` whose arrays are
    ``main`` (``heatmaps`` or ``keypoints``) and ``required``."""
    if path.is_dir():
        subject, _, rest = seq_name.partition("/")
        tried = []
        for stem in (Path(subject) / rest, Path(f"{subject}__{rest}")):
            for suffix in SUFFIXES:
                f = path / stem.with_name(stem.name + suffix)
                tried.append(str(f.relative_to(path)))
                if f.is_file():
                    return (_NpzReader(f, "", seq_name, main, required) if suffix == ".npz"
                            else _H5Reader(f, None, seq_name, main, required))
        raise DwbenchError(f"no file for sequence {seq_name} (looked for {', '.join(tried[:3])}, ...)", path)
    if not path.is_file():
        raise DwbenchError(f"no such {main} file or folder", path)
    if path.suffix.lower() == ".npz":
        return _NpzReader(path, f"{seq_name}/", seq_name, main, required)
    if path.suffix.lower() in (".h5", ".hdf5"):
        return _H5Reader(path, seq_name, seq_name, main, required)
    raise DwbenchError(f"a {main} import is an .h5/.hdf5 file, an .npz file or a folder of them "
                       f"(data_specs/heatmaps.md)", path)


def files_of(path: str | Path, kind: str = "heatmaps") -> list[Path]:
    """The files an import consists of (for the provenance hash): ``path`` itself, or a folder's sequence files
    (a ``keypoints`` import's folder also its per-view ``.json`` files, :mod:`dwbench.data.keypoint_import`)."""
    path = Path(path)
    if path.is_dir():
        suffixes = SUFFIXES + ((".json",) if kind == "keypoints" else ())
        return sorted(p for p in path.rglob("*") if p.is_file() and p.suffix.lower() in suffixes)
    return [path]


# -- one sequence's import ------------------------------------------------------------------------------------

def open_sequence(path: str | Path, seq_name: str, n_views: int, n_frames: int, *, main: str, layout: str,
                  required: tuple[str, ...] = ()):
    """Locate and check sequence ``seq_name`` of an import (heatmaps or keypoints): the part both share.

    Args:
        path: the import (one .h5/.hdf5 with a group per sequence, a folder of per-sequence files, one .npz).
        seq_name: the sequence (``"S9/Walking_1"``).
        n_views, n_frames: V and T of the sequence as the converter yields it.
        main: the per-sequence array (``"heatmaps"`` (V, T, J, H, W) or ``"keypoints"`` (V, T, J, 2)); its
            first three axes are views, file rows and channels.
        layout: its axes as the refusal prints them (``"(V, T, J, H, W)"``); their count is checked.
        required: other arrays the sequence must have (``("affine",)``).

    Returns:
        (reader, names, rows): the reader (``.shape`` of ``main``, ``.small(key)`` reads a whole array or None,
        ``.rows(v, r0, r1)`` rows of ``main``, ``.path``), the J channel names (checked to give every h36m17
        joint, :func:`dwbench.data.joints.channel_plan`) and rows (T,) int64: the file row of each sequence frame.
        Every refusal is one line naming the sequence.
    """
    r = _reader(Path(path), seq_name, main, required)
    where = seq_name
    if len(r.shape) != layout.count(",") + 1:
        raise DwbenchError(f"{where}: {main} must be {layout}, got {r.shape}", r.path)
    V, T_file, J = r.shape[:3]
    if V != n_views:
        raise DwbenchError(f"{where}: {main} have {V} views, the sequence has {n_views}", r.path)
    raw = r.joints()
    if raw is None:
        if J != 17:
            raise DwbenchError(f"{where}: {J} channels and no 'joints' attribute naming them "
                               f"(data_specs/heatmaps.md)", r.path)
        names = list(skeleton("h36m17").names)
    else:
        names = _text_list(raw, "'joints'", where, r.path)
    if len(names) != J:
        raise DwbenchError(f"{where}: 'joints' names {len(names)} channels, the {main} have {J}", r.path)
    try:                                                           # refuses a set that lacks a joint, naming it
        channel_plan(names, f"{where}: ")
    except DwbenchError as e:
        raise DwbenchError(e.message, r.path) from None
    frames = r.small("frames")
    if frames is None:
        if T_file != n_frames:
            raise DwbenchError(f"{where}: {main} have {T_file} frames, the sequence has {n_frames} (`dwbench "
                               f"inspect STORE --sequences`); give 'frames' (the sequence frame of each row) "
                               f"for a file that covers more", r.path)
        rows = np.arange(n_frames)
    else:
        rows = _frame_rows(np.asarray(frames), T_file, n_frames, where, r.path, main)
    return r, names, rows


def _frame_rows(frames: np.ndarray, T_file: int, n_frames: int, where: str, path, main: str) -> np.ndarray:
    """Row of the file for each sequence frame 0..T-1, from ``frames`` (T_file,) (sequence frame of each row)."""
    if frames.shape != (T_file,) or frames.dtype.kind not in "iu":
        raise DwbenchError(f"{where}: 'frames' must be {T_file} integers (one per row of {main}), got "
                           f"{frames.dtype} {frames.shape}", path)
    if len(np.unique(frames)) != T_file:
        raise DwbenchError(f"{where}: 'frames' lists a frame twice", path)
    row_of = {int(f): i for i, f in enumerate(frames)}
    missing = [t for t in range(n_frames) if t not in row_of]
    if missing:
        raise DwbenchError(f"{where}: 'frames' lacks {len(missing)} of the sequence's {n_frames} frames (first: "
                           f"{missing[0]}); every frame needs {main}", path)
    return np.array([row_of[t] for t in range(n_frames)], dtype=np.int64)


class ImportedHeatmaps:
    """The h36m17 heatmaps of one sequence in an import, read lazily.

    Indexing ``[v, t0:t1]`` gives (t1 - t0, 17, S, S) float32: the file's rows for those sequence frames, joined
    to h36m17 (:func:`dwbench.data.joints.map_heatmaps`), padded to S x S. ``affine`` is (V, T, 2, 3) float64
    image px -> heatmap px (the padding leaves it unchanged). :meth:`decode` gives the keypoints.

    Args:
        path: the import (file or folder).
        seq_name: the sequence (``"S9/Walking_1"``).
        n_views, n_frames: V and T of the sequence as the converter yields it.
    """

    def __init__(self, path: str | Path, seq_name: str, n_views: int, n_frames: int):
        self.path, self.name = Path(path), seq_name
        r, self.names, self.rows = open_sequence(path, seq_name, n_views, n_frames, main="heatmaps",
                                                 layout="(V, T, J, H, W)", required=("affine",))
        self.reader, where = r, seq_name
        V, T_file, J, H, W = r.shape
        if min(H, W) < 2:
            raise DwbenchError(f"{where}: heatmaps of {H} x {W} px are too small", r.path)
        affine = np.asarray(r.small("affine"))
        if affine.dtype.kind not in "iuf" or affine.shape != (V, T_file, 2, 3):
            raise DwbenchError(f"{where}: affine must be (V={V}, T={T_file}, 2, 3) numbers like the heatmaps, got "
                               f"{affine.dtype} {affine.shape}", r.path)
        self.affine = affine[:, self.rows].astype(np.float64)
        if not np.all(np.isfinite(self.affine)) or np.any(np.abs(np.linalg.det(self.affine[..., :2])) < 1e-12):
            raise DwbenchError(f"{where}: affine has NaN, inf or singular (non-invertible) values", r.path)
        self.size = max(H, W)
        self.hw = (H, W)
        self.shape = (V, n_frames, 17, self.size, self.size)

    def _raw(self, v: int, t0: int, t1: int) -> np.ndarray:
        """The file's rows of sequence frames t0..t1 of view ``v`` (t1 - t0, J, H, W), read as contiguous runs."""
        rows = self.rows[t0:t1]
        if rows.size and np.all(np.diff(rows) == 1):
            return np.asarray(self.reader.rows(v, int(rows[0]), int(rows[-1]) + 1))
        return np.stack([np.asarray(self.reader.rows(v, int(r), int(r) + 1))[0] for r in rows])

    def block(self, v: int, t0: int, t1: int, pad: bool = True) -> np.ndarray:
        """(t1 - t0, 17, S, S) float32 h36m17 heatmaps of view ``v`` (unpadded H x W with ``pad=False``)."""
        raw = self._raw(v, t0, t1)                                  # the file's dtype: map_heatmaps casts
        if raw.dtype.kind == "f" and not np.all(np.isfinite(raw)):
            raise DwbenchError(f"{self.name}: heatmaps of view {v} have NaN or inf values (frames {t0}..{t1 - 1})",
                               self.reader.path)
        hm = map_heatmaps(raw, self.names)
        H, W = self.hw
        if not pad or H == W:
            return hm
        out = np.zeros(hm.shape[:-2] + (self.size, self.size), np.float32)
        out[..., :H, :W] = hm
        return out

    def __getitem__(self, index) -> np.ndarray:
        v, frames = index
        if not isinstance(frames, slice) or frames.step not in (None, 1):
            raise TypeError("ImportedHeatmaps is indexed [view, t0:t1]")
        t0, t1, _ = frames.indices(self.shape[1])
        return self.block(int(v), t0, t1)

    def __len__(self) -> int:
        return self.shape[0]

    def decode(self) -> tuple[np.ndarray, np.ndarray]:
        """Keypoints (V, T, 17, 2) float32 image px and confidence (V, T, 17) float32 in [0, 1]: each map's argmax
        with sub-pixel refinement (:func:`dwbench.data.heatmaps.decode_heatmaps`) through the inverse affine; the
        confidence is its peak clipped to [0, 1]."""
        from ..geometry.camera import apply_affine, invert_affine
        from .heatmaps import decode_heatmaps

        V, T = self.shape[:2]
        kp = np.zeros((V, T, 17, 2), np.float32)
        conf = np.zeros((V, T, 17), np.float32)
        inv = invert_affine(self.affine)
        for v in range(V):
            for t0 in range(0, T, BLOCK_FRAMES):
                t1 = min(T, t0 + BLOCK_FRAMES)
                coords, peak = decode_heatmaps(self.block(v, t0, t1, pad=False))
                kp[v, t0:t1] = apply_affine(inv[v, t0:t1], coords)
                conf[v, t0:t1] = np.clip(peak, 0, 1)
        return kp, conf
