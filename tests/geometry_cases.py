"""Random cameras and poses shared by the geometry tests (seeded; not a test module)."""

from __future__ import annotations

import numpy as np

from dwbench.geometry.camera import Camera


def look_at_rotation(centre: np.ndarray, target: np.ndarray) -> np.ndarray:
    """World -> camera rotation (3, 3) of a camera at ``centre`` looking at ``target`` (world mm, z up),
    camera x right, y down, z forward."""
    forward = target - centre
    forward = forward / np.linalg.norm(forward)
    right = np.cross(forward, [0.0, 0.0, 1.0])
    right = right / np.linalg.norm(right)
    down = np.cross(forward, right)
    return np.stack([right, down, forward])


def random_camera(rng: np.random.Generator, dist_model: str = "none", name: str = "", skew: bool = False) -> Camera:
    """A camera 3-6 m from the origin, 0.5-2.5 m high, looking near (0, 0, 1000) mm, 1000x1000 px.

    ``skew=False`` keeps ``K[0, 1] = 0``: OpenCV's projectPoints ignores the skew term."""
    azimuth = rng.uniform(0, 2 * np.pi)
    radius = rng.uniform(3000, 6000)
    centre = np.array([radius * np.cos(azimuth), radius * np.sin(azimuth), rng.uniform(500, 2500)])
    target = np.array([0.0, 0.0, 1000.0]) + rng.uniform(-300, 300, 3)
    f = rng.uniform(800, 1500)
    K = [[f, rng.uniform(-1, 1) if skew else 0.0, 500 + rng.uniform(-20, 20)], [0, f * rng.uniform(0.98, 1.02),
                                                             500 + rng.uniform(-20, 20)], [0, 0, 1]]
    if dist_model == "opencv":
        dist = [rng.uniform(-0.3, 0.1), rng.uniform(-0.1, 0.2), rng.uniform(-2e-3, 2e-3),
                rng.uniform(-2e-3, 2e-3), rng.uniform(-0.02, 0.02)]
    elif dist_model == "h36m":
        dist = [rng.uniform(-0.25, -0.15), rng.uniform(0.1, 0.25), rng.uniform(-0.01, 0.01),
                rng.uniform(-3e-3, 3e-3), rng.uniform(-3e-3, 3e-3)]
    else:
        dist = np.zeros(5)
    return Camera.from_centre(K=K, R=look_at_rotation(centre, target), centre=centre, dist=dist,
                              dist_model=dist_model, image_size=(1000, 1000), name=name)


def random_poses(rng: np.random.Generator, shape: tuple[int, ...] = (8, 17)) -> np.ndarray:
    """(*shape, 3) world points, mm, within 1 m of (0, 0, 1000) mm."""
    direction = rng.normal(size=shape + (3,))
    direction /= np.linalg.norm(direction, axis=-1, keepdims=True)
    return np.array([0.0, 0.0, 1000.0]) + direction * rng.uniform(0, 1000, shape + (1,))
