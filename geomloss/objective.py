r"""The paper's total loss for a 3-view snippet, assembled from the individual terms (Eq. 10).

$$
L = \alpha L_{pixel} + (1-\alpha) L_{SSIM} + \beta L_{smooth}
+ \gamma_1 L_{epi} + \gamma_2 L_{reproj} + \mu_1 L_{depth} + \mu_2 L_{multi}
$$

with $\alpha = 0.15, \beta = 0.1, \gamma_1 = \gamma_2 = 0.001, \mu_1 = \mu_2 = 0.1$.
`ObjectiveConfig` holds the weights and the switches (its defaults are the paper's full
method); `ABLATIONS` names one configuration per row of the paper's ablation table; and
`snippet_losses` computes every enabled term and the total.

The snippet is frames ``(1, 2, 3)`` with target frame 2; the pose network predicts ``T_12`` and
``T_32`` (the paper's ``T_{2→1}`` and ``T_{2→3}``: they map target-frame points into the source
frames). Each source frame is resampled into the target view **once**: its image and, when a
depth term needs it, its depth are stacked into one `inverse_warp` call,
and the warp's mask, pixels and projected depth serve every term of that pair; the mean scale
ratios ``s_12, s_32`` of the depth term are reused by the multi-view term.
"""

from __future__ import annotations

from collections.abc import Sequence
from dataclasses import asdict, dataclass, replace

import torch
import torch.nn.functional as F

from geomloss._checks import check_choice, check_tensor
from geomloss.consistency import (
    depth_consistency_loss,
    multiview_consistency_loss,
    normalize_depth,
    scale_ratio,
)
from geomloss.epipolar import epipolar_loss, reprojection_loss
from geomloss.masks import composite_mask
from geomloss.photometric import masked_mean, smoothness_loss, ssim
from geomloss.se3 import triplet_pose
from geomloss.warp import inverse_warp

__all__ = ["ObjectiveConfig", "ABLATIONS", "TERMS", "snippet_losses"]

#: Names of the terms `snippet_losses` can return, in the order of Eq. 10.
TERMS = (
    "photometric",
    "ssim",
    "smoothness",
    "epipolar",
    "reprojection",
    "depth",
    "multiview",
)


@dataclass(frozen=True)
class ObjectiveConfig:
    """Weights and switches of the total loss (Eq. 10); the defaults are the paper's.

    Attributes:
        alpha: weight of the L1 photometric term; ``1 − alpha`` weighs the SSIM term (0.15).
        beta: weight of the edge-aware smoothness (0.1).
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

    @property
    def uses_matches(self) -> bool:
        """Whether the configuration needs sparse matches."""
        return self.use_epipolar or self.use_reprojection

    def weights(self) -> dict[str, float]:
        """The weight of every enabled term, keyed as in `TERMS` (total = Σ w·term)."""
        w = {"photometric": self.alpha, "ssim": 1.0 - self.alpha, "smoothness": self.beta}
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


def snippet_losses(
    config: ObjectiveConfig,
    images: torch.Tensor,
    depths: torch.Tensor | Sequence[torch.Tensor],
    T_12: torch.Tensor,
    T_32: torch.Tensor,
    K: torch.Tensor,
    matches: torch.Tensor | None = None,
    valid: torch.Tensor | None = None,
) -> dict[str, torch.Tensor]:
    r"""Every enabled term of the total loss (Eq. 10) for a batch of 3-view snippets.

    For each source frame ``s ∈ {1, 3}`` the target view is synthesised with
    ``inverse_warp([I_s, D_s], D_2, T_s2, K)`` and the terms are (each the mean of its two
    pairs unless said otherwise):

    * ``photometric``, ``ssim``: masked means of ``mean_c|Ĩ − I|`` and of
      ``clamp((1 − SSIM)/2, 0, 1)`` (Eqs. 2–3, 5) over the warp's ``valid`` mask, times the
      composite mask (computed per pair from that pair's photometric error) when
      ``use_mask``;
    * ``smoothness``: edge-aware smoothness of the target's mean-normalised disparity (Eq. 4);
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
        valid: ``(B, 2, N)`` bool; ``False`` marks padding.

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
        ['photometric', 'smoothness', 'ssim', 'total']
        >>> terms["total"].backward()
    """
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
        if matches is None or valid is None:
            raise ValueError("matches: required (with valid) by a configuration that uses matches")
        check_tensor(matches, "matches", ("B", 2, "N", 4), like=images, sizes=sizes)
        check_tensor(valid, "valid", ("B", 2, "N"), floating=False, dtype=torch.bool, sizes=sizes)

    B, C, H, W = sizes["B"], sizes["C"], sizes["H"], sizes["W"]
    if config.normalize_depth:
        # Sec. 3.3: the mean of the predicted depth carries no information in monocular
        # training (only D·t matters), so each frame's map is divided by its own mean at each
        # scale; without it the depth terms reward shrinking the scene towards min_depth.
        scales = [normalize_depth(d.flatten(0, 1)).view_as(d) for d in scales]
    target = images[:, 1]
    poses = (T_12, T_32)
    sources = (0, 2)
    need_depth = config.use_depth_consistency or config.use_multiview
    weights = config.weights()
    sums: dict[str, torch.Tensor] = {}

    def add(name: str, value: torch.Tensor, scale_weight: float = 1.0) -> None:
        sums[name] = sums.get(name, 0) + value * scale_weight  # type: ignore[operator]

    border = None
    if config.ssim_padding == "valid":
        border = torch.zeros(1, 1, H, W, dtype=torch.bool, device=images.device)
        border[..., 1:-1, 1:-1] = True

    for s, depth_s in enumerate(scales):
        if depth_s.shape[-2:] != (H, W):
            # monodepth2: warp at the input resolution with the upsampled coarse prediction.
            full = F.interpolate(
                depth_s.flatten(0, 1), size=(H, W), mode="bilinear", align_corners=False
            ).view(B, 3, 1, H, W)
        else:
            full = depth_s
        d_target = full[:, 1]
        ratios: list[torch.Tensor] = []
        photometric = ssim_term = depth_term = 0.0
        for k, src in enumerate(sources):
            stacked = torch.cat([images[:, src], full[:, src]], 1) if need_depth else images[:, src]
            warp = inverse_warp(stacked, d_target, poses[k], K)
            synthesized = warp.image[:, :C]
            l1 = (synthesized - target).abs().mean(dim=1, keepdim=True)
            dssim = ((1 - ssim(target, synthesized, config.ssim_padding)) / 2).clamp(0, 1)
            dssim = dssim.mean(dim=1, keepdim=True)
            mask = warp.valid
            if border is not None:
                dssim = F.pad(dssim, (1, 1, 1, 1))
                mask = mask & border
            if config.use_mask:
                error = config.alpha * l1 + (1 - config.alpha) * dssim
                mask = composite_mask(error, target, mask, config.sigma_e, config.sigma_g)
            photometric = photometric + masked_mean(l1, mask)
            ssim_term = ssim_term + masked_mean(dssim, mask)
            if need_depth:
                warped_depth = warp.image[:, C:]
                ratio = scale_ratio(d_target, warped_depth, warp.valid)
                ratios.append(ratio)
                if config.use_depth_consistency:
                    depth_term = depth_term + depth_consistency_loss(
                        d_target,
                        warped_depth,
                        mask,
                        variant=config.depth_variant,
                        projected_depth=warp.projected_depth,
                        scale=ratio,
                    )
        add("photometric", photometric / 2)
        add("ssim", ssim_term / 2)
        if config.use_depth_consistency:
            add("depth", depth_term / 2)
        if config.use_multiview:
            T_31 = triplet_pose(T_12, T_32)
            add(
                "multiview",
                multiview_consistency_loss(
                    images[:, 0],
                    images[:, 2],
                    full[:, 0],
                    full[:, 2],
                    T_31,
                    K,
                    scale_1=ratios[0],
                    scale_3=ratios[1],
                    alpha=config.alpha,
                    variant=config.depth_variant,
                ),
            )
        if config.use_reprojection:
            assert matches is not None and valid is not None
            reproj = sum(
                reprojection_loss(matches[:, k], valid[:, k], d_target, poses[k], K)
                for k in range(2)
            )
            add("reprojection", reproj / 2)
        # Smoothness at the scale's own resolution, on the image resized to it.
        native = depth_s[:, 1]
        image_s = target
        if native.shape[-2:] != (H, W):
            image_s = F.interpolate(target, size=native.shape[-2:], mode="area")
        smooth_map = 1.0 / native if config.smooth_disparity else native
        add("smoothness", smoothness_loss(smooth_map, image_s) / 2**s)

    terms = {name: value / config.num_scales for name, value in sums.items()}
    if config.use_epipolar:
        # The epipolar distance depends on the pose alone: one value for all scales.
        assert matches is not None and valid is not None
        terms["epipolar"] = sum(
            epipolar_loss(matches[:, k], valid[:, k], poses[k], K, units=config.epipolar_units)
            for k in range(2)
        ) / 2
    terms = {name: terms[name] for name in TERMS if name in weights}
    terms["total"] = sum(weights[name] * value for name, value in terms.items())  # type: ignore[assignment]
    return terms
