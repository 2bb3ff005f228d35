"""3D pose error metrics: tiny functions of ``(pred, target)`` that return one error per pose.

Every metric takes two arrays of the same shape ``(*, J, 3)`` in mm (any frame, as long as both are in the
same one) and returns ``(*,)`` per-pose values, so callers decide how to aggregate (per action, per
sequence, over all frames). :func:`aggregate_per_action` is the literature's aggregation for Human3.6M.

Definitions follow the literature (VideoPose3D ``common/loss.py``; MPI-INF-3DHP for PCK/AUC):

- :func:`mpjpe`: mean Euclidean joint error, no alignment (absolute).
- :func:`mpjpe_root_relative`: Human3.6M protocol 1, each pose translated so its root is at the origin.
- :func:`p_mpjpe`: protocol 2, after a per-pose similarity Procrustes alignment (rotation, uniform scale,
  translation; reflections are excluded).
- :func:`n_mpjpe`: root-relative error after the least-squares uniform scale of the prediction about the root.
- :func:`mpjve`: error of finite-difference velocities over (possibly non-contiguous) output frames
  (:func:`velocity_error_per_output`: the same, one value per output).
- :func:`pck`, :func:`auc`: percent of joints within a threshold, root-relative (MPI-INF-3DHP).

:data:`METRICS` is the registry of the metrics a run computes: each one's ``dwbench report --metric`` name,
metrics.json key, table title, per-output function, direction and unit. The runner, the report, the CLI's
choices and the tests of data_specs/metrics.schema.json all read it.
"""

from __future__ import annotations

from dataclasses import dataclass, field
from typing import Callable

import numpy as np

from .data.specs import actions as h36m_actions
from .data.specs import split_action
from .errors import DwbenchError

#: MPI-INF-3DHP AUC thresholds: 0, 5, ..., 150 mm (31 steps).
AUC_THRESHOLDS_MM = np.linspace(0.0, 150.0, 31)


def _check_pair(pred: np.ndarray, target: np.ndarray) -> tuple[np.ndarray, np.ndarray]:
    pred = np.asarray(pred, dtype=np.float64)
    target = np.asarray(target, dtype=np.float64)
    if pred.shape != target.shape or pred.ndim < 2 or pred.shape[-1] != 3:
        raise DwbenchError(f"metrics need pred and target of the same shape (*, J, 3); got {pred.shape} "
                           f"and {target.shape}")
    return pred, target


def _root_relative(poses: np.ndarray, root: int) -> np.ndarray:
    return poses - poses[..., root:root + 1, :]


def mpjpe(pred: np.ndarray, target: np.ndarray) -> np.ndarray:
    """Mean per-joint position error without any alignment.

    Args:
        pred, target: (*, J, 3) mm, the same frame.
    Returns:
        (*,) mm, the mean over joints of ``||pred - target||``.
    """
    pred, target = _check_pair(pred, target)
    return np.linalg.norm(pred - target, axis=-1).mean(axis=-1)


def mpjpe_root_relative(pred: np.ndarray, target: np.ndarray, root: int = 0) -> np.ndarray:
    """MPJPE after moving each pose's ``root`` joint to the origin (Human3.6M protocol 1).

    Args:
        pred, target: (*, J, 3) mm.
        root: index of the root joint (0, the pelvis, in h36m17).
    Returns:
        (*,) mm.
    """
    pred, target = _check_pair(pred, target)
    return mpjpe(_root_relative(pred, root), _root_relative(target, root))


def procrustes_align(pred: np.ndarray, target: np.ndarray) -> np.ndarray:
    """``pred`` mapped by the similarity transform ``s R x + t`` that best fits ``target`` (least squares).

    Umeyama (1991): with centred point sets Y (pred) and X (target), ``H = Y^T X = U S V^T``; the best proper
    rotation is ``R = V D U^T`` with ``D = diag(1, 1, sign det(V U^T))`` and ``s = tr(S D) / ||Y||^2``. Forcing
    ``det R = +1`` through D is what excludes reflections: a mirrored skeleton is not a valid fit.

    Args:
        pred, target: (*, J, 3) mm.
    Returns:
        (*, J, 3) mm, the aligned prediction.
    """
    pred, target = _check_pair(pred, target)
    mu_p = pred.mean(axis=-2, keepdims=True)
    mu_t = target.mean(axis=-2, keepdims=True)
    Y, X = pred - mu_p, target - mu_t
    H = np.einsum("...ji,...jk->...ik", Y, X)
    U, S, Vt = np.linalg.svd(H)
    d = np.sign(np.linalg.det(np.einsum("...ji,...kj->...ik", Vt, U)))  # det(V U^T)
    d = np.where(d == 0, 1.0, d)
    D = np.ones(S.shape)
    D[..., -1] = d
    R = np.einsum("...ji,...j,...kj->...ik", Vt, D, U)  # V D U^T
    norm_Y = (Y ** 2).sum(axis=(-2, -1))
    # A prediction collapsed to one point has no scale to fit; leave it at the target's centroid.
    s = np.where(norm_Y > 0, (S * D).sum(axis=-1) / np.where(norm_Y > 0, norm_Y, 1.0), 0.0)
    return s[..., None, None] * np.einsum("...ik,...jk->...ji", R, Y) + mu_t


def p_mpjpe(pred: np.ndarray, target: np.ndarray) -> np.ndarray:
    """MPJPE after per-pose similarity Procrustes alignment (Human3.6M protocol 2), reflections excluded.

    Args:
        pred, target: (*, J, 3) mm.
    Returns:
        (*,) mm.
    """
    return mpjpe(procrustes_align(pred, target), target)


def n_mpjpe(pred: np.ndarray, target: np.ndarray, root: int = 0) -> np.ndarray:
    """Root-relative MPJPE after scaling the prediction about its root by the least-squares factor.

    The scale ``s = <p, q> / <p, p>`` (p, q the root-relative prediction and target of one pose) minimises
    ``||s p - q||^2`` (Rhodin et al. 2018, VideoPose3D ``n_mpjpe``).

    Args:
        pred, target: (*, J, 3) mm.
        root: index of the root joint.
    Returns:
        (*,) mm.
    """
    pred, target = _check_pair(pred, target)
    p, q = _root_relative(pred, root), _root_relative(target, root)
    pp = (p * p).sum(axis=(-2, -1))
    s = np.where(pp > 0, (p * q).sum(axis=(-2, -1)) / np.where(pp > 0, pp, 1.0), 0.0)
    return mpjpe(s[..., None, None] * p, q)


def mpjve(pred: np.ndarray, target: np.ndarray, frames: np.ndarray | None = None) -> np.ndarray:
    """Mean per-joint velocity error between consecutive output poses of one sequence.

    Velocities are finite differences divided by the frame gap, so outputs every k-th frame (sparse schedules)
    give the same per-frame velocity as dense outputs and do not inflate the error k times.

    Args:
        pred, target: (T, J, 3) mm, poses at output frames ``frames``, in time order.
        frames: (T,) int, strictly increasing frame indices; ``None`` means ``0..T-1``.
    Returns:
        (T-1,) mm per frame; entry i is the error of the velocity between outputs i and i+1.
    """
    pred, target = _check_pair(pred, target)
    if pred.ndim != 3:
        raise DwbenchError(f"mpjve needs (T, J, 3) poses of one sequence; got {pred.shape}")
    T = pred.shape[0]
    frames = np.arange(T) if frames is None else np.asarray(frames)
    if frames.shape != (T,):
        raise DwbenchError(f"mpjve needs one frame index per pose: {frames.shape} for {T} poses")
    gap = np.diff(frames).astype(np.float64)
    if np.any(gap <= 0):
        raise DwbenchError("mpjve needs strictly increasing frame indices")
    v_pred = np.diff(pred, axis=0) / gap[:, None, None]
    v_target = np.diff(target, axis=0) / gap[:, None, None]
    return np.linalg.norm(v_pred - v_target, axis=-1).mean(axis=-1)


def pck(pred: np.ndarray, target: np.ndarray, threshold_mm: float = 150.0, root: int = 0) -> np.ndarray:
    """Percentage of correct keypoints: root-relative joints within ``threshold_mm`` (MPI-INF-3DHP).

    Args:
        pred, target: (*, J, 3) mm.
        threshold_mm: distance below or at which a joint counts as correct.
        root: index of the root joint.
    Returns:
        (*,) percent (0..100) of the J joints.
    """
    pred, target = _check_pair(pred, target)
    dist = np.linalg.norm(_root_relative(pred, root) - _root_relative(target, root), axis=-1)
    return 100.0 * (dist <= threshold_mm).mean(axis=-1)


def auc(pred: np.ndarray, target: np.ndarray, thresholds: np.ndarray | None = None, root: int = 0) -> np.ndarray:
    """Area under the PCK curve: mean PCK over ``thresholds`` (default 0..150 mm in 31 steps, MPI-INF-3DHP).

    Args:
        pred, target: (*, J, 3) mm.
        thresholds: (K,) mm.
        root: index of the root joint.
    Returns:
        (*,) percent (0..100).
    """
    pred, target = _check_pair(pred, target)
    thr = AUC_THRESHOLDS_MM if thresholds is None else np.asarray(thresholds, dtype=np.float64)
    dist = np.linalg.norm(_root_relative(pred, root) - _root_relative(target, root), axis=-1)
    return 100.0 * (dist[..., None] <= thr).mean(axis=(-2, -1))


def _action_name(raw: str) -> str:
    try:
        return split_action(raw)[0]
    except DwbenchError:
        return raw  # not a Human3.6M action (e.g. an MPI-INF-3DHP sequence "TS1"): keep its own label


def aggregate_per_action(errors: np.ndarray, actions: np.ndarray) -> dict:
    """Per-action means and their plain average, the literature's Human3.6M aggregation.

    Actions are canonicalised (``"Walking 1"``, ``"walkingdog_2"`` -> ``"Walking"``, ``"WalkDog"``) and listed
    in the paper's order; labels that are not Human3.6M actions are kept as given and follow in sorted order.
    An action with no frame in the data is absent from ``per_action`` and does not enter ``avg``, so ``avg``
    over a subset of actions is not comparable with a 15-action average.

    Args:
        errors: (N,) per-frame errors (mm or percent).
        actions: (N,) str, the action of each frame.
    Returns:
        ``{"avg": mean of the action means, "per_action": {action: mean}, "all": mean over the N frames}``
        as plain floats.
    """
    errors = np.asarray(errors, dtype=np.float64)
    labels = np.asarray(actions)
    if errors.ndim != 1 or labels.shape != errors.shape:
        raise DwbenchError(f"aggregate_per_action needs errors (N,) and actions (N,); got {errors.shape} and "
                           f"{labels.shape}")
    if errors.size == 0:
        raise DwbenchError("aggregate_per_action got no frames")
    uniques, inverse = np.unique(labels, return_inverse=True)
    names = np.array([_action_name(str(u)) for u in uniques])[inverse]
    order = [a for a in h36m_actions() if np.any(names == a)]
    order += sorted(set(names.tolist()) - set(order))
    per_action = {a: float(errors[names == a].mean()) for a in order}
    return {"avg": float(np.mean(list(per_action.values()))), "per_action": per_action,
            "all": float(errors.mean())}


# -- the registry of a run's metrics -----------------------------------------------------------------------------

def velocity_error_per_output(pred: np.ndarray, target: np.ndarray, frames: np.ndarray) -> np.ndarray:
    """:func:`mpjve` aligned with the outputs: entry i is the velocity error between outputs i-1 and i.

    Args:
        pred, target: (N, J, 3) mm, one sequence's poses at the increasing output frames ``frames`` (N,).
    Returns:
        (N,) mm per frame; NaN at the first output, which has no velocity.
    """
    vel = np.full(pred.shape[0], np.nan)
    if pred.shape[0] > 1:
        vel[1:] = mpjve(pred, target, frames)
    return vel


#: ``(pred, target, frames, root) -> (N,)``: the signature of every :attr:`Metric.function`
PerOutput = Callable[[np.ndarray, np.ndarray, np.ndarray, int], np.ndarray]


@dataclass(frozen=True)
class Metric:
    """One metric of a run: how it is named, stored, titled and computed.

    Attributes:
        name: the ``dwbench report --metric`` name (``p-mpjpe``).
        key: the metrics.json key (``p_mpjpe_mm``), a ``$defs/metric`` block of data_specs/metrics.schema.json.
        title: the header of its column in tables (``P-MPJPE (mm)``), also the tables' caption.
        function: ``(pred, target, frames, root) -> (N,)``: pred, target (N, J, 3) mm (world frame) at the
            increasing output frames ``frames`` (N,) of one sequence, ``root`` the root joint's index; one value
            per output, NaN where it has none.
        lower_is_better: a smaller value is the better result (errors); False for PCK and AUC.
        unit: ``mm``, ``mm/frame`` or ``%``.
        report: ``dwbench report --metric`` offers it (the error a table shows); PCK and AUC are columns of the
            ``3dhp`` table instead.
    """

    name: str
    key: str
    title: str
    function: PerOutput = field(repr=False, compare=False)
    lower_is_better: bool = True
    unit: str = "mm"
    report: bool = True


#: Every metric of metrics.json, in its order there; root-relative ones use the store's root joint.
METRICS: tuple[Metric, ...] = (
    Metric("mpjpe", "mpjpe_mm", "MPJPE (mm)",
           lambda pred, target, frames, root: mpjpe_root_relative(pred, target, root)),
    Metric("mpjpe-abs", "mpjpe_abs_mm", "absolute MPJPE (mm)",
           lambda pred, target, frames, root: mpjpe(pred, target)),
    Metric("p-mpjpe", "p_mpjpe_mm", "P-MPJPE (mm)",
           lambda pred, target, frames, root: p_mpjpe(pred, target)),
    Metric("n-mpjpe", "n_mpjpe_mm", "N-MPJPE (mm)",
           lambda pred, target, frames, root: n_mpjpe(pred, target, root)),
    Metric("mpjve", "mpjve_mm", "MPJVE (mm/frame)",
           lambda pred, target, frames, root: velocity_error_per_output(pred, target, frames), unit="mm/frame"),
    Metric("pck150", "pck150", "PCK",
           lambda pred, target, frames, root: pck(pred, target, 150.0, root),
           lower_is_better=False, unit="%", report=False),
    Metric("auc", "auc", "AUC",
           lambda pred, target, frames, root: auc(pred, target, root=root),
           lower_is_better=False, unit="%", report=False),
)
#: metrics.json's metric keys, in order
METRIC_KEYS: tuple[str, ...] = tuple(m.key for m in METRICS)
#: the choices of ``dwbench report --metric``
REPORT_METRICS: tuple[str, ...] = tuple(m.name for m in METRICS if m.report)


def metric_by_key(key: str) -> Metric:
    """The registered metric stored under metrics.json key ``key``; raises :class:`DwbenchError` if none is."""
    for m in METRICS:
        if m.key == key:
            return m
    raise DwbenchError(f"unknown metrics.json metric key {key!r} (one of {', '.join(METRIC_KEYS)})")
