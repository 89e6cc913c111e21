"""Plain NumPy references for ``geomloss.masks``, written from the definitions.

The definitions are those of the composite mask (docs: Photometric losses).

Percentiles use the nearest-rank rule on each image's valid pixels, by sorting them:
* error mask keeps pixels with ``error ≤ e_(k)``, ``k = max(1, ceil(σ_e·n/100))`` (ascending order);
* gradient mask keeps pixels with ``g ≥ g_[k]``, ``k = max(1, ceil((100 − σ_g)·n/100))`` (the k-th
  largest), i.e. the top ``100 − σ_g`` per cent;
* both are restricted to the valid pixels; no valid pixel gives an empty mask.
"""

from __future__ import annotations

import math

import numpy as np


def _keep(values_b: np.ndarray, valid_b: np.ndarray, percent: float, largest: bool) -> np.ndarray:
    vals = [values_b[i, j] for i in range(values_b.shape[0]) for j in range(values_b.shape[1])
            if valid_b[i, j]]
    n = len(vals)
    out = np.zeros(values_b.shape, dtype=bool)
    if n == 0:
        return out
    k = max(1, math.ceil(n * percent / 100))
    k = min(k, n)
    if largest:
        thr = sorted(vals, reverse=True)[k - 1]
    else:
        thr = sorted(vals)[k - 1]
    for i in range(values_b.shape[0]):
        for j in range(values_b.shape[1]):
            if valid_b[i, j]:
                out[i, j] = values_b[i, j] >= thr if largest else values_b[i, j] <= thr
    return out


def error_percentile_mask_ref(error, percentile=90.0, valid=None) -> np.ndarray:
    e = np.asarray(error, dtype=np.float64)
    b_, _, h, w = e.shape
    v = np.ones((b_, 1, h, w), bool) if valid is None else np.asarray(valid) != 0
    out = np.zeros((b_, 1, h, w), bool)
    for b in range(b_):
        out[b, 0] = _keep(e[b, 0], v[b, 0], percentile, largest=False)
    return out


def image_gradient_ref(image) -> np.ndarray:
    """|∇ I| of the channel mean: central differences inside, one-sided at the borders."""
    im = np.asarray(image, dtype=np.float64)
    b_, c_, h, w = im.shape
    out = np.zeros((b_, 1, h, w))
    for b in range(b_):
        g = im[b].sum(0) / c_
        for i in range(h):
            for j in range(w):
                if j == 0:
                    gx = g[i, 1] - g[i, 0]
                elif j == w - 1:
                    gx = g[i, w - 1] - g[i, w - 2]
                else:
                    gx = (g[i, j + 1] - g[i, j - 1]) / 2
                if i == 0:
                    gy = g[1, j] - g[0, j]
                elif i == h - 1:
                    gy = g[h - 1, j] - g[h - 2, j]
                else:
                    gy = (g[i + 1, j] - g[i - 1, j]) / 2
                out[b, 0, i, j] = math.sqrt(gx * gx + gy * gy)
    return out


def gradient_percentile_mask_ref(image, percentile=90.0, valid=None) -> np.ndarray:
    g = image_gradient_ref(image)
    b_, _, h, w = g.shape
    v = np.ones((b_, 1, h, w), bool) if valid is None else np.asarray(valid) != 0
    out = np.zeros((b_, 1, h, w), bool)
    for b in range(b_):
        out[b, 0] = _keep(g[b, 0], v[b, 0], 100 - percentile, largest=True)
    return out


def composite_mask_ref(error, image, valid=None, sigma_e=90.0, sigma_g=90.0) -> np.ndarray:
    e = np.asarray(error)
    v = np.ones(e.shape, bool) if valid is None else np.asarray(valid) != 0
    return (error_percentile_mask_ref(error, sigma_e, v) & gradient_percentile_mask_ref(image, sigma_g, v)
            & v)
