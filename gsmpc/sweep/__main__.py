"""``python -m gsmpc.sweep``: see gsmpc.sweep.cli."""

import sys

from ..command import exit_on_stop_signals

if __name__ == "__main__":
    exit_on_stop_signals("gsmpc.sweep")  # until the command's own handlers: a signal is a clean exit

from .cli import main  # noqa: E402

__all__: list[str] = []

if __name__ == "__main__":
    sys.exit(main())
