"""Fuzzing the parsers of every input format and the schedule parameters: a result or a DwbenchError, never
another exception (hypothesis, bounded example counts so the file stays fast)."""

from __future__ import annotations

import io
import pickle
from pathlib import Path

import numpy as np
import pytest
import yaml
from hypothesis import HealthCheck, given, settings
from hypothesis import strategies as st
from hypothesis.extra import numpy as hnp

from dwbench.data.converters.calibration import read_calibration
from dwbench.data.converters.common import load_npz, load_pickle
from dwbench.data.converters.expmap import read_expmap
from dwbench.data.converters.h36m_toolbox import load_camera_data, load_toolbox
from dwbench.data.converters.mmpose import load_mmpose_h36m
from dwbench.data.converters.mpi_inf_3dhp import load_train_sequence
from dwbench.data.converters.videopose3d import load_videopose3d
from dwbench.data.motion import load_motion
from dwbench.data.store import open_store
from dwbench.errors import DwbenchError
from dwbench.schedule import make_schedule

# derandomize: the same examples every run (no flaky CI), database=None: nothing written into the tree.
FUZZ = settings(max_examples=40, deadline=None, derandomize=True, database=None,
                suppress_health_check=[HealthCheck.function_scoped_fixture, HealthCheck.too_slow])


def outcome(fn, *args, **kwargs):
    """Call ``fn``: returning or raising DwbenchError are the two allowed outcomes."""
    try:
        fn(*args, **kwargs)
    except DwbenchError as e:
        assert str(e).strip() and "\n" not in str(e).strip(), repr(str(e))


def _write(folder: Path, name: str, data: bytes) -> Path:
    p = folder / name
    p.write_bytes(data)
    return p


# -- structured garbage ----------------------------------------------------------------------------------------

arrays = hnp.arrays(dtype=st.sampled_from([np.float32, np.float64, np.int16, np.int64, np.bool_]),
                    shape=hnp.array_shapes(min_dims=0, max_dims=4, max_side=5),
                    elements=None)
keys = st.sampled_from(["positions_3d", "positions_2d", "metadata", "imgname", "S", "part", "center", "scale",
                        "walking_1/rel", "walking_1/root", "annot2", "annot3", "x"])
python_values = st.recursive(
    st.none() | st.booleans() | st.integers(-10**6, 10**6) | st.floats(allow_nan=True) | st.text(max_size=8)
    | arrays,
    lambda inner: st.lists(inner, max_size=4) | st.dictionaries(st.text(max_size=6) | st.integers(0, 20), inner,
                                                                max_size=4)
    | st.tuples(inner, inner),
    max_leaves=12)


def _npz_bytes(content: dict) -> bytes:
    buf = io.BytesIO()
    np.savez(buf, **content)
    return buf.getvalue()


@pytest.fixture
def folder(tmp_path):
    return tmp_path


# -- npz: VideoPose3D, mmpose, motion -----------------------------------------------------------------------

@FUZZ
@given(data=st.binary(max_size=400) | st.dictionaries(keys, arrays, min_size=1, max_size=3).map(_npz_bytes))
def test_npz_parsers(folder, data):
    p = _write(folder, "data_3d_h36m.npz", data)
    outcome(load_npz, p)
    outcome(load_videopose3d, p)
    (folder / "motion").mkdir(exist_ok=True)
    outcome(load_motion, _write(folder / "motion", "S9.npz", data))


@FUZZ
@given(value=python_values)
def test_videopose3d_object_npz(folder, value):
    """A pickled object where VideoPose3D keeps its dict of subjects and actions."""
    buf = io.BytesIO()
    np.savez(buf, positions_3d=np.array(value, dtype=object) if not isinstance(value, np.ndarray) else value)
    p = _write(folder, "data_3d_h36m.npz", buf.getvalue())
    outcome(load_videopose3d, p)


@FUZZ
@given(npz=st.binary(max_size=200) | st.dictionaries(keys, arrays, min_size=1, max_size=3).map(_npz_bytes),
       cams=python_values)
def test_mmpose(folder, npz, cams):
    p = _write(folder, "h36m_test.npz", npz)
    c = _write(folder, "cameras.pkl", pickle.dumps(cams))
    outcome(load_mmpose_h36m, p, c)


# -- pickles: H36M-Toolbox -----------------------------------------------------------------------------------

@FUZZ
@given(value=python_values)
def test_toolbox_pickles(folder, value):
    p = _write(folder, "h36m_validation.pkl", pickle.dumps(value))
    outcome(load_pickle, p)
    outcome(load_toolbox, p)
    outcome(load_camera_data, p)


@FUZZ
@given(data=st.binary(max_size=300))
def test_pickle_bytes(folder, data):
    # Bytes without the GLOBAL/STACK_GLOBAL/INST/OBJ/REDUCE/BUILD/NEWOBJ opcodes: junk that cannot name and call
    # arbitrary code (unpickling untrusted data can; the releases are trusted files).
    data = bytes(b for b in data if b not in b"ci\x93obR\x81\x92")
    p = _write(folder, "h36m_train.pkl", data)
    outcome(load_pickle, p)
    outcome(load_toolbox, p)


# -- MATLAB and camera.calibration: MPI-INF-3DHP ---------------------------------------------------------------

def _mat_bytes(content: dict) -> bytes:
    import scipy.io

    buf = io.BytesIO()
    scipy.io.savemat(buf, content)
    return buf.getvalue()


CAL_HEADER = "Skeletool Camera Calibration File V1.0\n"
cal_lines = st.lists(st.tuples(st.sampled_from(["name", "sensor", "size", "animated", "intrinsic", "extrinsic",
                                                "radial", "other"]),
                               st.lists(st.floats(allow_nan=True, allow_infinity=True, width=32) | st.integers(-3, 3),
                                        max_size=17)),
                     max_size=8).map(lambda rows: CAL_HEADER + "".join(
                         f"{k} {' '.join(map(str, v))}\n" for k, v in rows))


@FUZZ
@given(cal=cal_lines | st.binary(max_size=200).map(lambda b: b.decode("latin1")),
       mat=st.binary(max_size=300) | st.dictionaries(st.sampled_from(["annot2", "annot3", "frames"]),
                                                      hnp.arrays(np.float64, hnp.array_shapes(max_dims=2, max_side=6)),
                                                      max_size=3).map(_mat_bytes))
def test_3dhp_parsers(folder, cal, mat):
    seq = folder / "S1" / "Seq1"
    seq.mkdir(parents=True, exist_ok=True)
    (seq / "camera.calibration").write_text(cal, encoding="latin1")
    outcome(read_calibration, seq / "camera.calibration")
    _write(seq, "annot.mat", mat)
    outcome(load_train_sequence, seq, views=(0,))


# -- text: exp-map files, YAML configurations -------------------------------------------------------------

@FUZZ
@given(text=st.lists(st.lists(st.floats(allow_nan=True) | st.integers(), max_size=100).map(
    lambda r: ",".join(map(str, r))), max_size=4).map("\n".join) | st.binary(max_size=200).map(
    lambda b: b.decode("latin1")))
def test_expmap_text(folder, text):
    p = folder / "walking_1.txt"
    p.write_text(text, encoding="latin1")
    outcome(read_expmap, p)


@FUZZ
@given(doc=st.binary(max_size=200) | st.recursive(
    st.none() | st.booleans() | st.integers() | st.floats() | st.text(max_size=8),
    lambda inner: st.lists(inner, max_size=3) | st.dictionaries(st.sampled_from(
        ["grid", "stores", "train", "methods", "interval", "x"]), inner, max_size=3), max_leaves=8).map(
    lambda v: yaml.safe_dump(v).encode()))
def test_sweep_config(folder, doc):
    sweep = pytest.importorskip("dwbench.sweep")
    p = _write(folder, "sweep.yaml", doc)
    try:
        config = sweep.load_config(p)
    except DwbenchError:
        return
    outcome(sweep.expand_grid, config["grid"])


# -- HDF5 stores ------------------------------------------------------------------------------------------------

@pytest.fixture(scope="module")
def store_bytes(tmp_path_factory):
    from dwbench.data.prepare import prepare_sample

    p = prepare_sample(tmp_path_factory.mktemp("fz") / "s.h5", heatmaps="none", max_frames=8, quiet=True)
    return Path(p).read_bytes()


@settings(max_examples=30, deadline=None, derandomize=True, database=None,
          suppress_health_check=[HealthCheck.function_scoped_fixture])
@given(cut=st.floats(0, 1), flips=st.lists(st.tuples(st.floats(0, 1), st.integers(0, 255)), max_size=8))
def test_damaged_store(folder, store_bytes, cut, flips):
    """A store cut short or with bytes overwritten: open_store and reading every sequence."""
    data = bytearray(store_bytes[: max(1, int(len(store_bytes) * cut))] if cut < 1 else store_bytes)
    for where, value in flips:
        data[int(where * (len(data) - 1))] = value
    p = _write(folder, "s.h5", bytes(data))

    def read_all():
        with open_store(p) as s:
            for name in s.sequence_names():
                seq = s.sequence(name)
                seq.gt3d, seq.cameras, seq.keypoints("gt")
    outcome(read_all)


# -- schedules -----------------------------------------------------------------------------------------------------

@settings(max_examples=150, deadline=None, derandomize=True, database=None)
@given(kind=st.sampled_from(["full", "interleaved", "nonuniform", "sync", "other"]),
       n_frames=st.integers(-2, 200), n_views=st.integers(-1, 6), interval=st.integers(-2, 30),
       window=st.none() | st.integers(-1, 12), seed=st.integers(-5, 2**40),
       fps=st.floats(allow_nan=True, allow_infinity=True), jitter_ms=st.floats(allow_nan=True, allow_infinity=True),
       drop=st.floats(allow_nan=True, allow_infinity=True), output=st.sampled_from(["capture", "every-frame", "x"]),
       t0=st.integers(-3, 50))
def test_schedule_parameters(kind, n_frames, n_views, interval, window, seed, fps, jitter_ms, drop, output, t0):
    try:
        s = make_schedule(kind, n_frames, n_views, interval=interval, window=window, seed=seed, fps=fps,
                          jitter_ms=jitter_ms, drop=drop, output=output, t0=t0)
    except DwbenchError as e:
        assert "\n" not in str(e)
        return
    # a schedule that was built is a valid one
    caps = s.captures
    assert np.all(np.diff(caps["time_ms"]) >= 0)
    assert np.all((caps["frame"] >= 0) & (caps["frame"] < n_frames))
    assert np.all((caps["view"] >= 0) & (caps["view"] < n_views))
    assert np.all(np.isfinite(caps["time_ms"]))
    out = s.output_frames
    assert len(out) >= 1 and np.all(np.diff(out) > 0) and out.min() >= 0 and out.max() < n_frames
