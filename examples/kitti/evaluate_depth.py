"""Evaluate the depth network on the KITTI Eigen split (docs: Evaluation), real or synthetic.

Usage::

    python -m examples.kitti.evaluate_depth --checkpoint RUN/checkpoint.pt \\
        --raw KITTI_RAW --split eigen_test_files.txt --out RUN/eval_depth

Each split line ``<date>/<drive> <frame> l|r`` names a raw frame (``l`` = camera 02, ``r`` = 03).
The image is resized to the network's training resolution (``cv2.INTER_AREA``, as
``examples.kitti.prepare`` does), the full-resolution depth output (scale 0) is evaluated against
the ground truth by :func:`geomloss.metrics.depth.evaluate_depth` -- Garg crop, per-image median
scaling before clamping -- with the three standard caps: 80 m, 50 m and none.

Ground truth (``--gt``): ``velodyne`` projects the drive's velodyne scan into the camera exactly
as the reference scripts do (:func:`examples.kitti.formats.velodyne_depth_map`; by default bit for
bit monodepth2's ``generate_depth_map``, so the published ``gt_depths.npz``, its duplicate-pixel
quirk included; ``--gt-duplicates min`` takes the true per-pixel minimum); ``dense`` reads the
dense depth maps the synthetic generator writes; ``auto`` (default) uses the dense maps where
they exist and the velodyne scan otherwise.

Writes ``depth_metrics.json`` and ``depth_grid.png`` (a row per frame: image, depth, ground truth)
under ``--out`` and prints the table.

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

from examples.kitti import formats, plots
from examples.kitti.checkpoint import load_checkpoint
from examples.kitti.cli import add_common_flags, make_parser, progress_bar
from examples.kitti.dataset import read_rgb
from examples.kitti.dump import write_json
from examples.kitti.errors import reported
from geomloss.metrics.depth import METRICS, evaluate_depth

__all__ = ["read_split", "predict_depths", "evaluate", "depth_grid", "format_table", "main"]

CAPS: dict[str, float | None] = {"cap 80 m": 80.0, "cap 50 m": 50.0, "no cap": None}


#: Eigen-format split lines -> ``(date/drive, 10-digit frame, camera "02"|"03")``: the name this
#: module has always exported for :func:`examples.kitti.formats.split_frames`.
read_split = formats.split_frames


def default_gt_dir(raw: str | os.PathLike) -> Path | None:
    """The synthetic generator's dense ground truth next to its raw root (``<root>/gt``)."""
    d = Path(raw).resolve().parent / "gt"
    return d if d.is_dir() else None


def ground_truth(
    raw: str | os.PathLike,
    drive: str,
    frame: str,
    cam: str,
    kind: str = "auto",
    gt_dir: str | os.PathLike | None = None,
    duplicates: str = "monodepth2",
) -> np.ndarray:
    """The ground-truth depth ``(H0, W0)`` float64 of one raw frame (0 = no measurement).

    ``dense``: ``<gt_dir>/<drive>/<frame>.npz`` (key ``depth``, camera-z, written by
    :mod:`examples.kitti.synthetic` for camera 02); ``velodyne``: the velodyne scan projected by
    the reference protocol (:mod:`examples.kitti.formats`; ``duplicates``: ``"monodepth2"``, bit
    for bit its ``generate_depth_map``, or ``"min"``); ``auto``: dense if the file exists.
    """
    dense = None
    if gt_dir is not None and cam == "02":
        dense = Path(gt_dir) / Path(drive).name / f"{frame}.npz"
    if kind == "dense" or (kind == "auto" and dense is not None and dense.is_file()):
        if dense is None or not dense.is_file():
            raise FileNotFoundError(f"gt: no dense ground truth for {drive} {frame} ({dense})")
        with np.load(dense) as z:
            depth = z["depth"].astype(np.float64)
        return np.where(np.isfinite(depth), depth, 0.0)  # float16 overflows (far) = no GT
    return np.asarray(formats.velodyne_depth_map(raw, drive, frame, cam, duplicates=duplicates),
                      dtype=np.float64)


@torch.no_grad()
def predict_depths(
    model: torch.nn.Module,
    image_paths: Sequence[str | os.PathLike],
    size: tuple[int, int],
    device: torch.device,
    batch_size: int = 8,
) -> tuple[list[np.ndarray], list[np.ndarray], float]:
    """Full-resolution depth predictions ``(h, w)`` at the network size, the network-size RGB
    images ``(h, w, 3)`` and the depth network's inference time per frame in seconds."""
    preds: list[np.ndarray] = []
    images: list[np.ndarray] = []
    seconds = 0.0
    depth_net = model.depth
    for s in range(0, len(image_paths), batch_size):
        batch = torch.stack([read_rgb(p, *size) for p in image_paths[s : s + batch_size]])
        batch = batch.to(device)
        if s == 0:
            depth_net(batch[:1])  # warm-up
        if device.type == "cuda":
            torch.cuda.synchronize(device)
        t0 = time.perf_counter()
        d = depth_net(batch)[0]
        if device.type == "cuda":
            torch.cuda.synchronize(device)
        seconds += time.perf_counter() - t0
        preds += list(d[:, 0].double().cpu().numpy())
        images += list(batch.permute(0, 2, 3, 1).float().cpu().numpy())
    return preds, images, seconds / max(len(image_paths), 1)


def depth_grid(
    images: Sequence[np.ndarray],
    preds: Sequence[np.ndarray],
    gts: Sequence[np.ndarray],
    path: str | os.PathLike,
    title: str = "",
    max_rows: int = 4,
) -> None:
    """PNG grid, one row per frame: image | predicted depth | ground truth.

    Drawn as the demo's depth figure (:mod:`examples.kitti.plots`): inverse depth on one
    logarithmic colour scale shared by every panel and spanning the shown ground truth's range,
    a colourbar in metres, pixels without ground truth (the sky) light blue. Each prediction is
    multiplied by the median-scaling ratio the evaluation gives it under the 80 m cap (the
    title's numbers): ``median(gt) / median(pred)`` over the valid ground-truth pixels inside
    the Garg crop, the prediction resized to the ground truth's size -- a ratio over the whole
    image would count the sky and scale the map wrongly.
    """
    import cv2
    import matplotlib

    matplotlib.use("Agg")
    import matplotlib.pyplot as plt

    n = min(max_rows, len(images))
    h, w = images[0].shape[:2]
    gts_shown = [cv2.resize(g, (w, h), interpolation=cv2.INTER_NEAREST) for g in gts[:n]]
    near, far = plots.depth_range(gts_shown)
    cmap, norm = plots.depth_scale(near, far)
    fig, axes = plt.subplots(n, 3, figsize=(3 * 3.4 + 0.9, n * 3.4 * h / w + 0.8), dpi=110,
                             squeeze=False)
    for i, gt in enumerate(gts_shown):
        ratio = evaluate_depth([gts[i]], [preds[i]], cap=CAPS["cap 80 m"]).ratios[0]
        axes[i, 0].imshow(np.clip(images[i], 0, 1))
        axes[i, 1].imshow(plots.inverse_depth(preds[i] * ratio), cmap=cmap, norm=norm)
        im = axes[i, 2].imshow(plots.inverse_depth(gt, gt > 0), cmap=cmap, norm=norm,
                               interpolation="nearest")
    for j, t in enumerate(("image", "prediction (median-scaled)",
                           "ground truth (light blue: none)")):
        axes[0, j].set_title(t, fontsize=9)
    for a in axes.ravel():
        a.set_xticks([])
        a.set_yticks([])
    scale = ("depth, median-scaled to the ground truth per image as evaluated (cap 80 m); "
             "one colour scale, logarithmic in 1/depth")
    fig.suptitle(f"{title}\n{scale}" if title else scale, fontsize=9)
    plots.depth_colorbar(fig, im, near, far)
    fig.savefig(path)
    plt.close(fig)


def evaluate(
    checkpoint: str,
    raw: str,
    split: str,
    out: str | None,
    gt: str = "auto",
    gt_dir: str | None = None,
    device: str | None = None,
    batch_size: int = 8,
    quiet: bool = False,
    chunk: int = 64,
    grid_rows: int = 4,
    duplicates: str = "monodepth2",
    progress: bool = False,
) -> dict[str, Any]:
    """Evaluate one checkpoint on a split; returns ``{cap name: {metric: value}, ...}``.

    ``duplicates`` chooses the velodyne ground truth's duplicate-pixel rule
    (:func:`examples.kitti.formats.velodyne_to_depth_map`); ``progress`` shows a progress bar
    (frames predicted and scored) on stderr; ``quiet`` does not print the table."""
    if duplicates not in formats.DUPLICATES:
        raise ValueError(f"duplicates: expected one of {formats.DUPLICATES}, got {duplicates!r}")
    dev = torch.device(device or ("cuda" if torch.cuda.is_available() else "cpu"))
    model, ckpt = load_checkpoint(checkpoint, dev)
    size = tuple(ckpt["image_size"])
    gt_dir = gt_dir or default_gt_dir(raw)
    entries = read_split(split)
    if not entries:
        raise ValueError(f"split: {split} lists no frame")
    paths = [Path(raw) / d / f"image_{c}" / "data" / f"{f}.png" for d, f, c in entries]
    # Chunks keep memory bounded: 697 full-size KITTI ground truths are ~1.3 GB in float32.
    per_image: dict[str, dict[str, list[np.ndarray]]] = {n: {} for n in CAPS}
    ratios: list[np.ndarray] = []
    shown: tuple[list, list, list] = ([], [], [])
    seconds = 0.0
    bar = progress_bar(total=len(entries), desc="evaluate depth", unit="frame", enabled=progress)
    for s in range(0, len(entries), chunk):
        part = entries[s : s + chunk]
        preds, images, sec = predict_depths(model, paths[s : s + chunk], size, dev, batch_size)  # type: ignore[arg-type]
        seconds += sec * len(part)
        gts = [ground_truth(raw, d, f, c, gt, gt_dir, duplicates) for d, f, c in part]
        for name, cap in CAPS.items():
            res = evaluate_depth(gts, preds, cap=cap)
            for k, v in res.per_image.items():
                per_image[name].setdefault(k, []).append(v)
            if name == "cap 80 m":
                ratios.append(res.ratios)
        for lst, new in zip(shown, (images, preds, gts), strict=True):
            lst += new[: max(0, grid_rows - len(lst))]
        bar.update(len(part))
    bar.close()
    results: dict[str, Any] = {}
    r_all = np.concatenate(ratios)
    for name in CAPS:
        results[name] = {
            k: float(np.concatenate(per_image[name][k]).mean()) for k in METRICS if k != "log10"
        }
    results["ratio_median"] = float(np.median(r_all))
    results["ratio_std_normalized"] = float(np.std(r_all / np.median(r_all)))
    sec = seconds / len(entries)
    results["frames"] = len(entries)
    results["ms_per_frame"] = 1000.0 * sec
    results["device"] = str(dev)
    results["gt"] = gt if gt != "auto" else ("dense" if gt_dir else "velodyne")
    if results["gt"] == "velodyne":
        results["gt_duplicates"] = duplicates
    if out:
        os.makedirs(out, exist_ok=True)
        png = os.path.join(out, "depth_grid.png")
        r = results["cap 80 m"]
        depth_grid(
            *shown, png,
            f"{ckpt['args']['config']}: abs_rel {r['abs_rel']:.3f}, a1 {r['a1']:.3f} (cap 80 m)",
        )
        results["plot"] = png
        write_json(os.path.join(out, "depth_metrics.json"), results)
    if not quiet:
        print(format_table(results))
    return results


def format_table(results: dict[str, Any]) -> str:
    """The published tables' column order, one row per cap."""
    cols = ("abs_rel", "sq_rel", "rmse", "rmse_log", "a1", "a2", "a3")
    lines = [f"{'':>9} " + " ".join(f"{c:>8}" for c in cols)]
    for name in CAPS:
        lines.append(f"{name:>9} " + " ".join(f"{results[name][c]:>8.4f}" for c in cols))
    lines.append(f"{results['frames']} frames, {results['ms_per_frame']:.1f} ms/frame")
    return "\n".join(lines)


def build_parser() -> argparse.ArgumentParser:
    """The command line of ``python -m examples.kitti.evaluate_depth``."""
    p = make_parser("python -m examples.kitti.evaluate_depth", __doc__)
    p.add_argument("--checkpoint", required=True, help="checkpoint.pt of examples.kitti.train")
    p.add_argument("--raw", required=True, help="KITTI raw root (<date>/<drive>/...)")
    p.add_argument("--split", required=True, help="Eigen-format test list (eigen_test_files.txt)")
    p.add_argument("--gt", default="auto", choices=("auto", "velodyne", "dense"),
                   help="ground truth: the velodyne scan, the generator's dense maps, or dense "
                        "where they exist")
    p.add_argument("--gt-duplicates", default="monodepth2", choices=formats.DUPLICATES,
                   help="velodyne GT, pixels hit by several points: monodepth2's rule bit for "
                        "bit (the published gt_depths.npz) or the true per-pixel minimum")
    p.add_argument("--gt-dir", default=None,
                   help="dense GT folder (default: <raw>/../gt where it exists)")
    p.add_argument("--out", default=None,
                   help="directory for depth_metrics.json and the grid (default: none written)")
    p.add_argument("--batch-size", type=int, default=8, help="frames per forward pass")
    add_common_flags(p, device=True)
    return p


def main(argv: Sequence[str] | None = None) -> dict[str, Any]:
    a = build_parser().parse_args(argv)
    # A user error (missing file, malformed split, unloadable checkpoint) is one line, exit 2.
    with reported(a.debug):
        return evaluate(a.checkpoint, a.raw, a.split, a.out, a.gt, a.gt_dir, a.device,
                        a.batch_size, duplicates=a.gt_duplicates, progress=not a.no_progress)


if __name__ == "__main__":
    main(sys.argv[1:])
