"""The actor-critic's torch modules [docs/specification.md §9], free of Stable-Baselines3.

Both the SB3 model (:mod:`xt28_policy.model`) and the exported actor
(:mod:`xt28_policy.export`) are built from these, so the parameter names match.

    obs (n, 634) --> heightmap obs[:, 34:] as (n, 1, 30, 20) --> conv 16 3x3 --> ReLU
                     --> conv 32 3x3 --> ReLU --> flatten --> FC 64 --> ReLU --+
                 --> obs[:, :34] (--> ObservationScaler) ------------------------+--> features (n, 98)
    features --> FC 128 --> FC 128 --> linear 14   (actor: action mean)
    features --> FC 128 --> FC 128 --> linear 1    (critic: value)
"""

from __future__ import annotations

import contextlib

import torch
from torch import nn

from xt28_msgs_py.layout import HEIGHTMAP_SHAPE
from xt28_msgs_py.observation import N_PROPRIOCEPTIVE, OBS_SIZE

ACTIVATIONS: dict[str, type[nn.Module]] = {"tanh": nn.Tanh, "relu": nn.ReLU}


class ObservationScaler(nn.Module):
    """The 34 proprioceptive observations standardised by running statistics (``PPOConfig.normalise_observations``,
    our deviation): ``clip((x - mean) / sqrt(var + 1e-8), -10, 10)``, as SB3's ``VecNormalize`` scales
    observations, but inside the network, so that the exported actor carries its statistics and takes the raw
    observations.  The height map is left as it is (one scale for every cell keeps the CNN's view of shapes).

    The statistics are buffers (mean, var, count; float64 in the network and the run's state, float32 in an
    export, which is what the float32 forward uses in either case), the identity until the first
    :meth:`update` (count 0).  The trainer updates them between rollouts only
    (:class:`xt28_policy.callbacks.ObservationScalerCallback`), so that a rollout and the update on it see one scaling.
    """

    EPSILON = 1e-8
    CLIP = 10.0

    def __init__(self, size: int = N_PROPRIOCEPTIVE):
        super().__init__()
        self.register_buffer("mean", torch.zeros(size, dtype=torch.float64))
        self.register_buffer("var", torch.ones(size, dtype=torch.float64))
        self.register_buffer("count", torch.zeros((), dtype=torch.float64))

    def forward(self, x: torch.Tensor) -> torch.Tensor:
        scaled = (x - self.mean.to(x.dtype)) / torch.sqrt(self.var.to(x.dtype) + self.EPSILON)
        return torch.clamp(scaled, -self.CLIP, self.CLIP)

    @torch.no_grad()
    def update(self, batch) -> None:
        """Take in ``batch`` (n, size) observations: the statistics of all seen so far (Chan et al.'s merge of
        the batch's mean and variance into the running ones)."""
        b = torch.as_tensor(batch, dtype=torch.float64).reshape(-1, self.mean.numel())
        n = float(b.shape[0])
        if n == 0:
            return
        b_mean, b_var = b.mean(dim=0), b.var(dim=0, unbiased=False)
        count = float(self.count)
        if count == 0.0:
            mean, var = b_mean, b_var
        else:
            total = count + n
            delta = b_mean - self.mean
            mean = self.mean + delta * (n / total)
            var = (self.var * count + b_var * n + delta * delta * (count * n / total)) / total
        self.mean.copy_(mean)
        self.var.copy_(var)
        self.count.fill_(count + n)


class HeightmapFeatures(nn.Module):
    """(n, 634) observations -> (n, cnn_features + 34) features: CNN over the height map, concatenated (with
    ``normalise_observations`` the 34 through an :class:`ObservationScaler`, ``scaler``)."""

    def __init__(self, cnn_channels: tuple[int, int] = (16, 32), kernel: int = 3, cnn_features: int = 64,
                 normalise_observations: bool = False):
        super().__init__()
        c1, c2 = cnn_channels
        rows, cols = HEIGHTMAP_SHAPE
        self.cnn = nn.Sequential(
            nn.Conv2d(1, c1, kernel), nn.ReLU(), nn.Conv2d(c1, c2, kernel), nn.ReLU(), nn.Flatten(),
        )
        flat = c2 * (rows - 2 * (kernel - 1)) * (cols - 2 * (kernel - 1))
        self.fc = nn.Sequential(nn.Linear(flat, cnn_features), nn.ReLU())
        self.features_dim = cnn_features + N_PROPRIOCEPTIVE
        self.scaler = ObservationScaler() if normalise_observations else None

    def forward(self, obs: torch.Tensor) -> torch.Tensor:
        hm = obs[:, N_PROPRIOCEPTIVE:OBS_SIZE].reshape(-1, 1, *HEIGHTMAP_SHAPE)
        own = obs[:, :N_PROPRIOCEPTIVE]
        return torch.cat((self.fc(self.cnn(hm)), own if self.scaler is None else self.scaler(own)), dim=1)


def mlp(in_dim: int, layers: tuple[int, ...], activation: str) -> nn.Sequential:
    """Linear + activation per hidden width, as SB3's ``MlpExtractor`` builds it (same parameter names)."""
    mods: list[nn.Module] = []
    for width in layers:
        mods += [nn.Linear(in_dim, width), ACTIVATIONS[activation]()]
        in_dim = width
    return nn.Sequential(*mods)


class ActorCritic(nn.Module):
    """The deterministic actor (mean of the Gaussian, clipped to [-1, 1]) and the critic.

    Parameter names follow SB3's ``ActorCriticPolicy``: ``features_extractor.net.*``,
    ``mlp_extractor.policy_net.*``, ``mlp_extractor.value_net.*``, ``action_net.*``, ``value_net.*``.
    """

    def __init__(self, n_actions: int, cnn_channels: tuple[int, int], cnn_kernel: int, cnn_features: int,
                 pi_layers: tuple[int, ...], vf_layers: tuple[int, ...], head_activation: str,
                 normalise_observations: bool = False):
        super().__init__()
        self.features_extractor = nn.Module()
        self.features_extractor.net = HeightmapFeatures(tuple(cnn_channels), cnn_kernel, cnn_features,
                                                        normalise_observations)
        dim = self.features_extractor.net.features_dim
        self.mlp_extractor = nn.Module()
        self.mlp_extractor.policy_net = mlp(dim, tuple(pi_layers), head_activation)
        self.mlp_extractor.value_net = mlp(dim, tuple(vf_layers), head_activation)
        self.action_net = nn.Linear(pi_layers[-1] if pi_layers else dim, n_actions)
        self.value_net = nn.Linear(vf_layers[-1] if vf_layers else dim, 1)

    def forward(self, obs: torch.Tensor) -> torch.Tensor:
        """(n, 634) -> (n, 14) actions in [-1, 1]."""
        mean = self.action_net(self.mlp_extractor.policy_net(self.features_extractor.net(obs)))
        return torch.clamp(mean, -1.0, 1.0)

    def value(self, obs: torch.Tensor) -> torch.Tensor:
        """(n, 634) -> (n,) the critic's estimate of the discounted return."""
        return self.value_net(self.mlp_extractor.value_net(self.features_extractor.net(obs)))[:, 0]


@contextlib.contextmanager
def torch_state_kept():
    """Within it, work a worker process would do may run in this process: torch's global random generator and
    thread count are as before afterwards (a clone built from the generator, ``set_num_threads(1)``)."""
    threads = torch.get_num_threads()
    try:
        with torch.random.fork_rng():
            yield
    finally:
        torch.set_num_threads(threads)
