"""Benchmark: forward+backward of ``geomloss.warp.inverse_warp`` against two baselines.

* ``kornia``: ``kornia.geometry.depth.warp_frame_depth`` (same maths, align_corners=True).
* ``unfused``: the monodepth2 way (``layers.py``: ``BackprojectDepth`` → ``Project3D`` with 4×4
  matrices and homogeneous 4×HW points → permute → ``grid_sample``), reproduced below.
* ``grid_sample``: ``F.grid_sample`` alone on a ready grid — the floor every warp pays.

B = 4, 3×128×416, float32, gradients w.r.t. the source image, the depth and the pose. The three
warps run interleaved in one process (the machine's speed drifts); medians of many runs.

Run: ``python benchmarks/bench_warp.py [repeats]`` (uses 2 threads).
"""

from __future__ import annotations

import statistics
import sys
import time
from collections.abc import Callable

import numpy as np
import torch
import torch.nn as nn
import torch.nn.functional as F

from geomloss.warp import inverse_warp

B, C, H, W = 4, 3, 128, 416


# --- monodepth2 layers.py, reproduced (only the warp path; align_corners=True for parity) -----
class BackprojectDepth(nn.Module):
    """Layer to transform a depth image into a point cloud (monodepth2)."""

    def __init__(self, batch_size: int, height: int, width: int) -> None:
        super().__init__()
        self.batch_size = batch_size
        self.height = height
        self.width = width
        meshgrid = np.meshgrid(range(self.width), range(self.height), indexing="xy")
        self.id_coords = np.stack(meshgrid, axis=0).astype(np.float32)
        self.id_coords = nn.Parameter(torch.from_numpy(self.id_coords), requires_grad=False)
        self.ones = nn.Parameter(
            torch.ones(self.batch_size, 1, self.height * self.width), requires_grad=False
        )
        self.pix_coords = torch.unsqueeze(
            torch.stack([self.id_coords[0].view(-1), self.id_coords[1].view(-1)], 0), 0
        )
        self.pix_coords = self.pix_coords.repeat(batch_size, 1, 1)
        self.pix_coords = nn.Parameter(
            torch.cat([self.pix_coords, self.ones], 1), requires_grad=False
        )

    def forward(self, depth: torch.Tensor, inv_K: torch.Tensor) -> torch.Tensor:
        cam_points = torch.matmul(inv_K[:, :3, :3], self.pix_coords)
        cam_points = depth.view(self.batch_size, 1, -1) * cam_points
        cam_points = torch.cat([cam_points, self.ones], 1)
        return cam_points


class Project3D(nn.Module):
    """Layer which projects 3D points into a camera with intrinsics K and at position T."""

    def __init__(self, batch_size: int, height: int, width: int, eps: float = 1e-7) -> None:
        super().__init__()
        self.batch_size = batch_size
        self.height = height
        self.width = width
        self.eps = eps

    def forward(self, points: torch.Tensor, K: torch.Tensor, T: torch.Tensor) -> torch.Tensor:
        P = torch.matmul(K, T)[:, :3, :]
        cam_points = torch.matmul(P, points)
        pix_coords = cam_points[:, :2, :] / (cam_points[:, 2, :].unsqueeze(1) + self.eps)
        pix_coords = pix_coords.view(self.batch_size, 2, self.height, self.width)
        pix_coords = pix_coords.permute(0, 2, 3, 1)
        pix_coords[..., 0] /= self.width - 1
        pix_coords[..., 1] /= self.height - 1
        pix_coords = (pix_coords - 0.5) * 2
        return pix_coords


def _problem(seed: int = 0) -> dict[str, torch.Tensor]:
    g = torch.Generator().manual_seed(seed)
    K = torch.tensor([[241.7, 0.0, 204.9], [0.0, 246.3, 59.1], [0.0, 0.0, 1.0]]).repeat(B, 1, 1)
    K4 = torch.eye(4).repeat(B, 1, 1)
    K4[:, :3, :3] = K
    T = torch.eye(4).repeat(B, 1, 1)
    angle = 0.02
    T[:, 0, 0] = T[:, 2, 2] = np.cos(angle)
    T[:, 0, 2], T[:, 2, 0] = np.sin(angle), -np.sin(angle)
    T[:, :3, 3] = torch.tensor([0.05, -0.01, -0.3])
    return {
        "source": torch.rand(B, C, H, W, generator=g),
        "depth": torch.rand(B, 1, H, W, generator=g) * 20 + 2,
        "T": T,
        "K": K,
        "K4": K4,
        "inv_K4": torch.linalg.inv(K4),
    }


def _leaves(p: dict[str, torch.Tensor]) -> tuple[torch.Tensor, torch.Tensor, torch.Tensor]:
    """The three leaves, their gradients cleared (no copies: the clock measures the warp)."""
    for k in ("source", "depth", "T"):
        p[k].requires_grad_(True)
        p[k].grad = None
    return p["source"], p["depth"], p["T"]


def make_cases(p: dict[str, torch.Tensor]) -> dict[str, Callable[[], torch.Tensor]]:
    """Closures running forward + backward once; each returns the warped image."""
    import kornia

    backproject = BackprojectDepth(B, H, W)
    project3d = Project3D(B, H, W)
    grid = torch.rand(B, H, W, 2, generator=torch.Generator().manual_seed(1)) * 2 - 1

    def geomloss_case() -> torch.Tensor:
        source, depth, T = _leaves(p)
        image = inverse_warp(source, depth, T, p["K"]).image
        image.sum().backward()
        return image

    def kornia_case() -> torch.Tensor:
        source, depth, T = _leaves(p)
        image = kornia.geometry.depth.warp_frame_depth(source, depth, T, p["K"])
        image.sum().backward()
        return image

    def unfused_case() -> torch.Tensor:
        source, depth, T = _leaves(p)
        cam_points = backproject(depth, p["inv_K4"])
        pix_coords = project3d(cam_points, p["K4"], T)
        image = F.grid_sample(source, pix_coords, padding_mode="zeros", align_corners=True)
        image.sum().backward()
        return image

    def floor_case() -> torch.Tensor:
        source, _, _ = _leaves(p)
        g = grid.requires_grad_()
        g.grad = None
        image = F.grid_sample(source, g, padding_mode="zeros", align_corners=True)
        image.sum().backward()
        return image

    return {
        "geomloss.inverse_warp": geomloss_case,
        "kornia.warp_frame_depth": kornia_case,
        "unfused (monodepth2)": unfused_case,
        "grid_sample alone (floor)": floor_case,
    }


def run(repeats: int = 100) -> list[dict]:
    """Time every case ``repeats`` times, interleaved; return one dict per case.

    Each dict has ``name``, ``median_ms``, ``p10_ms``, ``p90_ms``, ``above_floor_ms`` (median
    minus the ``grid_sample`` floor's), the median ratios ``vs_unfused`` and ``vs_kornia``, and
    the same ratios of the 10th percentiles (``p10_vs_unfused``, ``p10_vs_kornia``), which are
    steadier on a shared machine.
    """
    p = _problem()
    cases = make_cases(p)
    # The three warps must compute the same image, or the comparison is meaningless.
    ref = cases["unfused (monodepth2)"]().detach()
    for name in ("geomloss.inverse_warp", "kornia.warp_frame_depth"):
        torch.testing.assert_close(cases[name]().detach(), ref, atol=1e-3, rtol=1e-3)
    for fn in cases.values():  # warm-up
        for _ in range(3):
            fn()
    times: dict[str, list[float]] = {name: [] for name in cases}
    for _ in range(repeats):
        for name, fn in cases.items():
            start = time.perf_counter()
            fn()
            times[name].append(time.perf_counter() - start)
    med = {name: statistics.median(ts) * 1e3 for name, ts in times.items()}
    dec = {name: statistics.quantiles(ts, n=10, method="inclusive") for name, ts in times.items()}
    p10 = {name: q[0] * 1e3 for name, q in dec.items()}
    floor, unfused = "grid_sample alone (floor)", "unfused (monodepth2)"
    kornia = "kornia.warp_frame_depth"
    return [
        {
            "name": name,
            "median_ms": med[name],
            "p10_ms": p10[name],
            "p90_ms": dec[name][-1] * 1e3,
            "above_floor_ms": med[name] - med[floor],
            "vs_unfused": med[name] / med[unfused],
            "vs_kornia": med[name] / med[kornia],
            "p10_vs_unfused": p10[name] / p10[unfused],
            "p10_vs_kornia": p10[name] / p10[kornia],
        }
        for name in times
    ]


def main() -> None:
    torch.set_num_threads(2)
    repeats = int(sys.argv[1]) if len(sys.argv) > 1 else 200
    rows = run(repeats)
    print(
        f"inverse warp, forward+backward, B={B}, {C}x{H}x{W} float32, grads w.r.t. source, "
        f"depth and pose; {torch.get_num_threads()} threads, median of {repeats}, torch "
        f"{torch.__version__}"
    )
    print(
        f"{'case':26s} {'median ms':>9s} {'p10':>7s} {'p90':>7s} {'-floor':>7s} "
        f"{'vs unfused':>10s} {'vs kornia':>9s}   (p10 ratios: unfused, kornia)"
    )
    for r in rows:
        print(
            f"{r['name']:26s} {r['median_ms']:9.2f} {r['p10_ms']:7.2f} {r['p90_ms']:7.2f} "
            f"{r['above_floor_ms']:7.2f} {r['vs_unfused']:10.2f} {r['vs_kornia']:9.2f}   "
            f"({r['p10_vs_unfused']:.2f}, {r['p10_vs_kornia']:.2f})"
        )
    print("-floor: the median minus grid_sample's alone, i.e. what the geometry adds to it")
    print("targets: geomloss <= 0.50x unfused and <= 0.30x kornia")


if __name__ == "__main__":
    main()
