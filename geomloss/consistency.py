"""Depth consistency losses: scale-aligned forward-backward (Eq. 8) and multi-view (Eq. 9).

Monocular depth is known only up to scale, and the network's scale drifts between frames. The
paper therefore compares the target depth ``D_t`` with the source depth warped into the target
view, ``D~ = D_s(p_s)``, after aligning their means over the valid pixels (Eq. 8), and checks
the two outer frames of a 3-view snippet against each other through the chained pose
``T_31 = T_32 · T_12⁻¹`` (Eq. 9; the paper prints the product in the opposite order, which is the
camera-pose convention, see the "Losses" docs page and `triplet_pose`).

Nothing is recomputed across terms: `scale_ratio` is exposed so that an objective
computes ``s_12`` and ``s_32`` once and passes them to both `depth_consistency_loss`
(``scale=``) and `multiview_consistency_loss` (``scale_1=``, ``scale_3=``).
"""

from __future__ import annotations

import torch

from geomloss._checks import check_choice, check_mask, check_tensor
from geomloss.photometric import (
    _photometric_maps,
    _target_moments,
    _TargetMoments,
    masked_mean,
)
from geomloss.se3 import se3_inverse
from geomloss.warp import ImageDepthWarp, WarpResult, inverse_warp, warp_image_and_depth

__all__ = [
    "normalize_depth",
    "scale_ratio",
    "depth_consistency_loss",
    "multiview_consistency_loss",
]


def _check_scale(scale: object, name: str, B: int, like: torch.Tensor) -> torch.Tensor:
    """A per-image scale: ``None`` (1), a number or a ``(B,)`` tensor -> ``(B, 1, 1, 1)``."""
    if scale is None:
        return like.new_ones(B, 1, 1, 1)
    if isinstance(scale, int | float) and not isinstance(scale, bool):
        return like.new_full((B, 1, 1, 1), float(scale))
    check_tensor(scale, name, (B,), like=like)
    assert isinstance(scale, torch.Tensor)
    return scale.view(B, 1, 1, 1)


def normalize_depth(depth: torch.Tensor) -> torch.Tensor:
    r"""Mean-normalise each depth map, $D \leftarrow D / \operatorname{mean}(D)$ (Eq. 8).

    Removes the per-image scale before the consistency terms. The divisor is the mean of
    ``|D|``, which is the mean itself for the positive depths this is meant for (same value,
    same gradient); for a map with negative values it keeps the result finite and bounded by
    ``H·W`` in magnitude (a negative map becomes one of mean −1, with the signs kept) instead
    of dividing by a mean near or below 0. The divisor is clamped at the dtype's smallest
    normal number, so an all-zero map stays 0 instead of becoming NaN. An empty batch gives an
    empty result.

    Args:
        depth: ``(B, 1, H, W)`` positive depth.

    Returns:
        ``(B, 1, H, W)`` with unit mean per image (for positive depths).

    Example:
        >>> d = torch.tensor([1.0, 3.0]).view(2, 1, 1, 1).expand(2, 1, 2, 2)
        >>> normalize_depth(d).flatten(1)
        tensor([[1., 1., 1., 1.],
                [1., 1., 1., 1.]])
    """
    check_tensor(depth, "depth", (None, 1, None, None))
    # |D|: see above. Its mean is > 0 unless the map is all 0, and |D| / mean|D| <= H·W.
    mean = depth.abs().mean(dim=(1, 2, 3), keepdim=True)
    return depth / mean.clamp_min(torch.finfo(depth.dtype).tiny)


def scale_ratio(
    depth_target: torch.Tensor, depth_warped: torch.Tensor, mask: torch.Tensor
) -> torch.Tensor:
    r"""Mean ratio that aligns a warped depth to the target depth over a mask (Eq. 8).

    $$
    s = \frac{\operatorname{mean}(D_t \circ M)}{\operatorname{mean}(\tilde D \circ M)}
    = \frac{\sum_p M(p) D_t(p)}{\sum_p M(p) \tilde D(p)}
    $$

    per image. An empty mask (or a zero denominator) gives ``s = 1`` with a zero, finite
    gradient (double-where). Values outside the mask are never read, so the zeros that the
    warp's padding leaves there do not matter. The ratio is differentiable; ``detach()`` it if
    the alignment should not be trained.

    Args:
        depth_target: ``(B, 1, H, W)`` target depth ``D_t``.
        depth_warped: ``(B, 1, H, W)`` source depth warped into the target view ``D~``.
        mask: ``(B, 1, H, W)`` ``bool`` or ``{0, 1}`` float (e.g. the warp's ``valid``).

    Returns:
        ``(B,)`` ratios (``(0,)`` for an empty batch).

    Example:
        >>> dt = torch.full((2, 1, 3, 3), 4.0)
        >>> mask = torch.ones(2, 1, 3, 3, dtype=torch.bool); mask[1] = False
        >>> scale_ratio(dt, dt / 2, mask)
        tensor([2., 1.])
    """
    sizes: dict[str, int] = {}
    check_tensor(depth_target, "depth_target", ("B", 1, "H", "W"), sizes=sizes)
    check_tensor(depth_warped, "depth_warped", ("B", 1, "H", "W"), like=depth_target, sizes=sizes)
    w = check_mask(mask, "mask", depth_target, sizes)
    keep = w != 0
    zero = torch.zeros_like(depth_target)
    num = (torch.where(keep, depth_target, zero) * w).sum(dim=(1, 2, 3))
    den = (torch.where(keep, depth_warped, zero) * w).sum(dim=(1, 2, 3))
    ok = den > 0
    return torch.where(ok, num / torch.where(ok, den, torch.ones_like(den)), 1.0)


def _projected_error(
    depth_warped: torch.Tensor, projected: torch.Tensor, keep: torch.Tensor
) -> torch.Tensor:
    """``|D̃ − z| / (D̃ + z)`` where ``keep`` and ``D̃ + z > 0``, else exactly 0 (zero gradient).

    Double-where: the ratio only ever sees a positive denominator."""
    den = depth_warped + projected
    ok = keep & (den > 0)
    ratio = (depth_warped - projected).abs() / torch.where(ok, den, torch.ones_like(den))
    return torch.where(ok, ratio, 0.0)


def depth_consistency_loss(
    depth_target: torch.Tensor,
    depth_source_warped: torch.Tensor,
    mask: torch.Tensor,
    variant: str = "mean_aligned",
    projected_depth: torch.Tensor | None = None,
    scale: torch.Tensor | float | None = None,
    reduction: str = "mean",
) -> torch.Tensor:
    r"""Forward-backward depth consistency between a target and a warped source depth (Eq. 8).

    ``variant="mean_aligned"`` (the paper's, the objective's default):

    $$
    L_{depth} = \frac{1}{|M|}\sum_{p \in M} \big| s\,\tilde D(p) - D_t(p) \big|,
    \qquad s = \frac{\operatorname{mean}(D_t \circ M)}{\operatorname{mean}(\tilde D \circ M)}
    $$

    with $\tilde D = D_s(p_s)$ the source depth sampled at the target pixels' projections.
    It is invariant to the scale of the source depth and scales linearly with the target depth.
    It is not geometrically exact: it compares depths measured in two different camera frames,
    so it is 0 for a rigid scene only when the motion does not change depths (e.g. sideways).

    ``variant="projected"`` (SC-SfMLearner's geometry-consistency, exact for any rigid motion)
    compares $\tilde D$ with the depth $z_s$ of the target points in the source frame
    (``WarpResult.projected_depth``), normalised to be scale-free and bounded in ``[0, 1]``:

    $$
    L = \frac{1}{|M|}\sum_{p \in M} \frac{|\tilde D(p) - z_s(p)|}{\tilde D(p) + z_s(p)}
    $$

    (a pixel with $\tilde D + z_s \le 0$, possible only outside a valid mask, gives 0).

    Args:
        depth_target: ``(B, 1, H, W)`` target depth ``D_t``.
        depth_source_warped: ``(B, 1, H, W)`` ``D~``, the source depth resampled into the target
            view (the depth channel of the same `inverse_warp` call that
            synthesises the image).
        mask: ``(B, 1, H, W)`` ``bool`` or ``{0, 1}`` float, e.g. ``WarpResult.valid``.
        variant: ``"mean_aligned"`` or ``"projected"``.
        projected_depth: ``(B, 1, H, W)`` ``z_s``; required by ``"projected"``.
        scale: precomputed `scale_ratio` ``(B,)`` (or a number) for ``"mean_aligned"``;
            ``None`` computes it here. Passing it avoids recomputing ``s`` when the objective
            also needs it for `multiview_consistency_loss`.
        reduction: ``"mean"`` (masked mean; 0 with zero gradient for an empty mask) or ``"none"``
            (the ``(B, 1, H, W)`` per-pixel map, 0 outside the mask).

    Returns:
        scalar, or ``(B, 1, H, W)``; an empty batch gives 0 (or an empty map).

    Example:
        >>> dt = torch.rand(2, 1, 4, 5) + 1
        >>> valid = torch.ones(2, 1, 4, 5, dtype=torch.bool)
        >>> depth_consistency_loss(dt, 3 * dt, valid).abs() < 1e-6   # scale-aligned: 0
        tensor(True)
        >>> depth_consistency_loss(dt, dt, valid, "projected", projected_depth=dt)
        tensor(0.)
    """
    sizes: dict[str, int] = {}
    check_tensor(depth_target, "depth_target", ("B", 1, "H", "W"), sizes=sizes)
    check_tensor(
        depth_source_warped, "depth_source_warped", ("B", 1, "H", "W"), like=depth_target,
        sizes=sizes,
    )
    w = check_mask(mask, "mask", depth_target, sizes)
    check_choice(variant, "variant", ("mean_aligned", "projected"))
    check_choice(reduction, "reduction", ("mean", "none"))
    keep = w != 0
    if variant == "mean_aligned":
        if scale is None:
            s = scale_ratio(depth_target, depth_source_warped, mask).view(-1, 1, 1, 1)
        else:
            s = _check_scale(scale, "scale", sizes["B"], depth_target)
        err = (s * depth_source_warped - depth_target).abs()
    else:
        if projected_depth is None:
            raise ValueError("projected_depth: required by variant='projected', got None")
        check_tensor(
            projected_depth, "projected_depth", ("B", 1, "H", "W"), like=depth_target, sizes=sizes
        )
        err = _projected_error(depth_source_warped, projected_depth, keep)
    if reduction == "none":
        return torch.where(keep, err, 0.0) * w
    return masked_mean(err, w)


def multiview_consistency_loss(
    image_1: torch.Tensor,
    image_3: torch.Tensor,
    depth_1: torch.Tensor,
    depth_3: torch.Tensor,
    T_31: torch.Tensor,
    K: torch.Tensor,
    scale_1: torch.Tensor | float | None = None,
    scale_3: torch.Tensor | float | None = None,
    alpha: float = 0.15,
    mask_1: torch.Tensor | None = None,
    mask_3: torch.Tensor | None = None,
    variant: str = "mean_aligned",
    reduction: str = "mean",
    depth_part: bool = True,
) -> torch.Tensor:
    r"""Multi-view (triplet) consistency of the two outer frames of a snippet (Eq. 9).

    With target frame 2, ``T_31 = triplet_pose(T_12, T_32) = T_32 · T_12⁻¹`` maps frame-1 points
    into frame 3 (and ``T_13 = T_31⁻¹``). The depths are first brought to the target's scale,
    ``D̄_1 = s_12 D_1`` and ``D̄_3 = s_32 D_3`` (the `scale_ratio` of the pairs (2, 1) and
    (2, 3), passed in as ``scale_1``, ``scale_3``), then frame 3 is warped into frame 1:

    $$
    L_{1 \leftarrow 3} = \frac{1}{|M_{13}|}\sum_{p \in M_{13}}
    \Big(\alpha |I_1 - \tilde I_1^{(3)}| + (1-\alpha) L_{SSIM}(I_1, \tilde I_1^{(3)})
    + |\bar D_1 - \bar D_1^{(3)}|\Big)(p)
    $$

    and the same with 1 and 3 swapped; the loss is the **sum** of the two directions. Like
    Eq. 8, the depth part compares depths measured in two camera frames and vanishes on a rigid
    scene only when the motion keeps depths; ``variant="projected"`` replaces it by the exact
    $|\bar D_1^{(3)} - z_3| / (\bar D_1^{(3)} + z_3)$ with $z_3$ the depth of frame
    1's points in frame 3 (as in `depth_consistency_loss`). Each
    direction resamples the image and the depth of its source frame at the same projections
    (`warp_image_and_depth`). ``M_13`` is that warp's
    ``valid`` (in bounds and in front of the camera), times ``mask_1`` (``mask_3`` for the
    other direction) when given.

    Args:
        image_1: ``(B, C, H, W)`` frame 1.
        image_3: ``(B, C, H, W)`` frame 3.
        depth_1: ``(B, 1, H, W)`` depth of frame 1.
        depth_3: ``(B, 1, H, W)`` depth of frame 3.
        T_31: ``(B, 4, 4)`` pose mapping frame-1 points into frame 3.
        K: ``(B, 3, 3)`` or ``(3, 3)`` intrinsics (one camera for the snippet).
        scale_1: ``s_12`` ``(B,)`` or a number; ``None`` means 1 (depths used as given).
        scale_3: ``s_32`` likewise.
        alpha: weight of the L1 term (paper 0.15).
        mask_1: optional ``(B, 1, H, W)`` extra mask in frame 1 (e.g. the composite mask).
        mask_3: optional ``(B, 1, H, W)`` extra mask in frame 3.
        variant: depth part, ``"mean_aligned"`` (the paper's, default) or ``"projected"``.
        reduction: ``"mean"`` (scalar, sum of the two masked means; 0 for empty masks) or
            ``"none"`` (``(B, 2, H, W)``: channel 0 the per-pixel error in frame 1, channel 1 in
            frame 3, 0 outside their masks).
        depth_part: keep the depth difference in the per-pixel error (Eq. 9, the default);
            ``False`` leaves its photometric part alone (the depths still set the warps, so
            they are still trained through them). On the demo's synthetic drives the depth
            part is what costs the full objective its depth (docs: Does the paper's claim
            hold?).

    Returns:
        scalar, or ``(B, 2, H, W)``; an empty batch gives 0 (or an empty map).

    Example:
        >>> K = torch.tensor([[20.0, 0, 7.5], [0, 20.0, 5.5], [0, 0, 1]])
        >>> img = torch.rand(1, 3, 12, 16); depth = torch.full((1, 1, 12, 16), 5.0)
        >>> T = torch.eye(4)[None]                      # frames 1 and 3 coincide
        >>> multiview_consistency_loss(img, img, depth, depth, T, K).abs() < 1e-5
        tensor(True)
        >>> multiview_consistency_loss(img, img, depth, depth, T, K, reduction="none").shape
        torch.Size([1, 2, 12, 16])
    """
    sizes: dict[str, int] = {}
    check_tensor(image_1, "image_1", ("B", "C", "H", "W"), sizes=sizes)
    check_tensor(image_3, "image_3", ("B", "C", "H", "W"), like=image_1, sizes=sizes)
    check_tensor(depth_1, "depth_1", ("B", 1, "H", "W"), like=image_1, sizes=sizes)
    check_tensor(depth_3, "depth_3", ("B", 1, "H", "W"), like=image_1, sizes=sizes)
    check_tensor(T_31, "T_31", ("B", 4, 4), like=image_1, sizes=sizes)
    check_choice(variant, "variant", ("mean_aligned", "projected"))
    check_choice(reduction, "reduction", ("mean", "none"))
    if not isinstance(depth_part, bool):
        raise TypeError(f"depth_part: expected a bool, got {type(depth_part).__name__}")
    B = sizes["B"]
    d1 = _check_scale(scale_1, "scale_1", B, image_1) * depth_1
    d3 = _check_scale(scale_3, "scale_3", B, image_1) * depth_3
    extra = [
        None if m is None else check_mask(m, n, image_1, sizes)
        for m, n in ((mask_1, "mask_1"), (mask_3, "mask_3"))
    ]
    maps, total = [], image_1.new_zeros(())
    directions = _multiview_errors(image_1, image_3, d1, d3, T_31, K, alpha, variant,
                                   depth_part=depth_part)
    for (err, valid), m in zip(directions, extra, strict=True):
        w = valid.to(image_1.dtype) if m is None else valid * m
        if reduction == "none":
            maps.append(torch.where(w != 0, err, 0.0) * w)
        else:
            total = total + masked_mean(err, w)
    if reduction == "none":
        return torch.cat(maps, dim=1)
    return total


def _multiview_errors(
    image_1: torch.Tensor,
    image_3: torch.Tensor,
    depth_1: torch.Tensor,
    depth_3: torch.Tensor,
    T_31: torch.Tensor,
    K: torch.Tensor,
    alpha: float,
    variant: str,
    moments: tuple[_TargetMoments | None, _TargetMoments | None] = (None, None),
    depth_part: bool = True,
) -> list[tuple[torch.Tensor, torch.Tensor]]:
    """The per-pixel error ``(B, 1, H, W)`` of Eq. 9 and the warp's ``valid`` for the directions
    1 ← 3 and 3 ← 1, of inputs checked by the caller and depths already at the target's scale.
    ``moments``: the SSIM moments of frames 1 and 3 (``padding="reflect"``), computed here when
    ``None``; an objective that holds them already passes them in (the same values).
    ``depth_part=False``: the photometric part alone (the source depth is then not sampled)."""
    out = []
    for I_t, D_t, I_s, D_s, T_st, mom in (
        (image_1, depth_1, image_3, depth_3, T_31, moments[0]),
        (image_3, depth_3, image_1, depth_1, se3_inverse(T_31), moments[1]),
    ):
        depth_err: torch.Tensor | float = 0.0
        if not depth_part:
            warp: WarpResult | ImageDepthWarp = inverse_warp(I_s, D_t, T_st, K)
        else:
            # One geometry for both maps; an image that needs no gradient is sampled apart from
            # the depth, so that its input gradient is never computed.
            both = warp_image_and_depth(I_s, D_s, D_t, T_st, K)
            if variant == "mean_aligned":
                depth_err = (D_t - both.depth).abs()
            else:
                depth_err = _projected_error(both.depth, both.projected_depth, both.valid)
            warp = both
        if mom is None:
            mom = _target_moments(I_t, "reflect")
        l1, dssim = _photometric_maps(mom, I_t, warp.image, "reflect")
        out.append((alpha * l1 + (1 - alpha) * dssim + depth_err, warp.valid))
    return out
