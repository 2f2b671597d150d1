"""Nothing lost (issue 10.6): an interrupted ``gpsvwo run`` has already written its trajectory
up to that point (flushed every ``run.flush_every_s``), in whole lines; a new run never
overwrites an earlier output folder without ``--force``.

Each test runs ``gpsvwo run`` in a subprocess (no camera) and stops it with SIGKILL, SIGINT
or SIGTERM once poses have been written. The interrupted runs use a simulated 400 s drive
(several seconds of run time after the first pose, a margin the 120 s Plaza1 sample lacks).

The child gets SIGINT's default disposition back: a process started in the background of
a non-interactive shell (``cmd &``, as CI jobs often are) inherits SIGINT *ignored*, and
Python then installs no KeyboardInterrupt handler, so Ctrl-C could not be tested there.
"""

from __future__ import annotations

import json
import os
import signal
import subprocess
import sys
import time
from pathlib import Path

import numpy as np
import pytest

from gpsvwo.data import sample_dataset_path
from gpsvwo.evaluation.trajectory_io import read_tum

ENV = {**os.environ, "OPENBLAS_NUM_THREADS": "1"}


def _default_sigint() -> None:
    """In the child before exec: SIGINT back to its default (see the module docstring)."""
    signal.signal(signal.SIGINT, signal.SIG_DFL)


def _cmd(out: Path, config: Path | None = None, *extra: str,
         dataset: Path | None = None) -> list[str]:
    data = dataset if dataset is not None else sample_dataset_path()
    cmd = [sys.executable, "-m", "gpsvwo", "run", str(data), "--no-camera",
           "--out", str(out), "--no-progress", *extra]
    if config is not None:
        cmd += ["--config", str(config)]
    return cmd


@pytest.fixture(scope="module")
def flush_config(tmp_path_factory) -> Path:
    p = tmp_path_factory.mktemp("cfg") / "fast_flush.yaml"
    # flushed often: after the alignment the rest of the sample takes only ~2 s of wall time,
    # so the signal must go as soon as the first poses are on disk
    p.write_text("run:\n  flush_every_s: 0.02\n")
    return p


@pytest.fixture(scope="module")
def drive(tmp_path_factory) -> Path:
    """A 400 s simulated city drive without camera (white GPS): a few seconds of run time."""
    from fault_runs import white_city_drive

    return white_city_drive(tmp_path_factory.mktemp("interrupt") / "drive", 400.0, 5,
                            camera=False)


@pytest.fixture(scope="module")
def reference(tmp_path_factory, flush_config, drive) -> np.ndarray:
    """Poses of an uninterrupted run over the first 75 s (the same code path); the GPS
    alignment comes well inside it."""
    out = tmp_path_factory.mktemp("ref") / "run"
    r = subprocess.run(_cmd(out, flush_config, "--max-seconds", "75", dataset=drive),
                       capture_output=True, text=True, timeout=300, env=ENV)
    assert r.returncode == 0, r.stderr
    t = read_tum(out / "trajectory.tum", strict=True)
    assert len(t) > 20, "the reference holds too few poses to compare against"
    return np.column_stack([t.stamps_ns.astype(np.float64), t.p_A_B])


def _pose_lines(path: Path) -> int:
    try:
        return sum(1 for line in path.read_text().splitlines() if line and line[0] != "#")
    except FileNotFoundError:
        return 0


def _start_and_wait(out: Path, config: Path, drive: Path, min_poses: int = 3,
                    timeout_s: float = 120) -> subprocess.Popen:
    proc = subprocess.Popen(_cmd(out, config, dataset=drive), stdout=subprocess.PIPE,
                            stderr=subprocess.PIPE, text=True, env=ENV,
                            preexec_fn=_default_sigint)
    t0 = time.monotonic()
    while _pose_lines(out / "trajectory.tum") < min_poses:
        if proc.poll() is not None:
            pytest.fail(f"the run ended before it was interrupted: {proc.stderr.read()}")
        if time.monotonic() - t0 > timeout_s:
            proc.kill()
            pytest.fail("no poses written in time")
        time.sleep(0.02)
    return proc


def _check_partial(out: Path, reference: np.ndarray, at_least: int) -> int:
    traj = read_tum(out / "trajectory.tum", strict=True)   # whole lines only: no partial line
    assert len(traj) >= at_least
    assert np.all(np.diff(traj.stamps_ns) > 0)
    # the poses written are those an uninterrupted run writes (compare on the common stamps)
    common, ia, ib = np.intersect1d(traj.stamps_ns.astype(np.float64), reference[:, 0],
                                    return_indices=True)
    assert len(common) >= min(len(traj), len(reference)) - 1 and len(common) >= 1
    np.testing.assert_allclose(traj.p_A_B[ia], reference[ib, 1:], atol=2e-6)
    return len(traj)


def test_sigkill_leaves_the_flushed_trajectory(tmp_path, flush_config, reference,
                                               drive) -> None:
    out = tmp_path / "run"
    proc = _start_and_wait(out, flush_config, drive)
    seen = _pose_lines(out / "trajectory.tum")
    proc.send_signal(signal.SIGKILL)
    proc.wait(timeout=30)
    assert proc.returncode == -signal.SIGKILL
    _check_partial(out, reference, at_least=seen)
    assert not (out / "metrics.json").exists()


@pytest.mark.parametrize("sig", [signal.SIGINT, signal.SIGTERM], ids=["SIGINT", "SIGTERM"])
def test_ctrl_c_and_sigterm_stop_cleanly(tmp_path, flush_config, reference, drive,
                                         sig) -> None:
    out = tmp_path / "run"
    proc = _start_and_wait(out, flush_config, drive)
    seen = _pose_lines(out / "trajectory.tum")
    proc.send_signal(sig)
    _, err = proc.communicate(timeout=60)
    assert proc.returncode == 130, err
    assert "Traceback" not in err
    assert "interrupted" in err and "holds the poses up to here" in err
    _check_partial(out, reference, at_least=seen)


def test_no_overwrite_without_force(tmp_path) -> None:
    out = tmp_path / "run"
    first = subprocess.run(_cmd(out, None, "--max-seconds", "8"), capture_output=True,
                           text=True, timeout=300, env=ENV)
    assert first.returncode == 0, first.stderr
    before = {p.name: p.read_bytes() for p in out.iterdir()}
    assert {"trajectory.tum", "metrics.json", "extrinsic.csv"} <= set(before)

    again = subprocess.run(_cmd(out, None, "--max-seconds", "5"), capture_output=True,
                           text=True, timeout=300, env=ENV)
    assert again.returncode == 1
    assert "not empty" in again.stderr and "--force" in again.stderr
    assert "Traceback" not in again.stderr
    assert {p.name: p.read_bytes() for p in out.iterdir()} == before   # untouched

    (out / "notes.txt").write_text("mine\n")
    forced = subprocess.run(_cmd(out, None, "--max-seconds", "5", "--force"),
                            capture_output=True, text=True, timeout=300, env=ENV)
    assert forced.returncode == 0, forced.stderr
    m = json.loads((out / "metrics.json").read_text())
    assert m["duration_s"] <= 5.0 + 1e-6                  # the new run's metrics
    assert (out / "notes.txt").read_text() == "mine\n"    # other files are left alone
