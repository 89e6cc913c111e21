"""SO(3) / SE(3) maps, pose conversions and triplet chaining.

Conventions (see the Conventions page of the docs): poses are ``(..., 4, 4)`` column-vector matrices
``[[R, t], [0, 1]]``; ``T_ab`` maps points from frame ``b`` into frame ``a`` (``X_a = R X_b + t``).
se(3) tangents are ``[rho, omega]`` (translation part first). Every function takes any leading batch
dims and works in float32 and float64.

Numerical care (in the style of pytorch3d): every coefficient with a removable singularity
(``sin t / t``, ``(1 - cos t) / t**2``, ``(t - sin t) / t**3``, the ``V^-1`` coefficient) is a
Taylor series below a dtype-dependent switch, and the closed form is evaluated on a *substituted*
harmless input where the series is selected ("double-where"), so no branch ever sees ``0/0``,
``sqrt(0)`` or ``acos(+-1)`` and no NaN reaches a gradient. (Branches are selected by float-mask
multiplication, ``a * m + b * (1 - m)``, exact for finite branches and cheaper than
``torch.where``; ``torch.where`` would need the same substitutions.) The rotation angle of
``so3_log`` is ``atan2(sin, cos)``, never ``acos``; near and at ``pi`` the axis comes from the
symmetric part of ``R`` (the pytorch3d / Sophus column method). See the docs page "SE(3) and SO(3)".

Speed: every map is computed entry by entry on contiguous ``(...,)`` planes with one transposing
copy in and out, no Python loops over the batch and no host synchronisation.

float16 / bfloat16: every function computes in float32 and returns the input's dtype, values and
gradients (float16 keeps 3 significant digits, and its squares overflow from 256).
"""

from __future__ import annotations

import torch

from geomloss._checks import check_choice, check_tensor, in_compute_dtype

__all__ = [
    "so3_exp",
    "so3_log",
    "se3_exp",
    "se3_log",
    "se3_inverse",
    "transform_points",
    "euler_to_matrix",
    "pose_vec_to_matrix",
    "matrix_to_pose_vec",
    "pose_from_axis_angle",
    "triplet_pose",
]

_ROTATIONS = ("axis_angle", "euler")


# --------------------------------------------------------------------------------------------
# Coefficients with removable singularities
# --------------------------------------------------------------------------------------------


def _theta2_switch(dtype: torch.dtype) -> float:
    # Below this theta**2 the 5-term series are used. The switch weighs the series' truncation
    # error (~x**5 / 11! relative for the worst one: 2.5e-8 at x = 1, 2.5e-13 at x = 0.1)
    # against the cancellation of the closed form (t - sin t)/t**3 (~eps / x): in float32 both
    # stay within about one rounding step (1.2e-7) at x = 1, in float64 below 3e-13 at x = 0.1.
    # Half precision uses float32's switch.
    return 0.1 if dtype == torch.float64 else 1.0


def _select(m: torch.Tensor, nm: torch.Tensor, a: torch.Tensor, b: torch.Tensor) -> torch.Tensor:
    """``a`` where ``m == 1`` else ``b``, for float masks ``m`` and ``nm = 1 - m``.

    Exact (``a * 1 + b * 0``) as long as both branches are finite, which every caller ensures by
    evaluating each branch on substituted inputs (double-where). Two multiplies and an add are
    several times cheaper than ``torch.where`` (forward and backward) on the CPU builds we measured.
    """
    return a * m + b * nm


class _Switch:
    """The series/closed-form switch on theta**2, shared by every coefficient of one call."""

    def __init__(self, theta2: torch.Tensor) -> None:
        switch = _theta2_switch(theta2.dtype)
        self.m = (theta2 < switch).to(theta2.dtype)  # 1 where the series is used
        self.nm = 1 - self.m
        # The series see 0 where they are not selected (no overflow of x**4 at huge angles) ...
        self.x_series = theta2 * self.m
        # ... and the closed forms see 2 * switch where they are not selected (double-where).
        self.x_closed = theta2 * self.nm + (2.0 * switch) * self.m


def _abc(sw: _Switch, need_c: bool = True) -> tuple[torch.Tensor, ...]:
    """A = sin t / t, B = (1 - cos t) / t**2, C = (t - sin t) / t**3 as functions of t**2."""
    x = sw.x_series
    # Series (Horner form) in x = t**2, five terms each.
    a_s = 1 - x * (1 / 6) * (1 - x * (1 / 20) * (1 - x * (1 / 42) * (1 - x * (1 / 72))))
    b_s = 0.5 - x * (1 / 24) * (1 - x * (1 / 30) * (1 - x * (1 / 56) * (1 - x * (1 / 90))))
    xs = sw.x_closed
    t = xs.sqrt()
    inv_t = 1 / t
    sin_t = t.sin()
    a_c = sin_t * inv_t
    # 1 - cos t = 2 sin^2(t/2): no cancellation for small t (matters for float32 translations).
    half = (0.5 * t).sin() * inv_t
    b_c = 2.0 * half * half
    a = _select(sw.m, sw.nm, a_s, a_c)
    b = _select(sw.m, sw.nm, b_s, b_c)
    if not need_c:
        return a, b
    c_s = (1 / 6) - x * (1 / 120) * (1 - x * (1 / 42) * (1 - x * (1 / 72) * (1 - x * (1 / 110))))
    c_c = (1 - a_c) / xs
    return a, b, _select(sw.m, sw.nm, c_s, c_c)


def _vinv_coefficient(sw: _Switch) -> torch.Tensor:
    """D = (1 - (t/2) cot(t/2)) / t**2, the K**2 coefficient of V^-1 = I - K/2 + D K**2."""
    x = sw.x_series
    d_s = (1 / 12) + x * ((1 / 720) + x * ((1 / 30240) + x * ((1 / 1209600) + x * (1 / 47900160))))
    # sin(t/2) > 0 on (0, pi], and the closed form sees the substituted theta2 where the series
    # is selected, so the division is finite on both branches.
    h = 0.5 * sw.x_closed.sqrt()
    d_c = (1 - h * h.cos() / h.sin()) / sw.x_closed
    return _select(sw.m, sw.nm, d_s, d_c)


# Component layout. The maps are computed entry by entry on (...,) planes: one elementwise op
# per entry is far cheaper (forward and backward) than broadcast (..., 3, 3) products. Planes
# are made contiguous once (ops on strided views are several times slower), and the outputs are
# stacked along a new *first* dim and transposed once (stack along the last dim is much slower).


def _planes(x: torch.Tensor, event_dims: int) -> tuple[torch.Tensor, ...]:
    """The entries of the last ``event_dims`` dims of ``x`` as contiguous (...,) tensors."""
    batch, event = x.shape[: x.dim() - event_dims], x.shape[x.dim() - event_dims :]
    flat = x.reshape(batch + (event.numel(),))
    return flat.movedim(-1, 0).contiguous().unbind(0)


def _interleave(entries: tuple[torch.Tensor, ...], event_shape: tuple[int, ...]) -> torch.Tensor:
    """Inverse of _planes: (...,) entries -> contiguous (..., *event_shape)."""
    batch = entries[0].shape
    out = torch.stack(entries, dim=0).reshape(len(entries), entries[0].numel()).t().contiguous()
    return out.reshape(batch + event_shape)


# --------------------------------------------------------------------------------------------
# SO(3)
# --------------------------------------------------------------------------------------------


Entries = tuple[torch.Tensor, ...]


def _so3_exp_entries(
    wx: torch.Tensor,
    wy: torch.Tensor,
    wz: torch.Tensor,
    a: torch.Tensor,
    b: torch.Tensor,
    theta2: torch.Tensor,
) -> Entries:
    # R = I + A K + B K^2 with K^2 = w w^T - theta^2 I, i.e. R = cos(t) I + A K + B w w^T;
    # cos t = 1 - B theta^2 stays exact at tiny angles (no cos of a substituted angle).
    # Everything is computed entry by entry on (...,) tensors: one elementwise op per entry is
    # far cheaper (forward and backward) than broadcast (..., 3, 3) products and cats.
    c = 1 - b * theta2
    bx, by, bz = b * wx, b * wy, b * wz
    ax, ay, az = a * wx, a * wy, a * wz
    bxy, bxz, byz = bx * wy, bx * wz, by * wz
    return (
        c + bx * wx, bxy - az, bxz + ay,
        bxy + az, c + by * wy, byz - ax,
        bxz - ay, byz + ax, c + bz * wz,
    )  # fmt: skip


def _pose_from_entries(
    R: Entries, tx: torch.Tensor, ty: torch.Tensor, tz: torch.Tensor
) -> torch.Tensor:
    """(..., 4, 4) [[R, t], [0, 0, 0, 1]] from 9 rotation entries (row-major) and t."""
    o = torch.zeros_like(tx)
    one = torch.ones_like(tx)
    return _interleave((*R[0:3], tx, *R[3:6], ty, *R[6:9], tz, o, o, o, one), (4, 4))


@in_compute_dtype
def so3_exp(omega: torch.Tensor) -> torch.Tensor:
    r"""Rotation matrix of an axis-angle vector (Rodrigues' formula).

    $$
    R = I + \frac{\sin\theta}{\theta} K + \frac{1-\cos\theta}{\theta^2} K^2,
    \quad K = [\omega]_\times,\ \theta = \|\omega\|.
    $$

    Small angles use Taylor series of the coefficients (exact gradient at the identity).

    Args:
        omega: axis-angle vectors ``(..., 3)`` (direction = axis, norm = angle in radians).

    Returns:
        rotation matrices ``(..., 3, 3)``.

    Example:
        >>> R = so3_exp(torch.tensor([0.0, 0.0, torch.pi / 2]))
        >>> R.round(decimals=4).abs()
        tensor([[0., 1., 0.],
                [1., 0., 0.],
                [0., 0., 1.]])
    """
    check_tensor(omega, "omega", ("...", 3))
    wx, wy, wz = _planes(omega, 1)
    theta2 = wx * wx + wy * wy + wz * wz
    a, b = _abc(_Switch(theta2), need_c=False)
    return _interleave(_so3_exp_entries(wx, wy, wz, a, b, theta2), (3, 3))


def _log_switch(dtype: torch.dtype) -> float:
    # sin^2(theta) below which theta/sin(theta) is the asin series (4 terms after 1; truncation
    # ~0.022 y**5): 2e-9 at 0.05 (float32), 2e-17 at 1e-3 (float64). Above it the closed form's
    # gradient cancellation (~eps / y) is below 3e-6 and 2e-13 respectively.
    return 1e-3 if dtype == torch.float64 else 0.05


@in_compute_dtype
def so3_log(R: torch.Tensor) -> torch.Tensor:
    r"""Axis-angle vector of a rotation matrix, principal range $\|\omega\| \in [0, \pi]$.

    With $c = (\operatorname{tr} R - 1)/2 = \cos\theta$ and the skew part
    $s = \operatorname{vee}(R - R^\top)/2 = \sin\theta\, n$:

    * generic angles: $\theta = \operatorname{atan2}(\|s\|, c)$,
      $\omega = \theta/\|s\| \cdot s$ (never ``acos``, whose derivative is infinite at
      $\pm 1$);
    * small angles ($\|s\|^2$ below a dtype-dependent switch, $c > 0$):
      $\theta/\sin\theta$ as the series of $\arcsin(y)/y$ in $\|s\|^2$;
    * near and at $\pi$ ($c \le -1/2$): the axis is the normalised column of the
      symmetric part $(R + R^\top)/2 - cI = (1-c)\, n n^\top$ with the largest diagonal
      entry (pytorch3d / Sophus), its sign chosen so that $n \cdot s \ge 0$, and
      $\theta = \operatorname{atan2}(n \cdot s, c)$. At exactly $\pi$ both
      $\pm\pi n$ are valid logarithms; one of them is returned.

    Args:
        R: rotation matrices ``(..., 3, 3)``.

    Returns:
        axis-angle vectors ``(..., 3)`` with norm in ``[0, pi]``.

    Example:
        >>> R = so3_exp(torch.tensor([0.1, -0.2, 0.3], dtype=torch.float64))
        >>> so3_log(R)
        tensor([ 0.1000, -0.2000,  0.3000], dtype=torch.float64)
    """
    check_tensor(R, "R", ("...", 3, 3))
    return _interleave(_so3_log_entries(_planes(R, 2)), (3,))


def _so3_log_entries(r: Entries) -> Entries:
    r00, r01, r02, r10, r11, r12, r20, r21, r22 = r
    c = 0.5 * (r00 + r11 + r22 - 1)
    sx, sy, sz = 0.5 * (r21 - r12), 0.5 * (r02 - r20), 0.5 * (r10 - r01)
    y = sx * sx + sy * sy + sz * sz  # sin^2(theta)
    dt = y.dtype
    near_pi = c <= -0.5
    small = (y < _log_switch(dt)) & (c > 0)
    m_pi, m_small = near_pi.to(dt), small.to(dt)
    m_gen = 1 - m_pi - m_small  # the three masks partition every element
    nm_pi = 1 - m_pi

    # Near pi: axis from the symmetric part S = (R + R^T)/2 - c I = (1 - c) n n^T; its row k
    # with the largest diagonal entry has norm (1 - c)|n_k| >= (1 - c)/sqrt(3) >= 0.86 here.
    d0, d1, d2 = r00 - c, r11 - c, r22 - c
    s01, s02, s12 = 0.5 * (r01 + r10), 0.5 * (r02 + r20), 0.5 * (r12 + r21)
    k0b = (d0 >= d1) & (d0 >= d2)
    k1b = ~k0b & (d1 >= d2)
    k0, k1 = k0b.to(dt) * m_pi, k1b.to(dt) * m_pi
    k2 = m_pi - k0 - k1
    # Row k; outside this branch the row may vanish (identity): use a substituted (1, 1, 1).
    vx = d0 * k0 + s01 * k1 + s02 * k2 + nm_pi
    vy = s01 * k0 + d1 * k1 + s12 * k2 + nm_pi
    vz = s02 * k0 + s12 * k1 + d2 * k2 + nm_pi
    inv = 1 / (vx * vx + vy * vy + vz * vz).sqrt()
    # Sign: n . s = sin(theta) >= 0 (exactly 0 at pi, where either sign is a logarithm).
    dot = (vx * sx + vy * sy + vz * sz) * inv
    sign = 1 - 2 * (dot < 0).to(dt)

    # One atan2 for both branches: theta = atan2(sin, c) with sin = |s| (generic angles) or
    # n . s (near pi). |s| = sqrt(y) sees 1 wherever the generic branch is not selected, so
    # sqrt and the division below stay finite; atan2 never meets (0, 0): near pi c < -1/2, for
    # small angles the substituted sin is 1, and generic angles have |s| > 0.
    rs = (y * m_gen + (1 - m_gen)).sqrt()
    theta = torch.atan2(rs * nm_pi + (dot * sign) * m_pi, c)
    # omega = theta / sin(theta) * s (small: the series of asin(y)/y in y = sin^2 theta). The
    # series sees 0 where it is not selected: y**4 overflows float32 for |R| ~ 1e6 (0 * inf).
    ys = y * m_small
    f_s = 1 + ys * ((1 / 6) + ys * ((3 / 40) + ys * ((5 / 112) + ys * (35 / 1152))))
    f = f_s * m_small + (theta / rs) * m_gen
    # omega = theta * n near pi, n = sign * v / |v|.
    g = theta * (sign * inv) * m_pi
    return (g * vx + f * sx, g * vy + f * sy, g * vz + f * sz)


# --------------------------------------------------------------------------------------------
# SE(3)
# --------------------------------------------------------------------------------------------


@in_compute_dtype
def se3_exp(xi: torch.Tensor) -> torch.Tensor:
    r"""Pose matrix of an se(3) tangent vector $\xi = [\rho, \omega]$.

    $$
    T = \begin{bmatrix} R & V\rho \\ 0 & 1 \end{bmatrix},\quad
    R = \exp([\omega]_\times),\quad
    V = I + \frac{1-\cos\theta}{\theta^2}K + \frac{\theta-\sin\theta}{\theta^3}K^2.
    $$

    ``V rho`` is evaluated as ``A rho + B (omega x rho) + C (omega . rho) omega`` with
    ``A = sin t / t``, ``B = (1 - cos t)/t**2``, ``C = (t - sin t)/t**3`` (using
    ``K^2 = omega omega^T - t^2 I``). ``B`` is computed as ``2 sin^2(t/2) / t^2``, which has no
    cancellation, and all three switch to series below a dtype-dependent angle, so the
    translation stays accurate in float32 at tiny angles.

    Args:
        xi: tangent vectors ``(..., 6)``, translation part ``rho`` first, axis-angle ``omega``
            second (Sophus / kornia / pytorch3d order).

    Returns:
        pose matrices ``(..., 4, 4)``.

    Example:
        >>> xi = torch.tensor([1.0, 0.0, 0.0, 0.0, 0.0, torch.pi / 2])
        >>> se3_exp(xi)[:3, 3].round(decimals=4)
        tensor([0.6366, 0.6366, 0.0000])
        >>> se3_exp(torch.zeros(2, 5, 6)).shape
        torch.Size([2, 5, 4, 4])
    """
    check_tensor(xi, "xi", ("...", 6))
    px, py, pz, wx, wy, wz = _planes(xi, 1)
    theta2 = wx * wx + wy * wy + wz * wz
    a, b, c = _abc(_Switch(theta2))
    R = _so3_exp_entries(wx, wy, wz, a, b, theta2)
    cd = c * (wx * px + wy * py + wz * pz)
    tx = a * px + b * (wy * pz - wz * py) + cd * wx
    ty = a * py + b * (wz * px - wx * pz) + cd * wy
    tz = a * pz + b * (wx * py - wy * px) + cd * wz
    return _pose_from_entries(R, tx, ty, tz)


@in_compute_dtype
def se3_log(T: torch.Tensor) -> torch.Tensor:
    r"""se(3) tangent vector $[\rho, \omega]$ of a pose matrix (principal range).

    $$
    \omega = \log(R)^\vee,\quad \rho = V^{-1} t,\quad
    V^{-1} = I - \tfrac12 K + \frac{1}{\theta^2}\Big(1 -
    \frac{\theta}{2}\cot\frac{\theta}{2}\Big) K^2.
    $$

    The ``K^2`` coefficient is a series below a dtype-dependent angle and finite up to and at
    ``pi`` (``1/pi^2``). ``omega`` comes from `so3_log` (``|omega| <= pi``).

    Args:
        T: pose matrices ``(..., 4, 4)`` (the last row is not read).

    Returns:
        tangent vectors ``(..., 6)`` = ``[rho, omega]``.

    Example:
        >>> xi = torch.tensor([0.5, -1.0, 2.0, 0.1, 0.2, -0.3], dtype=torch.float64)
        >>> se3_log(se3_exp(xi)).round(decimals=6).tolist()
        [0.5, -1.0, 2.0, 0.1, 0.2, -0.3]
    """
    check_tensor(T, "T", ("...", 4, 4))
    # All 16 planes in one transposing copy (cheaper than slicing the 3 x 4 block first).
    r00, r01, r02, tx, r10, r11, r12, ty, r20, r21, r22, tz = _planes(T, 2)[:12]
    wx, wy, wz = _so3_log_entries((r00, r01, r02, r10, r11, r12, r20, r21, r22))
    theta2 = wx * wx + wy * wy + wz * wz
    d = _vinv_coefficient(_Switch(theta2))
    # rho = t - (omega x t)/2 + D K^2 t with K^2 t = omega (omega . t) - theta^2 t.
    dd = d * (wx * tx + wy * ty + wz * tz)
    e = 1 - d * theta2
    px = e * tx - 0.5 * (wy * tz - wz * ty) + dd * wx
    py = e * ty - 0.5 * (wz * tx - wx * tz) + dd * wy
    pz = e * tz - 0.5 * (wx * ty - wy * tx) + dd * wz
    return _interleave((px, py, pz, wx, wy, wz), (6,))


@in_compute_dtype
def se3_inverse(T: torch.Tensor) -> torch.Tensor:
    r"""Closed-form inverse of a pose, $T^{-1} = [R^\top, -R^\top t]$.

    ``se3_inverse(T_ab)`` is ``T_ba``. Exact for rigid transforms (no matrix inversion).

    Args:
        T: pose matrices ``(..., 4, 4)``.

    Returns:
        inverse poses ``(..., 4, 4)``.

    Example:
        >>> T = se3_exp(torch.tensor([1.0, 2.0, 3.0, 0.3, -0.2, 0.1]))
        >>> torch.allclose(se3_inverse(T) @ T, torch.eye(4), atol=1e-6)
        True
    """
    check_tensor(T, "T", ("...", 4, 4))
    r00, r01, r02, tx, r10, r11, r12, ty, r20, r21, r22, tz = _planes(T, 2)[:12]
    Rt = (r00, r10, r20, r01, r11, r21, r02, r12, r22)
    ux = -(r00 * tx + r10 * ty + r20 * tz)
    uy = -(r01 * tx + r11 * ty + r21 * tz)
    uz = -(r02 * tx + r12 * ty + r22 * tz)
    return _pose_from_entries(Rt, ux, uy, uz)


@in_compute_dtype
def transform_points(T_ab: torch.Tensor, X_b: torch.Tensor) -> torch.Tensor:
    r"""Map points from frame ``b`` into frame ``a``: $X_a = R X_b + t$.

    Args:
        T_ab: poses ``(..., 4, 4)``.
        X_b: points ``(..., N, 3)`` in frame ``b``; the leading dims broadcast with ``T_ab``'s.

    Returns:
        points ``(..., N, 3)`` in frame ``a`` (broadcast leading dims).

    Example:
        >>> T_ab = se3_exp(torch.tensor([1.0, 0.0, 0.0, 0.0, 0.0, 0.0]))
        >>> transform_points(T_ab, torch.zeros(2, 4, 3)).shape
        torch.Size([2, 4, 3])
        >>> transform_points(T_ab, torch.zeros(1, 3))
        tensor([[1., 0., 0.]])
    """
    check_tensor(T_ab, "T_ab", ("...", 4, 4))
    check_tensor(X_b, "X_b", ("...", None, 3), like=T_ab)
    try:
        torch.broadcast_shapes(T_ab.shape[:-2], X_b.shape[:-2])
    except RuntimeError:
        raise ValueError(
            f"X_b: expected leading dims broadcastable with T_ab's {tuple(T_ab.shape[:-2])}, "
            f"got shape {tuple(X_b.shape)}"
        ) from None
    R = T_ab[..., :3, :3]
    t = T_ab[..., None, :3, 3]
    return X_b @ R.transpose(-1, -2) + t


# --------------------------------------------------------------------------------------------
# Pose-network vectors and Euler angles
# --------------------------------------------------------------------------------------------


@in_compute_dtype
def euler_to_matrix(angles: torch.Tensor) -> torch.Tensor:
    r"""Rotation matrix of Euler angles in SfMLearner's convention $R = R_x R_y R_z$.

    ``R_z`` is applied to a point first, then ``R_y``, then ``R_x``; each is the usual
    right-handed elementary rotation (e.g. $R_z = [[c, -s, 0], [s, c, 0], [0, 0, 1]]$).
    Equivalent to SciPy's intrinsic ``Rotation.from_euler("XYZ", angles)``.

    Args:
        angles: ``(..., 3)`` = ``(rx, ry, rz)`` in radians.

    Returns:
        rotation matrices ``(..., 3, 3)``.

    Example:
        >>> euler_to_matrix(torch.tensor([0.0, 0.0, torch.pi / 2])).round(decimals=4).abs()
        tensor([[0., 1., 0.],
                [1., 0., 0.],
                [0., 0., 1.]])
    """
    check_tensor(angles, "angles", ("...", 3))
    return _interleave(_euler_entries(*_planes(angles, 1)), (3, 3))


def _euler_entries(rx: torch.Tensor, ry: torch.Tensor, rz: torch.Tensor) -> Entries:
    cx, cy, cz = rx.cos(), ry.cos(), rz.cos()
    sx, sy, sz = rx.sin(), ry.sin(), rz.sin()
    return (
        cy * cz,
        -cy * sz,
        sy,
        cx * sz + sx * sy * cz,
        cx * cz - sx * sy * sz,
        -sx * cy,
        sx * sz - cx * sy * cz,
        sx * cz + cx * sy * sz,
        cx * cy,
    )


def _matrix_to_euler(R: torch.Tensor) -> torch.Tensor:
    # R = Rx Ry Rz: R02 = sy, (R00, R01) = cy (cz, -sz), (R12, R22) = cy (-sx, cx).
    r00, r01, r02 = R[..., 0, 0], R[..., 0, 1], R[..., 0, 2]
    cy2 = r00 * r00 + r01 * r01
    # Gimbal lock (cy below rounding): only rx + rz or rx - rz is defined; take rz = 0, then
    # (R21, R11) = (sx, cx). Each atan2 / sqrt sees a substituted (0, 1) / 1 where its branch is
    # not selected, so none meets (0, 0) or sqrt(0) (double-where).
    lock = cy2 < torch.finfo(R.dtype).eps ** 2
    one = torch.ones_like(cy2)
    zero = torch.zeros_like(cy2)
    cy = torch.where(lock, zero, torch.where(lock, one, cy2).sqrt())
    ry = torch.atan2(r02, cy)
    rx_free = torch.atan2(
        torch.where(lock, zero, -R[..., 1, 2]), torch.where(lock, one, R[..., 2, 2])
    )
    rz_free = torch.atan2(torch.where(lock, zero, -r01), torch.where(lock, one, r00))
    rx_lock = torch.atan2(
        torch.where(lock, R[..., 2, 1], zero), torch.where(lock, R[..., 1, 1], one)
    )
    rx = torch.where(lock, rx_lock, rx_free)
    rz = torch.where(lock, zero, rz_free)
    return torch.stack((rx, ry, rz), dim=-1)


@in_compute_dtype
def pose_vec_to_matrix(vec: torch.Tensor, rotation: str = "axis_angle") -> torch.Tensor:
    r"""Pose matrix of a pose-network vector ``[tx, ty, tz, rx, ry, rz]`` (SfMLearner style).

    ``R`` comes from the rotation part (`so3_exp` for ``"axis_angle"``,
    `euler_to_matrix` for ``"euler"``) and ``t = [tx, ty, tz]`` is used **as is** —
    this is *not* `se3_exp` (whose translation is ``V rho``).

    Args:
        vec: ``(..., 6)`` pose vectors.
        rotation: ``"axis_angle"`` (default) or ``"euler"`` (``R = Rx Ry Rz``).

    Returns:
        pose matrices ``(..., 4, 4)``.

    Example:
        >>> T = pose_vec_to_matrix(torch.tensor([1.0, 2.0, 3.0, 0.0, 0.0, 0.1]))
        >>> T[:3, 3]
        tensor([1., 2., 3.])
        >>> pose_vec_to_matrix(torch.zeros(4, 6), rotation="euler").shape
        torch.Size([4, 4, 4])
    """
    check_tensor(vec, "vec", ("...", 6))
    check_choice(rotation, "rotation", _ROTATIONS)
    tx, ty, tz, r0, r1, r2 = _planes(vec, 1)
    if rotation == "axis_angle":
        theta2 = r0 * r0 + r1 * r1 + r2 * r2
        a, b = _abc(_Switch(theta2), need_c=False)
        R = _so3_exp_entries(r0, r1, r2, a, b, theta2)
    else:
        R = _euler_entries(r0, r1, r2)
    return _pose_from_entries(R, tx, ty, tz)


@in_compute_dtype
def matrix_to_pose_vec(T: torch.Tensor, rotation: str = "axis_angle") -> torch.Tensor:
    r"""Inverse of `pose_vec_to_matrix`: ``[tx, ty, tz, rx, ry, rz]`` of a pose.

    For ``"axis_angle"`` the rotation part is `so3_log` (norm in ``[0, pi]``); for
    ``"euler"`` it is the ``R = Rx Ry Rz`` decomposition with ``ry`` in ``[-pi/2, pi/2]`` and
    ``rx, rz`` in ``(-pi, pi]`` (at gimbal lock, ``|ry| = pi/2``, ``rz = 0`` is chosen).

    Args:
        T: pose matrices ``(..., 4, 4)``.
        rotation: ``"axis_angle"`` (default) or ``"euler"``.

    Returns:
        pose vectors ``(..., 6)``.

    Example:
        >>> v = torch.tensor([1.0, 2.0, 3.0, 0.1, -0.2, 0.3], dtype=torch.float64)
        >>> matrix_to_pose_vec(pose_vec_to_matrix(v, "euler"), "euler").round(decimals=6).tolist()
        [1.0, 2.0, 3.0, 0.1, -0.2, 0.3]
    """
    check_tensor(T, "T", ("...", 4, 4))
    check_choice(rotation, "rotation", _ROTATIONS)
    R = T[..., :3, :3]
    r = so3_log(R) if rotation == "axis_angle" else _matrix_to_euler(R)
    return torch.cat((T[..., :3, 3], r), dim=-1)


@in_compute_dtype
def pose_from_axis_angle(
    axis_angle: torch.Tensor, translation: torch.Tensor, invert: bool = False
) -> torch.Tensor:
    r"""Pose matrix of a pose decoder's axis-angle and translation (monodepth2's ``invert``).

    $$
    T = \begin{bmatrix} R & t \\ 0 & 1 \end{bmatrix},\quad R = \exp([\omega]_\times),
    \qquad\text{or, with } \texttt{invert}:\quad
    T^{-1} = \begin{bmatrix} R^\top & -R^\top t \\ 0 & 1 \end{bmatrix},
    $$

    monodepth2's ``transformation_from_parameters(axisangle, translation, invert)``: ``t`` is
    used as is (as in `pose_vec_to_matrix`, not `se3_exp`). **Frames**, in this library's
    ``T_ab`` convention (``T_ab`` maps frame-``b`` points into frame ``a``): monodepth2's pose
    network sees two frames in temporal order ``(a, b)`` and its ``[R | t]`` is ``T_ba``
    (frame ``a``'s points into frame ``b``). monodepth2 passes ``invert=True`` when the source
    precedes the target (``frame_id < 0``: ``a`` = source, ``b`` = target, ``[R | t] = T_ts``,
    inverted to ``T_st``) and ``invert=False`` when it follows (``a`` = target, ``b`` = source,
    ``[R | t] = T_st``); so with ``invert = (frame_id < 0)`` the result is always ``T_st``,
    target-frame points into the source frame, the pose `geomloss.warp.inverse_warp` takes.

    ``R`` is the exact exponential map (`so3_exp`, finite gradients at zero angle).
    monodepth2's ``rot_from_axisangle`` divides the axis by ``angle + 1e-7`` instead of
    ``angle``, so its ``R`` differs from a rotation by at most about ``1e-7`` per entry (and
    is not exactly orthonormal); the two agree to that.

    Args:
        axis_angle: ``(..., 3)`` axis-angle vectors ``ω`` (radians).
        translation: ``(..., 3)`` translations ``t``; leading dims broadcast with
            ``axis_angle``'s. monodepth2's decoder outputs ``(B, 1, 3)`` per frame: pass
            them as they are for ``(B, 1, 4, 4)``, or ``[:, 0]`` for ``(B, 4, 4)``.
        invert: return the inverse ``T^{-1}`` (monodepth2's ``invert``).

    Returns:
        pose matrices ``(..., 4, 4)``.

    Example:
        >>> axis_angle = torch.tensor([0.0, 0.0, 0.1])
        >>> translation = torch.tensor([0.0, 0.0, 1.0])
        >>> T = pose_from_axis_angle(axis_angle, translation)
        >>> T_inv = pose_from_axis_angle(axis_angle, translation, invert=True)
        >>> T[:3, 3].tolist(), T_inv[2, 3].item()
        ([0.0, 0.0, 1.0], -1.0)
        >>> torch.allclose(T_inv @ T, torch.eye(4), atol=1e-6)
        True
    """
    check_tensor(axis_angle, "axis_angle", ("...", 3))
    check_tensor(translation, "translation", ("...", 3), like=axis_angle)
    if not isinstance(invert, bool):
        raise TypeError(f"invert: expected a bool, got {type(invert).__name__}")
    try:
        translation, axis_angle = torch.broadcast_tensors(translation, axis_angle)
    except RuntimeError:
        raise ValueError(
            "translation: expected leading dims broadcastable with axis_angle's "
            f"{tuple(axis_angle.shape[:-1])}, got shape {tuple(translation.shape)}"
        ) from None
    T = pose_vec_to_matrix(torch.cat((translation, axis_angle), dim=-1))
    return se3_inverse(T) if invert else T


@in_compute_dtype
def triplet_pose(T_12: torch.Tensor, T_32: torch.Tensor) -> torch.Tensor:
    r"""Chain the two relative poses of a 3-view snippet: $T_{31} = T_{32} T_{12}^{-1}$.

    With target frame 2 the pose network gives ``T_12`` (paper: $T_{2\to1}$) and
    ``T_32`` ($T_{2\to3}$); ``T_31`` maps frame-1 points into frame 3 through frame 2
    (paper Eq. 9; docs: SE(3) and SO(3)). **The paper prints** $T_{1\to3} = T_{2\to1}^{-1}
    T_{2\to3}$, the product in the opposite (camera-pose) convention; with its own Eq. 1 the
    order implemented here is the correct one: ``transform_points(T_31, X_1) ==
    transform_points(T_32, transform_points(se3_inverse(T_12), X_1))``.

    Args:
        T_12: poses ``(..., 4, 4)`` mapping frame-2 points into frame 1.
        T_32: poses ``(..., 4, 4)`` mapping frame-2 points into frame 3 (dims broadcast).

    Returns:
        ``T_31`` ``(..., 4, 4)`` mapping frame-1 points into frame 3.

    Example:
        >>> T_12 = se3_exp(torch.tensor([1.0, 0.0, 0.0, 0.0, 0.0, 0.0]))
        >>> T_32 = se3_exp(torch.tensor([-1.0, 0.0, 0.0, 0.0, 0.0, 0.0]))
        >>> triplet_pose(T_12, T_32)[:3, 3]
        tensor([-2.,  0.,  0.])
    """
    check_tensor(T_12, "T_12", ("...", 4, 4))
    check_tensor(T_32, "T_32", ("...", 4, 4), like=T_12)
    try:
        torch.broadcast_shapes(T_12.shape[:-2], T_32.shape[:-2])
    except RuntimeError:
        raise ValueError(
            f"T_32: expected leading dims broadcastable with T_12's {tuple(T_12.shape[:-2])}, "
            f"got shape {tuple(T_32.shape)}"
        ) from None
    return T_32 @ se3_inverse(T_12)
