"""Tests for geomloss.consistency (Eqs. 8-9) against NumPy references and an analytic scene."""

from __future__ import annotations

import numpy as np
import pytest
import torch
from hypothesis import given
from hypothesis import strategies as st

import geomloss.consistency as consistency
from geomloss.consistency import (
    depth_consistency_loss,
    multiview_consistency_loss,
    normalize_depth,
    scale_ratio,
)
from geomloss.se3 import triplet_pose
from geomloss.warp import inverse_warp, warp_image_and_depth
from tests.reference import consistency_ref as ref

seeds = st.integers(0, 2**31 - 1)
GRADCHECK_SEED = 0


def t64(x):
    return torch.as_tensor(np.asarray(x), dtype=torch.float64)


def random_maps(seed: int, B: int, H: int, W: int, p_mask: float = 0.7):
    rng = np.random.default_rng(seed)
    dt = rng.uniform(0.5, 5.0, (B, 1, H, W))
    dw = rng.uniform(0.5, 5.0, (B, 1, H, W))
    zs = rng.uniform(0.5, 5.0, (B, 1, H, W))
    mask = rng.uniform(size=(B, 1, H, W)) < p_mask
    if B > 1:
        mask[-1] = False  # always one image with an empty mask
    return dt, dw, zs, mask


# ----------------------------------------------------------------------------- normalize, ratio
@given(seed=seeds, B=st.integers(1, 3))
def test_normalize_depth_matches_reference(seed, B):
    dt, *_ = random_maps(seed, B, 4, 5)
    for dtype, tol in ((torch.float64, 1e-12), (torch.float32, 1e-5)):
        out = normalize_depth(torch.as_tensor(dt, dtype=dtype))
        assert out.dtype == dtype
        np.testing.assert_allclose(out.double().numpy(), ref.normalize_depth_ref(dt), rtol=tol)


def test_normalize_depth_zero_and_gradcheck():
    z = torch.zeros(1, 1, 3, 3, requires_grad=True)
    out = normalize_depth(z)
    (g,) = torch.autograd.grad(out.sum(), z)
    assert torch.all(out == 0) and torch.isfinite(g).all()
    d = t64(random_maps(0, 2, 3, 4)[0]).requires_grad_()
    assert torch.autograd.gradcheck(normalize_depth, (d,))


@given(seed=seeds, B=st.integers(1, 3), p=st.sampled_from([0.0, 0.3, 1.0]))
def test_scale_ratio_matches_reference(seed, B, p):
    dt, dw, _, mask = random_maps(seed, B, 4, 5, p)
    expected = ref.scale_ratio_ref(dt, dw, mask)
    s = scale_ratio(t64(dt), t64(dw), torch.as_tensor(mask))
    assert s.shape == (B,)
    np.testing.assert_allclose(s.numpy(), expected, rtol=1e-12)
    # float {0,1} masks are the same as bool masks
    s_f = scale_ratio(t64(dt), t64(dw), t64(mask.astype(float)))
    torch.testing.assert_close(s_f, s)


def test_scale_ratio_empty_mask_is_one_with_finite_gradient(dtype):
    dt = torch.rand(2, 1, 3, 4, dtype=dtype, requires_grad=True)
    dw = torch.rand(2, 1, 3, 4, dtype=dtype, requires_grad=True)
    mask = torch.zeros(2, 1, 3, 4, dtype=torch.bool)
    s = scale_ratio(dt, dw, mask)
    assert torch.all(s == 1)
    g = torch.autograd.grad(s.sum(), (dt, dw))
    assert all(torch.all(x == 0) for x in g)
    # NaN outside the mask is never read
    mask[:, :, 0] = True
    dw2 = dw.detach().clone()
    dw2[:, :, 1:] = float("nan")
    assert torch.isfinite(scale_ratio(dt, dw2, mask)).all()


# ----------------------------------------------------------------------------- Eq. 8
@pytest.mark.parametrize("variant", ["mean_aligned", "projected"])
@given(seed=seeds, B=st.integers(1, 3))
def test_depth_consistency_matches_reference(variant, seed, B):
    dt, dw, zs, mask = random_maps(seed, B, 4, 5)
    loss_ref, map_ref = ref.depth_consistency_ref(dt, dw, mask, variant, zs)
    for dtype, tol in ((torch.float64, 1e-10), (torch.float32, 1e-4)):
        args = [torch.as_tensor(x, dtype=dtype) for x in (dt, dw)]
        kw = dict(variant=variant, projected_depth=torch.as_tensor(zs, dtype=dtype))
        loss = depth_consistency_loss(*args, torch.as_tensor(mask), **kw)
        per = depth_consistency_loss(*args, torch.as_tensor(mask), **kw, reduction="none")
        assert loss.shape == () and per.shape == (B, 1, 4, 5) and loss.dtype == dtype
        np.testing.assert_allclose(loss.item(), loss_ref, rtol=tol, atol=tol)
        np.testing.assert_allclose(per.double().numpy(), map_ref, rtol=tol, atol=tol)


@given(seed=seeds)
def test_depth_consistency_precomputed_scale_is_used(seed):
    dt, dw, _, mask = random_maps(seed, 2, 4, 5)
    m = torch.as_tensor(mask)
    s = scale_ratio(t64(dt), t64(dw), m)
    torch.testing.assert_close(
        depth_consistency_loss(t64(dt), t64(dw), m, scale=s),
        depth_consistency_loss(t64(dt), t64(dw), m),
    )
    other = np.array([0.5, 2.0])
    loss_ref, _ = ref.depth_consistency_ref(dt, dw, mask, scale=other)
    loss = depth_consistency_loss(t64(dt), t64(dw), m, scale=t64(other))
    np.testing.assert_allclose(loss.item(), loss_ref, rtol=1e-12)


@given(seed=seeds, c=st.floats(1e-3, 1e3))
def test_depth_consistency_scale_properties(seed, c):
    """Mean-aligned: unchanged for c * source depth, scales by c for c * target depth."""
    dt, dw, _, mask = random_maps(seed, 2, 4, 5)
    m = torch.as_tensor(mask)
    base = depth_consistency_loss(t64(dt), t64(dw), m)
    torch.testing.assert_close(depth_consistency_loss(t64(dt), c * t64(dw), m), base)
    torch.testing.assert_close(depth_consistency_loss(c * t64(dt), t64(dw), m), c * base)


def test_depth_consistency_degenerate_inputs(dtype):
    for variant in ("mean_aligned", "projected"):
        dt = torch.rand(2, 1, 4, 5, dtype=dtype).add(1).requires_grad_()
        dw = torch.rand(2, 1, 4, 5, dtype=dtype).add(1).requires_grad_()
        zs = torch.rand(2, 1, 4, 5, dtype=dtype).add(1).requires_grad_()
        kw = dict(variant=variant, projected_depth=zs)
        empty = torch.zeros(2, 1, 4, 5, dtype=torch.bool)
        loss = depth_consistency_loss(dt, dw, empty, **kw)
        g = torch.autograd.grad(loss, (dt, dw, zs), allow_unused=True)
        assert loss.item() == 0.0 and all(torch.all(x == 0) for x in g if x is not None)
        full = torch.ones_like(empty)
        const = torch.full_like(dt, 3.0).requires_grad_()
        loss = depth_consistency_loss(const, const, full, variant, projected_depth=const)
        (g,) = torch.autograd.grad(loss, const)
        assert loss.abs().item() < 1e-6 and torch.isfinite(g).all()
        # zeros outside the mask (as the warp's padding leaves there): finite
        zeros = torch.zeros_like(dt).requires_grad_()
        loss = depth_consistency_loss(zeros, zeros, full, variant=variant, projected_depth=zeros)
        (g,) = torch.autograd.grad(loss, zeros)
        assert torch.isfinite(loss) and torch.isfinite(g).all()


def test_depth_consistency_gradcheck():
    dt, dw, zs, mask = (t64(x) if x.dtype != bool else torch.as_tensor(x)
                        for x in random_maps(3, 2, 3, 4))
    for variant in ("mean_aligned", "projected"):
        fn = lambda a, b, z: depth_consistency_loss(a, b, mask, variant, projected_depth=z)  # noqa: E731
        assert torch.autograd.gradcheck(
            fn, (dt.clone().requires_grad_(), dw.clone().requires_grad_(),
                 zs.clone().requires_grad_())
        )
    fn = lambda a, b: scale_ratio(a, b, mask)  # noqa: E731
    assert torch.autograd.gradcheck(fn, (dt.clone().requires_grad_(), dw.clone().requires_grad_()))


# ----------------------------------------------------------------------------- Eq. 9
def random_triplet(seed: int, B: int, H: int, W: int):
    rng = np.random.default_rng(seed)
    I1, I3 = rng.uniform(0, 1, (B, 3, H, W)), rng.uniform(0, 1, (B, 3, H, W))
    D1, D3 = rng.uniform(2, 6, (B, 1, H, W)), rng.uniform(2, 6, (B, 1, H, W))
    T31 = np.stack([ref.pose(rng.normal(0, 0.05, 3), rng.normal(0, 0.15, 3)) for _ in range(B)])
    K = np.stack([ref.intrinsics(H, W, f=rng.uniform(6, 12)) for _ in range(B)])
    s1, s3 = rng.uniform(0.5, 2, B), rng.uniform(0.5, 2, B)
    return I1, I3, D1, D3, T31, K, s1, s3


@pytest.mark.parametrize("depth_part", [True, False])
@pytest.mark.parametrize("variant", ["mean_aligned", "projected"])
@given(seed=seeds, B=st.integers(1, 2), H=st.integers(4, 6), W=st.integers(4, 7))
def test_multiview_matches_reference(variant, depth_part, seed, B, H, W):
    I1, I3, D1, D3, T31, K, s1, s3 = random_triplet(seed, B, H, W)
    loss_ref, maps_ref = ref.multiview_ref(I1, I3, D1, D3, T31, K, s1, s3, variant=variant,
                                           depth_part=depth_part)
    args = [t64(x) for x in (I1, I3, D1, D3, T31, K)]
    kw = dict(scale_1=t64(s1), scale_3=t64(s3), variant=variant, depth_part=depth_part)
    loss = multiview_consistency_loss(*args, **kw)
    maps = multiview_consistency_loss(*args, **kw, reduction="none")
    assert maps.shape == (B, 2, H, W)
    np.testing.assert_allclose(loss.item(), loss_ref, rtol=1e-7, atol=1e-9)
    np.testing.assert_allclose(maps.numpy(), maps_ref, rtol=1e-7, atol=1e-9)
    loss32 = multiview_consistency_loss(*[a.float() for a in args], scale_1=t64(s1).float(),
                                        scale_3=t64(s3).float(), variant=variant,
                                        depth_part=depth_part)
    np.testing.assert_allclose(loss32.item(), loss_ref, rtol=1e-3, atol=1e-3)


def test_multiview_one_warp_per_direction(monkeypatch):
    calls = []

    def counting(image, depth_source, *a, **k):
        calls.append((image.shape[1], depth_source.shape[1]))
        return warp_image_and_depth(image, depth_source, *a, **k)

    monkeypatch.setattr(consistency, "warp_image_and_depth", counting)
    I1, I3, D1, D3, T31, K, s1, s3 = random_triplet(0, 2, 5, 6)
    multiview_consistency_loss(*[t64(x) for x in (I1, I3, D1, D3, T31, K)])
    assert calls == [(3, 1), (3, 1)]  # image and depth at one geometry, once per direction


def test_multiview_masks_and_scalar_scales():
    I1, I3, D1, D3, T31, K, s1, s3 = random_triplet(1, 2, 5, 6)
    args = [t64(x) for x in (I1, I3, D1, D3, T31, K)]
    none = torch.zeros(2, 1, 5, 6, dtype=torch.bool)
    assert multiview_consistency_loss(*args, mask_1=none, mask_3=none).item() == 0.0
    full = torch.ones_like(none)
    torch.testing.assert_close(
        multiview_consistency_loss(*args, mask_1=full, mask_3=full.double()),
        multiview_consistency_loss(*args),
    )
    torch.testing.assert_close(
        multiview_consistency_loss(*args, scale_1=2.0, scale_3=2.0),
        multiview_consistency_loss(*args, scale_1=torch.full((2,), 2.0, dtype=torch.float64),
                                   scale_3=torch.full((2,), 2.0, dtype=torch.float64)),
    )


def test_multiview_degenerate_inputs(dtype):
    I1, I3, D1, D3, T31, K, s1, s3 = random_triplet(2, 2, 5, 6)
    I1, I3, D1, D3, T31, K = (torch.as_tensor(x, dtype=dtype) for x in (I1, I3, D1, D3, T31, K))
    for T in (torch.eye(4, dtype=dtype).expand(2, 4, 4),  # zero motion
              T31.clone().index_fill_(-1, torch.tensor(3), 0.0)):  # pure rotation
        T = T.clone()
        T[:, 3, 3] = 1.0
        T.requires_grad_(True)
        d1 = torch.full_like(D1, 4.0).requires_grad_()  # constant depth
        loss = multiview_consistency_loss(I1, I3, d1, D3, T, K)
        g = torch.autograd.grad(loss, (T, d1))
        assert torch.isfinite(loss) and all(torch.isfinite(x).all() for x in g)
    # every point behind the camera in both directions (half-turn about y, its own inverse):
    # both masks empty -> 0 with finite gradient
    T = torch.as_tensor(ref.pose([0.0, np.pi, 0.0], [0.0, 0.0, 0.0]), dtype=dtype).repeat(2, 1, 1)
    T.requires_grad_(True)
    d1, d3 = D1.clone().requires_grad_(), D3.clone().requires_grad_()
    loss = multiview_consistency_loss(I1, I3, d1, d3, T, K)
    g = torch.autograd.grad(loss, (T, d1, d3))
    assert loss.item() == 0.0 and all(torch.isfinite(x).all() for x in g)


@pytest.mark.parametrize("variant", ["mean_aligned", "projected", "no depth part"])
def test_multiview_gradcheck(variant):
    # A fixed draw whose target pixels sit away from the mask's edges and the bilinear kinks
    # (gradcheck's finite differences must not flip a pixel in or out of M_13).
    I1, I3, D1, D3, T31, K, s1, s3 = random_triplet(GRADCHECK_SEED, 1, 4, 5)
    I1, I3, D1, D3, T31 = (t64(x).requires_grad_() for x in (I1, I3, D1, D3, T31))
    s1, s3 = t64(s1).requires_grad_(), t64(s3).requires_grad_()
    kw = (dict(variant=variant) if variant != "no depth part" else dict(depth_part=False))
    fn = lambda a, b, c, d, T, x, y: multiview_consistency_loss(  # noqa: E731
        a, b, c, d, T, t64(K), scale_1=x, scale_3=y, **kw
    )
    assert torch.autograd.gradcheck(fn, (I1, I3, D1, D3, T31, s1, s3), atol=1e-6)


def test_multiview_without_depth_part_is_its_photometric_part():
    """``depth_part=False``: the per-pixel error of each direction is the photometric part of
    Eq. 9 alone; the depth part is what the two calls differ by, and it is not zero here."""
    I1, I3, D1, D3, T31, K, s1, s3 = random_triplet(7, 2, 5, 6)
    args = [t64(x) for x in (I1, I3, D1, D3, T31, K)]
    for variant in ("mean_aligned", "projected"):
        both = multiview_consistency_loss(*args, variant=variant, reduction="none")
        photo = multiview_consistency_loss(*args, variant=variant, reduction="none",
                                           depth_part=False)
        assert (photo <= both).all() and (both - photo).abs().max() > 1e-3
    d1 = t64(D1).requires_grad_()
    loss = multiview_consistency_loss(t64(I1), t64(I3), d1, t64(D3), t64(T31), t64(K),
                                      depth_part=False)
    (g,) = torch.autograd.grad(loss, d1)
    assert torch.isfinite(g).all() and g.abs().sum() > 0  # still trains the depth via the warp


def test_multiview_float32_gradient_finite():
    I1, I3, D1, D3, T31, K, s1, s3 = random_triplet(5, 2, 6, 7)
    xs = [torch.as_tensor(x, dtype=torch.float32).requires_grad_() for x in (I1, I3, D1, D3, T31)]
    loss = multiview_consistency_loss(*xs, torch.as_tensor(K, dtype=torch.float32))
    g = torch.autograd.grad(loss, xs)
    assert all(torch.isfinite(x).all() for x in g) and g[4].abs().sum() > 0


# ----------------------------------------------------------------------------- rigid scene
HS, WS = 40, 56
K_SCENE = ref.intrinsics(HS, WS)


def _pair_terms(T_tw, T_sw, T_noise=None):
    """Warp the rendered source into the rendered target with the true depth; return both
    depth-consistency variants (mean-aligned and projected)."""
    It, Dt = ref.render(T_tw, K_SCENE, HS, WS)
    Is, Ds = ref.render(T_sw, K_SCENE, HS, WS)
    T_st = T_sw @ np.linalg.inv(T_tw)
    if T_noise is not None:
        T_st = T_noise @ T_st
    Dt_, Ds_, Is_, T_, K_ = t64(Dt[None]), t64(Ds[None]), t64(Is[None]), t64(T_st[None]), t64(
        K_SCENE
    )
    w = inverse_warp(torch.cat([Is_, Ds_], 1), Dt_, T_, K_)
    Dw = w.image[:, 3:]
    mean_aligned = depth_consistency_loss(Dt_, Dw, w.valid).item()
    projected = depth_consistency_loss(
        Dt_, Dw, w.valid, "projected", projected_depth=w.projected_depth
    ).item()
    return mean_aligned, projected, w.valid.double().mean().item()


def test_rigid_scene_depth_consistency():
    T_tw = ref.pose([0, 0, 0], [0, 0, 0])
    noise = ref.pose([0.0, 0.03, 0.0], [0.15, 0.0, 0.05])
    # sideways motion keeps z: even the paper's mean-aligned term vanishes
    T_side = ref.pose([0, 0, 0], [0.4, -0.1, 0.0])
    ma, pr, frac = _pair_terms(T_tw, T_side)
    assert frac > 0.5
    ma_bad, pr_bad, _ = _pair_terms(T_tw, T_side, noise)
    assert ma < 2e-3 and pr < 2e-4
    assert ma_bad > 10 * ma and pr_bad > 10 * pr
    # general motion: the exact (projected) variant vanishes
    T_gen = ref.pose([0.03, -0.05, 0.02], [0.3, 0.1, -0.4])
    _, pr, frac = _pair_terms(T_tw, T_gen)
    _, pr_bad, _ = _pair_terms(T_tw, T_gen, noise)
    assert frac > 0.5 and pr < 2e-4 and pr_bad > 10 * pr


def _eroded_valid(source, depth_t, T_st, K):
    """The warp's validity mask minus its one-pixel rim (SSIM windows there straddle the
    padding, an artefact of every SfMLearner-style loss, not of the geometry)."""
    v = inverse_warp(source, depth_t, T_st, K).valid.double()
    return -torch.nn.functional.max_pool2d(-v, 3, 1, 1) > 0.5


@pytest.mark.parametrize("variant", ["mean_aligned", "projected"])
def test_rigid_scene_multiview_through_triplet_pose(variant):
    if variant == "mean_aligned":  # the paper's depth term is exact only if depths are kept
        T_1w = ref.pose([0, 0, 0], [-0.3, 0.05, 0.0])
        T_2w = ref.pose([0, 0, 0], [0.05, 0.0, 0.0])
        T_3w = ref.pose([0, 0, 0], [0.35, -0.1, 0.0])
    else:  # general motion, rotations large enough that the product order matters
        T_1w = ref.pose([0.0, 0.06, 0.02], [-0.3, 0.0, 0.1])
        T_2w = ref.pose([0.02, 0.03, -0.01], [0.05, 0.0, 0.1])
        T_3w = ref.pose([0.01, -0.07, 0.0], [0.35, 0.05, -0.2])
    T_12 = T_1w @ np.linalg.inv(T_2w)
    T_32 = T_3w @ np.linalg.inv(T_2w)
    T_31 = triplet_pose(t64(T_12[None]), t64(T_32[None]))
    np.testing.assert_allclose(T_31[0].numpy(), T_3w @ np.linalg.inv(T_1w), atol=1e-12)
    I1, D1 = ref.render(T_1w, K_SCENE, HS, WS)
    I3, D3 = ref.render(T_3w, K_SCENE, HS, WS)
    I1, I3, D1, D3 = (t64(x[None]) for x in (I1, I3, D1, D3))
    K = t64(K_SCENE)

    def loss(T, c=1.0):
        m1 = _eroded_valid(I3, D1, T, K)
        m3 = _eroded_valid(I1, D3, torch.linalg.inv(T), K)
        # depths at scale c, undone by the scales passed in (as the objective passes s_12, s_32)
        return multiview_consistency_loss(
            I1, I3, c * D1, c * D3, T, K, scale_1=1 / c,
            scale_3=torch.full((1,), 1 / c, dtype=torch.float64), mask_1=m1, mask_3=m3,
            variant=variant,
        ).item()

    good = loss(T_31)
    assert good < 1e-3, good
    np.testing.assert_allclose(loss(T_31, c=2.5), good, rtol=1e-9, atol=1e-12)
    # without the rim erosion the SSIM rim dominates but stays small
    assert multiview_consistency_loss(I1, I3, D1, D3, T_31, K, variant=variant).item() < 0.05
    noise = t64(ref.pose([0.0, 0.02, 0.0], [0.1, 0.0, 0.0])[None])
    assert loss(noise @ T_31) > 10 * good
    if variant == "projected":
        # the paper's printed order T_12^-1 T_32 is wrong: clearly worse than the true chaining
        # (pure translations commute, so only the rotating scene tells the orders apart)
        wrong = torch.linalg.inv(t64(T_12[None])) @ t64(T_32[None])
        assert loss(wrong) > 10 * good


# ----------------------------------------------------------------------------- bad input
def test_bad_inputs():
    d = torch.rand(2, 1, 4, 5)
    m = torch.ones(2, 1, 4, 5, dtype=torch.bool)
    with pytest.raises(ValueError, match="depth"):
        normalize_depth(torch.rand(2, 3, 4, 5))
    with pytest.raises(ValueError, match="depth_warped"):
        scale_ratio(d, d[:, :, :3], m)
    with pytest.raises(ValueError, match="mask"):
        scale_ratio(d, d, m[:1])
    with pytest.raises(TypeError, match="mask"):
        scale_ratio(d, d, m.int())
    with pytest.raises(TypeError, match="depth_source_warped"):
        depth_consistency_loss(d, d.double(), m)
    with pytest.raises(ValueError, match="variant"):
        depth_consistency_loss(d, d, m, variant="exact")
    with pytest.raises(ValueError, match="projected_depth"):
        depth_consistency_loss(d, d, m, variant="projected")
    with pytest.raises(ValueError, match="projected_depth"):
        depth_consistency_loss(d, d, m, variant="projected", projected_depth=d[:1])
    with pytest.raises(ValueError, match="scale"):
        depth_consistency_loss(d, d, m, scale=torch.ones(3))
    with pytest.raises(ValueError, match="reduction"):
        depth_consistency_loss(d, d, m, reduction="sum")
    img = torch.rand(2, 3, 4, 5)
    T = torch.eye(4).expand(2, 4, 4)
    K = torch.tensor([[5.0, 0, 2], [0, 5.0, 1.5], [0, 0, 1]])
    with pytest.raises(ValueError, match="image_3"):
        multiview_consistency_loss(img, img[:, :2], d, d, T, K)
    with pytest.raises(ValueError, match="depth_3"):
        multiview_consistency_loss(img, img, d, d[:1], T, K)
    with pytest.raises(ValueError, match="T_31"):
        multiview_consistency_loss(img, img, d, d, T[:, :3], K)
    with pytest.raises(ValueError, match="scale_1"):
        multiview_consistency_loss(img, img, d, d, T, K, scale_1=torch.ones(2, 1))
    with pytest.raises(ValueError, match="mask_3"):
        multiview_consistency_loss(img, img, d, d, T, K, mask_3=m[..., :2])
    with pytest.raises(ValueError, match="reduction"):
        multiview_consistency_loss(img, img, d, d, T, K, reduction="sum")
    with pytest.raises(ValueError, match="variant"):
        multiview_consistency_loss(img, img, d, d, T, K, variant="paper")
    for bad in (1, "no", None):
        with pytest.raises(TypeError, match="depth_part"):
            multiview_consistency_loss(img, img, d, d, T, K, depth_part=bad)


# ----------------------------------------------------------------------------- hostile input
def test_normalize_depth_of_non_positive_depth_stays_finite():
    # The mean was clamped at finfo.tiny, so a negative map became about -1e38 (or -inf): the
    # normaliser is now the mean |D|, which is the mean for positive depths.
    neg = -torch.rand(2, 1, 4, 5) - 0.5
    out = normalize_depth(neg)
    assert torch.isfinite(out).all()
    torch.testing.assert_close(out, -normalize_depth(-neg))
    mixed = torch.tensor([1.0, -1.0, 2.0, -2.0]).view(1, 1, 2, 2)
    out = normalize_depth(mixed)
    assert torch.isfinite(out).all()
    torch.testing.assert_close(out, mixed / 1.5)
    big = torch.tensor([1e30, -1e30, 3e30, -3e30]).view(1, 1, 2, 2)
    assert torch.isfinite(normalize_depth(big)).all()
    assert normalize_depth(torch.zeros(1, 1, 2, 2)).eq(0).all()


def test_empty_batch_gives_empty_or_zero_results():
    d = torch.rand(0, 1, 6, 7, requires_grad=True)
    img = torch.rand(0, 3, 6, 7)
    mask = torch.ones(0, 1, 6, 7, dtype=torch.bool)
    K = torch.tensor(ref.intrinsics(6, 7))
    assert normalize_depth(d).shape == (0, 1, 6, 7)
    assert scale_ratio(d, d, mask).shape == (0,)
    loss = depth_consistency_loss(d, d, mask)
    assert loss.item() == 0.0
    loss.backward()
    mv = multiview_consistency_loss(img.double(), img.double(), d.double(), d.double(),
                                    torch.eye(4, dtype=torch.float64)[None][:0], K)
    assert mv.item() == 0.0


def test_numpy_arguments_are_type_errors_naming_them():
    d = torch.rand(1, 1, 6, 7)
    with pytest.raises(TypeError, match="depth"):
        normalize_depth(d.numpy())
    with pytest.raises(TypeError, match="scale"):
        depth_consistency_loss(d, d, d > 0, scale=np.ones(1))


# ----------------------------------------------------------------------------- mutation kills
# The projected variant's ratio |D~ - z_s| / (D~ + z_s) is filled with 0 where D~ + z_s <= 0
# (a negative sampled depth; a double-where keeps the division away from it). The draws above
# have positive depths only, so the fill value and the comparison were never exercised. Kills
# `torch.where(ok, ratio, 0.0)` -> `1.0`, `den > 0` -> `den > 1` / `den >= 0`, in
# depth_consistency_loss and in _multiview_errors.
def test_depth_consistency_projected_fill_where_the_denominator_is_not_positive():
    # per pixel (D~, z_s): den < 0, den == 0, 0 < den < 1, den > 1; the same again with a
    # negative z_s; then two pixels outside the mask (den == 0 and den > 0)
    dw = t64([[-3.0, -2.0, 0.3, 2.0], [1.0, 4.0, 0.9, 6.0], [-1.0, 0.7, 0.5, 1.5]])
    zs = t64([[1.0, 2.0, 0.2, 3.0], [-4.0, -4.0, -0.5, -1.0], [1.0, 0.4, 0.25, 2.5]])
    dw, zs = dw.view(1, 1, 3, 4).requires_grad_(), zs.view(1, 1, 3, 4).requires_grad_()
    dt = torch.ones_like(dw)
    mask = torch.ones(1, 1, 3, 4, dtype=torch.bool)
    mask[0, 0, 2, :2] = False
    den = (dw + zs).detach()
    want = torch.where(den > 0, (dw - zs).detach().abs() / den.abs(), 0.0) * mask
    assert int(((den <= 0) & mask).sum()) == 4 and int(((den > 0) & (den < 1) & mask).sum()) == 3
    got = depth_consistency_loss(dt, dw, mask, "projected", projected_depth=zs, reduction="none")
    torch.testing.assert_close(got, want, rtol=1e-15, atol=0)
    loss_ref, map_ref = ref.depth_consistency_ref(dt.numpy(), dw.detach().numpy(), mask.numpy(),
                                                  "projected", zs=zs.detach().numpy())
    np.testing.assert_allclose(got.detach().numpy(), map_ref, rtol=1e-15)
    loss = depth_consistency_loss(dt, dw, mask, "projected", projected_depth=zs)
    np.testing.assert_allclose(loss.item(), loss_ref, rtol=1e-15)
    grads = torch.autograd.grad(loss, (dw, zs))
    for g in grads:
        assert torch.isfinite(g).all()
        assert (g[(den <= 0) | ~mask] == 0).all()  # no gradient where the fill is used
        assert (g[(den > 0) & mask] != 0).all()


@pytest.mark.parametrize("pose", ["random", "identity"])
def test_multiview_projected_fill_where_the_denominator_is_not_positive(pose):
    I1, I3, D1, D3, T31, K, _, _ = random_triplet(21, 1, 6, 9)
    if pose == "identity":  # K K^-1 = I exactly: D~ = D_3 and z_s = D_1 to the bit
        T31, K = np.eye(4)[None], np.array([[[8.0, 0.0, 4.0], [0.0, 8.0, 2.5], [0, 0, 1]]])
    D1 = np.full_like(D1, 3.0)
    # frame 3's depth in column blocks: far negative (D~ + z_s < 0 in 1 <- 3), -D_1 (D~ + z_s
    # = 0 at the identity), negative near -z_s (0 < D~ + z_s < 1), positive (the generic
    # case); 3 <- 1 is then invalid on the negative part (a point behind its own camera)
    D3[..., :2], D3[..., 2:4], D3[..., 4:6], D3[..., 6:] = -8.0, -3.0, -2.5, 4.0
    args = [t64(x) for x in (I1, I3, D1, D3, T31, K)]
    warp = warp_image_and_depth(args[1], args[3], args[2], args[4], args[5])
    den = warp.depth + warp.projected_depth
    assert int((warp.valid & (den < 0)).sum()) >= 6
    assert int((warp.valid & (den > 0) & (den < 1)).sum()) >= 6
    if pose == "identity":
        assert int((warp.valid & (den == 0)).sum()) == 12
    ones = np.ones(1)
    loss_ref, maps_ref = ref.multiview_ref(I1, I3, D1, D3, T31, K, ones, ones, variant="projected")
    maps = multiview_consistency_loss(*args, variant="projected", reduction="none")
    np.testing.assert_allclose(maps.numpy(), maps_ref, rtol=1e-7, atol=1e-9)
    xs = [x.clone().requires_grad_() for x in args[:5]]
    loss = multiview_consistency_loss(*xs, args[5], variant="projected")
    np.testing.assert_allclose(loss.item(), loss_ref, rtol=1e-7, atol=1e-9)
    assert all(torch.isfinite(g).all() for g in torch.autograd.grad(loss, xs))


# masked_mean's contract (a float mask that requires grad gets gradients at its non-zero weights
# only) holds for the per-pixel maps too: where the weight is 0 the map is 0 whatever the
# weight's neighbourhood. Kills the fill `torch.where(keep, err, 0.0) * w` -> `1.0` (value
# unchanged, as the fill is multiplied by w = 0; the mask's gradient becomes 1 there) in
# depth_consistency_loss and multiview_consistency_loss.
@pytest.mark.parametrize("variant", ["mean_aligned", "projected"])
def test_depth_consistency_map_mask_gradient_only_at_nonzero_weights(variant):
    dt, dw, zs, mask = (t64(x) for x in random_maps(3, 2, 4, 5))
    w = mask.clone().requires_grad_()
    got = depth_consistency_loss(dt, dw, w, variant, projected_depth=zs, scale=t64([0.8, 1.3]),
                                 reduction="none")  # fmt: skip
    (g,) = torch.autograd.grad(got.sum(), w)
    keep = mask != 0
    assert int((~keep).sum()) >= 10 and int(keep.sum()) >= 10
    assert (g[~keep] == 0).all()
    torch.testing.assert_close(g[keep], got.detach()[keep], rtol=1e-15, atol=0)


def test_multiview_map_mask_gradient_only_at_nonzero_weights():
    I1, I3, D1, D3, T31, K, s1, s3 = random_triplet(4, 1, 5, 6)
    args = [t64(x) for x in (I1, I3, D1, D3, T31, K)]
    rng = np.random.default_rng(4)
    masks = [t64(rng.uniform(size=(1, 1, 5, 6)) < 0.5).requires_grad_() for _ in range(2)]
    maps = multiview_consistency_loss(*args, mask_1=masks[0], mask_3=masks[1], reduction="none")
    grads = torch.autograd.grad(maps.sum(), masks)
    for c, (m, g) in enumerate(zip(masks, grads, strict=True)):
        zero = m.detach() == 0
        assert int(zero.sum()) >= 5
        assert (g[zero] == 0).all()
        torch.testing.assert_close(g[~zero], maps.detach()[:, c : c + 1][~zero], rtol=1e-15,
                                   atol=0)  # fmt: skip


# _multiview_errors takes the SSIM moments of frames 1 and 3 from an objective that holds them
# (docstring: the same values as those computed here). Kills the index swaps
# `moments[0]` -> `moments[1]` and `moments[1]` -> `moments[0]`.
@pytest.mark.parametrize("variant", ["mean_aligned", "projected"])
def test_multiview_errors_with_passed_moments_are_the_computed_ones(variant):
    from geomloss.photometric import _target_moments

    I1, I3, D1, D3, T31, K, _, _ = random_triplet(6, 1, 5, 6)
    I1, I3, D1, D3, T31, K = (t64(x) for x in (I1, I3, D1, D3, T31, K))
    moments = (_target_moments(I1, "reflect"), _target_moments(I3, "reflect"))
    want = consistency._multiview_errors(I1, I3, D1, D3, T31, K, 0.15, variant)
    got = consistency._multiview_errors(I1, I3, D1, D3, T31, K, 0.15, variant, moments)
    for (e, v), (e_want, v_want) in zip(got, want, strict=True):
        assert torch.equal(v, v_want)
        torch.testing.assert_close(e, e_want, rtol=0, atol=0)
