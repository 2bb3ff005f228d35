"""The render:blazepose source: the ray-cast mannequin, BlazePose's landmarks as h36m17 heatmaps, the crop, the
refusal without the extra, and the source end to end (where the extra is installed)."""

import json

import numpy as np
import pytest
from click.testing import CliRunner

from dwbench.cli import cli
from dwbench.data import blazepose
from dwbench.data.heatmaps import crop_boxes
from dwbench.data.prepare import gt_keypoints, parse_source
from dwbench.data.render import image as render_image
from dwbench.data.render.look import EYE_WHITE, HAIR, PUPIL, SHIRT_FRONT, SKIN, sequence_room, subject_look
from dwbench.data.render.mannequin import body_frame, build_mannequin
from dwbench.data.render.rays import crop_rays
from dwbench.data.render.raycast import ellipsoid_matrix, ray_capsule, ray_ellipsoid
from dwbench.data.render_source import CROP_SIZE, decode, render_views
from dwbench.data.sample import sample_sequences
from dwbench.data.specs import skeleton
from dwbench.errors import DwbenchError
from render_extra import needs_extra
from dwbench.geometry.camera import apply_affine, crop_affine, invert_affine, pixel_rays, project




@pytest.fixture(scope="module")
def seq():
    return next(s for s in sample_sequences(max_frames=6) if s.name == "S9/Walking_1")


# -- the landmark mapping ------------------------------------------------------------------------

def _peaked_logits(points: np.ndarray, size: int = 64, sigma: float = 1.5, top: float = 2.0) -> np.ndarray:
    """Hand-made network output: (39, size, size) logits, channel b a Gaussian log-bump at points[b] (x, y)."""
    v, u = np.mgrid[0:size, 0:size].astype(np.float64)
    d2 = (u[None] - points[:, 0, None, None]) ** 2 + (v[None] - points[:, 1, None, None]) ** 2
    return top - d2 / (2 * sigma ** 2)


def _mean_xy(hm: np.ndarray) -> np.ndarray:
    """Mean (x, y) of each map (*, H, W) taken as a distribution."""
    v, u = np.mgrid[0:hm.shape[-2], 0:hm.shape[-1]]
    w = hm / hm.sum(axis=(-2, -1), keepdims=True)
    return np.stack([(w * u).sum(axis=(-2, -1)), (w * v).sum(axis=(-2, -1))], -1)


def test_mapping_sends_each_h36m17_joint_to_its_landmarks(monkeypatch):
    monkeypatch.setitem(blazepose.spec(), "floor", 0.0)          # whole maps: their means are exact
    rng = np.random.default_rng(0)
    lm = rng.uniform(16, 48, (39, 2))
    hm = blazepose.h36m17_heatmaps(_peaked_logits(lm))
    assert hm.shape == (17, 64, 64) and hm.dtype == np.float32
    names = skeleton("h36m17").names
    got = dict(zip(names, _mean_xy(hm.astype(np.float64))))
    direct = {"r_hip": 24, "r_knee": 26, "r_ankle": 28, "l_hip": 23, "l_knee": 25, "l_ankle": 27,
              "l_shoulder": 11, "l_elbow": 13, "l_wrist": 15, "r_shoulder": 12, "r_elbow": 14, "r_wrist": 16,
              "neck_nose": 0}
    for name, b in direct.items():
        np.testing.assert_allclose(got[name], lm[b], atol=1e-6, err_msg=name)
    pelvis, thorax = (lm[23] + lm[24]) / 2, (lm[11] + lm[12]) / 2
    expect = {"pelvis": pelvis, "thorax": thorax, "spine": (pelvis + thorax) / 2,
              "head": (lm[2] + lm[5] + lm[7] + lm[8]) / 4}
    for name, xy in expect.items():      # (the midpoints' FFT runs in float32)
        np.testing.assert_allclose(got[name], xy, atol=1e-4, err_msg=name)


def test_peaks_are_sigmoid_of_the_max_logit_and_the_mean_of_the_sources():
    lm = np.full((39, 2), 32.0)
    logits = _peaked_logits(lm)
    tops = np.linspace(-3, 3, 39)
    logits += (tops - logits.max(axis=(1, 2)))[:, None, None]
    hm = blazepose.h36m17_heatmaps(logits)
    peak = dict(zip(skeleton("h36m17").names, hm.max(axis=(1, 2))))
    sig = 1 / (1 + np.exp(-tops))
    np.testing.assert_allclose(peak["r_wrist"], sig[16], rtol=1e-6)
    np.testing.assert_allclose(peak["pelvis"], (sig[23] + sig[24]) / 2, rtol=1e-6)
    np.testing.assert_allclose(peak["spine"], (sig[23] + sig[24] + sig[11] + sig[12]) / 4, rtol=1e-6)
    np.testing.assert_allclose(peak["head"], (sig[2] + sig[5] + sig[7] + sig[8]) / 4, rtol=1e-6)
    # the tails below the floor are cut to 0, nothing above it
    floor = blazepose.spec()["floor"] * hm.max(axis=(1, 2))[:, None, None]
    assert not ((hm > 0) & (hm < floor * (1 - 1e-6))).any() and ((hm > 0).sum(axis=(1, 2)) > 4).all()


def test_midpoint_distribution_is_the_brute_force_one():
    rng = np.random.default_rng(1)
    p, q = rng.random((2, 5, 7))
    p, q = p / p.sum(), q / q.sum()
    want = np.zeros((5, 7))
    for (y1, x1), a in np.ndenumerate(p):                   # every pair of positions, tent-binned midpoint
        for (y2, x2), b in np.ndenumerate(q):
            my, mx = (y1 + y2) / 2, (x1 + x2) / 2
            for yy in {int(np.floor(my)), int(np.ceil(my))}:
                for xx in {int(np.floor(mx)), int(np.ceil(mx))}:
                    want[yy, xx] += a * b * (1 - abs(my - yy)) * (1 - abs(mx - xx))
    np.testing.assert_allclose(blazepose.midpoint_distribution(p, q), want, atol=1e-7)


def test_mapping_table_covers_h36m17_in_order():
    table = blazepose.joint_table()
    assert len(table) == 17
    assert table[skeleton("h36m17").names.index("l_wrist")] == 15          # the person's own left
    assert table[skeleton("h36m17").names.index("r_ankle")] == 28


# -- the crop -------------------------------------------------------------------------------------

def test_crop_affines_follow_the_store_rule_and_agree_with_each_other(seq):
    gt2d = gt_keypoints(seq)
    centres, sides = crop_boxes(gt2d)
    a256, a64 = crop_affine(centres, sides, CROP_SIZE), crop_affine(centres, sides, 64)
    kp = apply_affine(a256, gt2d.astype(np.float64))
    # the padded GT box: the joints span 1 / 1.25 of the crop along their larger extent, centred
    span = (kp.max(-2) - kp.min(-2)).max(-1)
    np.testing.assert_allclose(span, CROP_SIZE / 1.25, rtol=1e-9)
    np.testing.assert_allclose((kp.max(-2) + kp.min(-2)) / 2, (CROP_SIZE - 1) / 2, atol=1e-9)
    # heatmap cell i (4 input px) is centred on input px 4 i + 1.5
    cells = np.array([[0.0, 0.0], [10.0, 63.0], [31.5, 7.25]])
    inp = apply_affine(a256[0, 0], apply_affine(invert_affine(a64[0, 0]), cells))
    np.testing.assert_allclose(inp, 4 * cells + 1.5, atol=1e-9)


# -- the renderer ---------------------------------------------------------------------------------

def test_crop_rays_match_the_exact_rays_of_the_distorted_image(seq):
    cam = seq.cameras[1]
    affine = crop_affine(*crop_boxes(gt_keypoints(seq)[1, 0]), CROP_SIZE)
    x, y = crop_rays(cam, affine, CROP_SIZE, supersample=2)
    rows, cols = np.meshgrid(np.arange(0, 512, 37), np.arange(0, 512, 41), indexing="ij")
    crop_px = np.stack([(cols + 0.5) / 2 - 0.5, (rows + 0.5) / 2 - 0.5], -1).reshape(-1, 2)
    exact = pixel_rays(cam, apply_affine(invert_affine(affine), crop_px))
    got = np.stack([x[rows, cols], y[rows, cols]], -1).reshape(-1, 2)
    err_px = np.abs(got - exact).max() * cam.K[0, 0]          # normalised -> image px
    assert err_px < 0.02
    # and the rays are the camera's: projecting a point on the ray of a pixel lands on that pixel
    X = np.concatenate([exact, np.ones((len(exact), 1))], 1) * 4000.0
    world = (X - cam.t) @ cam.R
    np.testing.assert_allclose(project(cam, world), apply_affine(invert_affine(affine), crop_px), atol=1e-6)


def _primitive_depth_by_marching(x, y, inside, t_max=9000.0, step=0.5):
    ts = np.arange(1.0, t_max, step)
    hit = inside(ts[:, None] * np.array([x, y, 1.0]))
    return ts[np.argmax(hit)] if hit.any() else np.inf


def test_ray_capsule_and_ellipsoid_against_marching():
    rng = np.random.default_rng(3)
    a, b, r = np.array([40.0, -30.0, 3000.0]), np.array([-120.0, 200.0, 3300.0]), 60.0
    c = np.array([30.0, 20.0, 3100.0])
    axes = np.linalg.qr(rng.normal(size=(3, 3)))[0]
    radii = np.array([150.0, 90.0, 60.0])
    m = ellipsoid_matrix(axes, radii)

    def in_capsule(p):
        s = np.clip((p - a) @ (b - a) / ((b - a) @ (b - a)), 0, 1)
        return np.linalg.norm(p - (a + s[:, None] * (b - a)), axis=1) <= r

    def in_ellipsoid(p):
        return np.linalg.norm((p - c) @ m.T, axis=1) <= 1

    for _ in range(40):
        x, y = rng.uniform(-0.09, 0.09, 2)
        xs, ys = np.float32([x]), np.float32([y])
        got = float(ray_capsule(xs, ys, a, b, r)[0])
        want = _primitive_depth_by_marching(x, y, in_capsule)
        assert (np.isinf(got) and np.isinf(want)) or abs(got - want) < 1.0
        got = float(ray_ellipsoid(xs, ys, c, m)[0])
        want = _primitive_depth_by_marching(x, y, in_ellipsoid)
        assert (np.isinf(got) and np.isinf(want)) or abs(got - want) < 1.0


def _body_mask(seq, view, frame, boxes_from_culling=True):
    look = subject_look(0, seq.subject)
    man = build_mannequin(seq.gt3d, look)
    cam = seq.cameras[view]
    gt2d = gt_keypoints(seq)
    affine = crop_affine(*crop_boxes(gt2d[view, frame]), CROP_SIZE)
    prims = render_image.view_primitives(man, cam)
    x, y = crop_rays(cam, affine, CROP_SIZE, 1)
    if boxes_from_culling:
        boxes = render_image.pixel_boxes(prims.boxes[frame], affine, CROP_SIZE, 1)
    else:
        boxes = np.tile([0, 0, CROP_SIZE, CROP_SIZE], (len(prims.materials), 1))
    depth, pid = render_image.cast(x, y, prims, frame, boxes)
    return depth, pid, apply_affine(affine, gt2d[view, frame].astype(np.float64))


@pytest.mark.parametrize("view", [0, 3])
def test_every_projected_joint_lies_on_the_rendered_body(seq, view):
    for frame in (0, 5):
        _, pid, kp = _body_mask(seq, view, frame)
        px = np.rint(kp).astype(int)
        assert (pid[px[:, 1], px[:, 0]] >= 0).all()
        # and the body is a person-sized part of the crop, not everything
        assert 0.05 < (pid >= 0).mean() < 0.5


def _facing(seq, frame):
    """Per view: the body's forward in that camera's frame, z component (< 0: the person faces the camera)."""
    _, fwd, _ = body_frame(seq.gt3d.astype(np.float64))
    return np.array([(cam.R @ fwd[frame])[2] for cam in seq.cameras])


def test_forward_is_where_the_person_walks_and_the_face_looks():
    walk = next(s for s in sample_sequences(max_frames=200) if s.name == "S9/Walking_1")
    j = walk.gt3d.astype(np.float64)
    _, fwd, _ = body_frame(j)
    travel = np.gradient(j[:, 0], axis=0) * [1.0, 1.0, 0.0]
    moving = np.linalg.norm(travel, axis=-1) > 1.0
    assert ((travel * fwd).sum(-1)[moving] > 0).mean() > 0.95
    # the skull's up axis leans forward of the body's by the head's own pitch (people mostly look a little down),
    # not back by the 15-40 deg of the neck_nose -> head segment: along that segment every face looked upwards
    pitch = []
    for s in sample_sequences(max_frames=100):
        j = s.gt3d.astype(np.float64)
        man = build_mannequin(j, subject_look(0, s.subject))
        skin = np.flatnonzero(man.ell_mat == SKIN)
        head = skin[np.argmax(man.ell_radii[skin].prod(-1))]
        _, fwd, _ = body_frame(j)
        pitch.append(np.degrees(np.arcsin((man.ell_axes[:, head, 2] * fwd).sum(-1))))
        assert np.median((man.ell_axes[:, head, 1] * fwd).sum(-1)) > 0.5, s.name        # the face is in front
    assert -5 < np.median(np.concatenate(pitch)) < 20


def test_the_front_of_the_body_is_seen_only_from_the_front(seq):
    """Eyes, the shirt's front and the buckle are in a view that faces the person and in none from behind."""
    front_only = np.array([EYE_WHITE, PUPIL, SHIRT_FRONT])
    fz = _facing(seq, 3)
    facing, away = int(np.argmin(fz)), int(np.argmax(fz))
    assert fz[facing] < -0.5 and fz[away] > 0.5
    look = subject_look(0, seq.subject)
    mats = render_image.view_primitives(build_mannequin(seq.gt3d, look), seq.cameras[0]).materials
    seen = {}
    for view in (facing, away):
        _, pid, _ = _body_mask(seq, view, 3)
        seen[view] = np.bincount(mats[pid[pid >= 0]], minlength=len(look.albedo))
    assert (seen[facing][front_only] > 0).all() and seen[facing][SKIN] > seen[facing][HAIR]
    assert seen[away][front_only].sum() == 0 and seen[away][HAIR] > seen[away][SKIN] / 4


def test_culling_boxes_change_nothing(seq):
    d1, p1, _ = _body_mask(seq, 2, 3)
    d2, p2, _ = _body_mask(seq, 2, 3, boxes_from_culling=False)
    np.testing.assert_array_equal(d1, d2)
    np.testing.assert_array_equal(p1, p2)


def test_rendering_is_deterministic_for_a_seed(seq):
    gt2d = gt_keypoints(seq)
    a = [img for _, _, img in render_views(seq, gt2d, seed=4, frames=[2])]
    b = [img for _, _, img in render_views(seq, gt2d, seed=4, frames=[2])]
    c = [img for _, _, img in render_views(seq, gt2d, seed=5, frames=[2])]
    assert len(a) == seq.n_views and a[0].shape == (CROP_SIZE, CROP_SIZE, 3) and a[0].dtype == np.float32
    assert all(np.array_equal(i, j) for i, j in zip(a, b))
    assert not any(np.array_equal(i, j) for i, j in zip(a, c))
    assert 0.0 <= min(i.min() for i in a) and max(i.max() for i in a) <= 1.0


def test_a_subject_looks_the_same_in_every_sequence_and_rooms_differ():
    assert np.array_equal(subject_look(7, "S9").albedo, subject_look(7, "S9").albedo)
    assert not np.array_equal(subject_look(7, "S9").albedo, subject_look(7, "S1").albedo)
    assert not np.array_equal(sequence_room(7, "S9/Walking_1").wall, sequence_room(7, "S9/Eating_1").wall)


# -- the source ------------------------------------------------------------------------------------

def test_render_source_spec_is_parsed(monkeypatch, tmp_path):
    monkeypatch.setattr(blazepose, "model_path", lambda: tmp_path / "model.tflite")
    assert parse_source("render:blazepose") == ("render:blazepose", "render", {"detector": "blazepose"})
    assert parse_source("render:blazepose,seed=3")[2] == {"detector": "blazepose", "seed": 3}
    for bad in ("render:openpose", "render:blazepose,sed=3", "render:blazepose,seed=x"):
        with pytest.raises(DwbenchError):
            parse_source(bad)


def test_refused_in_one_line_naming_the_extra_without_it(seq, monkeypatch, tmp_path):
    monkeypatch.setattr(blazepose, "find_model", lambda: None)
    with pytest.raises(DwbenchError) as e:
        parse_source("render:blazepose")
    msg = str(e.value)
    assert "\n" not in msg and "render" in msg and "'render' extra" in msg and "mediapipe==0.10.14" in msg
    r = CliRunner().invoke(cli, ["prepare", "sample", "--max-frames", "2", "--source", "render:blazepose",
                                 "--out", str(tmp_path / "s.h5"), "--quiet"])
    assert r.exit_code == 2
    lines = [ln for ln in r.output.splitlines() if "dwbench: error:" in ln]
    assert len(lines) == 1 and "'render' extra" in lines[0] and "Traceback" not in r.output


def test_a_model_file_with_another_hash_is_refused(monkeypatch, tmp_path):
    fake = tmp_path / "pose_landmark_full.tflite"
    fake.write_bytes(b"not the model")
    monkeypatch.setattr(blazepose, "find_model", lambda: fake)
    monkeypatch.setattr(blazepose.importlib.util, "find_spec", lambda name: object())
    with pytest.raises(DwbenchError, match="SHA-256"):
        blazepose.model_path()


def test_decode_reads_the_peak_back_to_image_px(seq):
    gt2d = gt_keypoints(seq)[:, :2]
    a64 = crop_affine(*crop_boxes(gt2d), 64)
    pts = apply_affine(a64, gt2d.astype(np.float64))                          # heatmap px
    v, u = np.mgrid[0:64, 0:64]
    hm = np.exp(-((u - np.rint(pts[..., 0, None, None])) ** 2 + (v - np.rint(pts[..., 1, None, None])) ** 2) / 8)
    kp, conf = decode((0.8 * hm).astype(np.float16), a64)
    want = apply_affine(invert_affine(a64), np.rint(pts))
    np.testing.assert_allclose(kp, want, atol=1e-2)
    np.testing.assert_allclose(conf, 0.8, atol=1e-3)


def _check_store(out):
    from dwbench.data.store import open_store

    errors = []
    with open_store(out) as store:
        for name in store.sequence_names():
            s = store.sequence(name)
            attrs = s.source_attrs("render:blazepose")
            assert attrs["model_sha256"] == blazepose.spec()["model"]["sha256"]
            assert s.heatmap_mode("render:blazepose") == "dense" and s.heatmap_size("render:blazepose") == 64
            kp, conf = s.keypoints("render:blazepose")
            gt, _ = s.keypoints("gt")
            assert np.all(np.isfinite(kp)) and np.all((conf >= 0) & (conf <= 1))
            hm = s.heatmaps("render:blazepose", views=[0], frames=[0])
            assert hm.shape[-3:] == (17, 64, 64) and np.isfinite(hm).all()
            errors.append(np.linalg.norm(kp - gt, axis=-1))
    err = np.concatenate([e.ravel() for e in errors])
    # a real network on rendered people: most joints within a few heatmap cells, not random
    assert np.median(err) < 20.0
    json.dumps(attrs)


@needs_extra
def test_a_store_with_the_render_source(tmp_path):
    from dwbench.data.prepare import build_store

    seqs = [s for s in sample_sequences(max_frames=10) if s.name in ("S1/Walking_1", "S9/Directions_1")]
    out = build_store(seqs, tmp_path / "render.h5", dataset="sample", sources=["gt", "render:blazepose"],
                      quiet=True, jobs=1)
    _check_store(out)


@needs_extra
@pytest.mark.slow
def test_prepare_sample_with_the_render_source(tmp_path):
    out = tmp_path / "render.h5"
    r = CliRunner().invoke(cli, ["prepare", "sample", "--max-frames", "10", "--source", "gt", "--source",
                                 "render:blazepose", "--out", str(out), "--quiet"])
    assert r.exit_code == 0, r.output
    _check_store(out)


@needs_extra
def test_source_is_the_same_bytes_for_a_seed_and_names_its_model():
    from dwbench.data.render_source import render_source

    short = next(s for s in sample_sequences(max_frames=2) if s.name == "S1/Walking_1")
    gt2d = gt_keypoints(short)
    a = render_source(short, gt2d, {"detector": "blazepose", "seed": 2}, 0)
    b = render_source(short, gt2d, {"detector": "blazepose"}, 2)           # the build seed when none is given
    assert a.heatmaps.shape == (4, 2, 17, 64, 64) and a.heatmaps.dtype == np.float16
    assert a.heatmaps.tobytes() == b.heatmaps.tobytes() and a.keypoints.tobytes() == b.keypoints.tobytes()
    assert a.attrs["seed"] == 2 and a.attrs["model_sha256"] == blazepose.spec()["model"]["sha256"]
    np.testing.assert_allclose(a.heatmap_affine, crop_affine(*crop_boxes(gt2d), 64), rtol=1e-6)
    # confidence is the stored map's peak; the keypoint its decode
    np.testing.assert_allclose(a.confidence, np.clip(a.heatmaps.astype(np.float32).max(axis=(-2, -1)), 0, 1))
    kp, _ = decode(a.heatmaps, a.heatmap_affine.astype(np.float64))
    np.testing.assert_array_equal(kp, a.keypoints)
