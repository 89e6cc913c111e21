"""Tests for geomloss.photometric: NumPy references, kornia cross-check, properties, gradients."""

from __future__ import annotations

import numpy as np
import pytest
import torch
from hypothesis import given
from hypothesis import strategies as st

from geomloss.photometric import masked_mean, photometric_error, smoothness_loss, ssim
from tests.conftest import TOLERANCES
from tests.reference.photometric_ref import (
    masked_mean_ref,
    photometric_error_ref,
    smoothness_ref,
    ssim_ref,
)

DTYPES = [torch.float32, torch.float64]
PADDINGS = ["reflect", "valid"]


def _images(seed: int, shape: tuple[int, ...], dtype=torch.float64, low=0.0, high=1.0):
    g = torch.Generator().manual_seed(seed)
    return low + (high - low) * torch.rand(shape, generator=g, dtype=torch.float64).to(dtype)


shapes = st.tuples(
    st.integers(1, 2), st.integers(1, 3), st.integers(3, 6), st.integers(3, 7)
)  # (B, C, H, W)


# --------------------------------------------------------------------------------------------
# Reference comparisons
# --------------------------------------------------------------------------------------------


def test_reference_ssim_matches_kornia_with_its_window():
    """Self-check of the NumPy reference against an independent implementation.

    kornia.metrics.ssim cannot be an oracle for our ``ssim`` itself: its window is always a
    sampled Gaussian with sigma = 1.5 (weights [0.80, 1, 0.80] for size 3, not a box), and its
    'same' padding is reflection. So we feed *our reference* kornia's normalised 3×3 Gaussian
    window and compare on reflect ('same') and 'valid' padding; that pins the reference's formula
    (denominators, centred moments, reflection) to a second implementation.
    """
    import kornia

    k1 = kornia.filters.get_gaussian_kernel1d(3, 1.5, dtype=torch.float64).reshape(-1).numpy()
    window = np.outer(k1, k1)
    x = _images(0, (2, 3, 5, 6))
    y = _images(1, (2, 3, 5, 6))
    for ours, theirs in (("reflect", "same"), ("valid", "valid")):
        got = kornia.metrics.ssim(x, y, 3, padding=theirs).numpy()
        np.testing.assert_allclose(ssim_ref(x.numpy(), y.numpy(), ours, window), got, atol=1e-10)


@pytest.mark.parametrize("dtype", DTYPES)
@pytest.mark.parametrize("padding", PADDINGS)
@given(shape=shapes, seed=st.integers(0, 2**16))
def test_ssim_matches_reference(dtype, padding, shape, seed):
    x = _images(seed, shape, dtype)
    y = _images(seed + 1, shape, dtype)
    got = ssim(x, y, padding=padding)
    want = ssim_ref(x.double().numpy(), y.double().numpy(), padding)
    assert got.dtype == dtype and tuple(got.shape) == want.shape
    atol = 1e-4 if dtype == torch.float32 else 1e-10  # SSIM ratios amplify float32 rounding
    np.testing.assert_allclose(got.double().numpy(), want, atol=atol, rtol=0)


@pytest.mark.parametrize("dtype", DTYPES)
@pytest.mark.parametrize("padding", PADDINGS)
@given(shape=shapes, seed=st.integers(0, 2**16), alpha=st.floats(0.0, 1.0))
def test_photometric_error_matches_reference(dtype, padding, shape, seed, alpha):
    t = _images(seed, shape, dtype)
    s = _images(seed + 7, shape, dtype)
    got = photometric_error(t, s, alpha=alpha, padding=padding)
    want = photometric_error_ref(t.double().numpy(), s.double().numpy(), alpha, padding)
    assert tuple(got.shape) == (shape[0], 1, shape[2], shape[3])
    atol = 1e-5 if dtype == torch.float32 else 1e-10
    np.testing.assert_allclose(got.double().numpy(), want, atol=atol, rtol=0)


@pytest.mark.parametrize("shape", [(1, 2, 2, 5), (2, 1, 4, 2), (1, 1, 2, 2)])
def test_ssim_reflect_works_down_to_two_pixels(shape):
    # Reflect padding needs H, W >= 2 (the documented limit), not 3 like "valid": a 2-pixel
    # side is accepted and matches the reference (kills need = 2 -> 3 in ssim).
    x, y = _images(3, shape), _images(4, shape)
    want = ssim_ref(x.numpy(), y.numpy(), "reflect")
    np.testing.assert_allclose(ssim(x, y).numpy(), want, atol=1e-10, rtol=0)
    err = photometric_error(x, y, alpha=0.3)
    want = photometric_error_ref(x.numpy(), y.numpy(), 0.3, "reflect")
    np.testing.assert_allclose(err.numpy(), want, atol=1e-10, rtol=0)


@pytest.mark.parametrize("padding", PADDINGS)
@pytest.mark.parametrize("alpha", [0.0, 1.0])
def test_photometric_error_accepts_both_ends_of_alpha(padding, alpha):
    # alpha in [0, 1] is closed at both ends: 0 is pure DSSIM, 1 pure L1 (kills 0.0 <= alpha ->
    # 0.0 < alpha, and its twin at 1).
    t, s = _images(5, (2, 3, 5, 6)), _images(6, (2, 3, 5, 6))
    got = photometric_error(t, s, alpha=alpha, padding=padding)
    want = photometric_error_ref(t.numpy(), s.numpy(), alpha, padding)
    np.testing.assert_allclose(got.numpy(), want, atol=1e-10, rtol=0)
    if alpha == 1.0 and padding == "reflect":
        l1 = (t - s).abs().mean(dim=1, keepdim=True)
        np.testing.assert_allclose(got.numpy(), l1.numpy(), atol=1e-12, rtol=0)


@pytest.mark.parametrize("size", [(2, 5), (5, 2), (2, 2)])
def test_smoothness_accepts_two_rows_or_columns(size):
    # H, W >= 2 is the documented limit (one difference per axis), not 3.
    g = torch.Generator().manual_seed(9)
    disp = torch.rand(1, 1, *size, generator=g, dtype=torch.float64) + 0.1
    image = torch.rand(1, 3, *size, generator=g, dtype=torch.float64)
    got = smoothness_loss(disp, image)
    np.testing.assert_allclose(got.item(), smoothness_ref(disp.numpy(), image.numpy()),
                               rtol=1e-12)


def test_photometric_error_default_alpha_is_the_papers():
    t, s = _images(7, (2, 3, 5, 6)), _images(8, (2, 3, 5, 6))
    assert torch.equal(photometric_error(t, s), photometric_error(t, s, alpha=0.15))
    assert not torch.equal(photometric_error(t, s), photometric_error(t, s, alpha=0.1515))


@pytest.mark.parametrize("dtype", DTYPES)
@pytest.mark.parametrize("reduction", ["mean", "none"])
@given(shape=shapes, seed=st.integers(0, 2**16))
def test_smoothness_matches_reference(dtype, reduction, shape, seed):
    b, c, h, w = shape
    disp = _images(seed, (b, 1, h, w), dtype, 0.05, 2.0)
    img = _images(seed + 3, shape, dtype)
    got = smoothness_loss(disp, img, reduction=reduction)
    want = smoothness_ref(disp.double().numpy(), img.double().numpy(), reduction)
    np.testing.assert_allclose(got.double().numpy(), want, **TOLERANCES[dtype])


@pytest.mark.parametrize("dtype", DTYPES)
@pytest.mark.parametrize("per_image", [False, True])
@given(
    shape=shapes,
    seed=st.integers(0, 2**16),
    p=st.floats(0.0, 1.0),
    kind=st.sampled_from(["bool", "float", "none", "per_channel"]),
)
def test_masked_mean_matches_reference(dtype, per_image, shape, seed, p, kind):
    b, c, h, w = shape
    x = _images(seed, shape, dtype, -2.0, 2.0)
    g = torch.Generator().manual_seed(seed + 11)
    ch = c if kind == "per_channel" else 1
    m = torch.rand((b, ch, h, w), generator=g) < p
    mask = None if kind == "none" else (m.to(dtype) if kind == "float" else m)
    got = masked_mean(x, mask, per_image=per_image)
    want = masked_mean_ref(x.double().numpy(), None if mask is None else m.numpy(), per_image)
    assert got.shape == ((b,) if per_image else ())
    np.testing.assert_allclose(got.double().numpy(), want, **TOLERANCES[dtype])


# --------------------------------------------------------------------------------------------
# Properties
# --------------------------------------------------------------------------------------------


@pytest.mark.parametrize("padding", PADDINGS)
@given(shape=shapes, seed=st.integers(0, 2**16))
def test_ssim_properties(padding, shape, seed):
    x = _images(seed, shape)
    y = _images(seed + 1, shape)
    torch.testing.assert_close(ssim(x, x, padding), torch.ones_like(ssim(x, x, padding)))
    torch.testing.assert_close(ssim(x, y, padding), ssim(y, x, padding))
    assert (ssim(x, y, padding).abs() <= 1 + 1e-12).all()
    e = photometric_error(x, x, padding=padding)
    torch.testing.assert_close(e, torch.zeros_like(e))


def test_ssim_typo_denominators_would_fail():
    """The paper's printed denominators (μx²μy², σx + σy) give SSIM(x, x) ≠ 1; ours give 1."""
    x = _images(5, (1, 1, 6, 6))
    assert torch.allclose(ssim(x, x), torch.ones(1, 1, 6, 6, dtype=torch.float64))
    mu = torch.nn.functional.avg_pool2d(torch.nn.functional.pad(x, (1,) * 4, mode="reflect"), 3, 1)
    var = torch.nn.functional.avg_pool2d(
        torch.nn.functional.pad(x * x, (1,) * 4, mode="reflect"), 3, 1) - mu**2
    typo = (2 * mu * mu + 1e-4) * (2 * var + 9e-4) / ((mu**2 * mu**2 + 1e-4) * (2 * var + 9e-4))
    assert not torch.allclose(typo, torch.ones_like(typo), atol=1e-2)


def test_valid_padding_border_is_zero_and_aligned():
    t = _images(0, (2, 3, 6, 7))
    s = _images(1, (2, 3, 6, 7))
    e = photometric_error(t, s, padding="valid")
    assert e.shape == (2, 1, 6, 7)
    border = torch.ones(6, 7, dtype=torch.bool)
    border[1:-1, 1:-1] = False
    assert (e[..., border] == 0).all()
    # Interior pixel (i, j) uses the window centred on (i, j), exactly like reflect padding does.
    torch.testing.assert_close(e[..., 1:-1, 1:-1], photometric_error(t, s)[..., 1:-1, 1:-1])


def test_smoothness_is_scale_invariant_and_zero_on_constant():
    d = _images(0, (2, 1, 5, 6), low=0.1, high=1.0)
    img = _images(1, (2, 3, 5, 6))
    torch.testing.assert_close(smoothness_loss(3.7 * d, img), smoothness_loss(d, img))
    assert smoothness_loss(torch.full_like(d, 0.3), img) == 0


def test_masked_mean_ignores_non_finite_outside_mask():
    x = torch.tensor([[[[1.0, float("inf")], [float("nan"), 3.0]]]], requires_grad=True)
    mask = torch.tensor([[[[True, False], [False, True]]]])
    y = masked_mean(x, mask)
    y.backward()
    assert y.item() == 2.0
    assert torch.isfinite(x.grad).all()
    torch.testing.assert_close(x.grad, 0.5 * mask.float())


@pytest.mark.parametrize("per_image", [False, True])
def test_masked_mean_soft_mask_lighter_than_one_pixel(per_image):
    # A soft mask whose whole weight is below one pixel's is still a weighted mean: only an
    # empty mask (weight exactly 0) is special.
    x = torch.tensor([[[[2.0, 4.0]]]], dtype=torch.float64)
    mask = torch.tensor([[[[0.1, 0.3]]]], dtype=torch.float64)
    y = masked_mean(x, mask, per_image=per_image)
    torch.testing.assert_close(y.reshape(()), torch.tensor(3.5, dtype=torch.float64))


@pytest.mark.parametrize("dtype", DTYPES)
@pytest.mark.parametrize("per_image", [False, True])
def test_masked_mean_empty_mask_is_zero_with_zero_gradient(dtype, per_image):
    x = _images(0, (2, 3, 4, 5), dtype).requires_grad_()
    for mask in (torch.zeros(2, 1, 4, 5, dtype=torch.bool), torch.zeros(2, 1, 4, 5, dtype=dtype)):
        y = masked_mean(x, mask, per_image=per_image)
        (g,) = torch.autograd.grad(y.sum(), x)
        assert (y == 0).all()
        assert (g == 0).all()
    # One empty image among non-empty ones: the empty one contributes 0, never NaN.
    mask = torch.ones(2, 1, 4, 5, dtype=torch.bool)
    mask[1] = False
    y = masked_mean(x, mask, per_image=True)
    assert y[1] == 0 and torch.isfinite(y).all()


# --------------------------------------------------------------------------------------------
# Degenerate inputs: finite values and finite gradients
# --------------------------------------------------------------------------------------------


@pytest.mark.parametrize("dtype", DTYPES)
@pytest.mark.parametrize("padding", PADDINGS)
def test_constant_images_finite(dtype, padding):
    for a, b in ((0.0, 0.0), (0.5, 0.5), (0.2, 0.9), (1.0, 0.0)):
        t = torch.full((1, 3, 5, 5), a, dtype=dtype, requires_grad=True)
        s = torch.full((1, 3, 5, 5), b, dtype=dtype, requires_grad=True)
        e = photometric_error(t, s, padding=padding)
        gt, gs = torch.autograd.grad(e.mean(), (t, s))
        assert torch.isfinite(e).all() and torch.isfinite(gt).all() and torch.isfinite(gs).all()
        if a == b:
            assert e.abs().max() < 1e-6


@pytest.mark.parametrize("dtype", DTYPES)
def test_smoothness_degenerate_finite(dtype):
    img = _images(0, (2, 3, 4, 5), dtype)
    for value in (0.0, 1.0):  # all-zero disparity: no 0/0 in the normalisation
        d = torch.full((2, 1, 4, 5), value, dtype=dtype, requires_grad=True)
        loss = smoothness_loss(d, img)
        (g,) = torch.autograd.grad(loss, d)
        assert loss == 0 and torch.isfinite(g).all()
    d = _images(1, (2, 1, 4, 5), dtype, 0.1, 1.0).requires_grad_()
    loss = smoothness_loss(d, torch.zeros_like(img))  # constant image: weights e^0 = 1
    (g,) = torch.autograd.grad(loss, d)
    assert torch.isfinite(g).all()


# --------------------------------------------------------------------------------------------
# Gradients
# --------------------------------------------------------------------------------------------


@pytest.mark.parametrize("padding", PADDINGS)
def test_gradcheck_ssim(padding):
    x = _images(0, (2, 2, 4, 5)).requires_grad_()
    y = _images(1, (2, 2, 4, 5)).requires_grad_()
    assert torch.autograd.gradcheck(lambda a, b: ssim(a, b, padding), (x, y))


@pytest.mark.parametrize("padding", PADDINGS)
def test_gradcheck_photometric_error(padding):
    # Away from t == s, where |·| and the clamp at 0 have kinks.
    t = _images(0, (1, 2, 4, 5)).requires_grad_()
    s = _images(1, (1, 2, 4, 5)).requires_grad_()
    assert torch.autograd.gradcheck(lambda a, b: photometric_error(a, b, padding=padding), (t, s))


@pytest.mark.parametrize("reduction", ["mean", "none"])
def test_gradcheck_smoothness(reduction):
    d = _images(0, (2, 1, 4, 5), low=0.1, high=1.0).requires_grad_()
    img = _images(1, (2, 3, 4, 5)).requires_grad_()
    assert torch.autograd.gradcheck(lambda a, b: smoothness_loss(a, b, reduction=reduction), (d, img))


def test_gradcheck_masked_mean():
    x = _images(0, (2, 2, 3, 4)).requires_grad_()
    mask = _images(1, (2, 1, 3, 4)) > 0.5
    empty = torch.zeros_like(mask)
    for m, per_image in ((mask, False), (mask, True), (empty, False), (None, False)):
        assert torch.autograd.gradcheck(lambda a, m=m, p=per_image: masked_mean(a, m, per_image=p), (x,))


def test_float32_gradients_finite_and_match_float64():
    t64 = _images(0, (2, 3, 6, 7)).requires_grad_()
    s64 = _images(1, (2, 3, 6, 7)).requires_grad_()
    d64 = _images(2, (2, 1, 6, 7), low=0.1, high=1.0).requires_grad_()
    t32, s32, d32 = (a.detach().float().requires_grad_() for a in (t64, s64, d64))

    def total(t, s, d):
        mask = torch.ones_like(d, dtype=torch.bool)
        return masked_mean(photometric_error(t, s), mask) + smoothness_loss(d, t)

    g64 = torch.autograd.grad(total(t64, s64, d64), (t64, s64, d64))
    g32 = torch.autograd.grad(total(t32, s32, d32), (t32, s32, d32))
    for a, b in zip(g32, g64, strict=True):
        assert torch.isfinite(a).all()
        torch.testing.assert_close(a.double(), b, atol=1e-5, rtol=1e-3)


# --------------------------------------------------------------------------------------------
# Bad inputs
# --------------------------------------------------------------------------------------------


def test_bad_inputs():
    x = torch.rand(1, 3, 5, 5)
    with pytest.raises(ValueError, match="^y"):
        ssim(x, torch.rand(1, 3, 5, 4))
    with pytest.raises(ValueError, match="^x"):
        ssim(torch.rand(3, 5, 5), x)
    with pytest.raises(TypeError, match="^y"):
        ssim(x, x.double())
    with pytest.raises(TypeError, match="^x"):
        ssim(torch.ones(1, 3, 5, 5, dtype=torch.int64), x)
    with pytest.raises(ValueError, match="padding"):
        ssim(x, x, padding="same")
    with pytest.raises(ValueError, match="^x"):
        ssim(torch.rand(1, 1, 2, 5), torch.rand(1, 1, 2, 5), padding="valid")
    with pytest.raises(ValueError, match="^x"):
        ssim(torch.rand(1, 1, 1, 5), torch.rand(1, 1, 1, 5))
    with pytest.raises(ValueError, match="synthesized"):
        photometric_error(x, torch.rand(1, 1, 5, 5))
    with pytest.raises(ValueError, match="^target"):
        photometric_error(torch.rand(1, 1, 2, 5), torch.rand(1, 1, 2, 5), padding="valid")
    with pytest.raises(ValueError, match="alpha"):
        photometric_error(x, x, alpha=1.5)
    # just above 1 is refused too; a bool or a string is not a weight
    with pytest.raises(ValueError, match=r"^alpha: expected a value in \[0, 1\], got 1.005"):
        photometric_error(x, x, alpha=1.005)
    for bad in (True, "0.5"):
        with pytest.raises(TypeError, match="^alpha: expected a number"):
            photometric_error(x, x, alpha=bad)
    with pytest.raises(ValueError, match="mask"):
        masked_mean(x, torch.ones(1, 1, 5, 4, dtype=torch.bool))
    with pytest.raises(ValueError, match="mask"):
        masked_mean(x, torch.ones(1, 2, 5, 5, dtype=torch.bool))
    with pytest.raises(TypeError, match="mask"):
        masked_mean(x, torch.ones(1, 1, 5, 5, dtype=torch.int64))
    with pytest.raises(ValueError, match="disp"):
        smoothness_loss(torch.rand(1, 2, 5, 5), x)
    with pytest.raises(ValueError, match="image"):
        smoothness_loss(torch.rand(1, 1, 5, 5), torch.rand(2, 3, 5, 5))
    with pytest.raises(ValueError, match="disp"):
        smoothness_loss(torch.rand(1, 1, 1, 5), torch.rand(1, 3, 1, 5))
    with pytest.raises(ValueError, match="reduction"):
        smoothness_loss(torch.rand(1, 1, 5, 5), x, reduction="sum")


# ----------------------------------------------------------------------------- hostile input
def test_empty_batch_gives_zero_or_empty_results():
    x, d = torch.rand(0, 3, 6, 7), torch.rand(0, 1, 6, 7, requires_grad=True)
    loss = smoothness_loss(d, x)
    assert loss.shape == () and loss.item() == 0.0
    loss.backward()
    assert smoothness_loss(d, x, reduction="none").shape == (0, 1, 6, 7)
    assert ssim(x, x).shape == (0, 3, 6, 7)
    assert photometric_error(x, x).shape == (0, 1, 6, 7)
    assert masked_mean(x).item() == 0.0
    assert masked_mean(x, torch.ones(0, 1, 6, 7, dtype=torch.bool)).item() == 0.0
    assert masked_mean(x, per_image=True).shape == (0,)


def test_numpy_arguments_are_type_errors_naming_them():
    x, d = torch.rand(1, 3, 6, 7), torch.rand(1, 1, 6, 7)
    calls = {
        "disp": lambda: smoothness_loss(d.numpy(), x),
        "y": lambda: ssim(x, x.numpy()),
        "mask": lambda: masked_mean(x, np.ones((1, 1, 6, 7), dtype=bool)),
    }
    for name, call in calls.items():
        with pytest.raises(TypeError, match=f"^{name}: "):
            call()


def test_ssim_of_half_precision_is_computed_in_float32():
    # float16's x**2 overflows from |x| = 256: E[x^2] - mu^2 was inf - inf (found by the fuzz
    # test). Half inputs are computed in float32 and cast back.
    g = torch.Generator().manual_seed(0)
    x, y = torch.rand(1, 3, 6, 7, generator=g), torch.rand(1, 3, 6, 7, generator=g)
    for half in (torch.float16, torch.bfloat16):
        for scale in (1.0, 300.0):
            got = ssim(x.to(half) * scale, y.to(half) * scale)
            assert got.dtype == half and not torch.isnan(got).any()
            want = ssim((x.to(half) * scale).float(), (y.to(half) * scale).float()).to(half)
            assert torch.equal(got, want)
