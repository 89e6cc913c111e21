"""Input checks shared by every module.

Every public function validates its tensors here so that a wrong shape, dtype, device or a
non-finite value raises one kind of message everywhere::

    ValueError: K: expected shape (..., 3, 3), got (4, 3)

The argument's name always comes first, then what was expected, then what was received.
Checks are cheap (shape and dtype comparisons); the finiteness check is optional because it
needs a device-to-host synchronisation, and hot paths call it only with ``finite=False``.
"""

from __future__ import annotations

import functools
from collections.abc import Callable, Sequence
from typing import Any, TypeVar

import numpy as np
import torch

__all__ = [
    "check_tensor",
    "check_same",
    "check_floating",
    "check_choice",
    "check_positive",
    "check_mask",
    "flatten_batch",
    "check_intrinsics",
    "HALF_DTYPES",
    "compute_dtype",
    "in_compute_dtype",
    "as_float64",
]

#: Dtypes whose small matrix algebra (``linalg.inv`` of a 3×3 ``K``) torch does not support;
#: functions that need it compute in float32 and return the input's dtype.
HALF_DTYPES = (torch.float16, torch.bfloat16)

# A shape spec is a sequence of ints (exact size), None (any size), or strings (named sizes that
# must agree across one call, e.g. "B", "H", "W"). A leading "..." admits any leading batch dims.
ShapeSpec = Sequence[int | str | None]


def _format_spec(spec: ShapeSpec) -> str:
    parts = []
    for s in spec:
        parts.append("any" if s is None else str(s))
    return "(" + ", ".join(parts) + (",)" if len(parts) == 1 else ")")


def check_floating(x: torch.Tensor, name: str) -> None:
    """Raise ``TypeError`` unless ``x`` is a floating-point tensor."""
    if not isinstance(x, torch.Tensor):
        raise TypeError(f"{name}: expected a torch.Tensor, got {type(x).__name__}")
    if not x.is_floating_point():
        raise TypeError(f"{name}: expected a floating-point tensor, got dtype {x.dtype}")


def check_tensor(
    x: object,
    name: str,
    shape: ShapeSpec | None = None,
    *,
    floating: bool = True,
    dtype: torch.dtype | None = None,
    like: torch.Tensor | None = None,
    finite: bool = False,
    sizes: dict[str, int] | None = None,
) -> torch.Tensor:
    """Validate one tensor argument and return it unchanged.

    Args:
        x: the argument.
        name: the argument's name, used first in every message.
        shape: expected shape; ``"..."`` as the first entry admits any leading dims, ``None``
            admits any size, a string names a size that must agree across calls sharing ``sizes``.
        floating: require a floating-point dtype.
        dtype: require exactly this dtype.
        like: require the same dtype and device as this tensor.
        finite: require all values finite (forces a host sync; off by default).
        sizes: a dict filled with the named sizes seen so far (shared across one call's checks).

    Raises:
        TypeError: not a tensor, or wrong dtype.
        ValueError: wrong shape, device or non-finite values.
    """
    if not isinstance(x, torch.Tensor):
        raise TypeError(f"{name}: expected a torch.Tensor, got {type(x).__name__}")
    if floating and not x.is_floating_point():
        raise TypeError(f"{name}: expected a floating-point tensor, got dtype {x.dtype}")
    if dtype is not None and x.dtype != dtype:
        raise TypeError(f"{name}: expected dtype {dtype}, got {x.dtype}")
    if like is not None:
        if floating and like.is_floating_point() and x.dtype != like.dtype:
            raise TypeError(
                f"{name}: expected dtype {like.dtype} (as the other inputs), got {x.dtype}"
            )
        if x.device != like.device:
            raise ValueError(
                f"{name}: expected device {like.device} (as the other inputs), got {x.device}"
            )
    if shape is not None:
        spec = list(shape)
        batch = bool(spec) and spec[0] == "..."
        if batch:
            spec = spec[1:]
        got = tuple(x.shape)
        ok = len(got) >= len(spec) if batch else len(got) == len(spec)
        if ok:
            tail = got[len(got) - len(spec) :] if spec else ()
            for want, have in zip(spec, tail, strict=True):
                if want is None:
                    continue
                if isinstance(want, str):
                    if sizes is not None:
                        if want in sizes and sizes[want] != have:
                            ok = False
                            break
                        sizes.setdefault(want, have)
                    continue
                if want != have:
                    ok = False
                    break
        if not ok:
            shown = ("...",) * batch + tuple(spec)
            hint = ""
            if sizes:
                hint = " with " + ", ".join(f"{k}={v}" for k, v in sizes.items())
            raise ValueError(f"{name}: expected shape {_format_spec(shown)}{hint}, got {got}")
    if finite and x.is_floating_point() and not bool(torch.isfinite(x).all()):
        raise ValueError(f"{name}: expected finite values, got NaN or Inf")
    return x


def check_same(a: torch.Tensor, a_name: str, b: torch.Tensor, b_name: str) -> None:
    """Raise unless ``a`` and ``b`` share dtype and device (the messages name both)."""
    if a.dtype != b.dtype:
        raise TypeError(f"{b_name}: expected dtype {a.dtype} (as {a_name}), got {b.dtype}")
    if a.device != b.device:
        raise ValueError(f"{b_name}: expected device {a.device} (as {a_name}), got {b.device}")


def check_choice(value: object, name: str, choices: Sequence[object]) -> None:
    """Raise ``ValueError`` unless ``value`` is one of ``choices``."""
    if value not in choices:
        options = ", ".join(repr(c) for c in choices)
        raise ValueError(f"{name}: expected one of {options}, got {value!r}")


def check_positive(value: float, name: str, *, strict: bool = True) -> None:
    """Raise ``ValueError`` unless the Python number ``value`` is (strictly) positive."""
    if not isinstance(value, int | float) or isinstance(value, bool):
        raise TypeError(f"{name}: expected a number, got {type(value).__name__}")
    if (strict and not value > 0) or (not strict and not value >= 0):
        kind = "positive" if strict else "non-negative"
        raise ValueError(f"{name}: expected a {kind} value, got {value}")


def check_mask(
    mask: object, name: str, like: torch.Tensor, sizes: dict[str, int], channels: int = 1
) -> torch.Tensor:
    """Validate a ``bool`` or ``{0, 1}`` float mask of shape ``(B, 1, H, W)`` (or ``(B, C, H, W)``).

    Returns it as a tensor of ``like``'s dtype (weights). Values are not inspected (that would
    need a host sync).
    """
    check_tensor(mask, name, floating=False)
    assert isinstance(mask, torch.Tensor)
    if mask.dtype != torch.bool and not mask.is_floating_point():
        raise TypeError(f"{name}: expected a bool or floating-point mask, got dtype {mask.dtype}")
    if mask.dim() != 4 or mask.shape[1] not in (1, channels):
        want = "(B, 1, H, W)" if channels == 1 else f"(B, 1 or {channels}, H, W)"
        raise ValueError(f"{name}: expected shape {want}, got {tuple(mask.shape)}")
    check_tensor(mask, name, ("B", None, "H", "W"), floating=False, sizes=sizes)
    if mask.device != like.device:
        raise ValueError(
            f"{name}: expected device {like.device} (as the other inputs), got {mask.device}"
        )
    return mask.to(like.dtype)


def flatten_batch(x: torch.Tensor, event_dims: int) -> tuple[torch.Tensor, torch.Size]:
    """Flatten all leading dims of ``x`` into one, keeping the last ``event_dims`` dims.

    Returns the ``(N, *event)`` tensor and the batch shape to restore with
    ``y.reshape(batch_shape + y.shape[1:])``.
    """
    batch_shape = x.shape[: x.dim() - event_dims]
    return x.reshape((-1,) + tuple(x.shape[x.dim() - event_dims :])), batch_shape


def compute_dtype(dtype: torch.dtype) -> torch.dtype:
    """The dtype a computation runs in: float32 for float16/bfloat16, else ``dtype`` itself."""
    return torch.float32 if dtype in HALF_DTYPES else dtype


_F = TypeVar("_F", bound=Callable[..., torch.Tensor])


def in_compute_dtype(fn: _F) -> _F:
    """``fn`` run in the `compute_dtype` of its tensor arguments when they all share one dtype,
    its result cast back to that dtype (values and gradients). Tensors of different dtypes go
    through unchanged, to ``fn``'s own checks (which name the argument)."""

    @functools.wraps(fn)
    def wrapper(*args: Any, **kwargs: Any) -> torch.Tensor:
        dtypes = {a.dtype for a in (*args, *kwargs.values()) if isinstance(a, torch.Tensor)}
        if len(dtypes) != 1:
            return fn(*args, **kwargs)
        dtype = dtypes.pop()
        run = compute_dtype(dtype)
        if run == dtype:
            return fn(*args, **kwargs)

        def up(a: Any) -> Any:
            return a.to(run) if isinstance(a, torch.Tensor) else a

        return fn(*map(up, args), **{k: up(v) for k, v in kwargs.items()}).to(dtype)

    return wrapper  # type: ignore[return-value]


def check_intrinsics(K: torch.Tensor, name: str) -> None:
    """Raise ``ValueError`` for non-finite, non-positive or singular intrinsics ``(..., 3, 3)``.

    The check reads values, which on an accelerator is a device-to-host synchronisation that
    would stall every call in a training step, so it runs only where it is free: for a CPU
    ``K`` outside ``torch.compile``. Elsewhere a bad ``K`` is the caller's to avoid; it then
    gives non-finite points, an all-invalid warp and a non-finite epipolar loss (see the
    Conventions page).
    """
    # Under torch.compile a value-dependent branch would break the graph: skip it there too.
    if K.device.type != "cpu" or K.numel() == 0 or torch.compiler.is_compiling():
        return
    k = K.detach().to(torch.float64).reshape(-1, 3, 3)
    fx, fy = k[:, 0, 0], k[:, 1, 1]
    # One combined test (one host read) on the common path; the messages are built only on
    # failure. det(K) = 0 catches exactly singular matrices (a pinhole K has det = fx·fy).
    finite = torch.isfinite(k).flatten(1).all(dim=1)
    det = torch.linalg.det(torch.where(finite[:, None, None], k, torch.eye(3, dtype=k.dtype)))
    if bool((finite & (fx > 0) & (fy > 0) & (det != 0)).all()):
        return
    if not bool(finite.all()):
        raise ValueError(f"{name}: expected finite intrinsics, got NaN or Inf")
    if not bool(((fx > 0) & (fy > 0)).all()):
        bad = int(torch.nonzero(~((fx > 0) & (fy > 0)))[0, 0])
        raise ValueError(
            f"{name}: expected positive focal lengths K[0, 0], K[1, 1], got "
            f"{fx[bad].item():g}, {fy[bad].item():g}"
        )
    raise ValueError(f"{name}: expected invertible intrinsics, got a singular matrix (det = 0)")


def as_float64(x: Any, name: str) -> torch.Tensor:
    """A NumPy array, torch tensor or nested sequence of reals as a float64 tensor.

    The metrics compute in float64 whatever they are given (a tensor stays on its device and
    leaves the graph). Complex and boolean tensors are refused rather than silently cast: a mask
    passed where depths belong is a mistake.

    Raises:
        TypeError: ``x`` is a complex or boolean tensor, or not convertible (message names it).
    """
    if isinstance(x, torch.Tensor):
        if x.is_complex() or x.dtype == torch.bool:
            raise TypeError(f"{name}: expected a real-valued array, got dtype {x.dtype}")
        return x.detach().to(torch.float64)
    try:
        return torch.from_numpy(np.asarray(x, dtype=np.float64))
    except (TypeError, ValueError) as err:
        raise TypeError(
            f"{name}: expected a NumPy array or torch tensor, got {type(x).__name__}"
        ) from err
