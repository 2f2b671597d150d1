"""No half-written outputs (issue 22): an interrupted ``gpsvwo simulate`` leaves no folder that
``info`` or ``run`` would take for a drive, and a ``--strict`` run that fails on bad input
leaves no header-only ``trajectory.tum``.

The signal tests start ``gpsvwo simulate --images`` (8 s drive, one job: a few seconds of
rendering) in a subprocess and interrupt it once it has begun writing PNGs.
"""

from __future__ import annotations

import os
import signal
import subprocess
import sys
import time

import pytest

from gpsvwo.cli import main
from gpsvwo.datasets.kaist_layout import INCOMPLETE_SIMULATION_MARKER
from gpsvwo.simulation import simulate as simulate_module
from gpsvwo.simulation.scenarios import scenario_config
from gpsvwo.simulation.simulate import simulate

ENV = {**os.environ, "OPENBLAS_NUM_THREADS": "1"}


def _default_sigint() -> None:
    """SIGINT back to its default in the child (see tests/test_interrupt.py)."""
    signal.signal(signal.SIGINT, signal.SIG_DFL)


def _small(seconds: float = 12.0) -> object:
    return scenario_config("city", {"trajectory": {"duration_s": seconds},
                                    "camera": {"enabled": False}}, seed=1)


@pytest.mark.parametrize("sig", [signal.SIGINT, signal.SIGTERM], ids=["SIGINT", "SIGTERM"])
def test_interrupted_simulate_leaves_no_half_folder(tmp_path, sig) -> None:
    pytest.importorskip("cv2")
    out = tmp_path / "drive"
    proc = subprocess.Popen(
        [sys.executable, "-m", "gpsvwo", "simulate", "--duration-s", "8", "--images",
         "--jobs", "1", "--no-progress", "--out", str(out)],
        stdout=subprocess.PIPE, stderr=subprocess.PIPE, text=True, env=ENV,
        preexec_fn=_default_sigint)
    t0 = time.monotonic()
    while not any(tmp_path.glob(".drive.incomplete-*/image/stereo_left/*.png")):
        if proc.poll() is not None:
            pytest.fail(f"simulate ended before it was interrupted: {proc.stderr.read()}")
        if time.monotonic() - t0 > 120:
            proc.kill()
            pytest.fail("simulate wrote no image in time")
        time.sleep(0.02)
    assert not out.exists()                       # nothing at the target while writing
    proc.send_signal(sig)
    _, err = proc.communicate(timeout=60)
    assert proc.returncode == 130, err
    assert "Traceback" not in err and "interrupted" in err
    assert not out.exists()
    assert list(tmp_path.iterdir()) == []         # the hidden work folder is gone too


def test_interrupt_in_process_cleans_up_and_keeps_an_earlier_drive(tmp_path) -> None:
    out = tmp_path / "drive"
    simulate(_small(), out, images=False)
    before = sorted(p.relative_to(out) for p in out.rglob("*"))

    def interrupted(stage: str, done: int, total: int) -> None:
        if stage == "write" and done == 0:        # Ctrl-C as the data files are written
            raise KeyboardInterrupt

    with pytest.raises(KeyboardInterrupt):
        simulate(_small(14.0), out, images=False, force=True, progress=interrupted)
    assert sorted(p.relative_to(out) for p in out.rglob("*")) == before
    assert [p.name for p in tmp_path.iterdir()] == ["drive"]
    assert main(["info", str(out)]) == 0              # still the earlier, complete drive


def test_a_marked_folder_is_refused_by_info_and_run(tmp_path, monkeypatch, capsys) -> None:
    """A folder interrupted while --force replaced its entries holds the marker: refused."""
    out = tmp_path / "drive"
    simulate(_small(), out, images=False)
    real_replace = os.replace
    calls = []

    def replace_then_stop(src, dst):
        calls.append(dst)
        if len(calls) == 2:                           # after the first entry was moved in
            raise KeyboardInterrupt
        return real_replace(src, dst)

    monkeypatch.setattr(simulate_module.os, "replace", replace_then_stop)
    with pytest.raises(KeyboardInterrupt):
        simulate(_small(14.0), out, images=False, force=True)
    monkeypatch.undo()
    assert (out / INCOMPLETE_SIMULATION_MARKER).is_file()
    capsys.readouterr()
    assert main(["info", str(out)]) == 1
    assert "incomplete simulation (interrupted?)" in capsys.readouterr().err
    assert main(["run", str(out), "--out", str(tmp_path / "run"), "--no-progress"]) == 1
    assert "incomplete simulation (interrupted?)" in capsys.readouterr().err
    # simulating again with --force repairs it
    simulate(_small(), out, images=False, force=True)
    assert not (out / INCOMPLETE_SIMULATION_MARKER).exists()
    assert main(["info", str(out)]) == 0


def test_force_replaces_only_the_simulation_entries(tmp_path) -> None:
    out = tmp_path / "drive"
    out.mkdir()
    (out / "notes.txt").write_text("mine")
    simulate(_small(), out, images=False, force=True)
    first = (out / "sensor_data" / "encoder.csv").read_text()
    simulate(_small(14.0), out, images=False, force=True)
    assert (out / "notes.txt").read_text() == "mine"
    assert (out / "sensor_data" / "encoder.csv").read_text() != first
    assert sorted(p.name for p in tmp_path.iterdir()) == ["drive"]
    assert not (out / INCOMPLETE_SIMULATION_MARKER).exists()


def test_failed_strict_run_leaves_no_trajectory(tmp_path, capsys) -> None:
    seq = tmp_path / "bad"
    simulate(_small(), seq, images=False)
    enc = seq / "sensor_data" / "encoder.csv"
    lines = enc.read_text().splitlines(keepends=True)
    lines[50] = "this is not an encoder row\n"
    enc.write_text("".join(lines))
    out = tmp_path / "run"
    capsys.readouterr()
    assert main(["run", str(seq), "--out", str(out), "--strict", "--no-camera",
                 "--no-progress"]) == 1
    err = capsys.readouterr().err
    assert "sensor_data/encoder.csv:51: encoder: wrong column count" in err, err
    assert not (out / "trajectory.tum").exists()
    assert not (out / "metrics.json").exists()
    # the same folder without --strict skips the row and writes every output
    assert main(["run", str(seq), "--out", str(out), "--no-camera", "--no-progress"]) == 0
    assert (out / "trajectory.tum").is_file()


def test_completed_run_without_poses_still_writes_its_trajectory(tmp_path) -> None:
    """A run that finished writes trajectory.tum even with no pose in E (an honest empty
    result, next to its metrics), unlike a failed one."""
    from gpsvwo.pipeline import Estimator

    seq = tmp_path / "still"
    simulate(_small(), seq, images=False)
    (seq / "sensor_data" / "gps.csv").unlink()
    out = tmp_path / "run"
    res = Estimator({"run": {"max_seconds": 3.0}}).run(seq, out_dir=out)
    assert len(res.trajectory) == 0
    assert (out / "trajectory.tum").read_text().startswith("# stamp_s")
    assert (out / "metrics.json").is_file()


def test_forked_simulation_workers_do_not_inherit_the_commands_signal_handlers():
    """``gpsvwo simulate`` turns SIGTERM into KeyboardInterrupt; a forked sensor worker that
    kept that handler printed a traceback whenever the pool stopped it (1 run in 4)."""
    code = ("import os, signal\n"
            "from gpsvwo.simulation.sensors import pool_worker_init\n"
            "def raise_ki(signum, frame):\n"
            "    raise KeyboardInterrupt\n"
            "signal.signal(signal.SIGTERM, raise_ki)\n"
            "pool_worker_init()\n"
            "os.kill(os.getpid(), signal.SIGTERM)\n"
            "import time; time.sleep(5)\n")
    out = subprocess.run([sys.executable, "-c", code], capture_output=True, text=True,
                         timeout=60)
    assert out.returncode == -signal.SIGTERM and out.stderr == ""
