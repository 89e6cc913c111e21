"""Evaluate the pose network on KITTI odometry sequences (docs: Evaluation, ego-motion).

Usage::

    python -m examples.kitti.evaluate_pose --checkpoint RUN/checkpoint.pt \\
        --odometry KITTI_ODOMETRY --sequences 09 10 --out RUN/eval_pose

For every sequence (``<root>/sequences/XX/image_2/*.png``, ground truth ``<root>/poses/XX.txt``)
the network sees every 3-frame snippet ``(k-1, k, k+1)`` once and predicts ``T_12`` (frame k into
frame k-1) and ``T_32`` (frame k into frame k+1). Reported:

* **snippet ATE, 3 frames**: the SfMLearner number (``geomloss.metrics.trajectory.snippet_ate``:
  sqrt of the summed squared error over N, after shift and least-squares scale) of each snippet's
  positions in its first frame, ``[0, t(T_12), t(T_12 T_32^-1)]``, mean and std over snippets;
* **snippet ATE, 5 frames**: each 5-frame window ``(k .. k+4)`` chained from the three 3-view
  predictions inside it by ``chain_snippets`` (SfMLearner's 5-frame numbers come from a network
  that sees 5 frames; ours sees 3, so this is a chained estimate -- compare with care);
* **full trajectory**: all predictions chained by ``chain_snippets`` (overlapping motions
  averaged on SO(3)), Sim(3)-aligned to the ground truth, absolute position error statistics
  (median = the paper's mAPE, Table 5) and a top-view plot coloured by the per-frame error;
* **inference time** of the pose network per frame (one snippet per target frame).

Writes ``pose_metrics.json`` and ``trajectory_XX.png`` under ``--out`` and prints a table.

The checkpoint is read safely (``weights_only=True``, :mod:`examples.kitti.checkpoint`). A user
error (a missing or malformed file, a checkpoint that does not load) is one line,
``error: <file>:<line>: <what>``, exit code 2; ``--debug`` shows the traceback.
"""

from __future__ import annotations

import argparse
import os
import sys
import time
from collections.abc import Sequence
from pathlib import Path
from typing import Any

import numpy as np
import torch

from examples.kitti import plots
from examples.kitti.checkpoint import load_checkpoint
from examples.kitti.cli import add_common_flags, make_parser, progress_bar
from examples.kitti.dataset import read_rgb
from examples.kitti.dump import write_json
from examples.kitti.errors import reported
from examples.kitti.formats import read_odometry_poses
from examples.kitti.pose_metrics import evaluate_sequence

__all__ = [
    "predict_sequence",
    "evaluate_sequence",
    "plot_trajectory",
    "read_odometry_poses",
    "main",
]


def _sync(device: torch.device) -> None:
    if device.type == "cuda":
        torch.cuda.synchronize(device)


@torch.no_grad()
def predict_sequence(
    model: torch.nn.Module,
    image_paths: Sequence[str | os.PathLike],
    size: tuple[int, int],
    device: torch.device,
    batch_size: int = 8,
    progress: bool = False,
) -> tuple[np.ndarray, np.ndarray, float]:
    """Pose predictions of every snippet ``(k-1, k, k+1)`` of a frame list (``progress``: a
    progress bar on stderr).

    Returns:
        ``T_12 (K, 4, 4)``, ``T_32 (K, 4, 4)`` (K = frames - 2, float64) and the pose network's
        mean inference time per snippet (= per target frame) in seconds.
    """
    K = len(image_paths) - 2
    if K < 1:
        raise ValueError(f"image_paths: expected at least 3 frames, got {len(image_paths)}")
    T12, T32, seconds = [], [], 0.0
    pose = model.pose
    bar = progress_bar(total=K, desc="evaluate pose", unit="snippet", enabled=progress)
    for s in range(0, K, batch_size):
        e = min(s + batch_size, K)
        # Frames s .. e+1 only: a whole KITTI sequence at 128x416 would be ~1 GB in memory.
        frames = torch.stack([read_rgb(p, *size) for p in image_paths[s : e + 2]]).to(device)
        idx = torch.arange(e - s, device=device)
        snippets = torch.stack([frames[idx], frames[idx + 1], frames[idx + 2]], dim=1)
        if s == 0:
            pose(snippets[:1])  # warm-up (first-call allocations are not inference time)
        _sync(device)
        t0 = time.perf_counter()
        a, b = pose(snippets)
        _sync(device)
        seconds += time.perf_counter() - t0
        T12.append(a.double().cpu())
        T32.append(b.double().cpu())
        bar.update(e - s)
    bar.close()
    return torch.cat(T12).numpy(), torch.cat(T32).numpy(), seconds / K


def plot_trajectory(
    gt: np.ndarray, aligned: np.ndarray, errors: np.ndarray, path: str | os.PathLike, title: str
) -> None:
    """Top view (x right, z forward) of the ground truth and the Sim(3)-aligned estimate.

    The estimate's points are coloured by their position error on a scale from 0 to the largest
    error (a scale starting at the smallest error would make a uniformly good estimate look
    bad); the ground truth is drawn over them (:func:`examples.kitti.plots.plot_ground_truth`,
    thin with a white halo and a start marker) so that it stays visible where the estimate lies
    on it, the points wider than the line so that they show on both sides. The axes keep the
    metric aspect unless the drive is narrow (lateral extent under a fifth of the forward one,
    e.g. a straight street), where equal axes would squeeze the lateral errors to nothing: x is
    then stretched, as its label says. The estimate's legend entry is neutral grey (its colour
    is the error, read off the colourbar); the legend sits below the axes, off the data.
    """
    import matplotlib

    matplotlib.use("Agg")
    import matplotlib.pyplot as plt
    from matplotlib.lines import Line2D

    errors = np.asarray(errors, dtype=float)
    vmax = float(errors.max()) if errors.size and errors.max() > 0 else 1.0
    fig, ax = plt.subplots(figsize=(5.5, 5.4), dpi=110)
    ax.plot(aligned[:, 0], aligned[:, 2], color="0.55", lw=0.6, zorder=1)
    sc = ax.scatter(aligned[:, 0], aligned[:, 2], c=errors, cmap="viridis", vmin=0.0, vmax=vmax,
                    s=22, zorder=2)
    fig.colorbar(sc, ax=ax, label="position error after Sim(3) alignment [m]")
    plots.plot_ground_truth(ax, gt[:, 0], gt[:, 2], lw=1.0)
    extent = np.ptp(np.concatenate([gt, aligned])[:, [0, 2]], axis=0)
    if extent.min() >= 0.2 * extent.max():
        ax.set_aspect("equal", adjustable="datalim")
        ax.set_xlabel("x [m] (right)")
    else:
        ax.set_xlabel("x [m] (right; stretched: the drive is narrow)")
    ax.set_ylabel("z [m] (forward)")
    ax.grid(alpha=0.3)
    ax.set_title(title, fontsize=10)
    estimate = Line2D([], [], color="0.55", lw=0.6, marker="o", ms=3, mfc="0.55", mec="none",
                      label="estimate (Sim(3)-aligned; colour: error)")
    handles, _ = ax.get_legend_handles_labels()
    ax.legend(handles=[estimate, *handles], loc="upper center", bbox_to_anchor=(0.5, -0.13),
              ncols=3, fontsize=7, frameon=False)
    fig.tight_layout()
    fig.savefig(path)
    plt.close(fig)


def evaluate(
    checkpoint: str,
    odometry: str,
    sequences: Sequence[str],
    out: str | None,
    device: str | None = None,
    batch_size: int = 8,
    quiet: bool = False,
    progress: bool = False,
) -> dict[str, Any]:
    """Evaluate one checkpoint on the given sequences; returns the metrics per sequence
    (``progress``: a progress bar on stderr; ``quiet``: no table printed)."""
    dev = torch.device(device or ("cuda" if torch.cuda.is_available() else "cpu"))
    model, ckpt = load_checkpoint(checkpoint, dev)
    size = tuple(ckpt["image_size"])
    root = Path(odometry)
    results: dict[str, Any] = {}
    if out:
        os.makedirs(out, exist_ok=True)
    for seq in sequences:
        if not str(seq).isdigit():
            raise ValueError(f"--sequences: {seq!r} is not a sequence number (e.g. 09)")
        name = f"{int(seq):02d}"
        paths = sorted((root / "sequences" / name / "image_2").glob("*.png"))
        if len(paths) < 3:
            raise FileNotFoundError(
                f"{root / 'sequences' / name / 'image_2'}: expected at least 3 frames (*.png), "
                f"found {len(paths)}"
            )
        T_w = read_odometry_poses(root / "poses" / f"{name}.txt")[: len(paths)]
        T_12, T_32, sec = predict_sequence(model, paths, size, dev, batch_size, progress)  # type: ignore[arg-type]
        r = evaluate_sequence(T_12, T_32, T_w)
        r["ms_per_frame"] = 1000.0 * sec
        r["device"] = str(dev)
        traj = r.pop("_trajectory")
        if out:
            png = os.path.join(out, f"trajectory_{name}.png")
            a = r["ape"]
            plot_trajectory(
                traj["gt"], traj["aligned"], traj["errors"], png,
                f"sequence {name}: APE median {a['median']:.2f} m, rmse {a['rmse']:.2f} m (Sim(3))",
            )
            r["plot"] = png
        results[name] = r
    if out:
        write_json(os.path.join(out, "pose_metrics.json"), results)
    if not quiet:
        print(format_table(results))
    return results


def format_table(results: dict[str, Any]) -> str:
    """A plain-text table of :func:`evaluate`'s results."""
    lines = [
        f"{'seq':>4} {'ATE 3-frame':>18} {'ATE 5-frame':>18} {'APE median':>10} "
        f"{'APE rmse':>9} {'ms/frame':>8}"
    ]
    for name, r in results.items():
        a5 = f"{r['ate5_mean']:.4f} ± {r['ate5_std']:.4f}" if "ate5_mean" in r else "-"
        lines.append(
            f"{name:>4} {r['ate3_mean']:.4f} ± {r['ate3_std']:.4f}  {a5:>18} "
            f"{r['ape']['median']:>10.3f} {r['ape']['rmse']:>9.3f} {r['ms_per_frame']:>8.2f}"
        )
    return "\n".join(lines)


def build_parser() -> argparse.ArgumentParser:
    """The command line of ``python -m examples.kitti.evaluate_pose``."""
    p = make_parser("python -m examples.kitti.evaluate_pose", __doc__)
    p.add_argument("--checkpoint", required=True, help="checkpoint.pt of examples.kitti.train")
    p.add_argument("--out", default=None,
                   help="directory for pose_metrics.json and the plots (default: none written)")
    p.add_argument("--odometry", required=True, help="KITTI odometry root (sequences/, poses/)")
    p.add_argument("--sequences", nargs="+", default=["09", "10"],
                   help="odometry sequences to evaluate")
    p.add_argument("--batch-size", type=int, default=8, help="snippets per forward pass")
    add_common_flags(p, device=True)
    return p


def main(argv: Sequence[str] | None = None) -> dict[str, Any]:
    a = build_parser().parse_args(argv)
    with reported(a.debug):  # a user error (e.g. a missing sequence) is one line, exit code 2
        return evaluate(a.checkpoint, a.odometry, a.sequences, a.out, a.device, a.batch_size,
                        progress=not a.no_progress)


if __name__ == "__main__":
    main(sys.argv[1:])
