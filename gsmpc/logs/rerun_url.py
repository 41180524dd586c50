"""The one reading of a Rerun viewer URL (--rerun-connect, the live stream, the viewer probe).

Accepted: ``rerun+http://HOST[:PORT]/proxy``, ``rerun+https://...``, ``rerun://...``, or just a
port (``9876``, as ``rerun --connect <port>`` accepts), which means the local viewer at that port.

The port a URL leaves out is the one the installed rerun-sdk (0.41) itself connects to, as
measured by pointing ``rr.GrpcSink`` at listeners on the candidate ports: 9876 (the viewer's own
port) when the host is local (``localhost`` or 127.x.x.x); otherwise the scheme's web port, 443
for ``rerun://`` and ``rerun+https://`` (``rerun://`` is the TLS scheme) and 80 for
``rerun+http://``.
"""

from __future__ import annotations

import ipaddress
from typing import NamedTuple
from urllib.parse import urlsplit

__all__ = ["DEFAULT_CONNECT_URL", "VIEWER_PORT", "SCHEMES", "RerunURL", "RerunURLError", "parse_rerun_url",
           "default_port"]

#: The viewer's gRPC port, and the URL a plain ``rerun`` viewer listens at (rerun 0.41).
VIEWER_PORT = 9876
DEFAULT_CONNECT_URL = f"rerun+http://127.0.0.1:{VIEWER_PORT}/proxy"
SCHEMES = ("rerun", "rerun+http", "rerun+https")


class RerunURLError(ValueError):
    """Not a Rerun viewer URL; the message says why (without repeating the URL)."""


class RerunURL(NamedTuple):
    url: str  # as given, stripped; a bare port written out as the local viewer's URL
    host: str
    port: int  # the URL's, or default_port's when it names none


def _is_local(host: str) -> bool:
    if host.lower() == "localhost":
        return True
    try:
        return ipaddress.ip_address(host).is_loopback
    except ValueError:
        return False


def default_port(scheme: str, host: str) -> int:
    """The port rerun-sdk connects to when a URL names none (see the module docstring)."""
    if _is_local(host):
        return VIEWER_PORT
    return 80 if scheme == "rerun+http" else 443


def parse_rerun_url(url: str) -> RerunURL:
    """Read a viewer URL or a bare port; raises RerunURLError if it is neither."""
    u = url.strip()
    if u.isdigit():
        if not 0 < int(u) < 65536:
            raise RerunURLError("a port must be 1-65535")
        return RerunURL(f"rerun+http://127.0.0.1:{int(u)}/proxy", "127.0.0.1", int(u))
    try:
        parts = urlsplit(u)
        port = parts.port
    except ValueError as e:
        raise RerunURLError(f"not a URL ({e})") from None
    if parts.scheme not in SCHEMES or not parts.hostname:
        raise RerunURLError("expected rerun+http://HOST:PORT/proxy (or rerun://, rerun+https://, or just a port)")
    host = parts.hostname
    return RerunURL(u, host, default_port(parts.scheme, host) if port is None else port)
