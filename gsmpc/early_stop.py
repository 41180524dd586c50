"""The stop signals while a command starts up (its imports and option checks, before its own
handlers are installed): exit at once with 128 + the signal and one line, never a
``KeyboardInterrupt`` traceback (nothing has been started or written yet). Installed first thing
by ``python -m gsmpc.sim`` and ``python -m gsmpc.sweep``; the commands' own handlers replace it."""

from __future__ import annotations

import signal
import sys

__all__ = ["exit_on_stop_signals"]


def exit_on_stop_signals(prog: str) -> None:
    def handler(signum, frame):
        print(f"\n{prog}: {signal.Signals(signum).name}: stopped", file=sys.stderr, flush=True)
        raise SystemExit(128 + signum)

    for name in ("SIGINT", "SIGTERM", "SIGHUP"):
        if hasattr(signal, name):
            signal.signal(getattr(signal, name), handler)
