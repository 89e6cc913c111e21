"""Render the synthetic KITTI figure of docs/kitti_data.md (docs/img/kitti_synthetic.png).

Run from the repository root: ``python docs/make_kitti_figure.py``. It generates a short
synthetic drive at KITTI's 375x1242 and shows three consecutive left frames (note the
exposure change), the right frame, the dense ground-truth depth, the moving-object mask and the
velodyne ground truth of the Eigen protocol (``formats.velodyne_to_depth_map``) on the image.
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

ROOT = Path(__file__).resolve().parents[1]
sys.path.insert(0, str(ROOT))

from examples.kitti import formats as F  # noqa: E402
from examples.kitti.demo import depth_ticks  # noqa: E402
from examples.kitti.synthetic import generate  # noqa: E402


def show(img: dict[int, np.ndarray], right: np.ndarray, depth: np.ndarray, mask: np.ndarray,
         velo: np.ndarray, gains: np.ndarray, t: int) -> plt.Figure:
    """The seven panels in one column, as wide as the docs' text.

    Both depth panels use one colour scale (inverse depth, logarithmic, spanning the dense
    ground truth's range) with a colourbar in metres, so that a velodyne point and the dense map
    behind it read the same; the colourbars sit in a column of their own so that every image
    keeps the same width.
    """
    from matplotlib.colors import LogNorm

    known = depth[depth > 0]
    near, far = float(known.min()), float(known.max())
    norm = LogNorm(vmin=1.0 / far, vmax=1.0 / near, clip=True)
    cmap = plt.get_cmap("magma").with_extremes(bad=(0.62, 0.80, 0.95))
    fig, grid = plt.subplots(7, 2, figsize=(7.2, 15.4), width_ratios=(1, 0.02),
                             squeeze=False)
    ax, cax = grid[:, 0], grid[:, 1]
    for k, i in enumerate((t - 1, t, t + 1)):
        ax[k].imshow(img[i])
        ax[k].set_title(f"image_02 frame {i}  (exposure gain {gains[i]:.2f})", fontsize=8)
    ax[3].imshow(right)
    ax[3].set_title(f"image_03 frame {t} (right camera: own gain and vignetting)", fontsize=8)
    inv = np.where(depth > 0, 1.0 / np.maximum(depth, 1e-3), np.nan)
    im = ax[4].imshow(inv, cmap=cmap, norm=norm)
    ax[4].set_title("dense GT depth (light blue: the sky, no depth)", fontsize=8)
    over = img[t].astype(np.float32) / 255
    over[mask] = 0.4 * over[mask] + 0.6 * np.array([1.0, 0.1, 0.1])
    ax[5].imshow(over)
    ax[5].set_title("moving-object mask (red: cars driving independently of the camera)",
                    fontsize=8)
    v, u = np.nonzero(velo)
    # A dark grey copy of the image behind the points, so that every colour of the scale (the
    # near points' pale yellow included) stands out.
    ax[6].imshow(0.35 * img[t].mean(-1) / 255, cmap="gray", vmin=0, vmax=1)
    ax[6].scatter(u, v, c=1.0 / velo[v, u], s=0.8, cmap=cmap, norm=norm, linewidths=0)
    ax[6].set_title("velodyne GT of the Eigen protocol (64 beams; depth = the point's "
                    "forward distance x_velo)", fontsize=8)
    for a in ax:
        a.set_xticks([])
        a.set_yticks([])
    ticks = depth_ticks(near, far)
    for k in range(7):
        if k not in (4, 6):
            cax[k].axis("off")
            continue
        bar = fig.colorbar(im, cax=cax[k])
        bar.set_ticks([1.0 / d for d in ticks], labels=[f"{d:.3g}" for d in ticks], fontsize=6)
        bar.minorticks_off()
        bar.set_label("depth [m]", fontsize=7)
    fig.tight_layout()
    return fig


def main(out: Path = ROOT / "docs" / "img" / "kitti_synthetic.png") -> None:
    with tempfile.TemporaryDirectory() as tmp:
        d = generate(tmp, frames=40, test_frames=3, size=(375, 1242), seed=0)
        drive = d.drive_dir(d.train_drive)
        # The frame (with neighbours) where the moving cars cover the most pixels.
        moving = [np.load(d.gt_frame(d.train_drive, i))["moving"].sum() for i in range(1, 39)]
        t = 1 + int(np.argmax(moving))
        img = {i: cv2.imread(str(drive / "image_02" / "data" / f"{i:010d}.png"))[..., ::-1]
               for i in (t - 1, t, t + 1)}
        right = cv2.imread(str(drive / "image_03" / "data" / f"{t:010d}.png"))[..., ::-1]
        with np.load(d.gt_frame(d.train_drive, t)) as z:
            depth, mask = z["depth"].astype(np.float32), z["moving"]
        velo = F.generate_depth_map(d.calib_dir, drive / "velodyne_points" / "data"
                                    / f"{t:010d}.bin", cam=2, vel_depth=True)
        gains = np.load(d.trajectory(d.train_drive))["gain_02"]
    fig = show(img, right, depth, mask, velo, gains, t)
    out.parent.mkdir(parents=True, exist_ok=True)
    fig.savefig(out, dpi=110)
    plt.close(fig)
    print(f"wrote {out} (frame {t})")


if __name__ == "__main__":
    main()
