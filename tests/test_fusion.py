"""Epipolar fusion: fast gathers vs a per-pixel reference on the real S9 cameras, geometry, fused maps."""

from __future__ import annotations

import numpy as np
import pytest
import torch

from dwbench.errors import DwbenchError
from dwbench.geometry.camera import apply_affine, crop_affine, load_h36m_cameras, project
from dwbench.geometry.epipolar import fundamental_from_cameras
from dwbench.methods.densewarper.fusion import (
    clip_sample_indices, epipolar_max, epipolar_max_reference, fuse_official, fuse_paper, heatmap_cameras,
    line_fan)


def _group(size, sigma, seed=0):
    """Gaussian heatmaps (4, 17, size, size) of a random 17-point pose seen by the S9 cameras in tight crops."""
    rng = np.random.default_rng(seed)
    cams = load_h36m_cameras("S9")
    X = rng.uniform([-400, -400, 100], [400, 400, 1700], size=(17, 3))
    affs, hms = [], []
    yy, xx = np.mgrid[0:size, 0:size]
    for c in cams:
        uv = project(c, X)
        A = crop_affine((uv.min(0) + uv.max(0)) / 2, (uv.max(0) - uv.min(0)).max() * 1.3, size)
        q = apply_affine(A, uv)
        hms.append(np.exp(-((xx - q[:, :1, None]) ** 2 + (yy - q[:, 1:, None]) ** 2) / (2 * sigma ** 2)))
        affs.append(A)
    return torch.tensor(np.array(hms), dtype=torch.float32), heatmap_cameras(cams, np.array(affs), (size, size)), X


def test_fast_equals_reference_on_real_cameras():
    h, cams, _ = _group(16, 1.0)
    E = epipolar_max(h, cams)
    Er = epipolar_max_reference(h, cams)
    assert E.shape == (4, 4, 17, 16, 16)
    assert (E - Er).abs().max() < 1e-4
    torch.testing.assert_close(E[1, 1], h[1])
    assert E[0, 1].max() > 0.9  # lines do cross the other crops


def test_fast_equals_reference_one_pair_64():
    h, cams, _ = _group(64, 2.0, seed=1)
    E = epipolar_max(h[:2], cams[:2], n_samples=64)
    Er = epipolar_max_reference(h[:2], cams[:2], n_samples=64)
    assert (E - Er).abs().max() < 1e-4


def _exact_line_max(h_u, line, S):
    """Brute force: the max of h_u (J, H, W) on one exact (unbinned) line, sampled like the module does."""
    J, H, W = h_u.shape
    idx = clip_sample_indices(line[None], H, W, S)[0]
    flat = np.concatenate([h_u.reshape(J, -1), np.zeros((J, 1))], axis=1)
    return flat[:, idx].max(1)


def test_binned_lines_stay_close_to_exact_lines():
    # the bin line of every pixel lies within step/2 = 0.25 px of its exact epipolar line inside the heatmap, and the
    # fused maxima differ from those of the exact lines only by the rare re-rounded sample
    h, cams, _ = _group(32, 1.5, seed=2)
    H = W = 32
    F = fundamental_from_cameras(cams[0], cams[1])
    bin_lines, pixel_bin = line_fan(cams[0], cams[1], H, W)
    rows, cols = np.mgrid[0:H, 0:W]
    x = np.stack([cols.ravel(), rows.ravel(), np.ones(H * W)], 1)
    exact = x @ F.T
    corners = np.array([[0, 0, 1], [W - 1, 0, 1], [0, H - 1, 1], [W - 1, H - 1, 1.0]])
    # distance of the corners to each exact line vs to its bin line: the lines differ by a small rotation
    d_exact = (corners @ exact.T) / np.hypot(exact[:, 0], exact[:, 1])
    b = bin_lines[pixel_bin]
    d_bin = (corners @ b.T) / np.hypot(b[:, 0], b[:, 1])
    sign = np.sign((exact[:, :2] * b[:, :2]).sum(1))
    assert np.abs(d_exact - sign * d_bin).max() <= 0.25 + 1e-9
    E = epipolar_max(h[:2], cams[:2]).numpy()
    hn = h.numpy().astype(np.float64)
    brute = np.stack([_exact_line_max(hn[1], exact[p], 64) for p in range(H * W)], axis=1).reshape(17, H, W)
    diff = np.abs(E[0, 1] - brute)
    assert diff.mean() < 0.01 and np.quantile(diff, 0.95) < 0.05


def test_joint_lies_on_its_epipolar_line():
    h, cams, X = _group(32, 1.0)
    E = epipolar_max(h, cams)
    q = [np.rint(project(c, X, distortion=False)).astype(int) for c in cams]
    hits = [E[v, u, j, q[v][j, 1], q[v][j, 0]] for v in range(4) for u in range(4) if u != v
            for j in range(17) if (0 <= q[v][j]).all() and (q[v][j] < 32).all()]
    # Rounding the pixel in v moves the line by < 1 px in u; the Gaussian (sigma 1 px) stays high.
    assert len(hits) > 100 and np.median(hits) > 0.8


def test_axis_parallel_and_missing_lines():
    H, W, S = 8, 10, 20
    lines = np.array([[1.0, 0.0, -3.0],    # x = 3 (vertical)
                      [0.0, 1.0, -5.0],    # y = 5 (horizontal)
                      [1.0, 0.0, 50.0],    # x = -50: misses
                      [0.0, 0.0, 1.0],     # undefined line
                      [1.0, -1.0, 0.0]])   # diagonal y = x
    idx = clip_sample_indices(lines, H, W, S)
    assert set(idx[0]) == {r * W + 3 for r in range(H)}
    assert set(idx[1]) == {5 * W + c for c in range(W)}
    assert (idx[2] == H * W).all() and (idx[3] == H * W).all()
    assert set(idx[4]) == {r * W + r for r in range(H)}


def test_parallel_epipolar_lines():
    # two cameras side by side with parallel optical axes: the epipole is at infinity, lines are horizontal
    from dwbench.geometry.camera import Camera
    K = [[40.0, 0, 15.5], [0, 40.0, 15.5], [0, 0, 1]]
    a = Camera(K=K, R=np.eye(3), t=[0, 0, 0], image_size=(32, 32))
    b = Camera(K=K, R=np.eye(3), t=[-100.0, 0, 0], image_size=(32, 32))
    bin_lines, pixel_bin = line_fan(a, b, 32, 32)
    rows = np.repeat(np.arange(32), 32)
    # every pixel's line is its own row: y = row
    lines = bin_lines[pixel_bin]
    y0 = -lines[:, 2] / lines[:, 1]
    assert np.abs(lines[:, 0]).max() < 1e-9 and np.abs(y0 - rows).max() <= 0.25 + 1e-9
    h = torch.zeros(2, 1, 32, 32)
    h[1, 0, 7, 20] = 1.0
    E = epipolar_max(h, [a, b])
    assert E[0, 1, 0, 7].min() == 1.0 and E[0, 1, 0, 6].max() == 0.0


def test_fuse_paper_formula_and_frame_independence():
    torch.manual_seed(0)
    V, J = 3, 2
    h, E = torch.rand(2, V, J, 4, 4), torch.rand(2, V, V, J, 4, 4)
    out = fuse_paper(h, E, lam=0.3)
    assert out.shape == (2, V, V, J, 4, 4)
    for v in range(V):
        for n in range(V):
            want = 0.3 * h[:, v] + 0.7 / V * sum(E[:, v, u] for u in range(V))
            torch.testing.assert_close(out[:, v, n], want)


def test_fuse_official_formula():
    torch.manual_seed(0)
    V, J = 4, 2
    h = torch.rand(V, J, 4, 4)
    E = torch.rand(V, V, J, 4, 4)
    E[range(V), range(V)] = h
    out = fuse_official(h, E)
    for v in range(V):
        torch.testing.assert_close(out[v, v], h[v])
        for n in range(V):
            torch.testing.assert_close(out[v, n], 0.5 * E[v, n] + 0.5 * h[v])


def test_bad_input_raises():
    h, cams, _ = _group(16, 1.0)
    with pytest.raises(DwbenchError):
        epipolar_max(h[:3], cams)
    with pytest.raises(DwbenchError):
        fuse_paper(h, torch.zeros(3, 3, 17, 16, 16))


