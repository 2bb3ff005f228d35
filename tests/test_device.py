"""``--device``: where torch work runs. CPU tests check that the argument is honoured and refused where
it cannot be; the CUDA test runs only where CUDA exists."""

from __future__ import annotations

import pytest
import torch
from click.testing import CliRunner

import dwbench.device
from dwbench.cli import cli
from dwbench.device import resolve_device, to_device
from dwbench.errors import DwbenchError
from dwbench.runner import run

SB = "synthetic:sb-like"


@pytest.fixture(scope="module")
def store(tmp_path_factory):
    from dwbench.data.prepare import prepare_sample

    return prepare_sample(tmp_path_factory.mktemp("dev") / "s.h5", sources=["gt", SB], max_frames=40, quiet=True,
                          jobs=1)


def test_resolve_device():
    assert resolve_device("cpu") == torch.device("cpu")
    assert resolve_device("auto").type == ("cuda" if torch.cuda.is_available() else resolve_device("auto").type)
    with pytest.raises(DwbenchError, match="--device must be"):
        resolve_device("tpu")
    if not torch.cuda.is_available():
        with pytest.raises(DwbenchError, match="no CUDA"):
            resolve_device("cuda")
    nested = to_device({"a": (torch.zeros(1), [torch.ones(2)]), "b": 3}, "cpu")
    assert nested["b"] == 3 and nested["a"][1][0].device.type == "cpu"


def test_run_records_its_device_and_cpu_results_do_not_change(store, tmp_path):
    kw = dict(input="sparse", interval=1, source=SB, eval_stride=4, options={"ablation": "fusion"})
    a = run(store, "densewarper", out=tmp_path / "a", **kw)
    b = run(store, "densewarper", out=tmp_path / "b", device="auto", **kw) if not torch.cuda.is_available() \
        else run(store, "densewarper", out=tmp_path / "b", device="cpu", **kw)
    assert a["device"] == b["device"] == "cpu"
    assert a["mpjpe_mm"] == b["mpjpe_mm"]


def test_a_cpu_only_method_refuses_a_named_accelerator_and_takes_auto_as_the_cpu(store, tmp_path, monkeypatch):
    monkeypatch.setattr(dwbench.device, "resolve_device", lambda name="auto": torch.device("cuda"))
    with pytest.raises(DwbenchError, match="CPU only"):
        run(store, "triangulate", input="full", source=SB, out=tmp_path / "x", device="cuda")
    assert not (tmp_path / "x").exists()
    m = run(store, "triangulate", input="full", source=SB, out=tmp_path / "y", device="auto")
    assert m["device"] == "cpu"


def test_training_tasks_declare_their_devices(store, tmp_path, monkeypatch):
    from dwbench.device import device_for
    from dwbench.methods import make_train_task

    dw = make_train_task("densewarper", store, source=SB, input="sparse", interval=1, group_stride=8)
    ada = make_train_task("adafuse", store, source=SB, input="full")
    monkeypatch.setattr(dwbench.device, "resolve_device", lambda name="auto": torch.device("cuda"))
    assert device_for("cuda", dw.devices, dw.method).type == "cuda"
    assert device_for("auto", ada.devices, ada.method).type == "cpu"
    with pytest.raises(DwbenchError, match="CPU only"):
        device_for("cuda", ada.devices, ada.method)


def test_cli_refuses_an_absent_device_in_one_line(store, tmp_path):
    if torch.cuda.is_available():
        pytest.skip("CUDA is present here")
    r = CliRunner().invoke(cli, ["run", "--store", str(store), "--method", "triangulate", "--out",
                                 str(tmp_path / "r"), "--device", "cuda", "--quiet"])
    assert r.exit_code == 2 and "no CUDA" in r.output and "Traceback" not in r.output
    assert not (tmp_path / "r").exists()


@pytest.mark.skipif(not torch.cuda.is_available(), reason="needs CUDA")
def test_densewarper_on_cuda_matches_the_cpu(store, tmp_path):
    kw = dict(input="sparse", interval=1, source=SB, eval_stride=4, options={"ablation": "fusion"})
    cpu = run(store, "densewarper", out=tmp_path / "cpu", device="cpu", **kw)
    gpu = run(store, "densewarper", out=tmp_path / "gpu", device="cuda", **kw)
    assert gpu["device"].startswith("cuda")
    assert abs(gpu["mpjpe_mm"]["avg"] - cpu["mpjpe_mm"]["avg"]) < 1e-3


def test_device_index_spelled_and_checked(monkeypatch):
    """``cuda:N`` passes the CLI's spelling check and is refused in one line when device N is absent."""
    res = CliRunner().invoke(cli, ["train", "--device", "cuda:x", "--method", "densewarper", "--store", "s.h5",
                                    "--out", "o"])
    assert res.exit_code == 2 and "cuda:N" in res.output
    res = CliRunner().invoke(cli, ["train", "--device", "cuda:1", "--help"])
    assert res.exit_code == 0
    monkeypatch.setattr(torch.cuda, "is_available", lambda: True)
    monkeypatch.setattr(torch.cuda, "device_count", lambda: 2)
    assert resolve_device("cuda:1") == torch.device("cuda:1")
    with pytest.raises(DwbenchError, match="CUDA devices 0..1"):
        resolve_device("cuda:2")
