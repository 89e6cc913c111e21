"""The pieces the NumPy references share: Rodrigues' formula, bilinear sampling, a masked mean.

Written from the maths, per pixel and in float64, like every reference here; never imports the
library (a reference that called the implementation would check it against itself).
"""

from __future__ import annotations

import math

import numpy as np

__all__ = ["hat", "rodrigues", "bilinear", "masked_mean"]


def hat(v: np.ndarray) -> np.ndarray:
    """The cross-product matrix ``[v]_x`` (3, 3) of ``v`` (3,): ``hat(v) @ u == cross(v, u)``."""
    return np.array([[0.0, -v[2], v[1]], [v[2], 0.0, -v[0]], [-v[1], v[0], 0.0]])


def rodrigues(w: np.ndarray) -> np.ndarray:
    """Rotation matrix (3, 3) of the axis-angle vector ``w`` (3,), Rodrigues' formula in its
    textbook form ``I + sin(t) K + (1 - cos(t)) K^2`` with ``K = hat(w / t)``, ``t = |w|``
    (the identity below ``t = 1e-12``)."""
    w = np.asarray(w, dtype=np.float64)
    th = float(np.linalg.norm(w))
    if th < 1e-12:
        return np.eye(3)
    K = hat(w / th)
    return np.eye(3) + math.sin(th) * K + (1 - math.cos(th)) * K @ K


def bilinear(image: np.ndarray, x: float, y: float, padding: str = "zeros") -> np.ndarray:
    """Sample a (C, H, W) image at pixel (x, y), pixel centres at integers: the four neighbours,
    out-of-image ones counting as 0 (``"zeros"``); ``"border"`` first clamps (x, y) into
    [0, W-1] x [0, H-1] (what ``grid_sample`` does). Returns (C,) float64."""
    C, H, W = image.shape
    if padding == "border":
        x = min(max(x, 0.0), W - 1.0)
        y = min(max(y, 0.0), H - 1.0)
    x0, y0 = math.floor(x), math.floor(y)
    wx, wy = x - x0, y - y0
    value = np.zeros(C)
    for dy, wgt_y in ((0, 1.0 - wy), (1, wy)):
        for dx, wgt_x in ((0, 1.0 - wx), (1, wx)):
            r, c = y0 + dy, x0 + dx
            if 0 <= r < H and 0 <= c < W:
                value += wgt_y * wgt_x * image[:, r, c]
    return value


def masked_mean(x: np.ndarray, mask: np.ndarray) -> float:
    """``sum(x * mask) / sum(mask)`` over all elements (mask bool or weights; same shape as
    ``x`` or broadcastable); 0 when the mask is empty."""
    m = np.asarray(mask, dtype=np.float64)
    total = m.sum() if m.shape == np.shape(x) else np.broadcast_to(m, np.shape(x)).sum()
    return float((x * m).sum() / total) if total > 0 else 0.0
