"""Tests of the synthetic 2D detector profiles (dwbench.data.synthetic, dwbench.data.self_occlusion)."""

from __future__ import annotations

import numpy as np
import pytest
from scipy.stats import spearmanr

from dwbench.data.self_occlusion import self_occlusion
from dwbench.data.specs import skeleton
from dwbench.data.synthetic import (list_profiles, profile_params, sequence_seed, simulate, synthesize)
from dwbench.errors import DwbenchError
from dwbench.geometry.camera import Camera, load_h36m_cameras, project

FPS = 50.0
NAMES = skeleton().names
J = {n: i for i, n in enumerate(NAMES)}

REST = np.array([  # h36m17, mm, z up, facing -y
    [0, 0, 900], [-130, 0, 900], [-130, 0, 470], [-130, 0, 50], [130, 0, 900], [130, 0, 470], [130, 0, 50],
    [0, 0, 1130], [0, 0, 1390], [0, -40, 1500], [0, 0, 1620], [150, 0, 1390], [150, 0, 1110], [150, 0, 860],
    [-150, 0, 1390], [-150, 0, 1110], [-150, 0, 860]], dtype=float)


def moving_person(T: int) -> np.ndarray:
    """(T, 17, 3) mm: the rest pose turning slowly about z with swinging arms and legs."""
    t = np.arange(T) / FPS
    X = np.repeat(REST[None], T, axis=0)
    swing = 250 * np.sin(2 * np.pi * 0.8 * t)
    for j, sgn in ((J["l_wrist"], 1), (J["r_wrist"], -1), (J["l_ankle"], -1), (J["r_ankle"], 1)):
        X[:, j, 1] += sgn * swing
    for j, sgn in ((J["l_elbow"], 1), (J["r_elbow"], -1), (J["l_knee"], -1), (J["r_knee"], 1)):
        X[:, j, 1] += 0.5 * sgn * swing
    yaw = 2 * np.pi * t / 12.0
    c, s = np.cos(yaw), np.sin(yaw)
    Rz = np.stack([np.stack([c, -s, 0 * c], -1), np.stack([s, c, 0 * c], -1),
                   np.stack([0 * c, 0 * c, 1 + 0 * c], -1)], -2)
    return np.einsum("tij,tkj->tki", Rz, X)


@pytest.fixture(scope="module")
def scene():
    cams = load_h36m_cameras("S9")
    X = moving_person(3000)
    gt2d = np.stack([project(c, X) for c in cams])
    return cams, X, gt2d


@pytest.fixture(scope="module")
def det(scene):
    """The default sb-like detections of the scene, shared by the read-only tests."""
    return run(scene)


def run(scene, profile="sb-like", seed=0, key="S9/Walking_1", params=None, action=None, gt3d=True):
    cams, X, gt2d = scene
    p = params if params is not None else profile_params(profile)
    return simulate(gt2d, cams, p, sequence_seed(profile, seed, key), fps=FPS, action=action,
                    gt3d=X if gt3d else None)


# -- profiles and determinism -------------------------------------------------------------------

def test_profiles_listed_and_documented():
    assert {"sb-like", "cpn-like"} <= set(list_profiles())
    for name in list_profiles():
        p = profile_params(name)
        assert p["description"] and p["calibration"], name
        assert p["correlated_fraction"] >= 0.5 and p["tau_ms"] >= 200, name   # the spec's fixed requirement
    assert profile_params("synthetic:sb-like") == profile_params("sb-like")
    with pytest.raises(DwbenchError):
        profile_params("nope")


# The published profiles are frozen (noise-profiles.md): a change to their parameters must be a new profile.
FROZEN = {"sb-like@1": "4a639ad6bcabcfc9", "cpn-like@1": "923b85770ad4d621",
          "sb-like@2": "e78461f1d5a275fa", "cpn-like@2": "8432eb6d6aada3b7",
          "sb-systematic@1": "8d17f516088df4a6"}


def test_published_profiles_frozen():
    import hashlib
    import json
    for name, digest in FROZEN.items():
        p = {k: v for k, v in profile_params(name).items() if k not in ("description", "calibration")}
        assert hashlib.sha256(json.dumps(p, sort_keys=True).encode()).hexdigest()[:16] == digest, name


def test_synthesize_shapes_and_determinism(scene):
    cams, X, gt2d = scene
    kw = dict(seed=3, key="S9/Walking_1", fps=FPS, gt3d=X[:200])
    a = synthesize(gt2d[:, :200], cams, "synthetic:sb-like", **kw)
    synthesize(gt2d[:, :200], cams, "sb-like", seed=3, key="S9/Eating_1", fps=FPS)   # something else prepared
    b = synthesize(gt2d[:, :200], cams, "sb-like", **kw)
    assert a.keypoints.shape == (4, 200, 17, 2) and a.keypoints.dtype == np.float32
    assert a.confidence.shape == (4, 200, 17) and a.confidence.dtype == np.float32
    assert a.modes.shape == (4, 200, 17, 2, 4) and a.modes.dtype == np.float32
    assert a.attrs == {"profile": "synthetic:sb-like@2", "seed": 3, "version": 2}
    for f in ("keypoints", "confidence", "modes"):
        np.testing.assert_array_equal(getattr(a, f), getattr(b, f))
    assert np.all((a.confidence >= 0) & (a.confidence <= 1))
    other_seed = synthesize(gt2d[:, :200], cams, "sb-like", **{**kw, "seed": 4})
    other_key = synthesize(gt2d[:, :200], cams, "sb-like", **{**kw, "key": "S9/Walking_2"})
    assert np.abs(other_seed.keypoints - a.keypoints).mean() > 0.5
    assert np.abs(other_key.keypoints - a.keypoints).mean() > 0.5


def test_bad_input_raises(scene):
    cams, X, gt2d = scene
    with pytest.raises(DwbenchError):
        synthesize(gt2d[:, :10, :16], cams, "sb-like", seed=0, key="k", fps=FPS)
    with pytest.raises(DwbenchError):
        synthesize(gt2d[:3, :10], cams, "sb-like", seed=0, key="k", fps=FPS)
    with pytest.raises(DwbenchError):
        synthesize(gt2d[:, :10], cams, "sb-like", seed=0, key="k", fps=FPS, gt3d=X[:11])
    with pytest.raises(DwbenchError):
        synthesize(gt2d[:, :10], cams, "gaussian", seed=0, key="k", fps=FPS)


# -- the statistics the spec asks for -----------------------------------------------------------

def clean_error(det, gt2d):
    err = det.keypoints - gt2d
    return err, ~(det.swapped | det.outlier)


def test_views_independent_given_pose(scene, det):
    err, ok = clean_error(det, scene[2])
    both = ok[0] & ok[1] & ok[2] & ok[3]
    for a in range(4):
        for b in range(a + 1, 4):
            for j in (J["pelvis"], J["l_wrist"], J["r_ankle"]):
                m = both[:, j]
                r = np.corrcoef(err[a, m, j, 0], err[b, m, j, 0])[0, 1]
                assert abs(r) < 0.15, (a, b, j, r)


def test_temporal_correlation(scene, det):
    err, ok = clean_error(det, scene[2])
    e = err / (det.box_px[..., None, None])
    # Brute-force autocorrelation at lag k over frames where both samples are ordinary errors.
    acf = []
    for k in range(0, 11):
        m = ok[:, k:] & ok[:, :e.shape[1] - k]
        a, b = e[:, k:][m], e[:, :e.shape[1] - k][m]
        acf.append(float((a * b).sum() / np.sqrt((a * a).sum() * (b * b).sum())))
    assert acf[5] > 0.3
    # >= half of the variance with a time constant >= 200 ms means acf(k) >= 0.5 exp(-k / (0.2 s * fps)).
    for k in range(1, 11):
        assert acf[k] >= 0.5 * np.exp(-k / (0.2 * FPS)) - 0.03, (k, acf[k])


def test_joint_dependence(scene, det):
    err, ok = clean_error(det, scene[2])
    mag = np.linalg.norm(err, axis=-1)
    for wrist, hip in (("l_wrist", "l_hip"), ("r_wrist", "r_hip")):
        assert mag[..., J[wrist]][ok[..., J[wrist]]].mean() > 1.3 * mag[..., J[hip]][ok[..., J[hip]]].mean()


def test_confidence_falls_with_error(scene, det):
    err, ok = clean_error(det, scene[2])
    mag = np.linalg.norm(err, axis=-1)
    assert spearmanr(det.confidence.ravel(), mag.ravel())[0] < -0.3
    # Informative on ordinary errors too, but not an oracle.
    rho = spearmanr(det.confidence[ok], mag[ok])[0]
    assert -0.9 < rho < -0.1
    assert det.confidence[~ok].mean() < det.confidence[ok].mean()


def test_occlusion_view_dependent_and_raises_error(scene, det):
    occ = det.occlusion
    assert occ.min() >= 0 and occ.max() <= 1
    # At the same instant a joint is hidden in some view and visible in another.
    spread = occ.max(axis=0) - occ.min(axis=0)
    assert (spread > 0.8).mean() > 0.05
    err, ok = clean_error(det, scene[2])
    mag = np.linalg.norm(err, axis=-1) / det.box_px[..., None]
    j = J["l_elbow"]
    hid, vis = ok[..., j] & (occ[..., j] > 0.7), ok[..., j] & (occ[..., j] < 0.1)
    assert hid.sum() > 100 and vis.sum() > 100
    assert mag[..., j][hid].mean() > 1.4 * mag[..., j][vis].mean()


def test_self_occlusion_simple_geometry():
    # Camera at y = -5 m looking along +y; a bone across x at y = 0; joints just behind and just in front of it.
    cam = Camera.from_centre(K=[[1000, 0, 500], [0, 1000, 500], [0, 0, 1]],
                             R=[[1, 0, 0], [0, 0, -1], [0, 1, 0]], centre=[0, -5000, 0])
    X = np.zeros((1, 17, 3))
    X[0, :, 0] = np.arange(17) * 1000.0 + 3000          # everything else far away to the side
    X[0, 0] = [-300, 0, 0]
    X[0, 8] = [300, 0, 0]                                # capsule 0-8 along x at depth 5 m
    X[0, 1] = [0, 200, 10]                               # behind the bone, inside its image radius
    X[0, 2] = [0, -200, 10]                              # in front of it
    X[0, 3] = [0, 200, 400]                              # behind, but well outside its image radius
    occ = self_occlusion(X, [cam], [(0, 8, 60.0)])[0, 0]
    assert occ[1] > 0.9 and occ[2] < 0.05 and occ[3] < 0.05 and occ[0] == 0 and occ[8] == 0


# -- gross failures and heatmap modes ------------------------------------------------------------

def runs_of(mask: np.ndarray) -> list[tuple[int, int]]:
    """(start, length) of the True runs of a 1-D mask, brute force."""
    out, t = [], 0
    while t < len(mask):
        if mask[t]:
            s = t
            while t < len(mask) and mask[t]:
                t += 1
            out.append((s, t - s))
        else:
            t += 1
    return out


def test_swaps_rate_duration_and_location(scene):
    cams, X, gt2d = scene
    p = profile_params("sb-like")
    p["swaps"]["rate_per_s"] = 0.1
    det = run(scene, params=p)
    T = X.shape[0]
    j_r, j_l = J["r_knee"], J["l_knee"]
    runs = [r for v in range(4) for r in runs_of(det.swapped[v, :, j_r])]
    rate = len(runs) / (4 * T / FPS)
    assert 0.06 < rate < 0.13, rate
    inner = [n for s, n in runs if s + n < T]
    assert min(inner) >= p["swaps"]["min_frames"]
    assert 12 < np.mean(inner) < 30     # configured 400 ms = 20 frames
    # A swapped joint sits at its partner's position (plus its own ordinary error), and the pair swap together.
    np.testing.assert_array_equal(det.swapped[..., j_r], det.swapped[..., J["r_ankle"]])
    m = det.swapped[..., j_r] & ~det.outlier[..., j_r]
    np.testing.assert_allclose(det.keypoints[..., j_r, :][m], gt2d[..., j_l, :][m] + det.ordinary[..., j_r, :][m],
                               atol=1e-9)
    # Its heatmap has a second mode at the true location.
    modes = det.modes[..., j_r, :, :][m]
    assert np.all(modes[:, 1, 3] > 0)
    np.testing.assert_allclose(modes[:, 1, :2], gt2d[..., j_r, :][m] + det.ordinary[..., j_r, :][m], atol=1e-9)


def test_outliers_rate_and_distance(scene):
    cams, X, gt2d = scene
    p = profile_params("sb-like")
    p["outliers"]["rate_per_s"] = 0.05
    det = run(scene, params=p)
    T = X.shape[0]
    joints = [J[n] for n in p["outliers"]["joints"]]
    runs = [r for v in range(4) for j in joints for r in runs_of(det.outlier[v, :, j])]
    rate = len(runs) / (4 * len(joints) * T / FPS)
    # version 2: the configured rate at no occlusion, raised by the occlusion (not renormalised per clip, so
    # that a frame's noise does not depend on the rest of the clip)
    expected = 0.05 * np.mean(1.0 + p["outliers"]["occlusion_weight"] * det.occlusion[..., joints])
    assert 0.6 * expected < rate < 1.3 * expected, (rate, expected)
    assert min(n for s, n in runs if s + n < T) >= p["outliers"]["min_frames"]
    assert not det.outlier[..., J["pelvis"]].any()
    m = det.outlier & ~det.swapped
    d = np.linalg.norm(det.keypoints - gt2d - det.ordinary, axis=-1)[m] / np.broadcast_to(
        det.box_px[..., None], m.shape)[m]
    lo, hi = p["outliers"]["distance_box"]
    assert d.min() >= lo - 1e-9 and d.max() <= hi + 1e-9
    modes = det.modes[m]
    assert np.all(modes[:, 1, 3] > 0)
    assert np.all(modes[:, 0, 3] >= modes[:, 1, 3])


def test_modes_follow_confidence(scene, det):
    np.testing.assert_array_equal(det.modes[..., 0, :2], det.keypoints)
    np.testing.assert_array_equal(det.modes[..., 0, 3], det.confidence)
    assert np.all(det.modes[..., 0, 2] >= 1.0)
    assert spearmanr(det.modes[..., 0, 2].ravel(), det.confidence.ravel())[0] < -0.99
    # No second mode for a joint without a left/right partner or an outlier.
    calm = ~det.outlier[..., J["spine"]]
    assert np.all(det.modes[..., J["spine"], 1, 3][calm] == 0)


def test_gross_failures_concentrated_in_actions(scene):
    walk = run(scene, key="S9/Walking_1", action="Walking")
    greet = run(scene, key="S9/Walking_1", action="Greeting")
    assert (greet.swapped | greet.outlier).mean() > 4 * (walk.swapped | walk.outlier).mean()


def test_without_gt3d_still_runs(scene):
    det = run(scene, gt3d=False)
    assert np.all(np.isfinite(det.keypoints)) and 0 <= det.occlusion.min() and det.occlusion.max() <= 0.5 + 1e-9


# -- calibration on real motion -------------------------------------------------------------------

def test_calibration_sb_like_on_s9(motion_dir):
    """Every S9 clip, placed and cropped as `dwbench prepare motion` does, its noise simulated over the whole
    clip and its heatmaps decoded (the keypoints a store holds) at every 10th frame: the unweighted Full DLT is
    the recorded calibration (27.5 mm, the paper's Algebraic Full with SimpleBaseline), with the gross-failure
    actions well above the others."""
    from dwbench.data.heatmaps import crop_boxes, default_sigma, heatmap_affines
    from dwbench.data.motion import motion_sequences
    from dwbench.data.prepare import gt_keypoints
    from dwbench.data.synthetic import read_out
    from dwbench.geometry.triangulation import triangulate_cameras

    p = profile_params("sb-like")
    per_action = {}
    for seq in motion_sequences(motion_dir, ["S9"]):
        gt2d = gt_keypoints(seq).astype(np.float64)
        det = simulate(gt2d, seq.cameras, p, sequence_seed("sb-like", 0, seq.name), fps=FPS, action=seq.action,
                       gt3d=seq.gt3d)
        every = slice(None, None, 10)
        A = heatmap_affines(*crop_boxes(gt2d[:, every]), 64)
        kp, _, _ = read_out(det.modes[:, every], A, 64, default_sigma(64), 3.0)
        X = seq.gt3d[every]
        pred = triangulate_cameras(seq.cameras, kp.astype(np.float64))     # the DLT `triangulate` runs
        per_action.setdefault(seq.action, []).append(np.linalg.norm((pred - pred[:, :1]) - (X - X[:, :1]),
                                                                    axis=-1))
    means = {a: float(np.concatenate(v, axis=0).mean()) for a, v in per_action.items()}
    avg = np.mean(list(means.values()))
    assert abs(avg - p["calibration"]["full_dlt_unweighted_mm"]) < 1.5, means
    hard = np.mean([means[a] for a in ("Greeting", "SittingDown", "Waiting")])
    easy = np.mean([v for a, v in means.items() if a not in ("Greeting", "SittingDown", "Waiting")])
    assert hard > 2.0 * easy, means
