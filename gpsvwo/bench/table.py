"""Table I and the goals: the bench's results as Markdown tables with the paper's goals checked."""

from __future__ import annotations

import logging
import math
from collections.abc import Callable, Iterable, Mapping
from dataclasses import dataclass
from typing import Any

from gpsvwo.bench.jobs import _finished
from gpsvwo.bench.plots import method_label
from gpsvwo.bench.spec import (
    BACKEND_COLUMNS,
    GOAL_RATIO,
    PAPER_RATIO,
    SUITE_KM,
    SUITE_MIN_SEQUENCES,
    VARIANT_LABELS,
    VARIANTS,
)
from gpsvwo.errors import ConfigError

log = logging.getLogger("gpsvwo.bench")


# --------------------------------------------------------------------------- table and goals
@dataclass(frozen=True)
class GoalCheck:
    """One of the issue's goals, checked on a results set.

    Attributes:
        name: the goal.
        status: ``met``, ``missed`` or ``not evaluated``.
        detail: the numbers behind the status.
    """

    name: str
    status: str
    detail: str


def _num(x: Any) -> float | None:
    if isinstance(x, int | float) and not isinstance(x, bool) and math.isfinite(x):
        return float(x)
    return None


#: the ATE metrics of a table: ``se3`` (Table I, the shape) or ``none`` (in E, the absolute
#: error a user of the output sees): (run metric, GPS metric of the sequence, description)
ATE_KEYS: dict[str, tuple[str, str, str]] = {
    "se3": ("ate_rmse_m", "gps_ate_rmse_m", "SE(3)-aligned RMSE"),
    "none": ("ate_rmse_unaligned_m", "gps_ate_rmse_unaligned_m",
             "RMSE in E without any alignment"),
}


#: the footnote of an ATE cell whose SE(3) alignment fell back to 4-DoF
#: (:func:`gpsvwo.alignment.align_for_ate`)
FALLBACK_NOTE = ("4-DoF-aligned (yaw + translation): the geometry leaves the SE(3) "
                 "alignment's rotation about the direction of travel undetermined "
                 "(docs/evaluation.md)")


#: where ``results.json`` keeps the goals of each alignment
GOALS_KEY: dict[str, str] = {"se3": "goals", "none": "goals_in_E"}


def _ate_keys(alignment: str) -> tuple[str, str, str]:
    if alignment not in ATE_KEYS:
        raise ConfigError(f"bench: alignment must be one of {sorted(ATE_KEYS)}, "
                          f"got {alignment!r}")
    return ATE_KEYS[alignment]


class _Index:
    """Lookups over a results dict: ATE per (sequence, backend, variant), failures, ..."""

    def __init__(self, results: Mapping[str, Any], alignment: str = "se3") -> None:
        self.ate_key, self.gps_key, _ = _ate_keys(alignment)
        self.sequences: list[Mapping[str, Any]] = list(results.get("sequences") or [])
        self.runs: dict[tuple[str, str, str], Mapping[str, Any]] = {
            (str(r["sequence"]), str(r["backend"]), str(r["variant"])): r
            for r in results.get("runs") or []}
        self.backends: list[str] = list(results.get("backends") or
                                        dict.fromkeys(k[1] for k in self.runs))
        self.variants: list[str] = list(results.get("variants") or
                                        dict.fromkeys(k[2] for k in self.runs))

    def run(self, sid: str, backend: str, variant: str) -> Mapping[str, Any] | None:
        return self.runs.get((sid, backend, variant))

    def ate(self, sid: str, backend: str, variant: str) -> float | None:
        r = self.run(sid, backend, variant)
        if r is None or r.get("status") != "ok":
            return None
        return _num((r.get("metrics") or {}).get(self.ate_key))

    def gps(self, seq: Mapping[str, Any]) -> float | None:
        v = _num(seq.get(self.gps_key))
        if v is None:  # fall back on a run's own GPS ATE
            for (sid, _, _), r in self.runs.items():
                if sid == seq["id"] and r.get("status") == "ok":
                    v = _num((r.get("metrics") or {}).get(self.gps_key))
                    if v is not None:
                        break
        return v

    def requested(self, backend: str, variant: str) -> bool:
        return backend in self.backends and variant in self.variants


def _complete(pairs: Iterable[tuple[float | None, float | None]]) -> list[tuple[float, float]]:
    return [(a, b) for a, b in pairs if a is not None and b is not None]


def _ratio_of_means(pairs: Iterable[tuple[float | None, float | None]]) -> float | None:
    """mean(b) / mean(a) over the pairs where both are present (None when there are none)."""
    both = _complete(pairs)
    if not both:
        return None
    den = sum(a for a, _ in both)
    return None if den <= 0 else sum(b for _, b in both) / den


def _mean(xs: Iterable[float | None]) -> tuple[float | None, int]:
    vals = [x for x in xs if x is not None]
    return (sum(vals) / len(vals) if vals else None), len(vals)


def _goal_rows(ix: _Index) -> tuple[list[Mapping[str, Any]], str]:
    sim = [s for s in ix.sequences if not s.get("real")]
    if sim:
        return sim, f"{len(sim)} simulated sequence{'s' if len(sim) != 1 else ''}"
    # real rows: those without ground truth cannot count for or against an ATE goal
    rows = [s for s in ix.sequences if s.get("gps_ate_error") != "no ground truth"]
    return rows, f"{len(rows)} sequence{'s' if len(rows) != 1 else ''} with ground truth"


def evaluate_goals(results: Mapping[str, Any], alignment: str = "se3") -> list[GoalCheck]:
    """The issue's goals, checked honestly on ``results`` (simulated rows, else all rows).

    ``alignment`` chooses the ATE: ``se3`` (Table I, the default) or ``none`` (in E, against
    the GPS fixes' own error in E; ``VWO`` is then the odometry placed in E by the initial
    alignment).

    * the mean ATE ratio GPS-VWO / GPS (mean of GPS-VWO over mean of GPS, as the paper's
      0.48) is at most 0.4, for every requested back-end;
    * GPS-VWO < GPS-VWO-fixed < VWO on every sequence, for every back-end that ran all three;
    * the smoother's GPS-VWO ATE is at most the filter's on every sequence;
    * the suite itself: at least 6 simulated sequences of 2-12 km with an outage case and a
      noisy-GPS case (not evaluated on a set without simulated sequences).

    A failed run needed by a goal makes it ``missed``; a goal whose runs were not requested
    is ``not evaluated``.
    """
    ix = _Index(results, alignment)
    rows, where = _goal_rows(ix)
    goals: list[GoalCheck] = []

    # 1. mean ratio
    name = f"mean ATE ratio GPS-VWO / GPS <= {GOAL_RATIO} (paper {PAPER_RATIO})"
    parts, ok = [], True
    backends = [b for b in ix.backends if ix.requested(b, "gps-vwo")]
    for b in backends:
        pairs = [(ix.gps(s), ix.ate(str(s["id"]), b, "gps-vwo")) for s in rows]
        n_failed = sum(1 for _, e in pairs if e is None)
        ratio = _ratio_of_means(pairs)
        if n_failed or ratio is None:
            ok = False
            parts.append(f"{b}: failed on {n_failed} of {len(rows)}")
            continue
        ok &= ratio <= GOAL_RATIO
        parts.append(f"{b} {ratio:.2f}")
    if not backends or not rows:
        goals.append(GoalCheck(name, "not evaluated", "no GPS-VWO run"))
    else:
        goals.append(GoalCheck(name, "met" if ok else "missed", "; ".join(parts) + f" ({where})"))

    # 2. ordering
    name = "GPS-VWO < GPS-VWO-fixed < VWO on every sequence"
    full = [b for b in ix.backends if all(ix.requested(b, v) for v in VARIANTS)]
    if not full or not rows:
        goals.append(GoalCheck(name, "not evaluated", "needs all three variants"))
    else:
        parts, ok = [], True
        for b in full:
            bad: list[str] = []
            for s in rows:
                sid = str(s["id"])
                a, f, w = (ix.ate(sid, b, "gps-vwo"), ix.ate(sid, b, "gps-vwo-fixed"),
                           ix.ate(sid, b, "vwo"))
                if a is None or f is None or w is None or not a < f < w:
                    bad.append(sid)
            ok &= not bad
            parts.append(f"{b} {len(rows) - len(bad)}/{len(rows)}"
                         + (f" (not on {', '.join(bad)})" if bad else ""))
        goals.append(GoalCheck(name, "met" if ok else "missed", "; ".join(parts)))

    # 3. smoother <= filter
    name = "smoother <= filter (GPS-VWO ATE on every sequence)"
    if not (ix.requested("smoother", "gps-vwo") and ix.requested("msckf", "gps-vwo")) or not rows:
        goals.append(GoalCheck(name, "not evaluated", "needs GPS-VWO on both msckf and "
                               "smoother"))
    else:
        worse: list[str] = []
        failed: list[str] = []
        for s in rows:
            sid = str(s["id"])
            sm, fi = ix.ate(sid, "smoother", "gps-vwo"), ix.ate(sid, "msckf", "gps-vwo")
            if sm is None or fi is None:
                failed.append(sid)
            elif sm > fi:
                worse.append(sid)
        detail = f"{len(rows) - len(worse) - len(failed)}/{len(rows)}"
        if worse:
            detail += f"; smoother worse on {', '.join(worse)}"
        if failed:
            detail += f"; failed on {', '.join(failed)}"
        goals.append(GoalCheck(name, "missed" if worse or failed else "met", detail))

    # 4. the suite
    name = (f"suite: >= {SUITE_MIN_SEQUENCES} simulated sequences of {SUITE_KM[0]:.0f}-"
            f"{SUITE_KM[1]:.0f} km with outage and noisy-GPS cases")
    sim = [s for s in ix.sequences if not s.get("real")]
    if not sim:  # a real-only set (the suite's table_real.md, real KAIST): not a suite
        goals.append(GoalCheck(name, "not evaluated", "no simulated sequence"))
        return goals
    kms = [_num(s.get("length_km")) for s in sim]
    in_range = sum(1 for k in kms if k is not None and SUITE_KM[0] <= k <= SUITE_KM[1])
    outage = any(s.get("outages_ns") for s in sim)
    noisy = any(s.get("scenario") == "noisy-gps" or (_num(s.get("gps_ate_rmse_m")) or 0) >= 15
                for s in sim)
    ok = in_range >= SUITE_MIN_SEQUENCES and in_range == len(sim) and outage and noisy
    goals.append(GoalCheck(name, "met" if ok else "missed",
                           f"{len(sim)} simulated, {in_range} of {SUITE_KM[0]:.0f}-"
                           f"{SUITE_KM[1]:.0f} km, outage case {'yes' if outage else 'no'}, "
                           f"noisy-GPS case {'yes' if noisy else 'no'}"))
    return goals


def _fmt(x: float | None, fmt: str = ".2f") -> str:
    return "–" if x is None else f"{x:{fmt}}"


Cell = tuple[str, float | None]
ColFn = Callable[[Mapping[str, Any]], Cell]


class _Table:
    """The columns and cells of one :func:`build_table`; footnotes gather in ``notes``
    (message -> number) in the order the cells are made."""

    def __init__(self, results: Mapping[str, Any], alignment: str) -> None:
        self.ix = _Index(results, alignment)
        self.alignment = alignment
        backends = self.ix.backends
        self.primary = "msckf" if "msckf" in backends else (backends[0] if backends else "msckf")
        self.notes: dict[str, int] = {}
        self.gv_backends = list(BACKEND_COLUMNS) + [b for b in backends
                                                    if b not in BACKEND_COLUMNS]
        self.cols, self.ate_cols = self._columns()

    def _note(self, msg: str) -> int:
        return self.notes.setdefault(msg, len(self.notes) + 1)

    def cell(self, sid: str, b: str, v: str) -> Cell:
        """An ATE cell: the value, ``× [k]`` (failed), ``n/a [k]`` or ``–`` (not run)."""
        r = self.ix.run(sid, b, v)
        if r is None:
            return "–", None
        if r.get("status") != "ok" and _finished(r):
            return f"n/a [{self._note('finished; no ground truth, so no ATE')}]", None
        if r.get("status") != "ok":
            return f"× [{self._note(str(r.get('error') or 'failed'))}]", None
        m = r.get("metrics") or {}
        val = _num(m.get(self.ix.ate_key))
        if (self.alignment == "se3" and val is not None
                and m.get("ate_alignment") not in (None, "se3")):
            return f"{_fmt(val)} [{self._note(FALLBACK_NOTE)}]", val
        return _fmt(val), val

    def metric(self, sid: str, b: str, key: str) -> float | None:
        """A runtime metric of the back-end's GPS-VWO run (or the next variant that ran)."""
        for v in ("gps-vwo", *reversed(VARIANTS)):
            r = self.ix.run(sid, b, v)
            if r is not None and _finished(r):
                return _num((r.get("metrics") or {}).get(key))
        return None

    def gps(self, s: Mapping[str, Any]) -> Cell:
        """The raw GPS cell of a sequence."""
        text, val = _gps_cell(self.ix, s, self.notes)
        if self.alignment == "se3" and val is not None and s.get("gps_ate_alignment") not in (
                None, "se3"):
            text += f" [{self._note(FALLBACK_NOTE)}]"
        return text, val

    def _columns(self) -> tuple[list[tuple[str, ColFn]], int]:
        def ate_col(b: str, v: str) -> ColFn:
            return lambda s: self.cell(str(s["id"]), b, v)

        def runtime_col(b: str, key: str) -> ColFn:
            def fn(s: Mapping[str, Any]) -> Cell:
                x = self.metric(str(s["id"]), b, key)
                return _fmt(x, ".1f"), x
            return fn

        primary, backends = self.primary, self.ix.backends
        cols: list[tuple[str, ColFn]] = [("GPS", self.gps)]
        for v in ("vwo", "gps-vwo-fixed"):
            cols.append((VARIANT_LABELS[v] if primary == "msckf" else method_label(primary, v),
                         ate_col(primary, v)))
        for b in self.gv_backends:
            cols.append((method_label(b, "gps-vwo"), ate_col(b, "gps-vwo")))
        for b in backends:
            if b == primary:
                continue
            for v in ("vwo", "gps-vwo-fixed"):
                if self.ix.requested(b, v):
                    cols.append((method_label(b, v), ate_col(b, v)))
        ate_cols = len(cols)
        for b in backends:
            cols.append((f"ms/frame ({b})", runtime_col(b, "ms_per_frame_median")))
        for b in backends:
            cols.append((f"× realtime ({b})", runtime_col(b, "realtime_factor")))
        return cols, ate_cols

    def rows(self) -> list[str]:
        """The header, a row per sequence, the means and the means over GPS."""
        header = ["ID", "length (km)"] + [c[0] for c in self.cols]
        lines = ["| " + " | ".join(header) + " |", "|" + "---|" * len(header)]
        values: list[list[float | None]] = []
        lengths: list[float | None] = []
        for s in self.ix.sequences:
            km = _num(s.get("length_km"))
            lengths.append(km)
            row = [str(s["id"]) + (" (real)" if s.get("real") else ""),
                   _fmt(km, ".1f" if km is None or km >= 1 else ".2f")]
            vals = []
            for _, fn in self.cols:
                text, val = fn(s)
                row.append(text)
                vals.append(val)
            values.append(vals)
            lines.append("| " + " | ".join(row) + " |")
        n = len(self.ix.sequences)

        def mean_cell(j: int) -> str:
            m, k = _mean(v[j] for v in values)
            fmt = ".2f" if j < self.ate_cols else ".1f"
            return _fmt(m, fmt) + ("" if k == n or m is None else f" ({k}/{n})")

        km_mean, km_k = _mean(lengths)
        lines.append("| **mean** | " + _fmt(km_mean, ".1f" if (km_mean or 0) >= 1 else ".2f")
                     + ("" if km_k == n or km_mean is None else f" ({km_k}/{n})") + " | "
                     + " | ".join(mean_cell(j) for j in range(len(self.cols))) + " |")
        ratio_cells = []
        for j in range(len(self.cols)):
            if j >= self.ate_cols:
                ratio_cells.append("")
                continue
            r = _ratio_of_means([(v[0], v[j]) for v in values])
            ratio_cells.append("–" if r is None else f"{r:.2f}")
        lines.append("| **mean / GPS** | | " + " | ".join(ratio_cells) + " |")
        return lines

    def ratio_line(self) -> str | None:
        """The mean ratio GPS-VWO / GPS of each back-end, as the paper reports it."""
        ix = self.ix
        ratios = []
        for b in self.gv_backends:
            if not ix.requested(b, "gps-vwo"):
                continue
            pairs = [(ix.gps(s), ix.ate(str(s["id"]), b, "gps-vwo")) for s in ix.sequences
                     if s.get("gps_ate_error") != "no ground truth"]
            both = _complete(pairs)
            failed = sum(1 for _, e in pairs if e is None)
            r_means = _ratio_of_means(pairs)
            if r_means is not None:
                r_each = sum(e / g for g, e in both) / len(both)
                txt = f"{b} **{r_means:.2f}** (mean of per-sequence ratios {r_each:.2f})"
                if failed:
                    txt += f", {failed} failed"
            else:
                txt = f"{b} × (no successful run)"
            ratios.append(txt)
        if not ratios:
            return None
        return (f"Mean ratio GPS-VWO / GPS (mean over mean, as the paper's {PAPER_RATIO}): "
                + "; ".join(ratios) + ".")


def build_table(results: Mapping[str, Any], alignment: str = "se3") -> str:
    """The Markdown table of a results set, shaped like the paper's Table I.

    ``alignment``: ``se3`` (the default, Table I) or ``none`` (every ATE in E without
    alignment, the GPS's too; its goals are ``results["goals_in_E"]`` when present).

    Columns: ID, length (km), GPS, VWO, GPS-VWO-fixed, GPS-VWO (msckf), GPS-VWO (smoother)
    (any further back-end gets its own GPS-VWO column, and the non-primary back-ends' VWO and
    GPS-VWO-fixed runs get theirs), then per requested back-end the median ms per frame and
    the realtime factor of its GPS-VWO run. ATE is the SE(3)-aligned RMSE in metres (4-DoF,
    with a footnote, where :func:`gpsvwo.alignment.align_for_ate` finds SE(3)
    degenerate). A failed
    run is ``× [k]`` with footnote k giving the reason; ``–`` is not run. Footer: the means,
    the means over GPS, then the mean ratio GPS-VWO / GPS and the goals (met/missed).
    """
    t = _Table(results, alignment)
    out = [_title(results, alignment), "", *t.rows(), ""]
    ratio = t.ratio_line()
    if ratio is not None:
        out += [ratio, ""]
    goals = results.get(GOALS_KEY[alignment])
    checks = ([GoalCheck(**g) for g in goals] if goals else evaluate_goals(results, alignment))
    for chk in checks:
        out.append(f"- **Goal** {chk.name}: **{chk.status}** — {chk.detail}")
    out.append("")
    out.append(f"ATE: {_ate_keys(alignment)[2]} in metres against the ground truth"
               + (" (Table I)" if alignment == "se3" else
                  "; VWO is the odometry placed in E by its initial GPS alignment") + ". GPS: the "
               f"consumer fixes against the true antenna. VWO and GPS-VWO-fixed: the "
               f"{t.primary} back-end. Runtime columns: the GPS-VWO run's median ms per camera "
               "frame and data seconds per wall second (all jobs shared the machine). × = "
               "failed (below), – = not run." + _tracker_note(results))
    if t.notes:
        out.append("")
        for msg, k in t.notes.items():
            out.append(f"[{k}] {msg}" if msg.startswith("finished") or msg == FALLBACK_NOTE
                       else f"[{k}] failed: {msg}")
    return "\n".join(out) + "\n"


#: How the table names the visual tracker a run used (``metrics["tracker"]``).
TRACKER_LABELS = {"sim": "the simulator's feature tracks", "klt": "KLT on the images",
                  "none": "no camera"}


def _tracker_note(results: Mapping[str, Any]) -> str:
    """`` Camera: ...`` — which visual tracker the finished runs used, with counts."""
    counts: dict[str, int] = {}
    for r in results.get("runs", []):
        t = (r.get("metrics") or {}).get("tracker")
        if isinstance(t, str) and t:
            counts[t] = counts.get(t, 0) + 1
    if not counts:
        return ""
    parts = [f"{TRACKER_LABELS.get(t, t)} ({n} run{'s' if n != 1 else ''})"
             for t, n in sorted(counts.items(), key=lambda kv: -kv[1])]
    return " Camera: " + ", ".join(parts) + "."


def _gps_cell(ix: _Index, seq: Mapping[str, Any], notes: dict[str, int]
              ) -> tuple[str, float | None]:
    v = ix.gps(seq)
    if v is not None:
        return _fmt(v), v
    if seq.get("status") not in (None, "ok"):
        k = notes.setdefault(str(seq.get("error") or "failed"), len(notes) + 1)
        return f"× [{k}]", None
    return "–", None


def _title(results: Mapping[str, Any], alignment: str = "se3") -> str:
    m = results.get("machine") or {}
    bits = [f"gpsvwo {results.get('gpsvwo_version', '?')}"]
    if results.get("started"):
        bits.append(str(results["started"])[:10])
    if m:
        bits.append(f"{m.get('cpus', '?')} CPUs {m.get('machine', '')}".strip())
    if results.get("executor"):
        bits.append(str(results["executor"]))
    what = "(Table I)" if alignment == "se3" else "in E, without alignment"
    return f"# ATE (m) of GPS, VWO, GPS-VWO-fixed and GPS-VWO {what}\n\n" + ", ".join(bits)


def format_failures(results: Mapping[str, Any]) -> str:
    """One line per failed sequence or run, for the terminal."""
    lines = []
    for s in results.get("sequences") or []:
        if s.get("status") != "ok":
            lines.append(f"  {s['id']}: {s.get('error')}")
    for r in results.get("runs") or []:
        if r.get("status") != "ok":
            lines.append(f"  {r['sequence']} {r['backend']} {r['variant']}: {r.get('error')}")
    return "\n".join(lines)
