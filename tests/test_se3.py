"""Tests of geomloss.se3 against the NumPy reference (tests/reference/se3_ref.py) and SciPy.

Random data is drawn from a NumPy generator seeded by hypothesis (cheap examples, reproducible
failures); hypothesis also draws the batch shape and the angle regime (generic, tiny, near pi,
exactly pi).
"""

from __future__ import annotations

import math
import os
from fractions import Fraction

import numpy as np
import pytest
import torch
from hypothesis import given
from hypothesis import strategies as st
from scipy.spatial.transform import Rotation
from torch.autograd import gradcheck

from geomloss import se3
from tests.reference import monodepth2_ref as md2
from tests.reference import se3_ref as ref

DTYPES = [torch.float32, torch.float64]
TOL = {torch.float32: {"atol": 1e-4, "rtol": 1e-4}, torch.float64: {"atol": 1e-10, "rtol": 1e-10}}
PI = math.pi

seeds = st.integers(0, 2**32 - 1)
shapes = st.sampled_from([(), (1,), (5,), (2, 3)])
regimes = st.sampled_from(["generic", "tiny", "near_pi", "pi", "mixed"])


def _angles(rng: np.random.Generator, shape: tuple[int, ...], regime: str) -> np.ndarray:
    n = int(np.prod(shape)) if shape else 1
    if regime == "generic":
        a = rng.uniform(0.0, PI - 1e-2, n)
    elif regime == "tiny":
        a = 10.0 ** rng.uniform(-9, -1, n)
    elif regime == "near_pi":
        a = PI - 10.0 ** rng.uniform(-7, -2, n)
    elif regime == "pi":
        a = np.full(n, PI)
    else:
        special = np.array([0.0, 1e-8, 1e-4, 0.5, 2.0, PI - 1e-6, PI])
        a = np.where(rng.random(n) < 0.5, rng.choice(special, n), rng.uniform(0, PI, n))
    return a.reshape(shape)


def _omega(rng: np.random.Generator, shape: tuple[int, ...], regime: str) -> np.ndarray:
    axis = rng.normal(size=shape + (3,))
    axis /= np.linalg.norm(axis, axis=-1, keepdims=True)
    return axis * _angles(rng, shape, regime)[..., None]


def _xi(rng: np.random.Generator, shape: tuple[int, ...], regime: str) -> np.ndarray:
    return np.concatenate([rng.normal(size=shape + (3,)) * 2.0, _omega(rng, shape, regime)], -1)


def _t(x: np.ndarray, dtype: torch.dtype) -> torch.Tensor:
    return torch.as_tensor(np.asarray(x), dtype=dtype)


def _np(x: torch.Tensor) -> np.ndarray:
    return x.detach().to(torch.float64).numpy()


def _assert_close(got: torch.Tensor, want: np.ndarray, dtype: torch.dtype, scale: float = 1.0):
    tol = TOL[dtype]
    np.testing.assert_allclose(_np(got), want, atol=tol["atol"] * scale, rtol=tol["rtol"] * scale)


def _assert_log_close(got: torch.Tensor, want: np.ndarray, dtype: torch.dtype, scale: float = 1.0):
    """Axis-angle comparison that accepts -omega where |omega| is within rounding of pi.

    At exactly pi both +pi n and -pi n are logarithms; a rounding of R may also turn an angle of
    pi - e (e ~ eps) into one seen about the opposite axis, which is -omega up to O(e).
    """
    g = _np(got).reshape(-1, 3)
    w = want.reshape(-1, 3)
    near = np.linalg.norm(w, axis=-1) > PI - (1e-3 if dtype == torch.float32 else 1e-9)
    g = np.where(near[:, None] & (np.sum(g * w, -1, keepdims=True) < 0), -g, g)
    tol = TOL[dtype]
    np.testing.assert_allclose(g, w, atol=tol["atol"] * scale, rtol=tol["rtol"] * scale)


# --------------------------------------------------------------------------------------------
# Reference sanity: the NumPy reference against SciPy / expm (so that both oracles are trusted)
# --------------------------------------------------------------------------------------------


@given(seed=seeds, shape=shapes, regime=regimes)
def test_reference_matches_scipy(seed, shape, regime):
    rng = np.random.default_rng(seed)
    w = _omega(rng, shape, regime).reshape(-1, 3)
    R = ref.so3_exp_ref(w)
    np.testing.assert_allclose(R, Rotation.from_rotvec(w).as_matrix(), atol=1e-12)
    w_back = ref.so3_log_ref(R)
    np.testing.assert_allclose(
        ref.so3_exp_ref(w_back), Rotation.from_rotvec(w).as_matrix(), atol=1e-12
    )


# --------------------------------------------------------------------------------------------
# so3_exp / so3_log
# --------------------------------------------------------------------------------------------


@pytest.mark.parametrize("dtype", DTYPES)
@given(seed=seeds, shape=shapes, regime=regimes)
def test_so3_exp_matches_reference(dtype, seed, shape, regime):
    rng = np.random.default_rng(seed)
    w = _t(_omega(rng, shape, regime), dtype)
    R = se3.so3_exp(w)
    assert R.shape == shape + (3, 3) and R.dtype == dtype
    _assert_close(R, ref.so3_exp_ref(_np(w)), dtype)
    # Second, independent oracle.
    _assert_close(
        R.reshape(-1, 3, 3), Rotation.from_rotvec(_np(w).reshape(-1, 3)).as_matrix(), dtype
    )


@pytest.mark.parametrize("dtype", DTYPES)
@given(seed=seeds, shape=shapes, regime=regimes)
def test_so3_log_matches_reference(dtype, seed, shape, regime):
    rng = np.random.default_rng(seed)
    R = _t(ref.so3_exp_ref(_omega(rng, shape, regime)), dtype)
    w = se3.so3_log(R)
    assert w.shape == shape + (3,) and w.dtype == dtype
    Rn = _np(R)
    _assert_log_close(w, ref.so3_log_ref(Rn), dtype)
    # SciPy needs exact rotations: re-orthonormalise the (float32-rounded) input for it.
    u, _, vt = np.linalg.svd(Rn.reshape(-1, 3, 3))
    _assert_log_close(w.reshape(-1, 3), Rotation.from_matrix(u @ vt).as_rotvec(), dtype, scale=10.0)


@pytest.mark.parametrize("dtype", DTYPES)
@given(seed=seeds, shape=shapes, regime=regimes)
def test_so3_properties(dtype, seed, shape, regime):
    rng = np.random.default_rng(seed)
    w = _t(_omega(rng, shape, regime), dtype)
    R = se3.so3_exp(w)
    eye = torch.eye(3, dtype=dtype).expand_as(R)
    tol = TOL[dtype]
    torch.testing.assert_close(R @ R.transpose(-1, -2), eye, **tol)
    torch.testing.assert_close(torch.linalg.det(R), torch.ones(shape, dtype=dtype), **tol)
    # log o exp is the identity on the principal range (up to the sign ambiguity at pi) ...
    w_back = se3.so3_log(R)
    _assert_log_close(w_back, _np(w), dtype)
    assert bool((w_back.norm(dim=-1) <= PI + 1e-6).all())
    # ... and exp o log is the identity on SO(3) (at pi as well).
    torch.testing.assert_close(se3.so3_exp(w_back), R, **tol)


def test_so3_known_values():
    R = se3.so3_exp(torch.tensor([0.0, 0.0, PI / 2], dtype=torch.float64))
    want = torch.tensor([[0.0, -1.0, 0.0], [1.0, 0.0, 0.0], [0.0, 0.0, 1.0]], dtype=torch.float64)
    torch.testing.assert_close(R, want)
    # The identity maps exactly.
    assert torch.equal(se3.so3_exp(torch.zeros(3)), torch.eye(3))
    assert torch.equal(se3.so3_log(torch.eye(3)), torch.zeros(3))


# --------------------------------------------------------------------------------------------
# Gradients at the singular points
# --------------------------------------------------------------------------------------------

AXIS = np.array([1.0, 2.0, -3.0]) / np.sqrt(14.0)
SPECIAL = {
    "identity": 0.0,
    "1e-8": 1e-8,
    "1e-4": 1e-4,
    "random": 1.234,
    "pi-1e-6": PI - 1e-6,
    "pi": PI,
}


def _special_omega(name: str, dtype: torch.dtype = torch.float64) -> torch.Tensor:
    if name == "random":
        w = np.random.default_rng(7).normal(size=(3, 3))
        return _t(w, dtype)
    return _t(AXIS * SPECIAL[name], dtype)


def _special_xi(name: str, dtype: torch.dtype = torch.float64) -> torch.Tensor:
    rho = np.random.default_rng(3).normal(size=(_special_omega(name).shape[:-1]) + (3,))
    return torch.cat([_t(rho, dtype), _special_omega(name, dtype)], -1)


@pytest.mark.parametrize("name", list(SPECIAL))
def test_so3_exp_gradcheck(name):
    w = _special_omega(name).requires_grad_()
    assert gradcheck(se3.so3_exp, (w,))


@pytest.mark.parametrize("name", list(SPECIAL))
def test_so3_log_gradcheck(name):
    """gradcheck of so3_log at R = so3_exp(omega) for each singular omega.

    At exactly pi the logarithm is discontinuous: +pi n and -pi n are both logarithms and any
    perturbation of R that adds a skew part picks one of them by its sign, so no derivative
    exists there and gradcheck (central differences) must fail for any implementation. At pi we
    therefore check (a) the derivative of exp(log(R)), which is smooth through pi and exercises
    the pi branch's backward, and (b) that so3_log's own gradient is finite (the double-where
    keeps atan2 and the axis normalisation away from 0/0). One step before pi (pi - 1e-6) the
    map is smooth and so3_log itself passes gradcheck.
    """
    R = se3.so3_exp(_special_omega(name)).detach().requires_grad_()
    if name == "pi":
        assert gradcheck(lambda R: se3.so3_exp(se3.so3_log(R)), (R,))
        (g,) = torch.autograd.grad(se3.so3_log(R).sum(), R)
        assert torch.isfinite(g).all()
    else:
        assert gradcheck(se3.so3_log, (R,))


@pytest.mark.parametrize("name", list(SPECIAL))
def test_so3_float32_gradients_finite(name):
    w = _special_omega(name, torch.float32).requires_grad_()
    R = se3.so3_exp(w)
    (gw,) = torch.autograd.grad((R * torch.arange(9.0).reshape(3, 3)).sum(), w)
    assert torch.isfinite(gw).all()
    R = R.detach().requires_grad_()
    (gR,) = torch.autograd.grad(se3.so3_log(R).sum(), R)
    assert torch.isfinite(gR).all()


# --------------------------------------------------------------------------------------------
# Bad inputs
# --------------------------------------------------------------------------------------------


def test_so3_bad_inputs():
    with pytest.raises(ValueError, match=r"omega: expected shape \(\.\.\., 3\), got \(4, 2\)"):
        se3.so3_exp(torch.zeros(4, 2))
    with pytest.raises(TypeError, match="omega"):
        se3.so3_exp(torch.zeros(3, dtype=torch.int64))
    with pytest.raises(ValueError, match=r"R: expected shape \(\.\.\., 3, 3\), got \(3, 4\)"):
        se3.so3_log(torch.zeros(3, 4))
    with pytest.raises(TypeError, match="R"):
        se3.so3_log(np.eye(3))


# --------------------------------------------------------------------------------------------
# se3_exp / se3_log
# --------------------------------------------------------------------------------------------


def _twist(xi: np.ndarray) -> np.ndarray:
    M = np.zeros((4, 4))
    M[:3, :3] = ref.hat1(xi[3:])
    M[:3, 3] = xi[:3]
    return M


@given(seed=seeds, regime=regimes)
def test_se3_reference_matches_expm(seed, regime):
    from scipy.linalg import expm

    rng = np.random.default_rng(seed)
    xi = _xi(rng, (4,), regime)
    want = np.stack([expm(_twist(x)) for x in xi])
    np.testing.assert_allclose(ref.se3_exp_ref(xi), want, atol=1e-11)


@pytest.mark.parametrize("dtype", DTYPES)
@given(seed=seeds, shape=shapes, regime=regimes)
def test_se3_exp_matches_reference(dtype, seed, shape, regime):
    rng = np.random.default_rng(seed)
    xi = _t(_xi(rng, shape, regime), dtype)
    T = se3.se3_exp(xi)
    assert T.shape == shape + (4, 4) and T.dtype == dtype
    _assert_close(T, ref.se3_exp_ref(_np(xi)), dtype)


def _assert_se3_log_close(got: torch.Tensor, T: np.ndarray, dtype: torch.dtype):
    """se3_log vs the reference; at pi the other log (-omega, V(-omega)^-1 t) is accepted."""
    want = ref.se3_log_ref(T).reshape(-1, 6)
    g = _np(got).reshape(-1, 6)
    Tf = T.reshape(-1, 4, 4)
    near = np.linalg.norm(want[:, 3:], axis=-1) > PI - (1e-3 if dtype == torch.float32 else 1e-9)
    for i in np.flatnonzero(near & (np.sum(g[:, 3:] * want[:, 3:], -1) < 0)):
        w = -want[i, 3:]
        want[i] = np.concatenate([np.linalg.solve(ref._V1(w), Tf[i, :3, 3]), w])
    tol = TOL[dtype]
    # float32 near pi: rho = V^-1 t inherits omega's O(eps / sin theta) rounding; allow 10x.
    np.testing.assert_allclose(g, want, atol=tol["atol"] * 10, rtol=tol["rtol"] * 10)


@pytest.mark.parametrize("dtype", DTYPES)
@given(seed=seeds, shape=shapes, regime=regimes)
def test_se3_log_matches_reference(dtype, seed, shape, regime):
    rng = np.random.default_rng(seed)
    T = _t(ref.se3_exp_ref(_xi(rng, shape, regime)), dtype)
    xi = se3.se3_log(T)
    assert xi.shape == shape + (6,) and xi.dtype == dtype
    _assert_se3_log_close(xi, _np(T), dtype)


@pytest.mark.parametrize("dtype", DTYPES)
@given(seed=seeds, shape=shapes, regime=regimes)
def test_se3_properties(dtype, seed, shape, regime):
    rng = np.random.default_rng(seed)
    tol = TOL[dtype]
    xi = _t(_xi(rng, shape, regime), dtype)
    T = se3.se3_exp(xi)
    # exp o log = id on SE(3) (including pi, where log picks one of two tangents).
    torch.testing.assert_close(se3.se3_exp(se3.se3_log(T)), T, atol=10 * tol["atol"], rtol=0)
    # log o exp = id on the principal range (regimes below pi).
    if regime in ("generic", "tiny"):
        torch.testing.assert_close(se3.se3_log(T), xi, atol=10 * tol["atol"], rtol=0)
    # Rotation block is orthonormal with det 1; the last row is exact.
    R = T[..., :3, :3]
    torch.testing.assert_close(
        R @ R.transpose(-1, -2), torch.eye(3, dtype=dtype).expand_as(R), **tol
    )
    torch.testing.assert_close(torch.linalg.det(R), torch.ones(shape, dtype=dtype), **tol)
    assert torch.equal(
        T[..., 3, :], torch.tensor([0.0, 0.0, 0.0, 1.0], dtype=dtype).expand(shape + (4,))
    )
    # Inverse: T T^-1 = I, and it matches a general matrix inverse and the reference.
    Ti = se3.se3_inverse(T)
    torch.testing.assert_close(T @ Ti, torch.eye(4, dtype=dtype).expand_as(T), **tol)
    torch.testing.assert_close(Ti, torch.linalg.inv(T), atol=10 * tol["atol"], rtol=0)
    _assert_close(Ti, ref.se3_inverse_ref(_np(T)), dtype, scale=10.0)
    # Associativity of composition, and transform_points is a group action.
    T2 = se3.se3_exp(_t(_xi(rng, shape, "generic"), dtype))
    T3 = se3.se3_exp(_t(_xi(rng, shape, "mixed"), dtype))
    torch.testing.assert_close((T @ T2) @ T3, T @ (T2 @ T3), atol=10 * tol["atol"], rtol=0)
    X = _t(rng.normal(size=shape + (7, 3)), dtype)
    torch.testing.assert_close(
        se3.transform_points(T @ T2, X),
        se3.transform_points(T, se3.transform_points(T2, X)),
        atol=10 * tol["atol"],
        rtol=0,
    )


@pytest.mark.parametrize("dtype", DTYPES)
def test_se3_exp_float32_translation_at_tiny_angles(dtype):
    """The translation V rho stays accurate at tiny angles (vs the float64 reference).

    A naive B = (1 - cos t) / t**2 in float32 is 0 at t = 1e-4 and off by ~10 % at t = 1e-3
    (cancellation), an error of ~t |rho| / 2 in t; checked below to make sure this test would
    catch it.
    """
    rng = np.random.default_rng(0)
    angles = np.logspace(-8, -1, 29)
    axis = rng.normal(size=(29, 3))
    axis /= np.linalg.norm(axis, axis=-1, keepdims=True)
    rho = rng.normal(size=(29, 3)) * 5.0
    xi = _t(np.concatenate([rho, axis * angles[:, None]], -1), dtype)
    want = ref.se3_exp_ref(_np(xi))[:, :3, 3]
    got = _np(se3.se3_exp(xi)[:, :3, 3])
    scale = np.linalg.norm(_np(xi[:, :3]), axis=-1, keepdims=True)
    eps = torch.finfo(dtype).eps
    err = np.abs(got - want).max(-1, keepdims=True)
    np.testing.assert_array_less(err, 4 * eps * scale)
    if dtype == torch.float32:
        w = xi[:, 3:]
        th = w.norm(dim=-1, keepdim=True)
        naive_b = (1 - th.cos()) / th**2
        naive = xi[:, :3] + naive_b * torch.linalg.cross(w, xi[:, :3], dim=-1)
        assert np.abs(_np(naive) - want).max() > 100 * 4 * eps * scale.max()


# --------------------------------------------------------------------------------------------
# transform_points, Euler angles, pose vectors, triplet chaining
# --------------------------------------------------------------------------------------------

BROADCAST = [
    ((), (5, 3)),
    ((4,), (4, 6, 3)),
    ((2, 1), (3, 2, 3)),
    ((3,), (1, 3)),
    ((2, 3), (2, 3, 1, 3)),
]


@pytest.mark.parametrize("dtype", DTYPES)
@pytest.mark.parametrize("shapes_", BROADCAST, ids=str)
@given(seed=seeds)
def test_transform_points_matches_reference(dtype, shapes_, seed):
    t_batch, x_shape = shapes_
    rng = np.random.default_rng(seed)
    T = _t(ref.se3_exp_ref(_xi(rng, t_batch, "mixed")), dtype)
    X = _t(rng.normal(size=x_shape) * 3, dtype)
    got = se3.transform_points(T, X)
    want = ref.transform_points_ref(_np(T), _np(X))
    assert got.shape == want.shape
    _assert_close(got, want, dtype, scale=10.0)


def _euler_angles(rng: np.random.Generator, shape: tuple[int, ...]) -> np.ndarray:
    a = rng.uniform(-PI, PI, size=shape + (3,))
    a[..., 1] /= 2  # ry in [-pi/2, pi/2]: the principal range of the decomposition
    return a


@pytest.mark.parametrize("dtype", DTYPES)
@given(seed=seeds, shape=shapes)
def test_euler_to_matrix_matches_reference(dtype, seed, shape):
    rng = np.random.default_rng(seed)
    a = _t(rng.uniform(-2 * PI, 2 * PI, size=shape + (3,)), dtype)
    R = se3.euler_to_matrix(a)
    assert R.shape == shape + (3, 3)
    _assert_close(R, ref.euler_to_matrix_ref(_np(a)), dtype)
    scipy_R = Rotation.from_euler("XYZ", _np(a).reshape(-1, 3)).as_matrix()
    _assert_close(R.reshape(-1, 3, 3), scipy_R, dtype)
    # z is applied first: R = Rx Ry Rz, each elementary factor from the function itself.
    z = torch.zeros_like(a[..., 0])
    Rx = se3.euler_to_matrix(torch.stack([a[..., 0], z, z], -1))
    Ry = se3.euler_to_matrix(torch.stack([z, a[..., 1], z], -1))
    Rz = se3.euler_to_matrix(torch.stack([z, z, a[..., 2]], -1))
    torch.testing.assert_close(R, Rx @ Ry @ Rz, **TOL[dtype])


@pytest.mark.parametrize("dtype", DTYPES)
@pytest.mark.parametrize("rotation", ["axis_angle", "euler"])
@given(seed=seeds, shape=shapes)
def test_pose_vec_round_trip(dtype, rotation, seed, shape):
    rng = np.random.default_rng(seed)
    if rotation == "euler":
        r = _euler_angles(rng, shape)
    else:
        r = _omega(rng, shape, "generic")
    vec = _t(np.concatenate([rng.normal(size=shape + (3,)), r], -1), dtype)
    T = se3.pose_vec_to_matrix(vec, rotation=rotation)
    assert T.shape == shape + (4, 4)
    _assert_close(T, ref.pose_vec_to_matrix_ref(_np(vec), rotation), dtype)
    # The translation is used as is (SfMLearner), not V rho.
    assert torch.equal(T[..., :3, 3], vec[..., :3])
    back = se3.matrix_to_pose_vec(T, rotation=rotation)
    _assert_close(back, ref.matrix_to_pose_vec_ref(_np(T), rotation), dtype, scale=10.0)
    torch.testing.assert_close(back, vec, atol=10 * TOL[dtype]["atol"], rtol=0)
    if rotation == "euler":
        scipy_a = Rotation.from_matrix(_np(T[..., :3, :3]).reshape(-1, 3, 3)).as_euler("XYZ")
        _assert_close(back[..., 3:].reshape(-1, 3), scipy_a, dtype, scale=10.0)


@pytest.mark.parametrize("dtype", DTYPES)
def test_matrix_to_euler_gimbal_lock(dtype):
    # ry = +-pi/2: only rx +- rz is determined; the decomposition must reproduce R and stay finite.
    a = _t([[0.3, PI / 2, -0.4], [-1.0, -PI / 2, 2.0], [0.0, PI / 2, 0.0]], dtype)
    T = se3.pose_vec_to_matrix(torch.cat([torch.zeros_like(a), a], -1), rotation="euler")
    T = T.detach().requires_grad_()
    back = se3.matrix_to_pose_vec(T, rotation="euler")
    torch.testing.assert_close(
        se3.euler_to_matrix(back[..., 3:]), T[..., :3, :3], atol=10 * TOL[dtype]["atol"], rtol=0
    )
    (g,) = torch.autograd.grad(back.sum(), T)
    assert torch.isfinite(g).all()


def test_matrix_to_euler_locks_below_rounding():
    # cy within R's rounding (here 3e-17 of noise on the entries cy scales): only rx +- rz is
    # defined, and reading rx from (-R12, R22), which are noise, would not reproduce R (kills
    # eps**2 -> eps**3 in the lock threshold)
    R = se3.euler_to_matrix(_t([[0.3, PI / 2, -0.4], [-1.0, -PI / 2, 2.0]], torch.float64))
    noisy = R.clone()
    for i, j, e in ((0, 0, 3e-17), (0, 1, -2e-17), (1, 2, 3e-17), (2, 2, -3e-17)):
        noisy[:, i, j] = e
    back = se3._matrix_to_euler(noisy)
    assert (se3.euler_to_matrix(back) - noisy).abs().max().item() < 1e-14


@pytest.mark.parametrize("delta", [1e-8, 1e-10])
def test_matrix_to_euler_just_off_gimbal_lock_is_not_locked(delta):
    # cy = sin(delta) is far above float64's rounding: the generic branch reproduces R to
    # rounding, where the locked one (ry = pi/2, rz = 0) would be off by about delta (kills
    # eps**2 -> eps * 2 in the lock threshold, which locks every cy below 2e-8)
    a = _t([[0.3, PI / 2 - delta, -0.4], [-1.0, -(PI / 2 - delta), 2.0]], torch.float64)
    R = se3.euler_to_matrix(a)
    back = se3.matrix_to_pose_vec(se3.pose_vec_to_matrix(
        torch.cat([torch.zeros_like(a), a], -1), rotation="euler"), rotation="euler")[..., 3:]
    assert (se3.euler_to_matrix(back) - R).abs().max().item() < 1e-14
    assert (back - a).abs().max().item() < 1e-12


@pytest.mark.parametrize("dtype", DTYPES)
@given(seed=seeds, shape=shapes)
def test_triplet_pose(dtype, seed, shape):
    rng = np.random.default_rng(seed)
    T_12 = se3.se3_exp(_t(_xi(rng, shape, "mixed"), dtype))
    T_32 = se3.se3_exp(_t(_xi(rng, shape, "mixed"), dtype))
    X_1 = _t(rng.normal(size=shape + (6, 3)) * 3, dtype)
    T_31 = se3.triplet_pose(T_12, T_32)
    tol = 10 * TOL[dtype]["atol"]
    # Paper Eq. 9 (docs: SE(3) and SO(3)): frame 1 -> frame 2 (by T_12^-1) -> frame 3 (by T_32).
    torch.testing.assert_close(
        se3.transform_points(T_31, X_1),
        se3.transform_points(T_32, se3.transform_points(se3.se3_inverse(T_12), X_1)),
        atol=tol,
        rtol=0,
    )
    _assert_close(T_31, ref.triplet_pose_ref(_np(T_12), _np(T_32)), dtype, scale=10.0)
    # The paper's printed order T_12^-1 T_32 is a different map (unless the poses commute).
    if shape == (5,):
        paper = se3.se3_inverse(T_12) @ T_32
        assert (paper - T_31).abs().max() > 1e-3


def test_empty_batches_and_strided_inputs():
    # Empty batches keep their shapes.
    assert se3.se3_exp(torch.zeros(0, 6)).shape == (0, 4, 4)
    assert se3.se3_log(torch.zeros(2, 0, 4, 4)).shape == (2, 0, 6)
    assert se3.so3_log(torch.zeros(0, 3, 3)).shape == (0, 3)
    assert se3.pose_vec_to_matrix(torch.zeros(0, 6), "euler").shape == (0, 4, 4)
    assert se3.transform_points(torch.eye(4), torch.zeros(0, 3)).shape == (0, 3)
    # Non-contiguous (transposed, expanded) inputs give the same, contiguous, outputs.
    g = torch.Generator().manual_seed(1)
    xi = torch.randn(6, 5, dtype=torch.float64, generator=g).t()
    assert not xi.is_contiguous()
    T = se3.se3_exp(xi)
    assert T.is_contiguous()
    torch.testing.assert_close(T, se3.se3_exp(xi.contiguous()), rtol=0, atol=0)
    Tt = T.transpose(0, 1).contiguous().transpose(0, 1)  # same values, other strides
    torch.testing.assert_close(se3.se3_log(Tt), se3.se3_log(T), rtol=0, atol=0)
    w = torch.randn(3, dtype=torch.float64, generator=g).expand(4, 3)
    torch.testing.assert_close(se3.so3_exp(w), se3.so3_exp(w.contiguous()), rtol=0, atol=0)


# --------------------------------------------------------------------------------------------
# Gradients of the SE(3) ops at the singular points
# --------------------------------------------------------------------------------------------


@pytest.mark.parametrize("name", list(SPECIAL))
def test_se3_exp_gradcheck(name):
    xi = _special_xi(name).requires_grad_()
    assert gradcheck(se3.se3_exp, (xi,))


@pytest.mark.parametrize("name", list(SPECIAL))
def test_se3_log_gradcheck(name):
    """As for so3_log: at exactly pi (no derivative exists) exp(log(T)) is checked instead."""
    T = se3.se3_exp(_special_xi(name)).detach().requires_grad_()
    if name == "pi":
        assert gradcheck(lambda T: se3.se3_exp(se3.se3_log(T)), (T,))
        (g,) = torch.autograd.grad(se3.se3_log(T).sum(), T)
        assert torch.isfinite(g).all()
    else:
        assert gradcheck(se3.se3_log, (T,))


@pytest.mark.parametrize("name", list(SPECIAL))
def test_pose_ops_gradcheck(name):
    xi = _special_xi(name)
    T = se3.se3_exp(xi).detach().requires_grad_()
    T2 = se3.se3_exp(_special_xi("random")[..., [2, 0, 1, 5, 3, 4]]).detach().requires_grad_()
    X = torch.randn(
        T.shape[:-2] + (4, 3), dtype=torch.float64, generator=torch.Generator().manual_seed(0)
    )
    X.requires_grad_()
    assert gradcheck(se3.se3_inverse, (T,))
    assert gradcheck(se3.transform_points, (T, X))
    assert gradcheck(se3.triplet_pose, (T, T2))
    vec = xi.detach().requires_grad_()
    assert gradcheck(lambda v: se3.pose_vec_to_matrix(v, "axis_angle"), (vec,))
    assert gradcheck(lambda v: se3.pose_vec_to_matrix(v, "euler"), (vec,))
    assert gradcheck(se3.euler_to_matrix, (vec[..., 3:],))
    if name != "pi":  # the axis-angle part is so3_log (see test_so3_log_gradcheck)
        assert gradcheck(lambda T: se3.matrix_to_pose_vec(T, "axis_angle"), (T,))
    Te = se3.pose_vec_to_matrix(xi, "euler").detach().requires_grad_()
    assert gradcheck(lambda T: se3.matrix_to_pose_vec(T, "euler"), (Te,))


@pytest.mark.parametrize("name", list(SPECIAL))
def test_se3_float32_gradients_finite(name):
    xi = _special_xi(name, torch.float32).requires_grad_()
    T = se3.se3_exp(xi)
    (gx,) = torch.autograd.grad((T * torch.arange(16.0).reshape(4, 4)).sum(), xi)
    assert torch.isfinite(gx).all()
    T = T.detach().requires_grad_()
    (gT,) = torch.autograd.grad(se3.se3_log(T).sum(), T)
    assert torch.isfinite(gT).all()
    for rotation in ("axis_angle", "euler"):
        vec = xi.detach().requires_grad_()
        Tv = se3.pose_vec_to_matrix(vec, rotation)
        back = se3.matrix_to_pose_vec(Tv, rotation)
        (gv,) = torch.autograd.grad(back.sum() + Tv.sum(), vec)
        assert torch.isfinite(gv).all()


# --------------------------------------------------------------------------------------------
# torch.compile and bad inputs
# --------------------------------------------------------------------------------------------


# The dynamo "aot_eager" backend traces the whole graph (fullgraph=True fails on any graph break)
# and its backward through AOT autograd, in ~4 s. The inductor backend additionally generates and
# compiles C++ (or Triton on a GPU); cold, that takes about a minute on the 2-core CI machine, so
# it runs only with GEOMLOSS_TEST_INDUCTOR=1 (it passes on CPU here: same values as eager).
COMPILE_BACKENDS = [
    "aot_eager",
    pytest.param(
        "inductor",
        marks=pytest.mark.skipif(
            os.environ.get("GEOMLOSS_TEST_INDUCTOR") != "1",
            reason="cold inductor C++ compile takes ~1 min; set GEOMLOSS_TEST_INDUCTOR=1",
        ),
    ),
]


@pytest.mark.parametrize("backend", COMPILE_BACKENDS)
def test_se3_exp_compiles_fullgraph(backend):
    if not hasattr(torch, "compile"):
        pytest.skip("torch.compile is not available in this torch build")
    from torch import _dynamo

    _dynamo.reset()
    xi = torch.randn(8, 6, generator=torch.Generator().manual_seed(0))
    xi[0] = 0.0  # identity and a tiny angle take the series branches
    xi[1, 3:] = 1e-6
    xi.requires_grad_()
    try:
        fn = torch.compile(se3.se3_exp, fullgraph=True, backend=backend)
        got = fn(xi)
    except Exception as err:  # pragma: no cover - platform without a working compiler
        if isinstance(err, _dynamo.exc.Unsupported) or "graph break" in str(err).lower():
            raise
        pytest.skip(f"torch.compile unavailable on this platform: {type(err).__name__}: {err}")
    want = se3.se3_exp(xi)
    torch.testing.assert_close(got, want, atol=1e-6, rtol=1e-6)
    w = torch.arange(16.0).reshape(4, 4)
    (g_got,) = torch.autograd.grad((got * w).sum(), xi)
    (g_want,) = torch.autograd.grad((want * w).sum(), xi)
    torch.testing.assert_close(g_got, g_want, atol=1e-5, rtol=1e-5)


def test_se3_bad_inputs():
    with pytest.raises(ValueError, match=r"xi: expected shape \(\.\.\., 6\), got \(2, 3\)"):
        se3.se3_exp(torch.zeros(2, 3))
    with pytest.raises(TypeError, match="xi"):
        se3.se3_exp(torch.zeros(6, dtype=torch.int32))
    with pytest.raises(ValueError, match=r"T: expected shape \(\.\.\., 4, 4\), got \(3, 4\)"):
        se3.se3_log(torch.zeros(3, 4))
    with pytest.raises(ValueError, match=r"T: expected shape \(\.\.\., 4, 4\)"):
        se3.se3_inverse(torch.zeros(4, 3))
    with pytest.raises(ValueError, match=r"T_ab: expected shape"):
        se3.transform_points(torch.zeros(3, 3), torch.zeros(5, 3))
    with pytest.raises(ValueError, match=r"X_b: expected shape \(\.\.\., any, 3\), got \(5, 2\)"):
        se3.transform_points(torch.eye(4), torch.zeros(5, 2))
    with pytest.raises(ValueError, match="X_b: expected leading dims broadcastable"):
        se3.transform_points(torch.eye(4).expand(2, 4, 4), torch.zeros(3, 5, 3))
    with pytest.raises(TypeError, match="X_b"):
        se3.transform_points(torch.eye(4), torch.zeros(5, 3, dtype=torch.float64))
    with pytest.raises(ValueError, match=r"angles: expected shape \(\.\.\., 3\)"):
        se3.euler_to_matrix(torch.zeros(2))
    with pytest.raises(ValueError, match=r"vec: expected shape \(\.\.\., 6\)"):
        se3.pose_vec_to_matrix(torch.zeros(3))
    with pytest.raises(ValueError, match="rotation: expected one of 'axis_angle', 'euler'"):
        se3.pose_vec_to_matrix(torch.zeros(6), rotation="quaternion")
    with pytest.raises(ValueError, match="rotation"):
        se3.matrix_to_pose_vec(torch.eye(4), rotation="xyz")
    with pytest.raises(ValueError, match=r"T_12: expected shape"):
        se3.triplet_pose(torch.eye(3), torch.eye(4))
    # the message gives T_12's leading dims exactly (kills [:-2] -> [:2], [:-3])
    want = (r"^T_32: expected leading dims broadcastable with T_12's \(2,\), "
            r"got shape \(3, 4, 4\)$")
    with pytest.raises(ValueError, match=want):
        se3.triplet_pose(torch.eye(4).expand(2, 4, 4), torch.eye(4).expand(3, 4, 4))
    with pytest.raises(TypeError, match="T_32"):
        se3.triplet_pose(torch.eye(4), torch.eye(4, dtype=torch.float64))


def test_transform_points_broadcast_error_names_both_leading_shapes():
    # The message gives T_ab's leading dims (its shape without the 4 x 4) and X_b's shape, not
    # a prefix of either (kills T_ab.shape[:-2] -> [:-3] in the message).
    T = torch.eye(4).expand(3, 2, 4, 4)
    want = r"X_b: expected leading dims broadcastable with T_ab's \(3, 2\), got shape \(4, 5, 3\)$"
    with pytest.raises(ValueError, match=want):
        se3.transform_points(T, torch.zeros(4, 5, 3))
    # one leading dim: the shape without the 4 x 4 is not its first two entries either (kills
    # [:-2] -> [:2], which a 4-d T_ab cannot tell apart)
    want = r"X_b: expected leading dims broadcastable with T_ab's \(2,\), got shape \(3, 5, 3\)$"
    with pytest.raises(ValueError, match=want):
        se3.transform_points(torch.eye(4).expand(2, 4, 4), torch.zeros(3, 5, 3))


# --------------------------------------------------------------------------------------------
# pose_from_axis_angle: monodepth2's transformation_from_parameters
# --------------------------------------------------------------------------------------------


@pytest.mark.parametrize("dtype", DTYPES)
@given(seed=seeds, batch=st.integers(1, 4), regime=regimes, invert=st.booleans())
def test_pose_from_axis_angle_matches_monodepth2(dtype, seed, batch, regime, invert):
    """Equal to a transcription of monodepth2's transformation_from_parameters.

    monodepth2 divides the axis by ``angle + 1e-7``: its matrices are off a rotation by
    ``O(1e-7)``, so the comparison with its exact code allows 1e-6; with that epsilon removed
    (``eps=0``, the exact Rodrigues formula, defined away from zero angle) it is tight.
    """
    rng = np.random.default_rng(seed)
    w = _omega(rng, (batch, 1), regime)  # monodepth2's (B, 1, 3)
    t = rng.normal(size=(batch, 1, 3)) * 3.0
    got = se3.pose_from_axis_angle(_t(w, dtype), _t(t, dtype), invert=invert)
    assert got.shape == (batch, 1, 4, 4) and got.dtype == dtype
    want = md2.transformation_from_parameters(w, t, invert=invert)
    np.testing.assert_allclose(got[:, 0].double().numpy(), want, atol=1e-6 if dtype == torch.float64 else 1e-4)
    # monodepth2 indexes [:, 0] and gets (B, 4, 4): the same matrices.
    torch.testing.assert_close(
        se3.pose_from_axis_angle(_t(w[:, 0], dtype), _t(t[:, 0], dtype), invert=invert), got[:, 0]
    )
    keep = np.linalg.norm(w[:, 0], axis=-1) > 1e-3
    if keep.any():
        exact = md2.transformation_from_parameters(w[keep], t[keep], invert=invert, eps=0.0)
        tol = {"atol": 1e-12} if dtype == torch.float64 else {"atol": 1e-4}
        np.testing.assert_allclose(got[keep, 0].double().numpy(), exact, rtol=0, **tol)


@pytest.mark.parametrize("dtype", DTYPES)
@given(seed=seeds, shape=shapes, regime=regimes)
def test_pose_from_axis_angle_frames(dtype, seed, shape, regime):
    """``[R | t]`` maps X to R X + t; ``invert=True`` is its inverse, R^T (X - t)."""
    rng = np.random.default_rng(seed)
    w, t = _omega(rng, shape, regime), rng.normal(size=shape + (3,))
    X = rng.normal(size=shape + (4, 3)) * 5.0
    R = ref.so3_exp_ref(w.reshape(-1, 3)).reshape(shape + (3, 3))
    T = se3.pose_from_axis_angle(_t(w, dtype), _t(t, dtype))
    T_inv = se3.pose_from_axis_angle(_t(w, dtype), _t(t, dtype), invert=True)
    tol = TOL[dtype] if dtype == torch.float64 else {"atol": 1e-4, "rtol": 1e-4}
    forward = np.einsum("...ij,...nj->...ni", R, X) + t[..., None, :]
    backward = np.einsum("...ji,...nj->...ni", R, X - t[..., None, :])
    np.testing.assert_allclose(se3.transform_points(T, _t(X, dtype)).double().numpy(), forward, **tol)
    np.testing.assert_allclose(
        se3.transform_points(T_inv, _t(X, dtype)).double().numpy(), backward, **tol
    )
    torch.testing.assert_close(T_inv, se3.se3_inverse(T))
    torch.testing.assert_close(T, se3.pose_vec_to_matrix(torch.cat((_t(t, dtype), _t(w, dtype)), -1)))


def test_pose_from_axis_angle_broadcasts():
    w = torch.zeros(2, 1, 3)
    t = torch.arange(9.0).reshape(3, 3)
    T = se3.pose_from_axis_angle(w, t)
    assert T.shape == (2, 3, 4, 4)
    torch.testing.assert_close(T[1, 2, :3, 3], t[2])
    assert se3.pose_from_axis_angle(torch.zeros(0, 3), torch.zeros(0, 3)).shape == (0, 4, 4)


@pytest.mark.parametrize("name", list(SPECIAL))
@pytest.mark.parametrize("invert", [False, True])
def test_pose_from_axis_angle_gradcheck(name, invert):
    xi = _special_xi(name)
    t, w = xi[..., :3].clone().requires_grad_(), xi[..., 3:].clone().requires_grad_()
    assert gradcheck(lambda a, b: se3.pose_from_axis_angle(a, b, invert=invert), (w, t))


@pytest.mark.parametrize("name", list(SPECIAL))
def test_pose_from_axis_angle_float32_gradients(name):
    """float32 gradients are finite and agree with float64's (also at zero angle)."""
    xi = _special_xi(name)
    weights = torch.arange(16.0, dtype=torch.float64).reshape(4, 4)
    grads = {}
    for dtype in (torch.float32, torch.float64):
        w = xi[..., 3:].to(dtype).requires_grad_()
        t = xi[..., :3].to(dtype).requires_grad_()
        T = se3.pose_from_axis_angle(w, t, invert=True)
        grads[dtype] = torch.autograd.grad((T * weights.to(dtype)).sum(), (w, t))
    for g32, g64 in zip(grads[torch.float32], grads[torch.float64], strict=True):
        assert torch.isfinite(g32).all()
        torch.testing.assert_close(g32.double(), g64, atol=1e-4, rtol=1e-4)


def test_pose_from_axis_angle_bad_inputs():
    w, t = torch.zeros(2, 3), torch.zeros(2, 3)
    with pytest.raises(ValueError, match=r"axis_angle: expected shape \(\.\.\., 3\), got \(2, 4\)"):
        se3.pose_from_axis_angle(torch.zeros(2, 4), t)
    with pytest.raises(ValueError, match=r"translation: expected shape \(\.\.\., 3\)"):
        se3.pose_from_axis_angle(w, torch.zeros(2, 6))
    with pytest.raises(TypeError, match="translation"):
        se3.pose_from_axis_angle(w, t.double())
    with pytest.raises(TypeError, match="axis_angle"):
        se3.pose_from_axis_angle(w.long(), t)
    with pytest.raises(TypeError, match="axis_angle"):
        se3.pose_from_axis_angle(w.numpy(), t)
    with pytest.raises(ValueError, match="translation: expected leading dims broadcastable"):
        se3.pose_from_axis_angle(w, torch.zeros(3, 3))
    # the message gives axis_angle's whole leading shape (kills [:-1] -> [:1], [:0], [:-2],
    # which a 2-d axis_angle cannot tell apart)
    want = (r"^translation: expected leading dims broadcastable with axis_angle's \(2, 3\), "
            r"got shape \(4, 3\)$")
    with pytest.raises(ValueError, match=want):
        se3.pose_from_axis_angle(torch.zeros(2, 3, 3), torch.zeros(4, 3))
    with pytest.raises(TypeError, match="invert"):
        se3.pose_from_axis_angle(w, t, invert=1)


# --------------------------------------------------------------------------------------------
# Series coefficients where the series is selected, up to the switch (mutation kills)
# --------------------------------------------------------------------------------------------
# The regimes above reach theta**2 <= 0.01 in float64 and check float32 only to 1e-4, so a
# changed coefficient of the V^-1 series (`_vinv_coefficient`), of the A, B, C series (`_abc`)
# or of so3_log's theta / sin(theta) series went unnoticed. Here each is compared with the
# exact function (its Taylor series summed in rational arithmetic at the input's exact value)
# on the series side of the switch, up to it: float64 theta**2 in [0.01, 0.1), float32 just
# below 1, with the tolerance of the series' truncation (its first omitted term) plus a few
# ulps. Kills e.g. `(1 / 47900160)` -> `(1 / 48379161.6)` in the V^-1 series and
# `(5 / 112)` -> `(5 / 113.12)` in so3_log's.


def _taylor(coefficient, x: float, terms: int = 40) -> Fraction:
    """sum_k coefficient(k) x**k, exactly (x is converted exactly; 40 terms: far below eps)."""
    xf = Fraction(x)
    return sum((coefficient(k) * xf**k for k in range(terms)), Fraction(0))


def _a_k(k: int) -> Fraction:  # sin t / t
    return Fraction((-1) ** k, math.factorial(2 * k + 1))


def _b_k(k: int) -> Fraction:  # (1 - cos t) / t**2
    return Fraction((-1) ** k, math.factorial(2 * k + 2))


def _c_k(k: int) -> Fraction:  # (t - sin t) / t**3
    return Fraction((-1) ** k, math.factorial(2 * k + 3))


def _asin_k(k: int) -> Fraction:  # asin(u) / u in y = u**2 (so3_log: theta / sin theta)
    return Fraction(math.factorial(2 * k), 4**k * math.factorial(k) ** 2 * (2 * k + 1))


def _vinv_d(x: float) -> Fraction:
    """D = (1 - (t/2) cot(t/2)) / t**2 = (1 - A / (2 B)) / t**2, exactly at t**2 = x."""
    return (1 - _taylor(_a_k, x) / (2 * _taylor(_b_k, x))) / Fraction(x)


def _d_k(k: int) -> Fraction:
    """Taylor coefficients of D (Bernoulli numbers): 1/12, 1/720, 1/30240, ..."""
    # D = sum_n (-1)**(n+1) B_2n x**(n-1) / (2n)!, B_2n from the Akiyama-Tanigawa recurrence.
    n = 2 * (k + 1)
    a = [Fraction(1, m + 1) for m in range(n + 1)]
    for m in range(n + 1):
        for j in range(m, 0, -1):
            a[j - 1] = j * (a[j - 1] - a[j])
    return (-1) ** (k + 2) * a[0] / math.factorial(n)


SERIES_RANGES = {torch.float64: (0.01, 0.1), torch.float32: (0.9, 1.0)}


@pytest.mark.parametrize("dtype", DTYPES)
def test_se3_series_coefficients_up_to_the_switch(dtype):
    lo, hi = SERIES_RANGES[dtype]
    assert hi == se3._theta2_switch(dtype)
    below = torch.tensor([hi], dtype=dtype).nextafter(torch.zeros(1, dtype=dtype))  # the last
    theta2 = torch.cat([torch.linspace(lo, hi, 41, dtype=torch.float64)[:-1].to(dtype), below])
    sw = se3._Switch(theta2)
    assert bool(sw.m.all())  # all on the series side
    a, b, c = se3._abc(sw)
    got = {"A": a, "B": b, "C": c, "D": se3._vinv_coefficient(sw)}
    exact = {"A": (lambda x: _taylor(_a_k, x), _a_k), "B": (lambda x: _taylor(_b_k, x), _b_k),
             "C": (lambda x: _taylor(_c_k, x), _c_k), "D": (_vinv_d, _d_k)}
    eps = torch.finfo(dtype).eps
    assert _d_k(0) == Fraction(1, 12) and _d_k(4) == Fraction(1, 47900160)
    for name, (function, coefficient) in exact.items():
        for x, value in zip(theta2.tolist(), got[name].tolist(), strict=True):
            want = function(x)
            # five terms are summed: the error is about the sixth term, plus rounding
            tol = 1.5 * abs(coefficient(5)) * x**5 + 4 * eps * abs(float(want))
            assert abs(value - want) <= tol, (name, dtype, x, value, float(want), tol)


SO3_LOG_RANGES = {torch.float64: (1e-4, 1e-3), torch.float32: (0.03, 0.05)}


@pytest.mark.parametrize("dtype", DTYPES)
def test_so3_log_series_up_to_the_switch(dtype):
    lo, hi = SO3_LOG_RANGES[dtype]
    assert hi == se3._log_switch(dtype)
    rng = np.random.default_rng(11)
    sin2 = np.linspace(lo, hi, 41)[:-1]
    axis = rng.normal(size=(sin2.size, 3))
    axis /= np.linalg.norm(axis, axis=-1, keepdims=True)
    R = _t(ref.so3_exp_ref(axis * np.arcsin(np.sqrt(sin2))[:, None]), dtype)
    got = se3.so3_log(R).double().numpy()
    eps = torch.finfo(dtype).eps
    n_series = 0
    for Rk, wk in zip(R.double().numpy(), got, strict=True):
        s = [Fraction(float(Rk[2, 1])) - Fraction(float(Rk[1, 2])),
             Fraction(float(Rk[0, 2])) - Fraction(float(Rk[2, 0])),
             Fraction(float(Rk[1, 0])) - Fraction(float(Rk[0, 1]))]
        s = [v / 2 for v in s]
        y = float(sum(v * v for v in s))  # sin**2 theta of the rounded matrix
        if y >= hi:  # rounding may push a point over the switch (the closed form's case)
            continue
        n_series += 1
        f = _taylor(_asin_k, y)
        want = np.array([float(f * v) for v in s])
        tol = 1.5 * float(_asin_k(5)) * y**5 + 8 * eps * np.linalg.norm(want)
        np.testing.assert_array_less(np.abs(wk - want), tol)
    assert n_series >= 35


@pytest.mark.parametrize("axis", [(2.0, -1.0, 1.0), (2.0, 0.0, -1.0), (-1.0, 2.0, 1.0),
                                  (1.0, 1.0, 2.0), (1.0, 2.0, -1.0), (0.0, 0.0, 1.0),
                                  (0.0, 1.0, 0.0)])
@pytest.mark.parametrize("theta", [2.2, 3.0, PI - 1e-6])
def test_so3_log_near_pi_reads_one_row_of_the_symmetric_part(axis, theta) -> None:
    """Near pi the axis is the row of (R + R^T)/2 - cI = (1 - c) n n^T with the largest
    diagonal entry. Any mix of its rows is parallel to n too, except where the mix cancels:
    these axes make the sums row0 + row1 - row2 (n = (2, -1, 1)), row0 + 2 row2
    (n = (2, 0, -1)) and row1 + 2 row2 (n = (1, 2, -1)) vanish, so reading anything but the one
    row gives no axis at all. About a coordinate axis two diagonal entries tie at exactly 0
    and their rows vanish: only the largest one's row is an axis."""
    n = np.asarray(axis) / np.linalg.norm(axis)
    R = Rotation.from_rotvec(theta * n).as_matrix()
    w = se3.so3_log(torch.tensor(R, dtype=torch.float64)).numpy()
    assert np.isfinite(w).all()
    np.testing.assert_allclose(w, ref.so3_log_ref(R), rtol=0, atol=1e-8)


# The series are exactly the five-term Taylor polynomials, to rounding (mutation kills: a
# coefficient changed in its last digits, `1 / 1209600` -> `1 / 1209601`, moves D by 8e-15
# relative at theta**2 = 0.1, far below the truncation tolerance above but 37 ulps off the
# polynomial), and from the switch on the closed forms are used (`<` -> `<=` at the switch
# would take the series there, 2.5e-13 off sin t / t in float64).
def _polynomial(coefficient, x: float, terms: int = 5) -> Fraction:
    return _taylor(coefficient, x, terms)


def test_se3_series_are_the_truncated_taylor_polynomials():
    theta2 = torch.linspace(0.05, 0.1, 41, dtype=torch.float64)[:-1]
    sw = se3._Switch(theta2)
    assert bool(sw.m.all())
    a, b, c = se3._abc(sw)
    got = {"A": a, "B": b, "C": c, "D": se3._vinv_coefficient(sw)}
    eps = torch.finfo(torch.float64).eps
    for name, coefficient in (("A", _a_k), ("B", _b_k), ("C", _c_k), ("D", _d_k)):
        for x, value in zip(theta2.tolist(), got[name].tolist(), strict=True):
            want = _polynomial(coefficient, x)
            assert abs(Fraction(value) - want) <= 4 * eps * abs(want), (name, x, value)


def test_se3_closed_forms_from_the_switch_on():
    switch = se3._theta2_switch(torch.float64)
    theta2 = torch.tensor([switch, switch * (1 + 1e-9)], dtype=torch.float64)
    sw = se3._Switch(theta2)
    assert not bool(sw.m.any())
    a, b, _ = se3._abc(sw)
    eps = torch.finfo(torch.float64).eps
    for name, values, coefficient in (("A", a, _a_k), ("B", b, _b_k)):
        for x, value in zip(theta2.tolist(), values.tolist(), strict=True):
            want = _taylor(coefficient, x)
            # the closed forms are exact to a few ulps here; the series are 5e-14 (B) to
            # 2.5e-13 (A) off
            assert abs(Fraction(value) - want) <= 8 * eps * abs(want), (name, x, value)


def test_half_precision_maps_compute_in_float32():
    # float16's squares overflow from 256: theta**2 of a 1000 rad rotation vector was inf, and
    # sin(inf) NaN (found by the fuzz test). Half inputs are mapped in float32 and cast back.
    omega = torch.tensor([[-1000.0, 3.0, 0.5], [0.1, -0.2, 0.3]])
    vec = torch.cat([torch.ones(2, 3), omega], -1)
    for half in (torch.float16, torch.bfloat16):
        for fn, x in ((se3.so3_exp, omega), (se3.pose_vec_to_matrix, vec),
                      (se3.so3_log, se3.so3_exp(omega) * 300),
                      (se3.matrix_to_pose_vec, se3.pose_vec_to_matrix(vec) * 300)):
            got = fn(x.to(half))
            assert got.dtype == half and torch.isfinite(got).all(), fn.__name__
            assert torch.equal(got, fn(x.to(half).float()).to(half)), fn.__name__


def test_every_map_computes_half_precision_in_float32():
    # One rule for the whole module: float16 / bfloat16 inputs are computed in float32 and the
    # result is returned in the input's dtype (float16 has 3 significant digits, and its
    # squares overflow from 256), values and gradients.
    g = torch.Generator().manual_seed(0)
    xi = torch.randn(5, 6, generator=g)
    T, T2 = se3.se3_exp(xi), se3.se3_exp(torch.randn(5, 6, generator=g))
    X = torch.randn(5, 7, 3, generator=g)
    cases = [
        (se3.so3_exp, (xi[:, 3:],)), (se3.so3_log, (T[:, :3, :3],)), (se3.se3_exp, (xi,)),
        (se3.se3_log, (T,)), (se3.se3_inverse, (T,)), (se3.transform_points, (T, X)),
        (se3.euler_to_matrix, (xi[:, 3:],)), (se3.pose_vec_to_matrix, (xi,)),
        (lambda v: se3.pose_vec_to_matrix(v, "euler"), (xi,)), (se3.matrix_to_pose_vec, (T,)),
        (lambda m: se3.matrix_to_pose_vec(m, "euler"), (T,)),
        (se3.pose_from_axis_angle, (xi[:, 3:], xi[:, :3])), (se3.triplet_pose, (T, T2)),
    ]
    for half in (torch.float16, torch.bfloat16):
        for fn, args in cases:
            low = [a.to(half).requires_grad_() for a in args]
            got = fn(*low)
            grads = torch.autograd.grad(got.float().sum(), low)
            ref_in = [a.to(half).float().requires_grad_() for a in args]
            want = fn(*ref_in).to(half)
            want_grads = torch.autograd.grad(want.float().sum(), ref_in)
            name = getattr(fn, "__name__", "lambda")
            assert got.dtype == half and torch.equal(got, want), (name, half)
            for a, b in zip(grads, want_grads, strict=True):
                assert a.dtype == half and torch.equal(a, b.to(half)), (name, half)


def test_half_precision_is_only_upcast_when_the_dtypes_agree():
    # A float16 pose with a float32 one is a dtype mismatch, as before: named in the error.
    T = torch.eye(4).expand(2, 4, 4)
    with pytest.raises((TypeError, ValueError), match="T_32"):
        se3.triplet_pose(T.half(), T)
    with pytest.raises((TypeError, ValueError), match="X_b"):
        se3.transform_points(T.half(), torch.zeros(2, 3, 3))


def test_so3_log_of_huge_entries_is_finite():
    # The small-angle series saw sin^2 unsubstituted: y**4 overflows float32 at entries ~1e6 and
    # 0 * inf made the generic branch's result NaN (found by the fuzz test).
    R = se3.so3_exp(torch.tensor([[0.4, -0.2, 0.1], [2.9, 0.1, 0.0]])) * 1e6
    R.requires_grad_()
    w = se3.so3_log(R)
    (g,) = torch.autograd.grad(w.sum(), R)
    assert torch.isfinite(w).all() and torch.isfinite(g).all()
