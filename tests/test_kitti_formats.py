"""KITTI readers (examples/kitti/formats.py) on generated files and on hand-written bad files."""

from __future__ import annotations

from pathlib import Path

import numpy as np
import pytest
from hypothesis import given
from hypothesis import strategies as st

from examples.kitti import formats as F
from examples.kitti.synthetic import SyntheticKitti, generate
from tests.reference.kitti_ref import depth_map_ref

H, W = 48, 156


@pytest.fixture(scope="module")
def data(tmp_path_factory: pytest.TempPathFactory) -> SyntheticKitti:
    return generate(tmp_path_factory.mktemp("kf") / "kitti", frames=6, test_frames=5,
                    size=(H, W), seed=3, workers=1)


def _write(tmp_path: Path, name: str, text: str) -> Path:
    p = tmp_path / name
    p.write_text(text)
    return p


# ------------------------------------------------------------------------------ calibration


def test_cam_to_cam_generated(data: SyntheticKitti) -> None:
    c = F.read_calib_cam_to_cam(data.calib_dir / "calib_cam_to_cam.txt")
    assert c.image_size(2) == (H, W) and c.image_size(3) == (H, W)
    K = c.intrinsics(2)
    assert K[0, 0] == pytest.approx(721.5377 * W / 1242, rel=1e-5)
    assert K[1, 1] == pytest.approx(721.5377 * H / 375, rel=1e-5)
    for cam in range(4):
        R = c.R_rect[cam]
        np.testing.assert_allclose(R @ R.T, np.eye(3), atol=1e-5)
        assert c.K[cam].shape == (3, 3) and c.T[cam].shape == (3,)
    # Stereo baseline between the colour cameras is KITTI's ~0.53 m.
    b = (c.P_rect[2][0, 3] - c.P_rect[3][0, 3]) / K[0, 0]
    assert 0.5 < b < 0.56


def test_rigid_calibs_generated(data: SyntheticKitti) -> None:
    v = F.read_calib_rigid(data.calib_dir / "calib_velo_to_cam.txt")
    i = F.read_calib_rigid(data.calib_dir / "calib_imu_to_velo.txt")
    for c in (v, i):
        assert c.matrix.shape == (4, 4)
        np.testing.assert_allclose(c.R @ c.R.T, np.eye(3), atol=1e-5)
    # Velodyne x (forward) is camera z; the camera sits ~0.27 m ahead of the scanner.
    assert v.R[2, 0] == pytest.approx(1.0, abs=1e-3) and v.T[2] == pytest.approx(-0.27, abs=0.01)
    cam_in_velo = -v.R.T @ v.T
    assert cam_in_velo[0] == pytest.approx(0.27, abs=0.01)


def test_odometry_calib_matches_raw(data: SyntheticKitti) -> None:
    o = F.read_odometry_calib(data.odometry_root / "sequences" / "00" / "calib.txt")
    c = F.read_calib_cam_to_cam(data.calib_dir / "calib_cam_to_cam.txt")
    v = F.read_calib_rigid(data.calib_dir / "calib_velo_to_cam.txt")
    for cam in range(4):
        np.testing.assert_array_equal(o.P[cam], c.P_rect[cam])
    R = np.eye(4)
    R[:3, :3] = c.R_rect[0]
    np.testing.assert_allclose(o.Tr, R @ v.matrix, atol=1e-6)


def test_calib_malformed(tmp_path: Path) -> None:
    p = _write(tmp_path, "calib_velo_to_cam.txt", "calib_time: x\nR: 1 0 0 0 1 0 0 0 1\nT: 1 2\n")
    with pytest.raises(F.KittiFormatError, match=r"calib_velo_to_cam.txt:3: T: expected 3"):
        F.read_calib_rigid(p)
    p = _write(tmp_path, "bad.txt", "R: 1 0 0 0 1 0 0 0 1\nT: 1 2 abc\n")
    with pytest.raises(F.KittiFormatError, match=r"bad.txt:2: T: expected numbers"):
        F.read_calib_rigid(p)
    p = _write(tmp_path, "nokey.txt", "R: 1 0 0 0 1 0 0 0 1\n")
    with pytest.raises(F.KittiFormatError, match=r"nokey.txt: missing key 'T'"):
        F.read_calib_rigid(p)
    p = _write(tmp_path, "nocolon.txt", "R 1 0 0\n")
    with pytest.raises(F.KittiFormatError, match=r"nocolon.txt:1: expected 'key: values'"):
        F.read_calib_file(p)
    p = _write(tmp_path, "notrot.txt", "R: 2 0 0 0 1 0 0 0 1\nT: 0 0 0\n")
    with pytest.raises(F.KittiFormatError, match=r"notrot.txt:1: R is not a rotation"):
        F.read_calib_rigid(p)
    p = _write(tmp_path, "c2c.txt", "P_rect_00: 1 2 3\n")
    with pytest.raises(F.KittiFormatError, match=r"c2c.txt:1: P_rect_00: expected 12"):
        F.read_calib_cam_to_cam(p)
    with pytest.raises(FileNotFoundError, match="missing.txt"):
        F.read_calib_cam_to_cam(tmp_path / "missing.txt")
    p = _write(tmp_path, "calib.txt", "P0: " + " ".join(["1"] * 12) + "\n")
    with pytest.raises(F.KittiFormatError, match=r"calib.txt: missing key 'P1'"):
        F.read_odometry_calib(p)


# ------------------------------------------------------------------------------ sensors


def test_velodyne(data: SyntheticKitti, tmp_path: Path) -> None:
    scan = F.read_velodyne(data.drive_dir(data.train_drive) / "velodyne_points" / "data"
                           / "0000000002.bin")
    assert scan.dtype == np.float32 and scan.ndim == 2 and scan.shape[1] == 4
    assert len(scan) > 1000 and ((scan[:, 3] >= 0) & (scan[:, 3] <= 1)).all()
    bad = tmp_path / "0000000000.bin"
    bad.write_bytes(np.zeros(7, np.float32).tobytes())
    with pytest.raises(F.KittiFormatError, match=r"0000000000.bin: size 28 bytes"):
        F.read_velodyne(bad)
    with pytest.raises(FileNotFoundError, match="nope.bin"):
        F.read_velodyne(tmp_path / "nope.bin")


def test_oxts(data: SyntheticKitti, tmp_path: Path) -> None:
    packets = F.read_oxts_dir(data.drive_dir(data.train_drive))
    assert len(packets) == 6
    p = packets[0]
    assert 48 < p.lat < 50 and 8 < p.lon < 9 and isinstance(p.navstat, int)
    assert p.vf > 1.0   # driving forward
    line = " ".join(["1.0"] * 29)
    bad = _write(tmp_path, "0000000000.txt", line + "\n")
    with pytest.raises(F.KittiFormatError, match=r"0000000000.txt:1: oxts packet: expected 30"):
        F.read_oxts(bad)
    bad = _write(tmp_path, "0000000001.txt", "\n" + line + " x\n")
    with pytest.raises(F.KittiFormatError, match=r"0000000001.txt:2: oxts packet: expected num"):
        F.read_oxts(bad)


def test_oxts_poses_devkit_vs_pykitti(data: SyntheticKitti) -> None:
    packets = F.read_oxts_dir(data.drive_dir(data.train_drive))
    py = F.oxts_to_poses(packets, "pykitti")
    dk = F.oxts_to_poses(packets, "devkit")
    np.testing.assert_allclose(py[0, :3, 3], 0.0, atol=1e-9)
    np.testing.assert_allclose(dk[0], np.eye(4), atol=1e-9)
    # Same motion: devkit = inv(pykitti[0]) @ pykitti.
    np.testing.assert_allclose(dk, np.linalg.inv(py[0]) @ py, atol=1e-7)
    with pytest.raises(ValueError, match="origin"):
        F.oxts_to_poses(packets, "first")


def test_odometry_poses(data: SyntheticKitti, tmp_path: Path) -> None:
    T = F.read_odometry_poses(data.odometry_root / "poses" / "00.txt")
    assert T.shape == (6, 4, 4)
    np.testing.assert_allclose(T[0], np.eye(4), atol=1e-6)
    assert T[-1, 2, 3] > 1.0   # moving forward along camera z
    bad = _write(tmp_path, "05.txt", " ".join(["0"] * 12) + "\n\n1 2 3\n")
    with pytest.raises(F.KittiFormatError, match=r"05.txt:3: pose: expected 12 values, got 3"):
        F.read_odometry_poses(bad)


def test_timestamps(data: SyntheticKitti, tmp_path: Path) -> None:
    d = data.drive_dir(data.train_drive)
    raw = F.read_timestamps(d / "image_02" / "timestamps.txt")
    odo = F.read_timestamps(data.odometry_root / "sequences" / "00" / "times.txt")
    assert raw.shape == odo.shape == (6,)
    np.testing.assert_allclose(raw - raw[0], odo, atol=1e-5)
    assert np.all(np.diff(raw) > 0.09) and np.all(np.diff(raw) < 0.12)
    p = _write(tmp_path, "timestamps.txt", "2011-09-26 13:02:25.000000000\n"
                                           "2011-09-26 13:02:25.5\n")
    np.testing.assert_allclose(np.diff(F.read_timestamps(p)), [0.5])
    p = _write(tmp_path, "bad_ts.txt", "2011-09-26 13:02:25.1\n2011-09-26 25:02:25.1\n")
    with pytest.raises(F.KittiFormatError, match=r"bad_ts.txt:2: bad timestamp"):
        F.read_timestamps(p)
    p = _write(tmp_path, "times.txt", "0.0\nfoo\n")
    with pytest.raises(F.KittiFormatError, match=r"times.txt:2: time: expected numbers"):
        F.read_timestamps(p)


# ------------------------------------------------------------------------------ splits


def test_splits(data: SyntheticKitti, tmp_path: Path) -> None:
    test = F.read_split(data.test_split)
    train = F.read_split(data.train_split) + F.read_split(data.val_split)
    assert {e.folder for e in test} == {data.test_drive}
    assert {e.folder for e in train} == {data.train_drive}
    assert [e.frame for e in test] == [1, 2, 3]
    assert sorted(e.frame for e in train) == [1, 2, 3, 4]
    e = test[0]
    assert e.image_path(data.raw_root).is_file() and e.velodyne_path(data.raw_root).is_file()
    assert e.camera == 2 and e.date == data.date
    out = tmp_path / "rt.txt"
    F.write_split(out, test)
    assert F.read_split(out) == test
    sfm = _write(tmp_path, "test_files_eigen.txt",
                 "2011_09_26/2011_09_26_drive_0002_sync/image_02/data/0000000069.png\n"
                 "2011_09_26/2011_09_26_drive_0002_sync/image_03/data/0000000070.png\n")
    assert F.read_split(sfm) == [F.SplitEntry("2011_09_26/2011_09_26_drive_0002_sync", 69, "l"),
                                 F.SplitEntry("2011_09_26/2011_09_26_drive_0002_sync", 70, "r")]
    bad = _write(tmp_path, "split.txt", "2011_09_26/x_sync 1 l\n2011_09_26/x_sync one l\n")
    with pytest.raises(F.KittiFormatError, match=r"split.txt:2: frame 'one'"):
        F.read_split(bad)
    bad = _write(tmp_path, "split2.txt", "2011_09_26/x_sync 1 l extra\n")
    with pytest.raises(F.KittiFormatError, match=r"split2.txt:1: expected"):
        F.read_split(bad)
    bad = _write(tmp_path, "split3.txt", "2011_09_26/x_sync 1 c\n")
    with pytest.raises(F.KittiFormatError, match=r"split3.txt:1: side"):
        F.read_split(bad)


# ------------------------------------------------------------------------------ GT depth


@given(seed=st.integers(0, 2**31 - 1), vel_depth=st.booleans(), n=st.integers(0, 300))
def test_depth_map_matches_loop_reference(seed: int, vel_depth: bool, n: int) -> None:
    rng = np.random.default_rng(seed)
    h, w = 9, 17
    # Points around the camera, including behind (x < 0), out of view, and many duplicates.
    pts = np.concatenate([rng.uniform([-5, -8, -3], [30, 8, 3], (n, 3)),
                          rng.uniform(0, 1, (n, 1))], 1).astype(np.float32)
    K = np.array([[8.0, 0, 8.2], [0, 8.0, 4.1], [0, 0, 1]])
    P = np.hstack([K, (K @ rng.normal(0, 0.3, 3))[:, None]])
    ang = rng.normal(0, 0.05, 3)
    Rr = _rot(ang)
    perm = np.array([[0.0, -1, 0], [0, 0, -1], [1, 0, 0]])
    Rv, Tv = _rot(-ang[::-1]) @ perm, rng.normal(0, 0.3, 3)
    S = np.array([w, h], float)
    cal = F.CamToCamCalib({c: P for c in range(4)}, {c: Rr for c in range(4)},
                          {c: S for c in range(4)}, *({c: None for c in range(4)},) * 5)
    got = F.velodyne_to_depth_map(pts, cal, F.RigidCalib(Rv, Tv), cam=2, vel_depth=vel_depth)
    ref = depth_map_ref(pts, P, Rr, Rv, Tv, h, w, vel_depth)
    np.testing.assert_allclose(got, ref, rtol=1e-12, atol=1e-12)


def _rot(w: np.ndarray) -> np.ndarray:
    th = np.linalg.norm(w)
    k = w / th
    Kx = np.array([[0, -k[2], k[1]], [k[2], 0, -k[0]], [-k[1], k[0], 0]])
    return np.eye(3) + np.sin(th) * Kx + (1 - np.cos(th)) * Kx @ Kx


def test_depth_map_bad_input(data: SyntheticKitti) -> None:
    c = F.read_calib_cam_to_cam(data.calib_dir / "calib_cam_to_cam.txt")
    v = F.read_calib_rigid(data.calib_dir / "calib_velo_to_cam.txt")
    with pytest.raises(ValueError, match="points"):
        F.velodyne_to_depth_map(np.zeros((4, 5)), c, v)
    with pytest.raises(ValueError, match="cam"):
        F.velodyne_to_depth_map(np.zeros((4, 4)), c, v, cam=4)


def test_export_gt_depth_cli(data: SyntheticKitti, tmp_path: Path) -> None:
    out = tmp_path / "gt_depths.npz"
    F.main(["export-gt", "--data", str(data.raw_root), "--split", str(data.test_split),
            "--out", str(out)])
    gt = np.load(out, allow_pickle=True)["data"]
    entries = F.read_split(data.test_split)
    assert len(gt) == len(entries)
    for g, e in zip(gt, entries, strict=True):
        assert g.dtype == np.float32 and g.shape == (H, W)
        ref = F.velodyne_depth_map(data.raw_root, e.folder, f"{e.frame:010d}", "02")
        np.testing.assert_array_equal(g, ref.astype(np.float32))
        assert (g > 0).mean() > 0.05
    F.main(["export-gt", "--data", str(data.raw_root), "--split", str(data.test_split),
            "--out", str(out), "--camera-z"])
    gz = np.load(out, allow_pickle=True)["data"]
    both = (gz[0] > 0) & (gt[0] > 0)
    assert both.any() and np.median(gt[0][both] - gz[0][both]) > 0.2   # velodyne 0.27 m behind
