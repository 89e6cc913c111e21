"""The paper's composite pixel-selection mask (docs: Photometric losses; final refinement stage).

Per image: drop the pixels whose photometric error is above the ``σ_e``-th percentile, keep the
pixels whose image-gradient magnitude is in the top ``100 − σ_g`` per cent, and multiply with the
warp's validity mask. Percentiles are taken over each image's *valid* pixels with the
nearest-rank rule, and thresholds are computed without gradient (the masks are ``bool``), so a
loss reduced over the mask with `masked_mean` stays differentiable in
the selected pixels.

Thresholds come from ``torch.kthvalue`` on a flattened per-image view (linear time;
``torch.quantile`` sorts). Without a validity mask every image has the same pixel count, so the
rank ``k`` is a Python number known from the shape and nothing synchronises with the device.
With a validity mask each image has its own count ``n_b`` and rank ``k_b``; ``kthvalue`` takes
only a Python ``k``, so:

* on the CPU the counts are read once (``tolist``; there is no device to wait for) and each image
  gets one linear-time ``kthvalue``;
* on an accelerator, reading the counts would be a host sync that stalls the queue, so the rows
  are sorted (``O(N log N)``, but fast there) and ``k_b`` is gathered on the device: no sync.
"""

from __future__ import annotations

import math

import torch

from geomloss._checks import check_mask, check_tensor

__all__ = ["error_percentile_mask", "gradient_percentile_mask", "composite_mask"]


def _check_percent(value: object, name: str) -> float:
    if isinstance(value, bool) or not isinstance(value, int | float):
        raise TypeError(f"{name}: expected a number in [0, 100], got {type(value).__name__}")
    if not 0.0 <= value <= 100.0:
        raise ValueError(f"{name}: expected a value in [0, 100], got {value}")
    return float(value)


def _check_valid(valid: torch.Tensor | None, like: torch.Tensor, sizes: dict[str, int]):
    if valid is None:
        return None
    return check_mask(valid, "valid", like, sizes) != 0


def _rank(n: int, percent: float) -> int:
    """Nearest-rank position of the ``percent``-th percentile among ``n`` values (1-based, ≥ 1)."""
    return min(max(1, math.ceil(n * percent / 100)), max(n, 1))


def _kth_smallest(
    values: torch.Tensor, valid: torch.Tensor | None, percent: float, use_sort: bool
) -> torch.Tensor:
    """Per-row nearest-rank ``percent``-th percentile of ``values`` ``(B, N)`` over ``valid``.

    Returns ``(B, 1)``. Invalid entries are filled with ``+inf`` so that they rank last and are
    never selected while ``k_b ≤ n_b``; a row without valid entries returns ``+inf`` (its mask is
    emptied by ``valid`` afterwards).
    """
    if valid is None:
        return values.kthvalue(_rank(values.shape[1], percent), dim=1, keepdim=True).values
    filled = torch.where(valid, values, torch.full_like(values, math.inf))
    if use_sort:
        n = valid.sum(dim=1, keepdim=True)
        # Same arithmetic as _rank (n·p first, then /100) so both paths pick the same rank.
        k = torch.ceil(n.to(torch.float64) * percent / 100).long()
        k = torch.minimum(k.clamp_min(1), n.clamp_min(1))
        return filled.sort(dim=1).values.gather(1, k - 1)
    counts = valid.sum(dim=1).tolist()  # CPU tensor: no device to synchronise with
    rows = [
        filled[b].kthvalue(_rank(n, percent), keepdim=True).values for b, n in enumerate(counts)
    ]
    return torch.stack(rows)


def _keep_lowest(values: torch.Tensor, percent: float, valid: torch.Tensor | None) -> torch.Tensor:
    """Bool mask of the pixels with ``values ≤`` the per-image percentile (ties kept)."""
    if values.numel() == 0:
        # B = 0 (or an empty image): nothing to rank, and reshape(0, -1) is ambiguous.
        return torch.zeros(values.shape, dtype=torch.bool, device=values.device)
    b = values.shape[0]
    flat = values.detach().reshape(b, -1)
    vflat = None if valid is None else valid.reshape(b, -1)
    thr = _kth_smallest(flat, vflat, percent, use_sort=values.device.type != "cpu")
    keep = flat <= thr
    if vflat is not None:
        keep = keep & vflat
    return keep.reshape(values.shape)


def _image_gradient_magnitude(image: torch.Tensor) -> torch.Tensor:
    r"""Gradient magnitude of the channel mean, ``|∇ Ī| = sqrt((∂x Ī)² + (∂y Ī)²)``.

    ``Ī`` is the mean over channels; ``∂`` are central differences ``(Ī[j+1] − Ī[j−1]) / 2`` inside
    and one-sided differences ``Ī[1] − Ī[0]`` / ``Ī[W−1] − Ī[W−2]`` at the borders (the rule of
    ``numpy.gradient`` / ``torch.gradient``), so every pixel gets a value.

    Args:
        image: ``(B, C, H, W)``, ``H, W ≥ 2``.

    Returns:
        ``(B, 1, H, W)``.

    Example:
        >>> ramp = torch.arange(5.0).expand(1, 3, 4, 5)  # I = x
        >>> _image_gradient_magnitude(ramp).unique()
        tensor([1.])
    """
    check_tensor(image, "image", ("B", None, "H", "W"))
    if min(image.shape[-2:]) < 2:
        raise ValueError(f"image: expected H, W >= 2, got shape {tuple(image.shape)}")
    gray = image.mean(dim=1, keepdim=True)
    # Slices instead of torch.gradient, which is much slower on the CPU for the same numbers.
    gx = torch.cat(
        [
            gray[..., :, 1:2] - gray[..., :, 0:1],
            (gray[..., :, 2:] - gray[..., :, :-2]) / 2,
            gray[..., :, -1:] - gray[..., :, -2:-1],
        ],
        dim=3,
    )
    gy = torch.cat(
        [
            gray[..., 1:2, :] - gray[..., 0:1, :],
            (gray[..., 2:, :] - gray[..., :-2, :]) / 2,
            gray[..., -1:, :] - gray[..., -2:-1, :],
        ],
        dim=2,
    )
    return torch.sqrt(gx * gx + gy * gy)


def error_percentile_mask(
    error: torch.Tensor, percentile: float = 90.0, valid: torch.Tensor | None = None
) -> torch.Tensor:
    r"""Drop each image's highest errors: keep ``error ≤`` its ``percentile``-th percentile.

    The threshold of image ``b`` is the ``k``-th smallest error among its ``n`` valid pixels,
    ``k = max(1, ⌈percentile·n/100⌉)`` (nearest rank), so with distinct values exactly ``k``
    pixels survive (90 → the highest 10 % are dropped); ties at the threshold are kept. The
    threshold is computed without gradient. This is the ``σ_e`` half of the composite mask
    (docs: Photometric losses).

    Args:
        error: per-pixel error ``(B, 1, H, W)``, e.g. from
            `photometric_error`.
        percentile: ``σ_e`` in ``[0, 100]``.
        valid: ``bool`` / ``{0, 1}`` float ``(B, 1, H, W)``; the percentile is taken over the valid
            pixels only and the result is ``False`` outside them. ``None``: all pixels.

    Returns:
        ``bool`` mask ``(B, 1, H, W)``; empty for an image without valid pixels, and
        ``(0, 1, H, W)`` for an empty batch.

    Example:
        >>> error = torch.arange(20.0).reshape(1, 1, 4, 5)
        >>> int(error_percentile_mask(error, 90).sum())  # the two largest errors are dropped
        18
    """
    sizes: dict[str, int] = {}
    check_tensor(error, "error", ("B", 1, "H", "W"), sizes=sizes)
    p = _check_percent(percentile, "percentile")
    return _keep_lowest(error, p, _check_valid(valid, error, sizes))


def gradient_percentile_mask(
    image: torch.Tensor, percentile: float = 90.0, valid: torch.Tensor | None = None
) -> torch.Tensor:
    r"""Keep each image's strongest edges: gradient magnitude in the top ``100 − percentile`` %.

    The gradient magnitude is that of the channel mean ``Ī``, ``sqrt((∂x Ī)² + (∂y Ī)²)``, with
    central differences ``(Ī[j+1] − Ī[j−1]) / 2`` inside and one-sided differences at the borders
    (the rule of ``numpy.gradient``), so every pixel has a value. The
    threshold of image ``b`` is the ``k``-th *largest* magnitude among its ``n`` valid pixels,
    ``k = max(1, ⌈(100 − percentile)·n/100⌉)``, and pixels ``≥`` it are kept (90 → about 10 %
    kept; ties kept, so a constant image keeps every pixel). Computed without gradient. This is
    the ``σ_g`` half of the composite mask (docs: Photometric losses).

    Args:
        image: ``(B, C, H, W)``, ``H, W ≥ 2``.
        percentile: ``σ_g`` in ``[0, 100]``.
        valid: ``bool`` / ``{0, 1}`` float ``(B, 1, H, W)``; the percentile is taken over the valid
            pixels only and the result is ``False`` outside them. ``None``: all pixels.

    Returns:
        ``bool`` mask ``(B, 1, H, W)``; empty for an image without valid pixels, and
        ``(0, 1, H, W)`` for an empty batch.

    Example:
        >>> image = torch.zeros(1, 3, 10, 10)
        >>> image[..., 5:] = 1.0  # one vertical edge
        >>> keep = gradient_percentile_mask(image, 80)  # keep the top 20 % = the edge columns 4, 5
        >>> keep[0, 0, 0].int().tolist()
        [0, 0, 0, 0, 1, 1, 0, 0, 0, 0]
    """
    sizes: dict[str, int] = {}
    check_tensor(image, "image", ("B", None, "H", "W"), sizes=sizes)
    p = _check_percent(percentile, "percentile")
    valid_b = _check_valid(valid, image, sizes)
    with torch.no_grad():
        magnitude = _image_gradient_magnitude(image)
    # The k-th largest of g is minus the k-th smallest of −g: one selection routine for both.
    return _keep_lowest(-magnitude, 100.0 - p, valid_b)


def composite_mask(
    error: torch.Tensor,
    image: torch.Tensor,
    valid: torch.Tensor | None = None,
    sigma_e: float = 90.0,
    sigma_g: float = 90.0,
) -> torch.Tensor:
    r"""The paper's composite mask: low error **and** strong gradient **and** valid.

    See the Photometric losses page of the docs (composite mask).

    $$
    M = [\,e \le P_{\sigma_e}(e)\,]
    \cdot [\,|\nabla \bar I| \ge P^{\downarrow}_{100-\sigma_g}(|\nabla \bar I|)\,]
    \cdot M_{\text{valid}},
    $$

    with ``P`` the nearest-rank percentile over the image's valid pixels and ``P↓`` the same rank
    counted from the largest value, i.e. `error_percentile_mask` ``∧``
    `gradient_percentile_mask` ``∧ valid``, both percentiles taken per image over the
    valid pixels, without gradient. With the defaults (90, 90) at most about 10 % of the valid
    pixels remain.

    Args:
        error: per-pixel photometric error ``(B, 1, H, W)``.
        image: the target image ``(B, C, H, W)`` whose gradients select pixels.
        valid: the validity mask ``(B, 1, H, W)`` (``bool`` / ``{0, 1}`` float) or ``None``.
        sigma_e: error percentile ``σ_e`` in ``[0, 100]``.
        sigma_g: gradient percentile ``σ_g`` in ``[0, 100]``.

    Returns:
        ``bool`` mask ``(B, 1, H, W)`` (``(0, 1, H, W)`` for an empty batch).

    Example:
        >>> error, image = torch.rand(2, 1, 20, 30), torch.rand(2, 3, 20, 30)
        >>> mask = composite_mask(error, image, torch.ones(2, 1, 20, 30, dtype=torch.bool))
        >>> mask.dtype, bool(mask.sum() <= 2 * 60)
        (torch.bool, True)
    """
    sizes: dict[str, int] = {}
    check_tensor(error, "error", ("B", 1, "H", "W"), sizes=sizes)
    check_tensor(image, "image", ("B", None, "H", "W"), like=error, sizes=sizes)
    se = _check_percent(sigma_e, "sigma_e")
    sg = _check_percent(sigma_g, "sigma_g")
    valid_b = _check_valid(valid, error, sizes)
    with torch.no_grad():
        magnitude = _image_gradient_magnitude(image)
    return _composite_from_magnitude(error, magnitude, valid_b, se, sg)


def _composite_from_magnitude(
    error: torch.Tensor,
    magnitude: torch.Tensor,
    valid: torch.Tensor | None,
    sigma_e: float,
    sigma_g: float,
) -> torch.Tensor:
    """`composite_mask` from the image's `_image_gradient_magnitude` (checked arguments, ``valid``
    bool or ``None``): an objective that masks several pairs (and depth scales) against one
    target image computes the magnitude once. The same selections as `error_percentile_mask`
    and `gradient_percentile_mask`, so the same mask bit for bit."""
    keep = _keep_lowest(error, sigma_e, valid) & _keep_lowest(-magnitude, 100.0 - sigma_g, valid)
    return keep if valid is None else keep & valid
