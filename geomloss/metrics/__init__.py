"""Evaluation metrics: depth (Eigen, Make3D) and trajectories (snippet ATE, Sim(3) APE)."""

from __future__ import annotations

import importlib
from typing import Any

__all__ = ["depth", "trajectory", "trajectory_io"]


def __getattr__(name: str) -> Any:
    if name in __all__:
        module = importlib.import_module(f"geomloss.metrics.{name}")
        globals()[name] = module
        return module
    raise AttributeError(f"module 'geomloss.metrics' has no attribute {name!r}")
