"""The manifest of the committed results (``benchmarks/manifest.yaml``): entries, state, runs.

An entry names the files it writes under ``benchmarks/results/``, the commands that write
them, and the JSON records that carry their provenance (:mod:`gpsvwo.provenance`). Its state:

- **present**: every output is there (a glob matches at least one file);
- **provenance**: ``complete`` (every record has every :data:`gpsvwo.provenance.FIELDS`
  and was written from a clean checkout), ``dirty`` (written with uncommitted changes) or
  ``incomplete``;
- **stale**: the code changed since the recorded commit, i.e. ``git diff --name-only
  COMMIT HEAD -- PATHS`` lists a file, where PATHS are ``gpsvwo/``, ``frontend/``,
  ``backends/``, the folder of every ``benchmarks/`` script the commands run and the entry's
  ``code``. Committed changes only: a dirty record says so itself. ``None`` when it cannot
  tell (no provenance, or the commit is not in this clone).
"""

from __future__ import annotations

import fnmatch
import json
import math
import os
import shlex
import shutil
import subprocess
import sys
import time
from collections.abc import Mapping, Sequence
from dataclasses import dataclass, field
from pathlib import Path
from typing import Any

from gpsvwo.provenance import FIELDS, PROVENANCE_KEY, missing_fields

HERE = Path(__file__).resolve().parent
REPO = HERE.parent
RESULTS = HERE / "results"
MANIFEST = HERE / "manifest.yaml"
#: Paths every entry depends on (besides its scripts' folders and its ``code``).
DEFAULT_CODE: tuple[str, ...] = ("gpsvwo", "frontend", "backends")
_KEYS = {"group", "what", "commands", "collect", "outputs", "inputs", "records", "code", "needs",
         "runtime", "provenance_incomplete", "figures", "tables", "embed"}
_REQUIRED = ("group", "what", "commands", "outputs")


class ManifestError(ValueError):
    """The manifest is malformed, or names a value its results file does not hold."""


@dataclass(frozen=True)
class Entry:
    """One entry of the manifest (see the header of ``manifest.yaml``)."""

    name: str
    group: str
    what: str
    commands: tuple[str, ...]
    outputs: tuple[str, ...]
    inputs: tuple[str, ...] = ()
    records: tuple[str, ...] = ()
    code: tuple[str, ...] = ()
    needs: str | None = None
    runtime: str | None = None
    provenance_incomplete: str | None = None
    collect: Mapping[str, Any] | None = None
    figures: tuple[tuple[str, ...], ...] = ()
    tables: tuple[Mapping[str, Any], ...] = ()
    embed: tuple[Mapping[str, Any], ...] = ()

    def __post_init__(self) -> None:
        if not self.records:  # default: the JSON outputs
            object.__setattr__(self, "records", tuple(
                o for o in self.outputs if o.endswith(".json") and not _is_glob(o)))

    @property
    def code_paths(self) -> tuple[str, ...]:
        """The paths whose changes make the entry stale."""
        scripts: list[str] = []
        for cmd in self.commands:
            for tok in shlex.split(cmd):
                if tok.startswith("benchmarks/") and tok.endswith(".py"):
                    p = Path(tok)
                    scripts.append(str(p if p.parent == Path("benchmarks") else p.parent))
        return tuple(dict.fromkeys([*DEFAULT_CODE, *scripts, *self.code]))


def _strs(value: Any, where: str) -> tuple[str, ...]:
    if value is None:
        return ()
    if isinstance(value, str):
        return (value,)
    if not isinstance(value, list) or not all(isinstance(v, str) for v in value):
        raise ManifestError(f"{where}: expected a list of strings, got {value!r}")
    return tuple(value)


def load(path: Path = MANIFEST) -> dict[str, Entry]:
    """The entries of the manifest, in its order.

    Raises:
        ManifestError: unreadable or malformed, naming the entry and the key.
    """
    import yaml

    try:
        data = yaml.safe_load(path.read_text(encoding="utf-8"))
    except (OSError, yaml.YAMLError) as e:
        raise ManifestError(f"{path}: {e}") from None
    if not isinstance(data, Mapping) or not isinstance(data.get("entries"), Mapping):
        raise ManifestError(f"{path}: expected a mapping with an 'entries' mapping")
    out: dict[str, Entry] = {}
    for name, raw in data["entries"].items():
        where = f"{path.name}: entry {name!r}"
        if not isinstance(raw, Mapping):
            raise ManifestError(f"{where}: expected a mapping")
        unknown = set(raw) - _KEYS
        if unknown:
            raise ManifestError(f"{where}: unknown keys {sorted(unknown)} (valid: {sorted(_KEYS)})")
        missing = [k for k in _REQUIRED if not raw.get(k)]
        if missing:
            raise ManifestError(f"{where}: missing {missing}")
        outputs = _strs(raw["outputs"], f"{where}, outputs")
        bad = [p for p in (*outputs, *_strs(raw.get("inputs"), where)) if not _relative(p)]
        if bad:
            raise ManifestError(f"{where}: paths must be relative to benchmarks/results/: {bad}")
        records = _strs(raw.get("records"), f"{where}, records")
        figures = tuple(tuple(str(x) for x in f) for f in raw.get("figures") or ())
        for f in figures:
            if len(f) not in (3, 4):
                raise ManifestError(f"{where}: a figure is [label, path, unit(, format)], got {f}")
        tables = tuple(raw.get("tables") or ())
        for t in tables:
            if not isinstance(t, Mapping) or "rows" not in t or not all(
                    isinstance(c, list) and len(c) == 2 for c in t.get("columns") or [None]):
                raise ManifestError(f"{where}: a table is {{title, rows, columns: [[header, "
                                    f"path], ...]}}, got {t}")
        embed = tuple(raw.get("embed") or ())
        for em in embed:
            if not isinstance(em, Mapping) or em.get("file") not in outputs:
                raise ManifestError(f"{where}: embed {em} is not one of the outputs")
        collect = raw.get("collect")
        if collect is not None and not (isinstance(collect, Mapping)
                                        and {"from", "to", "files"} <= set(collect)):
            raise ManifestError(f"{where}: collect is {{from, to, files}}, got {collect}")
        out[str(name)] = Entry(
            name=str(name), group=str(raw["group"]), what=str(raw["what"]),
            commands=_strs(raw["commands"], f"{where}, commands"), outputs=outputs,
            inputs=_strs(raw.get("inputs"), f"{where}, inputs"), records=records,
            code=_strs(raw.get("code"), f"{where}, code"), needs=raw.get("needs"),
            runtime=None if raw.get("runtime") is None else str(raw["runtime"]),
            provenance_incomplete=raw.get("provenance_incomplete"), collect=collect,
            figures=figures, tables=tables, embed=embed)
    return out


def _relative(pattern: str) -> bool:
    return not (pattern.startswith("/") or ".." in pattern.split("/") or "\\" in pattern)


def _is_glob(pattern: str) -> bool:
    return any(c in pattern for c in "*?[")


def result_files(results: Path = RESULTS) -> list[str]:
    """Every file under ``results`` (relative, ``/``-separated), sorted."""
    return sorted(p.relative_to(results).as_posix() for p in results.rglob("*") if p.is_file())


def unlisted_files(entries: Mapping[str, Entry], results: Path = RESULTS) -> list[str]:
    """The files under ``results`` that no entry lists as an output or an input."""
    patterns = [p for e in entries.values() for p in (*e.outputs, *e.inputs)]
    return [f for f in result_files(results)
            if not any(fnmatch.fnmatchcase(f, p) for p in patterns)]


def missing_outputs(entry: Entry, results: Path = RESULTS) -> list[str]:
    """The outputs of ``entry`` that are absent (a glob that matches nothing counts)."""
    files = result_files(results) if results.is_dir() else []
    return [o for o in entry.outputs if not any(fnmatch.fnmatchcase(f, o) for f in files)]


def read_record(entry: Entry, name: str, results: Path = RESULTS) -> dict[str, Any] | None:
    """The JSON record ``name`` of ``entry`` (``None`` when absent).

    Raises:
        ManifestError: the file is not a JSON object.
    """
    path = results / name
    if not path.is_file():
        return None
    try:
        data = json.loads(path.read_text(encoding="utf-8"))
    except (OSError, ValueError) as e:
        raise ManifestError(f"{path}: not readable as JSON: {e}") from None
    if not isinstance(data, dict):
        raise ManifestError(f"{path}: expected a JSON object")
    return data


# --------------------------------------------------------------------------- paths into records
_REDUCE = {"max": max, "min": min, "sum": sum, "len": len,
           "absmax": lambda xs: max(xs, key=abs), "range": lambda xs: (min(xs), max(xs))}


def _segments(path: str) -> list[str]:
    segs, cur, depth = [], "", 0
    for ch in path:
        if ch == "[":
            depth += 1
            if depth == 1:
                continue
        elif ch == "]":
            depth -= 1
            if depth == 0:
                continue
        if ch == "/" and depth == 0:
            segs.append(cur)
            cur = ""
        else:
            cur += ch
    segs.append(cur)
    return segs


class MissingValueError(KeyError):
    """A path that does not resolve in a record."""


def resolve(record: Any, path: str) -> Any:
    """The value at ``path`` in ``record`` (the manifest's path language, see its header).

    Raises:
        MissingValueError: a key or index is not there (after a ``*``: in no item).
    """
    body, _, reduce = path.partition("|")
    values, many = [record], False
    for seg in _segments(body) if body else []:
        nxt: list[Any] = []
        for v in values:
            if seg == "*":
                many = True
                if isinstance(v, Mapping):
                    nxt.extend(v.values())
                elif isinstance(v, list):
                    nxt.extend(v)
                else:
                    raise MissingValueError(f"{path}: * over a {type(v).__name__}")
            elif isinstance(v, list) and seg.lstrip("-").isdigit() and -len(v) <= int(seg) < len(v):
                nxt.append(v[int(seg)])
            elif isinstance(v, Mapping) and seg in v:
                nxt.append(v[seg])
            elif not many:  # after a *, the items without it are left out
                raise MissingValueError(f"{path}: no key or item {seg!r}")
        if not nxt:
            raise MissingValueError(f"{path}: no item has {seg!r}")
        values = nxt
    value: Any = values if many else values[0]
    if not reduce:
        return value
    if reduce not in _REDUCE:
        raise ManifestError(f"{path}: unknown reduction |{reduce} (valid: {sorted(_REDUCE)})")
    if reduce == "len":
        return len(value)
    flat: list[float] = []
    for v in value if isinstance(value, list) else [value]:
        flat.extend(x for x in (v if isinstance(v, list) else [v])
                    if isinstance(x, int | float) and not isinstance(x, bool)
                    and math.isfinite(x))
    return _REDUCE[reduce](flat) if flat else None


# --------------------------------------------------------------------------- state
def _git(*args: str, repo: Path = REPO) -> subprocess.CompletedProcess[str]:
    return subprocess.run(["git", *args], cwd=repo, capture_output=True, text=True)


def head_commit(repo: Path = REPO) -> str | None:
    """``git rev-parse HEAD`` (``None`` outside a git checkout)."""
    try:
        out = _git("rev-parse", "HEAD", repo=repo)
    except OSError:
        return None
    if out.returncode != 0:
        return None
    return out.stdout.strip() or None


def changed_since(commit: str, paths: Sequence[str], repo: Path = REPO) -> list[str] | None:
    """The files under ``paths`` that differ between ``commit`` and HEAD (``None``: unknown
    commit, or no git)."""
    try:
        if _git("cat-file", "-e", f"{commit}^{{commit}}", repo=repo).returncode != 0:
            return None
        out = _git("diff", "--name-only", commit, "HEAD", "--", *paths, repo=repo)
    except OSError:
        return None
    return out.stdout.split() if out.returncode == 0 else None


@dataclass
class State:
    """What ``python -m benchmarks`` shows of an entry."""

    missing: list[str] = field(default_factory=list)
    #: record -> the provenance fields it lacks ([] when complete)
    lacking: dict[str, list[str]] = field(default_factory=dict)
    dirty: list[str] = field(default_factory=list)
    commits: list[str] = field(default_factory=list)
    #: record -> the recorded command, when it is none of the entry's commands
    other_command: dict[str, str] = field(default_factory=dict)
    stale: bool | None = None
    changed: list[str] = field(default_factory=list)
    runtime: str = ""

    @property
    def provenance(self) -> str:
        """``complete``, ``dirty``, ``incomplete`` or ``no record``."""
        if not self.lacking:
            return "no record"
        if any(self.lacking.values()):
            return "incomplete"
        return "dirty" if self.dirty else "complete"


def _fmt_s(seconds: float) -> str:
    if seconds < 90:
        return f"{seconds:.0f} s"
    if seconds < 5400:
        return f"{seconds / 60:.0f} min"
    return f"{seconds / 3600:.1f} h"


def runtime_text(entry: Entry, records: Mapping[str, Mapping[str, Any] | None]) -> str:
    """How long the entry takes: the provenance's wall/CPU time, else the manifest's
    ``runtime`` (a path into the record, or a text)."""
    for name, rec in records.items():
        prov = (rec or {}).get(PROVENANCE_KEY) or {}
        if isinstance(prov, Mapping) and prov.get("wall_s") is not None:
            cpu = prov.get("cpu_s")
            return (f"{_fmt_s(float(prov['wall_s']))} wall"
                    + (f", {_fmt_s(float(cpu))} CPU" if cpu is not None else "")
                    + f" (recorded in {name})")
    if entry.runtime is None:
        return "?"
    for name, rec in records.items():
        if rec is None:
            continue
        try:
            v = resolve(rec, entry.runtime)
        except (MissingValueError, ManifestError):
            continue
        if isinstance(v, int | float) and not isinstance(v, bool):
            return f"{_fmt_s(float(v))} wall (recorded in {name})"
    return "?" if " " not in entry.runtime else entry.runtime  # an unresolved path, or a text


def state(entry: Entry, results: Path = RESULTS, repo: Path = REPO,
          head: str | None = None) -> State:
    """The state of ``entry`` (see the module's docstring)."""
    st = State(missing=missing_outputs(entry, results))
    records = {r: read_record(entry, r, results) for r in entry.records}
    for name, rec in records.items():
        if rec is None:
            continue
        st.lacking[name] = missing_fields(rec)
        prov = rec.get(PROVENANCE_KEY) or {}
        if not isinstance(prov, Mapping):
            continue
        if prov.get("dirty"):
            st.dirty.append(name)
        if prov.get("commit"):
            st.commits.append(str(prov["commit"]))
        cmd = prov.get("command")
        if cmd and cmd not in entry.commands:
            st.other_command[name] = str(cmd)
    st.runtime = runtime_text(entry, records)
    head = head_commit(repo) if head is None else head
    if st.commits and head is not None and not any(st.lacking.values()):
        changed: set[str] = set()
        for c in dict.fromkeys(st.commits):
            if c == head:
                continue
            files = changed_since(c, entry.code_paths, repo)
            if files is None:
                return st  # unknown commit: stale stays None
            changed.update(files)
        st.stale, st.changed = bool(changed), sorted(changed)
    return st


# --------------------------------------------------------------------------- running
def command_argv(command: str) -> list[str]:
    """A manifest command as the argv to run: ``python`` is this interpreter and ``gpsvwo``
    its ``python -m gpsvwo``."""
    argv = shlex.split(command)
    if argv and argv[0] == "python":
        return [sys.executable, *argv[1:]]
    if argv and argv[0] == "gpsvwo":
        return [sys.executable, "-m", "gpsvwo", *argv[1:]]
    return argv


def _dates(entry: Entry, results: Path) -> dict[str, Any]:
    out: dict[str, Any] = {}
    for r in entry.records:
        rec = read_record(entry, r, results)
        prov = (rec or {}).get(PROVENANCE_KEY)
        out[r] = prov.get("date") if isinstance(prov, Mapping) else None
    return out


@dataclass
class RunReport:
    """What :func:`run_entry` did."""

    name: str
    ok: bool
    regenerated: list[str]
    wall_s: float
    message: str = ""


def run_entry(entry: Entry, results: Path = RESULTS, repo: Path = REPO,
              dry_run: bool = False, echo: Any = print) -> RunReport:
    """Run the commands of ``entry`` from ``repo``, then its ``collect``.

    Returns a report naming the records that now carry a new provenance (a script that finds
    no data exits 0 and writes nothing: then none is).
    """
    before = _dates(entry, results)
    t0 = time.perf_counter()
    for cmd in entry.commands:
        echo(f"$ {cmd}")
        if dry_run:
            continue
        env = dict(os.environ)
        env.setdefault("OPENBLAS_NUM_THREADS", "1")
        rc = subprocess.run(command_argv(cmd), cwd=repo, env=env).returncode
        if rc != 0:
            return RunReport(entry.name, False, [], time.perf_counter() - t0,
                             f"exit status {rc}: {cmd}")
    if entry.collect is not None and not dry_run:
        src, dst = Path(entry.collect["from"]), results / str(entry.collect["to"])
        dst.mkdir(parents=True, exist_ok=True)
        for pattern in entry.collect["files"]:
            found = sorted(src.glob(str(pattern)))
            if not found:
                return RunReport(entry.name, False, [], time.perf_counter() - t0,
                                 f"collect: nothing matches {src / str(pattern)}")
            for f in found:
                echo(f"copy {f} -> {dst / f.name}")
                shutil.copy2(f, dst / f.name)
    after = _dates(entry, results)
    new = [r for r in entry.records if after.get(r) and after[r] != before.get(r)]
    wall = time.perf_counter() - t0
    if dry_run:
        return RunReport(entry.name, True, [], wall, "dry run")
    if not new:
        return RunReport(entry.name, False, [], wall,
                         "no record was rewritten (missing data? the script's own output says)")
    return RunReport(entry.name, True, new, wall)


def check(entries: Mapping[str, Entry], results: Path = RESULTS) -> list[str]:
    """The problems that make the committed results dishonest or the manifest wrong.

    - a file under ``results`` that no entry lists;
    - an output that is missing;
    - a record without complete provenance whose entry does not say why
      (``provenance_incomplete``), or one with complete provenance whose entry still says it
      lacks it;
    - a record written from a dirty checkout.
    """
    problems = [f"{f}: in benchmarks/results/ but in no manifest entry (add it to "
                f"benchmarks/manifest.yaml)" for f in unlisted_files(entries, results)]
    for e in entries.values():
        problems += [f"{e.name}: output {o} is missing" for o in missing_outputs(e, results)]
        if not e.records:
            problems.append(f"{e.name}: no JSON record carries its provenance")
        for r in e.records:
            rec = read_record(e, r, results)
            if rec is None:
                continue
            lacking = missing_fields(rec)
            if lacking and not e.provenance_incomplete:
                problems.append(
                    f"{e.name}: {r} lacks provenance fields {lacking} (of {list(FIELDS)}) and "
                    "the manifest does not say why: regenerate it with `python -m benchmarks "
                    f"run {e.name}` or set provenance_incomplete")
            if not lacking and e.provenance_incomplete and all(
                    not missing_fields(read_record(e, x, results) or {}) for x in e.records):
                problems.append(f"{e.name}: every record carries its provenance now: remove "
                                "provenance_incomplete from the manifest")
            if not lacking and (rec.get(PROVENANCE_KEY) or {}).get("dirty"):
                problems.append(f"{e.name}: {r} was written from a checkout with uncommitted "
                                "changes: commit them and regenerate it")
    return problems
