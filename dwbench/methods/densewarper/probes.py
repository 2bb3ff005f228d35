"""Known, learnable signals injected into DenseWarper's training: does the reproduction learn what there is to learn?

A trained Warper that gains nothing says either that the data holds nothing it can learn or that the
implementation cannot learn; these probes tell the two apart by planting a signal whose answer is known:

* **mode shift** (:func:`mode_shift_targets`): the targets of every temporal mode (view ``v`` warped to frame
  slot ``n``) are displaced by a vector unique to that mode. Each mode must learn its own displacement on
  groups it never saw; a wrong direction for one mode is a mode/slot wiring defect, a ratio well under 1
  everywhere a gradient defect.
* **overfit**: a handful of training groups, which any working model of enough capacity fits.
* **heatmap bias** (:class:`BiasedSequence`): every heatmap of a source read through a fixed sub-pixel shift per
  (view, joint), a stand-in for a backbone's systematic error; the trained Warper must take back what the shift
  cost the fusion-only pipeline.

:class:`ProbeTask` is the training task with the signal planted (the one training loop, :func:`dwbench.train.train`,
trains it); :func:`evaluate` scores a model on held-out groups. ``benchmarks/learnability.py`` runs the full
probes, ``tests/test_learnability.py`` fast ones. Heatmap px throughout unless a name says otherwise.
"""

from __future__ import annotations

import numpy as np
import torch

import time
from pathlib import Path
from typing import Any

from ...data.heatmaps import render_heatmaps, soft_argmax_windowed, to_float16
from ...errors import DwbenchError
from ...train import train
from ...train_config import TrainConfig
from .groups import Group, decode_targets, group_inputs, output_frames_of, schedule_groups, target_keypoints
from .method import DenseWarperTask

SB = "synthetic:sb-like"
#: the wider model of the overfitting probe: does capacity bind?
WIDE: dict[str, Any] = {"channels": 32, "blocks": 4, "offset_stride": 2}


def mode_shift_targets(n_views: int, magnitude_px: float) -> np.ndarray:
    """A displacement per temporal mode, its direction unique to the mode: (M, M, 2) heatmap px (x, y), zero on
    the diagonal. Mode ``(v, n)`` (row-major over the M(M-1) off-diagonal pairs, index ``m``) points at angle
    ``2 pi m / (M (M-1))``, so no two modes share a direction and a mode fed another's Warper is told apart."""
    M = int(n_views)
    out = np.zeros((M, M, 2))
    pairs = [(v, n) for v in range(M) for n in range(M) if v != n]
    for m, (v, n) in enumerate(pairs):
        a = 2 * np.pi * m / len(pairs)
        out[v, n] = magnitude_px * np.array([np.cos(a), np.sin(a)])
    return out


def view_joint_bias(n_views: int, n_joints: int, magnitude_px: float, seed: int = 0) -> np.ndarray:
    """A fixed shift per (view, joint) of the given length and a random direction: (V, J, 2) heatmap px."""
    ang = np.random.default_rng(np.random.SeedSequence([int(seed), 7])).uniform(0, 2 * np.pi, (n_views, n_joints))
    return magnitude_px * np.stack([np.cos(ang), np.sin(ang)], -1)


class BiasedSequence:
    """A store sequence whose heatmaps of ``source`` are read through a fixed shift per (view, joint).

    The shift moves every mode centre of the stored heatmap parameters (``params`` mode), so the heatmaps are
    rendered where a biased detector would have put them, bit for bit as the store renders them; everything
    else (cameras, crops, ground truth, other sources) is the wrapped sequence's.

    Args:
        seq: a :class:`dwbench.data.store.Sequence`; source: the source to bias; shift: (V, J, 2) heatmap px.
    """

    def __init__(self, seq, source: str, shift: np.ndarray):
        if seq.heatmap_mode(source) != "params":
            raise DwbenchError(f"{seq.name}: the heatmap bias probe needs source {source!r} in params mode")
        self._seq, self._source = seq, source
        self._shift = np.asarray(shift, dtype=np.float32)

    def __getattr__(self, name):
        return getattr(self._seq, name)

    def heatmaps_at(self, source: str, views, frames) -> np.ndarray:
        if source != self._source:
            return self._seq.heatmaps_at(source, views, frames)
        views = np.asarray(views, dtype=np.int64).reshape(-1)
        frames = np.asarray(frames, dtype=np.int64).reshape(-1)
        params = self._seq._read_small(source, "heatmap_params")[views, frames].copy()     # (N, J, 2, 4)
        params[..., :2] += self._shift[views][:, :, None, :]
        params[~(self._seq._read_small(source, "confidence")[views, frames] > 0), :, 3] = 0.0   # as the store: empty
        return to_float16(render_heatmaps(params, self._seq.heatmap_size(source),
                                          self._seq.heatmap_truncate(source))).astype(np.float32)


class ProbeTask(DenseWarperTask):
    """:class:`~.method.DenseWarperTask` with a known signal planted.

    Args:
        store: the store path; target_shift: (M, M, 2) heatmap px added to the target of rank ``v`` at frame
            slot ``n`` (:func:`mode_shift_targets`); heatmap_shift: (V, J, 2) heatmap px through which the
            source's heatmaps are read (:class:`BiasedSequence`); n_items: train on the first n groups only
            (the overfitting probe); every other keyword is the task's.

    ``validate`` returns nothing: the probes score their models with :func:`evaluate` on groups they choose.
    """

    def __init__(self, store, *, target_shift: np.ndarray | None = None, heatmap_shift: np.ndarray | None = None,
                 n_items: int | None = None, **options):
        self.target_shift = None if target_shift is None else torch.as_tensor(target_shift, dtype=torch.float32)
        self.heatmap_shift = None if heatmap_shift is None else np.asarray(heatmap_shift, dtype=np.float32)
        super().__init__(store, **options)
        if n_items is not None:
            self.items = self.items[:int(n_items)]

    def sequence(self, name: str):
        seq = super().sequence(name)
        if self.heatmap_shift is not None and not isinstance(seq, BiasedSequence):
            seq = self._seqs[name] = BiasedSequence(seq, self.source, self.heatmap_shift)
        return seq

    def _item(self, i: int):
        h, fused, kp, w = super()._item(i)
        if self.target_shift is not None:
            kp = kp + self.target_shift[:, :, None, :]
        return h, fused, kp, w

    def config(self) -> dict:
        probe = {"target_shift": None if self.target_shift is None else self.target_shift.tolist(),
                 "heatmap_shift": None if self.heatmap_shift is None else self.heatmap_shift.tolist(),
                 "n_items": len(self.items)}
        return {**super().config(), "probe": probe}

    def validate(self, model) -> dict:
        return {}


def held_out_groups(task: DenseWarperTask, split: str, n: int, offset: int | None = None,
                    seed: int = 0) -> list[tuple[str, Group]]:
    """``n`` block groups of ``split`` the task does not train on: every ``group_stride``-th from ``offset``
    (default half the stride, between the training groups) of each sequence, ``n`` of them drawn at random."""
    off = task.group_stride // 2 if offset is None else int(offset)
    if split == "train" and off % task.group_stride == 0:
        raise DwbenchError("held-out training-split groups need an offset that is not a multiple of group_stride")
    items = [(name, g) for name in task.store.sequence_names(split=split)
             for g in schedule_groups(task._schedule_for(task.sequence(name)), "block")[off::task.group_stride]]
    if not items:
        raise DwbenchError(f"no {split} groups to hold out", task.store_path)
    pick = np.random.default_rng(seed).choice(len(items), min(int(n), len(items)), replace=False)
    return [items[i] for i in sorted(pick)]


def evaluate(task: DenseWarperTask, model, items: list[tuple[str, Group]], *, ablation: str | None = None,
             batch: int = 8) -> dict:
    """Score ``model`` (in eval mode, no gradient) on held-out ``items``, as the probes read it.

    Args:
        task: the task whose heatmaps and fusion the items are read through (a :class:`ProbeTask`'s planted
            heatmap bias included); model: a :class:`~.model.DenseWarperModel`;
        ablation: evaluate as ``none`` / ``fusion`` / ``full`` (default: the model's own).

    Returns:
        ``coords`` (N, M, M, J, 2) the decoded (rank, frame slot) maps, ``own_frame`` and ``target_frame``
        (N, M, M, J, 2) the GT joints of the rank's own frame and of the slot's frame, ``weights`` (N, M, M, J)
        (1 where the joint is inside the heatmap), all heatmap px; ``err_2d_px`` the mean distance of the warped
        (off-diagonal) entries to the target frame's joints; ``mpjpe_mm`` the root-relative MPJPE of the
        triangulated output frames (world mm).
    """
    from ...metrics import mpjpe_root_relative

    saved = model.ablation
    if ablation is not None:
        model.ablation = ablation
    model.eval()
    coord_rows: list[np.ndarray] = []
    own_rows: list[np.ndarray] = []
    tgt_rows: list[np.ndarray] = []
    wt_rows: list[np.ndarray] = []
    errs: list[np.ndarray] = []
    try:
        with torch.no_grad():
            for i in range(0, len(items), batch):
                chunk = items[i:i + batch]
                for name in dict.fromkeys(n for n, _ in chunk):
                    seq = task.sequence(name)
                    groups = [g for n, g in chunk if n == name]
                    inp = group_inputs(seq, task.source, groups, task.arch["fusion"], task.arch["lam"])
                    refined = model(inp.h, inp.fused)
                    c, _ = soft_argmax_windowed(refined)
                    coord_rows.append(c.numpy())
                    for target, out in (("own-frame", own_rows), ("target-frame", tgt_rows)):
                        kp, w = target_keypoints(seq, groups, inp.affines, task.size, target)
                        out.append(kp)
                    wt_rows.append(w)
                    pred = decode_targets(refined, groups, inp.affines, seq.cameras)
                    errs.append(mpjpe_root_relative(pred, seq.gt3d[output_frames_of(groups)],
                                                    root=task.store.root_joint))
    finally:
        model.ablation = saved
    coords, own, tgt, wts = (np.concatenate(a) for a in (coord_rows, own_rows, tgt_rows, wt_rows))
    M = coords.shape[1]
    off = ~np.eye(M, dtype=bool)
    d = np.linalg.norm(coords - tgt, axis=-1)[:, off]
    w = wts[:, off]
    return {"coords": coords, "own_frame": own, "target_frame": tgt, "weights": wts,
            "err_2d_px": float((d * w).sum() / max(w.sum(), 1.0)), "mpjpe_mm": float(np.concatenate(errs).mean())}


def learned_mode_shifts(trained: dict, untrained: dict, planted: np.ndarray) -> dict:
    """How well each temporal mode learned its planted displacement, from :func:`evaluate` of the trained and the
    untrained model on the same groups.

    The learned shift of mode ``(v, n)`` is the mean over groups and joints inside the heatmap of the trained
    decode minus the untrained one. Returns per mode (``"v->n"``) the ratio of its projection on the planted
    vector to the planted length (1 = all of it), the residual ``|learned - planted|`` px, and the cosine;
    and the worst ratio, residual and cosine over the modes.
    """
    delta = trained["coords"] - untrained["coords"]                          # (N, M, M, J, 2)
    w = trained["weights"][..., None]
    M = delta.shape[1]
    modes: dict[str, dict[str, Any]] = {}
    for v in range(M):
        for n in range(M):
            if v == n:
                continue
            mean = (delta[:, v, n] * w[:, v, n]).sum((0, 1)) / max(float(w[:, v, n].sum()), 1.0)
            p = planted[v, n]
            norm = float(np.linalg.norm(p))
            modes[f"{v}->{n}"] = {"ratio": float(mean @ p) / norm ** 2, "residual_px": float(np.linalg.norm(mean - p)),
                                  "cosine": float(mean @ p) / max(norm * float(np.linalg.norm(mean)), 1e-12),
                                  "learned_px": [float(x) for x in mean], "planted_px": [float(x) for x in p]}
    return {"modes": modes, "worst_ratio": min(m["ratio"] for m in modes.values()),
            "best_ratio": max(m["ratio"] for m in modes.values()),
            "worst_residual_px": max(m["residual_px"] for m in modes.values()),
            "worst_cosine": min(m["cosine"] for m in modes.values())}


# -- the three probes ---------------------------------------------------------------------------

def fit(task: ProbeTask, out: Path, steps: int, lr: float, batch_size: int = 4, seed: int = 0):
    """Train ``task`` for ``steps`` steps with the one training loop; returns (model, training log rows)."""
    cfg = TrainConfig(epochs=10 ** 6, batch_size=batch_size, lr=lr, max_steps=steps, checkpoint_every=10 ** 6,
                      seed=seed)
    record = train(task, out, cfg, quiet=True)  # type: ignore[arg-type]  # loss takes its own model type
    model = task.build_model()
    model.load_state_dict(record["state_dict"])
    return model.eval(), record["log"]


def probe_mode_shift(store: Path, work: Path, steps: int, shift_px: float = 2.5, n_eval: int = 48,
                     lr: float = 1e-3, **arch) -> dict:
    """The mode-shift probe on ``store`` (a ``gt`` source with heatmaps, a train split): own-frame targets
    displaced per temporal mode (:func:`mode_shift_targets`), ``steps`` steps, then
    :func:`learned_mode_shifts` on ``n_eval`` held-out groups of the training split; trainings in ``work``."""
    planted = mode_shift_targets(4, shift_px)
    task = ProbeTask(store, source="gt", interval=1, loss_target="own-frame", target_shift=planted, cache_mb=2048,
                     **arch)
    held = held_out_groups(task, "train", n_eval)
    untrained = evaluate(task, task.build_model(), held)
    t0 = time.perf_counter()
    model, _ = fit(task, work / "mode_shift", steps, lr)
    seconds = time.perf_counter() - t0
    res = learned_mode_shifts(evaluate(task, model, held), untrained, planted)
    return {"steps": steps, "lr": lr, "shift_px": shift_px, "train_groups": task.n_items(), "eval_groups": len(held),
            "train_seconds": round(seconds, 1), **res}


def probe_overfit(store: Path, work: Path, steps: int, n_groups: int = 8, lr: float = 1e-3,
                  models: tuple[str, ...] = ("cpu", "wide")) -> dict:
    """The overfitting probe: ``n_groups`` training groups of ``synthetic:sb-like`` at interval 6 (target-frame
    loss), every step on all of them, for the CPU model and a wider one (32 channels, 4 blocks, offset stride 2);
    the training loss's first, last and lowest values."""
    out: dict[str, Any] = {"steps": steps, "lr": lr, "groups": n_groups, "models": {}}
    for name in models:
        arch: dict[str, Any] = WIDE if name == "wide" else {}
        task = ProbeTask(store, source=SB, interval=6, n_items=n_groups, cache_mb=2048, **arch)
        t0 = time.perf_counter()
        # batch = the whole set, so every step sees every group: the loss is the training-set loss
        _, log = fit(task, work / f"overfit_{name}", steps, lr, batch_size=n_groups)
        losses = [r["loss"] for r in log if "loss" in r]
        out["models"][name] = {"arch": {k: task.arch[k] for k in ("channels", "blocks", "offset_stride")},
                               "loss_first": losses[0], "loss_last": losses[-1],
                               "loss_min": min(losses), "last_over_first": losses[-1] / losses[0],
                               "train_seconds": round(time.perf_counter() - t0, 1)}
    return out


def probe_bias(store: Path, work: Path, steps: int, bias_px: float = 0.5, n_eval: int = 48, lr: float = 1e-3) -> dict:
    """The heatmap-bias probe: ``synthetic:sb-like`` heatmaps read through a fixed ``bias_px`` shift per (view,
    joint) (:func:`view_joint_bias`); MPJPE and 2D error of none / fusion with and without the bias and of the
    Warper trained ``steps`` steps on the biased heatmaps, on ``n_eval`` held-out groups of the training split;
    ``recovered_fraction`` is the trained gain over what the bias cost the fusion-only pipeline."""
    shift = view_joint_bias(4, 17, bias_px)
    clean = ProbeTask(store, source=SB, interval=1, cache_mb=0)
    biased = ProbeTask(store, source=SB, interval=1, heatmap_shift=shift, cache_mb=2048)
    held = held_out_groups(biased, "train", n_eval)
    start = biased.build_model()
    rows = {}
    for label, task in (("clean", clean), ("biased", biased)):
        for ablation in ("none", "fusion"):
            r = evaluate(task, start, held, ablation=ablation)
            rows[f"{label}_{ablation}"] = {"mpjpe_mm": r["mpjpe_mm"], "err_2d_px": r["err_2d_px"]}
    t0 = time.perf_counter()
    model, _ = fit(biased, work / "bias", steps, lr)
    seconds = time.perf_counter() - t0
    r = evaluate(biased, model, held)
    rows["biased_trained"] = {"mpjpe_mm": r["mpjpe_mm"], "err_2d_px": r["err_2d_px"]}
    cost = rows["biased_fusion"]["mpjpe_mm"] - rows["clean_fusion"]["mpjpe_mm"]
    won = rows["biased_fusion"]["mpjpe_mm"] - rows["biased_trained"]["mpjpe_mm"]
    return {"steps": steps, "lr": lr, "bias_px": bias_px, "train_groups": biased.n_items(), "eval_groups": len(held),
            "train_seconds": round(seconds, 1), "rows": rows, "bias_cost_mm": cost, "trained_gain_mm": won,
            "recovered_fraction": won / cost if cost > 0 else None}
