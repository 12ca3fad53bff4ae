"""Benchmark: sweep throughput on 1 and 2 local workers and on a 2-worker Dask LocalCluster.

One Monte Carlo sweep (the paper scenario over 10 s, perturbed object mass and motors, the
three controllers, 16 samples: 48 runs) is run three times into fresh folders:

- ``--workers 1`` (in this process);
- ``--workers 2`` (two spawned local processes; their start-up is included);
- ``--scheduler local --workers 2`` (a Dask LocalCluster of two single-threaded worker
  processes with the settings of ``qbss-pin sweep --scheduler local``; the cluster is
  started before the clock starts, as a cluster is in use, and its start-up time is
  printed apart).

It prints wall time, runs per second and the speed-up over one worker (target on this
2-core machine: at least 1.8x on two workers), and checks that the three tables are
identical.

Run: ``python benchmarks/bench_sweep.py`` (or ``make bench``).
"""

from __future__ import annotations

import tempfile
import time
from pathlib import Path

from qbss_pin.sweep import LOCAL_CLUSTER_CONFIG, _warm_worker, run_sweep
from qbss_pin.sweep_spec import sweep_from_text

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


def main() -> dict[str, float]:
    spec = sweep_from_text(SPEC, "bench_sweep.py")
    figures: dict[str, float] = {}
    with tempfile.TemporaryDirectory() as tmp:
        root = Path(tmp)
        serial = run_sweep(spec, root / "w1", workers=1, progress=False, summary=False)
        local = run_sweep(spec, root / "w2", workers=2, progress=False, summary=False)
        dask_wall = None
        try:
            import dask
            from distributed import Client, LocalCluster

            start = time.perf_counter()
            with (
                dask.config.set(LOCAL_CLUSTER_CONFIG),
                LocalCluster(
                    n_workers=2, threads_per_worker=1, dashboard_address=None, silence_logs=40
                ) as cluster,
            ):
                with Client(cluster) as client:
                    client.run(_warm_worker)  # import the package on every worker
                    startup = time.perf_counter() - start
                    on_dask = run_sweep(
                        spec,
                        root / "dask",
                        workers=2,
                        scheduler=cluster.scheduler_address,
                        progress=False,
                        summary=False,
                    )
            dask_wall = on_dask.wall_time_s
        except ImportError:
            print("  (dask distributed not installed: pip install 'qbss_pin[dask]')")
        base = serial.wall_time_s
        print(f"sweep of {spec.n_runs} runs (paper scenario, 10 s each, three controllers)")
        rows = [("1 local worker", serial.wall_time_s), ("2 local workers", local.wall_time_s)]
        if dask_wall is not None:
            rows.append(("2-worker Dask LocalCluster", dask_wall))
        for label, wall in rows:
            speedup = base / wall
            verdict = ""
            if label != "1 local worker":
                met = "met" if speedup >= TARGET_SPEEDUP else "NOT met"
                verdict = f" (target >= {TARGET_SPEEDUP}x: {met})"
            print(
                f"  {label:27s}: wall {wall:6.1f} s, {spec.n_runs / wall:5.2f} runs/s, "
                f"speed-up {speedup:4.2f}x{verdict}"
            )
            figures[f"{label} runs_per_s"] = spec.n_runs / wall
        if dask_wall is not None:
            print(f"  (LocalCluster start-up, not in its wall time: {startup:.1f} s)")
        tables = {p: (root / p / "results.csv").read_text() for p in ("w1", "w2", "dask")
                  if (root / p / "results.csv").exists()}  # fmt: skip
        same = len(set(tables.values())) == 1
        print(f"  tables identical on every backend: {'yes' if same else 'NO'}")
    return figures


if __name__ == "__main__":
    main()
