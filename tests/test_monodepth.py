"""Tests for geomloss.monodepth against a transcription of monodepth2 (tests/reference/)."""

from __future__ import annotations

import re
from pathlib import Path

import numpy as np
import pytest
import torch
import torch.nn.functional as F
from hypothesis import given
from hypothesis import strategies as st

from geomloss.monodepth import MinReprojection, disp_to_depth, min_reprojection_error
from geomloss.photometric import photometric_error
from tests.conftest import needs_clone
from tests.reference import monodepth2_ref as md2
from tests.reference.monodepth_ref import min_reprojection_ref

DTYPES = [torch.float32, torch.float64]
# Errors are ratios of window moments: float32 rounding is amplified (as in test_photometric).
ATOL = {torch.float32: 2e-5, torch.float64: 1e-10}
# Where the two smallest candidates of the minimum are closer than this, rounding may pick
# either: the winner is compared only above it (the loss value is compared everywhere).
MARGIN = {torch.float32: 1e-4, torch.float64: 1e-9}

seeds = st.integers(0, 2**31 - 1)
shapes = st.tuples(st.integers(1, 2), st.integers(1, 3), st.integers(2, 6), st.integers(2, 7))


def _rand(g: torch.Generator, shape: tuple[int, ...], dtype: torch.dtype) -> torch.Tensor:
    return torch.rand(shape, generator=g, dtype=torch.float64).to(dtype)


def _views(seed: int, shape: tuple[int, ...], S: int, dtype: torch.dtype):
    """A target, S warped and S unwarped sources, each a random blend towards the target.

    Blending makes every source sometimes the closest (random per-pixel weights), so the
    minimum and the auto-mask pick every candidate somewhere.
    """
    g = torch.Generator().manual_seed(seed)
    target = _rand(g, shape, dtype)

    def near() -> torch.Tensor:
        lam = _rand(g, (shape[0], 1, *shape[2:]), dtype)
        return target + lam * (_rand(g, shape, dtype) - target)

    return target, [near() for _ in range(S)], [near() for _ in range(S)]


def _np(xs):
    return [x.double().numpy() for x in xs]


# --------------------------------------------------------------------------------------------
# disp_to_depth
# --------------------------------------------------------------------------------------------


@pytest.mark.parametrize("dtype", DTYPES)
@given(
    shape=st.sampled_from([(5,), (2, 1, 3, 4), ()]),
    min_depth=st.floats(1e-3, 10.0),
    ratio=st.floats(1.01, 1e4),
    seed=seeds,
)
def test_disp_to_depth_matches_monodepth2(dtype, shape, min_depth, ratio, seed):
    max_depth = min_depth * ratio
    disp = _rand(torch.Generator().manual_seed(seed), shape, dtype)
    depth = disp_to_depth(disp, min_depth, max_depth)
    scaled_disp, want = md2.disp_to_depth(disp.double().numpy(), min_depth, max_depth)
    assert depth.shape == disp.shape and depth.dtype == dtype
    rtol = 1e-5 if dtype == torch.float32 else 1e-12
    np.testing.assert_allclose(depth.double().numpy(), want, rtol=rtol)
    np.testing.assert_allclose((1 / depth).double().numpy(), scaled_disp, rtol=rtol)
    assert (depth >= min_depth * (1 - rtol)).all() and (depth <= max_depth * (1 + rtol)).all()


def test_disp_to_depth_ends_and_defaults():
    d = disp_to_depth(torch.tensor([0.0, 1.0], dtype=torch.float64))
    torch.testing.assert_close(d, torch.tensor([100.0, 0.1], dtype=torch.float64))
    d = disp_to_depth(torch.tensor([0.0, 1.0]), 0.5, 80.0)
    torch.testing.assert_close(d, torch.tensor([80.0, 0.5]))


def test_disp_to_depth_gradients():
    disp = torch.rand(2, 1, 3, 4, dtype=torch.float64, generator=torch.Generator().manual_seed(0))
    disp[0, 0, 0, :2] = torch.tensor([0.0, 1.0], dtype=torch.float64)  # the ends
    disp.requires_grad_()
    assert torch.autograd.gradcheck(lambda d: disp_to_depth(d, 0.1, 100.0), (disp,))
    (g64,) = torch.autograd.grad(disp_to_depth(disp, 0.1, 100.0).sum(), disp)
    # The derivative, -(1/min - 1/max) depth², written out.
    depth = disp_to_depth(disp.detach(), 0.1, 100.0)
    torch.testing.assert_close(g64, -(10.0 - 0.01) * depth**2)
    d32 = disp.detach().float().requires_grad_()
    (g32,) = torch.autograd.grad(disp_to_depth(d32, 0.1, 100.0).sum(), d32)
    assert torch.isfinite(g32).all()
    torch.testing.assert_close(g32.double(), g64, rtol=1e-5, atol=1e-5)


def test_disp_to_depth_bad_inputs():
    disp = torch.rand(1, 1, 2, 2)
    with pytest.raises(TypeError, match="disp"):
        disp_to_depth(disp.numpy())
    with pytest.raises(TypeError, match="disp"):
        disp_to_depth(torch.ones(2, dtype=torch.int64))
    with pytest.raises(ValueError, match="min_depth: expected a positive value"):
        disp_to_depth(disp, 0.0, 100.0)
    with pytest.raises(ValueError, match="max_depth: expected a value above min_depth"):
        disp_to_depth(disp, 10.0, 10.0)
    with pytest.raises(ValueError, match="max_depth"):
        disp_to_depth(disp, 0.1, float("nan"))
    with pytest.raises(TypeError, match="min_depth"):
        disp_to_depth(disp, torch.tensor(0.1), 100.0)


# --------------------------------------------------------------------------------------------
# The per-source error is monodepth2's compute_reprojection_loss
# --------------------------------------------------------------------------------------------


@pytest.mark.parametrize("dtype", DTYPES)
@given(shape=shapes, seed=seeds, no_ssim=st.booleans())
def test_photometric_error_is_monodepth2s_reprojection_loss(dtype, shape, seed, no_ssim):
    """0.85·mean_c clamp((1 − SSIM)/2, 0, 1) + 0.15·mean_c|I − Ĩ| (reflection padding, box
    windows, SSIM symmetric in its arguments); monodepth2's --no_ssim is alpha = 1."""
    target, warped, _ = _views(seed, shape, 1, dtype)
    got = photometric_error(target, warped[0], alpha=1.0 if no_ssim else 0.15)
    want = md2.compute_reprojection_loss(warped[0].double().numpy(), target.double().numpy(), no_ssim)
    np.testing.assert_allclose(got.double().numpy(), want, atol=ATOL[dtype], rtol=0)


# --------------------------------------------------------------------------------------------
# min_reprojection_error against monodepth2's compute_losses
# --------------------------------------------------------------------------------------------


def _check_against(result: MinReprojection, want_loss, want_mask, want_index, margin_of, dtype):
    loss, mask, index = result
    assert loss.dtype == dtype and mask.dtype == torch.bool and index.dtype == torch.int64
    np.testing.assert_allclose(loss.double().numpy(), want_loss, atol=ATOL[dtype], rtol=0)
    clear = margin_of > MARGIN[dtype]
    np.testing.assert_array_equal(mask.numpy()[clear], want_mask[clear])
    np.testing.assert_array_equal(index.numpy()[clear], want_index[clear])
    return clear


def _margin(combined: np.ndarray) -> np.ndarray:
    """Gap between the two smallest candidates of each pixel, (B, 1, H, W) (inf for one)."""
    if combined.shape[1] == 1:
        return np.full(combined[:, :1].shape, np.inf)
    part = np.sort(combined, axis=1)
    with np.errstate(invalid="ignore"):  # inf - inf: no candidate at all, nothing to round
        return np.nan_to_num(part[:, 1:2] - part[:, :1], nan=np.inf)


@pytest.mark.parametrize("dtype", DTYPES)
@given(
    shape=shapes,
    S=st.integers(1, 3),
    automask=st.booleans(),
    noise=st.sampled_from([0.0, 1e-5, 0.05]),
    no_ssim=st.booleans(),
    seed=seeds,
)
def test_min_reprojection_matches_monodepth2(dtype, shape, S, automask, noise, no_ssim, seed):
    target, warped, sources = _views(seed, shape, S, dtype)
    B, _, H, W = shape
    drawn = None
    generator = torch.Generator().manual_seed(seed + 1)
    if automask and noise > 0:
        # The documented draw: one randn of shape (B, S, H, W) from the generator.
        g = torch.Generator().manual_seed(seed + 1)
        drawn = (noise * torch.randn((B, S, H, W), generator=g, dtype=dtype)).double().numpy()
    got = min_reprojection_error(
        target,
        warped,
        sources if automask else None,
        alpha=1.0 if no_ssim else 0.15,
        identity_noise=noise,
        generator=generator,
    )
    to_optimise, idxs, selection, combined = md2.min_reprojection_part_of_compute_losses(
        target.double().numpy(), _np(warped), _np(sources) if automask else None, drawn, no_ssim
    )
    n_id = S if automask else 0
    want_mask = (selection > 0)[:, None]
    want_index = np.where(idxs >= n_id, idxs - n_id, -1)[:, None]
    clear = _check_against(got, to_optimise[:, None], want_mask, want_index, _margin(combined),
                           dtype)
    assert clear.mean() > 0.5  # the winner was compared at most pixels
    # monodepth2's photometric term of the scale is to_optimise.mean().
    np.testing.assert_allclose(got.loss.mean().item(), to_optimise.mean(), atol=ATOL[dtype])
    if not automask:
        assert got.mask.all()


def test_min_reprojection_uses_both_candidate_kinds():
    """Self-check of the random views: identity and every source win somewhere."""
    target, warped, sources = _views(3, (2, 3, 6, 7), 3, torch.float64)
    out = min_reprojection_error(target, warped, sources, identity_noise=0.0)
    assert set(out.source_index.unique().tolist()) == {-1, 0, 1, 2}


@pytest.mark.parametrize("dtype", DTYPES)
@given(shape=shapes, S=st.integers(1, 3), automask=st.booleans(), seed=seeds)
def test_min_reprojection_valid_masks_match_reference(dtype, shape, S, automask, seed):
    target, warped, sources = _views(seed, shape, S, dtype)
    g = torch.Generator().manual_seed(seed)
    valid = [torch.rand((shape[0], 1, *shape[2:]), generator=g) < 0.6 for _ in range(S)]
    valid[0][0, 0, 0, 0] = False  # a pixel where no source is valid
    for v in valid[1:]:
        v[0, 0, 0, 0] = False
    float_valid = [v.to(dtype) for v in valid]
    noise = torch.randn((shape[0], S, *shape[2:]), generator=torch.Generator().manual_seed(seed),
                        dtype=dtype)
    for masks in (valid, float_valid):
        got = min_reprojection_error(
            target, warped, sources if automask else None, masks,
            identity_noise=1e-3, generator=torch.Generator().manual_seed(seed),
        )
        want_loss, want_mask, want_index = min_reprojection_ref(
            target.double().numpy(), _np(warped), _np(sources) if automask else None,
            [v.numpy() for v in valid], 1e-3 * noise.double().numpy() if automask else None,
        )
        # Margins of the candidates the reference considered (invalid ones are +inf).
        cand = [md2.compute_reprojection_loss(w, target.double().numpy()) for w in _np(warped)]
        cand = [np.where(v.numpy(), c, np.inf) for c, v in zip(cand, valid, strict=True)]
        if automask:
            ident = [md2.compute_reprojection_loss(s, target.double().numpy()) for s in _np(sources)]
            cand = [i + 1e-3 * noise.double().numpy()[:, k : k + 1] for k, i in enumerate(ident)] + cand
        _check_against(got, want_loss, want_mask, want_index, _margin(np.concatenate(cand, 1)), dtype)
        assert not got.mask[0, 0, 0, 0] and got.source_index[0, 0, 0, 0] == -1
        if not automask:
            assert got.loss[0, 0, 0, 0] == 0


def test_ties_go_to_the_identity_and_so_does_the_gradient():
    """A source that does not move (warped == unwarped) ties exactly: monodepth2's torch.min
    takes the identity (first index), so the pixel is auto-masked and the warped image gets no
    gradient there."""
    target, warped, sources = _views(0, (1, 3, 5, 6), 2, torch.float64)
    warped[0] = sources[0].clone()  # source 0 seen through the identity warp
    warped = [w.requires_grad_() for w in warped]
    out = min_reprojection_error(target, warped, sources, identity_noise=0.0)
    e0 = photometric_error(target, sources[0])
    e1 = photometric_error(target, warped[1].detach())
    tie = e0 <= e1  # where source 0 is (one of) the best
    assert tie.any() and not out.mask[tie].any()
    out.loss.sum().backward()
    assert (warped[0].grad == 0).all()
    # Torch's min takes the first minimal index (the tie rule above relies on it).
    assert torch.tensor([[1.0, 1.0, 2.0]]).min(dim=1).indices.item() == 0


def test_noise_is_seedable_and_optional():
    target, warped, sources = _views(1, (2, 3, 5, 6), 2, torch.float32)

    def run(**kw):
        return min_reprojection_error(target, warped, sources, **kw)

    a = run(generator=torch.Generator().manual_seed(5))
    b = run(generator=torch.Generator().manual_seed(5))
    c = run(generator=torch.Generator().manual_seed(6))
    torch.testing.assert_close(a.loss, b.loss, rtol=0, atol=0)
    masked = ~a.mask
    assert masked.any() and not torch.equal(a.loss[masked], c.loss[masked])
    # The default draws from torch's global generator (as monodepth2 does).
    torch.manual_seed(0)
    d = run()
    torch.manual_seed(0)
    e = run()
    torch.testing.assert_close(d.loss, e.loss, rtol=0, atol=0)
    # identity_noise=0 adds nothing and draws nothing.
    state = torch.random.get_rng_state()
    z = run(identity_noise=0.0)
    assert torch.equal(state, torch.random.get_rng_state())
    idx = torch.cat([photometric_error(target, s) for s in sources], 1).min(1, keepdim=True)
    torch.testing.assert_close(z.loss[~z.mask], idx.values[~z.mask], rtol=0, atol=0)


def test_gradcheck():
    target, warped, sources = _views(2, (1, 2, 3, 4), 2, torch.float64)
    g = torch.Generator().manual_seed(0)
    valid = [torch.ones(1, 1, 3, 4, dtype=torch.bool), torch.rand(1, 1, 3, 4, generator=g) < 0.5]
    valid[0][0, 0, 1, 1] = False
    valid[1][0, 0, 1, 1] = False  # no valid source at one pixel
    inputs = [x.clone().requires_grad_() for x in (target, *warped, *sources)]

    def fn(t, w0, w1, s0, s1, masks=None, with_sources=True):
        out = min_reprojection_error(
            t, [w0, w1], [s0, s1] if with_sources else None, masks,
            identity_noise=1e-5, generator=torch.Generator().manual_seed(0),
        )
        return out.loss

    assert torch.autograd.gradcheck(fn, inputs)
    assert torch.autograd.gradcheck(lambda *x: fn(*x, masks=valid), inputs)
    assert torch.autograd.gradcheck(lambda *x: fn(*x, masks=valid, with_sources=False), inputs)


def test_float32_gradients_finite_and_match_float64():
    target, warped, sources = _views(4, (2, 3, 6, 7), 2, torch.float64)
    valid = [torch.rand(2, 1, 6, 7, generator=torch.Generator().manual_seed(1)) < 0.7] * 2
    grads = {}
    for dtype in DTYPES:
        xs = [x.to(dtype).requires_grad_() for x in (target, *warped)]
        out = min_reprojection_error(xs[0], xs[1:], [s.to(dtype) for s in sources], valid,
                                     identity_noise=0.0)
        grads[dtype] = torch.autograd.grad(out.loss.mean(), xs)
    for g32, g64 in zip(grads[torch.float32], grads[torch.float64], strict=True):
        assert torch.isfinite(g32).all()
        torch.testing.assert_close(g32.double(), g64, atol=1e-5, rtol=1e-3)


def test_empty_batch_and_valid_padding():
    t = torch.rand(0, 3, 4, 5)
    out = min_reprojection_error(t, [t, t], [t, t])
    assert out.loss.shape == out.mask.shape == out.source_index.shape == (0, 1, 4, 5)
    target, warped, sources = _views(0, (1, 3, 5, 6), 2, torch.float64)
    out = min_reprojection_error(target, warped, sources, padding="valid", identity_noise=0.0)
    # The border is 0 for every candidate: a tie that the identity wins.
    assert (out.loss[..., 0, :] == 0).all() and not out.mask[..., 0, :].any()


def test_default_identity_noise_is_monodepth2s_1e_5():
    # The sources equal the target, so every pixel's minimum is an identity error: 0 plus the
    # noise, whose scale is then the loss (kills 1e-5 -> 1.01e-5 in the default).
    t = torch.rand(1, 3, 4, 5, dtype=torch.float64, generator=torch.Generator().manual_seed(3))
    w = [t + 0.5, t + 0.5]
    a = min_reprojection_error(t, w, [t, t], generator=torch.Generator().manual_seed(4))
    b = min_reprojection_error(t, w, [t, t], identity_noise=1e-5,
                               generator=torch.Generator().manual_seed(4))
    assert not a.mask.any()
    torch.testing.assert_close(a.loss, b.loss, rtol=0, atol=0)


def test_bad_inputs_name_the_argument():
    t = torch.rand(1, 3, 4, 5)
    w = [torch.rand(1, 3, 4, 5), torch.rand(1, 3, 4, 5)]
    with pytest.raises(TypeError, match="^warped: expected a list or tuple"):
        min_reprojection_error(t, torch.stack(w))  # a tensor would iterate over the batch
    # neither is any other iterable (kills `or` -> `and`: a generator reached len() instead)
    with pytest.raises(TypeError, match="^warped: expected a list or tuple .* got generator$"):
        min_reprojection_error(t, (x for x in w))
    with pytest.raises(TypeError, match="^valid: expected a list or tuple .* got generator$"):
        min_reprojection_error(t, w, valid=(torch.ones(1, 1, 4, 5) for _ in w))
    with pytest.raises(ValueError, match="^warped: expected at least one"):
        min_reprojection_error(t, [])
    with pytest.raises(ValueError, match=r"^warped\[1\]: expected shape"):
        min_reprojection_error(t, [w[0], torch.rand(1, 3, 4, 6)])
    with pytest.raises(TypeError, match=r"^warped\[0\]"):
        min_reprojection_error(t, [w[0].double()])
    with pytest.raises(ValueError, match="^target"):
        min_reprojection_error(torch.rand(3, 4, 5), w)
    with pytest.raises(ValueError, match="^sources: expected 2 entries"):
        min_reprojection_error(t, w, [w[0]])
    with pytest.raises(TypeError, match="^sources"):
        min_reprojection_error(t, w, w[0])
    with pytest.raises(ValueError, match=r"^sources\[0\]: expected shape"):
        min_reprojection_error(t, w, [torch.rand(2, 3, 4, 5), w[1]])
    with pytest.raises(ValueError, match="^valid: expected 2 entries"):
        min_reprojection_error(t, w, valid=[torch.ones(1, 1, 4, 5, dtype=torch.bool)])
    with pytest.raises(TypeError, match="^valid: expected a list"):
        min_reprojection_error(t, w, valid=torch.ones(2, 1, 4, 5, dtype=torch.bool))
    with pytest.raises(ValueError, match=r"^valid\[1\]: expected shape"):
        ok, bad = torch.ones(1, 1, 4, 5, dtype=torch.bool), torch.ones(1, 1, 4, 4, dtype=torch.bool)
        min_reprojection_error(t, w, valid=[ok, bad])
    with pytest.raises(TypeError, match=r"^valid\[0\]"):
        min_reprojection_error(t, w, valid=[torch.ones(1, 1, 4, 5, dtype=torch.int64)] * 2)
    with pytest.raises(ValueError, match="^identity_noise"):
        min_reprojection_error(t, w, w, identity_noise=-1e-5)
    with pytest.raises(TypeError, match="^identity_noise"):
        min_reprojection_error(t, w, w, identity_noise="1e-5")
    with pytest.raises(TypeError, match="^generator"):
        min_reprojection_error(t, w, w, generator=0)
    with pytest.raises(ValueError, match="^alpha"):
        min_reprojection_error(t, w, alpha=1.5)
    with pytest.raises(ValueError, match="^padding"):
        min_reprojection_error(t, w, padding="zeros")


# --------------------------------------------------------------------------------------------
# docs/monodepth2.md: the page's ports of generate_images_pred and compute_losses
# --------------------------------------------------------------------------------------------

PAGE = Path(__file__).resolve().parents[1] / "docs" / "monodepth2.md"


def _page_namespace() -> dict:
    """The page's code blocks marked as tested, executed in order into one namespace."""
    text = PAGE.read_text()
    marker = "<!-- tests/test_monodepth.py runs this block -->\n```python\n"
    blocks = re.findall(re.escape(marker) + r"(.*?)^```", text, flags=re.S | re.M)
    assert len(blocks) == 2, "the page's two tested blocks (the warp and the loss)"
    namespace: dict = {}
    for block in blocks:
        exec(compile(block, str(PAGE), "exec"), namespace)
    return namespace


def _monodepth2_batch(seed: int, B: int = 2, H: int = 16, W: int = 32, scales=(0, 1, 2, 3)):
    """monodepth2-style ``inputs`` and network outputs (float64), as its Trainer holds them."""
    g = torch.Generator().manual_seed(seed)

    def rand(*shape, lo=0.0, hi=1.0):
        return lo + (hi - lo) * torch.rand(shape, generator=g, dtype=torch.float64)

    K = torch.as_tensor(md2.scaled_K(md2.KITTI_K, W, H)).expand(B, 4, 4).clone()
    inputs = {("K", 0): K, ("inv_K", 0): torch.linalg.pinv(K)}
    for f in (0, -1, 1):
        inputs[("color", f, 0)] = rand(B, 3, H, W)
    for s in scales[1:]:
        inputs[("color", 0, s)] = F.interpolate(inputs[("color", 0, 0)], scale_factor=0.5**s,
                                                mode="area")
    # Sigmoid disparities of a near scene (0.2 m to 2 m) and small motions, so that every
    # point stays in front of both source cameras (where the two warps agree, see the page).
    outputs = {("disp", s): rand(B, 1, H // 2**s, W // 2**s, lo=0.05, hi=0.5) for s in scales}
    poses = {f: (rand(B, 1, 1, 3, lo=-0.05, hi=0.05), rand(B, 1, 1, 3, lo=-0.02, hi=0.02))
             for f in (-1, 1)}
    return inputs, outputs, poses


@needs_clone  # the page is docs/monodepth2.md
def test_docs_page_warp_equals_monodepth2s_generate_images_pred():
    ns = _page_namespace()
    B, H, W, scales = 2, 16, 32, (0, 1, 2, 3)
    inputs, outputs, poses = _monodepth2_batch(0, B, H, W, scales)
    for f, (axisangle, translation) in poses.items():
        ns["predict_poses"](axisangle, translation, outputs, f)
    ns["generate_images_pred"](inputs, outputs, H, W)
    K, inv_K = inputs[("K", 0)].numpy(), inputs[("inv_K", 0)].numpy()
    for f, (axisangle, translation) in poses.items():
        # monodepth2's predict_poses: axisangle[:, 0] is (B, 1, 3).
        T = md2.transformation_from_parameters(axisangle[:, 0].numpy(), translation[:, 0].numpy(),
                                               invert=f < 0)
        np.testing.assert_allclose(outputs[("cam_T_cam", 0, f)].numpy(), T, atol=1e-6, rtol=0)
    for scale in scales:
        disp = F.interpolate(outputs[("disp", scale)], [H, W], mode="bilinear",
                             align_corners=False)
        _, depth = md2.disp_to_depth(disp.numpy(), 0.1, 100.0)
        np.testing.assert_allclose(outputs[("depth", 0, scale)].numpy(), depth, rtol=1e-12)
        for f in (-1, 1):
            T = outputs[("cam_T_cam", 0, f)].numpy()
            cam_points = md2.backproject_depth(depth, inv_K)
            assert outputs[("valid", f, scale)].float().mean() > 0.5  # a warp, not the border
            # monodepth2's z + 1e-7 moves its pixels by up to 1e-5 px here; without it (eps=0)
            # the two agree to rounding.
            for eps, atol in ((0.0, 1e-9), (1e-7, 1e-4)):
                grid = md2.project_3d(cam_points, K, T, H, W, eps=eps)
                # monodepth2's F.grid_sample call, with the align_corners=True of its PyTorch
                # 0.4.1 (the grid's normalisation by W − 1 is that convention's).
                want = F.grid_sample(inputs[("color", f, 0)], torch.as_tensor(grid),
                                     padding_mode="border", align_corners=True)
                torch.testing.assert_close(outputs[("color", f, scale)], want, atol=atol, rtol=0)


@needs_clone  # the page is docs/monodepth2.md
def test_docs_page_loss_equals_monodepth2s_compute_losses():
    ns = _page_namespace()
    B, H, W, scales = 2, 16, 32, (0, 1, 2, 3)
    inputs, outputs, poses = _monodepth2_batch(1, B, H, W, scales)
    for s in scales:
        outputs[("disp", s)].requires_grad_()
    for f, (axisangle, translation) in poses.items():
        axisangle.requires_grad_()
        ns["predict_poses"](axisangle, translation, outputs, f)
    ns["generate_images_pred"](inputs, outputs, H, W)
    torch.manual_seed(7)
    loss = ns["compute_losses"](inputs, outputs)
    # The same draws as monodepth2's: one randn of the identity errors' shape per scale.
    torch.manual_seed(7)
    noises = [(1e-5 * torch.randn((B, 2, H, W), dtype=torch.float64)).numpy() for _ in scales]
    np_inputs = {k: v.detach().numpy() for k, v in inputs.items()}
    np_outputs = {k: v.detach().numpy() for k, v in outputs.items()}
    want = md2.compute_losses(np_inputs, np_outputs, noises)
    # monodepth2's smoothness divides by mean + 1e-7 (a relative 1e-7 / mean(disp) ≈ 4e-7 of
    # the smoothness, weighted by 1e-3): the totals agree to about 1e-9.
    np.testing.assert_allclose(loss.item(), want, rtol=1e-8)
    # With other noise the auto-mask's ties break otherwise: the noise is what was compared.
    other = [(1e-5 * torch.randn((B, 2, H, W), dtype=torch.float64)).numpy() for _ in scales]
    assert md2.compute_losses(np_inputs, np_outputs, other) != want
    loss.backward()
    for s in scales:
        grad = outputs[("disp", s)].grad
        assert torch.isfinite(grad).all() and grad.abs().sum() > 0
    for axisangle, _ in poses.values():
        assert torch.isfinite(axisangle.grad).all() and axisangle.grad.abs().sum() > 0
