"""Tests of the benchmark suite (gpsvwo.bench), `gpsvwo bench` and `gpsvwo demo`."""

from __future__ import annotations

import json
import subprocess
import sys
from pathlib import Path

import pytest

from gpsvwo.bench import (
    BenchSpec,
    build_table,
    evaluate_goals,
    parse_dataset_arg,
    parse_scenario_arg,
    resolve_sequences,
    retable,
    run_bench,
)
from gpsvwo.cli import main
from gpsvwo.errors import ConfigError, GpsvwoError

TABLE_COLUMNS = ("ID", "length (km)", "GPS", "VWO", "GPS-VWO-fixed", "GPS-VWO (msckf)",
                 "GPS-VWO (smoother)", "ms/frame (msckf)", "× realtime (msckf)")


class _Recorder:
    """A progress that records every call (the ``Progress`` call and ``job_done``)."""

    def __init__(self):
        self.calls, self.jobs = [], []

    def __call__(self, stage, done, total):
        self.calls.append((stage, done, total))

    def job_done(self, stage, label, done, total, eta, wall_s):
        self.jobs.append((stage, label, done, total, eta, wall_s))


@pytest.fixture(scope="module")
def tiny(tmp_path_factory):
    """A 30 s city drive, msckf, VWO and GPS-VWO, on 2 local processes."""
    out = tmp_path_factory.mktemp("bench") / "out"
    spec = BenchSpec(out=out, scenarios=("city",), duration_s=30.0, backends=("msckf",),
                     variants=("vwo", "gps-vwo"), jobs=2, seed=3)
    rec = _Recorder()
    rep = run_bench(spec, progress=rec)
    rep.progress_record = rec
    return rep


def _header(table: str) -> list[str]:
    line = next(ln for ln in table.splitlines() if ln.startswith("| ID"))
    return [c.strip() for c in line.strip("|").split("|")]


def test_tiny_bench_writes_results_table_runs_and_plots(tiny):
    out = tiny.out
    res = json.loads((out / "results.json").read_text())
    assert [s["id"] for s in res["sequences"]] == ["city"]
    seq = res["sequences"][0]
    assert seq["status"] == "ok" and seq["real"] is False
    assert 0.05 < seq["length_km"] < 1.0 and seq["duration_s"] == pytest.approx(30.0, abs=0.1)
    assert [(r["backend"], r["variant"], r["status"]) for r in res["runs"]] == [
        ("msckf", "vwo", "ok"), ("msckf", "gps-vwo", "ok")]
    for r in res["runs"]:
        d = Path(r["out_dir"])
        assert {"trajectory.tum", "extrinsic.csv", "metrics.json"} <= {p.name for p in
                                                                        d.iterdir()}
        assert r["metrics"]["ate_rmse_m"] > 0
        # the raw GPS row is computed like the pipeline's own GPS ATE
        assert r["metrics"]["gps_ate_rmse_m"] == pytest.approx(seq["gps_ate_rmse_m"], rel=1e-9)
    assert (out / "runs" / "city" / "gps" / "gps.tum").is_file()
    table = (out / "table.md").read_text()
    assert table == tiny.table
    header = _header(table)
    for c in TABLE_COLUMNS:
        assert c in header, c
    assert "| city |" in table and "**mean**" in table and "**mean / GPS**" in table
    assert "**Goal**" in table
    # the table names the tracker the runs used: the feature-level drive's simulated tracks
    assert "Camera: the simulator's feature tracks (2 runs)." in table
    # the same runs in E without alignment: their unaligned ATE, the GPS's own in E
    in_e = (out / "table_in_E.md").read_text()
    assert "in E, without alignment" in in_e and "(Table I)" not in in_e.splitlines()[0]
    row = next(ln for ln in in_e.splitlines() if ln.startswith("| city |"))
    cells = [c.strip() for c in row.strip("|").split("|")]
    hdr = _header(in_e)
    gv = next(r for r in res["runs"] if r["variant"] == "gps-vwo")["metrics"]
    assert float(cells[hdr.index("GPS-VWO (msckf)")]) == pytest.approx(
        gv["ate_rmse_unaligned_m"], abs=0.006)
    assert float(cells[hdr.index("GPS")]) == pytest.approx(seq["gps_ate_rmse_unaligned_m"],
                                                           abs=0.006)

    # without alignment the GPS error can only be larger than SE(3)-aligned
    assert seq["gps_ate_rmse_unaligned_m"] >= seq["gps_ate_rmse_m"]
    assert [g["name"] for g in res["goals_in_E"]] == [g["name"] for g in res["goals"]]
    names = sorted(Path(p).name for p in tiny.plots)
    assert names == ["city_distance_error.png", "city_extrinsic_yaw.png",
                     "city_trajectories.png"]
    for p in tiny.plots:
        assert Path(p).read_bytes()[:8] == b"\x89PNG\r\n\x1a\n"
    assert not tiny.failures

def test_results_json_records_its_provenance(tiny):
    """The commit, the command, the hash of the root config every run started from and the
    machine (gpsvwo.provenance; docs/benchmarks.md, "What it writes")."""
    from gpsvwo.provenance import FIELDS, PROVENANCE_KEY, config_sha256
    from gpsvwo.run_config import load_config

    prov = json.loads((tiny.out / "results.json").read_text())[PROVENANCE_KEY]
    assert set(FIELDS) <= set(prov)
    assert prov["config_sha256"] == config_sha256(load_config(None))
    assert prov["machine"]["cpus"] and prov["machine"]["numpy"]
    assert prov["cpu_s"] is None or prov["cpu_s"] > 0


def test_refuses_to_overwrite_without_force(tiny):
    with pytest.raises(GpsvwoError, match="--force"):
        run_bench(BenchSpec(out=tiny.out, scenarios=("city",)))


@pytest.mark.slow
def test_dask_localcluster_gives_the_same_numbers(tiny, tmp_path):
    pytest.importorskip("dask.distributed")
    seq_path = tiny.out / "sequences" / "city"
    spec = BenchSpec(out=tmp_path / "dask", datasets=(str(seq_path),), backends=("msckf",),
                     variants=("gps-vwo",), jobs=1, executor="dask",
                     dask_processes=False, plots=False)
    rep = run_bench(spec)
    assert rep.results["executor"].startswith("dask: LocalCluster")
    assert rep.results["sequences"][0]["real"] is False  # has simulation/: not real
    local = {(r["backend"], r["variant"]): r["metrics"] for r in tiny.results["runs"]}
    for r in rep.results["runs"]:
        assert r["status"] == "ok", r["error"]
        m = local[(r["backend"], r["variant"])]
        assert r["metrics"]["ate_rmse_m"] == pytest.approx(m["ate_rmse_m"], rel=1e-9)
        assert r["metrics"]["poses"] == m["poses"]
    assert rep.results["sequences"][0]["gps_ate_rmse_m"] == pytest.approx(
        tiny.results["sequences"][0]["gps_ate_rmse_m"], rel=1e-12)


def test_failed_runs_are_rows_with_their_reason(tmp_path):
    spec = BenchSpec(out=tmp_path / "o", datasets=(str(tmp_path / "no_such_dataset"),),
                     backends=("msckf", "nosuch"), variants=("gps-vwo",), jobs=1)
    rep = run_bench(spec)
    runs = {r["backend"]: r for r in rep.results["runs"]}
    assert set(runs) == {"msckf", "nosuch"}
    assert all(r["status"] == "failed" for r in runs.values())
    assert "no such file" in runs["msckf"]["error"]
    assert runs["nosuch"]["error"].startswith("backend not available")
    assert rep.results["sequences"][0]["status"] == "failed"
    table = rep.table
    row = next(ln for ln in table.splitlines() if ln.startswith("| no_such_dataset"))
    assert row.count("× [") >= 3  # GPS, GPS-VWO (msckf), GPS-VWO (nosuch)
    assert "failed: backend not available: 'nosuch' is not registered" in table
    assert "no such file or folder" in table
    assert "GPS-VWO (nosuch)" in _header(table)
    assert len(rep.failures) == 3  # the sequence and both runs
    assert (tmp_path / "o" / "runs" / "no_such_dataset" / "msckf" / "gps-vwo" /
            "error.txt").is_file()


# --------------------------------------------------------------------------- table and goals
def _results(rows, backends=("msckf", "smoother"), variants=("vwo", "gps-vwo-fixed",
                                                               "gps-vwo")):
    """rows: (id, km, gps, {(backend, variant): ate or None=failed}, extra seq fields)."""
    seqs, runs = [], []
    for sid, km, gps, ates, extra in rows:
        seqs.append({"id": sid, "status": "ok", "real": False, "length_km": km,
                     "gps_ate_rmse_m": gps, **extra})
        for (b, v), a in ates.items():
            runs.append({"sequence": sid, "backend": b, "variant": v,
                         "status": "ok" if a is not None else "failed",
                         "error": None if a is not None else "NumericalError: boom",
                         "metrics": {} if a is None else {"ate_rmse_m": a,
                                                          "ms_per_frame_median": 8.0,
                                                          "realtime_factor": 12.0}})
    return {"sequences": seqs, "runs": runs, "backends": list(backends),
            "variants": list(variants)}


def _ates(vwo, fixed, gv, gv_s):
    return {("msckf", "vwo"): vwo, ("msckf", "gps-vwo-fixed"): fixed, ("msckf", "gps-vwo"): gv,
            ("smoother", "vwo"): vwo, ("smoother", "gps-vwo-fixed"): fixed,
            ("smoother", "gps-vwo"): gv_s}


def test_table_goal_line_says_missed_when_the_results_miss_it():
    res = _results([
        ("a", 2.5, 10.0, _ates(30.0, 6.0, 5.0, 4.0), {}),   # ratio 0.5
        ("b", 5.0, 10.0, _ates(30.0, 6.0, 7.0, 8.0), {}),   # GPS-VWO > GPS-VWO-fixed
    ])
    goals = {g.name.split(" ")[0]: g for g in evaluate_goals(res)}
    assert goals["mean"].status == "missed" and "msckf 0.60" in goals["mean"].detail
    assert goals["GPS-VWO"].status == "missed" and "not on b" in goals["GPS-VWO"].detail
    assert goals["smoother"].status == "missed" and "worse on b" in goals["smoother"].detail
    assert goals["suite:"].status == "missed"
    table = build_table(res)
    goal_lines = [ln for ln in table.splitlines() if "**Goal**" in ln]
    assert len(goal_lines) == 4 and all("**missed**" in ln for ln in goal_lines)
    # the means and the ratio of means (mean GPS-VWO / mean GPS, as the paper's 0.48)
    mean = next(ln for ln in table.splitlines() if ln.startswith("| **mean** |"))
    assert [c.strip() for c in mean.strip("|").split("|")][1:7] == [
        "3.8", "10.00", "30.00", "6.00", "6.00", "6.00"]
    assert "msckf **0.60**" in table


def test_table_goals_met_and_failures_marked():
    rows = [(f"s{k}", 3.0 + k, 8.0, _ates(40.0, 5.0, 3.0, 2.5), {}) for k in range(6)]
    rows[1][4]["outages_ns"] = [[0, 30 * 10**9]]
    rows[2][4]["scenario"] = "noisy-gps"
    res = _results(rows)
    assert [g.status for g in evaluate_goals(res)] == ["met"] * 4
    assert "**missed**" not in build_table(res)
    # one failed smoother run: its cell is ×, and the goals needing it are missed
    res["runs"][-1].update(status="failed", error="NumericalError: boom", metrics={})
    table = build_table(res)
    row = next(ln for ln in table.splitlines() if ln.startswith("| s5 |"))
    assert "× [1]" in row and "[1] failed: NumericalError: boom" in table
    st = {g.name.split(" ")[0]: g.status for g in evaluate_goals(res)}
    assert st["mean"] == "missed" and st["smoother"] == "missed" and st["GPS-VWO"] == "missed"


def test_goals_and_table_in_E_use_the_unaligned_ates():
    # SE(3)-aligned every goal is met; in E the smoother is worse and the ordering breaks
    rows = [(f"s{k}", 3.0 + k, 8.0, _ates(40.0, 5.0, 3.0, 2.5), {}) for k in range(6)]
    rows[1][4]["outages_ns"] = [[0, 30 * 10**9]]
    rows[2][4]["scenario"] = "noisy-gps"
    res = _results(rows)
    unaligned = {"vwo": 30.0, "gps-vwo-fixed": 9.0, "gps-vwo": 6.0}
    for r in res["runs"]:
        r["metrics"]["ate_rmse_unaligned_m"] = (unaligned[r["variant"]] + 1.0
                                                if r["backend"] == "smoother" else
                                                unaligned[r["variant"]])
    for s in res["sequences"]:
        s["gps_ate_rmse_unaligned_m"] = 10.0
    assert [g.status for g in evaluate_goals(res)] == ["met"] * 4
    st = {g.name.split(" ")[0]: g for g in evaluate_goals(res, "none")}
    assert st["mean"].status == "missed" and "msckf 0.60; smoother 0.70" in st["mean"].detail
    assert st["smoother"].status == "missed" and st["GPS-VWO"].status == "met"
    table = build_table(res, "none")
    row = next(ln for ln in table.splitlines() if ln.startswith("| s0 |"))
    cells = [c.strip() for c in row.strip("|").split("|")]
    hdr = _header(table)
    assert cells[hdr.index("GPS")] == "10.00" and cells[hdr.index("GPS-VWO (smoother)")] == "7.00"
    assert "msckf **0.60**" in table and "without any alignment" in table
    with pytest.raises(ConfigError, match="alignment"):
        build_table(res, "4dof")


def test_table_footnotes_an_ate_that_fell_back_to_4dof():
    """A run (or the GPS row) whose SE(3) alignment was degenerate is 4-DoF-aligned
    (gpsvwo.alignment.align_for_ate); the table says so at that cell."""
    from gpsvwo.bench import FALLBACK_NOTE

    res = _results([("a", 2.5, 10.0, _ates(30.0, 6.0, 5.0, 4.0), {}),
                    ("b", 0.2, 9.0, _ates(30.0, 6.0, 5.0, 4.0), {"gps_ate_alignment": "4dof"})])
    for r in res["runs"]:
        r["metrics"]["ate_alignment"] = "4dof" if (r["sequence"], r["variant"]) == (
            "b", "gps-vwo") else "se3"
    table = build_table(res)
    row_a = next(ln for ln in table.splitlines() if ln.startswith("| a |"))
    row_b = next(ln for ln in table.splitlines() if ln.startswith("| b |"))
    cells = [c.strip() for c in row_b.strip("|").split("|")]
    hdr = _header(table)
    assert cells[hdr.index("GPS")] == "9.00 [1]"
    assert cells[hdr.index("GPS-VWO (msckf)")] == "5.00 [1]"
    assert cells[hdr.index("VWO")] == "30.00"
    assert "[" not in row_a
    assert f"[1] {FALLBACK_NOTE}" in table and "failed: 4-DoF" not in table
    # in E there is no alignment, hence no footnote
    for r in res["runs"]:
        r["metrics"]["ate_rmse_unaligned_m"] = 7.0
    assert FALLBACK_NOTE not in build_table(res, "none")


def test_retable_describes_the_sequences_again(tiny):
    res = json.loads((tiny.out / "results.json").read_text())
    for s in res["sequences"]:
        s.pop("gps_ate_rmse_unaligned_m")
    res.pop("goals_in_E")
    new = retable(res)
    seq = new["sequences"][0]
    assert seq["gps_ate_rmse_unaligned_m"] == pytest.approx(
        tiny.results["sequences"][0]["gps_ate_rmse_unaligned_m"], rel=1e-9)
    assert new["goals_in_E"] == tiny.results["goals_in_E"]
    assert new["runs"] == res["runs"]
    # a sequence whose data is gone keeps its record
    res["sequences"][0]["path"] = "/nonexistent/gpsvwo"
    assert retable(res)["sequences"][0] == res["sequences"][0]


def test_table_marks_real_rows_and_unrun_backends():
    res = _results([("urban25", 2.5, 7.09, {("msckf", "gps-vwo"): 2.09}, {"real": True})],
                   backends=("msckf",), variants=("gps-vwo",))
    table = build_table(res)
    row = next(ln for ln in table.splitlines() if ln.startswith("| urban25 (real)"))
    cells = [c.strip() for c in row.strip("|").split("|")]
    header = _header(table)
    assert cells[header.index("GPS-VWO (msckf)")] == "2.09"
    assert cells[header.index("GPS-VWO (smoother)")] == "–"  # not run
    assert cells[header.index("VWO")] == "–"
    st = {g.name.split(" ")[0]: g.status for g in evaluate_goals(res)}
    assert st["smoother"] == "not evaluated" and st["GPS-VWO"] == "not evaluated"
    assert st["suite:"] == "not evaluated"  # real rows only: the suite goal does not apply


# --------------------------------------------------------------------------- arguments and CLI
def test_argument_parsing(tmp_path):
    assert parse_dataset_arg("/data/kaist/urban25") == ("/data/kaist/urban25", None)
    assert parse_dataset_arg("/d/x:real") == ("/d/x", True)
    assert parse_dataset_arg("/d/x:sim") == ("/d/x", False)
    assert parse_scenario_arg("outage", 1) == ("outage", 1)
    assert parse_scenario_arg("city:7", 1) == ("city", 7)
    with pytest.raises(ConfigError, match="unknown scenario"):
        parse_scenario_arg("moon", 1)
    spec = BenchSpec(out=tmp_path, datasets=("/a/urban25", "/b/urban25:real"),
                     scenarios=("city:1", "city:2", "outage"))
    seqs = resolve_sequences(spec)
    assert [s.id for s in seqs] == ["urban25", "urban25-2", "city-s1", "city-s2", "outage"]
    assert seqs[1].real is True and seqs[2].seed == 1 and seqs[4].seed == 1
    with pytest.raises(ConfigError, match="nothing to run"):
        BenchSpec(out=tmp_path)
    with pytest.raises(ConfigError, match="variants"):
        BenchSpec(out=tmp_path, scenarios=("city",), variants=("vio",))
    with pytest.raises(ConfigError, match="scheduler"):
        BenchSpec(out=tmp_path, scenarios=("city",), scheduler="tcp://x:1")


def test_demo_and_bench_help(capsys):
    for cmd in ("demo", "bench"):
        with pytest.raises(SystemExit) as e:
            main([cmd, "--help"])
        assert e.value.code == 0
    out = capsys.readouterr().out
    assert "--out DIR" in out and "--force" in out and "--executor" in out


def test_help_stays_light():
    code = ("import sys\nfrom gpsvwo.cli import main\n"
            "for a in (['--help'], ['bench', '--help'], ['demo', '--help']):\n"
            "    try:\n        main(a)\n    except SystemExit:\n        pass\n"
            "print(sorted(m for m in ('numpy', 'gtsam', 'cv2', 'dask', 'distributed', "
            "'matplotlib', 'scipy') if m in sys.modules))\n")
    r = subprocess.run([sys.executable, "-c", code], capture_output=True, text=True, timeout=60)
    assert r.returncode == 0, r.stderr
    assert r.stdout.strip().splitlines()[-1] == "[]"


def test_demo_refuses_a_non_empty_folder(tmp_path, capsys):
    (tmp_path / "keep.txt").write_text("x")
    assert main(["demo", "--out", str(tmp_path), "--no-progress"]) == 1
    assert "--force" in capsys.readouterr().err
    assert (tmp_path / "keep.txt").exists()


def test_bench_command_prints_the_table(tmp_path, capsys):
    rc = main(["bench", "--datasets", str(tmp_path / "missing"), "--backends", "nosuch",
               "--variants", "vwo", "--jobs", "1", "--out", str(tmp_path / "o"),
               "--no-progress"])
    assert rc == 0
    cap = capsys.readouterr()
    assert "| missing (real) |" in cap.out and "wrote" in cap.out
    assert "backend not available" in cap.err


def test_time_budget_stops_runs_and_says_so(tiny, tmp_path):
    spec = BenchSpec(out=tmp_path / "b", datasets=(str(tiny.out / "sequences" / "city"),),
                     backends=("msckf",), variants=("vwo",), jobs=1, plots=False,
                     time_budget_s=0.05)
    rep = run_bench(spec)
    (r,) = rep.results["runs"]
    assert r["status"] == "failed" and "time budget of 0.05 s ran out" in r["error"]
    assert "time budget" in rep.table


def test_a_real_row_without_ground_truth_is_finished_not_failed():
    res = _results([("urban25", 2.5, 7.09, {("msckf", "gps-vwo"): 2.09}, {"real": True}),
                    ("husky", 0.0, None, {("msckf", "gps-vwo"): 1.0},
                     {"real": True, "gps_ate_error": "no ground truth"})],
                   backends=("msckf",), variants=("gps-vwo",))
    res["runs"][-1].update(status="no_truth", error=None,
                           metrics={"ms_per_frame_median": 3.0, "realtime_factor": 40.0})
    table = build_table(res)
    row = next(ln for ln in table.splitlines() if ln.startswith("| husky (real)"))
    cells = [c.strip() for c in row.strip("|").split("|")]
    header = _header(table)
    assert cells[header.index("GPS-VWO (msckf)")] == "n/a [1]"
    assert cells[header.index("ms/frame (msckf)")] == "3.0"
    assert "[1] finished; no ground truth, so no ATE" in table and "×" not in row
    mean = {g.name.split(" ")[0]: g for g in evaluate_goals(res)}["mean"]
    assert mean.status == "met" and "1 sequence with ground truth" in mean.detail
    assert "failed" not in next(ln for ln in table.splitlines() if ln.startswith("Mean ratio"))


def test_progress_names_every_finished_job_with_its_count_and_an_eta(tiny):
    rec = tiny.progress_record
    assert [c for c in rec.calls if c[0] == "run"][0] == ("run", 0, 3)
    runs = [j for j in rec.jobs if j[0] == "run"]
    assert [j[2:4] for j in runs] == [(1, 3), (2, 3), (3, 3)]
    assert sorted(j[1] for j in runs) == ["GPS row of city", "msckf gps-vwo on city",
                                          "msckf vwo on city"]
    assert all(j[5] is not None and j[5] > 0 for j in runs)      # each job's wall time
    # an ETA once an estimator run has finished (the light GPS row alone sets no pace)
    assert all(j[4] is not None and j[4] >= 0 for j in runs if not j[1].startswith("GPS"))
    assert [j[1] for j in rec.jobs if j[0] == "simulate"] == ["city"]
    assert [j[1] for j in rec.jobs if j[0] == "plot"] == ["city"]


def test_eta_schedules_what_is_left_on_the_workers(monkeypatch):
    import gpsvwo.bench as bench

    # list scheduling: 10 s left on one worker, 2 s on the other, then 4 s and 6 s queued
    assert bench.eta_s([10.0, 2.0], [4.0, 6.0], 2) == pytest.approx(12.0)
    assert bench.eta_s([], [3.0, 3.0, 3.0], 2) == pytest.approx(6.0)
    assert bench.eta_s([], [], 2) == 0.0
    # the pace of a stage: 7 jobs (the demo's) on 2 FIFO workers, a fake clock
    clock = [0.0]
    monkeypatch.setattr(bench.executor.time, "perf_counter", lambda: clock[0])
    pace = bench.executor.Pace([12, 150, 150, 150, 150, 82.5, 82.5], 2)
    clock[0] = 4.0
    assert pace.finished(0, 4.0) is None      # the light GPS row does not set the pace
    clock[0] = 38.0                           # job 1 took 38 s: 38/150 s per unit
    left = pace.finished(1, 38.0)
    # job 2 (started at 4 s) has 38 - 34 = 4 s left and job 3 starts now (38 s); then
    # job 4 (38 s) after job 2, job 5 (20.9 s) after job 3, job 6 (20.9 s) after job 4
    assert left == pytest.approx(4.0 + 38.0 + 0.55 * 38.0, rel=1e-9)


def test_stderr_progress_prints_done_of_total_and_the_time_left_off_a_tty(capsys):
    from gpsvwo.bench import StderrProgress, stderr_progress

    p = StderrProgress("demo", tty=False)
    p("run", 0, 7)
    p.job_done("run", "msckf vwo on city", 3, 7, 125.0, 21.0)
    p.job_done("run", "smoother vwo on city", 7, 7, 0.0, 20.0)
    err = capsys.readouterr().err.splitlines()
    assert err == ["gpsvwo demo: run 3/7 done (msckf vwo on city, 21 s); about 2 min 05 s "
                   "left in this stage",
                   "gpsvwo demo: run 7/7 done (smoother vwo on city, 20 s)"]
    assert stderr_progress(False) is None


def test_bench_refuses_a_scenario_too_short_for_its_outages_with_exit_2(tmp_path, capsys):
    out = tmp_path / "b"
    rc = main(["bench", "--scenarios", "city", "outage", "--duration-s", "60", "--out",
               str(out), "--no-progress"])
    assert rc == 2
    err = capsys.readouterr().err
    assert err.startswith("gpsvwo bench: error: scenario 'outage' needs a drive of at least "
                          "311 s")
    assert not out.exists()  # nothing simulated, nothing written
    with pytest.raises(GpsvwoError, match="'outage'"):
        run_bench(BenchSpec(out=out, scenarios=("outage",), length_km=0.3))


def test_the_demo_drives_1_km_without_a_time_budget(tmp_path, capsys):
    from gpsvwo.bench import simulation_config
    from gpsvwo.demo import DEMO_LENGTH_KM, demo_spec
    from gpsvwo.simulation.simulate import drive_duration_s

    spec = demo_spec(tmp_path)
    assert spec.time_budget_s is None and spec.length_km == DEMO_LENGTH_KM >= 1.0
    (seq,) = resolve_sequences(spec)
    cfg = simulation_config(seq)
    assert cfg.trajectory.length_km == 1.0 and cfg.trajectory.duration_s is None
    assert 120.0 < drive_duration_s(cfg) < 200.0   # seed 1: 158 s at the city's speeds
    # a duration replaces the length; the demo takes no budget option any more
    assert demo_spec(tmp_path, duration_s=30.0).length_km is None
    with pytest.raises(SystemExit) as e:
        main(["demo", "--time-budget-s", "10", "--out", str(tmp_path)])
    assert e.value.code == 2
    capsys.readouterr()
