"""Synthetic 2D detector profiles (``synthetic:cpn-like``, ``synthetic:sb-like``), versioned.

A profile turns ground-truth 2D joints into what a real top-down detector (CPN, SimpleBaseline) would output
on Human3.6M: keypoints, confidences and a two-mode description of its heatmaps. It models what makes real
detections hard (shared/specs/noise-profiles.md), with parameters in ``data_specs/noise_profiles.yaml``:

* ordinary error, per view, joint and coordinate: an AR(1) process of time constant ``tau_ms`` carrying
  ``correlated_fraction`` of the variance plus a white part, independent across views given the pose;
* its scale: ``sigma_box`` of the person's 2D box (a top-down detector errs by a roughly fixed number of
  heatmap pixels of its crop), times a per-joint factor, times ``1 + occlusion_gain * occlusion`` where the
  occlusion (:mod:`dwbench.data.self_occlusion`) is computed from ``gt3d`` and each camera;
* gross failures lasting several frames: left/right swaps of limbs (more likely while the two limbs overlap in
  the image) and outliers far from the joint (more likely while it is occluded), with rates scaled per action.

Version 2 (``NAME@2``, what a bare name selects; :func:`_simulate_v2`): **the detector's answer is its heatmap**.
The heatmap's amplitude, width and second mode follow from causes a detector can see (occlusion, the confusable
limb's closeness, image speed, the joint, the action) and never from the sampled error; the keypoint is the
decode of the rendered heatmap and the confidence its peak (:func:`read_out`, applied by the prepare pipeline
once the crops are known). Every random draw is laid out frame by frame and every filter along time is causal,
so a frame's noise does not depend on how much of the clip is prepared.

Version 1 (``NAME@1``, :func:`_simulate_v1`, kept bit for bit): the confidence is a noisy logistic function of
the sampled error, and the second heatmap mode sits at the true joint as strongly as the keypoint's, which a
heatmap method could read and a keypoint method could not.

The noise of a sequence depends only on ``(profile, seed, key)``.
"""

from __future__ import annotations

import copy
import hashlib
from dataclasses import dataclass

import numpy as np
from scipy.signal import lfilter

from ..errors import DwbenchError
from ..geometry.camera import Camera
from .heatmaps import CROP_PADDING
from .self_occlusion import capsule_occlusion, self_occlusion
from .sequence import Source2D
from .specs import load_yaml, skeleton, split_action

PREFIX = "synthetic:"
VERSION_SEP = "@"  # "sb-like@1": a published profile version; a bare name is the newest


# -- profiles ----------------------------------------------------------------------------------

def _profiles() -> dict:
    doc = load_yaml("noise_profiles.yaml")
    if not isinstance(doc, dict) or "profiles" not in doc:
        raise DwbenchError("noise_profiles.yaml has no 'profiles' section")
    return doc["profiles"]


def _split_version(short: str) -> tuple[str, int | None]:
    base, sep, version = short.partition(VERSION_SEP)
    if not sep:
        return base, None
    if not version.isdigit():
        raise DwbenchError(f"synthetic profile {short!r}: the version after {VERSION_SEP!r} must be a number")
    return base, int(version)


def canonical_profile(name: str) -> str:
    """A profile name -> its versioned name: ``"synthetic:sb-like"`` or ``"sb-like"`` -> the newest version
    (``"sb-like@2"``); ``"sb-like@1"`` stays itself. Unknown names raise :class:`DwbenchError`."""
    short = name[len(PREFIX):] if name.startswith(PREFIX) else name
    profiles = _profiles()
    base, version = _split_version(short)
    if version is None:
        versions = sorted(v for b, v in map(_split_version, profiles) if b == base and v is not None)
        if versions:
            short = f"{base}{VERSION_SEP}{versions[-1]}"
    if short not in profiles:
        raise DwbenchError(f"unknown synthetic profile {name!r} (known: {', '.join(list_profiles())})")
    return short


def list_profiles() -> list[str]:
    """Names of the synthetic profiles (without the ``synthetic:`` prefix), sorted: each bare name (its newest
    version) and every versioned name (``sb-like``, ``sb-like@1``, ``sb-like@2``, ...)."""
    names = set(_profiles())
    return sorted(names | {_split_version(k)[0] for k in names})


def profile_version(name: str) -> int:
    """The version of profile ``name`` (the newest for a bare name)."""
    version = _split_version(canonical_profile(name))[1]
    assert version is not None      # every profile of noise_profiles.yaml is named <name>@<version>
    return version


def profile_params(name: str) -> dict:
    """A copy of profile ``name``'s parameters from ``data_specs/noise_profiles.yaml``; a profile with a
    ``base`` starts from the base profile's parameters and overrides them."""
    own = copy.deepcopy(_profiles()[canonical_profile(name)])
    base = own.get("base")
    if base is None:
        return own
    return {**profile_params(base), **own}


def draws_profile(name: str) -> str:
    """The profile whose random draws ``name`` uses: its ``base`` where it has one (so that
    ``sb-systematic`` at share 0 is ``sb-like@2`` bit for bit), else itself."""
    own = _profiles()[canonical_profile(name)]
    return draws_profile(own["base"]) if own.get("base") else canonical_profile(name)


def systematic_share(name: str, share: float | None = None) -> float | None:
    """The systematic share of profile ``name``: ``share`` checked against [0, 1], or the profile's default;
    None for a profile without a systematic part (where giving a share is refused)."""
    sysp = profile_params(name).get("systematic")
    if sysp is None:
        if share is not None:
            raise DwbenchError(f"synthetic profile {name!r} has no systematic part: share= is for "
                               f"{', '.join(p for p in list_profiles() if _has_systematic(p))}")
        return None
    s = float(sysp["share"]) if share is None else float(share)
    if not (0.0 <= s <= 1.0):
        raise DwbenchError(f"synthetic profile {name!r}: share must be in [0, 1], got {share!r}")
    return s


def _has_systematic(name: str) -> bool:
    return "systematic" in profile_params(name)


def sequence_seed(profile: str, seed: int, key: str) -> np.random.SeedSequence:
    """The seed sequence of one sequence's noise: a hash of ``(profile, seed, key)`` and nothing else, so that
    a sequence gets the same noise whatever else is prepared with it.

    Version 1 hashes the bare profile name (as it did when it was the only version), later versions their
    versioned name, so ``sb-like@1`` reproduces the stores written before versions existed. A profile with a
    ``base`` draws its base's numbers (:func:`draws_profile`)."""
    name = draws_profile(profile)
    base, version = _split_version(name)
    text = f"dwbench-synthetic\0{base if version == 1 else name}\0{int(seed)}\0{key}"
    return np.random.SeedSequence(int.from_bytes(hashlib.sha256(text.encode()).digest()[:16], "little"))


# -- building blocks (pure, batched) -----------------------------------------------------------

def box_size_px(uv: np.ndarray) -> np.ndarray:
    """Side of the person's 2D box: ``uv`` (*, J, 2) px -> (*,) px, the larger side of the joints' bounding box."""
    uv = np.asarray(uv, dtype=np.float64)
    return np.maximum(np.ptp(uv, axis=-2).max(axis=-1), 1.0)


def ar1_noise(rng: np.random.Generator, shape: tuple, axis: int, n_per_tau: float) -> np.ndarray:
    """Unit-variance stationary AR(1) noise of the given shape, correlated along ``axis``.

    ``n_per_tau`` is the time constant in samples (tau_ms * fps / 1000): the autocorrelation at lag k is
    ``exp(-k / n_per_tau)``.
    """
    x = rng.standard_normal(shape)
    zshape = list(shape)
    zshape[axis] = 1
    return _ar1_filter(x, rng.standard_normal(zshape), n_per_tau, axis)


def _ar1_filter(x: np.ndarray, w: np.ndarray, n_per_tau: float, axis: int) -> np.ndarray:
    """Unit-normal innovations ``x`` -> a stationary unit-variance AR(1) along ``axis`` (time constant
    ``n_per_tau`` samples), started from the unit normal ``w`` (``x``'s shape with 1 along ``axis``). Causal."""
    phi = float(np.exp(-1.0 / max(n_per_tau, 1e-9)))
    # A stationary start: y[0] = b x[0] + phi w with w ~ N(0, 1) has unit variance.
    y, _ = lfilter([np.sqrt(1.0 - phi * phi)], [1.0, -phi], x, axis=axis, zi=phi * w)
    return y


def mixed_noise(rng: np.random.Generator, shape: tuple, axis: int, n_per_tau: float,
                correlated_fraction: float) -> np.ndarray:
    """Unit-variance noise whose ``correlated_fraction`` of the variance is AR(1) (time constant
    ``n_per_tau`` samples along ``axis``) and the rest white."""
    rho = float(np.clip(correlated_fraction, 0.0, 1.0))
    return np.sqrt(rho) * ar1_noise(rng, shape, axis, n_per_tau) + np.sqrt(1.0 - rho) * rng.standard_normal(shape)


def draw_events(rng: np.random.Generator, hazard: np.ndarray, mean_frames: float,
                min_frames: int) -> tuple[np.ndarray, np.ndarray]:
    """Events with a random duration along the last axis (frames).

    Args:
        hazard: (*, T) probability that an event starts at each frame.
        mean_frames: mean duration in frames (durations are ``min_frames`` plus a geometric number).
        min_frames: shortest duration in frames.

    Returns:
        ``active`` (*, T) bool, and ``start`` (*, T) int: the frame where the event covering each frame began
        (-1 outside events), which lets a caller keep one random draw per event.
    """
    hazard = np.asarray(hazard, dtype=np.float64)
    starts = rng.random(hazard.shape) < hazard
    extra = max(mean_frames - min_frames, 0.0)
    dur = min_frames + (rng.geometric(1.0 / (1.0 + extra), hazard.shape) - 1 if extra > 0 else 0)
    return _events(starts, dur)


def _events(starts: np.ndarray, dur) -> tuple[np.ndarray, np.ndarray]:
    """Events starting where ``starts`` (*, T) and lasting ``dur`` frames (*, T or a scalar) -> ``active``
    (*, T) and the frame each active one began (-1 outside events); causal along T."""
    t = np.arange(starts.shape[-1])
    end = np.maximum.accumulate(np.where(starts, t + dur, 0), axis=-1)
    active = end > t
    start = np.maximum.accumulate(np.where(starts, t, -1), axis=-1)
    return active, np.where(active, start, -1)


def _hazard(rate_per_s: float, fps: float, modulation: np.ndarray) -> np.ndarray:
    """Per-frame start probability (*, T) from a rate (events/s) modulated along time (mean-normalised per
    series, so the realised rate follows the configuration and the modulation only decides *when*)."""
    m = np.asarray(modulation, dtype=np.float64)
    m = m / np.maximum(m.mean(axis=-1, keepdims=True), 1e-12)
    return np.clip(rate_per_s / fps * m, 0.0, 0.5)


def systematic_field(gt: np.ndarray, box: np.ndarray, systematic: dict, names: tuple[str, ...]) -> np.ndarray:
    """The detector's systematic error in units of its ordinary sigma: a deterministic, smooth function of what
    it sees (the joint, the view, and the 2D pose around the joint), the same for every subject and seed.

    ``g[v, t, j] = b[v, j] + sum_k W[v, j, k] sqrt(2) cos(Omega[j, k] . z[v, t, j] + beta[j, k])`` with
    ``z = (gt[context of j] - gt[j]) / box`` (the context joints' positions relative to the joint, in boxes,
    so the crop scale does not matter). ``b`` has a fixed magnitude (``bias_fraction`` of the mean square per
    coordinate) and a random direction per view and joint; ``W`` carries the rest of the unit mean square in
    expectation over the phases ``beta``; ``Omega`` is Gaussian with scale ``1 / length_scale_box``. The
    coefficients come from ``detector_seed`` (per view from its own stream, so view v's function does not
    depend on how many views the rig has).

    Args:
        gt: (V, T, J, 2) px GT joints in each image; box: (V, T) px box sides.
        systematic: the profile's ``systematic`` section; names: the J joint names.

    Returns:
        (V, T, J, 2) float64, mean square about 1 per coordinate.
    """
    V, T, J, _ = gt.shape
    ctx_names = systematic["context"]
    ctx = np.array([[_joint_index(names, c) for c in ctx_names[n]] for n in names])          # (J, C)
    C, K = ctx.shape[1], int(systematic["features"])
    frac = float(systematic["bias_fraction"])
    seed = int(systematic["detector_seed"])
    shared = np.random.default_rng(np.random.SeedSequence([seed, 0]))
    omega = shared.standard_normal((J, K, C, 2)) / float(systematic["length_scale_box"])
    beta = shared.uniform(0.0, 2 * np.pi, (J, K))
    z = (gt[:, :, ctx] - gt[:, :, :, None]) / box[:, :, None, None, None]                    # (V, T, J, C, 2)
    feats = np.sqrt(2.0) * np.cos(np.einsum("vtjcd,jkcd->vtjk", z, omega) + beta)            # (V, T, J, K)
    out = np.empty((V, T, J, 2))
    for v in range(V):
        r = np.random.default_rng(np.random.SeedSequence([seed, 1, v]))
        ang = r.uniform(0.0, 2 * np.pi, J)
        bias = np.sqrt(2.0 * frac) * np.stack([np.cos(ang), np.sin(ang)], -1)               # (J, 2)
        w = r.standard_normal((J, K, 2)) * np.sqrt((1.0 - frac) / K)
        out[v] = bias + np.einsum("tjk,jkd->tjd", feats[v], w)
    return out


def _sigmoid(x: np.ndarray) -> np.ndarray:
    return 0.5 * (1.0 + np.tanh(0.5 * x))


# -- the detector ------------------------------------------------------------------------------

@dataclass
class Detections:
    """What :func:`simulate` produced, with its hidden state (for tests and calibration).

    Attributes:
        keypoints: (V, T, J, 2) px, distorted image coordinates.
        confidence: (V, T, J) in [0, 1].
        modes: (V, T, J, 2, 4) ``[x_px, y_px, sigma_scale, amplitude]`` of the main and second mode.
        ordinary: (V, T, J, 2) px, the ordinary (non-gross) part of the error.
        swapped: (V, T, J) bool, joint taken from its left/right partner.
        outlier: (V, T, J) bool, joint displaced far from its position.
        occlusion: (V, T, J) self-occlusion in [0, 1].
        box_px: (V, T) the person's box side, px.
        systematic: (V, T, J, 2) px, the systematic part of ``ordinary`` (zero for profiles without one).
    """

    keypoints: np.ndarray
    confidence: np.ndarray
    modes: np.ndarray
    ordinary: np.ndarray
    swapped: np.ndarray
    outlier: np.ndarray
    occlusion: np.ndarray
    box_px: np.ndarray
    systematic: np.ndarray | None = None


def _joint_index(names: tuple[str, ...], name: str) -> int:
    if name not in names:
        raise DwbenchError(f"noise profile names unknown joint {name!r} (known: {', '.join(names)})")
    return names.index(name)


def swap_units(gt: np.ndarray, box: np.ndarray, swaps: dict, idx) -> tuple[np.ndarray, np.ndarray, list]:
    """The left/right swap units of a profile and how close their limbs are in each image.

    Args:
        gt: (V, T, J, 2) px GT joints; box: (V, T) px box sides; swaps: the profile's ``swaps`` section;
        idx: joint name -> index.

    Returns:
        ``partner`` (J,) the joint each one is confused with (itself where none), ``proximity`` (V, T, J) in
        [0, 1] (1 = the two limbs coincide, ``exp(-d^2 / (2 proximity_box^2))`` for limbs d boxes apart), and per
        unit ``(right joints, left joints, proximity (V, T))``.
    """
    V, T, J = gt.shape[:3]
    partner = np.arange(J)
    proximity = np.zeros((V, T, J))
    units = []
    for pairs in swaps["units"].values():
        pairs = [(idx(a), idx(b)) for a, b in pairs]
        ra, la = np.array([p[0] for p in pairs]), np.array([p[1] for p in pairs])
        partner[ra], partner[la] = la, ra
        d = np.linalg.norm(gt[:, :, ra] - gt[:, :, la], axis=-1).mean(-1) / box   # (V, T) in boxes
        w = np.exp(-0.5 * (d / float(swaps["proximity_box"])) ** 2)
        proximity[:, :, ra] = proximity[:, :, la] = w[..., None]
        units.append((ra, la, w))
    return partner, proximity, units


def _occlusion(gt_keypoints, cameras, gt3d, capsules) -> np.ndarray:
    if gt3d is not None:
        return self_occlusion(gt3d, cameras, capsules, uv=gt_keypoints)
    # Without depth, overlap in the image is the best available cue: a joint covered by another body part is
    # in front of it or behind it with equal odds (an infinitely soft depth ramp gives 1/2).
    V, T, J, _ = gt_keypoints.shape
    size = box_size_px(gt_keypoints)[..., None]
    # Assume a 2 m tall box at a nominal depth of 5 m so that radii in mm become px.
    f_over_z = size / 2000.0
    uv = gt_keypoints / f_over_z[..., None]
    return capsule_occlusion(uv, np.full((V, T, J), 5000.0), 5000.0, capsules, depth_softness_mm=1e9)


def simulate(gt_keypoints: np.ndarray, cameras: list[Camera], params: dict, rng_seed: np.random.SeedSequence,
             *, fps: float, action: str | None = None, gt3d: np.ndarray | None = None,
             error_seed: np.random.SeedSequence | None = None, share: float | None = None,
             systematic_removed: bool = False) -> Detections:
    """Run a synthetic detector with explicit parameters.

    Args:
        gt_keypoints: (V, T, J, 2) px, GT joints projected through each camera (distorted image coordinates),
            h36m17 order.
        cameras: the V cameras (used with ``gt3d`` for self-occlusion).
        params: a profile's parameters (:func:`profile_params`); ``model: 2`` selects the version-2 detector
            (:func:`_simulate_v2`), no ``model`` key the version-1 one.
        rng_seed: the sequence's seed (:func:`sequence_seed`).
        fps: frame rate, Hz (time constants and rates are in ms and events/s).
        action: canonical action; scales the gross-failure rates by ``action_gross_factor``.
        gt3d: optional (T, J, 3) mm world frame; without it occlusion is approximated from 2D overlap.
        error_seed: version 2 only: draw the errors (ordinary error, swaps, outliers) from this seed instead
            of ``rng_seed``'s, keeping every draw of the heatmap's shape (for the test that the confidence does
            not depend on the errors).
        share: for a profile with a ``systematic`` section, the share of the ordinary error's mean square that
            is systematic (default: the profile's).
        systematic_removed: leave the systematic part out (its random part keeps the ``sqrt(1 - share)``
            scale): the oracle of a perfect refiner of each view, for calibration.
    """
    gt = np.asarray(gt_keypoints, dtype=np.float64)
    if gt.ndim != 4 or gt.shape[-1] != 2:
        raise DwbenchError(f"gt_keypoints must be (V, T, J, 2), got {gt.shape}")
    V, T, J, _ = gt.shape
    sk = skeleton("h36m17")
    if J != sk.n_joints:
        raise DwbenchError(f"synthetic profiles need the h36m17 layout (J = {sk.n_joints}), got J = {J}")
    if len(cameras) != V:
        raise DwbenchError(f"gt_keypoints has {V} views but {len(cameras)} cameras were given")
    if gt3d is not None and np.asarray(gt3d).shape != (T, J, 3):
        raise DwbenchError(f"gt3d must be (T={T}, J={J}, 3), got {np.asarray(gt3d).shape}")
    if not np.all(np.isfinite(gt)):
        raise DwbenchError("gt_keypoints has NaN or inf values")
    if not (np.isfinite(fps) and fps > 0):
        raise DwbenchError(f"fps must be positive, got {fps}")
    if int(params.get("model", 1)) == 2:
        return _simulate_v2(gt, cameras, params, rng_seed, fps=fps, action=action, gt3d=gt3d,
                            error_seed=error_seed, share=share, systematic_removed=systematic_removed)
    if share is not None or "systematic" in params:
        raise DwbenchError("a systematic share needs a version-2 profile (model: 2)")
    return _simulate_v1(gt, cameras, params, rng_seed, fps=fps, action=action, gt3d=gt3d)


def _simulate_v1(gt, cameras, params, rng_seed, *, fps, action, gt3d) -> Detections:
    """Version 1 (``sb-like@1``, ``cpn-like@1``), kept bit for bit so that stores and numbers written with it
    stay reproducible. Its confidence is computed from the sampled error and its second heatmap mode sits at
    the true joint as strongly as the keypoint's: both are why version 2 exists (see the module doc). Frozen:
    it is not refactored (its draws' order is its bytes, pinned by a test)."""
    V, T, J, _ = gt.shape
    names = skeleton("h36m17").names
    idx = lambda n: _joint_index(names, n)  # noqa: E731
    r_ord, r_swap, r_out, r_conf = (np.random.default_rng(s) for s in rng_seed.spawn(4))
    frames_per_ms = fps / 1000.0
    n_tau = float(params["tau_ms"]) * frames_per_ms
    gross = float(params.get("action_gross_factor", {}).get(action, 1.0)) if action else 1.0

    box = box_size_px(gt)                                                     # (V, T)
    capsules = [(idx(a), idx(b), float(r)) for a, b, r in params["capsules"]]
    occ = _occlusion(gt, cameras, gt3d, capsules)                             # (V, T, J)
    joint_scale = np.array([float(params["joint_scale"][n]) for n in names])
    nominal = float(params["sigma_box"]) * box[..., None]                     # (V, T, 1) px
    sigma = nominal * joint_scale * (1.0 + float(params["occlusion_gain"]) * occ)

    ordinary = sigma[..., None] * mixed_noise(r_ord, (V, T, J, 2), 1, n_tau, params["correlated_fraction"])
    kp = gt + ordinary

    # Left/right swaps: one event process per view and unit; a unit's pairs swap together.
    sw = params["swaps"]
    swapped = np.zeros((V, T, J), dtype=bool)
    partner, proximity, units = swap_units(gt, box, sw, idx)
    for ra, la, w in units:
        haz = _hazard(float(sw["rate_per_s"]) * gross, fps, float(sw["proximity_floor"]) + w)
        active, _ = draw_events(r_swap, haz, float(sw["mean_duration_ms"]) * frames_per_ms, int(sw["min_frames"]))
        swapped[:, :, ra] |= active[..., None]
        swapped[:, :, la] |= active[..., None]
    kp = np.where(swapped[..., None], gt[:, :, partner] + ordinary, kp)

    # Outliers: one event process per view and joint, a fixed displacement per event.
    ol = params["outliers"]
    outlier = np.zeros((V, T, J), dtype=bool)
    oj = np.array([idx(n) for n in ol["joints"]], dtype=int)
    if len(oj):
        haz = _hazard(float(ol["rate_per_s"]) * gross, fps,
                      1.0 + float(ol["occlusion_weight"]) * np.moveaxis(occ[:, :, oj], -1, 0))   # (Jo, V, T)
        active, start = draw_events(r_out, haz, float(ol["mean_duration_ms"]) * frames_per_ms, int(ol["min_frames"]))
        lo, hi = ol["distance_box"]
        dist = r_out.uniform(float(lo), float(hi), active.shape)
        ang = r_out.uniform(0.0, 2 * np.pi, active.shape)
        s = np.maximum(start, 0)
        dist, ang = np.take_along_axis(dist, s, -1), np.take_along_axis(ang, s, -1)   # one draw per event
        offset = np.stack([np.cos(ang), np.sin(ang)], -1) * (dist * box)[..., None]
        offset = np.where(active[..., None], offset, 0.0)                              # (Jo, V, T, 2)
        outlier[:, :, oj] = np.moveaxis(active, 0, -1)
        kp[:, :, oj] += np.moveaxis(offset, 0, 2)

    # Confidence: falls with the error (in units of the nominal sigma) and the occlusion, with slow noise of
    # its own so that it ranks views imperfectly.
    cf = params["confidence"]
    err = np.linalg.norm(kp - gt, axis=-1) / nominal
    logit = (float(cf["bias"]) - float(cf["error_slope"]) * np.log1p(err) - float(cf["occlusion_slope"]) * occ
             + float(cf["noise"]) * mixed_noise(r_conf, (V, T, J), 1, n_tau, 0.5))
    conf = _sigmoid(logit)

    # Heatmap modes: the second mode sits where the detector would be under the other hypothesis.
    md = params["modes"]
    modes = np.zeros((V, T, J, 2, 4))
    modes[..., 0, :2] = kp
    modes[..., 0, 2] = 1.0 + float(md["width_gain"]) * (1.0 - conf)
    modes[..., 0, 3] = conf
    other = np.where(swapped[..., None], gt + ordinary, gt[:, :, partner] + ordinary)
    amp2 = np.where(swapped, float(md["swap_amplitude"]),
                    float(md["proximity_amplitude"]) * proximity)
    amp2 = np.where(partner == np.arange(J), 0.0, amp2)
    other = np.where(outlier[..., None], gt + ordinary, other)
    amp2 = np.where(outlier, float(md["outlier_amplitude"]), amp2)
    # The hesitation grows as the main peak falls; a second mode never outweighs the main one.
    amp2 = np.minimum(amp2 * (1.0 - 0.5 * conf), conf)
    modes[..., 1, :2] = np.where(amp2[..., None] > 0, other, kp)
    modes[..., 1, 2] = float(md["second_sigma_scale"])
    modes[..., 1, 3] = amp2

    return Detections(keypoints=kp, confidence=conf, modes=modes, ordinary=ordinary, swapped=swapped,
                      outlier=outlier, occlusion=occ, box_px=box)


# -- version 2: the detector's answer is its heatmap ---------------------------------------------

class FrameDraws:
    """Random draws of one sequence laid out frame by frame.

    The draws of frame t come from a generator seeded by ``(sequence seed, stream, t // CHUNK)`` and have a
    fixed shape per chunk, so frame t gets the same numbers whatever the clip's length (``--max-frames``), and
    every filter applied along time is causal, so nothing after frame t reaches it.
    """

    CHUNK = 256

    def __init__(self, seed: np.random.SeedSequence):
        self.seed = seed
        self._stream = 0

    def _rng(self, stream: int, chunk: int) -> np.random.Generator:
        ss = np.random.SeedSequence(self.seed.entropy, spawn_key=tuple(self.seed.spawn_key) + (stream, chunk))
        return np.random.default_rng(ss)

    def per_frame(self, draw, lead: tuple, T: int, trail: tuple = ()) -> np.ndarray:
        """``draw(rng, shape)`` laid out as ``lead + (T,) + trail``, one generator per chunk of frames."""
        s, self._stream = self._stream, self._stream + 1
        n = max(-(-T // self.CHUNK), 1)
        parts = [draw(self._rng(s, c), tuple(lead) + (self.CHUNK,) + tuple(trail)) for c in range(n)]
        out = np.concatenate(parts, axis=len(lead))
        return out[(slice(None),) * len(lead) + (slice(0, T),)]

    def once(self, draw, shape: tuple) -> np.ndarray:
        """A draw that does not depend on time (e.g. the stationary start of an AR(1) process)."""
        s, self._stream = self._stream, self._stream + 1
        return draw(self._rng(s, 2 ** 31), tuple(shape))

    def normal(self, lead: tuple, T: int, trail: tuple = ()) -> np.ndarray:
        return self.per_frame(lambda r, sh: r.standard_normal(sh), lead, T, trail)

    def uniform(self, lead: tuple, T: int, trail: tuple = (), lo: float = 0.0, hi: float = 1.0) -> np.ndarray:
        return self.per_frame(lambda r, sh: r.uniform(lo, hi, sh), lead, T, trail)


def causal_mixed_noise(draws: FrameDraws, lead: tuple, T: int, trail: tuple, n_per_tau: float,
                       correlated_fraction: float) -> np.ndarray:
    """Unit-variance noise ``lead + (T,) + trail`` whose ``correlated_fraction`` of the variance is a stationary
    AR(1) process of time constant ``n_per_tau`` frames and the rest white; causal and length-independent."""
    rho = float(np.clip(correlated_fraction, 0.0, 1.0))
    x = draws.normal(lead, T, trail)
    w = draws.once(lambda r, sh: r.standard_normal(sh), tuple(lead) + (1,) + tuple(trail))
    y = _ar1_filter(x, w, n_per_tau, len(lead))
    return np.sqrt(rho) * y + np.sqrt(1.0 - rho) * draws.normal(lead, T, trail)


def causal_events(draws: FrameDraws, hazard: np.ndarray, mean_frames: float,
                  min_frames: int) -> tuple[np.ndarray, np.ndarray]:
    """:func:`draw_events` with frame-wise draws: ``hazard`` (*, T) -> ``active`` (*, T) bool and ``start``
    (*, T) int (the frame where the covering event began, -1 outside events)."""
    hazard = np.asarray(hazard, dtype=np.float64)
    lead, T = hazard.shape[:-1], hazard.shape[-1]
    starts = draws.uniform(lead, T) < hazard
    extra = max(mean_frames - min_frames, 0.0)
    if extra > 0:
        dur = min_frames + draws.per_frame(lambda r, sh: r.geometric(1.0 / (1.0 + extra), sh), lead, T) - 1
    else:
        dur = np.full(hazard.shape, min_frames)
    return _events(starts, dur)


def image_speed(gt: np.ndarray, box: np.ndarray, fps: float) -> np.ndarray:
    """Speed of each joint in the image, boxes per second: ``gt`` (V, T, J, 2) px, ``box`` (V, T) px ->
    (V, T, J). A backward difference (frame 0 takes frame 1's), so it is causal like the rest."""
    d = np.zeros(gt.shape[:-1])
    if gt.shape[1] > 1:
        d[:, 1:] = np.linalg.norm(np.diff(gt, axis=1), axis=-1)
        d[:, 0] = d[:, 1]
    return d * fps / box[..., None]


def _simulate_v2(gt, cameras, params, rng_seed, *, fps, action, gt3d, error_seed=None, share=None,
                 systematic_removed=False) -> Detections:
    """Version 2: every part of the heatmap follows from causes a detector can see; the errors do not reach it.

    * Causes, per view, frame and joint: self-occlusion, the closeness of the confusable limb (``proximity``),
      the joint's image speed (motion blur, boxes/s), the joint, the box size (through the px scale) and the
      action (through the gross-failure rates).
    * Errors: ordinary error as in version 1 (its sigma also grows with blur); swaps (more likely while the
      limbs are close) put the main mode on the other limb; outliers (more likely while occluded) put it far
      from the joint. A profile with a ``systematic`` section splits the ordinary error into
      ``sigma (sqrt(share) g + sqrt(1 - share) noise)`` with g the detector's :func:`systematic_field` (no
      random draw: the draws, hence share 0, are the base profile's).
    * The main mode's amplitude (what the decoded peak, the confidence, will be) is a noisy logistic function
      of the causes alone, its width grows as it falls. The *rival* mode of a swap-unit joint sits at the other
      hypothesis (the partner limb; the true joint during a swap) with ``rival_ratio`` x proximity x a uniform
      draw of the main amplitude, identically distributed whether or not a swap happens; during an outlier the
      second mode sits at the true joint with a ratio drawn from ``outlier_ratio``. Both ratios are < 1, so a
      weaker mode at the true joint is the detector's hesitation, not the answer.

    The keypoints and confidences returned here are the main modes' centres and amplitudes; the detector's
    answer, the decode of its rendered heatmap, is :func:`read_out` (the prepare pipeline applies it).

    One function on purpose: it is the profile's definition, read top to bottom against
    ``data_specs/noise_profiles.yaml``, and the order of its draws is what makes a version's bytes (stores
    prepared with it stay reproducible), so it is not split into pieces that could be called out of order.
    """
    V, T, J, _ = gt.shape
    names = skeleton("h36m17").names
    idx = lambda n: _joint_index(names, n)  # noqa: E731
    # children by spawn key, not SeedSequence.spawn (which counts calls: a reused seed would drift)
    child = lambda ss, i: np.random.SeedSequence(ss.entropy, spawn_key=tuple(ss.spawn_key) + (i,))  # noqa: E731
    error_draws = FrameDraws(child(error_seed if error_seed is not None else rng_seed, 0))
    shape_draws = FrameDraws(child(rng_seed, 1))
    n_tau = float(params["tau_ms"]) * fps / 1000.0
    frames_per_ms = fps / 1000.0
    gross = float(params.get("action_gross_factor", {}).get(action, 1.0)) if action else 1.0

    box = box_size_px(gt)                                                      # (V, T)
    capsules = [(idx(a), idx(b), float(r)) for a, b, r in params["capsules"]]
    occ = _occlusion(gt, cameras, gt3d, capsules)                              # (V, T, J)
    speed = image_speed(gt, box, fps)                                          # (V, T, J) boxes/s
    blur = np.minimum(speed / float(params["blur_box_per_s"]), 3.0)            # (V, T, J), 1 = noticeable blur
    joint_scale = np.array([float(params["joint_scale"][n]) for n in names])
    nominal = float(params["sigma_box"]) * box[..., None]                      # (V, T, 1) px
    sigma = nominal * joint_scale * (1.0 + float(params["occlusion_gain"]) * occ) \
        * (1.0 + float(params["blur_gain"]) * blur)
    noise = causal_mixed_noise(error_draws, (V,), T, (J, 2), n_tau, params["correlated_fraction"])
    systematic = np.zeros_like(noise)
    if "systematic" in params:
        s = float(params["systematic"]["share"] if share is None else share)
        g = systematic_field(gt, box, params["systematic"], names)
        systematic = sigma[..., None] * (0.0 if systematic_removed else np.sqrt(s)) * g
        noise = np.sqrt(1.0 - s) * noise
    elif share is not None:
        raise DwbenchError("this profile has no systematic part to give a share of")
    ordinary = sigma[..., None] * noise + systematic

    sw = params["swaps"]
    swapped = np.zeros((V, T, J), dtype=bool)
    partner, proximity, units = swap_units(gt, box, sw, idx)
    for ra, la, w in units:
        haz = np.clip(float(sw["rate_per_s"]) * gross / fps * (float(sw["proximity_floor"]) + w), 0.0, 0.5)
        active, _ = causal_events(error_draws, haz, float(sw["mean_duration_ms"]) * frames_per_ms,
                                  int(sw["min_frames"]))
        swapped[:, :, ra] |= active[..., None]
        swapped[:, :, la] |= active[..., None]
    own = gt + ordinary
    other = gt[:, :, partner] + ordinary                                       # the other limb, same error
    main = np.where(swapped[..., None], other, own)

    ol = params["outliers"]
    outlier = np.zeros((V, T, J), dtype=bool)
    oj = np.array([idx(n) for n in ol["joints"]], dtype=int)
    out_ratio = np.zeros((V, T, J))
    if len(oj):
        haz = np.clip(float(ol["rate_per_s"]) * gross / fps
                      * (1.0 + float(ol["occlusion_weight"]) * np.moveaxis(occ[:, :, oj], -1, 0)), 0.0, 0.5)
        active, start = causal_events(error_draws, haz, float(ol["mean_duration_ms"]) * frames_per_ms,
                                      int(ol["min_frames"]))                   # (Jo, V, T)
        lo, hi = ol["distance_box"]
        dist = error_draws.uniform(haz.shape[:-1], T, lo=float(lo), hi=float(hi))
        ang = error_draws.uniform(haz.shape[:-1], T, hi=2 * np.pi)
        rlo, rhi = params["modes"]["outlier_ratio"]
        ratio = error_draws.uniform(haz.shape[:-1], T, lo=float(rlo), hi=float(rhi))
        s = np.maximum(start, 0)
        dist, ang, ratio = (np.take_along_axis(a, s, -1) for a in (dist, ang, ratio))   # one draw per event
        offset = np.stack([np.cos(ang), np.sin(ang)], -1) * (dist * box)[..., None]
        offset = np.where(active[..., None], offset, 0.0)                               # (Jo, V, T, 2)
        outlier[:, :, oj] = np.moveaxis(active, 0, -1)
        out_ratio[:, :, oj] = np.moveaxis(np.where(active, ratio, 0.0), 0, -1)
        main[:, :, oj] += np.moveaxis(offset, 0, 2)

    # The heatmap's shape: causes and noise of its own only (shape_draws), never the errors above.
    pk = params["peak"]
    logit = (float(pk["bias"]) - float(pk["occlusion_slope"]) * occ - float(pk["proximity_slope"]) * proximity
             - float(pk["blur_slope"]) * blur - float(pk["joint_slope"]) * (joint_scale - 1.0)
             + float(pk["noise"]) * causal_mixed_noise(shape_draws, (V,), T, (J,), n_tau, 0.5))
    md = params["modes"]
    rival = float(md["rival_ratio"]) * proximity * shape_draws.uniform((V,), T, (J,), lo=0.5, hi=1.5)
    rival = np.where(partner == np.arange(J), 0.0, np.minimum(rival, float(md["max_ratio"])))
    # a close rival adds to the main peak: scaled so that the two together stay <= 1 (the peak is the
    # confidence); this depends on the rival's strength, a cause, not on whether a swap happened
    amp = (float(pk["floor"]) + (1.0 - float(pk["floor"])) * _sigmoid(logit)) / (1.0 + rival)
    second = np.where(swapped[..., None], own, other)
    ratio2 = np.where(outlier, out_ratio, rival)
    second = np.where(outlier[..., None], own, second)
    # An outlier's peak stands alone (its second mode, the true joint, is far away), where otherwise the close
    # rival adds ~ rival x overlap to it: the outlier's main mode gets that share back, so that the peak (the
    # confidence) is the same whether or not an outlier happened. The overlap at the main centre is
    # exp(-d^2 / (2 s2^2)) for limbs d apart; with the rival's width s2 = second_sigma_scale x size/32 px of a
    # 1.25-box crop of `size` px, that is proximity ** kappa whatever the heatmap size.
    s2_box = float(md["second_sigma_scale"]) * CROP_PADDING / 32.0
    kappa = (float(sw["proximity_box"]) / s2_box) ** 2
    amp = np.where(outlier, amp * (1.0 + rival * proximity ** kappa), amp)

    modes = np.zeros((V, T, J, 2, 4))
    modes[..., 0, :2] = main
    modes[..., 0, 2] = 1.0 + float(md["width_gain"]) * (1.0 - amp)
    modes[..., 0, 3] = amp
    modes[..., 1, :2] = np.where(ratio2[..., None] > 0, second, main)
    modes[..., 1, 2] = float(md["second_sigma_scale"])
    modes[..., 1, 3] = ratio2 * amp
    return Detections(keypoints=main, confidence=amp, modes=modes, ordinary=ordinary, swapped=swapped,
                      outlier=outlier, occlusion=occ, box_px=box, systematic=systematic)


def read_out(modes: np.ndarray, affine: np.ndarray, size: int, sigma: float,
             truncate: float | None) -> tuple[np.ndarray, np.ndarray, np.ndarray]:
    """The detector's answer: render its heatmaps as a store hands them out and decode them.

    A top-down detector sees only its crop, so mode centres are first clamped into the heatmap; the heatmap is
    rendered exactly as a store returns it (float32 render, float16 rounding) and decoded with the windowed
    soft-argmax that DenseWarper uses (:func:`dwbench.data.heatmaps.soft_argmax_windowed`); its peak is the
    confidence, as SimpleBaseline's maxval is in the official AdaFuse and DenseWarper code.

    Args:
        modes: (V, T, J, 2, 4) ``[x_px, y_px, sigma_scale, amp]`` in the original image.
        affine: (V, T, 2, 3) image px -> heatmap px of each crop.
        size: heatmap side px; sigma: base sigma heatmap px; truncate: the store's mode window (sigmas).

    Returns:
        keypoints (V, T, J, 2) float32 image px, confidence (V, T, J) float32, and the heatmap parameters
        (V, T, J, 2, 4) float32 heatmap px that render the decoded heatmaps.
    """
    from ..geometry.camera import apply_affine, invert_affine
    from .heatmaps import decode_store_heatmaps, heatmap_params

    params = heatmap_params(modes, affine, sigma)
    params[..., :2] = np.clip(params[..., :2], 0.0, size - 1.0)
    coords, peak = decode_store_heatmaps(params, size, truncate)               # (V, T, J, 2) heatmap px
    uv = apply_affine(invert_affine(affine), coords.astype(np.float64))
    return uv.astype(np.float32), peak, params


def action_of_key(key: str) -> str | None:
    """The canonical action of a sequence key ``"S9/Greeting_1"`` (None when it names no Human3.6M action)."""
    try:
        return split_action(key.rsplit("/", 1)[-1])[0]
    except DwbenchError:
        return None


def synthesize(gt_keypoints: np.ndarray, cameras: list[Camera], profile: str, *, seed: int, key: str,
               fps: float, gt3d: np.ndarray | None = None, action: str | None = None,
               share: float | None = None) -> Source2D:
    """A synthetic 2D source for one sequence.

    Args:
        gt_keypoints: (V, T, J, 2) px, GT joints projected through each camera (distorted image coordinates).
        cameras: the V cameras of the sequence.
        profile: ``"sb-like"`` / ``"cpn-like"`` (with or without the ``synthetic:`` prefix).
        seed: the user's seed; with ``profile`` and ``key`` it alone decides the noise.
        key: the sequence's key, e.g. ``"S9/Greeting_1"`` (:attr:`SequenceData.name`).
        fps: frame rate, Hz.
        gt3d: optional (T, J, 3) mm world frame, for self-occlusion (recommended).
        action: canonical action (default: parsed from ``key``), for the per-action gross-failure rates.
        share: the systematic share of a profile that has one (``sb-systematic``; default: the profile's).

    Returns:
        :class:`Source2D` with keypoints (V, T, J, 2) float32 px, confidence (V, T, J) float32 in [0, 1],
        modes (V, T, J, 2, 4) float32 ``[x_px, y_px, sigma_scale, amplitude]`` and
        ``attrs = {"profile": "synthetic:sb-like@2", "seed": ..., "version": 2}`` (and ``"share"`` for a
        profile with a systematic part). From version 2 on,
        ``answer_is_heatmap`` is set: the keypoints and confidences here are the modes' centres and amplitudes
        until the crop is known, and the prepare pipeline replaces them by :func:`read_out`.
    """
    name = canonical_profile(profile)
    params = profile_params(name)
    share = systematic_share(name, share)
    det = simulate(gt_keypoints, cameras, params, sequence_seed(name, seed, key), fps=fps,
                   action=action or action_of_key(key), gt3d=gt3d, share=share)
    attrs = {"profile": PREFIX + name, "seed": int(seed), "version": profile_version(name)}
    if share is not None:
        attrs["share"] = share
    return Source2D(keypoints=det.keypoints.astype(np.float32), confidence=det.confidence.astype(np.float32),
                    modes=det.modes.astype(np.float32), answer_is_heatmap=int(params.get("model", 1)) >= 2,
                    attrs=attrs)
