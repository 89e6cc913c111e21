"""The public API: every name is importable, documented with shapes and a runnable example."""

from __future__ import annotations

import importlib
import inspect
import subprocess
import sys

import pytest

MODULES = [
    "geomloss.se3",
    "geomloss.pinhole",
    "geomloss.warp",
    "geomloss.photometric",
    "geomloss.epipolar",
    "geomloss.consistency",
    "geomloss.masks",
    "geomloss.objective",
    "geomloss.metrics.depth",
    "geomloss.metrics.trajectory",
    "geomloss.metrics.trajectory_io",
]

# The public API, documented in docs/api/: the names are part of the product.
PUBLIC_NAMES = {
    "geomloss.se3": ["so3_exp", "so3_log", "se3_exp", "se3_log", "se3_inverse", "transform_points",
                     "pose_vec_to_matrix", "matrix_to_pose_vec", "euler_to_matrix", "triplet_pose"],
    "geomloss.pinhole": ["pixel_grid", "backproject", "project", "scale_intrinsics"],
    "geomloss.warp": ["inverse_warp", "sample"],
    "geomloss.photometric": ["ssim", "photometric_error", "smoothness_loss", "masked_mean"],
    "geomloss.epipolar": ["essential_matrix", "symmetric_epipolar_distance", "epipolar_loss",
                          "reprojection_loss"],
    "geomloss.consistency": ["normalize_depth", "scale_ratio", "depth_consistency_loss",
                             "multiview_consistency_loss"],
    "geomloss.masks": ["error_percentile_mask", "gradient_percentile_mask", "composite_mask"],
    "geomloss.objective": ["ObjectiveConfig", "ABLATIONS", "snippet_losses"],
    "geomloss.metrics.depth": ["depth_errors", "median_scale", "garg_crop", "eigen_crop",
                               "evaluate_depth"],
    "geomloss.metrics.trajectory": ["snippet_ate", "umeyama_alignment",
                                    "absolute_trajectory_error", "chain_snippets",
                                    "relative_poses_from_absolute"],
}


def _public(module_name: str) -> list[tuple[str, object]]:
    module = importlib.import_module(module_name)
    assert hasattr(module, "__all__"), module_name
    return [(name, getattr(module, name)) for name in module.__all__]


@pytest.mark.parametrize("module_name", MODULES)
def test_every_public_callable_has_a_docstring_with_an_example(module_name: str) -> None:
    module = importlib.import_module(module_name)
    assert (module.__doc__ or "").strip(), f"{module_name} has no module docstring"
    for name, obj in _public(module_name):
        if not (inspect.isfunction(obj) or inspect.isclass(obj)):
            continue
        doc = inspect.getdoc(obj) or ""
        assert doc.strip(), f"{module_name}.{name} has no docstring"
        assert ">>>" in doc, f"{module_name}.{name} has no runnable example"


@pytest.mark.parametrize("module_name", list(PUBLIC_NAMES))
def test_public_names_exist(module_name: str) -> None:
    module = importlib.import_module(module_name)
    for name in PUBLIC_NAMES[module_name]:
        assert name in module.__all__, f"{module_name}.{name}"


def test_lazy_top_level_access_in_a_fresh_interpreter() -> None:
    code = "import geomloss; geomloss.se3.se3_exp; geomloss.warp.inverse_warp; print('ok')"
    out = subprocess.run([sys.executable, "-c", code], capture_output=True, text=True, check=True)
    assert out.stdout.strip() == "ok"


def test_library_never_imports_examples() -> None:
    code = (
        "import sys, geomloss\n"
        + "".join(f"import {m}\n" for m in MODULES)
        + "bad = [m for m in sys.modules if m == 'examples' or m.startswith('examples.')]\n"
        "assert not bad, bad\n"
    )
    subprocess.run([sys.executable, "-c", code], check=True)
