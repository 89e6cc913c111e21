"""Evaluation apps of the KITTI example on tiny generated data (evaluate_depth, evaluate_pose)."""

from __future__ import annotations

import json
import math
from pathlib import Path

import numpy as np
import pytest

pytest.importorskip("torchvision")
cv2 = pytest.importorskip("cv2")

from examples.kitti import evaluate_depth as ed  # noqa: E402
from examples.kitti import evaluate_pose as ep  # noqa: E402
from examples.kitti import train as train_mod  # noqa: E402
from tests.test_kitti_train import make_tiny_kitti  # noqa: E402


@pytest.fixture(scope="module")
def trained(tmp_path_factory: pytest.TempPathFactory) -> dict[str, Path]:
    root = tmp_path_factory.mktemp("tiny_eval")
    paths = make_tiny_kitti(root)
    out = root / "run"
    args = train_mod.parse_args(["--data", str(paths["dump"]), "--out", str(out), "--resnet", "18",
                                 "--config", "baseline", "--steps", "1", "--batch-size", "2",
                                 "--workers", "0", "--no-progress", "--no-tensorboard"])
    train_mod.train(args)
    return {**paths, "checkpoint": out / "checkpoint.pt", "root": root}


def _png_ok(path: Path) -> None:
    img = cv2.imread(str(path))
    assert img is not None and img.shape[0] > 100 and img.shape[1] > 100
    assert img.std() > 5  # not blank


def test_read_split(tmp_path) -> None:
    f = tmp_path / "split.txt"
    f.write_text("2011_09_26/2011_09_26_drive_0002_sync 69 l\n\n2011_09_26/x_sync 0000000005 r\n")
    assert ed.read_split(f) == [("2011_09_26/2011_09_26_drive_0002_sync", "0000000069", "02"),
                                ("2011_09_26/x_sync", "0000000005", "03")]


def test_evaluate_depth_app(trained, tmp_path) -> None:
    out = tmp_path / "depth"
    res = ed.main(["--checkpoint", str(trained["checkpoint"]), "--raw", str(trained["raw"]),
                   "--split", str(trained["test_split"]), "--out", str(out), "--gt", "dense"])
    n = len(ed.read_split(trained["test_split"]))
    assert res["frames"] == n and res["gt"] == "dense" and res["ms_per_frame"] > 0
    for cap in ("cap 80 m", "cap 50 m", "no cap"):
        m = res[cap]
        assert set(m) == {"abs_rel", "sq_rel", "rmse", "rmse_log", "a1", "a2", "a3"}
        assert all(math.isfinite(v) for v in m.values())
        assert 0 <= m["a1"] <= m["a2"] <= m["a3"] <= 1 and m["abs_rel"] > 0
    assert res["cap 50 m"]["rmse"] <= res["cap 80 m"]["rmse"] + 1e-9  # fewer, nearer pixels
    saved = json.loads((out / "depth_metrics.json").read_text())
    assert saved["cap 80 m"] == pytest.approx(res["cap 80 m"])
    _png_ok(out / "depth_grid.png")


def test_evaluate_depth_velodyne_ground_truth(trained) -> None:
    # The synthetic set also has a velodyne scan: the reference protocol's sparse GT works too.
    res = ed.evaluate(str(trained["checkpoint"]), str(trained["raw"]),
                      str(trained["test_split"]), None, gt="velodyne", quiet=True)
    assert res["gt"] == "velodyne"
    assert all(math.isfinite(v) for v in res["cap 80 m"].values())


def test_evaluate_depth_perfect_prediction_is_exact(trained, monkeypatch) -> None:
    # Feed the ground truth itself at a wrong scale (and at the GT size, so nothing is resized)
    # as the prediction: median scaling must recover it exactly.
    def fake_predict(model, paths, size, device, batch_size=8):
        gts = [ed.ground_truth(trained["raw"], *_entry(p), "dense", trained["gt"]) for p in paths]
        preds = [np.where(g > 0, 0.1 * g, 1.0) for g in gts]
        return preds, [np.zeros((*size, 3))] * len(paths), 1e-3

    def _entry(p: Path) -> tuple[str, str, str]:
        return f"{p.parents[3].name}/{p.parents[2].name}", p.stem, "02"

    monkeypatch.setattr(ed, "predict_depths", fake_predict)
    res = ed.evaluate(str(trained["checkpoint"]), str(trained["raw"]),
                      str(trained["test_split"]), None, gt="dense", quiet=True)
    assert res["ratio_median"] == pytest.approx(10.0, rel=1e-9)
    for cap in ed.CAPS:
        assert res[cap]["abs_rel"] < 1e-9 and res[cap]["rmse"] < 1e-6 and res[cap]["a1"] == 1.0


def test_evaluate_pose_app(trained, tmp_path) -> None:
    out = tmp_path / "pose"
    res = ep.main(["--checkpoint", str(trained["checkpoint"]), "--odometry",
                   str(trained["odometry"]), "--sequences", "09", "--out", str(out)])
    r = res["09"]
    frames = len(list((trained["odometry"] / "sequences" / "09" / "image_2").glob("*.png")))
    assert r["frames"] == frames and r["ate3_count"] == frames - 2
    for k in ("ate3_mean", "ate3_std", "ate5_mean", "ate5_std", "ms_per_frame"):
        assert math.isfinite(r[k]) and r[k] >= 0
    assert set(r["ape"]) == {"median", "rmse", "mean", "std", "max", "scale"}
    assert json.loads((out / "pose_metrics.json").read_text())["09"]["ate3_mean"] == r["ate3_mean"]
    _png_ok(out / "trajectory_09.png")


def _se3(rng: np.random.Generator, n: int) -> np.ndarray:
    """A smooth random camera-to-world trajectory (forward motion with yaw)."""
    T = np.tile(np.eye(4), (n, 1, 1))
    yaw = np.cumsum(rng.normal(0, 0.05, n))
    T[:, 0, 0] = T[:, 2, 2] = np.cos(yaw)
    T[:, 0, 2], T[:, 2, 0] = np.sin(yaw), -np.sin(yaw)
    steps = np.stack([np.sin(yaw), rng.normal(0, 0.02, n), np.cos(yaw)], -1)
    T[:, :3, 3] = np.cumsum(steps, 0)
    return T


def test_evaluate_sequence_perfect_and_scaled_predictions() -> None:
    T_w = _se3(np.random.default_rng(0), 12)
    inv = np.linalg.inv
    T_12 = np.stack([inv(T_w[k]) @ T_w[k + 1] for k in range(10)])
    T_32 = np.stack([inv(T_w[k + 2]) @ T_w[k + 1] for k in range(10)])
    r = ep.evaluate_sequence(T_12, T_32, T_w)
    assert r["ate3_mean"] < 1e-9 and r["ate5_mean"] < 1e-9 and r["ape"]["rmse"] < 1e-9
    # Monocular scale is free: halving every translation changes nothing after alignment.
    half = T_12.copy(), T_32.copy()
    for T in half:
        T[:, :3, 3] *= 0.5
    r = ep.evaluate_sequence(*half, T_w)
    assert r["ate3_mean"] < 1e-9 and r["ate5_mean"] < 1e-9 and r["ape"]["rmse"] < 1e-9
    assert r["ape"]["scale"] == pytest.approx(2.0)
    # A wrong motion is seen.
    bad = T_12.copy()
    bad[3, :3, 3] += [0.5, 0.0, 0.0]
    assert ep.evaluate_sequence(bad, T_32, T_w)["ate3_mean"] > 1e-3
    with pytest.raises(ValueError, match="T_w"):
        ep.evaluate_sequence(T_12, T_32, T_w[:5])


def test_split_format_error_names_file_and_line(trained, tmp_path, capsys) -> None:
    split = tmp_path / "split.txt"
    split.write_text("2011_09_26/2011_09_26_drive_0002_sync 69 l\nhello world\n")
    argv = ["--checkpoint", str(trained["checkpoint"]), "--raw", str(trained["raw"]),
            "--split", str(split)]
    with pytest.raises(SystemExit) as e:
        ed.main(argv)
    assert e.value.code == 2
    err = [ln for ln in capsys.readouterr().err.splitlines() if ln.strip()]
    assert len(err) == 1 and err[0].startswith(f"error: {split}:2: "), err
    with pytest.raises(ValueError, match="split.txt:2"):  # --debug: the exception itself
        ed.main([*argv, "--debug"])


def test_missing_sequence_is_one_line_error(trained, tmp_path, capsys) -> None:
    with pytest.raises(SystemExit) as e:
        ep.main(["--checkpoint", str(trained["checkpoint"]), "--odometry",
                 str(trained["odometry"]), "--sequences", "07"])
    assert e.value.code == 2
    err = [ln for ln in capsys.readouterr().err.splitlines() if ln.strip()]
    assert len(err) == 1 and err[0].startswith("error: ") and "07" in err[0], err
