"""The root config by file: back-end choice, unknown keys at every level, ``gpsvwo config``."""

from __future__ import annotations

import dataclasses

import pytest
import yaml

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
    assert {"dataset", "dataset.rosbag", "frontend", "frontend.wheel_noise", "klt", "msckf",
            "smoother", "run"} <= set(SECTIONS)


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
        load_config({"msckf": {"varaint": "vwo"}})


@pytest.mark.parametrize("data, needle", [
    ({"backend": "ekf"}, "valid: msckf, smoother"),
    ({"tracker": "orb"}, "tracker: must be one of"),
    ({"msckf": {"variant": "gps"}}, "msckf.variant: must be one of"),
    ({"smoother": {"lag_s": "long"}}, "smoother.lag_s: expected a number"),
    ({"run": {"reorder_max_items": 0}}, "run.reorder_max_items"),
    ({"msckf": 3}, "msckf: expected a mapping"),
])
def test_bad_values_name_the_key(data, needle):
    with pytest.raises(ConfigError, match=needle.replace(".", r"\.")):
        load_config(data)


def test_the_backend_is_chosen_by_config_alone():
    cfg = load_config({"backend": "smoother", "smoother": {"variant": "vwo"},
                       "msckf": {"variant": "gps-vwo-fixed"}})
    assert cfg.backend_options is cfg.smoother and cfg.active_variant == "vwo"
    assert dataclasses.replace(cfg, backend="msckf").active_variant == "gps-vwo-fixed"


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
                       "msckf": {"variant": "vwo", "init_yaw_error_deg": 120.0,
                                 "gps_sigma_m": [2.0, 2.0, 1e-3]},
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
    g.write_text("backend: smoother\nsmoother:\n  variant: gps-vwo-fixed\n")
    assert main(["config", "--dump", "--config", str(g)]) == 0
    dumped = capsys.readouterr().out
    f.write_text(dumped)
    assert load_config(f) == load_config(g)


def test_cli_bad_config_is_one_line_not_a_traceback(tmp_path, capsys):
    f = tmp_path / "bad.yaml"
    f.write_text("msckf:\n  gps_sigma: [1, 1, 2]\n")
    assert main(["config", "--config", str(f)]) == 1
    err = capsys.readouterr().err
    assert "msckf.gps_sigma" in err and "gps_sigma_m" in err and "Traceback" not in err
    assert main(["config"]) == 1
    assert "nothing to do" in capsys.readouterr().err
    assert main(["run", "nowhere", "--out", str(tmp_path / "o"), "--config", str(f)]) == 1
    assert "msckf.gps_sigma" in capsys.readouterr().err
