"""Exp-map forward kinematics vs the shipped S9.npz, OpenCV's Rodrigues and a brute-force FK loop."""

from __future__ import annotations

import cv2
import numpy as np
import pytest

from dwbench.data.converters.expmap import (expmap_skeleton, expmap_to_h36m17, fit_floor, forward_kinematics,
                                            integrate_root, level_and_centre, load_expmap_dir, read_expmap,
                                            rodrigues)
from dwbench.data.specs import skeleton
from dwbench.errors import DwbenchError


def _kabsch(a, b):
    """Rotation R (3, 3) minimising |a R^T - b| (centred point sets (N, 3))."""
    U, _, Vt = np.linalg.svd(a.T @ b)
    d = np.sign(np.linalg.det(Vt.T @ U.T))
    return Vt.T @ np.diag([1, 1, d]) @ U.T


def _bones(P):
    return np.stack([np.linalg.norm(P[:, j] - P[:, p], axis=-1) for j, p in enumerate(skeleton().parents) if p >= 0], 1)


def test_rodrigues_matches_opencv():
    e = np.random.default_rng(0).normal(size=(50, 3)) * 1.5
    e[0] = 0.0
    ours = rodrigues(e)
    for i in range(len(e)):
        np.testing.assert_allclose(ours[i], cv2.Rodrigues(e[i])[0], atol=1e-12)


def test_fk_matches_brute_force_loop():
    rng = np.random.default_rng(1)
    ch = rng.normal(size=(6, 99)) * 0.3
    sk = expmap_skeleton()
    got = forward_kinematics(ch)
    R_prev, T_prev = np.eye(3), np.zeros(3)
    for t in range(6):
        T_prev = T_prev + R_prev.T @ ch[t, :3]
        R_prev = cv2.Rodrigues(ch[t, 3:6])[0] @ R_prev
        Rg, p = [R_prev], [T_prev]
        for j in range(1, 32):
            q = sk["parents"][j]
            Rg.append(cv2.Rodrigues(ch[t, 3 + 3 * j:6 + 3 * j])[0] @ Rg[q])
            p.append(sk["offsets"][j] @ Rg[q] + p[q])
        np.testing.assert_allclose(got[t], np.array(p), atol=1e-9)


def test_root_integration_straight_walk():
    # constant forward step of 10 mm along the root's x after a 90 deg yaw: the path turns with the root
    n = 5
    d_pos = np.tile([10.0, 0, 0], (n, 1))
    d_rot = np.zeros((n, 3))
    d_rot[1] = [0, np.pi / 2, 0]
    R, T = integrate_root(d_pos, d_rot)
    # T[t] = T[t-1] + R[t-1]^T d_pos: frames 0, 1 step along x; afterwards along R_y(90)^T x = +z
    np.testing.assert_allclose(T[:, [0, 2]], [[10, 0], [20, 0], [20, 10], [20, 20], [20, 30]], atol=1e-9)


def test_s9_walking_reproduces_shipped_positions(motion_dir):
    raw = motion_dir / "raw" / "S9_walking_1.txt"
    X, method = expmap_to_h36m17(read_expmap(raw))
    z = np.load(motion_dir / "S9.npz")
    ref = z["walking_1/rel"][:500].astype(np.float64) * 0.1 + z["walking_1/root"][:500, None]
    assert X.shape == ref.shape == (500, 17, 3)
    # bone lengths: rotation-free, so they must match to the int16 quantisation of the shipped file
    assert np.abs(_bones(X) - _bones(ref)).max() < 0.2
    # root-relative poses up to one rotation for the whole sequence
    a, b = (X - X[:, :1]).reshape(-1, 3), (ref - ref[:, :1]).reshape(-1, 3)
    R = _kabsch(a, b)
    assert np.abs(a @ R.T - b).max() < 0.2
    # and the levelling agrees with the shipped one to within a degree of tilt (the shipped file was levelled
    # on the full 2446 frames, we see 500)
    assert method == "floor-fit"
    assert np.degrees(np.arccos(np.clip(R[2, 2], -1, 1))) < 1.0
    assert abs(X[:, 0, 2].mean() - ref[:, 0, 2].mean()) < 10.0


def test_floor_fit_recovers_a_known_tilt():
    rng = np.random.default_rng(2)
    # feet touching a floor tilted 10 deg about x, with some swing phases above it
    T = 400
    xy = rng.uniform(-1000, 1000, size=(T, 4, 2))
    h = np.where(rng.uniform(size=(T, 4)) < 0.5, 0.0, rng.uniform(20, 200, size=(T, 4)))
    flat = np.concatenate([xy, h[..., None]], axis=-1)
    tilt = cv2.Rodrigues(np.array([np.radians(10), 0, 0]))[0]
    normal, rms, sigma = fit_floor(flat @ tilt.T, 50.0)
    np.testing.assert_allclose(normal, tilt[:, 2], atol=1e-6)
    assert rms < 1e-6


def test_level_and_centre_puts_floor_at_zero_and_centres_root(motion_dir):
    sk = expmap_skeleton()
    p = forward_kinematics(read_expmap(motion_dir / "raw" / "S1_directions_1.txt")) @ np.array(sk["y_up_to_z_up"]).T
    q, method = level_and_centre(p, 50.0)
    assert method == "floor-fit"
    assert abs(np.percentile(q[:, sk["foot_joints"], 2], 2)) < 1e-6
    np.testing.assert_allclose(0.5 * (q[:, 0, :2].min(0) + q[:, 0, :2].max(0)), 0, atol=1e-6)
    np.testing.assert_allclose(_bones(q[:, sk["to_h36m17"]]), _bones(p[:, sk["to_h36m17"]]), atol=1e-6)


def test_load_expmap_dir_both_layouts(tmp_path, motion_dir):
    (tmp_path / "S9").mkdir()
    lines = (motion_dir / "raw" / "S9_walking_1.txt").read_text().splitlines()[:60]
    (tmp_path / "S9" / "walking_1.txt").write_text("\n".join(lines))
    (tmp_path / "S1_directions_1.txt").write_text("\n".join(lines))
    seqs = load_expmap_dir(tmp_path)
    assert sorted(s.name for s in seqs) == ["S1/Directions_1", "S9/Walking_1"]
    assert all(s.gt3d.shape == (60, 17, 3) and s.n_views == 4 and s.fps == 50.0 for s in seqs)
    assert {s.split for s in seqs} == {"train", "test"}
    with pytest.raises(DwbenchError, match="S11"):
        load_expmap_dir(tmp_path, subjects=["S11"])


@pytest.mark.parametrize("content, message", [("1,2,3\n", "99 values"), ("a," * 98 + "b\n", "99 comma"),
                                               (",".join(["nan"] * 99) + "\n", "NaN"), ("", "99 values")])
def test_bad_expmap_files(tmp_path, content, message):
    p = tmp_path / "S9_walking_1.txt"
    p.write_text(content)
    with pytest.raises(DwbenchError, match=message) as e:
        read_expmap(p)
    assert str(p) in str(e.value)
