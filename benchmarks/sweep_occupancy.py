"""How busy two local sweep workers are: wall time and each worker's summed run time.

Runs ``bench_sweep.py``'s 48-run sweep on ``--workers 2`` in a warm process (three runs on
one worker first) and prints the wall time, the summed wall time of the runs each worker
ran (from ``timing.csv``) and the time both left idle. It measures the package's own loss
(start-up of the child, queueing, the last run's tail, recording) apart from the host's
(runs slower side by side), and runs against any commit of the package that is first on
the import path:

    .venv/bin/python benchmarks/sweep_occupancy.py
    git worktree add /tmp/old COMMIT
    PYTHONPATH=/tmp/old .venv/bin/python benchmarks/sweep_occupancy.py

Not part of ``make bench`` (``bench_sweep.py`` prints the same split for each backend).
"""

from __future__ import annotations

import os
import platform
import sys
import tempfile
from pathlib import Path

sys.path.insert(0, str(Path(__file__).resolve().parent))

from bench_sweep import SPEC

import qbss_pin
from qbss_pin.sweeps.runner import run_sweep
from qbss_pin.sweeps.spec import sweep_from_text
from qbss_pin.sweeps.table import read_rows


def main() -> dict[str, float]:
    spec = sweep_from_text(SPEC, "bench_sweep.py")
    with tempfile.TemporaryDirectory() as tmp:
        warm = Path(tmp) / "warm"
        run_sweep(spec, warm, workers=1, progress=False, summary=False, max_runs=3)
        outcome = run_sweep(spec, Path(tmp) / "two", workers=2, progress=False, summary=False)
        rows = read_rows(Path(tmp) / "two" / "timing.csv")
    me = f"{platform.node()}:{os.getpid()}"
    own = sum(float(r["wall_time_s"]) for r in rows if r["worker"] == me)
    child = sum(float(r["wall_time_s"]) for r in rows if r["worker"] != me)
    wall = outcome.wall_time_s
    print(f"package: {Path(qbss_pin.__file__).parent}")
    print(
        f"  2 local workers: wall {wall:.2f} s; this process busy {own:.2f} s ({own / wall:.1%}), "
        f"the child {child:.2f} s ({child / wall:.1%}); idle {2 * wall - own - child:.2f} s"
    )
    return {"wall_s": wall, "idle_s": 2 * wall - own - child}


if __name__ == "__main__":
    main()
