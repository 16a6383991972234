"""A warm start for PPO: behaviour cloning of the classical controller (our deviation from the paper).

The paper trains from a random network over 19.2 M steps on 28 cores; these
machines give a few hundred thousand steps per hour.  A fresh network under
PPO's exploration noise here learnt to end its episodes early (the energy term
costs more than its early progress earns) rather than to drive.  So a run may
start lesson 1 from a network that imitates :mod:`xt28_policy.classical`
instead, and PPO then optimises the paper's reward from there:

1. :func:`collect`: roll the classical controller out on the lesson's training
   terrains (one per env, as training does), in parallel processes.  Half the
   episodes add Gaussian noise of ``noise_std`` to the executed action (so the
   data also covers the states a slightly wrong actor reaches, as DART does);
   the label is always the controller's clean action.  Rewards give the
   discounted return-to-go of every step.
2. :func:`pretrain`: fit the SB3 policy's action mean to the labels (MSE) and
   its value head to the returns (MSE), through the shared CNN, with Adam.
3. DAgger rounds: roll the *cloned* policy out (deterministic), label the states
   it reaches with the controller's action, add them to the data and fit again.
   A clone trained on the controller's own states alone drifts where the
   controller never goes: close to the target, 0.3 m and 9 deg decide.
   Then set the Gaussian's log sigma to ``log_std``.

Under ``--wheel-actions speed`` the actions above are in the policy's terms: the wheel labels are the speed
commands that :mod:`xt28_policy.wheel_speed`'s law turns into the controller's torques, and what drives goes
through the law, as in the run's training envs.

``xt28-train --init classical`` runs both before lesson 1 and records it in the
run's ``run.json`` and in every exported policy's metadata (``"init"``).
"""

from __future__ import annotations

import math
import time
from concurrent.futures import ProcessPoolExecutor
from dataclasses import asdict, dataclass

import numpy as np

from xt28_policy.config_cli import option
from xt28_policy.errors import PolicyConfigError, require
from xt28_policy.parallel import forkserver, ignore_interrupts


@dataclass(frozen=True)
class ImitationConfig:
    """Settings of the behaviour-cloning warm start.

    Attributes:
        steps: control steps of classical rollouts to collect.
        noise_std: std of the Gaussian noise on the executed actions of the noisy half of the episodes.
        epochs: passes over the data.
        batch_size: minibatch size [samples].
        learning_rate: Adam step size.
        value_coef: weight of the value loss against the action loss.
        log_std: the policy's log sigma after pretraining (PPO explores with it; sigma 0.05, why:
            ``docs/design_notes.md``, "Warm starts").
        gamma: discount of the value targets (PPO's).
        dagger_rounds: rounds of rolling out the clone and labelling its states (0: plain cloning).
        dagger_steps: control steps collected per round.
        dagger_epochs: passes over the aggregated data after each round.
        lessons: the lessons whose training terrains the demonstrations come from, the steps split evenly
            (None: the run's first lesson only).  E.g. (1, 4): Perlin ground and the scanned forest patches.
    """

    steps: int = 60_000
    noise_std: float = 0.2
    epochs: int = 12
    batch_size: int = 256
    learning_rate: float = 1e-3
    value_coef: float = 0.5
    log_std: float = -3.0
    gamma: float = 0.99
    dagger_rounds: int = 2
    dagger_steps: int = 20_000
    dagger_epochs: int = 4
    lessons: tuple[int, ...] | None = option(None, choices=(1, 2, 3, 4))

    def __post_init__(self):
        for name in ("dagger_rounds",):
            v = getattr(self, name)
            require(isinstance(v, int) and v >= 0, PolicyConfigError, f"imitation {name} must be an int >= 0, "
                                                                      f"got {v!r}")
        for name in ("steps", "epochs", "batch_size", "dagger_steps", "dagger_epochs"):
            v = getattr(self, name)
            require(isinstance(v, int) and v > 0, PolicyConfigError, f"imitation {name} must be a positive int, "
                                                                     f"got {v!r}")
        require(self.lessons is None or (len(self.lessons) > 0 and all(L in (1, 2, 3, 4) for L in self.lessons)),
                PolicyConfigError, f"imitation lessons must be None or lessons among 1-4, got {self.lessons!r}")
        require(self.noise_std >= 0 and self.learning_rate > 0 and 0 < self.gamma <= 1, PolicyConfigError,
                f"imitation noise_std >= 0, learning_rate > 0, gamma in (0, 1] expected, got {self!r}")

    def to_dict(self) -> dict:
        return asdict(self)


@dataclass
class Demonstrations:
    """Observations (n, 634) float32, the teacher's actions (n, 14) float32, discounted returns (n,) float32."""

    obs: np.ndarray
    actions: np.ndarray
    returns: np.ndarray
    episodes: int
    success_rate: float
    normalised_return_mean: float

    def __len__(self) -> int:
        return len(self.obs)


def discounted_returns(rewards: np.ndarray, gamma: float) -> np.ndarray:
    """Return-to-go sum_k gamma^k r_{t+k} of one episode's rewards."""
    out = np.empty(len(rewards), dtype=np.float64)
    acc = 0.0
    for t in range(len(rewards) - 1, -1, -1):
        acc = rewards[t] + gamma * acc
        out[t] = acc
    return out


def _student(spec: tuple):
    """The clone in a worker process: an :class:`ActorCritic` from (network kwargs, state dict)."""
    import torch

    from xt28_policy.networks import ActorCritic
    from xt28_sim import constants

    torch.set_num_threads(1)
    network, state = spec
    module = ActorCritic(constants.N_ACTIONS, **network).eval()
    module.load_state_dict(state)

    def act(obs: np.ndarray) -> np.ndarray:
        with torch.no_grad():
            return module(torch.as_tensor(obs, dtype=torch.float32)[None])[0].numpy()

    return act


def _collect_worker(args: tuple) -> tuple:
    lesson, terrain_seed, steps, noise_std, gamma, seed, student, wheel_actions = args
    from xt28_policy.classical import ClassicalController
    from xt28_policy.envs import WheelSpeedCommands, make_env
    from xt28_policy.wheel_speed import speed_commands

    env = make_env(lesson, terrain_seed)
    speed = wheel_actions == "speed"
    if speed:  # (the labels and the driving in the policy's terms: speed commands, through the law)
        env = WheelSpeedCommands(env)
    teacher = ClassicalController()
    behaviour = _student(student) if student is not None else None
    rng = np.random.default_rng(seed)
    obs_l, act_l, ret_l, ends = [], [], [], []
    episode = 0
    try:
        while sum(len(a) for a in act_l) < steps:
            obs, _ = env.reset(seed=seed * 10_000 + episode)
            noisy = episode % 2 == 1
            o_ep, a_ep, r_ep = [], [], []
            while True:
                label = np.asarray(teacher(obs), dtype=np.float32)
                if speed:
                    label = speed_commands(obs, label)
                act = label if behaviour is None else np.asarray(behaviour(obs), dtype=np.float32)
                if noisy:
                    act = act + rng.normal(0.0, noise_std, act.shape).astype(np.float32)
                o_ep.append(obs)
                a_ep.append(label)
                obs, r, terminated, truncated, info = env.step(np.clip(act, -1.0, 1.0))
                r_ep.append(r)
                if terminated or truncated:
                    break
            obs_l.append(np.asarray(o_ep, dtype=np.float32))
            act_l.append(np.asarray(a_ep, dtype=np.float32))
            ret_l.append(discounted_returns(np.asarray(r_ep), gamma).astype(np.float32))
            ends.append((info["is_success"], info["normalised_return"]))
            episode += 1
    finally:
        env.close()
    return np.concatenate(obs_l), np.concatenate(act_l), np.concatenate(ret_l), ends


class _InProcess:
    """``map`` in this process (one worker: no pool to start), leaving this process as a worker process would:
    torch's global random generator and thread count are as before afterwards (a DAgger round's clone is built
    from torch's generator and sets one thread), so a run draws the same numbers whether its demonstrations were
    driven here or in workers."""

    def __enter__(self):
        from xt28_policy.networks import torch_state_kept

        self._kept = torch_state_kept()
        self._kept.__enter__()
        return self

    def __exit__(self, *exc):
        return self._kept.__exit__(*exc)

    @staticmethod
    def map(fn, jobs):
        return map(fn, jobs)


def collect(lesson: int | tuple[int, ...], config: ImitationConfig, n_envs: int, workers: int, seed: int = 0,
            progress: bool = True, student: tuple | None = None, steps: int | None = None,
            wheel_actions: str = "torque") -> Demonstrations:
    """Rollouts on the training terrains 0..n_envs-1 of ``lesson`` (or of each of several lessons, the steps
    split evenly), labelled by the classical controller.

    ``student``: None to drive with the controller itself, else (network kwargs, ActorCritic state dict) of the
    clone that drives (a DAgger round); ``steps``: how many (default ``config.steps``).  ``wheel_actions``
    "speed" (``RunConfig.wheel_actions``): the wheel labels are the speed commands that the law turns into the
    controller's torque actions (``xt28_policy.wheel_speed.speed_commands``), and what drives (the controller's
    label, the clone's action, with the noise) goes through the law, as in the run's training envs.
    """
    require(isinstance(n_envs, int) and n_envs > 0, PolicyConfigError, f"n_envs must be a positive int, got {n_envs!r}")
    lessons = (lesson,) if isinstance(lesson, int) else tuple(lesson)
    per_env = math.ceil((config.steps if steps is None else steps) / (n_envs * len(lessons)))
    # (one lesson: the seeds of the single-lesson version, so that its runs stay reproducible)
    jobs = [(L, i, per_env, config.noise_std, config.gamma, seed * 1000 + (100 * L if len(lessons) > 1 else 0) + i,
             student, wheel_actions) for L in lessons for i in range(n_envs)]
    n_envs = len(jobs)
    t0 = time.monotonic()
    parts = []
    workers = max(1, min(workers, n_envs))
    # (the trainer's processes: a Ctrl-C ends its session at the next rollout boundary, after the collection)
    with ProcessPoolExecutor(max_workers=workers, mp_context=forkserver(), initializer=ignore_interrupts) \
            if workers > 1 else _InProcess() as ex:
        for k, part in enumerate(ex.map(_collect_worker, jobs), start=1):
            parts.append(part)
            if progress:
                print(f"[imitation] collected terrain {k}/{n_envs} ({len(part[0])} steps, "
                      f"{time.monotonic() - t0:.0f} s)", flush=True)
    ends = [e for part in parts for e in part[3]]
    return Demonstrations(
        obs=np.concatenate([p[0] for p in parts]), actions=np.concatenate([p[1] for p in parts]),
        returns=np.concatenate([p[2] for p in parts]), episodes=len(ends),
        success_rate=float(np.mean([s for s, _ in ends])), normalised_return_mean=float(np.mean([r for _, r in ends])),
    )


def pretrain(policy, demos: Demonstrations, config: ImitationConfig, seed: int = 0, progress: bool = True) -> dict:
    """Fit an SB3 ``ActorCriticPolicy``'s action mean and value to ``demos``; returns the final losses."""
    import torch

    require(len(demos) >= config.batch_size, PolicyConfigError,
            f"imitation needs at least one minibatch of demonstrations ({config.batch_size}), got {len(demos)}")
    gen = torch.Generator().manual_seed(seed)
    obs = torch.as_tensor(demos.obs)
    act = torch.as_tensor(demos.actions)
    ret = torch.as_tensor(demos.returns)
    params = [p for name, p in policy.named_parameters() if name != "log_std"]
    opt = torch.optim.Adam(params, lr=config.learning_rate)
    policy.set_training_mode(True)
    n = len(demos)
    t0 = time.monotonic()
    losses = {}
    for epoch in range(config.epochs):
        perm = torch.randperm(n, generator=gen)
        sums = np.zeros(2)
        for start in range(0, n - config.batch_size + 1, config.batch_size):
            idx = perm[start:start + config.batch_size]
            features = policy.extract_features(obs[idx], policy.features_extractor)
            latent_pi, latent_vf = policy.mlp_extractor(features)
            action_loss = torch.mean((policy.action_net(latent_pi) - act[idx]) ** 2)
            value_loss = torch.mean((policy.value_net(latent_vf)[:, 0] - ret[idx]) ** 2)
            loss = action_loss + config.value_coef * value_loss
            opt.zero_grad()
            loss.backward()
            opt.step()
            sums += (action_loss.item(), value_loss.item())
        batches = n // config.batch_size
        losses = dict(action_mse=sums[0] / batches, value_mse=sums[1] / batches)
        if progress:
            print(f"[imitation] epoch {epoch + 1}/{config.epochs}: action MSE {losses['action_mse']:.4f}, "
                  f"value MSE {losses['value_mse']:.3f} ({time.monotonic() - t0:.0f} s)", flush=True)
    policy.set_training_mode(False)
    return losses


def _merge(a: Demonstrations, b: Demonstrations) -> Demonstrations:
    return Demonstrations(np.concatenate((a.obs, b.obs)), np.concatenate((a.actions, b.actions)),
                          np.concatenate((a.returns, b.returns)), a.episodes + b.episodes,
                          b.success_rate, b.normalised_return_mean)


def warm_start(model, lesson: int, config: ImitationConfig, n_envs: int, workers: int, seed: int = 0,
               network: dict | None = None, wheel_actions: str = "torque") -> dict:
    """Collect classical demonstrations, pretrain ``model.policy`` on them, run the DAgger rounds and set
    sigma; returns what to record.  ``network``: the :data:`~xt28_policy.export.NETWORK_KEYS` of the
    model's config (needed for the DAgger rounds, whose workers rebuild the clone); ``wheel_actions``: the run's
    (:func:`collect`)."""
    import torch

    from xt28_policy.cpu_time import TreeCpuMeter
    from xt28_policy.export import actor_state_dict

    cpu = TreeCpuMeter()
    t0, cpu0 = time.monotonic(), cpu.read()
    lessons = tuple(config.lessons) if config.lessons else (lesson,)
    demos = collect(lessons, config, n_envs, workers, seed, wheel_actions=wheel_actions)
    teacher_success, teacher_return = demos.success_rate, demos.normalised_return_mean
    print(f"[imitation] {len(demos)} steps in {demos.episodes} episodes: teacher success "
          f"{teacher_success:.0%} (noisy half included), return {teacher_return:.3f}", flush=True)
    losses = pretrain(model.policy, demos, config, seed)
    rounds = []
    for k in range(config.dagger_rounds if network is not None else 0):
        student = (network, actor_state_dict(model.policy.state_dict()))
        new = collect(lessons, config, n_envs, workers, seed + 1 + k, student=student, steps=config.dagger_steps,
                      wheel_actions=wheel_actions)
        rounds.append(dict(steps=len(new), episodes=new.episodes, clone_success_rate=new.success_rate,
                           clone_return=new.normalised_return_mean))
        print(f"[imitation] DAgger round {k + 1}: the clone drove {len(new)} steps, success "
              f"{new.success_rate:.0%} (noisy half included), return {new.normalised_return_mean:.3f}", flush=True)
        demos = _merge(demos, new)
        losses = pretrain(model.policy, demos, ImitationConfig(**{**config.to_dict(), "epochs": config.dagger_epochs}),
                          seed + 1 + k)
    with torch.no_grad():
        model.policy.log_std.fill_(config.log_std)
    # PPO's optimiser keeps no state from the pretraining (its own Adam starts fresh)
    return dict(teacher="classical", lesson=lesson, lessons=list(lessons), steps=len(demos), episodes=demos.episodes,
                teacher_success_rate=teacher_success, teacher_return=teacher_return, dagger=rounds,
                wall_s=time.monotonic() - t0, cpu_s=cpu.read() - cpu0, config=config.to_dict(), **losses)
