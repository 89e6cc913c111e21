"""Feature-based geometric losses on sparse matches: symmetric epipolar and re-projection.

The paper (Shen et al. 2019) supervises the predicted relative pose with SIFT matches
``(x_t, y_t, x_s, y_s)`` between the target and a source frame (matches ``(B, N, 4)`` in pixels
of the network-resolution image, target first, plus ``valid: (B, N)`` bool for padding):

* the **symmetric epipolar distance** (Eq. 6) needs only the pose, through the essential matrix
  ``E = [t]x R`` of ``T_st = [R | t]`` (``X_s = R X_t + t``);
* the **re-projection error** (Eq. 7) also uses the predicted target depth, bilinearly sampled at
  the match, and measures a 2-D pixel residual in the source image.

The printed equations have errors, corrected here (see the "Losses" docs page): Eq. 6 prints
``p^T E p'`` without an absolute value and ``E p'`` in its second term (the second line is
``E^T x_s``), the authors' code builds ``R [t]x`` (a different matrix), and Eq. 7 omits the
projection ``pi``.
"""

from __future__ import annotations

import torch

from geomloss._checks import (
    HALF_DTYPES,
    check_choice,
    check_intrinsics,
    check_tensor,
)

__all__ = [
    "essential_matrix",
    "symmetric_epipolar_distance",
    "epipolar_loss",
    "reprojection_loss",
]

# Points closer than this to the source camera plane (in depth units) count as behind it; the same
# threshold as the warp's validity mask ("z_s > eps"; docs: Projection and warping).
_MIN_DEPTH = 1e-3


def _skew(v: torch.Tensor) -> torch.Tensor:
    """Cross-product matrix ``[v]x`` of ``v`` ``(..., 3)`` -> ``(..., 3, 3)``."""
    x, y, z = v.unbind(-1)
    o = torch.zeros_like(x)
    return torch.stack([o, -z, y, z, o, -x, -y, x, o], dim=-1).unflatten(-1, (3, 3))


def _safe_normalize(v: torch.Tensor) -> torch.Tensor:
    """``v / |v|`` along the last dim, and exactly 0 (with zero gradient) where ``v == 0``.

    Double-where: the division only ever sees a non-zero norm, so neither branch produces 0/0.
    """
    sq = v.square().sum(-1, keepdim=True)
    nonzero = sq > torch.finfo(v.dtype).tiny
    # Divide by the largest |component| first, as a constant: v/|v| is invariant to the scale
    # of v, so this changes neither the value nor the gradient, but rsqrt then sees a squared
    # norm in [1, 3]. Differentiating rsqrt(|v|^2) directly multiplies by |v|^-3, which
    # overflows float32 for 1e-19 < |v| < 1e-13 (an inf/NaN gradient under a finite value).
    m = v.detach().abs().amax(-1, keepdim=True)
    u = v / torch.where(nonzero, m, torch.ones_like(m))
    su = u.square().sum(-1, keepdim=True)
    return torch.where(nonzero, u * torch.rsqrt(torch.where(nonzero, su, torch.ones_like(su))), 0.0)


def _safe_inv_norm2(a: torch.Tensor, b: torch.Tensor) -> torch.Tensor:
    """``1 / sqrt(a^2 + b^2)`` where representable, else 0 (double-where, finite gradient)."""
    sq = a.square() + b.square()
    # tiny**0.5 keeps rsqrt and its derivative (~sq**-1.5) finite in float32 as well.
    ok = sq > torch.finfo(sq.dtype).tiny ** 0.5
    return torch.where(ok, torch.rsqrt(torch.where(ok, sq, torch.ones_like(sq))), 0.0)


def _check_intrinsics(
    K: torch.Tensor | None, name: str, B: int, like: torch.Tensor
) -> torch.Tensor:
    """Accept ``(3, 3)`` or ``(B, 3, 3)`` intrinsics and return them as ``(B, 3, 3)``."""
    check_tensor(K, name, ("...", 3, 3), like=like)
    assert K is not None
    check_intrinsics(K, name)
    if K.dim() == 2:
        return K.expand(B, 3, 3)
    if K.dim() != 3 or K.shape[0] != B:
        raise ValueError(
            f"{name}: expected shape (3, 3) or (B, 3, 3) with B={B}, got {tuple(K.shape)}"
        )
    return K


def _check_matches(
    matches: torch.Tensor, T_st: torch.Tensor, valid: torch.Tensor | None = None
) -> dict[str, int]:
    sizes: dict[str, int] = {}
    check_tensor(matches, "matches", ("B", "N", 4), sizes=sizes)
    if valid is not None:
        check_tensor(valid, "valid", ("B", "N"), floating=False, dtype=torch.bool, sizes=sizes)
        if valid.device != matches.device:
            raise ValueError(
                f"valid: expected device {matches.device} (as matches), got {valid.device}"
            )
    check_tensor(T_st, "T_st", ("B", 4, 4), like=matches, sizes=sizes)
    return sizes


def _usable(matches: torch.Tensor, valid: torch.Tensor) -> torch.Tensor:
    """``valid`` and finite: a match with a NaN or Inf coordinate is data, not a crash.

    Applied before anything reads the coordinates (in particular before ``grid_sample``, whose
    backward pass with ``padding_mode="border"`` segfaults on a NaN grid point). Elementwise on
    the device, no host sync.
    """
    return valid & torch.isfinite(matches).all(dim=-1)


def _as_float32(*xs: torch.Tensor | None) -> list[torch.Tensor | None]:
    return [None if x is None else x.to(torch.float32) for x in xs]


def _homogeneous(p: torch.Tensor) -> torch.Tensor:
    return torch.cat([p, torch.ones_like(p[..., :1])], dim=-1)


def _masked_mean_matches(x: torch.Tensor, keep: torch.Tensor) -> torch.Tensor:
    """Mean of ``x`` (B, N) over ``keep`` (B, N) bool; 0 with zero gradient when nothing is kept."""
    w = keep.to(x.dtype)
    return (x * w).sum() / w.sum().clamp_min(1.0)


def essential_matrix(T_st: torch.Tensor) -> torch.Tensor:
    r"""Essential matrix ``E = [t]x R`` of a relative pose (paper Eq. 6).

    For ``T_st = [R | t]`` mapping target points into the source frame, ``X_s = R X_t + t``, the
    calibrated rays satisfy the epipolar constraint $x_s^\top E x_t = 0$ with
    $E = [t]_\times R$. (The authors' code builds $R [t]_\times$, which is the
    essential matrix of the inverse convention and not the right one here.)

    Args:
        T_st: relative poses ``(..., 4, 4)``.

    Returns:
        ``(..., 3, 3)`` essential matrices (not normalised; ``E = 0`` when ``t = 0``).

    Example:
        >>> T = torch.eye(4); T[0, 3] = 1.0
        >>> essential_matrix(T)
        tensor([[ 0.,  0.,  0.],
                [ 0.,  0., -1.],
                [ 0.,  1.,  0.]])
    """
    check_tensor(T_st, "T_st", ("...", 4, 4))
    return _skew(T_st[..., :3, 3]) @ T_st[..., :3, :3]


def symmetric_epipolar_distance(
    matches: torch.Tensor,
    T_st: torch.Tensor,
    K_target: torch.Tensor,
    K_source: torch.Tensor | None = None,
    units: str = "calibrated",
) -> torch.Tensor:
    r"""Symmetric epipolar distance of each match (paper Eq. 6, corrected).

    $$
    d = |x_s^\top E x_t| \left(\frac{1}{\|(E x_t)_{1:2}\|}
    + \frac{1}{\|(E^\top x_s)_{1:2}\|}\right)
    $$

    the sum of the distances of ``x_s`` to the epipolar line ``E x_t`` and of ``x_t`` to the
    line ``E^T x_s``. With ``units="calibrated"`` (the paper's text) ``x = K^{-1} p~`` and the
    distance is in normalised image-plane units; with ``units="pixel"`` (the authors' code)
    ``x = p~`` and ``E`` is replaced by ``F = K_s^{-T} E K_t^{-1}``, giving pixels.

    The distance depends only on the direction of ``t``; it is computed from ``t / |t|``, so it
    is exactly invariant to the scale of the translation. With ``t = 0`` (pure rotation) every
    pair of rays satisfies the constraint and the epipolar lines are undefined: the distance is
    defined as **0** there, with zero (finite) gradient; the gradient stays finite in float32
    for every ``|t|``, however small (at or below ``|t|^2 = finfo.tiny`` the translation
    counts as 0).
    A point that falls on the epipole (its epipolar line has ``a = b = 0``) contributes 0 for
    that one-sided term instead of ``inf``.

    A match with a non-finite coordinate gives a non-finite distance; `epipolar_loss`
    treats such matches as invalid. An empty batch (``B = 0``) gives a ``(0, N)`` result.
    float16 / bfloat16 inputs are computed in float32 and the result is returned in the
    input's dtype. On the CPU, ``K`` must be finite and invertible with positive focal lengths
    (``ValueError`` otherwise; on an accelerator that check would need a host sync and is
    skipped, and a singular ``K`` gives non-finite distances).

    Args:
        matches: ``(B, N, 4)`` pixel matches ``(x_t, y_t, x_s, y_s)``.
        T_st: ``(B, 4, 4)`` target-to-source poses.
        K_target: ``(B, 3, 3)`` or ``(3, 3)`` target intrinsics.
        K_source: source intrinsics, same shapes; default ``K_target``.
        units: ``"calibrated"`` or ``"pixel"``.

    Returns:
        ``(B, N)`` non-negative distances.

    Example:
        >>> T = torch.eye(4)[None].clone(); T[0, 0, 3] = 1.0   # sideways baseline
        >>> K = torch.tensor([[100.0, 0, 50], [0, 100.0, 40], [0, 0, 1]])
        >>> m = torch.tensor([[[10.0, 20.0, 30.0, 20.0], [10.0, 20.0, 30.0, 23.0]]])
        >>> symmetric_epipolar_distance(m, T, K, units="pixel")   # 0 px, then 3 px each side
        tensor([[0., 6.]])
    """
    sizes = _check_matches(matches, T_st)
    check_choice(units, "units", ("calibrated", "pixel"))
    B = sizes["B"]
    K_t = _check_intrinsics(K_target, "K_target", B, matches)
    K_s = K_t if K_source is None else _check_intrinsics(K_source, "K_source", B, matches)
    if matches.dtype in HALF_DTYPES:
        # linalg.inv has no half-precision kernels, and the products of pixel coordinates
        # need float32's range anyway: compute in float32, return the input's dtype.
        args = _as_float32(matches, T_st, K_target, K_source)
        return symmetric_epipolar_distance(*args, units=units).to(matches.dtype)  # type: ignore[arg-type]

    R = T_st[..., :3, :3]
    # Only the direction of t matters (d is homogeneous of degree 0 in E); normalising first
    # keeps the line norms O(1) and turns t = 0 into E = 0 without a 0/0 anywhere.
    E = _skew(_safe_normalize(T_st[..., :3, 3])) @ R
    # inv_ex: no host-side singularity check (no device sync); K is invertible by construction.
    K_t_inv = torch.linalg.inv_ex(K_t)[0]
    K_s_inv = K_t_inv if K_source is None else torch.linalg.inv_ex(K_s)[0]
    if units == "calibrated":
        M = E
        x_t = _homogeneous(matches[..., :2]) @ K_t_inv.mT  # (B, N, 3) rays K^-1 p~
        x_s = _homogeneous(matches[..., 2:]) @ K_s_inv.mT
    else:
        M = K_s_inv.mT @ E @ K_t_inv  # fundamental matrix
        x_t = _homogeneous(matches[..., :2])
        x_s = _homogeneous(matches[..., 2:])
    line_s = x_t @ M.mT  # (B, N, 3) = (M x_t)^T: epipolar line in the source image
    line_t = x_s @ M  # (B, N, 3) = (M^T x_s)^T: epipolar line in the target image
    residual = (x_s * line_s).sum(-1).abs()
    inv = _safe_inv_norm2(line_s[..., 0], line_s[..., 1]) + _safe_inv_norm2(
        line_t[..., 0], line_t[..., 1]
    )
    return residual * inv


def epipolar_loss(
    matches: torch.Tensor,
    valid: torch.Tensor,
    T_st: torch.Tensor,
    K_target: torch.Tensor,
    K_source: torch.Tensor | None = None,
    units: str = "calibrated",
    reduction: str = "mean",
) -> torch.Tensor:
    r"""Symmetric epipolar loss: mean distance over the valid matches (paper Eq. 6).

    $L_{epi} = \frac{1}{|V|}\sum_{i \in V} d_i$ with ``d`` from
    `symmetric_epipolar_distance`. Invalid (padding) matches are replaced by a harmless
    point before the distance is computed, so garbage or NaN padding never reaches the gradient.
    A match marked valid but with a NaN or Inf coordinate is treated as invalid as well, so
    the value and the gradient stay finite. With no valid match (including ``B = 0``) the
    mean is 0 with zero gradient.

    Args:
        matches: ``(B, N, 4)`` pixel matches ``(x_t, y_t, x_s, y_s)``.
        valid: ``(B, N)`` bool; ``False`` marks padding.
        T_st: ``(B, 4, 4)`` target-to-source poses.
        K_target: ``(B, 3, 3)`` or ``(3, 3)``.
        K_source: same shapes; default ``K_target``.
        units: ``"calibrated"`` or ``"pixel"``.
        reduction: ``"mean"`` (scalar; 0 with zero gradient when no match is valid) or
            ``"none"`` (``(B, N)`` distances, 0 at invalid matches).

    Returns:
        scalar, or ``(B, N)`` with ``reduction="none"``.

    Example:
        >>> T = torch.eye(4)[None].clone(); T[0, 0, 3] = 1.0
        >>> K = torch.tensor([[100.0, 0, 50], [0, 100.0, 40], [0, 0, 1]])
        >>> m = torch.tensor([[[10.0, 20.0, 30.0, 20.0], [10.0, 20.0, 30.0, 23.0]]])
        >>> epipolar_loss(m, torch.tensor([[True, True]]), T, K, units="pixel")
        tensor(3.)
    """
    _check_matches(matches, T_st, valid)
    check_choice(reduction, "reduction", ("mean", "none"))
    valid = _usable(matches, valid)
    safe = torch.where(valid[..., None], matches, torch.zeros_like(matches))
    d = symmetric_epipolar_distance(safe, T_st, K_target, K_source, units)
    d = torch.where(valid, d, torch.zeros_like(d))
    if reduction == "none":
        return d
    return _masked_mean_matches(d, valid)


def _bilinear_at(depth: torch.Tensor, pixels: torch.Tensor) -> torch.Tensor:
    """Sample ``depth`` (B, 1, H, W) at ``pixels`` (B, N, 2) -> (B, N).

    align_corners=True convention (pixel centres at integers) with border padding, so a match on
    the last row/column (or a hair outside) reads the edge value rather than a zero.
    """
    H, W = depth.shape[-2:]
    # Python-scalar multiplies (no host->device tensor copy); 2x/(W-1) - 1 as everywhere.
    gx = pixels[..., 0] * (2.0 / max(W - 1, 1)) - 1.0
    gy = pixels[..., 1] * (2.0 / max(H - 1, 1)) - 1.0
    grid = torch.stack([gx, gy], dim=-1)[:, None]  # (B, 1, N, 2)
    out = torch.nn.functional.grid_sample(
        depth, grid, mode="bilinear", padding_mode="border", align_corners=True
    )
    return out[:, 0, 0]


def reprojection_loss(
    matches: torch.Tensor,
    valid: torch.Tensor,
    depth_target: torch.Tensor,
    T_st: torch.Tensor,
    K_target: torch.Tensor,
    K_source: torch.Tensor | None = None,
    reduction: str = "mean",
) -> torch.Tensor:
    r"""Re-projection error of the matches through the predicted depth and pose (paper Eq. 7).

    $$
    r = \big\| \pi\big(K_s (R\, \hat D_t(p)\, K_t^{-1} \tilde p + t)\big) - p' \big\|_2
    $$

    in source pixels, with $\hat D_t(p)$ the target depth bilinearly sampled at the
    (non-integer) target match ``p`` and ``p'`` the source match. (The paper prints
    ``||[R|t] D p - p'||``, omitting the projection ``pi``; the residual is 2-D.) Matches whose
    point lands behind the source camera (``z_s <= 1e-3``) are excluded from the mean and get a
    finite zero gradient, and so are matches marked valid with a NaN or Inf coordinate (they
    are made invalid before the depth is sampled) and matches where the sampled depth is not
    finite. With no usable match (including ``B = 0``) the mean is 0 with zero gradient.
    float16 / bfloat16 inputs are computed in float32 and the result is returned in the
    input's dtype. On the CPU, ``K`` must be finite and invertible with positive focal lengths
    (``ValueError`` otherwise; the check is skipped on an accelerator, where it would need a
    host sync).

    Args:
        matches: ``(B, N, 4)`` pixel matches ``(x_t, y_t, x_s, y_s)``.
        valid: ``(B, N)`` bool.
        depth_target: ``(B, 1, H, W)`` predicted target depth at the matches' resolution.
        T_st: ``(B, 4, 4)`` target-to-source poses.
        K_target: ``(B, 3, 3)`` or ``(3, 3)``.
        K_source: same shapes; default ``K_target``.
        reduction: ``"mean"`` (scalar over valid, in-front matches; 0 if none) or ``"none"``
            (``(B, N)`` residuals in pixels, 0 at excluded matches).

    Returns:
        scalar, or ``(B, N)`` with ``reduction="none"``.

    Example:
        >>> K = torch.tensor([[100.0, 0, 50], [0, 100.0, 40], [0, 0, 1]])
        >>> T = torch.eye(4)[None].clone(); T[0, 0, 3] = 0.5      # 0.5 m sideways
        >>> depth = torch.full((1, 1, 80, 100), 10.0)             # 5 px disparity
        >>> m = torch.tensor([[[20.5, 30.25, 25.5, 30.25], [20.5, 30.25, 25.5, 33.25]]])
        >>> reprojection_loss(m, torch.ones(1, 2, dtype=torch.bool), depth, T, K,
        ...                   reduction="none").round(decimals=4)
        tensor([[0., 3.]])
    """
    sizes = _check_matches(matches, T_st, valid)
    check_tensor(depth_target, "depth_target", ("B", 1, None, None), like=matches, sizes=sizes)
    check_choice(reduction, "reduction", ("mean", "none"))
    B = sizes["B"]
    K_t = _check_intrinsics(K_target, "K_target", B, matches)
    K_s = K_t if K_source is None else _check_intrinsics(K_source, "K_source", B, matches)
    if matches.dtype in HALF_DTYPES:
        m, d, T, K_t32, K_s32 = _as_float32(matches, depth_target, T_st, K_target, K_source)
        loss = reprojection_loss(m, valid, d, T, K_t32, K_s32, reduction)  # type: ignore[arg-type]
        return loss.to(matches.dtype)

    valid = _usable(matches, valid)
    safe = torch.where(valid[..., None], matches, torch.zeros_like(matches))
    p_t, p_s = safe[..., :2], safe[..., 2:]
    d = _bilinear_at(depth_target, p_t)  # (B, N)
    rays = _homogeneous(p_t) @ torch.linalg.inv_ex(K_t)[0].mT  # (B, N, 3) = K_t^-1 p~
    R, t = T_st[..., :3, :3], T_st[..., :3, 3]
    X_s = (d[..., None] * rays) @ R.mT + t[:, None]  # (B, N, 3)
    q = X_s @ K_s.mT  # homogeneous source pixels
    z = q[..., 2]
    front = valid & (X_s[..., 2] > _MIN_DEPTH)
    # Double-where: behind-camera points never divide by a z near 0 or negative.
    z_safe = torch.where(front, z, torch.ones_like(z))
    diff = q[..., :2] / z_safe[..., None] - p_s
    sq = diff.square().sum(-1)
    # sqrt only sees positive arguments (its derivative at 0 is infinite).
    pos = front & (sq > 0)
    r = torch.where(pos, torch.sqrt(torch.where(pos, sq, torch.ones_like(sq))), 0.0)
    if reduction == "none":
        return r
    return _masked_mean_matches(r, front)
