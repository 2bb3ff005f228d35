"""The MCC-style keyframe interpolator (reconstructed; adafuse-reference.md §2.2): network and pure functions.

Keyframes are synchronised captures every ``K = V * interval`` frames whose poses were triangulated. A frame
between keyframes ``a`` and ``a + 1`` at fractional time ``s = (f - frame_a) / K`` in (0, 1) gets

    pose(f) = lerp(root_a, root_{a+1}, s) + lerp(rel_a, rel_{a+1}, s) + 4 s (1 - s) * residual

where ``rel`` are root-relative joints and ``residual`` (J, 3) mm comes from :class:`MCCNet`, a 1D temporal
convolution over a window of keyframes around the query. The root trajectory is interpolated linearly (the net
never moves it) and the gate ``4 s (1 - s)`` makes the output equal the keyframe poses at s = 0 and s = 1.
"""

from __future__ import annotations

import numpy as np
import torch
from torch import nn

from ..errors import DwbenchError

_UNIT_MM = 100.0  # scale of the network's inputs and outputs


class MCCNet(nn.Module):
    """Residual on top of linear interpolation from a window of keyframe poses.

    Args:
        n_joints: J.
        root: root joint index (its trajectory is interpolated linearly, not learned).
        window: W keyframes seen per query, W/2 up to and including the keyframe before it and W/2 from the one
            after it on (even, >= 2).
        width: channels of the temporal convolutions.
        layers: number of temporal convolutions (kernel 3 over the keyframe axis; all but the first residual).
    """

    def __init__(self, n_joints: int = 17, root: int = 0, window: int = 4, width: int = 128, layers: int = 3):
        super().__init__()
        if window < 2 or window % 2:
            raise DwbenchError(f"MCC window must be an even number of keyframes >= 2, got {window}")
        if layers < 1 or width < 1:
            raise DwbenchError(f"MCC needs layers >= 1 and width >= 1, got {layers}, {width}")
        self.n_joints, self.root, self.window = n_joints, root, window
        # Per keyframe: its root-relative joints and its time relative to the query (keyframe spacings).
        self.inp = nn.Conv1d(3 * n_joints + 1, width, 3, padding=1)
        self.blocks = nn.ModuleList(nn.Conv1d(width, width, 3, padding=1) for _ in range(layers - 1))
        self.out = nn.Linear(width * window, 3 * n_joints)
        # Start as plain linear interpolation: the untrained method is interp-linear exactly.
        nn.init.zeros_(self.out.weight)
        nn.init.zeros_(self.out.bias)

    def forward(self, keyposes: torch.Tensor, s: torch.Tensor) -> torch.Tensor:
        """Poses at fractional times between the two middle keyframes of each window.

        Args:
            keyposes: (B, W, J, 3) mm, world frame, keyframe poses of each query's window (edge-replicated at
                the sequence ends).
            s: (B,) fractional time in [0, 1] between keyframes ``W/2 - 1`` and ``W/2``.

        Returns:
            (B, J, 3) mm, world frame; equal to keyframe ``W/2 - 1`` at s = 0 and to ``W/2`` at s = 1.
        """
        B, W, J, _ = keyposes.shape
        if W != self.window or J != self.n_joints or s.shape != (B,):
            raise DwbenchError(f"MCCNet expects keyposes (B, {self.window}, {self.n_joints}, 3) and s (B,), got "
                               f"{tuple(keyposes.shape)} and {tuple(s.shape)}")
        root = keyposes[:, :, self.root:self.root + 1, :]
        rel = keyposes - root
        a, b = W // 2 - 1, W // 2
        s3 = s[:, None, None]
        base = (1 - s3) * keyposes[:, a] + s3 * keyposes[:, b]
        dt = torch.arange(W, dtype=s.dtype, device=s.device)[None, :] - a - s[:, None]      # (B, W)
        # Keyframes relative to the interpolated root-relative pose, in units of 10 cm: the residual is then
        # close to a linear function of the input (the keyframes' curvature), which a few steps can learn.
        base_rel = (1 - s3) * rel[:, a] + s3 * rel[:, b]
        x = (rel - base_rel[:, None]).reshape(B, W, 3 * J) / _UNIT_MM
        x = torch.cat([x, dt[..., None]], dim=-1).transpose(1, 2)
        h = torch.relu(self.inp(x))
        for conv in self.blocks:
            h = h + torch.relu(conv(h))
        residual = self.out(h.flatten(1)).reshape(B, J, 3) * _UNIT_MM
        # Zero the root's residual too: the root trajectory stays the linear one.
        residual = residual - residual[:, self.root:self.root + 1, :]
        return base + (4.0 * s * (1.0 - s))[:, None, None] * residual


def keyframe_windows(n_keys: int, segment: np.ndarray, window: int) -> np.ndarray:
    """Indices (N, W) of the keyframes in each query's window, clamped to ``[0, n_keys - 1]`` at the ends.

    Args:
        n_keys: G, number of keyframes.
        segment: (N,) int, the keyframe just before (or at) each query.
        window: W (even).
    """
    offsets = np.arange(window) - (window // 2 - 1)
    return np.clip(np.asarray(segment, dtype=np.int64)[:, None] + offsets, 0, n_keys - 1)


def query_positions(key_frames: np.ndarray, frames: np.ndarray) -> tuple[np.ndarray, np.ndarray]:
    """The keyframe segment and fractional time of each query frame.

    Args:
        key_frames: (G,) int sorted keyframe indices (uniform spacing K).
        frames: (N,) int query frames.

    Returns:
        ``segment (N,)`` the last keyframe at or before the frame (0 before the first), and ``s (N,)`` in [0, 1]
        the fraction of the way to the next keyframe (0 before the first keyframe and after the last one, where
        the pose holds the nearest keyframe).
    """
    key_frames = np.asarray(key_frames, dtype=np.int64)
    frames = np.asarray(frames, dtype=np.int64)
    seg = np.clip(np.searchsorted(key_frames, frames, side="right") - 1, 0, len(key_frames) - 1)
    nxt = np.minimum(seg + 1, len(key_frames) - 1)
    span = (key_frames[nxt] - key_frames[seg]).astype(np.float64)
    s = np.where(span > 0, (frames - key_frames[seg]) / np.where(span > 0, span, 1.0), 0.0)
    return seg, np.clip(s, 0.0, 1.0)


def mcc_interpolate(model: MCCNet, keyposes: np.ndarray, key_frames: np.ndarray, frames: np.ndarray,
                          batch: int = 4096) -> np.ndarray:
    """MCC poses at query frames from triangulated keyframes.

    Args:
        model: a (trained) :class:`MCCNet`.
        keyposes: (G, J, 3) mm world, finite poses at ``key_frames``.
        key_frames: (G,) int sorted keyframes.
        frames: (N,) int query frames.

    Returns:
        (N, J, 3) mm world; exactly ``keyposes`` at keyframes.
    """
    keyposes = np.asarray(keyposes, dtype=np.float64)
    seg, s = query_positions(key_frames, frames)
    win = keyframe_windows(len(key_frames), seg, model.window)
    out = np.empty((len(seg),) + keyposes.shape[1:])
    model.eval()
    with torch.no_grad():
        for i in range(0, len(seg), batch):
            kp = torch.as_tensor(keyposes[win[i:i + batch]], dtype=torch.float32)
            out[i:i + batch] = model(kp, torch.as_tensor(s[i:i + batch], dtype=torch.float32)).double().numpy()
    # At a keyframe (s = 0) copy it bit for bit (the network's float32 arithmetic would round it).
    at_key = s == 0.0
    out[at_key] = keyposes[seg[at_key]]
    return out
