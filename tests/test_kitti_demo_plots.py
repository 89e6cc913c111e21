"""The demo's three plots, drawn from small made-up inputs (no training, no data set)."""

from __future__ import annotations

from pathlib import Path

import numpy as np
import pytest

pytest.importorskip("matplotlib")
pytest.importorskip("cv2")

from examples.kitti import demo  # noqa: E402

RUNS = ("baseline", "mask")


def _results() -> dict[str, dict]:
    return {c: {"depth": {"cap 80 m": {"abs_rel": 0.3 + 0.1 * i}},
                "pose": {"ape": {"median": 0.5 + 0.1 * i}}} for i, c in enumerate(RUNS)}


def _png(path: Path) -> np.ndarray:
    import matplotlib.image

    assert path.exists() and path.stat().st_size > 10_000
    return matplotlib.image.imread(str(path))


def test_plot_depth_writes_the_grid(tmp_path: Path) -> None:
    rng = np.random.default_rng(0)
    h, w = 16, 52
    gts = []
    for _ in range(3):
        gt = np.linspace(80.0, 2.0, 2 * h)[:, None] * np.ones((2 * h, 2 * w))  # far top, near bottom
        gt[:4, : w // 2] = 0.0  # the sky: no ground truth
        gts.append(gt)
    inputs = demo.PlotInputs(
        images=[rng.random((h, w, 3)) for _ in gts], gts=gts,
        preds={c: [rng.uniform(1.0, 100.0, (h, w)) for _ in gts] for c in RUNS},
        trajectories={})
    img = _png(demo.plot_depth(inputs, _results(), tmp_path / "demo_depth.png"))
    assert img.shape[1] > img.shape[0]  # one row per frame, the colourbar beside


def test_depth_ticks_span_the_data() -> None:
    ticks = demo.depth_ticks(1.96, 161.0)
    assert ticks[0] == 1.96 and ticks[-1] == 161.0 and 10 in ticks and 2 not in ticks


def test_plot_trajectory_and_training(tmp_path: Path) -> None:
    z = np.linspace(0.0, 30.0, 40)
    gt = np.stack([0.1 * z, np.zeros_like(z), z], 1)
    traj = {c: {"gt": gt, "aligned": gt + 0.05 * (i + 1)} for i, c in enumerate(RUNS)}
    _png(demo.plot_trajectory(traj, _results(), tmp_path / "demo_trajectory.png"))
    # Histories as train writes them (one written before the terms took Eq. 10's names), the
    # full objective's with its refine stage.
    hist = {
        "baseline": [{"step": s, "photometric": 0.2, "ssim": 0.1, "total": 0.3, "stage": "main"}
                     for s in range(1, 41)],
        "mask": [{"step": s, "pixel": 0.2, "ssim": 0.1, "total": 0.4,
                  "stage": "refine" if s > 30 else "main"} for s in range(1, 41)],
    }
    _png(demo.plot_training(hist, tmp_path / "demo_training.png"))
