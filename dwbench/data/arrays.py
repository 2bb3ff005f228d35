"""A sequence held in memory: what a one-sequence store of the same arrays hands a method, with no file written.

:class:`ArraySequence` takes V cameras and 2D sources (:class:`dwbench.data.sequence.Source2D`) and holds them as
:func:`dwbench.data.prepare.build_store` with ``heatmaps="params", crop_from="source"`` stores them: keypoints and
confidence float32, each source's crops around its own seen 2D joints (image px -> heatmap px affines, stored
float32), Gaussian parameters (float32 heatmap px) rendered on read, or a source's own heatmaps kept as float16
(``dense``, with their own affine). It reads them through the store's own reading methods
(:class:`dwbench.data.reading.SequenceReading`), so a method sees the same bits either way. It checks what
``build_store`` checks of such a sequence, with the same one-line :class:`DwbenchError` messages.

It has no 3D ground truth at all: it is what :func:`dwbench.predict` runs a method on (wrapped in
:class:`dwbench.methods.observations.Observations`, as ``dwbench run`` wraps a store's sequence).
"""

from __future__ import annotations

import dataclasses
import json

import numpy as np

from ..errors import DwbenchError
from ..geometry.camera import Camera
from . import specs
from .heatmaps import check_truncate, crop_boxes, default_sigma, heatmap_affines, to_float16
from .prepare import source_heatmaps
from .prepare_spec import CROP_SIZE, DEFAULT_TRUNCATE, HEATMAP_SIZE
from .reading import SequenceReading, camera_arrays, cameras_from_arrays, checked_array
from .sequence import Source2D
from .store import SourceHeatmaps, json_text


class ArraySequence(SequenceReading):
    """One multi-view sequence in memory, read like a store's :class:`dwbench.data.store.Sequence`.

    Args:
        subject, action, subaction: its identity; ``name`` is ``"<subject>/<action>_<subaction>"``.
        cameras: V :class:`Camera` (world -> camera, mm, original-image px), in view order.
        fps: frame rate, Hz.
        sources: 2D sources by name, each (V, T, J, 2) px keypoints and (V, T, J) confidence (the 17 h36m17
            joints), optionally with their own (V, T, J, H, H) heatmaps and (V, T, 2, 3) heatmap affine.
        heatmap_size, crop_size, sigma, truncate: as :func:`dwbench.data.prepare.build_store` takes them (heatmap
            px; crop_size image px, metadata only; sigma None = heatmap_size / 32; truncate in sigmas).

    Attributes:
        name, subject, action, subaction; n_frames (T), n_views (V), fps (Hz), n_joints (J); cameras (the V
        cameras as a store reads them back); sources (sorted names).

    Raises:
        DwbenchError (one line, naming the sequence) for what ``build_store`` refuses: a bad heatmap size, frame
        rate, shape, infinite keypoints, NaN or negative confidence, cameras that are not cameras or mix
        distortion models; also given heatmaps or affines whose shapes do not fit the keypoints.
    """

    def __init__(self, *, subject: str, action: str, subaction: int, cameras: list[Camera], fps: float,
                 sources: dict[str, Source2D], heatmap_size: int = HEATMAP_SIZE, crop_size: int = CROP_SIZE,
                 sigma: float | None = None, truncate: float | None = DEFAULT_TRUNCATE):
        self.subject, self.action, self.subaction = str(subject), str(action), int(subaction)
        self.name = f"{self.subject}/{self.action}_{self.subaction}"
        name = self.name
        # build_store's options
        if int(heatmap_size) < 4 or int(crop_size) < 1:
            raise DwbenchError(f"heatmap size must be >= 4 px and crop size >= 1 px, got {heatmap_size}, {crop_size}")
        size = int(heatmap_size)
        sigma = default_sigma(heatmap_size) if sigma is None else float(sigma)
        truncate = check_truncate(truncate)
        if not sources:
            raise DwbenchError("no 2D source given")
        # SequenceData.validate's checks, T and J from the sources (there is no ground truth to take them from)
        if not (np.isfinite(fps) and fps > 0):
            raise DwbenchError(f"{name}: frame rate must be positive, got {fps}")
        cams = list(cameras)
        if not cams:
            raise DwbenchError(f"{name}: no cameras")
        V = len(cams)
        first = np.shape(sources[sorted(sources)[0]].keypoints)
        if len(first) != 4 or first[0] != V or first[1] < 1 or first[3] != 2:
            raise DwbenchError(f"{name}: source {sorted(sources)[0]!r} keypoints must be (V={V}, T, J, 2) with "
                               f"T >= 1, got {first}")
        T, J = int(first[1]), int(first[2])
        for src_name, s in sources.items():
            kp = np.asarray(s.keypoints)
            if kp.shape != (V, T, J, 2):
                raise DwbenchError(f"{name}: source {src_name!r} keypoints must be (V={V}, T={T}, J={J}, 2), "
                                   f"got {kp.shape}")
            # (before the finiteness: a NaN keypoint becomes a missed detection only with a confidence to mark)
            if np.asarray(s.confidence).shape != (V, T, J):
                raise DwbenchError(f"{name}: source {src_name!r} confidence must be (V, T, J), "
                                   f"got {np.asarray(s.confidence).shape}")
            if not np.all(np.isfinite(kp)):  # NaN ones were missed detections (Source2D), inf is an error
                raise DwbenchError(f"{name}: source {src_name!r} has infinite keypoints")
        skel = specs.skeleton("h36m17")
        if J != skel.n_joints:
            raise DwbenchError(f"{name}: {J} joints, dwbench reads the {skel.n_joints} h36m17 joints")
        self.n_joints: int      # SequenceReading's n_joints (a property of a store's sequence)
        self.n_frames, self.n_views, self.n_joints, self.fps = T, V, J, float(fps)
        # the cameras as the store writes them and reads them back (its checks included)
        arrays, dist_model, names = camera_arrays(cams, name)
        self.cameras: list[Camera] = cameras_from_arrays(arrays, dist_model, json.loads(json.dumps(names)), name,
                                                         None)
        self._src: dict[str, dict] = {}
        for src_name in sorted(sources):
            s = sources[src_name]
            if s.heatmaps is not None:
                _check_given_heatmaps(name, src_name, s, V, T, J)
            # build_store's crop_from="source": the box around the source's own seen 2D joints
            own = heatmap_affines(*crop_boxes(s.keypoints, seen=np.asarray(s.confidence) > 0), size)
            params = None
            if s.answer_is_heatmap:
                from .synthetic import read_out

                assert s.modes is not None      # answer_is_heatmap: the answer is read out of the modes
                kp, conf, params = read_out(s.modes, own, size, sigma, truncate)
                s = dataclasses.replace(s, keypoints=kp, confidence=conf)
            hm = source_heatmaps(s, own, mode="params", size=size, crop_size=int(crop_size), sigma=sigma,
                                 truncate=truncate, params=params)
            self._src[src_name] = _stored_source(name, src_name, s, hm, V, T, J)
        for src_name in self.sources:  # what the store's reader checks on reading them
            self.keypoints(src_name)

    # -- what SequenceReading reads -------------------------------------------------------------
    @property
    def sources(self) -> list[str]:
        return sorted(self._src)

    def _source(self, source: str) -> dict:
        if source not in self._src:
            raise DwbenchError(f"sequence {self.name} has no 2D source {source!r} "
                               f"(has: {', '.join(self.sources) or 'none'})")
        return self._src[source]

    def source_attrs(self, source: str) -> dict:
        """The attributes of the source (``{"kind": "given"}``), as a store reads them back (JSON)."""
        out = json.loads(self._source(source)["attrs"])
        return out if isinstance(out, dict) else {}

    def _read_small(self, source: str, key: str) -> np.ndarray:
        arrays = self._source(source)["arrays"]
        if key not in arrays:
            raise DwbenchError(f"{self.name}: source {source!r} has no {key!r} "
                               f"(heatmap mode {self.heatmap_mode(source)!r})")
        return arrays[key]

    def heatmap_mode(self, source: str) -> str:
        """``dense`` (the source's own heatmaps) or ``params`` (Gaussians at its keypoints, rendered on read)."""
        return self._source(source)["mode"]

    def heatmap_size(self, source: str) -> int:
        """H = W of the source's heatmaps, px."""
        return self._source(source)["size"]

    def heatmap_truncate(self, source: str) -> float | None:
        """Half-width in sigmas of the window each rendered mode is cut to; None for heatmaps given as such."""
        return self._source(source)["truncate"]

    def _dense(self, source: str) -> np.ndarray:
        """The (V, T, J, H, W) float16 heatmaps of a ``dense`` source."""
        return self._read_small(source, "heatmaps")

    def __repr__(self) -> str:
        return f"ArraySequence({self.name!r}, T={self.n_frames}, V={self.n_views}, sources={self.sources})"


def _check_given_heatmaps(name: str, src_name: str, s: Source2D, V: int, T: int, J: int) -> None:
    """A source's own heatmaps (V, T, J, H, H) and their affine (V, T, 2, 3), finite, fit its keypoints."""
    assert s.heatmaps is not None       # called for a source with its own heatmaps only
    shape = tuple(np.shape(s.heatmaps))
    if len(shape) != 5 or shape[:3] != (V, T, J) or shape[3] != shape[4] or shape[3] < 1:
        raise DwbenchError(f"{name}: source {src_name!r} heatmaps must be (V={V}, T={T}, J={J}, H, W) with H = W, "
                           f"got {shape}")
    if s.heatmap_affine is None:
        raise DwbenchError("a source with its own heatmaps must give their heatmap_affine")
    affine = np.asarray(s.heatmap_affine)
    if affine.shape != (V, T, 2, 3):
        raise DwbenchError(f"{name}: source {src_name!r} heatmap_affine must be (V={V}, T={T}, 2, 3), "
                           f"got {affine.shape}")
    checked_array(affine, f"{name}: source {src_name!r} heatmap_affine", None)


def _stored_source(name: str, src_name: str, s: Source2D, hm: SourceHeatmaps, V: int, T: int, J: int) -> dict:
    """One source as :meth:`dwbench.data.store.StoreWriter.write_sequence` stores it and the reader returns it:
    arrays ``keypoints`` (V, T, J, 2) float32 px, ``confidence`` (V, T, J) float32, ``heatmap_affine`` (V, T, 2, 3)
    float32, ``heatmap_params`` (V, T, J, 2, 4) float32 heatmap px (params mode) or ``heatmaps`` (V, T, J, H, H)
    float16 (dense mode); its mode, heatmap size, truncation (params only) and attributes as JSON text."""
    arrays: dict[str, np.ndarray] = {
        "keypoints": np.array(s.keypoints, dtype=np.float32), "confidence": np.array(s.confidence, dtype=np.float32),
        "heatmap_affine": np.array(hm.affine, dtype=np.float32).reshape(V, T, 2, 3)}
    truncate = None
    if hm.params is not None:
        params = np.array(hm.params, dtype=np.float32)
        if params.shape != (V, T, J, 2, 4):
            raise DwbenchError(f"{name}: source {src_name!r} heatmap params must be (V, T, J, 2, 4), "
                               f"got {params.shape}")
        arrays["heatmap_params"] = params
        truncate = None if hm.truncate is None else float(hm.truncate)
    if hm.mode == "dense":
        assert hm.dense is not None     # source_heatmaps' dense mode is a source's own heatmaps
        dense = np.empty((V, T, J, hm.size, hm.size), dtype=np.float16)
        for v in range(V):  # one view at a time, as the writer's blocks: never a float32 copy of them all
            dense[v] = to_float16(np.asarray(hm.dense[v, 0:T], dtype=np.float32))
        arrays["heatmaps"] = dense
    return {"arrays": arrays, "mode": hm.mode, "size": int(hm.size), "truncate": truncate, "attrs": json_text(s.attrs)}
