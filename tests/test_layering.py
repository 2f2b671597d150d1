"""The dependency arrows of docs/architecture.md, checked on the source's import statements."""

from __future__ import annotations

import ast
from pathlib import Path

import pytest

REPO = Path(__file__).resolve().parents[1]
CORE = {"gpsvwo", "gpsvwo.types", "gpsvwo.geometry", "gpsvwo.geodesy", "gpsvwo.alignment",
        "gpsvwo.camera", "gpsvwo.config", "gpsvwo.errors", "gpsvwo.testing"}


def imports_of(path: Path) -> set[str]:
    tree = ast.parse(path.read_text(encoding="utf-8"))
    out: set[str] = set()
    for node in ast.walk(tree):
        if isinstance(node, ast.Import):
            out.update(a.name for a in node.names)
        elif isinstance(node, ast.ImportFrom) and node.module and node.level == 0:
            out.add(node.module)
    return out


def files(pkg: str) -> list[Path]:
    return sorted((REPO / pkg).rglob("*.py"))


@pytest.mark.parametrize("pkg", ["frontend", "backends"])
def test_frontend_and_backends_use_only_the_core(pkg):
    for f in files(pkg):
        for mod in imports_of(f):
            if mod.split(".")[0] == "gpsvwo":
                assert mod in CORE, f"{f.relative_to(REPO)} imports {mod}"


def test_frontend_never_imports_backends():
    for f in files("frontend"):
        assert not any(m.split(".")[0] == "backends" for m in imports_of(f)), f


def test_core_readers_and_simulator_do_not_import_frontend_or_backends():
    allowed = {"pipeline.py", "cli.py", "run_config.py", "bench.py", "demo.py"}
    for f in files("gpsvwo"):
        rel = f.relative_to(REPO / "gpsvwo")
        # the CLI layer (cli.py and its *_command.py modules), the pipeline and the
        # evaluation code are the only places that tie the packages together
        if rel.name in allowed or rel.name.endswith("_command.py") or rel.parts[0] == "evaluation":
            continue
        for mod in imports_of(f):
            assert mod.split(".")[0] not in {"frontend", "backends"}, f"{rel} imports {mod}"
