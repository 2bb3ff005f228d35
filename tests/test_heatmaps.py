"""Heatmaps: crops, params, the separable renderer against a full-grid reference, the decoder."""

import cv2
import numpy as np
import pytest

from dwbench.data.heatmaps import (crop_boxes, decode_heatmaps, default_sigma, gt_modes, heatmap_affines,
                                   heatmap_params, render_heatmaps, render_heatmaps_reference, to_float16)
from dwbench.errors import DwbenchError


def _random_params(rng, lead, J=17, size=64, second=True):
    p = np.zeros(lead + (J, 2, 4), np.float32)
    p[..., :2] = rng.uniform(-3, size + 3, lead + (J, 2, 2))
    p[..., 2] = rng.uniform(1.0, 4.0, lead + (J, 2))
    p[..., 0, 3] = rng.uniform(0.2, 1.0, lead + (J,))
    p[..., 1, 3] = rng.uniform(0.0, 0.6, lead + (J,)) if second else 0.0
    return p


def test_default_sigma():
    assert default_sigma(64) == 2.0 and default_sigma(96) == 3.0


def test_crop_boxes_brute_force():
    rng = np.random.default_rng(0)
    kp = rng.uniform(0, 1000, (3, 5, 17, 2))
    c, s = crop_boxes(kp, padding=1.25)
    for v in range(3):
        for t in range(5):
            xs, ys = kp[v, t, :, 0], kp[v, t, :, 1]
            assert np.allclose(c[v, t], [(xs.min() + xs.max()) / 2, (ys.min() + ys.max()) / 2])
            assert np.isclose(s[v, t], 1.25 * max(xs.max() - xs.min(), ys.max() - ys.min()))


def test_crop_affine_maps_box_edges():
    c, s = np.array([[500.0, 400.0]]), np.array([200.0])
    A = heatmap_affines(c, s, 64)[0]
    corners = np.array([[[400.0, 300.0], [600.0, 500.0]]])
    out = cv2.transform(corners, A)[0]
    assert np.allclose(out, [[-0.5, -0.5], [63.5, 63.5]])


def test_heatmap_params_against_cv2_transform():
    rng = np.random.default_rng(1)
    kp = rng.uniform(100, 900, (2, 4, 17, 2))
    modes = gt_modes(kp)
    modes[..., 1, :2] += 30
    modes[..., 1, 2] = 1.5
    modes[..., 1, 3] = 0.4
    c, s = crop_boxes(kp)
    A = heatmap_affines(c, s, 64)
    p = heatmap_params(modes, A, sigma=2.0)
    for v in range(2):
        for t in range(4):
            for m in range(2):
                ref = cv2.transform(modes[v, t, :, m, :2][None].astype(np.float64), A[v, t])[0]
                assert np.allclose(p[v, t, :, m, :2], ref, atol=1e-3)
    assert np.allclose(p[..., 0, 2], 2.0) and np.allclose(p[..., 1, 2], 3.0)
    assert np.allclose(p[..., 0, 3], 1.0) and np.allclose(p[..., 1, 3], 0.4)


def test_gt_modes_layout():
    kp = np.arange(2 * 17 * 2, dtype=np.float32).reshape(2, 17, 2)
    m = gt_modes(kp)
    assert m.shape == (2, 17, 2, 4)
    assert np.array_equal(m[..., 0, :2], kp) and np.all(m[..., 0, 2:] == 1) and np.all(m[..., 1, 3] == 0)


@pytest.mark.parametrize("second", [True, False])
def test_render_matches_reference(second):
    rng = np.random.default_rng(2)
    p = _random_params(rng, (3, 4), second=second)
    fast, ref = render_heatmaps(p, 64), render_heatmaps_reference(p, 64)
    assert fast.shape == (3, 4, 17, 64, 64) and fast.dtype == np.float32
    assert np.abs(fast - ref).max() < 1e-5


@pytest.mark.parametrize("truncate", [None, 2.0, 3.0])
def test_render_truncation_matches_reference(truncate):
    rng = np.random.default_rng(7)
    p = _random_params(rng, (2, 3), second=True)
    fast, ref = render_heatmaps(p, 64, truncate), render_heatmaps_reference(p, 64, truncate)
    assert np.abs(fast - ref).max() < 1e-5


def test_truncation_window_by_hand():
    p = np.array([[[20.3, 30.6, 2.0, 1.0], [0, 0, 1.0, 0.0]]], np.float32)
    hm = render_heatmaps(p, 64, 3.0)
    whole = render_heatmaps(p, 64, None)
    v, u = np.mgrid[0:64, 0:64]
    inside = (np.abs(u - 20.3) <= 6.0) & (np.abs(v - 30.6) <= 6.0)  # +-3 sigma, sigma 2
    assert np.array_equal(hm[0][inside], whole[0][inside]) and np.all(hm[0][~inside] == 0)
    assert inside.sum() == 12 * 12  # columns 15..26, rows 25..36
    with pytest.raises(DwbenchError):
        render_heatmaps(p, 64, 0.0)


def test_render_direct_formula_one_pixel():
    p = np.array([[[10.3, 20.7, 2.0, 0.8], [30.0, 5.0, 3.0, 0.5]]], np.float32)
    hm = render_heatmaps(p, 48)
    u, v = 12, 19
    expect = 0.8 * np.exp(-((u - 10.3) ** 2 + (v - 20.7) ** 2) / 8) + 0.5 * np.exp(-((u - 30) ** 2 + (v - 5) ** 2) / 18)
    assert np.isclose(hm[0, v, u], expect, rtol=1e-5)


def test_render_independent_of_batch_shape():
    rng = np.random.default_rng(3)
    p = _random_params(rng, (6, 5))
    whole = render_heatmaps(p, 64)
    parts = np.stack([render_heatmaps(p[i, j], 64) for i in range(6) for j in range(5)]).reshape(whole.shape)
    assert np.array_equal(whole.view(np.uint32), parts.view(np.uint32))


def test_to_float16_same_bits_as_numpy():
    x = np.random.default_rng(4).standard_normal((5, 17, 8, 8)).astype(np.float32) * 10
    x[0, 0, 0, :4] = [1e-8, 6e-8, 7e-5, 65519.0]
    assert np.array_equal(to_float16(x).view(np.uint16), x.astype(np.float16).view(np.uint16))


def test_decode_recovers_subpixel_centres():
    rng = np.random.default_rng(5)
    p = np.zeros((200, 1, 2, 4), np.float32)
    p[:, 0, 0, :2] = rng.uniform(3, 60, (200, 2))
    p[:, 0, 0, 2:] = [2.0, 1.0]
    hm = render_heatmaps(p, 64)
    coords, maxval = decode_heatmaps(hm)
    assert np.abs(coords[:, 0] - p[:, 0, 0, :2]).max() < 0.05
    assert np.allclose(maxval[:, 0], hm.reshape(200, -1).max(-1))
    coords16, _ = decode_heatmaps(to_float16(hm))
    assert np.abs(coords16[:, 0] - p[:, 0, 0, :2]).max() < 0.05


def test_decode_border_and_flat_maps():
    hm = np.zeros((2, 16, 16), np.float32)
    hm[0, 0, 15] = 1.0
    coords, maxval = decode_heatmaps(hm)
    assert np.allclose(coords[0], [15, 0]) and maxval[0] == 1.0
    assert np.all(np.isfinite(coords[1])) and maxval[1] == 0.0


def test_bad_shapes_raise():
    with pytest.raises(DwbenchError):
        render_heatmaps(np.zeros((17, 4)), 64)
    with pytest.raises(DwbenchError):
        heatmap_params(np.zeros((17, 3, 4)), np.zeros((2, 3)), 2.0)
    with pytest.raises(DwbenchError):
        crop_boxes(np.zeros((17, 3)))
