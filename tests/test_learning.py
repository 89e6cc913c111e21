"""The learning ladder: does the objective identify depth and pose when nothing else is learned?

Each rung removes unknowns, on snippets rendered without photometric inconsistency (constant
exposure, no moving cars), so that a failure is the objective's or the optimiser's and not the
data's (the schemes are in `examples.kitti.ladder`; the docs page "Does the paper's claim
hold?" says what each needed and what that says about training networks):

* rung (a): free per-pixel depth of one snippet, true poses, the baseline objective;
* rung (b): free poses from a perturbed start, true depth, the baseline objective;
* rung (c): the networks overfit 8 snippets (minutes; run with ``GEOMLOSS_TEST_SLOW=1``).
"""

from __future__ import annotations

import os
import subprocess
from dataclasses import replace
from pathlib import Path
from typing import Any

import numpy as np
import pytest
import torch
import torch.nn.functional as F

from examples.kitti.cost_volume import cost_volume_loss
from examples.kitti.ladder import (
    TRAIN_DRIVE,
    free_depth,
    free_poses,
    load_snippets,
    perturb,
    pose_errors,
    scaled_abs_rel,
)
from geomloss.objective import ABLATIONS, snippet_losses
from geomloss.se3 import se3_inverse

REPO = Path(__file__).resolve().parents[1]


def _clean_drive(root: Path, frames: int, size: tuple[int, int]) -> Path:
    """A drive without photometric inconsistency: constant exposure, no moving car."""
    from examples.kitti.synthetic import Inconsistency, generate

    generate(root, frames=frames, test_frames=3, size=size, seed=0, workers=1,
             lidar_azimuths=256, inconsistency=Inconsistency(exposure=0.0, cars="none"))
    return root


@pytest.fixture(scope="module")
def clean(tmp_path_factory: pytest.TempPathFactory) -> Path:
    return _clean_drive(tmp_path_factory.mktemp("clean"), 24, (96, 320))


def test_rung_a_free_depth_with_true_poses(clean: Path) -> None:
    s = load_snippets(clean, [4])
    # Metric poses, so the depth keeps its metric scale (no normalisation); a smoothness weight
    # of 0.3 (3x the paper's) fills the untextured surfaces.
    config = replace(ABLATIONS["baseline"], normalize_depth=False, beta=0.3)
    depth = free_depth(s, config)
    constant = scaled_abs_rel(torch.full_like(depth, 10.0), s["gt"])
    err = scaled_abs_rel(depth, s["gt"])
    assert err <= 0.10 < constant, (err, constant)


def test_rung_b_pose_from_perturbed_start_with_true_depth(clean: Path) -> None:
    s = load_snippets(clean, [4, 10, 16])
    g = torch.Generator().manual_seed(0)
    start_12, start_32 = perturb(s["T_12"], g), perturb(s["T_32"], g)
    rot0, dir0 = pose_errors(start_12, s["T_12"])
    assert (rot0 > 0.99).all() and (dir0 > 2).all()  # the start is really off
    T_12, T_32 = free_poses(s, ABLATIONS["baseline"], start_12, start_32)
    for T, T_true in ((T_12, s["T_12"]), (T_32, s["T_32"])):
        rot, direction = pose_errors(T, T_true)
        assert np.all(rot < 0.1) and np.all(direction < 1.0), (rot, direction)


@pytest.fixture(scope="module")
def clean_small(tmp_path_factory: pytest.TempPathFactory) -> Path:
    return _clean_drive(tmp_path_factory.mktemp("clean_small"), 16, (64, 208))


def test_mean_aligned_multiview_term_biases_the_pose_under_forward_motion(
    clean_small: Path,
) -> None:
    """The study's clearest network-free finding, pinned: with exact depths the paper's mean
    scale alignment (Eqs. 8-9) is not 1 under forward motion, so the consistency terms pull the
    pose away from the truth; comparing with the projected depth (SC-SfMLearner) does not.
    (Measured here: 1.91° against 0.70° of translation direction.)"""
    s = load_snippets(clean_small, [3, 7, 11], matches=100)
    g = torch.Generator().manual_seed(1000)
    start_12, start_32 = perturb(s["T_12"], g), perturb(s["T_32"], g)

    def direction_error(config) -> float:
        T_12, T_32 = free_poses(s, config, start_12, start_32, steps=200)
        return float(np.mean([pose_errors(T_12, s["T_12"])[1], pose_errors(T_32, s["T_32"])[1]]))

    mean_aligned = direction_error(ABLATIONS["multiview"])
    projected = direction_error(replace(ABLATIONS["multiview"], depth_variant="projected"))
    assert mean_aligned > 2 * projected and projected < 1.0, (mean_aligned, projected)


def test_ssim_shortens_the_forward_step(clean_small: Path) -> None:
    """Pinned from the study: started at the true pose with the true depth, the SSIM term's
    optimum makes the step to the frame ahead shorter than the step from the frame behind
    (|t_32| / |t_12| 4 % below the truth: warping the frame ahead magnifies it, warping the
    frame behind shrinks it, and SSIM's contrast term scores the magnified image's resampling
    blur), the L1 term's does not (measured: 0.958 against 0.993 of the true ratio)."""
    s = load_snippets(clean_small, [3, 7])

    def ratio_to_truth(alpha: float) -> float:
        T_12, T_32 = free_poses(s, replace(ABLATIONS["baseline"], alpha=alpha), s["T_12"],
                                s["T_32"], steps=200)

        def ratio(a: torch.Tensor, b: torch.Tensor) -> torch.Tensor:
            return b[:, :3, 3].norm(dim=1) / a[:, :3, 3].norm(dim=1)

        return float((ratio(T_12, T_32) / ratio(s["T_12"], s["T_32"])).mean())

    ssim, l1 = ratio_to_truth(0.0), ratio_to_truth(1.0)
    assert ssim < l1 - 0.02 and abs(l1 - 1.0) < 0.02, (ssim, l1)


def test_shared_valid_mask_keeps_the_step_ratio_from_depth_errors(clean_small: Path) -> None:
    """Pinned from the study: with a depth whose error grows with distance (``D**0.8`` and
    ``D**1.25``, mean kept) the optimal ratio of the forward to the backward step moves more
    than twice as far with each pair over its own valid pixels as with the pixels valid in both
    (``shared_valid``): the frame ahead loses the near image borders, so the two steps are
    fitted to different depths. (Measured on snippets 3 and 7, L1 only: the ratio to the truth's
    moves by 0.036 between the two distortions with per-pair masks, by 0.014 with the shared
    one.)"""
    s = load_snippets(clean_small, [3, 7])
    true = s["depths"]

    def ratio(a: torch.Tensor, b: torch.Tensor) -> torch.Tensor:
        return b[:, :3, 3].norm(dim=1) / a[:, :3, 3].norm(dim=1)

    def spread(shared: bool) -> float:
        found = []
        for gamma in (0.8, 1.25):
            d = true**gamma
            config = replace(ABLATIONS["baseline"], alpha=1.0, shared_valid=shared)
            T_12, T_32 = free_poses({**s, "depths": d * (true.mean() / d.mean())}, config,
                                    s["T_12"], s["T_32"], steps=200)
            found.append(float((ratio(T_12, T_32) / ratio(s["T_12"], s["T_32"])).mean()))
        return found[1] - found[0]

    own, shared = spread(False), spread(True)
    assert own > 1.5 * shared > 0, (own, shared)


def _normalised_truth(s: dict[str, torch.Tensor]) -> tuple[torch.Tensor, ...]:
    """The target's true depth and the true poses in the normalised objective's unit (the
    target's mean depth)."""
    depth = s["depths"][:, 1]
    mean = depth.mean(dim=(1, 2, 3))[:, None]
    T_12, T_32 = s["T_12"].clone(), s["T_32"].clone()
    T_12[:, :3, 3] /= mean
    T_32[:, :3, 3] /= mean
    return depth, T_12, T_32


def test_cost_volume_target_agrees_with_the_truth(clean_small: Path) -> None:
    # With the true poses the sweep's winner is near the true depth: the target is far smaller
    # at the true depth than at a constant one, is blind to the depth's scale (the objective's
    # normalisation), and pulls a constant depth with a finite gradient.
    s = load_snippets(clean_small, [3, 7])
    truth, T_12, T_32 = _normalised_truth(s)
    const = torch.full_like(truth, 10.0, requires_grad=True)

    def loss(d: torch.Tensor) -> torch.Tensor:
        return cost_volume_loss(d, s["images"], T_12, T_32, s["K"])

    at_truth, at_const = loss(truth), loss(const)
    a, b = at_truth.item(), at_const.detach().item()
    assert a < 0.5 * b, (a, b)
    assert torch.equal(loss(truth * 7.0), at_truth)
    (g,) = torch.autograd.grad(at_const, const)
    assert torch.isfinite(g).all() and g.abs().sum() > 0
    # The same at half the resolution (the sweep 4x cheaper).
    half = [cost_volume_loss(d, s["images"], T_12, T_32, s["K"], scale=2) for d in (truth, const)]
    assert half[0].item() < 0.5 * half[1].item(), half
    (g,) = torch.autograd.grad(half[1], const)
    assert torch.isfinite(g).all() and g.abs().sum() > 0
    for bad, match in ((0, "scale: expected"), (2.0, "scale: expected"), (7, "scale: 7 does not")):
        with pytest.raises(ValueError, match=match):
            cost_volume_loss(truth, s["images"], T_12, T_32, s["K"], scale=bad)


def test_cost_volume_target_without_motion_is_zero() -> None:
    # Zero motion over untextured frames: every plane costs the same, nothing beats the
    # network's depth, and the target is 0 with a zero gradient (an empty mask, no NaN).
    images = torch.full((1, 3, 3, 16, 40), 0.5)
    K = torch.tensor([[20.0, 0.0, 19.5], [0.0, 20.0, 7.5], [0.0, 0.0, 1.0]]).expand(1, 3, 3)
    T = torch.eye(4).expand(1, 4, 4)
    depth = torch.rand(1, 1, 16, 40, generator=torch.Generator().manual_seed(0)) + 1
    depth.requires_grad_()
    loss = cost_volume_loss(depth, images, T, se3_inverse(T), K, planes=8)
    (g,) = torch.autograd.grad(loss, depth)
    assert loss.detach().item() == 0.0 and torch.equal(g, torch.zeros_like(g))


def _rung_c_frames(tmp_path: Path) -> tuple[Any, Path, list[int], dict[str, torch.Tensor],
                                            torch.Tensor, torch.Tensor]:
    """Rung (c)'s data: the demo's settings (``GEOMLOSS_RUNG_C_STEPS`` overrides its steps, for a
    quick run of the code), a clean drive rendered at the demo's size, its 8 snippets with their
    truth, and their frames and ``K`` at the training size (resized as `prepare` does)."""
    from examples.kitti import demo
    from examples.kitti.dataset import read_rgb
    from examples.kitti.ladder import TRAIN_DRIVE
    from geomloss.pinhole import scale_intrinsics

    steps = os.environ.get("GEOMLOSS_RUNG_C_STEPS")
    args = demo._parser().parse_args(["--out", str(tmp_path)] + (["--steps", steps] if steps else []))
    H, W = args.size
    root = _clean_drive(tmp_path / "kitti", 34, tuple(args.gen_size))
    targets = [2 + 4 * k for k in range(8)]
    s = load_snippets(root, targets)
    frames = root / "raw" / TRAIN_DRIVE[:10] / TRAIN_DRIVE / "image_02" / "data"
    images = torch.stack([torch.stack([read_rgb(frames / f"{j:010d}.png", H, W)
                                       for j in (t - 1, t, t + 1)]) for t in targets])
    K = scale_intrinsics(s["K"], W / s["gt"].shape[-1], H / s["gt"].shape[-2])
    return args, root, targets, s, images, K


def _scored(depth: torch.Tensor, s: dict[str, torch.Tensor]) -> float:
    """abs_rel of a training-size depth, upsampled to the ground truth's size."""
    up = F.interpolate(depth, size=s["gt"].shape[-2:], mode="bilinear", align_corners=False)
    return scaled_abs_rel(up, s["gt"])


def _objective_floor(s: dict[str, torch.Tensor], images: torch.Tensor, K: torch.Tensor) -> float:
    """What the objective itself identifies on these frames: rung (a)'s scheme, true poses."""
    small = {**s, "images": images, "K": K}
    return _scored(free_depth(small, replace(ABLATIONS["baseline"], normalize_depth=False,
                                             beta=0.3)), s)


@pytest.mark.skipif(not os.environ.get("GEOMLOSS_TEST_SLOW"),
                    reason="minutes of training; set GEOMLOSS_TEST_SLOW=1")
def test_rung_c_networks_overfit_eight_snippets(tmp_path: Path) -> None:
    """The demo's training of its baseline row (`examples.kitti.demo.train_command` with the
    demo's defaults: networks, objective, optimiser, schedule, image size) on 8 clean snippets,
    scored on their own target frames. Beside it, what the objective itself identifies on the
    same frames (`_objective_floor`), which a network trained on the objective is not expected
    to beat."""
    from examples.kitti import demo
    from examples.kitti.checkpoint import load_checkpoint
    from examples.kitti.prepare import prepare, raw_snippets

    args, root, targets, s, images, K = _rung_c_frames(tmp_path)
    stems = {f"{t:010d}" for t in targets}
    snippets = [sn for sn in raw_snippets(root / "raw")
                if TRAIN_DRIVE in sn.paths[1] and sn.frames[1] in stems]
    assert len(snippets) == 8
    dump = tmp_path / "dump"
    prepare(snippets, dump, height=args.size[0], width=args.size[1], workers=1, quiet=True)
    run = tmp_path / "run"
    subprocess.run(demo.train_command(args, "baseline", dump, run), check=True, cwd=REPO,
                   env={**os.environ, "OMP_NUM_THREADS": "1"}, stdout=subprocess.DEVNULL)
    model, _ = load_checkpoint(run / "checkpoint.pt")
    with torch.no_grad():
        err = _scored(model.depth(images[:, 1])[0], s)
    constant = scaled_abs_rel(torch.full_like(s["gt"], 10.0), s["gt"])
    floor = _objective_floor(s, images, K)
    print(f"rung (c): abs_rel {err:.4f} after {args.steps} steps at {args.size[0]}x"
          f"{args.size[1]}; the objective's own best depth (rung (a)'s scheme, true poses) "
          f"{floor:.4f}; constant {constant:.4f}")
    assert err <= 0.10, (err, floor, constant)


@pytest.mark.skipif(not os.environ.get("GEOMLOSS_TEST_SLOW"),
                    reason="minutes of training; set GEOMLOSS_TEST_SLOW=1")
def test_rung_c_with_a_cost_volume_target(tmp_path: Path) -> None:
    """Rung (c)'s networks, objective and optimiser settings (the demo's defaults, through
    `train`'s own `objective_config` and `learning_rate`), trained by a plain loop (no
    augmentation) with `cost_volume_loss` added from step 200 (weight 0.1): the global search
    that rung (a) needed, under the network's own poses. Scored against `_objective_floor`."""
    from examples.kitti import demo
    from examples.kitti import train as train_mod
    from examples.kitti.models import build_model

    args, root, targets, s, images, K = _rung_c_frames(tmp_path)
    t = train_mod.parse_args(demo.train_command(args, "baseline", tmp_path, tmp_path / "run")[3:])
    config = train_mod.objective_config(t)
    torch.manual_seed(t.seed)
    model = build_model(t.resnet, num_scales=t.num_scales, pose_channels=t.pose_channels,
                        depth_output=t.depth_output, pose_scale=t.pose_scale,
                        depth_downsample=t.depth_downsample, pose_net=t.pose_net)
    opt = torch.optim.Adam(model.parameters(), lr=t.lr)
    g = torch.Generator().manual_seed(t.seed)
    model.train()
    for step in range(t.steps):
        for group in opt.param_groups:
            group["lr"] = train_mod.learning_rate(t, step)
        idx = torch.randperm(len(targets), generator=g)[: t.batch_size]
        depths, T_12, T_32 = model(images[idx])
        loss = snippet_losses(config, images[idx], depths, T_12, T_32, K[idx])["total"]
        if step >= 200:
            loss = loss + 0.1 * cost_volume_loss(depths[0][:, 1], images[idx], T_12, T_32,
                                                 K[idx])
        opt.zero_grad()
        loss.backward()
        opt.step()
    model.eval()
    with torch.no_grad():
        err = _scored(model.depth(images[:, 1])[0], s)
    floor = _objective_floor(s, images, K)
    print(f"rung (c) with the cost-volume target: abs_rel {err:.4f} after {t.steps} steps; "
          f"the objective's own best depth {floor:.4f}")
    assert err <= 1.25 * floor, (err, floor)
