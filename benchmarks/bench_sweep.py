"""Benchmark: sweep throughput on 1 and 2 local workers and on a 2-worker Dask LocalCluster.

One Monte Carlo sweep (the paper scenario over 10 s, perturbed object mass and motors, the
three controllers, 16 samples: 48 runs) is run on three backends, each ``REPEATS`` times,
interleaved, and the best wall time of each is reported (this is a shared virtual machine):

- ``--workers 1`` (in this process);
- ``--workers 2`` (this process and one child, forked or spawned as
  ``qbss_pin.sweeps.runner._start_method`` decides; its start-up is included);
- ``--scheduler local --workers 2`` (a Dask LocalCluster of two single-threaded worker
  processes with the settings of ``qbss-pin sweep --scheduler local``; the cluster is
  started before the clock starts, with the package imported and its compiled kernels
  loaded on every worker, as on a cluster in use; its start-up time is printed apart).

It prints wall time, runs per second and the speed-up over one worker (target on this
2-core machine: at least 1.8x on two workers), and checks that the three tables are
identical. The host does not always give two processes two full cores (a pure CPU loop in
two processes measured 1.56x to 1.84x over one in the same hour), hence the repeats, and the
benchmark measures that too: before each repeat, a fixed pure-Python loop runs in one
process and then in two at once, and the best ratio is printed as the host's capacity for two
processes at the time, the most any two-worker sweep could reach then. For each backend's best
sweep it also prints, from its ``timing.csv``, how busy the workers were (the runs' summed
wall time over workers times the sweep's wall time: what scheduling, start-up and the last
run's tail leave idle) and how much longer a run took than on one worker (what the host's
sharing of its cores costs): the speed-up is about two times the first over the second.

Run: ``python benchmarks/bench_sweep.py`` (or ``make bench``).
"""

from __future__ import annotations

import multiprocessing
import tempfile
import time
from concurrent.futures import ProcessPoolExecutor
from pathlib import Path

from qbss_pin.sweeps.runner import LOCAL_CLUSTER_CONFIG, _start_method, _warm_worker, run_sweep
from qbss_pin.sweeps.spec import sweep_from_text
from qbss_pin.sweeps.table import read_rows

SPEC = """
name = "bench-sweep"
scenario = "paper"
controllers = ["full", "observer", "full-filtered"]
seed = 1
samples = 16
metrics = ["rms_position_error_last_half_m", "peak_voltage_after_1s_V"]

[set]
"simulation.horizon" = 10.0

[random]
"cell.object_mass" = { uniform = [0.5, 2.0] }
"cell.motor_resistance_spread" = { uniform = [0.0, 0.2] }
"plant.disturbance_scale" = { uniform = [0.0, 2.0] }
"""
TARGET_SPEEDUP = 1.8
#: Interleaved repeats of the three sweeps; the best wall time of each is reported.
REPEATS = 3


def _dask_sweep(out: Path) -> tuple[float, float] | None:
    """Wall time of the sweep on a fresh 2-worker LocalCluster, and the cluster's start-up.

    Run in a process of its own, as ``qbss-pin sweep --scheduler local`` is: Dask leaves a
    thread behind in the process that ran a cluster, and local workers are then spawned
    instead of forked (``qbss_pin.sweeps.runner._start_method``), which would slow the next
    local-process sweeps of this benchmark.
    """
    try:
        import dask
        from distributed import Client, LocalCluster
    except ImportError:
        return None
    spec = sweep_from_text(SPEC, "bench_sweep.py")
    start = time.perf_counter()
    with dask.config.set(LOCAL_CLUSTER_CONFIG), LocalCluster(
        n_workers=2, threads_per_worker=1, dashboard_address=None, silence_logs=40
    ) as cluster, Client(cluster) as client:  # fmt: skip
        client.run(_warm_worker)  # import the package and load its kernels on every worker
        startup = time.perf_counter() - start
        outcome = run_sweep(
            spec, out, workers=2, scheduler=cluster.scheduler_address, progress=False,
            summary=False, force=True,
        )  # fmt: skip
    return outcome.wall_time_s, startup


#: Iterations of the host-capacity loop (about 0.5 s in one process here).
CAPACITY_LOOP = 6_000_000


def _cpu_loop(n: int) -> float:
    """A fixed amount of pure-Python arithmetic (no memory traffic to speak of)."""
    x = 0.0
    for k in range(n):
        x += (k % 7) * 0.5
    return x


def _host_capacity() -> float:
    """Wall time of the loop in one process over that of two processes running it at once."""
    context = multiprocessing.get_context("spawn")
    with context.Pool(2) as pool:
        pool.map(_cpu_loop, [1000, 1000])  # start-up outside the clock
        start = time.perf_counter()
        pool.apply(_cpu_loop, (CAPACITY_LOOP,))
        one = time.perf_counter() - start
        start = time.perf_counter()
        pool.map(_cpu_loop, [CAPACITY_LOOP, CAPACITY_LOOP], chunksize=1)
        two = time.perf_counter() - start
    return 2.0 * one / two


def _run_seconds(out: Path) -> float:
    """Summed wall time of the runs of the sweep in ``out`` (its ``timing.csv``) [s]."""
    return sum(float(row["wall_time_s"]) for row in read_rows(out / "timing.csv"))


def main() -> dict[str, float]:
    spec = sweep_from_text(SPEC, "bench_sweep.py")
    walls: dict[str, list[float]] = {"1 local worker": [], "2 local workers": []}
    busy: dict[str, list[float]] = {label: [] for label in walls}  # summed run time [s]
    startups: list[float] = []
    methods: set[str] = set()  # how the local children started (forked, or spawned)
    with tempfile.TemporaryDirectory() as tmp:
        root = Path(tmp)
        capacities = []
        for _ in range(REPEATS):  # interleaved, so that a slow spell of the host hits all three
            capacities.append(_host_capacity())
            for label, workers, folder in (
                ("1 local worker", 1, "w1"),
                ("2 local workers", 2, "w2"),
            ):
                if workers > 1:
                    methods.add(_start_method())
                outcome = run_sweep(spec, root / folder, workers=workers, progress=False,
                                    summary=False, force=True)  # fmt: skip
                walls[label].append(outcome.wall_time_s)
                busy[label].append(_run_seconds(root / folder))
            with ProcessPoolExecutor(1, mp_context=multiprocessing.get_context("spawn")) as own:
                on_dask = own.submit(_dask_sweep, root / "dask").result()
            if on_dask is None:
                print("  (dask distributed not installed: pip install 'qbss_pin[dask]')")
            else:
                walls.setdefault("2-worker Dask LocalCluster", []).append(on_dask[0])
                busy.setdefault("2-worker Dask LocalCluster", []).append(
                    _run_seconds(root / "dask")
                )
                startups.append(on_dask[1])
        tables = {p: (root / p / "results.csv").read_text() for p in ("w1", "w2", "dask")
                  if (root / p / "results.csv").exists()}  # fmt: skip
    print(
        f"sweep of {spec.n_runs} runs (paper scenario, 10 s each, three controllers), "
        f"best of {REPEATS}"
    )
    base = min(walls["1 local worker"])
    base_runs = busy["1 local worker"][walls["1 local worker"].index(base)]
    figures: dict[str, float] = {}
    split = []
    for label, times in walls.items():
        wall = min(times)
        speedup = base / wall
        verdict = ""
        if label != "1 local worker":
            met = "met" if speedup >= TARGET_SPEEDUP else "NOT met"
            verdict = f" (target >= {TARGET_SPEEDUP}x: {met})"
            runs = busy[label][times.index(wall)]
            split.append(
                f"  ({label}: workers busy {runs / (2 * wall):.1%} of the wall, a run "
                f"{runs / base_runs:.2f}x as long as on one worker)"
            )
        print(
            f"  {label:27s}: wall {wall:6.1f} s (runs: {', '.join(f'{t:.1f}' for t in times)}), "
            f"{spec.n_runs / wall:5.2f} runs/s, speed-up {speedup:4.2f}x{verdict}"
        )
        figures[f"{label} runs_per_s"] = spec.n_runs / wall
    print("\n".join(split))
    print(f"  (local children started by: {', '.join(sorted(methods))})")
    if startups:
        print(f"  (LocalCluster start-up, not in its wall time: {min(startups):.1f} s)")
    print(
        f"  (host capacity for two processes, a pure CPU loop: "
        f"{', '.join(f'{c:.2f}x' for c in capacities)}; the ceiling of any 2-worker speed-up)"
    )
    figures["host_capacity_2_processes"] = max(capacities)
    same = len(set(tables.values())) == 1
    print(f"  tables identical on every backend: {'yes' if same else 'NO'}")
    return figures


if __name__ == "__main__":
    main()
