r"""The paper's total loss for a 3-view snippet, assembled from the individual terms (Eq. 10).

$$
L = \alpha L_{pixel} + (1-\alpha) L_{SSIM} + \beta L_{smooth}
+ \gamma_1 L_{epi} + \gamma_2 L_{reproj} + \mu_1 L_{depth} + \mu_2 L_{multi}
$$

with $\alpha = 0.15, \beta = 0.1, \gamma_1 = \gamma_2 = 0.001, \mu_1 = \mu_2 = 0.1$.
`ObjectiveConfig` holds the weights and the switches (its defaults are the paper's full
method); `ABLATIONS` names one configuration per row of the paper's ablation table; and
`snippet_losses` computes every enabled term and the total, keyed by the paper's symbols
(`TERMS`: ``pixel``, ``ssim``, ``smooth``, ``epipolar``, ``reprojection``, ``depth``,
``multiview``).

The snippet is frames ``(1, 2, 3)`` with target frame 2; the pose network predicts ``T_12`` and
``T_32`` (the paper's ``T_{2→1}`` and ``T_{2→3}``: they map target-frame points into the source
frames). Each source frame is resampled into the target view **once** (`inverse_warp`, or
`warp_image_and_depth` when a depth term needs its depth), and that warp's mask, pixels and
projected depth serve every term of the pair; the mean scale ratios ``s_12, s_32`` of the depth
term are reused by the multi-view term. What depends on the images alone (the SSIM moments of
each target frame, the target's gradient magnitude for the composite mask) is computed once per
call and shared by both pairs, the multi-view term and every depth scale.
"""

from __future__ import annotations

from collections.abc import Sequence
from dataclasses import asdict, dataclass, replace
from typing import NamedTuple

import torch
import torch.nn.functional as F

from geomloss._checks import check_choice, check_tensor
from geomloss.consistency import (
    _multiview_errors,
    depth_consistency_loss,
    normalize_depth,
    scale_ratio,
)
from geomloss.epipolar import epipolar_loss, reprojection_loss
from geomloss.masks import _composite_from_magnitude, _image_gradient_magnitude
from geomloss.photometric import (
    _photometric_maps,
    _target_moments,
    _TargetMoments,
    masked_mean,
    smoothness_loss,
)
from geomloss.se3 import triplet_pose
from geomloss.warp import inverse_warp, warp_image_and_depth

__all__ = ["ObjectiveConfig", "ABLATIONS", "TERMS", "snippet_losses"]

#: Names of the terms `snippet_losses` can return, in the order of Eq. 10: ``pixel`` is
#: ``L_pixel`` (the L1 part of the photometric error), ``ssim`` is ``L_SSIM``, the
#: ``clamp((1 − SSIM)/2, 0, 1)`` dissimilarity (not the similarity `geomloss.photometric.ssim`
#: returns), ``smooth`` is ``L_smooth``, then ``L_epi``, ``L_reproj``, ``L_depth``, ``L_multi``.
TERMS = ("pixel", "ssim", "smooth", "epipolar", "reprojection", "depth", "multiview")


@dataclass(frozen=True)
class ObjectiveConfig:
    """Weights and switches of the total loss (Eq. 10); the defaults are the paper's.

    Attributes:
        alpha: weight of the L1 photometric term ``pixel``; ``1 − alpha`` weighs ``ssim`` (0.15).
        beta: weight of the edge-aware smoothness ``smooth`` (0.1).
        gamma_epipolar: weight of the symmetric epipolar loss ``γ1`` (0.001).
        gamma_reprojection: weight of the re-projection loss ``γ2`` (0.001).
        mu_depth: weight of the forward–backward depth consistency ``μ1`` (0.1).
        mu_multiview: weight of the multi-view consistency ``μ2`` (0.1).
        use_epipolar: add the epipolar term (needs matches).
        use_reprojection: add the re-projection term (needs matches).
        use_depth_consistency: add the scale-aligned depth consistency (Eq. 8).
        use_multiview: add the triplet multi-view consistency (Eq. 9).
        use_mask: multiply the photometric and depth-consistency masks by the composite mask
            (§3.5). The paper uses it only in the final refinement stage; a two-stage schedule
            is ``replace(config, use_mask=False)`` first.
        num_scales: number of depth scales averaged (monodepth2 style: coarser depths are
            upsampled to the input resolution for the warping terms; the smoothness is taken at
            each scale's own resolution with weight ``1/2^s``).
        ssim_padding: SSIM border handling, ``"reflect"`` or ``"valid"`` (border pixels then
            leave the photometric masks).
        epipolar_units: ``"pixel"`` (default) or ``"calibrated"``. The paper's text uses
            calibrated coordinates but its weight ``γ1 = 0.001`` was tuned with the authors'
            code, which measured the distance in pixels through ``F = K⁻ᵀ E K⁻¹``; in
            calibrated units the same weight would make the term about ``1/f`` (≈ 0.002) times
            smaller and negligible.
        depth_variant: ``"mean_aligned"`` (the paper's Eq. 8) or ``"projected"``
            (SC-SfMLearner's exact comparison with ``z_s``), for both consistency terms.
        sigma_e: error percentile of the composite mask (90).
        sigma_g: gradient percentile of the composite mask (90).
        smooth_disparity: smooth the disparity ``1/D`` (the authors' code) instead of the depth.
        normalize_depth: divide every frame's depth by its own mean over the image before any
            term (the paper, Sec. 3.3 before Eq. 8; `geomloss.consistency.normalize_depth`), at
            every scale. Every term is then invariant to ``D → c·D`` and the network cannot
            lower the loss by shrinking the scene; the predicted translations come out in units
            of the target frame's mean depth. ``False`` keeps the depths as predicted (for
            networks whose depth is bounded and metric, monodepth2 style).
        multiview_depth_part: keep the depth difference in the multi-view term (Eq. 9, the
            default); ``False`` keeps its photometric part only
            (`geomloss.consistency.multiview_consistency_loss`'s ``depth_part``).
        min_reprojection: take the ``pixel`` and ``ssim`` terms at each pixel from the source
            frame with the lower photometric error ``α·L1 + (1 − α)·L_SSIM`` (monodepth2's
            per-pixel minimum reprojection, robust to occlusions at the image borders) instead
            of the mean of the two pairs (the paper's, the default ``False``). A pixel counts
            where either source is valid; the composite mask (``use_mask``) is then computed
            from the minimum error. The depth terms keep their per-pair masks.
        shared_valid: count a target pixel in either pair's photometric and depth terms only
            where it is valid in *both* sources (``False``, the default and the paper: each
            pair over its own valid pixels). In forward motion the source ahead loses the image
            borders — near, fast-moving pixels — that the source behind keeps, so with
            per-pair masks the two steps are fitted to different pixels, and a depth error
            that grows with distance lengthens or shortens one step against the other. (On a
            clean synthetic drive with the depth distorted to ``D**0.8`` and ``D**1.25``, the
            optimal ratio of the forward to the backward step moved 2.5 times as far with
            per-pair masks.) The scale ratio of the depth terms keeps each warp's own mask.

    Example:
        >>> from dataclasses import replace
        >>> config = ObjectiveConfig()
        >>> config.alpha, config.use_mask, ABLATIONS["baseline"].use_epipolar
        (0.15, True, False)
        >>> replace(config, use_mask=False).weights()["multiview"]
        0.1
    """

    alpha: float = 0.15
    beta: float = 0.1
    gamma_epipolar: float = 0.001
    gamma_reprojection: float = 0.001
    mu_depth: float = 0.1
    mu_multiview: float = 0.1
    use_epipolar: bool = True
    use_reprojection: bool = True
    use_depth_consistency: bool = True
    use_multiview: bool = True
    use_mask: bool = True
    num_scales: int = 1
    ssim_padding: str = "reflect"
    epipolar_units: str = "pixel"
    depth_variant: str = "mean_aligned"
    sigma_e: float = 90.0
    sigma_g: float = 90.0
    smooth_disparity: bool = True
    normalize_depth: bool = True
    min_reprojection: bool = False
    multiview_depth_part: bool = True
    shared_valid: bool = False

    def __post_init__(self) -> None:
        for name in ("alpha", "beta", "gamma_epipolar", "gamma_reprojection", "mu_depth",
                     "mu_multiview", "sigma_e", "sigma_g"):
            value = getattr(self, name)
            if isinstance(value, bool) or not isinstance(value, int | float):
                raise TypeError(f"{name}: expected a number, got {type(value).__name__}")
            if not value >= 0:
                raise ValueError(f"{name}: expected a non-negative value, got {value}")
        if not self.alpha <= 1:
            raise ValueError(f"alpha: expected a value in [0, 1], got {self.alpha}")
        for name in ("sigma_e", "sigma_g"):
            if not getattr(self, name) <= 100:
                raise ValueError(f"{name}: expected a value in [0, 100], got {getattr(self, name)}")
        if isinstance(self.num_scales, bool) or not isinstance(self.num_scales, int):
            raise TypeError(f"num_scales: expected an int, got {type(self.num_scales).__name__}")
        if self.num_scales < 1:
            raise ValueError(f"num_scales: expected a value >= 1, got {self.num_scales}")
        check_choice(self.ssim_padding, "ssim_padding", ("reflect", "valid"))
        check_choice(self.epipolar_units, "epipolar_units", ("pixel", "calibrated"))
        check_choice(self.depth_variant, "depth_variant", ("mean_aligned", "projected"))
        for name in ("multiview_depth_part", "shared_valid"):
            if not isinstance(getattr(self, name), bool):
                raise TypeError(f"{name}: expected a bool, got "
                                f"{type(getattr(self, name)).__name__}")

    @property
    def uses_matches(self) -> bool:
        """Whether the configuration needs sparse matches."""
        return self.use_epipolar or self.use_reprojection

    def weights(self) -> dict[str, float]:
        """The weight of every enabled term, keyed as in `TERMS` (total = Σ w·term)."""
        w = {"pixel": self.alpha, "ssim": 1.0 - self.alpha, "smooth": self.beta}
        if self.use_epipolar:
            w["epipolar"] = self.gamma_epipolar
        if self.use_reprojection:
            w["reprojection"] = self.gamma_reprojection
        if self.use_depth_consistency:
            w["depth"] = self.mu_depth
        if self.use_multiview:
            w["multiview"] = self.mu_multiview
        return w

    def as_dict(self) -> dict[str, object]:
        """All fields as a plain dict (for logging and checkpoints)."""
        return asdict(self)


_BASE = ObjectiveConfig(
    use_epipolar=False,
    use_reprojection=False,
    use_depth_consistency=False,
    use_multiview=False,
    use_mask=False,
)

#: One configuration per row of the paper's ablation table; each row adds one term to the row
#: above it, and ``"mask"`` (everything plus the composite mask) is the paper's full method,
#: equal to ``ObjectiveConfig()``.
ABLATIONS: dict[str, ObjectiveConfig] = {
    "baseline": _BASE,
    "epipolar": replace(_BASE, use_epipolar=True),
    "reprojection": replace(_BASE, use_epipolar=True, use_reprojection=True),
    "depth_consistency": replace(
        _BASE, use_epipolar=True, use_reprojection=True, use_depth_consistency=True
    ),
    "multiview": replace(
        _BASE,
        use_epipolar=True,
        use_reprojection=True,
        use_depth_consistency=True,
        use_multiview=True,
    ),
    "mask": ObjectiveConfig(),
}


class _View(NamedTuple):
    """One source frame synthesised in the target view, with the per-pixel maps its terms share.

    ``l1`` and ``dssim`` are ``mean_c |Ĩ − I|`` and ``mean_c clamp((1 − SSIM)/2, 0, 1)``
    (Eqs. 2, 3, 5; ``dssim`` 0 on the one-pixel border with ``ssim_padding="valid"``), ``valid``
    is the warp's mask (without that border), ``usable`` the photometric terms' base mask
    (``valid`` and not on that border), ``depth`` the source depth resampled (``D̃``, ``None``
    when no depth term needs it) and ``projected_depth`` the warp's ``z_s``.
    """

    l1: torch.Tensor
    dssim: torch.Tensor
    valid: torch.Tensor
    usable: torch.Tensor
    depth: torch.Tensor | None
    projected_depth: torch.Tensor


class _Targets(NamedTuple):
    """What the terms compute from the images alone, once per call instead of once per pair
    and depth scale: the SSIM moments of each frame that some term uses as a target (frame 2
    with ``config.ssim_padding`` for the pairs; frames 1 and 3 with reflection for the
    multi-view term, as `geomloss.consistency.multiview_consistency_loss`), and the gradient
    magnitude of frame 2 for the composite mask (``None`` without ``use_mask``)."""

    moments: dict[tuple[int, str], _TargetMoments]
    magnitude: torch.Tensor | None


def _targets(config: ObjectiveConfig, images: torch.Tensor) -> _Targets:
    moments = {(1, config.ssim_padding): _target_moments(images[:, 1], config.ssim_padding)}
    if config.use_multiview:
        for k in (0, 2):
            moments[k, "reflect"] = _target_moments(images[:, k], "reflect")
    magnitude = None
    if config.use_mask:
        with torch.no_grad():
            magnitude = _image_gradient_magnitude(images[:, 1])
    return _Targets(moments, magnitude)


def _as_scales(
    depths: torch.Tensor | Sequence[torch.Tensor], num_scales: int
) -> list[torch.Tensor]:
    if isinstance(depths, torch.Tensor):
        scales = [depths]
    elif isinstance(depths, Sequence) and len(depths) > 0:
        scales = list(depths)
    else:
        raise TypeError(
            f"depths: expected a tensor (B, 3, 1, H, W) or a non-empty list of them, "
            f"got {type(depths).__name__}"
        )
    if len(scales) < num_scales:
        raise ValueError(
            f"depths: expected at least num_scales={num_scales} scales, got {len(scales)}"
        )
    return scales[:num_scales]


def _check_inputs(
    config: object,
    images: torch.Tensor,
    depths: torch.Tensor | Sequence[torch.Tensor],
    T_12: torch.Tensor,
    T_32: torch.Tensor,
    K: torch.Tensor,
    matches: torch.Tensor | None,
    matches_valid: torch.Tensor | None,
) -> tuple[list[torch.Tensor], dict[str, int]]:
    """Validate the arguments of `snippet_losses`; return the used depth scales and the sizes."""
    if not isinstance(config, ObjectiveConfig):
        raise TypeError(f"config: expected an ObjectiveConfig, got {type(config).__name__}")
    sizes: dict[str, int] = {}
    check_tensor(images, "images", ("B", 3, "C", "H", "W"), sizes=sizes)
    scales = _as_scales(depths, config.num_scales)
    check_tensor(scales[0], "depths", ("B", 3, 1, "H", "W"), like=images, sizes=sizes)
    for s, d in enumerate(scales[1:], start=1):
        check_tensor(d, f"depths[{s}]", ("B", 3, 1, None, None), like=images, sizes=sizes)
    check_tensor(T_12, "T_12", ("B", 4, 4), like=images, sizes=sizes)
    check_tensor(T_32, "T_32", ("B", 4, 4), like=images, sizes=sizes)
    check_tensor(K, "K", ("...", 3, 3), like=images)
    if K.dim() == 2:
        check_tensor(K, "K", (3, 3), like=images)
    else:
        check_tensor(K, "K", ("B", 3, 3), like=images, sizes=sizes)
    if config.uses_matches:
        if matches is None or matches_valid is None:
            raise ValueError(
                "matches: required (with matches_valid) by a configuration that uses matches"
            )
        check_tensor(matches, "matches", ("B", 2, "N", 4), like=images, sizes=sizes)
        check_tensor(matches_valid, "matches_valid", ("B", 2, "N"), floating=False,
                     dtype=torch.bool, sizes=sizes)
    return scales, sizes


def _depth_scales(
    config: ObjectiveConfig, scales: list[torch.Tensor], H: int, W: int
) -> list[tuple[torch.Tensor, torch.Tensor]]:
    """``(native, full)`` per scale: the depths (mean-normalised, Sec. 3.3, when configured)
    at their own resolution and upsampled to ``H × W`` for the warps (monodepth2)."""
    if config.normalize_depth:
        # The mean of the predicted depth carries no information in monocular training (only
        # D·t matters); without this the depth terms reward shrinking the scene.
        scales = [normalize_depth(d.flatten(0, 1)).view_as(d) for d in scales]
    out = []
    for d in scales:
        full = d
        if d.shape[-2:] != (H, W):
            full = F.interpolate(
                d.flatten(0, 1), size=(H, W), mode="bilinear", align_corners=False
            ).view(d.shape[0], 3, 1, H, W)
        out.append((d, full))
    return out


def _synthesize(
    config: ObjectiveConfig,
    target: torch.Tensor,
    depth_target: torch.Tensor,
    image: torch.Tensor,
    depth: torch.Tensor | None,
    T_st: torch.Tensor,
    K: torch.Tensor,
    border: torch.Tensor | None,
    moments: _TargetMoments,
) -> _View:
    """Warp one source frame into the target view (Eq. 1) and compute its photometric maps."""
    if depth is None:
        warp = inverse_warp(image, depth_target, T_st, K)
        warped_depth = None
    else:
        both = warp_image_and_depth(image, depth, depth_target, T_st, K)
        warp, warped_depth = both, both.depth
    l1, dssim = _photometric_maps(moments, target, warp.image, config.ssim_padding)
    usable = warp.valid
    if border is not None:
        dssim = F.pad(dssim, (1, 1, 1, 1))
        usable = usable & border
    return _View(l1, dssim, warp.valid, usable, warped_depth, warp.projected_depth)


def _photometric_mask(
    config: ObjectiveConfig, view: _View, magnitude: torch.Tensor | None
) -> torch.Tensor:
    """The pair's mask: usable pixels, times the composite mask (Sec. 3.5) when ``use_mask``
    (``magnitude``: the target's gradient magnitude, given then)."""
    if not config.use_mask:
        return view.usable
    assert magnitude is not None
    error = config.alpha * view.l1 + (1 - config.alpha) * view.dssim
    return _composite_from_magnitude(error, magnitude, view.usable, config.sigma_e,
                                     config.sigma_g)


def _min_over_sources(
    config: ObjectiveConfig, views: list[_View], magnitude: torch.Tensor | None
) -> tuple[torch.Tensor, torch.Tensor]:
    """``pixel`` and ``ssim`` from the source with the lower error at each pixel (monodepth2)."""
    errors = [config.alpha * v.l1 + (1 - config.alpha) * v.dssim for v in views]
    # An unusable source never wins; ties (and pixels usable in neither) go to frame 1.
    second = torch.where(views[1].usable, errors[1], torch.inf) < torch.where(
        views[0].usable, errors[0], torch.inf
    )
    l1 = torch.where(second, views[1].l1, views[0].l1)
    dssim = torch.where(second, views[1].dssim, views[0].dssim)
    mask = views[0].usable | views[1].usable
    if config.use_mask:
        assert magnitude is not None
        error = torch.where(second, errors[1], errors[0])
        mask = _composite_from_magnitude(error, magnitude, mask, config.sigma_e,
                                         config.sigma_g)
    return masked_mean(l1, mask), masked_mean(dssim, mask)


def _mean_of_pairs(a: torch.Tensor, b: torch.Tensor) -> torch.Tensor:
    return (a + b) / 2


def _pair_terms(
    config: ObjectiveConfig, d_target: torch.Tensor, view: _View, targets: _Targets
) -> dict[str, torch.Tensor]:
    """One source frame's terms from its synthesised view, ``pixel`` and ``ssim``
    (Eqs. 2, 3, 5; left to `_min_over_sources` with ``min_reprojection``), the scale ratio
    ``ratio`` (when the view has a depth) and ``depth`` (Eq. 8)."""
    terms: dict[str, torch.Tensor] = {}
    if not config.min_reprojection or config.use_depth_consistency:
        mask = _photometric_mask(config, view, targets.magnitude)
    if not config.min_reprojection:
        terms["pixel"] = masked_mean(view.l1, mask)
        terms["ssim"] = masked_mean(view.dssim, mask)
    if view.depth is not None:
        terms["ratio"] = scale_ratio(d_target, view.depth, view.valid)
        if config.use_depth_consistency:
            terms["depth"] = depth_consistency_loss(
                d_target, view.depth, mask, variant=config.depth_variant,
                projected_depth=view.projected_depth, scale=terms["ratio"],
            )  # fmt: skip
    return terms


def _view_synthesis_terms(
    config: ObjectiveConfig,
    images: torch.Tensor,
    depths: torch.Tensor,
    d_target: torch.Tensor,
    poses: tuple[torch.Tensor, torch.Tensor],
    K: torch.Tensor,
    border: torch.Tensor | None,
    targets: _Targets,
) -> dict[str, torch.Tensor]:
    """``pixel``, ``ssim`` (Eqs. 2, 3, 5), ``depth`` (Eq. 8) and ``multiview`` (Eq. 9) at one
    depth scale (``depths`` ``(B, 3, 1, H, W)`` at the images' resolution, ``d_target`` its
    frame 2, shared with the re-projection term)."""
    target = images[:, 1]
    need_depth = config.use_depth_consistency or config.use_multiview
    moments = targets.moments[1, config.ssim_padding]

    def synthesize(k: int, T_st: torch.Tensor) -> _View:
        return _synthesize(config, target, d_target, images[:, k],
                           depths[:, k] if need_depth else None, T_st, K, border, moments)

    if config.shared_valid:
        view_1, view_3 = synthesize(0, poses[0]), synthesize(2, poses[1])
        both = view_1.usable & view_3.usable
        view_1, view_3 = view_1._replace(usable=both), view_3._replace(usable=both)
        one, three = (_pair_terms(config, d_target, v, targets) for v in (view_1, view_3))
    else:
        # One pair after the other: the order in which autograd sums the target depth's
        # gradient over its uses, and so a training run's numbers, stay those of earlier
        # releases bit for bit.
        view_1 = synthesize(0, poses[0])
        one = _pair_terms(config, d_target, view_1, targets)
        view_3 = synthesize(2, poses[1])
        three = _pair_terms(config, d_target, view_3, targets)
    terms = {name: _mean_of_pairs(one[name], three[name]) for name in one if name != "ratio"}
    if config.min_reprojection:
        terms["pixel"], terms["ssim"] = _min_over_sources(config, [view_1, view_3],
                                                          targets.magnitude)
    if config.use_multiview:
        terms["multiview"] = _multiview_term(config, images, depths, triplet_pose(*poses), K,
                                             (one["ratio"], three["ratio"]), targets)
    return terms


def _multiview_term(
    config: ObjectiveConfig,
    images: torch.Tensor,
    depths: torch.Tensor,
    T_31: torch.Tensor,
    K: torch.Tensor,
    ratios: tuple[torch.Tensor, torch.Tensor],
    targets: _Targets,
) -> torch.Tensor:
    """Eq. 9 as `geomloss.consistency.multiview_consistency_loss` computes it (the same helper),
    with the SSIM moments of frames 1 and 3 from ``targets`` (once per call, not per scale).
    ``images`` ``(B, 3, C, H, W)``, ``depths`` ``(B, 3, 1, H, W)``, ``ratios`` ``(s_12, s_32)``
    ``(B,)`` each; returns a scalar, the sum of the two directions' masked means."""
    B = images.shape[0]
    d1 = ratios[0].view(B, 1, 1, 1) * depths[:, 0]
    d3 = ratios[1].view(B, 1, 1, 1) * depths[:, 2]
    total = images.new_zeros(())
    directions = _multiview_errors(
        images[:, 0], images[:, 2], d1, d3, T_31, K, config.alpha, config.depth_variant,
        (targets.moments[0, "reflect"], targets.moments[2, "reflect"]),
        depth_part=config.multiview_depth_part,
    )  # fmt: skip
    for error, valid in directions:
        total = total + masked_mean(error, valid.to(images.dtype))
    return total


def _smooth_term(
    config: ObjectiveConfig, depth: torch.Tensor, target: torch.Tensor
) -> torch.Tensor:
    """Eq. 4 at the depth's own resolution, on the target image resized to it."""
    image = target
    if depth.shape[-2:] != target.shape[-2:]:
        image = F.interpolate(target, size=depth.shape[-2:], mode="area")
    return smoothness_loss(1.0 / depth if config.smooth_disparity else depth, image)


def snippet_losses(
    config: ObjectiveConfig,
    images: torch.Tensor,
    depths: torch.Tensor | Sequence[torch.Tensor],
    T_12: torch.Tensor,
    T_32: torch.Tensor,
    K: torch.Tensor,
    matches: torch.Tensor | None = None,
    matches_valid: torch.Tensor | None = None,
) -> dict[str, torch.Tensor]:
    r"""Every enabled term of the total loss (Eq. 10) for a batch of 3-view snippets.

    $$
    L = \alpha L_{pixel} + (1-\alpha) L_{SSIM} + \beta L_{smooth}
    + \gamma_1 L_{epi} + \gamma_2 L_{reproj} + \mu_1 L_{depth} + \mu_2 L_{multi}
    $$

    For each source frame ``s ∈ {1, 3}`` the target view is synthesised once (Eq. 1;
    `warp_image_and_depth` when a depth term needs ``D_s`` too) and the terms are (each the
    mean of its two pairs unless said otherwise):

    * ``pixel``, ``ssim``: masked means of ``mean_c|Ĩ − I|`` and of
      ``clamp((1 − SSIM)/2, 0, 1)`` (Eqs. 2–3, 5; ``ssim`` is the dissimilarity term) over the
      warp's ``valid`` mask (both warps' with ``shared_valid``), times the composite mask
      (computed per pair from that pair's photometric error) when ``use_mask``; with
      ``min_reprojection`` the per-pixel minimum over the two sources instead of their mean;
    * ``smooth``: edge-aware smoothness of the target's mean-normalised disparity (Eq. 4);
    * ``epipolar``: symmetric epipolar distance of the valid matches (Eq. 6, corrected);
    * ``reprojection``: pixel re-projection error of the valid matches through the target
      depth (Eq. 7);
    * ``depth``: scale-aligned forward–backward depth consistency over the same mask as the
      photometric terms (Eq. 8);
    * ``multiview``: the two directions of the triplet consistency between frames 1 and 3
      through ``T_31 = T_32 · T_12⁻¹``, with the depths scaled by the ratios ``s_12, s_32``
      of the depth term (Eq. 9; summed over the two directions as in the paper).

    With ``num_scales > 1`` every term that depends on the depth is averaged over the scales.
    With ``config.normalize_depth`` (the default) every frame's depth map of every scale is
    first divided by its own mean, so every term and the total are invariant to ``D → c·D`` and
    the translations of ``T_12, T_32`` are read in units of the mean target depth.

    Args:
        config: weights and switches.
        images: ``(B, 3, C, H, W)`` frames 1, 2 (target), 3, values in ``[0, 1]``.
        depths: ``(B, 3, 1, H, W)`` depths of the three frames, or a list of such tensors over
            scales (scale 0 at ``H × W``, scale ``s`` at any smaller size).
        T_12: ``(B, 4, 4)`` maps target (frame 2) points into frame 1.
        T_32: ``(B, 4, 4)`` maps target points into frame 3.
        K: ``(B, 3, 3)`` or ``(3, 3)`` intrinsics of the ``H × W`` images.
        matches: ``(B, 2, N, 4)`` pixel matches ``(x_t, y_t, x_s, y_s)``; pair 0 is target ↔
            frame 1, pair 1 target ↔ frame 3. Required when the configuration uses matches.
        matches_valid: ``(B, 2, N)`` bool; ``False`` marks padding of ``matches``.

    Returns:
        dict with one scalar per enabled term (keys from `TERMS`) and ``"total"``
        ``= Σ config.weights()[k] · terms[k]``. An empty batch (``B = 0``) gives 0 for every
        term.

    Matches with a NaN or Inf coordinate count as invalid (as in `epipolar_loss` and
    `reprojection_loss`), so a corrupt match never reaches the depth sampling and every term
    stays finite. float16 / bfloat16 inputs work: the warps and the match terms compute their
    geometry in float32.

    Example:
        >>> B, H, W = 1, 16, 24
        >>> K = torch.tensor([[20.0, 0, 11.5], [0, 20.0, 7.5], [0, 0, 1]])
        >>> images = torch.rand(B, 3, 3, H, W)
        >>> depths = torch.full((B, 3, 1, H, W), 5.0, requires_grad=True)
        >>> T = torch.eye(4).expand(B, 4, 4)
        >>> terms = snippet_losses(ABLATIONS["baseline"], images, depths, T, T, K)
        >>> sorted(terms)
        ['pixel', 'smooth', 'ssim', 'total']
        >>> terms["total"].backward()
    """
    scales, sizes = _check_inputs(config, images, depths, T_12, T_32, K, matches, matches_valid)
    H, W = sizes["H"], sizes["W"]
    poses = (T_12, T_32)
    border = None  # with "valid" SSIM the one-pixel border has no SSIM: not usable
    if config.ssim_padding == "valid":
        border = torch.zeros(1, 1, H, W, dtype=torch.bool, device=images.device)
        border[..., 1:-1, 1:-1] = True
    targets = _targets(config, images)  # shared by both pairs and every scale
    per_scale = []
    for s, (native, full) in enumerate(_depth_scales(config, scales, H, W)):
        d_target = full[:, 1]
        terms = _view_synthesis_terms(config, images, full, d_target, poses, K, border, targets)
        if config.use_reprojection:
            assert matches is not None and matches_valid is not None
            terms["reprojection"] = _mean_of_pairs(*(
                reprojection_loss(matches[:, k], matches_valid[:, k], d_target, poses[k], K)
                for k in range(2)
            ))  # fmt: skip
        terms["smooth"] = _smooth_term(config, native[:, 1], images[:, 1]) / 2**s
        per_scale.append(terms)
    terms = {name: sum(t[name] for t in per_scale) / config.num_scales for name in per_scale[0]}
    if config.use_epipolar:
        # The epipolar distance depends on the pose alone: one value for all scales.
        assert matches is not None and matches_valid is not None
        terms["epipolar"] = _mean_of_pairs(*(
            epipolar_loss(matches[:, k], matches_valid[:, k], poses[k], K,
                          units=config.epipolar_units)
            for k in range(2)
        ))  # fmt: skip
    weights = config.weights()
    terms = {name: terms[name] for name in TERMS if name in weights}
    # Eq. 10: the weighted sum of the enabled terms.
    terms["total"] = sum(weights[name] * value for name, value in terms.items())  # type: ignore[assignment]
    return terms
