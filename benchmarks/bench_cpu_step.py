"""The demo's CPU training step in several settings, side by side in one process.

One step is what ``examples.kitti.train`` does per batch: both networks forward on a batch of
3-view snippets, every term of the configuration, backward, gradient-norm clipping and a fused
Adam update. The networks and the batch are the demo's (ResNet-18 depth network with the
log-depth output and the encoder at half size, SfMLearner's pose network, 64x208, batch 2,
4 scales). Settings compared, each with its own copy of the same initial weights:

* ``permuted``: channels-last weights and the frames in the decoded images' permuted layout
  (``(H, W, 3)`` arrays seen as ``(3, H, W)``): what ``train`` did before its batches were
  made contiguous;
* ``contiguous``: the weights and the batch in PyTorch's default layout (what ``train`` does);
* ``channels_last``: channels-last weights, a contiguous batch;
* ``compiled``: ``channels_last`` with the pose network ``torch.compile``'d (``--compile``; its
  first steps, which compile, are timed apart). The compiled depth network's backward fails on
  torch 2.14.1, in either layout (an inductor stride assertion in
  ``replication_pad2d_backward``, the decoder's padding), so it stays eager.

The settings are timed interleaved (the order alternates), median of ``--repeats`` steps after
``--warmup`` untimed ones, for each ``--threads`` value and both objective rows (``baseline``
and the full objective ``mask``), on a synthetic batch or, with ``--data DUMP`` (a prepared
dump, e.g. the demo's ``outputs/demo/dump``), on two of its snippets; with ``--data`` it also
times the data loading of one batch in the main process (``--workers 0``, the demo's choice),
which a loader worker would overlap with the step.

Usage::

    python benchmarks/bench_cpu_step.py --threads 1 2 --compile --data outputs/demo/dump

Results into its section of ``benchmarks/RESULTS.md``.
"""

from __future__ import annotations

import argparse
import copy
import math
import os
import statistics
import sys
import time
from dataclasses import replace
from typing import Any

import torch

sys.path.insert(0, os.path.dirname(os.path.dirname(os.path.abspath(__file__))))
sys.path.insert(0, os.path.dirname(os.path.abspath(__file__)))

import _results as R  # noqa: E402
from bench_train_step import make_batch  # noqa: E402

from examples.kitti.models import build_model  # noqa: E402
from examples.kitti.train import collate, forward_losses  # noqa: E402
from geomloss.objective import ABLATIONS, ObjectiveConfig  # noqa: E402

ROWS = ("baseline", "mask")


def demo_model() -> torch.nn.Module:
    """The demo's networks (``examples.kitti.demo``'s defaults), seeded."""
    torch.manual_seed(0)
    return build_model(18, num_scales=4, pose_channels="sfmlearner", depth_output="log",
                       pose_scale=0.1, depth_downsample=2).train()


def _config(name: str) -> ObjectiveConfig:
    return replace(ABLATIONS[name], num_scales=4, depth_variant="projected")


class Setting:
    """One copy of the networks, its optimiser and its batch."""

    def __init__(self, base: torch.nn.Module, batch: dict[str, torch.Tensor], layout: str,
                 compiled: bool, permuted: bool) -> None:
        self.model = copy.deepcopy(base)
        if layout == "channels_last":
            self.model.to(memory_format=torch.channels_last)
        if compiled:
            self.model.pose = torch.compile(self.model.pose)  # type: ignore[assignment]
        self.opt = torch.optim.Adam(self.model.parameters(), lr=1e-4, fused=True)
        self.params = [p for p in self.model.parameters() if p.requires_grad]
        self.batch = batch
        if permuted:
            # The same values in the strides of frames decoded as (H, W, 3) arrays.
            images = batch["images"].permute(0, 1, 3, 4, 2).contiguous().permute(0, 1, 4, 2, 3)
            self.batch = {**batch, "images": images}

    def step(self, config: ObjectiveConfig) -> None:
        losses = forward_losses(self.model, config, self.batch)
        self.opt.zero_grad(set_to_none=True)
        losses["total"].backward()
        torch.nn.utils.clip_grad_norm_(self.params, math.inf)
        self.opt.step()


def time_steps(args: argparse.Namespace) -> dict[str, Any]:
    base = demo_model()
    batch = make_batch(2, 64, 208, 50, torch.device("cpu")) if not args.data else _real_batch(args)
    batch["images"] = batch["images"].contiguous()
    names = ["permuted", "contiguous", "channels_last"] + (["compiled"] * args.compile)
    out: dict[str, Any] = {}
    for threads in args.threads:
        torch.set_num_threads(threads)
        for row in ROWS:
            config = _config(row)
            settings = {n: Setting(base, batch, "contiguous" if n == "contiguous" else
                                   "channels_last", n == "compiled", n == "permuted")
                        for n in names}
            first: dict[str, float] = {}
            for n, st in settings.items():
                t0 = time.perf_counter()
                for _ in range(max(1, args.warmup)):
                    st.step(config)
                first[n] = time.perf_counter() - t0
            cases = {n: (lambda st=st, c=config: st.step(c)) for n, st in settings.items()}
            times = R.time_interleaved(cases, args.repeats, warmup=0)
            med = {n: statistics.median(t) for n, t in times.items()}
            out[f"{threads} thread(s), {row}"] = {
                "median_s": med,
                "ratio_to_permuted": {n: med[n] / med["permuted"] for n in names},
                "first_steps_s": first,
            }
    return out


def _real_batch(args: argparse.Namespace) -> dict[str, torch.Tensor]:
    """Two snippets of a prepared dump, as the trainer's loader collates them."""
    from examples.kitti.dataset import SnippetDataset

    ds = SnippetDataset(args.data, flip=False)
    batch = collate([ds[0], ds[len(ds) // 2]])
    return {k: batch[k] for k in ("images", "K", "matches", "valid")}


def time_loading(args: argparse.Namespace) -> dict[str, float]:
    from examples.kitti.dataset import SnippetDataset

    torch.set_num_threads(1)
    ds = SnippetDataset(args.data, flip=False)
    g = torch.Generator().manual_seed(0)
    times = []
    for _ in range(args.repeats):
        idx = torch.randint(len(ds), (2,), generator=g).tolist()
        t0 = time.perf_counter()
        collate([ds[i] for i in idx])
        times.append(time.perf_counter() - t0)
    return {"median_s": statistics.median(times), "snippets": len(ds)}


def main(argv: list[str] | None = None) -> dict[str, Any]:
    p = argparse.ArgumentParser(description=__doc__.split("\n\n")[0])
    p.add_argument("--threads", type=int, nargs="+", default=[1], help="torch threads to time")
    p.add_argument("--compile", action="store_true", help="also time the compiled pose network")
    p.add_argument("--repeats", type=int, default=9, help="timed steps per setting")
    p.add_argument("--warmup", type=int, default=2, help="untimed first steps per setting")
    p.add_argument("--data", default=None, help="a prepared dump: its snippets, and the loading")
    p.add_argument("--results", default=str(R.RESULTS),
                   help="results file whose section this run replaces ('' for none)")
    a = p.parse_args(argv)
    res: dict[str, Any] = {"steps": time_steps(a)}
    say = R.Report()
    say(f"The demo's training step (ResNet-18, 64x208, batch 2, 4 scales, "
        f"{'two snippets of ' + a.data if a.data else 'a synthetic batch'}), median of "
        f"{a.repeats} interleaved steps; ratio to `permuted`, the trainer's previous layout.")
    say()
    say("| threads, row | " + " | ".join(res["steps"][next(iter(res["steps"]))]["median_s"])
        + " |")
    say("|---" * (1 + len(res["steps"][next(iter(res["steps"]))]["median_s"])) + "|")
    for key, r in res["steps"].items():
        cells = " | ".join(f"{m:.3f} s ({r['ratio_to_permuted'][n]:.2f}x)"
                           for n, m in r["median_s"].items())
        say(f"| {key} | {cells} |")
    if a.compile:
        say()
        say("First steps of the compiled setting (compilation included, inductor cache as found): "
            + ", ".join(
            f"{k} {r['first_steps_s']['compiled']:.1f} s" for k, r in res["steps"].items()))
    if a.data:
        res["loading"] = time_loading(a)
        say()
        say(f"Loading one batch of 2 snippets in the main process: "
            f"{res['loading']['median_s'] * 1e3:.1f} ms ({res['loading']['snippets']} snippets).")
    R.write_section("bench_cpu_step", "CPU training step (`bench_cpu_step.py`)", say.text(),
                    path=a.results)
    return res


if __name__ == "__main__":
    main()
