"""The built distributions: metadata from one version source; the wheel is the library, the sdist
the library and its own tests."""

from __future__ import annotations

import ast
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
# The test files the sdist ships (MANIFEST.in): those that need only geomloss, the "test" extra and
# tests/reference/. The others need examples/, docs/ or a clone (test_kitti_*, test_learning,
# test_docs, test_packaging).
SHIPPED_TESTS = sorted(f"tests/test_{name}.py" for name in (
    "checks", "consistency", "epipolar", "fuzz", "masks", "metrics_depth", "metrics_trajectory",
    "monodepth", "objective", "objective_shared", "photometric", "pinhole", "public_api", "se3",
    "trajectory_io", "warp",
))


@pytest.fixture(scope="module")
def dists(tmp_path_factory: pytest.TempPathFactory) -> dict[str, Path]:
    pytest.importorskip("setuptools", minversion="77")
    out = tmp_path_factory.mktemp("dist")
    # Build from a copy of what a clean clone holds at the root: the build writes build/ and
    # *.egg-info next to the sources, which must not race with a parallel test worker.
    src = tmp_path_factory.mktemp("src")
    for name in ("pyproject.toml", "README.md", "LICENSE", "MANIFEST.in"):
        shutil.copy(REPO / name, src / name)
    for name in ("geomloss", "tests"):  # MANIFEST.in picks the shipped tests out of tests/
        shutil.copytree(REPO / name, src / name, ignore=shutil.ignore_patterns("__pycache__"))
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


def test_sdist_is_the_library_and_its_tests(dists: dict[str, Path]) -> None:
    with tarfile.open(dists["sdist"]) as t:
        root, *_ = t.getnames()
        names = [m.name.split("/", 1)[1] for m in t.getmembers() if "/" in m.name and m.isfile()]
    assert not any(n.startswith(("examples", "benchmarks", "docs")) for n in names)
    assert {"pyproject.toml", "README.md", "LICENSE", "geomloss/py.typed"} <= set(names)
    assert sorted(n for n in names if n.startswith("geomloss/") and n.endswith(".py")) == MODULES
    assert root == f"geomloss_sfm-{geomloss.__version__}"
    # The library's tests, conftest and every NumPy reference; no other test file.
    reference = sorted(p.relative_to(REPO).as_posix() for p in (REPO / "tests/reference").rglob("*")
                       if p.is_file() and "__pycache__" not in p.parts)
    assert "tests/reference/common.py" in reference
    want = sorted(["tests/__init__.py", "tests/conftest.py", *SHIPPED_TESTS, *reference])
    assert sorted(n for n in names if n.startswith("tests/")) == want


def _imports_examples(node: ast.AST) -> bool:
    return any(
        (isinstance(n, ast.ImportFrom) and (n.module or "").split(".")[0] == "examples")
        or (isinstance(n, ast.Import) and any(a.name.split(".")[0] == "examples" for a in n.names))
        for n in ast.walk(node)
    )


@pytest.mark.parametrize("path", SHIPPED_TESTS)
def test_shipped_tests_import_examples_only_where_marked_needs_clone(path: str) -> None:
    # The sdist has no examples/: a shipped test that imports them must skip there. (The shipped
    # tests themselves are run from an unpacked sdist by hand, not here: minutes of CPU.)
    tree = ast.parse((REPO / path).read_text())
    assert not any(_imports_examples(n) for n in tree.body if not isinstance(n, ast.FunctionDef))
    for fn in (n for n in tree.body if isinstance(n, ast.FunctionDef) and _imports_examples(n)):
        marks = [ast.unparse(d) for d in fn.decorator_list]
        assert "needs_clone" in marks, f"{path}::{fn.name} imports examples: mark it needs_clone"
