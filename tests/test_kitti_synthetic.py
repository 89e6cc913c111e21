"""Synthetic KITTI generator (package examples.kitti.synthetic): layout, geometry, determinism."""

from __future__ import annotations

import hashlib
import json
import time
from pathlib import Path

import cv2
import numpy as np
import pytest

from examples.kitti import formats as F
from examples.kitti.synthetic import Inconsistency, SyntheticKitti, _shading, generate, main

H, W = 64, 208
N = 12


CPU: dict[str, float] = {}


@pytest.fixture(scope="module")
def data(tmp_path_factory: pytest.TempPathFactory) -> SyntheticKitti:
    t0 = time.process_time()
    d = generate(tmp_path_factory.mktemp("ks") / "kitti", frames=N, test_frames=5,
                 size=(H, W), seed=0, workers=1)
    CPU["generate"] = time.process_time() - t0
    return d


def _traj(data: SyntheticKitti, drive: str) -> dict[str, np.ndarray]:
    with np.load(data.trajectory(drive)) as z:
        return dict(z)


def test_layout(data: SyntheticKitti) -> None:
    # CPU time (in-process, one worker): wall time on the shared CI machine is not ours.
    print(f"\ngenerate {N}+5 frames at {H}x{W}: {CPU['generate']:.2f} s CPU, "
          f"{data.seconds:.2f} s wall")
    assert CPU["generate"] < 5.0
    for name in ("calib_cam_to_cam.txt", "calib_velo_to_cam.txt", "calib_imu_to_velo.txt"):
        assert (data.calib_dir / name).is_file()
    for drive, n in ((data.train_drive, N), (data.test_drive, 5)):
        assert data.frames[drive] == n
        d = data.drive_dir(drive)
        for sub, ext in (("image_02", "png"), ("image_03", "png"),
                         ("velodyne_points", "bin"), ("oxts", "txt")):
            files = sorted((d / sub / "data").glob(f"*.{ext}"))
            assert [f.name for f in files] == [f"{i:010d}.{ext}" for i in range(n)]
            assert len((d / sub / "timestamps.txt").read_text().splitlines()) == n
        assert data.gt_frame(drive, n - 1).is_file() and data.trajectory(drive).is_file()
    for seq, drive in data.sequences.items():
        s = data.odometry_root / "sequences" / seq
        n = data.frames[drive]
        assert len(list((s / "image_2").glob("*.png"))) == n
        assert (s / "image_3" / f"{n - 1:06d}.png").is_file()
        assert (s / "calib.txt").is_file() and (s / "times.txt").is_file()
        assert (data.odometry_root / "poses" / f"{seq}.txt").is_file()
    assert data.train_drive.endswith("drive_0001_sync")
    assert data.test_drive.endswith("drive_0002_sync")


def test_images(data: SyntheticKitti) -> None:
    d = data.drive_dir(data.train_drive)
    means, stds = {2: [], 3: []}, []
    for i in range(N):
        for c in (2, 3):
            img = cv2.imread(str(d / f"image_0{c}" / "data" / f"{i:010d}.png"),
                             cv2.IMREAD_UNCHANGED)
            assert img.shape == (H, W, 3) and img.dtype == np.uint8
            means[c].append(img.mean())
            if c == 2:
                stds.append(img.std())
    assert min(stds) > 20   # textured, not flat
    g = _traj(data, data.train_drive)
    # Visible exposure changes: the gains vary by > 15 % and the mean brightness follows them.
    assert g["gain_02"].max() / g["gain_02"].min() > 1.15
    assert np.corrcoef(g["gain_02"], means[2])[0, 1] > 0.6
    assert not np.allclose(g["gain_02"], g["gain_03"])


def test_sift_finds_corners(data: SyntheticKitti) -> None:
    img = cv2.imread(str(data.drive_dir(data.train_drive) / "image_02" / "data" /
                         "0000000005.png"), cv2.IMREAD_GRAYSCALE)
    kp = cv2.SIFT_create().detect(img, None)
    assert len(kp) > 60, len(kp)   # at 64 x 208; thousands at full resolution


def test_moving_mask_and_depth(data: SyntheticKitti) -> None:
    seen = 0
    for i in range(N):
        with np.load(data.gt_frame(data.train_drive, i)) as z:
            depth, moving = z["depth"].astype(np.float32), z["moving"]
        assert depth.shape == moving.shape == (H, W) and moving.dtype == bool
        assert (depth >= 0).all() and (depth[moving] > 0).all()
        assert (depth[: H // 8] == 0).any()        # some sky at the top
        assert (depth[-H // 8:] > 0).all()         # road at the bottom
        seen += moving.sum()
    assert seen > 0   # the car ahead / oncoming cars are visible


def test_velodyne_gt_matches_dense_depth(data: SyntheticKitti) -> None:
    """Camera-z GT from the scan equals the rendered depth at the projected points (1 %), and
    velodyne x exceeds camera z by the scanner-to-camera offset the calibration predicts."""
    cal = F.read_calib_cam_to_cam(data.calib_dir / "calib_cam_to_cam.txt")
    velo = F.read_calib_rigid(data.calib_dir / "calib_velo_to_cam.txt")
    R = np.eye(4)
    R[:3, :3] = cal.R_rect[0]
    P = cal.P_rect[2] @ R @ velo.matrix
    for i in (2, 7):
        scan = F.read_velodyne(data.drive_dir(data.train_drive) / "velodyne_points" / "data"
                               / f"{i:010d}.bin")
        with np.load(data.gt_frame(data.train_drive, i)) as z:
            dense = z["depth"].astype(np.float64)
        # (a) At the exact projections: the dense depth interpolated there, where its 2x2
        # neighbourhood is one smooth surface (a pixel is ~3 % of depth on the near road at
        # this size, and the scanner sees around edges that the camera does not).
        p = np.c_[scan[:, :3].astype(np.float64), np.ones(len(scan))]
        q = p[p[:, 0] >= 0] @ P.T
        zc = q[:, 2]
        with np.errstate(divide="ignore", invalid="ignore"):
            u, v = q[:, 0] / zc, q[:, 1] / zc
            ok = (zc > 0) & (u >= 0) & (v >= 0) & (u < W - 1) & (v < H - 1)
        u, v, zc = u[ok], v[ok], zc[ok]
        x0, y0 = np.floor(u).astype(int), np.floor(v).astype(int)
        fx, fy = u - x0, v - y0
        nb = np.stack([dense[y0, x0], dense[y0, x0 + 1], dense[y0 + 1, x0], dense[y0 + 1, x0 + 1]])
        interp = ((1 - fy) * ((1 - fx) * nb[0] + fx * nb[1]) + fy * ((1 - fx) * nb[2] + fx * nb[3]))
        smooth = (nb.min(0) > 0) & (nb.max(0) < 1.05 * nb.min(0))
        rel = np.abs(zc - interp)[smooth] / interp[smooth]
        assert smooth.mean() > 0.5 and np.median(rel) < 2e-3
        assert np.mean(rel < 0.01) > 0.95, np.mean(rel < 0.01)
        # (b) The GT map itself: pixel (u, v) holds a point that projects within half a pixel of
        # (u + 1, v + 1) (the MATLAB offset), so its value lies in the dense depth's range there.
        gz = F.velodyne_to_depth_map(scan, cal, velo, cam=2, vel_depth=False)
        gx = F.velodyne_to_depth_map(scan, cal, velo, cam=2, vel_depth=True)
        vv, uu = np.nonzero(gz)
        keep = (uu + 1 < W) & (vv + 1 < H)
        cu, cv_ = uu[keep] + 1, vv[keep] + 1
        pad = np.pad(dense, 1, mode="edge")
        win = np.stack([pad[cv_ + dy, cu + dx] for dy in range(3) for dx in range(3)])
        val = gz[vv[keep], uu[keep]]
        inside = (val >= 0.99 * win.min(0)) & (val <= 1.01 * win.max(0))
        assert inside.mean() > 0.97, inside.mean()
        # Geometry: velodyne x - camera z = x - (r3 . X + t3) for the last row of
        # P_rect_02 · R_rect_00 · T_velo_to_cam (the camera is ~0.27 m ahead of the scanner).
        row = P[2]
        pts = scan[scan[:, 0] > 0, :3].astype(np.float64)
        pred = pts[:, 0] - (pts @ row[:3] + row[3])
        both = (gx > 0) & (gz > 0)
        diff = gx[both] - gz[both]
        assert abs(np.median(diff) - np.median(pred)) < 0.01
        assert np.all(np.abs(diff - np.median(pred)) < 0.3)
        assert 0.2 < np.median(diff) < 0.35


def test_poses_agree_with_trajectory(data: SyntheticKitti) -> None:
    for seq, drive in data.sequences.items():
        g = _traj(data, drive)
        oxts = F.oxts_to_poses(F.read_oxts_dir(data.drive_dir(drive)), "pykitti")
        np.testing.assert_allclose(oxts[:, :3, 3], g["T_w_imu"][:, :3, 3], atol=2e-3)
        np.testing.assert_allclose(oxts[:, :3, :3], g["T_w_imu"][:, :3, :3], atol=1e-9)
        odo = F.read_odometry_poses(data.odometry_root / "poses" / f"{seq}.txt")
        rel = np.linalg.inv(g["T_w_cam0"][0]) @ g["T_w_cam0"]
        np.testing.assert_allclose(odo, rel, atol=1e-4)
        # Camera poses follow from the IMU poses through the written calibration.
        c2c = F.read_calib_cam_to_cam(data.calib_dir / "calib_cam_to_cam.txt")
        v2c = F.read_calib_rigid(data.calib_dir / "calib_velo_to_cam.txt").matrix
        i2v = F.read_calib_rigid(data.calib_dir / "calib_imu_to_velo.txt").matrix
        Rr = np.eye(4)
        Rr[:3, :3] = c2c.R_rect[0]
        T2 = np.eye(4)
        T2[:3, 3] = np.linalg.solve(c2c.intrinsics(2), c2c.P_rect[2][:, 3])
        T_cam2_imu = T2 @ Rr @ v2c @ i2v
        np.testing.assert_allclose(g["T_w_cam2"], oxts @ np.linalg.inv(T_cam2_imu), atol=2e-3)
        # A smooth drive with turns and speed changes.
        p = g["T_w_imu"][:, :3, 3]
        speed = np.linalg.norm(np.diff(p, axis=0), axis=1) / np.diff(g["times"])
        assert 2.0 < speed.min() and speed.max() < 16.0
    g = _traj(data, data.train_drive)
    assert np.ptp(np.diff(np.linalg.norm(np.diff(g["T_w_imu"][:, :2, 3], axis=0), axis=1))) > 0


def test_lidar_is_64_beam(data: SyntheticKitti) -> None:
    g = _traj(data, data.train_drive)
    for i in (0, N - 1):
        scan = F.read_velodyne(data.drive_dir(data.train_drive) / "velodyne_points" / "data"
                               / f"{i:010d}.bin")
        el = np.rad2deg(np.arctan2(scan[:, 2], np.hypot(scan[:, 0], scan[:, 1])))
        assert el.max() < 2.05 and el.min() > -24.85
        assert len(np.unique(np.round(el, 2))) >= 60
        # Steep beams hit the flat road: one plane in the world, 1.73 m below the scanner.
        T = g["T_w_velo"][i]
        near = scan[(el < -18) & (np.abs(scan[:, 1]) < 1.2), :3].astype(np.float64)
        zw = near @ T[2, :3] + T[2, 3]
        assert len(zw) > 100 and np.std(zw) < 0.01
        assert T[2, 3] - np.median(zw) == pytest.approx(1.73, abs=0.03)


def _digest(root: Path) -> str:
    h = hashlib.sha256()
    for p in sorted(root.rglob("*")):
        if p.is_file():
            h.update(str(p.relative_to(root)).encode())
            h.update(p.read_bytes())
    return h.hexdigest()


def test_deterministic(tmp_path: Path) -> None:
    kw = dict(frames=3, test_frames=3, size=(32, 104), lidar_azimuths=256, workers=1)
    a = generate(tmp_path / "a", seed=5, **kw)
    b = generate(tmp_path / "b", seed=5, **kw)
    c = generate(tmp_path / "c", seed=6, **kw)
    assert _digest(a.root) == _digest(b.root)
    assert _digest(a.root) != _digest(c.root)


def test_bad_arguments(tmp_path: Path) -> None:
    with pytest.raises(ValueError, match="frames"):
        generate(tmp_path, frames=2)
    with pytest.raises(ValueError, match="size"):
        generate(tmp_path, frames=3, size=(4, 4))


# ---------------------------------------------------------------------------------------------
# photometric-inconsistency knobs (tiny sets, 6 + 3 frames at 32 x 104, cached per setting)
# ---------------------------------------------------------------------------------------------

TINY = dict(frames=6, test_frames=3, size=(32, 104), seed=0, lidar_azimuths=256, workers=1)
TRAJ_KEYS = {"times", "T_w_imu", "T_w_velo", "T_w_cam0", "T_w_cam2", "T_w_cam3", "K_02", "K_03",
             "gain_02", "gain_03", "T_w_cars"}


@pytest.fixture(scope="module")
def tiny(tmp_path_factory: pytest.TempPathFactory):
    """``tiny(**knobs)``: the tiny data set generated with ``Inconsistency(**knobs)``."""
    cache: dict = {}

    def get(**knobs) -> SyntheticKitti:
        key = tuple(sorted(knobs.items()))
        if key not in cache:
            out = tmp_path_factory.mktemp("inc") / "kitti"
            cache[key] = generate(out, inconsistency=Inconsistency(**knobs) if knobs else None,
                                  **TINY)
        return cache[key]

    return get


def _drives(d: SyntheticKitti) -> list[str]:
    return [d.train_drive, d.test_drive]


def _image(d: SyntheticKitti, drive: str, i: int, cam: int = 2) -> np.ndarray:
    return cv2.imread(str(d.drive_dir(drive) / f"image_0{cam}" / "data" / f"{i:010d}.png"),
                      cv2.IMREAD_UNCHANGED).astype(np.float64)


def _moving_pixels(d: SyntheticKitti) -> list[int]:
    out = []
    for drive in _drives(d):
        for i in range(d.frames[drive]):
            with np.load(d.gt_frame(drive, i)) as z:
                out.append(int(z["moving"].sum()))
    return out


def test_inconsistency_default_is_unchanged(tiny, tmp_path: Path) -> None:
    a = tiny()
    b = generate(tmp_path / "b", inconsistency=Inconsistency(
        exposure=None, exposure_gradient=0.0, light_blobs=0.0, cars="default"), **TINY)
    assert _digest(a.root) == _digest(b.root)
    for drive in _drives(a):
        assert set(_traj(a, drive)) == TRAJ_KEYS          # no new arrays in the default
    rec = json.loads((a.root / "inconsistency.json").read_text())
    assert rec == {"exposure": None, "exposure_gradient": 0.0, "light_blobs": 0.0,
                   "cars": "default"}
    assert Inconsistency(**rec) == Inconsistency()


def test_exposure_knob(tiny) -> None:
    flat = tiny(exposure=0)
    for drive in _drives(flat):
        g = _traj(flat, drive)
        assert (g["gain_02"] == 1.0).all() and (g["gain_03"] == 1.0).all()
    spread = []
    for e in (0.1, 0.5, 1.0):
        d = tiny(exposure=e)
        logs = []
        for drive in _drives(d):
            g = _traj(d, drive)
            for c in ("gain_02", "gain_03"):
                assert (g[c] >= 1 / (1 + e) - 1e-12).all() and (g[c] <= 1 + e + 1e-12).all()
                logs.append(np.log(g[c]))
            assert not np.allclose(g["gain_02"], g["gain_03"])   # own draws for the right camera
        spread.append(np.std(np.concatenate(logs)))
    assert spread[0] < spread[1] < spread[2]
    # The images follow the gains (the same scene and noise as the constant-gain set).
    d, drive = tiny(exposure=0.5), flat.train_drive
    g = _traj(d, drive)["gain_02"]
    ratio = [_image(d, drive, i).mean() / _image(flat, drive, i).mean() for i in range(6)]
    assert np.corrcoef(g, ratio)[0, 1] > 0.95


def _half_ratio_spread(d: SyntheticKitti) -> float:
    r = []
    for drive in _drives(d):
        for i in range(d.frames[drive]):
            img = _image(d, drive, i)
            r.append(np.log(img[:, : img.shape[1] // 2].mean() / img[:, img.shape[1] // 2:].mean()))
    return float(np.std(r))


def _check_shading(d: SyntheticKitti, ref: SyntheticKitti, gradient: float,
                   key: str) -> None:
    """Image / reference image is the recorded shading map (unsaturated pixels)."""
    for drive in _drives(d):
        rec = _traj(d, drive)
        for cam in (2, 3):
            for i in range(d.frames[drive]):
                a, b = _image(d, drive, i, cam), _image(ref, drive, i, cam)
                angle = rec[f"ramp_angle_0{cam}"][i] if key == "ramp_angle" else None
                blobs = rec[f"light_blobs_0{cam}"][i] if key == "light_blobs" else None
                m = _shading(*d.size, gradient, angle, blobs)[..., None] * np.ones(3)
                ok = (a > 20) & (a < 235) & (b > 20) & (b < 235)
                err = np.abs(a[ok] / b[ok] - m[ok])
                assert np.median(err) < 0.03, (drive, cam, i, np.median(err))


def test_exposure_gradient_knob(tiny) -> None:
    base, ramp = tiny(exposure=0), tiny(exposure=0, exposure_gradient=0.5)
    assert _half_ratio_spread(ramp) > 2 * _half_ratio_spread(base)
    for drive in _drives(ramp):
        a = _traj(ramp, drive)
        assert set(a) == TRAJ_KEYS | {"ramp_angle_02", "ramp_angle_03"}
        assert (np.abs(a["ramp_angle_02"]) <= np.pi).all()
    _check_shading(ramp, base, 0.5, "ramp_angle")


def test_light_blobs_knob(tiny) -> None:
    base, lit = tiny(exposure=0), tiny(exposure=0, light_blobs=0.5)
    for drive in _drives(lit):
        b = _traj(lit, drive)["light_blobs_02"]
        assert b.shape == (lit.frames[drive], 3, 4)
        assert set(np.abs(b[..., 3]).ravel()) == {0.5}
        assert ((b[..., 2] >= 0.1 * 104) & (b[..., 2] <= 0.25 * 104)).all()
    _check_shading(lit, base, 0.0, "light_blobs")


def test_knobs_draw_independently(tiny) -> None:
    both = tiny(exposure=0.5, exposure_gradient=0.3, light_blobs=0.4, cars="many")
    for drive in _drives(both):
        a = _traj(both, drive)
        np.testing.assert_array_equal(a["gain_02"], _traj(tiny(exposure=0.5), drive)["gain_02"])
        np.testing.assert_array_equal(
            a["ramp_angle_03"], _traj(tiny(exposure=0, exposure_gradient=0.5), drive)["ramp_angle_03"])
        np.testing.assert_array_equal(
            a["light_blobs_02"][..., :3],
            _traj(tiny(exposure=0, light_blobs=0.5), drive)["light_blobs_02"][..., :3])
        np.testing.assert_array_equal(a["T_w_imu"], _traj(tiny(), drive)["T_w_imu"])


def test_cars_knob(tiny) -> None:
    default, none, many = tiny(), tiny(cars="none"), tiny(cars="many")
    assert sum(_moving_pixels(none)) == 0
    assert sum(_moving_pixels(many)) > 1.1 * sum(_moving_pixels(default)) > 0
    for drive in _drives(default):
        g0, gn, gm = _traj(default, drive), _traj(none, drive), _traj(many, drive)
        n, m = g0["T_w_cars"].shape[:2]
        assert gn["T_w_cars"].shape == (n, 0, 4, 4) and gm["T_w_cars"].shape == (n, 3 * m, 4, 4)
        # The rest of the drive is the same, and the static scene looks the same.
        np.testing.assert_array_equal(gn["T_w_imu"], g0["T_w_imu"])
        np.testing.assert_array_equal(gm["gain_02"], g0["gain_02"])
        with np.load(default.gt_frame(drive, 1)) as z0, np.load(none.gt_frame(drive, 1)) as zn:
            np.testing.assert_array_equal(z0["depth"][~z0["moving"]], zn["depth"][~z0["moving"]])
        # No car in the ego vehicle's footprint; the cars ahead in its lane stay > 9 m ahead.
        for i in range(n):
            T = g0["T_w_imu"][i]
            loc = (gm["T_w_cars"][i, :, :3, 3] - T[:3, 3]) @ T[:3, :3]   # x forward, y left
            assert ((np.abs(loc[:, 0]) > 4.2) | (np.abs(loc[:, 1]) > 2.0)).all()
            assert (loc[np.abs(loc[:, 1]) < 1.0, 0] > 9.0).all()


def test_inconsistency_bad_values(tmp_path: Path) -> None:
    for kw, err, name in (
            (dict(exposure=-1), ValueError, "exposure: expected a number >= 0, got -1"),
            (dict(exposure=float("nan")), ValueError, "exposure"),
            (dict(exposure="0.5"), TypeError, "exposure"),
            (dict(exposure=True), TypeError, "exposure"),
            (dict(exposure_gradient=1.0), ValueError, "exposure_gradient"),
            (dict(exposure_gradient=-0.1), ValueError, "exposure_gradient"),
            (dict(exposure_gradient=None), TypeError, "exposure_gradient"),
            (dict(light_blobs=1.5), ValueError, "light_blobs"),
            (dict(light_blobs=[0.1]), TypeError, "light_blobs"),
            (dict(cars="lots"), ValueError, "cars"),
            (dict(cars=3), TypeError, "cars")):
        with pytest.raises(err, match=f"^{name}"):
            Inconsistency(**kw)
    with pytest.raises(TypeError, match="^inconsistency"):
        generate(tmp_path, frames=3, inconsistency={"exposure": 0.5})
    assert Inconsistency(exposure=np.float32(0.5), light_blobs=0).light_blobs == 0.0


def test_cli_knobs(tmp_path: Path, capsys: pytest.CaptureFixture) -> None:
    out = tmp_path / "cli"
    main(["--out", str(out), "--frames", "3", "--test-frames", "3", "--size", "32", "104",
          "--workers", "1", "--exposure", "0", "--exposure-gradient", "0.3",
          "--light-blobs", "0.2", "--cars", "none"])
    rec = json.loads((out / "inconsistency.json").read_text())
    assert rec == {"exposure": 0.0, "exposure_gradient": 0.3, "light_blobs": 0.2, "cars": "none"}
    drive = "2011_09_26_drive_0001_sync"
    with np.load(out / "gt" / drive / "trajectory.npz") as z:
        assert (z["gain_02"] == 1).all() and z["T_w_cars"].shape[1] == 0
        assert z["ramp_angle_02"].shape == (3,) and z["light_blobs_03"].shape == (3, 3, 4)
    with np.load(out / "gt" / drive / "0000000001.npz") as z:
        assert not z["moving"].any()
    capsys.readouterr()
    with pytest.raises(SystemExit):
        main(["--out", str(tmp_path / "bad"), "--exposure-gradient", "1.5"])
    assert "--exposure-gradient: expected a number >= 0 and < 1" in capsys.readouterr().err
    with pytest.raises(SystemExit):
        main(["--out", str(tmp_path / "bad"), "--cars", "lots"])
    assert not (tmp_path / "bad").exists()
    with pytest.raises(SystemExit):
        main(["--help"])
    text = capsys.readouterr().out
    for flag in ("--exposure E", "--exposure-gradient G", "--light-blobs L", "--cars"):
        assert flag in text
    assert text.count("(default:") >= 4
    flat = " ".join(text.split())
    assert "--size H W" in flat and "--no-progress" in flat and "(default: 375 1242)" in flat
    for markup in ("::", ":class:", "``"):
        assert markup not in text, markup
    from examples.kitti.synthetic import build_parser

    for a in build_parser()._actions:
        assert a.help or not a.option_strings, f"{a.option_strings} has no help text"


# ---------------------------------------------------------------------------------------------
# settings recorded: no stale frames of another data set
# ---------------------------------------------------------------------------------------------


def test_other_settings_refused_or_replaced(tmp_path: Path) -> None:
    # Before: a second run with another size and fewer frames left the first run's frames (of
    # the old size) beside the new ones. Now: refused, naming the settings; --overwrite
    # replaces the whole data set.
    from examples.kitti.errors import UserError

    small = dict(test_frames=3, seed=0, lidar_azimuths=256, workers=1)
    first = generate(tmp_path, frames=5, size=(32, 104), **small)
    rec = json.loads((tmp_path / "synthetic.json").read_text())
    assert rec["size"] == [32, 104] and rec["frames"] == 5 and rec["inconsistency"]["cars"]
    digest = _digest(tmp_path)
    generate(tmp_path, frames=5, size=(32, 104), **small)   # same settings: the same bytes
    assert _digest(tmp_path) == digest
    with pytest.raises(UserError, match=r"holds a data set of other settings: frames 5 \(now "
                                        r"4\); size 32x104 \(now 24x80\); use another --out"):
        generate(tmp_path, frames=4, size=(24, 80), **small)
    assert _digest(tmp_path) == digest   # nothing touched
    (tmp_path / "notes.txt").write_text("mine")
    d = generate(tmp_path, frames=4, size=(24, 80), overwrite=True, **small)
    pngs = sorted((d.drive_dir(d.train_drive) / "image_02" / "data").glob("*.png"))
    assert len(pngs) == 4 and first.frames[first.train_drive] == 5
    assert {cv2.imread(str(p)).shape[:2] for p in pngs} == {(24, 80)}
    assert len(list((d.gt_dir / Path(d.train_drive).name).glob("0*.npz"))) == 4
    assert (tmp_path / "notes.txt").read_text() == "mine"   # only the data set is replaced
    with pytest.raises(UserError, match=r"date 2011_09_26 \(now 2011_09_28\)"):
        generate(tmp_path, frames=4, size=(24, 80), date="2011_09_28", **small)


def test_unrecorded_data_set_refused(tmp_path: Path) -> None:
    from examples.kitti.errors import UserError

    small = dict(frames=3, test_frames=3, size=(24, 80), lidar_azimuths=256, workers=1)
    generate(tmp_path, **small)
    (tmp_path / "synthetic.json").unlink()   # e.g. a data set of an older version
    with pytest.raises(UserError, match=r"without a record of its settings \(raw, odometry"):
        generate(tmp_path, **small)
    generate(tmp_path, overwrite=True, **small)
    assert (tmp_path / "synthetic.json").is_file()


# ---------------------------------------------------------------------------------------------
# repeated passes through the training street
# ---------------------------------------------------------------------------------------------


def _files(root: Path, drive: str) -> dict[str, bytes]:
    out = {}
    for base in (root / "raw" / drive, root / "gt" / Path(drive).name):
        for p in sorted(base.rglob("*")):
            if p.is_file():
                out[str(p.relative_to(root))] = p.read_bytes()
    return out


def test_passes(tiny, tmp_path: Path) -> None:
    one = tiny()
    two = generate(tmp_path / "two", passes=2, **TINY)
    again = "2011_09_26/2011_09_26_drive_0003_sync"
    assert one.train_drives == (one.train_drive,)
    assert two.train_drives == (two.train_drive, again)
    assert two.frames[again] == TINY["frames"]
    assert json.loads((two.root / "synthetic.json").read_text())["passes"] == 2
    # The first pass and the test drive are the standard data, byte for byte.
    for drive in (one.train_drive, one.test_drive):
        assert _files(one.root, drive) == _files(two.root, drive)
    # Both passes are in the training split (the same frame numbers), none in the test split.
    lines = two.train_split.read_text().splitlines()
    firsts = [ln.split()[1] for ln in lines if ln.startswith(two.train_drive + " ")]
    seconds = [ln.split()[1] for ln in lines if ln.startswith(again + " ")]
    assert firsts == seconds and len(firsts) + len(seconds) == len(lines)
    assert firsts == [ln.split()[1] for ln in one.train_split.read_text().splitlines()]
    assert again not in two.test_split.read_text()
    # The second pass drives the same street with another motion: positions near the first
    # pass's path (lane offset + sway < 1 m), the length within 0.85-1.15x, other steps.
    a, b = _traj(two, two.train_drive), _traj(two, again)
    pa, pb = a["T_w_imu"][:, :3, 3], b["T_w_imu"][:, :3, 3]
    dense = np.concatenate([np.linspace(pa[i], pa[i + 1], 50) for i in range(len(pa) - 1)])
    lateral = np.min(np.linalg.norm(pb[:, None, :2] - dense[None, :, :2], axis=-1), axis=1)
    inside = np.linalg.norm(pb[:, :2] - pb[0, :2], axis=1) < 0.9 * np.linalg.norm(
        pa[-1, :2] - pa[0, :2])
    assert (lateral[inside] < 1.0).all()
    la, lb = (np.linalg.norm(np.diff(p, axis=0), axis=1).sum() for p in (pa, pb))
    assert 0.8 < lb / la < 1.2
    assert np.abs(np.diff(pa, axis=0) - np.diff(pb, axis=0)).max() > 5e-3
    assert not np.array_equal(a["gain_02"], b["gain_02"])
    # Its traffic is its own: no car in its footprint, cars in its lane stay > 9 m ahead.
    for i in range(len(pb)):
        T = b["T_w_imu"][i]
        loc = (b["T_w_cars"][i, :, :3, 3] - T[:3, 3]) @ T[:3, :3]
        assert ((np.abs(loc[:, 0]) > 4.2) | (np.abs(loc[:, 1]) > 2.0)).all()
        assert (loc[np.abs(loc[:, 1]) < 1.0, 0] > 9.0).all()


def test_streets(tiny, tmp_path: Path) -> None:
    one = tiny()
    two = generate(tmp_path / "two", streets=2, **TINY)
    other = "2011_09_26/2011_09_26_drive_0003_sync"
    assert two.train_drives == (two.train_drive, other)
    assert two.frames[other] == TINY["frames"]
    record = json.loads((two.root / "synthetic.json").read_text())
    assert record["streets"] == 2 and record["passes"] == 1
    assert "streets" not in json.loads((one.root / "synthetic.json").read_text())
    for drive in (one.train_drive, one.test_drive):
        assert _files(one.root, drive) == _files(two.root, drive)
    lines = two.train_split.read_text().splitlines()
    firsts = [ln.split()[1] for ln in lines if ln.startswith(two.train_drive + " ")]
    seconds = [ln.split()[1] for ln in lines if ln.startswith(other + " ")]
    assert firsts == seconds and len(firsts) + len(seconds) == len(lines)
    assert other not in two.test_split.read_text()
    # Another street: its own turns (the heading's change over the drive) and its own pictures.
    a, b = _traj(two, two.train_drive), _traj(two, other)
    assert not np.allclose(a["T_w_imu"][:, :3, :3], b["T_w_imu"][:, :3, :3], atol=1e-3)
    img = "image_02/data/0000000000.png"
    assert (two.raw_root / two.train_drive / img).read_bytes() != \
        (two.raw_root / other / img).read_bytes()
    # Two streets of two passes: the first street's second pass, then the second street's two.
    both = generate(tmp_path / "both", streets=2, passes=2, **TINY)
    names = [d.rsplit("_", 2)[1] for d in both.train_drives]
    assert names == ["0001", "0003", "0004", "0005"]
    assert _files(both.root, both.train_drives[1]) == _files(
        generate(tmp_path / "pass", passes=2, **TINY).root, both.train_drives[1])
    c, d = _traj(both, both.train_drives[2]), _traj(both, both.train_drives[3])
    pc, pd = c["T_w_imu"][:, :3, 3], d["T_w_imu"][:, :3, 3]
    assert np.linalg.norm(pc[:, :2] - pd[:, :2], axis=1).max() < 3.0   # the same street again


@pytest.mark.parametrize("knob", ["passes", "streets"])
def test_drive_counts_bad_values(knob: str, tmp_path: Path, capsys: pytest.CaptureFixture) -> None:
    for bad in (0, -1, 1.5, True, "2"):
        with pytest.raises(ValueError, match=knob):
            generate(tmp_path / "bad", **{knob: bad}, **TINY)
    assert not (tmp_path / "bad").exists()
    with pytest.raises(SystemExit):
        main(["--out", str(tmp_path / "bad"), f"--{knob}", "0"])
    assert f"--{knob}: expected an integer >= 1, got 0" in capsys.readouterr().err
