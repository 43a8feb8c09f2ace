"""A kind of component is one declaration (scaleframe.kinds): a third-party package that declares a
new kind, with its protocol and a component of it that trains itself in a stage of its own, gets
the kind's config section and flag, its stage in `scaleframe train`, its weights in the bundle,
and its component back from `load_bundle`, with no edit anywhere in scaleframe."""

from __future__ import annotations

import json

import numpy as np
import pytest
from data_fixtures import make_trajectory, write_lit_dataset
from plugin_fixtures import installed_plugin

from scaleframe.bundle import load_bundle, required_files
from scaleframe.cli import main
from scaleframe.config import load_config
from scaleframe.errors import ConfigError, PluginError
from scaleframe.kinds import ComponentKind, declared, get_kind, kind_names, stage_owners, stages, withdraw_kind
from scaleframe.plugins import load_plugins

# What a stranger writes: the kind's protocol and declaration, and one component of it that trains
# itself in stage 6 (a stage no built-in kind has) and keeps what it learnt as a buffer.
WHITE_BALANCE = '''
from typing import Protocol

import numpy as np
import torch
from pydantic import Field
from torch import nn

from scaleframe import Component, ComponentKind, declare_kind, hookimpl
from scaleframe.components import ComponentConfig


class WhiteBalance(Protocol):
    def balanced(self, rgb: np.ndarray) -> np.ndarray: ...


declare_kind(ComponentKind("balance", "scaleframe_white_balance:WhiteBalance", default="grey-world",
                           writes=(6,), owns=(6,), optional=True, description="colour correction"))


class GreyWorldConfig(ComponentConfig):
    grey: float = Field(128.0, gt=0, le=255)


class GreyWorld(nn.Module):
    def __init__(self, config):
        super().__init__()
        self.config = config
        self.register_buffer("mean", torch.full((3,), 128.0))

    def balanced(self, rgb):
        gain = self.config.grey / self.mean.numpy()
        return np.clip(rgb * gain, 0, 255).astype(np.uint8)

    def train_stage(self, stage, run):
        if stage != 6:
            return None
        self.mean.copy_(torch.from_numpy(run.train_data.rgb).float().mean((0, 1, 2)))
        return {"stage6_mean": float(self.mean.mean())}


class Forgetful(nn.Module):
    def __init__(self, config):
        super().__init__()


@hookimpl
def scaleframe_components():
    return [Component("balance", "grey-world", GreyWorldConfig, GreyWorld, "grey-world white balance"),
            Component("balance", "forgetful", GreyWorldConfig, Forgetful, "lacks balanced()")]
'''

TINY = ["--quiet", "--preset", "quick", "--set", "encoder.image_size=16", "--set", "train.stage1_steps=5",
        "--set", "train.stage2_steps=10", "--set", "novelty.steps=5", "--set", "train.novelty_frames=0",
        "--set", "train.tensorboard=false", "--set", "train.reconstructions=0",
        "--set", "train.diagnostic_anchors=20", "--set", "value.hidden=32",
        "--set", "controller.steps=5", "--set", "place.steps=5"]


@pytest.fixture
def plugin(tmp_path, monkeypatch):
    with installed_plugin(tmp_path, monkeypatch, "scaleframe-white-balance", "white-balance",
                          "scaleframe_white_balance", WHITE_BALANCE):
        yield
    withdraw_kind("balance")


@pytest.fixture
def dataset_folder(tmp_path):
    return write_lit_dataset(tmp_path / "data", size=16)


def test_a_kind_declared_by_a_plugin_trains_in_its_own_stage_and_comes_back_from_the_bundle(
        plugin, dataset_folder, tmp_path):
    pm = load_plugins()  # importing the plugin declares the kind
    assert "balance" in kind_names() and 6 in stages() and stage_owners(6) == ("balance",)
    config = load_config(pm)
    assert config["balance"].name == "grey-world"  # the kind's default component
    assert config.to_dict()["balance"] == {"name": "grey-world", "grey": 128.0}
    assert load_config(pm, overrides=["balance.grey=100"])["balance"].config.grey == 100.0

    out = tmp_path / "bundle"
    assert main(["train", "--dataset", str(dataset_folder), "--out", str(out), *TINY]) == 0
    metrics = json.loads((out / "metrics.json").read_text())
    assert json.loads((out / "state.json").read_text())["completed"] == [1, 2, 3, 4, 5, 6]
    data_mean = float(np.mean([make_trajectory(i, 30, size=16).rgb.mean() for i in range(5)]))
    assert metrics["stage6_mean"] == pytest.approx(data_mean, abs=20.0)  # trained on the training split
    assert (out / "balance.safetensors").is_file()

    bundle = load_bundle(out, pm=pm)
    balance = bundle.components["balance"]
    assert float(balance.mean.mean()) == pytest.approx(metrics["stage6_mean"], abs=1e-4)  # its weights
    frame = np.full((16, 16, 3), 90, np.uint8)
    assert balance.balanced(frame).shape == frame.shape  # and it is called


def test_a_component_that_lacks_its_kinds_protocol_is_refused_in_one_line(plugin):
    pm = load_plugins()
    config = load_config(pm, overrides=["balance.name=forgetful"])
    with pytest.raises(PluginError, match=r"balance 'forgetful' \(plugin white-balance\) lacks balanced "
                                          r"\(scaleframe_white_balance.WhiteBalance\)"):
        config.build("balance")


def test_declaring_a_kind_is_checked():
    with pytest.raises(ValueError, match="declared twice"):
        with declared(ComponentKind("encoder")):
            pass
    with pytest.raises(ValueError, match="owns stages"):
        ComponentKind("odometer", writes=(6,), owns=(7,))
    with pytest.raises(ValueError, match="identifier"):
        ComponentKind("two words")
    with declared(ComponentKind("map", writes=(6,))):  # a core section's name
        with pytest.raises(ConfigError, match="component kind 'map' has the name of a core section"):
            load_config(load_plugins())
    assert get_kind("map") is None


def test_the_built_in_kinds_are_the_ones_bundles_and_training_know():
    assert kind_names() == ("method", "world", "encoder", "value", "affordance", "novelty", "planner",
                            "controller", "place")
    assert stages() == (1, 2, 3, 4, 5)
    assert stage_owners(2) == ("value", "encoder")  # stage 2 is the value function's first
    assert required_files() == ["config.toml", "dataset.json", "encoder.safetensors", "value.safetensors",
                                "affordance.safetensors", "novelty.safetensors"]
