"""Use geomloss in your own training loop: your networks, geomloss's objective.

Run ``python -m examples.own_loop`` (150 steps, about 35 s of CPU time). The data is a toy snippet
made with the library itself: a textured wall 8 m ahead, the camera moving 0.3 m forward per
frame, frames 1 and 3 rendered from the target frame 2 by ``inverse_warp``, and exact sparse
matches. The documentation page "Use geomloss in your own training loop" walks through it.
"""

from __future__ import annotations

import dataclasses
import sys

import torch
import torch.nn.functional as F
from torch import nn

from geomloss.objective import ABLATIONS, snippet_losses
from geomloss.se3 import pose_vec_to_matrix
from geomloss.warp import inverse_warp

B, H, W, N = 2, 48, 160, 64


def toy_snippets(seed: int = 0) -> dict[str, torch.Tensor]:
    """Frames (previous, target, next) of a fronto-parallel wall, K, and exact matches."""
    g = torch.Generator().manual_seed(seed)
    texture = torch.rand(B, 3, H // 4, W // 4, generator=g)
    target = F.interpolate(texture, (H, W), mode="bicubic", align_corners=True).clamp(0, 1)
    K = torch.tensor([[0.58 * W, 0, (W - 1) / 2], [0, 1.92 * H, (H - 1) / 2], [0, 0, 1.0]])
    K = K.expand(B, 3, 3).contiguous()
    step = torch.tensor([0.0, 0.0, 0.3, 0.0, 0.0, 0.0]).expand(B, 6)
    frames, matches = [], []
    for sign in (1.0, -1.0):  # previous frame is 0.3 m behind (+z seen from it), next ahead
        T_2s = pose_vec_to_matrix(-sign * step)  # maps source-frame points into the target frame
        depth_s = torch.full((B, 1, H, W), 8.0 + sign * 0.3)  # the wall seen from the source
        frames.append(inverse_warp(target, depth_s, T_2s, K, padding="border").image)
        T_s2 = pose_vec_to_matrix(sign * step)
        px = inverse_warp(frames[-1], torch.full((B, 1, H, W), 8.0), T_s2, K).pixels
        idx = torch.randint(0, H * W, (B, N), generator=g)
        xs = torch.stack([idx % W, idx // W], -1).float()  # target pixels (x, y)
        xs_src = px.flatten(2).gather(2, idx[:, None].expand(B, 2, N)).mT  # their source pixels
        matches.append(torch.cat([xs, xs_src], -1))
    images = torch.stack([frames[0], target, frames[1]], dim=1)
    return {"images": images, "K": K, "matches": torch.stack(matches, 1),
            "valid": torch.ones(B, 2, N, dtype=torch.bool)}


class MyDepthNet(nn.Module):  # any network that outputs positive depth works
    def __init__(self) -> None:
        super().__init__()
        self.net = nn.Sequential(nn.Conv2d(3, 32, 3, padding=1), nn.ELU(), nn.Conv2d(32, 32, 3,
                                 padding=1), nn.ELU(), nn.Conv2d(32, 1, 3, padding=1))

    def forward(self, x: torch.Tensor) -> torch.Tensor:
        return 0.1 + 20.0 * torch.sigmoid(self.net(x))  # depth in (0.1, 20.1) m


class MyPoseNet(nn.Module):  # three stacked frames -> two 6-DoF vectors
    def __init__(self) -> None:
        super().__init__()
        self.net = nn.Sequential(nn.Conv2d(9, 32, 7, 2, 3), nn.ReLU(), nn.Conv2d(32, 64, 5, 2, 2),
                                 nn.ReLU(), nn.Conv2d(64, 12, 3, 2, 1))

    def forward(self, images: torch.Tensor) -> torch.Tensor:
        return 0.01 * self.net(images.flatten(1, 2)).mean((2, 3)).view(-1, 2, 6)


def main(steps: int = 150) -> list[float]:
    torch.manual_seed(0)
    batch = toy_snippets()
    depth_net, pose_net = MyDepthNet(), MyPoseNet()
    optimizer = torch.optim.Adam([*depth_net.parameters(), *pose_net.parameters()], lr=1e-3)
    config = dataclasses.replace(ABLATIONS["mask"], use_mask=False, num_scales=1)  # stage 1
    history = []
    for step in range(steps):
        if step == int(0.8 * steps):
            config = dataclasses.replace(config, use_mask=True)  # final refinement stage
        images = batch["images"]  # (B, 3 frames, 3, H, W): previous, target, next
        depths = depth_net(images.flatten(0, 1)).unflatten(0, (B, 3))  # (B, 3, 1, H, W)
        vec = pose_net(images)  # (B, 2, 6): target->previous, target->next
        T_12, T_32 = pose_vec_to_matrix(vec[:, 0]), pose_vec_to_matrix(vec[:, 1])
        losses = snippet_losses(config, images, depths, T_12, T_32,
                                batch["K"], batch["matches"], batch["valid"])
        optimizer.zero_grad()
        losses["total"].backward()
        optimizer.step()
        history.append(losses["total"].item())
        if step % 25 == 0 or step == steps - 1:
            terms = " ".join(f"{k}={v.item():.4f}" for k, v in losses.items())
            print(f"step {step:3d} {terms}")
    # Monocular scale is unknown, the direction is not: frame 1 is behind, so ~(0, 0, 1).
    t = T_12[0, :3, 3].detach()
    print("direction of T_12 translation:", (t / t.norm()).numpy().round(2))
    return history


if __name__ == "__main__":
    main(int(sys.argv[1]) if len(sys.argv) > 1 else 150)
