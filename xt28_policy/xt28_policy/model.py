"""The SB3 side of the actor-critic: the shared features extractor and PPO built from :class:`PPOConfig`."""

from __future__ import annotations

import warnings

import gymnasium as gym
import torch
from stable_baselines3 import PPO
from stable_baselines3.common.policies import ActorCriticPolicy
from stable_baselines3.common.torch_layers import BaseFeaturesExtractor
from stable_baselines3.common.vec_env import VecEnv

from xt28_policy.config import PPOConfig
from xt28_policy.networks import ACTIVATIONS, HeightmapFeatures


class Xt28FeaturesExtractor(BaseFeaturesExtractor):
    """SB3 wrapper of :class:`HeightmapFeatures`, shared by actor and critic: (n, 634) -> (n, 98) float32.

    With ``update_bfloat16`` the CNN runs under CPU bfloat16 autocast while the module
    is in training mode (SB3's PPO update only); its output is cast back to float32.
    """

    def __init__(self, observation_space: gym.spaces.Box, cnn_channels: tuple[int, int] = (16, 32),
                 cnn_kernel: int = 3, cnn_features: int = 64, update_bfloat16: bool = False,
                 normalise_observations: bool = False):
        net = HeightmapFeatures(tuple(cnn_channels), cnn_kernel, cnn_features, normalise_observations)
        super().__init__(observation_space, net.features_dim)
        self.net = net
        self.update_bfloat16 = update_bfloat16

    def forward(self, observations: torch.Tensor) -> torch.Tensor:
        if self.update_bfloat16 and self.training:
            with torch.autocast("cpu", dtype=torch.bfloat16):
                return self.net(observations).float()
        return self.net(observations)


class Xt28Policy(ActorCriticPolicy):
    """SB3's actor-critic (what ``"MlpPolicy"`` names) that carries gSDE's exploration noise over a resume.

    With ``use_sde`` SB3 draws the exploration weights at the start of every rollout, before the callbacks run,
    so the run's state (saved at a rollout boundary by a callback) is taken after the draw: a resumed session
    would draw them again and explore otherwise.  :meth:`noise` gives the weights in use, for the saved state;
    :meth:`carry_noise` has the next draw put them back instead (without touching the random generator), as the
    uninterrupted run had them.
    """

    _carried: dict | None = None

    def noise(self) -> dict | None:
        """The exploration weights in use (detached copies; None without gSDE)."""
        dist = self.action_dist
        if not self.use_sde or getattr(dist, "exploration_matrices", None) is None:
            return None
        return dict(mat=dist.exploration_mat.detach().clone(), matrices=dist.exploration_matrices.detach().clone())

    def carry_noise(self, noise: dict | None) -> None:
        """Use ``noise`` (what :meth:`noise` gave) at the next draw instead of drawing."""
        self._carried = noise

    def reset_noise(self, n_envs: int = 1) -> None:
        carried, self._carried = self._carried, None
        if carried is not None and carried["matrices"].shape[0] == n_envs:  # (another env count: a fresh draw)
            self.action_dist.exploration_mat = carried["mat"]
            self.action_dist.exploration_matrices = carried["matrices"]
            return
        super().reset_noise(n_envs)


def policy_kwargs(cfg: PPOConfig) -> dict:
    """``policy_kwargs`` of SB3's ``ActorCriticPolicy`` for the paper's network."""
    return dict(
        features_extractor_class=Xt28FeaturesExtractor,
        features_extractor_kwargs=dict(cnn_channels=tuple(cfg.cnn_channels), cnn_kernel=cfg.cnn_kernel,
                                       cnn_features=cfg.cnn_features,
                                       update_bfloat16=cfg.update_dtype == "bfloat16",
                                       normalise_observations=cfg.normalise_observations),
        share_features_extractor=True,
        net_arch=dict(pi=list(cfg.pi_layers), vf=list(cfg.vf_layers)),
        activation_fn=ACTIVATIONS[cfg.head_activation],
        log_std_init=cfg.log_std_init,
        ortho_init=cfg.ortho_init,
    )


def make_ppo(env: VecEnv, cfg: PPOConfig, lesson: int = 1, seed: int | None = 0, tensorboard_log: str | None = None,
             verbose: int = 0) -> PPO:
    """A fresh PPO with the paper's hyperparameters and the lesson's step size.

    Quiet (``verbose`` 0, no ``tensorboard_log``) it logs nowhere: SB3's own default would create an empty
    ``SB3-<date>`` folder in the temp directory at every ``learn``.  ``xt28-train`` sets its run's logger.
    SB3's warning of a rollout that is no multiple of the minibatch is left out: :func:`minibatch_note` says
    it in one line (``xt28-train`` prints it).
    """
    with warnings.catch_warnings():
        warnings.filterwarnings("ignore", message="You have specified a mini-batch size", category=UserWarning)
        model = PPO(
            Xt28Policy, env, learning_rate=cfg.learning_rate(lesson), n_steps=cfg.n_steps,
            batch_size=cfg.batch_size, n_epochs=cfg.n_epochs, gamma=cfg.gamma, gae_lambda=cfg.gae_lambda,
            clip_range=cfg.clip_range, clip_range_vf=cfg.clip_range_vf, vf_coef=cfg.vf_coef, ent_coef=cfg.ent_coef,
            max_grad_norm=cfg.max_grad_norm, target_kl=cfg.target_kl, use_sde=cfg.use_sde,
            sde_sample_freq=cfg.sde_sample_freq, policy_kwargs=policy_kwargs(cfg), seed=seed,
            tensorboard_log=tensorboard_log, verbose=verbose, device="cpu",
        )
    if tensorboard_log is None and verbose == 0:
        from stable_baselines3.common.logger import Logger

        model.set_logger(Logger(folder=None, output_formats=[]))
    return model


def minibatch_note(cfg: PPOConfig, n_envs: int) -> str | None:
    """A line on the truncated minibatch where ``n_envs`` x ``n_steps`` is no multiple of ``batch_size`` (None
    where it is, as with the paper's 10 envs: 12 800 = 16 x 800)."""
    rollout = n_envs * cfg.n_steps
    rest = rollout % cfg.batch_size
    if rest == 0:
        return None
    return (f"{n_envs} envs x {cfg.n_steps} steps = {rollout} per rollout is no multiple of the minibatch "
            f"{cfg.batch_size}: each epoch ends on a minibatch of {rest}")



def set_learning_rate(model: PPO, lr: float) -> None:
    """Give a loaded model a lesson's constant step size (SB3 applies it to Adam at each update)."""
    from stable_baselines3.common.utils import ConstantSchedule

    model.learning_rate = lr
    model.lr_schedule = ConstantSchedule(lr)
    for group in model.policy.optimizer.param_groups:
        group["lr"] = lr


def set_update_dtype(model: PPO, update_dtype: str) -> None:
    """Switch the CNN's precision in PPO updates ("float32" or "bfloat16"), e.g. for a resumed model."""
    for extractor in {id(e): e for e in (model.policy.features_extractor, model.policy.pi_features_extractor,
                                          model.policy.vf_features_extractor)}.values():
        extractor.update_bfloat16 = update_dtype == "bfloat16"


def native_bfloat16() -> bool:
    """Whether this CPU computes bfloat16 natively (AVX-512 BF16 or AMX), as torch sees it.  Elsewhere torch
    emulates it: the CNN's update then runs slower than in float32, not faster (the measurements:
    ``docs/design_notes.md``, "What a PPO minibatch costs")."""
    probes = ("_is_avx512_bf16_supported", "_is_amx_tile_supported")  # (torch.cpu's own, private: absent -> no)
    return any(getattr(torch.cpu, name, lambda: False)() for name in probes)


def bfloat16_warning(update_dtype: str) -> str | None:
    """What to tell a user who asks for bfloat16 updates on a CPU without native bfloat16; None otherwise."""
    if update_dtype != "bfloat16" or native_bfloat16():
        return None
    capability = torch.backends.cpu.get_cpu_capability()
    return (f"update_dtype 'bfloat16' on a CPU without native bfloat16 (torch: {capability}, no AVX-512 BF16 or "
            "AMX): torch emulates it (on an AVX2-only CPU the CNN's forward and backward pass ran ~9x slower "
            "than in float32); "
            "pass --update-dtype float32 (a resumed run may change it)")


def zero_action_head(model: PPO) -> None:
    """Zero the action head's weights and bias: the Gaussian's mean is 0 for every observation (a residual run's
    start, where the env adds the policy's action to the classical controller's); the rest learns from there."""
    import torch

    with torch.no_grad():
        model.policy.action_net.weight.zero_()
        model.policy.action_net.bias.zero_()
