"""Hostile-input fuzz test of every public function of geomloss.

Each public function gets a builder of *valid* arguments for a batch size ``B`` and a dtype;
hypothesis then picks ``B`` (0 included), the dtype (float32/64, float16, bfloat16, int64) and a
few mutations of the arguments (wrong shape, wrong dtype, NumPy instead of a tensor, NaN, Inf,
huge values, non-contiguous memory). The contract checked:

* the call either returns or raises ``ValueError`` / ``TypeError`` (never another exception);
* with finite, moderate inputs every returned number is finite, and with huge but finite
  inputs none is NaN (overflow to ``inf`` is allowed there, a silent NaN is not);
* non-finite inputs may give non-finite outputs, but no crash.

The number of inputs tried is counted per function and in total (printed, and checked by the
last test). ``GEOMLOSS_FUZZ_EXAMPLES`` sets the examples per function (default 40: about
2 000 inputs in well under a minute on the 2-core CI machine).
"""

from __future__ import annotations

import inspect
import math
import os
from collections.abc import Callable
from pathlib import Path
from typing import Any

import numpy as np
import pytest
import torch
from hypothesis import HealthCheck, Phase, given, settings
from hypothesis import strategies as st

from geomloss import (
    consistency,
    epipolar,
    masks,
    monodepth,
    objective,
    photometric,
    pinhole,
    se3,
    warp,
)
from geomloss.metrics import depth as mdepth
from geomloss.metrics import trajectory, trajectory_io

EXAMPLES = int(os.environ.get("GEOMLOSS_FUZZ_EXAMPLES", "40"))
H, W = 5, 6
FLOATS = (torch.float32, torch.float64)
HALF = (torch.float16, torch.bfloat16)
HUGE = {torch.float32: 1e6, torch.float64: 1e12}  # products stay far from overflow

COUNTS: dict[str, int] = {}


def _K(B: int | None, dt: torch.dtype) -> torch.Tensor:
    K = torch.tensor([[6.0, 0.0, 2.5], [0.0, 5.0, 2.0], [0.0, 0.0, 1.0]], dtype=dt)
    return K if B is None else K.expand(B, 3, 3).contiguous()


def _pose(shape: tuple[int, ...], dt: torch.dtype, seed: int = 0) -> torch.Tensor:
    g = torch.Generator().manual_seed(seed)
    xi = 0.1 * torch.randn(*shape, 6, generator=g, dtype=torch.float64)
    return se3.se3_exp(xi).to(dt)


def _rand(*shape: int, dt: torch.dtype, lo: float = 0.0, hi: float = 1.0, seed: int = 0):
    g = torch.Generator().manual_seed(seed)
    return (lo + (hi - lo) * torch.rand(*shape, generator=g, dtype=torch.float64)).to(dt)


def _matches(B: int, N: int, dt: torch.dtype, lead: tuple[int, ...] = ()) -> torch.Tensor:
    lo = torch.tensor([0.0, 0.0, 0.0, 0.0], dtype=torch.float64)
    hi = torch.tensor([W - 1.0, H - 1.0, W - 1.0, H - 1.0], dtype=torch.float64)
    u = _rand(B, *lead, N, 4, dt=torch.float64, seed=3)
    return (lo + (hi - lo) * u).to(dt)


def _traj(n: int) -> np.ndarray:
    return _pose((n,), torch.float64, seed=n).numpy()


Builder = Callable[[int, torch.dtype], tuple[list[Any], dict[str, Any]]]

# name -> builder(B, dtype) -> (positional args, keyword args), all valid.
BUILDERS: dict[str, Builder] = {
    # se3: B is the leading batch dim
    "se3.so3_exp": lambda B, dt: ([_rand(B, 3, dt=dt, lo=-3, hi=3)], {}),
    "se3.so3_log": lambda B, dt: ([_pose((B,), dt)[..., :3, :3]], {}),
    "se3.se3_exp": lambda B, dt: ([_rand(B, 6, dt=dt, lo=-3, hi=3)], {}),
    "se3.se3_log": lambda B, dt: ([_pose((B,), dt)], {}),
    "se3.se3_inverse": lambda B, dt: ([_pose((B,), dt)], {}),
    "se3.transform_points": lambda B, dt: ([_pose((B,), dt), _rand(B, 4, 3, dt=dt)], {}),
    "se3.euler_to_matrix": lambda B, dt: ([_rand(B, 3, dt=dt, lo=-3, hi=3)], {}),
    "se3.pose_vec_to_matrix": lambda B, dt: ([_rand(B, 6, dt=dt, lo=-1, hi=1)], {}),
    "se3.matrix_to_pose_vec": lambda B, dt: ([_pose((B,), dt)], {}),
    "se3.triplet_pose": lambda B, dt: ([_pose((B,), dt), _pose((B,), dt, 1)], {}),
    "se3.pose_from_axis_angle": lambda B, dt: (
        [_rand(B, 3, dt=dt, lo=-3, hi=3), _rand(B, 3, dt=dt, lo=-1, hi=1, seed=1)],
        {"invert": True},
    ),
    # pinhole
    "pinhole.pixel_grid": lambda B, dt: ([H, W], {"dtype": dt}),
    "pinhole.backproject": lambda B, dt: ([_rand(B, 1, H, W, dt=dt, lo=1, hi=5), _K(B, dt)], {}),
    "pinhole.project": lambda B, dt: ([_rand(B, 3, H, W, dt=dt, lo=1, hi=5), _K(None, dt)], {}),
    "pinhole.scale_intrinsics": lambda B, dt: ([_K(B, dt), 0.5, 0.25], {}),
    "pinhole.intrinsics_from_normalized": lambda B, dt: (
        [torch.block_diag(_K(None, dt) / 6.0, torch.ones(1, 1, dtype=dt)).expand(B, 4, 4), H, W],
        {},
    ),
    "pinhole.intrinsics_3x3": lambda B, dt: (
        [torch.block_diag(_K(None, dt), torch.ones(1, 1, dtype=dt)).expand(B, 4, 4)], {}
    ),
    # warp
    "warp.inverse_warp": lambda B, dt: (
        [_rand(B, 2, H, W, dt=dt), _rand(B, 1, H, W, dt=dt, lo=1, hi=5), _pose((B,), dt),
         _K(B, dt)],
        {"padding": "border"},
    ),
    "warp.warp_image_and_depth": lambda B, dt: (
        [_rand(B, 2, H, W, dt=dt), _rand(B, 1, H, W, dt=dt, lo=1, hi=5),
         _rand(B, 1, H, W, dt=dt, lo=1, hi=5, seed=1), _pose((B,), dt), _K(B, dt)],
        {"padding": "border"},
    ),
    "warp.sample": lambda B, dt: (
        [_rand(B, 2, H, W, dt=dt), _rand(B, 2, 3, 4, dt=dt, lo=-1, hi=W)], {"padding": "border"}
    ),
    # photometric
    "photometric.ssim": lambda B, dt: ([_rand(B, 3, H, W, dt=dt), _rand(B, 3, H, W, dt=dt, seed=1)], {}),
    "photometric.photometric_error": lambda B, dt: (
        [_rand(B, 3, H, W, dt=dt), _rand(B, 3, H, W, dt=dt, seed=1)], {}
    ),
    "photometric.smoothness_loss": lambda B, dt: (
        [_rand(B, 1, H, W, dt=dt, lo=0.1, hi=1), _rand(B, 3, H, W, dt=dt)], {}
    ),
    "photometric.masked_mean": lambda B, dt: (
        [_rand(B, 2, H, W, dt=dt), _rand(B, 1, H, W, dt=torch.float64) > 0.5], {}
    ),
    # monodepth
    "monodepth.disp_to_depth": lambda B, dt: ([_rand(B, 1, H, W, dt=dt)], {"max_depth": 80.0}),
    "monodepth.min_reprojection_error": lambda B, dt: (
        [_rand(B, 3, H, W, dt=dt), [_rand(B, 3, H, W, dt=dt, seed=s) for s in (1, 2)],
         [_rand(B, 3, H, W, dt=dt, seed=s) for s in (3, 4)],
         [_rand(B, 1, H, W, dt=torch.float64, seed=s) > 0.3 for s in (5, 6)]],
        {"generator": torch.Generator().manual_seed(0)},
    ),
    # epipolar
    "epipolar.essential_matrix": lambda B, dt: ([_pose((B,), dt)], {}),
    "epipolar.symmetric_epipolar_distance": lambda B, dt: (
        [_matches(B, 4, dt), _pose((B,), dt), _K(None, dt)], {"units": "pixel"}
    ),
    "epipolar.epipolar_loss": lambda B, dt: (
        [_matches(B, 4, dt), torch.ones(B, 4, dtype=torch.bool), _pose((B,), dt), _K(B, dt)], {}
    ),
    "epipolar.reprojection_loss": lambda B, dt: (
        [_matches(B, 4, dt), torch.ones(B, 4, dtype=torch.bool),
         _rand(B, 1, H, W, dt=dt, lo=1, hi=5), _pose((B,), dt), _K(B, dt)],
        {},
    ),
    # consistency
    "consistency.normalize_depth": lambda B, dt: ([_rand(B, 1, H, W, dt=dt, lo=1, hi=5)], {}),
    "consistency.scale_ratio": lambda B, dt: (
        [_rand(B, 1, H, W, dt=dt, lo=1, hi=5), _rand(B, 1, H, W, dt=dt, lo=1, hi=5, seed=1),
         torch.ones(B, 1, H, W, dtype=torch.bool)],
        {},
    ),
    "consistency.depth_consistency_loss": lambda B, dt: (
        [_rand(B, 1, H, W, dt=dt, lo=1, hi=5), _rand(B, 1, H, W, dt=dt, lo=1, hi=5, seed=1),
         torch.ones(B, 1, H, W, dtype=torch.bool)],
        {"variant": "projected", "projected_depth": _rand(B, 1, H, W, dt=dt, lo=1, hi=5, seed=2)},
    ),
    "consistency.multiview_consistency_loss": lambda B, dt: (
        [_rand(B, 3, H, W, dt=dt), _rand(B, 3, H, W, dt=dt, seed=1),
         _rand(B, 1, H, W, dt=dt, lo=1, hi=5), _rand(B, 1, H, W, dt=dt, lo=1, hi=5, seed=1),
         _pose((B,), dt), _K(None, dt)],
        {"scale_1": _rand(B, dt=dt, lo=0.5, hi=2)},
    ),
    # masks
    "masks.error_percentile_mask": lambda B, dt: ([_rand(B, 1, H, W, dt=dt)], {}),
    "masks.gradient_percentile_mask": lambda B, dt: ([_rand(B, 3, H, W, dt=dt)], {}),
    "masks.composite_mask": lambda B, dt: (
        [_rand(B, 1, H, W, dt=dt), _rand(B, 3, H, W, dt=dt), torch.ones(B, 1, H, W, dtype=torch.bool)],
        {},
    ),
    # objective
    "objective.snippet_losses": lambda B, dt: (
        [objective.ObjectiveConfig(), _rand(B, 3, 3, H, W, dt=dt),
         _rand(B, 3, 1, H, W, dt=dt, lo=2, hi=4), _pose((B,), dt), _pose((B,), dt, 1), _K(None, dt),
         _matches(B, 3, dt, lead=(2,)), torch.ones(B, 2, 3, dtype=torch.bool)],
        {},
    ),
    # metrics (NumPy or tensors, float64 inside; B = number of values / images / poses)
    "metrics.depth.depth_errors": lambda B, dt: (
        [_rand(B + 1, dt=dt, lo=1, hi=5), _rand(B + 1, dt=dt, lo=1, hi=5, seed=1)], {}
    ),
    "metrics.depth.median_scale": lambda B, dt: (
        [_rand(B + 1, dt=dt, lo=1, hi=5), _rand(B + 1, dt=dt, lo=1, hi=5, seed=1)], {}
    ),
    "metrics.depth.crop_bounds": lambda B, dt: ([40 + B, 60], {}),
    "metrics.depth.garg_crop": lambda B, dt: ([40 + B, 60], {}),
    "metrics.depth.eigen_crop": lambda B, dt: ([40 + B, 60], {}),
    "metrics.depth.evaluate_depth": lambda B, dt: (
        [list(_rand(B, 20, 30, dt=dt, lo=1, hi=50)), list(_rand(B, 10, 15, dt=dt, lo=1, hi=50))],
        {},
    ),
    "metrics.depth.make3d_center_crop": lambda B, dt: ([_rand(B + 2, 2 * B + 4, dt=dt)], {}),
    "metrics.depth.evaluate_make3d": lambda B, dt: (
        [list(_rand(B, 55, 305, dt=dt, lo=1, hi=60)), list(_rand(B, 21, 40, dt=dt, lo=1, hi=60))],
        {},
    ),
    "metrics.trajectory.relative_poses_from_absolute": lambda B, dt: (
        [_pose((B,), dt), _pose((B,), dt, 1)], {}
    ),
    "metrics.trajectory.snippet_ate": lambda B, dt: (
        [_rand(B, 3, 3, dt=dt, lo=-1, hi=1), _rand(B, 3, 3, dt=dt, lo=-1, hi=1, seed=1)], {}
    ),
    "metrics.trajectory.snippet_rmse": lambda B, dt: (
        [_rand(B, 3, 3, dt=dt, lo=-1, hi=1), _rand(B, 3, 3, dt=dt, lo=-1, hi=1, seed=1)], {}
    ),
    "metrics.trajectory.umeyama_alignment": lambda B, dt: (
        [_rand(B + 3, 3, dt=dt, lo=-1, hi=1), _rand(B + 3, 3, dt=dt, lo=-1, hi=1, seed=1)], {}
    ),
    "metrics.trajectory.absolute_trajectory_error": lambda B, dt: (
        [_rand(B + 3, 3, dt=dt, lo=-1, hi=1), _rand(B + 3, 3, dt=dt, lo=-1, hi=1, seed=1)], {}
    ),
    "metrics.trajectory.chain_snippets": lambda B, dt: ([_pose((B,), dt), _pose((B,), dt, 1)], {}),
    "metrics.trajectory.rotation_error": lambda B, dt: ([_pose((B,), dt), _pose((B,), dt, 1)], {}),
    "metrics.trajectory_io.write_kitti": lambda B, dt: ([None, _pose((B,), dt)], {}),
    "metrics.trajectory_io.write_tum": lambda B, dt: (
        [None, _rand(B, dt=torch.float64), _pose((B,), dt)], {}
    ),
}

MODULES = {
    "se3": se3, "pinhole": pinhole, "warp": warp, "photometric": photometric,
    "monodepth": monodepth,
    "epipolar": epipolar, "consistency": consistency, "masks": masks, "objective": objective,
    "metrics.depth": mdepth, "metrics.trajectory": trajectory,
    "metrics.trajectory_io": trajectory_io,
}  # fmt: skip
# Public names that are not functions of array inputs, or are tested elsewhere:
NOT_FUZZED = {
    "warp.WarpResult", "warp.ImageDepthWarp", "objective.ObjectiveConfig",  # result / config types
    "monodepth.MinReprojection",
    "metrics.depth.DepthEvaluation", "metrics.trajectory.Alignment",
    "metrics.trajectory.APEResult", "metrics.trajectory_io.TrajectoryFormatError",
    # readers take a file, not arrays: tests/test_trajectory_io.py feeds them malformed files
    "metrics.trajectory_io.read_kitti", "metrics.trajectory_io.read_tum",
}  # fmt: skip


def _function(name: str) -> Callable[..., Any]:
    module, attr = name.rsplit(".", 1)
    return getattr(MODULES[module], attr)


def test_every_public_function_is_fuzzed() -> None:
    public = set()
    for prefix, module in MODULES.items():
        for attr in module.__all__:
            obj = getattr(module, attr)
            if inspect.isfunction(obj) or inspect.isclass(obj):
                public.add(f"{prefix}.{attr}")
    assert public - NOT_FUZZED == set(BUILDERS), public ^ (set(BUILDERS) | NOT_FUZZED)


# ----------------------------------------------------------------------------- mutations
MUTATIONS = ("numpy", "dtype", "shape", "nan", "inf", "huge", "noncontiguous", "scalar")


def _noncontiguous(x: torch.Tensor) -> torch.Tensor:
    # Same values, same shape, non-contiguous memory (a strided view of a bigger buffer).
    if x.dim() == 0:
        return x
    big = torch.stack([x, x], dim=-1)
    return big[..., 0]


def _mutate(x: torch.Tensor, kind: str, data: st.DataObject) -> Any:
    if kind == "numpy":
        return x.detach().float().numpy() if x.dtype in HALF else x.detach().numpy()
    if kind == "dtype":
        dt = data.draw(st.sampled_from([torch.int64, torch.int32, torch.bool, torch.float16,
                                        torch.bfloat16, torch.float32, torch.float64]))
        return x.to(dt)
    if kind == "shape":
        how = data.draw(st.sampled_from(["drop", "add", "grow", "shrink"]))
        if how == "drop" and x.dim() > 0:
            return x.select(-1, 0) if x.shape[-1] else x.sum(-1)
        if how == "add":
            return x[None]
        dim = data.draw(st.integers(0, max(x.dim() - 1, 0)))
        if x.dim() == 0:
            return x[None]
        if how == "grow":
            return torch.cat([x, x.narrow(dim, 0, min(1, x.shape[dim]))], dim=dim) if x.shape[dim] else x[None]
        return x.narrow(dim, 0, max(x.shape[dim] - 1, 0))
    if kind == "scalar":
        return 1.0
    if kind == "noncontiguous":
        return _noncontiguous(x)
    if not x.is_floating_point() or x.numel() == 0:
        return x
    x = x.clone()
    flat = x.view(-1)
    i = data.draw(st.integers(0, flat.numel() - 1))
    if kind == "nan":
        flat[i] = math.nan
    elif kind == "inf":
        flat[i] = data.draw(st.sampled_from([math.inf, -math.inf]))
    elif kind == "huge":
        big = HUGE.get(x.dtype, 1e3)
        if data.draw(st.booleans()):
            x = x * big
        else:
            flat[i] = data.draw(st.sampled_from([big, -big]))
    return x


def _numbers(out: Any) -> list[np.ndarray]:
    """Every number in a result (tensors, arrays, floats, dicts, tuples, dataclasses)."""
    if isinstance(out, torch.Tensor):
        return [out.detach().to(torch.float64).numpy() if out.is_floating_point() else np.zeros(1)]
    if isinstance(out, np.ndarray):
        return [out.astype(np.float64)] if out.dtype.kind in "fiub" else []
    if isinstance(out, bool | int | float | np.floating | np.integer):
        return [np.asarray(float(out))]
    if isinstance(out, dict):
        return [n for v in out.values() for n in _numbers(v)]
    if isinstance(out, tuple | list):
        return [n for v in out for n in _numbers(v)]
    if hasattr(out, "__dataclass_fields__"):
        return [n for f in out.__dataclass_fields__ for n in _numbers(getattr(out, f))]
    return []


def _finite_input(x: Any) -> bool:
    if isinstance(x, torch.Tensor):
        return not x.is_floating_point() or bool(torch.isfinite(x).all())
    if isinstance(x, np.ndarray):
        return x.dtype.kind not in "fc" or bool(np.isfinite(x).all())
    if isinstance(x, list | tuple):
        return all(_finite_input(v) for v in x)
    return True


# Found by this fuzz test and not fixed yet (strict: a fix makes the test xpass and fail, so the
# entry must then be removed). The last three, ssim, so3_exp and matrix_to_pose_vec, gave NaN on
# huge float16 inputs (squares above 65504); they compute half precision in float32 now.
KNOWN_FAILURES: set[str] = set()


def _param(name: str) -> Any:
    if name in KNOWN_FAILURES:
        return pytest.param(name, marks=pytest.mark.xfail(strict=True, reason="known NaN"))
    return name


@pytest.mark.parametrize("name", [_param(n) for n in sorted(BUILDERS)])
@settings(
    max_examples=EXAMPLES,
    deadline=None,
    derandomize=True,
    # No shrinking: a failure is reported with the input that found it, and a known failure
    # (below) costs its examples only, not minutes of shrinking.
    phases=[Phase.explicit, Phase.reuse, Phase.generate],
    suppress_health_check=[HealthCheck.too_slow, HealthCheck.data_too_large],
)
@given(data=st.data())
def test_hostile_inputs_give_an_error_or_a_finite_result(name: str, data: st.DataObject,
                                                         tmp_path_factory) -> None:
    COUNTS[name] = COUNTS.get(name, 0) + 1
    B = data.draw(st.sampled_from([0, 1, 2]), label="B")
    dt = data.draw(st.sampled_from([*FLOATS, *HALF, torch.int64]), label="dtype")
    args, kwargs = BUILDERS[name](B, dt if dt.is_floating_point else torch.float32)
    if dt == torch.int64:  # integer inputs everywhere (a TypeError, or accepted as numbers)
        args = [a.round().long() if isinstance(a, torch.Tensor) and a.is_floating_point() else a
                for a in args]
    if name.startswith("metrics.trajectory_io.write_"):
        args[0] = Path(tmp_path_factory.mktemp("io")) / "poses.txt"
    tensors = [i for i, a in enumerate(args) if isinstance(a, torch.Tensor)]
    huge = False
    if tensors:
        n_mut = data.draw(st.integers(0, 2), label="mutations")
        for _ in range(n_mut):
            i = data.draw(st.sampled_from(tensors), label="argument")
            kind = data.draw(st.sampled_from(MUTATIONS), label="mutation")
            if isinstance(args[i], torch.Tensor):
                args[i] = _mutate(args[i], kind, data)
                huge |= kind == "huge"
    finite = all(_finite_input(a) for a in args) and all(_finite_input(v) for v in kwargs.values())
    try:
        out = _function(name)(*args, **kwargs)
    except (ValueError, TypeError):
        return
    numbers = _numbers(out)
    if finite and not huge:
        for n in numbers:
            assert np.isfinite(n).all(), f"{name}: non-finite result from finite inputs"
    elif finite:
        for n in numbers:
            assert not np.isnan(n).any(), f"{name}: NaN from huge but finite inputs"


def test_fuzz_tried_enough_inputs() -> None:
    total = sum(COUNTS.values())
    print(f"fuzz: {total} inputs over {len(COUNTS)} functions")
    if not COUNTS:  # run on its own (e.g. -k, or another xdist worker ran the fuzz)
        pytest.skip("the fuzz tests did not run in this process")
    assert total >= len(COUNTS) * min(EXAMPLES, 10)
