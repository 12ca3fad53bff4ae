"""``qbss-pin robots``: the example-robot-data robots with a planar 3R chain, and cell files.

``qbss-pin robots`` lists the installed arms (``--all``: every robot, humanoids and legged
robots too) whose URDF has three revolute joints with parallel axes that a standing robot
can carry in the cell plane: the joint triple, the joint signs, the in-plane link lengths,
the joints to lock and at which values. ``qbss-pin robots NAME`` prints a ready-to-edit cell
file for two such robots facing each other (:func:`~qbss_pin.model.cell_template.
cell_template`); ``-o FILE`` writes it.
"""

from __future__ import annotations

import argparse
from pathlib import Path
from typing import Any

from qbss_pin.utils.atomic_io import write_text_atomic


def _format_chains(chains: Any) -> list[str]:
    """Lines describing one robot's planar chains."""
    if chains.error:
        return [f"{chains.name}: not loadable: {chains.error}"]
    head = f"{chains.name} ({chains.kind}, {chains.n_joints} joints)"
    if chains.snapped:
        head += f", after snapping {chains.snapped} rounded right angles"
    if not chains.triples:
        return [f"{head}: no planar 3R chain a standing robot can carry"]
    lines = [f"{head}:"]
    for triple, l3 in zip(chains.triples, chains.ee_lengths, strict=True):
        signs = " ".join(f"{s:+d}" for s in triple.signs)
        lengths = f"{triple.lengths[0]:.4f}, {triple.lengths[1]:.4f}"
        if l3 is not None:
            lengths += f", {l3:.4f} (to {chains.ee_frame})"
        lines.append(f"  joints {', '.join(triple.joints)}  (axes relative to the first: {signs})")
        lines.append(f"    in-plane links {lengths} m")
        nonzero = {k: v for k, v in triple.locked.items() if v != 0.0}
        if len(triple.locked) <= 6:
            lock = ", ".join(f"{k} = {v:.4g}" for k, v in triple.locked.items()) or "none"
        else:
            lock = f"the other {len(triple.locked)} joints at 0"
            if nonzero:
                lock += " except " + ", ".join(f"{k} = {v:.4g}" for k, v in nonzero.items())
        lines.append(f"    lock [rad]: {lock}")
        if triple.sensitive:
            lines.append(
                f"    keep {', '.join(triple.sensitive)} at these values (others break the "
                "parallel axes)"
            )
    return lines


def _cmd_robots(args: argparse.Namespace) -> int:
    if args.name:
        from qbss_pin.model.cell_template import cell_template

        template = cell_template(args.name, joints=args.joints)
        if args.output:
            path = write_text_atomic(Path(args.output), template.text)
            print(f"wrote {path}")
        else:
            print(template.text, end="")
        return 0
    from qbss_pin.model.robot_catalogue import catalogue

    kinds = None if args.all else ("arm",)
    print(
        "example-robot-data robots with a planar 3R chain (three revolute joints whose axes "
        "stay parallel with the other joints locked; a standing robot carries it in the cell "
        "plane). qbss-pin robots NAME prints a cell file."
    )
    for chains in catalogue(kinds):
        if chains.triples or args.all:
            print("\n".join(_format_chains(chains)))
    return 0


def register_cli(subparsers: Any) -> argparse.ArgumentParser:
    """Add ``robots [NAME] [--all] [--joints J1 J2 J3] [-o FILE]``.

    Args:
        subparsers: The object returned by ``ArgumentParser.add_subparsers``.

    Returns:
        The sub-command's parser (its ``func`` default runs the command and returns 0;
        :class:`~qbss_pin.errors.QbssPinError` propagates to ``main``, which exits with 2).
    """
    p = subparsers.add_parser(
        "robots",
        help="list example-robot-data robots with a planar 3R chain; NAME: print a cell file",
        description="Without NAME: list the installed example-robot-data arms (--all: every "
        "robot) with the joint triples that form a planar 3R chain, the joints to lock and "
        "their values, and the in-plane link lengths. With NAME: print a ready-to-edit cell "
        "file of two such robots facing each other.",
    )
    p.add_argument("name", nargs="?", help="robot short name (e.g. ur10, xarm7, z1)")
    p.add_argument("--all", action="store_true", help="every robot, not only the arms")
    p.add_argument(
        "--joints", nargs=3, metavar=("J1", "J2", "J3"), help="the planar chain (default: preset)"
    )
    p.add_argument("-o", "--output", help="write the cell file here instead of printing it")
    p.set_defaults(func=_cmd_robots)
    return p
