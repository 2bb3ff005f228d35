"""``dwbench run``: one method on one store under one input regime, scored, written as a run folder.

The run folder (dwbench/INTERFACES.md, "Run folder") is written into a hidden temporary folder beside ``out`` and
renamed onto ``out`` at the end, so ``out`` is either a complete run or absent.
"""

from __future__ import annotations

import json
import os
import shutil
from pathlib import Path
from typing import Any

import h5py
import numpy as np

from . import metrics
from .console import progress_bar
from .data.store import open_store
from .device import device_for
from .errors import DwbenchError
from .methods import Method, get_method
from .methods.observations import Observations
from .outputs import output_lock, written
from .provenance import provenance
from .run_spec import INPUTS, RunSpec, schedule_kind  # noqa: F401  (schedule_kind: part of this module's API)
from .schedule import Schedule, scored_mask
from .versions import current

#: metrics.json's layout version (data_specs/metrics.schema.json; older ones are read through dwbench.versions)
METRICS_SCHEMA_VERSION = current("metrics")
#: metrics.json's ``no_gt3d`` (and what ``dwbench run`` prints) when no sequence of the split has 3D ground truth
NO_GT3D = "no ground truth 3D in the store: no error can be computed (predictions are written to predictions.h5)"


def frame_metrics(pred: np.ndarray, gt: np.ndarray, frames: np.ndarray, root: int = 0) -> dict[str, np.ndarray]:
    """Every per-frame metric of one sequence's outputs: those of the registry :data:`dwbench.metrics.METRICS`.

    Args:
        pred, gt: (N, J, 3) mm, world frame, at output frames ``frames`` (N,) (increasing).
        root: root joint index.
    Returns:
        ``{metrics.json key: (N,)}`` in the registry's order; ``mpjve_mm`` is NaN at the first output (entry i is
        the velocity error between outputs i-1 and i).
    """
    return {m.key: m.function(pred, gt, frames, root) for m in metrics.METRICS}


def _check_out(out: Path) -> Path:
    """The temporary folder beside ``out`` (whose parent :func:`run` checked before taking the output's lock);
    raises when ``out`` cannot be created."""
    parent = out.parent
    if out.exists() and (not out.is_dir() or any(out.iterdir())):
        raise DwbenchError("already exists and is not empty; remove it or choose another --out", out)
    tmp = parent / f".{out.name}.tmp-{os.getpid()}"
    for stale in parent.glob(f".{out.name}.tmp-*"):  # left by a killed run of this output (we hold its lock)
        shutil.rmtree(stale, ignore_errors=True)
    try:
        tmp.mkdir()
    except OSError as e:
        raise DwbenchError(f"cannot write the run folder: {e.strerror}", parent) from None
    return tmp


def run(store_path: str | os.PathLike, method: str | Method, *, out: str | os.PathLike,
        spec: RunSpec | None = None, options: dict[str, Any] | None = None, progress: bool = False,
        device: str = "cpu", **spec_fields: Any) -> dict[str, Any]:
    """Run ``method`` on every sequence of the spec's split and write the run folder ``out``.

    Args:
        store_path: the store (``dwbench prepare``).
        method: a registered method name (built with ``options``) or a :class:`Method` instance.
        out: the run folder to create (its parent must exist; it must not exist or be empty).
        spec: the schedule and scoring (:class:`dwbench.run_spec.RunSpec`); or give its fields as keywords
            (``input="sparse", interval=6, eval_stride=16, ...``).
        options: method options (``--option``), checked by the method.
        progress: draw a progress bar.
        device: where a torch method runs (``auto``, ``cpu``, ``cuda``, ``mps``); a method that runs on the CPU
            only takes ``auto`` (as the CPU) or ``cpu``. Recorded in metrics.json.

    Returns:
        the metrics dict written to ``out/metrics.json``.
    """
    if spec is not None and spec_fields:
        raise DwbenchError(f"run: give a spec or its fields, not both ({', '.join(sorted(spec_fields))})")
    spec = spec or RunSpec.from_fields(**spec_fields)
    out = Path(out)
    options = dict(options or {})
    m = method if isinstance(method, Method) else get_method(method, **options)
    m.device = device_for(device, m.devices, f"method {m.name!r}")
    if spec.input not in m.inputs:
        raise DwbenchError(f"method {m.name!r} does not support --input {spec.input} "
                           f"(supports: {', '.join(m.inputs)})")
    store = open_store(store_path)
    try:
        names = store.sequence_names(split=spec.split)
        if not names:
            raise DwbenchError(f"no sequence in split {spec.split!r}", store.path)
        # Fail on impossible schedule parameters before creating anything.
        spec.schedule(store.sequence(names[0]).n_frames, store.n_views, store.fps)
        if not out.parent.is_dir():
            raise DwbenchError("output folder's parent does not exist", out.parent)
        with output_lock(out):  # a second run onto the same --out is refused, naming this one's PID
            tmp = _check_out(out)
            try:
                result = _run_into(tmp, store, names, m, spec, options=options, progress=progress, out=out)
                if out.is_dir():
                    out.rmdir()  # empty (checked above): rename needs the name free
                os.rename(tmp, out)
            except BaseException:
                shutil.rmtree(tmp, ignore_errors=True)
                raise
    finally:
        store.close()
    return result


def _checkpoint_files(options: dict) -> list[Path]:
    """The trained model files a run reads (options ``checkpoint``, ``mcc_checkpoint``, ...: a file, or a training
    folder's ``model.pt`` or, stopped early, ``checkpoint.pt``: :func:`dwbench.train.model_file`), hashed into the
    run's provenance."""
    from .train_config import model_file

    files = []
    for key, value in sorted(options.items()):
        if key.endswith("checkpoint") and value:
            p = model_file(str(value))
            if p.is_file():
                files.append(p)
    return files


def _predict_scored(m: Method, seq, spec: RunSpec, sched: Schedule, gt: np.ndarray,
                    scored: np.ndarray) -> np.ndarray:
    """The method's poses (N_out, J, 3) float32 for one sequence, checked: right shape, finite where scored.
    A method that predicts subsets computes only the scored frames (the others are NaN)."""
    name = seq.name
    # what the cameras saw through the run's source, and nothing else: no ground truth, no other source
    seq = Observations(seq, spec.source)
    if m.predicts_subset and not scored.all():
        sub = np.asarray(m.predict(seq, spec.source, sched, frames=sched.output_frames[scored]))
        if sub.shape != gt[scored].shape:
            raise DwbenchError(f"method {m.name!r} returned poses of shape {sub.shape} for {name}; "
                               f"expected {gt[scored].shape} (N_scored, J, 3)")
        pred = np.full(gt.shape, np.nan, dtype=np.float32)
        pred[scored] = sub
    else:
        pred = np.asarray(m.predict(seq, spec.source, sched))
    if pred.shape != gt.shape:
        raise DwbenchError(f"method {m.name!r} returned poses of shape {pred.shape} for {name}; "
                           f"expected {gt.shape} (N_out, J, 3)")
    if np.isinf(pred[scored]).any():
        raise DwbenchError(f"method {m.name!r} returned infinite poses for {name}")
    # NaN is a joint the method could not estimate (fewer than 2 views saw it): kept, left out of the metrics
    # Scored from the float32 that is written, so predictions.h5 reproduces metrics.json exactly.
    return pred.astype(np.float32)


def _write_sequence(f: h5py.File, seq, sched: Schedule, pred: np.ndarray, gt: np.ndarray,
                    scored: np.ndarray) -> None:
    """One sequence's group of predictions.h5."""
    g = f.create_group(f"sequences/{seq.name}")
    g.attrs.update(subject=seq.subject, action=seq.action, n_frames=seq.n_frames)
    g.create_dataset("frames", data=sched.output_frames.astype(np.int32))
    g.create_dataset("pred3d", data=pred)
    g.create_dataset("gt3d", data=gt)
    g.create_dataset("scored", data=scored)


def _summary(m: Method, store, names: list[str], spec: RunSpec, options: dict, per_frame: dict,
             actions: np.ndarray, trained: list[Path]) -> dict[str, Any]:
    """metrics.json's fields but the model, schedule, per-sequence and provenance ones: what ran and its scores
    per action (every per-frame metric aggregated over the scored frames)."""
    result: dict[str, Any] = {
        "schema_version": METRICS_SCHEMA_VERSION, "method": m.name, "label": m.label or m.name,
        "input": spec.input, "input_type": m.input_type(spec.input),
        "interval": spec.interval, "interval_ms": spec.interval * 1000.0 / store.fps, "window": spec.window,
        "source": spec.source, "source_profile": _source_profile(store.sequence(names[0]), spec.source),
        "device": str(m.device), "dataset": store.dataset, "split": spec.split, "store": str(store.path),
        "eval_stride": spec.eval_stride,
        # the method's own default counts: a densewarper run without --option ablation=... is the full model
        "ablation": m.options.get("ablation", options.get("ablation")), "n_frames": int(actions.size),
        "n_sequences": len(names)}
    if trained:  # where the training curve lives (dwbench report --plots draws it)
        result["train_dir"] = str(trained[0].parent.resolve())
    for k in metrics.METRIC_KEYS:  # metrics.json holds them in the registry's order
        values = np.concatenate(per_frame[k]) if per_frame[k] else np.zeros(0)
        ok = np.isfinite(values)  # mpjve has no value at each sequence's first output
        result[k] = metrics.aggregate_per_action(values[ok], actions[ok]) if ok.any() else None
    return result


def _run_into(tmp: Path, store, names, m: Method, spec: RunSpec, *, options, progress,
              out: Path | None = None) -> dict[str, Any]:
    """Predict, score and write every sequence into ``tmp`` (predictions.h5, schedule.json, metrics.json); a
    failed write is one line naming the file under ``out`` (the run folder ``tmp`` is renamed to), with exit
    status 3 for a full disk or a file-size limit."""
    out = tmp if out is None else out

    def write(name: str, data: str | bytes, what: str) -> None:
        with written(tmp / name, "wb" if isinstance(data, bytes) else "w", what, shown=out / name) as fh:
            fh.write(data)

    schedules: dict[int, Schedule] = {}
    per_frame: dict[str, list[np.ndarray]] = {k: [] for k in metrics.METRIC_KEYS}
    actions: list[np.ndarray] = []
    per_sequence: dict[str, float | None] = {}
    excluded = {"poses": 0, "joints": 0}
    config = {"method": m.name, "options": {k: str(v) for k, v in options.items()}, **spec.as_dict()}
    trained = _checkpoint_files(options)
    prov = provenance(config=config, seed=spec.seed, inputs=[store.path, *trained])
    # Built in memory and written by Python: libhdf5 can crash the process when the disk fills mid-write.
    with h5py.File(tmp / "predictions.h5", "w", driver="core", backing_store=False) as f, \
            progress_bar(progress, "seq", transient=True) as bar:
        f.attrs["method"] = m.name
        f.attrs["provenance"] = json.dumps(prov, sort_keys=True, default=str)
        task = bar.add_task(f"{m.name} {spec.input}", total=len(names))
        for name in names:
            seq = store.sequence(name)
            if seq.n_frames not in schedules:
                schedules[seq.n_frames] = spec.schedule(seq.n_frames, store.n_views, store.fps)
            sched = schedules[seq.n_frames]
            gt = np.asarray(seq.gt3d, dtype=np.float32)[sched.output_frames]
            scored = scored_mask(sched, spec.eval_stride)
            pred = _predict_scored(m, seq, spec, sched, gt, scored)
            _write_sequence(f, seq, sched, pred, gt, scored)
            if not seq.has_gt3d:  # a recording without ground truth: predictions only, nothing to score
                per_sequence[name] = None
                bar.advance(task)
                continue
            # scored frames only (velocities across the gaps between scored groups are per frame of gap), so
            # every method is scored on the same frames whether or not it predicted the others
            # a pose with a joint the method could not estimate (NaN) is left out of every metric, and counted
            complete = np.isfinite(pred[scored]).all(axis=(1, 2))
            excluded["poses"] += int((~complete).sum())
            excluded["joints"] += int(np.isnan(pred[scored]).any(axis=-1).sum())
            keep = np.flatnonzero(scored)[complete]
            fm = frame_metrics(pred[keep].astype(np.float64), gt[keep].astype(np.float64),
                               sched.output_frames[keep], store.root_joint)
            for k, values in fm.items():
                per_frame[k].append(values)
            actions.append(np.full(keep.size, seq.action, dtype=object))
            per_sequence[name] = float(fm["mpjpe_mm"].mean()) if keep.size else None
            bar.advance(task)
        f.flush()
        image = f.id.get_file_image()
    write("predictions.h5", bytes(image), "the predictions")

    all_actions = np.concatenate(actions) if actions else np.zeros(0, dtype=object)
    if all_actions.size == 0 and actions and not excluded["poses"]:
        raise DwbenchError(f"no output frame was scored (eval stride {spec.eval_stride})")
    result = _summary(m, store, names, spec, options, per_frame, all_actions, trained)
    result["excluded"] = excluded
    if not actions:  # every metric null, and why
        result["no_gt3d"] = NO_GT3D
    sched0 = next(iter(schedules.values())).params()
    sched0.pop("n_frames")
    result.update(model=m.describe(), schedule=sched0, per_sequence_mpjpe_mm=per_sequence, provenance=prov)
    write("schedule.json", json.dumps({str(n): s.to_dict() for n, s in sorted(schedules.items())}), "the schedule")
    write("metrics.json", json.dumps(result, indent=2, default=str) + "\n", "the metrics")
    return result


def _source_profile(seq, source: str) -> str | None:
    """The versioned detector profile behind a synthetic source (``synthetic:sb-like@2``, with its share for a
    profile that has one: ``synthetic:sb-systematic@1,share=0.25``), None for others.
    Stores written before profiles had versions recorded the bare name: that was version 1."""
    attrs = seq.source_attrs(source)
    profile = attrs.get("profile")
    if attrs.get("kind") != "synthetic" or not isinstance(profile, str):
        return None
    versioned = profile if "@" in profile else f"{profile}@{int(attrs.get('version', 1))}"
    # each systematic share is a detector of its own: its runs get a section of their own
    return versioned if attrs.get("share") is None else f"{versioned},share={float(attrs['share']):g}"


def method_options(pairs: list[str] | tuple[str, ...] = (), **named: Any) -> dict[str, Any]:
    """Method options from ``--option KEY=VALUE`` strings (values parsed as YAML scalars: ``true``, ``3``,
    ``0.5``, text) plus the named options that are not ``None`` (``fill``, ``checkpoint``)."""
    import yaml

    opts: dict[str, Any] = {}
    for pair in pairs:
        key, sep, value = pair.partition("=")
        if not sep or not key.strip():
            raise DwbenchError(f"--option needs KEY=VALUE, got {pair!r}")
        try:
            opts[key.strip().replace("-", "_")] = yaml.safe_load(value) if value.strip() else ""
        except yaml.YAMLError:
            opts[key.strip().replace("-", "_")] = value
    opts.update({k: v for k, v in named.items() if v is not None})
    return opts
