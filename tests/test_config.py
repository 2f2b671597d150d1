from __future__ import annotations

import pytest

from gpsvwo.config import DatasetConfig, from_dict, to_dict
from gpsvwo.errors import ConfigError
from gpsvwo.run_config import Config, load_config


def test_defaults_and_round_trip():
    cfg = load_config(None)
    assert cfg == Config()
    assert load_config(to_dict(cfg)) == cfg


def test_yaml_file(tmp_path):
    f = tmp_path / "c.yaml"
    f.write_text("dataset:\n  strict: true\n  utm_zone: 33\n  gps_lever_arm_m: [0.1, 0, 1]\n"
                 "  rosbag:\n    gps_topic: /fix\n")
    cfg = load_config(f)
    assert cfg.dataset.strict is True
    assert cfg.dataset.utm_zone == 33
    assert cfg.dataset.gps_lever_arm_m == (0.1, 0.0, 1.0)
    assert cfg.dataset.rosbag.gps_topic == "/fix"


def test_unknown_key_names_key_and_valid_ones():
    with pytest.raises(ConfigError) as e:
        load_config({"dataset": {"utm_zon": 52}})
    msg = str(e.value)
    assert "dataset.utm_zon" in msg and "utm_zone" in msg and "strict" in msg


@pytest.mark.parametrize("data, needle", [
    ({"dataset": {"utm_zone": 0}}, "dataset.utm_zone"),
    ({"dataset": {"strict": "yes"}}, "dataset.strict"),
    ({"dataset": {"gps_lever_arm_m": [1, 2]}}, "expected 3 values"),
    ({"dataset": {"origin_lat_lon_alt": [95, 0, 0]}}, "out of range"),
    ({"dataset": {"rosbag": {"wheel_radius_m": -1.0}}}, "rosbag.wheel_radius_m"),
    ({"dataset": 3}, "expected a mapping"),
])
def test_bad_values(data, needle):
    with pytest.raises(ConfigError, match=needle.replace(".", r"\.")):
        load_config(data)


def test_bad_yaml_file(tmp_path):
    f = tmp_path / "bad.yaml"
    f.write_text("dataset: [unclosed\n")
    with pytest.raises(ConfigError, match="invalid YAML"):
        load_config(f)
    with pytest.raises(ConfigError, match="cannot read"):
        load_config(tmp_path / "missing.yaml")
    f.write_text("- a\n- b\n")
    with pytest.raises(ConfigError, match="mapping"):
        load_config(f)


def test_from_dict_direct():
    d = from_dict(DatasetConfig, {"utm_northern": False})
    assert d.utm_northern is False and d.utm_zone == 52
