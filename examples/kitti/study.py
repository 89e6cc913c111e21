"""Does the paper's claim hold? Every ablation row against controlled photometric inconsistency.

    python -m examples.kitti.study poses --out outputs/study      # network-free, minutes
    python -m examples.kitti.study train --out outputs/study      # the demo per cell, hours
    python -m examples.kitti.study report --out outputs/study     # table (md, json) and plots

The synthetic generator's knobs (:class:`examples.kitti.synthetic.Inconsistency`) set the
inconsistency one at a time, starting from clean data (constant exposure, no moving car):
``exposure`` (i.i.d. per-frame gains within ``[1/(1+e), 1+e]``), ``exposure_gradient`` (a
per-frame exposure ramp spanning ``[1-g, 1+g]``), ``light_blobs`` (moving light and shadow of
gain ``1 ± l``) and ``cars`` (none / many moving cars). The scene and trajectory of a seed are
the same at every level: only the photometry changes.

* ``poses`` -- for every knob level, ablation row and seed: the poses of ``--snippets``
  snippets are optimised from a perturbed start (1° rotation, 10 % of the translation) with
  the true depth, under that row's objective (:func:`examples.kitti.ladder.free_poses`); the
  rotation and translation-direction errors are averaged over the snippets and both pairs.
  Nothing is learned, so a row that keeps its error flat as the inconsistency grows is robust
  by construction of its terms.
  ``--config`` also takes a row with the exact depth comparison, ``mask:projected``
  (:func:`row_config`), reported after the paper's rows as ``mask (exact depth)``.
* ``train`` -- for every level of ``--levels`` (default: clean, the demo's own data, and
  ``exposure=0.5``) and seed: the demo (:mod:`examples.kitti.demo`:
  generation, matches, training of ``--config`` rows side by side, evaluation) in its own folder;
  depth abs_rel / a1 and 3- and 5-frame snippet ATE, next to the trivial rows of the same data.
* ``report`` -- mean ± std over seeds per row and level, ``study.md`` (and its two parts
  ``study_poses.md`` / ``study_train.md``), ``study.json`` and the plots ``study_poses.png`` /
  ``study_train.png`` (error against the inconsistency level).

Every cell is written when it finishes and skipped when its result exists, so an interrupted
study resumes where it stopped.
"""

from __future__ import annotations

import argparse
import json
import os
import sys
import time
from collections.abc import Sequence
from pathlib import Path
from typing import Any

import numpy as np

from examples.kitti.cli import add_deprecated, make_parser

__all__ = ["POSE_LEVELS", "TRAIN_LEVELS", "VARIANTS", "row_config", "run_poses", "run_train",
           "report", "plot_poses", "plot_train", "main"]

# (knob, value) levels; level 0 of every knob is the clean data.
POSE_LEVELS: list[tuple[str, Any]] = (
    [("exposure", e) for e in (0.0, 0.15, 0.3, 0.5)]
    + [("exposure_gradient", 0.5), ("light_blobs", 0.5)]
    + [("cars", "many")]
)
# ("default", None) is the demo's own data: the generator's exposure drift and moving cars.
TRAIN_LEVELS: list[tuple[str, Any]] = [("exposure", 0.0), ("default", None), ("exposure", 0.5)]


def _knobs(knob: str, value: Any) -> dict[str, Any]:
    """Inconsistency keywords of one level: clean data with one knob set (or the defaults)."""
    if knob == "default":
        return {"exposure": None, "exposure_gradient": 0.0, "light_blobs": 0.0,
                "cars": "default"}
    base: dict[str, Any] = {"exposure": 0.0, "exposure_gradient": 0.0, "light_blobs": 0.0,
                            "cars": "none"}
    base[knob] = value
    return base


def _name(knob: str, value: Any) -> str:
    return "default" if knob == "default" else f"{knob}={value}"


def _level(text: str) -> tuple[str, Any]:
    """``exposure=0.5`` / ``cars=many`` / ``default`` -> a (knob, value) level."""
    if text == "default":
        return ("default", None)
    knob, _, value = text.partition("=")
    if knob not in ("exposure", "exposure_gradient", "light_blobs", "cars") or not value:
        raise argparse.ArgumentTypeError(f"--levels: expected knob=value or default, got {text!r}")
    return (knob, value if knob == "cars" else float(value))


#: Row suffixes: ``row:projected`` is the paper's row with the exact depth comparison.
VARIANTS: dict[str, dict[str, Any]] = {"projected": {"depth_variant": "projected"}}
_VARIANT_LABELS = {"projected": "exact depth"}


def _row(text: str) -> str:
    """Check a row name: an ablation row (``mask``) or one with a variant (``mask:projected``)."""
    from geomloss.objective import ABLATIONS

    base, _, variant = text.partition(":")
    if base not in ABLATIONS or (variant and variant not in VARIANTS) or text.endswith(":"):
        raise argparse.ArgumentTypeError(
            f"--config: expected one of {', '.join(ABLATIONS)}, optionally with "
            f":{'/:'.join(VARIANTS)}, got {text!r}")
    return text


def row_config(row: str) -> Any:
    """The objective of a row name: ``mask:projected`` is ``replace(ABLATIONS["mask"],
    depth_variant="projected")``, the consistency terms comparing depths exactly."""
    from dataclasses import replace

    from geomloss.objective import ABLATIONS

    base, _, variant = _row(row).partition(":")
    return replace(ABLATIONS[base], **VARIANTS[variant]) if variant else ABLATIONS[base]


def _row_label(row: str) -> str:
    """A row as the tables and plot name it: ``mask:projected`` -> ``mask (exact depth)``."""
    base, _, variant = row.partition(":")
    return f"{base} ({_VARIANT_LABELS[variant]})" if variant else base


def _rows(cells: list[dict[str, Any]]) -> list[str]:
    """The rows of the cells, the paper's first (in the order met), then their variants."""
    return sorted(dict.fromkeys(c["row"] for c in cells), key=lambda r: ":" in r)


def _row_style(row: str, rows: Sequence[str]) -> dict[str, Any]:
    """A row's line in the plot: a variant in its paper row's colour, dashed, open markers."""
    plain = [r for r in rows if ":" not in r]
    base = row.partition(":")[0]
    i = plain.index(base) if base in plain else list(rows).index(row)
    style: dict[str, Any] = {"color": f"C{i % 10}"}
    if ":" in row:
        style.update(ls="--", mfc="white")
    return style


def _log(msg: str) -> None:
    print(f"[study {time.strftime('%H:%M:%S')}] {msg}", flush=True)


def run_poses(out: Path, seeds: Sequence[int], rows: Sequence[str], snippets: int = 4,
              size: tuple[int, int] = (64, 208), steps: int = 200,
              levels: Sequence[tuple[str, Any]] = POSE_LEVELS) -> dict[str, Any]:
    """The network-free study; results in ``out/poses.json`` (one entry per cell).

    ``rows`` are ablation rows or their variants (``mask:projected``, see `row_config`).
    """
    import torch

    from examples.kitti.ladder import free_poses, load_snippets, perturb, pose_errors
    from examples.kitti.synthetic import Inconsistency, generate

    torch.set_num_threads(1)
    path = out / "poses.json"
    results: dict[str, Any] = json.loads(path.read_text()) if path.exists() else {}
    targets = [3 + 4 * k for k in range(snippets)]
    frames = targets[-1] + 3
    for seed in seeds:
        for knob, value in levels:
            cells = {f"{_name(knob, value)}|{row}|{seed}" for row in rows}
            if cells <= results.keys():
                continue
            t0 = time.perf_counter()
            data = out / "poses_data" / f"seed{seed}_{_name(knob, value)}"
            if not (data / "inconsistency.json").exists():
                generate(data, frames=frames, test_frames=3, size=size, seed=seed, workers=1,
                         lidar_azimuths=256, inconsistency=Inconsistency(**_knobs(knob, value)))
            s = load_snippets(data, targets, matches=100)
            g = torch.Generator().manual_seed(1000 + seed)
            start_12, start_32 = perturb(s["T_12"], g), perturb(s["T_32"], g)
            for row in rows:
                key = f"{_name(knob, value)}|{row}|{seed}"
                if key in results:
                    continue
                T_12, T_32 = free_poses(s, row_config(row), start_12, start_32, steps=steps)
                rot = np.concatenate([pose_errors(T_12, s["T_12"])[0],
                                      pose_errors(T_32, s["T_32"])[0]])
                dirs = np.concatenate([pose_errors(T_12, s["T_12"])[1],
                                       pose_errors(T_32, s["T_32"])[1]])
                results[key] = {"knob": knob, "value": value, "row": row, "seed": seed,
                                "rotation_deg": float(rot.mean()),
                                "direction_deg": float(dirs.mean()),
                                "matches_per_pair": float(s["valid"].sum(-1).float().mean())}
            path.write_text(json.dumps(results, indent=1))
            _log(f"poses seed {seed} {_name(knob, value)}: {time.perf_counter() - t0:.0f} s")
    return results


def run_train(out: Path, seeds: Sequence[int], configs: Sequence[str], steps: int | None,
              levels: Sequence[tuple[str, Any]] = TRAIN_LEVELS) -> dict[str, Any]:
    """The network study: one demo run per (level, seed); results in ``out/train.json``."""
    from examples.kitti import demo

    path = out / "train.json"
    results: dict[str, Any] = json.loads(path.read_text()) if path.exists() else {}
    for seed in seeds:
        for knob, value in levels:
            key = f"{_name(knob, value)}|{seed}"
            if key in results:
                continue
            t0 = time.perf_counter()
            k = _knobs(knob, value)
            argv = ["--out", str(out / "train_runs" / f"seed{seed}_{_name(knob, value)}"),
                    "--seed", str(seed), "--config", *configs,
                    *(["--exposure", str(k["exposure"])] if k["exposure"] is not None else []),
                    "--exposure-gradient", str(k["exposure_gradient"]),
                    "--light-blobs", str(k["light_blobs"]), "--cars", k["cars"], "--no-plots",
                    # the paper's photometric weights and stacked-frames pose network (the
                    # claim under test is the paper's), as in the committed runs; the demo
                    # itself now weighs L1 0.85 and reads matching costs
                    "--alpha", "0.15", "--pose-net", "frames"]
            if steps:
                argv += ["--steps", str(steps)]
            r = demo.main(argv)
            results[key] = {"knob": knob, "value": value, "seed": seed,
                            "rows": {c: _summary(r["results"][c]) for c in configs},
                            "trivial": r["trivial"], "wall_s": r["wall_s"]}
            path.write_text(json.dumps(results, indent=1))
            _log(f"train seed {seed} {_name(knob, value)}: {time.perf_counter() - t0:.0f} s")
    return results


def _summary(r: dict[str, Any]) -> dict[str, float]:
    d, p = r["depth"]["cap 80 m"], r["pose"]
    return {"abs_rel": d["abs_rel"], "a1": d["a1"], "ate3": p["ate3_mean"],
            "ate5": p.get("ate5_mean", float("nan"))}


def _trivial(cell: dict[str, Any], part: str, key: str) -> float:
    """A trivial row's value of a cell (the demo keeps the depth metrics per cap)."""
    values = cell["trivial"][part]
    return values.get("cap 80 m", values)[key]


def _mean_std(values: Sequence[float]) -> str:
    v = np.asarray(values, float)
    return f"{v.mean():.3f} ± {v.std():.3f}" if len(v) > 1 else f"{v.mean():.3f}"


def _level_label(knob: str, value: Any) -> str:
    """A level as a plot's tick reads it: the clean data and the demo's data by name."""
    if knob == "default":
        return "default\n(the demo's data)"
    if value in (0.0, "none"):
        return f"clean\n({knob}={value})"
    return _name(knob, value)


def _log_ticks(ax: Any) -> None:
    """Plain-number ticks (0.05, not 5×10⁻²) on a log axis, at 1-1.5-2-3-4-5-7 steps."""
    from matplotlib.ticker import NullFormatter, NullLocator

    lo, hi = ax.get_ylim()
    decades = range(int(np.floor(np.log10(lo))), int(np.ceil(np.log10(hi))) + 1)
    steps = [m * 10.0**e for e in decades for m in (1, 1.5, 2, 3, 4, 5, 7)]
    ticks = [t for t in steps if lo <= t <= hi]
    if len(ticks) < 2:  # a range narrower than one step: its two ends, to two digits
        ticks = [float(f"{lo:.2g}"), float(f"{hi:.2g}")]
    ax.yaxis.set_minor_locator(NullLocator())
    ax.yaxis.set_minor_formatter(NullFormatter())
    ax.set_yticks(ticks, [f"{t:g}" for t in ticks])
    ax.set_ylim(lo, hi)


def _offsets(n: int, width: float = 0.3) -> list[float]:
    """x offsets that set ``n`` series' error bars side by side instead of over each other."""
    return [0.0] * n if n < 2 else list(np.linspace(-width / 2, width / 2, n))


def _poses_tables(cells: list[dict[str, Any]], summary: dict[str, Any]) -> list[str]:
    """The network-free tables (markdown lines); fills ``summary["poses"]``."""
    rows = _rows(cells)
    levels = list(dict.fromkeys((c["knob"], c["value"]) for c in cells))
    seeds = sorted({c["seed"] for c in cells})
    lines = [f"### Network-free: poses from a perturbed start, true depth "
             f"({len(seeds)} seeds; error in degrees, mean ± std over seeds)", ""]
    for metric, label in (("rotation_deg", "rotation error"),
                          ("direction_deg", "translation-direction error")):
        lines += [f"**{label} (°)**", "",
                  "| level | " + " | ".join(map(_row_label, rows)) + " |",
                  "|---|" + "---|" * len(rows)]
        for lv in levels:
            vals = []
            for row in rows:
                v = [c[metric] for c in cells if (c["knob"], c["value"]) == lv
                     and c["row"] == row]
                vals.append(_mean_std(v) if v else "–")
                summary.setdefault("poses", {}).setdefault(_name(*lv), {})[
                    f"{row}/{metric}"] = [float(np.mean(v)), float(np.std(v))] if v else None
            lines.append(f"| {_name(*lv)} | " + " | ".join(vals) + " |")
        lines.append("")
    return lines


def plot_poses(cells: list[dict[str, Any]], path: Path) -> Path:
    """``study_poses.png``: each row's pose error against each knob, clean data at the left.

    One column per knob, rotation error above and translation-direction error below; each row of
    panels shares its (logarithmic) y axis so that the knobs compare at a glance, and the
    ablation rows' error bars (± std over seeds) sit side by side; a row with the exact depth
    comparison is dashed in its paper row's colour.
    """
    import matplotlib.pyplot as plt

    rows = _rows(cells)
    levels = list(dict.fromkeys((c["knob"], c["value"]) for c in cells))
    seeds = sorted({c["seed"] for c in cells})
    knobs = list(dict.fromkeys(k for k, _ in levels))
    fig, axes = plt.subplots(2, len(knobs), figsize=(3.2 * len(knobs), 6.0), dpi=110,
                             squeeze=False, sharey="row")
    for j, knob in enumerate(knobs):
        xs = [("exposure", 0.0)] + [lv for lv in levels if lv[0] == knob and lv[1] != 0.0]
        xs = list(dict.fromkeys(xs))
        ticks = [str(v) if k == knob else "0 (clean)" for k, v in xs]
        for i, metric in enumerate(("rotation_deg", "direction_deg")):
            ax = axes[i, j]
            for row, dx in zip(rows, _offsets(len(rows)), strict=True):
                m, sd = [], []
                for lv in xs:
                    v = [c[metric] for c in cells if (c["knob"], c["value"]) == lv
                         and c["row"] == row]
                    m.append(np.mean(v) if v else np.nan)
                    sd.append(np.std(v) if v else np.nan)
                ax.errorbar(np.arange(len(xs)) + dx, m, yerr=sd, marker="o", ms=3, capsize=2,
                            lw=1.2, label=_row_label(row), **_row_style(row, rows))
            ax.set_xticks(range(len(xs)), ticks, fontsize=7)
            ax.set_xlim(-0.5, len(xs) - 0.5)
            ax.set_yscale("log")
            ax.grid(alpha=0.3, which="major")
            if i == 0:
                ax.set_title(knob, fontsize=9)
            else:
                ax.set_xlabel(f"{knob} level", fontsize=8)
    axes[0, 0].set_ylabel("rotation error [°]", fontsize=8)
    axes[1, 0].set_ylabel("translation-direction error [°]", fontsize=8)
    for ax in axes[:, 0]:
        _log_ticks(ax)
    # The layout first, then the title and the shared legend in the space it leaves at the top.
    fig.tight_layout(rect=(0, 0, 1, 0.87))
    handles, labels = axes[0, 0].get_legend_handles_labels()
    fig.legend(handles, labels, loc="upper center", ncol=len(rows), fontsize=8,
               bbox_to_anchor=(0.5, 0.955), title="ablation row", title_fontsize=8)
    fig.suptitle(f"Poses from a perturbed start with the true depth (no network): error against "
                 f"each inconsistency knob, mean ± std over {len(seeds)} seeds", fontsize=10)
    fig.savefig(path)
    plt.close(fig)
    return path


_TRIVIAL_KEY = {"abs_rel": ("depth", "abs_rel"), "a1": ("depth", "a1"),
                "ate3": ("pose", "ate3_mean"), "ate5": ("pose", "ate5_mean")}


def _train_tables(cells: list[dict[str, Any]], summary: dict[str, Any]) -> list[str]:
    """The trained networks' table (markdown lines); fills ``summary["train"]``."""
    levels = list(dict.fromkeys((c["knob"], c["value"]) for c in cells))
    rows = list(cells[0]["rows"])
    seeds = sorted({c["seed"] for c in cells})
    lines = [f"### Networks trained by the demo ({len(seeds)} seeds per level, "
             f"mean ± std over seeds)", "",
             "| level | metric | " + " | ".join(rows) + " | constant depth / "
             "straight-ahead motion |", "|---|---|" + "---|" * (len(rows) + 1)]
    for lv in levels:
        sel = [c for c in cells if (c["knob"], c["value"]) == lv]
        for metric in ("abs_rel", "a1", "ate3", "ate5"):
            vals = [_mean_std([c["rows"][r][metric] for c in sel]) for r in rows]
            a, b = _TRIVIAL_KEY[metric]
            triv = _mean_std([_trivial(c, a, b) for c in sel])
            lines.append(f"| {_name(*lv)} | {metric} | " + " | ".join(vals) + f" | {triv} |")
            summary.setdefault("train", {}).setdefault(_name(*lv), {})[metric] = {
                r: [float(np.mean([c["rows"][r][metric] for c in sel])),
                    float(np.std([c["rows"][r][metric] for c in sel]))] for r in rows}
    lines.append("")
    return lines


def plot_train(cells: list[dict[str, Any]], path: Path) -> Path:
    """``study_train.png``: the trained rows' depth abs_rel and 3-frame ATE at each level.

    Each row is drawn with its ± std over seeds (the tick says how many seeds a level has),
    beside the trivial row of the same data (dashed: a constant depth map, constant
    straight-ahead motion), which a row must beat to have learned anything.
    """
    import matplotlib.pyplot as plt

    levels = list(dict.fromkeys((c["knob"], c["value"]) for c in cells))
    rows = list(cells[0]["rows"])
    per_level = [[c for c in cells if (c["knob"], c["value"]) == lv] for lv in levels]
    x = np.arange(len(levels))
    fig, axes = plt.subplots(1, 2, figsize=(8.5, 3.8), dpi=110)
    panels = (("abs_rel", "depth abs_rel ↓ (cap 80 m)", "abs_rel", "constant depth map"),
              ("ate3", "3-frame snippet ATE ↓ (sequence 09)", "ATE [m]",
               "straight-ahead motion"))
    for ax, (metric, title, ylabel, _) in zip(axes, panels, strict=True):
        for r, dx in zip(rows, _offsets(len(rows), 0.15), strict=True):
            m = [np.mean([c["rows"][r][metric] for c in sel]) for sel in per_level]
            sd = [np.std([c["rows"][r][metric] for c in sel]) for sel in per_level]
            ax.errorbar(x + dx, m, yerr=sd, marker="o", capsize=3,
                        label="mask (full objective)" if r == "mask" else r)
        a, b = _TRIVIAL_KEY[metric]
        ax.plot(x, [np.mean([_trivial(c, a, b) for c in sel]) for sel in per_level], "k--",
                label="trivial row: " + " / ".join(p[3] for p in panels))
        ax.set_xticks(x, [f"{_level_label(*lv)}\n{len({c['seed'] for c in sel})} seeds"
                          for lv, sel in zip(levels, per_level, strict=True)], fontsize=7)
        ax.set_xlim(-0.4, len(levels) - 0.6)
        ax.set_title(title, fontsize=9)
        ax.set_ylabel(ylabel, fontsize=8)
        ax.grid(alpha=0.3)
    # The layout first, then one legend for both panels below them and the title above.
    fig.tight_layout(rect=(0, 0.09, 1, 0.93))
    handles, labels = axes[0].get_legend_handles_labels()
    fig.legend(handles, labels, loc="lower center", ncol=len(handles), fontsize=8,
               bbox_to_anchor=(0.5, 0.0))
    fig.suptitle("Networks trained by the demo: mean ± std over seeds", fontsize=10)
    fig.savefig(path)
    plt.close(fig)
    return path


def report(out: Path) -> str:
    """Tables (mean ± std over seeds) and plots of whatever cells exist."""
    import matplotlib

    matplotlib.use("Agg")
    lines: list[str] = []
    summary: dict[str, Any] = {}
    poses_path, train_path = out / "poses.json", out / "train.json"
    if poses_path.exists():
        cells = list(json.loads(poses_path.read_text()).values())
        lines += _poses_tables(cells, summary)
        plot_poses(cells, out / "study_poses.png")
        (out / "study_poses.md").write_text("\n".join(lines[2:]) + "\n")
    n_poses = len(lines)
    if train_path.exists():
        cells = list(json.loads(train_path.read_text()).values())
        lines += _train_tables(cells, summary)
        plot_train(cells, out / "study_train.png")
        (out / "study_train.md").write_text("\n".join(lines[n_poses + 2:]) + "\n")
    text = "\n".join(lines)
    (out / "study.md").write_text(text + "\n")
    (out / "study.json").write_text(json.dumps(summary, indent=1))
    return text


def main(argv: Sequence[str] | None = None) -> None:
    p = make_parser("python -m examples.kitti.study", __doc__ or "")
    p.add_argument("stage", choices=("poses", "train", "report"))
    p.add_argument("--out", default="outputs/study", help="results folder")
    p.add_argument("--seeds", type=int, nargs="+", default=[0, 1, 2],
                   help="data and perturbation seeds")
    p.add_argument("--config", dest="rows", type=_row, nargs="+", default=None, metavar="ROW",
                   help="ablation rows (default: all six for poses, baseline and mask for "
                        "train); poses also takes ROW:projected, the row with its consistency "
                        "terms comparing depths exactly (depth_variant='projected'), e.g. "
                        "mask:projected, reported as 'mask (exact depth)'")
    add_deprecated(p, "--rows", "--config", "rows", nargs="+")
    p.add_argument("--snippets", type=int, default=4, help="snippets per cell (poses)")
    p.add_argument("--pose-steps", type=int, default=200, help="Adam steps per cell (poses)")
    p.add_argument("--steps", type=int, default=None,
                   help="training steps per run (train; default: the demo's)")
    p.add_argument("--levels", type=_level, nargs="+", default=None,
                   help="train: levels as knob=value or 'default' (the demo's data); "
                        "default: exposure=0.0 default exposure=0.5")
    a = p.parse_args(argv)
    out = Path(a.out)
    out.mkdir(parents=True, exist_ok=True)
    from geomloss.objective import ABLATIONS

    if a.stage == "poses":
        run_poses(out, a.seeds, a.rows or list(ABLATIONS), a.snippets, steps=a.pose_steps)
    elif a.stage == "train":
        if any(":" in r for r in a.rows or ()):
            p.error("train: --config takes the ablation rows only (the demo's own "
                    "--depth-variant sets the depth comparison)")
        run_train(out, a.seeds, a.rows or ["baseline", "mask"], a.steps,
                  a.levels or TRAIN_LEVELS)
    print(report(out))


if __name__ == "__main__":
    os.environ.setdefault("OMP_NUM_THREADS", "1")
    main(sys.argv[1:])
