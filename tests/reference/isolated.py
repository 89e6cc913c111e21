"""Run a snippet of test code in a fresh interpreter, so that a crash inside torch (a segfault,
rc 139) shows up as one failing test instead of killing the whole pytest session."""

from __future__ import annotations

import subprocess
import sys
import textwrap


def run_isolated(code: str, timeout: float = 300.0) -> str:
    """Run ``code`` with ``python -c``; assert it exits 0 and return its stdout."""
    proc = subprocess.run(
        [sys.executable, "-c", textwrap.dedent(code)],
        capture_output=True,
        text=True,
        timeout=timeout,
    )
    assert proc.returncode == 0, (
        f"exit code {proc.returncode} (negative: killed by signal {-proc.returncode})\n"
        f"stdout:\n{proc.stdout[-2000:]}\nstderr:\n{proc.stderr[-4000:]}"
    )
    return proc.stdout
