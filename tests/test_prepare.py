"""The prepare pipeline, motion files, the embedded sample and the prepare/inspect commands."""

import json

import h5py
import numpy as np
import pytest
from click.testing import CliRunner

from dwbench.cli import cli
from dwbench.data.heatmaps import crop_boxes, decode_heatmaps
from dwbench.data.motion import check_in_view, load_motion, motion_sequences
from dwbench.data.prepare import build_store, gt_keypoints, parse_source
from dwbench.data.sample import sample_path, sample_sequences
from dwbench.data.store import open_store
from dwbench.errors import DwbenchError
from dwbench.geometry.camera import apply_affine, load_h36m_cameras, project


def _seqs(n=3, T=12):
    return list(sample_sequences(max_frames=T))[:n]


class Crash(RuntimeError):
    pass


def _crashing(seqs, after):
    for i, s in enumerate(seqs):
        if i == after:
            raise Crash("killed")
        yield s


def _same(a, b):
    with h5py.File(a) as fa, h5py.File(b) as fb:
        assert dict(fa.attrs) == dict(fb.attrs)
        na, nb = [], []
        fa.visit(na.append)
        fb.visit(nb.append)
        assert na == nb
        for name in na:
            oa, ob = fa[name], fb[name]
            assert dict(oa.attrs) == dict(ob.attrs), name
            if isinstance(oa, h5py.Dataset):
                assert oa.dtype == ob.dtype and np.array_equal(oa[()], ob[()]), name


@pytest.mark.parametrize("mode", ["params", "dense"])
def test_crash_then_rerun_gives_identical_store(tmp_path, mode):
    seqs = _seqs(4)
    kw = dict(dataset="sample", sources=["gt"], heatmaps=mode, heatmap_size=32, config={"x": 1}, quiet=True)
    ref = build_store(seqs, tmp_path / "ref.h5", **kw)
    out = tmp_path / "s.h5"
    with pytest.raises(Crash):
        build_store(_crashing(seqs, 2), out, **kw)
    assert not out.exists() and not (tmp_path / "s.h5.partial").exists()
    assert len(list((tmp_path / "s.h5.parts").glob("*.h5"))) == 2
    build_store(seqs, out, **kw)
    assert not (tmp_path / "s.h5.parts").exists()
    _same(ref, out)


def test_changed_config_does_not_reuse_parts(tmp_path):
    seqs = _seqs(3)
    out = tmp_path / "s.h5"
    with pytest.raises(Crash):
        build_store(_crashing(seqs, 2), out, dataset="sample", sources=["gt"], heatmap_size=32, config={},
                    quiet=True)
    build_store(seqs, out, dataset="sample", sources=["gt"], heatmap_size=48, config={}, quiet=True)
    with open_store(out) as st:
        assert all(st.sequence(n).heatmap_size("gt") == 48 for n in st.sequence_names())


def test_gt_source_and_crops(tmp_path):
    seqs = _seqs(2)
    out = build_store(seqs, tmp_path / "s.h5", dataset="sample", sources=["gt"], heatmaps="params",
                      heatmap_size=64, config={}, quiet=True)
    with open_store(out) as st:
        s = st.sequence(seqs[0].name)
        kp, conf = s.keypoints("gt")
        for v, cam in enumerate(seqs[0].cameras):  # direct projection with distortion
            assert np.allclose(kp[v], project(cam, seqs[0].gt3d), atol=1e-3)
        assert np.all(conf == 1)
        A = s.heatmap_affine("gt")
        hkp = apply_affine(A, kp)  # joints in heatmap px: inside the crop, with the 1.25 padding margin
        assert hkp.min() > 64 * 0.1 - 1 - 0.5 and hkp.max() < 64 * 0.9 + 0.5
        coords, _ = decode_heatmaps(s.heatmaps("gt", [1], [0, 5]))
        assert np.abs(coords - hkp[1, [0, 5]]).max() < 0.05
        assert s.heatmap_size("gt") == 64
        assert st.provenance["config"]["heatmap_size"] == 64 and st.provenance["config"]["sigma"] == 2.0


def test_detector_source_with_own_heatmaps(tmp_path):
    from dwbench.data.sequence import Source2D

    seq = _seqs(1, T=9)[0]
    kp = gt_keypoints(seq) + 2.0
    hm = np.random.default_rng(0).uniform(0, 1, (4, 9, 17, 16, 16)).astype(np.float16)
    c, s = crop_boxes(kp)
    from dwbench.data.heatmaps import heatmap_affines
    seq.sources["det"] = Source2D(keypoints=kp, confidence=np.full(kp.shape[:-1], 0.5, np.float32), heatmaps=hm,
                                  heatmap_affine=heatmap_affines(c, s, 16), attrs={"detector": "x"})
    out = build_store([seq], tmp_path / "s.h5", dataset="sample", sources=["gt", "det"], config={}, quiet=True)
    with open_store(out) as st:
        sq = st.sequence(seq.name)
        assert sq.sources == ["det", "gt"] and sq.heatmap_mode("det") == "dense" and sq.heatmap_size("det") == 16
        assert np.array_equal(sq.heatmaps("det"), hm.astype(np.float32))
        assert np.allclose(sq.keypoints("det")[0], kp)


def test_bad_requests(tmp_path):
    seqs = _seqs(1)
    with pytest.raises(DwbenchError, match="unknown 2D source"):
        build_store(seqs, tmp_path / "a.h5", dataset="x", sources=["cpn"], config={}, quiet=True)
    with pytest.raises(DwbenchError, match="heatmap mode"):
        build_store(seqs, tmp_path / "a.h5", dataset="x", sources=["gt"], heatmaps="sparse", config={}, quiet=True)
    with pytest.raises(DwbenchError, match="does not exist"):
        build_store(seqs, tmp_path / "no" / "a.h5", dataset="x", sources=["gt"], config={}, quiet=True)
    with pytest.raises(DwbenchError):
        parse_source("synthetic:sb-like,sigma=3")
    assert parse_source("synthetic:sb-like,seed=3") == ("synthetic:sb-like,seed=3", "synthetic",
                                                        {"profile": "sb-like", "seed": 3})
    assert not (tmp_path / "a.h5").exists()


def test_synthetic_source(tmp_path):
    pytest.importorskip("dwbench.data.synthetic")
    seqs = _seqs(1, T=30)
    out = build_store(seqs, tmp_path / "s.h5", dataset="sample", sources=["gt", "synthetic:sb-like"], config={},
                      quiet=True)
    with open_store(out) as st:
        s = st.sequence(seqs[0].name)
        kp, conf = s.keypoints("synthetic:sb-like")
        gt, _ = s.keypoints("gt")
        err = np.linalg.norm(kp - gt, axis=-1)
        assert 0 < np.median(err) < 50 and conf.shape == (4, 30, 17)
        assert s.heatmaps("synthetic:sb-like", [0], [0]).shape == (1, 1, 17, 64, 64)


# -- motion and sample ------------------------------------------------------------------------------

def test_load_motion_matches_readme_decode(motion_dir):
    m = load_motion(motion_dir / "S9.npz")
    z = np.load(motion_dir / "S9.npz")
    x = z["walking_1/rel"].astype(np.float32) * 0.1 + z["walking_1/root"][:, None, :]
    assert np.allclose(m["walking_1"], x, atol=1e-4) and m["walking_1"].dtype == np.float32
    assert "discussion_1" not in m and len(m) == 26


def test_motion_sequences(motion_dir):
    seqs = list(motion_sequences(motion_dir, subjects=["S9"], max_frames=10))
    names = [s.name for s in seqs]
    assert "S9/WalkDog_2" in names and "S9/Walking_1" in names and len(seqs) == 26
    assert all(s.split == "test" and s.n_frames == 10 and s.n_views == 4 and s.fps == 50.0 for s in seqs)
    with pytest.raises(DwbenchError, match="S4"):
        list(motion_sequences(motion_dir, subjects=["S4"]))


def test_out_of_view_motion_is_an_error():
    seq = _seqs(1)[0]
    check_in_view(seq.gt3d, seq.cameras, seq.name)
    with pytest.raises(DwbenchError, match=r"view \d"):
        check_in_view(seq.gt3d + np.array([6000.0, 0, 0], np.float32), seq.cameras, seq.name)


def test_sample_contents():
    assert sample_path().stat().st_size < 5 * 1024 * 1024
    seqs = list(sample_sequences(max_frames=2))
    by_subject = {}
    for s in seqs:
        by_subject.setdefault(s.subject, set()).add(s.action)
    assert len(by_subject["S1"]) == 15 and len(by_subject["S9"]) == 13
    assert "Discussion" not in by_subject["S9"] and "Smoking" not in by_subject["S9"]
    assert {s.split for s in seqs if s.subject == "S1"} == {"train"}
    assert all(s.n_frames == 2 for s in seqs)
    assert all(len(m) == 500 for m in load_motion(sample_path()).values())


def test_sample_is_real_motion(motion_dir):
    m = load_motion(motion_dir / "S9.npz")
    s = load_motion(sample_path())
    assert np.array_equal(s["S9/walking_1"], m["walking_1"][:500])


# -- commands ---------------------------------------------------------------------------------------

def test_prepare_sample_and_inspect_cli(tmp_path):
    out = tmp_path / "sample.h5"
    r = CliRunner().invoke(cli, ["prepare", "sample", "--out", str(out), "--max-frames", "6", "--quiet",
                                 "--heatmap-size", "32"])
    assert r.exit_code == 0, r.output
    with open_store(out) as st:
        assert st.dataset == "sample" and len(st.sequence_names()) == 28
        assert st.sequence_names(split="test")[0].startswith("S9/")
    r = CliRunner().invoke(cli, ["inspect", str(out)])
    assert r.exit_code == 0, r.output
    assert "S9 (test)" in r.output and "params 32 px" in r.output and "0.00" in r.output
    assert "view 0: 54138969" in r.output and "S9/Walking_1" not in r.output
    r = CliRunner().invoke(cli, ["inspect", str(out), "--sequences"])
    assert r.exit_code == 0 and "S9/Walking_1" in r.output and "S1/Directions_1" in r.output
    r = CliRunner().invoke(cli, ["inspect", str(out), "--json"])
    info = json.loads(r.output)
    assert len(info["sequences"]) == 28 and info["cameras"][0] == "54138969"
    assert {"name": "S9/Walking_1", "subject": "S9", "action": "Walking", "split": "test",
            "n_frames": 6} in info["sequences"]
    r = CliRunner().invoke(cli, ["inspect", str(tmp_path / "missing.h5")])
    assert r.exit_code == 2 and "no such store" in r.output


def test_prepare_help_has_example():
    for cmd in (["prepare", "sample"], ["prepare", "motion"], ["inspect"]):
        r = CliRunner().invoke(cli, cmd + ["--help"])
        tail = r.output.strip().splitlines()
        assert r.exit_code == 0 and any("Example:" in line for line in tail[-3:]) and "dwbench" in tail[-1]


def test_prepare_motion_cli(tmp_path, motion_dir):
    out = tmp_path / "m.h5"
    r = CliRunner().invoke(cli, ["prepare", "motion", "--motion-dir", str(motion_dir), "--subjects", "S9",
                                 "--max-frames", "4", "--heatmaps", "none", "--quiet", "--out", str(out)])
    assert r.exit_code == 0, r.output
    with open_store(out) as st:
        assert st.dataset == "motion" and len(st.sequence_names()) == 26
        assert not st.sequence("S9/Walking_1").has_heatmaps("gt")


_KILLED_RUN = """
import os, signal, sys
from dwbench.data.prepare import build_store
from dwbench.data.sample import sample_sequences
seqs = list(sample_sequences(max_frames=10))[:3]
def gen():
    for i, s in enumerate(seqs):
        if i == int(sys.argv[2]):
            os.kill(os.getpid(), signal.SIGKILL)
        yield s
build_store(gen(), sys.argv[1], dataset="sample", sources=["gt"], heatmaps="dense", heatmap_size=32,
            config={}, quiet=True)
"""


def test_sigkill_then_rerun(tmp_path):
    import subprocess
    import sys

    from dwbench.provenance import git_hash

    tree_before = git_hash()
    out = tmp_path / "s.h5"
    r = subprocess.run([sys.executable, "-c", _KILLED_RUN, str(out), "2"], capture_output=True)
    assert r.returncode == -9
    assert not out.exists() and len(list((tmp_path / "s.h5.parts").glob("*.h5"))) == 2
    # a half-written part and junk from a kill inside a write are discarded, not reused
    (tmp_path / "s.h5.parts" / "S1__Eating_1.h5.tmp").write_bytes(b"\x89HDF junk")
    (tmp_path / "s.h5.parts" / "S1__Greeting_1.h5").write_bytes(b"not hdf5")
    r = subprocess.run([sys.executable, "-c", _KILLED_RUN, str(out), "99"], capture_output=True)
    assert r.returncode == 0, r.stderr.decode()
    ref = build_store(list(sample_sequences(max_frames=10))[:3], tmp_path / "ref.h5", dataset="sample",
                      sources=["gt"], heatmaps="dense", heatmap_size=32, config={}, quiet=True)
    # the provenance's command line differs (python -c vs pytest); everything else must be identical
    with h5py.File(out) as f, h5py.File(ref) as g:
        assert [k for k in f.attrs if f.attrs[k] != g.attrs[k]] == ["provenance"]
    import json
    with h5py.File(out, "r+") as f, h5py.File(ref) as g:
        pf, pg = json.loads(f.attrs["provenance"]), json.loads(g.attrs["provenance"])
        # the git hash too, but only if someone edited or committed the source tree while this test ran
        same_tree = git_hash() == tree_before
        assert {k for k in pf if pf[k] != pg[k]} <= ({"command"} if same_tree else {"command", "git"})
        f.attrs["provenance"] = g.attrs["provenance"]
    _same(out, ref)


def test_h36m_rig_refits_paths_that_leave_an_image(motion_dir):
    # S9/walking_2 leaves view 3 at frame 213 where the exp-map release centred it; the h36m rig then moves it by
    # the smallest rigid yaw + floor shift that keeps it in every image (the original placement is lost anyway)
    from dwbench.data.motion import check_in_view, load_motion

    raw = load_motion(motion_dir / "S9.npz")["walking_2"][:300]
    cams = load_h36m_cameras("S9")
    with pytest.raises(DwbenchError, match="outside the image"):
        check_in_view(raw, cams, "raw")
    seq = next(s for s in motion_sequences(motion_dir, subjects=["S9"], max_frames=300) if s.name == "S9/Walking_2")
    check_in_view(seq.gt3d, cams, seq.name)
    # rigid: root-relative poses and heights are unchanged up to one rotation about z
    assert np.allclose(seq.gt3d[..., 2], raw[..., 2], atol=1e-3)
    d_raw = np.linalg.norm(raw[:, :, None] - raw[:, None], axis=-1)
    d_new = np.linalg.norm(seq.gt3d[:, :, None] - seq.gt3d[:, None], axis=-1)
    assert np.abs(d_raw - d_new).max() < 1e-2


def test_skip_outside(motion_dir):
    # the MPI-INF-3DHP rig sees a smaller volume: a clip that fits nowhere is an error, or skipped on request
    with pytest.raises(DwbenchError, match="does not fit"):
        list(motion_sequences(motion_dir, subjects=["S9"], max_frames=600, rig="3dhp"))
    with pytest.warns(UserWarning, match="does not fit"):
        names = [s.name for s in motion_sequences(motion_dir, subjects=["S9"], max_frames=600, rig="3dhp",
                                                  skip_outside=True)]
    assert len(names) < 26



def test_heatmap_file_source_is_decoded_and_kept(tmp_path):
    # SimpleBaseline-style heatmaps given as arrays: rendered here from the GT through known crops, the store
    # keeps them dense and decodes them back to the GT joints (sub-pixel argmax)
    from dwbench.data.heatmaps import crop_boxes, gt_modes, heatmap_affines, heatmap_params, render_heatmaps

    seqs = list(sample_sequences(max_frames=6))[:2]
    arrays = {}
    for seq in seqs:
        gt2d = gt_keypoints(seq)
        affine = heatmap_affines(*crop_boxes(gt2d), 48)
        arrays[f"{seq.name}/heatmaps"] = render_heatmaps(heatmap_params(gt_modes(gt2d), affine, 1.5), 48)
        arrays[f"{seq.name}/affine"] = affine
    np.savez(tmp_path / "sb_heatmaps.npz", **arrays)
    out = build_store(seqs, tmp_path / "s.h5", dataset="sample", config={}, quiet=True,
                      sources=["gt", f"heatmaps:{tmp_path / 'sb_heatmaps.npz'}"])
    with open_store(out) as st:
        seq = st.sequence(seqs[0].name)
        assert "heatmaps:sb_heatmaps" in seq.sources and seq.heatmap_mode("heatmaps:sb_heatmaps") == "dense"
        kp, conf = seq.keypoints("heatmaps:sb_heatmaps")
        gt, _ = seq.keypoints("gt")
        # 0.05 heatmap px of decoding error is ~0.05 * crop/48 image px
        side = np.abs(1 / seq.heatmap_affine("heatmaps:sb_heatmaps")[..., 0, 0]).max()
        assert np.abs(kp - gt).max() < 0.06 * side and conf.min() > 0.9
        hm = seq.heatmaps("heatmaps:sb_heatmaps", views=[0], frames=[0])
        np.testing.assert_allclose(hm[0, 0], arrays[f"{seqs[0].name}/heatmaps"][0, 0], atol=1e-3)
        from dwbench.provenance import file_hash
        assert st.provenance["inputs"][str(tmp_path / "sb_heatmaps.npz")] == file_hash(tmp_path / "sb_heatmaps.npz")
    with pytest.raises(DwbenchError, match="cannot read"):
        build_store(seqs, tmp_path / "m.h5", dataset="sample", config={}, quiet=True,
                    sources=[f"heatmaps:{tmp_path / 'missing.npz'}"])
    with pytest.raises(DwbenchError, match="no 'S"):
        np.savez(tmp_path / "empty.npz", x=np.zeros(1))
        build_store(seqs, tmp_path / "t.h5", dataset="sample", config={}, quiet=True,
                    sources=[f"heatmaps:{tmp_path / 'empty.npz'}"])
    assert not (tmp_path / "t.h5").exists()


@pytest.mark.parametrize("mode", ["params", "dense"])
def test_worker_processes_write_the_same_store(tmp_path, mode):
    seqs = _seqs(5)
    kw = dict(dataset="sample", sources=["gt", "synthetic:sb-like"], heatmaps=mode, heatmap_size=32,
              config={"x": 1}, quiet=True)
    one = build_store(seqs, tmp_path / "one.h5", jobs=1, **kw)
    two = build_store(seqs, tmp_path / "two.h5", jobs=2, **kw)
    _same(one, two)


def test_a_worker_error_reaches_the_caller_as_the_same_error(tmp_path):
    with pytest.raises(DwbenchError, match="nope"):  # raised in a worker process, pickled back
        build_store(_seqs(3), tmp_path / "s.h5", dataset="sample", sources=["synthetic:nope"], jobs=2, quiet=True)
    assert not (tmp_path / "s.h5").exists()


def test_truncation_is_recorded_and_changes_the_part_key(tmp_path):
    seqs = _seqs(2)
    kw = dict(dataset="sample", sources=["gt"], heatmaps="params", heatmap_size=32, quiet=True)
    cut = build_store(seqs, tmp_path / "cut.h5", **kw)
    whole = build_store(seqs, tmp_path / "whole.h5", truncate=None, **kw)
    with open_store(cut) as a, open_store(whole) as b:
        sa, sb = a.sequence(seqs[0].name), b.sequence(seqs[0].name)
        assert sa.heatmap_truncate("gt") == 3.0 and sb.heatmap_truncate("gt") is None
        ha, hb = sa.heatmaps("gt", [0], [0])[0, 0], sb.heatmaps("gt", [0], [0])[0, 0]
        # same peak, and the cut map is the whole one with its far tail set to zero
        assert np.array_equal(ha.argmax(), hb.argmax())
        assert np.all((ha == hb) | (ha == 0)) and (ha == 0).sum() > (hb == 0).sum()
    with pytest.raises(DwbenchError, match="truncation"):
        build_store(seqs, tmp_path / "bad.h5", truncate=-1, **kw)


def test_crops_from_each_sources_own_joints(tmp_path):
    seqs = _seqs(2, T=20)
    kw = dict(dataset="sample", sources=["gt", "synthetic:cpn-like"], heatmaps="params", heatmap_size=32,
              quiet=True)
    own = build_store(seqs, tmp_path / "own.h5", crop_from="source", **kw)
    gtc = build_store(seqs, tmp_path / "gt.h5", **kw)
    with open_store(own) as a, open_store(gtc) as b:
        sa, sb = a.sequence(seqs[0].name), b.sequence(seqs[0].name)
        src = "synthetic:cpn-like"
        kp, _ = sa.keypoints(src)
        A = sa.heatmap_affine(src)
        # the detector's own box (around its heatmap modes): its keypoints, the decodes of those heatmaps, span
        # the padded square's middle up to the decoder's sub-pixel error
        hm_kp = apply_affine(A, kp)
        lo, hi = hm_kp.min(-2), hm_kp.max(-2)
        assert np.allclose((lo + hi) / 2, 15.5, atol=0.5)  # centred in the 32 px heatmap
        assert np.allclose((hi - lo).max(-1), 32 / 1.25, atol=1.0)  # side = 1.25 x the joints' larger extent
        # GT keeps the GT box in both; the noisy source's box differs from the GT one only in "source" mode
        assert np.array_equal(sa.heatmap_affine("gt"), sb.heatmap_affine("gt"))
        assert np.array_equal(sb.heatmap_affine(src), sb.heatmap_affine("gt"))
        assert not np.allclose(sa.heatmap_affine(src), sa.heatmap_affine("gt"))
    with pytest.raises(DwbenchError, match="crop-from"):
        build_store(seqs, tmp_path / "bad.h5", crop_from="detector", **kw)
