"""Tests of examples/kitti/prepare.py: CLI, dump layout, intrinsics, exclusions, re-run skipping.

The layout tests use a hand-made KITTI raw / odometry tree (textures shifted by known homographies)
so they do not depend on the synthetic generator; the match-quality tests on the generator's
street scene are in tests/test_kitti_matches.py.
"""

from __future__ import annotations

import json
import os
import subprocess
import sys
from pathlib import Path

import numpy as np
import pytest

cv2 = pytest.importorskip("cv2")
pytest.importorskip("tqdm")

from examples.kitti import prepare as P  # noqa: E402
from examples.kitti.matches import MatchConfig  # noqa: E402

P_RECT_02 = np.array([[721.5377, 0.0, 609.5593, 44.85728],
                      [0.0, 721.5377, 172.854, 0.2163791],
                      [0.0, 0.0, 1.0, 0.002745884]])


def texture(h: int, w: int, seed: int) -> np.ndarray:
    """Multi-scale smooth noise (uint8): corners at every scale for SIFT."""
    rng = np.random.default_rng(seed)
    img = np.zeros((h, w), np.float32)
    for s in (5, 10, 20, 40):
        n = rng.random((h // s + 2, w // s + 2)).astype(np.float32)
        img += cv2.resize(n, ((w // s + 2) * s, (h // s + 2) * s), interpolation=cv2.INTER_CUBIC)[:h, :w]
    return cv2.normalize(img, None, 0, 255, cv2.NORM_MINMAX).astype(np.uint8)


def frames_panning(n: int, h: int, w: int, seed: int, step: float = 6.0) -> list[np.ndarray]:
    """``n`` colour frames of a texture seen through a window that moves ``step`` px per frame."""
    tex = texture(h + 64, w + int(step * n) + 64, seed)
    out = []
    for i in range(n):
        M = np.array([[1.0, 0.0, 16 + step * i], [0.0, 1.0, 16 + 0.05 * step * i]])
        g = cv2.warpAffine(tex, M, (w, h), flags=cv2.INTER_LINEAR | cv2.WARP_INVERSE_MAP)
        out.append(cv2.merge([g, np.roll(g, 3, axis=1), 255 - g]))
    return out


def make_fake_raw(root: Path, drives=((1, 6), (2, 5)), size=(256, 832), static=False) -> Path:
    """A KITTI raw tree: 2011_09_26 with the given (drive number, frames), camera 02 only."""
    date = root / "2011_09_26"
    date.mkdir(parents=True, exist_ok=True)
    lines = ["calib_time: 09-Jan-2012 13:57:47", "corner_dist: 9.950000e-02"]
    for c in range(4):
        P = P_RECT_02.copy()
        P[0, 3] = -387.57 * (c - 2)  # any baseline: only camera 02's 3x3 block is used
        lines.append(f"S_rect_0{c}: {size[1]:.6e} {size[0]:.6e}")
        lines.append(f"R_rect_0{c}: " + " ".join(f"{v:.6e}" for v in np.eye(3).ravel()))
        lines.append(f"P_rect_0{c}: " + " ".join(f"{v:.6e}" for v in P.ravel()))
    (date / "calib_cam_to_cam.txt").write_text("\n".join(lines) + "\n")
    for d, n in drives:
        img_dir = date / f"2011_09_26_drive_{d:04d}_sync" / "image_02" / "data"
        img_dir.mkdir(parents=True, exist_ok=True)
        for i, img in enumerate(frames_panning(n, *size, seed=d, step=0.0 if static else 6.0)):
            cv2.imwrite(str(img_dir / f"{i:010d}.png"), img)
    return root


def make_fake_odometry(root: Path, n: int = 5, size=(256, 832)) -> Path:
    seq = root / "sequences" / "09"
    (seq / "image_2").mkdir(parents=True, exist_ok=True)
    P2 = P_RECT_02
    (seq / "calib.txt").write_text(
        "".join(f"P{i}: " + " ".join(f"{v:.6e}" for v in P2.ravel()) + "\n" for i in range(4))
        + "Tr: " + " ".join(f"{v:.6e}" for v in np.eye(4)[:3].ravel()) + "\n"
    )
    for i, img in enumerate(frames_panning(n, *size, seed=9)):
        cv2.imwrite(str(seq / "image_2" / f"{i:06d}.png"), img)
    (root / "poses").mkdir(exist_ok=True)
    poses = [np.hstack([np.eye(3), [[0.0], [0.0], [0.8 * i]]]).ravel() for i in range(n)]
    np.savetxt(root / "poses" / "09.txt", np.array(poses), fmt="%.6e")
    return root


@pytest.fixture(scope="module")
def raw_dump(tmp_path_factory: pytest.TempPathFactory) -> tuple[Path, Path, dict]:
    tmp = tmp_path_factory.mktemp("raw")
    root = make_fake_raw(tmp / "raw")
    split = tmp / "train_files.txt"
    split.write_text("".join(f"2011_09_26/2011_09_26_drive_0001_sync {i:010d} l\n"
                             for i in (0, 1, 2, 3, 4, 5)))
    out = tmp / "dump"
    summary = P.main(["--raw", str(root), "--split", str(split), "--out", str(out),
                      "--workers", "1", "--quiet"])
    return root, out, summary


def test_layout(raw_dump: tuple[Path, Path, dict]) -> None:
    _, out, summary = raw_dump
    seq = "2011_09_26_drive_0001_sync_02"
    # Frames 0 and 5 are the first and last of the drive: no neighbour, no snippet.
    lines = (out / "snippets.txt").read_text().splitlines()
    assert lines == [f"{seq} {i - 1:010d} {i:010d} {i + 1:010d}" for i in (1, 2, 3, 4)]
    assert summary["snippets"] == 4
    meta = json.loads((out / "meta.json").read_text())
    assert meta["height"] == 128 and meta["width"] == 416
    assert set(meta["timings_s"]) == {"list", "resize", "matches", "index"}
    pngs = sorted(p.name for p in (out / seq).glob("*.png"))
    assert pngs == [f"{i:010d}.png" for i in range(6)]
    assert cv2.imread(str(out / seq / pngs[0])).shape == (128, 416, 3)
    for i in (1, 2, 3, 4):
        with np.load(out / seq / "matches" / f"{i:010d}.npz") as z:
            m, v = z["matches"], z["valid"]
            assert m.shape == (2, 100, 4) and m.dtype == np.float32
            assert v.shape == (2, 100) and v.dtype == bool
            assert z["stage_counts"].shape == (2, 4) and z["flow"].shape == (2,)
            assert v.sum() > 20
            assert np.all(m[~v] == 0)  # padding is zero rows flagged invalid, never repeats
            # Pure panning by 6 px / frame: the true displacement is known.
            d = m[..., 2:] - m[..., :2]
            # (frame i shows the texture at x + 6 i: a point moves by +6 px into frame i - 1)
            assert np.allclose(np.median(d[0][v[0]], 0), [6.0 / 2, 0.15], atol=0.3)
            assert np.allclose(np.median(d[1][v[1]], 0), [-6.0 / 2, -0.15], atol=0.3)
            assert m[..., 0][v].max() <= 415 and m[..., 1][v].max() <= 127
    assert not list(out.rglob("*.tmp*"))


def test_intrinsics_scaled(raw_dump: tuple[Path, Path, dict]) -> None:
    _, out, _ = raw_dump
    K = np.loadtxt(out / "2011_09_26_drive_0001_sync_02" / "cam.txt")
    sx, sy = 416 / 832, 128 / 256
    expect = np.array([[721.5377 * sx, 0, sx * (609.5593 + 0.5) - 0.5],
                       [0, 721.5377 * sy, sy * (172.854 + 0.5) - 0.5], [0, 0, 1]])
    np.testing.assert_allclose(K, expect, atol=1e-5)


def test_scale_intrinsics_maps_pixel_centres() -> None:
    # A 2x downsample averages pixels (2i, 2i+1) into pixel i: the new centre of pixel 0 sits at
    # old 0.5, so a point at old x = 0.5 must land on new x = 0, and the image centre stays.
    K = np.array([[100.0, 0, 0.5], [0, 100.0, 0.5], [0, 0, 1]])
    np.testing.assert_allclose(P.scale_intrinsics_np(K, 0.5, 0.5)[:2, 2], [0.0, 0.0], atol=1e-12)
    K = np.array([[100.0, 0, (832 - 1) / 2], [0, 100.0, (256 - 1) / 2], [0, 0, 1]])
    np.testing.assert_allclose(P.scale_intrinsics_np(K, 416 / 832, 128 / 256)[:2, 2],
                               [(416 - 1) / 2, (128 - 1) / 2], atol=1e-12)


def test_rerun_skips(raw_dump: tuple[Path, Path, dict]) -> None:
    root, out, _ = raw_dump
    split = out.parent / "train_files.txt"
    stamp = {p: p.stat().st_mtime_ns for p in out.rglob("*") if p.suffix in (".png", ".npz")}
    # The real command line, in a fresh interpreter.
    run = subprocess.run(
        [sys.executable, "-m", "examples.kitti.prepare", "--raw", str(root), "--split",
         str(split), "--out", str(out), "--workers", "2", "--quiet"],
        capture_output=True, text=True, cwd=Path(__file__).resolve().parents[1], timeout=120,
    )
    assert run.returncode == 0, run.stderr
    assert "frames resized 0 (skipped 6), matches computed 0 (skipped 4)" in run.stdout
    summary = json.loads((out / "meta.json").read_text())
    assert summary["frames_resized"] == 0 and summary["frames_skipped"] == 6
    assert summary["matches_computed"] == 0 and summary["matches_skipped"] == 4
    assert {p: p.stat().st_mtime_ns for p in stamp} == stamp
    # A deleted match file is recomputed, and nothing else.
    victim = out / "2011_09_26_drive_0001_sync_02" / "matches" / f"{2:010d}.npz"
    victim.unlink()
    summary = P.main(["--raw", str(root), "--split", str(split), "--out", str(out),
                      "--workers", "1", "--quiet"])
    assert summary["matches_computed"] == 1 and victim.exists()


def test_all_frames_excludes_eigen_drives_and_parallel(tmp_path: Path) -> None:
    # Drive 0002 is one of the 28 Eigen test drives: left out when no split is given.
    root = make_fake_raw(tmp_path / "raw", drives=((1, 4), (2, 4)), size=(128, 416))
    out = tmp_path / "dump"
    P.main(["--raw", str(root), "--out", str(out), "--workers", "2", "--quiet"])
    seqs = {ln.split()[0] for ln in (out / "snippets.txt").read_text().splitlines()}
    assert seqs == {"2011_09_26_drive_0001_sync_02"}
    assert "2011_09_26_drive_0002" in P.EIGEN_TEST_DRIVES and len(P.EIGEN_TEST_DRIVES) == 28
    out2 = tmp_path / "dump2"
    P.main(["--raw", str(root), "--out", str(out2), "--no-eigen-exclude", "--workers", "1",
            "--quiet"])
    assert len((out2 / "snippets.txt").read_text().splitlines()) == 4


def test_exclude_split_file(tmp_path: Path) -> None:
    root = make_fake_raw(tmp_path / "raw", drives=((1, 4), (3, 4)), size=(128, 416))
    test_split = tmp_path / "test_files.txt"
    test_split.write_text("2011_09_26/2011_09_26_drive_0003_sync 0000000001 l\n")
    snippets = P.raw_snippets(root, exclude=P.drives_in_split(test_split))
    assert {s.seq for s in snippets} == {"2011_09_26_drive_0001_sync_02"}


def test_static_filter(tmp_path: Path) -> None:
    root = make_fake_raw(tmp_path / "raw", drives=((1, 4), (4, 4)), size=(128, 416))
    # Make drive 4 static: every frame the same image.
    d4 = root / "2011_09_26" / "2011_09_26_drive_0004_sync" / "image_02" / "data"
    first = cv2.imread(str(d4 / f"{0:010d}.png"))
    for i in range(1, 4):
        cv2.imwrite(str(d4 / f"{i:010d}.png"), first)
    out = tmp_path / "dump"
    s = P.main(["--raw", str(root), "--out", str(out), "--workers", "1", "--quiet",
                "--static-threshold", "1.0"])
    seqs = [ln.split()[0] for ln in (out / "snippets.txt").read_text().splitlines()]
    assert s["static_removed"] == 2 and set(seqs) == {"2011_09_26_drive_0001_sync_02"}
    with np.load(out / "2011_09_26_drive_0004_sync_02" / "matches" / f"{1:010d}.npz") as z:
        assert z["flow"].max() < 0.05


def test_odometry(tmp_path: Path) -> None:
    root = make_fake_odometry(tmp_path / "odo")
    out = tmp_path / "dump"
    s = P.main(["--odometry", str(root), "--sequences", "9", "--out", str(out), "--workers", "1",
                "--quiet", "--matches", "50"])
    assert s["snippets"] == 3
    lines = (out / "snippets.txt").read_text().splitlines()
    assert lines[0] == "sequence_09_2 000000 000001 000002"
    poses = (out / "sequence_09_2" / "poses.txt").read_text().splitlines()
    assert len(poses) == 5 and poses[2].split()[0] == "000002"
    with np.load(out / "sequence_09_2" / "matches" / "000001.npz") as z:
        assert z["matches"].shape == (2, 50, 4)


def test_bad_inputs(tmp_path: Path) -> None:
    bad = tmp_path / "split.txt"
    bad.write_text("2011_09_26/2011_09_26_drive_0001_sync\n")
    with pytest.raises(ValueError, match="split.txt:1"):
        P.drives_in_split(bad)
    with pytest.raises(FileNotFoundError, match="missing.txt"):
        P.drives_in_split(tmp_path / "missing.txt")
    calib = tmp_path / "calib_cam_to_cam.txt"
    calib.write_text("P_rect_02: 1 2 3\n")
    with pytest.raises(ValueError, match="calib_cam_to_cam.txt"):
        P.camera_matrix(str(calib), "02")
    with pytest.raises(ValueError, match="ransac"):
        MatchConfig(ransac="nope")


def test_drive_name() -> None:
    assert P.drive_name("2011_09_26/2011_09_26_drive_0002_sync 0000000069 l") == "2011_09_26_drive_0002"
    assert P.drive_name("2011_09_26_drive_0002_sync_02") == "2011_09_26_drive_0002"
    assert os.path.basename(P.drive_name("2011_09_26_drive_0002")) == "2011_09_26_drive_0002"
