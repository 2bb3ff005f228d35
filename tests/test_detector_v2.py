"""The version-2 synthetic detector: its keypoints, confidences and heatmaps tell one story.

* a store's synthetic keypoint is the decode of the store's own heatmap and its confidence that heatmap's peak;
* the confidence does not depend on the sampled errors, only on causes a detector can see;
* a frame's noise does not depend on how much of the clip was prepared;
* version 1 is kept under its explicit name; the bare name is the newest version;
* DenseWarper's Full reference without fusion reads the same evidence as the keypoint DLT.
"""

from __future__ import annotations

import numpy as np
import pytest
import torch

from dwbench.data.heatmaps import crop_boxes, default_sigma, heatmap_affines, soft_argmax_windowed
from dwbench.data.prepare import prepare_sample
from dwbench.data.specs import skeleton
from dwbench.data.store import open_store
from dwbench.data.synthetic import (canonical_profile, list_profiles, profile_params, profile_version, read_out,
                                    sequence_seed, simulate, synthesize)
from dwbench.errors import DwbenchError
from dwbench.geometry.camera import apply_affine, load_h36m_cameras, project

SB = "synthetic:sb-like"
NAMES = skeleton().names
J = {n: i for i, n in enumerate(NAMES)}


@pytest.fixture(scope="module")
def sample_stores(tmp_path_factory):
    """The embedded sample with the sb-like detector: 60 frames in params mode, 60 in dense, 30 in params."""
    d = tmp_path_factory.mktemp("v2")
    out = {}
    for name, frames, mode in (("params", 60, "params"), ("dense", 60, "dense"), ("short", 30, "params")):
        out[name] = prepare_sample(d / f"{name}.h5", sources=["gt", SB], max_frames=frames, heatmaps=mode,
                                   quiet=True, jobs=1)
    return out


def test_bare_name_is_the_newest_version_and_v1_is_kept():
    assert canonical_profile("sb-like") == canonical_profile("synthetic:sb-like") == "sb-like@2"
    assert canonical_profile("cpn-like@1") == "cpn-like@1"
    assert {"sb-like", "sb-like@1", "sb-like@2", "cpn-like", "cpn-like@1", "cpn-like@2"} <= set(list_profiles())
    assert profile_version("sb-like") == 2 and profile_version("sb-like@1") == 1
    assert "model" not in profile_params("sb-like@1") and profile_params("sb-like")["model"] == 2
    with pytest.raises(DwbenchError):
        canonical_profile("sb-like@9")
    with pytest.raises(DwbenchError):
        canonical_profile("sb-like@x")
    # version 1 keeps the seed it had when it was the only version: old stores stay reproducible
    assert sequence_seed("sb-like@1", 0, "S9/Walking_1").entropy != sequence_seed("sb-like", 0, "S9/Walking_1").entropy


def test_store_records_the_profile_version(sample_stores):
    seq = open_store(sample_stores["params"]).sequence("S9/Walking_1")
    attrs = seq.source_attrs(SB)
    assert attrs["profile"] == "synthetic:sb-like@2" and attrs["version"] == 2


@pytest.mark.parametrize("mode", ["params", "dense"])
def test_keypoint_is_the_decode_of_the_stored_heatmap(sample_stores, mode):
    store = open_store(sample_stores[mode])
    worst_px = worst_conf = 0.0
    for name in store.sequence_names():
        seq = store.sequence(name)
        kp, conf = seq.keypoints(SB)
        V, T = kp.shape[:2]
        views, frames = np.repeat(np.arange(V), T), np.tile(np.arange(T), V)
        hm = torch.from_numpy(seq.heatmaps_at(SB, views, frames))
        coords, peak = soft_argmax_windowed(hm)                              # (V*T, J, 2) heatmap px
        A = seq.heatmap_affine(SB)[views, frames].astype(np.float64)         # image px -> heatmap px
        stored = apply_affine(A, kp[views, frames].astype(np.float64))       # the keypoints in heatmap px
        worst_px = max(worst_px, float(np.abs(stored - coords.numpy()).max()))
        worst_conf = max(worst_conf, float(np.abs(conf[views, frames] - peak.numpy()).max()))
    assert worst_px < 1e-3, worst_px
    assert worst_conf < 1e-6, worst_conf


def test_noise_of_a_frame_does_not_depend_on_the_prepared_length(sample_stores):
    a, b = open_store(sample_stores["params"]), open_store(sample_stores["short"])
    for name in a.sequence_names():
        ka, ca = a.sequence(name).keypoints(SB)
        kb, cb = b.sequence(name).keypoints(SB)
        np.testing.assert_array_equal(ka[:, :kb.shape[1]], kb)
        np.testing.assert_array_equal(ca[:, :cb.shape[1]], cb)


def test_simulate_is_causal_in_time():
    cams = load_h36m_cameras("S9")
    X = _walking(700)
    gt2d = np.stack([project(c, X) for c in cams])
    p = profile_params("sb-like")
    full = simulate(gt2d, cams, p, sequence_seed("sb-like", 0, "k"), fps=50.0, gt3d=X, action="Greeting")
    cut = simulate(gt2d[:, :300], cams, p, sequence_seed("sb-like", 0, "k"), fps=50.0, gt3d=X[:300],
                   action="Greeting")
    np.testing.assert_array_equal(full.modes[:, :300], cut.modes)
    np.testing.assert_array_equal(full.swapped[:, :300], cut.swapped)


def _walking(T: int) -> np.ndarray:
    """(T, 17, 3) mm: a rest pose swinging its limbs and turning (enough motion for blur, swaps, occlusion)."""
    from tests.test_synthetic import moving_person

    return moving_person(T)


def test_confidence_does_not_depend_on_the_errors():
    """Shuffling the sampled errors (another error seed) keeps occlusion, proximity and speed: the confidence
    distribution stays the same, and so does each confidence up to the heatmap grid's sub-pixel rounding: the
    detector cannot know how wrong it is."""
    cams = load_h36m_cameras("S9")
    X = _walking(2000)
    gt2d = np.stack([project(c, X) for c in cams])
    p = profile_params("sb-like")
    affine = heatmap_affines(*crop_boxes(gt2d), 64)
    seed = sequence_seed("sb-like", 0, "S9/Greeting_1")
    confs, errs = [], []
    for error_seed in (None, np.random.SeedSequence(123), np.random.SeedSequence(456)):
        det = simulate(gt2d, cams, p, seed, fps=50.0, gt3d=X, action="Greeting", error_seed=error_seed)
        kp, conf, _ = read_out(det.modes, affine, 64, default_sigma(64), 3.0)
        confs.append(conf.ravel())
        errs.append(np.linalg.norm(kp - gt2d, axis=-1).ravel())
    assert np.abs(errs[0] - errs[1]).mean() > 1.0                     # the errors did change
    q = np.linspace(0.01, 0.99, 99)
    for c, e in zip(confs[1:], errs[1:]):
        assert np.abs(np.quantile(c, q) - np.quantile(confs[0], q)).max() < 0.01
        d = np.abs(c - confs[0])
        assert np.median(d) < 0.01 and np.quantile(d, 0.99) < 0.08
        # where the error grew, the confidence hardly learnt of it (what is left: modes clamped into the crop
        # and the approximate overlap of the rival, measured about -0.07)
        assert abs(np.corrcoef(e - errs[0], c - confs[0])[0, 1]) < 0.1
    # a peak is a heatmap maximum: a near second mode can lift it a little above 1 (as a real maxval can)
    assert max(c.max() for c in confs) <= 1.1


def test_a_swap_puts_the_main_mode_on_the_other_limb_and_the_truth_weaker():
    cams = load_h36m_cameras("S9")
    X = _walking(3000)
    gt2d = np.stack([project(c, X) for c in cams])
    p = profile_params("sb-like")
    p["swaps"]["rate_per_s"] = 0.2
    det = simulate(gt2d, cams, p, sequence_seed("sb-like", 0, "k"), fps=50.0, gt3d=X)
    j, partner = J["r_knee"], J["l_knee"]
    sw = det.swapped[..., j] & ~det.outlier[..., j]
    assert sw.sum() > 200
    main, second = det.modes[..., j, 0, :], det.modes[..., j, 1, :]
    np.testing.assert_allclose(main[sw][:, :2], gt2d[..., partner, :][sw] + det.ordinary[..., j, :][sw])
    np.testing.assert_allclose(second[sw][:, :2], gt2d[..., j, :][sw] + det.ordinary[..., j, :][sw])
    ratio = second[..., 3] / main[..., 3]
    assert np.all(ratio[sw] < 1.0) and ratio[sw].mean() < 0.5
    # the rival's strength has the same law with or without a swap (given the proximity): no tell-tale
    near = det.modes[..., j, 1, 3] > 0
    calm = near & ~det.swapped[..., j] & ~det.outlier[..., j]
    assert abs(np.median(ratio[sw]) - np.median(ratio[calm & (ratio > 0.05)])) < 0.15


def test_densewarper_full_reference_reads_the_same_evidence(sample_stores, tmp_path):
    from dwbench.runner import run

    kw = dict(input="full", source=SB, eval_stride=3)
    alg = run(sample_stores["params"], "triangulate", out=tmp_path / "alg", options={"weighted": False}, **kw)
    dw = run(sample_stores["params"], "densewarper", out=tmp_path / "dw", options={"ablation": "none"}, **kw)
    fused = run(sample_stores["params"], "densewarper", out=tmp_path / "fu", options={"ablation": "fusion"}, **kw)
    assert dw["n_frames"] == alg["n_frames"] > 0
    assert abs(dw["mpjpe_mm"]["avg"] - alg["mpjpe_mm"]["avg"]) <= 0.2
    assert dw["label"] == "DenseWarper (replicated, no fusion)" and fused["label"] == "DenseWarper (fusion only)"
    assert dw["source_profile"] == "synthetic:sb-like@2"
    with pytest.raises(DwbenchError, match="needs no warping"):
        run(sample_stores["params"], "densewarper", out=tmp_path / "x", options={"ablation": "full",
                                                                                  "checkpoint": "nowhere"}, **kw)


def test_version_1_reproduces_what_it_wrote_before_versions_existed():
    """``sb-like@1`` gives the bytes the bare ``sb-like`` gave before version 2 (pinned from that code)."""
    import hashlib

    cams = load_h36m_cameras("S9")
    X = _walking(300)
    gt2d = np.stack([project(c, X) for c in cams])
    s = synthesize(gt2d, cams, "sb-like@1", seed=0, key="S9/Greeting_1", fps=50.0, gt3d=X)
    digest = hashlib.sha256(s.keypoints.tobytes() + s.confidence.tobytes() + s.modes.tobytes()).hexdigest()
    assert digest[:16] == "c6a8e933a43ecd5a"
    assert not s.answer_is_heatmap and s.attrs["version"] == 1


def test_interpolation_baselines_weight_their_keyframes_as_their_label_says(sample_stores, tmp_path):
    from dwbench.runner import run

    kw = dict(input="sync", interval=1, source=SB)
    w = run(sample_stores["params"], "interp-slerp", out=tmp_path / "w", **kw)
    a = run(sample_stores["params"], "interp-slerp", out=tmp_path / "a", options={"weighted": False}, **kw)
    assert w["label"] == "Triangulate (weighted)+SLERP" and a["label"] == "Algebraic+SLERP"
    assert w["mpjpe_mm"]["avg"] != a["mpjpe_mm"]["avg"]
