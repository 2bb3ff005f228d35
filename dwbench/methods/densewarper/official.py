"""The official DenseWarper checkpoint (lingli1724/DenseWarper-ICLR2026, ``h36m.pth.tar``) as a dwbench training
folder for the ``arch=official`` Warpers.

The official model (reference-implementation.md §3) keeps 16 ``PoseHighResolutionNet`` Warpers in ``warp.0`` ..
``warp.15``; the forward uses ``warp.0`` .. ``warp.11`` in the order of :meth:`.model.DenseWarperModel.mode_index`
(view ``c`` outer, slot ``o`` inner, ``c != o``), ``warp.12`` .. ``warp.15`` are never called and are not imported.
The file also holds the frozen backbone (``resnet.*``), which dwbench does not use (the heatmaps come from the store).

One official Warper, J = 20 heatmap channels (the Human3.6M "union" order, reference §6), C channels (128) and
B BasicBlocks (20), and the dwbench parameter each becomes::

    offset_feats.b.{conv1,bn1,conv2,bn2}.*         -> features.b.{conv1,bn1,conv2,bn2}.*
    offset_feats.0.downsample.{0,1}.*              -> features.0.skip.{0,1}.*
    offsets{k}.weight        (18J, C, 3, 3)        -> offset_convs.{k-1}.weight (18·17, C, 3, 3)
    deform_conv{k}.weight    (J, J, 3, 3)          -> deform_weight[k-1]        (17, 17, 3, 3)

for the branches k = 1..5 (dilations 3, 6, 12, 18, 24). The 20 channels hold the 17 Human3.6M joints at
:data:`UNION_OF_H36M17` and three joints H36M does not annotate (thorax, upper neck, head top), whose heatmaps
are zero in the official data. Where a weight dimension runs over heatmap channels it is cut to the 17 used ones:
the input channels of the first block's conv1 and downsample conv, the offset convs' outputs (channel
``18 u + 2 k + c`` is tap ``k``'s ``dy`` (c = 0) or ``dx`` (c = 1) of deformable group ``u``, i.e. of heatmap
channel ``u``: mmdetection's DCN v1 layout, which dwbench's offset convs use too), and both axes of the deformable
weight. This is exact for inputs that are zero in the three unused channels: a zero input channel adds nothing
to a convolution, a zero channel sampled anywhere stays zero (so its offsets do not matter), and the three
unused output channels are never read. The official backbone's own heatmaps in those channels need not be zero,
but dwbench's stores have no such channels.
"""

from __future__ import annotations

import json
import os
import re
from pathlib import Path
from typing import Any

import torch

from ...data.specs import joint_mapping, skeleton
from ...errors import DwbenchError
from .warper import DILATIONS

#: union channel (0..19) of each of the 17 Human3.6M joints, in the store's h36m17 order (reference §6; the
#: ``densewarper20`` layout of data_specs/skeletons.yaml)
UNION_OF_H36M17 = tuple(joint_mapping("densewarper20"))
#: heatmap channels of the official Human3.6M model (NETWORK.NUM_JOINTS); its MPI-INF-3DHP model has 17
H36M_CHANNELS = len(skeleton("densewarper20").names)
N_VIEWS = 4
#: Warpers the official forward calls (M (M - 1)); it builds M * M
N_USED = N_VIEWS * (N_VIEWS - 1)
#: the official heatmap size (96 x 96 heatmaps of 384 x 384 crops, sigma 3)
OFFICIAL_SIZE = 96
REPO = "lingli1724/DenseWarper-ICLR2026"

_BN = ("weight", "bias", "running_mean", "running_var", "num_batches_tracked")
_WARP_KEY = re.compile(r"warp\.(\d+)\.(.+)")


def _unwrap(obj, path) -> dict:
    """The model's state dict inside what the file holds: the dict itself or its ``state_dict`` entry, each key
    without DataParallel's ``module.`` prefix."""
    if isinstance(obj, dict) and isinstance(obj.get("state_dict"), dict):
        obj = obj["state_dict"]
    if not isinstance(obj, dict) or not all(isinstance(k, str) for k in obj):
        raise DwbenchError("not a model state dict (expected a mapping of parameter names to tensors, or one "
                           "under 'state_dict')", path)
    return {(k[len("module."):] if k.startswith("module.") else k): v for k, v in obj.items()}


def official_shapes(channels: int, blocks: int, joints: int = H36M_CHANNELS) -> dict[str, tuple[int, ...]]:
    """Every tensor of one official Warper (``warp.N.`` left out) and its shape, BatchNorm buffers included."""
    shapes: dict[str, tuple[int, ...]] = {}
    for b in range(blocks):
        c_in = joints if b == 0 else channels
        shapes[f"offset_feats.{b}.conv1.weight"] = (channels, c_in, 3, 3)
        shapes[f"offset_feats.{b}.conv2.weight"] = (channels, channels, 3, 3)
        bns = [f"offset_feats.{b}.bn1", f"offset_feats.{b}.bn2"]
        if b == 0:
            shapes["offset_feats.0.downsample.0.weight"] = (channels, joints, 1, 1)
            bns.append("offset_feats.0.downsample.1")
        for bn in bns:
            for p in _BN:
                shapes[f"{bn}.{p}"] = () if p == "num_batches_tracked" else (channels,)
    for k in range(1, len(DILATIONS) + 1):
        shapes[f"offsets{k}.weight"] = (18 * joints, channels, 3, 3)
        shapes[f"deform_conv{k}.weight"] = (joints, joints, 3, 3)
    return shapes


def _dwbench_name(name: str) -> str:
    """The dwbench parameter of official Warper tensor ``name`` (``deform_convK`` is slice K-1 of
    ``deform_weight``; the caller stacks them)."""
    name = name.replace("offset_feats.", "features.", 1).replace(".downsample.", ".skip.", 1)
    m = re.fullmatch(r"offsets(\d)\.weight", name)
    return f"offset_convs.{int(m.group(1)) - 1}.weight" if m else name


def _listed(names: list[str], n: int = 4) -> str:
    more = f" and {len(names) - n} more" if len(names) > n else ""
    return ", ".join(names[:n]) + more


def convert_state_dict(obj, path: str | os.PathLike | None = None) -> tuple[dict[str, torch.Tensor], dict]:
    """The dwbench :class:`.model.DenseWarperModel` state dict (17 joints, 12 Warpers) of an official checkpoint.

    Args:
        obj: what ``torch.load`` returned for the official file (a state dict, possibly under ``state_dict`` and
            with ``module.`` prefixes; keys outside ``warp.*``, e.g. the backbone's ``resnet.*``, are ignored).
        path: the file, named in errors.

    Returns:
        (state_dict, info): ``info`` has ``channels`` C and ``blocks`` B (read from the file: 128 and 20 for the
        released checkpoint), ``heatmap_channels`` (20) and ``ignored`` (number of tensors not imported).

    Raises:
        DwbenchError: one line naming the keys, for missing or unexpected Warper tensors, wrong shapes, a 17-channel
            (MPI-INF-3DHP) checkpoint, or a file that is no state dict.
    """
    sd = _unwrap(obj, path)
    warps: dict[int, dict[str, Any]] = {}
    for k, v in sd.items():
        m = _WARP_KEY.fullmatch(k)
        if m:
            warps.setdefault(int(m.group(1)), {})[m.group(2)] = v
    first = warps.get(0, {})
    probe = ("deform_conv1.weight", "offset_feats.0.conv1.weight")
    absent = [f"warp.0.{p}" for p in probe if not isinstance(first.get(p), torch.Tensor)]
    if absent:
        raise DwbenchError(f"not an official DenseWarper checkpoint: no tensor {_listed(absent)} "
                           f"(expected {REPO}'s h36m.pth.tar)", path)
    J = int(first["deform_conv1.weight"].shape[0])
    if J != H36M_CHANNELS:
        which = " (the MPI-INF-3DHP checkpoint, 3dhp.pth.tar)" if J == 17 else ""
        raise DwbenchError(f"warp.0.deform_conv1.weight has {J} heatmap channels{which}; only the Human3.6M "
                           f"checkpoint (h36m.pth.tar, {H36M_CHANNELS} channels) can be imported", path)
    C = int(first["offset_feats.0.conv1.weight"].shape[0])
    B = len({int(m.group(1)) for n in first if (m := re.match(r"offset_feats\.(\d+)\.", n))})
    if C == len(UNION_OF_H36M17):
        # dwbench's first block projects its skip only when its widths differ (the official one always does)
        raise DwbenchError(f"warp.0 has {C} channels, as many as the joints: not the official architecture", path)
    extra_warps = sorted(i for i in warps if i >= N_VIEWS * N_VIEWS)
    if extra_warps:
        raise DwbenchError(f"warp.{extra_warps[0]}: more than {N_VIEWS * N_VIEWS} Warpers, not the 4-view "
                           f"official model", path)
    want = official_shapes(C, B)
    missing, wrong, unexpected = [], [], []
    for i in range(N_USED):
        have = warps.get(i, {})
        for n in want:
            if n.endswith(".num_batches_tracked") and n not in have:
                # a counter files of PyTorch < 0.4.1 lack (BatchNorm with a momentum never reads it)
                have[n] = torch.tensor(0)
        missing += [f"warp.{i}.{n}" for n in want if n not in have]
        unexpected += [f"warp.{i}.{n}" for n in have if n not in want]
        for n, shape in want.items():
            v = have.get(n)
            if v is not None and (not isinstance(v, torch.Tensor) or tuple(v.shape) != shape):
                got = tuple(v.shape) if isinstance(v, torch.Tensor) else type(v).__name__
                wrong.append(f"warp.{i}.{n} {got} != {shape}")
    if missing or wrong or unexpected:
        what = "; ".join(f"{label}: {_listed(names)}" for label, names in
                         (("missing", missing), ("wrong shape", wrong), ("unexpected", unexpected)) if names)
        raise DwbenchError(f"does not match the official Warper (C={C}, {B} blocks, J={J}): {what}", path)

    used = torch.tensor(UNION_OF_H36M17)
    # offset channel 18 u + t (t = 2 k + c: tap k, c 0 = dy, 1 = dx) belongs to heatmap channel u
    off_rows = (used[:, None] * 18 + torch.arange(18)).reshape(-1)
    out: dict[str, torch.Tensor] = {}
    for i in range(N_USED):
        w = warps[i]
        for n in want:
            if n.startswith("deform_conv"):
                continue
            t = w[n]
            if n in ("offset_feats.0.conv1.weight", "offset_feats.0.downsample.0.weight"):
                t = t[:, used]
            elif n.startswith("offsets"):
                t = t[off_rows]
            out[f"warpers.{i}.{_dwbench_name(n)}"] = t.float() if t.is_floating_point() else t.long()
        deform = [w[f"deform_conv{k}.weight"][used][:, used] for k in range(1, len(DILATIONS) + 1)]
        out[f"warpers.{i}.deform_weight"] = torch.stack(deform).float()
    out = {k: v.detach().clone().contiguous() for k, v in out.items()}
    ignored = len(sd) - sum(1 for k in sd if (m := _WARP_KEY.fullmatch(k)) and int(m.group(1)) < N_USED)
    return out, {"channels": C, "blocks": B, "heatmap_channels": J, "ignored": ignored}


def import_official(source: str | os.PathLike, out: str | os.PathLike) -> dict:
    """Write ``out/model.pt`` and ``out/train_summary.json``, the files of a ``dwbench train --method densewarper
    --option arch=official`` folder, from the official checkpoint ``source``.

    The model: 4 views, 17 joints, the official fusion (``0.5 E + 0.5 h``), warps of the own heatmap
    (``warp_input=own``), full-resolution offsets, and the file's Warper size (C channels, B blocks);
    ``schedule_kind`` interleaved, interval 1 (the official groups); ``heatmap_size`` 96, the official size: the
    offsets and dilations are in heatmap px, so a run needs a store prepared with ``--heatmap-size 96`` (and
    ``--crop 384`` for the metadata; the default sigma is then 3 px, the official one).

    The file is read with ``torch.load(weights_only=True)``: one holding code is refused before anything in it
    runs. Its SHA-256 is in the provenance (``inputs``) and in ``config.imported.sha256``.

    Returns:
        the record saved as ``model.pt``.
    """
    from ...outputs import output_lock, refuse_own_input, write_output
    from ...provenance import file_hash, provenance
    from ...train import _atomic_save, _plain, load_data
    from ...train_config import FINAL
    from ...versions import stamped
    from .method import METHOD
    from .model import DenseWarperModel

    src, dst = Path(source), Path(out)
    if not src.is_file():
        raise DwbenchError("checkpoint not found", src)
    refuse_own_input(dst, [src])
    if dst.exists() and not dst.is_dir():
        raise DwbenchError("--out must be a folder (a training folder), not a file", dst)
    _refuse_existing(dst)  # before the slow part; checked again under the lock
    state, info = convert_state_dict(load_data(src, "not a readable checkpoint"), src)
    sha = file_hash(src)
    arch = {"n_views": N_VIEWS, "n_joints": len(UNION_OF_H36M17), "heatmap_size": OFFICIAL_SIZE, "lam": 0.5,
            "fusion": "official", "warp_input": "own", "channels": info["channels"], "blocks": info["blocks"],
            "offset_stride": 1}
    model = DenseWarperModel(**arch)
    model.load_state_dict(state)  # every parameter and buffer of the dwbench model, with its shape
    config = {"schedule_kind": "interleaved", "interval": 1, "window": None, "n_views": N_VIEWS, "arch": arch,
              # trained on its PoseResNet-152 heatmaps, supervised with each view's own frame (reference §7.1)
              "source": "official-pose-resnet-152", "group_stride": 20, "loss": "robust",
              "loss_target": "own-frame", "validation": None,
              "imported": {"from": REPO, "file": src.name, "sha256": sha, "dataset": "h36m",
                           "heatmap_channels": info["heatmap_channels"], "channel_of_joint": list(UNION_OF_H36M17),
                           "warpers": f"warp.0..warp.{N_USED - 1}", "ignored_tensors": info["ignored"]}}
    prov = provenance(config={"task": config, "imported_from": REPO}, seed=None, inputs=[src])
    record = stamped("checkpoint", {
        "method": METHOD, "config": config, "train_config": None, "state_dict": state, "log": [], "provenance": prov,
        "train_seconds_this_session": None, "train_seconds": None, "timing": [], "extended": []})
    created = not dst.exists()
    try:
        dst.mkdir(parents=True, exist_ok=True)
    except OSError as e:
        raise DwbenchError(f"cannot create the output folder: {e.strerror}", dst) from None
    try:
        with output_lock(dst):
            _refuse_existing(dst)
            _atomic_save(record, dst / FINAL)
            write_output(dst / "train_summary.json", json.dumps(
                {"method": METHOD, "config": _plain(config), "train_config": None, "steps": 0, "final": None,
                 "provenance": prov}, indent=2, default=str), what="the training summary")
    except BaseException:
        if created and dst.is_dir() and not any(dst.iterdir()):  # nothing was written: leave nothing behind
            dst.rmdir()
        raise
    return record


def _refuse_existing(dst: Path) -> None:
    """A folder that already holds a trained model is not written over."""
    from ...train_config import CHECKPOINT, FINAL

    for name in (FINAL, CHECKPOINT):
        if (dst / name).exists():
            raise DwbenchError(f"already holds a model ({name}); choose another --out", dst)
