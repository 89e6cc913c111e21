"""Plain NumPy references for ``geomloss.photometric`` (written from the math, not from the code).

Everything works on float64 NumPy arrays with explicit loops over the 3×3 windows and an explicit
reflection padding, so that a reader can check each line against the paper's Eqs. 2–5 as
corrected in the docs (Losses overview; Photometric losses).
"""

from __future__ import annotations

import numpy as np

C1 = 0.01**2
C2 = 0.03**2
BOX = np.full((3, 3), 1.0 / 9.0)


def reflect_index(i: int, n: int) -> int:
    """Index of the reflected sample (edge not repeated, as torch's / numpy's 'reflect')."""
    if i < 0:
        return -i
    if i > n - 1:
        return 2 * (n - 1) - i
    return i


def reflect_pad(a: np.ndarray) -> np.ndarray:
    """Pad a 2-D array by one pixel on each side by reflection: row -1 is row 1, row H is row H-2."""
    h, w = a.shape
    out = np.empty((h + 2, w + 2))
    for i in range(-1, h + 1):
        for j in range(-1, w + 1):
            out[i + 1, j + 1] = a[reflect_index(i, h), reflect_index(j, w)]
    return out


def ssim_ref(x: np.ndarray, y: np.ndarray, padding: str = "reflect", window=BOX) -> np.ndarray:
    """SSIM map of (B, C, H, W) arrays on 3×3 windows with weights ``window`` (box by default).

    ``SSIM = (2 μx μy + c1)(2 σxy + c2) / ((μx² + μy² + c1)(σx² + σy² + c2))`` with the (weighted)
    moments computed in centred form, σ² = Σ w (x − μ)², on each window.
    """
    x = np.asarray(x, dtype=np.float64)
    y = np.asarray(y, dtype=np.float64)
    b_, c_, h, w = x.shape
    oh, ow = (h, w) if padding == "reflect" else (h - 2, w - 2)
    out = np.empty((b_, c_, oh, ow))
    for b in range(b_):
        for c in range(c_):
            if padding == "reflect":
                xp, yp = reflect_pad(x[b, c]), reflect_pad(y[b, c])
            else:
                xp, yp = x[b, c], y[b, c]
            for i in range(oh):
                for j in range(ow):
                    mx = my = 0.0
                    for di in range(3):
                        for dj in range(3):
                            mx += window[di, dj] * xp[i + di, j + dj]
                            my += window[di, dj] * yp[i + di, j + dj]
                    vx = vy = cxy = 0.0
                    for di in range(3):
                        for dj in range(3):
                            ex = xp[i + di, j + dj] - mx
                            ey = yp[i + di, j + dj] - my
                            vx += window[di, dj] * ex * ex
                            vy += window[di, dj] * ey * ey
                            cxy += window[di, dj] * ex * ey
                    num = (2 * mx * my + C1) * (2 * cxy + C2)
                    den = (mx * mx + my * my + C1) * (vx + vy + C2)
                    out[b, c, i, j] = num / den
    return out


def photometric_error_ref(
    target: np.ndarray, synthesized: np.ndarray, alpha: float = 0.15, padding: str = "reflect"
) -> np.ndarray:
    """Per-pixel ``α·mean_c|Ĩ − I| + (1 − α)·mean_c clamp((1 − SSIM)/2, 0, 1)``, shape (B, 1, H, W).

    With ``padding="valid"`` the SSIM map is two pixels smaller; the one-pixel border of the
    returned map is 0 (the library's documented convention: the border carries no error).
    """
    t = np.asarray(target, dtype=np.float64)
    s = np.asarray(synthesized, dtype=np.float64)
    b_, c_, h, w = t.shape
    sim = ssim_ref(t, s, padding)
    off = 0 if padding == "reflect" else 1
    out = np.zeros((b_, 1, h, w))
    for b in range(b_):
        for i in range(off, h - off):
            for j in range(off, w - off):
                l1 = sum(abs(s[b, c, i, j] - t[b, c, i, j]) for c in range(c_)) / c_
                ls = 0.0
                for c in range(c_):
                    d = (1.0 - sim[b, c, i - off, j - off]) / 2.0
                    ls += min(max(d, 0.0), 1.0)
                ls /= c_
                out[b, 0, i, j] = alpha * l1 + (1 - alpha) * ls
    return out


def smoothness_ref(disp: np.ndarray, image: np.ndarray, reduction: str = "mean"):
    """Edge-aware first-order smoothness (Eq. 4) on d̄ = d / mean(d) per image.

    ``mean(|∂x d̄| e^{−mean_c|∂x I|}) + mean(|∂y d̄| e^{−mean_c|∂y I|})`` with forward differences;
    ``reduction="none"`` returns the x term placed at its left pixel plus the y term at its upper
    pixel, shape (B, 1, H, W) (last column / last row receive no x / y term).
    """
    d = np.asarray(disp, dtype=np.float64)
    im = np.asarray(image, dtype=np.float64)
    b_, c_, h, w = im.shape
    sx = sy = 0.0
    out = np.zeros((b_, 1, h, w))
    for b in range(b_):
        m = d[b, 0].sum() / (h * w)
        dn = d[b, 0] / m if m != 0 else d[b, 0]
        for i in range(h):
            for j in range(w):
                if j + 1 < w:
                    g = sum(abs(im[b, c, i, j + 1] - im[b, c, i, j]) for c in range(c_)) / c_
                    v = abs(dn[i, j + 1] - dn[i, j]) * np.exp(-g)
                    sx += v
                    out[b, 0, i, j] += v
                if i + 1 < h:
                    g = sum(abs(im[b, c, i + 1, j] - im[b, c, i, j]) for c in range(c_)) / c_
                    v = abs(dn[i + 1, j] - dn[i, j]) * np.exp(-g)
                    sy += v
                    out[b, 0, i, j] += v
    if reduction == "none":
        return out
    return sx / (b_ * h * (w - 1)) + sy / (b_ * (h - 1) * w)


def masked_mean_ref(x: np.ndarray, mask=None, per_image: bool = False):
    """Mean of x over the mask's pixels (mask broadcast over channels); an empty mask gives 0."""
    x = np.asarray(x, dtype=np.float64)
    b_, c_, h, w = x.shape
    if mask is None:
        mask = np.ones((b_, 1, h, w))
    mask = np.asarray(mask, dtype=np.float64)
    sums = np.zeros(b_)
    counts = np.zeros(b_)
    for b in range(b_):
        for c in range(c_):
            mc = 0 if mask.shape[1] == 1 else c
            for i in range(h):
                for j in range(w):
                    if mask[b, mc, i, j] != 0:
                        sums[b] += mask[b, mc, i, j] * x[b, c, i, j]
                        counts[b] += mask[b, mc, i, j]
    if per_image:
        return np.array([s / n if n > 0 else 0.0 for s, n in zip(sums, counts, strict=True)])
    total = counts.sum()
    return sums.sum() / total if total > 0 else 0.0
