"""DenseWarperModel: M(M-1) Warpers that densify a group's replicated heatmaps into (view, frame) maps.

A group holds M views; view ``v`` captured frame slot ``v`` (sparse interleaved input). For every view
``v`` and frame slot ``n != v`` the temporal mode ``(v, n)`` has its own Warper (one per ordered pair, as
in the official code: 12 for M = 4; the official code builds 16 and leaves 4 unused, we build 12).
"""

from __future__ import annotations

from typing import cast

import torch
import torch.nn as nn
from torch.utils.flop_counter import FlopCounterMode

from ...errors import DwbenchError
from .concurrent import run_warpers
from .warper import DILATIONS, Warper, WarperParams, WarperReference, WarperStrided

FUSIONS = ("paper", "official")
#: implementations of one Warper (same parameters, same output to float rounding)
WARPER_IMPLS = {"fast": Warper, "strided": WarperStrided, "reference": WarperReference}
ABLATIONS = ("none", "fusion", "full")


class DenseWarperModel(nn.Module):
    """Refines fused heatmaps into the dense (view, frame) grid.

    On the CPU the Warpers of a batch run side by side on the cores (:mod:`.concurrent`); ``run_concurrently =
    False`` runs them one after another (the training-step benchmark's reference does).

    Args:
        n_views: M views per group (= frame slots per group).
        n_joints: J heatmap channels.
        heatmap_size: H = W in px (recorded for the decoder and the loss scale).
        channels, blocks, dilations, offset_stride: Warper architecture (:class:`~.warper.WarperParams`).
        lam: λ of the paper's fusion (used by whoever builds the fused maps: ``fusion.fuse_paper``).
        fusion: ``"paper"`` or ``"official"`` (which fused maps the model is trained on).
        warper_impl: ``"fast"`` (:class:`~.warper.Warper`), ``"strided"`` (:class:`~.warper.WarperStrided`, the
            previous fast version: the training-step benchmark's reference) or ``"reference"`` (per tap).
        ablation: ``"none"`` (replicated heatmaps), ``"fusion"`` (fused maps, no warper), ``"full"``.
        warp_input: which heatmap the deformable warps move: ``"fused"`` (default: Ĥ_v^n, so an untrained Warper
            returns the fusion-only result and training starts from it) or ``"own"`` (the view's captured
            heatmap, as the official code does: ``warp(x=own, y=fused)``; its untrained output is the
            replicated heatmap).
    """

    #: run the modes' Warpers side by side on the CPU's cores (same results as one after another on one thread)
    run_concurrently = True

    def __init__(self, n_views: int = 4, n_joints: int = 17, heatmap_size: int = 64, channels: int = 32,
                 blocks: int = 4, lam: float = 0.5, fusion: str = "paper", offset_stride: int = 1,
                 warper_impl: str = "fast", ablation: str = "full", dilations: tuple[int, ...] = DILATIONS,
                 warp_input: str = "fused"):
        super().__init__()
        if fusion not in FUSIONS or ablation not in ABLATIONS or warper_impl not in WARPER_IMPLS:
            raise DwbenchError(f"DenseWarperModel: fusion in {FUSIONS}, ablation in {ABLATIONS}, warper_impl in "
                               f"{tuple(WARPER_IMPLS)}; got {fusion!r}, {ablation!r}, {warper_impl!r}")
        if n_views < 2:
            raise DwbenchError(f"DenseWarperModel: need at least 2 views, got {n_views}")
        self.n_views, self.n_joints, self.heatmap_size = n_views, n_joints, heatmap_size
        self.lam, self.fusion, self.ablation, self.warper_impl = lam, fusion, ablation, warper_impl
        if warp_input not in ("fused", "own"):
            raise DwbenchError(f"DenseWarperModel: warp_input must be 'fused' or 'own', got {warp_input!r}")
        self.warp_input = warp_input
        cls = WARPER_IMPLS[warper_impl]
        self.warpers = nn.ModuleList(cls(n_joints, channels, blocks, dilations, offset_stride)
                                     for _ in range(n_views * (n_views - 1)))

    def config(self) -> dict:
        """Architecture as keyword arguments of the constructor (goes into model.pt)."""
        w = cast(WarperParams, self.warpers[0]).config()
        return {"n_views": self.n_views, "n_joints": self.n_joints, "heatmap_size": self.heatmap_size,
                "channels": w["channels"], "blocks": w["blocks"], "dilations": tuple(w["dilations"]),
                "offset_stride": w["offset_stride"], "lam": self.lam, "fusion": self.fusion,
                "warper_impl": self.warper_impl, "ablation": self.ablation, "warp_input": self.warp_input}

    def mode_index(self, source_view: int, target_frame_offset: int) -> int:
        """Warper index of temporal mode (view ``v`` captured at slot ``v`` -> frame slot ``n``), ``n != v``.

        Official order: ``v * (M-1) + (n if n < v else n - 1)``.
        """
        v, n, M = source_view, target_frame_offset, self.n_views
        if not (0 <= v < M and 0 <= n < M) or v == n:
            raise DwbenchError(f"mode_index: need 0 <= view, frame slot < {M} and view != slot, got {v}, {n}")
        return v * (M - 1) + (n if n < v else n - 1)

    def forward(self, h: torch.Tensor, fused: torch.Tensor, slots=None) -> torch.Tensor:
        """Dense heatmaps of a batch of groups.

        Args:
            h: (B, V, J, H, W) captured heatmaps (view v's at its own capture slot v).
            fused: (B, V, V_frames, J, H, W) fused maps Ĥ_v^n (``fuse_paper`` / ``fuse_official``).
            slots: the frame slots n that will be read (default all); the others are left as the replicated
                ``h[:, v]`` without running their Warpers (the sliding window reads one slot: 3 of 12 warps).

        Returns:
            refined (B, V, V_frames, J, H, W): ``refined[b, v, v] = h[b, v]``; off the diagonal the
            replicated ``h[b, v]`` (ablation none), ``fused[b, v, n]`` (fusion) or
            ``Warper_(v,n)(Φ = fused[b, v, n] - h[b, v], x)`` (full) with ``x = fused[b, v, n]``
            (``warp_input="fused"``) or ``h[b, v]`` (``"own"``).
        """
        B, V, J, H, W = h.shape
        if V != self.n_views or J != self.n_joints or fused.shape != (B, V, V, J, H, W):
            raise DwbenchError(f"DenseWarperModel: h must be (B, {self.n_views}, {self.n_joints}, H, W) and fused "
                               f"(B, V, V, J, H, W), got {tuple(h.shape)} and {tuple(fused.shape)}")
        wanted = set(range(V)) if slots is None else {int(n) for n in slots}
        cols: dict[tuple[int, int], torch.Tensor] = {}
        modes = []  # (v, n) whose warper runs: the whole batch goes through it in one call
        for v in range(V):
            for n in range(V):
                if n == v or self.ablation == "none" or n not in wanted:
                    cols[v, n] = h[:, v]
                elif self.ablation == "fusion":
                    cols[v, n] = fused[:, v, n]
                else:
                    modes.append((v, n))
        if modes:  # the modes' Warpers side by side on the CPU's cores (concurrent.py)
            inputs = [(fused[:, v, n] - h[:, v], fused[:, v, n] if self.warp_input == "fused" else h[:, v])
                      for v, n in modes]
            warpers = [self.warpers[self.mode_index(v, n)] for v, n in modes]
            outs = (run_warpers(warpers, inputs) if self.run_concurrently
                    else [w(*a) for w, a in zip(warpers, inputs)])
            cols.update(zip(modes, outs))
        return torch.stack([torch.stack([cols[v, n] for n in range(V)], dim=1) for v in range(V)], dim=1)


def count_params(model: nn.Module, trainable_only: bool = True) -> int:
    """Number of (trainable) parameters."""
    return sum(p.numel() for p in model.parameters() if p.requires_grad or not trainable_only)


def flops_per_group(model: DenseWarperModel) -> int:
    """FLOPs of one group's forward (batch 1, ablation ``full``), counted by ``FlopCounterMode``.

    Counts convolutions and matmuls (2 per multiply-add); ``grid_sample`` is not counted by PyTorch's
    counter, so the deformable sampling's bilinear reads are excluded.
    """
    V, J, S = model.n_views, model.n_joints, model.heatmap_size
    p = next(model.parameters())
    h = torch.zeros(1, V, J, S, S, dtype=p.dtype, device=p.device)
    fused = torch.zeros(1, V, V, J, S, S, dtype=p.dtype, device=p.device)
    was_training, ablation, concurrently = model.training, model.ablation, model.run_concurrently
    model.eval()
    model.ablation = "full"
    # counted on this thread, through the PyTorch code: the compiled kernel's joint mixing is the same matmul
    model.run_concurrently = False
    for w in model.warpers:
        w.use_kernel = False  # type: ignore[assignment]  # Module.__setattr__ takes any value, typed Tensor | Module
    try:
        with torch.no_grad(), FlopCounterMode(display=False) as counter:
            model(h, fused)
    finally:
        model.train(was_training)
        model.ablation, model.run_concurrently = ablation, concurrently
        for w in model.warpers:
            del w.use_kernel
    return int(counter.get_total_flops())
