"""Tests for geomloss.warp: per-pixel NumPy reference, warp properties, gradients, compile."""

from __future__ import annotations

import numpy as np
import pytest
import torch
import torch.nn.functional as F
from hypothesis import given
from hypothesis import strategies as st

from geomloss.pinhole import BEHIND_CAMERA
from geomloss.warp import ImageDepthWarp, WarpResult, inverse_warp, sample, warp_image_and_depth
from tests.conftest import TOLERANCES
from tests.reference.common import rodrigues
from tests.reference.isolated import run_isolated
from tests.reference.warp_ref import inverse_warp_ref, sample_ref
from tests.test_pinhole import random_K, t

DTYPES = [torch.float32, torch.float64]
EPS = 1e-3


def rotation(rng: np.random.Generator, max_angle: float) -> np.ndarray:
    """A random axis and an angle in [0, max_angle], as a matrix by the references' Rodrigues'
    formula (the same draws, in the same order, as before it was shared)."""
    axis = rng.normal(size=3)
    axis /= np.linalg.norm(axis)
    return rodrigues(rng.uniform(0.0, max_angle) * axis)


def random_pose(rng: np.random.Generator, batch: int, max_angle=0.2, max_t=0.5) -> np.ndarray:
    T = np.tile(np.eye(4), (batch, 1, 1))
    for n in range(batch):
        T[n, :3, :3] = rotation(rng, max_angle)
        T[n, :3, 3] = rng.uniform(-max_t, max_t, 3)
    return T


def _problem(seed: int, B, C, H, W, Hs, Ws, *, shared_K=False, same_K=False, max_t=0.5):
    rng = np.random.default_rng(seed)
    source = rng.uniform(0.0, 1.0, (B, C, Hs, Ws))
    depth = rng.uniform(1.0, 10.0, (B, 1, H, W))
    T = random_pose(rng, B, max_t=max_t)
    K_t = random_K(rng, None if shared_K else B, W, H)
    K_s = None if same_K else random_K(rng, None if shared_K else B, Ws, Hs)
    return source, depth, T, K_t, K_s


def _away_from_switches(pix: np.ndarray, z: np.ndarray, Hs: int, Ws: int) -> np.ndarray:
    """Pixels whose validity cannot flip under float32 rounding: away from borders and eps."""
    x, y = pix[:, 0:1], pix[:, 1:2]
    margin = 1e-2
    near = np.zeros_like(x, dtype=bool)
    for value, size in ((x, Ws), (y, Hs)):
        near |= np.abs(value) < margin
        near |= np.abs(value - (size - 1)) < margin
    near |= np.abs(z - EPS) < 1e-2
    return ~near


dims = st.tuples(
    st.integers(1, 2),  # B
    st.integers(1, 3),  # C
    st.integers(1, 5),  # H
    st.integers(1, 6),  # W
    st.integers(2, 6),  # H_s
    st.integers(2, 7),  # W_s
)


@pytest.mark.parametrize("dtype", DTYPES)
@given(
    dims=dims,
    K_mode=st.sampled_from(["same", "different", "shared"]),
    padding=st.sampled_from(["zeros", "border"]),
    max_t=st.sampled_from([0.3, 8.0]),  # 8.0: many points behind the source camera
    seed=st.integers(0, 2**31 - 1),
)
def test_inverse_warp_matches_reference(dtype, dims, K_mode, padding, max_t, seed):
    B, C, H, W, Hs, Ws = dims
    source, depth, T, K_t, K_s = _problem(
        seed, *dims, shared_K=K_mode == "shared", same_K=K_mode == "same", max_t=max_t
    )
    out = inverse_warp(
        t(source, dtype),
        t(depth, dtype),
        t(T, dtype),
        t(K_t, dtype),
        None if K_s is None else t(K_s, dtype),
        padding=padding,
        eps=EPS,
    )
    image, valid, pix, z = inverse_warp_ref(source, depth, T, K_t, K_s, padding, EPS)
    assert isinstance(out, WarpResult)
    assert out.image.shape == (B, C, H, W) and out.image.dtype == dtype
    assert out.valid.shape == (B, 1, H, W) and out.valid.dtype == torch.bool
    assert out.pixels.shape == (B, 2, H, W) and out.projected_depth.shape == (B, 1, H, W)
    tol = TOLERANCES[dtype]
    torch.testing.assert_close(out.projected_depth, t(z, dtype), **tol)
    keep = _away_from_switches(pix, z, Hs, Ws)
    np.testing.assert_array_equal(out.valid.numpy()[keep], valid[keep])
    keep2 = np.broadcast_to(keep, pix.shape)
    # Just in front of the camera pixels are huge: compare relatively there.
    np.testing.assert_allclose(out.pixels.numpy()[keep2], pix[keep2], rtol=1e-4, atol=1e-3)
    keepC = np.broadcast_to(keep, image.shape)
    np.testing.assert_allclose(out.image.numpy()[keepC], image[keepC], atol=2e-4, rtol=0)
    assert torch.isfinite(out.pixels).all() and torch.isfinite(out.image).all()


@pytest.mark.parametrize("dtype", DTYPES)
@given(dims=dims, padding=st.sampled_from(["zeros", "border"]), seed=st.integers(0, 2**31 - 1))
def test_sample_matches_reference(dtype, dims, padding, seed):
    B, C, H, W, Hs, Ws = dims
    rng = np.random.default_rng(seed)
    tensor = rng.uniform(-1.0, 1.0, (B, C, Hs, Ws))
    pixels = np.stack(
        (rng.uniform(-2.0, Ws + 1.0, (B, H, W)), rng.uniform(-2.0, Hs + 1.0, (B, H, W))), axis=1
    )
    pixels[..., 0, 0] = (Ws - 1, Hs - 1)  # exactly on the last pixel centre
    got = sample(t(tensor, dtype), t(pixels, dtype), padding=padding)
    want = sample_ref(tensor, pixels, padding)
    torch.testing.assert_close(
        got, t(want, dtype), atol=1e-5 if dtype == torch.float32 else 1e-12, rtol=0
    )


# --------------------------------------------------------------------------------------------
# Properties
# --------------------------------------------------------------------------------------------

K_KITTI = [[241.7, 0.0, 204.9], [0.0, 246.3, 59.1], [0.0, 0.0, 1.0]]  # KITTI-like at 128×416


@pytest.mark.parametrize("dtype", DTYPES)
@pytest.mark.parametrize("padding", ["zeros", "border"])
def test_identity_pose_reproduces_the_image_and_is_valid_everywhere(dtype, padding):
    g = torch.Generator().manual_seed(0)
    B, C, H, W = 2, 3, 16, 52
    K = torch.tensor(K_KITTI, dtype=dtype) * torch.tensor(
        [[W / 416], [H / 128], [1.0]], dtype=dtype
    )
    source = torch.rand(B, C, H, W, generator=g, dtype=torch.float64).to(dtype)
    depth = (torch.rand(B, 1, H, W, generator=g, dtype=torch.float64) * 79 + 1).to(dtype)
    T = torch.eye(4, dtype=dtype).repeat(B, 1, 1)
    out = inverse_warp(source, depth, T, K, padding=padding)
    torch.testing.assert_close(out.image, source, **TOLERANCES[dtype])
    assert out.valid.all()
    ys, xs = torch.meshgrid(
        torch.arange(H, dtype=dtype), torch.arange(W, dtype=dtype), indexing="ij"
    )
    torch.testing.assert_close(
        out.pixels,
        torch.stack((xs, ys)).expand(B, 2, H, W),
        atol=1e-4 if dtype == torch.float32 else 1e-9,
        rtol=0,
    )
    torch.testing.assert_close(out.projected_depth, depth, **TOLERANCES[dtype])


@pytest.mark.parametrize("dtype", DTYPES)
def test_one_pixel_disparity_shifts_by_exactly_one_column(dtype):
    # x_s = x_t + fx·tx / z: with fx = 64, z = 8, tx = 0.125 the shift is exactly +1 px.
    B, C, H, W = 2, 2, 5, 9
    K = torch.tensor([[64.0, 0.0, 4.0], [0.0, 64.0, 2.0], [0.0, 0.0, 1.0]], dtype=dtype)
    source = torch.rand(B, C, H, W, generator=torch.Generator().manual_seed(1)).to(dtype)
    depth = torch.full((B, 1, H, W), 8.0, dtype=dtype)
    T = torch.eye(4, dtype=dtype).repeat(B, 1, 1)
    T[:, 0, 3] = 0.125
    out = inverse_warp(source, depth, T, K)
    torch.testing.assert_close(out.image[..., :-1], source[..., 1:], rtol=0, atol=0)
    assert out.valid[..., :-1].all() and not out.valid[..., -1].any()
    assert (out.image[..., -1] == 0).all()  # zero padding beyond the last column
    assert (out.pixels[:, 0] == torch.arange(1, W + 1, dtype=dtype)).all()


@pytest.mark.parametrize("dtype", DTYPES)
@pytest.mark.parametrize("padding", ["zeros", "border"])
def test_points_behind_the_source_camera_are_invalid_and_never_mirrored(dtype, padding):
    # Rotating by π about the x axis sends (X, Y, Z) to (X, −Y, −Z): every point is behind the
    # camera, and a naive division would "mirror" it to (2cx − x, y), right inside the image.
    B, C, H, W = 1, 1, 6, 8
    K = torch.tensor([[10.0, 0.0, 3.5], [0.0, 10.0, 2.5], [0.0, 0.0, 1.0]], dtype=dtype)
    source = torch.rand(B, C, H, W, generator=torch.Generator().manual_seed(2)).to(dtype) + 1
    depth = torch.full((B, 1, H, W), 3.0, dtype=dtype)
    T = torch.diag(torch.tensor([1.0, -1.0, -1.0, 1.0], dtype=dtype)).unsqueeze(0)
    out = inverse_warp(source, depth, T, K, padding=padding)
    assert not out.valid.any()
    assert (out.pixels == BEHIND_CAMERA).all()
    torch.testing.assert_close(out.projected_depth, -depth)
    if padding == "zeros":
        assert (out.image == 0).all()
    else:  # the sentinel clamps to the top-left corner, never to a mirrored pixel
        assert (out.image == source[..., :1, :1]).all()


def test_stacked_channels_equal_separate_warps():
    source, depth, T, K_t, K_s = _problem(3, 2, 3, 5, 6, 5, 6)
    args = (
        t(depth, torch.float64),
        t(T, torch.float64),
        t(K_t, torch.float64),
        t(K_s, torch.float64),
    )
    both = inverse_warp(t(source, torch.float64), *args).image
    for c in range(3):
        one = inverse_warp(t(source[:, c : c + 1], torch.float64), *args).image
        torch.testing.assert_close(both[:, c : c + 1], one, rtol=0, atol=0)
    out = inverse_warp(t(source, torch.float64), *args)
    torch.testing.assert_close(sample(t(source, torch.float64), out.pixels), out.image)


# --------------------------------------------------------------------------------------------
# Gradients
# --------------------------------------------------------------------------------------------


def _gradcheck_warp(source, depth, T, K_t, K_s, *, image_wrt_geometry=True):
    inputs = [
        torch.as_tensor(x, dtype=torch.float64).clone().requires_grad_()
        for x in (source, depth, T, K_t, K_s)
    ]

    def everything(source, depth, T, K_t, K_s):
        out = inverse_warp(source, depth, T, K_t, K_s)
        return out.image, out.pixels, out.projected_depth

    def geometry(depth, T, K_t, K_s):
        out = inverse_warp(inputs[0].detach(), depth, T, K_t, K_s)
        return out.pixels, out.projected_depth

    def image_wrt_source(source):
        return inverse_warp(source, *[x.detach() for x in inputs[1:]]).image

    if image_wrt_geometry:
        assert torch.autograd.gradcheck(everything, tuple(inputs))
    assert torch.autograd.gradcheck(geometry, tuple(inputs[1:]))
    assert torch.autograd.gradcheck(image_wrt_source, (inputs[0],))
    # Each output alone too (the hand-written backward handles missing output gradients).
    for k in range(3):

        def single(depth, T, k=k):
            out = inverse_warp(inputs[0].detach(), depth, T, inputs[3].detach(), inputs[4].detach())
            return (out.image, out.pixels, out.projected_depth)[k]

        if k or image_wrt_geometry:
            assert torch.autograd.gradcheck(single, (inputs[1], inputs[2]))


def test_gradcheck_random_pose():
    _gradcheck_warp(*_problem(4, 2, 2, 3, 4, 4, 5))


def test_gradcheck_identity_pose():
    # At the identity every p_s is an integer, where bilinear interpolation has a kink: the
    # image is checked w.r.t. the source only; the geometry w.r.t. depth, pose and K.
    source, depth, _, K_t, _ = _problem(5, 2, 2, 3, 4, 3, 4)
    T = np.tile(np.eye(4), (2, 1, 1))
    _gradcheck_warp(source, depth, T, K_t, K_t, image_wrt_geometry=False)


def test_gradcheck_with_points_behind_the_camera_and_near_eps():
    source, depth, T, K_t, K_s = _problem(6, 1, 1, 3, 4, 4, 5)
    T[0, :3, :3] = np.eye(3)
    T[0, :3, 3] = (0.0, 0.0, -5.0)  # z_s = depth − 5: half of the points are behind
    depth[0, 0, 0, :2] = (5.0 + EPS + 1e-4, 5.0 + EPS - 1e-4)  # z_s just above / below eps
    _gradcheck_warp(source, depth, T, K_t, K_s)


@pytest.mark.parametrize("dtype", DTYPES)
@pytest.mark.parametrize("padding", ["zeros", "border"])
def test_gradients_finite_at_identity_behind_camera_and_exactly_eps(dtype, padding):
    B, C, H, W = 1, 2, 4, 5
    K = torch.tensor([[10.0, 0.0, 2.0], [0.0, 10.0, 1.5], [0.0, 0.0, 1.0]], dtype=dtype)
    eps = 0.5
    depth = torch.tensor([1.0, 0.5, 2.0, 0.25, 3.0], dtype=dtype).repeat(B, 1, H, 1)
    for tz in (0.0, -0.5, -1.0):  # identity, z_s == eps exactly (depth 1), points behind
        source = torch.rand(B, C, H, W, dtype=dtype).requires_grad_()
        d = depth.clone().requires_grad_()
        T = torch.eye(4, dtype=dtype).repeat(B, 1, 1)
        T[:, 2, 3] = tz
        T.requires_grad_()
        out = inverse_warp(source, d, T, K, padding=padding, eps=eps)
        if tz == -0.5:
            assert not out.valid[..., 0].any()  # z_s == eps is not "in front"
        loss = out.image.sum() + (out.pixels * out.valid).sum() + out.projected_depth.sum()
        loss.backward()
        for x in (source, d, T):
            assert torch.isfinite(x.grad).all()


def test_float32_gradients_agree_with_float64():
    source, depth, T, K_t, K_s = _problem(7, 2, 3, 6, 7, 6, 7)
    grads = {}
    for dtype in DTYPES:
        xs = [t(x, dtype).requires_grad_() for x in (source, depth, T)]
        out = inverse_warp(*xs, t(K_t, dtype), t(K_s, dtype))
        (out.image.square().sum() + out.pixels.sum() + out.projected_depth.sum()).backward()
        grads[dtype] = [x.grad.double() for x in xs]
    for g32, g64 in zip(grads[torch.float32], grads[torch.float64]):
        torch.testing.assert_close(g32, g64, atol=1e-3, rtol=1e-3)


# --------------------------------------------------------------------------------------------
# Bad input, compile
# --------------------------------------------------------------------------------------------


def test_bad_inputs_name_the_argument():
    src, d, T, K = (
        torch.ones(2, 3, 4, 5),
        torch.ones(2, 1, 4, 5),
        torch.eye(4).repeat(2, 1, 1),
        torch.eye(3),
    )
    with pytest.raises(ValueError, match="source"):
        inverse_warp(torch.ones(3, 4, 5), d, T, K)
    with pytest.raises(ValueError, match="source"):
        inverse_warp(torch.ones(2, 3, 1, 5), d, T, K)
    with pytest.raises(ValueError, match="depth_target"):
        inverse_warp(src, torch.ones(2, 2, 4, 5), T, K)
    with pytest.raises(ValueError, match="depth_target"):
        inverse_warp(src, torch.ones(3, 1, 4, 5), T, K)
    with pytest.raises(ValueError, match=r"T_st: expected shape \(B, 4, 4\) with B=2"):
        inverse_warp(src, d, torch.eye(4)[:3].repeat(2, 1, 1), K)
    with pytest.raises(ValueError, match="K_target"):
        inverse_warp(src, d, T, torch.eye(3).repeat(3, 1, 1))
    with pytest.raises(ValueError, match="K_source"):
        inverse_warp(src, d, T, K, torch.eye(4))
    with pytest.raises(TypeError, match="depth_target"):
        inverse_warp(src, d.double(), T, K)
    with pytest.raises(TypeError, match="T_st"):
        inverse_warp(src, d, T.double(), K)
    with pytest.raises(TypeError, match="K_source"):
        inverse_warp(src, d, T, K, K.double())
    with pytest.raises(ValueError, match="padding"):
        inverse_warp(src, d, T, K, padding="reflection")
    with pytest.raises(ValueError, match="pixels"):
        sample(src, torch.ones(2, 3, 4, 5))
    with pytest.raises(TypeError, match="pixels"):
        sample(src, torch.ones(2, 2, 4, 5, dtype=torch.float64))
    with pytest.raises(ValueError, match="padding"):
        sample(src, torch.ones(2, 2, 4, 5), padding="mirror")
    # eps must be a number and not a bool; one row or one column is too small to sample
    for bad_eps in (True, "1e-3", None):
        with pytest.raises(TypeError, match="^eps: expected a number"):
            inverse_warp(src, d, T, K, eps=bad_eps)
    for H, W in ((1, 5), (4, 1)):
        with pytest.raises(ValueError, match=r"^tensor: expected H_s, W_s >= 2"):
            sample(torch.ones(2, 3, H, W), torch.ones(2, 2, 4, 5))
        with pytest.raises(ValueError, match=r"^source: expected H_s, W_s >= 2"):
            inverse_warp(torch.ones(2, 3, H, W), d, T, K)


@pytest.mark.parametrize("warp", ["inverse_warp", "warp_image_and_depth"])
def test_default_eps_is_1e_3(warp):
    # A point 1.005 mm in front of the source camera (at the principal point, which projects
    # to itself) is in front under the default eps = 1e-3, and one 0.995 mm in front is not.
    dtype = torch.float64
    K = torch.tensor([[10.0, 0.0, 2.0], [0.0, 10.0, 1.0], [0.0, 0.0, 1.0]], dtype=dtype)
    source = torch.rand(1, 1, 3, 5, generator=torch.Generator().manual_seed(25), dtype=dtype)
    T = torch.eye(4, dtype=dtype).unsqueeze(0)
    for z, valid in ((1.005e-3, True), (0.995e-3, False)):
        depth = torch.full((1, 1, 3, 5), 2.0, dtype=dtype)
        depth[0, 0, 1, 2] = z
        if warp == "inverse_warp":
            out = inverse_warp(source, depth, T, K)
        else:
            out = warp_image_and_depth(source, depth, depth, T, K)
        assert bool(out.valid[0, 0, 1, 2]) is valid


def test_torch_compile_fullgraph_matches_eager():
    torch._dynamo.reset()
    source, depth, T, K_t, K_s = _problem(8, 2, 3, 6, 7, 5, 8, max_t=3.0)
    xs = [t(x, torch.float32).requires_grad_() for x in (source, depth, T)]
    Ks = (t(K_t, torch.float32), t(K_s, torch.float32))
    compiled = torch.compile(inverse_warp, fullgraph=True, backend="aot_eager")
    results = []
    for fn in (inverse_warp, compiled):
        for x in xs:
            x.grad = None
        out = fn(*xs, *Ks, padding="border")
        (out.image.sum() + out.pixels.sum() + out.projected_depth.sum()).backward()
        results.append((out, [x.grad.clone() for x in xs]))
    (eager, g_eager), (comp, g_comp) = results
    for a, b in zip(eager, comp):
        torch.testing.assert_close(a, b)
    for a, b in zip(g_eager, g_comp):
        torch.testing.assert_close(a, b)


def test_double_backward_is_refused_not_silently_wrong():
    source, depth, T, K_t, K_s = _problem(9, 1, 1, 3, 4, 3, 4)
    d = t(depth, torch.float64).requires_grad_()
    out = inverse_warp(t(source, torch.float64), d, t(T, torch.float64), t(K_t, torch.float64))
    (g,) = torch.autograd.grad(out.pixels.sum(), d, create_graph=True)
    with pytest.raises(RuntimeError):
        g.sum().backward()


# ----------------------------------------------------------------------------- hostile input
def test_nonfinite_or_overflowing_coordinates_never_reach_grid_sample():
    # grid_sample's backward with padding_mode="border" segfaults on a NaN grid point; such a
    # point comes from NaN pixels given to `sample`, or from a warp whose geometry overflows
    # (finite depths near the dtype's maximum). Fresh interpreter: a crash is one failure.
    out = run_isolated(
        """
        import torch
        from geomloss.warp import inverse_warp, sample
        K = torch.tensor([[20.0, 0, 5.5], [0, 20.0, 3.5], [0, 0, 1]])
        for padding in ("border", "zeros"):
            src = torch.rand(1, 2, 8, 12, requires_grad=True)
            pix = (torch.rand(1, 2, 8, 12) * 10).requires_grad_()
            bad = pix.detach().clone()
            bad[0, 0, 1, 1] = float("nan")
            bad[0, 1, 2, 2] = float("inf")
            bad[0, 0, 3, 3] = -float("inf")
            bad[0, 1, 4, 4] = 3e38
            bad.requires_grad_()
            s = sample(src, bad, padding)
            s.sum().backward()
            assert torch.isfinite(s).all() and torch.isfinite(src.grad).all(), padding
            assert torch.isfinite(bad.grad).all(), padding
            # finite coordinates are sampled as before
            ok = torch.isfinite(bad.detach()).all(1, keepdim=True) & (bad.detach().abs() < 1e6).all(1, keepdim=True)
            torch.testing.assert_close(s.detach() * ok, sample(src, pix, padding).detach() * ok)
            for big in (1e38, 3e38):
                depth = torch.full((1, 1, 8, 12), big)
                depth[0, 0, 0, :6] = 5.0
                depth.requires_grad_()
                T = torch.eye(4)[None].clone()
                T[0, 0, 3] = 1e38
                T.requires_grad_()
                w = inverse_warp(src, depth, T, K, padding=padding)
                (w.image.sum() + w.pixels.sum()).backward()
                assert torch.isfinite(w.image).all() and torch.isfinite(w.pixels).all(), padding
                assert torch.isfinite(depth.grad).all() and torch.isfinite(T.grad).all(), padding
        print("ok")
        """
    )
    assert out.strip() == "ok"


@pytest.mark.parametrize("half", [torch.float16, torch.bfloat16], ids=["float16", "bfloat16"])
def test_half_precision_is_computed_in_float32(half):
    source, depth, T, K_t, K_s = _problem(21, 2, 3, 6, 7, 5, 8, max_t=0.3)
    xs32 = [t(x, torch.float32) for x in (source, depth, T, K_t, K_s)]
    ref = inverse_warp(*xs32, padding="border")
    xs = [x.to(half) for x in xs32]
    xs[1].requires_grad_()
    out = inverse_warp(*xs, padding="border")
    assert out.image.dtype == out.pixels.dtype == out.projected_depth.dtype == half
    # the same warp as float32 on the half-rounded inputs
    same = inverse_warp(*(x.detach().float() for x in xs), padding="border")
    torch.testing.assert_close(out.image.float(), same.image.to(half).float())
    torch.testing.assert_close(out.valid, same.valid)
    # the pixels and projected depths too, each rounded once to the half type (kills a wrong
    # bound of their clamps to the half range)
    for got, want in ((out.pixels, same.pixels), (out.projected_depth, same.projected_depth)):
        torch.testing.assert_close(got, want.to(half), rtol=0, atol=0)
    assert (out.valid == ref.valid).float().mean() > 0.9
    (g,) = torch.autograd.grad(out.image.float().sum(), xs[1])
    assert g.dtype == half and torch.isfinite(g).all()


def test_singular_or_nonpositive_K_on_cpu_is_a_value_error():
    source, depth, T, K_t, _ = _problem(22, 2, 1, 4, 5, 4, 5)
    s, d, T_ = t(source, torch.float64), t(depth, torch.float64), t(T, torch.float64)
    K = t(K_t, torch.float64)
    for bad in (torch.zeros(3, 3, dtype=torch.float64), -K, K * float("nan")):
        with pytest.raises(ValueError, match="K_target"):
            inverse_warp(s, d, T_, bad)
        with pytest.raises(ValueError, match="K_source"):
            inverse_warp(s, d, T_, K, bad)


def test_empty_batch_gives_empty_results():
    source, depth, T, K_t, _ = _problem(23, 1, 2, 4, 5, 4, 5, shared_K=True)
    s, d, T_ = (t(x, torch.float32)[:0].requires_grad_() for x in (source, depth, T))
    out = inverse_warp(s, d, T_, t(K_t, torch.float32))
    assert out.image.shape == (0, 2, 4, 5) and out.valid.shape == (0, 1, 4, 5)
    out.image.sum().backward()
    assert sample(s, torch.zeros(0, 2, 3, 3)).shape == (0, 2, 3, 3)
    with pytest.raises(TypeError, match="source"):
        inverse_warp(source, d, T_, t(K_t, torch.float32))


# --------------------------------------------------------------------------------------------
# warp_image_and_depth
# --------------------------------------------------------------------------------------------


@pytest.mark.parametrize("dtype", DTYPES)
@given(dims=dims, padding=st.sampled_from(["zeros", "border"]), seed=st.integers(0, 2**31 - 1))
def test_warp_image_and_depth_matches_reference(dtype, dims, padding, seed):
    B, C, H, W, Hs, Ws = dims
    image, depth, T, K_t, K_s = _problem(seed, *dims)
    depth_s = np.random.default_rng(seed + 1).uniform(1.0, 10.0, (B, 1, Hs, Ws))
    out = warp_image_and_depth(t(image, dtype), t(depth_s, dtype), t(depth, dtype), t(T, dtype),
                               t(K_t, dtype), t(K_s, dtype), padding=padding, eps=EPS)
    assert isinstance(out, ImageDepthWarp)
    assert out.image.shape == (B, C, H, W) and out.depth.shape == (B, 1, H, W)
    ref_image, valid, pix, z = inverse_warp_ref(image, depth, T, K_t, K_s, padding, EPS)
    ref_depth = inverse_warp_ref(depth_s, depth, T, K_t, K_s, padding, EPS)[0]
    keep = _away_from_switches(pix, z, Hs, Ws)
    np.testing.assert_array_equal(out.valid.numpy()[keep], valid[keep])
    for got, want in ((out.image, ref_image), (out.depth, ref_depth)):
        keepC = np.broadcast_to(keep, want.shape)
        np.testing.assert_allclose(got.numpy()[keepC], want[keepC], atol=2e-3, rtol=1e-4)
    torch.testing.assert_close(out.projected_depth, t(z, dtype), **TOLERANCES[dtype])


@pytest.mark.parametrize("padding", ["zeros", "border"])
def test_warp_image_and_depth_equals_two_inverse_warps_exactly(padding):
    image, depth, T, K_t, K_s = _problem(11, 2, 3, 5, 6, 6, 7, max_t=3.0)
    depth_s = np.random.default_rng(12).uniform(1.0, 10.0, (2, 1, 6, 7))
    args = [t(x, torch.float32) for x in (depth, T, K_t, K_s)]
    out = warp_image_and_depth(t(image, torch.float32), t(depth_s, torch.float32), *args,
                               padding=padding)
    a = inverse_warp(t(image, torch.float32), *args, padding=padding)
    b = inverse_warp(t(depth_s, torch.float32), *args, padding=padding)
    for got, want in ((out.image, a.image), (out.depth, b.image), (out.valid, a.valid),
                      (out.pixels, a.pixels), (out.projected_depth, a.projected_depth)):
        torch.testing.assert_close(got, want, rtol=0, atol=0)


@pytest.mark.parametrize("B, C", [(1, 3), (3, 1)])
def test_warp_image_and_depth_splits_a_differentiable_image_at_its_channel_count(B, C):
    # An image that requires grad is sampled stacked with the depth, then split after its C
    # channels; with B != C the split must still give the image C channels and the depth one,
    # each equal to its own inverse_warp (kills C = image.shape[0], the batch size).
    image, depth, T, K_t, K_s = _problem(21, B, C, 5, 6, 6, 7)
    depth_s = np.random.default_rng(22).uniform(1.0, 10.0, (B, 1, 6, 7))
    args = [t(x, torch.float64) for x in (depth, T, K_t, K_s)]
    src = t(image, torch.float64).requires_grad_()
    out = warp_image_and_depth(src, t(depth_s, torch.float64), *args)
    assert out.image.shape == (B, C, 5, 6) and out.depth.shape == (B, 1, 5, 6)
    a = inverse_warp(src, *args)
    b = inverse_warp(t(depth_s, torch.float64), *args)
    torch.testing.assert_close(out.image, a.image, rtol=0, atol=1e-12)
    torch.testing.assert_close(out.depth, b.image, rtol=0, atol=1e-12)


def test_warp_image_and_depth_gradcheck():
    image, depth, T, K_t, K_s = _problem(13, 2, 2, 3, 4, 4, 5)
    depth_s = np.random.default_rng(14).uniform(1.0, 10.0, (2, 1, 4, 5))
    xs = [torch.tensor(x, dtype=torch.float64, requires_grad=True)
          for x in (image, depth_s, depth, T)]

    def f(image, depth_s, depth, T):
        out = warp_image_and_depth(image, depth_s, depth, T, t(K_t, torch.float64),
                                   t(K_s, torch.float64))
        return out.image, out.depth, out.pixels, out.projected_depth

    assert torch.autograd.gradcheck(f, tuple(xs))
    # the training case: the image is data, only the depths and the pose carry gradients
    image0 = xs[0].detach()
    assert torch.autograd.gradcheck(lambda d_s, d, T: f(image0, d_s, d, T)[:2], tuple(xs[1:]))


def test_warp_image_and_depth_float32_gradients_agree_with_float64():
    image, depth, T, K_t, K_s = _problem(15, 2, 3, 6, 7, 6, 7)
    depth_s = np.random.default_rng(16).uniform(1.0, 10.0, (2, 1, 6, 7))
    grads = {}
    for dtype in DTYPES:
        xs = [t(x, dtype).requires_grad_() for x in (depth_s, depth, T)]
        out = warp_image_and_depth(t(image, dtype), *xs, t(K_t, dtype), t(K_s, dtype))
        (out.image.square().sum() + out.depth.sum()).backward()
        assert all(torch.isfinite(x.grad).all() for x in xs)
        grads[dtype] = [x.grad.double() for x in xs]
    for g32, g64 in zip(grads[torch.float32], grads[torch.float64], strict=True):
        torch.testing.assert_close(g32, g64, atol=1e-3, rtol=1e-3)


def test_warp_image_and_depth_bad_inputs_name_the_argument():
    image, d, T, K = torch.ones(2, 3, 4, 5), torch.ones(2, 1, 4, 5), torch.eye(4).repeat(2, 1, 1), torch.eye(3)
    with pytest.raises(ValueError, match="image"):
        warp_image_and_depth(torch.ones(3, 4, 5), d, d, T, K)
    with pytest.raises(ValueError, match="image: expected H_s, W_s >= 2"):
        warp_image_and_depth(torch.ones(2, 3, 1, 5), torch.ones(2, 1, 1, 5), d, T, K)
    with pytest.raises(ValueError, match="depth_source"):
        warp_image_and_depth(image, torch.ones(2, 1, 4, 6), d, T, K)
    with pytest.raises(ValueError, match="depth_source"):
        warp_image_and_depth(image, torch.ones(2, 2, 4, 5), d, T, K)
    with pytest.raises(TypeError, match="depth_source"):
        warp_image_and_depth(image, d.double(), d, T, K)
    with pytest.raises(ValueError, match="depth_target"):
        warp_image_and_depth(image, d, torch.ones(2, 2, 4, 5), T, K)
    with pytest.raises(ValueError, match="T_st"):
        warp_image_and_depth(image, d, d, T[:, :3], K)
    with pytest.raises(ValueError, match="K_target"):
        warp_image_and_depth(image, d, d, T, torch.eye(3).repeat(3, 1, 1))
    with pytest.raises(ValueError, match="padding"):
        warp_image_and_depth(image, d, d, T, K, padding="mirror")


# --------------------------------------------------------------------------------------------
# Mutation kills: the losses combine outputs, and the border is exact
# --------------------------------------------------------------------------------------------


def test_gradcheck_of_a_loss_on_every_output_at_once():
    # gradcheck differentiates one output at a time, so the hand-written backward never got
    # ∂L/∂pixels (or ∂L/∂grid) and ∂L/∂z together; a loss on both (the projected depth
    # consistency term next to the photometric one) does. Kills `a_z = a_z + g_z` ->
    # `a_z = a_z - g_z` in _WarpGeometry.backward.
    source, depth, T, K_t, K_s = _problem(17, 2, 2, 3, 4, 4, 5)
    depth_s = np.random.default_rng(18).uniform(1.0, 10.0, (2, 1, 4, 5))
    g = torch.Generator().manual_seed(19)
    w_image, w_depth, w_pixels, w_z = (
        torch.randn(shape, generator=g, dtype=torch.float64)
        for shape in ((2, 2, 3, 4), (2, 1, 3, 4), (2, 2, 3, 4), (2, 1, 3, 4))
    )
    xs = [t(x, torch.float64).requires_grad_() for x in (source, depth_s, depth, T, K_t, K_s)]

    def on_both(b: ImageDepthWarp) -> torch.Tensor:
        return ((b.image * w_image).sum() + (b.depth * w_depth).sum()
                + (b.projected_depth * w_z).sum())

    def loss(source, depth_s, depth, T, K_t, K_s):
        a = inverse_warp(source, depth, T, K_t, K_s)
        b = warp_image_and_depth(source, depth_s, depth, T, K_t, K_s)
        return ((a.image * w_image).sum() + (a.projected_depth * w_z).sum()
                + (a.pixels * w_pixels).sum() + on_both(b))

    def training(depth_s, depth, T):  # the image is data
        image, K_t, K_s = (x.detach() for x in (xs[0], xs[4], xs[5]))
        return on_both(warp_image_and_depth(image, depth_s, depth, T, K_t, K_s))

    assert torch.autograd.gradcheck(loss, tuple(xs))
    assert torch.autograd.gradcheck(training, tuple(xs[1:4]))


@pytest.mark.parametrize("axis", [0, 1])
def test_valid_border_is_the_image_edge_plus_exactly_the_slack(axis):
    # valid: p_s in [0, W_s - 1] x [0, H_s - 1] widened by the documented 1e-3 px slack, no
    # more. A sideways shift of every point by delta (x_s = x_t + fx·tx/z) puts the last (or
    # the first) column or row just inside or just outside. Kills `+ 1.0` -> `+ 1.01` in the
    # bound (0.5 % of the half-width: 0.035 px here) and _BOUNDS_SLACK 1e-3 -> 1.01e-3.
    dtype = torch.float64
    B, C, H, W = 1, 1, 6, 8
    K = torch.tensor([[50.0, 0.0, 3.5], [0.0, 50.0, 2.5], [0.0, 0.0, 1.0]], dtype=dtype)
    source = torch.rand(B, C, H, W, generator=torch.Generator().manual_seed(20), dtype=dtype)
    depth = torch.full((B, 1, H, W), 10.0, dtype=dtype)
    size = (W, H)[axis]
    for delta in (0.01, 1.005e-3, 0.995e-3, 5e-4, -5e-4, -0.995e-3, -1.005e-3, -0.01):
        T = torch.eye(4, dtype=dtype).unsqueeze(0)
        T[0, axis, 3] = delta * 10.0 / 50.0
        out = inverse_warp(source, depth, T, K)
        coord = out.pixels[0, axis]
        edge = coord.amax() if delta > 0 else coord.amin()
        torch.testing.assert_close(edge, torch.tensor(size - 1.0 + delta if delta > 0 else delta,
                                                      dtype=dtype), rtol=0, atol=1e-12)
        valid = out.valid[0, 0]
        outside = abs(delta) > 1e-3
        line = (valid[:, -1 if delta > 0 else 0] if axis == 0
                else valid[-1 if delta > 0 else 0, :])
        assert bool((~line).all() if outside else line.all()), (axis, delta)
        assert int(valid.sum()) == H * W - (((H, W)[axis]) if outside else 0), (axis, delta)


def test_valid_border_includes_a_point_exactly_at_the_slack():
    # The in-bounds test is |grid| <= 1 + scale * 1e-3, inclusive: a point exactly at -1e-3 px
    # is valid, one a hair beyond is not. (Exact in float64: K = I, depth 1, W - 1 = 4, so
    # scale = 0.5 and the first column's pixel is t_x itself.)
    dtype = torch.float64
    K = torch.eye(3, dtype=dtype)
    source = torch.rand(1, 1, 3, 5, generator=torch.Generator().manual_seed(21), dtype=dtype)
    depth = torch.ones(1, 1, 3, 5, dtype=dtype)
    bound = 0.5 * 1e-3 + 1.0
    for tx, first_column_valid in ((-(bound - 1.0) * 2, True), (-(bound - 1.0) * 2.000001, False)):
        T = torch.eye(4, dtype=dtype).unsqueeze(0)
        T[0, 0, 3] = tx
        out = inverse_warp(source, depth, T, K)
        if first_column_valid:  # the grid coordinate is the bound itself, to the last bit
            assert float(-1.0 + out.pixels[0, 0, 0, 0] * 0.5) == -bound
        assert bool(out.valid[0, 0, :, 0].all()) is first_column_valid
        assert bool(out.valid[0, 0, :, 1:].all())


def test_z_exactly_eps_at_the_principal_point_is_behind_the_camera():
    # z_s == eps is not "in front" even where the projection would land inside the image: the
    # principal point projects to itself at any depth.
    dtype = torch.float64
    K = torch.tensor([[10.0, 0.0, 2.0], [0.0, 10.0, 1.0], [0.0, 0.0, 1.0]], dtype=dtype)
    source = torch.rand(1, 1, 3, 5, generator=torch.Generator().manual_seed(22), dtype=dtype)
    depth = torch.full((1, 1, 3, 5), 2.0, dtype=dtype)
    depth[0, 0, 1, 2] = 0.25
    T = torch.eye(4, dtype=dtype).unsqueeze(0)
    out = inverse_warp(source, depth, T, K, eps=0.25)
    assert not out.valid[0, 0, 1, 2] and (out.pixels[0, :, 1, 2] == BEHIND_CAMERA).all()
    assert int(out.valid.sum()) == 14
    out = inverse_warp(source, depth, T, K, eps=0.2499)
    assert out.valid[0, 0, 1, 2] and out.pixels[0, :, 1, 2].tolist() == [2.0, 1.0]


def test_overflowing_pixels_are_clamped_to_exactly_1e8():
    # The documented clamp (float64, where 1e8 + 1 is representable): a point 1e12 m sideways.
    dtype = torch.float64
    K = torch.tensor([[10.0, 0.0, 2.0], [0.0, 10.0, 1.0], [0.0, 0.0, 1.0]], dtype=dtype)
    source = torch.rand(1, 1, 3, 5, generator=torch.Generator().manual_seed(23), dtype=dtype)
    T = torch.eye(4, dtype=dtype).unsqueeze(0)
    T[0, 0, 3], T[0, 1, 3] = 1e12, -1e12
    out = inverse_warp(source, torch.ones(1, 1, 3, 5, dtype=dtype), T, K)
    assert (out.pixels[0, 0] == 1e8).all() and (out.pixels[0, 1] == -1e8).all()
    assert not out.valid.any()


def test_an_infinite_pixel_gradient_keeps_its_sign():
    # x_s = x_t + fx t_x / d, so dx_s/dd = -fx t_x / d^2 = +1.25 here: an upstream gradient of
    # -1 gives -1.25, and one of -inf gives -inf (the backward's NaN cleanup must keep the
    # infinities as they are, not flip them).
    dtype = torch.float64
    K = torch.tensor([[10.0, 0.0, 2.0], [0.0, 10.0, 1.0], [0.0, 0.0, 1.0]], dtype=dtype)
    source = torch.rand(1, 1, 3, 5, generator=torch.Generator().manual_seed(24), dtype=dtype)
    T = torch.eye(4, dtype=dtype).unsqueeze(0)
    T[0, 0, 3] = -0.5
    for upstream, expected in ((-1.0, -1.25), (-float("inf"), -float("inf"))):
        depth = torch.full((1, 1, 3, 5), 2.0, dtype=dtype, requires_grad=True)
        out = inverse_warp(source, depth, T, K)
        g = torch.zeros_like(out.pixels)
        g[0, 0, 1, 1] = upstream
        torch.autograd.backward(out.pixels, g)
        assert depth.grad[0, 0, 1, 1].item() == expected
        assert (depth.grad[0, 0].flatten()[torch.arange(15) != 6] == 0).all()


# --------------------------------------------------------------------------------------------
# The hand-written backward against autograd's generic one
# --------------------------------------------------------------------------------------------


def _autograd_warp(source, depth_s, depth, T, K_t, K_s, padding="zeros", eps=EPS):
    """The warp's geometry as plain differentiable torch operations (autograd's generic
    backward), in the same order of operations as `geomloss.warp`: the same values bit for bit,
    gradients up to the rounding of their sums. Returns image, depth, valid, pixels, z."""
    B, _, H, W = depth.shape
    Hs, Ws = source.shape[-2:]
    M = torch.matmul(torch.matmul(K_s, T[:, :3, :3]), torch.linalg.inv(K_t))
    b = torch.matmul(K_s, T[:, :3, 3:])[..., None]
    xs = torch.arange(W, dtype=depth.dtype).view(1, 1, 1, W)
    ys = torch.arange(H, dtype=depth.dtype).view(1, 1, H, 1)
    Mc = M[..., None, None]
    q = torch.addcmul(torch.addcmul(Mc[:, :, 2], ys, Mc[:, :, 1]), xs, Mc[:, :, 0])
    h = torch.addcmul(b, q, depth)
    z = h[:, 2:]
    front = z > eps
    r = torch.where(front, z, torch.inf).reciprocal()
    pixels = torch.where(front, h[:, :2] * r, BEHIND_CAMERA)
    scale = torch.tensor([2.0 / (Ws - 1), 2.0 / (Hs - 1)], dtype=depth.dtype).view(1, 2, 1, 1)
    grid = torch.addcmul(torch.full((1, 2, 1, 1), -1.0, dtype=depth.dtype), pixels, scale)
    inside = grid.abs() <= scale * 1e-3 + 1
    valid = inside[:, :1] & inside[:, 1:]
    g = grid.permute(0, 2, 3, 1)
    image, warped_depth = (F.grid_sample(m, g, padding_mode=padding, align_corners=True)
                           for m in (source, depth_s))
    return image, warped_depth, valid, pixels, z


@pytest.mark.parametrize("dtype", DTYPES)
@pytest.mark.parametrize("shared_K", [False, True])
@pytest.mark.parametrize("max_t", [0.5, 8.0])  # 8.0: many points behind the source camera
def test_values_and_gradients_equal_autograds_generic_backward(dtype, shared_K, max_t):
    # The hand-written backward (its reductions, its 3×3 products, 1/z read as 0 behind the
    # camera) against autograd's generic one of the same forward operations: every output
    # gets a random weight, so each output's gradient path is exercised at once.
    source, depth, T, K_t, K_s = _problem(31, 3, 3, 9, 13, 9, 13, shared_K=shared_K, max_t=max_t)
    depth_s = np.random.default_rng(32).uniform(1.0, 10.0, depth.shape)
    g = torch.Generator().manual_seed(33)
    results = []
    for impl in ("geomloss", "autograd"):
        xs = [t(x, dtype).requires_grad_() for x in (depth_s, depth, T, K_t, K_s)]
        image = t(source, dtype)
        if impl == "geomloss":
            out = warp_image_and_depth(image, *xs, padding="border")
            outs = (out.image, out.depth, out.valid, out.pixels, out.projected_depth)
        else:
            outs = _autograd_warp(image, *xs, padding="border")
        if not results:
            weights = [torch.randn(o.shape, generator=g, dtype=dtype) for o in outs]
        loss = sum((o * w).sum() for o, w in zip(outs, weights, strict=True) if o.is_floating_point())
        loss.backward()
        results.append((outs, [x.grad for x in xs]))
    (new, g_new), (ref, g_ref) = results
    for a, b in zip(new, ref, strict=True):
        assert torch.equal(a, b)  # same operations: the same bits
    # float64 to 1e-12 of the largest entry, float32 to a few units in the last place of it
    rel = 1e-12 if dtype == torch.float64 else 8 * torch.finfo(dtype).eps
    for a, b in zip(g_new, g_ref, strict=True):
        assert torch.isfinite(a).all()
        torch.testing.assert_close(a, b, rtol=0, atol=rel * b.abs().max().item())
