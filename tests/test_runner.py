"""``dwbench run``: the run folder, its metrics recomputed independently, atomicity and CLI errors."""

from __future__ import annotations

import json
import os

import h5py
import numpy as np
import pytest
from click.testing import CliRunner

from dwbench.cli import cli
from dwbench.data.prepare import build_store
from dwbench.data.sequence import SequenceData
from dwbench.errors import DwbenchError
from dwbench.geometry.camera import load_h36m_cameras
from dwbench.methods.base import Method
from dwbench.runner import method_options, run
from dwbench.schedule import Schedule


@pytest.fixture(scope="module")
def store(motion_dir, tmp_path_factory):
    """Two S9 test sequences (walking, directions) and one training sequence, GT 2D with distortion."""
    z = np.load(motion_dir / "S9.npz")

    def seq(key, action, n, split):
        X = z[f"{key}/rel"][:n].astype(np.float32) * 0.1 + z[f"{key}/root"][:n, None, :]
        return SequenceData("S9", action, 1, X, load_h36m_cameras("S9"), 50.0, split=split)

    seqs = [seq("walking_1", "Walking", 200, "test"), seq("directions_1", "Directions", 150, "test"),
            seq("eating_1", "Eating", 100, "train")]
    return build_store(seqs, tmp_path_factory.mktemp("store") / "s.h5", dataset="motion", sources=["gt"],
                       heatmaps="none", quiet=True)


def _recompute(run_dir):
    """Per-action MPJPE (root-relative and absolute) and PCK@150 from predictions.h5 by direct formulas."""
    per = {"mpjpe_mm": {}, "mpjpe_abs_mm": {}, "pck150": {}}
    n = 0
    with h5py.File(run_dir / "predictions.h5", "r") as f:
        for subject in f["sequences"]:
            for name in f["sequences"][subject]:
                g = f["sequences"][subject][name]
                s = g["scored"][()]
                pred, gt = g["pred3d"][()][s].astype(np.float64), g["gt3d"][()][s].astype(np.float64)
                rel = np.linalg.norm((pred - pred[:, :1]) - (gt - gt[:, :1]), axis=-1)
                a = g.attrs["action"]
                per["mpjpe_mm"].setdefault(a, []).extend(rel.mean(axis=1))
                per["mpjpe_abs_mm"].setdefault(a, []).extend(np.linalg.norm(pred - gt, axis=-1).mean(axis=1))
                per["pck150"].setdefault(a, []).extend(100 * (rel <= 150).mean(axis=1))
                n += int(s.sum())
    return per, n


@pytest.mark.parametrize("method, input, interval, options", [
    ("triangulate", "sparse", 6, {}),
    ("triangulate", "full", 1, {}),
    ("interp-slerp", "sync", 2, {}),
])
def test_run_folder_is_valid_and_reproducible(store, tmp_path, method, input, interval, options):
    out = tmp_path / "run"
    m = run(store, method, input=input, interval=interval, out=out, options=options)
    assert sorted(os.listdir(out)) == ["metrics.json", "predictions.h5", "schedule.json"]
    assert not [p for p in os.listdir(tmp_path) if p.startswith(".")]
    disk = json.loads((out / "metrics.json").read_text())
    assert disk == json.loads(json.dumps(m))
    assert disk["method"] == method and disk["input"] == input and disk["interval"] == interval
    assert disk["input_type"] == {"full": "Full", "sparse": "Sparse", "sync": "Interp"}[input]
    assert disk["interval_ms"] == pytest.approx(20.0 * interval)
    assert disk["split"] == "test" and disk["dataset"] == "motion" and disk["eval_stride"] == 1
    prov = disk["provenance"]
    assert prov["version"] and prov["git"] and prov["seed"] == 0
    assert list(prov["inputs"].values())[0].startswith("sha256:")
    assert {"params", "flops_per_group", "latency_ms"} <= set(disk["model"])
    for key in ("mpjpe_mm", "mpjpe_abs_mm", "p_mpjpe_mm", "n_mpjpe_mm", "mpjve_mm", "pck150", "auc"):
        assert set(disk[key]) == {"avg", "per_action", "all"}
        assert list(disk[key]["per_action"]) == ["Directions", "Walking"]  # the paper's order; no train split
    per, n = _recompute(out)
    assert disk["n_frames"] == n
    for key, actions in per.items():
        for a, values in actions.items():
            assert disk[key]["per_action"][a] == pytest.approx(np.mean(values), rel=1e-9, abs=1e-9)
        assert disk[key]["avg"] == pytest.approx(np.mean([np.mean(v) for v in actions.values()]), rel=1e-9)
        assert disk[key]["all"] == pytest.approx(np.mean(np.concatenate([v for v in actions.values()])), rel=1e-9)
    sched = json.loads((out / "schedule.json").read_text())
    assert set(sched) == {"150", "200"}
    s = Schedule.from_dict(sched["200"])
    with h5py.File(out / "predictions.h5", "r") as f:
        np.testing.assert_array_equal(f["sequences/S9/Walking_1/frames"][()], s.output_frames)
        assert f.attrs["method"] == method and json.loads(f.attrs["provenance"])["seed"] == 0


def test_full_beats_sparse_and_stride_subsamples_groups(store, tmp_path):
    full = run(store, "triangulate", input="full", out=tmp_path / "full")
    sparse = run(store, "triangulate", input="sparse", interval=1, out=tmp_path / "sp")
    assert full["mpjpe_mm"]["avg"] < 1.0 < sparse["mpjpe_mm"]["avg"]
    strided = run(store, "triangulate", input="sparse", interval=1, eval_stride=3, out=tmp_path / "st")
    assert strided["eval_stride"] == 3
    # Every 3rd group of 4 outputs, spread over the clip: 200 frames -> 50 groups -> 17 scored; 150 -> 37 -> 13.
    assert strided["n_frames"] == 4 * (17 + 13)
    with h5py.File(tmp_path / "st" / "predictions.h5", "r") as f:
        s = f["sequences/S9/Walking_1/scored"][()]
        frames = f["sequences/S9/Walking_1/frames"][()]
        n_groups = len(frames) // 4
        k = -(-n_groups // 3)                 # the centres of ceil(G / 3) equal parts of the clip
        np.testing.assert_array_equal(s, np.isin(frames // 4, np.floor((np.arange(k) + 0.5) * n_groups / k)))


class _Broken(Method):
    name = "broken"
    inputs = ("full",)

    def predict(self, seq, source, schedule):
        return np.zeros((3, 17, 3))


def test_failure_leaves_nothing_at_out(store, tmp_path):
    out = tmp_path / "run"
    with pytest.raises(DwbenchError, match="shape"):
        run(store, _Broken(), input="full", out=out)
    assert os.listdir(tmp_path) == []
    with pytest.raises(DwbenchError, match="does not support"):
        run(store, "interp-linear", input="sparse", out=out)
    with pytest.raises(DwbenchError, match="no sequence in split"):
        run(store, "triangulate", split="other", out=out)
    with pytest.raises(DwbenchError, match="window"):
        run(store, "triangulate", input="full", window=6, out=out)
    assert os.listdir(tmp_path) == []


def test_existing_out_is_refused(store, tmp_path):
    out = tmp_path / "run"
    out.mkdir()
    (out / "keep.txt").write_text("mine")
    with pytest.raises(DwbenchError, match="not empty"):
        run(store, "triangulate", out=out)
    assert os.listdir(out) == ["keep.txt"]


def test_method_options_parse_yaml_scalars():
    assert method_options(["weighted=false", "n=3", "x=0.5", "name=abc"], fill="linear", checkpoint=None) == {
        "weighted": False, "n": 3, "x": 0.5, "name": "abc", "fill": "linear"}
    with pytest.raises(DwbenchError):
        method_options(["novalue"])


def _cli(args):
    return CliRunner().invoke(cli, args)


def test_cli_run_prints_a_summary(store, tmp_path):
    out = tmp_path / "r"
    r = _cli(["run", "--store", str(store), "--method", "triangulate", "--input", "sparse", "--interval", "6",
              "--fill", "linear", "--option", "weighted=false", "--out", str(out)])
    assert r.exit_code == 0, r.output
    assert "MPJPE" in r.output and "Sparse" in r.output
    m = json.loads((out / "metrics.json").read_text())
    assert m["model"]["options"] == {"fill": "linear", "weighted": False}


@pytest.mark.parametrize("args", [
    ["--method", "no-such-method"],
    ["--method", "triangulate", "--interval", "-2"],
    ["--method", "triangulate", "--store", "MISSING"],
    ["--method", "triangulate", "--out", "NOPARENT"],
    ["--method", "triangulate", "--option", "colour=red"],
    ["--method", "interp-slerp", "--input", "sparse"],
])
def test_cli_bad_input_is_one_line_exit_2_and_nothing_written(store, tmp_path, args, capsys):
    out = tmp_path / "out"
    base = {"--store": str(store), "--out": str(out)}
    args = list(args)
    for k in ("--store", "--out"):
        if k in args:
            i = args.index(k)
            args[i + 1] = str(tmp_path / "missing.h5") if args[i + 1] == "MISSING" else str(tmp_path / "no" / "out")
        else:
            args += [k, base[k]]
    from dwbench.cli import main
    with pytest.raises(SystemExit) as e:
        main(["run", *args])
    assert e.value.code == 2
    err = capsys.readouterr().err.strip().splitlines()
    assert len(err) == 1 and err[0].startswith("dwbench: error:")
    assert os.listdir(tmp_path) == []


def test_cli_read_only_out_folder(store, tmp_path, capsys):
    ro = tmp_path / "ro"
    ro.mkdir()
    ro.chmod(0o555)
    try:
        if os.access(ro, os.W_OK):
            pytest.skip("running as a user who can write anywhere (root)")
        from dwbench.cli import main
        with pytest.raises(SystemExit) as e:
            main(["run", "--store", str(store), "--method", "triangulate", "--out", str(ro / "run")])
        assert e.value.code == 2
        assert os.listdir(ro) == []
        assert len(capsys.readouterr().err.strip().splitlines()) == 1
    finally:
        ro.chmod(0o755)
