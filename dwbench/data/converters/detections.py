"""Per-view 2D detections of a researcher's own recording: COCO JSON, mmpose inferencer JSON or npy.

Every reader returns :class:`ViewDetections` (one per view): the frame id or timestamp of every frame with a
detection, its keypoints and their confidence in the file's own joint channels, and the channels' names. Where a
frame has several people the highest-scoring one is kept. ``data_specs/custom.md`` documents the formats.
"""

from __future__ import annotations

import json
import re
from dataclasses import dataclass
from pathlib import Path

import numpy as np

from ...errors import DwbenchError
from ..specs import skeleton

DEFAULT_LAYOUT = "coco17"
#: the keys a COCO results entry may give its frame by (``image_id``, else ``frame_id``, else ``frame``)
FRAME_KEYS = ("image_id", "frame_id", "frame")


@dataclass
class ViewDetections:
    """One view's detections.

    Attributes:
        path: the file they were read from (named in errors).
        keys: (N,) float64, per detected frame: its frame id (``timing="frame"``) or its timestamp in ms
            (``timing="timestamp"``).
        keypoints: (N, J, 2) float64 px in the view's original image; NaN where the file has none.
        confidence: (N, J) float64 (0 where a keypoint is absent).
        names: (J,) the channel names.
    """

    path: Path
    keys: np.ndarray
    keypoints: np.ndarray
    confidence: np.ndarray
    names: tuple[str, ...]


def layout_names(layout: str, path) -> tuple[str, ...]:
    """The channel names of a joint layout of ``data_specs/skeletons.yaml`` (``coco17``, ``h36m17``, ...)."""
    try:
        return tuple(skeleton(layout).names)
    except (DwbenchError, KeyError, TypeError):
        raise DwbenchError(f"unknown joint layout {layout!r} (layouts with names in data_specs/skeletons.yaml: "
                           f"coco17, h36m17, mpi_inf_3dhp17, ...)", path) from None


def read_detections(path: str | Path, *, timing: str = "frame", layout: str | None = None,
                    allow_empty: bool = False) -> list[ViewDetections]:
    """The views of one keypoint file: a COCO or mmpose JSON file is one view, an npy (T, J, 3) one view and an
    npy (V, T, J, 3) V views.

    Args:
        path: ``.json`` or ``.npy``.
        timing: ``"frame"`` (keys are frame ids) or ``"timestamp"`` (keys are each frame's ``timestamp_ms``).
        layout: the joint layout of the channels; default: a COCO file's category ``keypoints`` names, else
            ``coco17``.
        allow_empty: a JSON file without any detection (``[]``, no annotation, every ``instances`` empty) is
            one view with N = 0 detections instead of a refusal.
    """
    path = Path(path)
    if not path.is_file():
        raise DwbenchError("keypoint file not found", path)
    if path.suffix.lower() == ".npy":
        if timing != "frame":
            raise DwbenchError("an npy keypoint file has no timestamps: its frames are its rows (use the default "
                               "frame timing, or a JSON file with timestamp_ms)", path)
        return _read_npy(path, layout)
    try:
        data = json.loads(path.read_text())
    except (OSError, UnicodeDecodeError) as e:
        raise DwbenchError(f"cannot read keypoint file ({e})", path) from None
    except json.JSONDecodeError as e:
        raise DwbenchError(f"not valid JSON (line {e.lineno}, column {e.colno}: {e.msg})", path) from None
    if isinstance(data, dict) and "annotations" in data:
        return [_read_coco(path, data, timing, layout, allow_empty)]
    if allow_empty and data == []:
        return [_empty(path, layout_names(layout or DEFAULT_LAYOUT, path))]
    if isinstance(data, list) and data and all(isinstance(d, dict) for d in data):
        if all("instances" in d for d in data):
            return [_read_mmpose(path, data, timing, layout, allow_empty)]
        if all(any(k in d for k in FRAME_KEYS) for d in data):  # COCO results: annotations only, the frame id
            anns = [d if "image_id" in d else {**d, "image_id": next(d[k] for k in FRAME_KEYS if k in d)}
                    for d in data]
            return [_read_coco(path, {"annotations": anns}, timing, layout, allow_empty)]
    raise DwbenchError("not a known keypoint format: expected COCO JSON (images + annotations), COCO results (a "
                       "list of annotations with image_id or frame), mmpose inferencer JSON (a list of frames with "
                       "instances) or npy (T, J, 3) / (V, T, J, 3)", path)


def _empty(path: Path, names: tuple[str, ...]) -> ViewDetections:
    """A view without any detection (N = 0)."""
    J = len(names)
    return ViewDetections(path, np.zeros(0), np.zeros((0, J, 2)), np.zeros((0, J)), names)


def _read_npy(path: Path, layout: str | None) -> list[ViewDetections]:
    try:
        a = np.load(path, allow_pickle=False)
    except (OSError, ValueError, EOFError) as e:
        raise DwbenchError(f"cannot read npy file ({type(e).__name__}: {e})", path) from None
    if a.dtype.kind not in "iuf" or a.ndim not in (3, 4) or a.shape[-1] != 3 or a.shape[-3] < 1:
        raise DwbenchError(f"npy keypoints must be numeric (T, J, 3) or (V, T, J, 3) [x px, y px, confidence], "
                           f"got {a.dtype} {a.shape}", path)
    a = np.asarray(a, dtype=np.float64).reshape((-1,) + a.shape[-3:])
    names = layout_names(layout or DEFAULT_LAYOUT, path)
    if a.shape[2] != len(names):
        raise DwbenchError(f"{a.shape[2]} joints per frame, layout {layout or DEFAULT_LAYOUT} has {len(names)} "
                           f"(give the layout)", path)
    conf = a[..., 2]
    if np.any(np.isinf(a[..., :2])) or np.any(~np.isfinite(conf) & ~np.isnan(conf)):
        raise DwbenchError("npy keypoints have inf values", path)
    conf = np.where(np.isfinite(conf) & np.all(np.isfinite(a[..., :2]), axis=-1), conf, 0.0)
    T = a.shape[1]
    return [ViewDetections(path, np.arange(T, dtype=np.float64), a[v, ..., :2], conf[v], names)
            for v in range(a.shape[0])]


def _number(value, what: str, path: Path) -> float:
    if isinstance(value, bool) or not isinstance(value, (int, float)) or not np.isfinite(value):
        raise DwbenchError(f"{what} must be a finite number, got {value!r}", path)
    return float(value)


def _frame_of_image(img: dict, path: Path) -> float:
    """An image's frame id: its ``frame_id``, else the last number in its ``file_name``, else its ``id``."""
    if "frame_id" in img:
        return _number(img["frame_id"], f"image {img.get('id')!r}: frame_id", path)
    digits = re.findall(r"\d+", Path(str(img.get("file_name", ""))).stem)
    if digits:
        return float(digits[-1])
    if "id" in img:
        return _number(img["id"], "image id", path)
    raise DwbenchError(f"an image has no frame_id, file_name with a frame number, or id: {img!r}"[:200], path)


def _read_coco(path: Path, data: dict, timing: str, layout: str | None, allow_empty: bool = False) -> ViewDetections:
    anns = data.get("annotations")
    images = data.get("images")
    if not isinstance(anns, list) or (images is not None and not isinstance(images, list)):
        raise DwbenchError("COCO 'images' and 'annotations' must be lists", path)
    names = None
    for cat in data.get("categories") or []:
        if isinstance(cat, dict) and isinstance(cat.get("keypoints"), list) and cat["keypoints"]:
            names = tuple(str(n) for n in cat["keypoints"])
            break
    if layout is not None or names is None:
        names = layout_names(layout or DEFAULT_LAYOUT, path)
    J = len(names)
    key_of: dict = {}
    for img in images or []:
        if not isinstance(img, dict) or "id" not in img:
            raise DwbenchError("every COCO image needs an id", path)
        if timing == "timestamp":
            if "timestamp_ms" not in img:
                raise DwbenchError(f"image {img['id']!r} has no timestamp_ms (needed with timestamp timing)", path)
            key_of[img["id"]] = _number(img["timestamp_ms"], f"image {img['id']!r}: timestamp_ms", path)
        else:
            key_of[img["id"]] = _frame_of_image(img, path)
    best: dict = {}  # image id -> (score, keypoints (J, 3))
    for i, ann in enumerate(anns):
        if not isinstance(ann, dict) or "keypoints" not in ann or "image_id" not in ann:
            raise DwbenchError(f"annotation {i} has no keypoints or image_id", path)
        kp = ann["keypoints"]
        if not isinstance(kp, list) or len(kp) != 3 * J or \
                not all(isinstance(v, (int, float)) and not isinstance(v, bool) for v in kp):
            raise DwbenchError(f"annotation {i}: keypoints must be {3 * J} numbers [x, y, v] * {J}, got "
                               f"{len(kp) if isinstance(kp, list) else type(kp).__name__}", path)
        k = np.asarray(kp, dtype=np.float64).reshape(J, 3)
        if not np.all(np.isfinite(k)):
            raise DwbenchError(f"annotation {i}: keypoints have NaN or inf values", path)
        score = _number(ann["score"], f"annotation {i}: score", path) if "score" in ann else float(
            np.clip(k[:, 2], 0, 1).mean())
        img = ann["image_id"]
        if images is None:
            if timing == "timestamp":
                raise DwbenchError("COCO results without 'images' have no timestamp_ms", path)
            key_of.setdefault(img, _number(img, f"annotation {i}: image_id", path))
        elif img not in key_of:
            raise DwbenchError(f"annotation {i}: image_id {img!r} is not among the images", path)
        if img not in best or score > best[img][0]:  # several people: the highest score wins
            best[img] = (score, k)
    if not best:
        if allow_empty:
            return _empty(path, names)
        raise DwbenchError("no annotation with keypoints in the file", path)
    ids = sorted(best, key=lambda i: key_of[i])
    k = np.stack([best[i][1] for i in ids])
    third = k[..., 2]
    # COCO ground truth writes visibility flags 0/1/2 there, detectors a score in [0, 1]
    conf = (third > 0).astype(np.float64) if third.max() > 1 else np.clip(third, 0.0, 1.0)
    return ViewDetections(path, np.array([key_of[i] for i in ids]), k[..., :2], conf, names)


def _instance_score(inst: dict, scores: np.ndarray, where: str, path: Path) -> float:
    s = inst.get("bbox_score")
    if s is None:
        return float(scores.mean())
    if isinstance(s, list) and len(s) == 1:
        s = s[0]
    return _number(s, f"{where}: bbox_score", path)


def _read_mmpose(path: Path, frames: list, timing: str, layout: str | None,
                 allow_empty: bool = False) -> ViewDetections:
    names = layout_names(layout or DEFAULT_LAYOUT, path)
    J = len(names)
    keys, kps, confs = [], [], []
    for n, fr in enumerate(frames):
        where = f"frame entry {n}"
        if timing == "timestamp":
            if "timestamp_ms" not in fr:
                raise DwbenchError(f"{where} has no timestamp_ms (needed with timestamp timing)", path)
            key = _number(fr["timestamp_ms"], f"{where}: timestamp_ms", path)
        else:
            key = _number(fr["frame_id"], f"{where}: frame_id", path) if "frame_id" in fr else float(n)
        insts = fr["instances"]
        if not isinstance(insts, list):
            raise DwbenchError(f"{where}: instances must be a list", path)
        best = None
        for m, inst in enumerate(insts):
            w = f"{where}, instance {m}"
            try:
                kp = np.asarray(inst["keypoints"], dtype=np.float64)
                sc = np.asarray(inst.get("keypoint_scores", np.ones(len(kp))), dtype=np.float64)
            except (TypeError, ValueError, KeyError):
                raise DwbenchError(f"{w}: keypoints must be [[x, y]] * J and keypoint_scores [J] numbers",
                                   path) from None
            if kp.ndim != 2 or kp.shape[1] < 2 or sc.shape != (kp.shape[0],):
                raise DwbenchError(f"{w}: keypoints must be (J, 2) with keypoint_scores (J,), got {kp.shape} "
                                   f"and {sc.shape}", path)
            if kp.shape[0] < J:
                raise DwbenchError(f"{w}: {kp.shape[0]} keypoints, layout {layout or DEFAULT_LAYOUT} has {J}",
                                   path)
            # whole-body models list the 17 COCO body keypoints first
            kp, sc = kp[:J, :2], sc[:J]
            if not (np.all(np.isfinite(kp)) and np.all(np.isfinite(sc))):
                raise DwbenchError(f"{w}: keypoints or scores have NaN or inf values", path)
            score = _instance_score(inst, sc, w, path)
            if best is None or score > best[0]:
                best = (score, kp, sc)
        if best is not None:
            keys.append(key)
            kps.append(best[1])
            confs.append(np.clip(best[2], 0.0, 1.0))
    if not keys:
        if allow_empty:
            return _empty(path, names)
        raise DwbenchError("no instance with keypoints in the file", path)
    order = np.argsort(keys, kind="stable")
    return ViewDetections(path, np.asarray(keys)[order], np.stack(kps)[order], np.stack(confs)[order], names)
