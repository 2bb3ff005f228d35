"""The compiled epipolar fusion (fusion_kernel.py, epipolar_fan.c) against today's numpy/torch pass, bit for bit:
random groups of the real S9 / S11 cameras at 32, 64 and 96 px with 2-4 views, odd sizes and sample counts, lines
that miss the other heatmap, fans that wrap around pi and fans of parallel lines; the bins against numpy's; and the
fallback (no compiler: one warning, the same maps)."""

from __future__ import annotations

import os
import shutil
import warnings

import numpy as np
import pytest
import torch

from dwbench.geometry.camera import Camera, apply_affine, crop_affine, load_h36m_cameras, project
from dwbench.methods.densewarper import fusion, fusion_kernel, kernel
from dwbench.methods.densewarper.fusion import epipolar_max, epipolar_max_per_pair, heatmap_cameras

HAS_CC = shutil.which(os.environ.get("CC", "cc")) is not None
needs_cc = pytest.mark.skipif(not HAS_CC, reason="no C compiler: the numpy/torch path runs instead")


@pytest.fixture(autouse=True)
def fresh_library(monkeypatch):
    """Each test decides for itself whether the library is on (DWBENCH_KERNEL unset) or off."""
    monkeypatch.delenv("DWBENCH_KERNEL", raising=False)
    fusion_kernel._load.cache_clear()
    yield
    fusion_kernel._load.cache_clear()


def _today(monkeypatch, fn, *args, **kwargs):
    """``fn(*args, **kwargs)`` on today's numpy/torch path (the library switched off)."""
    monkeypatch.setenv("DWBENCH_KERNEL", "off")
    fusion_kernel._load.cache_clear()
    try:
        assert fusion_kernel.status().startswith("numpy (disabled")
        return fn(*args, **kwargs)
    finally:
        monkeypatch.delenv("DWBENCH_KERNEL")
        fusion_kernel._load.cache_clear()


def _compiled(fn, *args, **kwargs):
    """``fn(*args, **kwargs)`` with the compiled pass, which must be in use (else the test would compare a path
    with itself)."""
    assert fusion_kernel.status() == "c"
    return fn(*args, **kwargs)


def _group(size, views=4, subject="S9", seed=0, maps="random", joints=17, margin=1.3, shift=0.0):
    """Heatmaps (views, joints, size, size) in crops of a subject's real cameras around a random pose (``margin``
    times its extent, moved by ``shift`` crop widths: a small crop off the pose makes lines miss it), uniform
    noise or Gaussians at the joints."""
    rng = np.random.default_rng(seed)
    cams = load_h36m_cameras(subject)
    order = rng.permutation(len(cams))[:views]
    X = rng.uniform([-400, -400, 100], [400, 400, 1700], size=(joints, 3))
    yy, xx = np.mgrid[0:size, 0:size]
    affs, hms = [], []
    for i in order:
        uv = project(cams[i], X)
        width = (uv.max(0) - uv.min(0)).max() * margin
        A = crop_affine((uv.min(0) + uv.max(0)) / 2 + shift * width, width, size)
        q = apply_affine(A, uv)
        hms.append(np.exp(-((xx - q[:, :1, None]) ** 2 + (yy - q[:, 1:, None]) ** 2) / (2 * 2.0 ** 2)))
        affs.append(A)
    h = rng.random((views, joints, size, size)) if maps == "random" else np.array(hms)
    return (torch.tensor(h, dtype=torch.float32),
            heatmap_cameras([cams[i] for i in order], np.array(affs), (size, size)))


@needs_cc
@pytest.mark.parametrize("size", [32, 64, 96])
@pytest.mark.parametrize("views", [2, 3, 4])
def test_compiled_equals_today_on_random_groups(monkeypatch, size, views):
    for seed, subject, maps in ((size + views, "S9", "random"), (size * views, "S11", "gaussian")):
        h, cams = _group(size, views, subject, seed, maps)
        want = _today(monkeypatch, epipolar_max, h, cams)
        got = _compiled(epipolar_max, h, cams)
        assert got.shape == (views, views, 17, size, size) and got.dtype == torch.float32
        assert torch.equal(got, want)
        assert got[0, 1].amax() > 0.5 and not torch.equal(got[0, 1], got[1, 0])


@needs_cc
def test_compiled_equals_per_pair_and_batches(monkeypatch):
    groups = [_group(48, 4, subj, seed) for seed, subj in ((1, "S9"), (2, "S11"), (3, "S9"))]
    h = torch.stack([g[0] for g in groups])
    cams = [g[1] for g in groups]
    want = _today(monkeypatch, epipolar_max, h, cams)
    for gpp in (None, 2, 3):
        assert torch.equal(_compiled(epipolar_max, h, cams, groups_per_pass=gpp), want)
    for b, (hb, cb) in enumerate(groups):
        assert torch.equal(want[b], epipolar_max_per_pair(hb, cb))


@needs_cc
def test_thread_count_does_not_change_the_maps():
    h, cams = _group(64, 4, "S11", 5)
    before = torch.get_num_threads()
    try:
        torch.set_num_threads(1)
        one = _compiled(epipolar_max, h, cams)
        torch.set_num_threads(3)
        assert torch.equal(epipolar_max(h, cams), one)
    finally:
        torch.set_num_threads(before)


@needs_cc
@pytest.mark.parametrize("S", [1, 7, 2 * 52 + 1, None])
def test_non_square_odd_sizes_and_sample_counts(monkeypatch, S):
    # W != H; H*W odd for the second size (the median of an odd count of line angles); S = 1 reads one sample
    rng = np.random.default_rng(7)
    cams = load_h36m_cameras("S9")
    for H, W in ((36, 52), (33, 35)):
        affs = np.stack([crop_affine(np.array([500.0, 500.0]) + rng.normal(0, 30, 2), 700.0, W) for _ in cams])
        affs[:, 1] *= H / W
        hcams = heatmap_cameras(cams, affs, (W, H))
        h = torch.rand(4, 5, H, W, generator=torch.Generator().manual_seed(H))
        want = _today(monkeypatch, epipolar_max, h, hcams, n_samples=S)
        assert torch.equal(_compiled(epipolar_max, h, hcams, n_samples=S), want)


@needs_cc
def test_lines_that_miss_the_image(monkeypatch):
    # small crops beside the pose: many epipolar lines of one view pass beside the other view's crop (their
    # maximum is 0); the maps still agree with today's, zeros included
    h, cams = _group(32, 4, "S9", 11, "random", margin=0.4, shift=0.6)
    H = W = 32
    pairs = [(v, u) for v in range(4) for u in range(4) if u != v]
    bin_lines, _, _ = fusion.line_fans([cams[v] for v, _ in pairs], [cams[u] for _, u in pairs], H, W)
    ok = fusion._clip_lines(bin_lines, H, W)[0]
    assert 0 < (~ok).sum() < len(ok)
    want = _today(monkeypatch, epipolar_max, h, cams)
    got = _compiled(epipolar_max, h, cams)
    assert torch.equal(got, want)
    off = got[~torch.eye(4, dtype=torch.bool)]
    assert (off == 0).any() and (off > 0.5).any()     # h > 0 everywhere: a 0 is a line that misses


def _facing_cameras(size):
    """Two cameras looking at each other: the epipole lies inside the heatmap, the fan's angles wrap around pi."""
    K = [[30.0, 0, size / 2 - 0.3], [0, 30.0, size / 2 + 0.2], [0, 0, 1]]
    a = Camera(K=K, R=np.eye(3), t=[0, 0, 0], image_size=(size, size))
    c, s = np.cos(np.pi - 0.1), np.sin(np.pi - 0.1)
    R = np.array([[c, 0, -s], [0, 1, 0], [s, 0, c]])
    return a, Camera.from_centre(K=K, R=R, centre=[150.0, 40.0, 3000.0], image_size=(size, size))


@needs_cc
def test_wrapping_fans_and_parallel_lines(monkeypatch):
    # a facing pair (angles wrap around pi), a side-by-side pair (epipole at infinity: the numpy fan) and an
    # ordinary camera in one group
    size = 40
    a, b = _facing_cameras(size)
    K = [[40.0, 0, 19.5], [0, 40.0, 19.5], [0, 0, 1]]
    side = Camera(K=K, R=np.eye(3), t=[-100.0, 0, 0], image_size=(size, size))
    cams = [a, b, side]
    h = torch.rand(3, 4, size, size, generator=torch.Generator().manual_seed(3))
    want = _today(monkeypatch, epipolar_max, h, cams)
    assert torch.equal(_compiled(epipolar_max, h, cams), want)
    assert torch.equal(want, epipolar_max_per_pair(h, cams))


@needs_cc
def test_bins_equal_numpy_bins():
    rng = np.random.default_rng(0)
    n = 1155                                                        # odd: the middle value is the median
    psi = np.stack([rng.uniform(-np.pi, np.pi, n),                  # angles on both sides of pi: many wrap
                    rng.uniform(0.3, 0.31, n),                      # a narrow fan
                    np.repeat(rng.uniform(-1, 1, 5), 231),           # few distinct values, many equal
                    np.full(n, 0.7),                                # all equal
                    np.r_[np.full(n - 1, -3.1), 3.1],               # one value across the wrap
                    rng.normal(0, 1e-9, n) + 2.0])                  # a range the histogram barely cuts
    dpsi = rng.uniform(1e-3, 1e-2, len(psi))
    for rows in (psi, psi[:, :-1]):                                 # odd and even counts
        rows = np.ascontiguousarray(rows)
        got = _compiled(fusion_kernel.bin_angles, rows, dpsi)
        want = fusion._bin_angles(rows, dpsi)
        for g, w in zip(got, want):
            assert g.dtype == w.dtype and np.array_equal(g, w)
    bad = psi.copy()
    bad[1, 3] = np.nan
    assert fusion_kernel.bin_angles(bad, dpsi) is None              # left to numpy
    assert fusion_kernel.bin_angles(psi[:1].copy(), np.array([1e-12])) is None     # 6e12 bins: left to numpy


@needs_cc
def test_nan_heatmaps_take_todays_path(monkeypatch):
    h, cams = _group(32, 3, "S9", 4)
    h[1, 2, 5, 7] = float("nan")
    want = _today(monkeypatch, epipolar_max, h, cams)
    got = _compiled(epipolar_max, h, cams)
    assert torch.isnan(got).any()
    assert torch.equal(torch.isnan(got), torch.isnan(want))
    assert torch.equal(got.nan_to_num(-1.0), want.nan_to_num(-1.0))


@needs_cc
def test_coincident_camera_centres_fail_as_today(monkeypatch):
    # two cameras rotated about one centre have no epipolar geometry; the numpy prefix the two paths share
    # fails on them (SVD of a NaN fundamental matrix), the compiled pass changes nothing about that
    K = [[30.0, 0, 15.5], [0, 30.0, 15.5], [0, 0, 1]]
    c, s = np.cos(0.3), np.sin(0.3)
    a = Camera(K=K, R=np.eye(3), t=[0, 0, 0], image_size=(32, 32))
    b = Camera(K=K, R=np.array([[c, 0, -s], [0, 1, 0], [s, 0, c]]), t=[0, 0, 0], image_size=(32, 32))
    h = torch.rand(2, 3, 32, 32)
    with warnings.catch_warnings():
        warnings.simplefilter("ignore", RuntimeWarning)
        with pytest.raises(np.linalg.LinAlgError):
            _today(monkeypatch, epipolar_max, h, [a, b])
        with pytest.raises(np.linalg.LinAlgError):
            _compiled(epipolar_max, h, [a, b])


def test_gradient_and_other_dtypes_take_todays_path():
    h, cams = _group(16, 2, "S9", 6)
    assert not fusion_kernel.usable(h.double()) and not fusion_kernel.usable(h.clone().requires_grad_(True))
    with torch.no_grad():
        assert fusion_kernel.usable(h.clone().requires_grad_(True)) == (fusion_kernel.status() == "c")
    hg = h.clone().requires_grad_(True)
    E = epipolar_max(hg, cams)
    E[0, 1].sum().backward()
    assert torch.equal(E.detach(), epipolar_max(h, cams)) and hg.grad[1].sum() > 0
    assert torch.equal(epipolar_max(h.double(), cams).float(), epipolar_max(h, cams))


@needs_cc
def test_no_compiler_warns_once_and_gives_the_same_maps(monkeypatch, tmp_path, capsys):
    h, cams = _group(32, 3, "S11", 8)
    want = _compiled(epipolar_max, h, cams)
    capsys.readouterr()
    monkeypatch.setenv("CC", str(tmp_path / "nonexistent-cc"))
    monkeypatch.setenv("DWBENCH_KERNEL_CACHE", str(tmp_path / "cache"))
    fusion_kernel._load.cache_clear()
    kernel._warn_once.cache_clear()
    try:
        assert fusion_kernel.status().startswith("numpy (could not build epipolar_fan.c: no C compiler")
        for _ in range(2):
            assert torch.equal(epipolar_max(h, cams), want)
        lines = capsys.readouterr().err.strip().splitlines()
        assert len(lines) == 1, lines
        assert lines[0].startswith("dwbench: warning: compiled epipolar fusion unavailable (could not build "
                                   "epipolar_fan.c: no C compiler") and "numpy/torch path" in lines[0]
    finally:
        monkeypatch.undo()
        fusion_kernel._load.cache_clear()
        kernel._warn_once.cache_clear()


def test_switched_off_does_not_warn(monkeypatch, capsys):
    kernel._warn_once.cache_clear()
    h, cams = _group(16, 2, "S9", 9)
    E = _today(monkeypatch, epipolar_max, h, cams)
    assert E.shape == (2, 2, 17, 16, 16) and capsys.readouterr().err == ""


@needs_cc
def test_library_is_cached_and_verified_like_the_warp(monkeypatch, tmp_path):
    # the warp kernel's cache: its own name and key (its own flags), a SHA-256 sidecar, a damaged copy rebuilt
    monkeypatch.setenv("DWBENCH_KERNEL_CACHE", str(tmp_path))
    cc = os.environ.get("CC", "cc")
    lib = kernel._library(cc, fusion_kernel.SOURCE, fusion_kernel.FLAGS)
    assert lib.parent == tmp_path and lib.name.startswith("epipolar_fan-") and kernel._verified(lib)
    key = lib.name[len("epipolar_fan-"):-len(".so")]
    cid = kernel._compiler_id(cc)
    source = fusion_kernel.SOURCE.read_bytes()
    assert key == kernel._cache_key(source, cc, cid, fusion_kernel.FLAGS) != kernel._cache_key(source, cc, cid)
    assert "-ffp-contract=off" in fusion_kernel.FLAGS and "-ffast-math" not in fusion_kernel.FLAGS
    good = lib.read_bytes()
    lib.write_bytes(good[: len(good) // 2])                         # an interrupted copy
    assert not kernel._verified(lib)
    assert kernel._library(cc, fusion_kernel.SOURCE, fusion_kernel.FLAGS) == lib and kernel._verified(lib)
    assert lib.stat().st_size > 0
