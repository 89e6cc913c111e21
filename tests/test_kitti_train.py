"""Training app of the KITTI example on tiny generated data (examples/kitti/train.py).

Tiny synthetic KITTI (examples.kitti.synthetic) -> prepared dump (examples.kitti.prepare) ->
a few steps of every ablation row, exact resume, the non-finite guard, a 2-process torchrun.
"""

from __future__ import annotations

import dataclasses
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
from examples.kitti.errors import UserError  # noqa: E402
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


def test_depth_variant_reaches_every_stage() -> None:
    a = train_mod.parse_args(["--data", "x", "--config", "mask", "--steps", "8",
                              "--depth-variant", "projected"])
    assert {train_mod.stage_config(a, i)[1].depth_variant for i in range(8)} == {"projected"}
    a = train_mod.parse_args(["--data", "x", "--config", "mask"])
    assert train_mod.objective_config(a).depth_variant == "mean_aligned"  # the paper's


def test_multiview_depth_reaches_every_stage() -> None:
    a = train_mod.parse_args(["--data", "x", "--config", "mask", "--steps", "8",
                              "--pretrain-steps", "2", "--multiview-depth", "off"])
    assert {train_mod.stage_config(a, i)[1].multiview_depth_part for i in range(8)} == {False}
    a = train_mod.parse_args(["--data", "x", "--config", "mask"])
    assert train_mod.objective_config(a).multiview_depth_part  # the paper's Eq. 9
    with pytest.raises(SystemExit):
        train_mod.parse_args(["--data", "x", "--multiview-depth", "no"])


def test_valid_mask_reaches_every_stage() -> None:
    a = train_mod.parse_args(["--data", "x", "--config", "mask", "--steps", "8",
                              "--pretrain-steps", "2", "--valid-mask", "shared"])
    assert {train_mod.stage_config(a, i)[1].shared_valid for i in range(8)} == {True}
    a = train_mod.parse_args(["--data", "x", "--config", "baseline", "--valid-mask", "own"])
    assert not train_mod.objective_config(a).shared_valid
    assert not train_mod.objective_config(train_mod.parse_args(["--data", "x"])).shared_valid
    with pytest.raises(SystemExit):
        train_mod.parse_args(["--data", "x", "--valid-mask", "both"])
    # a run recorded before the flag existed resumes under the demo's explicit "own", not "shared"
    a = train_mod.parse_args(["--data", "x", "--out", "y", "--valid-mask", "own"])
    saved = {k: v for k, v in train_mod.settings(a).items() if k != "valid_mask"}
    train_mod._check_settings(saved, a, "old.pt")
    shared = train_mod.parse_args(["--data", "x", "--out", "y", "--valid-mask", "shared"])
    with pytest.raises(UserError, match="--valid-mask own -> shared"):
        train_mod._check_settings(saved, shared, "old.pt")


def test_alpha_reaches_every_stage() -> None:
    a = train_mod.parse_args(["--data", "x", "--config", "mask", "--steps", "8",
                              "--alpha", "0.85"])
    assert {train_mod.stage_config(a, i)[1].alpha for i in range(8)} == {0.85}
    a = train_mod.parse_args(["--data", "x", "--config", "mask"])
    assert train_mod.objective_config(a).alpha == 0.15  # the paper's
    assert "alpha" in train_mod.SETTINGS  # a resume with another --alpha is refused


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


def test_cost_volume_target_is_added_from_its_step(tiny, tmp_path, capsys) -> None:
    # Off by default (the paper); with a weight it is computed and logged from the step
    # --cost-volume-from (0-based) on, and weighted into the total.
    assert train_mod.parse_args(["--data", "x"]).cost_volume == 0.0
    for flag in ("--cost-volume -1", "--cost-volume nan", "--cost-volume-planes 1",
                 "--cost-volume-scale 0"):
        with pytest.raises(SystemExit):
            train_mod.parse_args(["--data", "x", *flag.split()])
        assert f"{flag.split()[0]}: expected" in capsys.readouterr().err
    out = tmp_path / "cv"
    train_mod.train(train_mod.parse_args(_args(
        tiny["dump"], out, "--config", "baseline", "--steps", "3", "--no-tensorboard",
        "--cost-volume", "0.5", "--cost-volume-from", "1", "--cost-volume-planes", "4",
        "--log-every", "1")))
    rows = [r for r in _history(out) if "cost_volume" in r]
    assert [r["step"] for r in rows] == [2, 3]
    assert all(r["cost_volume"] > 0 for r in rows)
    # The same batch with and without it: the total differs by exactly the weighted target.
    args = train_mod.parse_args(_args(tiny["dump"], out, "--no-augment"))
    batch = train_mod.collate([train_mod.build_dataset(args)[i] for i in (0, 1)])
    torch.manual_seed(0)
    model = build_model(18, num_scales=1).eval()
    config = dataclasses.replace(ABLATIONS["baseline"], num_scales=1)
    with torch.no_grad():
        off = train_mod.forward_losses(model, config, batch)
        on = train_mod.forward_losses(model, config, batch, 0.5, 4)
    assert "cost_volume" not in off and on["cost_volume"] > 0
    assert torch.allclose(on["total"], off["total"] + 0.5 * on["cost_volume"], rtol=1e-6)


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


def test_ema_averages_the_weights_and_resumes_exactly(tiny, tmp_path) -> None:
    common = ("--config", "baseline", "--steps", "5", "--no-tensorboard", "--ema", "0.9")
    full = tmp_path / "full"
    train_mod.train(train_mod.parse_args(_args(tiny["dump"], full, *common)))
    # The same run stopped after every step: its live weights w_1..w_5, and a resumed average.
    part, live = tmp_path / "part", [_initial_state("baseline")]
    for stop in range(1, 6):
        resume = ("--resume",) if stop > 1 else ()
        train_mod.train(train_mod.parse_args(
            _args(tiny["dump"], part, *common, "--stop-at", str(stop), *resume)))
        live.append(torch.load(part / "checkpoint.pt", weights_only=True)["model"])
    a = torch.load(full / "checkpoint.pt", weights_only=True)
    b = torch.load(part / "checkpoint.pt", weights_only=True)
    assert set(a["ema"]) == set(a["model"])
    assert all(torch.equal(a["ema"][k], b["ema"][k]) for k in a["ema"])
    assert all(torch.equal(a["model"][k], live[5][k]) for k in a["model"])
    # e_0 = w_0, e_n = d_n e_(n-1) + (1 - d_n) w_n with the warm-up d_n = min(0.9, n / (n + 9)).
    for k in ("pose.pose_pred.weight", "depth.encoder.bn1.running_mean"):
        e = live[0][k].double()
        for n in range(1, 6):
            d = min(0.9, n / (n + 9))
            e = d * e + (1 - d) * live[n][k].double()
        assert torch.allclose(a["ema"][k].double(), e, rtol=1e-5, atol=1e-7), k
        assert not torch.allclose(a["ema"][k], live[5][k])
    # Integer buffers are copied, not averaged.
    n = "depth.encoder.bn1.num_batches_tracked"
    assert torch.equal(a["ema"][n], a["model"][n]) and int(a["model"][n]) == 5
    # The evaluation apps load the averaged weights; training resumes from the live ones.
    from examples.kitti.checkpoint import load_checkpoint

    model, _ = load_checkpoint(full / "checkpoint.pt")
    k = "pose.pose_pred.weight"
    assert torch.equal(model.state_dict()[k], a["ema"][k])


def test_ema_bad_decay_and_missing_average(tiny, tmp_path) -> None:
    for bad in ("1", "1.5", "-0.5"):
        with pytest.raises(UserError, match="--ema"):
            train_mod.train(train_mod.parse_args(
                _args(tiny["dump"], tmp_path / f"bad{bad}", "--steps", "1", "--ema", bad)))
    out = tmp_path / "plain"
    train_mod.train(train_mod.parse_args(_args(tiny["dump"], out, "--config", "baseline",
                                               "--steps", "1", "--no-tensorboard")))
    assert "ema" not in torch.load(out / "checkpoint.pt", weights_only=True)
    # --ema is a setting: a run without it does not resume with it.
    with pytest.raises(UserError, match="settings differ.*--ema"):
        train_mod.train(train_mod.parse_args(_args(tiny["dump"], out, "--config", "baseline",
                                                   "--steps", "2", "--no-tensorboard",
                                                   "--resume", "--ema", "0.9")))


def _poisoned(steps: set[int], kind: str):
    calls = {"n": 0}
    real = train_mod.forward_losses

    def fake(model, config, batch, *cost_volume):
        calls["n"] += 1
        losses = real(model, config, batch, *cost_volume)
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
        "checkpoint.pt", "history.jsonl", "settings.json", "summary.json", "tb"]
    assert len(list((out / "tb").iterdir())) == 1
    assert len(_history(out)) == 2
    ckpt = torch.load(out / "checkpoint.pt", weights_only=True)
    assert ckpt["world_size"] == 2 and len(ckpt["rng"]) == 2


def test_own_loop_example_runs() -> None:
    from examples import own_loop

    history = own_loop.main(steps=6)
    assert len(history) == 6 and all(h == h and abs(h) < float("inf") for h in history)


# --------------------------------------------------------------------------------------------
# safe checkpoints (issue 11, item 1)


class _Evil:
    """A pickle payload: unpickling it calls os.system (writes the marker file)."""

    def __init__(self, marker: Path) -> None:
        self.marker = marker

    def __reduce__(self):  # type: ignore[no-untyped-def]
        return (os.system, (f"touch {self.marker}",))


def _one_line_error(stderr: str, *needles: str) -> None:
    lines = [ln for ln in stderr.splitlines() if ln.strip()]
    assert len(lines) == 1 and lines[0].startswith("error: "), stderr[-3000:]
    for n in needles:
        assert n in lines[0], lines[0]


@pytest.mark.parametrize("app", ["train", "evaluate_depth", "evaluate_pose"])
def test_hostile_checkpoint_runs_no_code(tiny, tmp_path, app: str) -> None:
    out = tmp_path / "run"
    out.mkdir()
    marker = tmp_path / "PWNED"
    ckpt = out / "checkpoint.pt"
    torch.save({"model": _Evil(marker), "args": {}, "step": 1}, ckpt)
    if app == "train":
        argv = _args(tiny["dump"], out, "--config", "baseline", "--steps", "2", "--resume",
                     "--no-tensorboard")
    elif app == "evaluate_depth":
        argv = ["--checkpoint", str(ckpt), "--raw", str(tiny["raw"]), "--split",
                str(tiny["test_split"])]
    else:
        argv = ["--checkpoint", str(ckpt), "--odometry", str(tiny["odometry"]),
                "--sequences", "09"]
    res = subprocess.run([sys.executable, "-m", f"examples.kitti.{app}", *argv], cwd=REPO,
                         capture_output=True, text=True, timeout=300,
                         env={**os.environ, "OMP_NUM_THREADS": "1"})
    assert not marker.exists(), "the checkpoint's pickle payload was executed"
    assert res.returncode != 0
    _one_line_error(res.stderr, str(ckpt))


@pytest.mark.parametrize("kind", ["garbage", "empty", "truncated", "list", "missing"])
def test_unloadable_checkpoint_is_one_line_error(tiny, tmp_path, capsys, kind: str) -> None:
    from examples.kitti import evaluate_pose as ep

    ckpt = tmp_path / "checkpoint.pt"
    if kind == "garbage":
        ckpt.write_bytes(b"\x80\x04 this is not a checkpoint" * 10)
    elif kind == "empty":
        ckpt.write_bytes(b"")
    elif kind == "truncated":
        torch.save({"model": {"w": torch.ones(1000)}, "args": {}}, ckpt)
        ckpt.write_bytes(ckpt.read_bytes()[:300])
    elif kind == "list":  # a valid pickle, not a training checkpoint
        torch.save([1, 2, 3], ckpt)
    with pytest.raises(SystemExit) as e:
        ep.main(["--checkpoint", str(ckpt), "--odometry", str(tiny["odometry"]),
                 "--sequences", "09"])
    assert e.value.code == 2
    _one_line_error(capsys.readouterr().err, str(ckpt))


def test_checkpoint_loads_weights_only_and_restores_rng(tiny, tmp_path) -> None:
    import random

    import numpy as np

    from examples.kitti import checkpoint

    out = tmp_path / "run"
    train_mod.train(train_mod.parse_args(_args(tiny["dump"], out, "--config", "baseline",
                                               "--steps", "1", "--no-tensorboard")))
    ckpt = torch.load(out / "checkpoint.pt", weights_only=True)  # no allowlist at all
    state = ckpt["rng"][0]
    checkpoint.set_rng_state(state)
    a = (torch.rand(3), np.random.rand(3), random.random())  # noqa: NPY002
    checkpoint.set_rng_state(state)
    b = (torch.rand(3), np.random.rand(3), random.random())  # noqa: NPY002
    assert torch.equal(a[0], b[0]) and np.array_equal(a[1], b[1]) and a[2] == b[2]
    # The model rebuilt from it by the shared loader is the trained one.
    model, _ = checkpoint.load_checkpoint(out / "checkpoint.pt")
    assert all(torch.equal(v, ckpt["model"][k]) for k, v in model.state_dict().items())


# --------------------------------------------------------------------------------------------
# non-finite input is data (item 2)


def test_nan_images_do_not_poison_batchnorm(tiny, tmp_path, monkeypatch) -> None:
    # A NaN image batch goes through the networks in train mode, which updates the BatchNorm
    # running statistics before the loss is seen to be NaN: the skipped step must undo that.
    calls = {"n": 0}
    real = train_mod.forward_losses

    def nan_images(model, config, batch, *cost_volume):  # type: ignore[no-untyped-def]
        calls["n"] += 1
        if calls["n"] in (2, 3):
            batch = {**batch, "images": batch["images"] * float("nan")}
        return real(model, config, batch, *cost_volume)

    monkeypatch.setattr(train_mod, "forward_losses", nan_images)
    out = tmp_path / "nan"
    train_mod.train(train_mod.parse_args(_args(tiny["dump"], out, "--config", "baseline",
                                               "--steps", "5", "--no-tensorboard")))
    summary = json.loads((out / "summary.json").read_text())
    assert summary["skipped_nonfinite"] == 2 and summary["finished"]
    assert [h["skipped"] for h in _history(out)] == [False, True, True, False, False]
    ckpt = torch.load(out / "checkpoint.pt", weights_only=False)
    bad = [k for k, v in ckpt["model"].items() if v.is_floating_point() and
           not torch.isfinite(v).all()]
    assert bad == []


def test_tensorboard_images_leave_the_model_as_it_was(tiny, tmp_path) -> None:
    # The logged disparity is a train-mode forward pass (what the loss sees), which updates the
    # BatchNorm running statistics with one image: logging must not change the trained model.
    common = ("--config", "baseline", "--steps", "3", "--no-augment")
    train_mod.train(train_mod.parse_args(_args(tiny["dump"], tmp_path / "quiet", *common,
                                               "--no-tensorboard")))
    train_mod.train(train_mod.parse_args(_args(tiny["dump"], tmp_path / "logged", *common,
                                               "--image-every", "1")))
    assert list((tmp_path / "logged" / "tb").iterdir())  # the images were logged
    quiet, logged = (torch.load(tmp_path / r / "checkpoint.pt", weights_only=True)["model"]
                     for r in ("quiet", "logged"))
    changed = [k for k, v in quiet.items() if not torch.equal(v, logged[k])]
    assert changed == []


def test_summary_written_when_stopped_by_nonfinite_steps(tiny, tmp_path, monkeypatch) -> None:
    monkeypatch.setattr(train_mod, "forward_losses", _poisoned(set(range(2, 100)), "loss"))
    out = tmp_path / "stop"
    args = train_mod.parse_args(_args(tiny["dump"], out, "--config", "baseline", "--steps", "10",
                                      "--max-nonfinite", "2", "--no-tensorboard"))
    with pytest.raises(train_mod.NonFiniteError):
        train_mod.train(args)
    summary = json.loads((out / "summary.json").read_text())
    assert summary["skipped_nonfinite"] == 2 and not summary["finished"]
    assert summary["step"] == 3


def test_nonfinite_matches_in_npz_do_not_crash_train(tiny, tmp_path) -> None:
    import shutil

    import numpy as np

    dump = tmp_path / "dump"
    shutil.copytree(tiny["dump"], dump)
    poisoned = 0
    for f in sorted(dump.glob("*/matches/*.npz")):
        with np.load(f) as z:
            arrays = dict(z)
        rows = np.flatnonzero(arrays["valid"][0])[:3]
        arrays["matches"][0, rows, 0] = np.nan
        arrays["matches"][1, :2, 3] = np.inf
        poisoned += len(rows) + int(arrays["valid"][1, :2].sum())
        np.savez(f, **arrays)
    assert poisoned > 0
    out = tmp_path / "run"
    # A subprocess: the crash this guards against is a segfault inside torch.
    res = subprocess.run([sys.executable, "-m", "examples.kitti.train",
                          *_args(dump, out, "--config", "mask", "--steps", "2",
                                 "--refine-steps", "1", "--no-tensorboard", "--no-augment")],
                         cwd=REPO, capture_output=True, text=True, timeout=300,
                         env={**os.environ, "OMP_NUM_THREADS": "1"})
    assert res.returncode == 0, res.stdout[-2000:] + res.stderr[-2000:]
    summary = json.loads((out / "summary.json").read_text())
    assert summary["skipped_nonfinite"] == 0 and summary["nonfinite_matches"] > 0


# --------------------------------------------------------------------------------------------
# runs that refuse to mix (item 4)


def _run(tiny, out: Path, *extra: str) -> dict:
    return train_mod.train(train_mod.parse_args(_args(tiny["dump"], out, "--config", "baseline",
                                                      "--no-tensorboard", *extra)))


@pytest.fixture(scope="module")
def two_steps(tiny, tmp_path_factory: pytest.TempPathFactory) -> Path:
    """A finished 2-step baseline run (copied by the tests that change it)."""
    out = tmp_path_factory.mktemp("two_steps") / "run"
    _run(tiny, out, "--steps", "2")
    return out


def _copy(run: Path, tmp_path: Path) -> Path:
    import shutil

    return Path(shutil.copytree(run, tmp_path / "run"))


def test_run_folder_records_settings(two_steps) -> None:
    s = json.loads((two_steps / "settings.json").read_text())
    assert s["config"] == "baseline" and s["lr"] == 1e-4 and s["batch_size"] == 2
    assert s["resnet"] == 18 and s["steps"] == 2 and os.path.isabs(s["data"])


@pytest.mark.parametrize("change", [("--lr", "1e-3"), ("--batch-size", "1"), ("--seed", "1"),
                                    ("--num-scales", "2"), ("--resnet", "34"),
                                    ("--config", "epipolar"), ("--depth-output", "log"),
                                    ("--depth-variant", "projected"),
                                    ("--multiview-depth", "off"),
                                    ("--valid-mask", "shared")])
def test_resume_refuses_changed_settings(tiny, two_steps, tmp_path, change) -> None:
    out = _copy(two_steps, tmp_path)
    before = (out / "history.jsonl").read_text()
    with pytest.raises(UserError, match=f"settings differ.*{change[0]}"):
        _run(tiny, out, "--steps", "3", "--resume", *change)
    assert (out / "history.jsonl").read_text() == before  # nothing written


def test_resume_from_another_directory_with_a_relative_data_path(tiny, tmp_path,
                                                                 monkeypatch) -> None:
    out = tmp_path / "run"
    monkeypatch.chdir(tiny["dump"].parent)
    train_mod.train(train_mod.parse_args(_args(Path(tiny["dump"].name), out, "--config",
                                               "baseline", "--no-tensorboard", "--steps", "1")))
    monkeypatch.chdir(tmp_path)  # the same data, now named by its absolute path
    summary = _run(tiny, out, "--steps", "2", "--resume")
    assert summary["step"] == 2


def test_resume_changed_data_is_refused(tiny, two_steps, tmp_path) -> None:
    import shutil

    out = _copy(two_steps, tmp_path)
    other = Path(shutil.copytree(tiny["dump"], tmp_path / "other_dump"))
    args = _args(other, out, "--config", "baseline", "--no-tensorboard", "--steps", "3",
                 "--resume")
    with pytest.raises(UserError, match="--data"):
        train_mod.train(train_mod.parse_args(args))


def test_resume_extends_steps_and_allows_named_changes(tiny, two_steps, tmp_path) -> None:
    out = _copy(two_steps, tmp_path)
    s = _run(tiny, out, "--steps", "3", "--resume")  # --steps may change: extend training
    assert s["finished"] and s["step"] == 3 and len(_history(out)) == 3
    s = _run(tiny, out, "--steps", "4", "--resume", "--lr", "1e-3", "--allow-changed", "lr")
    assert s["step"] == 4
    assert json.loads((out / "settings.json").read_text())["lr"] == 1e-3
    with pytest.raises(SystemExit):  # an unknown name is a usage error
        train_mod.parse_args(["--data", "x", "--allow-changed", "nope"])


def test_resume_without_checkpoint_is_an_error(tiny, tmp_path) -> None:
    with pytest.raises(UserError, match="no checkpoint"):
        _run(tiny, tmp_path / "fresh", "--steps", "1", "--resume")
    s = _run(tiny, tmp_path / "fresh", "--steps", "1", "--resume-if-exists")  # the demo's way
    assert s["finished"]
    s = _run(tiny, tmp_path / "fresh", "--steps", "2", "--resume-if-exists")
    assert s["step"] == 2 and len(_history(tmp_path / "fresh")) == 2


def test_fresh_run_into_used_folder_is_an_error(tiny, two_steps, tmp_path) -> None:
    out = _copy(two_steps, tmp_path)
    before = (out / "checkpoint.pt").read_bytes()
    with pytest.raises(UserError, match="--overwrite"):
        _run(tiny, out, "--steps", "1")
    assert (out / "checkpoint.pt").read_bytes() == before
    s = _run(tiny, out, "--steps", "1", "--overwrite")
    assert s["step"] == 1 and len(_history(out)) == 1


def test_stale_tmp_files_are_removed(tiny, two_steps, tmp_path, monkeypatch) -> None:
    from examples.kitti import checkpoint

    out = _copy(two_steps, tmp_path)
    dead = subprocess.run([sys.executable, "-c", "import os; print(os.getpid())"],
                          capture_output=True, text=True).stdout.strip()
    stale = out / f"checkpoint.pt.tmp.{dead}"
    stale.write_bytes(b"partial")
    _run(tiny, out, "--steps", "3", "--resume")
    assert not stale.exists()
    # A write that fails leaves no temporary file behind either.
    real_save = torch.save

    def failing_save(obj, f, *a, **k):  # type: ignore[no-untyped-def]
        real_save({"partial": torch.zeros(10)}, f)
        raise OSError(28, "No space left on device")

    monkeypatch.setattr(torch, "save", failing_save)
    with pytest.raises(OSError, match="space"):
        checkpoint.save({"x": 1}, out / "checkpoint.pt")
    assert not [p for p in out.iterdir() if ".tmp." in p.name]


def test_torn_history_line_is_tolerated(tiny, tmp_path) -> None:
    out = tmp_path / "run"
    _run(tiny, out, "--steps", "3", "--stop-at", "2")
    with open(out / "history.jsonl", "a") as f:
        f.write('{"step": 3, "stage": "ma')  # a write cut short by a kill
    s = _run(tiny, out, "--steps", "3", "--resume")
    assert s["finished"] and [h["step"] for h in _history(out)] == [1, 2, 3]


# --------------------------------------------------------------------------------------------
# user errors are one line (item 6)


def test_train_user_errors_are_one_line(tiny, tmp_path, capsys) -> None:
    assert train_mod.main(["--data", str(tmp_path / "nowhere"), "--out", str(tmp_path / "o"),
                           "--no-progress"]) == 2
    _one_line_error(capsys.readouterr().err, "nowhere")
    assert train_mod.main(_args(tiny["dump"], tmp_path / "o", "--resume", "--steps", "1")) == 2
    _one_line_error(capsys.readouterr().err, "no checkpoint")
    with pytest.raises(FileNotFoundError):  # --debug: the exception itself, with its traceback
        train_mod.main(["--data", str(tmp_path / "nowhere"), "--debug", "--no-progress"])
