"""A researcher's own heatmaps as a prepare source (data_specs/heatmaps.md): files written here in the published
layouts (mmpose's 64 x 48 Human3.6M maps, COCO-17, the official DenseWarper 20-channel union) with Gaussians
planted at known positions; the store's decoded keypoints must come back to them (sub-pixel)."""

from __future__ import annotations

import json
import subprocess
import sys
from pathlib import Path

import h5py
import numpy as np
import pytest
from click.testing import CliRunner

from dwbench.cli import cli
from dwbench.data.joints import channel_plan, map_heatmaps, map_keypoints
from dwbench.data.prepare import build_store, gt_keypoints
from dwbench.data.sample import sample_sequences
from dwbench.data.specs import load_yaml, skeleton
from dwbench.data.store import open_store
from dwbench.errors import DwbenchError
from dwbench.geometry.camera import apply_affine

ROOT = Path(__file__).resolve().parents[1]
MMPOSE_H36M = list(skeleton("h36m17").names_in("mmpose"))
COCO_MMPOSE = list(skeleton("coco17").names_in("mmpose"))
UNION = ["root", "rhip", "rkne", "rank", "lhip", "lkne", "lank", "belly", "thorax", "neck", "upper neck", "nose",
         "head", "head top", "lsho", "lelb", "lwri", "rsho", "relb", "rwri"]
H36M = list(skeleton("h36m17").names)
SIGMA = 2.0


@pytest.fixture(scope="module")
def seqs():
    """Two 20-frame sequences of the embedded sample (S9, 4 real cameras)."""
    return list(sample_sequences(max_frames=20, subjects=["S9"]))[:2]


def box_affine(gt2d: np.ndarray, H: int, W: int) -> np.ndarray:
    """mmpose-style top-down crops: a W:H box around each pose's joints (1.25 x their extent) onto W x H heatmap px,
    pixel centres at integers. gt2d (V, T, J, 2) px -> (V, T, 2, 3)."""
    lo, hi = gt2d.min(axis=-2), gt2d.max(axis=-2)
    c = (lo + hi) / 2
    h = 1.25 * np.maximum(hi[..., 1] - lo[..., 1], (hi[..., 0] - lo[..., 0]) * H / W)
    w = h * W / H
    A = np.zeros(gt2d.shape[:-2] + (2, 3))
    A[..., 0, 0], A[..., 1, 1] = W / w, H / h
    A[..., 0, 2] = -0.5 - W / w * (c[..., 0] - w / 2)
    A[..., 1, 2] = -0.5 - H / h * (c[..., 1] - h / 2)
    return A


def gaussians(pos: np.ndarray, H: int, W: int, empty=()) -> np.ndarray:
    """Unit-peak Gaussians (sigma 2 heatmap px) at ``pos`` (..., C, 2) heatmap px -> (..., C, H, W) float32;
    channels in ``empty`` all zero."""
    x, y = np.arange(W, dtype=np.float32), np.arange(H, dtype=np.float32)
    gx = np.exp(-(x - pos[..., 0:1]) ** 2 / (2 * SIGMA ** 2))
    gy = np.exp(-(y - pos[..., 1:2]) ** 2 / (2 * SIGMA ** 2))
    hm = (gy[..., :, None] * gx[..., None, :]).astype(np.float32)
    for c in empty:
        hm[..., c, :, :] = 0
    return hm


def face_points(gt_hm: np.ndarray) -> np.ndarray:
    """COCO's nose, eyes and ears planted around the h36m17 head and neck_nose (heatmap px) (..., 5, 2)."""
    head, nose = gt_hm[..., 10, :], gt_hm[..., 9, :]
    off = np.array([[0, 0], [-1.5, -0.7], [1.5, -0.7], [-3.2, 0.4], [3.2, 0.4]])
    return np.concatenate([nose[..., None, :], head[..., None, :] + off[1:]], axis=-2)


def coco_positions(gt_hm: np.ndarray) -> np.ndarray:
    """(..., 17, 2) COCO-17 keypoints: limbs at the h36m17 joints, face points around the head."""
    h = {n: gt_hm[..., i, :] for i, n in enumerate(H36M)}
    limbs = [h[n] for n in ("l_shoulder", "r_shoulder", "l_elbow", "r_elbow", "l_wrist", "r_wrist", "l_hip",
                            "r_hip", "l_knee", "r_knee", "l_ankle", "r_ankle")]
    return np.concatenate([face_points(gt_hm), np.stack(limbs, axis=-2)], axis=-2)


def planted(seq, H: int, W: int):
    """(gt2d (V, T, 17, 2) image px, affine (V, T, 2, 3), gt in heatmap px (V, T, 17, 2))."""
    gt2d = gt_keypoints(seq).astype(np.float64)
    A = box_affine(gt2d, H, W)
    return gt2d, A, apply_affine(A, gt2d)


def hm_px_error(kp: np.ndarray, want: np.ndarray, A: np.ndarray) -> float:
    """Largest distance between image px points, in heatmap px of their crop."""
    return float((np.linalg.norm(kp - want, axis=-1) * np.abs(A[..., None, 1, 1])).max())


def prepare(seqs, tmp_path, path, name="s.h5", **kw):
    return build_store(seqs, tmp_path / name, dataset="sample", config={}, quiet=True, jobs=1,
                       sources=["gt", f"heatmaps:{path}"], heatmaps="dense", **kw)


def test_mmpose_64x48_in_one_h5_with_a_group_per_sequence(seqs, tmp_path):
    f = tmp_path / "mmpose_hrnet.h5"
    want = {}
    with h5py.File(f, "w") as h:
        h.attrs["joints"] = MMPOSE_H36M                          # root attribute: every group's channels
        for seq in seqs:
            gt2d, A, gt_hm = planted(seq, 64, 48)
            g = h.create_group(seq.name)
            g.create_dataset("heatmaps", data=gaussians(gt_hm, 64, 48), chunks=(1, 8, 17, 64, 48))
            g["affine"] = A
            want[seq.name] = gt2d, A
    out = prepare(seqs, tmp_path, f)
    with open_store(out) as st:
        for seq in seqs:
            s = st.sequence(seq.name)
            src = "heatmaps:mmpose_hrnet"
            assert s.heatmap_size(src) == 64 and s.heatmap_mode(src) == "dense"
            kp, conf = s.keypoints(src)
            gt2d, A = want[seq.name]
            assert hm_px_error(kp, gt2d, A) < 0.02 and conf.min() > 0.9
            np.testing.assert_allclose(s.heatmap_affine(src), A, rtol=1e-6, atol=1e-4)  # padding moved nothing
            hm = s.heatmaps(src, views=[2], frames=[0, 7])
            assert hm.shape == (1, 2, 17, 64, 64) and not hm[..., 48:].any()          # zeros at the right
            np.testing.assert_allclose(hm[..., :48], gaussians(apply_affine(A, gt2d)[2:3, [0, 7]], 64, 48),
                                       atol=1e-3)


def test_folder_of_files_npz_and_h5_with_frames(seqs, tmp_path):
    folder = tmp_path / "my_maps"
    (folder / "S9").mkdir(parents=True)
    a, b = seqs
    gt2d, A, gt_hm = planted(a, 48, 48)                        # npz, float16, deflated, S9/<name>.npz
    np.savez_compressed(folder / "S9" / (a.name.split("/")[1] + ".npz"),
                        heatmaps=gaussians(gt_hm, 48, 48).astype(np.float16), affine=A, joints=np.array(H36M))
    gt2d_b, A_b, gt_hm_b = planted(b, 64, 48)                  # flat S9__<name>.h5 covering 30 frames, shuffled
    order = np.random.default_rng(0).permutation(30)

    def pad(x):  # rows of frames 20..29 (beyond the prepared 20): copies, never read
        return np.concatenate([x, x[:, :10]], axis=1)[:, order]

    with h5py.File(folder / f"{b.name.replace('/', '__')}.h5", "w") as h:
        h["heatmaps"] = pad(gaussians(gt_hm_b, 64, 48))
        h["affine"] = pad(A_b)
        h["frames"] = order                                    # row i stands for frame order[i]
        h.attrs["joints"] = ",".join(MMPOSE_H36M)
    out = prepare(seqs, tmp_path, folder)
    with open_store(out) as st:
        kp, _ = st.sequence(a.name).keypoints("heatmaps:my_maps")
        assert hm_px_error(kp, gt2d, A) < 0.05                 # float16 maps
        kp, _ = st.sequence(b.name).keypoints("heatmaps:my_maps")
        assert hm_px_error(kp, gt2d_b, A_b) < 0.02
        assert sorted(Path(p).name for p in st.provenance["inputs"]) == [   # both files hashed
            "Directions_1.npz", "S9__Eating_1.h5"]


def test_coco17_channels_give_derived_joints(seqs, tmp_path):
    f = tmp_path / "coco.h5"
    seq = seqs[0]
    gt2d, A, gt_hm = planted(seq, 64, 48)
    coco = coco_positions(gt_hm)
    with h5py.File(f, "w") as h:
        g = h.create_group(seq.name)
        g["heatmaps"] = gaussians(coco, 64, 48)
        g["affine"] = A
        g.attrs["joints"] = COCO_MMPOSE
    out = prepare(seqs[:1], tmp_path, f)
    with open_store(out) as st:
        kp, conf = st.sequence(seq.name).keypoints("heatmaps:coco")
    c = {n: coco[..., i, :] for i, n in enumerate(COCO_MMPOSE)}
    pelvis = (c["left_hip"] + c["right_hip"]) / 2
    thorax = (c["left_shoulder"] + c["right_shoulder"]) / 2
    head = ((c["left_eye"] + c["right_eye"]) / 2 + (c["left_ear"] + c["right_ear"]) / 2) / 2
    want_hm = gt_hm.copy()
    want_hm[..., 0, :], want_hm[..., 8, :], want_hm[..., 7, :] = pelvis, thorax, (pelvis + thorax) / 2
    want_hm[..., 9, :], want_hm[..., 10, :] = c["nose"], head
    got_hm = apply_affine(A, kp.astype(np.float64))
    err = np.linalg.norm(got_hm - want_hm, axis=-1)
    direct = [1, 2, 3, 4, 5, 6, 9, 11, 12, 13, 14, 15, 16]
    # measured: direct < 1e-4, derived (a midpoint distribution's decode) <= 0.003 heatmap px
    assert err[..., direct].max() < 0.01 and err.max() < 0.02
    assert np.isfinite(kp).all() and conf.min() > 0.9


def test_official_densewarper_20_channel_layout(seqs, tmp_path):
    f = tmp_path / "official.h5"
    seq = seqs[0]
    gt2d, A, gt_hm = planted(seq, 96, 96)
    union = np.zeros(gt_hm.shape[:-2] + (20, 2))
    used = load_yaml("skeletons.yaml")["densewarper20"]["to_h36m17"]
    assert used == [0, 1, 2, 3, 4, 5, 6, 7, 9, 11, 12, 14, 15, 16, 17, 18, 19]
    union[..., used, :] = gt_hm
    with h5py.File(f, "w") as h:
        g = h.create_group(seq.name)
        g["heatmaps"] = gaussians(union, 96, 96, empty=(8, 10, 13))    # thorax, upper neck, head top: empty
        g["affine"] = A
        g.attrs["joints"] = UNION
    out = prepare(seqs[:1], tmp_path, f)
    with open_store(out) as st:
        s = st.sequence(seq.name)
        kp, conf = s.keypoints("heatmaps:official")
        assert s.heatmap_size("heatmaps:official") == 96
        hm = s.heatmaps("heatmaps:official", views=[1], frames=[3])[0, 0]
    assert hm_px_error(kp, gt2d, A) < 0.02 and conf.min() > 0.9
    # the store's thorax is the union's "neck" channel
    np.testing.assert_allclose(hm[8], gaussians(union[1, 3, [9]], 96, 96)[0], atol=1e-3)


def cli_prepare(tmp_path, path, *extra):
    return CliRunner().invoke(cli, ["prepare", "sample", "--max-frames", "20", "--source", "gt", "--source",
                                    f"heatmaps:{path}", "--jobs", "1", "--quiet", "--out", str(tmp_path / "c.h5"),
                                    *extra])


def one_sequence_file(tmp_path, seq, name, names, positions, H=64, W=48, **override):
    """An h5 with ``seq``'s group (planted maps) and nothing else: the first sequence prepare reaches is S1's, so
    these files are written for S1/Directions_1."""
    f = tmp_path / name
    with h5py.File(f, "w") as h:
        g = h.create_group(seq.name)
        g["heatmaps"] = override.get("heatmaps", gaussians(positions, H, W))
        g["affine"] = override.get("affine", np.broadcast_to(np.eye(2, 3), positions.shape[:2] + (2, 3)))
        g.attrs["joints"] = names
    return f


@pytest.fixture(scope="module")
def first_seq():
    return next(sample_sequences(max_frames=20, subjects=["S1"]))


def test_a_missing_required_joint_is_refused_naming_it(tmp_path, first_seq):
    gt2d, A, gt_hm = planted(first_seq, 64, 48)
    keep = [i for i, n in enumerate(COCO_MMPOSE) if "eye" not in n and "ear" not in n and n != "nose"]
    f = one_sequence_file(tmp_path, first_seq, "noface.h5", [COCO_MMPOSE[i] for i in keep],
                          coco_positions(gt_hm)[..., keep, :])
    r = cli_prepare(tmp_path, f)
    assert r.exit_code == 2 and len(r.output.strip().splitlines()) == 1, r.output
    # no nose, eyes or ears: nothing gives neck_nose (nor head)
    assert "joint 'neck_nose'" in r.output and first_seq.name in r.output and "noface.h5" in r.output
    with pytest.raises(DwbenchError, match="'l_hip'"):
        channel_plan([n for n in MMPOSE_H36M if n != "left_hip"])


def test_object_data_is_refused_in_one_line(tmp_path, first_seq):
    f = tmp_path / "objects.h5"
    with h5py.File(f, "w") as h:
        g = h.create_group(first_seq.name)
        g.create_dataset("heatmaps", data=np.array(["a", "b"], dtype=object), dtype=h5py.string_dtype())
        g["affine"] = np.zeros((4, 20, 2, 3))
    r = cli_prepare(tmp_path, f)
    assert r.exit_code == 2 and len(r.output.strip().splitlines()) == 1 and "not numbers" in r.output, r.output
    npz = tmp_path / "objects.npz"
    np.savez(npz, **{f"{first_seq.name}/heatmaps": np.array([{"a": 1}], dtype=object),
                     f"{first_seq.name}/affine": np.zeros((4, 20, 2, 3))})
    r = cli_prepare(tmp_path, npz)
    assert r.exit_code == 2 and len(r.output.strip().splitlines()) == 1 and "pickled" in r.output, r.output


def test_wrong_frame_count_is_refused_naming_the_sequence(tmp_path, first_seq):
    gt2d, A, gt_hm = planted(first_seq, 64, 48)
    f = one_sequence_file(tmp_path, first_seq, "short.h5", MMPOSE_H36M, gt_hm[:, :19], affine=A[:, :19])
    r = cli_prepare(tmp_path, f)
    assert r.exit_code == 2 and len(r.output.strip().splitlines()) == 1, r.output
    assert f"{first_seq.name}: heatmaps have 19 frames, the sequence has 20" in r.output


def test_map_keypoints_derives_joints_with_their_sources_confidence():
    rng = np.random.default_rng(1)
    kp, conf = rng.uniform(0, 500, (3, 2, 17, 2)), rng.uniform(0.2, 1, (3, 2, 17))
    kp17, conf17 = map_keypoints(kp, conf, COCO_MMPOSE)
    assert kp17.shape == (3, 2, 17, 2) and conf17.shape == (3, 2, 17) and np.isfinite(kp17).all()
    c = {n: i for i, n in enumerate(COCO_MMPOSE)}
    np.testing.assert_allclose(kp17[..., 0, :], (kp[..., c["left_hip"], :] + kp[..., c["right_hip"], :]) / 2)
    np.testing.assert_allclose(conf17[..., 0], np.minimum(conf[..., c["left_hip"]], conf[..., c["right_hip"]]))
    np.testing.assert_allclose(kp17[..., 13, :], kp[..., c["left_wrist"], :])
    np.testing.assert_allclose(conf17[..., 10], conf[..., [1, 2, 3, 4]].min(axis=-1))   # head from eyes and ears
    # the official union: a plain index selection, the empty channels unused
    np.testing.assert_array_equal(channel_plan(UNION), [0, 1, 2, 3, 4, 5, 6, 7, 9, 11, 12, 14, 15, 16, 17, 18, 19])
    hm = gaussians(rng.uniform(10, 50, (2, 17, 2)), 64, 48)
    np.testing.assert_array_equal(map_heatmaps(hm, MMPOSE_H36M), hm)
    with pytest.raises(DwbenchError, match="are both joint 'l_hip'"):
        channel_plan([*MMPOSE_H36M, "lhip"])


def test_chunked_import_memory_does_not_grow_with_the_clip(tmp_path):
    # each length in a fresh process (peak RSS is per process); one float32 copy of the whole 800-frame clip is
    # 4 x 600 x 17 x 64 x 64 x 4 B = 637 MiB, 478 MiB more than the 150-frame one's. Measured: the peak stays
    # within ~50 MiB (allocator noise) from 300 to 6000 frames (benchmarks/heatmap_import_memory.py)
    long_t, short_t = 600, 150
    r = subprocess.run([sys.executable, str(ROOT / "benchmarks" / "heatmap_import_memory.py"), "--frames",
                        f"{short_t},{long_t}", "--dir", str(tmp_path)], capture_output=True, text=True, timeout=900)
    assert r.returncode == 0, r.stderr[-2000:]
    res = json.loads(r.stdout)
    peak = {int(k): v for k, v in res["peak_rss_mib"].items()}
    whole_mib = res["whole_float32_mib"][str(long_t)]
    assert peak[long_t] - peak[short_t] < 0.25 * whole_mib, res
