"""geomloss.metrics.trajectory against the plain NumPy references (docs: Evaluation)."""

from __future__ import annotations

import math

import numpy as np
import pytest
import torch
from hypothesis import given
from hypothesis import strategies as st

from geomloss.metrics import trajectory as T
from tests.reference import metrics_ref as ref

seeds = st.integers(0, 2**31 - 1)


def _pose(R: np.ndarray, t: np.ndarray) -> np.ndarray:
    m = np.eye(4)
    m[:3, :3] = R
    m[:3, 3] = t
    return m


def _random_pose(rng: np.random.Generator, angle: float = math.pi, trans: float = 5.0) -> np.ndarray:
    w = rng.standard_normal(3)
    w *= rng.uniform(0, angle) / np.linalg.norm(w)
    return _pose(ref.so3_exp_ref(w), rng.uniform(-trans, trans, 3))


def _random_trajectory(rng: np.random.Generator, n: int) -> np.ndarray:
    """Camera-to-world poses of a wobbly drive (random steps, up to ~0.6 rad per frame)."""
    poses = [_random_pose(rng)]
    for _ in range(n - 1):
        poses.append(poses[-1] @ _random_pose(rng, angle=0.6, trans=1.5))
    return np.stack(poses)


# ----------------------------------------------------------------------------- snippet ATE


@given(seed=seeds, n=st.integers(2, 6), batch=st.integers(1, 4))
def test_snippet_ate_matches_reference(seed: int, n: int, batch: int) -> None:
    rng = np.random.default_rng(seed)
    gt = rng.standard_normal((batch, n, 3))
    pred = gt * rng.uniform(0.2, 3.0) + 0.3 * rng.standard_normal((batch, n, 3))
    out = T.snippet_ate(gt, pred)
    assert isinstance(out, np.ndarray) and out.shape == (batch,)
    np.testing.assert_allclose(out, [ref.snippet_ate_ref(gt[b], pred[b]) for b in range(batch)],
                               rtol=1e-12)


@given(seed=seeds, n=st.integers(2, 6), c=st.floats(1e-3, 1e3), shift=st.floats(-100, 100))
def test_snippet_ate_of_scaled_shifted_copy_is_zero(seed: int, n: int, c: float, shift: float) -> None:
    rng = np.random.default_rng(seed)
    gt = rng.standard_normal((n, 3))
    gt -= gt[0]  # positions relative to the snippet's first frame, as the protocol defines
    assert T.snippet_ate(gt, c * gt + shift) == pytest.approx(0.0, abs=1e-9)


def test_snippet_ate_is_sqrt_sse_over_n_not_rmse() -> None:
    rng = np.random.default_rng(0)
    gt = rng.standard_normal((5, 3))
    pred = gt + 0.1 * rng.standard_normal((5, 3))
    ate = T.snippet_ate(gt, pred)
    assert T.snippet_rmse(gt, pred) == pytest.approx(ate * math.sqrt(5), rel=1e-12)
    # A hand-computed case: the middle frame 0.3 off sideways, 3 frames; s = 5 / 5.09.
    g = np.array([[0.0, 0, 0], [0, 0, 1.0], [0, 0, 2.0]])
    p = g + [[0, 0, 0], [0.3, 0, 0], [0, 0, 0]]
    s = 5 / 5.09
    sse = (0.3 * s) ** 2 + (s - 1) ** 2 + (2 * s - 2) ** 2
    assert T.snippet_ate(g, p) == pytest.approx(math.sqrt(sse) / 3, rel=1e-12)


def test_snippet_ate_accepts_poses_and_torch() -> None:
    rng = np.random.default_rng(1)
    traj = _random_trajectory(rng, 5)
    snip = T.relative_poses_from_absolute(traj[0], traj)
    noisy = snip.copy()
    noisy[:, :3, 3] += 0.05 * rng.standard_normal((5, 3))
    a = T.snippet_ate(snip, noisy)
    b = T.snippet_ate(torch.tensor(snip[:, :3, 3], dtype=torch.float32),
                      torch.tensor(noisy[:, :3, 3]))
    assert isinstance(a, float) and a == pytest.approx(b, rel=1e-6)


@given(seed=seeds, batch=st.integers(1, 3))
def test_snippet_rmse_sim3_matches_reference(seed: int, batch: int) -> None:
    rng = np.random.default_rng(seed)
    gt = rng.standard_normal((batch, 5, 3))
    pred = gt + 0.2 * rng.standard_normal((batch, 5, 3))
    out = T.snippet_rmse(gt, pred, align="sim3")
    for b in range(batch):
        R, t, c = ref.umeyama_ref(pred[b], gt[b], True)
        e = (c * pred[b] @ R.T + t) - gt[b]
        assert out[b] == pytest.approx(math.sqrt(np.mean(np.sum(e**2, -1))), rel=1e-9)


def test_snippet_rmse_scale_and_poses_of_a_nested_batch() -> None:
    # A (2, 2) batch of 5-frame snippets, as poses (..., 5, 4, 4): each snippet's error is its
    # own (kills sum / mean over the wrong axis, and a pose test on shape[2] instead of [-2]).
    rng = np.random.default_rng(12)
    gt = rng.standard_normal((2, 2, 5, 3))
    pred = gt + 0.2 * rng.standard_normal((2, 2, 5, 3))
    poses = np.tile(np.eye(4), (2, 2, 5, 1, 1))
    poses[..., :3, 3] = pred
    got = T.snippet_rmse(gt, poses)
    assert got.shape == (2, 2)
    for i in range(2):
        for j in range(2):
            assert got[i, j] == pytest.approx(T.snippet_rmse(gt[i, j], pred[i, j]), rel=1e-12)


def test_alignment_matrix_is_the_4x4_similarity() -> None:
    R = np.array([[0.0, -1, 0], [1, 0, 0], [0, 0, 1]])
    m = T.Alignment(R, np.array([1.0, 2.0, 3.0]), 2.0).matrix
    want = np.eye(4)
    want[:3, :3], want[:3, 3] = 2.0 * R, [1.0, 2.0, 3.0]
    np.testing.assert_array_equal(m, want)


def test_snippet_bad_input() -> None:
    g = np.zeros((3, 3))
    with pytest.raises(ValueError, match="pred"):
        T.snippet_ate(g, np.zeros((4, 3)))
    with pytest.raises(ValueError, match="gt"):
        T.snippet_ate(np.zeros((3, 2)), np.zeros((3, 2)))
    with pytest.raises(ValueError, match="gt"):
        T.snippet_ate(np.zeros((1, 3)), np.zeros((1, 3)))
    with pytest.raises(ValueError, match="pred"):
        T.snippet_ate(np.ones((3, 3)), np.full((3, 3), np.nan))
    with pytest.raises(ValueError, match="pred"):  # nothing to scale
        T.snippet_ate(np.zeros((3, 3)), np.ones((3, 3)))
    with pytest.raises(ValueError, match="align"):
        T.snippet_rmse(g, g, align="umeyama")
    with pytest.raises(ValueError, match="collinear"):
        T.snippet_rmse(np.outer(np.arange(3.0), [0, 0, 1]), np.outer(np.arange(3.0), [0, 0, 2]),
                       align="sim3")


# ------------------------------------------------------------------------------- Umeyama


@given(seed=seeds, n=st.integers(3, 30), with_scale=st.booleans())
def test_umeyama_recovers_random_sim3(seed: int, n: int, with_scale: bool) -> None:
    rng = np.random.default_rng(seed)
    x = rng.standard_normal((n, 3)) * rng.uniform(0.1, 10)
    R = ref.random_rotation_ref(rng)
    t = rng.uniform(-50, 50, 3)
    c = float(np.exp(rng.uniform(-3, 3))) if with_scale else 1.0
    y = c * x @ R.T + t
    a = T.umeyama_alignment(x, y, with_scale=with_scale)
    np.testing.assert_allclose(a.rotation, R, atol=1e-9)
    np.testing.assert_allclose(a.translation, t, atol=1e-8 * (1 + np.abs(t).max()))
    assert a.scale == pytest.approx(c, rel=1e-9)
    np.testing.assert_allclose(a.apply(x), y, atol=1e-8 * (1 + np.abs(y).max()))
    np.testing.assert_allclose(a.matrix[:3, :3], c * R, atol=1e-9 * c)


@given(seed=seeds, n=st.integers(3, 20), with_scale=st.booleans())
def test_umeyama_matches_reference_on_noisy_points(seed: int, n: int, with_scale: bool) -> None:
    rng = np.random.default_rng(seed)
    x = rng.standard_normal((n, 3))
    y = 2 * x @ ref.random_rotation_ref(rng).T + rng.standard_normal((n, 3))
    a = T.umeyama_alignment(torch.tensor(x), y, with_scale)
    R, t, c = ref.umeyama_ref(x, y, with_scale)
    np.testing.assert_allclose(a.rotation, R, atol=1e-9)
    np.testing.assert_allclose(a.translation, t, atol=1e-9)
    assert a.scale == pytest.approx(c, rel=1e-9)


@given(seed=seeds)
def test_umeyama_is_reflection_safe(seed: int) -> None:
    rng = np.random.default_rng(seed)
    x = rng.standard_normal((10, 3))
    y = x * np.array([1.0, 1.0, -1.0])  # a mirror image: the best *rotation* is not it
    a = T.umeyama_alignment(x, y)
    assert np.linalg.det(a.rotation) == pytest.approx(1.0)
    np.testing.assert_allclose(a.rotation @ a.rotation.T, np.eye(3), atol=1e-12)
    R, _, c = ref.umeyama_ref(x, y, True)
    np.testing.assert_allclose(a.rotation, R, atol=1e-9)
    assert a.scale == pytest.approx(c, rel=1e-9)


@pytest.mark.parametrize("centre", [(100.0, 200.0, 300.0), (0.1, 0.2, 0.3)])
@pytest.mark.parametrize("factor, refused", [(1.005, False), (0.995, True)])
def test_umeyama_identical_points_tolerance_is_relative_to_magnitude_and_sqrt_n(
    centre, factor, refused
):
    # Points count as identical when the largest singular value of their centred cloud is at
    # most 1e-10 * max|x| * sqrt(n); a cloud spread 0.5 % either side of that border is
    # accepted / refused, far from the origin and near it (kills sqrt(n) -> n**0.505, the
    # tolerance 1e-10 -> 1.01e-10, and a magnitude floor of 1 instead of 1e-300).
    rng = np.random.default_rng(9)
    n = 6
    u = rng.standard_normal((n, 3))
    u -= u.mean(0)
    u /= np.linalg.svd(u, compute_uv=False)[0]  # centred, largest singular value 1
    x = np.array(centre) + u * (factor * 1e-10 * centre[2] * np.sqrt(n))  # max|x| ~ centre[2]
    y = rng.standard_normal((n, 3))
    if refused:
        with pytest.raises(ValueError, match="x: .*identical"):
            T.umeyama_alignment(x, y)
    else:
        T.umeyama_alignment(x, y)


def test_umeyama_raises_on_degenerate_input() -> None:
    rng = np.random.default_rng(2)
    x = rng.standard_normal((6, 3))
    line = np.outer(rng.standard_normal(6), [0.3, -1.0, 2.0]) + [1.0, 2.0, 3.0]
    same = np.tile([1.0, 2.0, 3.0], (6, 1))
    with pytest.raises(ValueError, match="x: .*collinear"):
        T.umeyama_alignment(line, x)
    with pytest.raises(ValueError, match="y: .*collinear"):
        T.umeyama_alignment(x, line)
    with pytest.raises(ValueError, match="x: .*identical"):
        T.umeyama_alignment(same, x)
    with pytest.raises(ValueError, match="x: .*identical"):  # all at the origin: not "collinear"
        T.umeyama_alignment(np.zeros((6, 3)), x)
    # each cloud spans a plane, but y's second direction is uncorrelated with x's: the
    # cross-covariance has rank 1 and no rotation is determined
    xs = np.array([[1.0, 0, 0], [-1, 0, 0], [0, 1, 0], [0, -1, 0]])
    ys = np.array([[1.0, 1, 0], [-1, 1, 0], [0, -1, 0], [0, -1, 0]])
    for tiny in (0.0, 1e-13):  # exactly rank 1, and numerically (d[1] / d[0] ~ 1e-13)
        ys_t = ys + tiny * np.array([[0.0, 0, 0], [0, 0, 0], [0, 1, 0], [0, -1, 0]])
        with pytest.raises(ValueError, match=r"^x, y: degenerate input, the cross-covariance"):
            T.umeyama_alignment(xs, ys_t)
    with pytest.raises(ValueError, match="y: .*identical"):
        T.umeyama_alignment(x, same + 1e-15)
    with pytest.raises(ValueError, match="x: expected at least 3 points"):
        T.umeyama_alignment(x[:2], x[:2])
    with pytest.raises(ValueError, match="x: expected finite"):
        T.umeyama_alignment(np.where(np.eye(6, 3) > 0, np.nan, x), x)
    with pytest.raises(ValueError, match="y: expected shape"):
        T.umeyama_alignment(x, x[:5])
    with pytest.raises(ValueError, match="x: expected shape"):
        T.umeyama_alignment(x[:, :2], x[:, :2])


# -------------------------------------------------------------------------------------- APE


@given(seed=seeds, n=st.integers(3, 40), align=st.sampled_from(["sim3", "se3"]))
def test_ape_matches_reference(seed: int, n: int, align: str) -> None:
    rng = np.random.default_rng(seed)
    gt = np.cumsum(rng.standard_normal((n, 3)), axis=0)
    est = 0.5 * gt @ ref.random_rotation_ref(rng).T + rng.standard_normal((n, 3)) * 0.3 + 7.0
    res = T.absolute_trajectory_error(gt, est, align=align)
    r = ref.ape_ref(gt, est, with_scale=align == "sim3")
    for k in ("rmse", "mean", "median", "std", "max"):
        assert getattr(res, k) == pytest.approx(r[k], rel=1e-9, abs=1e-12), k
    assert res.alignment.scale == pytest.approx(r["scale"], rel=1e-9)
    assert res.errors.shape == (n,) and res.aligned.shape == (n, 3)
    assert all(type(getattr(res, k)) is float for k in ("rmse", "mean", "median", "std", "max"))


@given(seed=seeds)
def test_ape_of_sim3_copy_is_zero_and_accepts_poses(seed: int) -> None:
    rng = np.random.default_rng(seed)
    gt = _random_trajectory(rng, 12)
    S = _pose(ref.random_rotation_ref(rng), rng.uniform(-9, 9, 3))
    c = float(np.exp(rng.uniform(-2, 2)))
    est = gt.copy()
    est[:, :3, 3] = c * gt[:, :3, 3] @ S[:3, :3].T + S[:3, 3]
    res = T.absolute_trajectory_error(gt, torch.tensor(est[:, :3, :]))
    assert res.max == pytest.approx(0.0, abs=1e-8)
    assert res.alignment.scale == pytest.approx(1 / c, rel=1e-9)


def test_ape_without_alignment() -> None:
    gt = np.zeros((4, 3))
    est = np.tile([3.0, 4.0, 0.0], (4, 1))
    res = T.absolute_trajectory_error(gt, est, align="none")
    assert res.rmse == res.median == res.max == 5.0 and res.std == 0.0
    assert res.alignment.scale == 1.0


def test_ape_bad_input() -> None:
    x = np.random.default_rng(3).standard_normal((5, 3))
    with pytest.raises(ValueError, match="align"):
        T.absolute_trajectory_error(x, x, align="sim2")
    with pytest.raises(ValueError, match="est"):
        T.absolute_trajectory_error(x, x[:4])
    with pytest.raises(ValueError, match="gt"):
        T.absolute_trajectory_error(x[None], x[None])
    with pytest.raises(ValueError, match="est"):
        T.absolute_trajectory_error(x, x[:, :2])
    # the messages give the frame counts, not the coordinates' 3 (kills shape[0] -> shape[1])
    with pytest.raises(ValueError, match=r"^est: expected 5 frames as gt, got shape \(4, 3\)$"):
        T.absolute_trajectory_error(x, x[:4])
    for align in ("sim3", "se3"):
        with pytest.raises(ValueError, match=r"^gt: expected at least 3 frames .*, got 2$"):
            T.absolute_trajectory_error(x[:2], x[:2], align=align)
    with pytest.raises(ValueError, match=r"^y: expected shape \(N, 3\) with N=5, got \(4, 3\)$"):
        T.umeyama_alignment(x, x[:4])
    with pytest.raises(ValueError, match=r"^x: expected at least 3 points, got 2$"):
        T.umeyama_alignment(x[:2], x[:2])


# ------------------------------------------------------------------- relative poses, rotations


@given(seed=seeds, n=st.integers(1, 5))
def test_relative_poses_from_absolute(seed: int, n: int) -> None:
    rng = np.random.default_rng(seed)
    Ts, Tt = _random_trajectory(rng, n), _random_trajectory(rng, n)
    rel = T.relative_poses_from_absolute(Ts, Tt)
    np.testing.assert_allclose(rel, [ref.inv_se3_ref(a) @ b for a, b in zip(Ts, Tt, strict=True)],
                               atol=1e-10)
    # T_st maps a target-frame point into the source frame (through the world).
    X_t = rng.standard_normal(3)
    X_w = Tt[0][:3, :3] @ X_t + Tt[0][:3, 3]
    X_s = ref.inv_se3_ref(Ts[0]) @ np.append(X_w, 1.0)
    np.testing.assert_allclose(rel[0][:3, :3] @ X_t + rel[0][:3, 3], X_s[:3], atol=1e-10)
    # KITTI (3, 4) rows and broadcasting over a snippet.
    snip = T.relative_poses_from_absolute(Ts[0, :3], torch.tensor(Tt[:, :3]))
    np.testing.assert_allclose(snip, rel if n == 1 else [ref.inv_se3_ref(Ts[0]) @ b for b in Tt],
                               atol=1e-10)


def test_relative_poses_bad_input() -> None:
    with pytest.raises(ValueError, match="T_w_s"):
        T.relative_poses_from_absolute(np.eye(3), np.eye(4))
    with pytest.raises(ValueError, match="T_w_t"):
        T.relative_poses_from_absolute(np.tile(np.eye(4), (2, 1, 1)), np.tile(np.eye(4), (3, 1, 1)))


@given(seed=seeds, batch=st.integers(1, 5))
def test_rotation_error_matches_reference(seed: int, batch: int) -> None:
    rng = np.random.default_rng(seed)
    Ra = np.stack([ref.random_rotation_ref(rng) for _ in range(batch)])
    Rb = np.stack([ref.random_rotation_ref(rng) for _ in range(batch)])
    out = T.rotation_error(Ra, torch.tensor(Rb))
    np.testing.assert_allclose(out, [ref.rotation_angle_ref(a, b) for a, b in zip(Ra, Rb, strict=True)],
                               atol=1e-9)
    deg = T.rotation_error(_pose(Ra[0], np.zeros(3)), _pose(Rb[0], np.ones(3)), degrees=True)
    assert isinstance(deg, float) and deg == pytest.approx(math.degrees(out[0]))


def test_rotation_error_small_and_pi() -> None:
    for angle in (0.0, 1e-8, 1e-4, 1.0, math.pi - 1e-6, math.pi):
        R = ref.so3_exp_ref(np.array([0.0, angle, 0.0]))
        assert T.rotation_error(np.eye(3), R) == pytest.approx(angle, abs=1e-7)
    with pytest.raises(ValueError, match="R_pred"):
        T.rotation_error(np.eye(3), np.eye(2))


# ---------------------------------------------------------------------------- chain_snippets


def _snippets_from(traj: np.ndarray) -> tuple[np.ndarray, np.ndarray]:
    """Exact pose-network outputs for every 3-view snippet: T_12 = T_{k,k+1}, T_32 = T_{k+2,k+1}."""
    inv = [ref.inv_se3_ref(p) for p in traj]
    K = len(traj) - 2
    T_12 = np.stack([inv[k] @ traj[k + 1] for k in range(K)])
    T_32 = np.stack([inv[k + 2] @ traj[k + 1] for k in range(K)])
    return T_12, T_32


@given(seed=seeds, n=st.integers(3, 12))
def test_chain_snippets_of_exact_poses_reproduces_trajectory(seed: int, n: int) -> None:
    rng = np.random.default_rng(seed)
    traj = _random_trajectory(rng, n)
    T_12, T_32 = _snippets_from(traj)
    out = T.chain_snippets(T_12, T_32)
    expected = np.stack([ref.inv_se3_ref(traj[0]) @ p for p in traj])  # frame 0 at the origin
    assert out.shape == (n, 4, 4)
    np.testing.assert_allclose(out, expected, atol=1e-9)
    np.testing.assert_array_equal(out[0], np.eye(4))


def _perturb(rng: np.random.Generator, P: np.ndarray, rot: float, trans: float) -> np.ndarray:
    out = P.copy()
    for k in range(len(P)):
        out[k, :3, :3] = P[k, :3, :3] @ ref.so3_exp_ref(rot * rng.standard_normal(3))
        out[k, :3, 3] = P[k, :3, 3] + trans * rng.standard_normal(3)
    return out


@given(seed=seeds, n=st.integers(3, 9))
def test_chain_snippets_matches_reference_on_noisy_predictions(seed: int, n: int) -> None:
    rng = np.random.default_rng(seed)
    T_12, T_32 = _snippets_from(_random_trajectory(rng, n))
    T_12, T_32 = _perturb(rng, T_12, 0.2, 0.3), _perturb(rng, T_32, 0.2, 0.3)
    out = T.chain_snippets(torch.tensor(T_12), T_32[:, :3, :])
    np.testing.assert_allclose(out, ref.chain_snippets_ref(T_12, T_32), atol=1e-9)


def test_chain_snippets_rotation_average_is_the_geodesic_midpoint() -> None:
    rng = np.random.default_rng(4)
    Ra, Rb = ref.random_rotation_ref(rng), ref.random_rotation_ref(rng)
    # Two snippets sharing motion 1: T_12[1] and inv(T_32[0]) are its two predictions.
    T_12 = np.stack([np.eye(4), _pose(Ra, [1.0, 0, 0])])
    T_32 = np.stack([ref.inv_se3_ref(_pose(Rb, [3.0, 0, 0])), np.eye(4)])
    out = T.chain_snippets(T_12, T_32)
    M = out[2]  # = T_01 · M_1 with T_01 = I
    half = ref.rotation_angle_ref(Ra, Rb) / 2
    assert ref.rotation_angle_ref(Ra, M[:3, :3]) == pytest.approx(half, abs=1e-9)
    assert ref.rotation_angle_ref(M[:3, :3], Rb) == pytest.approx(half, abs=1e-9)
    np.testing.assert_allclose(M[:3, :3] @ M[:3, :3].T, np.eye(3), atol=1e-12)
    np.testing.assert_allclose(M[:3, 3], [2.0, 0, 0], atol=1e-12)


def test_chain_snippets_averaging_lowers_the_error_on_average() -> None:
    # Motion 1 of a 2-snippet chain has two independent noisy predictions; its averaged estimate
    # must be better than a single prediction on average (the expected ratio is ~1/sqrt(2)).
    # 400 seeds make the assertion robust: the ratio of means has a standard error of ~3 %.
    single_r, avg_r, single_t, avg_t = [], [], [], []
    for seed in range(400):
        rng = np.random.default_rng(seed)
        traj = _random_trajectory(rng, 4)
        T_12, T_32 = _snippets_from(traj)
        true = ref.inv_se3_ref(traj[1]) @ traj[2]
        N_12, N_32 = _perturb(rng, T_12, 0.05, 0.1), _perturb(rng, T_32, 0.05, 0.1)
        out = T.chain_snippets(N_12, N_32)
        est = ref.inv_se3_ref(out[1]) @ out[2]
        single = N_12[1]
        single_r.append(ref.rotation_angle_ref(true[:3, :3], single[:3, :3]))
        avg_r.append(ref.rotation_angle_ref(true[:3, :3], est[:3, :3]))
        single_t.append(np.linalg.norm(single[:3, 3] - true[:3, 3]))
        avg_t.append(np.linalg.norm(est[:3, 3] - true[:3, 3]))
    assert np.mean(avg_r) < 0.85 * np.mean(single_r)
    assert np.mean(avg_t) < 0.85 * np.mean(single_t)
    assert np.mean(np.array(avg_r) < np.array(single_r)) > 0.6


def test_chain_snippets_bad_input() -> None:
    I3 = np.tile(np.eye(4), (3, 1, 1))
    with pytest.raises(ValueError, match=r"^T_32: expected shape \(K, 4, 4\) with K=3, got \(2, 4, 4\)$"):
        T.chain_snippets(I3, I3[:2])
    with pytest.raises(ValueError, match="T_12"):
        T.chain_snippets(np.eye(4), np.eye(4))
    with pytest.raises(ValueError, match="T_12"):
        T.chain_snippets(np.zeros((0, 4, 4)), np.zeros((0, 4, 4)))
    with pytest.raises(ValueError, match="T_32"):
        T.chain_snippets(I3, np.tile(np.eye(3), (3, 1, 1)))


def test_non_numeric_inputs_raise_type_error_naming_the_argument() -> None:
    with pytest.raises(TypeError, match="x"):
        T.umeyama_alignment(torch.ones(4, 3, dtype=torch.bool), np.ones((4, 3)))
    with pytest.raises(TypeError, match="T_12"):
        T.chain_snippets("poses", np.eye(4)[None])


@given(seed=seeds)
def test_snippet_rmse_se3_of_rigid_copy_is_zero(seed: int) -> None:
    rng = np.random.default_rng(seed)
    gt = rng.standard_normal((2, 6, 3))
    R = ref.random_rotation_ref(rng)
    out = T.snippet_rmse(gt, gt @ R.T + rng.standard_normal(3), align="se3")
    np.testing.assert_allclose(out, 0.0, atol=1e-9)
