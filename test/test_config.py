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


# -- parameter files: one loader, one set of rules (NavConfig.from_yaml, zupt_replay --config,
#    zupt_demo --config and zupt_node's --params-file all go through load_parameter_file) --------
def _file(tmp_path, text, name="p.yaml"):
    path = tmp_path / name
    path.write_bytes(text.encode() if isinstance(text, str) else text)
    return path


def _ros(body):
    return "zupt_node:\n  ros__parameters:\n" + body


def _alias_bomb(levels=9, width=9):
    lines = ['a0: &a0 ["lol", "lol", "lol", "lol", "lol", "lol", "lol", "lol", "lol"]']
    for i in range(1, levels):
        lines.append(f"a{i}: &a{i} [" + ", ".join([f"*a{i - 1}"] * width) + "]")
    return "\n".join(lines) + "\n"


@pytest.mark.parametrize("text, words", [
    (_ros("    imu:\n      gyro_arw_deg_rt_h: 0.2\xff\n").encode("latin-1"),
     "not UTF-8 text (byte 0xff at offset"),
    (_ros("    node:\n      path_length: " + "9" * 400 + "\n"),
     "node.path_length = 9999"),
    (_ros("    zupt:\n      sigma_mps: " + "9" * 400 + "\n"), "too large"),
    (_ros(""), "ros__parameters must be a mapping of parameters, got None"),
    (_ros("    5\n"), "ros__parameters must be a mapping of parameters, got 5"),
    ("zupt_node: 3\n", "unknown configuration key 'zupt_node'"),
    ("42\n", "must be a mapping"),
    ("- imu\n- zupt\n", "must be a mapping"),
    ("", "empty parameter file"),
    (_alias_bomb(), "anchors and aliases"),
    ("imu: &x {gyro_arw_deg_rt_h: 0.2}\nzupt: *x\n", "anchors and aliases"),
    (_ros("    bogus:\n      x: 1\n"), "unknown configuration key 'bogus.x'"),
    (_ros("    imu:\n      gyro_arw: 0.2\n"), "unknown configuration key 'imu.gyro_arw'"),
    (_ros('    node:\n      world_frame: ""\n'), "node.world_frame = '' must be a non-empty"),
    (_ros('    frames:\n      body: "imu link"\n'), "frames.body"),
    (_ros("    frames:\n      body: odom\n"), "must differ"),
    (_ros("    node:\n      path_length: 2.5\n"), "node.path_length must be an integer, got 2.5"),
    (_ros("    zupt:\n      sigma_mps: '0.02'\n"), "zupt.sigma_mps must be a number"),
    (_ros("    zupt:\n      sigma_mps: .nan\n"), "zupt.sigma_mps must be finite"),
    (_ros("    zupt:\n      sigma_mps: 0.02\n      sigma_mps: 0.03\n"), "appears twice"),
    ("other_node:\n  ros__parameters:\n    x: 1\n", "no parameters for /zupt_node"),
    ("[" * 200 + "]" * 200 + "\n", "nested deeper than"),
])
def test_bad_parameter_files_are_one_config_error_naming_the_problem(tmp_path, text, words):
    path = _file(tmp_path, text)
    with pytest.raises(ConfigError) as err:
        NavConfig.from_yaml(path)
    message = str(err.value)
    assert words in message
    assert message.startswith(str(path))
    assert "\n" not in message and len(message) < 500


def test_a_large_alias_bomb_is_refused_at_its_first_anchor(tmp_path):
    """A billion-laughs file within the size cap: refused while composing, so nothing is
    expanded (the message names line 1, where the first anchor is)."""
    path = _file(tmp_path, _alias_bomb(levels=40, width=40))
    with pytest.raises(ConfigError, match="line 1: YAML anchors and aliases"):
        NavConfig.from_yaml(path)


def test_oversized_parameter_file_is_refused_unparsed(tmp_path):
    from zupt_ros.core.config import MAX_PARAMETER_FILE_BYTES
    path = _file(tmp_path, _ros("    imu:\n      gyro_arw_deg_rt_h: 0.2\n")
                 + "#" * MAX_PARAMETER_FILE_BYTES + "\n")
    with pytest.raises(ConfigError, match="larger than"):
        NavConfig.from_yaml(path)


def test_numbers_follow_one_rule_int_for_float_and_whole_float_for_int(tmp_path):
    """``1`` for a float key is 1.0; ``1e2`` (a float to rcl, a string to plain YAML 1.1) is a
    number, and a whole float is accepted for an integer key -- as zupt_node reads them."""
    cfg = NavConfig.from_yaml(_file(tmp_path, _ros(
        "    zupt:\n      sigma_mps: 1\n    node:\n      path_length: 1e2\n"
        "      publish_rate_hz: 1e2\n    imu:\n      gyro_arw_deg_rt_h: 2.5e-1\n")))
    assert cfg.zupt.sigma_mps == 1.0 and isinstance(cfg.zupt.sigma_mps, float)
    assert cfg.node.path_length == 100 and isinstance(cfg.node.path_length, int)
    assert cfg.node.publish_rate_hz == 100.0
    assert cfg.imu.gyro_arw_deg_rt_h == 0.25


def test_ros_file_forms_select_this_nodes_entries(tmp_path):
    """Wildcard and namespaced entries apply in file order; other nodes' entries are theirs;
    rclpy's own parameters (use_sim_time, qos_overrides.*) are accepted and not stored."""
    text = ("/**:\n  ros__parameters:\n    use_sim_time: true\n    zupt:\n      sigma_mps: 0.03\n"
            "zupt_node:\n  ros__parameters:\n    imu.gyro_arw_deg_rt_h: 0.3\n"
            "    qos_overrides:\n      /imu:\n        subscription:\n          depth: 5\n"
            "other_node:\n  ros__parameters:\n    anything: 1\n"
            "/left:\n  zupt_node:\n    ros__parameters:\n      zupt:\n        sigma_mps: 0.04\n")
    path = _file(tmp_path, text)
    cfg = NavConfig.from_yaml(path)
    assert (cfg.zupt.sigma_mps, cfg.imu.gyro_arw_deg_rt_h) == (0.03, 0.3)
    assert NavConfig.from_yaml(path, namespace="/left").zupt.sigma_mps == 0.04


def test_bare_sections_are_accepted_with_the_same_rules(tmp_path):
    assert NavConfig.from_yaml(_file(tmp_path, "zupt:\n  sigma_mps: 1\n")).zupt.sigma_mps == 1.0
    with pytest.raises(ConfigError, match="unknown configuration key 'zupt.sigma_mpz'"):
        NavConfig.from_yaml(_file(tmp_path, "zupt:\n  sigma_mpz: 1\n"))
