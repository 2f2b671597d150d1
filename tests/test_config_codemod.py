"""tools/config_codemod.py: the rewrite of old back-end config attributes, driven by
gpsvwo.config_renames, is right, idempotent, and has nothing left to do in the repository."""

from __future__ import annotations

import importlib.util
import sys
from pathlib import Path

import pytest

ROOT = Path(__file__).resolve().parents[1]


@pytest.fixture(scope="module")
def codemod():
    spec = importlib.util.spec_from_file_location(
        "config_codemod", ROOT / "tools" / "config_codemod.py"
    )
    assert spec is not None and spec.loader is not None
    mod = importlib.util.module_from_spec(spec)
    sys.modules["config_codemod"] = mod
    spec.loader.exec_module(mod)
    return mod


OLD = """\
from gpsvwo.backends.msckf.config import MsckfConfig


class B:
    def f(self):
        cfg = self.config
        a = cfg.gps_sigma_m, self.config.gps_recovery_after_s, cfg.msckf.init_min_fixes
        if cfg.tri_gn_iterations and st.gps_bias is not None:
            return MsckfConfig().init_perturbed_sigma_deg

    def g(self):
        cfg = self.config
        return cfg.psd_tolerance


def h(x):
    return x.gps_sigma_m, MsckfConfig(init_yaw_error_deg=5.0, gps_bias_tau_s=0.0, max_clones=4)
"""

NEW = """\
from gpsvwo.backends.config import GpsBiasConfig, GpsConfig, InitConfig
from gpsvwo.backends.msckf.config import PSD_TOLERANCE, TRI_GN_ITERATIONS, MsckfConfig


class B:
    def f(self):
        cfg = self.config
        a = cfg.gps.sigma_m, self.config.recovery.streak_s, cfg.msckf.init.min_fixes
        if TRI_GN_ITERATIONS and st.gps_bias is not None:
            return MsckfConfig().init.perturbed_sigma_deg

    def g(self):
        return PSD_TOLERANCE


def h(x):
    return x.gps_sigma_m, MsckfConfig(max_clones=4,
                                      init=InitConfig(yaw_error_deg=5.0),
                                      gps=GpsConfig(bias=GpsBiasConfig(tau_s=0.0)))
"""


def test_the_rewrite_and_its_idempotence(codemod, tmp_path):
    f = tmp_path / "sample.py"
    f.write_text(OLD)
    assert codemod.main([str(f)]) == 0  # with ruff sorting the added imports
    assert f.read_text() == NEW
    assert codemod.main(["--check", str(f)]) == 0
    assert codemod.rewrite(NEW)[0] == NEW


def test_a_keyword_that_became_a_constant_is_reported_not_rewritten(codemod):
    text = "MsckfConfig(psd_tolerance=1e-6)\n"
    new, notes = codemod.rewrite(text, "x.py")
    assert new == text and notes and "psd_tolerance" in notes[0]


def test_nothing_in_the_repository_reads_an_old_attribute(codemod, capsys):
    paths = [
        str(ROOT / d) for d in ("backends", "frontend", "gpsvwo", "tests", "benchmarks", "examples")
    ]
    assert codemod.main(["--check", *paths]) == 0, capsys.readouterr().out
