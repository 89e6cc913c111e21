"""Tests of geomloss.se3 against the NumPy reference (tests/reference/se3_ref.py) and SciPy.

Random data is drawn from a NumPy generator seeded by hypothesis (cheap examples, reproducible
failures); hypothesis also draws the batch shape and the angle regime (generic, tiny, near pi,
exactly pi).
"""

from __future__ import annotations

import math

import numpy as np
import pytest
import torch
from hypothesis import given
from hypothesis import strategies as st
from scipy.spatial.transform import Rotation
from torch.autograd import gradcheck

from geomloss import se3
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


def test_so3_exp_hat_and_known_values():
    v = torch.tensor([1.0, -2.0, 0.5], dtype=torch.float64)
    u = torch.tensor([0.3, 0.1, -0.7], dtype=torch.float64)
    torch.testing.assert_close(se3.hat(v) @ u, torch.linalg.cross(v, u))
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
    with pytest.raises(ValueError, match="v: expected shape"):
        se3.hat(torch.zeros(2))
