"""Shared test configuration: hypothesis profiles and dtype-keyed tolerances."""

from __future__ import annotations

import os
from pathlib import Path

import pytest
import torch
from hypothesis import HealthCheck, settings

# "ci" keeps the whole suite within the CI budget on a 2-core machine; "thorough" is for local
# hunting (HYPOTHESIS_PROFILE=thorough pytest).
settings.register_profile(
    "ci",
    max_examples=25,
    deadline=None,
    suppress_health_check=[HealthCheck.too_slow, HealthCheck.data_too_large],
    derandomize=True,
)
settings.register_profile(
    "dev",
    max_examples=50,
    deadline=None,
    suppress_health_check=[HealthCheck.too_slow, HealthCheck.data_too_large],
)
settings.register_profile(
    "thorough",
    max_examples=500,
    deadline=None,
    suppress_health_check=[HealthCheck.too_slow, HealthCheck.data_too_large],
)
settings.load_profile(os.environ.get("HYPOTHESIS_PROFILE", "ci"))

# Under pytest-xdist every worker gets one thread, so that two workers on a 2-core machine do
# not oversubscribe it; a plain run uses up to two.
if os.environ.get("PYTEST_XDIST_WORKER"):
    torch.set_num_threads(1)
else:
    torch.set_num_threads(max(1, min(2, torch.get_num_threads())))

# The sdist ships the library's tests (MANIFEST.in) without examples/ and docs/: a test that also
# needs one of those is marked needs_clone and skipped there. An unpacked sdist is told from a clone
# by its PKG-INFO at the root, so that in a clone a missing file still fails the test.
IN_SDIST = (Path(__file__).resolve().parents[1] / "PKG-INFO").is_file()
needs_clone = pytest.mark.skipif(
    IN_SDIST, reason="needs a clone's examples/ or docs/ (not in the sdist)"
)

# Absolute / relative tolerances keyed by dtype, as kornia's tests do.
TOLERANCES = {
    torch.float32: {"atol": 1e-4, "rtol": 1e-4},
    torch.float64: {"atol": 1e-10, "rtol": 1e-10},
}


@pytest.fixture(params=[torch.float32, torch.float64], ids=["float32", "float64"])
def dtype(request: pytest.FixtureRequest) -> torch.dtype:
    return request.param


@pytest.fixture
def tol(dtype: torch.dtype) -> dict[str, float]:
    return TOLERANCES[dtype]
