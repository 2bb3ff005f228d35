"""A researcher's own 2D keypoints as a prepare source (``--source keypoints:PATH``, data_specs/heatmaps.md
"Keypoints instead of heatmaps"): files written here in the published layouts (mmpose's COCO-17 names, one HDF5
with a group per sequence, a folder of per-sequence files) holding the sample's projected ground truth; the
store's keypoints, confidences and rendered heatmaps must come back to them."""

from __future__ import annotations

import json

import h5py
import numpy as np
import pytest
from click.testing import CliRunner

from dwbench.cli import cli
from dwbench.data.prepare import build_store, gt_keypoints
from dwbench.data.sample import sample_sequences
from dwbench.data.specs import skeleton
from dwbench.data.store import open_store
from dwbench.geometry.camera import apply_affine

COCO_MMPOSE = list(skeleton("coco17").names_in("mmpose"))
H36M = list(skeleton("h36m17").names)


@pytest.fixture(scope="module")
def seqs():
    """Two 20-frame sequences of the embedded sample (S9, 4 real cameras)."""
    return list(sample_sequences(max_frames=20, subjects=["S9"]))[:2]


def coco_keypoints(gt2d: np.ndarray) -> np.ndarray:
    """(V, T, 17, 2) COCO-17 image px from h36m17 ones: limbs at the h36m17 joints, nose at neck_nose, eyes and
    ears offset around the head (so that mid(mid-eyes, mid-ears) is the head again)."""
    h = {n: gt2d[..., i, :] for i, n in enumerate(H36M)}
    off = np.array([[-6.0, -3.0], [6.0, -3.0], [-12.0, 3.0], [12.0, 3.0]])
    face = [h["neck_nose"]] + [h["head"] + o for o in off]
    limbs = [h[n] for n in ("l_shoulder", "r_shoulder", "l_elbow", "r_elbow", "l_wrist", "r_wrist", "l_hip",
                            "r_hip", "l_knee", "r_knee", "l_ankle", "r_ankle")]
    return np.stack(face + limbs, axis=-2)


def prepare(seqs, tmp_path, path, name="s.h5"):
    return build_store(seqs, tmp_path / name, dataset="sample", config={}, quiet=True, jobs=1,
                       sources=["gt", f"keypoints:{path}"], heatmaps="params")


def test_coco17_group_per_sequence_h5_derives_joints_and_reads_nan_as_unseen(seqs, tmp_path):
    f = tmp_path / "rtmpose.h5"
    want = {}
    with h5py.File(f, "w") as h:
        h.attrs["joints"] = COCO_MMPOSE                          # root attribute: every group's channels
        for seq in seqs:
            gt2d = gt_keypoints(seq).astype(np.float64)
            kp = coco_keypoints(gt2d)
            conf = np.full(kp.shape[:-1], 0.8)
            conf[1, 4, COCO_MMPOSE.index("left_wrist")] = 1.07    # a score above 1: clipped
            kp[2, 5, COCO_MMPOSE.index("left_knee")] = np.nan      # a gap: not seen
            kp[0, 3, COCO_MMPOSE.index("right_hip"), 1] = np.nan   # one coordinate is enough; pelvis loses it too
            g = h.create_group(seq.name)
            g["keypoints"] = kp.astype(np.float32)
            g["confidence"] = conf.astype(np.float32)
            want[seq.name] = gt2d
    out = prepare(seqs, tmp_path, f)
    src = "keypoints:rtmpose"
    J = {n: i for i, n in enumerate(H36M)}
    with open_store(out) as st:
        for seq in seqs:
            s = st.sequence(seq.name)
            kp, conf = s.keypoints(src)
            gt2d = want[seq.name]
            assert np.isfinite(kp).all() and np.isfinite(conf).all()
            gaps = np.zeros(conf.shape, bool)
            gaps[2, 5, J["l_knee"]] = True
            gaps[0, 3, [J["r_hip"], J["pelvis"], J["spine"]]] = True  # a derived joint is unseen with a source
            assert (conf[gaps] == 0).all() and (kp[gaps] == 0).all()  # the store's placeholder (0, 0) px
            # copied joints are the GT; derived ones follow the COCO -> Human3.6M midpoints
            want_kp = gt2d.copy()
            hips, shoulders = gt2d[..., [J["l_hip"], J["r_hip"]], :], gt2d[..., [J["l_shoulder"], J["r_shoulder"]], :]
            want_kp[..., J["pelvis"], :], want_kp[..., J["thorax"], :] = hips.mean(-2), shoulders.mean(-2)
            want_kp[..., J["spine"], :] = (hips.mean(-2) + shoulders.mean(-2)) / 2
            # (neck_nose = the nose, head = mid(mid-eyes, mid-ears): both the GT joints by construction)
            err = np.linalg.norm(kp.astype(np.float64) - want_kp, axis=-1)[~gaps]
            assert err.max() < 1e-3, err.max()
            np.testing.assert_allclose(conf[~gaps & (conf != 1)], 0.8, atol=1e-3)
            assert conf[1, 4, J["l_wrist"]] == 1
            # the heatmaps are rendered from the keypoints (params), peaked at them; a gap's map is empty
            assert s.heatmap_mode(src) == "params"
            hm = s.heatmaps(src, views=[2], frames=[5])[0, 0]
            A = s.heatmap_affine(src)[2, 5].astype(np.float64)
            peak = np.stack(np.unravel_index(hm.reshape(17, -1).argmax(-1), hm.shape[1:]), -1)[:, ::-1]
            at = apply_affine(A, gt2d[2, 5])
            seen = [j for j in range(17) if j != J["l_knee"]]
            assert np.abs(peak[seen] - at[seen]).max() <= 1.0 and hm[J["l_knee"]].max() == 0


def test_folder_of_npz_and_h5_files_with_frames(seqs, tmp_path):
    folder = tmp_path / "my_kps"
    (folder / "S9").mkdir(parents=True)
    a, b = seqs
    gt_a = gt_keypoints(a).astype(np.float64)                  # npz in h36m17 order, no joints: the default
    np.savez_compressed(folder / "S9" / (a.name.split("/")[1] + ".npz"), keypoints=gt_a)
    gt_b = gt_keypoints(b).astype(np.float64)                  # flat S9__<name>.h5 covering 30 frames, shuffled
    order = np.random.default_rng(0).permutation(30)
    with h5py.File(folder / f"{b.name.replace('/', '__')}.h5", "w") as h:
        h["keypoints"] = np.concatenate([gt_b, gt_b[:, :10] + 50], axis=1)[:, order]  # frames 20..29: never read
        h["confidence"] = np.concatenate([np.full(gt_b.shape[:-1], 0.5), np.zeros((4, 10, 17))], axis=1)[:, order]
        h["frames"] = order
        h.attrs["joints"] = ",".join(skeleton("h36m17").names_in("mmpose"))
    out = prepare(seqs, tmp_path, folder)
    with open_store(out) as st:
        kp, conf = st.sequence(a.name).keypoints("keypoints:my_kps")
        assert np.abs(kp - gt_a).max() < 1e-3 and (conf == 1).all()    # confidence defaults to 1
        kp, conf = st.sequence(b.name).keypoints("keypoints:my_kps")
        assert np.abs(kp - gt_b).max() < 1e-3 and np.allclose(conf, 0.5, atol=1e-3)
        inputs = sorted(p.rsplit("/", 1)[-1] for p in st.provenance["inputs"])
    assert inputs == ["Directions_1.npz", "S9__Eating_1.h5"]          # both files hashed


def cli_prepare(tmp_path, path, out="c.h5"):
    return CliRunner().invoke(cli, ["prepare", "sample", "--max-frames", "20", "--source", "gt", "--source",
                                    f"keypoints:{path}", "--jobs", "1", "--quiet", "--out", str(tmp_path / out)])


@pytest.fixture(scope="module")
def first_seq():
    """The first sequence prepare reaches (S1/Directions_1): a file with only it is refused there."""
    return next(sample_sequences(max_frames=20, subjects=["S1"]))


def test_wrong_frame_count_is_refused_naming_the_sequence(tmp_path, first_seq):
    f = tmp_path / "short.h5"
    with h5py.File(f, "w") as h:
        h[f"{first_seq.name}/keypoints"] = gt_keypoints(first_seq)[:, :19]
    r = cli_prepare(tmp_path, f)
    assert r.exit_code == 2 and len(r.output.strip().splitlines()) == 1, r.output
    assert f"{first_seq.name}: keypoints have 19 frames, the sequence has 20" in r.output and "short.h5" in r.output


def test_a_missing_required_joint_is_refused_naming_it(tmp_path, first_seq):
    keep = [i for i, n in enumerate(COCO_MMPOSE) if n != "left_hip"]
    f = tmp_path / "nohip.h5"
    with h5py.File(f, "w") as h:
        g = h.create_group(first_seq.name)
        g["keypoints"] = coco_keypoints(gt_keypoints(first_seq))[..., keep, :]
        g.attrs["joints"] = [COCO_MMPOSE[i] for i in keep]
    r = cli_prepare(tmp_path, f)
    assert r.exit_code == 2 and len(r.output.strip().splitlines()) == 1, r.output
    # the first joint the set cannot give is the pelvis (mid-hips), and the message says what it needs
    assert "joint 'pelvis'" in r.output and "l_hip" in r.output and first_seq.name in r.output, r.output
    assert "nohip.h5" in r.output


def test_bad_confidence_is_refused_in_one_line(tmp_path, first_seq):
    f = tmp_path / "badconf.npz"
    kp = gt_keypoints(first_seq)
    conf = np.ones(kp.shape[:-1])
    conf[0, 0, 0] = -0.5
    np.savez(f, **{f"{first_seq.name}/keypoints": kp, f"{first_seq.name}/confidence": conf})
    r = cli_prepare(tmp_path, f)
    assert r.exit_code == 2 and len(r.output.strip().splitlines()) == 1, r.output
    assert "confidence" in r.output and first_seq.name in r.output


def test_triangulating_imported_ground_truth_keypoints_gives_a_small_mpjpe(tmp_path):
    seqs = list(sample_sequences(max_frames=20))
    f = tmp_path / "projected.h5"
    rng = np.random.default_rng(1)
    with h5py.File(f, "w") as h:
        h.attrs["joints"] = H36M                                 # dwbench's own h36m17 names
        for seq in seqs:
            h[f"{seq.name}/keypoints"] = gt_keypoints(seq)
            h[f"{seq.name}/confidence"] = rng.uniform(0.5, 1.0, (seq.n_views, seq.n_frames, 17))
    r = cli_prepare(tmp_path, f, out="gtkp.h5")
    assert r.exit_code == 0, r.output
    runs = {}
    for source in ("keypoints:projected", "gt"):
        out = tmp_path / source.replace(":", "_")
        r = CliRunner().invoke(cli, ["run", "--store", str(tmp_path / "gtkp.h5"), "--method", "triangulate",
                                     "--input", "full", "--source", source, "--out", str(out), "--quiet"])
        assert r.exit_code == 0, r.output
        runs[source] = json.loads((out / "metrics.json").read_text())
    m = runs["keypoints:projected"]
    assert m["n_sequences"] == sum(seq.split != "train" for seq in seqs) > 0       # the evaluated (S9) ones
    # the projected GT triangulates back to the GT: as small as the store's own gt source gives (confidence
    # weights change nothing for exact points)
    got, gt = m["mpjpe_mm"]["all"], runs["gt"]["mpjpe_mm"]["all"]
    assert got < 1.0 and abs(got - gt) < 0.1, (got, gt)


def test_source_name_is_the_stem_and_a_missing_file_is_one_line(tmp_path):
    from pathlib import Path

    from dwbench.data.prepare import parse_source

    assert parse_source(" keypoints:/data/my kps.h5") == ("keypoints:my kps", "keypoints",
                                                          {"path": Path("/data/my kps.h5")})
    r = cli_prepare(tmp_path, tmp_path / "absent.h5")
    assert r.exit_code == 2 and len(r.output.strip().splitlines()) == 1 and "absent.h5" in r.output, r.output
