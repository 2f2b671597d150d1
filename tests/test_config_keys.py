"""The root config by file: back-end choice, unknown keys at every level, ``gpsvwo config``."""

from __future__ import annotations

import dataclasses

import pytest
import yaml

from gpsvwo.backends.base import Variant
from gpsvwo.backends.config import GpsConfig, InitConfig
from gpsvwo.backends.msckf import MsckfConfig
from gpsvwo.backends.smoother import SmootherConfig
from gpsvwo.cli import main
from gpsvwo.commands.config import dump_yaml, iter_keys, undocumented, yaml_scalar
from gpsvwo.config import to_dict
from gpsvwo.errors import ConfigError
from gpsvwo.run_config import Config, load_config

SECTIONS = [k.path for k in iter_keys(Config) if k.section is not None]


def _nested(path: str, leaf: dict) -> dict:
    out: dict = leaf
    for part in reversed(path.split(".")):
        out = {part: out}
    return out


def test_the_tree_has_every_section():
    assert {"dataset", "dataset.rosbag", "frontend", "frontend.wheel_noise", "klt", "init",
            "gps", "gps.bias", "recovery", "visual", "msckf", "smoother", "run"} <= set(SECTIONS)


@pytest.mark.parametrize("path", ["", *SECTIONS])
def test_unknown_key_at_every_level_names_it_and_lists_the_valid_ones(path):
    data = _nested(path, {"no_such_key": 1}) if path else {"no_such_key": 1}
    with pytest.raises(ConfigError) as e:
        load_config(data)
    msg = str(e.value)
    full = f"{path}.no_such_key" if path else "no_such_key"
    assert f"'{full}'" in msg
    valid = [k.name for k in iter_keys(Config) if k.path == f"{path}.{k.name}"
             or (not path and k.depth == 0)]
    assert valid and all(v in msg for v in valid), msg


def test_a_typo_gets_a_suggestion():
    with pytest.raises(ConfigError, match=r"did you mean 'variant'"):
        load_config({"varaint": "vwo"})


@pytest.mark.parametrize("data, needle", [
    ({"backend": "ekf"}, "valid: msckf, smoother"),
    ({"tracker": "orb"}, "tracker: must be one of"),
    ({"variant": "gps"}, "variant: must be one of"),
    ({"gps": {"sigma_m": [1, -1, 2]}}, "gps.sigma_m: element 1: must be > 0"),
    ({"gps": {"bias": {"tau_s": -1}}}, "gps.bias.tau_s: must be >= 0"),
    ({"init": {"min_distance_m": 50, "max_distance_m": 40}}, "init.max_distance_m"),
    ({"msckf": {"max_clones": 1}}, "msckf.max_clones: must be >= 2"),
    ({"klt": {"window_px": 10}}, "klt.window_px: must be odd"),
    ({"smoother": {"lag_s": "long"}}, "smoother.lag_s: expected a number"),
    ({"run": {"reorder_window_s": 61}}, "run.reorder_window_s: must be in"),
    ({"msckf": 3}, "msckf: expected a mapping"),
])
def test_bad_values_name_the_key(data, needle):
    with pytest.raises(ConfigError, match=needle.replace(".", r"\.")):
        load_config(data)


def test_the_backend_is_chosen_by_config_alone():
    cfg = load_config({"backend": "smoother", "variant": "vwo",
                       "gps": {"sigma_m": [2, 2, 3]}, "recovery": {"streak_s": 12.0}})
    assert cfg.backend_options is cfg.smoother and cfg.active_variant == "vwo"
    # the shared sections are the root's, in both back-ends: the same variant by construction
    for sec in (cfg.msckf, cfg.smoother):
        assert sec.variant is Variant.VWO and sec.gps is cfg.gps and sec.recovery is cfg.recovery
    other = dataclasses.replace(cfg, backend="msckf")
    assert other.backend_options is other.msckf and other.active_variant == "vwo"
    changed = dataclasses.replace(cfg, variant=Variant.GPS_VWO_FIXED)
    assert changed.msckf.variant is changed.smoother.variant is Variant.GPS_VWO_FIXED


@pytest.mark.parametrize("data, new", [
    ({"msckf": {"gps_sigma_m": [1, 1, 2]}}, "gps.sigma_m"),
    ({"msckf": {"variant": "vwo"}}, "variant"),
    ({"smoother": {"recovery_pose_sigma_m": 3.0}}, "recovery.pose_sigma_m"),
    ({"msckf": {"gps_recovery_sigma_m": 3.0}}, "recovery.pose_sigma_m"),
    ({"msckf": {"gps_recovery_after_s": 5.0}}, "recovery.streak_s"),
    ({"smoother": {"gps_reject_streak_s": 5.0}}, "recovery.streak_s"),
    ({"smoother": {"max_features_per_keyframe": 50}}, "visual.max_features"),
    ({"msckf": {"gps_bias_tau_s": 0.0}}, "gps.bias.tau_s"),
])
def test_an_old_key_names_its_new_one(data, new):
    with pytest.raises(ConfigError, match=f"was renamed: use '{new}'"):
        load_config(data)


@pytest.mark.parametrize("data, why", [
    ({"msckf": {"fej": False}}, "fix is the behaviour: first-estimate Jacobians"),
    ({"smoother": {"hold_gps_poses": False}}, "fix is the behaviour: keyframes with a GPS"),
    ({"msckf": {"psd_tolerance": 1e-6}}, "PSD_TOLERANCE"),
    ({"msckf": {"gps_bias": False}}, "gps.bias.tau_s: 0"),
    ({"msckf": {"gps_recovery": False}}, "recovery.streak_s: 0"),
    ({"smoother": {"extrinsic": "yaw"}}, "yaw only"),
    ({"frontend": {"slip_bracket": False}}, "behaviour"),
    ({"klt": {"lk_retry": True}}, "measured better"),
    ({"run": {"reorder_max_items": 10}}, "REORDER_MAX_ITEMS"),
])
def test_a_removed_key_says_why(data, why):
    with pytest.raises(ConfigError, match="was removed") as e:
        load_config(data)
    assert why in str(e.value)


def test_a_shared_section_inside_a_back_end_is_refused():
    with pytest.raises(ConfigError, match="set it at the top level \\('gps:'\\)"):
        load_config({"msckf": {"gps": {"sigma_m": [1, 1, 2]}}})


def test_every_renamed_key_exists():
    paths = {k.path for k in iter_keys(Config)}
    from gpsvwo.run_config import LEGACY

    assert set(LEGACY.renamed.values()) <= paths
    assert not set(LEGACY.renamed) & paths and not set(LEGACY.removed) & paths


def test_the_constraints_are_declared_not_written_per_class():
    """Every section is checked by the one generic validator (gpsvwo.config.Section): no
    section writes its own ``__post_init__`` (the root composes, then calls it)."""
    from gpsvwo.config import Section

    classes = {k.section for k in iter_keys(Config) if k.section is not None}
    assert len(classes) >= 12
    for cls in classes:
        assert issubclass(cls, Section) and cls.__post_init__ is Section.__post_init__, cls
    with pytest.raises(ConfigError, match=r"^msckf\.max_clones: must be >= 2, got 1$"):
        MsckfConfig(max_clones=1)
    with pytest.raises(ConfigError, match=r"^gps\.sigma_m: element 0: must be > 0"):
        GpsConfig(sigma_m=(0.0, 1.0, 1.0))
    with pytest.raises(ConfigError, match=r"^smoother\.gps_robust: must be one of"):
        SmootherConfig(gps_robust="l1")  # type: ignore[arg-type]
    with pytest.raises(ConfigError, match=r"^init\.min_fixes: expected an integer"):
        InitConfig(min_fixes=3.5)  # type: ignore[arg-type]


def test_every_key_is_documented():
    assert undocumented(Config) == []


def test_dump_loads_back_to_the_defaults(tmp_path):
    text = dump_yaml(Config())
    f = tmp_path / "c.yaml"
    f.write_text(text)
    assert load_config(f) == Config()
    # every key is there, each after a comment
    lines = text.splitlines()
    for k in iter_keys(Config):
        i = next(i for i, ln in enumerate(lines)
                 if ln.strip().startswith(f"{k.name}:") and ln.startswith("  " * k.depth))
        assert lines[i - 1].lstrip().startswith("#"), k.path


def test_dump_of_a_changed_config_round_trips(tmp_path):
    cfg = load_config({"backend": "smoother", "tracker": "none",
                       "dataset": {"gps_lever_arm_m": [0.1, -0.2, 1.5],
                                   "origin_lat_lon_alt": [36.5, 127.25, 60.0],
                                   "rosbag": {"gps_topic": "/fix"}},
                       "variant": "vwo", "init": {"yaw_error_deg": 120.0},
                       "gps": {"sigma_m": [2.0, 2.0, 1e-3], "bias": {"tau_s": 30.0}},
                       "recovery": {"pose_sigma_m": 4.0},
                       "msckf": {"max_clones": 8},
                       "smoother": {"lag_s": 2.5, "planar_sigma_rad": 1e-4},
                       "run": {"max_seconds": 30.0, "reorder_window_s": 0.25}})
    f = tmp_path / "c.yaml"
    f.write_text(dump_yaml(cfg))
    back = load_config(f)
    assert back == cfg and back != Config()
    assert to_dict(back) == to_dict(cfg)


@pytest.mark.parametrize("value", [1e-6, 103.92304845413264, 1e4, 0.1, -3.0, None, True,
                                   (1.0, 2.0, 3.0), "text: with colon", "gps-vwo"])
def test_scalars_survive_yaml(value):
    back = yaml.safe_load(yaml_scalar(value))
    assert back == (list(value) if isinstance(value, tuple) else value)


def test_cli_dump_and_check(tmp_path, capsys):
    assert main(["config", "--dump"]) == 0
    out = capsys.readouterr().out
    assert out.startswith("# gpsvwo configuration")
    f = tmp_path / "c.yaml"
    f.write_text(out)
    assert load_config(f) == Config()
    assert main(["config", "--config", str(f)]) == 0
    assert "valid (backend msckf, variant gps-vwo)" in capsys.readouterr().out
    g = tmp_path / "mine.yaml"
    g.write_text("backend: smoother\nvariant: gps-vwo-fixed\n")
    assert main(["config", "--dump", "--config", str(g)]) == 0
    dumped = capsys.readouterr().out
    f.write_text(dumped)
    assert load_config(f) == load_config(g)


def test_cli_bad_config_is_one_line_not_a_traceback(tmp_path, capsys):
    f = tmp_path / "bad.yaml"
    f.write_text("gps:\n  sigma: [1, 1, 2]\n")
    assert main(["config", "--config", str(f)]) == 1
    err = capsys.readouterr().err
    assert "gps.sigma" in err and "sigma_m" in err and "Traceback" not in err
    assert main(["config"]) == 1
    assert "nothing to do" in capsys.readouterr().err
    assert main(["run", "nowhere", "--out", str(tmp_path / "o"), "--config", str(f)]) == 1
    assert "gps.sigma" in capsys.readouterr().err
