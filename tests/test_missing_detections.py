"""Missed detections (confidence 0, or NaN keypoints): every method leaves them out or bridges them, never reads
their placeholder position; a joint fewer than 2 views saw is NaN in the predictions, counted and not scored.

The store is the embedded sample's S9 Walking (48 frames, its 4 real cameras) with sources of the exact projected
2D: ``clean`` (every joint seen), ``gappy`` (gaps in one view, in two views and a view missing for a whole group,
with bogus positions inside and far outside the crop, and NaN keypoints), ``blind_joint`` (the last joint seen
by view 0 only) and ``blind_frames`` (frames 16-23 seen by view 0 only).
"""

from __future__ import annotations

import json

import h5py
import numpy as np
import pytest
import torch

from dwbench.data.heatmaps import soft_argmax_windowed
from dwbench.data.prepare import build_store, gt_keypoints
from dwbench.data.sample import sample_sequences
from dwbench.data.sequence import Source2D
from dwbench.data.store import open_store
from dwbench.geometry.triangulation import triangulate_cameras
from dwbench.methods import get_method
from dwbench.methods.observations import capture_keypoints, views_at_frames
from dwbench.schedule import make_schedule

T = 48
V, J = 4, 17
KINDS = {"full": "full", "sparse": "interleaved", "sync": "sync"}


def _gaps() -> tuple[np.ndarray, np.ndarray]:
    """(V, T, J) masks of the ``gappy`` source: where it misses, and where the miss is a NaN keypoint."""
    gaps = np.zeros((V, T, J), bool)
    gaps[1, 10:18] = True                   # one view
    gaps[2:4, 24:30] = True                 # two views at once
    gaps[0, 32:40] = True                   # view 0 missing for the whole group 4 of interval 2 (frames 32-39)
    gaps[3, 4:8, 5:9] = True                # some joints of one view
    nan = np.zeros_like(gaps)
    nan[3, 24:30] = True
    return gaps, nan


GAP_FRAMES = np.flatnonzero(_gaps()[0].any(axis=(0, 2)))


@pytest.fixture(scope="module")
def store(tmp_path_factory):
    seq = next(s for s in sample_sequences(max_frames=T, subjects=["S9"]) if s.action == "Walking")
    gt2d = gt_keypoints(seq)
    ones = np.ones((V, T, J), np.float32)

    def source(miss, placeholder, nan=None):
        kp, cf = gt2d.copy(), ones.copy()
        kp[miss], cf[miss] = placeholder[miss], 0.0
        if nan is not None:              # a NaN keypoint is a miss whatever its confidence says
            kp[nan], cf[nan] = np.nan, 1.0
        return Source2D(kp, cf, attrs={"kind": "given"})

    gaps, nan = _gaps()
    # bogus positions: 80 px off (inside the crop: a Gaussian rendered there would be read) and 5000 px off
    bogus = gt2d + np.where(np.arange(V)[:, None, None, None] == 0, 5000.0, 80.0).astype(np.float32)
    blind_joint = np.zeros((V, T, J), bool)
    blind_joint[1:, :, J - 1] = True
    blind_frames = np.zeros((V, T, J), bool)
    blind_frames[1:, 16:24] = True
    seq.sources = {"clean": Source2D(gt2d.copy(), ones.copy(), attrs={"kind": "given"}),
                   "gappy": source(gaps, bogus, nan), "blind_joint": source(blind_joint, bogus),
                   "blind_frames": source(blind_frames, bogus)}
    path = build_store([seq], tmp_path_factory.mktemp("missing") / "s.h5", dataset="sample",
                       sources=list(seq.sources), heatmaps="params", quiet=True)
    with open_store(path) as st:
        yield path, st.sequence(st.sequence_names()[0])


def _predict(seq, method, options, inp, interval, source):
    sched = make_schedule(KINDS[inp], T, V, interval=interval)
    return sched, np.asarray(get_method(method, **options).predict(seq, source, sched), dtype=np.float64)


def _mpjpe_at(pred, seq, frames, sel):
    return float(np.linalg.norm(pred[sel] - seq.gt3d[frames[sel]], axis=-1).mean())


# -- the store: NaN in, confidence 0 with a finite placeholder out; no Gaussian for a joint not seen -----------

def test_nan_keypoints_are_stored_as_confidence_0_at_a_finite_placeholder(store):
    _, seq = store
    kp, cf = seq.keypoints("gappy")
    gaps, nan = _gaps()
    assert np.isfinite(kp).all()
    assert (cf[gaps | nan] == 0).all() and (cf[~(gaps | nan)] == 1).all()
    assert (kp[nan] == 0).all()                                    # (0, 0) px, COCO's unlabelled keypoint
    src = Source2D(np.full((1, 2, 1, 2), np.nan, np.float32), np.ones((1, 2, 1), np.float32))
    assert src.confidence.tolist() == [[[0.0], [0.0]]] and (src.keypoints == 0).all()


def test_a_foreign_store_with_nan_keypoints_reads_them_as_not_seen(store, tmp_path):
    import shutil

    path, _ = store
    copy = tmp_path / "foreign.h5"
    shutil.copy(path, copy)
    with h5py.File(copy, "r+") as f:
        name = next(iter(f["sequences/S9"]))
        ds = f[f"sequences/S9/{name}/sources/clean/keypoints"]
        kp = ds[()]
        kp[2, 5, 3] = np.nan
        ds[...] = kp
    with open_store(copy) as st:
        kp, cf = st.sequence(st.sequence_names()[0]).keypoints("clean")
    assert np.isfinite(kp).all() and cf[2, 5, 3] == 0 and (cf > 0).sum() == V * T * J - 1


def test_the_heatmap_of_a_joint_not_seen_is_empty(store, tmp_path):
    import shutil

    path, seq = store
    gaps, nan = _gaps()
    views, frames = np.array([1, 1, 3, 0, 2, 3]), np.array([12, 20, 26, 35, 26, 5])
    hm = seq.heatmaps_at("gappy", views, frames)                    # (6, J, H, W)
    miss = (gaps | nan)[views, frames]                              # (6, J)
    assert (hm[miss] == 0).all()
    assert (hm[~miss].reshape(int((~miss).sum()), -1).max(-1) > 0.5).all()
    clean = seq.heatmaps_at("clean", views, frames)
    np.testing.assert_array_equal(hm[~miss], clean[~miss])
    # the file itself: no mode amplitude for a joint not seen (what a reader without dwbench renders)
    with h5py.File(path, "r") as f:
        params = f[f"sequences/{seq.name}/sources/gappy/heatmap_params"][()]
    assert (params[gaps | nan][..., 3] == 0).all() and (params[~(gaps | nan)][:, 0, 3] == 1).all()
    # a store written with a Gaussian at the placeholder still reads an empty map for confidence 0
    copy = tmp_path / "old.h5"
    shutil.copy(path, copy)
    with h5py.File(copy, "r+") as f:
        ds = f[f"sequences/{seq.name}/sources/gappy/heatmap_params"]
        p = ds[()]
        p[..., 0, 3] = 1.0
        ds[...] = p
    with open_store(copy) as st:
        old = st.sequence(seq.name).heatmaps_at("gappy", views, frames)
    assert (old[miss] == 0).all() and (old[~miss] == hm[~miss]).all()


def test_an_empty_map_decodes_to_confidence_0_at_a_finite_placeholder():
    hm = torch.zeros(2, 3, 64, 64)
    hm[0, 1, 30, 20] = 1.0
    coords, peak = soft_argmax_windowed(hm)
    assert torch.isfinite(coords).all()
    assert peak[0, 1] == 1.0 and (peak.flatten()[[0, 2, 3, 4, 5]] == 0).all()
    assert torch.allclose(coords[0, 1], torch.tensor([20.0, 30.0]))


# -- geometry and observations --------------------------------------------------------------------------------

def test_triangulation_leaves_out_a_view_of_weight_0_wherever_its_pixels_are(store):
    _, seq = store
    uv = gt_keypoints(seq)[:, :5].astype(np.float64)                  # (V, 5, J, 2)
    w = np.ones(uv.shape[:-1])
    w[2] = 0.0
    bogus = uv.copy()
    bogus[2] = 1e7
    X = triangulate_cameras(seq.cameras, bogus, w)
    three = [c for i, c in enumerate(seq.cameras) if i != 2]
    np.testing.assert_allclose(X, triangulate_cameras(three, uv[[0, 1, 3]]), atol=1e-6)
    w[1:] = 0.0
    assert np.isnan(triangulate_cameras(seq.cameras, bogus, w)).all()       # one view: no point


def test_a_jittered_capture_next_to_a_missed_frame_takes_the_frame_that_saw_it():
    sched = make_schedule("interleaved", 40, 2, interval=2, jitter_ms=8.0, seed=1)
    kp = np.arange(2 * 40, dtype=np.float32).reshape(2, 40, 1, 1).repeat(2, axis=-1) * 10.0
    cf = np.ones((2, 40, 1), np.float32)
    cf[:, 1::2] = 0.0                                               # odd frames missed
    kp[:, 1::2] = 1e6
    uv, conf = capture_keypoints(kp, cf, sched)
    caps = sched.captures
    pos = caps["time_ms"] * sched.fps / 1000.0
    f0 = np.clip(np.floor(pos).astype(int), 0, 39)
    f1 = np.minimum(f0 + 1, 39)
    a = np.clip(pos - f0, 0.0, 1.0)
    v = caps["view"]
    from_f0, from_f1 = f0 % 2 == 0, (f0 % 2 == 1) & (f1 % 2 == 0) & (a > 0)
    assert from_f0.sum() > 5 and from_f1.sum() > 5                  # both cases happen under this jitter
    np.testing.assert_array_equal(uv[from_f0, 0], kp[v[from_f0], f0[from_f0], 0])
    np.testing.assert_array_equal(uv[from_f1, 0], kp[v[from_f1], f1[from_f1], 0])
    assert (conf[from_f0 | from_f1] == 1).all() and (conf[~(from_f0 | from_f1)] == 0).all()


def test_views_at_frames_bridges_a_missed_capture_from_the_views_nearest_captures_that_saw_it():
    sched = make_schedule("full", 10, 3)                           # every view at every frame
    uv = np.zeros((30, 1, 2))
    caps = sched.captures
    uv[:, 0, :] = (caps["frame"] * 10.0 + caps["view"])[:, None]
    conf = np.ones((30, 1))
    missed = (caps["view"] == 0) & (caps["frame"] >= 3) & (caps["frame"] <= 5)
    conf[missed], uv[missed] = 0.0, 1e6
    frames = np.arange(10)
    # views 1 and 2 saw every frame: the missed view is left out, not bridged
    u, c = views_at_frames(sched, uv, conf, frames, "hold")
    assert (c[0, 3:6] == 0).all() and (c[0, [2, 6]] == 1).all() and (c[1:] == 1).all()
    for fill, expect in (("hold", [20.0, 20.0, 20.0]), ("linear", [30.0, 40.0, 50.0])):
        u, c = views_at_frames(sched, uv, conf, frames, fill, bridge="always")
        assert (c[0] == 1).all()
        np.testing.assert_allclose(u[0, 3:6, 0, 0], expect)
        np.testing.assert_allclose(u[1, :, 0, 0], frames * 10.0 + 1)
    # view 1 misses too: fewer than 2 views saw the joint there, so the gaps are bridged
    conf2, uv2 = conf.copy(), uv.copy()
    m1 = (caps["view"] == 1) & (caps["frame"] == 4)
    conf2[m1], uv2[m1] = 0.0, 1e6
    u, c = views_at_frames(sched, uv2, conf2, frames, "hold")
    assert (c[:, 4] == 1).all() and u[0, 4, 0, 0] == 20.0 and u[1, 4, 0, 0] == 31.0
    assert c[0, 3] == 0 and c[0, 5] == 0                           # elsewhere views 1 and 2 suffice


# -- every method: near the gap-free poses where >= 2 views saw a joint, NaN where not --------------------------

CASES = [
    ("triangulate", {}, "full", 1),
    ("triangulate", {"weighted": False}, "full", 1),
    ("triangulate", {}, "sparse", 2),
    ("triangulate", {"fill": "linear"}, "sparse", 2),
    ("triangulate", {"fill": "linear", "weighted": False}, "sparse", 2),
    ("interp-slerp", {}, "sync", 2),
    ("interp-linear", {"weighted": False}, "sync", 2),
    ("densewarper", {"ablation": "none"}, "sparse", 1),
    ("densewarper", {"ablation": "fusion"}, "sparse", 1),
    ("densewarper", {"ablation": "fusion", "fusion": "official"}, "sparse", 1),
    ("densewarper", {"ablation": "none"}, "full", 1),
]


@pytest.mark.parametrize("method,options,inp,interval", CASES)
def test_gaps_seen_by_two_views_or_more_give_poses_near_the_gap_free_ones(store, method, options, inp, interval,
                                                                         one_torch_thread):
    _, seq = store
    sched, clean = _predict(seq, method, options, inp, interval, "clean")
    _, gappy = _predict(seq, method, options, inp, interval, "gappy")
    assert np.isfinite(gappy).all()
    sel = np.isin(sched.output_frames, GAP_FRAMES)
    # reading a placeholder costs hundreds of mm (80 px off in the crop: 245 mm for densewarper); a view fewer
    # costs a few
    assert _mpjpe_at(gappy, seq, sched.output_frames, sel) < _mpjpe_at(clean, seq, sched.output_frames, sel) + 5.0
    after = sched.output_frames >= 42                               # past every gap: the same poses, bit for bit
    np.testing.assert_array_equal(gappy[after], clean[after])


@pytest.mark.parametrize("method,options,inp,interval", CASES)
def test_a_joint_seen_by_one_view_only_is_nan_and_nothing_else_is(store, method, options, inp, interval,
                                                                 one_torch_thread):
    _, seq = store
    _, pred = _predict(seq, method, options, inp, interval, "blind_joint")
    assert np.isnan(pred[:, J - 1]).all()
    assert np.isfinite(pred[:, :J - 1]).all()


def test_densewarper_outputs_nan_poses_where_one_view_saw_the_group_and_bridging_methods_do_not(store):
    _, seq = store
    sched, pred = _predict(seq, "densewarper", {"ablation": "none"}, "sparse", 1, "blind_frames")
    nan = np.isnan(pred).any(axis=-1)
    blind = (sched.output_frames >= 16) & (sched.output_frames < 24)    # groups 4 and 5 of 4 frames
    assert nan[blind].all() and not nan[~blind].any()
    for method, inp, interval in (("triangulate", "sparse", 2), ("interp-slerp", "sync", 2)):
        sched, pred = _predict(seq, method, {}, inp, interval, "blind_frames")
        assert np.isfinite(pred).all()
        gt = seq.gt3d[sched.output_frames]
        assert np.linalg.norm(pred - gt, axis=-1).mean() < 60.0


def _untrained_adafuse(seq, **options):
    from dwbench.methods.adafuse import build_net

    torch.manual_seed(0)
    m = get_method("adafuse", checkpoint="untrained", **options)
    m._net = build_net({"widths": "cpu"}).eval()
    m._config = {"confidence": "own", "heatmap_size": seq.heatmap_size("clean"), "n_views": V, "n_joints": J}
    return m


@pytest.mark.parametrize("inp,interval", [("full", 1), ("sparse", 2)])
def test_adafuse_leaves_out_an_empty_heatmap(store, inp, interval, one_torch_thread):
    _, seq = store
    sched = make_schedule(KINDS[inp], T, V, interval=interval)
    frames = np.array([6, 12, 26, 34, 44])             # (the epipolar warps cost ~0.2 s a frame: a few of them)
    out = {s: _untrained_adafuse(seq).predict(seq, s, sched, frames) for s in ("clean", "gappy", "blind_joint")}
    sel = np.isin(frames, GAP_FRAMES)
    assert np.isfinite(out["gappy"]).all()
    assert _mpjpe_at(out["gappy"], seq, frames, sel) < _mpjpe_at(out["clean"], seq, frames, sel) + 5.0
    assert np.isnan(out["blind_joint"][:, J - 1]).all() and np.isfinite(out["blind_joint"][:, :J - 1]).all()


def test_mcc_keyframes_are_bridged_like_the_interpolation_baselines(store, one_torch_thread):
    from dwbench.methods.mcc import build_mcc

    _, seq = store
    sched = make_schedule("sync", T, V, interval=2)
    torch.manual_seed(0)
    m = get_method("interp-mcc", checkpoint="untrained")
    m._model = build_mcc({"n_joints": J, "root": 0, "window": 2, "width": 16, "layers": 1}).eval()
    m._key = (2, V, J)
    out = {s: m.predict(seq, s, sched) for s in ("clean", "gappy")}
    assert np.isfinite(out["gappy"]).all()
    # the gaps of the keyframes are seen by >= 2 views: the same keyframe poses, so the same output
    np.testing.assert_allclose(out["gappy"], out["clean"], atol=1e-3)


# -- the run: NaN flagged in predictions.h5, left out of the metrics, counted; the report still works ----------

def test_a_run_counts_and_leaves_out_the_poses_with_a_joint_not_estimated(store, tmp_path):
    from dwbench import runner
    from dwbench.report import build_table, render

    path, seq = store
    dw = runner.run(path, "densewarper", out=tmp_path / "dw", options={"ablation": "none"}, input="sparse",
                    interval=1, source="blind_frames")
    sched = make_schedule("interleaved", T, V, interval=1)
    blind = (sched.output_frames >= 16) & (sched.output_frames < 24)
    assert dw["excluded"] == {"poses": int(blind.sum()), "joints": int(blind.sum()) * J}
    assert dw["n_frames"] == int((~blind).sum())
    with h5py.File(tmp_path / "dw" / "predictions.h5", "r") as f:
        g = f[f"sequences/{seq.name}"]
        pred, gt = g["pred3d"][()], g["gt3d"][()]
    assert np.isnan(pred[blind]).all() and np.isfinite(pred[~blind]).all()
    p, g = pred[~blind].astype(np.float64), gt[~blind].astype(np.float64)
    expect = np.linalg.norm((p - p[:, :1]) - (g - g[:, :1]), axis=-1).mean()
    assert dw["mpjpe_mm"]["all"] == pytest.approx(float(expect), rel=1e-6)
    assert json.loads((tmp_path / "dw" / "metrics.json").read_text())["excluded"]["poses"] == int(blind.sum())

    # every pose has the joint that one view saw: all of them left out, every metric null, no crash
    tri = runner.run(path, "triangulate", out=tmp_path / "tri", input="sparse", interval=2, source="blind_joint")
    n_out = len(make_schedule("interleaved", T, V, interval=2).output_frames)
    assert tri["excluded"] == {"poses": n_out, "joints": n_out}
    assert tri["n_frames"] == 0 and tri["mpjpe_mm"] is None and tri["per_sequence_mpjpe_mm"][seq.name] is None

    clean = runner.run(path, "triangulate", out=tmp_path / "clean", input="sparse", interval=2, source="clean")
    assert clean["excluded"] == {"poses": 0, "joints": 0}
    for kind in ("per-action", "interval"):
        text = render(build_table([tmp_path / "dw", tmp_path / "tri", tmp_path / "clean"], kind), "markdown")
        assert "DenseWarper" in text and "Triangulate" in text


def test_the_cli_runs_and_reports_a_source_whose_every_pose_is_left_out(store, tmp_path):
    from click.testing import CliRunner

    from dwbench.cli import cli

    path, _ = store
    printed, outs = [], []
    for source, method, extra in (("blind_joint", "triangulate", []),
                                  ("blind_frames", "densewarper", ["--option", "ablation=none"])):
        out = tmp_path / method
        r = CliRunner().invoke(cli, ["run", "--store", str(path), "--method", method, "--input", "sparse",
                                     "--interval", "2", "--source", source, *extra, "--out", str(out), "--quiet"])
        assert r.exit_code == 0, r.output
        printed.append(r.output.strip().splitlines()[-1])
        outs.append(str(out))
    n_out = len(make_schedule("interleaved", T, V, interval=2).output_frames)
    assert f"no pose scored, all {n_out} have a joint fewer than 2 views saw" in printed[0]
    assert "4 left out: a joint fewer than 2 views saw" in printed[1]          # group 2 (frames 16-23)
    r = CliRunner().invoke(cli, ["report", *outs, "--format", "markdown"])
    assert r.exit_code == 0, r.output
    assert "DenseWarper" in r.output and "Triangulate" in r.output


def test_the_python_api_takes_nan_for_a_missed_detection(store):
    import dwbench

    _, seq = store
    kp, _ = seq.keypoints("clean")
    gappy = kp.copy()
    gappy[1, 10:18] = np.nan
    gappy[2, 12:14, :5] = np.nan
    out = {}
    for name, k in (("clean", kp), ("gappy", gappy)):
        # the crops come from the 2D given: a NaN's placeholder must not stretch them
        out[name] = dwbench.predict("densewarper", cameras=seq.cameras, keypoints=k, interval=1, ablation="none")
    frames = out["clean"].frames
    assert np.isfinite(out["gappy"].poses).all()
    sel = np.isin(frames, GAP_FRAMES)
    assert _mpjpe_at(out["gappy"].poses, seq, frames, sel) < _mpjpe_at(out["clean"].poses, seq, frames, sel) + 5.0


def test_densewarper_training_does_not_supervise_a_joint_its_capture_did_not_see():
    """The warped maps of a (rank, joint) whose captured map is empty get no gradient: inference leaves that rank
    out of the joint's DLT, so training must not pull those maps toward the target either."""
    import torch

    from dwbench.methods.densewarper.decode import loss_fn
    from dwbench.methods.densewarper.method import DenseWarperTask

    torch.manual_seed(0)
    B, M, Jn, H = 1, 4, 5, 16
    h = torch.rand(B, M, Jn, H, H)
    h[0, 1, 3] = 0.0                                   # rank 1 did not see joint 3
    refined = torch.rand(B, M, M, Jn, H, H, requires_grad=True)
    kp = torch.full((B, M, M, Jn, 2), 7.0)
    w = torch.ones(B, M, M, Jn)
    task = DenseWarperTask.__new__(DenseWarperTask)    # the loss needs only its 2D loss
    task._loss = loss_fn("l1", H)
    task.loss(lambda h_, fused_: refined, (h, h, kp, w)).backward()
    g = refined.grad.abs().sum(dim=(-2, -1))           # (B, M, M, J)
    off = ~torch.eye(M, dtype=torch.bool)
    assert (g[0, 1][off[1]][:, 3] == 0).all()          # rank 1's warps of joint 3: no gradient
    assert (g[0, 1][off[1]][:, 2] > 0).all() and (g[0, 2][off[2]][:, 3] > 0).all()   # the others are supervised
