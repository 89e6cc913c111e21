"""Write docs/study/pose_generalisation.md: does the demo's pose network learn motion?

    python docs/make_pose_generalisation.py outputs/demo/data [more synthetic data roots]

For each synthetic data root (the demo writes one under ``--out``/data): the demo's pose
network (SfMLearner's widths, output x 0.1, SfMLearner's initialisation) is trained **alone**
with Adam (batch 2, learning rate 5e-4 and 5e-5 for the last quarter) on every snippet of the
training drive at 64x208, with the **true** depth of the three frames in the baseline objective
(one scale, no colour jitter): the depth cannot be what limits it. Three settings per root: the
demo's budget (1000 steps) as the demo trains; the same with a random **rotation of each source
frame** (an independent yaw, normal with σ = 1°, applied as the pure-rotation homography
``K R K⁻¹``, so the snippet shows a camera that turned by that much more; the network is never
told); and the rotation for 3000 steps.

Then it is scored on the training drive and on the test drive: the correlation and the slope of
the predicted against the true yaw of each frame pair; the **static** correlation, the same
with every snippet replaced by three copies of its target frame (no motion at all: a network
that reads motion predicts none, one that recognises places predicts the yaw as before); the
mean error of the translation direction of each output; and the 3-frame snippet ATE next to constant
straight-ahead motion's. About 8 CPU-minutes per root at 160 training frames.
"""

from __future__ import annotations

import argparse
import json
import math
import sys
from collections.abc import Callable, Iterator, Sequence
from dataclasses import replace
from pathlib import Path

import numpy as np
import torch
from torch import nn

sys.path.insert(0, str(Path(__file__).resolve().parents[1]))  # run as a script from a clone
sys.path.insert(0, str(Path(__file__).resolve().parent))

from make_pose_bound import _ate, _resized  # noqa: E402

from examples.kitti.ladder import TRAIN_DRIVE, load_snippets, pose_errors  # noqa: E402
from examples.kitti.models import SFMLEARNER_POSE_CHANNELS, PoseNet  # noqa: E402
from examples.kitti.trivial import straight_ahead  # noqa: E402
from geomloss.objective import ABLATIONS, snippet_losses  # noqa: E402
from geomloss.pinhole import pixel_grid  # noqa: E402
from geomloss.warp import sample  # noqa: E402

SIZE = (64, 208)
TEST_DRIVE = TRAIN_DRIVE.replace("_0001_", "_0002_")  # the synthetic test drive (sequence 09)
BATCH, LR = 2, 5e-4
SETTINGS = (("none", 0.0, 1000), ("rotation σ 1°", 1.0, 1000), ("rotation σ 1°", 1.0, 3000))


def _drive(root: Path, drive: str) -> dict[str, torch.Tensor]:
    frames = len(list((root / "gt" / drive).glob("0*.npz")))
    return _resized(load_snippets(root, range(1, frames - 1), drive), *SIZE)


def _yaw_deg(T: np.ndarray) -> np.ndarray:
    # The rotation about the camera's y axis (down): the car's turn, the drive's largest angle.
    return np.degrees(np.arctan2(T[:, 0, 2] - T[:, 2, 0], T[:, 0, 0] + T[:, 2, 2]))


def rotate_view(images: torch.Tensor, K: torch.Tensor,
                yaw: torch.Tensor) -> tuple[torch.Tensor, torch.Tensor]:
    """``(B, 3, H, W)`` images as seen by their camera turned by ``yaw`` (radians, ``(B,)``),
    and that turn ``(B, 4, 4)``.

    A pure rotation ``X' = R X`` maps every pixel by the homography ``K R K⁻¹`` whatever the
    depth, so the new image at ``p'`` is the old one at ``K Rᵀ K⁻¹ p'`` (borders replicated)
    and the true relative pose of the turned camera is ``R T_st``.
    """
    c, s = torch.cos(yaw), torch.sin(yaw)
    R = torch.eye(4).repeat(len(yaw), 1, 1)
    R[:, 0, 0], R[:, 0, 2], R[:, 2, 0], R[:, 2, 2] = c, s, -s, c
    H, W = images.shape[-2:]
    M = K @ R[:, :3, :3].transpose(1, 2) @ torch.linalg.inv(K)
    q = torch.einsum("bij,jhw->bihw", M, pixel_grid(H, W))
    return sample(images, q[:, :2] / q[:, 2:], padding="border"), R


def train_pose(train: dict[str, torch.Tensor], steps: int = 1000, rotate_deg: float = 0.0,
               seed: int = 0, network: Callable[[], nn.Module] | None = None) -> nn.Module:
    """The pose network (the demo's unless ``network`` builds another) trained alone."""
    torch.manual_seed(seed)
    net = PoseNet(SFMLEARNER_POSE_CHANNELS, scale=0.1) if network is None else network()
    opt = torch.optim.Adam(net.parameters(), lr=LR)
    config = replace(ABLATIONS["baseline"], num_scales=1)
    g = torch.Generator().manual_seed(seed)
    for step in range(steps):
        if step == 3 * steps // 4:
            for group in opt.param_groups:
                group["lr"] = LR / 10
        i = torch.randint(len(train["images"]), (BATCH,), generator=g)
        images, K = train["images"][i], train["K"][i]
        if rotate_deg > 0:
            # The network sees the turned sources; the loss sees the frames as they were, with
            # the network's pose turned back (T_st = Rᵀ T_s't): the replicated borders of a
            # turned view never enter the photometric error.
            seen, turns = images.clone(), []
            for src in (0, 2):
                yaw = torch.randn(BATCH, generator=g) * math.radians(rotate_deg)
                seen[:, src], R = rotate_view(images[:, src], K, yaw)
                turns.append(R)
            T_12, T_32 = net(seen)
            T_12, T_32 = turns[0].transpose(1, 2) @ T_12, turns[1].transpose(1, 2) @ T_32
        else:
            T_12, T_32 = net(images)
        loss = snippet_losses(config, images, [train["depths"][i]], T_12, T_32, K)
        opt.zero_grad(set_to_none=True)
        loss["total"].backward()
        opt.step()
    return net.eval()


@torch.no_grad()
def score(net: nn.Module, s: dict[str, torch.Tensor]) -> dict[str, float]:
    T_12, T_32 = (t.double().numpy() for t in net(s["images"]))
    static_12 = net(s["images"][:, [1, 1, 1]])[0].double().numpy()
    gt_12, gt_32 = s["T_12"].double().numpy(), s["T_32"].double().numpy()
    yaw, yaw_gt = _yaw_deg(T_12), _yaw_deg(gt_12)
    a, b = straight_ahead(len(T_12))
    return {"corr": float(np.corrcoef(yaw, yaw_gt)[0, 1]),
            "slope": float(np.polyfit(yaw_gt, yaw, 1)[0]),
            "static": float(np.corrcoef(_yaw_deg(static_12), yaw_gt)[0, 1]),
            "direction_12": float(pose_errors(*map(torch.from_numpy, (T_12, gt_12)))[1].mean()),
            "direction_32": float(pose_errors(*map(torch.from_numpy, (T_32, gt_32)))[1].mean()),
            "ate": _ate(T_12, T_32, gt_12, gt_32), "straight": _ate(a, b, gt_12, gt_32)}


def table_rows(roots: Sequence[str],
               trained: Callable[[dict[str, torch.Tensor]], Iterator[tuple[str, nn.Module]]],
               extra: Callable[[nn.Module, dict[str, torch.Tensor]], str] = lambda net, s: "",
               ) -> list[str]:
    """One table row per data root, network ``trained(train)`` yields and drive: ``| seed |
    label | drive | yaw corr. | slope | static | directions | extra(net, drive) ATE | straight |``.
    """
    rows = []
    for root in map(Path, roots):
        seed = json.loads((root / "synthetic.json").read_text())["seed"]
        train, test = _drive(root, TRAIN_DRIVE), _drive(root, TEST_DRIVE)
        for label, net in trained(train):
            for name, s in (("training", train), ("test", test)):
                r = score(net, s)
                rows.append(f"| {seed} | {label} | {name} "
                            f"| {r['corr']:.2f} | {r['slope']:.2f} | {r['static']:.2f} "
                            f"| {r['direction_12']:.2f} / {r['direction_32']:.2f} "
                            f"| {extra(net, s)}{r['ate']:.4f} | {r['straight']:.4f} |")
                print(rows[-1], flush=True)
    return rows


def main(argv: list[str] | None = None) -> str:
    p = argparse.ArgumentParser(description=__doc__.split("\n\n")[0])
    p.add_argument("roots", nargs="+", help="synthetic data roots")
    p.add_argument("--out", default=str(Path(__file__).parent / "study" / "pose_generalisation.md"))
    a = p.parse_args(argv)
    torch.set_num_threads(1)

    def trained(train: dict[str, torch.Tensor]) -> Iterator[tuple[str, nn.Module]]:
        for label, rotate, steps in SETTINGS:
            net = train_pose(train, steps, rotate)
            yield f"{len(train['images']) + 2} | {label} | {steps}", net

    lines = ["| data seed | training frames | augmentation | steps | drive | yaw correlation "
             "| yaw slope | static correlation | direction error 1←2 / 3←2 (°) "
             "| 3-frame ATE (m) | straight-ahead (m) |", "|---" * 11 + "|"]
    text = "\n".join(lines + table_rows(a.roots, trained)) + "\n"
    Path(a.out).write_text(text)
    return text


if __name__ == "__main__":
    main()
