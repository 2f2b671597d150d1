"""The dependency arrows of docs/architecture.md: import-linter's contracts in pyproject.toml,
by package prefix, and one namespace (``gpsvwo.frontend``, ``gpsvwo.backends``)."""

from __future__ import annotations

import ast
import importlib
import shutil
import subprocess
import sys
from pathlib import Path

import pytest

REPO = Path(__file__).resolve().parents[1]


_LINT = ("import sys\nsys.path.insert(0, sys.argv[1])\n"
         "from importlinter.cli import lint_imports\n"
         "sys.exit(lint_imports(config_filename=sys.argv[2], no_cache=True, no_logo=True))")


def _lint(root: Path, cwd: Path) -> subprocess.CompletedProcess[str]:
    """import-linter on the package under ``root``, in a subprocess (it reconfigures
    logging, which would silence the loggers of the tests that run after it)."""
    return subprocess.run([sys.executable, "-c", _LINT, str(root), str(REPO / "pyproject.toml")],
                          capture_output=True, text=True, cwd=cwd)


def test_the_import_contracts_hold(tmp_path):
    pytest.importorskip("importlinter")
    out = _lint(REPO, tmp_path)
    assert out.returncode == 0, out.stdout + out.stderr
    assert "2 kept, 0 broken" in out.stdout


def test_a_contract_breaks_on_an_import_up_the_layers(tmp_path):
    """The check above can fail: a copy of the package whose front-end imports the pipeline
    breaks the layers contract (and so would the real one)."""
    pytest.importorskip("importlinter")
    pkg = tmp_path / "src"
    # a copy with real folders in place of the links, as an installed package has
    shutil.copytree(REPO / "gpsvwo", pkg / "gpsvwo", symlinks=False,
                    ignore=shutil.ignore_patterns("__pycache__"))
    events = pkg / "gpsvwo" / "frontend" / "events.py"
    events.write_text(events.read_text() + "\nfrom gpsvwo.pipeline import Estimator  # noqa\n")
    out = _lint(pkg, tmp_path)
    assert out.returncode != 0
    assert "gpsvwo.frontend.events -> gpsvwo.pipeline" in out.stdout


def _imports(path: Path) -> set[str]:
    out: set[str] = set()
    for node in ast.walk(ast.parse(path.read_text(encoding="utf-8"))):
        if isinstance(node, ast.Import):
            out.update(a.name for a in node.names)
        elif isinstance(node, ast.ImportFrom) and node.module and node.level == 0:
            out.add(node.module)
    return out


def test_nothing_imports_the_folders_by_their_top_level_names():
    tracked = subprocess.run(["git", "ls-files", "*.py"], capture_output=True, text=True,
                             cwd=REPO).stdout.split()
    if not tracked:
        pytest.skip("not a git checkout")
    offenders = [(f, m) for f in tracked for m in _imports(REPO / f)
                 if m.split(".")[0] in {"frontend", "backends"}]
    assert offenders == []


@pytest.mark.parametrize("name", ["frontend", "backends"])
def test_the_folders_import_only_as_gpsvwo_subpackages(name, monkeypatch):
    """A module never exists twice under two names: ``import frontend`` from a source
    checkout is refused with the name to use."""
    assert importlib.import_module(f"gpsvwo.{name}").__name__ == f"gpsvwo.{name}"
    monkeypatch.syspath_prepend(str(REPO))
    monkeypatch.delitem(sys.modules, name, raising=False)
    with pytest.raises(ImportError, match=f"import gpsvwo.{name}, not {name}"):
        importlib.import_module(name)
