"""Windowed soft-argmax, heatmap -> image px, robust 2D loss vs direct evaluations."""

from __future__ import annotations

import numpy as np
import pytest
import torch

from dwbench.errors import DwbenchError
from dwbench.geometry.camera import apply_affine, crop_affine, invert_affine
from dwbench.data.heatmaps import soft_argmax_windowed
from dwbench.methods.densewarper.decode import heatmap_to_image, joint_2d_smooth_loss


def _direct_soft_argmax(hm, T, r):
    """Loop version of reference-implementation.md §5 in float64 numpy."""
    H, W = hm.shape
    iy, ix = np.unravel_index(np.argmax(hm), hm.shape)
    num, den = np.zeros(2), 0.0
    m = hm.max()
    for y in range(H):
        for x in range(W):
            if (x - ix) ** 2 + (y - iy) ** 2 <= r * r:
                p = np.exp((hm[y, x] - m) / T)
                num += p * np.array([x, y])
                den += p
    return num / den if m > 0.01 else np.zeros(2)


def _gaussian(H, W, cx, cy, sigma):
    yy, xx = np.mgrid[0:H, 0:W]
    return np.exp(-((xx - cx) ** 2 + (yy - cy) ** 2) / (2 * sigma ** 2))


def test_matches_direct_evaluation():
    rng = np.random.default_rng(0)
    hm = np.stack([_gaussian(20, 24, rng.uniform(0, 24), rng.uniform(0, 20), 2.0) + 0.3 * rng.random((20, 24))
                   for _ in range(5)])
    hm[4] *= 0.005  # below the 0.01 peak threshold -> (0, 0)
    coords, maxval = soft_argmax_windowed(torch.tensor(hm)[None], temperature=0.05, radius=4.0)
    for j in range(5):
        np.testing.assert_allclose(coords[0, j].numpy(), _direct_soft_argmax(hm[j], 0.05, 4.0), atol=1e-9)
    np.testing.assert_allclose(maxval[0].numpy(), hm.reshape(5, -1).max(1))


def test_subpixel_accuracy_on_gaussian():
    errs, hard = [], []
    for cx, cy in [(20.3, 31.7), (10.5, 12.25), (40.8, 5.1)]:
        hm = torch.tensor(_gaussian(64, 64, cx, cy, 2.0), dtype=torch.float32)
        (xy,), _ = soft_argmax_windowed(hm[None])
        xy = xy.numpy()
        errs.append(np.hypot(xy[0] - cx, xy[1] - cy))
        hard.append(np.hypot(round(cx) - cx, round(cy) - cy))
    assert max(errs) < 0.35 and np.mean(errs) < np.mean(hard)


def test_default_radius_scales_with_size():
    hm = torch.tensor(_gaussian(64, 64, 30.0, 30.0, 2.0) + 0.9 * _gaussian(64, 64, 36.0, 30.0, 2.0))
    c_default, _ = soft_argmax_windowed(hm[None], radius=None)  # 7.5 * 64 / 96 = 5 px: includes x = 35
    c5, _ = soft_argmax_windowed(hm[None], radius=5.0)
    torch.testing.assert_close(c_default, c5)


def test_differentiable():
    hm = torch.tensor(_gaussian(16, 16, 7.3, 8.6, 1.5))[None].requires_grad_(True)
    coords, _ = soft_argmax_windowed(hm)
    coords.sum().backward()
    assert torch.isfinite(hm.grad).all() and hm.grad.abs().sum() > 0


def test_heatmap_to_image_inverts_crop():
    rng = np.random.default_rng(1)
    A = np.stack([crop_affine(rng.uniform(300, 700, 2), rng.uniform(200, 500), 64) for _ in range(3)])
    uv = rng.uniform(0, 1000, size=(3, 17, 2))
    hm_px = apply_affine(A, uv)
    back = heatmap_to_image(torch.tensor(hm_px), torch.tensor(A))
    np.testing.assert_allclose(back.numpy(), uv, atol=1e-9)
    np.testing.assert_allclose(back.numpy(), apply_affine(invert_affine(A), hm_px), atol=1e-9)


def test_loss_matches_formula():
    rng = np.random.default_rng(2)
    pred, target = rng.uniform(0, 64, (2, 5, 2)), rng.uniform(0, 64, (2, 5, 2))
    weight = np.array([[1, 1, 0, 1, 0.4], [1, 0.6, 1, 1, 1]])
    c = 8 * 64 / 96
    want = 0.0
    for b in range(2):
        for j in range(5):
            d = abs(pred[b, j, 0] - target[b, j, 0]) + abs(pred[b, j, 1] - target[b, j, 1])
            rho = -0.8 * ((d / c) ** 2 / 12 + 1) ** -5 + 0.8
            want += rho * (weight[b, j] >= 0.5)
    want = want / 10 * 1000
    got = joint_2d_smooth_loss(torch.tensor(pred), torch.tensor(target), torch.tensor(weight), heatmap_size=64)
    assert abs(got.item() - want) < 1e-9
    assert joint_2d_smooth_loss(torch.tensor(pred), torch.tensor(pred), torch.tensor(weight)).item() == 0.0
    with pytest.raises(DwbenchError):
        joint_2d_smooth_loss(torch.tensor(pred), torch.tensor(target), torch.tensor(weight[:, :4]))


def test_l1_loss_is_the_mean_masked_distance_and_does_not_saturate():
    from dwbench.methods.densewarper.decode import LOSSES, joint_2d_l1_loss, loss_fn

    pred = torch.tensor([[[0.0, 0.0], [10.0, 0.0], [0.0, 40.0]]])
    target = torch.zeros(1, 3, 2)
    weight = torch.tensor([[1.0, 1.0, 0.2]])
    assert joint_2d_l1_loss(pred, target, weight).item() == pytest.approx(10.0 / 3)  # the third joint counts 0
    # a far error (30 px) keeps the gradient of a near one (5 px) under l1; under the official robust loss it
    # keeps under 1 % of it
    def grad(name, d):
        x = torch.tensor([[[d, 0.0]]], requires_grad=True)
        g, = torch.autograd.grad(loss_fn(name, 64)(x, torch.zeros(1, 1, 2), torch.ones(1, 1)), x)
        return g[0, 0, 0].item()

    assert grad("l1", 30.0) == grad("l1", 5.0) == 1.0
    assert grad("robust", 30.0) < 0.01 * grad("robust", 5.0)
    assert LOSSES == ("robust", "l1")
    with pytest.raises(DwbenchError):
        loss_fn("l2", 64)
