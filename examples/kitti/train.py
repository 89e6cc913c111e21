"""Train the depth and pose networks with any configuration of :mod:`geomloss.objective`.

Usage (one process, or the same command under ``torchrun --nproc_per_node=N``)::

    python -m examples.kitti.train --data DUMP --config mask --out runs/mask --steps 200000
    torchrun --standalone --nproc_per_node=4 -m examples.kitti.train --data DUMP --config mask ...

``DUMP`` is a directory written by ``python -m examples.kitti.prepare`` (3-view snippets and their
SIFT matches); ``--config`` names a row of the paper's ablation table
(``geomloss.objective.ABLATIONS``: baseline, epipolar, reprojection, depth_consistency, multiview,
mask).

Schedule. The ``--steps`` optimisation steps are split into three stages:

1. ``--pretrain-steps`` without the match terms (epipolar and re-projection off), optional;
2. the configuration with the composite mask switched off;
3. ``--refine-steps`` (default: a quarter of ``--steps`` when the configuration uses the mask,
   otherwise 0): the full configuration, composite mask included -- the paper's final refinement.

Adam (lr 1e-4, betas 0.9/0.999; ``--lr-decay-at F`` multiplies it by ``--lr-decay`` after the
fraction ``F`` of the steps), ``--batch-size`` snippets per process (4 by default, the
paper's). Rank 0 writes everything under ``--out``: ``checkpoint.pt`` every ``--ckpt-every``
steps and at the end (atomically: a temporary file, then ``os.replace``), ``history.jsonl``
(one line of loss terms per step), ``tb/`` (TensorBoard scalars and depth images) and
``summary.json`` and ``settings.json`` (what defines the run: data, configuration, schedule,
optimiser, model and seed).

Resume. ``--resume`` continues from ``<out>/checkpoint.pt``: model, optimizer, step, the
non-finite counters and every rank's RNG states are restored and the data order is a function of
(seed, epoch, step), so on the CPU a resumed run's losses equal an uninterrupted run's, however
often it is killed (a torn last line of ``history.jsonl`` is dropped, the temporary files of a
killed write are removed). ``--resume`` refuses a checkpoint written with other settings and
names them; ``--steps`` may change (to extend a run; ``--refine-steps`` and ``--lr-decay-at``
derive from it, so give them explicitly then), ``--allow-changed SETTING ...`` accepts others.
``--resume`` without a checkpoint is an error; ``--resume-if-exists`` continues if there is one
and starts afresh otherwise (what the demo does). A fresh run into a folder that holds a run is an
error unless ``--overwrite``. Checkpoints are read with ``torch.load(weights_only=True)``
(:mod:`examples.kitti.checkpoint`): a hostile file cannot run code.

Non-finite steps. A step whose loss or gradient is not finite is skipped (no optimizer update,
BatchNorm's running statistics put back as they were before its forward pass) and counted in
``summary.json``; after ``--max-nonfinite`` such steps in a row training stops with exit code 3
(``summary.json`` written). Match rows with a NaN/inf coordinate in the dump are made invalid when
read and counted (``nonfinite_matches``).

Errors. A user error (a missing or malformed file, a refused resume, a checkpoint that does not
load) is one line, ``error: <file>:<line>: <what>``, exit code 2; ``--debug`` shows the traceback.

Distributed: under ``torchrun`` the model is wrapped in ``DistributedDataParallel`` (gloo on the
CPU, NCCL on GPUs) and each rank reads its own shard through a ``DistributedSampler``; the
effective batch is ``N * --batch-size``. At the end the ranks' parameters are compared (they must
be identical) and the result goes into ``summary.json``.
"""

from __future__ import annotations

import argparse
import dataclasses
import json
import math
import os
import random
import sys
import time
from collections.abc import Iterator, Sequence
from typing import Any

import numpy as np
import torch
import torch.distributed as dist
from torch.utils.data import DataLoader, Dataset, DistributedSampler

from examples.kitti import checkpoint
from examples.kitti.cost_volume import cost_volume_loss
from examples.kitti.dump import write_json
from examples.kitti.errors import USER_ERRORS, UserError, report
from examples.kitti.models import POSE_NETS, model_from_settings
from geomloss.objective import ABLATIONS, ObjectiveConfig, snippet_losses

__all__ = [
    "parse_args",
    "train",
    "Trainer",
    "main",
    "stage_config",
    "learning_rate",
    "settings",
    "NonFiniteError",
    "SETTINGS",
]


class NonFiniteError(RuntimeError):
    """Raised after ``--max-nonfinite`` consecutive steps with a non-finite loss or gradient."""


#: The arguments that define a run: ``--resume`` refuses a checkpoint written with other values
#: (unless ``--allow-changed`` names them). ``--steps`` may change (it extends or shortens the
#: run); the rest (``--out``, ``--workers``, ``--device``, logging, ``--stop-at``,
#: ``--max-nonfinite``) does not change what is computed.
SETTINGS = (
    "data", "config", "pretrain_steps", "refine_steps", "batch_size", "lr", "lr_decay_at",
    "lr_decay", "beta1", "beta2", "resnet", "pretrained", "pose_channels", "pose_net",
    "rotation",
    "min_depth", "max_depth", "depth_output", "depth_downsample", "pose_scale", "num_scales",
    "alpha", "beta", "depth_variant", "multiview_depth", "valid_mask", "seed",
    "clip_grad", "no_augment", "flip", "ema",
    "cost_volume", "cost_volume_planes", "cost_volume_scale", "cost_volume_from",
)


def _flag(name: str) -> str:
    return "--" + name.replace("_", "-")


def _parser() -> argparse.ArgumentParser:
    """The trainer's command line, one argument group per concern (data, schedule, model,
    objective, run, resume, augmentation, output); ``vars(args)`` keeps the flags' order."""
    p = argparse.ArgumentParser(
        prog="python -m examples.kitti.train",
        description="Train depth + pose networks with a geomloss objective configuration.",
    )
    _data_flags(p.add_argument_group("data"))
    _schedule_flags(p.add_argument_group("schedule and optimiser"))
    _model_flags(p.add_argument_group("networks"))
    _objective_flags(p.add_argument_group("objective (default: the --config row's)"))
    _process_flags(p.add_argument_group("process and logging"))
    _resume_flags(p.add_argument_group("resume and stopping"))
    _augment_flags(p.add_argument_group("step and augmentation"))
    g = p.add_argument_group("output")
    g.add_argument("--no-progress", action="store_true", help="no tqdm progress bar")
    g.add_argument("--no-tensorboard", action="store_true")
    g.add_argument("--debug", action="store_true", help="show the traceback of a user error")
    return p


def _data_flags(g: argparse._ArgumentGroup) -> None:
    g.add_argument("--data", required=True, help="directory written by examples.kitti.prepare")
    g.add_argument("--config", default="mask", choices=sorted(ABLATIONS), help="ablation row")
    g.add_argument("--out", default="runs/train", help="output directory (rank 0 writes here)")


def _schedule_flags(g: argparse._ArgumentGroup) -> None:
    g.add_argument("--steps", type=int, default=200_000, help="total optimisation steps")
    g.add_argument("--pretrain-steps", type=int, default=0, help="first steps without matches")
    g.add_argument(
        "--refine-steps",
        type=int,
        default=None,
        help="last steps with the composite mask (default: steps/4 if the config uses the mask)",
    )
    g.add_argument("--batch-size", type=int, default=4, help="snippets per process")
    g.add_argument("--lr", type=float, default=1e-4, help="Adam learning rate")
    g.add_argument(
        "--lr-decay-at",
        type=float,
        default=None,
        help="fraction of --steps after which the learning rate is multiplied by --lr-decay "
        "(monodepth2's step decay; default: constant learning rate, as the paper)",
    )
    g.add_argument("--lr-decay", type=float, default=0.1, help="factor of the step decay")
    g.add_argument("--beta1", type=float, default=0.9)
    g.add_argument("--beta2", type=float, default=0.999)
    g.add_argument(
        "--ema",
        type=float,
        default=0.0,
        help="decay per step of an exponential moving average of the weights, kept beside them "
        "in the checkpoint and used by the evaluation apps (0: off, the paper; e.g. 0.99)",
    )


def _model_flags(g: argparse._ArgumentGroup) -> None:
    g.add_argument("--resnet", type=int, default=50, choices=(18, 34, 50))
    g.add_argument(
        "--pretrained",
        action="store_true",
        help="ImageNet encoder weights from the local torch hub cache (never downloaded)",
    )
    g.add_argument("--pose-channels", default="paper", choices=("paper", "sfmlearner"))
    g.add_argument("--pose-net", default="frames", choices=POSE_NETS,
                   help="the pose network's input: the stacked frames (the paper's PoseNet), "
                   "consecutive pairs in time order (PairPoseNet), local matching costs "
                   "(CostPoseNet) or the costs of consecutive pairs")
    g.add_argument("--rotation", default="axis_angle", choices=("axis_angle", "euler"))
    g.add_argument("--min-depth", type=float, default=0.1)
    g.add_argument("--max-depth", type=float, default=100.0)
    g.add_argument("--depth-output", default="sigmoid", choices=("sigmoid", "log"),
                   help="depth network output: bounded sigmoid disparity (monodepth2, default) "
                        "or unbounded log-depth (cannot saturate under the depth normalisation)")
    g.add_argument("--depth-downsample", type=int, default=1,
                   help="the depth encoder sees the images downsampled by this factor; its depths "
                   "are upsampled back (loss and pose keep the full resolution; default: 1)")
    g.add_argument("--pose-scale", type=float, default=0.01,
                   help="pose network output scaling (SfMLearner: 0.01)")


def _objective_flags(g: argparse._ArgumentGroup) -> None:
    g.add_argument(
        "--num-scales", type=int, default=None, help="depth scales in the loss (default: config's)"
    )
    g.add_argument("--alpha", type=float, default=None,
                   help="weight of the L1 photometric term, 1 - alpha weighs SSIM (default: the "
                        "configuration's, the paper's 0.15)")
    g.add_argument("--beta", type=float, default=None,
                   help="smoothness weight (default: the configuration's, the paper's 0.1)")
    g.add_argument("--depth-variant", default=None, choices=("mean_aligned", "projected"),
                   help="depth comparison of the consistency terms (default: the configuration's, "
                   "the paper's mean alignment; projected: the exact one, SC-SfMLearner's)")
    g.add_argument("--multiview-depth", default=None, choices=("on", "off"),
                   help="the depth part of the multi-view term, Eq. 9 (default: the "
                   "configuration's, the paper's on; off: its photometric part only)")
    # Default "own", not None: no ablation row shares the mask, and a run from before this flag
    # (no "valid_mask" in its settings) then resumes under the demo's explicit "own".
    g.add_argument("--valid-mask", default="own", choices=("own", "shared"),
                   help="pixels of each pair's photometric and depth terms: own (the paper): "
                   "each warp's valid pixels; shared: the pixels valid in both warps, so that "
                   "both steps are fitted to the same pixels")
    g.add_argument("--cost-volume", type=float, default=0.0, metavar="WEIGHT",
                   help="weight of a plane-sweep target for the depth network under the pose "
                   "network's own poses (examples.kitti.cost_volume; 0: off, the paper)")
    g.add_argument("--cost-volume-planes", type=int, default=16,
                   help="fronto-parallel planes of that sweep (2 warps each, a step)")
    g.add_argument("--cost-volume-scale", type=int, default=1,
                   help="sweep at 1/N of the loss resolution (N² times cheaper)")
    g.add_argument("--cost-volume-from", type=int, default=200, metavar="STEP",
                   help="first step with the target (the poses need a start first)")


def _process_flags(g: argparse._ArgumentGroup) -> None:
    g.add_argument("--seed", type=int, default=0)
    g.add_argument("--workers", type=int, default=2, help="DataLoader worker processes")
    g.add_argument("--device", default=None, help="cpu, cuda, cuda:1 (default: cuda if available)")
    g.add_argument("--ckpt-every", type=int, default=1000, help="checkpoint every N steps")
    g.add_argument("--log-every", type=int, default=10, help="TensorBoard scalars every N steps")
    g.add_argument("--image-every", type=int, default=500, help="TensorBoard images every N")


def _resume_flags(g: argparse._ArgumentGroup) -> None:
    g.add_argument(
        "--resume",
        action="store_true",
        help="continue from <out>/checkpoint.pt (an error if there is none, or if the settings "
        "differ from the checkpoint's)",
    )
    g.add_argument(
        "--resume-if-exists",
        action="store_true",
        help="continue from <out>/checkpoint.pt if there is one, else start a fresh run",
    )
    g.add_argument(
        "--allow-changed",
        nargs="+",
        default=[],
        metavar="SETTING",
        help="settings (e.g. lr batch-size) that --resume may take from the command line "
        "although the checkpoint was written with other values",
    )
    g.add_argument(
        "--overwrite",
        action="store_true",
        help="start a fresh run even if --out already holds one (replacing it)",
    )
    g.add_argument(
        "--stop-at",
        type=int,
        default=None,
        help="leave after this global step (with a checkpoint), e.g. for time-limited jobs",
    )
    g.add_argument("--max-nonfinite", type=int, default=10, help="stop after K bad steps in a row")


def _augment_flags(g: argparse._ArgumentGroup) -> None:
    g.add_argument("--clip-grad", type=float, default=0.0, help="gradient-norm clip (0: off)")
    g.add_argument("--no-augment", action="store_true", help="no colour jitter / flips")
    g.add_argument("--flip", default="image-centre",
                   choices=("image-centre", "principal-point", "none"),
                   help="horizontal flip augmentation (probability 0.5): about the image centre "
                   "(K's cx mirrored), about the principal point (K unchanged: the pose network "
                   "sees the same focus of expansion for a mirrored motion) or none")


def parse_args(argv: Sequence[str] | None = None) -> argparse.Namespace:
    """The command line of the trainer (``refine_steps`` resolved, the values checked)."""
    p = _parser()
    args = p.parse_args(argv)
    allowed = {a.removeprefix("--").replace("-", "_") for a in args.allow_changed}
    unknown = sorted(allowed - set(SETTINGS))
    if unknown:
        p.error(
            f"--allow-changed: {', '.join(unknown)} is not a setting of a run "
            f"(settings: {' '.join(_flag(n)[2:] for n in SETTINGS)})"
        )
    args.allow_changed = sorted(allowed)
    if args.resume and args.resume_if_exists:
        p.error("--resume and --resume-if-exists: give one of them")
    if args.refine_steps is None:
        args.refine_steps = args.steps // 4 if ABLATIONS[args.config].use_mask else 0
    if args.pretrain_steps + args.refine_steps > args.steps:
        p.error("--pretrain-steps + --refine-steps must not exceed --steps")
    if args.lr_decay_at is not None and not 0.0 <= args.lr_decay_at <= 1.0:
        p.error(f"--lr-decay-at: expected a fraction in [0, 1], got {args.lr_decay_at}")
    if not (math.isfinite(args.cost_volume) and args.cost_volume >= 0.0):
        p.error(f"--cost-volume: expected a weight >= 0, got {args.cost_volume}")
    if args.cost_volume_planes < 2:
        p.error(f"--cost-volume-planes: expected at least 2, got {args.cost_volume_planes}")
    if args.cost_volume_scale < 1:
        p.error(f"--cost-volume-scale: expected at least 1, got {args.cost_volume_scale}")
    return args


# --------------------------------------------------------------------------------------------
# schedule, data, one step


def objective_config(args: argparse.Namespace) -> ObjectiveConfig:
    """The ablation row ``--config`` (with ``--num-scales``, ``--alpha``, ``--beta``,
    ``--depth-variant``, ``--multiview-depth``, ``--valid-mask``)."""
    cfg = ABLATIONS[args.config]
    if getattr(args, "num_scales", None):
        cfg = dataclasses.replace(cfg, num_scales=args.num_scales)
    if getattr(args, "alpha", None) is not None:
        cfg = dataclasses.replace(cfg, alpha=args.alpha)
    if getattr(args, "beta", None) is not None:
        cfg = dataclasses.replace(cfg, beta=args.beta)
    if getattr(args, "depth_variant", None) is not None:
        cfg = dataclasses.replace(cfg, depth_variant=args.depth_variant)
    if getattr(args, "multiview_depth", None) is not None:
        cfg = dataclasses.replace(cfg, multiview_depth_part=args.multiview_depth == "on")
    if getattr(args, "valid_mask", None) is not None:
        cfg = dataclasses.replace(cfg, shared_valid=args.valid_mask == "shared")
    return cfg


def stage_config(args: argparse.Namespace, step: int) -> tuple[str, ObjectiveConfig]:
    """The stage name and objective configuration of a (0-based) global step."""
    cfg = objective_config(args)
    if step < args.pretrain_steps:
        # Pre-training: photometric + smoothness (+ the dense consistency terms), no matches.
        return "pretrain", dataclasses.replace(
            cfg, use_epipolar=False, use_reprojection=False, use_mask=False
        )
    if step < args.steps - args.refine_steps:
        return "main", dataclasses.replace(cfg, use_mask=False)
    return "refine", cfg


def learning_rate(args: argparse.Namespace, step: int) -> float:
    """The learning rate of optimisation step ``step`` (0-based): constant, or step-decayed."""
    if args.lr_decay_at is not None and step >= round(args.lr_decay_at * args.steps):
        return args.lr * args.lr_decay
    return args.lr


def build_dataset(args: argparse.Namespace) -> Dataset:
    """The prepared snippet dataset under ``--data``."""
    from examples.kitti.dataset import SnippetDataset

    about = "image_centre" if args.flip == "none" else args.flip.replace("-", "_")
    return SnippetDataset(args.data, augment=not args.no_augment, seed=args.seed,
                          flip=args.flip != "none", flip_about=about)


class ResumableSampler(DistributedSampler):
    """``DistributedSampler`` whose epoch can start part-way (after ``skip`` samples).

    The order is a pure function of (seed, epoch, num_replicas, rank), as in the parent class, so a
    resumed run skips exactly the samples the interrupted one had consumed.
    """

    def __init__(self, dataset: Dataset, num_replicas: int, rank: int, seed: int) -> None:
        super().__init__(dataset, num_replicas=num_replicas, rank=rank, shuffle=True, seed=seed)
        self.skip = 0

    def __iter__(self) -> Iterator[int]:
        return iter(list(super().__iter__())[self.skip :])

    def __len__(self) -> int:
        return super().__len__() - self.skip


_STACKED = ("images", "K", "matches", "valid")


def collate(items: list[dict[str, Any]]) -> dict[str, Any]:
    """Stack the tensors the loss needs; keep the rest (names, GT of varying size) as lists."""
    out: dict[str, Any] = {k: torch.stack([it[k] for it in items]) for k in _STACKED}
    for k in items[0]:
        if k not in out:
            out[k] = [it.get(k) for it in items]
    return out


def _to_device(batch: dict[str, Any], device: torch.device) -> dict[str, Any]:
    return {
        k: v.to(device, non_blocking=True) if isinstance(v, torch.Tensor) else v
        for k, v in batch.items()
    }


def forward_losses(
    model: torch.nn.Module, config: ObjectiveConfig, batch: dict[str, Any],
    cost_volume: float = 0.0, planes: int = 16, scale: int = 1,
) -> dict[str, torch.Tensor]:
    """Networks forward and every loss term of one batch of snippets (``"total"`` included);
    with ``cost_volume > 0`` also `examples.kitti.cost_volume.cost_volume_loss` of the target's
    finest depth (``planes`` planes at ``1/scale`` resolution, L1 weight ``config.alpha``),
    weighted into the total."""
    images = batch["images"]
    depths, T_12, T_32 = model(images)
    losses = snippet_losses(
        config, images, depths, T_12, T_32, batch["K"], batch["matches"], batch["valid"]
    )
    if cost_volume > 0:
        losses["cost_volume"] = cost_volume_loss(depths[0][:, 1], images, T_12, T_32,
                                                 batch["K"], planes=planes, alpha=config.alpha,
                                                 scale=scale)
        losses["total"] = losses["total"] + cost_volume * losses["cost_volume"]
    return losses


# --------------------------------------------------------------------------------------------
# checkpoints


def settings(args: argparse.Namespace) -> dict[str, Any]:
    """What defines a run (:data:`SETTINGS`, ``steps`` and the data folder as an absolute path):
    ``settings.json`` in the run folder, and what ``--resume`` compares."""
    out = {name: getattr(args, name, None) for name in SETTINGS}
    out["data"] = os.path.realpath(args.data)
    out["steps"] = args.steps
    return out


def _check_settings(saved_args: dict[str, Any], args: argparse.Namespace, path: str) -> None:
    """Refuse to resume a checkpoint written with other settings (unless allowed by name)."""
    defaults = vars(_parser().parse_args(["--data", "."]))  # for checkpoints older than a flag
    old = {n: saved_args.get(n, defaults.get(n)) for n in SETTINGS}
    if not os.path.isabs(str(old["data"])):
        # Checkpoints before the absolute path was stored: the run folder's settings.json holds
        # it (a relative path resolved against today's directory would name another folder).
        recorded = os.path.join(args.out, "settings.json")
        if os.path.exists(recorded):
            with open(recorded) as f:
                old["data"] = json.load(f).get("data", old["data"])
    old["data"] = os.path.realpath(str(old["data"]))
    new = settings(args)
    differ = [n for n in SETTINGS if old[n] != new[n] and n not in args.allow_changed]
    if differ:
        what = ", ".join(f"{_flag(n)} {old[n]} -> {new[n]}" for n in differ)
        names = " ".join(_flag(n)[2:] for n in differ)
        raise UserError(
            f"resume: settings differ from the checkpoint's ({path}): {what}; give the original "
            f"values, or --allow-changed {names} to continue with the new ones"
        )


def _run_files(out: str) -> list[str]:
    """The files of an earlier run in ``out`` (what a fresh run would replace)."""
    names = ("checkpoint.pt", "history.jsonl", "summary.json", "settings.json")
    return [n for n in names if os.path.exists(os.path.join(out, n))]


def _start_or_resume(args: argparse.Namespace, device: torch.device) -> dict[str, Any] | None:
    """Decide between a fresh run and a resume; returns the checkpoint to resume from, or None.

    Every rank decides alike from the same files, before anything is written.
    """
    ckpt_path = os.path.join(args.out, "checkpoint.pt")
    have = os.path.isfile(ckpt_path)
    if args.resume and not have:
        raise UserError(
            f"resume: no checkpoint at {ckpt_path} (--resume-if-exists starts a fresh run "
            "when there is none)"
        )
    if have and (args.resume or args.resume_if_exists):
        ckpt = checkpoint.load(ckpt_path, device)
        _check_settings(ckpt["args"], args, ckpt_path)
        return ckpt
    used = _run_files(args.out)
    # A run killed before its first checkpoint leaves only a history and settings: nothing
    # to resume, so --resume-if-exists starts afresh over them.
    if args.resume_if_exists and "checkpoint.pt" not in used:
        used = []
    if used and not args.overwrite:
        raise UserError(
            f"out: {args.out} already holds a run ({', '.join(used)}); --resume continues it, "
            "--overwrite replaces it"
        )
    return None


# --------------------------------------------------------------------------------------------
# logging helpers


def _colormap(disp: torch.Tensor) -> np.ndarray:
    """(H, W) disparity -> (3, H, W) uint8 magma image, normalised per image (for TensorBoard)."""
    import matplotlib

    d = disp.detach().float().cpu().numpy()
    d = (d - d.min()) / max(float(d.max() - d.min()), 1e-8)
    rgb = matplotlib.colormaps["magma"](d)[..., :3]
    return (rgb * 255).astype(np.uint8).transpose(2, 0, 1)


class _NullBar:
    def update(self, n: int = 1) -> None:
        pass

    def set_postfix_str(self, s: str) -> None:
        pass

    def close(self) -> None:
        pass


# --------------------------------------------------------------------------------------------
# the trainer


def _process_group(args: argparse.Namespace) -> tuple[torch.device, bool, int, int]:
    """``(device, distributed, rank, world size)``; under ``torchrun`` the process group is
    joined (NCCL on GPUs, gloo on the CPU). Fills in ``args.device`` when it is None."""
    distributed = int(os.environ.get("WORLD_SIZE", "1")) > 1
    if args.device is None:
        args.device = "cuda" if torch.cuda.is_available() else "cpu"
    device = torch.device(args.device)
    if not distributed:
        return device, False, 0, 1
    local_rank = int(os.environ.get("LOCAL_RANK", "0"))
    if device.type == "cuda":
        device = torch.device("cuda", local_rank)
        torch.cuda.set_device(device)
    if not dist.is_initialized():
        dist.init_process_group("nccl" if device.type == "cuda" else "gloo")
    return device, True, dist.get_rank(), dist.get_world_size()


def _copies(buffers: list[torch.Tensor]) -> list[torch.Tensor]:
    """Copies of the model's buffers (BatchNorm running statistics), for `_restore`."""
    return [b.detach().clone() for b in buffers]


@torch.no_grad()
def _restore(buffers: list[torch.Tensor], copies: list[torch.Tensor]) -> None:
    """Put the buffers back as they were when `_copies` took ``copies``."""
    for b, saved in zip(buffers, copies, strict=True):
        b.copy_(saved)


class Trainer:
    """One training run, monodepth2's ``Trainer``: built in ``__init__``, run by :meth:`train`.

    The steps, by name: :meth:`build_model` and :meth:`build_loader` (in that order: the weights
    are drawn right after seeding), :meth:`restore` (a resumed run's state), :meth:`step` (one
    optimisation step with the non-finite guard), :meth:`log` (history line, progress bar,
    TensorBoard), :meth:`save` (the checkpoint, every rank's RNG state in it) and
    :meth:`finish` (the summary). Rank 0 writes every file; all ranks run every collective.

    Args:
        args: :func:`parse_args`' namespace.
        dataset: the snippets (default: :func:`build_dataset` of ``args``).
    """

    def __init__(self, args: argparse.Namespace, dataset: Dataset | None = None) -> None:
        self.args = args
        self.device, self.distributed, self.rank, self.world = _process_group(args)
        self.main_rank = self.rank == 0
        # Before anything is read or written: resume or start afresh (refusing what would mix runs).
        ckpt = _start_or_resume(args, self.device)
        if ckpt is not None and ckpt["world_size"] != self.world:
            raise UserError(
                f"resume: checkpoint written by {ckpt['world_size']} processes, now {self.world}; "
                "the data order would differ"
            )
        self.dataset = build_dataset(args) if dataset is None else dataset
        self.num_scales = objective_config(args).num_scales
        self.build_model()
        self.build_loader()
        self.ckpt_path = os.path.join(args.out, "checkpoint.pt")
        self.history_path = os.path.join(args.out, "history.jsonl")
        if self.main_rank:
            os.makedirs(args.out, exist_ok=True)
            # Partial writes of killed runs (the checkpoint's, and the history's truncation).
            checkpoint.remove_stale_tmp(self.ckpt_path)
            checkpoint.remove_stale_tmp(self.history_path)
        self.step_count, self.skipped, self.in_a_row = 0, 0, 0
        self.seconds_before, self.bad_matches = 0.0, 0
        self.last: dict[str, float] = {}
        if ckpt is not None:
            self.restore(ckpt)
            del ckpt  # the optimizer holds its own copy of the state
        if self.main_rank:
            write_json(os.path.join(args.out, "settings.json"), settings(args))
        self.writer: Any = None
        self.history: Any = None
        self.bar: Any = _NullBar()
        self.t_start = time.perf_counter()

    # ---------------------------------------------------------------------------- build

    def build_model(self) -> None:
        """Seed every RNG, draw the weights, wrap them for DDP, make the optimiser."""
        a = self.args
        # Same seed on every rank: identical initial weights (DDP broadcasts rank 0's anyway), and
        # the weights are a function of --seed alone (seeded right before they are drawn).
        torch.manual_seed(a.seed)
        np.random.seed(a.seed)  # noqa: NPY002
        random.seed(a.seed)
        self.model = model_from_settings(vars(a), self.num_scales, a.pretrained).to(self.device)
        self.net: torch.nn.Module = self.model
        if self.distributed:
            ids = [self.device.index] if self.device.type == "cuda" else None
            self.net = torch.nn.parallel.DistributedDataParallel(self.model, device_ids=ids)
        # The fused kernel updates all parameters in one pass: 2.2x faster than the default on the
        # CPU for the 20M parameters here (a third of a small-image step), same update rule.
        self.optimizer = torch.optim.Adam(
            self.model.parameters(), lr=a.lr, betas=(a.beta1, a.beta2), fused=True
        )
        self.params = [p for p in self.model.parameters() if p.requires_grad]
        # The forward pass in train mode updates BatchNorm's running statistics before the loss is
        # known: a skipped step puts them back (a few thousand numbers, copied on the device).
        self.buffers = [b for b in self.model.buffers() if b.numel()]
        # The averaged weights (every state entry: BatchNorm's statistics follow the weights they
        # normalise); evaluation uses them, training goes on from the live ones.
        self.ema: dict[str, torch.Tensor] | None = None
        if not 0 <= a.ema < 1:
            raise UserError(f"--ema: expected a decay in [0, 1), got {a.ema}")
        if a.ema > 0:
            self.ema = {k: v.detach().clone() for k, v in self.model.state_dict().items()}

    def build_loader(self) -> None:
        """The resumable sampler and the loader of this rank's shard."""
        a = self.args
        self.image_size = tuple(self.dataset[0]["images"].shape[-2:])  # for the evaluation apps
        self.sampler = ResumableSampler(self.dataset, self.world, self.rank, a.seed)
        self.steps_per_epoch = len(self.sampler) // a.batch_size
        if self.steps_per_epoch == 0:
            raise ValueError(
                f"data: {len(self.dataset)} snippets cannot fill one batch of {a.batch_size} "
                f"on each of {self.world} processes"
            )
        # The loader's own generator keeps its seed draw away from the global RNG, whose state is
        # part of the checkpoint.
        self.loader = DataLoader(
            self.dataset,
            batch_size=a.batch_size,
            sampler=self.sampler,
            num_workers=a.workers,
            drop_last=True,
            collate_fn=collate,
            pin_memory=self.device.type == "cuda",
            generator=torch.Generator().manual_seed(a.seed),
            persistent_workers=False,
        )

    def restore(self, ckpt: dict[str, Any]) -> None:
        """Continue from a checkpoint: weights, optimiser, counters and this rank's RNG states."""
        checkpoint.load_weights(self.model, ckpt["model"], self.ckpt_path)
        if self.ema is not None:
            if not isinstance(ckpt.get("ema"), dict) or set(ckpt["ema"]) != set(self.ema):
                raise checkpoint.CheckpointError(
                    f"{self.ckpt_path}: no averaged weights for --ema {self.args.ema}")
            self.ema = {k: v.to(self.device) for k, v in ckpt["ema"].items()}
        self.optimizer.load_state_dict(ckpt["optimizer"])
        self.step_count, self.skipped = ckpt["step"], ckpt["skipped"]
        self.in_a_row = ckpt["in_a_row"]
        self.seconds_before = ckpt.get("train_seconds", 0.0)
        self.bad_matches = ckpt.get("nonfinite_matches", 0)
        checkpoint.set_rng_state(ckpt["rng"][self.rank])

    # ---------------------------------------------------------------------------- the loop

    def train(self) -> dict[str, Any]:
        """Run the steps up to ``--stop-at`` (or ``--steps``); returns :meth:`finish`'s summary."""
        a = self.args
        self._open_logs()
        stop_at = a.steps if a.stop_at is None else min(a.stop_at, a.steps)
        self.t_start, self.steps_this_run = time.perf_counter(), 0
        self.net.train()
        try:
            while self.step_count < stop_at:
                for batch in self._epoch():
                    if self.step_count >= stop_at:
                        break
                    batch = _to_device(batch, self.device)
                    stage, finite = self.step(batch)
                    self.log(stage, finite, batch)
                    if self.in_a_row >= a.max_nonfinite:
                        self._stop_nonfinite()
                    if self.step_count % a.ckpt_every == 0 or self.step_count == stop_at:
                        self.save()
        finally:
            self._close_logs()
        return self.finish()

    def _epoch(self) -> DataLoader:
        """The loader at the current step: the epoch's order, the part already consumed skipped."""
        epoch, offset = divmod(self.step_count, self.steps_per_epoch)
        self.sampler.set_epoch(epoch)
        if hasattr(self.dataset, "set_epoch"):
            self.dataset.set_epoch(epoch)  # augmentation draws depend on (seed, index, epoch)
        self.sampler.skip = offset * self.args.batch_size
        return self.loader

    def step(self, batch: dict[str, Any]) -> tuple[str, bool]:
        """One optimisation step on a batch on the device; returns its stage and whether it was
        finite (else skipped).

        A non-finite loss or gradient (on any rank: the gradients are all-reduced) skips the
        update and puts BatchNorm's running statistics back as they were before the forward pass.
        """
        a, step = self.args, self.step_count
        stage, cfg = stage_config(a, step)
        for group in self.optimizer.param_groups:
            group["lr"] = learning_rate(a, step)
        self.bad_matches += sum(batch.get("nonfinite_matches", []))
        saved_buffers = _copies(self.buffers)
        weight = a.cost_volume if step >= a.cost_volume_from else 0.0
        losses = forward_losses(self.net, cfg, batch, weight, a.cost_volume_planes,
                                a.cost_volume_scale)
        self.optimizer.zero_grad(set_to_none=True)
        losses["total"].backward()
        max_norm = a.clip_grad if a.clip_grad > 0 else math.inf
        grad_norm = torch.nn.utils.clip_grad_norm_(self.params, max_norm)
        names = sorted(losses)
        values = torch.stack([losses[k].detach().float().reshape(()) for k in names])
        values = torch.cat([values, grad_norm.detach().float().reshape(1)])
        if self.distributed:
            # Gradients are all-reduced, so a NaN anywhere is a NaN everywhere; the loss values
            # are averaged for logging. One host sync per step, here.
            dist.all_reduce(values)
            values /= self.world
        values_list = values.tolist()
        finite = all(math.isfinite(v) for v in values_list)
        if finite:
            self.optimizer.step()
            self.in_a_row = 0
            self._average(step)
        else:
            self.optimizer.zero_grad(set_to_none=True)
            _restore(self.buffers, saved_buffers)
            self.skipped += 1
            self.in_a_row += 1
        self.step_count += 1
        self.steps_this_run += 1
        self.last = dict(zip(names + ["grad_norm"], values_list, strict=True))
        return stage, finite

    @torch.no_grad()
    def _average(self, step: int) -> None:
        """Move the averaged weights towards the live ones (after a kept step ``step``)."""
        if self.ema is None:
            return
        # The warm-up (TensorFlow's ExponentialMovingAverage with num_updates) keeps the average
        # from remembering the random initial weights for 1 / (1 - decay) steps.
        decay = min(self.args.ema, (1 + step) / (10 + step))
        for k, v in self.model.state_dict().items():
            if v.is_floating_point():
                self.ema[k].lerp_(v, 1.0 - decay)
            else:
                self.ema[k].copy_(v)

    # ---------------------------------------------------------------------------- log, save

    def _open_logs(self) -> None:
        """Rank 0: TensorBoard, the history (a fresh run's old files removed, a resumed run's
        lines after its checkpoint dropped) and the progress bar."""
        a, step = self.args, self.step_count
        if not self.main_rank:
            return
        if not a.no_tensorboard:
            from torch.utils.tensorboard import SummaryWriter

            self.writer = SummaryWriter(os.path.join(a.out, "tb"), purge_step=step)
        if step == 0:
            # A fresh run (allowed by _start_or_resume) replaces an old run's files; the old
            # checkpoint goes too, or a kill before the first save would leave it to --resume.
            for name in ("history.jsonl", "summary.json", "checkpoint.pt"):
                if os.path.exists(os.path.join(a.out, name)):
                    os.remove(os.path.join(a.out, name))
        else:
            _truncate_history(self.history_path, step)
        self.history = open(self.history_path, "a", buffering=1)  # noqa: SIM115 (closed below)
        if not a.no_progress:
            from tqdm import tqdm

            self.bar = tqdm(total=a.steps, initial=step, desc=a.config, dynamic_ncols=True)

    def _close_logs(self) -> None:
        self.bar.close()
        if self.history is not None:
            self.history.close()
        if self.writer is not None:
            self.writer.close()

    def log(self, stage: str, finite: bool, batch: dict[str, Any]) -> None:
        """Rank 0: the step's history line, the progress bar and the TensorBoard scalars/images."""
        if not self.main_rank:
            return
        a, step, last = self.args, self.step_count, self.last
        rec = {"step": step, "stage": stage, "skipped": not finite, **last}
        self.history.write(json.dumps(rec) + "\n")
        self.bar.update(1)
        self.bar.set_postfix_str(
            " ".join(f"{k[:6]}={v:.3g}" for k, v in last.items() if k != "grad_norm")
            + (f" skipped={self.skipped}" if self.skipped else "")
        )
        if self.writer is None:
            return
        if step % a.log_every == 0 or step == 1:
            for k, v in last.items():
                self.writer.add_scalar(f"loss/{k}" if k != "grad_norm" else k, v, step)
            self.writer.add_scalar("skipped_nonfinite", self.skipped, step)
        if step % a.image_every == 0 or step == 1:
            # The disparity the loss sees (train mode); that forward pass would also move the
            # BatchNorm running statistics by one image, so they are put back.
            saved_buffers = _copies(self.buffers)
            with torch.no_grad():
                disp = self.model.depth.forward_disp(batch["images"][:1, 1])[0][0, 0]
            _restore(self.buffers, saved_buffers)
            self.writer.add_image("disparity/target", _colormap(disp), step)
            self.writer.add_image("image/target", batch["images"][0, 1].cpu(), step)

    def save(self) -> None:
        """The checkpoint (atomic; rank 0 writes it, every rank contributes its RNG state)."""
        if self.main_rank:
            self.history.flush()
        if self.distributed:
            rng: list[Any] = [None] * self.world
            dist.all_gather_object(rng, checkpoint.rng_state())
        else:
            rng = [checkpoint.rng_state()]
        if not self.main_rank:
            return
        a = self.args
        checkpoint.save(
            {
                "step": self.step_count,
                "model": self.model.state_dict(),
                **({"ema": self.ema} if self.ema is not None else {}),
                "optimizer": self.optimizer.state_dict(),
                "rng": rng,
                "skipped": self.skipped,
                "in_a_row": self.in_a_row,
                "nonfinite_matches": self.bad_matches,
                "world_size": self.world,
                "train_seconds": self.seconds_before + time.perf_counter() - self.t_start,
                "num_scales": self.num_scales,
                "image_size": self.image_size,
                "config": dataclasses.asdict(objective_config(a)),
                # The data folder as an absolute path: a relative one would be resolved against
                # whatever directory a later --resume runs from.
                "args": {**vars(a), "data": os.path.realpath(a.data)},
            },
            self.ckpt_path,
        )

    # ---------------------------------------------------------------------------- the end

    def summary(self, elapsed: float) -> dict[str, Any]:
        """What ``summary.json`` holds (``elapsed``: seconds of this run's steps)."""
        return {
            "config": self.args.config,
            "step": self.step_count,
            "steps": self.args.steps,
            "finished": self.step_count >= self.args.steps,
            "skipped_nonfinite": self.skipped,
            # Match rows with a NaN/inf coordinate, made invalid when read (counted per use).
            "nonfinite_matches": self.bad_matches,
            "world_size": self.world,
            "seconds_this_run": elapsed,
            # Over all runs of a resumed training (wall clock of the steps, not of start-up).
            "seconds_per_step": (self.seconds_before + elapsed) / max(self.step_count, 1),
            "last": self.last,
        }

    def _stop_nonfinite(self) -> None:
        if self.main_rank:
            write_json(os.path.join(self.args.out, "summary.json"),
                       self.summary(time.perf_counter() - self.t_start))
        raise NonFiniteError(
            f"{self.in_a_row} consecutive steps with a non-finite loss or gradient "
            f"(step {self.step_count}, {self.skipped} skipped in total)"
        )

    def finish(self) -> dict[str, Any]:
        """The summary (ranks compared: their parameters must be identical); rank 0 writes it."""
        elapsed = time.perf_counter() - self.t_start
        max_diff = _max_param_diff_across_ranks(self.params) if self.distributed else 0.0
        summary = self.summary(elapsed)
        summary["max_param_diff_across_ranks"] = max_diff
        summary["ranks_in_sync"] = max_diff == 0.0
        summary_path = os.path.join(self.args.out, "summary.json")
        if self.steps_this_run == 0 and os.path.exists(summary_path):
            # Resuming a finished run does no work: keep the summary of the run that did it.
            with open(summary_path) as f:
                return json.load(f)
        if self.main_rank:
            write_json(summary_path, summary)
        return summary


def train(args: argparse.Namespace, dataset: Dataset | None = None) -> dict[str, Any]:
    """Run (or continue) one training run; returns the summary that rank 0 writes."""
    return Trainer(args, dataset).train()


def _truncate_history(path: str, step: int) -> None:
    """Drop history lines after ``step`` (written after the checkpoint a resume starts from).

    A last line cut short (a kill mid-write) is dropped; a broken line before it is an error.
    """
    if not os.path.exists(path):
        return
    with open(path) as f:
        lines = f.readlines()
    keep = []
    for i, ln in enumerate(lines, 1):
        if not ln.strip():
            continue
        try:
            rec = json.loads(ln)
        except json.JSONDecodeError:
            if i == len(lines):
                break  # torn last line
            raise UserError(f"{path}:{i}: not a JSON line (the history is corrupt)") from None
        if rec["step"] <= step:
            keep.append(ln if ln.endswith("\n") else ln + "\n")
    tmp = f"{path}.tmp.{os.getpid()}"
    with open(tmp, "w") as f:
        f.writelines(keep)
    os.replace(tmp, path)  # a kill right now leaves the old history, not half of it


def _max_param_diff_across_ranks(params: list[torch.Tensor]) -> float:
    """Largest absolute difference between any rank's parameters and rank 0's (0.0 if equal)."""
    flat = torch.cat([p.detach().reshape(-1) for p in params])
    ref = flat.clone()
    dist.broadcast(ref, src=0)
    diff = (flat - ref).abs().max().reshape(1)
    dist.all_reduce(diff, op=dist.ReduceOp.MAX)
    return float(diff.item())


def main(argv: Sequence[str] | None = None) -> int:
    """The command: 0 when done, 2 for a user error (one line; ``--debug``: the traceback),
    3 after ``--max-nonfinite`` non-finite steps in a row."""
    args = parse_args(argv)
    try:
        summary = train(args)
    except NonFiniteError as e:
        print(f"train: stopped: {e}", file=sys.stderr)
        return 3
    except USER_ERRORS as e:
        if args.debug:
            raise
        report(e)
        return 2
    finally:
        if dist.is_initialized():
            dist.destroy_process_group()
    if int(os.environ.get("RANK", "0")) == 0:
        print(json.dumps(summary, indent=2))
    return 0


if __name__ == "__main__":
    sys.exit(main())
