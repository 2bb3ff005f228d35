"""The Warper: one temporal mode's network that deforms a view's own heatmap toward a missing frame.

Paper §Method 4 and reference-implementation.md §3. For view ``v`` and a frame slot ``n`` that view ``v``
did not capture::

    Φ = Ĥ_v^n − h_v                               (fused minus own heatmap, (B, J, H, W))
    f = ResBlocks(Φ)                              (3x3 BasicBlocks, J -> C channels)
    o_d = Conv3x3_dilation=d(f), d in (3, 6, 12, 18, 24)      (18·J offset channels each)
    H̃_v^n = mean_d DeformConv3x3_d(h_v, o_d)      (J deformable groups, J x J x 3 x 3 weight each)

The warp reads the OWN heatmap ``h_v`` (not Φ), as in the official code; the output is the plain mean of
the five branches (official ``0.2 * sum``; the paper writes a sum, which only rescales the heatmap).

Initialisation differs from the official code on purpose: offset convs are zero and every deformable
weight is the identity at the centre tap, so an untrained Warper returns ``h_v`` exactly and training
starts from the fusion-free own heatmap.

``offset_stride`` s > 1 is the cheap CPU option of cpu-budget.md: features are average-pooled by s,
offsets predicted there with dilations ``max(1, round(d / s))`` (the same reach in heatmap px) and
upsampled bilinearly to the heatmap size (offsets stay in heatmap px).

Implementations share one parameter set (:class:`WarperParams`): :class:`WarperReference` (per branch,
per tap, as the official code), :class:`Warper` (on the CPU in float32 the compiled kernel of :mod:`.kernel`,
which samples and mixes all branches in one pass; elsewhere per branch, all 9 taps of every joint in one
``grid_sample`` on a contiguous grid emitted by the offset conv and two upsampling matmuls, the branch mean
folded into the deformable weights) and :class:`WarperStrided`, the previous fast version kept as the
reference of the training-step benchmark. Stacking the five branches, or the 12 temporal modes, into one
``grid_sample`` call was measured slower on CPU: the grid of 12 modes (240 MB per branch at batch 4) no
longer stays in cache (benchmarks/train_step.py).
"""

from __future__ import annotations

from typing import Any, Sequence, cast

import torch
import torch.nn as nn
import torch.nn.functional as F

from ...errors import DwbenchError
from . import kernel
from .deform import deform_conv2d_reference, tap_base

DILATIONS = (3, 6, 12, 18, 24)


class BasicBlock(nn.Module):
    """ResNet basic block conv3x3-BN-ReLU-conv3x3-BN + skip, ReLU; (B, C_in, H, W) -> (B, C_out, H, W).

    A 1x1 conv + BN projects the skip when ``C_in != C_out`` (the official first block J -> C).
    """

    def __init__(self, c_in: int, c_out: int):
        super().__init__()
        self.conv1 = nn.Conv2d(c_in, c_out, 3, padding=1, bias=False)
        self.bn1 = nn.BatchNorm2d(c_out)
        self.conv2 = nn.Conv2d(c_out, c_out, 3, padding=1, bias=False)
        self.bn2 = nn.BatchNorm2d(c_out)
        self.skip = (nn.Sequential(nn.Conv2d(c_in, c_out, 1, bias=False), nn.BatchNorm2d(c_out))
                     if c_in != c_out else nn.Identity())

    def forward(self, x: torch.Tensor) -> torch.Tensor:
        y = F.relu(self.bn1(self.conv1(x)))
        return F.relu(self.bn2(self.conv2(y)) + self.skip(x))


class WarperParams(nn.Module):
    """The parameters of one Warper and its offset prediction (shared by both implementations).

    Args:
        n_joints: J, heatmap channels (one deformable group per joint).
        channels: C, width of the residual blocks (official 128).
        blocks: number of BasicBlocks (official 20).
        dilations: dilation of each offset/warp branch in heatmap px.
        offset_stride: s, resolution divisor of the offset prediction (1 = faithful).
    """

    def __init__(self, n_joints: int, channels: int = 32, blocks: int = 4,
                 dilations: tuple[int, ...] = DILATIONS, offset_stride: int = 1):
        super().__init__()
        if n_joints < 1 or channels < 1 or blocks < 1 or offset_stride < 1 or not dilations:
            raise DwbenchError(f"Warper: n_joints, channels, blocks, offset_stride must be >= 1 and dilations "
                               f"non-empty, got {n_joints}, {channels}, {blocks}, {offset_stride}, {dilations}")
        self.n_joints, self.channels, self.blocks = n_joints, channels, blocks
        self.dilations = tuple(int(d) for d in dilations)
        self.offset_stride = int(offset_stride)
        self.features = nn.Sequential(*[BasicBlock(n_joints if i == 0 else channels, channels)
                                        for i in range(blocks)])
        s = self.offset_stride
        self.offset_dilations = tuple(max(1, round(d / s)) for d in self.dilations)
        # a ModuleList (registered, saved); typed as the Conv2d it holds, which mypy sees as plain Modules
        self.offset_convs = cast("Sequence[nn.Conv2d]", nn.ModuleList(
            nn.Conv2d(channels, 18 * n_joints, 3, padding=d, dilation=d, bias=False) for d in self.offset_dilations))
        for conv in self.offset_convs:
            nn.init.zeros_(conv.weight)
        w = torch.zeros(len(self.dilations), n_joints, n_joints, 3, 3)
        w[:, torch.arange(n_joints), torch.arange(n_joints), 1, 1] = 1.0
        self.deform_weight = nn.Parameter(w)  # (D, J_out, J_in, 3, 3)

    def config(self) -> dict:
        return {"n_joints": self.n_joints, "channels": self.channels, "blocks": self.blocks,
                "dilations": list(self.dilations), "offset_stride": self.offset_stride}

    def _check(self, phi: torch.Tensor, x: torch.Tensor) -> None:
        if phi.dim() != 4 or phi.shape != x.shape or phi.shape[1] != self.n_joints:
            raise DwbenchError(f"Warper: Φ and x must both be (B, {self.n_joints}, H, W), "
                               f"got {tuple(phi.shape)} and {tuple(x.shape)}")

    def pooled_features(self, phi: torch.Tensor) -> torch.Tensor:
        """Residual features of Φ (B, J, H, W) -> (B, C, H/s, W/s)."""
        f = self.features(phi)
        if self.offset_stride > 1:
            f = F.avg_pool2d(f, self.offset_stride, ceil_mode=True)
        return f

    def upsample(self, o: torch.Tensor, size: tuple[int, ...]) -> torch.Tensor:
        """Offsets from the pooled map to heatmap resolution (identity when s = 1)."""
        if self.offset_stride == 1:
            return o
        return F.interpolate(o, size=size, mode="bilinear", align_corners=False)


def _linear_weights(n_in: int, n_out: int, device, dtype) -> torch.Tensor:
    """(n_out, n_in) matrix of ``F.interpolate``'s 1-D linear weights (``align_corners=False``): bilinear
    upsampling is separable, so two such matmuls reproduce it."""
    eye = torch.eye(n_in, dtype=dtype, device=device)[None]
    return F.interpolate(eye, size=n_out, mode="linear", align_corners=False)[0].T.contiguous()


class WarperReference(WarperParams):
    """Straightforward Warper: each branch's offsets, then a per-tap deformable conv (tests, benchmarks)."""

    def forward(self, phi: torch.Tensor, x: torch.Tensor) -> torch.Tensor:
        """Φ (B, J, H, W) fused − own, x (B, J, H, W) own heatmap -> warped heatmap (B, J, H, W)."""
        self._check(phi, x)
        f = self.pooled_features(phi)
        outs = []
        for d, conv, w in zip(self.dilations, self.offset_convs, self.deform_weight):
            o = self.upsample(conv(f), x.shape[2:])
            outs.append(deform_conv2d_reference(x, o, w, dilation=d, padding=d, deformable_groups=self.n_joints))
        return torch.stack(outs).mean(0)


class Warper(WarperParams):
    """Fast Warper, same parameters and output as :class:`WarperReference` (to float rounding).

    Per branch: the offset conv's weights are permuted and scaled at call time so that it emits, per joint and
    tap, normalised ``(x, y)`` grid offsets; the upsampling to heatmap resolution (``offset_stride > 1``) is
    two matmuls that leave the grid in ``grid_sample``'s own contiguous ``(B*J, 9*H, W, 2)`` layout with the
    undeformed taps added out of place. :class:`WarperStrided` fed ``grid_sample`` a strided view and added
    the taps in place on a view, which cost full-size layout copies forward and backward (a third of a
    training step) and a slower strided read. One ``grid_sample`` per branch for all joints and taps, then one
    (J, 9J) matmul per branch with the branch mean folded into the weights.
    """

    #: warp with the compiled kernel where it can (False: always the PyTorch code, e.g. to compare the two)
    use_kernel = True

    def __init__(self, *args: Any, **kwargs: Any) -> None:
        super().__init__(*args, **kwargs)
        self._base_cache: dict = {}
        self._up_cache: dict = {}
        self._rep_cache: dict = {}
        self._tables: dict = {}

    def _upsampler(self, h: int, w: int, H: int, W: int, device, dtype) -> tuple[torch.Tensor, torch.Tensor]:
        """``F.interpolate``'s bilinear weights (``align_corners=False``) as (H, h) and, for interleaved
        ``(x, y)`` pairs, ``kron(U_w, I_2)^T`` (2w, 2W)."""
        key = (h, w, H, W, device, dtype)
        if key not in self._up_cache:
            eye2 = torch.eye(2, dtype=dtype, device=device)
            kron = torch.kron(_linear_weights(w, W, device, dtype), eye2).T.contiguous()
            self._up_cache = {key: (_linear_weights(h, H, device, dtype), kron)}
        return self._up_cache[key]

    def _base(self, H: int, W: int, device, dtype) -> torch.Tensor:
        """Normalised undeformed grid (D, 9, H, W, 2) as ``(x, y)`` for every branch."""
        key = (H, W, device, dtype)
        if key not in self._base_cache:
            scale = torch.tensor([2.0 / max(W - 1, 1), 2.0 / max(H - 1, 1)], dtype=dtype, device=device)
            self._base_cache = {key: torch.stack([tap_base(3, 3, H, W, d, d, device, dtype).flip(-1) * scale - 1.0
                                                  for d in self.dilations])}
        return self._base_cache[key]

    def grid(self, o: torch.Tensor, i: int, H: int, W: int) -> torch.Tensor:
        """Sampling grid (N, 9*H, W, 2) of branch ``i`` from offsets ``o`` (N, 9, 2, h, w) in normalised
        ``(x, y)`` units at the pooled resolution: upsampled along h (small batched matmul), laid out
        ``(x, y)``-last (a copy of a quarter of the grid), upsampled along w with the undeformed taps added in
        the same matmul (``addmm``), so the full-size grid is written once."""
        N, _, _, h, w = o.shape
        base = self._base(H, W, o.device, o.dtype)[i]                                  # (9, H, W, 2)
        if self.offset_stride == 1:
            return (o.permute(0, 1, 3, 4, 2) + base).reshape(N, 9 * H, W, 2)
        Uh, KwT = self._upsampler(h, w, H, W, o.device, o.dtype)
        t = (Uh @ o.view(N * 18, h, w)).view(N, 9, 2, H, w).permute(0, 1, 3, 4, 2)     # (N, 9, H, w, 2)
        key = ("rep", i, N, H, W, o.device, o.dtype)
        if key not in self._rep_cache:  # the taps repeated for the batch: addmm adds them while it writes
            self._rep_cache = {k: v for k, v in self._rep_cache.items() if k[2:] == key[2:]}
            self._rep_cache[key] = base.expand(N, 9, H, W, 2).reshape(N * 9 * H, 2 * W)
        return torch.addmm(self._rep_cache[key], t.reshape(N * 9 * H, 2 * w), KwT).view(N, 9 * H, W, 2)

    def offset_weight(self, i: int, H: int, W: int) -> torch.Tensor:
        """Branch ``i``'s offset-conv weight (18J, C, 3, 3) permuted and scaled so that the conv emits, per joint
        and tap, normalised ``(x, y)`` grid offsets for a (H, W) heatmap: the official channel j*18 + 2k + c
        (c: 0 = dy, 1 = dx) becomes j*18 + 2k + c' (c': 0 = x, 1 = y) in ``grid_sample``'s units."""
        conv, J = self.offset_convs[i], self.n_joints
        scale = conv.weight.new_tensor([2.0 / max(W - 1, 1), 2.0 / max(H - 1, 1)]).view(1, 1, 2, 1, 1, 1)
        return (conv.weight.view(J, 9, 2, *conv.weight.shape[1:]).flip(2) * scale).view_as(conv.weight)

    def offsets(self, phi: torch.Tensor) -> list[torch.Tensor]:
        """Φ (B, J, H, W) -> per branch the normalised ``(x, y)`` tap offsets (B, 18J, h, w) at the pooled
        resolution (h, w) = (H, W) / ``offset_stride``."""
        H, W = phi.shape[-2:]
        f = self.pooled_features(phi)
        return [F.conv2d(f, self.offset_weight(i, H, W), padding=conv.padding, dilation=conv.dilation)
                for i, conv in enumerate(self.offset_convs)]

    def warp(self, offsets: list[torch.Tensor], x: torch.Tensor) -> torch.Tensor:
        """The deformable warp of own heatmap x (B, J, H, W) by per-branch ``offsets`` (B, 18J, h, w)
        (:meth:`offsets`) -> (B, J, H, W): one ``grid_sample`` per branch for all joints and taps, then one
        (J, 9J) matmul per branch with the branch mean folded into the weights."""
        B, J, H, W = x.shape
        D = len(offsets)
        src = x.reshape(B * J, 1, H, W)
        out = None
        for i, (o, wd) in enumerate(zip(offsets, self.deform_weight)):
            grid = self.grid(o.reshape(B * J, 9, 2, *o.shape[-2:]), i, H, W)
            smp = F.grid_sample(src, grid, mode="bilinear", padding_mode="zeros", align_corners=True)
            # (B*J, 1, 9*H, W) = (B, J_in*9, H*W); bmm on the expanded weight (a broadcast matmul copied smp
            # twice in its backward)
            y = torch.bmm((wd / D).reshape(1, J, J * 9).expand(B, -1, -1), smp.view(B, J * 9, H * W))
            out = y if out is None else out + y
        assert out is not None      # one branch per dilation, and there is at least one
        return out.view(B, J, H, W)

    def warp_kernel(self, phi: torch.Tensor, x: torch.Tensor) -> torch.Tensor:
        """:meth:`forward` through the compiled kernel (:mod:`.kernel`): the offset convs emit their official
        ``(dy, dx)`` px offsets, which the kernel upsamples, samples and mixes in one pass."""
        B, J, H, W = x.shape
        f = self.pooled_features(phi)
        h, w = f.shape[-2:]
        off = torch.stack([conv(f) for conv in self.offset_convs]).view(len(self.dilations), B, J, 9, 2, h, w)
        if (h, w, H, W) not in self._tables:
            self._tables = {(h, w, H, W): kernel.upsample_tables(h, w, H, W)}
        return kernel.deform_warp(x, off, self.deform_weight, self.dilations, self._tables[(h, w, H, W)])

    def forward(self, phi: torch.Tensor, x: torch.Tensor) -> torch.Tensor:
        """Φ (B, J, H, W) fused − own, x (B, J, H, W) own heatmap -> warped heatmap (B, J, H, W).

        The compiled kernel where :func:`.kernel.usable` (CPU float32, ``use_kernel``), else the PyTorch code
        (:meth:`offsets` + :meth:`warp`): the same warp to float rounding."""
        self._check(phi, x)
        if self.use_kernel and kernel.usable(x):
            return self.warp_kernel(phi, x)
        return self.warp(self.offsets(phi), x)


class WarperStrided(WarperParams):
    """The strided-view Warper :class:`Warper` replaced, kept as the reference of the training-step benchmark
    and its tests: same parameters and output as :class:`Warper`, about 1.5x slower to train.

    The offset convs' output channels are permuted (and scaled) at call time so they emit, per joint,
    normalised ``(x, y)`` grid offsets directly; the undeformed tap grid is added in place, and each
    branch's grid is a strided view read by ``grid_sample`` without a transpose copy (one call per
    branch for all joints and taps, then one (J, 9J) matmul per branch).
    """

    def __init__(self, *args: Any, **kwargs: Any) -> None:
        super().__init__(*args, **kwargs)
        self._base_cache: dict = {}
        self._up_cache: dict = {}

    def _upsample(self, o: torch.Tensor, H: int, W: int) -> torch.Tensor:
        """:meth:`upsample` as two small matmuls (bilinear is separable): ``F.interpolate`` on these
        306-channel maps spent most of its time in an internal layout copy (measured ~5x slower)."""
        if self.offset_stride == 1:
            return o
        h, w = o.shape[-2:]
        key = ("up", h, w, H, W, o.device, o.dtype)
        if key not in self._up_cache:
            self._up_cache = {key: (_linear_weights(h, H, o.device, o.dtype),
                                    _linear_weights(w, W, o.device, o.dtype))}
        Uh, Uw = self._up_cache[key]
        return Uh @ o @ Uw.T

    def _base(self, H: int, W: int, device, dtype) -> torch.Tensor:
        """Normalised undeformed grid (D, 2 [x, y], 9, H, W) for every branch."""
        key = (H, W, device, dtype)
        if key not in self._base_cache:
            scale = torch.tensor([2.0 / max(W - 1, 1), 2.0 / max(H - 1, 1)], dtype=dtype, device=device)
            bases = [tap_base(3, 3, H, W, d, d, device, dtype).flip(-1) * scale - 1.0 for d in self.dilations]
            self._base_cache = {key: torch.stack(bases).permute(0, 4, 1, 2, 3).contiguous()}
        return self._base_cache[key]

    def forward(self, phi: torch.Tensor, x: torch.Tensor) -> torch.Tensor:
        """Φ (B, J, H, W) fused − own, x (B, J, H, W) own heatmap -> warped heatmap (B, J, H, W)."""
        self._check(phi, x)
        B, J, H, W = x.shape
        D = len(self.dilations)
        f = self.pooled_features(phi)
        # Official channel j*18 + 2k + c (c: 0 = dy, 1 = dx) -> ours j*18 + c'*9 + k with c' 0 = x, 1 = y,
        # scaled to grid_sample's normalised units, so the conv output is the grid in (J, 2, 9, H, W) order.
        scale = x.new_tensor([2.0 / max(W - 1, 1), 2.0 / max(H - 1, 1)])
        base = self._base(H, W, x.device, x.dtype)
        wt_all = self.deform_weight / D  # (D, J_out, J_in, 3, 3): the branch mean folded into the weights
        out = None
        for conv, b, w in zip(self.offset_convs, base, wt_all):
            wo = conv.weight.view(J, 9, 2, -1).flip(2).transpose(1, 2) * scale.view(1, 2, 1, 1)
            o = F.conv2d(f, wo.reshape(18 * J, *conv.weight.shape[1:]), padding=conv.padding,
                         dilation=conv.dilation)
            # In place: neither conv nor matmul keeps its output for backward.
            grid = self._upsample(o, H, W).view(B, J, 2, 9, H, W).add_(b)
            # (B*J, 9*H, W, 2) as a strided view: grid_sample reads strided coordinates, and stacking the
            # five branches for one call would cost a full copy of the grid (measured slower).
            grid = grid.view(B * J, 2, 9 * H, W).permute(0, 2, 3, 1)
            smp = F.grid_sample(x.reshape(B * J, 1, H, W), grid, mode="bilinear", padding_mode="zeros",
                                align_corners=True)  # (B*J, 1, 9*H, W) = (B, J_in*9, H*W)
            y = w.reshape(J, J * 9) @ smp.view(B, J * 9, H * W)
            out = y if out is None else out + y
        assert out is not None      # one branch per dilation, and there is at least one
        return out.view(B, J, H, W)
