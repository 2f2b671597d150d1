"""Committed results: provenance (gpsvwo.provenance), the manifest and docs/results.md."""

from __future__ import annotations

import importlib
import importlib.util
import json
import subprocess
import sys
from pathlib import Path

import pytest

from gpsvwo.provenance import (
    FIELDS,
    PROVENANCE_KEY,
    command_line,
    config_sha256,
    git_state,
    missing_fields,
    provenance,
)
from gpsvwo.run_config import load_config

REPO = Path(__file__).resolve().parents[1]


def _benchmarks():
    """``benchmarks.manifest`` and ``benchmarks.results_page``, imported from the checkout's
    ``benchmarks/`` folder (it is not installed)."""
    if "benchmarks" not in sys.modules:
        spec = importlib.util.spec_from_file_location(
            "benchmarks", REPO / "benchmarks" / "__init__.py",
            submodule_search_locations=[str(REPO / "benchmarks")])
        assert spec is not None and spec.loader is not None
        mod = importlib.util.module_from_spec(spec)
        sys.modules["benchmarks"] = mod
        spec.loader.exec_module(mod)
    return (importlib.import_module("benchmarks.manifest"),
            importlib.import_module("benchmarks.results_page"))


def _git(repo: Path, *args: str) -> str:
    return subprocess.run(["git", *args], cwd=repo, check=True, capture_output=True,
                          text=True).stdout.strip()


@pytest.fixture
def repo(tmp_path):
    """A git checkout with gpsvwo/, docs/ and benchmarks/results/, one commit."""
    if subprocess.run(["git", "--version"], capture_output=True).returncode != 0:
        pytest.skip("no git")
    r = tmp_path / "repo"
    for f in ("gpsvwo/core.py", "docs/page.md", "benchmarks/results/.keep"):
        (r / f).parent.mkdir(parents=True, exist_ok=True)
        (r / f).write_text("x\n")
    _git(r, "init", "-q")
    _git(r, "-c", "user.name=t", "-c", "user.email=t@t", "add", ".")
    _git(r, "-c", "user.name=t", "-c", "user.email=t@t", "commit", "-qm", "one")
    return r


def _commit(r: Path, msg: str) -> str:
    _git(r, "-c", "user.name=t", "-c", "user.email=t@t", "commit", "-qam", msg)
    return _git(r, "rev-parse", "HEAD")


# --------------------------------------------------------------------------- provenance
def test_provenance_has_every_field():
    p = provenance({"args": {"seed": 1}}, argv=["gpsvwo", "bench", "--out", "x y"])
    assert set(FIELDS) <= set(p)
    assert p["command"] == "gpsvwo bench --out 'x y'"
    for key in ("cpus", "arch", "python", "numpy", "scipy", "gtsam", "opencv"):
        assert key in p["machine"], key
    assert p["machine"]["numpy"] and p["machine"]["python"]
    assert p["date"].endswith("Z") and len(p["date"]) == 20
    if (REPO / ".git").exists():
        assert p["commit"] == _git(REPO, "rev-parse", "HEAD")
        assert missing_fields({PROVENANCE_KEY: p}) == []


def test_a_script_is_named_from_the_repository_root():
    script = REPO / "benchmarks" / "appendix_riccati.py"
    assert (command_line([str(script), "--seed", "2"], root=REPO)
            == "python benchmarks/appendix_riccati.py --seed 2")
    assert command_line([str(REPO / "gpsvwo" / "__main__.py"), "demo"], root=REPO) == "gpsvwo demo"


def test_the_config_hash_follows_the_configuration_not_its_key_order():
    base = load_config(None)
    assert config_sha256(base) == config_sha256(load_config(None))
    assert config_sha256({"a": 1, "b": [1, 2]}) == config_sha256({"b": [1, 2], "a": 1})
    assert config_sha256(base) != config_sha256(load_config({"backend": "smoother"}))
    assert config_sha256({"a": 1}) != config_sha256({"a": 1.5})


def test_missing_fields_names_what_a_record_lacks():
    assert missing_fields({}) == list(FIELDS)
    rec = {PROVENANCE_KEY: {**{f: "x" for f in FIELDS}, "dirty": False, "commit": None}}
    assert missing_fields(rec) == ["commit"]  # dirty: false is present, a None commit is not


def test_a_change_outside_the_results_makes_the_checkout_dirty(repo):
    assert git_state(repo)["dirty"] is False
    (repo / "benchmarks" / "results" / "new.json").write_text("{}\n")
    (repo / "docs" / "results.md").write_text("# page\n")
    assert git_state(repo)["dirty"] is False, "what a run writes itself does not count"
    (repo / "gpsvwo" / "core.py").write_text("y\n")
    st = git_state(repo)
    assert st["dirty"] is True and st["dirty_files"] == ["gpsvwo/core.py"]
    assert git_state(repo)["commit"] == _git(repo, "rev-parse", "HEAD")


# --------------------------------------------------------------------------- the manifest
def _entry(m, **kw):
    base = dict(name="x", group="G", what="a test", commands=("python benchmarks/t/x.py",),
                outputs=("x.json", "x.png"))
    base.update(kw)
    return m.Entry(**base)


def _write(results: Path, name: str, obj) -> None:
    (results / name).parent.mkdir(parents=True, exist_ok=True)
    (results / name).write_text(json.dumps(obj))


def test_every_committed_result_is_listed_and_carries_provenance_or_says_why():
    m, _ = _benchmarks()
    entries = m.load()
    assert len(entries) >= 25
    assert m.check(entries) == []


def test_the_check_fails_on_an_unlisted_file_or_an_unexplained_record(repo):
    m, _ = _benchmarks()
    results = repo / "benchmarks" / "results"
    (results / ".keep").unlink()
    _write(results, "x.json", {"value": 1})
    (results / "x.png").write_bytes(b"png")
    e = _entry(m)
    problems = m.check({"x": e}, results)
    assert len(problems) == 1 and "lacks provenance" in problems[0]
    e = _entry(m, provenance_incomplete="written before provenance existed")
    assert m.check({"x": e}, results) == []
    (results / "y.csv").write_text("1\n")
    assert [p.split(":")[0] for p in m.check({"x": e}, results)] == ["y.csv"]
    (results / "y.csv").unlink()
    (results / "x.png").unlink()
    assert "output x.png is missing" in m.check({"x": e}, results)[0]
    (results / "x.png").write_bytes(b"png")
    _write(results, "x.json", {PROVENANCE_KEY: provenance(None, root=repo), "value": 1})
    assert "remove provenance_incomplete" in m.check({"x": e}, results)[0]
    assert m.check({"x": _entry(m)}, results) == []


def test_a_record_from_a_dirty_checkout_is_reported(repo):
    m, _ = _benchmarks()
    results = repo / "benchmarks" / "results"
    (repo / "gpsvwo" / "core.py").write_text("uncommitted\n")
    _write(results, "x.json", {PROVENANCE_KEY: provenance(None, root=repo)})
    (results / "x.png").write_bytes(b"png")
    (results / ".keep").unlink()
    problems = m.check({"x": _entry(m)}, results)
    assert len(problems) == 1 and "uncommitted changes" in problems[0]


def test_an_entry_is_stale_when_its_code_changed_since_the_recorded_commit(repo):
    m, _ = _benchmarks()
    results = repo / "benchmarks" / "results"
    e = _entry(m)
    _write(results, "x.json", {PROVENANCE_KEY: provenance(None, root=repo)})
    (results / "x.png").write_bytes(b"png")
    st = m.state(e, results, repo)
    assert (st.provenance, st.stale, st.missing) == ("complete", False, [])
    (repo / "docs" / "page.md").write_text("a docs change\n")
    _commit(repo, "docs")
    assert m.state(e, results, repo).stale is False
    (repo / "gpsvwo" / "core.py").write_text("a code change\n")
    _commit(repo, "code")
    st = m.state(e, results, repo)
    assert st.stale is True and st.changed == ["gpsvwo/core.py"]
    _write(results, "x.json", {PROVENANCE_KEY: {**provenance(None, root=repo),
                                                "commit": "f" * 40}})
    assert m.state(e, results, repo).stale is None  # a commit this clone does not have


def test_the_path_language_of_the_manifest():
    m, page = _benchmarks()
    rec = {"a": {"b": [1.0, -3.0, 2.0]}, "runs": {"12km/x": {"v": 1}, "2km/x": {"v": 4}},
           "rows": [{"e": 1}, {"f": 2}, {"e": 5}]}
    assert m.resolve(rec, "a/b/1") == -3.0
    assert m.resolve(rec, "a/b|absmax") == -3.0
    assert m.resolve(rec, "a/b|range") == (-3.0, 2.0)
    assert m.resolve(rec, "runs/[12km/x]/v") == 1
    assert m.resolve(rec, "runs/*/v|sum") == 5
    assert m.resolve(rec, "rows/*/e") == [1, 5]  # the items without it are left out
    assert m.resolve(rec, "rows|len") == 3
    with pytest.raises(m.MissingValueError):
        m.resolve(rec, "a/c")
    with pytest.raises(m.MissingValueError):
        m.resolve(rec, "rows/*/g")
    assert page.fmt((-3.0, 2.0)) == "-3 – 2"
    assert page.fmt(0.123456789) == "0.1235"
    assert page.fmt([True, None]) == "yes / –"


def test_the_results_page_is_up_to_date():
    m, page = _benchmarks()
    committed = (REPO / "docs" / "results.md").read_text(encoding="utf-8")
    assert committed == page.build(m.load()), (
        "docs/results.md is out of date: run `python -m benchmarks page` and commit it")


def test_the_page_fails_on_a_figure_its_file_does_not_hold(tmp_path):
    m, page = _benchmarks()
    _write(tmp_path, "x.json", {"value": 1.5})
    ok = _entry(m, outputs=("x.json",), provenance_incomplete="old",
                figures=(("the value", "value", "m"),))
    assert "| the value | 1.5 m |" in "\n".join(page.entry_section(ok, tmp_path))
    bad = _entry(m, outputs=("x.json",), provenance_incomplete="old",
                 figures=(("a typo", "valeu", "m"),))
    with pytest.raises(m.ManifestError, match="a typo"):
        page.entry_section(bad, tmp_path)


def test_the_readme_quotes_the_suite_table_as_it_is():
    """The headline of README.md's status is the committed Table I's mean ratios, so that
    a regenerated suite cannot leave the README behind."""
    import re

    table = (REPO / "benchmarks" / "results" / "suite" / "table.md").read_text(encoding="utf-8")
    m = re.search(r"msckf \*\*([0-9.]+)\*\*.*smoother \*\*([0-9.]+)\*\*", table)
    assert m, "suite/table.md has no mean-ratio line"
    readme = (REPO / "README.md").read_text(encoding="utf-8")
    status = readme[readme.index("**Status.**"):readme.index("## Quickstart")]
    headline = next(ln for ln in status.split("\n- ") if ln.startswith("**Headline"))
    assert f"{m[1]} × the raw GPS's for the MSCKF and {m[2]} × for the smoother" in " ".join(
        headline.split()), headline
    bullets = [ln for ln in status.splitlines() if ln.startswith("- ")]
    assert 1 <= len(bullets) <= 6
