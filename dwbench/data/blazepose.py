"""BlazePose's landmark network as an h36m17 heatmap detector (``data_specs/blazepose.yaml``).

The model file comes from the pinned mediapipe wheel, found without importing mediapipe, checked against its
SHA-256, and run by ai-edge-litert. Its 39 heatmap channels (64 x 64 logits on the 256-px crop) become 17 h36m17
heatmaps: a landmark's map is the softmax of its channel scaled to peak ``sigmoid(max logit)``; a derived joint
(a midpoint of two points, e.g. pelvis = mid-hips) gets the distribution of the mean of its two points, scaled to
the mean of their peaks. Heatmap px have pixel centres at integers (the crop affine's convention).
"""

from __future__ import annotations

import contextlib
import functools
import hashlib
import importlib.metadata
import importlib.util
import os
import sys
from pathlib import Path

import numpy as np

from ..errors import DwbenchError
from .heatmaps import midpoint_distribution
from .specs import load_yaml, skeleton


def spec() -> dict:
    """``data_specs/blazepose.yaml`` (shared: do not modify)."""
    return load_yaml("blazepose.yaml")


def _install_hint() -> str:
    m = spec()["model"]
    return (f"pip install 'dwbench[{m['extra']}]' && pip install --no-deps "
            f"{m['package']}=={m['package_version']}")


def find_model() -> Path | None:
    """The model file inside the installed mediapipe package, or None; mediapipe is not imported (its
    ``__init__`` needs numpy < 2): ``find_spec`` of a top-level package only locates it."""
    m = spec()["model"]
    try:
        found = importlib.util.find_spec(m["package"])
    except (ImportError, ValueError):
        found = None
    roots = list(found.submodule_search_locations or []) if found is not None else []
    for root in roots:
        p = Path(root) / m["file"]
        if p.is_file():
            return p
    try:  # an installation whose files are listed in its metadata (e.g. not importable from here)
        files = importlib.metadata.files(m["package"]) or []
    except importlib.metadata.PackageNotFoundError:
        return None
    want = f"{m['package']}/{m['file']}"
    for f in files:
        if str(f).replace("\\", "/") == want:
            p = Path(f.locate())
            return p if p.is_file() else None
    return None


@functools.lru_cache(maxsize=4)
def file_sha256(path: str) -> str:
    """SHA-256 hex digest of the file ``path``."""
    h = hashlib.sha256()
    with open(path, "rb") as f:
        for block in iter(lambda: f.read(1 << 20), b""):
            h.update(block)
    return h.hexdigest()


def model_path() -> Path:
    """The checked model file; a one-line DwbenchError naming the extra when it or the runtime is missing."""
    m = spec()["model"]
    path = find_model()
    if path is None or importlib.util.find_spec("ai_edge_litert") is None:
        missing = "the model file" if path is None else "ai-edge-litert"
        raise DwbenchError(f"source render:blazepose needs the '{m['extra']}' extra ({missing} is missing): "
                           f"{_install_hint()}")
    digest = file_sha256(str(path))
    if digest != m["sha256"]:
        raise DwbenchError(f"model file has SHA-256 {digest}, expected {m['sha256']} "
                           f"({m['package']}=={m['package_version']}): {_install_hint()}", path)
    return path


@contextlib.contextmanager
def _native_stderr_silenced():
    """Drop what native code writes to file descriptor 2 inside the block.

    TFLite's C++ runtime announces its XNNPACK delegate on stderr in every worker process; that line is noise
    between a progress bar and the result, and Python's ``sys.stderr`` cannot catch it.
    """
    sys.stderr.flush()
    saved = os.dup(2)
    try:
        with open(os.devnull, "wb") as null:
            os.dup2(null.fileno(), 2)
        yield
    finally:
        os.dup2(saved, 2)
        os.close(saved)


class Detector:
    """The landmark network on 256-px crops: :meth:`heatmap_logits` (N, 256, 256, 3) RGB [0, 1] ->
    (N, 39, 64, 64) float32 logits. One interpreter, ``threads`` CPU threads (XNNPACK)."""

    def __init__(self, threads: int = 1):
        from ai_edge_litert.interpreter import Interpreter

        m = spec()["model"]
        self.path = model_path()
        self.sha256 = file_sha256(str(self.path))
        self.lo, self.hi = (float(v) for v in m["input_range"])
        self.size = int(m["input_size"])
        self.interpreter = Interpreter(model_path=str(self.path), num_threads=int(threads))
        with _native_stderr_silenced():
            self.interpreter.allocate_tensors()
        self.input = self.interpreter.get_input_details()[0]["index"]
        outputs = {d["name"]: d["index"] for d in self.interpreter.get_output_details()}
        self.output = outputs[m["heatmap_output"]]
        self.presence_output = outputs[m["presence_output"]]

    def heatmap_logits(self, images: np.ndarray) -> np.ndarray:
        """(N, 256, 256, 3) float RGB in [0, 1] -> (N, 39, 64, 64) float32 heatmap logits."""
        images = np.asarray(images, np.float32)
        if images.ndim != 4 or images.shape[1:] != (self.size, self.size, 3):
            raise DwbenchError(f"BlazePose input must be (N, {self.size}, {self.size}, 3), got {images.shape}")
        out = []
        for img in images:
            x = img * np.float32(self.hi - self.lo) + np.float32(self.lo)
            self.interpreter.set_tensor(self.input, x[None])
            self.interpreter.invoke()
            out.append(self.interpreter.get_tensor(self.output)[0].transpose(2, 0, 1).copy())
        return np.stack(out) if out else np.zeros((0, 39, 64, 64), np.float32)

    def logits_and_presence(self, image: np.ndarray) -> tuple[np.ndarray, float]:
        """One crop (256, 256, 3) float RGB in [0, 1] -> its (39, 64, 64) float32 heatmap logits and the pose flag
        (the probability in [0, 1] that a person is in the crop)."""
        logits = self.heatmap_logits(np.asarray(image)[None])[0]
        return logits, float(self.interpreter.get_tensor(self.presence_output).reshape(-1)[0])


@functools.lru_cache(maxsize=2)
def detector(threads: int = 1) -> Detector:
    """A cached :class:`Detector` (one per process and thread count)."""
    return Detector(threads)


# -- landmarks -> h36m17 heatmaps ---------------------------------------------------------------

def softmax_maps(logits: np.ndarray) -> np.ndarray:
    """Per-channel softmax over the map: (*, H, W) logits -> (*, H, W) float32 summing to 1 over (H, W)."""
    z = np.asarray(logits, np.float32)
    e = np.exp(z - z.max(axis=(-2, -1), keepdims=True))
    return e / e.sum(axis=(-2, -1), keepdims=True)


def _sigmoid(z: np.ndarray) -> np.ndarray:
    return 0.5 * (1.0 + np.tanh(0.5 * np.asarray(z, np.float64)))   # overflow-free logistic


def joint_table() -> list[int | str]:
    """h36m17 joints in store order as BlazePose landmark indices or midpoint names (``to_h36m17``)."""
    s = spec()
    names = skeleton("h36m17").names
    table = s["to_h36m17"]
    missing = [n for n in names if n not in table]
    if missing:
        raise DwbenchError(f"blazepose.yaml: to_h36m17 lacks {', '.join(missing)}")
    return [table[n] for n in names]


def h36m17_heatmaps(logits: np.ndarray) -> np.ndarray:
    """BlazePose heatmap logits (*, 39, H, W) -> h36m17 heatmaps (*, 17, H, W) float32 (see module doc): a
    landmark's softmax scaled to its ``sigmoid(max logit)``, a midpoint's :func:`midpoint_distribution` of its two
    points scaled to the mean of their peaks; values below ``floor`` (blazepose.yaml) x the peak set to 0."""
    logits = np.asarray(logits)
    mids = spec()["midpoints"]
    cache: dict = {}

    def point(key) -> tuple[np.ndarray, np.ndarray]:
        """(distribution (*, H, W), peak (*,)) of a landmark index or a midpoint name."""
        if key in cache:
            return cache[key]
        if isinstance(key, int):
            ch = logits[..., key, :, :]
            out = softmax_maps(ch), _sigmoid(ch.max(axis=(-2, -1)))
        elif key in mids:
            (pa, ca), (pb, cb) = (point(k) for k in mids[key])
            out = midpoint_distribution(pa, pb), 0.5 * (ca + cb)
        else:
            raise DwbenchError(f"blazepose.yaml: unknown point {key!r} (a landmark index or a midpoint name)")
        cache[key] = out
        return out

    floor = float(spec()["floor"])
    maps = []
    for key in joint_table():
        dist, peak = point(key)
        m = dist * (peak / dist.max(axis=(-2, -1))).astype(np.float32)[..., None, None]
        maps.append(np.where(m >= (floor * peak).astype(np.float32)[..., None, None], m, np.float32(0)))
    # ``point`` refers to itself through its closure: a cycle that would keep every block's maps alive until
    # the garbage collector runs
    cache.clear()
    return np.stack(maps, axis=-3).astype(np.float32)
