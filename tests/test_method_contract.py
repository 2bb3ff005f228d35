"""The method contract, checked over every registered method and every input it declares.

At inference a method receives :class:`dwbench.methods.observations.Observations`: what the cameras saw through
the run's one 2D source, with no 3D ground truth and no other source. For each method x input: the poses have
the declared shape, are finite, are the same on a second call, and (for methods that predict subsets) the poses
of a subset of frames are those of all frames at that subset.
"""

from __future__ import annotations

import numpy as np
import pytest

from dwbench.data.prepare import prepare_sample
from dwbench.data.store import open_store
from dwbench.errors import DwbenchError
from dwbench.methods import METHODS, available, get_method, train_method
from dwbench.methods.observations import ObservationError, Observations
from dwbench.run_spec import RunSpec

SB = "synthetic:sb-like"
#: options that run a learned method without a training (its untrained ablations)
UNTRAINED = {"densewarper": {"ablation": "fusion"}}


@pytest.fixture(scope="module")
def store(tmp_path_factory):
    return prepare_sample(tmp_path_factory.mktemp("contract") / "s.h5", sources=["gt", SB], max_frames=40,
                          quiet=True, jobs=1)


@pytest.fixture(scope="module")
def checkpoint(store, tmp_path_factory):
    """``checkpoint(method, input)``: a two-step training of a learned method that needs one, for that input
    (the contract, not the accuracy, is tested)."""
    root = tmp_path_factory.mktemp("ckpt")
    done: dict[tuple[str, str], str] = {}

    def get(method: str, input_: str) -> str:
        if (method, input_) not in done:
            out = root / f"{method}-{input_}"
            small = {"adafuse": {"val_frames": 16}, "interp-mcc": {"max_val_sequences": 1}}[method]
            train_method(method, store, out, quiet=True, options={"source": SB, "input": input_, **small},
                         max_steps=2)
            done[(method, input_)] = str(out)
        return done[(method, input_)]

    return get


TRAINED = ("interp-mcc", "adafuse")


def _cases():
    return [(m, i) for m in available() for i in METHODS[m].inputs]


def test_every_method_is_covered():
    learned = {m for m in available() if METHODS[m].learned}
    assert learned <= set(UNTRAINED) | set(TRAINED), "a new learned method needs a case here"


def test_observations_hold_no_ground_truth_and_one_source(store):
    with open_store(store) as s:
        seq = s.sequence(s.sequence_names(split="test")[0])
        obs = Observations(seq, SB)
        assert not hasattr(obs, "gt3d") and not hasattr(obs, "has_gt3d")
        assert obs.sources == [SB] and obs.n_joints == 17 and obs.n_frames == seq.n_frames
        np.testing.assert_array_equal(obs.keypoints(SB)[0], seq.keypoints(SB)[0])
        with pytest.raises(ObservationError, match="reads 'synthetic:sb-like' only"):
            obs.keypoints("gt")
        with pytest.raises(ObservationError):
            obs.heatmaps_at("gt", [0], [0])
        with pytest.raises(AttributeError):
            obs.gt3d = seq.gt3d          # no attribute can be added either (__slots__)


def test_the_runner_hands_methods_observations(store, tmp_path, monkeypatch):
    from dwbench.runner import run

    seen = []
    cls = METHODS["triangulate"]
    original = cls.predict

    def spy(self, seq, source, schedule, **kw):
        seen.append(type(seq))
        return original(self, seq, source, schedule, **kw)

    monkeypatch.setattr(cls, "predict", spy)
    run(store, "triangulate", input="full", source=SB, out=tmp_path / "r")
    assert seen and set(seen) == {Observations}


@pytest.mark.parametrize("method,input_", _cases())
def test_method_contract(store, checkpoint, method, input_):
    opts = dict(UNTRAINED.get(method, {}))
    if method in TRAINED:
        opts["checkpoint"] = checkpoint(method, input_)
    m = get_method(method, **opts)
    spec = RunSpec(input=input_, interval=1, source=SB)
    with open_store(store) as s:
        seq = s.sequence(s.sequence_names(split="test")[0])
        sched = spec.schedule(seq.n_frames, seq.n_views, seq.fps)
        obs = Observations(seq, SB)
        poses = np.asarray(m.predict(obs, SB, sched))
        assert poses.shape == (len(sched.output_frames), obs.n_joints, 3)
        assert np.isfinite(poses).all()
        np.testing.assert_array_equal(np.asarray(m.predict(obs, SB, sched)), poses)
        # every method takes a frame subset (declared on Method.predict); one that predicts subsets computes
        # only those, the others select them
        sub = np.arange(0, len(sched.output_frames), 3)
        part = np.asarray(m.predict(obs, SB, sched, frames=sched.output_frames[sub]))
        np.testing.assert_allclose(part, poses[sub], rtol=0, atol=1e-4 if m.predicts_subset else 0)


def test_a_frame_subset_must_be_output_frames():
    from dwbench.methods.base import Method
    from dwbench.schedule import make_schedule

    sched = make_schedule("interleaved", 24, 4, interval=1)
    poses = np.arange(len(sched.output_frames) * 3, dtype=np.float32).reshape(-1, 1, 3)
    keep = sched.output_frames[[1, 4]]
    np.testing.assert_array_equal(Method.at_frames(poses, sched, keep), poses[[1, 4]])
    assert Method.at_frames(poses, sched, None) is poses
    with pytest.raises(DwbenchError, match="subset of the schedule's output frames"):
        Method.at_frames(poses, sched, np.array([sched.output_frames[-1] + 1]))
