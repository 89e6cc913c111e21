"""SO(3) / SE(3) maps, pose conversions and triplet chaining.

Conventions (DESIGN §2): poses are ``(..., 4, 4)`` column-vector matrices ``[[R, t], [0, 1]]``;
``T_ab`` maps points from frame ``b`` into frame ``a`` (``X_a = R X_b + t``). se(3) tangents are
``[rho, omega]`` (translation part first). Every function takes any leading batch dims and works in
float32 and float64.

Numerical care (in the style of pytorch3d): every coefficient with a removable singularity
(``sin t / t``, ``(1 - cos t) / t**2``, ``(t - sin t) / t**3``, the ``V^-1`` coefficient) is a
Taylor series below a dtype-dependent switch, and the closed form is evaluated on a *substituted*
harmless input where the series is selected ("double-where"), so no ``torch.where`` branch ever
sees ``0/0``, ``sqrt(0)`` or ``acos(+-1)`` and no NaN reaches a gradient. The rotation angle of
``so3_log`` is ``atan2(sin, cos)``, never ``acos``; near and at ``pi`` the axis comes from the
symmetric part of ``R`` (the pytorch3d / Sophus column method). See docs/geometry_se3.md.
"""

from __future__ import annotations

import torch

from geomloss._checks import check_tensor

__all__ = [
    "hat",
    "so3_exp",
    "so3_log",
]

_ROTATIONS = ("axis_angle", "euler")


# --------------------------------------------------------------------------------------------
# Coefficients with removable singularities
# --------------------------------------------------------------------------------------------


def _theta2_switch(dtype: torch.dtype) -> float:
    # Below this theta**2 the 5-term series are used. The switch balances the series' truncation
    # error (~x**5 / 11! for the worst one) against the cancellation of the closed form
    # (t - sin t)/t**3 (~eps / x): both stay below ~1e-8 relative in float32 at x = 1 and below
    # ~1e-14 in float64 at x = 0.1. Half precision uses float32's switch.
    return 0.1 if dtype == torch.float64 else 1.0


def _abc(theta2: torch.Tensor, need_c: bool = True) -> tuple[torch.Tensor, ...]:
    """A = sin t / t, B = (1 - cos t) / t**2, C = (t - sin t) / t**3 as functions of t**2."""
    switch = _theta2_switch(theta2.dtype)
    small = theta2 < switch
    x = theta2
    # Series (Horner form) in x = t**2, five terms each.
    a_s = 1 - x / 6 * (1 - x / 20 * (1 - x / 42 * (1 - x / 72)))
    b_s = 0.5 * (1 - x / 12 * (1 - x / 30 * (1 - x / 56 * (1 - x / 90))))
    # Closed forms on a substituted x >= switch where the series is chosen: sqrt, the divisions
    # and their derivatives are then finite on both branches (double-where).
    xs = torch.where(small, torch.full_like(x, 2.0 * switch), x)
    t = xs.sqrt()
    sin_t = t.sin()
    a_c = sin_t / t
    # 1 - cos t = 2 sin^2(t/2): no cancellation for small t (matters for float32 translations).
    half = (0.5 * t).sin()
    b_c = 2.0 * half * half / xs
    a = torch.where(small, a_s, a_c)
    b = torch.where(small, b_s, b_c)
    if not need_c:
        return a, b
    c_s = (1 - x / 20 * (1 - x / 42 * (1 - x / 72 * (1 - x / 110)))) / 6
    c_c = (t - sin_t) / (xs * t)
    c = torch.where(small, c_s, c_c)
    return a, b, c


def _vinv_coefficient(theta2: torch.Tensor, a: torch.Tensor, b: torch.Tensor) -> torch.Tensor:
    """D = (1 - (t/2) cot(t/2)) / t**2, the K**2 coefficient of V^-1 = I - K/2 + D K**2."""
    switch = _theta2_switch(theta2.dtype)
    small = theta2 < switch
    x = theta2
    d_s = 1 / 12 + x * (1 / 720 + x * (1 / 30240 + x * (1 / 1209600 + x / 47900160)))
    # (t/2) cot(t/2) = A / (2 B); B > 0 on [0, pi] so the closed form is finite there, and it is
    # evaluated on a substituted theta2 where the series is selected.
    xs = torch.where(small, torch.full_like(x, 2.0 * switch), x)
    d_c = (1 - a / (2 * b)) / xs
    return torch.where(small, d_s, d_c)


# --------------------------------------------------------------------------------------------
# SO(3)
# --------------------------------------------------------------------------------------------


def hat(v: torch.Tensor) -> torch.Tensor:
    r"""Skew-symmetric matrix :math:`[v]_\times` with :math:`[v]_\times u = v \times u`.

    Args:
        v: vectors ``(..., 3)``.

    Returns:
        ``(..., 3, 3)`` matrices ``[[0, -z, y], [z, 0, -x], [-y, x, 0]]``.

    Example:
        >>> hat(torch.tensor([1.0, 2.0, 3.0]))
        tensor([[ 0., -3.,  2.],
                [ 3.,  0., -1.],
                [-2.,  1.,  0.]])
    """
    check_tensor(v, "v", ("...", 3))
    x, y, z = v.unbind(-1)
    o = torch.zeros_like(x)
    return torch.stack((o, -z, y, z, o, -x, -y, x, o), dim=-1).reshape(v.shape + (3,))


def _so3_exp(omega: torch.Tensor, a: torch.Tensor, b: torch.Tensor, theta2: torch.Tensor):
    # R = I + A K + B K^2 with K^2 = w w^T - theta^2 I, i.e. R = cos(t) I + A K + B w w^T;
    # cos t = 1 - B theta^2 stays exact at tiny angles (no cos of a substituted angle).
    cos_t = 1 - b * theta2
    bw = b[..., None] * omega
    R = bw[..., :, None] * omega[..., None, :]
    aw = a[..., None] * omega
    ax, ay, az = aw.unbind(-1)
    c = cos_t
    R = R + torch.stack((c, -az, ay, az, c, -ax, -ay, ax, c), dim=-1).reshape(omega.shape + (3,))
    return R


def so3_exp(omega: torch.Tensor) -> torch.Tensor:
    r"""Rotation matrix of an axis-angle vector (Rodrigues' formula).

    .. math:: R = I + \frac{\sin\theta}{\theta} K + \frac{1-\cos\theta}{\theta^2} K^2,
              \quad K = [\omega]_\times,\ \theta = \|\omega\|.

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
    theta2 = (omega * omega).sum(-1)
    a, b = _abc(theta2, need_c=False)
    return _so3_exp(omega, a, b, theta2)


def _log_switch(dtype: torch.dtype) -> float:
    # sin^2(theta) below which theta/sin(theta) is the asin series (4 terms after 1; truncation
    # ~0.022 y**5): 2e-9 at 0.05 (float32), 2e-17 at 1e-3 (float64). Above it the closed form's
    # gradient cancellation (~eps / y) is below 3e-6 and 2e-13 respectively.
    return 1e-3 if dtype == torch.float64 else 0.05


def so3_log(R: torch.Tensor) -> torch.Tensor:
    r"""Axis-angle vector of a rotation matrix, principal range :math:`\|\omega\| \in [0, \pi]`.

    With :math:`c = (\operatorname{tr} R - 1)/2 = \cos\theta` and the skew part
    :math:`s = \operatorname{vee}(R - R^\top)/2 = \sin\theta\, n`:

    * generic angles: :math:`\theta = \operatorname{atan2}(\|s\|, c)`,
      :math:`\omega = \theta/\|s\| \cdot s` (never ``acos``, whose derivative is infinite at
      :math:`\pm 1`);
    * small angles (:math:`\|s\|^2` below a dtype-dependent switch, :math:`c > 0`):
      :math:`\theta/\sin\theta` as the series of :math:`\arcsin(y)/y` in :math:`\|s\|^2`;
    * near and at :math:`\pi` (:math:`c < -1/2`): the axis is the normalised column of the
      symmetric part :math:`(R + R^\top)/2 - cI = (1-c)\, n n^\top` with the largest diagonal
      entry (pytorch3d / Sophus), its sign chosen so that :math:`n \cdot s \ge 0`, and
      :math:`\theta = \operatorname{atan2}(n \cdot s, c)`. At exactly :math:`\pi` both
      :math:`\pm\pi n` are valid logarithms; one of them is returned.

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
    diag = R.diagonal(dim1=-2, dim2=-1)
    c = 0.5 * (diag.sum(-1) - 1)
    s = 0.5 * torch.stack(
        (R[..., 2, 1] - R[..., 1, 2], R[..., 0, 2] - R[..., 2, 0], R[..., 1, 0] - R[..., 0, 1]),
        dim=-1,
    )
    y = (s * s).sum(-1)  # sin^2(theta)
    near_pi = c < -0.5
    small = (y < _log_switch(R.dtype)) & (c > 0)
    generic = ~(small | near_pi)

    # Small and generic angles: omega = theta / sin(theta) * s.
    f_s = 1 + y * (1 / 6 + y * (3 / 40 + y * (5 / 112 + y * 35 / 1152)))
    # sqrt and the division see 1 wherever this branch is not selected (double-where).
    ys = torch.where(generic, y, torch.ones_like(y))
    r = ys.sqrt()
    f_c = torch.atan2(r, c) / r
    omega = torch.where(small, f_s, f_c)[..., None] * s

    # Near pi: axis from the symmetric part. B' = (R + R^T)/2 - c I = (1 - c) n n^T; its row k
    # with the largest diagonal has norm (1 - c)|n_k| >= (1 - c)/sqrt(3) >= 0.86 here.
    sym = 0.5 * (R + R.transpose(-1, -2)) - c[..., None, None] * torch.eye(
        3, dtype=R.dtype, device=R.device
    )
    k = (diag - c[..., None]).argmax(dim=-1)
    row = torch.take_along_dim(sym, k[..., None, None], dim=-2).squeeze(-2)
    # Outside this branch the row may vanish (identity): normalise a substituted (1, 1, 1).
    row = torch.where(near_pi[..., None], row, torch.ones_like(row))
    n = row / (row * row).sum(-1, keepdim=True).sqrt()
    d = (n * s).sum(-1)
    flip = d < 0
    n = torch.where(flip[..., None], -n, n)
    d = torch.where(flip, -d, d)  # = sin(theta) >= 0, exactly 0 at pi
    # atan2 at (0, -1) has a finite gradient; (d, c) is made (0, -1) outside the branch, where
    # (0, 0) could otherwise occur.
    c_pi = torch.where(near_pi, c, -torch.ones_like(c))
    omega_pi = torch.atan2(d, c_pi)[..., None] * n
    return torch.where(near_pi[..., None], omega_pi, omega)
