"""KITTI readers (examples/kitti/formats.py) on generated files and on hand-written bad files."""

from __future__ import annotations

from pathlib import Path

import numpy as np
import pytest
from hypothesis import given
from hypothesis import strategies as st

from examples.kitti import formats as F
from examples.kitti.synthetic import SyntheticKitti, generate
from tests.reference.common import rodrigues
from tests.reference.kitti_ref import depth_map_ref, md2_generate_depth_map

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


def _with_line(path: Path, key: str, values: str) -> int:
    """Replace the line of ``key`` in a calibration file; returns its 1-based line number."""
    lines = path.read_text().splitlines()
    i = next(i for i, ln in enumerate(lines) if ln.startswith(f"{key}:"))
    lines[i] = f"{key}: {values}"
    path.write_text("\n".join(lines) + "\n")
    return i + 1


def _c2c(data: SyntheticKitti, tmp_path: Path) -> Path:
    p = tmp_path / "calib_cam_to_cam.txt"
    p.write_text((data.calib_dir / "calib_cam_to_cam.txt").read_text())
    return p


@pytest.mark.parametrize("key, values, what", [
    ("P_rect_02", "0 0 70 0 0 60 20 0 0 0 1 0", "focal lengths must be positive, got fx=0"),
    ("P_rect_03", "60 0 70 0 0 -60 20 0 0 0 1 0", "focal lengths must be positive"),
    ("P_rect_02", "60 0 900 0 0 60 20 0 0 0 1 0", "principal point (900, 20) outside the 156x48"),
    ("P_rect_00", "60 0 70 0 0 60 -3 0 0 0 1 0", "principal point (70, -3) outside"),
    ("K_02", "-5 0 70 0 60 20 0 0 1", "K_02: focal lengths must be positive"),
    ("P_rect_02", "60 0 nan 0 0 60 20 0 0 0 1 0", "P_rect_02: non-finite value"),
    ("P_rect_02", "60 0 inf 0 0 60 20 0 0 0 1 0", "P_rect_02: non-finite value"),
])
def test_cam_to_cam_values_checked(data: SyntheticKitti, tmp_path: Path, key: str, values: str,
                                   what: str) -> None:
    # fx = 0 used to be accepted (every training step then NaN); the message names file and line.
    p = _c2c(data, tmp_path)
    line = _with_line(p, key, values)
    with pytest.raises(F.KittiFormatError) as e:
        F.read_calib_cam_to_cam(p)
    assert str(e.value).startswith(f"{p}:{line}: ") and what in str(e.value)


def test_odometry_calib_values_checked(data: SyntheticKitti, tmp_path: Path) -> None:
    p = tmp_path / "calib.txt"
    p.write_text((data.odometry_root / "sequences" / "00" / "calib.txt").read_text())
    assert F.read_odometry_calib(p).lines["P2"] == 3
    line = _with_line(p, "P2", "0 0 70 0 0 60 20 0 0 0 1 0")
    with pytest.raises(F.KittiFormatError, match=rf"calib.txt:{line}: P2: focal lengths"):
        F.read_odometry_calib(p)
    line = _with_line(p, "P2", "60 0 -70 0 0 60 20 0 0 0 1 0")
    with pytest.raises(F.KittiFormatError, match=rf"calib.txt:{line}: P2: principal point"):
        F.read_odometry_calib(p)


def test_check_camera_matrix_edges() -> None:
    K = np.array([[50.0, 0, -0.5], [0, 50, 47.5], [0, 0, 1]])
    F.check_camera_matrix(K, "c.txt", 1, "K", (156, 48))   # the image's outer edges are inside
    K[0, 2] = -0.51
    with pytest.raises(F.KittiFormatError, match=r"c.txt:1: K: principal point"):
        F.check_camera_matrix(K, "c.txt", 1, "K", (156, 48))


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
    with pytest.raises(F.KittiFormatError, match=r"05.txt:3: expected 12 numbers, got 3"):
        F.read_odometry_poses(bad)


def test_dump_poses(data: SyntheticKitti, tmp_path: Path) -> None:
    T_w = F.read_odometry_poses(data.odometry_root / "poses" / "00.txt")
    lines = [f"{i:06d} " + " ".join(f"{v:.17g}" for v in T[:3].ravel()) for i, T in enumerate(T_w)]
    got = F.read_dump_poses(_write(tmp_path, "poses.txt", "\n".join(lines) + "\n\n"))
    assert list(got) == [f"{i:06d}" for i in range(len(T_w))]
    np.testing.assert_array_equal(np.stack(list(got.values())), T_w)
    short = _write(tmp_path, "short.txt", lines[0] + "\n000001 1 2 3\n")
    with pytest.raises(F.KittiFormatError, match=r"short.txt:2: expected '<frame> <12 numbers>'"):
        F.read_dump_poses(short)
    nan = _write(tmp_path, "nan.txt", "000000 " + " ".join(["nan"] * 12) + "\n")
    with pytest.raises(F.KittiFormatError, match=r"nan.txt:1: pose: non-finite value"):
        F.read_dump_poses(nan)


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
    Rr = rodrigues(ang)
    perm = np.array([[0.0, -1, 0], [0, 0, -1], [1, 0, 0]])
    Rv, Tv = rodrigues(-ang[::-1]) @ perm, rng.normal(0, 0.3, 3)
    S = np.array([w, h], float)
    cal = F.CamToCamCalib({c: P for c in range(4)}, {c: Rr for c in range(4)},
                          {c: S for c in range(4)}, *({c: None for c in range(4)},) * 5)
    got = F.velodyne_to_depth_map(pts, cal, F.RigidCalib(Rv, Tv), cam=2, vel_depth=vel_depth,
                                  duplicates="min")
    ref = depth_map_ref(pts, P, Rr, Rv, Tv, h, w, vel_depth)
    np.testing.assert_allclose(got, ref, rtol=1e-12, atol=1e-12)


# monodepth2 compatibility: the files a user has, through both code paths, compared bit for bit.

def _write_kitti_calib(d: Path, P: np.ndarray, Rr: np.ndarray, Rv: np.ndarray, Tv: np.ndarray,
                       h: int, w: int) -> None:
    def f(a: np.ndarray) -> str:
        return " ".join(f"{v:.12e}" for v in np.ravel(a))

    c2c = ["calib_time: 09-Jan-2012 13:57:47"]
    for c in range(4):
        c2c += [f"S_rect_0{c}: {w:.6e} {h:.6e}", f"R_rect_0{c}: {f(Rr)}", f"P_rect_0{c}: {f(P)}"]
    (d / "calib_cam_to_cam.txt").write_text("\n".join(c2c) + "\n")
    (d / "calib_velo_to_cam.txt").write_text(
        f"calib_time: 15-Mar-2012 11:37:16\nR: {f(Rv)}\nT: {f(Tv)}\n")


def _md2_pair(tmp_path: Path, pts: np.ndarray, P, Rr, Rv, Tv, h, w, vel_depth, name: str):
    d = tmp_path / name
    d.mkdir(exist_ok=True)
    _write_kitti_calib(d, P, Rr, Rv, Tv, h, w)
    scan = d / "scan.bin"
    pts.astype(np.float32).tofile(scan)
    got = F.generate_depth_map(d, scan, 2, vel_depth)            # duplicates="monodepth2"
    ref = md2_generate_depth_map(str(d), str(scan), 2, vel_depth)
    return got, ref, F.generate_depth_map(d, scan, 2, vel_depth, duplicates="min")


def _random_setup(rng: np.random.Generator, h: int, w: int):
    K = np.array([[8.0, 0, (w - 1) / 2 + 0.2], [0, 8.0, (h - 1) / 2 + 0.1], [0, 0, 1]])
    P = np.hstack([K, (K @ rng.normal(0, 0.3, 3))[:, None]])
    ang = rng.normal(0, 0.05, 3)
    perm = np.array([[0.0, -1, 0], [0, 0, -1], [1, 0, 0]])
    return P, rodrigues(ang), rodrigues(-ang[::-1]) @ perm, rng.normal(0, 0.3, 3)


@given(seed=st.integers(0, 2**31 - 1), vel_depth=st.booleans(), n=st.integers(0, 400))
def test_depth_map_monodepth2_bit_for_bit(tmp_path_factory: pytest.TempPathFactory, seed: int,
                                          vel_depth: bool, n: int) -> None:
    # Random scans on a 9 x 17 image: many pixels are hit several times, the image's first and
    # last columns included, so the sub2ind collisions occur by chance as well.
    rng = np.random.default_rng(seed)
    h, w = 9, 17
    P, Rr, Rv, Tv = _random_setup(rng, h, w)
    pts = np.concatenate([rng.uniform([-5, -8, -3], [30, 8, 3], (n, 3)),
                          rng.uniform(0, 1, (n, 1))], 1)
    got, ref, _ = _md2_pair(tmp_path_factory.mktemp("md2"), pts, P, Rr, Rv, Tv, h, w, vel_depth,
                            "c")
    np.testing.assert_array_equal(got, ref)


def _points_at(pixels: list[tuple[int, int]], depths: list[float], K: np.ndarray) -> np.ndarray:
    """Velodyne points (identity rectification, velodyne = camera axes permuted) landing at
    pixel ``(row, col)`` (after KITTI's -1) with velodyne-x depth ``depth``."""
    out = []
    for (r, c), z in zip(pixels, depths, strict=True):
        X = z * (c + 1 - K[0, 2]) / K[0, 0]
        Y = z * (r + 1 - K[1, 2]) / K[1, 1]
        out.append([z, -X, -Y, 0.5])
    return np.array(out)


@pytest.mark.parametrize("seed", range(12))
def test_depth_map_monodepth2_duplicate_quirk(tmp_path: Path, seed: int) -> None:
    # Points built to hit (r, W-1) and (r+1, 0), the pixels monodepth2's sub2ind confuses, in
    # random order and multiplicity, among random other points.
    rng = np.random.default_rng(seed)
    h, w = 6, 11
    K = np.array([[7.0, 0, 5.2], [0, 7.0, 2.6], [0, 0, 1]])
    P = np.hstack([K, np.zeros((3, 1))])
    perm = np.array([[0.0, -1, 0], [0, 0, -1], [1, 0, 0]])
    pixels, depths = [], []
    for r in range(h - 1):
        for px in [(r, w - 1)] * int(rng.integers(1, 4)) + [(r + 1, 0)] * int(rng.integers(1, 4)):
            pixels.append(px)
            depths.append(float(rng.uniform(2, 40)))
    order = rng.permutation(len(pixels))
    pts = _points_at([pixels[i] for i in order], [depths[i] for i in order], K)
    pts = np.concatenate([pts, rng.uniform([0.5, -8, -3, 0], [30, 8, 3, 1], (30, 4))])
    got, ref, true_min = _md2_pair(tmp_path, pts, P, np.eye(3), perm, np.zeros(3), h, w, True, "q")
    np.testing.assert_array_equal(got, ref)
    # The quirk is hit: the first and last columns differ from the true minimum somewhere, and
    # nowhere else.
    diff = got != true_min
    assert diff.any() and not diff[:, 1:-1].any()


def test_depth_map_monodepth2_on_generated_drive(data: SyntheticKitti) -> None:
    # The generator's full scans (KITTI-like: 64 beams, thousands of points in view).
    n_diff = 0
    for e in F.read_split(data.test_split):
        got = F.velodyne_depth_map(data.raw_root, e.folder, e.frame, 2)
        ref = md2_generate_depth_map(str(e.calib_dir(data.raw_root)),
                                     str(e.velodyne_path(data.raw_root)), 2, True)
        np.testing.assert_array_equal(got, ref)
        n_diff += int((got != F.velodyne_depth_map(data.raw_root, e.folder, e.frame, 2,
                                                   duplicates="min")).sum())
    assert n_diff <= 2 * H * len(F.read_split(data.test_split))


def test_depth_map_quirk_by_hand() -> None:
    # Farther point at (1, 0) listed first, nearer at (0, W-1): monodepth2 writes the pair's
    # minimum at (1, 0) and leaves (0, W-1) alone; the true minimum keeps 9 at (1, 0).
    h, w = 2, 3
    K = np.array([[2.0, 0, 1], [0, 2.0, 1], [0, 0, 1]])
    cal = F.CamToCamCalib({c: np.hstack([K, np.zeros((3, 1))]) for c in range(4)},
                          {c: np.eye(3) for c in range(4)}, {c: np.array([w, h], float)
                                                             for c in range(4)},
                          *({c: None for c in range(4)},) * 5)
    v = F.RigidCalib(np.array([[0.0, -1, 0], [0, 0, -1], [1, 0, 0]]), np.zeros(3))
    pts = _points_at([(1, 0), (0, w - 1)], [9.0, 4.0], K)
    compat = F.velodyne_to_depth_map(pts, cal, v)
    true_min = F.velodyne_to_depth_map(pts, cal, v, duplicates="min")
    np.testing.assert_array_equal(compat, [[0, 0, 4], [4, 0, 0]])
    np.testing.assert_array_equal(true_min, [[0, 0, 4], [9, 0, 0]])
    with pytest.raises(ValueError, match="duplicates"):
        F.velodyne_to_depth_map(pts, cal, v, duplicates="first")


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
            "--out", str(out), "--duplicates", "min", "--no-progress"])
    gm = np.load(out, allow_pickle=True)["data"]
    for g, m, e in zip(gt, gm, entries, strict=True):
        ref = F.velodyne_depth_map(data.raw_root, e.folder, f"{e.frame:010d}", "02",
                                   duplicates="min")
        np.testing.assert_array_equal(m, ref.astype(np.float32))
        assert not (g != m)[:, 1:-1].any()   # the modes differ at most in the border columns
    F.main(["export-gt", "--data", str(data.raw_root), "--split", str(data.test_split),
            "--out", str(out), "--camera-z"])
    gz = np.load(out, allow_pickle=True)["data"]
    both = (gz[0] > 0) & (gt[0] > 0)
    assert both.any() and np.median(gt[0][both] - gz[0][both]) > 0.2   # velodyne 0.27 m behind
