"""Strided scoring samples the whole clip (issue 13): every method scores the same evenly spread groups."""

from __future__ import annotations

import numpy as np
import pytest

from dwbench.runner import run, scored_mask
from dwbench.schedule import make_schedule, spread_indices


def test_spread_indices_cover_the_whole_range():
    assert spread_indices(10, 1).tolist() == list(range(10))
    assert spread_indices(0, 4).tolist() == []
    assert spread_indices(3, 128).tolist() == [1]                 # one group: the middle, not the first
    idx = spread_indices(1000, 16)
    assert len(idx) == 63 and idx[0] < 16 and idx[-1] > 1000 - 16
    assert np.all(np.diff(idx) >= 15) and np.all(np.diff(idx) <= 16)


def test_scored_groups_are_the_same_for_every_method_of_a_schedule():
    s = make_schedule("interleaved", 2000, 4, interval=6)
    m = scored_mask(s, 16)
    groups = np.unique(s.output_groups[m])
    all_groups = np.unique(s.output_groups)
    assert len(groups) == -(-len(all_groups) // 16)
    # whole groups are scored, spread over the clip
    assert all(m[s.output_groups == g].all() for g in groups)
    assert groups.min() < 16 and groups.max() > all_groups.max() - 16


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
