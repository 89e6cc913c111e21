"""Benchmark: forward+backward of the photometric error (L1 + SSIM) against other box filters.

* ``geomloss``: `geomloss.photometric.photometric_error` (separable box sums, one per moment;
  the target's moments carry no gradient);
* ``stacked conv``: the same SSIM with the five moments ``[x, y, x², y², xy]`` stacked and
  filtered by one depthwise 3×3 convolution (geomloss's previous implementation);
* ``monodepth2``: monodepth2's ``SSIM`` layer (reflection pad, five ``AvgPool2d(3, 1)`` calls)
  with the same L1 mix.

B = 4, 3×128×416, float32, reflect padding, gradient with respect to the synthesized image only
(the target is a fixed frame, as in training). Interleaved in one process; medians and 10th
percentiles.

Run: ``python benchmarks/bench_photometric.py [repeats] [--threads N] [--clock wall|cpu]``;
writes its section of ``benchmarks/RESULTS.md``.
"""

from __future__ import annotations

import argparse
import sys
from collections.abc import Callable
from pathlib import Path

import torch
import torch.nn.functional as F

sys.path.insert(0, str(Path(__file__).resolve().parent))
import _results as R  # noqa: E402

from geomloss.photometric import C1, C2, photometric_error  # noqa: E402

B, C, H, W = 4, 3, 128, 416
ALPHA = 0.15


def _ssim_terms(
    mu_x: torch.Tensor, mu_y: torch.Tensor, e_xx: torch.Tensor, e_yy: torch.Tensor,
    e_xy: torch.Tensor,
) -> torch.Tensor:  # fmt: skip
    mu_xx, mu_yy, mu_xy = mu_x * mu_x, mu_y * mu_y, mu_x * mu_y
    num = (2 * mu_xy + C1) * (2 * (e_xy - mu_xy) + C2)
    den = (mu_xx + mu_yy + C1) * ((e_xx - mu_xx) + (e_yy - mu_yy) + C2)
    return num / den


def _mix(target: torch.Tensor, synthesized: torch.Tensor, s: torch.Tensor) -> torch.Tensor:
    l1 = (synthesized - target).abs().mean(1, keepdim=True)
    dssim = ((1 - s) / 2).clamp(0, 1).mean(1, keepdim=True)
    return ALPHA * l1 + (1 - ALPHA) * dssim


def stacked_conv_error(target: torch.Tensor, synthesized: torch.Tensor) -> torch.Tensor:
    c = target.shape[1]
    xy = F.pad(torch.cat([target, synthesized], 1), (1, 1, 1, 1), mode="reflect")
    moments = torch.cat([xy, xy * xy, xy[:, :c] * xy[:, c:]], 1)
    box = torch.full((5 * c, 1, 3, 3), 1 / 9, dtype=target.dtype, device=target.device)
    stats = F.conv2d(moments, box, groups=5 * c).split(c, 1)
    return _mix(target, synthesized, _ssim_terms(*stats))


_POOL = torch.nn.AvgPool2d(3, 1)
_PAD = torch.nn.ReflectionPad2d(1)


def monodepth2_error(target: torch.Tensor, synthesized: torch.Tensor) -> torch.Tensor:
    x, y = _PAD(target), _PAD(synthesized)
    mu_x, mu_y = _POOL(x), _POOL(y)
    sigma_x = _POOL(x * x) - mu_x**2
    sigma_y = _POOL(y * y) - mu_y**2
    sigma_xy = _POOL(x * y) - mu_x * mu_y
    num = (2 * mu_x * mu_y + C1) * (2 * sigma_xy + C2)
    den = (mu_x**2 + mu_y**2 + C1) * (sigma_x + sigma_y + C2)
    return _mix(target, synthesized, num / den)


def run(repeats: int, clock: str = "wall") -> dict[str, list[float]]:
    """Seconds per forward+backward of each implementation, interleaved."""
    g = torch.Generator().manual_seed(0)
    target = torch.rand(B, C, H, W, generator=g)
    synthesized = torch.rand(B, C, H, W, generator=g)
    reference = photometric_error(target, synthesized)
    cases: dict[str, Callable[[torch.Tensor, torch.Tensor], torch.Tensor]] = {
        "geomloss photometric_error": photometric_error,
        "stacked depthwise conv": stacked_conv_error,
        "monodepth2 (5 AvgPool2d)": monodepth2_error,
    }
    for name, fn in cases.items():  # all three compute the same map
        err = (fn(target, synthesized) - reference).abs().max().item()
        assert err < 1e-5, f"{name} differs from photometric_error by {err}"

    def step(fn: Callable[[torch.Tensor, torch.Tensor], torch.Tensor]) -> Callable[[], None]:
        return lambda: fn(target, synthesized.detach().requires_grad_()).mean().backward()

    return R.time_interleaved({name: step(fn) for name, fn in cases.items()}, repeats,
                              warmup=2, clock=clock)


def main(argv: list[str] | None = None) -> None:
    parser = argparse.ArgumentParser(description=__doc__.split("\n\n")[0])
    parser.add_argument("repeats", nargs="?", type=int, default=50)
    R.add_common_arguments(parser)
    args = parser.parse_args(argv)
    torch.set_num_threads(args.threads)
    say = R.Report()
    say(f"photometric error (L1 + SSIM, reflect), forward+backward, B={B}, {C}x{H}x{W} float32, "
        f"cpu, {torch.get_num_threads()} threads, {args.repeats} interleaved repeats, "
        f"{args.clock} clock")
    times = run(args.repeats, clock=args.clock)
    med = {k: R.median_ms(v) for k, v in times.items()}
    p10 = {k: R.p10_ms(v) for k, v in times.items()}
    say()
    say("| case | median ms | p10 ms | geomloss / this (median) | geomloss / this (p10) |")
    say("|---|---|---|---|---|")
    ours = "geomloss photometric_error"
    for name in med:
        say(f"| {name} | {med[name]:.2f} | {p10[name]:.2f} | {med[ours] / med[name]:.2f}× | "
            f"{p10[ours] / p10[name]:.2f}× |")
    R.write_section("bench_photometric", "Photometric error (`bench_photometric.py`)",
                    say.text(), path=args.results)


if __name__ == "__main__":
    main()
