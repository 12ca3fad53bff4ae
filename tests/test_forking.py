"""Forked children and the warm helper (``qbss_pin.utils.forking``).

Each check runs in a fresh interpreter: this test process may run threads (pytest's, a
viewer's), and then nothing may be forked. What is checked is what the study relies on:
every task's result comes back in task order, ``on_result`` hears each one as it ends, an
exception reaches the caller, a helper's children start with what its warm-up loaded, and
no child outlives its parent.
"""

from __future__ import annotations

import os
import signal
import subprocess
import sys
import textwrap
import time

import pytest

pytestmark = pytest.mark.skipif(not sys.platform.startswith("linux"), reason="fork on Linux")


def _python(code: str, *args: str) -> subprocess.CompletedProcess[str]:
    done = subprocess.run([sys.executable, "-c", textwrap.dedent(code), *args],
                          capture_output=True, text=True, timeout=300)  # fmt: skip
    assert done.returncode == 0, done.stderr
    return done


def test_run_forked_returns_results_in_task_order_and_reports_each_once():
    done = _python("""
        import functools, os
        from qbss_pin.utils.forking import fork_is_safe, run_forked

        def pid_and_square(k):
            return os.getpid(), k * k

        assert fork_is_safe()
        heard = []
        tasks = [functools.partial(pid_and_square, k) for k in range(7)]
        results = run_forked(tasks, workers=2, on_result=lambda k, r: heard.append(k))
        assert [r[1] for r in results] == [k * k for k in range(7)]
        assert sorted(heard) == list(range(7))
        assert os.getpid() not in {r[0] for r in results}  # drawn in children
        serial = []
        import qbss_pin.utils.forking as forking
        forking.fork_is_safe = lambda: False
        again = run_forked(tasks, on_result=lambda k, r: serial.append(k))
        assert [r[1] for r in again] == [k * k for k in range(7)] and serial == list(range(7))
        assert {r[0] for r in again} == {os.getpid()}  # here, in order
        print("ok")
    """)
    assert done.stdout.strip() == "ok"


def test_a_task_error_reaches_the_caller_after_the_others_end():
    done = _python("""
        import functools
        from qbss_pin.utils.forking import run_forked

        def task(k):
            if k == 1:
                raise ValueError(f"task {k} failed")
            return k

        heard = []
        try:
            run_forked([functools.partial(task, k) for k in range(4)], workers=2,
                       on_result=lambda k, r: heard.append(k))
        except ValueError as exc:
            print(exc, sorted(heard))
    """)
    assert done.stdout.strip() == "task 1 failed [0, 2, 3]"


def test_the_helper_children_start_with_what_it_warmed():
    done = _python("""
        import functools, os, sys
        from qbss_pin.utils.forking import WarmHelper

        def warm():
            import fractions  # stands for Matplotlib: imported once, in the helper

        def seen(k):
            return k, "fractions" in sys.modules, os.getppid()

        assert "fractions" not in sys.modules
        with WarmHelper(warm) as helper:
            results = helper.run([functools.partial(seen, k) for k in range(4)])
            try:
                helper.run([])
            except RuntimeError as exc:
                print(exc)
        assert [r[0] for r in results] == [0, 1, 2, 3]
        assert all(r[1] for r in results)  # the helper's import, inherited
        assert "fractions" not in sys.modules  # not imported here
        assert os.getpid() not in {r[2] for r in results}  # children of the helper
        print("ok")
    """)
    assert done.stdout.split("\n")[:2] == ["a WarmHelper runs one batch of tasks", "ok"]


def test_a_helper_error_is_raised_here_and_a_failed_warm_up_is_ignored():
    done = _python("""
        import functools
        from qbss_pin.utils.forking import WarmHelper

        def warm():
            raise ImportError("no such library")  # the tasks then import it themselves

        with WarmHelper(warm) as helper:
            try:
                helper.run([functools.partial(int, "12"), functools.partial(int, "x")])
            except ValueError as exc:
                print(type(exc).__name__, exc)
    """)
    assert done.stdout.strip() == "ValueError invalid literal for int() with base 10: 'x'"


def test_an_unused_helper_ends_on_close_and_leaves_no_zombie():
    done = _python("""
        import os, time
        from qbss_pin.utils.forking import WarmHelper

        helper = WarmHelper(lambda: time.sleep(0.2))
        pid = helper._pid
        helper.close()
        helper.close()  # twice is harmless
        try:
            os.kill(pid, 0)
            print("still there")
        except ProcessLookupError:
            print("reaped", helper._exit_code)
    """)
    assert done.stdout.strip() == "reaped 0"


def test_the_helper_ends_with_its_parent_even_on_kill_9(tmp_path):
    # the parent forks a helper that would wait forever, prints its pid, and waits itself
    code = textwrap.dedent("""
        import sys, time
        from qbss_pin.utils.forking import WarmHelper

        helper = WarmHelper(lambda: None)
        print(helper._pid, flush=True)
        time.sleep(600)
    """)
    parent = subprocess.Popen([sys.executable, "-c", code], stdout=subprocess.PIPE, text=True)
    try:
        helper_pid = int(parent.stdout.readline())
        os.kill(helper_pid, 0)  # alive while its parent is
        parent.send_signal(signal.SIGKILL)
        parent.wait(timeout=60)
        for _ in range(600):  # the kernel's SIGTERM arrives at once; allow a loaded machine
            try:
                os.kill(helper_pid, 0)
            except ProcessLookupError:
                break
            if _is_zombie(helper_pid):
                break
            time.sleep(0.05)
        else:
            pytest.fail(f"helper {helper_pid} outlived its parent")
    finally:
        parent.kill()
        parent.wait()


def _is_zombie(pid: int) -> bool:
    """Ended but not yet reaped by init (then it runs no code)."""
    try:
        with open(f"/proc/{pid}/stat") as stat:
            return stat.read().rsplit(")", 1)[1].split()[0] == "Z"
    except FileNotFoundError:
        return True


def test_ctrl_c_while_waiting_stops_the_children_at_once(tmp_path):
    # the first task signals its parent only once it runs; both tasks would never end, so
    # run_forked returns only if it stops its children instead of waiting for them
    done = _python(
        """
        import functools, os, signal, sys, time
        from pathlib import Path
        from qbss_pin.utils.forking import run_forked

        folder = Path(sys.argv[1])

        def forever(k):
            (folder / f"{k}.pid").write_text(str(os.getpid()))
            if k == 0:
                while not (folder / "1.pid").exists():  # both children inside their task
                    time.sleep(0.01)
                os.kill(os.getppid(), signal.SIGINT)
            while True:
                time.sleep(1)

        try:
            run_forked([functools.partial(forever, k) for k in range(2)], workers=2)
        except KeyboardInterrupt:
            pids = [int((folder / f"{k}.pid").read_text()) for k in range(2)]
            gone = []
            for pid in pids:
                try:
                    os.kill(pid, 0)
                    gone.append(False)
                except ProcessLookupError:
                    gone.append(True)
            print("interrupted", gone)
    """,
        str(tmp_path),
    )
    assert done.stdout.strip() == "interrupted [True, True]"


def test_the_helper_prepares_only_while_no_tasks_have_come():
    # _serve with a pipe stand-in that has tasks waiting once the first step has run
    done = _python("""
        import functools, os
        from qbss_pin.utils import forking

        ran = []

        class Pipe:
            def poll(self):
                return len(ran) >= 1
            def recv(self):
                return [functools.partial(abs, -5)]
            def send(self, answer):
                print(answer, ran)

        steps = [functools.partial(ran.append, k) for k in range(3)]
        forking._serve(Pipe(), lambda: steps, os.getppid())
    """)
    assert done.stdout.strip() == "(True, [5]) [0]"


#: A Ctrl-C that arrives while this process forks, as one in the hooks Python runs then
#: would: the first fork's after-fork hook in this process signals it (deterministically).
_CTRL_C_DURING_A_FORK = """
    import os, signal, sys
    from qbss_pin.utils import forking

    armed = [True]

    def ctrl_c_now():
        if armed[0]:
            armed[0] = False
            os.kill(os.getpid(), signal.SIGINT)

    os.register_at_fork(after_in_parent=ctrl_c_now)
    assert forking.fork_is_safe()
    try:
        if sys.argv[1] == "run_forked":
            forking.run_forked([lambda: 1, lambda: 2], workers=2)
        elif sys.argv[1] == "helper":
            forking.WarmHelper(warm=lambda: None).close()
        else:
            from qbss_pin.sweeps.runner import run_sweep
            from qbss_pin.sweeps.spec import sweep_from_text

            spec = sweep_from_text(
                'name = "two"\\nscenario = "paper"\\ncontrollers = ["full"]\\n'
                '[set]\\n"simulation.horizon" = 0.2\\n[grid]\\n"gains.k_v" = [10.0, 15.0, 20.0]\\n',
                "two.toml",
            )
            run_sweep(spec, sys.argv[2], workers=2, progress=False, summary=False)
    except KeyboardInterrupt:
        print("interrupted", armed[0])
    else:
        print("went on", armed[0])
"""


@pytest.mark.parametrize("forker", ["run_forked", "helper", "sweep"])
def test_a_ctrl_c_while_forking_interrupts_instead_of_being_lost(tmp_path, forker):
    # before: Python raised it inside its own at-fork hook (logging's), printed it as
    # "Exception ignored" and went on; a served study ran to its end after a Ctrl-C
    done = _python(_CTRL_C_DURING_A_FORK, forker, str(tmp_path / "sweep"))
    assert done.stdout.split() == ["interrupted", "False"], done.stderr
    assert "Exception ignored" not in done.stderr
