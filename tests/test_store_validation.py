"""Values read from a store are checked where they enter: a damaged or hand-edited store gives one
clear line naming the file, the sequence and the field, never a traceback or a silent NaN result."""

from __future__ import annotations

import shutil

import h5py
import numpy as np
import pytest

from dwbench.data.prepare import prepare_sample
from dwbench.data.store import open_store
from dwbench.errors import DwbenchError
from dwbench.runner import run


@pytest.fixture(scope="module")
def good(tmp_path_factory):
    return prepare_sample(tmp_path_factory.mktemp("good") / "s.h5", sources=["gt"], max_frames=16, quiet=True)


def _seq(f):
    return f["sequences/S9"][sorted(f["sequences/S9"])[0]]


def _nan_gt(f):
    g = _seq(f)
    d = g["gt3d"][()]
    d[3, 2, 1] = np.nan
    g["gt3d"][...] = d


def _inf_kp(f):
    d = _seq(f)["sources/gt/keypoints"]
    a = d[()]
    a[0, 1, 0, 0] = np.inf
    d[...] = a


def _nan_conf(f):
    d = _seq(f)["sources/gt/confidence"]
    a = d[()]
    a[1, 0, 4] = np.nan
    d[...] = a


def _negative_conf(f):
    d = _seq(f)["sources/gt/confidence"]
    a = d[()]
    a[1, 0, 4] = -0.5
    d[...] = a


def _string_kp(f):
    g = _seq(f)["sources/gt"]
    shape = g["keypoints"].shape
    del g["keypoints"]
    g.create_dataset("keypoints", data=np.full(shape, b"x", dtype="S1"))


def _subject_as_dataset(f):
    del f["sequences/S1"]
    f["sequences"].create_dataset("S1", data=np.zeros(3))


def _zero_frames(f):
    _seq(f).attrs["n_frames"] = 0


CASES = {
    "nan-gt3d": (_nan_gt, "gt3d has NaN or inf values (1; first at index [3, 2, 1]"),
    "inf-keypoints": (_inf_kp, "sources/gt/keypoints has NaN or inf values"),
    "nan-confidence": (_nan_conf, "sources/gt/confidence has NaN or inf values"),
    "negative-confidence": (_negative_conf, "confidence has below 0.0 values"),
    "string-keypoints": (_string_kp, "keypoints must be numeric"),
    "subject-dataset": (_subject_as_dataset, "sequences/S1 must be a group of sequences"),
    "zero-frames": (_zero_frames, "attribute 'n_frames' must be >= 1, got 0"),
    "root-99": (lambda f: f.attrs.__setitem__("root_joint", 99), "attribute 'root_joint' must be in [0, 17), got 99"),
    "version-1.5": (lambda f: f.attrs.__setitem__("schema_version", 1.5),
                    "attribute 'schema_version' must be a whole number, got 1.5"),
    "version-array": (lambda f: f.attrs.__setitem__("schema_version", np.array([1, 1])),
                      "attribute 'schema_version' must be a whole number"),
    "fps-text": (lambda f: f.attrs.__setitem__("fps", "fast"), "attribute 'fps' must be a positive frame rate"),
    "names-not-list": (lambda f: f.attrs.__setitem__("joint_names", '{"a": 1}'),
                       "attribute 'joint_names' must be a JSON list of str"),
    "parent-out-of-range": (lambda f: f.attrs.__setitem__("joint_parents", "[-1" + ", 40" * 16 + "]"),
                            "do not describe a skeleton"),
}


@pytest.mark.parametrize("case", sorted(CASES))
def test_damaged_store_is_refused_naming_the_field(good, tmp_path, case):
    damage, says = CASES[case]
    bad = tmp_path / "bad.h5"
    shutil.copy(good, bad)
    with h5py.File(bad, "r+") as f:
        damage(f)
    with pytest.raises(DwbenchError) as e:  # at open, or when the method reads the field
        run(bad, "triangulate", input="sparse", out=tmp_path / "r")
    msg = str(e.value)
    assert says in msg and str(bad) in msg and "\n" not in msg, msg
    assert not (tmp_path / "r").exists()


def test_good_store_still_opens(good):
    with open_store(good) as s:
        seq = s.sequence(s.sequence_names()[0])
        kp, conf = seq.keypoints("gt")
        assert np.isfinite(seq.gt3d).all() and conf.min() >= 0.0
