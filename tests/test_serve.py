"""``qbss-pin serve``: commands run by a warm resident server, as they would run on their own.

A server is started for the module in a private runtime folder (``XDG_RUNTIME_DIR``, which
is not part of the server's key). Checked against the same command run on its own
(``QBSS_PIN_NO_SERVER=1``): the same results bit for bit, the same figures byte for byte,
the same output and exit statuses; the command's working folder and umask; Ctrl-C given to
the command reaching the served run; the key following the package files and the
environment; a private socket folder; ``--status``, ``--stop`` and ``--idle``.
"""

from __future__ import annotations

import hashlib
import json
import os
import queue
import re
import signal
import subprocess
import sys
import threading
import time
from pathlib import Path

import numpy as np
import pytest
from hypothesis import given, settings
from hypothesis import strategies as st

import qbss_pin as qp
from qbss_pin.cli import resident_client
from qbss_pin.sweeps.table import read_rows

pytestmark = pytest.mark.skipif(not sys.platform.startswith("linux"), reason="fork on Linux")

QBSS_PIN = str(Path(sys.executable).with_name("qbss-pin"))
_READY_TIMEOUT = 900.0  # a cold kernel cache compiles first; a loaded machine is slow


class Server:
    """A ``qbss-pin serve`` process and the lines it prints (read by a thread)."""

    def __init__(self, env: dict[str, str], *args: str) -> None:
        self.env = env
        self.process = subprocess.Popen(
            [QBSS_PIN, "serve", *args], env=env, text=True,
            stdout=subprocess.PIPE, stderr=subprocess.STDOUT,
        )  # fmt: skip
        self.lines: queue.Queue[str] = queue.Queue()
        self.seen: list[str] = []
        threading.Thread(target=self._read, daemon=True).start()

    def _read(self) -> None:
        for line in self.process.stdout:
            self.lines.put(line.rstrip("\n"))
        self.lines.put("")  # the end

    def wait_for(self, pattern: str, timeout: float = _READY_TIMEOUT) -> str:
        """The first line matching ``pattern`` (lines before it are kept in ``seen``)."""
        deadline = time.monotonic() + timeout
        while time.monotonic() < deadline:
            try:
                line = self.lines.get(timeout=1.0)
            except queue.Empty:
                continue
            self.seen.append(line)
            if re.search(pattern, line):
                return line
            if line == "" and self.process.poll() is not None:
                break
        pytest.fail(f"server never printed {pattern!r}; it printed: {self.seen}")


@pytest.fixture(scope="module")
def runtime(tmp_path_factory):
    folder = tmp_path_factory.mktemp("runtime")
    folder.chmod(0o700)
    return folder


@pytest.fixture(scope="module")
def server(runtime):
    env = {**os.environ, "XDG_RUNTIME_DIR": str(runtime)}
    env.pop(resident_client.NO_SERVER_ENV, None)
    served = Server(env, "--idle", "30")
    served.wait_for(r"qbss-pin serve: ready in")
    yield served
    if served.process.poll() is None:
        subprocess.run([QBSS_PIN, "serve", "--stop"], env=env, timeout=120, check=False)
        served.process.wait(timeout=120)


def _cli(
    env: dict[str, str], *args: str, own: bool = False, **kwargs
) -> subprocess.CompletedProcess:
    env = {**env, resident_client.NO_SERVER_ENV: "1"} if own else env
    return subprocess.run([QBSS_PIN, *args], env=env, capture_output=True, text=True,
                          timeout=900, **kwargs)  # fmt: skip


def _without_times(text: str) -> str:
    return re.sub(r"done in [0-9.]+ s", "done in T s", text)


def test_a_served_study_is_the_study_run_on_its_own(server, tmp_path):
    study = ["run", "paper", "--controller", "both", "--set", "simulation.horizon=0.3",
             "--no-progress", "--out"]  # fmt: skip
    served = _cli(server.env, *study, str(tmp_path / "served"))
    server.wait_for(r"qbss-pin serve: run paper --controller both")  # it did serve it
    own = _cli(server.env, *study, str(tmp_path / "own"), own=True)
    assert served.returncode == own.returncode == 0, served.stderr + own.stderr
    as_own = served.stdout.replace(str(tmp_path / "served"), str(tmp_path / "own"))
    # the same lines; runs side by side finish in either order
    assert sorted(_without_times(as_own).splitlines()) == sorted(
        _without_times(own.stdout).splitlines()
    )
    assert served.stderr == own.stderr
    for name in ("full", "observer"):  # the same computation: bit for bit
        a, b = (qp.load_result(tmp_path / way / name / "result.npz") for way in ("served", "own"))
        for field in ("t", "x_o", "q", "voltages", "F_I", "controller_states"):
            np.testing.assert_array_equal(getattr(a, field), getattr(b, field))
    figures = [
        {p.name: hashlib.sha256(p.read_bytes()).hexdigest()
         for p in sorted((tmp_path / way / "figures").iterdir())}
        for way in ("served", "own")
    ]  # fmt: skip
    assert figures[0] == figures[1] and len(figures[0]) == 9
    metrics = [json.loads((tmp_path / w / "metrics.json").read_text()) for w in ("served", "own")]
    for m in metrics:
        for run in m.values():
            run.pop("wall_time_s")
    assert metrics[0] == metrics[1]


def test_a_served_spatial_run_and_sweep_are_those_run_on_their_own(server, tmp_path):
    """A spatial scenario (issue 27) through the server: the same run bit for bit as on its
    own; a served sweep of it records the run's spatial metrics; a spatial metric on a planar
    sweep is refused (exit 2)."""
    study = ["run", "ur5-pair-spatial", "--controller", "observer", "--outputs", "results",
             "--set", "simulation.horizon=0.02", "--no-progress", "--out"]  # fmt: skip
    served = _cli(server.env, *study, str(tmp_path / "served"))
    server.wait_for(r"qbss-pin serve: run ur5-pair-spatial")
    own = _cli(server.env, *study, str(tmp_path / "own"), own=True)
    assert served.returncode == own.returncode == 0, served.stderr + own.stderr
    a, b = (qp.load_result(tmp_path / way / "observer" / "result.npz") for way in ("served", "own"))
    assert a.x_o.shape[1] == 7  # a spatial pose [p, quaternion]
    for field in ("t", "x_o", "q", "voltages", "F_I", "controller_states"):
        np.testing.assert_array_equal(getattr(a, field), getattr(b, field))
    spec = tmp_path / "spatial.toml"  # one run: the same as the one above
    spec.write_text(
        'scenario = "ur5-pair-spatial"\ncontrollers = ["observer"]\nmetrics = '
        '["rms_rotation_error_last_half_rad", "rms_internal_moment_error_Nm"]\n'
        '[set]\n"simulation.horizon" = 0.02\n'
    )
    done = _cli(server.env, "sweep", str(spec), "--out", str(tmp_path / "sweep"), "--no-summary",
                "--no-progress")  # fmt: skip
    server.wait_for(r"qbss-pin serve: sweep ")
    assert done.returncode == 0, done.stderr
    (row,) = read_rows(tmp_path / "sweep" / "results.csv")
    measured = qp.run_metrics(a)
    for name in ("rms_position_error_last_half_m", "rms_rotation_error_last_half_rad",
                 "rms_internal_moment_error_Nm"):  # fmt: skip
        assert float(row[name]) == measured[name], name
    spec.write_text('scenario = "paper"\nmetrics = ["rms_internal_moment_error_Nm"]\n')
    refused = _cli(server.env, "sweep", str(spec))
    assert refused.returncode == 2 and "is a metric of spatial runs" in refused.stderr


def test_exit_statuses_and_messages_are_those_of_the_command(server):
    for args in (["run", "no-such-scenario"], ["run", "--controller", "bogus"], ["list"]):
        served, own = _cli(server.env, *args), _cli(server.env, *args, own=True)
        assert (served.returncode, served.stdout, served.stderr) == (
            own.returncode,
            own.stdout,
            own.stderr,
        ), args
    assert _cli(server.env, "run", "no-such-scenario").returncode == 2


def test_a_request_larger_than_the_sockets_buffer_reaches_the_server(server):
    # 1.2 MB of environment: the request takes many reads (and perhaps sends) to go across
    big = {f"QBSS_TEST_BLOB_{k}": chr(0x41 + k) * 100_000 for k in range(12)}
    served = _cli({**server.env, **big}, "show", "paper")
    server.wait_for(r"qbss-pin serve: show paper \(pid")  # it was served
    own = _cli({**server.env, **big}, "show", "paper", own=True)
    assert (served.returncode, served.stdout) == (0, own.stdout)


def test_a_served_command_works_in_its_own_folder_with_its_own_umask(server, tmp_path):
    done = _cli(server.env, "run", "paper", "--controller", "full", "--outputs", "metrics",
                "--set", "simulation.horizon=0.1", "--out", "relative",
                cwd=tmp_path, preexec_fn=lambda: os.umask(0o077))  # fmt: skip
    assert done.returncode == 0, done.stderr
    metrics = tmp_path / "relative" / "metrics.json"
    assert metrics.is_file() and metrics.stat().st_mode & 0o777 == 0o600


def _sigint_as_at_a_terminal() -> None:
    """A shell running this suite in the background ignores SIGINT, and children inherit it
    (a command started so ignores Ctrl-C, served or not): give the command the default."""
    signal.signal(signal.SIGINT, signal.SIG_DFL)


@pytest.mark.parametrize(
    ("controller", "first_line"),
    [("full", "running full (200 s"), ("both", "running full, observer (200 s")],
)
def test_ctrl_c_given_to_the_command_stops_the_served_run(server, tmp_path, controller, first_line):
    out = tmp_path / "long"
    # 200 s of simulated time: many seconds of work, so the run is still going when signalled;
    # "both" runs side by side in children of the served process, which the signal misses
    client = subprocess.Popen([QBSS_PIN, "run", "paper", "--controller", controller,
                               "--no-progress", "--set", "simulation.horizon=200", "--set",
                               "approximator.time_scale=200", "--out", str(out)],
                              env=server.env, stdout=subprocess.PIPE, stderr=subprocess.PIPE,
                              text=True, preexec_fn=_sigint_as_at_a_terminal)  # fmt: skip
    try:
        assert client.stdout.readline().startswith(first_line)
        server.wait_for(rf"qbss-pin serve: run paper --controller {controller} --no-progress")
        assert client.poll() is None and not out.exists()  # provably unfinished
        client.send_signal(signal.SIGINT)
        code, stderr = client.wait(timeout=300), client.stderr.read()
        assert code == 130, stderr
        assert "KeyboardInterrupt" in stderr
        assert not out.exists() and not list(tmp_path.glob(".long.*"))  # staging removed
    finally:
        client.kill()
        client.wait()


def test_the_server_key_follows_the_package_files_and_the_import_time_environment(
    tmp_path, monkeypatch
):
    env = {"HOME": "/home/x", "PATH": "/bin"}
    key = resident_client.server_key(env)
    assert resident_client.server_key({**env, "PATH": "/usr/bin", "TERM": "dumb"}) == key
    assert resident_client.server_key({**env, "NUMBA_OPT": "1"}) != key
    assert resident_client.server_key({**env, "XDG_CACHE_HOME": "/c"}) != key
    assert resident_client.server_key({**env, resident_client.NO_SERVER_ENV: "1"}) == key
    package = tmp_path / "pkg"
    package.mkdir()
    (package / "a.py").write_text("x = 1\n")
    monkeypatch.setattr(resident_client, "package_root", lambda: package)
    before = resident_client.server_key(env)
    (package / "a.py").write_text("x = 22\n")  # an edited module: another size
    assert resident_client.server_key(env) != before


def test_the_client_loads_only_the_c_modules_behind_socket_signal_json_and_hashlib():
    code = ("import sys; before = set(sys.modules); import qbss_pin.cli.resident_client; "
            "print(sorted(set(sys.modules) - before))")  # fmt: skip
    done = subprocess.run([sys.executable, "-c", code], capture_output=True, text=True, timeout=120)
    loaded = set(json.loads(done.stdout.replace("'", '"')))
    assert {"_socket", "_json", "_blake2"} <= loaded, done.stderr  # (_signal: loaded at start)
    assert not loaded & {"socket", "selectors", "signal", "json", "hashlib", "pathlib", "enum"}


@settings(max_examples=200, deadline=None)
@given(
    argv=st.lists(st.text()),
    cwd=st.text(min_size=1),
    env=st.dictionaries(st.text(min_size=1), st.text()),
    umask=st.integers(0, 0o777),
)
def test_the_request_is_the_json_that_json_dumps_writes(argv, cwd, env, umask):
    request = {"argv": argv, "cwd": cwd, "env": env, "umask": umask}
    text = resident_client.request_json(argv, cwd, env, umask)
    assert text == json.dumps(request)  # lone surrogates and control characters included
    assert json.loads(text) == request


def test_importing_the_command_line_loads_no_numerical_library():
    code = ("import sys, qbss_pin.cli, qbss_pin.cli.resident_client; print(sorted(m for m in "
            "sys.modules if m.split('.')[0] in {'numpy', 'scipy', 'pinocchio', 'numba', "
            "'matplotlib'}))")  # fmt: skip
    done = subprocess.run([sys.executable, "-c", code], capture_output=True, text=True, timeout=120)
    assert done.stdout.strip() == "[]", done.stderr


_IMPORTS_OF_A_RUN = """
import json, os, sys, tempfile
from qbss_pin.cli.serve import import_package
import_package()
package = os.path.dirname(sys.modules["qbss_pin"].__file__)
files = set()
for folder, dirs, names in os.walk(package):
    dirs[:] = [d for d in dirs if os.path.isfile(os.path.join(folder, d, "__init__.py"))]
    parts = os.path.relpath(folder, os.path.dirname(package)).split(os.sep)
    for name in names:
        if name.endswith(".py") and name != "__main__.py":
            stem = name[:-3]
            files.add(".".join(parts if stem == "__init__" else [*parts, stem]))
missing = sorted(files - set(sys.modules))
before = set(sys.modules)
from qbss_pin.cli.commands import main
main(["run", "paper", "--controller", "full", "--set", "simulation.horizon=0.05", "--out",
      os.path.join(tempfile.mkdtemp(), "out"), "--outputs", "results,metrics,report",
      "--no-progress"])
print(json.dumps({"missing": missing, "files": len(files),
                  "imported": sorted(m for m in set(sys.modules) - before
                                     if m.startswith("qbss_pin"))}))
"""


def test_the_server_imports_every_module_a_command_could_import():
    done = subprocess.run(
        [sys.executable, "-c", _IMPORTS_OF_A_RUN], capture_output=True, text=True, timeout=300
    )
    assert done.returncode == 0, done.stderr
    found = json.loads(done.stdout.splitlines()[-1])
    assert found["files"] > 90  # the package's modules, found from its files
    assert found["missing"] == []
    assert found["imported"] == []  # a served run of the study imports none of its modules


def test_the_socket_is_private_and_a_shared_folder_is_refused(server, runtime, tmp_path):
    status = _cli(server.env, "serve", "--status")
    assert status.returncode == 0 and "a server runs" in status.stdout
    sockets = list((runtime / "qbss_pin").glob("*.sock"))
    assert len(sockets) == 1 and sockets[0].stat().st_mode & 0o777 == 0o600
    assert (runtime / "qbss_pin").stat().st_mode & 0o777 == 0o700
    shared = tmp_path / "shared"
    (shared / "qbss_pin").mkdir(parents=True)
    (shared / "qbss_pin").chmod(0o755)
    refused = _cli({**server.env, "XDG_RUNTIME_DIR": str(shared)}, "serve")
    assert refused.returncode == 2
    assert "is open to other users (mode 0o755; need 0700)" in refused.stderr
    assert _cli(server.env, "serve", "--idle", "0").returncode == 2


def test_a_server_stops_when_idle_and_on_stop(tmp_path):
    runtime = tmp_path / "rt"
    runtime.mkdir(mode=0o700)
    env = {**os.environ, "XDG_RUNTIME_DIR": str(runtime)}
    env.pop(resident_client.NO_SERVER_ENV, None)
    idle = Server(env, "--idle", "0.01")  # 0.6 s without a command
    idle.wait_for(r"ready in")
    idle.wait_for(r"qbss-pin serve: stopped", timeout=300)
    assert idle.process.wait(timeout=60) == 0
    assert not list((runtime / "qbss_pin").glob("*.sock"))
    assert "does not run" in _cli(env, "serve", "--status").stdout
    started = _cli(env, "serve", "--background", "--idle", "5")
    assert started.returncode == 0 and "server ready at" in started.stdout, started.stderr
    assert "a server runs" in _cli(env, "serve", "--status").stdout
    stopped = _cli(env, "serve", "--stop")
    assert stopped.returncode == 0 and "stopped the server" in stopped.stdout
    assert "does not run" in _cli(env, "serve", "--status").stdout


def _strays(server: Server) -> list[int]:
    """Processes forked from ``server`` (its environment) that are no longer its children.

    A fork keeps the environment block its program started with, so the server's private
    ``XDG_RUNTIME_DIR`` names its descendants, even orphaned ones, and no other server's.
    """
    mark = f"XDG_RUNTIME_DIR={server.env['XDG_RUNTIME_DIR']}".encode()
    strays = []
    for entry in Path("/proc").iterdir():
        if not entry.name.isdigit() or int(entry.name) == server.process.pid:
            continue
        try:
            environ = (entry / "environ").read_bytes().split(b"\0")
        except (FileNotFoundError, ProcessLookupError, PermissionError):
            continue
        stat = _stat(int(entry.name))
        if stat and mark in environ and stat[1] != server.process.pid and stat[0] != "Z":
            strays.append(int(entry.name))
    return strays


def test_ctrl_c_stops_a_served_sweep_and_leaves_no_worker_behind(server, tmp_path):
    out = tmp_path / "sweep"
    sweep = ["sweep", "gains", "--workers", "2", "--out", str(out), "--no-summary", "--no-progress"]
    client = subprocess.Popen([QBSS_PIN, *sweep], env=server.env, stdout=subprocess.PIPE,
                              stderr=subprocess.PIPE, text=True,
                              preexec_fn=_sigint_as_at_a_terminal)  # fmt: skip
    try:
        table = out / "results.csv"
        for _ in range(6000):  # two rows recorded: the 32-run sweep is under way
            if table.is_file() and len(table.read_text().splitlines()) >= 3:
                break
            assert client.poll() is None, client.stderr.read()
            time.sleep(0.05)
        assert len(table.read_text().splitlines()) < 33  # provably unfinished
        client.send_signal(signal.SIGINT)
        assert client.wait(timeout=300) == 130, client.stderr.read()
        for _ in range(600):  # the workers get SIGTERM as the sweep stops
            if not _strays(server):
                break
            time.sleep(0.1)
        strays = _strays(server)
        for pid in strays:  # (they would hold the command's stderr open)
            os.kill(pid, signal.SIGKILL)
        assert not strays
        assert "run the same command again to resume" in client.stderr.read()
    finally:
        client.kill()
        client.wait()


def test_a_request_the_child_cannot_start_ends_that_child_only(server, runtime):
    # a request that bypasses the client, with a working folder that does not exist
    import socket

    path = next((runtime / "qbss_pin").glob("*.sock"))
    spare = _spare(server.process.pid)  # the child forked ahead for the next command
    request = json.dumps({"argv": ["list"], "cwd": "/no/such/folder", "env": {}, "umask": 18})
    with socket.socket(socket.AF_UNIX, socket.SOCK_STREAM) as connection:
        connection.connect(str(path))
        header = resident_client.request_header(len(request))
        socket.send_fds(connection, [header + request.encode()], [0, 1, 2])
        answer = connection.makefile("r").read()  # until the child closes the connection
    assert answer == ""  # the child failed at once (chdir), without a status
    # it ended (it did not go on in the server's loop), and a new spare waits in its place
    _spare(server.process.pid, not_this=spare)
    assert path.exists()  # its socket is still there (the child did not unwind the server)
    assert "a server runs" in _cli(server.env, "serve", "--status").stdout


def _stat(pid: int) -> tuple[str, int, int] | None:
    """``(state, parent pid, process group)`` of process ``pid``, or ``None`` once it is gone."""
    try:
        fields = Path(f"/proc/{pid}/stat").read_text().rsplit(")", 1)[1].split()
    except (FileNotFoundError, ProcessLookupError):
        return None
    return fields[0], int(fields[1]), int(fields[2])


def _children(pid: int) -> list[int]:
    """Live (not zombie) child processes of ``pid``."""
    found = []
    for entry in Path("/proc").iterdir():
        if entry.name.isdigit():
            stat = _stat(int(entry.name))
            if stat and stat[1] == pid and stat[0] != "Z":
                found.append(int(entry.name))
    return found


def _spare(server: int, not_this: int | None = None) -> int:
    """The server's spare child, once it is the server's only child (and not ``not_this``).

    A spare stays in the server's process group; a child that took a command has left it
    (``setpgid``), and ends soon after its command's exit status.
    """
    for _ in range(600):
        children = _children(server)
        if len(children) == 1 and children[0] != not_this:
            stat = _stat(children[0])
            if stat and stat[2] == os.getpgid(server):
                return children[0]
        time.sleep(0.1)
    pytest.fail(f"server {server} has children {_children(server)}, not one new spare")


def test_a_signal_before_the_childs_pid_is_passed_on_once_it_comes(tmp_path):
    # a stand-in server: it takes the request (the command catches its signals before it
    # sends one), lets the test signal the command, and only then names a "child": a
    # sleeping process, which must get the SIGINT the command received before it knew it
    import socket

    runtime = tmp_path / "rt"
    (runtime / "qbss_pin").mkdir(parents=True, mode=0o700)
    runtime.chmod(0o700)
    env = {**os.environ, "XDG_RUNTIME_DIR": str(runtime)}
    env.pop(resident_client.NO_SERVER_ENV, None)
    path = runtime / "qbss_pin" / f"{resident_client.server_key(env)}.sock"
    sleeper = subprocess.Popen([sys.executable, "-c", "import time; time.sleep(600)"])
    with socket.socket(socket.AF_UNIX, socket.SOCK_STREAM) as listener:
        listener.bind(str(path))
        listener.listen(1)
        client = subprocess.Popen([QBSS_PIN, "list"], env=env, stdout=subprocess.PIPE,
                                  preexec_fn=_sigint_as_at_a_terminal)  # fmt: skip
        try:
            listener.settimeout(300)
            connection, _ = listener.accept()
            with connection:
                _data, fds, _flags, _address = socket.recv_fds(connection, 1 << 16, 3)
                for fd in fds:
                    os.close(fd)
                client.send_signal(signal.SIGINT)  # the command has no child's pid yet
                time.sleep(0.5)  # (nothing to wait for: it must keep the signal, not lose it)
                connection.sendall(f"pid {sleeper.pid}\n".encode())
                assert sleeper.wait(timeout=300) == -signal.SIGINT  # passed on
                connection.sendall(b"exit 130\n")
            assert client.wait(timeout=300) == 130
        finally:
            sleeper.kill()
            client.kill()
            sleeper.wait()
            client.wait()


def _gone(pid: int) -> bool:
    """Whether process ``pid`` has ended (a zombie left for its parent counts as ended)."""
    stat = _stat(pid)
    return stat is None or stat[0] == "Z"


@pytest.mark.parametrize("how", ["stop", "kill -9"])
def test_the_spare_child_ends_with_its_server(tmp_path, how):
    runtime = tmp_path / "rt"
    runtime.mkdir(mode=0o700)
    env = {**os.environ, "XDG_RUNTIME_DIR": str(runtime)}
    env.pop(resident_client.NO_SERVER_ENV, None)
    served = Server(env, "--idle", "10")
    served.wait_for(r"ready in")
    try:
        first = _spare(served.process.pid)  # forked just after the server says it is ready
        assert _cli(env, "list").returncode == 0  # a command taken by the spare
        spare = _spare(served.process.pid, not_this=first)  # and a new spare
        if how == "stop":
            assert _cli(env, "serve", "--stop").returncode == 0
        else:
            served.process.kill()
        assert served.process.wait(timeout=120) in (0, -signal.SIGKILL)
        for _ in range(600):  # the spare sees its pipe to the server close, and ends
            if _gone(spare):
                break
            time.sleep(0.1)
        assert _gone(spare)
    finally:
        served.process.kill()
        served.process.wait()


def test_a_served_command_exits_with_its_status_and_its_streams_flushed():
    """``command`` ends a served command with os._exit: what it printed must still come out."""
    code = ("import sys, qbss_pin.cli as cli; cli._served = lambda: (print('out'), "
            "print('err', file=sys.stderr), 7)[2]; cli.command()")  # fmt: skip
    done = subprocess.run([sys.executable, "-c", code], capture_output=True, text=True, timeout=120)
    assert (done.returncode, done.stdout, done.stderr) == (7, "out\n", "err\n")


def test_a_served_child_lets_go_of_the_commands_pipes_before_it_reports_the_status(tmp_path):
    """A caller reading the output sees its end when the command ends, not when the child's
    exit has freed its memory: the child puts /dev/null in place of the three streams."""
    code = ("import os, sys; from qbss_pin.cli.serve import _release_streams; "
            "_release_streams(); open(sys.argv[1], 'w').write(repr([os.readlink("
            "f'/proc/self/fd/{fd}') for fd in (0, 1, 2)]))")  # fmt: skip
    out = tmp_path / "streams.txt"
    done = subprocess.run(  # pipes, as a script that reads a command's output has
        [sys.executable, "-c", code, str(out)], capture_output=True, text=True, timeout=120
    )
    assert done.returncode == 0, done.stderr
    assert out.read_text() == repr([os.devnull] * 3)


#: How long a served command may take to end once its client is gone: the issue asks for
#: a second; 10 s leaves room for a loaded machine (the command stops as Ctrl-C stops it,
#: at the next Python bytecode, and its grace alarm ends it after CLIENT_GONE_GRACE_S).
_CLIENT_GONE_BOUND_S = 10.0


@pytest.mark.parametrize(
    ("how", "logged"),
    [("kill -9", r"the client of {command} \(pid {pid}\) went away"),
     ("closed terminal", r"the command of pid {pid} ended by SIGHUP")],
)  # fmt: skip
def test_a_served_command_ends_when_its_client_goes_away(server, tmp_path, how, logged):
    out = tmp_path / "all"
    command = ["run", "paper", "--controller", "all", "--no-progress",
               "--set", "simulation.horizon=200", "--set", "approximator.time_scale=200",
               "--out", str(out)]  # fmt: skip
    hog = subprocess.Popen([sys.executable, "-c", "while True:\n    pass"])  # a busy core
    client = subprocess.Popen([QBSS_PIN, *command], env=server.env, stdout=subprocess.PIPE,
                              stderr=subprocess.PIPE, text=True)  # fmt: skip
    try:
        assert client.stdout.readline().startswith("running ")
        line = server.wait_for(r"qbss-pin serve: run paper --controller all .*\(pid \d+\)$")
        child = int(re.search(r"\(pid (\d+)\)$", line).group(1))
        workers: list[int] = []
        for _ in range(100):  # the runs go side by side in the child's children
            workers = _children(child)
            if workers:
                break
            time.sleep(0.1)
        assert workers and client.poll() is None and not out.exists()  # under way
        if how == "kill -9":
            client.kill()
        else:  # what a closed terminal sends the processes it ran
            client.send_signal(signal.SIGHUP)
        client.wait(timeout=60)
        deadline = time.monotonic() + _CLIENT_GONE_BOUND_S
        while not _gone(child) and time.monotonic() < deadline:
            time.sleep(0.05)
        assert _gone(child), f"the served command outlived its client ({how})"
        server.wait_for(logged.format(command=re.escape(" ".join(command)), pid=child), 60)
        for pid in workers:  # its runs' children end with it
            while not _gone(pid) and time.monotonic() < deadline + 30:
                time.sleep(0.05)
            assert _gone(pid)
        assert not out.exists()  # it did not go on to write the whole output folder
    finally:
        hog.kill()
        client.kill()
        hog.wait()
        client.wait()
