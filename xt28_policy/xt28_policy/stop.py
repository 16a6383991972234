"""When a training session ends early: at a rollout boundary, with the run's state saved (see ``xt28-train``)."""

from __future__ import annotations

import contextlib
import signal
import threading
import time


class StopRequest:
    """When a training session should end early: after ``after_s`` of wall time, at ``at_timesteps``, or on a signal.

    The session then stops at the next rollout boundary with the run's state saved (a rollout of
    4 envs x 1280 steps takes ~40 s on 2 cores).  A second SIGINT or SIGTERM aborts at once.
    """

    def __init__(self, after_s: float | None = None, at_timesteps: int | None = None):
        self.after_s, self.at_timesteps = after_s, at_timesteps
        self.signal: str | None = None
        self._t0 = time.monotonic()

    def reason(self, timesteps: int) -> str | None:
        """Why the session should stop now (None: it goes on)."""
        if self.signal is not None:
            return f"{self.signal} received"
        if self.at_timesteps is not None and timesteps >= self.at_timesteps:
            return f"step {self.at_timesteps} reached"
        if self.after_s is not None and time.monotonic() - self._t0 >= self.after_s:
            return f"session time {self.after_s / 3600:.2f} h used"
        return None

    @contextlib.contextmanager
    def on_signals(self):
        """Within the block, SIGINT and SIGTERM ask for a clean stop (main thread only; elsewhere a no-op)."""
        if threading.current_thread() is not threading.main_thread():
            yield self
            return
        previous = {sig: signal.getsignal(sig) for sig in (signal.SIGINT, signal.SIGTERM)}

        def handler(signum, _frame):
            name = signal.Signals(signum).name
            if self.signal is not None:  # the second one: abort now
                for sig, h in previous.items():
                    signal.signal(sig, h)
                raise KeyboardInterrupt(f"{name}: training aborted without saving the current rollout")
            self.signal = name
            print(f"[train] {name}: stopping at the end of this rollout with the run's state saved "
                  f"(send it again to abort at once)", flush=True)

        for sig in previous:
            signal.signal(sig, handler)
        try:
            yield self
        finally:
            for sig, h in previous.items():
                signal.signal(sig, h)
