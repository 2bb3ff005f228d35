"""dwbench.predict on plain arrays writes nothing and gives, bit for bit, what a one-sequence store of the same
arrays gives (the route it took before: build_store into a folder, open_store, Observations, Method.predict)."""

from __future__ import annotations

import os
import tempfile

import numpy as np
import pytest

import dwbench
from dwbench.data.arrays import ArraySequence
from dwbench.data.heatmaps import crop_boxes, gt_modes, heatmap_affines, heatmap_params, render_heatmaps
from dwbench.data.prepare import build_store
from dwbench.data.sequence import SequenceData, Source2D
from dwbench.data.store import open_store
from dwbench.errors import DwbenchError
from dwbench.geometry.camera import Camera
from dwbench.methods import get_method
from dwbench.methods.observations import Observations
from dwbench.run_spec import RunSpec

T = 40
GIVEN_SIZE = 32  # side px of the heatmaps given as such (another size than the rendered 64)


@pytest.fixture(scope="module")
def s9():
    return next(dwbench.sample_sequences(max_frames=T, subjects=["S9"]))


@pytest.fixture(scope="module")
def arrays(s9):
    """A detector-like 2D source of S9: noisy keypoints, varied confidence, missed detections (NaN and
    confidence 0), and its own heatmaps (two modes, float32 values that float16 must round) with their affines."""
    rng = np.random.default_rng(3)
    kp = dwbench.project_views(s9.cameras, s9.gt3d).astype(np.float32)
    kp += rng.normal(0, 2.0, kp.shape).astype(np.float32)
    conf = rng.uniform(0.3, 1.0, kp.shape[:-1]).astype(np.float32)
    kp[1, 10:14] = np.nan                       # a view misses every joint for a few frames
    kp[2, 5:9, :4] = np.nan
    conf[0, 20:23, 3:7] = 0.0                   # missed with a placeholder position
    kp[0, 20:23, 3:7] = 0.0
    affine = heatmap_affines(*crop_boxes(np.nan_to_num(kp), seen=~np.isnan(kp[..., 0])), GIVEN_SIZE)
    modes = gt_modes(np.nan_to_num(kp) + rng.normal(0, 1.5, kp.shape).astype(np.float32))
    modes[..., 1, :2] += 25.0                   # a weaker second mode
    modes[..., 1, 3] = 0.3
    hm = render_heatmaps(heatmap_params(modes, affine, 1.0), GIVEN_SIZE)
    hm *= rng.uniform(0.5, 1.0, hm.shape[:3])[..., None, None].astype(np.float32)
    return {"kp": kp, "conf": conf, "heatmaps": hm, "heatmap_affine": affine.astype(np.float32)}


def old_route(tmp_path, method, *, cameras, keypoints, confidence=None, heatmaps=None, heatmap_affine=None,
              input="sparse", interval=1, window=None, seed=0, fps=50.0, heatmap_size=64, **options):
    """What predict did before: the arrays as a store in a folder, read back through the store reader."""
    kp = np.asarray(keypoints, dtype=np.float32)
    V, T_, J, _ = kp.shape
    conf = np.ones((V, T_, J), np.float32) if confidence is None else np.asarray(confidence, dtype=np.float32)
    src = Source2D(keypoints=kp, confidence=conf, attrs={"kind": "given"},
                   heatmaps=None if heatmaps is None else np.asarray(heatmaps, dtype=np.float16),
                   heatmap_affine=None if heatmap_affine is None else np.asarray(heatmap_affine, np.float32))
    seq = SequenceData(subject="S0", action="given", subaction=0, gt3d=np.zeros((T_, J, 3), np.float32),
                       cameras=list(cameras), fps=float(fps), sources={"given": src}, split="test")
    spec = RunSpec(input=input, interval=interval, window=window, seed=seed, source="given")
    m = get_method(method, **options)
    path = build_store([seq], tmp_path / "given.h5", dataset="given", sources=["given"], heatmaps="params",
                       heatmap_size=heatmap_size, quiet=True, crop_from="source")
    with open_store(path) as store:
        s = store.sequence(store.sequence_names()[0])
        schedule = spec.schedule(T_, V, float(fps))
        poses = np.asarray(m.predict(Observations(s, "given"), "given", schedule), dtype=np.float32)
    return np.asarray(schedule.output_frames), poses


def _inputs(s9, arrays, given: bool) -> dict:
    out = {"cameras": s9.cameras, "keypoints": arrays["kp"], "confidence": arrays["conf"]}
    if given:
        out.update(heatmaps=arrays["heatmaps"], heatmap_affine=arrays["heatmap_affine"])
    return out


CASES = [("triangulate", {"input": "sparse", "interval": 2}),
         ("interp-slerp", {"input": "sync", "interval": 2}),
         ("densewarper", {"input": "sparse", "interval": 2, "ablation": "fusion"}),
         ("densewarper", {"input": "sparse", "interval": 1, "ablation": "none"})]


@pytest.mark.parametrize("given", [False, True], ids=["rendered", "given-heatmaps"])
@pytest.mark.parametrize("method, kw", CASES, ids=[f"{m}-{kw.get('ablation', '')}" for m, kw in CASES])
def test_predict_equals_the_store_route_bit_for_bit(s9, arrays, tmp_path, method, kw, given, one_torch_thread):
    new = dwbench.predict(method, **_inputs(s9, arrays, given), **kw)
    frames, poses = old_route(tmp_path, method, **_inputs(s9, arrays, given), **kw)
    np.testing.assert_array_equal(new.frames, frames)
    assert new.poses.dtype == poses.dtype == np.float32 and new.poses.shape == poses.shape
    assert np.array_equal(new.poses, poses, equal_nan=True)
    assert np.isfinite(new.poses).mean() > 0.9     # a real estimate was compared, not NaN with NaN


@pytest.mark.parametrize("given", [False, True], ids=["params", "dense"])
def test_the_reading_interface_is_the_stores(s9, arrays, tmp_path, given):
    """Every reading method of ArraySequence against the store's Sequence of the same arrays: values and dtypes."""
    ins = _inputs(s9, arrays, given)
    src = Source2D(keypoints=ins["keypoints"], confidence=ins["confidence"], attrs={"kind": "given", "n": 2},
                   heatmaps=None if not given else np.asarray(ins["heatmaps"], np.float16),
                   heatmap_affine=None if not given else ins["heatmap_affine"])
    mem = ArraySequence(subject="S0", action="given", subaction=0, cameras=s9.cameras, fps=50.0,
                        sources={"given": src}, heatmap_size=48)
    seq = SequenceData(subject="S0", action="given", subaction=0, gt3d=np.zeros((T, 17, 3), np.float32),
                       cameras=s9.cameras, fps=50.0, sources={"given": src})
    path = build_store([seq], tmp_path / "s.h5", dataset="given", sources=["given"], heatmap_size=48,
                       quiet=True, crop_from="source")
    rng = np.random.default_rng(0)
    with open_store(path) as store:
        st = store.sequence("S0/given_0")
        for attr in ("name", "subject", "action", "n_frames", "n_views", "fps", "n_joints", "sources"):
            assert getattr(mem, attr) == getattr(st, attr), attr
        for a, b in zip(mem.cameras, st.cameras):
            for f in ("K", "R", "t", "dist"):
                assert np.array_equal(getattr(a, f), getattr(b, f)) and getattr(a, f).dtype == getattr(b, f).dtype
            assert (a.dist_model, a.image_size, a.name) == (b.dist_model, b.image_size, b.name)
        for a, b in zip(mem.keypoints("given"), st.keypoints("given")):
            assert a.dtype == b.dtype and np.array_equal(a, b)
        assert mem.source_attrs("given") == st.source_attrs("given") == {"kind": "given", "n": 2}
        assert mem.heatmap_mode("given") == st.heatmap_mode("given") == ("dense" if given else "params")
        assert mem.has_heatmaps("given") and st.has_heatmaps("given")
        assert mem.heatmap_size("given") == st.heatmap_size("given") == (GIVEN_SIZE if given else 48)
        assert mem.heatmap_truncate("given") == st.heatmap_truncate("given")
        a, b = mem.heatmap_affine("given"), st.heatmap_affine("given")
        assert a.dtype == b.dtype == np.float32 and np.array_equal(a, b)
        ca, cb = mem.heatmap_cameras("given", 2, 7), st.heatmap_cameras("given", 2, 7)
        assert np.array_equal(ca.K, cb.K) and ca.image_size == cb.image_size
        a, b = mem.heatmaps("given"), st.heatmaps("given")
        assert a.dtype == b.dtype == np.float32 and a.shape == b.shape and np.array_equal(a, b)
        assert (a[0, 20, 3:7] == 0).all() and a.max() > 0.2      # a joint not seen: an empty map
        views, frames = rng.integers(0, 4, 50), rng.integers(0, T, 50)
        assert np.array_equal(mem.heatmaps_at("given", views, frames), st.heatmaps_at("given", views, frames))
        a, b = (s.heatmaps("given", views=[3, 1], frames=[0, 39, 12]) for s in (mem, st))
        assert np.array_equal(a, b)
        if not given:
            assert np.array_equal(mem._read_small("given", "heatmap_params"), st._read_small("given", "heatmap_params"))
    assert not hasattr(mem, "gt3d") and not hasattr(mem, "has_gt3d")
    with pytest.raises(DwbenchError, match="view/frame index out of range"):
        mem.heatmaps_at("given", [4], [0])
    with pytest.raises(DwbenchError, match="no 2D source 'gt'"):
        mem.keypoints("gt")


def test_predict_writes_nothing(s9, arrays, tmp_path, monkeypatch, one_torch_thread):
    """No temporary folder, no HDF5 file, nothing in the working folder."""
    import h5py

    kw = dict(_inputs(s9, arrays, True), input="sparse", interval=2, ablation="fusion")
    dwbench.predict("densewarper", **kw)        # first use: whatever a method caches is in place
    empty = tmp_path / "tmp"
    cwd = tmp_path / "cwd"
    empty.mkdir()
    cwd.mkdir()
    monkeypatch.setattr(tempfile, "tempdir", str(empty))
    monkeypatch.setenv("TMPDIR", str(empty))
    monkeypatch.chdir(cwd)

    def no_file(*args, **kwargs):
        raise AssertionError(f"h5py.File{args} was called")

    monkeypatch.setattr(h5py, "File", no_file)
    for method, opts in (("densewarper", kw), ("triangulate", dict(_inputs(s9, arrays, False), input="full"))):
        out = dwbench.predict(method, **opts)
        assert np.isfinite(out.poses).any()
    assert os.listdir(empty) == [] and os.listdir(cwd) == []


def _nan_camera(cams):
    c = cams[1]
    bad = Camera(K=c.K.copy(), R=c.R.copy(), t=c.t.copy(), dist=c.dist.copy(), dist_model=c.dist_model,
                 image_size=c.image_size, name=c.name)
    bad.K[0, 0] = np.nan                         # a camera changed after its own checks
    return [cams[0], bad, *cams[2:]]


def _skewed_camera(cams):
    c = cams[2]
    bad = Camera(K=c.K, R=c.R.copy(), t=c.t, dist=c.dist, dist_model=c.dist_model, image_size=c.image_size,
                 name=c.name)
    bad.R[0, 0] += 0.1
    return [*cams[:2], bad, *cams[3:]]


def _pinhole(cams):
    c = cams[0]
    return [Camera(K=c.K, R=c.R, t=c.t, dist_model="none", image_size=c.image_size, name=c.name), *cams[1:]]


def _with(kp=None, conf=None):
    def change(ins):
        if kp is not None:
            ins["keypoints"] = kp(ins["keypoints"].copy())
        if conf is not None:
            ins["confidence"] = conf(ins["confidence"].copy())
        return ins
    return change


def _set(a, index, value):
    a[index] = value
    return a


# both routes refuse these with the same one-line message
SAME = {"nan camera": (lambda ins: {**ins, "cameras": _nan_camera(ins["cameras"])},
                       "S0/given_0/cameras/K has NaN or inf values"),
        "not a rotation": (lambda ins: {**ins, "cameras": _skewed_camera(ins["cameras"])},
                           "S0/given_0: camera '58860488': R is not a rotation matrix"),
        "mixed distortion": (lambda ins: {**ins, "cameras": _pinhole(ins["cameras"])},
                             "S0/given_0: all cameras of a sequence must share one distortion model"),
        "inf keypoint": (_with(kp=lambda a: _set(a, (0, 3, 2, 0), np.inf)),
                         "S0/given_0: source 'given' has infinite keypoints"),
        "nan confidence": (_with(conf=lambda a: _set(a, (2, 1, 5), np.nan)),
                           "S0/given_0/sources/given/confidence has NaN or inf values"),
        "negative confidence": (_with(conf=lambda a: _set(a, (2, 1, 5), -0.5)),
                                "S0/given_0/sources/given/confidence has below 0.0 values"),
        "fps": (lambda ins: {**ins, "fps": 0.0}, "S0/given_0: frame rate must be positive, got 0.0"),
        "heatmap size": (lambda ins: {**ins, "heatmap_size": 2},
                         "heatmap size must be >= 4 px and crop size >= 1 px, got 2, 256")}


@pytest.mark.parametrize("case", list(SAME))
def test_bad_inputs_give_the_same_one_line_error(s9, arrays, tmp_path, case):
    change, says = SAME[case]
    ins = change(_inputs(s9, arrays, False))
    kw = {"input": "sparse", "interval": 2}
    with pytest.raises(DwbenchError) as new:
        dwbench.predict("triangulate", **ins, **kw)
    with pytest.raises(DwbenchError) as old:
        old_route(tmp_path, "triangulate", **ins, **kw)
    assert new.value.message == old.value.message
    assert new.value.message.startswith(says) and "\n" not in str(new.value)
    assert new.value.path is None                  # no file to name


# refused in one line now; the store route failed on these deep in the writer (or with a ground-truth message)
NEW = {"joints": (lambda ins: {**ins, "keypoints": ins["keypoints"][:, :, :16],
                               "confidence": ins["confidence"][:, :, :16]},
                  "S0/given_0: 16 joints, dwbench reads the 17 h36m17 joints"),
       "no frames": (lambda ins: {**ins, "keypoints": ins["keypoints"][:, :0], "confidence": ins["confidence"][:, :0]},
                     "S0/given_0: source 'given' keypoints must be (V=4, T, J, 2) with T >= 1"),
       "non-square heatmaps": (lambda ins: {**ins, "heatmaps": ins["heatmaps"][..., :-1]},
                               "S0/given_0: source 'given' heatmaps must be (V=4, T=40, J=17, H, W) with H = W"),
       "heatmaps of other frames": (lambda ins: {**ins, "heatmaps": ins["heatmaps"][:, :-1]},
                                    "S0/given_0: source 'given' heatmaps must be (V=4, T=40, J=17, H, W)"),
       "affine shape": (lambda ins: {**ins, "heatmap_affine": ins["heatmap_affine"].reshape(4, T, 3, 2)},
                        "S0/given_0: source 'given' heatmap_affine must be (V=4, T=40, 2, 3)"),
       "nan affine": (lambda ins: {**ins, "heatmap_affine": _set(ins["heatmap_affine"].copy(), (1, 2, 0, 0), np.nan)},
                      "S0/given_0: source 'given' heatmap_affine has NaN or inf values"),
       "dist lengths": (lambda ins: {**ins, "cameras": [
           Camera(K=c.K, R=c.R, t=c.t, dist=np.zeros(8 if v else 5), dist_model="opencv", image_size=c.image_size)
           for v, c in enumerate(ins["cameras"])]},
           "S0/given_0: all cameras of a sequence must have the same number of distortion coefficients, got 5, 8")}


@pytest.mark.parametrize("case", list(NEW))
def test_bad_shapes_are_one_line_errors(s9, arrays, case):
    change, says = NEW[case]
    with pytest.raises(DwbenchError) as e:
        dwbench.predict("densewarper", **change(_inputs(s9, arrays, True)), input="sparse", interval=2,
                        ablation="fusion")
    assert str(e.value).startswith(says) and "\n" not in str(e.value)
