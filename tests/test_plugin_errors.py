"""A broken third-party plugin is named in one line: factory, plan(), novelty(), encode(), config."""

from __future__ import annotations

import pytest
import torch
from plugin_fixtures import activate, deactivate, make_distribution

from scaleframe.boundary import ComponentError
from scaleframe.bundle import load_bundle
from scaleframe.cli import main
from scaleframe.config import load_config
from scaleframe.deployment import PACKAGED
from scaleframe.errors import PluginError
from scaleframe.navigation.config import RecoveryConfig
from scaleframe.navigation.recovery import Recovery
from scaleframe.plugins import AUTOLOAD_ENV, EXPLICIT_ENV, load_plugins

BROKEN_PARTS = """
import torch
from scaleframe import Component, hookimpl
from scaleframe.components import ComponentConfig
from scaleframe.interfaces import Plan


class Cfg(ComponentConfig):
    pass


def _fail(config):
    raise RuntimeError("CUDA driver not found")


class Raising:
    def __init__(self, config):
        pass

    def plan(self, cost, horizon, code_dim, generator, warm_start=None):
        a, b = (1, 2, 3)  # ValueError: too many values to unpack


class WrongShape(Raising):
    def plan(self, cost, horizon, code_dim, generator, warm_start=None):
        codes = torch.zeros(3)
        return Plan(codes, 0.0, torch.zeros(4, horizon, code_dim), torch.zeros(4))


class Tuple(Raising):
    def plan(self, cost, horizon, code_dim, generator, warm_start=None):
        return torch.zeros(horizon, code_dim), 0.0


class NaNNovelty:
    def __init__(self, config):
        pass

    def fit(self, latents, generator=None):
        return {}

    def state_dict(self):  # the NoveltyEstimator protocol's: nothing to keep
        return {}

    def load_state_dict(self, state):
        pass

    def novelty(self, z):
        out = torch.zeros(len(z))
        out[0] = float("nan")
        return out


class WrongEncoder:
    latent_dim = 4
    image_size = 8

    def __init__(self, config):
        pass

    def encode(self, rgb):
        return torch.zeros(len(rgb), 5)


@hookimpl
def scaleframe_components():
    return [
        Component("planner", "badfactory", Cfg, _fail, "a factory that raises"),
        Component("planner", "raising", Cfg, Raising, "plan() raises"),
        Component("planner", "wrongshape", Cfg, WrongShape, "plan() returns codes of the wrong shape"),
        Component("planner", "tuple", Cfg, Tuple, "plan() returns a tuple"),
        Component("novelty", "nanov", Cfg, NaNNovelty, "novelty() returns NaN"),
        Component("encoder", "wrongenc", Cfg, WrongEncoder, "encode() returns the wrong width"),
    ]
"""

NOT_PYDANTIC = """
from scaleframe import Component, hookimpl


@hookimpl
def scaleframe_components():
    return [Component("planner", "dictcfg", dict, lambda c: None, "a config that is not pydantic")]
"""

LABEL = "(plugin my-planners)"


@pytest.fixture
def site(tmp_path, monkeypatch):
    monkeypatch.delenv(AUTOLOAD_ENV, raising=False)
    monkeypatch.delenv(EXPLICIT_ENV, raising=False)
    make_distribution(tmp_path, "my-planners", {"my-planners": "broken_parts"}, {"broken_parts": BROKEN_PARTS})
    entries = activate(tmp_path)
    yield tmp_path
    deactivate(entries, ("broken_parts", "not_pydantic"))


@pytest.fixture(scope="module")
def bundle():
    return load_bundle(PACKAGED / "garden-bundle")


def _recovery(pm, bundle, planner: str) -> Recovery:
    config = load_config(pm, selections={"planner": planner})
    return Recovery(bundle, config.build("planner"), RecoveryConfig(), v_loc=-10.0,
                    planner_info=config["planner"].info)


def _lost(bundle):
    torch.manual_seed(0)
    z = torch.randn(bundle.latent_dim)
    return z, z.expand(bundle.history_len, -1).clone()


def test_a_factory_that_raises_is_named(site):
    pm = load_plugins()
    with pytest.raises(ComponentError, match=r"^planner 'badfactory' \(plugin my-planners\): its factory raised "
                                             r"RuntimeError: CUDA driver not found$"):
        load_config(pm, selections={"planner": "badfactory"}).build("planner")


@pytest.mark.parametrize("planner, message", [
    ("raising", r"plan\(\) raised ValueError: too many values to unpack"),
    ("wrongshape", r"plan\(\) returned codes of shape \(3,\), expected \[K=\d+, U=\d+\]"),
    ("tuple", r"plan\(\) returned tuple, expected scaleframe.interfaces.Plan"),
])
def test_a_planner_that_fails_or_returns_the_wrong_shape_is_named(site, bundle, planner, message):
    recovery = _recovery(load_plugins(), bundle, planner)
    with pytest.raises(ComponentError, match=rf"^planner '{planner}' \(plugin my-planners\): {message}"):
        recovery.step(*_lost(bundle), None)


def test_a_novelty_estimator_returning_nan_is_named_before_it_reaches_the_planner(site, bundle):
    pm = load_plugins()
    config = load_config(pm, selections={"novelty": "nanov"})
    original = (bundle.novelty_estimator, bundle.infos["novelty"])
    try:
        bundle.replace_novelty(config.build("novelty"), config["novelty"].info)
        recovery = _recovery(pm, bundle, "mppi")
        with pytest.raises(ComponentError, match=r"^novelty 'nanov' \(plugin my-planners\): novelty\(\) returned "
                                                 r"NaN in \d+ of \d+ values of novelty scores$"):
            recovery.step(*_lost(bundle), None)
    finally:
        bundle.replace_novelty(*original)


def test_an_encoder_returning_the_wrong_width_is_named(site, bundle):
    pm = load_plugins()
    config = load_config(pm, selections={"encoder": "wrongenc"})
    original = (bundle.encoder, bundle.infos["encoder"])
    try:
        bundle.encoder, bundle.infos["encoder"] = config.build("encoder"), config["encoder"].info
        with pytest.raises(ComponentError, match=r"^encoder 'wrongenc' \(plugin my-planners\): encode\(\) returned "
                                                 r"latents of shape \(2, 5\), expected \[B=2, D=4\]$"):
            bundle.encode(torch.zeros(2, 8, 8, 3, dtype=torch.uint8))
    finally:
        bundle.encoder, bundle.infos["encoder"] = original


def test_a_config_that_is_not_pydantic_names_the_plugin(site):
    make_distribution(site, "dict-config", {"dict-config": "not_pydantic"}, {"not_pydantic": NOT_PYDANTIC})
    with pytest.raises(PluginError, match=r"^plugin 'dict-config' \(not_pydantic\): scaleframe_components\(\) "
                                          r"raised ValueError: .*config must be a pydantic model.*--disable-plugin"):
        load_plugins().components()


def test_the_command_line_prints_one_line_and_exits_2_and_debug_adds_the_traceback(site, capsys):
    assert main(["run", "--planner", "badfactory", "--max-steps", "1", "--quiet"]) == 2
    err = capsys.readouterr().err.strip().splitlines()
    assert err == ["scaleframe: planner 'badfactory' (plugin my-planners): its factory raised RuntimeError: "
                   "CUDA driver not found"]
    assert main(["--debug", "run", "--planner", "badfactory", "--max-steps", "1", "--quiet"]) == 2
    err = capsys.readouterr().err
    assert "Traceback" in err and "def _fail" not in err and 'raise RuntimeError("CUDA driver not found")' in err
    assert err.strip().splitlines()[-1].startswith("scaleframe: planner 'badfactory' " + LABEL)
