"""geomloss.objective: the total loss (Eq. 10) against its NumPy reference, switches, scenes."""

from __future__ import annotations

from dataclasses import fields, replace

import numpy as np
import pytest
import torch
from hypothesis import given, settings
from hypothesis import strategies as st

from geomloss.objective import ABLATIONS, TERMS, ObjectiveConfig, snippet_losses
from geomloss.se3 import pose_vec_to_matrix
from tests.reference import consistency_ref as cr
from tests.reference.isolated import run_isolated
from tests.reference.objective_ref import objective_ref

H, W = 10, 14


def _inputs(seed: int, B: int = 2, N: int = 6, dtype=torch.float64):
    """Random images, smooth positive depths, small motions and matches (some padding)."""
    g = torch.Generator().manual_seed(seed)
    images = torch.rand(B, 3, 3, H, W, generator=g, dtype=dtype)
    depths = 4 + 2 * torch.rand(B, 3, 1, H, W, generator=g, dtype=dtype)
    vec = 0.05 * torch.randn(B, 2, 6, generator=g, dtype=dtype)
    T = pose_vec_to_matrix(vec)
    K = torch.tensor(cr.intrinsics(H, W), dtype=dtype).expand(B, 3, 3).contiguous()
    lo = torch.tensor([1.0, 1.0, 1.0, 1.0], dtype=dtype)
    hi = torch.tensor([W - 2.0, H - 2.0, W - 2.0, H - 2.0], dtype=dtype)
    matches = lo + (hi - lo) * torch.rand(B, 2, N, 4, generator=g, dtype=dtype)
    valid = torch.rand(B, 2, N, generator=g) > 0.3
    valid[:, :, 0] = True
    return images, depths, T[:, 0], T[:, 1], K, matches, valid


def _np(*xs):
    return [x.detach().numpy() for x in xs]


@pytest.mark.parametrize("normalize", [True, False])
@pytest.mark.parametrize("name", ["baseline", "multiview", "mask"])
@settings(max_examples=3)
@given(seed=st.integers(0, 2**16))
def test_matches_numpy_reference(name: str, normalize: bool, seed: int) -> None:
    config = replace(ABLATIONS[name], normalize_depth=normalize)
    images, depths, T_12, T_32, K, matches, valid = _inputs(seed)
    terms = snippet_losses(config, images, depths, T_12, T_32, K, matches, valid)
    ref = objective_ref(
        *_np(images, depths, T_12, T_32, K),
        matches.numpy() if config.uses_matches else None,
        valid.numpy(),
        set(config.weights()),
        config.use_mask,
        normalize=normalize,
    )
    assert set(terms) == set(ref)
    for key, value in ref.items():
        assert terms[key].item() == pytest.approx(value, rel=1e-9, abs=1e-12), key


def test_ablation_rows_are_cumulative_and_mask_is_the_paper_default() -> None:
    names = list(ABLATIONS)
    assert names == ["baseline", "epipolar", "reprojection", "depth_consistency", "multiview", "mask"]
    enabled = [set(ABLATIONS[n].weights()) for n in names]
    assert enabled[0] == {"pixel", "ssim", "smooth"}
    for before, after in zip(enabled[:-1], enabled[1:-1], strict=False):
        assert before < after and len(after - before) == 1
    assert ABLATIONS["mask"] == ObjectiveConfig()
    assert ABLATIONS["mask"].use_mask and not ABLATIONS["multiview"].use_mask
    c = ObjectiveConfig()
    assert (c.alpha, c.beta, c.gamma_epipolar, c.gamma_reprojection, c.mu_depth, c.mu_multiview) == (
        0.15, 0.1, 0.001, 0.001, 0.1, 0.1,
    )


SWITCHES = {
    "use_epipolar": "epipolar",
    "use_reprojection": "reprojection",
    "use_depth_consistency": "depth",
    "use_multiview": "multiview",
}


@pytest.mark.parametrize("switch", list(SWITCHES))
def test_each_switch_turns_exactly_its_term_on_or_off(switch: str) -> None:
    inputs = _inputs(3)
    full = ObjectiveConfig(use_mask=False)
    on = snippet_losses(full, *inputs)
    off = snippet_losses(replace(full, **{switch: False}), *inputs)
    assert set(on) - set(off) == {SWITCHES[switch]}
    for key in off:
        if key != "total":
            assert torch.equal(on[key], off[key]), key
    for terms, config in ((on, full), (off, replace(full, **{switch: False}))):
        weights = config.weights()
        expected = sum(weights[k] * terms[k] for k in weights)
        torch.testing.assert_close(terms["total"], expected, rtol=0, atol=0)


def test_mask_switch_changes_only_masked_terms() -> None:
    inputs = _inputs(4)
    a = snippet_losses(ObjectiveConfig(use_mask=False), *inputs)
    b = snippet_losses(ObjectiveConfig(use_mask=True), *inputs)
    for key in ("epipolar", "reprojection", "smooth", "multiview"):
        assert torch.equal(a[key], b[key]), key
    for key in ("pixel", "ssim", "depth"):
        assert not torch.equal(a[key], b[key]), key


def test_weights_scale_their_terms() -> None:
    inputs = _inputs(5)
    config = ObjectiveConfig(use_mask=False)
    base = snippet_losses(config, *inputs)
    for f in ("beta", "gamma_epipolar", "gamma_reprojection", "mu_depth", "mu_multiview"):
        doubled = snippet_losses(replace(config, **{f: 2 * getattr(config, f)}), *inputs)
        term = {"beta": "smooth", "gamma_epipolar": "epipolar",
                "gamma_reprojection": "reprojection", "mu_depth": "depth",
                "mu_multiview": "multiview"}[f]
        torch.testing.assert_close(
            doubled["total"] - base["total"], getattr(config, f) * base[term]
        )


def _rigid_scene(dtype=torch.float64, H: int = 24, W: int = 32):
    """Frames 1 and 3 translated sideways from the target 2 (depths are preserved exactly by a
    sideways translation, so even the mean-aligned depth term of Eq. 8 vanishes)."""
    K = cr.intrinsics(H, W)
    T_w = {1: cr.pose([0, 0, 0], [0.25, 0.0, 0.0]), 2: np.eye(4), 3: cr.pose([0, 0, 0], [-0.25, 0, 0])}
    imgs, deps = [], []
    for f in (1, 2, 3):
        img, dep = cr.render(T_w[f], K, H, W)
        imgs.append(img)
        deps.append(dep)
    rng = np.random.default_rng(0)
    matches = np.stack([cr.scene_matches(T_w[2], T_w[s], K, H, W, 12, rng) for s in (1, 3)])
    t = lambda a: torch.tensor(np.asarray(a), dtype=dtype)  # noqa: E731
    images = t(np.stack(imgs))[None]
    depths = t(np.stack(deps))[None]
    T_12, T_32 = t(T_w[1])[None], t(T_w[3])[None]
    valid = torch.ones(1, 2, 12, dtype=torch.bool)
    return images, depths, T_12, T_32, t(K)[None], t(matches)[None], valid


def _in_mean_depth_units(T: torch.Tensor, depth_target: torch.Tensor) -> torch.Tensor:
    """The translation of ``T`` divided by the target's mean depth (the normalised units)."""
    T = T.clone()
    T[:, :3, 3] /= depth_target.mean(dim=(1, 2, 3)).view(-1, 1)
    return T


@pytest.mark.parametrize("normalize", [True, False])
def test_rigid_scene_geometric_terms_vanish_and_grow_with_pose_error(normalize: bool) -> None:
    images, depths, T_12, T_32, K, matches, valid = _rigid_scene()
    config = ObjectiveConfig(use_mask=False, normalize_depth=normalize)
    if normalize:
        # The truth of the normalised objective: translations in units of the mean target depth.
        T_12, T_32 = _in_mean_depth_units(T_12, depths[:, 1]), _in_mean_depth_units(T_32, depths[:, 1])
    true = snippet_losses(config, images, depths, T_12, T_32, K, matches, valid)
    assert true["epipolar"] < 1e-9
    # The plane's depth is not bilinear in the pixel coordinates, so sampling it at non-integer
    # matches and warped pixels leaves a residual far below a pixel / a millimetre.
    assert true["reprojection"] < 1e-3 and true["depth"] < 1e-3
    bad_12 = T_12.clone()
    step = torch.tensor([0.0, 0.08, 0.1], dtype=T_12.dtype)
    bad_12[0, :3, 3] += step / depths[:, 1].mean() if normalize else step
    bad = snippet_losses(config, images, depths, bad_12, T_32, K, matches, valid)
    for key in ("epipolar", "reprojection", "depth", "pixel"):
        assert bad[key] > 10 * true[key] + 1e-6, key
    # The multi-view term is small but not zero under the truth: bilinear resampling of the
    # rendered texture and the border pixels leave a residual; it must still grow clearly.
    assert true["multiview"] < 0.5 * bad["multiview"]


@pytest.mark.parametrize("name", list(ABLATIONS))
@settings(max_examples=4, deadline=None)
@given(seed=st.integers(0, 2**16), log_c=st.floats(-2.0, 2.0))
def test_default_objective_is_invariant_to_the_depth_scale(name: str, seed: int, log_c: float) -> None:
    """Sec. 3.3: with the paper's normalisation every term is blind to ``D → c·D``."""
    config = ABLATIONS[name]
    assert config.normalize_depth
    images, depths, T_12, T_32, K, matches, valid = _inputs(seed)
    c = 10.0**log_c
    base = snippet_losses(config, images, depths, T_12, T_32, K, matches, valid)
    scaled = snippet_losses(config, images, c * depths, T_12, T_32, K, matches, valid)
    for key, value in base.items():
        assert scaled[key].item() == pytest.approx(value.item(), rel=1e-5, abs=1e-12), key
    # Coarser scales too, each normalised by its own mean.
    two = replace(config, num_scales=2)
    coarse = depths[..., ::2, ::2] * 1.7
    a = snippet_losses(two, images, [depths, coarse], T_12, T_32, K, matches, valid)["total"]
    b = snippet_losses(two, images, [c * depths, c * coarse], T_12, T_32, K, matches, valid)["total"]
    assert b.item() == pytest.approx(a.item(), rel=1e-5)


def test_without_normalisation_the_depth_terms_follow_the_scale() -> None:
    """The switch off keeps the depths as predicted: scaling depth and translation together
    leaves the views unchanged but scales the depth-valued terms (the old behaviour)."""
    config = replace(ABLATIONS["mask"], normalize_depth=False)
    images, depths, T_12, T_32, K, matches, valid = _inputs(3)
    base = snippet_losses(config, images, depths, T_12, T_32, K, matches, valid)
    T_12s, T_32s = T_12.clone(), T_32.clone()
    T_12s[:, :3, 3] *= 10
    T_32s[:, :3, 3] *= 10
    big = snippet_losses(config, images, 10 * depths, T_12s, T_32s, K, matches, valid)
    for key in ("pixel", "ssim", "smooth", "epipolar", "reprojection"):
        assert big[key].item() == pytest.approx(base[key].item(), rel=1e-6), key
    for key in ("depth", "multiview"):
        assert big[key].item() > 1.5 * base[key].item(), key
    normalized = replace(config, normalize_depth=True)
    a = snippet_losses(normalized, images, depths, T_12, T_32, K, matches, valid)["depth"]
    b = snippet_losses(normalized, images, 10 * depths, T_12, T_32, K, matches, valid)["depth"]
    assert b.item() == pytest.approx(a.item(), rel=1e-6)


@pytest.mark.parametrize(
    "case", ["zero_translation", "no_valid_match", "constant_depth", "behind_camera"]
)
def test_degenerate_inputs_give_finite_values_and_gradients(case: str) -> None:
    images, depths, T_12, T_32, K, matches, valid = _inputs(6, dtype=torch.float32)
    if case == "zero_translation":
        T_12, T_32 = torch.eye(4).expand(2, 4, 4), torch.eye(4).expand(2, 4, 4)
    elif case == "no_valid_match":
        valid = torch.zeros_like(valid)
    elif case == "constant_depth":
        depths = torch.full_like(depths, 3.0)
    else:
        T_12 = T_12.clone()
        T_12[:, 2, 3] = -100.0  # every target point lands far behind the source camera
    depths = depths.clone().requires_grad_()
    T_12 = T_12.clone().requires_grad_()
    terms = snippet_losses(ObjectiveConfig(), images, depths, T_12, T_32, K, matches, valid)
    for key, value in terms.items():
        assert torch.isfinite(value), key
    terms["total"].backward()
    assert torch.isfinite(depths.grad).all() and torch.isfinite(T_12.grad).all()


@pytest.mark.parametrize("name", ["baseline", "multiview", "mask"])
def test_gradcheck_total(name: str) -> None:
    images, depths, T_12, T_32, K, matches, valid = _inputs(7, B=1, N=4)
    images = images[..., :8, :9].contiguous()
    depths = depths[..., :8, :9].contiguous().requires_grad_()
    vec = (0.05 * torch.randn(2, 6, dtype=torch.float64, generator=torch.Generator().manual_seed(1)))
    vec.requires_grad_()
    m = matches.clamp(max=6.0)

    def total(d: torch.Tensor, v: torch.Tensor) -> torch.Tensor:
        T = pose_vec_to_matrix(v)
        return snippet_losses(ABLATIONS[name], images, d, T[None, 0], T[None, 1], K[:1], m, valid)[
            "total"
        ]

    # fast_mode checks random projections of the Jacobian (the full check of the 3-view
    # objective costs ~20 s per configuration for no extra coverage of the code paths).
    assert torch.autograd.gradcheck(total, (depths, vec), eps=1e-6, atol=1e-6, fast_mode=True)


def test_float32_gradients_finite_and_match_float64() -> None:
    inputs64 = list(_inputs(8))
    d64 = inputs64[1].clone().requires_grad_()
    snippet_losses(ObjectiveConfig(use_mask=False), inputs64[0], d64, *inputs64[2:])["total"].backward()
    inputs32 = [x.float() if x.is_floating_point() else x for x in _inputs(8)]
    d32 = inputs32[1].clone().requires_grad_()
    snippet_losses(ObjectiveConfig(use_mask=False), inputs32[0], d32, *inputs32[2:])["total"].backward()
    assert torch.isfinite(d32.grad).all()
    torch.testing.assert_close(d32.grad.double(), d64.grad, atol=1e-5, rtol=1e-3)


def test_multiple_scales_average_and_accept_coarse_depths() -> None:
    images, depths, T_12, T_32, K, matches, valid = _inputs(9)
    coarse = torch.nn.functional.avg_pool2d(depths.flatten(0, 1), 2).view(2, 3, 1, H // 2, W // 2)
    one = snippet_losses(ObjectiveConfig(num_scales=1), images, [depths, coarse], T_12, T_32, K,
                         matches, valid)
    two = snippet_losses(ObjectiveConfig(num_scales=2), images, [depths, coarse], T_12, T_32, K,
                         matches, valid)
    assert torch.equal(one["epipolar"], two["epipolar"])  # pose-only term: one value
    assert not torch.equal(one["pixel"], two["pixel"])
    with pytest.raises(ValueError, match="depths: expected at least num_scales=2"):
        snippet_losses(ObjectiveConfig(num_scales=2), images, depths, T_12, T_32, K, matches, valid)


def test_bad_inputs_name_the_argument() -> None:
    images, depths, T_12, T_32, K, matches, valid = _inputs(10)
    config = ObjectiveConfig()
    with pytest.raises(TypeError, match="config"):
        snippet_losses({"alpha": 0.15}, images, depths, T_12, T_32, K, matches, valid)  # type: ignore[arg-type]
    with pytest.raises(ValueError, match="images: expected shape"):
        snippet_losses(config, images[:, :2], depths, T_12, T_32, K, matches, valid)
    with pytest.raises(ValueError, match="depths: expected shape"):
        snippet_losses(config, images, depths[..., :5], T_12, T_32, K, matches, valid)
    with pytest.raises(ValueError, match="T_32: expected shape"):
        snippet_losses(config, images, depths, T_12, T_32[:, :3], K, matches, valid)
    with pytest.raises(ValueError, match="matches: required"):
        snippet_losses(config, images, depths, T_12, T_32, K)
    # either one missing is the same error (kills `or` -> `and`)
    with pytest.raises(ValueError, match="^matches: required"):
        snippet_losses(config, images, depths, T_12, T_32, K, matches, None)
    with pytest.raises(ValueError, match="^matches: required"):
        snippet_losses(config, images, depths, T_12, T_32, K, None, valid)
    with pytest.raises(TypeError, match="matches_valid: expected dtype torch.bool"):
        snippet_losses(config, images, depths, T_12, T_32, K, matches, valid.float())
    with pytest.raises(TypeError, match="K: expected dtype"):
        snippet_losses(config, images, depths, T_12, T_32, K.float(), matches, valid)
    with pytest.raises(ValueError, match="alpha: expected a value in"):
        ObjectiveConfig(alpha=1.5)
    with pytest.raises(ValueError, match="epipolar_units"):
        ObjectiveConfig(epipolar_units="metres")
    with pytest.raises(ValueError, match="num_scales"):
        ObjectiveConfig(num_scales=0)
    # a coarser scale with the wrong leading shape is named by its own index
    two = replace(config, num_scales=2)
    coarse = torch.rand(depths.shape[0] + 1, 3, 1, 4, 5, dtype=depths.dtype)  # wrong B
    with pytest.raises(ValueError, match=r"^depths\[1\]: expected"):
        snippet_losses(two, images, [depths, coarse], T_12, T_32, K, matches, valid)
    # a weight that is a bool is refused by type, not read as 0 or 1 (kills `or` -> `and`)
    with pytest.raises(TypeError, match=r"^alpha: expected a number, got bool$"):
        ObjectiveConfig(alpha=True)
    with pytest.raises(TypeError, match=r"^beta: expected a number, got str$"):
        ObjectiveConfig(beta="0.1")  # type: ignore[arg-type]
    # a bool or a float is not an int, whatever its value (kills `or` -> `and` in the check)
    for bad in (True, 2.0):
        with pytest.raises(TypeError, match=r"^num_scales: expected an int, got (bool|float)$"):
            ObjectiveConfig(num_scales=bad)


@pytest.mark.parametrize("name", ["alpha", "beta", "gamma_epipolar", "gamma_reprojection",
                                  "mu_depth", "mu_multiview", "sigma_e", "sigma_g"])
def test_config_ranges_include_their_ends(name: str) -> None:
    """Every weight accepts exactly 0 and refuses the smallest negative number; alpha accepts
    exactly 1 and the percentiles exactly 100, and just above is refused."""
    assert getattr(ObjectiveConfig(**{name: 0}), name) == 0
    assert getattr(ObjectiveConfig(**{name: 0.0}), name) == 0.0
    with pytest.raises(ValueError, match=rf"^{name}: expected a non-negative value, got -5e-324$"):
        ObjectiveConfig(**{name: -5e-324})
    top = {"alpha": 1.0, "sigma_e": 100.0, "sigma_g": 100.0}.get(name)
    if top is not None:
        assert getattr(ObjectiveConfig(**{name: top}), name) == top
        with pytest.raises(ValueError, match=rf"^{name}: expected a value in "):
            ObjectiveConfig(**{name: float(np.nextafter(top, np.inf))})
    if name in ("sigma_e", "sigma_g"):
        with pytest.raises(ValueError, match=rf"^{name}: expected a value in \[0, 100\], got 100.5$"):
            ObjectiveConfig(**{name: 100.5})


@pytest.mark.parametrize("name", ["multiview", "mask"])
@pytest.mark.parametrize("seed", [3, 17])
def test_multiview_without_its_depth_part_matches_numpy_reference(name: str, seed: int) -> None:
    config = replace(ABLATIONS[name], multiview_depth_part=False)
    images, depths, T_12, T_32, K, matches, valid = _inputs(seed)
    terms = snippet_losses(config, images, depths, T_12, T_32, K, matches, valid)
    ref = objective_ref(*_np(images, depths, T_12, T_32, K), matches.numpy(), valid.numpy(),
                        set(config.weights()), config.use_mask, multiview_depth_part=False)
    assert set(terms) == set(ref)
    for key, value in ref.items():
        assert terms[key].item() == pytest.approx(value, rel=1e-9, abs=1e-12), key
    # only the multi-view term moves, and it drops: its depth part is not zero on these inputs
    paper = snippet_losses(ABLATIONS[name], images, depths, T_12, T_32, K, matches, valid)
    for key in set(terms) - {"multiview", "total"}:
        assert torch.equal(terms[key], paper[key]), key
    assert terms["multiview"] < paper["multiview"] - 1e-3


def test_multiview_depth_part_is_a_bool() -> None:
    assert ObjectiveConfig().multiview_depth_part  # the paper's Eq. 9
    for bad in (0, "False", None):
        with pytest.raises(TypeError, match=r"^multiview_depth_part: expected a bool, got "):
            ObjectiveConfig(multiview_depth_part=bad)  # type: ignore[arg-type]


def test_an_empty_list_of_depths_is_refused() -> None:
    images, depths, T_12, T_32, K, matches, valid = _inputs(10)
    for empty in ([], ()):
        with pytest.raises(TypeError, match=r"^depths: expected a tensor \(B, 3, 1, H, W\) or a "
                                            r"non-empty list of them, got (list|tuple)$"):
            snippet_losses(ObjectiveConfig(), images, empty, T_12, T_32, K, matches, valid)
    # one scale in a list is the same as the bare tensor
    config = replace(ObjectiveConfig(), num_scales=1)
    a = snippet_losses(config, images, [depths], T_12, T_32, K, matches, valid)["total"]
    b = snippet_losses(config, images, depths, T_12, T_32, K, matches, valid)["total"]
    assert torch.equal(a, b)


def test_ties_between_the_sources_go_to_frame_1() -> None:
    # monodepth2's per-pixel minimum (torch.min's first index on a tie): where both sources
    # have the same error, l1 and dssim come from frame 1 even when their parts differ
    # (kills < -> <= in the choice of the second source).
    from geomloss.objective import _min_over_sources, _View

    ones = torch.ones(1, 1, 2, 3, dtype=torch.float64)
    usable = torch.ones(1, 1, 2, 3, dtype=torch.bool)
    v1 = _View(0.25 * ones, 0.75 * ones, usable, usable, None, ones)
    v3 = _View(0.75 * ones, 0.25 * ones, usable, usable, None, ones)
    l1, dssim = _min_over_sources(ObjectiveConfig(alpha=0.5, use_mask=False), [v1, v3], None)
    assert l1.item() == 0.25 and dssim.item() == 0.75
    l1, dssim = _min_over_sources(ObjectiveConfig(alpha=0.5, use_mask=False), [v3, v1], None)
    assert l1.item() == 0.75 and dssim.item() == 0.25


def test_uses_matches_when_either_match_term_is_on() -> None:
    for epipolar, reprojection in ((True, False), (False, True), (True, True), (False, False)):
        c = ObjectiveConfig(use_epipolar=epipolar, use_reprojection=reprojection)
        assert c.uses_matches == (epipolar or reprojection)


def test_config_fields_are_documented() -> None:
    doc = ObjectiveConfig.__doc__ or ""
    for f in fields(ObjectiveConfig):
        assert f"{f.name}:" in doc, f.name
    assert set(TERMS) >= set(ObjectiveConfig().weights())


# ----------------------------------------------------------------------------- hostile input
def test_nonfinite_valid_matches_are_invalid_and_never_crash() -> None:
    # A NaN match marked valid used to reach grid_sample(padding_mode="border") in the
    # re-projection term and segfault in backward: fresh interpreter, so a regression is one
    # failing test.
    out = run_isolated(
        """
        import torch
        from geomloss.objective import ObjectiveConfig, snippet_losses
        from tests.test_objective import _inputs
        for dtype in (torch.float32, torch.float64):
            images, depths, T_12, T_32, K, matches, valid = _inputs(31, dtype=dtype)
            valid[:] = True
            bad = matches.clone()
            bad[0, 0, 0, 0] = float("nan")
            bad[1, 1, 2, 3] = float("inf")
            bad[0, 1, 3] = float("nan")
            usable = valid.clone()
            usable[0, 0, 0] = usable[1, 1, 2] = usable[0, 1, 3] = False
            depths.requires_grad_()
            T_12 = T_12.clone().requires_grad_()
            terms = snippet_losses(ObjectiveConfig(), images, depths, T_12, T_32, K, bad, valid)
            terms["total"].backward()
            assert all(torch.isfinite(v) for v in terms.values()), terms
            assert torch.isfinite(depths.grad).all() and torch.isfinite(T_12.grad).all()
            ref = snippet_losses(ObjectiveConfig(), images, depths, T_12, T_32, K, matches, usable)
            for key in ref:
                torch.testing.assert_close(terms[key], ref[key])
        print("ok")
        """
    )
    assert out.strip() == "ok"


@pytest.mark.parametrize("name", ["baseline", "mask"])
def test_empty_batch_gives_zero_terms(name: str) -> None:
    images, depths, T_12, T_32, K, matches, valid = _inputs(32, dtype=torch.float32)
    depths0 = depths[:0].clone().requires_grad_()
    for K0 in (K[0], K[:0]):
        terms = snippet_losses(
            ABLATIONS[name], images[:0], depths0, T_12[:0], T_32[:0], K0, matches[:0], valid[:0]
        )
        assert set(terms) == set(ABLATIONS[name].weights()) | {"total"}
        for key, value in terms.items():
            assert value.shape == () and value.item() == 0.0, key
        terms["total"].backward()


def test_numpy_arguments_are_type_errors_naming_them() -> None:
    images, depths, T_12, T_32, K, matches, valid = _inputs(33, dtype=torch.float32)
    args = dict(images=images, depths=depths, T_12=T_12, T_32=T_32, K=K, matches=matches,
                matches_valid=valid)
    for name in args:
        for value in (args[name].numpy(), args[name][0].numpy()):
            bad = dict(args, **{name: value})
            with pytest.raises(TypeError, match=name):
                snippet_losses(ObjectiveConfig(), **bad)


def test_half_precision_runs_and_is_finite() -> None:
    images, depths, T_12, T_32, K, matches, valid = _inputs(34, dtype=torch.float32)
    ref = snippet_losses(ABLATIONS["multiview"], images, depths, T_12, T_32, K, matches, valid)
    for half in (torch.float16, torch.bfloat16):
        xs = [x.to(half) for x in (images, depths, T_12, T_32, K, matches)]
        xs[1].requires_grad_()
        terms = snippet_losses(ABLATIONS["multiview"], *xs, valid)
        terms["total"].backward()
        assert all(torch.isfinite(v) for v in terms.values()), (half, terms)
        assert torch.isfinite(xs[1].grad).all()
        assert abs(terms["total"].item() - ref["total"].item()) < 0.1 * ref["total"].item()


# ----------------------------------------------------------------------------- the rewrite as Eq. 10
VARIANTS = {
    "normalize_depth=False": dict(normalize_depth=False),
    "ssim_padding=valid": dict(ssim_padding="valid"),
    "projected": dict(depth_variant="projected"),
    "depth smoothness, calibrated": dict(smooth_disparity=False, epipolar_units="calibrated"),
    "two scales": dict(num_scales=2),
}


def test_valid_ssim_padding_with_a_batch_of_three() -> None:
    """The one-pixel border of ``ssim_padding="valid"`` is one mask for every snippet of any
    batch (kills a border mask of batch 2, which only broadcasts against B = 1 or 2)."""
    from tests.reference.objective_old import snippet_losses as old_snippet_losses

    images, depths, T_12, T_32, K, matches, valid = _inputs(3, B=3)
    config = ObjectiveConfig(ssim_padding="valid")
    new = snippet_losses(config, images, depths, T_12, T_32, K, matches, valid)
    old = old_snippet_losses(config, images, depths, T_12, T_32, K, matches, valid)
    assert torch.allclose(new["total"], old["total"], rtol=1e-12, atol=0)


def _compare_with_frozen_copy(config: ObjectiveConfig, dtype: torch.dtype, seed: int) -> None:
    from tests.reference.objective_old import RENAMED
    from tests.reference.objective_old import snippet_losses as old_snippet_losses

    images, depths, _, _, K, matches, valid = _inputs(seed, dtype=dtype)
    vec = 0.05 * torch.randn(2, 2, 6, generator=torch.Generator().manual_seed(seed), dtype=dtype)
    coarse = depths[..., ::2, ::2] * 1.3
    results = []
    for fn in (snippet_losses, old_snippet_losses):
        d = depths.clone().requires_grad_()
        c = coarse.clone().requires_grad_()
        v = vec.clone().requires_grad_()
        T = pose_vec_to_matrix(v)
        terms = fn(config, images, [d, c] if config.num_scales == 2 else d, T[:, 0], T[:, 1], K,
                   matches, valid)
        terms["total"].backward()
        grads = [d.grad, v.grad] + ([c.grad] if config.num_scales == 2 else [])
        results.append((terms, grads))
    (new, new_grads), (old, old_grads) = results
    assert list(new) == [RENAMED.get(k, k) for k in old]
    for key, value in old.items():
        assert torch.equal(new[RENAMED.get(key, key)], value), key
    # Without a depth term the warps are the old ones: identical gradients. With one, the image
    # (data) and the source depth are now sampled by two grid_sample calls instead of one stacked
    # call (so that the image's input gradient is not computed); the grid's gradient is then
    # scaled per call before the two are added, which moves the depth and pose gradients by
    # rounding only.
    depth_terms = config.use_depth_consistency or config.use_multiview
    tol = {torch.float32: 1e-6, torch.float64: 1e-14}[dtype] if depth_terms else 0.0
    for g_new, g_old in zip(new_grads, old_grads, strict=True):
        torch.testing.assert_close(g_new, g_old, rtol=0, atol=tol * g_old.abs().max().item())


@pytest.mark.parametrize("dtype", [torch.float32, torch.float64])
@pytest.mark.parametrize("name", list(ABLATIONS))
def test_same_values_and_gradients_as_before_the_rewrite(name: str, dtype: torch.dtype) -> None:
    """Every ablation row: the same terms (renamed keys) and gradients as the frozen old code."""
    _compare_with_frozen_copy(ABLATIONS[name], dtype, 41)


@pytest.mark.parametrize("variant", list(VARIANTS))
def test_same_values_and_gradients_as_before_the_rewrite_variants(variant: str) -> None:
    _compare_with_frozen_copy(replace(ObjectiveConfig(), **VARIANTS[variant]), torch.float64, 43)


# ----------------------------------------------------------------------------- min_reprojection
@pytest.mark.parametrize("name", ["baseline", "mask"])
@settings(max_examples=3, deadline=None)
@given(seed=st.integers(0, 2**16))
def test_min_reprojection_matches_numpy_reference(name: str, seed: int) -> None:
    config = replace(ABLATIONS[name], min_reprojection=True)
    images, depths, T_12, T_32, K, matches, valid = _inputs(seed)
    T_32 = T_32.clone()
    T_32[:, 0, 3] += 0.4  # frame 3 sees parts of the target that frame 1 does not
    terms = snippet_losses(config, images, depths, T_12, T_32, K, matches, valid)
    ref = objective_ref(*_np(images, depths, T_12, T_32, K),
                        matches.numpy() if config.uses_matches else None, valid.numpy(),
                        set(config.weights()), config.use_mask, min_reprojection=True)
    assert set(terms) == set(ref)
    for key, value in ref.items():
        assert terms[key].item() == pytest.approx(value, rel=1e-9, abs=1e-12), key


def test_min_reprojection_is_off_by_default_and_changes_only_the_photometric_terms() -> None:
    assert not ObjectiveConfig().min_reprojection
    inputs = _inputs(44)
    mean = snippet_losses(ObjectiveConfig(), *inputs)
    low = snippet_losses(replace(ObjectiveConfig(), min_reprojection=True), *inputs)
    for key in ("smooth", "epipolar", "reprojection", "depth", "multiview"):
        assert torch.equal(mean[key], low[key]), key
    for key in ("pixel", "ssim"):
        assert not torch.equal(mean[key], low[key]), key


def test_min_reprojection_of_two_identical_sources_is_their_mean() -> None:
    images, depths, T_12, _, K, matches, valid = _inputs(45)
    images = images.clone()
    images[:, 2] = images[:, 0]
    depths = depths.clone()
    depths[:, 2] = depths[:, 0]
    for name in ("baseline", "mask"):
        mean = snippet_losses(ABLATIONS[name], images, depths, T_12, T_12, K, matches, valid)
        low = snippet_losses(replace(ABLATIONS[name], min_reprojection=True), images, depths,
                             T_12, T_12, K, matches, valid)
        for key in ("pixel", "ssim"):
            torch.testing.assert_close(low[key], mean[key], rtol=1e-12, atol=0)


def _gradcheck_and_float32_gradients(config: ObjectiveConfig, seed: int, shift: float) -> None:
    """float64 gradcheck of the total through depth and both poses, and its float32 gradient
    finite and close to float64's (``shift``: added to frame 3's x translation)."""
    images, depths, T_12, T_32, K, matches, valid = _inputs(seed, B=1, N=4)
    images = images[..., :8, :9].contiguous()
    depths = depths[..., :8, :9].contiguous().requires_grad_()
    vec = 0.05 * torch.randn(2, 6, dtype=torch.float64, generator=torch.Generator().manual_seed(2))
    vec[1, 0] += shift
    vec.requires_grad_()

    def total(d: torch.Tensor, v: torch.Tensor) -> torch.Tensor:
        T = pose_vec_to_matrix(v)
        return snippet_losses(config, images, d, T[None, 0], T[None, 1], K[:1])["total"]

    assert torch.autograd.gradcheck(total, (depths, vec), eps=1e-6, atol=1e-6, fast_mode=True)
    grads = {}
    for dtype in (torch.float32, torch.float64):
        d = depths.detach().to(dtype).requires_grad_()
        T = pose_vec_to_matrix(vec.detach().to(dtype))
        snippet_losses(config, images.to(dtype), d, T[None, 0], T[None, 1],
                       K[:1].to(dtype))["total"].backward()
        grads[dtype] = d.grad
    assert torch.isfinite(grads[torch.float32]).all()
    torch.testing.assert_close(grads[torch.float32].double(), grads[torch.float64],
                               atol=1e-5, rtol=1e-3)


def test_min_reprojection_gradcheck_and_float32_gradients() -> None:
    _gradcheck_and_float32_gradients(replace(ABLATIONS["baseline"], min_reprojection=True), 46,
                                     0.0)



# ----------------------------------------------------------------------------- shared_valid
@pytest.mark.parametrize("name", ["baseline", "depth_consistency", "mask"])
@pytest.mark.parametrize("min_reprojection", [False, True])
@settings(max_examples=3, deadline=None)
@given(seed=st.integers(0, 2**16))
def test_shared_valid_matches_numpy_reference(name: str, min_reprojection: bool,
                                              seed: int) -> None:
    config = replace(ABLATIONS[name], shared_valid=True, min_reprojection=min_reprojection)
    images, depths, T_12, T_32, K, matches, valid = _inputs(seed)
    T_32 = T_32.clone()
    T_32[:, 0, 3] += 0.4  # frame 3 loses pixels of the target that frame 1 keeps
    terms = snippet_losses(config, images, depths, T_12, T_32, K, matches, valid)
    ref = objective_ref(*_np(images, depths, T_12, T_32, K),
                        matches.numpy() if config.uses_matches else None, valid.numpy(),
                        set(config.weights()), config.use_mask, min_reprojection=min_reprojection,
                        shared_valid=True)
    assert set(terms) == set(ref)
    for key, value in ref.items():
        assert terms[key].item() == pytest.approx(value, rel=1e-9, abs=1e-12), key


def test_shared_valid_is_off_by_default_and_moves_only_the_masked_terms() -> None:
    assert not ObjectiveConfig().shared_valid
    images, depths, T_12, T_32, K, matches, valid = _inputs(47)
    T_32 = T_32.clone()
    T_32[:, 0, 3] += 0.4
    own = snippet_losses(ObjectiveConfig(), images, depths, T_12, T_32, K, matches, valid)
    shared = snippet_losses(replace(ObjectiveConfig(), shared_valid=True), images, depths, T_12,
                            T_32, K, matches, valid)
    for key in ("smooth", "epipolar", "reprojection", "multiview"):
        assert torch.equal(own[key], shared[key]), key
    for key in ("pixel", "ssim", "depth"):
        assert not torch.equal(own[key], shared[key]), key
    # where both warps keep every pixel the option changes nothing, bit for bit
    inputs = _inputs(48)
    still = T_12.new_tensor(np.eye(4)).expand(2, 4, 4)
    a = snippet_losses(ObjectiveConfig(), inputs[0], inputs[1], still, still, *inputs[4:])
    b = snippet_losses(replace(ObjectiveConfig(), shared_valid=True), inputs[0], inputs[1],
                       still, still, *inputs[4:])
    for key in a:
        assert torch.equal(a[key], b[key]), key


def test_shared_valid_is_a_bool() -> None:
    for bad in (1, "True", None):
        with pytest.raises(TypeError, match=r"^shared_valid: expected a bool, got "):
            ObjectiveConfig(shared_valid=bad)  # type: ignore[arg-type]


def test_shared_valid_gradcheck_and_float32_gradients() -> None:
    # frame 3 shifted sideways: it loses a border column that frame 1 keeps
    _gradcheck_and_float32_gradients(replace(ABLATIONS["baseline"], shared_valid=True), 49, 0.3)
