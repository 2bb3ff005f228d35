"""BlazePose's landmark network (:mod:`dwbench.data.blazepose`) on a recording's own full images, without any
ground truth: the 2D source of ``dwbench prepare custom --images``.

The crop, two passes per view and frame (no ground-truth box exists for a user's images; nothing of the ground
truth reaches this source even when the store has one, so the result is the same with or without ``--gt3d``):

1. find the person: the box the previous frame of this view handed on (tracking), else, or where the network's
   pose flag there is below :data:`PRESENT`, the whole image letterboxed (the square of side
   ``max(width, height)`` centred on the image, the pad black); where the flag is below :data:`PRESENT` there too
   (a person small in the frame), the 3 x 3 tiles of side half the letterbox's overlapping by half
   (:func:`tile_boxes`): the box with the highest flag is this pass;
2. the square box around the first pass's confident keypoints (peak >= :data:`CONFIDENT`, at least
   :data:`MIN_JOINTS` of them, else the first pass's own box), side 1.25 x their larger extent
   (:func:`dwbench.data.heatmaps.crop_boxes`, the Human3.6M protocols' crop rule; at least :data:`MIN_SIDE_FRAC`
   of the letterbox side): the network runs again and this pass's heatmaps are the source's. Where its flag is
   at least :data:`PRESENT`, the box around its own confident keypoints is handed on to the next frame.

Every box is resized to the network's 256 px, sampled bilinearly (``cv2.warpAffine``, pixel centres at integers)
after a Gaussian blur of ``sigma = 0.5 / scale`` px where the crop shrinks the image by more than 1.5x (against
aliasing). Keypoints and confidences are decoded like render:blazepose's
(:func:`dwbench.data.render_source.decode`: the windowed soft-argmax of the stored float16 heatmaps through the
crop affine; confidence = the peak).
"""

from __future__ import annotations

import numpy as np

from ..geometry.camera import crop_affine
from .heatmaps import crop_boxes, to_float16

CROP_SIZE = 256
#: a first-pass keypoint at least this confident places the second crop
CONFIDENT = 0.5
#: fewer confident keypoints than this: no box is fitted to them (the pass's own box is kept)
MIN_JOINTS = 4
#: the pose flag at and above which a crop holds a person (mediapipe's own threshold)
PRESENT = 0.5
#: the second crop's side is at least this fraction of the letterbox side (a few clustered joints are no body)
MIN_SIDE_FRAC = 0.1
CROP_RULE = ("two passes, no ground truth: the previous frame's box, else the letterboxed image, else the best of "
             f"3 x 3 tiles (by the pose flag); then the square box around that pass's keypoints of peak >= "
             f"{CONFIDENT}, side 1.25 x their extent, {CROP_SIZE} px")


def letterbox_box(width: int, height: int) -> tuple[np.ndarray, float]:
    """The whole image padded to a square: centre (2,) px and side px."""
    return np.array([(width - 1) / 2.0, (height - 1) / 2.0]), float(max(width, height))


def warp_crop(image: np.ndarray, affine: np.ndarray, size: int = CROP_SIZE) -> np.ndarray:
    """RGB uint8 image (H, W, 3), affine (2, 3) image px -> crop px -> crop (size, size, 3) float32 in [0, 1]
    (black outside the image)."""
    import cv2

    scale = float(np.sqrt(abs(np.linalg.det(np.asarray(affine, np.float64)[:, :2]))))
    img = image
    if scale < 1 / 1.5:
        img = cv2.GaussianBlur(image, (0, 0), 0.5 / scale)
    out = cv2.warpAffine(img, np.asarray(affine, np.float64), (size, size), flags=cv2.INTER_LINEAR,
                         borderMode=cv2.BORDER_CONSTANT, borderValue=(0, 0, 0))
    return out.astype(np.float32) * np.float32(1 / 255)


def _pass(det, image: np.ndarray, centre: np.ndarray, side: float, hm_size: int) -> dict:
    """The network on one square box (centre (2,) px, side px) of ``image`` (H, W, 3) RGB uint8: ``heatmaps``
    (17, hm, hm) float16, ``affine`` (2, 3) float32 image px -> heatmap px, ``keypoints`` (17, 2) float32 px,
    ``confidence`` (17,), ``presence`` (the pose flag), ``box`` (centre, side)."""
    from . import blazepose
    from .render_source import decode

    logits, presence = det.logits_and_presence(warp_crop(image, crop_affine(centre, side, CROP_SIZE)))
    heatmaps = to_float16(blazepose.h36m17_heatmaps(logits))
    # the store keeps the affine as float32: decode through exactly that
    affine = crop_affine(centre, side, hm_size).astype(np.float32)
    kp, conf = decode(heatmaps, affine.astype(np.float64))
    return {"heatmaps": heatmaps, "affine": affine, "keypoints": kp, "confidence": conf, "presence": presence,
            "box": (np.asarray(centre, np.float64), float(side))}


def _box_of(r: dict, min_side: float) -> tuple[np.ndarray, float] | None:
    """The square box (centre, side) around a pass's confident keypoints padded 1.25, or None (too few)."""
    seen = r["confidence"] >= CONFIDENT
    if seen.sum() < MIN_JOINTS:
        return None
    c, s = crop_boxes(r["keypoints"], seen=seen, min_side_px=min_side)
    return c, float(s)


def detect_frame(det, image: np.ndarray, track: tuple[np.ndarray, float] | None = None,
                 hm_size: int = 64) -> tuple[dict, tuple[np.ndarray, float] | None]:
    """The detector (module doc) on one frame (H, W, 3) RGB uint8; ``track``: the box (centre, side) the previous
    frame of this view hands on, or None. Returns the second pass (:func:`_pass`'s dict) and the box for the next
    frame (None where the person was lost)."""
    h, w = image.shape[:2]
    c0, s0 = letterbox_box(w, h)
    first = _pass(det, image, *track, hm_size) if track is not None else None
    if first is None or first["presence"] < PRESENT:
        first = _pass(det, image, c0, s0, hm_size)
        if first["presence"] < PRESENT:       # a person small in the frame: look in each tile, keep the surest
            tiles = [_pass(det, image, c, s0 / 2, hm_size) for c in tile_boxes(w, h)]
            best = max(tiles, key=lambda r: r["presence"])
            first = best if best["presence"] > first["presence"] else first
    box: tuple[np.ndarray, float] = _box_of(first, MIN_SIDE_FRAC * s0) or first["box"]
    second = _pass(det, image, *box, hm_size)
    handed = _box_of(second, MIN_SIDE_FRAC * s0) if second["presence"] >= PRESENT else None
    return second, handed


def tile_boxes(width: int, height: int) -> np.ndarray:
    """Centres (9, 2) px of the 3 x 3 tiles of side half the letterbox's, half overlapping, that cover it."""
    c, s = letterbox_box(width, height)
    off = np.array([-s / 4, 0.0, s / 4])
    return np.stack(np.meshgrid(c[0] + off, c[1] + off, indexing="xy"), -1).reshape(-1, 2)


def image_source(views, workdir, *, block: int = 32, threads: int = 1, tracking: bool = True):
    """The source of V views' frames (:class:`dwbench.data.converters.images.ViewFrames`, one frame count):
    a :class:`Source2D` whose (V, T, 17, 64, 64) float16 heatmaps live in a memory-mapped file in ``workdir``
    (kept until the store is written: a long recording's heatmaps need not fit in memory); frames are read and
    run ``block`` at a time; ``tracking``: each frame starts from the box the previous frame of its view hands
    on (module doc), else every frame from the letterbox."""
    from . import blazepose
    from .sequence import Source2D

    blazepose.model_path()                          # refused here, in one line, without the extra
    det = blazepose.detector(threads)
    m = blazepose.spec()["model"]
    hm_size = int(m["heatmap_size"])
    V, T = len(views), views[0].n_frames
    heatmaps = np.lib.format.open_memmap(str(workdir / "heatmaps.npy"), mode="w+", dtype=np.float16,
                                         shape=(V, T, 17, hm_size, hm_size))
    affine = np.empty((V, T, 2, 3), np.float32)
    keypoints = np.empty((V, T, 17, 2), np.float32)
    confidence = np.empty((V, T, 17), np.float32)
    for v, view in enumerate(views):
        track = None
        for t0, frames in view.blocks(block):
            for t, image in enumerate(frames, t0):
                r, track = detect_frame(det, image, track if tracking else None, hm_size)
                heatmaps[v, t], affine[v, t] = r["heatmaps"], r["affine"]
                keypoints[v, t], confidence[v, t] = r["keypoints"], r["confidence"]
    heatmaps.flush()
    return Source2D(keypoints=keypoints, confidence=confidence, heatmaps=heatmaps, heatmap_affine=affine,
                    attrs={"kind": "images", "detector": "blazepose", "model": m["name"], "model_file": m["file"],
                           "model_package": f"{m['package']}=={m['package_version']}", "model_sha256": det.sha256,
                           "licence": m["licence"], "crop": CROP_RULE,
                           "files": [view.path.name for view in views]})
