"""The field's trivial references, computed on the same frames as a trained model.

A results table without them cannot show whether anything was learned:

* **constant depth** -- one constant depth map for every test frame. Median scaling turns it
  into ``median(gt)`` per image, so its errors are those of the best single number per image.
* **constant straight-ahead motion** -- every snippet predicts the same forward translation and
  no rotation (SfMLearner's "Mean Odom." row is the same idea with the training set's mean
  motion). The snippet ATE aligns the scale per snippet, so only the direction matters: what is
  left is the error of assuming a straight line at constant speed over 3 or 5 frames.

Example:
    >>> T_12, T_32 = straight_ahead(4)
    >>> T_12[0, :3, 3].tolist(), T_32[0, :3, 3].tolist()
    ([0.0, 0.0, 1.0], [0.0, 0.0, -1.0])
"""

from __future__ import annotations

from collections.abc import Sequence
from typing import Any

import numpy as np

from examples.kitti.pose_metrics import evaluate_sequence
from geomloss.metrics.depth import evaluate_depth

__all__ = ["straight_ahead", "constant_depth_errors", "straight_ahead_errors"]


def straight_ahead(snippets: int) -> tuple[np.ndarray, np.ndarray]:
    """``T_12, T_32`` ``(K, 4, 4)`` of a camera driving straight ahead (+z) at unit speed.

    The camera of frame 1 is one unit behind the target's, so a target point lies one unit
    farther in frame 1 (``X_1 = X_2 + e_z``) and one unit nearer in frame 3.
    """
    T_12 = np.tile(np.eye(4), (snippets, 1, 1))
    T_32 = T_12.copy()
    T_12[:, 2, 3], T_32[:, 2, 3] = 1.0, -1.0
    return T_12, T_32


def constant_depth_errors(
    gts: Sequence[np.ndarray], caps: dict[str, float | None]
) -> dict[str, dict[str, float]]:
    """Depth metrics of a constant (median-scaled) prediction, per cap name."""
    preds = [np.full(np.shape(g), 10.0) for g in gts]
    return {name: evaluate_depth(gts, preds, cap=cap).mean for name, cap in caps.items()}


def straight_ahead_errors(T_w: np.ndarray) -> dict[str, Any]:
    """Snippet ATE (3 and 5 frames) of constant straight-ahead motion on one sequence.

    Args:
        T_w: ``(F, 4, 4)`` ground-truth camera-to-world poses of the sequence.
    """
    T_12, T_32 = straight_ahead(len(T_w) - 2)
    return evaluate_sequence(T_12, T_32, T_w, ape=False)
