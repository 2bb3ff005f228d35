"""The interpolation baselines (``interp-linear``, ``interp-slerp``): triangulate at the synchronised keyframes
(all views every V*K frames), then fill the output frames between keyframes.

``interp-slerp`` follows the usual bone-direction SLERP along the kinematic tree (../shared/specs/
adafuse-reference.md section 2.3): root position and bone lengths interpolated linearly, bone directions by
spherical linear interpolation, joints rebuilt from the root outward. Both are non-causal (they use the next
keyframe) and hold the last keyframe after it.
"""

from __future__ import annotations

import numpy as np

from ..data.specs import skeleton
from ..errors import DwbenchError
from . import register
from ..options import Option
from .base import Method
from .observations import capture_keypoints, views_at_frames
from .triangulate import triangulate_views

_SMALL_ANGLE = 1e-6  # rad; below it SLERP falls back to normalised lerp (sin(omega) -> 0)
_SMALL_LENGTH = 1e-9  # mm; a bone this short has no direction


def lerp_poses(p0: np.ndarray, p1: np.ndarray, t: np.ndarray) -> np.ndarray:
    """Joint-wise linear interpolation. ``p0``, ``p1`` (*, J, 3) mm, ``t`` (*,) in [0, 1] -> (*, J, 3) mm."""
    t = np.asarray(t, dtype=np.float64)[..., None, None]
    return (1 - t) * p0 + t * p1


def _perpendicular(u: np.ndarray) -> np.ndarray:
    """A unit vector (*, 3) perpendicular to unit ``u`` (*, 3): cross with the axis ``u`` is least aligned to."""
    axis = np.eye(3)[np.argmin(np.abs(u), axis=-1)]
    w = np.cross(u, axis)
    return w / np.linalg.norm(w, axis=-1, keepdims=True)


def slerp_directions(u0: np.ndarray, u1: np.ndarray, t: np.ndarray) -> np.ndarray:
    """Spherical linear interpolation of unit vectors ``u0``, ``u1`` (*, 3) at ``t`` (*,) -> (*, 3).

    Written as ``cos(t w) u0 + sin(t w) v`` with ``v`` the unit component of ``u1`` orthogonal to ``u0``; this is
    the textbook ``sin((1-t) w)/sin w u0 + sin(t w)/sin w u1`` but stays defined for antipodal directions
    (``v`` is then any perpendicular, so the path is one of the half great circles). Below a tiny angle it is a
    normalised lerp.
    """
    t = np.asarray(t, dtype=np.float64)[..., None]
    c = np.clip(np.sum(u0 * u1, axis=-1, keepdims=True), -1.0, 1.0)
    omega = np.arccos(c)
    v = u1 - c * u0
    nv = np.linalg.norm(v, axis=-1, keepdims=True)
    v = np.where(nv > 1e-12, v / np.where(nv > 1e-12, nv, 1.0), _perpendicular(u0))
    out = np.cos(t * omega) * u0 + np.sin(t * omega) * v
    nl = (1 - t) * u0 + t * u1
    nl = nl / np.maximum(np.linalg.norm(nl, axis=-1, keepdims=True), 1e-300)
    return np.where(omega < _SMALL_ANGLE, nl, out)


def _topological_order(parents: np.ndarray) -> list[int]:
    order: list[int] = []
    placed: set[int] = set()
    while len(order) < len(parents):
        added = [j for j, p in enumerate(parents) if j not in placed and (p < 0 or p in placed)]
        if not added:
            raise DwbenchError(f"joint parents {list(parents)} are not a tree")
        order += added
        placed.update(added)
    return order


def slerp_poses(p0: np.ndarray, p1: np.ndarray, t: np.ndarray, parents) -> np.ndarray:
    """Bone-direction SLERP along the kinematic tree.

    Args:
        p0, p1: (*, J, 3) mm, the poses at t = 0 and t = 1 (any frame, e.g. world).
        t: (*,) in [0, 1].
        parents: (J,) parent index of each joint, -1 at the root(s).
    Returns:
        (*, J, 3) mm: root(s) and bone lengths interpolated linearly, bone directions by SLERP.
    """
    parents = np.asarray(parents, dtype=np.int64)
    p0, p1 = np.asarray(p0, dtype=np.float64), np.asarray(p1, dtype=np.float64)
    if p0.shape != p1.shape or p0.shape[-2] != parents.size:
        raise DwbenchError(f"slerp needs two poses (*, J={parents.size}, 3) of one shape, got {p0.shape}, {p1.shape}")
    out = np.empty(np.broadcast_shapes(p0.shape, np.shape(t) + (1, 1)))
    tt = np.asarray(t, dtype=np.float64)
    for j in _topological_order(parents):
        p = parents[j]
        if p < 0:
            out[..., j, :] = lerp_poses(p0[..., j:j + 1, :], p1[..., j:j + 1, :], tt)[..., 0, :]
            continue
        b0, b1 = p0[..., j, :] - p0[..., p, :], p1[..., j, :] - p1[..., p, :]
        l0, l1 = np.linalg.norm(b0, axis=-1), np.linalg.norm(b1, axis=-1)
        ok = (l0 > _SMALL_LENGTH) & (l1 > _SMALL_LENGTH)
        u0 = b0 / np.where(ok, l0, 1.0)[..., None]
        u1 = b1 / np.where(ok, l1, 1.0)[..., None]
        bone = slerp_directions(u0, u1, tt) * ((1 - tt) * l0 + tt * l1)[..., None]
        # A degenerate (zero-length) bone has no direction: interpolate its vector instead.
        bone = np.where(ok[..., None], bone, (1 - tt)[..., None] * b0 + tt[..., None] * b1)
        out[..., j, :] = out[..., p, :] + bone
    return out


def interpolate_keyframes(key_frames: np.ndarray, key_poses: np.ndarray, frames: np.ndarray, mode: str = "linear",
                          parents=None) -> np.ndarray:
    """Poses at query frames from poses at keyframes.

    Args:
        key_frames: (K,) int, strictly increasing keyframe indices.
        key_poses: (K, J, 3) mm.
        frames: (N,) int query frames.
        mode: ``linear`` (per joint) or ``slerp`` (:func:`slerp_poses`, needs ``parents`` (J,)).
    Returns:
        (N, J, 3) mm; exact on keyframes, the first/last keyframe held before/after them.
    """
    kf = np.asarray(key_frames, dtype=np.int64)
    if kf.size == 0 or np.any(np.diff(kf) <= 0):
        raise DwbenchError("interpolation needs at least one keyframe, in strictly increasing order")
    f = np.asarray(frames, dtype=np.int64)
    a = np.clip(np.searchsorted(kf, f, side="right") - 1, 0, kf.size - 1)
    b = np.minimum(a + 1, kf.size - 1)
    span = (kf[b] - kf[a]).astype(np.float64)
    t = np.where(span > 0, (f - kf[a]) / np.where(span > 0, span, 1.0), 0.0)
    t = np.clip(t, 0.0, 1.0)
    if mode == "linear":
        return lerp_poses(key_poses[a], key_poses[b], t)
    if mode == "slerp":
        if parents is None:
            raise DwbenchError("slerp interpolation needs the skeleton's joint parents")
        return slerp_poses(key_poses[a], key_poses[b], t, parents)
    raise DwbenchError(f"unknown interpolation mode {mode!r} (known: linear, slerp)")


def keyframe_poses(seq, source: str, schedule, weighted: bool = True) -> tuple[np.ndarray, np.ndarray]:
    """Triangulate every synchronised group of captures: ``(key_frames (K,) int, key_poses (K, J, 3) mm world)``.

    ``weighted``: confidence-weighted DLT (else every captured view counts 1, the paper's "Algebraic").
    Dropped views count as weight 0; a keyframe whose every capture was dropped is absent. A capture that did not
    see a joint (confidence 0) is left out of that joint's DLT where 2 views or more saw it, and otherwise bridged:
    the view's 2D of that joint interpolated linearly in time between its nearest captures that saw it (held
    after the last; weight 0 before the first).
    """
    kp, cf = seq.keypoints(source)
    uv_cap, cf_cap = capture_keypoints(kp, cf, schedule)
    caps = schedule.captures
    groups = np.unique(caps["group"])
    row = np.searchsorted(groups, caps["group"])
    J = uv_cap.shape[1]
    uv = np.zeros((schedule.n_views, groups.size, J, 2))
    conf = np.zeros((schedule.n_views, groups.size, J))
    uv[caps["view"], row], conf[caps["view"], row] = uv_cap, cf_cap
    key_frames = np.zeros(groups.size, dtype=np.int64)
    key_frames[row] = caps["frame"]
    missed = np.zeros(conf.shape, dtype=bool)
    missed[caps["view"], row] = ~(cf_cap > 0)
    missed &= ((conf > 0).sum(axis=0) < 2)[None]         # (a joint that 2 views saw is theirs to triangulate)
    if missed.any():
        b_uv, b_conf = views_at_frames(schedule, uv_cap, cf_cap, key_frames, "linear", bridge="always")
        uv, conf = np.where(missed[..., None], b_uv, uv), np.where(missed, b_conf, conf)
    return key_frames, triangulate_views(seq.cameras, uv, conf, weighted)


def _joint_parents(seq, n_joints: int) -> np.ndarray:
    parents = getattr(seq, "joint_parents", None)
    if parents is None:
        store = getattr(seq, "store", None)
        parents = getattr(store, "joint_parents", None)
    if parents is None:  # a reader that does not expose the store's skeleton: the h36m17 one if it fits
        parents = skeleton("h36m17").parents
    parents = np.asarray(parents, dtype=np.int64)
    if parents.size != n_joints:
        raise DwbenchError(f"joint parents list {parents.size} joints, the poses have {n_joints}")
    return parents


class _Interpolate(Method):
    inputs = ("sync",)
    mode = "linear"
    OPTIONS = {"weighted": Option(True, "confidence-weighted DLT of the keyframes (false: unweighted, Algebraic)")}
    #: the interpolation's name in the label
    interp_label = "Lerp"

    def __init__(self, **options):
        super().__init__(**options)
        # the label states the keyframes' weighting, like triangulate's ("Algebraic" = unweighted DLT)
        self.label = f"{'Triangulate (weighted)' if self.options['weighted'] else 'Algebraic'}+{self.interp_label}"

    def predict(self, seq, source: str, schedule, frames: np.ndarray | None = None) -> np.ndarray:
        if schedule.kind != "sync":
            raise DwbenchError(f"{self.name} needs a sync schedule, got {schedule.kind!r}")
        key_frames, key_poses = keyframe_poses(seq, source, schedule, self.options["weighted"])
        parents = _joint_parents(seq, key_poses.shape[1]) if self.mode == "slerp" else None
        poses = interpolate_keyframes(key_frames, key_poses, schedule.output_frames, self.mode, parents)
        return self.at_frames(poses, schedule, frames)


@register("interp-linear")
class InterpLinear(_Interpolate):
    """Triangulated synchronised keyframes, joints interpolated linearly in between."""

    label = "Triangulate (weighted)+Lerp"
    mode = "linear"
    interp_label = "Lerp"


@register("interp-slerp")
class InterpSlerp(_Interpolate):
    """Triangulated synchronised keyframes, bone directions interpolated by SLERP in between."""

    label = "Triangulate (weighted)+SLERP"
    mode = "slerp"
    interp_label = "SLERP"
