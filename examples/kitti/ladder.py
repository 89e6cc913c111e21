"""Network-free optimisation on synthetic snippets: what the objective identifies on its own.

Training a depth and a pose network asks the objective two things at once. These helpers ask
one at a time, on snippets of the synthetic generator (:mod:`examples.kitti.synthetic`), whose
true depth and poses are known:

* `free_depth` -- the per-pixel depth of a snippet with the true poses (rung (a) of the
  learning ladder): a plane sweep (the photometric error at 160 fronto-parallel planes, winner
  take all over a box window) followed by Adam on a coarse-to-fine pyramid of log-depth
  residuals under the objective;
* `free_poses` -- the two poses of a snippet from a perturbed start with the true depth
  (rung (b), and the network-free study of :mod:`examples.kitti.study`): Adam on left
  se(3) increments;
* `plane_sweep` -- rung (a)'s start, :func:`examples.kitti.cost_volume.sweep_depth` under the
  true poses (the same sweep, under a pose network's own poses, is the target of
  :func:`examples.kitti.cost_volume.cost_volume_loss` that ``train --cost-volume`` adds).

Plain Adam on per-pixel depth from a constant start lands in poor minima: the photometric
error is non-convex in the depth wherever a surface moves more than a few pixels, which is why
the sweep comes first. `load_snippets` reads frames, true poses, ``K``, GT depth (and, for the
configurations that use them, SIFT matches) of a generated data set.

Example:
    >>> import tempfile
    >>> from examples.kitti.synthetic import Inconsistency, generate
    >>> root = tempfile.mkdtemp()
    >>> _ = generate(root, frames=6, test_frames=3, size=(32, 104), lidar_azimuths=256,
    ...              inconsistency=Inconsistency(exposure=0.0, cars="none"))
    >>> s = load_snippets(root, [2, 3])
    >>> tuple(s["images"].shape), tuple(s["depths"].shape)
    ((2, 3, 3, 32, 104), (2, 3, 1, 32, 104))
"""

from __future__ import annotations

import os
from collections.abc import Sequence
from dataclasses import replace
from pathlib import Path

import cv2
import numpy as np
import torch
import torch.nn.functional as F

from examples.kitti.cost_volume import sweep_depth
from geomloss.metrics.depth import evaluate_depth
from geomloss.objective import ObjectiveConfig, snippet_losses
from geomloss.se3 import se3_exp

__all__ = [
    "load_snippets",
    "scaled_abs_rel",
    "plane_sweep",
    "free_depth",
    "perturb",
    "pose_errors",
    "free_poses",
]

TRAIN_DRIVE = "2011_09_26_drive_0001_sync"
SKY_DEPTH = 100.0  # metres given to pixels without ground truth (sky) when GT depth is used


def load_snippets(
    root: str | os.PathLike,
    targets: Sequence[int],
    drive: str = TRAIN_DRIVE,
    matches: int = 0,
) -> dict[str, torch.Tensor]:
    """Snippets ``(i-1, i, i+1)`` of a synthetic drive, with their truth.

    Returns a dict of float32 tensors: ``images (B, 3, 3, H, W)`` in [0, 1], ``T_12, T_32
    (B, 4, 4)`` (true, target into source), ``K (B, 3, 3)``, ``gt (B, 1, H, W)`` (the target's
    GT depth, 0 = sky), ``depths (B, 3, 1, H, W)`` (GT depth of the three frames, sky at
    ``SKY_DEPTH``) and, with ``matches > 0``, ``matches (B, 2, N, 4)`` / ``valid (B, 2, N)``
    of :func:`examples.kitti.matches.snippet_matches` (at most ``matches`` per pair).
    """
    root = Path(root)
    traj = np.load(root / "gt" / drive / "trajectory.npz")
    date = drive[:10]
    out: dict[str, list] = {k: [] for k in ("images", "T_12", "T_32", "gt", "depths")}
    found: list = []
    for i in targets:
        bgr = [cv2.imread(str(root / "raw" / date / drive / "image_02" / "data" / f"{j:010d}.png"))
               for j in (i - 1, i, i + 1)]
        if any(b is None for b in bgr):
            raise FileNotFoundError(f"targets: frames around {i} are missing in {root}")
        out["images"].append(np.stack([cv2.cvtColor(b, cv2.COLOR_BGR2RGB) for b in bgr]) / 255.0)
        P = traj["T_w_cam2"][[i - 1, i, i + 1]]
        out["T_12"].append(np.linalg.inv(P[0]) @ P[1])
        out["T_32"].append(np.linalg.inv(P[2]) @ P[1])
        frames = []
        for j in (i - 1, i, i + 1):
            with np.load(root / "gt" / drive / f"{j:010d}.npz") as z:
                frames.append(z["depth"].astype(np.float32)[None])
        out["gt"].append(frames[1])
        out["depths"].append(np.where(np.stack(frames) > 0, np.stack(frames), SKY_DEPTH))
        if matches:
            from examples.kitti.matches import snippet_matches

            found.append(snippet_matches(*bgr, max_matches=matches))
    s = {k: torch.tensor(np.stack(v), dtype=torch.float32) for k, v in out.items()}
    s["images"] = s["images"].permute(0, 1, 4, 2, 3).contiguous()
    s["K"] = torch.tensor(traj["K_02"], dtype=torch.float32).expand(len(targets), 3, 3)
    if matches:
        s["matches"] = torch.tensor(np.stack([m.matches for m in found]))
        s["valid"] = torch.tensor(np.stack([m.valid for m in found]))
    return s


def scaled_abs_rel(depth: torch.Tensor, gt: torch.Tensor, cap: float = 80.0) -> float:
    """Median-scaled abs_rel of ``(B, 1, H, W)`` maps: the Eigen protocol of
    `geomloss.metrics.depth.evaluate_depth` with ``cap``, without a crop."""
    res = evaluate_depth(gt[:, 0].double().numpy(), depth[:, 0].double().numpy(), cap=cap,
                         crop=None)
    return float(res.mean["abs_rel"])


def _total(config: ObjectiveConfig, s: dict[str, torch.Tensor], depths: torch.Tensor,
           T_12: torch.Tensor, T_32: torch.Tensor) -> torch.Tensor:
    return snippet_losses(config, s["images"], depths, T_12, T_32, s["K"], s.get("matches"),
                          s.get("valid"))["total"]


def plane_sweep(s: dict[str, torch.Tensor], planes: int = 160, window: int = 13,
                near: float = 1.5, far: float = 80.0) -> torch.Tensor:
    """Rung (a)'s start: the `sweep_depth` of a snippet with its true poses, ``(B, 1, H, W)``."""
    return sweep_depth(s["images"], s["T_12"], s["T_32"], s["K"], planes, window, near, far)[0]


def free_depth(s: dict[str, torch.Tensor], config: ObjectiveConfig, steps: int = 600,
               lr: float = 0.01, levels: int = 5) -> torch.Tensor:
    """Rung (a): the target depth ``(B, 1, H, W)`` that minimises ``config`` with true poses.

    Plane sweep, then Adam (cosine-annealed) on ``levels`` log-depth residual maps at
    ``H/2^k × W/2^k``, upsampled and summed: the coarse maps move whole regions, the fine ones
    edges. Only the target depth is free (a baseline-type configuration: the depth-consistency
    terms would also need the source depths).
    """
    B, _, _, H, W = s["images"].shape
    log0 = torch.log(plane_sweep(s))
    pyramid = [torch.zeros(B, 1, -(-H // 2**k), -(-W // 2**k), requires_grad=True)
               for k in range(levels)]
    opt = torch.optim.Adam(pyramid, lr=lr)
    sched = torch.optim.lr_scheduler.CosineAnnealingLR(opt, steps)

    def depth() -> torch.Tensor:
        up = [F.interpolate(p, size=(H, W), mode="bilinear", align_corners=False) for p in pyramid]
        return torch.exp(log0 + sum(up))

    for _ in range(steps):
        loss = _total(config, s, depth()[:, None].expand(B, 3, 1, H, W), s["T_12"], s["T_32"])
        opt.zero_grad()
        loss.backward()
        opt.step()
        sched.step()
    return depth().detach()


def perturb(T: torch.Tensor, generator: torch.Generator, degrees: float = 1.0,
            translation: float = 0.1) -> torch.Tensor:
    """``exp(δ) T``: a rotation of ``degrees`` about a random axis and a translation of
    ``translation × |t|`` in a random direction."""
    w = torch.randn(len(T), 3, generator=generator, dtype=T.dtype)
    v = torch.randn(len(T), 3, generator=generator, dtype=T.dtype)
    w = w / w.norm(dim=-1, keepdim=True) * np.radians(degrees)
    v = v / v.norm(dim=-1, keepdim=True) * translation * T[:, :3, 3].norm(dim=-1, keepdim=True)
    return se3_exp(torch.cat([v, w], -1)) @ T


def pose_errors(T: torch.Tensor, T_true: torch.Tensor) -> tuple[np.ndarray, np.ndarray]:
    """Rotation error and translation-direction error ``(B,)`` in degrees."""
    R = T[:, :3, :3].transpose(1, 2) @ T_true[:, :3, :3]
    cos_r = ((R.diagonal(dim1=1, dim2=2).sum(-1) - 1) / 2).clamp(-1, 1)
    a, b = T[:, :3, 3], T_true[:, :3, 3]
    cos_t = ((a * b).sum(-1) / (a.norm(dim=-1) * b.norm(dim=-1))).clamp(-1, 1)
    deg = lambda c: torch.rad2deg(torch.arccos(c)).double().numpy()  # noqa: E731
    return deg(cos_r), deg(cos_t)


def free_poses(s: dict[str, torch.Tensor], config: ObjectiveConfig, start_12: torch.Tensor,
               start_32: torch.Tensor, steps: int = 300, lr: float = 2e-3,
               ) -> tuple[torch.Tensor, torch.Tensor]:
    """Rung (b): ``T_12, T_32`` that minimise ``config`` with the true (metric) depths.

    Adam (cosine-annealed) on left increments ``T = exp(δ) T_start``. The depths are metric, so
    the paper's normalisation is switched off (it would put the translations in units of the
    mean depth); the smoothness does not depend on the pose and is dropped.
    """
    config = replace(config, normalize_depth=False, beta=0.0)
    d12 = torch.zeros(len(start_12), 6, requires_grad=True)
    d32 = torch.zeros(len(start_32), 6, requires_grad=True)
    opt = torch.optim.Adam([d12, d32], lr=lr)
    sched = torch.optim.lr_scheduler.CosineAnnealingLR(opt, steps)
    for _ in range(steps):
        loss = _total(config, s, s["depths"], se3_exp(d12) @ start_12, se3_exp(d32) @ start_32)
        opt.zero_grad()
        loss.backward()
        opt.step()
        sched.step()
    with torch.no_grad():
        return se3_exp(d12) @ start_12, se3_exp(d32) @ start_32
