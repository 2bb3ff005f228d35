"""`dwbench import-checkpoint`: the official DenseWarper checkpoint (lingli1724/DenseWarper-ICLR2026) becomes a
densewarper training folder whose model computes what the official 20-channel Warpers compute.

The reference below is written from reference-implementation.md §3-§4 with the official module names
(``warp.N.offset_feats.B.conv1``, ``...downsample.0``, ``offsetsK``, ``deform_convK``) and its own DCN v1 (the
bilinear rule of the official CUDA kernel, one gather per corner), independent of dwbench's deform code. The
Warpers are the official ones at a reduced width and depth (the architecture reads both from the file).
"""

from __future__ import annotations

import hashlib
import json
from pathlib import Path

import pytest
import torch
import torch.nn as nn
import torch.nn.functional as F

from dwbench.cli import main
from dwbench.methods.densewarper.method import load_densewarper
from dwbench.methods.densewarper.official import UNION_OF_H36M17
from dwbench.run_spec import RunSpec

J20, C, BLOCKS, SIZE = 20, 8, 2, 96
DILATIONS = (3, 6, 12, 18, 24)


class _Block(nn.Module):
    """The official BasicBlock: conv3x3-BN-ReLU-conv3x3-BN + (downsampled) residual, ReLU."""

    def __init__(self, c_in, c_out, downsample=None):
        super().__init__()
        self.conv1 = nn.Conv2d(c_in, c_out, 3, padding=1, bias=False)
        self.bn1 = nn.BatchNorm2d(c_out, momentum=0.1)
        self.conv2 = nn.Conv2d(c_out, c_out, 3, padding=1, bias=False)
        self.bn2 = nn.BatchNorm2d(c_out, momentum=0.1)
        self.downsample = downsample

    def forward(self, x):
        out = self.bn2(self.conv2(F.relu(self.bn1(self.conv1(x)))))
        return F.relu(out + (x if self.downsample is None else self.downsample(x)))


class _DeformConv(nn.Module):
    """DCN v1, J deformable groups (one per channel), a full J x J 3x3 weight, no bias."""

    def __init__(self, j, dilation):
        super().__init__()
        self.dilation = dilation
        self.weight = nn.Parameter(torch.empty(j, j, 3, 3))

    def forward(self, x, offset):
        B, Cx, H, W = x.shape
        off = offset.view(B, Cx, 9, 2, H, W)  # per group, per tap k = 3 i + j: (dy, dx)
        rows = torch.arange(H, dtype=x.dtype).view(H, 1)
        cols = torch.arange(W, dtype=x.dtype).view(1, W)
        flat = x.reshape(B, Cx, H * W)
        taps = []
        for k in range(9):
            i, j = divmod(k, 3)
            py = rows - self.dilation + i * self.dilation + off[:, :, k, 0]
            px = cols - self.dilation + j * self.dilation + off[:, :, k, 1]
            y0, x0 = torch.floor(py), torch.floor(px)
            ly, lx = py - y0, px - x0

            def corner(yy, xx):
                ok = (yy >= 0) & (yy <= H - 1) & (xx >= 0) & (xx <= W - 1)
                idx = (yy.clamp(0, H - 1) * W + xx.clamp(0, W - 1)).long().view(B, Cx, H * W)
                return flat.gather(2, idx).view(B, Cx, H, W) * ok

            val = ((1 - ly) * (1 - lx) * corner(y0, x0) + (1 - ly) * lx * corner(y0, x0 + 1)
                   + ly * (1 - lx) * corner(y0 + 1, x0) + ly * lx * corner(y0 + 1, x0 + 1))
            taps.append(val * ((py > -1) & (px > -1) & (py < H) & (px < W)))
        return torch.einsum("ock,bckhw->bohw", self.weight.reshape(self.weight.shape[0], Cx, 9),
                            torch.stack(taps, dim=2))


class OfficialWarper(nn.Module):
    """``PoseHighResolutionNet(njoints)`` of lib/models/warping_field.py, with its module names."""

    def __init__(self, j=J20, channels=C, blocks=BLOCKS):
        super().__init__()
        down = nn.Sequential(nn.Conv2d(j, channels, 1, bias=False), nn.BatchNorm2d(channels, momentum=0.1))
        self.offset_feats = nn.Sequential(_Block(j, channels, down),
                                          *[_Block(channels, channels) for _ in range(blocks - 1)])
        for k, d in enumerate(DILATIONS, 1):
            setattr(self, f"offsets{k}", nn.Conv2d(channels, 18 * j, 3, padding=d, dilation=d, bias=False))
            setattr(self, f"deform_conv{k}", _DeformConv(j, d))

    def forward(self, x, y):
        f = self.offset_feats(y - x)
        warped = [getattr(self, f"deform_conv{k}")(x, getattr(self, f"offsets{k}")(f))
                  for k in range(1, len(DILATIONS) + 1)]
        return 0.2 * sum(warped)


def _official_warpers(seed=0, j=J20) -> nn.ModuleList:
    """16 official Warpers (as the official model builds them) with random weights and BatchNorm statistics."""
    g = torch.Generator().manual_seed(seed)
    warps = nn.ModuleList(OfficialWarper(j) for _ in range(16))
    with torch.no_grad():
        for name, t in warps.state_dict().items():
            if name.endswith("num_batches_tracked"):
                t.fill_(1234)
            elif name.endswith("running_var"):
                t.copy_(0.5 + torch.rand(t.shape, generator=g))
            elif name.endswith("running_mean") or name.endswith("bn1.bias") or name.endswith("bn2.bias"):
                t.copy_(0.1 * torch.randn(t.shape, generator=g))
            elif ".offsets" in name:  # offsets of a few px, some pointing out of the heatmap
                t.copy_(0.4 * torch.randn(t.shape, generator=g))
            elif "deform_conv" in name:
                t.copy_(torch.randn(t.shape, generator=g) / 9)
            else:
                t.copy_(torch.randn(t.shape, generator=g) * (0.2 if t.dim() == 4 else 1.0))
    return warps.eval()


def _official_file(path: Path, warps: nn.ModuleList, edit=None) -> Path:
    """A checkpoint as the official training writes it: DataParallel's ``module.`` prefix, the backbone's
    tensors beside the Warpers, the whole under ``state_dict`` with the epoch and score."""
    sd = {f"module.warp.{k}": v for k, v in warps.state_dict().items()}
    sd["module.resnet.conv1.weight"] = torch.randn(64, 3, 7, 7)
    sd["module.resnet.final_layer.weight"] = torch.randn(J20, 256, 1, 1)
    if edit is not None:
        edit(sd)
    torch.save({"epoch": 49, "perf": 22.3, "state_dict": sd}, path)
    return path


@pytest.fixture(scope="module")
def warps():
    return _official_warpers()


@pytest.fixture(scope="module")
def imported(warps, tmp_path_factory):
    d = tmp_path_factory.mktemp("official")
    src = _official_file(d / "h36m.pth.tar", warps)
    with pytest.raises(SystemExit) as e:
        main(["import-checkpoint", str(src), "--out", str(d / "dw")])
    assert e.value.code == 0
    return src, d / "dw"


def _cli(argv, capsys) -> tuple[int, list[str]]:
    capsys.readouterr()
    with pytest.raises(SystemExit) as e:
        main(argv)
    return e.value.code, capsys.readouterr().err.strip().splitlines()


def test_imported_model_computes_the_official_warps(warps, imported, one_torch_thread):
    src, out = imported
    # loaded as `dwbench run --method densewarper --checkpoint OUT --input sparse --interval 1` loads it
    model, config = load_densewarper(out, RunSpec(input="sparse", interval=1).schedule(64, 4, 50.0))
    assert config["arch"] == {"n_views": 4, "n_joints": 17, "heatmap_size": 96, "lam": 0.5, "fusion": "official",
                              "warp_input": "own", "channels": C, "blocks": BLOCKS, "offset_stride": 1}
    g = torch.Generator().manual_seed(1)
    h = torch.rand(1, 4, 17, SIZE, SIZE, generator=g)
    fused = 0.5 * torch.rand(1, 4, 4, 17, SIZE, SIZE, generator=g) + 0.5 * h[:, :, None]
    with torch.no_grad():
        ours = model(h, fused)
        # the official 20-channel heatmaps: the 17 joints at their union channels, the other 3 zero
        h20 = torch.zeros(1, 4, J20, SIZE, SIZE)
        f20 = torch.zeros(1, 4, 4, J20, SIZE, SIZE)
        h20[:, :, list(UNION_OF_H36M17)] = h
        f20[:, :, :, list(UNION_OF_H36M17)] = fused
        tot = 0
        for c in range(4):
            for o in range(4):
                if c == o:
                    assert torch.equal(ours[:, c, c], h[:, c])
                    continue
                ref = warps[tot](h20[:, c], f20[:, c, o])[:, list(UNION_OF_H36M17)]
                assert ref.abs().max() > 0.1 and (ref - h[:, c]).abs().max() > 0.1  # a real warp, not a copy
                torch.testing.assert_close(ours[:, c, o], ref, rtol=1e-5, atol=2e-5, msg=f"mode ({c}, {o})")
                tot += 1
        # in float64 (dwbench's PyTorch warp, as on a GPU; float32 on the CPU above went through the compiled
        # kernel) the two agree to rounding: the cut to 17 channels loses nothing
        model.double()
        ref = warps[1].double()(h20[:, 0].double(), f20[:, 0, 2].double())[:, list(UNION_OF_H36M17)]
        ours = model.warpers[1]((fused[:, 0, 2] - h[:, 0]).double(), h[:, 0].double())
        warps[1].float()
    torch.testing.assert_close(ours, ref, rtol=0, atol=1e-10)


def test_the_comparison_tells_the_offset_order(warps, imported, one_torch_thread):
    """(dy, dx) read as (dx, dy) gives another warp: the equality above pins the offset channel order."""
    _, out = imported
    model, _ = load_densewarper(out)
    w = model.warpers[0]
    g = torch.Generator().manual_seed(2)
    x = torch.rand(1, 17, SIZE, SIZE, generator=g)
    y = torch.rand(1, 17, SIZE, SIZE, generator=g)
    with torch.no_grad():
        right = w(y - x, x)
        for conv in w.offset_convs:
            conv.weight.copy_(conv.weight.view(17, 9, 2, *conv.weight.shape[1:]).flip(2).reshape_as(conv.weight))
        swapped = w(y - x, x)
    assert (right - swapped).abs().max() > 1e-2


def test_folder_is_a_densewarper_training_folder_with_the_source_hash(imported):
    src, out = imported
    sha = "sha256:" + hashlib.sha256(src.read_bytes()).hexdigest()
    blob = torch.load(out / "model.pt", weights_only=True)
    assert blob["method"] == "densewarper" and blob["provenance"]["inputs"] == {str(src): sha}
    assert blob["config"]["imported"]["sha256"] == sha and blob["config"]["schedule_kind"] == "interleaved"
    assert len([k for k in blob["state_dict"] if k.endswith(".deform_weight")]) == 12
    summary = json.loads((out / "train_summary.json").read_text())
    assert summary["method"] == "densewarper" and summary["provenance"]["inputs"] == {str(src): sha}


def _refused(tmp_path, capsys, warps, edit) -> str:
    src = _official_file(tmp_path / "h36m.pth.tar", warps, edit)
    rc, err = _cli(["import-checkpoint", str(src), "--out", str(tmp_path / "dw")], capsys)
    assert rc == 2 and len(err) == 1, err
    assert not (tmp_path / "dw").exists()
    return err[0]


def test_missing_key_is_refused_naming_it(tmp_path, capsys, warps):
    err = _refused(tmp_path, capsys, warps, lambda sd: sd.pop("module.warp.3.offsets2.weight"))
    assert "missing: warp.3.offsets2.weight" in err, err


def test_wrong_shape_is_refused_naming_it(tmp_path, capsys, warps):
    def edit(sd):
        sd["module.warp.5.deform_conv4.weight"] = torch.zeros(J20, J20, 3, 1)
    err = _refused(tmp_path, capsys, warps, edit)
    assert "wrong shape: warp.5.deform_conv4.weight (20, 20, 3, 1) != (20, 20, 3, 3)" in err, err


def test_unexpected_warper_tensor_is_refused(tmp_path, capsys, warps):
    err = _refused(tmp_path, capsys, warps, lambda sd: sd.__setitem__("module.warp.0.deform_conv1.bias",
                                                                      torch.zeros(J20)))
    assert "unexpected: warp.0.deform_conv1.bias" in err, err


def test_file_without_batchnorm_counters_imports(tmp_path, warps):
    """PyTorch < 0.4.1 wrote no ``num_batches_tracked``; BatchNorm with a momentum never reads it."""
    from dwbench.methods.densewarper.official import import_official

    def edit(sd):
        for k in [k for k in sd if k.endswith("num_batches_tracked")]:
            del sd[k]
    rec = import_official(_official_file(tmp_path / "old.pth.tar", warps, edit), tmp_path / "dw")
    counters = [v for k, v in rec["state_dict"].items() if k.endswith("num_batches_tracked")]
    assert counters and all(int(v) == 0 for v in counters)
    # the backbone's 2 tensors and the 4 unused Warpers (each without its 2 B + 1 counters)
    assert rec["config"]["imported"]["ignored_tensors"] == 2 + 4 * (len(warps[0].state_dict()) - (2 * BLOCKS + 1))


def test_3dhp_checkpoint_is_refused(tmp_path, capsys):
    err = _refused(tmp_path, capsys, _official_warpers(j=17), None)
    assert "17 heatmap channels (the MPI-INF-3DHP checkpoint" in err, err


def test_not_a_checkpoint_is_refused(tmp_path, capsys):
    torch.save({"state_dict": {"module.resnet.conv1.weight": torch.zeros(1)}}, tmp_path / "x.pth.tar")
    rc, err = _cli(["import-checkpoint", str(tmp_path / "x.pth.tar"), "--out", str(tmp_path / "dw")], capsys)
    assert rc == 2 and len(err) == 1 and "not an official DenseWarper checkpoint" in err[0], err


class Payload:
    """Unpickling this creates ``marker``."""

    def __init__(self, marker: Path):
        self.marker = str(marker)

    def __reduce__(self):
        return open, (self.marker, "w")


def test_pickle_payload_is_not_executed(tmp_path, capsys, warps):
    marker = tmp_path / "payload_ran"
    sd = {f"module.warp.{k}": v for k, v in warps.state_dict().items()}
    torch.save({"state_dict": sd, "meta": Payload(marker)}, tmp_path / "h36m.pth.tar")
    rc, err = _cli(["import-checkpoint", str(tmp_path / "h36m.pth.tar"), "--out", str(tmp_path / "dw")], capsys)
    assert rc == 2 and len(err) == 1 and "(first disallowed type: io.open)" in err[0], err
    assert not marker.exists() and not (tmp_path / "dw").exists()


def test_existing_model_is_not_replaced(imported, capsys):
    src, out = imported
    before = (out / "model.pt").read_bytes()
    rc, err = _cli(["import-checkpoint", str(src), "--out", str(out)], capsys)
    assert rc == 2 and len(err) == 1 and "already holds a model (model.pt)" in err[0], err
    assert (out / "model.pt").read_bytes() == before


def test_run_on_heatmaps_of_another_size_is_refused(imported, tmp_path, capsys):
    from dwbench.data.prepare import prepare_sample

    _, out = imported
    store = prepare_sample(tmp_path / "s64.h5", max_frames=4, quiet=True, jobs=1)   # 64 px heatmaps
    rc, err = _cli(["run", "--store", str(store), "--method", "densewarper", "--input", "sparse", "--checkpoint",
                    str(out), "--out", str(tmp_path / "r"), "--quiet"], capsys)
    assert rc == 2 and len(err) == 1, err
    assert "96 px heatmaps, the store has 17 joints on 64 px: prepare the store with --heatmap-size 96" in err[0]
    assert not (tmp_path / "r").exists()


@pytest.mark.slow
def test_dwbench_run_uses_the_imported_folder(imported, tmp_path, capsys):
    """About a minute on 2 busy cores: the official fusion at 96 px dominates."""
    _, out = imported
    store = tmp_path / "s96.h5"
    assert _cli(["prepare", "sample", "--max-frames", "4", "--heatmap-size", "96", "--crop", "384", "--jobs", "1",
                 "--quiet", "--out", str(store)], capsys)[0] == 0
    rc, err = _cli(["run", "--store", str(store), "--method", "densewarper", "--input", "sparse", "--checkpoint",
                    str(out), "--out", str(tmp_path / "r"), "--quiet"], capsys)
    assert rc == 0, err
    metrics = json.loads((tmp_path / "r" / "metrics.json").read_text())
    sha = "sha256:" + hashlib.sha256((out / "model.pt").read_bytes()).hexdigest()
    assert sha in json.dumps(metrics)
    assert metrics["model"]["arch"]["fusion"] == "official" and metrics["model"]["arch"]["channels"] == C
