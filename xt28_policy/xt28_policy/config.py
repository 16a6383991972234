"""Hyperparameters of the paper [P IV-A, V; docs/specification.md §9] and the run schedule, as frozen dataclasses.

Our reading of "horizon 1280": SB3's ``n_steps`` is counted *per environment*, so
one rollout is ``n_steps * n_envs`` = 1280 x 10 = 12 800 control steps, cut into
minibatches of 800 (16 per epoch, 10 epochs).  With fewer environments (the CLI's
``--n-envs``) the horizon per environment stays 1280; SB3 then takes a last,
smaller minibatch when ``n_steps * n_envs`` is not a multiple of 800.
"""

from __future__ import annotations

import dataclasses
import math
from dataclasses import dataclass

from xt28_policy.classical import RESIDUAL_CHANNELS, RESIDUAL_TARGETS, is_channel_selection
from xt28_policy.config_cli import option
from xt28_policy.errors import PolicyConfigError, require
from xt28_policy.wheel_speed import WHEEL_ACTIONS
from xt28_policy.wheel_speed import require_mode as require_wheel_actions
from xt28_sim.reward import K_D_M, K_TAR_FRACTION, PAPER_TARGET_TOLERANCE, TARGET_DISTANCE_M, TARGET_HEADING_RAD

LESSONS = (1, 2, 3, 4)
#: the paper's target criterion as ``--train-target-tolerance`` takes it: (distance [m], heading [deg])
PAPER_TARGET_TOLERANCE_DEG = (TARGET_DISTANCE_M, round(math.degrees(TARGET_HEADING_RAD), 9))


@dataclass(frozen=True)
class PPOConfig:
    """PPO and network of docs/specification.md §9 (defaults = the paper).

    Attributes:
        n_envs: parallel environments, each on its own terrain and in its own process (the paper: 10); a changed
            number on resume starts fresh episodes.
        n_steps: horizon per environment per rollout [control steps] (SB3 ``n_steps``).
        batch_size: minibatch size [samples].
        n_epochs: passes over each rollout.
        gamma: discount factor per control step (1/12 s).
        gae_lambda: GAE lambda.
        clip_range: PPO clip of the policy ratio.
        clip_range_vf: clip of the value update around the old value (the paper clips both).
        vf_coef: value loss coefficient.
        ent_coef: entropy bonus coefficient.
        max_grad_norm: gradient norm clip (the paper is silent; SB3's default).
        target_kl: stop an update's epochs early once the approximate KL divergence to the rollout's policy
            exceeds 1.5 x this (SB3's ``target_kl``); None: always all epochs (the paper is silent; SB3's
            default; for a warm start see ``docs/design_notes.md``, "PPO").
        learning_rates: Adam step size per lesson 1..4.
        critic_warmup_steps: control steps at the start of a run's first lesson during which only the critic
            learns (the shared CNN and the actor are frozen): a warm-started actor is not moved by the
            advantages of a critic that does not know its returns yet.  0: off (the paper's: it starts at random).
        log_std_init: initial log sigma of the state-independent diagonal Gaussian (with ``use_sde``: of the
            exploration weights, so the action's sigma is about ``exp(log_std_init)`` times the norm of the actor's
            last hidden layer, ~4.3 for a fresh network: -2.5 gives ~0.36).
        use_sde: generalised state-dependent exploration (gSDE, Raffin et al. 2021; SB3's ``use_sde``): the
            action noise is a linear function of the actor's last hidden layer, with weights drawn anew every
            ``sde_sample_freq`` steps, so it is smooth in time instead of white (our deviation, off by default: the
            paper's Gaussian is state-independent).  The deterministic action, and so the exported actor, is the
            same network's mean either way (a run from a fresh network only: a warm start's sigma is
            state-independent).
        sde_sample_freq: with ``use_sde``, control steps between new exploration weights (-1: once per rollout,
            SB3's default).
        cnn_channels: filters of the two 3x3 convolutions over the (1, 30, 20) height map.
        cnn_kernel: convolution kernel size [cells].
        cnn_features: width of the FC layer after the convolutions (ReLU).
        pi_layers: hidden widths of the actor head (after concatenation with the 34 other values).
        vf_layers: hidden widths of the critic head.
        head_activation: activation of the head layers ("tanh", SB3's default, or "relu").
        ortho_init: SB3's orthogonal initialisation.
        normalise_returns: scale the rewards PPO learns from by a running estimate of the discounted return's
            standard deviation (SB3's ``VecNormalize(norm_obs=False, norm_reward=True)``; our deviation, off by
            default: the paper is silent).  The value targets then have unit scale; the observations, the
            exported actor and every reported return are unchanged.
        normalise_observations: standardise the 34 proprioceptive observations by running statistics of the
            training rollouts inside the network (:class:`xt28_policy.networks.ObservationScaler`, updated
            between rollouts; our deviation, off by default: the paper is silent); the exported actor carries
            the statistics and takes raw observations.  Not with ``--init classical`` (a clone of raw observations).
        update_dtype: precision of the height-map CNN during PPO updates: "float32" (the paper's) or
            "bfloat16" (CPU autocast of the convolutions and FC 64 only, ~3x faster on CPUs with AVX-512 BF16,
            ~9x slower where torch emulates it: :func:`xt28_policy.model.native_bfloat16`;
            the heads, log-probabilities, losses and weights stay float32; rollouts, evaluation and the
            exported actor always run in float32).
    """

    n_envs: int = option(10, resume=True)
    n_steps: int = 1280
    batch_size: int = 800
    n_epochs: int = 10
    gamma: float = 0.99
    gae_lambda: float = 0.95
    clip_range: float = 0.2
    clip_range_vf: float = 0.2
    vf_coef: float = 0.5
    ent_coef: float = 0.01
    max_grad_norm: float = 0.5
    target_kl: float | None = option(None, resume=True)
    learning_rates: tuple[float, float, float, float] = option((2.5e-4, 1e-4, 1e-4, 1e-5), resume=True)
    critic_warmup_steps: int = option(0, flag="--critic-warmup", resume=True)
    log_std_init: float = 0.0
    use_sde: bool = False
    sde_sample_freq: int = -1
    cnn_channels: tuple[int, int] = (16, 32)
    cnn_kernel: int = 3
    cnn_features: int = 64
    pi_layers: tuple[int, ...] = (128, 128)
    vf_layers: tuple[int, ...] = (128, 128)
    head_activation: str = option("tanh", choices=("tanh", "relu"))
    ortho_init: bool = True
    normalise_returns: bool = False
    normalise_observations: bool = False
    update_dtype: str = option("float32", choices=("float32", "bfloat16"), resume=True)

    def __post_init__(self):
        for name in ("n_envs", "n_steps", "batch_size", "n_epochs", "cnn_kernel", "cnn_features"):
            v = getattr(self, name)
            require(isinstance(v, int) and v > 0, PolicyConfigError, f"{name} must be a positive int, got {v!r}")
        require(len(self.learning_rates) == len(LESSONS) and all(lr > 0 for lr in self.learning_rates),
                PolicyConfigError, f"learning_rates must be 4 positive step sizes (lessons 1-4), "
                f"got {self.learning_rates!r}")
        require(isinstance(self.critic_warmup_steps, int) and self.critic_warmup_steps >= 0, PolicyConfigError,
                f"critic_warmup_steps must be an int >= 0, got {self.critic_warmup_steps!r}")
        for name in ("use_sde", "normalise_returns", "normalise_observations"):
            v = getattr(self, name)
            require(isinstance(v, bool), PolicyConfigError, f"{name} must be a bool, got {v!r}")
        f = self.sde_sample_freq
        require(isinstance(f, int) and not isinstance(f, bool) and (f == -1 or f > 0), PolicyConfigError,
                f"sde_sample_freq must be -1 (once per rollout) or a positive number of steps, got {f!r}")
        require(self.use_sde or f == -1, PolicyConfigError,
                f"sde_sample_freq {f} needs state-dependent exploration (--use-sde)")
        require(self.target_kl is None or self.target_kl > 0, PolicyConfigError,
                f"target_kl must be None or > 0, got {self.target_kl!r}")
        require(self.update_dtype in ("float32", "bfloat16"), PolicyConfigError,
                f"update_dtype must be 'float32' or 'bfloat16', got {self.update_dtype!r}")
        require(self.head_activation in ("tanh", "relu"), PolicyConfigError,
                f"head_activation must be 'tanh' or 'relu', got {self.head_activation!r}")

    def learning_rate(self, lesson: int) -> float:
        """Adam step size of a lesson (1-4)."""
        require(lesson in LESSONS, PolicyConfigError, f"lesson must be one of {LESSONS}, got {lesson!r}")
        return self.learning_rates[lesson - 1]

    def replace(self, **overrides) -> PPOConfig:
        """A copy with some fields changed (unknown names raise)."""
        return _replace(self, overrides)

    def to_dict(self) -> dict:
        return dataclasses.asdict(self)


@dataclass(frozen=True)
class RunConfig:
    """Schedule of a training run (evaluation, checkpoints, seeds).

    Attributes:
        steps_per_lesson: training budget of each lesson [control steps] (on resume: of the lessons not finished).
        eval_every_steps: deterministic evaluation period [control steps] (the paper: 25 k).
        eval_episodes: episodes per evaluation, seeds 0..n-1 (the paper: 20).
        eval_max_steps: evaluation episodes end after this many control steps (0: at the lesson's own limit,
            400-500; a smaller one for a quick trial or test run, whose success then counts only targets
            reached that soon).
        eval_terrain_seed_base: the evaluation terrain of lesson L has terrain_seed base + L,
            kept apart from the training terrains (seeds 0..n_envs-1).
        checkpoint_every_steps: period of saving the run's state, ``run_state.pt`` [control steps] (it is also
            saved after every evaluation and when a session stops early).
        seed: seed of the policy initialisation and the episode seeds.
        torch_threads: threads of the PPO update in the main process (``xt28-train``'s default: min(2, cores);
            1 is faster when other jobs share the cores).
        domain_randomisation: draw friction (mu 0.4-1.1) and bunk load (0-10 t) anew for every training
            episode (our deviation: the paper trains at mu 0.7 unloaded and tests the rest); the evaluation
            during training stays at mu 0.7, unloaded.
        action_rate_penalty: weight of the training reward's penalty on the mean squared action change per
            step (``xt28_policy.envs.ActionRatePenalty``; 0: off, the paper's).
        action_delay_steps: control steps between an action and its application in training
            (``xt28_policy.envs.ActionDelay``; 0: none, the paper's).
        reward_k_d_m: the training reward's heading scale (``xt28_sim.reward.RewardConfig.k_d_m``: r_head's
            width is d / k_d; the paper's 5 m).  A larger one counts the heading error from farther out: with
            5 m a 14 deg error costs r_head 8 % at 3 m from the target, with 15 m 53 % (our deviation: the
            policies learnt from a random network miss the target pose off its line, docs/training_log.md).
            The training episodes' returns in the metrics are of that reward; the evaluation's are the paper's.
        reward_target_bonus: the training reward's target bonus as a share of the maximum return
            (``xt28_sim.reward.RewardConfig.target_bonus_fraction``; the paper's 0.05).  With 0.05 a target
            reached adds 0.05 to a normalised return of ~0.4, passing it by a metre costs no more than that: a
            larger share makes the last 0.3 m and 9 deg worth driving for (our deviation: the policies learnt
            from a random network pass the target off its line at ~1 m/s, docs/training_log.md).  The training episodes'
            returns in the metrics are of that reward (normalised by its own maximum); the evaluation's are the
            paper's.
        train_target_tolerance: the training envs' target criterion at each lesson's start, distance [m] and
            heading [deg] (each at least the paper's 0.3 m and 9 deg, the default), set anew at every rollout's
            start, so that it shrinks linearly to the paper's over the lesson's first
            --train-target-tolerance-steps, one step a rollout (our deviation, a curriculum on the task: the
            policies learnt from a random network pass the target ~2 m off its line, docs/training_log.md).
            The training episodes' success in the metrics is by that criterion; the evaluation's is the paper's.
        train_target_tolerance_steps: the lesson's steps over which --train-target-tolerance shrinks to the
            paper's criterion, in effect from the first rollout that starts at or after them (0: the criterion
            stays as given for the whole lesson).
        residual: the policy's action is added to the classical controller's (``xt28_policy.envs.
            ResidualOnClassical``, the sum clipped to [-1, 1]); a fresh network's action head starts at zero,
            so the run starts where the controller is (our deviation: residual RL; the paper's policy acts
            alone). The exported actor does the same sum, so it runs wherever a policy runs.
        residual_channels: the action groups a residual run's policy corrects (of articulation, pistons,
            wheels; the controller's own action on the others): the controller's articulation and piston
            targets are increments on the measured ones, so a correction of them is integrated (our choice).
        residual_on: what a residual run's policy corrects: "actions" (the controller's action) or
            "setpoints" (its target articulation angle, ride heights and wheel torques, which are not
            integrated; ``ClassicalController.__call__``) (our choice).
        wheel_actions: what the policy's six wheel actions mean: "torque" (the paper's: x 20 kN m) or "speed"
            (a forward speed command, x the wheels' 0.975 m/s at their limit, turned into the torque action by a
            P law on the observed forward speed plus a slope feed-forward, ``xt28_policy.wheel_speed``; our
            deviation: without rolling
            resistance the speed is a step function of the torque action, flat where exploring actions lie).
            The exported actor applies the same law, so the simulator and the ROS command still take torques;
            an action delay and an action-rate penalty act on the torque actions it makes (what the vehicle is
            sent), as with a residual.
    """

    steps_per_lesson: int = option(5_000_000, resume=True)
    eval_every_steps: int = option(25_000, flag="--eval-every")
    eval_episodes: int = 20
    eval_max_steps: int = 0
    eval_terrain_seed_base: int = 10_000
    checkpoint_every_steps: int = option(25_000, flag="--checkpoint-every")
    seed: int = 0
    torch_threads: int = option(2, flag="--threads", resume=True)
    domain_randomisation: bool = False
    action_rate_penalty: float = 0.0
    action_delay_steps: int = option(0, flag="--action-delay")
    reward_k_d_m: float = K_D_M
    reward_target_bonus: float = K_TAR_FRACTION
    train_target_tolerance: tuple[float, float] = option(PAPER_TARGET_TOLERANCE_DEG, metavar=("D", "DEG"))
    train_target_tolerance_steps: int = option(0, metavar="N")
    residual: bool = False
    residual_channels: tuple[str, ...] = option(RESIDUAL_CHANNELS, choices=RESIDUAL_CHANNELS)
    residual_on: str = option("actions", choices=RESIDUAL_TARGETS)
    wheel_actions: str = option("torque", choices=WHEEL_ACTIONS)

    def __post_init__(self):
        for name in ("steps_per_lesson", "eval_every_steps", "eval_episodes", "checkpoint_every_steps",
                     "torch_threads"):
            v = getattr(self, name)
            require(isinstance(v, int) and v > 0, PolicyConfigError, f"{name} must be a positive int, got {v!r}")
        require(isinstance(self.eval_max_steps, int) and self.eval_max_steps >= 0, PolicyConfigError,
                f"eval_max_steps must be an int >= 0 (0: the lesson's limit), got {self.eval_max_steps!r}")
        w = self.action_rate_penalty
        require(isinstance(w, (int, float)) and 0 <= w < 1e3, PolicyConfigError,
                f"action_rate_penalty must be a weight in [0, 1000), got {w!r}")
        k = self.reward_k_d_m
        require(isinstance(k, (int, float)) and not isinstance(k, bool) and 0 < k < 1e3, PolicyConfigError,
                f"reward_k_d_m must be a heading scale in (0, 1000) m, got {k!r}")
        b = self.reward_target_bonus
        require(isinstance(b, (int, float)) and not isinstance(b, bool) and 0 <= b < 1, PolicyConfigError,
                f"reward_target_bonus must be a share of the maximum return in [0, 1), got {b!r}")
        tol, (least_m, least_deg) = self.train_target_tolerance, PAPER_TARGET_TOLERANCE_DEG
        require(isinstance(tol, tuple) and len(tol) == 2
                and all(isinstance(v, (int, float)) and not isinstance(v, bool) and math.isfinite(v) for v in tol)
                and tol[0] >= least_m and least_deg <= tol[1] <= 180.0, PolicyConfigError,
                f"train_target_tolerance must be (distance m >= {least_m}, heading deg in {least_deg:g}..180), "
                f"got {tol!r:.60}")
        n = self.train_target_tolerance_steps
        require(isinstance(n, int) and not isinstance(n, bool) and n >= 0, PolicyConfigError,
                f"train_target_tolerance_steps must be an int >= 0, got {n!r}")
        require(n == 0 or self.loosens_target, PolicyConfigError,
                f"train_target_tolerance_steps {n} shrinks a loosened criterion, but train_target_tolerance is the "
                f"paper's {tol!r}: give the one to start from (--train-target-tolerance D DEG)")
        require(isinstance(self.action_delay_steps, int) and 0 <= self.action_delay_steps <= 12, PolicyConfigError,
                f"action_delay_steps must be an int in 0..12, got {self.action_delay_steps!r}")
        require(isinstance(self.residual, bool), PolicyConfigError, f"residual must be a bool, got {self.residual!r}")
        ch = self.residual_channels
        require(isinstance(ch, tuple) and is_channel_selection(ch),
                PolicyConfigError, f"residual_channels must be distinct names of {list(RESIDUAL_CHANNELS)}, "
                                   f"got {ch!r:.120}")
        require(self.residual or set(ch) == set(RESIDUAL_CHANNELS), PolicyConfigError,
                f"residual_channels {list(ch)} needs a residual run (--residual)")
        require(self.residual_on in RESIDUAL_TARGETS, PolicyConfigError,
                f"residual_on must be one of {list(RESIDUAL_TARGETS)}, got {self.residual_on!r:.40}")
        require(self.residual or self.residual_on == "actions", PolicyConfigError,
                f"residual_on {self.residual_on!r} needs a residual run (--residual)")
        require_wheel_actions(self.wheel_actions)
        require(not (self.residual and self.wheel_actions == "speed"), PolicyConfigError,
                "wheel_actions 'speed' with a residual run (--residual): a residual corrects the controller's "
                "torque actions; choose one of the two")

    def replace(self, **overrides) -> RunConfig:
        return _replace(self, overrides)

    def target_tolerance(self, lesson_steps: int) -> tuple[float, float]:
        """The training envs' target criterion ``lesson_steps`` into a lesson: (distance [m], heading [rad]),
        from :attr:`train_target_tolerance` linearly to the paper's (0.3 m, 9 deg) over
        :attr:`train_target_tolerance_steps`."""
        d0, deg0 = self.train_target_tolerance
        n = self.train_target_tolerance_steps
        left = 1.0 if n == 0 else max(0.0, 1.0 - lesson_steps / n)  # the share of the loosening still in effect
        paper_d, paper_psi = PAPER_TARGET_TOLERANCE
        return (max(paper_d, paper_d + left * (d0 - paper_d)),
                max(paper_psi, paper_psi + left * (math.radians(deg0) - paper_psi)))

    @property
    def loosens_target(self) -> bool:
        """The training envs' target criterion is not the paper's at some step (:meth:`target_tolerance`)."""
        return tuple(self.train_target_tolerance) != PAPER_TARGET_TOLERANCE_DEG

    def to_dict(self) -> dict:
        return dataclasses.asdict(self)


def _replace(cfg, overrides: dict):
    names = {f.name for f in dataclasses.fields(cfg)}
    unknown = sorted(set(overrides) - names)
    require(not unknown, PolicyConfigError, f"unknown {type(cfg).__name__} fields {unknown}; known: {sorted(names)}")
    return dataclasses.replace(cfg, **overrides)


def config_from_dict(cls, data: dict):
    """A config from its ``to_dict()`` (JSON turns tuples into lists; they are turned back)."""
    fields = {f.name: f for f in dataclasses.fields(cls)}
    kwargs = {k: tuple(v) if isinstance(v, list) else v for k, v in data.items() if k in fields}
    return cls(**kwargs)
