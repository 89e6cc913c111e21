"""Tests for geomloss.masks: NumPy references, kept fractions, gradients, degenerate inputs."""

from __future__ import annotations

import math

import numpy as np
import pytest
import torch
from hypothesis import given
from hypothesis import strategies as st

from geomloss.masks import composite_mask, error_percentile_mask, gradient_percentile_mask
from geomloss.photometric import masked_mean, photometric_error
from tests.reference.masks_ref import (
    composite_mask_ref,
    error_percentile_mask_ref,
    gradient_percentile_mask_ref,
)

DTYPES = [torch.float32, torch.float64]

shapes = st.tuples(st.integers(1, 3), st.integers(1, 3), st.integers(2, 7), st.integers(2, 8))
percentiles = st.one_of(st.sampled_from([0.0, 10.0, 50.0, 90.0, 100.0]), st.floats(0.0, 100.0))
valid_kinds = st.sampled_from(["none", "random", "empty_one", "float"])


def _rand(seed: int, shape, dtype=torch.float64) -> torch.Tensor:
    return torch.rand(shape, generator=torch.Generator().manual_seed(seed), dtype=torch.float64).to(
        dtype
    )


def _valid(kind: str, seed: int, b: int, h: int, w: int, dtype) -> torch.Tensor | None:
    if kind == "none":
        return None
    v = _rand(seed, (b, 1, h, w)) < 0.7
    if kind == "empty_one":
        v[0] = False
    return v.to(dtype) if kind == "float" else v


def _np(v):
    return None if v is None else v.numpy()


@pytest.mark.parametrize("dtype", DTYPES)
@given(shape=shapes, seed=st.integers(0, 2**16), p=percentiles, kind=valid_kinds)
def test_error_percentile_mask_matches_reference(dtype, shape, seed, p, kind):
    b, _, h, w = shape
    err = _rand(seed, (b, 1, h, w), dtype)
    valid = _valid(kind, seed + 1, b, h, w, dtype)
    got = error_percentile_mask(err, p, valid)
    assert got.dtype == torch.bool and got.shape == err.shape
    np.testing.assert_array_equal(got.numpy(), error_percentile_mask_ref(err.numpy(), p, _np(valid)))


@pytest.mark.parametrize("dtype", DTYPES)
@given(shape=shapes, seed=st.integers(0, 2**16), p=percentiles, kind=valid_kinds)
def test_gradient_percentile_mask_matches_reference(dtype, shape, seed, p, kind):
    b, c, h, w = shape
    img = _rand(seed, shape, torch.float64)
    valid = _valid(kind, seed + 1, b, h, w, dtype)
    # Compare in float64 on the magnitudes themselves; the float32 run checks the dtype path
    # against the float64 result (ties between near-equal float32 magnitudes are rounding noise).
    got = gradient_percentile_mask(img.to(dtype), p, valid)
    want = gradient_percentile_mask_ref(img.numpy(), p, _np(valid))
    if dtype == torch.float64:
        np.testing.assert_array_equal(got.numpy(), want)
    else:
        assert (got.numpy() != want).mean() <= 0.05


@given(shape=shapes, seed=st.integers(0, 2**16), se=percentiles, sg=percentiles, kind=valid_kinds)
def test_composite_mask_matches_reference(shape, seed, se, sg, kind):
    b, c, h, w = shape
    err = _rand(seed, (b, 1, h, w))
    img = _rand(seed + 2, shape)
    valid = _valid(kind, seed + 1, b, h, w, torch.float64)
    got = composite_mask(err, img, valid, sigma_e=se, sigma_g=sg)
    want = composite_mask_ref(err.numpy(), img.numpy(), _np(valid), se, sg)
    np.testing.assert_array_equal(got.numpy(), want)


def test_reference_gradient_agrees_with_numpy_gradient():
    from tests.reference.masks_ref import image_gradient_ref

    img = _rand(0, (2, 3, 5, 6)).numpy()
    gy, gx = np.gradient(img.mean(1), axis=(1, 2))
    np.testing.assert_allclose(image_gradient_ref(img)[:, 0], np.hypot(gx, gy), atol=1e-12)


def test_default_percentiles_are_the_papers_90():
    # sigma_e = sigma_g = 90 by default (the paper's), on maps where 90 and 91 select
    # different pixels (kills 90.0 -> 90.9 / 91.0 in either default).
    error, image = _rand(2, (1, 1, 10, 20)), _rand(3, (1, 3, 10, 20))  # 200 pixels
    for fn, x in ((error_percentile_mask, error), (gradient_percentile_mask, image)):
        want = fn(x, 90.0)
        assert not torch.equal(want, fn(x, 90.9))
        assert torch.equal(fn(x), want), fn.__name__


@pytest.mark.parametrize("shape", [(2, 3, 5, 6), (1, 1, 2, 2), (1, 2, 3, 7)])
def test_gradient_magnitude_matches_reference(shape):
    # The magnitude itself, not only the selection it feeds: central differences halved
    # inside, one-sided at the borders (kills / 2 -> / 2.02, which rarely moves a percentile).
    from geomloss.masks import _image_gradient_magnitude
    from tests.reference.masks_ref import image_gradient_ref

    img = _rand(1, shape)
    want = image_gradient_ref(img.numpy())
    np.testing.assert_allclose(_image_gradient_magnitude(img).numpy(), want, rtol=0, atol=1e-12)


# --------------------------------------------------------------------------------------------
# Properties
# --------------------------------------------------------------------------------------------


@pytest.mark.parametrize("dtype", DTYPES)
def test_kept_fractions_on_distinct_values(dtype):
    b, h, w = 3, 40, 50
    n = h * w
    err = torch.randperm(b * n, generator=torch.Generator().manual_seed(0)).reshape(b, 1, h, w)
    err = err.to(dtype)
    keep = error_percentile_mask(err, 90)
    assert keep.sum((1, 2, 3)).tolist() == [math.ceil(0.9 * n)] * b  # exactly 10 % dropped
    for i in range(b):
        assert err[i][keep[i]].max() < err[i][~keep[i]].min()
    img = _rand(1, (b, 3, h, w), dtype)
    keep_g = gradient_percentile_mask(img, 90)
    assert keep_g.sum((1, 2, 3)).tolist() == [math.ceil(0.1 * n)] * b  # exactly 10 % kept
    comp = composite_mask(err, img)
    assert (comp == (keep & keep_g)).all()
    assert (comp.sum((1, 2, 3)) <= math.ceil(0.1 * n)).all()


def test_percentile_over_valid_pixels_only():
    b, h, w = 2, 20, 30
    err = torch.rand(b, 1, h, w, generator=torch.Generator().manual_seed(0))
    valid = torch.rand(b, 1, h, w, generator=torch.Generator().manual_seed(1)) < 0.5
    keep = error_percentile_mask(err, 90, valid)
    assert not (keep & ~valid).any()
    n = valid.sum((1, 2, 3))
    assert keep.sum((1, 2, 3)).tolist() == [math.ceil(0.9 * k) for k in n.tolist()]
    keep_g = gradient_percentile_mask(torch.rand(b, 3, h, w), 90, valid)
    assert keep_g.sum((1, 2, 3)).tolist() == [math.ceil(0.1 * k) for k in n.tolist()]


def test_masks_are_per_image():
    err = torch.rand(2, 1, 10, 10, generator=torch.Generator().manual_seed(0))
    both = error_percentile_mask(torch.cat([err[:1], 100 + err[1:]]), 50)
    torch.testing.assert_close(both, error_percentile_mask(err, 50))


def test_thresholds_carry_no_gradient_but_masked_loss_is_differentiable():
    t = torch.rand(2, 3, 12, 14, generator=torch.Generator().manual_seed(0))
    s = torch.rand(2, 3, 12, 14, generator=torch.Generator().manual_seed(1)).requires_grad_()
    err = photometric_error(t, s)
    mask = composite_mask(err, t, torch.ones_like(err, dtype=torch.bool), 90, 50)
    assert not mask.requires_grad and mask.dtype == torch.bool
    loss = masked_mean(err, mask)
    (g,) = torch.autograd.grad(loss, s)
    assert torch.isfinite(g).all() and g.abs().sum() > 0
    # Gradient equals that of the mean over the (fixed) selected pixels.
    (g_ref,) = torch.autograd.grad(photometric_error(t, s)[mask].mean(), s)
    torch.testing.assert_close(g, g_ref)


# --------------------------------------------------------------------------------------------
# Degenerate inputs
# --------------------------------------------------------------------------------------------


@pytest.mark.parametrize("dtype", DTYPES)
def test_empty_valid_gives_empty_masks_and_zero_loss(dtype):
    err = torch.rand(2, 1, 6, 7, dtype=dtype, requires_grad=True)
    img = torch.rand(2, 3, 6, 7, dtype=dtype)
    for valid in (torch.zeros(2, 1, 6, 7, dtype=torch.bool), torch.zeros(2, 1, 6, 7, dtype=dtype)):
        for m in (
            error_percentile_mask(err, 90, valid),
            gradient_percentile_mask(img, 90, valid),
            composite_mask(err, img, valid),
        ):
            assert m.dtype == torch.bool and not m.any()
        loss = masked_mean(err, composite_mask(err, img, valid))
        (g,) = torch.autograd.grad(loss, err)
        assert loss == 0 and (g == 0).all()


@pytest.mark.parametrize("dtype", DTYPES)
def test_constant_inputs(dtype):
    # Ties at the threshold are kept: a constant error keeps everything, a constant image (zero
    # gradient everywhere) keeps every valid pixel.
    err = torch.full((2, 1, 5, 6), 0.3, dtype=dtype)
    img = torch.full((2, 3, 5, 6), 0.7, dtype=dtype)
    assert error_percentile_mask(err).all()
    assert gradient_percentile_mask(img).all()
    assert composite_mask(err, img).all()


def test_single_pixel_and_extreme_percentiles():
    err = torch.rand(2, 1, 4, 5, generator=torch.Generator().manual_seed(0))
    assert error_percentile_mask(err, 100).all()
    assert (error_percentile_mask(err, 0).sum((1, 2, 3)) == 1).all()  # the minimum survives
    assert (gradient_percentile_mask(torch.rand(2, 1, 4, 5), 100).sum((1, 2, 3)) == 1).all()
    one = torch.zeros(2, 1, 4, 5, dtype=torch.bool)
    one[:, :, 2, 3] = True
    assert (error_percentile_mask(err, 90, one) == one).all()


# --------------------------------------------------------------------------------------------
# Bad inputs
# --------------------------------------------------------------------------------------------


def test_bad_inputs():
    err = torch.rand(2, 1, 5, 6)
    img = torch.rand(2, 3, 5, 6)
    with pytest.raises(ValueError, match="^error"):
        error_percentile_mask(torch.rand(2, 2, 5, 6))
    with pytest.raises(ValueError, match="percentile"):
        error_percentile_mask(err, 101)
    with pytest.raises(ValueError, match="percentile"):
        gradient_percentile_mask(img, -1)
    with pytest.raises(TypeError, match="percentile"):
        error_percentile_mask(err, "90")
    with pytest.raises(ValueError, match="valid"):
        error_percentile_mask(err, 90, torch.ones(2, 1, 5, 5, dtype=torch.bool))
    with pytest.raises(TypeError, match="valid"):
        error_percentile_mask(err, 90, torch.ones(2, 1, 5, 6, dtype=torch.int32))
    with pytest.raises(ValueError, match="^image"):
        gradient_percentile_mask(torch.rand(3, 5, 6))
    with pytest.raises(ValueError, match="^image"):
        gradient_percentile_mask(torch.rand(1, 3, 1, 6))
    with pytest.raises(ValueError, match="^image"):
        composite_mask(err, torch.rand(3, 3, 5, 6))
    with pytest.raises(ValueError, match="sigma_e"):
        composite_mask(err, img, sigma_e=120)
    with pytest.raises(ValueError, match="sigma_g"):
        composite_mask(err, img, sigma_g=-5)
    with pytest.raises(TypeError, match="^image"):
        composite_mask(err, img.double())


@given(seed=st.integers(0, 2**16), p=percentiles, b=st.integers(1, 4), n=st.integers(1, 60))
def test_sort_and_kthvalue_selection_paths_agree(seed, p, b, n):
    """The accelerator path (sort + gather, no sync) equals the CPU path (per-image kthvalue)."""
    from geomloss.masks import _kth_smallest

    v = _rand(seed, (b, n))
    valid = _rand(seed + 1, (b, n)) < 0.6
    valid[0] = False  # an empty row returns +inf on both paths
    a = _kth_smallest(v, valid, p, use_sort=True)
    c = _kth_smallest(v, valid, p, use_sort=False)
    torch.testing.assert_close(a, c)
    full = torch.ones_like(valid)
    torch.testing.assert_close(_kth_smallest(v, None, p, False), _kth_smallest(v, full, p, True))


# ----------------------------------------------------------------------------- hostile input
@pytest.mark.parametrize("with_valid", [False, True])
def test_empty_batch_gives_empty_masks(with_valid):
    error, image = torch.rand(0, 1, 6, 7), torch.rand(0, 3, 6, 7)
    valid = torch.ones(0, 1, 6, 7, dtype=torch.bool) if with_valid else None
    for mask in (
        composite_mask(error, image, valid),
        error_percentile_mask(error, 90, valid),
        gradient_percentile_mask(image, 90, valid),
    ):
        assert mask.dtype == torch.bool and mask.shape == (0, 1, 6, 7)


def test_numpy_arguments_are_type_errors_naming_them():
    error, image = torch.rand(1, 1, 6, 7), torch.rand(1, 3, 6, 7)
    with pytest.raises(TypeError, match="error"):
        composite_mask(error.numpy(), image)
    with pytest.raises(TypeError, match="image"):
        composite_mask(error, image.numpy())
    with pytest.raises(TypeError, match="valid"):
        composite_mask(error, image, np.ones((1, 1, 6, 7), dtype=bool))


# The sort path's rank k = max(1, ceil(n·p/100)) on a grid of counts and percentiles: the draws
# above rarely land where n·p/100 is just above an integer, the only place a slightly different
# divisor changes the ceiling (n = 3, p = 33.5: rank 2, not 1). Kills `percent / 100` ->
# `percent / 101.0` in _kth_smallest's sort path.
def test_sort_path_rank_is_the_nearest_rank_on_a_grid():
    from geomloss.masks import _kth_smallest

    N = 30
    # row b holds the values 1..N in a scrambled order, those <= b + 1 valid (n_b = b + 1)
    values = torch.stack([torch.randperm(N, generator=torch.Generator().manual_seed(b)) + 1.0
                          for b in range(N)]).double()  # fmt: skip
    valid = torch.stack([values[b] <= b + 1 for b in range(N)])
    assert (valid.sum(dim=1) == torch.arange(1, N + 1)).all()
    for p in np.arange(0.0, 100.01, 0.5):
        k = [max(1, math.ceil(n * p / 100)) for n in range(1, N + 1)]
        for use_sort in (True, False):
            got = _kth_smallest(values, valid, float(p), use_sort=use_sort)
            assert got[:, 0].tolist() == [float(kk) for kk in k], (p, use_sort)  # k-th is k
