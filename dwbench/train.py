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
import re
import time
from collections import OrderedDict
from pathlib import Path
from typing import Any, Protocol, Sequence

import numpy as np
import torch

from . import interrupts
from .device import device_for, to_device
from .errors import DwbenchError
from .outputs import output_lock, publish, write_output, written
from .provenance import provenance
from .versions import migrate, stamped
from .train_config import (CHECKPOINT, FINAL, LOG, TIMING, TrainConfig, lr_at,  # noqa: F401  (this module's API)
                           model_file)


class TrainTask(Protocol):
    """What a learned method hands to :func:`train`."""

    method: str
    #: torch device types the task can train on (``"cpu"``, ``"cuda"``, ``"mps"``); a task without accelerator
    #: support declares ``("cpu",)``
    devices: tuple[str, ...]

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


def _atomic_save(obj: Any, path: Path) -> None:
    """``obj`` (reduced to :func:`_plain` data) saved at ``path``: written beside it, flushed to the disk, then
    renamed over it, so ``path`` holds the old file or the whole new one."""
    import io

    buf = io.BytesIO()  # serialised in memory: torch's zip writer hides a failed write behind its own error
    torch.save(_plain(obj), buf)
    tmp = path.with_name(path.name + ".tmp")
    with written(tmp, "wb", what="the checkpoint", shown=path) as f:
        f.write(buf.getbuffer())
    publish(tmp, path, what="the checkpoint")


def _numpy_safe() -> list:
    """The numpy types a checkpoint may hold besides what ``weights_only`` admits by default (scalars and arrays,
    as a task's config or validation may carry): their pickles rebuild an array or a number, never call out. The
    two rebuilders are admitted under both numpy spellings (``numpy.core`` in numpy 1, ``numpy._core`` in numpy
    2): a file written under one is read under the other."""
    dtypes = getattr(np, "dtypes", None)
    safe: list = [np.dtype, np.ndarray, *(getattr(dtypes, n) for n in dir(dtypes) if n.endswith("DType"))]
    for module in ("numpy._core.multiarray", "numpy.core.multiarray"):
        try:
            m = __import__(module, fromlist=["scalar", "_reconstruct"])
            found = [m.scalar, m._reconstruct]
        except (ImportError, AttributeError):
            continue
        for f in found:
            safe += [(f, f"{prefix}.{f.__name__}") for prefix in ("numpy.core.multiarray", "numpy._core.multiarray")]
        break
    return safe


def _numpy_admitted():
    """The context in which a weights-only load admits :func:`_numpy_safe` (torch >= 2.5; older torch admits
    its defaults only, so a checkpoint holding numpy values is refused there)."""
    import contextlib

    if not hasattr(torch.serialization, "safe_globals"):
        return contextlib.nullcontext()
    return torch.serialization.safe_globals(_numpy_safe())


def _plain(obj: Any) -> Any:
    """``obj`` with every value one a weights-only ``torch.load`` admits: tensors, dicts, lists, tuples, numbers,
    strings (numpy scalars become numbers, numpy arrays lists, paths strings). Anything else is a bug in the
    task that produced it and raises ``TypeError`` here rather than a checkpoint that cannot be loaded."""
    if obj is None or isinstance(obj, (bool, int, float, str, bytes, torch.Tensor, torch.dtype, torch.device)):
        return obj
    if isinstance(obj, np.generic):
        return obj.item()
    if isinstance(obj, np.ndarray):
        return obj.tolist()
    if isinstance(obj, os.PathLike):
        return os.fspath(obj)
    if isinstance(obj, dict):
        kind = OrderedDict if isinstance(obj, OrderedDict) else dict
        return kind((_plain(k), _plain(v)) for k, v in obj.items())
    if isinstance(obj, list):
        return [_plain(v) for v in obj]
    if isinstance(obj, tuple):
        return tuple(_plain(v) for v in obj)
    raise TypeError(f"a checkpoint cannot hold a {type(obj).__module__}.{type(obj).__qualname__}")


def load_data(path: Path, what: str = "not a readable dwbench checkpoint") -> Any:
    """The object saved in ``path``, read with ``weights_only=True``: a file that holds code (any type beyond
    tensors, containers, numbers, strings and numpy scalars/arrays) is refused in one line naming the first such
    type, before anything in it runs; an unreadable file gets ``what`` and the error's type."""
    import pickle

    try:
        with _numpy_admitted():
            return torch.load(path, map_location="cpu", weights_only=True)
    except pickle.UnpicklingError as e:
        found = re.search(r"GLOBAL ([\w.]+)", str(e))  # torch names the global it refused, before calling it
        if found:
            raise DwbenchError(f"refused: the file holds code, not only data; dwbench loads checkpoints that "
                               f"hold tensors, dicts, lists, numbers and strings (first disallowed type: "
                               f"{found.group(1)})", path) from None
        raise DwbenchError(f"{what} ({type(e).__name__})", path) from None
    except OSError as e:
        raise DwbenchError(f"{what} ({e.strerror or type(e).__name__})", path) from None
    except Exception as e:  # torch raises many types for a truncated or corrupt file
        raise DwbenchError(f"{what} ({type(e).__name__})", path) from None


def _write_lines(path: Path, rows: list[dict]) -> None:
    """JSON lines, atomically."""
    tmp = path.with_name(path.name + ".tmp")
    with written(tmp, "w", what="the training log", shown=path) as f:
        f.write("".join(json.dumps(row) + "\n" for row in rows))
    publish(tmp, path, what="the training log")


def check_compatible(saved: dict, expected: dict, path: Path) -> None:
    """Refuse a checkpoint trained for another method, schedule or architecture."""
    diffs = [f"{k}: checkpoint {saved.get(k)!r} != requested {v!r}" for k, v in expected.items()
             if k in saved and saved.get(k) != v]
    missing = [k for k in expected if k not in saved]
    if diffs or missing:
        what = "; ".join(diffs + [f"{k}: not in checkpoint" for k in missing])
        raise DwbenchError(f"checkpoint was trained for something else ({what})", path)


def load_model_file(path: str | os.PathLike, method: str) -> dict:
    """Load a final ``model.pt`` (or a ``checkpoint.pt``; :func:`model_file`) and check it belongs to ``method``.

    Returns the dict with ``method``, ``config``, ``state_dict``, ``provenance``, migrated to the current
    checkpoint version (:func:`dwbench.versions.migrate`; a newer one is refused).
    """
    path = model_file(path)
    if not path.exists():
        raise DwbenchError("checkpoint not found", path)
    blob = load_data(path)
    if isinstance(blob, dict):
        blob = migrate("checkpoint", blob, path)  # before the fields are read: a newer file may name them otherwise
    missing = [k for k in ("method", "config", "state_dict") if not isinstance(blob, dict) or k not in blob]
    if missing:
        raise DwbenchError(f"not a dwbench checkpoint (no {missing[0]!r})", path)
    if not isinstance(blob["config"], dict) or not isinstance(blob["state_dict"], dict):
        raise DwbenchError("not a dwbench checkpoint (its config or state_dict is not a mapping)", path)
    if blob["method"] != method:
        raise DwbenchError(f"checkpoint is for method {blob['method']!r}, not {method!r}", path)
    return blob


def train(task: TrainTask, out_dir: str | os.PathLike, cfg: TrainConfig, *, quiet: bool = False,
          inputs: Sequence = (), device: str = "cpu") -> dict:
    """Train ``task``'s model into ``out_dir``, resuming from ``out_dir/checkpoint.pt`` if present.

    ``device`` (:func:`dwbench.device.resolve_device`): where the model, the batches and the loss live; a task
    whose ``devices`` do not include it is refused there (``auto`` falls back to the CPU). Not part of the
    training options: a training may resume on another device; checkpoints and model.pt hold CPU tensors.

    Returns the final record (also saved as ``out_dir/model.pt``): method, config, train config,
    state_dict, validation history, provenance.
    """
    out = Path(out_dir)
    created = not out.exists()
    try:
        out.mkdir(parents=True, exist_ok=True)
    except OSError as e:
        raise DwbenchError(f"cannot create the training folder: {e.strerror}", out) from None
    try:
        with output_lock(out):  # a second training into the same --out is refused, naming this one's PID
            return _train(task, out, cfg, quiet=quiet, inputs=inputs, device=device)
    except BaseException:
        if created and out.is_dir() and not any(out.iterdir()):  # nothing was written: leave nothing behind
            out.rmdir()
        raise


class _Session:
    """One training session in folder ``out``: the model and optimiser on their device, the state a checkpoint
    holds (step, log, timing, training seconds, extensions), and the steps that change it."""

    def __init__(self, task: TrainTask, out: Path, cfg: TrainConfig, device: str):
        self.task, self.out, self.cfg = task, out, cfg
        self.task_cfg = _plain(task.config())  # as a checkpoint holds it, so the two compare equal
        self.dev = device_for(device, task.devices, task.method)
        torch.manual_seed(cfg.seed)
        np.random.seed(cfg.seed % (2 ** 32))
        self.model = task.build_model().to(self.dev)
        self.optim = torch.optim.Adam([p for p in self.model.parameters() if p.requires_grad], lr=cfg.lr,
                                      weight_decay=cfg.weight_decay)
        self.n_items = task.n_items()
        if self.n_items < cfg.batch_size:
            raise DwbenchError(f"only {self.n_items} training items for batch size {cfg.batch_size}")
        self.steps_per_epoch = self.n_items // cfg.batch_size  # drop_last, like the official code
        self.total = self.steps_per_epoch * cfg.epochs
        if cfg.max_steps is not None:
            self.total = min(self.total, cfg.max_steps)
        self.step, self.elapsed = 0, 0.0
        self.log: list[dict] = []
        self.timing: list[dict] = []
        self.extended: list[dict] = []
        self.validation_due = False  # a signal stopped the validation of the last logged step: redo on resume

    def resume(self) -> None:
        """Load ``checkpoint.pt`` if there is one: same task config, same training options (or a larger budget,
        recorded in ``extended``)."""
        ck_path = self.out / CHECKPOINT
        if not ck_path.exists():
            return
        ck = _load_checkpoint(ck_path)
        check_compatible(ck["config"], self.task_cfg, ck_path)
        self.extended = list(ck["extended"])
        if ck["train_config"] != self.cfg.to_dict():
            self.extended.append(_extension(ck["train_config"], self.cfg.to_dict(), ck["step"], ck_path))
        self.model.load_state_dict(ck["state_dict"])
        self.optim.load_state_dict(ck["optimizer"])
        self.step, self.log = ck["step"], ck["log"]
        self.timing, self.elapsed = ck["timing"], ck["elapsed_s"]
        self.validation_due = bool(ck["validation_due"])

    def write_logs(self) -> None:
        _write_lines(self.out / LOG, self.log)
        _write_lines(self.out / TIMING, self.timing)

    def save_checkpoint(self) -> None:
        _atomic_save(stamped("checkpoint", {
            "method": self.task.method, "config": self.task_cfg, "train_config": self.cfg.to_dict(),
            "state_dict": _cpu_state(self.model), "optimizer": to_device(self.optim.state_dict(), "cpu"),
            "step": self.step, "log": self.log, "timing": self.timing, "elapsed_s": self.elapsed,
            "extended": self.extended, "validation_due": self.validation_due}), self.out / CHECKPOINT)
        self.write_logs()

    def validate(self) -> dict:
        """The task's validation metrics, and the training seconds they were reached in. A SIGINT/SIGTERM
        stops a validation at once (:func:`interrupts.abortable`): it returns ``{}`` and sets
        ``validation_due``, and the resumed training validates that step before its next one, so its log is
        the uninterrupted one."""
        self.model.eval()
        try:
            with torch.no_grad(), interrupts.abortable():
                metrics = self.task.validate(self.model)
        except interrupts.Interrupted:
            self.validation_due = True
            return {}
        self.validation_due = False
        self.timing.append({"step": self.step, "elapsed_s": round(self.elapsed, 3)})
        return metrics

    def train_step(self) -> dict:
        """One optimiser step on the next batch (the data order is a per-epoch permutation of the seed, so a
        resumed or extended training sees the batches an uninterrupted one would); returns its log row."""
        cfg = self.cfg
        epoch, within = divmod(self.step, self.steps_per_epoch)
        perm = np.random.default_rng([cfg.seed, epoch]).permutation(self.n_items)
        idx = perm[within * cfg.batch_size:(within + 1) * cfg.batch_size]
        for group in self.optim.param_groups:
            group["lr"] = lr_at(cfg, epoch)
        torch.manual_seed(cfg.seed * 1_000_003 + self.step)
        self.model.train()
        loss = self.task.loss(self.model, to_device(self.task.batch(idx), self.dev))
        if not torch.isfinite(loss):
            raise DwbenchError(f"training diverged at step {self.step} (loss {loss.item()})")
        self.optim.zero_grad(set_to_none=True)
        loss.backward()
        if cfg.grad_clip:
            torch.nn.utils.clip_grad_norm_(self.model.parameters(), cfg.grad_clip)
        self.optim.step()
        self.step += 1
        return {"step": self.step, "epoch": epoch, "loss": float(loss.item()), "lr": lr_at(cfg, epoch)}

    def final_record(self, inputs: Sequence, seconds_this_session: float) -> dict:
        cfg = self.cfg.to_dict()
        return stamped("checkpoint", {
            "method": self.task.method, "config": self.task_cfg, "train_config": cfg,
            "state_dict": _cpu_state(self.model), "log": self.log,
            "provenance": provenance(config={"task": self.task_cfg, "train": cfg}, seed=self.cfg.seed, inputs=inputs),
            "train_seconds_this_session": seconds_this_session, "train_seconds": self.elapsed,
            "timing": self.timing, "extended": self.extended})


def _interrupted(s: _Session, out: Path) -> DwbenchError:
    return DwbenchError(f"interrupted at step {s.step}/{s.total}; checkpoint saved in {out} — rerun the same "
                        f"command to resume")


def _train(task: TrainTask, out: Path, cfg: TrainConfig, *, quiet: bool, inputs: Sequence, device: str) -> dict:
    """:func:`train` inside the output's lock: resume, step (validating and checkpointing on schedule) until the
    budget is spent or SIGINT/SIGTERM arrives (then checkpoint and stop with one line), write ``model.pt``."""
    from rich.progress import TextColumn

    from .console import progress_bar

    if not os.access(out, os.W_OK):
        raise DwbenchError("training folder is not writable", out)
    s = _Session(task, out, cfg, device)
    s.resume()
    prev_det = torch.are_deterministic_algorithms_enabled()
    torch.use_deterministic_algorithms(True, warn_only=True)
    t_start = time.time()
    bar_columns = (TextColumn("loss {task.fields[loss]}"),)
    try:
        with interrupts.deferred(), progress_bar(not quiet, "steps", extra=bar_columns) as progress:
            bar = progress.add_task(f"train {task.method}", total=s.total, completed=s.step, loss="-")
            if cfg.val_every and s.step == 0 and not s.log:
                row = {"step": 0, **s.validate()}
                if s.validation_due:
                    raise DwbenchError(f"interrupted before the first step; nothing saved in {out} — rerun the "
                                       f"same command to start")
                s.log.append(row)
            elif s.validation_due:  # the validation a signal stopped, before anything else
                s.log[-1].update(s.validate())
                if s.validation_due:
                    s.save_checkpoint()
                    raise _interrupted(s, out)
            t_last = time.time()
            while s.step < s.total:
                row = s.train_step()
                end_of_epoch = s.step % s.steps_per_epoch == 0 or s.step == s.total
                now = time.time()
                s.elapsed, t_last = s.elapsed + now - t_last, now  # validation time is not training time
                if end_of_epoch or (cfg.val_every and s.step % cfg.val_every == 0):
                    row.update(s.validate())
                    t_last = time.time()
                s.log.append(row)
                progress.update(bar, advance=1, loss=f"{row['loss']:.4g}")
                stopping = interrupts.pending()
                if s.step % cfg.checkpoint_every == 0 or end_of_epoch or s.step == s.total or stopping:
                    s.save_checkpoint()
                if stopping:
                    raise _interrupted(s, out)
    finally:
        torch.use_deterministic_algorithms(prev_det)
    record = s.final_record(inputs, time.time() - t_start)
    _atomic_save(record, out / FINAL)
    s.write_logs()
    write_output(out / "train_summary.json", json.dumps(
        {"method": task.method, "config": s.task_cfg, "train_config": cfg.to_dict(), "steps": s.step,
         "final": s.log[-1] if s.log else None, "provenance": record["provenance"]}, indent=2, default=str),
        what="the training summary")
    return record


#: training fields a resumed training may raise (it then runs on from where it stopped, as an uninterrupted run
#: with the larger budget would have: the data order and the LR schedule are per epoch, not per budget)
EXTENSIBLE = ("max_steps", "epochs")


def _load_checkpoint(path: Path) -> dict:
    """A ``checkpoint.pt`` to resume from, checked: readable, of a version this dwbench reads (migrated to the
    current one: :func:`dwbench.versions.migrate`), with every field a resume needs."""
    ck = load_data(path, "cannot resume: the checkpoint is not readable; remove it to start over")
    if isinstance(ck, dict):
        ck = migrate("checkpoint", ck, path)
    need = ("config", "train_config", "state_dict", "optimizer", "step", "log", "timing", "elapsed_s", "extended",
            "validation_due")
    missing = [k for k in need if not isinstance(ck, dict) or k not in ck]
    if missing:
        raise DwbenchError(f"cannot resume: the checkpoint has no {missing[0]!r} (not written by dwbench train?)",
                           path)
    if not isinstance(ck["step"], int) or ck["step"] < 0 or not isinstance(ck["log"], list):
        raise DwbenchError("cannot resume: the checkpoint's step or log is damaged", path)
    return ck


def _extension(saved: dict, wanted: dict, step: int, path: Path) -> dict:
    """The record of a resume with a larger budget; refuses any other change, naming it."""
    changed = sorted(k for k in set(saved) | set(wanted) if saved.get(k) != wanted.get(k))
    fixed = [k for k in changed if k not in EXTENSIBLE]
    if fixed:
        what = ", ".join(f"{k}: checkpoint {saved.get(k)!r}, now {wanted.get(k)!r}" for k in fixed)
        raise DwbenchError(f"checkpoint was written with other training options ({what}); use the same options "
                           f"to resume, or another --out", path)
    for k in changed:
        old, new = saved.get(k), wanted.get(k)
        shorter = (new is not None and new < step) if k == "max_steps" else (new is not None and old is not None
                                                                             and new < old)
        if shorter:
            raise DwbenchError(f"{k}: the checkpoint has {step} steps with {k}={old!r}, now {new!r}: a training "
                               f"can be extended, not shortened", path)
    return {"at_step": int(step), "from": {k: saved.get(k) for k in changed}, "to": {k: wanted.get(k) for k in changed}}


def _cpu_state(model: torch.nn.Module) -> dict:
    """The model's weights as CPU tensors (files load anywhere)."""
    return OrderedDict((k, v.detach().cpu()) for k, v in model.state_dict().items())


def validation_curve(log: list[dict], key: str = "val_mpjpe_mm") -> list[tuple[int, float]]:
    """(step, value) pairs of a validation metric from a training log."""
    return [(r["step"], r[key]) for r in log if key in r and r[key] is not None and math.isfinite(r[key])]
