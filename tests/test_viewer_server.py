"""The live viewer's Meshcat server: bind addresses, ports, URLs, lifetime (issue 18).

Every wait is on a condition, with a generous timeout that only guards against a hang.
"""

from __future__ import annotations

import asyncio
import os
import signal
import socket
import subprocess
import sys
import urllib.request
from collections.abc import Iterator
from pathlib import Path

import pytest

pytest.importorskip("meshcat")
if not sys.platform.startswith("linux"):
    pytest.skip("the sockets and processes are read from /proc", allow_module_level=True)

from listening import (
    TIMEOUT,
    LineReader,
    is_gone,
    listening_sockets,
    start_time,
    wait_for,
)

from qbss_pin.errors import ViewerError
from qbss_pin.viewer import server as ms
from qbss_pin.viewer.launcher import is_loopback, normalize_host, url_port

ROOT = Path(__file__).resolve().parents[1]


def ipv6_loopback_available() -> bool:
    if not socket.has_ipv6:
        return False
    try:
        with socket.socket(socket.AF_INET6, socket.SOCK_STREAM) as s:
            s.bind(("::1", 0))
    except OSError:
        return False
    return True


@pytest.fixture(scope="module")
def server() -> Iterator[ms.MeshcatServer]:
    """A server with the default bind address (shared by the read-only tests)."""
    warnings: list[str] = []
    srv = ms.start_server(zmq_port=0, web_port=0, warn=warnings.append)
    assert warnings == []
    yield srv
    ms.stop_server(srv.process)


# ------------------------------------------------------------------- addresses
def test_addresses() -> None:
    assert normalize_host("localhost") == "127.0.0.1"
    assert normalize_host(" [::1] ") == "::1"
    assert normalize_host("0:0::0") == "::"
    assert is_loopback("127.0.0.1") and is_loopback("127.3.2.1") and is_loopback("::1")
    assert is_loopback("::ffff:127.0.0.1")
    assert not is_loopback("0.0.0.0") and not is_loopback("::")
    assert not is_loopback("192.0.2.2")
    with pytest.raises(ValueError, match="IP address"):
        normalize_host("example.org")


def test_exposure_warning_is_one_line_and_only_off_loopback() -> None:
    web, zmq = "http://127.0.0.1:7001/static/", "tcp://127.0.0.1:6001"
    assert ms.exposure_warning("127.0.0.1", "127.0.0.1", web, zmq) is None
    assert ms.exposure_warning("::1", "::1", web, zmq) is None
    text = ms.exposure_warning("0.0.0.0", "127.0.0.1", web, zmq)
    assert text is not None and "\n" not in text
    assert text.startswith("warning: the Meshcat viewer is reachable from the network")
    assert "0.0.0.0:7001" in text and "ZeroMQ" not in text and "can watch the" in text
    assert f"http://{socket.gethostname()}:7001/static/" in text
    both = ms.exposure_warning("192.0.2.2", "192.0.2.2", web, zmq)
    assert both is not None and "ZeroMQ command socket on 192.0.2.2:6001" in both
    assert "watch and change" in both and "e.g." not in both


# ------------------------------------------------------------------- bind addresses
def test_stock_meshcat_server_listens_on_all_interfaces() -> None:
    """The problem of issue 18, seen by the same check as the viewer's tests."""
    from meshcat.servers.zmqserver import start_zmq_server_as_subprocess

    proc, _, web_url = start_zmq_server_as_subprocess()
    try:
        found = {a for a, p in listening_sockets(proc.pid) if p == url_port(web_url)}
    finally:
        proc.kill()
        proc.wait(timeout=TIMEOUT)
    if not found & {"0.0.0.0", "::"}:
        pytest.skip(f"meshcat binds its web server to an address now ({found})")


def test_default_host_listens_on_loopback_only(server: ms.MeshcatServer) -> None:
    assert server.host == server.zmq_host == "127.0.0.1"
    assert server.zmq_url.startswith("tcp://127.0.0.1:")
    assert server.web_url.startswith("http://127.0.0.1:") and server.web_url.endswith("/static/")
    found = listening_sockets(server.process.pid)
    assert {p for _, p in found} == {url_port(server.zmq_url), url_port(server.web_url)}
    assert {a for a, _ in found} == {"127.0.0.1"}


def test_wildcard_host_exposes_the_page_only_and_warns(capsys: pytest.CaptureFixture) -> None:
    srv = ms.start_server("0.0.0.0", zmq_port=0, web_port=0)
    try:
        err = capsys.readouterr().err
        found = dict((p, a) for a, p in listening_sockets(srv.process.pid))
        # the URLs are the ones to open / connect to from this machine
        assert srv.web_url.startswith("http://127.0.0.1:")
        assert srv.zmq_url.startswith("tcp://127.0.0.1:")
        with urllib.request.urlopen(srv.web_url, timeout=TIMEOUT) as reply:
            assert reply.status == 200
    finally:
        ms.stop_server(srv.process)
    assert found == {url_port(srv.web_url): "0.0.0.0", url_port(srv.zmq_url): "127.0.0.1"}
    lines = err.splitlines()
    assert len(lines) == 1 and lines[0].startswith("warning: ")
    assert "reachable from the network" in lines[0]
    assert f"0.0.0.0:{url_port(srv.web_url)}" in lines[0]


def test_zmq_can_be_exposed_explicitly() -> None:
    warnings: list[str] = []
    srv = ms.start_server(
        "127.0.0.1", zmq_host="0.0.0.0", zmq_port=0, web_port=0, warn=warnings.append
    )
    try:
        found = dict((p, a) for a, p in listening_sockets(srv.process.pid))
    finally:
        ms.stop_server(srv.process)
    assert found == {url_port(srv.web_url): "127.0.0.1", url_port(srv.zmq_url): "0.0.0.0"}
    assert len(warnings) == 1 and "ZeroMQ" in warnings[0] and "change" in warnings[0]


@pytest.mark.skipif(not ipv6_loopback_available(), reason="no IPv6 loopback")
@pytest.mark.parametrize("host", ["[::1]", "::"])
def test_ipv6(host: str) -> None:
    warnings: list[str] = []
    srv = ms.start_server(host, zmq_port=0, web_port=0, warn=warnings.append)
    try:
        assert srv.zmq_url.startswith("tcp://[::1]:")
        assert srv.web_url.startswith("http://[::1]:")
        found = dict((p, a) for a, p in listening_sockets(srv.process.pid))
        assert found == {url_port(srv.web_url): normalize_host(host), url_port(srv.zmq_url): "::1"}
        vis = ms.connect_visualizer(srv.zmq_url)
        assert vis.url() == srv.web_url
        vis["probe"].set_transform()  # a ZeroMQ round trip over IPv6
        vis.close()
        with urllib.request.urlopen(srv.web_url, timeout=TIMEOUT) as reply:
            assert reply.status == 200
    finally:
        ms.stop_server(srv.process)
    assert (warnings == []) == (host == "[::1]")


def test_host_must_be_an_ip_address() -> None:
    with pytest.raises(ViewerError, match="IP address"):
        ms.start_server("example.org")


def test_an_address_of_no_interface_fails_clearly() -> None:
    address = "198.51.100.7"  # TEST-NET-2: documentation only, no interface has it
    with pytest.raises(ViewerError, match="cannot bind"):
        ms.start_server(address, web_port=0, timeout=TIMEOUT)


# ------------------------------------------------------------------------ ports
def test_port_search_skips_ports_in_use() -> None:
    with socket.socket() as taken:
        taken.bind(("127.0.0.1", 0))
        taken.listen()
        port = taken.getsockname()[1]
        srv = ms.start_server(zmq_port=port, web_port=port)
        try:
            zmq_port, web_port = url_port(srv.zmq_url), url_port(srv.web_url)
            assert zmq_port > port and web_port > port and zmq_port != web_port
        finally:
            ms.stop_server(srv.process)
        with pytest.raises(ViewerError, match="no free zmq port"):
            ms.start_server(zmq_port=port, port_attempts=1)


# ---------------------------------------------------------------- page and websocket
def test_http_get_returns_the_meshcat_page(server: ms.MeshcatServer) -> None:
    with urllib.request.urlopen(server.web_url, timeout=TIMEOUT) as reply:
        body = reply.read().decode()
        assert reply.status == 200
        assert reply.headers["Content-Type"].startswith("text/html")
    assert "<title>MeshCat</title>" in body and "main.min.js" in body


def test_visualizer_and_websocket(server: ms.MeshcatServer) -> None:
    import meshcat.geometry as mg
    import tornado.websocket
    import umsgpack

    vis = ms.connect_visualizer(server.zmq_url)
    assert vis.url() == server.web_url
    vis["qbss_pin/box"].set_object(mg.Box([0.1, 0.2, 0.3]))

    async def first_message() -> bytes:
        url = f"ws://127.0.0.1:{url_port(server.web_url)}/"
        ws = await asyncio.wait_for(tornado.websocket.websocket_connect(url), TIMEOUT)
        try:  # on opening, the server sends the scene it holds
            return await asyncio.wait_for(ws.read_message(), TIMEOUT)
        finally:
            ws.close()

    message = umsgpack.unpackb(asyncio.run(first_message()))
    assert message["type"] == "set_object"
    assert message["path"] == "/meshcat/qbss_pin/box"
    vis["qbss_pin"].delete()
    vis.close()


def test_the_child_imports_meshcat_not_the_package(server: ms.MeshcatServer) -> None:
    maps = Path(f"/proc/{server.process.pid}/maps").read_text()
    assert "zmq" in maps  # the check sees the child's libraries
    assert "pinocchio" not in maps and "numba" not in maps and "llvmlite" not in maps


def test_launcher_runs_as_a_module_for_a_stock_visualizer() -> None:
    import meshcat
    from meshcat.servers.zmqserver import match_web_url, match_zmq_url

    proc = subprocess.Popen(
        [sys.executable, "-u", "-m", "qbss_pin.viewer.launcher", "--zmq-port", "0",
         "--web-port", "0"],
        stdin=subprocess.DEVNULL,
        stdout=subprocess.PIPE,
        stderr=subprocess.DEVNULL,
        cwd=ROOT,
    )  # fmt: skip
    reader = LineReader(proc.stdout)
    try:
        zmq_url = match_zmq_url("zmq_url=" + reader.expect("zmq_url="))
        web_url = match_web_url("web_url=" + reader.expect("web_url="))
        assert {a for a, _ in listening_sockets(proc.pid)} == {"127.0.0.1"}
        vis = meshcat.Visualizer(zmq_url=zmq_url)  # meshcat's own client
        assert vis.url() == web_url
        vis.window.zmq_socket.close(linger=0)
    finally:
        proc.terminate()
        proc.wait(timeout=TIMEOUT)
        reader.rest()


# ------------------------------------------------------------------------ lifetime
def test_stop_server_is_graceful_and_idempotent() -> None:
    srv = ms.start_server(zmq_port=0, web_port=0)
    ms.stop_server(srv.process)
    assert srv.process.returncode == 0  # it left at the end of its stdin, not by a signal
    ms.stop_server(srv.process)
    assert srv.process not in ms._SERVERS


PARENT = r"""
import os, subprocess, sys, threading, time

from qbss_pin.viewer import server as ms

mode = sys.argv[1]
if mode == "thread":  # started from a thread that then ends (PDEATHSIG would fire)
    box = {}
    worker = threading.Thread(target=lambda: box.update(s=ms.start_server(zmq_port=0, web_port=0)))
    worker.start()
    worker.join()
    while os.path.exists(f"/proc/self/task/{worker.native_id}"):
        time.sleep(0.01)  # the thread has left the kernel: any death signal is sent
    pid = box["s"].process.pid
    vis = ms.connect_visualizer(box["s"].zmq_url)  # the server still answers
    print("alive=" + vis.url(), flush=True)
elif mode == "pdeathsig":  # the server alone, without the stdin pipe: PDEATHSIG only
    command = ms._command() + ["--zmq-port", "0", "--web-port", "0",
                               "--parent-pid", str(os.getpid())]
    proc = subprocess.Popen(command, stdin=subprocess.DEVNULL, stdout=subprocess.PIPE)
    while not proc.stdout.readline().startswith(b"web_url="):
        pass
    pid = proc.pid
else:
    pid = ms.start_server(zmq_port=0, web_port=0).process.pid
print(f"child={pid}", flush=True)
sys.stdin.readline()  # until the test says "exit" (or ends us by a signal)
sys.exit(0)
"""


@pytest.mark.parametrize("how", ["exit", "sigterm", "sigkill", "thread", "pdeathsig"])
def test_server_ends_with_its_parent(how: str) -> None:
    """The server child ends when its parent does.

    ``exit``: normal exit (``atexit``); ``sigterm``, ``sigkill``: the parent is killed
    (stdin pipe and PDEATHSIG); ``thread``: started from a thread that ended before, then
    ``kill -9`` (stdin pipe alone; PDEATHSIG would have killed it with the thread);
    ``pdeathsig``: the server run without the stdin pipe, then ``kill -9`` (PDEATHSIG alone).
    """
    parent = subprocess.Popen(
        [sys.executable, "-c", PARENT, how], stdin=subprocess.PIPE, stdout=subprocess.PIPE
    )
    reader = LineReader(parent.stdout)
    try:
        if how == "thread":
            assert reader.expect("alive=").startswith("http://127.0.0.1:")
        child = int(reader.expect("child="))
        started = start_time(child)
        assert started is not None
        assert listening_sockets(child), "the server child is not listening"
        if how == "exit":
            parent.stdin.write(b"exit\n")
            parent.stdin.flush()
        elif how == "sigterm":
            parent.send_signal(signal.SIGTERM)
        else:
            parent.send_signal(signal.SIGKILL)
        parent.wait(timeout=TIMEOUT)
        wait_for(lambda: is_gone(child, started), f"the server {child} to end ({how})")
        assert listening_sockets(child) == []
    finally:
        if parent.poll() is None:
            parent.kill()
            parent.wait(timeout=TIMEOUT)
        parent.stdin.close()
        reader.rest()


def test_a_child_that_never_reports_times_out(monkeypatch: pytest.MonkeyPatch) -> None:
    """A hung child: the wait ends at the timeout with a clear error, and it is stopped."""
    hung = [sys.executable, "-c", "import sys; sys.stdin.read()"]  # prints nothing, ever
    monkeypatch.setattr(ms, "_command", lambda: list(hung))
    before = set(ms._SERVERS)
    with pytest.raises(ViewerError, match=r"reported no URLs after 0\.5 s"):
        ms.start_server(timeout=0.5)
    assert set(ms._SERVERS) == before  # stopped, not kept


def test_the_environment_reaches_the_child(monkeypatch: pytest.MonkeyPatch) -> None:
    """PYTHONPATH is extended (meshcat's folder first), not replaced."""
    extra = str(ROOT / "tests")
    monkeypatch.setenv("PYTHONPATH", extra)
    srv = ms.start_server(zmq_port=0, web_port=0)
    try:
        environ = Path(f"/proc/{srv.process.pid}/environ").read_bytes().split(b"\0")
    finally:
        ms.stop_server(srv.process)
    value = next(e for e in environ if e.startswith(b"PYTHONPATH=")).decode()
    paths = value.split("=", 1)[1].split(os.pathsep)
    assert paths[-1] == extra and (Path(paths[0]) / "meshcat").is_dir()
