"""The plugin manager: entry points, tolerant loading, duplicates, switches."""

from __future__ import annotations

import warnings

import pytest
from plugin_fixtures import KNN_EXAMPLE, activate, deactivate, make_distribution

from scaleframe.errors import PluginError
from scaleframe.interfaces import NoveltyEstimator
from scaleframe.plugins import AUTOLOAD_ENV, EXPLICIT_ENV, PluginLoadWarning, load_plugins

BROKEN = """
raise ImportError("libfoo.so: cannot open shared object file")
"""

DUPLICATE_KNN = """
from scaleframe import Component, hookimpl
from scaleframe.components import ComponentConfig

class Cfg(ComponentConfig):
    pass

@hookimpl
def scaleframe_components():
    return [Component("novelty", "knn", Cfg, lambda c: None, "a second knn")]
"""

TYPO_HOOK = """
from scaleframe import hookimpl

@hookimpl
def scaleframe_componentz():
    return []
"""


@pytest.fixture
def site(tmp_path, monkeypatch):
    monkeypatch.delenv(AUTOLOAD_ENV, raising=False)
    monkeypatch.delenv(EXPLICIT_ENV, raising=False)
    make_distribution(tmp_path, "scaleframe-knn-novelty", {"knn-novelty": "scaleframe_knn_novelty"})
    entries = activate(tmp_path, KNN_EXAMPLE)
    yield tmp_path
    deactivate(entries, ("scaleframe_knn_novelty", "broken_plugin", "dup_knn", "typo_hook"))


def test_third_party_entry_point_is_discovered(site):
    pm = load_plugins()
    info = pm.get("novelty", "knn")
    assert info.plugin == "knn-novelty"
    assert info.module == "scaleframe_knn_novelty"
    assert isinstance(info.build(), NoveltyEstimator)


def test_plugin_failing_on_import_warns_and_others_still_load(site):
    make_distribution(site, "broken-dist", {"broken": "broken_plugin"}, {"broken_plugin": BROKEN})
    with pytest.warns(PluginLoadWarning, match=r"'broken'.*ImportError: libfoo\.so"):
        pm = load_plugins()
    assert "broken" in pm.failed
    assert pm.get("novelty", "knn").plugin == "knn-novelty"


def test_same_kind_and_name_twice_names_both_providers(site):
    make_distribution(site, "dup-dist", {"dup-knn": "dup_knn"}, {"dup_knn": DUPLICATE_KNN})
    pm = load_plugins()
    with pytest.raises(PluginError) as err:
        pm.components()
    message = str(err.value)
    assert "novelty 'knn'" in message
    assert "'knn-novelty' (scaleframe_knn_novelty)" in message
    assert "'dup-knn' (dup_knn)" in message
    assert "--disable-plugin" in message


def test_disable_plugin_removes_one_provider(site):
    make_distribution(site, "dup-dist", {"dup-knn": "dup_knn"}, {"dup_knn": DUPLICATE_KNN})
    pm = load_plugins(disabled=["dup-knn"])
    assert pm.get("novelty", "knn").plugin == "knn-novelty"
    assert "dup-knn" not in pm.plugin_names()


def test_autoload_switch_keeps_third_party_plugins_out(site, monkeypatch):
    monkeypatch.setenv(AUTOLOAD_ENV, "1")
    pm = load_plugins()
    assert "knn" not in pm.names("novelty")
    monkeypatch.setenv(EXPLICIT_ENV, "knn-novelty")
    assert "knn" in load_plugins().names("novelty")


def test_unknown_hook_is_rejected_by_check_pending(site):
    make_distribution(site, "typo-dist", {"typo": "typo_hook"}, {"typo_hook": TYPO_HOOK})
    with pytest.raises(PluginError, match="'typo'.*unknown hook"):
        load_plugins()


def test_builtin_components_load_without_warnings(monkeypatch):
    monkeypatch.setenv(AUTOLOAD_ENV, "1")
    with warnings.catch_warnings():
        warnings.simplefilter("error", PluginLoadWarning)
        pm = load_plugins()
    assert pm.failed == {}
    for info in pm.components():
        assert info.module.startswith("scaleframe"), info


def test_unknown_component_lists_the_available_ones(site):
    pm = load_plugins()
    with pytest.raises(PluginError, match="no novelty named 'knm'; available: .*knn"):
        pm.get("novelty", "knm")
