"""Determinism: the same command with the same seed gives identical stores, predictions and metrics (also in
another process with another hash seed); another seed changes the synthetic 2D noise and non-uniform schedules."""

from __future__ import annotations

import json
import os
import subprocess
import sys

import h5py
import numpy as np
import pytest

from bad_inputs.compare import VOLATILE_PROVENANCE, differences, snapshot
from dwbench.cli import main

PREPARE = ["prepare", "sample", "--quiet", "--max-frames", "30", "--source", "gt", "--source", "synthetic:sb-like"]
RUN = ["run", "--method", "triangulate", "--input", "sparse", "--interval", "1", "--window", "6", "--source",
       "synthetic:sb-like"]


def _cli(argv):
    with pytest.raises(SystemExit) as e:
        main(argv)
    assert e.value.code == 0, argv


@pytest.fixture(scope="module")
def stores(tmp_path_factory):
    d = tmp_path_factory.mktemp("det")
    paths = {}
    for name, seed in (("a", 1), ("b", 1), ("c", 2)):
        paths[name] = d / f"{name}.h5"
        _cli([*PREPARE, "--seed", str(seed), "--out", str(paths[name])])
    paths["proc"] = d / "proc.h5"
    env = {**os.environ, "PYTHONHASHSEED": "12345"}
    subprocess.run([sys.executable, "-m", "dwbench.cli", *PREPARE, "--seed", "1", "--out", str(paths["proc"])],
                   check=True, capture_output=True, env=env)
    return paths


def test_same_seed_same_store(stores):
    ref = snapshot(stores["a"])
    assert differences(snapshot(stores["b"]), ref) == []
    assert differences(snapshot(stores["proc"]), ref) == []


def _keypoints(path, source):
    with h5py.File(path, "r") as f:
        return np.concatenate([f[f"sequences/S9/{n}/sources/{source}/keypoints"][()].ravel()
                               for n in sorted(f["sequences/S9"])])


def test_other_seed_changes_synthetic_noise_only(stores):
    np.testing.assert_array_equal(_keypoints(stores["a"], "gt"), _keypoints(stores["c"], "gt"))
    a, c = _keypoints(stores["a"], "synthetic:sb-like"), _keypoints(stores["c"], "synthetic:sb-like")
    assert np.mean(a != c) > 0.9  # essentially every coordinate is drawn anew


def _run(store, out, seed):
    _cli([*RUN, "--store", str(store), "--seed", str(seed), "--out", str(out)])
    metrics = json.loads((out / "metrics.json").read_text())
    for k in VOLATILE_PROVENANCE:
        metrics["provenance"].pop(k, None)
    return metrics, snapshot(out / "predictions.h5"), json.loads((out / "schedule.json").read_text())


def test_same_seed_same_predictions_and_metrics(stores, tmp_path):
    m1, p1, s1 = _run(stores["a"], tmp_path / "r1", 3)
    m2, p2, s2 = _run(stores["a"], tmp_path / "r2", 3)
    assert differences(p1, p2) == []
    assert s1 == s2
    assert m1 == m2
    m3, p3, s3 = _run(stores["a"], tmp_path / "r3", 4)
    assert s3 != s1, "another seed must place the non-uniform captures differently"
    assert any("data differs" in d and d.endswith("pred3d") for d in differences(p1, p3))
    assert m3["mpjpe_mm"]["avg"] != m1["mpjpe_mm"]["avg"]
