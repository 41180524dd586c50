"""The skeleton every command shares (``python -m gsmpc.sim``, ``python -m gsmpc.sweep``,
``python -m gsmpc.play``): the exit codes, the stop signals and the error line.

Exit codes, the same for every command (docs/api.md):

- ``EXIT_OK`` 0: done;
- ``EXIT_FAILED`` 1: a failure while running or writing (a file that could not be written, a
  scheduler that does not answer, ``--check`` with a case that failed the study's criteria);
- ``EXIT_BAD_INPUT`` 2: a bad option, value or file; argparse's own code, and the message names
  the problem and the valid choices;
- ``128 + N``: stopped by signal N (SIGINT, SIGTERM or SIGHUP), at any moment. The signal sets the
  run's stop token, the run ends at the next control-step boundary and every file is written.

The three stop signals are handled alike whether they reach the main process alone (``kill``) or
the whole process group (Ctrl-C from a terminal): the run's helper processes start with them
blocked (``gsmpc.study.pool``), so only the main process acts on them.
"""

from __future__ import annotations

import signal
import sys
from typing import Callable

__all__ = ["EXIT_OK", "EXIT_FAILED", "EXIT_BAD_INPUT", "STOP_SIGNALS", "stop_signals", "exit_for_signal",
           "error", "exit_on_stop_signals", "StopOnSignals"]

EXIT_OK = 0
EXIT_FAILED = 1
EXIT_BAD_INPUT = 2
#: The signals that stop a command cleanly (those this platform has are used).
STOP_SIGNALS = ("SIGINT", "SIGTERM", "SIGHUP")


def stop_signals() -> tuple[signal.Signals, ...]:
    """The stop signals this platform has."""
    return tuple(getattr(signal, n) for n in STOP_SIGNALS if hasattr(signal, n))


def exit_for_signal(signum: int) -> int:
    """The exit code of a command stopped by ``signum``: 128 + N, as a shell reports it."""
    return 128 + int(signum)


def error(prog: str, message: str, code: int = EXIT_BAD_INPUT) -> int:
    """Print ``PROG: error: MESSAGE`` on stderr and return ``code``."""
    print(f"{prog}: error: {message}", file=sys.stderr, flush=True)
    return code


def exit_on_stop_signals(prog: str) -> None:
    """While a command starts up (its imports and option checks, before :class:`StopOnSignals`),
    a stop signal exits at once with 128 + N and one line, never a ``KeyboardInterrupt``
    traceback: nothing has been started or written yet."""

    def handler(signum, frame):
        print(f"\n{prog}: {signal.Signals(signum).name}: stopped", file=sys.stderr, flush=True)
        raise SystemExit(exit_for_signal(signum))

    for sig in stop_signals():
        signal.signal(sig, handler)


class StopOnSignals:
    """While a command runs: each stop signal sets ``stop`` (installed whatever the inherited
    disposition: a script that starts us in the background leaves SIGINT ignored), and the first
    one prints ``PROG: SIGNAME: DOING`` through ``say``. The old handlers come back on exit.

    ``second_interrupts``: a second signal raises ``KeyboardInterrupt`` (stop waiting: a command
    whose stop waits on other machines); else it is one more request to stop, and ignored.
    ``code(default)`` is the command's exit code: 128 + the first signal's number if one came.
    """

    def __init__(self, stop, prog: str, doing: str, say: Callable[[str], None] | None = None,
                 second_interrupts: bool = False):
        self.stop, self.prog, self.doing = stop, prog, doing
        self.say = say or (lambda text: print(text, file=sys.stderr, flush=True))
        self.second_interrupts = second_interrupts
        self.signum: int | None = None
        self._old: dict[int, object] = {}

    def _handler(self, signum, frame):
        if self.signum is not None:
            if self.second_interrupts:
                raise KeyboardInterrupt
            return
        self.signum = signum
        name = signal.Signals(signum).name
        self.stop.set(name)
        self.say(f"\n{self.prog}: {name}: {self.doing}")

    def __enter__(self) -> StopOnSignals:
        for sig in stop_signals():
            self._old[sig] = signal.signal(sig, self._handler)
        return self

    def __exit__(self, *exc) -> bool:
        for sig, old in self._old.items():
            signal.signal(sig, old)
        # a second signal that interrupts: the command ends as stopped by the first
        return exc[0] is KeyboardInterrupt and self.signum is not None

    def code(self, default: int = EXIT_OK, stopped: bool = False) -> int:
        """128 + the signal's number when one stopped the command; 128 + SIGINT when the run says
        it was ``stopped`` without a signal here (a KeyboardInterrupt in a helper); else ``default``."""
        if self.signum is not None:
            return exit_for_signal(self.signum)
        if stopped:
            return exit_for_signal(signal.SIGINT)
        return default
