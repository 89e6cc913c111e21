"""Seeded mutation testing of whole modules: does each module's test file notice a changed operator
or constant anywhere in it?

Where tests/mutants.py runs a short, hand-picked list of likely mistakes, this generates every
mutant of a module mechanically from its syntax tree and runs a seeded sample of them:

* operators: ``+ <-> -``, ``* <-> /``, ``** -> *``, ``// -> /``, ``& <-> |``; comparisons
  ``< <-> <=``, ``> <-> >=``, ``== <-> !=``, ``is <-> is not``, ``in <-> not in``;
  ``and <-> or``; a unary ``-``, ``not`` or ``~`` dropped;
* numeric constants: ``c -> c + 1`` and ``c -> c * 1.01`` (the latter for floats and for
  integers that are operands of arithmetic; integer indices and arguments get ``c + 1`` only),
  and ``0 <-> 1``.

Annotations (strings under ``from __future__ import annotations``) are never mutated. Each
mutant is applied to a scratch copy of the tracked files (tests/mutants.py's `_copy_tracked`),
and ``python -m pytest -x -q -p no:cacheprovider tests/test_X.py`` (the test file of
``geomloss/X.py``; `_test_file_of` maps private and package modules) runs there with a
timeout: the mutant is killed when the run fails or times out, and survives when it passes.
Mutants listed in `EQUIVALENT` (cannot change any result) are counted but not run; the score
is ``killed / (tried - equivalent)``.

Run from the repository root, e.g.::

    python tests/mutation.py --module geomloss/se3.py --sample 0.05 --seed 0
    python tests/mutation.py --module geomloss/warp.py --list          # ids only, runs nothing
    python tests/mutation.py --id 'geomloss/warp.py:160:26: + -> -'    # one mutant
    python tests/mutation.py --module geomloss/se3.py --part 2/2       # every 2nd, from the 2nd

A mutant runs the module's whole test file (until its first failure), so a full run costs
(number of mutants) x (seconds per test file): hours for the larger modules on two cores; the
sample is the everyday tool. The exit code is 0 unless ``--min-score`` is given and not met: a
module scores below it, a mutant's run ends in a pytest usage error, or a module's tests fail
unmutated.
"""

from __future__ import annotations

import argparse
import ast
import io
import os
import random
import subprocess
import sys
import tempfile
import time
import tokenize
from pathlib import Path
from typing import NamedTuple

try:
    from tests.mutants import _copy_tracked
except ImportError:  # run as a script: tests/ itself is on sys.path
    from mutants import _copy_tracked  # type: ignore[no-redef]

#: Mutants that cannot change any result, keyed by id (``path:line:col: old -> new``), each with
#: why. Ids carry positions: after an edit above one, ``--list`` shows its new id, and a stale
#: entry is reported (it no longer names a mutant of the module).
EQUIVALENT: dict[str, str] = {
    # _Switch.x_closed = theta2 * nm + (2.0 * switch) * m: the closed forms' input where the
    # series is selected, multiplied by nm = 0 there (value and gradient); any finite, harmless
    # angle does
    "geomloss/se3.py:82:44: 2.0 -> 2.02": "the closed forms' substitute angle, weight 0",
    "geomloss/se3.py:82:44: 2.0 -> 3.0": "the closed forms' substitute angle, weight 0",
    "geomloss/se3.py:82:48: * -> /": "the closed forms' substitute angle (20 or 2), weight 0",
    # _se3_matrix: R holds exactly 9 entries, so R[6:10] is R[6:9]
    "geomloss/se3.py:176:55: 9 -> 10": "slicing past the end of the 9 rotation entries",
    # _so3_log_entries: the near-pi branch (c <= -1/2, theta >= 120 deg) and the generic one
    # are both accurate on either side of the threshold (the generic one is well conditioned at
    # 120 deg, and the near-pi one's row norm bound (1 - c)/sqrt(3) >= 0.86 holds for every
    # c <= -1/2), so moving the threshold to c <= -0.505 or dropping its inclusive end changes
    # results by rounding only (judged, not proven)
    "geomloss/se3.py:256:16: <= -> <": "both branches are accurate at theta = 120 deg",
    "geomloss/se3.py:256:20: 0.5 -> 0.505": "both branches are accurate around theta = 120 deg",
    # small = (y < switch) & (c > 0): at y == switch exactly the series and the closed form
    # agree to rounding (the switch is placed there for that); c == 0 is theta = 90 deg, where
    # y = 1 is far above any switch, so `c >= 0` selects the same elements
    "geomloss/se3.py:257:15: < -> <=": "series and closed form agree at the switch itself",
    "geomloss/se3.py:257:39: > -> >=": "c = 0 has y = 1: never a small angle",
    # k0b = (d0 >= d1) & (d0 >= d2): at a tie of the largest diagonal entries either row is a
    # largest one, has the same norm bound, and is parallel to n (S = (1 - c) n n^T)
    "geomloss/se3.py:266:14: >= -> >": "at a tie either largest row of S gives the axis",
    "geomloss/se3.py:266:27: >= -> >": "at a tie either largest row of S gives the axis",
    # se3._interleave: torch.stack already requires every entry to have one shape (callers pass
    # 3 to 16 planes of one batch shape), so entries[1].numel() is entries[0].numel()
    "geomloss/se3.py:135:68: 0 -> 1": "the stacked entries share one shape: same numel",
    "geomloss/se3.py:134:20: 0 -> 1": "the stacked entries share one shape",
    # near_pi = c <= 0.5 instead of -0.5: the near-pi branch then also serves 60-120 deg, where
    # it is as accurate (row norm bound (1 - c)/sqrt(3) >= 0.29, theta = atan2(n . s, c) well
    # conditioned); judged, like the threshold's other two mutants above
    "geomloss/se3.py:256:19: - -> ": "the near-pi branch is accurate from 60 deg on too",
    # k1b = ~k0b & (d1 >= d2): at a tie of d1 and d2 (both largest) either row gives the axis
    "geomloss/se3.py:267:21: >= -> >": "at a tie either largest row of S gives the axis",
    # the row substituted outside the near-pi branch, (1, 1, 1) * nm_pi: any sign pattern has
    # the same norm, and v only enters through terms multiplied by m_pi = 0 there
    "geomloss/se3.py:271:39: + -> -": "the substituted row's sign pattern, weight 0",
    "geomloss/se3.py:272:39: + -> -": "the substituted row's sign pattern, weight 0",
    "geomloss/se3.py:273:39: + -> -": "the substituted row's sign pattern, weight 0",
    # sign = 1 - 2 (dot < 0): at dot == 0 (theta = pi exactly) both +-pi n are logarithms; with
    # `dot < 1` the sign is -1 on the whole near-pi branch (|dot| = sin theta <= 0.87), and then
    # theta = atan2(-dot, c) and n = -v/|v| flip together: theta n is the same, exactly (atan2
    # is odd in its first argument, signed zeros included)
    "geomloss/se3.py:277:24: < -> <=": "at theta = pi both signs are logarithms",
    "geomloss/se3.py:277:26: 0 -> 1": "theta and the axis change sign together",
    # (dot * sign): sign is exactly +-1, so dot / sign == dot * sign
    "geomloss/se3.py:284:42: * -> /": "division by +-1 is multiplication by it",
    # The last series terms changed in their last digits move the result below the dtype's
    # resolution: D's x**4 term (x < 0.1) by at most 4.4e-20 against an ulp of 1.4e-17 of
    # D = 1/12; theta / sin theta's y**4 term (y = sin^2 < 1e-3 in float64, < 0.05 in float32)
    # by at most 3 % of 3.0e-14 (float64: <= 4 ulps, at the switch only) / of 1.9e-7 (float32:
    # 0.05 ulp). Judged: a test of 4 ulps at the switch would flake on rounding.
    "geomloss/se3.py:111:87: 47900160 -> 47900161": "below float64's resolution of D",
    "geomloss/se3.py:288:71: 35 -> 35.35": "below the resolution of theta / sin theta",
    "geomloss/se3.py:288:71: 35 -> 36": "at most 4 ulps, at the switch only",
    "geomloss/se3.py:288:76: 1152 -> 1153": "below the resolution of theta / sin theta",
    "geomloss/se3.py:288:76: 1152 -> 1163.52": "below the resolution of theta / sin theta",
    # _matrix_to_euler: lock = cy2 < eps**2; at cy2 == eps**2 exactly cy = eps is the rounding
    # of R's own entries, so R determines only rx +- rz there and either branch is as good as
    # the data (ry = pi/2 within eps both ways); one value of cy2, judged
    "geomloss/se3.py:491:15: < -> <=": "at the lock threshold R fixes only rx +- rz",
    # eps**2.02 moves the threshold to cy < 0.7 eps: the cy between 0.7 eps and eps are the
    # same rounding level of R's entries (judged likewise)
    "geomloss/se3.py:491:45: 2 -> 2.02": "the lock threshold within R's rounding",
    # _safe_normalize only ever sees t = T_st[..., :3, 3] of a T_st checked to be (B, 4, 4), a
    # (B, 3) tensor, whose dim 1 is its dim -1
    "geomloss/epipolar.py:53:24: - -> ": "sum(1) of the (B, 3) translations is sum(-1)",
    "geomloss/epipolar.py:59:30: - -> ": "amax(1) of the (B, 3) translations is amax(-1)",
    "geomloss/epipolar.py:61:24: - -> ": "sum(1) of the (B, 3) scaled translations is sum(-1)",
    # _bilinear_at: depth_target is checked to be (B, 1, H, W)
    "geomloss/epipolar.py:295:23: - -> ": "shape[2:] of the 4-d depth map is shape[-2:]",
    # masks._keep_lowest picks the accelerator's selection (sort + gather) off the CPU; on the
    # CPU it then selects the same k-th values as kthvalue (NaN last in both, checked by
    # test_sort_and_kthvalue_selection_paths_agree), only at O(N log N)
    "geomloss/masks.py:85:74: != -> ==": "the sort path on the CPU: same selection, slower",
    # metrics.trajectory.ape: gt is checked to be one (N, 3) trajectory and est the same shape
    "geomloss/metrics/trajectory.py:407:31: - -> ": "norm over dim 1 of the (N, 3) errors is dim -1",
    # _umeyama's degeneracy test sv[0] <= rtol * |x|max * sqrt(n): `<` differs only when an
    # SVD's singular value equals the tolerance exactly, which no input can be built to hit
    # (the value carries LAPACK's rounding); identical points (sv = 0 < tolerance) and spread
    # ones are tested on both sides
    "geomloss/metrics/trajectory.py:260:24: <= -> <": "a tolerance's border no input can hit",
    # the same for the collinearity test sv[1] <= rtol * sv[0]
    "geomloss/metrics/trajectory.py:262:24: <= -> <": "a tolerance's border no input can hit",
    # _umeyama's magnitude floor 1e-300 only keeps an all-zero cloud's tolerance positive:
    # there sv = 0 is below 1e-310 and 1.0101e-310 alike; elsewhere it vanishes in the sum
    "geomloss/metrics/trajectory.py:259:45: 1e-300 -> 1.01e-300": "a floor that only keeps 0 < tolerance",
    # snippet_rmse's Umeyama branch: e is one snippet's (N, 3) errors
    "geomloss/metrics/trajectory.py:209:35: - -> ": "sum over dim 1 of (N, 3) errors is dim -1",
    # _rotations of a pose keeps rows [:4] instead of [:3]: the extra row is 0, and the angle
    # uses a^T b, to which a zero row adds nothing
    "geomloss/metrics/trajectory.py:77:36: 3 -> 4": "a zero 4th row adds nothing to a^T b",
    "geomloss/metrics/trajectory.py:266:19: <= -> <": "a tolerance's border no input can hit",
    # det(U) * det(Vh) of orthogonal matrices: +-1 / +-1 has the product's sign
    "geomloss/metrics/trajectory.py:271:33: * -> /": "+-1 / +-1 has the sign of +-1 * +-1",
    # scale = sum(d * S) / var_x with S = (1, 1, +-1): d / S is d * S exactly
    "geomloss/metrics/trajectory.py:275:21: * -> /": "S is +-1: d / S equals d * S",
    # _umeyama's reflection test det(U) det(Vh) < 0: both are orthogonal, det = +-1, never 0
    "geomloss/metrics/trajectory.py:271:57: < -> <=": "det(U) det(Vh) of orthogonal U, Vh is +-1",
    # metrics.depth._median's 0.5 * (lower + upper middle) only enters median_scale's
    # median(g) / median(p): a factor there cancels (to rounding)
    "geomloss/metrics/depth.py:63:11: 0.5 -> 0.505": "a common factor of median(g) / median(p)",
    "geomloss/metrics/depth.py:63:11: 0.5 -> 1.5": "a common factor of median(g) / median(p)",
    # check_intrinsics's early return for an empty K: every caller passes (..., 3, 3), so
    # numel() is a multiple of 9 (never 1), and an empty K passes the checks below it anyway
    "geomloss/_checks.py:235:46: 0 -> 1": "K is (..., 3, 3): numel never 1; empty K passes both",
    # masks._rank: percent is checked to be in [0, 100], so ceil(n * percent / 100) <= n
    # (rounding is monotone) and the cap max(n, 1) only binds at n = 0, where max(n, 2) also
    # gives rank 1
    "geomloss/masks.py:49:60: 1 -> 2": "the rank's cap binds only at n = 0: rank 1 either way",
    # masks._kth_smallest's sort path caps the rank by n.clamp_min(1): k <= n as in _rank
    "geomloss/masks.py:68:54: 1 -> 2": "the sort path's rank cap binds only at n = 0",
    # masks._image_gradient_magnitude: image is checked to be (B, C, H, W)
    "geomloss/masks.py:111:23: - -> ": "shape[2:] of the 4-d image is shape[-2:]",
    # trajectory_io._matrix_to_quat (Shepperd): a branch is taken when its candidate is the
    # largest, i.e. its quaternion component's square is the largest of the four (>= 1/4), so
    # its radicand 4 q_i^2 is >= 1 (to rounding): a floor of 1.0 instead of 0.0 never binds
    "geomloss/metrics/trajectory_io.py:162:67: 0.0 -> 1.0": "the chosen radicand 4 z^2 is >= 1",
    "geomloss/metrics/trajectory_io.py:153:42: 0.0 -> 1.0": "the chosen radicand 4 w^2 is >= 1",
    "geomloss/metrics/trajectory_io.py:156:67: 0.0 -> 1.0": "the chosen radicand 4 x^2 is >= 1",
    "geomloss/metrics/trajectory_io.py:159:67: 0.0 -> 1.0": "the chosen radicand 4 y^2 is >= 1",
    # read_tum: _numbers has checked that the line holds exactly 8 numbers
    "geomloss/metrics/trajectory_io.py:199:27: 8 -> 9": "v has 8 entries: v[4:9] is v[4:8]",
    # write_tum: _matrix_to_quat reads R[i, j] with i, j <= 2 only, and poses are (N, 4, 4)
    # or (N, 3, 4)
    "geomloss/metrics/trajectory_io.py:236:35: 3 -> 4": "rows 0-2 only are read: T[:4, :3]",
    "geomloss/metrics/trajectory_io.py:236:39: 3 -> 4": "columns 0-2 only are read: T[:3, :4]",
    # pinhole.project: flat is (B, 3, HW), so the slice 2:4 ends at the same row as 2:3
    "geomloss/pinhole.py:160:18: 3 -> 4": "flat has 3 rows: [:, 2:4] is [:, 2:3]",
    # pinhole.scale_intrinsics: rows is a 1-d tensor of 3, whose dim 1 is its dim -1
    "geomloss/pinhole.py:271:76: - -> ": "unsqueeze(1) of a 1-d tensor is unsqueeze(-1)",
    # warp._sum_to only gets (B, 3, 3) gradients (g_KRt @ T[:, :3]^T and KRt[..., :3]^T @ g_M):
    # shape[1] is 3, never 1, so the mutant only also sums a B = 1 gradient over dim 0, a copy
    "geomloss/warp.py:225:73: 0 -> 1": "grad.shape[1] is 3; (1, 3, 3) summed on dim 0 is itself",
    # warp._sum_to: autograd itself sums a Function's (B, 3, 3) gradient to its (1, 3, 3) input
    # (validate_outputs' sum_to), so skipping or misplacing this explicit sum changes nothing
    "geomloss/warp.py:225:50: 0 -> 1": "autograd sums a (B, 3, 3) gradient to (1, 3, 3) itself",
    "geomloss/warp.py:225:56: 1 -> 0": "autograd sums a (B, 3, 3) gradient to (1, 3, 3) itself",
    "geomloss/warp.py:225:76: != -> ==": "autograd sums a (B, 3, 3) gradient to (1, 3, 3) itself",
    "geomloss/warp.py:225:79: 1 -> 0": "summing a (1, 3, 3) gradient over dim 0 is itself",
    "geomloss/warp.py:225:79: 1 -> 2": "autograd sums a (B, 3, 3) gradient to (1, 3, 3) itself",
    # photometric.ssim: x is checked to be (B, C, H, W)
    "geomloss/photometric.py:76:19: - -> ": "shape[2:] of the 4-d x is shape[-2:]",
    "geomloss/photometric.py:183:24: - -> ": "shape[2:] of the 4-d target is shape[-2:]",
    "geomloss/photometric.py:234:22: - -> ": "shape[2:] of the 4-d disp is shape[-2:]",
    # photometric._photometric_maps: SSIM >= -1 (Cauchy-Schwarz on both factors), so
    # (1 - SSIM) / 2 <= 1 but for rounding: an upper clamp of 2 instead of 1 never binds
    "geomloss/photometric.py:130:77: 1 -> 2": "(1 - SSIM) / 2 <= 1: the upper clamp never binds",
    # photometric.smoothness_loss: on an empty batch both sums are exactly 0 (and their
    # gradients empty), so their difference is their sum
    "geomloss/photometric.py:248:24: + -> -": "0 - 0 == 0 + 0 on an empty batch",
    # photometric.masked_mean: check_mask admits a mask of 1 or C channels, so the channel ratio
    # is an exact integer and true division gives the same count
    "geomloss/photometric.py:294:42: // -> /": "C // 1 == C / 1 and C // C == C / C",
    # warp.sample: tensor is checked to be (B, C, H, W)
    "geomloss/warp.py:457:28: - -> ": "shape[2:] of the 4-d tensor is shape[-2:]",
    # objective._depth_scales: `if d.shape[-2:] != (H, W)` skips resizing a depth map that is
    # already H x W. With shape[2:] or shape[-3:] of the (B, 3, 1, h, w) map the test is always
    # true, and the full-size map goes through F.interpolate to its own size: bilinear with
    # align_corners=False at scale 1 samples each pixel's centre with weights exactly 1 and 0,
    # the identity for finite depths (value and gradient); judged, not proven, for non-finite
    # ones, where 0 * inf would spread a NaN to the neighbours
    "geomloss/objective.py:338:19: - -> ": "resizing an H x W map to H x W is the identity",
    "geomloss/objective.py:338:20: 2 -> 3": "resizing an H x W map to H x W is the identity",
    # objective._smooth_term: the (B, 1, h, w) depth and the (B, 3, H, W) image are both 4-d,
    # so shape[2:] is shape[-2:]; with shape[-3:] on either side the test is always true and an
    # image already h x w is area-resized to its own size, each output pixel the mean of exactly
    # its own input pixel (the identity, value and gradient)
    "geomloss/objective.py:507:19: - -> ": "shape[2:] of the 4-d depth is shape[-2:]",
    "geomloss/objective.py:507:20: 2 -> 3": "area-resizing an h x w image to h x w is the identity",
    "geomloss/objective.py:507:40: - -> ": "shape[2:] of the 4-d image is shape[-2:]",
    "geomloss/objective.py:507:41: 2 -> 3": "area-resizing an h x w image to h x w is the identity",
    "geomloss/objective.py:508:55: - -> ": "shape[2:] of the 4-d depth is shape[-2:]",
    # smoothness_loss divides the disparity by its per-image mean (Eq. 4), so 2/D and 1/D give
    # the same term up to rounding
    "geomloss/objective.py:509:27: 1.0 -> 2.0": "the smoothness of a mean-normalised 2/D is 1/D's",
    # snippet_losses: `assert matches is not None and matches_valid is not None` only narrows
    # the types; _check_inputs has already refused a configuration that uses matches without
    # both (tests: "matches: required"), so the `or` assert passes whenever the `and` one does
    "geomloss/objective.py:599:39: and -> or": "an assert that _check_inputs already guarantees",
    "geomloss/objective.py:609:35: and -> or": "an assert that _check_inputs already guarantees",
}


_BINOPS = {
    ast.Add: ("+", ["-"]),
    ast.Sub: ("-", ["+"]),
    ast.Mult: ("*", ["/"]),
    ast.Div: ("/", ["*"]),
    ast.Pow: ("**", ["*"]),
    ast.FloorDiv: ("//", ["/"]),
    ast.BitAnd: ("&", ["|"]),
    ast.BitOr: ("|", ["&"]),
}
_COMPARES = {
    ast.Lt: ("<", ["<="]),
    ast.LtE: ("<=", ["<"]),
    ast.Gt: (">", [">="]),
    ast.GtE: (">=", [">"]),
    ast.Eq: ("==", ["!="]),
    ast.NotEq: ("!=", ["=="]),
    ast.Is: ("is", ["is not"]),
    ast.IsNot: ("is not", ["is"]),
    ast.In: ("in", ["not in"]),
    ast.NotIn: ("not in", ["in"]),
}
_BOOLOPS = {ast.And: ("and", ["or"]), ast.Or: ("or", ["and"])}
_UNARY = {ast.USub: "-", ast.Not: "not", ast.Invert: "~"}


class Mutant(NamedTuple):
    path: str  # relative to the repository root, e.g. "geomloss/se3.py"
    line: int  # 1-based
    col: int  # 0-based, in characters
    end: int  # end column of the replaced text (same line)
    old: str
    new: str

    @property
    def id(self) -> str:
        return f"{self.path}:{self.line}:{self.col}: {self.old} -> {self.new}"

    def apply(self, source: str) -> str:
        lines = source.splitlines(keepends=True)
        text = lines[self.line - 1]
        assert text[self.col : self.end] == self.old, (self.id, text)
        lines[self.line - 1] = text[: self.col] + self.new + text[self.end :]
        return "".join(lines)


def _test_file_of(module: str) -> str:
    """The test file of a module: ``geomloss/X.py`` -> ``tests/test_X.py``, a private
    ``geomloss/_X.py`` -> ``tests/test_X.py``, and ``geomloss/pkg/X.py`` ->
    ``tests/test_pkg_X.py`` where that file exists, else ``tests/test_X.py``
    (``geomloss/metrics/depth.py`` -> ``tests/test_metrics_depth.py``,
    ``geomloss/metrics/trajectory_io.py`` -> ``tests/test_trajectory_io.py``)."""
    parts = Path(module).with_suffix("").parts[1:]  # below geomloss/
    stem = parts[-1]
    if stem.startswith("_") and not stem.startswith("__"):  # _checks, not __init__
        stem = stem[1:]
    if len(parts) > 1:
        qualified = f"tests/test_{'_'.join(parts[:-1])}_{stem}.py"
        if (Path(__file__).resolve().parents[1] / qualified).is_file():
            return qualified
    return f"tests/test_{stem}.py"


def _annotation_nodes(tree: ast.AST) -> set[int]:
    """ids of every node inside an annotation (never evaluated here, so never mutated)."""
    roots: list[ast.AST] = []
    for node in ast.walk(tree):
        if isinstance(node, ast.arg | ast.AnnAssign) and node.annotation is not None:
            roots.append(node.annotation)
        elif isinstance(node, ast.FunctionDef | ast.AsyncFunctionDef) and node.returns:
            roots.append(node.returns)
    return {id(n) for root in roots for n in ast.walk(root)}


def _constant_variants(value: int | float, arithmetic: bool) -> list[int | float]:
    kind = type(value)  # 0 <-> 1 keeps the literal's type (1.0 -> 0.0)
    if value == 0:
        return [kind(1)]
    out: list[int | float] = [kind(0)] if value == 1 else []
    if isinstance(value, float) or arithmetic:
        out.append(value * 1.01)
    out.append(value + 1)
    return out


def generate(path: str, source: str) -> list[Mutant]:
    """Every mutant of ``source`` (the text of ``path``), in source order."""
    tree = ast.parse(source)
    lines = source.splitlines(keepends=True)
    skip = _annotation_nodes(tree)
    tokens = [t for t in tokenize.generate_tokens(io.StringIO(source).readline)
              if t.type in (tokenize.OP, tokenize.NAME, tokenize.NUMBER)]  # fmt: skip

    def chars(line: int, byte_col: int) -> int:  # ast columns count UTF-8 bytes
        return len(lines[line - 1].encode()[:byte_col].decode())

    def start(n: ast.AST) -> tuple[int, int]:
        return n.lineno, chars(n.lineno, n.col_offset)  # type: ignore[attr-defined]

    def end(n: ast.AST) -> tuple[int, int]:
        return n.end_lineno, chars(n.end_lineno, n.end_col_offset)  # type: ignore[attr-defined]

    def operator(after: ast.AST, before: ast.AST, text: str) -> tuple[int, int, int] | None:
        """(line, col, end col) of the operator ``text`` between two operands."""
        words = text.split()
        lo, hi = end(after), start(before)
        between = [t for t in tokens if lo <= t.start and t.end <= hi]
        for i, t in enumerate(between):
            if [u.string for u in between[i : i + len(words)]] == words:
                last = between[i + len(words) - 1]
                if last.end[0] == t.start[0]:
                    return t.start[0], t.start[1], last.end[1]
        return None

    found: list[Mutant] = []

    def add(where: tuple[int, int, int] | None, old: str, news: list[str]) -> None:
        if where is None:
            return
        line, col, stop = where
        if lines[line - 1][col:stop] != old:  # written differently (e.g. split lines): skip
            return
        found.extend(Mutant(path, line, col, stop, old, new) for new in news)

    arithmetic = {
        id(side)
        for node in ast.walk(tree)
        if isinstance(node, ast.BinOp)
        for side in (node.left, node.right)
    }
    for node in ast.walk(tree):
        if id(node) in skip:
            continue
        if isinstance(node, ast.BinOp) and type(node.op) in _BINOPS:
            old, news = _BINOPS[type(node.op)]
            add(operator(node.left, node.right, old), old, news)
        elif isinstance(node, ast.Compare):
            operands = [node.left, *node.comparators]
            for op, a, b in zip(node.ops, operands, operands[1:], strict=False):
                if type(op) in _COMPARES:
                    old, news = _COMPARES[type(op)]
                    add(operator(a, b, old), old, news)
        elif isinstance(node, ast.BoolOp):
            old, news = _BOOLOPS[type(node.op)]
            for a, b in zip(node.values, node.values[1:], strict=False):
                add(operator(a, b, old), old, news)
        elif isinstance(node, ast.UnaryOp) and type(node.op) in _UNARY:
            (line, col), (oline, ocol) = start(node), start(node.operand)
            if line == oline:
                old = lines[line - 1][col:ocol]
                if old.strip() == _UNARY[type(node.op)]:
                    add((line, col, ocol), old, [""])
        elif (isinstance(node, ast.Constant) and isinstance(node.value, int | float)
              and not isinstance(node.value, bool)):  # fmt: skip
            (line, col), (eline, ecol) = start(node), end(node)
            if line == eline:
                old = lines[line - 1][col:ecol]
                news = [repr(v) for v in _constant_variants(node.value, id(node) in arithmetic)]
                add((line, col, ecol), old, [n for n in news if n != old])
    found.sort(key=lambda m: (m.line, m.col, m.new))
    # keep only mutants whose result still parses (e.g. never a dropped sign before `**`)
    out = []
    for m in found:
        try:
            ast.parse(m.apply(source))
        except SyntaxError:
            continue
        out.append(m)
    return out


def _pytest(work: Path, env: dict[str, str], test: str, timeout: float) -> tuple[str, float]:
    """Run one test file in the scratch copy: ("pass" | "fail" | "timeout" | "error", seconds)."""
    t0 = time.perf_counter()
    try:
        run = subprocess.run(
            [sys.executable, "-m", "pytest", "-x", "-q", "-p", "no:cacheprovider", test],
            cwd=work, env=env, capture_output=True, text=True, timeout=timeout,
        )  # fmt: skip
    except subprocess.TimeoutExpired:
        return "timeout", time.perf_counter() - t0
    # 0: passed; 1: a test failed; 2, 3: interrupted or an internal error (e.g. the mutant
    # broke the import); 4, 5: a usage error or no tests, which says nothing about the mutant.
    outcome = {0: "pass", 1: "fail", 2: "fail", 3: "fail"}.get(run.returncode, "error")
    return outcome, time.perf_counter() - t0


def _scratch_env(work: Path) -> dict[str, str]:
    """The environment in which the scratch copy's geomloss is the one imported (checked)."""
    env = {**os.environ, "PYTHONPATH": str(work), "PYTHONDONTWRITEBYTECODE": "1"}
    probe = [sys.executable, "-c", "import geomloss; print(geomloss.__file__)"]
    where = subprocess.run(probe, cwd=work, env=env, capture_output=True, text=True, check=True)
    if not Path(where.stdout.strip()).resolve().is_relative_to(work.resolve()):
        raise SystemExit(f"mutation: geomloss imports from {where.stdout.strip()}, not the copy")
    return env


def _part(text: str, parser: argparse.ArgumentParser) -> tuple[int, int]:
    """``K/N`` as two integers with 1 <= K <= N."""
    try:
        k, n = (int(v) for v in text.split("/"))
    except ValueError:
        parser.error(f"--part: expected K/N, e.g. 1/2, got {text!r}")
    if not 1 <= k <= n:
        parser.error(f"--part: expected 1 <= K <= N, got {text!r}")
    return k, n


def main(argv: list[str] | None = None) -> int:
    parser = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    parser.add_argument("--module", action="append", default=[],
                        help="module to mutate, e.g. geomloss/se3.py (repeatable)")
    parser.add_argument("--sample", type=float, default=1.0,
                        help="fraction of each module's mutants to run (default 1: all)")
    parser.add_argument("--seed", type=int, default=0, help="seed of the sample (default 0)")
    parser.add_argument("--max", type=int, default=None, help="at most N mutants per module")
    parser.add_argument("--part", default=None, metavar="K/N",
                        help="run every N-th chosen mutant from the K-th (one share of a run that "
                             "N processes split; each prints its own score)")
    parser.add_argument("--id", action="append", default=[],
                        help="run exactly this mutant (an id as printed; repeatable)")
    parser.add_argument("--timeout", type=float, default=None,
                        help="seconds per test run (default: 3x the unmutated run + 30 s)")
    parser.add_argument("--min-score", type=float, default=None,
                        help="exit 1 if a module scores below this")
    parser.add_argument("--list", action="store_true", help="print the mutants' ids, run none")
    args = parser.parse_args(argv)
    if not 0.0 < args.sample <= 1.0:
        parser.error("--sample: expected a fraction in (0, 1]")
    part = _part(args.part, parser) if args.part else (1, 1)
    root = Path(__file__).resolve().parents[1]
    modules = list(dict.fromkeys(args.module + [i.split(":", 1)[0] for i in args.id]))
    if not modules:
        parser.error("name at least one --module (or --id)")
    chosen: dict[str, list[Mutant]] = {}
    for module in modules:
        if not (root / module).is_file() or not (root / _test_file_of(module)).is_file():
            parser.error(f"{module}: no such module, or no {_test_file_of(module)}")
        every = generate(module, (root / module).read_text())
        ids = {m.id for m in every}
        for stale in sorted(k for k in EQUIVALENT if k.startswith(module + ":") and k not in ids):
            print(f"stale EQUIVALENT entry (no such mutant now): {stale}")
        if args.id:
            picked = [m for m in every if m.id in args.id]
            missing = [i for i in args.id if i.startswith(module + ":") and i not in ids]
            if missing:
                parser.error(f"no such mutant: {missing[0]}")
        else:
            k = min(len(every), max(1, round(args.sample * len(every))))
            # one stream per module and seed: adding a module leaves the others' samples alone
            rng = random.Random(f"{args.seed}:{module}")
            picked = sorted(rng.sample(every, k), key=every.index)
        if args.max is not None:
            picked = picked[: args.max]
        picked = picked[part[0] - 1 :: part[1]]
        chosen[module] = picked
        print(f"{module}: {len(every)} mutants, {len(picked)} chosen -> {_test_file_of(module)}")
    if args.list:
        for picked in chosen.values():
            for m in picked:
                print(f"{m.id}{'   [equivalent]' if m.id in EQUIVALENT else ''}")
        return 0

    rows, failed = [], False
    with tempfile.TemporaryDirectory(prefix="geomloss-mutation-") as tmp:
        work = Path(tmp)
        _copy_tracked(root, work)
        env = _scratch_env(work)
        for module, picked in chosen.items():
            test, target = _test_file_of(module), work / module
            source = target.read_text()
            outcome, base = _pytest(work, env, test, timeout=3600)
            if outcome != "pass":
                print(f"{module}: {test} fails unmutated ({outcome}); its mutants are not run")
                failed = True
                continue
            timeout = args.timeout or 3 * base + 30
            print(f"{module}: unmutated {test} passes in {base:.0f} s; timeout {timeout:.0f} s")
            killed, survivors, equivalent, errors, spent = 0, [], 0, 0, 0.0
            for n, m in enumerate(picked, 1):
                if m.id in EQUIVALENT:
                    equivalent += 1
                    print(f"  [{n}/{len(picked)}] equivalent {m.id}", flush=True)
                    continue
                target.write_text(m.apply(source))
                try:
                    outcome, seconds = _pytest(work, env, test, timeout)
                finally:
                    target.write_text(source)
                spent += seconds
                if outcome == "error":
                    errors += 1
                elif outcome == "pass":
                    survivors.append(m)
                else:
                    killed += 1
                tag = {"pass": "SURVIVED", "fail": "killed", "timeout": "killed (timeout)",
                       "error": "ERROR"}[outcome]  # fmt: skip
                print(f"  [{n}/{len(picked)}] {tag:16s} {m.id} [{seconds:.0f} s]", flush=True)
            run = len(picked) - equivalent - errors
            score = killed / run if run else float("nan")
            rows.append((module, len(picked), killed, len(survivors), equivalent, errors, score,
                         spent / max(run, 1)))  # fmt: skip
            failed |= errors > 0
            if args.min_score is not None and not score >= args.min_score:
                failed = True
            if survivors:
                lines = source.splitlines()
                print(f"  survivors of {module}:")
                for m in survivors:
                    print(f"    {m.id}\n        {lines[m.line - 1].strip()}")
    header = ("module", "tried", "killed", "survived", "equivalent", "errors", "score", "s/mutant")
    print("\n" + " | ".join(header))
    for module, tried, k, s, e, err, score, per in rows:
        print(f"{module} | {tried} | {k} | {s} | {e} | {err} | {score:.3f} | {per:.1f}")
    return 1 if failed and args.min_score is not None else 0


if __name__ == "__main__":
    sys.exit(main())
