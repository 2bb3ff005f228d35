"""Strided scoring samples the whole clip: every method scores the same evenly spread groups, about the
same share of each clip's time at every interval."""

from __future__ import annotations

import numpy as np
import pytest

from dwbench.runner import run
from dwbench.schedule import make_schedule, scored_mask, strided_groups


def test_strided_groups_cover_the_whole_range():
    s = make_schedule("interleaved", 4000, 4)                         # 1000 groups of 4 frames
    assert strided_groups(s, 1).tolist() == list(range(1000))
    idx = strided_groups(s, 16)
    assert len(idx) == 63 and idx[0] < 16 and idx[-1] > 1000 - 16
    assert np.all(np.diff(idx) >= 15) and np.all(np.diff(idx) <= 16)
    assert strided_groups(make_schedule("interleaved", 12, 4), 128).tolist() == [1]   # the middle, not the first


@pytest.mark.parametrize("schedule, n_kept", [
    ({"kind": "interleaved", "interval": 1}, 188), ({"kind": "interleaved", "interval": 6}, 188),
    ({"kind": "interleaved", "interval": 12}, 188), ({"kind": "sync", "interval": 6}, 188),
    ({"kind": "full"}, 750), ({"kind": "nonuniform", "window": 10}, 188),
    ({"kind": "interleaved", "interval": 6, "output": "every-frame"}, 32)])
def test_about_one_frame_in_stride_is_scored_whatever_the_schedule(schedule, n_kept):
    """12,000 frames at stride 16: 750 output frames scored (188 groups of 4 captures, 750 single frames of full
    input, 32 groups of 24 frames when every frame is output)."""
    s = make_schedule(n_frames=12000, n_views=4, **schedule)
    kept = strided_groups(s, 16)
    assert len(kept) == n_kept
    groups = np.unique(s.output_groups)
    assert abs(scored_mask(s, 16).sum() - 12000 / 16) <= s.output_frames.size / len(groups)   # to one group
    step = len(groups) / n_kept
    assert kept[0] < step and kept[-1] > groups[-1] - step                # both ends of the clip
    assert strided_groups(make_schedule(n_frames=12000, n_views=4, **schedule), 10 ** 6).size == 1


def test_scored_groups_are_the_same_for_every_method_of_a_schedule():
    s = make_schedule("interleaved", 2000, 4, interval=6)
    m = scored_mask(s, 16)
    groups = np.unique(s.output_groups[m])
    all_groups = np.unique(s.output_groups)
    assert len(groups) == -(-len(all_groups) * 6 // 16)   # 6x every 16th: the groups span 6x the frames
    # whole groups are scored, spread over the clip
    assert all(m[s.output_groups == g].all() for g in groups)
    assert groups.min() < 3 and groups.max() > all_groups.max() - 3
    # synchronised capture at the same interval outputs the interleaved capture frames: the same frames scored
    sync = make_schedule("sync", 2000, 4, interval=6)
    np.testing.assert_array_equal(sync.output_frames[scored_mask(sync, 16)], s.output_frames[m])


@pytest.fixture(scope="module")
def s9_store(motion_dir, tmp_path_factory):
    from dwbench.data.prepare import prepare_motion

    return prepare_motion(motion_dir, tmp_path_factory.mktemp("s9") / "s9.h5", subjects=["S9"], sources=["gt"],
                          quiet=True, jobs=1)


@pytest.mark.parametrize("interval", [1, 6, 12])
def test_strided_estimate_is_within_5_percent_of_every_group(s9_store, tmp_path, interval):
    """Sparse triangulation of GT 2D on all of S9 (the error is the motion between captures, so a stride that
    favoured the still start of each clip would show): every 16th group within 5 % of every group."""
    kw = dict(input="sparse", interval=interval, source="gt")
    every = run(s9_store, "triangulate", out=tmp_path / "all", **kw)["mpjpe_mm"]["avg"]
    strided = run(s9_store, "triangulate", out=tmp_path / "s16", eval_stride=16, **kw)["mpjpe_mm"]["avg"]
    assert abs(strided / every - 1) < 0.05, (interval, strided, every)


@pytest.mark.slow
@pytest.mark.parametrize("interval", [1, 6, 12])
def test_fusion_only_densewarper_strided_is_within_5_percent_of_every_group(s9_store, tmp_path, interval):
    """The same for fusion-only DenseWarper on GT heatmaps of all of S9. Slow (every group of S9 through the
    epipolar fusion: tens of minutes at interval 1 on 2 cores), so not part of the default run: ``pytest -m slow``."""
    kw = dict(input="sparse", interval=interval, source="gt", options={"ablation": "fusion"})
    every = run(s9_store, "densewarper", out=tmp_path / "all", **kw)["mpjpe_mm"]["avg"]
    strided = run(s9_store, "densewarper", out=tmp_path / "s16", eval_stride=16, **kw)["mpjpe_mm"]["avg"]
    assert abs(strided / every - 1) < 0.05, (interval, strided, every)
