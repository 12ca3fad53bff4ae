"""The ``qbss-pin`` command's side of a resident server (``qbss-pin serve``).

When a server started by ``qbss-pin serve`` runs for this installation, the ``qbss-pin``
command hands it its arguments, working folder, environment, umask and its three standard
streams (passed as file descriptors over a Unix socket), and waits for the exit status. The
server forks a child that already holds the imported libraries and the loaded kernels and
runs the command there, writing straight to this command's terminal or pipes; Ctrl-C and
SIGTERM given to this command are passed on to that child. Without a server, or with
``QBSS_PIN_NO_SERVER=1``, the command runs in its own process as always.

A server serves only commands that would behave the same in it: the same Python, the same
package files (their paths, sizes and modification times), and the same values of the
environment variables read once at import (``NUMBA_*``, ``QBSS_PIN_*``, ``MPL*``,
``PYTHON*``, the BLAS thread counts, ``XDG_CACHE_HOME``). Those form the server's key, part
of its socket's name; anything else (a new release, an edited module) finds no server.

This module imports only the standard library, and only the small part of it a command
needs to reach the server: it runs before anything else of the command. No :mod:`pathlib`
(paths are strings here until a caller asks for a :class:`~pathlib.Path`), and the C
modules behind :mod:`socket`, :mod:`signal`, :mod:`json` and :mod:`hashlib` rather than
those modules, whose Python layers (enums, selectors, the JSON decoder, OpenSSL) cost a
command 10-15 ms and add nothing it uses; a Python without them uses the public modules.
"""

from __future__ import annotations

import os
import sys
from collections.abc import Iterator, Sequence

try:  # hashlib's BLAKE2, without the OpenSSL that importing hashlib loads (4 ms a command)
    from _blake2 import blake2b
except ImportError:  # pragma: no cover - a Python built without its own BLAKE2
    from hashlib import blake2b
try:  # socket.socket's own base class, with the same calls (5 ms: selectors and enums)
    import _socket as socket
except ImportError:  # pragma: no cover - another Python
    import socket  # type: ignore[no-redef]
try:  # the functions signal wraps in enums (1.5 ms)
    import _signal as signal  # type: ignore[import-not-found]
except ImportError:  # pragma: no cover - another Python
    import signal  # type: ignore[no-redef]
try:  # json.dumps' own string encoder, without the json package (3 ms)
    from _json import encode_basestring_ascii as _json_string
except ImportError:  # pragma: no cover - another Python
    from json import dumps as _json_string

TYPE_CHECKING = False  # typing.TYPE_CHECKING, without importing typing (4 ms of each command)
if TYPE_CHECKING:
    from pathlib import Path

#: Environment variables whose value is read at import: part of the server's key.
KEY_ENV_PREFIXES = ("NUMBA_", "QBSS_PIN_", "MPL", "PYTHON", "OMP_", "OPENBLAS_", "MKL_")
KEY_ENV_NAMES = ("XDG_CACHE_HOME", "MATPLOTLIBRC")
#: Set to run every command in its own process even when a server is up.
NO_SERVER_ENV = "QBSS_PIN_NO_SERVER"
#: Signals this command passes on to the server's child that runs it.
FORWARDED_SIGNALS = (signal.SIGINT, signal.SIGTERM, signal.SIGHUP, signal.SIGQUIT)
#: Bytes before each request: the length of the JSON that follows, big-endian (the protocol
#: of qbss-pin serve, see :func:`request_header`).
REQUEST_HEADER_SIZE = 8


def request_header(size: int) -> bytes:
    """The :data:`REQUEST_HEADER_SIZE` bytes that announce a request of ``size`` bytes."""
    return size.to_bytes(REQUEST_HEADER_SIZE, "big")


def request_json(argv: Sequence[str], cwd: str, env: dict[str, str], umask: int) -> str:
    """The request as the JSON text ``json.dumps`` writes of it, ASCII only.

    ``{"argv": argv, "cwd": cwd, "env": env, "umask": umask}``; a lone surrogate (a name
    the file system's encoding could not decode) is escaped as ``json.dumps`` escapes it.
    """
    return "".join(
        (
            '{"argv": [',
            ", ".join(_json_string(a) for a in argv),
            '], "cwd": ',
            _json_string(cwd),
            ', "env": {',
            ", ".join(f"{_json_string(k)}: {_json_string(v)}" for k, v in env.items()),
            '}, "umask": ',
            str(int(umask)),
            "}",
        )
    )


def package_root() -> str:
    """The folder of the installed ``qbss_pin`` package."""
    return os.path.dirname(os.path.dirname(os.path.realpath(__file__)))


def server_key(environ: dict[str, str] | None = None) -> str:
    """What a server must share with a command to run it (16 hex digits).

    A digest of the Python executable, every file of the package (path, size, modification
    time) and the environment variables named by :data:`KEY_ENV_PREFIXES` and
    :data:`KEY_ENV_NAMES`.
    """
    env = os.environ if environ is None else environ
    digest = blake2b(digest_size=8)
    digest.update(os.path.realpath(sys.executable).encode())
    digest.update(sys.version.encode())
    files = []
    for folder, dirs, names in os.walk(package_root()):
        dirs[:] = [d for d in dirs if d != "__pycache__"]
        files.extend(os.path.join(folder, name) for name in names)
    for path in sorted(files):
        stat = os.stat(path)
        digest.update(f"{path}:{stat.st_size}:{stat.st_mtime_ns}\n".encode())
    for name in sorted(env):
        if name != NO_SERVER_ENV and (name.startswith(KEY_ENV_PREFIXES) or name in KEY_ENV_NAMES):
            digest.update(f"{name}={env[name]}\n".encode())
    return digest.hexdigest()


def socket_folder() -> Path:
    """Where servers listen: ``$XDG_RUNTIME_DIR/qbss_pin``, else the user's cache folder.

    Created private (mode 0700) by the server; a folder that others may enter is refused.
    """
    from pathlib import Path

    return Path(_socket_folder())


def socket_path(key: str | None = None) -> Path:
    """The socket of this installation's server (``<socket_folder>/<key>.sock``)."""
    from pathlib import Path

    return Path(_socket_path(key))


def _socket_folder() -> str:
    runtime = os.environ.get("XDG_RUNTIME_DIR")
    if runtime and os.path.isdir(runtime):
        return os.path.join(runtime, "qbss_pin")
    cache = os.environ.get("XDG_CACHE_HOME") or os.path.join(os.path.expanduser("~"), ".cache")
    return os.path.join(cache, "qbss_pin", "serve")


def _socket_path(key: str | None = None) -> str:
    return os.path.join(_socket_folder(), f"{key or server_key()}.sock")


def private_folder_problem(folder: str | Path) -> str | None:
    """Why ``folder`` may not hold a server's socket (``None``: it may)."""
    stat = os.stat(folder)
    if stat.st_uid != os.getuid():
        return f"{folder} belongs to user {stat.st_uid}, not to you ({os.getuid()})"
    if stat.st_mode & 0o077:
        return f"{folder} is open to other users (mode {oct(stat.st_mode & 0o777)}; need 0700)"
    return None


def forward(argv: Sequence[str]) -> int | None:
    """Run the command ``argv`` in this installation's server; its exit status.

    ``None`` when no server runs for this installation (or ``QBSS_PIN_NO_SERVER`` is set,
    or the command is ``serve``): the caller runs the command itself.
    """
    if os.environ.get(NO_SERVER_ENV) or (argv and argv[0] == "serve"):
        return None
    try:
        cwd = os.getcwd()
    except OSError:  # the working folder is gone: let the command say so itself
        return None
    path = _socket_path()
    if not os.path.exists(path):
        return None
    if private_folder_problem(os.path.dirname(path)) is not None:
        return None  # not ours to trust: run here (the server refuses such a folder too)
    connection = socket.socket(socket.AF_UNIX, socket.SOCK_STREAM)
    try:
        try:
            connection.connect(path)
        except OSError:  # a server that ended without removing its socket
            return None
        return _run_remotely(connection, list(argv), cwd)
    finally:
        connection.close()


def _run_remotely(connection: socket.socket, argv: list[str], cwd: str) -> int:
    """Send the request, pass signals on to the child that runs it, return its status.

    The signals are caught before the request leaves: one that arrives before the child's
    pid does is passed on as soon as it does. A signal this command was started ignoring
    (a background job's SIGINT) stays ignored, as it would in a command on its own.
    """
    child: list[int] = []  # the child's pid, once known
    early: list[int] = []  # signals caught before that

    def pass_on(signum: int, _frame: object) -> None:
        if not child:
            early.append(signum)
            return
        try:
            os.kill(child[0], signum)
        except ProcessLookupError:
            pass

    for signum in FORWARDED_SIGNALS:
        if signal.getsignal(signum) is not signal.SIG_IGN:
            signal.signal(signum, pass_on)
    umask = os.umask(0)
    os.umask(umask)
    request = request_json(argv, cwd, dict(os.environ), umask).encode("ascii")
    streams = b"".join(fd.to_bytes(4, sys.byteorder) for fd in (0, 1, 2))  # C ints
    message = request_header(len(request)) + request
    try:  # the three standard streams go along (socket.send_fds), then what did not fit
        sent = connection.sendmsg([message], [(socket.SOL_SOCKET, socket.SCM_RIGHTS, streams)])
        if sent < len(message):  # (not an empty send: the command may have ended already)
            connection.sendall(message[sent:])
    except OSError:
        return _lost()
    lines = _lines(connection)
    first = next(lines, "").split()
    if first[:1] != ["pid"]:
        return _lost()
    child.append(int(first[1]))
    for signum in early:
        pass_on(signum, None)
    last = next(lines, "").split()
    if last[:1] != ["exit"]:
        return _lost()
    return int(last[1])


def _lines(connection: socket.socket) -> Iterator[str]:
    """The server's lines (``pid N``, ``exit N``), as they come, until it closes."""
    pending = b""
    while True:
        try:
            data = connection.recv(4096)
        except OSError:
            data = b""
        if not data:
            if pending:
                yield pending.decode("utf-8", "replace")
            return
        pending += data
        while b"\n" in pending:
            line, _, pending = pending.partition(b"\n")
            yield line.decode("utf-8", "replace")


def _lost() -> int:
    print(
        "qbss-pin: error: the resident server (qbss-pin serve) ended without an exit status; "
        f"run again, or set {NO_SERVER_ENV}=1 to run without it",
        file=sys.stderr,
    )
    return 1
