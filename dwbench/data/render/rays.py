"""The rays of a pixel grid placed in a camera's (distorted) image, for ray casting.

Each sub-sample of a grid pixel is a point of the camera's *distorted* image (through an affine: a crop, or a
region of the image); its ray is that point undistorted and back-projected (:func:`dwbench.geometry.camera.
pixel_rays`). The exact rays are computed on nodes every ``step`` grid px and interpolated bilinearly between them:
distortion is smooth, so at the default 8 px the ray is within ~0.01 image px of the exact one (checked in the
tests), at a small fraction of the cost of undistorting every sub-sample.
"""

from __future__ import annotations

import numpy as np

from ...geometry.camera import Camera, apply_affine, invert_affine, pixel_rays


def grid_rays(camera: Camera, to_image: np.ndarray, width: int, height: int, supersample: int = 1,
              step: int = 8) -> tuple[np.ndarray, np.ndarray]:
    """Rays of the sub-samples of a ``width`` x ``height`` pixel grid placed in the image by an affine.

    Args:
        camera: the camera of the (distorted) image.
        to_image: (2, 3) grid px -> image px.
        width, height: grid size px (multiples of ``step``).
        supersample: n: n x n sub-samples per pixel, at offsets ``(i + 0.5) / n - 0.5`` px, i < n.
        step: grid px between the nodes where the rays are exact (the grid's edges are nodes).

    Returns:
        x, y: (height * n, width * n) float32 undistorted normalised coordinates; the ray of sub-sample
        (row, col) is ``t * (x, y, 1)`` in the camera frame.
    """
    if width % step or height % step:
        raise ValueError(f"grid {width} x {height} is not a multiple of the ray grid step {step}")
    mx, my = width // step, height // step                                    # node intervals
    gu, gv = np.meshgrid(np.arange(mx + 1) * float(step) - 0.5, np.arange(my + 1) * float(step) - 0.5)
    uv = apply_affine(np.asarray(to_image, np.float64), np.stack([gu, gv], -1).reshape(-1, 2))
    grid = pixel_rays(camera, uv).reshape(my + 1, mx + 1, 2).astype(np.float32)
    # every node interval holds step * n sub-samples at the same fractions: bilinear interpolation is two
    # broadcasts (no gathers), one coordinate at a time (a trailing axis of 2 would be slow)
    k = step * supersample
    w1 = ((np.arange(k) + 0.5) / k).astype(np.float32)
    w0 = 1 - w1
    out = []
    for g in (grid[..., 0], grid[..., 1]):
        rows = (g[:-1, None] * w0[:, None] + g[1:, None] * w1[:, None]).reshape(my * k, mx + 1)
        out.append((rows[:, :-1, None] * w0 + rows[:, 1:, None] * w1).reshape(my * k, mx * k))
    return out[0], out[1]


def crop_rays(camera: Camera, affine: np.ndarray, size: int, supersample: int = 1,
              step: int = 8) -> tuple[np.ndarray, np.ndarray]:
    """:func:`grid_rays` of the square crop ``affine`` (2, 3) image px -> crop px of side ``size`` px:
    (size * n, size * n) float32 x and y each."""
    return grid_rays(camera, invert_affine(affine), size, size, supersample, step)
