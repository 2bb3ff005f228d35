"""A mannequin of capsules and ellipsoids posed by the 17 Human3.6M joints.

Limbs are capsules from joint to joint, so the pose is the motion's own; the torso, pelvis, head, hair, ears, eyes
and nose are ellipsoids in a body frame built from the joints (up: pelvis -> thorax; left: the person's own, from
the hips and shoulders; forward = left x up). Radii scale with the sequence's own bone lengths (median over its
frames), times the subject's :class:`~dwbench.data.render.look.Look` thickness. Everything is world frame, mm.

The h36m17 neck_nose joint sits about at the chin and the head joint about at the middle of the skull (the skull
reaches about 110 mm above it). The front of the body is made unmistakable, since BlazePose otherwise takes a
person facing the camera for one seen from behind: a face under hair that covers only the top and the back of the
head, a shirt front and a belt buckle that a back does not have, and shoes whose toes reach well ahead of the ankle.
"""

from __future__ import annotations

from dataclasses import dataclass

import numpy as np

from .look import EYE_WHITE, HAIR, PUPIL, SHIRT, SHIRT_FRONT, SHOES, SKIN, TROUSERS, Look

# h36m17 indices
PELVIS, R_HIP, R_KNEE, R_ANKLE, L_HIP, L_KNEE, L_ANKLE, SPINE, THORAX, NECK, HEAD = range(11)
L_SHOULDER, L_ELBOW, L_WRIST, R_SHOULDER, R_ELBOW, R_WRIST = range(11, 17)

# How far the skull's up axis leans forward of h36m17's neck_nose -> head segment, degrees.
HEAD_TILT_DEG = 35.0


@dataclass(frozen=True)
class Mannequin:
    """Primitives of T poses, world frame mm.

    Attributes:
        cap_a, cap_b: (T, C, 3) capsule segment ends; cap_r: (C,) radii; cap_mat: (C,) material indices.
        ell_c: (T, E, 3) ellipsoid centres; ell_axes: (T, E, 3, 3) orthonormal axes (rows); ell_radii: (E, 3)
            semi-axes along them; ell_mat: (E,) material indices.
    """

    cap_a: np.ndarray
    cap_b: np.ndarray
    cap_r: np.ndarray
    cap_mat: np.ndarray
    ell_c: np.ndarray
    ell_axes: np.ndarray
    ell_radii: np.ndarray
    ell_mat: np.ndarray


def _unit(v: np.ndarray) -> np.ndarray:
    return v / np.maximum(np.linalg.norm(v, axis=-1, keepdims=True), 1e-9)


def body_frame(joints: np.ndarray) -> tuple[np.ndarray, np.ndarray, np.ndarray]:
    """(left, forward, up) unit vectors (T, 3) each of poses ``joints`` (T, 17, 3) world mm: up along pelvis ->
    thorax, left (the person's own) from the hips and shoulders made orthogonal to up, forward = left x up."""
    up = _unit(joints[:, THORAX] - joints[:, PELVIS])
    side = (joints[:, L_HIP] - joints[:, R_HIP]) + (joints[:, L_SHOULDER] - joints[:, R_SHOULDER])
    left = _unit(side - (side * up).sum(-1, keepdims=True) * up)
    return left, np.cross(left, up), up


def _frame_towards(up: np.ndarray, left_hint: np.ndarray) -> np.ndarray:
    """Axes (T, 3, 3), rows (left, forward, up), of a frame whose up is ``up`` (T, 3) and whose left is
    ``left_hint`` (T, 3) made orthogonal to it."""
    up = _unit(up)
    left = _unit(left_hint - (left_hint * up).sum(-1, keepdims=True) * up)
    return np.stack([left, np.cross(left, up), up], axis=1)


def bone_lengths(joints: np.ndarray) -> dict[str, float]:
    """Median lengths (mm) over the frames of ``joints`` (T, 17, 3) of the bones the radii scale with."""
    def med(i, j):
        return float(np.median(np.linalg.norm(joints[:, i] - joints[:, j], axis=-1)))
    return {"thigh": (med(R_HIP, R_KNEE) + med(L_HIP, L_KNEE)) / 2,
            "shin": (med(R_KNEE, R_ANKLE) + med(L_KNEE, L_ANKLE)) / 2,
            "upper_arm": (med(R_SHOULDER, R_ELBOW) + med(L_SHOULDER, L_ELBOW)) / 2,
            "forearm": (med(R_ELBOW, R_WRIST) + med(L_ELBOW, L_WRIST)) / 2,
            "hips": med(L_HIP, R_HIP), "shoulders": med(L_SHOULDER, R_SHOULDER),
            "back": med(PELVIS, SPINE) + med(SPINE, THORAX), "head": med(THORAX, NECK) + med(NECK, HEAD)}


def build_mannequin(joints: np.ndarray, look: Look) -> Mannequin:
    """The mannequin of poses ``joints`` (T, 17, 3) world mm (h36m17 order) dressed as ``look``."""
    j = np.asarray(joints, dtype=np.float64)
    bl = bone_lengths(j)
    left, fwd, up = body_frame(j)
    ls, ts = look.limb_scale, look.torso_scale
    caps: list[tuple[np.ndarray, np.ndarray, float, int]] = []
    ells: list[tuple[np.ndarray, np.ndarray, np.ndarray, int]] = []
    forearm = SHIRT if look.long_sleeves else SKIN
    shin = SKIN if look.shorts else TROUSERS
    # horizontal forward, for the feet (the h36m17 joints have no toes: shoes point where the body faces)
    fwd_h = _unit(fwd * np.array([1.0, 1.0, 0.0]))
    foot = 0.55 * bl["shin"]
    for hip, knee, ankle, sh, elbow, wrist in ((R_HIP, R_KNEE, R_ANKLE, R_SHOULDER, R_ELBOW, R_WRIST),
                                               (L_HIP, L_KNEE, L_ANKLE, L_SHOULDER, L_ELBOW, L_WRIST)):
        caps.append((j[:, hip], j[:, knee], 0.13 * ls * bl["thigh"], TROUSERS))
        caps.append((j[:, knee], j[:, ankle], 0.095 * ls * bl["shin"], shin))
        down = np.array([0.0, 0.0, 1.0])
        # the toe reaches about 0.5 shin ahead of the ankle, the heel little behind it: a foot seen from the front
        # and one seen from behind differ
        caps.append((j[:, ankle] - 0.15 * foot * fwd_h - 25 * down, j[:, ankle] + 0.85 * foot * fwd_h - 40 * down,
                     0.16 * bl["shin"] * 0.5 + 3, SHOES))
        # the shoulder's mass (trapezius to deltoid): thicker than the arm, so the shoulder is its rounded end
        caps.append((j[:, THORAX] + 0.1 * (j[:, sh] - j[:, THORAX]) - 15 * up, j[:, sh],
                     0.2 * ls * bl["upper_arm"], SHIRT))
        caps.append((j[:, sh], j[:, elbow], 0.15 * ls * bl["upper_arm"], SHIRT))
        caps.append((j[:, elbow], j[:, wrist], 0.13 * ls * bl["forearm"], forearm))
        hand = _unit(j[:, wrist] - j[:, elbow])
        caps.append((j[:, wrist] + 25 * hand, j[:, wrist] + 0.4 * bl["forearm"] * hand, 0.13 * bl["forearm"], SKIN))

    hips_w, sh_w = bl["hips"], bl["shoulders"]
    pelvis_axes = _frame_towards(j[:, SPINE] - j[:, PELVIS], left)
    ells.append((j[:, PELVIS] + 0.25 * (j[:, SPINE] - j[:, PELVIS]), pelvis_axes,
                 np.array([0.68 * hips_w * ts, 0.42 * hips_w * ts, 0.17 * bl["back"]]), TROUSERS))
    ells.append((j[:, PELVIS] + 0.75 * (j[:, SPINE] - j[:, PELVIS]), pelvis_axes,
                 np.array([0.62 * hips_w * ts, 0.4 * hips_w * ts, 0.2 * bl["back"]]), SHIRT))
    chest_axes = _frame_towards(j[:, THORAX] - j[:, SPINE], j[:, L_SHOULDER] - j[:, R_SHOULDER])
    chest_c, chest_r = j[:, SPINE] + 0.45 * (j[:, THORAX] - j[:, SPINE]), np.array([0.55, 0.32, 0.0]) * sh_w * ts
    chest_r[2] = 0.32 * bl["back"]
    ells.append((chest_c, chest_axes, chest_r, SHIRT))
    # the shirt's front: a band down the chest's front in its own colour (a back has none)
    ells.append((chest_c + 0.1 * chest_r[1] * chest_axes[:, 1] - 0.05 * chest_r[2] * chest_axes[:, 2], chest_axes,
                 chest_r * np.array([0.6, 1.0, 0.93]), SHIRT_FRONT))
    # a belt buckle at the front of the waist
    ells.append((j[:, PELVIS] + 0.55 * (j[:, SPINE] - j[:, PELVIS]) + 0.98 * 0.4 * hips_w * ts * pelvis_axes[:, 1],
                 pelvis_axes, np.array([0.16, 0.05, 0.09]) * hips_w, EYE_WHITE))
    # the head. h36m17's neck_nose joint is about the chin and its head joint about the middle of the skull: the
    # segment between them leans about 35 deg behind the skull's up axis when the head is upright, so the skull's
    # up is that segment turned forward by 35 deg (along the segment itself every face looked 15-40 deg upwards).
    seg = _frame_towards(j[:, HEAD] - j[:, NECK], left)
    tilt = np.radians(HEAD_TILT_DEG)
    head_axes = _frame_towards(np.cos(tilt) * seg[:, 2] + np.sin(tilt) * seg[:, 1], left)
    hl, hf, hu = head_axes[:, 0], head_axes[:, 1], head_axes[:, 2]
    s = bl["head"] / 236.0
    rad = np.array([78.0, 98.0, 112.0]) * s
    # centre: the mean of the head joint and where the chin (neck_nose) puts it
    c = 0.5 * (j[:, HEAD] + j[:, NECK] - 0.75 * rad[1] * hf + 0.85 * rad[2] * hu)
    # the neck meets the skull under it, behind the jaw
    caps.append((j[:, THORAX] - 20 * up, c - 0.5 * rad[2] * hu - 0.2 * rad[1] * hf, 0.2 * bl["head"] * ls ** 0.5,
                 SKIN))
    ells.append((c, head_axes, rad, SKIN))
    # hair on the top and the back only: the whole face, forehead included, stays skin
    hv = look.hair_volume
    ells.append((c - (0.3 + (hv - 1.0)) * rad[1] * hf + 0.12 * rad[2] * hu, head_axes,
                 rad * np.array([1.05 * hv, 1.02 * hv, 1.03 * hv]), HAIR))
    ells.append((c + 0.95 * rad[1] * hf - 0.22 * rad[2] * hu, head_axes, np.array([15.0, 24.0, 28.0]) * s, SKIN))
    for side in (1.0, -1.0):
        ells.append((c + side * 0.99 * rad[0] * hl - 0.05 * rad[2] * hu, head_axes, np.array([14.0, 22.0, 32.0]) * s,
                     SKIN))
        eye = c + side * 0.36 * rad[0] * hl + 0.86 * rad[1] * hf + 0.08 * rad[2] * hu
        ells.append((eye, head_axes, np.array([17.0, 10.0, 11.0]) * s, EYE_WHITE))
        ells.append((eye + 9 * s * hf, head_axes, np.array([7.5, 5.0, 7.5]) * s, PUPIL))
        ells.append((c + side * 0.36 * rad[0] * hl + 0.88 * rad[1] * hf + 0.24 * rad[2] * hu, head_axes,
                     np.array([18.0, 7.0, 5.0]) * s, HAIR))                                  # eyebrow
    ells.append((c + 0.84 * rad[1] * hf - 0.5 * rad[2] * hu, head_axes, np.array([22.0, 8.0, 6.0]) * s, PUPIL))  # mouth

    return Mannequin(cap_a=np.stack([c[0] for c in caps], 1), cap_b=np.stack([c[1] for c in caps], 1),
                     cap_r=np.array([c[2] for c in caps]), cap_mat=np.array([c[3] for c in caps]),
                     ell_c=np.stack([e[0] for e in ells], 1),
                     ell_axes=np.stack([np.broadcast_to(e[1], j.shape[:1] + (3, 3)) for e in ells], 1),
                     ell_radii=np.stack([e[2] for e in ells]), ell_mat=np.array([e[3] for e in ells]))
