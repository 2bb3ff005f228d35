"""dwbench.metrics against hand-computed cases, invariances and a brute-force optimiser."""

from __future__ import annotations

import numpy as np
import pytest
from scipy.optimize import minimize
from scipy.spatial.transform import Rotation

from dwbench import metrics
from dwbench.data.specs import actions
from dwbench.errors import DwbenchError


def _poses(n=5, j=17, seed=0):
    rng = np.random.default_rng(seed)
    target = rng.normal(scale=300.0, size=(n, j, 3))
    pred = target + rng.normal(scale=30.0, size=(n, j, 3))
    return pred, target


def test_mpjpe_hand_case():
    target = np.zeros((2, 3))
    pred = np.array([[3.0, 4.0, 0.0], [0.0, 0.0, 1.0]])
    assert metrics.mpjpe(pred, target) == pytest.approx(3.0)  # (5 + 1) / 2
    batch = metrics.mpjpe(np.stack([pred, target]), np.stack([target, target]))
    np.testing.assert_allclose(batch, [3.0, 0.0])


def test_root_relative_ignores_translation_but_absolute_does_not():
    pred, target = _poses()
    shifted = pred + np.array([100.0, -50.0, 20.0])
    np.testing.assert_allclose(metrics.mpjpe_root_relative(shifted, target),
                               metrics.mpjpe_root_relative(pred, target))
    # Direct formula with a different root.
    p = pred - pred[:, 3:4]
    t = target - target[:, 3:4]
    np.testing.assert_allclose(metrics.mpjpe_root_relative(pred, target, root=3),
                               np.sqrt(((p - t) ** 2).sum(-1)).mean(-1))
    assert np.all(metrics.mpjpe(shifted, target) > metrics.mpjpe(pred, target) + 50)


def test_shape_mismatch_raises():
    with pytest.raises(DwbenchError, match="same shape"):
        metrics.mpjpe(np.zeros((4, 17, 3)), np.zeros((4, 16, 3)))
    with pytest.raises(DwbenchError):
        metrics.p_mpjpe(np.zeros((4, 17, 2)), np.zeros((4, 17, 2)))


def test_p_mpjpe_invariant_to_similarity_of_prediction():
    pred, target = _poses(n=8, seed=1)
    base = metrics.p_mpjpe(pred, target)
    rng = np.random.default_rng(2)
    R = Rotation.random(8, random_state=3).as_matrix()
    s = rng.uniform(0.5, 2.0, size=8)
    t = rng.normal(scale=1000.0, size=(8, 1, 3))
    moved = s[:, None, None] * np.einsum("nik,njk->nji", R, pred) + t
    np.testing.assert_allclose(metrics.p_mpjpe(moved, target), base, rtol=1e-9, atol=1e-8)
    # A pure similarity of the target itself aligns to zero error.
    np.testing.assert_allclose(metrics.p_mpjpe(s[:, None, None] * np.einsum("nik,njk->nji", R, target) + t,
                                               target), 0.0, atol=1e-8)


def test_p_mpjpe_not_above_root_relative():
    pred, target = _poses(n=50, seed=4)
    assert np.all(metrics.p_mpjpe(pred, target) <= metrics.mpjpe_root_relative(pred, target) + 1e-9)


def test_p_mpjpe_excludes_reflection():
    _, target = _poses(n=3, seed=5)
    mirrored = target * np.array([-1.0, 1.0, 1.0])
    err = metrics.p_mpjpe(mirrored, target)
    assert np.all(err > 50.0)  # a chiral random skeleton cannot be rotated onto its mirror image
    # With reflections allowed (plain orthogonal Procrustes via SVD, no sign fix) the mirror fits exactly.
    for m, t in zip(mirrored, target):
        Y, X = m - m.mean(0), t - t.mean(0)
        U, _, Vt = np.linalg.svd(Y.T @ X)
        Q = Vt.T @ U.T
        assert np.linalg.det(Q) < 0
        assert np.abs(Y @ Q.T - X).max() < 1e-8


def test_p_mpjpe_matches_brute_force_optimiser():
    pred, target = _poses(n=1, j=6, seed=6)
    pred, target = pred[0], target[0]

    def cost(x):
        R = Rotation.from_rotvec(x[:3]).as_matrix()
        aligned = np.exp(x[3]) * pred @ R.T + x[4:7]
        return ((aligned - target) ** 2).sum()

    best = None
    for start in Rotation.random(6, random_state=7).as_rotvec():
        res = minimize(cost, np.concatenate([start, [0.0], np.zeros(3)]), method="BFGS",
                       options={"gtol": 1e-10, "maxiter": 2000})
        best = res if best is None or res.fun < best.fun else best
    R = Rotation.from_rotvec(best.x[:3]).as_matrix()
    aligned = np.exp(best.x[3]) * pred @ R.T + best.x[4:7]
    np.testing.assert_allclose(metrics.procrustes_align(pred, target), aligned, atol=1e-3)
    assert metrics.p_mpjpe(pred, target) == pytest.approx(np.linalg.norm(aligned - target, axis=-1).mean(),
                                                          abs=1e-4)


def test_n_mpjpe_scale_invariance_and_formula():
    pred, target = _poses(n=6, seed=8)
    base = metrics.n_mpjpe(pred, target)
    np.testing.assert_allclose(metrics.n_mpjpe(pred * 1.7, target), base, rtol=1e-9)
    np.testing.assert_allclose(metrics.n_mpjpe(pred + 5.0, target), base, rtol=1e-9)
    assert np.all(base <= metrics.mpjpe_root_relative(pred, target) + 1e-9)
    # Scaled target about its root: zero error.
    root = target[:, :1]
    np.testing.assert_allclose(metrics.n_mpjpe(root + 0.6 * (target - root), target), 0.0, atol=1e-9)
    # Brute force over a grid of scales for one pose.
    p, q = pred[0] - pred[0, 0], target[0] - target[0, 0]
    scales = np.linspace(0.8, 1.2, 40001)
    sse = ((scales[:, None, None] * p - q) ** 2).sum(axis=(1, 2))
    s = scales[sse.argmin()]
    assert base[0] == pytest.approx(np.linalg.norm(s * p - q, axis=-1).mean(), rel=1e-5)


def test_mpjve_hand_case_and_frame_gaps():
    J = 2
    target = np.zeros((3, J, 3))
    pred = np.zeros((3, J, 3))
    pred[1, :, 0] = 6.0  # velocity error 6 mm/frame into frame 1, -6 out of it
    np.testing.assert_allclose(metrics.mpjve(pred, target), [6.0, 6.0])
    # The same poses output every 3rd frame: the velocity per frame is a third.
    np.testing.assert_allclose(metrics.mpjve(pred, target, frames=np.array([0, 3, 6])), [2.0, 2.0])
    # Non-uniform gaps: each difference divided by its own gap.
    np.testing.assert_allclose(metrics.mpjve(pred, target, frames=np.array([10, 12, 18])), [3.0, 1.0])
    # A constant-velocity offset of the prediction is invisible to the velocity error.
    moving = target + np.arange(3)[:, None, None] * np.array([1.0, 2.0, 3.0])
    np.testing.assert_allclose(metrics.mpjve(moving + 100.0, moving), 0.0, atol=1e-12)
    with pytest.raises(DwbenchError, match="increasing"):
        metrics.mpjve(pred, target, frames=np.array([0, 2, 2]))


def test_pck_and_auc_hand_cases():
    target = np.zeros((1, 4, 3))
    pred = np.zeros((1, 4, 3))
    pred[0, 1:, 0] = [100.0, 150.0, 200.0]  # root stays put: distances 0, 100, 150, 200 mm
    assert metrics.pck(pred, target)[0] == pytest.approx(75.0)  # 150 counts (<=)
    assert metrics.pck(pred, target, threshold_mm=120.0)[0] == pytest.approx(50.0)
    # AUC: mean over t = 0, 5, ..., 150 of the percent of joints with d <= t, by hand.
    thr = np.arange(0, 151, 5)
    by_hand = np.mean([100.0 * np.mean(np.array([0.0, 100.0, 150.0, 200.0]) <= t) for t in thr])
    assert metrics.auc(pred, target)[0] == pytest.approx(by_hand)
    # Root-relative: moving the whole prediction changes nothing.
    assert metrics.auc(pred + 1000.0, target)[0] == pytest.approx(by_hand)
    assert metrics.auc(target, target)[0] == pytest.approx(100.0)


def test_aggregate_per_action():
    errors = np.array([1.0, 3.0, 10.0, 20.0, 30.0, 7.0])
    acts = np.array(["Walking 1", "Walking", "Directions_1", "Directions", "Directions 2", "TS1"])
    out = metrics.aggregate_per_action(errors, acts)
    assert list(out["per_action"]) == ["Directions", "Walking", "TS1"]  # paper order, then foreign labels
    assert out["per_action"] == {"Directions": 20.0, "Walking": 2.0, "TS1": 7.0}
    assert out["avg"] == pytest.approx((20.0 + 2.0 + 7.0) / 3)
    assert out["all"] == pytest.approx(errors.mean())
    assert all(isinstance(v, float) for v in out["per_action"].values())


def test_aggregate_all_actions_in_paper_order():
    names = actions()
    errors = np.arange(30, dtype=float)
    out = metrics.aggregate_per_action(errors, np.array(list(reversed(names)) * 2))
    assert list(out["per_action"]) == names
    assert out["avg"] == pytest.approx(errors.mean())  # equal frames per action: avg == all
    with pytest.raises(DwbenchError):
        metrics.aggregate_per_action(np.zeros(3), np.array(["Walking"] * 2))
