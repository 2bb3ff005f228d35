"""Deformable convolution vs a direct evaluation of the DCN v1 formula (Python loops, manual bilinear)."""

from __future__ import annotations

import math

import pytest
import torch

from dwbench.errors import DwbenchError
from dwbench.methods.densewarper.deform import deform_conv2d, deform_conv2d_reference


def _bilinear_zero(img, py, px):
    """Manual DCN v1 bilinear read of a 2-D tensor at (py, px), each neighbour outside counting 0."""
    H, W = img.shape
    # py, px may be 0-d tensors carrying gradients; only the neighbour choice is detached.
    y0, x0 = math.floor(float(torch.as_tensor(py).detach())), math.floor(float(torch.as_tensor(px).detach()))
    val = img.new_zeros(())
    for yy, wy in ((y0, 1 - (py - y0)), (y0 + 1, py - y0)):
        for xx, wx in ((x0, 1 - (px - x0)), (x0 + 1, px - x0)):
            if 0 <= yy < H and 0 <= xx < W:
                val = val + wy * wx * img[yy, xx]
    return val


def _direct(x, offset, weight, dil, pad, dg):
    """sum_{c,i,j} W[o,c,i,j] * x_c(h - pad + i*dil + dy, w - pad + j*dil + dx), looped."""
    B, C, H, W = x.shape
    Co, _, kh, kw = weight.shape
    Ho, Wo = offset.shape[2:]
    out = torch.zeros(B, Co, Ho, Wo, dtype=x.dtype)
    cpg = C // dg
    for b in range(B):
        for h in range(Ho):
            for w in range(Wo):
                cols = [[None] * (kh * kw) for _ in range(C)]
                for c in range(C):
                    g = c // cpg
                    for i in range(kh):
                        for j in range(kw):
                            k = i * kw + j
                            dy = offset[b, g * 2 * kh * kw + 2 * k, h, w]
                            dx = offset[b, g * 2 * kh * kw + 2 * k + 1, h, w]
                            cols[c][k] = _bilinear_zero(x[b, c], h - pad + i * dil + dy, w - pad + j * dil + dx)
                out[b, :, h, w] = weight.reshape(Co, -1) @ torch.stack([v for row in cols for v in row])
    return out


def _inputs(seed, B=1, C=2, H=5, W=6, dg=2, dil=2, pad=2, Co=3, scale=2.5, dtype=torch.float64):
    g = torch.Generator().manual_seed(seed)
    x = torch.randn(B, C, H, W, generator=g, dtype=dtype)
    Ho, Wo = H + 2 * pad - 2 * dil, W + 2 * pad - 2 * dil
    # Offsets large enough that many taps fall outside the image or straddle its border.
    off = scale * torch.randn(B, dg * 18, Ho, Wo, generator=g, dtype=dtype)
    wt = torch.randn(Co, C, 3, 3, generator=g, dtype=dtype)
    return x, off, wt


@pytest.mark.parametrize("seed,dg,dil,pad", [(0, 2, 2, 2), (1, 1, 1, 0), (2, 2, 3, 1)])
def test_matches_direct_formula(seed, dg, dil, pad):
    x, off, wt = _inputs(seed, dg=dg, dil=dil, pad=pad, W=6 if dil < 3 else 8, H=5 if dil < 3 else 7)
    want = _direct(x, off, wt, dil, pad, dg)
    ref = deform_conv2d_reference(x, off, wt, dilation=dil, padding=pad, deformable_groups=dg)
    fast = deform_conv2d(x, off, wt, dilation=dil, padding=pad, deformable_groups=dg)
    torch.testing.assert_close(ref, want, atol=1e-10, rtol=1e-10)
    torch.testing.assert_close(fast, want, atol=1e-10, rtol=1e-10)


def test_zero_offset_is_plain_conv():
    x, off, wt = _inputs(3, B=2, C=4, H=9, W=9, dg=4, dil=3, pad=3, Co=4)
    off.zero_()
    want = torch.nn.functional.conv2d(x, wt, padding=3, dilation=3)
    torch.testing.assert_close(deform_conv2d(x, off, wt, dilation=3, padding=3, deformable_groups=4), want)


def test_gradients_match_direct_formula():
    x, off, wt = _inputs(4, H=4, W=5, dil=1, pad=1)
    # Keep every tap away from integer positions, where the bilinear derivative w.r.t. offsets jumps.
    off = off.round() + 0.3 + 0.4 * torch.rand(off.shape, generator=torch.Generator().manual_seed(5),
                                                dtype=off.dtype)
    gy = torch.randn(1, 3, 4, 5, dtype=x.dtype, generator=torch.Generator().manual_seed(6))
    grads = []
    for fn in (lambda *a: _direct(*a, 1, 1, 2), lambda *a: deform_conv2d(*a, 1, 1, 2)):
        xs, os_, ws = (t.clone().requires_grad_(True) for t in (x, off, wt))
        (fn(xs, os_, ws) * gy).sum().backward()
        grads.append((xs.grad, os_.grad, ws.grad))
    for a, b in zip(*grads):
        torch.testing.assert_close(a, b, atol=1e-9, rtol=1e-9)


def test_gradcheck_fast():
    x, off, wt = _inputs(7, H=4, W=4, dil=1, pad=1, Co=2)
    off = off.round() + 0.25 + 0.5 * torch.rand(off.shape, generator=torch.Generator().manual_seed(8),
                                                 dtype=off.dtype)
    args = tuple(t.requires_grad_(True) for t in (x, off, wt))
    assert torch.autograd.gradcheck(lambda a, b, c: deform_conv2d(a, b, c, 1, 1, 2), args, eps=1e-6, atol=1e-5)


def test_fast_equals_reference_float32():
    x, off, wt = _inputs(9, B=3, C=17, H=32, W=32, dg=17, dil=6, pad=6, Co=17, dtype=torch.float32)
    a = deform_conv2d_reference(x, off, wt, dilation=6, padding=6, deformable_groups=17)
    b = deform_conv2d(x, off, wt, dilation=6, padding=6, deformable_groups=17)
    assert (a - b).abs().max() < 1e-5 * max(1.0, a.abs().max().item())


def test_bad_shapes_raise():
    x, off, wt = _inputs(0)
    with pytest.raises(DwbenchError):
        deform_conv2d(x, off[:, :-1], wt, dilation=2, padding=2, deformable_groups=2)
    with pytest.raises(DwbenchError):
        deform_conv2d(x, off, wt, dilation=2, padding=2, deformable_groups=3)
