"""adafuse: the weight net's size, the fusion formula, the consistency feature, training and `dwbench run`."""

from __future__ import annotations

import numpy as np
import pytest
import torch
from torch import nn

from dwbench.data.store import open_store
from dwbench.errors import DwbenchError
from dwbench.geometry.camera import load_h36m_cameras, project
from dwbench.geometry.epipolar import fundamental_from_cameras
from dwbench.methods import get_method, make_train_task, train_method
from dwbench.methods.adafuse import _stack_inputs, fused_heatmaps, latest_capture_frames
from dwbench.methods.adafuse_net import (CPU_WIDTHS, OFFICIAL_WIDTHS, ViewWeightNet, consistency_features,
                                         count_parameters, fuse_heatmaps, normalise_heatmaps, parse_widths,
                                         weightnet_macs)
from dwbench.schedule import make_schedule
from learned_cases import REST_MM, make_store


pytestmark = pytest.mark.usefixtures("one_torch_thread")


@pytest.fixture(scope="module")
def store(tmp_path_factory):
    return make_store(tmp_path_factory.mktemp("adafuse") / "tiny.h5", n_train=2, n_test=1, n_frames=200,
                      n_frames_test=40, outlier_view=1)


def test_official_width_has_the_reference_parameter_count():
    assert count_parameters(ViewWeightNet(OFFICIAL_WIDTHS)) == 1_023_105  # adafuse-reference.md §1.5
    assert count_parameters(ViewWeightNet(CPU_WIDTHS)) < 20_000
    assert parse_widths("official") == OFFICIAL_WIDTHS
    assert parse_widths("8,16,16,32,8") == parse_widths({"conv": 8, "heatmap_feature": 16, "dist": 16, "mlp": [32, 8]})
    with pytest.raises(DwbenchError, match="width"):
        parse_widths("huge")


def test_macs_match_a_hook_count():
    net = ViewWeightNet(parse_widths("8,16,12,20,10")).eval()
    macs = []

    def hook(mod, inp, out):
        if isinstance(mod, nn.Conv2d):
            macs.append(out.numel() * mod.in_channels * mod.kernel_size[0] * mod.kernel_size[1])
        elif isinstance(mod, nn.Conv1d):
            macs.append(out.numel() * mod.in_channels * mod.kernel_size[0])
        elif isinstance(mod, nn.Linear):
            macs.append(out.numel() // out.shape[-1] * mod.in_features * mod.out_features)

    for m in net.modules():
        m.register_forward_hook(hook)
    V, J, S = 4, 3, 16
    with torch.no_grad():
        net(torch.rand(1, V, J, S, S), torch.rand(1, V, J, V - 1, 2), torch.ones(1, V, J))
    assert sum(macs) == weightnet_macs(net.widths, S, V, J)
    # The spec's 92 GMAC per 4-view frame is the 256->256 conv alone; everything adds about 1.5 G.
    assert 92.4e9 < weightnet_macs(OFFICIAL_WIDTHS, 96, 4, 17) < 95e9


def test_fusion_equals_the_hand_computed_combination():
    rng = np.random.default_rng(0)
    V, J, H, W = 4, 3, 6, 5
    own = torch.as_tensor(rng.random((2, V, J, H, W)))
    warped = torch.as_tensor(rng.random((2, V, V, J, H, W)))
    equal = torch.full((2, V, J), 0.5, dtype=torch.float64)
    fused = fuse_heatmaps(own, warped, equal)
    for b in range(2):
        for v in range(V):
            want = 0.5 * own[b, v] + sum(0.5 * warped[b, v, o] for o in range(V) if o != v)
            torch.testing.assert_close(fused[b, v], want)
    w = torch.as_tensor(rng.random((2, V, J)))
    fused = fuse_heatmaps(own, warped, w)
    for b in range(2):
        for v in range(V):
            for j in range(J):
                want = w[b, v, j] * own[b, v, j] + sum(w[b, o, j] * warped[b, v, o, j] for o in range(V) if o != v)
                torch.testing.assert_close(fused[b, v, j], want)


def test_normalisation_and_zero_weight_of_missing_joints():
    h = torch.zeros(1, 4, 2, 8, 8)
    h[0, :, 0, 3, 4] = torch.tensor([0.5, 1.0, 2.0, 0.8])
    h[0, :, 1, 2, 2] = 0.005  # below the 0.01 detection threshold
    norm, maxv = normalise_heatmaps(h)
    torch.testing.assert_close(norm[0, :, 0].amax((-1, -2)), torch.ones(4))
    assert norm[0, :, 1].max() < 1e-8
    net = ViewWeightNet(parse_widths("4,4,4,4")).eval()
    with torch.no_grad():
        w = net(h, torch.rand(1, 4, 2, 3, 2), maxv)
    assert torch.all(w[0, :, 1] == 0) and torch.all(w[0, :, 0] > 0)


def test_an_outlier_joint_loses_geometric_consistency():
    cams = [c.without_distortion() for c in load_h36m_cameras("S9")]
    pose = REST_MM + [0.0, 0.0, 950.0]
    x = np.stack([project(c, pose) for c in cams])               # (V, J, 2) pinhole px
    x_bad = x.copy()
    x_bad[2, 5] += [40.0, -25.0]
    V = len(cams)
    F = np.zeros((V, V, 3, 3))
    for v in range(V):
        for o in range(V):
            if o != v:
                F[v, o] = fundamental_from_cameras(cams[o], cams[v])
    maxv = np.arange(V * 17, dtype=np.float64).reshape(V, 17) / 100
    clean = consistency_features(F, x, maxv)
    bad = consistency_features(F, x_bad, maxv)
    assert clean[..., 0].min() > 0.9                              # exact correspondences: exp(-0) = 1
    import cv2
    for v in range(V):                                            # against OpenCV's Sampson distance
        slots = [o for o in range(V) if o != v]
        for slot, o in enumerate(slots):
            d = cv2.sampsonDistance(np.append(x_bad[o, 5], 1.0)[:, None], np.append(x_bad[v, 5], 1.0)[:, None],
                                    F[v, o])
            assert bad[v, 5, slot, 0] == pytest.approx(np.exp(-np.sqrt(d)), abs=1e-6)
    # the outlier is inconsistent with most views (one pair may lie along its epipolar line), the others only
    # with view 2
    assert np.sum(bad[2, 5, :, 0] < 0.05) >= 2
    for v in (0, 1, 3):
        slot = 2 if v > 2 else 1
        assert all(bad[v, 5, s, 0] > 0.9 for s in range(V - 1) if s != slot)
    assert bad[:, 5, :, 0].mean() < clean[:, 5, :, 0].mean() - 0.2
    # the confidence channel: "own" repeats view v's maxv (the official code), "other" is view o's
    assert np.allclose(clean[1, 4, :, 1], maxv[1, 4])
    other = consistency_features(F, x, maxv, confidence="other")
    assert np.allclose(other[1, 4, :, 1], maxv[[0, 2, 3], 4])


def test_latest_capture_frames_replicate_each_view():
    sched = make_schedule("interleaved", 40, 4, interval=2)
    vf = latest_capture_frames(sched, sched.output_frames)
    for f, row in zip(sched.output_frames, vf):
        for v in range(4):
            own = [c["frame"] for c in sched.captures if c["view"] == v]
            seen = [g for g in own if g <= f]
            assert row[v] == (max(seen) if seen else min(own))


def _weights_on_outliers(task, model, n=8):
    x = _stack_inputs([task.batch(np.array([i]))[0][0] for i in range(n)])
    bad = []
    for row in task.items[:n]:
        seq = task.store.sequence(task.names[row[0]])
        kp, gt = seq.keypoints("outlier")[0], seq.keypoints("gt")[0]
        bad.append(np.linalg.norm(kp[1, row[1]] - gt[1, row[1]], axis=-1) > 1)
    bad = np.stack(bad)
    model.eval()
    with torch.no_grad():
        w = fused_heatmaps(model, x)[1][:, 1].numpy()
    return w[bad].mean() / w[~bad].mean()


def test_training_downweights_outliers_and_runs_end_to_end(store, tmp_path):
    out = tmp_path / "full"
    rec = train_method("adafuse", str(store), out, quiet=True, epochs=4, batch_size=4, lr=3e-3, seed=0,
                       options={"source": "outlier", "frame_stride": 8, "val_frames": 4})
    assert rec["config"]["train_input"] == "full" and rec["config"]["widths"] == CPU_WIDTHS.to_dict()
    assert rec["config"]["loss"] == "smooth2d"  # the default: the official code's loss
    assert all(np.isfinite(r["loss"]) for r in rec["log"])
    task = make_train_task("adafuse", str(store), source="outlier", loss="smooth2d", frame_stride=8)
    trained = task.build_model()
    trained.load_state_dict(rec["state_dict"])
    torch.manual_seed(0)
    untrained = task.build_model()
    before, after = _weights_on_outliers(task, untrained), _weights_on_outliers(task, trained)
    assert after < 0.8 and after < before - 0.1, (before, after)

    from dwbench.runner import run
    full = run(store, "adafuse", input="full", source="gt", out=tmp_path / "run_full",
               options={"checkpoint": str(out)})
    assert full["label"] == "Adafuse" and full["input_type"] == "Full"
    assert full["mpjpe_abs_mm"]["all"] < 40.0  # 32-px heatmaps: about 20 image px per heatmap px
    assert full["model"]["params"] == count_parameters(ViewWeightNet(CPU_WIDTHS))
    slerp = run(store, "adafuse", input="sync", interval=1, source="gt", out=tmp_path / "run_slerp",
                options={"checkpoint": str(out), "interp": "slerp"})
    assert slerp["input_type"] == "Interp" and np.isfinite(slerp["mpjpe_mm"]["all"])

    s = open_store(store)
    seq = s.sequence(s.sequence_names(split="test")[0])
    method = get_method("adafuse", checkpoint=str(out), interp="slerp")
    sync = make_schedule("sync", seq.n_frames, 4)
    every = method.predict(seq, "gt", sync)
    pick = np.arange(1, len(sync.output_frames), 5)
    subset = method.predict(seq, "gt", sync, frames=sync.output_frames[pick])  # what --eval-stride asks
    np.testing.assert_allclose(subset, every[pick], atol=1e-3)
    mcc = tmp_path / "mcc"  # AdaFuse+MCC: the same keyframes, filled by a (barely) trained interp-mcc
    train_method("interp-mcc", str(store), mcc, quiet=True, max_steps=2, batch_size=8,
                 options={"interval": 1, "width": 8, "frame_stride": 4})
    with_mcc = get_method("adafuse", checkpoint=str(out), interp="mcc", mcc_checkpoint=str(mcc)).predict(
        seq, "gt", sync, frames=sync.output_frames[pick])
    on_key = sync.output_frames[pick] % 4 == 0
    assert on_key.any() and np.isfinite(with_mcc).all()
    np.testing.assert_allclose(with_mcc[on_key], every[pick][on_key], atol=1e-3)
    with pytest.raises(DwbenchError, match="train_input"):  # a synchronous checkpoint for interleaved input
        get_method("adafuse", checkpoint=str(out)).predict(seq, "gt", make_schedule("interleaved", 40, 4))
    with pytest.raises(DwbenchError, match="mcc_checkpoint"):
        get_method("adafuse", checkpoint=str(out), interp="mcc").predict(seq, "gt", make_schedule("sync", 40, 4))


def test_sparse_checkpoint_with_mse_loss_serves_sparse_input(store, tmp_path):
    out = tmp_path / "sparse"
    rec = train_method("adafuse", str(store), out, quiet=True, max_steps=1, batch_size=4, seed=0,
                       options={"input": "sparse", "interval": 2, "frame_stride": 16, "val_frames": 2,
                                "width": "4,4,4,4", "loss": "mse"})
    assert rec["config"]["loss"] == "mse" and rec["config"]["interval"] == 2
    assert rec["train_config"]["lr"] == 1e-4  # the paper's AdaFuse setting
    from dwbench.runner import run
    m = run(store, "adafuse", input="sparse", interval=2, source="gt", out=tmp_path / "run",
            options={"checkpoint": str(out)})
    assert m["input_type"] == "Sparse" and np.isfinite(m["mpjpe_mm"]["all"])
    s = open_store(store)
    seq = s.sequence(s.sequence_names(split="test")[0])
    with pytest.raises(DwbenchError, match="interval"):
        get_method("adafuse", checkpoint=str(out)).predict(seq, "gt", make_schedule("interleaved", 40, 4, interval=3))


def test_a_nonuniform_window_needs_a_model_trained_on_it(store, tmp_path):
    """A uniform sparse model does not silently serve a non-uniform schedule (its interval is 1 too), and a
    window-trained one serves only its window; the training's items come from the non-uniform schedule."""
    s = open_store(store)
    seq = s.sequence(s.sequence_names(split="test")[0])
    common = {"input": "sparse", "frame_stride": 16, "val_frames": 2, "width": "4,4,4,4"}
    task = make_train_task("adafuse", str(store), window=6, seed=3, **common)
    assert task.config()["window"] == 6 and task.config()["seed"] == 3
    sched = task._schedule(s.sequence(task.names[0]))
    assert sched.kind == "nonuniform" and sched.window == 6
    # each item's view frames are the latest captures of that non-uniform schedule
    rows = task.items[task.items[:, 0] == 0]
    assert np.array_equal(rows[:, 2:], latest_capture_frames(sched, rows[:, 1]))
    assert "window" not in make_train_task("adafuse", str(store), **common).config()  # uniform: as before
    uniform = tmp_path / "uniform"
    train_method("adafuse", str(store), uniform, quiet=True, max_steps=1, batch_size=4, seed=0, options=common)
    window6 = tmp_path / "w6"
    train_method("adafuse", str(store), window6, quiet=True, max_steps=1, batch_size=4, seed=0,
                 options={**common, "window": 6})
    nonuniform = make_schedule("nonuniform", 40, 4, window=6)
    with pytest.raises(DwbenchError, match="window"):
        get_method("adafuse", checkpoint=str(uniform)).predict(seq, "gt", nonuniform)
    with pytest.raises(DwbenchError, match="window"):
        get_method("adafuse", checkpoint=str(window6)).predict(seq, "gt", make_schedule("nonuniform", 40, 4,
                                                                                       window=8))
    with pytest.raises(DwbenchError, match="window"):
        get_method("adafuse", checkpoint=str(window6)).predict(seq, "gt", make_schedule("interleaved", 40, 4))
    assert np.isfinite(get_method("adafuse", checkpoint=str(window6)).predict(seq, "gt", nonuniform)).all()
    with pytest.raises(DwbenchError, match="window"):
        make_train_task("adafuse", str(store), input="full", window=6)


def test_validation_is_root_relative_like_the_runs(store, monkeypatch):
    """val_mpjpe_mm is metrics.json's (root-relative) MPJPE: a prediction off by a pure translation scores 0 there
    and the translation's length as val_abs_mpjpe_mm."""
    import dwbench.methods.adafuse as ada

    task = make_train_task("adafuse", str(store), frame_stride=16, val_frames=4, width="4,4,4,4")
    s = open_store(store)
    gts = iter([np.asarray(s.sequence(name).gt3d, dtype=np.float64)[frames] for name, frames, _ in task.val])
    monkeypatch.setattr(ada, "triangulate_fused", lambda x, fused: next(gts) + np.array([30.0, -40.0, 0.0]))
    m = task.validate(task.build_model().eval())
    assert m["val_mpjpe_mm"] == pytest.approx(0.0, abs=1e-9)
    assert m["val_abs_mpjpe_mm"] == pytest.approx(50.0)


def test_heatmaps_are_required(tmp_path):
    path = make_store(tmp_path / "noheat.h5", n_train=1, n_test=1, n_frames=40, heatmaps=False)
    with pytest.raises(DwbenchError, match="heatmaps"):
        make_train_task("adafuse", str(path))
    with pytest.raises(DwbenchError, match="loss"):
        make_train_task("adafuse", str(path), loss="l2")


def test_cli_train_then_resume(store, tmp_path):
    from click.testing import CliRunner

    from dwbench.cli import cli
    args = ["train", "--method", "adafuse", "--store", str(store), "--max-steps", "2", "--batch-size", "2",
            "--width", "4,4,4,4", "--loss", "smooth2d", "--option", "frame_stride=25", "--option", "val_frames=2",
            "--quiet", "--out", str(tmp_path / "cli")]
    res = CliRunner().invoke(cli, args)
    assert res.exit_code == 0, res.output
    assert "trained adafuse: 2 steps" in res.output
    assert (tmp_path / "cli" / "model.pt").exists()
    res = CliRunner().invoke(cli, args)  # resumes: nothing left to do, same record
    assert res.exit_code == 0 and "2 steps" in res.output
    res = CliRunner().invoke(cli, args[:-1] + [str(tmp_path / "other")] + ["--option", "depth=3"])
    assert res.exit_code == 2 and "no option 'depth'" in res.output
