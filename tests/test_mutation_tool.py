"""The mutation script (tests/mutation.py) itself: its equivalent-mutant list names mutants that
exist, and ``--part K/N`` splits a module's mutants into disjoint shares that cover them all."""

from __future__ import annotations

import argparse
from pathlib import Path

import pytest

from tests import mutation

ROOT = Path(__file__).resolve().parents[1]


def test_every_equivalent_entry_names_a_mutant_of_todays_code() -> None:
    """Ids carry line and column: an edit above a listed mutant moves it, and its stale entry
    would then silently count nothing (or another mutant) as equivalent."""
    modules = sorted({key.split(":", 1)[0] for key in mutation.EQUIVALENT})
    assert modules, "no equivalent mutants listed"
    for module in modules:
        ids = {m.id for m in mutation.generate(module, (ROOT / module).read_text())}
        stale = sorted(k for k in mutation.EQUIVALENT if k.startswith(module + ":") and k not in ids)
        assert not stale, stale
    assert all(reason.strip() for reason in mutation.EQUIVALENT.values())


def _listed(capsys: pytest.CaptureFixture[str], *args: str) -> list[str]:
    assert mutation.main(["--module", "geomloss/pinhole.py", "--list", *args]) == 0
    lines = capsys.readouterr().out.splitlines()
    return [line.removesuffix("   [equivalent]") for line in lines[1:]]


def test_parts_are_disjoint_and_cover_the_module(capsys: pytest.CaptureFixture[str]) -> None:
    whole = _listed(capsys)
    parts = [_listed(capsys, "--part", f"{k}/3") for k in (1, 2, 3)]
    assert len(whole) > 10
    assert parts[0] == whole[0::3] and parts[1] == whole[1::3] and parts[2] == whole[2::3]
    assert sorted(sum(parts, [])) == sorted(whole)
    assert _listed(capsys, "--part", "1/1") == whole


@pytest.mark.parametrize("text", ["0/2", "3/2", "1", "a/b", "1/2/3", "-1/2"])
def test_bad_part_is_a_usage_error_naming_it(text: str,
                                             capsys: pytest.CaptureFixture[str]) -> None:
    with pytest.raises(SystemExit) as exc:
        mutation._part(text, argparse.ArgumentParser(prog="mutation.py"))
    assert exc.value.code == 2
    assert "--part" in capsys.readouterr().err
