"""Plain NumPy references for geomloss.pinhole and geomloss.warp.

Written straight from the maths (paper Eq. 1; docs: Projection and warping), one pixel at a time, in
float64, without looking at the torch code: pixel centres at integers, x = column, bilinear sampling
with zero or border padding done by hand. Sizes in the tests are small, so the loops are fast
enough.
"""

from __future__ import annotations

import numpy as np

from tests.reference.common import bilinear

BEHIND = -1.0e4  # the documented pixel coordinate of points with z <= eps


def pixel_grid_ref(height: int, width: int) -> np.ndarray:
    g = np.zeros((3, height, width))
    for i in range(height):
        for j in range(width):
            g[:, i, j] = (j, i, 1.0)
    return g


def _batched_K(K: np.ndarray, batch: int) -> np.ndarray:
    K = np.asarray(K, dtype=np.float64)
    return np.broadcast_to(K, (batch, 3, 3)) if K.ndim == 2 else K


def backproject_ref(depth: np.ndarray, K: np.ndarray) -> np.ndarray:
    B, _, H, W = depth.shape
    K = _batched_K(K, B)
    out = np.zeros((B, 3, H, W))
    for n in range(B):
        K_inv = np.linalg.inv(K[n])
        for i in range(H):
            for j in range(W):
                out[n, :, i, j] = depth[n, 0, i, j] * (K_inv @ np.array([j, i, 1.0]))
    return out


def project_point_ref(X: np.ndarray, K: np.ndarray, eps: float) -> tuple[float, float, float]:
    """(x, y, z) of one point; (BEHIND, BEHIND) pixels when z <= eps."""
    z = float(X[2])
    if not z > eps:
        return BEHIND, BEHIND, z
    p = K @ X
    return p[0] / p[2], p[1] / p[2], z


def project_ref(points: np.ndarray, K: np.ndarray, eps: float = 1e-3):
    B, _, H, W = points.shape
    K = _batched_K(K, B)
    pix = np.zeros((B, 2, H, W))
    z = np.zeros((B, 1, H, W))
    for n in range(B):
        for i in range(H):
            for j in range(W):
                x, y, zz = project_point_ref(points[n, :, i, j], K[n], eps)
                pix[n, :, i, j] = (x, y)
                z[n, 0, i, j] = zz
    return pix, z


def scale_intrinsics_ref(K: np.ndarray, sx: float, sy: float) -> np.ndarray:
    """Pixel x of the original lands at sx*(x + 0.5) - 0.5 in the resized image."""
    K = np.array(K, dtype=np.float64)
    out = K.copy()
    fx, s, cx = K[..., 0, 0], K[..., 0, 1], K[..., 0, 2]
    fy, cy = K[..., 1, 1], K[..., 1, 2]
    out[..., 0, 0] = sx * fx
    out[..., 0, 1] = sx * s
    out[..., 0, 2] = sx * (cx + 0.5) - 0.5
    out[..., 1, 1] = sy * fy
    out[..., 1, 2] = sy * (cy + 0.5) - 0.5
    return out


#: Sample a (C, H, W) image at pixel (x, y), zero or border padding (:func:`common.bilinear`).
bilinear_ref = bilinear


def sample_ref(tensor: np.ndarray, pixels: np.ndarray, padding: str = "zeros") -> np.ndarray:
    B, C = tensor.shape[:2]
    H, W = pixels.shape[-2:]
    out = np.zeros((B, C, H, W))
    for n in range(B):
        for i in range(H):
            for j in range(W):
                x, y = pixels[n, :, i, j]
                out[n, :, i, j] = bilinear_ref(tensor[n], float(x), float(y), padding)
    return out


def inverse_warp_ref(source, depth, T_st, K_t, K_s=None, padding="zeros", eps=1e-3):
    """Per target pixel: X_t = D K_t^-1 p, X_s = R X_t + t, p_s = pi(K_s X_s), sample the source.

    Returns (image, valid, pixels, projected_depth) as float64 / bool arrays.
    """
    B, C, Hs, Ws = source.shape
    H, W = depth.shape[-2:]
    K_t = _batched_K(K_t, B)
    K_s = K_t if K_s is None else _batched_K(K_s, B)
    image = np.zeros((B, C, H, W))
    valid = np.zeros((B, 1, H, W), dtype=bool)
    pix = np.zeros((B, 2, H, W))
    zs = np.zeros((B, 1, H, W))
    for n in range(B):
        R, t = T_st[n, :3, :3], T_st[n, :3, 3]
        K_t_inv = np.linalg.inv(K_t[n])
        for i in range(H):
            for j in range(W):
                X_t = depth[n, 0, i, j] * (K_t_inv @ np.array([j, i, 1.0]))
                X_s = R @ X_t + t
                x, y, z = project_point_ref(X_s, K_s[n], eps)
                pix[n, :, i, j] = (x, y)
                zs[n, 0, i, j] = z
                valid[n, 0, i, j] = z > eps and 0 <= x <= Ws - 1 and 0 <= y <= Hs - 1
                image[n, :, i, j] = bilinear_ref(source[n], x, y, padding)
    return image, valid, pix, zs
