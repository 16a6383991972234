"""``xt28-train``'s options come from the config dataclasses: every field an option, with its doc and default;
a new run is built from them, a resumed run takes only the fields it may change, and bad values are one line."""

from __future__ import annotations

import dataclasses

import pytest

import xt28_policy.train as train_module
from xt28_policy.config import PPOConfig, RunConfig
from xt28_policy.config_cli import attribute_docs
from xt28_policy.imitation import ImitationConfig

CONFIGS = (PPOConfig, RunConfig, ImitationConfig)


@pytest.fixture
def calls(monkeypatch):
    """main()'s calls of train(), recorded instead of run."""
    seen = []
    monkeypatch.setattr(train_module, "train", lambda *args, **kwargs: seen.append((args, kwargs)))
    return seen


@pytest.mark.parametrize("cls", CONFIGS, ids=lambda c: c.__name__)
def test_every_field_is_an_option_with_its_doc_and_default(cls):
    docs = attribute_docs(cls)
    assert set(docs) == {f.name for f in dataclasses.fields(cls)}, "a field without its Attributes entry"
    helps = {a.dest: a for a in train_module._parser()._actions}
    for f in dataclasses.fields(cls):
        action = helps[f"config.{cls.__name__}.{f.name}"]
        assert action.help.startswith(docs[f.name].rstrip(".")[:40].replace("%", "%%"))
        if f.default is not None and not isinstance(f.default, bool):
            shown = " ".join(map(str, f.default)) if isinstance(f.default, tuple) else str(f.default)
            assert f"(default {shown})" in action.help


def test_historic_option_names_are_kept():
    flags = {s for a in train_module._parser()._actions for s in a.option_strings}
    for flag in ("--n-envs", "--steps-per-lesson", "--eval-every", "--eval-episodes", "--checkpoint-every",
                 "--threads", "--n-steps", "--batch-size", "--n-epochs", "--update-dtype", "--init-steps",
                 "--init-lessons", "--init-log-std", "--target-kl", "--learning-rates", "--domain-randomisation",
                 "--action-rate-penalty", "--action-delay", "--normalise-returns", "--critic-warmup", "--seed"):
        assert flag in flags


def test_the_help_shows_the_choices_of_an_option_that_has_them():
    usage = train_module._parser().format_usage()
    assert "--init-lessons {1,2,3,4} [{1,2,3,4} ...]" in usage  # not a bare N: the choices are the help
    assert "--learning-rates L1 L2 L3 L4" in usage and "--pi-layers N [N ...]" in usage


def test_a_new_run_is_built_from_the_options(calls, tmp_path):
    argv = ["--run-dir", str(tmp_path / "run"), "--lessons", "1", "4", "--n-envs", "3", "--gamma", "0.95",
            "--learning-rates", "1e-4", "1e-4", "1e-4", "1e-5", "--pi-layers", "64", "64", "64", "--no-ortho-init",
            "--normalise-returns", "--log-std-init", "-1.5", "--update-dtype", "bfloat16", "--critic-warmup", "500",
            "--eval-every", "5000", "--threads", "1", "--steps-per-lesson", "9000", "--action-delay", "2",
            "--domain-randomisation", "--init", "classical", "--init-steps", "800", "--init-lessons", "1", "4",
            "--stop-at-step", "100"]
    assert train_module.main(argv) == 0
    (args, kwargs), = calls
    run_dir, ppo, run, lessons = args
    assert ppo == PPOConfig(gamma=0.95, learning_rates=(1e-4, 1e-4, 1e-4, 1e-5), pi_layers=(64, 64, 64),
                            ortho_init=False, normalise_returns=True, log_std_init=-1.5, update_dtype="bfloat16",
                            critic_warmup_steps=500)  # n_envs goes to train() itself: the run's, not the paper's
    assert run == RunConfig(eval_every_steps=5000, torch_threads=1, steps_per_lesson=9000, action_delay_steps=2,
                            domain_randomisation=True)
    session = kwargs["session"]
    assert lessons == (1, 4) and session.n_envs == 3 and kwargs["init"] == "classical"
    assert kwargs["imitation"] == ImitationConfig(steps=800, lessons=(1, 4))
    assert session.stop.at_timesteps == 100 and session.stop.after_s is None and not kwargs["resume"]
    assert kwargs["changes"] is None  # (update_dtype, steps_per_lesson, torch_threads: in the configs)


def test_defaults_are_the_papers(calls, tmp_path):
    assert train_module.main(["--run-dir", str(tmp_path)]) == 0
    (args, kwargs), = calls
    assert args[1] == PPOConfig() and args[2].replace(torch_threads=2) == RunConfig()
    assert kwargs["session"].n_envs is None and kwargs["imitation"] is None and kwargs["init"] is None


def test_resume_takes_only_what_a_running_run_may_change(calls, tmp_path):
    argv = ["--run-dir", str(tmp_path), "--resume", "--n-envs", "2", "--steps-per-lesson", "4000", "--threads", "1",
            "--update-dtype", "bfloat16", "--target-kl", "0.02", "--learning-rates", "1e-4", "1e-4", "1e-4", "1e-5",
            "--critic-warmup", "0"]
    assert train_module.main(argv) == 0
    (args, kwargs), = calls
    assert args[1] is None and args[2] is None and kwargs["resume"]
    assert kwargs["session"].n_envs == 2 and kwargs["changes"] == dict(
        steps_per_lesson=4000, torch_threads=1, update_dtype="bfloat16", target_kl=0.02,
        learning_rates=(1e-4, 1e-4, 1e-4, 1e-5), critic_warmup_steps=0)


@pytest.mark.parametrize("argv, words", [
    (["--resume", "--gamma", "0.9"], ["--resume", "gamma", "cannot change"]),
    (["--resume", "--init-steps", "10"], ["--resume", "steps"]),
    (["--init-steps", "10"], ["warm-start", "--init classical"]),
    (["--update-dtype", "float16"], ["--update-dtype", "invalid choice"]),
    (["--learning-rates", "1e-4"], ["--learning-rates", "expected 4"]),
    (["--gamma", "high"], ["--gamma", "invalid float"]),
])
def test_bad_options_are_usage_errors(calls, tmp_path, capsys, argv, words):
    with pytest.raises(SystemExit) as e:
        train_module.main(["--run-dir", str(tmp_path), *argv])
    assert e.value.code == 2 and not calls
    err = capsys.readouterr().err
    for word in words:
        assert word in err


@pytest.mark.parametrize("argv, words", [
    (["--n-steps", "0"], ["n_steps must be a positive int, got 0"]),
    (["--action-delay", "20"], ["action_delay_steps must be an int in 0..12, got 20"]),
    (["--head-activation", "relu", "--critic-warmup", "-1"], ["critic_warmup_steps", "-1"]),
])
def test_bad_values_are_one_line_and_start_nothing(calls, tmp_path, capsys, argv, words):
    assert train_module.main(["--run-dir", str(tmp_path / "run"), *argv]) == 1
    err = capsys.readouterr().err.strip()
    assert err.startswith("xt28-train: error: ") and "\n" not in err and not calls
    for word in words:
        assert word in err
    assert not (tmp_path / "run").exists()
