"""Write docs/study/pose_bias.md: is the demo's pose error a constant bias or noise?

    python docs/make_pose_bias.py outputs/demo outputs/demo_seed1 outputs/demo_seed2 ...

Each argument is a finished demo ``--out`` folder (its data and the ``baseline`` and ``mask``
checkpoints). For the training drive (sequence 00) and the test drive (09) it compares the
**mean direction of travel** between consecutive frames (the translation of the target camera in
the previous camera's frame, as azimuth to the right and elevation up, in degrees) and the mean
ratio of the two steps' lengths ``|t_32| / |t_12|`` (the step to the frame ahead over the step
from the frame behind) of the truth and of each network, and scores on the test drive the
3-frame snippet ATE of

* constant straight-ahead motion (the demo's trivial row);
* **mean odometry**: the training drive's mean true motion, as one constant for every snippet
  (SfMLearner's "Mean Odom." row: it needs the training poses, which self-supervision does not
  have);
* each network, and each network's own mean prediction on the training drive as a constant
  (its bias without its per-snippet variation).

About 20 CPU-seconds per folder.
"""

from __future__ import annotations

import sys
from pathlib import Path

import numpy as np
import torch

sys.path.insert(0, str(Path(__file__).resolve().parents[1]))  # run as a script from a clone

from examples.kitti.checkpoint import load_checkpoint  # noqa: E402
from examples.kitti.evaluate_pose import predict_sequence, read_odometry_poses  # noqa: E402
from examples.kitti.pose_metrics import evaluate_sequence  # noqa: E402
from examples.kitti.trivial import straight_ahead  # noqa: E402
from geomloss.se3 import se3_exp, se3_log  # noqa: E402

RUNS = (("baseline", "baseline"), ("mask", "full objective"))


def _seed(folder: Path) -> int:
    import json

    return int(json.loads((folder / "results.json").read_text())["setting"].rsplit("seed", 1)[1])


def _direction(T: np.ndarray) -> tuple[float, float]:
    """Azimuth (right) and elevation (up) of the mean translation of ``T (K, 4, 4)``, degrees."""
    x, y, z = T[:, :3, 3].mean(0)
    return float(np.degrees(np.arctan2(x, z))), float(np.degrees(np.arctan2(-y, z)))


def _length_ratio(T_12: np.ndarray, T_32: np.ndarray) -> float:
    return float(np.mean(np.linalg.norm(T_32[:, :3, 3], axis=1)
                         / np.linalg.norm(T_12[:, :3, 3], axis=1)))


def _mean_pose(T: np.ndarray) -> np.ndarray:
    return se3_exp(se3_log(torch.from_numpy(T)).mean(0)).numpy()


def _constant(T_12: np.ndarray, T_32: np.ndarray, K: int) -> tuple[np.ndarray, np.ndarray]:
    return np.tile(_mean_pose(T_12), (K, 1, 1)), np.tile(_mean_pose(T_32), (K, 1, 1))


def _sequence(folder: Path, seq: str) -> tuple[list[Path], np.ndarray]:
    odo = folder / "data" / "odometry"
    paths = sorted((odo / "sequences" / seq / "image_2").glob("*.png"))
    return paths, read_odometry_poses(odo / "poses" / f"{seq}.txt")[: len(paths)]


def _truth(T_w: np.ndarray) -> tuple[np.ndarray, np.ndarray]:
    """``T_12, T_32`` of every snippet, as the pose network predicts them."""
    return np.linalg.inv(T_w[:-2]) @ T_w[1:-1], np.linalg.inv(T_w[2:]) @ T_w[1:-1]


def main(folders: list[str]) -> str:
    torch.set_num_threads(2)
    cpu = torch.device("cpu")
    dirs = ["| seed | drive | truth | " + " | ".join(lab for _, lab in RUNS) + " |",
            "|---|---|---|" + "---|" * len(RUNS)]
    ratios = list(dirs[:2])
    ates = ["| seed | straight-ahead | mean odometry (true, training drive) | "
            + " | ".join(f"{lab} | {lab}: its training-drive mean" for _, lab in RUNS) + " |",
            "|---|---|---|" + "---|---|" * len(RUNS)]
    for folder in sorted((Path(f) for f in folders), key=_seed):
        seed = _seed(folder)
        tag = f"{seed} (tuning)" if seed == 0 else str(seed)
        pred: dict[str, dict[str, tuple[np.ndarray, np.ndarray]]] = {}
        for config, _ in RUNS:
            model, ckpt = load_checkpoint(str(folder / "runs" / config / "checkpoint.pt"), cpu)
            model.eval()
            pred[config] = {}
            for seq in ("00", "09"):
                paths, _ = _sequence(folder, seq)
                T_12, T_32, _ = predict_sequence(model, paths, tuple(ckpt["image_size"]), cpu)
                pred[config][seq] = (T_12, T_32)
        for seq, name in (("00", "training"), ("09", "test")):
            _, T_w = _sequence(folder, seq)
            cells = [_direction(_truth(T_w)[0])] + [_direction(pred[c][seq][0]) for c, _ in RUNS]
            dirs.append(f"| {tag} | {name} | " + " | ".join(
                f"{a:+.2f}° / {e:+.2f}°" for a, e in cells) + " |")
            r = [_length_ratio(*_truth(T_w))] + [_length_ratio(*pred[c][seq]) for c, _ in RUNS]
            ratios.append(f"| {tag} | {name} | " + " | ".join(f"{v:.3f}" for v in r) + " |")
        _, T_w = _sequence(folder, "09")
        K = len(T_w) - 2

        def ate(T_12: np.ndarray, T_32: np.ndarray, T_w: np.ndarray = T_w) -> float:
            return evaluate_sequence(T_12, T_32, T_w, ape=False)["ate3_mean"]

        _, T_w00 = _sequence(folder, "00")
        row = [ate(*straight_ahead(K)), ate(*_constant(*_truth(T_w00), K))]
        for config, _ in RUNS:
            row += [ate(*pred[config]["09"]), ate(*_constant(*pred[config]["00"], K))]
        ates.append(f"| {tag} | " + " | ".join(f"{v:.4f}" for v in row) + " |")
    text = ("Mean direction of travel between consecutive frames, azimuth (right) / elevation "
            "(up):\n\n" + "\n".join(dirs) + "\n\nMean ratio of the two steps' lengths, "
            "|t_32| / |t_12|:\n\n" + "\n".join(ratios)
            + "\n\n3-frame snippet ATE on the test drive (m):\n\n"
            + "\n".join(ates) + "\n")
    return text


if __name__ == "__main__":
    if len(sys.argv) < 2:
        sys.exit(__doc__)
    out = Path(__file__).resolve().parent / "study" / "pose_bias.md"
    out.write_text(main(sys.argv[1:]))
    print(out.read_text())
