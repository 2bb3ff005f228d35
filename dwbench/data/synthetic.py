"""Synthetic 2D detector profiles (``synthetic:cpn-like``, ``synthetic:sb-like``).

A profile turns ground-truth 2D joints into what a real top-down detector (CPN, SimpleBaseline) would output
on Human3.6M: keypoints, confidences and a two-mode description of its heatmaps. It models what makes real
detections hard (shared/specs/noise-profiles.md), with parameters in ``data_specs/noise_profiles.yaml``:

* ordinary error, per view, joint and coordinate: an AR(1) process of time constant ``tau_ms`` carrying
  ``correlated_fraction`` of the variance plus a white part, independent across views given the pose;
* its scale: ``sigma_box`` of the person's 2D box (a top-down detector errs by a roughly fixed number of
  heatmap pixels of its crop), times a per-joint factor, times ``1 + occlusion_gain * occlusion`` where the
  occlusion (:mod:`dwbench.data.self_occlusion`) is computed from ``gt3d`` and each camera;
* gross failures lasting several frames: left/right swaps of limbs (more likely while the two limbs overlap in
  the image) and outliers far from the joint (more likely while it is occluded), with rates scaled per action;
* confidence: a noisy logistic function of the error and the occlusion, so that it is informative but not an
  oracle;
* heatmap modes: a main mode at the keypoint, wider and lower as the confidence falls, and a second mode at the
  confusable location (the other limb where a swap is likely or happening, the true joint under an outlier).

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
from .self_occlusion import capsule_occlusion, self_occlusion
from .sequence import Source2D
from .specs import load_yaml, skeleton, split_action

PREFIX = "synthetic:"


# -- profiles ----------------------------------------------------------------------------------

def _profiles() -> dict:
    spec = load_yaml("noise_profiles.yaml")
    if not isinstance(spec, dict) or "profiles" not in spec:
        raise DwbenchError("noise_profiles.yaml has no 'profiles' section")
    return spec["profiles"]


def canonical_profile(name: str) -> str:
    """``"synthetic:sb-like"`` or ``"sb-like"`` -> ``"sb-like"``; unknown names raise :class:`DwbenchError`."""
    short = name[len(PREFIX):] if name.startswith(PREFIX) else name
    if short not in _profiles():
        raise DwbenchError(f"unknown synthetic profile {name!r} (known: {', '.join(list_profiles())})")
    return short


def list_profiles() -> list[str]:
    """Names of the synthetic profiles (without the ``synthetic:`` prefix), sorted."""
    return sorted(_profiles())


def profile_params(name: str) -> dict:
    """A copy of profile ``name``'s parameters from ``data_specs/noise_profiles.yaml``."""
    return copy.deepcopy(_profiles()[canonical_profile(name)])


def sequence_seed(profile: str, seed: int, key: str) -> np.random.SeedSequence:
    """The seed sequence of one sequence's noise: a hash of ``(profile, seed, key)`` and nothing else, so that
    a sequence gets the same noise whatever else is prepared with it."""
    text = f"dwbench-synthetic\0{canonical_profile(profile)}\0{int(seed)}\0{key}"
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
    phi = float(np.exp(-1.0 / max(n_per_tau, 1e-9)))
    b = np.sqrt(1.0 - phi * phi)
    x = rng.standard_normal(shape)
    zshape = list(shape)
    zshape[axis] = 1
    # A stationary start: y[0] = b x[0] + phi w with w ~ N(0, 1) has unit variance.
    zi = phi * rng.standard_normal(zshape)
    y, _ = lfilter([b], [1.0, -phi], x, axis=axis, zi=zi)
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
    T = hazard.shape[-1]
    starts = rng.random(hazard.shape) < hazard
    extra = max(mean_frames - min_frames, 0.0)
    dur = min_frames + (rng.geometric(1.0 / (1.0 + extra), hazard.shape) - 1 if extra > 0 else 0)
    t = np.arange(T)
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
    """

    keypoints: np.ndarray
    confidence: np.ndarray
    modes: np.ndarray
    ordinary: np.ndarray
    swapped: np.ndarray
    outlier: np.ndarray
    occlusion: np.ndarray
    box_px: np.ndarray


def _joint_index(names: tuple[str, ...], name: str) -> int:
    if name not in names:
        raise DwbenchError(f"noise profile names unknown joint {name!r} (known: {', '.join(names)})")
    return names.index(name)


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
             *, fps: float, action: str | None = None, gt3d: np.ndarray | None = None) -> Detections:
    """Run a synthetic detector with explicit parameters.

    Args:
        gt_keypoints: (V, T, J, 2) px, GT joints projected through each camera (distorted image coordinates),
            h36m17 order.
        cameras: the V cameras (used with ``gt3d`` for self-occlusion).
        params: a profile's parameters (:func:`profile_params`).
        rng_seed: the sequence's seed (:func:`sequence_seed`).
        fps: frame rate, Hz (time constants and rates are in ms and events/s).
        action: canonical action; scales the gross-failure rates by ``action_gross_factor``.
        gt3d: optional (T, J, 3) mm world frame; without it occlusion is approximated from 2D overlap.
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
    names = sk.names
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
    partner = np.arange(J)
    proximity = np.zeros((V, T, J))
    for pairs in sw["units"].values():
        pairs = [(idx(a), idx(b)) for a, b in pairs]
        ra, la = np.array([p[0] for p in pairs]), np.array([p[1] for p in pairs])
        partner[ra], partner[la] = la, ra
        d = np.linalg.norm(gt[:, :, ra] - gt[:, :, la], axis=-1).mean(-1) / box   # (V, T) in boxes
        w = np.exp(-0.5 * (d / float(sw["proximity_box"])) ** 2)
        proximity[:, :, ra] = proximity[:, :, la] = w[..., None]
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


def action_of_key(key: str) -> str | None:
    """The canonical action of a sequence key ``"S9/Greeting_1"`` (None when it names no Human3.6M action)."""
    try:
        return split_action(key.rsplit("/", 1)[-1])[0]
    except DwbenchError:
        return None


def synthesize(gt_keypoints: np.ndarray, cameras: list[Camera], profile: str, *, seed: int, key: str,
               fps: float, gt3d: np.ndarray | None = None, action: str | None = None) -> Source2D:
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

    Returns:
        :class:`Source2D` with keypoints (V, T, J, 2) float32 px, confidence (V, T, J) float32 in [0, 1],
        modes (V, T, J, 2, 4) float32 ``[x_px, y_px, sigma_scale, amplitude]`` and
        ``attrs = {"profile": ..., "seed": ...}``.
    """
    name = canonical_profile(profile)
    det = simulate(gt_keypoints, cameras, profile_params(name), sequence_seed(name, seed, key), fps=fps,
                   action=action or action_of_key(key), gt3d=gt3d)
    return Source2D(keypoints=det.keypoints.astype(np.float32), confidence=det.confidence.astype(np.float32),
                    modes=det.modes.astype(np.float32),
                    attrs={"profile": PREFIX + name, "seed": int(seed)})
