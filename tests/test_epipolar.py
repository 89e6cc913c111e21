"""Tests for geomloss.epipolar (Eqs. 6-7) against NumPy references and kornia."""

from __future__ import annotations

import math

import numpy as np
import pytest
import torch
from hypothesis import given
from hypothesis import strategies as st

from geomloss.epipolar import (
    epipolar_loss,
    essential_matrix,
    reprojection_loss,
    symmetric_epipolar_distance,
)
from tests.reference import consistency_ref as scene
from tests.reference.epipolar_ref import (
    essential_ref,
    masked_mean_ref,
    reprojection_ref,
    symmetric_distance_ref,
)
from tests.reference.isolated import run_isolated

H, W = 24, 32


def random_problem(seed: int, B: int, N: int, noise: float = 2.0, zero_t: bool = False):
    """Random poses, intrinsics, near-consistent matches (NumPy float64)."""
    rng = np.random.default_rng(seed)
    T = np.stack([scene.pose(rng.normal(0, 0.1, 3), rng.normal(0, 1.0, 3)) for _ in range(B)])
    if zero_t:
        T[:, :3, 3] = 0.0
    K_t = np.stack([scene.intrinsics(H, W, f=rng.uniform(20, 40)) for _ in range(B)])
    K_s = np.stack([scene.intrinsics(H, W, f=rng.uniform(20, 40)) for _ in range(B)])
    depth = rng.uniform(2.0, 10.0, (B, 1, H, W))
    pt = rng.uniform([0, 0], [W - 1, H - 1], (B, N, 2))
    ps = np.zeros_like(pt)
    for b in range(B):
        for i in range(N):
            X = rng.uniform(3, 8) * (np.linalg.inv(K_t[b]) @ np.array([*pt[b, i], 1.0]))
            q = K_s[b] @ (T[b, :3, :3] @ X + T[b, :3, 3])
            ps[b, i] = q[:2] / q[2] if abs(q[2]) > 1e-3 else pt[b, i]
    ps += rng.normal(0, noise, ps.shape)
    matches = np.concatenate([pt, ps], axis=-1)
    valid = rng.uniform(size=(B, N)) < 0.8
    return matches, valid, depth, T, K_t, K_s


def to_t(*xs, dtype=torch.float64):
    return [torch.as_tensor(x, dtype=dtype) if x.dtype != bool else torch.as_tensor(x) for x in xs]


sizes = dict(seed=st.integers(0, 2**31 - 1), B=st.integers(1, 3), N=st.integers(1, 6))


# ----------------------------------------------------------------------------- essential matrix
@given(**sizes)
def test_essential_matches_reference_and_constraint(seed, B, N):
    matches, _, _, T, K_t, K_s = random_problem(seed, B, N, noise=0.0)
    E = essential_matrix(torch.as_tensor(T))
    for b in range(B):
        np.testing.assert_allclose(E[b].numpy(), essential_ref(T[b]), atol=1e-12)
    # Exact matches satisfy x_s^T E x_t = 0 (E = [t]x R; R [t]x would not).
    Ki_t, Ki_s = np.linalg.inv(K_t), np.linalg.inv(K_s)
    for b in range(B):
        for i in range(N):
            xt = Ki_t[b] @ np.array([*matches[b, i, :2], 1.0])
            xs = Ki_s[b] @ np.array([*matches[b, i, 2:], 1.0])
            val = xs @ E[b].numpy() @ xt
            assert abs(val) < 1e-8 * (1 + np.abs(E[b].numpy()).max())


def test_essential_is_not_authors_R_tx():
    T = torch.as_tensor(scene.pose([0.1, 0.2, -0.1], [0.5, -0.2, 1.0]))
    R, t = T[:3, :3], T[:3, 3]
    tx = torch.tensor([[0, -t[2], t[1]], [t[2], 0, -t[0]], [-t[1], t[0], 0]], dtype=T.dtype)
    assert torch.allclose(essential_matrix(T), tx @ R)
    assert not torch.allclose(essential_matrix(T), R @ tx, atol=1e-3)


def test_essential_batch_dims():
    T = torch.eye(4).expand(2, 3, 4, 4)
    assert essential_matrix(T).shape == (2, 3, 3, 3)


# ----------------------------------------------------------------------------- distance
@pytest.mark.parametrize("units", ["calibrated", "pixel"])
@given(**sizes)
def test_distance_matches_reference(units, seed, B, N):
    matches, _, _, T, K_t, K_s = random_problem(seed, B, N)
    ref = symmetric_distance_ref(matches, T, K_t, K_s, units)
    for dtype, tol in ((torch.float64, 1e-8), (torch.float32, 2e-3)):
        m, Tt, Kt, Ks = to_t(matches, T, K_t, K_s, dtype=dtype)
        d = symmetric_epipolar_distance(m, Tt, Kt, Ks, units=units)
        assert d.shape == (B, N) and d.dtype == dtype
        np.testing.assert_allclose(d.double().numpy(), ref, rtol=tol, atol=tol)


@pytest.mark.parametrize("units", ["calibrated", "pixel"])
@given(**sizes)
def test_distance_matches_kornia_one_sided_sum(units, seed, B, N):
    """Second oracle: kornia's one-sided distances (x_2 = source, x_1 = target, x_2^T F x_1 = 0).

    left_to_right = |x_s^T F x_t| / |(F x_t)_{1:2}| (distance in the source image) and
    right_to_left = |x_s^T F x_t| / |(F^T x_s)_{1:2}| (distance in the target image); our d is
    their plain sum, each with weight 1.
    """
    from kornia.geometry.epipolar import (
        left_to_right_epipolar_distance,
        right_to_left_epipolar_distance,
    )

    matches, _, _, T, K_t, K_s = random_problem(seed, B, N)
    m, Tt, Kt, Ks = to_t(matches, T, K_t, K_s)
    E = essential_matrix(Tt)
    if units == "pixel":
        F = torch.linalg.inv(Ks).mT @ E @ torch.linalg.inv(Kt)
        p1, p2 = m[..., :2], m[..., 2:]
    else:
        F = E
        ones = torch.ones_like(m[..., :1])
        p1 = (torch.cat([m[..., :2], ones], -1) @ torch.linalg.inv(Kt).mT)[..., :2]
        p2 = (torch.cat([m[..., 2:], ones], -1) @ torch.linalg.inv(Ks).mT)[..., :2]
    expected = left_to_right_epipolar_distance(p1, p2, F) + right_to_left_epipolar_distance(
        p1, p2, F
    )
    d = symmetric_epipolar_distance(m, Tt, Kt, Ks, units=units)
    torch.testing.assert_close(d, expected, rtol=1e-8, atol=1e-8)


@given(seed=st.integers(0, 2**31 - 1), c=st.floats(1e-3, 1e3))
def test_distance_invariant_to_translation_scale(seed, c):
    matches, _, _, T, K_t, K_s = random_problem(seed, 2, 5)
    m, Tt, Kt, Ks = to_t(matches, T, K_t, K_s)
    T2 = Tt.clone()
    T2[:, :3, 3] *= c
    for units in ("calibrated", "pixel"):
        torch.testing.assert_close(
            symmetric_epipolar_distance(m, T2, Kt, Ks, units=units),
            symmetric_epipolar_distance(m, Tt, Kt, Ks, units=units),
        )


def test_distance_default_K_source_and_shared_K(dtype):
    matches, _, _, T, K_t, _ = random_problem(3, 2, 4)
    m, Tt, Kt = to_t(matches, T, K_t, dtype=dtype)
    d1 = symmetric_epipolar_distance(m, Tt, Kt)
    d2 = symmetric_epipolar_distance(m, Tt, Kt, Kt)
    torch.testing.assert_close(d1, d2)
    d3 = symmetric_epipolar_distance(m[:1], Tt[:1], Kt[0])  # (3, 3) intrinsics broadcast
    torch.testing.assert_close(d3, d1[:1])


@pytest.mark.parametrize("units", ["calibrated", "pixel"])
def test_distance_zero_translation_finite(units, dtype):
    matches, _, _, T, K_t, K_s = random_problem(5, 2, 4, zero_t=True)
    m, Tt, Kt, Ks = to_t(matches, T, K_t, K_s, dtype=dtype)
    Tt.requires_grad_(True)
    d = symmetric_epipolar_distance(m, Tt, Kt, Ks, units=units)
    assert torch.all(d == 0)  # documented value: 0 for a pure rotation
    (g,) = torch.autograd.grad(d.sum(), Tt)
    assert torch.isfinite(g).all()


def test_distance_gradcheck():
    matches, _, _, T, K_t, K_s = random_problem(11, 2, 4)
    m, Tt, Kt, Ks = to_t(matches, T, K_t, K_s)
    for units in ("calibrated", "pixel"):
        fn = lambda T_, m_, K_: symmetric_epipolar_distance(m_, T_, K_, Ks, units=units)  # noqa: E731
        assert torch.autograd.gradcheck(
            fn, (Tt.requires_grad_(), m.requires_grad_(), Kt.requires_grad_())
        )
    # tiny translation: still differentiable (gradient ~ 1/|t|, but exact)
    T_small = Tt.detach().clone()
    T_small[:, :3, 3] *= 1e-6
    fn = lambda T_: symmetric_epipolar_distance(m.detach(), T_, Kt.detach())  # noqa: E731
    assert torch.autograd.gradcheck(fn, (T_small.requires_grad_(),), eps=1e-12, atol=1e-3)


# ----------------------------------------------------------------------------- epipolar loss
@given(**sizes)
def test_epipolar_loss_matches_reference(seed, B, N):
    matches, valid, _, T, K_t, K_s = random_problem(seed, B, N)
    ref = symmetric_distance_ref(matches, T, K_t, K_s, "calibrated")
    m, Tt, Kt, Ks = to_t(matches, T, K_t, K_s)
    v = torch.as_tensor(valid)
    loss = epipolar_loss(m, v, Tt, Kt, Ks)
    assert loss.shape == ()
    np.testing.assert_allclose(loss.item(), masked_mean_ref(ref, valid), rtol=1e-8, atol=1e-10)
    per = epipolar_loss(m, v, Tt, Kt, Ks, reduction="none")
    np.testing.assert_allclose(per.numpy(), np.where(valid, ref, 0.0), rtol=1e-8, atol=1e-10)


def test_epipolar_loss_all_invalid_and_nan_padding(dtype):
    matches, _, _, T, K_t, K_s = random_problem(2, 2, 5)
    m, Tt, Kt = to_t(matches, T, K_t, dtype=dtype)
    Tt.requires_grad_(True)
    v = torch.zeros(2, 5, dtype=torch.bool)
    loss = epipolar_loss(m, v, Tt, Kt)
    assert loss.item() == 0.0
    (g,) = torch.autograd.grad(loss, Tt)
    assert torch.all(g == 0)
    # NaN padding in invalid rows must not leak into the value or gradient
    v[:, :2] = True
    m_nan = m.clone()
    m_nan[:, 2:] = float("nan")
    loss = epipolar_loss(m_nan, v, Tt, Kt)
    (g,) = torch.autograd.grad(loss, Tt)
    assert torch.isfinite(loss) and torch.isfinite(g).all()
    torch.testing.assert_close(loss, epipolar_loss(m[:, :2], v[:, :2], Tt, Kt))


def test_epipolar_loss_gradcheck_and_float32_grad():
    matches, valid, _, T, K_t, K_s = random_problem(8, 2, 6)
    m, Tt, Kt, Ks = to_t(matches, T, K_t, K_s)
    v = torch.as_tensor(valid)
    for units in ("calibrated", "pixel"):
        fn = lambda T_: epipolar_loss(m, v, T_, Kt, Ks, units=units)  # noqa: E731
        assert torch.autograd.gradcheck(fn, (Tt.clone().requires_grad_(),))
    T32 = Tt.float().requires_grad_()
    loss = epipolar_loss(m.float(), v, T32, Kt.float(), Ks.float(), units="pixel")
    (g,) = torch.autograd.grad(loss, T32)
    assert torch.isfinite(g).all() and g.abs().sum() > 0


# ----------------------------------------------------------------------------- re-projection
@given(**sizes)
def test_reprojection_matches_reference(seed, B, N):
    matches, valid, depth, T, K_t, K_s = random_problem(seed, B, N)
    r_ref, keep = reprojection_ref(matches, valid, depth, T, K_t, K_s)
    for dtype, tol in ((torch.float64, 1e-7), (torch.float32, 2e-2)):
        m, D, Tt, Kt, Ks = to_t(matches, depth, T, K_t, K_s, dtype=dtype)
        v = torch.as_tensor(valid)
        r = reprojection_loss(m, v, D, Tt, Kt, Ks, reduction="none")
        assert r.shape == (B, N) and r.dtype == dtype
        np.testing.assert_allclose(r.double().numpy(), r_ref, rtol=tol, atol=tol)
        loss = reprojection_loss(m, v, D, Tt, Kt, Ks)
        np.testing.assert_allclose(loss.item(), masked_mean_ref(r_ref, keep), rtol=tol, atol=tol)


def test_reprojection_samples_depth_bilinearly():
    """Depth linear in x: sampled at non-integer x it must be exactly the linear value."""
    K = torch.as_tensor(scene.intrinsics(H, W), dtype=torch.float64)
    xs = torch.arange(W, dtype=torch.float64)
    depth = (4.0 + 0.1 * xs).expand(1, 1, H, W).contiguous()
    T = torch.eye(4, dtype=torch.float64)[None]
    pt = torch.tensor([[[7.3, 5.6]]], dtype=torch.float64)
    # With T = I the point re-projects onto itself whatever the depth, so push it sideways:
    T[0, 0, 3] = 1.0
    D = 4.0 + 0.1 * 7.3
    ps = pt + torch.tensor([K[0, 0].item() / D, 0.0], dtype=torch.float64)
    m = torch.cat([pt, ps], -1)
    r = reprojection_loss(m, torch.ones(1, 1, dtype=torch.bool), depth, T, K, reduction="none")
    assert r.item() < 1e-9


def test_reprojection_behind_camera_excluded(dtype):
    matches, _, depth, T, K_t, _ = random_problem(4, 2, 5)
    m, D, Tt, Kt = to_t(matches, depth, T, K_t, dtype=dtype)
    Tt[:, :3, 3] = torch.tensor([0.0, 0.0, -100.0], dtype=dtype)  # everything behind
    Tt.requires_grad_(True)
    D.requires_grad_(True)
    v = torch.ones(2, 5, dtype=torch.bool)
    loss = reprojection_loss(m, v, D, Tt, Kt)
    assert loss.item() == 0.0
    gT, gD = torch.autograd.grad(loss, (Tt, D))
    assert torch.isfinite(gT).all() and torch.isfinite(gD).all()
    # all invalid: also 0 with finite gradient
    loss = reprojection_loss(m, torch.zeros_like(v), D, Tt.detach() * 0 + torch.eye(4), Kt)
    assert loss.item() == 0.0
    # partly behind: only the in-front matches count
    T2 = Tt.detach().clone()
    T2[0, :3, 3] = 0.0
    r = reprojection_loss(m, v, D, T2, Kt, reduction="none")
    assert torch.all(r[1] == 0) and torch.all(r[0] > 0)
    torch.testing.assert_close(reprojection_loss(m, v, D, T2, Kt), r[0].mean())


def test_reprojection_gradcheck_and_float32_grad():
    matches, valid, depth, T, K_t, K_s = random_problem(9, 2, 4, noise=1.0)
    depth = depth[..., :6, :8]  # small map so gradcheck stays fast
    matches[..., 0] = np.clip(matches[..., 0], 0.2, 6.8)
    matches[..., 1] = np.clip(matches[..., 1], 0.2, 4.8)
    m, D, Tt, Kt, Ks = to_t(matches, depth, T, K_t, K_s)
    v = torch.as_tensor(valid)
    fn = lambda D_, T_, m_: reprojection_loss(m_, v, D_, T_, Kt, Ks)  # noqa: E731
    assert torch.autograd.gradcheck(
        fn, (D.requires_grad_(), Tt.requires_grad_(), m.requires_grad_())
    )
    D32, T32 = D.detach().float().requires_grad_(), Tt.detach().float().requires_grad_()
    loss = reprojection_loss(m.detach().float(), v, D32, T32, Kt.float(), Ks.float())
    g = torch.autograd.grad(loss, (D32, T32))
    assert all(torch.isfinite(x).all() for x in g)


def test_reprojection_exact_match_finite_gradient():
    """r = 0 exactly (sqrt at 0): the gradient must be finite, not NaN."""
    K = torch.as_tensor(scene.intrinsics(H, W))
    depth = torch.full((1, 1, H, W), 5.0, dtype=torch.float64, requires_grad=True)
    T = torch.eye(4, dtype=torch.float64)[None].requires_grad_(True)
    m = torch.tensor([[[4.0, 5.0, 4.0, 5.0]]], dtype=torch.float64)
    loss = reprojection_loss(m, torch.ones(1, 1, dtype=torch.bool), depth, T, K)
    assert loss.item() == 0.0
    g = torch.autograd.grad(loss, (depth, T))
    assert all(torch.isfinite(x).all() for x in g)


# ----------------------------------------------------------------------------- rigid scene
def test_rigid_scene_terms_vanish_and_grow_with_pose_error():
    rng = np.random.default_rng(0)
    Hs, Ws = 48, 64
    K = scene.intrinsics(Hs, Ws)
    T_tw = scene.pose([0.0, 0.0, 0.0], [0.0, 0.0, 0.0])
    T_sw = scene.pose([0.02, -0.03, 0.01], [0.3, 0.05, -0.2])
    _, depth = scene.render(T_tw, K, Hs, Ws)
    matches = scene.scene_matches(T_tw, T_sw, K, Hs, Ws, 50, rng)
    T_st = T_sw @ np.linalg.inv(T_tw)
    m, D, Tt, Kt = to_t(matches[None], depth[None], T_st[None], K)
    v = torch.ones(1, 50, dtype=torch.bool)
    epi_c = epipolar_loss(m, v, Tt, Kt).item()
    epi_p = epipolar_loss(m, v, Tt, Kt, units="pixel").item()
    rep = reprojection_loss(m, v, D, Tt, Kt).item()
    assert epi_c < 1e-10 and epi_p < 1e-8
    assert rep < 0.02  # only the bilinear interpolation of z (1/z is linear on a plane)
    T_bad = torch.as_tensor(scene.pose([0.0, 0.02, 0.0], [0.1, 0.0, 0.0]))[None] @ Tt
    assert epipolar_loss(m, v, T_bad, Kt, units="pixel").item() > 0.5
    assert epipolar_loss(m, v, T_bad, Kt).item() > 100 * max(epi_c, 1e-12)
    assert reprojection_loss(m, v, D, T_bad, Kt).item() > 0.5


# ----------------------------------------------------------------------------- bad input
def test_bad_inputs():
    matches, valid, depth, T, K_t, _ = random_problem(1, 2, 3)
    m, D, Tt, Kt = to_t(matches, depth, T, K_t)
    v = torch.as_tensor(valid)
    with pytest.raises(ValueError, match="T_st"):
        essential_matrix(torch.eye(3))
    with pytest.raises(ValueError, match="matches"):
        symmetric_epipolar_distance(m[..., :3], Tt, Kt)
    with pytest.raises(ValueError, match="T_st"):
        symmetric_epipolar_distance(m, Tt[:1], Kt)
    with pytest.raises(ValueError, match="K_target"):
        symmetric_epipolar_distance(m, Tt, Kt[:1])
    with pytest.raises(ValueError, match="K_source"):
        symmetric_epipolar_distance(m, Tt, Kt, Kt[..., :2])
    with pytest.raises(ValueError, match="units"):
        symmetric_epipolar_distance(m, Tt, Kt, units="mm")
    with pytest.raises(TypeError, match="T_st"):
        symmetric_epipolar_distance(m, Tt.float(), Kt)
    with pytest.raises(ValueError, match="valid"):
        epipolar_loss(m, v[:, :2], Tt, Kt)
    with pytest.raises(TypeError, match="valid"):
        epipolar_loss(m, v.double(), Tt, Kt)
    with pytest.raises(ValueError, match="reduction"):
        epipolar_loss(m, v, Tt, Kt, reduction="sum")
    with pytest.raises(ValueError, match="depth_target"):
        reprojection_loss(m, v, D[:, 0], Tt, Kt)
    with pytest.raises(ValueError, match="depth_target"):
        reprojection_loss(m, v, D[:1], Tt, Kt)
    with pytest.raises(ValueError, match="reduction"):
        reprojection_loss(m, v, D, Tt, Kt, reduction="max")


def test_essential_gradcheck_and_float32():
    T = torch.as_tensor(scene.pose([0.1, -0.2, 0.3], [0.5, 0.1, -1.0]))[None]
    assert torch.autograd.gradcheck(essential_matrix, (T.requires_grad_(),))
    T32 = T.detach().float().requires_grad_()
    (g,) = torch.autograd.grad(essential_matrix(T32).sum(), T32)
    assert torch.isfinite(g).all()


# ----------------------------------------------------------------------------- hostile input
def test_nonfinite_valid_matches_become_invalid_before_sampling():
    # A NaN in a match marked valid used to reach grid_sample(padding_mode="border"), whose
    # backward pass segfaults on a NaN grid point: run it in a fresh interpreter so that a
    # regression is one failing test, not a crashed session.
    out = run_isolated(
        """
        import torch
        from geomloss.epipolar import epipolar_loss, reprojection_loss
        from tests.test_epipolar import random_problem, to_t
        matches, _, depth, T, K_t, K_s = random_problem(5, 2, 6)
        for dtype in (torch.float32, torch.float64):
            m, D, Tt, Kt, Ks = to_t(matches, depth, T, K_t, K_s, dtype=dtype)
            v = torch.ones(2, 6, dtype=torch.bool)
            bad = m.clone()
            bad[0, 1, 0] = float("nan")
            bad[0, 3, 3] = float("inf")
            bad[1, 0, 2] = -float("inf")
            bad[1, 5] = float("nan")
            finite = v.clone()
            finite[0, 1] = finite[0, 3] = finite[1, 0] = finite[1, 5] = False
            for fn, args in (
                (reprojection_loss, (D, Tt, Kt, Ks)),
                (epipolar_loss, (Tt, Kt, Ks)),
            ):
                leaves = [bad.clone().requires_grad_(), *(a.clone().requires_grad_() for a in args)]
                loss = fn(leaves[0], v, *leaves[1:])
                grads = torch.autograd.grad(loss, leaves)
                assert torch.isfinite(loss), (fn.__name__, dtype, loss)
                assert all(torch.isfinite(g).all() for g in grads), (fn.__name__, dtype)
                # the non-finite matches count as invalid: same value as marking them so
                torch.testing.assert_close(loss, fn(m, finite, *args))
                per = fn(bad, v, *args, reduction="none")
                assert torch.isfinite(per).all() and (per[~finite] == 0).all()
        print("ok")
        """
    )
    assert out.strip() == "ok"


@pytest.mark.parametrize("dtype", [torch.float32, torch.float64], ids=["float32", "float64"])
@pytest.mark.parametrize("units", ["calibrated", "pixel"])
def test_gradient_finite_for_every_translation_norm(dtype, units):
    # The normalisation t/|t| used to differentiate rsqrt(|t|^2), whose derivative |t|^-3
    # overflows float32 for 1e-19 < |t| < 1e-13 (the value itself was fine).
    matches, valid, _, T, K_t, K_s = random_problem(11, 1, 6)
    m, Tt, Kt, Ks = to_t(matches, T, K_t, K_s, dtype=dtype)
    v = torch.as_tensor(valid)
    direction = torch.tensor([0.6, -0.48, 0.64], dtype=dtype)  # unit norm
    for norm in [0.0, *np.logspace(-30, 0, 61)]:
        T_ = Tt.clone()
        T_[0, :3, 3] = direction * norm
        T_.requires_grad_(True)
        loss = epipolar_loss(m, v, T_, Kt, Ks, units=units)
        (g,) = torch.autograd.grad(loss, T_)
        assert torch.isfinite(loss), (norm, loss)
        assert torch.isfinite(g).all(), (norm, g)


def test_tiny_translation_values_unchanged():
    # Only the direction of t matters: a tiny translation gives the value of a normal one.
    matches, valid, _, T, K_t, K_s = random_problem(12, 2, 6)
    m, Tt, Kt, Ks = to_t(matches, T, K_t, K_s, dtype=torch.float32)
    v = torch.as_tensor(valid)
    ref = epipolar_loss(m, v, Tt, Kt, Ks)
    for c in (1e-13, 1e-16, 1e-18):
        T_ = Tt.clone()
        T_[:, :3, 3] *= c
        torch.testing.assert_close(epipolar_loss(m, v, T_, Kt, Ks), ref)


@pytest.mark.parametrize("half", [torch.float16, torch.bfloat16], ids=["float16", "bfloat16"])
def test_half_precision(half):
    matches, valid, depth, T, K_t, K_s = random_problem(13, 2, 6, noise=0.5)
    m, D, Tt, Kt, Ks = to_t(matches, depth, T, K_t, K_s, dtype=torch.float32)
    v = torch.as_tensor(valid)
    ref_epi = epipolar_loss(m, v, Tt, Kt, Ks, units="pixel")
    ref_rep = reprojection_loss(m, v, D, Tt, Kt, Ks)
    ref_dist = symmetric_epipolar_distance(m, Tt, Kt, Ks)
    mh, Dh, Kth, Ksh = (x.to(half) for x in (m, D, Kt, Ks))
    Th = Tt.to(half).requires_grad_()
    epi = epipolar_loss(mh, v, Th, Kth, Ksh, units="pixel")
    rep = reprojection_loss(mh, v, Dh, Th, Kth, Ksh)
    dist = symmetric_epipolar_distance(mh, Th, Kth, Ksh)
    assert epi.dtype == rep.dtype == dist.dtype == half
    # inputs rounded to half precision (8 or 11 significant bits): percent-level agreement
    tol = dict(rtol=0.1, atol=0.1) if half == torch.bfloat16 else dict(rtol=0.02, atol=0.02)
    torch.testing.assert_close(epi.float(), ref_epi, **tol)
    torch.testing.assert_close(rep.float(), ref_rep, **tol)
    (g,) = torch.autograd.grad(epi + rep, Th)
    assert g.dtype == half and torch.isfinite(g).all()
    assert torch.isfinite(dist).all() and dist.shape == ref_dist.shape


def test_singular_or_nonpositive_K_on_cpu_is_a_value_error():
    matches, valid, depth, T, K_t, _ = random_problem(14, 2, 3)
    m, D, Tt, Kt = to_t(matches, depth, T, K_t)
    v = torch.as_tensor(valid)
    singular = torch.zeros(3, 3, dtype=torch.float64)
    flipped = Kt.clone()
    flipped[1, 0, 0] = -flipped[1, 0, 0]
    nan_K = Kt.clone()
    nan_K[0, 1, 2] = float("nan")
    for bad in (singular, flipped, nan_K):
        with pytest.raises(ValueError, match="K_target"):
            epipolar_loss(m, v, Tt, bad)
        with pytest.raises(ValueError, match="K_source"):
            symmetric_epipolar_distance(m, Tt, Kt, bad)
        with pytest.raises(ValueError, match="K_target"):
            reprojection_loss(m, v, D, Tt, bad)


def test_empty_batch_and_numpy_arguments():
    matches, valid, depth, T, K_t, _ = random_problem(15, 1, 3)
    m, D, Tt, Kt = to_t(matches, depth, T, K_t)
    v = torch.as_tensor(valid)
    m0, v0, D0, T0 = m[:0], v[:0], D[:0], Tt[:0].requires_grad_()
    assert symmetric_epipolar_distance(m0, T0, Kt[0]).shape == (0, 3)
    for loss in (epipolar_loss(m0, v0, T0, Kt[0]), reprojection_loss(m0, v0, D0, T0, Kt[0])):
        assert loss.item() == 0.0
        loss.backward()
    assert essential_matrix(T0).shape == (0, 3, 3)
    with pytest.raises(TypeError, match="matches"):
        epipolar_loss(m.numpy(), v, Tt, Kt)
    with pytest.raises(TypeError, match="K_target"):
        reprojection_loss(m, v, D, Tt, Kt.numpy())
    with pytest.raises(TypeError, match="valid"):
        reprojection_loss(m, v.numpy(), D, Tt, Kt)


# Mutation kills: every other test samples 24 x 32 maps, where 2 / max(H - 1, 1) is 2 / (H - 1)
# whatever the guard; on one- and two-row (or -column) maps the guard and the normalisation
# decide the value. Kills `max(H - 1, 1)` -> `max(H - 1, 2)` (or `1.01`, or `0`: a division
# by zero) in _bilinear_at, and the same for W.
DEPTH = [[2.0, 4.0, 8.0], [6.0, 10.0, 12.0]]  # cut to (H, W), or transposed for H = 3


@pytest.mark.parametrize(
    "shape, points",
    [
        # (H, W) and [(x, y, hand-computed bilinear depth)]
        ((1, 3), [(0.5, 0.0, 3.0), (1.75, 0.0, 7.0), (1.25, 0.4, 5.0), (2.0, -0.3, 8.0)]),
        ((2, 3), [(0.5, 0.25, 0.75 * 3.0 + 0.25 * 8.0), (2.0, 1.0, 12.0), (0.0, 0.5, 4.0),
                  (1.5, 0.75, 0.25 * 6.0 + 0.75 * 11.0), (1.0, 1.2, 10.0)]),
        ((3, 1), [(0.0, 0.5, 3.0), (0.4, 1.75, 7.0), (-0.2, 2.0, 8.0)]),
        ((3, 2), [(0.25, 0.5, 0.75 * 3.0 + 0.25 * 8.0), (1.0, 2.0, 12.0),
                  (0.75, 1.5, 0.25 * 6.0 + 0.75 * 11.0)]),
    ],
)
def test_reprojection_samples_one_and_two_row_depth_maps(shape, points):
    # R = I, t = (1, 0, 0): the target match re-projects fx·1/D px to the right of itself, so
    # the residual against p_s = p_t is fx / D and reads back the sampled depth D exactly.
    h, w = shape
    grid = torch.tensor(DEPTH, dtype=torch.float64)
    depth = (grid if h <= 2 else grid.t())[:h, :w].reshape(1, 1, h, w)
    fx = 10.0
    K = torch.tensor([[fx, 0.0, 0.5], [0.0, 12.0, 0.5], [0.0, 0.0, 1.0]], dtype=torch.float64)
    T = torch.eye(4, dtype=torch.float64)[None]
    T[0, 0, 3] = 1.0
    pt = torch.tensor([[[x, y] for x, y, _ in points]], dtype=torch.float64)
    m = torch.cat([pt, pt], -1)
    valid = torch.ones(1, len(points), dtype=torch.bool)
    r = reprojection_loss(m, valid, depth, T, K, reduction="none")
    want = torch.tensor([[fx / d for *_, d in points]], dtype=torch.float64)
    torch.testing.assert_close(r, want, rtol=1e-12, atol=0)


# Each image's distances are those of the image alone, also when another image of the batch has
# t = 0 (whose normalisation must not read the other images' translations). Kills the sums
# over the batch `v.square().sum(-1)` -> `.sum(0)` / `.sum(-2)` in _safe_normalize (NaN for the
# t = 0 image).
@pytest.mark.parametrize("units", ["calibrated", "pixel"])
def test_distance_of_a_batch_mixing_zero_and_nonzero_translations(units):
    matches, _, _, T, K_t, K_s = random_problem(13, 3, 5)
    T[1, :3, 3] = 0.0
    m, Tt, Kt, Ks = to_t(matches, T, K_t, K_s)
    d = symmetric_epipolar_distance(m, Tt, Kt, Ks, units=units)
    want = symmetric_distance_ref(matches, T, K_t, K_s, units)
    np.testing.assert_allclose(d.numpy(), want, rtol=1e-9, atol=1e-12)
    assert torch.all(d[1] == 0) and torch.all(d[[0, 2]] > 0)
    for b in range(3):
        one = symmetric_epipolar_distance(m[b : b + 1], Tt[b : b + 1], Kt[b], Ks[b], units=units)
        torch.testing.assert_close(d[b : b + 1], one, rtol=1e-12, atol=0)


# The documented border: a translation with |t|^2 at or below finfo.tiny counts as 0 (distance
# exactly 0), one just above it is a direction (distance > 0, the same as for a unit t). With
# t = (2^-k, 0, 0) the squared norm is exactly 2^-2k, so the border is hit without rounding.
# Kills `sq > tiny` -> `>=`.
@pytest.mark.parametrize("dtype", [torch.float32, torch.float64], ids=["float32", "float64"])
def test_distance_counts_a_translation_at_the_tiny_border_as_zero(dtype):
    matches, _, _, T, K_t, K_s = random_problem(14, 3, 5)
    m, Tt, Kt, Ks = to_t(matches, T, K_t, K_s, dtype=dtype)
    m, Kt, Ks = (x[:1].expand_as(x).clone() for x in (m, Kt, Ks))  # the same pairs, 3 poses
    half = round(-math.log2(torch.finfo(dtype).tiny)) // 2   # tiny = 2^-2half (126, 1022)
    Tt[:, :3, :3] = torch.eye(3, dtype=dtype)
    Tt[:, :3, 3] = 0.0
    Tt[0, 0, 3] = 2.0 ** -half                      # |t|^2 == tiny: counts as 0
    Tt[1, 0, 3] = 2.0 ** -(half - 1)                # |t|^2 == 4 tiny: a direction
    Tt[2, 0, 3] = 1.0                               # the same direction at unit length
    assert float(Tt[0, 0, 3]) ** 2 == torch.finfo(dtype).tiny
    d = symmetric_epipolar_distance(m, Tt, Kt, Ks)
    assert torch.all(d[0] == 0)
    assert torch.all(d[1] > 0)
    torch.testing.assert_close(d[1], d[2])


# Matches whose point lands at z_s <= 1e-3 (_MIN_DEPTH, as the warp's validity) are excluded;
# just above it they count. The draws above have z_s > 1 only. Kills `_MIN_DEPTH = 1e-3` ->
# `1.001` / `0.00101` and `X_s[..., 2] > _MIN_DEPTH` -> `>=`.
@pytest.mark.parametrize("dtype", [torch.float32, torch.float64], ids=["float32", "float64"])
def test_reprojection_excludes_points_at_or_below_the_minimum_depth(dtype):
    # R = I, t = 0 and the target match at pixel (0, 0): the sampled depth is exactly the map's
    # constant and z_s = D exactly; the source match is 3, 4 px away from the projection.
    depths = [1e-3, 1.0005e-3, 0.5, 1.0009, 2.0]
    B = len(depths)
    depth = torch.tensor(depths, dtype=dtype).view(B, 1, 1, 1).expand(B, 1, H, W).contiguous()
    K = torch.as_tensor(scene.intrinsics(H, W), dtype=dtype)
    T = torch.eye(4, dtype=dtype).repeat(B, 1, 1)
    m = torch.tensor([0.0, 0.0, 3.0, 4.0], dtype=dtype).repeat(B, 1, 1)
    valid = torch.ones(B, 1, dtype=torch.bool)
    r = reprojection_loss(m, valid, depth, T, K, reduction="none")
    want = torch.tensor([[0.0], [5.0], [5.0], [5.0], [5.0]], dtype=dtype)
    torch.testing.assert_close(r, want, rtol=1e-5, atol=1e-5)
    # the reference on the float64 depths (float32's 1e-3 is above float64's)
    K64 = np.repeat(scene.intrinsics(H, W)[None], B, axis=0)
    depth64 = np.broadcast_to(np.array(depths).reshape(B, 1, 1, 1), (B, 1, H, W))
    r_ref, keep = reprojection_ref(m.double().numpy(), valid.numpy(), depth64,
                                   T.double().numpy(), K64, K64)  # fmt: skip
    assert keep.tolist() == [[False], [True], [True], [True], [True]]
    np.testing.assert_allclose(r.double().numpy(), r_ref, rtol=1e-5, atol=1e-5)
    torch.testing.assert_close(reprojection_loss(m, valid, depth, T, K),
                               torch.tensor(5.0, dtype=dtype), rtol=1e-5, atol=0)  # fmt: skip


# A source point at (numerically) the epipole lies on every epipolar line: its target-side
# line E^T x_s has |(a, b)|^2 at or below the cut-off sqrt(finfo.tiny) and that one-sided term
# is 0 (the point "on the epipole" of the docs), with a finite float32 gradient; a point just
# outside the cut-off gets the true distance. K = I, R = I, t = (1, 0, 1), x_t = (3, 0, 1),
# x_s = (1, y, 1): E^T x_s = c (y, 0, -y) and E x_t = c (0, 2, 0) with c = 1/sqrt(2), the
# residual is 2 c y, so d = |y| + (2 if |c y|^2 > sqrt(tiny) else 0). Kills, in
# _safe_normalize, `u * rsqrt(su)` -> `u / rsqrt(su)` (E scaled by 2, which moves the cut-off),
# and in _safe_inv_norm2 the cut-off `tiny ** 0.5` -> `tiny * 0.5` and the fill 0.0 -> 1.0.
@pytest.mark.parametrize(
    "dtype, inside, outside",
    [(torch.float32, 3e-10, 1e-9), (torch.float64, 1e-77, 1e-76)],
    ids=["float32", "float64"],
)
def test_distance_of_a_source_point_at_the_epipole(dtype, inside, outside):
    cut = torch.finfo(dtype).tiny ** 0.5
    c = 0.5**0.5
    assert (c * inside) ** 2 < cut < (2 * c * inside) ** 2 and (c * outside) ** 2 > cut
    K = torch.eye(3, dtype=dtype)
    T = torch.eye(4, dtype=dtype)[None].clone()
    T[0, 0, 3] = T[0, 2, 3] = 1.0
    m = torch.tensor([[[3.0, 0.0, 1.0, inside], [3.0, 0.0, 1.0, outside],
                       [3.0, 0.0, 1.0, 0.0]]], dtype=dtype).requires_grad_()  # fmt: skip
    for units in ("calibrated", "pixel"):
        d = symmetric_epipolar_distance(m, T, K, units=units)
        want = torch.tensor([[inside, 2.0 + outside, 0.0]], dtype=dtype)
        torch.testing.assert_close(d, want, rtol=1e-5, atol=0)
        (g,) = torch.autograd.grad(d[0, 0], m)
        assert torch.isfinite(g).all()


# The cut-off itself: 1 / sqrt(a^2 + b^2) strictly above sqrt(finfo.tiny), 0 at it (a = b =
# 2^-256 in float64, 2^-32 in float32: a^2 + b^2 is then exactly the cut-off). Kills `sq > ...`
# -> `>=` in _safe_inv_norm2.
@pytest.mark.parametrize("dtype, e", [(torch.float32, -32), (torch.float64, -256)],
                         ids=["float32", "float64"])  # fmt: skip
def test_safe_inv_norm2_cut_off_is_strict(dtype, e):
    from geomloss.epipolar import _safe_inv_norm2

    at = torch.tensor([2.0**e], dtype=dtype)
    assert float(at.square() + at.square()) == torch.finfo(dtype).tiny ** 0.5
    assert _safe_inv_norm2(at, at).item() == 0.0
    above = at * 2
    torch.testing.assert_close(_safe_inv_norm2(above, above),
                               torch.rsqrt(2 * above.square()), rtol=1e-6, atol=0)  # fmt: skip
