"""``qbss-pin sweep`` and ``qbss-pin sweep-summary``: the command-line face of the sweeps.

Exit status: 0 when every run is recorded (failed runs are results, counted in the
summary), 2 on bad input, 130 when interrupted by Ctrl-C or SIGTERM (the finished rows are
kept; the same command resumes).
"""

from __future__ import annotations

import argparse
import signal
import sys
from typing import Any

from qbss_pin.sweeps.spec import load_sweep, shipped_sweeps, sweep_path


def _cmd_sweep(args: argparse.Namespace) -> int:
    from qbss_pin.sweeps.runner import SweepInterrupted, default_output, run_sweep

    if args.show:
        print(sweep_path(args.spec).read_text(encoding="utf-8"), end="")
        return 0
    spec = load_sweep(args.spec)
    out = args.out or default_output(spec)
    where = f"Dask scheduler {args.scheduler}" if args.scheduler else f"{args.workers} worker(s)"
    if args.scheduler == "local":
        where = f"a Dask LocalCluster of {args.workers} worker(s)"
    print(
        f"sweep {spec.name}: {spec.n_runs} runs ({spec.n_grid_points} grid points x "
        f"{spec.samples} samples x {len(spec.controllers)} controllers) on {where} -> {out}",
        flush=True,
    )

    def terminate(signum: int, frame: Any) -> None:
        raise KeyboardInterrupt  # a batch system's SIGTERM stops the sweep like Ctrl-C

    previous = signal.signal(signal.SIGTERM, terminate)
    try:
        outcome = run_sweep(
            spec,
            out,
            workers=args.workers,
            scheduler=args.scheduler,
            force=args.force,
            retry_failed=args.retry_failed,
            progress=args.progress,
            summary=not args.no_summary,
            max_runs=args.max_runs,
        )
    except SweepInterrupted as exc:
        print(f"qbss-pin: {exc}", file=sys.stderr)
        return 130
    except KeyboardInterrupt:  # after the last run: only the summary is missing
        print(
            f"qbss-pin: interrupted while writing the summary; the table is complete: "
            f"qbss-pin sweep-summary {out} writes the summary",
            file=sys.stderr,
        )
        return 130
    finally:
        signal.signal(signal.SIGTERM, previous)
    c = outcome.counts
    print(
        f"{outcome.executed} runs executed, {outcome.skipped} already recorded, in "
        f"{outcome.wall_time_s:.1f} s ({outcome.throughput:.2f} runs/s); table: "
        f"{c['completed']} completed, {c['diverged']} diverged, {c['failed']} failed; "
        f"{outcome.successes} within the tracking bound"
    )
    print(f"wrote {outcome.out / 'results.csv'}")
    recorded = sum(c.values())
    if recorded < spec.n_runs:
        print(f"{spec.n_runs - recorded} runs still missing: run the same command to go on")
    elif not args.no_summary:
        print(f"wrote {outcome.out / 'summary'} (success.md, distributions.png, metric_vs_*.png)")
    return 0


def _cmd_summary(args: argparse.Namespace) -> int:
    from qbss_pin.sweeps.summary import write_summary

    for path in write_summary(args.folder):
        print(f"wrote {path}")
    return 0


def register_cli(subparsers: Any) -> None:
    """Add ``sweep SPEC [--workers N | --scheduler ADDRESS] ...`` and ``sweep-summary OUT``.

    Args:
        subparsers: The object returned by ``ArgumentParser.add_subparsers``.
    """
    p = subparsers.add_parser(
        "sweep",
        help="run a sweep / Monte Carlo file on local processes or a Dask cluster",
        description="Expand a sweep file (grid and random parameters, seed, metrics) into "
        "runs and run them, streaming one row per run to OUT/results.csv; an interrupted "
        "sweep resumes where it stopped. Shipped sweeps: " + ", ".join(shipped_sweeps()) + ".",
    )
    p.add_argument("spec", help="shipped sweep name or path to a sweep .toml file")
    p.add_argument(
        "--workers", type=int, default=1, help="local processes (or LocalCluster size; default 1)"
    )
    p.add_argument(
        "--scheduler",
        metavar="ADDRESS",
        help="Dask scheduler address (tcp://host:8786), or 'local' for a LocalCluster of "
        "--workers processes; needs the dask extra",
    )
    p.add_argument("--out", help="output folder (default: out/sweeps/<name>)")
    p.add_argument("--force", action="store_true", help="discard the table in --out, start over")
    p.add_argument(
        "--retry-failed", action="store_true", help="run again the runs recorded as failed"
    )
    p.add_argument("--max-runs", type=int, help="run at most this many missing runs, then stop")
    p.add_argument("--no-summary", action="store_true", help="do not write summary/")
    p.add_argument("--show", action="store_true", help="print the sweep file and exit")
    p.add_argument(
        "--progress",
        action=argparse.BooleanOptionalAction,
        default=None,
        help="progress bar (default: only on a terminal)",
    )
    p.set_defaults(func=_cmd_sweep)

    s = subparsers.add_parser(
        "sweep-summary", help="(re)write the success table and figures of a sweep folder"
    )
    s.add_argument("folder", help="a sweep output folder (with results.csv and sweep.json)")
    s.set_defaults(func=_cmd_summary)


__all__ = ["register_cli"]
