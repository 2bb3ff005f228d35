"""The ``sb-systematic`` detector: a declared share of its ordinary error is a fixed, learnable function.

* share 0 is ``sb-like@2`` bit for bit; the share scales the systematic and random parts so the mean square
  stays the same and the measured systematic share is near the declared one;
* the systematic part is a deterministic function of the joint, the view and the 2D pose around the joint: the
  same on every seed, subject and clip length, and it moves with the pose only (a rigid shift and a uniform
  scale of the image do not change it, in box units);
* sources name their share (``synthetic:sb-systematic,share=0.25``), the store records it, runs report it.
"""

from __future__ import annotations

import numpy as np
import pytest

from dwbench.data.prepare import parse_source, prepare_sample
from dwbench.data.sample import sample_sequences
from dwbench.data.specs import skeleton
from dwbench.data.store import open_store
from dwbench.data.synthetic import (box_size_px, canonical_profile, draws_profile, profile_params, sequence_seed,
                                    simulate, systematic_field, systematic_share)
from dwbench.errors import DwbenchError
from dwbench.geometry.camera import project

NAMES = skeleton().names


@pytest.fixture(scope="module")
def clip():
    seq = next(sample_sequences(max_frames=200, subjects=["S9"]))
    gt2d = np.stack([project(c, seq.gt3d) for c in seq.cameras]).astype(np.float64)
    return seq, gt2d


def _sim(clip, profile, **kw):
    seq, gt2d = clip
    return simulate(gt2d, seq.cameras, profile_params(profile), sequence_seed(profile, kw.pop("seed", 0), seq.name),
                    fps=seq.fps, action=seq.action, gt3d=seq.gt3d, **kw)


def test_share_zero_is_sb_like_v2_bit_for_bit(clip):
    a = _sim(clip, "sb-like@2")
    b = _sim(clip, "sb-systematic", share=0.0)
    for f in ("keypoints", "confidence", "modes", "ordinary", "swapped", "outlier"):
        assert np.array_equal(getattr(a, f), getattr(b, f)), f
    assert not b.systematic.any()
    assert draws_profile("sb-systematic") == "sb-like@2"
    assert canonical_profile("synthetic:sb-systematic") == "sb-systematic@1"


def test_share_splits_the_mean_square(clip):
    base = _sim(clip, "sb-systematic", share=0.0)
    ok = ~(base.swapped | base.outlier)
    ms0 = float((base.ordinary[ok] ** 2).mean())
    for s in (0.25, 0.5, 1.0):
        d = _sim(clip, "sb-systematic", share=s)
        assert np.array_equal(d.swapped, base.swapped) and np.array_equal(d.confidence, base.confidence)
        measured = float((d.systematic[ok] ** 2).sum() / (d.ordinary[ok] ** 2).sum())
        assert abs(measured - s) < 0.2, (s, measured)
        # the random part is scaled by sqrt(1 - s): what is left once the systematic part is removed
        assert np.allclose(d.ordinary - d.systematic, np.sqrt(1 - s) * base.ordinary)
        # the total stays near the base's mean square (the systematic part has unit mean square in expectation)
        assert 0.5 < float((d.ordinary[ok] ** 2).mean()) / ms0 < 1.6
    removed = _sim(clip, "sb-systematic", share=0.5, systematic_removed=True)
    assert np.allclose(removed.ordinary, np.sqrt(0.5) * base.ordinary)


def test_systematic_part_is_the_same_function_everywhere(clip):
    seq, gt2d = clip
    a = _sim(clip, "sb-systematic", share=0.5, seed=0)
    b = _sim(clip, "sb-systematic", share=0.5, seed=7)
    assert np.array_equal(a.systematic, b.systematic)          # the detector, not the noise, decides it
    assert not np.array_equal(a.ordinary, b.ordinary)
    sysp = profile_params("sb-systematic")["systematic"]
    g = systematic_field(gt2d, box_size_px(gt2d), sysp, NAMES)
    # the frames of a shorter clip get the same values: nothing is normalised per clip
    assert np.array_equal(systematic_field(gt2d[:, :50], box_size_px(gt2d[:, :50]), sysp, NAMES), g[:, :50])
    # it reads the pose in the crop: a shifted and scaled image of the same pose gives the same g
    moved = 1.7 * gt2d + np.array([40.0, -25.0])
    assert np.allclose(systematic_field(moved, box_size_px(moved), sysp, NAMES), g)
    # ... and it does depend on the view and on the pose
    assert not np.allclose(g[0], g[1])
    assert np.abs(np.diff(g, axis=1)).max() > 1e-3
    # smooth: a small change of the pose changes it a little
    nudged = gt2d.copy()
    nudged[..., NAMES.index("l_wrist"), 0] += 0.5
    step = np.abs(systematic_field(nudged, box_size_px(nudged), sysp, NAMES) - g).max()
    assert 0 < step < 0.5


def test_a_view_keeps_its_function_whatever_the_rig_size(clip):
    _, gt2d = clip
    sysp = profile_params("sb-systematic")["systematic"]
    g4 = systematic_field(gt2d, box_size_px(gt2d), sysp, NAMES)
    g2 = systematic_field(gt2d[:2], box_size_px(gt2d[:2]), sysp, NAMES)
    assert np.array_equal(g4[:2], g2)


def test_share_is_checked():
    assert systematic_share("sb-systematic") == 0.5 and systematic_share("sb-systematic", 0.25) == 0.25
    assert systematic_share("sb-like") is None
    for bad in (-0.1, 1.5):
        with pytest.raises(DwbenchError, match="share"):
            systematic_share("sb-systematic", bad)
    with pytest.raises(DwbenchError, match="no systematic part"):
        systematic_share("sb-like", 0.5)
    assert parse_source("synthetic:sb-systematic,share=0.25,seed=3") == (
        "synthetic:sb-systematic,share=0.25,seed=3", "synthetic",
        {"profile": "sb-systematic", "share": 0.25, "seed": 3})
    for bad in ("synthetic:sb-systematic,share=2", "synthetic:sb-systematic,share=nan",
                "synthetic:sb-systematic,share=x", "synthetic:sb-like,share=0.5", "synthetic:sb-like,shared=1"):
        with pytest.raises(DwbenchError):
            parse_source(bad)


def test_store_and_run_record_the_share(tmp_path):
    from dwbench.runner import run

    src = "synthetic:sb-systematic,share=0.25"
    store = prepare_sample(tmp_path / "s.h5", sources=["gt", "synthetic:sb-like", src], max_frames=40, quiet=True,
                           jobs=1)
    with open_store(store) as st:
        seq = st.sequence(st.sequence_names()[0])
        attrs = seq.source_attrs(src)
        assert attrs["profile"] == "synthetic:sb-systematic@1" and attrs["share"] == 0.25
        kp_sys, _ = seq.keypoints(src)
        kp_v2, _ = seq.keypoints("synthetic:sb-like")
        assert not np.array_equal(kp_sys, kp_v2)
    metrics = run(store, "triangulate", out=tmp_path / "run", input="full", source=src)
    assert metrics["source_profile"] == "synthetic:sb-systematic@1,share=0.25"
