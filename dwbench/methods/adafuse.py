"""``adafuse``: AdaFuse (Zhang et al., IJCV 2021) re-implemented from its official code (adafuse-reference.md §1).

Per output frame: each view's heatmaps are max-normalised, warped into every other view along epipolar lines
(:func:`dwbench.methods.densewarper.fusion.epipolar_max`, the same warp DenseWarper uses), fused with per-view,
per-joint weights from :class:`~dwbench.methods.adafuse_net.ViewWeightNet`, decoded with the windowed soft-argmax
and triangulated by DLT with a binary view mask (``maxv > 0.01``; the learned weights act only through the fusion,
as in the code; ``weighted=true`` uses them as DLT weights instead).

Input regimes:

``full``
    every view at the output frame (AdaFuse Full).
``sparse``
    interleaved capture: each view's latest heatmap (its last capture at or before the output frame; its first
    one before it has captured anything) is *replicated* to the output frame and fused as if the views were
    synchronous. The crops and 2D are those of the capture frames; the warp treats them as simultaneous.
``sync``
    AdaFuse at the synchronised keyframes, then interpolation (option ``interp``): ``linear``, ``slerp``
    (AdaFuse+SLERP, :mod:`dwbench.methods.interpolate`) or ``mcc`` (AdaFuse+MCC, needs ``mcc_checkpoint`` from
    ``dwbench train --method interp-mcc``).

Training (:func:`train_task`): only the weight net is trained (the heatmaps come from the store's source and are
fixed). Loss ``smooth2d`` (default: the official code's only training loss, Barron's robust loss on the fused
soft-argmax 2D vs the projected ground truth, heatmap px) or ``mse`` (the DenseWarper paper's settings table: MSE
between the fused heatmaps and Gaussian targets at the projected ground truth; measured here, its validation MPJPE
rises after ~100 steps while the MSE keeps falling, README "AdaFuse training"). A checkpoint records the regime
it was trained for (``full`` also serves ``sync``; ``sparse`` its interval, or its non-uniform window with
training option ``window``) and the architecture; another one is refused.
"""

from __future__ import annotations

from pathlib import Path
from typing import TYPE_CHECKING, Any, ClassVar

import numpy as np
import torch

from ..data.heatmaps import default_sigma, gt_modes, heatmap_params, render_heatmaps, soft_argmax_windowed
from ..data.store import open_store
from ..errors import DwbenchError
from ..geometry.camera import apply_affine, invert_affine, project, undistort_points
from ..geometry.epipolar import fundamental_from_cameras
from ..geometry.triangulation import triangulate_cameras
from ..metrics import mpjpe_root_relative
from ..run_spec import RunSpec
from ..train import check_compatible, load_model_file
from . import register
from .adafuse_net import (MAXV_THRESHOLD, ViewWeightNet, consistency_features, count_parameters, fuse_heatmaps,
                          normalise_heatmaps, parse_widths, weightnet_macs)
from ..options import Option
from .base import Method
from .densewarper.decode import joint_2d_smooth_loss
from .densewarper.fusion import epipolar_max, heatmap_cameras
from .interpolate import _joint_parents, interpolate_keyframes
from .mcc_net import keyframe_windows, mcc_interpolate, query_positions
from .observations import views_at_frames
from .triangulate import fill_invalid

if TYPE_CHECKING:
    from ..schedule import Schedule

METHOD = "adafuse"
LOSSES = ("smooth2d", "mse")
INTERPS = ("linear", "slerp", "mcc")
#: Soft-argmax temperature of the official code (on heatmaps as they are, fused ones included).
SOFTMAX_TEMPERATURE = 0.05


# -- which heatmap each view contributes --------------------------------------------------------

def latest_capture_frames(schedule, frames: np.ndarray) -> np.ndarray:
    """(N, V) int: the frame of each view's latest capture at or before each query frame (its first capture
    before it has any), the heatmap AdaFuse replicates to that frame. ``frames`` (N,) int."""
    caps = schedule.captures
    # views_at_frames' hold fill defines "latest capture" for every method; carry the frame numbers through it.
    token = np.repeat(caps["frame"].astype(np.float64)[:, None, None], 2, axis=2)
    held, seen = views_at_frames(schedule, token, np.ones((len(caps), 1)), frames, "hold")
    out = held[:, :, 0, 0].T.astype(np.int64)
    for v in range(schedule.n_views):
        own = caps["frame"][caps["view"] == v]
        if own.size == 0:
            raise DwbenchError(f"view {v} never captures in this schedule: AdaFuse needs every view")
        out[:, v] = np.where(seen[v, :, 0] > 0, out[:, v], own.min())
    return out


# -- one batch of frames, everything that does not depend on the weights -------------------------

def soft_argmax(h: torch.Tensor) -> torch.Tensor:
    """Windowed soft-argmax (adafuse-reference.md §1.4; temperature 0.05, window radius 2.5 sigma = 7.5 px at
    96 px) of heatmaps (*, J, H, W) -> (*, J, 2) heatmap px."""
    return soft_argmax_windowed(h, temperature=SOFTMAX_TEMPERATURE)[0]


def _heatmap_to_image(affines: np.ndarray, xy: np.ndarray) -> np.ndarray:
    """Heatmap px (*, V, J, 2) -> original image px through the inverse crop affines (*, V, 2, 3)."""
    return apply_affine(invert_affine(affines), xy)


class FrameInputs:
    """The weight-independent part of AdaFuse for B frames (numpy/torch, no grad).

    Attributes:
        raw: (B, V, J, H, W) the store's heatmaps; own: the same max-normalised; maxv (B, V, J) their maxima.
        warped: (B, V, V, J, H, W) ``warped[b, v, o]`` view o's normalised map warped into view v.
        consistency: (B, V, J, V-1, 2) :func:`~dwbench.methods.adafuse_net.consistency_features`.
        affines: (B, V, 2, 3) image px -> heatmap px of each view's crop.
    """

    def __init__(self, seq, source: str, view_frames: np.ndarray, confidence: str):
        view_frames = np.asarray(view_frames, dtype=np.int64)
        B, V = view_frames.shape
        views = np.broadcast_to(np.arange(V), (B, V))
        hm = seq.heatmaps_at(source, views.reshape(-1), view_frames.reshape(-1))
        J, H, W = hm.shape[1:]
        self.size = H
        self.sigma = default_sigma(H)
        self.raw = torch.from_numpy(hm).reshape(B, V, J, H, W)
        own, maxv = normalise_heatmaps(self.raw)
        self.own, self.maxv = own, maxv
        self.affines = seq.heatmap_affine(source)[views, view_frames].astype(np.float64)   # (B, V, 2, 3)
        cams = seq.cameras
        self.cameras = cams
        self.warped = torch.stack([epipolar_max(own[b], heatmap_cameras(cams, self.affines[b], (W, H)))
                                   for b in range(B)])
        # Non-fused 2D, in pinhole pixels of the original images (Sampson distances need straight epipolar lines).
        with torch.no_grad():
            xy = soft_argmax(self.raw).double().numpy()
        img = _heatmap_to_image(self.affines, xy)
        pin = np.stack([undistort_points(cams[v], img[:, v]) for v in range(V)], axis=1)
        F = np.zeros((V, V, 3, 3))
        for v in range(V):
            for o in range(V):
                if o != v:
                    F[v, o] = fundamental_from_cameras(cams[o], cams[v])
        self.consistency = torch.from_numpy(consistency_features(F, pin, maxv.numpy(), confidence))


def fused_heatmaps(net: ViewWeightNet, x: FrameInputs) -> tuple[torch.Tensor, torch.Tensor]:
    """``(fused (B, V, J, H, W), weights (B, V, J))`` of AdaFuse for the frames of ``x``."""
    w = net(x.raw, x.consistency, x.maxv)
    return fuse_heatmaps(x.own, x.warped, w), w


def triangulate_fused(x: FrameInputs, fused: torch.Tensor, weights: torch.Tensor | None = None) -> np.ndarray:
    """DLT of the fused soft-argmax 2D: (B, J, 3) mm world. The view mask is binary (non-fused ``maxv > 0.01``)
    as in the official code, or ``weights`` (B, V, J) when given."""
    with torch.no_grad():
        xy = soft_argmax(fused).double().numpy()
    img = _heatmap_to_image(x.affines, xy)                                          # (B, V, J, 2)
    mask = (x.maxv > MAXV_THRESHOLD).double()
    w = mask if weights is None else mask * weights.detach().double()
    return triangulate_cameras(x.cameras, np.moveaxis(img, 1, 0), np.moveaxis(w.numpy(), 1, 0))


# -- the method ----------------------------------------------------------------------------------

def build_net(config: dict) -> ViewWeightNet:
    """The :class:`ViewWeightNet` of a task config (``widths``)."""
    return ViewWeightNet(parse_widths(config["widths"]))


def trained_regime(schedule) -> dict:
    """What a checkpoint must have been trained for to serve ``schedule``: synchronous (``full``) for full and
    sync schedules, the same interleaved interval (or non-uniform window) for sparse ones."""
    if schedule.kind in ("full", "sync"):
        return {"train_input": "full"}
    return {"train_input": "sparse", "interval": int(schedule.interval),
            "window": None if schedule.window is None else int(schedule.window)}


@register(METHOD)
class AdaFuse(Method):
    """AdaFuse: learned per-view, per-joint weights for epipolar heatmap fusion, then DLT."""

    label = "Adafuse"
    learned = True
    inputs = ("full", "sparse", "sync")
    predicts_subset = True
    OPTIONS = {"interp": Option("slerp", "how --input sync fills the frames between keyframes", choices=INTERPS),
               "mcc_checkpoint": Option(None, "trained interp-mcc model, for interp=mcc"),
               "weighted": Option(False, "weight the DLT by the learned view weights (default: the official "
                                         "binary mask)"),
               "batch": Option(16, "frames per forward", minimum=1)}
    # full trains the synchronous model, which also serves sync input; sparse the interleaved one
    train_inputs = ("full", "sparse", "sync")
    TRAIN_OPTIONS = {
        "width": Option("cpu", "network width: cpu, official or conv,feat,dist,mlp"),
        "loss": Option("smooth2d", "training loss: smooth2d (the official code's robust 2D loss) or mse (heatmaps)",
                       choices=LOSSES),
        "confidence": Option("own", "which view's confidence the weight net reads", choices=("own", "other")),
        "frame_stride": Option(100, "use every n-th frame of the train split", minimum=1),
        "val_frames": Option(64, "validation frames", minimum=1),
        "cache_mb": Option(1024.0, "memory for cached training inputs (MB)", minimum=0),
    }
    #: The paper's table: Adam, LR 1e-4, batch 4 (50 epochs there; the official code runs 2, the CPU default).
    train_defaults: ClassVar[dict[str, Any]] = {"epochs": 2, "batch_size": 4, "lr": 1e-4, "checkpoint_every": 50}

    def __init__(self, **options: Any) -> None:
        super().__init__(**options)
        self._net: ViewWeightNet | None = None
        self._config: dict | None = None

    def input_type(self, input: str) -> str:
        return "Interp" if input == "sync" else super().input_type(input)

    def _load(self, schedule, seq, source) -> ViewWeightNet:
        path = Path(self.options["checkpoint"])
        blob = load_model_file(path, METHOD)
        expected = {**trained_regime(schedule), "n_views": schedule.n_views,
                    "heatmap_size": seq.heatmap_size(source)}
        # checkpoints written before the window option were all trained on uniform schedules
        check_compatible({"window": None, **blob["config"]}, expected, path)
        net = build_net(blob["config"])
        try:
            net.load_state_dict(blob["state_dict"])
        except RuntimeError as e:
            raise DwbenchError(f"checkpoint does not fit its recorded architecture: {str(e).splitlines()[0]}",
                               path) from None
        self._config = blob["config"]
        return net.eval()

    def poses_at(self, seq, source: str, schedule, frames: np.ndarray) -> np.ndarray:
        """AdaFuse poses (N, J, 3) mm world at ``frames`` (N,), each view contributing its latest capture."""
        if not seq.has_heatmaps(source):
            raise DwbenchError(f"{METHOD} fuses heatmaps: source {source!r} of {seq.name} has none; prepare the "
                               f"store with --heatmaps params or dense")
        self._net = self._load(schedule, seq, source) if self._net is None else self._net
        view_frames = latest_capture_frames(schedule, frames)
        out, step = [], int(self.options["batch"])
        with torch.no_grad():
            assert self._config is not None     # _load sets it with the net
            for i in range(0, len(frames), step):
                x = FrameInputs(seq, source, view_frames[i:i + step], self._config["confidence"])
                fused, w = fused_heatmaps(self._net, x)
                out.append(triangulate_fused(x, fused, w if self.options["weighted"] else None))
        return fill_invalid(np.concatenate(out))

    def predict(self, seq, source: str, schedule, frames: np.ndarray | None = None) -> np.ndarray:
        """Poses (N, J, 3) mm world at ``frames`` (default: all ``schedule.output_frames``; a subset saves the
        warps of the frames not asked for, ``--eval-stride``)."""
        frames = schedule.output_frames if frames is None else np.asarray(frames, dtype=np.int64)
        if schedule.kind != "sync":
            return self.poses_at(seq, source, schedule, frames)
        interp, mcc, J = self.options["interp"], None, seq.n_joints
        if interp == "mcc":
            if self.options["mcc_checkpoint"] is None:
                raise DwbenchError(f"{METHOD} with interp=mcc needs mcc_checkpoint (from `dwbench train --method "
                                   f"interp-mcc`)")
            from .mcc import load_mcc
            mcc, _ = load_mcc(self.options["mcc_checkpoint"], interval=schedule.interval, n_views=schedule.n_views,
                              n_joints=J)
        key_frames = np.unique(schedule.captures["frame"])
        # Only the keyframes some query reads: its bracketing pair (linear, slerp) or the MCC window around it.
        seg, _ = query_positions(key_frames, frames)
        needed = np.unique(keyframe_windows(len(key_frames), seg, 2 if mcc is None else mcc.window))
        key_poses = np.full((len(key_frames), J, 3), np.nan)
        key_poses[needed] = self.poses_at(seq, source, schedule, key_frames[needed])
        if mcc is not None:
            return mcc_interpolate(mcc, key_poses, key_frames, frames)
        parents = _joint_parents(seq, key_poses.shape[1]) if interp == "slerp" else None
        return interpolate_keyframes(key_frames, key_poses, frames, interp, parents)

    def describe(self) -> dict[str, Any]:
        d = super().describe()
        if self._net is not None and self._config is not None:
            d["params"] = count_parameters(self._net)
            # Weight net only (the 2D heatmaps are the store's, no backbone runs here); 2 FLOPs per MAC.
            d["flops_per_group"] = 2 * weightnet_macs(self._net.widths, int(self._config["heatmap_size"]),
                                                      int(self._config["n_views"]), int(self._config["n_joints"]))
        return d

    @classmethod
    def train_task(cls, store, **options) -> "AdaFuseTrainTask":
        return train_task(store, **options)


# -- training ------------------------------------------------------------------------------------

class AdaFuseTrainTask:
    """:class:`dwbench.train.TrainTask` of ``adafuse``: the weight net on the store's ``train`` split.

    Args:
        store: path of a store whose ``source`` has heatmaps.
        source: the 2D source (its heatmaps are fused).
        input: ``full`` (synchronous, also serves ``sync``) or ``sparse`` (interleaved, replicated heatmaps).
        interval: K of the sparse regime.
        window, seed: the non-uniform sparse regime instead (captures at random frames of windows of ``window``
            frames, :class:`dwbench.run_spec.RunSpec`'s ``seed``); a model trained on it serves only that window.
        width: ``cpu`` (default), ``official`` or ``conv,heatmap_feature,dist,mlp1[,mlp2...]``.
        loss: ``smooth2d`` (soft-argmax 2D, the official code's; default) or ``mse`` (heatmaps, the paper's table).
        confidence: ``own`` (faithful: view's own maxv repeated) or ``other`` (the other view's maxv).
        frame_stride: every n-th output frame of the training sequences is an item (default 100: the epipolar
            warps of one 4-view frame cost ~0.2 s on 2 cores and are recomputed for items beyond ``cache_mb``).
        val_frames: frames of the ``test`` split (``train`` if none) for the per-epoch validation MPJPE
            (root-relative mm, ``val_mpjpe_mm``; the absolute one as ``val_abs_mpjpe_mm``).
        cache_mb: keep the weight-independent inputs of items in memory up to this size.
    """

    method = METHOD
    devices = ("cpu",)

    def __init__(self, store, *, source: str = "gt", input: str = "full", interval: int = 1, window=None, seed=0,
                 width: str = "cpu", loss: str = "smooth2d", confidence: str = "own", frame_stride: int = 100,
                 val_frames: int = 64, cache_mb: float = 1024.0, **unknown):
        if unknown:
            raise DwbenchError(f"{METHOD} training has no option {sorted(unknown)[0]!r} (accepted: source, input, "
                               f"interval, window, seed, width, loss, confidence, frame_stride, val_frames, "
                               f"cache_mb)")
        if input == "sync":
            input = "full"  # the keyframes of the sync regime are synchronous captures
        if input not in ("full", "sparse"):
            raise DwbenchError(f"{METHOD}: train with --input full, sparse or sync, not {input!r}")
        if loss not in LOSSES:
            raise DwbenchError(f"{METHOD}: --loss must be one of {', '.join(LOSSES)}, got {loss!r}")
        if confidence not in ("own", "other"):
            raise DwbenchError(f"{METHOD}: confidence must be 'own' or 'other', got {confidence!r}")
        interval, frame_stride, val_frames = int(interval), int(frame_stride), int(val_frames)
        if min(interval, frame_stride, val_frames) < 1:
            raise DwbenchError(f"{METHOD}: interval, frame_stride and val_frames must be >= 1")
        if window is not None and input != "sparse":
            raise DwbenchError(f"{METHOD}: window applies to --input sparse only, not {input!r}")
        # the non-uniform regime's spec is checked by RunSpec (window >= 2, seed >= 0)
        self.spec = RunSpec(input=input, interval=interval if input == "sparse" else 1,
                            window=None if window is None else int(window), seed=int(seed))
        self.store = open_store(store)
        self.source, self.input, self.loss_kind = source, input, loss
        names = self.store.sequence_names(split="train")
        if not names:
            raise DwbenchError(f"no sequence in the train split to train {METHOD} on", self.store.path)
        first = self.store.sequence(names[0])
        if not first.has_heatmaps(source):
            raise DwbenchError(f"{METHOD} fuses heatmaps: source {source!r} has none; prepare the store with "
                               f"--heatmaps params or dense", self.store.path)
        self._config: dict[str, Any] = {
            "method": METHOD, "source": source, "train_input": input, "interval": self.spec.interval,
            "n_views": self.store.n_views, "n_joints": len(self.store.joint_names),
            "heatmap_size": first.heatmap_size(source), "widths": parse_widths(width).to_dict(), "loss": loss,
            "confidence": confidence, "frame_stride": frame_stride, "store": str(self.store.path)}
        if window is not None:  # only then: configs of uniform trainings stay those of earlier versions (resume)
            self._config.update(window=self.spec.window, seed=self.spec.seed)
        self.items = np.concatenate([self._items(i, self.store.sequence(n), frame_stride)
                                     for i, n in enumerate(names)])
        self.names = names
        val_names = self.store.sequence_names(split="test") or names
        self.val = self._val_items(val_names, val_frames)
        self._cache: dict[int, tuple] = {}
        self._val_inputs: list[FrameInputs] | None = None
        item_mb = (self.store.n_views + 2) * self.store.n_views * self._config["n_joints"] * \
            self._config["heatmap_size"] ** 2 * 4 / 2 ** 20
        self._cache_items = int(cache_mb / max(item_mb, 1e-6))

    def _schedule(self, seq):
        return self.spec.schedule(seq.n_frames, seq.n_views, seq.fps)

    def _items(self, seq_index: int, seq, stride: int) -> np.ndarray:
        """Rows ``[sequence, output frame, view frames (V)]``."""
        sched = self._schedule(seq)
        frames = sched.output_frames[::stride]
        vf = latest_capture_frames(sched, frames)
        return np.concatenate([np.full((len(frames), 1), seq_index), frames[:, None], vf], axis=1)

    def _val_items(self, names, n_frames: int) -> list[tuple[str, np.ndarray, Schedule]]:
        per_seq = max(1, n_frames // len(names))
        out = []
        for name in names:
            seq = self.store.sequence(name)
            sched = self._schedule(seq)
            frames = sched.output_frames[np.linspace(0, len(sched.output_frames) - 1, per_seq).astype(int)]
            out.append((name, np.unique(frames), sched))
        return out

    def config(self) -> dict:
        return dict(self._config)

    def build_model(self) -> ViewWeightNet:
        return build_net(self._config)

    def n_items(self) -> int:
        return int(self.items.shape[0])

    def _targets(self, seq, frames: np.ndarray, x: FrameInputs) -> tuple[torch.Tensor, torch.Tensor]:
        """Projected ground truth of ``frames`` (B,) in each view's crop: 2D (B, V, J, 2) heatmap px and Gaussian
        heatmaps (B, V, J, H, W)."""
        gt = np.asarray(seq.gt3d, dtype=np.float64)[frames]                              # (B, J, 3)
        img = np.stack([project(cam, gt) for cam in seq.cameras], axis=1)                # (B, V, J, 2)
        hm_xy = apply_affine(x.affines, img)
        params = heatmap_params(gt_modes(img), x.affines, x.sigma)
        target = torch.from_numpy(render_heatmaps(params, x.size))
        return torch.from_numpy(hm_xy).float(), target

    def _entry(self, i: int) -> tuple:
        """``(FrameInputs, target 2D, target heatmaps)`` of item ``i``, cached while the cache has room."""
        if i in self._cache:
            return self._cache[i]
        row = self.items[i]
        seq = self.store.sequence(self.names[row[0]])
        x = FrameInputs(seq, self.source, row[None, 2:], self._config["confidence"])
        entry = (x, *self._targets(seq, row[1:2], x))
        if len(self._cache) < self._cache_items:
            self._cache[i] = entry
        return entry

    def batch(self, indices: np.ndarray) -> list[tuple]:
        return [self._entry(int(i)) for i in np.asarray(indices).reshape(-1)]

    def loss(self, model: ViewWeightNet, batch: list[tuple]) -> torch.Tensor:
        x = _stack_inputs([b[0] for b in batch])
        xy_gt = torch.cat([b[1] for b in batch])
        target = torch.cat([b[2] for b in batch])
        fused, _ = fused_heatmaps(model, x)
        if self.loss_kind == "mse":
            return torch.mean((fused - target) ** 2) * 1000.0
        xy = soft_argmax(fused)
        H = x.size
        inside = ((xy_gt >= 0) & (xy_gt <= H - 1)).all(-1).float()
        return joint_2d_smooth_loss(xy, xy_gt, inside, heatmap_size=H)

    def validate(self, model: ViewWeightNet) -> dict:
        if self._val_inputs is None:  # the warps dominate and do not depend on the weights: compute them once
            self._val_inputs = [FrameInputs(self.store.sequence(name), self.source,
                                            latest_capture_frames(sched, frames), self._config["confidence"])
                                for name, frames, sched in self.val]
        rel, absolute = [], []
        for (name, frames, _), x in zip(self.val, self._val_inputs):
            seq = self.store.sequence(name)
            fused, _ = fused_heatmaps(model, x)
            pred = fill_invalid(triangulate_fused(x, fused))
            gt = np.asarray(seq.gt3d, dtype=np.float64)[frames]
            rel.append(mpjpe_root_relative(pred, gt, root=self.store.root_joint))
            absolute.append(np.linalg.norm(pred - gt, axis=-1).mean(-1))
        # root-relative, as metrics.json's MPJPE and densewarper's validation; logs written before this was so
        # hold the absolute error under val_mpjpe_mm (CHANGELOG)
        return {"val_mpjpe_mm": float(np.nanmean(np.concatenate(rel))),
                "val_abs_mpjpe_mm": float(np.nanmean(np.concatenate(absolute)))}


def _stack_inputs(xs: list[FrameInputs]) -> FrameInputs:
    """One :class:`FrameInputs` of the frames of several (same sequence layout, same size)."""
    if len(xs) == 1:
        return xs[0]
    out = FrameInputs.__new__(FrameInputs)
    # Frames of several sequences (other cameras): enough for the loss, not for triangulation.
    out.size, out.sigma, out.cameras = xs[0].size, xs[0].sigma, None
    for k in ("raw", "own", "maxv", "warped", "consistency"):
        setattr(out, k, torch.cat([getattr(x, k) for x in xs]))
    out.affines = np.concatenate([x.affines for x in xs])
    return out


def train_task(store, **options) -> AdaFuseTrainTask:
    """The training task of ``adafuse`` on ``store`` (options of :class:`AdaFuseTrainTask`)."""
    return AdaFuseTrainTask(store, **options)
