"""What a rendered person and room look like, drawn deterministically from a seed.

A subject's look (skin, hair, clothing colours, limb and torso thickness, sleeves, hair volume) depends on the seed
and the subject only, so S9 looks the same in every sequence; a sequence's room (wall, floor, light, blur, noise)
depends on the seed and the sequence. Streams are ``np.random.default_rng([seed, crc32(key), stream])``: stable
across Python processes (no ``hash()``), independent of the frames prepared.
"""

from __future__ import annotations

import zlib
from dataclasses import dataclass

import numpy as np

# Material indices: the order of :attr:`Look.albedo`'s rows.
SKIN, HAIR, SHIRT, TROUSERS, SHOES, EYE_WHITE, PUPIL, SHIRT_FRONT = range(8)
N_MATERIALS = 8

_SKIN_TONES = np.array([[0.95, 0.78, 0.66], [0.87, 0.67, 0.53], [0.76, 0.56, 0.42], [0.58, 0.41, 0.30],
                        [0.42, 0.29, 0.21]])
_HAIR_TONES = np.array([[0.08, 0.06, 0.05], [0.22, 0.14, 0.08], [0.45, 0.30, 0.16], [0.70, 0.58, 0.36],
                        [0.35, 0.33, 0.32]])


def stream(seed: int, key: str, n: int) -> np.random.Generator:
    """The random stream ``n`` of ``key`` (a subject, a sequence name) under ``seed``."""
    return np.random.default_rng([int(seed) & 0xFFFFFFFF, zlib.crc32(key.encode()), int(n)])


@dataclass(frozen=True)
class Look:
    """A subject's appearance.

    Attributes:
        albedo: (N_MATERIALS, 3) linear RGB in [0, 1], rows by material index.
        limb_scale: multiplies every limb radius.
        torso_scale: multiplies the torso's width and depth.
        long_sleeves: forearms in the shirt's colour (else skin).
        shorts: shins in skin colour (else the trousers').
        hair_volume: hair ellipsoid size relative to the head (1 = close-cropped).
        shininess: specular exponent of skin and shoes.

    The shirt's front (material ``SHIRT_FRONT``) is light under a dark shirt and dark under a light one.
    """

    albedo: np.ndarray
    limb_scale: float
    torso_scale: float
    long_sleeves: bool
    shorts: bool
    hair_volume: float
    shininess: float


@dataclass(frozen=True)
class Room:
    """A sequence's room and camera effects.

    Attributes:
        wall: (2, 3) RGB of the wall's two panel shades; wall_radius_mm: the cylindrical wall's radius about the
            world origin; panel_mm: panel width.
        floor: (2, 3) RGB of the floor's checker squares; tile_mm: square side; floor_z_mm: floor height (world z).
        light: (3,) unit direction towards the key light, world frame; ambient, diffuse: light amounts.
        blur_px: Gaussian blur sigma of the 256-px crop (optics); noise: sensor noise sigma (on [0, 1] values).
    """

    wall: np.ndarray
    wall_radius_mm: float
    panel_mm: float
    floor: np.ndarray
    tile_mm: float
    floor_z_mm: float
    light: np.ndarray
    ambient: float
    diffuse: float
    blur_px: float
    noise: float


def subject_look(seed: int, subject: str) -> Look:
    """The look of ``subject`` under ``seed``."""
    rng = stream(seed, subject, 0)
    skin = _SKIN_TONES[rng.integers(len(_SKIN_TONES))] * rng.uniform(0.95, 1.05, 3)
    # hair visibly unlike the skin: the back of the head must not read as a face
    far = np.flatnonzero(np.abs(_luma(_HAIR_TONES) - _luma(skin)) >= 0.3)
    hair = _HAIR_TONES[far[rng.integers(len(far))] if len(far) else 0] * rng.uniform(0.9, 1.1, 3)
    shirt = _clothing(rng)
    trousers = _clothing(rng) * rng.uniform(0.5, 0.9)          # trousers darker than shirts, mostly
    shoes = np.full(3, rng.uniform(0.05, 0.35)) * rng.uniform(0.85, 1.15, 3)
    limb, torso = float(rng.uniform(0.9, 1.15)), float(rng.uniform(0.92, 1.12))
    sleeves, shorts = bool(rng.random() < 0.6), bool(rng.random() < 0.2)
    hair_volume, shininess = float(rng.uniform(1.0, 1.12)), float(rng.uniform(8, 24))
    # the shirt's front (an open jacket's shirt, a print): unlike the shirt, so the front of the torso shows
    front = (np.full(3, rng.uniform(0.75, 0.95)) if _luma(shirt) < 0.5 else np.full(3, rng.uniform(0.08, 0.25))) \
        * rng.uniform(0.9, 1.1, 3)
    albedo = np.clip(np.stack([skin, hair, shirt, trousers, shoes, [0.92, 0.92, 0.9], [0.05, 0.04, 0.04], front]),
                     0, 1)
    return Look(albedo=albedo, limb_scale=limb, torso_scale=torso, long_sleeves=sleeves, shorts=shorts,
                hair_volume=hair_volume, shininess=shininess)


def _luma(rgb: np.ndarray) -> np.ndarray:
    return np.asarray(rgb) @ np.array([0.299, 0.587, 0.114])


def _clothing(rng: np.random.Generator) -> np.ndarray:
    """A clothing colour: a random hue at a random saturation and value (HSV -> RGB)."""
    h, s, v = rng.random(), rng.uniform(0.1, 0.8), rng.uniform(0.25, 0.95)
    k = (np.array([5.0, 3.0, 1.0]) + h * 6.0) % 6.0
    return v - v * s * np.clip(np.minimum(k, 4.0 - k), 0.0, 1.0)


def sequence_room(seed: int, name: str) -> Room:
    """The room of sequence ``name`` (``S9/Walking_1``) under ``seed``."""
    rng = stream(seed, name, 1)
    wall = _clothing(rng) * 0.6 + 0.3
    floor = np.full(3, rng.uniform(0.25, 0.6)) * rng.uniform(0.85, 1.15, 3)
    az, el = rng.uniform(0, 2 * np.pi), rng.uniform(np.radians(35), np.radians(75))
    light = np.array([np.cos(el) * np.cos(az), np.cos(el) * np.sin(az), np.sin(el)])
    return Room(wall=np.clip(np.stack([wall, wall * rng.uniform(0.75, 0.92)]), 0, 1),
                wall_radius_mm=float(rng.uniform(7000, 9000)), panel_mm=float(rng.uniform(500, 1500)),
                floor=np.clip(np.stack([floor, floor * rng.uniform(0.55, 0.85)]), 0, 1),
                tile_mm=float(rng.uniform(400, 900)), floor_z_mm=-60.0, light=light,
                ambient=float(rng.uniform(0.45, 0.6)), diffuse=float(rng.uniform(0.5, 0.7)),
                blur_px=float(rng.uniform(0.4, 0.8)), noise=float(rng.uniform(0.005, 0.02)))
