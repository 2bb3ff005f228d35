"""The optimisation settings of a training, without torch (the CLI and the sweep planner read them light).

Every training field is defined here once: ``dwbench train`` options, a sweep's ``train:`` block and the
checkpoint's ``train_config`` all derive from :class:`TrainConfig`'s fields.
"""

from __future__ import annotations

import os
from dataclasses import dataclass, field, fields
from pathlib import Path

#: the files of a training folder
CHECKPOINT = "checkpoint.pt"
FINAL = "model.pt"
LOG = "train_log.jsonl"
# wall-clock seconds of training at each validation: kept apart from the log, which must be identical across runs
TIMING = "train_timing.jsonl"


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

    epochs: int = 5
    batch_size: int = 4
    lr: float = 1e-3
    lr_milestones: list[int] = field(default_factory=list)
    lr_gamma: float = 0.1
    weight_decay: float = 0.0
    checkpoint_every: int = 50
    max_steps: int | None = None
    seed: int = 0
    grad_clip: float | None = None
    val_every: int | None = None

    def to_dict(self) -> dict:
        d = dict(self.__dict__)
        if d["val_every"] is None:  # checkpoints written before the option resume unchanged
            del d["val_every"]
        return d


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
