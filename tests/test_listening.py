"""What the package listens on (issue 18): the live viewer (CLI and Python) and Dask.

Each check starts the program, lists the listening TCP sockets of its whole process tree
from ``/proc`` (:mod:`listening`) while it runs, and asserts that every one is bound to
``127.0.0.1`` or ``::1``; ``--host 0.0.0.0`` / ``host="0.0.0.0"`` exposes the web page only,
with a one-line warning. Every wait is on a condition (a line printed, a process gone),
with a generous timeout that only guards against a hang.
"""

from __future__ import annotations

import os
import signal
import socket
import subprocess
import sys
import urllib.request
from pathlib import Path
from types import SimpleNamespace
from typing import Any

import pytest

if not sys.platform.startswith("linux"):
    pytest.skip("the sockets and processes are read from /proc", allow_module_level=True)

from listening import (
    TIMEOUT,
    LineReader,
    ListeningSocket,
    _decode_address,
    is_gone,
    listening_sockets,
    listening_sockets_detail,
    process_tree,
    start_time,
    wait_for,
)

LOOPBACK = {"127.0.0.1", "::1"}
WARNING = "warning: the Meshcat viewer is reachable from the network"


def port_of(url: str) -> int:
    return int(url.rsplit(":", 1)[1].split("/", 1)[0])


# ---------------------------------------------------------------------- the checker
@pytest.mark.skipif(sys.byteorder != "little", reason="the samples are little-endian words")
def test_decode_proc_net_addresses() -> None:
    assert _decode_address("0100007F") == "127.0.0.1"
    assert _decode_address("00000000") == "0.0.0.0"
    assert _decode_address("00000000000000000000000001000000") == "::1"
    assert _decode_address("0000000000000000FFFF00000100007F") == "::ffff:127.0.0.1"


def test_listening_sockets_of_a_process_tree() -> None:
    with socket.socket() as own:
        own.bind(("127.0.0.1", 0))
        own.listen()
        port = own.getsockname()[1]
        child_code = (
            "import socket, sys; s = socket.socket(); s.bind(('0.0.0.0', 0)); s.listen(); "
            "print(s.getsockname()[1], flush=True); sys.stdin.read()"
        )
        child = subprocess.Popen(
            [sys.executable, "-c", child_code], stdin=subprocess.PIPE, stdout=subprocess.PIPE
        )
        reader = LineReader(child.stdout)
        try:
            child_port = int(reader.expect(""))
            assert child.pid in process_tree(os.getpid())
            owners = {(s.address, s.port): s for s in listening_sockets_detail(os.getpid())}
            assert owners[("127.0.0.1", port)].pid == os.getpid()
            assert owners[("127.0.0.1", port)].loopback
            assert owners[("0.0.0.0", child_port)].pid == child.pid  # a descendant's socket
            assert not owners[("0.0.0.0", child_port)].loopback
            assert listening_sockets(child.pid) == [("0.0.0.0", child_port)]
        finally:
            child.stdin.close()
            child.wait(timeout=TIMEOUT)
            reader.rest()
    assert listening_sockets(child.pid) == []  # no such process any more


# -------------------------------------------------------------------- the viewer
#: A Python program that opens the live viewer (``host`` from argv) and waits on stdin.
PYTHON_VIEWER = r"""
import sys

from qbss_pin.viewer.cell_viewer import open_viewer

with open_viewer(host=sys.argv[1] or None) as viewer:
    print(f"ready {viewer.url} {viewer.server_process.pid}", flush=True)
    sys.stdin.readline()
print("closed", flush=True)
"""


@pytest.fixture(scope="module")
def result_file(tmp_path_factory: pytest.TempPathFactory) -> Path:
    """A short saved run to view (0.2 s of the paper's observer controller)."""
    pytest.importorskip("meshcat")
    pytest.importorskip("pinocchio")
    from qbss_pin.studies.scenario import load_scenario, with_horizon
    from qbss_pin.studies.study import run_controller

    result = run_controller(with_horizon(load_scenario("paper"), 0.2), "observer", progress=False)
    return result.save(tmp_path_factory.mktemp("listening") / "result.npz")


class Program:
    """A program under test: its process, its stdout and stderr lines."""

    def __init__(self, argv: list[str]) -> None:
        self.proc = subprocess.Popen(
            argv, stdin=subprocess.PIPE, stdout=subprocess.PIPE, stderr=subprocess.PIPE
        )
        self.out = LineReader(self.proc.stdout)
        self.err = LineReader(self.proc.stderr)

    def expect(self, prefix: str) -> str:
        """The rest of its next stdout line that starts with ``prefix`` (else: its stderr)."""
        try:
            return self.out.expect(prefix)
        except AssertionError as exc:
            if self.proc.poll() is None:
                self.proc.kill()
                self.proc.wait(timeout=TIMEOUT)
            raise AssertionError(f"{exc}; its stderr: {self.err.rest()}") from None

    def finish(self, how: str) -> int:
        """End it (``"stdin"``: close its stdin; ``"sigint"``: Ctrl-C); its exit status."""
        if how == "sigint":
            self.proc.send_signal(signal.SIGINT)
        else:
            self.proc.stdin.close()
        status = self.proc.wait(timeout=TIMEOUT)
        self.out.rest()
        self.err.rest()
        return status

    def kill(self) -> None:
        """Kill it if it still runs; close its pipes."""
        if self.proc.poll() is None:
            self.proc.kill()
            self.proc.wait(timeout=TIMEOUT)
        for pipe in (self.proc.stdin, self.proc.stdout, self.proc.stderr):
            pipe.close()


def _start_viewer(kind: str, host: str | None, result_file: Path) -> tuple[Program, str]:
    """Start the viewer (``cli``: ``qbss-pin view``; ``python``: ``open_viewer``); its URL."""
    if kind == "cli":
        argv = [sys.executable, "-m", "qbss_pin.cli", "view", str(result_file), "--wait", "0"]
        if host is not None:
            argv += ["--host", host]
        program = Program(argv)
        url = program.expect("open ").split(" ")[0]  # "open URL in a browser; ..."
        program.expect("playback done")  # now it holds the scene until Ctrl-C
    else:
        program = Program([sys.executable, "-c", PYTHON_VIEWER, host or ""])
        url = program.expect("ready ").split(" ")[0]
    return program, url


@pytest.mark.parametrize("kind", ["cli", "python"])
def test_the_viewer_listens_on_loopback_only(kind: str, result_file: Path) -> None:
    program, url = _start_viewer(kind, None, result_file)
    try:
        tree = process_tree(program.proc.pid)
        assert len(tree) >= 2  # the program and its server
        sockets = listening_sockets_detail(program.proc.pid)
        assert url.startswith("http://127.0.0.1:") and url.endswith("/static/")
        with urllib.request.urlopen(url, timeout=TIMEOUT) as reply:  # the printed URL works
            assert reply.status == 200 and "main.min.js" in reply.read().decode()
        server = {s.pid for s in sockets}
        started = {pid: start_time(pid) for pid in server}
        status = program.finish("sigint" if kind == "cli" else "stdin")
    finally:
        program.kill()
    assert {s.port for s in sockets} >= {port_of(url)}
    assert len(sockets) == 2, sockets  # web page + websocket, ZeroMQ
    exposed = [s for s in sockets if s.address not in LOOPBACK]
    assert not exposed, exposed
    assert status == 0
    assert not [line for line in program.err.seen if line.startswith(WARNING)]
    for pid, start in started.items():  # the server ended with the program
        wait_for(lambda pid=pid, start=start: is_gone(pid, start), f"server {pid} to end")


@pytest.mark.parametrize("kind", ["cli", "python"])
def test_host_0_0_0_0_exposes_the_page_and_warns(kind: str, result_file: Path) -> None:
    program, url = _start_viewer(kind, "0.0.0.0", result_file)
    try:
        sockets = listening_sockets_detail(program.proc.pid)
        with urllib.request.urlopen(url, timeout=TIMEOUT) as reply:  # the printed URL works
            assert reply.status == 200
        warning = program.err.expect(WARNING)
        program.finish("sigint" if kind == "cli" else "stdin")
    finally:
        program.kill()
    assert url.startswith("http://127.0.0.1:")  # what a browser on this machine opens
    by_port = {s.port: s.address for s in sockets}
    assert by_port.pop(port_of(url)) == "0.0.0.0"  # the page and websocket: exposed
    assert list(by_port.values()) == ["127.0.0.1"]  # ZeroMQ stays on loopback
    assert f"0.0.0.0:{port_of(url)}" in warning
    assert sum(line.startswith("warning: ") for line in program.err.seen) == 1  # one line


def test_a_bad_host_is_a_usage_error(result_file: Path) -> None:
    program = Program(
        [sys.executable, "-m", "qbss_pin.cli", "view", str(result_file), "--host", "nowhere"]
    )
    try:
        status = program.finish("stdin")
    finally:
        program.kill()
    assert status == 2
    assert any("IP address" in line for line in program.err.seen), program.err.seen


# ---------------------------------------------------------------------------- Dask
def _sweep_runner() -> Any:
    pytest.importorskip("distributed")
    from qbss_pin.sweeps import runner

    return runner


def _run_pid(task: Any) -> int:
    return os.getpid()


def _exposed(sockets: list[ListeningSocket]) -> list[ListeningSocket]:
    return [s for s in sockets if s.address not in LOOPBACK]


def test_the_sweep_local_cluster_listens_on_loopback_only() -> None:
    """The sweep's LocalCluster (``scheduler="local"``), while it runs a task."""
    runner = _sweep_runner()
    tasks = [SimpleNamespace(run_id=i) for i in range(4)]
    outcomes = runner._dask(tasks, _run_pid, "local", 2, "0" * 16)
    try:
        worker_pid = next(outcomes)  # the cluster is up and running a task
        sockets = listening_sockets_detail(os.getpid())
    finally:
        outcomes.close()  # closes the client and the cluster
    assert worker_pid != os.getpid()
    assert any(s.pid == worker_pid for s in sockets), "no socket of the worker seen"
    # scheduler and its HTTP server, and per worker: nanny, worker (and its HTTP server)
    assert len(sockets) >= 2 + 2 * 2
    assert not _exposed(sockets), _exposed(sockets)
    assert 8787 not in {s.port for s in sockets}  # the HTTP server on a free port


def test_a_port_only_dashboard_address_would_bind_every_interface() -> None:
    """Why the sweep gives the scheduler's HTTP server an address: ``":0"`` is 0.0.0.0."""
    runner = _sweep_runner()
    import dask
    from distributed import Client, LocalCluster

    with (
        dask.config.set(runner.LOCAL_CLUSTER_CONFIG),
        LocalCluster(
            n_workers=1,
            threads_per_worker=1,
            processes=True,
            silence_logs=40,
            host="127.0.0.1",
            dashboard_address=":0",
        ) as cluster,
        Client(cluster) as client,
    ):
        client.wait_for_workers(1, timeout=TIMEOUT)
        dashboard = client.scheduler_info()["services"]["dashboard"]
        sockets = listening_sockets_detail(os.getpid())
    assert [(s.address, s.port) for s in _exposed(sockets)] == [("0.0.0.0", dashboard)]
