"""Readers for the KITTI raw and odometry file formats, and the velodyne ground-truth depth.

Layouts (docs: KITTI data)::

    <raw>/<date>/calib_cam_to_cam.txt      read_calib_cam_to_cam  -> CamToCamCalib
    <raw>/<date>/calib_velo_to_cam.txt     read_calib_rigid       -> RigidCalib (velo -> cam 0)
    <raw>/<date>/calib_imu_to_velo.txt     read_calib_rigid       -> RigidCalib (IMU -> velo)
    <raw>/<date>/<drive>/velodyne_points/data/%010d.bin   read_velodyne -> (N, 4) float32
    <raw>/<date>/<drive>/oxts/data/%010d.txt              read_oxts     -> OxtsPacket
    <raw>/<date>/<drive>/*/timestamps.txt                 read_timestamps -> (N,) float64 s
    <odo>/sequences/XX/calib.txt           read_odometry_calib    -> OdometryCalib
    <odo>/sequences/XX/times.txt           read_timestamps        -> (N,) float64 s
    <odo>/poses/XX.txt                     read_odometry_poses    -> (N, 4, 4) float64
    <dump>/<seq>/poses.txt ("<frame> <12>") read_dump_poses       -> {frame: (4, 4) float64}
    split files ("<date>/<drive> <frame> <l|r>")  read_split -> list[SplitEntry]
                                                  split_frames -> [(folder, frame, camera)]

Ground truth depth for the Eigen protocol (docs: Evaluation) is :func:`velodyne_to_depth_map`
/ :func:`generate_depth_map` / :func:`velodyne_depth_map` (by drive and frame name): by default
monodepth2's ``generate_depth_map`` bit for bit, its duplicate-pixel quirk included (vectorised;
``duplicates="min"`` gives the true per-pixel minimum), and :func:`export_gt_depth` writes the
depths of a split to one ``.npz`` like monodepth2's ``export_gt_depth.py``::

    python -m examples.kitti.formats export-gt --data RAW_ROOT --split test_files.txt \\
        --out gt_depths.npz [--camera-z] [--duplicates min]

Every reader raises :class:`KittiFormatError` (a ``ValueError``) naming the file and, for text
formats, the line; a missing file raises ``FileNotFoundError`` naming it. Everything returned is
NumPy arrays or plain dataclasses.
"""

from __future__ import annotations

import argparse
import os
from collections.abc import Iterable, Sequence
from dataclasses import dataclass, field
from datetime import datetime, timezone
from pathlib import Path

import numpy as np

PathLike = str | os.PathLike


class KittiFormatError(ValueError):
    """A KITTI file is malformed; the message starts with ``<path>:<line>:``."""


def _err(path: PathLike, line: int | None, msg: str) -> KittiFormatError:
    where = f"{path}:{line}" if line is not None else f"{path}"
    return KittiFormatError(f"{where}: {msg}")


def _read_lines(path: PathLike) -> list[str]:
    p = Path(path)
    if not p.is_file():
        raise FileNotFoundError(f"KITTI file not found: {p}")
    try:
        return p.read_text().splitlines()
    except UnicodeDecodeError as e:
        raise _err(p, None, f"not a text file ({e})") from None


def _floats(path: PathLike, lineno: int, text: str, n: int | None, what: str) -> np.ndarray:
    try:
        vals = np.array([float(t) for t in text.split()], dtype=np.float64)
    except ValueError:
        raise _err(path, lineno, f"{what}: expected numbers, got {text.strip()[:60]!r}") from None
    if n is not None and vals.size != n:
        raise _err(path, lineno, f"{what}: expected {n} values, got {vals.size}")
    if not np.all(np.isfinite(vals)):
        raise _err(path, lineno, f"{what}: non-finite value")
    return vals


# ---------------------------------------------------------------------------------------------
# calibration
# ---------------------------------------------------------------------------------------------

_TEXT_KEYS = {"calib_time"}


def read_calib_file(path: PathLike) -> tuple[dict[str, np.ndarray], dict[str, int]]:
    """Parse a ``key: v1 v2 ...`` calibration file.

    Returns the numeric values by key (1-D float64 arrays; ``calib_time`` is skipped, as
    monodepth2's reader does) and the line number of each key, for error messages.

    Example:
        >>> import tempfile, pathlib
        >>> p = pathlib.Path(tempfile.mkdtemp()) / "c.txt"
        >>> _ = p.write_text("calib_time: 09-Jan-2012 13:57:47\\nT: 1 2 3\\n")
        >>> vals, lines = read_calib_file(p)
        >>> vals["T"], lines["T"]
        (array([1., 2., 3.]), 2)
    """
    vals: dict[str, np.ndarray] = {}
    where: dict[str, int] = {}
    for i, line in enumerate(_read_lines(path), 1):
        if not line.strip():
            continue
        key, sep, rest = line.partition(":")
        key = key.strip()
        if not sep or not key or " " in key:
            raise _err(path, i, f"expected 'key: values', got {line.strip()[:60]!r}")
        if key in _TEXT_KEYS:
            continue
        if key in vals:
            raise _err(path, i, f"duplicate key {key!r} (first on line {where[key]})")
        vals[key] = _floats(path, i, rest, None, key)
        where[key] = i
    return vals, where


def _get(path: PathLike, vals: dict[str, np.ndarray], where: dict[str, int], key: str,
         n: int) -> np.ndarray:
    if key not in vals:
        raise _err(path, None, f"missing key {key!r}")
    v = vals[key]
    if v.size != n:
        raise _err(path, where[key], f"{key}: expected {n} values, got {v.size}")
    return v


def check_camera_matrix(M: np.ndarray, path: PathLike, line: int | None, key: str,
                        size: tuple[int, int] | None = None) -> None:
    """Sanity of a camera matrix (a 3x3 ``K`` or the left block of a 3x4 ``P``) read from a file.

    The focal lengths ``fx, fy`` must be positive and, when the image ``size`` (W, H) is known,
    the principal point inside the image: ``-0.5 <= cx <= W - 0.5``, ``-0.5 <= cy <= H - 0.5``
    (pixel centres at integers, so the image spans [-0.5, W - 0.5]); without a size ``cx, cy``
    must be positive. (Finiteness is checked when the numbers are read.) A ``fx = 0`` would
    otherwise make every training step NaN. Raises :class:`KittiFormatError` naming the file,
    the line and the key.

    Example:
        >>> try:
        ...     check_camera_matrix(np.array([[0.0, 0, 5], [0, 7, 4], [0, 0, 1]]), "c.txt", 3, "K")
        ... except KittiFormatError as e:
        ...     print(e)
        c.txt:3: K: focal lengths must be positive, got fx=0, fy=7
    """
    fx, fy, cx, cy = (float(M[0, 0]), float(M[1, 1]), float(M[0, 2]), float(M[1, 2]))
    if not (fx > 0 and fy > 0):
        raise _err(path, line, f"{key}: focal lengths must be positive, got fx={fx:g}, fy={fy:g}")
    if size is None:
        if not (cx > 0 and cy > 0):
            raise _err(path, line, f"{key}: principal point ({cx:g}, {cy:g}) must be positive")
        return
    w, h = int(size[0]), int(size[1])
    if not (-0.5 <= cx <= w - 0.5 and -0.5 <= cy <= h - 0.5):
        raise _err(path, line, f"{key}: principal point ({cx:g}, {cy:g}) outside the "
                               f"{w}x{h} image")


@dataclass(frozen=True)
class CamToCamCalib:
    """``calib_cam_to_cam.txt``: per camera 0..3 (dict keys are the camera index).

    ``P_rect[c]`` (3, 4) projects rectified cam-0 coordinates into rectified camera ``c``;
    ``R_rect[c]`` (3, 3) rectifying rotation; ``S_rect[c]`` = (W, H) of the rectified images.
    The unrectified ``S, K, D, R, T`` are ``None`` per camera where the file lacks them."""

    P_rect: dict[int, np.ndarray]
    R_rect: dict[int, np.ndarray]
    S_rect: dict[int, np.ndarray]
    S: dict[int, np.ndarray | None]
    K: dict[int, np.ndarray | None]
    D: dict[int, np.ndarray | None]
    R: dict[int, np.ndarray | None]
    T: dict[int, np.ndarray | None]

    def image_size(self, cam: int = 2) -> tuple[int, int]:
        """(H, W) of the rectified images of camera ``cam``."""
        w, h = self.S_rect[cam]
        return int(h), int(w)

    def intrinsics(self, cam: int = 2) -> np.ndarray:
        """(3, 3) intrinsics of rectified camera ``cam`` (the left 3x3 block of P_rect)."""
        return self.P_rect[cam][:, :3].copy()


def read_calib_cam_to_cam(path: PathLike) -> CamToCamCalib:
    """Read a raw ``calib_cam_to_cam.txt`` (``S_rect_0X``, ``R_rect_0X``, ``P_rect_0X`` required
    for X = 0..3; ``S/K/D/R/T_0X`` optional).

    Example:
        >>> from examples.kitti.synthetic import generate
        >>> import tempfile
        >>> d = generate(tempfile.mkdtemp(), frames=3, test_frames=3, size=(32, 104))
        >>> c = read_calib_cam_to_cam(d.calib_dir / "calib_cam_to_cam.txt")
        >>> c.image_size(2), c.P_rect[2].shape
        ((32, 104), (3, 4))
    """
    vals, where = read_calib_file(path)
    f: dict[str, dict] = {k: {} for k in ("P_rect", "R_rect", "S_rect", "S", "K", "D", "R", "T")}
    for c in range(4):
        f["P_rect"][c] = _get(path, vals, where, f"P_rect_0{c}", 12).reshape(3, 4)
        f["R_rect"][c] = _get(path, vals, where, f"R_rect_0{c}", 9).reshape(3, 3)
        f["S_rect"][c] = _get(path, vals, where, f"S_rect_0{c}", 2)
        for key, n, shape in (("S", 2, (2,)), ("K", 9, (3, 3)), ("D", 5, (5,)),
                              ("R", 9, (3, 3)), ("T", 3, (3,))):
            name = f"{key}_0{c}"
            f[key][c] = _get(path, vals, where, name, n).reshape(shape) if name in vals else None
    for c, s in f["S_rect"].items():
        if np.any(s <= 0) or np.any(s != np.round(s)):
            raise _err(path, where[f"S_rect_0{c}"], f"S_rect_0{c}: expected positive integers")
        check_camera_matrix(f["P_rect"][c], path, where[f"P_rect_0{c}"], f"P_rect_0{c}", s)
        if f["K"][c] is not None:
            size = f["S"][c] if f["S"][c] is not None else None
            check_camera_matrix(f["K"][c], path, where[f"K_0{c}"], f"K_0{c}", size)
    return CamToCamCalib(**f)


@dataclass(frozen=True)
class RigidCalib:
    """A rigid calibration ``R`` (3, 3), ``T`` (3,): X_to = R X_from + T."""

    R: np.ndarray
    T: np.ndarray

    @property
    def matrix(self) -> np.ndarray:
        """(4, 4) homogeneous transform (``T_to_from`` in the naming of the docs' Conventions)."""
        M = np.eye(4)
        M[:3, :3], M[:3, 3] = self.R, self.T
        return M


def read_calib_rigid(path: PathLike) -> RigidCalib:
    """Read ``calib_velo_to_cam.txt`` (velodyne -> unrectified cam 0) or
    ``calib_imu_to_velo.txt`` (IMU -> velodyne): keys ``R`` (9 values, row-major), ``T`` (3)."""
    vals, where = read_calib_file(path)
    R = _get(path, vals, where, "R", 9).reshape(3, 3)
    T = _get(path, vals, where, "T", 3)
    if abs(np.linalg.det(R) - 1.0) > 1e-3:
        raise _err(path, where["R"], f"R is not a rotation (det {np.linalg.det(R):.4f})")
    return RigidCalib(R, T)


read_calib_velo_to_cam = read_calib_rigid
read_calib_imu_to_velo = read_calib_rigid


@dataclass(frozen=True)
class OdometryCalib:
    """Odometry ``calib.txt``: ``P[c]`` (3, 4) for c = 0..3 (rectified, cam 0 reference) and
    ``Tr`` (4, 4) velodyne -> rectified cam 0."""

    P: dict[int, np.ndarray]
    Tr: np.ndarray
    lines: dict[str, int] = field(default_factory=dict)  # line of each key, for error messages


def read_odometry_calib(path: PathLike) -> OdometryCalib:
    """Read an odometry ``sequences/XX/calib.txt`` (``P0:`` .. ``P3:``, ``Tr:``; 12 values each).

    The file holds no image size: positive focal lengths and principal point are checked here
    (:func:`check_camera_matrix`), the principal point against the images by their reader."""
    vals, where = read_calib_file(path)
    P = {c: _get(path, vals, where, f"P{c}", 12).reshape(3, 4) for c in range(4)}
    for c in range(4):
        check_camera_matrix(P[c], path, where[f"P{c}"], f"P{c}")
    Tr = np.eye(4)
    Tr[:3] = _get(path, vals, where, "Tr", 12).reshape(3, 4)
    return OdometryCalib(P, Tr, dict(where))


# ---------------------------------------------------------------------------------------------
# velodyne, oxts, poses, timestamps
# ---------------------------------------------------------------------------------------------


def read_velodyne(path: PathLike) -> np.ndarray:
    """Velodyne scan ``.bin``: (N, 4) float32 rows (x forward, y left, z up, reflectance)."""
    p = Path(path)
    if not p.is_file():
        raise FileNotFoundError(f"KITTI file not found: {p}")
    size = p.stat().st_size
    if size % 16:
        raise _err(p, None, f"size {size} bytes is not a multiple of 16 (4 float32 a point)")
    pts = np.fromfile(p, dtype=np.float32).reshape(-1, 4)
    if not np.all(np.isfinite(pts)):
        raise _err(p, None, "non-finite values in the scan")
    return pts


OXTS_FIELDS = (
    "lat", "lon", "alt", "roll", "pitch", "yaw", "vn", "ve", "vf", "vl", "vu", "ax", "ay", "az",
    "af", "al", "au", "wx", "wy", "wz", "wf", "wl", "wu", "pos_accuracy", "vel_accuracy",
    "navstat", "numsats", "posmode", "velmode", "orimode",
)


@dataclass(frozen=True)
class OxtsPacket:
    """One oxts packet (30 values, KITTI ``dataformat.txt``): angles in radians, lat/lon in
    degrees, the last five fields integers."""

    lat: float
    lon: float
    alt: float
    roll: float
    pitch: float
    yaw: float
    vn: float
    ve: float
    vf: float
    vl: float
    vu: float
    ax: float
    ay: float
    az: float
    af: float
    al: float
    au: float
    wx: float
    wy: float
    wz: float
    wf: float
    wl: float
    wu: float
    pos_accuracy: float
    vel_accuracy: float
    navstat: int
    numsats: int
    posmode: int
    velmode: int
    orimode: int


def read_oxts(path: PathLike) -> OxtsPacket:
    """Read one ``oxts/data/%010d.txt`` packet (one line of 30 numbers)."""
    lines = [(i, ln) for i, ln in enumerate(_read_lines(path), 1) if ln.strip()]
    if len(lines) != 1:
        raise _err(path, None, f"expected one line of 30 values, got {len(lines)} lines")
    i, line = lines[0]
    v = _floats(path, i, line, 30, "oxts packet")
    return OxtsPacket(*v[:25].tolist(), *(int(x) for x in v[25:]))


def read_oxts_dir(drive_dir: PathLike) -> list[OxtsPacket]:
    """All packets of ``<drive>/oxts/data`` in frame order."""
    d = Path(drive_dir) / "oxts" / "data"
    if not d.is_dir():
        raise FileNotFoundError(f"KITTI oxts folder not found: {d}")
    return [read_oxts(p) for p in sorted(d.glob("*.txt"))]


EARTH_RADIUS = 6378137.0


def _rx(a: float) -> np.ndarray:
    c, s = np.cos(a), np.sin(a)
    return np.array([[1, 0, 0], [0, c, -s], [0, s, c]])


def _ry(a: float) -> np.ndarray:
    c, s = np.cos(a), np.sin(a)
    return np.array([[c, 0, s], [0, 1, 0], [-s, 0, c]])


def _rz(a: float) -> np.ndarray:
    c, s = np.cos(a), np.sin(a)
    return np.array([[c, -s, 0], [s, c, 0], [0, 0, 1]])


def oxts_to_poses(packets: Sequence[OxtsPacket], origin: str = "pykitti") -> np.ndarray:
    """IMU-to-world poses ``T_w_imu`` (N, 4, 4) from oxts packets, as the KITTI devkit computes.

    Mercator projection with the scale ``cos(lat_0)`` of the **first** packet:
    ``t = (s·lon·π·r/180, s·r·ln tan((90 + lat)·π/360), alt)`` with r = 6378137 m, and
    ``R = Rz(yaw)·Ry(pitch)·Rx(roll)``.

    Args:
        packets: the packets of one drive, in order.
        origin: ``"pykitti"`` subtracts the first translation only (pykitti's
            ``load_oxts_packets_and_poses``; rotations stay absolute, so the world axes are
            East-North-Up); ``"devkit"`` left-multiplies by the inverse of the first pose, as the
            devkit's ``convertOxtsToPose.m`` does (the first pose is the identity).

    Example:
        >>> p = OxtsPacket(49.0, 8.4, 110.0, 0.0, 0.0, 0.5, *([0.0] * 19), 4, 10, 5, 5, 6)
        >>> oxts_to_poses([p, p])[1].round(3)[:3, 3]
        array([0., 0., 0.])
    """
    if origin not in ("pykitti", "devkit"):
        raise ValueError(f"origin must be 'pykitti' or 'devkit', got {origin!r}")
    if len(packets) == 0:
        return np.zeros((0, 4, 4))
    scale = np.cos(packets[0].lat * np.pi / 180.0)
    T = np.tile(np.eye(4), (len(packets), 1, 1))
    for i, p in enumerate(packets):
        T[i, 0, 3] = scale * p.lon * np.pi * EARTH_RADIUS / 180.0
        T[i, 1, 3] = scale * EARTH_RADIUS * np.log(np.tan((90.0 + p.lat) * np.pi / 360.0))
        T[i, 2, 3] = p.alt
        T[i, :3, :3] = _rz(p.yaw) @ _ry(p.pitch) @ _rx(p.roll)
    if origin == "pykitti":
        T[:, :3, 3] -= T[0, :3, 3]
        return T
    return np.linalg.inv(T[0]) @ T


def read_odometry_poses(path: PathLike) -> np.ndarray:
    """Odometry ``poses/XX.txt``: (N, 4, 4) camera-to-world poses (12 values a line, row-major
    3x4) of the left rectified grey camera; the first is the identity in real KITTI.

    Read by :func:`geomloss.metrics.trajectory_io.read_kitti`, the one parser of the format; its
    errors come back as :class:`KittiFormatError` with the same ``<path>:<line>:`` message, so
    that every reader here raises one error type.

    Example:
        >>> import tempfile, pathlib
        >>> path = pathlib.Path(tempfile.mkdtemp()) / "09.txt"
        >>> _ = path.write_text("1 0 0 0 0 1 0 0 0 0 1 0\\n1 0 0 0 0 1 0 0 0 0 1 0.8\\n")
        >>> read_odometry_poses(path)[:, 2, 3]
        array([0. , 0.8])
    """
    # Imported here: the library pulls in torch, which prepare's spawned workers need not load.
    from geomloss.metrics.trajectory_io import TrajectoryFormatError, read_kitti

    if not Path(path).is_file():
        raise FileNotFoundError(f"KITTI file not found: {path}")
    try:
        return read_kitti(path)
    except UnicodeDecodeError as e:
        raise _err(path, None, f"not a text file ({e})") from None
    except TrajectoryFormatError as e:
        raise KittiFormatError(str(e)) from None


def read_dump_poses(path: PathLike) -> dict[str, np.ndarray]:
    """A dump's ``<seq>/poses.txt`` (written by :mod:`examples.kitti.prepare`): one pose a line,
    ``<frame> <12 values>``, the row-major 3x4 camera-to-world pose of that frame.

    Returns:
        ``{frame stem: (4, 4) float64}``.

    Raises:
        KittiFormatError: a line without a frame and 12 numbers, or a non-finite value (the
            message names the file and the line).

    Example:
        >>> import tempfile, pathlib
        >>> path = pathlib.Path(tempfile.mkdtemp()) / "poses.txt"
        >>> _ = path.write_text("000003 1 0 0 0 0 1 0 0 0 0 1 0.8\\n")
        >>> read_dump_poses(path)["000003"][:, 3]
        array([0. , 0. , 0.8, 1. ])
    """
    out = {}
    for i, line in enumerate(_read_lines(path), 1):
        parts = line.split()
        if not parts:
            continue
        if len(parts) != 13:
            raise _err(path, i, f"expected '<frame> <12 numbers>', got {line!r}")
        T = np.eye(4)
        T[:3] = _floats(path, i, " ".join(parts[1:]), 12, "pose").reshape(3, 4)
        out[parts[0]] = T
    return out


def write_dump_poses(
    path: PathLike, stems: Sequence[str], poses: np.ndarray, precision: int = 12
) -> None:
    """Write a dump's ``poses.txt`` (what :func:`read_dump_poses` reads), atomically.

    Args:
        path: the output file (replaced whole: a reader never sees half of it).
        stems: the frame stem of each pose.
        poses: ``(N, 4, 4)`` or ``(N, 3, 4)`` camera-to-world poses.
        precision: digits after the point (``%.{precision}e``).

    Example:
        >>> import tempfile, pathlib
        >>> path = pathlib.Path(tempfile.mkdtemp()) / "poses.txt"
        >>> write_dump_poses(path, ["000000"], np.eye(4)[None], precision=1)
        >>> print(path.read_text().split()[:3])
        ['000000', '1.0e+00', '0.0e+00']
        >>> read_dump_poses(path)["000000"].diagonal()
        array([1., 1., 1., 1.])
    """
    if len(stems) != len(poses):
        raise ValueError(f"stems: expected one per pose ({len(poses)}), got {len(stems)}")
    path = Path(path)
    tmp = path.with_suffix(".tmp")
    with open(tmp, "w") as fh:
        for stem, T in zip(stems, poses, strict=True):
            fh.write(stem + " " + " ".join(f"{v:.{precision}e}" for v in T[:3].ravel()) + "\n")
    os.replace(tmp, path)


def read_timestamps(path: PathLike) -> np.ndarray:
    """Timestamps in seconds (N,) float64.

    Raw ``timestamps.txt`` lines (``2011-09-26 13:02:25.964389445``) become seconds since the
    Unix epoch, read as UTC, with the nanoseconds kept to float64 precision (~0.2 µs); odometry
    ``times.txt`` lines (``1.036e-01``) are returned as they are (seconds since the first frame).
    """
    out = []
    for i, line in enumerate(_read_lines(path), 1):
        s = line.strip()
        if not s:
            continue
        if "-" in s[1:] and ":" in s:
            date, _, frac = s.partition(".")
            try:
                whole = datetime.strptime(date, "%Y-%m-%d %H:%M:%S").replace(tzinfo=timezone.utc)
                if frac and not frac.isdigit():
                    raise ValueError
            except ValueError:
                raise _err(path, i, f"bad timestamp {s[:40]!r}") from None
            out.append(whole.timestamp() + (float("0." + frac) if frac else 0.0))
        else:
            out.append(_floats(path, i, s, 1, "time")[0])
    return np.array(out, dtype=np.float64)


# ---------------------------------------------------------------------------------------------
# splits
# ---------------------------------------------------------------------------------------------


@dataclass(frozen=True)
class SplitEntry:
    """One split line: ``folder`` (``<date>/<drive>``), ``frame`` index, ``side`` 'l' or 'r'."""

    folder: str
    frame: int
    side: str = "l"

    @property
    def date(self) -> str:
        return self.folder.split("/")[0]

    @property
    def camera(self) -> int:
        """KITTI camera index of the side: 2 (left colour) or 3 (right colour)."""
        return 2 if self.side == "l" else 3

    def image_path(self, raw_root: PathLike, ext: str = ".png") -> Path:
        return (Path(raw_root) / self.folder / f"image_0{self.camera}" / "data"
                / f"{self.frame:010d}{ext}")

    def velodyne_path(self, raw_root: PathLike) -> Path:
        return Path(raw_root) / self.folder / "velodyne_points" / "data" / f"{self.frame:010d}.bin"

    def calib_dir(self, raw_root: PathLike) -> Path:
        return Path(raw_root) / self.date


def drive_name(path_or_name: str) -> str:
    """The drive a split line, a drive folder or a dump sequence belongs to: ``<date>_drive_XXXX``.

    Example:
        >>> drive_name("2011_09_26/2011_09_26_drive_0002_sync 0000000069 l")
        '2011_09_26_drive_0002'
        >>> drive_name("2011_09_26_drive_0002_sync_02")   # a dump sequence (drive, camera)
        '2011_09_26_drive_0002'
    """
    name = Path(path_or_name.strip().split()[0]).name
    if name.endswith(("_02", "_03")) and "_sync" in name:
        name = name[:-3]
    return name.removesuffix("_sync")


def read_split(path: PathLike) -> list[SplitEntry]:
    """Read an Eigen-format split file: lines ``<date>/<drive> <frame> [l|r]`` (frame with or
    without zero padding, e.g. monodepth2's ``splits/eigen/test_files.txt`` and
    ``splits/eigen_zhou/train_files.txt``); a missing side means 'l'. SfMLearner's image-path
    lines (``<date>/<drive>/image_02/data/0000000069.png``) are read as well.

    Example:
        >>> import tempfile, pathlib
        >>> p = pathlib.Path(tempfile.mkdtemp()) / "test_files.txt"
        >>> _ = p.write_text("2011_09_26/2011_09_26_drive_0002_sync 0000000069 l\\n")
        >>> read_split(p)
        [SplitEntry(folder='2011_09_26/2011_09_26_drive_0002_sync', frame=69, side='l')]
    """
    out = []
    for i, line in enumerate(_read_lines(path), 1):
        tok = line.split()
        if not tok:
            continue
        if len(tok) == 1 and "/image_0" in tok[0]:   # SfMLearner: <folder>/image_02/data/N.png
            folder, _, rest = tok[0].partition("/image_0")
            cam, _, name = rest.partition("/data/")
            stem = Path(name).stem
            if cam not in ("2", "3") or not stem.isdigit():
                raise _err(path, i, f"cannot parse image path {tok[0]!r}")
            tok = [folder, stem, "l" if cam == "2" else "r"]
        if len(tok) not in (2, 3):
            raise _err(path, i, f"expected '<date>/<drive> <frame> [l|r]', got {line.strip()!r}")
        folder = tok[0]
        if "/" not in folder:
            raise _err(path, i, f"folder {folder!r} is not '<date>/<drive>'")
        try:
            frame = int(tok[1])
        except ValueError:
            raise _err(path, i, f"frame {tok[1]!r} is not an integer") from None
        if frame < 0:
            raise _err(path, i, f"negative frame {frame}")
        side = tok[2] if len(tok) == 3 else "l"
        if side not in ("l", "r"):
            raise _err(path, i, f"side must be 'l' or 'r', got {side!r}")
        out.append(SplitEntry(folder, frame, side))
    return out


def split_frames(path: PathLike) -> list[tuple[str, str, str]]:
    """A split's frames as the evaluations name them: ``(date/drive, 10-digit frame, camera)``
    with camera ``"02"`` (side ``l``) or ``"03"`` (``r``); read by :func:`read_split`.

    Example:
        >>> import tempfile, pathlib
        >>> p = pathlib.Path(tempfile.mkdtemp()) / "test_files.txt"
        >>> _ = p.write_text("2011_09_26/2011_09_26_drive_0002_sync 69 r\\n")
        >>> split_frames(p)
        [('2011_09_26/2011_09_26_drive_0002_sync', '0000000069', '03')]
    """
    return [(e.folder, f"{e.frame:010d}", f"{e.camera:02d}") for e in read_split(path)]


def write_split(path: PathLike, entries: Iterable[SplitEntry], pad: bool = True) -> None:
    """Write entries in the Eigen format (``pad``: frame as ``%010d`` like the test files)."""
    Path(path).write_text("".join(
        f"{e.folder} {e.frame:010d} {e.side}\n" if pad else f"{e.folder} {e.frame} {e.side}\n"
        for e in entries))


# ---------------------------------------------------------------------------------------------
# ground-truth depth from the velodyne (docs: KITTI data; monodepth2's generate_depth_map)
# ---------------------------------------------------------------------------------------------


#: How :func:`velodyne_to_depth_map` resolves pixels hit by several points: ``"monodepth2"``
#: reproduces monodepth2's / SfMLearner's ``generate_depth_map`` bit for bit (and so the published
#: ``gt_depths.npz``), ``"min"`` keeps every pixel's true minimum.
DUPLICATES = ("monodepth2", "min")


def velodyne_to_depth_map(points: np.ndarray, cam_to_cam: CamToCamCalib,
                          velo_to_cam: RigidCalib, cam: int = 2,
                          vel_depth: bool = True, duplicates: str = "monodepth2") -> np.ndarray:
    """Sparse depth map (H, W) float64 of a velodyne scan in rectified camera ``cam``.

    monodepth2's ``generate_depth_map`` (docs: Evaluation, "Ground truth"): keep points with
    ``x_velo >= 0``; project the homogeneous points ``(x, y, z, 1)`` (float32, reflectance
    replaced by 1, as its ``load_velodyne_points``) with
    ``P_rect_0{cam} · R_rect_00 · T_velo_to_cam`` (4x4 padded); pixel ``u = round(u) − 1``,
    ``v = round(v) − 1`` (the KITTI MATLAB offset; ``np.round`` rounds halves to even) kept where
    ``0 <= u < W``, ``0 <= v < H``; value = velodyne x (``vel_depth=True``, the legacy Eigen
    ground truth) or the projected camera z (``vel_depth=False``); negative values become 0
    (0 = no ground truth). Pixels hit by several points:

    * ``duplicates="monodepth2"`` (default, what the published ``gt_depths.npz`` holds): every
      point is written in turn (the last one wins), then each group of points sharing a
      ``sub2ind`` index gets its minimum written at the pixel of its first point. That index is
      ``v (W − 1) + u − 1``, so pixels ``(v, W − 1)`` and ``(v + 1, 0)`` share one: the pixel
      listed first gets the minimum of both, the other keeps its last point's value. (H, W) come
      from ``S_rect_02`` whatever ``cam``, as there.
    * ``duplicates="min"``: every pixel keeps the smallest value of its own points.

    The two differ only at the first and last image columns (outside the Garg and Eigen crops).

    Args:
        points: (N, 3) or (N, 4) velodyne points (x forward, y left, z up[, reflectance]).
        cam_to_cam: from :func:`read_calib_cam_to_cam`.
        velo_to_cam: from :func:`read_calib_rigid` on ``calib_velo_to_cam.txt``.
        cam: rectified camera, 2 (left colour) or 3 (right colour); 0, 1 work as well.
        vel_depth: velodyne x (True, default) or camera z (False).
        duplicates: ``"monodepth2"`` (bit for bit) or ``"min"`` (per-pixel minimum).

    Returns:
        (H, W) float64 depth, 0 where no point landed.

    Example:
        >>> c = CamToCamCalib({k: np.array([[2.0, 0, 1, 0], [0, 2, 1, 0], [0, 0, 1, 0]])
        ...                    for k in range(4)}, {k: np.eye(3) for k in range(4)},
        ...                   {k: np.array([3.0, 2.0]) for k in range(4)}, *({},) * 5)
        >>> v = RigidCalib(np.array([[0.0, -1, 0], [0, 0, -1], [1, 0, 0]]), np.zeros(3))
        >>> pts = np.array([[9.0, 0.0, -4.5], [4.0, -4.0, 0.0]])  # pixels (row 1, col 0), (0, 2)
        >>> velodyne_to_depth_map(pts, c, v)  # they collide: (1, 0), listed first, gets the min
        array([[0., 0., 4.],
               [4., 0., 0.]])
        >>> velodyne_to_depth_map(pts, c, v, duplicates="min")
        array([[0., 0., 4.],
               [9., 0., 0.]])
    """
    pts = np.asarray(points)
    if pts.ndim != 2 or pts.shape[1] not in (3, 4):
        raise ValueError(f"points: expected shape (N, 3) or (N, 4), got {pts.shape}")
    if cam not in (0, 1, 2, 3):
        raise ValueError(f"cam must be 0..3, got {cam}")
    if duplicates not in DUPLICATES:
        raise ValueError(f"duplicates: expected one of {DUPLICATES}, got {duplicates!r}")
    H, W = cam_to_cam.image_size(2 if duplicates == "monodepth2" else cam)
    R_cam2rect = np.eye(4)
    R_cam2rect[:3, :3] = cam_to_cam.R_rect[0]
    P_velo2im = cam_to_cam.P_rect[cam] @ R_cam2rect @ velo_to_cam.matrix
    # The same float32 homogeneous points and the same product as the reference code, so that
    # the projection rounds identically (a transposed product may differ in the last bit).
    velo = np.ones((len(pts), 4), np.float32)
    velo[:, :3] = pts[:, :3]
    velo = velo[velo[:, 0] >= 0]
    im = np.dot(P_velo2im, velo.T).T
    with np.errstate(divide="ignore", invalid="ignore"):
        im[:, :2] = im[:, :2] / im[:, 2:3]
    if vel_depth:
        im[:, 2] = velo[:, 0]
    u = np.round(im[:, 0]) - 1   # z = 0 gives inf / nan here, dropped by the bounds test
    v = np.round(im[:, 1]) - 1
    with np.errstate(invalid="ignore"):
        ok = (u >= 0) & (v >= 0) & (u < W) & (v < H)
    u, v, z = u[ok].astype(np.int64), v[ok].astype(np.int64), im[ok, 2]
    if duplicates == "min":
        depth = np.full(H * W, np.inf)
        np.minimum.at(depth, v * W + u, z)
        depth[np.isinf(depth)] = 0.0
        depth = depth.reshape(H, W)
    else:
        depth = np.zeros((H, W))
        depth[v, u] = z   # the reference's assignment: a pixel hit twice keeps its last point
        # The reference's duplicate loop, vectorised: groups of equal sub2ind index, each group's
        # minimum written at the pixel of its first point (a stable sort keeps that one first).
        ind = v * (W - 1) + u - 1
        order = np.argsort(ind, kind="stable")
        ind_sorted = ind[order]
        starts = np.flatnonzero(np.r_[True, ind_sorted[1:] != ind_sorted[:-1]]) if len(ind) \
            else np.zeros(0, np.int64)
        counts = np.diff(np.r_[starts, len(ind)])
        dup = counts > 1
        if dup.any():
            mins = np.minimum.reduceat(z[order], starts)[dup]
            first = order[starts[dup]]
            depth[v[first], u[first]] = mins
    depth[depth < 0] = 0.0
    return depth


def generate_depth_map(calib_dir: PathLike, velo_path: PathLike, cam: int = 2,
                       vel_depth: bool = True, duplicates: str = "monodepth2") -> np.ndarray:
    """:func:`velodyne_to_depth_map` reading ``calib_cam_to_cam.txt`` and
    ``calib_velo_to_cam.txt`` from ``calib_dir`` (the raw date folder) and the scan file."""
    c = read_calib_cam_to_cam(Path(calib_dir) / "calib_cam_to_cam.txt")
    v = read_calib_rigid(Path(calib_dir) / "calib_velo_to_cam.txt")
    return velodyne_to_depth_map(read_velodyne(velo_path), c, v, cam, vel_depth, duplicates)


def velodyne_depth_map(raw_root: PathLike, drive: str, frame: int | str, cam: int | str = 2,
                       vel_depth: bool = True, duplicates: str = "monodepth2") -> np.ndarray:
    """:func:`generate_depth_map` of one raw frame by name: ``drive`` is ``<date>/<drive>``
    (split-file form), ``frame`` an index (``69`` or ``"0000000069"``), ``cam`` 2 / 3 or
    ``"02"`` / ``"03"``."""
    root = Path(raw_root)
    date = Path(drive).name[:10] if "/" not in drive else drive.split("/")[0]
    folder = drive if "/" in drive else f"{date}/{drive}"
    velo = root / folder / "velodyne_points" / "data" / f"{int(frame):010d}.bin"
    return generate_depth_map(root / date, velo, int(cam), vel_depth, duplicates)


def export_gt_depth(data_root: PathLike, split: PathLike, out: PathLike,
                    vel_depth: bool = True, duplicates: str = "monodepth2",
                    progress: bool = False) -> Path:
    """Write the GT depth maps of a split file to one ``.npz`` (monodepth2's
    ``export_gt_depth.py``): key ``data``, an object array of (H, W) float32 maps in split
    order (sizes may differ between dates), read back with
    ``np.load(out, allow_pickle=True)["data"]``. Each entry uses camera 2 for side 'l' and 3 for
    'r' (monodepth2 always uses 2; the Eigen test split is all 'l'). With the default
    ``duplicates="monodepth2"`` the maps are those of the published ``gt_depths.npz``
    (:func:`velodyne_to_depth_map`); ``progress`` shows a progress bar."""
    from examples.kitti.cli import progress_bar

    maps = []
    for e in progress_bar(read_split(split), desc="gt depth", unit="frame", enabled=progress):
        maps.append(generate_depth_map(e.calib_dir(data_root), e.velodyne_path(data_root),
                                       e.camera, vel_depth, duplicates).astype(np.float32))
    arr = np.empty(len(maps), dtype=object)
    for i, m in enumerate(maps):
        arr[i] = m
    out = Path(out)
    out.parent.mkdir(parents=True, exist_ok=True)
    np.savez_compressed(out, data=arr)
    return out


def build_parser() -> argparse.ArgumentParser:
    """The command line of ``python -m examples.kitti.formats``."""
    from examples.kitti.cli import add_common_flags, make_parser

    ap = make_parser("python -m examples.kitti.formats", "KITTI format utilities.")
    sub = ap.add_subparsers(dest="cmd", required=True, metavar="COMMAND",
                            help="export-gt: the velodyne GT depths of a split to one .npz")
    ex = sub.add_parser("export-gt", help="export the velodyne GT depths of a split to .npz",
                        formatter_class=ap.formatter_class,
                        description="Write the velodyne ground truth of a split to one .npz "
                                    "(monodepth2's export_gt_depth.py).")
    ex.add_argument("--data", required=True, help="raw KITTI root (holding the date folders)")
    ex.add_argument("--split", required=True, help="split file, e.g. splits/eigen/test_files.txt")
    ex.add_argument("--out", required=True, help="output .npz")
    ex.add_argument("--camera-z", action="store_true",
                    help="camera z instead of the legacy velodyne x depth")
    ex.add_argument("--duplicates", choices=DUPLICATES, default="monodepth2",
                    help="pixels hit by several points: monodepth2's generate_depth_map bit for "
                         "bit (the published gt_depths.npz) or the true per-pixel minimum")
    add_common_flags(ex)
    return ap


def main(argv: list[str] | None = None) -> None:
    """The command; a user error is one line, ``error: <file>:<line>: <what>``, exit code 2."""
    from examples.kitti.errors import reported

    args = build_parser().parse_args(argv)
    with reported(args.debug):
        out = export_gt_depth(args.data, args.split, args.out, vel_depth=not args.camera_z,
                              duplicates=args.duplicates, progress=not args.no_progress)
        n = len(np.load(out, allow_pickle=True)["data"])
    print(f"wrote {n} depth maps to {out}")


if __name__ == "__main__":
    main()
