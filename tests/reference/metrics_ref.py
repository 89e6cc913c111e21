"""Plain NumPy references for geomloss.metrics (written from the protocols of the docs' Evaluation
page, independently of the torch code: per-element loops and textbook formulas, no shared helpers
with the library)."""

from __future__ import annotations

import math

import numpy as np

from tests.reference.common import rodrigues

# ----------------------------------------------------------------------------- depth (§5.1–5.2)


def depth_errors_ref(gt: np.ndarray, pred: np.ndarray) -> dict[str, float]:
    """The eight standard errors, one loop over the valid pixels (monodepth2's compute_errors)."""
    g = [float(v) for v in np.asarray(gt, dtype=np.float64).ravel()]
    p = [float(v) for v in np.asarray(pred, dtype=np.float64).ravel()]
    n = len(g)
    abs_rel = sq_rel = se = sle = l10 = 0.0
    a = [0, 0, 0]
    for gi, pi in zip(g, p, strict=True):
        abs_rel += abs(gi - pi) / gi
        sq_rel += (gi - pi) ** 2 / gi
        se += (gi - pi) ** 2
        sle += (math.log(gi) - math.log(pi)) ** 2
        l10 += abs(math.log10(gi) - math.log10(pi))
        thresh = max(gi / pi, pi / gi)
        for k in range(3):
            if thresh < 1.25 ** (k + 1):
                a[k] += 1
    return {
        "abs_rel": abs_rel / n,
        "sq_rel": sq_rel / n,
        "rmse": math.sqrt(se / n),
        "rmse_log": math.sqrt(sle / n),
        "a1": a[0] / n,
        "a2": a[1] / n,
        "a3": a[2] / n,
        "log10": l10 / n,
    }


def crop_bounds_ref(height: int, width: int, kind: str) -> tuple[int, int, int, int]:
    """Garg / Eigen crops as written in monodepth2 / SfMLearner (fractions of the image size)."""
    if kind == "garg":
        fr = (0.40810811, 0.99189189, 0.03594771, 0.96405229)
    else:
        fr = (0.3324324, 0.91351351, 0.0359477, 0.96405229)
    return (int(fr[0] * height), int(fr[1] * height), int(fr[2] * width), int(fr[3] * width))


def resize_bilinear_ref(img: np.ndarray, out_h: int, out_w: int) -> np.ndarray:
    """cv2.INTER_LINEAR semantics (half-pixel centres, edge clamping), one output pixel at a time."""
    in_h, in_w = img.shape
    sy, sx = in_h / out_h, in_w / out_w
    out = np.empty((out_h, out_w), dtype=np.float64)
    for i in range(out_h):
        fy = max((i + 0.5) * sy - 0.5, 0.0)
        y0 = min(int(math.floor(fy)), in_h - 1)
        y1 = min(y0 + 1, in_h - 1)
        wy = fy - y0 if y0 < in_h - 1 else 0.0
        for j in range(out_w):
            fx = max((j + 0.5) * sx - 0.5, 0.0)
            x0 = min(int(math.floor(fx)), in_w - 1)
            x1 = min(x0 + 1, in_w - 1)
            wx = fx - x0 if x0 < in_w - 1 else 0.0
            top = (1 - wx) * img[y0, x0] + wx * img[y0, x1]
            bot = (1 - wx) * img[y1, x0] + wx * img[y1, x1]
            out[i, j] = (1 - wy) * top + wy * bot
    return out


def resize_nearest_ref(img: np.ndarray, out_h: int, out_w: int) -> np.ndarray:
    """Nearest neighbour with the floor(dst * in / out) source index (cv2.INTER_NEAREST)."""
    in_h, in_w = img.shape
    out = np.empty((out_h, out_w), dtype=np.float64)
    for i in range(out_h):
        for j in range(out_w):
            out[i, j] = img[min(int(math.floor(i * in_h / out_h)), in_h - 1),
                            min(int(math.floor(j * in_w / out_w)), in_w - 1)]
    return out


def eigen_eval_ref(
    gts: list[np.ndarray],
    preds: list[np.ndarray],
    min_depth: float = 1e-3,
    max_depth: float = 80.0,
    cap: float | None = 80.0,
    crop: str | None = "garg",
    median_scaling: bool = True,
) -> tuple[dict[str, float], list[float]]:
    """monodepth2's evaluate_depth loop, spelled out."""
    per = []
    ratios = []
    for gt, pred in zip(gts, preds, strict=True):
        gt = np.asarray(gt, dtype=np.float64)
        h, w = gt.shape
        pred = np.asarray(pred, dtype=np.float64)
        if pred.shape != gt.shape:
            pred = resize_bilinear_ref(pred, h, w)
        mask = (gt > min_depth) & (gt < max_depth)
        if crop is not None:
            r0, r1, c0, c1 = crop_bounds_ref(h, w, crop)
            cm = np.zeros_like(mask)
            cm[r0:r1, c0:c1] = True
            mask &= cm
        p = pred[mask]
        g = gt[mask]
        if median_scaling:
            ratio = np.median(g) / np.median(p)
            ratios.append(float(ratio))
            p = p * ratio
        p = np.maximum(p, min_depth)
        if cap is not None:
            p = np.minimum(p, cap)
        per.append(depth_errors_ref(g, p))
    mean = {k: float(np.mean([d[k] for d in per])) for k in per[0]}
    return mean, ratios


# ------------------------------------------------------------------------- SO(3) / trajectories


def so3_log_ref(R: np.ndarray) -> np.ndarray:
    """Rotation vector through the unit quaternion (independent of the library's Rodrigues log)."""
    R = np.asarray(R, dtype=np.float64)
    tr = np.trace(R)
    # Shepperd: pick the largest of (w, x, y, z) to divide by.
    cands = [tr, R[0, 0], R[1, 1], R[2, 2]]
    k = int(np.argmax(cands))
    if k == 0:
        w = math.sqrt(max(1.0 + tr, 0.0)) / 2
        x = (R[2, 1] - R[1, 2]) / (4 * w)
        y = (R[0, 2] - R[2, 0]) / (4 * w)
        z = (R[1, 0] - R[0, 1]) / (4 * w)
    elif k == 1:
        x = math.sqrt(max(1.0 + R[0, 0] - R[1, 1] - R[2, 2], 0.0)) / 2
        w = (R[2, 1] - R[1, 2]) / (4 * x)
        y = (R[0, 1] + R[1, 0]) / (4 * x)
        z = (R[0, 2] + R[2, 0]) / (4 * x)
    elif k == 2:
        y = math.sqrt(max(1.0 - R[0, 0] + R[1, 1] - R[2, 2], 0.0)) / 2
        w = (R[0, 2] - R[2, 0]) / (4 * y)
        x = (R[0, 1] + R[1, 0]) / (4 * y)
        z = (R[1, 2] + R[2, 1]) / (4 * y)
    else:
        z = math.sqrt(max(1.0 - R[0, 0] - R[1, 1] + R[2, 2], 0.0)) / 2
        w = (R[1, 0] - R[0, 1]) / (4 * z)
        x = (R[0, 2] + R[2, 0]) / (4 * z)
        y = (R[1, 2] + R[2, 1]) / (4 * z)
    if w < 0:
        w, x, y, z = -w, -x, -y, -z
    v = np.array([x, y, z])
    s = np.linalg.norm(v)
    if s < 1e-300:
        return np.zeros(3)
    angle = 2 * math.atan2(s, w)
    return v / s * angle


#: Rodrigues' formula, textbook form (:func:`common.rodrigues`).
so3_exp_ref = rodrigues


def random_rotation_ref(rng: np.random.Generator) -> np.ndarray:
    """A uniformly random rotation (QR of a Gaussian matrix, sign-fixed, det +1)."""
    q, r = np.linalg.qr(rng.standard_normal((3, 3)))
    q = q * np.sign(np.diag(r))
    if np.linalg.det(q) < 0:
        q[:, 0] = -q[:, 0]
    return q


def snippet_ate_ref(gt: np.ndarray, pred: np.ndarray) -> float:
    """SfMLearner's compute_ate, verbatim in NumPy."""
    gt = np.asarray(gt, dtype=np.float64)
    pred = np.asarray(pred, dtype=np.float64)
    offset = gt[0] - pred[0]
    pred = pred + offset[None, :]
    scale = np.sum(gt * pred) / np.sum(pred**2)
    err = pred * scale - gt
    return float(np.sqrt(np.sum(err**2)) / gt.shape[0])


def umeyama_ref(x: np.ndarray, y: np.ndarray, with_scale: bool) -> tuple[np.ndarray, np.ndarray, float]:
    """Umeyama (1991), Eqs. 34–43, with explicit sums over the points: y ≈ c R x + t."""
    x = np.asarray(x, dtype=np.float64)
    y = np.asarray(y, dtype=np.float64)
    n = x.shape[0]
    mx = sum(x[i] for i in range(n)) / n
    my = sum(y[i] for i in range(n)) / n
    var_x = sum(float((x[i] - mx) @ (x[i] - mx)) for i in range(n)) / n
    cov = sum(np.outer(y[i] - my, x[i] - mx) for i in range(n)) / n
    U, d, Vt = np.linalg.svd(cov)
    S = np.eye(3)
    if np.linalg.det(U) * np.linalg.det(Vt) < 0:
        S[2, 2] = -1
    R = U @ S @ Vt
    c = float(np.trace(np.diag(d) @ S) / var_x) if with_scale else 1.0
    t = my - c * R @ mx
    return R, t, c


def ape_ref(gt: np.ndarray, est: np.ndarray, with_scale: bool) -> dict[str, float]:
    """evo's APE (translation part) after a Umeyama fit of est onto gt."""
    R, t, c = umeyama_ref(est, gt, with_scale)
    errs = [float(np.linalg.norm(c * R @ est[i] + t - gt[i])) for i in range(len(gt))]
    e = np.array(errs)
    return {
        "rmse": float(np.sqrt(np.mean(e**2))),
        "mean": float(np.mean(e)),
        "median": float(np.median(e)),
        "std": float(np.std(e)),
        "max": float(np.max(e)),
        "scale": c,
    }


def inv_se3_ref(T: np.ndarray) -> np.ndarray:
    R = T[:3, :3]
    t = T[:3, 3]
    out = np.eye(4)
    out[:3, :3] = R.T
    out[:3, 3] = -R.T @ t
    return out


def chain_snippets_ref(T_12: np.ndarray, T_32: np.ndarray) -> np.ndarray:
    """Loop version: motion i (frame i+1 into frame i) is predicted by snippet i (its T_12) and by
    snippet i-1 (the inverse of its T_32); average on SO(3) by the geodesic midpoint."""
    K = T_12.shape[0]
    poses = [np.eye(4)]
    for i in range(K + 1):
        preds = []
        if i <= K - 1:
            preds.append(T_12[i])
        if i >= 1:
            preds.append(inv_se3_ref(T_32[i - 1]))
        if len(preds) == 1:
            M = preds[0].copy()
        else:
            Ra, Rb = preds[0][:3, :3], preds[1][:3, :3]
            M = np.eye(4)
            M[:3, :3] = Ra @ so3_exp_ref(0.5 * so3_log_ref(Ra.T @ Rb))
            M[:3, 3] = 0.5 * (preds[0][:3, 3] + preds[1][:3, 3])
        poses.append(poses[-1] @ M)
    return np.stack(poses)


def rotation_angle_ref(Ra: np.ndarray, Rb: np.ndarray) -> float:
    """Geodesic angle between two rotations via the quaternion log."""
    return float(np.linalg.norm(so3_log_ref(Ra.T @ Rb)))
