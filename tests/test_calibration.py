"""camera.calibration (Skeletool) reader/writer, checked against formats.md C.3 and a direct formula."""

from __future__ import annotations

import numpy as np
import pytest

from dwbench.data.converters.calibration import read_calibration, write_calibration
from dwbench.errors import DwbenchError
from dwbench.geometry.camera import Camera, project


def _random_cameras(n, rng):
    cams = []
    for i in range(n):
        q, _ = np.linalg.qr(rng.normal(size=(3, 3)))
        q *= np.sign(np.linalg.det(q))
        cams.append(Camera.from_intrinsics(1400 + 10 * i, 1410 + i, 1000 + i, 1030 - i, q, rng.normal(size=3) * 1000,
                                           image_size=(2048, 2048), name=str(i)))
    return cams


def test_synthetic_fixture_matches_formats_md(shared_dir):
    cams = read_calibration(shared_dir / "fixtures" / "synthetic" / "camera.calibration")
    assert [c.name for c in cams] == ["0", "1"]
    assert cams[0].image_size == (2048, 2048)
    # formats.md C.3: centres (0, 1000, 4000) and (4000, 1000, 0); world origin -> (1024, 1399), (1030.25, 1390)
    np.testing.assert_allclose(cams[0].centre, [0, 1000, 4000], atol=1e-9)
    np.testing.assert_allclose(cams[1].centre, [4000, 1000, 0], atol=1e-9)
    np.testing.assert_allclose(project(cams[0], np.zeros(3)), [1024, 1399], atol=1e-9)
    np.testing.assert_allclose(project(cams[1], np.zeros(3)), [1030.25, 1390], atol=1e-9)


def test_round_trip_14_cameras_and_world_to_camera_convention(tmp_path):
    rng = np.random.default_rng(0)
    cams = _random_cameras(14, rng)
    path = write_calibration(tmp_path / "camera.calibration", cams)
    back = read_calibration(path)
    assert len(back) == 14
    X = rng.normal(size=(5, 3)) * 500
    for c, b in zip(cams, back):
        np.testing.assert_allclose(b.K, c.K)
        np.testing.assert_allclose(b.R, c.R)
        np.testing.assert_allclose(b.t, c.t)
        # direct formula: X_cam = R X + t with the file's extrinsic rows
        E = np.eye(4)
        E[:3, :3], E[:3, 3] = c.R, c.t
        Xc = (E @ np.c_[X, np.ones(5)].T).T[:, :3]
        np.testing.assert_allclose(project(b, X), (Xc[:, :2] / Xc[:, 2:]) * [c.K[0, 0], c.K[1, 1]] + c.K[:2, 2])


def test_spacing_does_not_matter(tmp_path, shared_dir):
    text = (shared_dir / "fixtures" / "synthetic" / "camera.calibration").read_text()
    squeezed = "\n".join(" ".join(line.split()) for line in text.splitlines())  # no fixed columns, no trailing space
    p = tmp_path / "c.calibration"
    p.write_text(squeezed)
    a, b = read_calibration(p), read_calibration(shared_dir / "fixtures" / "synthetic" / "camera.calibration")
    for x, y in zip(a, b):
        np.testing.assert_array_equal(x.P, y.P)


@pytest.mark.parametrize("edit, message", [
    (lambda t: t.replace("Skeletool Camera Calibration File V1.0", "hello"), "not a Skeletool"),
    (lambda t: t.replace("  size        2048 2048\n", "  size        2048\n", 1), "'size' needs 2"),
    (lambda t: t.replace("1 0 0 0 0 -1 0 1000", "2 0 0 0 0 -1 0 1000", 1), "not a rotation"),
    (lambda t: t.replace("1500.0 0 1024.0", "nan 0 1024.0", 1), "NaN"),
    (lambda t: t.replace("  animated    0", "  bogus    0", 1), "unknown field"),
    (lambda t: t.replace("  radial      0", "  radial      0.1", 1), "radial"),
    (lambda t: t.splitlines()[0] + "\n", "no cameras"),
])
def test_bad_files(tmp_path, shared_dir, edit, message):
    p = tmp_path / "camera.calibration"
    p.write_text(edit((shared_dir / "fixtures" / "synthetic" / "camera.calibration").read_text()))
    with pytest.raises(DwbenchError, match=message) as e:
        read_calibration(p)
    assert str(p) in str(e.value)


def test_missing_file(tmp_path):
    with pytest.raises(DwbenchError, match="not found"):
        read_calibration(tmp_path / "nope")
