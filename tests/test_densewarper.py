"""The densewarper method: groups, streaming == batch, ablations, training, checkpoint refusal."""

from __future__ import annotations

import json
import shutil

import numpy as np
import pytest
import torch

from dwbench.data.prepare import prepare_sample
from dwbench.data.store import open_store
from dwbench.errors import DwbenchError
from dwbench.methods import get_method, train_method
from dwbench.methods.densewarper import kernel
from dwbench.methods.densewarper.groups import schedule_groups
from dwbench.runner import run
from dwbench.schedule import make_schedule

SB = "synthetic:sb-like"


@pytest.fixture(scope="module")
def store(tmp_path_factory):
    return prepare_sample(tmp_path_factory.mktemp("dw") / "s.h5", sources=["gt", SB], max_frames=48, quiet=True)


@pytest.fixture(scope="module")
def store120(tmp_path_factory):
    # 48-frame clips hold one group at interval 12: windows of 12 and interval 12 need longer clips
    return prepare_sample(tmp_path_factory.mktemp("dwk") / "s.h5", sources=[SB], max_frames=120, quiet=True)


@pytest.fixture(scope="module")
def trained(store, tmp_path_factory):
    out = tmp_path_factory.mktemp("dwtrain") / "t"
    train_method("densewarper", store, out, quiet=True, max_steps=2, batch_size=2,
                 options={"source": SB, "input": "sparse", "interval": 1, "group_stride": 4, "val_stride": 8,
                          "max_val_sequences": 1, "channels": 8, "blocks": 1})
    return out / "model.pt"


def test_groups_are_time_ordered_and_cover_the_captures():
    for kind, kw in (("interleaved", {"interval": 2}), ("nonuniform", {"window": 6, "seed": 3})):
        s = make_schedule(kind, 60, 4, **kw)
        for grouping in ("block", "sliding"):
            groups = schedule_groups(s, grouping)
            assert groups
            for g in groups:
                assert (np.diff(g.frames) > 0).all() and sorted(g.views) == [0, 1, 2, 3]
        block = schedule_groups(s, "block")
        if kind == "interleaved":  # the paper's groups: rank == view, frames t0 + (M i + j) K
            assert all((g.views == np.arange(4)).all() for g in block)
            assert [int(f) for f in block[1].frames] == [8, 10, 12, 14]
        sliding = schedule_groups(s, "sliding")
        # each sliding group outputs its newest capture, i.e. every capture once all views have captured
        assert [int(g.frames[-1]) for g in sliding] == [int(c["frame"]) for c in s.captures][3:]


def test_untrained_warper_returns_its_input(store):
    # zero offsets and identity deform weights: an untrained Warper returns the heatmap it warps, so "full"
    # equals ablation "fusion" when it warps the fused map (default) and "none" when it warps the own heatmap
    from dwbench.methods.densewarper.method import CPU_ARCH
    from dwbench.methods.densewarper.model import DenseWarperModel

    with open_store(store) as st:
        seq = st.sequence(st.sequence_names(split="test")[0])
        s = make_schedule("interleaved", seq.n_frames, 4, interval=1)
        ref = {ab: get_method("densewarper", ablation=ab).predict(seq, SB, s) for ab in ("none", "fusion")}
        assert np.abs(ref["none"] - ref["fusion"]).max() > 1.0
        for warp_input, same_as in (("fused", "fusion"), ("own", "none")):
            m = get_method("densewarper", ablation="fusion")
            m._model = DenseWarperModel(n_joints=17, heatmap_size=64, ablation="full", warp_input=warp_input,
                                        **CPU_ARCH).eval()
            assert np.abs(m.predict(seq, SB, s) - ref[same_as]).max() < 1e-3, warp_input


def test_slots_skip_only_the_warps_nobody_reads():
    from dwbench.methods.densewarper.model import DenseWarperModel

    torch.manual_seed(0)
    model = DenseWarperModel(n_joints=3, heatmap_size=16, channels=4, blocks=1, offset_stride=2).eval()
    for w in model.warpers:  # non-zero offsets, so that a skipped warp would show
        for conv in w.offset_convs:
            torch.nn.init.normal_(conv.weight, std=0.05)
    h = torch.rand(2, 4, 3, 16, 16)
    fused = torch.rand(2, 4, 4, 3, 16, 16)
    with torch.no_grad():
        full = model(h, fused)
        one = model(h, fused, slots=[2])
    assert torch.equal(one[:, :, 2], full[:, :, 2])
    assert not torch.allclose(full[:, 0, 1], h[:, 0])
    for n in (0, 1, 3):
        for v in range(4):
            assert torch.equal(one[:, v, n], h[:, v])  # left replicated, its Warper never ran


def test_stream_equals_batch_sliding(store, trained):
    with open_store(store) as st:
        seq = st.sequence(st.sequence_names(split="test")[0])
        s = make_schedule("interleaved", seq.n_frames, 4, interval=1)
        batch = get_method("densewarper", checkpoint=str(trained), grouping="sliding").predict(seq, SB, s)
        block = get_method("densewarper", checkpoint=str(trained)).predict(seq, SB, s)
        m = get_method("densewarper", checkpoint=str(trained), stream=True)
        streamed = m.predict(seq, SB, s)
        d = m.describe()
    np.testing.assert_allclose(streamed, batch, atol=1e-3)  # mm; batched convolutions round differently
    # the first 3 captures come from the first block group; later ones differ from block groups (causal)
    # (the same float32 rounding: a batch of 1 and of B take different convolution kernels on some CPUs)
    np.testing.assert_allclose(batch[:3], block[:3], atol=1e-3)
    assert np.abs(batch[4:] - block[4:]).max() > 0.01
    assert d["latency_ms"] > 0 and d["latency_p95_ms"] >= d["latency_ms"] and d["poses_per_second"] > 0
    assert m.label == "DenseWarper (streaming)"  # its own row beside the batch one in the efficiency table


def test_run_writes_model_cost_and_ablation(store, trained, tmp_path):
    # a few groups per clip are enough for what is checked here (the cost and provenance fields, not a number)
    m = run(store, "densewarper", input="sparse", interval=1, source=SB, out=tmp_path / "r", eval_stride=8,
            options={"checkpoint": str(trained)})
    assert m["model"]["params"] > 0 and m["model"]["flops_per_group"] > 0 and m["ablation"] == "full"
    assert m["model"]["warp_kernel"] == kernel.status()  # which code warped, the compiled kernel or PyTorch's
    saved = json.loads((tmp_path / "r" / "metrics.json").read_text())
    assert saved["mpjpe_mm"]["avg"] == pytest.approx(m["mpjpe_mm"]["avg"])
    # the checkpoint is an input of the run: hashed into its provenance, its training folder recorded
    from dwbench.provenance import file_hash
    assert saved["provenance"]["inputs"][str(trained)] == file_hash(trained)
    assert saved["train_dir"] == str(trained.parent.resolve())
    # a training stopped before its end: the folder holds only checkpoint.pt, which the run reads and records
    stopped = tmp_path / "stopped"
    stopped.mkdir()
    shutil.copy(trained, stopped / "checkpoint.pt")
    run(store, "densewarper", input="sparse", interval=1, source=SB, out=tmp_path / "s", eval_stride=64,
        options={"checkpoint": str(stopped)})
    saved = json.loads((tmp_path / "s" / "metrics.json").read_text())
    assert saved["provenance"]["inputs"][str(stopped / "checkpoint.pt")] == file_hash(trained)
    assert saved["train_dir"] == str(stopped.resolve())
    f = run(store, "densewarper", input="sparse", interval=1, source=SB, out=tmp_path / "f", eval_stride=8,
            options={"ablation": "fusion"})
    assert f["ablation"] == "fusion" and f["model"]["params"] == 0


def test_checkpoint_for_another_schedule_is_refused(store, trained, tmp_path):
    with pytest.raises(DwbenchError, match="interval"):
        run(store, "densewarper", input="sparse", interval=2, source=SB, out=tmp_path / "r",
            options={"checkpoint": str(trained)})
    assert not (tmp_path / "r").exists()
    # full input is for the Full references (ablation none / fusion); a trained Warper has nothing to warp
    with pytest.raises(DwbenchError, match="needs no warping"):
        run(store, "densewarper", input="full", source=SB, out=tmp_path / "r2", options={"checkpoint": str(trained)})
    assert not (tmp_path / "r2").exists()


def test_training_is_deterministic_and_resumable(store, tmp_path):
    opts = {"source": SB, "input": "sparse", "interval": 1, "group_stride": 4, "val_stride": 8,
            "max_val_sequences": 1, "channels": 8, "blocks": 1}
    a = train_method("densewarper", store, tmp_path / "a", quiet=True, max_steps=2, batch_size=2, options=opts)
    b = train_method("densewarper", store, tmp_path / "b", quiet=True, max_steps=2, batch_size=2, options=opts)
    for k in a["state_dict"]:
        assert torch.equal(a["state_dict"][k], b["state_dict"][k]), k
    assert a["config"]["interval"] == 1 and a["config"]["arch"]["channels"] == 8
    assert np.isfinite(a["log"][-1]["val_mpjpe_mm"])


@pytest.mark.parametrize("fusion", ["paper", "official"])
def test_cached_training_items_are_what_would_be_recomputed(store, fusion):
    """The in-memory item cache changes nothing: the same batches bit for bit (the paper fusion's items are kept
    as one map per view broadcast over the frames, the official fusion's whole)."""
    from dwbench.methods.densewarper.method import DenseWarperTask

    opts = {"source": SB, "interval": 1, "group_stride": 4, "fusion": fusion}
    cached, fresh = DenseWarperTask(store, **opts), DenseWarperTask(store, cache_mb=0, **opts)
    idx = np.array([2, 0, 1])
    first, again, recomputed = cached.batch(idx), cached.batch(idx), fresh.batch(idx)
    assert cached._cache and not fresh._cache
    for a, b, c in zip(first, again, recomputed):
        assert torch.equal(a, b) and torch.equal(a, c)


def test_training_with_the_cache_gives_the_same_weights(store, tmp_path):
    """The same trained weights with the cache off and with it on over two epochs (the second reads every item
    from the cache); the paper fusion's broadcast items are the cache's special case."""
    train = {"source": SB, "input": "sparse", "interval": 1, "group_stride": 45, "val_stride": 64,
             "max_val_sequences": 1, "channels": 4, "blocks": 1, "fusion": "paper"}
    runs = [train_method("densewarper", store, tmp_path / str(mb), quiet=True, epochs=2, batch_size=2,
                         options={**train, "cache_mb": mb}) for mb in (0, 4096)]
    for k in runs[0]["state_dict"]:
        assert torch.equal(runs[0]["state_dict"][k], runs[1]["state_dict"][k]), k
    assert runs[0]["config"] == runs[1]["config"]  # the cache is not a training option


@pytest.mark.parametrize("interval", [1, 6])
def test_validation_scores_the_groups_a_strided_run_scores(store120, interval):
    """Validation at ``val_stride`` N reads exactly the frames ``--eval-stride N`` scores (one rule), and its
    rule and numbers are in the training config (a checkpoint validated otherwise is not resumed)."""
    from dwbench.methods.densewarper.groups import output_frames_of
    from dwbench.methods.densewarper.method import VALIDATION_RULE, DenseWarperTask
    from dwbench.schedule import scored_mask

    task = DenseWarperTask(store120, source=SB, interval=interval, val_stride=4, max_val_sequences=2)
    for name in task.val_names:
        sched = task._schedule_for(task.sequence(name))
        expected = sched.output_frames[scored_mask(sched, 4)]
        np.testing.assert_array_equal(np.sort(output_frames_of(task.val_groups(name))), expected)
    assert task.config()["validation"] == {"rule": VALIDATION_RULE, "stride": 4, "max_sequences": 2}


@pytest.mark.parametrize("schedule", [{"interval": 6}, {"interval": 12}, {"window": 6}, {"window": 10},
                                      {"window": 12}], ids=lambda s: "-".join(f"{k}{v}" for k, v in s.items()))
def test_other_intervals_and_windows_train_and_run(tmp_path_factory, store120, schedule):
    store = store120
    out = tmp_path_factory.mktemp("dwk_train") / "t"
    train_method("densewarper", store, out, quiet=True, max_steps=1, batch_size=2,
                 options={"source": SB, "input": "sparse", "group_stride": 1, "val_stride": 64,
                          "max_val_sequences": 1, "channels": 4, "blocks": 1, **schedule})
    m = run(store, "densewarper", input="sparse", source=SB, out=tmp_path_factory.mktemp("dwk_run") / "r",
            eval_stride=16, options={"checkpoint": str(out / "model.pt")}, interval=schedule.get("interval", 1),
            window=schedule.get("window"))
    assert np.isfinite(m["mpjpe_mm"]["avg"])
    assert m["schedule"]["kind"] == ("nonuniform" if "window" in schedule else "interleaved")
