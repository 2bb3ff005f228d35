"""One resumable training loop for every learned method.

A learned method supplies a :class:`TrainTask` (model factory, deterministic batches, loss, validation);
:func:`train` does the rest: seeding, Adam with a multi-step LR schedule, checkpoints every N steps written
atomically, resumption after a kill, a progress bar with the loss, validation per epoch and a JSONL log.

Determinism: the data order of epoch ``e`` is a permutation drawn from ``numpy.random.default_rng([seed, e])``
and any randomness inside a step comes from ``torch.manual_seed(seed * 1_000_003 + step)``, so a resumed run
replays exactly the steps an uninterrupted run would have taken; ``torch.use_deterministic_algorithms`` is on
while training. Results are identical for the same seed and the same number of torch threads (floating-point
reductions may differ across thread counts).
"""

from __future__ import annotations

import json
import math
import os
import signal
import time
from collections import OrderedDict
from dataclasses import dataclass, field
from pathlib import Path
from typing import Any, Protocol

import numpy as np
import torch

from .device import device_for, to_device
from .errors import DwbenchError
from .provenance import provenance

CHECKPOINT = "checkpoint.pt"
FINAL = "model.pt"
LOG = "train_log.jsonl"
# wall-clock seconds of training at each validation: kept apart from the log, which must be identical across runs
TIMING = "train_timing.jsonl"


class TrainTask(Protocol):
    """What a learned method hands to :func:`train`."""

    method: str

    def config(self) -> dict:
        """Architecture + schedule + data options; stored in checkpoints and compared on resume/load."""

    def build_model(self) -> torch.nn.Module:
        """A freshly initialised model (called after seeding)."""

    def n_items(self) -> int:
        """Number of training items per epoch."""

    def batch(self, indices: np.ndarray) -> Any:
        """The batch made of training items ``indices`` (deterministic)."""

    def loss(self, model: torch.nn.Module, batch: Any) -> torch.Tensor:
        """Scalar loss of ``model`` on ``batch``."""

    def validate(self, model: torch.nn.Module) -> dict:
        """Validation metrics, e.g. ``{"val_mpjpe_mm": 31.2}`` (model in eval mode, no grad)."""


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


def _atomic_save(obj: Any, path: Path) -> None:
    tmp = path.with_name(path.name + ".tmp")
    torch.save(obj, tmp)
    os.replace(tmp, path)


def _write_lines(path: Path, rows: list[dict]) -> None:
    """JSON lines, atomically."""
    tmp = path.with_name(path.name + ".tmp")
    tmp.write_text("".join(json.dumps(row) + "\n" for row in rows))
    os.replace(tmp, path)


def lr_at(cfg: TrainConfig, epoch: int) -> float:
    """Learning rate in (0-based) ``epoch``: ``lr * gamma ** (number of milestones <= epoch)``."""
    return cfg.lr * cfg.lr_gamma ** sum(1 for m in cfg.lr_milestones if epoch >= m)


def check_compatible(saved: dict, expected: dict, path: Path) -> None:
    """Refuse a checkpoint trained for another method, schedule or architecture."""
    diffs = [f"{k}: checkpoint {saved.get(k)!r} != requested {v!r}" for k, v in expected.items()
             if k in saved and saved.get(k) != v]
    missing = [k for k in expected if k not in saved]
    if diffs or missing:
        what = "; ".join(diffs + [f"{k}: not in checkpoint" for k in missing])
        raise DwbenchError(f"checkpoint was trained for something else ({what})", path)


def load_model_file(path: str | os.PathLike, method: str) -> dict:
    """Load a final ``model.pt`` (or a ``checkpoint.pt``) and check it belongs to ``method``.

    Returns the dict with ``method``, ``config``, ``state_dict``, ``provenance``.
    """
    path = Path(path)
    if path.is_dir():
        path = path / FINAL if (path / FINAL).exists() else path / CHECKPOINT
    if not path.exists():
        raise DwbenchError("checkpoint not found", path)
    try:
        blob = torch.load(path, map_location="cpu", weights_only=False)
    except Exception as e:  # torch raises many types for a corrupt file
        raise DwbenchError(f"not a readable dwbench checkpoint ({type(e).__name__})", path) from None
    if not isinstance(blob, dict) or "state_dict" not in blob or "method" not in blob:
        raise DwbenchError("not a dwbench checkpoint", path)
    if blob["method"] != method:
        raise DwbenchError(f"checkpoint is for method {blob['method']!r}, not {method!r}", path)
    return blob


def train(task: TrainTask, out_dir: str | os.PathLike, cfg: TrainConfig, *, quiet: bool = False,
          inputs: list = (), device: str = "cpu") -> dict:
    """Train ``task``'s model into ``out_dir``, resuming from ``out_dir/checkpoint.pt`` if present.

    ``device`` (:func:`dwbench.device.resolve_device`): where the model, the batches and the loss live; a task
    that declares ``devices`` without it is refused there (``auto`` falls back to the CPU). Not part of the
    training options: a training may resume on another device; checkpoints and model.pt hold CPU tensors.

    Returns the final record (also saved as ``out_dir/model.pt``): method, config, train config,
    state_dict, validation history, provenance.
    """
    from rich.progress import BarColumn, Progress, TextColumn, TimeRemainingColumn

    out = Path(out_dir)
    try:
        out.mkdir(parents=True, exist_ok=True)
    except OSError as e:
        raise DwbenchError(f"cannot create the training folder: {e.strerror}", out) from None
    if not os.access(out, os.W_OK):
        raise DwbenchError("training folder is not writable", out)

    task_cfg = task.config()
    dev = device_for(device, getattr(task, "devices", ("cpu",)), task.method)
    torch.manual_seed(cfg.seed)
    np.random.seed(cfg.seed % (2 ** 32))
    model = task.build_model().to(dev)
    optim = torch.optim.Adam([p for p in model.parameters() if p.requires_grad], lr=cfg.lr,
                             weight_decay=cfg.weight_decay)
    n_items = task.n_items()
    if n_items < cfg.batch_size:
        raise DwbenchError(f"only {n_items} training items for batch size {cfg.batch_size}")
    steps_per_epoch = n_items // cfg.batch_size  # drop_last, like the official code
    total = steps_per_epoch * cfg.epochs
    if cfg.max_steps is not None:
        total = min(total, cfg.max_steps)

    step, log, timing, elapsed = 0, [], [], 0.0
    ck_path = out / CHECKPOINT
    if ck_path.exists():
        ck = torch.load(ck_path, map_location="cpu", weights_only=False)
        check_compatible(ck["config"], task_cfg, ck_path)
        if ck["train_config"] != cfg.to_dict():
            raise DwbenchError("checkpoint was written with other training options "
                               "(remove the folder or use the same options to resume)", ck_path)
        model.load_state_dict(ck["state_dict"])
        optim.load_state_dict(ck["optimizer"])
        step, log = ck["step"], ck["log"]
        timing, elapsed = ck.get("timing", []), ck.get("elapsed_s", 0.0)

    def write_logs():
        _write_lines(out / LOG, log)
        _write_lines(out / TIMING, timing)

    def save_checkpoint():
        _atomic_save({"method": task.method, "config": task_cfg, "train_config": cfg.to_dict(),
                      "state_dict": _cpu_state(model), "optimizer": to_device(optim.state_dict(), "cpu"),
                      "step": step, "log": log, "timing": timing, "elapsed_s": elapsed}, ck_path)
        write_logs()

    def validate() -> dict:
        """The task's validation metrics, and the training seconds they were reached in."""
        model.eval()
        with torch.no_grad():
            metrics = task.validate(model)
        timing.append({"step": step, "elapsed_s": round(elapsed, 3)})
        return metrics

    prev_det = torch.are_deterministic_algorithms_enabled()
    torch.use_deterministic_algorithms(True, warn_only=True)
    interrupted = False

    def on_sigint(signum, frame):
        nonlocal interrupted
        interrupted = True

    old_handler = signal.signal(signal.SIGINT, on_sigint) if _main_thread() else None
    progress = Progress(TextColumn("[bold]train[/] {task.description}"), BarColumn(),
                        TextColumn("{task.completed}/{task.total} steps"), TextColumn("loss {task.fields[loss]}"),
                        TimeRemainingColumn(), disable=quiet, transient=False)
    t_start = time.time()
    try:
        with progress:
            bar = progress.add_task(task.method, total=total, completed=step, loss="-")
            if cfg.val_every and step == 0 and not log:
                log.append({"step": 0, **validate()})
            t_last = time.time()
            while step < total:
                epoch, within = divmod(step, steps_per_epoch)
                perm = np.random.default_rng([cfg.seed, epoch]).permutation(n_items)
                idx = perm[within * cfg.batch_size:(within + 1) * cfg.batch_size]
                for group in optim.param_groups:
                    group["lr"] = lr_at(cfg, epoch)
                torch.manual_seed(cfg.seed * 1_000_003 + step)
                model.train()
                loss = task.loss(model, to_device(task.batch(idx), dev))
                if not torch.isfinite(loss):
                    raise DwbenchError(f"training diverged at step {step} (loss {loss.item()})")
                optim.zero_grad(set_to_none=True)
                loss.backward()
                if cfg.grad_clip:
                    torch.nn.utils.clip_grad_norm_(model.parameters(), cfg.grad_clip)
                optim.step()
                step += 1
                row = {"step": step, "epoch": epoch, "loss": float(loss.item()), "lr": lr_at(cfg, epoch)}
                end_of_epoch = step % steps_per_epoch == 0 or step == total
                now = time.time()
                elapsed, t_last = elapsed + now - t_last, now  # validation time is not training time
                if end_of_epoch or (cfg.val_every and step % cfg.val_every == 0):
                    row.update(validate())
                    t_last = time.time()
                log.append(row)
                progress.update(bar, advance=1, loss=f"{row['loss']:.4g}")
                if step % cfg.checkpoint_every == 0 or end_of_epoch or step == total or interrupted:
                    save_checkpoint()
                if interrupted:
                    raise DwbenchError(f"interrupted at step {step}/{total}; checkpoint saved in {out} — "
                                       f"rerun the same command to resume")
    finally:
        torch.use_deterministic_algorithms(prev_det)
        if old_handler is not None:
            signal.signal(signal.SIGINT, old_handler)

    record = {"method": task.method, "config": task_cfg, "train_config": cfg.to_dict(),
              "state_dict": _cpu_state(model), "log": log,
              "provenance": provenance(config={"task": task_cfg, "train": cfg.to_dict()}, seed=cfg.seed,
                                       inputs=inputs),
              "train_seconds_this_session": time.time() - t_start, "train_seconds": elapsed, "timing": timing}
    _atomic_save(record, out / FINAL)
    write_logs()
    (out / "train_summary.json").write_text(json.dumps(
        {"method": task.method, "config": task_cfg, "train_config": cfg.to_dict(), "steps": step,
         "final": log[-1] if log else None, "provenance": record["provenance"]}, indent=2, default=str))
    return record


def _cpu_state(model: torch.nn.Module) -> dict:
    """The model's weights as CPU tensors (files load anywhere)."""
    return OrderedDict((k, v.detach().cpu()) for k, v in model.state_dict().items())


def _main_thread() -> bool:
    import threading
    return threading.current_thread() is threading.main_thread()


def validation_curve(log: list[dict], key: str = "val_mpjpe_mm") -> list[tuple[int, float]]:
    """(step, value) pairs of a validation metric from a training log."""
    return [(r["step"], r[key]) for r in log if key in r and r[key] is not None and math.isfinite(r[key])]
