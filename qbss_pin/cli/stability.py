"""``qbss-pin stability``: frozen-time eigenvalues and the largest stable gains."""

from __future__ import annotations

import argparse
from pathlib import Path
from typing import Any

from qbss_pin.studies.scenario import CONTROLLERS


def _cmd_stability(args: argparse.Namespace) -> int:
    from qbss_pin.studies.scenario import load_scenario
    from qbss_pin.studies.stability import print_report, stability_report

    scenario = load_scenario(args.scenario, args.set)
    if args.rate is None:
        args.rate = scenario.simulation.rate or 1000.0
    if args.delay is not None and args.delay < 0:
        from qbss_pin.errors import ParameterError

        raise ParameterError(f"--delay {args.delay}: must be an integer >= 0 (samples)")
    controllers = list(CONTROLLERS) if args.controller == "all" else [args.controller]
    out = Path(args.out) if args.out else Path("out") / scenario.name / "stability"
    report = stability_report(scenario, out, controllers, rate=args.rate, delay=args.delay)
    print_report(report)
    return 0


def register_cli(subparsers: Any) -> argparse.ArgumentParser:
    """Add ``stability [SCENARIO] [--controller ...] [--out DIR] [--rate HZ] [--set K=V]``.

    Args:
        subparsers: The object returned by ``ArgumentParser.add_subparsers``.

    Returns:
        The sub-command's parser (its ``func`` default runs the command and returns 0;
        :class:`~qbss_pin.errors.QbssPinError` propagates to ``main``, which exits with 2).
    """
    p = subparsers.add_parser(
        "stability",
        help="frozen-time eigenvalues and the largest stable adaptation gain and K_I",
        description="Linearise the closed loop along the path (frozen time), find the largest "
        "stable adaptation gain of each controller (predicted and by short runs) and the "
        "largest stable K_I of the sampled-data loop; print them and write stability.png.",
    )
    p.add_argument(
        "scenario", nargs="?", default="paper", help="shipped scenario name or path to a .toml"
    )
    p.add_argument(
        "--controller", default="all", choices=[*CONTROLLERS, "all"], help="which controller(s)"
    )
    p.add_argument("--out", help="output folder (default: out/<scenario name>/stability)")
    p.add_argument(
        "--rate",
        type=float,
        default=None,
        help="sampled-data controller rate [Hz] (default: the scenario's, else 1000)",
    )
    p.add_argument("--delay", type=int, default=None,
                   help="computation delay of the sampled-data analysis [samples] "
                        "(default: the scenario's simulation.delay_samples)")  # fmt: skip
    p.add_argument(
        "--set",
        action="append",
        default=[],
        metavar="KEY=VALUE",
        help="override a scenario field, e.g. --set gains.k_internal=1 (repeatable)",
    )
    p.set_defaults(func=_cmd_stability)
    return p
