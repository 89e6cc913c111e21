"""The trivial reference rows (examples/kitti/trivial.py)."""

from __future__ import annotations

import numpy as np
import pytest

from examples.kitti.trivial import constant_depth_errors, straight_ahead, straight_ahead_errors


def _drive(curvature: float, n: int = 12, step: float = 0.8) -> np.ndarray:
    """Camera-to-world poses of a camera driving along +z on a circle of ``curvature`` (1/m)."""
    T = np.tile(np.eye(4), (n, 1, 1))
    a = curvature * step * np.arange(n)  # heading
    T[:, 0, 0] = T[:, 2, 2] = np.cos(a)
    T[:, 0, 2], T[:, 2, 0] = np.sin(a), -np.sin(a)
    if curvature:
        T[:, 0, 3], T[:, 2, 3] = (1 - np.cos(a)) / curvature, np.sin(a) / curvature
    else:
        T[:, 2, 3] = step * np.arange(n)
    return T


def test_straight_ahead_is_exact_on_a_straight_drive_and_not_on_a_turn() -> None:
    straight = straight_ahead_errors(_drive(0.0))
    assert straight["ate3_mean"] < 1e-12 and straight["ate5_mean"] < 1e-12
    turn = straight_ahead_errors(_drive(1 / 20))
    assert turn["ate3_mean"] > 1e-3 and turn["ate5_mean"] > turn["ate3_mean"]
    assert "ape" not in turn  # a straight line has no well-defined Sim(3) alignment


def test_straight_ahead_poses_map_target_points() -> None:
    T_12, T_32 = straight_ahead(3)
    X_2 = np.array([1.0, 2.0, 5.0, 1.0])
    # The previous camera is one unit behind: the point is one unit farther from it.
    assert (T_12[0] @ X_2)[2] == pytest.approx(6.0) and (T_32[0] @ X_2)[2] == pytest.approx(4.0)


def test_constant_depth_is_the_median_per_image() -> None:
    rng = np.random.default_rng(0)
    gts = [rng.uniform(2, 60, (40, 60)) for _ in range(3)]
    res = constant_depth_errors(gts, {"cap 80 m": 80.0})["cap 80 m"]
    crop = [g[int(0.40810811 * 40):int(0.99189189 * 40), int(0.03594771 * 60):int(0.96405229 * 60)]
            for g in gts]
    expected = np.mean([np.mean(np.abs(c - np.median(c)) / c) for c in crop])
    assert res["abs_rel"] == pytest.approx(expected, rel=1e-9)
