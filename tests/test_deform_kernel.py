"""The compiled deformable-warp kernel and the concurrent Warpers: same warp and gradients as the PyTorch code,
same results as one Warper after another; the kernel's operators (dwbench::deform_warp and its backward) pass
torch.library.opcheck, trace on meta tensors and compile."""

from __future__ import annotations

import copy
import os
import shutil

import pytest
import torch
import torch.nn.functional as F

from dwbench.data.heatmaps import soft_argmax_windowed
from dwbench.errors import DwbenchError
from dwbench.methods.densewarper import kernel
from dwbench.methods.densewarper.deform import deform_conv2d_reference
from dwbench.methods.densewarper.model import DenseWarperModel
from dwbench.methods.densewarper.warper import Warper

HAS_CC = shutil.which(os.environ.get("CC", "cc")) is not None
needs_kernel = pytest.mark.skipif(not HAS_CC, reason="no C compiler: the PyTorch code runs instead")


@pytest.fixture
def path():
    """Select the kernel (True) or the PyTorch code (False) for the Warpers of a test."""
    def use(flag: bool):
        Warper.use_kernel = flag

    yield use
    Warper.use_kernel = True


def _warper(J, s, seed=0):
    torch.manual_seed(seed)
    w = Warper(J, 8, 2, offset_stride=s)
    with torch.no_grad():  # offsets of a few px and mixing weights, so sampling is not a copy
        for conv in w.offset_convs:
            conv.weight.normal_(0, 0.05)
        w.deform_weight.normal_(0, 0.3)
    return w


def _grads(model, phi, x, loss):
    model.zero_grad()
    y = model(phi, x)
    loss(y).backward()
    return y.detach().double(), {n: p.grad.double().clone() for n, p in model.named_parameters()}


LOSSES = {"dense": lambda y: y.square().sum(),                                # every pixel has a gradient
          "windows": lambda y: soft_argmax_windowed(y)[0].square().sum()}     # the training loss's sparsity


@needs_kernel
def test_kernel_builds_here():
    assert kernel.status() == "c"
    assert kernel.usable(torch.zeros(1, 1, 4, 4))
    assert not kernel.usable(torch.zeros(1, 1, 4, 4, dtype=torch.float64))
    assert not kernel.usable(torch.zeros(1, 1, 4, 4, requires_grad=True))


@needs_kernel
@pytest.mark.parametrize("loss", sorted(LOSSES))
@pytest.mark.parametrize("s, size", [(4, 32), (4, 30), (1, 32), (2, 20)])
def test_kernel_matches_float64_torch(path, loss, s, size):
    """Kernel (float32) against the PyTorch code in float64: 30 px leaves a tail after the 16-column vector loop,
    stride 1 and 2 give more than 16 pooled columns (the portable sampling loop)."""
    J = 6
    w = _warper(J, s)
    w64 = copy.deepcopy(w).double()
    torch.manual_seed(1)
    x, phi = torch.rand(3, J, size, size), torch.randn(3, J, size, size)
    path(False)
    y64, g64 = _grads(w64, phi.double(), x.double(), LOSSES[loss])
    path(True)
    y, g = _grads(w, phi, x, LOSSES[loss])
    assert (y64 - x.double()).abs().max() > 0.1  # the offsets really move things
    assert (y - y64).abs().max() < 2e-6 * max(1.0, y64.abs().max().item())
    for name in g64:
        err = (g[name] - g64[name]).norm() / g64[name].norm().clamp_min(1e-12)
        assert err < 2e-3, (name, err.item())


@needs_kernel
def test_kernel_survives_diverged_offsets(path):
    w = _warper(4, 4)
    with torch.no_grad():
        w.offset_convs[0].weight.fill_(float("nan"))
        w.offset_convs[1].weight.fill_(1e30)
    x, phi = torch.rand(2, 4, 16, 16), torch.randn(2, 4, 16, 16)
    y = w(phi, x)  # positions are clamped before they index the map: no read outside it
    assert y.shape == x.shape


def test_kernel_can_be_switched_off(monkeypatch):
    monkeypatch.setenv("DWBENCH_KERNEL", "off")
    kernel._load.cache_clear()
    try:
        assert kernel.status().startswith("torch (disabled")
        assert not kernel.usable(torch.zeros(1, 1, 4, 4))
        w = _warper(3, 4)
        x, phi = torch.rand(1, 3, 16, 16), torch.randn(1, 3, 16, 16)
        assert w(phi, x).shape == x.shape  # the PyTorch code
    finally:
        monkeypatch.delenv("DWBENCH_KERNEL")
        kernel._load.cache_clear()


def test_missing_compiler_falls_back(monkeypatch, tmp_path):
    monkeypatch.setenv("CC", str(tmp_path / "no-such-cc"))
    monkeypatch.setenv("DWBENCH_KERNEL_CACHE", str(tmp_path / "cache"))
    kernel._load.cache_clear()
    try:
        assert kernel.status().startswith("torch (could not build")
    finally:
        monkeypatch.undo()
        kernel._load.cache_clear()


def _model():
    torch.manual_seed(0)
    m = DenseWarperModel(n_views=4, n_joints=5, heatmap_size=24, channels=8, blocks=1, offset_stride=4)
    with torch.no_grad():
        for w in m.warpers:
            for conv in w.offset_convs:
                conv.weight.normal_(0, 0.05)
            w.deform_weight.add_(torch.randn_like(w.deform_weight) * 0.1)
    return m


def test_concurrent_warpers_equal_one_after_another():
    """The Warpers side by side on 2 workers give exactly the results of one after another on one thread:
    outputs, parameter gradients and BatchNorm statistics."""
    torch.manual_seed(3)
    h, fused = torch.rand(2, 4, 5, 24, 24), torch.rand(2, 4, 4, 5, 24, 24)
    results = []
    threads = torch.get_num_threads()
    try:
        for concurrent, n_threads in ((True, 2), (False, 1)):
            torch.set_num_threads(n_threads)
            m = _model()
            m.run_concurrently = concurrent
            m.train()
            out = m(h, fused)
            soft_argmax_windowed(out.flatten(1, 2))[0].square().sum().backward()
            with torch.no_grad():
                m.eval()
                inference = m(h, fused)
            results.append((out.detach(), inference, {n: p.grad for n, p in m.named_parameters()},
                            {n: b for n, b in m.named_buffers()}))
            assert torch.get_num_threads() == n_threads  # the workers' one-thread setting is undone
    finally:
        torch.set_num_threads(threads)
    (a, ai, ga, ba), (b, bi, gb, bb) = results
    assert torch.equal(a, b) and torch.equal(ai, bi)
    assert all(torch.equal(ga[n], gb[n]) for n in ga)
    assert all(torch.equal(ba[n], bb[n]) for n in ba)
    assert any(g.abs().sum() > 0 for g in ga.values())


def test_an_error_in_a_worker_reaches_the_caller(monkeypatch):
    m = _model()

    def boom(*args):
        raise DwbenchError("boom in a Warper")

    monkeypatch.setattr(m.warpers[3], "forward", boom)
    threads = torch.get_num_threads()
    torch.set_num_threads(2)
    try:
        with pytest.raises(DwbenchError, match="boom"):
            m(torch.rand(1, 4, 5, 24, 24), torch.rand(1, 4, 4, 5, 24, 24))
        assert torch.get_num_threads() == 2
    finally:
        torch.set_num_threads(threads)


# the compiled warp as the operators dwbench::deform_warp and dwbench::deform_warp_backward

def _op_args(stride: int, H: int = 16, W: int = 14, D: int = 2, B: int = 2, J: int = 3, seed: int = 0):
    """The map x (B, J, H, W), the arguments of ``dwbench::deform_warp`` (x zero-bordered, offsets
    (D, B, J, 9, 2, h, w) px, ``wm``, dilations, tables), and the weights (D, J, J, 3, 3) ``wm`` is made of
    (:func:`kernel.deform_warp`); offsets and weights need a gradient. Offsets of about half a px: larger ones
    put float32 upsampled taps across pixel edges, where the bilinear gradient jumps (float32 PyTorch alike)."""
    torch.manual_seed(seed)
    h, w = -(-H // stride), -(-W // stride)
    x = torch.rand(B, J, H, W)
    off = (torch.randn(D, B, J, 9, 2, h, w) * 0.5).requires_grad_()
    weight = (torch.randn(D, J, J, 3, 3) * 0.3).requires_grad_()
    wm = (weight / D).permute(1, 0, 2, 3, 4).reshape(J, D * J * 9).contiguous()
    tables = list(kernel.upsample_tables(h, w, H, W))
    return x, F.pad(x, (kernel.PAD,) * 4), off, weight, wm, [1, 2, 3][:D], tables


OPCHECKS = ("test_schema", "test_autograd_registration", "test_faketensor", "test_aot_dispatch_dynamic")


@needs_kernel
@pytest.mark.parametrize("stride", [4, 1])
def test_kernel_ops_pass_opcheck(stride):
    """Schema, autograd registration, fake kernels and the compiled (AOT, dynamic shapes) forward and backward
    against eager: what torch.compile and meta tensors rely on."""
    _, img, off, _, wm, dil, tables = _op_args(stride)
    wm = wm.detach().requires_grad_()
    result = torch.library.opcheck(torch.ops.dwbench.deform_warp.default, (img, off, wm, dil, tables),
                                   test_utils=OPCHECKS)
    assert result == dict.fromkeys(OPCHECKS, "SUCCESS")
    gout = torch.randn(img.shape[0], img.shape[1], 16, 14) * (torch.rand(img.shape[0], 1, 16, 14) < 0.2)
    result = torch.library.opcheck(torch.ops.dwbench.deform_warp_backward.default,
                                   (gout, img, off.detach(), wm.detach(), dil, tables), test_utils=OPCHECKS)
    assert result == dict.fromkeys(OPCHECKS, "SUCCESS")


def test_kernel_ops_trace_on_meta_tensors():
    """The fake kernels give the shapes without the library (no compiler needed)."""
    _, img, off, _, wm, dil, tables = _op_args(4)
    m = [t.detach().to("meta") for t in (img, off, wm)]
    y = torch.ops.dwbench.deform_warp(*m, dil, [t.to("meta") for t in tables])
    assert y.device.type == "meta" and y.shape == (2, 3, 16, 14) and y.dtype == torch.float32
    g_off, g_wm = torch.ops.dwbench.deform_warp_backward(torch.empty(2, 3, 16, 14, device="meta"), *m, dil,
                                                         [t.to("meta") for t in tables])
    assert g_off.shape == off.shape and g_wm.shape == wm.shape and g_off.is_contiguous()


def _reference(x, off, weight, dil):
    """The warp from its definition: per branch, the offsets upsampled with ``F.interpolate`` and a DCN v1 of
    one deformable group per joint (:func:`deform_conv2d_reference`, one ``grid_sample`` per tap), the branch
    mean; float64."""
    D, B, J, _, _, h, w = off.shape
    H, W = x.shape[-2:]
    outs = [deform_conv2d_reference(x, F.interpolate(off[d].reshape(B, J * 18, h, w), size=(H, W), mode="bilinear",
                                                     align_corners=False),
                                    weight[d], dilation=dil[d], padding=dil[d], deformable_groups=J)
            for d in range(D)]
    return torch.stack(outs).mean(0)


@needs_kernel
@pytest.mark.parametrize("stride, H, W", [(4, 32, 30), (1, 20, 20)])
@pytest.mark.parametrize("sparse", [False, True])
def test_kernel_op_matches_the_pytorch_reference(stride, H, W, sparse):
    """``dwbench::deform_warp`` (float32) against the PyTorch definition in float64: output and the gradients of
    the offsets and the weights, for a dense output gradient and one with most pixels zero (the backward's
    active-pixel path), within the tolerances of :func:`test_kernel_matches_float64_torch`."""
    x, img, off, weight, wm, dil, tables = _op_args(stride, H, W, D=2, B=3, J=4, seed=2)
    mask = (torch.rand(3, 1, H, W) < 0.1).to(torch.float32) if sparse else torch.ones(3, 1, H, W)
    y = torch.ops.dwbench.deform_warp(img, off, wm, dil, tables)
    assert y.grad_fn is not None
    g_off, g_w = torch.autograd.grad((y * mask).square().sum(), (off, weight))
    off64, w64 = off.detach().double().requires_grad_(), weight.detach().double().requires_grad_()
    y64 = _reference(x.double(), off64, w64, dil)
    g_off64, g_w64 = torch.autograd.grad((y64 * mask.double()).square().sum(), (off64, w64))
    assert (y64 - x.double()).abs().max() > 0.1  # the offsets really move things
    assert (y.double() - y64).abs().max() < 2e-6 * max(1.0, y64.abs().max().item())
    for name, g, g64 in (("offsets", g_off, g_off64), ("weight", g_w, g_w64)):
        err = (g.double() - g64).norm() / g64.norm().clamp_min(1e-12)
        assert err < 2e-3, (name, err.item())


@needs_kernel
def test_compiled_warp_equals_eager():
    """``torch.compile`` traces :func:`kernel.deform_warp` whole (the op is opaque to it) and gives the eager
    bits: forward and gradients."""
    x, _, off, weight, _, dil, tables = _op_args(4, 32, 30)
    mask = torch.rand(2, 1, 32, 30) < 0.1

    def run(fn):
        y = fn(x, off, weight, dil, tables)
        return (y, *torch.autograd.grad((y * mask).square().sum(), (off, weight)))

    compiled = torch.compile(kernel.deform_warp, fullgraph=True, backend="aot_eager")
    for a, b in zip(run(kernel.deform_warp), run(compiled)):
        assert torch.equal(a, b)
