"""What a sequence hands a method, computed one way whatever holds its arrays (an HDF5 store or memory).

:class:`SequenceReading` turns a sequence's stored arrays into what methods read (``data_specs/store.md``):
keypoints with missed detections marked and checked, heatmaps rendered from their parameters (``params``: float32
render rounded through float16) or read as stored (``dense`` float16), an empty map for a joint not seen. The
store's :class:`dwbench.data.store.Sequence` (arrays in a file) and :class:`dwbench.data.arrays.ArraySequence`
(arrays in memory) both derive from it, so the two give the same bits. :func:`camera_arrays` is how cameras are
stored and :func:`cameras_from_arrays` how they are read back, for both.
"""

from __future__ import annotations

from typing import TYPE_CHECKING, Any

import numpy as np

from ..errors import DwbenchError
from ..geometry.camera import Camera
from .heatmaps import render_heatmaps, to_float16
from .sequence import mark_missing

if TYPE_CHECKING:
    from pathlib import Path

#: the stored camera arrays, in the order they are written
CAMERA_ARRAYS = ("K", "R", "t", "dist", "image_size")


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


def camera_arrays(cameras: list[Camera], where: str) -> tuple[dict[str, np.ndarray], str, list]:
    """The V cameras as a store holds them: arrays ``K`` (V, 3, 3) px, ``R`` (V, 3, 3), ``t`` (V, 3) mm, ``dist``
    (V, n), ``image_size`` (V, 2) int32 px (in :data:`CAMERA_ARRAYS` order), the one distortion model and the
    names. Cameras with different distortion models (or numbers of coefficients) are a DwbenchError naming
    ``where`` (the sequence)."""
    if len({cam.dist_model for cam in cameras}) != 1:
        raise DwbenchError(f"{where}: all cameras of a sequence must share one distortion model")
    if len({cam.dist.shape for cam in cameras}) != 1:
        counts = ", ".join(str(n) for n in sorted({cam.dist.shape[0] for cam in cameras}))
        raise DwbenchError(f"{where}: all cameras of a sequence must have the same number of distortion "
                           f"coefficients, got {counts}")
    arrays = {"K": np.stack([cam.K for cam in cameras]), "R": np.stack([cam.R for cam in cameras]),
              "t": np.stack([cam.t for cam in cameras]), "dist": np.stack([cam.dist for cam in cameras]),
              "image_size": np.array([cam.image_size for cam in cameras], dtype=np.int32)}
    return arrays, cameras[0].dist_model, [cam.name for cam in cameras]


def cameras_from_arrays(arrays: dict, dist_model: str, names: list, where: str, path) -> list[Camera]:
    """The V cameras of stored arrays (:func:`camera_arrays`' form): each array checked finite, each camera by
    :class:`Camera` (a DwbenchError names ``where``, the sequence, and ``path``, the file or None)."""
    K, R, t, dist, size = (checked_array(arrays[k], f"{where}/cameras/{k}", path) for k in CAMERA_ARRAYS)
    try:
        return [Camera(K=K[v], R=R[v], t=t[v], dist=dist[v], dist_model=dist_model,
                       image_size=(int(size[v, 0]), int(size[v, 1])), name=names[v]) for v in range(len(K))]
    except DwbenchError as e:
        raise DwbenchError(f"{where}: {e.message}", path) from None


class SequenceReading:
    """The reading methods of a sequence, over what a subclass stores.

    A subclass provides ``name``, ``n_views`` (V), ``n_frames`` (T), ``n_joints`` (J), ``cameras``, ``_path`` (the
    file errors name, or None), ``heatmap_mode(source)``, ``heatmap_size(source)``, ``heatmap_truncate(source)``,
    ``_read_small(source, key)`` (the stored array ``keypoints`` (V, T, J, 2) float32 px, ``confidence`` (V, T, J)
    float32, ``heatmap_affine`` (V, T, 2, 3) float32, ``heatmap_params`` (V, T, J, 2, 4) float32 heatmap px; a
    DwbenchError where absent) and ``_dense(source)`` (the stored (V, T, J, H, W) float16 heatmaps, indexable as
    ``[v, lo:hi]`` and ``[v, int array]``).
    """

    if TYPE_CHECKING:   # what a subclass provides (declared for the type checker only)
        name: str
        n_views: int
        n_frames: int

        @property
        def n_joints(self) -> int: ...
        @property
        def cameras(self) -> list[Camera]: ...
        @property
        def _path(self) -> Path | None: ...

        def heatmap_mode(self, source: str) -> str: ...
        def heatmap_size(self, source: str) -> int: ...
        def heatmap_truncate(self, source: str) -> float | None: ...
        def _read_small(self, source: str, key: str) -> np.ndarray: ...
        def _dense(self, source: str) -> Any: ...
    else:
        _path = None

    def keypoints(self, source: str) -> tuple[np.ndarray, np.ndarray]:
        """2D joints (V, T, J, 2) px in the original images, and confidence (V, T, J) in [0, 1]; confidence 0 is a
        joint not seen (a NaN keypoint, which another tool's store may hold for it, reads as that: Source2D)."""
        where = f"{self.name}/sources/{source}"
        kp, conf = mark_missing(self._read_small(source, "keypoints"), self._read_small(source, "confidence"))
        # the writer never stores non-finite values: a damaged or hand-edited store
        kp = checked_array(kp, f"{where}/keypoints", self._path)
        # >= 0 (a detector's heatmap peak may exceed 1 by a few % where two modes overlap: Source2D)
        conf = checked_array(conf, f"{where}/confidence", self._path, lo=0.0)
        return kp, conf

    def has_heatmaps(self, source: str) -> bool:
        return self.heatmap_mode(source) != "none"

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
        return (int(self.n_joints), s, s)

    def heatmaps_at(self, source: str, views, frames) -> np.ndarray:
        """Heatmaps of paired (view, frame) indices: ``views``, ``frames`` (N,) int -> (N, J, H, W) float32."""
        views = np.asarray(views, dtype=np.int64).reshape(-1)
        frames = np.asarray(frames, dtype=np.int64).reshape(-1)
        if views.shape != frames.shape:
            raise DwbenchError(f"heatmaps_at: views {views.shape} and frames {frames.shape} must pair up")
        if views.size and (views.min() < 0 or views.max() >= self.n_views
                           or frames.min() < 0 or frames.max() >= self.n_frames):
            raise DwbenchError(f"{self.name}: view/frame index out of range "
                               f"(V={self.n_views}, T={self.n_frames})", self._path)
        mode = self.heatmap_mode(source)
        # a joint not seen (confidence 0) has an empty heatmap, whatever its placeholder would render
        unseen = ~(self._read_small(source, "confidence")[views, frames] > 0) if mode != "none" else None
        if mode == "params":
            params = self._read_small(source, "heatmap_params")[views, frames]
            assert unseen is not None       # mode is not "none"
            if unseen.any():
                params[unseen, :, 3] = 0.0   # (a copy: fancy indexing)
            return to_float16(render_heatmaps(params, self.heatmap_size(source),
                                              self.heatmap_truncate(source))).astype(np.float32)
        if mode == "dense":
            ds = self._dense(source)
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
                           f"prepare the store with --heatmaps params or dense", self._path)
