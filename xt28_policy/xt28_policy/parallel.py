"""Where independent tasks run: in this process, a local process pool, or Ray tasks (this machine or a cluster).

The experiments and the evaluation cut their episodes into tasks whose results
do not depend on where or in which order they run (an episode's numbers depend
on its seed, start and target only), so each backend gives the same numbers:

* ``Workers(n)``: ``n`` local processes (``forkserver``, :func:`forkserver`; 1: in this process);
* ``Workers(n, ray="")``: Ray started embedded on this machine (``n`` CPUs);
* ``Workers(ray="auto" | "ray://HOST:10001" | "HOST:6379")``: join a running
  Ray cluster (``ray start --head`` ...); its CPUs decide how many run at once.

A Ray worker that dies while it runs a task (killed, out of memory, its node
lost) has the task run again from its start by Ray (``RAY_TASK_RETRIES``
times); a task returns all its results at once, so none is lost and none is
counted twice.  The workers import the ``xt28_*`` packages themselves: on a
cluster every node needs the project installed (the container image does).
"""

from __future__ import annotations

import contextlib
import multiprocessing.forkserver as mp_forkserver
import os
import signal
import threading
from collections import Counter
from collections.abc import Callable, Iterator, Sequence
from concurrent.futures import ProcessPoolExecutor
from dataclasses import dataclass
from multiprocessing import context, get_context
from typing import Any

from xt28_policy.errors import Xt28PolicyError

#: times Ray runs a task again after its worker died (system failures; an exception in the task is not retried)
RAY_TASK_RETRIES = 3
#: how a training driver talks to its envs' Ray actors by default, and every way it can
#: (:mod:`xt28_policy.ray_vec_env`)
DEFAULT_RAY_TRANSPORT = "socket"
RAY_TRANSPORTS = (DEFAULT_RAY_TRANSPORT, "calls", "compiled")
#: Ray starts its workers at nice 15 (``RAY_worker_niceness``), so that on a busy machine the episodes and the
#: training envs in them wait behind every other process: beside two busy processes on 2 cores a Ray VecEnv of
#: three envs took more than 140 s to be made (18 s at 0).  An embedded Ray runs them at the caller's priority,
#: as the local process pool does, unless the variable is set; a cluster's nodes take it from their ``ray start``
#: environment (docker/compose.ray.yaml sets it).
RAY_NICENESS_ENV, RAY_WORKER_NICENESS = "RAY_worker_niceness", "0"


#: what the forkserver imports when a process first starts worker processes (``__main__``: multiprocessing's own
#: default; :mod:`xt28_policy.preload`: torch, SB3 and the env, each left out with a warning if it fails)
FORKSERVER_PRELOAD = ("__main__", "xt28_policy.preload")


def forkserver() -> context.ForkServerContext:
    """multiprocessing's ``forkserver`` context, its server running (started here if it is not), preloading
    :data:`FORKSERVER_PRELOAD`, with glibc's malloc on huge pages (:func:`xt28_sim.malloc.with_huge_pages`: glibc
    reads that when a process starts, and the workers are forked from the server); every local worker process of
    the package is started through it."""
    ctx = get_context("forkserver")
    ctx.set_forkserver_preload(list(FORKSERVER_PRELOAD))  # (read when the server starts; later calls change nothing)
    _ensure_server_with_huge_pages()
    return ctx


_server_lock = threading.Lock()
_server_started_by: int | None = None  # the process that started the server through here


def _ensure_server_with_huge_pages() -> None:
    """Start the forkserver if it is not running, with :data:`xt28_sim.malloc.MALLOC_HUGE_PAGES` in its environment
    (this process's own environment as it was afterwards).  Once per process: the environment is changed only for
    the start (a server that died is started again by multiprocessing itself, without the tunable)."""
    global _server_started_by
    with _server_lock:
        if _server_started_by == os.getpid():
            return
        with _huge_pages_while_starting():
            mp_forkserver.ensure_running()
        _server_started_by = os.getpid()


_environ_lock = threading.Lock()  # (two starts at once in two threads would each take the other's change as theirs)


@contextlib.contextmanager
def _huge_pages_while_starting() -> Iterator[None]:
    """This process's environment with :data:`xt28_sim.malloc.MALLOC_HUGE_PAGES` added while the processes that
    are started inside it take it (the forkserver, an embedded Ray's raylet and so its workers), then as it was."""
    from xt28_sim.malloc import TUNABLES_ENV, with_huge_pages

    with _environ_lock:
        before = os.environ.get(TUNABLES_ENV)
        os.environ[TUNABLES_ENV] = with_huge_pages(os.environ)[TUNABLES_ENV]
        try:
            yield
        finally:
            if before is None:
                os.environ.pop(TUNABLES_ENV, None)
            else:
                os.environ[TUNABLES_ENV] = before


class ParallelError(Xt28PolicyError, RuntimeError):
    """Ray is not installed, or the cluster cannot be reached."""


@dataclass(frozen=True)
class Workers:
    """How many tasks run at once, and where (see the module docstring).

    Attributes:
        n: local processes, or the CPUs of an embedded Ray; with a cluster address: ignored.
        ray: None (no Ray), "" (Ray embedded on this machine) or a cluster address.
        ignore_interrupts: the local processes ignore SIGINT (:func:`ignore_interrupts`): for the tasks of a
            trainer, which ends its session at its next rollout boundary on a signal.
    """

    n: int = 1
    ray: str | None = None
    ignore_interrupts: bool = False

    def __post_init__(self) -> None:
        if not (isinstance(self.n, int) and self.n >= 1):
            raise ParallelError(f"workers must be an int >= 1, got {self.n!r}")

    @property
    def parallel(self) -> int:
        """How many tasks can run at once (with Ray: the CPUs the cluster has)."""
        if self.ray is None:
            return self.n
        connect(self.ray, self.n)
        import ray

        return max(1, int(ray.cluster_resources().get("CPU", 1)))

    def describe(self) -> str:
        if self.ray is None:
            return f"{self.n} local process{'es' if self.n > 1 else ''}"
        return f"Ray {'embedded' if self.ray == '' else 'at ' + self.ray}, {self.parallel} CPUs"

    def map(self, fn: Callable[..., Any], args: Sequence[tuple]) -> list[Any]:
        """``[fn(*a) for a in args]``, run by this backend; results in the order of ``args``.

        ``fn`` must be a module-level function (pickled by reference) and its arguments picklable.
        """
        args = list(args)
        if self.ray is not None:
            return ray_map(fn, args, self.ray, self.n)
        if self.n <= 1 or len(args) <= 1:
            return [fn(*a) for a in args]
        initializer = ignore_interrupts if self.ignore_interrupts else None
        with ProcessPoolExecutor(min(self.n, len(args)), mp_context=forkserver(), initializer=initializer) as pool:
            return list(pool.map(fn, *zip(*args, strict=True)))


def ignore_interrupts() -> None:
    """A worker process's initializer: SIGINT ignored.  Ctrl-C in a terminal reaches the whole foreground process
    group; a trainer takes it as "end this session at the next rollout boundary, state saved"
    (:class:`xt28_policy.stop.StopRequest`), so the workers it started (its evaluations', its warm start's) go on
    with their tasks instead of raising KeyboardInterrupt into it (the run then stopped with a traceback, its last
    rollout lost)."""
    signal.signal(signal.SIGINT, signal.SIG_IGN)


def connect(address: str, cpus: int | None = None) -> None:
    """Start Ray embedded (``address`` "") or join a cluster, once per process."""
    try:
        import ray
    except ImportError as e:  # (it is in requirements.txt; a trimmed install may lack it)
        raise ParallelError("--ray needs the ray package (pip install -r requirements.txt)") from e
    if ray.is_initialized():
        return
    # (embedded, the workers inherit this process's environment: they import the xt28 packages as it does)
    kwargs: dict[str, Any] = dict(include_dashboard=False, log_to_driver=False, configure_logging=False)
    if address == "":
        kwargs.update(num_cpus=cpus or os.cpu_count() or 1)
        os.environ.setdefault(RAY_NICENESS_ENV, RAY_WORKER_NICENESS)  # (read by the raylet ray.init starts)
        temp = os.environ.get("XT28_RAY_TMPDIR")
        if temp:
            kwargs["_temp_dir"] = temp
    else:
        kwargs["address"] = address
    # embedded: the raylet ray.init starts, and so every worker it starts, with glibc's malloc on huge pages (a
    # cluster's nodes take their tunables from their own environment: the image sets them)
    try:
        with _huge_pages_while_starting() if address == "" else contextlib.nullcontext():
            ray.init(**kwargs)
    except Exception as e:  # ConnectionError, TimeoutError, ValueError (bad address), ...
        where = "embedded" if address == "" else f"at '{address}'"
        raise ParallelError(f"Ray {where} cannot be started or reached: {' '.join(str(e).split())[:300]}") from e


def ray_map(fn: Callable[..., Any], args: list[tuple], address: str, cpus: int | None = None) -> list[Any]:
    """Each call of ``fn`` as a Ray task (one CPU, retried after a worker's death); results in order.

    An argument object that several calls share (the actor, an episode group's env spec with its terrain's DEM)
    goes into Ray's object store once, not serialised with every task (:func:`shared_once`)."""
    connect(address, cpus)
    import ray

    remote = ray.remote(num_cpus=1, max_retries=RAY_TASK_RETRIES)(_then_free_worlds).options(name=fn.__name__)
    return ray.get([remote.remote(fn, *a) for a in shared_once(args, ray.put)])


_SCALARS = (bool, int, float, complex, str, bytes, type(None))


def shared_once(args: list[tuple], put: Callable[[Any], Any]) -> list[tuple]:
    """``args`` with each argument object that appears in more than one call (the same object, not an equal one)
    replaced by ``put(object)``, called once per object; small values (numbers, strings, None) are left as they
    are.  Ray passes a top-level ``ray.put`` reference to the task as the object itself."""
    uses = Counter(id(x) for call in args for x in call if not isinstance(x, _SCALARS))
    refs: dict[int, Any] = {}
    out = []
    for call in args:
        replaced = []
        for x in call:
            if uses.get(id(x), 0) > 1:
                if id(x) not in refs:
                    refs[id(x)] = put(x)
                x = refs[id(x)]
            replaced.append(x)
        out.append(tuple(replaced))
    return out


def _then_free_worlds(fn: Callable[..., Any], *args: Any) -> Any:
    """``fn(*args)`` in a Ray worker, then the worlds its closed envs left for reuse disconnected: Ray keeps its
    workers between tasks, idle, and a kept world of a lesson holds ~300 MB (``xt28_sim.world.open_world``)."""
    try:
        return fn(*args)
    finally:
        from xt28_sim import world

        world.clear_pool()


def shutdown() -> None:
    """Disconnect from Ray (and stop an embedded instance), if connected."""
    try:
        import ray
    except ImportError:
        return
    if ray.is_initialized():
        ray.shutdown()
