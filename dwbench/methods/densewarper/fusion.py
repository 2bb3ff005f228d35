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
pixel's bin. That binned line is the definition used by both :func:`epipolar_max` and the explicit per-pixel
:func:`epipolar_max_reference`, so the two agree exactly. Against sampling each pixel's exact line the result
differs only where the <= 0.25 px shift changes which pixel a sample rounds to (mean |diff| ~1e-3 on real
heatmaps at 64x64). Crops change every frame, so nothing is cached: a fan costs ~1 ms to build.

Line sampling: a line is clipped to the heatmap rectangle ``[0, W-1] x [0, H-1]`` (pixel centres at integers);
``S = 2 * max(H, W)`` equally spaced samples (spacing <= 0.71 px, so no crossed pixel is skipped) are read
nearest-neighbour (round half to even); a line that misses the rectangle gives 0. Vertical and horizontal
lines are handled (the official code divides by the slope and fails on them), and so is an epipole at
infinity (parallel lines: the bins are equal steps of the lines' offset). The official code uses the same
infinite line (built from back-projections at depths 1000 mm and 5000 mm) but reads it at its 96 integer
columns and rows.
"""

from __future__ import annotations

from typing import Sequence

import numpy as np
import torch

from ...errors import DwbenchError
from ...geometry.camera import Camera
from ...geometry.epipolar import fundamental_from_cameras


def heatmap_cameras(cams: Sequence[Camera], affines: np.ndarray, size: tuple[int, int]) -> list[Camera]:
    """Each view's camera seen in its heatmap: ``cams`` (V cameras, image px), ``affines`` (V, 2, 3) image px
    -> heatmap px, ``size`` = (W, H) heatmap px -> V cameras whose pixels are heatmap px."""
    affines = np.asarray(affines, dtype=np.float64)
    if affines.shape != (len(cams), 2, 3) and affines.shape != (len(cams), 3, 3):
        raise DwbenchError(f"heatmap_cameras: need one (2, 3) affine per camera, got {affines.shape} "
                           f"for {len(cams)} cameras")
    return [c.with_affine(a, size) for c, a in zip(cams, affines)]


def default_samples(H: int, W: int) -> int:
    return 2 * max(H, W)


def clip_sample_indices(lines: np.ndarray, H: int, W: int, n_samples: int) -> np.ndarray:
    """Flat pixel indices (N, S) of ``S`` nearest-neighbour samples on each line clipped to the heatmap.

    Args:
        lines: (N, 3) lines ``a x + b y + c = 0`` in heatmap px.

    Returns:
        (N, S) int64 indices ``row * W + col``; ``H * W`` (a zero sentinel one past the end) for every sample of
        a line that misses the rectangle.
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
    s = np.arange(n_samples) / max(n_samples - 1, 1)
    t = lo[:, None] + (hi - lo)[:, None] * s[None, :]
    col = np.clip(np.rint(px[:, None] + t * dx[:, None]), 0, W - 1).astype(np.int64)
    row = np.clip(np.rint(py[:, None] + t * dy[:, None]), 0, H - 1).astype(np.int64)
    return np.where(ok[:, None], row * W + col, H * W)


def line_fan(cam_v: Camera, cam_u: Camera, H: int, W: int, step_px: float = 0.5):
    """The binned fan of epipolar lines from view ``v`` into view ``u``.

    Returns:
        bin_lines (L, 3): the bin lines in ``u``'s heatmap px;
        pixel_bin (H*W,) int64: the bin of the epipolar line of each pixel of ``v`` (row-major).
    """
    F = fundamental_from_cameras(cam_v, cam_u)                          # l_u = F x_v
    rows, cols = np.mgrid[0:H, 0:W]
    x = np.stack([cols.ravel(), rows.ravel(), np.ones(H * W)], axis=1).astype(np.float64)
    lines = x @ F.T                                                     # (H*W, 3)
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


def _check(h: torch.Tensor, cams: Sequence[Camera]) -> tuple[int, int, int, int]:
    if h.dim() != 4 or h.shape[0] != len(cams):
        raise DwbenchError(f"epipolar_max: h must be (V, J, H, W) with V = {len(cams)} cameras, "
                           f"got {tuple(h.shape)}")
    return tuple(h.shape)


def epipolar_max(h: torch.Tensor, cams: Sequence[Camera], n_samples: int | None = None,
                 step_px: float = 0.5) -> torch.Tensor:
    """Max of each other view's heatmap along every pixel's (binned) epipolar line.

    Args:
        h: (V, J, H, W) captured heatmaps, view ``u``'s in its own crop.
        cams: V heatmap cameras (each view's camera through its crop affine, pixels = heatmap px).
        n_samples: S samples per line (default ``2 * max(H, W)``); step_px: bin width (module doc).

    Returns:
        E (V, V, J, H, W): ``E[v, u](x)`` = max of ``h[u]`` on the bin line of pixel ``x`` of view ``v``;
        ``E[v, v] = h[v]``.
    """
    V, J, H, W = _check(h, cams)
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
    V, J, H, W = _check(h, cams)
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
