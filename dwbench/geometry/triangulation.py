"""Triangulation of 2D joints seen by several views into 3D world points.

* :func:`triangulate_dlt` - weighted linear (DLT) triangulation from projection matrices; works on numpy
  arrays and on (differentiable, batched) torch tensors, the algebraic triangulation of learnable
  triangulation (Iskakov et al. 2019) that DenseWarper's last stage uses.
* :func:`triangulate_cameras` - the same from :class:`~dwbench.geometry.camera.Camera` objects and pixels of
  the original, distorted images, with an optional Gauss-Newton refinement of the reprojection error.
* :func:`reprojection_error` - per-view distances in px.
"""

from __future__ import annotations

from collections.abc import Sequence
from typing import Any, cast

import numpy as np
import torch

from ..errors import DwbenchError
from .camera import Camera, project, undistort_points


def _dlt_normal_matrix(P: torch.Tensor, uv: torch.Tensor, weights: torch.Tensor) -> torch.Tensor:
    """``A^T A`` (*, 4, 4) of the weighted DLT system without forming ``A`` (*, 2V, 4)."""
    # H&Z sec. 12.2: each view gives rows u P^3 - P^1 and v P^3 - P^2 (P^k the k-th row), scaled by w.
    r_u = uv[..., 0:1] * P[..., 2, :] - P[..., 0, :]
    r_v = uv[..., 1:2] * P[..., 2, :] - P[..., 1, :]
    w2 = (weights * weights)[..., None]
    return torch.einsum("...vi,...vj->...ij", w2 * r_u, r_u) + torch.einsum("...vi,...vj->...ij", w2 * r_v, r_v)


def _smallest_eigenvector(M: torch.Tensor, solver: str) -> torch.Tensor:
    """Unit vector minimising ``x^T M x`` for symmetric PSD ``M`` (*, 4, 4) -> (*, 4)."""
    # Jacobi scaling D M D with D = diag(M)^-1/2 is a change of homogeneous coordinates (X = D y): the
    # exact solution is unchanged, but the pixel-times-mm column of A no longer dwarfs the others, which
    # otherwise costs ~7 digits in A^T A (cond(A)^2) and leaves mm-level errors in float32.
    d = torch.rsqrt(torch.diagonal(M, dim1=-2, dim2=-1).clamp_min(torch.finfo(M.dtype).tiny))
    Ms = M * d[..., :, None] * d[..., None, :]
    if solver == "eigh":
        _, vecs = torch.linalg.eigh(Ms)
        y = vecs[..., :, 0]
    else:
        # The SVD of the symmetric PSD matrix gives the same subspace; kept as the reference solver.
        _, _, Vh = torch.linalg.svd(Ms)
        y = Vh[..., 3, :]
    return d * y


def triangulate_dlt(P: np.ndarray | torch.Tensor, uv: np.ndarray | torch.Tensor,
                    weights: np.ndarray | torch.Tensor | None = None, solver: str = "eigh"):
    """Weighted linear (DLT) triangulation, batched over any leading dims.

    Minimises ``|A X|`` over homogeneous ``X`` with rows ``w_v (u_v P_v^3 - P_v^1)`` and
    ``w_v (v_v P_v^3 - P_v^2)`` (H&Z sec. 12.2), via the smallest eigenvector of ``A^T A`` (one batched
    ``eigh``), then dehomogenises. ``A^T A`` is Jacobi-scaled first (a change of homogeneous coordinates):
    noise-free input is recovered to ~1e-11 mm in float64 and ~3e-3 mm in float32 (unscaled: 1e-5 mm and
    metres), while noisy input lands a small fraction of the noise's own effect away from the unscaled
    SVD of ``cv2.triangulatePoints`` (both minimise the algebraic error, under different norms of ``X``).

    Args:
        P: (*, V, 3, 4) projection matrices (world -> pinhole px), e.g. ``camera.P``; broadcasts against
            ``uv`` (a single (V, 3, 4) serves a (T, J, V, 2) batch; per-frame heatmap-space matrices are
            (T, 1, V, 3, 4)).
        uv: (*, V, 2) pinhole (undistorted) pixels in each view.
        weights: (*, V) non-negative per-view weights (confidences), or ``None`` for all ones. Views with
            weight 0 or a non-finite ``uv`` are ignored.
        solver: ``"eigh"`` (fast) or ``"svd"`` (reference; same solution).

    Returns:
        (*, 3) world points in the units of ``P`` (mm for dwbench cameras). NaN where fewer than 2 views
        are used. numpy in -> float64 numpy out; torch in -> torch out of ``uv``'s dtype (differentiable
        with respect to ``P``, ``uv`` and ``weights``).
    """
    if solver not in ("eigh", "svd"):
        raise DwbenchError(f"solver must be 'eigh' or 'svd', got {solver!r}")
    is_torch = isinstance(uv, torch.Tensor) or isinstance(P, torch.Tensor)
    if is_torch:
        # P is the tensor when uv is not (is_torch)
        dtype = uv.dtype if isinstance(uv, torch.Tensor) else cast(torch.Tensor, P).dtype
        if not dtype.is_floating_point:
            dtype = torch.get_default_dtype()
        device = next(a.device for a in (uv, P) if isinstance(a, torch.Tensor))
        to: dict[str, Any] = dict(dtype=dtype, device=device)
        P_t, uv_t = torch.as_tensor(P, **to), torch.as_tensor(uv, **to)
        w_t = None if weights is None else torch.as_tensor(weights, **to)
    else:
        # np.array copies: broadcast views are read-only, which torch.as_tensor warns about.
        P_t = torch.from_numpy(np.array(P, dtype=np.float64))
        uv_t = torch.from_numpy(np.array(uv, dtype=np.float64))
        w_t = None if weights is None else torch.from_numpy(np.array(weights, dtype=np.float64))
    if P_t.ndim < 3 or P_t.shape[-2:] != (3, 4):
        raise DwbenchError(f"P must have shape (*, V, 3, 4), got {tuple(P_t.shape)}")
    if uv_t.ndim < 2 or uv_t.shape[-1] != 2:
        raise DwbenchError(f"uv must have shape (*, V, 2), got {tuple(uv_t.shape)}")
    if w_t is None:
        w_t = torch.ones(uv_t.shape[:-1], dtype=uv_t.dtype, device=uv_t.device)
    try:
        torch.broadcast_shapes(P_t.shape[:-2], uv_t.shape[:-1], w_t.shape)
    except RuntimeError:
        raise DwbenchError(f"P {tuple(P_t.shape)}, uv {tuple(uv_t.shape)} and weights {tuple(w_t.shape)} "
                           "do not broadcast to (*, V, ...)") from None

    used = (w_t > 0) & torch.isfinite(uv_t).all(dim=-1)
    # Zero the ignored views' inputs (not only their weights): 0 * inf would poison A^T A with NaN.
    uv_t = torch.where(used[..., None], uv_t, torch.zeros((), dtype=uv_t.dtype))
    w_t = torch.where(used, w_t, torch.zeros((), dtype=w_t.dtype))
    M = _dlt_normal_matrix(P_t, uv_t, w_t)
    n_used = torch.broadcast_to(used, torch.broadcast_shapes(used.shape, M.shape[:-2] + used.shape[-1:])).sum(-1)
    # Keep the solver well-posed where the answer is NaN anyway (its gradient must not be NaN elsewhere).
    # Distinct eigenvalues, so that eigh's backward (1 / (l_i - l_j)) stays finite there too.
    dummy = torch.diag(torch.tensor([4.0, 3.0, 2.0, 1.0], dtype=M.dtype, device=M.device))
    M = torch.where((n_used >= 2)[..., None, None], M, dummy)
    X = _smallest_eigenvector(M, solver)
    X = X[..., :3] / X[..., 3:]
    X = torch.where((n_used >= 2)[..., None], X, torch.full((), float("nan"), dtype=X.dtype))
    return X if is_torch else X.numpy()


def _check_views(cameras: Sequence[Camera], uv: np.ndarray, what: str = "uv") -> np.ndarray:
    uv = np.asarray(uv, dtype=np.float64)
    if uv.ndim < 2 or uv.shape[-1] != 2 or uv.shape[0] != len(cameras):
        raise DwbenchError(f"{what} must have shape (V={len(cameras)}, *, 2) pixels, got {uv.shape}")
    return uv


def reprojection_error(cameras: Sequence[Camera], X: np.ndarray, uv: np.ndarray) -> np.ndarray:
    """Distances (V, *) in px between the distorted projections of world points ``X`` (*, 3) mm and
    the observed pixels ``uv`` (V, *, 2) of the original images."""
    uv = _check_views(cameras, uv)
    X = np.asarray(X, dtype=np.float64)
    proj = np.stack([project(cam, X) for cam in cameras])
    return np.linalg.norm(proj - uv, axis=-1)


def _refine_gauss_newton(cameras: Sequence[Camera], X: np.ndarray, uv: np.ndarray, w: np.ndarray,
                         steps: int) -> np.ndarray:
    """A few Gauss-Newton steps on ``sum_v w_v^2 |project_v(X) - uv_v|^2`` through the distorted
    projection. ``X`` (*, 3) mm, ``uv`` (V, *, 2) px, ``w`` (V, *) with 0 for ignored views."""
    h = 1e-3  # mm: central differences are exact to ~1e-12 px/mm at Human3.6M distances.
    offsets = np.eye(3) * h

    def residuals(Y):
        r = np.stack([project(cam, Y) for cam in cameras]) - uv
        return np.where(w[..., None] > 0, r * w[..., None], 0.0)

    def cost(r):
        return np.sum(r * r, axis=(0, -1))

    r = residuals(X)
    c = cost(r)
    for _ in range(steps):
        J = np.stack([(residuals(X + o) - residuals(X - o)) / (2 * h) for o in offsets], axis=-1)
        # J: (V, *, 2, 3); normal equations summed over views and the two pixel axes.
        JtJ = np.einsum("v...ki,v...kj->...ij", J, J)
        Jtr = np.einsum("v...ki,v...k->...i", J, r)
        # A tiny Levenberg term keeps degenerate points (one usable ray) solvable; they stay NaN anyway.
        JtJ = JtJ + 1e-12 * np.trace(JtJ, axis1=-2, axis2=-1)[..., None, None] * np.eye(3)
        good = np.all(np.isfinite(JtJ), axis=(-2, -1)) & np.all(np.isfinite(Jtr), axis=-1)
        JtJ = np.where(good[..., None, None], JtJ, np.eye(3))
        step = np.linalg.solve(JtJ, np.where(good[..., None], -Jtr, 0.0)[..., None])[..., 0]
        X_new = X + step
        r_new = residuals(X_new)
        c_new = cost(r_new)
        # Accept per point only where the cost did not grow, so refinement never makes the DLT worse.
        better = np.isfinite(c_new) & (c_new <= c)
        X = np.where(better[..., None], X_new, X)
        r = np.where(better[None, ..., None], r_new, r)
        c = np.where(better, c_new, c)
    return X


def triangulate_cameras(cameras: Sequence[Camera], uv: np.ndarray, weights: np.ndarray | None = None,
                        undistort: bool = True, refine: bool = False, refine_steps: int = 5) -> np.ndarray:
    """Triangulate pixels of the original (distorted) images of calibrated views.

    Args:
        cameras: V cameras.
        uv: (V, *, 2) pixels of each view's original image (e.g. a store's ``keypoints``).
        weights: (V, *) per-view weights (confidences) or ``None``; weight 0 or non-finite ``uv`` ignores
            the view.
        undistort: remove each camera's lens distortion before the DLT (``False`` treats ``uv`` as
            pinhole pixels).
        refine: run ``refine_steps`` Gauss-Newton steps on the weighted reprojection error through the full
            distorted projection (the DLT minimises an algebraic error; this the geometric one, in px).

    Returns:
        (*, 3) world points, mm; NaN where fewer than 2 views are used.
    """
    uv = _check_views(cameras, uv)
    if weights is None:
        w = np.ones(uv.shape[:-1])
    else:
        w = np.asarray(weights, dtype=np.float64)
        if w.shape != uv.shape[:-1]:
            raise DwbenchError(f"weights must have shape {uv.shape[:-1]} (V, *), got {w.shape}")
    w = np.where(np.isfinite(uv).all(axis=-1), w, 0.0)
    pinhole = np.stack([undistort_points(cam, uv[i]) if undistort else uv[i] for i, cam in enumerate(cameras)])
    P = np.stack([cam.P for cam in cameras])
    # The DLT wants views next to last: (V, *, 2) -> (*, V, 2) and (V, *) -> (*, V).
    X = triangulate_dlt(P, np.moveaxis(pinhole, 0, -2), np.moveaxis(w, 0, -1))
    if refine and refine_steps > 0:
        ok = np.isfinite(X).all(axis=-1)
        X_ref = _refine_gauss_newton(cameras, np.where(ok[..., None], X, 0.0), uv, w, refine_steps)
        X = np.where(ok[..., None], X_ref, X)
    return X
