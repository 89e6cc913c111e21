"""Fault test of the trainer: SIGKILL at random moments, resume, same result (issue 11, item 7).

A tiny training run (examples/kitti/train.py, a subprocess) is killed with SIGKILL several times
-- at seeded random moments (start-up, mid-step) and while it writes a checkpoint -- and resumed
each time with ``--resume-if-exists``. Afterwards the history equals an uninterrupted run's
exactly, the checkpoint loads safely and equals its weights, and no temporary file is left.

Slow (about a dozen trainer start-ups, a 190 MB checkpoint written every step): opt-in with
``GEOMLOSS_TEST_SLOW=1``, as the other slow end-to-end tests.
"""

from __future__ import annotations

import json
import os
import random
import signal
import subprocess
import sys
import time
from pathlib import Path

import pytest
import torch

pytest.importorskip("torchvision")
pytest.importorskip("cv2")

from examples.kitti import checkpoint  # noqa: E402
from tests.test_kitti_train import make_tiny_kitti  # noqa: E402

REPO = Path(__file__).resolve().parents[1]
STEPS = 5


def _cmd(dump: Path, out: Path) -> list[str]:
    return [sys.executable, "-m", "examples.kitti.train", "--data", str(dump), "--out", str(out),
            "--config", "mask", "--steps", str(STEPS), "--refine-steps", "2", "--resnet", "18",
            "--batch-size", "2", "--workers", "0", "--no-progress", "--no-tensorboard",
            "--ckpt-every", "1", "--resume-if-exists"]


def _tmp_files(out: Path) -> list[Path]:
    return [p for p in out.iterdir() if ".tmp." in p.name] if out.exists() else []


def _history(out: Path) -> list[dict]:
    return [json.loads(ln) for ln in (out / "history.jsonl").read_text().splitlines()]


def _kill_during_write(p: subprocess.Popen, out: Path, timeout: float = 900.0) -> bool:
    """SIGKILL ``p`` while a checkpoint's temporary file exists; False if it ended first."""
    t0 = time.monotonic()
    mine = out / f"checkpoint.pt.tmp.{p.pid}"  # not a file an earlier, killed process left
    while p.poll() is None and time.monotonic() - t0 < timeout:
        if mine.exists():
            p.send_signal(signal.SIGKILL)
            return True
        time.sleep(0.002)
    return False


@pytest.mark.slow
@pytest.mark.skipif(not os.environ.get("GEOMLOSS_TEST_SLOW"),
                    reason="slow (a dozen training start-ups): set GEOMLOSS_TEST_SLOW=1")
def test_sigkill_and_resume_equals_uninterrupted(tmp_path: Path) -> None:
    dump = make_tiny_kitti(tmp_path / "data")["dump"]
    env = {**os.environ, "OMP_NUM_THREADS": "1"}
    full = tmp_path / "full"
    t0 = time.monotonic()
    res = subprocess.run(_cmd(dump, full), cwd=REPO, env=env, capture_output=True, text=True,
                         timeout=1800)
    assert res.returncode == 0, res.stderr[-3000:]
    wall = time.monotonic() - t0  # the random moments scale with this machine's speed

    part = tmp_path / "part"
    rng = random.Random(2024)
    kills, during_write, log = 0, 0, []
    for attempt in range(12):
        p = subprocess.Popen(_cmd(dump, part), cwd=REPO, env=env, stdout=subprocess.DEVNULL,
                             stderr=subprocess.PIPE, text=True)
        if kills < 4:
            if kills % 2 == 0:
                killed = _kill_during_write(p, part)
                during_write += killed
            else:
                try:
                    p.wait(timeout=rng.uniform(0.2, 0.9) * wall)
                    killed = False
                except subprocess.TimeoutExpired:
                    p.send_signal(signal.SIGKILL)
                    killed = True
            kills += killed
        _, err = p.communicate(timeout=1800)
        log.append((attempt, p.returncode))
        if p.returncode == 0:
            break
        assert p.returncode == -signal.SIGKILL, err[-3000:]
        # Whatever the moment, what is on disk is a loadable checkpoint (or none yet).
        if (part / "checkpoint.pt").exists():
            ckpt = checkpoint.load(part / "checkpoint.pt")
            assert 1 <= ckpt["step"] <= STEPS
    assert log[-1][1] == 0, log
    assert kills >= 3 and during_write >= 1, log
    assert _history(part) == _history(full)  # every loss term of every step, exactly
    a = checkpoint.load(full / "checkpoint.pt")["model"]
    b = torch.load(part / "checkpoint.pt", weights_only=True)["model"]
    assert a.keys() == b.keys() and all(torch.equal(a[k], b[k]) for k in a)
    assert _tmp_files(part) == []
    assert json.loads((part / "summary.json").read_text())["finished"]
