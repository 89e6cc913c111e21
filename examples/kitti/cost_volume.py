"""A plane-sweep cost volume as a target for a depth network (ManyDepth's consistency idea).

The photometric objective is non-convex in the depth wherever a surface moves more than a few
pixels: a network trained on it alone settles in a poor minimum (the learning ladder's rung (c)
on the docs' ladder page). A plane sweep -- the windowed photometric error of the target at
fronto-parallel planes, winner take all -- searches the whole depth range at once. Under the
pose network's own (detached) poses, `cost_volume_loss` pulls the depth network towards the
sweep's winner wherever the winner explains the frames better than the network's depth does;
``python -m examples.kitti.train --cost-volume WEIGHT`` adds it to the objective. On the demo's
synthetic drives it is not an improvement yet (the study page): the sweep's winner is far from
the truth even at the true depth and poses (quantised planes, a masked mean), and the depth it
trains was better on two seeds and worse on three.

Example:
    >>> import torch
    >>> images = torch.rand(1, 3, 3, 16, 40)
    >>> K = torch.tensor([[20.0, 0.0, 19.5], [0.0, 20.0, 7.5], [0.0, 0.0, 1.0]])[None]
    >>> T_12 = torch.eye(4)[None].clone()
    >>> T_12[:, 2, 3] = -0.1
    >>> T_32 = torch.linalg.inv(T_12)
    >>> depth = torch.ones(1, 1, 16, 40, requires_grad=True)
    >>> loss = cost_volume_loss(depth, images, T_12, T_32, K, planes=8)
    >>> loss.backward()
    >>> bool(torch.isfinite(depth.grad).all())
    True
"""

from __future__ import annotations

import torch
import torch.nn.functional as F

from geomloss.consistency import normalize_depth
from geomloss.photometric import masked_mean, photometric_error
from geomloss.pinhole import scale_intrinsics
from geomloss.warp import inverse_warp

__all__ = ["windowed_cost", "sweep_depth", "cost_volume_loss"]


def windowed_cost(images: torch.Tensor, depth: torch.Tensor, T_12: torch.Tensor,
                  T_32: torch.Tensor, K: torch.Tensor, window: int = 13,
                  alpha: float = 0.15) -> torch.Tensor:
    """The photometric error (Eqs. 2-5, L1 weight ``alpha``) of the target at ``depth``
    ``(B, 1, H, W)``, averaged over the sources that see each pixel and over a ``window ×
    window`` box (1 where no source sees it): ``(B, 1, H, W)``."""
    err = torch.zeros_like(depth)
    seen = torch.zeros_like(depth)
    for src, T in ((0, T_12), (2, T_32)):
        w = inverse_warp(images[:, src], depth, T, K)
        err += photometric_error(images[:, 1], w.image, alpha) * w.valid
        seen += w.valid
    cost = torch.where(seen > 0, err / seen.clamp_min(1), torch.ones_like(seen))
    return F.avg_pool2d(cost, window, 1, window // 2, count_include_pad=False)


def sweep_depth(images: torch.Tensor, T_12: torch.Tensor, T_32: torch.Tensor, K: torch.Tensor,
                planes: int = 160, window: int = 13, near: float = 1.5, far: float = 80.0,
                alpha: float = 0.15) -> tuple[torch.Tensor, torch.Tensor]:
    """Winner-take-all target depth over fronto-parallel planes, and its `windowed_cost`.

    The planes are uniform in inverse depth from ``far`` to ``near`` (in the poses' unit of
    length); every pixel keeps the plane of lowest windowed cost. ``images`` ``(B, 3, 3, H,
    W)`` (target in the middle), poses ``(B, 4, 4)`` target into source; returns ``(depth,
    cost)``, both ``(B, 1, H, W)``, without gradient.
    """
    B, _, _, H, W = images.shape
    like = {"dtype": images.dtype, "device": images.device}
    best = torch.full((B, 1, H, W), float("inf"), **like)
    depth = torch.zeros(B, 1, H, W, **like)
    with torch.no_grad():
        for inv in torch.linspace(1 / far, 1 / near, planes).tolist():
            d = torch.full((B, 1, H, W), 1 / inv, **like)
            cost = windowed_cost(images, d, T_12, T_32, K, window, alpha)
            better = cost < best
            best = torch.where(better, cost, best)
            depth = torch.where(better, d, depth)
    return depth, best


def cost_volume_loss(depth: torch.Tensor, images: torch.Tensor, T_12: torch.Tensor,
                     T_32: torch.Tensor, K: torch.Tensor, planes: int = 48, window: int = 9,
                     near: float = 0.1, far: float = 20.0, alpha: float = 0.85,
                     margin: float = 1e-4, scale: int = 1) -> torch.Tensor:
    """A cost-volume target for a depth network (the consistency idea of ManyDepth).

    The target depth ``(B, 1, H, W)`` is mean-normalised as the objective normalises it, and
    the poses (the pose network's, detached) are in that unit; `sweep_depth` under them gives
    a per-pixel depth, and where its windowed cost is lower than the cost at the network's
    depth by more than ``margin`` (the warp's rounding moves a cost by about 1e-7), the mean L1
    distance of the two log-depths is the loss (0 where the network's depth explains the frames
    as well or better: zero motion or untextured frames give 0). This is the global search
    that the learning ladder's rung (a) needed, handed to the network as a target; the sweep
    costs ``2 · planes`` warps.

    Args:
        depth: the network's target depth ``(B, 1, H, W)``, positive (any scale).
        images: ``(B, 3, 3, H, W)``, the target in the middle, values in ``[0, 1]``.
        T_12, T_32: ``(B, 4, 4)``, target into the previous / next frame, translations in
            units of the target's mean depth (the normalised objective's).
        K: ``(B, 3, 3)``.
        planes, window, near, far, alpha: the sweep's (`sweep_depth`); ``window`` in pixels
            of the images as given.
        margin: how much lower the sweep's cost must be for its depth to be the target.
        scale: sweep at ``1/scale`` of the resolution (``scale`` must divide ``H`` and ``W``):
            the images area-averaged, ``K`` scaled, the network's log-depth averaged over each
            ``scale × scale`` block, and the window the nearest odd size of ``window / scale``
            (at least 3); ``scale²`` times cheaper.

    Returns:
        A scalar: 0 where nothing beats the network's depth (an empty mask).
    """
    if isinstance(scale, bool) or not isinstance(scale, int) or scale < 1:
        raise ValueError(f"scale: expected a positive integer, got {scale!r}")
    H, W = images.shape[-2:]
    if H % scale or W % scale:
        raise ValueError(f"scale: {scale} does not divide the image size {H}x{W}")
    d = normalize_depth(depth)
    log_d = d.log()
    if scale > 1:
        images = F.avg_pool2d(images.flatten(0, 1), scale).unflatten(0, images.shape[:2])
        K = scale_intrinsics(K, 1 / scale, 1 / scale)
        log_d = F.avg_pool2d(log_d, scale)
        d = log_d.exp()
        window = max(3, int(window / scale) | 1)
    A, B = T_12.detach(), T_32.detach()
    target, cost = sweep_depth(images, A, B, K, planes, window, near, far, alpha)
    with torch.no_grad():
        better = cost + margin < windowed_cost(images, d, A, B, K, window, alpha)
    return masked_mean((log_d - target.log()).abs(), better)
