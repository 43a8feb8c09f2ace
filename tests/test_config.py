"""Configuration: resolution order, TOML round trip, and one-line errors."""

from __future__ import annotations

import importlib.metadata
import tomllib

import pytest
from toy_components import ToyPlanner, ToyPlugin

from scaleframe.config import load_config, parse_value, raw_config, resolve
from scaleframe.errors import ConfigError
from scaleframe.plugins import load_plugins


@pytest.fixture(scope="module")
def pm():
    # only the toy components: the built-in ones would fill in defaults for every kind
    builtins = [ep.name for ep in importlib.metadata.entry_points(group="scaleframe")]
    return load_plugins(autoload=False, disabled=builtins, extra=[("toy", ToyPlugin())])


def test_method_picks_components_and_its_overrides(pm):
    cfg = load_config(pm, selections={"method": "toy-method"})
    assert cfg["planner"].name == "toy-planner"
    assert cfg["planner"].config.samples == 16  # the method's override of the default 256
    assert cfg["world"].name == "toy-world"


def test_user_choice_wins_over_the_method(pm):
    cfg = load_config(pm, overrides=["planner.samples=99"], selections={"method": "toy-method"})
    assert cfg["planner"].config.samples == 99
    other = load_config(pm, selections={"method": "toy-method", "planner": "toy-other"})
    assert other["planner"].config.samples == 256  # the method's override is for toy-planner


def test_resolved_toml_reads_back_to_the_same_config(pm, tmp_path):
    cfg = load_config(pm, overrides=["seed=7", "world.lighting=dusk", "planner.noise=[0.3, 0.1]"],
                      selections={"method": "toy-method"})
    path = tmp_path / "resolved.toml"
    path.write_text(cfg.to_toml())
    again = load_config(pm, files=[path])
    assert again.to_dict() == cfg.to_dict()
    assert tomllib.loads(cfg.to_toml())["world"] == {"name": "toy-world", "scale": 1.0,
                                                      "world_seed": 0, "lighting": "dusk"}


def test_build_uses_the_resolved_config(pm):
    planner = load_config(pm, overrides=["planner.name=toy-planner", "planner.horizon=2"]).build(
        "planner")
    assert isinstance(planner, ToyPlanner) and planner.config.horizon == 2


def test_unknown_top_level_key_is_named_in_full(pm):
    with pytest.raises(ConfigError, match=r"unknown config key no\.such\.key"):
        load_config(pm, overrides=["no.such.key=1"])


def test_unknown_field_suggests_the_nearest_valid_name(pm):
    with pytest.raises(ConfigError, match=r"planner\.sampels; did you mean planner\.samples\?"):
        load_config(pm, overrides=["planner.name=toy-planner", "planner.sampels=3"])
    with pytest.raises(ConfigError, match=r"did you mean seed\?"):
        load_config(pm, overrides=["sede=3"])


def test_a_field_of_another_component_of_the_kind_names_its_owner_not_itself():
    # temperature is a field of the mppi planner, not of random shooting's
    with pytest.raises(ConfigError) as err:
        load_config(load_plugins(), overrides=["planner.name=random", "planner.temperature=3"])
    text = str(err.value)
    assert "not a field of planner 'random'" in text and "'mppi'" in text and "did you mean" not in text
    assert "\n" not in text


def test_wrong_type_names_field_value_and_expected_type(pm):
    with pytest.raises(ConfigError) as err:
        load_config(pm, overrides=["world.name=toy-world", "world.scale=big"])
    assert "world.scale" in str(err.value) and "'big'" in str(err.value)
    assert "expected float" in str(err.value)
    with pytest.raises(ConfigError, match=r"world\.lighting: got 'noon'"):
        load_config(pm, overrides=["world.name=toy-world", "world.lighting=noon"])
    with pytest.raises(ConfigError, match=r"world\.scale: got -1"):
        load_config(pm, overrides=["world.name=toy-world", "world.scale=-1"])


def test_unknown_component_name_lists_choices(pm):
    with pytest.raises(ConfigError, match=r"planner\.name: no planner named 'mpi'; available: "
                                          r"toy-other, toy-planner"):
        load_config(pm, selections={"planner": "mpi"})


def test_fields_without_a_selected_component_are_an_error(pm):
    with pytest.raises(ConfigError, match=r"novelty\.k is set but no novelty is selected"):
        load_config(pm, overrides=["novelty.k=3"])


def test_set_values_parse_as_toml_else_as_strings():
    assert parse_value("3") == 3 and parse_value("0.2") == 0.2 and parse_value("true") is True
    assert parse_value("[1, 2]") == [1, 2] and parse_value("dusk") == "dusk"
    assert raw_config(overrides=["a.b=1", "a.c=x"]) == {"a": {"b": 1, "c": "x"}}


def test_malformed_set_and_files_are_one_line_errors(tmp_path, pm):
    with pytest.raises(ConfigError, match="expected KEY=VALUE"):
        raw_config(overrides=["world.scale"])
    bad = tmp_path / "bad.toml"
    bad.write_text("[world\nscale = 1")
    with pytest.raises(ConfigError, match=r"bad\.toml is not valid TOML"):
        raw_config(files=[bad])
    with pytest.raises(ConfigError, match=r"missing\.toml does not exist"):
        raw_config(files=[tmp_path / "missing.toml"])
    with pytest.raises(ConfigError, match="is a value, not a section"):
        resolve(raw_config(overrides=["seed=1", "seed.x=2"]), pm)


def test_scale_is_lost_off_the_ground_the_data_drove_on_only_with_a_controller_that_models_it():
    from scaleframe_plugins.methods.plugin import ScaleMethodConfig

    full = load_plugins()
    gate = ScaleMethodConfig().overrides["navigation"]["lost_ground_quantile"]
    assert gate is not None
    assert load_config(full).core.navigation.lost_ground_quantile == gate  # scale, pose controller
    assert load_config(full, selections={"method": "scale-vloc"}).core.navigation.lost_ground_quantile is None
    # the policy controller models no ground: the method's gate does not apply
    assert load_config(full, selections={"controller": "policy"}).core.navigation.lost_ground_quantile is None
    assert load_config(full, selections={"method": "scale-awr"}).core.navigation.lost_ground_quantile is None
    mine = load_config(full, overrides=["navigation.lost_ground_quantile=0.9"], selections={"method": "scale-vloc"})
    assert mine.core.navigation.lost_ground_quantile == 0.9  # the configuration's word wins
    off = load_config(full, overrides=["navigation.lost_ground_quantile=off"])
    assert off.core.navigation.lost_ground_quantile is None  # TOML has no null: "off" says it


def test_a_retired_map_setting_loads_at_its_old_default_and_is_refused_otherwise(pm):
    # a bundle written before the map's closures were chosen for global consistency holds these
    cfg = load_config(pm, overrides=["map.detour_max_m=40.0", "map.metric_cost=0.0"])
    assert "detour_max_m" not in cfg.core.map.model_dump()
    with pytest.raises(ConfigError, match="map.detour_max_m is no longer a setting: loop closures are chosen"):
        load_config(pm, overrides=["map.detour_max_m=3"])


def test_a_methods_settings_live_in_one_place_that_config_show_marks(capsys):
    from scaleframe.cli import main

    assert main(["config", "show", "--method", "scale-no-rnd", "--set", "navigation.goal_lookup=value"]) == 0
    lines = capsys.readouterr().out.splitlines()
    assert 'belief_likelihood = "place"  # method scale-no-rnd' in lines  # the method's own value
    assert 'goal_lookup = "value"' in lines  # the user's wins, and is not the method's
    assert "weight_novelty = 0.0  # method scale-no-rnd, fixed" in lines
    assert 'name = "cvae-gru"  # method scale-no-rnd' in lines


def test_a_method_field_of_before_loads_where_it_says_what_the_method_sets_and_is_refused_otherwise():
    pm = load_plugins()
    old = {"name": "scale", "recovery": True, "novelty_cost": True, "goal_lookup": "place",
           "belief_likelihood": "place", "lost_ground_quantile": 0.99, "overrides": {}}
    config = resolve({"method": old}, pm)
    assert config.core.navigation.goal_lookup == "place" and config.core.navigation.lost_ground_quantile == 0.99
    assert config["method"].config.overrides["navigation"]["belief_likelihood"] == "place"
    assert resolve({"method": {"name": "scale-norecovery", "recovery": False}}, pm).core.recovery.enabled is False
    with pytest.raises(ConfigError, match="method.goal_lookup is no longer a setting: set navigation.goal_lookup"):
        resolve({"method": {**old, "goal_lookup": "value"}}, pm)
    with pytest.raises(ConfigError, match="method.recovery is no longer a setting: set recovery.enabled"):
        resolve({"method": {"name": "scale", "recovery": False}}, pm)
