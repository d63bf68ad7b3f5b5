"""config: one schema for YAML, Python and ROS parameters; datasheet units in, SI out.

The shipped config/zupt.yaml is the defaults, keyed ``/**`` (any node name);
``alignment.initial_yaw_deg`` is an ENU yaw (REP-103, counter-clockwise from odom +x, default
90 = north), converted once to the core's NED yaw (clockwise from north).
"""

import math
from pathlib import Path

import pytest

from zupt_ros import ConfigError, NavConfig
from zupt_ros.core.config import default_yaml, parameter_schema

REPO = Path(__file__).resolve().parents[1]


def test_shipped_yaml_is_the_defaults():
    assert NavConfig.from_yaml(REPO / "config" / "zupt.yaml") == NavConfig()
    assert (REPO / "config" / "zupt.yaml").read_text() == default_yaml()


def test_shipped_yaml_is_keyed_for_every_node_name():
    import yaml

    tree = yaml.safe_load((REPO / "config" / "zupt.yaml").read_text())
    assert list(tree) == ["/**"] and "ros__parameters" in tree["/**"]


def test_initial_yaw_is_enu_and_converted_once_to_ned():
    def ned(enu_deg):
        return NavConfig().replace(**{"alignment.initial_yaw_deg": enu_deg}).alignment \
            .initial_yaw_ned_rad
    assert NavConfig().alignment.initial_yaw_deg == 90.0
    assert ned(90.0) == pytest.approx(0.0)  # north
    assert ned(0.0) == pytest.approx(math.pi / 2)  # odom +x = east
    assert ned(180.0) == pytest.approx(-math.pi / 2)  # west
    assert ned(-90.0) == pytest.approx(math.pi)  # south


def test_yaml_with_nested_ros_parameters(tmp_path):
    p = tmp_path / "x.yaml"
    p.write_text("zupt_node:\n  ros__parameters:\n    imu:\n      gyro_arw_deg_rt_h: 0.21\n"
                 "      accel_vrw_mg_rt_hz: 0.14\n    detector:\n      type: are\n"
                 "    zupt:\n      sigma_mps: 0.02\n")
    cfg = NavConfig.from_yaml(p)
    assert cfg.imu.gyro_arw_deg_rt_h == 0.21
    assert cfg.detector.type == "are"
    assert cfg.zupt.sigma_mps == 0.02
    assert cfg.filter.states == NavConfig().filter.states  # untouched keys keep defaults


def test_si_views_convert_once():
    cfg = NavConfig().replace(**{"imu.gyro_arw_deg_rt_h": 0.21, "imu.accel_vrw_mg_rt_hz": 0.14})
    assert cfg.imu.arw_rad_per_sqrt_s == pytest.approx(0.21 * math.pi / 180 / 60)
    assert cfg.imu.vrw_m_s_per_sqrt_s == pytest.approx(0.14e-3 * 9.80665)


def test_detector_settings_in_samples_follow_the_rate():
    d = NavConfig().detector
    assert d.to_params(100.0, 9.81).window_samples == 2
    assert d.to_params(400.0, 9.81).window_samples == 8
    assert d.to_params(400.0, 9.81).threshold == 3.0e4  # 0 in the file = the type's default


@pytest.mark.parametrize("key,value,words", [
    ("zupt.sigma_mps", -1.0, "outside"),
    ("imu.gyro_arw_deg_rt_h", float("nan"), "finite"),
    ("detector.type", "magic", "not one of"),
    ("filter.states", 12, "not one of"),
    ("zupt.sigma_mps", "fast", "must be a number"),
    ("imu.no_such_key", 1.0, "unknown configuration key"),
])
def test_bad_values_are_refused_with_the_key_named(key, value, words):
    with pytest.raises(ConfigError) as err:
        NavConfig().replace(**{key: value})
    assert words in str(err.value)
    assert key.split(".")[0] in str(err.value)


def test_zaru_needs_the_bias_states():
    with pytest.raises(ConfigError, match="states = 15"):
        NavConfig().replace(**{"zupt.zaru": True, "filter.states": 9})
    assert NavConfig().replace(**{"zupt.zaru": True, "filter.states": 15}).zupt.zaru


def test_unreadable_or_invalid_files_give_config_errors(tmp_path):
    with pytest.raises(ConfigError, match="cannot read"):
        NavConfig.from_yaml(tmp_path / "missing.yaml")
    bad = tmp_path / "bad.yaml"
    bad.write_text("zupt_node: [unclosed")
    with pytest.raises(ConfigError, match="not valid YAML"):
        NavConfig.from_yaml(bad)


def test_schema_describes_every_key_with_unit_and_range():
    schema = parameter_schema()
    assert set(schema) == set(NavConfig().to_flat())
    for key, entry in schema.items():
        assert entry["description"], key
        if isinstance(entry["default"], float):
            assert entry["min"] is not None and entry["max"] is not None, key
    assert schema["imu.gyro_arw_deg_rt_h"]["unit"] == "deg/sqrt(h)"
    assert schema["filter.states"]["read_only"] is True


def test_infinite_integer_values_are_config_errors():
    with pytest.raises(ConfigError, match="must be an integer"):
        NavConfig().replace(**{"node.path_length": float("inf")})
    with pytest.raises(ConfigError, match="must be an integer"):
        NavConfig().replace(**{"node.path_length": float("nan")})
