"""A plan computed beside the loop, and when the loop may use it.

``Pending(build, Ts, latency)`` starts ``build()`` (a cold plan and its gains: seconds of IPOPT) in
a daemon thread and returns at once; the controller keeps deciding with its catcher meanwhile and
asks ``ready()`` at each of its control steps. IPOPT runs in C and releases the interpreter, so
the loop goes on while it solves.

When is a plan ready? A simulated loop is not paced by the wall clock: it runs 30 s of the plant
in well under a second, so a thread that takes 2 s would finish after the run. The plan is
therefore ready at the control step whose *simulated* time since the request first reaches the
plan's latency:

- ``latency=None`` (real time): the latency is the plan's own wall time. While the plan is still
  being computed and the simulation has run ahead of the wall clock, ``ready()`` waits for the
  wall clock to catch up (at most until the plan is done): the simulation keeps pace with the
  planner, as a real loop would, and the catcher holds for as many control periods as the plan
  took. That wait (``paced``) is the simulated clock's, not the controller's: a controller leaves
  it out of its step time. In a loop paced by the wall clock (the interactive viewer) it never
  waits.
- ``latency=L`` [s] (a fixed latency, reproducible): ready at the first step L after the request.
  If the plan is not done by then, ``ready()`` blocks for it, and that wait is a stall of the
  loop: ``stall`` adds it up, and the controller books it as planning time.

The thread's exception (``PlanError``, say) is raised by ``result()``, in the loop's thread.
"""

from __future__ import annotations

import math
import threading
import time
from typing import Any, Callable

__all__ = ["Pending", "PLANNING_MODES"]

#: How a cold plan is made (``TrackingSettings.planning``): "inline" waits for it in the step
#: that needs it; "background" computes it beside the loop (``Pending``).
PLANNING_MODES = ("inline", "background")

_EPS = 1e-9  # [s] simulated-time slack: k Ts in floats reaches L at k = L / Ts


class Pending:
    """``build()`` running in a thread since the control step that created this (module doc)."""

    def __init__(self, build: Callable[[], Any], Ts: float, latency: float | None = None):
        if not (math.isfinite(Ts) and Ts > 0):
            raise ValueError(f"Pending needs the control period Ts > 0 [s], got {Ts!r}")
        if latency is not None and not (math.isfinite(latency) and latency >= 0):
            raise ValueError(f"a plan's latency must be None (its wall time) or >= 0 [s], got {latency!r}")
        self.Ts, self.latency = float(Ts), latency
        self.steps = 0  # control steps since the request
        self.stall = 0.0  # [s] wall time the loop waited for the plan past its fixed latency
        self.paced = 0.0  # [s] wall time ready() waited for the wall clock (real time, a simulated loop)
        self.wall: float | None = None  # [s] the build's wall time, once done
        self._value: Any = None
        self._error: BaseException | None = None
        self._done = threading.Event()
        self._t0 = time.perf_counter()
        self._thread = threading.Thread(target=self._run, args=(build,), name="gsmpc-plan", daemon=True)
        self._thread.start()

    def _run(self, build) -> None:
        try:
            self._value = build()
        except BaseException as e:  # handed to the loop's thread by result()
            self._error = e
        finally:
            self.wall = time.perf_counter() - self._t0
            self._done.set()

    @property
    def done(self) -> bool:
        return self._done.is_set()

    def tick(self) -> None:
        """One more control period has passed since the request."""
        self.steps += 1

    def ready(self) -> bool:
        """May the loop use the plan at this step (simulated time ``steps * Ts`` since the request)?"""
        sim = self.steps * self.Ts
        if self.latency is not None:
            if sim + _EPS < self.latency:
                return False
            if not self.done:
                t0 = time.perf_counter()
                self._done.wait()
                self.stall = time.perf_counter() - t0  # once: the plan is done from here on
            return True
        if not self.done:
            now = time.perf_counter()
            ahead = sim - (now - self._t0)  # the simulation ahead of the wall clock [s]
            if ahead > 0:
                self._done.wait(ahead)
                self.paced += time.perf_counter() - now
            if not self.done:
                return False
        return self.wall <= sim + _EPS

    def result(self) -> Any:
        """The build's value (raises its exception); only once ``done``."""
        if not self.done:
            raise RuntimeError("the plan is still being computed")
        if self._error is not None:
            raise self._error
        return self._value
