"""Checkpoints and annotation pickles are data, not code: a file carrying a payload is refused in one line and
nothing in it runs; dwbench's own checkpoints hold only what a weights-only load admits."""

from __future__ import annotations

import pickle
from pathlib import Path

import numpy as np
import pytest
import torch

from dwbench.errors import DwbenchError
from cli_helpers import cli_exit, tiny_store

MCC = ["--method", "interp-mcc", "--input", "sync", "--interval", "2"]
TRAIN = [*MCC, "--epochs", "1", "--batch-size", "8", "--option", "width=16", "--option", "layers=1",
         "--option", "frame_stride=10", "--option", "max_val_sequences=1", "--quiet"]


class Payload:
    """Unpickling this creates ``marker``: what a shared model file could do to whoever loads it."""

    def __init__(self, marker: Path):
        self.marker = str(marker)

    def __reduce__(self):
        return open, (self.marker, "w")


@pytest.fixture(scope="module")
def store(tmp_path_factory):
    out = tmp_path_factory.mktemp("untrusted") / "s.h5"
    tiny_store(out)
    return out


def _payload_checkpoint(path: Path, marker: Path) -> None:
    """A file that looks like a dwbench checkpoint (every field a load or resume reads) with a payload in it."""
    torch.save({"method": "interp-mcc", "config": {"interval": 2}, "train_config": {}, "state_dict": {},
                "optimizer": {}, "step": 0, "log": [], "provenance": Payload(marker)}, path)


def test_run_with_a_payload_checkpoint_runs_nothing(store, tmp_path, capsys):
    marker, model = tmp_path / "payload_ran", tmp_path / "model.pt"
    _payload_checkpoint(model, marker)
    rc, err = cli_exit(["run", "--store", str(store), *MCC, "--checkpoint", str(model), "--out", str(tmp_path / "r"),
                    "--quiet"], capsys)
    assert rc == 2 and len(err) == 1, err
    assert err[0].startswith(f"dwbench: error: {model}: ") and "(first disallowed type: io.open)" in err[0], err
    assert not marker.exists() and not (tmp_path / "r").exists()


def test_resume_from_a_payload_checkpoint_runs_nothing(store, tmp_path, capsys):
    marker, out = tmp_path / "payload_ran", tmp_path / "model"
    out.mkdir()
    _payload_checkpoint(out / "checkpoint.pt", marker)
    rc, err = cli_exit(["train", "--store", str(store), *TRAIN, "--out", str(out)], capsys)
    assert rc == 2 and len(err) == 1, err
    assert "checkpoint.pt: " in err[0] and "first disallowed type: io.open" in err[0], err
    assert not marker.exists() and not (out / "model.pt").exists()


def test_own_checkpoints_load_weights_only_and_resume(store, tmp_path, capsys):
    out = tmp_path / "model"
    rc, err = cli_exit(["train", "--store", str(store), *TRAIN, "--out", str(out)], capsys)
    assert rc == 0, err
    for name in ("model.pt", "checkpoint.pt"):
        blob = torch.load(out / name, map_location="cpu", weights_only=True)  # the default safe globals only
        assert blob["method"] == "interp-mcc" and blob["state_dict"]
    rc, err = cli_exit(["run", "--store", str(store), *MCC, "--checkpoint", str(out / "model.pt"),
                    "--out", str(tmp_path / "r"), "--quiet"], capsys)
    assert rc == 0, err


def test_checkpoints_are_saved_as_plain_data(tmp_path):
    from dwbench.train import _atomic_save, _plain, load_data

    weird = {"n": np.int64(3), "x": np.float32(0.5), "a": np.arange(3), "p": tmp_path, "t": (1, np.bool_(True))}
    plain = _plain(weird)
    assert plain == {"n": 3, "x": 0.5, "a": [0, 1, 2], "p": str(tmp_path), "t": (1, True)}
    assert type(plain["n"]) is int and type(plain["t"][1]) is bool
    _atomic_save({"config": weird, "w": torch.ones(2)}, tmp_path / "c.pt")
    torch.load(tmp_path / "c.pt", weights_only=True)
    assert not list(tmp_path.glob("*.tmp"))
    with pytest.raises(TypeError, match="cannot hold"):
        _plain({"f": object()})
    # a checkpoint written before checkpoints were reduced to plain data may hold numpy numbers and arrays
    torch.save({"log": [{"val": np.float64(1.5)}], "arr": np.zeros((2, 2), np.float32)}, tmp_path / "old.pt")
    old = load_data(tmp_path / "old.pt")
    assert old["log"][0]["val"] == 1.5 and old["arr"].shape == (2, 2)


def test_annotation_pickle_with_a_payload_is_refused(tmp_path):
    from dwbench.data.converters.common import load_pickle

    marker, pkl = tmp_path / "payload_ran", tmp_path / "h36m_validation.pkl"
    pickle.dump([{"subject": 9, "joints_3d": np.zeros((17, 3))}, Payload(marker)], open(pkl, "wb"))
    with pytest.raises(DwbenchError, match=r"refused.*first disallowed type: io\.open"):
        load_pickle(pkl)
    assert not marker.exists()


@pytest.mark.parametrize("protocol", range(pickle.HIGHEST_PROTOCOL + 1))
def test_annotation_pickles_of_numpy_and_containers_load(tmp_path, protocol):
    from dwbench.data.converters.common import load_pickle

    data = [{"image": "s_09_act_02", "joints_3d": np.arange(51.0).reshape(17, 3), "scale": np.float32(1.5),
             "views": {0, 1}, "box": (1, 2.5), "names": np.array(["a", "bc"]), "raw": b"\x00\xff",
             "rec": np.zeros(2, dtype=[("x", "f4"), ("y", "i2")])}]
    pkl = tmp_path / "labels.pkl"
    pickle.dump(data, open(pkl, "wb"), protocol=protocol)
    (back,) = load_pickle(pkl)
    np.testing.assert_array_equal(back["joints_3d"], data[0]["joints_3d"])
    assert back["scale"] == 1.5 and back["views"] == {0, 1} and back["box"] == (1, 2.5)
    assert back["raw"] == b"\x00\xff" and back["rec"].dtype == data[0]["rec"].dtype
    assert list(back["names"]) == ["a", "bc"]
