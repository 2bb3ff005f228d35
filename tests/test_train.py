"""The one training loop: determinism, resume after a crash or SIGKILL, refusal of foreign checkpoints."""

from __future__ import annotations

import json
import os
import signal
import subprocess
import sys
import textwrap
import time

import numpy as np
import pytest
import torch

from dwbench.errors import DwbenchError
from dwbench.train import TrainConfig, load_model_file, lr_at, train


class ToyTask:
    """Noisy linear regression with a BatchNorm and dropout, so RNG and buffers matter."""

    method = "toy"
    devices = ("cpu",)

    def __init__(self, crash_at=None, width=4):
        self.crash_at, self.width, self.calls = crash_at, width, 0
        rng = np.random.default_rng(0)
        self.x = rng.normal(size=(64, 3)).astype(np.float32)
        self.y = (self.x @ np.array([1.0, -2.0, 0.5], dtype=np.float32))[:, None]

    def config(self):
        return {"width": self.width, "interval": 1}

    def build_model(self):
        return torch.nn.Sequential(torch.nn.Linear(3, self.width), torch.nn.BatchNorm1d(self.width),
                                   torch.nn.Dropout(0.1), torch.nn.Linear(self.width, 1))

    def n_items(self):
        return len(self.x)

    def batch(self, idx):
        return torch.from_numpy(self.x[idx]), torch.from_numpy(self.y[idx])

    def loss(self, model, batch):
        self.calls += 1
        if self.crash_at is not None and self.calls == self.crash_at:
            raise RuntimeError("simulated crash")
        x, y = batch
        return torch.nn.functional.mse_loss(model(x), y)

    def validate(self, model):
        x, y = self.batch(np.arange(len(self.x)))
        return {"val_mse": float(torch.nn.functional.mse_loss(model(x), y))}


CFG = TrainConfig(epochs=3, batch_size=8, lr=1e-2, lr_milestones=[2], lr_gamma=0.5, checkpoint_every=5, seed=3)


def _weights(rec):
    return {k: v.clone() for k, v in rec["state_dict"].items()}


def test_same_seed_same_weights(tmp_path):
    a = _weights(train(ToyTask(), tmp_path / "a", CFG, quiet=True))
    b = _weights(train(ToyTask(), tmp_path / "b", CFG, quiet=True))
    for k in a:
        assert torch.equal(a[k], b[k]), k
    c = _weights(train(ToyTask(), tmp_path / "c", TrainConfig(**{**CFG.to_dict(), "seed": 4}), quiet=True))
    assert any(not torch.equal(a[k], c[k]) for k in a if a[k].is_floating_point())


def test_resume_after_crash_gives_same_weights(tmp_path):
    ref = _weights(train(ToyTask(), tmp_path / "ref", CFG, quiet=True))
    with pytest.raises(RuntimeError):
        train(ToyTask(crash_at=13), tmp_path / "run", CFG, quiet=True)
    assert (tmp_path / "run" / "checkpoint.pt").exists() and not (tmp_path / "run" / "model.pt").exists()
    rec = train(ToyTask(), tmp_path / "run", CFG, quiet=True)
    for k in ref:
        assert torch.equal(ref[k], rec["state_dict"][k]), k
    assert [r["step"] for r in rec["log"]] == list(range(1, 25))


def test_checkpoint_for_other_architecture_is_refused(tmp_path):
    with pytest.raises(RuntimeError):
        train(ToyTask(crash_at=7), tmp_path / "run", CFG, quiet=True)
    with pytest.raises(DwbenchError, match="width"):
        train(ToyTask(width=8), tmp_path / "run", CFG, quiet=True)
    train(ToyTask(), tmp_path / "done", CFG, quiet=True)
    with pytest.raises(DwbenchError, match="method"):
        load_model_file(tmp_path / "done" / "model.pt", "densewarper")
    (tmp_path / "junk.pt").write_bytes(b"not a checkpoint")
    with pytest.raises(DwbenchError):
        load_model_file(tmp_path / "junk.pt", "toy")


def test_lr_schedule_counts_repeated_milestones():
    cfg = TrainConfig(lr=1e-4, lr_milestones=[10, 10], lr_gamma=0.2)  # the official code's [10, 10]
    assert lr_at(cfg, 9) == pytest.approx(1e-4)
    assert lr_at(cfg, 10) == pytest.approx(4e-6)


SCRIPT = textwrap.dedent("""
    import sys, time
    sys.path.insert(0, {tests!r})
    from test_train import ToyTask, CFG
    from dwbench.train import train, TrainConfig
    class Slow(ToyTask):
        def loss(self, model, batch):
            time.sleep({sleep})
            return super().loss(model, batch)
    train(Slow(), sys.argv[1], CFG, quiet=True)
""")


def test_sigkill_then_resume(tmp_path):
    script = tmp_path / "job.py"
    script.write_text(SCRIPT.format(tests=os.path.dirname(__file__), sleep=0.05))
    out = tmp_path / "run"
    proc = subprocess.Popen([sys.executable, str(script), str(out)])
    deadline = time.time() + 60
    while not (out / "checkpoint.pt").exists() and time.time() < deadline:
        time.sleep(0.05)
    time.sleep(0.1)
    proc.send_signal(signal.SIGKILL)
    proc.wait()
    assert not (out / "model.pt").exists()
    resumed = train(ToyTask(), out, CFG, quiet=True)
    ref = train(ToyTask(), tmp_path / "ref", CFG, quiet=True)
    for k in ref["state_dict"]:
        assert torch.equal(ref["state_dict"][k], resumed["state_dict"][k]), k


def test_val_every_logs_the_curve_from_step_zero_and_resumes_to_the_same_log(tmp_path):
    cfg = TrainConfig(**{**CFG.to_dict(), "val_every": 5})
    ref = train(ToyTask(), tmp_path / "ref", cfg, quiet=True)
    val_steps = [r["step"] for r in ref["log"] if "val_mse" in r]
    # before the first step, every 5 steps, and at each epoch end (8 steps per epoch)
    assert val_steps == [0, 5, 8, 10, 15, 16, 20, 24]
    start, end = ref["log"][0]["val_mse"], ref["log"][-1]["val_mse"]
    assert end < start  # the toy regression learns: the curve is not flat by construction
    timing = [json.loads(line) for line in (tmp_path / "ref" / "train_timing.jsonl").read_text().splitlines()]
    assert [t["step"] for t in timing] == val_steps
    assert all(b["elapsed_s"] >= a["elapsed_s"] for a, b in zip(timing, timing[1:]))
    with pytest.raises(RuntimeError):
        train(ToyTask(crash_at=12), tmp_path / "run", cfg, quiet=True)
    again = train(ToyTask(), tmp_path / "run", cfg, quiet=True)
    assert again["log"] == ref["log"]
    assert (tmp_path / "run" / "train_log.jsonl").read_text() == (tmp_path / "ref" / "train_log.jsonl").read_text()


class SignalInValidation(ToyTask):
    """Sends itself SIGTERM in its ``at``-th validation, which would then take a minute."""

    def __init__(self, at):
        super().__init__()
        self.at, self.n = at, 0

    def validate(self, model):
        self.n += 1
        if self.n == self.at:
            os.kill(os.getpid(), signal.SIGTERM)
            time.sleep(60)  # the signal's handler raises here
        return super().validate(model)


def test_a_signal_stops_a_validation_at_once_and_the_resume_redoes_it(tmp_path):
    cfg = TrainConfig(**{**CFG.to_dict(), "val_every": 5})
    ref = train(ToyTask(), tmp_path / "ref", cfg, quiet=True)
    t = time.time()
    with pytest.raises(DwbenchError, match="interrupted at step 8/24.*resume"):
        train(SignalInValidation(at=3), tmp_path / "run", cfg, quiet=True)   # validations at steps 0, 5, 8, ...
    assert time.time() - t < 30
    ck = torch.load(tmp_path / "run" / "checkpoint.pt", map_location="cpu", weights_only=True)
    assert ck["step"] == 8 and ck["validation_due"] and "val_mse" not in ck["log"][-1]
    again = train(ToyTask(), tmp_path / "run", cfg, quiet=True)
    assert again["log"] == ref["log"]
    assert (tmp_path / "run" / "train_log.jsonl").read_text() == (tmp_path / "ref" / "train_log.jsonl").read_text()
    steps = [[json.loads(line)["step"] for line in (tmp_path / d / "train_timing.jsonl").read_text().splitlines()]
             for d in ("run", "ref")]
    assert steps[0] == steps[1]                                  # one timing row per validation, none lost
    for k in ref["state_dict"]:
        assert torch.equal(ref["state_dict"][k], again["state_dict"][k]), k
    # the validation before the first step: nothing to keep, a rerun starts over
    with pytest.raises(DwbenchError, match="before the first step"):
        train(SignalInValidation(at=1), tmp_path / "first", cfg, quiet=True)
    assert not (tmp_path / "first" / "checkpoint.pt").exists()
    assert train(ToyTask(), tmp_path / "first", cfg, quiet=True)["log"] == ref["log"]


def test_resume_with_other_options_names_them_and_a_larger_budget_extends(tmp_path):
    """Issue 14: a changed option is named; a finished training given more steps runs on from its final state,
    to the same weights as one uninterrupted run of the larger budget, and records the extension."""
    import torch

    from dwbench.errors import DwbenchError
    from dwbench.train import TrainConfig, train

    a, b = tmp_path / "a", tmp_path / "b"
    train(ToyTask(), a, TrainConfig(epochs=3, batch_size=4, max_steps=5, seed=1), quiet=True)
    with pytest.raises(DwbenchError, match=r"lr: checkpoint 0\.001, now 0\.01"):
        train(ToyTask(), a, TrainConfig(epochs=3, batch_size=4, max_steps=5, seed=1, lr=1e-2), quiet=True)
    with pytest.raises(DwbenchError, match="extended, not shortened"):
        train(ToyTask(), a, TrainConfig(epochs=3, batch_size=4, max_steps=3, seed=1), quiet=True)
    longer = train(ToyTask(), a, TrainConfig(epochs=3, batch_size=4, max_steps=9, seed=1), quiet=True)
    once = train(ToyTask(), b, TrainConfig(epochs=3, batch_size=4, max_steps=9, seed=1), quiet=True)
    for k in once["state_dict"]:
        assert torch.equal(longer["state_dict"][k], once["state_dict"][k]), k
    assert longer["extended"] == [{"at_step": 5, "from": {"max_steps": 5}, "to": {"max_steps": 9}}]
    assert once["extended"] == []


def test_damaged_checkpoint_is_one_line(tmp_path):
    from dwbench.errors import DwbenchError
    from dwbench.train import CHECKPOINT, TrainConfig, train

    (tmp_path / CHECKPOINT).write_bytes(b"PK\x03\x04 truncated")
    with pytest.raises(DwbenchError, match="checkpoint is not readable"):
        train(ToyTask(), tmp_path, TrainConfig(epochs=1, batch_size=4), quiet=True)
    import torch

    torch.save({"method": "toy", "state_dict": {}}, tmp_path / CHECKPOINT)
    with pytest.raises(DwbenchError, match="has no 'config'"):
        train(ToyTask(), tmp_path, TrainConfig(epochs=1, batch_size=4), quiet=True)
