"""Training goes through the declared surface: a third-party encoder with its own stage 1, written
from scaleframe/hookspecs.py and scaleframe/interfaces.py alone, trains through `scaleframe train`
from an entry point and gives a bundle that loads, encodes and maps; one that lacks what the
default stage 2 needs is refused in one line naming it."""

from __future__ import annotations

import ast
import json
from pathlib import Path

import pytest
import torch
from data_fixtures import write_lit_dataset
from plugin_fixtures import REPO, installed_plugin

from scaleframe.bundle import load_bundle
from scaleframe.cli import main
from scaleframe.data import OfflineDataset
from scaleframe.navigation.config import MapConfig
from scaleframe.navigation.topological_map import build_map
from scaleframe.plugins import load_plugins

# What a stranger writes: a Component from the hook's docstring, TrainsItself for stage 1 and
# CodeCachingEncoder for the default stage 2 (scaleframe.interfaces), stage_loop for the updates.
POOLED_ENCODER = '''
import torch
import torch.nn.functional as F
from pydantic import Field
from torch import nn

from scaleframe import Component, hookimpl
from scaleframe.components import ComponentConfig
from scaleframe.training.loop import stage_loop


class PooledConfig(ComponentConfig):
    image_size: int = Field(8, ge=2)
    pool: int = Field(2, ge=1, description="average-pooling window")
    width: int = Field(16, ge=1, description="size of the frozen projection")
    latent_dim: int = Field(128, ge=2)
    pretrain_steps: int = Field(20, ge=0, description="stage-1 updates of the linear autoencoder")


class PooledEncoder(nn.Module):
    """Pooled pixels -> a linear projection (pretrained in stage 1 as an autoencoder, frozen
    after) -> a head with LayerNorm (fine-tuned by Q in the default stage 2)."""

    def __init__(self, config):
        super().__init__()
        self.config = config
        self.image_size, self.latent_dim = config.image_size, config.latent_dim
        cells = 3 * (config.image_size // config.pool) ** 2
        self.down = nn.Linear(cells, config.width)
        self.up = nn.Linear(config.width, cells)  # the stage-1 decoder
        self.head = nn.Sequential(nn.Linear(config.width, config.latent_dim), nn.LayerNorm(config.latent_dim))

    def pooled(self, rgb):
        x = torch.as_tensor(rgb).permute(0, 3, 1, 2).float() / 127.5 - 1.0
        return F.avg_pool2d(x, self.config.pool).flatten(1)

    @torch.no_grad()
    def codes(self, rgb):
        return self.down(self.pooled(rgb))

    def latent_from_codes(self, codes):
        return self.head(codes)

    def encode(self, rgb):
        return self.latent_from_codes(self.codes(rgb))

    def finetune_parameters(self):
        return list(self.head.parameters())

    def train_stage(self, stage, run):
        if stage != 1:
            return None  # stages 2 and 3: the defaults
        frames, gen = torch.from_numpy(run.train_data.rgb), run.generator(1)

        def loss(step):
            pick = torch.randint(0, len(frames), (run.train.batch_size,), generator=gen)
            x = self.pooled(frames[pick])
            error = (self.up(self.down(x)) - x).pow(2).mean()
            return error, {"recon": error.item()}

        params = [*self.down.parameters(), *self.up.parameters()]
        return stage_loop(run, 1, self.config.pretrain_steps, {"encoder": self}, params, loss, gen)


class BareEncoder(nn.Module):
    """Only the Encoder protocol: nothing the default stage 2 could fine-tune."""

    def __init__(self, config):
        super().__init__()
        self.image_size, self.latent_dim = config.image_size, config.latent_dim
        self.proj = nn.Linear(3 * config.image_size ** 2, config.latent_dim)

    def encode(self, rgb):
        return self.proj(torch.as_tensor(rgb).float().flatten(1) / 255.0)


@hookimpl
def scaleframe_components():
    return [Component("encoder", "pooled", PooledConfig, PooledEncoder, "pooled pixels, pretrained projection"),
            Component("encoder", "bare", PooledConfig, BareEncoder, "encode() only")]
'''

TINY = ["--quiet", "--preset", "quick", "--set", "train.stage2_steps=30", "--set", "novelty.steps=20",
        "--set", "train.novelty_frames=0", "--set", "train.tensorboard=false", "--set", "train.reconstructions=0",
        "--set", "train.diagnostic_anchors=20", "--set", "value.hidden=32"]


@pytest.fixture
def plugin(tmp_path, monkeypatch):
    with installed_plugin(tmp_path, monkeypatch, "scaleframe-pooled-encoder", "pooled-encoder",
                          "scaleframe_pooled_encoder", POOLED_ENCODER):
        yield


@pytest.fixture
def dataset_folder(tmp_path) -> Path:
    return write_lit_dataset(tmp_path / "data")


def test_a_third_party_encoder_with_its_own_stage_trains_into_a_bundle_that_encodes_and_maps(
        plugin, dataset_folder, tmp_path, capsys):
    out = tmp_path / "bundle"
    assert main(["train", "--dataset", str(dataset_folder), "--out", str(out), "--encoder", "pooled", *TINY]) == 0
    metrics = json.loads((out / "metrics.json").read_text())
    assert metrics["timings"]["stage1"]["steps"] == 20  # its own stage 1 ran, through stage_loop
    assert "stage1_recon" in metrics and "stage2_q" in metrics and "stage2_aff_pred" in metrics
    assert "value_spearman" in metrics["diagnostics"]

    bundle = load_bundle(out, pm=load_plugins())
    assert bundle.infos["encoder"].plugin == "pooled-encoder"
    dataset = OfflineDataset.open(dataset_folder)
    z = bundle.encode(dataset.rgb[:6])
    assert z.shape == (6, 128) and z.dtype == torch.float32
    tmap = build_map(dataset, bundle, MapConfig())
    assert tmap.num_nodes >= 5 and tmap.latents.shape[1] == 128


def test_an_encoder_without_what_the_default_stage_2_needs_is_refused_in_one_line(
        plugin, dataset_folder, tmp_path, capsys):
    out = tmp_path / "bundle"
    assert main(["train", "--dataset", str(dataset_folder), "--out", str(out), "--encoder", "bare", *TINY]) == 2
    err = capsys.readouterr().err.strip()
    assert "\n" not in err
    assert "encoder 'bare' (plugin pooled-encoder) cannot be trained by the default stage 2" in err
    assert "codes, latent_from_codes, finetune_parameters" in err and "CodeCachingEncoder" in err


def test_the_training_core_imports_no_plugin_at_module_level():
    for path in sorted((REPO / "scaleframe" / "training").glob("*.py")):
        for node in ast.parse(path.read_text()).body:
            names = [a.name for a in node.names] if isinstance(node, ast.Import) else \
                [node.module or ""] if isinstance(node, ast.ImportFrom) else []
            assert not any(n.startswith("scaleframe_plugins") for n in names), f"{path.name}: {names}"


def test_the_policy_takes_the_robot_limits_the_dataset_recorded():
    from types import SimpleNamespace

    from scaleframe.config import load_config
    from scaleframe.plugins import load_plugins
    from scaleframe.training.driver import use_robot_limits

    pm = load_plugins()
    for method in ("scale", "ving"):
        config = load_config(pm, selections={"method": method})
        use_robot_limits(config, SimpleNamespace(attrs={"v_max": 1.5, "w_max": 2.5235}))
        assert config["value"].config.action_limits == (1.5, 2.5235)
    # the pose controller's camera is the one the dataset was recorded with, and its limits the robot's
    config = load_config(pm, selections={"method": "scale"})
    assert config["controller"].config.camera_hfov_deg == 69.0
    use_robot_limits(config, SimpleNamespace(attrs={"camera_fov_deg": 87.0, "v_max": 1.5, "w_max": 2.5235}))
    assert config["controller"].config.camera_hfov_deg == 87.0
    assert config["controller"].config.action_limits == (1.5, 2.5235)
    use_robot_limits(config, SimpleNamespace(attrs={}))  # an in-memory dataset: the component's own
    assert config["controller"].config.camera_hfov_deg == 87.0
