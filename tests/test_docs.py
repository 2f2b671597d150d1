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
    from gpsvwo.commands.config import iter_keys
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


def test_no_page_or_docstring_points_at_the_maintainers_shared_folder():
    """A user's clone has no ../shared: what a page needs from it is written in docs/."""
    roots = [REPO / "README.md", REPO / "benchmarks" / "README.md", DOCS, REPO / "examples",
             REPO / "gpsvwo", REPO / "frontend", REPO / "backends"]
    suffixes = {".md", ".py", ".txt", ".yaml", ".yml", ".rst", ".toml"}
    files = [p for r in roots for p in ([r] if r.is_file() else sorted(r.rglob("*")))
             if p.is_file() and p.suffix in suffixes]
    assert len(files) > 50
    bad = [str(p.relative_to(REPO)) for p in files
           if "../shared" in p.read_text(encoding="utf-8", errors="replace")]
    assert not bad, bad


def test_gitignore_lists_every_default_output_folder():
    from gpsvwo.cli import command_parsers
    from gpsvwo.demo import DEMO_OUT

    ignored = {ln.strip().strip("/") for ln in (REPO / ".gitignore").read_text().splitlines()
               if ln.strip() and not ln.startswith("#")}
    defaults = {str(DEMO_OUT)}
    for p in command_parsers().values():
        for dest in ("out", "work"):
            if p.get_default(dest) is not None:
                defaults.add(str(p.get_default(dest)))
    assert "gpsvwo-demo" in defaults
    assert defaults <= ignored, defaults - ignored


def test_the_demo_footnote_points_at_a_section_that_exists():
    from gpsvwo.commands.demo import footnote
    from gpsvwo.demo import DEMO_DOC

    page, _, section = DEMO_DOC.partition(", section ")
    headings = re.findall(r"^#+ (.+)$", (REPO / page).read_text(encoding="utf-8"), re.M)
    assert section.strip('"') in headings
    assert DEMO_DOC in footnote()
