"""What the benchmark ran on: CPU, cores, versions, BLAS threads, load."""

from __future__ import annotations

import os
import platform
import time
from importlib import metadata
from pathlib import Path

from .common import NOT_INSTALLED, loadavg

__all__ = ["machine", "PACKAGES"]

PACKAGES = ("gsmpc", "numpy", "scipy", "osqp", "daqp", "cvxpy", "clarabel", "do-mpc", "casadi", "mujoco",
            "mcap", "rerun-sdk", "matplotlib")


def cpu_model() -> str:
    try:
        for line in Path("/proc/cpuinfo").read_text().splitlines():
            if line.lower().startswith("model name"):
                return line.split(":", 1)[1].strip()
    except OSError:
        pass
    return platform.processor() or platform.machine()


def machine() -> dict:
    versions = {}
    for pkg in PACKAGES:
        try:
            versions[pkg] = metadata.version(pkg)
        except metadata.PackageNotFoundError:
            versions[pkg] = NOT_INSTALLED
    try:
        usable = len(os.sched_getaffinity(0))
    except AttributeError:
        usable = os.cpu_count()
    return {
        "cpu": cpu_model(), "cores": os.cpu_count(), "cores_usable": usable,
        "python": platform.python_version(),
        "platform": f"{platform.system()} {platform.release()} {platform.machine()}",
        "versions": versions,
        "blas_threads_env": {k: os.environ.get(k, "unset") for k in
                             ("OPENBLAS_NUM_THREADS", "OMP_NUM_THREADS", "MKL_NUM_THREADS")},
        "loadavg_start": loadavg(),
        "date": time.strftime("%Y-%m-%d %H:%M:%S %Z"),
    }
