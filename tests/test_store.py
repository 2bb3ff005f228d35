"""The store: write -> read round trip, params vs dense heatmaps, bad files, crash-safe resumable writing."""

import h5py
import numpy as np
import pytest

from dwbench.data.heatmaps import crop_boxes, gt_modes, heatmap_affines, heatmap_params, render_heatmaps
from dwbench.data.sequence import SequenceData, Source2D
from dwbench.data.store import SourceHeatmaps, StoreWriter, open_store
from dwbench.errors import DwbenchError
from dwbench.geometry.camera import Camera, apply_affine, project

J = 17


def _look_at(centre, target=(0.0, 0.0, 900.0)):
    """World -> camera rotation of a camera at ``centre`` looking at ``target`` (z up world, y down image)."""
    f = np.asarray(target, float) - centre
    f /= np.linalg.norm(f)
    r = np.cross(f, [0.0, 0.0, 1.0])
    r /= np.linalg.norm(r)
    d = np.cross(f, r)
    return np.stack([r, d, f])


def small_sequence(T=20, V=3, seed=0, subject="S9", action="Walking", sub=1) -> SequenceData:
    rng = np.random.default_rng(seed)
    gt = (rng.normal(0, 200, (T, J, 3)) + [0, 0, 900]).astype(np.float32)
    cams = []
    for v in range(V):
        a = 2 * np.pi * v / V
        c = np.array([4000 * np.cos(a), 4000 * np.sin(a), 1500.0])
        dist, model = ([0.01 * v, -0.002, 0.0005, -0.0003, 0.0], "opencv")
        cams.append(Camera.from_centre(K=[[1100.0 + v, 0, 500], [0, 1105.0, 510], [0, 0, 1]], R=_look_at(c),
                                       centre=c, dist=dist, dist_model=model, image_size=(1000, 1002),
                                       name=f"cam{v}"))
    kp = np.stack([project(c, gt) for c in cams]).astype(np.float32)
    det = Source2D(keypoints=kp + rng.normal(0, 3, kp.shape).astype(np.float32),
                   confidence=rng.uniform(0, 1, kp.shape[:-1]).astype(np.float32), attrs={"detector": "fake"})
    return SequenceData(subject=subject, action=action, subaction=sub, gt3d=gt, cameras=cams, fps=50.0,
                        sources={"det": det}, split="test")


def _writer(out, key="k1", n_views=3):
    return StoreWriter(out, dataset="unit", fps=50.0, n_views=n_views, joint_names=[f"j{i}" for i in range(J)],
                       joint_parents=[-1] + [0] * (J - 1), root_joint=0, provenance={"seed": 0}, part_key=key)


def _heatmaps(seq, mode, size=32):
    kp = seq.sources["det"].keypoints
    A = heatmap_affines(*crop_boxes(kp), size)
    return {"det": SourceHeatmaps(mode=mode, size=size, crop_size=128, affine=A,
                                  params=heatmap_params(gt_modes(kp), A, 1.0))}


def _write(out, seqs, mode="params"):
    w = _writer(out)
    for s in seqs:
        w.write_sequence(s, _heatmaps(s, mode))
    return w.finish()


def test_round_trip(tmp_path):
    seqs = [small_sequence(seed=0), small_sequence(seed=1, subject="S1", action="Sitting", sub=2)]
    seqs[1].split = "train"
    path = _write(tmp_path / "s.h5", seqs)
    assert not (tmp_path / "s.h5.parts").exists() and not (tmp_path / "s.h5.partial").exists()
    with open_store(path) as st:
        assert st.dataset == "unit" and st.fps == 50.0 and st.n_views == 3 and st.root_joint == 0
        assert st.joint_names == [f"j{i}" for i in range(J)] and st.joint_parents[:2] == [-1, 0]
        assert st.provenance == {"seed": 0} and st.attrs["schema_version"] == 1
        assert st.sequence_names() == ["S1/Sitting_2", "S9/Walking_1"]
        assert st.sequence_names(split="test") == ["S9/Walking_1"]
        assert st.sequence_names(subjects=["S1"]) == ["S1/Sitting_2"]
        assert st.sequence_names(actions=["Walking", "Eating"]) == ["S9/Walking_1"]
        assert st.sources() == ["det"]
        for ref in seqs:
            s = st.sequence(ref.name)
            assert (s.subject, s.action, s.subaction, s.split) == (ref.subject, ref.action, ref.subaction, ref.split)
            assert s.n_frames == 20 and s.n_views == 3 and s.fps == 50.0
            assert np.array_equal(s.gt3d, ref.gt3d) and s.gt3d.dtype == np.float32
            for c, rc in zip(s.cameras, ref.cameras):
                for k in ("K", "R", "t", "dist"):
                    assert np.array_equal(getattr(c, k), getattr(rc, k))
                assert (c.dist_model, c.image_size, c.name) == (rc.dist_model, rc.image_size, rc.name)
                # the stored camera reproduces the stored keypoints' projection model
                assert np.allclose(project(c, ref.gt3d), project(rc, ref.gt3d))
            kp, conf = s.keypoints("det")
            assert np.array_equal(kp, ref.sources["det"].keypoints)
            assert np.array_equal(conf, ref.sources["det"].confidence)
            assert s.source_attrs("det") == {"detector": "fake"}
            assert s.has_heatmaps("det") and s.heatmap_size("det") == 32 and s.heatmap_mode("det") == "params"
            assert s.heatmap_affine("det").shape == (3, 20, 2, 3)


def test_heatmap_cameras_project_onto_heatmap(tmp_path):
    seq = small_sequence()
    with open_store(_write(tmp_path / "s.h5", [seq])) as st:
        s = st.sequence(seq.name)
        cam = s.heatmap_cameras("det", 1, 7)
        assert cam.image_size == (32, 32)
        uv = project(cam, seq.gt3d[7])
        ref = apply_affine(s.heatmap_affine("det")[1, 7], project(seq.cameras[1], seq.gt3d[7])[None])[0]
        assert np.allclose(uv, ref, atol=1e-3)


def test_params_and_dense_bit_identical(tmp_path):
    seq = small_sequence(T=21)  # not a multiple of the 8-frame chunk
    with open_store(_write(tmp_path / "p.h5", [seq], "params")) as p, \
            open_store(_write(tmp_path / "d.h5", [seq], "dense")) as d:
        sp, sd = p.sequence(seq.name), d.sequence(seq.name)
        assert sd.heatmap_mode("det") == "dense"
        views, frames = [2, 0], [20, 3, 3, 9]
        hp, hd = sp.heatmaps("det", views, frames), sd.heatmaps("det", views, frames)
        assert hp.shape == (2, 4, J, 32, 32) and hp.dtype == np.float32
        assert np.array_equal(hp.view(np.uint32), hd.view(np.uint32))
        full_p, full_d = sp.heatmaps("det"), sd.heatmaps("det")
        assert np.array_equal(full_p.view(np.uint32), full_d.view(np.uint32))
        # independent: render the stored params ourselves, round through numpy's float16
        params = h5py.File(tmp_path / "p.h5")[f"sequences/{seq.name}/sources/det/heatmap_params"][()]
        ref = render_heatmaps(params, 32).astype(np.float16).astype(np.float32)
        assert np.array_equal(full_d, ref)
        v, f = np.array([1, 0, 2, 1]), np.array([0, 20, 5, 19])
        assert np.array_equal(sd.heatmaps_at("det", v, f), ref[v, f])
        assert np.array_equal(sp.heatmaps_at("det", v, f), ref[v, f])
        with pytest.raises(DwbenchError):
            sd.heatmaps_at("det", [3], [0])
        with pytest.raises(DwbenchError):
            sd.keypoints("nope")


def test_dense_layout(tmp_path):
    seq = small_sequence(T=12)
    path = _write(tmp_path / "d.h5", [seq], "dense")
    with h5py.File(path) as f:
        ds = f[f"sequences/{seq.name}/sources/det/heatmaps"]
        assert ds.dtype == np.float16 and ds.shape == (3, 12, J, 32, 32) and ds.chunks == (1, 8, J, 32, 32)
        assert ds.compression is not None or len(ds._filters) > 0


def test_none_mode_has_no_heatmaps(tmp_path):
    seq = small_sequence()
    w = _writer(tmp_path / "n.h5")
    w.write_sequence(seq)
    with open_store(w.finish()) as st:
        s = st.sequence(seq.name)
        assert not s.has_heatmaps("det")
        with pytest.raises(DwbenchError):
            s.heatmaps("det")


# -- bad files -------------------------------------------------------------------------------------

def _expect_error(path, words):
    with pytest.raises(DwbenchError) as e:
        open_store(path)
    assert str(path) in str(e.value) and any(w in str(e.value) for w in words)


def test_bad_files(tmp_path):
    _expect_error(tmp_path / "missing.h5", ["no such"])
    (tmp_path / "empty.h5").write_bytes(b"")
    _expect_error(tmp_path / "empty.h5", ["empty"])
    (tmp_path / "text.h5").write_text("hello, not hdf5\n" * 100)
    _expect_error(tmp_path / "text.h5", ["not an HDF5"])
    with h5py.File(tmp_path / "plain.h5", "w") as f:
        f["x"] = np.arange(3)
    _expect_error(tmp_path / "plain.h5", ["not a dwbench store"])
    good = _write(tmp_path / "good.h5", [small_sequence()])
    data = good.read_bytes()
    (tmp_path / "trunc.h5").write_bytes(data[: len(data) // 2])
    _expect_error(tmp_path / "trunc.h5", ["truncated", "corrupt", "not an HDF5"])
    with h5py.File(tmp_path / "v2.h5", "w") as f:
        f.attrs["schema"] = "dwbench-store"
        f.attrs["schema_version"] = 2
    _expect_error(tmp_path / "v2.h5", ["version 2"])


def test_output_folder_missing(tmp_path):
    with pytest.raises(DwbenchError, match="does not exist"):
        _writer(tmp_path / "nope" / "s.h5")


# -- crash safety ----------------------------------------------------------------------------------

def _assert_same_store(a, b):
    with h5py.File(a) as fa, h5py.File(b) as fb:
        assert dict(fa.attrs) == dict(fb.attrs)

        def walk(name, obj):
            other = fb[name]
            assert type(other) is type(obj), name
            assert {k: str(v) for k, v in obj.attrs.items()} == {k: str(v) for k, v in other.attrs.items()}, name
            if isinstance(obj, h5py.Dataset):
                assert obj.dtype == other.dtype and obj.shape == other.shape, name
                assert np.array_equal(obj[()], other[()]), name

        fa.visititems(walk)
        names = []
        fb.visit(names.append)
        na = []
        fa.visit(na.append)
        assert sorted(names) == sorted(na)


def test_parts_reused_and_foreign_parts_discarded(tmp_path):
    seqs = [small_sequence(seed=i, sub=i) for i in range(3)]
    _write(tmp_path / "ref.h5", seqs)
    out = tmp_path / "s.h5"
    w = _writer(out)
    for s in seqs[:2]:  # "killed" after two sequences: no finish()
        w.write_sequence(s, _heatmaps(s, "params"))
    assert not out.exists() and len(list((tmp_path / "s.h5.parts").glob("*.h5"))) == 2
    w2 = _writer(out)
    assert w2.has_part(seqs[0].name) and w2.has_part(seqs[1].name) and not w2.has_part(seqs[2].name)
    w2.write_sequence(seqs[2], _heatmaps(seqs[2], "params"))
    _assert_same_store(w2.finish(), tmp_path / "ref.h5")
    # another configuration key: old parts are dropped
    w3 = _writer(tmp_path / "t.h5", key="k1")
    w3.write_sequence(seqs[0], _heatmaps(seqs[0], "params"))
    w4 = _writer(tmp_path / "t.h5", key="k2")
    assert not w4.has_part(seqs[0].name) and not list((tmp_path / "t.h5.parts").iterdir())
