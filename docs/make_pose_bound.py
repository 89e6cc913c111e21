"""Write docs/study/pose_bound.md: how well the baseline loss itself pins the pose, per size.

    python docs/make_pose_bound.py outputs/demo/data

The argument is a synthetic data root (the demo writes one under ``--out``/data). On 19
snippets of its training drive, the true depth and the true pose's neighbourhood: the pose that
minimises the baseline objective (``examples.kitti.ladder.free_poses``, started at the true
pose) at each training size, its rotation and translation-direction errors and its 3-frame
snippet ATE, next to the ATE of constant straight-ahead motion on the same snippets. A network
trained on this loss at a given size cannot be expected to beat the loss's own optimum there.
"""

from __future__ import annotations

import sys
from pathlib import Path

import numpy as np
import torch
import torch.nn.functional as F

sys.path.insert(0, str(Path(__file__).resolve().parents[1]))  # run as a script from a clone

from examples.kitti.ladder import free_poses, load_snippets, pose_errors  # noqa: E402
from examples.kitti.trivial import straight_ahead  # noqa: E402
from geomloss.metrics.trajectory import snippet_ate  # noqa: E402
from geomloss.objective import ABLATIONS  # noqa: E402
from geomloss.pinhole import scale_intrinsics  # noqa: E402

SIZES = ((32, 104), (64, 208))
TARGETS = list(range(5, 150, 8))


def _ate(T_12: np.ndarray, T_32: np.ndarray, gt_12: np.ndarray, gt_32: np.ndarray) -> float:
    def positions(a: np.ndarray, b: np.ndarray) -> np.ndarray:
        return np.stack([np.zeros((len(a), 3)), a[:, :3, 3], (a @ np.linalg.inv(b))[:, :3, 3]], 1)

    return float(np.mean(snippet_ate(positions(gt_12, gt_32), positions(T_12, T_32))))


def _resized(s: dict[str, torch.Tensor], H: int, W: int) -> dict[str, torch.Tensor]:
    B, _, _, H0, W0 = s["images"].shape
    out = dict(s)
    out["images"] = F.interpolate(s["images"].flatten(0, 1), size=(H, W),
                                  mode="area").unflatten(0, (B, 3))
    out["depths"] = F.interpolate(s["depths"].flatten(0, 1), size=(H, W),
                                  mode="nearest").unflatten(0, (B, 3))
    K = scale_intrinsics(s["K"], W / W0, H / H0)
    out["K"] = K
    return out


def main(root: str) -> str:
    s = load_snippets(root, TARGETS)
    gt_12, gt_32 = s["T_12"].double().numpy(), s["T_32"].double().numpy()
    a, b = straight_ahead(len(TARGETS))
    lines = [f"On {len(TARGETS)} snippets of the training drive; straight-ahead motion's "
             f"3-frame ATE there: **{_ate(a, b, gt_12, gt_32):.4f} m**.", "",
             "| size | rotation error (°) | direction error (°) | 3-frame ATE (m) |",
             "|---|---|---|---|"]
    for H, W in SIZES:
        T_12, T_32 = free_poses(_resized(s, H, W), ABLATIONS["baseline"], s["T_12"], s["T_32"])
        rot, direction = pose_errors(T_12, s["T_12"])
        ate = _ate(T_12.double().numpy(), T_32.double().numpy(), gt_12, gt_32)
        lines.append(f"| {H}×{W} | {rot.mean():.3f} | {direction.mean():.3f} | {ate:.4f} |")
        print(lines[-1], flush=True)
    text = "\n".join(lines) + "\n"
    (Path(__file__).parent / "study" / "pose_bound.md").write_text(text)
    return text


if __name__ == "__main__":
    print(main(sys.argv[1]))
