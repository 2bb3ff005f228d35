"""The room around the person: a checkered floor and a panelled cylindrical wall, rendered once per view.

The room does not move, so each camera renders it once, over the union of a sequence's crops, at one ray per image
pixel (:func:`room_view`); each crop takes its part with a bilinear warp (:func:`crop_room`) and darkens the floor
under the person (soft contact shadows). The checker and the panels are box-filtered analytically over each pixel's
footprint (no aliasing at one ray per pixel). World frame mm (z up), RGB in [0, 1].
"""

from __future__ import annotations

from dataclasses import dataclass

import cv2
import numpy as np

from ...geometry.camera import Camera, apply_affine, invert_affine
from .look import Room
from .rays import grid_rays


def _box_filtered_stripes(p: np.ndarray, w: np.ndarray) -> np.ndarray:
    """The square wave of period 2 (+1 on [0, 1), -1 on [1, 2)) averaged over a box of width ``w`` about ``p``,
    from the integral of the wave (Quilez's filtered checkerboard): values in [-1, 1]; ``(1 - value) / 2`` is the
    box-filtered 0 / 1 stripe."""
    w = np.maximum(w, 1e-4)
    return 2.0 * (np.abs(np.mod((p - 0.5 * w) * 0.5, 1.0) - 0.5) - np.abs(np.mod((p + 0.5 * w) * 0.5, 1.0) - 0.5)) / w


def room_colour(x: np.ndarray, y: np.ndarray, camera: Camera, room: Room) -> np.ndarray:
    """The room along rays ``x, y`` (N, M): the floor ``z = room.floor_z_mm`` (a checker of ``tile_mm`` squares)
    and a cylindrical wall about the world origin (vertical panels, a skirting board), lit by the room's light.

    Returns:
        (N, M, 5) float32: RGB, and the world (x, y) mm of the floor point hit (for contact shadows; on the wall,
        its point there, metres from any person).
    """
    Rt = camera.R.T.tolist()
    wx = x * Rt[0][0] + y * Rt[0][1] + Rt[0][2]          # world direction of each ray (R^T (x, y, 1))
    wy = x * Rt[1][0] + y * Rt[1][1] + Rt[1][2]
    wz = x * Rt[2][0] + y * Rt[2][1] + Rt[2][2]
    cx, cy, cz = (float(v) for v in camera.centre)
    a = wx * wx + wy * wy
    b = cx * wx + cy * wy
    c = cx * cx + cy * cy - room.wall_radius_mm ** 2
    with np.errstate(divide="ignore", invalid="ignore"):
        t_wall = (-b + np.sqrt(np.maximum(b * b - a * c, 0.0))) / np.maximum(a, 1e-12)
        t_floor = np.where(wz < 0, (room.floor_z_mm - cz) / wz, np.inf)
    on_floor = t_floor < t_wall
    t = np.where(on_floor, t_floor, t_wall)
    hx, hy, hz = cx + t * wx, cy + t * wy, cz + t * wz
    # box filter width: how far a hit moves between neighbouring pixels
    fw_x = np.abs(np.gradient(hx, axis=0)) + np.abs(np.gradient(hx, axis=1))
    fw_y = np.abs(np.gradient(hy, axis=0)) + np.abs(np.gradient(hy, axis=1))
    checker = 0.5 - 0.5 * (_box_filtered_stripes(hx / room.tile_mm, fw_x / room.tile_mm)
                           * _box_filtered_stripes(hy / room.tile_mm, fw_y / room.tile_mm))
    floor = room.floor[0] + checker[..., None] * (room.floor[1] - room.floor[0])
    floor = floor * (room.ambient + room.diffuse * max(room.light[2], 0.0))
    arc = room.wall_radius_mm * np.arctan2(hy, hx)
    fw_a = np.abs(np.gradient(arc, axis=0)) + np.abs(np.gradient(arc, axis=1))
    panel = 0.5 - 0.5 * _box_filtered_stripes(arc / room.panel_mm, fw_a / room.panel_mm)
    wall = room.wall[0] + panel[..., None] * (room.wall[1] - room.wall[0])
    wall_lit = room.ambient + 0.6 * room.diffuse * (0.7 + 0.3 * np.clip(1.0 - (hz - 1500.0) / 3000.0, 0, 1))
    wall = wall * wall_lit[..., None]
    wall = np.where((hz < room.floor_z_mm + 120.0)[..., None], wall * 0.45, wall)        # skirting board
    rgb = np.where(on_floor[..., None], floor, wall)
    return np.concatenate([rgb, hx[..., None], hy[..., None]], -1).astype(np.float32)


@dataclass(frozen=True)
class RoomView:
    """The room as one camera sees it, rendered once over an image region (it does not move): ``pixels``
    (h, w, 5) of :func:`room_colour` for the image pixels ``origin + (col, row)``, ``origin`` (2,) int px."""

    pixels: np.ndarray
    origin: np.ndarray


def room_view(camera: Camera, room: Room, affines: np.ndarray, size: int, step: int = 8) -> RoomView:
    """The room seen by ``camera`` over the union of the crops ``affines`` (T, 2, 3) image px -> crop px of side
    ``size``, one ray per image pixel (crops are at most about as fine as the image)."""
    inv = invert_affine(affines)
    corners = apply_affine(inv, np.array([[-0.5, -0.5], [size - 0.5, size - 0.5]]))       # (T, 2, 2) image px
    lo = np.floor(corners[:, 0].min(0)).astype(np.int64) - 2
    hi = np.ceil(corners[:, 1].max(0)).astype(np.int64) + 2
    w, h = (-(-(hi - lo) // step) * step).tolist()
    x, y = grid_rays(camera, np.array([[1.0, 0.0, lo[0]], [0.0, 1.0, lo[1]]]), w, h, 1, step)
    return RoomView(pixels=room_colour(x, y, camera, room), origin=lo)


def crop_room(view: RoomView, affine: np.ndarray, size: int, shadows: np.ndarray) -> np.ndarray:
    """The room in the crop ``affine`` (2, 3) image px -> crop px: (size, size, 3) float32, bilinear from
    ``view``; ``shadows`` (S, 3) ``[x_mm, y_mm, sigma_mm]`` darken the floor (soft contact shadows)."""
    A = np.asarray(affine, np.float64).copy()
    A[:, 2] += A[:, :2] @ view.origin                   # region px -> crop px
    px = cv2.warpAffine(view.pixels, A, (size, size), flags=cv2.INTER_LINEAR, borderMode=cv2.BORDER_REPLICATE)
    hx, hy = px[..., 3], px[..., 4]
    shade = np.ones((size, size), np.float32)
    for sx, sy, sig in np.asarray(shadows, np.float64).tolist():
        shade *= 1.0 - 0.5 * np.exp(((hx - sx) ** 2 + (hy - sy) ** 2) * np.float32(-0.5 / (sig * sig)))
    return px[..., :3] * shade[..., None]
