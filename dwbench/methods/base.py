"""The method contract: what ``dwbench run`` calls (dwbench/INTERFACES.md, "Methods")."""

from __future__ import annotations

from typing import Any, ClassVar

import numpy as np

from ..errors import DwbenchError
from ..options import Option, check_options

# The paper's label of each input regime.
INPUT_TYPES = {"full": "Full", "sparse": "Sparse", "sync": "Interp"}


class Method:
    """A 3D pose method: from a sequence's 2D observations under a schedule to one pose per output frame.

    Subclasses set ``label`` (the name in tables), ``inputs`` (the ``--input`` regimes they support), ``learned``
    (needs a ``checkpoint`` option) and ``OPTIONS`` (every option they accept, typed: :class:`dwbench.options.Option`;
    ``defaults`` is derived from it), and implement :meth:`predict`. A learned method's ``TRAIN_OPTIONS`` are its
    training task's options (checked by :meth:`check_train_options` before the task is built).
    """

    name: ClassVar[str] = ""
    label: ClassVar[str] = ""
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
    # a learned method's :class:`dwbench.train.TrainConfig` defaults (epochs, batch size, lr, ...), which the
    # command line's values override
    train_defaults: ClassVar[dict[str, Any]] = {}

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
    def check_train_options(cls, options: dict[str, Any]) -> dict[str, Any]:
        """Training task options checked and coerced; only those given are returned (the task has defaults)."""
        checked = check_options(f"{cls.name} training", cls.TRAIN_OPTIONS, options)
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

    def predict(self, seq, source: str, schedule) -> np.ndarray:
        """Poses (N_out, J, 3), mm, world frame, one per ``schedule.output_frames``; NaN for a joint the method
        cannot estimate (fewer than 2 views saw it: confidence 0 is "not seen"), which the runner counts and
        leaves out of the metrics.

        Args:
            seq: the :class:`dwbench.methods.observations.Observations` of one sequence: cameras and the
                run's 2D source, no 3D ground truth.
            source: the 2D source name in the store (``"gt"``, ``"cpn"``, ...).
            schedule: the :class:`dwbench.schedule.Schedule` of this sequence.
        """
        raise NotImplementedError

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
