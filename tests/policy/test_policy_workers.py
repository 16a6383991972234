"""Local worker processes start from a forkserver that has imported the heavy modules once (parallel.forkserver).

(This module imports nothing but the standard library at its top: a worker that unpickles ``_imported`` imports
this module, and must not import torch by doing so.)"""

from __future__ import annotations

import sys


def _imported(name: str) -> bool:
    return name in sys.modules


def test_worker_processes_start_with_torch_and_the_env_imported():
    from xt28_policy import parallel

    names = ("torch", "stable_baselines3", "xt28_sim.env", "xt28_policy.evaluate")
    assert parallel.Workers(2).map(_imported, [(n,) for n in names]) == [True] * len(names)


def test_the_forkserver_starts_with_malloc_on_huge_pages_leaving_the_callers_environment():
    """glibc reads GLIBC_TUNABLES when a process starts: the server (whose forks are the workers) starts with
    xt28_sim.malloc.MALLOC_HUGE_PAGES added to the caller's tunables; the caller's environment is as it was.  In a
    process of its own (this one's server may be running already; the suite's script exports the tunable), its
    server preloading nothing (what is checked is the environment)."""
    import json
    import os
    import subprocess

    probe = ("import json, os\n"
             "from xt28_policy import parallel\n"
             "parallel.FORKSERVER_PRELOAD = ('__main__',)\n"
             "seen = parallel.Workers(2).map(os.getenv, [('GLIBC_TUNABLES',)] * 2)\n"
             "print(json.dumps([seen, os.environ.get('GLIBC_TUNABLES')]))\n")
    env = {**os.environ, "GLIBC_TUNABLES": "glibc.malloc.arena_max=2"}
    out = subprocess.run([sys.executable, "-c", probe], env=env, capture_output=True, text=True, check=True).stdout
    workers, own = json.loads(out.strip().splitlines()[-1])
    assert workers == ["glibc.malloc.arena_max=2:glibc.malloc.hugetlb=1"] * 2
    assert own == "glibc.malloc.arena_max=2"


def test_a_module_that_fails_to_import_is_left_out_with_a_warning(tmp_path, monkeypatch, capsys):
    """Not the forkserver's end (its own preload catches only ImportError): the others are imported, and the
    warning names the module and its error."""
    from xt28_policy import preload

    (tmp_path / "broken_for_preload.py").write_text("raise RuntimeError('half edited')\n")
    monkeypatch.syspath_prepend(str(tmp_path))
    monkeypatch.delitem(sys.modules, "colorsys", raising=False)
    assert preload.load(("broken_for_preload", "colorsys")) == ["broken_for_preload"]
    assert "colorsys" in sys.modules
    assert "xt28 forkserver: broken_for_preload not preloaded: RuntimeError: half edited" in capsys.readouterr().err


def test_the_trainers_workers_go_on_through_ctrl_c_where_others_pass_it_on():
    """Ctrl-C reaches the whole process group: a worker of ``Workers(ignore_interrupts=True)`` (the trainer's
    evaluations and warm start, whose session then ends at its next rollout boundary) goes on with its task; any
    other raises KeyboardInterrupt into its caller, as a plain loop would (xt28-evaluate, xt28-experiments).  In a
    process of its own that starts with SIGINT as a terminal's command does, with a forkserver of its own (a
    pytest-xdist worker's server, started earlier by another test, had workers that did not raise on a fresh clone:
    a server started while SIGINT is ignored passes that on), preloading nothing (what is checked is the signal)."""
    import json
    import signal
    import subprocess

    probe = ("import json, signal\n"
             "from xt28_policy import parallel\n"
             "parallel.FORKSERVER_PRELOAD = ('__main__',)\n"
             "interrupt = [(signal.SIGINT,)] * 2\n"
             "found = {'ignoring': parallel.Workers(2, ignore_interrupts=True).map(signal.raise_signal, interrupt)}\n"
             "try:\n"
             "    found['passing'] = parallel.Workers(2).map(signal.raise_signal, interrupt)\n"
             "except KeyboardInterrupt:\n"
             "    found['passing'] = 'KeyboardInterrupt'\n"
             "print(json.dumps(found))\n")
    out = subprocess.run([sys.executable, "-c", probe], capture_output=True, text=True, check=True, timeout=120,
                         preexec_fn=lambda: signal.signal(signal.SIGINT, signal.SIG_DFL)).stdout
    assert json.loads(out.strip().splitlines()[-1]) == {"ignoring": [None, None], "passing": "KeyboardInterrupt"}


def test_the_training_evaluation_and_the_warm_start_start_workers_that_ignore_ctrl_c(monkeypatch):
    """(A training run stopped by Ctrl-C during an evaluation ended with a traceback, its rollout lost.)"""
    import pytest

    from xt28_policy import evaluate, imitation, parallel

    seen = []

    class Recording(parallel.Workers):
        def map(self, fn, args):
            seen.append(self.ignore_interrupts)
            return [[] for _ in args]

    monkeypatch.setattr(evaluate, "Workers", Recording)
    assert evaluate.network_episodes({}, {}, 1, 0, [0, 1], workers=2) == [] and seen == [True]

    class Refused(Exception):
        pass

    def pool(**kwargs):
        seen.append(kwargs.get("initializer"))
        raise Refused

    monkeypatch.setattr(imitation, "ProcessPoolExecutor", pool)
    with pytest.raises(Refused):
        imitation.collect(1, imitation.ImitationConfig(), n_envs=2, workers=2, progress=False)
    assert seen[-1] is parallel.ignore_interrupts
