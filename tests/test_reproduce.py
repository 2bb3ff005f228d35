"""dwbench.reproduce: the built-in sweep lists every table kind of the paper it can fill."""

from __future__ import annotations


from dwbench.report.tables import TABLE_KINDS
from dwbench.reproduce import load_recipe, main_source, reproduce, reproduce_config

from test_sweep import tiny_store


def test_main_source_prefers_simplebaseline():
    assert main_source(["cpn", "gt", "synthetic:sb-like"]) == "synthetic:sb-like"
    assert main_source(["cpn", "gt"]) == "cpn"
    assert main_source(["gt", "synthetic:noisy"]) == "synthetic:noisy"
    assert main_source(["gt"]) == "gt"


def test_config_fills_sources_and_skips_absent_methods(tmp_path):
    store = tiny_store(tmp_path / "s.h5", 24)
    spec = load_recipe()
    config, notes = reproduce_config(store, quick=True, methods=["triangulate", "no-such"], recipe=spec)
    assert {g["table"] for g in config["grid"]} == {t["name"] for t in spec["tables"]} - {"ablation"}
    assert all(g["method"] == ["triangulate"] and g["source"] == ["gt"] for g in config["grid"])
    assert any("no-such" in n for n in notes) and any("left out" in n for n in notes)
    assert config["run"]["eval_stride"] == spec["quick"]["run"]["eval_stride"]


def test_quick_stride_grows_with_the_store(tmp_path):
    store = tiny_store(tmp_path / "s.h5", 100)
    spec = load_recipe()
    small, _ = reproduce_config(store, quick=True, recipe=spec)
    assert small["run"]["eval_stride"] == spec["quick"]["run"]["eval_stride"]  # few frames: the floor
    tight = {**spec, "quick": {**spec["quick"], "eval_frames": 10}}
    big, _ = reproduce_config(store, quick=True, recipe=tight)
    from dwbench.data.store import open_store
    with open_store(store) as s:
        frames = sum(s.sequence(n).n_frames for n in s.sequence_names(split="test"))
    assert big["run"]["eval_stride"] == -(-frames // 10) > small["run"]["eval_stride"]
    full, _ = reproduce_config(store, quick=False, recipe=tight)
    assert "eval_stride" not in full["run"] and "train_cpus" not in full
    assert big["train_cpus"] == spec["quick"]["train_cpus"]


def test_reproduce_quick_lists_every_table(tmp_path):
    store = tiny_store(tmp_path / "s.h5", 100)
    r = reproduce(store, tmp_path / "rep", quick=True, methods=["triangulate"], max_parallel=2,
                  progress=False, echo=lambda s: None)
    assert r["counts"].get("done", 0) >= 6
    report = (tmp_path / "rep" / "report.md").read_text()
    kinds = {t["name"] for t in load_recipe()["tables"]}
    assert kinds == set(TABLE_KINDS) - {"3dhp"}
    for kind in kinds:
        assert f"## {kind} (" in report
    assert "## per-action (p-mpjpe)" in report and "(paper)" in report
    assert "skipped" in report  # the learned / absent methods are named, not faked
