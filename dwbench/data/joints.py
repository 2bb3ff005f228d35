"""Joint channels named by another toolkit -> dwbench's h36m17 joints, for keypoints and for heatmaps.

A researcher's detector names its channels (mmpose's Human3.6M names, COCO-17, the official DenseWarper code's
20-channel union, ...). :func:`channel_plan` joins them to h36m17 by name through ``data_specs/skeletons.yaml``: a
known layout's exact name list is mapped by its ``to_h36m17``; any other list joins by ``joint_spellings``. An
h36m17 joint without a channel is derived as the field's COCO -> Human3.6M converters do (``derive_h36m17``:
pelvis = mid-hips, thorax = mid-shoulders, spine = mid(pelvis, thorax), head from the eyes and ears, neck_nose =
the nose); a channel set that cannot give one is refused naming the joint.

:func:`map_keypoints` and :func:`map_heatmaps` apply a plan. A derived joint's confidence (and its map's peak) is
the lowest of its sources': a pelvis is no surer than its less sure hip.
"""

from __future__ import annotations

import re
from functools import lru_cache
from typing import Sequence, Union

import numpy as np

from ..errors import DwbenchError
from .specs import load_yaml, skeleton

#: one h36m17 joint of a plan: a channel index, or a pair of points whose midpoint it is
Point = Union[int, tuple["Point", "Point"]]


def normalise(name: str) -> str:
    """A channel name as the tables spell it: lower case, spaces and hyphens as underscores (``"Upper Neck"``
    -> ``"upper_neck"``)."""
    return re.sub(r"[\s\-]+", "_", str(name).strip()).lower()


@lru_cache(maxsize=1)
def _layouts() -> tuple[tuple[str, tuple[str, ...], tuple[int, ...]], ...]:
    """(layout, normalised names, to_h36m17) of every layout with names and a mapping, once per alias list."""
    spec = load_yaml("skeletons.yaml")
    out = [("h36m17", tuple(normalise(n) for n in names), tuple(range(17)))
           for names in [spec["h36m17"]["names"], *(spec["h36m17"].get("aliases") or {}).values()]]
    for name, s in spec.items():
        if not isinstance(s, dict) or "names" not in s or "to_h36m17" not in s:
            continue
        for names in [s["names"], *(s.get("aliases") or {}).values()]:
            out.append((name, tuple(normalise(n) for n in names), tuple(int(i) for i in s["to_h36m17"])))
    return tuple(out)


@lru_cache(maxsize=1)
def _spellings() -> dict[str, str]:
    """Every known spelling -> its canonical name (an h36m17 joint or a face point)."""
    out: dict[str, str] = {}
    for canonical, names in load_yaml("skeletons.yaml")["joint_spellings"].items():
        for n in names:
            out[normalise(n)] = canonical
    return out


def _by_name(names: tuple[str, ...], where: str) -> dict[str, int]:
    """Canonical name -> channel index of the channels with a known spelling (the others are ignored)."""
    spell = _spellings()
    found: dict[str, int] = {}
    for i, n in enumerate(names):
        c = spell.get(n)
        if c is None:
            continue
        if c in found:
            raise DwbenchError(f"{where}channels {names[found[c]]!r} and {n!r} are both joint {c!r}")
        found[c] = i
    return found


def _leaves(key: str, rules: dict) -> list[str]:
    """The channel names ``key`` can be derived from (for the refusal's message)."""
    if key not in rules:
        return [key]
    return [leaf for alt in rules[key] for p in alt for leaf in _leaves(p, rules)]


@lru_cache(maxsize=64)
def _plan(names: tuple[str, ...], where: str) -> tuple[Point, ...]:
    for _, layout_names, mapping in _layouts():
        if names == layout_names:
            direct = {skeleton("h36m17").names[j]: i for j, i in enumerate(mapping) if i >= 0}
            have = {**_by_name(names, where), **direct} if len(direct) < 17 else direct
            break
    else:
        have = _by_name(names, where)
    rules = load_yaml("skeletons.yaml")["derive_h36m17"]

    def point(key: str, seen: tuple = ()) -> Point | None:
        if key in have:
            return have[key]
        for alt in rules.get(key, []) if key not in seen else []:
            pts = [point(p, seen + (key,)) for p in alt]
            found = [p for p in pts if p is not None]
            if len(found) == len(pts):
                return found[0] if len(found) == 1 else (found[0], found[1])
        return None

    plan = []
    for joint in skeleton("h36m17").names:
        p = point(joint)
        if p is None:
            need = sorted(set(_leaves(joint, rules)) | {joint})
            shown = ", ".join(names[:20]) + (f", ... ({len(names)} channels)" if len(names) > 20 else "")
            raise DwbenchError(f"{where}the channels ({shown}) give no h36m17 joint {joint!r} (it needs "
                               f"a channel named one of: {', '.join(need)})")
        plan.append(p)
    return tuple(plan)


def channel_plan(names: Sequence[str], where: str = "") -> tuple[Point, ...]:
    """How each h36m17 joint (store order) is read from channels named ``names`` (J,): a channel index, or a pair
    of points (nested) whose midpoint it is. ``where`` prefixes the refusal (e.g. ``"S9/Walking_1: "``).

    Raises:
        DwbenchError naming the first h36m17 joint the channels cannot give, or two channels that are one joint.
    """
    if isinstance(names, str) or not len(names):
        raise DwbenchError(f"{where}the channel names must be a non-empty list of joint names")
    return _plan(tuple(normalise(n) for n in names), where)


def map_keypoints(kp: np.ndarray, conf: np.ndarray, names: Sequence[str]) -> tuple[np.ndarray, np.ndarray]:
    """2D keypoints in channels named ``names`` -> h36m17.

    Args:
        kp: (..., J, 2) px (any image frame; a derived joint is the midpoint of its sources in that frame).
        conf: (..., J) confidence of each keypoint.
        names: (J,) channel names (dwbench's, mmpose's Human3.6M or COCO names, COCO-17, the official DenseWarper
            20-channel union; see :func:`channel_plan`).

    Returns:
        kp17 (..., 17, 2) float64 px in h36m17 order, conf17 (..., 17) float64: a channel's own confidence, a
        derived joint's the minimum of its sources' (finite wherever the sources are).
    """
    kp = np.asarray(kp, dtype=np.float64)
    conf = np.asarray(conf, dtype=np.float64)
    if kp.ndim < 2 or kp.shape[-1] != 2 or kp.shape[-2] != len(names) or conf.shape != kp.shape[:-1]:
        raise DwbenchError(f"map_keypoints: keypoints must be (..., J={len(names)}, 2) with confidence (..., J), got "
                           f"{kp.shape} and {conf.shape}")
    pts = [_keypoint(p, kp, conf) for p in channel_plan(names)]
    return np.stack([k for k, _ in pts], axis=-2), np.stack([c for _, c in pts], axis=-1)


# module-level recursions: a nested function that calls itself is a reference cycle, which would keep the
# arrays it closes over alive until the garbage collector happens to run (a block of heatmaps per call)
def _keypoint(p: Point, kp: np.ndarray, conf: np.ndarray) -> tuple[np.ndarray, np.ndarray]:
    if isinstance(p, int):
        return kp[..., p, :], conf[..., p]
    (ka, ca), (kb, cb) = _keypoint(p[0], kp, conf), _keypoint(p[1], kp, conf)
    return 0.5 * (ka + kb), np.minimum(ca, cb)


def _distribution(p: Point, hm: np.ndarray, cache: dict) -> tuple[np.ndarray, np.ndarray]:
    """(distribution (..., H, W) summing to 1 or 0, peak (...,) >= 0) of a point of a plan."""
    from .heatmaps import midpoint_distribution

    if p not in cache:
        if isinstance(p, int):
            m = np.maximum(np.asarray(hm[..., p, :, :], np.float32), np.float32(0))
            cache[p] = m / np.maximum(m.sum(axis=(-2, -1), keepdims=True), _TINY), m.max(axis=(-2, -1))
        else:
            (da, pa), (db, pb) = _distribution(p[0], hm, cache), _distribution(p[1], hm, cache)
            cache[p] = midpoint_distribution(da, db), np.minimum(pa, pb)
    return cache[p]


_TINY = np.float32(1e-30)


#: a derived map's values below this fraction of its peak are set to 0 (FFT round-off, ~1e-7 of the peak)
DERIVED_FLOOR = 1e-4


def map_heatmaps(hm: np.ndarray, names: Sequence[str]) -> np.ndarray:
    """Heatmaps in channels named ``names`` -> h36m17 heatmaps.

    Args:
        hm: (..., J, H, W) heatmaps (any scale; heatmap px).
        names: (J,) channel names (see :func:`map_keypoints`).

    Returns:
        (..., 17, H, W) float32: a channel's map as given; a derived joint's map is the distribution of the midpoint
        of its two sources (:func:`dwbench.data.heatmaps.midpoint_distribution` of their maps, clipped at 0 and
        normalised), scaled to peak = the lower of their peaks (a derived joint from an empty map is empty).
    """
    hm = np.asarray(hm)
    if hm.ndim < 3 or hm.shape[-3] != len(names):
        raise DwbenchError(f"map_heatmaps: heatmaps must be (..., J={len(names)}, H, W), got {hm.shape}")
    plan = channel_plan(names)
    out = np.empty(hm.shape[:-3] + (17,) + hm.shape[-2:], np.float32)
    direct = [j for j, p in enumerate(plan) if isinstance(p, int)]
    out[..., direct, :, :] = hm[..., [plan[j] for j in direct], :, :]     # one gather, cast into place
    cache: dict = {}
    for j, p in enumerate(plan):
        if isinstance(p, int):
            continue
        d, peak = _distribution(p, hm, cache)
        m = d * (peak[..., None, None] / np.maximum(d.max(axis=(-2, -1), keepdims=True), _TINY))
        out[..., j, :, :] = np.where(m >= np.float32(DERIVED_FLOOR) * peak[..., None, None], m, np.float32(0))
    return out
