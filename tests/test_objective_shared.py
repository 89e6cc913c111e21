"""The objective's shared computations equal the straightforward ones they replace.

`snippet_losses` computes the target images' SSIM moments and gradient magnitude once per call
(shared by both pairs, the multi-view term and every depth scale) and the multi-view term with
`warp_image_and_depth`; these tests pin each piece against the public function it stands for,
values bit for bit, gradients to rounding (float64).
"""

from __future__ import annotations

from dataclasses import replace

import pytest
import torch

from geomloss.consistency import multiview_consistency_loss, scale_ratio
from geomloss.masks import _composite_from_magnitude, _image_gradient_magnitude, composite_mask
from geomloss.objective import ABLATIONS, _multiview_term, _targets
from geomloss.photometric import _ssim_with_target, _target_moments, ssim
from geomloss.se3 import pose_vec_to_matrix, triplet_pose
from tests.test_objective import _compare_with_frozen_copy, _inputs


@pytest.mark.parametrize("padding", ["reflect", "valid"])
def test_ssim_with_shared_target_moments_is_ssim_bit_for_bit(padding: str) -> None:
    g = torch.Generator().manual_seed(0)
    x = torch.rand(2, 3, 9, 13, generator=g, dtype=torch.float64)
    grads = []
    for shared in (False, True):
        y = torch.rand(2, 3, 9, 13, generator=torch.Generator().manual_seed(1),
                       dtype=torch.float64, requires_grad=True)
        out = _ssim_with_target(_target_moments(x, padding), y, padding) if shared else ssim(
            x, y, padding)
        (out * torch.linspace(0, 1, out.numel(), dtype=out.dtype).view_as(out)).sum().backward()
        grads.append((out.detach(), y.grad))
    assert torch.equal(grads[0][0], grads[1][0])
    assert torch.equal(grads[0][1], grads[1][1])


def test_composite_mask_from_a_shared_magnitude_is_composite_mask() -> None:
    g = torch.Generator().manual_seed(2)
    error, image = torch.rand(3, 1, 12, 17, generator=g), torch.rand(3, 3, 12, 17, generator=g)
    valid = torch.rand(3, 1, 12, 17, generator=g) > 0.3
    for v in (valid, None):
        expected = composite_mask(error, image, v, 85.0, 70.0)
        got = _composite_from_magnitude(error, _image_gradient_magnitude(image), v, 85.0, 70.0)
        assert torch.equal(got, expected)


@pytest.mark.parametrize("variant", ["mean_aligned", "projected"])
def test_multiview_term_equals_multiview_consistency_loss(variant: str) -> None:
    images, depths, _, _, K, _, _ = _inputs(5)
    vec = 0.05 * torch.randn(2, 2, 6, generator=torch.Generator().manual_seed(5),
                             dtype=torch.float64)
    config = replace(ABLATIONS["mask"], depth_variant=variant)
    results = []
    for shared in (True, False):
        d = depths.clone().requires_grad_()
        v = vec.clone().requires_grad_()
        T = pose_vec_to_matrix(v)
        T_31 = triplet_pose(T[:, 0], T[:, 1])
        ratios = tuple(scale_ratio(d[:, 1], d[:, k] * (1 + 0.1 * k), d[:, 1] > 0)
                       for k in (0, 2))
        if shared:
            loss = _multiview_term(config, images, d, T_31, K, ratios, _targets(config, images))
        else:
            loss = multiview_consistency_loss(
                images[:, 0], images[:, 2], d[:, 0], d[:, 2], T_31, K, scale_1=ratios[0],
                scale_3=ratios[1], alpha=config.alpha, variant=variant,
            )  # fmt: skip
        loss.backward()
        results.append((loss.detach(), d.grad, v.grad))
    (a, *ga), (b, *gb) = results
    # One helper computes both, with the target moments shared or recomputed: the same
    # operations in the same order, so values and gradients are equal bit for bit.
    assert torch.equal(a, b)
    for x, y in zip(ga, gb, strict=True):
        assert torch.equal(x, y)


@pytest.mark.parametrize("dtype", [torch.float32, torch.float64])
def test_training_configuration_equals_the_frozen_copy(dtype: torch.dtype) -> None:
    """The demo's configuration (full objective, projected depths, several scales)."""
    config = replace(ABLATIONS["mask"], depth_variant="projected", num_scales=2)
    _compare_with_frozen_copy(config, dtype, 47)
