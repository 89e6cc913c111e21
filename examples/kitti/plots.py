"""Drawing shared by the KITTI applications' plots (demo, evaluate_depth, evaluate_pose).

One module so that a depth map or a trajectory reads the same in every PNG the examples write:

* depth as inverse depth on one logarithmic colour scale over the ground truth's range (near
  road and far façades both keep their contrast), pixels without ground truth (the sky) light
  blue -- white, magma's near end, would read as "very near" -- and a colourbar in metres;
* a ground-truth trajectory drawn over the estimates, thin, with a white halo and a start marker,
  so that it stays visible where an estimate lies on it.

Matplotlib is imported inside the functions: the applications import this module at start-up,
and most of their runs draw nothing.
"""

from __future__ import annotations

from collections.abc import Sequence
from typing import TYPE_CHECKING

import numpy as np

if TYPE_CHECKING:
    from matplotlib.axes import Axes
    from matplotlib.colorbar import Colorbar
    from matplotlib.colors import Colormap, LogNorm
    from matplotlib.figure import Figure
    from matplotlib.image import AxesImage

__all__ = ["NO_DEPTH", "depth_colorbar", "depth_range", "depth_scale", "depth_ticks",
           "inverse_depth", "plot_ground_truth"]

#: The colour of pixels without ground truth (light blue: the sky, where they mostly are).
NO_DEPTH = (0.62, 0.80, 0.95)


def depth_ticks(lo: float, hi: float) -> list[float]:
    """Round depths in metres between ``lo`` and ``hi`` for a colourbar (ends included)."""
    nice = [v for v in (1, 2, 3, 5, 10, 20, 30, 50, 80, 100, 200) if lo * 1.15 < v < hi / 1.15]
    return [lo, *nice, hi]


def depth_range(gts: Sequence[np.ndarray]) -> tuple[float, float]:
    """The nearest and the farthest ground-truth depth ``(near, far)`` over all maps (0 = none)."""
    known = np.concatenate([np.ravel(g)[np.ravel(g) > 0] for g in gts])
    if known.size == 0:
        raise ValueError("gts: no map has a ground-truth pixel (all 0)")
    return float(known.min()), float(known.max())


def depth_scale(near: float, far: float) -> tuple[Colormap, LogNorm]:
    """Magma with light blue for missing values, and a logarithmic norm of inverse depth from
    ``1 / far`` to ``1 / near`` (pass ``cmap=..., norm=...`` to ``imshow`` of `inverse_depth`)."""
    import matplotlib.pyplot as plt
    from matplotlib.colors import LogNorm

    return (plt.get_cmap("magma").with_extremes(bad=NO_DEPTH),
            LogNorm(vmin=1.0 / far, vmax=1.0 / near))


def inverse_depth(depth: np.ndarray, valid: np.ndarray | None = None) -> np.ndarray:
    """``1 / depth`` (depths floored at 1 mm), NaN -- drawn light blue -- outside ``valid``."""
    inv = 1.0 / np.maximum(depth, 1e-3)
    return inv if valid is None else np.where(valid, inv, np.nan)


def depth_colorbar(fig: Figure, image: AxesImage, near: float, far: float) -> Colorbar:
    """A colourbar of ``image`` (drawn with `depth_scale`) at the figure's right edge, ticked in
    metres of depth from ``near`` to ``far``; lays the figure out (``tight_layout``) around it.

    Depths beyond the ground truth's range (a prediction's) take the end colours, which the bar's
    pointed ends say.
    """
    width = fig.get_figwidth()
    fig.tight_layout(rect=(0, 0, 1 - 0.7 / width, 1))
    cax = fig.add_axes((1 - 0.6 / width, 0.08, 0.12 / width, 0.8))
    bar = fig.colorbar(image, cax=cax, extend="both")
    ticks = depth_ticks(near, far)
    bar.set_ticks([1.0 / d for d in ticks], labels=[f"{d:.3g}" for d in ticks], fontsize=7)
    bar.minorticks_off()  # LogNorm's minor ticks sit at round inverse depths, not round metres
    bar.set_label("depth [m]", fontsize=8)
    return bar


def plot_ground_truth(ax: Axes, x: np.ndarray, y: np.ndarray, lw: float = 1.6) -> None:
    """The ground-truth path ``(x, y)`` over everything drawn before it (dark, ``lw`` points
    wide in a white halo 1.9 points wider) and its first point as a black "start" dot; both
    labelled for the legend. A thinner line leaves more of an estimate lying on it visible."""
    import matplotlib.patheffects as pe

    ax.plot(x, y, color="0.15", lw=lw, zorder=3, label="ground truth",
            path_effects=[pe.Stroke(linewidth=lw + 1.9, foreground="white"), pe.Normal()])
    ax.plot(x[0], y[0], "ko", ms=5, zorder=4, label="start")
