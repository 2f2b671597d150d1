"""`gpsvwo run` and `gpsvwo eval` agree, bad inputs say what is wrong, `gpsvwo groundtruth`
exports what both compare against, and the horizontal ATE (issue 22, items 1, 5 and 7).

Three short simulated drives, run once per module without a camera tracker (each is well
under 2 s): a straight line (collinear: SE(3) is undefined), a nearly straight 16 s drive
(SE(3) is defined but its rotation about the road is left to the noise) and a 25 s city
drive with a turn (SE(3) is kept)."""

from __future__ import annotations

import json
import math
from pathlib import Path

import numpy as np
import pytest

from gpsvwo.cli import main
from gpsvwo.datasets import open_dataset
from gpsvwo.evaluation import read_tum, write_tum
from gpsvwo.types import Trajectory

DRIVES = {
    "straight": ("straight", {"trajectory": {"duration_s": 20.0}}, "4dof"),
    "nearly-straight-16s": ("straight", {"trajectory": {"duration_s": 16.0, "max_grade": 0.02,
                                                        "bumps_per_km": 30.0,
                                                        "roughness_deg": 0.5}}, "4dof"),
    "city-25s": ("city", {"trajectory": {"duration_s": 25.0}}, "se3"),
}


@pytest.fixture(scope="module")
def drives(tmp_path_factory):
    """name -> (data set, run folder, metrics); each drive simulated and run on first use."""
    from gpsvwo.pipeline import Estimator
    from gpsvwo.run_config import load_config
    from gpsvwo.simulation.scenarios import scenario_config
    from gpsvwo.simulation.simulate import simulate

    cache: dict[str, tuple[Path, Path, dict]] = {}

    def get(name: str) -> tuple[Path, Path, dict]:
        if name not in cache:
            scenario, overrides, _ = DRIVES[name]
            root = tmp_path_factory.mktemp(name)
            seq, out = root / "seq", root / "run"
            simulate(scenario_config(scenario, overrides, seed=1), seq, images=False)
            Estimator(load_config({"tracker": "none"})).run(seq, out_dir=out)
            cache[name] = (seq, out, json.loads((out / "metrics.json").read_text()))
        return cache[name]

    return get


def _eval_json(capsys, *argv: str) -> dict:
    assert main(["eval", *argv, "--json"]) == 0
    return json.loads(capsys.readouterr().out)


def _close(a: float, b: float) -> bool:
    # trajectory.tum holds 6 decimals (0.5 um rounding), the run's metrics the exact poses
    return math.isclose(a, b, rel_tol=1e-6, abs_tol=1e-5)


# --------------------------------------------------------------------------- item 1
@pytest.mark.parametrize("name", list(DRIVES))
def test_run_and_eval_use_one_alignment_rule(drives, capsys, name):
    from gpsvwo.commands.run import format_summary

    seq, out, m = drives(name)
    used = DRIVES[name][2]
    assert m["ate_alignment"] == used and m["ate_alignment_requested"] == "se3"
    assert (m["ate_alignment_warning"] is not None) == (used != "se3")
    j = _eval_json(capsys, str(out / "trajectory.tum"), "--gt", str(seq))
    assert (j["alignment"], j["alignment_requested"]) == (used, "se3")
    assert j["alignment_warning"] == m["ate_alignment_warning"] or (
        j["alignment_warning"] is not None and m["ate_alignment_warning"] is not None)
    assert _close(j["ate_rmse_m"], m["ate_rmse_m"])
    assert _close(j["ate_horizontal_rmse_m"], m["ate_horizontal_rmse_m"])
    assert j["matched"] == m["ate_matched"]
    n = _eval_json(capsys, str(out / "trajectory.tum"), "--gt", str(seq), "--align", "none")
    assert _close(n["ate_rmse_m"], m["ate_rmse_unaligned_m"])
    assert _close(n["ate_horizontal_rmse_m"], m["ate_horizontal_rmse_unaligned_m"])
    # the run prints the alignment it used; eval prints a warning line on a fallback
    text = format_summary(m, out)
    assert f"ATE ({used}-aligned" in text
    assert main(["eval", str(out / "trajectory.tum"), "--gt", str(seq)]) == 0
    report = capsys.readouterr().out
    assert f"alignment     {used}" in report
    if used != "se3":
        assert "se3 was degenerate" in text and "warning: the SE(3) alignment is degenerate" \
            in text
        assert "warning       the SE(3) alignment is degenerate" in report
        assert "(--align se3 was degenerate)" in report
    for s in (text, report, json.dumps(j)):
        assert "AlignMode" not in s


# --------------------------------------------------------------------------- item 7: groundtruth
@pytest.mark.parametrize("name", ["nearly-straight-16s", "city-25s"])
def test_groundtruth_file_gives_the_same_ate_as_the_data_set(drives, capsys, tmp_path, name):
    seq, out, m = drives(name)
    gt = tmp_path / "gt.tum"
    assert main(["groundtruth", str(seq), "--out", str(gt)]) == 0
    said = capsys.readouterr().out
    truth = read_tum(gt)
    assert f"wrote {gt}: {len(truth)} poses" in said and "frame E" in said
    assert "the first GPS fix" in said
    est = str(out / "trajectory.tum")
    for align in ("se3", "none", "4dof"):
        a = _eval_json(capsys, est, "--gt", str(gt), "--align", align)
        b = _eval_json(capsys, est, "--gt", str(seq), "--align", align)
        assert a["alignment"] == b["alignment"]
        for k in ("ate_rmse_m", "ate_horizontal_rmse_m", "ate_max_m", "ate_rot_rmse_deg"):
            assert a[k] == pytest.approx(b[k], rel=1e-9, abs=1e-9), (align, k)
    # --at: the ground truth at the estimate's stamps, interpolated as eval pairs them
    at = tmp_path / "gt_at.tum"
    assert main(["groundtruth", str(seq), "--out", str(at), "--at", est]) == 0
    n_est = len(read_tum(est))
    assert f"interpolated at {n_est} of the {n_est} stamps of --at" in capsys.readouterr().out
    np.testing.assert_array_equal(read_tum(at).stamps_ns, read_tum(est).stamps_ns)
    a = _eval_json(capsys, est, "--gt", str(at))
    b = _eval_json(capsys, est, "--gt", str(seq))
    assert a["alignment"] == b["alignment"] and a["matched"] == b["matched"]
    assert a["ate_rmse_m"] == pytest.approx(b["ate_rmse_m"], rel=1e-9)
    # frame utm: the data set's own T_UTM_O, unchanged
    utm = tmp_path / "gt_utm.tum"
    assert main(["groundtruth", str(seq), "--out", str(utm), "--frame", "utm"]) == 0
    assert "frame UTM" in capsys.readouterr().out
    raw = open_dataset(seq).ground_truth()
    back = read_tum(utm)
    np.testing.assert_array_equal(back.stamps_ns, raw.stamps_ns)
    np.testing.assert_array_equal(back.p_A_B, raw.p_A_B)


def test_groundtruth_matches_evo_ape_when_evo_is_installed(drives, capsys, tmp_path):
    """``evo_ape tum gt.tum run/trajectory.tum [-a]`` against ``gpsvwo eval``, within 1 %
    (evo pairs the nearest stamp within 10 ms; gpsvwo interpolates the ground truth)."""
    sync = pytest.importorskip("evo.core.sync")
    from evo.core import metrics as evo_metrics
    from evo.tools import file_interface

    seq, out, _ = drives("city-25s")
    est_tum = str(out / "trajectory.tum")
    gt, gt_at = tmp_path / "gt.tum", tmp_path / "gt_at.tum"
    assert main(["groundtruth", str(seq), "--out", str(gt)]) == 0
    assert main(["groundtruth", str(seq), "--out", str(gt_at), "--at", est_tum]) == 0
    capsys.readouterr()
    for align, evo_align in (("se3", True), ("none", False)):
        ours = _eval_json(capsys, est_tum, "--gt", str(seq), "--align", align)
        assert ours["alignment"] == align
        # the 100 Hz ground truth: evo's nearest stamp is up to 5 ms off; at the estimate's
        # own stamps (--at) evo pairs every pose exactly
        for ref_file, rel in ((gt, 0.01), (gt_at, 1e-6)):
            ref = file_interface.read_tum_trajectory_file(str(ref_file))
            est = file_interface.read_tum_trajectory_file(est_tum)
            ref, est = sync.associate_trajectories(ref, est)
            if evo_align:
                est.align(ref)
            ape = evo_metrics.APE(evo_metrics.PoseRelation.translation_part)
            ape.process_data((ref, est))
            theirs = ape.get_statistic(evo_metrics.StatisticsType.rmse)
            assert ours["ate_rmse_m"] == pytest.approx(theirs, rel=rel), (align, ref_file)


def test_groundtruth_of_a_data_set_without_ground_truth(tmp_path, capsys):
    from kaist_handmade import make_handmade

    root = make_handmade(tmp_path / "seq")
    (root / "global_pose.csv").unlink()
    assert main(["groundtruth", str(root), "--out", str(tmp_path / "gt.tum")]) == 1
    err = capsys.readouterr().err
    assert err.startswith("gpsvwo groundtruth: error: ") and str(root) in err
    assert "no ground truth" in err and "Traceback" not in err
    assert not (tmp_path / "gt.tum").exists()
    assert main(["groundtruth", str(tmp_path / "nope"), "--out", str(tmp_path / "g.tum")]) == 1
    assert "no such file" in capsys.readouterr().err


# --------------------------------------------------------------------------- item 5: messages
def _drive(n: int = 60) -> Trajectory:
    t = np.arange(n, dtype=np.float64)
    p = np.stack([10.0 * t, 50.0 * np.sin(t / 20.0), 0.1 * t], axis=1)
    st = 1_544_590_798_000_000_000 + np.arange(n, dtype=np.int64) * 1_000_000_000
    return Trajectory(st, p, np.tile([1.0, 0.0, 0.0, 0.0], (n, 1)), "E", "O")


def _eval_error(capsys, *argv: str) -> str:
    assert main(["eval", *argv]) == 1
    cap = capsys.readouterr()
    assert cap.err.startswith("gpsvwo eval: error: ") and "Traceback" not in cap.err
    return cap.err


def test_a_seven_column_file_is_named_with_what_a_tum_line_holds(tmp_path, capsys):
    gt = write_tum(tmp_path / "gt.tum", _drive())
    seven = tmp_path / "seven.tum"
    seven.write_text("".join(" ".join(line.split()[:7]) + "\n"
                             for line in gt.read_text().splitlines() if line[0] != "#"))
    err = _eval_error(capsys, str(seven), "--gt", str(gt))
    assert f"{seven}: not a TUM trajectory" in err and "at line 1" in err
    assert "8 fields: stamp x y z qx qy qz qw" in err and "this one has 7" in err
    # the same file as the ground truth
    err = _eval_error(capsys, str(gt), "--gt", str(seven))
    assert f"--gt {seven}: not a TUM trajectory" in err and "this one has 7" in err


def test_a_reversed_file_says_the_stamps_are_not_increasing(tmp_path, capsys):
    gt = write_tum(tmp_path / "gt.tum", _drive())
    lines = gt.read_text().splitlines()
    rev = tmp_path / "reversed.tum"
    rev.write_text("\n".join([lines[0], *reversed(lines[1:])]) + "\n")
    err = _eval_error(capsys, str(rev), "--gt", str(gt))
    assert f"{rev}: stamps are not increasing (reversed file?)" in err
    assert "59 of its 60 lines" in err and "the first at line 3" in err
    assert "point pairs" not in err
    err = _eval_error(capsys, str(rev), "--gt", str(gt), "--strict")
    assert f"{rev}:3: tum: stamp not increasing" in err
    # a few late lines are skipped and counted, named by file and line, not fatal
    mixed = tmp_path / "mixed.tum"
    body = lines[1:]
    body[10], body[11] = body[11], body[10]
    mixed.write_text("\n".join(body) + "\n")
    assert main(["eval", str(mixed), "--gt", str(gt), "--json"]) == 0
    cap = capsys.readouterr()
    assert json.loads(cap.out)["skipped"]["estimate"] == {"tum: stamp not increasing": 1}


def test_metrics_json_as_ground_truth_names_the_file_and_what_gt_accepts(tmp_path, capsys):
    est = write_tum(tmp_path / "est.tum", _drive())
    metrics = tmp_path / "run" / "metrics.json"
    metrics.parent.mkdir()
    metrics.write_text(json.dumps({"dataset": "x", "poses": 60, "ate_rmse_m": 1.5}, indent=2))
    err = _eval_error(capsys, str(est), "--gt", str(metrics))
    assert f"--gt {metrics}: not a TUM trajectory" in err and "looks like JSON" in err
    assert "accepted: a TUM trajectory file" in err and "KAIST-format folder" in err
    assert "0 poses" not in err
    assert "wrong column count" not in err            # said at line 1, no per-line skips
    # an empty file, and an estimate with no overlap, name the files too
    empty = tmp_path / "empty.tum"
    empty.write_text("# nothing\n")
    err = _eval_error(capsys, str(est), "--gt", str(empty))
    assert f"--gt {empty}: holds no poses" in err
    assert f"{empty}: holds no poses" in _eval_error(capsys, str(empty), "--gt", str(est))
    late = _drive()
    late = Trajectory(late.stamps_ns + 10**12, late.p_A_B, late.q_A_B, "E", "O")
    late_f = write_tum(tmp_path / "late.tum", late)
    err = _eval_error(capsys, str(late_f), "--gt", str(est))
    assert f"no pose of {late_f}" in err and str(est) in err and "same clock" in err


# --------------------------------------------------------------------------- item 7: horizontal ATE
def test_horizontal_ate_is_exact_on_a_known_error(tmp_path, capsys):
    """3 m of horizontal error turning with time (|e_h| = 3 at every pose) and a 4 m vertical
    offset: 3-D RMSE 5 m, horizontal 3 m, in E without alignment."""
    ref = _drive(100)
    t = np.arange(100, dtype=np.float64)
    err = np.stack([3.0 * np.cos(t / 7.0), 3.0 * np.sin(t / 7.0), np.full(100, 4.0)], axis=1)
    est = Trajectory(ref.stamps_ns, ref.p_A_B + err, ref.q_A_B, "E", "O")
    write_tum(tmp_path / "gt.tum", ref)
    write_tum(tmp_path / "est.tum", est)
    j = _eval_json(capsys, str(tmp_path / "est.tum"), "--gt", str(tmp_path / "gt.tum"),
                   "--align", "none")
    assert j["ate_rmse_m"] == pytest.approx(5.0, rel=1e-12)
    assert j["ate_horizontal_rmse_m"] == pytest.approx(3.0, rel=1e-12)
    # after an alignment: the east/north part of the same per-pose error
    from gpsvwo.evaluation import ate

    r = ate(est, ref, "4dof")
    h = np.linalg.norm(r.reference.p_A_B[:, :2] - r.aligned.p_A_B[:, :2], axis=1)
    assert r.horizontal_rmse == pytest.approx(float(np.sqrt(np.mean(h * h))), rel=1e-12)
    assert r.horizontal_rmse <= r.rmse
    assert main(["eval", str(tmp_path / "est.tum"), "--gt", str(tmp_path / "gt.tum"),
                 "--align", "none"]) == 0
    assert "ATE horizontal (east/north) rmse 3.000 m" in capsys.readouterr().out
