"""Forward+backward timing of geomloss.se3.se3_exp / se3_log against kornia's Se3 (CPU, float32).

All cases run interleaved in one process (case A, case B, ..., then in reverse order), so
machine drift affects every case alike; the medians (and 10th percentiles) of many repeats are
compared. kornia is measured twice: on its native representation (quaternion + translation,
what ``Se3.exp`` returns and ``Se3(q, t).log()`` consumes) and on 4x4 matrices, the
representation geomloss works in (``Se3.exp(xi).matrix()`` and ``Se3.from_matrix(T).log()``).

Usage::

    python benchmarks/bench_se3.py [--repeats 200] [--n 65536] [--threads 1] [--clock cpu]

Writes its section of ``benchmarks/RESULTS.md``.
"""

from __future__ import annotations

import argparse
import sys
from collections.abc import Callable
from pathlib import Path

import torch

sys.path.insert(0, str(Path(__file__).resolve().parent))
import _results as R  # noqa: E402

from geomloss import se3  # noqa: E402

N_DEFAULT = 65536


def _cases(n: int) -> dict[str, tuple[str, Callable[[], None]]]:
    """Each case: (group, closure running one forward + backward)."""
    from kornia.geometry.liegroup import Se3
    from kornia.geometry.quaternion import Quaternion

    g = torch.Generator().manual_seed(0)
    xi = torch.randn(n, 6, generator=g)
    xi[:, 3:] *= 1.0
    xi.requires_grad_()
    T = se3.se3_exp(xi.detach()).requires_grad_()
    kse3 = Se3.exp(xi.detach())
    q = kse3.r.q.data.detach().clone().requires_grad_()
    t = kse3.t.detach().clone().requires_grad_()

    def ours_exp() -> None:
        xi.grad = None
        se3.se3_exp(xi).sum().backward()

    def kornia_exp() -> None:
        xi.grad = None
        s = Se3.exp(xi)
        (s.r.q.data.sum() + s.t.sum()).backward()

    def kornia_exp_matrix() -> None:
        xi.grad = None
        Se3.exp(xi).matrix().sum().backward()

    def ours_log() -> None:
        T.grad = None
        se3.se3_log(T).sum().backward()

    def kornia_log() -> None:
        q.grad = None
        t.grad = None
        Se3(Quaternion(q), t).log().sum().backward()

    def kornia_log_matrix() -> None:
        T.grad = None
        Se3.from_matrix(T).log().sum().backward()

    return {
        "geomloss se3_exp": ("exp", ours_exp),
        "kornia Se3.exp (quaternion, t)": ("exp", kornia_exp),
        "kornia Se3.exp(...).matrix()": ("exp", kornia_exp_matrix),
        "geomloss se3_log": ("log", ours_log),
        "kornia Se3(q, t).log()": ("log", kornia_log),
        "kornia Se3.from_matrix(T).log()": ("log", kornia_log_matrix),
    }


def run(repeats: int, n: int = N_DEFAULT, clock: str = "wall") -> list[dict]:
    """Forward+backward time of each case, interleaved, with the ratio to geomloss.

    Returns one dict per case: ``name``, ``group`` (``"exp"`` / ``"log"``), ``n``,
    ``median_ms``, ``p10_ms``, ``ratio`` (geomloss median / this case's median: the target is
    ``<= 0.5`` against the kornia rows, i.e. geomloss at least twice as fast), ``ratio_p10``
    (the same with the 10th percentiles), ``repeats``.
    """
    cases = _cases(n)
    times = R.time_interleaved({name: fn for name, (_, fn) in cases.items()}, repeats,
                               clock=clock)
    med = {name: R.median_ms(v) for name, v in times.items()}
    p10 = {name: R.p10_ms(v) for name, v in times.items()}
    ours = {"exp": "geomloss se3_exp", "log": "geomloss se3_log"}
    return [
        {
            "name": name,
            "group": group,
            "n": n,
            "median_ms": med[name],
            "p10_ms": p10[name],
            "ratio": med[ours[group]] / med[name],
            "ratio_p10": p10[ours[group]] / p10[name],
            "repeats": repeats,
        }
        for name, (group, _) in cases.items()
    ]


def main(argv: list[str] | None = None) -> None:
    parser = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    parser.add_argument("--repeats", type=int, default=200)
    parser.add_argument("--n", type=int, default=N_DEFAULT)
    R.add_common_arguments(parser)
    args = parser.parse_args(argv)
    torch.set_num_threads(args.threads)
    rows = run(args.repeats, args.n, clock=args.clock)
    say = R.Report()
    say(f"SE(3) maps, forward+backward, N={args.n}, float32, cpu, {torch.get_num_threads()} "
        f"threads, {args.repeats} interleaved repeats, {args.clock} clock")
    say()
    say("| case | median ms | p10 ms | geomloss / case (median) | geomloss / case (p10) |")
    say("|---|---|---|---|---|")
    for r in rows:
        say(f"| {r['name']} | {r['median_ms']:.2f} | {r['p10_ms']:.2f} | {r['ratio']:.2f}× | "
            f"{r['ratio_p10']:.2f}× |")
    say()
    say("target: geomloss / kornia <= 0.5 for se3_exp and se3_log (geomloss at least twice as "
        "fast)")
    R.write_section("bench_se3", "SE(3) maps (`bench_se3.py`)", say.text(), path=args.results)


if __name__ == "__main__":
    main()
