"""Forward+backward timing of geomloss.se3.se3_exp / se3_log against kornia's Se3 (CPU, float32).

All cases run interleaved in one process (case A, case B, ... then again), so machine drift
affects every case alike; the medians of many repeats are compared. kornia is measured twice:
on its native representation (quaternion + translation, what ``Se3.exp`` returns and
``Se3(q, t).log()`` consumes) and on 4x4 matrices, the representation geomloss works in
(``Se3.exp(xi).matrix()`` and ``Se3.from_matrix(T).log()``).

Usage::

    OMP_NUM_THREADS=1 python benchmarks/bench_se3.py [--repeats 200] [--n 65536]
"""

from __future__ import annotations

import argparse
import statistics
import time
from collections.abc import Callable

import torch

from geomloss import se3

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


def run(repeats: int, n: int = N_DEFAULT) -> list[dict]:
    """Median forward+backward time of each case, interleaved, with the ratio to geomloss.

    Returns one dict per case: ``name``, ``group`` (``"exp"`` / ``"log"``), ``n``,
    ``median_ms``, ``ratio`` (geomloss time / this case's time: the target is ``<= 0.5``
    against the kornia rows, i.e. geomloss at least twice as fast), ``repeats``.
    """
    cases = _cases(n)
    times: dict[str, list[float]] = {name: [] for name in cases}
    for _, fn in cases.values():  # warm-up (allocator, first-call dispatch)
        for _ in range(3):
            fn()
    for _ in range(repeats):
        for name, (_, fn) in cases.items():
            t0 = time.perf_counter()
            fn()
            times[name].append(time.perf_counter() - t0)
    med = {name: statistics.median(v) * 1e3 for name, v in times.items()}
    ours = {"exp": med["geomloss se3_exp"], "log": med["geomloss se3_log"]}
    return [
        {
            "name": name,
            "group": group,
            "n": n,
            "median_ms": med[name],
            "ratio": ours[group] / med[name],
            "repeats": repeats,
        }
        for name, (group, _) in cases.items()
    ]


def main() -> None:
    parser = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    parser.add_argument("--repeats", type=int, default=200)
    parser.add_argument("--n", type=int, default=N_DEFAULT)
    args = parser.parse_args()
    rows = run(args.repeats, args.n)
    print(
        f"forward+backward, N={args.n}, float32, CPU, {torch.get_num_threads()} thread(s), "
        f"median of {args.repeats} interleaved repeats"
    )
    print(f"{'case':36s} {'median ms':>10s} {'geomloss / case':>16s}")
    for r in rows:
        print(f"{r['name']:36s} {r['median_ms']:10.3f} {r['ratio']:16.3f}")
    print("target: geomloss / kornia <= 0.5 for se3_exp and se3_log")


if __name__ == "__main__":
    main()
