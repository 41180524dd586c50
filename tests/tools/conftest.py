"""The tools' tests import the ``tools`` package from the checkout. Its root is appended to
sys.path, never prepended: gsmpc stays the installed one (CI tests the wheel)."""

import sys
from pathlib import Path

ROOT = str(Path(__file__).resolve().parents[2])
if ROOT not in sys.path:
    sys.path.append(ROOT)
