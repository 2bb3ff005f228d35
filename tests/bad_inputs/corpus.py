"""The bad-input corpus: each case writes its bad file(s) into a fresh folder and names the command to run.

A case is a function ``(tmp: Path, ctx: Context) -> Case`` registered with :func:`case`; ``ctx`` holds good
artefacts shared by every case (a small store, a run folder, a tiny trained model) so a case only breaks one
thing. Nothing binary is committed: every bad file is written here, from numpy/h5py/scipy/pickle.

Expected behaviour of every case (``tests/test_bad_inputs.py``): exit status 2, exactly one line on stderr that
names the file and the problem (``Case.expect``, case-insensitive), no traceback, nothing at ``Case.out``.
"""

from __future__ import annotations

import json
import os
import pickle
import shutil
import subprocess
from dataclasses import dataclass, field
from pathlib import Path
from typing import Callable

import h5py
import numpy as np

CASES: dict[str, Callable] = {}


@dataclass
class Context:
    """Good artefacts the cases start from (built once per test session).

    store: a small sample store (S1 train, S9 test, 4 views, 40 frames each, GT 2D, no heatmaps).
    run_dir: a `dwbench run` folder (triangulate, sparse, interval 2) on ``store``.
    model_dir: an interp-mcc model trained for 4 steps at interval 2 (sync input).
    """

    store: Path
    run_dir: Path
    model_dir: Path


@dataclass
class Case:
    """What to run and what must hold afterwards.

    argv: arguments of ``dwbench`` (``dwbench.cli.main(argv)``).
    expect: substrings that must all appear in the error line (case-insensitive): the file and the problem.
    out: the output path that must not exist afterwards (None: the command writes nothing).
    cleanup: called after the check (unmounts).
    status: the exit status: 2 for bad input, 3 where the machine is at fault (a full disk).
    """

    argv: list[str]
    expect: tuple[str, ...]
    out: Path | None = None
    cleanup: Callable[[], None] | None = None
    extra_absent: list[Path] = field(default_factory=list)
    status: int = 2


class Unavailable(Exception):
    """The sandbox cannot set up this case (e.g. no tmpfs mounts); the test skips with the reason."""


def case(fn: Callable) -> Callable:
    CASES[fn.__name__.removeprefix("case_")] = fn
    return fn


# -- helpers ------------------------------------------------------------------------------------------------

def _copy_store(ctx: Context, tmp: Path, name: str = "bad.h5") -> Path:
    p = tmp / name
    shutil.copyfile(ctx.store, p)
    return p


def _first_sequence(f: h5py.File) -> h5py.Group:
    subject = sorted(f["sequences"])[-1]  # S9: the test split `run` reads
    return f["sequences"][subject][sorted(f["sequences"][subject])[0]]


def _run(store: Path, out: Path, *extra: str) -> list[str]:
    return ["run", "--store", str(store), "--method", "triangulate", "--input", "sparse", "--interval", "2",
            "--out", str(out), *extra]


def _prepare_sample(out: Path, *extra: str, frames: int = 20) -> list[str]:
    return ["prepare", "sample", "--quiet", "--max-frames", str(frames), *extra, "--out", str(out)]


def _poses32(T: int = 20, scale: float = 1e-3, seed: int = 0) -> np.ndarray:
    """(T, 32, 3) poses in metres (VideoPose3D units) around a pelvis 0.9 m up."""
    rng = np.random.default_rng(seed)
    return ((rng.normal(size=(T, 32, 3)) * [150, 150, 300] + [0, 0, 900]) * scale).astype(np.float32)


def _vp3d(tmp: Path, positions) -> Path:
    p = tmp / "data_3d_h36m.npz"
    np.savez(p, positions_3d=np.array(positions, dtype=object) if not isinstance(positions, np.ndarray)
             else positions)
    return p


def _prepare_vp3d(p: Path, out: Path, *extra: str) -> list[str]:
    return ["prepare", "h36m", "--positions-3d", str(p), "--quiet", "--heatmaps", "none", "--out", str(out), *extra]


def _mount(target: Path, options: str) -> Callable[[], None]:
    """Mount a tmpfs at ``target`` (root only); raise :class:`Unavailable` where the sandbox refuses."""
    target.mkdir(parents=True, exist_ok=True)
    r = subprocess.run(["mount", "-t", "tmpfs", "-o", options, "tmpfs", str(target)], capture_output=True, text=True)
    if r.returncode != 0:
        raise Unavailable(f"cannot mount a tmpfs ({options}): {r.stderr.strip() or r.returncode}")
    return lambda: subprocess.run(["umount", "-l", str(target)], capture_output=True)


def _calibration(path: Path, R: np.ndarray, n: int = 14) -> None:
    """A Skeletool camera.calibration of ``n`` cameras, the first with rotation ``R`` (3, 3)."""
    lines = ["Skeletool Camera Calibration File V1.0"]
    for i in range(n):
        E = np.eye(4)
        E[:3, :3] = R if i == 0 else np.eye(3)
        E[:3, 3] = [0, 0, 4000]
        K = np.array([[1500, 0, 1024, 0], [0, 1500, 1024, 0], [0, 0, 1, 0], [0, 0, 0, 1]], float)
        lines += [f"name          {i}", "  sensor      10 10", "  size        2048 2048", "  animated    0",
                  "  intrinsic   " + " ".join(f"{v:g}" for v in K.ravel()),
                  "  extrinsic   " + " ".join(f"{v:g}" for v in E.ravel()), "  radial      0"]
    path.write_text("\n".join(lines) + "\n")


def _3dhp_root(tmp: Path, R: np.ndarray = np.eye(3), mat: dict | None = None) -> Path:
    import scipy.io

    seq = tmp / "mpi" / "S1" / "Seq1"
    seq.mkdir(parents=True)
    _calibration(seq / "camera.calibration", R)
    if mat is None:
        T = 5
        a3, a2 = np.empty((14, 1), object), np.empty((14, 1), object)
        for v in range(14):
            a3[v, 0] = np.tile([0.0, 0.0, 4000.0], (T, 28))
            a2[v, 0] = np.full((T, 56), 1024.0)
        mat = {"annot2": a2, "annot3": a3}
    scipy.io.savemat(seq / "annot.mat", mat)
    return tmp / "mpi"


def _motion_dir(tmp: Path, arrays: dict) -> Path:
    d = tmp / "motion"
    d.mkdir()
    np.savez(d / "S9.npz", **arrays)
    return d


def _prepare_motion(d: Path, out: Path) -> list[str]:
    return ["prepare", "motion", "--motion-dir", str(d), "--quiet", "--heatmaps", "none", "--max-frames", "20",
            "--out", str(out)]


# -- stores -------------------------------------------------------------------------------------------------

@case
def case_zero_byte_store(tmp, ctx):
    p = tmp / "empty.h5"
    p.write_bytes(b"")
    return Case(["inspect", str(p)], ("empty.h5",))


@case
def case_truncated_store_inspect(tmp, ctx):
    p = tmp / "cut.h5"
    p.write_bytes(ctx.store.read_bytes()[: ctx.store.stat().st_size // 2])
    return Case(["inspect", str(p)], ("cut.h5", "truncated"))


@case
def case_truncated_store_run(tmp, ctx):
    p = tmp / "cut.h5"
    p.write_bytes(ctx.store.read_bytes()[:4096])
    return Case(_run(p, tmp / "out"), ("cut.h5", "truncated"), out=tmp / "out")


@case
def case_other_schema_version(tmp, ctx):
    p = _copy_store(ctx, tmp)
    with h5py.File(p, "a") as f:
        f.attrs["schema_version"] = 2
    return Case(_run(p, tmp / "out"), ("bad.h5", "schema version"), out=tmp / "out")


@case
def case_hdf5_from_another_tool(tmp, ctx):
    p = tmp / "other.h5"
    with h5py.File(p, "w") as f:
        f["data"] = np.zeros((3, 4))
    return Case(["inspect", str(p)], ("other.h5", "not a dwbench store"))


@case
def case_text_file_as_store(tmp, ctx):
    p = tmp / "notes.h5"
    p.write_text("hello\n")
    return Case(["train", "--method", "interp-mcc", "--store", str(p), "--quiet", "--out", str(tmp / "out")],
                ("notes.h5",), out=tmp / "out")


@case
def case_store_is_a_folder(tmp, ctx):
    (tmp / "dir.h5").mkdir()
    return Case(_run(tmp / "dir.h5", tmp / "out"), ("dir.h5",), out=tmp / "out")


@case
def case_missing_store(tmp, ctx):
    return Case(_run(tmp / "missing.h5", tmp / "out"), ("missing.h5",), out=tmp / "out")


@case
def case_store_inf_keypoints(tmp, ctx):
    # (a NaN keypoint is a missed detection, read as confidence 0; an infinite one is damage)
    p = _copy_store(ctx, tmp)
    with h5py.File(p, "a") as f:
        for subject in f["sequences"]:
            for name in f["sequences"][subject]:
                ds = f["sequences"][subject][name]["sources/gt/keypoints"]
                kp = ds[()]
                kp[:] = np.inf
                ds[...] = kp
    return Case(_run(p, tmp / "out"), ("bad.h5", "keypoints has nan or inf values"), out=tmp / "out")


@case
def case_store_zero_fps(tmp, ctx):
    p = _copy_store(ctx, tmp)
    with h5py.File(p, "a") as f:
        f.attrs["fps"] = 0.0
    return Case(_run(p, tmp / "out"), ("bad.h5", "frame rate"), out=tmp / "out")


@case
def case_store_negative_fps(tmp, ctx):
    p = _copy_store(ctx, tmp)
    with h5py.File(p, "a") as f:
        f.attrs["fps"] = -50.0
    return Case(["inspect", str(p)], ("bad.h5", "frame rate"))


@case
def case_store_views_mismatch(tmp, ctx):
    """Cameras of 4 views but keypoints of 3."""
    p = _copy_store(ctx, tmp)
    with h5py.File(p, "a") as f:
        for subject in f["sequences"]:
            for name in f["sequences"][subject]:
                src = f["sequences"][subject][name]["sources/gt"]
                kp, conf = src["keypoints"][()], src["confidence"][()]
                del src["keypoints"], src["confidence"]
                src["keypoints"], src["confidence"] = kp[:3], conf[:3]
    return Case(_run(p, tmp / "out"), ("bad.h5", "keypoints must be (4,"), out=tmp / "out")


@case
def case_store_singular_camera(tmp, ctx):
    p = _copy_store(ctx, tmp)
    with h5py.File(p, "a") as f:
        cams = _first_sequence(f)["cameras"]
        R = cams["R"][()]
        R[0] = 0.0
        cams["R"][...] = R
    return Case(_run(p, tmp / "out"), ("bad.h5", "rotation"), out=tmp / "out")


@case
def case_store_unknown_joint_count(tmp, ctx):
    p = _copy_store(ctx, tmp)
    with h5py.File(p, "a") as f:
        f.attrs["joint_names"] = '["a", "b", "c"]'
        f.attrs["joint_parents"] = "[-1, 0, 1]"
    return Case(_run(p, tmp / "out"), ("bad.h5", "3 joints"), out=tmp / "out")


# -- schedules ----------------------------------------------------------------------------------------------

@case
def case_schedule_interval_zero(tmp, ctx):
    return Case(["schedule", "interleaved", "--interval", "0"], ("interval",))


@case
def case_schedule_interval_beyond_sequence(tmp, ctx):
    return Case(["schedule", "interleaved", "--interval", "20", "--frames", "48"], ("needs at least",))


@case
def case_schedule_window_below_views(tmp, ctx):
    return Case(["schedule", "nonuniform", "--window", "3", "--views", "4"], ("window",))


@case
def case_schedule_zero_fps(tmp, ctx):
    return Case(["schedule", "interleaved", "--fps", "0"], ("--fps", "range"))


@case
def case_schedule_negative_fps(tmp, ctx):
    return Case(["schedule", "sync", "--fps", "-25"], ("--fps", "range"))


@case
def case_schedule_drop_above_one(tmp, ctx):
    return Case(["schedule", "interleaved", "--drop", "1.5"], ("drop",))


@case
def case_schedule_negative_jitter(tmp, ctx):
    return Case(["schedule", "interleaved", "--jitter-ms", "-3"], ("jitter",))


@case
def case_schedule_plot_missing_folder(tmp, ctx):
    out = tmp / "nowhere" / "t.png"
    return Case(["schedule", "interleaved", "--plot", str(out)], ("nowhere",), out=out)


@case
def case_run_interval_zero(tmp, ctx):
    return Case(_run(ctx.store, tmp / "out")[:-4] + ["--interval", "0", "--out", str(tmp / "out")], ("interval",),
                out=tmp / "out")


@case
def case_run_interval_beyond_sequence(tmp, ctx):
    argv = _run(ctx.store, tmp / "out")
    argv[argv.index("--interval") + 1] = "1000"
    return Case(argv, ("needs at least",), out=tmp / "out")


@case
def case_run_window_below_views(tmp, ctx):
    return Case(_run(ctx.store, tmp / "out", "--window", "3"), ("window",), out=tmp / "out")


# -- converters: VideoPose3D, H36M-Toolbox, mmpose, exp-map, 3DHP, motion ---------------------------------

@case
def case_vp3d_without_positions_3d(tmp, ctx):
    p = tmp / "data_3d_h36m.npz"
    np.savez(p, something=np.zeros(3))
    return Case(_prepare_vp3d(p, tmp / "out.h5"), ("data_3d_h36m.npz", "positions_3d"), out=tmp / "out.h5")


@case
def case_vp3d_nan(tmp, ctx):
    X = _poses32()
    X[3, 5] = np.nan
    p = _vp3d(tmp, {"S9": {"Walking": X}})
    return Case(_prepare_vp3d(p, tmp / "out.h5"), ("data_3d_h36m.npz", "nan"), out=tmp / "out.h5")


@case
def case_vp3d_inf(tmp, ctx):
    X = _poses32()
    X[0, 0, 0] = np.inf
    p = _vp3d(tmp, {"S9": {"Walking": X}})
    return Case(_prepare_vp3d(p, tmp / "out.h5"), ("data_3d_h36m.npz", "inf"), out=tmp / "out.h5")


@case
def case_vp3d_huge(tmp, ctx):
    X = _poses32()
    X[:, :, 0] += 1e5  # 100 km
    p = _vp3d(tmp, {"S9": {"Walking": X}})
    return Case(_prepare_vp3d(p, tmp / "out.h5"), ("beyond 1 km",), out=tmp / "out.h5")


@case
def case_vp3d_unknown_joint_count(tmp, ctx):
    p = _vp3d(tmp, {"S9": {"Walking": np.zeros((5, 20, 3), np.float32)}})
    return Case(_prepare_vp3d(p, tmp / "out.h5"), ("data_3d_h36m.npz", "32"), out=tmp / "out.h5")


@case
def case_vp3d_unknown_action(tmp, ctx):
    p = _vp3d(tmp, {"S9": {"Juggling": _poses32()}})
    return Case(_prepare_vp3d(p, tmp / "out.h5"), ("data_3d_h36m.npz", "juggling"), out=tmp / "out.h5")


@case
def case_vp3d_2d_unknown_layout(tmp, ctx):
    p = _vp3d(tmp, {"S9": {"Walking": _poses32()}})
    p2 = tmp / "data_2d_h36m_cpn_ft_h36m_dbb.npz"
    np.savez(p2, positions_2d={"S9": {"Walking": [np.zeros((20, 13, 2))] * 4}}, metadata={"num_joints": 13})
    return Case(_prepare_vp3d(p, tmp / "out.h5", "--positions-2d", str(p2), "--source", "cpn"),
                ("cpn_ft_h36m_dbb.npz", "13 joints"), out=tmp / "out.h5")


@case
def case_vp3d_2d_view_count_mismatch(tmp, ctx):
    p = _vp3d(tmp, {"S9": {"Walking": _poses32()}})
    p2 = tmp / "data_2d_h36m_cpn_ft_h36m_dbb.npz"
    np.savez(p2, positions_2d={"S9": {"Walking": [np.zeros((20, 17, 2))] * 3}},
             metadata={"num_joints": 17, "layout_name": "h36m"})
    return Case(_prepare_vp3d(p, tmp / "out.h5", "--positions-2d", str(p2), "--source", "cpn"),
                ("cpn_ft_h36m_dbb.npz", "3 camera arrays"), out=tmp / "out.h5")


@case
def case_toolbox_pickle_of_ints(tmp, ctx):
    p = tmp / "h36m_validation.pkl"
    p.write_bytes(pickle.dumps([1, 2, 3]))
    return Case(["prepare", "h36m", "--toolbox-pkl", str(p), "--quiet", "--out", str(tmp / "out.h5")],
                ("h36m_validation.pkl", "list of dicts"), out=tmp / "out.h5")


@case
def case_toolbox_garbage_bytes(tmp, ctx):
    p = tmp / "h36m_train.pkl"
    p.write_bytes(b"\x80\x04\x95garbage")
    return Case(["prepare", "h36m", "--toolbox-pkl", str(p), "--quiet", "--out", str(tmp / "out.h5")],
                ("h36m_train.pkl", "pickle"), out=tmp / "out.h5")


@case
def case_mmpose_not_npz(tmp, ctx):
    p, c = tmp / "h36m_test.npz", tmp / "cameras.pkl"
    p.write_text("not a zip")
    c.write_bytes(pickle.dumps({}))
    return Case(["prepare", "h36m", "--mmpose-npz", str(p), "--mmpose-cameras", str(c), "--quiet", "--out",
                 str(tmp / "out.h5")], ("h36m_test.npz",), out=tmp / "out.h5")


@case
def case_expmap_garbage(tmp, ctx):
    d = tmp / "expmap" / "S9"
    d.mkdir(parents=True)
    (d / "walking_1.txt").write_text("1,2,three\n4,5\n")
    return Case(["prepare", "h36m", "--expmap-dir", str(tmp / "expmap"), "--quiet", "--out", str(tmp / "out.h5")],
                ("walking_1.txt",), out=tmp / "out.h5")


@case
def case_3dhp_mat_without_annot3(tmp, ctx):
    root = _3dhp_root(tmp, mat={"annot2": np.zeros((3, 3))})
    return Case(["prepare", "3dhp", "--root", str(root), "--quiet", "--out", str(tmp / "out.h5")],
                ("annot.mat", "annot3"), out=tmp / "out.h5")


@case
def case_3dhp_truncated_mat(tmp, ctx):
    root = _3dhp_root(tmp)
    mat = root / "S1" / "Seq1" / "annot.mat"
    mat.write_bytes(mat.read_bytes()[:100])
    return Case(["prepare", "3dhp", "--root", str(root), "--quiet", "--out", str(tmp / "out.h5")], ("annot.mat",),
                out=tmp / "out.h5")


@case
def case_3dhp_singular_calibration(tmp, ctx):
    root = _3dhp_root(tmp, R=np.zeros((3, 3)))
    return Case(["prepare", "3dhp", "--root", str(root), "--views", "0,1", "--quiet", "--out", str(tmp / "out.h5")],
                ("camera.calibration", "rotation"), out=tmp / "out.h5")


@case
def case_3dhp_non_rotation_calibration(tmp, ctx):
    root = _3dhp_root(tmp, R=np.diag([1.0, 1.0, -1.0]))  # a reflection: orthogonal, det -1
    return Case(["prepare", "3dhp", "--root", str(root), "--views", "0,1", "--quiet", "--out", str(tmp / "out.h5")],
                ("camera.calibration", "rotation"), out=tmp / "out.h5")


@case
def case_3dhp_calibration_garbage(tmp, ctx):
    root = _3dhp_root(tmp)
    (root / "S1" / "Seq1" / "camera.calibration").write_bytes(b"\xff\xfe\x00garbage\n")
    return Case(["prepare", "3dhp", "--root", str(root), "--quiet", "--out", str(tmp / "out.h5")],
                ("camera.calibration",), out=tmp / "out.h5")


@case
def case_motion_wrong_layout(tmp, ctx):
    d = _motion_dir(tmp, {"positions": np.zeros((5, 17, 3))})
    return Case(_prepare_motion(d, tmp / "out.h5"), ("S9.npz",), out=tmp / "out.h5")


@case
def case_motion_joint_count(tmp, ctx):
    d = _motion_dir(tmp, {"walking_1/rel": np.zeros((5, 25, 3), np.int16), "walking_1/root": np.zeros((5, 3))})
    return Case(_prepare_motion(d, tmp / "out.h5"), ("S9.npz", "(T, 17, 3)"), out=tmp / "out.h5")


@case
def case_motion_nan_root(tmp, ctx):
    root = np.zeros((30, 3))
    root[:, 2] = 900
    root[4, 0] = np.nan
    d = _motion_dir(tmp, {"walking_1/rel": np.zeros((30, 17, 3), np.int16), "walking_1/root": root})
    return Case(_prepare_motion(d, tmp / "out.h5"), ("walking", "nan"), out=tmp / "out.h5")


def _custom_inputs(tmp: Path) -> tuple[Path, Path]:
    """A one-camera OpenCV rig (cv2.FileStorage YAML) and a good COCO file of 3 frames for it."""
    import cv2

    fs = cv2.FileStorage(str(tmp / "rig.yaml"), cv2.FILE_STORAGE_WRITE)
    fs.startWriteStruct("cam0", cv2.FileNode_MAP)
    fs.write("K", np.array([[1000.0, 0, 500], [0, 1000, 500], [0, 0, 1]]))
    fs.write("dist", np.zeros((1, 5)))
    fs.write("rvec", np.zeros((3, 1)))
    fs.write("t", np.array([[0.0], [0.0], [4000.0]]))
    fs.write("image_size", np.array([[1000.0, 1000.0]]))
    fs.endWriteStruct()
    fs.release()
    kp = [v for j in range(17) for v in (400.0 + 10 * j, 300.0 + 20 * j, 0.9)]
    coco = {"images": [{"id": t, "file_name": f"{t:04d}.jpg"} for t in range(3)],
            "annotations": [{"image_id": t, "keypoints": kp, "score": 0.9} for t in range(3)]}
    (tmp / "cam0.json").write_text(json.dumps(coco))
    return tmp / "rig.yaml", tmp / "cam0.json"


def _prepare_custom(rig: Path, kps: Path, out: Path, *extra: str) -> list[str]:
    return ["prepare", "custom", "--calibration", str(rig), "--keypoints", str(kps), "--quiet", "--jobs", "1",
            "--out", str(out), *extra]


@case
def case_custom_calibration_unparsable(tmp, ctx):
    _, kps = _custom_inputs(tmp)
    (tmp / "broken.yaml").write_text("%YAML:1.0\ncam0: {K: [1, 0, 0\n")
    return Case(_prepare_custom(tmp / "broken.yaml", kps, tmp / "out.h5"), ("broken.yaml", "cannot parse"),
                out=tmp / "out.h5")


@case
def case_custom_coco_wrong_keypoint_count(tmp, ctx):
    rig, _ = _custom_inputs(tmp)
    (tmp / "short.json").write_text('{"images": [{"id": 0}], "annotations": [{"image_id": 0, "keypoints": [1, 2, 1]}]}')
    return Case(_prepare_custom(rig, tmp / "short.json", tmp / "out.h5"), ("short.json", "51 numbers"),
                out=tmp / "out.h5")


@case
def case_custom_gt3d_wrong_shape(tmp, ctx):
    rig, kps = _custom_inputs(tmp)
    np.save(tmp / "gt.npy", np.zeros((3, 16, 3)))
    return Case(_prepare_custom(rig, kps, tmp / "out.h5", "--gt3d", str(tmp / "gt.npy")), ("gt.npy", "(T, 17, 3)"),
                out=tmp / "out.h5")


# -- prepare options and output paths -----------------------------------------------------------------------

@case
def case_prepare_out_missing_folder(tmp, ctx):
    out = tmp / "no" / "such" / "s.h5"
    return Case(_prepare_sample(out), ("no/such", "does not exist"), out=out)


@case
def case_prepare_out_read_only(tmp, ctx):
    ro = tmp / "ro"
    cleanup = _mount(ro, "ro,size=64k")
    out = ro / "s.h5"
    return Case(_prepare_sample(out), ("/ro", "read-only"), out=out, cleanup=cleanup)


@case
def case_prepare_disk_full(tmp, ctx):
    full = tmp / "full"
    cleanup = _mount(full, "size=64k")
    out = full / "s.h5"
    return Case(_prepare_sample(out, frames=100), ("/full", "free space"), out=out, cleanup=cleanup, status=3)


@case
def case_prepare_unknown_profile(tmp, ctx):
    out = tmp / "s.h5"
    return Case(_prepare_sample(out, "--source", "synthetic:no-such-profile"), ("no-such-profile",), out=out)


@case
def case_prepare_tiny_heatmaps(tmp, ctx):
    out = tmp / "s.h5"
    return Case(_prepare_sample(out, "--heatmap-size", "2"), ("--heatmap-size", "range"), out=out)


@case
def case_prepare_bad_truncate(tmp, ctx):
    out = tmp / "s.h5"
    return Case(_prepare_sample(out, "--truncate", "wide"), ("--truncate",), out=out)


@case
def case_prepare_negative_truncate(tmp, ctx):
    out = tmp / "s.h5"
    return Case(_prepare_sample(out, "--truncate", "-2"), ("--truncate", "is not a number > 0"), out=out)


@case
def case_prepare_negative_jobs(tmp, ctx):
    out = tmp / "s.h5"
    return Case(_prepare_sample(out, "--jobs", "-1"), ("--jobs",), out=out)


@case
def case_run_out_read_only(tmp, ctx):
    ro = tmp / "ro"
    cleanup = _mount(ro, "ro,size=64k")
    return Case(_run(ctx.store, ro / "run"), ("/ro", "read-only"), out=ro / "run", cleanup=cleanup)


@case
def case_run_out_disk_full(tmp, ctx):
    full = tmp / "full"
    cleanup = _mount(full, "size=16k")
    return Case(_run(ctx.store, full / "run"), ("/full/run/predictions.h5", "no space left"), out=full / "run",
                cleanup=cleanup, status=3)  # a fault of the machine: exit status 3 (dwbench.errors)


# -- checkpoints ----------------------------------------------------------------------------------------------

def _mcc_run(ctx: Context, out: Path, checkpoint: Path, interval: str) -> list[str]:
    return ["run", "--store", str(ctx.store), "--method", "interp-mcc", "--input", "sync", "--interval", interval,
            "--checkpoint", str(checkpoint), "--out", str(out)]


@case
def case_checkpoint_other_interval(tmp, ctx):
    return Case(_mcc_run(ctx, tmp / "out", ctx.model_dir, "3"), ("mcc2", "interval"), out=tmp / "out")


@case
def case_checkpoint_garbage(tmp, ctx):
    p = tmp / "model.pt"
    p.write_bytes(os.urandom(256))
    return Case(_mcc_run(ctx, tmp / "out", p, "2"), ("model.pt", "checkpoint"), out=tmp / "out")


@case
def case_checkpoint_other_architecture(tmp, ctx):
    """An interp-mcc model given to adafuse (on a store with the heatmaps adafuse needs)."""
    from dwbench.data.prepare import prepare_sample

    store = prepare_sample(tmp / "hm.h5", heatmaps="params", max_frames=12, quiet=True)
    return Case(["run", "--store", str(store), "--method", "adafuse", "--input", "full", "--checkpoint",
                 str(ctx.model_dir), "--out", str(tmp / "out")], ("mcc2", "interp-mcc"), out=tmp / "out")


@case
def case_train_resume_other_schedule(tmp, ctx):
    out = tmp / "tr"
    shutil.copytree(ctx.model_dir, out)
    (out / "model.pt").unlink()
    return Case(["train", "--method", "interp-mcc", "--store", str(ctx.store), "--input", "sync", "--interval", "3",
                 "--max-steps", "4", "--batch-size", "8", "--option", "width=8", "--option", "layers=1",
                 "--option", "frame_stride=5", "--option", "max_val_sequences=2", "--quiet", "--out", str(out)],
                ("checkpoint.pt", "interval"), out=out / "model.pt")


# -- report ---------------------------------------------------------------------------------------------------

@case
def case_report_incompatible_runs(tmp, ctx):
    import json

    other = tmp / "other_run"
    shutil.copytree(ctx.run_dir, other)
    m = json.loads((other / "metrics.json").read_text())
    m["dataset"] = "3dhp"
    (other / "metrics.json").write_text(json.dumps(m))
    return Case(["report", str(ctx.run_dir), str(other)], ("disagree on dataset",))


@case
def case_report_not_a_run(tmp, ctx):
    (tmp / "empty_run").mkdir()
    return Case(["report", str(tmp / "empty_run")], ("empty_run", "metrics.json"))


@case
def case_report_corrupt_metrics(tmp, ctx):
    bad = tmp / "bad_run"
    shutil.copytree(ctx.run_dir, bad)
    (bad / "metrics.json").write_text('{"method": "triangulate", ')
    return Case(["report", str(bad)], ("bad_run/metrics.json",))


@case
def case_report_out_missing_folder(tmp, ctx):
    out = tmp / "nowhere" / "table.md"
    return Case(["report", str(ctx.run_dir), "--out", str(out)], ("nowhere",), out=out)


# -- each boundary, as an attacker would ------------------------------------------------------------------------

def _tampered(ctx: Context, tmp: Path, edit: Callable[[h5py.File], None]) -> Path:
    p = _copy_store(ctx, tmp)
    with h5py.File(p, "r+") as f:
        edit(f)
    return p


def _edit_first(name: str, value) -> Callable[[h5py.File], None]:
    def edit(f):
        d = _first_sequence(f)[name]
        a = d[()]
        a[(0,) * a.ndim] = value
        d[...] = a
    return edit


_STORE_ATTACKS = {
    "root_joint_out_of_range": (lambda f: f.attrs.__setitem__("root_joint", 99), ("bad.h5", "root_joint")),
    "schema_version_fraction": (lambda f: f.attrs.__setitem__("schema_version", 1.5), ("bad.h5", "schema_version")),
    "schema_version_array": (lambda f: f.attrs.__setitem__("schema_version", np.array([1, 1])),
                             ("bad.h5", "schema_version")),
    "subject_is_a_dataset": (lambda f: (f["sequences"].__delitem__("S9"),
                                        f["sequences"].create_dataset("S9", data=np.zeros(3))), ("bad.h5", "S9")),
    "zero_frames": (lambda f: _first_sequence(f).attrs.__setitem__("n_frames", 0), ("bad.h5", "frame")),
    "nan_gt3d": (_edit_first("gt3d", np.nan), ("bad.h5", "gt3d", "nan")),
    "inf_gt3d": (_edit_first("gt3d", np.inf), ("bad.h5", "gt3d", "inf")),
    "nan_confidence": (_edit_first("sources/gt/confidence", np.nan), ("bad.h5", "confidence")),
    "negative_confidence": (_edit_first("sources/gt/confidence", -1.0), ("bad.h5", "confidence")),
}


def _store_attack(name: str):
    edit, expect = _STORE_ATTACKS[name]

    def make(tmp, ctx):
        return Case(_run(_tampered(ctx, tmp, edit), tmp / "out"), expect, out=tmp / "out")
    make.__name__ = f"case_store_{name}"
    return case(make)


for _name in _STORE_ATTACKS:
    _store_attack(_name)

_HUGE = str(2 ** 70)
_OPTION_ATTACKS = {
    # prepare: values that used to exit 0 with empty or NaN heatmaps, or die later of a MemoryError
    "prepare_sigma_zero": (["--sigma", "0"], ("--sigma",)),
    "prepare_sigma_nan": (["--sigma", "nan"], ("--sigma",)),
    "prepare_heatmap_size_huge": (["--heatmap-size", "100000"], ("--heatmap-size",)),
    "prepare_jobs_overflow": (["--jobs", _HUGE], ("--jobs",)),
    "prepare_seed_negative": (["--seed", "-1"], ("--seed",)),
}


def _prepare_attack(name: str):
    extra, expect = _OPTION_ATTACKS[name]

    def make(tmp, ctx):
        return Case(_prepare_sample(tmp / "out.h5", *extra), expect, out=tmp / "out.h5")
    make.__name__ = f"case_{name}"
    return case(make)


for _name in _OPTION_ATTACKS:
    _prepare_attack(_name)


@case
def case_prepare_max_frames_zero(tmp, ctx):
    return Case(["prepare", "sample", "--quiet", "--max-frames", "0", "--out", str(tmp / "out.h5")],
                ("--max-frames",), out=tmp / "out.h5")


@case
def case_prepare_max_frames_negative(tmp, ctx):
    return Case(["prepare", "sample", "--quiet", "--max-frames", "-3", "--out", str(tmp / "out.h5")],
                ("--max-frames",), out=tmp / "out.h5")


def _train_mcc(ctx: Context, out: Path, *extra: str) -> list[str]:
    return ["train", "--method", "interp-mcc", "--store", str(ctx.store), "--input", "sync", "--interval", "2",
            "--quiet", *TINY_MCC, *extra, "--out", str(out)]


# option attacks on train and run: (extra arguments, what the error line names)
_TRAIN_ATTACKS = {
    "batch_size_zero": (["--batch-size", "0"], ("--batch-size",)),
    "batch_size_negative": (["--batch-size", "-1"], ("--batch-size",)),
    "epochs_negative": (["--epochs", "-2"], ("--epochs",)),
    "seed_negative": (["--seed", "-1"], ("--seed",)),
    "option_not_a_number": (["--option", "frame_stride=often"], ("frame_stride",)),
}
_RUN_ATTACKS = {
    "eval_stride_overflow": (["--eval-stride", _HUGE], ("--eval-stride",)),
    "option_not_a_number": (["--option", "weighted=perhaps"], ("weighted",)),
    "unknown_option": (["--option", "lamda=0.5"], ("lamda",)),
    "renamed_output_option": (["--output", "capture"], ("--output", "--score-at")),
}


def _command_attack(command: str, name: str, extra: list[str], expect: tuple[str, ...]):
    def make(tmp, ctx):
        out = tmp / "out"
        argv = _train_mcc(ctx, out, *extra) if command == "train" else _run(ctx.store, out, *extra)
        return Case(argv, expect, out=out)
    make.__name__ = f"case_{command}_{name}"
    return case(make)


for _name, (_extra, _expect) in _TRAIN_ATTACKS.items():
    _command_attack("train", _name, _extra, _expect)
for _name, (_extra, _expect) in _RUN_ATTACKS.items():
    _command_attack("run", _name, _extra, _expect)


# files dwbench wrote, damaged before they are read back

@case
def case_model_without_config(tmp, ctx):
    import torch

    blob = torch.load(ctx.model_dir / "model.pt", map_location="cpu", weights_only=True)
    del blob["config"]
    p = tmp / "model.pt"
    torch.save(blob, p)
    return Case(_mcc_run(ctx, tmp / "out", p, "2"), ("model.pt",), out=tmp / "out")


@case
def case_train_resume_truncated_checkpoint(tmp, ctx):
    out = tmp / "tr"
    shutil.copytree(ctx.model_dir, out)
    (out / "model.pt").unlink()
    data = (out / "checkpoint.pt").read_bytes()
    (out / "checkpoint.pt").write_bytes(data[: len(data) // 3])
    return Case(_train_mcc(ctx, out), ("checkpoint.pt", "not readable"), out=out / "model.pt")


@case
def case_report_metrics_list_valued_field(tmp, ctx):
    import json

    bad = tmp / "bad_run"
    shutil.copytree(ctx.run_dir, bad)
    m = json.loads((bad / "metrics.json").read_text())
    m["mpjpe_mm"] = [1, 2, 3]
    (bad / "metrics.json").write_text(json.dumps(m))
    return Case(["report", str(bad)], ("bad_run/metrics.json", "mpjpe_mm"))


@case
def case_report_metrics_not_utf8(tmp, ctx):
    bad = tmp / "bad_run"
    shutil.copytree(ctx.run_dir, bad)
    (bad / "metrics.json").write_bytes(b'{"method": "\xff\xfe"}')
    return Case(["report", str(bad)], ("bad_run/metrics.json",))


# sweep configurations

def _sweep(tmp: Path, text: str) -> Case:
    (tmp / "cfg").mkdir()
    (tmp / "cfg" / "sweep.yaml").write_text(text)
    out = tmp / "out" / "sw"
    (tmp / "out").mkdir()
    return Case(["sweep", str(tmp / "cfg" / "sweep.yaml"), "--out", str(out), "--quiet"], ("sweep.yaml",), out=out)


def _sweep_case(name: str, body: str, *expect: str):
    def make(tmp, ctx):
        c = _sweep(tmp, body.replace("STORE", str(ctx.store)))
        c.expect = (*c.expect, *expect)
        return c
    make.__name__ = f"case_sweep_{name}"
    return case(make)


_sweep_case("run_not_a_mapping", "store: STORE\nrun: [1, 2]\ngrid: {method: triangulate}\n", "mapping")
_sweep_case("store_not_a_path", "store: 5\ngrid: {method: triangulate}\n", "store")
_sweep_case("unknown_top_level_key", "store: STORE\ngird: {method: triangulate}\ngrid: {method: triangulate}\n",
            "gird")
_sweep_case("million_cells", "store: STORE\ngrid: {method: triangulate, seed: [" + ", ".join(map(str, range(1000)))
            + "], eval_stride: [" + ", ".join(map(str, range(1, 1001))) + "]}\n", "cells")
_sweep_case("grid_key_typo", "store: STORE\ngrid: {method: triangulate, intervl: [1, 6]}\n", "intervl")
_sweep_case("grid_bad_value", "store: STORE\ngrid: {method: triangulate, interval: [1, zero]}\n", "interval")
_sweep_case("renamed_run_option", "store: STORE\ngrid: {method: triangulate, output: capture}\n", "score_at")
_sweep_case("not_yaml", "store: [STORE\ngrid: {\n", "yaml")


# no self-destruction

@case
def case_report_out_is_its_own_input(tmp, ctx):
    run_dir = tmp / "run"
    shutil.copytree(ctx.run_dir, run_dir)
    before = (run_dir / "metrics.json").read_bytes()
    c = Case(["report", str(run_dir), "--out", str(run_dir / "metrics.json")], ("metrics.json", "input"))
    c.cleanup = lambda: None if (run_dir / "metrics.json").read_bytes() == before else (_ for _ in ()).throw(
        AssertionError("report overwrote the metrics.json it read"))
    return c


@case
def case_prepare_motion_out_is_its_own_input(tmp, ctx):
    d = _motion_dir(tmp, {"walking": np.zeros((20, 17, 3), np.float32)})
    before = (d / "S9.npz").read_bytes()
    c = Case(_prepare_motion(d, d / "S9.npz"), ("S9.npz", "input"))
    c.cleanup = lambda: None if (d / "S9.npz").read_bytes() == before else (_ for _ in ()).throw(
        AssertionError("prepare overwrote its own input"))
    return c


@case
def case_prepare_over_a_foreign_file(tmp, ctx):
    notes = tmp / "notes.h5"
    notes.write_text("my notes")
    c = Case(_prepare_sample(notes), ("notes.h5", "not a dwbench store"))
    c.cleanup = lambda: None if notes.read_text() == "my notes" else (_ for _ in ()).throw(
        AssertionError("prepare replaced a file it did not write"))
    return c


# -- the good artefacts -------------------------------------------------------------------------------------

TINY_MCC = ["--max-steps", "4", "--batch-size", "8", "--option", "width=8", "--option", "layers=1",
            "--option", "frame_stride=5", "--option", "max_val_sequences=2"]


def build_context(folder: Path) -> Context:
    """Prepare the good store, run and tiny model of :class:`Context` into ``folder`` (about 10 s)."""
    from dwbench.data.prepare import prepare_sample
    from dwbench.methods import train_method
    from dwbench.runner import method_options, run

    store = prepare_sample(folder / "good.h5", heatmaps="none", max_frames=40, quiet=True)
    run(store, "triangulate", input="sparse", interval=2, out=folder / "good_run")
    train_method("interp-mcc", store, folder / "mcc2", quiet=True, max_steps=4, batch_size=8,
                 options=method_options(["width=8", "layers=1", "frame_stride=5", "max_val_sequences=2"],
                                        input="sync", interval=2))
    return Context(store=Path(store), run_dir=folder / "good_run", model_dir=folder / "mcc2")
