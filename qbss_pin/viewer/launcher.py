"""The Meshcat server program of a live viewer, bound to explicit addresses.

``meshcat.servers.zmqserver.ZMQWebSocketBridge`` (meshcat 0.3.2) binds its ZeroMQ socket to
its ``host`` but starts tornado with ``app.listen(port)``: the web page and its websocket
listen on every interface (``0.0.0.0`` and ``[::]``). The bridge class here is meshcat's
with its own ``__init__``: the ZeroMQ socket *and* the HTTP/websocket server bind to explicit
addresses (``127.0.0.1`` by default); the scene tree, the websocket handler, the static files
and the ZeroMQ commands (``url``, ``get_scene``, drawing) stay meshcat's.

:mod:`~qbss_pin.viewer.server` runs this file as a child process and reads the two lines it
prints (``zmq_url=...`` and ``web_url=...``, meshcat's format). It can also be run by hand::

    python -m qbss_pin.viewer.launcher [--host ADDRESS] [--zmq-host ADDRESS]

This module imports nothing of ``qbss_pin`` and, at import, only the standard library: the
child runs it by path (so that it does not import the package), and the parent imports its
address helpers.

Ports are chosen by binding (never by probing, then binding): ``zmq_port, zmq_port + 1, ...``
and ``web_port, web_port + 1, ...`` (meshcat's 6000 and 7000) until a bind succeeds; port 0
lets the system pick. The printed URLs are the ones to connect to: for a wildcard bind
(``0.0.0.0``, ``::``) they name the loopback address of the same family.

The child ends with its parent: ``--watch-stdin`` stops it when its stdin (a pipe whose only
writer is the parent) reaches end of file, which happens when the parent closes it or dies,
even by ``kill -9``; ``--parent-pid`` (Linux) asks the kernel for SIGTERM when the parent
dies (``prctl(PR_SET_PDEATHSIG)``).
"""

from __future__ import annotations

import argparse
import asyncio
import contextlib
import ctypes
import errno
import ipaddress
import os
import signal
import socket
import sys
import threading
from collections.abc import Callable, Sequence
from typing import Any

#: Default bind address: reachable from this machine only.
DEFAULT_HOST = "127.0.0.1"
#: First ZeroMQ and web ports tried (meshcat's defaults).
DEFAULT_ZMQ_PORT = 6000
DEFAULT_WEB_PORT = 7000
#: How many consecutive ports are tried (meshcat's ``MAX_ATTEMPTS``).
DEFAULT_PORT_ATTEMPTS = 1000
#: Errors of ``bind`` after which the next port is tried (Windows reports a reserved port
#: as EACCES); any other error (e.g. EADDRNOTAVAIL: not an address of this host) is fatal.
_PORT_TAKEN = frozenset({errno.EADDRINUSE, errno.EACCES})
_PR_SET_PDEATHSIG = 1


# --------------------------------------------------------------------------------------
# Addresses (also used by the parent)
# --------------------------------------------------------------------------------------


def normalize_host(host: str) -> str:
    """The canonical IP literal of a bind address.

    Args:
        host: An IPv4 or IPv6 address (``"127.0.0.1"``, ``"::1"``, ``"[::1]"``,
            ``"0.0.0.0"``, ``"::"``), or ``"localhost"`` (taken as ``127.0.0.1``: the name
            can resolve to several addresses, and ZeroMQ binds to one).

    Returns:
        The address as :mod:`ipaddress` writes it.

    Raises:
        ValueError: ``host`` is not an IP address.
    """
    text = host.strip()
    if text.lower() == "localhost":
        return DEFAULT_HOST
    if text.startswith("[") and text.endswith("]"):
        text = text[1:-1]
    try:
        return str(ipaddress.ip_address(text))
    except ValueError:
        raise ValueError(
            f"the viewer's bind address must be an IP address such as 127.0.0.1, ::1 or "
            f"0.0.0.0, got {host!r}"
        ) from None


def is_loopback(host: str) -> bool:
    """Whether an address is reachable from this machine only (``127.0.0.0/8``, ``::1``).

    Wildcard addresses (``0.0.0.0``, ``::``) are not: they listen on every interface.
    """
    ip = ipaddress.ip_address(normalize_host(host))
    if isinstance(ip, ipaddress.IPv6Address) and ip.ipv4_mapped is not None:
        ip = ip.ipv4_mapped
    return ip.is_loopback


def is_wildcard(host: str) -> bool:
    """Whether an address means every interface (``0.0.0.0``, ``::``)."""
    return ipaddress.ip_address(normalize_host(host)).is_unspecified


def loopback_of(host: str) -> str:
    """The loopback address of the family of ``host`` (``127.0.0.1`` or ``::1``)."""
    return "::1" if ipaddress.ip_address(normalize_host(host)).version == 6 else DEFAULT_HOST


def connect_host(host: str) -> str:
    """The address a client on this machine connects to for a server bound to ``host``."""
    return loopback_of(host) if is_wildcard(host) else normalize_host(host)


def url_host(host: str) -> str:
    """``host`` as written in a URL (an IPv6 address in brackets)."""
    return f"[{host}]" if ":" in host else host


def url_port(url: str) -> int:
    """The port of ``tcp://host:port`` or ``http://host:port/path``."""
    return int(url.rsplit(":", 1)[1].split("/", 1)[0])


# --------------------------------------------------------------------------------------
# The server (runs in the child)
# --------------------------------------------------------------------------------------


def _bind_range(bind: Callable[[int], Any], first: int, attempts: int, what: str) -> Any:
    """``bind(port)`` for ``first, first + 1, ...`` until a port is free (0: any port)."""
    import zmq

    last: BaseException | None = None
    for port in [0] if first == 0 else range(first, first + attempts):
        try:
            return bind(port)
        except (OSError, zmq.ZMQError) as exc:
            if exc.errno not in _PORT_TAKEN:
                raise
            print(f"{what} port {port} in use, trying another...", file=sys.stderr)
            last = exc
    raise OSError(errno.EADDRINUSE, f"no free {what} port in [{first}, {first + attempts}): {last}")


def _make_bridge_class() -> type:
    """The bridge class (built on first use: importing this module stays cheap)."""
    import tornado.httpserver
    import tornado.ioloop
    import tornado.netutil
    import zmq
    from meshcat.servers.tree import SceneTree
    from meshcat.servers.zmqserver import ZMQWebSocketBridge
    from zmq.eventloop.zmqstream import ZMQStream

    class BoundBridge(ZMQWebSocketBridge):  # type: ignore[misc]
        """Meshcat's ``ZMQWebSocketBridge`` with explicit bind addresses for both servers.

        Meshcat's ``__init__`` is replaced (not called): it would start tornado on every
        interface. The attributes its other methods use are set here: ``websocket_pool``,
        ``app``, ``ioloop``, ``zmq_socket``, ``zmq_stream``, ``zmq_url``, ``web_url``,
        ``fileserver_port``, ``tree``.

        Args:
            host: Bind address of the HTTP and websocket server (an IP literal).
            zmq_host: Bind address of the ZeroMQ socket (default: ``host``).
            zmq_port: First ZeroMQ port tried (0: any free port).
            web_port: First web port tried (0: any free port).
            port_attempts: How many consecutive ports are tried.
        """

        def __init__(
            self,
            host: str = DEFAULT_HOST,
            zmq_host: str | None = None,
            zmq_port: int = DEFAULT_ZMQ_PORT,
            web_port: int = DEFAULT_WEB_PORT,
            port_attempts: int = DEFAULT_PORT_ATTEMPTS,
        ) -> None:
            self.host = normalize_host(host)
            self.zmq_host = normalize_host(zmq_host if zmq_host is not None else host)
            self.websocket_pool: set[Any] = set()
            self.app = self.make_app()
            self.ioloop = tornado.ioloop.IOLoop.current()
            self.tree = SceneTree()
            self.zmq_socket, self.zmq_url = _bind_range(
                self._bind_zmq, zmq_port, port_attempts, "zmq"
            )
            self.zmq_stream = ZMQStream(self.zmq_socket)
            self.zmq_stream.on_recv(self.handle_zmq)
            self.http_server, self.fileserver_port = _bind_range(
                self._bind_web, web_port, port_attempts, "web"
            )
            # the URL a browser on this machine opens (Visualizer.url() asks for it)
            self.web_url = (
                f"http://{url_host(connect_host(self.host))}:{self.fileserver_port}/static/"
            )

        def _bind_zmq(self, port: int) -> tuple[Any, str]:
            sock = self.context.socket(zmq.REP)
            try:
                sock.setsockopt(zmq.LINGER, 0)
                if ":" in self.zmq_host:
                    sock.setsockopt(zmq.IPV6, 1)
                sock.bind(f"tcp://{url_host(self.zmq_host)}:{port or '*'}")
                bound = url_port(sock.getsockopt(zmq.LAST_ENDPOINT).decode())
            except BaseException:
                sock.close(linger=0)
                raise
            return sock, f"tcp://{url_host(connect_host(self.zmq_host))}:{bound}"

        def _bind_web(self, port: int) -> tuple[Any, int]:
            flags = socket.AI_PASSIVE | socket.AI_NUMERICHOST
            sockets = tornado.netutil.bind_sockets(port, address=self.host, flags=flags)
            server = tornado.httpserver.HTTPServer(self.app)
            server.add_sockets(sockets)
            return server, sockets[0].getsockname()[1]  # the system's choice for port 0

        def close(self) -> None:
            """Close both servers."""
            self.http_server.stop()
            self.zmq_stream.close(linger=0)

    return BoundBridge


def _die_with_parent(parent_pid: int) -> None:
    """Linux: get SIGTERM when the parent dies; exit now if it already has."""
    if not sys.platform.startswith("linux"):
        return
    with contextlib.suppress(OSError, AttributeError):
        libc = ctypes.CDLL(None, use_errno=True)
        libc.prctl(_PR_SET_PDEATHSIG, signal.SIGTERM, 0, 0, 0)
    if os.getppid() != parent_pid:  # died before prctl: we were reparented
        sys.exit(0)


def _watch_stdin(stop: Callable[[], None]) -> None:
    """Call ``stop`` (from a daemon thread) when stdin reaches end of file."""

    def watch() -> None:
        with contextlib.suppress(OSError, ValueError):
            while os.read(0, 4096):
                pass
        stop()

    threading.Thread(target=watch, name="meshcat-parent-watch", daemon=True).start()


def main(argv: Sequence[str] | None = None) -> int:
    """Run the server; print ``zmq_url=...`` and ``web_url=...`` on stdout, then serve.

    Args:
        argv: Command-line arguments (default: ``sys.argv[1:]``); ``--help`` lists them.

    Returns:
        The exit status (1: a bind failed, the reason on stderr).
    """
    parser = argparse.ArgumentParser(
        prog="python -m qbss_pin.viewer.launcher",
        description="Serve Meshcat (web page, websocket, ZeroMQ) on explicit addresses.",
    )
    parser.add_argument(
        "--host", default=DEFAULT_HOST, help="web page and websocket bind address (%(default)s)"
    )
    parser.add_argument("--zmq-host", default=None, help="ZeroMQ bind address (default: --host)")
    parser.add_argument("--zmq-port", type=int, default=DEFAULT_ZMQ_PORT, help="first ZMQ port")
    parser.add_argument("--web-port", type=int, default=DEFAULT_WEB_PORT, help="first web port")
    parser.add_argument("--port-attempts", type=int, default=DEFAULT_PORT_ATTEMPTS)
    parser.add_argument("--parent-pid", type=int, default=None, help="end when it dies (Linux)")
    parser.add_argument("--watch-stdin", action="store_true", help="end at end of stdin")
    args = parser.parse_args(argv)
    try:
        host = normalize_host(args.host)
        zmq_host = normalize_host(args.zmq_host) if args.zmq_host is not None else host
    except ValueError as exc:
        parser.error(str(exc))
    if args.parent_pid is not None:
        _die_with_parent(args.parent_pid)

    import zmq

    loop = asyncio.new_event_loop()
    asyncio.set_event_loop(loop)
    try:
        bridge = _make_bridge_class()(
            host=host,
            zmq_host=zmq_host,
            zmq_port=args.zmq_port,
            web_port=args.web_port,
            port_attempts=args.port_attempts,
        )
    except (OSError, zmq.ZMQError) as exc:
        print(f"cannot bind: {exc}", file=sys.stderr)
        return 1
    if args.watch_stdin:
        _watch_stdin(lambda: loop.call_soon_threadsafe(loop.stop))
    print(f"zmq_url={bridge.zmq_url}")
    print(f"web_url={bridge.web_url}", flush=True)
    # Nothing else goes to stdout (meshcat prints some errors there): the parent's reader
    # sees the end of the pipe, and no pipe can fill up.
    os.dup2(2, 1)
    try:
        bridge.run()
    except KeyboardInterrupt:
        pass
    finally:
        bridge.close()
    return 0


if __name__ == "__main__":
    sys.exit(main())
