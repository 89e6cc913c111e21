"""The documentation's code runs, and the README shows the same code as the docs."""

from __future__ import annotations

import re
import runpy
from pathlib import Path

import pytest

ROOT = Path(__file__).resolve().parents[1]
QUICKSTART = ROOT / "docs" / "snippets" / "quickstart.py"


def test_quickstart_snippet_runs(capsys: pytest.CaptureFixture[str]) -> None:
    runpy.run_path(str(QUICKSTART), run_name="__main__")
    out = capsys.readouterr().out
    assert "loss" in out and "valid" in out


def test_readme_copy_of_quickstart_matches() -> None:
    readme = (ROOT / "README.md").read_text()
    assert QUICKSTART.read_text() in readme


def test_readme_quick_start_has_the_two_commands() -> None:
    readme = (ROOT / "README.md").read_text()
    block = readme.split("## Quick start", 1)[1].split("```bash", 1)[1].split("```", 1)[0]
    commands = [line for line in block.splitlines() if line and not line.startswith("#")]
    assert len(commands) == 2
    assert "examples.kitti.demo" in commands[0]
    assert "pytest" in commands[1]
    # .ci/run must call exactly the README's test command (after the shared setup).
    test_cmd = commands[1].split("&&")[-1].strip()
    ci = (ROOT / ".ci" / "run").read_text()
    assert re.search(rf"^{re.escape(test_cmd)}$", ci, flags=re.M), test_cmd


def test_every_docs_page_in_nav_exists() -> None:
    nav = (ROOT / "mkdocs.yml").read_text()
    for page in re.findall(r":\s*([\w/]+\.md)\s*$", nav, flags=re.M):
        assert (ROOT / "docs" / page).exists(), page
