"""geomloss.metrics.depth against the plain NumPy references (docs: Evaluation)."""

from __future__ import annotations

import numpy as np
import pytest
import torch
from hypothesis import given
from hypothesis import strategies as st

from geomloss.metrics import depth as D
from tests.reference import metrics_ref as ref


def _close(a: dict, b: dict, rtol: float = 1e-10, atol: float = 1e-12) -> None:
    for k in b:
        assert a[k] == pytest.approx(b[k], rel=rtol, abs=atol), k


# ----------------------------------------------------------------------------- depth_errors


@given(n=st.integers(1, 40), seed=st.integers(0, 2**31 - 1))
def test_depth_errors_matches_reference(n: int, seed: int) -> None:
    rng = np.random.default_rng(seed)
    gt = rng.uniform(0.5, 80, n)
    pred = gt * rng.uniform(0.6, 1.6, n)
    _close(D.depth_errors(gt, pred), ref.depth_errors_ref(gt, pred))


def test_depth_errors_torch_and_numpy_agree(dtype: torch.dtype) -> None:
    rng = np.random.default_rng(1)
    gt = rng.uniform(1, 50, (7, 9))
    pred = gt * rng.uniform(0.5, 2.0, (7, 9))
    a = D.depth_errors(torch.tensor(gt, dtype=dtype), torch.tensor(pred, dtype=dtype))
    b = ref.depth_errors_ref(gt.astype(np.float32) if dtype == torch.float32 else gt,
                             pred.astype(np.float32) if dtype == torch.float32 else pred)
    _close(a, b, rtol=1e-6 if dtype == torch.float32 else 1e-10)
    assert all(type(v) is float for v in a.values())


def test_depth_errors_of_perfect_prediction() -> None:
    gt = np.random.default_rng(2).uniform(1, 80, 100)
    e = D.depth_errors(gt, gt.copy())
    for k in ("abs_rel", "sq_rel", "rmse", "rmse_log", "log10"):
        assert e[k] == 0.0
    assert e["a1"] == e["a2"] == e["a3"] == 1.0


def test_depth_errors_threshold_is_strict() -> None:
    # max(g/p, p/g) == 1.25 exactly is *not* counted by a1 (the reference uses "<").
    e = D.depth_errors(np.array([1.0, 1.0]), np.array([1.25, 1.0]))
    assert e["a1"] == 0.5 and e["a2"] == 1.0
    # so are 1.25^2 and 1.25^3 (both exact in binary: 25/16, 125/64) for a2 and a3
    e = D.depth_errors(np.ones(3), np.array([1.25, 1.5625, 1.953125]))
    assert e["a1"] == 0.0 and e["a2"] == pytest.approx(1 / 3) and e["a3"] == pytest.approx(2 / 3)


@pytest.mark.parametrize(
    "gt, pred, name",
    [
        (np.ones(3), np.ones(4), "pred"),
        (np.zeros(0), np.zeros(0), "gt"),
        (np.array([1.0, 0.0]), np.ones(2), "gt"),
        (np.ones(2), np.array([1.0, -1.0]), "pred"),
        (np.ones(2), np.array([1.0, np.nan]), "pred"),
    ],
)
def test_depth_errors_bad_input(gt: np.ndarray, pred: np.ndarray, name: str) -> None:
    with pytest.raises(ValueError, match=name):
        D.depth_errors(gt, pred)


# ----------------------------------------------------------------------------- median_scale


@given(n=st.integers(1, 30), seed=st.integers(0, 2**31 - 1), c=st.floats(1e-3, 1e3))
def test_median_scale_matches_numpy(n: int, seed: int, c: float) -> None:
    rng = np.random.default_rng(seed)
    gt = rng.uniform(1, 80, n)
    pred = rng.uniform(1, 80, n)
    r = D.median_scale(gt, pred)
    assert r == pytest.approx(np.median(gt) / np.median(pred), rel=1e-12)
    assert D.median_scale(gt, c * pred) == pytest.approx(r / c, rel=1e-12)


def test_median_scale_even_count_uses_numpy_median() -> None:
    # torch.median would return the lower middle value (2.0 instead of 2.5).
    assert D.median_scale(np.array([1.0, 2.0, 3.0, 4.0]), np.ones(4)) == 2.5


def test_median_scale_mask_and_errors() -> None:
    gt = np.array([1.0, 2.0, 100.0])
    assert D.median_scale(gt, np.ones(3), mask=np.array([True, True, False])) == 1.5
    with pytest.raises(ValueError, match="mask"):
        D.median_scale(gt, np.ones(3), mask=np.zeros(3, dtype=bool))
    with pytest.raises(ValueError, match="mask"):
        D.median_scale(gt, np.ones(3), mask=np.ones(2, dtype=bool))
    with pytest.raises(ValueError, match="pred"):
        D.median_scale(gt, np.ones(2))
    # a zero median prediction is refused (the ratio would be infinite), a negative one too
    for bad in (np.array([0.0, 0.0, 1.0]), -np.ones(3)):
        with pytest.raises(ValueError, match=r"^pred: expected a positive median depth"):
            D.median_scale(gt, bad)
    # a float mask that requires grad (a soft mask from a network) is read as 0 / 1
    soft = torch.tensor([1.0, 1.0, 0.0], requires_grad=True)
    assert D.median_scale(gt, np.ones(3), mask=soft) == 1.5


# ----------------------------------------------------------------------------------- crops


def test_garg_crop_bounds_at_kitti_size() -> None:
    m = D.garg_crop(375, 1242).numpy()
    rows = np.flatnonzero(m.any(1))
    cols = np.flatnonzero(m.any(0))
    assert (rows[0], rows[-1], cols[0], cols[-1]) == (153, 370, 44, 1196)
    assert m.sum() == (370 - 153 + 1) * (1196 - 44 + 1)
    assert D.crop_bounds(375, 1242, "garg") == (153, 371, 44, 1197)


def test_eigen_crop_bounds_at_kitti_size() -> None:
    m = D.eigen_crop(375, 1242).numpy()
    rows = np.flatnonzero(m.any(1))
    cols = np.flatnonzero(m.any(0))
    assert (rows[0], rows[-1], cols[0], cols[-1]) == (124, 341, 44, 1196)


@given(h=st.integers(1, 1000), w=st.integers(1, 2000), kind=st.sampled_from(["garg", "eigen"]))
def test_crop_bounds_any_size(h: int, w: int, kind: str) -> None:
    assert D.crop_bounds(h, w, kind) == ref.crop_bounds_ref(h, w, kind)


def test_crop_bad_input() -> None:
    with pytest.raises(ValueError, match="kind"):
        D.crop_bounds(10, 10, "garq")
    with pytest.raises(ValueError, match="height"):
        D.garg_crop(0, 10)
    with pytest.raises(ValueError, match="width"):
        D.eigen_crop(10, 2.5)  # type: ignore[arg-type]


# --------------------------------------------------------------------------- evaluate_depth


def _fake_kitti(rng: np.random.Generator, n: int, shape: tuple[int, int]) -> tuple[list, list]:
    gts, preds = [], []
    for _ in range(n):
        gt = rng.uniform(0.5, 90, shape)
        gt[rng.random(shape) < 0.5] = 0.0  # sparse LiDAR
        pred = rng.uniform(0.05, 20, (shape[0] // 2 + 1, shape[1] // 2 + 3))
        gts.append(gt)
        preds.append(pred)
    return gts, preds


@given(
    seed=st.integers(0, 2**31 - 1),
    n=st.integers(1, 3),
    cap=st.sampled_from([80.0, 50.0, None]),
    crop=st.sampled_from(["garg", "eigen", None]),
    median_scaling=st.booleans(),
)
def test_evaluate_depth_matches_reference(seed, n, cap, crop, median_scaling) -> None:
    rng = np.random.default_rng(seed)
    gts, preds = _fake_kitti(rng, n, (int(rng.integers(20, 40)), int(rng.integers(30, 50))))
    res = D.evaluate_depth(gts, preds, cap=cap, crop=crop, median_scaling=median_scaling)
    mean, ratios = ref.eigen_eval_ref(gts, preds, max_depth=80.0 if cap is None else cap,
                                      cap=cap, crop=crop, median_scaling=median_scaling)
    _close(res.mean, mean, rtol=1e-9)
    np.testing.assert_allclose(res.ratios, ratios, rtol=1e-12)
    assert res.per_image["rmse"].shape == (n,)
    if median_scaling:
        assert res.ratio_median == pytest.approx(np.median(ratios))
        assert res.ratio_std == pytest.approx(np.std(ratios))
        assert res.ratio_std_normalized == pytest.approx(np.std(np.array(ratios) / np.median(ratios)))
    else:
        assert res.ratios.size == 0 and np.isnan(res.ratio_median)


def test_evaluate_depth_defaults_are_the_80_m_protocol() -> None:
    # Called with no options it is the standard Eigen protocol: valid gt < 80 m and the
    # prediction clamped at 80 m, min depth 1e-3, Garg crop, median scaling (kills 80.0 -> 81.0
    # in the default cap). The ground truth reaches past 80 m and the prediction past 100 m.
    rng = np.random.default_rng(11)
    gts = [rng.uniform(1.0, 100.0, (40, 60)) for _ in range(2)]
    preds = [rng.uniform(1.0, 150.0, (40, 60)) for _ in range(2)]
    mean, ratios = ref.eigen_eval_ref(gts, preds)
    res = D.evaluate_depth(gts, preds)
    _close(res.mean, mean, rtol=1e-9)
    np.testing.assert_allclose(res.ratios, ratios, rtol=1e-12)


def test_evaluate_depth_scaling_before_clamping() -> None:
    # A prediction 100x too large: clamping first would flatten it at 80 m and break the ratio;
    # with the reference order the scaled prediction is exact.
    gt = np.random.default_rng(3).uniform(1, 70, (30, 40))
    res = D.evaluate_depth([gt], [gt * 100.0], crop=None)
    assert res.mean["abs_rel"] == pytest.approx(0.0, abs=1e-12)
    assert res.ratio_median == pytest.approx(0.01)


@given(seed=st.integers(0, 2**31 - 1), c=st.floats(1e-3, 1e3))
def test_evaluate_depth_median_scaling_invariance(seed: int, c: float) -> None:
    rng = np.random.default_rng(seed)
    gts, preds = _fake_kitti(rng, 2, (24, 36))
    a = D.evaluate_depth(gts, preds, crop=None)
    b = D.evaluate_depth(gts, [c * p for p in preds], crop=None)
    _close(b.mean, a.mean, rtol=1e-9, atol=1e-12)


def test_evaluate_depth_perfect_prediction() -> None:
    rng = np.random.default_rng(4)
    gts, _ = _fake_kitti(rng, 2, (375, 1242))
    preds = [np.where(g > 0, g, 1.0) for g in gts]
    res = D.evaluate_depth(gts, preds, median_scaling=False, cap=None, max_depth=1e9)
    for k in ("abs_rel", "sq_rel", "rmse", "rmse_log", "log10"):
        assert res.mean[k] == pytest.approx(0.0, abs=1e-12)
    assert res.mean["a1"] == res.mean["a2"] == res.mean["a3"] == 1.0


def test_evaluate_depth_bilinear_resize_matches_reference_and_cv2() -> None:
    rng = np.random.default_rng(5)
    gt = rng.uniform(1, 70, (13, 29))
    pred = rng.uniform(1, 70, (6, 11))
    # The resize on its own, through a crop-free, scale-free, clamp-free evaluation.
    res = D.evaluate_depth([gt], [pred], median_scaling=False, crop=None, cap=None, max_depth=1e9)
    up = ref.resize_bilinear_ref(pred, 13, 29)
    _close(res.mean, ref.depth_errors_ref(gt, up), rtol=1e-10)
    cv2 = pytest.importorskip("cv2")
    np.testing.assert_allclose(cv2.resize(pred, (29, 13), interpolation=cv2.INTER_LINEAR), up,
                               rtol=1e-6)


def test_evaluate_depth_accepts_torch_and_singleton_dims(dtype: torch.dtype) -> None:
    rng = np.random.default_rng(6)
    gts, preds = _fake_kitti(rng, 2, (20, 30))
    a = D.evaluate_depth(gts, preds)
    tg = torch.tensor(np.stack(gts), dtype=dtype)
    tp = [torch.tensor(p, dtype=dtype)[None, None] for p in preds]
    b = D.evaluate_depth(tg, tp)
    _close(b.mean, a.mean, rtol=1e-5 if dtype == torch.float32 else 1e-10)


def test_evaluate_depth_valid_range_is_open_at_both_ends() -> None:
    # Valid ground truth is min_depth < gt < max_depth: pixels exactly at 80 m (or at
    # min_depth) are left out, whatever the prediction there (kills gt < max -> <=).
    gt = np.array([[10.0, 80.0, 20.0, 1e-3, 1.005e-3]])
    pred = np.array([[10.0, 1.0, 20.0, 5.0, 1.005e-3]])
    res = D.evaluate_depth([gt], [pred], crop=None, median_scaling=False)
    assert res.mean["abs_rel"] == 0.0 and res.num_pixels.tolist() == [3]


def test_depth_evaluation_without_pixel_counts_has_none() -> None:
    # Built by hand (e.g. from a saved table) it has no per-image pixel counts: an empty array
    # (kills zeros(0) -> zeros(1) in the default).
    nan = float("nan")
    ev = D.DepthEvaluation({"abs_rel": 0.1}, {}, np.zeros(0), nan, nan, nan)
    assert ev.num_pixels.shape == (0,) and ev.num_pixels.dtype == np.int64


def test_evaluate_depth_keeps_a_one_row_map_two_dimensional() -> None:
    # Only the leading singleton dims above (H, W) are dropped: a one-row (1, W) map is an
    # image of height 1, with or without leading 1s (kills dim() > 2 -> >= 2).
    gt = np.linspace(2.0, 9.0, 8)[None]
    for pred in (2.5 * gt, 2.5 * gt[None, None]):
        res = D.evaluate_depth([gt], [pred], crop=None)
        assert res.mean["abs_rel"] == pytest.approx(0.0, abs=1e-12)
        assert res.ratio_median == pytest.approx(0.4)


def test_evaluate_depth_disparity_inverted_after_resize() -> None:
    rng = np.random.default_rng(7)
    gt = rng.uniform(1, 70, (10, 20))
    disp = rng.uniform(0.02, 1.0, (5, 10))
    res = D.evaluate_depth([gt], [disp], disparity=True, crop=None, median_scaling=False, cap=None)
    depth = 1.0 / ref.resize_bilinear_ref(disp, 10, 20)
    mean, _ = ref.eigen_eval_ref([gt], [depth], cap=None, crop=None, median_scaling=False)
    _close(res.mean, mean)


def test_evaluate_depth_bad_input() -> None:
    g = np.ones((10, 10))
    with pytest.raises(ValueError, match="preds"):
        D.evaluate_depth([g], [g, g])
    with pytest.raises(ValueError, match="gts"):
        D.evaluate_depth([], [])
    with pytest.raises(ValueError, match="crop"):
        D.evaluate_depth([g], [g], crop="center")
    with pytest.raises(ValueError, match=r"preds\[0\]"):
        D.evaluate_depth([g], [np.ones((5, 5))], resize=False)
    with pytest.raises(ValueError, match=r"gts\[0\]"):
        D.evaluate_depth([np.ones((2, 3, 4))], [g])
    with pytest.raises(ValueError, match="gts"):  # no valid pixel
        D.evaluate_depth([np.zeros((10, 10))], [g])
    with pytest.raises(ValueError, match="cap"):
        D.evaluate_depth([g], [g], cap=0.0)
    # both bounds must lie strictly above min_depth: equal is refused by the bound's name
    with pytest.raises(ValueError, match=r"^cap: expected a value above min_depth \(0.5\), got 0.5$"):
        D.evaluate_depth([g], [g], cap=0.5, min_depth=0.5)
    with pytest.raises(ValueError, match=r"^max_depth: expected a value above min_depth \(0.5\)"):
        D.evaluate_depth([g], [g], cap=None, max_depth=0.5, min_depth=0.5)


# ------------------------------------------------------------------------------------ Make3D


def test_make3d_center_crop() -> None:
    img = np.arange(1704 * 2272).reshape(1704, 2272)
    out = D.make3d_center_crop(img)
    assert out.shape == (1136, 2272) and out[0, 0] == img[284, 0]
    t = D.make3d_center_crop(torch.zeros(2, 3, 1704, 2272))
    assert t.shape == (2, 3, 1136, 2272)
    with pytest.raises(ValueError, match="image"):
        D.make3d_center_crop(np.zeros((10, 100)))
    # the type error names the argument and the shape it got (kills `+` -> `-` in its message,
    # which raises a TypeError of its own)
    with pytest.raises(TypeError, match=r"^image: expected .* got ndarray of shape \(5,\)$"):
        D.make3d_center_crop(np.zeros(5))
    with pytest.raises(TypeError, match=r"^image: expected .* got list$"):
        D.make3d_center_crop([[1.0]])


@given(seed=st.integers(0, 2**31 - 1), median_scaling=st.booleans())
def test_evaluate_make3d_matches_reference(seed: int, median_scaling: bool) -> None:
    rng = np.random.default_rng(seed)
    gt = rng.uniform(0.5, 90, (55, 305))
    gt[rng.random(gt.shape) < 0.2] = 0.0
    pred = rng.uniform(0.5, 30, (int(rng.integers(10, 60)), int(rng.integers(100, 400))))
    res = D.evaluate_make3d([gt], [pred], median_scaling=median_scaling)
    g = gt[17:38]
    p = ref.resize_nearest_ref(pred, 21, 305)
    m = (g > 0) & (g < 70)
    g, p = g[m], p[m]
    if median_scaling:
        p = p * np.median(g) / np.median(p)
    p = np.clip(p, 1e-3, 70)
    _close(res.mean, ref.depth_errors_ref(g, p), rtol=1e-9)


def test_evaluate_make3d_clamps_near_zero_predictions_to_1e_3() -> None:
    # Predictions that median scaling leaves below 1 mm are clamped to clamp_min = 1e-3 m by
    # default (the protocol's), not to some other small floor (kills 1e-3 -> 1.01e-3).
    gt = np.full((55, 305), 10.0)
    pred = np.full((55, 305), 5.0)
    pred[:, :100] = 1e-9
    res = D.evaluate_make3d([gt], [pred], median_scaling=False)
    p = np.clip(pred[17:38], 1e-3, 70)
    _close(res.mean, ref.depth_errors_ref(gt[17:38].ravel(), p.ravel()), rtol=1e-12)


def test_make3d_borders() -> None:
    # A 2:1 image is its own crop, a 1-row crop is allowed, a zero-row one is not; the ground
    # truth may have exactly gt_rows rows, gt_rows may be 1, and gt = 70 m is not valid.
    assert D.make3d_center_crop(np.zeros((50, 100))).shape == (50, 100)
    assert D.make3d_center_crop(np.zeros((3, 3))).shape == (1, 3)
    with pytest.raises(ValueError, match="image"):
        D.make3d_center_crop(np.zeros((5, 1)))
    gt = np.full((21, 305), 10.0)
    gt[:, :5] = 70.0
    pred = np.full((21, 305), 10.0)
    pred[:, :5] = 1.0
    res = D.evaluate_make3d([gt], [pred], median_scaling=False)
    assert res.mean["abs_rel"] == 0.0 and res.num_pixels.tolist() == [21 * 300]
    res = D.evaluate_make3d([gt], [pred], gt_rows=1, median_scaling=False)
    assert res.num_pixels.tolist() == [300]


def test_evaluate_make3d_nearest_matches_cv2() -> None:
    cv2 = pytest.importorskip("cv2")
    pred = np.random.default_rng(8).uniform(1, 9, (37, 211))
    np.testing.assert_array_equal(ref.resize_nearest_ref(pred, 21, 305),
                                  cv2.resize(pred, (305, 21), interpolation=cv2.INTER_NEAREST))


def test_evaluate_make3d_bad_input() -> None:
    with pytest.raises(ValueError, match=r"gts\[0\]"):
        D.evaluate_make3d([np.ones((10, 305))], [np.ones((10, 305))])
    with pytest.raises(ValueError, match="gt_rows"):
        D.evaluate_make3d([np.ones((55, 305))], [np.ones((55, 305))], gt_rows=0)


def test_non_numeric_inputs_raise_type_error_naming_the_argument() -> None:
    with pytest.raises(TypeError, match="gt"):
        D.depth_errors("abc", np.ones(3))
    with pytest.raises(TypeError, match="pred"):
        D.depth_errors(np.ones(2), torch.ones(2, dtype=torch.complex64))
