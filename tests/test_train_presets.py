"""Presets are TOML files applied per component: one preset serves every method, under the user's own settings."""

from __future__ import annotations

import pytest

from scaleframe.commands.train_cmd import preset_items
from scaleframe.config import load_config
from scaleframe.errors import ConfigError
from scaleframe.evaluation.pipeline import plan_assets
from scaleframe.plugins import load_plugins
from scaleframe.training.config import preset_names, read_preset

TABLE1 = ("scale", "scale-norecovery", "revind", "ving")


@pytest.fixture(scope="module")
def pm():
    return load_plugins()


def test_quick_gives_scale_the_settings_it_always_had(pm):
    config = load_config(pm, overrides=preset_items("quick"))
    train = config.core.train
    assert (train.stage1_steps, train.stage2_steps, train.batch_size, train.checkpoint_every, train.log_every,
            train.diagnostic_anchors, train.novelty_frames) == (150, 1500, 32, 100, 10, 60, 30)
    enc = config["encoder"].config
    assert (enc.channels, enc.residual_blocks, enc.codebook_size, enc.dead_code_restart_every) == ((16, 32), 1, 64, 50)
    assert config["value"].config.hidden == 64
    assert (config["affordance"].config.hidden, config["affordance"].config.gru_hidden) == (64, 64)
    nov = config["novelty"].config
    assert (nov.hidden, nov.steps, nov.batch_size) == (64, 200, 64)
    assert "preset" not in config.to_dict()  # the bundle's config.toml holds the values, not the name


def test_quick_applies_to_each_methods_own_components(pm):
    revind = load_config(pm, overrides=preset_items("quick"), selections={"method": "revind"})
    assert revind["encoder"].name == "conv" and revind["encoder"].config.channels == (16, 32)
    assert revind["value"].config.hidden == 64 and revind["value"].config.n_step == 1  # the method's override kept
    ving = load_config(pm, overrides=preset_items("quick"), selections={"method": "ving"})
    assert ving["value"].name == "ving" and ving["value"].config.hidden == 64
    assert ving["encoder"].config.codebook_size == 64


def test_the_users_own_settings_win_over_the_preset(pm, tmp_path):
    file = tmp_path / "mine.toml"
    file.write_text("[train]\nstage2_steps = 40\n\n[encoder]\ncodebook_size = 32\n")
    config = load_config(pm, files=[file], overrides=[*preset_items("quick"), "train.batch_size=8"])
    assert (config.core.train.stage2_steps, config.core.train.batch_size) == (40, 8)
    assert config.core.train.stage1_steps == 150 and config["encoder"].config.codebook_size == 32


@pytest.mark.parametrize("method", TABLE1)
def test_eval_train_preset_quick_plans_every_table1_method(pm, method, tmp_path):
    # as `scaleframe eval --train-preset quick` does: one item list, for every method
    steps = plan_assets(pm, method, "garden", [], tmp_path, preset_items("quick"))
    assert any(step.what == "train" and "150 + 1500 updates" in step.detail for step in steps)


def test_every_section_of_a_shipped_preset_names_an_installed_component_and_its_fields(pm):
    for name in preset_names():
        for kind, sections in read_preset(name).items():
            if kind not in ("encoder", "value", "affordance", "novelty", "planner", "world", "method"):
                continue
            for component, fields in sections.items():
                model = pm.get(kind, component).component.config
                assert set(fields) <= set(model.model_fields), f"{name}: [{kind}.{component}]"
                load_config(pm, overrides=[f"preset={name}"], selections={kind: component})


def test_an_unknown_preset_is_one_line_listing_the_presets(pm):
    with pytest.raises(ConfigError, match=r"^config field preset = 'quik': no such preset; presets: quick$"):
        load_config(pm, overrides=["preset=quik"])
