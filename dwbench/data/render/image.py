"""Render the detector's square crop of one camera's image: the mannequin ray-cast per sub-pixel, over the room.

Only the crop is rendered, through the exact camera model (:mod:`dwbench.data.render.rays`). Anti-aliasing:
``supersample`` x ``supersample`` rays per pixel for the person, averaged (its coverage blends it over the room,
:mod:`dwbench.data.render.room`); then an optical blur and sensor noise. Values are RGB in [0, 1]. Camera frame
mm, crop px (pixel centres at integers) unless named otherwise.
"""

from __future__ import annotations

from dataclasses import dataclass

import cv2
import numpy as np

from ...geometry.camera import Camera, project
from .look import N_MATERIALS, Look, Room
from .mannequin import Mannequin
from .raycast import capsule_normal, ellipsoid_matrix, ellipsoid_normal, ray_capsule, ray_ellipsoid
from .rays import crop_rays
from .room import RoomView, crop_room

# Specular strength of each material (skin, hair, shirt, trousers, shoes, eye white, pupil, shirt front).
_SPECULAR = np.array([0.12, 0.06, 0.03, 0.03, 0.3, 0.3, 0.4, 0.03])
assert len(_SPECULAR) == N_MATERIALS


@dataclass(frozen=True)
class ViewPrimitives:
    """A mannequin seen by one camera, all frames: camera frame mm.

    Attributes:
        cap_a, cap_b: (T, C, 3) capsule ends; cap_r: (C,) radii.
        ell_c: (T, E, 3) centres; ell_m: (T, E, 3, 3) :func:`~dwbench.data.render.raycast.ellipsoid_matrix`.
        boxes: (T, C + E, 4) ``[u0, v0, u1, v1]`` image px boxes holding each primitive's projection (capsules
            first), conservative; materials: (C + E,).
    """

    cap_a: np.ndarray
    cap_b: np.ndarray
    cap_r: np.ndarray
    ell_c: np.ndarray
    ell_m: np.ndarray
    boxes: np.ndarray
    materials: np.ndarray


def view_primitives(man: Mannequin, camera: Camera) -> ViewPrimitives:
    """``man`` (world frame) in the frame of ``camera``, with each primitive's image box.

    The box of a primitive is the box of its projected centre(s) grown by its radius at its nearest depth, times
    1.25 plus 2 px: a margin for the lens's change of scale across the box (below 10 % for the Human3.6M
    lenses)."""
    R, t = camera.R, camera.t
    a, b = man.cap_a @ R.T + t, man.cap_b @ R.T + t
    c = man.ell_c @ R.T + t
    m = ellipsoid_matrix(man.ell_axes @ R.T, man.ell_radii[None])
    f = float(max(camera.K[0, 0], camera.K[1, 1]))

    def box(points_world: np.ndarray, depth: np.ndarray, radius: np.ndarray) -> np.ndarray:
        uv = project(camera, points_world)                                    # (T, P, k, 2)
        r_px = 1.25 * f * radius / np.maximum(depth.min(-1), 1.0) + 2.0         # (T, P)
        return np.concatenate([uv.min(-2) - r_px[..., None], uv.max(-2) + r_px[..., None]], -1)

    cap_box = box(np.stack([man.cap_a, man.cap_b], 2), np.stack([a[..., 2], b[..., 2]], -1)
                  - man.cap_r[:, None], man.cap_r[None])
    rmax = man.ell_radii.max(-1)
    ell_box = box(man.ell_c[:, :, None], c[..., 2:3] - rmax[:, None], rmax[None])
    return ViewPrimitives(cap_a=a, cap_b=b, cap_r=man.cap_r, ell_c=c, ell_m=m,
                          boxes=np.concatenate([cap_box, ell_box], 1),
                          materials=np.concatenate([man.cap_mat, man.ell_mat]))


def cast(x: np.ndarray, y: np.ndarray, prims: ViewPrimitives, frame: int, boxes: np.ndarray
         ) -> tuple[np.ndarray, np.ndarray]:
    """Depth buffer of one frame's primitives.

    Args:
        x, y: (N, N) float32 rays (:func:`crop_rays`).
        prims: the view's primitives; frame: which frame.
        boxes: (P, 4) int ``[c0, r0, c1, r1]`` sub-sample boxes (end-exclusive, clipped) outside which a primitive
            is not tested (its rays miss it).

    Returns:
        depth (N, N) float32 mm (``inf``: no hit) and the index (N, N) int16 of the primitive hit (-1: none).
    """
    depth = np.full(x.shape, np.inf, np.float32)
    pid = np.full(x.shape, -1, np.int16)
    n_cap = len(prims.cap_r)
    for k, (c0, r0, c1, r1) in enumerate(boxes):
        if c1 <= c0 or r1 <= r0:
            continue
        bx, by = x[r0:r1, c0:c1], y[r0:r1, c0:c1]
        if k < n_cap:
            t = ray_capsule(bx, by, prims.cap_a[frame, k], prims.cap_b[frame, k], prims.cap_r[k])
        else:
            e = k - n_cap
            t = ray_ellipsoid(bx, by, prims.ell_c[frame, e], prims.ell_m[frame, e])
        blk = depth[r0:r1, c0:c1]
        nearer = t < blk
        blk[nearer] = t[nearer]
        pid[r0:r1, c0:c1][nearer] = k
    return depth, pid


def shade(x: np.ndarray, y: np.ndarray, depth: np.ndarray, pid: np.ndarray, prims: ViewPrimitives, frame: int,
          look: Look, room: Room, camera: Camera) -> np.ndarray:
    """Colour (N, N, 3) float32 of the rays that hit the mannequin (zero elsewhere): albedo times a hemispherical
    ambient plus Lambert diffuse of the room's key light, plus a Blinn-Phong highlight."""
    out = np.zeros(x.shape + (3,), np.float32)
    hit = np.flatnonzero(pid >= 0)
    k = pid.ravel()[hit].astype(np.int64)
    ones = np.ones(len(hit), np.float32)
    d = np.stack([x.ravel()[hit], y.ravel()[hit], ones])                     # (3, H) ray directions
    p = depth.ravel()[hit] * d                                                # (3, H) hit points, mm
    n = np.empty_like(p)
    n_cap = len(prims.cap_r)
    cap = k < n_cap
    if cap.any():
        n[:, cap] = capsule_normal(p[:, cap].T, prims.cap_a[frame, k[cap]], prims.cap_b[frame, k[cap]]).T
    if (~cap).any():
        e = k[~cap] - n_cap
        n[:, ~cap] = ellipsoid_normal(p[:, ~cap].T, prims.ell_c[frame, e], prims.ell_m[frame, e]).T
    light = (camera.R @ room.light).tolist()                                  # world -> camera frame
    up = camera.R[:, 2].tolist()                                              # world z in the camera frame
    mat = prims.materials[k]
    # half vector: light + unit direction to the eye (-d / |d|)
    inv = 1.0 / np.sqrt(d[0] * d[0] + d[1] * d[1] + 1.0)
    hx, hy, hz = light[0] - d[0] * inv, light[1] - d[1] * inv, light[2] - inv
    hn = 1.0 / np.sqrt(hx * hx + hy * hy + hz * hz)
    n_l = n[0] * light[0] + n[1] * light[1] + n[2] * light[2]
    n_h = (n[0] * hx + n[1] * hy + n[2] * hz) * hn
    lit = room.ambient * (0.75 + 0.25 * (n[0] * up[0] + n[1] * up[1] + n[2] * up[2])) \
        + room.diffuse * np.maximum(n_l, 0.0)
    spec = _SPECULAR.astype(np.float32)[mat] * np.maximum(n_h, 0.0) ** np.float32(look.shininess)
    out.reshape(-1, 3)[hit] = look.albedo.astype(np.float32)[mat] * lit[:, None] + spec[:, None]
    return out


def pixel_boxes(boxes_px: np.ndarray, affine: np.ndarray, size: int, supersample: int) -> np.ndarray:
    """Image px boxes (P, 4) -> sub-sample boxes (P, 4) int ``[c0, r0, c1, r1]`` of the crop (end-exclusive,
    clipped to the crop), through ``affine`` (2, 3) image px -> crop px (a scale and a shift)."""
    s, n = float(affine[0, 0]), size * supersample
    lo = (boxes_px[:, :2] * s + affine[:, 2] + 0.5) * supersample - 0.5
    hi = (boxes_px[:, 2:] * s + affine[:, 2] + 0.5) * supersample - 0.5
    return np.concatenate([np.clip(np.floor(lo), 0, n), np.clip(np.ceil(hi) + 1, 0, n)], 1).astype(np.int64)


def render_crop(camera: Camera, affine: np.ndarray, prims: ViewPrimitives, frame: int, look: Look, room: Room,
                background: RoomView, shadows: np.ndarray, rng: np.random.Generator, size: int = 256,
                supersample: int = 2) -> np.ndarray:
    """The crop ``affine`` (2, 3) image px -> crop px of frame ``frame`` seen by ``camera``: (size, size, 3)
    float32 RGB in [0, 1]. ``background``: :func:`room_view` of this camera; ``shadows``: see :func:`crop_room`;
    ``rng`` draws the sensor noise."""
    n = supersample
    x, y = crop_rays(camera, affine, size, n)
    boxes = pixel_boxes(prims.boxes[frame], affine, size, n)
    depth, pid = cast(x, y, prims, frame, boxes)
    body = shade(x, y, depth, pid, prims, frame, look, room, camera)
    # the mean of each pixel's n x n sub-samples (INTER_AREA at an integer factor is the box mean)
    body = cv2.resize(body, (size, size), interpolation=cv2.INTER_AREA)
    cover = cv2.resize((pid >= 0).astype(np.float32), (size, size), interpolation=cv2.INTER_AREA)
    img = body + (1.0 - cover)[..., None] * crop_room(background, affine, size, shadows)
    img = cv2.GaussianBlur(img, (0, 0), room.blur_px)
    # uniform noise of the room's sigma (sqrt(12) sigma wide): cheaper to draw than Gaussian, as plausible
    img += (rng.random(img.shape, dtype=np.float32) - np.float32(0.5)) * np.float32(room.noise * 12 ** 0.5)
    return np.clip(img, 0.0, 1.0)
