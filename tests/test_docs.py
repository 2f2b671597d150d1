"""The documentation: generated pages are current, links resolve, snippets use the real API."""

from __future__ import annotations

import ast
import importlib.util
import re
from pathlib import Path

import pytest

import gpsvwo

REPO = Path(__file__).resolve().parents[1]
DOCS = REPO / "docs"


def _gen_docs():
    spec = importlib.util.spec_from_file_location("gen_docs", DOCS / "gen_docs.py")
    assert spec is not None and spec.loader is not None
    mod = importlib.util.module_from_spec(spec)
    spec.loader.exec_module(mod)
    return mod


@pytest.mark.parametrize("name", ["api.md", "config_reference.md"])
def test_generated_pages_are_up_to_date(name):
    text = _gen_docs().OUTPUTS[name]()
    committed = (DOCS / name).read_text(encoding="utf-8")
    assert committed == text, (f"docs/{name} is out of date: run `python docs/gen_docs.py` "
                               "and commit the result")


def test_api_reference_covers_every_public_name():
    text = (DOCS / "api.md").read_text(encoding="utf-8")
    for name in gpsvwo.__all__:
        if name != "__version__":
            assert f"### `{name}`" in text, name


def test_config_reference_covers_every_key():
    from gpsvwo.config_command import iter_keys
    from gpsvwo.run_config import Config

    text = (DOCS / "config_reference.md").read_text(encoding="utf-8")
    for k in iter_keys(Config):
        assert f"`{k.name}`" in text, k.path


def _markdown_files() -> list[Path]:
    return [REPO / "README.md", *sorted(DOCS.glob("*.md")), *sorted(REPO.glob("examples/*.md"))]


def test_relative_links_resolve():
    bad = []
    for f in _markdown_files():
        for target in re.findall(r"\]\(([^)#\s]+)(?:#[^)]*)?\)", f.read_text(encoding="utf-8")):
            if re.match(r"[a-z]+://", target):
                continue
            if not (f.parent / target).exists():
                bad.append(f"{f.relative_to(REPO)} -> {target}")
    assert not bad, bad


def test_the_index_lists_every_page():
    index = (DOCS / "README.md").read_text(encoding="utf-8")
    missing = [p.name for p in DOCS.glob("*.md") if p.name != "README.md"
               and f"]({p.name})" not in index]
    assert not missing


def _python_blocks(path: Path) -> list[str]:
    return re.findall(r"```python\n(.*?)```", path.read_text(encoding="utf-8"), re.S)


@pytest.mark.parametrize("page", ["README.md", "docs/getting_started.md"])
def test_snippets_compile_and_use_public_names(page):
    blocks = _python_blocks(REPO / page)
    assert blocks
    for code in blocks:
        tree = ast.parse(code)
        used = {n.attr for n in ast.walk(tree) if isinstance(n, ast.Attribute)
                and isinstance(n.value, ast.Name) and n.value.id == "gpsvwo"}
        assert used <= set(gpsvwo.__all__), used - set(gpsvwo.__all__)


def test_faq_answers_the_questions_of_the_issue():
    faq = (DOCS / "faq.md").read_text(encoding="utf-8").lower()
    for topic in ("constant velocity", "outage", "time offset", "camera model", "bayer",
                  "fisheye", "1.30"):
        assert topic in faq, topic
