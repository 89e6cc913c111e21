"""Depth and pose networks of the KITTI example (examples/kitti/models.py)."""

from __future__ import annotations

import numpy as np
import pytest
import torch

pytest.importorskip("torchvision")

from examples.kitti.models import (  # noqa: E402
    SFMLEARNER_POSE_CHANNELS,
    CostPoseNet,
    DepthNet,
    PairPoseNet,
    PoseNet,
    build_model,
    cached_imagenet_weights,
    disp_to_depth,
    local_costs,
)


def test_disp_to_depth_range() -> None:
    d = disp_to_depth(torch.linspace(0, 1, 11), 0.1, 100.0)
    assert torch.isclose(d[0], torch.tensor(100.0)) and torch.isclose(d[-1], torch.tensor(0.1))
    assert (d[1:] < d[:-1]).all()  # larger disparity, nearer


@pytest.mark.parametrize("num_layers", [18, 50])
def test_depth_net_scales_and_range(num_layers: int) -> None:
    torch.manual_seed(0)
    net = DepthNet(num_layers, num_scales=4, min_depth=0.5, max_depth=80.0)
    x = torch.rand(2, 3, 32, 104)  # 104 is not a multiple of 32: sizes follow the skips
    depths = net(x)
    assert [tuple(d.shape) for d in depths] == [(2, 1, 32 // 2**s, 104 // 2**s) for s in range(4)]
    for d in depths:
        assert torch.isfinite(d).all() and (d >= 0.5).all() and (d <= 80.0).all()
    disps = net.forward_disp(x)
    assert all(((p >= 0) & (p <= 1)).all() for p in disps)
    depths[0].mean().backward()
    assert net.encoder.conv1.weight.grad is not None


def test_log_output_is_centred_unbounded_and_never_saturates() -> None:
    torch.manual_seed(0)
    net = DepthNet(18, num_scales=2, output="log")
    x = torch.rand(2, 3, 32, 104)
    depths = net(x)
    for d in depths:
        # Unit geometric mean per image: the offset the normalised objective cannot see is fixed.
        torch.testing.assert_close(d.log().mean(dim=(1, 2, 3)), torch.zeros(2), atol=1e-5, rtol=0)
    torch.testing.assert_close(net.forward_disp(x)[0], 1.0 / depths[0])
    # A huge offset of the last convolution (a sigmoid would be flat there) changes nothing.
    with torch.no_grad():
        net.dispconv[0].conv.bias += 100.0
    shifted = net(x)[0]
    torch.testing.assert_close(shifted, depths[0], rtol=1e-3, atol=1e-3)
    shifted.std().backward()
    assert torch.isfinite(net.dispconv[0].conv.weight.grad).all()
    assert net.dispconv[0].conv.weight.grad.abs().sum() > 0
    with pytest.raises(ValueError, match="output"):
        DepthNet(18, output="linear")


@pytest.mark.parametrize("output", ["sigmoid", "log"])
def test_depth_downsample_is_the_smaller_network_upsampled(output: str) -> None:
    # The encoder sees the image halved (area) and every scale comes back at H/2^s: the
    # network's last convolutions at the small size, bilinearly upsampled by 2.
    torch.manual_seed(0)
    small = DepthNet(18, num_scales=3, output=output).eval()
    full = DepthNet(18, num_scales=3, output=output, downsample=2).eval()
    full.load_state_dict(small.state_dict())
    x = torch.rand(2, 3, 64, 96)
    with torch.no_grad():
        depths = full(x)
        raw = full._raw(x)
        ref = small._raw(torch.nn.functional.avg_pool2d(x, 2))
    assert [tuple(d.shape) for d in depths] == [(2, 1, 64, 96), (2, 1, 32, 48), (2, 1, 16, 24)]
    for r, q in zip(raw, ref, strict=True):
        up = torch.nn.functional.interpolate(q, scale_factor=2, mode="bilinear",
                                             align_corners=False)
        torch.testing.assert_close(r, up)
    assert all(bool(torch.isfinite(d).all() and (d > 0).all()) for d in depths)
    with pytest.raises(ValueError, match="multiples of 16"):
        full(torch.rand(1, 3, 40, 96))
    for bad in (0, 1.5, True):
        with pytest.raises(ValueError, match="downsample"):
            DepthNet(18, downsample=bad)  # type: ignore[arg-type]


def test_depth_net_bad_inputs() -> None:
    net = DepthNet(18, num_scales=1)
    with pytest.raises(ValueError, match="images"):
        net(torch.rand(1, 3, 30, 104))
    with pytest.raises(ValueError, match="images"):
        net(torch.rand(1, 1, 32, 104))
    with pytest.raises(ValueError, match="num_scales"):
        DepthNet(18, num_scales=5)
    with pytest.raises(ValueError, match="num_layers"):
        DepthNet(101)


def test_pretrained_never_downloads(tmp_path, monkeypatch) -> None:
    monkeypatch.setattr(torch.hub, "get_dir", lambda: str(tmp_path))
    assert cached_imagenet_weights(18) is None
    with pytest.raises(FileNotFoundError, match="pretrained"):
        DepthNet(18, pretrained=True)
    # A cached file is used: write one where torchvision's URL basename says it lives.
    import torchvision.models as tvm

    ref = tvm.resnet18(weights=None)
    path = tmp_path / "checkpoints" / "resnet18-f37072fd.pth"
    path.parent.mkdir()
    torch.save(ref.state_dict(), path)
    assert cached_imagenet_weights(18) == str(path)
    net = DepthNet(18, pretrained=True)
    assert torch.equal(net.encoder.conv1.weight, ref.conv1.weight)


@pytest.mark.parametrize("channels", [None, SFMLEARNER_POSE_CHANNELS])
@pytest.mark.parametrize("rotation", ["axis_angle", "euler"])
def test_pose_net(channels, rotation: str) -> None:
    torch.manual_seed(0)
    net = PoseNet(rotation=rotation) if channels is None else PoseNet(channels, rotation)
    x = torch.rand(3, 3, 3, 32, 104)
    vec = net.pose_vectors(x)
    assert vec.shape == (3, 2, 6)
    T_12, T_32 = net(x)
    assert T_12.shape == T_32.shape == (3, 4, 4)
    # The 0.01 output scale starts training near the identity motion.
    eye = torch.eye(4).expand(3, 4, 4)
    assert (T_12 - eye).abs().max() < 0.05 and (T_32 - eye).abs().max() < 0.05
    R = T_12[:, :3, :3]
    assert torch.allclose(R @ R.mT, torch.eye(3).expand(3, 3, 3), atol=1e-5)
    # Each output depends on the frames (gradients reach the first convolution).
    (T_12[:, :3, 3].sum() + T_32[:, :3, 3].sum()).backward()
    assert net.convs[0].weight.grad.abs().sum() > 0


@pytest.mark.parametrize("channels", [None, SFMLEARNER_POSE_CHANNELS])
def test_pose_net_starts_input_dependent(channels) -> None:
    # With PyTorch's default initialisation the 7 strided convolutions shrink the signal until
    # the output is the biases' constant (spread over inputs 1e-2 of its size at 32x104); the
    # network then starts blind to the frames. SfMLearner's initialisation keeps it responsive.
    torch.manual_seed(0)
    net = PoseNet() if channels is None else PoseNet(channels)
    with torch.no_grad():
        vec = net.pose_vectors(torch.rand(8, 3, 3, 32, 104))
    spread, size = vec.std(dim=0).mean(), vec.abs().mean()
    assert spread > 0.3 * size, (spread, size)
    assert all(m.bias.abs().max() == 0 for m in net.modules() if isinstance(m, torch.nn.Conv2d))


def test_pose_net_bad_inputs() -> None:
    with pytest.raises(ValueError, match="images"):
        PoseNet().pose_vectors(torch.rand(2, 9, 32, 104))
    with pytest.raises(ValueError, match="channels"):
        PoseNet((16, 32))


def _costs_reference(t: np.ndarray, s: np.ndarray, r: int, win: int, eps: float) -> np.ndarray:
    """local_costs by loops over pixels, shifts and window entries (one image, (H, W))."""
    H, W = t.shape
    h = win // 2

    def standardise(x: np.ndarray) -> np.ndarray:
        z = np.zeros_like(x)
        for y in range(H):
            for xx in range(W):
                patch = [x[j, i] for j in range(y - h, y + h + 1) for i in range(xx - h, xx + h + 1)
                         if 0 <= j < H and 0 <= i < W]
                m = sum(patch) / len(patch)
                v = sum(p * p for p in patch) / len(patch) - m * m
                z[y, xx] = (x[y, xx] - m) / np.sqrt(max(v, 0.0) + eps)
        return z

    zt, zs = standardise(t), standardise(s)
    k = 2 * r + 1
    out = np.zeros((k * k, H, W))
    for dy in range(-r, r + 1):
        for dx in range(-r, r + 1):
            c = (dy + r) * k + (dx + r)
            prod = np.zeros((H, W))
            for y in range(H):
                for xx in range(W):
                    ys, xs = y + dy, xx + dx
                    prod[y, xx] = zt[y, xx] * zs[ys, xs] if 0 <= ys < H and 0 <= xs < W else 0.0
            for y in range(H):
                for xx in range(W):
                    vals = [prod[j, i] for j in range(y - h, y + h + 1)
                            for i in range(xx - h, xx + h + 1) if 0 <= j < H and 0 <= i < W]
                    out[c, y, xx] = sum(vals) / len(vals)
    return out


@pytest.mark.parametrize(("r", "win"), [(1, 3), (2, 3), (1, 1), (2, 5)])
def test_local_costs_match_the_loops(r: int, win: int) -> None:
    g = torch.Generator().manual_seed(r * 10 + win)
    t, s = torch.rand(2, 1, 7, 9, generator=g, dtype=torch.float64)
    got = local_costs(t[None], s[None], r, win, eps=1e-3)[0].numpy()
    np.testing.assert_allclose(got, _costs_reference(t[0].numpy(), s[0].numpy(), r, win, 1e-3),
                               rtol=1e-10, atol=1e-12)


def test_local_costs_find_the_shift_and_ignore_exposure() -> None:
    g = torch.Generator().manual_seed(0)
    big = torch.rand(1, 1, 20, 24, generator=g)
    t = big[..., 4:16, 4:20]
    s = big[..., 5:17, 2:18]            # t(y, x) = big(y + 4, x + 4), s(y, x) = big(y + 5, x + 2)
    c = local_costs(t, s, radius=3)
    inner = c[..., 3:-3, 3:-3]
    # So s(y - 1, x + 2) = t(y, x): shift (dy, dx) = (-1, 2) wins (a 3x3 window of noise can
    # match elsewhere by chance at a pixel or two).
    assert (inner.argmax(1) == (-1 + 3) * 7 + (2 + 3)).float().mean() > 0.95
    # A gain and an offset (an exposure change) leave the costs as they were, up to eps.
    exact = local_costs(t.double(), s.double(), radius=3, eps=1e-12)
    lit = local_costs(t.double(), 1.7 * s.double() + 0.1, radius=3, eps=1e-12)
    torch.testing.assert_close(lit, exact, rtol=1e-8, atol=1e-8)


def test_local_costs_gradcheck() -> None:
    g = torch.Generator().manual_seed(0)
    t = torch.rand(1, 1, 5, 6, dtype=torch.float64, generator=g, requires_grad=True)
    src = torch.rand(1, 1, 5, 6, dtype=torch.float64, generator=g, requires_grad=True)
    assert torch.autograd.gradcheck(lambda a, b: local_costs(a, b, 1), (t, src))
    # An untextured patch (variance 0): eps keeps the square root's gradient finite.
    flat = torch.full((1, 1, 5, 6), 0.5, dtype=torch.float64, requires_grad=True)
    assert torch.autograd.gradcheck(lambda a, b: local_costs(a, b, 1), (flat, src))


def test_local_costs_bad_inputs() -> None:
    x = torch.rand(1, 1, 8, 8)
    with pytest.raises(ValueError, match="target, source"):
        local_costs(x, torch.rand(1, 1, 8, 9), 2)
    with pytest.raises(ValueError, match="target, source"):
        local_costs(torch.rand(1, 3, 8, 8), torch.rand(1, 3, 8, 8), 2)
    for bad in (-1, 1.5, True):
        with pytest.raises(ValueError, match="radius"):
            local_costs(x, x, bad)
    for bad in (0, 2, 3.0):
        with pytest.raises(ValueError, match="window"):
            local_costs(x, x, 1, bad)


def test_cost_pose_net_reads_motion_and_ignores_exposure() -> None:
    torch.manual_seed(0)
    net = CostPoseNet(scale=0.1)
    g = torch.Generator().manual_seed(1)
    frame = torch.rand(2, 1, 3, 64, 96, generator=g).expand(2, 3, 3, 64, 96)
    T_12, T_32 = net(frame)
    assert T_12.shape == T_32.shape == (2, 4, 4)
    # Motion changes the prediction; an exposure change of the sources hardly does (only
    # through the standardisation's eps).
    moving = torch.stack([frame[:, 1].roll(4, -1), frame[:, 1], frame[:, 1].roll(-4, -1)], 1)
    T_m, _ = net(moving)
    lit = frame.clone()
    lit[:, [0, 2]] = 0.8 * lit[:, [0, 2]] + 0.1
    with torch.no_grad():
        # (Pooled noise has a low contrast, where eps = 1e-4 weighs most: 4 % of its variance.)
        assert (net(lit)[0] - T_12).abs().max() < 0.2 * (T_m - T_12).abs().max()
    T_m[:, :3, 3].sum().backward()
    assert net.convs[0].weight.grad.abs().sum() > 0
    with pytest.raises(ValueError, match="images"):
        net.pose_vectors(torch.rand(2, 9, 32, 104))
    assert isinstance(build_model(18, pose_net="costs").pose, CostPoseNet)
    with pytest.raises(ValueError, match="pose_net"):
        build_model(18, pose_net="flow")


@pytest.mark.parametrize("kind", ["pairs", "cost-pairs"])
def test_pair_pose_nets_read_each_pair_alike(kind: str) -> None:
    torch.manual_seed(0)
    net = build_model(18, pose_channels="sfmlearner", pose_net=kind).pose
    x = torch.rand(3, 3, 3, 32, 104)
    T_12, T_32 = net(x)
    assert T_12.shape == T_32.shape == (3, 4, 4)
    # The pair (2, 3) is read by the same function as (1, 2): moved to the front of another
    # snippet it gives the same motion, T_23, and T_32 is its rigid inverse.
    shifted = torch.stack([x[:, 1], x[:, 2], x[:, 0]], 1)
    T_23, _ = net(shifted)
    eye = torch.eye(4).expand(3, 4, 4)
    torch.testing.assert_close(T_32 @ T_23, eye, atol=1e-5, rtol=0)
    # A snippet standing still at a constant frame gives the same step both ways.
    still = x[:, :1].expand(3, 3, 3, 32, 104)
    A, B = net(still)
    torch.testing.assert_close(A @ B, eye, atol=1e-5, rtol=0)
    assert (T_12 - eye).abs().max() < 0.05   # the 0.01 output scale starts near the identity
    T_32[:, :3, 3].sum().backward()
    assert net.convs[0].weight.grad.abs().sum() > 0
    with pytest.raises(ValueError, match="images"):
        net.pose_vectors(torch.rand(2, 9, 32, 104))
    assert isinstance(net, PairPoseNet if kind == "pairs" else CostPoseNet)
    with pytest.raises(ValueError, match="channels"):
        PairPoseNet((16, 32))


def test_sfm_model_layout() -> None:
    torch.manual_seed(0)
    model = build_model(18, num_scales=2, pose_channels="sfmlearner").eval()  # BN: no batch stats
    images = torch.rand(2, 3, 3, 32, 104)
    depths, T_12, T_32 = model(images)
    assert [tuple(d.shape) for d in depths] == [(2, 3, 1, 32, 104), (2, 3, 1, 16, 52)]
    # Frame j of snippet b is the depth net applied to images[b, j] alone.
    alone = model.depth(images[1, 2:3])[0]
    torch.testing.assert_close(depths[0][1, 2], alone[0], rtol=1e-4, atol=1e-4)
    assert T_12.shape == (2, 4, 4)
    with pytest.raises(ValueError, match="pose_channels"):
        build_model(18, pose_channels="tiny")
