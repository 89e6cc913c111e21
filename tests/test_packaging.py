"""The built distributions: metadata from one version source, the library and nothing else."""

from __future__ import annotations

import shutil
import subprocess
import sys
import tarfile
import zipfile
from email.parser import Parser
from pathlib import Path

import pytest

import geomloss

REPO = Path(__file__).resolve().parents[1]
MODULES = sorted(p.relative_to(REPO).as_posix() for p in (REPO / "geomloss").rglob("*.py"))


@pytest.fixture(scope="module")
def dists(tmp_path_factory: pytest.TempPathFactory) -> dict[str, Path]:
    pytest.importorskip("setuptools", minversion="77")
    out = tmp_path_factory.mktemp("dist")
    # Build from a copy of what a clean clone holds at the root: the build writes build/ and
    # *.egg-info next to the sources, which must not race with a parallel test worker.
    src = tmp_path_factory.mktemp("src")
    for name in ("pyproject.toml", "README.md", "LICENSE", "MANIFEST.in"):
        shutil.copy(REPO / name, src / name)
    shutil.copytree(REPO / "geomloss", src / "geomloss",
                    ignore=shutil.ignore_patterns("__pycache__"))
    # The PEP 517 hooks of the project's own backend, without an isolated build environment
    # (CI has no index beyond the local one; the backend is already installed).
    code = ("import sys; from setuptools import build_meta as b; "
            "d = sys.argv[1]; s = b.build_sdist(d); w = b.build_wheel(d); print('DIST', s, w)")
    log = subprocess.run([sys.executable, "-c", code, str(out)], cwd=src, check=True,
                         capture_output=True, text=True).stdout
    names = next(ln for ln in log.splitlines() if ln.startswith("DIST ")).split()[1:]
    return {"sdist": out / names[0], "wheel": out / names[1]}


def test_wheel_metadata(dists: dict[str, Path]) -> None:
    with zipfile.ZipFile(dists["wheel"]) as z:
        names = z.namelist()
        meta_name = next(n for n in names if n.endswith(".dist-info/METADATA"))
        meta = Parser().parsestr(z.read(meta_name).decode())
    assert meta["Name"] == "geomloss-sfm"
    assert meta["Version"] == geomloss.__version__  # the one version source
    assert meta["License-Expression"] == "BSD-3-Clause"
    assert any(n.endswith("licenses/LICENSE") for n in names)
    classifiers = meta.get_all("Classifier")
    assert "Programming Language :: Python :: 3.10" in classifiers
    assert "Typing :: Typed" in classifiers
    assert meta["Requires-Python"] == ">=3.10"
    assert "geomloss/py.typed" in names
    assert sorted(n for n in names if n.endswith(".py")) == MODULES
    assert not any(n.startswith(("tests/", "examples/", "benchmarks/")) for n in names)


def test_sdist_is_the_library(dists: dict[str, Path]) -> None:
    with tarfile.open(dists["sdist"]) as t:
        root, *_ = t.getnames()
        names = [n.split("/", 1)[1] for n in t.getnames() if "/" in n]
    # Tests are not shipped: they need a clone (examples, references, the data generator).
    assert not any(n.startswith(("tests", "examples", "benchmarks", "docs")) for n in names)
    assert {"pyproject.toml", "README.md", "LICENSE", "geomloss/py.typed"} <= set(names)
    assert sorted(n for n in names if n.startswith("geomloss/") and n.endswith(".py")) == MODULES
    assert root == f"geomloss_sfm-{geomloss.__version__}"
