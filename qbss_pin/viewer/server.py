"""The local Meshcat server of a live viewer: a child process, on loopback, never orphaned.

:func:`start_server` runs :mod:`~qbss_pin.viewer.launcher` as a child process: its web page,
websocket and ZeroMQ socket listen on ``127.0.0.1`` unless asked otherwise (``host=``; a
one-line warning on stderr then says that the viewer is reachable from the network). The
child is run by the path of its file, so it imports Meshcat and not ``qbss_pin``.

The server ends with this process, however it ends:

- :func:`stop_server` (called by :meth:`~qbss_pin.viewer.cell_viewer.CellViewer.close`)
  closes the child's stdin pipe: the child stops at end of file, which the kernel also
  delivers when this process dies, even by ``kill -9``;
- on Linux, a server started from the main thread also gets SIGTERM from the kernel when
  this process dies (``PR_SET_PDEATHSIG``; the kernel sends it when the starting *thread*
  ends, hence main thread only);
- every server still running is stopped at exit, and a live viewer installs SIGTERM/SIGHUP
  handlers that close it and exit (Ctrl-C raises ``KeyboardInterrupt``; the child is in
  its own session, so a terminal's Ctrl-C reaches this process only).
"""

from __future__ import annotations

import atexit
import contextlib
import os
import queue
import signal
import socket
import subprocess
import sys
import tempfile
import threading
import time
import weakref
from collections.abc import Callable
from pathlib import Path
from typing import IO, TYPE_CHECKING, Any, NamedTuple

from qbss_pin.errors import ViewerError
from qbss_pin.viewer import launcher
from qbss_pin.viewer.launcher import (
    DEFAULT_HOST,
    DEFAULT_PORT_ATTEMPTS,
    DEFAULT_WEB_PORT,
    DEFAULT_ZMQ_PORT,
    is_loopback,
    is_wildcard,
    loopback_of,
    normalize_host,
    url_host,
    url_port,
)

if TYPE_CHECKING:
    from qbss_pin.viewer.cell_viewer import CellViewer

__all__ = [
    "DEFAULT_HOST",
    "MeshcatServer",
    "connect_visualizer",
    "exposure_warning",
    "start_server",
    "stop_server",
]

#: The child's program: ``launcher.py`` run by path, without the directory of the ``-c``
#: command (the working directory) on ``sys.path``.
_BOOTSTRAP = (
    "import runpy, sys; del sys.path[0]; path = sys.argv[1]; sys.argv = sys.argv[1:]; "
    "runpy.run_path(path, run_name='__main__')"
)


class MeshcatServer(NamedTuple):
    """A running server child process; unpacks as ``(process, zmq_url, web_url, ...)``.

    Attributes:
        process: The child process.
        zmq_url: Its ZeroMQ command socket, e.g. ``tcp://127.0.0.1:6000``.
        web_url: The page a browser on this machine opens, e.g.
            ``http://127.0.0.1:7000/static/``.
        host: Bind address of the web page and websocket.
        zmq_host: Bind address of the ZeroMQ socket.
    """

    process: subprocess.Popen[bytes]
    zmq_url: str
    web_url: str
    host: str
    zmq_host: str


# --------------------------------------------------------------------------------------
# Exposure
# --------------------------------------------------------------------------------------


def exposure_warning(host: str, zmq_host: str, web_url: str, zmq_url: str) -> str | None:
    """The one-line warning for a server bound to a non-loopback address, or ``None``.

    Args:
        host: Bind address of the web page and websocket.
        zmq_host: Bind address of the ZeroMQ socket.
        web_url: The server's web URL (for its port).
        zmq_url: The server's ZeroMQ URL (for its port).

    Returns:
        ``"warning: the Meshcat viewer is reachable from the network (...)..."``, or
        ``None`` when both addresses are loopback.
    """
    exposed = []
    if not is_loopback(host):
        exposed.append(f"web page and websocket on {url_host(host)}:{url_port(web_url)}")
    if not is_loopback(zmq_host):
        exposed.append(f"ZeroMQ command socket on {url_host(zmq_host)}:{url_port(zmq_url)}")
    if not exposed:
        return None
    if is_wildcard(host):
        exposed.append(f"e.g. http://{socket.gethostname()}:{url_port(web_url)}/static/")
    can = "watch and change" if not is_loopback(zmq_host) else "watch"
    return (
        f"warning: the Meshcat viewer is reachable from the network ({'; '.join(exposed)}): "
        f"anyone who can reach this machine can {can} the scene"
    )


def _print_warning(message: str) -> None:
    print(message, file=sys.stderr, flush=True)


# --------------------------------------------------------------------------------------
# Start and stop
# --------------------------------------------------------------------------------------

#: Servers started by :func:`start_server` and not yet stopped (strong references: a
#: server lives while its stdin pipe is open, i.e. until it is stopped or we exit).
_SERVERS: set[subprocess.Popen[bytes]] = set()
_ATEXIT_REGISTERED = False


def _command() -> list[str]:
    """The child's command line (without the server's options)."""
    return [sys.executable, "-u", "-c", _BOOTSTRAP, str(Path(launcher.__file__).resolve())]


def _read_urls(stream: IO[bytes], out: queue.Queue[tuple[str, str] | None]) -> None:
    """Put ``(key, value)`` of each ``zmq_url=``/``web_url=`` line, then ``None`` at EOF."""
    try:
        for raw in stream:
            key, sep, value = raw.decode("utf-8", "replace").strip().partition("=")
            if sep and key in ("zmq_url", "web_url"):
                out.put((key, value))
    except (OSError, ValueError):
        pass
    finally:
        out.put(None)
        with contextlib.suppress(OSError):
            stream.close()


def _wait_for_urls(
    lines: queue.Queue[tuple[str, str] | None], timeout: float
) -> tuple[dict[str, str], str]:
    """The URLs the child reports, and ``""`` or what went wrong."""
    urls: dict[str, str] = {}
    deadline = time.monotonic() + timeout
    while len(urls) < 2:
        try:
            item = lines.get(timeout=max(deadline - time.monotonic(), 0.0))
        except queue.Empty:
            return urls, f"reported no URLs after {timeout:g} s"
        if item is None:  # stdout closed before both URLs: the child is exiting
            return urls, "exited"
        urls[item[0]] = item[1]
    return urls, ""


def start_server(
    host: str = DEFAULT_HOST,
    *,
    zmq_host: str | None = None,
    zmq_port: int = DEFAULT_ZMQ_PORT,
    web_port: int = DEFAULT_WEB_PORT,
    port_attempts: int = DEFAULT_PORT_ATTEMPTS,
    timeout: float = 60.0,
    warn: Callable[[str], None] | None = _print_warning,
) -> MeshcatServer:
    """Start a Meshcat server child process whose web page listens on ``host``.

    Args:
        host: Bind address of the web page and websocket: ``127.0.0.1`` (default) or
            ``::1`` for this machine only; ``0.0.0.0`` (every IPv4 interface), ``::``
            (every IPv6 interface) or one interface's address to expose the viewer (a
            warning is then given).
        zmq_host: Bind address of the ZeroMQ command socket (default: ``host`` if it is
            loopback, else the loopback address of its family: the viewer's own process is
            the only client it needs).
        zmq_port: First ZeroMQ port tried (0: any free port).
        web_port: First web port tried (0: any free port).
        port_attempts: How many consecutive ports are tried.
        timeout: Seconds to wait for the child to report its URLs (a guard against a hung
            child; the wait ends as soon as it reports or exits).
        warn: Called with the one-line warning when an address is not loopback (default:
            print it on stderr); ``None``: no warning.

    Returns:
        The server; stop it with :func:`stop_server` (or let this process exit).

    Raises:
        ViewerError: ``host`` or ``zmq_host`` is not an IP address, or the server did not
            start (e.g. ``host`` is no address of this machine; the child's error is in the
            message).
    """
    global _ATEXIT_REGISTERED
    try:
        host = normalize_host(host)
        zmq_host = normalize_host(zmq_host) if zmq_host is not None else None
    except ValueError as exc:
        raise ViewerError(str(exc)) from None
    if zmq_host is None:
        zmq_host = host if is_loopback(host) else loopback_of(host)
    command = [
        *_command(),
        "--host", host, "--zmq-host", zmq_host,
        "--zmq-port", str(zmq_port), "--web-port", str(web_port),
        "--port-attempts", str(port_attempts), "--watch-stdin",
    ]  # fmt: skip
    if threading.current_thread() is threading.main_thread():
        command += ["--parent-pid", str(os.getpid())]  # PDEATHSIG follows the thread
    import meshcat

    env = dict(os.environ)  # meshcat may be on sys.path only (e.g. Colab): pass it on
    paths = [str(Path(meshcat.__file__).resolve().parent.parent), env.get("PYTHONPATH", "")]
    env["PYTHONPATH"] = os.pathsep.join(p for p in paths if p)
    log = tempfile.TemporaryFile()  # the server logs every websocket: never a pipe to fill
    try:
        proc = subprocess.Popen(
            command,
            stdin=subprocess.PIPE,  # its end of file tells the child that we are gone
            stdout=subprocess.PIPE,
            stderr=log,
            env=env,
            start_new_session=True,  # a terminal's Ctrl-C goes to us, not to the server
        )
        assert proc.stdout is not None
        lines: queue.Queue[tuple[str, str] | None] = queue.Queue()
        threading.Thread(
            target=_read_urls, args=(proc.stdout, lines), name="meshcat-urls", daemon=True
        ).start()
        urls, problem = _wait_for_urls(lines, timeout)
        if problem:
            stop_server(proc)
            if problem == "exited":
                problem = f"exited with status {proc.returncode}"
            log.seek(0)
            stderr = log.read().decode("utf-8", "replace").strip()
            raise ViewerError(f"the Meshcat server {problem}: {stderr or '(no output)'}")
    finally:
        log.close()  # the child keeps its own descriptor
    _SERVERS.add(proc)
    if not _ATEXIT_REGISTERED:
        _ATEXIT_REGISTERED = True
        atexit.register(stop_all_servers)
    server = MeshcatServer(proc, urls["zmq_url"], urls["web_url"], host, zmq_host)
    message = exposure_warning(host, zmq_host, server.web_url, server.zmq_url)
    if message is not None and warn is not None:
        warn(message)
    return server


def stop_server(proc: subprocess.Popen[bytes], timeout: float = 10.0) -> None:
    """Stop a server child: close its stdin (it exits), then SIGTERM, then SIGKILL.

    Idempotent; the child is always reaped.

    Args:
        proc: The child process (:attr:`MeshcatServer.process`).
        timeout: Seconds to wait after each step before the next.
    """
    _SERVERS.discard(proc)
    if proc.stdin is not None:
        with contextlib.suppress(OSError):
            proc.stdin.close()
    for action in (None, proc.terminate, proc.kill):
        if action is not None:
            with contextlib.suppress(ProcessLookupError):
                action()
        try:
            proc.wait(timeout=timeout)
            return
        except subprocess.TimeoutExpired:
            continue
    proc.wait()


def stop_all_servers() -> None:
    """Stop every server started by :func:`start_server` (run at exit)."""
    for proc in list(_SERVERS):
        stop_server(proc)


# --------------------------------------------------------------------------------------
# Client
# --------------------------------------------------------------------------------------

_WINDOW_CLASS: type | None = None


def connect_visualizer(zmq_url: str) -> Any:
    """A ``meshcat.Visualizer`` on a running server (it prints the web URL, as meshcat does).

    Unlike ``meshcat.Visualizer(zmq_url=...)``, it also connects to an IPv6 URL
    (``tcp://[::1]:6000``; meshcat's socket is IPv4 only and would wait forever), and does
    not leak the ZeroMQ socket that meshcat replaces after asking for the URL.

    Args:
        zmq_url: The server's ZeroMQ URL.

    Returns:
        The visualizer.
    """
    global _WINDOW_CLASS
    import meshcat
    import zmq
    from meshcat.visualizer import ViewerWindow

    if _WINDOW_CLASS is None:
        context = zmq.Context()
        context.setsockopt(zmq.IPV6, 1)

        class _Window(ViewerWindow):  # type: ignore[misc]
            """Meshcat's window with an IPv6-capable context, closing what it replaces."""

            def connect_zmq(self) -> None:
                """Connect a new REQ socket (meshcat leaks the one it replaces)."""
                old = getattr(self, "zmq_socket", None)
                if old is not None:
                    old.close(linger=0)
                super().connect_zmq()

            def close(self) -> None:
                """Close the ZeroMQ socket (``Visualizer.close`` calls it; meshcat's lacks it)."""
                self.zmq_socket.close(linger=0)

        _Window.context = context
        _WINDOW_CLASS = _Window
    window = _WINDOW_CLASS(zmq_url=zmq_url, start_server=False, server_args=[])
    return meshcat.Visualizer(window=window)


# --------------------------------------------------------------------------------------
# Viewers closed at exit and on SIGTERM / SIGHUP
# --------------------------------------------------------------------------------------


def _close_all() -> None:
    for viewer in list(_LIVE):
        viewer.close()


def _register_cleanup(viewer: CellViewer) -> None:
    """Close ``viewer`` at exit and on SIGTERM / SIGHUP (Ctrl-C raises KeyboardInterrupt)."""
    global _HANDLERS_INSTALLED
    _LIVE.add(viewer)
    if _HANDLERS_INSTALLED:
        return
    _HANDLERS_INSTALLED = True
    atexit.register(_close_all)
    if threading.current_thread() is not threading.main_thread():
        return
    for signum in (signal.SIGTERM, signal.SIGHUP):
        previous = signal.getsignal(signum)

        def handler(sig: int, frame: Any, previous: Any = previous) -> None:
            _close_all()
            if callable(previous):
                previous(sig, frame)
            else:
                raise SystemExit(128 + sig)

        signal.signal(signum, handler)


_LIVE: weakref.WeakSet[CellViewer] = weakref.WeakSet()
_HANDLERS_INSTALLED = False
