"""The prepared dump's layout: where every file of a dump lives, and how it is written.

:mod:`examples.kitti.prepare` writes a dump, :mod:`examples.kitti.dataset` reads it for training
and the match report judges it; all of them find its files here, so the layout is spelt once
(docs: Preparation and matches)::

    DUMP/
      settings.json                  what the files were made with (written before any work)
      meta.json                      resolution, match parameters, counts, timings of the last run
      snippets.txt                   one snippet a line: "<seq> <prev> <target> <next>"
      report.json                    (prepare --report) per-stage match statistics
      <seq>/                         raw: <date>_drive_XXXX_sync_02 (camera 02/03);
                                     odometry: sequence_XX_2
        cam.txt                      K (3x3, training resolution), three rows of three numbers
        <frame>.png                  resized frame (original file stem)
        matches/<target>.npz         the snippet's matches (docs: the match file)
        poses.txt                    "<frame> <12 numbers>": camera-to-world, row-major 3x4
        gt/<target>.npz              depth (H0, W0) float32, 0 = none [, moving (H0, W0) bool]

Every write goes to a temporary name and is renamed (``os.replace`` is atomic on one file
system), so a reader, or a re-run after a kill, never sees half a file. It also holds the GT
export into a dump (the velodyne depth of raw targets, the synthetic generator's truth) and the
process pool the writers share.
"""

from __future__ import annotations

import json
import os
import sys
from collections.abc import Callable, Sequence
from multiprocessing import get_context
from pathlib import Path
from typing import Any, Protocol, TypeVar

import numpy as np

from examples.kitti.formats import (
    drive_name,
    read_dump_poses,
    velodyne_depth_map,
    write_dump_poses,
)

__all__ = [
    "Dump",
    "Frames",
    "drive_name",
    "read_snippets",
    "write_text",
    "write_json",
    "write_npz",
    "write_png",
    "run_jobs",
    "write_velodyne_gt",
    "copy_synthetic_gt",
]

SETTINGS_FILE = "settings.json"
META_FILE = "meta.json"
SNIPPETS_FILE = "snippets.txt"
REPORT_FILE = "report.json"

#: One snippet: its sequence folder and (previous, target, next) frame stems.
Frames = tuple[str, str, str]


class Dump:
    """The paths of one dump (nothing is read or written by constructing it).

    Example:
        >>> d = Dump("/data/dump")
        >>> d.matches("seq", "0005").as_posix(), d.image("seq", "0004").name
        ('/data/dump/seq/matches/0005.npz', '0004.png')
    """

    def __init__(self, root: str | os.PathLike) -> None:
        self.root = Path(root)

    @property
    def settings(self) -> Path:
        return self.root / SETTINGS_FILE

    @property
    def meta(self) -> Path:
        return self.root / META_FILE

    @property
    def snippets(self) -> Path:
        return self.root / SNIPPETS_FILE

    @property
    def report(self) -> Path:
        return self.root / REPORT_FILE

    def seq(self, seq: str) -> Path:
        """The folder of one sequence (a drive and camera, or an odometry sequence)."""
        return self.root / seq

    def sequences(self) -> list[Path]:
        """The sequence folders present (every sub-folder of the dump)."""
        return [d for d in self.root.iterdir() if d.is_dir()] if self.root.is_dir() else []

    def cam(self, seq: str) -> Path:
        return self.root / seq / "cam.txt"

    def image(self, seq: str, frame: str) -> Path:
        return self.root / seq / f"{frame}.png"

    def matches_dir(self, seq: str) -> Path:
        return self.root / seq / "matches"

    def matches(self, seq: str, target: str) -> Path:
        return self.matches_dir(seq) / f"{target}.npz"

    def gt_dir(self, seq: str) -> Path:
        return self.root / seq / "gt"

    def poses_file(self, seq: str) -> Path:
        return self.root / seq / "poses.txt"

    def gt(self, seq: str, target: str) -> Path:
        return self.gt_dir(seq) / f"{target}.npz"

    def poses(self, seq: str) -> dict[str, np.ndarray] | None:
        """``<seq>/poses.txt`` as ``{frame: (4, 4) float64}`` camera-to-world, or None if absent."""
        path = self.poses_file(seq)
        return read_dump_poses(path) if path.is_file() else None

    def read_meta(self) -> dict[str, Any]:
        return json.loads(self.meta.read_text())


def read_snippets(path: str | os.PathLike) -> list[tuple[str, Frames]]:
    """``snippets.txt``: ``(seq, (prev, target, next))`` a line.

    Raises:
        FileNotFoundError: no such file (the dump was not prepared).
        ValueError: a line without four fields, or numbered frames that are not consecutive (a
            snippet bridging a missing frame moves twice as far as the others); the message
            names the file and the line.
    """
    path = Path(path)
    if not path.is_file():
        raise FileNotFoundError(f"root: {path} does not exist (run examples.kitti.prepare)")
    out = []
    for i, ln in enumerate(path.read_text().splitlines(), 1):
        parts = ln.split()
        if not parts:
            continue
        if len(parts) != 4:
            raise ValueError(f"{path}:{i}: expected '<seq> <prev> <target> <next>', got {ln!r}")
        frames = (parts[1], parts[2], parts[3])
        if all(f.isdigit() for f in frames) and not (
                int(frames[0]) + 1 == int(frames[1]) == int(frames[2]) - 1):
            raise ValueError(f"{path}:{i}: frames {' '.join(frames)} are not consecutive "
                             "(a frame is missing inside the snippet; re-run "
                             "examples.kitti.prepare)")
        out.append((parts[0], frames))
    return out


# ----------------------------------------------------------------------------- atomic writes


def _tmp(path: Path) -> Path:
    # The temporary name keeps the suffix: numpy and OpenCV choose the format by it.
    return path.with_name(path.stem + ".tmp" + path.suffix) if path.suffix else Path(
        f"{path}.tmp")


def write_text(path: str | os.PathLike, text: str) -> None:
    """Write ``text`` to ``path`` atomically (a temporary file, then ``os.replace``)."""
    path = Path(path)
    tmp = path.with_name(path.name + ".tmp")
    tmp.write_text(text)
    os.replace(tmp, path)


def write_json(path: str | os.PathLike, obj: Any) -> None:
    """``obj`` as indented JSON (one trailing newline), atomically."""
    write_text(path, json.dumps(obj, indent=2) + "\n")


def write_npz(path: str | os.PathLike, **arrays: np.ndarray) -> None:
    """``np.savez_compressed(path, **arrays)``, atomically."""
    path = Path(path)
    tmp = _tmp(path)
    np.savez_compressed(tmp, **arrays)
    os.replace(tmp, path)


def write_png(path: str | os.PathLike, image: np.ndarray) -> None:
    """``cv2.imwrite`` (BGR or grey uint8), atomically; a failed write is an ``OSError``."""
    import cv2

    path = Path(path)
    tmp = _tmp(path)
    if not cv2.imwrite(str(tmp), image):
        raise OSError(f"could not write {tmp}")
    os.replace(tmp, path)


# ----------------------------------------------------------------------------- the pool

J = TypeVar("J")
R = TypeVar("R")


def _worker_init() -> None:
    import cv2

    # One OpenCV thread per process: the pool already uses every core.
    cv2.setNumThreads(1)


def run_jobs(fn: Callable[[J], R], jobs: Sequence[J], workers: int, desc: str,
             quiet: bool) -> list[R]:
    """``fn`` over ``jobs`` with a progress bar, in ``workers`` processes (in-process if <= 1).

    Results come in completion order; ``fn`` must be a module-level function (pickled by name).
    """
    from tqdm import tqdm

    bar = tqdm(total=len(jobs), desc=desc, disable=quiet, file=sys.stderr, dynamic_ncols=True)
    results = []
    if workers <= 1 or len(jobs) <= 1:
        _worker_init()
        for j in jobs:
            results.append(fn(j))
            bar.update()
    else:
        # "spawn" is safe with threaded parents (torch, tqdm) and behaves alike on every platform.
        with get_context("spawn").Pool(workers, initializer=_worker_init) as pool:
            for r in pool.imap_unordered(fn, jobs, chunksize=max(1, len(jobs) // (8 * workers))):
                results.append(r)
                bar.update()
    bar.close()
    return results


# ----------------------------------------------------------------------------- GT export


def _velodyne_job(job: tuple[str, str, str, str, str, str]) -> bool:
    raw_root, folder, frame, cam, dst, duplicates = job
    if os.path.exists(dst):
        return False
    depth = velodyne_depth_map(raw_root, folder, frame, cam, duplicates=duplicates)
    write_npz(dst, depth=depth.astype(np.float32))
    return True


class _Target(Protocol):
    """What the GT export needs of a snippet (:class:`examples.kitti.prepare.Snippet`)."""

    seq: str
    frames: tuple[str, str, str]
    paths: tuple[str, str, str]
    cam: str


def write_velodyne_gt(dump: str | os.PathLike, raw_root: str | os.PathLike,
                      snippets: Sequence[_Target], workers: int = 1, quiet: bool = False,
                      duplicates: str = "monodepth2") -> int:
    """Write ``<seq>/gt/<target>.npz`` (``depth`` (H0, W0) float32, 0 = no point) for raw targets.

    The depth is :func:`examples.kitti.formats.velodyne_depth_map` (velodyne-x depth; pixels hit
    by several points by ``duplicates``: monodepth2's rule bit for bit, or ``"min"``; docs: KITTI
    data) at the original resolution, for evaluation dumps (e.g. the Eigen test split). Existing
    files are kept. Returns the number of files written.
    """
    d = Dump(dump)
    jobs = []
    for s in snippets:
        dst = d.gt(s.seq, s.frames[1])
        if dst.exists():
            continue
        dst.parent.mkdir(parents=True, exist_ok=True)
        folder = str(Path(s.paths[1]).parents[2].relative_to(raw_root))  # <date>/<drive>
        jobs.append((str(raw_root), folder, s.frames[1], s.cam, str(dst), duplicates))
    return sum(run_jobs(_velodyne_job, jobs, workers, "velodyne gt", quiet))


def copy_synthetic_gt(dump: str | os.PathLike, gt_dir: str | os.PathLike,
                      snippets: Sequence[_Target]) -> int:
    """Copy the synthetic generator's truth for ``snippets`` into the dump; returns files written.

    ``<seq>/poses.txt`` from ``gt/<drive>/trajectory.npz`` (``T_w_cam2`` / ``T_w_cam3``,
    camera-to-world of the rectified colour camera) and, for camera 02 targets,
    ``<seq>/gt/<target>.npz`` with ``depth`` (H0, W0) float32 camera-z (0 = sky) and ``moving``
    (H0, W0) bool at the original resolution. Existing files are kept.
    """
    d, gt_dir = Dump(dump), Path(gt_dir)
    written = 0
    for seq in sorted({s.seq for s in snippets}):
        drive, cam = seq[:-3], int(seq[-2:])
        traj = gt_dir / drive / "trajectory.npz"
        if not traj.is_file():
            raise FileNotFoundError(f"synthetic trajectory {traj} does not exist")
        pf = d.poses_file(seq)
        if not pf.exists():
            with np.load(traj) as z:
                T_w = z[f"T_w_cam{cam}"]
            pf.parent.mkdir(parents=True, exist_ok=True)
            write_dump_poses(pf, [f"{i:010d}" for i in range(len(T_w))], T_w, precision=12)
            written += 1
    for s in snippets:
        if s.seq[-2:] != "02":
            continue
        dst = d.gt(s.seq, s.frames[1])
        src = gt_dir / s.seq[:-3] / f"{s.frames[1]}.npz"
        if dst.exists() or not src.is_file():
            continue
        dst.parent.mkdir(exist_ok=True)
        with np.load(src) as g:
            depth, moving = g["depth"].astype(np.float32), g["moving"].astype(bool)
        write_npz(dst, depth=depth, moving=moving)
        written += 1
    return written
