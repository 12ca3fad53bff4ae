"""Shared by the network tests: listening TCP sockets of a process tree, from ``/proc``.

Linux only, and independent of the package (the tests check the package with it).

A socket belongs to a process when one of the process's file descriptors is a link
``socket:[INODE]`` in ``/proc/<pid>/fd``; the kernel's socket tables ``/proc/<pid>/net/tcp``
and ``/proc/<pid>/net/tcp6`` (the network namespace of that process) give the state, local
address and inode of every TCP socket. A listening socket is one in state ``0A``
(``TCP_LISTEN``).

Processes that end while they are being read are skipped; so are processes of other users
whose ``fd`` directory cannot be read (their sockets are then not reported).
"""

from __future__ import annotations

import contextlib
import ipaddress
import os
import queue
import struct
import threading
import time
from collections.abc import Callable, Iterable, Iterator
from dataclasses import dataclass
from pathlib import Path
from typing import IO

#: ``st`` column of a listening socket in ``/proc/net/tcp`` (``TCP_LISTEN``).
TCP_LISTEN = "0A"

_PROC = Path("/proc")


@dataclass(frozen=True, order=True)
class ListeningSocket:
    """One listening TCP socket of a process.

    Attributes:
        address: Local address, as ``ipaddress`` writes it (``127.0.0.1``, ``::1``, ``::``).
        port: Local port.
        pid: The process that has the socket open (the lowest pid if several share it).
        inode: The socket's inode.
    """

    address: str
    port: int
    pid: int
    inode: int

    @property
    def loopback(self) -> bool:
        """Whether the socket is bound to a loopback address (reachable from this host only)."""
        return is_loopback(self.address)


def is_loopback(address: str) -> bool:
    """Whether ``address`` is a loopback address (``127.0.0.0/8``, ``::1``, ``::ffff:127.x``).

    Wildcard addresses (``0.0.0.0``, ``::``) are not loopback: they listen on every interface.
    """
    ip = ipaddress.ip_address(address.strip("[]"))
    if isinstance(ip, ipaddress.IPv6Address) and ip.ipv4_mapped is not None:
        ip = ip.ipv4_mapped
    return ip.is_loopback


def _children_map() -> dict[int, list[int]]:
    """``{ppid: [pid, ...]}`` of every process visible in ``/proc``."""
    children: dict[int, list[int]] = {}
    for entry in _PROC.iterdir():
        if not entry.name.isdigit():
            continue
        try:
            stat = (entry / "stat").read_text()
        except OSError:  # the process ended
            continue
        # "pid (comm) state ppid ...": comm may contain spaces and parentheses
        fields = stat[stat.rindex(")") + 2 :].split()
        children.setdefault(int(fields[1]), []).append(int(entry.name))
    return children


def process_tree(pid: int) -> list[int]:
    """``pid`` and all its living descendants (sorted); empty if ``pid`` does not exist."""
    if not (_PROC / str(pid)).exists():
        return []
    children = _children_map()
    tree: list[int] = []
    todo = [pid]
    while todo:
        p = todo.pop()
        if p in tree:
            continue
        tree.append(p)
        todo.extend(children.get(p, ()))
    return sorted(tree)


def _socket_inodes(pid: int) -> set[int]:
    """Inodes of the sockets among the open file descriptors of ``pid``."""
    inodes: set[int] = set()
    try:
        fds = os.listdir(_PROC / str(pid) / "fd")
    except OSError:  # ended, or not ours
        return inodes
    for fd in fds:
        with contextlib.suppress(OSError):
            target = os.readlink(_PROC / str(pid) / "fd" / fd)
            if target.startswith("socket:["):
                inodes.add(int(target[8:-1]))
    return inodes


def _decode_address(hex_address: str) -> str:
    """An address of ``/proc/net/tcp{,6}``: 32-bit words in host byte order, in hex."""
    words = [hex_address[i : i + 8] for i in range(0, len(hex_address), 8)]
    ip = ipaddress.ip_address(b"".join(struct.pack("=I", int(w, 16)) for w in words))
    if isinstance(ip, ipaddress.IPv6Address) and ip.ipv4_mapped is not None:
        return f"::ffff:{ip.ipv4_mapped}"  # as Python >= 3.13 writes it, on every version
    return str(ip)


def _parse_tcp_table(text: str) -> Iterator[tuple[int, str, int]]:
    """``(inode, address, port)`` of the listening sockets of one ``/proc/net/tcp*`` table."""
    for line in text.splitlines()[1:]:
        fields = line.split()
        if len(fields) < 10 or fields[3] != TCP_LISTEN:
            continue
        hex_address, hex_port = fields[1].split(":")
        yield int(fields[9]), _decode_address(hex_address), int(hex_port, 16)


def _listening_table(pid: int, cache: dict[object, dict[int, tuple[str, int]]]) -> dict:
    """``{inode: (address, port)}`` of the listening sockets in the network namespace of pid."""
    try:
        key: object = os.stat(_PROC / str(pid) / "ns" / "net").st_ino
    except OSError:
        key = ("pid", pid)
    if key not in cache:
        table: dict[int, tuple[str, int]] = {}
        for name in ("tcp", "tcp6"):
            with contextlib.suppress(OSError):  # no IPv6, or the process ended
                text = (_PROC / str(pid) / "net" / name).read_text()
                for inode, address, port in _parse_tcp_table(text):
                    table[inode] = (address, port)
        cache[key] = table
    return cache[key]


def listening_sockets_of(pids: Iterable[int]) -> list[ListeningSocket]:
    """The listening TCP sockets that the processes ``pids`` have open (sorted, unique)."""
    cache: dict[object, dict[int, tuple[str, int]]] = {}
    found: dict[int, ListeningSocket] = {}
    for pid in sorted(set(pids)):
        inodes = _socket_inodes(pid)
        if not inodes:
            continue
        table = _listening_table(pid, cache)
        for inode in inodes & table.keys():
            if inode not in found:
                address, port = table[inode]
                found[inode] = ListeningSocket(address, port, pid, inode)
    return sorted(found.values())


def listening_sockets_detail(pid: int) -> list[ListeningSocket]:
    """The listening TCP sockets of ``pid`` and all its descendants, with their owners."""
    return listening_sockets_of(process_tree(pid))


def listening_sockets(pid: int) -> list[tuple[str, int]]:
    """``(address, port)`` of every listening TCP socket of ``pid`` and its descendants.

    Args:
        pid: The root of the process tree.

    Returns:
        Sorted unique pairs, e.g. ``[("127.0.0.1", 6000), ("127.0.0.1", 7000)]``; empty if
        the process does not exist.
    """
    return sorted({(s.address, s.port) for s in listening_sockets_detail(pid)})


# ------------------------------------------------------------------ child processes
#: Seconds: a guard against a hang, never a measurement.
TIMEOUT = 60.0


def wait_for(condition: Callable[[], bool], what: str, timeout: float = TIMEOUT) -> None:
    """Poll ``condition`` until it holds; fail only after ``timeout`` (a hang)."""
    deadline = time.monotonic() + timeout
    while not condition():
        if time.monotonic() > deadline:
            raise AssertionError(f"timed out after {timeout:g} s waiting for {what}")
        time.sleep(0.05)


class LineReader:
    """The lines of a child's stdout or stderr, read in a thread, taken with a timeout.

    Args:
        stream: The child's pipe (binary).
    """

    def __init__(self, stream: IO[bytes]) -> None:
        self.stream = stream
        self.seen: list[str] = []
        self._lines: queue.Queue[str | None] = queue.Queue()
        self._thread = threading.Thread(target=self._read, daemon=True)
        self._thread.start()

    def _read(self) -> None:
        try:
            for raw in self.stream:
                self._lines.put(raw.decode("utf-8", "replace").rstrip("\n"))
        except (OSError, ValueError):  # closed under us
            pass
        finally:
            self._lines.put(None)

    def expect(self, prefix: str, timeout: float = TIMEOUT) -> str:
        """The rest of the first next line that starts with ``prefix``."""
        deadline = time.monotonic() + timeout
        while True:
            try:
                line = self._lines.get(timeout=max(deadline - time.monotonic(), 0.01))
            except queue.Empty:
                raise AssertionError(
                    f"no line {prefix!r} after {timeout:g} s: {self.seen}"
                ) from None
            if line is None:
                raise AssertionError(f"the stream ended before a line {prefix!r}: {self.seen}")
            self.seen.append(line)
            if line.startswith(prefix):
                return line[len(prefix) :]

    def rest(self) -> list[str]:
        """All the remaining lines, once the writer has closed the stream."""
        self._thread.join(TIMEOUT)
        while True:
            line = self._lines.get(timeout=TIMEOUT)
            if line is None:
                break
            self.seen.append(line)
        self.stream.close()
        return self.seen


def start_time(pid: int) -> str | None:
    """The start time of process ``pid`` (``/proc/PID/stat``), or ``None`` if it is gone."""
    try:
        text = (_PROC / str(pid) / "stat").read_text()
    except OSError:
        return None
    fields = text[text.rindex(")") + 2 :].split()
    return None if fields[0] == "Z" else fields[19]


def is_gone(pid: int, started: str) -> bool:
    """Whether the process ``pid`` that started at ``started`` has ended.

    A zombie counts as ended (it holds no sockets); so does a new process with a reused pid.
    """
    return start_time(pid) != started
