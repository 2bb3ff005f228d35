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
    return uv.astype(np.float64), conf.astype(np.float64)


def views_at_frames(schedule, uv: np.ndarray, conf: np.ndarray, frames: np.ndarray, fill: str = "hold"
                    ) -> tuple[np.ndarray, np.ndarray]:
    """Each view's 2D at the query frames, from its captures.

    ``hold``: the view's latest capture whose nominal frame is <= the query frame. ``linear``: interpolated
    between that capture and the view's next one, by capture time (ms), holding after the view's last capture.
    A view with no capture up to the query frame gets weight 0.

    Args:
        schedule: the :class:`dwbench.schedule.Schedule`.
        uv: (N_captures, J, 2) px, from :func:`capture_keypoints`.
        conf: (N_captures, J) confidences.
        frames: (N,) int query frames (typically ``schedule.output_frames``).
        fill: ``hold`` or ``linear``.

    Returns:
        ``(uv (V, N, J, 2) px, conf (V, N, J))``; conf is 0 where the view has not captured anything yet.
    """
    if fill not in FILLS:
        raise DwbenchError(f"unknown fill {fill!r} (known: {', '.join(FILLS)})")
    frames = np.asarray(frames, dtype=np.int64)
    t_query = frames * 1000.0 / schedule.fps
    caps = schedule.captures
    J = uv.shape[1]
    out_uv = np.zeros((schedule.n_views, frames.size, J, 2))
    out_cf = np.zeros((schedule.n_views, frames.size, J))
    for v in range(schedule.n_views):
        idx = np.flatnonzero(caps["view"] == v)
        idx = idx[np.argsort(caps["frame"][idx], kind="stable")]
        if idx.size == 0:
            continue
        # prev: index (into idx) of the latest capture with frame <= query, -1 if none.
        prev = np.searchsorted(caps["frame"][idx], frames, side="right") - 1
        seen = prev >= 0
        p = idx[np.maximum(prev, 0)]
        vu, vc = uv[p], conf[p]
        if fill == "linear":
            has_next = seen & (prev + 1 < idx.size)
            n = idx[np.minimum(prev + 1, idx.size - 1)]
            dt = caps["time_ms"][n] - caps["time_ms"][p]
            a = np.where(has_next & (dt > 0), (t_query - caps["time_ms"][p]) / np.where(dt > 0, dt, 1.0), 0.0)
            a = np.clip(a, 0.0, 1.0)
            vu = (1 - a)[:, None, None] * vu + a[:, None, None] * uv[n]
            vc = (1 - a)[:, None] * vc + a[:, None] * conf[n]
        out_uv[v] = np.where(seen[:, None, None], vu, 0.0)
        out_cf[v] = np.where(seen[:, None], vc, 0.0)
    return out_uv, out_cf
