"""``interp-mcc``: "MCC-style (reconstructed)" learned interpolation between synchronised keyframes.

The DenseWarper paper's "+MCC" rows cite a 2021 self-supervised interpolator whose code was not found
(adafuse-reference.md §2.1); this is the documented reconstruction of §2.2. Poses are triangulated at the
synchronised keyframes exactly as ``interp-linear`` does (:func:`dwbench.methods.interpolate.keyframe_poses`), and
:class:`dwbench.methods.mcc_net.MCCNet` adds a learned residual to linear interpolation for the frames between
them (zero at the keyframes, root trajectory linear).

Training (:func:`train_task`, run by :func:`dwbench.train.train`): on the store's ``train`` split, keyframe poses
are the store's 2D source triangulated at every frame (so training sees the test-time triangulation noise at every
keyframe phase); each item is a keyframe and its window, and each step draws a dropped frame between it and the
next keyframe. Loss: root-relative MPJPE (mm) on the dropped frame plus ``velocity_weight`` times the velocity
error between it and the following frame (continuity). Validation: the method's own output on the ``test`` split
(``train`` when the store has none), MPJPE in mm over the sync schedule's output frames.
"""

from __future__ import annotations

from pathlib import Path
from typing import Any, ClassVar

import numpy as np
import torch

from ..data.store import open_store
from ..errors import DwbenchError
from ..schedule import make_schedule
from ..train import check_compatible, load_model_file
from . import register
from ..options import Option
from .base import Method
from .interpolate import interpolate_keyframes, keyframe_poses
from .mcc_net import MCCNet, mcc_interpolate

METHOD = "interp-mcc"
ARCH_DEFAULTS = {"window": 4, "width": 128, "layers": 3}


def build_mcc(config: dict) -> MCCNet:
    """The :class:`MCCNet` of a task config (``n_joints``, ``root``, ``window``, ``width``, ``layers``)."""
    return MCCNet(n_joints=int(config["n_joints"]), root=int(config["root"]), window=int(config["window"]),
                  width=int(config["width"]), layers=int(config["layers"]))


def load_mcc(checkpoint: str | Path, *, interval: int, n_views: int, n_joints: int) -> tuple[MCCNet, dict]:
    """A trained :class:`MCCNet` from a ``dwbench train --method interp-mcc`` folder or ``model.pt``.

    Refuses (:class:`DwbenchError`) a checkpoint of another method, or one trained for another keyframe spacing
    (``interval``, ``n_views``) or joint count. Returns ``(model in eval mode, the checkpoint's config)``.
    """
    blob = load_model_file(checkpoint, METHOD)
    check_compatible(blob["config"], {"interval": int(interval), "n_views": int(n_views), "n_joints": int(n_joints)},
                     Path(checkpoint))
    model = build_mcc(blob["config"])
    try:
        model.load_state_dict(blob["state_dict"])
    except RuntimeError as e:
        raise DwbenchError(f"checkpoint does not fit its recorded architecture: {str(e).splitlines()[0]}",
                           checkpoint) from None
    return model.eval(), blob["config"]


def _int_option(options: dict, key: str, minimum: int = 1) -> int:
    value = options[key]
    try:
        out = int(value)
    except (TypeError, ValueError):
        out = None
    if out is None or out != float(value) or out < minimum:
        raise DwbenchError(f"{METHOD}: {key} must be a whole number >= {minimum}, got {value!r}")
    return out


@register(METHOD)
class InterpMCC(Method):
    """Triangulated synchronised keyframes, filled by a learned residual on linear interpolation."""

    label = "MCC-style (reconstructed, weighted keyframes)"
    learned = True
    inputs = ("sync",)
    OPTIONS: ClassVar[dict[str, Option]] = {}
    train_inputs = ("sync",)
    train_regime = ("source", "input", "interval")
    TRAIN_OPTIONS = {
        "keyframes": Option(4, "keyframes the net reads on each side", minimum=1),
        "width": Option(128, "hidden width", minimum=1),
        "layers": Option(3, "hidden layers", minimum=1),
        "velocity_weight": Option(0.5, "weight of the velocity term of the loss", minimum=0),
        "frame_stride": Option(5, "use every n-th frame as an item's keyframe", minimum=1),
        "max_val_sequences": Option(8, "validate on at most this many sequences", minimum=1),
    }
    #: CPU-quick: a few thousand steps of a ~0.3 M-parameter net.
    train_defaults: ClassVar[dict[str, Any]] = {"epochs": 10, "batch_size": 64, "lr": 1e-3, "checkpoint_every": 200}

    def __init__(self, **options: Any) -> None:
        super().__init__(**options)
        self._model: MCCNet | None = None
        self._key: tuple | None = None

    def model_for(self, interval: int, n_views: int, n_joints: int) -> MCCNet:
        """The checkpoint's network, checked against this schedule (loaded once)."""
        key = (interval, n_views, n_joints)
        if self._key != key:
            self._model, _ = load_mcc(self.options["checkpoint"], interval=interval, n_views=n_views,
                                      n_joints=n_joints)
            self._key = key
        assert self._model is not None      # loaded with the checkpoint of self._key
        return self._model

    def predict(self, seq, source: str, schedule, frames: np.ndarray | None = None) -> np.ndarray:
        if schedule.kind != "sync":
            raise DwbenchError(f"{self.name} needs a sync schedule, got {schedule.kind!r}")
        key_frames, key_poses = keyframe_poses(seq, source, schedule)
        model = self.model_for(schedule.interval, schedule.n_views, key_poses.shape[1])
        return self.at_frames(mcc_interpolate(model, key_poses, key_frames, schedule.output_frames), schedule, frames)

    def describe(self) -> dict[str, Any]:
        d = super().describe()
        if self._model is not None:
            d["params"] = sum(p.numel() for p in self._model.parameters())
        return d

    @classmethod
    def train_task(cls, store, **options) -> "MCCTrainTask":
        return train_task(store, **options)


class MCCTrainTask:
    """:class:`dwbench.train.TrainTask` of ``interp-mcc`` (module doc).

    Args:
        store: path of a store with a ``train`` split.
        source: the 2D source triangulated at the keyframes.
        interval: K; keyframes are ``V * K`` frames apart (the sync schedule).
        keyframes, width, layers: :class:`MCCNet` architecture (keyframes read on each side: the net's window).
        velocity_weight: weight of the velocity (continuity) term.
        frame_stride: use every n-th frame of the training sequences as an item's keyframe (every keyframe phase
            still occurs: the items' keyframes are triangulated at every frame).
        max_val_sequences: validate on at most this many sequences.
    """

    method = METHOD
    devices = ("cpu",)

    def __init__(self, store, *, source: str = "gt", interval: int = 1, keyframes: int = 4, width: int = 128,
                 layers: int = 3, velocity_weight: float = 0.5, frame_stride: int = 5, max_val_sequences: int = 8,
                 **unknown):
        if unknown:
            raise DwbenchError(f"{METHOD} training has no option {sorted(unknown)[0]!r} (accepted: source, interval, "
                               f"keyframes, width, layers, velocity_weight, frame_stride, max_val_sequences)")
        # the net's architecture calls the keyframes it reads on each side its window
        opts = {"interval": interval, "window": keyframes, "width": width, "layers": layers,
                "frame_stride": frame_stride, "max_val_sequences": max_val_sequences}
        interval, window, width, layers, frame_stride, max_val_sequences = (
            _int_option(opts, k) for k in ("interval", "window", "width", "layers", "frame_stride",
                                          "max_val_sequences"))
        self.store = open_store(store)
        self.source = source
        V = self.store.n_views
        self.spacing = V * interval
        self.velocity_weight = float(velocity_weight)
        self._config: dict[str, Any] = {
            "method": METHOD, "source": source, "interval": interval, "n_views": V,
            "n_joints": len(self.store.joint_names), "root": self.store.root_joint, "window": window, "width": width,
            "layers": layers, "velocity_weight": self.velocity_weight, "frame_stride": frame_stride,
            "store": str(self.store.path)}
        train_names = self.store.sequence_names(split="train")
        if not train_names:
            raise DwbenchError("no sequence in the train split to train interp-mcc on", self.store.path)
        val_names = self.store.sequence_names(split="test") or train_names
        self.val_names = val_names[:max_val_sequences]
        # Triangulating every frame gives the keyframe poses of every phase of the sync schedule at once.
        self.gt, self.tri, items = [], [], []
        for name in train_names:
            seq = self.store.sequence(name)
            if seq.n_frames <= self.spacing + 1:
                continue
            full = make_schedule("full", seq.n_frames, V, fps=seq.fps)
            _, tri = keyframe_poses(seq, source, full)
            self.gt.append(np.asarray(seq.gt3d, dtype=np.float64))
            self.tri.append(tri)
            starts = np.arange(0, seq.n_frames - self.spacing - 1, frame_stride)
            items.append(np.stack([np.full_like(starts, len(self.gt) - 1), starts], axis=1))
        if not items:
            raise DwbenchError(f"every train sequence is shorter than the keyframe spacing {self.spacing} frames",
                               self.store.path)
        self.items = np.concatenate(items)

    def config(self) -> dict:
        return dict(self._config)

    def build_model(self) -> MCCNet:
        return build_mcc(self._config)

    def n_items(self) -> int:
        return int(self.items.shape[0])

    def batch(self, indices: np.ndarray) -> dict[str, torch.Tensor]:
        K, W = self.spacing, self._config["window"]
        # The dropped frame of each item comes from torch's RNG, seeded per step by the training loop.
        q = torch.randint(1, K, (len(indices),)).numpy()
        offsets = np.arange(W) - (W // 2 - 1)
        keys, gt, gt_next = [], [], []
        for (s_idx, a), qi in zip(self.items[indices], q):
            T = self.gt[s_idx].shape[0]
            m = np.clip(offsets, -(a // K), (T - 1 - a) // K)
            keys.append(self.tri[s_idx][a + K * m])
            gt.append(self.gt[s_idx][a + qi])
            gt_next.append(self.gt[s_idx][a + qi + 1])
        f32 = lambda x: torch.as_tensor(np.stack(x), dtype=torch.float32)  # noqa: E731
        return {"keys": f32(keys), "s": torch.as_tensor(q / K, dtype=torch.float32),
                "s_next": torch.as_tensor((q + 1) / K, dtype=torch.float32), "gt": f32(gt), "gt_next": f32(gt_next)}

    def loss(self, model: MCCNet, batch: dict[str, torch.Tensor]) -> torch.Tensor:
        r = self._config["root"]
        pred = model(batch["keys"], batch["s"])
        pred_next = model(batch["keys"], batch["s_next"])

        def rel(x):
            return x - x[:, r:r + 1]

        consistency = torch.linalg.norm(rel(pred) - rel(batch["gt"]), dim=-1).mean()
        continuity = torch.linalg.norm((pred_next - pred) - (batch["gt_next"] - batch["gt"]), dim=-1).mean()
        return consistency + self.velocity_weight * continuity

    def validate(self, model: MCCNet) -> dict:
        errs, lerp_errs = [], []
        for name in self.val_names:
            seq = self.store.sequence(name)
            try:
                sched = make_schedule("sync", seq.n_frames, seq.n_views, interval=self._config["interval"],
                                      fps=seq.fps)
            except DwbenchError:
                continue
            key_frames, key_poses = keyframe_poses(seq, self.source, sched)
            gt = np.asarray(seq.gt3d, dtype=np.float64)[sched.output_frames]
            pred = mcc_interpolate(model, key_poses, key_frames, sched.output_frames)
            errs.append(np.linalg.norm(pred - gt, axis=-1).mean(axis=-1))
            lerp = interpolate_keyframes(key_frames, key_poses, sched.output_frames, "linear")
            lerp_errs.append(np.linalg.norm(lerp - gt, axis=-1).mean(axis=-1))
        if not errs:
            return {"val_mpjpe_mm": None}
        return {"val_mpjpe_mm": float(np.concatenate(errs).mean()),
                "val_lerp_mpjpe_mm": float(np.concatenate(lerp_errs).mean())}


def train_task(store, *, input: str = "sync", **options) -> MCCTrainTask:
    """The training task of ``interp-mcc`` on ``store`` (options of :class:`MCCTrainTask`; ``input`` must be
    ``sync``, the only regime of this method)."""
    if input != "sync":
        raise DwbenchError(f"{METHOD} interpolates synchronised keyframes: train it with --input sync, not {input!r}")
    return MCCTrainTask(store, **options)
