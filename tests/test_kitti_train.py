"""Training app of the KITTI example on tiny generated data (examples/kitti/train.py).

Tiny synthetic KITTI (examples.kitti.synthetic) -> prepared dump (examples.kitti.prepare) ->
a few steps of every ablation row, exact resume, the non-finite guard, a 2-process torchrun.
"""

from __future__ import annotations

import json
import os
import subprocess
import sys
from pathlib import Path

import pytest
import torch

pytest.importorskip("torchvision")
pytest.importorskip("cv2")

from examples.kitti import train as train_mod  # noqa: E402
from examples.kitti.models import build_model  # noqa: E402
from geomloss.objective import ABLATIONS  # noqa: E402

REPO = Path(__file__).resolve().parents[1]
# Small enough for a fast step; the frames are rendered larger and resized, as real KITTI is.
TRAIN_SIZE = (32, 104)


def make_tiny_kitti(root: Path) -> dict[str, Path]:
    """Generate a tiny synthetic KITTI set and prepare its training drive; returns the paths."""
    from examples.kitti.prepare import prepare, raw_snippets
    from examples.kitti.synthetic import generate

    data = generate(root / "kitti", frames=10, test_frames=6, size=(96, 320), seed=0,
                    lidar_azimuths=512)
    dump = root / "dump"
    prepare(raw_snippets(data.raw_root, data.train_split), dump, height=TRAIN_SIZE[0],
            width=TRAIN_SIZE[1], workers=1, quiet=True)
    return {"raw": data.raw_root, "test_split": data.test_split, "dump": dump,
            "odometry": data.odometry_root, "gt": data.gt_dir}


@pytest.fixture(scope="module")
def tiny(tmp_path_factory: pytest.TempPathFactory) -> dict[str, Path]:
    return make_tiny_kitti(tmp_path_factory.mktemp("tiny_kitti"))


def _args(dump: Path, out: Path, *extra: str) -> list[str]:
    return ["--data", str(dump), "--out", str(out), "--resnet", "18", "--batch-size", "2",
            "--workers", "0", "--no-progress", "--ckpt-every", "1", *extra]


def _history(out: Path) -> list[dict]:
    return [json.loads(ln) for ln in (out / "history.jsonl").read_text().splitlines()]


def _initial_state(config: str) -> dict[str, torch.Tensor]:
    torch.manual_seed(0)
    return build_model(18, num_scales=ABLATIONS[config].num_scales).state_dict()


@pytest.mark.parametrize("config", sorted(ABLATIONS))
def test_every_ablation_trains(tiny, tmp_path, config: str) -> None:
    out = tmp_path / config
    # 2 steps, the last one in the refinement stage (the composite mask for the "mask" row).
    args = train_mod.parse_args(_args(tiny["dump"], out, "--config", config, "--steps", "2",
                                      "--refine-steps", "1", "--no-tensorboard"))
    summary = train_mod.train(args)
    assert summary["finished"] and summary["skipped_nonfinite"] == 0
    hist = _history(out)
    assert [h["stage"] for h in hist] == ["main", "refine"]
    for h in hist:
        assert all(isinstance(v, float) and v == v and abs(v) < float("inf")
                   for k, v in h.items() if k not in ("step", "stage", "skipped"))
    ckpt = torch.load(out / "checkpoint.pt", weights_only=False)
    assert ckpt["step"] == 2 and ckpt["config"]["use_mask"] == ABLATIONS[config].use_mask
    init = _initial_state(config)
    changed = [k for k, v in ckpt["model"].items() if v.is_floating_point()
               and not torch.equal(v, init[k])]
    assert any(k.startswith("depth.") for k in changed)
    assert any(k.startswith("pose.") for k in changed)


def test_stage_schedule() -> None:
    a = train_mod.parse_args(["--data", "x", "--config", "mask", "--steps", "8",
                              "--pretrain-steps", "2"])
    assert a.refine_steps == 2  # a quarter of the steps when the row uses the mask
    stages = [train_mod.stage_config(a, i) for i in range(8)]
    assert [s for s, _ in stages] == ["pretrain"] * 2 + ["main"] * 4 + ["refine"] * 2
    pre, main, refine = stages[0][1], stages[2][1], stages[7][1]
    assert not (pre.use_epipolar or pre.use_reprojection or pre.use_mask)
    assert main.use_epipolar and not main.use_mask and refine.use_mask
    assert train_mod.parse_args(["--data", "x", "--config", "baseline"]).refine_steps == 0
    with pytest.raises(SystemExit):
        train_mod.parse_args(["--data", "x", "--steps", "2", "--pretrain-steps", "3"])


def test_learning_rate_schedule(tiny, tmp_path) -> None:
    a = train_mod.parse_args(["--data", "x", "--steps", "8", "--lr", "0.5"])
    assert [train_mod.learning_rate(a, i) for i in range(8)] == [0.5] * 8  # the paper: constant
    a = train_mod.parse_args(["--data", "x", "--steps", "8", "--lr", "0.5",
                              "--lr-decay-at", "0.75", "--lr-decay", "0.1"])
    assert [train_mod.learning_rate(a, i) for i in range(8)] == [0.5] * 6 + [0.05] * 2
    with pytest.raises(SystemExit):
        train_mod.parse_args(["--data", "x", "--lr-decay-at", "1.5"])
    # ... and the optimiser runs at it: the logged step size follows the schedule.
    out = tmp_path / "run"
    args = train_mod.parse_args(_args(tiny["dump"], out, "--config", "baseline", "--steps", "4",
                                      "--no-tensorboard", "--lr", "1e-3", "--lr-decay-at", "0.5"))
    seen = []
    real_step = torch.optim.Adam.step

    def spy(self, *a, **k):  # type: ignore[no-untyped-def]
        seen.append(self.param_groups[0]["lr"])
        return real_step(self, *a, **k)

    torch.optim.Adam.step = spy  # type: ignore[method-assign]
    try:
        train_mod.train(args)
    finally:
        torch.optim.Adam.step = real_step  # type: ignore[method-assign]
    assert seen == pytest.approx([1e-3, 1e-3, 1e-4, 1e-4])


def test_resume_equals_uninterrupted(tiny, tmp_path) -> None:
    # 6 steps over 4 snippets-per-epoch batches: the interruption falls inside the second epoch,
    # with augmentation on, so the data order, the augmentation draws and Adam's state all matter.
    common = ("--config", "mask", "--steps", "6", "--refine-steps", "2", "--no-tensorboard")
    full = tmp_path / "full"
    train_mod.train(train_mod.parse_args(_args(tiny["dump"], full, *common)))
    part = tmp_path / "part"
    s1 = train_mod.train(train_mod.parse_args(_args(tiny["dump"], part, *common, "--stop-at", "5")))
    assert s1["step"] == 5 and not s1["finished"]
    s2 = train_mod.train(train_mod.parse_args(_args(tiny["dump"], part, *common, "--resume")))
    assert s2["finished"]
    assert _history(part) == _history(full)  # every loss term of every step, exactly
    a = torch.load(full / "checkpoint.pt", weights_only=False)["model"]
    b = torch.load(part / "checkpoint.pt", weights_only=False)["model"]
    assert all(torch.equal(a[k], b[k]) for k in a)
    assert not any(p.name.startswith("checkpoint.pt.tmp") for p in part.iterdir())


def _poisoned(steps: set[int], kind: str):
    calls = {"n": 0}
    real = train_mod.forward_losses

    def fake(model, config, batch):
        calls["n"] += 1
        losses = real(model, config, batch)
        if calls["n"] in steps:
            if kind == "loss":
                losses["total"] = losses["total"] * float("nan")
            else:  # finite loss, NaN gradient: sqrt's backward at 0 is 0/0
                z = next(model.parameters()).flatten()[0] * 0.0
                losses["total"] = losses["total"] + 0.0 * torch.sqrt(z)
        return losses

    return fake


@pytest.mark.parametrize("kind", ["loss", "grad"])
def test_nonfinite_guard_skips_and_counts(tiny, tmp_path, monkeypatch, kind: str) -> None:
    monkeypatch.setattr(train_mod, "forward_losses", _poisoned({2, 3}, kind))
    out = tmp_path / "guard"
    args = train_mod.parse_args(_args(tiny["dump"], out, "--config", "baseline", "--steps", "4",
                                      "--max-nonfinite", "3", "--no-tensorboard"))
    summary = train_mod.train(args)
    assert summary["finished"] and summary["skipped_nonfinite"] == 2
    assert [h["skipped"] for h in _history(out)] == [False, True, True, False]
    ckpt = torch.load(out / "checkpoint.pt", weights_only=False)
    assert all(torch.isfinite(v).all() for v in ckpt["model"].values() if v.is_floating_point())


def test_nonfinite_guard_stops_after_k_in_a_row(tiny, tmp_path, monkeypatch) -> None:
    monkeypatch.setattr(train_mod, "forward_losses", _poisoned(set(range(2, 100)), "loss"))
    args = train_mod.parse_args(_args(tiny["dump"], tmp_path / "stop", "--config", "baseline",
                                      "--steps", "10", "--max-nonfinite", "2",
                                      "--no-tensorboard"))
    with pytest.raises(train_mod.NonFiniteError, match="2 consecutive"):
        train_mod.train(args)


def test_cli_exit_code_after_k_nonfinite_steps(tiny, tmp_path, monkeypatch) -> None:
    monkeypatch.setattr(train_mod, "forward_losses", _poisoned(set(range(1, 100)), "loss"))
    argv = _args(tiny["dump"], tmp_path / "cli", "--config", "baseline", "--steps", "5",
                 "--max-nonfinite", "2", "--no-tensorboard")
    assert train_mod.main(argv) == 3


def test_torchrun_two_processes(tiny, tmp_path) -> None:
    out = tmp_path / "ddp"
    cmd = [sys.executable, "-m", "torch.distributed.run", "--standalone", "--nproc_per_node=2",
           "-m", "examples.kitti.train",
           *_args(tiny["dump"], out, "--config", "mask", "--steps", "2", "--refine-steps", "1",
                  "--batch-size", "1", "--image-every", "1")]
    env = {**os.environ, "OMP_NUM_THREADS": "1"}
    res = subprocess.run(cmd, cwd=REPO, env=env, capture_output=True, text=True, timeout=300)
    assert res.returncode == 0, res.stdout[-3000:] + res.stderr[-3000:]
    summary = json.loads((out / "summary.json").read_text())
    assert summary["world_size"] == 2 and summary["finished"]
    assert summary["ranks_in_sync"] and summary["max_param_diff_across_ranks"] == 0.0
    # Only rank 0 writes: one of each file, one TensorBoard event file, no leftovers.
    assert sorted(p.name for p in out.iterdir()) == [
        "checkpoint.pt", "history.jsonl", "summary.json", "tb"]
    assert len(list((out / "tb").iterdir())) == 1
    assert len(_history(out)) == 2
    ckpt = torch.load(out / "checkpoint.pt", weights_only=False)
    assert ckpt["world_size"] == 2 and len(ckpt["rng"]) == 2


def test_own_loop_example_runs() -> None:
    from examples import own_loop

    history = own_loop.main(steps=6)
    assert len(history) == 6 and all(h == h and abs(h) < float("inf") for h in history)
