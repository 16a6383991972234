"""The config's defaults are the paper's [docs/specification.md §9]; overrides are checked."""

from __future__ import annotations

import dataclasses

import numpy as np
import pytest

from xt28_policy.config import PPOConfig, RunConfig, config_from_dict
from xt28_policy.errors import PolicyConfigError, Xt28PolicyError

#: docs/specification.md §9, as written there
SPEC_7 = dict(
    n_envs=10, n_steps=1280, batch_size=800, n_epochs=10, gamma=0.99, gae_lambda=0.95, clip_range=0.2,
    clip_range_vf=0.2, vf_coef=0.5, ent_coef=0.01, learning_rates=(2.5e-4, 1e-4, 1e-4, 1e-5),
    cnn_channels=(16, 32), cnn_kernel=3, cnn_features=64, pi_layers=(128, 128), vf_layers=(128, 128),
)


def test_defaults_equal_spec_section_7():
    cfg = PPOConfig()
    assert {k: getattr(cfg, k) for k in SPEC_7} == SPEC_7
    assert [cfg.learning_rate(L) for L in (1, 2, 3, 4)] == [2.5e-4, 1e-4, 1e-4, 1e-5]
    run = RunConfig()
    assert (run.eval_every_steps, run.eval_episodes) == (25_000, 20)


def test_config_is_frozen_and_documented():
    cfg = PPOConfig()
    with pytest.raises(dataclasses.FrozenInstanceError):
        cfg.n_steps = 3
    for cls in (PPOConfig, RunConfig):
        for f in dataclasses.fields(cls):
            assert f"{f.name}:" in cls.__doc__, f"{cls.__name__}.{f.name} has no docstring entry"


def test_replace_and_round_trip():
    cfg = PPOConfig().replace(n_steps=64, batch_size=32)
    assert (cfg.n_steps, cfg.batch_size, cfg.n_epochs) == (64, 32, 10)
    assert config_from_dict(PPOConfig, cfg.to_dict()) == cfg


@pytest.mark.parametrize("bad", [dict(n_stepz=3), dict(n_steps=0), dict(learning_rates=(1e-4,)),
                                 dict(head_activation="sigmoid"), dict(target_kl=0.0)])
def test_bad_overrides_name_the_field(bad):
    with pytest.raises(PolicyConfigError, match=next(iter(bad)).rstrip("z")) as e:
        PPOConfig().replace(**bad)
    assert isinstance(e.value, Xt28PolicyError)


@pytest.mark.parametrize("bad", [-1, 2.5, "100"])
def test_bad_eval_max_steps_is_named(bad):
    with pytest.raises(PolicyConfigError, match="eval_max_steps must be an int >= 0"):
        RunConfig(eval_max_steps=bad)


def test_learning_rate_of_unknown_lesson():
    with pytest.raises(PolicyConfigError, match="lesson must be one of"):
        PPOConfig().learning_rate(5)


def test_target_kl_reaches_sb3():
    from stable_baselines3.common.vec_env import DummyVecEnv

    from xt28_policy.envs import make_env
    from xt28_policy.model import make_ppo

    assert PPOConfig().target_kl is None  # the paper is silent: SB3's default, every epoch runs
    venv = DummyVecEnv([lambda: make_env(1, 0)])
    try:
        assert make_ppo(venv, PPOConfig().replace(target_kl=0.02)).target_kl == 0.02
    finally:
        venv.close()


def test_state_dependent_exploration_reaches_sb3_and_keeps_the_deterministic_action(tmp_path):
    """``use_sde``: SB3's gSDE, noise weights per hidden unit of the actor's last layer (128 x 14), drawn anew
    every ``sde_sample_freq`` steps; the noise is a function of the state (the same state, the same action until
    the next draw); the exported actor is the network's deterministic action, as without gSDE."""
    import torch
    from stable_baselines3.common.vec_env import DummyVecEnv

    from xt28_policy.envs import make_env
    from xt28_policy.export import NETWORK_KEYS, load_exported, save_exported
    from xt28_policy.model import make_ppo

    assert PPOConfig().use_sde is False and PPOConfig().sde_sample_freq == -1  # the paper's Gaussian
    venv = DummyVecEnv([lambda: make_env(1, 0)])
    try:
        cfg = PPOConfig().replace(use_sde=True, sde_sample_freq=4, log_std_init=-2.5)
        plain, sde = make_ppo(venv, PPOConfig()), make_ppo(venv, cfg)
        assert sde.use_sde and sde.sde_sample_freq == 4 and tuple(sde.policy.log_std.shape) == (128, 14)
        assert tuple(plain.policy.log_std.shape) == (14,)
        obs = venv.reset()
        sde.policy.reset_noise(1)
        first = [sde.predict(obs, deterministic=False)[0] for _ in range(2)]
        assert np.array_equal(*first)  # state-dependent: the same state, the same noise
        sde.policy.reset_noise(1)
        assert not np.array_equal(sde.predict(obs, deterministic=False)[0], first[0])  # new weights, new noise
        with torch.no_grad():
            sde.policy.action_net.bias.add_(0.3)  # (a mean off zero, so that the check sees it)
        exported = load_exported(save_exported(tmp_path / "sde.pt", sde.policy.state_dict(),
                                               {k: getattr(cfg, k) for k in NETWORK_KEYS},
                                               dict(lesson=1, num_timesteps=0)))
        assert np.allclose(exported(obs[0]), sde.predict(obs, deterministic=True)[0][0], atol=1e-6)
    finally:
        venv.close()
    for bad, match in (({"use_sde": True, "sde_sample_freq": 0}, "sde_sample_freq must be -1"),
                       ({"use_sde": 1}, "use_sde must be a bool"),
                       ({"sde_sample_freq": 8}, "needs state-dependent exploration")):
        with pytest.raises(PolicyConfigError, match=match):
            PPOConfig().replace(**bad)


def test_observation_scaling_lives_in_the_network_and_its_export(tmp_path):
    """``normalise_observations``: the 34 proprioceptive values standardised by running statistics inside the
    network (the identity until the first update; the height map as it is); the exported actor carries them,
    takes raw observations and acts as SB3's deterministic policy; an export without the key loads unscaled."""
    import json

    import torch
    from stable_baselines3.common.vec_env import DummyVecEnv

    from xt28_msgs_py.observation import N_PROPRIOCEPTIVE
    from xt28_policy.envs import make_env
    from xt28_policy.errors import ExportError
    from xt28_policy.export import NETWORK_KEYS, load_exported, save_exported
    from xt28_policy.model import make_ppo

    assert PPOConfig().normalise_observations is False  # the paper's raw observations
    venv = DummyVecEnv([lambda: make_env(1, 0)])
    try:
        cfg = PPOConfig().replace(normalise_observations=True)
        model, plain = make_ppo(venv, cfg), make_ppo(venv, PPOConfig())
        scaler = model.policy.features_extractor.net.scaler
        assert plain.policy.features_extractor.net.scaler is None and float(scaler.count) == 0.0
        obs = venv.reset()
        raw = torch.as_tensor(obs)
        features = model.policy.features_extractor(raw)
        assert torch.equal(features[:, -N_PROPRIOCEPTIVE:], raw[:, :N_PROPRIOCEPTIVE])  # the identity at first
        seen = np.random.default_rng(0).normal(0.3, 2.0, (500, N_PROPRIOCEPTIVE))
        scaler.update(seen[:200])
        scaler.update(seen[200:])
        assert np.allclose(scaler.mean.numpy(), seen.mean(0)) and np.allclose(scaler.var.numpy(), seen.var(0))
        scaled = model.policy.features_extractor(raw)[:, -N_PROPRIOCEPTIVE:]
        expected = np.clip((obs[:, :N_PROPRIOCEPTIVE] - seen.mean(0)) / np.sqrt(seen.var(0) + 1e-8), -10, 10)
        assert np.allclose(scaled.detach().numpy(), expected, atol=1e-5)
        with torch.no_grad():
            model.policy.action_net.bias.add_(0.3)  # (a mean off zero, so that the check sees it)
        path = save_exported(tmp_path / "scaled.pt", model.policy.state_dict(),
                             {k: getattr(cfg, k) for k in NETWORK_KEYS}, dict(lesson=1, num_timesteps=0))
        exported = load_exported(path)
        assert json.loads(path.with_suffix(".json").read_text())["network"]["normalise_observations"] is True
        assert float(exported.module.features_extractor.net.scaler.count) == 500.0
        assert np.array_equal(exported(obs[0]), model.predict(obs, deterministic=True)[0][0])  # bit for bit
        with torch.no_grad():
            value = model.policy.predict_values(raw)[0, 0]
        assert exported.value(obs[0]) == float(value)
        # a hostile file: negative variances (the actions would be NaN), the flag without the statistics
        state = model.policy.state_dict()
        network = {k: getattr(cfg, k) for k in NETWORK_KEYS}
        for key, bad in (("features_extractor.net.scaler.var", -1.0), ("features_extractor.net.scaler.count", -5.0)):
            hostile = {**state, key: torch.full_like(state[key], bad)}
            with pytest.raises(ExportError, match="variances and count must be >= 0"):
                load_exported(save_exported(tmp_path / "hostile.pt", hostile, network, dict(lesson=1, num_timesteps=0)))
        unscaled = save_exported(tmp_path / "flag.pt", plain.policy.state_dict(),
                                 {k: getattr(cfg, k) for k in NETWORK_KEYS}, dict(lesson=1, num_timesteps=0))
        with pytest.raises(ExportError, match="do not load"):
            load_exported(unscaled)
        old = save_exported(tmp_path / "old.pt", plain.policy.state_dict(),
                            {k: getattr(PPOConfig(), k) for k in NETWORK_KEYS}, dict(lesson=1, num_timesteps=0))
        meta = json.loads(old.with_suffix(".json").read_text())
        del meta["network"]["normalise_observations"]  # (as an export written before the option)
        old.with_suffix(".json").write_text(json.dumps(meta))
        assert load_exported(old).module.features_extractor.net.scaler is None
    finally:
        venv.close()
    with pytest.raises(PolicyConfigError, match="normalise_observations must be a bool"):
        PPOConfig().replace(normalise_observations=1)


def test_a_rollout_and_the_update_on_it_see_one_observation_scaling():
    """The scaler takes in a rollout's observations after the update on it: during each update the statistics are
    those the rollout was collected with (the buffer's log-probabilities and values are the policy's on its
    observations), and they grow by a rollout per update."""
    import torch
    from stable_baselines3.common.vec_env import DummyVecEnv

    from xt28_policy.callbacks import ObservationScalerCallback
    from xt28_policy.envs import make_env
    from xt28_policy.model import make_ppo

    venv = DummyVecEnv([lambda: make_env(1, 0)])
    try:
        model = make_ppo(venv, PPOConfig().replace(n_envs=1, n_steps=32, batch_size=32, n_epochs=1,
                                                   normalise_observations=True))
        scaler, seen, train = model.policy.features_extractor.net.scaler, [], model.train

        def checked_train():
            buffer = model.rollout_buffer
            obs = torch.as_tensor(buffer.observations.reshape(-1, buffer.observations.shape[-1]))
            actions = torch.as_tensor(buffer.actions.reshape(-1, buffer.actions.shape[-1]))
            with torch.no_grad():
                values, log_prob, _ = model.policy.evaluate_actions(obs, actions)
            seen.append((float(scaler.count), float((log_prob - torch.as_tensor(buffer.log_probs.ravel())).abs().max()),
                         float((values.ravel() - torch.as_tensor(buffer.values.ravel())).abs().max())))
            train()

        model.train = checked_train
        model.learn(96, callback=[ObservationScalerCallback()])
    finally:
        venv.close()
    assert [count for count, *_ in seen] == [0.0, 32.0, 64.0] and float(scaler.count) == 96.0
    assert all(dlp < 1e-4 and dv < 1e-4 for _, dlp, dv in seen), seen


def test_bfloat16_updates_on_a_cpu_that_emulates_them_are_warned_of(monkeypatch):
    """bfloat16 CNN updates are ~9x slower than float32 where the CPU has no native bfloat16 (torch emulates it):
    asking for them there is warned of, naming the setting and the way out; float32, or a native CPU, is not."""
    import torch

    from xt28_policy import model

    flags = ""
    try:
        flags = open("/proc/cpuinfo").read()
    except OSError:
        pass
    if flags:  # (Linux: the probe agrees with the CPU's own flags)
        assert model.native_bfloat16() == any(f in flags.split() for f in ("avx512_bf16", "amx_tile"))
    for name in ("_is_avx512_bf16_supported", "_is_amx_tile_supported"):
        monkeypatch.setattr(torch.cpu, name, lambda: False, raising=False)
    said = model.bfloat16_warning("bfloat16")
    assert "update_dtype 'bfloat16'" in said and "--update-dtype float32" in said
    assert model.bfloat16_warning("float32") is None
    monkeypatch.setattr(torch.cpu, "_is_amx_tile_supported", lambda: True, raising=False)
    assert model.native_bfloat16() and model.bfloat16_warning("bfloat16") is None


def test_a_rollout_that_is_no_multiple_of_the_minibatch_is_one_line_not_sb3s_warning():
    import warnings

    from stable_baselines3.common.vec_env import DummyVecEnv

    from xt28_policy.envs import make_env
    from xt28_policy.model import make_ppo, minibatch_note

    assert minibatch_note(PPOConfig(), 10) is None  # the paper's 10 envs: 12 800 = 16 x 800
    assert minibatch_note(PPOConfig(), 4) == ("4 envs x 1280 steps = 5120 per rollout is no multiple of the "
                                              "minibatch 800: each epoch ends on a minibatch of 320")
    venv = DummyVecEnv([lambda: make_env(1, 0)])
    try:
        with warnings.catch_warnings():
            warnings.filterwarnings("error", message="You have specified a mini-batch size")  # (SB3's)
            make_ppo(venv, PPOConfig())
    finally:
        venv.close()
