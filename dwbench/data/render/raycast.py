"""Analytic ray intersections with capsules and ellipsoids, for rays from the camera centre.

Every ray starts at the camera centre (the origin of the camera frame) and has direction ``d = (x, y, 1)``, with
``(x, y)`` the undistorted normalised coordinates of an image point. With that scaling the ray parameter ``t`` of a
hit is its depth ``Z`` in mm, and a ray is two arrays (x, y) instead of three. Misses are ``+inf``.

Capsule: the set of points within ``r`` of the segment A-B (Quilez, "capsule intersection": the infinite
cylinder's quadratic, then the end sphere on the side where the cylinder hit falls outside the segment).
Ellipsoid: ``|M (p - c)| <= 1`` with ``M = diag(1 / radii) @ axes``: a unit sphere after the map ``M``.
"""

from __future__ import annotations

import numpy as np


def ray_capsule(x: np.ndarray, y: np.ndarray, a: np.ndarray, b: np.ndarray, r: float) -> np.ndarray:
    """Depth of the first hit of rays ``(x, y, 1)`` with a capsule.

    Args:
        x, y: (*) float32 undistorted normalised coordinates of the rays.
        a, b: (3,) segment ends, camera frame mm (in front of the camera).
        r: radius, mm.

    Returns:
        (*) float32 depth ``Z`` mm of the first hit, ``+inf`` where the ray misses.
    """
    a, b = np.asarray(a, np.float64), np.asarray(b, np.float64)
    ba, oa = b - a, -a                              # oa: ray origin (0) minus a
    baba, baoa, oaoa = float(ba @ ba), float(ba @ oa), float(oa @ oa)
    # Python floats keep the arithmetic in float32 (numpy scalars would promote it to float64)
    ba0, ba1, ba2 = (float(v) for v in ba)
    oa0, oa1, oa2 = (float(v) for v in oa)
    r = float(r)
    dd = x * x + y * y + 1.0
    bard = x * ba0 + y * ba1 + ba2
    rdoa = x * oa0 + y * oa1 + oa2
    qa = baba * dd - bard * bard
    qb = baba * rdoa - baoa * bard
    qc = baba * oaoa - baoa * baoa - r * r * baba
    h = qb * qb - qa * qc
    with np.errstate(invalid="ignore", divide="ignore"):
        t = (-qb - np.sqrt(h)) / qa
        s = baoa + t * bard                          # where along A-B (times |B-A|^2) the cylinder hit lies
        body = (h >= 0) & (s > 0) & (s < baba)
        # outside the segment: the end sphere on that side (the capsule lies inside the infinite cylinder)
        ocx, ocy, ocz = (np.where(s <= 0, np.float32(-a[i]), np.float32(-b[i])) for i in range(3))
        sb = x * ocx + y * ocy + ocz
        sc = ocx * ocx + ocy * ocy + ocz * ocz - r * r
        sh = sb * sb - dd * sc
        tcap = (-sb - np.sqrt(sh)) / dd
    out = np.where(body, t, np.where((h >= 0) & (sh >= 0), tcap, np.inf))
    return out.astype(np.float32, copy=False)


def capsule_normal(px: np.ndarray, a: np.ndarray, b: np.ndarray) -> np.ndarray:
    """Unit outward normals at points ``px`` (N, 3) mm on the surfaces of capsules with segment ends ``a``, ``b``
    ((N, 3) or (3,) mm): the direction from the closest point of the segment. Returns (N, 3)."""
    px, a, b = (np.asarray(v, np.float32).T for v in (px, a, b))               # (3, N): one row per coordinate
    ba, pa = b - a, px - a
    s = np.clip((pa[0] * ba[0] + pa[1] * ba[1] + pa[2] * ba[2])
                / np.maximum(ba[0] * ba[0] + ba[1] * ba[1] + ba[2] * ba[2], 1e-9), 0.0, 1.0)
    n = pa - s * ba
    return (n / np.maximum(np.sqrt(n[0] * n[0] + n[1] * n[1] + n[2] * n[2]), 1e-9)).T


def ellipsoid_matrix(axes: np.ndarray, radii: np.ndarray) -> np.ndarray:
    """``M = diag(1 / radii) @ axes`` (*, 3, 3) of ellipsoids with orthonormal ``axes`` (*, 3, 3) (rows, camera or
    world frame) and semi-axes ``radii`` (*, 3) mm; a point p is inside when ``|M (p - c)| <= 1``."""
    return np.asarray(axes) / np.asarray(radii)[..., :, None]


def ray_ellipsoid(x: np.ndarray, y: np.ndarray, c: np.ndarray, m: np.ndarray) -> np.ndarray:
    """Depth of the first hit of rays ``(x, y, 1)`` with the ellipsoid ``|m (p - c)| <= 1``.

    Args:
        x, y: (*) float32 undistorted normalised coordinates of the rays.
        c: (3,) centre, camera frame mm.
        m: (3, 3) :func:`ellipsoid_matrix` in the camera frame.

    Returns:
        (*) float32 depth ``Z`` mm of the first hit, ``+inf`` where the ray misses.
    """
    m = np.asarray(m, np.float64)
    o = -(m @ np.asarray(c, np.float64))            # the ray origin in the unit-sphere frame
    k = m.tolist()                                  # Python floats: float32 arithmetic on the rays
    dx = x * k[0][0] + y * k[0][1] + k[0][2]
    dy = x * k[1][0] + y * k[1][1] + k[1][2]
    dz = x * k[2][0] + y * k[2][1] + k[2][2]
    qa = dx * dx + dy * dy + dz * dz
    qb = dx * float(o[0]) + dy * float(o[1]) + dz * float(o[2])
    qc = float(o @ o) - 1.0
    h = qb * qb - qa * qc
    with np.errstate(invalid="ignore"):
        t = (-qb - np.sqrt(h)) / qa
    return np.where(h >= 0, t, np.inf).astype(np.float32, copy=False)


def ellipsoid_normal(px: np.ndarray, c: np.ndarray, m: np.ndarray) -> np.ndarray:
    """Unit outward normals at points ``px`` (N, 3) mm on the ellipsoids ``|m (p - c)| = 1`` (centres ``c``
    (N, 3) or (3,) mm, matrices ``m`` (N, 3, 3) or (3, 3)): the gradient ``m^T m (p - c)``, normalised.
    Returns (N, 3)."""
    m = np.asarray(m, np.float32)
    if m.ndim == 2:
        m = m[None]
    v = (np.asarray(px, np.float32) - np.asarray(c, np.float32)).T            # (3, N)
    q = [m[:, i, 0] * v[0] + m[:, i, 1] * v[1] + m[:, i, 2] * v[2] for i in range(3)]
    g = np.stack([m[:, 0, j] * q[0] + m[:, 1, j] * q[1] + m[:, 2, j] * q[2] for j in range(3)])
    return (g / np.maximum(np.sqrt(g[0] * g[0] + g[1] * g[1] + g[2] * g[2]), 1e-12)).T
