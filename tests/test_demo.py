"""``dwbench demo``: its grid (data_specs/demo.yaml) plans every run, and the command runs end to end."""

from __future__ import annotations

import json
import subprocess
import sys
from pathlib import Path

import pytest

from dwbench.data.prepare import prepare_sample
from dwbench.demo import SOURCES, demo_config
from dwbench.sweep import plan_sweep


@pytest.fixture(scope="module")
def small_sample(tmp_path_factory) -> Path:
    store = tmp_path_factory.mktemp("demo") / "sample.h5"
    prepare_sample(store, sources=SOURCES, max_frames=30, quiet=True)
    return store


def test_demo_grid_plans_every_method_and_table(small_sample, tmp_path):
    spec, config, notes = demo_config(small_sample)
    assert notes == []                                    # no method of the grid is missing from the registry
    assert config["train_cpus"] == 1                      # brief trainings run beside each other and the runs
    plan = plan_sweep(config, tmp_path / "demo")
    assert plan.notes == []                               # no cell was left out as unrunnable
    methods = {c.config["method"] for c in plan.cells}
    assert methods == {"triangulate", "interp-linear", "interp-slerp", "interp-mcc", "adafuse", "densewarper"}
    assert len(plan.cells) == 18
    # the learned methods' trainings: MCC (sync), AdaFuse Full and Sparse, DenseWarper (sparse, interval 1)
    assert sorted(t.config["method"] for t in plan.trains.values()) == ["adafuse", "adafuse", "densewarper",
                                                                        "interp-mcc"]
    dw_train = next(t for t in plan.trains.values() if t.config["method"] == "densewarper")
    assert dw_train.config["train"]["max_steps"] == 6 and dw_train.config["train"]["batch_size"] == 2
    for table in ("per-action", "interval", "ablation"):
        assert any(table in c.tables for c in plan.cells), table
    ablation = {c.config["options"].get("ablation") for c in plan.cells if "ablation" in c.tables}
    assert ablation == {"none", "fusion", "full"}
    # interval 6 and 12 rows are in the interval table only (the per-action tables are the paper's at interval 1)
    assert all(c.config["interval"] == 1 for c in plan.cells if "per-action" in c.tables)
    assert {c.config["interval"] for c in plan.cells if "interval" in c.tables} == {1, 6, 12}


def test_demo_command_runs_end_to_end_and_resumes(tmp_path):
    """The shipped demo (every cell, briefly trained models) on 40 frames of each clip (interval 12 needs 37):
    exit 0, every cell done, tables and figures written; a rerun redoes nothing."""
    out = tmp_path / "demo_out"
    cmd = [sys.executable, "-m", "dwbench.cli", "demo", "--out", str(out), "--max-frames", "40", "--quiet"]
    r = subprocess.run(cmd, capture_output=True, text=True, timeout=1500)
    assert r.returncode == 0, r.stderr[-2000:]
    summary = json.loads((out / "demo_summary.json").read_text())
    assert summary["failed"] == [] and summary["counts"] == {"done": 18}
    for kind in ("per-action", "interval", "ablation"):
        for ext in ("md", "tex", "csv"):
            assert (out / f"table_{kind}.{ext}").stat().st_size > 0
    assert "## interval (MPJPE mm, root-relative)" in r.stdout
    pngs = {Path(p).name for p in summary["plots"] if p.endswith(".png")}
    assert {"per_action_mpjpe.png", "vs_interval.png", "train_densewarper_sparse_k1_sb-like.png"} <= pngs
    for p in summary["plots"]:  # every figure fits a page at its DPI (the PNG header's width)
        if p.endswith(".png"):
            width = int.from_bytes(Path(p).read_bytes()[16:20], "big")
            assert 300 < width <= 2000, (p, width)
    again = subprocess.run(cmd, capture_output=True, text=True, timeout=600)
    assert again.returncode == 0, again.stderr[-2000:]
    assert "[1/3]" not in again.stdout                     # the store is kept
    rerun = json.loads((out / "demo_summary.json").read_text())
    assert rerun["counts"] == {"cached": 18} and rerun["runs"] == summary["runs"]
