"""Pictures of a schedule: a terminal timeline (rich) and a matplotlib figure (views x frames)."""

from __future__ import annotations

import os

import numpy as np

from .schedule import Schedule

_VIEW_STYLES = ("bold red", "bold green", "bold blue", "bold magenta", "bold cyan", "bold yellow")


def summary(schedule: Schedule) -> str:
    """One line: kind, parameters and counts."""
    s = schedule
    extra = f", window {s.window}" if s.window else ""
    extra += f", jitter {s.jitter_ms:g} ms" if s.jitter_ms else ""
    extra += f", drop {s.drop:g}" if s.drop else ""
    return (f"{s.kind}: {s.n_views} views, {s.n_frames} frames at {s.fps:g} Hz, interval {s.interval} "
            f"({s.interval_ms:g} ms){extra}; {s.n_groups} groups, {s.n_captures} captures, "
            f"{s.output_frames.size} output frames ({s.output})")


def timeline_text(schedule: Schedule, max_frames: int = 120):
    """A rich ``Text``: one row per view (its index where it captures a frame, ``·`` elsewhere), a row of output
    frames (``^``) and of group indices (mod 10), for the first ``max_frames`` frames."""
    from rich.text import Text

    T = min(schedule.n_frames, max_frames)
    mask = schedule.captured_mask()[:T]
    text = Text()
    for v in range(schedule.n_views):
        text.append(f"view {v:<2} ", style="bold")
        for t in range(T):
            text.append(str(v % 10) if mask[t, v] else "·", style=_VIEW_STYLES[v % len(_VIEW_STYLES)] if mask[t, v]
                        else "dim")
        text.append("\n")
    out = np.zeros(T, dtype=bool)
    shown = schedule.output_frames[schedule.output_frames < T]
    out[shown] = True
    text.append("output  ", style="bold")
    text.append("".join("^" if o else " " for o in out) + "\n")
    group = np.full(T, -1)
    group[shown] = schedule.output_groups[: shown.size]
    text.append("group   ", style="bold")
    text.append("".join(str(g % 10) if g >= 0 else " " for g in group))
    if schedule.n_frames > T:
        text.append(f"\n(first {T} of {schedule.n_frames} frames)", style="dim")
    return text


def plot_timeline(schedule: Schedule, path: str | os.PathLike, max_frames: int = 240) -> None:
    """Draw the captures (view against capture time, coloured by group) and output frames into ``path`` (PNG)."""
    import matplotlib
    matplotlib.use("Agg")
    import matplotlib.pyplot as plt

    T = min(schedule.n_frames, max_frames)
    caps = schedule.captures[schedule.captures["frame"] < T]
    frame_ms = 1000.0 / schedule.fps
    fig, ax = plt.subplots(figsize=(max(6.0, min(18.0, T * 0.15)), 1.0 + 0.45 * schedule.n_views))
    ax.scatter(caps["time_ms"] / frame_ms, caps["view"], c=caps["group"] % 10, cmap="tab10", vmin=0, vmax=9,
               marker="s", s=40, zorder=3)
    for f in schedule.output_frames[schedule.output_frames < T]:
        ax.axvline(f, color="0.85", lw=0.8, zorder=1)
    ax.set_yticks(range(schedule.n_views), [f"view {v}" for v in range(schedule.n_views)])
    ax.set_ylim(schedule.n_views - 0.5, -0.5)
    ax.set_xlim(-0.5, T - 0.5)
    ax.set_xlabel(f"frame ({frame_ms:g} ms each); grey lines: output frames; colour: group")
    ax.set_title(summary(schedule).replace("; ", "\n", 1), fontsize=8)
    fig.tight_layout()
    fig.savefig(path, dpi=120)
    plt.close(fig)
