"""Tests of examples/kitti/dataset.py: item format, augmentation, flip geometry, exclusions."""

from __future__ import annotations

from pathlib import Path

import numpy as np
import pytest
import torch

cv2 = pytest.importorskip("cv2")
pytest.importorskip("torchvision")

from examples.kitti import prepare as P  # noqa: E402
from examples.kitti.dataset import SnippetDataset, flip_snippet  # noqa: E402
from geomloss.epipolar import symmetric_epipolar_distance  # noqa: E402
from tests.test_kitti_prepare import fake_p_rect, make_fake_raw  # noqa: E402

H, W, N = 128, 416, 100


@pytest.fixture(scope="module")
def dump(tmp_path_factory: pytest.TempPathFactory) -> Path:
    tmp = tmp_path_factory.mktemp("ds")
    root = make_fake_raw(tmp / "raw", drives=((1, 4), (5, 4)), size=(H, W))
    out = tmp / "dump"
    P.main(["--raw", str(root), "--out", str(out), "--workers", "1", "--no-progress"])
    return out


def test_item_format(dump: Path) -> None:
    ds = SnippetDataset(dump, augment=False)
    assert len(ds) == 4
    item = ds[0]
    assert item["images"].shape == (3, 3, H, W) and item["images"].dtype == torch.float32
    assert 0.0 <= float(item["images"].min()) and float(item["images"].max()) <= 1.0
    assert item["K"].shape == (3, 3) and item["K"].dtype == torch.float32
    assert item["matches"].shape == (2, N, 4) and item["matches"].dtype == torch.float32
    assert item["valid"].shape == (2, N) and item["valid"].dtype == torch.bool
    assert item["seq"] == "2011_09_26_drive_0001_sync_02" and item["frame"] == "0000000001"
    K = np.loadtxt(dump / item["seq"] / "cam.txt")
    np.testing.assert_allclose(item["K"].numpy(), K, rtol=1e-6)
    # Same resolution as the originals here (sx = sy = 1): K is P_rect_02's 3x3 block.
    np.testing.assert_allclose(K, fake_p_rect((H, W))[:, :3], rtol=1e-6)  # 7 digits in the file
    # Frame order (previous, target, next): the target image is <frame>.png, RGB.
    bgr = cv2.imread(str(dump / item["seq"] / "0000000001.png"))
    np.testing.assert_allclose(item["images"][1].permute(1, 2, 0).numpy() * 255,
                               bgr[..., ::-1], atol=1e-3)
    prev = cv2.imread(str(dump / item["seq"] / "0000000000.png"))
    np.testing.assert_allclose(item["images"][0].permute(1, 2, 0).numpy() * 255,
                               prev[..., ::-1], atol=1e-3)
    batch = next(iter(torch.utils.data.DataLoader(ds, batch_size=2)))
    assert batch["images"].shape == (2, 3, 3, H, W) and batch["valid"].shape == (2, 2, N)


def test_items_are_contiguous(dump: Path) -> None:
    # The networks' CPU step is 13-19 % slower on the decoded frames' permuted layout.
    for ds in (SnippetDataset(dump, augment=False), SnippetDataset(dump, p_color=1.0, p_flip=0.0),
               SnippetDataset(dump, p_color=0.0, p_flip=1.0)):
        assert ds[0]["images"].is_contiguous()


def test_color_jitter_identical_across_frames(tmp_path: Path) -> None:
    # Three identical frames stay identical to each other after the jitter.
    root = make_fake_raw(tmp_path / "raw", drives=((1, 3),), size=(H, W), static=True)
    out = tmp_path / "dump"
    P.main(["--raw", str(root), "--out", str(out), "--workers", "1", "--no-progress"])
    plain = SnippetDataset(out, augment=False)[0]
    ds = SnippetDataset(out, flip=False, p_color=1.0)
    item = ds[0]
    im = item["images"]
    assert torch.equal(im[0], im[1]) and torch.equal(im[1], im[2])
    assert (im - plain["images"]).abs().max() > 0.01
    assert float(im.min()) >= 0.0 and float(im.max()) <= 1.0
    assert torch.equal(item["matches"], plain["matches"])  # colour leaves geometry alone
    # Reproducible: same seed, index and epoch give the same draw; a new epoch a new one.
    assert torch.equal(SnippetDataset(out, flip=False, p_color=1.0)[0]["images"], im)
    ds.set_epoch(1)
    assert not torch.equal(ds[0]["images"], im)


def _exact_dump(root: Path, seed: int = 0) -> tuple[Path, dict]:
    """A dump whose matches are exact projections of random 3-D points under known poses."""
    rng = np.random.default_rng(seed)
    seq = "sequence_00_2"
    d = root / seq
    (d / "matches").mkdir(parents=True)
    K = np.array([[240.0, 0.0, 190.3], [0.0, 245.0, 60.7], [0.0, 0.0, 1.0]])  # cx off-centre
    np.savetxt(d / "cam.txt", K)
    frames = ("000000", "000001", "000002")
    for f in frames:
        cv2.imwrite(str(d / f"{f}.png"), rng.integers(0, 255, (H, W, 3), dtype=np.uint8))

    def pose(angle: np.ndarray, t: np.ndarray) -> np.ndarray:
        T = np.eye(4)
        T[:3, :3] = cv2.Rodrigues(angle)[0]
        T[:3, 3] = t
        return T

    T_w = [pose(rng.normal(0, 0.03, 3), rng.normal(0, 0.3, 3) + [0, 0, z]) for z in (-1, 0, 1)]
    with open(d / "poses.txt", "w") as fh:
        for f, T in zip(frames, T_w, strict=True):
            fh.write(f + " " + " ".join(f"{v:.17g}" for v in T[:3].ravel()) + "\n")
    n_valid = 60
    xy = np.c_[rng.uniform(0, W - 1, n_valid), rng.uniform(0, H - 1, n_valid)]
    z = rng.uniform(4.0, 40.0, n_valid)
    X_t = (np.c_[xy, np.ones(n_valid)] @ np.linalg.inv(K).T) * z[:, None]
    matches = np.zeros((2, N, 4), np.float32)
    valid = np.zeros((2, N), bool)
    for p, s in enumerate((0, 2)):
        T_st = np.linalg.inv(T_w[s]) @ T_w[1]
        X_s = X_t @ T_st[:3, :3].T + T_st[:3, 3]
        uv = X_s @ K.T
        matches[p, :n_valid] = np.c_[xy, uv[:, :2] / uv[:, 2:]]
        valid[p, :n_valid] = True
    np.savez(d / "matches" / "000001.npz", matches=matches, valid=valid)
    (root / "snippets.txt").write_text(f"{seq} {' '.join(frames)}\n")
    return root, {"K": K, "T_w": T_w}


def _epipolar_px(item: dict) -> torch.Tensor:
    T = item["poses"].double()
    out = []
    for p, s in enumerate((0, 2)):
        T_st = torch.linalg.inv(T[s]) @ T[1]
        m = item["matches"][p][item["valid"][p]].double()[None]
        out.append(symmetric_epipolar_distance(m, T_st[None], item["K"].double(), units="pixel"))
    return torch.cat(out, 1)


def test_flip_keeps_epipolar_geometry(tmp_path: Path) -> None:
    root, truth = _exact_dump(tmp_path / "dump")
    plain = SnippetDataset(root, augment=False)[0]
    assert float(_epipolar_px(plain).max()) < 1e-2  # float32 storage of exact matches
    flipped = SnippetDataset(root, color=False, p_flip=1.0)[0]
    assert flipped["flipped"]
    assert torch.equal(flipped["images"], plain["images"].flip(-1))
    assert float(flipped["K"][0, 2]) == pytest.approx(W - 1 - truth["K"][0, 2], abs=1e-4)
    assert torch.equal(flipped["K"][1], plain["K"][1]) and flipped["K"][0, 0] == plain["K"][0, 0]
    v = plain["valid"]
    assert torch.allclose(flipped["matches"][..., 0][v], W - 1 - plain["matches"][..., 0][v])
    assert torch.equal(flipped["matches"][..., 1], plain["matches"][..., 1])
    assert torch.equal(flipped["valid"], v) and torch.all(flipped["matches"][~v] == 0)
    # The flipped matches satisfy the flipped scene's epipolar geometry (K', S T S) ...
    assert float(_epipolar_px(flipped).max()) < 1e-2
    # ... and not the original's: the test can fail.
    wrong = dict(flipped, poses=plain["poses"], K=plain["K"])
    assert float(_epipolar_px(wrong).median()) > 1.0
    # Flipping twice is the identity.
    again = flip_snippet(flipped)
    for k in ("images", "K", "matches", "poses"):
        assert torch.allclose(again[k], plain[k], atol=1e-5)


def test_flip_about_principal_point(tmp_path: Path) -> None:
    # x -> 2 cx - x: K is unchanged (the pose network, which sees no K, gets the same focus of
    # expansion for a mirrored motion), the matches and poses follow the mirrored world.
    root, truth = _exact_dump(tmp_path / "dump")
    plain = SnippetDataset(root, augment=False)[0]
    flipped = SnippetDataset(root, color=False, p_flip=1.0, flip_about="principal_point")[0]
    cx = float(plain["K"][0, 2])
    assert abs(cx - (W - 1) / 2) > 1.0  # the test data's principal point is off-centre
    assert torch.equal(flipped["K"], plain["K"])
    v = plain["valid"]
    assert torch.allclose(flipped["matches"][..., 0][v], 2 * cx - plain["matches"][..., 0][v])
    assert torch.equal(flipped["matches"][..., 1], plain["matches"][..., 1])
    assert float(_epipolar_px(flipped).max()) < 1e-2
    wrong = dict(flipped, poses=plain["poses"])
    assert float(_epipolar_px(wrong).median()) > 1.0
    # Images: linear interpolation is exact on a horizontal ramp, so new(x) = ramp(2 cx - x)
    # wherever 2 cx - x is inside the image (edge columns repeat outside).
    ramp = torch.arange(W, dtype=torch.float32).expand(3, 3, 4, W).clone()
    out = flip_snippet(dict(plain, images=ramp), "principal_point")["images"]
    src = 2 * cx - torch.arange(W, dtype=torch.float32)
    inside = (src >= 0) & (src <= W - 1)
    assert torch.allclose(out[..., inside], src[inside].expand_as(out[..., inside]), atol=1e-4)
    assert torch.all(out[..., ~inside] == torch.where(src[~inside] < 0, 0.0, W - 1.0))
    # Ground truth at twice the resolution follows the same mirror, column by nearest column
    # (axis 2 ((cx + 0.5) 2 - 0.5) in its pixels); about the image centre it is a plain flip.
    gt = torch.arange(2 * W, dtype=torch.float32).expand(1, 4, 2 * W).clone()
    mirrored = flip_snippet(dict(plain, depth_gt=gt), "principal_point")["depth_gt"]
    src0 = (2 * ((cx + 0.5) * 2 - 0.5) - torch.arange(2 * W)).clamp(0, 2 * W - 1)
    assert torch.allclose(mirrored[0, 0], src0.round().float())
    assert torch.equal(flip_snippet(dict(plain, depth_gt=gt))["depth_gt"], gt.flip(-1))
    with pytest.raises(ValueError, match="about"):
        flip_snippet(plain, "centre")


@pytest.mark.parametrize("about", ["image_centre", "principal_point"])
def test_flip_reprojection(tmp_path: Path, about: str) -> None:
    # Stronger than epipolar: with the flipped K and poses, every flipped target pixel has a
    # positive depth along its ray that re-projects exactly onto the flipped source pixel.
    root, _ = _exact_dump(tmp_path / "dump", seed=1)
    item = SnippetDataset(root, color=False, p_flip=1.0, flip_about=about)[0]
    K, T = item["K"].double(), item["poses"].double()
    for p, s in enumerate((0, 2)):
        m = item["matches"][p][item["valid"][p]].double()
        T_st = torch.linalg.inv(T[s]) @ T[1]
        ray = torch.cat([m[:, :2], torch.ones(len(m), 1, dtype=m.dtype)], 1) @ torch.linalg.inv(K).T
        a = (ray @ T_st[:3, :3].T) @ K.T  # source homogeneous pixel = z a + b
        b = (K @ T_st[:3, 3])[None].expand_as(a)
        u = m[:, 2:]
        # z a_xy + b_xy = u (z a_z + b_z): least squares in z over the two rows.
        A = a[:, :2] - u * a[:, 2:]
        c = u * b[:, 2:] - b[:, :2]
        z = (A * c).sum(1) / (A * A).sum(1)
        proj = z[:, None] * a + b
        err = (proj[:, :2] / proj[:, 2:] - u).norm(dim=1)
        assert float(err.max()) < 1e-2 and bool((z > 3.0).all())


def test_drives_excluded(dump: Path) -> None:
    assert len(SnippetDataset(dump, augment=False)) == 4
    ds = SnippetDataset(dump, augment=False, drives_excluded=["2011_09_26_drive_0005"])
    assert {s for s, _ in ds.snippets} == {"2011_09_26_drive_0001_sync_02"}
    ds = SnippetDataset(dump, augment=False, drives_excluded=["2011_09_26_drive_0001_sync"])
    assert {s for s, _ in ds.snippets} == {"2011_09_26_drive_0005_sync_02"}
    ds = SnippetDataset(dump, augment=False, drives_excluded=P.EIGEN_TEST_DRIVES)
    assert len(ds) == 4  # neither 0001 nor 0005 is an Eigen test drive


def test_bad_root(tmp_path: Path) -> None:
    with pytest.raises(FileNotFoundError, match="snippets.txt"):
        SnippetDataset(tmp_path)
    (tmp_path / "snippets.txt").write_text("seq 1 2\n")
    with pytest.raises(ValueError, match="snippets.txt:1"):
        SnippetDataset(tmp_path)


def test_nonfinite_matches_are_invalid_and_counted(dump: Path, tmp_path: Path) -> None:
    import shutil

    root = Path(shutil.copytree(dump, tmp_path / "dump"))
    ds = SnippetDataset(root, augment=False)
    seq, frames = ds.snippets[0]
    f = root / seq / "matches" / f"{frames[1]}.npz"
    with np.load(f) as z:
        arrays = dict(z)
    valid = arrays["valid"].copy()
    assert valid[0, :3].all() and valid[1, 5]
    arrays["matches"][0, 0, 0] = np.nan
    arrays["matches"][0, 1, 3] = np.inf
    arrays["matches"][0, 2, 1] = -np.inf
    arrays["matches"][1, 5, 2] = np.nan
    np.savez(f, **arrays)
    item = ds[0]
    assert item["nonfinite_matches"] == 4
    expected = torch.from_numpy(valid)
    expected[0, :3] = False
    expected[1, 5] = False
    assert torch.equal(item["valid"], expected)
    assert torch.isfinite(item["matches"]).all()
    assert (item["matches"][~item["valid"]] == 0).all()
    assert SnippetDataset(dump, augment=False)[0]["nonfinite_matches"] == 0


def test_snippet_bridging_a_gap_is_refused(dump: Path, tmp_path: Path) -> None:
    # A dump index (e.g. of an older prepare) pairing 0004 and 0006 across a missing 0005.
    import shutil

    root = Path(shutil.copytree(dump, tmp_path / "dump"))
    lines = (root / "snippets.txt").read_text().splitlines()
    seq = lines[0].split()[0]
    lines.insert(1, f"{seq} 0000000004 0000000006 0000000007")
    (root / "snippets.txt").write_text("\n".join(lines) + "\n")
    with pytest.raises(ValueError, match=r"snippets.txt:2: frames 0000000004 0000000006 "
                                         r"0000000007 are not consecutive"):
        SnippetDataset(root)


@pytest.mark.parametrize("row, value, line, what", [
    (0, "0 0 203.9", 1, "focal lengths must be positive, got fx=0"),
    (1, "0 -3 58.7", 2, "focal lengths must be positive"),
    (0, "241.7 0 900", 1, "principal point (900, 59.0008) outside the 416x128 image"),
    (1, "0 246.3 -20", 2, "principal point (204.168, -20) outside"),
    (0, "241.7 0 nan", 1, "non-finite"),
])
def test_cam_txt_checked(dump: Path, tmp_path: Path, row: int, value: str, line: int,
                         what: str) -> None:
    # fx = 0 in cam.txt made every training step NaN; now the first item names file and line.
    import shutil

    root = Path(shutil.copytree(dump, tmp_path / "dump"))
    ds = SnippetDataset(root, augment=False)
    cam = root / ds.snippets[0][0] / "cam.txt"
    rows = cam.read_text().splitlines()
    rows[row] = value
    cam.write_text("\n".join(rows) + "\n")
    with pytest.raises(ValueError) as e:
        SnippetDataset(root, augment=False)[0]
    assert what in str(e.value) and str(cam) in str(e.value)
    if what != "non-finite":
        assert f"{cam}:{line}:" in str(e.value)
