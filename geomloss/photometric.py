"""Photometric terms of the paper: SSIM, the per-pixel photometric error, edge-aware smoothness.

Paper: Shen et al., *Self-Supervised Learning of Depth and Motion Under Photometric
Inconsistency*, ICCV-W 2019, Eqs. 2–5. The printed SSIM denominator (``μx²μy²`` and ``σx + σy``)
has typos; this module implements the standard SSIM of Wang et al. (2004), see the Losses
overview page of the docs (corrections to the printed equations).

All functions take images ``(B, C, H, W)`` with values in ``[0, 1]`` (the SSIM constants
``c1 = 0.01²`` and ``c2 = 0.03²`` assume a dynamic range of 1), in float32 or float64.
"""

from __future__ import annotations

from typing import NamedTuple

import torch
import torch.nn.functional as F

from geomloss._checks import check_choice, check_mask, check_tensor, in_compute_dtype

__all__ = ["ssim", "photometric_error", "smoothness_loss", "masked_mean"]

C1 = 0.01**2
C2 = 0.03**2


def _box3(t: torch.Tensor) -> torch.Tensor:
    """Mean of each 3×3 window, ``(..., H, W) -> (..., H − 2, W − 2)``: ``avg_pool2d(t, 3, 1)``."""
    rows = t[..., :-2, :] + t[..., 1:-1, :] + t[..., 2:, :]
    return (rows[..., :-2] + rows[..., 1:-1] + rows[..., 2:]) * (1.0 / 9.0)


@in_compute_dtype
def ssim(x: torch.Tensor, y: torch.Tensor, padding: str = "reflect") -> torch.Tensor:
    r"""Structural similarity map on 3×3 box windows (paper Eqs. 2–3, printed typos corrected).

    $$
    \mathrm{SSIM}(x, y) = \frac{(2\mu_x\mu_y + c_1)(2\sigma_{xy} + c_2)}
    {(\mu_x^2 + \mu_y^2 + c_1)(\sigma_x^2 + \sigma_y^2 + c_2)},
    \qquad c_1 = 0.01^2,\ c_2 = 0.03^2,
    $$

    with means, variances and the covariance taken over each 3×3 window with equal weights
    (``σ² = E[x²] − μ²``). This returns the *similarity* (1 for identical windows); the loss
    ``clamp((1 − SSIM)/2, 0, 1)`` is applied inside `photometric_error`. The paper prints
    ``μx²μy²`` and ``σx + σy`` in the denominator: with those SSIM(x, x) ≠ 1, so they are typos.

    The five local means ``[x, y, x², y², xy]`` are separable 3×3 box sums of shifted views
    (equal to ``avg_pool2d(·, 3, 1)``, faster), one per moment, so that the moments of an input
    that needs no gradient (the target image) cost nothing in the backward pass.

    Args:
        x: image ``(B, C, H, W)``, values in ``[0, 1]``.
        y: image ``(B, C, H, W)``, same dtype and device.
        padding: ``"reflect"`` (default, monodepth2) pads one pixel by reflection and keeps
            ``(H, W)`` (needs ``H, W ≥ 2``); ``"valid"`` (the authors' TensorFlow code) keeps only
            the windows that fit, ``(H − 2, W − 2)`` (needs ``H, W ≥ 3``).

    Returns:
        the SSIM map ``(B, C, H, W)``, or ``(B, C, H − 2, W − 2)`` for ``"valid"`` (empty for
        ``B = 0``). float16 / bfloat16 inputs are computed in float32 and returned in their
        dtype (float16's ``x²`` overflows from ``|x| = 256``).

    Example:
        >>> x = torch.rand(2, 3, 8, 10)
        >>> ssim(x, x).allclose(torch.ones(2, 3, 8, 10))
        True
        >>> ssim(x, torch.rand(2, 3, 8, 10), padding="valid").shape
        torch.Size([2, 3, 6, 8])
    """
    sizes: dict[str, int] = {}
    check_tensor(x, "x", ("B", "C", "H", "W"), sizes=sizes)
    check_tensor(y, "y", ("B", "C", "H", "W"), like=x, sizes=sizes)
    check_choice(padding, "padding", ("reflect", "valid"))
    need = 2 if padding == "reflect" else 3
    if min(x.shape[-2:]) < need:
        raise ValueError(
            f"x: padding={padding!r} needs H, W >= {need}, got shape {tuple(x.shape)}"
        )
    return _ssim_with_target(_target_moments(x, padding), y, padding)


class _TargetMoments(NamedTuple):
    """The moments of SSIM's first image ``x`` alone: ``μx`` and ``σx² = E[x²] − μx²`` over each
    3×3 window, and ``μx²``. They depend on no prediction, so an objective that compares several
    synthesised views with one target (two pairs, several depth scales) computes them once."""

    mu_x: torch.Tensor
    mu_xx: torch.Tensor
    var_x: torch.Tensor
    padded: torch.Tensor  # x itself, reflect-padded for padding="reflect"


def _target_moments(x: torch.Tensor, padding: str) -> _TargetMoments:
    """`_TargetMoments` of ``x`` ``(B, C, H, W)`` (checked by the caller)."""
    if padding == "reflect":
        # Squares and products of reflected pixels are the reflected squares and products, so
        # padding the two images once pads all five moments.
        x = F.pad(x, (1, 1, 1, 1), mode="reflect")
    mu_x = _box3(x)
    mu_xx = mu_x * mu_x
    return _TargetMoments(mu_x, mu_xx, _box3(x * x) - mu_xx, x)


def _ssim_with_target(t: _TargetMoments, y: torch.Tensor, padding: str) -> torch.Tensor:
    """`ssim` of the image behind ``t`` and ``y``, bit for bit (the same operations in the same
    order; ``σx² + σy²`` is ``(E[x²] − μx²) + (E[y²] − μy²)`` in both)."""
    if padding == "reflect":
        y = F.pad(y, (1, 1, 1, 1), mode="reflect")
    # Each moment gets its own box filter instead of one convolution over the stacked
    # [x, y, x², y², xy]: the moments of x alone then carry no gradient when x is a fixed target
    # image, so the backward pass touches three moments, not five; and the separable sums of
    # shifted views have a backward of plain additions, where a depthwise convolution's is a slow
    # generic kernel on the CPU (benchmarks/bench_photometric.py times both).
    mu_y, e_yy, e_xy = _box3(y), _box3(y * y), _box3(t.padded * y)
    mu_yy, mu_xy = mu_y * mu_y, t.mu_x * mu_y
    # The denominator is ≥ c1·(c2 − rounding) > 0 for images in [0, 1]: E[x²] − μ² can only go
    # negative by rounding (~1e-7 in float32), far below c2 = 9e-4, so no division by zero.
    num = (2 * mu_xy + C1) * (2 * (e_xy - mu_xy) + C2)
    den = (t.mu_xx + mu_yy + C1) * (t.var_x + (e_yy - mu_yy) + C2)
    return num / den


def _photometric_maps(
    moments: _TargetMoments, target: torch.Tensor, warped: torch.Tensor, padding: str
) -> tuple[torch.Tensor, torch.Tensor]:
    """``mean_c |Ĩ − I|`` and ``mean_c clamp((1 − SSIM)/2, 0, 1)`` ``(B, 1, ·, ·)``: the two
    halves of `photometric_error`, with the target's moments given."""
    l1 = (warped - target).abs().mean(dim=1, keepdim=True)
    dssim = ((1 - _ssim_with_target(moments, warped, padding)) / 2).clamp(0, 1)
    return l1, dssim.mean(dim=1, keepdim=True)


def photometric_error(
    target: torch.Tensor,
    synthesized: torch.Tensor,
    alpha: float = 0.15,
    padding: str = "reflect",
) -> torch.Tensor:
    r"""Per-pixel photometric error: weighted L1 and SSIM dissimilarity (paper Eqs. 2, 3, 5).

    $$
    e(p) = \alpha \,\frac{1}{C}\sum_c |\tilde I_c(p) - I_c(p)|
    + (1 - \alpha)\,\frac{1}{C}\sum_c
    \operatorname{clamp}\!\Big(\frac{1 - \mathrm{SSIM}_c(p)}{2}, 0, 1\Big),
    \qquad \alpha = 0.15.
    $$

    Reduce it with `masked_mean` over the warp's validity mask (or the composite mask).

    With ``padding="valid"`` SSIM exists only where the 3×3 window fits; the returned map still
    has the image's shape ``(B, 1, H, W)`` and is aligned with it (interior pixel ``(i, j)`` is
    the window centred on ``(i, j)``), and the one-pixel border is **0 with zero gradient** (both
    terms). Exclude the border from the mean by setting it to ``False`` in the mask, otherwise
    the zeros count as perfect pixels.

    Args:
        target: the target image ``I`` ``(B, C, H, W)``.
        synthesized: the synthesized (warped) view ``Ĩ`` ``(B, C, H, W)``.
        alpha: weight of the L1 term in ``[0, 1]``.
        padding: SSIM border handling, ``"reflect"`` or ``"valid"`` (see `ssim`).

    Returns:
        the error map ``(B, 1, H, W)``, ≥ 0 (empty for ``B = 0``).

    Example:
        >>> target = torch.rand(2, 3, 8, 10)
        >>> photometric_error(target, target).abs().max() < 1e-6
        tensor(True)
        >>> e = photometric_error(target, torch.rand(2, 3, 8, 10), padding="valid")
        >>> e.shape, bool(e[..., 0, :].eq(0).all())
        (torch.Size([2, 1, 8, 10]), True)
    """
    sizes: dict[str, int] = {}
    check_tensor(target, "target", ("B", "C", "H", "W"), sizes=sizes)
    check_tensor(synthesized, "synthesized", ("B", "C", "H", "W"), like=target, sizes=sizes)
    if isinstance(alpha, bool) or not isinstance(alpha, int | float):
        raise TypeError(f"alpha: expected a number, got {type(alpha).__name__}")
    if not 0.0 <= alpha <= 1.0:
        raise ValueError(f"alpha: expected a value in [0, 1], got {alpha}")
    check_choice(padding, "padding", ("reflect", "valid"))
    need = 2 if padding == "reflect" else 3
    if min(target.shape[-2:]) < need:
        raise ValueError(
            f"target: padding={padding!r} needs H, W >= {need}, got shape {tuple(target.shape)}"
        )
    l1, dssim = _photometric_maps(_target_moments(target, padding), target, synthesized, padding)
    if padding == "reflect":
        return alpha * l1 + (1 - alpha) * dssim
    return F.pad(alpha * l1[..., 1:-1, 1:-1] + (1 - alpha) * dssim, (1, 1, 1, 1))


def smoothness_loss(
    disp: torch.Tensor, image: torch.Tensor, reduction: str = "mean"
) -> torch.Tensor:
    r"""Edge-aware first-order smoothness of a mean-normalised disparity (paper Eq. 4).

    $$
    \bar d = d / \operatorname{mean}(d), \qquad
    L_s = \operatorname{mean}\big(|\partial_x \bar d|\, e^{-\frac1C\sum_c|\partial_x I_c|}\big)
    + \operatorname{mean}\big(|\partial_y \bar d|\, e^{-\frac1C\sum_c|\partial_y I_c|}\big),
    $$

    with forward differences (``∂x`` over the ``H × (W−1)`` horizontal pairs, ``∂y`` over the
    ``(H−1) × W`` vertical ones, each mean over its own pairs and the batch) and the mean of
    ``d`` taken per image. The normalisation makes the term invariant to the scale of ``d``, so it
    cannot be lowered by shrinking the disparity. An image whose disparity has mean 0 is left
    unnormalised (its term is 0 for a zero map), never ``0/0``. An empty batch (``B = 0``)
    gives 0 (with a zero gradient), or an empty map for ``reduction="none"``.

    Args:
        disp: disparity (or depth) ``(B, 1, H, W)``, positive, ``H, W ≥ 2``.
        image: the image ``(B, C, H, W)`` that sets the edge weights.
        reduction: ``"mean"`` for the scalar loss; ``"none"`` for a per-pixel map
            ``(B, 1, H, W)`` for visualisation: the x term of pair ``(j, j+1)`` is put at pixel
            ``j``, the y term of ``(i, i+1)`` at ``i`` (last column / row get no x / y term).
            Its mean is not exactly the scalar (the two terms have different pair counts).

    Returns:
        a scalar, or ``(B, 1, H, W)`` for ``reduction="none"``.

    Example:
        >>> disp, image = torch.rand(2, 1, 8, 10) + 0.1, torch.rand(2, 3, 8, 10)
        >>> loss = smoothness_loss(disp, image)
        >>> loss.shape, bool(torch.isclose(loss, smoothness_loss(5 * disp, image)))
        (torch.Size([]), True)
        >>> smoothness_loss(disp, image, reduction="none").shape
        torch.Size([2, 1, 8, 10])
    """
    sizes: dict[str, int] = {}
    check_tensor(disp, "disp", ("B", 1, "H", "W"), sizes=sizes)
    check_tensor(image, "image", ("B", None, "H", "W"), like=disp, sizes=sizes)
    check_choice(reduction, "reduction", ("mean", "none"))
    if min(disp.shape[-2:]) < 2:
        raise ValueError(f"disp: expected H, W >= 2, got shape {tuple(disp.shape)}")
    mean = disp.mean(dim=(2, 3), keepdim=True)
    # Double-where: the divisor is never 0, so neither the value nor the gradient is 0/0.
    d = disp / torch.where(mean != 0, mean, torch.ones_like(mean))
    wx = torch.exp(-(image[..., :, 1:] - image[..., :, :-1]).abs().mean(dim=1, keepdim=True))
    wy = torch.exp(-(image[..., 1:, :] - image[..., :-1, :]).abs().mean(dim=1, keepdim=True))
    sx = (d[..., :, 1:] - d[..., :, :-1]).abs() * wx
    sy = (d[..., 1:, :] - d[..., :-1, :]).abs() * wy
    if reduction == "none":
        return F.pad(sx, (0, 1, 0, 0)) + F.pad(sy, (0, 0, 0, 1))
    if disp.shape[0] == 0:
        # An empty batch has no pairs: the mean would be 0/0. The sums are 0 and keep the
        # result attached to the graph (a zero, finite gradient).
        return sx.sum() + sy.sum()
    return sx.mean() + sy.mean()


def masked_mean(
    x: torch.Tensor, mask: torch.Tensor | None = None, per_image: bool = False
) -> torch.Tensor:
    r"""Mean of ``x`` over the pixels of ``mask`` (the reduction of Eqs. 5, 8, 9).

    $$
    \operatorname{mean}_M(x) = \frac{\sum_p M(p)\, x(p)}{\sum_p M(p)},
    \quad \text{and } 0 \text{ when } \textstyle\sum_p M(p) = 0,
    $$

    over all pixels and channels (a ``(B, 1, H, W)`` mask applies to every channel). An empty
    mask gives exactly 0 with a zero, finite gradient. Values outside the mask are never
    touched, so ``inf`` / ``NaN`` there (e.g. out-of-view ratios) cannot leak into the result or
    the gradient.

    Args:
        x: values ``(B, C, H, W)``.
        mask: ``bool`` or ``{0, 1}`` float ``(B, 1, H, W)`` or ``(B, C, H, W)``; ``None`` means
            all pixels. Non-negative float weights give the weighted mean (a float mask that
            requires grad gets gradients at its non-zero weights only).
        per_image: return one mean per image ``(B,)`` instead of one over the whole batch.

    Returns:
        a scalar, or ``(B,)`` with ``per_image=True``. An empty batch (``B = 0``) gives 0
        (``(0,)`` per image).

    Example:
        >>> x = torch.arange(8.0).reshape(2, 1, 2, 2)
        >>> mask = x > 5
        >>> masked_mean(x, mask), masked_mean(x, mask, per_image=True)
        (tensor(6.5000), tensor([0.0000, 6.5000]))
        >>> masked_mean(x, torch.zeros_like(mask))
        tensor(0.)
    """
    sizes: dict[str, int] = {}
    check_tensor(x, "x", ("B", "C", "H", "W"), sizes=sizes)
    dims = (1, 2, 3) if per_image else (0, 1, 2, 3)
    if mask is None:
        # An empty batch has no pixels: the sum (0) instead of the mean's 0/0.
        return x.sum(dim=dims) if x.numel() == 0 else x.mean(dim=dims)
    w = check_mask(mask, "mask", x, sizes, channels=x.shape[1])
    num = (torch.where(w != 0, x, torch.zeros_like(x)) * w).sum(dim=dims)
    count = w.sum(dim=dims) * (x.shape[1] // w.shape[1])
    # Where the mask is empty the numerator is exactly 0; dividing by 1 there keeps 0/0 (and its
    # NaN gradient) out of both branches.
    return num / torch.where(count > 0, count, torch.ones_like(count))
