"""dwbench.geometry.camera against OpenCV, direct formulas and the published Human3.6M calibrations."""

from __future__ import annotations

import json
import pickle

import cv2
import numpy as np
import pytest
from geometry_cases import random_camera, random_poses

from dwbench.errors import DwbenchError
from dwbench.geometry.camera import (Camera, apply_affine, camera_to_world, crop_affine, data_specs_dir,
                                     invert_affine, load_h36m_cameras, project, undistort_points,
                                     world_to_camera)

H36M_ORDER = ["54138969", "55011271", "58860488", "60457274"]


def _cv2_project(cam: Camera, X: np.ndarray) -> np.ndarray:
    rvec, _ = cv2.Rodrigues(cam.R)
    dist = cam.dist if cam.dist_model == "opencv" else np.zeros(5)
    uv, _ = cv2.projectPoints(X.reshape(-1, 1, 3), rvec, cam.t, cam.K, dist)
    return uv.reshape(X.shape[:-1] + (2,))


@pytest.mark.parametrize("dist_model", ["none", "opencv"])
def test_project_matches_cv2_project_points(dist_model):
    rng = np.random.default_rng(1)
    for _ in range(5):
        cam = random_camera(rng, dist_model)
        X = random_poses(rng, (6, 17))
        np.testing.assert_allclose(project(cam, X), _cv2_project(cam, X), atol=1e-8)


def test_pinhole_projection_is_P_times_X():
    rng = np.random.default_rng(2)
    cam = random_camera(rng, skew=True)
    X = random_poses(rng, (40,))
    x = np.c_[X, np.ones(len(X))] @ cam.P.T
    np.testing.assert_allclose(project(cam, X), x[:, :2] / x[:, 2:], atol=1e-9)
    np.testing.assert_allclose(cam.centre, cam.centre @ np.eye(3))  # shape (3,)
    np.testing.assert_allclose(cam.P @ np.r_[cam.centre, 1.0], 0.0, atol=1e-6)


@pytest.mark.parametrize("dist_model", ["opencv", "h36m"])
def test_undistort_points_inverts_project(dist_model):
    rng = np.random.default_rng(3)
    cams = [random_camera(rng, dist_model) for _ in range(4)]
    if dist_model == "h36m":
        cams += load_h36m_cameras("S9")
    for cam in cams:
        X = random_poses(rng, (10, 17))
        pinhole = project(cam, X, distortion=False)
        np.testing.assert_allclose(undistort_points(cam, project(cam, X)), pinhole, atol=1e-9)


def test_undistort_points_matches_cv2():
    rng = np.random.default_rng(4)
    cam = random_camera(rng, "opencv")
    uv = project(cam, random_poses(rng, (200,)))
    criteria = (cv2.TERM_CRITERIA_COUNT | cv2.TERM_CRITERIA_EPS, 200, 1e-15)
    ref = cv2.undistortPoints(uv.reshape(-1, 1, 2), cam.K, cam.dist, None, None, cam.K,
                              criteria).reshape(-1, 2)
    np.testing.assert_allclose(undistort_points(cam, uv), ref, atol=1e-6)


def test_h36m_distortion_matches_spec_formula(shared_dir):
    """The h36m model against a scalar transcription of ``distortion_model`` in the shared camera facts."""
    spec = json.loads((shared_dir / "specs" / "h36m_cameras.json").read_text())
    assert "x_d = x*(radial+tan) + a*r2" in spec["conventions"]["distortion_model"]
    rng = np.random.default_rng(5)
    for subject in ("S1", "S9", "S11"):
        for cam in load_h36m_cameras(subject):
            intr = spec["intrinsics"][cam.name]
            fx, fy = intr["focal_length_px"]
            cx, cy = intr["center_px"]
            k1, k2, k3 = intr["radial_distortion_k1_k2_k3"]
            a, b = intr["tangential_distortion"]
            X = random_poses(rng, (30,))
            Xc = world_to_camera(X, cam.R, cam.t)
            expected = []
            for Xi, Yi, Zi in Xc:
                x, y = Xi / Zi, Yi / Zi
                r2 = x * x + y * y
                radial = 1 + k1 * r2 + k2 * r2 ** 2 + k3 * r2 ** 3
                tan = a * x + b * y
                expected.append((fx * (x * (radial + tan) + a * r2) + cx, fy * (y * (radial + tan) + b * r2) + cy))
            np.testing.assert_allclose(project(cam, X), np.array(expected), atol=1e-9)


def test_load_h36m_cameras_reproduces_derived_extrinsics():
    spec = json.loads((data_specs_dir() / "h36m_cameras.json").read_text())
    for subject, entries in spec["extrinsics"].items():
        cams = load_h36m_cameras(subject)
        assert [c.name for c in cams] == H36M_ORDER
        for entry in entries:
            cam = cams[entry["index"]]
            derived = entry["derived"]
            # The derived fields are printed with 10 (R) and 6 (t, mm) decimals.
            np.testing.assert_allclose(cam.R, derived["R_world_to_camera"], atol=1e-9)
            np.testing.assert_allclose(cam.t, derived["t_world_to_camera_mm"], atol=1e-5)
            np.testing.assert_allclose(cam.centre, derived["camera_center_mm"], atol=1e-6)
            intr = spec["intrinsics"][cam.name]
            assert cam.image_size == (intr["res_w"], intr["res_h"])


def test_load_h36m_cameras_rejects_unknown_subject():
    with pytest.raises(DwbenchError, match="S42"):
        load_h36m_cameras("S42")


def _mmpose_project(S_m: np.ndarray, cam: dict) -> np.ndarray:
    """mmpose's H36M camera model on camera-frame points (N, 3) m, its cameras.pkl ``p`` order."""
    f, c, k, p = (np.asarray(cam[key], dtype=np.float64).ravel() for key in "fckp")
    x, y = S_m[:, 0] / S_m[:, 2], S_m[:, 1] / S_m[:, 2]
    r2 = x * x + y * y
    radial = 1 + k[0] * r2 + k[1] * r2 ** 2 + k[2] * r2 ** 3
    tan = p[0] * y + p[1] * x
    xd = x * (radial + tan) + p[1] * r2
    yd = y * (radial + tan) + p[0] * r2
    return np.stack([f[0] * xd + c[0], f[1] * yd + c[1]], axis=-1)


def test_project_reproduces_mmpose_h36m_fixture(shared_dir):
    root = shared_dir / "fixtures" / "mmpose" / "h36m"
    if not (root / "test_h36m_body3d.npz").exists():
        pytest.skip("mmpose h36m fixture is not available")
    data = np.load(root / "test_h36m_body3d.npz")
    with open(root / "cameras.pkl", "rb") as fh:
        mm_cams = pickle.load(fh)
    for imgname, S, part in zip(data["imgname"], data["S"], data["part"]):
        subject, camera_id = imgname.split("/")[0], imgname.split("/")[1].split(".")[-1]
        mm_cam = mm_cams[(subject, camera_id)]
        cam = load_h36m_cameras(subject)[H36M_ORDER.index(camera_id)]
        # Same calibration, mmpose conventions: R camera -> world, T centre in metres.
        np.testing.assert_allclose(mm_cam["R"], cam.R.T, atol=1e-6)
        np.testing.assert_allclose(np.ravel(mm_cam["T"]) * 1000, cam.centre, atol=1e-3)
        np.testing.assert_allclose(_mmpose_project(S[:, :3], mm_cam), part[:, :2], atol=1e-4)
        X_world = camera_to_world(S[:, :3] * 1000.0, cam.R, cam.t)
        np.testing.assert_allclose(project(cam, X_world), part[:, :2], atol=1e-4)


def test_with_affine_composes_with_projection():
    rng = np.random.default_rng(6)
    for dist_model in ("none", "opencv", "h36m"):
        cam = random_camera(rng, dist_model, skew=True)
        X = random_poses(rng, (17,))
        uv = project(cam, X)
        centre = uv.mean(axis=0)
        A = crop_affine(centre, np.ptp(uv, axis=0).max() * 1.2, 64)
        heat_cam = cam.with_affine(A, image_size=(64, 64))
        np.testing.assert_allclose(project(heat_cam, X), apply_affine(A, uv), atol=1e-9)
        np.testing.assert_allclose(undistort_points(heat_cam, project(heat_cam, X)),
                                   apply_affine(A, project(cam, X, distortion=False)), atol=1e-8)
        assert heat_cam.image_size == (64, 64)


def test_crop_affine_maps_box_edges_to_pixel_edges():
    rng = np.random.default_rng(7)
    centre = rng.uniform(100, 900, (5, 2))
    side = rng.uniform(50, 400, 5)
    A = crop_affine(centre, side, 64)
    corners = np.stack([centre - side[:, None] / 2, centre + side[:, None] / 2], axis=1)  # (5, 2, 2)
    np.testing.assert_allclose(apply_affine(A, corners), np.broadcast_to([[-0.5, -0.5], [63.5, 63.5]],
                                                                         (5, 2, 2)), atol=1e-9)
    for Ai in A:
        np.testing.assert_allclose(invert_affine(Ai), cv2.invertAffineTransform(Ai), atol=1e-12)
    pts = rng.uniform(0, 1000, (5, 9, 2))
    np.testing.assert_allclose(apply_affine(invert_affine(A), apply_affine(A, pts)), pts, atol=1e-9)


def test_world_camera_round_trip_and_serialisation():
    rng = np.random.default_rng(8)
    cam = random_camera(rng, "opencv", name="c0")
    X = random_poses(rng, (4, 5))
    np.testing.assert_allclose(camera_to_world(world_to_camera(X, cam.R, cam.t), cam.R, cam.t), X, atol=1e-9)
    back = Camera.from_dict(json.loads(json.dumps(cam.to_dict())))
    for attr in ("K", "R", "t", "dist"):
        np.testing.assert_array_equal(getattr(back, attr), getattr(cam, attr))
    assert (back.dist_model, back.image_size, back.name) == (cam.dist_model, cam.image_size, cam.name)


@pytest.mark.parametrize("kwargs, match", [
    (dict(R=np.diag([1.0, 1.0, 2.0])), "not a rotation"),
    (dict(K=np.zeros((3, 3))), "singular"),
    (dict(t=[0.0, np.nan, 0.0]), "NaN"),
    (dict(dist=[0.0, 0.0]), "5 coefficients"),
    (dict(dist_model="kannala"), "unknown distortion"),
    (dict(dist=np.zeros(5), dist_model="fisheye"), "4 coefficients"),
    (dict(dist=np.zeros(6), dist_model="opencv"), "5 or 8 or 12 coefficients"),
])
def test_camera_rejects_bad_parameters(kwargs, match):
    good = dict(K=np.diag([1000.0, 1000.0, 1.0]), R=np.eye(3), t=np.zeros(3))
    with pytest.raises(DwbenchError, match=match):
        Camera(**{**good, **kwargs})
