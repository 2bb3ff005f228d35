"""Faults of the machine in the commands that write the most: ``prepare motion`` (with worker processes),
``run``, a ``sweep`` cell and a training. Each runs in a child under a file-size limit (``RLIMIT_FSIZE``: writes
past it fail with EFBIG, as a full disk's fail with ENOSPC) or an address-space limit (``RLIMIT_AS``: allocations
fail), at points of its output measured on a clean run; each must end with exit status 3 and one line on stderr,
leave nothing partial at its final paths, and the same command without the limit must then give what a clean run
gives. Also: worker processes' errors reach the user once, sweep jobs outlive the thread that started them but not
their sweep, and ``dwbench bench`` from an installed package says to pass ``--benchmarks-dir``.

The data is a 40-frame motion folder cut from the embedded sample (two clips of S1, train, and of S9, test).
"""

from __future__ import annotations

import json
import os
import resource
import signal
import subprocess
import sys
import threading
import time
import warnings
from pathlib import Path

import h5py
import numpy as np
import pytest
import torch
import yaml

from dwbench.cli import main
from cli_helpers import TINY_MCC, cli_exit

FRAMES = 40
CLIPS = ("walking_1", "eating_1")
#: the headroom the store writer's free-space check asks for beyond a part's or the store's size
#: (``dwbench.data.store._check_free_space``): under it a write is refused before libhdf5 starts it
CHECK_MARGIN = 1 << 20
TRAIN = TINY_MCC + ["--max-steps", "2"]


def _limited(argv: list, max_bytes: int, cwd: Path) -> subprocess.CompletedProcess:
    """``dwbench ARGV`` in a child that may write files of at most ``max_bytes`` bytes."""
    def limit():
        signal.signal(signal.SIGXFSZ, signal.SIG_IGN)  # EFBIG instead of the signal, as Python itself does
        resource.setrlimit(resource.RLIMIT_FSIZE, (max_bytes, max_bytes))

    return subprocess.run([sys.executable, "-m", "dwbench.cli", *map(str, argv)], preexec_fn=limit,
                          capture_output=True, text=True, cwd=cwd, timeout=300)


def _one_line(r: subprocess.CompletedProcess, *expect: str, status: int = 3) -> str:
    lines = r.stderr.strip().splitlines()
    assert r.returncode == status, (r.returncode, r.stderr[-2000:])
    assert len(lines) == 1 and "Traceback" not in r.stderr, r.stderr[-2000:]
    assert lines[0].startswith("dwbench: error: "), lines
    for e in expect:
        assert e in lines[0], lines
    return lines[0]


def _h5_content(path: Path) -> dict:
    """Every dataset and attribute of an HDF5 output, dataset by dataset; of a ``provenance`` attribute (JSON),
    all but the command line."""
    out = {}

    def attrs(obj) -> dict:
        a = {k: str(v) for k, v in obj.attrs.items()}
        if "provenance" in a:
            prov = json.loads(a["provenance"])
            prov.pop("command")
            a["provenance"] = prov
        return a

    with h5py.File(path, "r") as f:
        out["/"] = attrs(f)

        def visit(name, obj):
            out[name] = (attrs(obj), (obj.dtype.str, obj.shape, obj[()].tobytes())
                         if isinstance(obj, h5py.Dataset) else None)

        f.visititems(visit)
    return out


def _metrics(path: Path) -> dict:
    """metrics.json without what differs between two runs of one command: its command line."""
    m = json.loads(path.read_text())
    m["provenance"].pop("command")
    return m


def _run_content(run: Path) -> tuple:
    return (sorted(p.name for p in run.iterdir()), _metrics(run / "metrics.json"),
            _h5_content(run / "predictions.h5"), (run / "schedule.json").read_text())


def _tensors(obj, prefix: str = "") -> dict:
    """Every tensor and array of a saved checkpoint (weights, optimiser state, RNG states), by its path in the
    nested dicts and lists, as numpy arrays."""
    if isinstance(obj, torch.Tensor):
        return {prefix: obj.numpy()}
    if isinstance(obj, np.ndarray):
        return {prefix: obj}
    if isinstance(obj, dict):
        items = obj.items()
    elif isinstance(obj, (list, tuple)):
        items = enumerate(obj)
    else:
        return {}
    out = {}
    for k, v in items:
        out.update(_tensors(v, f"{prefix}/{k}"))
    return out


def _leftovers(d: Path) -> list[str]:
    """Temporary files, partial stores and lock files anywhere under ``d``."""
    return sorted(str(p.relative_to(d)) for p in d.rglob("*")
                  if ".tmp" in p.name or p.name.endswith((".partial", ".lock")) and p.name != ".lock")


@pytest.fixture(scope="module")
def motion(tmp_path_factory) -> Path:
    """S1.npz and S9.npz with two 40-frame clips each, in the motion-file layout, from the embedded sample."""
    from dwbench.data.sample import sample_path

    d = tmp_path_factory.mktemp("motion")
    with np.load(sample_path()) as z:
        for subject in ("S1", "S9"):
            np.savez(d / f"{subject}.npz", **{f"{clip}/{part}": z[f"{subject}/{clip}/{part}"][:FRAMES]
                                              for clip in CLIPS for part in ("rel", "root")})
    return d


def _prepare(motion: Path, out: Path, *extra) -> list:
    return ["prepare", "motion", "--motion-dir", motion, "--quiet", *extra, "--out", out]


@pytest.fixture(scope="module")
def clean(motion, tmp_path_factory) -> Path:
    """The store, a run of it, a one-cell sweep of it and a 2-step training, all written without a fault."""
    d = tmp_path_factory.mktemp("clean")
    assert cli_exit(_prepare(motion, d / "s.h5", "--jobs", "1"))[0] == 0
    assert cli_exit(["run", "--store", d / "s.h5", "--method", "triangulate", "--out", d / "run", "--quiet"])[0] == 0
    return d


def test_prepare_motion_under_a_file_size_limit_then_rerun(motion, clean, tmp_path):
    size = (clean / "s.h5").stat().st_size
    want = _h5_content(clean / "s.h5")
    # before the first byte (the lock); mid-way: refused before any part is written (the check's headroom
    # exceeds this small store; in a worker process, and reaches the user once); at the last write, one byte
    # short of the store plus that headroom: every part fits, the assembled store does not (the rerun
    # assembles the parts kept)
    for limit in (0, size // 2, CHECK_MARGIN + size - 1):
        d = tmp_path / f"limit{limit}"
        d.mkdir()
        r = _limited(_prepare(motion, "s.h5", "--jobs", "2"), limit, d)
        _one_line(r, "s.h5: ", "file", "(writing the ")
        assert not (d / "s.h5").exists() and not _leftovers(d), _leftovers(d)
        assert bool(list(d.glob("s.h5.parts/*.h5"))) == (limit > CHECK_MARGIN), limit
        assert cli_exit(_prepare(motion, d / "s.h5", "--jobs", "1"))[0] == 0
        assert _h5_content(d / "s.h5") == want, limit
        assert not (d / "s.h5.parts").exists()


def test_run_under_a_file_size_limit_then_rerun(clean, tmp_path):
    want = _run_content(clean / "run")
    pred = (clean / "run" / "predictions.h5").stat().st_size
    argv = ["run", "--store", clean / "s.h5", "--method", "triangulate", "--out", tmp_path / "run", "--quiet"]
    # before the first byte (the output's lock), mid-way through the largest file and at its last byte
    for limit, says in ((0, "lock file"), (pred // 2, "predictions.h5"), (pred - 1, "predictions.h5")):
        r = _limited(argv, limit, tmp_path)
        _one_line(r, str(tmp_path / "run"), "file too large", says)
        assert not (tmp_path / "run").exists() and os.listdir(tmp_path) == [], os.listdir(tmp_path)
        assert cli_exit(argv)[0] == 0
        assert _run_content(tmp_path / "run") == want, limit
        for p in sorted((tmp_path / "run").iterdir()):
            p.unlink()
        (tmp_path / "run").rmdir()


def _sweep_metrics(out: Path) -> dict:
    return {p.parent.parent.name: _metrics(p) for p in out.glob("cells/*/run/metrics.json")}


def test_sweep_cell_under_a_file_size_limit_then_rerun(clean, tmp_path):
    from dwbench.sweep import run_sweep

    cfg = tmp_path / "sweep.yaml"
    cfg.write_text(yaml.safe_dump({"store": str(clean / "s.h5"),
                                   "grid": {"method": "triangulate", "input": "sparse", "interval": 2}}))
    ref = tmp_path / "ref"
    assert run_sweep(cfg, ref, progress=False, echo=lambda s: None)["counts"] == {"done": 1}
    want = _sweep_metrics(ref)
    (cell,) = (ref / "cells").iterdir()
    pred = (cell / "run" / "predictions.h5").stat().st_size
    out = tmp_path / "out"
    argv = ["sweep", cfg, "--out", out, "--quiet"]
    # before the first byte (the sweep's first job file), and mid-way through the cell's largest file (in the
    # job process: its exit status 3 becomes the sweep's, and the cell is not marked FAILED)
    for limit, says in ((0, "config.json"), (pred // 2, "predictions.h5")):
        for p in out.glob("cells/*/run"):  # the cell runs again: its run folder of the case before goes
            for f in p.iterdir():
                f.unlink()
            p.rmdir()
        r = _limited(argv, limit, tmp_path)
        _one_line(r, "file too large", says)
        assert not list(out.glob("cells/*/run")) and not list(out.glob("cells/*/FAILED")) and not _leftovers(out)
        assert all(p.stat().st_size > 0 for p in out.rglob("*.json")), "a partial file at a final path"
        if limit:
            assert "rerun the same command" in r.stderr
        else:
            assert not list(out.glob("cells/*/*.json")) and not (out / "sweep.json").exists()
        assert run_sweep(cfg, out, progress=False, echo=lambda s: None)["counts"] == {"done": 1}, limit
        assert _sweep_metrics(out) == want
    # at the sweep's last writes (its index and report, the cell being done): the old ones stay whole
    assert run_sweep(cfg, out, progress=False, echo=lambda s: None)["counts"] == {"cached": 1}
    files = {p: p.read_bytes() for p in [out / "sweep.json", *out.glob("report.*")]}
    r = _limited(argv, max(len(b) for b in files.values()) - 1, tmp_path)
    _one_line(r, "file too large", "(writing the sweep ")
    assert {p: p.read_bytes() for p in files} == files and not _leftovers(out)
    assert _sweep_metrics(out) == want


#: a 2-step training whose second step runs under an address-space limit at what the process holds then
_AS_LIMITED = """
import resource, sys
import dwbench.cli, dwbench.train
steps, step = [0], dwbench.train._Session.train_step
def limited_step(self):
    steps[0] += 1
    if steps[0] == 2:
        vm = next(int(ln.split()[1]) for ln in open("/proc/self/status") if ln.startswith("VmSize:")) * 1024
        resource.setrlimit(resource.RLIMIT_AS, (vm, resource.RLIM_INFINITY))
    return step(self)
dwbench.train._Session.train_step = limited_step
dwbench.cli.main(sys.argv[1:])
"""


def test_training_under_an_address_space_limit_then_rerun(clean, tmp_path):
    from dwbench.train import load_data

    ref, out = tmp_path / "ref", tmp_path / "model"
    assert cli_exit(["train", "--store", clean / "s.h5", *TRAIN, "--out", ref])[0] == 0
    argv = ["train", "--store", clean / "s.h5", *TRAIN, "--out", out]
    r = subprocess.run([sys.executable, "-c", _AS_LIMITED, *map(str, argv[:])], capture_output=True, text=True,
                       timeout=300)
    _one_line(r, "out of memory")
    assert not (out / "model.pt").exists() and not _leftovers(tmp_path)
    assert cli_exit(argv)[0] == 0  # resumes from the checkpoint of step 1
    for name in ("checkpoint.pt", "model.pt"):
        a, b = (_tensors(load_data(p / name)) for p in (ref, out))
        assert a.keys() == b.keys() and any("state_dict" in k for k in a), name
        assert name == "model.pt" or any(k.startswith("/optimizer/") for k in a), list(a)
        for k in a:
            assert a[k].dtype == b[k].dtype and np.array_equal(a[k], b[k]), (name, k)
    assert (out / "train_log.jsonl").read_text() == (ref / "train_log.jsonl").read_text()
    assert load_data(out / "checkpoint.pt")["step"] == load_data(ref / "checkpoint.pt")["step"] == 2


def test_a_bad_motion_file_is_one_line_naming_the_file_and_the_array(motion, tmp_path):
    bad = tmp_path / "motion"
    bad.mkdir()
    with np.load(motion / "S9.npz") as z:
        arrays = {k: z[k] for k in z.files}
    arrays["walking_1/root"] = arrays["walking_1/root"].copy()
    arrays["walking_1/root"][7, 1] = np.inf
    np.savez(bad / "S9.npz", **arrays)
    r = subprocess.run([sys.executable, "-m", "dwbench.cli", *map(str, _prepare(bad, tmp_path / "s.h5", "--jobs",
                                                                                  "2"))],
                       capture_output=True, text=True, timeout=300)
    line = _one_line(r, str(bad / "S9.npz"), "'walking_1/root'", "frame 7", status=2)
    assert "RuntimeWarning" not in line and sorted(os.listdir(tmp_path)) == ["motion"]


def test_an_error_in_a_worker_process_is_the_parents_one_line(motion, tmp_path, capfd):
    """A 2D source read in the worker processes (keypoints of the user's): its parse error, raised in a worker,
    is printed once, by the parent, naming the file and the array, exactly as with one job."""
    from dwbench.data.motion import motion_sequences
    from dwbench.data.prepare import gt_keypoints

    kps = tmp_path / "kps"
    for seq in motion_sequences(motion, max_frames=FRAMES):
        kp = gt_keypoints(seq).astype(np.float64)
        if seq.name == "S9/Walking_1":
            kp[1, 3, 2, 0] = np.inf
        (kps / seq.subject).mkdir(parents=True, exist_ok=True)
        np.savez(kps / seq.subject / f"{seq.name.split('/')[1]}.npz", keypoints=kp)
    lines = {}
    for jobs in ("2", "1"):
        out = tmp_path / f"jobs{jobs}.h5"
        rc, lines[jobs] = cli_exit(_prepare(motion, out, "--source", "gt", "--source", f"keypoints:{kps}",
                                        "--jobs", jobs), capfd)
        assert rc == 2 and len(lines[jobs]) == 1, lines[jobs]
        assert not out.exists() and not _leftovers(tmp_path)
    assert lines["2"] == lines["1"]
    assert str(kps / "S9" / "Walking_1.npz") in lines["2"][0] and "keypoints have inf values" in lines["2"][0]


def test_worker_warnings_are_shown_once_and_a_failed_part_prints_nothing_of_its_own(capfd):
    from dwbench.data.prepare import _Workers
    from dwbench.errors import DwbenchError, check

    capfd.readouterr()
    with warnings.catch_warnings(record=True) as shown:
        warnings.simplefilter("default")  # Python's default: each warning once per place
        with pytest.raises(DwbenchError, match="^k.npz: 'S9/walking_1/root' has inf values$"):
            with _Workers(2) as pool:
                for i in range(6):
                    pool.submit(warnings.warn, "a worker's warning", RuntimeWarning, key=i)
                pool.drain()
                for i in range(6, 10):
                    pool.submit(check, i != 8, "'S9/walking_1/root' has inf values", "k.npz", key=i)
                pool.drain()
    # shown here, once (a ResourceWarning of an earlier test's garbage may be recorded too)
    assert [str(w.message) for w in shown if w.category is RuntimeWarning] == ["a worker's warning"]
    assert capfd.readouterr().err == ""  # and nothing printed by the workers themselves


# -- sweep job processes: alive as long as their sweep, whichever thread started them --------------------------

_CHILD = ("from dwbench.sweep.jobs import watch_parent; watch_parent(); import os, time; "
          "print('ready', os.getpid(), flush=True); time.sleep(60)")


def _gone(pid: int) -> bool:
    try:
        return Path(f"/proc/{pid}/stat").read_text().split(")")[-1].split()[0] in ("Z", "X")
    except OSError:
        return True


@pytest.mark.skipif(not sys.platform.startswith("linux"), reason="reads /proc")
def test_a_job_survives_the_thread_that_started_it(tmp_path):
    from dwbench.sweep.jobs import start

    procs = []
    t = threading.Thread(target=lambda: procs.append(start([sys.executable, "-c", _CHILD], stdout=subprocess.PIPE,
                                                           text=True)))
    t.start()
    t.join()  # the thread that started the job is gone (PR_SET_PDEATHSIG would now signal the job)
    (p,) = procs
    try:
        assert p.stdout.readline().startswith("ready")
        time.sleep(0.5)
        assert p.poll() is None, p.returncode
    finally:
        p.kill()
        p.wait()
        p.stdout.close()


@pytest.mark.skipif(not sys.platform.startswith("linux"), reason="reads /proc")
def test_a_job_dies_when_the_process_that_started_it_dies():
    parent = ("import subprocess, sys, threading, time; from dwbench.sweep.jobs import start; "
              f"t = threading.Thread(target=lambda: start([sys.executable, '-c', {_CHILD!r}])); t.start(); t.join(); "
              "time.sleep(60)")
    p = subprocess.Popen([sys.executable, "-c", parent], stdout=subprocess.PIPE, text=True)
    try:
        line = p.stdout.readline()
        assert line.startswith("ready"), line
        child = int(line.split()[1])
        assert not _gone(child)
    finally:
        p.kill()  # SIGKILL: nothing of the parent runs, only its file descriptors close
        p.wait()
        p.stdout.close()
    deadline = time.monotonic() + 20
    while not _gone(child) and time.monotonic() < deadline:
        time.sleep(0.05)
    if not _gone(child):
        os.kill(child, signal.SIGKILL)
        pytest.fail("the job outlived the process that started it")


def test_bench_from_an_installed_package_names_benchmarks_dir(tmp_path, capsys, monkeypatch):
    import dwbench.bench as bench

    site = tmp_path / "site-packages" / "dwbench"
    site.mkdir(parents=True)
    monkeypatch.setattr(bench, "__file__", str(site / "bench.py"))  # as pip installs it: no benchmarks/ beside
    rc, err = cli_exit(["bench", "--quick", "--quiet"], capsys)
    assert rc == 2 and len(err) == 1 and "--benchmarks-dir" in err[0], err
    assert str(tmp_path / "site-packages" / "benchmarks") in err[0]  # where it looked
    scripts = tmp_path / "mine"  # and the folder it names is used
    scripts.mkdir()
    (scripts / "one.py").write_text("import json; print(json.dumps({'ratio': 1.5}))\n")
    with pytest.raises(SystemExit) as e:
        main(["bench", "--quiet", "--benchmarks-dir", str(scripts)])
    assert e.value.code == 0
    assert json.loads(capsys.readouterr().out)["benchmarks"]["one"]["result"] == {"ratio": 1.5}
