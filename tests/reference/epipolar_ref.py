"""Plain NumPy references for geomloss.epipolar (loops, formulas straight from the math).

Written independently of the torch code: the essential matrix from its entries, the epipolar
lines through cross products (E x = t x (R x), E^T y = R^T (y x t)), and a hand-written
per-match bilinear sampler.
"""

from __future__ import annotations

import numpy as np

from tests.reference.common import bilinear, masked_mean


def essential_ref(T: np.ndarray) -> np.ndarray:
    """E = [t]x R for one (4, 4) pose, entry by entry."""
    R, t = T[:3, :3], T[:3, 3]
    tx = np.array([[0.0, -t[2], t[1]], [t[2], 0.0, -t[0]], [-t[1], t[0], 0.0]])
    E = np.zeros((3, 3))
    for i in range(3):
        for j in range(3):
            E[i, j] = sum(tx[i, k] * R[k, j] for k in range(3))
    return E


def _line_dist(point: np.ndarray, line: np.ndarray) -> float:
    """Distance of the homogeneous point (x, y, 1) to the line a x + b y + c = 0 (0 if a=b=0)."""
    n = np.hypot(line[0], line[1])
    if n == 0.0:
        return 0.0
    return abs(line @ point) / n


def symmetric_distance_ref(
    matches: np.ndarray, T: np.ndarray, K_t: np.ndarray, K_s: np.ndarray, units: str
) -> np.ndarray:
    """(B, N) symmetric epipolar distance; T (B,4,4), K (B,3,3). 0 where t = 0."""
    B, N, _ = matches.shape
    out = np.zeros((B, N))
    for b in range(B):
        R, t = T[b, :3, :3], T[b, :3, 3]
        if not np.any(t):
            continue
        Kt_inv, Ks_inv = np.linalg.inv(K_t[b]), np.linalg.inv(K_s[b])
        for i in range(N):
            pt = np.array([matches[b, i, 0], matches[b, i, 1], 1.0])
            ps = np.array([matches[b, i, 2], matches[b, i, 3], 1.0])
            xt, xs = Kt_inv @ pt, Ks_inv @ ps
            line_s = np.cross(t, R @ xt)  # E x_t in calibrated coordinates
            line_t = R.T @ np.cross(xs, t)  # E^T x_s
            if units == "pixel":
                # F = Ks^-T E Kt^-1: lines in pixels are F pt = Ks^-T (E xt), F^T ps = Kt^-T E^T xs
                line_s = Ks_inv.T @ line_s
                line_t = Kt_inv.T @ line_t
                out[b, i] = _line_dist(ps, line_s) + _line_dist(pt, line_t)
            else:
                xs_n, xt_n = xs / xs[2], xt / xt[2]
                out[b, i] = _line_dist(xs_n, line_s) + _line_dist(xt_n, line_t)
    return out


def bilinear_ref(img: np.ndarray, x: float, y: float) -> float:
    """Bilinear sample of a (H, W) map at pixel (x, y); centres at integers, border clamped."""
    return float(bilinear(img[None], x, y, "border")[0])


def reprojection_ref(
    matches: np.ndarray,
    valid: np.ndarray,
    depth: np.ndarray,
    T: np.ndarray,
    K_t: np.ndarray,
    K_s: np.ndarray,
    min_depth: float = 1e-3,
) -> tuple[np.ndarray, np.ndarray]:
    """Per-match residual (B, N) in pixels and the kept mask (valid and in front)."""
    B, N, _ = matches.shape
    r = np.zeros((B, N))
    keep = np.zeros((B, N), dtype=bool)
    for b in range(B):
        for i in range(N):
            if not valid[b, i]:
                continue
            xt, yt, xs, ys = matches[b, i]
            D = bilinear_ref(depth[b, 0], xt, yt)
            X_t = D * (np.linalg.inv(K_t[b]) @ np.array([xt, yt, 1.0]))
            X_s = T[b, :3, :3] @ X_t + T[b, :3, 3]
            if X_s[2] <= min_depth:
                continue
            q = K_s[b] @ X_s
            u, v = q[0] / q[2], q[1] / q[2]
            r[b, i] = np.hypot(u - xs, v - ys)
            keep[b, i] = True
    return r, keep


masked_mean_ref = masked_mean
