"""Export round trip: the exported actor equals SB3's deterministic policy; bad files fail clearly."""

from __future__ import annotations

import json

import numpy as np
import pytest
import torch
from policy_helpers import make_obs

from xt28_msgs_py.observation import LAYOUT_VERSION
from xt28_policy.actor import Actor, load_actor
from xt28_policy.config import PPOConfig
from xt28_policy.errors import ExportError, LayoutVersionError, Xt28PolicyError
from xt28_policy.export import NETWORK_KEYS, load_exported, save_exported


def _export(model, tmp_path, name="actor"):
    network = {k: getattr(PPOConfig(), k) for k in NETWORK_KEYS}
    return save_exported(tmp_path / f"{name}.pt", model.policy.state_dict(), network,
                         dict(lesson=1, num_timesteps=int(model.num_timesteps)))


def test_model_has_the_paper_network(small_model):
    policy = small_model.policy
    assert policy.share_features_extractor
    assert policy.features_extractor.features_dim == 64 + 34
    conv = [m for m in policy.features_extractor.modules() if isinstance(m, torch.nn.Conv2d)]
    assert [(c.out_channels, c.kernel_size) for c in conv] == [(16, (3, 3)), (32, (3, 3))]
    assert policy.action_net.out_features == 14 and policy.value_net.out_features == 1
    assert [m.out_features for m in policy.mlp_extractor.policy_net if isinstance(m, torch.nn.Linear)] == [128, 128]
    assert [m.out_features for m in policy.mlp_extractor.value_net if isinstance(m, torch.nn.Linear)] == [128, 128]
    assert policy.log_std.shape == (14,)  # state-independent sigma


def test_exported_actor_equals_deterministic_policy(small_model, tmp_path):
    actor = load_exported(_export(small_model, tmp_path))
    assert isinstance(actor, Actor)
    obs = make_obs(32)
    obs[0, :34] *= 20  # drive some actions into the clip
    expected, _ = small_model.predict(obs, deterministic=True)
    got = actor(obs)
    assert got.shape == (32, 14) and got.dtype == np.float32
    np.testing.assert_allclose(got, expected, atol=1e-5)
    single = actor(obs[3])
    assert single.shape == (14,)
    np.testing.assert_allclose(single, expected[3], atol=1e-5)
    assert np.all(np.abs(got) <= 1.0)


def test_exported_value_equals_critic(small_model, tmp_path):
    actor = load_exported(_export(small_model, tmp_path))
    obs = make_obs(8, seed=1)
    with torch.no_grad():
        expected = small_model.policy.predict_values(torch.as_tensor(obs)).numpy()[:, 0]
    np.testing.assert_allclose(actor.value(obs), expected, atol=1e-5)
    assert isinstance(actor.value(obs[0]), float)


def test_metadata_and_load_actor(small_model, tmp_path):
    path = _export(small_model, tmp_path)
    meta = json.loads(path.with_suffix(".json").read_text())
    assert (meta["layout_version"], meta["obs_size"], meta["action_size"]) == (LAYOUT_VERSION, 634, 14)
    assert meta["weights"] == "actor.pt" and len(meta["action_order"]) == 14
    actor = load_actor(path.with_suffix(".json"))  # the .json path works as well
    assert actor(make_obs(1)[0]).shape == (14,)


def test_loading_needs_no_unpickling(small_model, tmp_path):
    state = torch.load(_export(small_model, tmp_path), weights_only=True)
    assert all(isinstance(v, torch.Tensor) for v in state.values())


def test_wrong_layout_version_names_file_and_versions(small_model, tmp_path):
    path = _export(small_model, tmp_path)
    meta_path = path.with_suffix(".json")
    meta = json.loads(meta_path.read_text())
    meta["layout_version"] = LAYOUT_VERSION + 41
    meta_path.write_text(json.dumps(meta))
    with pytest.raises(LayoutVersionError) as e:
        load_exported(path)
    msg = str(e.value)
    assert str(meta_path) in msg
    assert f"version {LAYOUT_VERSION + 41}" in msg and f"expects version {LAYOUT_VERSION}" in msg
    assert isinstance(e.value, Xt28PolicyError)


def test_missing_and_corrupt_files(small_model, tmp_path):
    with pytest.raises(ExportError, match="not found"):
        load_exported(tmp_path / "nothing.pt")
    path = _export(small_model, tmp_path)
    path.write_bytes(b"not a torch file")
    with pytest.raises(ExportError, match="does not match field 'weights_sha256'"):  # checked before loading
        load_exported(path)


def test_bad_observation_shape(small_model, tmp_path):
    actor = load_exported(_export(small_model, tmp_path))
    with pytest.raises(ExportError, match=r"\(634,\) or \(n, 634\)"):
        actor(np.zeros(633, dtype=np.float32))


def test_export_module_does_not_import_sb3():
    import subprocess
    import sys

    code = ("import sys; import xt28_policy.export, xt28_policy.actor; "
            "bad = [m for m in sys.modules if m.startswith(('stable_baselines3', 'xt28_policy.train', "
            "'xt28_policy.model', 'xt28_policy.callbacks'))]; assert not bad, bad")
    subprocess.run([sys.executable, "-c", code], check=True, cwd="/")


def test_bfloat16_updates_keep_float32_rollouts_and_export(tmp_path):
    """update_dtype="bfloat16" changes only the update's CNN; predict and the export stay float32 and equal."""
    from stable_baselines3.common.vec_env import DummyVecEnv

    from xt28_policy.envs import make_env
    from xt28_policy.model import make_ppo

    venv = DummyVecEnv([lambda: make_env(1, 0)])  # (small_model's terrain: its kept world)
    try:
        model = make_ppo(venv, PPOConfig(update_dtype="bfloat16").replace(n_steps=64, batch_size=64, n_epochs=1))
        assert model.policy.features_extractor.update_bfloat16
        model.learn(64)
        obs = make_obs(8)
        model.policy.set_training_mode(True)
        with torch.no_grad():
            assert model.policy.extract_features(torch.as_tensor(obs)).dtype == torch.float32
        np.testing.assert_allclose(load_exported(_export(model, tmp_path))(obs),
                                   model.predict(obs, deterministic=True)[0], atol=1e-5)
    finally:
        venv.close()


def test_a_quiet_model_learns_without_writing_a_log_folder(tmp_path, monkeypatch):
    """SB3's default logger makes an empty SB3-<date> folder in the temp directory at every learn."""
    import tempfile

    from stable_baselines3.common.vec_env import DummyVecEnv

    from xt28_policy.envs import make_env
    from xt28_policy.model import make_ppo

    monkeypatch.setattr(tempfile, "tempdir", str(tmp_path))
    monkeypatch.delenv("SB3_LOGDIR", raising=False)
    venv = DummyVecEnv([lambda: make_env(1, 0)])  # (small_model's terrain: its kept world)
    try:
        model = make_ppo(venv, PPOConfig().replace(n_steps=32, batch_size=32, n_epochs=1))
        model.learn(32)
        assert model.num_timesteps == 32
    finally:
        venv.close()
    assert not list(tmp_path.glob("SB3-*"))


def test_the_shipped_policy_loads_by_name():
    from xt28_policy.actor import SHIPPED_POLICY

    actor = load_actor("shipped")
    assert actor.source == SHIPPED_POLICY and actor.metadata["layout_version"] == 1
    evaluation = actor.metadata["evaluation"]  # of the lesson it was trained on last
    assert evaluation["lesson"] == actor.metadata["lesson"] == 4
    # the lesson-4 figure the README reports for it (85 % of the 20 selection episodes), and what it is: a
    # residual on the classical controller's wheel torques (trained on all its actions), published on the
    # controller as it is now (the approach look-ahead of the fourteenth session, the seventeenth's corridors
    # from the nose at cruise speed)
    assert evaluation["success_rate"] == 0.85 and actor.metadata["residual"] == "classical"
    assert actor.channels == ("wheels",) and len(actor.metadata["residual_channels_trained"]) == 3
    from xt28_policy.classical import ClassicalConfig

    assert actor.base.config == ClassicalConfig() and actor.base.config.approach_lookahead_m == 2.0
    assert actor.base.config.blocked_speed_mps == actor.base.config.cruise_speed_mps
    assert actor(np.full(634, 0.5, np.float32)).shape == (14,)


def test_a_residual_export_runs_on_the_controller_it_names(small_model, tmp_path):
    """``classical_config`` in a residual actor's metadata is the controller under it (so that a change of the
    controller's defaults does not change a published policy); without it, today's defaults."""
    from dataclasses import replace

    from xt28_policy.classical import ClassicalConfig, config_dict

    network = {k: getattr(PPOConfig(), k) for k in NETWORK_KEYS}
    older = replace(ClassicalConfig(), approach_lookahead_m=0.0, n_arcs=11)
    named = save_exported(tmp_path / "named.pt", small_model.policy.state_dict(), network,
                          dict(lesson=4, num_timesteps=0, residual="classical", classical_config=config_dict(older)))
    plain = save_exported(tmp_path / "plain.pt", small_model.policy.state_dict(), network,
                          dict(lesson=4, num_timesteps=0, residual="classical"))
    assert load_exported(named).base.config == older and len(load_exported(named).base._kappas) == 11
    assert load_exported(plain).base.config == ClassicalConfig()
