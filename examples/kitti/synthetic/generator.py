"""The generator of :mod:`examples.kitti.synthetic`: drives, frames and the KITTI files.

A drive is a trajectory through a street of :mod:`.scene` (speed, lane sway, suspension, the
exposure of both cameras and the photometric knobs of :class:`Inconsistency`); every frame is
rendered by :mod:`.render` in worker processes and written, with the calibration, oxts packets,
timestamps, LiDAR scans, odometry copies and splits, in the layouts of the real data set (the
package docstring lists them).
"""

from __future__ import annotations

import argparse
import json
import math
import multiprocessing as mp
import numbers
import os
import shutil
import sys
import time
from dataclasses import asdict, dataclass, field
from datetime import datetime, timedelta
from pathlib import Path

import cv2
import numpy as np

from examples.kitti.cli import add_common_flags, make_parser
from examples.kitti.errors import UserError, reported
from examples.kitti.formats import EARTH_RADIUS  # the packets invert oxts_to_poses
from examples.kitti.synthetic.render import camera_response, cast_lidar, render_view
from examples.kitti.synthetic.scene import CAR_MODES, Scene, build_scene, with_traffic

try:  # tqdm is in the "examples" extra; the generator works without it.
    from tqdm import tqdm
except ImportError:  # pragma: no cover
    tqdm = None

FULL_SIZE = (375, 1242)
GT_MAX_DEPTH = 1000.0  # metres; farther dense GT is stored as 0 (float16 overflows at 65504)
DATE = "2011_09_26"
TRAIN_DRIVE, TEST_DRIVE = 1, 2
ODOMETRY_SEQUENCES = {"00": TRAIN_DRIVE, "09": TEST_DRIVE}
LIDAR_ELEVATION_DEG = np.concatenate([np.linspace(2.0, -8.33, 32), np.linspace(-8.83, -24.8, 32)])
OXTS_FIELDS = (
    "lat", "lon", "alt", "roll", "pitch", "yaw", "vn", "ve", "vf", "vl", "vu", "ax", "ay", "az",
    "af", "al", "au", "wx", "wy", "wz", "wf", "wl", "wu", "pos_accuracy", "vel_accuracy",
    "navstat", "numsats", "posmode", "velmode", "orimode",
)
ORIGIN_LAT, ORIGIN_LON, ORIGIN_ALT = 49.011212804408, 8.4228850417969, 112.83
LIGHT_BLOBS = 3                     # light / shadow blobs a frame and camera
LIGHT_BLOB_SIGMA = (0.10, 0.25)     # their standard deviation, fraction of the image width
# Last entries of the RNG seeds [seed, drive, frame, stream] (frame noise uses 7), and of
# [seed, drive, stream] for the extra cars: every knob draws from its own stream.
_STREAM_EXPOSURE, _STREAM_GRADIENT, _STREAM_BLOBS, _STREAM_CARS = 101, 102, 103, 104
_STREAM_PASS = 105                  # a repeated pass's speed, lane offset and traffic


def _number(name: str, value: object, lo: float, hi: float | None) -> float:
    """``value`` as a float in [lo, hi) (hi None: no upper bound), else an error naming it."""
    want = f"a number >= {lo:g}" + ("" if hi is None else f" and < {hi:g}")
    if isinstance(value, bool) or not isinstance(value, numbers.Real):
        raise TypeError(f"{name}: expected {want}, got {value!r} ({type(value).__name__})")
    v = float(value)
    if not (math.isfinite(v) and v >= lo and (hi is None or v < hi)):
        raise ValueError(f"{name}: expected {want}, got {value!r}")
    return v


@dataclass(frozen=True)
class Inconsistency:
    """Photometric inconsistency of the rendered images (beyond the fixed vignetting and sensor
    noise). The defaults give the generator's standard data, byte for byte.

    Attributes:
        exposure: ``None``: the standard per-frame exposure (smooth drift plus auto-exposure
            steps, left log-gain clipped to +-0.45, the right camera about 6 % darker with its
            own jitter). A number ``e >= 0``: gains i.i.d. per frame and camera,
            ``g = exp(log(1 + e) u)``, ``u ~ U(-1, 1)``, so within ``[1 / (1 + e), 1 + e]``
            (``e = 0``: every gain exactly 1).
        exposure_gradient: ``g`` in [0, 1): each frame and camera is multiplied by the ramp
            ``1 + g (cos t x + sin t y) / (|cos t| + |sin t|)``, ``x, y`` in [-1, 1] from the
            left / top to the right / bottom pixel centres, ``t ~ U(-pi, pi)`` per frame and
            camera; the ramp spans ``[1 - g, 1 + g]`` (the extremes at two opposite corners, or
            edges when t is a multiple of pi / 2).
        light_blobs: ``l`` in [0, 1): each frame and camera is multiplied by 3 Gaussian blobs
            ``1 +- l exp(-r^2 / (2 s^2))`` (sign random per blob, centre uniform over the
            image, ``s ~ U(0.10, 0.25) W``): local light and shadow that does not follow the
            scene.
        cars: ``"default"`` (two cars ahead in the ego lane, oncoming ones), ``"none"`` (no
            moving car) or ``"many"`` (two more cars 6.5-9 m apart in front of each default
            car, at its speed: 3x as many, in both lanes, those in the ego lane still >= 9 m
            ahead of the ego vehicle; the oncoming speeds are reordered so that no platoon
            catches up with another).

    Each knob draws from its own random stream of (seed, drive, frame), so turning one on
    changes neither the scene nor the other knobs' draws.
    """

    exposure: float | None = None
    exposure_gradient: float = 0.0
    light_blobs: float = 0.0
    cars: str = "default"

    def __post_init__(self) -> None:
        if self.exposure is not None:
            object.__setattr__(self, "exposure", _number("exposure", self.exposure, 0.0, None))
        object.__setattr__(self, "exposure_gradient",
                           _number("exposure_gradient", self.exposure_gradient, 0.0, 1.0))
        object.__setattr__(self, "light_blobs", _number("light_blobs", self.light_blobs, 0.0, 1.0))
        if not isinstance(self.cars, str):
            raise TypeError(f"cars: expected one of {CAR_MODES}, got {self.cars!r} "
                            f"({type(self.cars).__name__})")
        if self.cars not in CAR_MODES:
            raise ValueError(f"cars: expected one of {CAR_MODES}, got {self.cars!r}")


@dataclass(frozen=True)
class SyntheticKitti:
    """Paths of a generated data set (see the module docstring for the layout)."""

    root: Path
    raw_root: Path
    date: str
    calib_dir: Path
    train_drive: str              # "<date>/<date>_drive_0001_sync" (split-file folder form)
    test_drive: str
    odometry_root: Path
    sequences: dict[str, str]     # odometry sequence -> drive folder
    test_split: Path
    train_split: Path
    val_split: Path
    gt_dir: Path
    size: tuple[int, int]         # (H, W)
    frames: dict[str, int] = field(default_factory=dict)   # drive folder -> frame count
    seconds: float = 0.0
    # Every pass through the training street, train_drive first (drives 0001, 0003, 0004, ...).
    train_drives: tuple[str, ...] = ()

    def drive_dir(self, drive: str) -> Path:
        return self.raw_root / drive

    def gt_frame(self, drive: str, frame: int) -> Path:
        return self.gt_dir / Path(drive).name / f"{frame:010d}.npz"

    def trajectory(self, drive: str) -> Path:
        return self.gt_dir / Path(drive).name / "trajectory.npz"


# ---------------------------------------------------------------------------------------------
# calibration
# ---------------------------------------------------------------------------------------------


def _rodrigues(w: np.ndarray) -> np.ndarray:
    th = np.linalg.norm(w)
    if th < 1e-15:
        return np.eye(3)
    k = w / th
    Kx = np.array([[0, -k[2], k[1]], [k[2], 0, -k[0]], [-k[1], k[0], 0]])
    return np.eye(3) + np.sin(th) * Kx + (1 - np.cos(th)) * Kx @ Kx


def _rt(R: np.ndarray, t: np.ndarray) -> np.ndarray:
    T = np.eye(4)
    T[:3, :3], T[:3, 3] = R, t
    return T


def _round(a: np.ndarray) -> np.ndarray:
    """Values exactly as they read back from the written '%e' text."""
    return np.vectorize(lambda v: float(f"{v:e}"))(np.asarray(a, float))


@dataclass
class _Calib:
    size: tuple[int, int]
    K: np.ndarray                    # rectified intrinsics shared by the four cameras
    t_rect: dict[int, np.ndarray]    # rectified cam 0 -> rectified cam X translation
    P_rect: dict[int, np.ndarray]
    R_rect_00: np.ndarray
    T_cam0_velo: np.ndarray
    T_velo_imu: np.ndarray


def _calibration(size: tuple[int, int]) -> _Calib:
    """KITTI-like calibration (2011_09_26 values, re-orthonormalised) scaled to ``size``."""
    H, W = size
    sx, sy = W / FULL_SIZE[1], H / FULL_SIZE[0]
    K = np.array([[721.5377 * sx, 0, 609.5593 * sx], [0, 721.5377 * sy, 172.854 * sy], [0, 0, 1]])
    K = _round(K)
    t_rect = {0: np.zeros(3), 1: np.array([-0.537150, 0.0, 0.0]),
              2: np.array([0.059856, -0.000358, 0.002746]),
              3: np.array([-0.472946, 0.002395, 0.002730])}
    P_rect = {c: _round(np.hstack([K, (K @ t)[:, None]])) for c, t in t_rect.items()}
    # Recover the translations from the rounded P so that every derived pose is consistent
    # with what a reader computes from the written file.
    t_rect = {c: np.linalg.solve(K, P[:, 3]) for c, P in P_rect.items()}
    R_rect = _round(_rodrigues(np.array([0.004315, -0.007424, -0.009870])))
    perm = np.array([[0.0, -1.0, 0.0], [0.0, 0.0, -1.0], [1.0, 0.0, 0.0]])
    R_cv = _round(_rodrigues(np.array([0.0, 0.0148, 0.0075])) @ perm)
    T_cv = _round(np.array([-4.069766e-03, -7.631618e-02, -2.717806e-01]))
    R_vi = _round(_rodrigues(np.array([0.014824, -0.002030, -0.000770])))
    T_vi = _round(np.array([-8.086759e-01, 3.195559e-01, -7.997231e-01]))
    return _Calib(size, K, t_rect, P_rect, R_rect, _rt(R_cv, T_cv), _rt(R_vi, T_vi))


def _fmt(a: np.ndarray) -> str:
    return " ".join(f"{v:e}" for v in np.asarray(a, float).ravel())


def _write_calib(cal: _Calib, date_dir: Path) -> None:
    H, W = cal.size
    lines = ["calib_time: 09-Jan-2012 13:57:47", "corner_dist: 9.950000e-02"]
    for c in range(4):
        S = np.array([W, H], float)
        lines += [
            f"S_0{c}: {_fmt(S)}", f"K_0{c}: {_fmt(cal.K)}", f"D_0{c}: {_fmt(np.zeros(5))}",
            # The synthetic raw cameras are parallel to cam 0, so R_0X = I and the rectifying
            # rotation of every camera is R_rect_00.
            f"R_0{c}: {_fmt(np.eye(3))}",
            f"T_0{c}: {_fmt(cal.R_rect_00.T @ cal.t_rect[c])}",
            f"S_rect_0{c}: {_fmt(S)}", f"R_rect_0{c}: {_fmt(cal.R_rect_00)}",
            f"P_rect_0{c}: {_fmt(cal.P_rect[c])}",
        ]
    (date_dir / "calib_cam_to_cam.txt").write_text("\n".join(lines) + "\n")
    (date_dir / "calib_velo_to_cam.txt").write_text(
        "calib_time: 15-Mar-2012 11:37:16\n"
        f"R: {_fmt(cal.T_cam0_velo[:3, :3])}\nT: {_fmt(cal.T_cam0_velo[:3, 3])}\n"
        "delta_f: 0.000000e+00 0.000000e+00\ndelta_c: 0.000000e+00 0.000000e+00\n")
    (date_dir / "calib_imu_to_velo.txt").write_text(
        "calib_time: 25-May-2012 16:47:16\n"
        f"R: {_fmt(cal.T_velo_imu[:3, :3])}\nT: {_fmt(cal.T_velo_imu[:3, 3])}\n")


# ---------------------------------------------------------------------------------------------
# trajectory
# ---------------------------------------------------------------------------------------------


def _euler_zyx(roll: np.ndarray, pitch: np.ndarray, yaw: np.ndarray) -> np.ndarray:
    """R = Rz(yaw) Ry(pitch) Rx(roll), the oxts / KITTI devkit convention, batched."""
    cr, sr, cp, sp, cy, sy = (np.cos(roll), np.sin(roll), np.cos(pitch), np.sin(pitch),
                              np.cos(yaw), np.sin(yaw))
    R = np.empty(roll.shape + (3, 3))
    R[..., 0, 0], R[..., 0, 1] = cy * cp, cy * sp * sr - sy * cr
    R[..., 0, 2] = cy * sp * cr + sy * sr
    R[..., 1, 0], R[..., 1, 1] = sy * cp, sy * sp * sr + cy * cr
    R[..., 1, 2] = sy * sp * cr - cy * sr
    R[..., 2, 0], R[..., 2, 1], R[..., 2, 2] = -sp, cp * sr, cp * cr
    return R


@dataclass
class _Drive:
    number: int
    folder: str
    times: np.ndarray            # (n,) seconds since the first frame
    stamp0: datetime
    s_ego: np.ndarray            # road arclength of the vehicle
    T_w_imu: np.ndarray          # scene frame (ground at z = 0)
    euler: np.ndarray            # (n, 3) roll, pitch, yaw
    scene: Scene
    gain: dict[int, np.ndarray]
    origin: np.ndarray           # first IMU position in the scene frame
    # Per camera: (n,) exposure-ramp angles and (n, LIGHT_BLOBS, 4) light blobs (x, y, sigma in
    # pixels, signed amplitude); absent where the knob is off.
    ramp: dict[int, np.ndarray] = field(default_factory=dict)
    blobs: dict[int, np.ndarray] = field(default_factory=dict)


def _make_drive(seed: int, number: int, n: int, date: str, size: tuple[int, int],
                inc: Inconsistency, street: _Drive | None = None) -> _Drive:
    """Drive ``number`` of ``n`` frames: through a new street, or again through ``street``'s.

    A repeated pass (``street`` given) keeps the street (road, buildings, parked cars, sun),
    draws its own speed profile (rescaled so that it covers ``street``'s arclength x U(0.85,
    1.15)), lane offset (U(-0.5, 0.5) m), sway, suspension, exposure and moving traffic: the
    same places seen with other motions.
    """
    rng = np.random.default_rng([seed, number])
    # Draws of a repeated pass only, from their own stream: a first pass draws what it always drew.
    again = np.random.default_rng([seed, number, _STREAM_PASS]) if street is not None else None
    dt = 0.1036 + rng.normal(0.0, 0.0004, n)
    times = np.concatenate([[0.0], np.cumsum(dt[1:])])
    fine = np.linspace(0.0, times[-1] + 0.2, max(50, 20 * n))
    v_mean = rng.uniform(7.0, 10.0)
    a1, p1, f1 = rng.uniform(1.5, 3.0), rng.uniform(0, 6.3), 1 / rng.uniform(8.0, 14.0)
    a2, p2, f2 = rng.uniform(0.5, 1.2), rng.uniform(0, 6.3), 1 / rng.uniform(3.0, 5.0)

    gain_v = 1.0

    def speed(t: np.ndarray) -> np.ndarray:
        v = v_mean + a1 * np.sin(2 * np.pi * f1 * t + p1) + a2 * np.sin(2 * np.pi * f2 * t + p2)
        return gain_v * np.maximum(v, 2.5)

    vf = speed(fine)
    sf = np.concatenate([[0.0], np.cumsum((vf[1:] + vf[:-1]) / 2 * np.diff(fine))])
    if again is not None:
        gain_v = street.s_ego[-1] * again.uniform(0.85, 1.15) / max(float(np.interp(
            times[-1], fine, sf)), 1e-9)
        vf, sf = gain_v * vf, gain_v * sf
    s_ego = np.interp(times, fine, sf)
    length = max(s_ego[-1], 1.0)
    width = float(np.clip(0.12 * length, 8.0, 25.0))
    sign = rng.choice([-1.0, 1.0])
    turns = [(0.3 * length, width, sign * rng.uniform(1 / 90, 1 / 45)),
             (0.72 * length, width, -sign * rng.uniform(1 / 90, 1 / 45)),
             (length + 70.0, 20.0, sign * rng.uniform(1 / 120, 1 / 60))]
    texel_scale = float(np.clip(2.0 ** np.round(np.log2(FULL_SIZE[1] / size[1])), 1.0, 4.0))
    if street is None:
        scene = build_scene(rng, -45.0, length + 170.0, turns, texel_scale, s_ego, times,
                            inc.cars, np.random.default_rng([seed, number, _STREAM_CARS]))
        offset = 0.0
    else:
        scene = with_traffic(street.scene, again, s_ego, times, inc.cars,
                             np.random.default_rng([seed, number, _STREAM_CARS]))
        offset = again.uniform(-0.5, 0.5)

    # Lane keeping with a little sway, suspension pitch / roll and bounce.
    sway_a, sway_f, sway_p = rng.uniform(0.1, 0.25), 1 / rng.uniform(5.0, 9.0), rng.uniform(0, 6.3)
    lat = -1.75 + offset + sway_a * np.sin(2 * np.pi * sway_f * times + sway_p)
    dlat = sway_a * 2 * np.pi * sway_f * np.cos(2 * np.pi * sway_f * times + sway_p)
    v = speed(times)
    accel = np.gradient(v, times) if n > 1 else np.zeros(n)
    cx, cy, th = scene.road.at(s_ego)
    yaw = th + np.arctan2(dlat, v)
    pitch = 0.004 * np.sin(2 * np.pi * times / 2.3 + rng.uniform(0, 6.3)) - 0.002 * accel
    roll = 0.004 * np.sin(2 * np.pi * times / 3.1 + rng.uniform(0, 6.3))
    z = 0.93 + 0.008 * np.sin(2 * np.pi * times / 1.7 + rng.uniform(0, 6.3))
    pos = np.stack([cx - np.sin(th) * lat, cy + np.cos(th) * lat, z], -1)
    R = _euler_zyx(roll, pitch, yaw)
    T = np.tile(np.eye(4), (n, 1, 1))
    T[:, :3, :3], T[:, :3, 3] = R, pos

    # Exposure: smooth drift plus auto-exposure steps; the right camera differs from the left.
    i = np.arange(n)
    steps = np.cumsum(np.where(rng.random(n) < 0.06, rng.choice([-1, 1], n) * 0.2, 0.0))
    log_g = (0.15 * np.sin(2 * np.pi * i / rng.uniform(25, 45) + rng.uniform(0, 6.3))
             + 0.08 * np.sin(2 * np.pi * i / rng.uniform(6, 10) + rng.uniform(0, 6.3)) + steps)
    log_g = np.clip(log_g - np.mean(log_g), -0.45, 0.45)
    gain = {2: np.exp(log_g), 3: np.exp(log_g - 0.06 + rng.normal(0, 0.05, n))}
    folder = f"{date}/{date}_drive_{number:04d}_sync"
    stamp0 = datetime(int(date[:4]), int(date[5:7]), int(date[8:10]), 13, 2, 25) + timedelta(
        seconds=float(rng.uniform(0, 1)) + 600 * number)
    # The draws above are the same whatever the knobs; these come from their own streams.
    ramp, blobs = _knob_draws(seed, number, n, size, inc, gain)
    return _Drive(number, folder, times, stamp0, s_ego, T, np.stack([roll, pitch, yaw], -1),
                  scene, gain, pos[0].copy(), ramp, blobs)


def _knob_draws(seed: int, number: int, n: int, size: tuple[int, int], inc: Inconsistency,
                gain: dict[int, np.ndarray]) -> tuple[dict, dict]:
    """Per-frame draws of the photometric knobs (left camera first, then right, from one
    stream per knob and frame). Replaces ``gain`` when ``inc.exposure`` is set; returns the
    ramp angles and light blobs of the cameras (empty where the knob is off)."""
    H, W = size
    u, ramp, blobs = [], [], []
    for i in range(n):
        if inc.exposure is not None:
            u.append(np.random.default_rng([seed, number, i, _STREAM_EXPOSURE]).uniform(-1, 1, 2))
        if inc.exposure_gradient > 0:
            ramp.append(np.random.default_rng([seed, number, i, _STREAM_GRADIENT])
                        .uniform(-np.pi, np.pi, 2))
        if inc.light_blobs > 0:
            d = np.random.default_rng([seed, number, i, _STREAM_BLOBS]).random((2, LIGHT_BLOBS, 4))
            lo, hi = LIGHT_BLOB_SIGMA
            blobs.append(np.stack([d[..., 0] * W - 0.5, d[..., 1] * H - 0.5,   # centre in image
                                   (lo + (hi - lo) * d[..., 2]) * W,           # sigma (pixels)
                                   np.where(d[..., 3] < 0.5, -inc.light_blobs, inc.light_blobs)],
                                  -1))
    if u:
        a = np.log1p(inc.exposure)
        gain[2], gain[3] = np.exp(a * np.array(u)).T
    return ({c: np.array(ramp)[:, k] for k, c in enumerate((2, 3))} if ramp else {},
            {c: np.array(blobs)[:, k] for k, c in enumerate((2, 3))} if blobs else {})


def _shading(H: int, W: int, gradient: float, angle: float | None,
             blobs: np.ndarray | None) -> np.ndarray | None:
    """Multiplicative (H, W) float32 map of an exposure ramp (``gradient``, ``angle``) and
    light blobs ((k, 4): x, y, sigma in pixels, signed amplitude); None when neither is on."""
    if angle is None and blobs is None:
        return None
    x, y = np.arange(W, dtype=np.float64), np.arange(H, dtype=np.float64)[:, None]
    out = np.ones((H, W), np.float64)
    if angle is not None:
        c, s = np.cos(angle), np.sin(angle)
        k = gradient / (abs(c) + abs(s))
        out *= 1 + k * c * (2 * x / max(W - 1, 1) - 1) + k * s * (2 * y / max(H - 1, 1) - 1)
    if blobs is not None:   # separable Gaussians: outer products of 1-D profiles
        for bx, by, sig, amp in blobs:
            out *= 1 + amp * (np.exp(-((y - by) ** 2) / (2 * sig * sig))
                              * np.exp(-((x - bx) ** 2) / (2 * sig * sig)))
    return out.astype(np.float32)


def _poses(drive: _Drive, cal: _Calib) -> dict[str, np.ndarray]:
    """Sensor-to-world poses in the scene frame, all derived through the written calibration."""
    T_w_velo = drive.T_w_imu @ np.linalg.inv(cal.T_velo_imu)
    T_w_cam0 = T_w_velo @ np.linalg.inv(cal.T_cam0_velo)
    T_w_rect0 = T_w_cam0 @ _rt(cal.R_rect_00.T, np.zeros(3))   # T_cam0_rect0 = R_rect^T
    out = {"T_w_imu": drive.T_w_imu, "T_w_velo": T_w_velo, "T_w_cam0": T_w_rect0}
    for c in (2, 3):
        out[f"T_w_cam{c}"] = T_w_rect0 @ _rt(np.eye(3), -cal.t_rect[c])
    return out


# ---------------------------------------------------------------------------------------------
# per-frame work (runs in worker processes; state is inherited through fork)
# ---------------------------------------------------------------------------------------------

_STATE: dict = {}


def _vignette(H: int, W: int, k: float) -> np.ndarray:
    y, x = np.mgrid[0:H, 0:W].astype(np.float32)
    a, b = (W - 1) / 2, (H - 1) / 2
    r2 = ((x - a) ** 2 + (y - b) ** 2) / (a * a + b * b)   # 1 at the corners
    return (1.0 - k * r2 - 0.1 * k * r2 * r2).astype(np.float32)


def _render_frame(task: tuple[int, int]) -> int:
    d_idx, i = task
    st = _STATE
    drive, poses, cal = st["drives"][d_idx], st["poses"][d_idx], st["cal"]
    H, W = cal.size
    ddir: Path = st["raw_root"] / drive.folder
    gtdir: Path = st["gt_dir"] / Path(drive.folder).name
    rng = np.random.default_rng([st["seed"], drive.number, i, 7])
    t, s_hint = float(drive.times[i]), float(drive.s_ego[i])
    for c in (2, 3):
        rad, depth, moving = render_view(drive.scene, t, poses[f"T_w_cam{c}"][i], cal.K,
                                                H, W, s_hint)
        noise = rng.normal(0.0, 1.0 / 255.0, rad.shape).astype(np.float32)
        shading = _shading(H, W, st["inconsistency"].exposure_gradient,
                           drive.ramp[c][i] if c in drive.ramp else None,
                           drive.blobs[c][i] if c in drive.blobs else None)
        img = camera_response(rad, float(drive.gain[c][i]), st["vignette"][c], noise,
                                     shading)
        cv2.imwrite(str(ddir / f"image_0{c}" / "data" / f"{i:010d}.png"), img[..., ::-1],
                    [cv2.IMWRITE_PNG_COMPRESSION, 1])
        if c == 2:
            # float16 ends at 65504: grazing ground rays far beyond any sensor range would
            # overflow to inf, so they are stored as 0 (no ground truth), like the sky.
            far = ~(depth < GT_MAX_DEPTH)
            gt = np.where(far, 0.0, depth).astype(np.float16)
            np.savez(gtdir / f"{i:010d}.npz", depth=gt, moving=moving)
    scan = cast_lidar(drive.scene, t, poses["T_w_velo"][i], st["elevation"],
                             st["azimuths"], 120.0, s_hint)
    scan.tofile(ddir / "velodyne_points" / "data" / f"{i:010d}.bin")
    return i


# ---------------------------------------------------------------------------------------------
# writing the text files
# ---------------------------------------------------------------------------------------------


def _stamp(t0: datetime, seconds: float) -> str:
    """KITTI raw timestamp line ``YYYY-MM-DD HH:MM:SS.nnnnnnnnn`` of ``t0 + seconds``."""
    ns = int(round((t0.microsecond * 1e-6 + seconds) * 1e9))
    whole = t0.replace(microsecond=0) + timedelta(seconds=ns // 1_000_000_000)
    return whole.strftime("%Y-%m-%d %H:%M:%S") + f".{ns % 1_000_000_000:09d}"


def _oxts_lines(drive: _Drive, T_w_imu_oxts: np.ndarray) -> list[str]:
    """Packets whose devkit / pykitti poses give back ``T_w_imu_oxts`` (translations relative
    to the first packet; Mercator scale from the first latitude)."""
    scale = np.cos(np.deg2rad(ORIGIN_LAT))
    mx0 = scale * np.deg2rad(ORIGIN_LON) * EARTH_RADIUS
    my0 = scale * EARTH_RADIUS * np.log(np.tan(np.deg2rad(90.0 + ORIGIN_LAT) / 2))
    p = T_w_imu_oxts[:, :3, 3]
    lon = np.rad2deg((mx0 + p[:, 0]) / (scale * EARTH_RADIUS))
    lat = np.rad2deg(2 * np.arctan(np.exp((my0 + p[:, 1]) / (scale * EARTH_RADIUS)))) - 90.0
    alt = ORIGIN_ALT + p[:, 2]
    n = len(p)
    t = drive.times
    R = T_w_imu_oxts[:, :3, :3]
    vel = np.gradient(p, t, axis=0) if n > 1 else np.zeros((n, 3))
    acc = np.gradient(vel, t, axis=0) if n > 1 else np.zeros((n, 3))
    eul = np.unwrap(drive.euler, axis=0)
    rates = np.gradient(eul, t, axis=0) if n > 1 else np.zeros((n, 3))
    v_body = np.einsum("nji,nj->ni", R, vel)
    a_body = np.einsum("nji,nj->ni", R, acc + np.array([0.0, 0.0, 9.81]))
    w_body = np.stack([rates[:, 0], rates[:, 1], rates[:, 2]], -1)   # small-angle approximation
    lines = []
    for k in range(n):
        roll, pitch, yaw = drive.euler[k]
        yaw = float(np.angle(np.exp(1j * yaw)))
        vals = [f"{lat[k]:.14f}", f"{lon[k]:.14f}", f"{alt[k]:.11f}", f"{roll:.16f}",
                f"{pitch:.16f}", f"{yaw:.16f}", f"{vel[k, 1]:.13f}", f"{vel[k, 0]:.13f}",
                f"{v_body[k, 0]:.13f}", f"{v_body[k, 1]:.13f}", f"{v_body[k, 2]:.13f}",
                *(f"{a:.13f}" for a in a_body[k]), *(f"{a:.13f}" for a in a_body[k]),
                *(f"{w:.13f}" for w in w_body[k]), *(f"{w:.13f}" for w in w_body[k]),
                "0.049999999999999", "0.029999999999999", "4", "10", "5", "5", "6"]
        # wf/wl/wu and af/al/au repeat the body values (the synthetic IMU is level enough).
        lines.append(" ".join(vals))
    return lines


OXTS_DATAFORMAT = """lat:   latitude of the oxts-unit (deg)
lon:   longitude of the oxts-unit (deg)
alt:   altitude of the oxts-unit (m)
roll:  roll angle (rad),  0 = level, positive = left side up (-pi..pi)
pitch: pitch angle (rad), 0 = level, positive = front down (-pi/2..pi/2)
yaw:   heading (rad),     0 = east,  positive = counter clockwise (-pi..pi)
vn:    velocity towards north (m/s)
ve:    velocity towards east (m/s)
vf:    forward velocity, i.e. parallel to earth-surface (m/s)
vl:    leftward velocity, i.e. parallel to earth-surface (m/s)
vu:    upward velocity, i.e. perpendicular to earth-surface (m/s)
ax:    acceleration in x, i.e. in direction of vehicle front (m/s^2)
ay:    acceleration in y, i.e. in direction of vehicle left (m/s^2)
az:    acceleration in z, i.e. in direction of vehicle top (m/s^2)
af:    forward acceleration (m/s^2)
al:    leftward acceleration (m/s^2)
au:    upward acceleration (m/s^2)
wx:    angular rate around x (rad/s)
wy:    angular rate around y (rad/s)
wz:    angular rate around z (rad/s)
wf:    angular rate around forward axis (rad/s)
wl:    angular rate around leftward axis (rad/s)
wu:    angular rate around upward axis (rad/s)
pos_accuracy:  velocity accuracy (north/east in m)
vel_accuracy:  velocity accuracy (north/east in m/s)
navstat:       navigation status (see navstat_to_string)
numsats:       number of satellites tracked by primary GPS receiver
posmode:       position mode of primary GPS receiver (see gps_mode_to_string)
velmode:       velocity mode of primary GPS receiver (see gps_mode_to_string)
orimode:       orientation mode of primary GPS receiver (see gps_mode_to_string)
"""


def _link(src: Path, dst: Path) -> None:
    dst.unlink(missing_ok=True)   # a re-run replaces earlier files
    try:
        os.link(src, dst)
    except OSError:
        shutil.copyfile(src, dst)


def _write_text(drive: _Drive, cal: _Calib, poses_o: dict[str, np.ndarray], raw_root: Path,
                gt_dir: Path, cars: np.ndarray) -> None:
    ddir = raw_root / drive.folder
    stamps = [_stamp(drive.stamp0, t) for t in drive.times]
    for sub in ("image_02", "image_03", "velodyne_points", "oxts"):
        (ddir / sub / "timestamps.txt").write_text("\n".join(stamps) + "\n")
    for name, off in (("timestamps_start.txt", -0.0516), ("timestamps_end.txt", 0.0518)):
        (ddir / "velodyne_points" / name).write_text(
            "\n".join(_stamp(drive.stamp0, t + off) for t in drive.times) + "\n")
    (ddir / "oxts" / "dataformat.txt").write_text(OXTS_DATAFORMAT)
    for k, line in enumerate(_oxts_lines(drive, poses_o["T_w_imu"])):
        (ddir / "oxts" / "data" / f"{k:010d}.txt").write_text(line + "\n")
    # The knobs' per-frame values only where they are on (default files stay as they were).
    extra = {f"{key}_0{c}": v[c] for key, v in (("ramp_angle", drive.ramp),
                                                ("light_blobs", drive.blobs)) for c in v}
    np.savez(gt_dir / Path(drive.folder).name / "trajectory.npz", times=drive.times,
             K_02=cal.P_rect[2][:, :3], K_03=cal.P_rect[3][:, :3], gain_02=drive.gain[2],
             gain_03=drive.gain[3], T_w_cars=cars, **poses_o, **extra)


def _write_odometry(data: SyntheticKitti, drives: list[_Drive], cal: _Calib,
                    poses_o: list[dict[str, np.ndarray]]) -> None:
    for seq, folder in data.sequences.items():
        k = [d.folder for d in drives].index(folder)
        drive, sdir = drives[k], data.odometry_root / "sequences" / seq
        for sub in ("image_2", "image_3", "velodyne"):
            (sdir / sub).mkdir(parents=True, exist_ok=True)
        src = data.raw_root / folder
        for i in range(len(drive.times)):
            _link(src / "image_02" / "data" / f"{i:010d}.png", sdir / "image_2" / f"{i:06d}.png")
            _link(src / "image_03" / "data" / f"{i:010d}.png", sdir / "image_3" / f"{i:06d}.png")
            _link(src / "velodyne_points" / "data" / f"{i:010d}.bin",
                  sdir / "velodyne" / f"{i:06d}.bin")
        Tr = _rt(cal.R_rect_00, np.zeros(3)) @ cal.T_cam0_velo
        (sdir / "calib.txt").write_text(
            "".join(f"P{c}: {_fmt(cal.P_rect[c])}\n" for c in range(4)) + f"Tr: {_fmt(Tr[:3])}\n")
        (sdir / "times.txt").write_text("".join(f"{t:e}\n" for t in drive.times))
        T = poses_o[k]["T_w_cam0"]
        rel = np.linalg.inv(T[0]) @ T
        (data.odometry_root / "poses").mkdir(parents=True, exist_ok=True)
        (data.odometry_root / "poses" / f"{seq}.txt").write_text(
            "".join(_fmt(p[:3]) + "\n" for p in rel))


def _write_splits(data: SyntheticKitti, n_train: int, n_test: int) -> None:
    for p in (data.test_split, data.train_split, data.val_split):
        p.parent.mkdir(parents=True, exist_ok=True)
    data.test_split.write_text(
        "".join(f"{data.test_drive} {i:010d} l\n" for i in range(1, n_test - 1)))
    inner = list(range(1, n_train - 1))
    val = inner[5::10]
    drives = data.train_drives or (data.train_drive,)
    data.train_split.write_text(
        "".join(f"{d} {i} l\n" for d in drives for i in inner if i not in val))
    data.val_split.write_text("".join(f"{d} {i} l\n" for d in drives for i in val))


# ---------------------------------------------------------------------------------------------
# entry points
# ---------------------------------------------------------------------------------------------


SETTINGS_FILE = "synthetic.json"
_OUTPUTS = ("raw", "odometry", "splits", "gt", "inconsistency.json", SETTINGS_FILE)


def _claim(root: Path, settings: dict, overwrite: bool) -> None:
    """Refuse (or, with ``overwrite``, delete) a data set of other settings; record ours.

    Without this a second run into the same folder left the first run's frames of another size,
    date or length beside the new ones.
    """
    record = root / SETTINGS_FILE
    old = None
    if record.is_file():
        try:
            old = json.loads(record.read_text())
        except ValueError:
            old = {}
    present = [n for n in _OUTPUTS if (root / n).exists()]
    if present and old != settings:
        if not overwrite:
            if old is None:
                why = f"a data set without a record of its settings ({', '.join(present)})"
            else:
                diff = sorted(k for k in set(old) | set(settings) if old.get(k) != settings.get(k))
                why = "a data set of other settings: " + "; ".join(
                    f"{k} {_plain(old.get(k))} (now {_plain(settings.get(k))})" for k in diff)
            raise UserError(f"{root}: holds {why}; use another --out, or --overwrite to "
                            "replace it")
        for n in present:
            target = root / n
            shutil.rmtree(target) if target.is_dir() else target.unlink()
    root.mkdir(parents=True, exist_ok=True)
    tmp = root / (SETTINGS_FILE + ".tmp")
    tmp.write_text(json.dumps(settings, indent=2) + "\n")
    os.replace(tmp, record)


def _plain(v: object) -> str:
    if isinstance(v, list) and len(v) == 2 and all(isinstance(x, int) for x in v):
        return f"{v[0]}x{v[1]}"
    if isinstance(v, dict):
        return "{" + ", ".join(f"{k}={x}" for k, x in v.items()) + "}"
    return str(v)


def generate(out_dir: str | os.PathLike, frames: int = 200, seed: int = 0,
             size: tuple[int, int] = FULL_SIZE, test_frames: int | None = None,
             date: str = DATE, workers: int | None = None, lidar_azimuths: int | None = None,
             progress: bool = False,
             inconsistency: Inconsistency | None = None,
             overwrite: bool = False, passes: int = 1, streets: int = 1) -> SyntheticKitti:
    """Write a synthetic KITTI-format data set under ``out_dir`` (layout: module docstring).

    Args:
        out_dir: output directory (created). Its ``synthetic.json`` records the settings (all
            the arguments below but ``workers`` and ``progress``); generating into a folder that
            holds a data set made with other settings, or without a record, is a
            :class:`~examples.kitti.errors.UserError` unless ``overwrite``, which first deletes
            that data set (``raw/``, ``odometry/``, ``splits/``, ``gt/`` and the two JSON files;
            nothing else in ``out_dir``). The same settings regenerate the same bytes.
        frames: frames of the training drive (``<date>_drive_0001_sync``), at least 3.
        seed: everything (scene, trajectory, exposure, noise) is a function of the seed.
        size: image size (H, W); the intrinsics scale with it (fx = 721.5377 W / 1242).
        test_frames: frames of the test drive ``_0002_sync``; default ``max(5, frames // 4)``.
        date: the raw date folder name, ``YYYY_MM_DD``.
        workers: processes for rendering; default min(2, cpu count), and 1 (in-process) for
            drives of at most 16 frames in total where process start-up would dominate.
        lidar_azimuths: azimuth steps per LiDAR revolution (64 beams each); default 2083
            (0.17 deg, about 120k returns a scan as KITTI's HDL-64E) scaled down with the image
            width below 1242 px (at least 256), so tiny test sets stay fast.
        progress: show a tqdm progress bar.
        inconsistency: the photometric-inconsistency knobs (:class:`Inconsistency`: exposure
            model, exposure ramps, light blobs, moving cars); None = ``Inconsistency()``, the
            standard data. Recorded in ``inconsistency.json`` at the root.
        overwrite: replace a data set of other settings (see ``out_dir``).
        passes: drives through the training street, each of ``frames`` frames and in the
            training split: the first is ``_0001_sync``, the others ``_0003_sync``, ``_0004_sync``,
            ... drive the same street again with their own speed (covering the first's length
            x U(0.85, 1.15)), lane offset (U(-0.5, 0.5) m), sway, exposure and moving traffic.
            A street seen with several motions cannot tell a pose network its motion (one pass:
            every place comes with exactly one). 1 (the default) gives the standard data.
        streets: training streets, each driven ``passes`` times with ``frames`` frames a drive:
            the second street's drives come after the first's (``_0003_sync`` with one pass),
            each street with its own road, turns, buildings, parked cars and sun. A pose network
            that has seen one street can learn its places instead of its motion cues; more
            streets make that harder. 1 (the default) gives the standard data; the record in
            ``synthetic.json`` names ``streets`` only when it is not 1.

    Returns:
        A :class:`SyntheticKitti` with the paths and frame counts.

    Example:
        >>> import tempfile
        >>> d = generate(tempfile.mkdtemp(), frames=5, size=(32, 104), lidar_azimuths=256)
        >>> d.frames
        {'2011_09_26/2011_09_26_drive_0001_sync': 5, '2011_09_26/2011_09_26_drive_0002_sync': 5}
    """
    t_start = time.perf_counter()
    if inconsistency is None:
        inconsistency = Inconsistency()
    elif not isinstance(inconsistency, Inconsistency):
        raise TypeError("inconsistency: expected an Inconsistency or None, got "
                        f"{type(inconsistency).__name__}")
    # OpenCV's thread pool does not survive fork (a forked worker would wait for threads that
    # do not exist); the worker processes are the parallelism, so run OpenCV single-threaded.
    cv_threads = cv2.getNumThreads()
    cv2.setNumThreads(1)
    try:
        return _generate(out_dir, frames, seed, size, test_frames, date, workers,
                         lidar_azimuths, progress, inconsistency, t_start, overwrite, passes,
                         streets)
    finally:
        cv2.setNumThreads(cv_threads)


def _count(value: object, name: str) -> int:
    if isinstance(value, bool) or not isinstance(value, numbers.Integral) or value < 1:
        raise ValueError(f"{name} must be an integer >= 1, got {value!r}")
    return int(value)


def _generate(out_dir: str | os.PathLike, frames: int, seed: int, size: tuple[int, int],
              test_frames: int | None, date: str, workers: int | None,
              lidar_azimuths: int | None, progress: bool, inc: Inconsistency,
              t_start: float, overwrite: bool = False, passes: int = 1,
              streets: int = 1) -> SyntheticKitti:
    if frames < 3:
        raise ValueError(f"frames must be >= 3 (3-frame snippets), got {frames}")
    passes, streets = _count(passes, "passes"), _count(streets, "streets")
    test_frames = max(5, frames // 4) if test_frames is None else test_frames
    if test_frames < 3:
        raise ValueError(f"test_frames must be >= 3, got {test_frames}")
    H, W = int(size[0]), int(size[1])
    if H < 8 or W < 8:
        raise ValueError(f"size must be at least 8 x 8, got {size}")
    root = Path(out_dir)
    if lidar_azimuths is None:
        lidar_azimuths = max(256, round(2083 * min(1.0, W / FULL_SIZE[1])))
    record = {"frames": frames, "test_frames": test_frames, "seed": seed, "size": [H, W],
              "date": date, "lidar_azimuths": lidar_azimuths,
              "inconsistency": asdict(inc), "passes": passes}
    if streets != 1:   # one street: the record of the standard data, as before streets existed
        record["streets"] = streets
    _claim(root, record, overwrite)
    raw_root = root / "raw"
    date_dir = raw_root / date
    date_dir.mkdir(parents=True, exist_ok=True)
    cal = _calibration((H, W))
    _write_calib(cal, date_dir)
    drives = [_make_drive(seed, TRAIN_DRIVE, frames, date, (H, W), inc),
              _make_drive(seed, TEST_DRIVE, test_frames, date, (H, W), inc)]
    # Numbers after the test drive: the first street's further passes, then each new street's
    # first drive and its passes, so one street numbers its drives as it always did.
    number = TEST_DRIVE + 1
    for k in range(streets):
        first = drives[0]
        if k > 0:
            first = _make_drive(seed, number, frames, date, (H, W), inc)
            drives.append(first)
            number += 1
        for _ in range(1, passes):
            drives.append(_make_drive(seed, number, frames, date, (H, W), inc, street=first))
            number += 1
    (root / "inconsistency.json").write_text(json.dumps(asdict(inc), indent=2) + "\n")
    data = SyntheticKitti(
        root=root, raw_root=raw_root, date=date, calib_dir=date_dir,
        train_drive=drives[0].folder, test_drive=drives[1].folder,
        odometry_root=root / "odometry",
        sequences={s: drives[[TRAIN_DRIVE, TEST_DRIVE].index(n)].folder
                   for s, n in ODOMETRY_SEQUENCES.items()},
        test_split=root / "splits" / "eigen" / "test_files.txt",
        train_split=root / "splits" / "eigen_zhou" / "train_files.txt",
        val_split=root / "splits" / "eigen_zhou" / "val_files.txt",
        gt_dir=root / "gt", size=(H, W),
        frames={d.folder: len(d.times) for d in drives},
        train_drives=tuple(d.folder for d in drives if d.number != TEST_DRIVE))
    poses, poses_o = [], []
    for d in drives:
        ddir = raw_root / d.folder
        for sub in ("image_02/data", "image_03/data", "velodyne_points/data", "oxts/data"):
            (ddir / sub).mkdir(parents=True, exist_ok=True)
        (data.gt_dir / Path(d.folder).name).mkdir(parents=True, exist_ok=True)
        p = _poses(d, cal)
        poses.append(p)
        # The oxts world: scene frame shifted so the first IMU position is the origin.
        shift = _rt(np.eye(3), -d.origin)
        poses_o.append({k: shift @ v for k, v in p.items()})
        cars = np.stack([_car_poses(d.scene, t) for t in d.times])
        cars[..., :3, 3] -= d.origin
        _write_text(d, cal, poses_o[-1], raw_root, data.gt_dir, cars)

    _STATE.clear()
    _STATE.update(drives=drives, poses=poses, cal=cal, raw_root=raw_root, gt_dir=data.gt_dir,
                  seed=seed, elevation=np.deg2rad(LIDAR_ELEVATION_DEG), azimuths=lidar_azimuths,
                  inconsistency=inc,
                  vignette={2: _vignette(H, W, 0.35), 3: _vignette(H, W, 0.42)})
    tasks = [(k, i) for k, d in enumerate(drives) for i in range(len(d.times))]
    if workers is None:
        workers = 1 if len(tasks) <= 16 else min(2, os.cpu_count() or 1)
    bar = tqdm(total=len(tasks), desc="synthetic KITTI", unit="frame") \
        if progress and tqdm is not None else None
    try:
        if workers <= 1:
            for tk in tasks:
                _render_frame(tk)
                if bar is not None:
                    bar.update()
        else:
            with mp.get_context("fork").Pool(workers) as pool:
                for _ in pool.imap_unordered(_render_frame, tasks, chunksize=1):
                    if bar is not None:
                        bar.update()
    finally:
        if bar is not None:
            bar.close()
        _STATE.clear()
    _write_odometry(data, drives, cal, poses_o)
    _write_splits(data, frames, test_frames)
    return SyntheticKitti(**{**data.__dict__, "seconds": time.perf_counter() - t_start})


def _car_poses(scene: Scene, t: float) -> np.ndarray:
    """(m, 4, 4) world poses (scene frame) of the moving cars at time ``t``."""
    b = scene.boxes_at(t)
    sel = np.nonzero(b.moving)[0][: len(scene.cars.s0)]      # the body boxes come first
    T = np.tile(np.eye(4), (len(sel), 1, 1))
    T[:, :3, :3], T[:, :3, 3] = b.rot[sel], b.centre[sel] - np.array([0.0, 0.0, 0.75])
    return T


def main(argv: list[str] | None = None) -> None:
    """The command; a user error (a bad argument, an unwritable folder) is one line,
    ``error: <what>``, with exit code 2; ``--debug`` shows the traceback."""
    argv = sys.argv[1:] if argv is None else list(argv)
    with reported("--debug" in argv):
        _main(argv)


def build_parser() -> argparse.ArgumentParser:
    """The command line of ``python -m examples.kitti.synthetic``."""
    from examples.kitti import synthetic  # the package's docstring is the command's help

    doc = synthetic.__doc__ or ""
    ap = make_parser("python -m examples.kitti.synthetic", doc.split("\n\nor from Python")[0])
    ap.add_argument("--out", required=True, help="output directory")
    ap.add_argument("--frames", type=int, default=200, help="frames of the training drive")
    ap.add_argument("--test-frames", type=int, default=None,
                    help="frames of the test drive (default: max(5, frames // 4))")
    ap.add_argument("--seed", type=int, default=0,
                    help="seed of everything: scene, trajectory, exposure, noise")
    ap.add_argument("--size", type=int, nargs=2, metavar=("H", "W"), default=list(FULL_SIZE),
                    help="image size; the intrinsics scale with it")
    ap.add_argument("--workers", type=int, default=None,
                    help="rendering processes (default: min(2, cores); 1 for tiny data sets)")
    ap.add_argument("--date", default=DATE, help="raw date folder name, YYYY_MM_DD")
    ap.add_argument("--overwrite", action="store_true",
                    help="replace a data set of other settings in --out (refused otherwise)")
    ap.add_argument("--passes", type=int, default=1,
                    help="drives through the training street, each of --frames frames with "
                         "its own speed, lane offset and traffic (default 1)")
    ap.add_argument("--streets", type=int, default=1,
                    help="training streets, each driven --passes times (default 1); the extra "
                         "streets' drives are numbered after the first's")
    g = ap.add_argument_group("photometric inconsistency (see Inconsistency)")
    g.add_argument("--exposure", type=float, default=None, metavar="E",
                   help="per-frame gains i.i.d. within [1/(1+E), 1+E] (0: constant 1) instead "
                        "of the standard drift + auto-exposure steps (default: the standard "
                        "model)")
    g.add_argument("--exposure-gradient", type=float, default=0.0, metavar="G",
                   help="per-frame linear exposure ramp spanning [1-G, 1+G] in a random "
                        "direction, 0 <= G < 1")
    g.add_argument("--light-blobs", type=float, default=0.0, metavar="L",
                   help="3 soft light / shadow blobs a frame with gains 1 +- L, 0 <= L < 1")
    g.add_argument("--cars", choices=CAR_MODES, default="default",
                   help="moving cars: default, none, or many (3x)")
    add_common_flags(ap)
    return ap


def _main(argv: list[str]) -> None:
    ap = build_parser()
    args = ap.parse_args(argv)
    try:
        inc = Inconsistency(exposure=args.exposure, exposure_gradient=args.exposure_gradient,
                            light_blobs=args.light_blobs, cars=args.cars)
    except (TypeError, ValueError) as e:   # name the flag, not the field
        name, _, rest = str(e).partition(":")
        ap.error(f"--{name.replace('_', '-')}:{rest}")
    for name in ("passes", "streets"):
        if getattr(args, name) < 1:
            ap.error(f"--{name}: expected an integer >= 1, got {getattr(args, name)}")
    d = generate(args.out, frames=args.frames, seed=args.seed, size=tuple(args.size),
                 test_frames=args.test_frames, date=args.date, workers=args.workers,
                 progress=not args.no_progress, inconsistency=inc, overwrite=args.overwrite,
                 passes=args.passes, streets=args.streets)
    total = sum(d.frames.values())
    print(f"wrote {total} frames ({', '.join(f'{k}: {v}' for k, v in d.frames.items())}) at "
          f"{d.size[0]}x{d.size[1]} to {d.root} in {d.seconds:.1f} s")
