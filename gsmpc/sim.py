"""``python -m gsmpc.sim``: the study's command line (kept as the documented entry point; the
code is in ``gsmpc.cli``)."""

import sys

from .cli import main

__all__ = ["main"]

if __name__ == "__main__":
    sys.exit(main())
