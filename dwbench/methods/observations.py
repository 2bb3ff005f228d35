"""What the cameras saw under a schedule, and each view's latest sight at a given frame.

Shared by every method that works on 2D observations, so that jitter, drops and the hold/linear fill mean the
same thing everywhere.
"""

from __future__ import annotations

import numpy as np

from ..errors import DwbenchError

FILLS = ("hold", "linear")


def capture_keypoints(keypoints: np.ndarray, confidence: np.ndarray, schedule, fps: float | None = None
                      ) -> tuple[np.ndarray, np.ndarray]:
    """The 2D each capture shows.

    Without jitter this is the source's 2D at the capture frame. With jitter the image shows the pose at the
    continuous time ``time_ms``, so the source is interpolated linearly between the two frames around it.

    Args:
        keypoints: (V, T, J, 2) px, a source's 2D of every view and frame (``Sequence.keypoints``).
        confidence: (V, T, J) in [0, 1].
        schedule: the :class:`dwbench.schedule.Schedule`; its ``captures`` index views and frames.
        fps: frame rate in Hz (default: the schedule's).

    Returns:
        ``(uv (N_captures, J, 2) px, conf (N_captures, J))`` in the order of ``schedule.captures``.
    """
    kp, cf = np.asarray(keypoints), np.asarray(confidence)
    V, T = kp.shape[:2]
    if V != schedule.n_views or T < schedule.n_frames:
        raise DwbenchError(f"2D source has {V} views x {T} frames; the schedule needs {schedule.n_views} x "
                           f"{schedule.n_frames}")
    caps = schedule.captures
    pos = caps["time_ms"] * (fps or schedule.fps) / 1000.0
    f0 = np.clip(np.floor(pos).astype(np.int64), 0, T - 1)
    f1 = np.minimum(f0 + 1, T - 1)
    a = np.clip(pos - f0, 0.0, 1.0)
    v = caps["view"]
    uv = (1 - a)[:, None, None] * kp[v, f0] + a[:, None, None] * kp[v, f1]
    conf = (1 - a)[:, None] * cf[v, f0] + a[:, None] * cf[v, f1]
    # A frame that did not see the joint (confidence 0) blends no placeholder in: the frame around the capture
    # time that saw it stands in for both (a capture on a frame that did not see the joint stays not seen).
    s0, s1 = cf[v, f0] > 0, cf[v, f1] > 0
    only0, only1 = s0 & ~s1 & (a < 1)[:, None], s1 & ~s0 & (a > 0)[:, None]
    if only0.any() or only1.any():
        uv = np.where(only0[..., None], kp[v, f0], np.where(only1[..., None], kp[v, f1], uv))
        conf = np.where(only0, cf[v, f0], np.where(only1, cf[v, f1], conf))
    return uv.astype(np.float64), conf.astype(np.float64)


def views_at_frames(schedule, uv: np.ndarray, conf: np.ndarray, frames: np.ndarray, fill: str = "hold",
                    bridge: str = "needed") -> tuple[np.ndarray, np.ndarray]:
    """Each view's 2D at the query frames, from its captures.

    ``hold``: the view's latest capture whose nominal frame is <= the query frame. ``linear``: interpolated
    between that capture and the view's next one, by capture time (ms), holding after the view's last capture.
    A view with no capture up to the query frame gets weight 0.

    A capture whose confidence of a joint is 0 did not see that joint (a missed detection). For that joint the
    view's nearest captures that saw it bridge the gap: the same rule over only those captures (weight 0 before
    the first). ``bridge="needed"`` bridges only where fewer than 2 views see the joint without a bridge (else
    the bridged views get weight 0: the views that saw it are left to the DLT); ``"always"`` bridges every gap.

    Args:
        schedule: the :class:`dwbench.schedule.Schedule`.
        uv: (N_captures, J, 2) px, from :func:`capture_keypoints`.
        conf: (N_captures, J) confidences (0: not seen).
        frames: (N,) int query frames (typically ``schedule.output_frames``).
        fill: ``hold`` or ``linear``.
        bridge: ``needed`` or ``always``.

    Returns:
        ``(uv (V, N, J, 2) px, conf (V, N, J))``; conf is 0 where the view has not seen the joint yet (or a
        bridge was not needed).
    """
    if fill not in FILLS:
        raise DwbenchError(f"unknown fill {fill!r} (known: {', '.join(FILLS)})")
    if bridge not in ("needed", "always"):
        raise DwbenchError(f"unknown bridge {bridge!r} (known: needed, always)")
    frames = np.asarray(frames, dtype=np.int64)
    t_query = frames * 1000.0 / schedule.fps
    caps = schedule.captures
    J = uv.shape[1]
    joints = np.arange(J)
    out_uv = np.zeros((schedule.n_views, frames.size, J, 2))
    out_cf = np.zeros((schedule.n_views, frames.size, J))
    bridged = np.zeros((schedule.n_views, frames.size, J), dtype=bool)
    for v in range(schedule.n_views):
        idx = np.flatnonzero(caps["view"] == v)
        idx = idx[np.argsort(caps["frame"][idx], kind="stable")]
        n = idx.size
        if n == 0:
            continue
        # prev: index (into idx) of the latest capture with frame <= query, -1 if none.
        prev = np.searchsorted(caps["frame"][idx], frames, side="right") - 1
        saw = conf[idx] > 0                                              # (n, J)
        k = np.arange(n)[:, None]
        last_saw = np.maximum.accumulate(np.where(saw, k, -1), axis=0)   # latest capture <= k that saw j, or -1
        pj = np.where(prev[:, None] >= 0, last_saw[np.maximum(prev, 0)], -1)          # (N, J)
        seen = pj >= 0
        p = idx[np.maximum(pj, 0)]
        vu, vc = uv[p, joints], conf[p, joints]
        bridged[v] = pj != prev[:, None]                                  # the latest capture missed it
        if fill == "linear":
            next_saw = np.minimum.accumulate(np.where(saw, k, n)[::-1], axis=0)[::-1]  # first one >= k, or n
            nj = np.where((prev + 1 < n)[:, None], next_saw[np.minimum(prev + 1, n - 1)], n)
            has_next = seen & (nj < n)
            bridged[v] |= has_next & (nj != prev[:, None] + 1)            # so did the next one
            q = idx[np.minimum(nj, n - 1)]
            dt = caps["time_ms"][q] - caps["time_ms"][p]
            a = np.where(has_next & (dt > 0), (t_query[:, None] - caps["time_ms"][p]) / np.where(dt > 0, dt, 1.0),
                         0.0)
            a = np.clip(a, 0.0, 1.0)
            vu = (1 - a)[..., None] * vu + a[..., None] * uv[q, joints]
            vc = (1 - a) * vc + a * conf[q, joints]
        out_uv[v] = np.where(seen[..., None], vu, 0.0)
        out_cf[v] = np.where(seen, vc, 0.0)
    if bridge == "needed" and bridged.any():
        enough = ((out_cf > 0) & ~bridged).sum(axis=0) >= 2             # (N, J)
        out_cf = np.where(bridged & enough, 0.0, out_cf)
    return out_uv, out_cf


class Observations:
    """What a method may read of one sequence at inference: what the cameras saw through the run's 2D source.

    A view of a store's :class:`dwbench.data.store.Sequence` (or anything with its reading methods) that has no
    3D ground truth and no other 2D source: a method handed one cannot score itself against the truth or read
    a cleaner detector, by construction rather than by care. Training tasks read the ground truth they learn
    from through their own data path; inference never does.

    Attributes:
        name, subject, action: the sequence's identity (``"S9/Walking_1"``); action labels are free text.
        n_frames, n_views: T and V; fps: frames per second (Hz); n_joints: J (the store's skeleton).
        source: the one 2D source readable here.
    """

    __slots__ = ("_seq", "source", "name", "subject", "action", "n_frames", "n_views", "fps", "n_joints")

    def __init__(self, seq, source: str):
        if source not in seq.sources:
            raise DwbenchError(f"{seq.name}: no 2D source {source!r} (has: {', '.join(seq.sources)})")
        self._seq = seq
        self.source = source
        self.name, self.subject, self.action = seq.name, seq.subject, seq.action
        self.n_frames, self.n_views, self.fps = int(seq.n_frames), int(seq.n_views), float(seq.fps)
        self.n_joints = int(seq.n_joints)

    def _check(self, source: str) -> None:
        if source != self.source:
            raise ObservationError(f"{self.name}: a method asked for 2D source {source!r}; the run reads "
                                   f"{self.source!r} only")

    @property
    def cameras(self) -> list:
        """The V original-image cameras (world -> camera, mm, px)."""
        return self._seq.cameras

    @property
    def sources(self) -> list[str]:
        """The readable 2D sources: the run's one."""
        return [self.source]

    def keypoints(self, source: str) -> tuple[np.ndarray, np.ndarray]:
        """2D joints (V, T, J, 2) px in the original images and confidence (V, T, J); confidence 0 = not seen."""
        self._check(source)
        return self._seq.keypoints(source)

    def source_attrs(self, source: str) -> dict:
        self._check(source)
        return self._seq.source_attrs(source)

    def heatmap_mode(self, source: str) -> str:
        self._check(source)
        return self._seq.heatmap_mode(source)

    def has_heatmaps(self, source: str) -> bool:
        self._check(source)
        return self._seq.has_heatmaps(source)

    def heatmap_size(self, source: str) -> int:
        self._check(source)
        return self._seq.heatmap_size(source)

    def heatmap_truncate(self, source: str) -> float | None:
        self._check(source)
        return self._seq.heatmap_truncate(source)

    def heatmap_affine(self, source: str) -> np.ndarray:
        """(V, T, 2, 3) float32 image px -> heatmap px affine of each crop."""
        self._check(source)
        return self._seq.heatmap_affine(source)

    def heatmap_cameras(self, source: str, view: int, frame: int):
        self._check(source)
        return self._seq.heatmap_cameras(source, view, frame)

    def heatmaps(self, source: str, views=None, frames=None) -> np.ndarray:
        """(len(views), len(frames), J, H, W) float32; see the store's ``Sequence.heatmaps``."""
        self._check(source)
        return self._seq.heatmaps(source, views, frames)

    def heatmaps_at(self, source: str, views, frames) -> np.ndarray:
        """Heatmaps of paired (view, frame) indices (N,) -> (N, J, H, W) float32."""
        self._check(source)
        return self._seq.heatmaps_at(source, views, frames)

    def __repr__(self) -> str:
        return f"Observations({self.name!r}, source={self.source!r}, V={self.n_views}, T={self.n_frames})"


class ObservationError(RuntimeError):
    """A method read what inference may not (another source): a bug of the method, so it keeps its traceback."""
