"""SIFT matches of 3-frame snippets: ratio test, F-matrix RANSAC, three-view confirmation.

The paper supervises depth and pose with sparse SIFT correspondences (its Eqs. 6-7). A pairwise
filter (Lowe's ratio test, then RANSAC on the fundamental matrix) keeps every outlier that happens
to lie near its epipolar line: on a forward-driving car the epipolar lines are the radial lines
through the focus of expansion, so a repeated texture matched one period away along such a line
passes the check. The paper therefore confirms each match in a third view: a target keypoint
matched into the previous frame (frame 1) and into the next frame (frame 3) is kept only if the
direct frame-1 <-> frame-3 match of its frame-1 keypoint lands on the same frame-3 keypoint
(within ``tol`` pixels). A wrong match survives only if three independent matchings make the same
mistake consistently.

Everything here is NumPy + OpenCV on ``uint8`` images at the training resolution; the output
follows the library's convention (docs: Conventions): rows ``(x_t, y_t, x_s, y_s)`` in pixels,
target first, pixel centres at integers, padding through ``valid`` only.

Example:
    >>> import numpy as np
    >>> rng = np.random.default_rng(0)
    >>> img = (rng.random((128, 416)) * 255).astype(np.uint8)
    >>> out = snippet_matches(img, img, img, max_matches=100)
    >>> out.matches.shape, out.valid.shape, out.matches.dtype
    ((2, 100, 4), (2, 100), dtype('float32'))
"""

from __future__ import annotations

import os
from dataclasses import dataclass, field
from typing import Any

import cv2
import numpy as np

from examples.kitti.dump import Dump, read_snippets

__all__ = [
    "MatchConfig",
    "Features",
    "PairMatches",
    "SnippetMatches",
    "detect",
    "ratio_match",
    "ransac_filter",
    "snippet_matches",
    "match_errors",
    "STAGES",
    "match_report",
]

#: The matching stages a diagnostics dump stores (``<stage>_<pair>`` arrays in a match file).
STAGES = ("ratio", "ransac", "confirmed", "selected")

_METHODS = {
    "ransac": cv2.FM_RANSAC,
    "usac_default": cv2.USAC_DEFAULT,
    "usac_accurate": cv2.USAC_ACCURATE,
    "usac_magsac": cv2.USAC_MAGSAC,
}


@dataclass(frozen=True)
class MatchConfig:
    """Parameters of the matching pipeline (defaults tuned at 128x416, see docs/kitti_prepare.md).

    Attributes:
        max_matches: matches kept per pair (``N`` of the output).
        ratio: Lowe's ratio-test threshold (nearest / second-nearest descriptor distance).
        ransac: RANSAC variant for the fundamental matrix, one of ``_METHODS``.
        ransac_threshold: maximal point-to-epipolar-line distance of an inlier, in pixels.
        ransac_confidence: RANSAC confidence.
        ransac_iters: maximal RANSAC iterations.
        tol: three-view tolerance in pixels between the chained and the direct frame-3 keypoint.
        three_view: if ``False``, skip the confirmation (pairwise matches, for ablations only;
            the two pairs then use different target keypoints).
        contrast_threshold: SIFT contrast threshold (OpenCV default 0.04; lower gives more
            keypoints on the small training images).
        max_keypoints: SIFT keeps at most this many keypoints (the strongest; 0 = all). Bounds
            the brute-force matching time on highly textured frames.
        grid: ``(rows, cols)`` of the spatial grid used to spread the selected matches.
        seed: seed of OpenCV's RNG before each RANSAC call (deterministic output).
    """

    max_matches: int = 100
    ratio: float = 0.8
    ransac: str = "ransac"
    ransac_threshold: float = 0.5
    ransac_confidence: float = 0.999
    ransac_iters: int = 2000
    tol: float = 1.0
    three_view: bool = True
    contrast_threshold: float = 0.02
    max_keypoints: int = 2000
    grid: tuple[int, int] = (4, 12)
    seed: int = 0

    def __post_init__(self) -> None:
        if self.ransac not in _METHODS:
            raise ValueError(f"ransac: expected one of {sorted(_METHODS)}, got {self.ransac!r}")
        if self.max_matches < 1:
            raise ValueError(f"max_matches: expected a positive value, got {self.max_matches}")
        if not 0.0 < self.ratio <= 1.0:
            raise ValueError(f"ratio: expected a value in (0, 1], got {self.ratio}")


@dataclass
class Features:
    """SIFT keypoints of one image: ``xy (K, 2)`` float32 pixels, ``desc (K, 128)`` float32."""

    xy: np.ndarray
    desc: np.ndarray


@dataclass
class PairMatches:
    """Index pairs ``(query, train)`` of keypoints with their ratio-test ratios, ``(M,)`` each."""

    query: np.ndarray
    train: np.ndarray
    ratio: np.ndarray

    def subset(self, keep: np.ndarray) -> PairMatches:
        return PairMatches(self.query[keep], self.train[keep], self.ratio[keep])

    def rows(self, a: Features, b: Features) -> np.ndarray:
        """The matches as ``(M, 4)`` float32 rows ``(x_a, y_a, x_b, y_b)``."""
        return np.concatenate([a.xy[self.query], b.xy[self.train]], axis=1).astype(np.float32)


@dataclass
class SnippetMatches:
    """Matches of one snippet and, for diagnostics, every intermediate stage.

    Attributes:
        matches: ``(2, N, 4)`` float32 rows ``(x_t, y_t, x_s, y_s)``; pair 0 = target <-> previous
            frame, pair 1 = target <-> next frame. Rows past the valid ones are zero.
        valid: ``(2, N)`` bool.
        stages: per pair, a dict ``stage -> (M, 4)`` float32 rows (target first) with stages
            ``"ratio"`` (after the ratio test), ``"ransac"`` (after the fundamental-matrix
            RANSAC), ``"confirmed"`` (after three-view confirmation), ``"selected"`` (what is
            stored). Filled only when asked for (``diagnostics=True``).
        num_keypoints: ``(3,)`` keypoints detected in (previous, target, next).
    """

    matches: np.ndarray
    valid: np.ndarray
    stages: list[dict[str, np.ndarray]] = field(default_factory=list)
    num_keypoints: tuple[int, int, int] = (0, 0, 0)


def _gray(image: np.ndarray) -> np.ndarray:
    if image.dtype != np.uint8:
        raise TypeError(f"image: expected dtype uint8, got {image.dtype}")
    if image.ndim == 2:
        return image
    if image.ndim == 3 and image.shape[2] == 3:
        # Images are handled as OpenCV reads them (BGR); the grey value weights differ from RGB
        # only by the order of the coefficients, which does not matter for SIFT's repeatability.
        return cv2.cvtColor(image, cv2.COLOR_BGR2GRAY)
    raise ValueError(f"image: expected shape (H, W) or (H, W, 3), got {image.shape}")


def detect(image: np.ndarray, config: MatchConfig = MatchConfig()) -> Features:
    """Detect SIFT keypoints and descriptors on a ``uint8`` grey or BGR image.

    Args:
        image: ``(H, W)`` or ``(H, W, 3)`` uint8.
        config: matching parameters (``contrast_threshold``).

    Returns:
        Features with ``xy (K, 2)`` in pixels (centres at integers, as OpenCV's keypoints) and
        ``desc (K, 128)``.

    Example:
        >>> img = (np.random.default_rng(0).random((64, 96)) * 255).astype(np.uint8)
        >>> f = detect(img)
        >>> f.xy.shape[1], f.desc.shape[1]
        (2, 128)
    """
    sift = cv2.SIFT_create(nfeatures=config.max_keypoints,
                           contrastThreshold=config.contrast_threshold)
    kps, desc = sift.detectAndCompute(_gray(image), None)
    xy = np.array([k.pt for k in kps], dtype=np.float32).reshape(-1, 2)
    if desc is None:
        desc = np.zeros((0, 128), np.float32)
    return Features(xy, desc.astype(np.float32))


def ratio_match(a: Features, b: Features, ratio: float = 0.8) -> PairMatches:
    """Nearest-neighbour descriptor matches from ``a`` to ``b`` that pass Lowe's ratio test.

    Each keypoint of ``b`` is used at most once: when several keypoints of ``a`` pick the same
    ``b`` keypoint, only the one with the smallest descriptor distance is kept (a many-to-one
    match is at least partly wrong, and RANSAC cannot tell which part).

    Args:
        a: query features.
        b: train features.
        ratio: threshold on ``d1 / d2`` (nearest over second-nearest distance).

    Returns:
        PairMatches with query indices into ``a``, train indices into ``b`` and the ratios.
    """
    empty = PairMatches(np.zeros(0, np.int64), np.zeros(0, np.int64), np.zeros(0, np.float32))
    if len(a.desc) < 1 or len(b.desc) < 2:
        return empty
    knn = cv2.BFMatcher(cv2.NORM_L2).knnMatch(a.desc, b.desc, k=2)
    q, t, r, d = [], [], [], []
    for pair in knn:
        if len(pair) < 2:
            continue
        m, n = pair
        # d2 == 0 means two identical descriptors in b: ambiguous by definition.
        if n.distance > 0 and m.distance < ratio * n.distance:
            q.append(m.queryIdx)
            t.append(m.trainIdx)
            r.append(m.distance / n.distance)
            d.append(m.distance)
    if not q:
        return empty
    q_a, t_a, r_a, d_a = (np.asarray(v) for v in (q, t, r, d))
    order = np.lexsort((q_a, d_a))  # by distance, ties by query index (deterministic)
    _, first = np.unique(t_a[order], return_index=True)
    keep = np.sort(order[first])
    return PairMatches(q_a[keep].astype(np.int64), t_a[keep].astype(np.int64),
                       r_a[keep].astype(np.float32))


def ransac_filter(
    xy_a: np.ndarray, xy_b: np.ndarray, config: MatchConfig = MatchConfig()
) -> np.ndarray:
    """Inlier mask of a fundamental matrix fitted robustly to the correspondences.

    Args:
        xy_a: ``(M, 2)`` pixels in image a.
        xy_b: ``(M, 2)`` pixels in image b.
        config: RANSAC variant, threshold (pixels), confidence, iterations, seed.

    Returns:
        ``(M,)`` bool; all ``False`` when fewer than 8 correspondences are given or no model is
        found (an 8-point fit of fewer points would accept anything).
    """
    m = len(xy_a)
    if m < 8:
        return np.zeros(m, bool)
    cv2.setRNGSeed(config.seed)
    _, mask = cv2.findFundamentalMat(
        xy_a.astype(np.float64),
        xy_b.astype(np.float64),
        _METHODS[config.ransac],
        config.ransac_threshold,
        config.ransac_confidence,
        config.ransac_iters,
    )
    if mask is None:
        return np.zeros(m, bool)
    return mask.reshape(-1).astype(bool)[:m]


def _filtered(a: Features, b: Features, config: MatchConfig) -> tuple[PairMatches, PairMatches]:
    """Ratio-test matches and their RANSAC inliers."""
    raw = ratio_match(a, b, config.ratio)
    keep = ransac_filter(a.xy[raw.query], b.xy[raw.train], config)
    return raw, raw.subset(keep)


def _spread(xy: np.ndarray, score: np.ndarray, k: int, shape: tuple[int, int],
            grid: tuple[int, int]) -> np.ndarray:
    """Indices of up to ``k`` points, spread over a grid: best of every cell first, then 2nd, ...

    A plain top-k by score clusters on the most textured facade; the epipolar and re-projection
    losses constrain the pose better with matches spread over the image.
    """
    if len(xy) == 0:
        return np.zeros(0, np.int64)
    h, w = shape
    rows = np.clip((xy[:, 1] / h * grid[0]).astype(np.int64), 0, grid[0] - 1)
    cols = np.clip((xy[:, 0] / w * grid[1]).astype(np.int64), 0, grid[1] - 1)
    cell = rows * grid[1] + cols
    order = np.lexsort((np.arange(len(xy)), score, cell))  # by cell, then score
    sorted_cell = cell[order]
    starts = np.searchsorted(sorted_cell, sorted_cell, side="left")
    rank = np.empty(len(xy), np.int64)
    rank[order] = np.arange(len(xy)) - starts  # rank of each point inside its cell
    pick = np.lexsort((np.arange(len(xy)), score, rank))
    return pick[:k]


def snippet_matches(
    prev: np.ndarray | Features,
    target: np.ndarray | Features,
    next_: np.ndarray | Features,
    config: MatchConfig | None = None,
    *,
    max_matches: int | None = None,
    diagnostics: bool = False,
    shape: tuple[int, int] | None = None,
) -> SnippetMatches:
    """Three-view-confirmed SIFT matches of a snippet (previous, target, next).

    Steps, per pair (target <-> previous, target <-> next, and previous <-> next): SIFT on each
    image, ratio-test matching, RANSAC on the fundamental matrix. Then a target keypoint ``i``
    with RANSAC matches ``i -> j`` (previous frame) and ``i -> k`` (next frame) is confirmed iff
    the previous <-> next RANSAC match of ``j`` exists and lands within ``config.tol`` pixels of
    keypoint ``k``. Of the confirmed triplets up to ``max_matches`` are kept, spread over a
    spatial grid, best ratio first; the same target keypoints are used for both pairs.

    Args:
        prev: frame 1 (k-1), ``(H, W)`` or ``(H, W, 3)`` uint8 (BGR), training resolution, or
            its :func:`detect` output (a caller that walks a video detects each frame once).
        target: frame 2 (k), same shape (or Features).
        next_: frame 3 (k+1), same shape (or Features).
        shape: ``(H, W)`` of the images; needed only when all three inputs are Features.
        config: matching parameters.
        max_matches: overrides ``config.max_matches``.
        diagnostics: also return every intermediate stage (``SnippetMatches.stages``).

    Returns:
        SnippetMatches with ``matches (2, N, 4)`` float32 (target first) and ``valid (2, N)``.
    """
    config = config or MatchConfig()
    n = max_matches or config.max_matches
    images = [x for x in (prev, target, next_) if not isinstance(x, Features)]
    if any(x.shape[:2] != images[0].shape[:2] for x in images):
        raise ValueError(
            f"next_: expected the image size of prev and target, got "
            f"{[tuple(x.shape) for x in images]}"
        )
    if shape is None:
        if not images:
            raise ValueError("shape: expected (H, W) when all three inputs are Features, got None")
        shape = tuple(images[0].shape[:2])
    f1, f2, f3 = (x if isinstance(x, Features) else detect(x, config)
                  for x in (prev, target, next_))
    raw_t1, ran_t1 = _filtered(f2, f1, config)
    raw_t3, ran_t3 = _filtered(f2, f3, config)

    if config.three_view:
        _, ran_13 = _filtered(f1, f3, config)
        # Lookup tables: target kp -> frame-1 kp, target kp -> frame-3 kp, frame-1 kp -> frame-3 kp.
        to1 = np.full(len(f2.xy), -1, np.int64)
        to1[ran_t1.query] = ran_t1.train
        to3 = np.full(len(f2.xy), -1, np.int64)
        to3[ran_t3.query] = ran_t3.train
        direct = np.full(len(f1.xy), -1, np.int64)
        direct[ran_13.query] = ran_13.train
        # Candidates: target keypoints matched into both frames with a direct 1 -> 3 match.
        i1 = np.nonzero(to1[ran_t3.query] >= 0)[0]  # rows of ran_t3 whose target kp has a 1-match
        tgt = ran_t3.query[i1]
        j, k = to1[tgt], to3[tgt]
        kd = direct[j]
        ok = kd >= 0
        dist = np.full(len(tgt), np.inf, np.float32)
        dist[ok] = np.linalg.norm(f3.xy[kd[ok]] - f3.xy[k[ok]], axis=1)
        conf = dist <= config.tol
        tgt = tgt[conf]
        r1 = np.zeros(len(f2.xy), np.float32)
        r1[ran_t1.query] = ran_t1.ratio
        r3 = np.zeros(len(f2.xy), np.float32)
        r3[ran_t3.query] = ran_t3.ratio
        con_t1 = PairMatches(tgt, to1[tgt], r1[tgt])
        con_t3 = PairMatches(tgt, to3[tgt], r3[tgt])
        score = np.maximum(con_t1.ratio, con_t3.ratio)
        pick = _spread(f2.xy[tgt], score, n, shape, config.grid)
        sel = [con_t1.subset(pick), con_t3.subset(pick)]
        confirmed = [con_t1, con_t3]
    else:
        confirmed = [ran_t1, ran_t3]
        sel = [
            p.subset(_spread(f2.xy[p.query], p.ratio, n, shape, config.grid))
            for p in confirmed
        ]

    matches = np.zeros((2, n, 4), np.float32)
    valid = np.zeros((2, n), bool)
    for p, (s, fs) in enumerate(zip(sel, (f1, f3), strict=True)):
        rows = s.rows(f2, fs)
        matches[p, : len(rows)] = rows
        valid[p, : len(rows)] = True

    stages: list[dict[str, np.ndarray]] = []
    if diagnostics:
        for raw, ran, con, s, fs in zip(
            (raw_t1, raw_t3), (ran_t1, ran_t3), confirmed, sel, (f1, f3), strict=True
        ):
            stages.append(
                {
                    "ratio": raw.rows(f2, fs),
                    "ransac": ran.rows(f2, fs),
                    "confirmed": con.rows(f2, fs),
                    "selected": s.rows(f2, fs),
                }
            )
    return SnippetMatches(matches, valid, stages, (len(f1.xy), len(f2.xy), len(f3.xy)))


def match_errors(
    rows: np.ndarray,
    T_st: np.ndarray,
    K: np.ndarray,
    size: tuple[int, int],
    depth: np.ndarray | None = None,
    moving: np.ndarray | None = None,
) -> dict[str, np.ndarray]:
    """Judge matches against ground truth (for tests and reports, never in training).

    The symmetric epipolar distance under the true pose (pixels, the sum of both point-to-line
    distances, :func:`geomloss.epipolar.symmetric_epipolar_distance` with ``units="pixel"``) and,
    with a GT depth of the target, the re-projection error ``|pi(K (R D(p_t) K^-1 p_t + t)) -
    p_s|``. The depth map may have another resolution than the matches (e.g. the full-resolution
    render): a match pixel ``x`` looks up the nearest GT pixel at ``(x + 0.5) W0 / W - 0.5``
    (nearest, not bilinear: interpolating across an occlusion edge invents depths).

    Args:
        rows: ``(M, 4)`` matches ``(x_t, y_t, x_s, y_s)`` at resolution ``size``.
        T_st: ``(4, 4)`` true target-to-source pose.
        K: ``(3, 3)`` intrinsics at resolution ``size`` (same for both views).
        size: ``(H, W)`` of the images the matches live in.
        depth: ``(H0, W0)`` GT camera-z depth of the target, ``<= 0`` where unknown (sky).
        moving: ``(H0, W0)`` bool, target pixels on independently moving objects.

    Returns:
        ``"epipolar"`` (M,), and with ``depth`` ``"reprojection"`` (M,, ``inf`` without depth
        or behind the source camera) and ``"has_depth"`` (M,) bool; with ``moving``,
        ``"moving"`` (M,) bool.

    Example:
        >>> K = np.array([[100.0, 0, 50], [0, 100.0, 40], [0, 0, 1]])
        >>> T = np.eye(4); T[0, 3] = 0.5
        >>> rows = np.array([[50.0, 40.0, 55.0, 40.0]])   # depth 10 m, 0.5 m baseline: 5 px
        >>> e = match_errors(rows, T, K, (80, 100), depth=np.full((80, 100), 10.0))
        >>> e["epipolar"].round(6).tolist(), e["reprojection"].round(6).tolist()
        ([0.0], [0.0])
    """
    import torch

    from geomloss.epipolar import symmetric_epipolar_distance

    rows = np.asarray(rows, np.float64).reshape(-1, 4)
    T = torch.as_tensor(np.asarray(T_st, np.float64))[None]
    Kt = torch.as_tensor(np.asarray(K, np.float64))
    out = {
        "epipolar": symmetric_epipolar_distance(
            torch.as_tensor(rows)[None], T, Kt, units="pixel"
        )[0].numpy()
    }
    H, W = size

    def lookup(grid: np.ndarray) -> np.ndarray:
        h0, w0 = grid.shape[:2]
        x0 = np.clip(np.rint((rows[:, 0] + 0.5) * w0 / W - 0.5).astype(np.int64), 0, w0 - 1)
        y0 = np.clip(np.rint((rows[:, 1] + 0.5) * h0 / H - 0.5).astype(np.int64), 0, h0 - 1)
        return grid[y0, x0]

    if depth is not None:
        z = lookup(np.asarray(depth, np.float64))
        has = z > 0
        ray = np.c_[rows[:, :2], np.ones(len(rows))] @ np.linalg.inv(K).T
        X = ray * np.where(has, z, 1.0)[:, None] @ np.asarray(T_st)[:3, :3].T + T_st[:3, 3]
        uvw = X @ np.asarray(K).T
        front = uvw[:, 2] > 1e-6
        uv = uvw[:, :2] / np.where(front, uvw[:, 2], 1.0)[:, None]
        err = np.linalg.norm(uv - rows[:, 2:], axis=1)
        out["reprojection"] = np.where(has & front, err, np.inf)
        out["has_depth"] = has
    if moving is not None:
        out["moving"] = lookup(np.asarray(moving, bool))
    return out


# ----------------------------------------------------------------------------- the match report


def _judge_snippet(d: Dump, seq: str, frames: tuple[str, str, str], T_w: dict[str, np.ndarray],
                   size: tuple[int, int], acc: dict[str, dict[str, list]]) -> None:
    """Add one snippet's per-stage match errors (both pairs) to the accumulators ``acc``."""
    K = np.loadtxt(d.cam(seq))
    gt_file = d.gt(seq, frames[1])
    depth = moving = None
    if gt_file.is_file():
        with np.load(gt_file) as g:
            depth, moving = g["depth"], g["moving"]
    with np.load(d.matches(seq, frames[1])) as z:
        if "ratio_0" not in z:
            raise ValueError(f"{d.seq(seq)}: prepared without --diagnostics, nothing to judge")
        stages = {k: [z[f"{k}_{p}"] for p in (0, 1)] for k in STAGES}
    for k, pair_rows in stages.items():
        for p, src in enumerate((frames[0], frames[2])):
            T_st = np.linalg.inv(T_w[src]) @ T_w[frames[1]]
            e = match_errors(pair_rows[p], T_st, K, size, depth, moving)
            a = acc[k]
            a["n"].append(len(pair_rows[p]))
            a["epi"].append(e["epipolar"])
            if depth is not None:
                a["rep"].append(e["reprojection"])
                a["static"].append(e["has_depth"] & ~e["moving"])
                a["moving"].append(e["moving"])


def _stage_numbers(acc: dict[str, dict[str, list]], threshold: float) -> dict[str, Any]:
    """The report's numbers per stage from the accumulated errors (stages without rows left out)."""
    report: dict[str, Any] = {}
    n_moving_ratio = None
    for k in STAGES:
        a = acc[k]
        if not a["n"]:
            continue
        epi = np.concatenate(a["epi"])
        r = {"per_pair_mean": float(np.mean(a["n"])), "per_pair_min": int(np.min(a["n"])),
             "epipolar_median_px": float(np.median(epi)) if len(epi) else float("nan")}
        if a["rep"]:
            rep, static, mov = (np.concatenate(a[x]) for x in ("rep", "static", "moving"))
            r["wrong_static_fraction"] = float(np.mean(rep[static] > threshold))
            r["moving_fraction"] = float(np.mean(mov)) if len(mov) else 0.0
            r["moving_count"] = int(mov.sum())
            if n_moving_ratio is None:
                # Survival is relative to the first stage's moving matches (the ratio test's).
                n_moving_ratio = max(int(mov.sum()), 1)
            r["moving_survival"] = float(mov.sum() / n_moving_ratio)
        report[k] = r
    return report


def match_report(dump: str | os.PathLike, threshold: float = 2.0) -> dict[str, Any]:
    """Judge the matches of a dump prepared with diagnostics against the GT stored in it.

    Uses ``<seq>/poses.txt`` (true poses) and, where present, ``<seq>/gt/<target>.npz`` (GT
    depth and moving-object mask of the target; the synthetic generator provides both, see
    ``prepare --synthetic-gt``). For every stage (ratio test, RANSAC, three-view confirmation,
    the stored selection): matches per pair (mean, min), the median symmetric epipolar distance
    under the true relative pose (pixels, both sides summed), the fraction of wrong matches on
    the static scene (true re-projection error above ``threshold`` pixels, over matches with GT
    depth off moving objects), the share of matches on moving objects and their count, and the
    survival of moving-object matches relative to the ratio-test stage. Snippets without poses
    for their three frames are left out.

    Args:
        dump: the dump directory.
        threshold: re-projection error (pixels) above which a match counts as wrong.

    Returns:
        ``{"snippets": n, stage: {...numbers...}, ...}``.
    """
    d = Dump(dump)
    meta = d.read_meta()
    size = (meta["height"], meta["width"])
    acc: dict[str, dict[str, list]] = {k: {"n": [], "epi": [], "rep": [], "static": [],
                                           "moving": []} for k in STAGES}
    used = 0
    poses: dict[str, dict[str, np.ndarray] | None] = {}
    for seq, frames in read_snippets(d.snippets):
        if seq not in poses:
            poses[seq] = d.poses(seq)
        T_w = poses[seq]
        if T_w is None or not all(f in T_w for f in frames):
            continue
        _judge_snippet(d, seq, frames, T_w, size, acc)
        used += 1
    return {"snippets": used, **_stage_numbers(acc, threshold)}
