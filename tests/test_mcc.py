"""interp-mcc: exact on keyframes, linear root, training helps, checkpoints refuse other schedules."""

from __future__ import annotations

import json

import numpy as np
import pytest
import torch

from dwbench.data.store import open_store
from dwbench.errors import DwbenchError
from dwbench.methods import get_method, make_train_task, train_method
from dwbench.methods.interpolate import interpolate_keyframes, keyframe_poses
from dwbench.methods.mcc_net import MCCNet, keyframe_windows, mcc_interpolate, query_positions
from dwbench.schedule import make_schedule
from learned_cases import make_store


pytestmark = pytest.mark.usefixtures("one_torch_thread")


@pytest.fixture(scope="module")
def store(tmp_path_factory):
    return make_store(tmp_path_factory.mktemp("mcc") / "tiny.h5", n_train=3, n_test=1, n_frames=300)


def _random_net(seed=0, **kw):
    torch.manual_seed(seed)
    net = MCCNet(**kw)
    with torch.no_grad():  # zero-initialised output: make the residual nonzero
        net.out.weight.normal_(0, 0.05)
        net.out.bias.normal_(0, 0.05)
    return net.eval()


def test_gate_keeps_keyframes_and_linear_root():
    net = _random_net(window=4, width=32)
    rng = np.random.default_rng(0)
    keys = torch.as_tensor(rng.normal(0, 300, size=(5, 4, 17, 3)), dtype=torch.float32)
    with torch.no_grad():
        at0 = net(keys, torch.zeros(5))
        at1 = net(keys, torch.ones(5))
        s = torch.as_tensor(rng.uniform(0.1, 0.9, 5), dtype=torch.float32)
        mid = net(keys, s)
    torch.testing.assert_close(at0, keys[:, 1], atol=1e-3, rtol=0)
    torch.testing.assert_close(at1, keys[:, 2], atol=1e-3, rtol=0)
    root = (1 - s)[:, None] * keys[:, 1, 0] + s[:, None] * keys[:, 2, 0]
    torch.testing.assert_close(mid[:, 0], root, atol=1e-3, rtol=0)
    lerp = (1 - s)[:, None, None] * keys[:, 1] + s[:, None, None] * keys[:, 2]
    assert (mid - lerp).abs().max() > 1.0  # the residual does act between keyframes


def test_query_positions_and_windows_match_a_loop():
    key_frames = np.arange(3, 60, 8)
    frames = np.arange(0, 70)
    seg, s = query_positions(key_frames, frames)
    for f, g, t in zip(frames, seg, s):
        before = [i for i, k in enumerate(key_frames) if k <= f]
        i = before[-1] if before else 0
        if not before or i == len(key_frames) - 1:
            want = 0.0
        else:
            want = (f - key_frames[i]) / (key_frames[i + 1] - key_frames[i])
        assert g == i and t == pytest.approx(want)
    win = keyframe_windows(len(key_frames), seg, 4)
    for g, w in zip(seg, win):
        assert list(w) == [min(max(g + o, 0), len(key_frames) - 1) for o in (-1, 0, 1, 2)]


def test_untrained_is_linear_interpolation_and_exact_on_keyframes(store):
    s = open_store(store)
    seq = s.sequence(s.sequence_names(split="test")[0])
    sched = make_schedule("sync", seq.n_frames, seq.n_views, interval=2)
    kf, kp = keyframe_poses(seq, "gt", sched)
    untrained = MCCNet(window=4, width=16).eval()
    out = mcc_interpolate(untrained, kp, kf, sched.output_frames)
    np.testing.assert_allclose(out, interpolate_keyframes(kf, kp, sched.output_frames, "linear"), atol=1e-3)
    trained_like = _random_net(window=4, width=16)
    out = mcc_interpolate(trained_like, kp, kf, sched.output_frames)
    on_key = np.isin(sched.output_frames, kf)
    assert on_key.sum() > 5
    np.testing.assert_array_equal(out[on_key], kp[np.searchsorted(kf, sched.output_frames[on_key])])


def test_short_training_beats_linear_then_runs_and_refuses_other_schedules(store, tmp_path):
    out = tmp_path / "mcc"
    rec = train_method("interp-mcc", str(store), out, quiet=True, epochs=3, batch_size=32, lr=3e-3, seed=0,
                       options={"interval": 2, "width": 64, "frame_stride": 1})
    vals = [r for r in rec["log"] if "val_mpjpe_mm" in r]
    assert len(vals) == 3
    assert vals[-1]["val_mpjpe_mm"] < 0.95 * vals[-1]["val_lerp_mpjpe_mm"]
    assert rec["config"]["interval"] == 2 and rec["config"]["width"] == 64

    # Through the runner, like `dwbench run`: keyframe outputs are the triangulated keyframes.
    from dwbench.runner import run
    m = run(store, "interp-mcc", input="sync", interval=2, out=tmp_path / "run", options={"checkpoint": str(out)})
    lin = run(store, "interp-linear", input="sync", interval=2, out=tmp_path / "lin")
    assert m["label"] == "MCC-style (reconstructed, weighted keyframes)"
    assert m["mpjpe_abs_mm"]["all"] < lin["mpjpe_abs_mm"]["all"]
    import h5py
    with h5py.File(tmp_path / "run" / "predictions.h5") as a, h5py.File(tmp_path / "lin" / "predictions.h5") as b:
        name = next(iter(a["sequences"]))
        sub = next(iter(a["sequences"][name]))
        pa, pb = a["sequences"][name][sub]["pred3d"][()], b["sequences"][name][sub]["pred3d"][()]
        frames = a["sequences"][name][sub]["frames"][()]
    key = frames % 8 == 0
    np.testing.assert_array_equal(pa[key], pb[key])
    assert json.loads((tmp_path / "run" / "metrics.json").read_text())["method"] == "interp-mcc"

    method = get_method("interp-mcc", checkpoint=str(out))
    s = open_store(store)
    seq = s.sequence(s.sequence_names(split="test")[0])
    with pytest.raises(DwbenchError, match="interval"):
        method.predict(seq, "gt", make_schedule("sync", seq.n_frames, seq.n_views, interval=3))
    with pytest.raises(DwbenchError, match="method"):
        get_method("adafuse", checkpoint=str(out)).predict(seq, "gt", make_schedule("full", seq.n_frames, 4))


def test_train_options_are_checked(store):
    with pytest.raises(DwbenchError, match="sync"):
        make_train_task("interp-mcc", str(store), input="sparse")
    with pytest.raises(DwbenchError, match="no option"):
        make_train_task("interp-mcc", str(store), depth=3)
    with pytest.raises(DwbenchError, match="not trained"):
        make_train_task("interp-linear", str(store))
    with pytest.raises(DwbenchError, match="whole number"):
        make_train_task("interp-mcc", str(store), width="wide")
