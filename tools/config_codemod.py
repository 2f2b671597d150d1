"""Rewrite code that reads the back-end configs' old attributes to the shared sections.

Driven by one table, :mod:`gpsvwo.config_renames` (``ATTRIBUTES``: old attribute -> new
attribute path; ``CONSTANTS``: old attribute -> module constant). Idempotent: a second run
changes nothing, so it can be run again on code written against the old names (a branch
merged later)::

    python tools/config_codemod.py [--check] [--no-ruff] [--exclude GLOB] PATH ...

PATH: files or folders (``*.py`` below them). What it rewrites:

* ``RECV.old`` -> ``RECV.new.path`` (``cfg.gps_sigma_m`` -> ``cfg.gps.sigma_m``), where RECV
  is a config: a name chain whose last name is ``cfg``, ``config``, ``msckf``, ``smoother``,
  ``backend_options``, ``section``, ``options`` (optionally with a ``_`` prefix or a
  ``_cfg`` / ``_config`` suffix), or a call ``SomethingConfig()``;
* ``RECV.old`` -> ``CONST`` for a key that became a constant (``cfg.joseph_form`` ->
  ``JOSEPH_FORM``), adding ``from MODULE import CONST`` to the file;
* a ``cfg = self.config`` line left unused once every read became a constant is deleted;
* keywords of ``MsckfConfig(...)`` / ``SmootherConfig(...)`` calls:
  ``MsckfConfig(init_yaw_error_deg=5.0)`` -> ``MsckfConfig(init=InitConfig(yaw_error_deg=5.0))``
  (and imports the section classes). A keyword that became a constant, or a call that also
  passes the new section, is left alone and reported: fix it by hand.

The receiver is recognized by its name, not its type: another object named like a config
whose field has an old name (a ``cfg: SynthConfig`` with ``pixel_sigma_px``) would be
rewritten too: such files are in ``SKIP_FILES`` (the synthetic drives), carry the line
``# config_codemod: skip-file``, or are given with ``--exclude``; look at what ``--check``
lists before writing. Attribute
access through strings (``getattr(cfg, "gps_sigma_m")``) and ``dataclasses.replace``
keywords are not rewritten: the run lists none left in this repository. After rewriting, the
imports it added are sorted with ``ruff check --select I --fix`` (``--no-ruff``: not). With
``--check`` nothing is written and the exit status is 1 when a file would change.
"""

from __future__ import annotations

import argparse
import ast
import io
import re
import subprocess
import sys
import tokenize
from collections.abc import Sequence
from pathlib import Path

sys.path.insert(0, str(Path(__file__).resolve().parents[1]))

from gpsvwo.config_renames import (  # noqa: E402  (after the path)
    ATTRIBUTES,
    CONSTANTS,
    LEGACY_RENAMED,
    SECTION_CLASSES,
)

_RECEIVER = re.compile(
    r"^_?(cfg|config|conf|msckf|smoother|backend_options|section|sec|options)$"
    r"|_(cfg|config)$"
)
_CLASSES = {"MsckfConfig": "msckf", "SmootherConfig": "smoother"}


def _offsets(text: str) -> list[int]:
    out, pos = [0], 0
    for line in text.splitlines(keepends=True):
        pos += len(line)
        out.append(pos)
    return out


def _receiver_start(toks: list[tokenize.TokenInfo], j: int) -> int | None:
    """Index of the first token of the config expression ending at ``toks[j]``, or None."""
    t = toks[j]
    if t.type == tokenize.NAME:
        if not _RECEIVER.search(t.string):
            return None
        while j >= 2 and toks[j - 1].string == "." and toks[j - 2].type == tokenize.NAME:
            j -= 2
        return j
    if (
        t.string == ")"
        and j >= 2
        and toks[j - 1].string == "("
        and toks[j - 2].type == tokenize.NAME
        and toks[j - 2].string.endswith("Config")
    ):
        return j - 2
    return None


def rewrite_attributes(text: str) -> tuple[str, set[tuple[str, str]]]:
    """The attribute rewrites; returns the new text and the (module, name) imports needed."""
    toks = [
        t
        for t in tokenize.generate_tokens(io.StringIO(text).readline)
        if t.type not in (tokenize.NL, tokenize.COMMENT)
    ]
    off = _offsets(text)
    edits: list[tuple[int, int, str]] = []
    imports: set[tuple[str, str]] = set()
    for i, t in enumerate(toks):
        if t.type != tokenize.NAME or i < 2 or toks[i - 1].string != ".":
            continue
        if t.string not in ATTRIBUTES and t.string not in CONSTANTS:
            continue
        start = _receiver_start(toks, i - 2)
        if start is None:
            continue
        a = off[t.start[0] - 1] + t.start[1]
        b = off[t.end[0] - 1] + t.end[1]
        if t.string in ATTRIBUTES:
            edits.append((a, b, ATTRIBUTES[t.string]))
        else:
            mod, const = CONSTANTS[t.string]
            s = toks[start]
            edits.append((off[s.start[0] - 1] + s.start[1], b, const))
            imports.add((mod, const))
    for a, b, new in sorted(edits, reverse=True):
        text = text[:a] + new + text[b:]
    return text, imports


def _call_name(node: ast.Call) -> str | None:
    f = node.func
    name = f.id if isinstance(f, ast.Name) else f.attr if isinstance(f, ast.Attribute) else None
    return name if name in _CLASSES else None


def _group(pairs: list[tuple[str, str]]) -> list[str]:
    """``[("init.min_fixes", "3"), ...]`` -> keywords ``["init=InitConfig(min_fixes=3)"]``."""
    tree: dict[str, dict[str, str]] = {}
    for path, src in pairs:
        sec, leaf = path.rsplit(".", 1)
        tree.setdefault(sec, {})[leaf] = src
    out = []
    for sec in [s for s in tree if "." not in s] + [
        s for s in tree if "." in s and s.split(".")[0] not in tree
    ]:
        kws = dict(tree[sec])
        for sub in [s for s in tree if s.startswith(f"{sec}.")]:
            kws[sub.split(".", 1)[1]] = _section_call(sub, tree[sub])
        if "." in sec:
            top, rest = sec.split(".", 1)
            out.append(f"{top}={_section_call(top, {rest: _section_call(sec, kws)})}")
        else:
            out.append(f"{sec}={_section_call(sec, kws)}")
    return out


def _section_call(sec: str, kws: dict[str, str]) -> str:
    cls = SECTION_CLASSES[sec][1]
    return f"{cls}({', '.join(f'{k}={v}' for k, v in kws.items())})"


def rewrite_calls(text: str, path: str) -> tuple[str, set[tuple[str, str]], list[str]]:
    """The constructor-keyword rewrites; returns the text, imports and what it left alone."""
    try:
        tree = ast.parse(text)
    except SyntaxError as e:
        return text, set(), [f"{path}: not parsed ({e})"]
    off = _offsets(text)
    edits: list[tuple[int, int, str]] = []
    imports: set[tuple[str, str]] = set()
    notes: list[str] = []
    for node in ast.walk(tree):
        if not isinstance(node, ast.Call) or _call_name(node) is None:
            continue
        section = _CLASSES[str(_call_name(node))]
        moved, const = [], []
        for kw in node.keywords:
            if kw.arg is None:
                continue
            if f"{section}.{kw.arg}" in LEGACY_RENAMED and kw.arg != "variant":
                moved.append(kw)
            elif kw.arg in CONSTANTS:
                const.append(kw.arg)
        if const:
            notes.append(f"{path}:{node.lineno}: {', '.join(const)}: now constants; edit by hand")
        if not moved:
            continue
        tops = {LEGACY_RENAMED[f"{section}.{kw.arg}"].split(".")[0] for kw in moved}
        if any(kw.arg in tops for kw in node.keywords):
            notes.append(f"{path}:{node.lineno}: passes a section and its old keys; by hand")
            continue

        def seg(n: ast.AST) -> str:
            a = off[n.lineno - 1] + n.col_offset  # type: ignore[attr-defined]
            b = off[n.end_lineno - 1] + n.end_col_offset  # type: ignore[attr-defined]
            return text[a:b]

        pairs = [(LEGACY_RENAMED[f"{section}.{kw.arg}"], seg(kw.value)) for kw in moved]
        for p, _ in pairs:
            for i in range(1, p.count(".") + 1):
                imports.add(SECTION_CLASSES[".".join(p.split(".")[:i])])
        keep = [seg(a) for a in node.args] + [seg(kw) for kw in node.keywords if kw not in moved]
        args = keep + _group(pairs)
        head = seg(node.func)
        col = node.col_offset + len(head) + 1
        one = f"{head}({', '.join(args)})"
        line_start = text.rfind("\n", 0, off[node.lineno - 1] + node.col_offset) + 1
        prefix_len = off[node.lineno - 1] + node.col_offset - line_start
        if prefix_len + len(one) <= 96:
            new = one
        else:
            new = f"{head}(" + (",\n" + " " * col).join(args) + ")"
        a = off[node.lineno - 1] + node.col_offset
        b = off[node.end_lineno - 1] + node.end_col_offset  # type: ignore[operator]
        edits.append((a, b, new))
    edits.sort(reverse=True)
    last = len(text) + 1
    for a, b, new in edits:
        if b > last:  # nested in a call already rewritten: next run
            continue
        text = text[:a] + new + text[b:]
        last = a
    return text, imports, notes


def add_imports(text: str, imports: set[tuple[str, str]]) -> str:
    """``from MODULE import NAME`` for every (module, name) not imported yet."""
    tree = ast.parse(text)
    have = {
        (n.module, a.asname or a.name)
        for n in tree.body
        if isinstance(n, ast.ImportFrom)
        for a in n.names
    }
    defined = {
        t.id
        for n in tree.body
        if isinstance(n, ast.Assign)
        for t in n.targets
        if isinstance(t, ast.Name)
    }
    need = sorted((m, n) for m, n in imports if (m, n) not in have and n not in defined)
    if not need:
        return text
    body_imports = [n for n in tree.body if isinstance(n, ast.Import | ast.ImportFrom)]
    lines = text.splitlines(keepends=True)
    at = body_imports[-1].end_lineno if body_imports else 0
    by_mod: dict[str, list[str]] = {}
    for m, n in need:
        by_mod.setdefault(m, []).append(n)
    new = [f"from {m} import {', '.join(ns)}\n" for m, ns in by_mod.items()]
    return "".join(lines[:at] + new + lines[at:])


def drop_unused_config_locals(text: str) -> str:
    """Delete ``cfg = self.config`` lines whose name a function no longer reads (every use
    became a constant)."""
    tree = ast.parse(text)
    dead: list[int] = []
    for fn in ast.walk(tree):
        if not isinstance(fn, ast.FunctionDef | ast.AsyncFunctionDef):
            continue
        for st in fn.body:
            if not (
                isinstance(st, ast.Assign)
                and len(st.targets) == 1
                and isinstance(st.targets[0], ast.Name)
                and isinstance(st.value, ast.Attribute)
                and isinstance(st.value.value, ast.Name)
                and st.value.value.id == "self"
                and st.value.attr == "config"
                and st.lineno == st.end_lineno
            ):
                continue
            name = st.targets[0].id
            used = any(
                isinstance(n, ast.Name) and n.id == name and isinstance(n.ctx, ast.Load)
                for n in ast.walk(fn)
            )
            if not used:
                dead.append(st.lineno)
    if not dead:
        return text
    lines = text.splitlines(keepends=True)
    return "".join(ln for i, ln in enumerate(lines, 1) if i not in set(dead))


def rewrite(text: str, path: str = "<text>") -> tuple[str, list[str]]:
    """The whole rewrite of one file's text; returns it and the notes."""
    text, imp1, notes = rewrite_calls(text, path)
    text, imp2 = rewrite_attributes(text)
    if imp2 and text != "":
        text = drop_unused_config_locals(text)
    return add_imports(text, imp1 | imp2), notes


#: Files whose ``cfg`` is not a back-end config although it has fields of the old names (the
#: synthetic drives' ``SynthConfig``: ``pixel_sigma_px``, ``gps_sigma_m``). A file can also
#: opt out with a line ``# config_codemod: skip-file``; ``--exclude`` adds more.
SKIP_FILES = ("gpsvwo/testing/drive.py", "tests/msckf_synth.py")
_PRAGMA = "# config_codemod: skip-file"


def _files(paths: list[str], exclude: Sequence[str] = ()) -> list[Path]:
    out: list[Path] = []
    for p in map(Path, paths):
        out += sorted(p.rglob("*.py")) if p.is_dir() else [p]
    here = Path(__file__).resolve()
    skip = (*SKIP_FILES, *exclude)
    return [
        f
        for f in out
        if f.resolve() != here
        and "config_renames" not in f.name
        and not any(f.as_posix().endswith(x) or f.match(x) for x in skip)
        and _PRAGMA not in f.read_text(encoding="utf-8")
    ]


def main(argv: list[str] | None = None) -> int:
    """Rewrite (or with ``--check`` only list) the files under the given paths."""
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("paths", nargs="+")
    ap.add_argument("--check", action="store_true", help="write nothing; exit 1 on a change")
    ap.add_argument("--no-ruff", action="store_true", help="do not sort the imports")
    ap.add_argument(
        "--exclude",
        action="append",
        default=[],
        metavar="GLOB",
        help="leave files matching GLOB alone (besides SKIP_FILES)",
    )
    args = ap.parse_args(argv)
    changed: list[Path] = []
    for f in _files(args.paths, args.exclude):
        old = f.read_text(encoding="utf-8")
        new, notes = rewrite(old, str(f))
        for n in notes:
            print(f"note: {n}", file=sys.stderr)
        if new != old:
            changed.append(f)
            if not args.check:
                f.write_text(new, encoding="utf-8")
    for f in changed:
        print(f"{'would rewrite' if args.check else 'rewrote'} {f}")
    if changed and not args.check and not args.no_ruff:
        subprocess.run(
            [
                sys.executable,
                "-m",
                "ruff",
                "check",
                "--select",
                "I",
                "--fix",
                "--quiet",
                *map(str, changed),
            ],
            check=False,
        )
    return 1 if (args.check and changed) else 0


if __name__ == "__main__":
    sys.exit(main())
