"""The mission config: paper values load, and every kind of bad input names its field and file."""

import pytest

from acr_flight.config import PAPER_CONFIG, ConfigError, MissionConfig, load_config


def test_paper_config_holds_design_values():
    cfg = load_config(PAPER_CONFIG)
    assert (cfg.map.width_m, cfg.map.height_m) == (2400, 2400)
    assert (cfg.users.num_users, cfg.fleet.num_agents, cfg.fleet.num_non_agents) == (25, 4, 3)
    assert cfg.camera.resolutions_p == (720, 1080, 2160)
    assert cfg.coverage_radius_m == pytest.approx((500.0, 408.248, 288.675), abs=1e-3)
    assert cfg.camera_power_w == pytest.approx((5.0, 4.08248, 2.88675), abs=1e-5)
    assert (cfg.energy.hover_power_w, cfg.energy.cruise_power_w) == (128.89, 170.32)
    assert cfg.fleet.cruise_speed_mps * 60 == pytest.approx(cfg.actions.alpha_m, rel=2e-3)
    assert cfg.reward.overlap_threshold == 0.5
    assert cfg.survey_altitude_of(3) == 65.0
    assert cfg == MissionConfig()  # the YAML and the code's defaults agree


def test_keyword_overrides():
    cfg = load_config(fleet__num_agents=2, reward={"rho_u": 5.0})
    assert cfg.fleet.num_agents == 2 and cfg.reward.rho_u == 5.0 and cfg.reward.rho_c == 1.0


@pytest.mark.parametrize(
    "yaml_text, field",
    [
        ("fleet:\n  num_agnts: 4\n", "fleet.num_agnts"),
        ("fleet:\n  num_agents: four\n", "fleet.num_agents"),
        ("users:\n  num_users: -3\n", "users.num_users"),
        ("camera:\n  resolutions_p: []\n", "camera.resolutions_p"),
        ("map:\n  width_m: 200\n  height_m: 200\n", "map.width_m"),
        ("camera:\n  resolutions_p: [1080, 720]\n", "camera.resolutions_p"),
    ],
)
def test_bad_config_names_field_and_file(tmp_path, yaml_text, field):
    path = tmp_path / "bad.yaml"
    path.write_text(yaml_text)
    with pytest.raises(ConfigError) as err:
        load_config(path)
    assert str(path) in str(err.value)
    assert field in str(err.value)


def test_unreadable_and_non_mapping(tmp_path):
    with pytest.raises(ConfigError, match="cannot read"):
        load_config(tmp_path / "missing.yaml")
    p = tmp_path / "list.yaml"
    p.write_text("- 1\n- 2\n")
    with pytest.raises(ConfigError, match="mapping"):
        load_config(p)


@pytest.mark.parametrize("text", ["", "# nothing here yet\n", "{}\n"])
def test_an_empty_config_is_refused_not_flown_as_the_defaults(tmp_path, text):
    p = tmp_path / "empty.yaml"
    p.write_text(text)
    with pytest.raises(ConfigError, match="empty"):
        load_config(p)
