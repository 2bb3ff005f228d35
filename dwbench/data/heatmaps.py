"""Gaussian joint heatmaps: crops, two-mode render parameters, a separable renderer and a decoder.

A heatmap of joint j in view v at frame t is the sum of (at most) two isotropic Gaussian modes in heatmap
pixels (pixel centres at integers, ``u`` right, ``v`` down)::

    H(u, v) = sum_m  amp_m * exp(-((u - x_m)^2 + (v - y_m)^2) / (2 sigma_m^2))

A mode is ``[x, y, sigma, amp]``. The modes live in the *original image* as ``[x_px, y_px, sigma_scale, amp]``
(:attr:`dwbench.data.sequence.Source2D.modes`) and are mapped to heatmap pixels through the crop affine
(:func:`heatmap_params`). Like the official DenseWarper / SimpleBaseline target generator, each mode is cut to
the square window ``|u - x| <= t * sigma, |v - y| <= t * sigma`` (``truncate`` t, default 3, the generator's
``tmp_size = 3 * sigma``); unlike it, the centre is sub-pixel (it rounds the centre to the nearest heatmap pixel),
so :func:`decode_heatmaps` recovers sub-pixel centres. The cut is what keeps dense stores small: beyond 3 sigma a
float16 Gaussian is a long tail of tiny non-zero values that no fast codec compresses (measured: 14.5 KiB per
17-joint 64x64 frame-view untruncated vs 6.4 KiB at 3 sigma, Blosc LZ4). ``truncate=None`` renders the whole
Gaussian (stores written before the option: they carry no ``heatmap_truncate`` attribute).
"""

from __future__ import annotations

from typing import TYPE_CHECKING

import numpy as np

from ..errors import DwbenchError
from ..geometry.camera import apply_affine, crop_affine
from .prepare_spec import DEFAULT_TRUNCATE

if TYPE_CHECKING:  # torch is imported where it is used: reading a params store should not pay for it
    import torch


# Side of a crop box in units of the joints' larger extent (the official code's 1.25).
CROP_PADDING = 1.25
# Heatmap side px at which the official decoder constants are given (they scale with the size here).
OFFICIAL_SIZE = 96


def default_sigma(heatmap_size: int) -> float:
    """Base Gaussian sigma in heatmap px: 2 at 64 px, 3 at 96 px (SimpleBaseline / DenseWarper), i.e. size / 32."""
    return float(heatmap_size) / 32.0


def crop_boxes(keypoints: np.ndarray, padding: float = CROP_PADDING, min_side_px: float = 16.0,
               seen: np.ndarray | None = None) -> tuple[np.ndarray, np.ndarray]:
    """Square crop box around each pose's 2D joints.

    Args:
        keypoints: (*, J, 2) px in the original image (e.g. (V, T, J, 2)).
        padding: side = ``padding * max(width, height)`` of the joints' bounding box.
        min_side_px: lower bound of the side, so that a degenerate pose (all joints at one point) still has a
            finite crop.
        seen: optional (*, J) bool, the joints the box is fitted to (a missed detection's placeholder position is
            not one); a pose with none seen is fitted to all its joints.

    Returns:
        centres (*, 2) px (the bounding box centre) and sides (*,) px.
    """
    kp = np.asarray(keypoints, dtype=np.float64)
    if kp.ndim < 2 or kp.shape[-1] != 2:
        raise DwbenchError(f"crop_boxes: keypoints must be (*, J, 2), got {kp.shape}")
    if seen is not None:
        use = np.asarray(seen, dtype=bool)
        use = (use | ~use.any(axis=-1, keepdims=True))[..., None]
        lo, hi = np.where(use, kp, np.inf).min(axis=-2), np.where(use, kp, -np.inf).max(axis=-2)
    else:
        lo, hi = kp.min(axis=-2), kp.max(axis=-2)
    centres = (lo + hi) / 2.0
    sides = np.maximum(padding * (hi - lo).max(axis=-1), min_side_px)
    return centres, sides


def heatmap_affines(centres: np.ndarray, sides: np.ndarray, heatmap_size: int) -> np.ndarray:
    """Image px -> heatmap px affines (*, 2, 3) of square boxes (centres (*, 2) px, sides (*,) px)."""
    return crop_affine(centres, sides, heatmap_size)


def gt_modes(keypoints: np.ndarray) -> np.ndarray:
    """One clean mode per joint: keypoints (*, J, 2) px -> modes (*, J, 2, 4) ``[x, y, 1, 1]`` and an empty
    second mode ``[x, y, 1, 0]``."""
    kp = np.asarray(keypoints, dtype=np.float32)
    modes = np.ones(kp.shape[:-1] + (2, 4), dtype=np.float32)
    modes[..., :, :2] = kp[..., None, :]
    modes[..., 1, 3] = 0.0
    return modes


def heatmap_params(modes: np.ndarray, affine: np.ndarray, sigma: float) -> np.ndarray:
    """Modes in the image -> render parameters in heatmap px.

    Args:
        modes: (*, J, 2, 4) ``[x_px, y_px, sigma_scale, amp]`` in the original image.
        affine: (*, 2, 3) image px -> heatmap px of each crop (broadcast over J and the modes).
        sigma: base sigma in heatmap px (:func:`default_sigma`).

    Returns:
        (*, J, 2, 4) float32 ``[x, y, sigma, amp]`` in heatmap px with ``sigma = sigma * sigma_scale``.
    """
    modes = np.asarray(modes, dtype=np.float64)
    if modes.ndim < 3 or modes.shape[-2:] != (2, 4):
        raise DwbenchError(f"heatmap_params: modes must be (*, J, 2, 4), got {modes.shape}")
    affine = np.asarray(affine, dtype=np.float64)
    lead = modes.shape[:-3]
    J = modes.shape[-3]
    xy = apply_affine(affine, modes[..., :2].reshape(lead + (J * 2, 2))).reshape(lead + (J, 2, 2))
    out = np.empty(modes.shape, dtype=np.float32)
    out[..., :2] = xy
    out[..., 2] = sigma * modes[..., 2]
    out[..., 3] = modes[..., 3]
    return out


def _axis_gaussians(centre: np.ndarray, sigma: np.ndarray, size: int, truncate: float | None) -> np.ndarray:
    """(*,) centres and sigmas -> (*, size) float32 ``exp(-(k - centre)^2 / (2 sigma^2))``, k = 0..size-1, zero
    where ``|k - centre| > truncate * sigma``. The product of two cut axes is the square window of the 2-D cut."""
    return _axis_gaussians_at(centre, sigma, np.arange(size, dtype=np.float32), truncate)


def _axis_gaussians_at(centre: np.ndarray, sigma: np.ndarray, k: np.ndarray, truncate: float | None) -> np.ndarray:
    """:func:`_axis_gaussians` at float32 pixel indices ``k`` (n,) or (*, n): the same float32 operations element
    by element, so a patch of a heatmap (:func:`_decode_local`) has the bits of the whole render."""
    d = k - centre[..., None]
    g = np.exp(d * d * (-0.5 / (sigma[..., None] * sigma[..., None])))
    if truncate is not None:
        g *= np.abs(d) <= np.float32(truncate) * sigma[..., None]  # (a multiply: faster than masked assignment)
    return g


def check_truncate(truncate: float | None) -> float | None:
    """``truncate`` as a float (None stays None); a non-positive or non-finite value is a DwbenchError."""
    if truncate is None:
        return None
    t = float(truncate)
    if not np.isfinite(t) or t <= 0:
        raise DwbenchError(f"heatmap truncation must be a positive number of sigmas (or none), got {truncate!r}")
    return t


def render_heatmaps(params: np.ndarray, size: int, truncate: float | None = DEFAULT_TRUNCATE) -> np.ndarray:
    """Render two-mode Gaussian heatmaps, separably (an outer product of two 1-D Gaussians per mode).

    Args:
        params: (*, J, 2, 4) ``[x, y, sigma, amp]`` in heatmap px (sigma > 0).
        size: H = W in px.
        truncate: each mode is zero outside its square window of half-width ``truncate * sigma`` px (None: the
            whole Gaussian).

    Returns:
        (*, J, size, size) float32. Deterministic elementwise arithmetic (no BLAS), so the same parameters give
        the same bits whatever the batch shape: the ``params`` store mode relies on it.
    """
    p = np.asarray(params, dtype=np.float32)
    if p.ndim < 3 or p.shape[-2:] != (2, 4):
        raise DwbenchError(f"render_heatmaps: params must be (*, J, 2, 4), got {p.shape}")
    truncate = check_truncate(truncate)
    sig = np.maximum(p[..., 2], np.float32(1e-3))
    gx = _axis_gaussians(p[..., 0], sig, size, truncate)          # (*, J, 2, W)
    gy = _axis_gaussians(p[..., 1], sig, size, truncate)          # (*, J, 2, H)
    gy *= p[..., 3, None]                               # amplitude on the short axis: W times fewer multiplies
    out = gy[..., 0, :, None] * gx[..., 0, None, :]
    # Skipping an all-zero second mode is exact: x + 0 * finite == x for the non-negative maps here.
    if np.any(p[..., 1, 3] != 0):
        out += gy[..., 1, :, None] * gx[..., 1, None, :]
    return out


def to_float16(hm: np.ndarray) -> np.ndarray:
    """Cast heatmaps (any shape) to float16, round to nearest even (the same bits as ``astype(np.float16)``).

    Goes through torch because numpy's float16 cast has no vectorised path on these machines (~200x slower
    measured), and it dominates writing dense stores otherwise.
    """
    import torch  # imported here: the reader of a params store should not pay torch's import on open

    x = torch.from_numpy(np.ascontiguousarray(hm, dtype=np.float32))
    n = torch.get_num_threads()
    if n == 1:
        return x.to(torch.float16).numpy()
    # One thread: a memory-bound cast gains nothing from a second core, and on a busy machine torch's thread
    # pool made it ~4x slower (measured).
    torch.set_num_threads(1)
    try:
        return x.to(torch.float16).numpy()
    finally:
        torch.set_num_threads(n)


def render_heatmaps_reference(params: np.ndarray, size: int,
                              truncate: float | None = DEFAULT_TRUNCATE) -> np.ndarray:
    """Straightforward full-grid version of :func:`render_heatmaps` (float64 maths, float32 out), for tests and
    the benchmark. params (*, J, 2, 4) heatmap px -> (*, J, size, size)."""
    truncate = check_truncate(truncate)
    p = np.asarray(params, dtype=np.float64)
    v, u = np.meshgrid(np.arange(size, dtype=np.float64), np.arange(size, dtype=np.float64), indexing="ij")
    out = np.zeros(p.shape[:-2] + (size, size))
    for m in range(2):
        x, y, s, a = (p[..., m, i][..., None, None] for i in range(4))
        s = np.maximum(s, 1e-3)
        g = a * np.exp(-((u - x) ** 2 + (v - y) ** 2) / (2 * s ** 2))
        if truncate is not None:
            g = np.where((np.abs(u - x) <= truncate * s) & (np.abs(v - y) <= truncate * s), g, 0.0)
        out += g
    return out.astype(np.float32)


def decode_heatmaps(hm: np.ndarray) -> tuple[np.ndarray, np.ndarray]:
    """Argmax of each heatmap with sub-pixel refinement.

    Refinement: along each axis a parabola through the *logarithm* of the maximum and its two neighbours,
    which is exact for a Gaussian (``log`` of a Gaussian is a parabola), clamped to +-0.5 px. Where a neighbour
    is not positive (a float16 map that underflowed, a flat map) or the maximum lies on the border, that axis
    keeps the integer argmax.

    Args:
        hm: (*, J, H, W) heatmaps.

    Returns:
        coords (*, J, 2) float32 ``(x, y)`` heatmap px, and maxval (*, J) float32 (the maximum pixel value).
    """
    hm = np.asarray(hm, dtype=np.float32)
    if hm.ndim < 3:
        raise DwbenchError(f"decode_heatmaps: heatmaps must be (*, J, H, W), got {hm.shape}")
    H, W = hm.shape[-2:]
    flat = hm.reshape(hm.shape[:-2] + (H * W,))
    idx = flat.argmax(axis=-1)
    maxval = np.take_along_axis(flat, idx[..., None], axis=-1)[..., 0]
    iy, ix = np.divmod(idx, W)

    def offset(c: np.ndarray, n: int, step: int) -> np.ndarray:
        inside = (c > 0) & (c < n - 1)
        lo = np.take_along_axis(flat, np.where(inside, idx - step, idx)[..., None], axis=-1)[..., 0]
        hi = np.take_along_axis(flat, np.where(inside, idx + step, idx)[..., None], axis=-1)[..., 0]
        ok = inside & (lo > 0) & (hi > 0) & (maxval > 0)
        with np.errstate(divide="ignore", invalid="ignore"):
            l0, l1, l2 = np.log(np.where(ok, lo, 1.0)), np.log(np.where(ok, maxval, 1.0)), np.log(np.where(ok, hi, 1.0))
            denom = l0 - 2 * l1 + l2
            off = np.where(ok & (denom < 0), 0.5 * (l0 - l2) / np.where(denom < 0, denom, -1.0), 0.0)
        return np.clip(off, -0.5, 0.5)

    x = ix + offset(ix, W, 1)
    y = iy + offset(iy, H, W)
    return np.stack([x, y], axis=-1).astype(np.float32), maxval.astype(np.float32)


# -- derived joints' maps (a midpoint of two joints: BlazePose's pelvis, an imported COCO model's) ----------

def midpoint_distribution(p: np.ndarray, q: np.ndarray) -> np.ndarray:
    """Distribution of the midpoint of two independent points with distributions ``p``, ``q`` (*, H, W) on the
    pixel grid: the convolution (the distribution of their sum, on the doubled grid), binned back to (*, H, W)
    with a tent (sum index s -> midpoint s / 2, odd s split half-half between its neighbours), so its mean is
    exactly the mean of the two means (up to mass beyond the grid's edge). Float32 (round-off ~1e-7 of the peak;
    the FFT 2.7x faster than in float64 here), sums to 1."""
    import scipy.fft

    H, W = np.shape(p)[-2:]
    shape = (2 * H, 2 * W)
    fp = scipy.fft.rfft2(np.asarray(p, np.float32), shape)
    fq = scipy.fft.rfft2(np.asarray(q, np.float32), shape)
    c = scipy.fft.irfft2(fp * fq, shape)[..., :2 * H - 1, :2 * W - 1]
    c = np.maximum(c, np.float32(0))                           # FFT round-off below zero
    c = _tent_bin(c, -2)
    c = _tent_bin(c, -1)
    return c / np.maximum(c.sum(axis=(-2, -1), keepdims=True), np.float32(1e-30))


def _tent_bin(c: np.ndarray, axis: int) -> np.ndarray:
    """Sum-grid index s (2n - 1 values along ``axis``) -> midpoint grid (n values): ``b[z] = c[2z] +
    (c[2z - 1] + c[2z + 1]) / 2``."""
    c = np.moveaxis(c, axis, -1)
    even, odd = c[..., 0::2], c[..., 1::2]                     # n and n - 1 values
    b = even.copy()
    half = np.float32(0.5) * odd
    b[..., 1:] += half
    b[..., :-1] += half
    return np.moveaxis(b, -1, axis)


# -- the decoder every heatmap method and the synthetic detector share ---------------------------

def soft_argmax_windowed(hm: "torch.Tensor", temperature: float = 0.05, radius: float | None = None,
                         min_peak: float = 0.01) -> tuple["torch.Tensor", "torch.Tensor"]:
    """Windowed soft-argmax: softmax(hm / T) restricted to a disc around the hard argmax.

    Args:
        hm: (*, J, H, W) heatmaps (un-normalised).
        temperature: T of the softmax (official 0.05).
        radius: window radius in heatmap px (default 7.5 * W / 96, the official 15-px-wide window scaled).
        min_peak: channels whose max is <= this decode to (0, 0) (official 0.01).

    Returns:
        coords (*, J, 2) as (x, y) heatmap px (pixel centres at integers), differentiable w.r.t. ``hm``;
        maxval (*, J) the peak value.
    """
    if hm.dim() < 3:
        raise DwbenchError(f"soft_argmax_windowed: hm must be (*, J, H, W), got {tuple(hm.shape)}")
    H, W = hm.shape[-2:]
    dy, dx = disc_offsets(W, radius, hm.device)
    flat = hm.flatten(-2)
    maxval, arg = flat.max(-1)
    py, px = (arg // W)[..., None] + dy, (arg % W)[..., None] + dx       # (*, J, K) window pixels
    inside = (py >= 0) & (py < H) & (px >= 0) & (px < W)
    vals = flat.gather(-1, (py.clamp(0, H - 1) * W + px.clamp(0, W - 1)))
    coords = window_softargmax(vals, inside, px, py, maxval, temperature, min_peak)
    return coords, maxval


def disc_offsets(width: int, radius: float | None = None, device=None):
    """(dy, dx) (K,) int64 torch offsets of the soft-argmax window: the disc of ``radius`` heatmap px (default
    7.5 * width / 96, the official 15-px window scaled), row-major."""
    import torch

    r = 7.5 * width / OFFICIAL_SIZE if radius is None else float(radius)
    R = int(r)
    d = torch.arange(-R, R + 1, device=device)
    dy, dx = d.repeat_interleave(len(d)), d.repeat(len(d))
    disc = dx * dx + dy * dy <= r * r
    return dy[disc], dx[disc]


def window_softargmax(vals, inside, px, py, maxval, temperature: float = 0.05, min_peak: float = 0.01):
    """The soft-argmax of the window pixels: ``vals`` (*, K) heatmap values at pixels ``(px, py)`` (*, K), of
    which ``inside`` (*, K) lie in the map, ``maxval`` (*,) the map's max -> (x, y) (*, 2) heatmap px.

    Softmax over the window's pixels inside the map (only they are read: ~80 of H*W at 64 px); subtracting the
    max keeps exp() finite at T = 0.05. Channels whose max is <= ``min_peak`` decode to (0, 0)."""
    import torch

    e = torch.exp((vals - maxval.detach()[..., None]) / temperature) * inside
    p = e / e.sum(-1, keepdim=True)
    coords = torch.stack([(p * px.to(vals.dtype)).sum(-1), (p * py.to(vals.dtype)).sum(-1)], dim=-1)
    return torch.where((maxval > min_peak)[..., None], coords, torch.zeros_like(coords))


def _decode_local(p: np.ndarray, size: int, truncate: float | None):
    """Decode heatmaps (N, 2, 4) from two patches around the modes' centres instead of the whole map.

    The values on the patches are computed exactly as :func:`render_heatmaps` computes them (then rounded to
    float16); the result is certified equal to the whole-map decode when (a) no pixel outside the patches can
    reach the patches' maximum (each mode is bounded there by its Gaussian at the patch edge) and (b) the
    soft-argmax window around the maximum lies inside the patches. Returns coords (N, 2), peak (N,) and the
    certified mask (N,); uncertified rows are left for the whole-map decode. One function: the render, the
    bounds and the certificate share every intermediate array of this hot path (prepare's decode).
    """
    import torch

    N = len(p)
    dy, dx = disc_offsets(size)
    R = int(max(dy.abs().max(), dx.abs().max())) + 2
    span = np.arange(-R, R + 1)
    sig = np.maximum(p[..., 2], np.float32(1e-3))                               # (N, 2)
    cx = np.clip(np.rint(p[..., 0]), 0, size - 1).astype(np.int64)              # (N, 2) patch centres
    cy = np.clip(np.rint(p[..., 1]), 0, size - 1).astype(np.int64)
    # patch pixel coordinates of both patches: (N, 2 patches, n) per axis
    kx, ky = cx[..., None] + span, cy[..., None] + span
    ok_x, ok_y = (kx >= 0) & (kx < size), (ky >= 0) & (ky < size)
    kxc, kyc = np.clip(kx, 0, size - 1), np.clip(ky, 0, size - 1)
    # each mode's axis factors at each patch's pixels: (N, patch, mode, n)
    gx = _axis_gaussians_at(p[:, None, :, 0], sig[:, None, :], kxc[:, :, None, :].astype(np.float32), truncate)
    gy = _axis_gaussians_at(p[:, None, :, 1], sig[:, None, :], kyc[:, :, None, :].astype(np.float32), truncate)
    gy *= p[:, None, :, 3, None]
    vals = gy[:, :, 0, :, None] * gx[:, :, 0, None, :]                          # (N, patch, n, n)
    if np.any(p[:, 1, 3] != 0):
        vals += gy[:, :, 1, :, None] * gx[:, :, 1, None, :]
    vals = to_float16(vals).astype(np.float32)
    vals[~(ok_y[:, :, :, None] & ok_x[:, :, None, :])] = -np.inf               # patch pixels off the map
    n = 2 * R + 1
    # the first maximum in row-major order, as argmax over the whole map picks it: a patch's own order is
    # row-major, so take each patch's first maximum, then the larger (on a tie, the one first in the map)
    first = vals.reshape(N, 2, n * n).argmax(-1)                                 # (N, 2)
    best = np.take_along_axis(vals.reshape(N, 2, n * n), first[..., None], -1)[..., 0]
    fy, fx = np.divmod(first, n)
    fidx = (cy - R + fy) * size + (cx - R + fx)                                  # (N, 2) flat index in the map
    pick = np.where(best[:, 1] > best[:, 0], 1, np.where((best[:, 1] == best[:, 0]) & (fidx[:, 1] < fidx[:, 0]),
                                                           1, 0))
    peak = np.take_along_axis(best, pick[:, None], 1)[:, 0]
    arg = np.take_along_axis(fidx, pick[:, None], 1)[:, 0]
    # (a) nothing outside the patches reaches the peak: outside a patch a mode is below its edge value
    edge = np.float32(R) + np.float32(0.5)
    bound = (p[:, :, 3] * np.exp(-0.5 * (edge / sig) ** 2)
             * (1.0 if truncate is None else (edge <= truncate * sig))).sum(-1)
    ok = bound * (1 + 2.0 ** -9) < peak * (1 - 2.0 ** -9)
    # (b) the window around the peak lies inside a patch (or outside the map)
    ay, ax = np.divmod(arg.astype(np.int32), np.int32(size))
    wy = ay[:, None] + dy.numpy().astype(np.int32)                               # (N, K)
    wx = ax[:, None] + dx.numpy().astype(np.int32)
    in_map = (wy >= 0) & (wy < size) & (wx >= 0) & (wx < size)
    cy32, cx32 = cy.astype(np.int32), cx.astype(np.int32)
    in0 = (np.abs(wy - cy32[:, :1]) <= R) & (np.abs(wx - cx32[:, :1]) <= R)
    in1 = (np.abs(wy - cy32[:, 1:]) <= R) & (np.abs(wx - cx32[:, 1:]) <= R)
    ok &= np.all(~in_map | in0 | in1, axis=-1)
    # window values from the patches: patch 0 where it holds the pixel, else patch 1
    which = np.where(in0, 0, 1).astype(np.int32)
    rows = np.clip(wy - np.where(in0, cy32[:, :1], cy32[:, 1:]) + R, 0, 2 * R)
    cols = np.clip(wx - np.where(in0, cx32[:, :1], cx32[:, 1:]) + R, 0, 2 * R)
    wv = vals.reshape(N, -1)[np.arange(N, dtype=np.int32)[:, None], (which * n + rows) * n + cols]
    coords = window_softargmax(torch.from_numpy(wv), torch.from_numpy(in_map),
                               torch.from_numpy(wx.astype(np.float32)), torch.from_numpy(wy.astype(np.float32)),
                               torch.from_numpy(peak.astype(np.float32)))
    return coords.numpy(), peak.astype(np.float32), ok


def decode_store_heatmaps(params: np.ndarray, size: int, truncate: float | None = DEFAULT_TRUNCATE,
                          chunk: int = 256) -> tuple[np.ndarray, np.ndarray]:
    """Decode heatmaps exactly as a store hands them out: render ``params`` (*, J, 2, 4) heatmap px, round to
    float16 (what both store modes return), windowed soft-argmax. Computed on patches around the modes
    (:func:`_decode_local`, certified equal) and on the whole map where the patches cannot certify it.

    Returns:
        coords (*, J, 2) float32 ``(x, y)`` heatmap px and peak (*, J) float32, the same numbers DenseWarper's
        decoder gives for those heatmaps.
    """
    import torch

    p = np.asarray(params, dtype=np.float32)
    lead = p.shape[:-3]
    J = p.shape[-3]
    flat = p.reshape((-1, 2, 4))
    coords = np.empty((len(flat), 2), np.float32)
    peak = np.empty(len(flat), np.float32)
    step = chunk * J
    # one torch thread: how torch splits an elementwise exp across threads changes its last bits, and a store
    # must be the same bytes whatever --jobs (workers and the main process run different thread counts)
    n_threads = torch.get_num_threads()
    torch.set_num_threads(1)
    try:
        _decode_chunks(flat, coords, peak, step, size, truncate)
    finally:
        torch.set_num_threads(n_threads)
    return coords.reshape(lead + (J, 2)), peak.reshape(lead + (J,))


def _decode_chunks(flat, coords, peak, step, size, truncate) -> None:
    """:func:`decode_store_heatmaps` of (N, 2, 4) parameters into ``coords`` (N, 2) and ``peak`` (N,), by chunks."""
    import torch

    for i in range(0, len(flat), step):
        c, m, ok = _decode_local(flat[i:i + step], size, truncate)
        coords[i:i + step], peak[i:i + step] = c, m
        rest = np.flatnonzero(~ok)
        for k in range(0, len(rest), step):   # the few the patches cannot certify: the whole map
            idx = i + rest[k:k + step]
            hm = to_float16(render_heatmaps(flat[idx][:, None], size, truncate)).astype(np.float32)
            with torch.no_grad():
                c2, m2 = soft_argmax_windowed(torch.from_numpy(hm))
            coords[idx], peak[idx] = c2.numpy()[:, 0], m2.numpy()[:, 0]
