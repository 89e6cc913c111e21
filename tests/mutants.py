"""Deliberately broken formulas must fail the tests (a small, hand-picked mutation check).

Each mutant replaces one exact piece of a formula in a scratch copy of the tracked files and runs
the test file that guards it; the run must fail (a failed test, not an error). A mutant that
survives means the tests have lost their teeth, and this script exits 1. The mutants are the
mistakes that are easy to make here: a wrong series coefficient, the paper's printed operand
order, an off-by-one percentile rank, a lost sign in a hand-written backward pass.

Run from the repository root: ``python tests/mutants.py [-k SUBSTRING]`` (a few minutes on two
cores: each run stops at its first failing test). CI runs it after the test suite. When a target
string no longer exists (the code was rewritten), the script says which and fails: update the
mutant with the code.
"""

from __future__ import annotations

import argparse
import os
import shutil
import subprocess
import sys
import tempfile
import time
from pathlib import Path
from typing import NamedTuple


class Mutant(NamedTuple):
    name: str
    path: str
    old: str
    new: str
    test: str


MUTANTS = (
    Mutant("se3: V series coefficient 1/120 -> 1/100", "geomloss/se3.py",
           "c_s = (1 / 6) - x * (1 / 120)", "c_s = (1 / 6) - x * (1 / 100)", "tests/test_se3.py"),
    Mutant("se3: V^-1 closed-form coefficient x1.001", "geomloss/se3.py",
           "d_c = (1 - h * h.cos() / h.sin()) / sw.x_closed",
           "d_c = 1.001 * (1 - h * h.cos() / h.sin()) / sw.x_closed", "tests/test_se3.py"),
    Mutant("so3_exp: cos term 1 - B θ² off by 0.1 %", "geomloss/se3.py",
           "c = 1 - b * theta2", "c = 1 - 1.001 * b * theta2", "tests/test_se3.py"),
    Mutant("inverse_warp backward: sign of dL/dh_z", "geomloss/warp.py",
           "a_xy[:, 1:], pixels[:, 1:]).neg_()", "a_xy[:, 1:], pixels[:, 1:])", "tests/test_warp.py"),
    Mutant("inverse_warp: grid normalised by W instead of W - 1", "geomloss/warp.py",
           "scale[0] = 2.0 / (width - 1)", "scale[0] = 2.0 / width", "tests/test_warp.py"),
    Mutant("project: points behind the camera projected (mirrored)", "geomloss/pinhole.py",
           "front = z > eps", "front = z != 0", "tests/test_pinhole.py"),
    Mutant("ssim: c2 = 0.02² instead of 0.03²", "geomloss/photometric.py",
           "C2 = 0.03**2", "C2 = 0.02**2", "tests/test_photometric.py"),
    Mutant("essential_matrix: R [t]x (the paper's printed order)", "geomloss/epipolar.py",
           "return _skew(T_st[..., :3, 3]) @ T_st[..., :3, :3]",
           "return T_st[..., :3, :3] @ _skew(T_st[..., :3, 3])", "tests/test_epipolar.py"),
    Mutant("normalize_depth: divide by the max instead of the mean", "geomloss/consistency.py",
           "mean = depth.abs().mean(dim=(1, 2, 3), keepdim=True)",
           "mean = depth.abs().amax(dim=(1, 2, 3), keepdim=True)", "tests/test_consistency.py"),
    Mutant("masks: percentile rank off by one", "geomloss/masks.py",
           "math.ceil(n * percent / 100)), max(n, 1))",
           "math.ceil(n * percent / 100) + 1), max(n, 1))", "tests/test_masks.py"),
    Mutant("objective: total without the weights", "geomloss/objective.py",
           "sum(weights[name] * value for", "sum(value for", "tests/test_objective.py"),
    Mutant("depth_errors: sq_rel divided by g²", "geomloss/metrics/depth.py",
           '"sq_rel": (diff**2 / g).mean()', '"sq_rel": (diff**2 / g**2).mean()',
           "tests/test_metrics_depth.py"),
    Mutant("triplet_pose: inv(T_12) T_32 (the paper's printed order)", "geomloss/se3.py",
           "return T_32 @ se3_inverse(T_12)", "return se3_inverse(T_12) @ T_32", "tests/test_se3.py"),
    Mutant("smoothness_loss: edge weight exp(+|dI|)", "geomloss/photometric.py",
           "wx = torch.exp(-(image[..., :, 1:]", "wx = torch.exp((image[..., :, 1:]",
           "tests/test_photometric.py"),
    Mutant("reprojection_loss: matches behind the camera kept", "geomloss/epipolar.py",
           "front = valid & (X_s[..., 2] > _MIN_DEPTH)", "front = valid & (X_s[..., 2] != 0)",
           "tests/test_epipolar.py"),
    Mutant("multiview_consistency_loss: 3<-1 warped with T_31, not its inverse",
           "geomloss/consistency.py", "image_1, depth_1, se3_inverse(T_31), moments[1]",
           "image_1, depth_1, T_31, moments[1]",
           "tests/test_consistency.py"),
    Mutant("snippet_ate: an RMSE instead of sqrt(SSE)/N", "geomloss/metrics/trajectory.py",
           "(err * err).sum((-1, -2)).sqrt() / g.shape[-2]",
           "((err * err).sum((-1, -2)) / g.shape[-2]).sqrt()", "tests/test_metrics_trajectory.py"),
    Mutant("chain_snippets: rotation average weighted 1/3", "geomloss/metrics/trajectory.py",
           "R = Ra @ so3_exp(0.5 * so3_log(", "R = Ra @ so3_exp(0.33 * so3_log(",
           "tests/test_metrics_trajectory.py"),
    Mutant("umeyama_alignment: no reflection fix", "geomloss/metrics/trajectory.py",
           "S[2] = -1.0", "S[2] = 1.0", "tests/test_metrics_trajectory.py"),
    Mutant("disp_to_depth: max_depth where min_depth belongs", "geomloss/monodepth.py",
           "return 1.0 / (min_disp + (1.0 / min_depth - min_disp) * disp)",
           "return 1.0 / (min_disp + (1.0 / max_depth - min_disp) * disp)",
           "tests/test_monodepth.py"),
    Mutant("min_reprojection_error: ties go to the reprojection", "geomloss/monodepth.py",
           "    mask = index >= n_id", "    mask = index > n_id", "tests/test_monodepth.py"),
    Mutant("intrinsics_from_normalized: rows scaled by (H, W)", "geomloss/pinhole.py",
           "rows = K_normalized.new_tensor([factors[0], factors[1], 1.0])",
           "rows = K_normalized.new_tensor([factors[1], factors[0], 1.0])", "tests/test_pinhole.py"),
    Mutant("pose_from_axis_angle: invert ignored", "geomloss/se3.py",
           "return se3_inverse(T) if invert else T", "return T", "tests/test_se3.py"),
)  # fmt: skip


def _copy_tracked(root: Path, dest: Path) -> None:
    files = subprocess.run(
        ["git", "ls-files", "-z"], cwd=root, capture_output=True, check=True
    ).stdout.split(b"\0")
    for name in filter(None, files):
        src = root / os.fsdecode(name)
        if src.is_file():
            (dest / src.relative_to(root)).parent.mkdir(parents=True, exist_ok=True)
            shutil.copy2(src, dest / src.relative_to(root))


def main(argv: list[str] | None = None) -> int:
    parser = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    parser.add_argument("-k", default="", help="run only the mutants whose name contains this")
    args = parser.parse_args(argv)
    root = Path(__file__).resolve().parents[1]
    chosen = [m for m in MUTANTS if args.k in m.name]
    if not chosen:
        print(f"-k: no mutant name contains {args.k!r}", file=sys.stderr)
        return 2
    survived = 0
    with tempfile.TemporaryDirectory(prefix="geomloss-mutants-") as tmp:
        work = Path(tmp)
        _copy_tracked(root, work)
        # The scratch copy must be what the tests import, not an installed (editable) geomloss.
        env = {**os.environ, "PYTHONPATH": str(work), "PYTHONDONTWRITEBYTECODE": "1"}
        where = subprocess.run(
            [sys.executable, "-c", "import geomloss; print(geomloss.__file__)"],
            cwd=work, env=env, capture_output=True, text=True, check=True,
        ).stdout.strip()  # fmt: skip
        if not Path(where).resolve().is_relative_to(work.resolve()):
            print(f"mutants: geomloss imports from {where}, not the scratch copy", file=sys.stderr)
            return 2
        for m in chosen:
            target = work / m.path
            source = target.read_text()
            if source.count(m.old) != 1:
                print(f"STALE     {m.name}: {m.old!r} occurs {source.count(m.old)}× in {m.path}")
                survived += 1
                continue
            target.write_text(source.replace(m.old, m.new))
            t0 = time.perf_counter()
            try:
                run = subprocess.run(
                    [sys.executable, "-m", "pytest", "-q", "-x", "-p", "no:cacheprovider", "-n",
                     "auto", m.test],
                    cwd=work, env=env, capture_output=True, text=True,
                )  # fmt: skip
            finally:
                target.write_text(source)
            lines = [line for line in run.stdout.splitlines() if line.strip()]
            summary = lines[-1].strip("= ") if lines else "(no output)"
            # -x stops at the first failing test; under xdist that ends the session with exit
            # code 2 (interrupted), which is a catch only when tests failed and none errored.
            caught = run.returncode == 1 or (
                run.returncode == 2 and " failed" in summary and "error" not in summary
            )
            survived += not caught
            tag = "caught" if caught else f"SURVIVED (pytest exit {run.returncode})"
            print(f"{tag:9s} {m.name:58s} {m.test}: {summary} [{time.perf_counter() - t0:.0f} s]",
                  flush=True)  # fmt: skip
    print(f"{len(chosen) - survived} of {len(chosen)} mutants caught")
    return 1 if survived else 0


if __name__ == "__main__":
    sys.exit(main())
