"""The local Meshcat server of a live viewer: started as a child process, never orphaned.

The server is shut down by :meth:`~qbss_pin.viewer.cell_viewer.CellViewer.close`, at exit,
on SIGTERM/SIGHUP, and by ``PR_SET_PDEATHSIG`` on Linux when this process dies.
"""

from __future__ import annotations

import atexit
import contextlib
import os
import signal
import subprocess
import sys
import tempfile
import threading
import time
import weakref
from pathlib import Path
from typing import TYPE_CHECKING, Any

import numpy as np
from numpy.typing import NDArray

from qbss_pin.errors import ViewerError

if TYPE_CHECKING:
    from qbss_pin.viewer.cell_viewer import CellViewer

Array = NDArray[np.float64]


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


def _die_with_parent() -> None:  # pragma: no cover - runs in the child
    """Ask Linux to SIGTERM the server when the Python process dies (even by SIGKILL)."""
    os.setsid()
    with contextlib.suppress(Exception):
        import ctypes

        ctypes.CDLL("libc.so.6", use_errno=True).prctl(1, signal.SIGTERM)  # PR_SET_PDEATHSIG


def _start_server(timeout: float = 20.0) -> tuple[subprocess.Popen, str, str]:
    """Start ``meshcat.servers.zmqserver`` (HTTP and zmq on 127.0.0.1).

    Returns:
        ``(process, zmq_url, web_url)``.
    """
    import meshcat

    env = dict(os.environ)
    env["PYTHONPATH"] = str(Path(meshcat.__file__).resolve().parent.parent)
    log = tempfile.TemporaryFile()
    proc = subprocess.Popen(
        [sys.executable, "-u", "-m", "meshcat.servers.zmqserver"],
        stdin=subprocess.DEVNULL,
        stdout=subprocess.PIPE,
        stderr=log,  # the server logs every websocket there: never a pipe that can fill up
        env=env,
        preexec_fn=_die_with_parent if sys.platform.startswith("linux") else None,
        start_new_session=not sys.platform.startswith("linux"),
    )
    urls: dict[str, str] = {}
    deadline = time.monotonic() + timeout
    assert proc.stdout is not None
    while len(urls) < 2:
        line = proc.stdout.readline().decode("utf-8", "replace").strip()
        if "=" in line:
            key, value = line.split("=", 1)
            if key in ("zmq_url", "web_url"):
                urls[key] = value
        if (not line and proc.poll() is not None) or time.monotonic() > deadline:
            _stop_server(proc)
            log.seek(0)
            raise ViewerError(
                "the meshcat server did not start: " + log.read().decode("utf-8", "replace")
            )
    proc.stdout.close()  # nothing else is printed on stdout; do not leave a pipe to fill
    log.close()
    return proc, urls["zmq_url"], urls["web_url"]


def _stop_server(proc: subprocess.Popen) -> None:
    if proc.poll() is None:
        with contextlib.suppress(ProcessLookupError):
            proc.terminate()
        try:
            proc.wait(timeout=5)
        except subprocess.TimeoutExpired:
            proc.kill()
            proc.wait(timeout=5)


_LIVE: weakref.WeakSet[CellViewer] = weakref.WeakSet()


_HANDLERS_INSTALLED = False
