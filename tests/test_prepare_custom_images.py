"""``dwbench prepare custom --images``: full frames rendered by the project's renderer (S9 Walking of the embedded
sample, 4 Human3.6M cameras scaled to 512 x 512 px), written as PNG folders and a video, an OpenCV calibration
written by cv2.FileStorage, BlazePose run by the command with the two-pass crop (no ground truth), then
triangulated; and the refusals of bad image inputs."""

import dataclasses
import json

import cv2
import numpy as np
import pytest
from click.testing import CliRunner

from dwbench.cli import cli
from dwbench.data import blazepose
from dwbench.data.blazepose_images import letterbox_box
from dwbench.data.prepare import gt_keypoints
from dwbench.data.sample import sample_sequences
from dwbench.data.store import open_store
from render_extra import has_extra, needs_extra
from dwbench.geometry.camera import Camera, apply_affine, crop_affine

SIZE, T = 512, 6   # the renderer casts rays on a grid of 8 px steps




def _scaled(cam: Camera, s: float) -> Camera:
    """``cam`` as a pinhole camera of a SIZE x SIZE image, its intrinsics scaled by ``s`` (pixel centres at
    integers: c' = (c + 0.5) s - 0.5)."""
    K = cam.K.copy()
    K[:2, :2] *= s
    K[:2, 2] = (K[:2, 2] + 0.5) * s - 0.5
    return Camera.from_opencv(K, None, R=cam.R, t=cam.t, image_size=(SIZE, SIZE), name=cam.name)


def _render_full(seq, seed: int = 0):
    """(V, T, SIZE, SIZE, 3) uint8 RGB: whole images of ``seq`` through its cameras (the renderer's crop at the
    identity affine of the full image)."""
    from dwbench.data.render.image import render_crop, view_primitives
    from dwbench.data.render.look import sequence_room, stream, subject_look
    from dwbench.data.render.mannequin import L_ANKLE, PELVIS, R_ANKLE, build_mannequin
    from dwbench.data.render.room import room_view

    look, room = subject_look(seed, seq.subject), sequence_room(seed, seq.name)
    man = build_mannequin(seq.gt3d, look)
    A = crop_affine(np.array([(SIZE - 1) / 2] * 2), SIZE, SIZE)           # the identity: image px = crop px
    out = np.empty((seq.n_views, seq.n_frames, SIZE, SIZE, 3), np.uint8)
    for v, cam in enumerate(seq.cameras):
        prims, bg = view_primitives(man, cam), room_view(cam, room, A[None], SIZE)
        for t in range(seq.n_frames):
            g = seq.gt3d[t]
            shadows = np.array([[g[PELVIS, 0], g[PELVIS, 1], 260.0], [g[R_ANKLE, 0], g[R_ANKLE, 1], 90.0],
                                [g[L_ANKLE, 0], g[L_ANKLE, 1], 90.0]])
            img = render_crop(cam, A, prims, t, look, room, bg, shadows, stream(seed, f"{v}/{t}", 2), SIZE,
                              supersample=1)
            out[v, t] = np.rint(img * 255).astype(np.uint8)
    return out


def _write_rig(path, cams):
    fs = cv2.FileStorage(str(path), cv2.FILE_STORAGE_WRITE)
    for c in cams:
        fs.startWriteStruct(f"cam_{c.name}", cv2.FileNode_MAP)
        fs.write("K", c.K)
        fs.write("dist", np.zeros((1, 5)))
        fs.write("R", c.R)
        fs.write("t", c.t.reshape(3, 1))
        fs.startWriteStruct("image_size", cv2.FileNode_SEQ)
        for s in c.image_size:
            fs.write("", int(s))
        fs.endWriteStruct()
        fs.endWriteStruct()
    fs.release()
    return path


def _write_folder(d, frames):
    d.mkdir()
    for t, img in enumerate(frames):
        cv2.imwrite(str(d / f"frame_{t:04d}.png"), img[..., ::-1])
    return d


def _write_video(path, frames) -> bool:
    """An MJPG .avi of ``frames``; False where this OpenCV has no such encoder or cannot read it back."""
    w = cv2.VideoWriter(str(path), cv2.VideoWriter_fourcc(*"MJPG"), 50.0, (SIZE, SIZE))
    if not w.isOpened():
        return False
    for img in frames:
        w.write(np.ascontiguousarray(img[..., ::-1]))
    w.release()
    cap = cv2.VideoCapture(str(path))
    ok = cap.isOpened() and cap.read()[0]
    cap.release()
    return bool(ok)


@pytest.fixture(scope="module")
def recording(tmp_path_factory):
    seq = next(s for s in sample_sequences(max_frames=T) if s.name == "S9/Walking_1")
    seq = dataclasses.replace(seq, cameras=[_scaled(c, SIZE / 1000) for c in seq.cameras], sources={})
    d = tmp_path_factory.mktemp("rec")
    frames = _render_full(seq)
    views = [_write_folder(d / f"cam{v}", frames[v]) for v in range(seq.n_views)]
    video = _write_video(d / "cam3.avi", frames[3])
    if video:
        views[3] = d / "cam3.avi"
    np.save(d / "gt.npy", seq.gt3d)
    return {"dir": d, "seq": seq, "views": views, "video": video, "rig": _write_rig(d / "rig.yaml", seq.cameras)}


def _prepare(rec, views, out, *extra):
    args = ["prepare", "custom", "--calibration", str(rec["rig"]), *[a for p in views for a in ("--images", str(p))],
            "--quiet", "--jobs", "1", "--out", str(out), *extra]
    return CliRunner().invoke(cli, args)


def test_letterbox_box_is_the_padded_square():
    c, s = letterbox_box(640, 480)
    A = crop_affine(c, s, 256)
    # the image's outer pixel edges land on the crop's edges along the long side, centred along the short one
    np.testing.assert_allclose(apply_affine(A, np.array([[-0.5, -0.5], [639.5, 479.5]])),
                               [[-0.5, 31.5], [255.5, 223.5]])


def test_folder_and_video_are_read_in_blocks_in_order(recording):
    from dwbench.data.converters.images import ViewFrames

    rec = recording
    written = np.stack([cv2.imread(str(p))[..., ::-1] for p in sorted((rec["dir"] / "cam0").glob("*.png"))])
    view = ViewFrames(rec["dir"] / "cam0")
    assert view.n_frames == T and view.size == (SIZE, SIZE)
    blocks = list(view.blocks(4))
    assert [t0 for t0, _ in blocks] == [0, 4] and [len(b) for _, b in blocks] == [4, T - 4]
    np.testing.assert_array_equal(np.concatenate([b for _, b in blocks]), written)
    if not rec["video"]:
        pytest.skip("no MJPG codec in this OpenCV")
    video = ViewFrames(rec["dir"] / "cam3.avi")
    assert video.n_frames == T and video.size == (SIZE, SIZE)
    frames = np.concatenate([b for _, b in video.blocks(4)])
    png = np.stack([cv2.imread(str(p))[..., ::-1] for p in sorted((rec["dir"] / "cam3").glob("*.png"))])
    # the same frames in the same order, up to MJPG's loss (and not the mirrored BGR)
    assert np.abs(frames.astype(np.int16) - png).mean() < 3.0


@needs_extra
def test_images_to_blazepose_then_triangulate(recording, tmp_path):
    rec = recording
    r = _prepare(rec, rec["views"], tmp_path / "s.h5", "--gt3d", str(rec["dir"] / "gt.npy"))
    assert r.exit_code == 0, r.output
    gt2d = gt_keypoints(rec["seq"])                                          # (V, T, 17, 2) px
    with open_store(tmp_path / "s.h5") as store:
        seq = store.sequence("custom/recording_0")
        assert seq.n_frames == T and store.has_gt3d
        kp, conf = seq.keypoints("blazepose")
        hm = seq.heatmaps("blazepose")
        affine = seq.heatmap_affine("blazepose")
    assert hm.shape == (4, T, 17, 64, 64)
    # the network's own maps: dense (many cells non-zero, not a rendered Gaussian), peak = the confidence
    assert np.mean(hm > 0) > 0.01 and np.all(hm.max(axis=(-2, -1)) > 0)
    np.testing.assert_allclose(hm.max(axis=(-2, -1)), conf, atol=2e-2)
    # the crop affine: the decoded keypoints land in the heatmap near the projected GT, and map back near it
    err_hm = np.linalg.norm(apply_affine(affine, kp.astype(np.float64)) - apply_affine(affine, gt2d), axis=-1)
    err_px = np.linalg.norm(kp - gt2d, axis=-1)
    assert np.median(err_hm) < 3.0 and np.median(err_px) < 15.0, (np.median(err_hm), np.median(err_px))
    # the second crop is the person's box, not the letterbox: its side is well below the image's
    side = 64 / affine[..., 0, 0]
    assert np.all(side < 0.9 * SIZE), side
    r = CliRunner().invoke(cli, ["run", "--store", str(tmp_path / "s.h5"), "--method", "triangulate", "--input",
                                 "full", "--source", "blazepose", "--quiet", "--out", str(tmp_path / "run")])
    assert r.exit_code == 0, r.output
    mpjpe = json.loads((tmp_path / "run" / "metrics.json").read_text())["mpjpe_mm"]["avg"]
    print(f"MPJPE {mpjpe:.1f} mm, 2D median {np.median(err_px):.1f} px, video view: {rec['video']}")
    assert np.isfinite(mpjpe) and mpjpe < 150.0, mpjpe
    assert not list(tmp_path.glob(".dwbench-heatmaps-*"))                   # the memory-mapped maps are gone
    # the crops come from the images alone: without the ground truth the source is the same
    r = _prepare(rec, rec["views"], tmp_path / "nogt.h5")
    assert r.exit_code == 0, r.output
    with open_store(tmp_path / "nogt.h5") as store:
        kp2, conf2 = store.sequence("custom/recording_0").keypoints("blazepose")
    np.testing.assert_array_equal(kp2, kp)
    np.testing.assert_array_equal(conf2, conf)


def test_images_without_the_render_extra_are_refused_in_one_line(recording, tmp_path, monkeypatch):
    monkeypatch.setattr(blazepose, "find_model", lambda: None)
    r = _prepare(recording, recording["views"], tmp_path / "s.h5")
    assert r.exit_code == 2 and "'render' extra" in r.output and r.output.strip().count("\n") == 0, r.output
    assert not (tmp_path / "s.h5").exists()


def test_bad_image_inputs_are_refused_in_one_line(recording, tmp_path):
    rec = recording
    good = [rec["dir"] / f"cam{v}" for v in range(4)]
    (tmp_path / "empty").mkdir()
    junk = _write_folder(tmp_path / "junk", [np.zeros((SIZE, SIZE, 3), np.uint8)] * T)
    (junk / "frame_0000.png").write_bytes(b"not a png")
    short = _write_folder(tmp_path / "short", [np.zeros((SIZE, SIZE, 3), np.uint8)] * (T - 1))
    small = _write_folder(tmp_path / "small", [np.zeros((SIZE // 2, SIZE // 2, 3), np.uint8)] * T)
    (tmp_path / "bad.mp4").write_bytes(b"\x00" * 64)
    cases = [
        ("missing", [tmp_path / "nope", *good[1:]], "not found"),
        ("empty", [tmp_path / "empty", *good[1:]], "no image"),
        ("frame_0000.png", [junk, *good[1:]], "cannot read"),
        ("frame counts", [short, *good[1:]], "different frame counts"),
        ("bad.mp4", [tmp_path / "bad.mp4", *good[1:]], "cannot open"),
        ("small", [small, *good[1:]], "image_size"),
        ("3 --images", good[:3], "one image folder or video per camera"),
    ]
    if has_extra():             # a bad frame further on is found while the network reads the view
        mid = _write_folder(tmp_path / "mid", [np.zeros((SIZE, SIZE, 3), np.uint8)] * T)
        (mid / "frame_0003.png").write_bytes(b"")
        cases.append(("frame_0003.png", [mid, *good[1:]], "cannot read"))
    for name, views, match in cases:
        r = _prepare(rec, views, tmp_path / "bad.h5")
        assert r.exit_code == 2, (name, r.output)
        assert r.output.strip().count("\n") == 0 and match in r.output, (name, r.output)
        assert not (tmp_path / "bad.h5").exists()
    r = CliRunner().invoke(cli, ["prepare", "custom", "--calibration", str(rec["rig"]), "--images", str(good[0]),
                                 "--keypoints", str(rec["dir"] / "gt.npy"), "--out", str(tmp_path / "bad.h5")])
    assert r.exit_code == 2 and "not both" in r.output, r.output
    r = _prepare(rec, good, tmp_path / "bad.h5", "--timing", "timestamp")
    assert r.exit_code == 2 and "no timestamps" in r.output, r.output
