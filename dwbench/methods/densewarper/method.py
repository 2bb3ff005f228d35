"""``densewarper``: the paper's method behind the one method contract, its training task, and streaming.

Pipeline per group (:mod:`.groups`): captured heatmaps of the M views (time-rank order) -> epipolar fusion
(:mod:`.fusion`, no parameters) -> the M(M-1) Warpers of :class:`.model.DenseWarperModel` -> windowed
soft-argmax per (view, frame) -> DLT of the M views at each output frame (world mm).

Options (``dwbench run --method densewarper --option KEY=VALUE``):
``checkpoint`` (``dwbench train --method densewarper``; not needed for ``ablation=none|fusion``),
``ablation`` ``none`` (replicated heatmaps triangulated) | ``fusion`` (fused maps, no Warper) | ``full``,
``grouping`` ``block`` (the paper's groups) | ``sliding`` (each capture with the latest of every view),
``stream`` (run the sliding window capture by capture with cached heatmaps and time it),
``fusion`` / ``lam`` (for the ablations without a checkpoint; a checkpoint brings its own),
``weighted`` (weight the DLT by heatmap peaks; default off like the official code), ``batch`` (groups per
forward).

Training (:class:`DenseWarperTask`): block groups of the train split under the same schedule (interval or
window), every ``group_stride``-th group (official: 20), batch 4, Adam 1e-3 (the paper's table; the official
code uses 1e-4), robust 2D loss (Barron, reference-implementation.md §1.4; ``loss=l1`` for one that does not
saturate on large motions) on the soft-argmax of every warped
(view, frame) heatmap against the GT joint of that frame projected into that view's crop
(``loss_target=own-frame`` reproduces the official code's supervision with the view's own frame, §7.1).
Validation: root-relative MPJPE of the method on the block groups of the first ``max_val_sequences`` test
sequences that strided scoring keeps at ``val_stride`` (about 1/``val_stride`` of each clip's frames, spread over it:
:func:`dwbench.schedule.strided_groups`; the official code validates on the test set too). The rule and both
numbers are part of the training config, so a resumed training's curve stays on one validation subset.
"""

from __future__ import annotations

import time
from pathlib import Path
from typing import Any, ClassVar

import numpy as np
import torch

from ...data.store import open_store
from ...device import model_device
from ...schedule import scored_mask
from ...errors import DwbenchError
from ...train import check_compatible, load_model_file
from .. import register
from ...options import Option, check_options
from ..base import Method
from .decode import LOSSES, loss_fn
from .groups import (GROUPINGS, Group, decode_targets, group_inputs, output_frames_of, schedule_groups,
                     seen_joints, target_keypoints)
from . import kernel
from .model import ABLATIONS, FUSIONS, DenseWarperModel, count_params, flops_per_group

METHOD = "densewarper"
#: how validation groups are chosen (:func:`dwbench.schedule.strided_groups`: a share of each clip's frames, i.e.
#: of its time), recorded in the training config: a checkpoint validated by another rule (before it: every n-th
#: group whatever the interval) is not resumed
VALIDATION_RULE = "time-share"
# The CPU default architecture (chosen by measurement: benchmarks/warper.py, README "DenseWarper on CPU").
CPU_ARCH: dict[str, Any] = {"channels": 16, "blocks": 2, "offset_stride": 4}
OFFICIAL_ARCH: dict[str, Any] = {"channels": 128, "blocks": 20, "offset_stride": 1}


def _fusion_of(model: DenseWarperModel) -> str:
    """The fusion the model's forward reads: none for ablation ``none``, which never looks at fused maps."""
    return "none" if model.ablation == "none" else model.fusion


def _slots(groups: list[Group]) -> list[int]:
    """The frame slots that the groups output (only their Warpers need to run)."""
    return sorted({int(t) for g in groups for t in g.targets})


def schedule_key(schedule) -> dict:
    """What a checkpoint must match: the schedule kind, interval and window it was trained for."""
    return {"schedule_kind": schedule.kind, "interval": int(schedule.interval),
            "window": None if schedule.window is None else int(schedule.window), "n_views": int(schedule.n_views)}


def load_densewarper(checkpoint, schedule=None) -> tuple[DenseWarperModel, dict]:
    """A trained model from a training folder or ``model.pt``; refused if trained for another schedule."""
    blob = load_model_file(checkpoint, METHOD)
    if schedule is not None:
        check_compatible(blob["config"], schedule_key(schedule), Path(checkpoint))
    model = DenseWarperModel(**blob["config"]["arch"])  # an older file's arch is completed by its migration
    try:
        model.load_state_dict(blob["state_dict"])
    except RuntimeError as e:
        raise DwbenchError(f"checkpoint does not fit its recorded architecture: {str(e).splitlines()[0]}",
                           checkpoint) from None
    return model.eval(), blob["config"]


@register(METHOD)
class DenseWarper(Method):
    """Epipolar fusion + per-temporal-mode deformable Warpers + triangulation (ICLR 2026)."""

    label = "DenseWarper"
    learned = True
    # full: the Full references of the same pipeline (ablation none or fusion on every view at every frame)
    inputs = ("sparse", "full")
    devices = ("cpu", "cuda", "mps")
    predicts_subset = True
    OPTIONS = {
        "ablation": Option("full", "none: replicated heatmaps; fusion: fused maps, no Warper; full: + Warpers",
                           choices=ABLATIONS),
        "grouping": Option("block", "the paper's block groups, or a sliding window per capture",
                           choices=GROUPINGS),
        "stream": Option(False, "run the sliding window capture by capture and time it"),
        "fusion": Option("paper", "fused maps of the ablations without a checkpoint (a checkpoint brings its own)",
                         choices=FUSIONS),
        "lam": Option(0.5, "λ of the paper's fusion (ablations without a checkpoint)", minimum=0),
        "weighted": Option(False, "weight the DLT by heatmap peaks (default off, like the official code)"),
        "batch": Option(8, "groups per forward", minimum=1),
    }
    train_inputs = ("sparse",)
    TRAIN_OPTIONS = {
        "arch": Option("cpu", "Warper size: cpu (16 ch, 2 blocks, offsets at 1/4) or official (128 ch, 20 blocks)",
                       choices=("cpu", "official")),
        "channels": Option(None, "override the architecture's channels", type=int, minimum=1),
        "blocks": Option(None, "override the architecture's residual blocks", type=int, minimum=1),
        "offset_stride": Option(None, "override the offset resolution divisor", type=int, minimum=1),
        "fusion": Option("paper", "fused maps the Warpers learn from", choices=FUSIONS),
        "lam": Option(0.5, "λ of the paper's fusion", minimum=0),
        "warp_input": Option("fused", "the map the warps move: fused (starts at fusion-only) or own (official)",
                             choices=("fused", "own")),
        "group_stride": Option(20, "use every n-th training group (official 20)", minimum=1),
        "val_stride": Option(64, "validate on about 1/n of each test clip's frames (every n-th group at interval 1)",
                             minimum=1),
        "loss": Option("robust", "2D loss: robust (official Barron α=-10, flat beyond ~16 px) or l1",
                       choices=LOSSES),
        "loss_target": Option("target-frame", "supervise with the target frame's pose or the view's own",
                              choices=("target-frame", "own-frame")),
        "max_val_sequences": Option(4, "validate on at most this many test sequences", minimum=1),
        "cache_mb": Option(4096.0, "memory for cached training/validation inputs (MB; results unchanged)",
                           minimum=0),
    }
    train_defaults: ClassVar[dict[str, Any]] = {"epochs": 3, "batch_size": 4, "lr": 1e-3, "lr_milestones": [2],
                                                "lr_gamma": 0.2, "checkpoint_every": 25}

    def __init__(self, **options: Any) -> None:
        ablation = options.get("ablation") or "full"
        if ablation != "full" and options.get("checkpoint") is None:
            options = {**options, "checkpoint": ""}  # no learned part is used: nothing to load
        super().__init__(**options)
        self.stream = self.options["stream"]
        self.grouping = "sliding" if self.stream else self.options["grouping"]
        self.label = self.row_label()
        self._model: DenseWarperModel | None = None
        self._config: dict | None = None
        self.device = torch.device("cpu")   # set by the runner (--device)
        self._latency_ms: list[float] = []
        self._n_groups = 0

    @classmethod
    def needs_training(cls, input: str, options: dict) -> bool:
        """Only the Warper is learned: the ablations none / fusion and the Full references need no model."""
        return input != "full" and (options.get("ablation") or "full") == "full"

    @classmethod
    def cannot_run(cls, input: str, options: dict) -> str | None:
        if input == "full" and (options.get("ablation") or "full") == "full":
            return "full input is for the Full references (ablation none or fusion): nothing to warp"
        return super().cannot_run(input, options)

    def row_label(self) -> str:
        """The table label: what tells this run apart from other DenseWarper rows (ablation, fusion, weighting,
        streaming). The checkpoint's own fusion is only known once it is loaded; ``describe`` records it."""
        o = self.options
        parts = {"none": ["replicated, no fusion"], "fusion": ["fusion only"], "full": []}[o["ablation"]]
        if o["ablation"] != "none" and o["fusion"] != "paper":
            parts.append(f"{o['fusion']} fusion")
        if o["weighted"]:
            parts.append("peak-weighted DLT")
        if self.stream:  # its own row: same poses as sliding batches, and a latency
            parts.append("streaming")
        return "DenseWarper" + (f" ({', '.join(parts)})" if parts else "")

    # -- model --------------------------------------------------------------------------------
    def model_for(self, schedule, n_joints: int, heatmap_size: int) -> DenseWarperModel:
        if self._model is None:
            if self.options["ablation"] == "full":
                self._model, self._config = load_densewarper(self.options["checkpoint"], schedule)
                self._model.ablation = "full"
                # offsets and dilations are in heatmap px: a Warper on heatmaps of another size runs but is wrong
                got = (self._model.n_joints, self._model.heatmap_size)
                if got != (n_joints, heatmap_size):
                    raise DwbenchError(f"checkpoint's Warpers are for {got[0]} joints on {got[1]} px heatmaps, the "
                                       f"store has {n_joints} joints on {heatmap_size} px: prepare the store with "
                                       f"--heatmap-size {got[1]}", self.options["checkpoint"])
            else:
                fusion = self.options["fusion"]
                self._model = DenseWarperModel(n_views=schedule.n_views, n_joints=n_joints,
                                               heatmap_size=heatmap_size, lam=float(self.options["lam"]),
                                               fusion=fusion, ablation=self.options["ablation"],
                                               **CPU_ARCH).eval()
            self._model.to(self.device)
        return self._model

    # -- the contract -------------------------------------------------------------------------
    def predict(self, seq, source: str, schedule, frames=None) -> np.ndarray:
        """Poses (N, J, 3) world mm at ``schedule.output_frames`` (or at ``frames``, a subset of them: only the
        groups that output those frames are computed)."""
        wanted = np.asarray(schedule.output_frames if frames is None else frames, dtype=np.int64)
        if schedule.kind == "full":
            return self._full_reference(seq, source, wanted)
        groups = schedule_groups(schedule, self.grouping)
        # a frame output by several groups takes the last of them; in the sliding grouping the first M-1 captures
        # (before every view has captured once) come from the first block group instead
        owner = {int(f): ("main", i) for i, g in enumerate(groups) for f in g.frames[g.targets]}
        fallback = [] if self.grouping == "block" else schedule_groups(schedule, "block")
        for i, g in enumerate(fallback):
            for f in g.frames[g.targets]:
                owner.setdefault(int(f), ("block", i))
        missing = [int(f) for f in wanted if int(f) not in owner]
        if missing:
            raise DwbenchError(f"{seq.name}: densewarper outputs the capture frames of complete groups only; "
                               f"frame {missing[0]} is not one ({len(missing)} such frames; use --score-at capture)")
        model = self.model_for(schedule, seq.n_joints, seq.heatmap_size(source))
        poses = {}
        for kind, pool in (("block", fallback), ("main", groups)):
            keep = sorted({i for k, i in (owner[int(f)] for f in wanted) if k == kind})
            if not keep:
                continue
            chosen = [pool[i] for i in keep]
            timed = self.stream and kind == "main"
            out = self._stream(seq, source, chosen, model) if timed else self._batch(seq, source, chosen, model)
            for f, p in zip(output_frames_of(chosen), out):
                if owner[int(f)][0] == kind:
                    poses[int(f)] = p
        return np.stack([poses[int(f)] for f in wanted])

    def _batch(self, seq, source, groups: list[Group], model) -> np.ndarray:
        out = []
        bs = int(self.options["batch"])
        with torch.no_grad():
            for i in range(0, len(groups), bs):
                chunk = groups[i:i + bs]
                inp = group_inputs(seq, source, chunk, _fusion_of(model), model.lam)
                refined = model(inp.h.to(self.device), inp.fused.to(self.device), slots=_slots(chunk))
                out.append(decode_targets(refined, chunk, inp.affines, seq.cameras, self.options["weighted"],
                                          seen_joints(inp.h)))
        self._n_groups += len(groups)
        return np.concatenate(out)

    def _full_reference(self, seq, source, frames: np.ndarray) -> np.ndarray:
        """The Full references: every view's own heatmap at every output frame through the same decoder and DLT
        (``ablation=none``), or through the same epipolar fusion first (``ablation=fusion``: the fused map of
        view v is the mean over the other views' slots of what the sparse pipeline computes, which for the
        paper formula is its one map ``λ H_v + (1-λ)/M Σ_u max_line H_u`` of exact same-frame heatmaps)."""
        ablation = self.options["ablation"]
        if ablation == "full":
            raise DwbenchError(f"{METHOD}: full input needs no warping; its references are --option ablation=none "
                               f"(own heatmaps) or ablation=fusion (epipolar fusion of exact heatmaps)")
        fusion = self.options["fusion"]
        M = seq.n_views
        out = []
        bs = int(self.options["batch"])
        for i in range(0, len(frames), bs):
            groups = [Group(np.full(M, int(f)), np.arange(M), np.array([0])) for f in frames[i:i + bs]]
            inp = group_inputs(seq, source, groups, "none" if ablation == "none" else fusion,
                               float(self.options["lam"]))
            maps = inp.h
            if ablation == "fusion":   # off-diagonal slots (the diagonal is the own heatmap)
                diag = torch.diagonal(inp.fused, dim1=1, dim2=2).permute(0, 4, 1, 2, 3)
                maps = (inp.fused.sum(2) - diag) / (M - 1)
            out.append(decode_targets(maps.unsqueeze(2).to(self.device), groups, inp.affines, seq.cameras,
                                      self.options["weighted"], seen_joints(inp.h)))
        self._n_groups += len(frames)
        return np.concatenate(out) if out else np.zeros((0, seq.n_joints, 3), np.float32)

    def _stream(self, seq, source, groups: list[Group], model) -> np.ndarray:
        """The sliding window capture by capture: one group, one forward, one pose per new capture.

        Heatmaps are read and fused per capture here, as a live system would; per-capture latency (heatmap
        read + fusion + warps + triangulation) is recorded for :meth:`describe`.
        """
        out = []
        with torch.no_grad():
            for g in groups:
                t0 = time.perf_counter()
                inp = group_inputs(seq, source, [g], _fusion_of(model), model.lam)
                refined = model(inp.h.to(self.device), inp.fused.to(self.device), slots=g.targets)
                out.append(decode_targets(refined, [g], inp.affines, seq.cameras, self.options["weighted"],
                                          seen_joints(inp.h)))
                self._latency_ms.append((time.perf_counter() - t0) * 1000.0)
        self._n_groups += len(groups)
        return np.concatenate(out)

    def describe(self) -> dict[str, Any]:
        d = super().describe()
        d["options"].pop("checkpoint", None) if not d["options"].get("checkpoint") else None
        if self._model is not None:
            d["params"] = count_params(self._model) if self.options["ablation"] == "full" else 0
            d["flops_per_group"] = flops_per_group(self._model) if self.options["ablation"] == "full" else 0
            d["arch"] = self._model.config()
            d["size_mb"] = d["params"] * 4 / 2 ** 20
            # which code warped (same warp to float rounding): the compiled kernel on the CPU where it built
            d["warp_kernel"] = (kernel.status() if model_device(self._model).type == "cpu"
                                else f"torch ({model_device(self._model).type})")
        if self._latency_ms:
            lat = np.asarray(self._latency_ms)
            d["latency_ms"] = float(np.median(lat))
            d["latency_p95_ms"] = float(np.percentile(lat, 95))
            d["poses_per_second"] = float(1000.0 / lat.mean())
            d["realtime_factor_4x50fps"] = d["poses_per_second"] / 200.0
        return d

    @classmethod
    def train_task(cls, store, **options) -> "DenseWarperTask":
        return DenseWarperTask(store, **options)


class DenseWarperTask:
    """:class:`dwbench.train.TrainTask` of ``densewarper`` (see the module doc).

    Args:
        store: path of a store with heatmaps (``--heatmaps params`` or ``dense``) and a ``train`` split.
        source: the 2D source whose heatmaps are used.
        input: must be ``sparse``; ``interval`` K or ``window`` X (non-uniform, with ``seed``).
        arch: ``cpu`` (default), ``official``, or explicit ``channels``/``blocks``/``offset_stride``.
        fusion, lam: which fused maps the Warpers learn from (paper formula by default).
        warp_input: ``fused`` (default: the warps move the fused map, so training starts from the fusion-only
            result) or ``own`` (the official code: the warps move the view's own captured heatmap).
        group_stride: use every n-th training group (official 20); val_stride: validate on about 1/n of each test
            clip's frames (every n-th group at interval 1; :func:`dwbench.schedule.strided_groups`).
        loss: ``robust`` (default: the official Barron loss) or ``l1`` (:mod:`.decode`).
        loss_target: ``target-frame`` (default) or ``own-frame`` (official code's supervision).
        max_val_sequences: validate on at most this many test sequences.
        cache_mb: keep up to this many MB of training items' heatmaps and fused maps in memory across epochs
            (0: recompute every time; results are the same either way, so it is not part of the config).
    """

    method = METHOD
    #: the model, the batches and the loss can live on any of these (the fusion is computed on the CPU)
    devices: tuple[str, ...] = ("cpu", "cuda", "mps")

    def __init__(self, store, *, source: str = "gt", input: str = "sparse", interval=1, window=None, seed=0,
                 arch: str = "cpu", channels=None, blocks=None, offset_stride=None, fusion: str = "paper",
                 lam=0.5, warp_input: str = "fused", group_stride=20, val_stride=64,
                 loss: str = "robust", loss_target: str = "target-frame",
                 max_val_sequences=4, cache_mb=4096, **unknown):
        from ...run_spec import RunSpec

        # the declared options are the one check and coercion (types, choices, ranges, defaults); a task built from
        # Python gets it too
        o = check_options(f"{METHOD} training", DenseWarper.train_option_spec(), {
            "source": source, "input": input, "interval": interval, "window": window, "seed": seed, "arch": arch,
            "channels": channels, "blocks": blocks, "offset_stride": offset_stride, "fusion": fusion, "lam": lam,
            "warp_input": warp_input, "group_stride": group_stride, "val_stride": val_stride, "loss": loss,
            "loss_target": loss_target, "max_val_sequences": max_val_sequences, "cache_mb": cache_mb, **unknown})
        if o["input"] != "sparse":
            raise DwbenchError(f"{METHOD} is trained on sparse interleaved input (--input sparse), not {input!r}")
        self.store_path = str(store)
        self.store = open_store(store)
        self.source = source = o["source"]
        self.interval, self.window, self.seed = o["interval"], o["window"], o["seed"]
        base = dict(CPU_ARCH if o["arch"] == "cpu" else OFFICIAL_ARCH)
        base.update({k: o[k] for k in ("channels", "blocks", "offset_stride") if o[k] is not None})
        self.loss_target, self.group_stride, self.val_stride = o["loss_target"], o["group_stride"], o["val_stride"]
        names = self.store.sequence_names(split="train")
        if not names:
            raise DwbenchError("the store has no train split to train on", self.store_path)
        first = self.store.sequence(names[0])
        if not first.has_heatmaps(source):
            raise DwbenchError(f"source {source!r} has no heatmaps: prepare with --heatmaps params or dense",
                               self.store_path)
        self.size = first.heatmap_size(source)
        self.loss_name, self._loss = o["loss"], loss_fn(o["loss"], self.size)
        self.arch = {"n_views": self.store.n_views, "n_joints": len(self.store.joint_names),
                     "heatmap_size": self.size, "lam": o["lam"], "fusion": o["fusion"],
                     "warp_input": o["warp_input"], **base}
        self.spec = RunSpec(input="sparse", interval=self.interval, window=self.window, seed=self.seed)
        self.items: list[tuple[str, Group]] = [
            (name, g) for name in names
            for g in schedule_groups(self._schedule_for(self.store.sequence(name)), "block")[::self.group_stride]]
        self.val_names = self.store.sequence_names(split="test")[:o["max_val_sequences"]] or names[:1]
        self.max_val_sequences = o["max_val_sequences"]
        self.key = schedule_key(self._schedule_for(first))
        self._seqs: dict = {}
        self.cache_mb = o["cache_mb"]
        self._cache: dict = {}
        self._cache_bytes = 0

    def _schedule_for(self, seq):
        """The training schedule of one sequence (the run spec of this interval or window)."""
        return self.spec.schedule(seq.n_frames, self.store.n_views, seq.fps)

    def sequence(self, name: str):
        """The store's sequence reader, kept so its small arrays (keypoints, heatmap parameters) are read once."""
        if name not in self._seqs:
            self._seqs[name] = self.store.sequence(name)
        return self._seqs[name]

    def config(self) -> dict:
        return {**self.key, "arch": self.arch, "source": self.source, "group_stride": self.group_stride,
                "loss": self.loss_name, "loss_target": self.loss_target,
                "validation": {"rule": VALIDATION_RULE, "stride": self.val_stride,
                               "max_sequences": self.max_val_sequences}}

    def build_model(self) -> DenseWarperModel:
        return DenseWarperModel(**self.arch)

    def n_items(self) -> int:
        return len(self.items)

    def _cached(self, key, compute):
        """``compute()``, kept in memory while the cache holds less than ``cache_mb``."""
        if key in self._cache:
            return self._cache[key]
        value = compute()
        tensors = [v for v in (value if isinstance(value, tuple) else vars(value).values())
                   if isinstance(v, torch.Tensor)]
        nbytes = sum(t.untyped_storage().nbytes() for t in tensors)
        if self._cache_bytes + nbytes <= self.cache_mb * 2 ** 20:
            self._cache[key] = value
            self._cache_bytes += nbytes
        return value

    def _item(self, i: int) -> tuple[torch.Tensor, ...]:
        """Training item ``i``'s captured heatmaps (M, J, H, W), fused maps (M, M, J, H, W) (a broadcast view for
        the paper formula, whose map does not depend on the frame), target keypoints and weights; kept in memory
        up to ``cache_mb`` so that later epochs skip the heatmap reads and the epipolar fusion (the same tensors
        either way: a cached item is what would be recomputed)."""
        def compute():
            name, g = self.items[i]
            seq = self.sequence(name)
            inp = group_inputs(seq, self.source, [g], self.arch["fusion"], self.arch["lam"])
            kp, w = target_keypoints(seq, [g], inp.affines, self.size, self.loss_target)
            fused = inp.fused[0]
            if self.arch["fusion"] == "paper":  # keep one map per view, not its M broadcast copies
                fused = fused[:, :1].clone().expand_as(fused)
            return inp.h[0], fused, torch.from_numpy(kp[0]), torch.from_numpy(w[0])

        return self._cached(("train", i), compute)

    def batch(self, indices: np.ndarray):
        items = [self._item(int(i)) for i in indices]
        return tuple(torch.stack(parts) for parts in zip(*items))

    def loss(self, model: DenseWarperModel, batch) -> torch.Tensor:
        from ...data.heatmaps import soft_argmax_windowed
        h, fused, kp, w = batch
        refined = model(h, fused)
        M = h.shape[1]
        # a rank whose capture did not see a joint (an empty map) is left out of that joint's DLT at inference
        # (decode_targets), so its warped maps of that joint are not supervised either
        w = w * seen_joints(h)[:, :, None, :].to(w.dtype)
        off = ~torch.eye(M, dtype=torch.bool, device=h.device)           # only warped (view, frame) entries
        coords, _ = soft_argmax_windowed(refined[:, off])
        return self._loss(coords, kp[:, off], w[:, off])

    def val_groups(self, name: str) -> list[Group]:
        """The block groups of test sequence ``name`` that validation scores: those a run with ``--eval-stride
        val_stride`` scores (:func:`dwbench.schedule.strided_groups`)."""
        schedule = self._schedule_for(self.sequence(name))
        scored = set(schedule.output_frames[scored_mask(schedule, self.val_stride)].tolist())
        return [g for g in schedule_groups(schedule, "block") if scored.issuperset(g.frames[g.targets].tolist())]

    def validate(self, model: DenseWarperModel) -> dict:
        from ...metrics import mpjpe_root_relative

        errors = []
        for name in self.val_names:
            seq = self.sequence(name)
            groups = self.val_groups(name)
            for i in range(0, len(groups), 8):
                chunk = groups[i:i + 8]
                inp = self._cached(("val", name, i), lambda seq=seq, chunk=chunk: group_inputs(
                    seq, self.source, chunk, self.arch["fusion"], self.arch["lam"]))
                dev = model_device(model)
                pred = decode_targets(model(inp.h.to(dev), inp.fused.to(dev)), chunk, inp.affines, seq.cameras)
                gt = seq.gt3d[output_frames_of(chunk)]
                errors.append(mpjpe_root_relative(pred, gt, root=self.store.root_joint))
        return {"val_mpjpe_mm": float(np.concatenate(errors).mean())} if errors else {}
