"""Plain NumPy references for geomloss.consistency, and an analytic rigid test scene.

Everything here is written from the math (paper Eqs. 1–3, 5, 8, 9; docs: Projection and warping,
Photometric losses, Geometric losses), per image with NumPy, never a copy of the torch code: a
per-pixel inverse warp with a zeros-padded bilinear sampler, SSIM with a reflection-padded 3x3 box
filter, and the Eq. 8 / Eq. 9 reductions.

The scene: a textured plane ``n . X = d`` (world frame) seen by pinhole cameras at known poses;
image and depth are rendered by ray-plane intersection, so the true depth and poses are exact.
"""

from __future__ import annotations

import numpy as np

from tests.reference.common import bilinear, masked_mean, rodrigues

MIN_DEPTH = 1e-3  # the warp's z_s > eps
BOUNDS_SLACK = 1e-3  # the warp's in-bounds slack (px)


# ----------------------------------------------------------------------------- poses and scene
def pose(rotvec, t) -> np.ndarray:
    """4x4 ``[[R, t], [0, 1]]``."""
    T = np.eye(4)
    T[:3, :3] = rodrigues(np.asarray(rotvec, dtype=float))
    T[:3, 3] = np.asarray(t, dtype=float)
    return T


def intrinsics(H: int, W: int, f: float | None = None) -> np.ndarray:
    f = f if f is not None else 0.9 * W
    return np.array([[f, 0.0, (W - 1) / 2], [0.0, f * 1.02, (H - 1) / 2], [0.0, 0.0, 1.0]])


def texture(X: np.ndarray) -> np.ndarray:
    """Smooth 3-channel texture of world points X (..., 3) -> (..., 3) in [0, 1]."""
    x, y = X[..., 0], X[..., 1]
    c0 = 0.5 + 0.25 * np.sin(1.3 * x + 0.4 * y) + 0.15 * np.cos(0.9 * y)
    c1 = 0.5 + 0.3 * np.cos(0.7 * x - 1.1 * y)
    c2 = 0.5 + 0.2 * np.sin(0.5 * x) * np.cos(0.8 * y)
    return np.stack([c0, c1, c2], axis=-1)


PLANE = (np.array([0.1, -0.15, 1.0]) / np.linalg.norm([0.1, -0.15, 1.0]), 6.0)


def ray_depth(T_cw: np.ndarray, K: np.ndarray, px: np.ndarray, plane=PLANE) -> np.ndarray:
    """Depth z (camera frame) of the plane along the rays of pixels ``px`` (..., 2).

    ``T_cw`` maps world points into the camera frame.
    """
    n, d = plane
    R, t = T_cw[:3, :3], T_cw[:3, 3]
    C = -R.T @ t  # camera centre in the world
    p = np.concatenate([px, np.ones(px.shape[:-1] + (1,))], axis=-1)
    r = p @ np.linalg.inv(K).T  # rays with z = 1 in the camera frame
    dirs = r @ R  # = (R^T r) per row, world directions
    return (d - n @ C) / (dirs @ n)


def render(T_cw: np.ndarray, K: np.ndarray, H: int, W: int, plane=PLANE):
    """Image (3, H, W) and depth (1, H, W) of the textured plane seen from ``T_cw``."""
    ys, xs = np.mgrid[0:H, 0:W].astype(float)
    px = np.stack([xs, ys], axis=-1)
    z = ray_depth(T_cw, K, px, plane)
    p = np.concatenate([px, np.ones((H, W, 1))], axis=-1)
    X_c = z[..., None] * (p @ np.linalg.inv(K).T)
    X_w = (X_c - T_cw[:3, 3]) @ T_cw[:3, :3]  # R^T (X_c - t)
    img = texture(X_w).transpose(2, 0, 1)
    return img, z[None]


def scene_matches(T_tw, T_sw, K, H, W, N, rng, margin=3.0):
    """N exact matches (N, 4) of plane points seen in both views (non-integer target pixels)."""
    out = []
    while len(out) < N:
        pt = rng.uniform([margin, margin], [W - 1 - margin, H - 1 - margin])
        z = ray_depth(T_tw, K, pt)
        X_t = z * (np.linalg.inv(K) @ np.array([pt[0], pt[1], 1.0]))
        T_st = T_sw @ np.linalg.inv(T_tw)
        X_s = T_st[:3, :3] @ X_t + T_st[:3, 3]
        q = K @ X_s
        ps = q[:2] / q[2]
        if X_s[2] > 0 and 0 <= ps[0] <= W - 1 and 0 <= ps[1] <= H - 1:
            out.append([pt[0], pt[1], ps[0], ps[1]])
    return np.array(out)


# ----------------------------------------------------------------------------- samplers, warp
def bilinear_zeros(img: np.ndarray, x: float, y: float) -> np.ndarray:
    """Sample (C, H, W) at (x, y), centres at integers, out-of-image taps read 0 (grid_sample
    ``padding_mode="zeros"``, ``align_corners=True``)."""
    return bilinear(img, x, y, "zeros")


def warp_ref(source: np.ndarray, depth_t: np.ndarray, T_st: np.ndarray, K_t, K_s):
    """Inverse warp of one image: source (C, H, W) resampled at the projections of the target
    pixels; returns (image (C,H,W), valid (H,W), projected depth z_s (H,W))."""
    C, H, W = source.shape
    out = np.zeros((C, H, W))
    valid = np.zeros((H, W), dtype=bool)
    zs = np.zeros((H, W))
    Kt_inv = np.linalg.inv(K_t)
    for v in range(H):
        for u in range(W):
            X = depth_t[0, v, u] * (Kt_inv @ np.array([u, v, 1.0]))
            Xs = T_st[:3, :3] @ X + T_st[:3, 3]
            zs[v, u] = Xs[2]
            if Xs[2] <= MIN_DEPTH:
                continue
            q = K_s @ Xs
            x, y = q[0] / q[2], q[1] / q[2]
            out[:, v, u] = bilinear_zeros(source, x, y)
            e = BOUNDS_SLACK
            valid[v, u] = -e <= x <= W - 1 + e and -e <= y <= H - 1 + e
    return out, valid, zs


# ----------------------------------------------------------------------------- photometric
def _box3_reflect(x: np.ndarray) -> np.ndarray:
    """3x3 mean with reflection padding of one (H, W) map."""
    p = np.pad(x, 1, mode="reflect")
    H, W = x.shape
    return sum(p[dy : dy + H, dx : dx + W] for dy in range(3) for dx in range(3)) / 9.0


def photometric_ref(target: np.ndarray, synth: np.ndarray, alpha: float = 0.15) -> np.ndarray:
    """(H, W) per-pixel alpha*L1 + (1-alpha)*clamp((1-SSIM)/2) averaged over channels."""
    c1, c2 = 0.01**2, 0.03**2
    l1 = np.abs(target - synth).mean(0)
    ls = []
    for x, y in zip(target, synth, strict=True):
        mx, my = _box3_reflect(x), _box3_reflect(y)
        sx = _box3_reflect(x * x) - mx**2
        sy = _box3_reflect(y * y) - my**2
        sxy = _box3_reflect(x * y) - mx * my
        s = ((2 * mx * my + c1) * (2 * sxy + c2)) / ((mx**2 + my**2 + c1) * (sx + sy + c2))
        ls.append(np.clip((1 - s) / 2, 0, 1))
    return alpha * l1 + (1 - alpha) * np.mean(ls, axis=0)


# ----------------------------------------------------------------------------- Eq. 8 and 9
def normalize_depth_ref(depth: np.ndarray) -> np.ndarray:
    return np.stack([d / d.mean() for d in depth])


def scale_ratio_ref(depth_t: np.ndarray, depth_w: np.ndarray, mask: np.ndarray) -> np.ndarray:
    out = []
    for dt, dw, m in zip(depth_t, depth_w, mask, strict=True):
        m = m.astype(float)
        out.append(1.0 if m.sum() == 0 else (dt * m).mean() / (dw * m).mean())
    return np.array(out)


masked_mean_ref = masked_mean


def depth_consistency_ref(depth_t, depth_w, mask, variant="mean_aligned", zs=None, scale=None):
    """(loss, per-pixel map (B,1,H,W) zeroed outside the mask)."""
    maps = np.zeros(depth_t.shape)
    for b in range(depth_t.shape[0]):
        m = mask[b].astype(bool)
        if variant == "mean_aligned":
            if scale is None:
                s = scale_ratio_ref(depth_t[b : b + 1], depth_w[b : b + 1], mask[b : b + 1])[0]
            else:
                s = scale[b]
            e = np.abs(s * depth_w[b] - depth_t[b])
        else:
            den = depth_w[b] + zs[b]
            e = np.where(den > 0, np.abs(depth_w[b] - zs[b]) / np.where(den > 0, den, 1), 0)
        maps[b] = np.where(m, e, 0.0)
    return masked_mean_ref(maps, mask), maps


def multiview_ref(I1, I3, D1, D3, T31, K, s1, s3, alpha=0.15, variant="mean_aligned",
                  depth_part=True):
    """Eq. 9 summed over both directions; inputs per batch (B, ...). ``depth_part=False``
    drops the depth difference from the per-pixel error (photometric part only)."""
    total = 0.0
    B = I1.shape[0]
    maps = np.zeros((B, 2) + I1.shape[2:])
    for direction in range(2):
        num = den = 0.0
        for b in range(B):
            Da, Db = s1[b] * D1[b], s3[b] * D3[b]
            Ia, Ib, T = I1[b], I3[b], T31[b]
            if direction == 1:
                Da, Db, Ia, Ib, T = Db, Da, I3[b], I1[b], np.linalg.inv(T31[b])
            src = np.concatenate([Ib, Db], axis=0)
            w, valid, zs = warp_ref(src, Da, T, K[b], K[b])
            C = Ia.shape[0]
            if variant == "mean_aligned":
                de = np.abs(Da[0] - w[C])
            else:
                de = np.zeros_like(zs)
                for v in range(zs.shape[0]):
                    for u in range(zs.shape[1]):
                        total_depth = w[C, v, u] + zs[v, u]
                        if valid[v, u] and total_depth > 0:
                            de[v, u] = abs(w[C, v, u] - zs[v, u]) / total_depth
            e = photometric_ref(Ia, w[:C], alpha) + (de if depth_part else 0.0)
            maps[b, direction] = np.where(valid, e, 0.0)
            num += maps[b, direction].sum()
            den += valid.sum()
        total += num / den if den > 0 else 0.0
    return total, maps
