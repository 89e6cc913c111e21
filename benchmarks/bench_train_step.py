"""Training-step time of the full objective against the baseline, same networks, one process.

One step = forward of both networks on a batch of 3-view snippets, every loss term of the
configuration, backward and an Adam update. The two configurations (``ABLATIONS["baseline"]``
and ``ABLATIONS["mask"]``, the full objective with the composite mask) get their own copy of the
same initial networks and optimizer and are timed interleaved (alternating which goes first),
median of ``--repeats`` steps after ``--warmup`` untimed ones, because the machine's speed
drifts. The paper reports 0.35 s against 0.19 s per step (1.84x) on a GTX 1080 Ti with
ResNet-50, 128x416, batch 4.

Usage::

    python benchmarks/bench_train_step.py                      # CUDA if available: paper setting
    python benchmarks/bench_train_step.py --device cpu --resnet 18 --height 64 --width 208
"""

from __future__ import annotations

import argparse
import copy
import json
import os
import statistics
import sys
import time

import torch

sys.path.insert(0, os.path.dirname(os.path.dirname(os.path.abspath(__file__))))

from examples.kitti.models import build_model  # noqa: E402
from examples.kitti.train import forward_losses  # noqa: E402
from geomloss.objective import ABLATIONS  # noqa: E402


def make_batch(
    batch: int, height: int, width: int, n_matches: int, device: torch.device, seed: int = 0
) -> dict[str, torch.Tensor]:
    """A synthetic batch with the dataset's layout: smooth random images, KITTI-like K, matches
    displaced by a few pixels (their values do not change the amount of work)."""
    g = torch.Generator().manual_seed(seed)
    low = torch.rand(batch * 3, 3, height // 8, width // 8, generator=g)
    images = torch.nn.functional.interpolate(low, (height, width), mode="bilinear")
    images = images.view(batch, 3, 3, height, width)
    K = torch.tensor(
        [[0.58 * width, 0.0, (width - 1) / 2], [0.0, 1.92 * height, (height - 1) / 2], [0, 0, 1.0]]
    ).expand(batch, 3, 3)
    xy = torch.rand(batch, 2, n_matches, 2, generator=g) * torch.tensor([width - 1, height - 1.0])
    shift = torch.randn(batch, 2, n_matches, 2, generator=g) * 2.0
    matches = torch.cat([xy, (xy + shift).clamp(min=0)], dim=-1)
    valid = torch.ones(batch, 2, n_matches, dtype=torch.bool)
    out = {"images": images, "K": K.contiguous(), "matches": matches, "valid": valid}
    return {k: v.to(device) for k, v in out.items()}


def _sync(device: torch.device) -> None:
    if device.type == "cuda":
        torch.cuda.synchronize(device)


def run(args: argparse.Namespace) -> dict:
    device = torch.device(args.device)
    torch.manual_seed(0)
    base_model = build_model(args.resnet, num_scales=ABLATIONS["mask"].num_scales).to(device)
    batch = make_batch(args.batch, args.height, args.width, args.matches, device)
    names = ("baseline", "mask")
    runs = {}
    for name in names:
        model = copy.deepcopy(base_model).train()
        opt = torch.optim.Adam(model.parameters(), lr=1e-4, betas=(0.9, 0.999))
        runs[name] = (model, opt, ABLATIONS[name])

    def step(name: str) -> float:
        model, opt, cfg = runs[name]
        _sync(device)
        t0 = time.perf_counter()
        losses = forward_losses(model, cfg, batch)
        opt.zero_grad(set_to_none=True)
        losses["total"].backward()
        opt.step()
        _sync(device)
        return time.perf_counter() - t0

    for _ in range(args.warmup):
        for name in names:
            step(name)
    times: dict[str, list[float]] = {n: [] for n in names}
    for r in range(args.repeats):
        order = names if r % 2 == 0 else names[::-1]
        for name in order:
            times[name].append(step(name))
    med = {n: statistics.median(t) for n, t in times.items()}
    result = {
        "device": str(device)
        + (f" ({torch.cuda.get_device_name(device)})" if device.type == "cuda" else ""),
        "threads": torch.get_num_threads(),
        "setting": f"ResNet-{args.resnet}, {args.height}x{args.width}, batch {args.batch}, "
        f"{args.matches} matches/pair",
        "median_s": med,
        "ratio": med["mask"] / med["baseline"],
        "repeats": args.repeats,
        "all_s": times,
    }
    return result


def main(argv: list[str] | None = None) -> dict:
    cuda = torch.cuda.is_available()
    p = argparse.ArgumentParser(description=__doc__.split("\n\n")[0])
    p.add_argument("--device", default="cuda" if cuda else "cpu")
    p.add_argument("--resnet", type=int, default=None, help="default: 50 on CUDA, 18 on CPU")
    p.add_argument("--height", type=int, default=None, help="default: 128 on CUDA, 64 on CPU")
    p.add_argument("--width", type=int, default=None, help="default: 416 on CUDA, 208 on CPU")
    p.add_argument("--batch", type=int, default=4)
    p.add_argument("--matches", type=int, default=100)
    p.add_argument("--repeats", type=int, default=None, help="default: 30 on CUDA, 7 on CPU")
    p.add_argument("--warmup", type=int, default=None, help="default: 5 on CUDA, 1 on CPU")
    p.add_argument("--json", default=None, help="also write the result here")
    a = p.parse_args(argv)
    gpu = a.device.startswith("cuda")
    a.resnet = a.resnet or (50 if gpu else 18)
    a.height = a.height or (128 if gpu else 64)
    a.width = a.width or (416 if gpu else 208)
    a.repeats = a.repeats or (30 if gpu else 7)
    a.warmup = a.warmup if a.warmup is not None else (5 if gpu else 1)
    res = run(a)
    m = res["median_s"]
    print(f"device {res['device']}, {res['threads']} threads; {res['setting']}")
    print(f"{'':>20} {'median s/step':>14}")
    print(f"{'baseline':>20} {m['baseline']:>14.4f}")
    print(f"{'full objective':>20} {m['mask']:>14.4f}")
    print(f"ratio full/baseline {res['ratio']:.2f}x  (paper: 0.35 s / 0.19 s = 1.84x, GTX 1080 Ti)")
    if a.json:
        with open(a.json, "w") as f:
            json.dump(res, f, indent=2)
    return res


if __name__ == "__main__":
    main()
