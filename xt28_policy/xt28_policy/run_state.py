"""The whole state of a training run in one file, ``run_state.pt``: what ``xt28-train --resume`` continues exactly.

One file per run, replaced at every checkpoint (never accumulated); 10-17 MB for the paper's network (the
policy and its Adam moments, plus the lesson's best policy, deflated: the runs in ``training/``).  Its content:

    format                      :data:`FORMAT`
    info                        what ``run.json`` holds: lessons, n_envs, PPOConfig, RunConfig, init
    curriculum                  the :class:`~xt28_policy.curriculum.CurriculumState` (lesson, step counts,
                                wall time, best evaluations)
    model                       None between two lessons; else the policy's and Adam's state dicts, SB3's step
                                and update counters, the episode starts and episode-statistics buffers, and
                                with gSDE the exploration weights in use (``noise``)
    envs                        per training env, how its episode in progress began and its actions since
                                (:class:`~xt28_policy.envs.EpisodeReplay`) and VecMonitor's running sums
    return_normaliser           with ``normalise_returns``: VecNormalize's running return statistics and the
                                discounted return of each env's episode in progress (None without)
    rng                         torch's (action sampling), numpy's global (SB3's minibatch shuffle) and Python's
    best_policy                 the lesson's best policy so far, ``{"lesson", "state_dict"}``: the next lesson
                                starts from it

Resumed from it, a run continues as if it had never stopped: the same actions are sampled, the same
minibatches drawn and the same episodes driven (tested to the metrics).  It is a zip of one ``torch.save``
payload, read with ``weights_only=True``: tensors, numbers and strings, nothing that executes.  The payload is
deflated at the fastest level (why: ``docs/design_notes.md``, "Run states"); files stored by earlier versions
read as before.
"""

from __future__ import annotations

import io
import random
import zipfile
from collections import deque
from pathlib import Path

import numpy as np

from xt28_policy.errors import CheckpointError, require

FILE = "run_state.pt"
FORMAT = 1
_MEMBER = "payload.pt"


# ------------------------------------------------------------------ file
def path(run_dir: Path) -> Path:
    return Path(run_dir) / FILE


def save(run_dir: Path, payload: dict) -> Path:
    """Write ``payload`` to ``run_dir/run_state.pt`` atomically (a crash leaves the previous file whole)."""
    import torch

    from xt28_sim.files import write_atomically

    buf = io.BytesIO()
    torch.save(payload, buf)

    def write(f) -> None:
        with zipfile.ZipFile(f, "w", compression=zipfile.ZIP_DEFLATED, compresslevel=1) as z:
            z.writestr(_MEMBER, buf.getvalue())

    return write_atomically(path(run_dir), write)


def load(run_dir: Path) -> dict | None:
    """The run state of ``run_dir``; None when it has none (a run from before this file existed).

    Raises:
        CheckpointError: the file is not a readable run state of this format.
    """
    src = path(run_dir)
    if not src.is_file():
        return None
    import torch  # (here: a folder without a run state is answered without torch's 2 s import)

    try:
        with zipfile.ZipFile(src) as z:
            payload = torch.load(io.BytesIO(z.read(_MEMBER)), weights_only=True, map_location="cpu")
    except (zipfile.BadZipFile, KeyError, RuntimeError, EOFError, ValueError, OSError) as e:
        raise CheckpointError(f"'{src}' is not a readable run state ({type(e).__name__}: {e})") from None
    require(isinstance(payload, dict) and payload.get("format") == FORMAT, CheckpointError,
            f"'{src}': run state format {payload.get('format') if isinstance(payload, dict) else '?'}, "
            f"this version reads {FORMAT}")
    return payload


# ------------------------------------------------------------ capture
def capture(model, venv, curriculum: dict, info: dict, best_policy: dict | None) -> dict:
    """Everything a resumed session needs, taken at a rollout boundary (just after a PPO update)."""
    import torch

    monitor = _monitor(venv)
    snapshots = venv.env_method("snapshot")
    envs = [dict(snapshot, episode_return=float(monitor.episode_returns[i]),
                 episode_length=int(monitor.episode_lengths[i])) for i, snapshot in enumerate(snapshots)]
    for e in envs:
        e["actions"] = torch.from_numpy(np.array(e["actions"], order="C"))  # (a copy: Ray's arrays are read-only)
    norm = _normaliser(venv)
    return_normaliser = None if norm is None else dict(
        mean=float(norm.ret_rms.mean), var=float(norm.ret_rms.var), count=float(norm.ret_rms.count),
        returns=torch.from_numpy(np.array(norm.returns, dtype=np.float64)))
    return dict(
        format=FORMAT, info=info, curriculum=curriculum, best_policy=best_policy, envs=envs, rng=_rng_state(),
        return_normaliser=return_normaliser,
        model=dict(
            policy=model.policy.state_dict(), optimizer=model.policy.optimizer.state_dict(),
            num_timesteps=int(model.num_timesteps), n_updates=int(model._n_updates),
            last_episode_starts=[bool(b) for b in model._last_episode_starts],
            ep_info_buffer=[_encode(e) for e in model.ep_info_buffer],
            ep_success_buffer=[_encode(e) for e in model.ep_success_buffer],
            episode_count=int(monitor.episode_count),
            noise=model.policy.noise() if hasattr(model.policy, "noise") else None,  # (gSDE's weights in use)
        ),
    )


def between_lessons(curriculum: dict, info: dict, best_policy: dict | None) -> dict:
    """The state after a lesson's end: no model (the next lesson starts from ``best_policy``)."""
    return dict(format=FORMAT, info=info, curriculum=curriculum, best_policy=best_policy, envs=None, rng=None,
                model=None)


def policy_copy(model) -> dict:
    """A detached copy of the policy's weights (what ``best_policy`` keeps)."""
    return {k: v.detach().clone() for k, v in model.policy.state_dict().items()}


# ------------------------------------------------------------ restore
def restore_model(model, payload: dict) -> None:
    """Give a freshly built PPO the saved weights, Adam state, counters and episode statistics."""
    m = payload["model"]
    model.policy.load_state_dict(m["policy"])
    model.policy.optimizer.load_state_dict(m["optimizer"])
    model.num_timesteps, model._n_updates = int(m["num_timesteps"]), int(m["n_updates"])
    window = model._stats_window_size
    model.ep_info_buffer = deque((_decode(e) for e in m["ep_info_buffer"]), maxlen=window)
    model.ep_success_buffer = deque((_decode(e) for e in m["ep_success_buffer"]), maxlen=window)
    if m.get("noise") is not None:  # (gSDE: the first rollout explores with the weights the saved one had drawn)
        model.policy.carry_noise(m["noise"])


def restore_envs(model, venv, payload: dict) -> bool:
    """Rebuild the episodes in progress in ``venv``; False (nothing done) when the env count differs.

    With a different ``--n-envs`` the saved episodes have no env to continue in: the run then goes
    on from fresh episodes (the policy, Adam and the counters are still restored: not exact any more).
    """
    envs = payload["envs"]
    if envs is None or len(envs) != venv.num_envs:
        return False
    obs = [venv.env_method("restore", _as_snapshot(e), indices=[i])[0] for i, e in enumerate(envs)]
    model._last_obs = np.stack(obs)
    model._last_episode_starts = np.array(payload["model"]["last_episode_starts"], dtype=bool)
    saved_norm, norm = payload.get("return_normaliser"), _normaliser(venv)
    if norm is not None and saved_norm is not None:
        norm.ret_rms.mean = np.array(saved_norm["mean"], dtype=np.float64)
        norm.ret_rms.var = np.array(saved_norm["var"], dtype=np.float64)
        norm.ret_rms.count = saved_norm["count"]
        norm.returns = saved_norm["returns"].numpy().copy()
    monitor = _monitor(venv)
    monitor.episode_returns[:] = [e["episode_return"] for e in envs]
    monitor.episode_lengths[:] = [e["episode_length"] for e in envs]
    monitor.episode_count = int(payload["model"]["episode_count"])
    return True


def restore_rng(payload: dict) -> None:
    """Set the process's generators to their saved state (the last thing before ``learn``)."""
    import torch

    rng = payload["rng"]
    torch.set_rng_state(rng["torch"])
    numpy = rng["numpy"]
    state = (numpy["kind"], numpy["key"].numpy().astype(np.uint32), int(numpy["pos"]), int(numpy["has_gauss"]),
             float(numpy["cached_gaussian"]))
    np.random.set_state(state)  # noqa: NPY002 - SB3 shuffles minibatches with numpy's global generator
    random.setstate((rng["python"][0], tuple(rng["python"][1]), rng["python"][2]))


# ------------------------------------------------------------ helpers
def _monitor(venv):
    from stable_baselines3.common.vec_env import VecMonitor

    env = venv
    while not isinstance(env, VecMonitor):
        require(hasattr(env, "venv"), CheckpointError, "the training envs have no VecMonitor to save")
        env = env.venv
    return env


def _normaliser(venv):
    """The VecNormalize in the chain of wrappers, or None."""
    from stable_baselines3.common.vec_env import VecNormalize

    env = venv
    while env is not None:
        if isinstance(env, VecNormalize):
            return env
        env = getattr(env, "venv", None)
    return None


def _rng_state() -> dict:
    import torch

    kind, key, pos, has_gauss, cached = np.random.get_state()  # noqa: NPY002 - SB3's minibatch shuffle
    version, internal, gauss = random.getstate()
    return dict(torch=torch.get_rng_state(),
                numpy=dict(kind=kind, key=torch.from_numpy(key.astype(np.int64)), pos=int(pos),
                           has_gauss=int(has_gauss), cached_gaussian=float(cached)),
                python=[version, list(internal), gauss])


def _as_snapshot(e: dict) -> dict:
    return dict(seed=e["seed"], rng=e["rng"], options=e["options"], actions=e["actions"].numpy())


def _encode(v):
    """An episode-statistics entry with its numpy scalars kept as (dtype, value): the means stay bit-identical."""
    if isinstance(v, dict):
        return {k: _encode(x) for k, x in v.items()}
    return {"__np__": v.dtype.str, "v": v.item()} if isinstance(v, np.generic) else v


def _decode(v):
    if isinstance(v, dict):
        return np.dtype(v["__np__"]).type(v["v"]) if "__np__" in v else {k: _decode(x) for k, x in v.items()}
    return v
