"""The shared input checks produce messages that name the argument, expectation and input."""

from __future__ import annotations

import numpy as np
import pytest
import torch

from geomloss._checks import (
    as_float64,
    check_choice,
    check_floating,
    check_intrinsics,
    check_mask,
    check_positive,
    check_same,
    check_tensor,
    compute_dtype,
    flatten_batch,
    in_compute_dtype,
)


def test_shape_message_names_argument_expected_and_received() -> None:
    with pytest.raises(ValueError, match=r"K: expected shape \(\.\.\., 3, 3\), got \(4, 3\)"):
        check_tensor(torch.zeros(4, 3), "K", ("...", 3, 3))


def test_batch_dims_accepted_and_exact_rank_enforced() -> None:
    check_tensor(torch.zeros(2, 5, 3, 3), "K", ("...", 3, 3))
    check_tensor(torch.zeros(3, 3), "K", ("...", 3, 3))
    with pytest.raises(ValueError, match="depth: expected shape"):
        check_tensor(torch.zeros(2, 1, 4), "depth", ("B", 1, "H", "W"))


def test_named_sizes_must_agree() -> None:
    sizes: dict[str, int] = {}
    check_tensor(torch.zeros(2, 3, 4, 5), "image", ("B", 3, "H", "W"), sizes=sizes)
    with pytest.raises(ValueError, match=r"depth: expected shape \(B, 1, H, W\) with B=2, H=4, W=5"):
        check_tensor(torch.zeros(2, 1, 4, 6), "depth", ("B", 1, "H", "W"), sizes=sizes)


def test_dtype_and_device_errors() -> None:
    with pytest.raises(TypeError, match="depth: expected a floating-point tensor, got dtype torch.int64"):
        check_tensor(torch.zeros(2, dtype=torch.long), "depth")
    with pytest.raises(TypeError, match="depth: expected a torch.Tensor, got list"):
        check_tensor([1.0], "depth")
    a = torch.zeros(2, dtype=torch.float64)
    with pytest.raises(TypeError, match=r"K: expected dtype torch.float64 \(as the other inputs\)"):
        check_tensor(torch.zeros(2), "K", like=a)
    with pytest.raises(TypeError, match=r"b: expected dtype torch.float64 \(as a\)"):
        check_same(a, "a", torch.zeros(2), "b")


def test_finite_check() -> None:
    with pytest.raises(ValueError, match="depth: expected finite values"):
        check_tensor(torch.tensor([1.0, float("nan")]), "depth", finite=True)
    check_tensor(torch.tensor([1.0, float("nan")]), "depth")  # off by default (no host sync)


def test_choice_and_positive() -> None:
    with pytest.raises(ValueError, match="padding: expected one of 'zeros', 'border', got 'mirror'"):
        check_choice("mirror", "padding", ("zeros", "border"))
    with pytest.raises(ValueError, match="alpha: expected a positive value, got 0"):
        check_positive(0, "alpha")
    with pytest.raises(TypeError, match="alpha: expected a number"):
        check_positive("1", "alpha")  # type: ignore[arg-type]
    check_positive(0.0, "eps", strict=False)


def test_flatten_batch_round_trip() -> None:
    x = torch.randn(2, 3, 4, 4)
    flat, batch = flatten_batch(x, 2)
    assert flat.shape == (6, 4, 4) and batch == (2, 3)
    assert torch.equal(flat.reshape(batch + flat.shape[1:]), x)


def test_check_mask_accepts_bool_and_float_and_names_the_argument() -> None:
    from geomloss._checks import check_mask

    like = torch.zeros(2, 3, 4, 5, dtype=torch.float64)
    w = check_mask(torch.ones(2, 1, 4, 5, dtype=torch.bool), "valid", like, {})
    assert w.dtype == torch.float64
    check_mask(torch.ones(2, 3, 4, 5), "mask", like, {}, channels=3)
    with pytest.raises(TypeError, match="valid: expected a bool or floating-point mask"):
        check_mask(torch.ones(2, 1, 4, 5, dtype=torch.long), "valid", like, {})
    with pytest.raises(ValueError, match=r"valid: expected shape \(B, 1, H, W\), got \(2, 3, 4, 5\)"):
        check_mask(torch.ones(2, 3, 4, 5, dtype=torch.bool), "valid", like, {})
    sizes = {"B": 2, "H": 4, "W": 5}
    with pytest.raises(ValueError, match="valid: expected shape"):
        check_mask(torch.ones(2, 1, 4, 6, dtype=torch.bool), "valid", like, sizes)


def test_as_float64_converts_reals_and_refuses_complex_and_bool() -> None:
    t = torch.tensor([1, 2], dtype=torch.int16, requires_grad=False)
    assert as_float64(t, "x").dtype == torch.float64
    a = as_float64(np.array([0.5, 1.5], np.float32), "x")
    assert a.dtype == torch.float64 and a.tolist() == [0.5, 1.5]
    assert as_float64([[1, 2]], "x").shape == (1, 2)
    g = torch.ones(2, requires_grad=True)
    assert not as_float64(g, "x").requires_grad   # the metrics leave the graph
    with pytest.raises(TypeError, match=r"gt: expected a real-valued array, got dtype torch.bool"):
        as_float64(torch.ones(2, dtype=torch.bool), "gt")
    with pytest.raises(TypeError, match=r"pred: expected a real-valued array.*complex64"):
        as_float64(torch.ones(2, dtype=torch.complex64), "pred")
    with pytest.raises(TypeError, match=r"x: expected a NumPy array or torch tensor, got dict"):
        as_float64({"a": 1}, "x")


# The tests below pin each check's accept / refuse border and message (issue 11 item 8: the
# mutation run of geomloss/_checks.py against this file). Another device than the CPU is
# stood in for by "meta" tensors (no data, a device of their own).
META = torch.device("meta")


def test_shape_spec_formatting_in_messages() -> None:
    # one entry keeps the tuple comma, None is "any", and no sizes seen gives no "with" hint
    with pytest.raises(ValueError, match=r"^t: expected shape \(3,\), got \(2,\)$"):
        check_tensor(torch.zeros(2), "t", (3,))
    with pytest.raises(ValueError, match=r"^x: expected shape \(any, 4\), got \(2, 3\)$"):
        check_tensor(torch.zeros(2, 3), "x", (None, 4))
    with pytest.raises(ValueError, match=r"^x: expected shape \(4, B\), got \(2, 3\)$"):
        check_tensor(torch.zeros(2, 3), "x", (4, "B"), sizes={})
    with pytest.raises(ValueError, match=r"^x: expected shape \(\.\.\., 3\), got \(\)$"):
        check_tensor(torch.zeros(()), "x", ("...", 3))


def test_shape_rank_batch_and_named_sizes() -> None:
    check_tensor(torch.zeros(()), "x", ())  # a scalar against an empty spec
    check_tensor(torch.zeros(2, 3), "x", ("...",))  # any rank
    check_tensor(torch.zeros(4, 2, 3), "x", ("...", None, 3))
    with pytest.raises(ValueError, match="x: expected shape"):
        check_tensor(torch.zeros(2, 3, 1), "x", (2, 3))  # one dim too many
    with pytest.raises(ValueError, match="x: expected shape"):
        check_tensor(torch.zeros(2, 4), "x", ("...", 3))
    # a name agrees with itself within one call, and is recorded for the next
    sizes: dict[str, int] = {}
    check_tensor(torch.zeros(3, 3), "x", ("N", "N"), sizes=sizes)
    assert sizes == {"N": 3}
    with pytest.raises(ValueError, match=r"y: expected shape \(N, N\) with N=2, got \(2, 3\)"):
        check_tensor(torch.zeros(2, 3), "y", ("N", "N"), sizes={})
    # without a sizes dict the names are not compared
    check_tensor(torch.zeros(2, 3), "x", ("N", "N"))
    # the first named size that disagrees is reported with every size seen before it
    sizes = {"B": 2}
    with pytest.raises(ValueError, match=r"with B=2, got \(3, 5\)"):
        check_tensor(torch.zeros(3, 5), "x", ("B", "W"), sizes=sizes)
    assert sizes == {"B": 2}


def test_floating_dtype_and_like_checks() -> None:
    check_floating(torch.zeros(1, dtype=torch.float16), "x")
    with pytest.raises(TypeError, match="x: expected a torch.Tensor, got float"):
        check_floating(1.0, "x")  # type: ignore[arg-type]
    with pytest.raises(TypeError, match="x: expected a floating-point tensor, got dtype torch.int32"):
        check_floating(torch.zeros(1, dtype=torch.int32), "x")
    b = torch.zeros(2, dtype=torch.bool)
    assert check_tensor(b, "valid", (2,), floating=False, dtype=torch.bool) is b
    with pytest.raises(TypeError, match="valid: expected dtype torch.bool, got torch.float32"):
        check_tensor(torch.zeros(2), "valid", floating=False, dtype=torch.bool)
    f64 = torch.zeros(2, dtype=torch.float64)
    check_tensor(torch.zeros(2, dtype=torch.float64), "x", like=f64)
    # like= compares floating dtypes only for floating checks of a floating reference
    check_tensor(b, "valid", floating=False, like=f64)
    check_tensor(torch.zeros(2), "x", like=torch.zeros(2, dtype=torch.int64))
    with pytest.raises(ValueError, match=r"x: expected device cpu \(as the other inputs\), got meta"):
        check_tensor(torch.zeros(2, dtype=torch.float64, device=META), "x", like=f64)
    with pytest.raises(ValueError, match=r"valid: expected device cpu \(as the other inputs\)"):
        check_tensor(b.to(META), "valid", floating=False, like=f64)


def test_finite_check_only_reads_floating_values() -> None:
    check_tensor(torch.tensor([1, 2]), "n", floating=False, finite=True)
    check_tensor(torch.tensor([1.0, -2.0]), "x", finite=True)
    with pytest.raises(ValueError, match="x: expected finite values"):
        check_tensor(torch.tensor([1.0, -float("inf")]), "x", finite=True)


def test_check_same_device_and_choice_accepts() -> None:
    a = torch.zeros(2)
    check_same(a, "a", torch.ones(3), "b")
    with pytest.raises(ValueError, match=r"^b: expected device cpu \(as a\), got meta$"):
        check_same(a, "a", torch.zeros(2, device=META), "b")
    check_choice("zeros", "padding", ("zeros", "border"))
    with pytest.raises(ValueError, match=r"^k: expected one of 1, 2, got 3$"):
        check_choice(3, "k", (1, 2))


def test_positive_borders() -> None:
    check_positive(1e-300, "alpha")
    check_positive(1, "alpha")
    with pytest.raises(ValueError, match="alpha: expected a positive value, got -1e-300"):
        check_positive(-1e-300, "alpha")
    check_positive(0, "eps", strict=False)
    with pytest.raises(ValueError, match="^eps: expected a non-negative value, got -0.5$"):
        check_positive(-0.5, "eps", strict=False)
    with pytest.raises(ValueError, match="alpha: expected a positive value, got nan"):
        check_positive(float("nan"), "alpha")
    with pytest.raises(ValueError, match="eps: expected a non-negative value, got nan"):
        check_positive(float("nan"), "eps", strict=False)
    with pytest.raises(TypeError, match="^alpha: expected a number, got bool$"):
        check_positive(True, "alpha")


def test_flatten_batch_event_dims_and_compute_dtype() -> None:
    x = torch.arange(24.0).reshape(2, 3, 4)
    flat, batch = flatten_batch(x, 0)
    assert flat.shape == (24,) and batch == (2, 3, 4)
    flat, batch = flatten_batch(x, 3)
    assert flat.shape == (1, 2, 3, 4) and batch == ()
    flat, batch = flatten_batch(torch.zeros(0, 5, 3, 3), 2)
    assert flat.shape == (0, 3, 3) and batch == (0, 5)
    assert compute_dtype(torch.float16) == compute_dtype(torch.bfloat16) == torch.float32
    assert compute_dtype(torch.float64) == torch.float64
    assert compute_dtype(torch.float32) == torch.float32


def test_check_mask_channels_rank_device_and_dtype() -> None:
    like = torch.zeros(2, 3, 4, 5)
    w = check_mask(torch.tensor([True, False]).view(2, 1, 1, 1).expand(2, 1, 4, 5), "m", like, {})
    assert w.dtype == torch.float32 and w[:, 0, 0, 0].tolist() == [1.0, 0.0]
    check_mask(torch.ones(2, 1, 4, 5), "m", like, {}, channels=3)  # 1 channel is always fine
    with pytest.raises(ValueError, match=r"^m: expected shape \(B, 1 or 3, H, W\), got \(2, 2, 4, 5\)$"):
        check_mask(torch.ones(2, 2, 4, 5), "m", like, {}, channels=3)
    with pytest.raises(ValueError, match=r"^m: expected shape \(B, 1, H, W\), got \(2, 4, 5\)$"):
        check_mask(torch.ones(2, 4, 5), "m", like, {})
    with pytest.raises(TypeError, match="m: expected a torch.Tensor"):
        check_mask([[True]], "m", like, {})
    with pytest.raises(ValueError, match=r"^m: expected device cpu \(as the other inputs\), got meta$"):
        check_mask(torch.ones(2, 1, 4, 5, device=META), "m", like, {})


def _K(fx: float = 10.0, fy: float = 12.0, skew: float = 0.0) -> list[list[float]]:
    return [[fx, skew, 4.0], [0.0, fy, 3.0], [0.0, 0.0, 1.0]]


def test_check_intrinsics_accepts_pinholes_and_refuses_bad_ones() -> None:
    check_intrinsics(torch.tensor(_K()), "K")
    check_intrinsics(torch.tensor([_K(1e-30, 1e-30), _K(5.0, 5.0, 2.0)], dtype=torch.float64), "K")
    check_intrinsics(torch.zeros(0, 3, 3), "K")  # nothing to read
    with pytest.raises(ValueError, match="^K_s: expected finite intrinsics, got NaN or Inf$"):
        check_intrinsics(torch.tensor([_K(), _K(float("nan"))]), "K_s")
    with pytest.raises(ValueError, match="K: expected finite intrinsics"):
        check_intrinsics(torch.tensor(_K(skew=float("inf"))), "K")
    # the first image with a non-positive focal length is named by its values
    bad = torch.tensor([[_K(), _K(10.0, 0.0)], [_K(-2.0, 3.0), _K()]])
    with pytest.raises(ValueError, match=r"positive focal lengths K\[0, 0\], K\[1, 1\], got 10, 0$"):
        check_intrinsics(bad, "K")
    with pytest.raises(ValueError, match=r"got -2, 3$"):
        check_intrinsics(torch.tensor(_K(-2.0, 3.0)), "K")
    with pytest.raises(ValueError, match=r"got 1, -1$"):
        check_intrinsics(torch.tensor(_K(1.0, -1.0)), "K")
    # a zero focal length is not positive: refused by name whether or not K is invertible
    # (kills fx > 0 -> >= in the one-read test, and fy > 0 -> >= in the focal-length test)
    with pytest.raises(ValueError, match=r"positive focal lengths K\[0, 0\], K\[1, 1\], got 10, 0$"):
        check_intrinsics(torch.tensor(_K(10.0, 0.0)), "K")
    zero_fx = torch.tensor([[0.0, 1.0, 0.0], [1.0, 1.0, 0.0], [0.0, 0.0, 1.0]])  # det = -1
    zero_fy = torch.tensor([[1.0, 0.0, 0.0], [0.0, 0.0, 1.0], [0.0, 1.0, 1.0]])  # det = -1
    for K, got in ((zero_fx, "0, 1"), (zero_fy, "1, 0")):
        with pytest.raises(ValueError, match=rf"positive focal lengths K\[0, 0\], K\[1, 1\], got {got}$"):
            check_intrinsics(K, "K")
    # the message names the first bad image, not the first with a focal length below 1
    small_then_bad = torch.tensor([_K(0.5, 0.5), _K(0.5, 0.8), _K(10.0, 0.0)])
    with pytest.raises(ValueError, match=r"got 10, 0$"):
        check_intrinsics(small_then_bad, "K")
    # positive focal lengths, singular matrix
    singular = torch.tensor([[1.0, 1.0, 0.0], [1.0, 1.0, 0.0], [0.0, 0.0, 1.0]])
    with pytest.raises(ValueError, match=r"^K: expected invertible intrinsics, got a singular matrix"):
        check_intrinsics(singular, "K")
    # off the CPU nothing is read (a host sync there): even a NaN K passes
    check_intrinsics(torch.full((3, 3), float("nan"), device=META), "K")


def test_check_intrinsics_reads_nothing_under_torch_compile(monkeypatch) -> None:
    # inside a compiled region a value-dependent branch would break the graph: nothing is read
    bad = torch.tensor([_K(-1.0, 1.0)])
    monkeypatch.setattr(torch.compiler, "is_compiling", lambda: True)
    check_intrinsics(bad, "K")
    check_intrinsics(torch.tensor(_K(float("nan"))), "K")
    monkeypatch.undo()
    with pytest.raises(ValueError, match="K: expected positive focal lengths"):
        check_intrinsics(bad, "K")


def test_in_compute_dtype_runs_half_in_float32_and_leaves_the_rest() -> None:
    seen = []

    @in_compute_dtype
    def f(a: torch.Tensor, b: torch.Tensor, scale: float = 1.0) -> torch.Tensor:
        seen.append((a.dtype, b.dtype))
        return a * b * scale

    x = torch.tensor([300.0, 2.0])
    for half in (torch.float16, torch.bfloat16):
        out = f(x.to(half), x.to(half), scale=0.5)  # 300² overflows float16
        assert out.dtype == half and seen[-1] == (torch.float32, torch.float32)
        assert torch.equal(out, (x * x * 0.5).to(half))
    for dtype in (torch.float32, torch.float64):
        f(x.to(dtype), x.to(dtype))
        assert seen[-1] == (dtype, dtype)
    f(x.half(), x)  # mixed dtypes reach fn unchanged (its own checks name the argument)
    assert seen[-1] == (torch.float16, torch.float32)
    f(x.half(), b=x.half())  # keyword tensors count too
    assert seen[-1] == (torch.float32, torch.float32)
