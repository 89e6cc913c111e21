"""Write docs/study/pose_generalisation.md: does the demo's pose network learn motion?

    python docs/make_pose_generalisation.py outputs/demo/data [more synthetic data roots]

For each synthetic data root (the demo writes one under ``--out``/data): the demo's pose
network (SfMLearner's widths, output x 0.1, SfMLearner's initialisation) is trained **alone**
for the demo's budget (1000 Adam steps of batch 2, learning rate 5e-4 and 5e-5 for the last
quarter) on every snippet of the training drive at 64x208, with the **true** depth of the three
frames in the baseline objective (one scale, no augmentation): the depth cannot be what limits
it. Then it is scored on the training drive and on the test drive: the correlation and the
slope of the predicted against the true yaw of each frame pair, and the 3-frame snippet ATE next
to constant straight-ahead motion's. About 2 CPU-minutes per root at 160 training frames.
"""

from __future__ import annotations

import argparse
import json
import sys
from dataclasses import replace
from pathlib import Path

import numpy as np
import torch

sys.path.insert(0, str(Path(__file__).resolve().parents[1]))  # run as a script from a clone
sys.path.insert(0, str(Path(__file__).resolve().parent))

from make_pose_bound import _ate, _resized  # noqa: E402

from examples.kitti.ladder import TRAIN_DRIVE, load_snippets  # noqa: E402
from examples.kitti.models import SFMLEARNER_POSE_CHANNELS, PoseNet  # noqa: E402
from examples.kitti.trivial import straight_ahead  # noqa: E402
from geomloss.objective import ABLATIONS, snippet_losses  # noqa: E402

SIZE = (64, 208)
TEST_DRIVE = TRAIN_DRIVE.replace("_0001_", "_0002_")  # the synthetic test drive (sequence 09)
STEPS, BATCH, LR = 1000, 2, 5e-4


def _drive(root: Path, drive: str) -> dict[str, torch.Tensor]:
    frames = len(list((root / "gt" / drive).glob("0*.npz")))
    return _resized(load_snippets(root, range(1, frames - 1), drive), *SIZE)


def _yaw_deg(T: np.ndarray) -> np.ndarray:
    # The rotation about the camera's y axis (down): the car's turn, the drive's largest angle.
    return np.degrees(np.arctan2(T[:, 0, 2] - T[:, 2, 0], T[:, 0, 0] + T[:, 2, 2]))


def train_pose(train: dict[str, torch.Tensor], seed: int = 0) -> PoseNet:
    torch.manual_seed(seed)
    net = PoseNet(SFMLEARNER_POSE_CHANNELS, scale=0.1)
    opt = torch.optim.Adam(net.parameters(), lr=LR)
    config = replace(ABLATIONS["baseline"], num_scales=1)
    g = torch.Generator().manual_seed(seed)
    for step in range(STEPS):
        if step == 3 * STEPS // 4:
            for group in opt.param_groups:
                group["lr"] = LR / 10
        i = torch.randint(len(train["images"]), (BATCH,), generator=g)
        images = train["images"][i]
        T_12, T_32 = net(images)
        loss = snippet_losses(config, images, [train["depths"][i]], T_12, T_32, train["K"][i])
        opt.zero_grad(set_to_none=True)
        loss["total"].backward()
        opt.step()
    return net.eval()


@torch.no_grad()
def score(net: PoseNet, s: dict[str, torch.Tensor]) -> dict[str, float]:
    T_12, T_32 = (t.double().numpy() for t in net(s["images"]))
    gt_12, gt_32 = s["T_12"].double().numpy(), s["T_32"].double().numpy()
    yaw, yaw_gt = _yaw_deg(T_12), _yaw_deg(gt_12)
    a, b = straight_ahead(len(T_12))
    return {"corr": float(np.corrcoef(yaw, yaw_gt)[0, 1]),
            "slope": float(np.polyfit(yaw_gt, yaw, 1)[0]),
            "ate": _ate(T_12, T_32, gt_12, gt_32), "straight": _ate(a, b, gt_12, gt_32)}


def main(argv: list[str] | None = None) -> str:
    p = argparse.ArgumentParser(description=__doc__.split("\n\n")[0])
    p.add_argument("roots", nargs="+", help="synthetic data roots")
    p.add_argument("--out", default=str(Path(__file__).parent / "study" / "pose_generalisation.md"))
    a = p.parse_args(argv)
    torch.set_num_threads(1)
    lines = ["| data seed | training frames | drive | yaw correlation | yaw slope "
             "| 3-frame ATE (m) | straight-ahead (m) |", "|---|---|---|---|---|---|---|"]
    for root in map(Path, a.roots):
        seed = json.loads((root / "synthetic.json").read_text())["seed"]
        train, test = _drive(root, TRAIN_DRIVE), _drive(root, TEST_DRIVE)
        net = train_pose(train)
        for name, s in (("training", train), ("test", test)):
            r = score(net, s)
            lines.append(f"| {seed} | {len(train['images']) + 2} | {name} | {r['corr']:.2f} | "
                         f"{r['slope']:.2f} | {r['ate']:.4f} | {r['straight']:.4f} |")
            print(lines[-1], flush=True)
    text = "\n".join(lines) + "\n"
    Path(a.out).write_text(text)
    return text


if __name__ == "__main__":
    main()
