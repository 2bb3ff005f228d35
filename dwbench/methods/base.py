"""The method contract: what ``dwbench run`` calls (dwbench/INTERFACES.md, "Methods")."""

from __future__ import annotations

from typing import TYPE_CHECKING, Any, ClassVar

import numpy as np

from ..errors import DwbenchError
from ..options import Option, check_options

if TYPE_CHECKING:
    import torch

# The paper's label of each input regime.
INPUT_TYPES = {"full": "Full", "sparse": "Sparse", "sync": "Interp"}
#: the run settings a learned model is trained for (its training regime), as :class:`dwbench.RunSpec` declares them
TRAIN_REGIME = ("source", "input", "interval", "window", "seed")


class Method:
    """A 3D pose method: from a sequence's 2D observations under a schedule to one pose per output frame.

    Subclasses set ``label`` (the name in tables), ``inputs`` (the ``--input`` regimes they support), ``learned``
    (needs a ``checkpoint`` option) and ``OPTIONS`` (every option they accept, typed: :class:`dwbench.options.Option`;
    ``defaults`` is derived from it), and implement :meth:`predict`. A learned method's ``TRAIN_OPTIONS`` are its
    training task's own options; the regime it trains for (source, input, interval, ...) comes from the run
    settings (:meth:`train_option_spec`, checked by :meth:`check_train_options` before the task is built).
    """

    name: ClassVar[str] = ""
    label: str = ""     # the row label; an instance may refine it from its options
    learned: ClassVar[bool] = False
    inputs: ClassVar[tuple[str, ...]] = ()
    OPTIONS: ClassVar[dict[str, Option]] = {}
    TRAIN_OPTIONS: ClassVar[dict[str, Option]] = {}
    defaults: ClassVar[dict[str, Any]] = {}   # derived: {name: OPTIONS[name].default}
    # True: predict() accepts ``frames`` (a subset of the output frames) and returns poses for those only, so
    # ``--eval-stride`` also saves compute (the runner leaves the other frames NaN in predictions.h5).
    predicts_subset: ClassVar[bool] = False
    # torch devices predict() can use (the runner sets ``self.device``); numpy methods run on the CPU
    devices: ClassVar[tuple[str, ...]] = ("cpu",)
    device: torch.device    # the one of them predict() runs on (set by the runner; no class default)
    # a learned method's :class:`dwbench.train.TrainConfig` defaults (epochs, batch size, lr, ...), which the
    # command line's values override
    train_defaults: ClassVar[dict[str, Any]] = {}
    # the --input regimes a model of a learned method is trained for (the first is the training's default), and
    # the settings of :data:`TRAIN_REGIME` its training task takes
    train_inputs: ClassVar[tuple[str, ...]] = ()
    train_regime: ClassVar[tuple[str, ...]] = TRAIN_REGIME

    def __init_subclass__(cls, **kwargs):
        super().__init_subclass__(**kwargs)
        cls.defaults = {k: o.default for k, o in cls.OPTIONS.items()}

    @classmethod
    def option_spec(cls) -> dict[str, Option]:
        """Every option a run of this method accepts (``checkpoint`` added for learned methods)."""
        declared = dict(cls.OPTIONS)
        if cls.learned:
            declared.setdefault("checkpoint", Option(None, "trained model (`dwbench train --out` folder or model.pt)"))
        return declared

    @classmethod
    def check_options(cls, options: dict[str, Any]) -> dict[str, Any]:
        """``options`` checked and coerced (:func:`dwbench.options.check_options`), defaults filled in."""
        return check_options(f"method {cls.name!r}", cls.option_spec(), options)

    @classmethod
    def train_option_spec(cls) -> dict[str, Option]:
        """Every option of the training task: the training regime (:data:`train_regime` of the run settings,
        ``input`` limited to :data:`train_inputs`, which gives its default) and the method's own
        ``TRAIN_OPTIONS``."""
        from dataclasses import replace

        from ..run_spec import RunSpec

        run = RunSpec.options()
        regime = {k: run[k] for k in cls.train_regime}
        if "input" in regime and cls.train_inputs:
            regime["input"] = replace(run["input"], default=cls.train_inputs[0], choices=cls.train_inputs)
        clash = sorted(set(regime) & set(cls.TRAIN_OPTIONS))
        if clash:
            raise TypeError(f"{cls.__name__}.TRAIN_OPTIONS redeclares the training regime's {clash[0]!r}")
        return {**regime, **cls.TRAIN_OPTIONS}

    @classmethod
    def check_train_options(cls, options: dict[str, Any]) -> dict[str, Any]:
        """Training task options checked and coerced; only those given are returned (the task has defaults)."""
        checked = check_options(f"{cls.name} training", cls.train_option_spec(), options)
        return {k: checked[k] for k, v in options.items() if v is not None}

    def __init__(self, **options: Any):
        self.options: dict[str, Any] = self.check_options(options)
        if self.learned and self.options.get("checkpoint") is None:
            raise DwbenchError(f"method {self.name!r} is learned: give --checkpoint (from `dwbench train`)")

    @classmethod
    def train_task(cls, store, **options):
        """The :class:`dwbench.train.TrainTask` of a learned method on ``store`` with its checked training
        ``options`` (``source``, ``input``, ``interval``, its own); every learned method implements it."""
        raise DwbenchError(f"method {cls.name!r} is not trained")

    def predict(self, seq, source: str, schedule, frames: np.ndarray | None = None) -> np.ndarray:
        """Poses (N_out, J, 3), mm, world frame, one per ``schedule.output_frames`` (or per ``frames``); NaN for a
        joint the method cannot estimate (fewer than 2 views saw it: confidence 0 is "not seen"), which the
        runner counts and leaves out of the metrics.

        Args:
            seq: the :class:`dwbench.methods.observations.Observations` of one sequence: cameras and the
                run's 2D source, no 3D ground truth.
            source: the 2D source name in the store (``"gt"``, ``"cpn"``, ...).
            schedule: the :class:`dwbench.schedule.Schedule` of this sequence.
            frames: optional sorted subset of ``schedule.output_frames``: the poses at those frames only,
                (len(frames), J, 3). A method with ``predicts_subset`` computes only what they need (the runner
                asks it for the scored frames); any other computes every output frame and keeps these
                (:meth:`at_frames`), so ``predict(frames=s)`` equals ``predict()`` at ``s`` for every method.
        """
        raise NotImplementedError

    @staticmethod
    def at_frames(poses: np.ndarray, schedule, frames: np.ndarray | None) -> np.ndarray:
        """``poses`` (N_out, J, 3) at ``frames``, a subset of ``schedule.output_frames`` (all of them for None)."""
        if frames is None:
            return poses
        out = np.asarray(schedule.output_frames, dtype=np.int64)
        frames = np.asarray(frames, dtype=np.int64)
        idx = np.clip(np.searchsorted(out, frames), 0, max(out.size - 1, 0))
        if out.size == 0 or not np.array_equal(out[idx], frames):
            raise DwbenchError("frames must be a subset of the schedule's output frames")
        return poses[idx]

    def describe(self) -> dict[str, Any]:
        """What goes into ``metrics.json["model"]``: size and cost (``None`` where not applicable)."""
        return {"params": None, "flops_per_group": None, "latency_ms": None, "options": dict(self.options)}

    @classmethod
    def needs_training(cls, input: str, options: dict) -> bool:
        """Whether a run with these options reads a trained checkpoint (a sweep then schedules a training)."""
        return cls.learned

    @classmethod
    def cannot_run(cls, input: str, options: dict) -> str | None:
        """Why this method cannot run under ``input`` with ``options`` (a sweep skips such cells), or None."""
        return None if input in cls.inputs else f"does not take --input {input}"

    def input_type(self, input: str) -> str:
        """The paper's label of this method under ``input`` (``Full``, ``Sparse``, ``Interp``, ``Single``)."""
        return INPUT_TYPES.get(input, input)
