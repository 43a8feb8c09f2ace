"""The deployed model's contract, one source for each setting, and what an evaluation may read."""

from __future__ import annotations

import pytest

from scaleframe.config import load_config
from scaleframe.deployment import PACKAGED
from scaleframe.errors import ConfigError
from scaleframe.interfaces import DeployedModel, SimulatedWorldSettings, WorldSettings
from scaleframe.plugins import load_plugins


def test_the_shipped_bundle_is_a_deployed_model_whose_d_max_is_its_value_functions():
    from scaleframe.bundle import load_bundle

    bundle = load_bundle(PACKAGED / "garden-bundle")
    assert isinstance(bundle, DeployedModel)
    assert (bundle.d_max, bundle.v_min) == (29, -30.0) == (bundle.config["value"].config.d_max, -30.0)
    assert (bundle.latent_dim, bundle.code_dim, bundle.history_len, bundle.image_size) == (128, 64, 4, 64)


def test_the_shipped_bundles_old_keys_are_read_into_the_world():
    # its config.toml has navigation.success_radius_m = 1.0 and a [collect.behaviour] table
    config = load_config(load_plugins(), files=[PACKAGED / "garden-bundle" / "config.toml"])
    world = config["world"].config
    assert world.goal_radius == 1.0 and world.behaviour.speed_range == (0.6, 1.3)
    assert "success_radius_m" not in config.to_dict()["navigation"] and "behaviour" not in config.to_dict()["collect"]


def test_a_moved_key_sets_its_new_place_and_two_different_values_are_refused():
    pm = load_plugins()
    config = load_config(pm, overrides=["navigation.success_radius_m=2.5", "collect.behaviour.lookahead_m=3.0"])
    assert config["world"].config.goal_radius == 2.5 and config["world"].config.behaviour.lookahead_m == 3.0
    assert load_config(pm, overrides=["navigation.success_radius_m=2.5", "world.goal_radius=2.5"])
    with pytest.raises(ConfigError, match="now world.goal_radius"):
        load_config(pm, overrides=["navigation.success_radius_m=2.5", "world.goal_radius=1.0"])
    # a world without a goal radius (the real robot) has nothing to read it into
    assert "goal_radius" not in load_config(pm, overrides=["navigation.success_radius_m=2.5"],
                                            selections={"world": "scout-real"}).to_dict()["world"]


@pytest.mark.parametrize("method, enabled, weight", [
    ("scale", True, 1.0), ("scale-norecovery", False, 1.0), ("scale-no-rnd", True, 0.0), ("ving", False, 1.0)])
def test_what_a_method_takes_away_is_set_in_the_one_setting_deployment_reads(method, enabled, weight):
    config = load_config(load_plugins(), selections={"method": method})
    assert (config.core.recovery.enabled, config.core.recovery.weight_novelty) == (enabled, weight)
    # and it stays away: an explicit "on" does not bring back what the method has not
    again = load_config(load_plugins(), overrides=["recovery.enabled=true", "recovery.weight_novelty=1.0"],
                        selections={"method": method})
    assert (again.core.recovery.enabled, again.core.recovery.weight_novelty) == (enabled, weight)


def test_world_settings_declare_what_the_core_reads_before_building_a_world():
    pm = load_plugins()
    garden = load_config(pm)["world"].config
    robot = load_config(pm, selections={"world": "scout-real"})["world"].config
    assert isinstance(garden, SimulatedWorldSettings) and (garden.world_seed, garden.scale) == (0, 1.0)
    assert isinstance(robot, WorldSettings) and not isinstance(robot, SimulatedWorldSettings)


def test_an_evaluation_refuses_the_real_robot_in_one_line(tmp_path, capsys):
    from scaleframe.cli import main

    code = main(["eval", "--methods", "scale", "--scenarios", "scout-real", "--out", str(tmp_path / "e"),
                 "--bundle", str(PACKAGED / "garden-bundle"), "--map", str(PACKAGED / "garden-map.h5")])
    err = capsys.readouterr().err.strip().splitlines()
    assert code == 2 and len(err) == 1 and "'scout-real' is not simulated" in err[0], err
