"""The exported deterministic actor (and critic): weights + JSON metadata, loaded without SB3 or the trainer.

Files: ``<name>.pt``, a ``state_dict`` of :class:`xt28_policy.networks.ActorCritic`
saved with ``torch.save`` (loaded with ``weights_only=True``: no arbitrary objects
are unpickled), and ``<name>.json`` beside it::

    {"format": "xt28-actor", "format_version": 1, "layout_version": 1, "obs_size": 634,
     "action_size": 14, "action_low": -1.0, "action_high": 1.0, "action_order": [...],
     "network": {...}, "lesson": 1, "num_timesteps": ..., "train_wall_s": ...,
     "hyperparameters": {...}, "evaluation": {...}, "weights": "policy.pt", "weights_sha256": "..."}

Actions are the Gaussian's mean, clipped to [-1, 1]; the env maps them to the
joints (articulation x 30 deg, pistons over their stroke, wheel torques x 20 kN m).
"""

from __future__ import annotations

import hashlib
import json
import os
from pathlib import Path

import numpy as np
import torch

from xt28_policy.errors import ExportError, LayoutVersionError, require
from xt28_policy.networks import ActorCritic
from xt28_sim import constants as C
from xt28_sim.observation import LAYOUT_VERSION, N_PROPRIOCEPTIVE, OBS_SIZE

FORMAT = "xt28-actor"
FORMAT_VERSION = 1
_PREFIXES = ("features_extractor.net.", "mlp_extractor.", "action_net.", "value_net.")
NETWORK_KEYS = ("cnn_channels", "cnn_kernel", "cnn_features", "pi_layers", "vf_layers", "head_activation")


def actor_state_dict(policy_state: dict[str, torch.Tensor]) -> dict[str, torch.Tensor]:
    """The entries of an SB3 ``ActorCriticPolicy.state_dict()`` that :class:`ActorCritic` holds (no log_std)."""
    return {k: v.detach().clone().float() for k, v in policy_state.items() if k.startswith(_PREFIXES)}


def _sha256(path: Path) -> str:
    return hashlib.sha256(path.read_bytes()).hexdigest()


def _replace_atomically(path: Path, write) -> None:
    tmp = path.with_name(f".{path.name}.tmp{os.getpid()}")
    write(tmp)
    os.replace(tmp, path)


def save_exported(path: Path | str, policy_state: dict[str, torch.Tensor], network: dict, metadata: dict) -> Path:
    """Write ``path`` (.pt weights) and its ``.json`` metadata; returns the .pt path.

    Args:
        policy_state: SB3 ``model.policy.state_dict()`` (or an :class:`ActorCritic` one).
        network: the :data:`NETWORK_KEYS` of the :class:`PPOConfig` it was built from.
        metadata: lesson, num_timesteps, train_wall_s, hyperparameters, evaluation...
    """
    path = Path(path).with_suffix(".pt")
    path.parent.mkdir(parents=True, exist_ok=True)
    missing = [k for k in NETWORK_KEYS if k not in network]
    require(not missing, ExportError, f"network description lacks {missing}; expected keys {list(NETWORK_KEYS)}")
    state = actor_state_dict(policy_state)
    _replace_atomically(path, lambda p: torch.save(state, p))
    meta = dict(
        format=FORMAT, format_version=FORMAT_VERSION, layout_version=LAYOUT_VERSION, obs_size=OBS_SIZE,
        n_proprioceptive=N_PROPRIOCEPTIVE, action_size=C.N_ACTIONS, action_low=-1.0, action_high=1.0,
        action_order=list(C.ACTUATED_JOINTS),
        action_scaling="articulation x 30 deg; pistons -1 retracted .. 1 extended; wheel torque x 20 kN m",
        network={k: (list(v) if isinstance(v, tuple) else v) for k, v in network.items() if k in NETWORK_KEYS},
        **metadata, weights=path.name, weights_sha256=_sha256(path),
    )
    _replace_atomically(path.with_suffix(".json"), lambda p: p.write_text(json.dumps(meta, indent=1) + "\n"))
    return path


class ExportedActor:
    """The deterministic actor of an exported file: ``actor(obs) -> action``, ``actor.value(obs) -> value``.

    ``obs``: (634,) or (n, 634) float observations (layout ``xt28_sim.observation``).
    Returns (14,) or (n, 14) float32 actions in [-1, 1]; ``value`` returns a float or (n,) float32.
    """

    def __init__(self, module: ActorCritic, metadata: dict, source: Path):
        self.module = module.eval()
        self.metadata = metadata
        self.source = source
        self.name = f"ppo {source.name} (lesson {metadata.get('lesson')}, {metadata.get('num_timesteps')} steps)"

    def _tensor(self, obs: np.ndarray) -> tuple[torch.Tensor, bool]:
        a = np.asarray(obs, dtype=np.float32)
        single = a.ndim == 1
        require(a.ndim in (1, 2) and a.shape[-1] == OBS_SIZE, ExportError,
                f"observation must have shape ({OBS_SIZE},) or (n, {OBS_SIZE}), got {a.shape}")
        return torch.from_numpy(a.reshape(-1, OBS_SIZE)), single

    def __call__(self, obs: np.ndarray) -> np.ndarray:
        x, single = self._tensor(obs)
        with torch.no_grad():
            act = self.module(x).numpy().astype(np.float32)
        return act[0] if single else act

    def value(self, obs: np.ndarray) -> np.ndarray | float:
        """The critic's estimate of the discounted return from ``obs`` (reward units)."""
        x, single = self._tensor(obs)
        with torch.no_grad():
            v = self.module.value(x).numpy().astype(np.float32)
        return float(v[0]) if single else v


def load_exported(path: Path | str) -> ExportedActor:
    """Load an exported actor from its ``.pt`` or ``.json`` path (the other file must lie beside it).

    Raises:
        ExportError: a file is missing, malformed, or the weights do not fit the metadata.
        LayoutVersionError: the actor was trained on another observation layout version.
    """
    path = Path(path)
    meta_path, weights_path = path.with_suffix(".json"), path.with_suffix(".pt")
    for p in (meta_path, weights_path):
        require(p.is_file(), ExportError,
                f"exported actor file '{p}' not found; expected <name>.pt with <name>.json beside it")
    try:
        meta = json.loads(meta_path.read_text())
    except json.JSONDecodeError as e:
        raise ExportError(f"exported actor metadata '{meta_path}' is not valid JSON: {e}") from e
    require(isinstance(meta, dict) and meta.get("format") == FORMAT, ExportError,
            f"'{meta_path}' is not an exported Xt28 actor: expected \"format\": \"{FORMAT}\"")
    found = meta.get("layout_version")
    require(found == LAYOUT_VERSION, LayoutVersionError,
            f"exported actor '{meta_path}' was trained on observation layout version {found!r}, "
            f"this xt28_sim expects version {LAYOUT_VERSION}; retrain or export for layout {LAYOUT_VERSION}")
    require(meta.get("obs_size") == OBS_SIZE and meta.get("action_size") == C.N_ACTIONS, ExportError,
            f"'{meta_path}': obs/action size {meta.get('obs_size')}/{meta.get('action_size')}, "
            f"expected {OBS_SIZE}/{C.N_ACTIONS}")
    net = meta.get("network", {})
    missing = [k for k in NETWORK_KEYS if k not in net]
    require(not missing, ExportError, f"'{meta_path}': network description lacks {missing}")
    module = ActorCritic(C.N_ACTIONS, tuple(net["cnn_channels"]), net["cnn_kernel"], net["cnn_features"],
                         tuple(net["pi_layers"]), tuple(net["vf_layers"]), net["head_activation"])
    try:
        state = torch.load(weights_path, map_location="cpu", weights_only=True)
        module.load_state_dict(state)
    except Exception as e:  # torch raises RuntimeError / UnpicklingError / EOFError for bad files
        raise ExportError(f"weights '{weights_path}' do not load into the network of '{meta_path}': {e}") from e
    return ExportedActor(module, meta, weights_path)
