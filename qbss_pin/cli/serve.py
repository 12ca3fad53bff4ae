"""``qbss-pin serve``: a resident server that runs ``qbss-pin`` commands without a cold start.

A ``qbss-pin`` process spends about a second starting Python and importing NumPy, SciPy,
Pinocchio, Numba and Matplotlib, and half a second loading the compiled kernels, before
its first simulated step: as long as the whole 20 s paper run of one controller. While
iterating on gains, that is most of the wait. ``qbss-pin serve`` pays it once: it imports
everything, loads every kernel (:func:`~qbss_pin.studies.warmup.warm_up`) and warms the
figure and HTML writers, then waits on a private Unix socket. Each ``qbss-pin`` command
started meanwhile (:mod:`qbss_pin.cli.resident_client`) is run by a child forked from the
server ahead of time (a spare, which takes the next connection itself: :class:`_Spare`), a
copy that starts with all of it loaded, in the command's own folder, environment and umask,
writing to the command's own terminal or pipes; its exit status is the command's. The
results are those of a command run on its own: the same code on the same inputs, in a fresh
copy of a process that has run nothing but the warm-up.

The server listens on ``<socket folder>/<key>.sock`` (mode 0600 in a 0700 folder, see
:func:`~qbss_pin.cli.resident_client.socket_folder`) and serves only the user who started
it (checked on each connection with ``SO_PEERCRED``). It stops after ``--idle`` minutes
without a command (30 by default), on ``qbss-pin serve --stop``, or on Ctrl-C; a command
already running finishes first. Editing the package, reinstalling it or changing the
environment variables read at import gives a new key: commands then run on their own until
a server is started for it.
"""

from __future__ import annotations

import argparse
import contextlib
import gc
import json
import os
import select
import signal
import socket
import struct
import subprocess
import sys
import tempfile
import time
import traceback
from pathlib import Path
from typing import Any

from qbss_pin.cli.resident_client import (
    REQUEST_HEADER_SIZE,
    package_root,
    private_folder_problem,
    request_header,
    server_key,
    socket_folder,
    socket_path,
)

#: Minutes without a command after which a server stops.
DEFAULT_IDLE_MINUTES = 30.0
#: Seconds a connected command has to send its request.
_REQUEST_TIMEOUT = 10.0
_STOP = b"stop"


def register_cli(sub: Any) -> None:
    """Add ``qbss-pin serve`` to the sub-command parsers ``sub``."""
    serve = sub.add_parser(
        "serve",
        help="keep a warm server that runs later qbss-pin commands without a cold start",
        description="Import every library and load every compiled kernel once, then run "
        "each qbss-pin command started meanwhile, by this user and for this installation, "
        "in a forked copy of this warm process: a command then costs little more than its "
        "runs. Stops after --idle minutes without a command, on --stop, or on Ctrl-C. "
        "Set QBSS_PIN_NO_SERVER=1 to run a command on its own.",
    )
    serve.add_argument(
        "--idle",
        type=float,
        default=DEFAULT_IDLE_MINUTES,
        metavar="MINUTES",
        help=f"stop after this many minutes without a command (default {DEFAULT_IDLE_MINUTES:g})",
    )
    serve.add_argument(
        "--background", action="store_true", help="detach, and return once the server is ready"
    )
    serve.add_argument("--stop", action="store_true", help="stop this installation's server")
    serve.add_argument(
        "--status", action="store_true", help="say whether a server runs for this installation"
    )
    serve.set_defaults(func=_cmd_serve)


def _cmd_serve(args: argparse.Namespace) -> int:
    from qbss_pin.errors import QbssPinError

    if args.idle <= 0:
        raise QbssPinError(f"--idle {args.idle:g}: give a positive number of minutes")
    path = socket_path()
    if args.stop:
        if not _answers(path):
            print(f"no server runs for this installation ({path})")
            return 0
        _send_stop(path)
        print(f"stopped the server at {path}")
        return 0
    if args.status:
        state = "runs" if _answers(path) else "does not run"
        print(f"a server {state} for this installation ({path})")
        return 0
    if args.background:
        return _start_in_background(path, args.idle)
    return serve(args.idle * 60.0)


def serve(idle_s: float, path: Path | None = None) -> int:
    """Warm up, then serve commands until ``idle_s`` seconds pass without one.

    Args:
        idle_s: Idle time [s] after which the server stops.
        path: Socket path (default: this installation's, :func:`socket_path`).

    Returns:
        The exit status: 0 after a stop, 1 if a server already answers at ``path``.
    """
    from qbss_pin.errors import QbssPinError
    from qbss_pin.utils.forking import fork_is_safe

    path = path or socket_path(server_key())
    _private_folder(path.parent)
    if _answers(path):
        print(f"qbss-pin serve: a server already runs at {path}", file=sys.stderr)
        return 1
    print("qbss-pin serve: warming up (imports, compiled kernels, figures) ...", flush=True)
    start = time.perf_counter()
    _warm_up()
    if not fork_is_safe():
        raise QbssPinError("qbss-pin serve needs a single-threaded Linux process to fork from")
    listener = socket.socket(socket.AF_UNIX, socket.SOCK_STREAM)
    with contextlib.suppress(FileNotFoundError):
        path.unlink()  # a stale socket: nothing answered above
    old_mask = os.umask(0o177)  # the socket is created 0600
    try:
        listener.bind(str(path))
    finally:
        os.umask(old_mask)
    listener.listen(16)
    listener.setblocking(False)  # a spare that loses a connection to another goes on waiting
    stopping = {"now": False}

    def stop(_signum: int, _frame: object) -> None:
        stopping["now"] = True

    signal.signal(signal.SIGTERM, stop)
    signal.signal(signal.SIGINT, stop)
    print(
        f"qbss-pin serve: ready in {time.perf_counter() - start:.1f} s at {path} (pid "
        f"{os.getpid()}); commands by this user run here until {idle_s / 60:g} min pass "
        "without one, qbss-pin serve --stop, or Ctrl-C",
        flush=True,
    )
    spare = _Spare(listener)
    children: set[int] = set()  # the commands running
    last = time.monotonic()
    try:
        spare.fork()
        while not stopping["now"] and (children or time.monotonic() - last < idle_s):
            _reap(children)
            for news, pid in spare.wait(0.5):
                if news == _TOOK:
                    children.add(pid)
                    last = time.monotonic()
                stopping["now"] |= news == _STOPPED
                if pid == spare.pid and not stopping["now"]:
                    spare.fork()  # the next command's
            if not stopping["now"] and not spare.alive():
                spare.fork()  # the spare ended before it said so (a quick command), or died
    finally:
        with contextlib.suppress(FileNotFoundError):
            path.unlink()  # new commands run on their own from now on
        spare.close()  # (one it was already reading runs to its end)
        listener.close()
        for pid in children:  # let running commands finish; they hold their own sockets
            with contextlib.suppress(ChildProcessError):
                os.waitpid(pid, 0)
    print("qbss-pin serve: stopped", flush=True)
    return 0


#: What a spare tells the server (a line ``<word> <its pid>`` on a pipe): it took a
#: command; it got a stop request.
_TOOK, _STOPPED = "took", "stop"


class _Spare:
    """The server's spare: a child forked ahead of time, which takes the next command.

    A fork of the warm server copies the page tables of its 400 MB: 10-15 ms that a command
    would wait for if the server forked on its request. Instead one spare, forked while the
    server waits, takes the next connection itself (:func:`_take_next`), tells the server
    (a line on a pipe) and runs the command; the server forks the next spare meanwhile. A
    spare ends when the server closes its end of the other pipe (a stop, or the server
    killed: the pipe closes with it), without taking a command. While it waits, it copies
    the pages a command would copy first (:func:`_copy_ahead`) and lets the saving threads
    run once (:func:`~qbss_pin.simulation.npz_writer.warm_up`).
    """

    def __init__(self, listener: socket.socket) -> None:
        self.listener = listener
        self.news, self._news_in = os.pipe()  # spare -> server: _TOOK or _STOPPED lines
        self._end, self._ended = os.pipe()  # server -> spare: closed when the server stops
        self._partial = b""  # the start of a line not read whole yet
        self.pid = 0

    def fork(self) -> None:
        """Fork the next spare."""
        pid = os.fork()
        if pid == 0:  # the spare: wait for a command, run it, then leave, whatever happens
            status = 1
            try:
                os.close(self.news)
                os.close(self._ended)
                status = _take_next(self.listener, self._news_in, self._end)
            finally:
                os._exit(status)  # never back into the server's loop
        self.pid = pid

    def wait(self, timeout: float) -> list[tuple[str, int]]:
        """What the spares said within ``timeout`` seconds: ``(_TOOK or _STOPPED, pid)`` each."""
        ready, _, _ = select.select([self.news], [], [], timeout)
        if not ready:
            return []
        *lines, self._partial = (self._partial + os.read(self.news, 4096)).split(b"\n")
        return [(word.decode(), int(pid)) for word, pid in (line.split() for line in lines)]

    def alive(self) -> bool:
        """Whether the current spare still waits (it ends only on a command or a stop)."""
        if not self.pid:
            return False
        with contextlib.suppress(ChildProcessError):
            done, _status = os.waitpid(self.pid, os.WNOHANG)
            return not done
        return False

    def close(self) -> None:
        """End the waiting spare (it sees its pipe close) and wait for it."""
        os.close(self._ended)
        os.close(self._end)
        if self.alive():
            with contextlib.suppress(ChildProcessError):
                os.waitpid(self.pid, 0)
        os.close(self.news)
        os.close(self._news_in)


def _take_next(listener: socket.socket, news: int, end: int) -> int:
    """In a spare: take the next command and run it; 0 when the server stops first.

    Requests that carry no command (a ``--status`` probe, another user's connection) are
    dropped and the spare goes on waiting; a stop request is passed on to the server.
    """
    gc.freeze()  # what the server allocated since its warm-up
    signal.signal(signal.SIGTERM, signal.SIG_DFL)
    signal.signal(signal.SIGINT, signal.SIG_IGN)  # the server's Ctrl-C: it ends us
    _copy_ahead()
    from qbss_pin.simulation.npz_writer import warm_up as warm_up_saving

    warm_up_saving()  # the threads' heaps that saving a result would wait for
    while True:
        ready, _, _ = select.select([listener, end], [], [])
        if end in ready:  # the server closed its end: it stops
            return 0
        try:
            connection, _ = listener.accept()
        except (BlockingIOError, InterruptedError):
            continue
        with connection:
            request = _read_request(connection)
            if request is None:
                continue
            if request == _STOP:
                os.write(news, f"{_STOPPED} {os.getpid()}\n".encode())
                return 0
            payload, fds = request
            line = f"qbss-pin serve: {' '.join(payload['argv'])} (pid {os.getpid()})"
            with contextlib.suppress(OSError, ValueError):  # the server's log may be gone
                print(line, flush=True)
            os.write(news, f"{_TOOK} {os.getpid()}\n".encode())
            os.close(news)
            os.close(end)
            listener.close()
            return _run_command(connection, payload, fds)


def _copy_ahead() -> None:
    """Copy now, while the spare waits, the server's pages a command would copy first.

    A forked child shares the server's memory until it writes to it; each first write to
    a page then costs a copy. Every Python object a command uses is written to (its
    reference count), so the spare touches each object the collector knows once (a list
    of them), which copies the pages that hold them (about 70 MB) before the command
    starts: about 10 ms less per command (docs/performance.md, round 10).
    """
    gc.unfreeze()
    gc.get_objects()
    gc.freeze()


def import_package() -> list[str]:
    """Import every module of the package (but ``__main__``); their names.

    A child then imports none of them when its command first needs it (a run that writes
    its report paid 4-5 ms for ``qbss_pin.studies.report``). About 20 ms once, mostly
    modules a command would load anyway.
    """
    import importlib
    import pkgutil

    names = [
        module.name
        for module in pkgutil.walk_packages([package_root()], "qbss_pin.")
        if module.name.rpartition(".")[2] != "__main__"
    ]
    for name in names:
        importlib.import_module(name)
    return names


def _warm_up() -> None:
    """Import and load everything a command may use, so that each child starts with it."""
    from qbss_pin.cli.commands import command_parser
    from qbss_pin.studies.figures import plot_study
    from qbss_pin.studies.figures import warm_up as warm_up_figures
    from qbss_pin.studies.scenario import CONTROLLERS
    from qbss_pin.studies.study import simulate_scenario
    from qbss_pin.studies.warmup import warm_up
    from qbss_pin.viewer.html import warm_up as warm_up_html
    from qbss_pin.viewer.html import write_html

    import_package()
    command_parser()  # the commands' parser, with the modules they are registered from
    warm_up()  # every compiled kernel (compiled once if the cache is cold)
    warm_up_html()
    # a short study drawn once: the figures' and the page's code paths, fonts and labels
    results = {
        name: simulate_scenario("paper", name, horizon=0.05, progress=False) for name in CONTROLLERS
    }
    with tempfile.TemporaryDirectory(prefix="qbss-pin-serve-") as folder:
        plot_study(results, folder)
        write_html(results, Path(folder) / "run.html")
    warm_up_figures(runs=len(CONTROLLERS))  # then an empty figure of each layout, for them
    gc.collect()
    gc.freeze()  # the children's collector leaves the warm objects alone (see forking)


def _private_folder(folder: Path) -> None:
    """Create ``folder`` (mode 0700) or check that it is private to this user."""
    from qbss_pin.errors import QbssPinError

    folder.mkdir(mode=0o700, parents=True, exist_ok=True)
    problem = private_folder_problem(folder)
    if problem is not None:
        raise QbssPinError(f"cannot serve from {folder}: {problem}")


def _answers(path: Path) -> bool:
    """Whether a server accepts connections at ``path``."""
    if not path.exists():
        return False
    with socket.socket(socket.AF_UNIX, socket.SOCK_STREAM) as probe:
        try:
            probe.connect(str(path))
        except OSError:
            return False
        probe.sendall(request_header(0))  # an empty request: the server drops it
    return True


def _send_stop(path: Path) -> None:
    with socket.socket(socket.AF_UNIX, socket.SOCK_STREAM) as connection:
        connection.connect(str(path))
        connection.sendall(request_header(len(_STOP)) + _STOP)
    for _ in range(200):  # the server removes its socket as it stops
        if not path.exists():
            return
        time.sleep(0.05)


def _read_request(connection: socket.socket) -> tuple[dict, list[int]] | bytes | None:
    """The request of a connection: ``(payload, fds)``, :data:`_STOP`, or ``None`` (dropped).

    Only this user's commands are read (the peer's uid, ``SO_PEERCRED``).
    """
    creds = connection.getsockopt(socket.SOL_SOCKET, socket.SO_PEERCRED, struct.calcsize("3i"))
    _pid, uid, _gid = struct.unpack("3i", creds)
    if uid != os.getuid():
        return None
    connection.settimeout(_REQUEST_TIMEOUT)
    fds: list[int] = []
    try:
        data, fds, _flags, _addr = socket.recv_fds(connection, 1 << 16, 3)
        if len(data) < REQUEST_HEADER_SIZE:
            raise ValueError("short request")
        size = int.from_bytes(data[:REQUEST_HEADER_SIZE], "big")
        body = data[REQUEST_HEADER_SIZE:]
        while len(body) < size:
            chunk = connection.recv(size - len(body))
            if not chunk:
                raise ValueError("truncated request")
            body += chunk
        if body == _STOP or size == 0:
            for fd in fds:
                os.close(fd)
            return _STOP if body == _STOP else None
        payload = json.loads(body)
        if len(fds) != 3 or not isinstance(payload.get("argv"), list):
            raise ValueError("a request needs argv and three file descriptors")
    except (OSError, ValueError):
        for fd in fds:
            os.close(fd)
        return None
    connection.settimeout(None)
    return payload, fds


def _run_command(connection: socket.socket, payload: dict, fds: list[int]) -> int:
    """In the forked child: become the command's process, run it, report its status."""
    gc.freeze()  # what the server allocated since its warm-up
    os.setpgid(0, 0)  # out of the server's process group: its Ctrl-C is not ours
    signal.signal(signal.SIGINT, signal.default_int_handler)
    signal.signal(signal.SIGTERM, signal.SIG_DFL)
    log = os.dup(1)  # the server's log (non-inheritable), before the command's streams
    for target, fd in enumerate(fds):
        os.dup2(fd, target)
        os.close(fd)
    sys.stdout.reconfigure(line_buffering=os.isatty(1))
    os.chdir(payload["cwd"])
    os.environ.clear()
    os.environ.update(payload["env"])
    os.umask(int(payload["umask"]))
    sys.argv = ["qbss-pin", *payload["argv"]]
    with contextlib.suppress(OSError):
        connection.sendall(f"pid {os.getpid()}\n".encode())
    _end_with_client(connection, log, " ".join(payload["argv"]))
    code = _status_of(payload["argv"])
    _stop_watching(connection)  # the client closes the connection once it has the status
    with contextlib.suppress(OSError, ValueError):
        sys.stdout.flush()
        sys.stderr.flush()
    _release_streams()
    with contextlib.suppress(OSError):
        connection.sendall(f"exit {code}\n".encode())
    return 0


#: Seconds a command whose client went away has to stop on its Ctrl-C before the kernel
#: ends it (SIGALRM's default action): a safety net for a command that does not stop.
CLIENT_GONE_GRACE_S = 3


def _end_with_client(connection: socket.socket, log: int, command: str) -> None:
    """Stop this command as a Ctrl-C would as soon as its client goes away.

    The client (:mod:`~qbss_pin.cli.resident_client`) waits on ``connection`` for the exit
    status and sends nothing more after its request, so the connection becomes readable only
    when the client's end closes: the client ended (``kill -9``, its terminal closed, an
    error). The kernel tells this process at once (``O_ASYNC``: a SIGIO, no thread, so that
    the command may still fork its runs' children); the handler writes a line to the
    server's log (``log``) and gives the command a SIGINT, which stops it, its children and
    its staging folder as Ctrl-C does (:func:`~qbss_pin.utils.forking.held_signals` keeps
    it out of a fork). If the command has not ended :data:`CLIENT_GONE_GRACE_S` seconds
    later, SIGALRM ends it. A command on its own dies with its terminal or ``kill -9``; a
    served one now ends as soon.
    """
    import fcntl

    fd = connection.fileno()

    def client_gone() -> bool:
        try:
            return connection.recv(1, socket.MSG_PEEK | socket.MSG_DONTWAIT) == b""
        except BlockingIOError:
            return False
        except OSError:  # reset by the peer: gone too
            return True

    def on_io(_signum: int, _frame: object) -> None:
        if not client_gone():
            return
        signal.signal(signal.SIGIO, signal.SIG_IGN)  # once
        line = (
            f"qbss-pin serve: the client of {command} (pid {os.getpid()}) went away; stopping it\n"
        )
        with contextlib.suppress(OSError):
            os.write(log, line.encode(errors="replace"))
        signal.signal(signal.SIGALRM, signal.SIG_DFL)
        signal.alarm(CLIENT_GONE_GRACE_S)
        os.kill(os.getpid(), signal.SIGINT)

    signal.signal(signal.SIGIO, on_io)
    fcntl.fcntl(fd, fcntl.F_SETOWN, os.getpid())
    fcntl.fcntl(fd, fcntl.F_SETFL, fcntl.fcntl(fd, fcntl.F_GETFL) | os.O_ASYNC)
    on_io(signal.SIGIO, None)  # a client gone before O_ASYNC was set sends no signal


def _stop_watching(connection: socket.socket) -> None:
    """Undo :func:`_end_with_client` once the command has ended (its grace alarm too)."""
    import fcntl

    signal.signal(signal.SIGIO, signal.SIG_IGN)
    signal.alarm(0)
    with contextlib.suppress(OSError):
        fd = connection.fileno()
        fcntl.fcntl(fd, fcntl.F_SETFL, fcntl.fcntl(fd, fcntl.F_GETFL) & ~os.O_ASYNC)


def _release_streams() -> None:
    """Let go of the command's standard streams (``/dev/null`` in their place).

    A caller that reads the command's output from pipes waits until every process that
    holds them has closed them; this process would close them only at the end of its exit,
    after the system has freed its memory (10 ms for a copy of the server).
    """
    null = os.open(os.devnull, os.O_RDWR)
    for target in (0, 1, 2):
        with contextlib.suppress(OSError):
            os.dup2(null, target)
    os.close(null)


def _status_of(argv: list[str]) -> int:
    """Run ``qbss-pin argv`` here; its exit status, as a process of its own would end."""
    from qbss_pin.cli.commands import main

    try:
        return int(main(argv))
    except SystemExit as exc:  # argparse errors and --help
        if exc.code is None or isinstance(exc.code, int):
            return int(exc.code or 0)
        print(exc.code, file=sys.stderr)
        return 1
    except KeyboardInterrupt:
        traceback.print_exc()
        return 130
    except BaseException:
        traceback.print_exc()
        return 1


def _reap(children: set[int]) -> None:
    """Wait for the commands that ended; log those a signal ended (``kill``, a lost client)."""
    for pid in list(children):
        with contextlib.suppress(ChildProcessError):
            done, status = os.waitpid(pid, os.WNOHANG)
            if not done:
                continue
            if os.WIFSIGNALED(status):
                name = signal.Signals(os.WTERMSIG(status)).name
                with contextlib.suppress(OSError, ValueError):
                    print(f"qbss-pin serve: the command of pid {pid} ended by {name}", flush=True)
        children.discard(pid)


def _start_in_background(path: Path, idle_minutes: float) -> int:
    """Start ``qbss-pin serve`` detached (its log beside the socket); wait until it answers."""
    if _answers(path):
        print(f"a server already runs for this installation ({path})")
        return 0
    _private_folder(path.parent)
    log = path.with_suffix(".log")
    with open(log, "ab") as sink:
        child = subprocess.Popen(
            [sys.executable, "-m", "qbss_pin", "serve", "--idle", f"{idle_minutes:g}"],
            stdin=subprocess.DEVNULL,
            stdout=sink,
            stderr=sink,
            start_new_session=True,
        )
    while not _answers(path):  # the warm-up takes seconds (a minute on a cold kernel cache)
        if child.poll() is not None:
            print(f"qbss-pin: error: the server did not start; see {log}", file=sys.stderr)
            return 1
        time.sleep(0.1)
    print(f"server ready at {path} (pid {child.pid}, log {log}); stop it: qbss-pin serve --stop")
    return 0


__all__ = ["DEFAULT_IDLE_MINUTES", "register_cli", "serve", "socket_folder"]
