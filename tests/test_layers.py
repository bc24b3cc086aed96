"""The layering rule (pyproject.toml's import-linter contracts) holds, and would catch a break.

Import-linter reads the installed tree of ``stare``; the editable install maps the top-level
``schemas/`` and ``services/`` folders into it with an import hook that grimp cannot walk,
so the check runs on a copy laid out as a wheel lays it out (setuptools' ``package-dir``).
"""

from __future__ import annotations

import ast
import os
import shutil
import subprocess
import sys
import tomllib
from pathlib import Path

import pytest

ROOT = Path(__file__).resolve().parents[1]
LINT = Path(sys.executable).with_name("lint-imports")


def _config() -> dict:
    return tomllib.loads((ROOT / "pyproject.toml").read_text())


def _stage(into: Path) -> Path:
    """The package tree as installed: every ``package-dir`` folder copied to its import path."""
    mapping = _config()["tool"]["setuptools"]["package-dir"]
    for name, folder in sorted(mapping.items()):
        target = into.joinpath(*name.split("."))
        shutil.copytree(ROOT / folder, target, dirs_exist_ok=True,
                        ignore=shutil.ignore_patterns("__pycache__", "json"))
    return into


def _lint(tree: Path) -> subprocess.CompletedProcess:
    env = {**os.environ, "PYTHONPATH": str(tree)}
    return subprocess.run([str(LINT), str(ROOT / "pyproject.toml"), "--no-cache"], cwd=tree,
                          env=env, capture_output=True, text=True, timeout=300)


@pytest.fixture(scope="module")
def staged(tmp_path_factory) -> Path:
    if not LINT.exists():
        pytest.fail(f"{LINT} is missing: import-linter is a test dependency (pip install -e "
                    "'.[test]')")
    return _stage(tmp_path_factory.mktemp("installed"))


def test_the_contracts_hold(staged):
    result = _lint(staged)
    assert result.returncode == 0, result.stdout + result.stderr
    assert "broken" not in result.stdout.lower().replace("0 broken", "")


def _lint_with(staged: Path, tmp_path: Path, module: str, line: str) -> str:
    """lint-imports' output on a copy of the tree with ``line`` added to ``module``; the
    check must fail."""
    tree = shutil.copytree(staged, tmp_path / "tree")
    path = tree.joinpath(*module.split(".")).with_suffix(".py")
    path.write_text(path.read_text() + f"\n{line}  # noqa\n")
    result = _lint(tree)
    assert result.returncode != 0, result.stdout
    return result.stdout


def test_a_service_import_in_the_library_breaks_the_contracts(staged, tmp_path):
    out = _lint_with(staged, tmp_path, "stare.grammar.model", "import stare.services.launcher.run")
    assert "stare.grammar is not allowed to import stare.services" in out
    assert "The library never imports the shells" in out


def test_an_import_circle_breaks_the_contracts(staged, tmp_path):
    out = _lint_with(staged, tmp_path, "stare.vision.video", "import stare.vision.sources")
    assert "No cycles are allowed in stare.vision" in out


def test_every_package_folder_is_installed():
    """pyproject.toml lists the packages by hand (package-dir needs it): none may be missing."""
    config = _config()["tool"]["setuptools"]
    listed = set(config["packages"])
    found = set()
    for name, folder in config["package-dir"].items():
        for init in (ROOT / folder).rglob("__init__.py"):
            if "__pycache__" in init.parts:
                continue
            rel = init.parent.relative_to(ROOT / folder).parts
            found.add(".".join((name, *rel)))
    assert found == listed, f"missing: {sorted(found - listed)}, stale: {sorted(listed - found)}"


def test_no_private_name_is_re_exported():
    """A module's public names are its own: nothing imports a private name to pass it on."""
    offenders = []
    for folder in ("stare", "services", "schemas"):
        for path in (ROOT / folder).rglob("*.py"):
            for node in ast.walk(ast.parse(path.read_text())):
                if isinstance(node, ast.ImportFrom):
                    offenders += [f"{path.relative_to(ROOT)}:{node.lineno} {a.name}"
                                  for a in node.names
                                  if a.asname == a.name and a.name.startswith("_")]
    assert not offenders, offenders
