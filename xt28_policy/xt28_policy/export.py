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
An actor trained as a residual (``"residual": "classical"``, ``RunConfig.residual``)
adds that mean to the classical controller's action and clips the sum; with
``"residual_channels"`` (``RunConfig.residual_channels``) only on those action groups;
``"classical_config"`` (the :class:`~xt28_policy.classical.ClassicalConfig` fields, written by training and by
a publish that evaluates again) is the controller it runs on, so that a change of the controller's defaults
leaves a published policy as it was; an export without it runs on today's defaults.
An actor trained with speed commands (``"wheel_actions": "speed"``, ``RunConfig.wheel_actions``) turns its wheel
actions into torque actions by :func:`xt28_policy.wheel_speed.torque_actions`; absent or ``"torque"``: the
paper's torques.

Loading checks everything a file from elsewhere could get wrong, each failure one
:class:`ExportError` naming the file and the field: sizes (metadata at most 1 MiB
of UTF-8 JSON nested at most 16 levels, weights at most 256 MiB), the network
description's types and ranges, the weights' SHA-256 against ``weights_sha256``,
that they fit the network, and that every weight is finite.
"""

from __future__ import annotations

import hashlib
import io
import json
from pathlib import Path

import numpy as np
import torch

from xt28_msgs_py.observation import LAYOUT_VERSION, N_PROPRIOCEPTIVE, OBS_SIZE
from xt28_policy.actor import CLASSICAL  # (the metadata's "residual": the actor a residual is added to)
from xt28_policy.errors import ExportError, LayoutVersionError, require
from xt28_policy.networks import ActorCritic
from xt28_policy.wheel_speed import WHEEL_ACTIONS, torque_actions
from xt28_sim import constants
from xt28_sim.files import write_atomically

FORMAT = "xt28-actor"
FORMAT_VERSION = 1
MAX_METADATA_BYTES = 1 << 20
MAX_WEIGHTS_BYTES = 256 << 20
MAX_JSON_DEPTH = 16
_PREFIXES = ("features_extractor.net.", "mlp_extractor.", "action_net.", "value_net.")
NETWORK_KEYS = ("cnn_channels", "cnn_kernel", "cnn_features", "pi_layers", "vf_layers", "head_activation",
                "normalise_observations")
#: network keys an export written before them may lack, and what they meant there
NETWORK_DEFAULTS = {"normalise_observations": False}


def actor_state_dict(policy_state: dict[str, torch.Tensor]) -> dict[str, torch.Tensor]:
    """The entries of an SB3 ``ActorCriticPolicy.state_dict()`` that :class:`ActorCritic` holds (no log_std)."""
    return {k: v.detach().clone().float() for k, v in policy_state.items() if k.startswith(_PREFIXES)}


def _sha256(path: Path) -> str:
    return hashlib.sha256(path.read_bytes()).hexdigest()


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
    write_atomically(path, lambda f: torch.save(state, f))
    meta = dict(
        format=FORMAT, format_version=FORMAT_VERSION, layout_version=LAYOUT_VERSION, obs_size=OBS_SIZE,
        n_proprioceptive=N_PROPRIOCEPTIVE, action_size=constants.N_ACTIONS, action_low=-1.0, action_high=1.0,
        action_order=list(constants.ACTUATED_JOINTS),
        action_scaling="articulation x 30 deg; pistons -1 retracted .. 1 extended; wheel torque x 20 kN m",
        network={k: (list(v) if isinstance(v, tuple) else v) for k, v in network.items() if k in NETWORK_KEYS},
        **metadata, weights=path.name, weights_sha256=_sha256(path),
    )
    write_atomically(path.with_suffix(".json"), lambda f: f.write(json.dumps(meta, indent=1) + "\n"), binary=False)
    return path


class ExportedActor:
    """The deterministic actor of an exported file: ``actor(obs) -> action``, ``actor.value(obs) -> value``.

    ``obs``: (634,) or (n, 634) float observations (layout ``xt28_msgs_py.observation``).
    Returns (14,) or (n, 14) float32 actions in [-1, 1]; ``value`` returns a float or (n,) float32.
    """

    def __init__(self, module: ActorCritic, metadata: dict, source: Path, classical_config=None):
        self.module = module.eval()
        self.metadata = metadata
        self.source = source
        self.name = f"ppo {source.name} (lesson {metadata.get('lesson')}, {metadata.get('num_timesteps')} steps)"
        #: the classical controller the network's action is added to (a residual actor), else None
        self.base = None
        #: the action groups the network corrects (a residual actor; metadata "residual_channels", all if absent)
        self.channels: tuple[str, ...] = ()
        #: what the network's action corrects: the controller's "actions" or its "setpoints" (metadata residual_on)
        self.on = ""
        #: what the network's wheel actions mean: "torque" or "speed" (metadata "wheel_actions", torque if absent)
        self.wheel_actions = metadata.get("wheel_actions") or "torque"
        if self.wheel_actions == "speed":
            self.name += " (wheel speed commands)"
        if metadata.get("residual") == CLASSICAL:
            from xt28_policy.classical import RESIDUAL_CHANNELS, ClassicalConfig, ClassicalController

            # the controller it was published on (metadata "classical_config", parsed by load_exported), else
            # today's defaults
            self.base = ClassicalController(classical_config or ClassicalConfig())
            self.channels = tuple(metadata.get("residual_channels") or RESIDUAL_CHANNELS)
            self.on = metadata.get("residual_on") or "actions"
            self.name += " + classical" + ("" if set(self.channels) == set(RESIDUAL_CHANNELS) else
                                           f" ({', '.join(self.channels)} corrected)")
            self.name += "" if self.on == "actions" else f" ({self.on})"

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
        if self.base is not None:
            act = self.base.corrected(x.numpy(), act, self.channels, self.on)
        if self.wheel_actions == "speed":
            act = torque_actions(x.numpy(), act)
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
    for p, limit in ((meta_path, MAX_METADATA_BYTES), (weights_path, MAX_WEIGHTS_BYTES)):
        require(p.is_file(), ExportError,
                f"exported actor file '{p}' not found; expected <name>.pt with <name>.json beside it")
        size = p.stat().st_size
        require(0 < size <= limit, ExportError, f"exported actor file '{p}' has {size} bytes, expected 1..{limit}")
    meta = _read_metadata(meta_path)
    found = meta.get("layout_version")
    require(found == LAYOUT_VERSION, LayoutVersionError,
            f"exported actor '{meta_path}' was trained on observation layout version {found!r}, "
            f"this stack (xt28_msgs_py.observation) expects version {LAYOUT_VERSION}; retrain or export for layout "
            f"{LAYOUT_VERSION}")
    require(meta.get("obs_size") == OBS_SIZE and meta.get("action_size") == constants.N_ACTIONS, ExportError,
            f"'{meta_path}': obs/action size {meta.get('obs_size')}/{meta.get('action_size')}, "
            f"expected {OBS_SIZE}/{constants.N_ACTIONS}")
    net = _network(meta_path, meta.get("network"))
    residual = meta.get("residual")
    require(residual in (None, CLASSICAL), ExportError,
            f"'{meta_path}': field 'residual' must be null or \"{CLASSICAL}\", got {residual!r:.80}")
    on = meta.get("residual_on")
    if on is not None:
        from xt28_policy.classical import RESIDUAL_TARGETS

        require(residual == CLASSICAL and on in RESIDUAL_TARGETS, ExportError,
                f"'{meta_path}': field 'residual_on' must be one of {list(RESIDUAL_TARGETS)} (with \"residual\": "
                f"\"{CLASSICAL}\"), got {on!r:.80}")
    for key in ("residual_channels", "residual_channels_trained"):
        channels = meta.get(key)
        if channels is not None:
            from xt28_policy.classical import RESIDUAL_CHANNELS, is_channel_selection

            require(residual == CLASSICAL and isinstance(channels, list) and is_channel_selection(channels),
                    ExportError,
                    f"'{meta_path}': field '{key}' must be a list of distinct names of {list(RESIDUAL_CHANNELS)} "
                    f"(with \"residual\": \"{CLASSICAL}\"), got {channels!r:.80}")
    wheel_actions = meta.get("wheel_actions")
    require(wheel_actions in (None, *WHEEL_ACTIONS) and not (wheel_actions == "speed" and residual), ExportError,
            f"'{meta_path}': field 'wheel_actions' must be null or one of {list(WHEEL_ACTIONS)} (\"speed\" not "
            f"with \"residual\"), got {wheel_actions!r:.80}")
    classical_config = None
    if meta.get("classical_config") is not None:
        from xt28_policy.classical import config_from_dict

        require(residual == CLASSICAL, ExportError,
                f"'{meta_path}': field 'classical_config' belongs to a residual actor (\"residual\": \"{CLASSICAL}\")")
        try:
            classical_config = config_from_dict(meta["classical_config"], f"'{meta_path}': field 'classical_config'")
        except ValueError as e:
            raise ExportError(str(e)) from None
    raw = weights_path.read_bytes()  # read once: hashed, then loaded from these bytes
    digest = hashlib.sha256(raw).hexdigest()
    require(meta.get("weights_sha256") == digest, ExportError,
            f"'{weights_path}': SHA-256 {digest[:16]}... does not match field 'weights_sha256' of '{meta_path}' "
            f"({str(meta.get('weights_sha256'))[:16]}...): the weights were changed, truncated or belong to "
            f"another export")
    module = ActorCritic(constants.N_ACTIONS, tuple(net["cnn_channels"]), net["cnn_kernel"], net["cnn_features"],
                         tuple(net["pi_layers"]), tuple(net["vf_layers"]), net["head_activation"],
                         net["normalise_observations"])
    try:
        state = torch.load(io.BytesIO(raw), map_location="cpu", weights_only=True)
        module.load_state_dict(state)
    except Exception as e:  # torch raises RuntimeError / UnpicklingError / EOFError for bad files
        raise ExportError(f"weights '{weights_path}' do not load into the network of '{meta_path}': "
                          f"{str(e).splitlines()[0][:300] if str(e) else type(e).__name__}") from None
    bad = [k for k, v in module.state_dict().items() if not torch.isfinite(v).all()]
    require(not bad, ExportError, f"weights '{weights_path}': tensor '{bad[0] if bad else ''}' holds NaN or inf "
                                  f"({len(bad)} tensors non-finite)")
    scaler = module.features_extractor.net.scaler
    require(scaler is None or (bool((scaler.var >= 0).all()) and float(scaler.count) >= 0), ExportError,
            f"weights '{weights_path}': the observation scaler's variances and count must be >= 0")
    return ExportedActor(module, meta, weights_path, classical_config)


def _read_metadata(meta_path: Path) -> dict:
    """The metadata JSON object of an export (UTF-8, at most MAX_JSON_DEPTH levels)."""
    raw = meta_path.read_bytes()
    try:
        text = raw.decode("utf-8")
    except UnicodeDecodeError as e:
        raise ExportError(f"exported actor metadata '{meta_path}' is not UTF-8 text (byte {e.start})") from None
    depth = deepest = 0
    in_string = escaped = False
    for ch in text:  # nesting depth before parsing: json's recursion would fail at ~1000 levels with a traceback
        if in_string:
            escaped, in_string = (False, True) if escaped else (ch == "\\", ch != '"')
        elif ch == '"':
            in_string = True
        elif ch in "[{":
            depth += 1
            deepest = max(deepest, depth)
        elif ch in "]}":
            depth -= 1
    require(deepest <= MAX_JSON_DEPTH, ExportError,
            f"exported actor metadata '{meta_path}' is nested {deepest} levels deep, at most {MAX_JSON_DEPTH}")
    try:
        meta = json.loads(text)
    except json.JSONDecodeError as e:
        raise ExportError(f"exported actor metadata '{meta_path}' is not valid JSON: {e}") from None
    require(isinstance(meta, dict) and meta.get("format") == FORMAT, ExportError,
            f"'{meta_path}' is not an exported Xt28 actor: expected \"format\": \"{FORMAT}\"")
    return meta


def _network(meta_path: Path, net) -> dict:
    """The metadata's network description, each field checked (type and range) before a network is built."""
    require(isinstance(net, dict), ExportError, f"'{meta_path}': field 'network' must be an object, got {net!r:.80}")
    missing = [k for k in NETWORK_KEYS if k not in net and k not in NETWORK_DEFAULTS]
    require(not missing, ExportError, f"'{meta_path}': network description lacks {missing}")
    net = {**NETWORK_DEFAULTS, **net}

    def positive_ints(key: str, n: tuple[int, int]) -> None:
        v = net[key]
        ok = isinstance(v, list) and n[0] <= len(v) <= n[1] and all(
            isinstance(x, int) and not isinstance(x, bool) and 0 < x <= 4096 for x in v)
        require(ok, ExportError, f"'{meta_path}': field 'network.{key}' must be a list of {n[0]}-{n[1]} ints in "
                                 f"1..4096, got {v!r:.80}")

    positive_ints("cnn_channels", (2, 2))
    positive_ints("pi_layers", (1, 8))
    positive_ints("vf_layers", (1, 8))
    for key, top in (("cnn_kernel", 9), ("cnn_features", 4096)):
        v = net[key]
        require(isinstance(v, int) and not isinstance(v, bool) and 0 < v <= top, ExportError,
                f"'{meta_path}': field 'network.{key}' must be an int in 1..{top}, got {v!r:.80}")
    act = net["head_activation"]
    require(act in ("tanh", "relu"), ExportError,
            f"'{meta_path}': field 'network.head_activation' must be 'tanh' or 'relu', got {act!r:.80}")
    scaled = net["normalise_observations"]
    require(isinstance(scaled, bool), ExportError,
            f"'{meta_path}': field 'network.normalise_observations' must be true or false, got {scaled!r:.80}")
    return net
