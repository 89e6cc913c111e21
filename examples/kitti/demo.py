"""The demo: baseline against the paper's full objective, end to end, on the CPU.

    python -m examples.kitti.demo [--out outputs/demo]

1. generates a synthetic KITTI-format data set (:mod:`examples.kitti.synthetic`: a street with
   moving cars and exposure changes, raw + odometry layouts, splits, dense GT) unless present;
2. prepares the training drive (:mod:`examples.kitti.prepare`: resized frames, SIFT matches);
3. trains the ``baseline`` row and the full objective (``mask`` row: every term, the composite
   mask in the final quarter of the steps) with the same networks, seed and data order, as two
   ``examples.kitti.train`` processes side by side. The setting is smaller than the paper's so
   that it learns in minutes on two CPU cores: the loss and the pose network at 64x208, the
   ResNet-18 depth encoder at 32x104 (``--depth-downsample 2``) with a log-depth output, 4
   scales, a pose network that reads the frames' local matching costs instead of the frames
   (``--pose-net costs``: the paper's network, trained on one street, learns its places rather
   than the motion) with a 0.1 output scale, Adam 5e-4 (÷10 for the last
   quarter), 1000 steps of batch 2, colour jitter but no flips (``--flip``: a flipped video
   shows the mirrored camera rig, whose constant heading offset then averages out of what the
   pose network can learn), the L1 term weighted 0.85 against SSIM's 0.15 (``--alpha``; the
   paper weighs them the other way round, but at this resolution SSIM's optimum shortens the
   step to the frame ahead by 4-5 %), the smoothness weighted 0.03 (``--beta``; the paper's 0.1
   blurs the depth edges at this resolution). The full objective's consistency terms compare
   depths exactly (``--depth-variant projected``): the paper's mean alignment biases the pose
   under forward motion and cost the full objective its depth accuracy; and its multi-view
   term (Eq. 9) keeps only its photometric part (``--multiview-depth off``): the depth part
   costs the full objective its depth on these drives;
4. evaluates both: depth on the test drive's Eigen-format split (dense ground truth, caps 80 m /
   50 m / none) and pose on odometry sequence 09 (snippet ATE with 3 and 5 frames, Sim(3) APE of
   the chained trajectory), next to the trivial rows of the same frames (a constant depth map,
   constant straight-ahead motion);
5. prints one side-by-side table and writes ``results.md``, ``results.json`` and the plots
   ``demo_depth.png``, ``demo_trajectory.png``, ``demo_training.png`` under ``--out``.

Every stage is seeded by ``--seed``; re-running reuses the data and the finished runs
(delete ``--out`` to start over). ``--exposure``, ``--exposure-gradient``, ``--light-blobs``
and ``--cars`` set the data's photometric inconsistency (:class:`examples.kitti.synthetic.
Inconsistency`). The numbers are a small-scale comparison, not the paper's KITTI result.
"""

from __future__ import annotations

import argparse
import json
import os
import shutil
import subprocess
import sys
import time
from collections.abc import Sequence
from dataclasses import dataclass
from pathlib import Path
from typing import Any

import numpy as np

from examples.kitti import evaluate_depth as ed
from examples.kitti import evaluate_pose as ep
from examples.kitti.cli import add_deprecated, make_parser
from examples.kitti.models import POSE_NETS
from examples.kitti.plots import (
    depth_colorbar,
    depth_range,
    depth_scale,
    depth_ticks,
    inverse_depth,
    plot_ground_truth,
)

__all__ = ["PlotInputs", "depth_ticks", "main", "plot_depth", "plot_training",
           "plot_trajectory"]

LABELS = {"baseline": "baseline", "mask": "full objective"}


def _log(msg: str, t0: float) -> None:
    print(f"[demo {time.perf_counter() - t0:6.1f} s] {msg}", flush=True)


def _data(args: argparse.Namespace, t0: float) -> dict[str, Path]:
    root = Path(args.out) / "data"
    paths = {
        "raw": root / "raw",
        "train_split": root / "splits" / "eigen_zhou" / "train_files.txt",
        "test_split": root / "splits" / "eigen" / "test_files.txt",
        "odometry": root / "odometry",
        "gt": root / "gt",
    }
    from examples.kitti.synthetic import Inconsistency, generate

    knobs = Inconsistency(exposure=args.exposure, exposure_gradient=args.exposure_gradient,
                          light_blobs=args.light_blobs, cars=args.cars)
    if not all(p.exists() for p in paths.values()):
        _log(f"generating synthetic KITTI ({args.streets * args.passes} x {args.frames} + "
             f"{args.test_frames} frames, {args.gen_size[0]}x{args.gen_size[1]}, {knobs}) in "
             f"{root}", t0)
        generate(root, frames=args.frames, test_frames=args.test_frames, seed=args.seed,
                 size=tuple(args.gen_size), workers=args.jobs, lidar_azimuths=512,
                 inconsistency=knobs, passes=args.passes, streets=args.streets)
    else:
        written = root / "inconsistency.json"
        if written.exists() and Inconsistency(**json.loads(written.read_text())) != knobs:
            raise SystemExit(f"demo: {root} holds data generated with other settings "
                             f"({written.read_text().strip()}); delete it or choose another --out")
        record = root / "synthetic.json"
        held = json.loads(record.read_text()) if record.exists() else {}
        for key in ("passes", "streets"):
            if held.get(key, 1) != getattr(args, key):
                raise SystemExit(f"demo: {root} holds data generated with --{key} "
                                 f"{held.get(key, 1)}; delete it or choose another --out")
        _log(f"reusing synthetic KITTI in {root}", t0)
    return paths


def _prepare(args: argparse.Namespace, data: dict[str, Path], t0: float) -> Path:
    from examples.kitti.prepare import prepare, raw_snippets

    dump = Path(args.out) / "dump"
    snippets = raw_snippets(data["raw"], data["train_split"])
    _log(f"preparing {len(snippets)} training snippets at {args.size[0]}x{args.size[1]} "
         f"(resize + SIFT matches) in {dump}", t0)
    # The demo owns its dump: another --size re-prepares it instead of refusing.
    meta = prepare(snippets, dump, height=args.size[0], width=args.size[1], workers=args.jobs,
                   quiet=True, rebuild=True)
    _log(f"  {meta['snippets']} snippets, matches/pair mean "
         f"{np.round(meta['matches_per_pair_mean'], 1).tolist()}", t0)
    return dump


def train_command(args: argparse.Namespace, config: str, dump: Path, run: Path) -> list[str]:
    """The ``examples.kitti.train`` command line of one ablation row ``config`` of the demo."""
    cmd = [sys.executable, "-m", "examples.kitti.train", "--data", str(dump),
           "--config", config, "--out", str(run), "--steps", str(args.steps),
           "--batch-size", str(args.batch_size), "--resnet", str(args.resnet),
           "--seed", str(args.seed), "--workers", "0", "--ckpt-every", "100",
           "--image-every", "500", "--no-progress", "--resume-if-exists",
           "--lr", str(args.lr),
           "--num-scales", str(args.num_scales), "--depth-output", args.depth_output,
           "--pose-scale", str(args.pose_scale), "--pose-channels", args.pose_channels,
           "--pose-net", args.pose_net,
           "--depth-downsample", str(args.depth_downsample), "--flip", args.flip,
           "--depth-variant", args.depth_variant, "--alpha", str(args.alpha),
           "--beta", str(args.beta), "--multiview-depth", args.multiview_depth,
           "--valid-mask", args.valid_mask,
           "--ema", str(args.ema), "--cost-volume", str(args.cost_volume),
           "--cost-volume-planes", str(args.cost_volume_planes),
           "--cost-volume-scale", str(args.cost_volume_scale)]
    if args.lr_decay_at is not None:
        cmd += ["--lr-decay-at", str(args.lr_decay_at)]
    return cmd


def _train(args: argparse.Namespace, dump: Path, t0: float) -> dict[str, Path]:
    runs = {c: Path(args.out) / "runs" / c for c in args.configs}
    reused = []
    for c, run in runs.items():
        summary = run / "summary.json"
        if summary.exists() and json.loads(summary.read_text()).get("step") == args.steps:
            reused.append(c)
    if reused:
        _log(f"reusing the finished runs {', '.join(reused)} (delete them to retrain)", t0)
    args.reused_runs = reused
    threads = max(1, _cores() // max(1, min(args.jobs, len(runs))))
    env = {**os.environ, "OMP_NUM_THREADS": str(threads)}
    procs: dict[str, tuple[subprocess.Popen, Any]] = {}
    pending = list(runs)
    _log(f"training {', '.join(runs)}: {args.steps} steps each, batch {args.batch_size}, "
         f"ResNet-{args.resnet}, {min(args.jobs, len(runs))} at a time x {threads} thread(s)", t0)
    last_print = 0.0
    while pending or procs:
        while pending and len(procs) < max(1, args.jobs):
            c = pending.pop(0)
            runs[c].mkdir(parents=True, exist_ok=True)
            cmd = train_command(args, c, dump, runs[c])
            log = open(runs[c] / "train.log", "w")  # noqa: SIM115 (closed when it ends)
            procs[c] = (subprocess.Popen(cmd, stdout=log, stderr=subprocess.STDOUT, env=env), log)
        for c, (p, log) in list(procs.items()):
            if p.poll() is not None:
                log.close()
                del procs[c]
                if p.returncode != 0:
                    tail = (runs[c] / "train.log").read_text()[-2000:]
                    raise RuntimeError(f"training {c} failed (exit {p.returncode}):\n{tail}")
        now = time.perf_counter()
        if now - last_print > 15 or not (pending or procs):
            last_print = now
            done = []
            for c in runs:
                h = runs[c] / "history.jsonl"
                n = sum(1 for _ in open(h)) if h.exists() else 0
                done.append(f"{c} {n}/{args.steps}")
            _log("  " + ", ".join(done), t0)
        time.sleep(1.0)
    return runs


def _cores() -> int:
    """The cores this process may run on (``taskset`` and container limits included)."""
    if hasattr(os, "sched_getaffinity"):
        return len(os.sched_getaffinity(0))
    return os.cpu_count() or 2


def _history(run: Path) -> list[dict]:
    return [json.loads(ln) for ln in (run / "history.jsonl").read_text().splitlines() if ln]


def _trivial(data: dict[str, Path]) -> dict[str, Any]:
    """The trivial rows on the evaluation's frames: a constant depth map, straight-ahead motion."""
    from examples.kitti.trivial import constant_depth_errors, straight_ahead_errors

    entries = ed.read_split(data["test_split"])
    gts = [ed.ground_truth(data["raw"], d, f, c, "dense", data["gt"]) for d, f, c in entries]
    frames = sorted((data["odometry"] / "sequences" / "09" / "image_2").glob("*.png"))
    T_w = ep.read_odometry_poses(data["odometry"] / "poses" / "09.txt")[: len(frames)]
    return {"depth": constant_depth_errors(gts, {"cap 80 m": 80.0, "cap 50 m": 50.0}),
            "pose": straight_ahead_errors(T_w)}


def _table(results: dict[str, dict], configs: Sequence[str], trivial: dict[str, Any]) -> str:
    cols = [LABELS.get(c, c) for c in configs] + ["trivial ref."]
    w = max(16, *(len(c) + 2 for c in cols))
    any_run = results[configs[0]]
    n_depth = any_run["depth"]["frames"]
    n_pose = any_run["pose"]["ate3_count"]

    def row(name: str, values: list[str]) -> str:
        return f"| {name:<38} | " + " | ".join(f"{v:>{w}}" for v in values) + " |"

    lines = [row("", cols), "|" + "-" * 40 + "|" + "|".join(["-" * (w + 2)] * len(cols)) + "|"]
    for cap in ("cap 80 m", "cap 50 m"):
        for k, lower in (("abs_rel", 1), ("sq_rel", 1), ("rmse", 1), ("rmse_log", 1),
                         ("a1", 0), ("a2", 0), ("a3", 0)):
            if cap == "cap 50 m" and k not in ("abs_rel", "rmse", "a1"):
                continue
            arrow = "↓" if lower else "↑"
            vals = [f"{results[c]['depth'][cap][k]:.4f}" for c in configs]
            vals.append(f"{trivial['depth'][cap][k]:.4f}")
            lines.append(row(f"depth {k} {arrow} ({cap}, {n_depth} fr.)", vals))
    for n in (3, 5):
        key = f"ate{n}"
        if f"{key}_mean" in any_run["pose"]:
            r = {c: results[c]["pose"] for c in configs}
            r["trivial"] = trivial["pose"]
            vals = [f"{r[c][key + '_mean']:.4f} ± {r[c][key + '_std']:.4f}"
                    for c in [*configs, "trivial"]]
            lines.append(row(f"snippet ATE {n}-frame ↓ (seq 09, m)", vals))
    lines.append(row(f"APE median ↓ (Sim(3), {n_pose + 2} fr., m)",
                     [f"{results[c]['pose']['ape']['median']:.3f}" for c in configs] + ["–"]))
    lines.append(row("final training loss (total)",
                     [f"{results[c]['train']['last_total']:.4f}" for c in configs] + ["–"]))
    lines.append(row("training s/step (wall clock, this run)",
                     [f"{results[c]['train']['seconds_per_step']:.2f}" for c in configs] + ["–"]))
    lines.append("")
    lines.append("trivial ref.: depth rows = one constant depth map, median-scaled per image; "
                 "ATE rows = constant straight-ahead motion (scale fitted per snippet).")
    return "\n".join(lines)


# Run colours, in the order of --config (the ground truth is always dark grey).
COLORS = ("tab:orange", "tab:blue", "tab:green", "tab:red", "tab:purple", "tab:brown")


@dataclass
class PlotInputs:
    """What the demo's plots show, gathered once from the runs' checkpoints.

    ``images`` are the test frames at the network size (``(h, w, 3)`` in ``[0, 1]``), ``gts``
    their ground-truth depths in metres (0 where there is none, e.g. the sky), ``preds`` each
    run's predicted depths (one list per run, in the images' order) and ``trajectories`` each
    run's sequence-09 trajectory (``"gt"`` and the Sim(3)-``"aligned"`` estimate, ``(N, 3)``
    camera centres in metres).
    """

    images: list[np.ndarray]
    gts: list[np.ndarray]
    preds: dict[str, list[np.ndarray]]
    trajectories: dict[str, dict[str, np.ndarray]]


def _plot_inputs(data: dict[str, Path], runs: dict[str, Path]) -> PlotInputs:
    """Depth predictions on three test frames (first, middle, last) and each run's trajectory."""
    import torch

    from examples.kitti.checkpoint import load_checkpoint

    dev = torch.device("cpu")
    entries = ed.read_split(data["test_split"])
    n = len(entries)
    picks = [entries[i] for i in sorted({0, n // 2, n - 1})]
    paths = [data["raw"] / d / f"image_{c}" / "data" / f"{f}.png" for d, f, c in picks]
    gts = [ed.ground_truth(data["raw"], d, f, c, "dense", data["gt"]) for d, f, c in picks]
    frames = sorted((data["odometry"] / "sequences" / "09" / "image_2").glob("*.png"))
    T_w = ep.read_odometry_poses(data["odometry"] / "poses" / "09.txt")[: len(frames)]
    preds, traj = {}, {}
    images: list[np.ndarray] = []
    for c in runs:
        model, ckpt = load_checkpoint(str(runs[c] / "checkpoint.pt"), dev)
        size = tuple(ckpt["image_size"])
        preds[c], images, _ = ed.predict_depths(model, paths, size, dev)
        T_12, T_32, _ = ep.predict_sequence(model, frames, size, dev)
        traj[c] = ep.evaluate_sequence(T_12, T_32, T_w)["_trajectory"]
    return PlotInputs(images=images, gts=gts, preds=preds, trajectories=traj)


def plot_depth(inputs: PlotInputs, results: dict[str, dict], path: Path) -> Path:
    """``demo_depth.png``: test image | each run's depth | ground truth, one row per frame.

    Every map is drawn as inverse depth on one logarithmic colour scale shared by the whole
    figure and spanning the ground truth's range (nearest to farthest point), so that near
    road and far façades both keep their contrast and a colour means the same distance in every
    panel; the colourbar is labelled in metres of depth. Predictions are median-scaled to the
    ground truth per image, as the evaluation scores them; pixels without ground truth (the
    sky) are light blue in the ground-truth column.
    """
    import cv2
    import matplotlib.pyplot as plt

    runs = list(inputs.preds)
    h, w = inputs.images[0].shape[:2]
    gts = [cv2.resize(g, (w, h), interpolation=cv2.INTER_NEAREST) for g in inputs.gts]
    near, far = depth_range(gts)
    cmap, norm = depth_scale(near, far)
    rows, cols = len(gts), 2 + len(runs)
    fig, axes = plt.subplots(rows, cols, figsize=(cols * 3.0 + 0.9, rows * 3.0 * h / w + 0.8),
                             dpi=120, squeeze=False)
    for i, gt in enumerate(gts):
        valid = gt > 0
        axes[i, 0].imshow(np.clip(inputs.images[i], 0, 1))
        for j, c in enumerate(runs, start=1):
            p = inputs.preds[c][i]
            p = p * np.median(gt[valid]) / np.median(p[valid])  # median scaling, as evaluated
            axes[i, j].imshow(inverse_depth(p), cmap=cmap, norm=norm)
        im = axes[i, -1].imshow(inverse_depth(gt, valid), cmap=cmap, norm=norm,
                                interpolation="nearest")
    titles = ["test image"] + [
        f"{LABELS.get(c, c)} (abs_rel {results[c]['depth']['cap 80 m']['abs_rel']:.3f})"
        for c in runs] + ["ground truth (light blue: none, the sky)"]
    for j, t in enumerate(titles):
        axes[0, j].set_title(t, fontsize=8)
    for a in axes.ravel():
        a.set_xticks([])
        a.set_yticks([])
    fig.suptitle("depth, median-scaled to the ground truth per image (one colour scale, "
                 "logarithmic in 1/depth)", fontsize=9)
    depth_colorbar(fig, im, near, far)
    fig.savefig(path)
    plt.close(fig)
    return path


def plot_trajectory(trajectories: dict[str, dict[str, np.ndarray]], results: dict[str, dict],
                    path: Path) -> Path:
    """``demo_trajectory.png``: top view of sequence 09, every run Sim(3)-aligned to the truth.

    The ground truth is drawn last, thin and with a white halo, so that it stays visible where an
    estimate lies on it; the x axis is stretched (the drive is long and narrow), as its label
    says.
    """
    import matplotlib.pyplot as plt

    fig, ax = plt.subplots(figsize=(5.5, 5.0), dpi=120)
    for c, color in zip(trajectories, COLORS, strict=False):
        a = trajectories[c]["aligned"]
        med = results[c]["pose"]["ape"]["median"]
        ax.plot(a[:, 0], a[:, 2], "o-", ms=2.5, lw=1.0, color=color, zorder=2,
                label=f"{LABELS.get(c, c)} (APE median {med:.2f} m)")
    gt = next(iter(trajectories.values()))["gt"]
    plot_ground_truth(ax, gt[:, 0], gt[:, 2])
    ax.set_xlabel("x [m] (lateral; stretched: lateral errors are small)")
    ax.set_ylabel("z [m] (forward)")
    ax.grid(alpha=0.3)
    ax.legend(fontsize=8)
    ax.set_title("sequence 09 (synthetic), chained 3-view poses, Sim(3)-aligned", fontsize=9)
    fig.tight_layout()
    fig.savefig(path)
    plt.close(fig)
    return path


def plot_training(histories: dict[str, list[dict]], path: Path) -> Path:
    """``demo_training.png``: the photometric part and the total loss of every run.

    Faint lines are the per-step values, solid ones their running mean over a twentieth of the
    run; a dotted vertical line marks where a run's composite mask switches on. The photometric
    part compares across runs until then (afterwards it averages only the selected pixels);
    the totals never do (each run sums its own terms).
    """
    import matplotlib.pyplot as plt
    from matplotlib.lines import Line2D

    fig, axes = plt.subplots(1, 2, figsize=(9.0, 3.5), dpi=120)
    switched = False
    for c, color in zip(histories, COLORS, strict=False):
        hist = histories[c]
        steps = np.array([r["step"] for r in hist])
        # "pixel" was "photometric" in histories written before the terms took Eq. 10's names.
        photo = np.array([0.15 * r.get("pixel", r.get("photometric")) + 0.85 * r["ssim"]
                          for r in hist])
        total = np.array([r["total"] for r in hist])
        k = max(1, len(hist) // 20)
        smooth = np.ones(k) / k
        for ax, y in zip(axes, (photo, total), strict=True):
            ax.plot(steps, y, color=color, alpha=0.25, lw=0.8)
            ax.plot(steps[k - 1:], np.convolve(y, smooth, "valid"), color=color,
                    label=LABELS.get(c, c))
        if "refine" in {r["stage"] for r in hist}:
            switched = True
            first = next(r["step"] for r in hist if r["stage"] == "refine")
            for ax in axes:
                ax.axvline(first, color=color, ls=":", lw=1.0)
    axes[0].set_title("photometric part: 0.15 L1 + 0.85 (1 − SSIM)/2\n"
                      "(masked mean over the selected pixels)", fontsize=9)
    axes[1].set_title("total loss (each run's own terms:\nnot comparable across runs)",
                      fontsize=9)
    axes[0].set_ylabel("loss (intensities in [0, 1])")
    axes[1].set_ylabel("loss")
    for ax in axes:
        ax.set_xlabel("training step")
        ax.grid(alpha=0.3)
        handles, _ = ax.get_legend_handles_labels()
        extra = [Line2D([], [], color="0.3", alpha=0.4, lw=0.8, label="per step")]
        if switched:
            extra.append(Line2D([], [], color="0.3", ls=":", lw=1.0, label="composite mask on"))
        ax.legend(handles=handles + extra, fontsize=7)
    fig.tight_layout()
    fig.savefig(path)
    plt.close(fig)
    return path


def _plots(args: argparse.Namespace, data: dict[str, Path], runs: dict[str, Path],
           results: dict[str, dict], out: Path) -> list[Path]:
    """The three plots under ``out``: depth, trajectory and training curves."""
    import matplotlib

    matplotlib.use("Agg")
    inputs = _plot_inputs(data, runs)
    return [plot_depth(inputs, results, out / "demo_depth.png"),
            plot_trajectory(inputs.trajectories, results, out / "demo_trajectory.png"),
            plot_training({c: _history(run) for c, run in runs.items()},
                          out / "demo_training.png")]


def _parser() -> argparse.ArgumentParser:
    """The demo's command line (every setting of the two trainings and of the data)."""
    p = make_parser("python -m examples.kitti.demo", __doc__ or "")
    p.add_argument("--out", default="outputs/demo", help="data, runs and results folder")
    p.add_argument("--frames", type=int, default=160, help="frames of the training drive")
    p.add_argument("--test-frames", type=int, default=40, help="frames of the test drive")
    p.add_argument("--passes", type=int, default=1,
                   help="drives through the training street (--frames each), each with its own "
                        "speed, lane offset and traffic")
    p.add_argument("--streets", type=int, default=1,
                   help="training streets, each driven --passes times")
    p.add_argument("--gen-size", type=int, nargs=2, default=(96, 320), metavar=("H", "W"),
                   help="rendered image size")
    p.add_argument("--size", type=int, nargs=2, default=(64, 208), metavar=("H", "W"),
                   help="training resolution (of the loss and the pose network)")
    p.add_argument("--steps", type=int, default=1000, help="training steps per run")
    p.add_argument("--batch-size", type=int, default=2, help="snippets per step")
    p.add_argument("--resnet", type=int, default=18, choices=(18, 34, 50),
                   help="depth encoder depth")
    p.add_argument("--config", dest="configs", nargs="+", default=["baseline", "mask"],
                   metavar="ROW", help="ablation rows to train (train --config, one per run)")
    add_deprecated(p, "--configs", "--config", "configs", nargs="+")
    p.add_argument("--jobs", type=int, default=2, help="training processes at a time")
    p.add_argument("--seed", type=int, default=0,
                   help="seeds the data, the networks' initialisation and the data order")
    p.add_argument("--lr", type=float, default=5e-4, help="Adam learning rate")
    p.add_argument("--lr-decay-at", type=float, default=0.75,
                   help="fraction of the steps after which the learning rate drops 10x "
                   "(1: constant)")
    p.add_argument("--num-scales", type=int, default=4, help="depth scales in the loss")
    p.add_argument("--depth-output", default="log", choices=("sigmoid", "log"),
                   help="depth network output (see examples.kitti.models.DepthNet)")
    p.add_argument("--pose-scale", type=float, default=0.1, help="pose network output scaling")
    p.add_argument("--depth-downsample", type=int, default=2,
                   help="the depth encoder sees the images downsampled by this factor")
    p.add_argument("--pose-channels", default="sfmlearner", choices=("paper", "sfmlearner"),
                   help="pose CNN widths: the paper's doubling to 1024 or SfMLearner's cap at 256")
    p.add_argument("--exposure", type=float, default=None,
                   help="i.i.d. per-frame exposure change (default: the generator's drift)")
    p.add_argument("--exposure-gradient", type=float, default=0.0, help="exposure ramp")
    p.add_argument("--light-blobs", type=float, default=0.0, help="moving light / shadow")
    p.add_argument("--cars", default="default", choices=("default", "none", "many"),
                   help="moving cars")
    p.add_argument("--alpha", type=float, default=0.85,
                   help="weight of the L1 photometric term, 1 - alpha weighs SSIM (the paper: "
                        "0.15; SSIM's optimum shortens the step to the frame ahead)")
    p.add_argument("--beta", type=float, default=0.03,
                   help="weight of the edge-aware smoothness (the paper: 0.1; at this "
                   "resolution it blurs the depth edges that the pose needs)")
    p.add_argument("--depth-variant", default="projected", choices=("mean_aligned", "projected"),
                   help="depth comparison of the consistency terms: the exact one (projected "
                   "depth z_s) or the paper's mean alignment, which biases the pose")
    p.add_argument("--multiview-depth", default="off", choices=("on", "off"),
                   help="the depth part of the full objective's multi-view term (Eq. 9; the "
                   "paper: on; it costs the full objective its depth here)")
    p.add_argument("--valid-mask", default="own", choices=("own", "shared"),
                   help="pixels of each pair's photometric terms: each warp's valid ones (the "
                   "paper) or those valid in both warps (train --valid-mask)")
    p.add_argument("--flip", default="none", choices=("image-centre", "principal-point", "none"),
                   help="horizontal flip augmentation of the training snippets (train --flip)")
    p.add_argument("--ema", type=float, default=0.0,
                   help="evaluate an exponential moving average of the weights (decay per step)")
    p.add_argument("--pose-net", default="costs", choices=POSE_NETS,
                   help="pose network input: local matching costs (default), the three frames "
                   "(the paper's), consecutive pairs in time order, or their costs")
    p.add_argument("--cost-volume", type=float, default=0.0, metavar="WEIGHT",
                   help="weight of the plane-sweep target for the depth network (train "
                   "--cost-volume; 0: off)")
    p.add_argument("--cost-volume-planes", type=int, default=16,
                   help="planes of that sweep (train --cost-volume-planes)")
    p.add_argument("--cost-volume-scale", type=int, default=1,
                   help="sweep at 1/N of the training resolution (train --cost-volume-scale)")
    p.add_argument("--no-plots", action="store_true", help="table only")
    p.add_argument("--docs-img", default=None, help="also copy the plots into this folder")
    return p


def _evaluate(data: dict[str, Path], runs: dict[str, Path]) -> dict[str, dict]:
    """Each run's depth (test split, dense GT), pose (sequence 09) and training summary."""
    results: dict[str, dict] = {}
    for c, run in runs.items():
        ckpt = str(run / "checkpoint.pt")
        depth = ed.evaluate(ckpt, str(data["raw"]), str(data["test_split"]), str(run / "eval"),
                            gt="dense", gt_dir=str(data["gt"]), quiet=True)
        pose = ep.evaluate(ckpt, str(data["odometry"]), ["09"], str(run / "eval"), quiet=True)
        summary = json.loads((run / "summary.json").read_text())
        hist = _history(run)
        results[c] = {
            "depth": depth,
            "pose": pose["09"],
            "train": {
                "steps": summary["step"],
                "seconds_per_step": summary["seconds_per_step"],
                "skipped_nonfinite": summary["skipped_nonfinite"],
                "last_total": float(np.mean([r["total"] for r in hist[-20:]])),
            },
        }
    return results


def _cpu_since(cpu0: os.times_result) -> float:
    """CPU seconds of this process and its finished children (the trainings) since ``cpu0``."""
    cpu1 = os.times()
    return (cpu1.user - cpu0.user) + (cpu1.system - cpu0.system) + (
        cpu1.children_user - cpu0.children_user) + (cpu1.children_system - cpu0.children_system)


def _write_report(args: argparse.Namespace, out: Path, results: dict[str, dict],
                  trivial: dict[str, Any], table: str, plots: list[Path],
                  times: dict[str, float]) -> None:
    """Print the table and write ``results.md`` / ``results.json`` (and the docs' plot copies).

    ``times`` holds the wall time ``wall``, the training's wall time ``train`` and the CPU time
    ``cpu``, in seconds.
    """
    wall, t_train, cpu = times["wall"], times["train"], times["cpu"]
    drives = args.streets * args.passes
    passes = f"{drives} x " if drives > 1 else ""
    setting = (f"synthetic KITTI: {passes}{args.frames} training frames, test drive "
               f"{args.test_frames} "
               f"frames; {args.size[0]}x{args.size[1]} (depth encoder /{args.depth_downsample}), "
               f"ResNet-{args.resnet}, batch {args.batch_size}, {args.steps} steps per run, "
               f"{args.num_scales} scales, flip {args.flip}, depth terms {args.depth_variant}, "
               f"multi-view depth part {args.multiview_depth}, "
               + (f"valid mask {args.valid_mask}, " if args.valid_mask != "own" else "") +
               f"L1 weight {args.alpha:g}, smoothness {args.beta:g}, pose net {args.pose_net}, "
               + (f"cost volume {args.cost_volume:g} x {args.cost_volume_planes} planes "
                  f"/{args.cost_volume_scale}, "
                  if args.cost_volume > 0 else "") +
               f"seed {args.seed}")
    timing = (f"demo wall time {wall:.0f} s (training {t_train:.0f} s), CPU time {cpu:.0f} s, "
              f"{_cores()} cores")
    if args.reused_runs:
        timing += f" (this run reused the finished runs: {', '.join(args.reused_runs)})"
    print()
    print(setting)
    print(table)
    print(timing)
    (out / "results.md").write_text(f"{setting}\n\n{table}\n\n{timing}\n")
    with open(out / "results.json", "w") as f:
        json.dump({"setting": setting, "wall_s": wall, "cpu_s": cpu, "train_wall_s": t_train,
                   "results": results, "trivial": trivial}, f, indent=2, default=float)
    if args.docs_img:
        os.makedirs(args.docs_img, exist_ok=True)
        for pth in plots:
            shutil.copy(pth, Path(args.docs_img) / pth.name)
    print("plots: " + ", ".join(str(pth) for pth in plots))


def main(argv: Sequence[str] | None = None) -> dict[str, Any]:
    """Run the demo; returns the results, the trivial rows, the table and the wall / CPU time."""
    args = _parser().parse_args(argv)
    t0 = time.perf_counter()
    cpu0 = os.times()
    out = Path(args.out)
    out.mkdir(parents=True, exist_ok=True)

    data = _data(args, t0)
    dump = _prepare(args, data, t0)
    t_train = time.perf_counter()
    runs = _train(args, dump, t0)
    t_train = time.perf_counter() - t_train

    _log("evaluating depth (test split, dense GT) and pose (sequence 09)", t0)
    results = _evaluate(data, runs)
    trivial = _trivial(data)
    table = _table(results, list(runs), trivial)
    plots = [] if args.no_plots else _plots(args, data, runs, results, out)
    wall = time.perf_counter() - t0
    cpu = _cpu_since(cpu0)
    _write_report(args, out, results, trivial, table, plots,
                  {"wall": wall, "train": t_train, "cpu": cpu})
    return {"results": results, "trivial": trivial, "table": table, "wall_s": wall, "cpu_s": cpu}


if __name__ == "__main__":
    main(sys.argv[1:])
