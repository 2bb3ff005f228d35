"""The settings of one run's schedule and scoring, defined once (:class:`RunSpec`).

``dwbench run``'s options, :func:`dwbench.runner.run`'s keywords, a sweep cell's ``run`` block and the rule from an
input regime to a schedule kind all come from here. No torch: the CLI and the sweep planner use it light.
"""

from __future__ import annotations

import dataclasses
from dataclasses import dataclass
from typing import Any

from .errors import DwbenchError
from .options import Option, check_options

INPUTS = ("full", "sparse", "sync")
#: where a pose is output (and scored): at capture frames or at every frame (the schedule's output modes;
#: defined here, not in dwbench.schedule, so that the CLI reads its run options without importing numpy)
SCORE_AT = ("capture", "every-frame")
#: run options that were renamed: old name -> new name (the old spelling is refused with a pointer)
RENAMED = {"output": "score_at"}


def schedule_kind(input: str, window: int | None) -> str:
    """The schedule kind of an ``--input`` regime: full -> full, sparse -> interleaved (nonuniform with a
    window), sync -> sync."""
    if input not in INPUTS:
        raise DwbenchError(f"unknown input {input!r} (known: {', '.join(INPUTS)})")
    if window is not None and input != "sparse":
        raise DwbenchError(f"--window applies to --input sparse only, not {input!r}")
    return {"full": "full", "sync": "sync"}.get(input, "interleaved" if window is None else "nonuniform")


def check_renamed(fields, where: str = "run") -> None:
    """Refuse an old spelling of a renamed run option (:data:`RENAMED`) with the new one."""
    for old in fields:
        if old in RENAMED:
            raise DwbenchError(f"{where}: option {old!r} was renamed {RENAMED[old]!r} (same values)")


def _field(default: Any, help: str, **kw) -> Any:
    return dataclasses.field(default=default, metadata={"option": Option(default, help, **kw)})


@dataclass(frozen=True)
class RunSpec:
    """What a run's schedule and scoring are (every field a ``dwbench run`` option of the same name).

    Attributes:
        input: ``full`` (all views every frame), ``sparse`` (interleaved) or ``sync`` (synchronised keyframes).
        interval: K, frames between capture slots (1 = 20 ms at 50 fps).
        window: X, non-uniform window in capture slots (sparse input only), or None.
        source: the store's 2D source read by the method.
        split: the split whose sequences are run.
        eval_stride: score about 1/n of each clip's frames, whole groups spread over the clip, whatever the
            schedule (every n-th group at interval 1; :func:`dwbench.schedule.strided_groups`).
        seed: seed of the schedule's random parts (non-uniform placement, jitter, drops).
        score_at: output a pose (and score it) at ``capture`` frames or at ``every-frame``.
        jitter_ms: capture-time jitter sigma (ms).
        drop: probability that a capture is lost.
    """

    input: str = _field("full", "input regime: all views every frame, interleaved views, or synchronised keyframes",
                        choices=INPUTS)
    interval: int = _field(1, "frames K between capture slots", minimum=1)
    window: int | None = _field(None, "non-uniform window X in capture slots (sparse input only; X > views)",
                                type=int, minimum=2)
    source: str = _field("gt", "2D source in the store (gt, synthetic:sb-like, ...)")
    split: str = _field("test", "split whose sequences are run")
    eval_stride: int = _field(1, "score only about 1/N of each clip's frames: whole groups spread over the clip "
                                 "(every N-th group at interval 1)", minimum=1)
    seed: int = _field(0, "seed of the schedule's random parts (non-uniform placement, jitter, drops)", minimum=0,
                       maximum=2 ** 32 - 1)
    score_at: str = _field("capture", "output a pose (and score it) at capture frames, or at every frame",
                           choices=SCORE_AT)
    jitter_ms: float = _field(0.0, "capture-time jitter sigma", minimum=0, unit="ms")
    drop: float = _field(0.0, "probability that a capture is lost", minimum=0, below=1)

    @classmethod
    def from_fields(cls, where: str = "run", **fields: Any) -> "RunSpec":
        """A spec from keyword fields, refusing renamed and unknown ones by name (the dataclass would raise a
        bare TypeError)."""
        check_renamed(fields, where)
        unknown = sorted(set(fields) - set(cls.defaults()))
        if unknown:
            raise DwbenchError(f"{where} has no option {unknown[0]!r} (known: {', '.join(cls.defaults())})")
        return cls(**fields)

    def __post_init__(self):
        checked = check_options("run", self.options(), dataclasses.asdict(self))
        for k, v in checked.items():  # coerced values (a YAML 0 for jitter_ms is 0.0)
            object.__setattr__(self, k, v)
        schedule_kind(self.input, self.window)

    @classmethod
    def options(cls) -> dict[str, Option]:
        """The fields as typed options (what a sweep's ``run`` block and grid keys are checked against)."""
        return {f.name: f.metadata["option"] for f in dataclasses.fields(cls)}

    @classmethod
    def defaults(cls) -> dict[str, Any]:
        return {f.name: f.default for f in dataclasses.fields(cls)}

    @property
    def kind(self) -> str:
        """The schedule kind (:func:`schedule_kind`)."""
        return schedule_kind(self.input, self.window)

    def as_dict(self) -> dict[str, Any]:
        return dataclasses.asdict(self)

    def schedule(self, n_frames: int, n_views: int, fps: float = 50.0):
        """The :class:`dwbench.schedule.Schedule` of one sequence of ``n_frames`` frames."""
        from .schedule import make_schedule

        return make_schedule(self.kind, n_frames, n_views, interval=self.interval, window=self.window,
                             seed=self.seed, fps=fps, jitter_ms=self.jitter_ms, drop=self.drop,
                             output=self.score_at)
