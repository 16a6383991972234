"""Bring-up: simulator, waypoint, policy and recorder nodes together, driving a route and recording it.

    xt28-bringup [--route FILE] [--terrain NAME|DEM] [--policy shipped|classical|classical:FILE.json|FILE]
                 [--out RUN.mcap] [--mode lockstep|realtime] [--processes] [--introspection] [--max-sim-s 900]

In one process (default) the four nodes share one executor (composition), built
without the parameter and type-description services unless ``--introspection``
(:func:`xt28_msgs_py.conventions.composed_node_options`); with
``--processes`` each runs as its own process (the installed console scripts,
talking over loopback, as the containers do; the policy, which starts the
lockstep loop, once the recorder has matched the other nodes' streams, and its
first command once the simulator and the recorder are matched on ``cmd``).
In lockstep the same seed gives the same recording in each mode: every message
stamped in sim time (the state streams, /clock, commands, targets, the route's
events) bit for bit; a state the heartbeat sent again is a repeat of the same
message, and the status topics are wall-time reports.  The run ends when the route is
complete, after ``--max-sim-s`` of simulated time, or on Ctrl-C or SIGTERM; the
recording is finished in every case.  Then the summary of the recording is printed
and the report figure written next to it (``xt28-report``).

Supervision (``--processes``): the nodes die with the bring-up (a parent-death
signal: SIGTERM, on which the recorder finishes its file), also when it is
SIGKILLed; a node that exits before the route is complete ends the run: the
others are given the time to act on it (the simulator's watchdog brakes the
vehicle, in lockstep once it has waited ``policy_lost_s`` for a command and
run on without one, and the recorder records it), are stopped, and the bring-up names
the node and its exit code and exits with status 1.  Exit status: 0 the route
complete (or the time up), 1 a node exited early, 2 bad input, 128 + signal
after SIGINT/SIGTERM.
"""

from __future__ import annotations

import argparse
import os
import shutil
import signal
import subprocess
import sys
import time
from dataclasses import dataclass, field
from pathlib import Path

from xt28_msgs_py.layout import CLEANUP_LIMIT_S, PARENT_PID_ENV, RESEND_S, STACKS_SIGNAL
from xt28_msgs_py.mcap_schema import RecordingError
from xt28_policy.actor import SHIPPED, SHIPPED_POLICY
from xt28_policy.errors import ExportError
from xt28_sim import constants
from xt28_sim.malloc import with_huge_pages
from xt28_sim.scan.shipped import role_name
from xt28_sim.terrain_spec import SPEC_HELP, load_terrain_spec
from xt28_waypoints.route import Xt28WaypointsError, check_on_terrain, load_route, routes_dir

#: after the policy exits early, the others run until the simulator says its watchdog has braked the vehicle,
#: at most this long beyond what that takes [s wall] (:func:`_wait_for_brake`: in realtime the watchdog brakes
#: 0.25 s of sim time after the last command; in lockstep the simulator first waits SimConfig.policy_lost_s)
CRASH_GRACE_S = 1.5
#: at the end of a --processes run: how long the policy gets to exit before the others are stopped [s] (less
#: than SimConfig.policy_lost_s)
POLICY_EXIT_WAIT_S = 1.0
#: how long a stopped node gets to exit before it is killed [s]: beyond its own clean-up limit, after which it
#: writes its stacks to its log and exits with status 1 (xt28_msgs_py.spin)
NODE_EXIT_WAIT_S = CLEANUP_LIMIT_S + 5.0
#: how long a node that has not ended gets to write its stacks to its log before it is killed [s]
STACKS_WAIT_S = 1.0
#: how long the nodes killed at the end of a stop get, all together, to be reaped [s]
REAP_WAIT_S = 5.0
#: how often a stop looks whether its nodes have exited [s]
_STOP_POLL_S = 0.05
#: the first line faulthandler's watchdog writes when a node's clean-up outlives CLEANUP_LIMIT_S (xt28_msgs_py.spin)
_WATCHDOG_HEADER = f"Timeout ({CLEANUP_LIMIT_S // 3600}:{CLEANUP_LIMIT_S // 60 % 60:02d}:{CLEANUP_LIMIT_S % 60:02d})!"

#: ``--processes``: the policy starts once the recorder has matched the simulator's and the waypoint node's
#: streams, or after this long [s wall] with a warning
RECORDER_MATCH_TIMEOUT_S = 60.0

DEFAULT_ROUTE = "forest_route.yaml"


def default_terrain() -> str:
    """The terrain the bring-up drives on by default: the shipped route terrain, by the name its manifest gives it
    (read when asked, not when this module is imported)."""
    return role_name("route")


#: The actor the bring-up drives with by default: the shipped policy (``xt28_policy/data/policy/policy.pt``).
#: ``--policy classical`` drives the same route with the classical controller, for comparison.
DEFAULT_POLICY = "shipped"


def resolve_policy(spec: str) -> str:
    """``"shipped"`` -> the path of the shipped exported actor; anything else as given."""
    if spec != SHIPPED:
        return spec
    if not SHIPPED_POLICY.is_file():
        raise ExportError(f"--policy shipped: no shipped actor at {SHIPPED_POLICY}")
    return str(SHIPPED_POLICY)


@dataclass(frozen=True)
class BringupConfig:
    """What to run: the route, the terrain, the actor, the recording and how."""

    route: Path
    terrain: str = field(default_factory=default_terrain)
    policy: str = DEFAULT_POLICY  # "shipped", "classical", "classical:FILE.json" or an exported actor file
    out: Path = Path("out/route.mcap")
    mode: str = "lockstep"
    max_sim_s: float = 900.0
    seed: int = 0
    friction: float = constants.DEFAULT_FRICTION
    load_kg: float = 0.0
    lesson: int = 4  # with terrain "": the lesson's procedural terrain
    #: one process: keep the nodes' parameter and type-description services (conventions.composed_node_options)
    introspection: bool = False


    def __post_init__(self) -> None:
        object.__setattr__(self, "policy", resolve_policy(self.policy))

    def sim_parameters(self, route=None) -> dict:
        """The sim node's parameters: the route's start and first target (``route``: already loaded)."""
        route = route if route is not None else load_route(self.route)
        start = route.start
        if start is None:
            raise Xt28WaypointsError(f"{self.route}: the route has no 'start'; add start: {{x, y, heading_deg}}")
        first = route.waypoints[0].pose
        return dict(
            mode=self.mode, lesson=self.lesson, terrain=self.terrain, seed=self.seed, max_sim_s=float(self.max_sim_s),
            friction=self.friction, load_kg=self.load_kg, start_x=start.x, start_y=start.y,
            start_heading=start.heading, target_x=first.x, target_y=first.y, target_heading=first.heading,
        )


def run_in_process(cfg: BringupConfig, progress=print, route=None, actor=None) -> dict:
    """The four nodes in one executor until the route is complete (or the time is up); returns a result dict.

    ``route``: ``cfg.route`` already loaded (None: read here, once); ``actor``: ``cfg.policy`` already loaded
    (None: the policy node loads it)."""
    import rclpy
    from diagnostic_msgs.msg import DiagnosticArray
    from rclpy.executors import SingleThreadedExecutor
    from rclpy.parameter import Parameter

    from xt28_msgs_py import conventions
    from xt28_msgs_py.recorder_node import RecorderNode
    from xt28_policy.policy_node import PolicyNode
    from xt28_sim.sim_node import SimNode
    from xt28_waypoints.waypoint_node import WaypointNode, progress_values

    cfg.out.parent.mkdir(parents=True, exist_ok=True)
    ctx = rclpy.Context()
    rclpy.init(context=ctx, domain_id=int(os.environ.get("ROS_DOMAIN_ID", "0")))
    executor = SingleThreadedExecutor(context=ctx)
    nodes = []
    status = {"complete": False, "events": []}
    try:
        def options(*params: Parameter) -> dict:
            return conventions.composed_node_options(params, introspection=cfg.introspection)

        recorder = RecorderNode(context=ctx, **options(Parameter("output", value=str(cfg.out))))
        nodes.append(recorder)
        route = route if route is not None else load_route(cfg.route)
        sim = SimNode(context=ctx, **options(*(Parameter(k, value=v) for k, v in cfg.sim_parameters(route).items())))
        nodes.append(sim)
        nodes.append(WaypointNode(context=ctx, route=route, **options(Parameter("route_file", value=str(cfg.route)))))
        policy = PolicyNode(context=ctx, actor=actor, **options(Parameter("actor", value=cfg.policy),
                                                                Parameter("command_subscribers", value=2)))
        nodes.append(policy)
        listener = rclpy.create_node("xt28_bringup", namespace=conventions.NAMESPACE, context=ctx, **options())
        nodes.append(listener)

        def on_progress(msg: DiagnosticArray) -> None:
            values = progress_values(msg)
            if values.get("event") and values["event"] not in status["events"]:
                status["events"].append(values["event"])
                progress(
                    f"xt28-bringup: waypoint {values['event']} at "
                    f"t={sim.core.steps * constants.RATES.control_dt_s:.1f} s "
                    f"({values.get('reached', '?')} reached, {values.get('missed', '?')} missed)"
                )
            status["complete"] = values.get("complete") == "true"

        listener.create_subscription(
            DiagnosticArray, conventions.TOPIC_ROUTE_PROGRESS, on_progress, conventions.PROGRESS_QOS
        )
        for node in nodes:
            executor.add_node(node)
        wall = time.perf_counter()
        try:
            while not status["complete"] and not sim.core.time_up and not STOP.name:  # (max_sim_s: it stops)
                executor.spin_once(timeout_sec=0.05)
            if STOP.name:
                status["interrupted"] = STOP.name
                progress(f"xt28-bringup: {STOP.name}; finishing the recording")
            # the run ends here: no command and no state after it (the simulator and the policy leave the
            # executor), then the last progress and status messages reach the recorder
            sim._publish_status()
            for node in (policy, sim):
                executor.remove_node(node)
            for _ in range(50):
                executor.spin_once(timeout_sec=0.01)
        except KeyboardInterrupt as e:
            status["interrupted"] = _signal_name(e)
            progress(f"xt28-bringup: {status['interrupted']}; finishing the recording")
        except Exception as exc:  # a node's callback raised: name it, brake the vehicle, finish the recording
            name = _raising_node(exc, nodes)
            status["crashed"] = (name, f"{type(exc).__name__}: {' '.join(str(exc).split())}"[:300])
            progress(f"xt28-bringup: node '{name}' raised {status['crashed'][1]}; finishing the recording")
            if name != sim.get_name():  # (the policy leaves too: no command may release the brake)
                _brake_after_crash(executor, sim, [n for n in nodes if n.get_name() in (name, policy.get_name())])
        status.update(steps=sim.core.steps, wall_s=time.perf_counter() - wall)
    finally:
        for node in reversed(nodes):
            if node in executor.get_nodes():
                executor.remove_node(node)
            node.destroy_node()  # the recorder finishes its file here
        rclpy.try_shutdown(context=ctx)
        if nodes and nodes[0].recorder.failed:  # (the recorder is the first node: a full disk)
            status["recording_error"] = _unfinished(cfg.out, nodes[0].recorder.failed)
    return status


def _unfinished(out: Path, why: str = "") -> str:
    from xt28_msgs_py.mcap_record import recover_hint

    return f"{out} is unfinished{f' ({why})' if why else ''}; {recover_hint(out)}"


def _raising_node(exc: BaseException, nodes: list) -> str:
    """The name of the node whose method raised ``exc`` (the deepest frame of one of ``nodes``), or "?"."""
    name, tb = "?", exc.__traceback__
    while tb is not None:
        owner = tb.tb_frame.f_locals.get("self")
        if any(owner is node for node in nodes):
            name = owner.get_name()
        tb = tb.tb_next
    return name


def _brake_after_crash(executor, sim, crashed: list) -> None:
    """After a node other than the simulator raised: the crashed node leaves the executor and the simulator
    runs on without commands until its watchdog has braked the vehicle (as with a crashed node process), every
    state recorded."""
    for node in crashed:
        executor.remove_node(node)
    for _ in range(sim.config.periods_to_brake):
        sim.run_on_without_command()
        for _ in range(3):
            executor.spin_once(timeout_sec=0.01)
    for _ in range(10):
        executor.spin_once(timeout_sec=0.01)


def _wait_for_brake(sim_log: Path, sim_proc, cfg: BringupConfig, before: str) -> None:
    """After the policy exited: until the simulator's log says its watchdog has braked the vehicle, and the
    recorder has had a moment for those states, or a signal.  Realtime: the watchdog's own line (it brakes 0.25 s
    of sim time after the last command), at most :data:`CRASH_GRACE_S` beyond the watchdog's log throttle (a trip
    logged less than ``WATCHDOG_LOG_EVERY_S`` before is not logged again).  Lockstep: the line that says it ran on
    without commands until braked (it first waits ``policy_lost_s`` for an answer), at most as long as that takes
    (``SimConfig.run_on_wall_s``) and the grace.  ``before``: the simulator's log as read before the policy's
    exit was seen (a line written since counts, however soon after the exit it came)."""
    from xt28_sim.sim_core import SimConfig
    from xt28_sim.sim_node import RAN_ON_LOG, WATCHDOG_LOG, WATCHDOG_LOG_EVERY_S

    lockstep = cfg.mode == "lockstep"
    braked_line = RAN_ON_LOG if lockstep else WATCHDOG_LOG
    seen = before.count(braked_line)
    end = time.perf_counter() + CRASH_GRACE_S + (SimConfig().run_on_wall_s if lockstep else WATCHDOG_LOG_EVERY_S)
    while time.perf_counter() < end and sim_proc.poll() is None and not STOP.name:
        if _text(sim_log).count(braked_line) > seen:
            time.sleep(0.5)  # the last states reach the recorder
            return
        time.sleep(0.05)


def run_processes(cfg: BringupConfig, progress=print, route=None) -> dict:
    """Each node as its own process (the installed executables) on loopback; the same ending rules.

    Each process logs to ``<out>.<node>.log`` beside the recording.  ``route``: ``cfg.route`` already loaded
    (the waypoint process reads the file itself).
    """
    cfg.out.parent.mkdir(parents=True, exist_ok=True)
    nodes = _NodeProcesses(cfg, route)
    wall = time.perf_counter()
    complete, interrupted, exited = False, None, {}
    try:
        _start_in_order(nodes, progress)
        complete, interrupted, exited = _watch(nodes, cfg, progress, wall)
    except KeyboardInterrupt as e:
        interrupted = _signal_name(e)
        progress(f"xt28-bringup: {interrupted}; finishing the recording")
    finally:
        nodes.stop()
    return _processes_result(cfg, nodes, complete, interrupted, exited, wall)


def _ros_args(params: dict) -> list[str]:
    """``params`` as a node's command-line parameters (YAML values: strings quoted, an empty one too)."""
    out = ["--ros-args"]
    for k, v in params.items():
        value = f"'{v}'" if isinstance(v, str) else str(v).lower() if isinstance(v, bool) else repr(v)
        out += ["-p", f"{k}:={value}"]
    return out


class _NodeProcesses:
    """The four nodes of a ``--processes`` bring-up: started (the installed executable, else ``python -m``),
    each logging to ``<out>.<node>.log`` and watching for this process to go, and stopped in order."""

    def __init__(self, cfg: BringupConfig, route=None):
        from xt28_msgs_py.conventions import fastdds_env

        self.commands = {  # node: (installed executable, its module, parameters)
            "recorder": ("recorder_node", "xt28_msgs_py.recorder_node", {"output": str(cfg.out)}),
            "sim": ("sim_node", "xt28_sim.sim_node", cfg.sim_parameters(route)),
            "waypoints": ("waypoint_node", "xt28_waypoints.waypoint_node", {"route_file": str(cfg.route)}),
            # the policy starts the (lockstep) loop: its first command waits for the simulator and the recorder
            "policy": ("policy_node", "xt28_policy.policy_node", {"actor": cfg.policy, "command_subscribers": 2}),
        }
        self.logs = {name: cfg.out.with_suffix(f".{name}.log") for name in self.commands}
        self.procs: dict[str, subprocess.Popen] = {}
        self.killed: list[str] = []  # the nodes that did not exit within NODE_EXIT_WAIT_S of their stop
        # (the nodes also watch for this process to go; and are matched at once, not at the next announcement)
        # (the nodes' malloc on huge pages: the simulator builds its height field faster, xt28_sim.malloc)
        self._env = with_huge_pages({**os.environ, PARENT_PID_ENV: str(os.getpid()), **fastdds_env(os.environ)})

    def start(self, name: str) -> None:
        exe, module, params = self.commands[name]
        bindir = Path(sys.executable).parent
        installed = shutil.which(exe) or (str(bindir / exe) if (bindir / exe).is_file() else None)
        command = [installed] if installed else [sys.executable, "-m", module]
        with open(self.logs[name], "w") as log:
            # (a process group of its own: a terminal's Ctrl-C reaches the bring-up alone, which stops the nodes
            # in order, each once; in the terminal's group each node got it too, at once, and then the bring-up's
            # own SIGINT in the middle of its clean-up.  The same session, so the same autogroup: a niced
            # bring-up's nodes give way with it, where sessions of their own would weigh as one session each)
            self.procs[name] = subprocess.Popen([*command, *_ros_args(params)], stdout=log,
                                                stderr=subprocess.STDOUT, preexec_fn=_die_with_parent, env=self._env,
                                                process_group=0)

    def exited(self) -> dict[str, int]:
        """The nodes that have exited: name -> exit status."""
        return {n: p.returncode for n, p in self.procs.items() if p.poll() is not None}

    def stop(self) -> None:
        """The policy first (in lockstep no command, no further state), then the others, the recorder last; the
        others go once the policy has exited or after POLICY_EXIT_WAIT_S (a slow clean-up: its spin has ended
        at the signal, and a lockstep simulator left waiting for policy_lost_s would run on without it)."""
        signalled: set[str] = set()
        _stop(self.procs, ["policy"], signalled, POLICY_EXIT_WAIT_S, killed=None)
        _stop(self.procs, ["waypoints", "sim"], signalled, NODE_EXIT_WAIT_S, self.killed)
        _stop(self.procs, ["recorder"], signalled, NODE_EXIT_WAIT_S, self.killed)
        _stop(self.procs, ["policy"], signalled, NODE_EXIT_WAIT_S, self.killed)  # (its clean-up, if still at it)


def _start_in_order(nodes: _NodeProcesses, progress) -> None:
    """Recorder and waypoint node, then the simulator, then the policy (which starts the lockstep loop), each
    once the recorder has matched the streams before it: the same recording whatever the start-up timing.
    A signal or a node that exited ends the start-up (and then the watch ends the run)."""
    from xt28_msgs_py import conventions

    def resolved(*topics: str) -> tuple[str, ...]:
        return tuple(conventions.resolved(t) for t in topics)

    # what the recorder must have matched before the next node starts: the waypoint node's streams before the
    # simulator runs (so that its start-up target is always recorded, and no target for a state comes first),
    # the simulator's before the policy starts the loop (a recorder matched late would miss the first states)
    steps = ((("recorder", "waypoints"), resolved(conventions.TOPIC_TARGET, conventions.TOPIC_ROUTE_PROGRESS),
              "the simulator"),
             (("sim",), resolved(conventions.TOPIC_CLOCK, conventions.TOPIC_JOINT_STATES, conventions.TOPIC_IMU,
                                 conventions.TOPIC_ODOM, conventions.TOPIC_WHEEL_CONTACT,
                                 conventions.TOPIC_ELEVATION), "the policy"))
    for names, streams, then in steps:
        if STOP.name or nodes.exited():
            break
        for name in names:
            nodes.start(name)
        unmatched = _wait_for_recorder(nodes.logs["recorder"], nodes.procs, streams, RECORDER_MATCH_TIMEOUT_S)
        if unmatched and not nodes.exited():
            progress(f"xt28-bringup: warning: the recorder has not matched {', '.join(unmatched)} after "
                     f"{RECORDER_MATCH_TIMEOUT_S:g} s; starting {then} anyway")
    if not STOP.name and not nodes.exited():
        nodes.start("policy")


def _watch(nodes: _NodeProcesses, cfg: BringupConfig, progress, wall: float) -> tuple[bool, str | None, dict]:
    """From the start-up (at ``wall``, perf_counter) until the route is complete, the sim time is up, a signal,
    or a node exits (then, after the policy, until the simulator's watchdog has braked the vehicle); (complete,
    the signal's name, the exited nodes: name -> (exit status, what a node that ended itself said last))."""
    # the sim stops itself after max_sim_s of sim time; the wall limit only guards against a stalled stack
    wall_limit_s = 120.0 + 20.0 * cfg.max_sim_s
    while time.perf_counter() - wall < wall_limit_s:
        if STOP.name:
            progress(f"xt28-bringup: {STOP.name}; finishing the recording")
            return False, STOP.name, {}
        if "route complete" in _text(nodes.logs["waypoints"]):
            return True, None, {}
        sim_log = _text(nodes.logs["sim"])
        if "sim time limit reached" in sim_log:
            time.sleep(0.5)  # the last messages reach the recorder
            return False, None, {}
        exited = nodes.exited()
        if exited:
            said = ", ".join(f"{n} exited with code {rc}" for n, rc in exited.items())
            if "policy" in exited and "sim" in nodes.procs and "sim" not in exited:
                progress(f"xt28-bringup: {said}; stopping the others once the simulator's watchdog has braked "
                         "the vehicle")
                _wait_for_brake(nodes.logs["sim"], nodes.procs["sim"], cfg, before=sim_log)
            else:  # (the policy stops first, and the simulator's watchdog brakes before it is stopped)
                progress(f"xt28-bringup: {said}; stopping the others")
            # (what a node that ended itself said last: its error; a killed one's last line is any line)
            return False, None, {n: (rc, _last_line(nodes.logs[n]) if rc > 0 else "") for n, rc in exited.items()}
        time.sleep(0.05)
    return False, None, {}


def _processes_result(cfg: BringupConfig, nodes: _NodeProcesses, complete: bool, interrupted: str | None,
                      exited: dict, wall: float) -> dict:
    """What :func:`run_processes` returns, the recording read back (``recording_error`` where it cannot be
    read, as after a full disk, or is unfinished); ``wall_s`` from ``wall`` (perf_counter) to the read."""
    from xt28_msgs_py.run_log import load_run

    result = {"complete": complete, "returncodes": {n: p.returncode for n, p in nodes.procs.items()},
              "exited": exited, "interrupted": interrupted, "killed": list(nodes.killed)}
    try:
        run = load_run(cfg.out)
    except (RecordingError, OSError) as e:  # (a recorder that could not write it: a full disk, no such file)
        return {**result, "wall_s": time.perf_counter() - wall, "messages": 0, "steps": 0,
                "recording_error": f"not readable: {e}"}
    result["wall_s"] = time.perf_counter() - wall
    return {**result, "messages": sum(run.counts.values()), "steps": run.counts.get("/xt28/cmd", 0),
            **({} if run.finished else {"recording_error": _unfinished(cfg.out)})}


def _unclean_stops(result: dict, out: Path) -> dict[str, str]:
    """The nodes of a --processes run (recording ``out``, the logs beside it) that did not end cleanly when they
    were stopped: name -> what happened."""
    found = {}
    for name, rc in (result.get("returncodes") or {}).items():
        if name in (result.get("exited") or {}) or rc == 0:
            continue
        log = out.with_suffix(f".{name}.log")
        if name in (result.get("killed") or ()):
            found[name] = (f"did not exit within {NODE_EXIT_WAIT_S:g} s of being stopped (SIGTERM sent again every "
                           f"{RESEND_S:g} s) and was killed; its threads' stacks are in its log")
        elif rc == -STACKS_SIGNAL:
            found[name] = "ended on the stacks signal: it hung outside its node's run, where no stacks are written"
        elif rc == 1 and _WATCHDOG_HEADER in _text(log):
            found[name] = (f"exited with code 1 when stopped: its clean-up took over {CLEANUP_LIMIT_S} s; its threads' "
                           "stacks are in its log")
        else:
            found[name] = f"exited with code {rc} when stopped (see its log)"
    return found


def _text(log: Path) -> str:
    """A node's log so far ("" before the node has started)."""
    try:
        return log.read_text(errors="replace")
    except FileNotFoundError:
        return ""


def _last_line(log: Path) -> str:
    """The last line a node wrote (what a node that exited said of it, e.g. its one-line error)."""
    lines = [line.strip() for line in _text(log).splitlines() if line.strip()]
    return lines[-1][:300] if lines else ""


def _stop(procs: dict, names: list[str], signalled: set[str], wait_s: float, killed: list[str] | None) -> None:
    """SIGINT to the named processes still running and not ``signalled`` yet (added to it), then wait up to
    ``wait_s`` for all of them together, sending each one still there SIGTERM every RESEND_S (a node under load
    was seen to miss its SIGINT; one already ending takes another as the first); with a ``killed`` list: those
    still there after that are asked for their threads' stacks (STACKS_SIGNAL: they go to their logs), SIGKILLed
    after STACKS_WAIT_S, reaped (their exit status then -9) and named in the list."""
    for name in names:
        proc = procs.get(name)
        if proc is not None and proc.poll() is None and name not in signalled:
            proc.send_signal(signal.SIGINT)
            signalled.add(name)
    waiting = [name for name in names if procs.get(name) is not None]
    start = time.monotonic()
    end, resend = start + wait_s, start + RESEND_S
    while True:
        waiting = [name for name in waiting if procs[name].poll() is None]
        now = time.monotonic()
        if not waiting or now >= end:
            break
        if now >= resend:
            for name in waiting:
                procs[name].send_signal(signal.SIGTERM)
            resend = now + RESEND_S  # (after a stall: one resend, not a burst to catch up)
        time.sleep(min(_STOP_POLL_S, max(0.0, min(resend, end) - now)))
    if killed is None or not waiting:
        return
    for name in waiting:
        procs[name].send_signal(STACKS_SIGNAL)
    end = time.monotonic() + STACKS_WAIT_S
    while time.monotonic() < end and any(procs[name].poll() is None for name in waiting):
        time.sleep(_STOP_POLL_S)
    for name in waiting:
        proc = procs[name]
        if proc.poll() is None:
            proc.kill()
            killed.append(name)
    end = time.monotonic() + REAP_WAIT_S
    for name in waiting:
        try:
            procs[name].wait(timeout=max(0.0, end - time.monotonic()))
        except subprocess.TimeoutExpired:  # (in uninterruptible sleep: reaped when it can be)
            pass


def _wait_for_recorder(log: Path, procs: dict, topics: tuple[str, ...], timeout_s: float) -> list[str]:
    """Wait until the recorder's log says it matched each of ``topics`` (or a node exited, or the time is up);
    the topics still unmatched."""
    end = time.perf_counter() + timeout_s
    while True:
        matched = {t for line in _text(log).splitlines() if "]: matched " in line
                   for t in line.split("]: matched ", 1)[1].split(", ")}
        missing = [t for t in topics if t not in matched]
        if not missing or time.perf_counter() > end or any(p.poll() is not None for p in procs.values()) \
                or STOP.name:
            return missing
        time.sleep(0.05)


def _die_with_parent() -> None:
    """In a child, before exec: SIGTERM when the bring-up dies, however it dies (Linux; elsewhere nothing)."""
    try:
        import ctypes

        libc = ctypes.CDLL("libc.so.6", use_errno=True)
        libc.prctl(1, signal.SIGTERM)  # PR_SET_PDEATHSIG
    except OSError:
        pass


def _signal_name(interrupt: KeyboardInterrupt) -> str:
    return str(interrupt.args[0]) if interrupt.args else "SIGINT"


class _StopSignal:
    """The signal that asked the bring-up to stop (set by its handler, read by the run loops).

    A handler that raised (as Python's default for SIGINT does) could land inside rclpy's conversion of a
    message and surface as a RuntimeError instead of an interrupt; the loops check this flag instead."""

    name: str | None = None

    def __call__(self, signum: int, _frame) -> None:
        self.name = signal.Signals(signum).name


STOP = _StopSignal()


def _check_output(out: Path) -> None:
    """The recording can be written at ``out`` (checked before any node starts: the recorder would fail there)."""
    if out.is_dir():
        raise OSError(f"--out {out} is a folder; give the path of the .mcap file to write")
    try:
        out.parent.mkdir(parents=True, exist_ok=True)
    except OSError as e:
        raise OSError(f"--out {out}: its folder cannot be made: {e.strerror or e}") from None
    if not os.access(out.parent, os.W_OK) or (out.exists() and not os.access(out, os.W_OK)):
        raise OSError(f"--out {out} cannot be written (permissions)")


def _check_route_on_terrain(route, cfg: BringupConfig) -> None:
    """The route's poses must lie on the terrain the simulator will build (checked before any node starts)."""
    from xt28_sim.lessons import get_lesson

    terrain = load_terrain_spec(cfg.terrain)
    if terrain is None:  # the lesson's procedural terrain, of the simulator's terrain seed (left at its default)
        from xt28_sim.sim_core import SimConfig

        terrain = get_lesson(cfg.lesson).seeded_terrain(SimConfig().terrain_seed)  # (the simulator's env takes it)
    check_on_terrain(route, terrain.extent, where=f"terrain '{cfg.terrain or f'lesson {cfg.lesson}'}'")


def main(argv: list[str] | None = None) -> int:
    parser = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    parser.add_argument("--route", type=Path, default=routes_dir() / DEFAULT_ROUTE, help="route file")
    parser.add_argument("--terrain", default=default_terrain(),
                        help=f"the terrain: {SPEC_HELP}")
    parser.add_argument("--policy", default=DEFAULT_POLICY,
                        help="'shipped' (default: the shipped PPO actor), 'classical' (the classical controller), "
                             "'classical:FILE.json' (configured by a JSON object of ClassicalConfig fields) "
                             "or an exported actor file")
    parser.add_argument("--out", type=Path, default=Path("out/route.mcap"), help="MCAP recording to write")
    parser.add_argument("--mode", choices=("lockstep", "realtime"), default="lockstep")
    parser.add_argument("--processes", action="store_true", help="one process per node instead of one executor")
    parser.add_argument("--introspection", action="store_true",
                        help="one process: keep the nodes' parameter and type-description services (ros2 param, "
                             "type tools; each node run as its own process always has them); a slower lockstep "
                             "loop: each executor wait carries every service")
    parser.add_argument("--max-sim-s", type=float, default=900.0, help="stop after this much simulated time [s]")
    parser.add_argument("--seed", type=int, default=0)
    args = parser.parse_args(argv)
    os.environ.setdefault("AMENT_PREFIX_PATH", sys.prefix)
    try:
        cfg = BringupConfig(route=args.route, terrain=args.terrain, policy=args.policy,
                            out=args.out, mode=args.mode, max_sim_s=args.max_sim_s, seed=args.seed,
                            introspection=args.introspection)
        _check_output(cfg.out)
        route = load_route(cfg.route)
        _check_route_on_terrain(route, cfg)
        from xt28_policy.actor import load_actor

        actor = load_actor(cfg.policy)  # a broken actor file fails here, before any node starts
        print(f"xt28-bringup: route '{route.name}' ({len(route)} waypoints) on terrain '{cfg.terrain}', "
              f"actor {cfg.policy}, {cfg.mode}, recording to {cfg.out}", flush=True)
        STOP.name = None
        # SIGTERM and SIGINT (Ctrl-C) finish the recording: the run loops stop at the flag
        previous = {sig: signal.signal(sig, STOP) for sig in (signal.SIGTERM, signal.SIGINT)}
        try:
            if args.processes:  # (each node's process reads its files itself)
                result = run_processes(cfg, route=route)
            else:
                result = run_in_process(cfg, route=route, actor=actor)
        except KeyboardInterrupt as e:  # (a caller's own handler)
            result = {"interrupted": _signal_name(e)}
        finally:
            for sig, handler in previous.items():
                signal.signal(sig, handler)
    except (Xt28WaypointsError, RecordingError, OSError, ValueError) as exc:  # (file errors are ValueErrors)
        print(f"xt28-bringup: error: {' '.join(str(exc).split())}", file=sys.stderr)
        return 2
    for name, why in _unclean_stops(result, cfg.out).items():  # (whatever else ended the run)
        print(f"xt28-bringup: warning: node '{name}' {why} ({cfg.out.with_suffix(f'.{name}.log')})", file=sys.stderr)
    recording = (f"the recording: {result['recording_error']}" if result.get("recording_error")
                 else f"recording finished: {cfg.out}")
    said = " ".join(str(v) for v in (result.get("crashed") or ())) + str(result.get("exited") or "")
    if result.get("recording_error") and "xt28-mcap-recover" in said:  # (the recorder said what to do already)
        recording = f"the recording {cfg.out} is unfinished"
    if result.get("interrupted"):
        name = result["interrupted"]
        print(f"xt28-bringup: stopped by {name}; {recording}", flush=True)
        return 128 + int(getattr(signal, name, signal.SIGINT))
    if result.get("crashed"):
        name, what = result["crashed"]
        print(f"xt28-bringup: error: node '{name}' raised {what} before the route was complete; the vehicle "
              f"braked, {recording}", file=sys.stderr)
        return 1
    if result.get("exited"):
        nodes = ", ".join(f"'{n}' exited with code {rc}" + (f" ({said})" if said else "")
                          for n, (rc, said) in result["exited"].items())
        print(f"xt28-bringup: error: node {nodes} before the route was complete; the others were stopped, "
              f"{recording} (logs beside it)", file=sys.stderr)
        return 1
    print(
        f"xt28-bringup: {'route complete' if result['complete'] else 'route NOT complete'} "
        f"after {result.get('steps', 0) * constants.RATES.control_dt_s:.1f} s simulated, {result['wall_s']:.1f} s wall"
    )
    from xt28_policy import recording_report as report

    # the route as loaded above, the terrain from this process's cache (terrain_spec): neither is read again
    return report.report_run(cfg.out, load_terrain_spec(cfg.terrain), route)


if __name__ == "__main__":
    raise SystemExit(main())
