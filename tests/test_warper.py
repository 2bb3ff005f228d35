"""Warper: identity at initialisation, fast == reference, official size; DenseWarperModel wiring."""

from __future__ import annotations

import pytest
import torch

from dwbench.errors import DwbenchError
from dwbench.methods.densewarper.model import DenseWarperModel, count_params, flops_per_group
from dwbench.methods.densewarper.warper import Warper, WarperReference, WarperStrided


def _randomised(J, C, blocks, s, seed=0, cls=Warper):
    torch.manual_seed(seed)
    ref = WarperReference(J, C, blocks, offset_stride=s)
    with torch.no_grad():  # offsets of a few px and mixing weights, so sampling is not a copy
        for conv in ref.offset_convs:
            conv.weight.normal_(0, 0.05)
        ref.deform_weight.normal_(0, 0.3)
    fast = cls(J, C, blocks, offset_stride=s)
    fast.load_state_dict(ref.state_dict())
    return ref, fast


@pytest.mark.parametrize("cls", [Warper, WarperStrided, WarperReference])
@pytest.mark.parametrize("s", [1, 4])
def test_untrained_warper_returns_own_heatmap(cls, s):
    torch.manual_seed(1)
    w = cls(5, 8, 2, offset_stride=s)
    x, phi = torch.rand(2, 5, 24, 24), torch.randn(2, 5, 24, 24)
    for mode in (w.train, w.eval):
        mode()
        # Only the align_corners normalisation of the tap grid rounds (float32).
        torch.testing.assert_close(w(phi, x), x, atol=2e-6, rtol=0)


@pytest.mark.parametrize("cls", [Warper, WarperStrided])
@pytest.mark.parametrize("s, size", [(1, 32), (4, 32), (4, 30)])
def test_fast_equals_reference(cls, s, size):
    """Both fast Warpers (today's and the previous one, the training-step benchmark's reference) against the
    per-tap reference, in float32 and in gradients; 30 px is not a multiple of the offset stride."""
    ref, fast = _randomised(6, 8, 2, s, cls=cls)
    x, phi = torch.rand(3, 6, size, size), torch.randn(3, 6, size, size)
    a, b = ref(phi, x), fast(phi, x)
    assert (a - x).abs().max() > 0.1  # the offsets really move things
    assert (a - b).abs().max() < 1e-5 * max(1.0, a.abs().max().item())
    # Gradients in float64, where both tap grids agree to ~1e-15 px and no tap sits on the other side
    # of bilinear's derivative jump at integer positions.
    ref, fast, x, phi = ref.double(), fast.double(), x.double(), phi.double()
    a, b = ref(phi, x), fast(phi, x)
    (a.square().sum()).backward()
    (b.square().sum()).backward()
    for (name, pa), pb in zip(ref.named_parameters(), fast.parameters()):
        err = (pa.grad - pb.grad).norm() / pa.grad.norm().clamp_min(1e-12)
        assert err < 1e-6, (name, err.item())


def test_official_size_parameter_count():
    # reference-implementation.md §3: 7,558,605 trainable parameters per warper at J = 17, 128 ch, 20 blocks.
    assert count_params(Warper(17, channels=128, blocks=20)) == 7_558_605


def test_bad_input_raises():
    w = Warper(4, 8, 1)
    with pytest.raises(DwbenchError):
        w(torch.zeros(1, 4, 16, 16), torch.zeros(1, 3, 16, 16))
    with pytest.raises(DwbenchError):
        Warper(4, 8, 0)


def test_mode_index_is_official_order():
    m = DenseWarperModel(n_views=4, n_joints=3, heatmap_size=16, channels=4, blocks=1)
    assert len(m.warpers) == 12
    pairs = [(c, o) for c in range(4) for o in range(4) if o != c]  # official: c outer, o inner, counter
    assert [m.mode_index(c, o) for c, o in pairs] == list(range(12))
    with pytest.raises(DwbenchError):
        m.mode_index(2, 2)


def test_model_forward_ablations_and_modes():
    torch.manual_seed(2)
    B, V, J, S = 2, 3, 3, 16
    m = DenseWarperModel(n_views=V, n_joints=J, heatmap_size=S, channels=4, blocks=1, warp_input="own").eval()
    for i, w in enumerate(m.warpers):  # each mode scales its output differently: detects mode mix-ups
        with torch.no_grad():
            w.deform_weight.mul_(i + 2)
    h, fused = torch.rand(B, V, J, S, S), torch.rand(B, V, V, J, S, S)
    with torch.no_grad():
        out = m(h, fused)
        for v in range(V):
            for n in range(V):
                want = h[:, v] if n == v else (m.mode_index(v, n) + 2) * h[:, v]
                torch.testing.assert_close(out[:, v, n], want, atol=1e-5, rtol=1e-5)
        m.warp_input = "fused"  # the default: the warps move the fused map
        out = m(h, fused)
        for v in range(V):
            for n in range(V):
                if n != v:
                    torch.testing.assert_close(out[:, v, n], (m.mode_index(v, n) + 2) * fused[:, v, n],
                                               atol=1e-5, rtol=1e-5)
        m.ablation = "none"
        torch.testing.assert_close(m(h, fused), h[:, :, None].expand(B, V, V, J, S, S))
        m.ablation = "fusion"
        want = fused.clone()
        for v in range(V):
            want[:, v, v] = h[:, v]
        torch.testing.assert_close(m(h, fused), want)


def test_flops_per_group_counts_offset_convs():
    m = DenseWarperModel(n_views=2, n_joints=2, heatmap_size=8, channels=4, blocks=1)
    f = flops_per_group(m)
    # Lower bound: the five offset convs 4 -> 36 channels, 3x3, 8x8, per warper (2 warpers), 2 FLOPs per MAC.
    assert f >= 2 * 5 * 2 * 4 * 36 * 9 * 64
    assert count_params(m) == 2 * count_params(m.warpers[0])
