"""dwbench.geometry.triangulation against OpenCV, explicit SVD, brute-force loops and scipy least squares."""

from __future__ import annotations

import cv2
import numpy as np
import pytest
import torch
from geometry_cases import random_camera, random_poses
from scipy.optimize import least_squares

from dwbench.errors import DwbenchError
from dwbench.geometry.camera import load_h36m_cameras, project
from dwbench.geometry.triangulation import reprojection_error, triangulate_cameras, triangulate_dlt


def _views(seed: int, n_views: int = 4, dist_model: str = "none"):
    rng = np.random.default_rng(seed)
    cams = [random_camera(rng, dist_model, skew=True) for _ in range(n_views)]
    return rng, cams, np.stack([c.P for c in cams])


def _pinhole_uv(cams, X) -> np.ndarray:
    """(*, V, 2) pinhole pixels of world points X (*, 3)."""
    return np.stack([project(c, X, distortion=False) for c in cams], axis=-2)


def _explicit_svd_dlt(P: np.ndarray, uv: np.ndarray, w: np.ndarray) -> np.ndarray:
    """Textbook weighted DLT for one point: stack A (2V, 4), smallest right singular vector."""
    rows = []
    for Pv, (u, v), wv in zip(P, uv, w):
        rows += [wv * (u * Pv[2] - Pv[0]), wv * (v * Pv[2] - Pv[1])]
    X = np.linalg.svd(np.array(rows))[2][-1]
    return X[:3] / X[3]


def test_two_views_match_cv2_triangulate_points():
    rng, cams, P = _views(0, 2)
    X = random_poses(rng, (100,))
    uv = _pinhole_uv(cams, X)
    ref_h = cv2.triangulatePoints(P[0], P[1], uv[:, 0].T.copy(), uv[:, 1].T.copy())
    ref = (ref_h[:3] / ref_h[3]).T
    ours = triangulate_dlt(P, uv)
    np.testing.assert_allclose(ours, ref, atol=1e-6)
    np.testing.assert_allclose(ours, X, atol=1e-6)
    # With 1 px noise both are the same least-squares problem up to the homogeneous normalisation
    # (ours rescales the columns of A), a small fraction of the noise's own effect.
    noisy = uv + rng.normal(0, 1.0, uv.shape)
    ref_h = cv2.triangulatePoints(P[0], P[1], noisy[:, 0].T.copy(), noisy[:, 1].T.copy())
    ref = (ref_h[:3] / ref_h[3]).T
    ours = triangulate_dlt(P, noisy)
    diff = np.linalg.norm(ours - ref, axis=-1)
    err = np.linalg.norm(ref - X, axis=-1)
    assert np.median(diff) < 0.01 * np.median(err) and diff.max() < 0.05 * err.mean()


def test_noise_free_multi_view_is_exact_and_solvers_agree():
    rng, cams, P = _views(1, 4)
    X = random_poses(rng, (6, 17))
    uv = _pinhole_uv(cams, X)
    for solver in ("eigh", "svd"):
        np.testing.assert_allclose(triangulate_dlt(P, uv, solver=solver), X, atol=1e-6)


def test_eigh_equals_svd_on_noisy_weighted_input():
    rng, cams, P = _views(2, 4)
    X = random_poses(rng, (3, 17))
    uv = _pinhole_uv(cams, X) + rng.normal(0, 5, (3, 17, 4, 2))
    w = rng.uniform(0.1, 1.0, (3, 17, 4))
    np.testing.assert_allclose(triangulate_dlt(P, uv, w), triangulate_dlt(P, uv, w, solver="svd"), atol=1e-7)


def test_weighted_dlt_matches_explicit_svd():
    """Independent check of the weighting: the explicit textbook SVD of the weighted A and ours solve
    one problem up to the homogeneous normalisation, so on low noise they agree far more closely than
    either agrees with the unweighted solution."""
    rng, cams, P = _views(3, 4)
    X = random_poses(rng, (30,))
    uv = _pinhole_uv(cams, X) + rng.normal(0, 0.3, (30, 4, 2))
    w = np.tile([1.0, 1.0, 0.2, 0.05], (30, 1))
    ours = triangulate_dlt(P, uv, w)
    ref = np.stack([_explicit_svd_dlt(P, uv[i], w[i]) for i in range(30)])
    unweighted = triangulate_dlt(P, uv)
    assert np.linalg.norm(ours - ref, axis=-1).max() < 0.1 * np.linalg.norm(unweighted - ref, axis=-1).max()


def test_zero_weight_view_with_wild_point_is_ignored():
    rng, cams, P = _views(4, 4)
    X = random_poses(rng, (17,))
    uv = _pinhole_uv(cams, X) + rng.normal(0, 2, (17, 4, 2))
    w = rng.uniform(0.5, 1.0, (17, 4))
    ref = triangulate_dlt(P[:3], uv[:, :3], w[:, :3])
    for wild in (1e7, np.nan, np.inf):
        uv_wild = uv.copy()
        uv_wild[:, 3] = wild
        w0 = w.copy()
        w0[:, 3] = 0.0
        np.testing.assert_allclose(triangulate_dlt(P, uv_wild, w0), ref, atol=1e-9)
    # A non-finite point is ignored even with a positive weight.
    uv_nan = uv.copy()
    uv_nan[:, 3] = np.nan
    np.testing.assert_allclose(triangulate_dlt(P, uv_nan, w), ref, atol=1e-9)
    # Scaling all weights together changes nothing.
    np.testing.assert_allclose(triangulate_dlt(P, uv, 3.0 * w), triangulate_dlt(P, uv, w), atol=1e-9)


def test_fewer_than_two_views_is_nan_and_does_not_leak():
    rng, cams, P = _views(5, 3)
    X = random_poses(rng, (4,))
    uv = _pinhole_uv(cams, X)
    w = np.ones((4, 3))
    w[0, 1:] = 0.0  # one view
    w[1] = 0.0      # none
    out = triangulate_dlt(P, uv, w)
    assert np.isnan(out[:2]).all()
    np.testing.assert_allclose(out[2:], X[2:], atol=1e-6)


def test_batched_broadcasting_equals_loop():
    rng, cams, P = _views(6, 4)
    X = random_poses(rng, (5, 7))
    uv = _pinhole_uv(cams, X) + rng.normal(0, 3, (5, 7, 4, 2))
    w = rng.uniform(0, 1, (5, 7, 4))
    batched = triangulate_dlt(P, uv, w)  # P (V, 3, 4) against (T, J, V, 2)
    per_frame_P = np.broadcast_to(P, (5, 1, 4, 3, 4))  # (T, 1, V, 3, 4), e.g. per-frame heatmap cameras
    np.testing.assert_allclose(triangulate_dlt(per_frame_P, uv, w), batched, atol=1e-9)
    for t in range(5):
        for j in range(7):
            np.testing.assert_allclose(batched[t, j], triangulate_dlt(P, uv[t, j], w[t, j]), atol=1e-9)


def test_torch_input_keeps_dtype_and_matches_numpy():
    rng, cams, P = _views(7, 4)
    X = random_poses(rng, (9, 17))
    uv = _pinhole_uv(cams, X) + rng.normal(0, 2, (9, 17, 4, 2))
    w = rng.uniform(0.2, 1, (9, 17, 4))
    ref = triangulate_dlt(P, uv, w)
    out64 = triangulate_dlt(torch.tensor(P), torch.tensor(uv), torch.tensor(w))
    assert isinstance(out64, torch.Tensor) and out64.dtype == torch.float64
    np.testing.assert_allclose(out64.numpy(), ref, atol=1e-9)
    out32 = triangulate_dlt(torch.tensor(P, dtype=torch.float32), torch.tensor(uv, dtype=torch.float32),
                            torch.tensor(w, dtype=torch.float32))
    assert out32.dtype == torch.float32
    # float32 stays at the micrometre level thanks to the Jacobi scaling (raw A^T A would not).
    np.testing.assert_allclose(out32.double().numpy(), ref, atol=0.05)


def test_torch_gradcheck():
    rng, cams, P = _views(8, 3)
    X = random_poses(rng, (2,))
    uv = torch.tensor(_pinhole_uv(cams, X) + rng.normal(0, 2, (2, 3, 2)), requires_grad=True)
    w = torch.tensor(rng.uniform(0.3, 1.0, (2, 3)), requires_grad=True)
    P_t = torch.tensor(P / 1000.0, requires_grad=True)  # smaller entries: finite differences stay accurate
    assert torch.autograd.gradcheck(lambda a, b, c: triangulate_dlt(c, a, b), (uv, w, P_t), eps=1e-6, atol=1e-5)


def test_gradients_are_finite_next_to_nan_points():
    rng, cams, P = _views(9, 3)
    uv = torch.tensor(_pinhole_uv(cams, random_poses(rng, (2,))), requires_grad=True)
    w = torch.ones(2, 3, dtype=torch.float64)
    w[0, 1:] = 0.0
    out = triangulate_dlt(torch.tensor(P), uv, w)
    assert torch.isnan(out[0]).all() and torch.isfinite(out[1]).all()
    out[1].sum().backward()
    assert torch.isfinite(uv.grad).all() and (uv.grad[0] == 0).all()


def test_h36m_round_trip_through_distortion():
    rng = np.random.default_rng(11)
    cams = load_h36m_cameras("S9")
    X = random_poses(rng, (20, 17))  # 17 joints within 1 m of (0, 0, 1 m)
    uv = np.stack([project(c, X) for c in cams])  # (V, T, J, 2) distorted px
    for refine in (False, True):
        out = triangulate_cameras(cams, uv, refine=refine)
        assert out.shape == (20, 17, 3)
        assert np.abs(out - X).max() < 1e-6
    # Ignoring the distortion costs millimetres, so the undistortion is what makes it exact.
    assert np.abs(triangulate_cameras(cams, uv, undistort=False) - X).max() > 1.0
    np.testing.assert_allclose(reprojection_error(cams, X, uv), 0.0, atol=1e-9)


def test_refine_reaches_the_reprojection_minimum():
    rng, cams, _ = _views(12, 4, "opencv")
    X = random_poses(rng, (12,))
    uv = np.stack([project(c, X) for c in cams]) + rng.normal(0, 2, (4, 12, 2))
    w = rng.uniform(0.3, 1.0, (4, 12))
    dlt = triangulate_cameras(cams, uv, w)
    refined = triangulate_cameras(cams, uv, w, refine=True, refine_steps=5)

    def cost(Y):
        return np.sum((w * reprojection_error(cams, Y, uv)) ** 2, axis=0)

    assert np.all(cost(refined) <= cost(dlt) + 1e-12)
    for i in range(12):
        def residual(Y, i=i):
            return np.concatenate([w[v, i] * (project(c, Y) - uv[v, i]) for v, c in enumerate(cams)])
        ref = least_squares(residual, dlt[i], xtol=1e-14, ftol=1e-14, gtol=1e-14).x
        np.testing.assert_allclose(refined[i], ref, atol=1e-4)


def test_reprojection_error_matches_loop():
    rng, cams, _ = _views(13, 3, "opencv")
    X = random_poses(rng, (4, 5))
    uv = rng.uniform(0, 1000, (3, 4, 5, 2))
    err = reprojection_error(cams, X, uv)
    assert err.shape == (3, 4, 5)
    for v, c in enumerate(cams):
        for t in range(4):
            for j in range(5):
                assert err[v, t, j] == pytest.approx(np.hypot(*(project(c, X[t, j]) - uv[v, t, j])), rel=1e-12)


def test_bad_input_raises():
    rng, cams, P = _views(14, 2)
    with pytest.raises(DwbenchError, match=r"\(\*, V, 3, 4\)"):
        triangulate_dlt(P[:, :2], np.zeros((2, 2)))
    with pytest.raises(DwbenchError, match="broadcast"):
        triangulate_dlt(P, np.zeros((3, 2)))
    with pytest.raises(DwbenchError, match="solver"):
        triangulate_dlt(P, np.zeros((2, 2)), solver="qr")
    with pytest.raises(DwbenchError, match="V=2"):
        triangulate_cameras(cams, np.zeros((3, 5, 2)))
    with pytest.raises(DwbenchError, match="weights"):
        triangulate_cameras(cams, np.zeros((2, 5, 2)), np.ones((2, 4)))
