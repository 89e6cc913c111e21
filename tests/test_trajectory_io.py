"""KITTI / TUM trajectory readers and writers: round trips and malformed files."""

from __future__ import annotations

import os
import tempfile
from pathlib import Path

import numpy as np
import pytest
import torch
from hypothesis import given
from hypothesis import strategies as st

from geomloss.metrics import trajectory_io as io
from tests.conftest import needs_clone
from tests.reference import metrics_ref as ref


def _random_poses(rng: np.random.Generator, n: int) -> np.ndarray:
    out = np.tile(np.eye(4), (n, 1, 1))
    for i in range(n):
        out[i, :3, :3] = ref.random_rotation_ref(rng)
        out[i, :3, 3] = rng.standard_normal(3) * 10 ** rng.uniform(-3, 3)
    return out


@given(seed=st.integers(0, 2**31 - 1), n=st.integers(1, 20))
def test_kitti_round_trip_is_exact(seed: int, n: int) -> None:
    poses = _random_poses(np.random.default_rng(seed), n)
    with tempfile.TemporaryDirectory() as d:
        path = os.path.join(d, "poses.txt")
        io.write_kitti(path, poses)
        back = io.read_kitti(path)
        lines = Path(path).read_text().splitlines()
    np.testing.assert_array_equal(back, poses)
    assert len(lines) == n and all(len(line.split()) == 12 for line in lines)


@given(seed=st.integers(0, 2**31 - 1), n=st.integers(1, 20))
def test_tum_round_trip(seed: int, n: int) -> None:
    rng = np.random.default_rng(seed)
    poses = _random_poses(rng, n)
    stamps = np.sort(rng.uniform(0, 1e9, n))
    with tempfile.TemporaryDirectory() as d:
        path = Path(d) / "traj.tum"
        io.write_tum(path, stamps, torch.tensor(poses))
        t, back = io.read_tum(path)
    np.testing.assert_array_equal(t, stamps)
    np.testing.assert_allclose(back, poses, atol=1e-13 * (1 + np.abs(poses).max()))


def test_tum_quaternion_convention() -> None:
    # 90° about z: q = (0, 0, sin 45°, cos 45°), scalar last.
    s = np.sqrt(0.5)
    with tempfile.TemporaryDirectory() as d:
        path = Path(d) / "t.txt"
        path.write_text(f"# comment\n\n1.0 0 0 0 0 0 {s} {s}\n2.0 0 0 0 0 0 0 2.0\n"
                        f"3.0 0 0 0 0 0 {2 * s} {2 * s}\n")
        t, T = io.read_tum(path)
        np.testing.assert_allclose(T[0, :3, :3], [[0, -1, 0], [1, 0, 0], [0, 0, 1]], atol=1e-15)
        # A non-unit quaternion is normalised (the second has a vector part: kills q * n).
        np.testing.assert_allclose(T[1], np.eye(4))
        np.testing.assert_allclose(T[2], T[0], atol=1e-15)
        # The documented floor: a norm below 1e-6 is refused, 1e-6 itself is not.
        for norm, ok in ((1e-6, True), (1.005e-6, True), (0.99e-6, False)):
            path.write_text(f"0.0 0 0 0 0 0 0 {norm!r}\n")
            if ok:
                np.testing.assert_allclose(io.read_tum(path)[1][0], np.eye(4))
            else:
                with pytest.raises(io.TrajectoryFormatError, match=":1: quaternion"):
                    io.read_tum(path)
        # 180° about x has w = 0: the writer keeps the positive x (no sign flip at w = 0).
        io.write_tum(path, [0.0], np.diag([1.0, -1.0, -1.0, 1.0])[None])
        assert path.read_text().split() == ["0.0"] * 4 + ["1.0", "0.0", "0.0", "0.0"]
        # A rotation near 180° keeps its precision through the writer (Shepperd's method).
        R = ref.so3_exp_ref(np.array([0.0, np.pi - 1e-9, 0.0]))
        P = np.eye(4)
        P[:3, :3] = R
        io.write_tum(path, [0.0], P[None])
        np.testing.assert_allclose(io.read_tum(path)[1][0], P, atol=1e-14)


def test_tum_writer_picks_a_safe_branch_for_every_rotation() -> None:
    # Shepperd's method divides by the largest of four candidates (trace, R00, R11, R22), each
    # 4 q_i^2 - 1 for one quaternion component. A branch chosen on a wrong candidate divides by
    # s = 0 where its component is 0: q = (-0.53, 0, 0.6, 0.6) has y = 0 while R10 and R12
    # exceed every candidate, and 2000 quaternions have one component exactly 0 (a quarter
    # each); 2000 random ones take every branch with all kinds of values (kills wrong
    # candidates and a wrong floor of the radicand). SciPy builds the matrices (scalar last).
    from scipy.spatial.transform import Rotation

    rng = np.random.default_rng(17)
    zeroed = rng.standard_normal((2000, 4))
    zeroed[np.arange(2000), np.arange(2000) % 4] = 0.0
    qs = np.concatenate([[[-np.sqrt(1 - 0.72), 0.0, 0.6, 0.6]], rng.standard_normal((2000, 4)),
                         zeroed])  # fmt: skip
    poses = np.tile(np.eye(4), (len(qs), 1, 1))
    poses[:, :3, :3] = Rotation.from_quat(qs).as_matrix()
    with tempfile.TemporaryDirectory() as d:
        path = Path(d) / "t.txt"
        io.write_tum(path, np.arange(len(qs), dtype=np.float64), poses)
        back = io.read_tum(path)[1]
        qw = np.loadtxt(path)[:, 7]
    np.testing.assert_allclose(back, poses, atol=1e-13)
    assert (qw >= 0).all() and (qw < 1).any()  # the documented w >= 0, whatever the branch


def test_kitti_reader_accepts_real_world_formatting() -> None:
    text = (
        "1.000000e+00 9.043680e-12 2.326809e-11 5.551115e-17 9.043683e-12 1.000000e+00 "
        "2.392370e-10 3.330669e-16 2.326810e-11 2.392370e-10 9.999999e-01 -4.440892e-16\n"
        "  1 0 0 0.5\t0 1 0 0 0 0 1 1.5  \n\n"
    )
    with tempfile.TemporaryDirectory() as d:
        path = Path(d) / "gt.txt"
        path.write_text(text)
        P = io.read_kitti(path)
    assert P.shape == (2, 4, 4)
    np.testing.assert_allclose(P[1, :3, 3], [0.5, 0.0, 1.5])
    np.testing.assert_array_equal(P[:, 3], [[0, 0, 0, 1]] * 2)


@pytest.mark.parametrize(
    "reader, text, line, what",
    [
        ("kitti", "1 0 0 0 0 1 0 0 0 0 1 0\n1 0 0 0 0 1 0 0 0 0 1\n", 2, "expected 12 numbers, got 11"),
        ("kitti", "1 0 0 0 0 1 0 0 0 0 1 0\n\n1 0 0 0 0 1 0 x 0 0 1 0\n", 3, "cannot parse 'x'"),
        ("kitti", "1 0 0 0 0 1 0 0 0 0 1 nan\n", 1, "non-finite"),
        ("tum", "# header\n0 0 0 0 0 0 0 1\n1 0 0 0 0 0 1\n", 3, "expected 8 numbers, got 7"),
        ("tum", "0 0 0 0 0 0 0 0\n", 1, "quaternion"),
        ("tum", "0 0 0 0 0 0 0 1 9\n", 1, "expected 8 numbers, got 9"),
        ("tum", "0 0 0 inf 0 0 0 1\n", 1, "non-finite"),
    ],
)
def test_malformed_files_name_file_and_line(reader: str, text: str, line: int, what: str) -> None:
    with tempfile.TemporaryDirectory() as d:
        path = Path(d) / "bad_traj.txt"
        path.write_text(text)
        fn = io.read_kitti if reader == "kitti" else io.read_tum
        with pytest.raises(io.TrajectoryFormatError) as err:
            fn(path)
    msg = str(err.value)
    assert msg.startswith(f"{path}:{line}: "), msg
    assert what in msg
    assert isinstance(err.value, ValueError)


@pytest.mark.parametrize("reader", [io.read_kitti, io.read_tum])
def test_empty_file_raises_naming_the_file(reader) -> None:
    with tempfile.TemporaryDirectory() as d:
        path = Path(d) / "empty.txt"
        path.write_text("\n# only a comment\n")
        with pytest.raises(io.TrajectoryFormatError, match="empty.txt: no poses"):
            reader(path)


def test_writers_bad_input() -> None:
    with tempfile.TemporaryDirectory() as d:
        path = Path(d) / "out.txt"
        with pytest.raises(ValueError, match="poses"):
            io.write_kitti(path, np.eye(4))
        with pytest.raises(ValueError, match="poses"):
            io.write_kitti(path, np.full((2, 3, 4), np.nan))
        # rows other than 3 or 4 are refused, however many poses (kills shape[-2] -> shape[2],
        # which reads the 4 columns instead)
        for rows in (2, 5):
            for write in (io.write_kitti, lambda p, x: io.write_tum(p, [0.0, 1.0], x)):
                with pytest.raises(ValueError, match=r"^poses: expected shape \(N, 4, 4\) or"):
                    write(path, np.zeros((2, rows, 4)))
        with pytest.raises(ValueError, match=r"^timestamps: expected shape \(1,\) as poses"):
            io.write_tum(path, [0.0, 1.0], np.eye(4)[None])
        # (N, 3, 4) KITTI rows are accepted by both writers.
        io.write_tum(path, [0.0], np.eye(4)[None, :3])
        assert io.read_tum(path)[1].shape == (1, 4, 4)


@needs_clone  # examples/trajectory_ape.py
def test_trajectory_ape_script_end_to_end(capsys: pytest.CaptureFixture[str]) -> None:
    # The user-facing tool on synthetic files: a Sim(3)-transformed copy of a ground truth has
    # zero APE and the inverse scale, in both formats; the plot is written.
    pytest.importorskip("matplotlib")  # an "examples" extra
    from examples import trajectory_ape

    rng = np.random.default_rng(0)
    gt = _random_poses(rng, 30)
    gt[:, :3, 3] = np.cumsum(rng.standard_normal((30, 3)), axis=0)
    est = gt.copy()
    R = ref.random_rotation_ref(rng)
    est[:, :3, 3] = 0.25 * gt[:, :3, 3] @ R.T + 3.0
    est[:, :3, :3] = R @ gt[:, :3, :3]
    with tempfile.TemporaryDirectory() as d:
        io.write_kitti(f"{d}/gt.txt", gt)
        io.write_kitti(f"{d}/est.txt", est)
        stamps = np.arange(30) * 0.1
        io.write_tum(f"{d}/gt.tum", stamps, gt)
        io.write_tum(f"{d}/est.tum", stamps[5:] + 0.003, est[5:])  # later start, small offset
        assert trajectory_ape.main(["--gt", f"{d}/gt.txt", "--est", f"{d}/est.txt",
                                    "--plot", f"{d}/ape.png"]) == 0
        out = capsys.readouterr().out
        assert "scale   4.000000" in out and "rmse    0.000000 m" in out
        assert Path(f"{d}/ape.png").stat().st_size > 10_000
        assert trajectory_ape.main(["--gt", f"{d}/gt.tum", "--est", f"{d}/est.tum",
                                    "--format", "tum"]) == 0
        out = capsys.readouterr().out
        assert "25 frames" in out and "max     0.000000 m" in out
        Path(f"{d}/bad.txt").write_text("1 2 3\n")
        assert trajectory_ape.main(["--gt", f"{d}/gt.txt", "--est", f"{d}/bad.txt"]) == 1
        assert "bad.txt:1:" in capsys.readouterr().err


@needs_clone  # examples/trajectory_ape.py
def test_trajectory_ape_plot_shows_the_truth_and_every_error(tmp_path: Path) -> None:
    # The colour scale covers the largest error (not the segments' averages below it), and the
    # ground truth is drawn over the estimate (it used to vanish under the thicker line).
    pytest.importorskip("matplotlib")
    import matplotlib.pyplot as plt

    from examples import trajectory_ape
    from geomloss.metrics import trajectory

    rng = np.random.default_rng(1)
    gt = np.cumsum(rng.standard_normal((20, 3)), axis=0)
    est = gt.copy()
    est[7] += 3.0  # one large error at a single point
    res = trajectory.absolute_trajectory_error(gt, est, align="none")
    drawn = []
    real_plot = plt.Axes.plot

    def spy(self, *args, **kwargs):  # type: ignore[no-untyped-def]
        drawn.append(kwargs.get("label"))
        drawn.append(kwargs.get("zorder"))
        return real_plot(self, *args, **kwargs)

    plt.Axes.plot = spy  # type: ignore[method-assign]
    try:
        clim = trajectory_ape.plot(str(tmp_path / "ape.png"), gt, res, "t")
    finally:
        plt.Axes.plot = real_plot  # type: ignore[method-assign]
    assert clim == (0.0, pytest.approx(res.errors.max()))
    assert res.errors.max() == pytest.approx(np.linalg.norm([3.0, 3.0, 3.0]))
    gt_z = drawn[drawn.index("ground truth") + 1]
    assert gt_z is not None and gt_z > 2  # above the estimate's line (1) and points (2)
    assert (tmp_path / "ape.png").stat().st_size > 10_000
