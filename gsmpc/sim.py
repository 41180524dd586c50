"""``python -m gsmpc.sim``: the study's command line (kept as the documented entry point; the
code is in ``gsmpc.cli``)."""

import sys

from .command import exit_on_stop_signals

if __name__ == "__main__":
    exit_on_stop_signals("gsmpc.sim")  # until the command's own handlers: a signal is a clean exit

from .cli import main  # noqa: E402

__all__ = ["main"]

if __name__ == "__main__":
    sys.exit(main())
