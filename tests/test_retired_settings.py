"""Settings issue #41 retired: a config or bundle written before loads while each holds its old
default, and any other value is refused in one line that names what replaced it."""

from __future__ import annotations

import pytest

from scaleframe.config import load_config
from scaleframe.errors import ConfigError
from scaleframe.navigation.config import MapConfig, NavigationConfig
from scaleframe.plugins import load_plugins


@pytest.fixture(scope="module")
def pm():
    return load_plugins()


def test_every_retired_key_loads_at_its_old_default(pm):
    from scaleframe_plugins.place.contrastive import ContrastivePlaceConfig

    from scaleframe.training.config import TrainConfig

    olds = [f"navigation.{key}={'off' if old is None else old}"
            for key, (old, _) in NavigationConfig.retired_fields.items()]
    olds += [f"map.{key}={old}" for key, (old, _) in MapConfig.retired_fields.items() if old is not None]
    olds += [f"place.{key}={old}" for key, (old, _) in ContrastivePlaceConfig.retired_fields.items()]
    olds += [f"train.{key}={str(old).lower()}" for key, (old, _) in TrainConfig.retired_fields.items()]
    cfg = load_config(pm, selections={"method": "scale"}, overrides=olds)
    assert cfg.core.navigation == load_config(pm, selections={"method": "scale"}).core.navigation
    for key in NavigationConfig.retired_fields:
        assert key not in cfg.core.navigation.model_dump()
    assert "branch_training" not in cfg.components["place"].config.model_dump()


@pytest.mark.parametrize("override, says", [
    ("navigation.held_prior_m=5", "navigation.held_prior_m is no longer a setting: localization alone places"),
    ("navigation.lost_novelty_quantile=0.8", "navigation.lost_novelty_quantile is no longer a setting: lost by the "
                                             "ground ahead"),
    ("navigation.particles=1000", "navigation.particles is no longer a setting: the place belief holds 500 poses"),
    ("navigation.keep_route_m=6", "navigation.keep_route_m is no longer a setting: within 3 m"),
    ("navigation.belief_stay=0.2", "navigation.belief_stay is no longer a setting: V's node belief stays at a "
                                   "node with chance 0.8"),
    ("navigation.belief_temperature=10", "navigation.belief_temperature is no longer a setting"),
    ("navigation.belief_support=1024", "navigation.belief_support is no longer a setting"),
    ("navigation.particle_node_m=10", "navigation.particle_node_m is no longer a setting: a pose votes for the "
                                      "node within 3 m"),
    ("navigation.particle_similarity_m=0", "navigation.particle_similarity_m is no longer a setting"),
    ("map.match_by=place", "map.match_by is no longer a setting: V verifies every match"),
    ("map.propose_by=latent", "map.propose_by is no longer a setting: the place recognizer proposes"),
    ("map.candidates=96", "map.candidates is no longer a setting: each node proposes its 48 most similar"),
    ("map.sequence_sides=both", "map.sequence_sides is no longer a setting: one side's sequence verifies"),
    ("place.branch_training=together", "place.branch_training is no longer a setting: several branches always "
                                       "learn apart"),
    ("place.local_px=15", "place.local_px is no longer a setting: the local normalization reads a 7 x 7 window"),
    ("train.negatives_same_condition=false", "train.negatives_same_condition is no longer a setting"),
])
def test_a_retired_key_at_another_value_is_refused_in_one_line_naming_its_replacement(pm, override, says):
    with pytest.raises(ConfigError) as err:
        load_config(pm, selections={"method": "scale"}, overrides=[override])
    assert says in str(err.value) and "\n" not in str(err.value)


def test_the_retired_belief_likelihood_latent_is_refused():
    with pytest.raises(ValueError):
        NavigationConfig(belief_likelihood="latent")


def test_the_shipped_bundles_map_and_navigation_sections_load_with_their_retired_keys():
    import tomllib
    from pathlib import Path

    import scaleframe

    shipped = tomllib.loads((Path(scaleframe.__file__).parent / "assets/garden-bundle/config.toml").read_text())
    for model, name in ((MapConfig, "map"), (NavigationConfig, "navigation")):
        section = shipped[name]
        held = set(model.retired_fields) & set(section)
        assert held  # the header holds retired keys, each at its old default ...
        assert model.model_validate(section) == model.model_validate({k: v for k, v in section.items()
                                                                      if k not in held})  # ... read as such
