"""Pose metrics of one sequence's snippet predictions (docs: Evaluation, ego-motion).

:func:`evaluate_sequence` scores the ``T_12, T_32`` of every 3-frame snippet of a sequence against
its ground-truth trajectory: the snippet ATE over 3 and 5 frames (SfMLearner's numbers) and the
Sim(3)-aligned APE of the chained trajectory. The pose evaluation
(:mod:`examples.kitti.evaluate_pose`) and the trivial references (:mod:`examples.kitti.trivial`)
both score with it, so their numbers compare.
"""

from __future__ import annotations

from typing import Any

import numpy as np

from geomloss.metrics.trajectory import (
    absolute_trajectory_error,
    chain_snippets,
    relative_poses_from_absolute,
    snippet_ate,
)

__all__ = ["evaluate_sequence"]


def _positions(T: np.ndarray) -> np.ndarray:
    return T[..., :3, 3]


def evaluate_sequence(
    T_12: np.ndarray, T_32: np.ndarray, T_w: np.ndarray, ape: bool = True
) -> dict[str, Any]:
    """Snippet ATE (3 and 5 frames) and full-trajectory APE of one sequence's predictions.

    Args:
        T_12, T_32: ``(K, 4, 4)`` predictions of snippets ``(k, k+1, k+2)``, k = 0..K-1.
        T_w: ``(K + 2, 4, 4)`` ground-truth camera-to-world poses.
        ape: also chain the snippets and score the trajectory (Sim(3) APE); off for an
            estimate on a straight line, whose Sim(3) alignment is degenerate.
    """
    K = len(T_12)
    if len(T_w) != K + 2:
        raise ValueError(f"T_w: expected {K + 2} poses for {K} snippets, got {len(T_w)}")
    # 3-frame snippets in the first frame's coordinates: T_{k,k} = I, T_{k,k+1} = T_12,
    # T_{k,k+2} = T_{k,k+1} T_{k+1,k+2} = T_12 inv(T_32).
    pred3 = np.stack([np.tile(np.eye(4), (K, 1, 1)), T_12, T_12 @ np.linalg.inv(T_32)], axis=1)
    idx3 = np.arange(K)[:, None] + np.arange(3)
    gt3 = relative_poses_from_absolute(T_w[idx3[:, :1]], T_w[idx3])
    ate3 = np.atleast_1d(snippet_ate(_positions(gt3), _positions(pred3)))
    out: dict[str, Any] = {
        "frames": K + 2,
        "ate3_mean": float(ate3.mean()),
        "ate3_std": float(ate3.std()),
        "ate3_count": int(ate3.size),
    }
    if K >= 3:
        # 5-frame windows (k .. k+4) from the 3 snippets centred at k+1, k+2, k+3.
        pred5 = np.stack([chain_snippets(T_12[k : k + 3], T_32[k : k + 3]) for k in range(K - 2)])
        idx5 = np.arange(K - 2)[:, None] + np.arange(5)
        gt5 = relative_poses_from_absolute(T_w[idx5[:, :1]], T_w[idx5])
        ate5 = np.atleast_1d(snippet_ate(_positions(gt5), _positions(pred5)))
        out.update(ate5_mean=float(ate5.mean()), ate5_std=float(ate5.std()), ate5_count=ate5.size)
    if not ape:
        return out
    est = chain_snippets(T_12, T_32)
    gt = relative_poses_from_absolute(T_w[:1], T_w)  # frame 0 at the origin, as the estimate
    res = absolute_trajectory_error(_positions(gt), _positions(est), align="sim3")
    out["ape"] = {
        "median": res.median,
        "rmse": res.rmse,
        "mean": res.mean,
        "std": res.std,
        "max": res.max,
        "scale": float(res.alignment.scale),
    }
    out["_trajectory"] = {"gt": _positions(gt), "aligned": res.aligned, "errors": res.errors}
    return out
