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
``summary.json``. ``--resume`` continues from ``<out>/checkpoint.pt``: model, optimizer, step,
the non-finite counters and every rank's RNG states are restored and the data order is a function
of (seed, epoch, step), so on the CPU a resumed run's losses equal an uninterrupted run's.
A step whose loss or gradient is not finite is skipped (no optimizer update) and counted; after
``--max-nonfinite`` such steps in a row training stops with exit code 3.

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

from examples.kitti.models import SfMModel, build_model
from geomloss.objective import ABLATIONS, ObjectiveConfig, snippet_losses

__all__ = [
    "parse_args",
    "train",
    "main",
    "stage_config",
    "learning_rate",
    "load_checkpoint",
    "NonFiniteError",
]


class NonFiniteError(RuntimeError):
    """Raised after ``--max-nonfinite`` consecutive steps with a non-finite loss or gradient."""


def parse_args(argv: Sequence[str] | None = None) -> argparse.Namespace:
    p = argparse.ArgumentParser(
        prog="python -m examples.kitti.train",
        description="Train depth + pose networks with a geomloss objective configuration.",
    )
    p.add_argument("--data", required=True, help="directory written by examples.kitti.prepare")
    p.add_argument("--config", default="mask", choices=sorted(ABLATIONS), help="ablation row")
    p.add_argument("--out", default="runs/train", help="output directory (rank 0 writes here)")
    p.add_argument("--steps", type=int, default=200_000, help="total optimisation steps")
    p.add_argument("--pretrain-steps", type=int, default=0, help="first steps without matches")
    p.add_argument(
        "--refine-steps",
        type=int,
        default=None,
        help="last steps with the composite mask (default: steps/4 if the config uses the mask)",
    )
    p.add_argument("--batch-size", type=int, default=4, help="snippets per process")
    p.add_argument("--lr", type=float, default=1e-4, help="Adam learning rate")
    p.add_argument(
        "--lr-decay-at",
        type=float,
        default=None,
        help="fraction of --steps after which the learning rate is multiplied by --lr-decay "
        "(monodepth2's step decay; default: constant learning rate, as the paper)",
    )
    p.add_argument("--lr-decay", type=float, default=0.1, help="factor of the step decay")
    p.add_argument("--beta1", type=float, default=0.9)
    p.add_argument("--beta2", type=float, default=0.999)
    p.add_argument("--resnet", type=int, default=50, choices=(18, 34, 50))
    p.add_argument(
        "--pretrained",
        action="store_true",
        help="ImageNet encoder weights from the local torch hub cache (never downloaded)",
    )
    p.add_argument("--pose-channels", default="paper", choices=("paper", "sfmlearner"))
    p.add_argument("--rotation", default="axis_angle", choices=("axis_angle", "euler"))
    p.add_argument("--min-depth", type=float, default=0.1)
    p.add_argument("--max-depth", type=float, default=100.0)
    p.add_argument("--depth-output", default="sigmoid", choices=("sigmoid", "log"),
                   help="depth network output: bounded sigmoid disparity (monodepth2, default) "
                        "or unbounded log-depth (cannot saturate under the depth normalisation)")
    p.add_argument("--pose-scale", type=float, default=0.01,
                   help="pose network output scaling (SfMLearner: 0.01)")
    p.add_argument(
        "--num-scales", type=int, default=None, help="depth scales in the loss (default: config's)"
    )
    p.add_argument("--beta", type=float, default=None,
                   help="smoothness weight (default: the configuration's, the paper's 0.1)")
    p.add_argument("--seed", type=int, default=0)
    p.add_argument("--workers", type=int, default=2, help="DataLoader worker processes")
    p.add_argument("--device", default=None, help="cpu, cuda, cuda:1 (default: cuda if available)")
    p.add_argument("--ckpt-every", type=int, default=1000, help="checkpoint every N steps")
    p.add_argument("--log-every", type=int, default=10, help="TensorBoard scalars every N steps")
    p.add_argument("--image-every", type=int, default=500, help="TensorBoard images every N")
    p.add_argument("--resume", action="store_true", help="continue from <out>/checkpoint.pt")
    p.add_argument(
        "--stop-at",
        type=int,
        default=None,
        help="leave after this global step (with a checkpoint), e.g. for time-limited jobs",
    )
    p.add_argument("--max-nonfinite", type=int, default=10, help="stop after K bad steps in a row")
    p.add_argument("--clip-grad", type=float, default=0.0, help="gradient-norm clip (0: off)")
    p.add_argument("--no-augment", action="store_true", help="no colour jitter / flips")
    p.add_argument("--no-progress", action="store_true", help="no tqdm progress bar")
    p.add_argument("--no-tensorboard", action="store_true")
    args = p.parse_args(argv)
    if args.refine_steps is None:
        args.refine_steps = args.steps // 4 if ABLATIONS[args.config].use_mask else 0
    if args.pretrain_steps + args.refine_steps > args.steps:
        p.error("--pretrain-steps + --refine-steps must not exceed --steps")
    if args.lr_decay_at is not None and not 0.0 <= args.lr_decay_at <= 1.0:
        p.error(f"--lr-decay-at: expected a fraction in [0, 1], got {args.lr_decay_at}")
    return args


# --------------------------------------------------------------------------------------------
# schedule, data, one step


def objective_config(args: argparse.Namespace) -> ObjectiveConfig:
    """The ablation row ``--config`` (with ``--num-scales`` and ``--beta`` if given)."""
    cfg = ABLATIONS[args.config]
    if getattr(args, "num_scales", None):
        cfg = dataclasses.replace(cfg, num_scales=args.num_scales)
    if getattr(args, "beta", None) is not None:
        cfg = dataclasses.replace(cfg, beta=args.beta)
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

    return SnippetDataset(args.data, augment=not args.no_augment, seed=args.seed)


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
    model: torch.nn.Module, config: ObjectiveConfig, batch: dict[str, Any]
) -> dict[str, torch.Tensor]:
    """Networks forward and every loss term of one batch of snippets (``"total"`` included)."""
    images = batch["images"]
    depths, T_12, T_32 = model(images)
    return snippet_losses(
        config, images, depths, T_12, T_32, batch["K"], batch["matches"], batch["valid"]
    )


# --------------------------------------------------------------------------------------------
# checkpoints


def _rng_state() -> dict[str, Any]:
    state = {
        "torch": torch.get_rng_state(),
        "numpy": np.random.get_state(),  # noqa: NPY002 (the legacy global RNG is what data code uses)
        "python": random.getstate(),
    }
    if torch.cuda.is_available():
        state["cuda"] = torch.cuda.get_rng_state_all()
    return state


def _set_rng_state(state: dict[str, Any]) -> None:
    torch.set_rng_state(state["torch"])
    np.random.set_state(state["numpy"])  # noqa: NPY002
    random.setstate(state["python"])
    if "cuda" in state and torch.cuda.is_available():
        torch.cuda.set_rng_state_all(state["cuda"])


def _atomic_save(obj: Any, path: str) -> None:
    # A crash while writing leaves the previous checkpoint intact: write aside, then rename
    # (os.replace is atomic on POSIX when both paths are on one file system).
    tmp = f"{path}.tmp.{os.getpid()}"
    torch.save(obj, tmp)
    os.replace(tmp, path)


def load_checkpoint(path: str, device: str | torch.device = "cpu") -> tuple[SfMModel, dict]:
    """Rebuild the model of a training checkpoint; returns ``(model in eval mode, checkpoint)``."""
    ckpt = torch.load(path, map_location=device, weights_only=False)
    a = ckpt["args"]
    model = build_model(
        a["resnet"],
        False,
        ckpt["num_scales"],
        a["pose_channels"],
        a["rotation"],
        a["min_depth"],
        a["max_depth"],
        a.get("depth_output", "sigmoid"),
        a.get("pose_scale", 0.01),
    )
    model.load_state_dict(ckpt["model"])
    return model.to(device).eval(), ckpt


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
# the loop


def train(args: argparse.Namespace, dataset: Dataset | None = None) -> dict[str, Any]:
    """Run (or continue) one training run; returns the summary that rank 0 writes."""
    distributed = int(os.environ.get("WORLD_SIZE", "1")) > 1
    if args.device is None:
        args.device = "cuda" if torch.cuda.is_available() else "cpu"
    device = torch.device(args.device)
    if distributed:
        local_rank = int(os.environ.get("LOCAL_RANK", "0"))
        if device.type == "cuda":
            device = torch.device("cuda", local_rank)
            torch.cuda.set_device(device)
        if not dist.is_initialized():
            dist.init_process_group("nccl" if device.type == "cuda" else "gloo")
        rank, world = dist.get_rank(), dist.get_world_size()
    else:
        rank, world = 0, 1
    main_rank = rank == 0

    if dataset is None:
        dataset = build_dataset(args)
    num_scales = objective_config(args).num_scales
    # Same seed on every rank: identical initial weights (DDP broadcasts rank 0's anyway), and
    # the weights are a function of --seed alone (seeded right before they are drawn).
    torch.manual_seed(args.seed)
    np.random.seed(args.seed)  # noqa: NPY002
    random.seed(args.seed)
    model = build_model(
        args.resnet,
        args.pretrained,
        num_scales,
        args.pose_channels,
        args.rotation,
        args.min_depth,
        args.max_depth,
        args.depth_output,
        args.pose_scale,
    ).to(device)
    net: torch.nn.Module = model
    if distributed:
        ids = [device.index] if device.type == "cuda" else None
        net = torch.nn.parallel.DistributedDataParallel(model, device_ids=ids)
    # The fused kernel updates all parameters in one pass: 2.2x faster than the default on the
    # CPU for the 20M parameters here (a third of a small-image step), same update rule.
    optimizer = torch.optim.Adam(
        model.parameters(), lr=args.lr, betas=(args.beta1, args.beta2), fused=True
    )

    image_size = tuple(dataset[0]["images"].shape[-2:])  # stored for the evaluation apps
    sampler = ResumableSampler(dataset, world, rank, args.seed)
    steps_per_epoch = len(sampler) // args.batch_size
    if steps_per_epoch == 0:
        raise ValueError(
            f"data: {len(dataset)} snippets cannot fill one batch of {args.batch_size} "
            f"on each of {world} processes"
        )
    # The loader's own generator keeps its seed draw away from the global RNG, whose state is
    # part of the checkpoint.
    loader_gen = torch.Generator().manual_seed(args.seed)
    loader = DataLoader(
        dataset,
        batch_size=args.batch_size,
        sampler=sampler,
        num_workers=args.workers,
        drop_last=True,
        collate_fn=collate,
        pin_memory=device.type == "cuda",
        generator=loader_gen,
        persistent_workers=False,
    )

    if main_rank:
        os.makedirs(args.out, exist_ok=True)
    ckpt_path = os.path.join(args.out, "checkpoint.pt")
    step, skipped, in_a_row, seconds_before = 0, 0, 0, 0.0
    if args.resume and os.path.isfile(ckpt_path):
        ckpt = torch.load(ckpt_path, map_location=device, weights_only=False)
        if ckpt["world_size"] != world:
            raise ValueError(
                f"resume: checkpoint written by {ckpt['world_size']} processes, now {world}; "
                "the data order would differ"
            )
        model.load_state_dict(ckpt["model"])
        optimizer.load_state_dict(ckpt["optimizer"])
        step, skipped, in_a_row = ckpt["step"], ckpt["skipped"], ckpt["in_a_row"]
        seconds_before = ckpt.get("train_seconds", 0.0)
        _set_rng_state(ckpt["rng"][rank])

    def save_checkpoint() -> None:
        rng = [None] * world
        if distributed:
            dist.all_gather_object(rng, _rng_state())
        else:
            rng = [_rng_state()]
        if main_rank:
            _atomic_save(
                {
                    "step": step,
                    "model": model.state_dict(),
                    "optimizer": optimizer.state_dict(),
                    "rng": rng,
                    "skipped": skipped,
                    "in_a_row": in_a_row,
                    "world_size": world,
                    "train_seconds": seconds_before + time.perf_counter() - t_start,
                    "num_scales": num_scales,
                    "image_size": image_size,
                    "config": dataclasses.asdict(objective_config(args)),
                    "args": vars(args),
                },
                ckpt_path,
            )

    writer = None
    bar: Any = _NullBar()
    history = None
    if main_rank:
        if not args.no_tensorboard:
            from torch.utils.tensorboard import SummaryWriter

            writer = SummaryWriter(os.path.join(args.out, "tb"), purge_step=step)
        history_path = os.path.join(args.out, "history.jsonl")
        if step == 0 and os.path.exists(history_path):
            os.remove(history_path)  # a fresh run replaces an old history
        elif step > 0:
            _truncate_history(history_path, step)
        history = open(history_path, "a", buffering=1)  # noqa: SIM115 (line-buffered; closed below)
        if not args.no_progress:
            from tqdm import tqdm

            bar = tqdm(total=args.steps, initial=step, desc=args.config, dynamic_ncols=True)

    stop_at = args.steps if args.stop_at is None else min(args.stop_at, args.steps)
    params = [p for p in model.parameters() if p.requires_grad]
    t_start, steps_this_run = time.perf_counter(), 0
    last: dict[str, float] = {}
    net.train()
    try:
        while step < stop_at:
            epoch, offset = divmod(step, steps_per_epoch)
            sampler.set_epoch(epoch)
            if hasattr(dataset, "set_epoch"):
                dataset.set_epoch(epoch)  # augmentation draws depend on (seed, index, epoch)
            sampler.skip = offset * args.batch_size
            for batch in loader:
                if step >= stop_at:
                    break
                stage, cfg = stage_config(args, step)
                for group in optimizer.param_groups:
                    group["lr"] = learning_rate(args, step)
                batch = _to_device(batch, device)
                losses = forward_losses(net, cfg, batch)
                optimizer.zero_grad(set_to_none=True)
                losses["total"].backward()
                max_norm = args.clip_grad if args.clip_grad > 0 else math.inf
                grad_norm = torch.nn.utils.clip_grad_norm_(params, max_norm)
                names = sorted(losses)
                values = torch.stack([losses[k].detach().float().reshape(()) for k in names])
                values = torch.cat([values, grad_norm.detach().float().reshape(1)])
                if distributed:
                    # Gradients are all-reduced, so a NaN anywhere is a NaN everywhere; the loss
                    # values are averaged for logging. One host sync per step, here.
                    dist.all_reduce(values)
                    values /= world
                values_list = values.tolist()
                finite = all(math.isfinite(v) for v in values_list)
                if finite:
                    optimizer.step()
                    in_a_row = 0
                else:
                    optimizer.zero_grad(set_to_none=True)
                    skipped += 1
                    in_a_row += 1
                step += 1
                steps_this_run += 1
                last = dict(zip(names + ["grad_norm"], values_list, strict=True))
                if main_rank:
                    assert history is not None
                    rec = {"step": step, "stage": stage, "skipped": not finite, **last}
                    history.write(json.dumps(rec) + "\n")
                    bar.update(1)
                    bar.set_postfix_str(
                        " ".join(f"{k[:6]}={v:.3g}" for k, v in last.items() if k != "grad_norm")
                        + (f" skipped={skipped}" if skipped else "")
                    )
                    if writer is not None and (step % args.log_every == 0 or step == 1):
                        for k, v in last.items():
                            writer.add_scalar(f"loss/{k}" if k != "grad_norm" else k, v, step)
                        writer.add_scalar("skipped_nonfinite", skipped, step)
                    if writer is not None and (step % args.image_every == 0 or step == 1):
                        with torch.no_grad():
                            disp = model.depth.forward_disp(batch["images"][:1, 1])[0][0, 0]
                        writer.add_image("disparity/target", _colormap(disp), step)
                        writer.add_image("image/target", batch["images"][0, 1].cpu(), step)
                if in_a_row >= args.max_nonfinite:
                    raise NonFiniteError(
                        f"{in_a_row} consecutive steps with a non-finite loss or gradient "
                        f"(step {step}, {skipped} skipped in total)"
                    )
                if step % args.ckpt_every == 0 or step == stop_at:
                    if main_rank:
                        history.flush()
                    save_checkpoint()
    finally:
        bar.close()
        if history is not None:
            history.close()
        if writer is not None:
            writer.close()

    elapsed = time.perf_counter() - t_start
    max_diff = _max_param_diff_across_ranks(params) if distributed else 0.0
    summary = {
        "config": args.config,
        "step": step,
        "steps": args.steps,
        "finished": step >= args.steps,
        "skipped_nonfinite": skipped,
        "world_size": world,
        "seconds_this_run": elapsed,
        # Over all runs of a resumed training (wall clock of the steps, not of start-up).
        "seconds_per_step": (seconds_before + elapsed) / max(step, 1),
        "last": last,
        "max_param_diff_across_ranks": max_diff,
        "ranks_in_sync": max_diff == 0.0,
    }
    summary_path = os.path.join(args.out, "summary.json")
    if steps_this_run == 0 and os.path.exists(summary_path):
        # Resuming a finished run does no work: keep the summary of the run that did it.
        with open(summary_path) as f:
            return json.load(f)
    if main_rank:
        with open(summary_path, "w") as f:
            json.dump(summary, f, indent=2)
    return summary


def _truncate_history(path: str, step: int) -> None:
    """Drop history lines after ``step`` (written after the checkpoint a resume starts from)."""
    if not os.path.exists(path):
        return
    with open(path) as f:
        lines = [ln for ln in f if ln.strip() and json.loads(ln)["step"] <= step]
    with open(path, "w") as f:
        f.writelines(lines)


def _max_param_diff_across_ranks(params: list[torch.Tensor]) -> float:
    """Largest absolute difference between any rank's parameters and rank 0's (0.0 if equal)."""
    flat = torch.cat([p.detach().reshape(-1) for p in params])
    ref = flat.clone()
    dist.broadcast(ref, src=0)
    diff = (flat - ref).abs().max().reshape(1)
    dist.all_reduce(diff, op=dist.ReduceOp.MAX)
    return float(diff.item())


def main(argv: Sequence[str] | None = None) -> int:
    args = parse_args(argv)
    try:
        summary = train(args)
    except NonFiniteError as e:
        print(f"train: stopped: {e}", file=sys.stderr)
        return 3
    finally:
        if dist.is_initialized():
            dist.destroy_process_group()
    if int(os.environ.get("RANK", "0")) == 0:
        print(json.dumps(summary, indent=2))
    return 0


if __name__ == "__main__":
    sys.exit(main())
