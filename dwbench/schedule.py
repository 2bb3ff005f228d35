"""Capture schedules: which view captures which frame, and where a pose is output.

A schedule is the benchmark's input regime. With V views, frame interval ``K`` (frames between two consecutive
captures) and first frame ``t0`` (0-based; the paper's view j of group i, 1-based, is view ``j-1`` of group
``i-1`` here):

``full``
    every view at every frame ``t0 + K*i`` (``K = 1``: the paper's Full input); outputs at those frames.
``interleaved``
    view ``j`` of group ``i`` at frame ``t0 + (V*i + j) * K`` (the paper's sparse interleaved input, one image per
    capture slot); outputs at every capture frame.
``nonuniform``
    consecutive, non-overlapping windows of ``X > V`` capture slots (``K`` frames apart); inside each window the V
    views are placed at V distinct random slots, one view per slot, views in random order (paper appendix).
``sync``
    all views together every ``V*K`` frames; outputs at the interleaved capture frames of the same ``K`` (the input
    of the interpolation baselines).

Only complete groups (windows) are used, as in the paper (``floor(N / M)`` groups). Beyond the paper:
``jitter_ms`` moves each capture off the frame grid (``time_ms = nominal + N(0, jitter_ms)``, truncated at
3 sigma and to the sequence); the image then shows the pose at ``time_ms`` and ``frame`` stays the nominal frame.
``drop`` removes each capture independently with that probability; output frames do not change (a method must
still output a pose there). ``output="every-frame"`` outputs every frame from ``t0`` to the end of the last group.
"""

from __future__ import annotations

from dataclasses import dataclass
from typing import Any, cast

import numpy as np

from .errors import DwbenchError
from .run_spec import SCORE_AT as OUTPUTS  # the output modes, defined once with the run's settings

KINDS = ("full", "interleaved", "nonuniform", "sync")
CAPTURE_DTYPE = np.dtype([("frame", np.int64), ("view", np.int64), ("time_ms", np.float64), ("group", np.int64)])
_CAPTURE_FIELDS = cast("tuple[str, ...]", CAPTURE_DTYPE.names)     # a structured dtype's names are never None

# Independent random streams, so that e.g. adding drops does not change a nonuniform placement.
_STREAM_PLACEMENT, _STREAM_JITTER, _STREAM_DROP = 0, 1, 2


@dataclass(frozen=True, eq=False)
class Schedule:
    """One sequence's capture schedule (build it with :func:`make_schedule`).

    Attributes:
        kind, n_frames, n_views, interval, window, seed, fps, jitter_ms, drop, output, t0: the parameters.
        captures: (N_captures,) structured array (:data:`CAPTURE_DTYPE`) sorted by ``time_ms``: ``frame`` (nominal
            frame index), ``view`` (0-based), ``time_ms`` (capture time, ms from frame 0), ``group``.
        output_frames: (N_out,) int64 sorted frame indices where a pose is output and scored.
        output_groups: (N_out,) int64 group of each output frame.
        n_groups: number of groups (windows for ``nonuniform``, synchronous captures for ``full``/``sync``).
    """

    kind: str
    n_frames: int
    n_views: int
    interval: int
    window: int | None
    seed: int
    fps: float
    jitter_ms: float
    drop: float
    output: str
    t0: int
    captures: np.ndarray
    output_frames: np.ndarray
    output_groups: np.ndarray
    n_groups: int

    # -- views of the captures ------------------------------------------------------------------
    @property
    def n_captures(self) -> int:
        return int(self.captures.shape[0])

    @property
    def group_span(self) -> int:
        """Frames one group covers (``K`` for full, ``V*K`` interleaved and sync, ``X*K`` nonuniform)."""
        return _span_slots(self.kind, self.n_views, self.window) * self.interval

    @property
    def interval_ms(self) -> float:
        """The frame interval ``K`` in ms."""
        return self.interval * 1000.0 / self.fps

    def captured_mask(self) -> np.ndarray:
        """(T, V) bool: whether view v has an image of frame t (nominal frames)."""
        mask = np.zeros((self.n_frames, self.n_views), dtype=bool)
        mask[self.captures["frame"], self.captures["view"]] = True
        return mask

    def groups(self) -> np.ndarray:
        """(G, V) int64: the nominal frame of view v's capture in group g, -1 where there is none (dropped)."""
        g = np.full((self.n_groups, self.n_views), -1, dtype=np.int64)
        g[self.captures["group"], self.captures["view"]] = self.captures["frame"]
        return g

    def sliding_groups(self) -> np.ndarray:
        """(N_captures, V) int64: after each capture (in time order), the frame of the latest capture of every view
        so far, -1 where a view has none yet. This is what a streaming method sees (the paper's sliding window)."""
        out = np.full((self.n_captures, self.n_views), -1, dtype=np.int64)
        latest = np.full(self.n_views, -1, dtype=np.int64)
        for i, c in enumerate(self.captures):
            latest[c["view"]] = c["frame"]
            out[i] = latest
        return out

    def group_of_output(self, frame: int | np.ndarray) -> int | np.ndarray:
        """The group of output frame(s) ``frame`` (scalar or (N,)); raises :class:`DwbenchError` for a frame that
        is not an output frame."""
        f = np.asarray(frame, dtype=np.int64)
        idx = np.searchsorted(self.output_frames, f)
        ok = (idx < self.output_frames.size) & (self.output_frames[np.minimum(idx, self.output_frames.size - 1)] == f)
        if not np.all(ok):
            bad = np.atleast_1d(f)[~np.atleast_1d(ok)][0]
            raise DwbenchError(f"frame {int(bad)} is not an output frame of this {self.kind} schedule")
        g = self.output_groups[idx]
        return int(g) if g.ndim == 0 else g

    # -- serialisation --------------------------------------------------------------------------
    def params(self) -> dict[str, Any]:
        """The parameters of :func:`make_schedule` that rebuild this schedule."""
        return {"kind": self.kind, "n_frames": self.n_frames, "n_views": self.n_views, "interval": self.interval,
                "window": self.window, "seed": self.seed, "fps": self.fps, "jitter_ms": self.jitter_ms,
                "drop": self.drop, "output": self.output, "t0": self.t0}

    def to_dict(self) -> dict[str, Any]:
        """JSON-able dict: the parameters plus the captures and output frames (so a reader needs no dwbench)."""
        d = self.params()
        d.update(n_groups=self.n_groups, interval_ms=self.interval_ms,
                 captures={name: self.captures[name].tolist() for name in _CAPTURE_FIELDS},
                 output_frames=self.output_frames.tolist(), output_groups=self.output_groups.tolist())
        return d

    @classmethod
    def from_dict(cls, d: dict[str, Any]) -> "Schedule":
        """Inverse of :meth:`to_dict`; a dict with parameters only is rebuilt with :func:`make_schedule`."""
        try:
            params = {k: d[k] for k in ("kind", "n_frames", "n_views")}
            params.update({k: d[k] for k in ("interval", "window", "seed", "fps", "jitter_ms", "drop", "output", "t0")
                           if k in d})
        except KeyError as e:
            raise DwbenchError(f"schedule dict lacks {e.args[0]!r}") from None
        sched = make_schedule(params.pop("kind"), params.pop("n_frames"), params.pop("n_views"), **params)
        if "captures" not in d:
            return sched
        caps = np.zeros(len(d["captures"]["frame"]), dtype=CAPTURE_DTYPE)
        for name in _CAPTURE_FIELDS:
            caps[name] = d["captures"][name]
        return cls(**{**sched.params(), "captures": caps,
                      "output_frames": np.asarray(d["output_frames"], dtype=np.int64),
                      "output_groups": np.asarray(d["output_groups"], dtype=np.int64),
                      "n_groups": int(d.get("n_groups", sched.n_groups))})


# -- construction -------------------------------------------------------------------------------

def _check_params(kind, n_frames, n_views, interval, window, fps, jitter_ms, drop, output, t0) -> None:
    if kind not in KINDS:
        raise DwbenchError(f"unknown schedule kind {kind!r} (known: {', '.join(KINDS)})")
    if int(n_frames) < 1 or int(n_views) < 1:
        raise DwbenchError(f"a schedule needs at least one frame and one view, got {n_frames} frames, {n_views} views")
    if int(interval) != interval or interval < 1:
        raise DwbenchError(f"interval must be a whole number of frames >= 1, got {interval}")
    if int(t0) != t0 or t0 < 0:
        raise DwbenchError(f"first frame t0 must be a frame index >= 0, got {t0}")
    if kind == "nonuniform":
        if window is None:
            raise DwbenchError("a nonuniform schedule needs --window X (X > number of views)")
        if int(window) != window or window <= n_views:
            raise DwbenchError(f"window must be a whole number of frames > the {n_views} views, got {window}")
    elif window is not None:
        raise DwbenchError(f"window applies to nonuniform schedules only, not {kind!r}")
    if not (np.isfinite(fps) and fps > 0):
        raise DwbenchError(f"frame rate must be positive, got {fps}")
    if not (np.isfinite(jitter_ms) and jitter_ms >= 0):
        raise DwbenchError(f"jitter must be >= 0 ms, got {jitter_ms}")
    if not (0.0 <= drop < 1.0):
        raise DwbenchError(f"drop probability must be in [0, 1), got {drop}")
    if output not in OUTPUTS:
        raise DwbenchError(f"unknown output mode {output!r} (known: {', '.join(OUTPUTS)})")


def _span_slots(kind: str, V: int, X: int | None) -> int:
    """Capture slots one group spans: one for full, V for interleaved and sync, the window X for nonuniform."""
    # X is an int for nonuniform (_check_params), where alone it is read
    return cast(int, {"full": 1, "interleaved": V, "sync": V, "nonuniform": X}[kind])


def _nominal(kind, n_frames, V, K, X, t0, rng) -> tuple[np.ndarray, np.ndarray, np.ndarray, int, int]:
    """Nominal captures (frame, view, group) (N,) each, the number of groups and the group span in frames."""
    span_slots = _span_slots(kind, V, X)
    span = span_slots * K  # frames covered by one group
    # A group is complete when its last capture slot lies inside the sequence.
    last_slot = t0 + (span_slots - 1) * K
    n_groups = 0 if last_slot > n_frames - 1 else (n_frames - 1 - last_slot) // span + 1
    if n_groups < 1:
        raise DwbenchError(f"the {kind} schedule with {V} views, interval {K}" + (f", window {X}" if X else "")
                           + f" needs at least {last_slot + 1} frames for one group; the sequence has {n_frames}")
    g = np.arange(n_groups)
    if kind in ("full", "sync"):
        if kind == "sync":  # every V*K frames to the end: the next keyframe also brackets the last group
            n_groups = (n_frames - 1 - t0) // span + 1
            g = np.arange(n_groups)
        frames = np.repeat(t0 + span * g, V)
        views = np.tile(np.arange(V), n_groups)
        groups = np.repeat(g, V)
    elif kind == "interleaved":
        frames = (t0 + (V * g[:, None] + np.arange(V)) * K).reshape(-1)
        views = np.tile(np.arange(V), n_groups)
        groups = np.repeat(g, V)
    else:  # nonuniform: V distinct slots of X per window, views in random order
        slots = np.stack([np.sort(rng.choice(X, size=V, replace=False)) for _ in g]) if n_groups else np.zeros((0, V))
        order = np.stack([rng.permutation(V) for _ in g])
        frames = (t0 + (X * g[:, None] + slots) * K).reshape(-1).astype(np.int64)
        views = order.reshape(-1)
        groups = np.repeat(g, V)
    return frames.astype(np.int64), views.astype(np.int64), groups.astype(np.int64), n_groups, span


def strided_groups(schedule: "Schedule", stride: int) -> np.ndarray:
    """The output groups that strided scoring and validation keep: whole groups, spread over the clip, whose output
    frames are about 1/``stride`` of the clip's frames whatever the schedule.

    ``ceil(G * F / (stride * N_out))`` of the G output groups (all when that is more), where F = G * group span
    is the frames the groups cover and N_out their output frames: every ``stride``-th group at interval 1 (one
    output per frame), ``K`` times as many at interval K when a pose is output per capture (a group then spans K
    times the frames for the same outputs), so that large intervals are not scored on K times fewer frames. The
    centres of that many equal parts of the clip, so that neither its start (where a subject often stands still)
    nor its end is favoured; the same rule for every method of a schedule keeps runs comparable.

    Returns (k,) int64 increasing group ids (those of ``schedule.output_groups``).
    """
    groups = np.unique(schedule.output_groups)
    G, n_out = len(groups), int(schedule.output_frames.size)
    if G == 0:
        return groups.astype(np.int64)
    covered = G * schedule.group_span
    k = min(G, -(-G * covered // (int(stride) * n_out)))
    return groups[np.floor((np.arange(k) + 0.5) * G / k).astype(np.int64)]


def scored_mask(schedule: "Schedule", stride: int) -> np.ndarray:
    """(N_out,) bool: the output frames strided scoring (``--eval-stride``) and validation score, those of the
    groups :func:`strided_groups` keeps."""
    return np.isin(schedule.output_groups, strided_groups(schedule, stride))


def make_schedule(kind: str, n_frames: int, n_views: int, *, interval: int = 1, window: int | None = None,
                  seed: int = 0, fps: float = 50.0, jitter_ms: float = 0.0, drop: float = 0.0,
                  output: str = "capture", t0: int = 0) -> Schedule:
    """Build the schedule of one sequence.

    Args:
        kind: ``full``, ``interleaved``, ``nonuniform`` or ``sync`` (module doc).
        n_frames: T, frames in the sequence.
        n_views: V.
        interval: K, frames between consecutive capture slots (1 = 1000/fps ms).
        window: X, capture slots per window (``nonuniform`` only, X > V).
        seed: seeds the numpy Generator of the random placement, jitter and drops (deterministic).
        fps: frame rate in Hz (frame f is at ``f * 1000 / fps`` ms).
        jitter_ms: standard deviation of the capture-time jitter, ms.
        drop: probability in [0, 1) that a capture is lost.
        output: ``capture`` (a pose per capture frame) or ``every-frame``.
        t0: first frame.

    Returns:
        the :class:`Schedule`. Raises :class:`DwbenchError` for impossible parameters, including a sequence too
        short for one complete group.
    """
    _check_params(kind, n_frames, n_views, interval, window, fps, jitter_ms, drop, output, t0)
    T, V, K, t0 = int(n_frames), int(n_views), int(interval), int(t0)
    X = int(window) if window is not None else None
    seeds = [np.random.default_rng([int(seed), s]) for s in (_STREAM_PLACEMENT, _STREAM_JITTER, _STREAM_DROP)]
    frames, views, groups, n_groups, span = _nominal(kind, T, V, K, X, t0, seeds[0])

    # Outputs follow the nominal schedule (sync: the interleaved capture frames), never the drops.
    if kind == "sync":
        out_frames, _, out_groups, _, _ = _nominal("interleaved", T, V, K, None, t0, None)
    else:
        out_frames, out_groups = frames, groups
    out_frames, first = np.unique(out_frames, return_index=True)
    out_groups = out_groups[first]
    if output == "every-frame":
        n_out_groups = int(out_groups.max()) + 1
        out_frames = np.arange(t0, min(T, t0 + n_out_groups * span), dtype=np.int64)
        out_groups = (out_frames - t0) // span

    time_ms = frames * 1000.0 / fps
    if jitter_ms > 0:
        noise = np.clip(seeds[1].normal(0.0, jitter_ms, size=frames.shape), -3 * jitter_ms, 3 * jitter_ms)
        time_ms = np.clip(time_ms + noise, 0.0, (T - 1) * 1000.0 / fps)
    keep = seeds[2].random(frames.shape) >= drop if drop > 0 else np.ones(frames.shape, dtype=bool)

    caps = np.zeros(int(keep.sum()), dtype=CAPTURE_DTYPE)
    caps["frame"], caps["view"], caps["time_ms"], caps["group"] = frames[keep], views[keep], time_ms[keep], groups[keep]
    caps = caps[np.lexsort((caps["view"], caps["time_ms"]))]
    return Schedule(kind=kind, n_frames=T, n_views=V, interval=K, window=X, seed=int(seed), fps=float(fps),
                    jitter_ms=float(jitter_ms), drop=float(drop), output=output, t0=t0, captures=caps,
                    output_frames=out_frames.astype(np.int64), output_groups=out_groups.astype(np.int64),
                    n_groups=n_groups)
