"""Helpers for the tests that use the rerun CLI: finding it, verifying .rrd files, reading them
back, and a headless gRPC server that is stopped with everything it started."""

from __future__ import annotations

import contextlib
import os
import shutil
import signal
import socket
import subprocess
import sys
import time
import warnings
from collections import defaultdict
from pathlib import Path

import numpy as np
import pytest
import rerun.chunk as rrc

POSIX = os.name == "posix"


def rerun_exe() -> str:
    exe = shutil.which("rerun")
    if exe is None:
        cand = Path(sys.executable).with_name("rerun")
        exe = str(cand) if cand.exists() else None
    if exe is None:
        pytest.skip("the rerun CLI (from rerun-sdk) is not installed")
    return exe


def verify(path: Path) -> str:
    res = subprocess.run([rerun_exe(), "rrd", "verify", str(path)], capture_output=True,
                         text=True, timeout=60)
    out = res.stdout + res.stderr
    assert res.returncode == 0, out
    # `rrd verify` exits 0 on an empty file too ("0 files verified"): check the text
    assert "1 file verified without error" in out, out
    return out


def read_rrd(path: Path):
    """{entity path: (sorted sim_time [ns], {component: values})} of the temporal chunks, and the
    list of static chunks."""
    with warnings.catch_warnings():
        warnings.simplefilter("ignore")  # a stream saved by the server has no footer
        chunks = rrc.RrdReader(path).stream().to_chunks()
    parts: dict[str, list] = defaultdict(list)
    statics = []
    for ch in chunks:
        if ch.is_static:
            statics.append(ch)
        elif "sim_time" in ch.timeline_names:
            parts[ch.entity_path].append(ch.to_record_batch())
    out = {}
    for ep, batches in parts.items():
        t = np.concatenate([b.column("sim_time").to_numpy().astype("timedelta64[ns]")
                            .astype(np.int64) for b in batches])
        order = np.argsort(t, kind="stable")
        comps = {}
        for name in batches[0].schema.names:
            if name in ("sim_time", "rerun.controls.RowId"):
                continue
            vals = []
            for b in batches:
                vals.extend(b.column(name).to_pylist())
            comps[name] = [vals[i] for i in order]
        out[ep] = (t[order], comps)
    return out, statics


def scalars(series, path: str) -> tuple[np.ndarray, np.ndarray]:
    t, comps = series["/" + path]
    values = comps["Scalars:scalars"]
    assert all(len(v) == 1 for v in values)
    return t, np.array([v[0] for v in values])


def free_port() -> int:
    with socket.socket() as s:
        s.bind(("127.0.0.1", 0))
        return s.getsockname()[1]


def stop_server(server: subprocess.Popen) -> None:
    def send(sig):
        try:
            if POSIX:
                os.killpg(server.pid, sig)  # the wrapper and the binary it started
            else:
                server.send_signal(sig)
        except (ProcessLookupError, PermissionError):
            pass

    send(signal.SIGTERM)
    try:
        server.wait(timeout=5)
    except subprocess.TimeoutExpired:
        send(signal.SIGKILL)
        server.wait(timeout=5)
    deadline = time.monotonic() + 5.0
    while POSIX and time.monotonic() < deadline:  # the binary, not only the wrapper, must be gone
        try:
            os.killpg(server.pid, 0)
        except ProcessLookupError:
            break
        time.sleep(0.05)
    else:
        if POSIX:
            send(signal.SIGKILL)


def port_open(port: int) -> bool:
    try:
        socket.create_connection(("127.0.0.1", port), timeout=0.2).close()
        return True
    except OSError:
        return False


@contextlib.contextmanager
def rerun_server(save: Path | None = None):
    """A headless `rerun --serve-grpc` on a free loopback port; yields the port. `rerun` from
    rerun-sdk is a Python wrapper that runs the real binary as a child: it runs in a session of
    its own so that the whole group is stopped at the end."""
    exe = rerun_exe()
    port = free_port()
    cmd = [exe, "--serve-grpc", "--bind", "127.0.0.1", "--port", str(port)]
    if save is not None:
        cmd += ["--save", str(save)]
    server = subprocess.Popen(cmd, stdout=subprocess.DEVNULL, stderr=subprocess.DEVNULL, start_new_session=POSIX)
    try:
        deadline = time.monotonic() + 10.0
        while not port_open(port):
            if time.monotonic() > deadline or server.poll() is not None:
                pytest.fail("the rerun gRPC server did not start")
            time.sleep(0.05)
        yield port, server
    finally:
        stop_server(server)


@contextlib.contextmanager
def silent_server():
    """A peer that accepts TCP connections and never says a word; yields its port."""
    import threading

    srv = socket.socket()
    srv.bind(("127.0.0.1", 0))
    srv.listen(16)
    held: list[socket.socket] = []
    stop = threading.Event()

    def serve():
        srv.settimeout(0.1)
        while not stop.is_set():
            try:
                held.append(srv.accept()[0])
            except OSError:
                pass

    th = threading.Thread(target=serve, daemon=True)
    th.start()
    try:
        yield srv.getsockname()[1]
    finally:
        stop.set()
        th.join(2)
        for c in held:
            c.close()
        srv.close()
