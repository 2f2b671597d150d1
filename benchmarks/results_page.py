"""``docs/results.md``: every committed figure, read from its results file, with its provenance.

Built by ``python -m benchmarks page`` from ``benchmarks/manifest.yaml`` (which values of
which file to show) and the files under ``benchmarks/results/``; ``tests/test_results.py``
checks that the committed page is what this module builds. No number on the page is typed
by hand: each is a value of a file (rounded to 4 significant digits unless the manifest
gives a format), and the Markdown tables the benchmarks write are shown as they are.
"""

from __future__ import annotations

from collections.abc import Mapping
from pathlib import Path
from typing import Any

from gpsvwo.provenance import PROVENANCE_KEY, missing_fields

from .manifest import RESULTS, Entry, ManifestError, MissingValueError, read_record, resolve

PAGE = Path(__file__).resolve().parents[1] / "docs" / "results.md"

#: Where files written before provenance existed keep their date, command and commit.
_LEGACY = {
    "date": ("date", "when", "started", "machine/date", "invocations/0/machine_at_start/date"),
    "command": ("command", "suite/command"),
    "commit": ("git", "machine/git_commit/head", "machine/git_commit", "code_commit",
               "invocations/0/machine_at_start/git_commit"),
}


def fmt(value: Any, spec: str | None = None) -> str:
    """A value of a results file as the page shows it."""
    if value is None:
        return "–"
    if isinstance(value, bool):
        return "yes" if value else "no"
    if isinstance(value, int):
        return str(value)
    if isinstance(value, float):
        return format(value, spec or ".4g")
    if isinstance(value, tuple):  # a |range
        return f"{fmt(value[0], spec)} – {fmt(value[1], spec)}"
    if isinstance(value, list):
        return " / ".join(fmt(v, spec) for v in value)
    if isinstance(value, Mapping):
        return ", ".join(f"{k}: {fmt(v, spec)}" for k, v in value.items())
    return str(value).replace("|", "\\|").replace("\n", " ")


def _legacy(rec: Mapping[str, Any]) -> str:
    bits = []
    for what, paths in _LEGACY.items():
        for p in paths:
            try:
                v = resolve(rec, p)
            except MissingValueError:
                continue
            if isinstance(v, str | int | float) and not isinstance(v, bool) and str(v).strip():
                bits.append(f"{what} `{str(v).strip()}`" if what != "date" else f"date {v}")
                break
    return "; ".join(bits) if bits else "nothing"


def provenance_line(entry: Entry, name: str, rec: Mapping[str, Any]) -> str:
    """The provenance of the record ``name`` as one line of Markdown."""
    lacking = missing_fields(rec)
    if lacking:
        why = entry.provenance_incomplete or "no reason given"
        return (f"**provenance incomplete** ({why}): regenerate with `python -m benchmarks run "
                f"{entry.name}`. What `{name}` itself records: {_legacy(rec)}.")
    p = rec[PROVENANCE_KEY]
    m = p.get("machine") or {}
    libs = ", ".join(f"{k} {m[k]}" for k in ("numpy", "scipy", "gtsam", "opencv") if m.get(k))
    cost = ""
    if p.get("wall_s") is not None:
        cost = f", {p['wall_s']:.0f} s wall" + (
            f", {p['cpu_s']:.0f} s CPU" if p.get("cpu_s") is not None else "")
    load = m.get("load_average")
    return (f"commit `{str(p['commit'])[:12]}`{' (**dirty**)' if p.get('dirty') else ''}, "
            f"{p['date']}, `{p['command']}`, config sha256 `{str(p['config_sha256'])[:12]}`; "
            f"{m.get('cpus', '?')} CPUs {m.get('arch', '')}, Python {m.get('python', '?')}, "
            f"{libs}" + (f", load {load[0]:g}" if load else "") + cost)


def _figures(entry: Entry, rec: Mapping[str, Any], name: str) -> list[str]:
    if not entry.figures:
        return []
    lines = ["| figure | value |", "|---|---|"]
    for f in entry.figures:
        label, path, unit = f[0], f[1], f[2]
        try:
            v = resolve(rec, path)
        except MissingValueError as e:
            raise ManifestError(f"{entry.name}: figure {label!r}: {name} has no {e}") from None
        text = fmt(v, f[3] if len(f) > 3 else None)
        lines.append(f"| {label} | {text}{' ' + unit if unit and v is not None else ''} |")
    return lines


def _table(entry: Entry, table: Mapping[str, Any], rec: Mapping[str, Any],
           name: str) -> list[str]:
    try:
        rows = resolve(rec, str(table["rows"]))
    except MissingValueError as e:
        raise ManifestError(f"{entry.name}: table rows: {name} has no {e}") from None
    items = (list(rows.items()) if isinstance(rows, Mapping)
             else [(str(i + 1), r) for i, r in enumerate(rows)])
    cols = [(str(h), str(p)) for h, p in table["columns"]]
    found = [False] * len(cols)
    body = []
    for key, row in items:
        cells = []
        for j, (_, p) in enumerate(cols):
            try:
                v = resolve(row, p)
                found[j] = True
            except MissingValueError:
                v = None
            cells.append(fmt(v))
        body.append(f"| {fmt(key)} | " + " | ".join(cells) + " |")
    if items and not all(found):
        lost = [cols[j][1] for j in range(len(cols)) if not found[j]]
        raise ManifestError(f"{entry.name}: table {table.get('title')!r}: no row of {name} "
                            f"has {lost}")
    head = [f"{table.get('title', '')}:", "",
            "| | " + " | ".join(h for h, _ in cols) + " |",
            "|---|" + "---|" * len(cols)]
    return head + body


def _embed(em: Mapping[str, Any], results: Path) -> list[str]:
    path = results / str(em["file"])
    if not path.is_file():
        return [f"`{em['file']}` is not committed."]
    lines = path.read_text(encoding="utf-8").rstrip("\n").splitlines()
    if em.get("table_only"):
        return [ln for ln in lines if ln.startswith("|")]
    return ["####" + ln.lstrip("#") if ln.startswith("#") else ln for ln in lines]


def entry_section(entry: Entry, results: Path = RESULTS) -> list[str]:
    """The section of ``entry``: what, command, files, provenance, figures, tables."""
    out = [f"### `{entry.name}`", "", entry.what[0].upper() + entry.what[1:] + ".", ""]
    out.append("- Command: " + "; then ".join(f"`{c}`" for c in entry.commands))
    out.append("- Files: " + ", ".join(f"`{o}`" for o in entry.outputs)
               + " (in `benchmarks/results/`)")
    records = {r: read_record(entry, r, results) for r in entry.records}
    for name, rec in records.items():
        if rec is None:
            out.append(f"- `{name}`: not committed.")
        else:
            out.append(f"- Provenance of `{name}`: {provenance_line(entry, name, rec)}")
    out.append("")
    first = next(((n, r) for n, r in records.items() if r is not None), None)
    if first is not None:
        name, rec = first
        fig = _figures(entry, rec, name)
        if fig:
            out += [f"From `{name}`:", "", *fig, ""]
        for t in entry.tables:
            out += [*_table(entry, t, rec, name), ""]
    for em in entry.embed:
        out += [f"`{em['file']}`:", "", *_embed(em, results), ""]
    return out


def build(entries: Mapping[str, Entry], results: Path = RESULTS) -> str:
    """The whole page."""
    groups: dict[str, list[Entry]] = {}
    for e in entries.values():
        groups.setdefault(e.group, []).append(e)
    out = [
        "# Results",
        "",
        "<!-- Generated by `python -m benchmarks page` from benchmarks/manifest.yaml and the "
        "files under benchmarks/results/: do not edit. -->",
        "",
        "Every figure the project reports, read from the committed results file it comes from, "
        "with that file's provenance: the commit and command that wrote it, the hash of the "
        "effective configuration and the machine. How each benchmark works, what it costs "
        "and how to run it: [benchmarks/README.md](../benchmarks/README.md); "
        "`python -m benchmarks` lists the entries and whether each is stale, and `python -m "
        "benchmarks run NAME` regenerates one. Numbers are rounded to 4 significant digits "
        "(the files hold more); the Markdown tables are the files the benchmarks write, as "
        "they are. A file marked *provenance incomplete* comes from before provenance existed: "
        "its figures are what it holds, but which code made them is only what the file "
        "itself says.",
        "",
    ]
    for g, es in groups.items():
        out.append(f"- {g}: " + ", ".join(f"[`{e.name}`](#{e.name})" for e in es))
    out.append("")
    for g, es in groups.items():
        out += [f"## {g}", ""]
        for e in es:
            out += entry_section(e, results)
    return "\n".join(out).rstrip("\n") + "\n"
