"""``python sweep_gate.py ARGS...``: ``qbss-pin ARGS...`` with the sweep's runs held at a gate.

A helper of the interrupt tests in ``test_sweep.py``. They signal a sweep and must do it at a
moment when it provably still has work, however fast or loaded the machine is: polling the
table until it has some rows and then signalling loses the race when the sweep finishes
first. Here the sweep process itself runs its first ``SWEEP_GATE_FREE_RUNS`` runs, and every
later run it starts, as well as every run of a worker child process (forked or spawned),
waits until the file ``SWEEP_GATE/open`` exists. A held run first creates
``SWEEP_GATE/held-<pid>-<run_id>``. Once there is one such file per worker, the sweep is
frozen in a known state: exactly the free runs are recorded in the table, every worker is
inside a run that has not finished, and nothing changes until a signal arrives.

Nothing of this is in the package: the gate wraps ``qbss_pin.sweeps.runner.execute_run``
(what every local worker executes) in this process only, and its children inherit the
wrapper (fork) or install it again when they import this file as ``__mp_main__`` (spawn).

Environment:
    SWEEP_GATE: the gate's folder (must exist).
    SWEEP_GATE_FREE_RUNS: runs the sweep process runs before it holds (default 0).
"""

from __future__ import annotations

import os
import sys
import time
from pathlib import Path
from typing import Any

from qbss_pin.sweeps import runner

GATE = Path(os.environ["SWEEP_GATE"])
#: The sweep process's pid, set by it and inherited by its spawned children.
SWEEP_PID = int(os.environ.setdefault("SWEEP_GATE_SWEEP_PID", str(os.getpid())))
_free = [int(os.environ.get("SWEEP_GATE_FREE_RUNS", "0"))]
_execute_run = runner.execute_run


def _gated_execute_run(task: Any, *args: Any, **kwargs: Any) -> Any:
    if os.getpid() == SWEEP_PID and _free[0] > 0:
        _free[0] -= 1
    else:
        (GATE / f"held-{os.getpid()}-{task.run_id}").touch()
        while not (GATE / "open").exists():  # a signal interrupts the sleep
            time.sleep(0.02)
    return _execute_run(task, *args, **kwargs)


runner.execute_run = _gated_execute_run

if __name__ == "__main__":
    from qbss_pin.cli.commands import main

    sys.exit(main(sys.argv[1:]))
