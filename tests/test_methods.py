"""The analytic baselines (triangulate, interp-linear, interp-slerp) and their shared observation helpers."""

from __future__ import annotations

import numpy as np
import pytest

from dwbench.data.prepare import build_store
from dwbench.data.sequence import SequenceData
from dwbench.data.store import open_store
from dwbench.errors import DwbenchError
from dwbench.geometry.camera import load_h36m_cameras, project
from dwbench.methods import available, get_method
from dwbench.methods.interpolate import interpolate_keyframes, keyframe_poses, slerp_directions, slerp_poses
from dwbench.methods.observations import capture_keypoints, views_at_frames
from dwbench.methods.triangulate import fill_invalid
from dwbench.schedule import make_schedule

N_FRAMES = 360


def _mpjpe(pred, gt):
    return float(np.linalg.norm(pred - gt, axis=-1).mean())


@pytest.fixture(scope="module")
def walking(motion_dir, tmp_path_factory):
    """S9 walking_1 (first frames) seen by the real S9 cameras, GT 2D projected with distortion, in a store."""
    z = np.load(motion_dir / "S9.npz")
    X = z["walking_1/rel"][:N_FRAMES].astype(np.float32) * 0.1 + z["walking_1/root"][:N_FRAMES, None, :]
    seq = SequenceData("S9", "Walking", 1, X, load_h36m_cameras("S9"), 50.0, split="test")
    path = build_store([seq], tmp_path_factory.mktemp("store") / "walk.h5", dataset="motion", sources=["gt"],
                       heatmaps="none", quiet=True)
    store = open_store(path)
    yield store.sequence("S9/Walking_1")
    store.close()


def test_registry_lists_the_analytic_baselines():
    assert {"triangulate", "interp-linear", "interp-slerp"} <= set(available())
    with pytest.raises(DwbenchError, match="unknown method"):
        get_method("no-such-method")
    with pytest.raises(DwbenchError, match="no option 'fill'"):
        get_method("interp-slerp", fill="hold")
    with pytest.raises(DwbenchError, match="fill"):
        get_method("triangulate", fill="cubic")


def test_full_triangulation_of_gt_2d_is_exact(walking):
    s = make_schedule("full", walking.n_frames, 4)
    pred = get_method("triangulate").predict(walking, "gt", s)
    assert pred.shape == (N_FRAMES, 17, 3)
    assert _mpjpe(pred, walking.gt3d) < 1.0
    assert np.abs(pred - walking.gt3d).max() < 1.0


def test_sparse_error_grows_with_the_interval(walking):
    full = _mpjpe(get_method("triangulate").predict(walking, "gt", make_schedule("full", N_FRAMES, 4)), walking.gt3d)
    err = {}
    for k in (1, 6, 12):
        s = make_schedule("interleaved", N_FRAMES, 4, interval=k)
        err[k] = _mpjpe(get_method("triangulate").predict(walking, "gt", s), walking.gt3d[s.output_frames])
    assert full < err[1] < err[6] < err[12]
    # Interpolating each view's 2D between its captures beats holding the last one.
    s = make_schedule("interleaved", N_FRAMES, 4, interval=6)
    lin = _mpjpe(get_method("triangulate", fill="linear").predict(walking, "gt", s), walking.gt3d[s.output_frames])
    assert lin < err[6]


def test_nonuniform_and_dropped_inputs_give_finite_poses(walking):
    s = make_schedule("nonuniform", N_FRAMES, 4, window=10, seed=2, drop=0.2, jitter_ms=4.0)
    pred = get_method("triangulate").predict(walking, "gt", s)
    assert pred.shape == (s.output_frames.size, 17, 3) and np.isfinite(pred).all()


def test_confidence_weighting_downweights_a_bad_view():
    cams = load_h36m_cameras("S9")
    rng = np.random.default_rng(0)
    X = rng.normal([0, 0, 1000], 300, size=(20, 17, 3))
    uv = np.stack([project(c, X) for c in cams])
    conf = np.ones(uv.shape[:3])
    uv[2] += 40.0  # view 2 is off by 40 px ...
    conf[2] = 0.01  # ... and says so

    class Seq:
        cameras = cams

        def keypoints(self, source):
            return uv, conf

    s = make_schedule("full", 20, 4)
    weighted = get_method("triangulate").predict(Seq(), "gt", s)
    plain = get_method("triangulate", weighted=False).predict(Seq(), "gt", s)
    assert _mpjpe(weighted, X) < 0.2 * _mpjpe(plain, X)


def test_capture_keypoints_interpolate_jittered_times():
    rng = np.random.default_rng(1)
    V, T, J = 3, 30, 2
    kp = rng.normal(size=(V, T, J, 2))
    cf = rng.uniform(size=(V, T, J))
    s = make_schedule("interleaved", T, V, interval=2, jitter_ms=15.0, seed=4)
    uv, conf = capture_keypoints(kp, cf, s)
    frame_pos = s.captures["time_ms"] * s.fps / 1000.0
    for i, c in enumerate(s.captures):
        for j in range(J):
            for d in range(2):
                assert uv[i, j, d] == pytest.approx(np.interp(frame_pos[i], np.arange(T), kp[c["view"], :, j, d]))
            assert conf[i, j] == pytest.approx(np.interp(frame_pos[i], np.arange(T), cf[c["view"], :, j]))


@pytest.mark.parametrize("fill", ["hold", "linear"])
def test_views_at_frames_match_a_brute_force_loop(fill):
    rng = np.random.default_rng(2)
    s = make_schedule("interleaved", 50, 4, interval=2, drop=0.3, jitter_ms=5.0, seed=7, output="every-frame")
    n = s.n_captures
    uv, conf = rng.normal(size=(n, 3, 2)), rng.uniform(0.1, 1, size=(n, 3))
    got_uv, got_cf = views_at_frames(s, uv, conf, s.output_frames, fill)
    for v in range(4):
        mine = [i for i in range(n) if s.captures["view"][i] == v]
        for q, f in enumerate(s.output_frames):
            before = [i for i in mine if s.captures["frame"][i] <= f]
            after = [i for i in mine if s.captures["frame"][i] > f]
            if not before:
                assert np.all(got_cf[v, q] == 0)
                continue
            p = before[-1]
            want_uv, want_cf = uv[p], conf[p]
            if fill == "linear" and after:
                nx = after[0]
                tp, tn = s.captures["time_ms"][p], s.captures["time_ms"][nx]
                a = np.clip((f * 1000.0 / s.fps - tp) / (tn - tp), 0, 1)
                want_uv, want_cf = (1 - a) * uv[p] + a * uv[nx], (1 - a) * conf[p] + a * conf[nx]
            np.testing.assert_allclose(got_uv[v, q], want_uv, atol=1e-12)
            np.testing.assert_allclose(got_cf[v, q], want_cf, atol=1e-12)


def test_fill_invalid_holds_the_last_finite_joint():
    rng = np.random.default_rng(3)
    P = rng.normal(size=(12, 4, 3))
    P[rng.uniform(size=(12, 4)) < 0.4] = np.nan
    P[:, 3] = np.nan  # a joint that is never finite stays NaN
    P[0, 0] = np.nan
    got = fill_invalid(P)
    for j in range(3):
        ok = [n for n in range(12) if np.isfinite(P[n, j]).all()]
        for n in range(12):
            prev = [m for m in ok if m <= n]
            np.testing.assert_array_equal(got[n, j], P[prev[-1] if prev else ok[0], j])
    assert np.isnan(got[:, 3]).all()


# -- interpolation ------------------------------------------------------------------------------

@pytest.mark.parametrize("name", ["interp-linear", "interp-slerp"])
def test_interpolation_is_exact_on_keyframes(walking, name):
    s = make_schedule("sync", N_FRAMES, 4, interval=3, output="every-frame")
    pred = get_method(name).predict(walking, "gt", s)
    key_frames, key_poses = keyframe_poses(walking, "gt", s)
    on_key = np.isin(s.output_frames, key_frames)
    assert on_key.sum() == np.isin(key_frames, s.output_frames).sum() > 10
    np.testing.assert_allclose(pred[on_key], key_poses[np.isin(key_frames, s.output_frames)], atol=1e-9)
    assert np.abs(pred[on_key] - walking.gt3d[s.output_frames[on_key]]).max() < 1.0
    # Between keyframes the error is small at interval 3 but not zero (the motion is not linear).
    assert 0.01 < _mpjpe(pred, walking.gt3d[s.output_frames]) < 30.0


def test_linear_interpolation_is_the_direct_formula():
    rng = np.random.default_rng(4)
    kf = np.array([2, 6, 13])
    kp = rng.normal(size=(3, 5, 3))
    q = np.array([0, 2, 3, 6, 10, 13, 20])
    got = interpolate_keyframes(kf, kp, q, "linear")
    want = np.stack([np.stack([[np.interp(f, kf, kp[:, j, d]) for d in range(3)] for j in range(5)]) for f in q])
    np.testing.assert_allclose(got, want, atol=1e-12)


def _textbook_slerp(u0, u1, t):
    w = np.arccos(np.clip(u0 @ u1, -1, 1))
    return (np.sin((1 - t) * w) * u0 + np.sin(t * w) * u1) / np.sin(w)


def test_slerp_directions_textbook_and_edge_cases():
    rng = np.random.default_rng(5)
    u = rng.normal(size=(50, 2, 3))
    u /= np.linalg.norm(u, axis=-1, keepdims=True)
    t = rng.uniform(size=50)
    got = slerp_directions(u[:, 0], u[:, 1], t)
    want = np.stack([_textbook_slerp(a, b, tt) for (a, b), tt in zip(u, t)])
    np.testing.assert_allclose(got, want, atol=1e-10)
    # Antipodal: a unit vector on a half great circle, perpendicular to both at t = 1/2, endpoints exact.
    a = np.array([[0.0, 0.0, 1.0], [1.0, 0.0, 0.0], [0.6, 0.8, 0.0]])
    for t_ in (0.0, 0.5, 1.0):
        r = slerp_directions(a, -a, np.full(3, t_))
        assert np.all(np.isfinite(r))
        np.testing.assert_allclose(np.linalg.norm(r, axis=-1), 1.0, atol=1e-12)
    np.testing.assert_allclose(np.sum(slerp_directions(a, -a, np.full(3, 0.5)) * a, axis=-1), 0.0, atol=1e-12)
    np.testing.assert_allclose(slerp_directions(a, -a, np.ones(3)), -a, atol=1e-12)
    # Identical and nearly identical directions.
    np.testing.assert_allclose(slerp_directions(a, a, np.full(3, 0.3)), a, atol=1e-15)
    b = a + 1e-9 * np.array([0.0, 1.0, 0.0])
    b /= np.linalg.norm(b, axis=-1, keepdims=True)
    r = slerp_directions(a, b, np.full(3, 0.5))
    np.testing.assert_allclose(r, (a + b) / np.linalg.norm(a + b, axis=-1, keepdims=True), atol=1e-12)


def test_slerp_poses_interpolates_root_lengths_and_directions():
    rng = np.random.default_rng(6)
    parents = np.array([-1, 0, 1, 2, 0, 4, 5, 0, 7, 8, 9, 8, 11, 12, 8, 14, 15])
    p0, p1 = rng.normal(size=(2, 4, 17, 3)) * 200
    p1[0, 3] = p1[0, 2] + (p0[0, 2] - p0[0, 3])  # an antipodal bone
    p1[1, 5] = p1[1, 4]  # a zero-length bone
    t = np.array([0.0, 0.25, 0.7, 1.0])
    got = slerp_poses(p0, p1, t, parents)
    np.testing.assert_allclose(got[0], p0[0], atol=1e-9)
    np.testing.assert_allclose(got[3], p1[3], atol=1e-9)
    np.testing.assert_allclose(got[:, 0], (1 - t[:, None]) * p0[:, 0] + t[:, None] * p1[:, 0], atol=1e-9)
    for n in range(4):
        for j, p in enumerate(parents):
            if p < 0:
                continue
            b0, b1, b = p0[n, j] - p0[n, p], p1[n, j] - p1[n, p], got[n, j] - got[n, p]
            l0, l1 = np.linalg.norm(b0), np.linalg.norm(b1)
            if l1 < 1e-9:
                np.testing.assert_allclose(b, (1 - t[n]) * b0 + t[n] * b1, atol=1e-9)
                continue
            assert np.linalg.norm(b) == pytest.approx((1 - t[n]) * l0 + t[n] * l1, abs=1e-9)
            if 0 < t[n] < 1 and np.dot(b0, b1) / (l0 * l1) > -0.999:
                np.testing.assert_allclose(b / np.linalg.norm(b), _textbook_slerp(b0 / l0, b1 / l1, t[n]), atol=1e-9)


def test_slerp_beats_linear_on_fast_limbs(walking):
    # Linear interpolation shortens bones swinging through an arc; SLERP keeps their length.
    s = make_schedule("sync", N_FRAMES, 4, interval=6)
    lin = get_method("interp-linear").predict(walking, "gt", s)
    slp = get_method("interp-slerp").predict(walking, "gt", s)
    gt = walking.gt3d[s.output_frames]

    def bone_error(p):
        parents = [-1, 0, 1, 2, 0, 4, 5, 0, 7, 8, 9, 8, 11, 12, 8, 14, 15]
        return np.mean([np.abs(np.linalg.norm(p[:, j] - p[:, q], axis=-1)
                               - np.linalg.norm(gt[:, j] - gt[:, q], axis=-1))
                        for j, q in enumerate(parents) if q >= 0])
    assert bone_error(slp) < 0.5 * bone_error(lin)
    assert np.isfinite(slp).all() and slp.shape == lin.shape


def test_interpolation_needs_sync_input(walking):
    with pytest.raises(DwbenchError, match="sync"):
        get_method("interp-linear").predict(walking, "gt", make_schedule("interleaved", N_FRAMES, 4))
