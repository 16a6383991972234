"""The Jazzy ``main`` of every node of the stack, written once.

``rclpy.init``, build the node, ``spin`` until Ctrl-C or an external shutdown,
then the node's own clean-up, ``destroy_node`` and ``rclpy.try_shutdown`` in
``finally``.  A configuration error the node declares fatal is printed as one
line naming the program and exits with status 2.

On SIGUSR1 (:data:`~xt28_msgs_py.layout.STACKS_SIGNAL`) a node writes every
thread's Python stack to stderr and goes on (faulthandler's C handler, which
needs no GIL): what ``xt28-bringup`` asks of a node that has not ended when it
is stopped, before it kills it.

A node started by a supervisor that sets ``XT28_PARENT_PID`` to its own pid
(``xt28-bringup --processes``) also ends itself, as on SIGTERM, once that
process is gone: beside the parent-death signal the supervisor asks the kernel
for, which one forest-route run in about ten was seen to miss (its waypoint
node kept spinning, orphaned, and ended at once on a SIGTERM sent by hand).

A node's clean-up (its ``on_exit``, ``destroy_node``, rclpy's shutdown) has
:data:`CLEANUP_LIMIT_S` once the node is ending: then faulthandler's watchdog
(a C thread, which needs no GIL) writes every thread's Python stack to stderr,
the node's log, and ends the process with status 1, so that a hung clean-up
says where it hung; the kernel's SIGALRM, whose default action needs no
Python, stands 2 s behind it.  A node whose supervisor is gone has as long
from the moment its watch finds it gone.  A waypoint node under the test suite's load
was found still alive ten minutes after its supervisor was SIGKILLed, spinning
at half a core inside rclpy's ``Node.destroy_node`` (``destroy_when_not_in_use``,
DDS's tear-down) with the GIL held, so that no Python thread of it could act;
others, under the suite's load, did not end within 20-25 s of their SIGINT,
their logs showing no clean-up begun (so ``xt28-bringup`` sends a stopped node
SIGTERM again every :data:`~xt28_msgs_py.layout.RESEND_S`, and asks for its
stacks before it kills it).
"""

from __future__ import annotations

import faulthandler
import os
import signal
import sys
import threading
import time
from collections.abc import Callable

import rclpy
from rclpy.exceptions import NotInitializedException
from rclpy.executors import ExternalShutdownException
from rclpy.node import Node

from xt28_msgs_py.layout import CLEANUP_LIMIT_S, PARENT_PID_ENV, RESEND_S, STACKS_SIGNAL

#: how often a node looks whether its supervisor is still there (then SIGTERM every RESEND_S until it has ended)
PARENT_POLL_S = 0.5
#: how much later the kernel's SIGALRM ends a clean-up that the watchdog did not [s]
CLEANUP_ALARM_AFTER_S = 2
#: how long an error of ``spin`` waits for rclpy's shutdown before it counts as the node's own [s]: a stop signal's
#: shutdown runs in rclpy's signal thread, and a take in the executor's thread can fail while it is under way,
#: before ``rclpy.ok()`` turns false (a policy node stopped by SIGINT under the suite's load, seen once)
SHUTDOWN_RACE_S = 2.0


#: set once the parent watch has found the supervisor gone: the process then ends within CLEANUP_LIMIT_S, whatever
#: it does meanwhile (its clean-up does not disarm that)
_SUPERVISOR_GONE = threading.Event()


def _arm_limits() -> None:
    """End this process CLEANUP_LIMIT_S from now, saying where it hung: faulthandler's watchdog writes every
    thread's stack to fd 2 (the node's log) and exits with status 1, even with the GIL held; the kernel's SIGALRM,
    whose default action needs no Python, CLEANUP_ALARM_AFTER_S behind it."""
    faulthandler.dump_traceback_later(CLEANUP_LIMIT_S, exit=True, file=2)
    signal.alarm(CLEANUP_LIMIT_S + CLEANUP_ALARM_AFTER_S)


def _shut_down_within(limit_s: float) -> bool:
    """Whether rclpy's default context is shut down, or is within ``limit_s`` (a Ctrl-C meanwhile, which rclpy passes
    on to Python as KeyboardInterrupt, is a shutdown too)."""
    end = time.monotonic() + limit_s
    try:
        while rclpy.ok():
            if time.monotonic() >= end:
                return False
            time.sleep(0.01)
    except KeyboardInterrupt:
        pass
    return True


def watch_parent() -> threading.Thread | None:
    """With ``XT28_PARENT_PID`` set: a daemon thread that sends this process SIGTERM (then again every RESEND_S)
    once its parent is no longer that process (it died, and the process was given to another parent), and has the
    kernel end the process CLEANUP_LIMIT_S later if it is still there."""
    value = os.environ.get(PARENT_PID_ENV, "")
    if not value.isdigit():
        return None
    parent = int(value)

    def watch() -> None:
        while os.getppid() == parent:
            time.sleep(PARENT_POLL_S)
        _SUPERVISOR_GONE.set()
        _arm_limits()
        while True:
            os.kill(os.getpid(), signal.SIGTERM)
            time.sleep(RESEND_S)

    thread = threading.Thread(target=watch, name="xt28-parent-watch", daemon=True)
    thread.start()
    return thread


def run_node(
    make_node: Callable[[], Node],
    *,
    args: list[str] | None = None,
    prog: str,
    fatal: tuple[type[BaseException], ...] = (),
    on_exit: Callable[[Node], None] | None = None,
) -> None:
    """Run the node ``make_node()`` builds until shutdown.

    Args:
        make_node: builds the node (after ``rclpy.init``).
        args: command-line arguments for ``rclpy.init`` (``None``: ``sys.argv``).
        prog: the program's name for error messages.
        fatal: exceptions reported as ``prog: message`` with exit status 2 (bad parameters, files).
        on_exit: clean-up before ``destroy_node`` (closing a recording, a simulation).

    With ``args`` None (a console script: this is the process's main) the stacks signal's handler, the clean-up's
    watchdog and the kernel's limit stay in place once this returns, over the interpreter's own tear-down (its
    threads, ``atexit``, DDS's destructors), until the process ends; a caller that passes ``args`` (a test's own
    process) gets them removed on return.
    """
    process_main = args is None
    faulthandler.register(STACKS_SIGNAL, file=2, all_threads=True)  # (a C handler: answers with the GIL held too)
    rclpy.init(args=args)
    watch_parent()
    node = None
    try:
        node = make_node()
        rclpy.spin(node)
    except (KeyboardInterrupt, ExternalShutdownException):
        pass
    except (RuntimeError, NotInitializedException):  # a take, or the node's making, while a signal shuts rclpy down
        if not _shut_down_within(SHUTDOWN_RACE_S):
            raise
    except fatal as e:
        print(f"{prog}: {e}", file=sys.stderr)
        sys.exit(2)
    finally:
        if not _SUPERVISOR_GONE.is_set():  # (else the watch's limits stand)
            _arm_limits()
        try:
            if node is not None:
                if on_exit is not None:
                    on_exit(node)
                node.destroy_node()
            rclpy.try_shutdown()
        finally:
            if not process_main and not _SUPERVISOR_GONE.is_set():
                # (done: a caller that goes on, a test's process, is not ended later)
                faulthandler.cancel_dump_traceback_later()
                faulthandler.unregister(STACKS_SIGNAL)
                signal.alarm(0)
