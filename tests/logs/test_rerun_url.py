"""One reading of a Rerun viewer URL: the CLI's check, the viewer probe and the live stream's probe
agree, and a URL without a port means the port rerun-sdk itself connects to."""

import socket

import pytest

from gsmpc.cli import BadInput, _check_url
from gsmpc.logs import rerun_sink, viewer_probe
from gsmpc.logs.rerun_url import DEFAULT_CONNECT_URL, RerunURLError, default_port, parse_rerun_url


@pytest.mark.parametrize("url, host, port", [
    ("rerun+http://127.0.0.1:9877/proxy", "127.0.0.1", 9877),
    ("rerun://127.0.0.1/proxy", "127.0.0.1", 9876),
    ("rerun+https://localhost/proxy", "localhost", 9876),
    ("rerun+http://127.0.0.2/proxy", "127.0.0.2", 9876),
    ("rerun://viewer.example.org/proxy", "viewer.example.org", 443),
    ("rerun+https://viewer.example.org/proxy", "viewer.example.org", 443),
    ("rerun+http://viewer.example.org/proxy", "viewer.example.org", 80),
    ("  9000 ", "127.0.0.1", 9000),
])
def test_host_and_port(url, host, port):
    got = parse_rerun_url(url)
    assert (got.host, got.port) == (host, port)


def test_a_bare_port_is_the_local_viewer():
    assert parse_rerun_url("9876").url == DEFAULT_CONNECT_URL


@pytest.mark.parametrize("url, why", [
    ("70000", "a port must be 1-65535"),
    ("0", "a port must be 1-65535"),
    ("rerun+http://127.0.0.1:99999/proxy", "not a URL"),
    ("http//nowhere", "expected rerun+http://"),
    ("http://127.0.0.1:9876/proxy", "expected rerun+http://"),
    ("rerun+http:///proxy", "expected rerun+http://"),
])
def test_what_is_refused(url, why):
    with pytest.raises(RerunURLError, match=why.replace("+", r"\+")):
        parse_rerun_url(url)
    with pytest.raises(BadInput, match=r"--rerun-connect"):
        _check_url(url)


def test_default_port_is_by_host_then_scheme():
    assert default_port("rerun", "::1") == 9876
    assert default_port("rerun", "10.0.0.1") == 443
    assert default_port("rerun+http", "10.0.0.1") == 80


@pytest.mark.parametrize("url", ["rerun://127.0.0.1/proxy", "rerun://viewer.example.org/proxy",
                                 "rerun+http://viewer.example.org/proxy", "9001"])
def test_both_probes_knock_where_the_url_says(url, monkeypatch):
    knocked = []

    def refuse(address, timeout=None):
        knocked.append(tuple(address))
        raise ConnectionRefusedError(111, "Connection refused")

    monkeypatch.setattr(socket, "create_connection", refuse)
    assert viewer_probe.viewer_problem(url, timeout=0.01) is not None
    assert rerun_sink.probe_viewer(url, timeout=0.01) is not None
    want = parse_rerun_url(url)
    assert knocked == [(want.host, want.port)] * 2
    assert _check_url(url) == want.url


def test_both_probes_say_why_a_url_is_refused():
    assert "invalid URL" in viewer_probe.viewer_problem("http//nowhere")
    assert "invalid URL" in rerun_sink.probe_viewer("http//nowhere")
