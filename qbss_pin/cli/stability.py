"""``qbss-pin stability``: frozen-time eigenvalues and the largest stable gains."""

from __future__ import annotations

import argparse
import math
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
    references = reference_gains(args.reference_gain, controllers)
    report = stability_report(
        scenario, out, controllers, rate=args.rate, reference_gains=references, delay=args.delay
    )
    print_report(report)
    return 0


def reference_gains(entries: list[str], controllers: list[str]) -> dict[str, float] | float | None:
    """The ``--reference-gain`` values: one gain for all, or ``{controller: gain}``.

    Args:
        entries: Each ``GAIN`` (every controller) or ``CONTROLLER=GAIN``; a later entry
            wins.
        controllers: The controllers analysed (a named one must be among them).

    Returns:
        ``None`` without entries, else what
        :func:`~qbss_pin.studies.stability.stability_report` takes as ``reference_gains``.

    Raises:
        ParameterError: A gain that is not a positive number, or an unknown controller.
    """
    from qbss_pin.errors import ParameterError

    if not entries:
        return None
    common: float | None = None
    named: dict[str, float] = {}
    for entry in entries:
        name, _, text = entry.rpartition("=")
        try:
            gain = float(text)
        except ValueError:
            gain = math.nan
        if not (math.isfinite(gain) and gain > 0):
            raise ParameterError(
                f"--reference-gain {entry!r}: give a positive adaptation gain 1/Gamma_sigma, "
                "as GAIN or CONTROLLER=GAIN (e.g. 200 or observer=200)"
            )
        if not name:
            common, named = gain, {}
        elif name not in controllers:
            raise ParameterError(
                f"--reference-gain {entry!r}: {name!r} is not analysed here; "
                f"valid: {', '.join(controllers)}"
            )
        else:
            named[name] = gain
    if common is None:
        return named
    return {name: named.get(name, common) for name in controllers}


def register_cli(subparsers: Any) -> argparse.ArgumentParser:
    """Add ``stability [SCENARIO] [--controller ...] [--rate HZ] [--reference-gain G] ...``.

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
        "--reference-gain",
        action="append",
        default=[],
        metavar="[CONTROLLER=]GAIN",
        help="adaptation gain 1/Gamma_sigma of the stable run the frozen-time eigenvalues "
        "follow when the scenario's own gain diverges, for every controller or one "
        "(repeatable), e.g. --reference-gain 200 or --reference-gain observer=200",
    )
    p.add_argument(
        "--set",
        action="append",
        default=[],
        metavar="KEY=VALUE",
        help="override a scenario field, e.g. --set gains.k_internal=1 (repeatable)",
    )
    p.set_defaults(func=_cmd_stability)
    return p
