"""Plain NumPy reference of the total objective (Eq. 10), assembled from the per-term references.

Each term is recomputed with the independent NumPy references of its module (per-pixel warps,
loop-based SSIM, per-match epipolar geometry), then reduced exactly as the objective's docstring
states: masked means over the whole batch, the mean of the two source pairs, the multi-view term
summed over its two directions.
"""

from __future__ import annotations

import numpy as np

from tests.reference import consistency_ref as cr
from tests.reference import epipolar_ref as er
from tests.reference import masks_ref as mr
from tests.reference import photometric_ref as pr
from tests.reference.common import masked_mean

WEIGHTS = {
    "pixel": 0.15,
    "ssim": 0.85,
    "smooth": 0.1,
    "epipolar": 0.001,
    "reprojection": 0.001,
    "depth": 0.1,
    "multiview": 0.1,
}


def _min_reprojection(per_pair, target: np.ndarray, use_mask: bool) -> tuple[float, float]:
    (l1_a, ds_a, v_a), (l1_b, ds_b, v_b) = per_pair
    l1, ds, err = np.zeros_like(l1_a), np.zeros_like(l1_a), np.zeros_like(l1_a)
    valid = np.zeros(l1_a.shape, dtype=bool)
    for idx in np.ndindex(*l1_a.shape):
        candidates = [(0.15 * l1 + 0.85 * d, l1, d) for l1, d, v in
                      ((l1_a[idx], ds_a[idx], v_a[idx]), (l1_b[idx], ds_b[idx], v_b[idx])) if v]
        if not candidates:
            continue
        best = min(candidates, key=lambda c: c[0])  # min keeps the first of equal errors
        err[idx], l1[idx], ds[idx] = best
        valid[idx] = True
    mask = mr.composite_mask_ref(err, target, valid) if use_mask else valid
    return masked_mean(l1, mask), masked_mean(ds, mask)


def objective_ref(
    images: np.ndarray,
    depths: np.ndarray,
    T_12: np.ndarray,
    T_32: np.ndarray,
    K: np.ndarray,
    matches: np.ndarray | None,
    valid: np.ndarray | None,
    terms: set[str],
    use_mask: bool,
    normalize: bool = True,
    min_reprojection: bool = False,
    multiview_depth_part: bool = True,
    shared_valid: bool = False,
) -> dict[str, float]:
    """images (B,3,C,H,W), depths (B,3,1,H,W), T (B,4,4), K (B,3,3), matches (B,2,N,4).

    ``normalize``: divide each frame's depth map by its own mean first (Sec. 3.3).
    ``min_reprojection``: ``pixel`` and ``ssim`` from the source with the lower photometric
    error at each pixel (looked up pixel by pixel; frame 1 on ties), over the pixels where
    either source is valid (times the composite mask of the minimum error with ``use_mask``).
    ``multiview_depth_part``: keep the depth difference in the multi-view error (Eq. 9).
    ``shared_valid``: the photometric and depth terms of both pairs over the pixels valid in
    both warps (the scale ratios keep each warp's own valid pixels).
    """
    B = images.shape[0]
    if normalize:
        depths = depths.astype(float).copy()
        for b in range(B):
            for f in range(3):
                depths[b, f] = depths[b, f] / np.mean(depths[b, f])
    target, d_t = images[:, 1], depths[:, 1]
    out = {"pixel": 0.0, "ssim": 0.0, "depth": 0.0}
    ratios, per_pair, warped = [], [], []
    for k, (src, T) in enumerate(((0, T_12), (2, T_32))):
        l1 = np.zeros((B, 1) + target.shape[2:])
        ds = np.zeros_like(l1)
        wd = np.zeros_like(l1)
        valid_px = np.zeros(l1.shape, dtype=bool)
        for b in range(B):
            stacked = np.concatenate([images[b, src], depths[b, src]], axis=0)
            w, v, _ = cr.warp_ref(stacked, d_t[b], T[b], K[b], K[b])
            C = target.shape[1]
            l1[b, 0] = cr.photometric_ref(target[b], w[:C], alpha=1.0)
            ds[b, 0] = cr.photometric_ref(target[b], w[:C], alpha=0.0)
            wd[b, 0] = w[C]
            valid_px[b, 0] = v
        warped.append((l1, ds, wd, valid_px))
    both = warped[0][3] & warped[1][3]
    for l1, ds, wd, valid_px in warped:
        usable = both if shared_valid else valid_px
        mask = usable
        if use_mask:
            error = 0.15 * l1 + 0.85 * ds
            mask = mr.composite_mask_ref(error, target, usable)
        out["pixel"] += masked_mean(l1, mask) / 2
        out["ssim"] += masked_mean(ds, mask) / 2
        per_pair.append((l1, ds, usable))
        ratio = cr.scale_ratio_ref(d_t, wd, valid_px)
        ratios.append(ratio)
        loss, _ = cr.depth_consistency_ref(d_t, wd, mask, scale=ratio)
        out["depth"] += loss / 2
    if min_reprojection:
        out["pixel"], out["ssim"] = _min_reprojection(per_pair, target, use_mask)
    T_31 = np.stack([T_32[b] @ np.linalg.inv(T_12[b]) for b in range(B)])
    out["multiview"], _ = cr.multiview_ref(
        images[:, 0], images[:, 2], depths[:, 0], depths[:, 2], T_31, K, ratios[0], ratios[1],
        depth_part=multiview_depth_part,
    )
    out["smooth"] = float(pr.smoothness_ref(1.0 / d_t, target))
    if matches is not None:
        epi = rep = 0.0
        for k, T in enumerate((T_12, T_32)):
            d = er.symmetric_distance_ref(matches[:, k], T, K, K, "pixel")
            epi += er.masked_mean_ref(d, valid[:, k]) / 2
            r, keep = er.reprojection_ref(matches[:, k], valid[:, k], d_t, T, K, K)
            rep += er.masked_mean_ref(r, keep) / 2
        out["epipolar"], out["reprojection"] = epi, rep
    out = {k: v for k, v in out.items() if k in terms}
    out["total"] = sum(WEIGHTS[k] * v for k, v in out.items())
    return out
