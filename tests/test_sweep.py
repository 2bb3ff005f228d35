"""dwbench.sweep: grid expansion, content-hashed cells, resume, retry, local and Ray executors."""

from __future__ import annotations

import itertools
import json
import os
import signal
import subprocess
import sys
import time
from pathlib import Path

import pytest
import yaml

from dwbench.errors import DwbenchError
from dwbench.sweep import expand_grid, import_ray, load_config, plan_sweep, run_sweep

ACTIONS = ("Walking", "Eating")


def tiny_store(path: Path, max_frames: int) -> Path:
    """Two actions of S1 (train) and S9 (test) of the embedded sample, ``max_frames`` frames each."""
    from dwbench.data.prepare import build_store
    from dwbench.data.sample import sample_sequences

    seqs = [s for s in sample_sequences(max_frames=max_frames) if s.action in ACTIONS and s.subaction <= 1]
    return build_store(seqs, path, dataset="sample", sources=["gt"], heatmaps="none", quiet=True)


GRID = {"method": ["triangulate", "interp-slerp"], "input": ["sparse", "sync"], "interval": [1, 2]}


def write_config(d: Path, store: Path, grid=GRID) -> Path:
    p = d / "sweep.yaml"
    p.write_text(yaml.safe_dump({"store": str(store), "grid": grid}))
    return p


def metrics_by_hash(out: Path) -> dict:
    """Every finished cell's metrics.json under a sweep folder, by cell hash (folder name suffix)."""
    return {p.parent.parent.name.rsplit("-", 1)[1]: json.loads(p.read_text())
            for p in out.glob("cells/*/run/metrics.json")}


@pytest.fixture(scope="module")
def store(tmp_path_factory) -> Path:
    return tiny_store(tmp_path_factory.mktemp("store") / "tiny.h5", 24)


@pytest.fixture(scope="module")
def local_sweep(store, tmp_path_factory):
    d = tmp_path_factory.mktemp("local")
    out = d / "out"
    result = run_sweep(write_config(d, store), out, max_parallel=2, progress=False, echo=lambda s: None)
    return d, out, result


def test_expand_grid_is_sorted_product():
    grid = {"b": [1, 2], "a": ["x", "y", "z"], "c": 5}
    expected = [{"a": a, "b": b, "c": 5} for a in ["x", "y", "z"] for b in [1, 2]]  # nested loops, sorted keys
    assert expand_grid(grid) == expected
    assert expand_grid(dict(reversed(list(grid.items())))) == expected
    with pytest.raises(DwbenchError):
        expand_grid({"a": []})


def test_plan_drops_impossible_cells_and_hashes_stably(store, tmp_path):
    config = load_config(write_config(tmp_path, store))
    plan = plan_sweep(config, tmp_path / "o")
    combos = [(m, i, k) for m, i, k in itertools.product(*GRID.values())
              if (m, i) in (("triangulate", "sparse"), ("interp-slerp", "sync"))]
    assert [(c.config["method"], c.config["input"], c.config["interval"]) for c in plan.cells] == combos
    assert len(plan.notes) == 2 and all("does not take" in n for n in plan.notes)
    again = plan_sweep(load_config(write_config(tmp_path, store)), tmp_path / "o")
    assert [c.hash for c in plan.cells] == [c.hash for c in again.cells]
    assert len({c.hash for c in plan.cells}) == len(plan.cells)
    unknown = dict(config, grid={"method": ["no-such-method", "triangulate"], "input": "sparse"})
    assert any("no-such-method" in n for n in plan_sweep(unknown, tmp_path / "o").notes)


def test_each_window_gets_a_model_trained_for_it(store, tmp_path):
    # a learned method on non-uniform input trains one model per window (and the uniform cell another)
    grid = [{"method": "densewarper", "input": "sparse", "window": [6, 10]},
            {"method": "densewarper", "input": "sparse", "interval": 1}]
    plan = plan_sweep(load_config(write_config(tmp_path, store, grid)), tmp_path / "o")
    trains = {c.config["window"]: c.config["train"]["options"] for c in plan.cells}
    assert set(trains) == {6, 10, None}
    assert trains[6]["window"] == 6 and trains[10]["window"] == 10 and "window" not in trains[None]
    assert len({c.needs for c in plan.cells}) == 3


def test_local_sweep_matches_direct_runs(local_sweep, store, tmp_path):
    from dwbench.runner import run

    d, out, result = local_sweep
    assert result["counts"] == {"done": 4} and not result["failed"]
    index = json.loads((out / "sweep.json").read_text())
    for cell in index["cells"].values():
        c = cell["config"]
        direct = run(store, c["method"], input=c["input"], interval=c["interval"], out=tmp_path / cell["dir"][-16:])
        got = json.loads(Path(cell["metrics"]).read_text())
        assert got["mpjpe_mm"] == direct["mpjpe_mm"] and got["p_mpjpe_mm"] == direct["p_mpjpe_mm"]
        assert got["interval"] == c["interval"] and Path(cell["dir"]).name.endswith(cell["dir"][-16:])
    report = (out / "report.md").read_text()
    assert "interval (mpjpe)" in report and "Triangulate (weighted)+SLERP" in report
    assert (out / "report.csv").read_text().startswith("table,")
    assert "tabular" in (out / "report.tex").read_text()


def test_rerun_skips_and_changed_option_reruns_only_its_cells(local_sweep, store):
    d, out, first = local_sweep
    before = {p: p.stat().st_mtime_ns for p in out.glob("cells/*/run/metrics.json")}
    again = run_sweep(write_config(d, store), out, progress=False, echo=lambda s: None)
    assert again["counts"] == {"cached": 4}
    assert {p: p.stat().st_mtime_ns for p in out.glob("cells/*/run/metrics.json")} == before
    changed = dict(GRID, interval=[1, 3])
    third = run_sweep(write_config(d, store, changed), out, progress=False, echo=lambda s: None)
    assert third["counts"] == {"cached": 2, "done": 2}
    assert all(p.stat().st_mtime_ns == t for p, t in before.items())


def test_failed_cell_does_not_stop_others_and_retry(store, tmp_path):
    grid = [{"method": "triangulate", "input": "sparse", "interval": 1},
            {"method": "triangulate", "input": "sparse", "interval": 1, "source": "no_such_source"}]
    cfg = write_config(tmp_path, store, grid)
    out = tmp_path / "out"
    r = run_sweep(cfg, out, progress=False, echo=lambda s: None)
    assert r["counts"] == {"done": 1, "failed": 1}
    log = Path(r["failed"][0])
    assert log.name == "log.txt" and (log.parent / "FAILED").exists() and "no_such_source" in log.read_text()
    errors = [ln for ln in log.read_text().splitlines() if ln.startswith("dwbench: error:")]
    assert len(errors) == 1 and "no_such_source" in errors[0] and "Traceback" not in log.read_text()
    t_log = log.stat().st_mtime_ns
    r2 = run_sweep(cfg, out, progress=False, echo=lambda s: None)
    assert r2["counts"] == {"cached": 1, "failed": 1} and log.stat().st_mtime_ns == t_log
    r3 = run_sweep(cfg, out, retry_failed=True, progress=False, echo=lambda s: None)
    assert r3["counts"] == {"cached": 1, "failed": 1} and log.stat().st_mtime_ns > t_log


def test_killed_sweep_resumes(store, tmp_path):
    cfg = write_config(tmp_path, store)
    out = tmp_path / "out"
    p = subprocess.Popen([sys.executable, "-m", "dwbench.cli", "sweep", str(cfg), "--out", str(out),
                          "--max-parallel", "1", "--quiet"], start_new_session=True,
                         stdout=subprocess.DEVNULL, stderr=subprocess.DEVNULL)
    try:
        deadline = time.time() + 120
        while not list(out.glob("cells/*/run/metrics.json")) and time.time() < deadline and p.poll() is None:
            time.sleep(0.2)
    finally:
        os.killpg(p.pid, signal.SIGKILL)  # the sweep and its cell process, like a machine going away
        p.wait()
    finished = len(list(out.glob("cells/*/run/metrics.json")))
    assert 1 <= finished < 4
    r = run_sweep(cfg, out, progress=False, echo=lambda s: None)
    assert r["counts"].get("cached", 0) >= finished and sum(r["counts"].values()) == 4
    assert set(r["counts"]) <= {"cached", "done"}


def test_missing_ray_is_a_clear_error(monkeypatch):
    monkeypatch.setitem(sys.modules, "ray", None)
    with pytest.raises(DwbenchError, match=r"pip install -e \.\[ray\]"):
        import_ray()


def test_ray_executor_starts_its_own_ray_without_an_address(monkeypatch):
    """Without --address the sweep starts a Ray of its own even where one already runs on the machine (joining it
    would make Ray refuse num_cpus); with an address it joins that cluster."""
    from types import SimpleNamespace

    from dwbench.sweep.executors import RayExecutor

    calls = []
    fake = SimpleNamespace(is_initialized=lambda: False, init=lambda **kw: calls.append(kw),
                           cluster_resources=lambda: {"CPU": 8}, remote=lambda f: f)
    monkeypatch.setitem(sys.modules, "ray", fake)
    assert RayExecutor(2).capacity == 2
    assert calls[-1]["address"] == "local" and calls[-1]["num_cpus"] == 2
    assert RayExecutor(2, address="10.0.0.1:6379").capacity == 8
    assert calls[-1]["address"] == "10.0.0.1:6379" and "num_cpus" not in calls[-1]


def test_ray_executor_gives_identical_metrics(local_sweep, store, tmp_path):
    pytest.importorskip("ray")
    d, out_local, _ = local_sweep
    out = tmp_path / "ray"
    r = run_sweep(write_config(tmp_path, store), out, executor="ray", max_parallel=2, progress=False,
                  echo=lambda s: None)
    assert r["counts"] == {"done": 4}
    local, ray_m = metrics_by_hash(out_local), metrics_by_hash(out)
    assert set(ray_m) <= set(local) and len(ray_m) == 4  # same cell hashes: the executor is not in the hash
    for h, m in ray_m.items():
        assert m["mpjpe_mm"] == local[h]["mpjpe_mm"] and m["p_mpjpe_mm"] == local[h]["p_mpjpe_mm"]
    assert json.loads((out / "sweep.json").read_text())["executor"] == "ray"


def _free_port() -> int:
    import socket

    with socket.socket() as s:
        s.bind(("127.0.0.1", 0))
        return s.getsockname()[1]


def test_ray_executor_on_an_existing_cluster_address(local_sweep, store, tmp_path):
    # `--address`: a Ray head started outside the sweep (as on a lab's cluster), loopback only
    pytest.importorskip("ray")
    ray_cli = Path(sys.executable).with_name("ray")
    if not ray_cli.exists():
        pytest.skip("the ray command is not installed beside this Python")
    port = _free_port()
    env = {**os.environ, "RAY_USAGE_STATS_ENABLED": "0"}
    start = subprocess.run([str(ray_cli), "start", "--head", f"--port={port}", "--node-ip-address=127.0.0.1",
                            "--num-cpus=2", "--include-dashboard=false", "--disable-usage-stats"],
                           env=env, capture_output=True, text=True, timeout=180)
    try:
        assert start.returncode == 0, start.stderr[-2000:]
        _, out_local, _ = local_sweep
        out = tmp_path / "cluster"
        r = run_sweep(write_config(tmp_path, store), out, executor="ray", address=f"127.0.0.1:{port}",
                      progress=False, echo=lambda s: None)
        assert r["counts"] == {"done": 4}
        local, ray_m = metrics_by_hash(out_local), metrics_by_hash(out)
        for h, m in ray_m.items():
            assert m["mpjpe_mm"] == local[h]["mpjpe_mm"]
    finally:
        subprocess.run([str(ray_cli), "stop", "--force"], env=env, capture_output=True, timeout=120)


def test_cell_hashes_follow_the_code_not_the_commit(store, tmp_path, monkeypatch):
    import dwbench.provenance as prov
    import dwbench.sweep as sweep
    import dwbench.sweep.plan  # noqa: F401  (where the plan reads the hashes)

    config = load_config(write_config(tmp_path, store))
    before = [c.hash for c in plan_sweep(config, tmp_path / "o").cells]
    monkeypatch.setattr(sweep.plan, "git_hash", lambda: "another-commit")  # e.g. a README-only commit
    assert [c.hash for c in plan_sweep(config, tmp_path / "o").cells] == before
    monkeypatch.setattr(sweep.plan, "code_hash", lambda: "other-code")     # a change to dwbench's source
    assert not set(c.hash for c in plan_sweep(config, tmp_path / "o").cells) & set(before)
    assert prov.code_hash() == prov.code_hash() and len(prov.code_hash()) == 16
    # the compiled kernel's source computes results too: a fix to it must invalidate finished cells
    assert any(p.name == "deform_warp.c" for p in prov.code_files())


def _sweep_cli(cfg: Path, out: Path) -> subprocess.CompletedProcess:
    return subprocess.run([sys.executable, "-m", "dwbench.cli", "sweep", str(cfg), "--out", str(out), "--quiet"],
                          capture_output=True, text=True)


@pytest.mark.parametrize("bad, says", [
    ({"grid": {"method": ["triangulate"], "intervl": [1, 6]}}, "no option 'intervl'"),
    ({"grid": {"method": ["triangulate"], "weighted": ["maybe"]}}, "weighted='maybe' is not true or false"),
    ({"grid": {"method": ["densewarper"], "input": ["sparse"], "lam": ["abc"]}}, "lam='abc' is not a number"),
    ({"grid": {"method": ["triangulate"], "interval": [0]}}, "interval=0 is not a whole number >= 1"),
    ({"grid": {"method": ["interp-mcc"], "input": ["sync"], "train.widht": [8]}}, "no option 'widht'"),
    ({"grid": {"method": ["triangulate"]}, "rnu": {"split": "test"}}, "unknown key 'rnu'"),
    ({"grid": {"method": ["triangulate"]}, "run": [1, 2]}, "`run:` is a mapping"),
    ({"grid": {"method": ["triangulate"]}, "store": 5}, "a store is a path"),
    ({"grid": {"method": ["triangulate"], "interval": list(range(1000)), "seed": list(range(1000))}},
     "1,000,000 cells"),
], ids=["typo", "bool", "float", "range", "train-typo", "top-key", "run-list", "store-int", "huge"])
def test_bad_sweep_is_refused_before_any_cell_starts(store, tmp_path, bad, says):
    """A typo or a bad value anywhere in the grid: one line, exit 2, nothing started."""
    cfg = tmp_path / "sweep.yaml"
    cfg.write_text(yaml.safe_dump({"store": str(store), **bad}))
    out = tmp_path / "out"
    t = time.time()
    r = _sweep_cli(cfg, out)
    assert r.returncode == 2, r.stderr
    lines = r.stderr.strip().splitlines()
    assert len(lines) == 1 and says in lines[0], r.stderr
    assert not (out / "cells").exists() and not (out / "train").exists()
    assert time.time() - t < 60


def test_sweep_with_a_failed_cell_exits_nonzero(store, tmp_path):
    grid = [{"method": "triangulate", "input": "sparse"}, {"method": "triangulate", "source": "no_such_source"}]
    r = _sweep_cli(write_config(tmp_path, store, grid), tmp_path / "out")
    assert r.returncode == 1, r.stderr
    assert "1 job(s) failed" in r.stderr and "failed: see" in r.stderr
    assert len(list((tmp_path / "out").glob("cells/*/run/metrics.json"))) == 1  # the finished cell stays


def test_training_fields_are_trainconfigs():
    """A sweep's `train:` keys that are training fields come from TrainConfig itself (val_every was missing)."""
    import dataclasses

    from dwbench.sweep import TRAIN_FIELDS
    from dwbench.train import TrainConfig

    assert set(TRAIN_FIELDS) == {f.name for f in dataclasses.fields(TrainConfig)}
    assert "val_every" in TRAIN_FIELDS


def test_val_every_reaches_the_training(store, tmp_path):
    cfg = {"store": str(store), "train": {"max_steps": 2, "val_every": 1, "interp-mcc": {"width": 8, "layers": 1}},
           "grid": {"method": ["interp-mcc"], "input": ["sync"], "interval": [2]}}
    plan = plan_sweep(cfg, tmp_path / "out")
    (train,) = plan.trains.values()
    assert train.config["train"]["val_every"] == 1 and "val_every" not in train.config["options"]


def test_every_report_row_names_its_cell(local_sweep):
    import csv

    d, out, result = local_sweep
    rows = list(csv.DictReader((out / "report.csv").open()))
    cells = {p.name for p in (out / "cells").iterdir()}
    assert rows and all(r["run"] in cells for r in rows), {r["run"] for r in rows} - cells
