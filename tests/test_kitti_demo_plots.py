"""The demo's three plots and the evaluations' two, drawn from small made-up inputs (no
training, no data set)."""

from __future__ import annotations

from pathlib import Path

import numpy as np
import pytest

pytest.importorskip("matplotlib")
pytest.importorskip("cv2")

from examples.kitti import demo, plots  # noqa: E402
from examples.kitti import evaluate_depth as ed  # noqa: E402
from examples.kitti import evaluate_pose as ep  # noqa: E402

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
    ticks = plots.depth_ticks(1.96, 161.0)
    assert ticks[0] == 1.96 and ticks[-1] == 161.0 and 10 in ticks and 2 not in ticks
    assert demo.depth_ticks is plots.depth_ticks  # still importable where it was


def _kept_figures(monkeypatch: pytest.MonkeyPatch) -> list:
    """The figures a plot function closes, kept open to look at what it drew."""
    import matplotlib.pyplot as plt

    figures: list = []
    monkeypatch.setattr(plt, "close", figures.append)
    return figures


def test_depth_grid_scales_as_the_evaluation(tmp_path: Path, monkeypatch) -> None:
    # Ground truth at twice the network size (2x2 blocks, so that both resizings agree), far top
    # to near bottom, none in the top 40 % (the sky, outside the Garg crop); the prediction is
    # the truth / 7 with the sky predicted 1 cm away. The evaluation's ratio (valid pixels in
    # the crop) recovers the 7; a median over the whole image would count the sky and scale the
    # map wrong (by a factor 2.5 here).
    h, w = 16, 52
    rng = np.random.default_rng(0)
    gts, preds = [], []
    for k in range(3):
        coarse = np.linspace(80.0 - 10 * k, 2.0, h)[:, None] * np.ones((h, w))
        coarse[: int(0.4 * h)] = 0.0
        gt = np.kron(coarse, np.ones((2, 2)))
        pred = np.where(coarse > 0, coarse / 7.0, 0.01)
        gts.append(gt)
        preds.append(pred)
    figures = _kept_figures(monkeypatch)
    path = tmp_path / "depth_grid.png"
    ed.depth_grid([rng.random((h, w, 3)) for _ in gts], preds, gts, path, "made up")
    img = _png(path)
    assert img.shape[1] > img.shape[0]  # one row per frame, the colourbar beside
    (fig,) = figures
    axes = fig.axes
    assert axes[2].get_title() == "ground truth (light blue: none)"
    assert axes[-1].get_ylabel() == "depth [m]"  # the colourbar, in metres
    for i in range(len(gts)):
        inv_pred = np.asarray(axes[3 * i + 1].images[0].get_array())
        inv_gt = axes[3 * i + 2].images[0].get_array()
        known = ~np.ma.getmaskarray(inv_gt)
        assert known.any() and not known.all()  # the sky shown as "none"
        rel = np.abs(inv_pred[known] / np.asarray(inv_gt)[known] - 1.0)
        assert np.median(rel) < 0.02
        # One scale over the ground truth's whole range, shared by the two panels.
        norm = axes[3 * i + 1].images[0].norm
        assert norm is axes[3 * i + 2].images[0].norm
        far = max(float(g.max()) for g in gts)
        assert norm.vmin == pytest.approx(1 / far) and norm.vmax == pytest.approx(1 / 2.0)


def test_evaluate_pose_trajectory_shows_the_ground_truth(tmp_path: Path, monkeypatch) -> None:
    z = np.linspace(0.0, 30.0, 40)
    gt = np.stack([0.1 * z, np.zeros_like(z), z], 1)
    aligned = gt + np.array([0.05, 0.0, 0.0])
    errors = np.linspace(0.2, 0.6, len(z))  # the smallest error is not 0
    figures = _kept_figures(monkeypatch)
    path = tmp_path / "trajectory_09.png"
    ep.plot_trajectory(gt, aligned, errors, path, "made up")
    _png(path)
    (fig,) = figures
    ax = fig.axes[0]
    assert ax.collections[0].get_clim() == (0.0, 0.6)  # the colour scale starts at 0
    truth = next(line for line in ax.get_lines() if line.get_label() == "ground truth")
    assert truth.get_zorder() > ax.collections[0].get_zorder()  # drawn over the estimate
    labels = [t.get_text() for t in ax.get_legend().get_texts()]
    assert labels[0].startswith("estimate") and "start" in labels
    assert "[m]" in fig.axes[1].get_ylabel()  # the colourbar's unit
    assert "stretched" in ax.get_xlabel()  # 3 m wide, 30 m long: equal axes would hide x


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


def test_demo_refuses_data_of_another_pass_count(tmp_path: Path) -> None:
    """The demo reuses its data folder only if it was generated with the same ``--passes``."""
    import json

    root = tmp_path / "data"
    for sub in ("raw", "splits/eigen_zhou/train_files.txt", "splits/eigen/test_files.txt",
                "odometry", "gt"):
        (root / sub).parent.mkdir(parents=True, exist_ok=True)
        (root / sub).mkdir() if "." not in sub else (root / sub).write_text("")
    (root / "synthetic.json").write_text(json.dumps({"passes": 2}))
    args = demo._parser().parse_args(["--out", str(tmp_path)])
    with pytest.raises(SystemExit, match="--passes 2"):
        demo._data(args, 0.0)
    args = demo._parser().parse_args(["--out", str(tmp_path), "--passes", "2"])
    assert demo._data(args, 0.0)["raw"] == root / "raw"


def test_demo_settings_reach_the_trainer(tmp_path: Path) -> None:
    """Every setting the demo prints in its table's heading is what its training runs get."""
    from examples.kitti import train as train_mod

    args = demo._parser().parse_args(["--beta", "0.02", "--alpha", "0.8", "--steps", "7"])
    cmd = demo.train_command(args, "mask", tmp_path / "dump", tmp_path / "run")
    assert cmd[1:3] == ["-m", "examples.kitti.train"]
    a = train_mod.parse_args(cmd[3:])
    config = train_mod.objective_config(a)
    assert (config.alpha, config.beta, config.depth_variant) == (0.8, 0.02, "projected")
    assert (a.config, a.steps, a.pose_net, a.lr_decay_at, a.flip) == ("mask", 7, "costs", 0.75,
                                                                       "none")
    # the demo's defaults: the smoothness weight is not the paper's
    default = train_mod.parse_args(demo.train_command(demo._parser().parse_args([]), "baseline",
                                                      tmp_path / "dump", tmp_path / "run")[3:])
    assert train_mod.objective_config(default).beta == 0.03
    assert train_mod.objective_config(train_mod.parse_args(["--data", "x"])).beta == 0.1
    # the full objective's multi-view term without its depth part, unless asked for; train's
    # default is the paper's Eq. 9
    assert not config.multiview_depth_part
    on = demo._parser().parse_args(["--multiview-depth", "on"])
    cmd = demo.train_command(on, "mask", tmp_path / "dump", tmp_path / "run")
    assert train_mod.objective_config(train_mod.parse_args(cmd[3:])).multiview_depth_part
    assert train_mod.objective_config(train_mod.parse_args(["--data", "x"])).multiview_depth_part
    # the valid mask reaches train as asked
    for choice in ("own", "shared"):
        args = demo._parser().parse_args(["--valid-mask", choice])
        cmd = demo.train_command(args, "baseline", tmp_path / "dump", tmp_path / "run")
        cfg = train_mod.objective_config(train_mod.parse_args(cmd[3:]))
        assert cfg.shared_valid == (choice == "shared")
