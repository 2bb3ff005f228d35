"""``dwbench prepare custom``: a researcher's own multi-camera recording -> one store sequence.

Inputs (``data_specs/custom.md``): an OpenCV calibration (:func:`.opencv_rig.read_rig`), one keypoint file per view
(:func:`.detections.read_detections`; an npy (V, T, J, 3) holds V views), optionally the 3D ground truth (npy
(T, 17, 3), mm, the calibration's world frame, h36m17 order) and free labels. The detections become the store's
2D source ``detections`` in h36m17 (:func:`dwbench.data.joints.map_keypoints`).

Frames: with ``timing="frame"`` (the default) the files' frame ids are the store's frames (frame 0 = id 0, every
view on one frame index); with ``timing="timestamp"`` each detection's ``timestamp_ms`` (one clock for every view)
goes to frame ``round((timestamp_ms - t0_ms) * fps / 1000)``, ``t0_ms`` the earliest timestamp of any view unless
given. Interleaved captures (each view present at its own frames only) land on their own frames. The sequence has
``len(gt3d)`` frames with ground truth, else up to the last detected frame.

Where a view has no detection in a frame its confidence is 0 and its keypoints are the image centre
``((width - 1) / 2, (height - 1) / 2)`` (:data:`PLACEHOLDER`: finite, so every array stays finite; nothing reads
a keypoint of confidence 0 as a measurement). The source's heatmaps are one Gaussian per keypoint whose peak is its
confidence: empty where there is no detection.

Or ``images``: one image folder or video per view (:mod:`.images`), seen by BlazePose with a crop found from the
images alone (:mod:`dwbench.data.blazepose_images`) -> the 2D source ``blazepose`` with the network's heatmaps.
"""

from __future__ import annotations

import os
from pathlib import Path
from typing import Any

import numpy as np

from ...errors import DwbenchError
from ..heatmaps import gt_modes
from ..sequence import SequenceData
from .common import make_source
from .detections import ViewDetections, read_detections

SOURCE = "detections"
#: the 2D source of --images: BlazePose on the frames
IMAGE_SOURCE = "blazepose"
TIMINGS = ("frame", "timestamp")
PLACEHOLDER = "image centre"
#: a sequence longer than this is a unit mistake in the timestamps or the fps, not a recording
MAX_FRAMES = 10_000_000


def load_gt3d(path: str | os.PathLike) -> np.ndarray:
    """Ground truth (T, 17, 3) float32 mm, world frame, from an npy file (no pickles)."""
    path = Path(path)
    if not path.is_file():
        raise DwbenchError("ground-truth file not found", path)
    try:
        a = np.load(path, allow_pickle=False)
    except (OSError, ValueError, EOFError) as e:
        raise DwbenchError(f"cannot read npy file ({type(e).__name__}: {e})", path) from None
    if a.dtype.kind not in "iuf" or a.ndim != 3 or a.shape[1:] != (17, 3) or a.shape[0] < 1:
        raise DwbenchError(f"ground truth must be numeric (T, 17, 3) mm in h36m17 order, got {a.dtype} {a.shape}",
                           path)
    if not np.all(np.isfinite(a)):
        raise DwbenchError("ground truth has NaN or inf values", path)
    return np.ascontiguousarray(a, dtype=np.float32)


def view_frames(views: list[ViewDetections], *, timing: str, fps: float, t0_ms: float | None) -> list[np.ndarray]:
    """The store frame (N,) int64 of every detection of every view (see the module doc), each view's frames
    distinct and >= 0."""
    if timing not in TIMINGS:
        raise DwbenchError(f"timing must be one of {', '.join(TIMINGS)}, got {timing!r}")
    if t0_ms is not None and not np.isfinite(t0_ms):
        raise DwbenchError(f"--t0-ms must be a finite time in ms, got {t0_ms}")
    if timing == "timestamp":
        t0 = min(float(v.keys.min()) for v in views) if t0_ms is None else float(t0_ms)
        raw = [(v.keys - t0) * fps / 1000.0 for v in views]
    else:
        raw = [v.keys for v in views]
    out = []
    for v, r in zip(views, raw):
        f = np.rint(r).astype(np.int64)
        if timing == "frame" and np.any(f != r):
            raise DwbenchError(f"frame ids must be whole numbers, got {r[f != r][0]!r}", v.path)
        if np.any(f < 0):
            i = int(np.argmax(f < 0))
            what = f"timestamp {v.keys[i]:g} ms is before t0 = {t0:g} ms" if timing == "timestamp" else \
                f"frame id {v.keys[i]:g} is negative"
            raise DwbenchError(what, v.path)
        order = np.argsort(f, kind="stable")
        dup = np.flatnonzero(np.diff(f[order]) == 0)
        if dup.size:
            a, b = order[dup[0]], order[dup[0] + 1]
            unit = " ms" if timing == "timestamp" else ""
            raise DwbenchError(f"two detections of this view fall on frame {f[a]} ({v.keys[a]:g}{unit} and "
                               f"{v.keys[b]:g}{unit}{f' at {fps:g} fps' if timing == 'timestamp' else ''})", v.path)
        out.append(f)
    return out


def _check_labels(fps: float, subject: str, action: str, split: str, gt3d) -> None:
    if not (np.isfinite(fps) and fps > 0):
        raise DwbenchError(f"--fps must be a positive frame rate, got {fps}")
    for what, label in (("subject", subject), ("action", action)):
        if not str(label).strip() or "/" in str(label):
            raise DwbenchError(f"--{what} must be a non-empty label without '/', got {label!r}")
    if gt3d is None and split == "train":
        raise DwbenchError("--split train needs ground truth (--gt3d): the learned methods train on it")


def image_sequence(cameras, images: list, workdir: Path, *, fps: float = 50.0, gt3d: np.ndarray | None = None,
                   subject: str = "custom", action: str = "recording", split: str = "test",
                   gt_path=None) -> SequenceData:
    """One :class:`SequenceData` from a rig and one image folder or video per camera (view i = camera i), with the
    2D source :data:`IMAGE_SOURCE`: BlazePose on the frames (:mod:`dwbench.data.blazepose_images`), its heatmaps
    memory-mapped in ``workdir``. Frame t of every view is frame t of the store; ``gt3d`` (T, 17, 3) mm, world
    frame, must have one row per frame."""
    from ..blazepose_images import image_source
    from .images import open_views

    _check_labels(fps, subject, action, split, gt3d)
    from .. import blazepose

    try:                            # before any frame is read: without the extra there is nothing to run
        blazepose.model_path()
    except DwbenchError as e:
        raise DwbenchError(f"--images runs BlazePose: {e.message}", e.path) from None
    views = open_views(images, cameras)
    T = views[0].n_frames
    if gt3d is not None and len(gt3d) != T:
        raise DwbenchError(f"the ground truth has {len(gt3d)} frames but the images have {T}: row t of --gt3d is "
                           f"frame t of every view", gt_path)
    src = image_source(views, Path(workdir))
    has_gt = gt3d is not None
    gt = gt3d if gt3d is not None else np.full((T, 17, 3), np.nan, np.float32)
    return SequenceData(subject=str(subject), action=str(action), subaction=0, gt3d=gt, cameras=list(cameras),
                        fps=float(fps), sources={IMAGE_SOURCE: src}, split=split, has_gt3d=has_gt)


def custom_sequence(cameras, views: list[ViewDetections], *, fps: float = 50.0, timing: str = "frame",
                    t0_ms: float | None = None, gt3d: np.ndarray | None = None, subject: str = "custom",
                    action: str = "recording", split: str = "test", gt_path=None) -> SequenceData:
    """One :class:`SequenceData` from a rig and its views' detections (view i = camera i).

    Args:
        cameras: V cameras (:func:`.opencv_rig.read_rig`).
        views: V :class:`ViewDetections` in camera order.
        fps: the store's frame rate, Hz.
        timing, t0_ms: how detections map to frames (module doc).
        gt3d: optional (T, 17, 3) mm world frame; None: the sequence has no ground truth (``has_gt3d=False``,
            ``gt3d`` all NaN).
        subject, action, split: the sequence's labels (free text without ``/``).
        gt_path: the ground-truth file, named in errors.
    """
    from ..joints import map_keypoints

    _check_labels(fps, subject, action, split, gt3d)
    if len(views) != len(cameras):
        raise DwbenchError(f"{len(cameras)} cameras in the calibration but {len(views)} views of keypoints "
                           f"({', '.join(sorted({str(v.path) for v in views}))}); give one keypoint file per camera, "
                           f"in the calibration's camera order ({', '.join(c.name for c in cameras)})")
    frames = view_frames(views, timing=timing, fps=fps, t0_ms=t0_ms)
    last = max(int(f.max()) for f in frames)
    T = int(gt3d.shape[0]) if gt3d is not None else last + 1
    if T > MAX_FRAMES:
        raise DwbenchError(f"the detections span {T} frames at {fps:g} fps: check the timestamps (ms) and --fps")
    V = len(cameras)
    kp = np.empty((V, T, 17, 2), np.float64)
    conf = np.zeros((V, T, 17), np.float64)
    for v, (cam, det, f) in enumerate(zip(cameras, views, frames)):
        kp[v] = [(cam.image_size[0] - 1) / 2.0, (cam.image_size[1] - 1) / 2.0]
        if f.max() >= T:
            raise DwbenchError(f"a detection at frame {int(f.max())}, beyond the {T} frames of the ground truth"
                               + (f" ({gt_path})" if gt_path else ""), det.path)
        k17, c17 = map_keypoints(det.keypoints, det.confidence, det.names)
        ok = np.all(np.isfinite(k17), axis=-1) & np.isfinite(c17)
        kp[v, f] = np.where(ok[..., None], k17, kp[v, f])
        conf[v, f] = np.where(ok, c17, 0.0)
        if not np.any(conf[v] > 0):
            raise DwbenchError("no keypoint with a confidence above 0 in this view", det.path)
    has_gt = gt3d is not None
    gt = gt3d if gt3d is not None else np.full((T, 17, 3), np.nan, np.float32)
    src = make_source(kp, conf, kind="detections", timing=timing, placeholder=PLACEHOLDER,
                      files=[Path(v.path).name for v in views])
    # its heatmaps: one Gaussian per keypoint with peak = its confidence, so a view without a detection has empty
    # maps rather than a peak at the placeholder
    src.modes = gt_modes(src.keypoints)
    src.modes[..., 0, 3] = src.confidence
    return SequenceData(subject=str(subject), action=str(action), subaction=0, gt3d=gt, cameras=list(cameras),
                        fps=float(fps), sources={SOURCE: src}, split=split, has_gt3d=has_gt)


def prepare_custom(calibration: str | os.PathLike, keypoints: list[str | os.PathLike], out: str | os.PathLike, *,
                   gt3d: str | os.PathLike | None = None, fps: float = 50.0, timing: str = "frame",
                   t0_ms: float | None = None, layout: str | None = None, subject: str = "custom",
                   action: str = "recording", split: str = "test", sources: list[str] | None = None,
                   crop_from: str | None = None, images: list[str | os.PathLike] | None = None,
                   **build_opts) -> Path:
    """``dwbench prepare custom``: a calibration, one keypoint file per view (camera order) and optional ground
    truth -> a store with one sequence ``<subject>/<action>_0`` and the 2D source ``detections``; or, with
    ``images`` instead of ``keypoints``, one image folder or video per view -> the 2D source ``blazepose``.

    Args:
        calibration: OpenCV YAML/XML (``cv2.FileStorage``) or JSON calibration (``data_specs/custom.md``).
        keypoints: keypoint files, one per camera in the calibration's order (an npy (V, T, J, 3) counts V).
        out: the store to write.
        gt3d: optional npy (T, 17, 3) mm, world frame of the calibration, h36m17 order; row t is frame t.
        fps: frame rate of the store, Hz.
        timing: ``"frame"`` (frame ids in the files) or ``"timestamp"`` (``timestamp_ms``, one clock).
        t0_ms: the timestamp of frame 0 (default: the earliest detection's).
        layout: the keypoint files' joint layout (default: a COCO file's category names, else ``coco17``).
        subject, action, split: labels of the sequence.
        sources: 2D sources added beside ``detections`` (``gt``, ``synthetic:...``: they need ``gt3d``).
        crop_from: heatmap crops around the GT joints (``gt``, the default with ``gt3d``) or around the detections
            (``source``, the only choice without it).
        images: instead of ``keypoints``: image folders or videos, one per camera in the calibration's order
            (:mod:`.images`), seen by BlazePose (:mod:`dwbench.data.blazepose_images`); ``timing`` must be
            ``"frame"`` (frame t of every view is one instant).
        **build_opts: :func:`dwbench.data.prepare.build_store`'s other options (heatmaps, heatmap_size, jobs, ...).
    """
    from ..prepare import build_store, parse_source
    from .opencv_rig import read_rig

    if keypoints and images:
        raise DwbenchError("give --keypoints or --images, not both")
    if not keypoints and not images:
        raise DwbenchError("no keypoint file or images (give --keypoints or --images once per camera)")
    if images and timing != "frame":
        raise DwbenchError("--images has no timestamps: frame t of every view is one instant (--timing frame)")
    own = IMAGE_SOURCE if images else SOURCE
    cams = read_rig(calibration)
    views = [] if images else [v for p in keypoints for v in read_detections(Path(p), timing=timing, layout=layout)]
    gt = load_gt3d(gt3d) if gt3d is not None else None
    extra = [s for s in (sources or []) if parse_source(s)[0] != own]
    if gt is None:
        needs_gt = [s for s in extra if parse_source(s)[1] in ("gt", "synthetic", "render")]
        if needs_gt:
            raise DwbenchError(f"2D source(s) {', '.join(needs_gt)} are made from the ground truth: give --gt3d")
        if crop_from == "gt":
            raise DwbenchError("--crop-from gt needs ground truth (--gt3d); without it crops come from the detections")
    crop_from = crop_from or ("gt" if gt is not None else "source")
    labels: dict[str, Any] = dict(fps=fps, gt3d=gt, subject=subject, action=action, split=split, gt_path=gt3d)
    config = {"command": "prepare custom", "fps": float(fps), "timing": timing, "t0_ms": t0_ms, "layout": layout,
              "subject": subject, "action": action, "split": split, "has_gt3d": gt is not None}
    gt_files = [Path(gt3d)] if gt3d is not None else []
    if not images:
        seq = custom_sequence(cams, views, timing=timing, t0_ms=t0_ms, **labels)
        return build_store([seq], out, dataset="custom", config=config, total=1, sources=[SOURCE, *extra],
                           inputs=[Path(calibration), *map(Path, keypoints), *gt_files], crop_from=crop_from,
                           **build_opts)
    import tempfile

    from .images import IMAGE_EXTENSIONS

    config["images"] = [Path(p).name for p in images]
    Path(out).parent.mkdir(parents=True, exist_ok=True)
    # the heatmaps wait for the store writer in a memory-mapped file beside the store, removed afterwards
    with tempfile.TemporaryDirectory(dir=Path(out).parent, prefix=".dwbench-heatmaps-") as work:
        seq = image_sequence(cams, list(images), Path(work), **labels)
        # a folder's images are its inputs (a changed frame is another recording); a video is one file
        frames = [f for p in map(Path, images) for f in (sorted(q for q in p.iterdir() if q.suffix.lower() in
                                                                IMAGE_EXTENSIONS) if p.is_dir() else [p])]
        return build_store([seq], out, dataset="custom", config=config, total=1, sources=[IMAGE_SOURCE, *extra],
                           inputs=[Path(calibration), *[f for f in frames if f.is_file()], *gt_files],
                           crop_from=crop_from, **build_opts)
