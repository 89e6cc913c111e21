"""Inverse warping (paper Eq. 1): resample a source image into the target view.

For every target pixel ``p_t`` with depth ``D_t(p_t)`` and the pose ``T_st = [R | t]`` (target
frame → source frame; see the Conventions page of the docs)::

    p_s ~ K_s (R · D_t(p_t) · K_t⁻¹ p̃_t + t) = D_t(p_t) · (K_s R K_t⁻¹) p̃_t + K_s t

so the whole geometry is two small per-batch matrices, ``M = K_s R K_t⁻¹`` (3×3) and
``b = K_s t`` (3×1). ``M p̃`` over the pixel grid is separable (``x·M[:, 0] + y·M[:, 1] + M[:, 2]``),
so no homogeneous pixel grid is ever materialised; one multiply-add by the depth gives the
homogeneous source coordinates ``h`` (``(B, 3, H, W)``), one multiply by ``1/z`` their pixels,
one multiply-add the normalised ``grid_sample`` grid (``2x/(W_s − 1) − 1``,
``align_corners=True``). Everything stays channel-first, on long contiguous rows;
``grid_sample`` reads the grid through a permuted (free) view. The backward pass of this
geometry, the 3×3 products included, is written by hand (one ``torch.autograd.Function``;
first-order gradients), with about half the full-resolution passes of autograd's generic one
and a single full-resolution buffer for ``∂L/∂h``.

The validity mask is analytic: ``p_s`` inside ``[0, W_s − 1] × [0, H_s − 1]`` (with a slack of
``1e-3`` px that absorbs float32 rounding of ``K_s K_t⁻¹``) **and** ``z_s > eps``. Points with
``z_s ≤ eps`` are never projected "mirrored": their pixels are
``(BEHIND_CAMERA, BEHIND_CAMERA) = (−1e4, −1e4)`` with zero gradient.
"""

from __future__ import annotations

from typing import Any, NamedTuple

import torch
import torch.nn.functional as F
from torch.autograd.function import once_differentiable

from geomloss._checks import HALF_DTYPES, check_choice, check_tensor
from geomloss.pinhole import BEHIND_CAMERA, _check_K

__all__ = ["WarpResult", "ImageDepthWarp", "inverse_warp", "warp_image_and_depth", "sample"]

_PADDINGS = ("zeros", "border")
#: Slack (pixels) of the in-bounds test: the identity warp computes ``K K⁻¹`` in floating point,
#: which puts the last column at ``W − 1 + O(1e-5)`` px in float32.
_BOUNDS_SLACK = 1e-3
#: Pixel coordinates are clamped to ±1e8 px (far outside any image), and NaN ones become the
#: behind-camera sentinel, before they reach ``grid_sample``: its backward pass with
#: ``padding_mode="border"`` segfaults on a NaN grid point, and ``"zeros"`` returns NaN for an
#: infinite or overflowing one. Both only happen when the geometry overflows (e.g. depths near
#: the dtype's maximum); ordinary points are untouched.
_FAR = 1e8


def _safe_pixels_(pixels: torch.Tensor) -> torch.Tensor:
    """Clamp ``pixels`` in place to ``±_FAR`` and replace NaN by ``BEHIND_CAMERA``."""
    far = min(_FAR, torch.finfo(pixels.dtype).max)  # float16 (in `sample`) ends at 65504
    return pixels.clamp_(-far, far).nan_to_num_(nan=BEHIND_CAMERA)


class WarpResult(NamedTuple):
    """Result of `inverse_warp` (an immutable named tuple).

    Attributes:
        image: ``(B, C, H, W)`` the source resampled into the target view.
        valid: ``(B, 1, H, W)`` bool, ``p_s`` inside the source image and ``z_s > eps``.
        pixels: ``(B, 2, H, W)`` the target pixels' coordinates ``(x, y)`` in the source image
            (``(−1e4, −1e4)`` where ``z_s ≤ eps``).
        projected_depth: ``(B, 1, H, W)`` ``z`` of the target points in the source frame.

    Example:
        >>> r = WarpResult(*(torch.zeros(1),) * 4)
        >>> r._fields
        ('image', 'valid', 'pixels', 'projected_depth')
    """

    image: torch.Tensor
    valid: torch.Tensor
    pixels: torch.Tensor
    projected_depth: torch.Tensor


def _scale(height: int, width: int, like: torch.Tensor) -> torch.Tensor:
    """``(2/(W − 1), 2/(H − 1))`` as a device tensor, built by fills (no host→device copy)."""
    scale = like.new_empty(2)
    scale[0] = 2.0 / (width - 1)
    scale[1] = 2.0 / (height - 1)
    return scale


class _WarpGeometry(torch.autograd.Function):
    """``(K_s, T, K_t⁻¹, D) -> (pixels, grid, z, valid)``, all channel-first ``(B, ·, H, W)``.

    The two per-batch matrices of the module docstring, ``M = K_s R K_t⁻¹`` (3×3) and
    ``b = K_s t``, are formed here, so that their backward pass is three small matrix products
    inside this node instead of a chain of autograd nodes. ``h = D · (M p̃) + b``,
    ``pixels = h_xy / h_z`` (sentinel where ``h_z ≤ eps``), ``grid = pixels · scale − 1``.
    Channel-first planes keep every elementwise pass on long contiguous rows (a ``(…, 3)``-last
    layout is several times slower on CPU); ``grid_sample`` reads the grid through a permuted
    view at no extra cost. Hand-written backward: with ``r = 1/h_z`` (0 behind the camera;
    stored as NaN there, which also makes those pixels the sentinel in the forward pass) and
    ``G = ∂L/∂pixels`` (including ``scale · ∂L/∂grid``),
    ``∂L/∂h = (r G_x, r G_y, −r (G · pixels) + ∂L/∂z)``; then ``∂L/∂D = ∂L/∂h · M p̃``,
    ``∂L/∂b = Σ ∂L/∂h`` and ``∂L/∂M = Σ D ∂L/∂h p̃ᵀ``, and from those
    ``∂L/∂R = K_sᵀ ∂L/∂M K_t⁻ᵀ``, ``∂L/∂t = K_sᵀ ∂L/∂b`` (and the intrinsics' gradients).
    Every full-resolution temporary of the backward pass lives in one ``(B, 3, H, W)`` buffer
    (``∂L/∂h``, then ``D ∂L/∂h`` in place): on the CPU a fresh large tensor costs its page
    faults, more than the arithmetic on it.
    """

    @staticmethod
    def forward(  # type: ignore[override]
        ctx: Any,
        K_s: torch.Tensor,
        T_st: torch.Tensor,
        K_t_inv: torch.Tensor,
        depth: torch.Tensor,
        src_height: int,
        src_width: int,
        eps: float,
    ) -> tuple[torch.Tensor, torch.Tensor, torch.Tensor, torch.Tensor]:
        B, _, H, W = depth.shape
        # [K_s R | K_s t] in one product, then M = (K_s R) K_t⁻¹ and b = K_s t.
        KRt = torch.matmul(K_s, T_st[:, :3])  # (B, 3, 4)
        M = torch.matmul(KRt[..., :3], K_t_inv)
        b = KRt[..., 3:, None]  # (B, 3, 1, 1)
        xs = torch.arange(W, dtype=depth.dtype, device=depth.device)
        ys = torch.arange(H, dtype=depth.dtype, device=depth.device)
        Mc = M[..., None, None]  # (B, 3, 3, 1, 1): column k of M is Mc[:, :, k]
        # M p̃ = x·M[:, 0] + (y·M[:, 1] + M[:, 2]): a (B,3,1,W) row plus a (B,3,H,1) column.
        column = torch.addcmul(Mc[:, :, 2], ys.view(1, 1, H, 1), Mc[:, :, 1])
        # Expanding the column first and adding the row in place gives the same bits as one
        # broadcasting addcmul at half its cost (a three-way broadcast is slow on the CPU).
        q = column.expand(B, 3, H, W).contiguous()
        q.addcmul_(xs.view(1, 1, 1, W), Mc[:, :, 0])  # (B, 3, H, W)
        # h = D q + b as two tensors, so that h_xy becomes the pixels in place and z is a
        # contiguous output of its own.
        z = torch.addcmul(b[:, 2:], q[:, 2:], depth)
        h_xy = torch.addcmul(b[:, :2], q[:, :2], depth)
        # 1/z where z > eps, else 1/NaN = NaN: no division ever sees z ≤ eps, and those pixels
        # come out NaN, which _safe_pixels_ turns into the sentinel (the same pass that guards
        # against overflow). The backward pass reads NaN in r as 0: no gradient through them.
        r = torch.where(z > eps, z, torch.nan).reciprocal_()
        pixels = _safe_pixels_(h_xy.mul_(r))
        scale = _scale(src_height, src_width, depth).view(1, 2, 1, 1)
        grid = torch.addcmul(scale.new_full((1, 2, 1, 1), -1.0), pixels, scale)
        # In bounds (±slack). The sentinel is out of bounds, so this also implies z > eps.
        bound = scale * _BOUNDS_SLACK + 1.0
        inside = grid.abs() <= bound
        valid = inside[:, :1] & inside[:, 1:]
        ctx.save_for_backward(K_s, T_st, K_t_inv, KRt, depth, q, r, pixels, scale, xs, ys)
        ctx.set_materialize_grads(False)
        ctx.mark_non_differentiable(valid)
        return pixels, grid, z, valid

    @staticmethod
    @once_differentiable  # saved intermediates (q, 1/z) are not differentiable: say so loudly
    def backward(  # type: ignore[override]
        ctx: Any,
        g_pixels: torch.Tensor | None,
        g_grid: torch.Tensor | None,
        g_z: torch.Tensor | None,
        _g_valid: torch.Tensor | None,
    ) -> tuple[torch.Tensor | None, ...]:
        K_s, T_st, K_t_inv, KRt, depth, q, r, pixels, scale, xs, ys = ctx.saved_tensors
        need_Ks, need_T, need_Kinv, need_D = ctx.needs_input_grad[:4]
        if g_grid is None and g_pixels is None and g_z is None:
            return None, None, None, None, None, None, None
        B, _, H, W = depth.shape
        gh = q.new_empty(B, 3, H, W)  # ∂L/∂h
        a_xy, a_z = gh[:, :2], gh[:, 2:]
        if g_grid is None and g_pixels is None:
            a_xy.zero_()
            a_z.copy_(g_z)
        else:
            # ∂L/∂h_xy = r·(scale·∂L/∂grid + ∂L/∂pixels). grid_sample's ∂L/∂grid arrives
            # interleaved ((B, H, W, 2) in memory); the planar factor is written first so the
            # products stay planar.
            if g_grid is not None:
                _mul_into(a_xy, r, scale).mul_(g_grid)
                if g_pixels is not None:
                    a_xy.addcmul_(r, g_pixels)
            else:
                _mul_into(a_xy, r, g_pixels)
            # r is NaN behind the camera (and only there): those pixels get no gradient.
            a_xy.nan_to_num_(nan=0.0, posinf=torch.inf, neginf=-torch.inf)
            # ∂L/∂h_z = −(a_x·x + a_y·y) (+ ∂L/∂z), written per plane.
            _mul_into(a_z, a_xy[:, :1], pixels[:, :1])
            a_z.addcmul_(a_xy[:, 1:], pixels[:, 1:]).neg_()
            if g_z is not None:
                a_z.add_(g_z)
        g_D = None
        if need_D:
            # ∂L/∂D = Σ_i ∂L/∂h_i q_i, one output plane and no (B, 3, H, W) product.
            g_D = gh[:, :1] * q[:, :1]
            g_D.addcmul_(gh[:, 1:2], q[:, 1:2]).addcmul_(a_z, q[:, 2:])
        g_Ks = g_T = g_Kinv = None
        if need_Ks or need_T or need_Kinv:
            # [∂L/∂(K_s R) | ∂L/∂b] (B, 3, 4); its last column first, while gh is ∂L/∂h.
            g_KRt = gh.new_empty(B, 3, 4)
            g_KRt[..., 3] = gh.sum(dim=(2, 3))
            dgh = gh.mul_(depth)  # ∂L/∂(D q), in place: ∂L/∂h is not needed any more
            per_row = dgh.sum(dim=3)  # (B, 3, H)
            col0 = torch.matmul(dgh.sum(dim=2), xs)  # Σ x ∂L/∂(D q), (B, 3)
            col1 = torch.matmul(per_row, ys)
            col2 = per_row.sum(dim=2)
            g_M = torch.stack((col0, col1, col2), dim=-1)  # Σ D ∂L/∂h p̃ᵀ
            g_KRt[..., :3] = torch.matmul(g_M, K_t_inv.transpose(-1, -2))
            if need_T:
                g_T = g_M.new_zeros(B, 4, 4)
                g_T[:, :3] = torch.matmul(K_s.transpose(-1, -2), g_KRt)
            if need_Ks:
                g_Ks = _sum_to(torch.matmul(g_KRt, T_st[:, :3].transpose(-1, -2)), K_s.shape)
            if need_Kinv:
                g_Kinv = _sum_to(torch.matmul(KRt[..., :3].transpose(-1, -2), g_M),
                                 K_t_inv.shape)
        return g_Ks, g_T, g_Kinv, g_D, None, None, None


def _mul_into(out: torch.Tensor, a: torch.Tensor, b: torch.Tensor) -> torch.Tensor:
    """``out[...] = a * b`` without a temporary (``torch.mul(..., out=)``; under
    ``torch.compile``, which refuses a strided ``out=``, the same product through a copy)."""
    if torch.compiler.is_compiling():
        return out.copy_(a * b)
    return torch.mul(a, b, out=out)


def _sum_to(grad: torch.Tensor, shape: torch.Size) -> torch.Tensor:
    """A ``(B, 3, 3)`` gradient summed over the batch for a ``(1, 3, 3)`` (shared) input."""
    return grad.sum(dim=0, keepdim=True) if shape[0] == 1 and grad.shape[0] != 1 else grad


def inverse_warp(
    source: torch.Tensor,
    depth_target: torch.Tensor,
    T_st: torch.Tensor,
    K_target: torch.Tensor,
    K_source: torch.Tensor | None = None,
    padding: str = "zeros",
    eps: float = 1e-3,
) -> WarpResult:
    """Synthesise the target view from a source image, the target depth and the pose (Eq. 1).

    ``p_s ~ K_s (R_st D_t(p_t) K_t⁻¹ p̃_t + t_st)``; the result's ``image`` is the source sampled
    bilinearly at ``p_s`` (``grid_sample``, ``align_corners=True``, ``2x/(W_s − 1) − 1``).
    ``valid`` is ``p_s ∈ [0, W_s − 1] × [0, H_s − 1]`` (±1e-3 px) **and** ``z_s > eps``; points
    at ``z_s ≤ eps`` get pixels ``(−1e4, −1e4)`` (never a mirrored projection) and their
    ``image`` value is the padding's (0 for ``"zeros"``, the source's top-left pixel for
    ``"border"``). Forward and backward are finite everywhere: no division ever sees
    ``z_s ≤ eps`` (``1/z`` is taken as ``1/inf = 0`` there), and those pixels get zero gradient.
    Where the geometry overflows (inputs near the dtype's maximum) the pixels are clamped to
    ``±1e8`` px and NaN ones become ``(−1e4, −1e4)``, so ``grid_sample`` never sees a
    non-finite coordinate; those pixels are invalid.

    An empty batch (``B = 0``) gives empty results. float16 / bfloat16 inputs are warped in
    float32 (``linalg.inv`` has no half kernels, and half-precision sampling coordinates would
    be off by up to a pixel at ``x ≈ 500``) and the results are returned in the input dtype.
    On the CPU, ``K`` must be finite and invertible with positive focal lengths
    (``ValueError`` otherwise); on an accelerator that check would need a host sync and is
    skipped: a singular ``K`` there makes every pixel invalid.

    ``source`` may have any number of channels: resample every source-frame map (image, depth,
    features, …) in **one** call by stacking them along ``C`` (docs: Projection and warping): the
    geometry is then computed once and one ``grid_sample`` serves all maps (one launch and one grid
    read on a GPU). Source and target sizes may differ (``K_source`` then describes the source
    resolution). Gradients flow to ``source``, ``depth_target``, ``T_st`` and both ``K``.

    Args:
        source: ``(B, C, H_s, W_s)`` source image (``H_s, W_s ≥ 2``).
        depth_target: ``(B, 1, H, W)`` depth of the target view.
        T_st: ``(B, 4, 4)`` pose mapping target-frame points into the source frame.
        K_target: ``(B, 3, 3)`` or ``(3, 3)`` intrinsics of the target view.
        K_source: ``(B, 3, 3)`` or ``(3, 3)`` intrinsics of the source view (default
            ``K_target``).
        padding: ``"zeros"`` or ``"border"`` (``grid_sample``'s padding outside the source).
        eps: smallest source-frame depth ``z_s`` that is projected.

    Returns:
        `WarpResult` with ``image`` ``(B, C, H, W)``, ``valid`` ``(B, 1, H, W)`` bool,
        ``pixels`` ``(B, 2, H, W)`` and ``projected_depth`` ``(B, 1, H, W)``.

    Example:
        >>> K = torch.tensor([[50.0, 0.0, 3.5], [0.0, 50.0, 2.5], [0.0, 0.0, 1.0]])
        >>> source = torch.arange(48.0).view(1, 1, 6, 8)
        >>> depth = torch.full((1, 1, 6, 8), 10.0)
        >>> T = torch.eye(4).unsqueeze(0)
        >>> T[0, 0, 3] = -0.2  # shifts every point by fx·tx/z = −1 px in the source
        >>> out = inverse_warp(source, depth, T, K)
        >>> out.image[0, 0, 0].round().tolist()
        [0.0, 0.0, 1.0, 2.0, 3.0, 4.0, 5.0, 6.0]
        >>> out.valid[0, 0, 0].tolist()
        [False, True, True, True, True, True, True, True]
    """
    images, valid, pixels, z = _warp((source,), depth_target, T_st, K_target, K_source, padding,
                                     eps)
    return WarpResult(image=images[0], valid=valid, pixels=pixels, projected_depth=z)


def _warp(
    maps: tuple[torch.Tensor, ...],
    depth_target: torch.Tensor,
    T_st: torch.Tensor,
    K_target: torch.Tensor,
    K_source: torch.Tensor | None,
    padding: str,
    eps: float,
) -> tuple[list[torch.Tensor], torch.Tensor, torch.Tensor, torch.Tensor]:
    """`inverse_warp` of several source maps (checked by the caller to share ``maps[0]``'s
    batch, size and dtype) at one geometry: ``(images, valid, pixels, projected_depth)``."""
    source = maps[0]
    sizes: dict[str, int] = {}
    check_tensor(source, "source", ("B", None, None, None), sizes=sizes)
    check_tensor(depth_target, "depth_target", ("B", 1, None, None), like=source, sizes=sizes)
    check_tensor(T_st, "T_st", ("B", 4, 4), like=source, sizes=sizes)
    check_choice(padding, "padding", _PADDINGS)
    if not isinstance(eps, int | float) or isinstance(eps, bool):
        raise TypeError(f"eps: expected a number, got {type(eps).__name__}")
    B, _, H_s, W_s = source.shape
    if H_s < 2 or W_s < 2:
        raise ValueError(f"source: expected H_s, W_s >= 2, got {tuple(source.shape)}")
    K_t = _check_K(K_target, "K_target", B, source)
    K_s = K_t if K_source is None else _check_K(K_source, "K_source", B, source)
    if source.dtype in HALF_DTYPES:
        images, valid, pixels, z = _warp(
            tuple(m.float() for m in maps), depth_target.float(), T_st.float(), K_target.float(),
            None if K_source is None else K_source.float(), padding, eps,
        )
        # Clamp to the half range so that a far-away coordinate or depth stays finite.
        big = torch.finfo(source.dtype).max
        return ([m.to(source.dtype) for m in images], valid,
                pixels.clamp(-big, big).to(source.dtype), z.clamp(-big, big).to(source.dtype))

    K_t_inv = torch.linalg.inv_ex(K_t).inverse  # no error check: no host sync
    pixels, grid, z, valid = _WarpGeometry.apply(K_s, T_st, K_t_inv, depth_target, H_s, W_s,
                                                 float(eps))
    # grid_sample reads the (B, H, W, 2) grid through strides: the permute is a free view.
    grid = grid.permute(0, 2, 3, 1)
    images = [F.grid_sample(m, grid, mode="bilinear", padding_mode=padding, align_corners=True)
              for m in maps]
    return images, valid, pixels, z


class ImageDepthWarp(NamedTuple):
    """Result of `warp_image_and_depth` (an immutable named tuple).

    Attributes:
        image: ``(B, C, H, W)`` the source image resampled into the target view (``Ĩ``).
        depth: ``(B, 1, H, W)`` the source depth resampled into the target view (``D̃``, the
            source depth at the target pixels' projections, not a depth in the target frame).
        valid: ``(B, 1, H, W)`` bool, as `WarpResult.valid`.
        pixels: ``(B, 2, H, W)`` as `WarpResult.pixels`.
        projected_depth: ``(B, 1, H, W)`` as `WarpResult.projected_depth` (``z_s``).

    Example:
        >>> ImageDepthWarp(*(torch.zeros(1),) * 5)._fields
        ('image', 'depth', 'valid', 'pixels', 'projected_depth')
    """

    image: torch.Tensor
    depth: torch.Tensor
    valid: torch.Tensor
    pixels: torch.Tensor
    projected_depth: torch.Tensor


def warp_image_and_depth(
    image: torch.Tensor,
    depth_source: torch.Tensor,
    depth_target: torch.Tensor,
    T_st: torch.Tensor,
    K_target: torch.Tensor,
    K_source: torch.Tensor | None = None,
    padding: str = "zeros",
    eps: float = 1e-3,
) -> ImageDepthWarp:
    """Resample a source image **and** its depth map into the target view together (Eq. 1).

    The depth-consistency terms (Eqs. 8–9) compare the target depth with the source depth
    sampled at the same projections ``p_s`` as the image of the photometric terms: this computes
    the geometry of `inverse_warp` once and samples both maps at it, so ``image`` equals
    ``inverse_warp(image, ...).image`` and ``depth`` equals ``inverse_warp(depth_source,
    ...).image`` exactly. Conventions, validity, padding, half precision and the hostile-input
    behaviour are those of `inverse_warp`. An image that needs no gradient (training's case:
    images are data) is sampled apart from the depth, so that its input gradient is never
    computed; otherwise one ``grid_sample`` call serves both.

    Args:
        image: ``(B, C, H_s, W_s)`` source image (``H_s, W_s ≥ 2``).
        depth_source: ``(B, 1, H_s, W_s)`` depth of the source view.
        depth_target: ``(B, 1, H, W)`` depth of the target view.
        T_st: ``(B, 4, 4)`` pose mapping target-frame points into the source frame.
        K_target: ``(B, 3, 3)`` or ``(3, 3)`` intrinsics of the target view.
        K_source: ``(B, 3, 3)`` or ``(3, 3)`` intrinsics of the source view (default
            ``K_target``).
        padding: ``"zeros"`` or ``"border"``.
        eps: smallest source-frame depth ``z_s`` that is projected.

    Returns:
        `ImageDepthWarp` with ``image`` ``(B, C, H, W)``, ``depth``, ``valid``, ``pixels`` and
        ``projected_depth``.

    Example:
        >>> K = torch.tensor([[50.0, 0.0, 3.5], [0.0, 50.0, 2.5], [0.0, 0.0, 1.0]])
        >>> image, depth = torch.rand(1, 3, 6, 8), torch.full((1, 1, 6, 8), 10.0)
        >>> T = torch.eye(4).unsqueeze(0)
        >>> out = warp_image_and_depth(image, depth, depth, T, K)
        >>> bool((out.depth - depth).abs().max() < 1e-4), out.image.shape  # identity pose
        (True, torch.Size([1, 3, 6, 8]))
    """
    sizes: dict[str, int] = {}
    check_tensor(image, "image", ("B", None, "H_s", "W_s"), sizes=sizes)
    check_tensor(depth_source, "depth_source", ("B", 1, "H_s", "W_s"), like=image, sizes=sizes)
    if sizes["H_s"] < 2 or sizes["W_s"] < 2:
        raise ValueError(f"image: expected H_s, W_s >= 2, got {tuple(image.shape)}")
    C = image.shape[1]
    if image.requires_grad:
        # Both maps need an input gradient: one sampling call serves them (one launch and one
        # grid read on a GPU).
        images, valid, pixels, z = _warp((torch.cat([image, depth_source], dim=1),),
                                         depth_target, T_st, K_target, K_source, padding, eps)
        warped, warped_depth = images[0][:, :C], images[0][:, C:]
    else:
        # Training's case (images are data): sampling the image on its own lets grid_sample
        # skip its input gradient, which a stacked call would compute for every channel.
        (warped, warped_depth), valid, pixels, z = _warp(
            (image, depth_source), depth_target, T_st, K_target, K_source, padding, eps
        )
    return ImageDepthWarp(image=warped, depth=warped_depth, valid=valid, pixels=pixels,
                          projected_depth=z)


def sample(tensor: torch.Tensor, pixels: torch.Tensor, padding: str = "zeros") -> torch.Tensor:
    """Bilinearly resample a map at pixel coordinates (e.g. a source depth at ``out.pixels``).

    Same convention as `inverse_warp`: pixel centres at integers, ``grid_sample`` with
    ``align_corners=True`` and ``2x/(W_s − 1) − 1``. Prefer stacking maps into one
    `inverse_warp` call; use this for maps that are only known later.

    Non-finite coordinates count as outside the map (they get the padding's value, as the
    behind-camera sentinel ``(−1e4, −1e4)`` does) and coordinates are clamped to ``±1e8`` px,
    so ``grid_sample`` never sees a NaN (its ``"border"`` backward pass crashes on one). An
    empty batch (``B = 0``) gives an empty result.

    Args:
        tensor: ``(B, C, H_s, W_s)`` the map to sample (``H_s, W_s ≥ 2``).
        pixels: ``(B, 2, H, W)`` coordinates ``(x, y)`` in ``tensor``'s pixels.
        padding: ``"zeros"`` or ``"border"``.

    Returns:
        ``(B, C, H, W)`` the sampled map.

    Example:
        >>> t = torch.arange(12.0).view(1, 1, 3, 4)
        >>> p = torch.tensor([1.5, 1.0]).view(1, 2, 1, 1)  # halfway between (1, 1) and (2, 1)
        >>> sample(t, p).flatten().tolist()
        [5.5]
    """
    sizes: dict[str, int] = {}
    check_tensor(tensor, "tensor", ("B", None, None, None), sizes=sizes)
    check_tensor(pixels, "pixels", ("B", 2, None, None), like=tensor, sizes=sizes)
    check_choice(padding, "padding", _PADDINGS)
    H_s, W_s = tensor.shape[-2:]
    if H_s < 2 or W_s < 2:
        raise ValueError(f"tensor: expected H_s, W_s >= 2, got {tuple(tensor.shape)}")
    scale = _scale(H_s, W_s, tensor)
    safe = _safe_pixels_(pixels.permute(0, 2, 3, 1).clone())
    grid = torch.addcmul(scale.new_full((2,), -1.0), safe, scale)
    return F.grid_sample(tensor, grid, mode="bilinear", padding_mode=padding, align_corners=True)
