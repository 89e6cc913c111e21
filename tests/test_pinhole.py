"""Tests for geomloss.pinhole: NumPy references, round trips, resize convention, gradients."""

from __future__ import annotations

import numpy as np
import pytest
import torch
import torch.nn.functional as F
from hypothesis import given
from hypothesis import strategies as st

from geomloss.pinhole import (
    BEHIND_CAMERA,
    backproject,
    intrinsics_3x3,
    intrinsics_from_normalized,
    pixel_grid,
    project,
    scale_intrinsics,
)
from tests.conftest import TOLERANCES
from tests.reference import monodepth2_ref as md2
from tests.reference.warp_ref import (
    BEHIND,
    backproject_ref,
    pixel_grid_ref,
    project_ref,
    scale_intrinsics_ref,
)

DTYPES = [torch.float32, torch.float64]


def random_K(rng: np.random.Generator, batch: int | None, W: int, H: int) -> np.ndarray:
    """Random upper-triangular pinhole K (small skew), (batch, 3, 3) or (3, 3) when batch=None."""
    n = 1 if batch is None else batch
    K = np.zeros((n, 3, 3))
    K[:, 0, 0] = rng.uniform(0.5, 2.0, n) * W
    K[:, 1, 1] = rng.uniform(0.5, 2.0, n) * W
    K[:, 0, 1] = rng.uniform(-0.5, 0.5, n)
    K[:, 0, 2] = rng.uniform(0.3, 0.7, n) * (W - 1)
    K[:, 1, 2] = rng.uniform(0.3, 0.7, n) * (H - 1)
    K[:, 2, 2] = 1.0
    return K[0] if batch is None else K


def t(x: np.ndarray, dtype: torch.dtype) -> torch.Tensor:
    return torch.as_tensor(np.ascontiguousarray(x), dtype=dtype)


sizes = st.tuples(st.integers(1, 3), st.integers(1, 5), st.integers(1, 6))  # (B, H, W)


@given(st.integers(1, 6), st.integers(1, 7))
def test_pixel_grid_matches_reference(H, W):
    for dtype in DTYPES:
        got = pixel_grid(H, W, dtype=dtype)
        assert got.dtype == dtype and got.shape == (3, H, W)
        np.testing.assert_array_equal(got.numpy(), pixel_grid_ref(H, W))


@pytest.mark.parametrize("dtype", DTYPES)
@given(size=sizes, shared=st.booleans(), seed=st.integers(0, 2**31 - 1))
def test_backproject_matches_reference(dtype, size, shared, seed):
    B, H, W = size
    rng = np.random.default_rng(seed)
    depth = rng.uniform(0.1, 50.0, (B, 1, H, W))
    K = random_K(rng, None if shared else B, max(W, 2), max(H, 2))
    got = backproject(t(depth, dtype), t(K, dtype))
    assert got.shape == (B, 3, H, W) and got.dtype == dtype
    torch.testing.assert_close(got, t(backproject_ref(depth, K), dtype), **TOLERANCES[dtype])


@pytest.mark.parametrize("dtype", DTYPES)
@given(size=sizes, shared=st.booleans(), seed=st.integers(0, 2**31 - 1))
def test_project_matches_reference_including_behind_camera(dtype, size, shared, seed):
    B, H, W = size
    rng = np.random.default_rng(seed)
    points = rng.uniform(-2.0, 2.0, (B, 3, H, W))
    points[:, 2] = rng.uniform(-1.0, 5.0, (B, H, W))  # many points behind the camera
    eps = 1e-3
    # Keep z away from the eps switch, where float32 and float64 may disagree on the side.
    points[:, 2] = np.where(np.abs(points[:, 2] - eps) < 1e-2, 1.0, points[:, 2])
    K = random_K(rng, None if shared else B, max(W, 2), max(H, 2))
    pix, z = project(t(points, dtype), t(K, dtype), eps=eps)
    pix_ref, z_ref = project_ref(points, K, eps)
    assert pix.shape == (B, 2, H, W) and z.shape == (B, 1, H, W)
    torch.testing.assert_close(z, t(z_ref, dtype), **TOLERANCES[dtype])
    # Near z = eps a pixel is huge; compare relative to its size.
    torch.testing.assert_close(pix, t(pix_ref, dtype), atol=1e-3, rtol=1e-4)
    behind = torch.from_numpy(points[:, 2:3] <= eps).expand(B, 2, H, W)
    assert (pix[behind] == BEHIND_CAMERA).all()
    assert torch.isfinite(pix).all()


@pytest.mark.parametrize("dtype", DTYPES)
@given(size=sizes, seed=st.integers(0, 2**31 - 1))
def test_backproject_project_round_trip(dtype, size, seed):
    B, H, W = size
    rng = np.random.default_rng(seed)
    depth = t(rng.uniform(0.1, 80.0, (B, 1, H, W)), dtype)
    K = t(random_K(rng, B, max(W, 2), max(H, 2)), dtype)
    pix, z = project(backproject(depth, K), K)
    torch.testing.assert_close(z, depth, **TOLERANCES[dtype])
    grid = pixel_grid(H, W, dtype=dtype)[:2].expand(B, 2, H, W)
    torch.testing.assert_close(pix, grid, atol=1e-3 if dtype == torch.float32 else 1e-9, rtol=0)


@pytest.mark.parametrize("dtype", DTYPES)
@given(
    batch=st.integers(0, 3),
    sx=st.floats(0.1, 4.0),
    sy=st.floats(0.1, 4.0),
    seed=st.integers(0, 2**31 - 1),
)
def test_scale_intrinsics_matches_reference(dtype, batch, sx, sy, seed):
    rng = np.random.default_rng(seed)
    K = random_K(rng, batch if batch else None, 100, 40)
    got = scale_intrinsics(t(K, dtype), sx, sy)
    torch.testing.assert_close(got, t(scale_intrinsics_ref(K, sx, sy), dtype), **TOLERANCES[dtype])
    # Tensor factors broadcast over the batch.
    if batch:
        fx = rng.uniform(0.2, 3.0, batch)
        got = scale_intrinsics(t(K, dtype), t(fx, dtype), sy)
        want = np.stack([scale_intrinsics_ref(K[n], fx[n], sy) for n in range(batch)])
        torch.testing.assert_close(got, t(want, dtype), **TOLERANCES[dtype])


def _blob_centroid(image: np.ndarray) -> tuple[float, float]:
    H, W = image.shape
    ys, xs = np.mgrid[0:H, 0:W]
    return float((image * xs).sum() / image.sum()), float((image * ys).sum() / image.sum())


# cv2's INTER_AREA upsamples nearest-like, so it is checked for downsampling only.
@pytest.mark.parametrize(
    ("factor", "method"),
    [(f, m) for f in (0.5, 0.25, 2.0) for m in ("interpolate", "cv2_linear", "cv2_area")
     if not (m == "cv2_area" and f > 1)],
)
def test_scale_intrinsics_against_an_actual_resize(factor, method):
    """Render a point's image (a wide Gaussian blob), resize it, find the blob again."""
    if method.startswith("cv2"):
        cv2 = pytest.importorskip("cv2")  # an "examples" extra (as in test_metrics_depth)

    H, W = 96, 128
    K = torch.tensor([[90.0, 0.0, 61.3], [0.0, 85.0, 49.1], [0.0, 0.0, 1.0]], dtype=torch.float64)
    X = torch.tensor([0.31, -0.17, 2.0], dtype=torch.float64).view(1, 3, 1, 1)
    px, py = project(X, K)[0].flatten().tolist()
    sigma = 6.0 if factor < 1 else 3.0
    ys, xs = np.mgrid[0:H, 0:W].astype(np.float64)
    image = np.exp(-((xs - px) ** 2 + (ys - py) ** 2) / (2 * sigma**2))
    size = (round(W * factor), round(H * factor))
    if method == "interpolate":
        resized = F.interpolate(
            torch.from_numpy(image)[None, None],
            size=size[::-1],
            mode="bilinear",
            align_corners=False,
        )[0, 0].numpy()
    elif method == "cv2_linear":
        resized = cv2.resize(image, size, interpolation=cv2.INTER_LINEAR)
    else:
        resized = cv2.resize(image, size, interpolation=cv2.INTER_AREA)
    cx, cy = _blob_centroid(resized)
    K2 = scale_intrinsics(K, size[0] / W, size[1] / H)
    qx, qy = project(X, K2)[0].flatten().tolist()
    assert abs(qx - cx) < 0.02 and abs(qy - cy) < 0.02
    # The monodepth2 convention (cx multiplied by sx) is off by (sx - 1)/2 px, visibly.
    K_naive = K.clone()
    K_naive[:2] *= torch.tensor([[size[0] / W], [size[1] / H]], dtype=torch.float64)
    nx, _ = project(X, K_naive)[0].flatten().tolist()
    assert abs(abs(nx - cx) - abs(factor - 1) / 2) < 0.02


# --------------------------------------------------------------------------------------------
# Gradients
# --------------------------------------------------------------------------------------------


def _gradcheck_points(points: torch.Tensor, K: torch.Tensor) -> None:
    points = points.detach().clone().requires_grad_()
    K = K.detach().clone().requires_grad_()
    assert torch.autograd.gradcheck(lambda X, K: project(X, K), (points, K))


def test_project_gradcheck_random_and_behind_camera():
    g = torch.Generator().manual_seed(0)
    K = torch.tensor([[50.0, 0.3, 10.0], [0.0, 40.0, 7.0], [0.0, 0.0, 1.0]], dtype=torch.float64)
    points = torch.randn(2, 3, 3, 4, generator=g, dtype=torch.float64)
    points[:, 2] = torch.rand(2, 3, 4, generator=g, dtype=torch.float64) * 4 - 1  # some behind
    eps = 1e-3
    # Around z = eps but not straddling it within gradcheck's 1e-6 step.
    points[0, 2, 0, :2] = torch.tensor([eps + 1e-4, eps - 1e-4], dtype=torch.float64)
    _gradcheck_points(points, K)
    _gradcheck_points(points, K.expand(2, 3, 3))


def test_backproject_gradcheck():
    g = torch.Generator().manual_seed(1)
    depth = (torch.rand(2, 1, 3, 4, generator=g, dtype=torch.float64) + 0.5).requires_grad_()
    K = torch.tensor([[50.0, 0.3, 10.0], [0.0, 40.0, 7.0], [0.0, 0.0, 1.0]], dtype=torch.float64)
    K = K.expand(2, 3, 3).clone().requires_grad_()
    assert torch.autograd.gradcheck(backproject, (depth, K))


@pytest.mark.parametrize("dtype", DTYPES)
def test_project_gradients_finite_at_and_behind_eps(dtype):
    eps = 0.5  # exactly representable, so z == eps is hit exactly
    z = torch.tensor([eps, 0.0, -1.0, eps + 1e-6, 2.0], dtype=dtype)
    points = torch.stack((torch.ones_like(z), -torch.ones_like(z), z)).view(1, 3, 1, 5)
    points.requires_grad_()
    K = torch.eye(3, dtype=dtype)
    pix, zz = project(points, K, eps=eps)
    assert (pix[0, :, 0, :3] == BEHIND_CAMERA).all()  # z <= eps: never projected
    (pix.square().sum() + zz.sum()).backward()
    assert torch.isfinite(points.grad).all()
    assert (points.grad[0, :2, 0, :3] == 0).all()


def test_project_default_eps_is_1e_3():
    # By default a point is projected when z > 1e-3 (1 mm): z = 1.005e-3 is, 1e-3 is not
    # (kills 1e-3 -> 1.01e-3 in the default).
    z = torch.tensor([1.005e-3, 1e-3], dtype=torch.float64)
    points = torch.stack((torch.zeros_like(z), torch.zeros_like(z), z)).view(1, 3, 1, 2)
    pix, _ = project(points, torch.eye(3, dtype=torch.float64))
    assert (pix[0, :, 0, 0] == 0).all() and (pix[0, :, 0, 1] == BEHIND_CAMERA).all()


# --------------------------------------------------------------------------------------------
# Bad input
# --------------------------------------------------------------------------------------------


def test_bad_inputs_name_the_argument():
    depth = torch.ones(2, 1, 3, 4)
    K = torch.eye(3)
    with pytest.raises(ValueError, match="depth"):
        backproject(torch.ones(2, 2, 3, 4), K)
    with pytest.raises(ValueError, match=r"K: expected shape \(2, 3, 3\)"):
        backproject(depth, torch.eye(3).expand(3, 3, 3))
    with pytest.raises(ValueError, match="K"):
        backproject(depth, torch.ones(3, 4))
    with pytest.raises(TypeError, match="K"):
        backproject(depth, torch.eye(3, dtype=torch.float64))
    with pytest.raises(TypeError, match="depth"):
        backproject(depth.long(), K)
    with pytest.raises(ValueError, match="points"):
        project(torch.ones(2, 4, 3, 4), K)
    with pytest.raises(TypeError, match="K"):
        project(torch.ones(2, 3, 3, 4), torch.eye(3, dtype=torch.float64))
    with pytest.raises(TypeError, match="eps"):
        project(torch.ones(2, 3, 3, 4), K, eps="small")
    with pytest.raises(ValueError, match="K"):
        scale_intrinsics(torch.ones(3, 2), 0.5, 0.5)
    with pytest.raises(ValueError, match="sx"):
        scale_intrinsics(K, -0.5, 0.5)
    with pytest.raises(TypeError, match="sy"):
        scale_intrinsics(K, 0.5, "half")
    with pytest.raises(ValueError, match="height"):
        pixel_grid(0, 3)
    with pytest.raises(TypeError, match="dtype"):
        pixel_grid(2, 3, dtype=torch.int64)


def test_behind_constant_is_the_documented_one():
    assert BEHIND_CAMERA == BEHIND == -1.0e4


# ----------------------------------------------------------------------------- hostile input
def test_singular_or_nonpositive_K_on_cpu_is_a_value_error():
    depth = torch.full((1, 1, 3, 4), 2.0, dtype=torch.float64)
    K = torch.tensor([[50.0, 0.0, 1.5], [0.0, 40.0, 1.0], [0.0, 0.0, 1.0]], dtype=torch.float64)
    no_fy = K.clone()
    no_fy[1, 1] = 0.0
    rank2 = K.clone()
    rank2[2] = K[0] / 50.0
    for bad in (torch.zeros(3, 3, dtype=torch.float64), no_fy, rank2, -K, K * float("inf")):
        with pytest.raises(ValueError, match="K"):
            backproject(depth, bad)
        with pytest.raises(ValueError, match="K"):
            project(backproject(depth, K), bad[None])


@pytest.mark.parametrize("half", [torch.float16, torch.bfloat16], ids=["float16", "bfloat16"])
def test_backproject_half_precision(half):
    depth = torch.full((2, 1, 3, 4), 2.0)
    K = torch.tensor([[50.0, 0.0, 1.5], [0.0, 40.0, 1.0], [0.0, 0.0, 1.0]])
    X = backproject(depth.to(half), K.to(half))
    assert X.dtype == half
    torch.testing.assert_close(X.float(), backproject(depth, K), rtol=1e-2, atol=1e-3)
    pixels, z = project(X, K.to(half))
    assert pixels.dtype == half and torch.isfinite(pixels).all()


def test_empty_batch_gives_empty_results():
    K = torch.tensor([[50.0, 0.0, 1.5], [0.0, 40.0, 1.0], [0.0, 0.0, 1.0]])
    X = backproject(torch.ones(0, 1, 3, 4), K)
    assert X.shape == (0, 3, 3, 4)
    pixels, z = project(X, K)
    assert pixels.shape == (0, 2, 3, 4) and z.shape == (0, 1, 3, 4)
    assert scale_intrinsics(K[None][:0], 0.5, 0.5).shape == (0, 3, 3)
    with pytest.raises(TypeError, match="K"):
        backproject(torch.ones(1, 1, 3, 4), K.numpy())


# --------------------------------------------------------------------------------------------
# Intrinsics conversions (monodepth2's normalised and 4x4 K)
# --------------------------------------------------------------------------------------------


@pytest.mark.parametrize("dtype", DTYPES)
@given(
    batch=st.sampled_from([None, 1, 3]),
    four=st.booleans(),
    H=st.integers(1, 400),
    W=st.integers(1, 1300),
    scale=st.integers(0, 3),
    seed=st.integers(0, 2**31 - 1),
)
def test_intrinsics_from_normalized_matches_monodepth2(dtype, batch, four, H, W, scale, seed):
    """Equal to monodepth2's per-scale K (K[0, :] *= W // 2**s; K[1, :] *= H // 2**s)."""
    rng = np.random.default_rng(seed)
    h, w = max(H // 2**scale, 1), max(W // 2**scale, 1)
    K = random_K(rng, batch, 2, 2)  # normalised: focal lengths ~1-4, centres ~0.3-0.7
    K4 = np.zeros(K.shape[:-2] + (4, 4))
    K4[..., :3, :3] = K
    K4[..., 3, 3] = 1.0
    want = np.stack([md2.scaled_K(k, w, h) for k in K4.reshape(-1, 4, 4)]).reshape(K4.shape)
    got = intrinsics_from_normalized(t(K4 if four else K, dtype), h, w)
    assert got.shape == K.shape and got.dtype == dtype
    np.testing.assert_allclose(got.double().numpy(), want[..., :3, :3], **TOLERANCES[dtype])
    # The 4x4 pixel K monodepth2 then builds has the same 3x3 block.
    np.testing.assert_allclose(intrinsics_3x3(t(want, dtype)).double().numpy(), want[..., :3, :3],
                               **TOLERANCES[dtype])


def test_monodepth2_kitti_K_through_backproject():
    """monodepth2's KITTI K at 640x192, as pixels: back-projection of the principal point."""
    K = intrinsics_from_normalized(torch.as_tensor(md2.KITTI_K), 192, 640)
    torch.testing.assert_close(
        K, torch.tensor([[371.2, 0, 320], [0, 368.64, 96], [0, 0, 1]], dtype=torch.float64)
    )
    X = backproject(torch.full((1, 1, 192, 640), 2.0, dtype=torch.float64), K)
    torch.testing.assert_close(X[0, :, 96, 320], torch.tensor([0.0, 0.0, 2.0], dtype=torch.float64))


@pytest.mark.parametrize("dtype", DTYPES)
@given(batch=st.sampled_from([None, 2]), rows=st.sampled_from([3, 4]), seed=st.integers(0, 2**31 - 1))
def test_intrinsics_3x3_of_4x4_and_3x4(dtype, batch, rows, seed):
    rng = np.random.default_rng(seed)
    K = random_K(rng, batch, 640, 192)
    P = rng.normal(size=K.shape[:-2] + (rows, 4))  # 3x4: KITTI P_rect with a baseline column
    P[..., :3, :3] = K
    got = intrinsics_3x3(t(P, dtype))
    assert got.shape == K.shape and got.is_contiguous()
    np.testing.assert_array_equal(got.double().numpy(), t(K, dtype).double().numpy())
    K3 = t(K, dtype)
    copy = intrinsics_3x3(K3)
    torch.testing.assert_close(copy, K3, rtol=0, atol=0)
    assert copy.data_ptr() != K3.data_ptr()  # a new tensor, never a view of the input


def test_intrinsics_conversions_gradcheck():
    K = torch.as_tensor(md2.KITTI_K).clone().requires_grad_()
    assert torch.autograd.gradcheck(lambda k: intrinsics_from_normalized(k, 192, 640), (K,))
    P = torch.as_tensor(md2.scaled_K(md2.KITTI_K, 640, 192)).expand(2, 4, 4).clone().requires_grad_()
    assert torch.autograd.gradcheck(intrinsics_3x3, (P,))
    K32 = torch.as_tensor(md2.KITTI_K, dtype=torch.float32).requires_grad_()
    (g,) = torch.autograd.grad(intrinsics_from_normalized(K32, 192, 640).sum(), K32)
    want = np.zeros((4, 4))
    want[0, :3], want[1, :3], want[2, :3] = 640.0, 192.0, 1.0
    np.testing.assert_array_equal(g.numpy(), want)


def test_intrinsics_conversions_bad_inputs():
    K = torch.as_tensor(md2.KITTI_K, dtype=torch.float32)
    with pytest.raises(ValueError, match=r"K_normalized: expected shape \(\.\.\., 3, 3\) or"):
        intrinsics_from_normalized(K[:3], 192, 640)
    with pytest.raises(ValueError, match="K_normalized: expected shape"):
        intrinsics_from_normalized(torch.ones(4), 192, 640)
    with pytest.raises(TypeError, match="K_normalized"):
        intrinsics_from_normalized(K.long(), 192, 640)
    with pytest.raises(TypeError, match="K_normalized"):
        intrinsics_from_normalized(md2.KITTI_K, 192, 640)
    with pytest.raises(ValueError, match="height"):
        intrinsics_from_normalized(K, 0, 640)
    with pytest.raises(ValueError, match="width"):
        intrinsics_from_normalized(K, 192, float("nan"))
    with pytest.raises(TypeError, match="width"):
        intrinsics_from_normalized(K, 192, "640")
    with pytest.raises(TypeError, match="height"):
        intrinsics_from_normalized(K, True, 640)
    with pytest.raises(ValueError, match="K_normalized: expected positive focal"):
        intrinsics_from_normalized(-K, 192, 640)
    with pytest.raises(ValueError, match=r"K: expected shape \(\.\.\., 4, 4\), \(\.\.\., 3, 4\)"):
        intrinsics_3x3(torch.ones(4, 3))
    with pytest.raises(TypeError, match="K"):
        intrinsics_3x3(torch.eye(4, dtype=torch.int64))
    with pytest.raises(ValueError, match="K: expected invertible"):
        intrinsics_3x3(torch.tensor([[1.0, 0, 0, 0], [0, 1, 0, 0], [0, 0, 0, 0], [0, 0, 0, 1]]))


# The accept / refuse borders of the Python-number arguments: a scale factor must be > 0 (0
# and NaN refused, the smallest positive float accepted), a grid size >= 1. Kills
# `not value > 0` -> `>=` in scale_intrinsics and `value < 1` -> `< 0` / `< 2` in pixel_grid.
def test_scale_factor_and_grid_size_borders():
    K = torch.tensor([[50.0, 0.0, 20.0], [0.0, 40.0, 10.0], [0.0, 0.0, 1.0]], dtype=torch.float64)
    for bad in (0.0, 0, -0.0, float("nan")):
        with pytest.raises(ValueError, match="^sx: expected a positive value"):
            scale_intrinsics(K, bad, 1.0)
        with pytest.raises(ValueError, match="^sy: expected a positive value"):
            scale_intrinsics(K, 1.0, bad)
    tiny = scale_intrinsics(K, 5e-324, 1.0)
    assert tiny[0, 0].item() == 5e-324 * 50.0 and tiny[1, 1].item() == 40.0
    with pytest.raises(ValueError, match=r"^width: expected a positive int, got 0$"):
        pixel_grid(2, 0)
    assert pixel_grid(1, 1).tolist() == [[[0.0]], [[0.0]], [[1.0]]]
    # a bool is not a size even though it is an int (kills `or` -> `and` in the check)
    with pytest.raises(ValueError, match=r"^height: expected a positive int, got True$"):
        pixel_grid(True, 3)
    with pytest.raises(ValueError, match=r"^width: expected a positive int, got 2.0$"):
        pixel_grid(2, 2.0)  # type: ignore[arg-type]
