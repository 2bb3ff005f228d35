"""Schema versions (dwbench/versions.py): every earlier form dwbench wrote is read through its migration to the same
result, a newer or unknown version is refused in one line naming the file, and today's writers stamp the current
version. The old forms are built here from what today's writers produce, with what they lacked removed."""

from __future__ import annotations

import json
import shutil
from pathlib import Path

import pytest
import torch

from dwbench import versions
from dwbench.errors import DwbenchError
from dwbench.train import TrainConfig, load_model_file, train
from dwbench.versions import KEY, current, migrate
from cli_helpers import cli_exit, tiny_store

from test_train import CFG, ToyTask

MCC = ["--method", "interp-mcc", "--input", "sync", "--interval", "2"]
MCC_TRAIN = [*MCC, "--epochs", "1", "--batch-size", "8", "--option", "width=16", "--option", "layers=1",
             "--option", "frame_stride=10", "--option", "max_val_sequences=1", "--quiet"]
#: fields a resumable checkpoint gained over time (the oldest dwbench checkpoints have none of them)
LATER_RESUME_FIELDS = ("timing", "extended", "elapsed_s", "validation_due")


@pytest.fixture(scope="module")
def store(tmp_path_factory):
    out = tmp_path_factory.mktemp("versions") / "s.h5"
    tiny_store(out)
    return out


@pytest.fixture(scope="module")
def run_dir(store, tmp_path_factory):
    from dwbench.runner import run

    out = tmp_path_factory.mktemp("versions_run") / "tri"
    run(store, "triangulate", out=out, input="sparse", interval=2)
    return out


def _load(path: Path) -> dict:
    return torch.load(path, map_location="cpu", weights_only=True)


def _as_version_0(ck: dict, *, oldest: bool) -> dict:
    """``ck`` as a dwbench without checkpoint versions wrote it: no ``schema_version`` and no ``val_every`` when it
    was None (today's form of version 0); ``oldest`` also drops the fields resumable checkpoints gained later."""
    old = {k: v for k, v in ck.items() if k != KEY and not (oldest and k in LATER_RESUME_FIELDS)}
    if isinstance(old.get("train_config"), dict) and old["train_config"].get("val_every") is None:
        old["train_config"] = {k: v for k, v in old["train_config"].items() if k != "val_every"}
    return old


# -- checkpoints -----------------------------------------------------------------------------------

@pytest.mark.parametrize("oldest", [False, True], ids=["version-0-today", "version-0-oldest"])
@pytest.mark.parametrize("val_every", [None, 5])
def test_a_version_0_checkpoint_resumes_to_the_same_weights_and_log(tmp_path, oldest, val_every):
    cfg = TrainConfig(**{**CFG.to_dict(), "val_every": val_every})
    ref = train(ToyTask(), tmp_path / "ref", cfg, quiet=True)
    with pytest.raises(RuntimeError):
        train(ToyTask(crash_at=13), tmp_path / "run", cfg, quiet=True)
    ck_path = tmp_path / "run" / "checkpoint.pt"
    ck = _load(ck_path)
    assert ck[KEY] == current("checkpoint") and 0 < ck["step"] < 24
    old = _as_version_0(ck, oldest=oldest)
    assert KEY not in old and ("val_every" in old["train_config"]) == (val_every is not None)
    torch.save(old, ck_path)
    again = train(ToyTask(), tmp_path / "run", cfg, quiet=True)
    for k in ref["state_dict"]:
        assert torch.equal(ref["state_dict"][k], again["state_dict"][k]), k
    assert (tmp_path / "run" / "train_log.jsonl").read_bytes() == (tmp_path / "ref" / "train_log.jsonl").read_bytes()
    # the migrated train_config equals today's, so the resume is no extension
    assert again["extended"] == [] and again["train_config"] == ref["train_config"]
    assert _load(tmp_path / "run" / "model.pt")[KEY] == current("checkpoint")


def test_migrating_a_version_0_checkpoint_fills_what_it_lacks_and_changes_nothing_else():
    state = {"w": torch.ones(2)}
    v0 = {"method": "toy", "config": {"width": 4}, "train_config": {"epochs": 1, "seed": 0}, "state_dict": state,
          "optimizer": {}, "step": 3, "log": [{"step": 3, "loss": 1.0}]}
    before = json.dumps({k: v for k, v in v0.items() if k != "state_dict"}, sort_keys=True)
    v1 = migrate("checkpoint", v0, "ck.pt")
    assert json.dumps({k: v for k, v in v0.items() if k != "state_dict"}, sort_keys=True) == before  # not mutated
    assert v1[KEY] == 1 and v1["state_dict"] is state
    assert v1["train_config"] == {"epochs": 1, "seed": 0, "val_every": None}
    assert (v1["timing"], v1["extended"], v1["elapsed_s"], v1["validation_due"]) == ([], [], 0.0, False)
    assert {k: v1[k] for k in v0} == {**v0, "train_config": v1["train_config"]}
    # a model.pt (no optimizer) gets no resume state; an import's train_config None stays None
    final = migrate("checkpoint", {"method": "toy", "config": {}, "train_config": None, "state_dict": {}}, "m.pt")
    assert final["train_config"] is None and "elapsed_s" not in final and "validation_due" not in final
    # values an older file has are kept
    kept = migrate("checkpoint", {**v0, "train_config": {"val_every": 7}, "elapsed_s": 2.5}, "ck.pt")
    assert kept["train_config"] == {"val_every": 7} and kept["elapsed_s"] == 2.5


def _densewarper_file(path: Path, warp_input: str, *, keep_key: bool) -> dict:
    """A small densewarper model.pt; without ``keep_key`` its arch has no ``warp_input`` (before the option)."""
    from dwbench.methods.densewarper.model import DenseWarperModel

    model = DenseWarperModel(n_joints=17, heatmap_size=16, channels=4, blocks=1, warp_input=warp_input)
    arch = {k: v for k, v in model.config().items() if keep_key or k != "warp_input"}
    torch.save({"method": "densewarper", "config": {"schedule_kind": "interleaved", "interval": 1, "window": None,
                                                    "n_views": 4, "arch": arch},
                "train_config": None, "state_dict": model.state_dict(), "log": []}, path)
    return model.state_dict()


def test_a_densewarper_model_written_before_warp_input_warps_the_own_heatmap(tmp_path):
    from dwbench.methods.densewarper.method import load_densewarper

    state = _densewarper_file(tmp_path / "old.pt", "own", keep_key=False)
    model, config = load_densewarper(tmp_path / "old.pt")
    assert model.warp_input == "own" and config["arch"]["warp_input"] == "own"
    for k, v in model.state_dict().items():
        assert torch.equal(v, state[k]), k
    _densewarper_file(tmp_path / "fused.pt", "fused", keep_key=True)  # a version-0 file that names it keeps it
    assert load_densewarper(tmp_path / "fused.pt")[0].warp_input == "fused"


@pytest.mark.parametrize("version", [2, 99])
def test_a_newer_checkpoint_is_refused_in_one_line_by_run_and_train(store, tmp_path, capsys, version):
    out = tmp_path / "model"
    rc, err = cli_exit(["train", "--store", str(store), *MCC_TRAIN, "--out", str(out)], capsys)
    assert rc == 0, err
    for name in ("model.pt", "checkpoint.pt"):
        blob = _load(out / name)
        assert blob[KEY] == current("checkpoint"), name
        torch.save({**blob, KEY: version}, out / name)
    rc, err = cli_exit(["run", "--store", str(store), *MCC, "--checkpoint", str(out / "model.pt"),
                    "--out", str(tmp_path / "r"), "--quiet"], capsys)
    assert rc == 2 and len(err) == 1, err
    assert err[0].startswith(f"dwbench: error: {out / 'model.pt'}: checkpoint schema version {version} is newer"), err
    assert "upgrade dwbench" in err[0] and not (tmp_path / "r").exists()
    (out / "model.pt").unlink()  # a training folder stopped early: train resumes from checkpoint.pt
    rc, err = cli_exit(["train", "--store", str(store), *MCC_TRAIN, "--out", str(out)], capsys)
    assert rc == 2 and len(err) == 1, err
    assert f"{out / 'checkpoint.pt'}: checkpoint schema version {version} is newer" in err[0], err


@pytest.mark.parametrize("bad", [-1, 1.5, "1", True, None])
def test_an_unknown_checkpoint_version_is_refused(tmp_path, bad):
    path = tmp_path / "model.pt"
    torch.save({KEY: bad, "method": "toy", "config": {}, "state_dict": {}}, path)
    with pytest.raises(DwbenchError, match="schema") as e:
        load_model_file(path, "toy")
    assert str(e.value).startswith(f"{path}: ") and "\n" not in str(e.value)


def test_today_s_import_of_the_official_checkpoint_is_stamped(tmp_path):
    from test_import_official import _official_file, _official_warpers

    from dwbench.methods.densewarper.official import import_official

    src = _official_file(tmp_path / "h36m.pth.tar", _official_warpers())
    record = import_official(src, tmp_path / "dw")
    assert record[KEY] == _load(tmp_path / "dw" / "model.pt")[KEY] == current("checkpoint")


# -- metrics.json ----------------------------------------------------------------------------------

def _copy_run(run_dir: Path, parent: Path, edit) -> Path:
    """A copy of ``run_dir`` (same folder name, under ``parent``) with its metrics.json edited."""
    dst = parent / run_dir.name
    shutil.copytree(run_dir, dst)
    m = json.loads((dst / "metrics.json").read_text())
    (dst / "metrics.json").write_text(json.dumps(edit(m), indent=2))
    return dst


def test_metrics_of_every_earlier_form_read_as_today_s(run_dir, tmp_path):
    from dwbench.report import build_table, render
    from dwbench.report.runs import load_run

    today = load_run(run_dir)
    assert today.metrics[KEY] == current("metrics") == 1
    v0 = _copy_run(run_dir, tmp_path / "v0", lambda m: {k: v for k, v in m.items() if k != KEY})
    assert load_run(v0).metrics == today.metrics
    later = ("source_profile", "device", "excluded", "no_gt3d", "train_dir")  # added within version 1
    v1 = _copy_run(run_dir, tmp_path / "v1", lambda m: {k: v for k, v in m.items() if k not in later})
    early = load_run(v1)
    assert early.source == today.source and early.value("mpjpe_mm") == today.value("mpjpe_mm")
    tables = [render(build_table([d], "per-action", "mpjpe"), "markdown") for d in (run_dir, v0)]
    assert tables[0] == tables[1] and f"{today.value('mpjpe_mm'):.1f}" in tables[0]


@pytest.mark.parametrize("version", [2, "1", 0.5, -1])
def test_newer_or_unknown_metrics_are_refused_in_one_line(run_dir, tmp_path, capsys, version):
    bad = _copy_run(run_dir, tmp_path / "bad", lambda m: {**m, KEY: version})
    rc, err = cli_exit(["report", str(bad), "--format", "csv"], capsys)
    assert rc == 2 and len(err) == 1, err
    assert err[0].startswith(f"dwbench: error: {bad / 'metrics.json'}: metrics.json "), err
    assert ("is newer" in err[0]) == (version == 2), err


def test_runs_stamp_the_current_metrics_version(run_dir):
    assert json.loads((run_dir / "metrics.json").read_text())[KEY] == current("metrics")


# -- sweep cells -----------------------------------------------------------------------------------

def _plan(tmp_path, store):
    from dwbench.sweep import plan_sweep

    config = {"store": str(store), "run": {"interval": 2}, "grid": {"method": ["triangulate"], "input": ["sparse"]}}
    return plan_sweep(config, tmp_path / "sweep")


def test_sweep_cells_stamp_the_version_outside_their_hash(store, tmp_path, monkeypatch):
    from dwbench.sweep.jobs import _prepare_dir

    plan = _plan(tmp_path, store)
    (cell,) = plan.cells
    _prepare_dir(cell)
    for name, content in (("config.json", cell.config), ("job.json", cell.work)):
        written = json.loads((cell.dir / name).read_text())
        assert written[KEY] == current("sweep cell") and {k: v for k, v in written.items() if k != KEY} == \
            json.loads(json.dumps(content, default=str)), name
    # a later sweep cell version keeps every cell's folder (its hash does not contain the version)
    bumped = versions.Kind("sweep cell configuration", 2, 0, 0, (*versions.KINDS["sweep cell"].steps, dict),
                           versions.KINDS["sweep cell"].redo)
    monkeypatch.setitem(versions.KINDS, "sweep cell", bumped)
    assert [c.dir for c in _plan(tmp_path, store).cells] == [cell.dir]


def test_a_version_0_job_runs_and_a_newer_one_is_refused(store, tmp_path, one_torch_thread):
    from dwbench.sweep.jobs import _prepare_dir, _work

    (cell,) = _plan(tmp_path, store).cells
    _prepare_dir(cell)
    job = cell.dir / "job.json"
    work = json.loads(job.read_text())
    job.write_text(json.dumps({**work, KEY: 2}))
    with pytest.raises(DwbenchError, match=r"sweep cell configuration schema version 2 is newer") as e:
        _work(str(job))
    assert str(e.value).startswith(f"{job}: ") and not (cell.dir / "run").exists()
    job.write_text(json.dumps({k: v for k, v in work.items() if k != KEY}))  # version 0: no key
    assert _work(str(job)) == 0
    assert json.loads((cell.dir / "run" / "metrics.json").read_text())["method"] == "triangulate"


# -- the store and the table of kinds ------------------------------------------------------------

def test_a_store_without_a_version_is_refused_in_one_line(store, tmp_path):
    import h5py

    from dwbench.data.store import open_store

    bad = tmp_path / "nov.h5"
    shutil.copy(store, bad)
    with h5py.File(bad, "a") as f:
        del f.attrs[KEY]
    with pytest.raises(DwbenchError, match="store has no schema_version.*dwbench prepare") as e:
        open_store(bad)
    assert str(e.value).startswith(f"{bad}: ")
    assert open_store(store).attrs[KEY] == current("store")


def test_every_kind_reads_each_version_from_its_oldest_to_the_current():
    for name, kind in versions.KINDS.items():
        for v in range(kind.oldest, kind.current + 1):
            assert migrate(name, {KEY: v}, "f")[KEY] == kind.current, (name, v)
        with pytest.raises(DwbenchError, match="newer"):
            migrate(name, {KEY: kind.current + 1}, "f")
        with pytest.raises(DwbenchError, match="not a mapping"):
            migrate(name, [1], "f")
