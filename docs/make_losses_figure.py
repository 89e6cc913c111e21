"""Render the per-term maps of the objective on a synthetic street snippet (docs/img/losses.png).

Run from the repository root: ``python docs/make_losses_figure.py``. It generates a tiny
synthetic KITTI-format drive, takes one 3-view snippet with its true depth and poses, and shows
each loss term's per-pixel map (``reduction="none"``) under the true pose (top row) and under a
pose perturbed by 0.1 m and 1 degree (bottom row).
"""

from __future__ import annotations

import sys
import tempfile
from pathlib import Path

import cv2
import matplotlib

matplotlib.use("Agg")
import matplotlib.pyplot as plt  # noqa: E402
import numpy as np  # noqa: E402
import torch  # noqa: E402

ROOT = Path(__file__).resolve().parents[1]
sys.path.insert(0, str(ROOT))

from examples.kitti.synthetic import generate  # noqa: E402
from geomloss.consistency import (  # noqa: E402
    depth_consistency_loss,
    multiview_consistency_loss,
    scale_ratio,
)
from geomloss.masks import composite_mask  # noqa: E402
from geomloss.photometric import photometric_error, smoothness_loss  # noqa: E402
from geomloss.se3 import se3_exp, se3_inverse, triplet_pose  # noqa: E402
from geomloss.warp import inverse_warp  # noqa: E402

H, W = 128, 416
SKY = 200.0  # depth given to sky pixels (the generator's GT marks them 0)


def snippet(frame: int = 6):
    data = generate(tempfile.mkdtemp(), frames=12, size=(H, W), seed=3, lidar_azimuths=256)
    drive = data.train_drive
    traj = np.load(data.trajectory(drive))
    images, depths = [], []
    for f in (frame - 1, frame, frame + 1):
        path = data.drive_dir(drive) / "image_02" / "data" / f"{f:010d}.png"
        img = cv2.cvtColor(cv2.imread(str(path)), cv2.COLOR_BGR2RGB).astype(np.float32) / 255
        images.append(torch.from_numpy(img).permute(2, 0, 1))
        d = np.load(data.gt_frame(drive, f))["depth"].astype(np.float32)
        depths.append(torch.from_numpy(np.where(d > 0, d, SKY))[None])
    T_w = torch.from_numpy(traj["T_w_cam2"][[frame - 1, frame, frame + 1]]).float()
    T_12 = se3_inverse(T_w[0]) @ T_w[1]
    T_32 = se3_inverse(T_w[2]) @ T_w[1]
    K = torch.from_numpy(traj["K_02"]).float()
    return torch.stack(images)[None], torch.stack(depths)[None], T_12[None], T_32[None], K[None]


# Each term's colourbar label; the composite mask is drawn as kept / excluded instead.
UNITS = {
    "photometric error (Eqs. 2-3)": "intensity error",
    "depth consistency (Eq. 8)": "depth error [m]",
    "multi-view, frame 1 (Eq. 9)": "intensity + depth [m]",
    "smoothness (Eq. 4)": "no unit",
}
# The terms that compare depths in metres: a few pixels at depth edges are off by tens of metres,
# most by centimetres, so only a logarithmic scale shows both.
LOG_SCALE = ("depth consistency (Eq. 8)", "multi-view, frame 1 (Eq. 9)")
MASK = "composite mask (sec. 3.5)"


def term_maps(images, depths, T_12, T_32, K) -> dict[str, np.ndarray]:
    """Per-pixel maps of the terms; NaN where a term does not look (out of view, the sky)."""
    target, d_t = images[:, 1], depths[:, 1]
    warp = inverse_warp(torch.cat([images[:, 0], depths[:, 0]], 1), d_t, T_12, K)
    valid = warp.valid & (d_t < SKY)  # the sky has no depth to check
    error = photometric_error(target, warp.image[:, :3])
    s = scale_ratio(d_t, warp.image[:, 3:], valid)
    depth = depth_consistency_loss(d_t, warp.image[:, 3:], valid, scale=s, reduction="none")
    ground = [depths[:, f] < SKY for f in (0, 2)]
    T_31 = triplet_pose(T_12, T_32)
    multi = multiview_consistency_loss(
        images[:, 0], images[:, 2], depths[:, 0], depths[:, 2], T_31, K,
        mask_1=ground[0], mask_3=ground[1], reduction="none",
    )
    # The pixels frame 1's direction evaluates: its warp of frame 3 (the one the loss makes
    # inside, depths at their own scale) in view, and frame 1's ground (not the sky).
    seen_13 = inverse_warp(images[:, 2], depths[:, 0], T_31, K).valid & ground[0]
    mask = composite_mask(error, target, warp.valid)
    smooth = smoothness_loss(1 / d_t, target, reduction="none")

    def seen(x: torch.Tensor, where: torch.Tensor) -> np.ndarray:
        return torch.where(where, x, float("nan"))[0, 0].numpy()

    return {
        "photometric error (Eqs. 2-3)": seen(error, warp.valid),
        "depth consistency (Eq. 8)": seen(depth, valid),
        "multi-view, frame 1 (Eq. 9)": seen(multi[:, :1], seen_13),
        MASK: mask[0, 0].float().numpy(),
        "smoothness (Eq. 4)": smooth[0, 0].numpy(),
    }


def draw_term(fig, ax, name: str, maps: dict[str, dict[str, np.ndarray]], label: str) -> None:
    """One panel: the term's map under one pose, on a colour scale shared by both poses.

    The scale runs up to the largest value of either pose's map: square-root spaced from 0, or
    logarithmic from 1 cm for the depth terms (smaller values, zeros included, take its lowest
    colour), so that the many small errors stay visible beside the few large ones; pixels the
    term does not evaluate are grey.
    """
    from matplotlib.colors import ListedColormap, LogNorm, PowerNorm

    m = maps[label][name]
    if name == MASK:
        im = ax.imshow(m, cmap=ListedColormap(["black", "white"]), vmin=0, vmax=1,
                       interpolation="nearest")
        bar = fig.colorbar(im, ax=ax, fraction=0.02, pad=0.01, ticks=[0.25, 0.75])
        bar.ax.set_yticklabels(["excluded", "kept"], fontsize=7)
        ax.set_title(f"{name}: {100 * m.mean():.1f} % of the pixels kept", fontsize=9)
        return
    vmax = max(float(np.nanmax(maps[k][name])) for k in maps) or 1.0
    cmap = plt.get_cmap("magma").with_extremes(bad="0.75")
    if name in LOG_SCALE:
        norm = LogNorm(vmin=0.01, vmax=vmax, clip=True)
    else:
        norm = PowerNorm(0.5, vmin=0, vmax=vmax)
    im = ax.imshow(m, cmap=cmap, norm=norm, interpolation="nearest")
    bar = fig.colorbar(im, ax=ax, fraction=0.02, pad=0.01)
    bar.ax.tick_params(labelsize=7)
    bar.set_label(UNITS[name], fontsize=7)
    ax.set_title(f"{name}: mean {float(np.nanmean(m)):.4f}", fontsize=9)


def main() -> None:
    images, depths, T_12, T_32, K = snippet()
    xi = torch.tensor([[0.1, 0.0, 0.05, 0.0, float(np.deg2rad(1.0)), 0.0]])
    rows = {
        "true pose": term_maps(images, depths, T_12, T_32, K),
        "pose off by 0.1 m, 1 deg": term_maps(images, depths, se3_exp(xi) @ T_12, T_32, K),
    }
    names = list(rows["true pose"])
    fig, axes = plt.subplots(len(names) + 1, 2, figsize=(11, 2.1 * (len(names) + 1) + 0.4))
    for c, label in enumerate(rows):
        axes[0, c].imshow(images[0, 1].permute(1, 2, 0).numpy())
        axes[0, c].set_title(f"target frame, {label}", fontsize=10)
        for r, name in enumerate(names, start=1):
            draw_term(fig, axes[r, c], name, rows, label)
    for ax in axes.flat:
        ax.set_xticks([])
        ax.set_yticks([])
    fig.suptitle("Per-pixel loss terms on a synthetic snippet with its true depth (means over "
                 "the evaluated pixels; one colour scale per term for both poses; grey: not "
                 "evaluated)", fontsize=9)
    fig.tight_layout()
    out = ROOT / "docs" / "img" / "losses.png"
    fig.savefig(out, dpi=110)
    print(f"wrote {out}")


if __name__ == "__main__":
    main()
