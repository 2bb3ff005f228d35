"""The optimisation settings of a training, without torch (the CLI and the sweep planner read them light).

Every training field is defined here once: ``dwbench train`` options, a sweep's ``train:`` block and the
checkpoint's ``train_config`` all derive from :class:`TrainConfig`'s fields.
"""

from __future__ import annotations

import os
from dataclasses import dataclass, field, fields
from pathlib import Path
from typing import Any

from .options import Option

#: the files of a training folder
CHECKPOINT = "checkpoint.pt"
FINAL = "model.pt"
LOG = "train_log.jsonl"
# wall-clock seconds of training at each validation: kept apart from the log, which must be identical across runs
TIMING = "train_timing.jsonl"


def _field(default: Any, help: str, **kw) -> Any:
    option = Option(default, help, **kw)
    if isinstance(default, list):
        return field(default_factory=lambda: list(default), metadata={"option": option})
    return field(default=default, metadata={"option": option})


@dataclass
class TrainConfig:
    """Optimisation settings (all recorded in the checkpoint).

    Attributes:
        epochs: number of passes over the training items.
        batch_size: items per step.
        lr: Adam learning rate.
        lr_milestones: epochs at which the LR is multiplied by ``lr_gamma``.
        lr_gamma: LR factor at each milestone.
        weight_decay: Adam weight decay.
        checkpoint_every: steps between checkpoints.
        max_steps: stop after this many steps in total (None: run all epochs).
        seed: random seed.
        grad_clip: max gradient norm (None: no clipping).
        val_every: also validate every this many steps, and once before the first step (the curve's
            starting point); None validates at the end of each epoch only.
    """

    epochs: int = _field(5, "passes over the training items", minimum=1)
    batch_size: int = _field(4, "items per step", minimum=1)
    lr: float = _field(1e-3, "Adam learning rate", above=0)
    lr_milestones: list[int] = _field([], "epochs at which the learning rate is multiplied by lr_gamma", type=int,
                                      many=True, minimum=0)
    lr_gamma: float = _field(0.1, "learning-rate factor at each milestone", above=0)
    weight_decay: float = _field(0.0, "Adam weight decay", minimum=0)
    checkpoint_every: int = _field(50, "steps between checkpoints (a killed training resumes from the last)",
                                   minimum=1)
    max_steps: int | None = _field(None, "stop after this many steps in total (a larger value extends a finished "
                                         "training)", type=int, minimum=1)
    seed: int = _field(0, "random seed (initialisation, item order)", minimum=0, maximum=2 ** 32 - 1)
    grad_clip: float | None = _field(None, "largest gradient norm (none: no clipping)", type=float, above=0)
    val_every: int | None = _field(None, "also validate every N steps and before the first (the convergence "
                                         "curve); none: at each epoch's end only", type=int, minimum=1)

    @classmethod
    def options(cls) -> dict[str, Option]:
        """The fields as typed options (the ``dwbench train`` flags and a sweep's ``train:`` keys)."""
        return {f.name: f.metadata["option"] for f in fields(cls)}

    def to_dict(self) -> dict:
        """Every field, by name (a checkpoint's ``train_config``; older checkpoints that lack a field get it
        from their migration, :mod:`dwbench.versions`)."""
        return dict(self.__dict__)


def lr_at(cfg: TrainConfig, epoch: int) -> float:
    """Learning rate in (0-based) ``epoch``: ``lr * gamma ** (number of milestones <= epoch)``."""
    return cfg.lr * cfg.lr_gamma ** sum(1 for m in cfg.lr_milestones if epoch >= m)



def model_file(path: str | os.PathLike) -> Path:
    """The file a ``--checkpoint`` names: the file itself, or in a training folder its final ``model.pt``, else
    (a training stopped before its end) its ``checkpoint.pt``."""
    path = Path(path)
    if path.is_dir():
        return path / FINAL if (path / FINAL).exists() else path / CHECKPOINT
    return path


def training_folder(path: str | os.PathLike) -> Path:
    """The training folder a ``--checkpoint`` names: the path itself, or the folder of a ``.pt`` file in it (that
    file may be gone: a stopped training's ``checkpoint.pt`` read by a run, the training since finished)."""
    path = Path(path)
    return path.parent if path.suffix == ".pt" and not path.is_dir() else path


#: the names of the training fields (a sweep's ``train:`` keys that are not task options)
TRAIN_FIELDS: tuple[str, ...] = tuple(f.name for f in fields(TrainConfig))
