"""dwbench.geometry.epipolar against OpenCV, H&Z's other F formula and brute-force point-line distances."""

from __future__ import annotations

import cv2
import numpy as np
import pytest
from geometry_cases import random_camera, random_poses

from dwbench.errors import DwbenchError
from dwbench.geometry.camera import apply_affine, crop_affine, load_h36m_cameras, project
from dwbench.geometry.epipolar import (epipolar_lines, epipoles, fundamental_from_cameras,
                                       fundamental_from_projections, sampson_distance,
                                       symmetric_epipolar_distance)


def _camera_pair(seed: int):
    rng = np.random.default_rng(seed)
    return rng, random_camera(rng, skew=True), random_camera(rng, skew=True)


def _point_line_distance(lines: np.ndarray, x: np.ndarray) -> np.ndarray:
    """|a u + b v + c| / sqrt(a^2 + b^2), the schoolbook formula, for lines (N, 3) and points (N, 2)."""
    return np.abs(lines[:, 0] * x[:, 0] + lines[:, 1] * x[:, 1] + lines[:, 2]) / np.hypot(lines[:, 0], lines[:, 1])


def _hz_9_1(P_a: np.ndarray, P_b: np.ndarray) -> np.ndarray:
    """F = [e_b]_x P_b P_a^+ with e_b = P_b C_a (H&Z eq. 9.1), unit norm."""
    _, _, Vt = np.linalg.svd(P_a)
    C_a = Vt[-1]
    e = P_b @ C_a
    ex = np.array([[0, -e[2], e[1]], [e[2], 0, -e[0]], [-e[1], e[0], 0]])
    F = ex @ P_b @ np.linalg.pinv(P_a)
    return F / np.linalg.norm(F)


def _same_up_to_sign(F: np.ndarray, G: np.ndarray, atol: float):
    sign = np.sign(np.sum(F * G))
    np.testing.assert_allclose(F, sign * G, atol=atol)


def test_fundamental_matches_hz_9_1_batched():
    rng = np.random.default_rng(0)
    cams = [random_camera(rng, skew=True) for _ in range(6)]
    P_a = np.stack([c.P for c in cams[:3]])
    P_b = np.stack([c.P for c in cams[3:]])
    F = fundamental_from_projections(P_a, P_b)
    assert F.shape == (3, 3, 3)
    for i in range(3):
        _same_up_to_sign(F[i], _hz_9_1(P_a[i], P_b[i]), atol=1e-9)
        assert abs(np.linalg.norm(F[i]) - 1) < 1e-12
        assert np.linalg.matrix_rank(F[i], tol=1e-9) == 2
    # Broadcasting: one P_a against a batch of P_b.
    np.testing.assert_allclose(fundamental_from_projections(P_a[0], P_b), fundamental_from_projections(
        np.broadcast_to(P_a[0], P_b.shape), P_b))


def test_correspondences_satisfy_epipolar_constraint():
    for seed in range(4):
        rng, cam_a, cam_b = _camera_pair(seed)
        X = random_poses(rng, (50,))
        x_a, x_b = project(cam_a, X), project(cam_b, X)
        F = fundamental_from_cameras(cam_a, cam_b)
        lines_b = epipolar_lines(F, x_a[None])[0]
        assert _point_line_distance(lines_b, x_b).max() < 1e-8
        # Swapping the views transposes F.
        _same_up_to_sign(fundamental_from_cameras(cam_b, cam_a), F.T, atol=1e-12)


def test_heatmap_space_fundamental_from_crop_affines():
    """Distorted H36M views: F of the pinhole part, moved into 64 px heatmaps with crop affines."""
    rng = np.random.default_rng(10)
    cams = load_h36m_cameras("S9")
    X = random_poses(rng, (17,))
    heat = []
    for cam in cams:
        uv = project(cam, X, distortion=False)
        A = crop_affine(uv.mean(0), np.ptp(uv, axis=0).max() * 1.25, 64)
        heat.append((cam.with_affine(A, image_size=(64, 64)), apply_affine(A, uv)))
    for i in range(4):
        for j in range(4):
            if i != j:
                (cam_a, x_a), (cam_b, x_b) = heat[i], heat[j]
                F = fundamental_from_cameras(cam_a, cam_b)
                lines = epipolar_lines(F, x_a[None])[0]
                assert _point_line_distance(lines, x_b).max() < 1e-9  # heatmap px
                assert sampson_distance(F, x_a, x_b).max() < 1e-18


@pytest.mark.parametrize("which", [1, 2])
def test_epipolar_lines_match_cv2(which):
    rng, cam_a, cam_b = _camera_pair(1)
    F = fundamental_from_cameras(cam_a, cam_b)
    x = rng.uniform(0, 1000, (2, 30, 2))
    ours = epipolar_lines(F, x, which=which)
    assert ours.shape == (2, 30, 3)
    for k in range(2):
        ref = cv2.computeCorrespondEpilines(x[k].reshape(-1, 1, 2), which, F).reshape(-1, 3)
        np.testing.assert_allclose(ours[k], ref, atol=1e-9)
    np.testing.assert_allclose(np.hypot(ours[..., 0], ours[..., 1]), 1.0, atol=1e-12)


def test_epipoles_are_images_of_the_other_centre():
    rng, cam_a, cam_b = _camera_pair(2)
    F = fundamental_from_cameras(cam_a, cam_b)
    e_a, e_b = epipoles(F)
    np.testing.assert_allclose(F @ e_a, 0.0, atol=1e-12)
    np.testing.assert_allclose(F.T @ e_b, 0.0, atol=1e-12)
    for e, cam_here, cam_other in ((e_a, cam_a, cam_b), (e_b, cam_b, cam_a)):
        image = cam_here.P @ np.r_[cam_other.centre, 1.0]
        np.testing.assert_allclose(e[:2] / e[2], image[:2] / image[2], rtol=1e-8)
    # Every epipolar line passes through the epipole.
    lines = epipolar_lines(F, rng.uniform(0, 1000, (1, 10, 2)))[0]
    np.testing.assert_allclose(lines @ e_b, 0.0, atol=1e-9)
    # Batched: (2, 3, 3) -> (2, 3) each.
    e_a2, e_b2 = epipoles(np.stack([F, -F]))
    assert e_a2.shape == e_b2.shape == (2, 3)
    np.testing.assert_allclose(e_a2[1], e_a, atol=1e-12)


def test_sampson_squared_matches_cv2():
    rng, cam_a, cam_b = _camera_pair(3)
    F = fundamental_from_cameras(cam_a, cam_b)
    X = random_poses(rng, (40,))
    x_a = project(cam_a, X) + rng.normal(0, 3, (40, 2))
    x_b = project(cam_b, X) + rng.normal(0, 3, (40, 2))
    ours = sampson_distance(F, x_a, x_b, squared=True)
    ref = [cv2.sampsonDistance(np.r_[a, 1.0], np.r_[b, 1.0], F) for a, b in zip(x_a, x_b)]
    np.testing.assert_allclose(ours, ref, rtol=1e-10)
    # The textbook form does not depend on the scale of F.
    np.testing.assert_allclose(sampson_distance(-7.0 * F, x_a, x_b), ours, rtol=1e-10)


def test_sampson_unsquared_is_the_paper_form():
    rng, cam_a, cam_b = _camera_pair(4)
    F = fundamental_from_cameras(cam_a, cam_b)
    x_a, x_b = rng.uniform(0, 1000, (2, 25, 2))
    ours = sampson_distance(F, x_a, x_b, squared=False)
    for k in range(25):
        xa, xb = np.r_[x_a[k], 1.0], np.r_[x_b[k], 1.0]
        Fxa, Ftxb = F @ xa, F.T @ xb
        paper = (xb @ F @ xa) / (Fxa[0] ** 2 + Fxa[1] ** 2 + Ftxb[0] ** 2 + Ftxb[1] ** 2)
        assert ours[k] == pytest.approx(paper, rel=1e-10)
    np.testing.assert_allclose(sampson_distance(2.0 * F, x_a, x_b, squared=False), ours / 2.0, rtol=1e-10)


@pytest.mark.parametrize("squared", [True, False])
def test_symmetric_epipolar_distance_is_sum_of_point_line_distances(squared):
    rng, cam_a, cam_b = _camera_pair(5)
    F = fundamental_from_cameras(cam_a, cam_b)
    x_a, x_b = rng.uniform(0, 1000, (2, 20, 2))
    d_b = _point_line_distance((F @ np.c_[x_a, np.ones(20)].T).T, x_b)
    d_a = _point_line_distance((F.T @ np.c_[x_b, np.ones(20)].T).T, x_a)
    expected = d_a ** 2 + d_b ** 2
    np.testing.assert_allclose(symmetric_epipolar_distance(F, x_a, x_b, squared=squared),
                               expected if squared else np.sqrt(expected), rtol=1e-9)


def test_bad_shapes_raise():
    F = np.eye(3)
    with pytest.raises(DwbenchError, match=r"\(\*, 3, 3\)"):
        epipolar_lines(np.eye(4), np.zeros((3, 2)))
    with pytest.raises(DwbenchError, match=r"\(\*, N, 2\)"):
        sampson_distance(F, np.zeros((3, 3)), np.zeros((3, 2)))
    with pytest.raises(DwbenchError, match="which"):
        epipolar_lines(F, np.zeros((3, 2)), which=0)
    with pytest.raises(DwbenchError, match=r"\(\*, 3, 4\)"):
        fundamental_from_projections(np.zeros((3, 3)), np.zeros((3, 4)))
