"""DenseWarper learns what there is to learn: planted, known signals (fast versions of benchmarks/learnability.py).

* every temporal mode learns a displacement unique to it (a wiring defect shows as a wrong direction, a gradient
  defect as a ratio far under 1), and the check itself catches two Warpers swapped;
* a few training groups are fitted;
* a fixed heatmap bias per (view, joint) is taken back by the trained Warper.

32 px heatmaps and short clips keep each training to seconds on 2 cores; shifts are in heatmap px.
"""

from __future__ import annotations

import numpy as np
import pytest
import torch

from dwbench.data.prepare import prepare_sample
from dwbench.methods.densewarper.probes import (SB, BiasedSequence, ProbeTask, evaluate, fit, held_out_groups,
                                                learned_mode_shifts, mode_shift_targets, probe_bias, probe_overfit,
                                                view_joint_bias)


@pytest.fixture(scope="module")
def store(tmp_path_factory):
    return prepare_sample(tmp_path_factory.mktemp("probe") / "s.h5", sources=["gt", SB], max_frames=120,
                          heatmap_size=32, quiet=True, jobs=1)


def test_planted_signals_are_what_they_say():
    d = mode_shift_targets(4, 2.0)
    off = ~np.eye(4, dtype=bool)
    assert np.allclose(np.linalg.norm(d[off], axis=-1), 2.0) and not d[~off].any()
    unit = d[off] / 2.0
    assert (unit @ unit.T - np.eye(12)).max() < 0.87          # 12 distinct directions, 30 degrees apart
    b = view_joint_bias(4, 17, 0.5)
    assert b.shape == (4, 17, 2) and np.allclose(np.linalg.norm(b, axis=-1), 0.5)


def test_biased_heatmaps_are_the_stored_ones_moved(store):
    task = ProbeTask(store, source=SB, interval=1, cache_mb=0)
    seq = task.sequence(task.store.sequence_names(split="train")[0])
    shift = np.zeros((4, 17, 2), np.float32)
    shift[1, 5] = [1.0, 0.0]                                  # one joint of one view, one px to the right
    biased = BiasedSequence(seq, SB, shift)
    views, frames = np.array([0, 1, 1]), np.array([3, 3, 7])
    a, b = seq.heatmaps_at(SB, views, frames), biased.heatmaps_at(SB, views, frames)
    assert np.array_equal(a[0], b[0])                         # other views untouched
    assert np.array_equal(np.delete(a[1], 5, 0), np.delete(b[1], 5, 0))
    col = lambda h: (h.sum(0) * np.arange(h.shape[1])).sum() / h.sum()   # noqa: E731  (x centroid)
    assert col(b[1, 5]) - col(a[1, 5]) == pytest.approx(1.0, abs=0.05)
    assert np.array_equal(biased.heatmaps_at("gt", views, frames), seq.heatmaps_at("gt", views, frames))


def test_every_temporal_mode_learns_its_own_shift(store, tmp_path):
    planted = mode_shift_targets(4, 1.25)                      # 2.5 px of a 64 px map
    task = ProbeTask(store, source="gt", interval=1, loss_target="own-frame", target_shift=planted, cache_mb=512)
    held = held_out_groups(task, "train", 24)
    untrained = evaluate(task, task.build_model(), held)
    model, _ = fit(task, tmp_path / "t", steps=60, lr=3e-3)
    res = learned_mode_shifts(evaluate(task, model, held), untrained, planted)
    assert res["worst_cosine"] > 0.95, res
    assert 0.8 < res["worst_ratio"] and res["best_ratio"] < 1.15, res
    assert res["worst_residual_px"] < 0.3, res
    # the check sees a wiring defect: two modes' Warpers exchanged
    i, j = model.mode_index(0, 1), model.mode_index(2, 3)
    with torch.no_grad():
        wi, wj = ({k: v.clone() for k, v in model.warpers[n].state_dict().items()} for n in (i, j))
        model.warpers[i].load_state_dict(wj)
        model.warpers[j].load_state_dict(wi)
    swapped = learned_mode_shifts(evaluate(task, model, held), untrained, planted)
    assert swapped["modes"]["0->1"]["cosine"] < 0.5 and swapped["modes"]["2->3"]["cosine"] < 0.5
    assert swapped["modes"]["1->0"]["cosine"] > 0.95


def test_a_few_groups_are_fitted(store, tmp_path):
    r = probe_overfit(store, tmp_path, steps=40, n_groups=4, lr=3e-3, models=("cpu",))
    assert r["models"]["cpu"]["last_over_first"] < 0.5, r


def test_a_heatmap_bias_is_taken_back(store, tmp_path):
    r = probe_bias(store, tmp_path, steps=80, bias_px=0.5, n_eval=24, lr=3e-3)
    rows = r["rows"]
    assert rows["biased_fusion"]["mpjpe_mm"] > rows["clean_fusion"]["mpjpe_mm"] + 2.0, rows   # the bias costs
    assert r["recovered_fraction"] >= 0.5, r
    assert rows["biased_trained"]["err_2d_px"] < rows["biased_fusion"]["err_2d_px"], rows
