"""`dwbench prepare custom`: OpenCV calibrations, COCO / mmpose / npy detections and frame timing -> a store that
`dwbench run` scores, or only predicts on where there is no ground truth. The files are written in their
published layouts (cv2.FileStorage YAML, COCO JSON, mmpose inferencer JSON); projections are checked against
OpenCV itself."""

from __future__ import annotations

import json

import cv2
import h5py
import numpy as np
import pytest
from click.testing import CliRunner
from geometry_cases import random_camera, random_poses

from dwbench.cli import cli
from dwbench.data.converters.custom import prepare_custom
from dwbench.data.converters.opencv_rig import read_rig
from dwbench.data.specs import skeleton
from dwbench.data.store import open_store
from dwbench.errors import DwbenchError
from dwbench.geometry.camera import Camera, load_h36m_cameras, project, undistort_points

H36M = skeleton("h36m17").names
COCO = skeleton("coco17").names
# each COCO-17 keypoint drawn at an h36m17 joint: the face points at the head (so that their midpoint, the
# derived head, is the head), the nose at neck_nose, the limbs at themselves
COCO_AT = [H36M.index(n) for n in ["neck_nose", *["head"] * 4, *COCO[5:]]]
DIRECT = [H36M.index(n) for n in H36M if n not in ("spine", "thorax")]  # joints COCO gives without approximation
# of those, the ones copied from a COCO keypoint of the same point (the pelvis of random points is not mid-hips)
COPIED = [j for j in DIRECT if H36M[j] != "pelvis"]
CRITERIA = (cv2.TERM_CRITERIA_COUNT | cv2.TERM_CRITERIA_EPS, 200, 1e-15)


def _dist(rng, n: int) -> np.ndarray:
    if n == 4:  # fisheye k1..k4
        return rng.uniform(-0.05, 0.05, 4)
    d = np.r_[rng.uniform(-0.3, 0.1), rng.uniform(-0.1, 0.2), rng.uniform(-2e-3, 2e-3, 2), rng.uniform(-0.02, 0.02),
              rng.uniform(-0.05, 0.05, 3), rng.uniform(-1e-3, 1e-3, 4)]
    return d[:n]


def _spread(cam: Camera, rng, n: int) -> np.ndarray:
    """(n, 3) world mm points 2-6 m in front of ``cam`` across its whole field (normalised |x|, |y| <= 0.45)."""
    z = rng.uniform(2000.0, 6000.0, n)
    Xc = np.stack([rng.uniform(-0.45, 0.45, n) * z, rng.uniform(-0.45, 0.45, n) * z, z], axis=-1)
    return (Xc - cam.t) @ cam.R


# -- the camera model against OpenCV ------------------------------------------------------------------------------

@pytest.mark.parametrize("model, n", [("opencv", 4), ("opencv", 5), ("opencv", 8), ("opencv", 12), ("fisheye", 4)])
def test_from_opencv_projects_and_undistorts_as_opencv(model, n):
    rng = np.random.default_rng(n + (model == "fisheye"))
    for _ in range(3):
        base = random_camera(rng)
        rvec, _ = cv2.Rodrigues(base.R)
        d = _dist(rng, n)
        cam = Camera.from_opencv(base.K, d, rvec=rvec.ravel(), t=base.t, image_size=(1000, 1000), name="c",
                                 model=model)
        np.testing.assert_allclose(cam.R, base.R, atol=1e-12)                # our Rodrigues is OpenCV's
        X = _spread(base, rng, 200)
        if model == "fisheye":
            ref, _ = cv2.fisheye.projectPoints(X.reshape(-1, 1, 3), rvec, base.t.reshape(3, 1), base.K, d)
        else:
            ref, _ = cv2.projectPoints(X.reshape(-1, 1, 3), rvec, base.t, base.K, d)
        uv = project(cam, X)
        np.testing.assert_allclose(uv, ref.reshape(-1, 2), atol=1e-6)
        assert np.abs(uv - project(cam, X, distortion=False)).max() > 2.0     # the distortion matters
        # undistortion (what triangulation applies) inverts it, as OpenCV's does
        if model == "fisheye":
            und = cv2.fisheye.undistortPoints(uv.reshape(-1, 1, 2), base.K, d, P=base.K, criteria=CRITERIA)
        else:
            und = cv2.undistortPoints(uv.reshape(-1, 1, 2), base.K, d, None, base.K, criteria=CRITERIA)
        np.testing.assert_allclose(undistort_points(cam, uv), und.reshape(-1, 2), atol=1e-6)
        np.testing.assert_allclose(undistort_points(cam, uv), project(cam, X, distortion=False), atol=1e-6)


def test_from_opencv_units_zero_distortion_and_refusals():
    K = np.diag([1000.0, 1000.0, 1.0])
    cam = Camera.from_opencv(K, [0, 0, 0, 0, 0], R=np.eye(3), t=[0.1, 0.2, 3.0], units="m")
    np.testing.assert_allclose(cam.t, [100.0, 200.0, 3000.0])
    assert cam.dist_model == "none"                                            # zero Brown-Conrady = pinhole
    assert Camera.from_opencv(K, None, R=np.eye(3), t=[0, 0, 1], model="fisheye").dist_model == "fisheye"
    with pytest.raises(DwbenchError, match="exactly one"):
        Camera.from_opencv(K, None, R=np.eye(3), rvec=[0, 0, 0], t=[0, 0, 1])
    with pytest.raises(DwbenchError, match="5 or 8 or 12 coefficients"):
        Camera.from_opencv(K, np.full(14, 0.01), R=np.eye(3), t=[0, 0, 1])      # the tilted model
    with pytest.raises(DwbenchError, match="units"):
        Camera.from_opencv(K, None, R=np.eye(3), t=[0, 0, 1], units="inch")


# -- calibration files ---------------------------------------------------------------------------------------------

def write_rig_yaml(path, cams: list[Camera], dists, *, rvec: bool = False, model: str | None = None, units=None,
                   scale: float = 1.0):
    """``cams`` (K, R, t) with OpenCV coefficients ``dists`` in the layout ``camera_<name>: {K, dist, R|rvec, t,
    image_size}``, written by cv2.FileStorage; t divided by ``scale`` (mm per unit)."""
    fs = cv2.FileStorage(str(path), cv2.FILE_STORAGE_WRITE)
    if units:
        fs.write("units", units)
    for c, d in zip(cams, dists):
        fs.startWriteStruct(f"cam_{c.name}", cv2.FileNode_MAP)
        fs.write("K", c.K)
        fs.write("dist", np.asarray(d, dtype=np.float64).reshape(1, -1))
        if rvec:
            fs.write("rvec", cv2.Rodrigues(c.R)[0])
        else:
            fs.write("R", c.R)
        fs.write("t", (c.t / scale).reshape(3, 1))
        fs.startWriteStruct("image_size", cv2.FileNode_SEQ)
        for v in c.image_size:
            fs.write("", int(v))
        fs.endWriteStruct()
        if model:
            fs.write("model", model)
        fs.endWriteStruct()
    fs.release()
    return path


def test_read_rig_yaml_and_json_give_the_written_cameras(tmp_path):
    rng = np.random.default_rng(7)
    cams = [random_camera(rng, name=str(i)) for i in range(3)]
    dists = [_dist(rng, n) for n in (5, 8, 5)]
    for kwargs in (dict(), dict(rvec=True, units="m", scale=1000.0)):
        rig = read_rig(write_rig_yaml(tmp_path / "rig.yaml", cams, dists, **kwargs))
        assert [c.name for c in rig] == ["cam_0", "cam_1", "cam_2"]
        for c, r in zip(cams, rig):
            np.testing.assert_allclose(r.K, c.K)
            np.testing.assert_allclose(r.R, c.R, atol=1e-12)
            np.testing.assert_allclose(r.t, c.t, atol=1e-9)
            assert r.image_size == c.image_size and r.dist_model == "opencv" and r.dist.size == 8
        np.testing.assert_array_equal(rig[0].dist, np.r_[dists[0], 0, 0, 0])   # padded: one model per store
    # the same rig as JSON, a 'cameras' list
    doc = {"units": "mm", "cameras": [{"name": c.name, "K": c.K.tolist(), "dist": list(d), "R": c.R.tolist(),
                                       "t": c.t.tolist(), "image_size": list(c.image_size)}
                                      for c, d in zip(cams, dists)]}
    (tmp_path / "rig.json").write_text(json.dumps(doc))
    X = random_poses(rng, (20,))
    for a, b in zip(read_rig(tmp_path / "rig.json"), read_rig(tmp_path / "rig.yaml")):
        np.testing.assert_allclose(project(a, X), project(b, X), atol=1e-9)
    fish = read_rig(write_rig_yaml(tmp_path / "fish.yaml", cams, [_dist(rng, 4)] * 3, model="fisheye"))
    assert {c.dist_model for c in fish} == {"fisheye"}


# -- the end-to-end path on real motion and the real Human3.6M cameras ----------------------------------------------

def _as_opencv(c: Camera) -> np.ndarray:
    """The Human3.6M lens in OpenCV's order (its tangential terms differ slightly from Brown-Conrady's: ~0.15 px)."""
    k1, k2, k3, a, b = c.dist
    return np.array([k1, k2, b, a, k3])


def _coco_file(path, uv: np.ndarray, frames, *, score: float = 0.9, timestamps=None, extra=None):
    """A COCO keypoint file: images for ``frames``, one annotation per detected frame (``uv`` (T, 17, 2) h36m17 px,
    NaN rows = no detection); ``extra`` (frame -> list of (keypoints (17, 2) coco, score)) adds people."""
    images, anns = [], []
    for i, t in enumerate(frames):
        img = {"id": 500 + int(t), "file_name": f"cam/frame_{int(t):06d}.jpg"}
        if timestamps is not None:
            img["timestamp_ms"] = float(timestamps[i])
        images.append(img)
        people = [] if np.isnan(uv[i]).any() else [(uv[i][COCO_AT], score)]
        people += (extra or {}).get(int(t), [])
        for kp, s in people:
            k = np.concatenate([kp, np.full((17, 1), 0.8)], axis=1)
            anns.append({"id": len(anns), "image_id": 500 + int(t), "category_id": 1, "keypoints": k.ravel().tolist(),
                         "score": s, "num_keypoints": 17})
    cats = [{"id": 1, "name": "person", "keypoints": ["nose", "left_eye", "right_eye", "left_ear", "right_ear",
                                                      "left_shoulder", "right_shoulder", "left_elbow", "right_elbow",
                                                      "left_wrist", "right_wrist", "left_hip", "right_hip",
                                                      "left_knee", "right_knee", "left_ankle", "right_ankle"]}]
    path.write_text(json.dumps({"images": images, "annotations": anns, "categories": cats}))
    return path


@pytest.fixture(scope="module")
def recording(motion_dir, tmp_path_factory):
    """Real S9 motion seen by the real S9 cameras: calibration YAML, COCO files with 1 px noise and gaps (view 1
    misses frames 30-39, views 2 and 3 frames 60-64), the GT npy."""
    from dwbench.data.motion import motion_sequences

    seq = next(motion_sequences(motion_dir, ["S9"], max_frames=120))
    d = tmp_path_factory.mktemp("custom")
    write_rig_yaml(d / "rig.yaml", seq.cameras, [_as_opencv(c) for c in seq.cameras])
    rng = np.random.default_rng(0)
    T = seq.n_frames
    files, missing = [], np.zeros((4, T), bool)
    missing[1, 30:40] = True
    missing[2:4, 60:65] = True
    for v, cam in enumerate(seq.cameras):
        uv = project(cam, seq.gt3d) + rng.normal(0.0, 1.0, (T, 17, 2))     # dwbench's own (Human3.6M) projection
        uv[missing[v]] = np.nan
        files.append(_coco_file(d / f"view{v}.json", uv, range(T)))
    np.save(d / "gt.npy", seq.gt3d)
    return {"dir": d, "seq": seq, "files": files, "missing": missing}


def _prepare(rec, out, *extra):
    args = ["prepare", "custom", "--calibration", str(rec["dir"] / "rig.yaml"),
            *[a for f in rec["files"] for a in ("--keypoints", str(f))], "--quiet", "--jobs", "1", "--out", str(out),
            *extra]
    return CliRunner().invoke(cli, args)


def _run(store, out):
    return CliRunner().invoke(cli, ["run", "--store", str(store), "--method", "triangulate", "--input", "full",
                                    "--source", "detections", "--quiet", "--out", str(out)])


def test_prepare_custom_then_triangulate_scores_a_small_error(recording, tmp_path):
    r = _prepare(recording, tmp_path / "s.h5", "--gt3d", str(recording["dir"] / "gt.npy"), "--action", "Walking",
                 "--subject", "me")
    assert r.exit_code == 0, r.output
    with open_store(tmp_path / "s.h5") as store:
        seq = store.sequence("me/Walking_0")
        assert store.dataset == "custom" and store.has_gt3d and seq.n_frames == 120
        kp, conf = seq.keypoints("detections")
        assert np.all(np.isfinite(kp)) and np.all(np.isfinite(conf))
        miss = recording["missing"]
        assert np.all(conf[miss] == 0) and np.all(conf[~miss] > 0)            # a gap is confidence 0, not NaN
        np.testing.assert_allclose(kp[1, 35], [[499.5, 499.5]] * 17)          # the documented placeholder
        hm = seq.heatmaps("detections", views=[1], frames=[29, 35])[0]        # (2, 17, 64, 64)
        assert np.all(hm[1] == 0)                                            # no detection: empty maps
        peak = hm[0].max(axis=(-2, -1))                                      # amplitude = confidence, sampled
        assert np.all(peak <= conf[1, 29] + 1e-3) and np.all(peak > 0.95 * conf[1, 29])  # off-centre on the grid
        np.testing.assert_allclose(seq.gt3d, recording["seq"].gt3d)
    r = _run(tmp_path / "s.h5", tmp_path / "run")
    assert r.exit_code == 0, r.output
    m = json.loads((tmp_path / "run" / "metrics.json").read_text())
    assert m["n_frames"] == 120 and "no_gt3d" not in m
    assert np.isfinite(m["mpjpe_mm"]["avg"]) and m["mpjpe_mm"]["avg"] < 20.0, m["mpjpe_mm"]
    with h5py.File(tmp_path / "run" / "predictions.h5") as f:
        pred, gt = f["sequences/me/Walking_0/pred3d"][()], f["sequences/me/Walking_0/gt3d"][()]
    err = np.linalg.norm(pred - gt, axis=-1)
    # joints COCO has (or gives by midpoint) are exact up to the 1 px noise, also in the frames with gaps
    assert err[:, DIRECT].mean() < 10.0 and err[60:65, DIRECT].mean() < 15.0, err[:, DIRECT].mean()
    assert err[:, [H36M.index("spine"), H36M.index("thorax")]].mean() > err[:, DIRECT].mean()  # the approximation


def test_without_ground_truth_the_run_predicts_and_says_why_it_scores_nothing(recording, tmp_path):
    assert _prepare(recording, tmp_path / "gt.h5", "--gt3d", str(recording["dir"] / "gt.npy")).exit_code == 0
    assert _run(tmp_path / "gt.h5", tmp_path / "with").exit_code == 0
    r = _prepare(recording, tmp_path / "nogt.h5")
    assert r.exit_code == 0, r.output
    with open_store(tmp_path / "nogt.h5") as store:
        seq = store.sequence(store.sequence_names()[0])
        assert not store.has_gt3d and not seq.has_gt3d and np.isnan(seq.gt3d).all()
    r = _run(tmp_path / "nogt.h5", tmp_path / "without")
    assert r.exit_code == 0, r.output
    assert r.output.count("\n") == 1 and "no ground truth" in r.output and "MPJPE" not in r.output
    m = json.loads((tmp_path / "without" / "metrics.json").read_text())
    assert m["mpjpe_mm"] is None and m["n_frames"] == 0 and "no error can be computed" in m["no_gt3d"]
    with h5py.File(tmp_path / "without" / "predictions.h5") as a, h5py.File(tmp_path / "with" / "predictions.h5") as b:
        name = "sequences/custom/recording_0/pred3d"
        assert np.all(np.isfinite(a[name][()]))
        np.testing.assert_array_equal(a[name][()], b[name][()])               # the same poses, GT or not
    r = CliRunner().invoke(cli, ["report", str(tmp_path / "without")])
    assert r.exit_code == 2 and "no ground truth" in r.output and r.output.strip().count("\n") == 0
    r = CliRunner().invoke(cli, ["report", str(tmp_path / "without"), str(tmp_path / "with")])
    assert r.exit_code == 0 and "without had no ground truth 3D" in r.output
    r = CliRunner().invoke(cli, ["inspect", str(tmp_path / "nogt.h5"), "--json"])
    assert json.loads(r.output)["sources"]["detections"]["mean_error_px"] is None
    for extra, match in ((["--source", "gt"], "give --gt3d"), (["--split", "train"], "needs ground truth")):
        r = _prepare(recording, tmp_path / "x.h5", *extra)
        assert r.exit_code == 2 and match in r.output, r.output


# -- timing, people, formats ---------------------------------------------------------------------------------------

def _small_rig(tmp_path):
    cams = load_h36m_cameras("S9")
    write_rig_yaml(tmp_path / "rig.yaml", cams, [_as_opencv(c) for c in cams])
    return read_rig(tmp_path / "rig.yaml")


def test_interleaved_timestamps_land_on_each_views_own_frames(tmp_path):
    """4 cameras fired in turn, each at 12.5 Hz, timestamps with a few ms of jitter, into a 50 Hz store: view j has
    frames 4i + j only (mmpose inferencer JSON for views 0-1, COCO for 2-3)."""
    rig = _small_rig(tmp_path)
    rng = np.random.default_rng(3)
    T, fps, t0 = 40, 50.0, 1.7e6
    X = random_poses(rng, (T, 17))
    files, truth = [], {}
    for v, cam in enumerate(rig):
        frames = np.arange(v, T, 4)
        ts = t0 + frames * 1000.0 / fps + rng.uniform(-4, 4, frames.size)
        uv = project(cam, X[frames])
        truth[v] = (frames, uv)
        if v < 2:
            entries = [{"frame_id": int(100 + i), "timestamp_ms": float(t),
                        "instances": [{"keypoints": uv[i][COCO_AT].tolist(), "keypoint_scores": [0.9] * 17,
                                       "bbox": [0, 0, 10, 10], "bbox_score": 0.99}]}
                       for i, t in enumerate(ts)]
            path = tmp_path / f"mmpose{v}.json"
            path.write_text(json.dumps(entries))
        else:
            path = _coco_file(tmp_path / f"coco{v}.json", uv, frames, timestamps=ts)
        files.append(path)
    out = prepare_custom(tmp_path / "rig.yaml", files, tmp_path / "s.h5", timing="timestamp", fps=fps, quiet=True,
                         jobs=1, t0_ms=t0)
    with open_store(out) as store:
        kp, conf = store.sequence(store.sequence_names()[0]).keypoints("detections")
    assert kp.shape == (4, T, 17, 2)
    for v, (frames, uv) in truth.items():
        seen = np.flatnonzero(conf[v].max(axis=-1) > 0)
        np.testing.assert_array_equal(seen, frames)
        np.testing.assert_allclose(kp[v, frames][:, COPIED], uv[:, COPIED], atol=1e-3)
    with pytest.raises(DwbenchError, match="before t0"):
        prepare_custom(tmp_path / "rig.yaml", files, tmp_path / "e.h5", timing="timestamp", t0_ms=t0 + 500, quiet=True)
    with pytest.raises(DwbenchError, match="fall on frame"):
        prepare_custom(tmp_path / "rig.yaml", files, tmp_path / "e.h5", timing="timestamp", fps=5.0, quiet=True)


def test_several_people_the_highest_score_is_kept(tmp_path):
    rig = _small_rig(tmp_path)
    rng = np.random.default_rng(4)
    X = random_poses(rng, (6, 17))
    other = random_poses(rng, (17,)) + [400.0, 0.0, 0.0]
    files = []
    for v, cam in enumerate(rig):
        uv = project(cam, X)
        decoy = project(cam, other)[COCO_AT]
        extra = {1: [(decoy, 0.5)], 2: [(decoy, 0.97)]}                        # frame 2: the decoy wins
        if v % 2:
            files.append(_coco_file(tmp_path / f"v{v}.json", uv, range(6), score=0.9, extra=extra))
        else:
            entries = [{"frame_id": t, "instances": [
                {"keypoints": uv[t][COCO_AT].tolist(), "keypoint_scores": [0.9] * 17, "bbox_score": 0.9},
                *[{"keypoints": d.tolist(), "keypoint_scores": [0.9] * 17, "bbox_score": s}
                  for d, s in extra.get(t, [])]]} for t in range(6)]
            (tmp_path / f"v{v}.json").write_text(json.dumps(entries))
            files.append(tmp_path / f"v{v}.json")
    out = prepare_custom(tmp_path / "rig.yaml", files, tmp_path / "s.h5", quiet=True, jobs=1)
    with open_store(out) as store:
        kp, _ = store.sequence(store.sequence_names()[0]).keypoints("detections")
    for v, cam in enumerate(rig):
        np.testing.assert_allclose(kp[v, 1, COPIED], project(cam, X[1])[COPIED], atol=1e-3)   # 0.9 beats 0.5
        np.testing.assert_allclose(kp[v, 2, COPIED], project(cam, other)[COPIED], atol=1e-3)  # 0.97 beats 0.9


def test_npy_views_with_nan_gaps_read_as_confidence_zero(tmp_path):
    rig = _small_rig(tmp_path)
    rng = np.random.default_rng(5)
    X = random_poses(rng, (10, 17))
    a = np.stack([np.concatenate([project(c, X)[:, COCO_AT], np.full((10, 17, 1), 0.7)], axis=-1) for c in rig])
    a[2, 4] = np.nan
    np.save(tmp_path / "views.npy", a)
    out = prepare_custom(tmp_path / "rig.yaml", [tmp_path / "views.npy"], tmp_path / "s.h5", quiet=True, jobs=1)
    with open_store(out) as store:
        kp, conf = store.sequence(store.sequence_names()[0]).keypoints("detections")
    assert conf.shape == (4, 10, 17) and np.all(conf[2, 4] == 0) and np.all(np.isfinite(kp))
    np.testing.assert_allclose(conf[0, 0], 0.7)                                # derived joints: min of sources
    np.testing.assert_allclose(kp[1, 3, COPIED], project(rig[1], X[3])[COPIED], atol=1e-3)


# -- every bad file is one line naming it, exit status 2 -----------------------------------------------------------

def _bad_cases(tmp_path):
    rig = _small_rig(tmp_path)
    good = []
    for v, cam in enumerate(rig):
        uv = project(cam, random_poses(np.random.default_rng(v), (4, 17)))
        good.append(_coco_file(tmp_path / f"good{v}.json", uv, range(4)))
    (tmp_path / "broken.yaml").write_text("%YAML:1.0\ncamera_0: {K: [1, 2\n")
    (tmp_path / "no_t.yaml").write_text("%YAML:1.0\ncamera_0:\n  K: [1000, 0, 500, 0, 1000, 500, 0, 0, 1]\n"
                                        "  R: [1, 0, 0, 0, 1, 0, 0, 0, 1]\n  image_size: [1000, 1000]\n")
    (tmp_path / "typo.yaml").write_text("%YAML:1.0\ncamera_0:\n  K: [1000, 0, 500, 0, 1000, 500, 0, 0, 1]\n"
                                        "  R: [1, 0, 0, 0, 1, 0, 0, 0, 1]\n  t: [0, 0, 1]\n  dsit: [0.1, 0, 0, 0, 0]\n"
                                        "  image_size: [1000, 1000]\n")
    (tmp_path / "broken.json").write_text('{"cameras": [{"K": [[1, 0, 0]')
    (tmp_path / "short.json").write_text(json.dumps({"images": [{"id": 1, "file_name": "f1.jpg"}],
                                                     "annotations": [{"image_id": 1, "keypoints": [1, 2, 1]}]}))
    rigf = str(tmp_path / "rig.yaml")
    return [
        ([str(tmp_path / "broken.yaml"), *good], "broken.yaml", "cannot parse"),
        ([str(tmp_path / "no_t.yaml"), *good], "no_t.yaml", "no translation"),
        ([str(tmp_path / "typo.yaml"), *good], "typo.yaml", "unknown field 'dsit'"),
        ([str(tmp_path / "broken.json"), *good], "broken.json", "not valid JSON"),
        ([rigf, *good[:3], tmp_path / "short.json"], "short.json", "must be 51 numbers"),
        ([rigf, *good[:3]], "4 cameras in the calibration but 3 views", "4 cameras"),
        ([rigf, *good[:3], tmp_path / "missing.json"], "missing.json", "not found"),
    ]


def test_bad_files_are_refused_in_one_line(tmp_path):
    for files, name, match in _bad_cases(tmp_path):
        calib, *kps = files
        args = ["prepare", "custom", "--calibration", calib, *[a for k in kps for a in ("--keypoints", str(k))],
                "--quiet", "--jobs", "1", "--out", str(tmp_path / "bad.h5")]
        r = CliRunner().invoke(cli, args)
        assert r.exit_code == 2, (name, r.output)
        assert r.output.strip().count("\n") == 0 and name in r.output and match in r.output, r.output
        assert not (tmp_path / "bad.h5").exists()
