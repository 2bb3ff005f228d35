"""MPI-INF-3DHP ``camera.calibration`` (Skeletool format, formats.md C.3).

A header line, then per camera the lines ``name``, ``sensor``, ``size W H``, ``animated``, ``intrinsic``
(16 numbers, 4x4 row-major, px), ``extrinsic`` (16 numbers, 4x4 row-major ``[R | t]``, **world -> camera**,
t in mm: ``X_cam = R X + t``) and ``radial`` (0: no distortion). Lines are parsed by their label and
``split()`` (not mmpose's fixed columns, which truncated ``h`` to 204 in its fixtures), so any camera count
and spacing work.
"""

from __future__ import annotations

from pathlib import Path
from typing import cast

import numpy as np

from ...errors import DwbenchError
from ...geometry.camera import Camera

HEADER = "Skeletool Camera Calibration File V1.0"
_FIELDS = ("sensor", "size", "animated", "intrinsic", "extrinsic", "radial")


def read_calibration(path: str | Path) -> list[Camera]:
    """All cameras of a ``camera.calibration`` file, in file order (names = the file's camera names)."""
    path = Path(path)
    if not path.is_file():
        raise DwbenchError("file not found", path)
    try:
        lines = [ln.split() for ln in path.read_text().splitlines() if ln.strip()]
    except (OSError, UnicodeDecodeError) as e:
        raise DwbenchError(f"cannot read calibration file ({e})", path) from None
    if not lines or "Calibration" not in " ".join(lines[0]):
        raise DwbenchError("not a Skeletool camera.calibration file (no header line)", path)
    cams: list[dict] = []
    for n, tok in enumerate(lines[1:], start=2):
        label, vals = tok[0], tok[1:]
        if label == "name":
            cams.append({"name": " ".join(vals)})
        elif label in _FIELDS:
            if not cams:
                raise DwbenchError(f"line {n}: {label!r} before the first 'name' line", path)
            try:
                cams[-1][label] = [float(v) for v in vals]
            except ValueError:
                raise DwbenchError(f"line {n}: {label!r} values are not numbers", path) from None
        else:
            raise DwbenchError(f"line {n}: unknown field {label!r}", path)
    if not cams:
        raise DwbenchError("no cameras in calibration file", path)
    out = []
    for c in cams:
        for need, count in (("size", 2), ("intrinsic", 16), ("extrinsic", 16)):
            if len(c.get(need, [])) != count:
                raise DwbenchError(f"camera {c['name']}: {need!r} needs {count} numbers, "
                                   f"got {len(c.get(need, []))}", path)
        if any(abs(v) > 0 for v in c.get("radial", [0.0])):
            raise DwbenchError(f"camera {c['name']}: non-zero 'radial' distortion is not supported", path)
        K4 = np.array(c["intrinsic"]).reshape(4, 4)
        E = np.array(c["extrinsic"]).reshape(4, 4)
        try:
            size = cast("tuple[int, int]", tuple(int(v) for v in c["size"]))     # 2 numbers: checked above
            out.append(Camera(K=K4[:3, :3], R=E[:3, :3], t=E[:3, 3], image_size=size, name=c["name"]))
        except DwbenchError as e:
            raise DwbenchError(e.message, path) from None
    return out


def write_calibration(path: str | Path, cameras: list[Camera], sensor_mm: tuple[float, float] = (10.0, 10.0)) -> Path:
    """Write ``cameras`` (pinhole; distortion is dropped) in the Skeletool format, with the original's
    column layout and trailing spaces."""
    path = Path(path)
    rows = [HEADER]
    for i, c in enumerate(cameras):
        K4 = np.eye(4)
        K4[:3, :3] = c.K
        E = np.eye(4)
        E[:3, :3], E[:3, 3] = c.R, c.t
        rows += [f"{'name':<14}{c.name or i}", f"  {'sensor':<12}{sensor_mm[0]:g} {sensor_mm[1]:g}",
                 f"  {'size':<12}{c.image_size[0]} {c.image_size[1]}", f"  {'animated':<12}0",
                 f"  {'intrinsic':<12}" + " ".join(repr(float(v)) for v in K4.ravel()) + " ",
                 f"  {'extrinsic':<12}" + " ".join(repr(float(v)) for v in E.ravel()) + " ",
                 f"  {'radial':<12}0"]
    path.write_text("\n".join(rows) + "\n")
    return path
