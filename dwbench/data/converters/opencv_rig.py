"""A researcher's camera rig from an OpenCV calibration: YAML as ``cv2.FileStorage`` writes it, or JSON.

The accepted layouts and fields are documented in ``data_specs/custom.md``. In short: one camera per top-level
map (``camera_0: {K, dist, R | rvec, t, image_size}``, the key is its name, file order is view order), or a
``cameras`` list / map of them, or one camera at the top level (named after the file). Each camera goes through
:meth:`dwbench.geometry.camera.Camera.from_opencv`; ``t`` is in ``units`` (``mm`` unless the camera or the file
says ``cm`` or ``m``).
"""

from __future__ import annotations

import json
import os
from pathlib import Path

import numpy as np

from ...errors import DwbenchError
from ...geometry.camera import UNITS_MM, Camera

#: a camera's fields -> the spellings accepted for them (OpenCV's samples write camera_matrix and
#: distortion_coefficients)
FIELDS = {
    "K": ("K", "camera_matrix", "cameraMatrix"),
    "dist": ("dist", "distortion_coefficients", "dist_coeffs", "distCoeffs", "D"),
    "R": ("R", "rotation_matrix"),
    "rvec": ("rvec",),
    "t": ("t", "tvec", "T", "translation"),
    "image_size": ("image_size",),
    "image_width": ("image_width",),
    "image_height": ("image_height",),
    "model": ("model", "dist_model", "distortion_model"),
    "units": ("units",),
    "name": ("name",),
}
#: what a calibration tool also writes beside a camera and that says nothing about its geometry
IGNORED = {"avg_reprojection_error", "reprojection_error", "rms", "calibration_time", "flags", "serial",
           "nr_of_frames", "board_width", "board_height", "square_size", "fix_aspect_ratio"}
#: ``model`` values -> Camera.from_opencv's model
MODELS = {"opencv": "opencv", "pinhole": "opencv", "rational": "opencv", "brown": "opencv", "fisheye": "fisheye"}
_SPELLING = {s: f for f, names in FIELDS.items() for s in names}


def read_rig(path: str | os.PathLike) -> list[Camera]:
    """The cameras of an OpenCV calibration file (``.yaml``/``.yml``/``.xml`` read with ``cv2.FileStorage``,
    ``.json`` with the same fields), in file order: world -> camera, t in mm, one distortion model for all (a rig
    of pinhole and Brown-Conrady cameras is stored as Brown-Conrady, zeros padded; fisheye cameras cannot share
    a store with the others).

    Raises:
        DwbenchError naming the file and the first problem (unreadable, no camera, a missing or malformed field).
    """
    path = Path(path)
    if not path.is_file():
        raise DwbenchError("calibration file not found", path)
    tree = _read_json(path) if path.suffix.lower() == ".json" else _read_filestorage(path)
    cams = [_camera(name, node, units, path) for name, node, units in _camera_nodes(tree, path)]
    names = [c.name for c in cams]
    if len(set(names)) != len(names):
        raise DwbenchError(f"camera names must be unique, got {names}", path)
    return _one_model(cams, path)


def _read_json(path: Path):
    try:
        return json.loads(path.read_text())
    except (OSError, UnicodeDecodeError) as e:
        raise DwbenchError(f"cannot read calibration file ({e})", path) from None
    except json.JSONDecodeError as e:
        raise DwbenchError(f"not valid JSON (line {e.lineno}, column {e.colno}: {e.msg})", path) from None


def _read_filestorage(path: Path):
    import cv2

    try:
        fs = cv2.FileStorage(str(path), cv2.FILE_STORAGE_READ)
    except (cv2.error, SystemError) as e:  # cv2 wraps its parse error in a SystemError
        cause = e.__cause__ if isinstance(e, SystemError) and e.__cause__ is not None else e
        msg = str(cause).strip().splitlines()[-1] if str(cause).strip() else type(cause).__name__
        raise DwbenchError(f"cv2.FileStorage cannot parse it ({msg.split('error: ')[-1]})", path) from None
    try:
        if not fs.isOpened():
            raise DwbenchError("cv2.FileStorage cannot open it (not an OpenCV YAML/XML file?)", path)
        root = fs.root()
        return _node_value(root) if not root.empty() else None
    finally:
        fs.release()


def _node_value(node):
    """A ``cv2.FileNode`` as plain Python: a matrix (``!!opencv-matrix``) as an ndarray, maps as dicts (in file
    order), sequences as lists, scalars as numbers or text."""
    if node.isMap():
        keys = list(node.keys())
        if {"rows", "cols", "data"} <= set(keys):
            return np.asarray(node.mat(), dtype=np.float64)
        return {k: _node_value(node.getNode(k)) for k in keys}
    if node.isSeq():
        return [_node_value(node.at(i)) for i in range(node.size())]
    if node.isInt() or node.isReal():
        return node.real()
    if node.isString():
        return node.string()
    return None


def _is_camera(node) -> bool:
    return isinstance(node, dict) and any(k in node for k in FIELDS["K"])


def _camera_nodes(tree, path: Path) -> list[tuple[str, dict, str]]:
    """(name, fields, units) of every camera in the file, in file order."""
    units = "mm"
    if isinstance(tree, dict):
        units = tree.get("units", "mm")
        if _is_camera(tree):
            return [(path.stem, tree, units)]
        cams = tree.get("cameras")
        if cams is None:
            out = []
            for key, node in tree.items():
                if isinstance(node, dict):
                    if not _is_camera(node):
                        raise DwbenchError(f"top-level node {key!r} is not a camera (no K / camera_matrix)", path)
                    out.append((key, node, units))
            if not out:
                raise DwbenchError("no camera in the file: expected top-level camera maps (camera_0: {K, dist, "
                                   "R or rvec, t, image_size}), a 'cameras' list, or one camera's fields", path)
            return out
        tree = cams
    if isinstance(tree, dict):
        items = list(tree.items())
    elif isinstance(tree, list):
        items = [(None, node) for node in tree]
    else:
        raise DwbenchError("no camera in the file (expected a map or a list of cameras)", path)
    out = []
    for i, (key, node) in enumerate(items):
        if not _is_camera(node):
            raise DwbenchError(f"camera {key if key is not None else i} is not a map with K / camera_matrix", path)
        name = key if key is not None else str(node.get("name", f"camera_{i}"))
        out.append((name, node, units))
    if not out:
        raise DwbenchError("the 'cameras' entry is empty", path)
    return out


def _matrix(value, shape: tuple[int, ...], what: str, path: Path) -> np.ndarray:
    try:
        a = np.asarray(value, dtype=np.float64)
    except (TypeError, ValueError):
        raise DwbenchError(f"{what} is not a numeric matrix", path) from None
    if a.size != int(np.prod(shape)):
        raise DwbenchError(f"{what} must have {int(np.prod(shape))} numbers {shape}, got shape {a.shape}", path)
    if not np.all(np.isfinite(a)):
        raise DwbenchError(f"{what} has NaN or inf values", path)
    return a.reshape(shape)


def _camera(name: str, node: dict, units, path: Path) -> Camera:
    f: dict = {}
    for key, value in node.items():
        field = _SPELLING.get(key)
        if field is None:
            if key in IGNORED:
                continue
            raise DwbenchError(f"camera {name!r}: unknown field {key!r} (accepted: "
                               f"{', '.join(n for names in FIELDS.values() for n in names)})", path)
        if field in f:
            raise DwbenchError(f"camera {name!r}: field {field!r} given twice", path)
        f[field] = value
    where = f"camera {name!r}:"
    if "t" not in f:
        raise DwbenchError(f"{where} no translation t (tvec)", path)
    if ("R" in f) == ("rvec" in f):
        raise DwbenchError(f"{where} give the rotation as R (3x3) or rvec (3), exactly one", path)
    if "image_size" in f:
        size = _matrix(f["image_size"], (2,), f"{where} image_size [width, height]", path)
    elif "image_width" in f and "image_height" in f:
        size = np.array([_matrix(f["image_width"], (1,), f"{where} image_width", path)[0],
                         _matrix(f["image_height"], (1,), f"{where} image_height", path)[0]])
    else:
        raise DwbenchError(f"{where} no image_size [width, height] (or image_width and image_height)", path)
    if np.any(size != np.round(size)) or np.any(size <= 0):
        raise DwbenchError(f"{where} image_size must be two positive whole numbers of px, got {size.tolist()}", path)
    model = str(f.get("model", "opencv")).strip().lower()
    if model not in MODELS:
        raise DwbenchError(f"{where} distortion model {f.get('model')!r} is not one of {', '.join(MODELS)}", path)
    units = str(f.get("units", units)).strip().lower()
    if units not in UNITS_MM:
        raise DwbenchError(f"{where} units must be one of {', '.join(UNITS_MM)}, got {units!r}", path)
    dist = None
    if f.get("dist") is not None:
        d = np.asarray(f["dist"], dtype=np.float64).reshape(-1) if _numeric(f["dist"]) else None
        if d is None:
            raise DwbenchError(f"{where} dist is not a list of numbers", path)
        dist = _matrix(d, (d.size,), f"{where} dist", path)
    try:
        return Camera.from_opencv(
            K=_matrix(f["K"], (3, 3), f"{where} K", path), dist=dist,
            R=_matrix(f["R"], (3, 3), f"{where} R", path) if "R" in f else None,
            rvec=_matrix(f["rvec"], (3,), f"{where} rvec", path) if "rvec" in f else None,
            t=_matrix(f["t"], (3,), f"{where} t", path), image_size=tuple(int(v) for v in size),
            name=str(f.get("name", name)), model=MODELS[model], units=units)
    except DwbenchError as e:
        raise DwbenchError(e.message, path) from None


def _numeric(value) -> bool:
    try:
        np.asarray(value, dtype=np.float64)
        return True
    except (TypeError, ValueError):
        return False


def _one_model(cams: list[Camera], path: Path) -> list[Camera]:
    """One distortion model for the whole rig (a store holds one): pinholes join Brown-Conrady cameras as zero
    coefficients, shorter Brown-Conrady vectors are padded with zeros (the absent terms are zero)."""
    models = {c.dist_model for c in cams}
    if len(models) == 1:
        if models == {"opencv"}:
            n = max(c.dist.size for c in cams)
            return [_with_dist(c, np.pad(c.dist, (0, n - c.dist.size)), "opencv") for c in cams]
        return cams
    if "fisheye" in models:
        fish = [c.name for c in cams if c.dist_model == "fisheye"]
        raise DwbenchError(f"fisheye cameras ({', '.join(fish)}) and cameras of other models in one rig: a store "
                           f"holds one distortion model; calibrate all with cv2.fisheye or none", path)
    n = max(c.dist.size for c in cams if c.dist_model == "opencv")
    return [_with_dist(c, np.pad(c.dist, (0, n - c.dist.size)) if c.dist_model == "opencv" else np.zeros(n),
                       "opencv") for c in cams]


def _with_dist(c: Camera, dist: np.ndarray, model: str) -> Camera:
    return Camera(K=c.K, R=c.R, t=c.t, dist=dist, dist_model=model, image_size=c.image_size, name=c.name)
