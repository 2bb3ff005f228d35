"""Groups of a schedule as DenseWarper sees them, and their inputs read from a store.

A *group* is M captures, one per view, ordered by capture time: ``frames[r]`` is the frame of the capture of
time rank ``r`` and ``views[r]`` its view. The temporal mode of a warp is the pair (source rank, target rank),
so one trained model serves the paper's block groups (interleaved: rank = view), the sliding window (the newest
capture has rank M-1, whatever its view) and non-uniform windows (ranks by time inside the window).

Two groupings of a schedule:

``block``
    The paper's groups: each group of M captures outputs a pose at each of its M capture frames, using the
    whole group (captures after the output frame included).
``sliding``
    The paper's sliding window: each new capture forms a group with the latest capture of every other view and
    outputs the pose of its own frame at once (causal; what ``--stream`` runs).
"""

from __future__ import annotations

from dataclasses import dataclass
from typing import cast

import numpy as np
import torch

from ...errors import DwbenchError
from ...geometry.camera import Camera
from .fusion import epipolar_max, fuse_official, fuse_paper

GROUPINGS = ("block", "sliding")


@dataclass(frozen=True)
class Group:
    """M captures in time order.

    Attributes:
        frames: (M,) int, frame of the capture of each time rank.
        views: (M,) int, view of each time rank (a permutation of 0..M-1).
        targets: (R,) int, the ranks whose frames this group outputs (block: all; sliding: the newest).
    """

    frames: np.ndarray
    views: np.ndarray
    targets: np.ndarray


def _ordered(frames_by_view: np.ndarray) -> tuple[np.ndarray, np.ndarray]:
    order = np.argsort(frames_by_view, kind="stable")
    return frames_by_view[order].astype(np.int64), order.astype(np.int64)


def schedule_groups(schedule, grouping: str = "block") -> list[Group]:
    """The groups of ``schedule`` (a :class:`dwbench.schedule.Schedule` of kind interleaved or nonuniform).

    Block groups with a dropped capture are skipped (their frames are still output by the sliding grouping);
    sliding groups start once every view has captured.
    """
    if grouping not in GROUPINGS:
        raise DwbenchError(f"grouping must be one of {', '.join(GROUPINGS)}, got {grouping!r}")
    if schedule.kind not in ("interleaved", "nonuniform"):
        raise DwbenchError(f"densewarper needs sparse interleaved input (interleaved or nonuniform schedule), "
                           f"got {schedule.kind!r}")
    M = schedule.n_views
    out = []
    if grouping == "block":
        for frames_by_view in schedule.groups():
            if np.any(frames_by_view < 0):
                continue
            frames, views = _ordered(np.asarray(frames_by_view))
            out.append(Group(frames, views, np.arange(M)))
    else:
        for frames_by_view in schedule.sliding_groups():
            if np.any(frames_by_view < 0):
                continue
            frames, views = _ordered(np.asarray(frames_by_view))
            out.append(Group(frames, views, np.array([M - 1])))
    return out


def output_frames_of(groups: list[Group]) -> np.ndarray:
    """(N,) the frame each (group, target) pair outputs, in group order."""
    return np.concatenate([g.frames[g.targets] for g in groups]) if groups else np.zeros(0, np.int64)


@dataclass
class GroupInputs:
    """What the model needs for a batch of groups (all in time-rank order).

    Attributes:
        h: (B, M, J, H, W) float32 captured heatmaps, rank r's from its own capture in its own crop.
        fused: (B, M, M, J, H, W) fused maps Ĥ (rank v, frame slot n).
        affines: (B, M, 2, 3) image px -> heatmap px affine of each rank's capture crop.
    """

    h: torch.Tensor
    fused: torch.Tensor
    affines: np.ndarray


def group_inputs(seq, source: str, groups: list[Group], fusion: str = "paper", lam: float = 0.5) -> GroupInputs:
    """Read heatmaps and fuse them across views for each group (no learned parameters here).

    ``fusion``: ``"paper"`` (Ĥ_v^n = λ H_v^n + (1-λ)/M Σ_u max_epiline H_u^n) or ``"official"``
    (0.5 E[v, u_n] + 0.5 h_v), see :mod:`.fusion`; ``"none"`` skips fusion (``fused`` is ``h`` replicated).
    """
    if not seq.has_heatmaps(source):
        raise DwbenchError(f"{seq.name}: source {source!r} has no heatmaps; prepare the store with "
                           f"--heatmaps params or dense")
    size = seq.heatmap_size(source)
    views = np.stack([g.views for g in groups])
    frames = np.stack([g.frames for g in groups])
    B, M = views.shape
    h = torch.from_numpy(seq.heatmaps_at(source, views.reshape(-1), frames.reshape(-1)))
    h = h.view(B, M, *h.shape[1:])
    all_affines = seq.heatmap_affine(source)
    affines = all_affines[views, frames].astype(np.float64)
    if fusion == "none":  # nothing reads the fused maps (ablation none): skip the epipolar work
        return GroupInputs(h=h, fused=h.unsqueeze(2).expand(B, M, M, *h.shape[2:]), affines=affines)
    fused = []
    for b in range(B):
        cams = [seq.cameras[int(v)].with_affine(affines[b, r], (size, size)) for r, v in enumerate(views[b])]
        E = epipolar_max(h[b], cams)
        fused.append(fuse_paper(h[b], E, lam) if fusion == "paper" else fuse_official(h[b], E))
    return GroupInputs(h=h, fused=torch.stack(fused), affines=affines)


def seen_joints(h: torch.Tensor) -> torch.Tensor:
    """(*, J) bool: whether each captured heatmap (*, J, H, W) has any mass. A joint its view did not see
    (confidence 0) reads as an empty map (:meth:`dwbench.data.store.Sequence.heatmaps_at`)."""
    return h.flatten(-2).amax(-1) > 0


def decode_targets(refined: torch.Tensor, groups: list[Group], affines: np.ndarray, cameras: list[Camera],
                   weighted: bool = False, seen: torch.Tensor | None = None) -> np.ndarray:
    """Triangulate the output frames of a batch of groups.

    Args:
        refined: (B, M, M, J, H, W) dense heatmaps (rank v, frame slot n).
        groups: the B groups; ``affines`` (B, M, 2, 3) their crops (time-rank order).
        cameras: the sequence's M original-image cameras (view order).
        weighted: weight each view by its heatmap peak (else the official unweighted DLT).
        seen: optional (B, M, J) bool, whether rank r's captured heatmap of joint j has any mass
            (:func:`seen_joints`); a rank whose capture did not see the joint is left out of that joint's DLT at
            every frame slot (its fused or warped map holds only what the other views saw). An empty map
            decodes to a placeholder with peak 0, which the DLT leaves out as well.

    Returns:
        (N, J, 3) float32 world mm, one pose per (group, target) in order; NaN for a joint that fewer than 2
        views saw.
    """
    from ...geometry.triangulation import triangulate_cameras
    from ...data.heatmaps import soft_argmax_windowed
    from .decode import heatmap_to_image

    uv_rows, w_rows, s_rows = [], [], []
    for b, g in enumerate(groups):
        hm = refined[b, :, g.targets]                                   # (M ranks, R, J, H, W)
        coords, peak = soft_argmax_windowed(hm)                          # (M, R, J, 2), (M, R, J)
        A = torch.from_numpy(affines[b]).to(coords.device, coords.dtype)[:, None]      # (M, 1, 2, 3)
        uv_b = heatmap_to_image(coords, A.expand(-1, len(g.targets), -1, -1))
        inv = np.argsort(g.views)                                       # rank of each view
        uv_rows.append(uv_b[inv].detach().cpu().numpy())
        w_rows.append(peak[inv].detach().cpu().numpy())
        if seen is not None:
            s_rows.append(np.broadcast_to(seen[b].cpu().numpy()[inv][:, None], peak.shape))
    uv = np.concatenate(uv_rows, axis=1)                                # (M views, N, J, 2)
    w = np.concatenate(w_rows, axis=1) if weighted else (np.concatenate(w_rows, axis=1) > 0.01)
    if seen is not None:
        w = w * np.concatenate(s_rows, axis=1)
    X = triangulate_cameras(cameras, uv.astype(np.float64), w.astype(np.float64))
    return X.astype(np.float32)


def target_keypoints(seq, groups: list[Group], affines: np.ndarray, size: int,
                     target: str = "target-frame") -> tuple[np.ndarray, np.ndarray]:
    """GT 2D joints the refined heatmaps should peak at, in heatmap px of each rank's own crop.

    Args:
        target: ``"target-frame"`` (frame slot n's pose seen by rank v's camera; the paper's intent) or
            ``"own-frame"`` (rank v's own frame for every slot, as the official code's loss does;
            reference-implementation.md §7.1).

    Returns:
        keypoints (B, M, M, J, 2) heatmap px and weights (B, M, M, J): 1 where the joint lies inside the heatmap.
    """
    from ...geometry.camera import apply_affine, project

    B, M = len(groups), len(groups[0].views)
    gt = seq.gt3d
    out = np.zeros((B, M, M, gt.shape[1], 2), np.float32)
    for b, g in enumerate(groups):
        for r, v in enumerate(g.views):
            frames = g.frames if target == "target-frame" else np.full(M, g.frames[r])
            uv = project(seq.cameras[int(v)], gt[frames])                # (M slots, J, 2) image px
            out[b, r] = apply_affine(affines[b, r][None], uv)
    inside = cast(np.ndarray, (out >= 0).all(-1) & (out <= size - 1).all(-1))   # of a 5-D out: an array
    return out, inside.astype(np.float32)
