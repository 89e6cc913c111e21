"""The learning ladder: does the objective identify depth and pose when nothing else is learned?

Each rung removes unknowns, on snippets rendered without photometric inconsistency (constant
exposure, no moving cars), so that a failure is the objective's or the optimiser's and not the
data's (the schemes are in `examples.kitti.ladder`; the docs page "Does the paper's claim
hold?" says what each needed and what that says about training networks):

* rung (a): free per-pixel depth of one snippet, true poses, the baseline objective;
* rung (b): free poses from a perturbed start, true depth, the baseline objective;
* rung (c): the networks overfit 8 snippets (minutes; run with ``GEOMLOSS_TEST_SLOW=1``).
"""

from __future__ import annotations

from dataclasses import replace
from pathlib import Path

import numpy as np
import pytest
import torch

from examples.kitti.ladder import (
    free_depth,
    free_poses,
    load_snippets,
    perturb,
    pose_errors,
    scaled_abs_rel,
)
from geomloss.objective import ABLATIONS


@pytest.fixture(scope="module")
def clean(tmp_path_factory: pytest.TempPathFactory) -> Path:
    from examples.kitti.synthetic import Inconsistency, generate

    root = tmp_path_factory.mktemp("clean")
    generate(root, frames=24, test_frames=3, size=(96, 320), seed=0, workers=1,
             lidar_azimuths=256, inconsistency=Inconsistency(exposure=0.0, cars="none"))
    return root


def test_rung_a_free_depth_with_true_poses(clean: Path) -> None:
    s = load_snippets(clean, [4])
    # Metric poses, so the depth keeps its metric scale (no normalisation); a smoothness weight
    # of 0.3 (3x the paper's) fills the untextured surfaces.
    config = replace(ABLATIONS["baseline"], normalize_depth=False, beta=0.3)
    depth = free_depth(s, config)
    constant = scaled_abs_rel(torch.full_like(depth, 10.0), s["gt"])
    err = scaled_abs_rel(depth, s["gt"])
    assert err <= 0.10 < constant, (err, constant)


def test_rung_b_pose_from_perturbed_start_with_true_depth(clean: Path) -> None:
    s = load_snippets(clean, [4, 10, 16])
    g = torch.Generator().manual_seed(0)
    start_12, start_32 = perturb(s["T_12"], g), perturb(s["T_32"], g)
    rot0, dir0 = pose_errors(start_12, s["T_12"])
    assert (rot0 > 0.99).all() and (dir0 > 2).all()  # the start is really off
    T_12, T_32 = free_poses(s, ABLATIONS["baseline"], start_12, start_32)
    for T, T_true in ((T_12, s["T_12"]), (T_32, s["T_32"])):
        rot, direction = pose_errors(T, T_true)
        assert np.all(rot < 0.1) and np.all(direction < 1.0), (rot, direction)
