"""Epipolar fusion: the vectorised pass vs the per-pair and per-pixel references on the real S9 / S11 cameras,
geometry, fused maps."""

from __future__ import annotations

import numpy as np
import pytest
import torch

from dwbench.errors import DwbenchError
from dwbench.geometry.camera import Camera, apply_affine, crop_affine, load_h36m_cameras, project
from dwbench.geometry.epipolar import fundamental_from_cameras
from dwbench.methods.densewarper.fusion import (
    clip_sample_indices, epipolar_max, epipolar_max_per_pair, epipolar_max_reference, fuse_official, fuse_paper,
    heatmap_cameras, line_fan, line_fans)


def _group(size, sigma, seed=0, subject="S9", random_maps=False):
    """Heatmaps (4, 17, size, size) of a random 17-point pose seen by a subject's real cameras in tight crops:
    Gaussians at the joints, or uniform noise (every pixel matters to the max)."""
    rng = np.random.default_rng(seed)
    cams = load_h36m_cameras(subject)
    X = rng.uniform([-400, -400, 100], [400, 400, 1700], size=(17, 3))
    affs, hms = [], []
    yy, xx = np.mgrid[0:size, 0:size]
    for c in cams:
        uv = project(c, X)
        A = crop_affine((uv.min(0) + uv.max(0)) / 2, (uv.max(0) - uv.min(0)).max() * 1.3, size)
        q = apply_affine(A, uv)
        hms.append(np.exp(-((xx - q[:, :1, None]) ** 2 + (yy - q[:, 1:, None]) ** 2) / (2 * sigma ** 2)))
        affs.append(A)
    h = rng.random((4, 17, size, size)) if random_maps else np.array(hms)
    return torch.tensor(h, dtype=torch.float32), heatmap_cameras(cams, np.array(affs), (size, size)), X


def test_fast_equals_reference_on_real_cameras():
    h, cams, _ = _group(16, 1.0)
    E = epipolar_max(h, cams)
    Er = epipolar_max_reference(h, cams)
    assert E.shape == (4, 4, 17, 16, 16)
    assert torch.equal(E, Er)
    assert torch.equal(E[1, 1], h[1])
    assert E[0, 1].max() > 0.9  # lines do cross the other crops
    assert torch.equal(epipolar_max(h[:1], cams[:1]), h[:1, None])      # one view: only the diagonal


def test_fast_equals_reference_one_pair_64():
    # 64 samples on a 64 px heatmap are up to 1.4 px apart: the vectorised pass reads them one by one
    h, cams, _ = _group(64, 2.0, seed=1)
    E = epipolar_max(h[:2], cams[:2], n_samples=64)
    Er = epipolar_max_reference(h[:2], cams[:2], n_samples=64)
    assert torch.equal(E, Er)


@pytest.mark.parametrize("size", [64, 40])
@pytest.mark.parametrize("maps", ["gaussian", "random"])
def test_vectorised_equals_per_pair_bit_for_bit(size, maps):
    """A batch of groups in one call is, group by group, today's per-pair fusion to the bit, at the default size
    and another, on Gaussian and random heatmaps of the S9 and S11 cameras; so are both fused maps."""
    groups = [_group(size, 2.0, seed=s, subject=subj, random_maps=maps == "random")
              for s, subj in ((3, "S9"), (4, "S11"), (5, "S9"))]
    h = torch.stack([g[0] for g in groups])
    E = epipolar_max(h, [g[1] for g in groups])
    assert E.shape == (3, 4, 4, 17, size, size)
    # two groups in one pass (the default off the CPU) and the last one alone: the same bits
    assert torch.equal(epipolar_max(h, [g[1] for g in groups], groups_per_pass=2), E)
    for b, (hb, cams, _) in enumerate(groups):
        ref = epipolar_max_per_pair(hb, cams)
        assert torch.equal(E[b], ref)
        assert torch.equal(epipolar_max(hb, cams), ref)
        assert torch.equal(fuse_paper(hb, E[b]), fuse_paper(hb, ref))
        assert torch.equal(fuse_official(hb, E[b]), fuse_official(hb, ref))
    assert E[:, 0, 1].amax() > 0.9 and not torch.equal(E[:, 0, 1], E[:, 0, 2])


def test_vectorised_equals_per_pair_odd_sample_counts_and_non_square():
    # an odd S pairs its last sample with itself; W != H; heatmap cameras of a non-square crop
    rng = np.random.default_rng(7)
    cams = load_h36m_cameras("S9")
    H, W = 36, 52
    affs = np.stack([crop_affine(np.array([500.0, 500.0]) + rng.normal(0, 30, 2), 700.0, W) for _ in cams])
    affs[:, 1] *= H / W
    hcams = heatmap_cameras(cams, affs, (W, H))
    h = torch.rand(4, 5, H, W, generator=torch.Generator().manual_seed(0))
    for S in (2 * W + 1, 7, None):
        E = epipolar_max(h, hcams, n_samples=S)
        assert E.shape == (4, 4, 5, H, W) and E[0, 1].amax() > 0.5
        assert torch.equal(E, epipolar_max_per_pair(h, hcams, n_samples=S))
    assert torch.equal(epipolar_max(h[:2], hcams[:2]), epipolar_max_reference(h[:2], hcams[:2]))


def _facing_cameras(size):
    """Two cameras looking at each other: each sees the other's centre, so the epipole lies inside the heatmap
    and the fan's line angles wrap around pi."""
    K = [[30.0, 0, size / 2 - 0.3], [0, 30.0, size / 2 + 0.2], [0, 0, 1]]
    a = Camera(K=K, R=np.eye(3), t=[0, 0, 0], image_size=(size, size))
    c, s = np.cos(np.pi - 0.1), np.sin(np.pi - 0.1)
    R = np.array([[c, 0, -s], [0, 1, 0], [s, 0, c]])
    return a, Camera.from_centre(K=K, R=R, centre=[150.0, 40.0, 3000.0], image_size=(size, size))


def test_line_fans_are_line_fan_bit_for_bit():
    _, cams, _ = _group(48, 2.0, seed=9)
    a, b = _facing_cameras(48)
    K = [[40.0, 0, 23.5], [0, 40.0, 23.5], [0, 0, 1]]
    side = Camera(K=K, R=np.eye(3), t=[-100.0, 0, 0], image_size=(48, 48))    # parallel to a: epipole at infinity
    pairs = [(cams[0], cams[1]), (cams[2], cams[0]), (a, b), (b, a), (a, side), (cams[3], cams[1])]
    for step in (0.5, 0.3):
        bins, counts, pixel_bin = line_fans([p[0] for p in pairs], [p[1] for p in pairs], 48, 48, step)
        assert len(bins) == counts.sum() and pixel_bin.shape == (len(pairs), 48 * 48)
        first = np.concatenate([[0], np.cumsum(counts)[:-1]])
        for p, (cv, cu) in enumerate(pairs):
            ref_bins, ref_bin = line_fan(cv, cu, 48, 48, step)
            assert np.array_equal(bins[first[p]:first[p] + counts[p]], ref_bins)
            assert np.array_equal(pixel_bin[p], ref_bin)
    # the facing pair's fan goes all the way round its epipole (the angle wrap is exercised), the side pair's
    # lines are parallel (the epipole-at-infinity branch)
    ab = line_fan(a, b, 48, 48)[0]
    assert np.ptp(np.arctan2(ab[:, 1], ab[:, 0])) > 3.0
    assert np.ptp(line_fan(a, side, 48, 48)[0][:, :2], axis=0).max() < 1e-12
    hh = torch.rand(2, 3, 48, 48, generator=torch.Generator().manual_seed(1))
    assert torch.equal(epipolar_max(hh, [a, b]), epipolar_max_per_pair(hh, [a, b]))


def test_gradient_reaches_the_heatmaps():
    # the vectorised pass writes in place; heatmaps that need a gradient go through the per-pair code
    h, cams, _ = _group(16, 1.0, seed=6)
    hg = h.clone().requires_grad_(True)
    E = epipolar_max(hg, cams)
    E[0, 1].sum().backward()
    assert torch.equal(E.detach(), epipolar_max(h, cams))
    assert hg.grad[1].sum() > 0 and hg.grad[0].abs().sum() == 0      # E[0, 1] reads view 1 only


@pytest.mark.skipif(not torch.cuda.is_available(), reason="needs a CUDA device")
def test_vectorised_on_cuda_equals_cpu():
    h, cams, _ = _group(64, 2.0, seed=2, random_maps=True)
    E = epipolar_max(h.cuda(), cams)
    assert E.device.type == "cuda" and torch.equal(E.cpu(), epipolar_max_per_pair(h, cams))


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
    assert torch.equal(E, epipolar_max_per_pair(h, [a, b]))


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
        epipolar_max(h[None], cams)                       # a batch needs one camera list per group
    with pytest.raises(DwbenchError):
        epipolar_max(h[None].expand(2, -1, -1, -1, -1), [cams, cams[:3]])
    with pytest.raises(DwbenchError):
        line_fans(cams[:2], cams[:1], 16, 16)
    with pytest.raises(DwbenchError):
        epipolar_max_per_pair(h[None], [cams])            # the per-pair code takes one group
    with pytest.raises(DwbenchError):
        fuse_paper(h, torch.zeros(3, 3, 17, 16, 16))


