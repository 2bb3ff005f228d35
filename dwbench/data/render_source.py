"""The ``render:blazepose[,seed=N]`` 2D source: people rendered from the motion through the store's cameras, seen
by BlazePose's landmark network (:mod:`dwbench.data.blazepose`).

For every view and frame: the mannequin (:mod:`dwbench.data.render.mannequin`) posed by the ground-truth 3D joints
is ray-cast into the detector's 256-px crop, the square box around the projected ground-truth joints padded 1.25
(the store's crop rule, :func:`dwbench.data.heatmaps.crop_boxes`; the Human3.6M protocols crop from the GT box
too); the network's heatmaps of that image become 17 h36m17 heatmaps, decoded by the windowed soft-argmax every
heatmap source uses. The ground truth poses the mannequin and places the crop; nothing else of it reaches the
source: the keypoints and confidences are read from the network's output on the rendered image only.
"""

from __future__ import annotations

import numpy as np

from ..errors import DwbenchError
from ..geometry.camera import apply_affine, crop_affine, invert_affine
from .heatmaps import crop_boxes, to_float16
from .sequence import SequenceData, Source2D

DETECTORS = ("blazepose",)
CROP_SIZE = 256


def parse_render(spec: str) -> dict:
    """``"blazepose,seed=3"`` (what follows ``render:``) -> ``{"detector": "blazepose", "seed": 3}``. Without
    the detector's extra installed, a one-line DwbenchError naming it (before any work is done)."""
    detector, *opts = spec.split(",")
    if detector not in DETECTORS:
        raise DwbenchError(f"source 'render:{spec}': unknown detector {detector!r} (known: {', '.join(DETECTORS)})")
    options: dict = {"detector": detector}
    for o in opts:
        key, _, value = o.partition("=")
        if key != "seed" or not value.lstrip("-").isdigit():
            raise DwbenchError(f"source 'render:{spec}': the only option is seed=N, got {o!r}")
        options["seed"] = int(value)
    from . import blazepose

    blazepose.model_path()
    return options


def render_views(seq: SequenceData, gt2d: np.ndarray, seed: int, frames=None):
    """Yield ``(view, frame, image)`` of the rendered crops of ``seq``: image (256, 256, 3) float32 RGB [0, 1].

    Args:
        seq: the sequence (its ``gt3d`` poses the mannequin; its cameras see it).
        gt2d: (V, T, J, 2) px, the projected ground truth (it places the crops).
        seed: the look of the subject, the room of the sequence and each image's sensor noise come from it.
        frames: the frame indices to render (default all). The room is rendered once per view over the union of
            these frames' crops.
    """
    from .render.image import render_crop, view_primitives
    from .render.look import sequence_room, stream, subject_look
    from .render.mannequin import L_ANKLE, PELVIS, R_ANKLE, build_mannequin
    from .render.room import room_view

    look, room = subject_look(seed, seq.subject), sequence_room(seed, seq.name)
    frames = np.arange(seq.n_frames) if frames is None else np.asarray(frames)
    man = build_mannequin(seq.gt3d, look)
    affine = crop_affine(*crop_boxes(gt2d), CROP_SIZE)                             # (V, T, 2, 3)
    for v, cam in enumerate(seq.cameras):
        prims = view_primitives(man, cam)
        background = room_view(cam, room, affine[v, frames], CROP_SIZE)
        for t in frames.tolist():
            g = seq.gt3d[t]
            # soft contact shadows on the floor under the pelvis and the ankles: [x_mm, y_mm, sigma_mm]
            shadows = np.array([[g[PELVIS, 0], g[PELVIS, 1], 260.0], [g[R_ANKLE, 0], g[R_ANKLE, 1], 90.0],
                                [g[L_ANKLE, 0], g[L_ANKLE, 1], 90.0]])
            rng = stream(seed, f"{seq.name}/{v}/{t}", 2)
            yield v, t, render_crop(cam, affine[v, t], prims, t, look, room, background, shadows, rng, CROP_SIZE)


def decode(heatmaps: np.ndarray, affine: np.ndarray) -> tuple[np.ndarray, np.ndarray]:
    """Keypoints (*, J, 2) image px and confidences (*, J) of float16 heatmaps (*, J, H, W) as a store hands them
    out, by the windowed soft-argmax (:func:`dwbench.data.heatmaps.soft_argmax_windowed`) through ``affine``
    (*, 2, 3) image px -> heatmap px; confidence = the peak, clipped to [0, 1]."""
    import torch

    from .heatmaps import soft_argmax_windowed

    # one torch thread: a store must be the same bytes whatever --jobs (see decode_store_heatmaps)
    n = torch.get_num_threads()
    torch.set_num_threads(1)
    try:
        with torch.no_grad():
            coords, peak = soft_argmax_windowed(torch.from_numpy(np.asarray(heatmaps, np.float32)))
    finally:
        torch.set_num_threads(n)
    uv = apply_affine(invert_affine(affine), coords.numpy().astype(np.float64))
    return uv.astype(np.float32), np.clip(peak.numpy(), 0.0, 1.0).astype(np.float32)


def render_source(seq: SequenceData, gt2d: np.ndarray, options: dict, seed: int) -> Source2D:
    """The ``render:`` source of ``seq`` (options from :func:`parse_render`; ``seed`` when they give none)."""
    from . import blazepose

    seed = int(options.get("seed", seed))
    blazepose.model_path()                          # refused here, in one line, without the extra
    det = blazepose.detector()
    V, T = gt2d.shape[:2]
    hm_size = int(blazepose.spec()["model"]["heatmap_size"])
    heatmaps = np.empty((V, T, gt2d.shape[2], hm_size, hm_size), np.float16)
    batch: list[np.ndarray] = []
    where: list[tuple[int, int]] = []

    def flush():
        maps = blazepose.h36m17_heatmaps(det.heatmap_logits(np.stack(batch)))
        for (v, t), m in zip(where, to_float16(maps)):
            heatmaps[v, t] = m
        batch.clear()
        where.clear()

    for v, t, img in render_views(seq, gt2d, seed):
        batch.append(img)
        where.append((v, t))
        if len(batch) == 64:
            flush()
    if batch:
        flush()
    # image px -> heatmap px, as the store keeps it (float32), so the keypoints are the decode of what it holds
    affine = crop_affine(*crop_boxes(gt2d), hm_size).astype(np.float32)
    keypoints, confidence = decode(heatmaps, affine.astype(np.float64))
    m = blazepose.spec()["model"]
    return Source2D(keypoints=keypoints, confidence=confidence, heatmaps=heatmaps,
                    heatmap_affine=affine,
                    attrs={"kind": "render", "detector": options["detector"], "seed": seed, "model": m["name"],
                           "model_file": m["file"], "model_package": f"{m['package']}=={m['package_version']}",
                           "model_sha256": det.sha256, "licence": m["licence"],
                           "crop": "square box around the projected GT joints, side 1.25 x their extent, "
                                   f"{CROP_SIZE} px"})
