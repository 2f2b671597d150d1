"""``python -m benchmarks``: list, regenerate and check the committed results (manifest.yaml).

    python -m benchmarks [list]              # every entry: present, provenance, stale, runtime
    python -m benchmarks run NAME [NAME ...] # regenerate entries (run --all: all, in order)
    python -m benchmarks check               # what makes the committed results dishonest
    python -m benchmarks page [--check]      # write docs/results.md (--check: is it current?)

Run from the repository root. ``run`` executes the entry's commands one after the other in
this process's interpreter; the benchmarks that scale out do it themselves (the suite through
``gpsvwo bench --executor dask``, on a Dask ``LocalCluster`` or a scheduler given to it).
"""

from __future__ import annotations

import argparse
import sys

from .manifest import REPO, RESULTS, ManifestError, check, head_commit, load, run_entry, state
from .results_page import PAGE, build


def _list(names: list[str]) -> int:
    entries = load()
    head = head_commit()
    width = max(len(n) for n in entries)
    print(f"{'entry':{width}}  {'files':8}  {'provenance':10}  {'stale':5}  runtime")
    for name, e in entries.items():
        if names and name not in names:
            continue
        st = state(e, head=head)
        files = "present" if not st.missing else f"{len(st.missing)} gone"
        stale = {True: "yes", False: "no", None: "?"}[st.stale]
        print(f"{name:{width}}  {files:8}  {st.provenance:10}  {stale:5}  {st.runtime}")
        if names:
            print(f"  {e.what}\n  " + "\n  ".join(f"$ {c}" for c in e.commands))
            if e.needs:
                print(f"  needs: {e.needs}")
            if e.provenance_incomplete:
                print(f"  provenance incomplete: {e.provenance_incomplete}")
            for r, lack in st.lacking.items():
                if lack:
                    print(f"  {r} lacks {lack}")
            for r, cmd in st.other_command.items():
                print(f"  {r} was written by `{cmd}`, not by the command above")
            if st.changed:
                print("  changed since its commit: " + ", ".join(st.changed[:12])
                      + (" ..." if len(st.changed) > 12 else ""))
    print("\nstale: code under gpsvwo/, frontend/, backends/ or the entry's scripts changed "
          "since the recorded commit; ?: no provenance to tell. `python -m benchmarks list "
          "NAME` for the details of an entry, `python -m benchmarks run NAME` to regenerate.")
    return 0


def _run(names: list[str], run_all: bool, dry_run: bool) -> int:
    entries = load()
    if run_all:
        names = list(entries)
    unknown = [n for n in names if n not in entries]
    if unknown or not names:
        print(f"python -m benchmarks run: error: unknown entries {unknown} (known: "
              f"{', '.join(entries)})" if unknown else
              "python -m benchmarks run: error: name entries or give --all", file=sys.stderr)
        return 2
    from gpsvwo.provenance import git_state

    if git_state(REPO).get("dirty"):
        print("python -m benchmarks run: warning: the checkout has uncommitted changes; the "
              "records will say dirty: true (commit first for results to commit)",
              file=sys.stderr)
    reports = [run_entry(entries[n], dry_run=dry_run) for n in names]
    print()
    for r in reports:
        what = ", ".join(r.regenerated) if r.regenerated else r.message
        print(f"{r.name}: {'ok' if r.ok else 'NOT regenerated'} in {r.wall_s:.0f} s: {what}")
    return 0 if all(r.ok for r in reports) else 1


def _check() -> int:
    problems = check(load())
    for p in problems:
        print(p)
    print(f"{len(problems)} problem(s)")
    return 1 if problems else 0


def _page(check_only: bool) -> int:
    text = build(load())
    if check_only:
        current = PAGE.read_text(encoding="utf-8") if PAGE.is_file() else ""
        if current != text:
            print(f"{PAGE.relative_to(REPO)} is out of date: run `python -m benchmarks page`")
            return 1
        return 0
    PAGE.write_text(text, encoding="utf-8")
    print(f"wrote {PAGE.relative_to(REPO)} from {RESULTS.relative_to(REPO)}")
    return 0


def main(argv: list[str] | None = None) -> int:
    """The command line (see the module's docstring)."""
    ap = argparse.ArgumentParser(prog="python -m benchmarks", description=__doc__.splitlines()[0])
    sub = ap.add_subparsers(dest="cmd")
    p = sub.add_parser("list", help="the entries and their state (the default)")
    p.add_argument("names", nargs="*", help="only these, with their details")
    p = sub.add_parser("run", help="regenerate entries")
    p.add_argument("names", nargs="*")
    p.add_argument("--all", action="store_true", help="every entry, in the manifest's order")
    p.add_argument("--dry-run", action="store_true", help="print the commands only")
    sub.add_parser("check", help="unlisted files, missing outputs, provenance not explained")
    p = sub.add_parser("page", help="write docs/results.md")
    p.add_argument("--check", action="store_true", help="exit 1 if docs/results.md is stale")
    a = ap.parse_args(argv)
    try:
        if a.cmd == "run":
            return _run(a.names, a.all, a.dry_run)
        if a.cmd == "check":
            return _check()
        if a.cmd == "page":
            return _page(a.check)
        return _list(getattr(a, "names", []) or [])
    except ManifestError as e:
        print(f"python -m benchmarks: error: {e}", file=sys.stderr)
        return 1


if __name__ == "__main__":
    raise SystemExit(main())
