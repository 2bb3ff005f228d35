"""Converters of the published Human3.6M / MPI-INF-3DHP formats, on the real fixtures and on files written here
in the exact layouts; expected values come from direct formulas (camera equations, index tables of formats.md)."""

from __future__ import annotations

import json
import pickle

import h5py
import numpy as np
import pytest
import scipy.io

from dwbench.data.converters.calibration import write_calibration
from dwbench.data.converters.h36m_toolbox import load_camera_data, load_toolbox
from dwbench.data.converters.mmpose import load_mmpose_h36m, parse_imgname
from dwbench.data.converters.mpi_inf_3dhp import fit_intrinsics, load_mpi_inf_3dhp
from dwbench.data.converters.rig import load_rig, place_in_rig, rig_frame
from dwbench.data.converters.videopose3d import load_videopose3d, source_name
from dwbench.errors import DwbenchError
from dwbench.geometry.camera import Camera, load_h36m_cameras, project

H36M32_TO_17 = [0, 1, 2, 3, 6, 7, 8, 12, 13, 14, 15, 17, 18, 19, 25, 26, 27]          # formats.md A.1
MPI28_TO_H36M17 = [4, 23, 24, 25, 18, 19, 20, 3, 5, 6, 7, 9, 10, 11, 14, 15, 16]       # formats.md C.5
MPI17_TO_H36M17 = [14, 8, 9, 10, 11, 12, 13, 15, 1, 16, 0, 5, 6, 7, 2, 3, 4]


def _poses(rng, T, J, scale=1.0):
    """Random poses (T, J, 3) around a pelvis 0.9 m above the H36M world origin (units of ``scale`` * mm)."""
    return ((rng.normal(size=(T, J, 3)) * [150, 150, 300] + [0, 0, 900]) * scale).astype(np.float32)


# -- VideoPose3D ---------------------------------------------------------------------------------------------

@pytest.fixture
def vp3d(tmp_path):
    rng = np.random.default_rng(0)
    X = {"S9": {"Walking 1": _poses(rng, 12, 32, 1e-3), "TakingPhoto": _poses(rng, 8, 32, 1e-3)},
         "S1": {"Directions": _poses(rng, 5, 32, 1e-3)}}
    p3 = tmp_path / "data_3d_h36m.npz"
    np.savez_compressed(p3, positions_3d=X)
    cpn, gt, coco = {}, {}, {}
    for s, acts in X.items():
        cams = load_h36m_cameras(s)
        cpn[s], gt[s], coco[s] = {}, {}, {}
        for a, pos in acts.items():
            two_d = [project(c, pos[:, H36M32_TO_17] * 1000).astype(np.float32) for c in cams]
            # camera 2 has 3 extra frames, camera 3 is one frame short of the mocap
            cpn[s][a] = [two_d[0], two_d[1], np.concatenate([two_d[2], two_d[2][:3]]), two_d[3][:-1]]
            gt[s][a] = two_d
            coco[s][a] = [rng.uniform(0, 1000, size=(len(pos), 17, 2)).astype(np.float32) for _ in cams]
    cpn["S2"] = {"Walking 1": [np.zeros((3, 17, 2))] * 4}                         # unlabelled subject in 2D only
    files = {}
    for name, pos, meta in (("cpn_ft_h36m_dbb", cpn, {"layout_name": "h36m", "num_joints": 17}),
                            ("gt", gt, {"num_joints": 17}),
                            ("detectron_pt_coco", coco, {"layout_name": "coco", "num_joints": 17})):
        files[name] = tmp_path / f"data_2d_h36m_{name}.npz"
        np.savez_compressed(files[name], positions_2d=pos, metadata=meta)
    return X, p3, files, coco


def test_videopose3d(vp3d):
    X, p3, files, coco = vp3d
    seqs = {s.name: s for s in load_videopose3d(p3, list(files.values()))}
    assert sorted(seqs) == ["S1/Directions_0", "S9/Photo_0", "S9/Walking_1"]
    s = seqs["S9/Walking_1"]
    # cut to the shortest camera (11 frames); mm; h36m17 subset by formats.md's index list
    np.testing.assert_allclose(s.gt3d, X["S9"]["Walking 1"][:11, H36M32_TO_17] * 1000, rtol=1e-6)
    assert s.fps == 50.0 and s.split == "test" and [c.name for c in s.cameras] == [c.name for c in
                                                                                   load_h36m_cameras("S9")]
    assert sorted(s.sources) == ["cpn", "detectron_coco", "gt2d"]
    for name in ("cpn", "gt2d"):
        np.testing.assert_allclose(s.sources[name].keypoints, np.stack([project(c, s.gt3d) for c in s.cameras]),
                                   atol=1e-3)
    # COCO -> h36m17: r_hip <- COCO 12, pelvis = mean of COCO hips 11, 12, spine confidence 0
    kc = coco["S9"]["Walking 1"][1][:11]
    det = s.sources["detectron_coco"]
    np.testing.assert_allclose(det.keypoints[1, :, 1], kc[:, 12])
    np.testing.assert_allclose(det.keypoints[1, :, 0], 0.5 * (kc[:, 11] + kc[:, 12]), rtol=1e-6)
    assert det.confidence[1, 0, 7] == 0 and det.confidence[1, 0, 0] == 1
    assert seqs["S9/Photo_0"].n_frames == 7
    assert source_name("data_2d_h36m_detectron_ft_h36m.npz") == "detectron"
    only_s1 = load_videopose3d(p3, subjects=["S1"])
    assert [q.name for q in only_s1] == ["S1/Directions_0"] and not only_s1[0].sources


def test_videopose3d_errors(vp3d, tmp_path):
    X, p3, files, _ = vp3d
    with pytest.raises(DwbenchError, match="S7"):
        load_videopose3d(p3, subjects=["S7"])
    bad = tmp_path / "foreign.npz"
    np.savez(bad, something=np.zeros(3))
    with pytest.raises(DwbenchError, match="positions_3d") as e:
        load_videopose3d(bad)
    assert str(bad) in str(e.value)
    trunc = tmp_path / "trunc.npz"
    trunc.write_bytes(p3.read_bytes()[:100])
    with pytest.raises(DwbenchError, match="cannot read"):
        load_videopose3d(trunc)
    nan = dict(X)
    nan["S1"] = {"Directions": X["S1"]["Directions"].copy()}
    nan["S1"]["Directions"][0, 0, 0] = np.nan
    np.savez(tmp_path / "nan.npz", positions_3d=nan)
    with pytest.raises(DwbenchError, match="NaN"):
        load_videopose3d(tmp_path / "nan.npz")
    np.savez(tmp_path / "j.npz", positions_3d={"S1": {"Directions": np.zeros((3, 20, 3))}})
    with pytest.raises(DwbenchError, match="32"):
        load_videopose3d(tmp_path / "j.npz")
    odd = tmp_path / "data_2d_h36m_mystery.npz"
    np.savez(odd, positions_2d={"S1": {"Directions": [np.zeros((5, 13, 2))] * 4}}, metadata={"num_joints": 13})
    with pytest.raises(DwbenchError, match="13 joints"):
        load_videopose3d(p3, [odd], subjects=["S1"])


# -- H36M-Toolbox --------------------------------------------------------------------------------------------

def _toolbox_entries(cam_file, rng, drop=None):
    raw = pickle.load(open(cam_file, "rb"))
    X = _poses(rng, 6, 17).astype(np.float64)
    entries = []
    for cam in range(4):
        R, T, f, c, k, p, _ = raw[(9, cam + 1)]
        for i in range(6):
            if drop == (cam, i):
                continue
            Xc = (X[i] - T.ravel()) @ R.T
            entries.append({"image": f"s_09_act_14_subact_01_ca_0{cam + 1}/x_{i + 1:06d}.jpg",
                            "joints_2d": Xc[:, :2] / Xc[:, 2:] * f.ravel() + c.ravel(), "joints_3d": Xc,
                            "joints_vis": np.ones((17, 3)), "video_id": cam, "image_id": i + 1, "subject": 9,
                            "action": 14, "subaction": 1, "camera_id": cam, "source": "h36m"})
    return X, entries


def test_toolbox(shared_dir, tmp_path):
    cam_file = shared_dir / "fixtures" / "h36m_toolbox" / "camera_data.pkl"
    X, entries = _toolbox_entries(cam_file, np.random.default_rng(1), drop=(2, 5))
    pkl = tmp_path / "h36m_validation.pkl"
    pickle.dump(entries, open(pkl, "wb"))
    (s,) = load_toolbox(pkl, cam_file)
    assert s.name == "S9/Walking_1" and s.split == "test" and s.n_views == 4
    np.testing.assert_allclose(s.gt3d, X[:5], atol=1e-3)                   # frame 6 missing in view 2 -> dropped
    ref = load_h36m_cameras("S9")
    for a, b in zip(s.cameras, ref):                                        # same cameras as VideoPose3D's table
        np.testing.assert_allclose(a.P, b.P, rtol=1e-5, atol=1e-3)
        np.testing.assert_allclose(a.dist, b.dist, atol=1e-12)
        assert a.image_size == b.image_size
    cams = load_camera_data(cam_file)
    assert len(cams) == 28 and cams[(9, 0)].name == "54138969"


def test_toolbox_errors(shared_dir, tmp_path):
    cam_file = shared_dir / "fixtures" / "h36m_toolbox" / "camera_data.pkl"
    X, entries = _toolbox_entries(cam_file, np.random.default_rng(1))
    wrong = [dict(e, subject=11) for e in entries]                          # labels of S9 with S11's cameras
    pkl = tmp_path / "wrong.pkl"
    pickle.dump(wrong, open(pkl, "wb"))
    with pytest.raises(DwbenchError, match="disagree"):
        load_toolbox(pkl, cam_file)
    pickle.dump({"not": "a list"}, open(pkl, "wb"))
    with pytest.raises(DwbenchError, match="list of dicts"):
        load_toolbox(pkl, cam_file)
    pickle.dump(entries, open(pkl, "wb"))
    with pytest.raises(DwbenchError, match="S1"):
        load_toolbox(pkl, cam_file, subjects=["S1"])
    with pytest.raises(DwbenchError, match="camera"):
        load_toolbox(pkl)                                                   # no camera file, no camera dicts
    (tmp_path / "trunc.pkl").write_bytes(pkl.read_bytes()[:50])
    with pytest.raises(DwbenchError, match="cannot read pickle"):
        load_toolbox(tmp_path / "trunc.pkl", cam_file)


# -- mmpose --------------------------------------------------------------------------------------------------

def test_mmpose_fixture_world_matches_coco_json(shared_dir):
    d = shared_dir / "fixtures" / "mmpose" / "h36m"
    seqs = load_mmpose_h36m(d / "test_h36m_body3d.npz", d / "cameras.pkl")
    assert [s.name for s in seqs] == ["S1/Directions_1", "S5/SittingDown_0", "S7/Greeting_0", "S8/WalkDog_1"]
    coco = json.loads((d / "h36m_coco.json").read_text())
    world = {a["image_id"]: np.array(a["keypoints_3d"]).reshape(17, 4)[:, :3] * 1000 for a in coco["annotations"]}
    for i, s in enumerate(seqs):
        np.testing.assert_allclose(s.gt3d[0], world[i + 1], atol=1e-3)     # independent world coordinates
        np.testing.assert_allclose(project(s.cameras[0], s.gt3d), s.sources["gt2d"].keypoints[0], atol=1e-3)
    assert parse_imgname("S1/S1_Directions_1.54138969/S1_Directions_1.54138969_000001.jpg") == \
        ("S1", "Directions_1", "54138969", 1)


def _write_mmpose(path, cams_pkl, rng, frames=(1, 6, 11, 16), drop=None, subject="S9"):
    cams = pickle.load(open(cams_pkl, "rb"))
    X = _poses(rng, len(frames), 17).astype(np.float64) / 1000
    names, S, part = [], [], []
    for cid in ("54138969", "55011271", "58860488", "60457274"):
        c = cams[(subject, cid)]
        for i, f in enumerate(frames):
            if drop == (cid, f):
                continue
            Xc = (X[i] - c["T"].ravel()) @ c["R"]                           # R is camera->world
            names.append(f"{subject}/{subject}_Walking_1.{cid}/{subject}_Walking_1.{cid}_{f:06d}.jpg")
            S.append(np.c_[Xc, np.ones(17)])
            part.append(np.c_[Xc[:, :2] / Xc[:, 2:] * c["f"].ravel() + c["c"].ravel(), np.ones(17)])
    np.savez(path, imgname=np.array(names), center=np.zeros((len(names), 2)), scale=np.ones(len(names)),
             part=np.array(part), S=np.array(S))
    return X * 1000


def test_mmpose_several_frames_four_cameras(shared_dir, tmp_path):
    cams_pkl = shared_dir / "fixtures" / "mmpose" / "h36m" / "cameras.pkl"
    X = _write_mmpose(tmp_path / "h36m_test.npz", cams_pkl, np.random.default_rng(3), drop=("58860488", 16))
    (s,) = load_mmpose_h36m(tmp_path / "h36m_test.npz", cams_pkl)
    assert s.name == "S9/Walking_1" and s.n_views == 4 and s.fps == 10.0
    np.testing.assert_allclose(s.gt3d, X[:3], atol=1e-3)
    for a, b in zip(s.cameras, load_h36m_cameras("S9")):
        np.testing.assert_allclose(a.P, b.P, rtol=1e-5, atol=1e-3)
        np.testing.assert_allclose(a.dist, b.dist, atol=1e-12)              # p reversed into VideoPose3D order


def test_mmpose_errors(shared_dir, tmp_path):
    cams_pkl = shared_dir / "fixtures" / "mmpose" / "h36m" / "cameras.pkl"
    npz = tmp_path / "a.npz"
    _write_mmpose(npz, cams_pkl, np.random.default_rng(3))
    with pytest.raises(DwbenchError, match="S1"):
        load_mmpose_h36m(npz, cams_pkl, subjects=["S1"])
    few = {k: v for k, v in pickle.load(open(cams_pkl, "rb")).items() if k != ("S9", "60457274")}
    pickle.dump(few, open(tmp_path / "few.pkl", "wb"))
    with pytest.raises(DwbenchError, match="60457274"):
        load_mmpose_h36m(npz, tmp_path / "few.pkl")
    bad_r = pickle.load(open(cams_pkl, "rb"))
    bad_r[("S9", "54138969")] = dict(bad_r[("S9", "54138969")], R=np.eye(3) * 2)
    pickle.dump(bad_r, open(tmp_path / "badr.pkl", "wb"))
    with pytest.raises(DwbenchError, match="rotation"):
        load_mmpose_h36m(npz, tmp_path / "badr.pkl")
    np.savez(tmp_path / "foreign.npz", imgname=np.array(["x"]), part=np.zeros((1, 14, 3)), S=np.zeros((1, 14, 4)))
    with pytest.raises(DwbenchError, match="17, 4"):
        load_mmpose_h36m(tmp_path / "foreign.npz", cams_pkl)


# -- MPI-INF-3DHP --------------------------------------------------------------------------------------------

def _rig_cameras(n=14):
    """n cameras on a circle of radius 4 m at 1.4 m height in a y-up world, looking at (0, 1000, 0)."""
    cams = []
    for i in range(n):
        a = 2 * np.pi * i / n
        C = np.array([4000 * np.sin(a), 1400.0, 4000 * np.cos(a)])
        z = np.array([0.0, 1000.0, 0.0]) - C
        z /= np.linalg.norm(z)
        x = np.cross([0.0, -1.0, 0.0], z)
        x /= np.linalg.norm(x)
        R = np.stack([x, np.cross(z, x), z])
        cams.append(Camera.from_centre([[1500, 0, 1024], [0, 1500, 1024], [0, 0, 1]], R, C, image_size=(2048, 2048),
                                       name=str(i)))
    return cams


def _write_3dhp_train(seq_dir, rng, T=7):
    seq_dir.mkdir(parents=True)
    cams = _rig_cameras()
    write_calibration(seq_dir / "camera.calibration", cams)
    Xw = (rng.normal(size=(T, 28, 3)) * 200 + [0, 1000, 0])                  # y-up world, mm
    a2, a3 = np.empty((14, 1), object), np.empty((14, 1), object)
    for v, c in enumerate(cams):
        Xc = Xw @ c.R.T + c.t
        a3[v, 0] = Xc.reshape(T, 84)
        a2[v, 0] = (Xc[..., :2] / Xc[..., 2:] * 1500 + 1024).reshape(T, 56)
    scipy.io.savemat(seq_dir / "annot.mat", {"annot2": a2, "annot3": a3, "frames": np.arange(T)[:, None],
                                             "cameras": np.arange(14)[None]})
    return Xw, cams


def test_3dhp_train(tmp_path):
    Xw, cams = _write_3dhp_train(tmp_path / "S1" / "Seq1", np.random.default_rng(4))
    _write_3dhp_train(tmp_path / "S2" / "Seq2", np.random.default_rng(5))
    seqs = load_mpi_inf_3dhp(tmp_path)
    assert [s.name for s in seqs] == ["S1/Seq1_0", "S2/Seq2_0"]
    s = seqs[0]
    assert s.fps == 25.0 and s.split == "train" and [c.name for c in s.cameras] == ["0", "2", "7", "8"]
    # y-up -> z-up: (x, y, z) -> (x, -z, y); pelvis is 28-joint 4
    expected = Xw[:, MPI28_TO_H36M17] @ np.array([[1, 0, 0], [0, 0, -1], [0, 1, 0]]).T
    np.testing.assert_allclose(s.gt3d, expected, atol=1e-3)
    assert s.gt3d[:, 0, 2].mean() > 500                                      # z is up now
    for v, c in zip((0, 2, 7, 8), s.cameras):                                # projections unchanged by the turn
        np.testing.assert_allclose(project(c, s.gt3d), project(cams[v], Xw[:, MPI28_TO_H36M17]), atol=1e-3)
        np.testing.assert_allclose(s.sources["gt2d"].keypoints[[0, 2, 7, 8].index(v)],
                                   project(cams[v], Xw[:, MPI28_TO_H36M17]), atol=1e-3)
    (one,) = load_mpi_inf_3dhp(tmp_path, views=(1, 13), subjects=["S2"])
    assert one.n_views == 2


def test_3dhp_train_errors(tmp_path):
    _write_3dhp_train(tmp_path / "S1" / "Seq1", np.random.default_rng(4))
    with pytest.raises(DwbenchError, match="view 14"):
        load_mpi_inf_3dhp(tmp_path, views=(0, 14))
    with pytest.raises(DwbenchError, match="S5"):
        load_mpi_inf_3dhp(tmp_path, subjects=["S5"])
    # calibration of another rig: the views' world 3D disagree
    write_calibration(tmp_path / "S1" / "Seq1" / "camera.calibration", _rig_cameras()[::-1])
    with pytest.raises(DwbenchError, match="disagree"):
        load_mpi_inf_3dhp(tmp_path)
    scipy.io.savemat(tmp_path / "S1" / "Seq1" / "annot.mat", {"annot3": np.zeros((3, 3))})
    with pytest.raises(DwbenchError, match="annot2"):
        load_mpi_inf_3dhp(tmp_path)
    (tmp_path / "S1" / "Seq1" / "annot.mat").write_bytes(b"MATLAB 5.0 truncated")
    with pytest.raises(DwbenchError, match="cannot read"):
        load_mpi_inf_3dhp(tmp_path)


def _write_3dhp_test(ts_dir, rng, valid, K=((1499.2, 0, 1017.3), (0, 1500.1, 1030.9), (0, 0, 1))):
    ts_dir.mkdir(parents=True)
    F = len(valid)
    X = rng.normal(size=(F, 17, 3)) * 200 + [0, 0, 4000]
    uv = (X @ np.array(K).T)[..., :2] / X[..., 2:]
    with h5py.File(ts_dir / "annot_data.mat", "w") as f:
        f["annot2"] = uv[:, None]
        f["annot3"] = X[:, None]
        f["valid_frame"] = np.array(valid, float)[:, None]
    return X, uv


def test_3dhp_test_set(tmp_path):
    X, uv = _write_3dhp_test(tmp_path / "mpi_inf_3dhp_test_set" / "TS1", np.random.default_rng(6),
                             [0, 1, 1, 1, 0, 1, 1, 0])
    seqs = load_mpi_inf_3dhp(tmp_path, test=True)
    assert [s.name for s in seqs] == ["TS1/Test_0", "TS1/Test_1"]
    assert [s.n_frames for s in seqs] == [3, 2] and seqs[0].n_views == 1 and seqs[0].split == "test"
    np.testing.assert_allclose(seqs[0].gt3d, X[1:4][:, MPI17_TO_H36M17], atol=1e-3)
    np.testing.assert_allclose(seqs[0].cameras[0].K, [[1499.2, 0, 1017.3], [0, 1500.1, 1030.9], [0, 0, 1]],
                               atol=1e-6)
    np.testing.assert_allclose(project(seqs[1].cameras[0], seqs[1].gt3d), uv[5:7][:, MPI17_TO_H36M17], atol=1e-3)
    K = fit_intrinsics(uv.reshape(-1, 2), X.reshape(-1, 3))
    assert K[0, 1] == 0 and K[1, 0] == 0


def test_3dhp_test_errors(tmp_path):
    _write_3dhp_test(tmp_path / "TS2", np.random.default_rng(6), [0, 0])
    with pytest.raises(DwbenchError, match="no valid frame"):
        load_mpi_inf_3dhp(tmp_path, test=True)
    with h5py.File(tmp_path / "TS2" / "annot_data.mat", "w") as f:
        f["annot3"] = np.zeros((2, 1, 28, 3))
        f["annot2"] = np.zeros((2, 1, 28, 2))
        f["valid_frame"] = np.ones((2, 1))
    with pytest.raises(DwbenchError, match="17, 3"):
        load_mpi_inf_3dhp(tmp_path, test=True)
    (tmp_path / "TS2" / "annot_data.mat").write_bytes(b"\x89HDF truncated")
    with pytest.raises(DwbenchError, match="cannot read"):
        load_mpi_inf_3dhp(tmp_path, test=True)


# -- rigs ----------------------------------------------------------------------------------------------------

def test_3dhp_rig_file_and_convention(shared_dir):
    """The shipped cameras are mmpose's cameras_train.pkl read as world -> camera: the rig centre then lies in
    front of every camera and all cameras agree on up (with the opposite convention neither holds)."""
    raw = pickle.load(open(shared_dir / "fixtures" / "mmpose" / "mpi_inf_3dhp" / "cameras_train.pkl", "rb"))
    cams = load_rig("3dhp")
    assert [c.image_size for c in cams] == [(2048, 2048)] * 4
    for v, c in zip((0, 2, 7, 8), cams):
        r = raw[f"S1_Seq1_Cam{v}"]
        Xc = np.array([100.0, -200.0, 3000.0])
        Xw = np.linalg.solve(r["R"], Xc - r["T"].ravel() * 1000)            # dataset world (y-up)
        M = np.array([[1, 0, 0], [0, 0, -1], [0, 1, 0]])
        np.testing.assert_allclose(c.R @ (M @ Xw) + c.t, Xc, atol=1e-6)
    centre, up, floor = rig_frame(cams)
    assert all((c.R @ centre + c.t)[2] > 1000 for c in cams)
    assert up[2] > 0.99 and all(-c.R[1] @ up > 0.95 for c in cams)
    assert -200 < floor < 200                                                # 3DHP floor is the world's y = 0


def test_rig_centre_is_least_squares_point():
    rng = np.random.default_rng(7)
    cams = load_rig("h36m", "S9")
    centre, _, _ = rig_frame(cams)

    def cost(x):
        return sum(np.sum(np.cross(x - c.centre, c.R[2]) ** 2) for c in cams)
    for _ in range(20):                                                      # no nearby point is better
        assert cost(centre) <= cost(centre + rng.normal(size=3) * 10)


def test_place_in_rig(tmp_path):
    cams = load_rig("3dhp")
    rng = np.random.default_rng(8)
    motion = (rng.normal(size=(20, 17, 3)) * 50 + [300, -200, 900]).astype(np.float32)
    motion[..., 2] -= motion[..., 2].min()
    (Y,) = place_in_rig([motion], cams)
    centre, up, floor = rig_frame(cams)
    # rigid: pairwise distances kept; floor height and horizontal centre as documented
    np.testing.assert_allclose(np.linalg.norm(Y[:, 1] - Y[:, 5], axis=-1),
                               np.linalg.norm(motion[:, 1] - motion[:, 5], axis=-1), rtol=1e-5)
    np.testing.assert_allclose((Y @ up).min(), floor, atol=1e-2)
    root = Y[:, 0] - np.outer(Y[:, 0] @ up, up)
    mid = 0.5 * (root.min(0) + root.max(0))
    np.testing.assert_allclose(mid - (mid @ up) * up, centre - (centre @ up) * up, atol=1e-2)
    far = motion + np.float32([0, 0, 0])
    far[:, :, 0] += np.linspace(0, 20000, 20)[:, None]                      # walks 20 m away
    with pytest.raises(DwbenchError, match="leave the image"):
        place_in_rig([far], cams)
    p = write_calibration(tmp_path / "camera.calibration", _rig_cameras(4))
    assert len(load_rig(p)) == 4
    with pytest.raises(DwbenchError, match="rig must be"):
        load_rig(tmp_path / "nothing")


# -- CLI -----------------------------------------------------------------------------------------------------

def test_cli_prepare_h36m_and_3dhp(shared_dir, tmp_path):
    from click.testing import CliRunner

    from dwbench.cli import cli

    d = shared_dir / "fixtures" / "mmpose" / "h36m"
    out = tmp_path / "h36m.h5"
    r = CliRunner().invoke(cli, ["prepare", "h36m", "--mmpose-npz", str(d / "test_h36m_body3d.npz"),
                                 "--mmpose-cameras", str(d / "cameras.pkl"), "--source", "gt", "--source", "gt2d",
                                 "--heatmaps", "none", "--split", "train", "--subjects", "S1,S5", "--quiet",
                                 "--out", str(out)])
    assert r.exit_code == 0, r.output
    with h5py.File(out, "r") as f:
        assert f.attrs["dataset"] == "h36m"
        assert sorted(f["sequences/S1"]) == ["Directions_1"] and sorted(f["sequences/S5"]) == ["SittingDown_0"]
        gt = f["sequences/S1/Directions_1/gt3d"][:]
        kp = f["sequences/S1/Directions_1/sources/gt2d/keypoints"][:]
    coco = json.loads((d / "h36m_coco.json").read_text())
    np.testing.assert_allclose(gt[0], np.array(coco["annotations"][0]["keypoints_3d"]).reshape(17, 4)[:, :3] * 1000,
                               atol=1e-2)
    np.testing.assert_allclose(kp[0, 0], np.load(d / "test_h36m_body3d.npz")["part"][0, :, :2], atol=1e-3)

    _write_3dhp_train(tmp_path / "3dhp" / "S1" / "Seq1", np.random.default_rng(4))
    out3 = tmp_path / "3dhp.h5"
    r = CliRunner().invoke(cli, ["prepare", "3dhp", "--root", str(tmp_path / "3dhp"), "--views", "0,7",
                                 "--heatmaps", "none", "--quiet", "--out", str(out3)])
    assert r.exit_code == 0, r.output
    with h5py.File(out3, "r") as f:
        assert f.attrs["n_views"] == 2 and f.attrs["fps"] == 25.0

    r = CliRunner().invoke(cli, ["prepare", "3dhp", "--root", str(tmp_path / "3dhp"), "--views", "0,20",
                                 "--quiet", "--out", str(tmp_path / "bad.h5")])
    assert r.exit_code == 2 and "view 20" in r.output
    r = CliRunner().invoke(cli, ["prepare", "h36m", "--out", str(tmp_path / "bad.h5")])
    assert r.exit_code == 2 and "exactly one" in r.output
