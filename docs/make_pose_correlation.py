"""Write docs/study/pose_correlation.md: a pose network that sees only how the frames moved.

    python docs/make_pose_correlation.py outputs/demo/data [more synthetic data roots]

`docs/make_pose_generalisation.py` found that the demo's pose network (the three frames stacked
on the channel axis) recognises places: on three copies of one frame it predicts the yaw of the
place. This probe trains, in the same setting (alone, the *true* depth in the baseline objective
at 64x208, Adam 5e-4 then 5e-5 for the last quarter, batch 2, 1000 steps), a network that cannot
see appearance directly: a shared convolutional encoder maps every frame to unit-length
features at a quarter of the resolution, and the pose head sees only the **correlation volume**
of the target's features with each source's (the dot products at the 7x7 displacements of
±3 feature pixels, i.e. ±12 image pixels) plus the pixel coordinates. One head, shared by the
two sources, maps a source's volume to its 6 pose numbers (output x 0.1, plus a learned
constant per source), so the same place cannot give the two sources the opposite yaws the
drive needs unless the volumes differ. It is scored as in the generalisation probe, plus the
error of the ratio of the two translations' lengths, mean ``|log(r / r_true)|`` with
``r = |t_32| / |t_12|`` (constant straight-ahead motion has ``r = 1``), next to the same rows
of the demo's stacked network. About 2 CPU-minutes per network and data root on an idle core.
"""

from __future__ import annotations

import argparse
import sys
from collections.abc import Iterator
from pathlib import Path

import torch
import torch.nn.functional as F
from torch import nn

sys.path.insert(0, str(Path(__file__).resolve().parents[1]))  # run as a script from a clone
sys.path.insert(0, str(Path(__file__).resolve().parent))

from make_pose_generalisation import table_rows, train_pose  # noqa: E402

from examples.kitti.models import SFMLEARNER_POSE_CHANNELS, PoseNet  # noqa: E402
from geomloss.se3 import pose_vec_to_matrix  # noqa: E402


def _conv(cin: int, cout: int, k: int, stride: int) -> nn.Sequential:
    return nn.Sequential(nn.Conv2d(cin, cout, k, stride, k // 2), nn.ReLU(inplace=True))


class CorrelationPoseNet(nn.Module):
    """``(B, 3, 3, H, W)`` snippets -> ``T_12, T_32`` from correlation volumes only."""

    def __init__(self, radius: int = 3, scale: float = 0.1) -> None:
        super().__init__()
        self.radius, self.scale = radius, scale
        self.encoder = nn.Sequential(_conv(3, 16, 7, 2), _conv(16, 32, 5, 2),
                                     nn.Conv2d(32, 32, 3, padding=1))
        self.head = nn.Sequential(_conv((2 * radius + 1) ** 2 + 2, 64, 3, 2),
                                  _conv(64, 128, 3, 2), _conv(128, 128, 3, 2))
        self.pose_pred = nn.Conv2d(128, 6, 1)
        # One constant per source: the mean motion differs in sign between frames 1 and 3, and
        # a constant cannot recognise a place.
        self.source_bias = nn.Parameter(torch.zeros(2, 6))
        for m in self.modules():
            if isinstance(m, nn.Conv2d):  # SfMLearner's initialisation, as the demo's PoseNet
                nn.init.xavier_uniform_(m.weight)
                nn.init.zeros_(m.bias)

    def correlation(self, f_t: torch.Tensor, f_s: torch.Tensor) -> torch.Tensor:
        r, (h, w) = self.radius, f_t.shape[-2:]
        f_s = F.pad(f_s, (r, r, r, r))
        return torch.stack([(f_t * f_s[..., dy:dy + h, dx:dx + w]).sum(1)
                            for dy in range(2 * r + 1) for dx in range(2 * r + 1)], 1)

    def forward(self, images: torch.Tensor) -> tuple[torch.Tensor, torch.Tensor]:
        B = images.shape[0]
        f = F.normalize(self.encoder((images.flatten(0, 1) - 0.45) / 0.225), dim=1)
        f = f.unflatten(0, (B, 3))
        volumes = torch.cat([self.correlation(f[:, 1], f[:, 0]),
                             self.correlation(f[:, 1], f[:, 2])])  # sources 1, 3 on the batch
        h, w = volumes.shape[-2:]
        ys = torch.linspace(-1, 1, h).view(1, 1, h, 1).expand(2 * B, 1, h, w)
        xs = torch.linspace(-1, 1, w).view(1, 1, 1, w).expand(2 * B, 1, h, w)
        v = self.pose_pred(self.head(torch.cat([volumes, xs, ys], 1))).mean(dim=(2, 3))
        T = pose_vec_to_matrix(self.scale * (v.unflatten(0, (2, B)).transpose(0, 1)
                                             + self.source_bias))
        return T[:, 0], T[:, 1]


NETWORKS = {
    "stacked (the demo's)": lambda: PoseNet(SFMLEARNER_POSE_CHANNELS, scale=0.1),
    "correlation": CorrelationPoseNet,
}


@torch.no_grad()
def ratio_errors(net: nn.Module, s: dict[str, torch.Tensor]) -> tuple[float, float]:
    """Mean ``|log(r / r_true)|`` of the network and of constant speed (``r = 1``)."""
    T_12, T_32 = net(s["images"])
    r = T_32[:, :3, 3].norm(dim=1) / T_12[:, :3, 3].norm(dim=1)
    r_true = s["T_32"][:, :3, 3].norm(dim=1) / s["T_12"][:, :3, 3].norm(dim=1)
    return float((r / r_true).log().abs().mean()), float(r_true.log().abs().mean())


def main(argv: list[str] | None = None) -> str:
    p = argparse.ArgumentParser(description=__doc__.split("\n\n")[0])
    p.add_argument("roots", nargs="+", help="synthetic data roots")
    p.add_argument("--out", default=str(Path(__file__).parent / "study" / "pose_correlation.md"))
    a = p.parse_args(argv)
    torch.set_num_threads(1)
    lines = ["| data seed | pose network | drive | yaw correlation | yaw slope "
             "| static correlation | direction error 1←2 / 3←2 (°) "
             "| length-ratio error (constant speed) "
             "| 3-frame ATE (m) | straight-ahead (m) |", "|---" * 10 + "|"]

    def trained(train: dict[str, torch.Tensor]) -> Iterator[tuple[str, nn.Module]]:
        for label, make in NETWORKS.items():
            yield label, train_pose(train, 1000, network=make)

    def ratio_cell(net: nn.Module, s: dict[str, torch.Tensor]) -> str:
        ratio, constant = ratio_errors(net, s)
        return f"{ratio:.3f} ({constant:.3f}) | "

    text = "\n".join(lines + table_rows(a.roots, trained, ratio_cell)) + "\n"
    Path(a.out).write_text(text)
    return text


if __name__ == "__main__":
    main()
