"""Heatmap-space epipolar fusion between the views of a group (paper §Method 3, reference-implementation.md §2).

Cameras are *heatmap cameras*: each view's :class:`~dwbench.geometry.camera.Camera` seen through its crop
affine (image px -> heatmap px) via ``Camera.with_affine(affine, (W, H))``. Lens distortion is ignored for
the line geometry (pinhole ``K' R t`` only), as in the official code: an epipolar line is straight only for
pinhole cameras, and Human3.6M's distortion moves points by a few image px, well under one heatmap px.

Max along epipolar lines, computed once per line of a fan through the epipole. Every epipolar line in view
``u`` of a pixel of view ``v`` passes through the epipole ``e_u`` (the image of camera ``v``'s centre). The lines
that cross ``u``'s heatmap form a narrow fan, so instead of sampling one line per pixel of ``v`` (H*W lines), the
fan is cut into ``L`` bins of equal angle, fine enough that snapping a line to its bin moves it by at most
``step_px / 2`` anywhere in the heatmap (default 0.25 px, half the 0.5 px of nearest-neighbour sampling).
The max of ``h_u`` is taken once per bin line (L ~ 280 << H*W = 4096 at 64x64) and looked up by each
pixel's bin. That binned line is the definition used by :func:`epipolar_max` (every pair of a group, or of a
batch of groups, in one vectorised pass that also runs on a GPU), :func:`epipolar_max_per_pair` (one numpy fan
per pair, the implementation it replaced) and the explicit per-pixel :func:`epipolar_max_reference`: the three
agree bit for bit, because the vectorised pass repeats the same floating-point operations on the same values
(tests/test_fusion.py); so does the compiled CPU pass that :func:`epipolar_max` uses where it can
(:mod:`.fusion_kernel`: the bins, line maxima and lookups in C, tests/test_fusion_kernel.py). Against sampling
each pixel's exact line the result differs only where the <= 0.25 px shift changes which pixel a sample rounds to
(mean |diff| ~1e-3 on real heatmaps at 64x64). Crops change every
frame, so nothing is cached: the fans are rebuilt for every group (``benchmarks/fusion.py`` times the passes).

Line sampling: a line is clipped to the heatmap rectangle ``[0, W-1] x [0, H-1]`` (pixel centres at integers);
``S = 2 * max(H, W)`` equally spaced samples (spacing <= 0.71 px, so no crossed pixel is skipped) are read
nearest-neighbour (round half to even); a line that misses the rectangle gives 0. Vertical and horizontal
lines are handled (the official code divides by the slope and fails on them), and so is an epipole at
infinity (parallel lines: the bins are equal steps of the lines' offset). The official code uses the same
infinite line (built from back-projections at depths 1000 mm and 5000 mm) but reads it at its 96 integer
columns and rows.
"""

from __future__ import annotations

import functools
from typing import Any, Sequence

import numpy as np
import torch

from ...errors import DwbenchError
from ...geometry.camera import Camera
from ...geometry.epipolar import fundamental_from_cameras, fundamental_from_projections
from . import fusion_kernel


def heatmap_cameras(cams: Sequence[Camera], affines: np.ndarray, size: tuple[int, int]) -> list[Camera]:
    """Each view's camera seen in its heatmap: ``cams`` (V cameras, image px), ``affines`` (V, 2, 3) image px
    -> heatmap px, ``size`` = (W, H) heatmap px -> V cameras whose pixels are heatmap px."""
    affines = np.asarray(affines, dtype=np.float64)
    if affines.shape != (len(cams), 2, 3) and affines.shape != (len(cams), 3, 3):
        raise DwbenchError(f"heatmap_cameras: need one (2, 3) affine per camera, got {affines.shape} "
                           f"for {len(cams)} cameras")
    return [c.with_affine(a, size) for c, a in zip(cams, affines)]


def default_samples(H: int, W: int) -> int:
    """Samples along each epipolar line of an H x W map: twice its longer side."""
    return 2 * max(H, W)


def _clip_lines(lines: np.ndarray, H: int, W: int):
    """Each line clipped to the heatmap rectangle ``[0, W-1] x [0, H-1]`` (Liang-Barsky).

    Args:
        lines: (N, 3) lines ``a x + b y + c = 0`` in heatmap px.

    Returns:
        ok (N,) bool: the line crosses the rectangle; lo, hi (N,): the crossing as a range of the arc length
        ``t`` (px) from ``(px, py)``, 0 where not ok; px, py (N,): foot of the perpendicular from the
        rectangle's centre; dx, dy (N,): unit direction along the line. All float64 but ``ok``.
    """
    lines = np.asarray(lines, dtype=np.float64)
    a, b, c = lines[:, 0], lines[:, 1], lines[:, 2]
    nn2 = a * a + b * b
    ok = nn2 > 1e-300
    nn2 = np.where(ok, nn2, 1.0)
    # foot of the perpendicular from the rectangle's centre, unit direction along the line
    cx, cy = (W - 1) / 2.0, (H - 1) / 2.0
    k = (a * cx + b * cy + c) / nn2
    px, py = cx - k * a, cy - k * b
    norm = np.sqrt(nn2)
    dx, dy = -b / norm, a / norm
    lo = np.full(len(lines), -np.inf)
    hi = np.full(len(lines), np.inf)
    # slab clipping (Liang-Barsky); a coordinate that does not change along the line only has to lie inside
    for p, d, top in ((px, dx, W - 1.0), (py, dy, H - 1.0)):
        moving = d != 0
        ds = np.where(moving, d, 1.0)
        t1, t2 = (0.0 - p) / ds, (top - p) / ds
        lo = np.where(moving, np.maximum(lo, np.minimum(t1, t2)), lo)
        hi = np.where(moving, np.minimum(hi, np.maximum(t1, t2)), hi)
        ok &= moving | ((p >= 0.0) & (p <= top))
    ok &= lo <= hi
    lo, hi = np.where(ok, lo, 0.0), np.where(ok, hi, 0.0)
    return ok, lo, hi, px, py, dx, dy


def clip_sample_indices(lines: np.ndarray, H: int, W: int, n_samples: int) -> np.ndarray:
    """Flat pixel indices (N, S) of ``S`` nearest-neighbour samples on each line clipped to the heatmap.

    Args:
        lines: (N, 3) lines ``a x + b y + c = 0`` in heatmap px.

    Returns:
        (N, S) int64 indices ``row * W + col``; ``H * W`` (a zero sentinel one past the end) for every sample of
        a line that misses the rectangle.
    """
    ok, lo, hi, px, py, dx, dy = _clip_lines(lines, H, W)
    s = np.arange(n_samples) / max(n_samples - 1, 1)
    t = lo[:, None] + (hi - lo)[:, None] * s[None, :]
    col = np.clip(np.rint(px[:, None] + t * dx[:, None]), 0, W - 1).astype(np.int64)
    row = np.clip(np.rint(py[:, None] + t * dy[:, None]), 0, H - 1).astype(np.int64)
    return np.where(ok[:, None], row * W + col, H * W)


@functools.lru_cache(maxsize=8)
def _pixel_grid(H: int, W: int) -> np.ndarray:
    """(H*W, 3) float64 homogeneous pixel centres ``(col, row, 1)`` of an H x W heatmap, row-major (read-only)."""
    rows, cols = np.mgrid[0:H, 0:W]
    x = np.stack([cols.ravel(), rows.ravel(), np.ones(H * W)], axis=1).astype(np.float64)
    x.flags.writeable = False
    return x


def line_fan(cam_v: Camera, cam_u: Camera, H: int, W: int, step_px: float = 0.5):
    """The binned fan of epipolar lines from view ``v`` into view ``u``.

    Returns:
        bin_lines (L, 3): the bin lines in ``u``'s heatmap px;
        pixel_bin (H*W,) int64: the bin of the epipolar line of each pixel of ``v`` (row-major).
    """
    F = fundamental_from_cameras(cam_v, cam_u)                          # l_u = F x_v
    lines = _pixel_grid(H, W) @ F.T                                     # (H*W, 3)
    e = np.linalg.svd(F.T)[2][-1]                                        # epipole in u: F^T e = 0 -> e^T F = 0
    corners = np.array([[0, 0], [W - 1, 0], [0, H - 1], [W - 1, H - 1]], dtype=np.float64)
    scale = max(np.abs(e[:2]).max(), 1e-300)
    if abs(e[2]) > 1e-9 * scale:
        ep = e[:2] / e[2]
        # normal angle of each line, made continuous around the median line (lines are undirected: mod pi)
        psi = np.arctan2(lines[:, 1], lines[:, 0])
        ref = np.median(psi)
        psi = (psi - ref + np.pi / 2) % np.pi - np.pi / 2 + ref
        r_max = np.linalg.norm(corners - ep, axis=1).max()
        dpsi = step_px / r_max                                          # rotation moving any heatmap point <= step
        k = np.rint((psi - psi.min()) / dpsi).astype(np.int64)
        ang = psi.min() + dpsi * np.arange(k.max() + 1)
        n = np.stack([np.cos(ang), np.sin(ang)], axis=1)
        bin_lines = np.concatenate([n, -(n @ ep)[:, None]], axis=1)
    else:  # parallel lines (epipole at infinity): equal steps of the offset along their common normal
        n = np.array([-e[1], e[0]]) / np.linalg.norm(e[:2])
        ab = lines[:, :2]
        sign = np.where(ab @ n >= 0, 1.0, -1.0)
        off = sign * lines[:, 2] / np.linalg.norm(ab, axis=1)               # line: n . p + off = 0
        k = np.rint((off - off.min()) / step_px).astype(np.int64)
        c = off.min() + step_px * np.arange(k.max() + 1)
        bin_lines = np.concatenate([np.broadcast_to(n, (len(c), 2)), c[:, None]], axis=1)
    return bin_lines, k


def _bin_angles(psi: np.ndarray, dpsi: np.ndarray) -> tuple[np.ndarray, np.ndarray, np.ndarray]:
    """The bins of P fans of line normal angles, as :func:`line_fan` computes them for one.

    Args:
        psi: (P, N) float64 normal angles (rad) of each fan's N pixel lines; dpsi: (P,) bin widths (rad).

    Returns:
        low (P,) the first bin's angle; k (P, N) int64 each line's bin; counts (P,) int64 bins per fan.
    """
    ref = np.median(psi, axis=1)[:, None]
    # (psi - ref + pi/2) % pi - pi/2 + ref, the same roundings: the remainder returns its argument
    # unchanged in [0, pi), so it only runs where a line angle wraps
    a = psi - ref
    a += np.pi / 2
    wrap = (a < 0) | (a >= np.pi)
    if wrap.any():
        a[wrap] %= np.pi
    a -= np.pi / 2
    a += ref
    low = a.min(1)
    a -= low[:, None]
    a /= dpsi[:, None]
    k = np.rint(a, out=a).astype(np.int64)
    return low, k, k.max(1) + 1


def line_fans(cams_v: Sequence[Camera], cams_u: Sequence[Camera], H: int, W: int, step_px: float = 0.5,
              compiled: bool = False):
    """:func:`line_fan` of ``P`` view pairs at once, bit for bit the same numbers.

    Every elementwise step runs once on all pairs stacked (numpy's elementwise functions give the same bits
    whatever the batch), the one BLAS product whose rounding depends on how it is called (each fan's bin
    lines times its epipole, a matrix-vector product) stays one such call per fan, and a pair whose epipole is
    at infinity goes through :func:`line_fan` itself.

    Args:
        cams_v, cams_u: P heatmap cameras each: fan ``p`` holds the lines in ``cams_u[p]``'s heatmap of the
            pixels of ``cams_v[p]``.
        H, W: heatmap size (px); step_px: bin width (module doc).
        compiled: bin the angles with the compiled pass (:mod:`.fusion_kernel`, which must be usable): the
            same numbers.

    Returns:
        bin_lines (L, 3) float64: the P fans' bin lines one after another (heatmap px of view u);
        counts (P,) int64: the number of bin lines of each fan;
        pixel_bin (P, H*W) int64: the bin of each pixel of view v within its own fan.
    """
    n_pairs = len(cams_v)
    if len(cams_u) != n_pairs:
        raise DwbenchError(f"line_fans: {n_pairs} cameras v but {len(cams_u)} cameras u")
    # a group's views recur in many pairs: each camera's projection once
    proj = {i: c.P for i, c in {id(c): c for c in (*cams_v, *cams_u)}.items()}
    F = fundamental_from_projections(np.stack([proj[id(c)] for c in cams_v]),
                                     np.stack([proj[id(c)] for c in cams_u]))
    lines = np.matmul(_pixel_grid(H, W), F.transpose(0, 2, 1))          # (P, H*W, 3), l_u = F x_v
    e = np.linalg.svd(F.transpose(0, 2, 1))[2][:, -1]                    # (P, 3) epipoles in u
    scale = np.maximum(np.abs(e[:, :2]).max(1), 1e-300)
    finite = np.abs(e[:, 2]) > 1e-9 * scale
    fans: list = [None] * n_pairs
    pixel_bin = np.empty((n_pairs, H * W), dtype=np.int64)
    fi = np.flatnonzero(finite)
    if len(fi):
        corners = np.array([[0, 0], [W - 1, 0], [0, H - 1], [W - 1, H - 1]], dtype=np.float64)
        ep = e[fi, :2] / e[fi, 2:3]
        psi = np.arctan2(lines[..., 1], lines[..., 0])
        if len(fi) < n_pairs:
            psi = psi[fi]
        r_max = np.linalg.norm(corners[None] - ep[:, None], axis=2).max(1)
        dpsi = step_px / r_max
        binned = fusion_kernel.bin_angles(psi, dpsi) if compiled else None
        low, k, counts = binned if binned is not None else _bin_angles(psi, dpsi)
        if len(fi) < n_pairs:
            pixel_bin[fi] = k
        else:
            pixel_bin = k
        first = np.concatenate([[0], np.cumsum(counts)[:-1]])
        local = np.arange(counts.sum()) - np.repeat(first, counts)
        ang = np.repeat(low, counts) + np.repeat(dpsi, counts) * local
        n = np.stack([np.cos(ang), np.sin(ang)], axis=1)
        lines_of = np.empty((len(ang), 3))
        lines_of[:, :2] = n
        for j, p in enumerate(fi):
            nj = n[first[j]:first[j] + counts[j]]
            lines_of[first[j]:first[j] + counts[j], 2] = -(nj @ ep[j])
            fans[p] = lines_of[first[j]:first[j] + counts[j]]
    for p in np.flatnonzero(~finite):
        fans[p], pixel_bin[p] = line_fan(cams_v[int(p)], cams_u[int(p)], H, W, step_px)
    bin_lines = lines_of if 0 < len(fi) == n_pairs else np.concatenate(fans)
    return bin_lines, np.array([len(f) for f in fans], dtype=np.int64), pixel_bin


def _check(h: torch.Tensor, cams) -> tuple[int, int, int, int, int]:
    """(B, V, J, H, W) of ``h``: (V, J, H, W) with V cameras, or (B, V, J, H, W) with B lists of V."""
    if h.dim() == 4 and len(cams) == h.shape[0] and all(isinstance(c, Camera) for c in cams):
        V, J, H, W = (int(n) for n in h.shape)
        return 1, V, J, H, W
    if (h.dim() == 5 and len(cams) == h.shape[0]
            and all(not isinstance(c, Camera) and len(c) == h.shape[1] for c in cams)):
        B, V, J, H, W = (int(n) for n in h.shape)
        return B, V, J, H, W
    raise DwbenchError(f"epipolar_max: h must be (V, J, H, W) with V cameras or (B, V, J, H, W) with B lists of "
                       f"V cameras, got h {tuple(h.shape)} for {len(cams)} camera(s)")


def _check_group(h: torch.Tensor, cams) -> tuple[int, int, int, int]:
    """(V, J, H, W) of one group's ``h`` and its V cameras."""
    if h.dim() != 4:
        raise DwbenchError(f"epipolar_max: one group's h must be (V, J, H, W), got {tuple(h.shape)}")
    return _check(h, cams)[1:]


def _gather_table(h: torch.Tensor, blocks: int) -> torch.Tensor:
    """Flat joint-major gather table of heatmaps, for :func:`_line_maxima`.

    A float32 gather along the last dimension is torch's fast one, hence joint-major; a zero after each view is
    the sentinel read by lines that miss it.

    Args:
        h: (M, J, H, W) heatmaps of M views; blocks: 1, or 6 for the neighbour pairs.

    Returns:
        (J, blocks * N) with ``N = M * (H*W + 1)``: block 0 holds view ``m``'s pixel ``f`` at ``m (H*W + 1) + f``;
        with 6 blocks, blocks 1-5 hold the max of pixels ``(f, f + W)`` (down), ``(f, f + 1)`` (right),
        ``(f, f + W + 1)`` (down-right), ``(f, f + 1)`` again and ``(f + 1, f + W)`` (down-left) of block 0; a
        pair that would leave its view is never read.
    """
    M, J, H, W = h.shape
    HW1 = H * W + 1
    N = M * HW1
    out = h.new_empty(J, blocks, M, HW1)
    out[:, 0, :, :-1] = h.reshape(M, J, H * W).transpose(0, 1)
    out[:, 0, :, -1] = 0
    out = out.view(J, blocks, N)
    if blocks > 1:
        table = out[:, 0]
        for blk, i, j in ((1, 0, W), (2, 0, 1), (3, 0, W + 1), (5, 1, W)):
            n = N - j
            torch.maximum(table[:, i:i + n], table[:, j:], out=out[:, blk, :n])
            out[:, blk, n:] = table[:, n:]
        out[:, 4] = out[:, 2]
    return out.view(J, blocks * N)


def _line_maxima(h: torch.Tensor, lines: np.ndarray, base: np.ndarray, n_samples: int) -> torch.Tensor:
    """Max of each line's view over the line's samples, sampled as :func:`clip_sample_indices` does.

    Sample positions are computed in torch float64 with the same operations in the same order as the numpy
    sampler (IEEE multiply, add and round-half-even give the same bits), so every line reads exactly the same
    pixels. The sampler's clip to the rectangle is left out: the samples lie on the clipped segment, within
    float rounding (~1e-13 px) of the rectangle, so their rounded coordinates are already inside it.

    With samples less than 1 px apart (the default ``S = 2 max(H, W)`` spaces them <= 0.71 px), a sample and
    the next are the same pixel or 8-neighbours, so each such pair is one read of a table of neighbour maxima
    (:func:`_gather_table`), which halves the gather. Rows and columns are monotone along a line, so each line
    steps one way in each, and the pair's table index is linear in its row and column steps with coefficients
    per line: the even sample's pixel, moved back one row (column) where the line goes up (left) to the pixel
    the block's max is indexed by, in the block of the step's direction (a line whose row and column move in
    opposite directions reads its diagonal steps in the down-left block).

    Args:
        h: (M, J, H, W) float32 heatmaps of the views the lines are in; lines: (L, 3) lines in heatmap px;
        base (L,) int64: ``m * (H*W + 1)`` for a line in view ``m``; n_samples: S.

    Returns:
        (J, L) line maxima (0 for a line that misses its view), on ``h``'s device.
    """
    M, J, H, W = h.shape
    N = M * (H * W + 1)
    dev = h.device
    ok, lo, hi, px, py, dx, dy = _clip_lines(lines, H, W)
    f64: dict[str, Any] = dict(dtype=torch.float64, device=dev)
    lo_t, w_t, px_t, py_t, dx_t, dy_t = (torch.as_tensor(v, **f64) for v in (lo, hi - lo, px, py, dx, dy))
    step = np.arange(n_samples) / max(n_samples - 1, 1)
    pairs = n_samples > 1 and (hi - lo).max(initial=0.0) / (n_samples - 1) < 0.99
    if pairs and n_samples % 2:
        step = np.append(step, step[-1])                    # the last sample paired with itself
    # (S, L): sample-major, so a pair is two rows and the max runs over the leading dimension
    t = torch.outer(torch.as_tensor(step, **f64), w_t).add_(lo_t)
    col = (t * dx_t).add_(px_t).round_()
    row = t.mul_(dy_t).add_(py_t).round_()
    base_t = torch.as_tensor(base, **f64)
    if pairs:
        # index = even + (row step) * cr + (column step) * cc; integers from here on, so exact in float64
        sr, sc = np.sign(dy), np.sign(dx)
        k = np.where(sr * sc < 0, 4.0, 2.0) * N
        cr = torch.as_tensor(np.where(sr >= 0, N, W - N), **f64)
        cc = torch.as_tensor(np.where(sc >= 0, k, 1.0 - k), **f64)
        idx = row[0::2] * (W - cr)
        idx.addcmul_(row[1::2], cr).addcmul_(col[0::2], 1.0 - cc).addcmul_(col[1::2], cc).add_(base_t)
    else:
        idx = row.mul_(W).add_(col).add_(base_t)
    table = _gather_table(h, 6 if pairs else 1)
    idx = idx.long()
    miss = np.flatnonzero(~ok)
    if len(miss):
        idx[:, torch.as_tensor(miss, device=dev)] = torch.as_tensor(base[miss] + H * W, device=dev)
    return table.index_select(1, idx.view(-1)).view(J, *idx.shape).amax(1)


def epipolar_max(h: torch.Tensor, cams, n_samples: int | None = None, step_px: float = 0.5,
                 groups_per_pass: int | None = None, compiled: bool = True) -> torch.Tensor:
    """Max of each other view's heatmap along every pixel's (binned) epipolar line, all pairs (and groups) at once.

    The fans of all ``V * (V-1)`` ordered pairs of a pass's groups are built in one batched numpy pass
    (:func:`line_fans`), their bin lines sampled in one float64 tensor, and every line maximum and pixel lookup
    is a gather on ``h``'s device (:func:`_line_maxima`): the same numbers as :func:`epipolar_max_per_pair` (and
    :func:`epipolar_max_reference`), bit for bit. On the CPU, for float32 heatmaps without NaN, the bins, line
    maxima and lookups are one compiled pass instead (:mod:`.fusion_kernel`, ~10x faster), the same numbers
    again; where it cannot be built, a warning and this code.

    Args:
        h: (V, J, H, W) captured heatmaps, view ``u``'s in its own crop; or (B, V, J, H, W), B groups.
        cams: V heatmap cameras (each view's camera through its crop affine, pixels = heatmap px); for a batch,
            B sequences of V.
        n_samples: S samples per line (default ``2 * max(H, W)``); step_px: bin width (module doc).
        groups_per_pass: groups vectorised together (default 1 on the CPU, where one group's float64 sample
            positions, ~13 MB at 64x64, already outgrow the caches, so larger passes are slower; 64 elsewhere).
        compiled: use the compiled pass where it can run (False: the numpy/torch code, for comparisons).

    Returns:
        E (V, V, J, H, W), or (B, V, V, J, H, W) for a batch: ``E[v, u](x)`` = max of ``h[u]`` on the bin line of
        pixel ``x`` of view ``v``; ``E[v, v] = h[v]``. Where ``h`` requires a gradient (and grad mode is on) the
        per-pair implementation computes it, which carries the gradient.
    """
    batched = h.dim() == 5
    B, V, J, H, W = _check(h, cams)
    groups = cams if batched else [cams]
    hb = h if batched else h.unsqueeze(0)
    if h.requires_grad and torch.is_grad_enabled():     # the pass writes in place; the per-pair code has autograd
        E = torch.stack([epipolar_max_per_pair(hb[b], groups[b], n_samples, step_px) for b in range(B)])
        return E if batched else E[0]
    S = n_samples or default_samples(H, W)
    chunk = max(1, groups_per_pass or (1 if h.device.type == "cpu" else 64))
    HW, HW1 = H * W, H * W + 1
    pairs = [(v, u) for v in range(V) for u in range(V) if u != v]
    P = len(pairs)
    E = hb.new_empty(B, V * V, J, HW)
    compiled = compiled and S >= 1 and P > 0 and fusion_kernel.usable(h)
    if not compiled:  # the compiled pass copies the diagonal itself, pass by pass
        E[:, ::V + 1] = hb.reshape(B, V, J, HW)
    for g0 in range(0, B if P else 0, chunk):            # one view: nothing but the diagonal
        gs, n = groups[g0:g0 + chunk], min(chunk, B - g0)
        bin_lines, counts, pixel_bin = line_fans([g[v] for g in gs for v, _ in pairs],
                                                 [g[u] for g in gs for _, u in pairs], H, W, step_px, compiled)
        view_of_fan = np.tile([u for _, u in pairs], n) + np.repeat(np.arange(n) * V, P)
        first = np.concatenate([[0], np.cumsum(counts)[:-1]])
        hn = hb[g0:g0 + n].reshape(n * V, J, H, W)
        if compiled:  # the same maxima and lookup in one compiled pass; heatmaps with a NaN go on below
            slots = (g0 + np.repeat(np.arange(n), P)) * V * V + np.tile([v * V + u for v, u in pairs], n)
            diagonal = (np.arange(n * V), (g0 + np.arange(n * V) // V) * V * V + np.arange(n * V) % V * (V + 1))
            if fusion_kernel.fuse_lines(E.view(B * V * V, J, HW), hn, bin_lines, np.repeat(view_of_fan, counts),
                                        first, counts, pixel_bin, slots, S, diagonal):
                continue
            E[g0:g0 + n, ::V + 1] = hb[g0:g0 + n].reshape(n, V, J, HW)
        line_max = _line_maxima(hn, bin_lines, np.repeat(view_of_fan * HW1, counts), S)               # (J, L)
        lookup = torch.as_tensor(pixel_bin + first[:, None], device=h.device)                       # (n*P, HW)
        for b in range(n):
            for p, (v, u) in enumerate(pairs):
                torch.index_select(line_max, 1, lookup[b * P + p], out=E[g0 + b, v * V + u])
    E = E.view(B, V, V, J, H, W)
    return E if batched else E[0]


def epipolar_max_per_pair(h: torch.Tensor, cams: Sequence[Camera], n_samples: int | None = None,
                          step_px: float = 0.5) -> torch.Tensor:
    """:func:`epipolar_max` of one group, one numpy fan (:func:`line_fan`) and index array per view pair, the
    gathers stacked: the implementation the vectorised one replaced, kept as its reference and baseline.
    Shapes as :func:`epipolar_max` for one group."""
    V, J, H, W = _check_group(h, cams)
    S = n_samples or default_samples(H, W)
    pairs = [(v, u) for v in range(V) for u in range(V) if u != v]
    # All V(V-1) fans go through two gathers: one over a (V*(HW+1), J) table of the heatmaps (joint-last, a
    # zero row after each view as the sentinel of lines that miss it), one over the stacked line maxima.
    table = torch.cat([h.reshape(V, J, H * W).transpose(1, 2), h.new_zeros(V, 1, J)], dim=1).reshape(-1, J)
    lines, pixel_bins, views, offset = [], [], [], 0
    for v, u in pairs:
        bin_lines, pixel_bin = line_fan(cams[v], cams[u], H, W, step_px)
        lines.append(bin_lines)
        views.append(np.full(len(bin_lines), u))
        pixel_bins.append(pixel_bin + offset)
        offset += len(bin_lines)
    idx = clip_sample_indices(np.concatenate(lines), H, W, S) + (H * W + 1) * np.concatenate(views)[:, None]
    line_max = table.index_select(0, torch.from_numpy(idx.reshape(-1))).view(-1, S, J).amax(1)   # (L_all, J)
    off = line_max.index_select(0, torch.from_numpy(np.concatenate(pixel_bins)))                 # (P*HW, J)
    off = off.view(len(pairs), H, W, J).permute(0, 3, 1, 2)
    E = h.new_empty(V, V, J, H, W)
    E[torch.arange(V), torch.arange(V)] = h
    vi = torch.tensor([v for v, _ in pairs])
    ui = torch.tensor([u for _, u in pairs])
    E[vi, ui] = off
    return E


def epipolar_max_reference(h: torch.Tensor, cams: Sequence[Camera], n_samples: int | None = None,
                                  step_px: float = 0.5) -> torch.Tensor:
    """:func:`epipolar_max` one pixel at a time: each pixel's line is snapped to its bin, clipped and
    sampled on its own, with a per-pixel loop (for tests and the benchmark)."""
    V, J, H, W = _check_group(h, cams)
    S = n_samples or default_samples(H, W)
    hn = h.detach().cpu().double().numpy().reshape(V, J, H * W)
    E = np.repeat(h.detach().cpu().double().numpy()[:, None], V, axis=1)
    for v in range(V):
        for u in range(V):
            if u == v:
                continue
            bin_lines, pixel_bin = line_fan(cams[v], cams[u], H, W, step_px)
            for p in range(H * W):
                idx = clip_sample_indices(bin_lines[pixel_bin[p]][None], H, W, S)[0]
                if idx[0] == H * W:
                    E[v, u, :, p // W, p % W] = 0.0
                else:
                    E[v, u, :, p // W, p % W] = hn[u][:, idx].max(1)
    return torch.from_numpy(E).to(h.dtype)


def fuse_paper(h: torch.Tensor, E: torch.Tensor, lam: float = 0.5) -> torch.Tensor:
    """The paper's fused heatmaps ``Ĥ_v^n = λ H_v^n + (1-λ)/M Σ_u max_{epiline} H_u^n``.

    Args:
        h: (*, V, J, H, W) captured heatmaps; E: (*, V, V, J, H, W) from :func:`epipolar_max`.
        lam: λ, weight of the view's own heatmap.

    Returns:
        Ĥ (*, V, V_frames, J, H, W), a broadcast view. With the replicated set (``H_u^n = h[u]`` for every
        frame ``n`` of the group) the formula does not depend on ``n``: the paper's Ĥ_v^n is the SAME map
        for every frame of the group (the sum over ``u`` includes ``u = v``, where ``E[v, v] = h[v]``);
        only the temporal mode of the Warper that consumes it tells the frames apart.
    """
    if E.shape[:-4] != h.shape[:-3] or E.shape[-5] != h.shape[-4]:
        raise DwbenchError(f"fuse_paper: h (*, V, J, H, W) and E (*, V, V, J, H, W) disagree: "
                           f"{tuple(h.shape)} vs {tuple(E.shape)}")
    fused = lam * h + (1.0 - lam) * E.mean(-4)
    return fused.unsqueeze(-4).expand(*h.shape[:-3], *h.shape[-4:])


def fuse_official(h: torch.Tensor, E: torch.Tensor) -> torch.Tensor:
    """The official code's fused heatmaps ``Ĥ_v^n = 0.5 E[v, u_n] + 0.5 h[v]`` (reference §1.3 step 5).

    ``u_n`` is the view that captured frame slot ``n`` of the group, i.e. ``u_n = n`` (view n at slot n);
    on the diagonal ``E[v, v] = h[v]``, so ``Ĥ_v^v = h[v]``.

    Args:
        h: (*, V, J, H, W); E: (*, V, V, J, H, W).

    Returns:
        Ĥ (*, V, V_frames, J, H, W).
    """
    if E.shape[:-4] != h.shape[:-3] or E.shape[-5] != h.shape[-4]:
        raise DwbenchError(f"fuse_official: h (*, V, J, H, W) and E (*, V, V, J, H, W) disagree: "
                           f"{tuple(h.shape)} vs {tuple(E.shape)}")
    return 0.5 * E + 0.5 * h.unsqueeze(-4)
