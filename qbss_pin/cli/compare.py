"""``qbss-pin compare-approximators``: the approximator comparison study."""

from __future__ import annotations

import argparse
from pathlib import Path
from typing import Any

from qbss_pin.studies.scenario import APPROXIMATOR_CHOICES, CONTROLLERS


def _cmd_compare(args: argparse.Namespace) -> int:
    from qbss_pin.studies.approximator_comparison import DEFAULT_SIZES, compare_approximators
    from qbss_pin.studies.scenario import load_scenario

    scenario = load_scenario(args.scenario, args.set)
    out = Path(args.out) if args.out else Path("out") / f"{scenario.name}-approximators"
    rows = compare_approximators(
        scenario,
        sizes=tuple(args.sizes) if args.sizes else DEFAULT_SIZES,
        names=tuple(args.approximators),
        controllers=tuple(args.controller),
        out=out,
        force=args.force,
        gain_normalisation=args.gain_normalisation,
    )
    diverged = sum(r["diverged"] for r in rows)
    print(f"wrote {out}/ (approximators.md, approximators.json, figures/); {len(rows)} runs, "
          f"{diverged} diverged")  # fmt: skip
    return 0


def _positive_int(text: str) -> int:
    try:
        value = int(text)
    except ValueError:
        raise argparse.ArgumentTypeError(f"{text!r} is not an integer") from None
    if value < 1:
        raise argparse.ArgumentTypeError(f"{value} must be >= 1")
    return value


def register_cli(subparsers: Any) -> argparse.ArgumentParser:
    """Add ``compare-approximators`` to the ``qbss-pin`` sub-command parsers.

    Args:
        subparsers: The object returned by ``parser.add_subparsers()``.

    Returns:
        The new sub-parser (its ``func`` default runs the comparison and returns 0; errors
        are raised as :class:`~qbss_pin.errors.QbssPinError`, which ``qbss-pin`` maps to 2).
    """
    cmd = subparsers.add_parser(
        "compare-approximators",
        help="run a scenario with each approximator at several sizes; table and figures",
        description="Run the scenario with each approximator (q-BSS, Bernstein, Fourier, "
        "Legendre, Chebyshev, Gaussian RBF, fuzzy) at several terms per axis and write a "
        "table (approximators.md, .json) and figures. Diverged runs are reported in the "
        "table; the exit status is 0 unless the input is bad (2).",
    )
    cmd.add_argument(
        "scenario", nargs="?", default="paper", help="shipped scenario name or path to a .toml"
    )
    cmd.add_argument(
        "--sizes", nargs="+", type=_positive_int, default=None,
        help="terms per axis (default: the comparison's, 5 11 21)",
    )  # fmt: skip
    cmd.add_argument(
        "--approximators", nargs="+", choices=APPROXIMATOR_CHOICES,
        default=list(APPROXIMATOR_CHOICES), help="approximators (default: all)",
    )  # fmt: skip
    cmd.add_argument(
        "--controller", nargs="+", choices=CONTROLLERS, default=["observer"],
        help="controller(s) (default observer)",
    )  # fmt: skip
    cmd.add_argument(
        "--gain-normalisation", choices=["none", "energy"], default="none",
        help="none: the scenario's learning rates for every basis; energy: scaled by each "
        "basis's energy int |xi|^2 ds relative to the scenario's approximator",
    )  # fmt: skip
    cmd.add_argument("--out", help="output folder (default: out/<scenario>-approximators)")
    cmd.add_argument(
        "--set", action="append", default=[], metavar="KEY=VALUE",
        help="override a scenario field, e.g. --set simulation.horizon=5 (repeatable)",
    )  # fmt: skip
    cmd.add_argument("--force", action="store_true", help="replace existing comparison files")
    cmd.set_defaults(func=_cmd_compare)
    return cmd
