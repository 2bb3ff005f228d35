"""Deformable convolution (DCN v1, no modulation, no bias, stride 1) in pure PyTorch.

torchvision's ``deform_conv2d`` does not work on this CPU build, so sampling goes through
``F.grid_sample`` (bilinear, zero padding, ``align_corners=True``), which reproduces the DCN v1 kernel
exactly (reference-implementation.md §4): a tap that lands at pixel-index position ``(p_y, p_x)`` reads
the bilinear mix of its four integer neighbours, each neighbour outside the image counting as 0.

Conventions (mmdetection DCN v1):

* ``offset`` (B, dg*2*kh*kw, H_out, W_out): for deformable group ``g`` and tap ``k = i*kw + j``
  (row ``i``, column ``j``), channel ``g*2*kh*kw + 2k`` is ``dy`` and ``+1`` is ``dx``, in input px;
* group ``g`` owns input channels ``[g*C/dg, (g+1)*C/dg)``;
* tap ``(i, j)`` of output pixel ``(h, w)`` samples ``(h - pad + i*dil + dy, w - pad + j*dil + dx)``.

Two versions with identical results: :func:`deform_conv2d_reference` (one ``grid_sample`` per tap, the
recipe of the official code's digest) and :func:`deform_conv2d` (all taps in one ``grid_sample``, the
weight applied as one matmul). :func:`sample_taps` is that fast sampler on its own (taps of several
kernels may be concatenated along its tap axis).
"""

from __future__ import annotations

import torch
import torch.nn.functional as F

from ...errors import DwbenchError


def _check(x: torch.Tensor, offset: torch.Tensor, weight: torch.Tensor, dilation: int, padding: int,
           deformable_groups: int) -> tuple[int, int]:
    if x.dim() != 4 or weight.dim() != 4 or offset.dim() != 4:
        raise DwbenchError(f"deform_conv2d: x, offset, weight must be 4-D, got {tuple(x.shape)}, "
                           f"{tuple(offset.shape)}, {tuple(weight.shape)}")
    B, C, H, W = x.shape
    _, c_w, kh, kw = weight.shape
    dg = deformable_groups
    if c_w != C or C % dg:
        raise DwbenchError(f"deform_conv2d: weight expects {c_w} input channels, x has {C} "
                           f"(must be divisible by deformable_groups={dg})")
    Ho = H + 2 * padding - dilation * (kh - 1)
    Wo = W + 2 * padding - dilation * (kw - 1)
    if offset.shape != (B, dg * 2 * kh * kw, Ho, Wo):
        raise DwbenchError(f"deform_conv2d: offset must be {(B, dg * 2 * kh * kw, Ho, Wo)}, "
                           f"got {tuple(offset.shape)}")
    return Ho, Wo


def tap_base(kh: int, kw: int, Ho: int, Wo: int, dilation: int, padding: int,
             device=None, dtype=torch.float32) -> torch.Tensor:
    """Undeformed tap positions ``(kh*kw, Ho, Wo, 2)`` as ``(p_y, p_x)`` input px (pixel centres at integers)."""
    i, j = torch.meshgrid(torch.arange(kh, device=device, dtype=dtype),
                          torch.arange(kw, device=device, dtype=dtype), indexing="ij")
    h, w = torch.meshgrid(torch.arange(Ho, device=device, dtype=dtype),
                          torch.arange(Wo, device=device, dtype=dtype), indexing="ij")
    py = h - padding + dilation * i.reshape(-1, 1, 1)
    px = w - padding + dilation * j.reshape(-1, 1, 1)
    return torch.stack([py, px], dim=-1)


def deform_conv2d_reference(x: torch.Tensor, offset: torch.Tensor, weight: torch.Tensor, dilation: int = 1,
                            padding: int = 0, deformable_groups: int = 1) -> torch.Tensor:
    """Deformable convolution, straightforward version: one ``grid_sample`` per tap.

    Args:
        x: (B, C, H, W) input.
        offset: (B, dg*2*kh*kw, H_out, W_out) tap offsets in input px, ``(dy, dx)`` pairs (module doc).
        weight: (C_out, C, kh, kw).
        dilation, padding: as in ``nn.Conv2d`` (stride 1).
        deformable_groups: dg, number of independent offset fields.

    Returns:
        (B, C_out, H_out, W_out).
    """
    Ho, Wo = _check(x, offset, weight, dilation, padding, deformable_groups)
    B, C, H, W = x.shape
    kh, kw = weight.shape[2:]
    dg = deformable_groups
    xg = x.reshape(B * dg, C // dg, H, W)
    off = offset.reshape(B * dg, kh * kw, 2, Ho, Wo)
    base = tap_base(kh, kw, Ho, Wo, dilation, padding, x.device, x.dtype)
    cols = []
    for k in range(kh * kw):
        py = base[k, ..., 0] + off[:, k, 0]
        px = base[k, ..., 1] + off[:, k, 1]
        grid = torch.stack([2 * px / max(W - 1, 1) - 1, 2 * py / max(H - 1, 1) - 1], dim=-1)
        s = F.grid_sample(xg, grid, mode="bilinear", padding_mode="zeros", align_corners=True)
        cols.append(s.reshape(B, C, Ho, Wo))
    taps = torch.stack(cols, dim=2)  # (B, C, kh*kw, Ho, Wo)
    return torch.einsum("ock,bckhw->bohw", weight.reshape(weight.shape[0], C, kh * kw), taps)


def sample_taps(x: torch.Tensor, offset: torch.Tensor, base: torch.Tensor) -> torch.Tensor:
    """Bilinear samples of ``x`` at ``base + offset`` for many taps in ONE ``grid_sample`` call.

    Args:
        x: (B, C, H, W) input; channel ``c`` belongs to deformable group ``c // (C / G)``.
        offset: (B, G, T, 2, Ho, Wo) ``(dy, dx)`` offsets in input px for G groups and T taps (the taps
            of several kernels/dilations may be concatenated along T).
        base: (T, Ho, Wo, 2) undeformed ``(p_y, p_x)`` positions in input px (see :func:`tap_base`).

    Returns:
        (B, C, T, Ho, Wo) samples (0 outside the image, bilinear with zero padding inside).
    """
    B, C, H, W = x.shape
    G, T, _, Ho, Wo = offset.shape[1:]
    # Normalised align_corners=True coordinates: scale and shift folded into one multiply-add per
    # element; grid laid out (B*G, T*Ho, Wo, 2) so one call covers every tap.
    scale = x.new_tensor([2.0 / max(W - 1, 1), 2.0 / max(H - 1, 1)])
    base_n = base.flip(-1) * scale - 1.0  # (T, Ho, Wo, 2) as (x_n, y_n)
    grid = torch.addcmul(base_n, offset.flip(3).permute(0, 1, 2, 4, 5, 3), scale)
    grid = grid.reshape(B * G, T * Ho, Wo, 2)
    s = F.grid_sample(x.reshape(B * G, C // G, H, W), grid, mode="bilinear", padding_mode="zeros",
                      align_corners=True)
    return s.reshape(B, C, T, Ho, Wo)


def deform_conv2d(x: torch.Tensor, offset: torch.Tensor, weight: torch.Tensor, dilation: int = 1,
                  padding: int = 0, deformable_groups: int = 1) -> torch.Tensor:
    """Deformable convolution, fast version: every tap in one ``grid_sample``, weight as one matmul.

    Same arguments, shapes and result as :func:`deform_conv2d_reference`.
    """
    Ho, Wo = _check(x, offset, weight, dilation, padding, deformable_groups)
    B, C, H, W = x.shape
    kh, kw = weight.shape[2:]
    dg = deformable_groups
    base = tap_base(kh, kw, Ho, Wo, dilation, padding, x.device, x.dtype)
    cols = sample_taps(x, offset.reshape(B, dg, kh * kw, 2, Ho, Wo), base)  # (B, C, K, Ho, Wo)
    out = weight.reshape(weight.shape[0], C * kh * kw) @ cols.reshape(B, C * kh * kw, Ho * Wo)
    return out.reshape(B, -1, Ho, Wo)
