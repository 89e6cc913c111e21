"""Benchmark: forward+backward of the paper's full objective against the baseline objective and
against the depth network that produces its input.

* every row of the paper's ablation table (``geomloss.objective.ABLATIONS``), each adding one
  term to the previous row: ``baseline`` (photometric + SSIM + smoothness), ``epipolar``,
  ``reprojection``, ``depth_consistency``, ``multiview`` (every term, no composite mask: the
  first training stage, printed as ``full_no_mask``) and ``mask`` (every term and the composite
  mask, the paper's method, printed as ``full``); the increments show what each term costs;
* ``full_projected``: ``full`` with ``depth_variant="projected"`` (the consistency terms'
  exact depth comparison, the one the demo trains with);
* ``full_demo``: ``full_projected`` with the multi-view term's photometric part only
  (``multiview_depth_part=False``): the demo's full objective;
* ``multiview_term``: `geomloss.consistency.multiview_consistency_loss` alone (its two
  directions 1←3 and 3←1, each an inverse warp with photometric error, SSIM and depth error), to
  compare with the whole ``baseline``: it is the same amount of view synthesis;
* ``resnet18``: forward+backward of a ResNet-18 encoder–decoder depth network
  (``examples.kitti.models.DepthNet(18, num_scales=1)``) on the same three frames.

B = 4 snippets of 3 frames, 3×128×416, one scale, float32, 100 matches per pair; gradients with
respect to the depths and the pose vectors. All cases run interleaved in one process (the
machine's speed drifts by tens of per cent) and the medians of many runs are compared.

Every row is printed with its ratio to the baseline (the issue's target: the full method
≤ 2.1× the baseline, the floor set by the multi-view term's second view synthesis).

Run: ``python benchmarks/bench_objective.py [repeats] [--device cuda] [--no-network]``; writes
its section of ``benchmarks/RESULTS.md``.
"""

from __future__ import annotations

import argparse
import sys
from collections.abc import Callable
from dataclasses import replace
from pathlib import Path

import torch

sys.path.insert(0, str(Path(__file__).resolve().parent))
import _results as R  # noqa: E402

from geomloss.consistency import multiview_consistency_loss  # noqa: E402
from geomloss.objective import ABLATIONS, ObjectiveConfig, snippet_losses  # noqa: E402
from geomloss.se3 import pose_vec_to_matrix, triplet_pose  # noqa: E402

B, H, W, N = 4, 128, 416, 100
sys.path.insert(0, str(Path(__file__).resolve().parents[1]))  # for examples.kitti.models


def _inputs(device: torch.device) -> dict[str, torch.Tensor]:
    g = torch.Generator().manual_seed(0)
    images = torch.rand(B, 3, 3, H, W, generator=g)
    depths = 5 + 20 * torch.rand(B, 3, 1, H, W, generator=g)
    vec = 0.01 * torch.randn(B, 2, 6, generator=g)
    vec[..., 2] += 0.5
    K = torch.tensor([[0.58 * W, 0, (W - 1) / 2], [0, 1.92 * H, (H - 1) / 2], [0, 0, 1.0]])
    matches = torch.rand(B, 2, N, 4, generator=g) * torch.tensor([W - 1.0, H - 1.0] * 2)
    valid = torch.rand(B, 2, N, generator=g) > 0.2
    out = dict(images=images, depths=depths, vec=vec, K=K.expand(B, 3, 3), matches=matches,
               valid=valid)
    return {k: v.to(device) for k, v in out.items()}


def _objective_step(config: ObjectiveConfig, x: dict[str, torch.Tensor]) -> Callable[[], None]:
    def step() -> None:
        depths = x["depths"].detach().requires_grad_()
        vec = x["vec"].detach().requires_grad_()
        T = pose_vec_to_matrix(vec)
        terms = snippet_losses(config, x["images"], depths, T[:, 0], T[:, 1], x["K"],
                               x["matches"], x["valid"])
        terms["total"].backward()

    return step


def _multiview_step(x: dict[str, torch.Tensor]) -> Callable[[], None]:
    def step() -> None:
        depths = x["depths"].detach().requires_grad_()
        T = pose_vec_to_matrix(x["vec"].detach().requires_grad_())
        T_31 = triplet_pose(T[:, 0], T[:, 1])
        loss = multiview_consistency_loss(
            x["images"][:, 0], x["images"][:, 2], depths[:, 0], depths[:, 2], T_31, x["K"]
        )
        loss.backward()

    return step


def _network_step(x: dict[str, torch.Tensor], device: torch.device) -> Callable[[], None]:
    from examples.kitti.models import DepthNet

    net = DepthNet(18, num_scales=1).to(device)
    frames = x["images"].flatten(0, 1)

    def step() -> None:
        net.zero_grad(set_to_none=True)
        depth = net(frames)[0]
        depth.mean().backward()

    return step


_LABELS = {"multiview": "full_no_mask", "mask": "full"}


def run(
    repeats: int = 20, device: str = "cpu", network: bool = True, clock: str = "wall"
) -> dict[str, list[float]]:
    """Seconds per forward+backward of each case, interleaved."""
    dev = torch.device(device)
    x = _inputs(dev)
    cases = {_LABELS.get(row, row): _objective_step(ABLATIONS[row], x) for row in ABLATIONS}
    cases["full_projected"] = _objective_step(replace(ABLATIONS["mask"],
                                                      depth_variant="projected"), x)
    cases["full_demo"] = _objective_step(replace(ABLATIONS["mask"], depth_variant="projected",
                                                 multiview_depth_part=False), x)
    cases["multiview_term"] = _multiview_step(x)
    if network:
        cases["resnet18"] = _network_step(x, dev)
    sync = torch.cuda.synchronize if dev.type == "cuda" else (lambda: None)
    return R.time_interleaved(cases, repeats, warmup=2, sync=sync, clock=clock)


def main(argv: list[str] | None = None) -> None:
    parser = argparse.ArgumentParser(description=__doc__.split("\n\n")[0])
    parser.add_argument("repeats", nargs="?", type=int, default=20)
    parser.add_argument("--device", default="cpu")
    R.add_common_arguments(parser)
    parser.add_argument("--no-network", action="store_true", help="skip the ResNet-18 case")
    args = parser.parse_args(argv)
    torch.set_num_threads(args.threads)
    times = run(args.repeats, args.device, network=not args.no_network, clock=args.clock)
    med = {k: R.median_ms(v) for k, v in times.items()}
    p10 = {k: R.p10_ms(v) for k, v in times.items()}
    say = R.Report()
    say(f"objective forward+backward, B={B} x 3 frames, 3x{H}x{W}, 1 scale, {N} matches/pair, "
        f"{args.device}, {torch.get_num_threads()} threads, {args.repeats} interleaved repeats, "
        f"{args.clock} clock")
    say()
    say("| case | median ms | p10 ms | added by the row (median) | / baseline (median) "
        "| / baseline (p10) |")
    say("|---|---|---|---|---|---|")
    previous = None
    for name in med:
        row = name in {_LABELS.get(r, r) for r in ABLATIONS}
        step = f"{med[name] - previous:+.1f}" if row and previous is not None else ""
        say(f"| {name} | {med[name]:.1f} | {p10[name]:.1f} | {step} | "
            f"{med[name] / med['baseline']:.2f}× | {p10[name] / p10['baseline']:.2f}× |")
        previous = med[name] if row else previous
    r1 = med["full"] / med["baseline"]
    say()
    say(f"full / baseline = {r1:.2f}x (p10 {p10['full'] / p10['baseline']:.2f}x; target <= 2.1x: "
        f"{'OK' if r1 <= 2.1 else 'MISSED'})")
    if "resnet18" in med:
        r2 = med["full"] / med["resnet18"]
        say(f"full / resnet18 fwd+bwd = {r2:.2f}x (target <= 0.25x: "
            f"{'OK' if r2 <= 0.25 else 'MISSED'})")
    say(f"full_projected / baseline = {med['full_projected'] / med['baseline']:.2f}x "
        f"(p10 {p10['full_projected'] / p10['baseline']:.2f}x)")
    say(f"full_demo / baseline = {med['full_demo'] / med['baseline']:.2f}x "
        f"(p10 {p10['full_demo'] / p10['baseline']:.2f}x; the demo's full objective)")
    say(f"multiview term alone / baseline = {med['multiview_term'] / med['baseline']:.2f}x "
        "(full / baseline is at least about 1 + this)")
    R.write_section("bench_objective", "Objective (`bench_objective.py`)", say.text(),
                  device=args.device, path=args.results)


if __name__ == "__main__":
    main()
