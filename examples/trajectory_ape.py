"""Absolute position error of an estimated trajectory against ground truth (Sim(3)-aligned).

Usage::

    python examples/trajectory_ape.py --gt poses/00.txt --est orb_00.txt
    python examples/trajectory_ape.py --gt gt.tum --est est.tum --format tum --plot ape.png

Both files are camera-to-world trajectories, KITTI (12 numbers a line; frames matched by line)
or TUM (``t x y z qx qy qz qw``; frames matched by nearest timestamp within ``--max-diff``).
The estimate is aligned to the ground truth by a Umeyama fit on the camera centres (Sim(3) by
default, as for monocular methods whose scale is unknown), then the per-frame position error
statistics and the fitted scale are printed; ``--plot`` writes a top view coloured by error.
"""

from __future__ import annotations

import argparse
import os
import sys

import numpy as np

from geomloss.metrics import trajectory, trajectory_io


def associate(
    t_gt: np.ndarray, t_est: np.ndarray, max_diff: float
) -> tuple[np.ndarray, np.ndarray]:
    """Indices (i_gt, i_est) pairing every estimate with the nearest ground-truth timestamp
    within ``max_diff`` seconds (each ground-truth frame used at most once)."""
    order = np.argsort(t_gt)
    ts = t_gt[order]
    j = np.clip(np.searchsorted(ts, t_est), 1, len(ts) - 1)
    left, right = ts[j - 1], ts[j]
    nearest = np.where(np.abs(t_est - left) <= np.abs(t_est - right), j - 1, j)
    if len(ts) == 1:
        nearest = np.zeros_like(nearest)
    ok = np.abs(ts[nearest] - t_est) <= max_diff
    i_gt, i_est = order[nearest[ok]], np.flatnonzero(ok)
    _, first = np.unique(i_gt, return_index=True)
    return i_gt[first], i_est[first]


def load(args: argparse.Namespace) -> tuple[np.ndarray, np.ndarray]:
    """Matched ground-truth and estimated poses ``(N, 4, 4)``."""
    if args.format == "kitti":
        gt, est = trajectory_io.read_kitti(args.gt), trajectory_io.read_kitti(args.est)
        if len(gt) != len(est):
            sys.exit(f"error: {args.gt} has {len(gt)} poses but {args.est} has {len(est)} "
                     "(KITTI files are matched line by line)")
        return gt, est
    t_gt, gt = trajectory_io.read_tum(args.gt)
    t_est, est = trajectory_io.read_tum(args.est)
    i_gt, i_est = associate(t_gt, t_est, args.max_diff)
    if len(i_gt) < 3:
        sys.exit(f"error: only {len(i_gt)} timestamps match within {args.max_diff} s")
    return gt[i_gt], est[i_est]


def plot(path: str, gt: np.ndarray, res: trajectory.APEResult, title: str) -> tuple[float, float]:
    """Top view (the two axes of largest ground-truth extent), estimate coloured by error.

    The ground truth is drawn over the estimate (thin, with a white halo) so that it stays
    visible where the two coincide; the colour scale runs from 0 to the largest error, and each
    point carries its own error (segments between points take the larger of their two ends).
    Returns the colour scale's limits.
    """
    import matplotlib

    matplotlib.use("Agg")
    import matplotlib.patheffects as pe
    import matplotlib.pyplot as plt
    from matplotlib.collections import LineCollection

    names = "xyz"
    extent = gt.max(0) - gt.min(0)
    a, b = sorted(np.argsort(extent)[1:])  # drop the flattest axis (KITTI: y, pointing down)
    est = res.aligned
    errors = np.asarray(res.errors, dtype=float)
    clim = (0.0, float(errors.max()) if errors.size and errors.max() > 0 else 1.0)
    fig, ax = plt.subplots(figsize=(8, 7), dpi=120)
    seg = np.stack([est[:-1][:, [a, b]], est[1:][:, [a, b]]], axis=1)
    lc = LineCollection(seg, cmap="viridis", linewidths=3.0, zorder=1)
    lc.set_array(np.maximum(errors[:-1], errors[1:]))
    lc.set_clim(*clim)
    ax.add_collection(lc)
    ax.scatter(est[:, a], est[:, b], c=errors, cmap="viridis", vmin=clim[0], vmax=clim[1], s=8,
               zorder=2, label="estimate (aligned)")
    fig.colorbar(lc, ax=ax, label="position error after alignment [m]")
    ax.plot(gt[:, a], gt[:, b], "-", color="k", lw=1.0, zorder=3, label="ground truth",
            path_effects=[pe.Stroke(linewidth=2.5, foreground="white"), pe.Normal()])
    ax.plot(gt[0, a], gt[0, b], "ko", ms=6, zorder=4, label="start")
    ax.set_xlabel(f"{names[a]} [m]")
    ax.set_ylabel(f"{names[b]} [m]")
    ax.set_aspect("equal", adjustable="datalim")
    ax.autoscale_view()
    ax.grid(alpha=0.3)
    ax.legend(loc="best")
    ax.set_title(title, fontsize=10)
    fig.tight_layout()
    fig.savefig(path)
    plt.close(fig)
    return clim


def main(argv: list[str] | None = None) -> int:
    p = argparse.ArgumentParser(description=__doc__.split("\n\n")[0])
    p.add_argument("--gt", required=True, help="ground-truth trajectory file")
    p.add_argument("--est", required=True, help="estimated trajectory file")
    p.add_argument("--format", choices=("kitti", "tum"), default="kitti")
    p.add_argument("--align", choices=("sim3", "se3", "none"), default="sim3")
    p.add_argument("--max-diff", type=float, default=0.01, help="TUM association tolerance [s]")
    p.add_argument("--plot", metavar="PNG", help="write a top view coloured by error")
    args = p.parse_args(argv)

    try:
        gt, est = load(args)
        res = trajectory.absolute_trajectory_error(gt, est, align=args.align)
    except ValueError as err:  # malformed files and degenerate geometry name their cause
        print(f"error: {err}", file=sys.stderr)
        return 1
    print(f"APE (translation, {args.align}-aligned), {len(gt)} frames")
    print(f"  scale   {res.alignment.scale:.6f}")
    for k in ("rmse", "mean", "median", "std", "min", "max"):
        print(f"  {k:<7} {getattr(res, k):.6f} m")
    if args.plot:
        names = f"{os.path.basename(args.est)} vs {os.path.basename(args.gt)}"
        title = (f"{names}\n{args.align} APE: rmse {res.rmse:.3f} m, median {res.median:.3f} m, "
                 f"max {res.max:.3f} m, scale {res.alignment.scale:.4f}")
        plot(args.plot, gt[:, :3, 3], res, title)
        print(f"  plot    {args.plot}")
    return 0


if __name__ == "__main__":
    sys.exit(main())
