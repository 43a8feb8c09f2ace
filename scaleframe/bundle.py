"""A trained model as one folder: weights (safetensors), resolved config, dataset fingerprint, metrics.

Layout::

    config.toml             the resolved configuration (Config.to_toml)
    dataset.json            dataset fingerprint, image size, training and held-out trajectory names
    encoder.safetensors     one weight file per component kind
    value.safetensors
    affordance.safetensors
    novelty.safetensors
    controller.safetensors  (stage 4; absent from a bundle trained before it: its controller is
                            added with ``scaleframe train --stage 4 --resume``)
    place.safetensors       (stage 5, the place recognizer; likewise added with ``--stage 5 --resume``)
    metrics.json            training losses, timings and the held-out diagnostics
    reconstructions.png     stage-1 reconstructions, for a person to look at
    manifest.json           sha256 of every file above: a changed or missing file is refused

Weights are read with safetensors only: no pickle is ever loaded from a bundle.
"""

from __future__ import annotations

import hashlib
import json
from pathlib import Path
from typing import Any

import numpy as np
import torch

from scaleframe.boundary import calling, check_tensor
from scaleframe.errors import ConfigError
from scaleframe.interfaces import ValueSettings
from scaleframe.kinds import optional_kinds, weighted_kinds

MANIFEST = "manifest.json"


def required_files() -> list[str]:
    """The files every bundle has: its config, its dataset's record and each required kind's weights."""
    optional = optional_kinds()
    return ["config.toml", "dataset.json", *(f for k, f in weighted_kinds().items() if k not in optional)]


class BundleError(ConfigError):
    """A bundle is missing a file, has been changed, or does not fit what was asked (exit code 2,
    like every other bad input)."""


def sha256(path: Path) -> str:
    h = hashlib.sha256()
    with open(path, "rb") as f:
        for chunk in iter(lambda: f.read(1 << 20), b""):
            h.update(chunk)
    return h.hexdigest()


def write_weights(path: Path, module: Any) -> None:
    from safetensors.torch import save

    state = {k: v.detach().clone().contiguous() for k, v in module.state_dict().items()}
    # written as any other file of the bundle (safetensors' save_file makes it 0600)
    Path(path).write_bytes(save(state))


def read_weights(path: Path) -> dict[str, torch.Tensor]:
    from safetensors.torch import load_file

    try:
        return load_file(str(path))
    except Exception as exc:  # noqa: BLE001 - any unreadable file is one line naming it
        raise BundleError(f"bundle file {path} cannot be read as safetensors ({exc}); retrain or "
                          "restore the bundle") from None


def write_manifest(folder: Path) -> None:
    """Hash every bundle file present (not checkpoints or logs) into manifest.json."""
    names = sorted(p.name for p in folder.iterdir() if p.is_file() and p.name != MANIFEST
                   and p.suffix in (".toml", ".json", ".safetensors", ".png"))
    manifest = {"files": {name: sha256(folder / name) for name in names}}
    (folder / MANIFEST).write_text(json.dumps(manifest, indent=2) + "\n")


def verify_manifest(folder: Path) -> None:
    """BundleError naming the first missing, unlisted or changed file."""
    manifest_path = folder / MANIFEST
    if not manifest_path.is_file():
        raise BundleError(f"bundle file {manifest_path} is missing: {folder} is not a complete bundle; "
                          "finish training with `scaleframe train --resume`")
    try:
        listed = json.loads(manifest_path.read_text())["files"]
    except (ValueError, KeyError, TypeError):
        raise BundleError(f"bundle file {manifest_path} is not a valid manifest") from None
    for name in required_files():
        if name not in listed:
            raise BundleError(f"bundle file {folder / name} is not in the manifest; the bundle is incomplete")
    for name, digest in listed.items():
        path = folder / name
        if not path.is_file():
            raise BundleError(f"bundle file {path} is missing")
        if sha256(path) != digest:
            raise BundleError(f"bundle file {path} has been changed since training (sha256 mismatch); "
                              "restore it or retrain")


class Bundle:
    """The trained components behind one small API, :class:`scaleframe.interfaces.DeployedModel`
    (all calls run without gradients, in eval mode)."""

    def __init__(self, config: Any, components: dict[str, Any], dataset_info: dict[str, Any] | None = None,
                 metrics: dict[str, Any] | None = None, path: Path | None = None) -> None:
        self.config = config
        #: every component by kind, those of kinds a plugin declared too
        self.components: dict[str, Any] = dict(components)
        self.encoder = components["encoder"]
        self.value_function = components["value"]
        self.affordance = components["affordance"]
        self.novelty_estimator = components["novelty"]
        #: the trained local controller, or None (a bundle trained before stage 4)
        self.controller = components.get("controller")
        #: the trained place recognizer, or None (a bundle trained before stage 5)
        self.place = components.get("place")
        # who provides each component, so that a failing call names the plugin (scaleframe.boundary)
        self.infos: dict[str, Any] = {k: config[k].info for k in components if k in config}
        self.dataset_info = dataset_info or {}
        self.metrics = metrics or {}
        self.path = path
        for c in components.values():
            if isinstance(c, torch.nn.Module):
                c.eval()

    @property
    def image_size(self) -> int:
        return int(self.encoder.image_size)

    @property
    def latent_dim(self) -> int:
        return int(self.encoder.latent_dim)

    @property
    def history_len(self) -> int:
        return int(self.affordance.history_len)

    @property
    def code_dim(self) -> int:
        return int(self.affordance.code_dim)

    @property
    def d_max(self) -> int:
        """The largest goal offset (steps) the value function was trained on, from its settings."""
        selection = self.config["value"]
        if not isinstance(selection.config, ValueSettings):
            where = f" of {self.path / 'config.toml'}" if self.path is not None else ""
            raise BundleError(f"the value component {selection.name!r}{where} has no d_max setting (the largest "
                              "goal offset it was trained on, in steps); deployment needs it to know V_min")
        return int(selection.config.d_max)

    @property
    def v_min(self) -> float:
        """V of a goal nowhere near: -(d_max + 1)."""
        return -(float(self.d_max) + 1.0)

    def replace_novelty(self, estimator: Any, info: Any) -> None:
        """Use another (fitted) novelty estimator; ``info`` is its ComponentInfo, named in errors."""
        self.novelty_estimator = estimator
        self.infos["novelty"] = info

    def _per_frame(self, rgb: np.ndarray | torch.Tensor, kind: str, call: str, what: str, dim: int,
                   fn: Any, batch_size: int) -> torch.Tensor:
        """``fn`` (the ``kind`` component's ``call``) over checked ``uint8 [B, S, S, 3]`` frames in
        batches, each result checked to be ``[batch, dim]``."""
        rgb = torch.as_tensor(np.asarray(rgb) if not isinstance(rgb, torch.Tensor) else rgb)
        if rgb.ndim != 4 or tuple(rgb.shape[1:]) != (self.image_size, self.image_size, 3) or \
                rgb.dtype != torch.uint8:
            raise BundleError(f"{call.rstrip('()')} expects uint8 [B, {self.image_size}, {self.image_size}, 3] RGB, "
                              f"got {rgb.dtype} {tuple(rgb.shape)}")
        info = self.infos.get(kind)
        out = []
        for i in range(0, len(rgb), batch_size):
            batch = rgb[i:i + batch_size]
            with calling(info, call):
                x = fn(batch)
            out.append(check_tensor(info, call, what, x, {"B": len(batch), "D": dim}))
        return torch.cat(out) if out else torch.zeros(0, dim)

    @torch.no_grad()
    def encode(self, rgb: np.ndarray | torch.Tensor, batch_size: int = 256) -> torch.Tensor:
        """``uint8 [B, H, W, 3]`` RGB -> ``float32 [B, D]``."""
        return self._per_frame(rgb, "encoder", "encode()", "latents", self.latent_dim, self.encoder.encode,
                               batch_size)

    @torch.no_grad()
    def describe(self, rgb: np.ndarray | torch.Tensor, batch_size: int = 1024) -> torch.Tensor:
        """Place descriptors: ``uint8 [B, H, W, 3]`` RGB -> ``float32 [B, D]``, rows of unit norm
        (:class:`scaleframe.interfaces.PlaceRecognizer`); the dot product is the similarity."""
        if self.place is None:
            where = f" {self.path}" if self.path is not None else ""
            raise BundleError(f"bundle{where} was trained before the place recognizer (stage 5); add it with "
                              f"`scaleframe train --dataset DATA --out{where or ' BUNDLE'} --stage 5 --resume`")
        return self._per_frame(rgb, "place", "describe()", "descriptors", int(self.place.descriptor_dim),
                               self.place.describe, batch_size)

    @torch.no_grad()
    def value(self, z: torch.Tensor, z_goal: torch.Tensor) -> torch.Tensor:
        """V(z_t, z_g) ``[B]``: about minus the number of steps from z to z_goal."""
        info = self.infos.get("value")
        with calling(info, "value()"):
            v = self.value_function.value(z, z_goal)
        return check_tensor(info, "value()", "values", v, {"B": len(z)})

    @torch.no_grad()
    def policy(self, z: torch.Tensor, z_goal: torch.Tensor, deterministic: bool = True) -> torch.Tensor:
        """pi(a | z_t, z_g): ``[B, 2]`` actions (v m/s, w rad/s)."""
        info = self.infos.get("value")
        with calling(info, "act()"):
            a = self.value_function.act(z, z_goal, deterministic=deterministic)
        return check_tensor(info, "act()", "actions", a, {"B": len(z), "2": 2})

    @torch.no_grad()
    def novelty(self, z: torch.Tensor) -> torch.Tensor:
        """``[B]``, larger for less familiar latents."""
        info = self.infos.get("novelty")
        with calling(info, "novelty()"):
            n = self.novelty_estimator.novelty(z)
        return check_tensor(info, "novelty()", "novelty scores", n, {"B": len(z)})

    @torch.no_grad()
    def imagine(self, history: torch.Tensor, u: torch.Tensor) -> torch.Tensor:
        info = self.infos.get("affordance")
        with calling(info, "imagine()"):
            z = self.affordance.imagine(history, u)
        return check_tensor(info, "imagine()", "subgoals", z, {"B": len(history), "D": self.latent_dim})

    @torch.no_grad()
    def rollout(self, history: torch.Tensor, codes: torch.Tensor) -> torch.Tensor:
        """``history [B, H, D]``, ``codes [B, K, U]`` -> imagined subgoals ``[B, K, D]``."""
        info = self.infos.get("affordance")
        with calling(info, "rollout()"):
            z = self.affordance.rollout(history, codes)
        return check_tensor(info, "rollout()", "subgoals", z,
                            {"B": codes.shape[0], "K": codes.shape[1], "D": self.latent_dim})

    def prior_log_prob(self, u: torch.Tensor) -> torch.Tensor:
        info = self.infos.get("affordance")
        with calling(info, "prior_log_prob()"):
            lp = self.affordance.prior_log_prob(u)
        dims = {f"d{i}": int(s) for i, s in enumerate(u.shape[:-1])}
        return check_tensor(info, "prior_log_prob()", "log-probabilities", lp, dims)


def load_bundle(path: str | Path, image_size: int | None = None, pm: Any = None) -> Bundle:
    """Open a bundle folder; BundleError (one line naming the file) when it is incomplete or changed.

    image_size: the frame size the caller will feed; a bundle trained on another size is refused.
    pm: the plugin manager whose components rebuild the networks (the process-wide one by default).
    """
    from scaleframe.config import load_config
    from scaleframe.plugins import get_plugin_manager

    folder = Path(path)
    if not folder.is_dir():
        raise BundleError(f"bundle {folder} does not exist; train one with `scaleframe train`")
    verify_manifest(folder)
    pm = pm or get_plugin_manager()
    try:
        config = load_config(pm, files=[folder / "config.toml"])
    except ConfigError as exc:
        raise BundleError(f"bundle file {folder / 'config.toml'}: {exc}") from None
    dataset_info = json.loads((folder / "dataset.json").read_text())
    metrics_path = folder / "metrics.json"
    metrics = json.loads(metrics_path.read_text()) if metrics_path.is_file() else {}
    components = {}
    torch.manual_seed(config.core.seed)  # initial weights are overwritten below; keep building quiet
    optional = optional_kinds()
    for kind, name in weighted_kinds().items():
        if kind in optional and not (folder / name).is_file():
            continue
        component = config.build(kind)
        try:
            component.load_state_dict(read_weights(folder / name))
        except RuntimeError as exc:
            raise BundleError(f"bundle file {folder / name} does not fit the {kind} of config.toml: "
                              f"{str(exc).splitlines()[0]}") from None
        components[kind] = component
    bundle = Bundle(config, components, dataset_info, metrics, folder)
    if image_size is not None and bundle.image_size != image_size:
        raise BundleError(f"bundle file {folder / 'config.toml'}: trained on {bundle.image_size}x"
                          f"{bundle.image_size} images, but {image_size}x{image_size} were asked; use a "
                          "bundle trained at that size or set the world's image_size to match")
    return bundle
