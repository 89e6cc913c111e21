"""Prepare KITTI (raw or odometry) for training: resized frames, scaled intrinsics, SIFT matches.

Run once per data set::

    python -m examples.kitti.prepare --raw DIR [--split FILE] --out DUMP
    python -m examples.kitti.prepare --odometry DIR --sequences 09 10 --out DUMP

Every frame used by a snippet is resized once to the training resolution (default 128x416,
``cv2.INTER_AREA``); each 3-frame snippet (k-1, k, k+1; target = k) gets three-view-confirmed SIFT
matches (:mod:`examples.kitti.matches`). The dump's layout is :mod:`examples.kitti.dump` (and
docs/kitti_prepare.md); the ground truth a dump may hold (``--synthetic-gt``, ``--velodyne-gt``)
is exported by :mod:`examples.kitti.dump`, the match report (``--report``) is
:func:`examples.kitti.matches.match_report`.

``matches[0]`` pairs the target with the previous frame, ``matches[1]`` with the next frame, rows
``(x_t, y_t, x_s, y_s)`` in training-resolution pixels (centres at integers). A re-run skips every
frame and match file that already exists (files are written to a temporary name and renamed, so an
interrupted run never leaves a truncated file) and rewrites ``snippets.txt`` and ``meta.json``.

A re-run with other settings than ``settings.json`` records is refused with a message naming
them (a new ``--size`` invalidates the frames and matches, new match settings the matches, another
GT kind the GT files); ``--rebuild`` deletes what they invalidate and recomputes it. The static
thresholds only select snippets and may change. A snippet is three consecutive frames: a frame
missing inside a drive ends the snippets before it (``0004, 0006`` are never paired), and each
folder with missing frames is reported (a warning line, and ``gaps`` in ``meta.json``).
"""

from __future__ import annotations

import argparse
import json
import os
import shutil
import sys
import time
import warnings
from collections.abc import Callable, Iterable, Sequence
from dataclasses import asdict, dataclass
from pathlib import Path

import cv2
import numpy as np

from examples.kitti import formats as F
from examples.kitti.cli import add_common_flags, add_deprecated, make_parser
from examples.kitti.dump import (
    SETTINGS_FILE,
    Dump,
    copy_synthetic_gt,
    drive_name,
    run_jobs,
    write_json,
    write_npz,
    write_png,
    write_text,
    write_velodyne_gt,
)
from examples.kitti.errors import UserError, reported
from examples.kitti.matches import (
    STAGES,
    Features,
    MatchConfig,
    detect,
    match_report,
    snippet_matches,
)

__all__ = [
    "EIGEN_TEST_DRIVES",
    "Snippet",
    "raw_snippets",
    "odometry_snippets",
    "scale_intrinsics_np",
    "prepare",
    "match_report",
    "copy_synthetic_gt",
    "write_velodyne_gt",
    "check_settings",
    "GapWarning",
    "build_parser",
    "main",
]

# The 28 drives of the Eigen test split (the drives of eigen_test_files.txt; SfMLearner ships them
# as test_scenes_eigen.txt). Training on any frame of these drives leaks test scenes. Checked
# drive by drive against the 697 lines of monodepth2's splits/eigen/test_files.txt.
EIGEN_TEST_DRIVES: tuple[str, ...] = tuple(
    [f"2011_09_26_drive_{d:04d}" for d in (2, 9, 13, 20, 23, 27, 29, 36, 46, 48, 52, 56, 59, 64,
                                            84, 86, 93, 96, 101, 106, 117)]
    + ["2011_09_28_drive_0002", "2011_09_29_drive_0071", "2011_09_30_drive_0016",
       "2011_09_30_drive_0018", "2011_09_30_drive_0027", "2011_10_03_drive_0027",
       "2011_10_03_drive_0047"]
)


@dataclass(frozen=True)
class Snippet:
    """One 3-frame snippet: output sequence name, frame stems and source image paths."""

    seq: str
    frames: tuple[str, str, str]  # (prev, target, next) stems
    paths: tuple[str, str, str]  # source images at full resolution
    calib: str  # calibration file (raw: calib_cam_to_cam.txt; odometry: calib.txt)
    cam: str  # "02"/"03" (raw) or "2"/"3" (odometry)


def drives_in_split(path: str | os.PathLike) -> set[str]:
    """The drive names (``<date>_drive_XXXX``) that an Eigen-format split file mentions."""
    return {drive_name(e.folder) for e in F.read_split(path)}


# ----------------------------------------------------------------------------- intrinsics / calib


def scale_intrinsics_np(K: np.ndarray, sx: float, sy: float) -> np.ndarray:
    """Intrinsics of an image resized by ``(sx, sy)`` with pixel centres at integers.

    A resize maps the continuous coordinate ``x + 0.5`` (pixel edges at integers) to
    ``sx (x + 0.5)``, so ``x' = sx (x + 0.5) - 0.5``: ``f' = s f`` and ``c' = s (c + 0.5) - 0.5``.
    This is :func:`geomloss.pinhole.scale_intrinsics` on a NumPy array.

    Example:
        >>> K = np.array([[700.0, 0, 620.5], [0, 700.0, 187.0], [0, 0, 1]])
        >>> scale_intrinsics_np(K, 0.5, 0.5)[0].round(3).tolist()
        [350.0, 0.0, 310.0]
    """
    # Imported here: the worker processes import this module and never need torch.
    import torch

    from geomloss.pinhole import scale_intrinsics

    K64 = torch.as_tensor(np.asarray(K, np.float64))
    return scale_intrinsics(K64, float(sx), float(sy)).numpy()


def camera_matrix(calib: str, cam: str, size: tuple[int, int] | None = None) -> np.ndarray:
    """Left 3x3 block of the rectified projection matrix of camera ``cam`` (full resolution).

    ``calib`` is a raw ``calib_cam_to_cam.txt`` (``P_rect_0X``) or an odometry ``calib.txt``
    (``PX``), read with :mod:`examples.kitti.formats` (which checks the values); with the
    images' ``size`` (W, H) the principal point is checked to lie inside them (an odometry
    calibration holds no image size of its own).
    """
    if Path(calib).name == "calib_cam_to_cam.txt":
        c = F.read_calib_cam_to_cam(calib)
        K, line, key = c.intrinsics(int(cam)), None, f"P_rect_{cam}"
    else:
        o = F.read_odometry_calib(calib)
        key = f"P{int(cam)}"
        K, line = o.P[int(cam)][:, :3].copy(), o.lines.get(key)
    if size is not None:
        if line is None:
            line = F.read_calib_file(calib)[1].get(key)
        F.check_camera_matrix(K, calib, line, key, size)
    return K


# ----------------------------------------------------------------------------- snippet lists


class GapWarning(UserWarning):
    """Frames missing inside a drive: the snippets that would bridge the gap are left out."""


def _neighbours(stems: Sequence[str], targets: Iterable[str] | None, where: str = "",
                report: Callable[[str], None] | None = None) -> list[tuple[str, str, str]]:
    """(prev, target, next) for each target whose frames ``target - 1`` and ``target + 1`` exist.

    Frame names are numbers (``0000000005``): a snippet is three *consecutive* frames, so a
    frame missing inside a drive ends the snippets before it and starts those after it instead
    of being bridged (``0004, 0006`` is never a pair). Missing frames are reported, one message
    per folder (``where``), to ``report`` (default: a :class:`GapWarning`). Names that are not
    numbers pair with their neighbours in sorted order.
    """
    index = {s: i for i, s in enumerate(stems)}
    wanted = stems[1:-1] if targets is None else targets
    numeric = bool(stems) and all(s.isdigit() for s in stems)
    out = []
    for t in wanted:
        i = index.get(t)
        if i is None or i == 0 or i == len(stems) - 1:
            continue
        trip = (stems[i - 1], t, stems[i + 1])
        if numeric and not (int(trip[0]) == int(t) - 1 and int(trip[2]) == int(t) + 1):
            continue
        out.append(trip)
    if numeric:
        have = sorted(int(s) for s in stems)
        missing = sorted(set(range(have[0], have[-1] + 1)) - set(have))
        if missing:
            width = len(stems[0])
            shown = ", ".join(f"{m:0{width}d}" for m in missing[:5])
            more = f" and {len(missing) - 5} more" if len(missing) > 5 else ""
            msg = (f"{where}: {len(missing)} frame(s) missing inside the drive ({shown}{more}); "
                   "no snippet bridges them")
            if report is None:
                warnings.warn(msg, GapWarning, stacklevel=3)
            else:
                report(msg)
    return out


def raw_snippets(
    root: str | os.PathLike,
    split: str | os.PathLike | None = None,
    *,
    cams: Sequence[str] = ("02",),
    exclude: Iterable[str] = (),
    report: Callable[[str], None] | None = None,
) -> list[Snippet]:
    """Snippets of a KITTI raw root: of the split's target frames, or of every frame if ``None``.

    Args:
        root: the raw root holding ``<date>/<date>_drive_XXXX_sync/image_0X/data/*.png``.
        split: Eigen-format split file (``<date>/<drive> <frame> l|r``); ``l`` is camera 02,
            ``r`` camera 03. Without a split all frames of all drives and ``cams`` are used.
        cams: cameras used without a split.
        exclude: drive names (``<date>_drive_XXXX``) to leave out.
        report: receives a message for each image folder with frames missing inside the drive
            (default: a :class:`GapWarning`).

    Returns:
        Snippets of three consecutive frames (the first and last frames of a drive, and the
        frames next to a missing one, are never targets).
    """
    root = Path(root)
    excluded = {drive_name(d) for d in exclude}
    wanted: dict[tuple[str, str], list[str]] = {}
    if split is not None:
        for e in F.read_split(split):
            wanted.setdefault((e.folder, f"{e.camera:02d}"), []).append(f"{e.frame:010d}")
    else:
        for date in sorted(p for p in root.iterdir() if p.is_dir()):
            for drive in sorted(p for p in date.glob("*_drive_*_sync") if p.is_dir()):
                for cam in cams:
                    wanted[(f"{date.name}/{drive.name}", cam)] = None  # type: ignore[assignment]
    out: list[Snippet] = []
    for (rel, cam), targets in wanted.items():
        if drive_name(rel) in excluded:
            continue
        img_dir = root / rel / f"image_{cam}" / "data"
        if not img_dir.is_dir():
            raise FileNotFoundError(f"image folder {img_dir} does not exist")
        stems = sorted(p.stem for p in img_dir.glob("*.png"))
        calib = str(root / rel.split("/")[0] / "calib_cam_to_cam.txt")
        seq = f"{Path(rel).name}_{cam}"
        for trip in _neighbours(stems, targets, str(img_dir), report):
            paths = tuple(str(img_dir / f"{s}.png") for s in trip)
            out.append(Snippet(seq, trip, paths, calib, cam))  # type: ignore[arg-type]
    return out


def odometry_snippets(
    root: str | os.PathLike, sequences: Sequence[str], *, cam: str = "2",
    report: Callable[[str], None] | None = None,
) -> list[Snippet]:
    """Snippets of every frame (but the first and last) of KITTI odometry sequences; frames
    missing inside a sequence end snippets and are reported (``report``, as
    :func:`raw_snippets`)."""
    root = Path(root)
    out: list[Snippet] = []
    for s in sequences:
        seq_dir = root / "sequences" / f"{int(s):02d}"
        img_dir = seq_dir / f"image_{cam}"
        if not img_dir.is_dir():
            raise FileNotFoundError(f"image folder {img_dir} does not exist")
        stems = sorted(p.stem for p in img_dir.glob("*.png"))
        for trip in _neighbours(stems, None, str(img_dir), report):
            paths = tuple(str(img_dir / f"{t}.png") for t in trip)
            out.append(Snippet(f"sequence_{int(s):02d}_{cam}", trip, paths,  # type: ignore[arg-type]
                               str(seq_dir / "calib.txt"), cam))
    return out


def _odometry_poses(root: Path, seq: str) -> np.ndarray | None:
    """``poses/XX.txt`` as (F, 4, 4) camera-to-world, or None when absent."""
    path = root / "poses" / f"{int(seq):02d}.txt"
    return F.read_odometry_poses(path) if path.is_file() else None


# ----------------------------------------------------------------------------- workers


def _resize_job(job: tuple[str, str, int, int]) -> tuple[str, bool]:
    src, dst, h, w = job
    if os.path.exists(dst):
        return dst, False
    img = cv2.imread(src, cv2.IMREAD_COLOR)
    if img is None:
        raise FileNotFoundError(f"image {src} is missing or unreadable")
    # INTER_AREA averages over each output pixel's footprint: no aliasing of the fine textures
    # SIFT would otherwise detect as spurious high-frequency keypoints.
    small = cv2.resize(img, (w, h), interpolation=cv2.INTER_AREA)
    write_png(dst, small)
    return dst, True


def _mean_flow(a: np.ndarray, b: np.ndarray) -> float:
    """Mean magnitude of the dense Farneback optical flow from grey ``a`` to ``b`` (pixels)."""
    flow = cv2.calcOpticalFlowFarneback(a, b, None, 0.5, 3, 15, 3, 5, 1.2, 0)
    return float(np.linalg.norm(flow, axis=2).mean())


# Per-process cache of the last frames' SIFT features: consecutive snippets of a video share two
# of their three frames, and jobs reach a worker in contiguous chunks, so each frame is detected
# about once instead of three times. Bounded and keyed by path, file version and parameters (a
# frame rebuilt at another size in the same process is another file); never shared.
_FEATURES: dict[tuple[str, int, int, float, int], Features] = {}


def _cached_features(path: str, img: np.ndarray, config: MatchConfig) -> Features:
    st = os.stat(path)
    key = (path, st.st_mtime_ns, st.st_ino, config.contrast_threshold, config.max_keypoints)
    if key not in _FEATURES:
        if len(_FEATURES) >= 6:
            _FEATURES.pop(next(iter(_FEATURES)))
        _FEATURES[key] = detect(img, config)
    return _FEATURES[key]


def _match_job(job: tuple[str, str, tuple[str, str, str], dict, bool]) -> tuple[str, bool]:
    root, seq, frames, cfg, keep_stages = job
    d = Dump(root)
    out = d.matches(seq, frames[1])
    if out.exists():
        return str(out), False
    config = MatchConfig(**cfg)
    imgs, feats = [], []
    for f in frames:
        path = str(d.image(seq, f))
        img = cv2.imread(path, cv2.IMREAD_GRAYSCALE)
        if img is None:
            raise FileNotFoundError(f"resized frame {path} is missing")
        imgs.append(img)
        feats.append(_cached_features(path, img, config))
    res = snippet_matches(*feats, config, diagnostics=True, shape=imgs[0].shape)
    counts = np.array([[len(st[k]) for k in STAGES] for st in res.stages], np.int64)
    extra = {}
    if keep_stages:  # every stage's rows, for match_report (a few kB per snippet)
        extra = {f"{k}_{p}": st[k] for p, st in enumerate(res.stages) for k in STAGES}
    flow = np.array([_mean_flow(imgs[1], imgs[0]), _mean_flow(imgs[1], imgs[2])], np.float32)
    write_npz(out, matches=res.matches, valid=res.valid,
              num_keypoints=np.array(res.num_keypoints, np.int64),
              stage_counts=counts, flow=flow, **extra)
    return str(out), True


# ----------------------------------------------------------------------------- driver


def _speed(s: Snippet, threshold: float) -> float:
    """Ground speed (m/s) of a raw target frame from its oxts packet; ``inf`` when not asked."""
    if threshold <= 0 or Path(s.calib).name != "calib_cam_to_cam.txt":
        return float("inf")
    packet = F.read_oxts(Path(s.paths[1]).parents[2] / "oxts" / "data" / f"{s.frames[1]}.txt")
    return float(np.hypot(packet.vf, packet.vl))


# ----------------------------------------------------------------------------- settings

def _recorded_settings(out: Path) -> dict | None:
    """What the dump was prepared with: ``settings.json`` (written before any work), or for a
    dump of an older version the ``height``/``width``/``match_config`` of its ``meta.json``."""
    path = Dump(out).settings
    if path.is_file():
        try:
            return json.loads(path.read_text())
        except ValueError as e:
            raise UserError(f"{path}: not a settings file ({e})") from None
    meta = Dump(out).meta
    if meta.is_file():
        try:
            m = json.loads(meta.read_text())
            return {"size": [m["height"], m["width"]], "match_config": m["match_config"],
                    "diagnostics": None, "gt": None}
        except (ValueError, KeyError, TypeError) as e:
            raise UserError(f"{meta}: cannot read the dump's settings ({e})") from None
    return None


def _holds_data(out: Path) -> bool:
    d = Dump(out)
    return any(d.cam(s.name).exists() or any(s.glob("*.png")) for s in d.sequences())


def _describe(settings: dict, key: str, other: dict) -> str:
    """One changed setting as the user gives it; of the match settings only those that differ."""
    v = settings.get(key)
    if key == "size":
        return f"size {v[0]}x{v[1]}" if v else "size unknown"
    if key == "match_config":
        o = other.get(key) or {}
        return ", ".join(f"{k}={x}" for k, x in sorted((v or {}).items()) if o.get(k) != x)
    return f"{key} {v}"


def check_settings(out: str | os.PathLike, settings: dict, rebuild: bool = False) -> dict:
    """Compare a dump's recorded settings with a new run's; refuse, or remove what is invalid.

    ``settings``: ``size`` [H, W], ``match_config`` (a :class:`MatchConfig` as a dict),
    ``diagnostics`` (bool) and ``gt`` (what writes ``<seq>/gt``: ``None``, ``"synthetic"``,
    ``"velodyne:<duplicates>"``). A changed size invalidates the frames, ``cam.txt`` and the
    matches; changed match settings, or ``diagnostics`` asked of a dump prepared without, the
    matches; another ``gt`` the GT files. The static-frame thresholds only select snippets and
    may change freely. Without ``rebuild`` a change is a :class:`UserError` naming the settings;
    with it the invalid files are deleted (and recomputed by the run). Returns the settings to
    record.
    """
    out = Path(out)
    new = json.loads(json.dumps(settings))   # tuples as lists, as read back
    old = _recorded_settings(out)
    if old is None:
        if _holds_data(out) and not rebuild:
            raise UserError(f"{out}: holds prepared files but no record of their settings "
                            f"({SETTINGS_FILE} or meta.json); use another --out, or --rebuild "
                            "to recompute them")
        old = {"size": None, "match_config": None, "diagnostics": None, "gt": None}
        invalid = {"frames", "matches", "gt"} if _holds_data(out) else set()
        changed: list[str] = []
    else:
        invalid, changed = set(), []
        if old.get("size") != new["size"]:
            invalid |= {"frames", "matches"}
            changed.append("size")
        if old.get("match_config") != new["match_config"]:
            invalid.add("matches")
            changed.append("match_config")
        if new.get("diagnostics") and old.get("diagnostics") is False:
            invalid.add("matches")
            changed.append("diagnostics")
        if new.get("gt") is not None and old.get("gt") not in (None, new["gt"]):
            invalid.add("gt")
            changed.append("gt")
    if changed and not rebuild:
        was = "; ".join(_describe(old, k, new) for k in changed)
        now = "; ".join(_describe(new, k, old) for k in changed)
        raise UserError(f"{out}: prepared with {was}; this run asks {now}, which invalidates its "
                        f"{' and '.join(sorted(invalid))}: use another --out, or --rebuild to "
                        "recompute them")
    if invalid:
        _remove(Dump(out), invalid, old.get("gt") == "synthetic")
    record = dict(new)
    if record.get("gt") is None and "gt" not in invalid:
        record["gt"] = old.get("gt")   # GT files of an earlier run stay valid
    return record


def _remove(d: Dump, invalid: set[str], synthetic_gt: bool) -> None:
    """Delete the files a settings change invalidates: ``frames`` (and ``cam.txt``),
    ``matches``, ``gt`` (with ``synthetic_gt`` the ``poses.txt`` that came with it)."""
    for seq in (s.name for s in d.sequences()):
        if "frames" in invalid:
            for f in [*d.seq(seq).glob("*.png"), d.cam(seq)]:
                f.unlink(missing_ok=True)
        if "matches" in invalid:
            shutil.rmtree(d.matches_dir(seq), ignore_errors=True)
        if "gt" in invalid:
            shutil.rmtree(d.gt_dir(seq), ignore_errors=True)
            if synthetic_gt:
                d.poses_file(seq).unlink(missing_ok=True)


def prepare(
    snippets: Sequence[Snippet],
    out: str | os.PathLike,
    *,
    height: int = 128,
    width: int = 416,
    config: MatchConfig | None = None,
    workers: int = 1,
    static_threshold: float = 0.0,
    static_speed: float = 0.0,
    odometry_root: str | os.PathLike | None = None,
    diagnostics: bool = False,
    quiet: bool = False,
    rebuild: bool = False,
    gt: str | None = None,
) -> dict:
    """Write the dump for ``snippets`` under ``out`` (layout in the module docstring).

    Args:
        snippets: from :func:`raw_snippets` or :func:`odometry_snippets`.
        out: dump directory (created).
        height, width: training resolution.
        config: match parameters (``max_matches`` = N of the stored arrays).
        workers: processes; ``<= 1`` runs in this process.
        static_threshold: drop snippets whose mean optical flow (training-resolution pixels,
            target to either neighbour) is below this (SfMLearner's static-frame removal);
            ``0`` keeps every snippet. The flow is stored in every match file, so changing the
            threshold needs only a re-run, which recomputes nothing.
        static_speed: (raw only) drop snippets whose target frame's oxts ground speed
            ``hypot(vf, vl)`` is below this (m/s); ``0`` keeps every snippet.
        odometry_root: the odometry root, to copy ``poses/XX.txt`` into ``<seq>/poses.txt``.
        diagnostics: also store every stage's matches (``<stage>_<pair>`` arrays, stages
            ``ratio``, ``ransac``, ``confirmed``, ``selected``) in the match files.
        quiet: no progress bars.
        rebuild: recompute what changed settings invalidate instead of refusing (see
            :func:`check_settings`; the settings are recorded in ``settings.json``).
        gt: what will write ``<seq>/gt`` after this call (``"synthetic"``,
            ``"velodyne:<duplicates>"``) or None, for the same check.

    Returns:
        The summary written to ``meta.json`` (counts, skipped files, timings in seconds).

    Raises:
        UserError: the dump was prepared with other settings (size, match settings,
            diagnostics, GT) and ``rebuild`` is off.
    """
    config = config or MatchConfig()
    out = Path(out)
    cfg = asdict(config)
    record = check_settings(out, {"size": [height, width], "match_config": cfg,
                                  "diagnostics": diagnostics, "gt": gt}, rebuild)
    out.mkdir(parents=True, exist_ok=True)
    write_json(Dump(out).settings, record)   # before any work: a killed run is still judged
    timings: dict[str, float] = {}

    d = Dump(out)
    t0 = time.perf_counter()
    _write_cameras(d, snippets, height, width, odometry_root)
    timings["list"] = time.perf_counter() - t0

    t0 = time.perf_counter()
    frames = {(s.seq, stem): path for s in snippets
              for stem, path in zip(s.frames, s.paths, strict=True)}
    jobs = [(p, str(d.image(seq, stem)), height, width) for (seq, stem), p in frames.items()]
    # Existing outputs are skipped here already, so a complete re-run starts no process at all.
    todo = [j for j in jobs if not os.path.exists(j[1])]
    resized = sum(r[1] for r in run_jobs(_resize_job, todo, workers, "resize", quiet))
    timings["resize"] = time.perf_counter() - t0

    t0 = time.perf_counter()
    todo_m = [(str(out), s.seq, s.frames, cfg, diagnostics) for s in snippets
              if not d.matches(s.seq, s.frames[1]).exists()]
    matched = sum(r[1] for r in run_jobs(_match_job, todo_m, workers, "matches", quiet))
    timings["matches"] = time.perf_counter() - t0

    t0 = time.perf_counter()
    kept, counts = _index(d, snippets, config.max_matches, static_threshold, static_speed)
    timings["index"] = time.perf_counter() - t0

    c = np.array(counts).reshape(-1, 2)
    summary = {
        "height": height,
        "width": width,
        "match_config": cfg,
        "static_threshold": static_threshold,
        "static_speed": static_speed,
        "snippets": len(kept),
        "static_removed": len(snippets) - len(kept),
        "frames_resized": resized,
        "frames_skipped": len(jobs) - resized,
        "matches_computed": matched,
        "matches_skipped": len(snippets) - matched,
        "matches_per_pair_mean": c.mean(0).tolist() if len(c) else [0.0, 0.0],
        "matches_per_pair_min": c.min(0).tolist() if len(c) else [0, 0],
        "timings_s": timings,
    }
    write_json(d.meta, summary)
    return summary


def _write_cameras(d: Dump, snippets: Sequence[Snippet], height: int, width: int,
                   odometry_root: str | os.PathLike | None) -> None:
    """Each sequence's folders, ``cam.txt`` (K at the training resolution) and, for odometry,
    ``poses.txt`` (a copy of ``poses/XX.txt``); existing files are kept."""
    seqs: dict[str, Snippet] = {}
    for s in snippets:
        seqs.setdefault(s.seq, s)
    for seq, s in seqs.items():
        d.matches_dir(seq).mkdir(parents=True, exist_ok=True)
        cam_file = d.cam(seq)
        if not cam_file.exists():
            first = cv2.imread(s.paths[1], cv2.IMREAD_UNCHANGED)
            if first is None:
                raise FileNotFoundError(f"image {s.paths[1]} is missing or unreadable")
            h0, w0 = first.shape[:2]
            K = scale_intrinsics_np(camera_matrix(s.calib, s.cam, (w0, h0)), width / w0,
                                    height / h0)
            np.savetxt(cam_file, K, fmt="%.8f")
        if odometry_root is not None:
            poses = _odometry_poses(Path(odometry_root), seq.split("_")[1])
            if poses is not None and not d.poses_file(seq).exists():
                F.write_dump_poses(d.poses_file(seq), [f"{i:06d}" for i in range(len(poses))],
                                   poses, precision=9)


def _index(d: Dump, snippets: Sequence[Snippet], max_matches: int, static_threshold: float,
           static_speed: float) -> tuple[list[str], list[np.ndarray]]:
    """Write ``snippets.txt``: the snippets that are not static, sorted; returns their lines
    and their valid-match counts ``(2,)`` per pair."""
    kept, counts = [], []
    for s in snippets:
        with np.load(d.matches(s.seq, s.frames[1])) as z:
            flow = z["flow"]
            if z["valid"].shape[1] != max_matches:
                raise ValueError(
                    f"{d.seq(s.seq)}: stored matches have N={z['valid'].shape[1]}, expected "
                    f"{max_matches}; use a new --out for a different --matches"
                )
            n_valid = z["valid"].sum(1)
        if float(flow.min()) < static_threshold or _speed(s, static_speed) < static_speed:
            continue
        kept.append(f"{s.seq} {' '.join(s.frames)}")
        counts.append(n_valid)
    kept.sort()
    write_text(d.snippets, "".join(k + "\n" for k in kept))
    return kept, counts


def main(argv: Sequence[str] | None = None) -> dict:
    """The command; a user error (a malformed or missing file, a bad argument, a dump prepared
    with other settings) is one line, ``error: <file>:<line>: <what>``, with exit code 2;
    ``--debug`` shows the traceback."""
    argv = sys.argv[1:] if argv is None else list(argv)
    with reported("--debug" in argv):
        return _main(argv)


def build_parser() -> argparse.ArgumentParser:
    """The command line of ``python -m examples.kitti.prepare``."""
    p = make_parser("python -m examples.kitti.prepare", __doc__)
    src = p.add_mutually_exclusive_group(required=True)
    src.add_argument("--raw", help="KITTI raw root (<date>/<date>_drive_XXXX_sync/...)")
    src.add_argument("--odometry", help="KITTI odometry root (sequences/XX/image_2, poses/)")
    p.add_argument("--out", required=True, help="dump directory")
    p.add_argument("--split",
                   help="Eigen-format split of target frames (raw; default: all frames)")
    p.add_argument("--sequences", nargs="+", default=["09", "10"],
                   help="odometry sequences to prepare")
    p.add_argument("--cams", nargs="+", default=["02"], help="raw cameras used without --split")
    p.add_argument("--exclude", action="append", default=[], metavar="SPLIT",
                   help="split file whose drives are left out (repeatable), e.g. Eigen test files")
    p.add_argument("--eigen-exclude", action=argparse.BooleanOptionalAction, default=None,
                   help="leave out the 28 Eigen test drives (default: on without --split)")
    p.add_argument("--size", type=int, nargs=2, default=[128, 416], metavar=("H", "W"),
                   help="training resolution")
    p.add_argument("--workers", type=int, default=max(1, (os.cpu_count() or 2) - 1),
                   help="worker processes (1: in this process)")
    p.add_argument("--rebuild", action="store_true",
                   help="recompute what changed settings invalidate (frames and matches for "
                        "--size, matches for the match settings) instead of refusing")
    m = p.add_argument_group("matches (examples.kitti.matches.MatchConfig)")
    m.add_argument("--matches", type=int, default=100, help="matches per pair (N)")
    m.add_argument("--ratio", type=float, default=MatchConfig.ratio,
                   help="Lowe's ratio-test threshold")
    m.add_argument("--ransac", default=MatchConfig.ransac,
                   help="RANSAC variant of the fundamental-matrix fit (ransac, magsac, ...)")
    m.add_argument("--ransac-threshold", type=float, default=MatchConfig.ransac_threshold,
                   help="RANSAC inlier distance to the epipolar line (px)")
    m.add_argument("--tol", type=float, default=MatchConfig.tol,
                   help="three-view confirmation tolerance (px)")
    m.add_argument("--diagnostics", action="store_true",
                   help="store every stage's matches in the match files (for --report)")
    m.add_argument("--report", action="store_true",
                   help="judge the matches with the dump's GT and print it (implies "
                        "--diagnostics; writes report.json)")
    f = p.add_argument_group("static frames (only select snippets: change them freely)")
    f.add_argument("--static-threshold", type=float, default=0.0,
                   help="drop snippets with mean optical flow below this (px); 0 keeps all")
    f.add_argument("--static-speed", type=float, default=0.0,
                   help="(raw) drop snippets whose oxts ground speed is below this (m/s)")
    g = p.add_argument_group("ground truth")
    g.add_argument("--synthetic-gt", metavar="GT_DIR",
                   help="the synthetic generator's gt/ directory: copy poses, GT depth and "
                        "moving masks into the dump (raw layout)")
    g.add_argument("--velodyne-gt", action="store_true",
                   help="store the velodyne GT depth of each raw target (evaluation dumps)")
    g.add_argument("--gt-duplicates", default="monodepth2", choices=F.DUPLICATES,
                   help="--velodyne-gt, pixels hit by several points: monodepth2's rule bit for "
                        "bit or the true per-pixel minimum")
    add_common_flags(p)
    add_deprecated(p, "--quiet", "--no-progress", "no_progress")
    add_deprecated(p, "--height", "--size H W", "old_height", nargs=None, type=int)
    add_deprecated(p, "--width", "--size H W", "old_width", nargs=None, type=int)
    return p


def _main(argv: Sequence[str]) -> dict:
    p = build_parser()
    a = p.parse_args(argv)
    if a.velodyne_gt and not a.raw:
        p.error("--velodyne-gt needs --raw")
    if a.synthetic_gt and a.velodyne_gt:
        p.error("--synthetic-gt and --velodyne-gt both write <seq>/gt/; choose one")
    config = MatchConfig(max_matches=a.matches, ratio=a.ratio, ransac=a.ransac,
                         ransac_threshold=a.ransac_threshold, tol=a.tol)
    gaps: list[str] = []
    if a.raw:
        exclude: set[str] = set()
        for f in a.exclude:
            exclude |= drives_in_split(f)
        if a.eigen_exclude or (a.eigen_exclude is None and a.split is None):
            exclude |= set(EIGEN_TEST_DRIVES)
        snippets = raw_snippets(a.raw, a.split, cams=a.cams, exclude=exclude, report=gaps.append)
        odo = None
    else:
        snippets = odometry_snippets(a.odometry, a.sequences, report=gaps.append)
        odo = a.odometry
    for msg in gaps:
        print(f"warning: {msg}", file=sys.stderr)
    if not snippets:
        p.error("no snippet found (check --raw/--odometry, --split and the exclusions)")
    gt = ("synthetic" if a.synthetic_gt else
          f"velodyne:{a.gt_duplicates}" if a.velodyne_gt else None)
    height, width = getattr(a, "old_height", a.size[0]), getattr(a, "old_width", a.size[1])
    summary = prepare(snippets, a.out, height=height, width=width, config=config,
                      workers=a.workers, static_threshold=a.static_threshold,
                      static_speed=a.static_speed,
                      odometry_root=odo, diagnostics=a.diagnostics or a.report,
                      quiet=a.no_progress, rebuild=a.rebuild, gt=gt)
    summary["gaps"] = gaps
    t = summary["timings_s"]
    print(
        f"{summary['snippets']} snippets ({summary['static_removed']} static removed) in {a.out}; "
        f"frames resized {summary['frames_resized']} (skipped {summary['frames_skipped']}), "
        f"matches computed {summary['matches_computed']} (skipped {summary['matches_skipped']}); "
        f"matches/pair mean "
        f"{' / '.join(f'{m:.1f}' for m in summary['matches_per_pair_mean'])} min "
        f"{summary['matches_per_pair_min']}; time resize {t['resize']:.1f}s "
        f"matches {t['matches']:.1f}s"
        + (f"; {len(gaps)} folder(s) with missing frames" if gaps else "")
    )
    if a.velodyne_gt:
        t0 = time.perf_counter()
        write_velodyne_gt(a.out, a.raw, snippets, a.workers, a.no_progress, a.gt_duplicates)
        summary["timings_s"]["velodyne_gt"] = time.perf_counter() - t0
    if a.synthetic_gt:
        t0 = time.perf_counter()
        copy_synthetic_gt(a.out, a.synthetic_gt, snippets)
        summary["timings_s"]["synthetic_gt"] = time.perf_counter() - t0
    if a.report:
        t0 = time.perf_counter()
        report = match_report(a.out)
        summary["report"] = report
        summary["timings_s"]["report"] = time.perf_counter() - t0
        print(f"match report on {report['snippets']} snippets ({time.perf_counter() - t0:.1f}s):")
        for k in STAGES:
            if k in report:
                print(f"  {k:9s} " + " ".join(f"{n}={v:.4g}" for n, v in report[k].items()))
        write_json(Dump(a.out).report, report)
    write_json(Dump(a.out).meta, summary)
    return summary


if __name__ == "__main__":
    main()
