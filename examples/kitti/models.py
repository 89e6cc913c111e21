"""Depth and pose networks of the paper's KITTI experiments.

* :class:`DepthNet` -- a torchvision ResNet encoder (ResNet-50 as in the paper, ResNet-18 for
  small runs) and a monodepth2-style multi-scale disparity decoder. The sigmoid disparity of
  every scale is mapped to depth through ``[min_depth, max_depth]`` (:func:`disp_to_depth`).
* :class:`PoseNet` -- the SfMLearner / paper pose CNN: the three frames of a snippet stacked on
  the channel axis, 7 stride-2 convolutions whose feature maps halve and whose channels double,
  a 1x1 convolution to 6 numbers per source frame, a global average and a 0.01 output scale.
  It returns ``T_12`` and ``T_32`` (target frame 2 into frames 1 and 3, the paper's
  ``T_{2->1}`` and ``T_{2->3}``) through :func:`geomloss.se3.pose_vec_to_matrix`.
* :class:`PairPoseNet` -- the same layers on two frames at a time, in time order (monodepth2's
  pose network): ``T_12`` from frames (1, 2), ``T_32`` the inverse of ``T_23`` from (2, 3).
* :class:`CostPoseNet` -- a pose network that sees matching costs instead of pictures: the
  local normalised cross-correlation (:func:`local_costs`) of the target frame with each source
  frame over a window of shifts, plus the pixel coordinates, into a small CNN. The pictures
  reach it only through how well they match under each shift, not their colours or layout.
* :class:`SfMModel` -- both networks in one module (one ``DistributedDataParallel`` wrapper),
  mapping a snippet batch ``(B, 3, 3, H, W)`` to per-scale depths ``(B, 3, 1, h, w)`` and poses.

ImageNet weights are used only when they already sit in the local torch hub cache
(``torch.hub.get_dir()/checkpoints``); nothing is ever downloaded.
"""

from __future__ import annotations

import os
from collections.abc import Mapping
from typing import Any

import torch
import torch.nn.functional as F
from torch import nn

from geomloss.se3 import pose_vec_to_matrix, se3_inverse

__all__ = [
    "DepthNet",
    "PoseNet",
    "PairPoseNet",
    "CostPoseNet",
    "POSE_NETS",
    "local_costs",
    "SfMModel",
    "build_model",
    "model_from_settings",
    "cached_imagenet_weights",
    "disp_to_depth",
]

# ImageNet statistics: torchvision's encoders were trained on inputs normalised this way.
_MEAN = (0.485, 0.456, 0.406)
_STD = (0.229, 0.224, 0.225)

# Paper: "feature maps halve and channels double each layer"; SfMLearner caps them at 256.
PAPER_POSE_CHANNELS = (16, 32, 64, 128, 256, 512, 1024)
SFMLEARNER_POSE_CHANNELS = (16, 32, 64, 128, 256, 256, 256)


def disp_to_depth(
    disp: torch.Tensor, min_depth: float = 0.1, max_depth: float = 100.0
) -> torch.Tensor:
    """Map a sigmoid disparity in ``[0, 1]`` to depth in ``[min_depth, max_depth]``.

    ``depth = 1 / (1/max_depth + (1/min_depth - 1/max_depth) * disp)`` (monodepth2).

    Example:
        >>> disp_to_depth(torch.tensor([0.0, 1.0]), 0.1, 100.0)
        tensor([100.0000,   0.1000])
    """
    min_disp, max_disp = 1.0 / max_depth, 1.0 / min_depth
    return 1.0 / (min_disp + (max_disp - min_disp) * disp)


def cached_imagenet_weights(num_layers: int) -> str | None:
    """Path of torchvision's ImageNet ResNet weights if already in the hub cache, else ``None``."""
    import torchvision.models as tvm

    weights = {18: tvm.ResNet18_Weights, 34: tvm.ResNet34_Weights, 50: tvm.ResNet50_Weights}[
        num_layers
    ].IMAGENET1K_V1
    path = os.path.join(torch.hub.get_dir(), "checkpoints", os.path.basename(weights.url))
    return path if os.path.isfile(path) else None


def _resnet(num_layers: int, pretrained: bool) -> nn.Module:
    import torchvision.models as tvm

    if num_layers not in (18, 34, 50):
        raise ValueError(f"num_layers: expected 18, 34 or 50, got {num_layers}")
    net = {18: tvm.resnet18, 34: tvm.resnet34, 50: tvm.resnet50}[num_layers](weights=None)
    if pretrained:
        path = cached_imagenet_weights(num_layers)
        if path is None:
            # Never download: the machines this runs on may have no internet, and a silent
            # download would make two runs of the same command differ.
            raise FileNotFoundError(
                f"pretrained: ImageNet weights for resnet{num_layers} are not in the torch hub "
                f"cache ({torch.hub.get_dir()}/checkpoints); place them there or train from scratch"
            )
        net.load_state_dict(torch.load(path, map_location="cpu", weights_only=True))
    return net


class _ConvBlock(nn.Module):
    """3x3 reflection-padded convolution + ELU (monodepth2's decoder block)."""

    def __init__(self, cin: int, cout: int, act: bool = True) -> None:
        super().__init__()
        self.conv = nn.Conv2d(cin, cout, 3)
        self.act = nn.ELU(inplace=True) if act else nn.Identity()

    def forward(self, x: torch.Tensor) -> torch.Tensor:
        # Reflection needs 2+ pixels per side; tiny inputs (the coarsest level of a 32-pixel
        # image is 1 pixel tall) fall back to replication.
        mode = "reflect" if min(x.shape[-2:]) > 1 else "replicate"
        return self.act(self.conv(F.pad(x, (1, 1, 1, 1), mode=mode)))


class DepthNet(nn.Module):
    """ResNet encoder + multi-scale disparity decoder; returns depths, finest scale first.

    Args:
        num_layers: ResNet depth (18, 34 or 50; the paper uses 50).
        pretrained: load ImageNet weights from the local torch hub cache (never downloads;
            raises ``FileNotFoundError`` if they are absent).
        num_scales: number of output scales (1..4); scale ``s`` has resolution ``H/2^s``.
        min_depth, max_depth: the depth range the sigmoid disparity maps to (``output="sigmoid"``).
        output: ``"sigmoid"`` (monodepth2: a bounded sigmoid disparity mapped to
            ``[min_depth, max_depth]``) or ``"log"`` (the last convolution is the log-depth,
            ``depth = exp(x)``, unbounded). Under the paper's depth normalisation the loss is
            blind to the depth's scale, so nothing keeps a bounded disparity away from its flat
            ends: it drifts there and saturates (a constant map, zero gradient). The log output
            cannot saturate; it is centred per image (unit geometric mean), since its offset
            carries no information under the normalisation and could only overflow.
        downsample: the encoder sees the image average-pooled by this factor and every output
            is bilinearly upsampled back, so scale ``s`` is still ``H/2^s``: the loss (and the
            pose network) keep the input resolution at the cost of a smaller depth network.

    Input ``(B, 3, H, W)`` images in ``[0, 1]`` with ``H, W`` multiples of ``8 * downsample``;
    output a list of ``num_scales`` depth maps ``(B, 1, H/2^s, W/2^s)``. :meth:`forward_disp`
    returns the disparities instead (sigmoid: in ``[0, 1]``; log: ``1 / depth``).

    Example:
        >>> net = DepthNet(18, num_scales=2)
        >>> [tuple(d.shape) for d in net(torch.rand(1, 3, 64, 96))]
        [(1, 1, 64, 96), (1, 1, 32, 48)]
    """

    def __init__(
        self,
        num_layers: int = 18,
        pretrained: bool = False,
        num_scales: int = 4,
        min_depth: float = 0.1,
        max_depth: float = 100.0,
        output: str = "sigmoid",
        downsample: int = 1,
    ) -> None:
        super().__init__()
        if isinstance(downsample, bool) or not isinstance(downsample, int) or downsample < 1:
            raise ValueError(f"downsample: expected a positive int, got {downsample!r}")
        self.downsample = downsample
        if not 1 <= num_scales <= 4:
            raise ValueError(f"num_scales: expected 1..4, got {num_scales}")
        if output not in ("sigmoid", "log"):
            raise ValueError(f"output: expected 'sigmoid' or 'log', got {output!r}")
        self.num_scales, self.min_depth, self.max_depth = num_scales, min_depth, max_depth
        self.output = output
        self.encoder = _resnet(num_layers, pretrained)
        del self.encoder.fc  # unused; DDP would otherwise complain about parameters without grad
        enc = [64, 64, 128, 256, 512] if num_layers < 50 else [64, 256, 512, 1024, 2048]
        dec = [16, 32, 64, 128, 256]
        self.upconv = nn.ModuleList()
        for i in range(5):
            cin = enc[-1] if i == 4 else dec[i + 1]
            skip = enc[i - 1] if i > 0 else 0
            blocks = [_ConvBlock(cin, dec[i]), _ConvBlock(dec[i] + skip, dec[i])]
            self.upconv.append(nn.ModuleList(blocks))
        self.dispconv = nn.ModuleList(_ConvBlock(dec[s], 1, act=False) for s in range(num_scales))
        self.register_buffer("mean", torch.tensor(_MEAN).view(1, 3, 1, 1), persistent=False)
        self.register_buffer("std", torch.tensor(_STD).view(1, 3, 1, 1), persistent=False)

    def _features(self, x: torch.Tensor) -> list[torch.Tensor]:
        e = self.encoder
        x = (x - self.mean) / self.std
        f0 = e.relu(e.bn1(e.conv1(x)))  # H/2
        f1 = e.layer1(e.maxpool(f0))  # H/4
        f2 = e.layer2(f1)  # H/8
        f3 = e.layer3(f2)  # H/16
        f4 = e.layer4(f3)  # H/32
        return [f0, f1, f2, f3, f4]

    def _raw(self, images: torch.Tensor) -> list[torch.Tensor]:
        """The last convolution's outputs, a list over scales (finest first)."""
        if images.ndim != 4 or images.shape[1] != 3:
            raise ValueError(f"images: expected shape (B, 3, H, W), got {tuple(images.shape)}")
        H, W = images.shape[-2:]
        k = self.downsample
        if H % (8 * k) or W % (8 * k):
            raise ValueError(f"images: expected H and W multiples of {8 * k}, got {H}x{W}")
        if k > 1:
            images = F.avg_pool2d(images, k)
            H, W = H // k, W // k
        feats = self._features(images)
        x = feats[-1]
        disps: list[torch.Tensor] = [images] * self.num_scales
        for i in range(4, -1, -1):
            x = self.upconv[i][0](x)
            # Upsample to the skip connection's size rather than by exactly 2, so that widths
            # such as 208 (not a multiple of 32) work: the encoder rounds sizes up.
            size = feats[i - 1].shape[-2:] if i > 0 else (H, W)
            x = F.interpolate(x, size=size, mode="nearest")
            if i > 0:
                x = torch.cat([x, feats[i - 1]], dim=1)
            x = self.upconv[i][1](x)
            if i < self.num_scales:
                disps[i] = self.dispconv[i](x)
        if k > 1:
            # monodepth2 computes the loss at the input resolution from upsampled predictions;
            # here the encoder itself sees fewer pixels, so that the loss and the pose network
            # keep the resolution the pose's precision needs at the depth network's cost.
            disps = [F.interpolate(d, scale_factor=k, mode="bilinear", align_corners=False)
                     for d in disps]
        return disps

    def _log_depths(self, images: torch.Tensor) -> list[torch.Tensor]:
        # The scale is free (the objective normalises it away), so the log-depth is centred per
        # image: exp never overflows however far the offset would drift, and the depth has unit
        # geometric mean.
        return [x - x.mean(dim=(1, 2, 3), keepdim=True) for x in self._raw(images)]

    def forward_disp(self, images: torch.Tensor) -> list[torch.Tensor]:
        """Disparities, a list over scales (finest first): sigmoid in ``[0, 1]`` or ``1/depth``."""
        if self.output == "log":
            return [torch.exp(-x) for x in self._log_depths(images)]
        return [torch.sigmoid(x) for x in self._raw(images)]

    def forward(self, images: torch.Tensor) -> list[torch.Tensor]:
        if self.output == "log":
            return [torch.exp(x) for x in self._log_depths(images)]
        return [disp_to_depth(d, self.min_depth, self.max_depth) for d in self.forward_disp(images)]


#: The pose networks ``build_model`` knows (``train --pose-net``).
POSE_NETS = ("frames", "pairs", "costs", "cost-pairs")


def _xavier_zero(module: nn.Module) -> None:
    """Xavier-uniform weights and zero biases for every convolution of ``module``."""
    for m in module.modules():
        if isinstance(m, nn.Conv2d):
            nn.init.xavier_uniform_(m.weight)
            nn.init.zeros_(m.bias)


def _check_snippet(images: torch.Tensor) -> None:
    if images.ndim != 5 or images.shape[1:3] != (3, 3):
        raise ValueError(f"images: expected shape (B, 3, 3, H, W), got {tuple(images.shape)}")


def _read_poses(vectors: torch.Tensor, rotation: str, pairs: bool
                ) -> tuple[torch.Tensor, torch.Tensor]:
    """``T_12, T_32`` from ``(B, 2, 6)`` pose vectors: of sources 1 and 3, or (``pairs``) of
    ``T_12`` and ``T_23``, whose inverse is ``T_32``."""
    T = pose_vec_to_matrix(vectors, rotation=rotation)
    return T[:, 0], (se3_inverse(T[:, 1]) if pairs else T[:, 1])


def _pose_convs(cin: int, channels: tuple[int, ...]) -> nn.Sequential:
    """The pose CNN's 7 stride-2 convolutions (kernels 7, 5, then 3) with ReLUs."""
    layers: list[nn.Module] = []
    for k, c in zip((7, 5, 3, 3, 3, 3, 3), channels, strict=True):
        layers += [nn.Conv2d(cin, c, k, stride=2, padding=k // 2), nn.ReLU(inplace=True)]
        cin = c
    return nn.Sequential(*layers)


class PoseNet(nn.Module):
    """The paper's pose CNN: 3 stacked frames -> ``T_12, T_32`` (target frame 2 = the middle).

    Args:
        channels: the 7 convolutions' output channels (default the paper's doubling 16..1024;
            ``SFMLEARNER_POSE_CHANNELS`` caps them at 256 as SfMLearner does).
        rotation: how the 3 rotation numbers are read, ``"axis_angle"`` or ``"euler"``.
        scale: output scaling (0.01 as in SfMLearner) so that training starts near identity.

    Example:
        >>> T_12, T_32 = PoseNet()(torch.rand(2, 3, 3, 64, 96))
        >>> tuple(T_12.shape), tuple(T_32.shape)
        ((2, 4, 4), (2, 4, 4))
    """

    #: Frames stacked into one input, and whether the two poses are of consecutive pairs.
    _frames, _pairs = 3, False

    def __init__(
        self,
        channels: tuple[int, ...] = PAPER_POSE_CHANNELS,
        rotation: str = "axis_angle",
        scale: float = 0.01,
    ) -> None:
        super().__init__()
        if len(channels) != 7:
            raise ValueError(f"channels: expected 7 values, got {len(channels)}")
        self.convs = _pose_convs(3 * self._frames, channels)
        self.pose_pred = nn.Conv2d(channels[-1], 6 if self._pairs else 12, 1)
        self.rotation, self.scale = rotation, scale
        # SfMLearner's initialisation (Xavier weights, zero biases). PyTorch's default shrinks
        # the signal about 2.5x per layer and keeps random biases, so after 7 layers the output
        # is the biases' constant: at 32x104 the spread of the initial pose over inputs is 1e-2
        # of its size (0.6 with this), and the trained network stays nearly blind to its input
        # (the demo's predicted yaw correlates 0.51 with the truth, 0.69 with this).
        _xavier_zero(self)

    def pose_vectors(self, images: torch.Tensor) -> torch.Tensor:
        """``(B, 2, 6)`` pose vectors ``[tx, ty, tz, r1, r2, r3]`` for sources 1 and 3."""
        _check_snippet(images)
        x = (images.flatten(1, 2) - 0.45) / 0.225
        out = self.pose_pred(self.convs(x)).mean(dim=(2, 3))
        return self.scale * out.view(-1, 2, 6)

    def forward(self, images: torch.Tensor) -> tuple[torch.Tensor, torch.Tensor]:
        return _read_poses(self.pose_vectors(images), self.rotation, self._pairs)


class PairPoseNet(PoseNet):
    """Pose from frame pairs in time order: snippets ``(B, 3, 3, H, W)`` -> ``T_12, T_32``.

    One CNN (:class:`PoseNet`'s layers and arguments, on 2 stacked frames) reads the pair
    (1, 2) as ``T_12`` and the pair (2, 3) as ``T_23``, and ``T_32`` is its inverse, as
    monodepth2's pose network does. Both motions are thus the same function of two consecutive
    frames: whatever the loss prefers for the frame ahead and the frame behind (at low
    resolution the photometric optimum shortens the step to the frame ahead), the network
    cannot give the two steps different lengths for the same image motion, so the ratio of the
    snippet's two steps, which the snippet ATE measures, carries no such bias.

    Example:
        >>> T_12, T_32 = PairPoseNet()(torch.rand(2, 3, 3, 64, 96))
        >>> tuple(T_12.shape), tuple(T_32.shape)
        ((2, 4, 4), (2, 4, 4))
    """

    _frames, _pairs = 2, True

    def pose_vectors(self, images: torch.Tensor) -> torch.Tensor:
        """``(B, 2, 6)`` pose vectors ``[tx, ty, tz, r1, r2, r3]`` of ``T_12`` and ``T_23``."""
        _check_snippet(images)
        x = (images - 0.45) / 0.225
        pairs = torch.cat([x[:, 0:2].flatten(1, 2), x[:, 1:3].flatten(1, 2)])
        out = self.pose_pred(self.convs(pairs)).mean(dim=(2, 3))
        return self.scale * out.unflatten(0, (2, -1)).transpose(0, 1)


def _standardise(x: torch.Tensor, window: int, eps: float) -> torch.Tensor:
    """``(x - mean) / std`` over each pixel's ``window x window`` neighbourhood."""
    pad = window // 2
    mean = F.avg_pool2d(x, window, 1, pad, count_include_pad=False)
    var = F.avg_pool2d(x * x, window, 1, pad, count_include_pad=False) - mean * mean
    # eps: an untextured patch (std below ~0.01 of the [0, 1] range) gives small costs, not noise
    # magnified to unit variance.
    return (x - mean) / torch.sqrt(var.clamp(min=0.0) + eps)


def local_costs(
    target: torch.Tensor, source: torch.Tensor, radius: int, window: int = 3, eps: float = 1e-4
) -> torch.Tensor:
    """Matching costs of every target pixel against the source shifted by up to ``radius``.

    Both images are standardised over ``window x window`` neighbourhoods (so a change of
    exposure or contrast does not change the costs), then for each shift ``(dy, dx)`` with
    ``|dx|, |dy| <= radius`` the product ``z_t(y, x) z_s(y + dy, x + dx)`` is averaged over the
    same window: about 1 where the shifted source matches, about 0 where it does not. Shifts
    that leave the source read zeros.

    Args:
        target: ``(B, 1, H, W)`` grey image.
        source: ``(B, 1, H, W)`` grey image.
        radius: largest shift in pixels (``r``); ``(2r + 1)^2`` costs per pixel.
        window: neighbourhood size (odd).
        eps: variance added before the standardisation's square root.

    Returns:
        ``(B, (2r + 1)^2, H, W)``; channel ``(dy + r) (2r + 1) + (dx + r)`` holds shift
        ``(dy, dx)``.

    Example:
        >>> x = torch.rand(1, 1, 8, 8)
        >>> c = local_costs(x, x, radius=1)
        >>> c.shape, bool((c.argmax(1) == 4).float().mean() > 0.5)
        (torch.Size([1, 9, 8, 8]), True)
    """
    if target.ndim != 4 or target.shape[1] != 1 or source.shape != target.shape:
        raise ValueError(f"target, source: expected two (B, 1, H, W) tensors, got "
                         f"{tuple(target.shape)} and {tuple(source.shape)}")
    if isinstance(radius, bool) or not isinstance(radius, int) or radius < 0:
        raise ValueError(f"radius: expected an int >= 0, got {radius!r}")
    if isinstance(window, bool) or not isinstance(window, int) or window < 1 or window % 2 == 0:
        raise ValueError(f"window: expected an odd int >= 1, got {window!r}")
    B, _, H, W = target.shape
    zt, zs = _standardise(target, window, eps), _standardise(source, window, eps)
    k = 2 * radius + 1
    shifted = F.unfold(F.pad(zs, (radius, radius, radius, radius)), k).view(B, k * k, H, W)
    return F.avg_pool2d(shifted * zt, window, 1, window // 2, count_include_pad=False)


class CostPoseNet(nn.Module):
    """Pose from matching costs: snippets ``(B, 3, 3, H, W)`` -> ``T_12, T_32``.

    The frames are turned grey and average-pooled by ``2^level``; :func:`local_costs` of the
    target (frame 2) against frames 1 and 3 over shifts up to ``radius`` (at that level), with
    the normalised pixel coordinates (the motion's meaning depends on where in the image it is
    seen), go through a 1x1 convolution and 4 stride-2 convolutions to 6 numbers per source
    frame, averaged over the image and scaled by ``scale`` as in :class:`PoseNet`.

    The paper's :class:`PoseNet` sees the frames themselves, and on a short drive it learns to
    recognise the places (a static snippet of a known place gets that place's motion); this one
    sees only how well the frames match under each shift (the texture's local autocorrelation
    leaks through, its colours and layout do not), and the costs do not change with the
    exposure.

    With ``pairs`` the network reads the pairs (1, 2) and (2, 3) alike, each by the costs of
    its later frame against its earlier one, as ``T_12`` and ``T_23``, and ``T_32`` is the
    inverse of the latter (see :class:`PairPoseNet`).

    Example:
        >>> T_12, T_32 = CostPoseNet()(torch.rand(2, 3, 3, 64, 96))
        >>> tuple(T_12.shape), tuple(T_32.shape)
        ((2, 4, 4), (2, 4, 4))
    """

    def __init__(self, radius: int = 4, level: int = 2, width: int = 64,
                 rotation: str = "axis_angle", scale: float = 0.01, pairs: bool = False) -> None:
        super().__init__()
        self.radius, self.level, self.pairs = radius, level, pairs
        n = (2 * radius + 1) ** 2 * (1 if pairs else 2)
        chans = (width, 2 * width, 4 * width, 4 * width, 4 * width)
        layers: list[nn.Module] = [nn.Conv2d(n + 2, chans[0], 1), nn.ReLU(inplace=True)]
        for cin, cout in zip(chans[:-1], chans[1:], strict=True):
            layers += [nn.Conv2d(cin, cout, 3, stride=2, padding=1), nn.ReLU(inplace=True)]
        self.convs = nn.Sequential(*layers)
        self.pose_pred = nn.Conv2d(chans[-1], 6 if pairs else 12, 1)
        self.rotation, self.scale = rotation, scale
        _xavier_zero(self)   # as PoseNet

    def pose_vectors(self, images: torch.Tensor) -> torch.Tensor:
        """``(B, 2, 6)`` pose vectors ``[tx, ty, tz, r1, r2, r3]`` for sources 1 and 3 (with
        ``pairs``: of ``T_12`` and ``T_23``)."""
        _check_snippet(images)
        B = images.shape[0]
        grey = images.mean(dim=2).flatten(0, 1)[:, None]
        if self.level:
            grey = F.avg_pool2d(grey, 2 ** self.level)
        grey = grey.unflatten(0, (B, 3))
        if self.pairs:
            # Each pair in time order, the later frame as the reference: (1, 2) and (2, 3).
            costs = torch.cat([local_costs(grey[:, 1], grey[:, 0], self.radius),
                               local_costs(grey[:, 2], grey[:, 1], self.radius)])
        else:
            costs = torch.cat([local_costs(grey[:, 1], grey[:, 0], self.radius),
                               local_costs(grey[:, 1], grey[:, 2], self.radius)], 1)
        n, _, h, w = costs.shape
        ys = torch.linspace(-0.5, 0.5, h, device=images.device, dtype=images.dtype)
        xs = torch.linspace(-0.5, 0.5, w, device=images.device, dtype=images.dtype)
        coords = torch.stack(torch.meshgrid(ys, xs, indexing="ij")).expand(n, 2, h, w)
        out = self.pose_pred(self.convs(torch.cat([costs, coords], 1))).mean(dim=(2, 3))
        if self.pairs:
            return self.scale * out.unflatten(0, (2, -1)).transpose(0, 1)
        return self.scale * out.view(-1, 2, 6)

    def forward(self, images: torch.Tensor) -> tuple[torch.Tensor, torch.Tensor]:
        return _read_poses(self.pose_vectors(images), self.rotation, self.pairs)


class SfMModel(nn.Module):
    """Depth and pose networks together: snippets ``(B, 3, 3, H, W)`` -> depths and poses.

    ``forward`` returns ``(depths, T_12, T_32)`` where ``depths`` is a list over scales of
    ``(B, 3, 1, H/2^s, W/2^s)`` (all three frames, the layout :func:`geomloss.objective.
    snippet_losses` takes), ``T_12`` and ``T_32`` are ``(B, 4, 4)``.
    """

    def __init__(self, depth: DepthNet, pose: PoseNet | CostPoseNet) -> None:
        super().__init__()
        self.depth, self.pose = depth, pose

    def forward(
        self, images: torch.Tensor
    ) -> tuple[list[torch.Tensor], torch.Tensor, torch.Tensor]:
        B = images.shape[0]
        depths = [d.unflatten(0, (B, 3)) for d in self.depth(images.flatten(0, 1))]
        T_12, T_32 = self.pose(images)
        return depths, T_12, T_32


def build_model(
    num_layers: int = 18,
    pretrained: bool = False,
    num_scales: int = 4,
    pose_channels: str = "paper",
    rotation: str = "axis_angle",
    min_depth: float = 0.1,
    max_depth: float = 100.0,
    depth_output: str = "sigmoid",
    pose_scale: float = 0.01,
    depth_downsample: int = 1,
    pose_net: str = "frames",
) -> SfMModel:
    """The :class:`SfMModel` of a training run's settings (what checkpoints store).

    ``pose_net`` is ``"frames"`` (the paper's :class:`PoseNet`, ``pose_channels`` wide),
    ``"pairs"`` (:class:`PairPoseNet`, as wide), ``"costs"`` (:class:`CostPoseNet`, which
    ignores ``pose_channels``) or ``"cost-pairs"`` (:class:`CostPoseNet` on consecutive pairs).
    """
    channels = {"paper": PAPER_POSE_CHANNELS, "sfmlearner": SFMLEARNER_POSE_CHANNELS}
    if pose_channels not in channels:
        raise ValueError(f"pose_channels: expected 'paper' or 'sfmlearner', got {pose_channels!r}")
    if pose_net not in POSE_NETS:
        raise ValueError(f"pose_net: expected one of {POSE_NETS}, got {pose_net!r}")
    pose: PoseNet | CostPoseNet
    if pose_net == "frames":
        pose = PoseNet(channels[pose_channels], rotation, pose_scale)
    elif pose_net == "pairs":
        pose = PairPoseNet(channels[pose_channels], rotation, pose_scale)
    else:
        pose = CostPoseNet(rotation=rotation, scale=pose_scale, pairs=pose_net == "cost-pairs")
    return SfMModel(
        DepthNet(num_layers, pretrained, num_scales, min_depth, max_depth, depth_output,
                 depth_downsample),
        pose,
    )


def model_from_settings(
    settings: Mapping[str, Any], num_scales: int, pretrained: bool = False
) -> SfMModel:
    """:func:`build_model` of a run's settings (``vars(args)`` of the trainer, or a checkpoint's
    ``args``): the trainer and the checkpoint reader build the same model from one mapping.

    The flags added after the first checkpoints (``depth_output``, ``pose_scale``,
    ``depth_downsample``, ``pose_net``) take their defaults when absent; a missing older one is
    a ``KeyError``.
    """
    return build_model(
        settings["resnet"],
        pretrained,
        num_scales,
        settings["pose_channels"],
        settings["rotation"],
        settings["min_depth"],
        settings["max_depth"],
        settings.get("depth_output", "sigmoid"),
        settings.get("pose_scale", 0.01),
        settings.get("depth_downsample", 1),
        settings.get("pose_net", "frames"),
    )
