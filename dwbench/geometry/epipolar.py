"""Epipolar geometry between two views: fundamental matrix, epipolar lines, epipoles, Sampson distance.

Pure batched numpy functions (kornia-style). Convention everywhere: ``x_b^T F x_a = 0`` for the pinhole
pixels ``x_a`` (view a) and ``x_b`` (view b) of the same world point, pixels with centres at integers.
``F`` relates *pinhole* pixels: undistort points with :func:`dwbench.geometry.camera.undistort_points`
first when the cameras have lens distortion. Heatmap-space ``F`` comes from cameras seen through the crop
affines: ``fundamental_from_cameras(cam_a.with_affine(A_a), cam_b.with_affine(A_b))``.

Every ``F`` returned here has unit Frobenius norm (its scale is arbitrary; the distances below do not
depend on it).
"""

from __future__ import annotations

import numpy as np

from ..errors import DwbenchError
from .camera import Camera


def _check_matrix(M: np.ndarray, rows: int, cols: int, what: str) -> np.ndarray:
    M = np.asarray(M, dtype=np.float64)
    if M.ndim < 2 or M.shape[-2:] != (rows, cols):
        raise DwbenchError(f"{what} must have shape (*, {rows}, {cols}), got {M.shape}")
    return M


def _check_points(x: np.ndarray, what: str) -> np.ndarray:
    x = np.asarray(x, dtype=np.float64)
    if x.ndim < 2 or x.shape[-1] != 2:
        raise DwbenchError(f"{what} must have shape (*, N, 2) pixels, got {x.shape}")
    return x


def _homogeneous(x: np.ndarray) -> np.ndarray:
    return np.concatenate([x, np.ones(x.shape[:-1] + (1,))], axis=-1)


def _unit_frobenius(F: np.ndarray) -> np.ndarray:
    return F / np.linalg.norm(F, axis=(-2, -1), keepdims=True)


def fundamental_from_projections(P_a: np.ndarray, P_b: np.ndarray) -> np.ndarray:
    """Fundamental matrix of two projection matrices.

    Args:
        P_a: (*, 3, 4) projection of view a (world -> pixels of a).
        P_b: (*, 3, 4) projection of view b; broadcasts against ``P_a``.

    Returns:
        (*, 3, 3) ``F`` with ``x_b^T F x_a = 0``, unit Frobenius norm.
    """
    P_a = _check_matrix(P_a, 3, 4, "P_a")
    P_b = _check_matrix(P_b, 3, 4, "P_b")
    P_a, P_b = np.broadcast_arrays(P_a, P_b)
    # H&Z eq. 17.3: F_ji = (-1)^(i+j) det[P_a without row i; P_b without row j]. Unlike the
    # [e_b]_x P_b P_a^+ form (eq. 9.1) it needs no pseudo-inverse and no camera centre, so it stays
    # exact for any pair of finite cameras and batches as a single det call.
    keep = [[1, 2], [0, 2], [0, 1]]
    blocks = np.stack([np.stack([np.concatenate([P_a[..., keep[i], :], P_b[..., keep[j], :]], axis=-2)
                                 for i in range(3)], axis=-3) for j in range(3)], axis=-4)
    sign = np.array([[1.0, -1.0, 1.0], [-1.0, 1.0, -1.0], [1.0, -1.0, 1.0]])
    return _unit_frobenius(sign * np.linalg.det(blocks))


def fundamental_from_cameras(cam_a: Camera, cam_b: Camera) -> np.ndarray:
    """(3, 3) fundamental matrix between the pinhole pixels of two cameras (``x_b^T F x_a = 0``).

    For heatmap pixels pass ``cam.with_affine(A)`` cameras (``A`` image px -> heatmap px).
    """
    return fundamental_from_projections(cam_a.P, cam_b.P)


def epipolar_lines(F: np.ndarray, x: np.ndarray, which: int = 1) -> np.ndarray:
    """Epipolar lines in the other view, like ``cv2.computeCorrespondEpilines``.

    Args:
        F: (*, 3, 3) fundamental matrix with ``x_b^T F x_a = 0``.
        x: (*, N, 2) pixels; in view a when ``which == 1`` (lines in view b, ``l = F x``), in view b
            when ``which == 2`` (lines in view a, ``l = F^T x``).

    Returns:
        (*, N, 3) lines ``(a, b, c)`` with ``a u + b v + c = 0`` and ``a^2 + b^2 = 1``, so ``a u + b v + c``
        is the signed distance in px of a point ``(u, v)`` to the line.
    """
    F = _check_matrix(F, 3, 3, "F")
    x = _check_points(x, "x")
    if which not in (1, 2):
        raise DwbenchError(f"which must be 1 (points in the first view) or 2 (in the second), got {which!r}")
    if which == 2:
        F = np.swapaxes(F, -1, -2)
    lines = np.einsum("...ij,...nj->...ni", F, _homogeneous(x))
    norm = np.linalg.norm(lines[..., :2], axis=-1, keepdims=True)
    # A line through the epipole's own point is undefined (0, 0, 0); leave it as zeros like OpenCV does.
    return lines / np.where(norm > 0, norm, 1.0)


def epipoles(F: np.ndarray) -> tuple[np.ndarray, np.ndarray]:
    """Epipoles of ``F`` (*, 3, 3): ``(e_a, e_b)``, each (*, 3) homogeneous pixels of view a / view b.

    ``e_a`` is the right null vector (``F e_a = 0``, the image of camera b's centre in view a), ``e_b``
    the left null vector (``F^T e_b = 0``). Unit norm, sign chosen so the last coordinate is >= 0; a last
    coordinate of 0 means the epipole is at infinity (parallel image planes).
    """
    F = _check_matrix(F, 3, 3, "F")
    U, _, Vt = np.linalg.svd(F)
    e_a, e_b = Vt[..., 2, :], U[..., :, 2]

    def _sign(e):
        return e * np.where(e[..., 2:] < 0, -1.0, 1.0)

    return _sign(e_a), _sign(e_b)


def _epipolar_terms(F: np.ndarray, x_a: np.ndarray, x_b: np.ndarray):
    F = _check_matrix(F, 3, 3, "F")
    x_a = _check_points(x_a, "x_a")
    x_b = _check_points(x_b, "x_b")
    xa, xb = _homogeneous(x_a), _homogeneous(x_b)
    Fxa = np.einsum("...ij,...nj->...ni", F, xa)
    # x_b^T F rows, i.e. F^T x_b, without materialising the transpose.
    Ftxb = np.einsum("...ji,...nj->...ni", F, xb)
    residual = np.sum(xb * Fxa, axis=-1)
    return residual, Fxa, Ftxb


def sampson_distance(F: np.ndarray, x_a: np.ndarray, x_b: np.ndarray, squared: bool = True,
                     eps: float = 1e-12) -> np.ndarray:
    """Sampson (first-order geometric) distance of correspondences to ``F``.

    Args:
        F: (*, 3, 3) fundamental matrix with ``x_b^T F x_a = 0``.
        x_a: (*, N, 2) pixels in view a.
        x_b: (*, N, 2) pixels in view b.
        squared: ``True`` gives the textbook form (H&Z eq. 11.9), in px^2, the value of
            ``cv2.sampsonDistance``::

                (x_b^T F x_a)^2 / ((F x_a)_1^2 + (F x_a)_2^2 + (F^T x_b)_1^2 + (F^T x_b)_2^2)

            ``False`` gives the DenseWarper paper's printed form (appendix; ``paper.md`` step 3), whose
            numerator is *not* squared: ``x_b^T F x_a / (same denominator)``, in 1/px. It is signed and
            scales as ``1 / s`` when ``F`` is scaled by ``s``, so it is only comparable between
            correspondences of one ``F`` (the ``F`` of this module have unit Frobenius norm).
        eps: floor of the denominator (a point at the epipole).

    Returns:
        (*, N) distances.
    """
    residual, Fxa, Ftxb = _epipolar_terms(F, x_a, x_b)
    denom = Fxa[..., 0] ** 2 + Fxa[..., 1] ** 2 + Ftxb[..., 0] ** 2 + Ftxb[..., 1] ** 2
    numerator = residual ** 2 if squared else residual
    return numerator / np.maximum(denom, eps)


def symmetric_epipolar_distance(F: np.ndarray, x_a: np.ndarray, x_b: np.ndarray, squared: bool = True,
                                eps: float = 1e-12) -> np.ndarray:
    """Symmetric epipolar distance: point-to-line distances of ``x_b`` to ``F x_a`` and of ``x_a`` to
    ``F^T x_b``, summed in squares (px^2; H&Z eq. 11.10) or, with ``squared=False``, the root of that sum
    (px). Shapes as :func:`sampson_distance`: ``F`` (*, 3, 3), ``x_a``, ``x_b`` (*, N, 2) -> (*, N).
    """
    residual, Fxa, Ftxb = _epipolar_terms(F, x_a, x_b)
    d2 = residual ** 2 * (1.0 / np.maximum(Fxa[..., 0] ** 2 + Fxa[..., 1] ** 2, eps)
                          + 1.0 / np.maximum(Ftxb[..., 0] ** 2 + Ftxb[..., 1] ** 2, eps))
    return d2 if squared else np.sqrt(d2)
