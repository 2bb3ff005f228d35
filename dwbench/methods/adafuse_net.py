"""AdaFuse's learned part: the per-view, per-joint weight network and the weighted epipolar fusion.

AdaFuse (Zhang et al., IJCV 2021; official code ``zhezh/adafuse-3d-human-pose``, digested in
``adafuse-reference.md`` §1.5-1.6) fuses each view's heatmap with the other views' heatmaps warped along epipolar
lines, each view weighted per joint by :class:`ViewWeightNet`. Everything here is pure and batched:

* :func:`normalise_heatmaps` - divide each map by its own maximum ``maxv`` (maps with ``maxv <= 0.01`` vanish);
* :func:`consistency_features` - the geometric-consistency input ``exp(-sqrt(Sampson distance))`` of each view's
  2D joint against every other view's, with the confidence channel (the official "own maxv repeated" quirk, or
  the other view's ``maxv``);
* :class:`ViewWeightNet` - heatmap-appearance branch + consistency branch -> MLP -> sigmoid, widths configurable
  (:data:`OFFICIAL_WIDTHS` has 1,023,105 trainable parameters; :data:`CPU_WIDTHS` trains in minutes on 2 cores);
* :func:`fuse_heatmaps` - ``fused_v = w_v hm_v + sum_{o != v} w_o warp_{o->v}``.
"""

from __future__ import annotations

from dataclasses import asdict, dataclass

import numpy as np
import torch
from torch import nn

from ..errors import DwbenchError
from ..geometry.epipolar import sampson_distance

#: Heatmaps whose maximum is at or below this are "not detected" (weight 0, left out of the DLT), as in the code.
MAXV_THRESHOLD = 0.01


@dataclass(frozen=True)
class WeightNetWidths:
    """Layer widths of :class:`ViewWeightNet`.

    Attributes:
        conv: channels of the two 3x3 convolutions of the heatmap branch (official 256).
        heatmap_feature: width of the heatmap branch's 1x1 output (official 128).
        dist: channels of the consistency branch's two 1x1 convolutions (official 256).
        mlp: hidden widths of the output MLP (official (512, 256)).
    """

    conv: int = 256
    heatmap_feature: int = 128
    dist: int = 256
    mlp: tuple[int, ...] = (512, 256)

    def to_dict(self) -> dict:
        d = asdict(self)
        d["mlp"] = list(self.mlp)
        return d

    @classmethod
    def from_dict(cls, d: dict) -> "WeightNetWidths":
        try:
            return cls(conv=int(d["conv"]), heatmap_feature=int(d["heatmap_feature"]), dist=int(d["dist"]),
                       mlp=tuple(int(m) for m in d["mlp"]))
        except (KeyError, TypeError, ValueError):
            raise DwbenchError(f"ViewWeightNet widths need conv, heatmap_feature, dist, mlp; got {d!r}") from None


OFFICIAL_WIDTHS = WeightNetWidths()
#: About 1/16 of the official convolution cost per map: the official 256->256 3x3 conv alone is ~92 GMAC per
#: 4-view frame at 96x96 (adafuse-reference.md §1.5), far beyond a 2-core CPU training budget.
CPU_WIDTHS = WeightNetWidths(conv=16, heatmap_feature=32, dist=32, mlp=(64, 32))
WIDTH_PRESETS = {"official": OFFICIAL_WIDTHS, "cpu": CPU_WIDTHS}


def parse_widths(widths: "str | dict | WeightNetWidths") -> WeightNetWidths:
    """Widths from a preset name (``official``, ``cpu``), a dict, or ``"conv,heatmap_feature,dist,mlp1,mlp2..."``."""
    if isinstance(widths, WeightNetWidths):
        return widths
    if isinstance(widths, dict):
        return WeightNetWidths.from_dict(widths)
    if widths in WIDTH_PRESETS:
        return WIDTH_PRESETS[widths]
    try:
        parts = [int(p) for p in str(widths).split(",")]
    except ValueError:
        parts = []
    if len(parts) < 4 or min(parts) < 1:
        raise DwbenchError(f"--width must be 'official', 'cpu' or 'conv,heatmap_feature,dist,mlp1[,mlp2...]' "
                           f"(positive integers), got {widths!r}")
    return WeightNetWidths(conv=parts[0], heatmap_feature=parts[1], dist=parts[2], mlp=tuple(parts[3:]))


class ViewWeightNet(nn.Module):
    """Per-view, per-joint fusion weight in (0, 1) (adafuse-reference.md §1.5).

    Heatmap branch (one joint map at a time): Conv3x3(1->c) BN MaxPool2 ReLU, Conv3x3(c->c) BN MaxPool2 ReLU,
    global average pool, Conv1x1(c->f) BN ReLU. Consistency branch (one (view, joint) with its V-1 other views):
    Conv1d_k1(2->d) BN ReLU Conv1d_k1(d->d) BN ReLU, mean over the other views. Then concat (f + d) ->
    Linear/ReLU ... -> Linear(->1) -> sigmoid. Weights are not normalised across views (as in the code), and are
    forced to 0 where the view's ``maxv <= 0.01``.
    """

    def __init__(self, widths: WeightNetWidths = CPU_WIDTHS):
        super().__init__()
        w = self.widths = widths
        c = w.conv
        self.heatmap_feature_net = nn.Sequential(
            nn.Conv2d(1, c, 3, padding=1), nn.BatchNorm2d(c), nn.MaxPool2d(2), nn.ReLU(inplace=True),
            nn.Conv2d(c, c, 3, padding=1), nn.BatchNorm2d(c), nn.MaxPool2d(2), nn.ReLU(inplace=True))
        self.joint_feature_net = nn.Sequential(
            nn.Conv2d(c, w.heatmap_feature, 1), nn.BatchNorm2d(w.heatmap_feature), nn.ReLU(inplace=True))
        self.dist_feature_net = nn.Sequential(
            nn.Conv1d(2, w.dist, 1), nn.BatchNorm1d(w.dist), nn.ReLU(inplace=True),
            nn.Conv1d(w.dist, w.dist, 1), nn.BatchNorm1d(w.dist), nn.ReLU(inplace=True))
        layers, width = [], w.heatmap_feature + w.dist
        for hidden in w.mlp:
            layers += [nn.Linear(width, hidden), nn.ReLU(inplace=True)]
            width = hidden
        self.conf_out = nn.Sequential(*layers, nn.Linear(width, 1), nn.Sigmoid())

    def forward(self, heatmaps: torch.Tensor, consistency: torch.Tensor, maxv: torch.Tensor) -> torch.Tensor:
        """Weights of every view and joint.

        Args:
            heatmaps: (B, V, J, H, W) each view's own (non-fused) heatmaps, any scale (detached here).
            consistency: (B, V, J, V-1, 2) from :func:`consistency_features`.
            maxv: (B, V, J) the heatmaps' maxima (0 weight where ``<= 0.01``).

        Returns:
            (B, V, J) weights in [0, 1).
        """
        if heatmaps.dim() != 5 or consistency.dim() != 5 or consistency.shape[-1] != 2:
            raise DwbenchError(f"ViewWeightNet needs heatmaps (B, V, J, H, W) and consistency (B, V, J, V-1, 2), "
                               f"got {tuple(heatmaps.shape)} and {tuple(consistency.shape)}")
        B, V, J, H, W = heatmaps.shape
        x = heatmaps.detach().reshape(B * V * J, 1, H, W)
        x = self.heatmap_feature_net(x).mean(dim=(2, 3), keepdim=True)
        x = self.joint_feature_net(x).flatten(1)                                   # (BVJ, f)
        d = consistency.reshape(B * V * J, V - 1, 2).transpose(1, 2)               # (BVJ, 2, V-1)
        d = self.dist_feature_net(d).mean(dim=2)                                   # (BVJ, d)
        w = self.conf_out(torch.cat([x, d], dim=1)).reshape(B, V, J)
        return torch.where(maxv > MAXV_THRESHOLD, w, torch.zeros((), dtype=w.dtype))


def count_parameters(model: nn.Module) -> int:
    """Number of trainable parameters."""
    return sum(p.numel() for p in model.parameters() if p.requires_grad)


def weightnet_macs(widths: WeightNetWidths, size: int, n_views: int, n_joints: int) -> int:
    """Multiply-accumulates of one :class:`ViewWeightNet` forward for one frame of ``n_views`` views with
    ``n_joints`` maps of ``size`` x ``size`` px (convolutions and linear layers; BN, pooling, ReLU not counted)."""
    c, s2 = widths.conv, (size // 2) ** 2
    per_map = size * size * c * 9 + s2 * c * c * 9 + c * widths.heatmap_feature
    per_view = (n_views - 1) * (2 * widths.dist + widths.dist * widths.dist)
    mlp, width = 0, widths.heatmap_feature + widths.dist
    for hidden in (*widths.mlp, 1):
        mlp, width = mlp + width * hidden, hidden
    return n_views * n_joints * (per_map + per_view + mlp)


# -- pure functions -----------------------------------------------------------------------------

def normalise_heatmaps(heatmaps: torch.Tensor) -> tuple[torch.Tensor, torch.Tensor]:
    """Divide each heatmap by its own maximum (adafuse-reference.md §1.6 step 1).

    Args:
        heatmaps: (*, H, W).

    Returns:
        ``(normalised (*, H, W), maxv (*,))``; maps with ``maxv <= 0.01`` are divided by 1e6 (the code's choice),
        which all but zeroes them.
    """
    maxv = heatmaps.flatten(-2).amax(dim=-1)
    scale = torch.where(maxv > MAXV_THRESHOLD, maxv, torch.full((), 1e6, dtype=maxv.dtype))
    return heatmaps / scale[..., None, None], maxv


def fuse_heatmaps(own: torch.Tensor, warped: torch.Tensor, weights: torch.Tensor) -> torch.Tensor:
    """AdaFuse's weighted epipolar fusion (adafuse-reference.md §1.6 step 3).

    ``fused_v = w_v * own_v + sum_{o != v} w_o * warped[v, o]``: the target view's weight multiplies its own map
    and each other view's weight multiplies that view's map warped into the target view.

    Args:
        own: (*, V, J, H, W) max-normalised heatmaps of each view.
        warped: (*, V, V, J, H, W) with ``warped[..., v, o, j]`` view o's map of joint j warped into view v
            (the epipolar max, ``dwbench.methods.densewarper.fusion.epipolar_max``); the diagonal is ignored.
        weights: (*, V, J) per-view, per-joint weights.

    Returns:
        (*, V, J, H, W) fused heatmaps (peaks up to about V: the weights are not normalised).
    """
    V = own.shape[-4]
    if warped.shape[-5:-3] != (V, V) or weights.shape[-2:] != own.shape[-4:-2]:
        raise DwbenchError(f"fuse_heatmaps: own (*, V, J, H, W), warped (*, V, V, J, H, W), weights (*, V, J) "
                           f"disagree: {tuple(own.shape)}, {tuple(warped.shape)}, {tuple(weights.shape)}")
    off_diagonal = 1.0 - torch.eye(V, dtype=own.dtype, device=own.device)
    # w_o for source o, zero on the diagonal: (*, V_target, V_source, J)
    w_src = weights[..., None, :, :] * off_diagonal[:, :, None]
    others = torch.einsum("...voj,...vojhw->...vjhw", w_src, warped)
    return weights[..., None, None] * own + others


def consistency_features(fundamental: np.ndarray, joints_px: np.ndarray, maxv: np.ndarray,
                         confidence: str = "own") -> np.ndarray:
    """Cross-view geometric-consistency input of :class:`ViewWeightNet` (adafuse-reference.md §1.5 item 2).

    For view v, joint j and each other view o (increasing o, v skipped): ``exp(-sqrt(d))`` with d the textbook
    (squared) Sampson distance in px^2 between view v's and view o's 2D joints under ``F_vo``, and a confidence.

    Args:
        fundamental: (V, V, 3, 3) with ``fundamental[v, o]`` satisfying ``x_v^T F x_o = 0`` for pinhole pixels of
            the original images (``fundamental_from_cameras(cam_o, cam_v)``); the diagonal is ignored.
        joints_px: (*, V, J, 2) decoded 2D joints, pinhole (undistorted) pixels of the original images.
        maxv: (*, V, J) heatmap maxima.
        confidence: ``"own"`` - view v's own ``maxv`` repeated for every o, faithful to the official code (whose
            variable name suggests the other view's was intended, §1.9); ``"other"`` - view o's ``maxv``.

    Returns:
        (*, V, J, V-1, 2) float32 ``[exp(-sqrt(d)), confidence]``.
    """
    if confidence not in ("own", "other"):
        raise DwbenchError(f"confidence must be 'own' (as the official code) or 'other', got {confidence!r}")
    x = np.asarray(joints_px, dtype=np.float64)
    m = np.asarray(maxv, dtype=np.float64)
    V = x.shape[-3]
    if fundamental.shape != (V, V, 3, 3) or m.shape != x.shape[:-1]:
        raise DwbenchError(f"consistency_features: fundamental (V, V, 3, 3), joints (*, V, J, 2), maxv (*, V, J) "
                           f"disagree: {fundamental.shape}, {x.shape}, {m.shape}")
    feats = []
    for v in range(V):
        per_view = []
        for o in range(V):
            if o == v:
                continue
            d = sampson_distance(fundamental[v, o], x[..., o, :, :], x[..., v, :, :], squared=True)
            conf = m[..., v, :] if confidence == "own" else m[..., o, :]
            per_view.append(np.stack([np.exp(-np.sqrt(np.maximum(d, 0.0))), conf], axis=-1))
        feats.append(np.stack(per_view, axis=-2))                                   # (*, J, V-1, 2)
    return np.stack(feats, axis=-4).astype(np.float32)
