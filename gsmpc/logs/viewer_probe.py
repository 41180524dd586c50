"""Is a Rerun viewer there? One bounded check per run, before any case streams to it.

A TCP connection alone is not enough: a peer that accepts it and never answers would cost every
case its close timeout. The viewer speaks gRPC, that is HTTP/2, so we send the HTTP/2 client
preface and wait at most ``PROBE_TIMEOUT`` for the server's SETTINGS frame.
"""

from __future__ import annotations

import socket

from .rerun_url import RerunURLError, parse_rerun_url

__all__ = ["PROBE_TIMEOUT", "viewer_problem"]

#: The one wait a run spends on a viewer that does not answer [s]. A local viewer answers in
#: about a millisecond; a second covers a loaded machine or a remote one.
PROBE_TIMEOUT = 1.0  # [s]

_PREFACE = b"PRI * HTTP/2.0\r\n\r\nSM\r\n\r\n" + b"\x00\x00\x00\x04\x00\x00\x00\x00\x00"  # + empty SETTINGS
_SETTINGS = 0x4


def viewer_problem(url: str, timeout: float = PROBE_TIMEOUT) -> str | None:
    """None if a gRPC (HTTP/2) server answers at the URL's host and port (gsmpc.logs.rerun_url: the
    port rerun-sdk would use when the URL names none), else why not."""
    try:
        _, host, port = parse_rerun_url(url)
    except RerunURLError as exc:
        return f"invalid URL: {exc}"
    try:
        with socket.create_connection((host, port), timeout=timeout) as s:
            s.settimeout(timeout)
            s.sendall(_PREFACE)
            head = b""
            while len(head) < 9:
                chunk = s.recv(9 - len(head))
                if not chunk:
                    return f"{host}:{port} closed the connection without answering"
                head += chunk
    except socket.timeout:
        return f"{host}:{port} accepted the connection but did not answer within {timeout:g} s"
    except OSError as exc:
        return f"nothing accepts connections at {host}:{port} ({exc.strerror or exc})"
    if head[3] != _SETTINGS:
        return f"{host}:{port} does not speak gRPC (HTTP/2)"
    return None
