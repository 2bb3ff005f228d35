"""The one camera model of dwbench.

A :class:`Camera` is a pinhole camera with an optional lens distortion and an image size.
Conventions (used everywhere in dwbench):

* world frame: millimetres; camera frame: millimetres, x right, y down, z forward;
* extrinsics are world -> camera: ``X_cam = R @ X_world + t`` (Hartley & Zisserman), so the
  camera centre is ``C = -R.T @ t``; Human3.6M's "translation" is C, use :meth:`Camera.from_centre`;
* image coordinates are pixels with pixel centres at integers, ``u`` right, ``v`` down;
* distortion acts on normalised coordinates ``(x, y) = (X/Z, Y/Z)`` *before* the intrinsics, so a
  crop/resize affine ``A`` (image px -> heatmap px) composes as ``K' = A @ K`` (:meth:`Camera.with_affine`).

Distortion models (``dist_model``), each with its coefficients in its own native order:

``"h36m"``
    The original Human3.6M model (reproduces the dataset's 2D to ~3e-5 px).
    ``dist = [k1, k2, k3, a, b]`` with ``[a, b]`` VideoPose3D's ``tangential_distortion``
    (the *reverse* of metadata.xml / H36M-Toolbox / mmpose ``p``)::

        r2 = x^2 + y^2;  radial = 1 + k1 r2 + k2 r2^2 + k3 r2^3;  tan = a x + b y
        x_d = x (radial + tan) + a r2;   y_d = y (radial + tan) + b r2

``"opencv"``
    OpenCV's Brown-Conrady model, ``dist = [k1, k2, p1, p2, k3]`` (``cv2.projectPoints`` order), or with the
    rational terms ``[k1, k2, p1, p2, k3, k4, k5, k6]`` (``CALIB_RATIONAL_MODEL``) and the thin-prism terms
    ``[..., k6, s1, s2, s3, s4]`` (12 coefficients); 4 coefficients ``[k1, k2, p1, p2]`` are read as k3 = 0.
    Absent terms are zero::

        radial = (1 + k1 r2 + k2 r2^2 + k3 r2^3) / (1 + k4 r2 + k5 r2^2 + k6 r2^3)
        x_d = x radial + 2 p1 x y + p2 (r2 + 2 x^2) + s1 r2 + s2 r2^2
        y_d = y radial + p1 (r2 + 2 y^2) + 2 p2 x y + s3 r2 + s4 r2^2

``"fisheye"``
    OpenCV's fisheye (equidistant, Kannala-Brandt) model of ``cv2.fisheye``, ``dist = [k1, k2, k3, k4]``::

        r = sqrt(x^2 + y^2);  theta = atan(r);  theta_d = theta (1 + k1 theta^2 + k2 theta^4 + k3 theta^6 + k4 theta^8)
        x_d = x theta_d / r;  y_d = y theta_d / r

``"none"``
    Pinhole.
"""

from __future__ import annotations

import json
from dataclasses import dataclass, field
from functools import lru_cache
from importlib import resources
from pathlib import Path

import numpy as np

from ..errors import DwbenchError

DIST_MODELS = ("none", "h36m", "opencv", "fisheye")
#: how many coefficients each model takes (``"opencv"``'s 4 are padded to 5 on construction)
DIST_LENGTHS = {"none": (5,), "h36m": (5,), "opencv": (5, 8, 12), "fisheye": (4,)}


def _as3x3(affine: np.ndarray) -> np.ndarray:
    affine = np.asarray(affine, dtype=np.float64)
    if affine.shape == (3, 3):
        return affine
    if affine.shape == (2, 3):
        return np.vstack([affine, [0.0, 0.0, 1.0]])
    raise DwbenchError(f"affine must be (2, 3) or (3, 3), got {affine.shape}")


def rotation_error(R: np.ndarray) -> float:
    """How far ``R`` (3, 3) is from a proper rotation: max of ``|R R^T - I|`` and ``|det R - 1|``."""
    R = np.asarray(R, dtype=np.float64)
    return float(max(np.abs(R @ R.T - np.eye(3)).max(), abs(np.linalg.det(R) - 1.0)))


@dataclass(frozen=True, eq=False)
class Camera:
    """A calibrated camera.

    Attributes:
        K: (3, 3) intrinsics, pixels. Usually ``[[fx, s, cx], [0, fy, cy], [0, 0, 1]]``; after a
            crop affine it is any matrix with last row ``[0, 0, 1]``.
        R: (3, 3) world -> camera rotation.
        t: (3,) world -> camera translation, mm (``X_cam = R X_world + t``).
        dist: distortion coefficients in ``dist_model``'s native order (see module doc): (5,) for ``"none"`` and
            ``"h36m"``, (5,), (8,) or (12,) for ``"opencv"``, (4,) for ``"fisheye"``.
        dist_model: ``"none"``, ``"h36m"``, ``"opencv"`` or ``"fisheye"``.
        image_size: ``(width, height)`` in pixels of the image this camera produces.
        name: identifier (e.g. the Human3.6M camera id ``"54138969"``).
    """

    K: np.ndarray
    R: np.ndarray
    t: np.ndarray
    dist: np.ndarray = field(default_factory=lambda: np.zeros(5))
    dist_model: str = "none"
    image_size: tuple[int, int] = (1000, 1000)
    name: str = ""

    def __post_init__(self):
        K = np.asarray(self.K, dtype=np.float64)
        R = np.asarray(self.R, dtype=np.float64)
        t = np.asarray(self.t, dtype=np.float64).reshape(-1)
        if K.shape != (3, 3) or R.shape != (3, 3) or t.shape != (3,):
            raise DwbenchError(f"camera {self.name!r}: K and R must be (3, 3) and t (3,), "
                               f"got {K.shape}, {R.shape}, {t.shape}")
        if self.dist_model not in DIST_MODELS:
            raise DwbenchError(f"camera {self.name!r}: unknown distortion model {self.dist_model!r} "
                               f"(known: {', '.join(DIST_MODELS)})")
        lengths = DIST_LENGTHS[self.dist_model]
        dist = np.zeros(lengths[0]) if self.dist is None else np.asarray(self.dist, dtype=np.float64).reshape(-1)
        if self.dist_model == "opencv" and dist.shape == (4,):
            dist = np.append(dist, 0.0)  # OpenCV reads [k1, k2, p1, p2] as k3 = 0
        if dist.shape[0] not in lengths:
            raise DwbenchError(f"camera {self.name!r}: dist must have {' or '.join(map(str, lengths))} coefficients "
                               f"for distortion model {self.dist_model!r}, got {dist.shape[0]}")
        for what, arr in (("K", K), ("R", R), ("t", t), ("dist", dist)):
            if not np.all(np.isfinite(arr)):
                raise DwbenchError(f"camera {self.name!r}: {what} has NaN or inf values")
        if rotation_error(R) > 1e-4:
            raise DwbenchError(f"camera {self.name!r}: R is not a rotation matrix "
                               f"(|RR^T - I|, |det - 1| up to {rotation_error(R):.3g})")
        if abs(np.linalg.det(K)) < 1e-9 or abs(K[2, 2] - 1) > 1e-9 or np.any(np.abs(K[2, :2]) > 1e-9):
            raise DwbenchError(f"camera {self.name!r}: K is singular or its last row is not [0, 0, 1]")
        w, h = (int(v) for v in self.image_size)
        if w <= 0 or h <= 0:
            raise DwbenchError(f"camera {self.name!r}: image size must be positive, got {self.image_size}")
        object.__setattr__(self, "K", K)
        object.__setattr__(self, "R", R)
        object.__setattr__(self, "t", t)
        object.__setattr__(self, "dist", dist)
        object.__setattr__(self, "image_size", (w, h))

    # -- construction -------------------------------------------------------------------------
    @classmethod
    def from_centre(cls, K, R, centre, **kwargs) -> "Camera":
        """Camera from world -> camera rotation ``R`` (3, 3) and camera centre (3,) in world mm."""
        R = np.asarray(R, dtype=np.float64)
        return cls(K=K, R=R, t=-R @ np.asarray(centre, dtype=np.float64).reshape(3), **kwargs)

    @classmethod
    def from_intrinsics(cls, fx, fy, cx, cy, R, t, **kwargs) -> "Camera":
        """Camera from focal lengths and principal point (pixels), ``R`` (3, 3) and ``t`` (3,) mm."""
        K = np.array([[fx, 0.0, cx], [0.0, fy, cy], [0.0, 0.0, 1.0]])
        return cls(K=K, R=R, t=t, **kwargs)

    @classmethod
    def from_opencv(cls, K, dist=None, R=None, rvec=None, t=None, image_size=(1000, 1000), name: str = "",
                    model: str = "opencv", units: str = "mm") -> "Camera":
        """Camera from an OpenCV calibration (``cv2.calibrateCamera`` / ``cv2.stereoCalibrate`` /
        ``cv2.fisheye.calibrate`` outputs).

        Args:
            K: (3, 3) camera matrix, px.
            dist: distortion coefficients in OpenCV's order: ``model="opencv"``: 4, 5, 8 or 12 numbers
                (``[k1, k2, p1, p2[, k3[, k4, k5, k6[, s1, s2, s3, s4]]]]``); ``model="fisheye"``: 4
                (``[k1, k2, k3, k4]``). None (or all zeros) with ``"opencv"`` is a pinhole; the 14-coefficient
                tilted model is refused. A skewed ``K`` (``K[0, 1] != 0``) is ``cv2.fisheye``'s ``alpha * fx``.
            R: (3, 3) world -> camera rotation; or give ``rvec`` (3,) (Rodrigues vector, as ``cv2.solvePnP``
                returns), not both.
            t: (3,) world -> camera translation (``X_cam = R X_world + t``) in ``units``.
            image_size: ``(width, height)`` px.
            name: camera name.
            model: ``"opencv"`` (``cv2.projectPoints``) or ``"fisheye"`` (``cv2.fisheye.projectPoints``).
            units: the unit of ``t`` and of the world frame: ``"mm"``, ``"cm"`` or ``"m"`` (converted to mm).
        """
        if model not in ("opencv", "fisheye"):
            raise DwbenchError(f"camera {name!r}: OpenCV distortion model must be opencv or fisheye, got {model!r}")
        if (R is None) == (rvec is None):
            raise DwbenchError(f"camera {name!r}: give the rotation as R (3x3) or rvec (3), exactly one of them")
        if t is None:
            raise DwbenchError(f"camera {name!r}: no translation t")
        if units not in UNITS_MM:
            raise DwbenchError(f"camera {name!r}: units must be one of {', '.join(UNITS_MM)}, got {units!r}")
        if rvec is not None:
            R = rodrigues(rvec)
        coeffs = np.zeros(4 if model == "fisheye" else 5) if dist is None else \
            np.asarray(dist, dtype=np.float64).reshape(-1)
        kept: np.ndarray | None = coeffs
        if model == "opencv" and coeffs.size and not np.any(coeffs):
            model, kept = "none", None  # all-zero Brown-Conrady terms are a pinhole (a zero fisheye is not)
        t_mm = np.asarray(t, dtype=np.float64).reshape(-1) * UNITS_MM[units]
        return cls(K=K, R=R, t=t_mm, dist=kept,  # type: ignore[arg-type]  # None: __post_init__ fills zeros
                   dist_model=model, image_size=tuple(image_size), name=name)

    # -- derived ------------------------------------------------------------------------------
    @property
    def centre(self) -> np.ndarray:
        """(3,) camera centre in world mm."""
        return -self.R.T @ self.t

    @property
    def P(self) -> np.ndarray:
        """(3, 4) pinhole projection matrix ``K [R | t]`` (world mm -> pixels, no distortion)."""
        return self.K @ np.hstack([self.R, self.t[:, None]])

    def with_affine(self, affine: np.ndarray, image_size: tuple[int, int] | None = None) -> "Camera":
        """The same camera seen through an image-space affine (e.g. crop + resize to a heatmap).

        Args:
            affine: (2, 3) or (3, 3) map from this camera's pixels to the new pixels.
            image_size: ``(width, height)`` of the new image (default: unchanged).
        """
        A = _as3x3(affine)
        return Camera(K=A @ self.K, R=self.R, t=self.t, dist=self.dist, dist_model=self.dist_model,
                      image_size=image_size or self.image_size, name=self.name)

    def without_distortion(self) -> "Camera":
        """The pinhole part of this camera."""
        return Camera(K=self.K, R=self.R, t=self.t, image_size=self.image_size, name=self.name)

    # -- serialisation ------------------------------------------------------------------------
    def to_dict(self) -> dict:
        return {"K": self.K.tolist(), "R": self.R.tolist(), "t": self.t.tolist(), "dist": self.dist.tolist(),
                "dist_model": self.dist_model, "image_size": list(self.image_size), "name": self.name}

    @classmethod
    def from_dict(cls, d: dict) -> "Camera":
        return cls(K=d["K"], R=d["R"], t=d["t"],
                   dist=d.get("dist"),  # type: ignore[arg-type]  # None: __post_init__ fills zeros
                   dist_model=d.get("dist_model", "none"),
                   image_size=tuple(d.get("image_size", (1000, 1000))), name=d.get("name", ""))

    def __repr__(self) -> str:
        fx, fy = self.K[0, 0], self.K[1, 1]
        return (f"Camera({self.name!r}, f=({fx:.1f}, {fy:.1f}), centre_mm={np.round(self.centre, 1).tolist()}, "
                f"dist={self.dist_model}, size={self.image_size})")


#: millimetres per unit of a calibration's translations
UNITS_MM = {"mm": 1.0, "cm": 10.0, "m": 1000.0}


# -- pure functions ---------------------------------------------------------------------------

def rodrigues(rvec) -> np.ndarray:
    """Rotation matrix (3, 3) of a Rodrigues vector ``rvec`` (3,) (axis times angle in radians, OpenCV's)."""
    r = np.asarray(rvec, dtype=np.float64).reshape(-1)
    if r.shape != (3,) or not np.all(np.isfinite(r)):
        raise DwbenchError(f"rvec must be 3 finite numbers, got {np.asarray(rvec).tolist()}")
    theta = float(np.linalg.norm(r))
    if theta < 1e-12:
        return np.eye(3)
    k = r / theta
    Kx = np.array([[0.0, -k[2], k[1]], [k[2], 0.0, -k[0]], [-k[1], k[0], 0.0]])
    return np.eye(3) + np.sin(theta) * Kx + (1 - np.cos(theta)) * (Kx @ Kx)


def world_to_camera(X: np.ndarray, R: np.ndarray, t: np.ndarray) -> np.ndarray:
    """World -> camera frame. ``X`` (..., 3) mm, ``R`` (3, 3), ``t`` (3,) -> (..., 3) mm."""
    return np.asarray(X) @ np.asarray(R).T + np.asarray(t)


def camera_to_world(X: np.ndarray, R: np.ndarray, t: np.ndarray) -> np.ndarray:
    """Camera -> world frame. ``X`` (..., 3) mm -> (..., 3) mm."""
    return (np.asarray(X) - np.asarray(t)) @ np.asarray(R)


def distort(xy: np.ndarray, dist: np.ndarray, model: str) -> np.ndarray:
    """Apply lens distortion to normalised coordinates ``xy`` (..., 2) -> (..., 2)."""
    if model == "none":
        return np.asarray(xy, dtype=np.float64)
    xy = np.asarray(xy, dtype=np.float64)
    x, y = xy[..., 0], xy[..., 1]
    r2 = x * x + y * y
    if model == "h36m":
        k1, k2, k3, a, b = dist
        radial = 1 + k1 * r2 + k2 * r2 ** 2 + k3 * r2 ** 3
        tan = a * x + b * y
        xd = x * (radial + tan) + a * r2
        yd = y * (radial + tan) + b * r2
    elif model == "opencv":
        c = np.zeros(12)
        c[:len(dist)] = dist
        k1, k2, p1, p2, k3, k4, k5, k6, s1, s2, s3, s4 = c
        radial = (1 + k1 * r2 + k2 * r2 ** 2 + k3 * r2 ** 3) / (1 + k4 * r2 + k5 * r2 ** 2 + k6 * r2 ** 3)
        xd = x * radial + 2 * p1 * x * y + p2 * (r2 + 2 * x * x) + s1 * r2 + s2 * r2 ** 2
        yd = y * radial + p1 * (r2 + 2 * y * y) + 2 * p2 * x * y + s3 * r2 + s4 * r2 ** 2
    elif model == "fisheye":
        k1, k2, k3, k4 = dist
        r = np.sqrt(r2)
        theta = np.arctan(r)
        t2 = theta * theta
        theta_d = theta * (1 + k1 * t2 + k2 * t2 ** 2 + k3 * t2 ** 3 + k4 * t2 ** 4)
        # theta_d / r -> 1 at the optical axis
        scale = np.where(r > 1e-12, theta_d / np.where(r > 1e-12, r, 1.0), 1.0)
        xd, yd = x * scale, y * scale
    else:
        raise DwbenchError(f"unknown distortion model {model!r}")
    return np.stack([xd, yd], axis=-1)


def undistort_normalized(xy_d: np.ndarray, dist: np.ndarray, model: str, iterations: int = 20) -> np.ndarray:
    """Invert :func:`distort` by fixed-point iteration with a Newton polish.

    ``xy_d`` (..., 2) distorted normalised coordinates -> (..., 2) undistorted.
    """
    xy_d = np.asarray(xy_d, dtype=np.float64)
    if model == "none":
        return xy_d.copy()
    xy = xy_d.copy()
    eps = 1e-7
    for _ in range(iterations):
        # Newton step with a numerical 2x2 Jacobian: converges in a few steps for realistic lenses.
        f = distort(xy, dist, model) - xy_d
        jx = (distort(xy + [eps, 0.0], dist, model) - distort(xy - [eps, 0.0], dist, model)) / (2 * eps)
        jy = (distort(xy + [0.0, eps], dist, model) - distort(xy - [0.0, eps], dist, model)) / (2 * eps)
        a, c = jx[..., 0], jx[..., 1]
        b, d = jy[..., 0], jy[..., 1]
        det = a * d - b * c
        det = np.where(np.abs(det) < 1e-12, 1e-12, det)
        dx = (d * f[..., 0] - b * f[..., 1]) / det
        dy = (-c * f[..., 0] + a * f[..., 1]) / det
        xy = xy - np.stack([dx, dy], axis=-1)
        if np.nanmax(np.abs(f), initial=0.0) < 1e-14:
            break
    return xy


def project(camera: Camera, X_world: np.ndarray, distortion: bool = True) -> np.ndarray:
    """Project world points (..., 3) mm to pixels (..., 2), with the camera's distortion."""
    Xc = world_to_camera(X_world, camera.R, camera.t)
    xy = Xc[..., :2] / Xc[..., 2:3]
    if distortion:
        xy = distort(xy, camera.dist, camera.dist_model)
    return xy @ camera.K[:2, :2].T + camera.K[:2, 2]


def pixels_to_normalized(camera: Camera, uv: np.ndarray) -> np.ndarray:
    """Pixels (..., 2) -> distorted normalised coordinates (..., 2) (inverse of the intrinsics only)."""
    Kinv = np.linalg.inv(camera.K)
    uv = np.asarray(uv, dtype=np.float64)
    return uv @ Kinv[:2, :2].T + Kinv[:2, 2]


def undistort_points(camera: Camera, uv: np.ndarray, iterations: int = 20) -> np.ndarray:
    """Remove lens distortion from pixel points (..., 2): returns the pinhole pixels (..., 2) of the
    same rays, so that ``camera.P`` applies to them."""
    if camera.dist_model == "none":
        return np.asarray(uv, dtype=np.float64).copy()
    xy = undistort_normalized(pixels_to_normalized(camera, uv), camera.dist, camera.dist_model, iterations)
    return xy @ camera.K[:2, :2].T + camera.K[:2, 2]


def pixel_rays(camera: Camera, uv: np.ndarray, iterations: int = 20) -> np.ndarray:
    """The rays through pixels of the (distorted) image: ``uv`` (..., 2) px -> undistorted normalised ``(x, y)``
    (..., 2), so that the camera-frame ray of each pixel is ``t * (x, y, 1)``, t > 0 its depth in mm (the world
    ray: origin ``camera.centre``, direction ``camera.R.T @ (x, y, 1)``). Inverts :func:`project`."""
    return undistort_normalized(pixels_to_normalized(camera, uv), camera.dist, camera.dist_model, iterations)


def crop_affine(centre_px: np.ndarray, size_px: np.ndarray | float, out_size: int) -> np.ndarray:
    """Affine (..., 2, 3) mapping a square box (centre (..., 2), side (...,) px) onto ``out_size`` px.

    The box's top-left corner ``centre - side/2`` goes to ``-0.5`` and its bottom-right to
    ``out_size - 0.5`` (pixel-centre convention), so that box pixel edges map to output pixel edges.
    """
    centre_px = np.asarray(centre_px, dtype=np.float64)
    side = np.asarray(size_px, dtype=np.float64)
    s = out_size / side
    A = np.zeros(centre_px.shape[:-1] + (2, 3))
    A[..., 0, 0] = s
    A[..., 1, 1] = s
    A[..., 0, 2] = (out_size - 1) / 2.0 - s * centre_px[..., 0]
    A[..., 1, 2] = (out_size - 1) / 2.0 - s * centre_px[..., 1]
    return A


def apply_affine(A: np.ndarray, uv: np.ndarray) -> np.ndarray:
    """Apply affines ``A`` (..., 2, 3) to points ``uv`` (..., N, 2) -> (..., N, 2)."""
    A = np.asarray(A)
    return np.einsum("...ij,...nj->...ni", A[..., :2], uv) + A[..., None, :, 2]


def invert_affine(A: np.ndarray) -> np.ndarray:
    """Inverse of affines (..., 2, 3) -> (..., 2, 3)."""
    A = np.asarray(A, dtype=np.float64)
    L = np.linalg.inv(A[..., :2])
    return np.concatenate([L, -(L @ A[..., 2:])], axis=-1)


# -- the real Human3.6M cameras ---------------------------------------------------------------

def _quat_to_matrix(q) -> np.ndarray:
    q = np.asarray(q, dtype=np.float64)
    w, x, y, z = q / np.linalg.norm(q)
    return np.array([[1 - 2 * (y * y + z * z), 2 * (x * y - w * z), 2 * (x * z + w * y)],
                     [2 * (x * y + w * z), 1 - 2 * (x * x + z * z), 2 * (y * z - w * x)],
                     [2 * (x * z - w * y), 2 * (y * z + w * x), 1 - 2 * (x * x + y * y)]])


def data_specs_dir() -> Path:
    """The folder of dataset facts shipped with dwbench (``data_specs/``)."""
    return Path(str(resources.files("dwbench") / "resources" / "data_specs"))


@lru_cache(maxsize=4)
def _h36m_camera_file(path: str | None) -> dict:
    p = Path(path) if path else data_specs_dir() / "h36m_cameras.json"
    try:
        return json.loads(p.read_text())
    except (OSError, json.JSONDecodeError) as e:
        raise DwbenchError(f"cannot read Human3.6M cameras: {e}", p) from None


def load_h36m_cameras(subject: str, path: str | None = None) -> list[Camera]:
    """The four real Human3.6M cameras of ``subject`` (e.g. ``"S9"``), in the standard order
    54138969, 55011271, 58860488, 60457274, with the original Human3.6M distortion model."""
    spec = _h36m_camera_file(path)
    if subject not in spec["extrinsics"]:
        raise DwbenchError(f"no Human3.6M cameras for subject {subject!r} "
                           f"(known: {', '.join(spec['extrinsics'])})")
    cams = []
    for ext in sorted(spec["extrinsics"][subject], key=lambda e: e["index"]):
        intr = spec["intrinsics"][ext["camera_id"]]
        fx, fy = intr["focal_length_px"]
        cx, cy = intr["center_px"]
        R_w2c = _quat_to_matrix(ext["orientation_wxyz"]).T
        cams.append(Camera.from_centre(
            K=[[fx, 0, cx], [0, fy, cy], [0, 0, 1]], R=R_w2c, centre=ext["translation_mm"],
            dist=list(intr["radial_distortion_k1_k2_k3"]) + list(intr["tangential_distortion"]),
            dist_model="h36m", image_size=(intr["res_w"], intr["res_h"]), name=ext["camera_id"]))
    return cams
