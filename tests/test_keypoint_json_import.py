"""Detector JSON files as a ``keypoints:PATH`` source (data_specs/heatmaps.md, "Detector JSON files"): a folder per
sequence holding one COCO results or mmpose inferencer JSON per view, written here from the sample's projected
ground truth with noise, several people and missed frames; the store must hold the JSON values joined to h36m17
(checked against the COCO -> Human3.6M midpoints computed here), confidence 0 where a view has no detection, and
every malformed folder must be one line, exit status 2."""

from __future__ import annotations

import json

import numpy as np
import pytest
from click.testing import CliRunner

from dwbench.cli import cli
from dwbench.data.keypoint_import import json_keypoints, view_files
from dwbench.data.prepare import gt_keypoints
from dwbench.data.sample import sample_sequences
from dwbench.data.specs import skeleton
from dwbench.data.store import open_store
from dwbench.errors import DwbenchError

T = 40
H36M = list(skeleton("h36m17").names)
# COCO-17 channel order, written out: the test's own reading of the format
NOSE, L_EYE, R_EYE, L_EAR, R_EAR = 0, 1, 2, 3, 4
L_HIP, R_HIP, R_KNEE = 11, 12, 14
#: h36m17 joint -> COCO-17 channel of the joints that are a channel as they are
COPIED = {"r_hip": 12, "r_knee": 14, "r_ankle": 16, "l_hip": 11, "l_knee": 13, "l_ankle": 15, "neck_nose": 0,
          "l_shoulder": 5, "l_elbow": 7, "l_wrist": 9, "r_shoulder": 6, "r_elbow": 8, "r_wrist": 10}


@pytest.fixture(scope="module")
def seqs():
    """Every sample sequence at ``--max-frames 40``, in the order prepare writes them (S1/Directions_1 first)."""
    return list(sample_sequences(max_frames=T))


def detections(seq, seed: int):
    """One sequence's detector output: COCO-17 keypoints (V, T, 17, 2) px (the projected GT's limbs, nose at
    neck_nose, eyes and ears around the head, plus noise), scores (V, T, 17) in [0.3, 1], bbox scores (V, T) and
    the (V, T) bool frames with a detection."""
    rng = np.random.default_rng(seed)
    g = {n: gt_keypoints(seq).astype(np.float64)[..., i, :] for i, n in enumerate(H36M)}
    off = np.array([[-6.0, -3.0], [6.0, -3.0], [-12.0, 3.0], [12.0, 3.0]])
    coco = [g["neck_nose"]] + [g["head"] + o for o in off] + [
        g[n] for n in ("l_shoulder", "r_shoulder", "l_elbow", "r_elbow", "l_wrist", "r_wrist", "l_hip", "r_hip",
                       "l_knee", "r_knee", "l_ankle", "r_ankle")]
    kp = np.stack(coco, axis=-2) + rng.normal(0, 2.0, (seq.n_views, T, 17, 2))
    kp = np.round(kp, 3)                     # what a JSON writer keeps; the test compares to these values
    score = np.round(rng.uniform(0.3, 1.0, kp.shape[:-1]), 4)
    box = np.round(rng.uniform(0.5, 0.99, kp.shape[:2]), 4)
    seen = rng.uniform(size=kp.shape[:2]) > 0.15
    seen[0, 0] = seen[1, T - 1] = False      # the first and the last frame can be missed too
    return kp, score, box, seen


def coco_results(kp, score, box, seen, frame_key="image_id"):
    """A COCO results list for one view: the person, and at every 5th frame a lower-scored decoy before it."""
    out = []
    for t in np.flatnonzero(seen):
        if t % 5 == 0:
            decoy = np.concatenate([kp[t] + 80.0, np.full((17, 1), 0.99)], axis=1)
            out.append({frame_key: int(t), "category_id": 1, "keypoints": decoy.ravel().tolist(),
                        "score": float(box[t]) - 0.4})
        k = np.concatenate([kp[t], score[t][:, None]], axis=1)
        out.append({frame_key: int(t), "category_id": 1, "keypoints": k.ravel().tolist(), "score": float(box[t])})
    return out


def mmpose_frames(kp, score, box, seen):
    """mmpose inferencer output for one view: every frame, a missed one with empty instances (or left out at
    odd frames), a higher-scored person after a decoy at every 7th."""
    out = []
    for t in range(len(kp)):
        if not seen[t]:
            if t % 2 == 0:
                out.append({"frame_id": t, "instances": []})
            continue
        inst = [{"keypoints": kp[t].tolist(), "keypoint_scores": score[t].tolist(), "bbox_score": float(box[t])}]
        if t % 7 == 0:
            inst.insert(0, {"keypoints": (kp[t] - 50.0).tolist(), "keypoint_scores": [1.0] * 17,
                            "bbox_score": float(box[t]) - 0.45})
        out.append({"frame_id": t, "instances": inst})
    return out


def write_import(root, seqs):
    """The import folder: even sequences as COCO results named by view index under ``S1/Directions_1/``, odd ones
    as mmpose files named by camera under the flat ``S1__Discussion_1/``; returns {name: detections}."""
    want = {}
    for n, seq in enumerate(seqs):
        kp, score, box, seen = want[seq.name] = detections(seq, n)
        if n % 2 == 0:
            d = root / seq.name
            d.mkdir(parents=True)
            for v in range(seq.n_views):   # view 1 gives its frames as "frame" (a results writer's spelling)
                rows = coco_results(kp[v], score[v], box[v], seen[v], "frame" if v == 1 else "image_id")
                (d / f"{v}.json").write_text(json.dumps(rows))
        else:
            d = root / seq.name.replace("/", "__")
            d.mkdir(parents=True)
            for v, cam in enumerate(seq.cameras):
                (d / f"{cam.name}.json").write_text(json.dumps(mmpose_frames(kp[v], score[v], box[v], seen[v])))
    return want


def cli_prepare(tmp_path, path, out="s.h5"):
    return CliRunner().invoke(cli, ["prepare", "sample", "--max-frames", str(T), "--source", "gt", "--source",
                                    f"keypoints:{path}", "--jobs", "1", "--quiet", "--out", str(tmp_path / out)])


def test_coco_and_mmpose_folders_give_the_json_values_in_h36m17(seqs, tmp_path):
    root = tmp_path / "my_det"
    want = write_import(root, seqs)
    r = cli_prepare(tmp_path, root)
    assert r.exit_code == 0, r.output
    J = {n: i for i, n in enumerate(H36M)}
    with open_store(tmp_path / "s.h5") as st:
        inputs = [p for p in st.provenance["inputs"] if "my_det" in p]
        for seq in (seqs[0], seqs[1], seqs[-1]):             # COCO by index, mmpose by camera, the last one
            kp, conf = (np.asarray(a, np.float64) for a in st.sequence(seq.name).keypoints("keypoints:my_det"))
            js, score, _, seen = want[seq.name]
            assert kp.shape == (4, T, 17, 2) and np.isfinite(kp).all()
            # a missed frame: every joint unseen, the store's placeholder (0, 0) px
            assert (conf[~seen] == 0).all() and (kp[~seen] == 0).all() and (~seen).sum() >= 2
            # copied joints: the file's values; the decoys (other scores) never win
            for name, c in COPIED.items():
                np.testing.assert_allclose(kp[seen][:, J[name]], js[seen][:, c], atol=1e-3)
                np.testing.assert_allclose(conf[seen][:, J[name]], score[seen][:, c], atol=1e-6)
            # derived joints: the midpoints, with the lowest confidence of their sources
            pelvis = (js[..., L_HIP, :] + js[..., R_HIP, :]) / 2
            head = ((js[..., L_EYE, :] + js[..., R_EYE, :]) / 2 + (js[..., L_EAR, :] + js[..., R_EAR, :]) / 2) / 2
            thorax = (js[..., 5, :] + js[..., 6, :]) / 2
            for name, xy, c in (("pelvis", pelvis, score[..., [L_HIP, R_HIP]].min(-1)),
                                ("head", head, score[..., [L_EYE, R_EYE, L_EAR, R_EAR]].min(-1)),
                                ("spine", (pelvis + thorax) / 2, score[..., [5, 6, L_HIP, R_HIP]].min(-1))):
                np.testing.assert_allclose(kp[..., J[name], :][seen], xy[seen], atol=1e-3)
                np.testing.assert_allclose(conf[..., J[name]][seen], c[seen], atol=1e-6)
    # every view file is an input of the store (hashed: another detection is another store)
    assert len(inputs) == 4 * len(seqs) and all(p.endswith(".json") for p in inputs), inputs[:5]


def first_files(seqs, root, rows_of_view=None):
    """The first sequence's folder only (prepare reaches it first and refuses there): COCO results per view."""
    seq = seqs[0]
    kp, score, box, seen = detections(seq, 0)
    d = root / seq.name
    d.mkdir(parents=True)
    for v in range(seq.n_views):
        rows = coco_results(kp[v], score[v], box[v], seen[v])
        (d / f"{v}.json").write_text(json.dumps(rows_of_view(v, rows) if rows_of_view else rows))
    return d


def refused(tmp_path, root):
    r = cli_prepare(tmp_path, root)
    assert r.exit_code == 2 and len(r.output.strip().splitlines()) == 1, r.output
    return r.output


def test_a_wrong_joint_count_is_one_line_naming_the_file(seqs, tmp_path):
    def drop_a_joint(v, rows):
        if v == 2:
            rows[3]["keypoints"] = rows[3]["keypoints"][:-3]
        return rows

    d = first_files(seqs, tmp_path / "k", drop_a_joint)
    out = refused(tmp_path, tmp_path / "k")
    assert str(d / "2.json") in out and "51 numbers" in out and "got 48" in out, out


def test_an_mmpose_file_with_too_few_keypoints_is_one_line(seqs, tmp_path):
    d = first_files(seqs, tmp_path / "k")
    kp, score, box, seen = detections(seqs[0], 0)
    frames = mmpose_frames(kp[0], score[0], box[0], seen[0])
    for fr in frames:
        for inst in fr["instances"]:
            inst["keypoints"], inst["keypoint_scores"] = inst["keypoints"][:16], inst["keypoint_scores"][:16]
    (d / "0.json").write_text(json.dumps(frames))
    out = refused(tmp_path, tmp_path / "k")
    assert str(d / "0.json") in out and "16 keypoints" in out and "17" in out, out


def test_a_missing_view_file_is_one_line_naming_it(seqs, tmp_path):
    d = first_files(seqs, tmp_path / "k")
    (d / "3.json").unlink()
    out = refused(tmp_path, tmp_path / "k")
    assert "no JSON file for view 3" in out and "3.json" in out and seqs[0].name in out, out


@pytest.mark.parametrize("frame", [T, -1, 2.5])
def test_a_frame_id_outside_the_sequence_is_one_line(seqs, tmp_path, frame):
    def shift(v, rows):
        if v == 1:
            rows[-1]["image_id"] = frame
        return rows

    d = first_files(seqs, tmp_path / "k", shift)
    out = refused(tmp_path, tmp_path / "k")
    assert str(d / "1.json") in out and f"frame id {frame:g}" in out and f"0..{T - 1}" in out, out


# -- the folder's names, without a store --------------------------------------------------------------------------

def folder_with(tmp_path, *names):
    d = tmp_path / "S9" / "Walking_1"
    d.mkdir(parents=True)
    for n in names:
        (d / n).write_text("[]")
    return d


def test_views_are_named_by_index_or_by_camera_and_other_files_are_ignored(tmp_path):
    d = folder_with(tmp_path, "c.json", "a.json", "b.json", "notes.txt")
    assert [p.name for p in view_files(d, "S9/Walking_1", 3, ["c", "a", "b"])] == ["c.json", "a.json", "b.json"]
    d = folder_with(tmp_path / "i", "1.json", "0.json")
    assert [p.name for p in view_files(d, "S9/Walking_1", 2, None)] == ["0.json", "1.json"]
    # cameras named 1..V by a 1-based rig: files 0..V-1 can only be indices, and 1..V only camera names
    d = folder_with(tmp_path / "j", "2.json", "1.json")
    assert [p.name for p in view_files(d, "S9/Walking_1", 2, ["1", "2"])] == ["1.json", "2.json"]
    # an empty file is a view that detected nothing: every frame unseen
    kp, conf = json_keypoints(d, "S9/Walking_1", 2, 5, ["1", "2"])
    assert kp.shape == (2, 5, 17, 2) and np.isnan(kp).all() and (conf == 0).all()


@pytest.mark.parametrize("names, cameras, message", [
    (["0.json", "1.json", "x.json"], None, "x.json names no view"),
    (["0.json", "cam1.json"], ["cam0", "cam1"], "names a view by index and cam1.json by camera name"),
    (["1.json"], ["1", "2"], "1.json is ambiguous: view 1 by index, view 0 by camera name"),
    (["0.json", "0.JSON"], None, "are both view 0"),
    (["cam0.json"], ["cam0", "cam1"], "no JSON file for view 1 of 2 (looked for cam1.json"),
    ([], None, "no JSON file for view 0 of 2 (looked for 0.json"),
])
def test_ambiguous_or_incomplete_folders_are_refused_in_one_line(tmp_path, names, cameras, message):
    d = folder_with(tmp_path, *names)
    if len({n.lower() for n in names}) < len(names) and len(list(d.iterdir())) < len(names):
        pytest.skip("case-insensitive file system")
    with pytest.raises(DwbenchError) as e:
        view_files(d, "S9/Walking_1", 2, cameras)
    assert message in str(e.value) and "\n" not in str(e.value) and "S9/Walking_1" in str(e.value), str(e.value)


def test_a_sequence_given_twice_or_not_at_all_is_refused(tmp_path):
    from dwbench.data.keypoint_import import imported_keypoints

    folder_with(tmp_path, "0.json")
    (tmp_path / "S9__Walking_1").mkdir()
    with pytest.raises(DwbenchError, match="S9/Walking_1/ and S9__Walking_1/ both give this sequence"):
        imported_keypoints(tmp_path, "S9/Walking_1", 1, 5)
    with pytest.raises(DwbenchError, match="no file or folder for sequence S9/Eating_1"):
        imported_keypoints(tmp_path, "S9/Eating_1", 1, 5)
