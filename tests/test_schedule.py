"""Schedules: the paper's capture patterns, checked against direct formulas and brute-force loops."""

from __future__ import annotations

import json

import numpy as np
import pytest
from hypothesis import given, settings, strategies as st

from dwbench.errors import DwbenchError
from dwbench.schedule import Schedule, make_schedule

views = st.integers(1, 6)
intervals = st.integers(1, 5)
seeds = st.integers(0, 2**31 - 1)


@st.composite
def interleaved_params(draw):
    V, K = draw(views), draw(intervals)
    t0 = draw(st.integers(0, 3))
    T = draw(st.integers(t0 + (V - 1) * K + 1, t0 + 6 * V * K + 5))
    return T, V, K, t0


@st.composite
def nonuniform_params(draw):
    V = draw(views)
    X = draw(st.integers(V + 1, V + 8))
    K = draw(st.integers(1, 3))
    T = draw(st.integers((X - 1) * K + 1, 5 * X * K + 3))
    return T, V, K, X


@settings(max_examples=60, deadline=None)
@given(interleaved_params())
def test_interleaved_offsets_match_the_paper(p):
    T, V, K, t0 = p
    s = make_schedule("interleaved", T, V, interval=K, t0=t0)
    # The paper, 1-based: view j of group i at t0 + (M(i-1) + (j-1)) K; only complete groups, as many as fit.
    expected = {(t0 + (V * (i - 1) + (j - 1)) * K, j - 1, i - 1)
                for i in range(1, T + 1) for j in range(1, V + 1)
                if t0 + (V * (i - 1) + V - 1) * K <= T - 1}
    got = {(int(c["frame"]), int(c["view"]), int(c["group"])) for c in s.captures}
    assert got == expected
    assert s.n_groups == len(expected) // V
    np.testing.assert_allclose(s.captures["time_ms"], s.captures["frame"] * 1000.0 / s.fps)
    # One view per frame, every view exactly once per group.
    assert s.captured_mask().sum(axis=1).max() <= 1
    g = s.groups()
    assert g.shape == (s.n_groups, V) and np.all(g >= 0)
    np.testing.assert_array_equal(s.output_frames, np.sort(s.captures["frame"]))


@settings(max_examples=60, deadline=None)
@given(nonuniform_params(), seeds)
def test_nonuniform_one_view_per_frame_each_view_once_per_window(p, seed):
    T, V, K, X = p
    s = make_schedule("nonuniform", T, V, interval=K, window=X, seed=seed)
    assert s.captured_mask().sum(axis=1).max() <= 1
    assert s.n_groups == (T - 1 - (X - 1) * K) // (X * K) + 1
    for w in range(s.n_groups):
        c = s.captures[s.captures["group"] == w]
        assert sorted(c["view"].tolist()) == list(range(V))
        # Inside window w: its slots t0 + K (X w + s), s = 0..X-1, and distinct frames.
        slot = c["frame"] // K - X * w
        assert np.all(c["frame"] % K == 0) and np.all((slot >= 0) & (slot < X))
        assert len(set(c["frame"].tolist())) == V
    assert s.captures["frame"].max() <= T - 1


def test_nonuniform_places_views_at_random():
    s = make_schedule("nonuniform", 10 * 12, 4, window=12, seed=0)
    g = s.groups()
    # Views in random order: not always view 0 first, and the slots vary between windows.
    assert len({tuple(np.argsort(row)) for row in g}) > 1
    assert len({tuple(np.sort(row - 12 * i)) for i, row in enumerate(g)}) > 1


@settings(max_examples=40, deadline=None)
@given(interleaved_params())
def test_sync_outputs_equal_interleaved_outputs(p):
    T, V, K, t0 = p
    sync = make_schedule("sync", T, V, interval=K, t0=t0)
    inter = make_schedule("interleaved", T, V, interval=K, t0=t0)
    np.testing.assert_array_equal(sync.output_frames, inter.output_frames)
    np.testing.assert_array_equal(sync.output_groups, inter.output_groups)
    # All views together every V*K frames, to the end of the sequence.
    expected = np.arange(t0, T, V * K)
    np.testing.assert_array_equal(np.unique(sync.captures["frame"]), expected)
    assert np.all(sync.groups() == expected[:, None])
    for e in (sync, inter):
        for k in ("every-frame",):
            dense = make_schedule(e.kind, T, V, interval=K, t0=t0, output=k)
            np.testing.assert_array_equal(dense.output_frames, np.arange(t0, min(T, t0 + inter.n_groups * V * K)))


def test_full_all_views_every_frame():
    s = make_schedule("full", 7, 3)
    assert s.captured_mask().all()
    np.testing.assert_array_equal(s.output_frames, np.arange(7))
    assert s.groups().tolist() == [[t] * 3 for t in range(7)]


@settings(max_examples=40, deadline=None)
@given(interleaved_params(), seeds, st.sampled_from(["full", "interleaved", "sync"]))
def test_sliding_groups_match_a_brute_force_replay(p, seed, kind):
    T, V, K, t0 = p
    s = make_schedule(kind, T, V, interval=K, t0=t0, seed=seed, drop=0.3, jitter_ms=3.0)
    sg = s.sliding_groups()
    assert sg.shape == (s.n_captures, V)
    for i in range(s.n_captures):
        for v in range(V):
            mine = [int(c["frame"]) for c in s.captures[: i + 1] if c["view"] == v]
            assert sg[i, v] == (mine[-1] if mine else -1)


@settings(max_examples=40, deadline=None)
@given(nonuniform_params(), seeds, st.floats(0.0, 0.9), st.floats(0.0, 30.0))
def test_deterministic_and_serialisable(p, seed, drop, jitter):
    T, V, K, X = p
    kw = dict(interval=K, window=X, seed=seed, drop=drop, jitter_ms=jitter)
    a, b = make_schedule("nonuniform", T, V, **kw), make_schedule("nonuniform", T, V, **kw)
    np.testing.assert_array_equal(a.captures, b.captures)
    c = Schedule.from_dict(json.loads(json.dumps(a.to_dict())))
    np.testing.assert_array_equal(c.captures, a.captures)
    np.testing.assert_array_equal(c.output_frames, a.output_frames)
    assert c.params() == a.params()
    d = Schedule.from_dict(a.params())  # parameters only: rebuilt
    np.testing.assert_array_equal(d.captures, a.captures)


@settings(max_examples=40, deadline=None)
@given(interleaved_params(), seeds, st.floats(0.0, 0.95, exclude_max=True), st.floats(0.0, 40.0))
def test_drop_and_jitter_bounds(p, seed, drop, jitter):
    T, V, K, t0 = p
    base = make_schedule("interleaved", T, V, interval=K, t0=t0)
    s = make_schedule("interleaved", T, V, interval=K, t0=t0, seed=seed, drop=drop, jitter_ms=jitter)
    # Drops remove captures, never add or move them; outputs do not change.
    nominal = {(int(c["frame"]), int(c["view"])) for c in base.captures}
    assert {(int(c["frame"]), int(c["view"])) for c in s.captures} <= nominal
    np.testing.assert_array_equal(s.output_frames, base.output_frames)
    assert (s.groups() == -1).sum() == base.n_captures - s.n_captures
    # Jitter: within 3 sigma of the nominal time and inside the sequence; captures sorted by time.
    dt = s.captures["time_ms"] - s.captures["frame"] * 1000.0 / s.fps
    assert np.all(np.abs(dt) <= 3 * jitter + 1e-9)
    assert np.all((s.captures["time_ms"] >= 0) & (s.captures["time_ms"] <= (T - 1) * 1000.0 / s.fps + 1e-9))
    assert np.all(np.diff(s.captures["time_ms"]) >= 0)


def test_drop_rate_and_jitter_spread():
    s = make_schedule("full", 2000, 4, drop=0.25, jitter_ms=5.0, seed=3)
    assert abs(1 - s.n_captures / 8000 - 0.25) < 0.03
    dt = s.captures["time_ms"] - s.captures["frame"] * 20.0
    inner = (s.captures["frame"] > 0) & (s.captures["frame"] < 1999)
    assert abs(dt[inner].std() - 5.0) < 0.3


def test_group_of_output():
    s = make_schedule("interleaved", 40, 4, interval=2, output="every-frame")
    assert s.group_of_output(0) == 0 and s.group_of_output(7) == 0 and s.group_of_output(8) == 1
    np.testing.assert_array_equal(s.group_of_output(np.array([9, 17])), [1, 2])
    with pytest.raises(DwbenchError):
        make_schedule("interleaved", 40, 4, interval=2).group_of_output(1)


@pytest.mark.parametrize("kind, kw, words", [
    ("interleaved", dict(interval=0), "interval"),
    ("interleaved", dict(interval=-3), "interval"),
    ("interleaved", dict(interval=20), "needs at least"),
    ("nonuniform", dict(window=4), "window"),
    ("nonuniform", dict(), "window"),
    ("interleaved", dict(window=6), "nonuniform"),
    ("interleaved", dict(drop=1.0), "drop"),
    ("interleaved", dict(drop=-0.1), "drop"),
    ("interleaved", dict(jitter_ms=-1.0), "jitter"),
    ("interleaved", dict(output="sometimes"), "output"),
    ("sometimes", dict(), "kind"),
])
def test_bad_parameters_raise_one_clear_error(kind, kw, words):
    with pytest.raises(DwbenchError, match=words):
        make_schedule(kind, 48, 4, **kw)


def test_one_group_is_enough():
    assert make_schedule("interleaved", 4, 4).n_groups == 1
    with pytest.raises(DwbenchError, match="needs at least 4 frames"):
        make_schedule("interleaved", 3, 4)


def test_cli_schedule_show_and_plot(tmp_path):
    from click.testing import CliRunner

    from dwbench.cli import cli

    png = tmp_path / "t.png"
    r = CliRunner().invoke(cli, ["schedule", "interleaved", "--interval", "2", "--frames", "24", "--show",
                                 "--plot", str(png)])
    assert r.exit_code == 0, r.output
    lines = r.output.splitlines()
    row = next(line for line in lines if line.startswith("view 1"))
    assert row[len("view 1  "):].index("1") == 2  # view 1 first captures frame K = 2
    assert png.stat().st_size > 1000
    r = CliRunner().invoke(cli, ["schedule", "nonuniform", "--window", "3"])
    assert r.exit_code != 0
