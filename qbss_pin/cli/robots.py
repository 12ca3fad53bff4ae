"""``qbss-pin robots``: the example-robot-data robots with a planar 3R chain, and cell files.

``qbss-pin robots`` lists the installed arms (``--all``: every robot, humanoids and legged
robots too) whose URDF has three revolute joints with parallel axes that a standing robot
can carry in the cell plane: the joint triple, the joint signs, the in-plane link lengths,
the joints to lock and at which values. ``qbss-pin robots NAME`` prints a ready-to-edit cell
file for two such robots facing each other (:func:`~qbss_pin.model.cell_template.
cell_template`); ``-o FILE`` writes it.

``qbss-pin robots NAME --spatial`` prints (``-o FILE``: writes) a spatial cell file instead:
two full arms (six or seven revolute joints) facing each other in SE(3), for an
example-robot-data name or a URDF path (:func:`~qbss_pin.model.spatial_cell_template.
spatial_cell_template`), after checking the design path on it with
:func:`~qbss_pin.studies.spatial_workspace_check.check_spatial_path`; what was checked goes
to standard error when the file goes to standard output, so the printed file stays clean.
"""

from __future__ import annotations

import argparse
import math
import sys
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


#: The design path of the spatial cells (docs/spatial-cells-design.md, section 10): the
#: lemniscate (85) with amplitudes 0.15 m (times the robot's scale) in the plane through the
#: nominal pose tilted 0.5 rad about x, turns of 15 deg about the box's x and y axes; one
#: period (2 pi s) sampled every 0.05 s.
DESIGN_AMPLITUDE, DESIGN_TILT, DESIGN_TURN, DESIGN_STEP = 0.15, 0.5, math.radians(15.0), 0.05


def design_path_check(cell: Any, nominal: Any, scale: float, factor: float, seed: Any) -> Any:
    """:func:`~qbss_pin.studies.spatial_workspace_check.check_spatial_path` on the design path.

    Args:
        cell: The :class:`~qbss_pin.model.spatial_cell.SpatialCell`.
        nominal: The object's nominal pose (``pin.SE3``): the path's centre and orientation.
        scale: The robot's scale (the amplitudes are ``0.15 scale`` m).
        factor: 1 for the design path, 1.1 for the margin check (amplitudes and turns).
        seed: IK seed of the first sample (n,) [rad].

    Raises:
        WorkspaceError: A sampled pose is out of reach within the joint limits.
    """
    import warnings

    from qbss_pin.control.spatial_trajectories import SpatialLemniscate
    from qbss_pin.studies.spatial_workspace_check import BranchChangeWarning, check_spatial_path

    path = SpatialLemniscate(
        center=tuple(nominal.translation),
        amplitude=(factor * DESIGN_AMPLITUDE * scale,) * 2,
        plane_rotation=(DESIGN_TILT, 0.0, 0.0),
        rotation=nominal.rotation,
        angles=(factor * DESIGN_TURN,) * 2,
    )
    step = DESIGN_STEP if factor == 1.0 else 2 * DESIGN_STEP
    with warnings.catch_warnings():
        warnings.simplefilter("ignore", BranchChangeWarning)  # the joint step is checked
        return check_spatial_path(cell, path, horizon=2 * math.pi, step=step, seed=seed)


def _spatial(args: argparse.Namespace) -> int:
    """``robots NAME --spatial``: the spatial cell file and what was checked."""
    from qbss_pin.model.spatial_cell_template import spatial_cell_template

    template = spatial_cell_template(args.name, design_path_check, ee_frame=args.ee_frame)
    c, g = template.check, template.larger
    cell = template.description
    arms = cell.build_arms()
    lines = [
        f"{args.name}: {arms[0].nq} revolute joints to {arms[0].ee_frame} "
        f"({', '.join(arms[0].joint_names)}); scale {template.scale:g} of the UR5 pair, "
        f"{template.style} grasp, bases {2 * abs(cell.arms[0].base.translation[1]):.4g} m "
        f"apart, box {cell.rigid_object.mass:g} kg at "
        f"{cell.nominal_pose.translation[2]:.4g} m",
        f"  home (IK at the nominal pose) [rad]: "
        f"{', '.join(f'{v:.4f}' for v in cell.arms[0].home or ())}; closure residual "
        f"{template.closure:.2e}",
        f"  design path ({c.samples} poses over 2 pi s): condition number <= "
        f"{c.max_condition_number:.3g}, joint-limit margin >= {c.min_limit_margin:.3g} rad, "
        f"largest joint step {c.max_joint_step:.3g} rad, closure <= {c.max_closure:.1e}",
        f"  the path 10 % larger: condition number <= {g.max_condition_number:.3g}, "
        f"joint-limit margin >= {g.min_limit_margin:.3g} rad",
        f"  holding torques at the nominal pose <= {100 * template.holding_fraction:.0f} % of "
        "the effort limits",
    ]
    if cell.arms[0].self_motion_joint:
        lines.append(f"  self-motion joint: {cell.arms[0].self_motion_joint}")
    for reason in template.tried:
        lines.append(f"  layout refused: {reason}")
    report = "\n".join(lines)
    if args.output:
        path = write_text_atomic(Path(args.output), template.text)
        print(report)
        print(f"wrote {path}")
    else:
        print(template.text, end="")
        print(report, file=sys.stderr)
    return 0


def _cmd_robots(args: argparse.Namespace) -> int:
    if args.spatial or args.ee_frame:
        from qbss_pin.errors import ParameterError

        if not args.name:
            raise ParameterError(
                "robots --spatial needs NAME (a robot's short name or a URDF path)"
            )
        if not args.spatial:
            raise ParameterError("--ee-frame is an option of robots NAME --spatial")
        if args.joints or args.all:
            raise ParameterError(
                "--joints and --all are options of the planar cell file; --spatial uses the "
                "whole chain to the end-effector frame"
            )
        return _spatial(args)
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
    """Add ``robots [NAME] [--all] [--joints J1 J2 J3] [--spatial [--ee-frame F]] [-o FILE]``.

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
        "file of two such robots facing each other. With NAME --spatial (NAME: a short name "
        "or a URDF path): a spatial cell file of two full arms facing each other in SE(3), "
        "checked along the design path.",
    )
    p.add_argument(
        "name",
        nargs="?",
        help="robot short name (e.g. ur10, xarm7, z1); with --spatial also a URDF path",
    )
    p.add_argument("--all", action="store_true", help="every robot, not only the arms")
    p.add_argument(
        "--joints", nargs=3, metavar=("J1", "J2", "J3"), help="the planar chain (default: preset)"
    )
    p.add_argument("-o", "--output", help="write the cell file here instead of printing it")
    p.add_argument(
        "--spatial",
        action="store_true",
        help="a spatial cell file: two full arms (six or seven revolute joints) in SE(3); NAME "
        "may be a URDF path",
    )
    p.add_argument(
        "--ee-frame", help="with --spatial: the grasp frame (default: the registry's or the tip)"
    )
    p.set_defaults(func=_cmd_robots)
    return p
