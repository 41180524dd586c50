"""The one description of the machine a tool ran on: CPU, cores, versions, BLAS threads, load.

Every benchmark and measuring tool prints it beside its figures (``describe()``, one line) or
stores it with them (``machine()``, a dict), so that a figure is never read without its machine.
"""

from __future__ import annotations

import os
import platform
import time
from importlib import metadata
from pathlib import Path

__all__ = ["machine", "describe", "loadavg", "cpu_model", "versions", "PACKAGES", "NOT_INSTALLED"]

#: The packages whose versions go with the figures (the solvers, the physics, the logs).
PACKAGES = ("gsmpc", "numpy", "scipy", "osqp", "daqp", "cvxpy", "clarabel", "do-mpc", "casadi", "mujoco",
            "mcap", "rerun-sdk", "matplotlib")
NOT_INSTALLED = "not installed"


def cpu_model() -> str:
    try:
        for line in Path("/proc/cpuinfo").read_text().splitlines():
            if line.lower().startswith("model name"):
                return line.split(":", 1)[1].strip()
    except OSError:
        pass
    return platform.processor() or platform.machine()


def loadavg() -> list[float] | None:
    """The 1, 5 and 15 min load averages, or None where the platform has none."""
    try:
        return [round(x, 2) for x in os.getloadavg()]
    except (OSError, AttributeError):
        return None


def versions(packages=PACKAGES) -> dict[str, str]:
    out = {}
    for pkg in packages:
        try:
            out[pkg] = metadata.version(pkg)
        except metadata.PackageNotFoundError:
            out[pkg] = NOT_INSTALLED
    return out


def _usable_cores() -> int | None:
    try:
        return len(os.sched_getaffinity(0))
    except AttributeError:
        return os.cpu_count()


def machine() -> dict:
    """The machine as data (stored with a benchmark's JSON)."""
    return {
        "cpu": cpu_model(), "cores": os.cpu_count(), "cores_usable": _usable_cores(),
        "python": platform.python_version(),
        "platform": f"{platform.system()} {platform.release()} {platform.machine()}",
        "versions": versions(),
        "blas_threads_env": {k: os.environ.get(k, "unset") for k in
                             ("OPENBLAS_NUM_THREADS", "OMP_NUM_THREADS", "MKL_NUM_THREADS")},
        "loadavg_start": loadavg(),
        "date": time.strftime("%Y-%m-%d %H:%M:%S %Z"),
    }


def describe(m: dict | None = None, packages=("numpy", "mujoco", "osqp", "daqp", "casadi")) -> str:
    """One line: CPU, cores, Python, platform, the main packages, the load now, the date."""
    m = m or machine()
    load = loadavg()
    pk = ", ".join(f"{p} {m['versions'][p]}" for p in packages
                   if m["versions"].get(p, NOT_INSTALLED) != NOT_INSTALLED)
    return (f"{m['cpu']}, {m['cores']} cores ({m['cores_usable']} usable), Python {m['python']}, {m['platform']}; "
            f"{pk}; load average {' / '.join(f'{x:.2f}' for x in load) if load else 'unknown'}; {m['date']}")


def split_load(line: str) -> tuple[str, str]:
    """(the machine, its load) from a stored one-line description: this module's ``describe()``
    line or the older ``CPU, N CPUs, Python V, load average A / B / C`` form."""
    for sep in ("; load average ", ", load average "):
        if sep in line:
            head, _, tail = line.partition(sep)
            return head, tail.split(";")[0].strip()
    return line, "unknown"
