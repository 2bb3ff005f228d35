"""Heatmaps -> 2D joints, and the 2D losses of DenseWarper (reference-implementation.md §1.4, §5).

Constants of the official code are given at its 96x96 heatmaps (sigma 3 px); they scale with the heatmap
size here: at 64x64 the soft-argmax window radius 7.5 px becomes 5 px and the loss scale c = 8 px becomes
5.33 px, so both mean the same fraction of the crop.
"""

from __future__ import annotations

import torch

from ...data.heatmaps import OFFICIAL_SIZE
from ...errors import DwbenchError

def invert_affine_torch(A: torch.Tensor) -> torch.Tensor:
    """Inverse of affines (*, 2, 3) -> (*, 2, 3) (torch twin of ``dwbench.geometry.camera.invert_affine``)."""
    L = torch.linalg.inv(A[..., :2])
    return torch.cat([L, -(L @ A[..., 2:])], dim=-1)


def heatmap_to_image(coords: torch.Tensor, affine: torch.Tensor) -> torch.Tensor:
    """Heatmap px (*, J, 2) -> image px (*, J, 2), with ``affine`` (*, 2, 3) the image -> heatmap map of the
    crop (e.g. ``crop_affine``)."""
    if affine.shape[-2:] != (2, 3) or coords.shape[-1] != 2:
        raise DwbenchError(f"heatmap_to_image: coords (*, J, 2), affine (*, 2, 3), got {tuple(coords.shape)}, "
                           f"{tuple(affine.shape)}")
    inv = invert_affine_torch(affine.to(coords.dtype))
    return coords @ inv[..., :2].transpose(-1, -2) + inv[..., None, :, 2]


def joint_2d_smooth_loss(pred: torch.Tensor, target: torch.Tensor, weight: torch.Tensor,
                         heatmap_size: int = 64, alpha: float = -10.0, c: float | None = None) -> torch.Tensor:
    """Barron's general robust loss on the per-joint L1 distance, x 1000 mean (official ``Joint2dSmoothLoss``).

    ``d = |dx| + |dy|`` (heatmap px); ``rho(d) = (|a|-2)/a * (((d/c)^2 / |a-2| + 1)^(a/2) - 1)``.

    Args:
        pred, target: (*, J, 2) heatmap px; weight: (*, J), joints with weight < 0.5 contribute 0 but
            still count in the mean (as in the official code).
        heatmap_size: heatmap side in px; sets the default ``c = 8 * heatmap_size / 96``.
        alpha: Barron's shape (official -10); c: scale in heatmap px (overrides the default).

    Returns:
        scalar loss.
    """
    if pred.shape != target.shape or pred.shape[:-1] != weight.shape:
        raise DwbenchError(f"joint_2d_smooth_loss: pred, target (*, J, 2) and weight (*, J) disagree: "
                           f"{tuple(pred.shape)}, {tuple(target.shape)}, {tuple(weight.shape)}")
    c = 8.0 * heatmap_size / OFFICIAL_SIZE if c is None else float(c)
    d = (pred - target).abs().sum(-1)
    rho = (abs(alpha) - 2) / alpha * (((d / c) ** 2 / abs(alpha - 2) + 1) ** (alpha / 2) - 1)
    return (rho * (weight >= 0.5)).mean() * 1000.0


def joint_2d_l1_loss(pred: torch.Tensor, target: torch.Tensor, weight: torch.Tensor) -> torch.Tensor:
    """Mean per-joint L1 distance ``|dx| + |dy|`` in heatmap px (joints with weight < 0.5 count as 0, as in
    :func:`joint_2d_smooth_loss`).

    The official robust loss saturates: at 64x64 its gradient peaks near c (5 px), is a sixth of that at 16 px
    and 1/250 at 30 px, so a joint that moved that far between its view's capture and the target frame gives the
    Warper almost no gradient. L1's gradient does not depend on the distance, so large motions (intervals of 6
    and more) are pulled on as hard as small ones.

    Args:
        pred, target: (*, J, 2) heatmap px; weight: (*, J).

    Returns:
        scalar loss (heatmap px).
    """
    if pred.shape != target.shape or pred.shape[:-1] != weight.shape:
        raise DwbenchError(f"joint_2d_l1_loss: pred, target (*, J, 2) and weight (*, J) disagree: "
                           f"{tuple(pred.shape)}, {tuple(target.shape)}, {tuple(weight.shape)}")
    return ((pred - target).abs().sum(-1) * (weight >= 0.5)).mean()


#: the 2D training losses by name (``--option loss=...`` of DenseWarper's training)
LOSSES = ("robust", "l1")


def loss_fn(name: str, heatmap_size: int):
    """The loss ``name`` of :data:`LOSSES` as ``f(pred, target, weight) -> scalar`` at this heatmap size."""
    if name == "robust":
        return lambda pred, target, weight: joint_2d_smooth_loss(pred, target, weight, heatmap_size=heatmap_size)
    if name == "l1":
        return joint_2d_l1_loss
    raise DwbenchError(f"loss must be one of {', '.join(LOSSES)}, got {name!r}")
