"""The ``qbss-pin`` command line.

Exit status: 0 on success, 2 on bad input (any :class:`~qbss_pin.errors.QbssPinError`
raised before or while running), 3 when a simulation diverged (its report and metrics are
still written), 1 on an unexpected error.
"""

from __future__ import annotations

import argparse
import functools
import json
import sys
import time
import warnings
from collections.abc import Sequence
from pathlib import Path

import numpy as np

from qbss_pin.errors import QbssPinError
from qbss_pin.utils.atomic_io import write_text_atomic
from qbss_pin.utils.interrupts import interrupts_restored

#: Initial object pose of the paper study: x_d(0) of the lemniscate (85) + (0.05, -0.05, 0).
PAPER_INITIAL_POSE = (0.5 * np.cos(4.0) + 0.05, 1.65 - 0.05, 0.0)


def _cell_report(x_o: Sequence[float], cell_name: str = "default") -> dict[str, object]:
    """Object-space quantities of a cell (default: the default cell) at pose ``x_o``."""
    from qbss_pin.model.cell_description import load_cell
    from qbss_pin.model.cooperative_cell import CooperativeCell

    cell = CooperativeCell.default() if cell_name == "default" else load_cell(cell_name)
    x = np.asarray(x_o, dtype=float)
    q = cell.ik(x)
    M_c, C_c, G_c = cell.object_space_dynamics(x, np.zeros(3), q)
    tau = cell.holding_torques(x, q)
    return {
        "object_pose_m_m_rad": x.tolist(),
        "joint_angles_rad": q.tolist(),
        "closure_residual": cell.closure_residual(q, x),
        "jacobian_condition_numbers": cell.jacobian_condition_numbers(q).tolist(),
        "M_c": M_c.tolist(),
        "C_c_at_rest": C_c.tolist(),
        "G_c_N_N_Nm": G_c.tolist(),
        "holding_torques_Nm": tau.tolist(),
        "holding_currents_A": [
            t / m.joint_torque_per_ampere for t, m in zip(tau, cell.motors or (), strict=False)
        ],
    }


def _print_cell_report(report: dict[str, object], cell_name: str = "default") -> None:
    np.set_printoptions(precision=5, suppress=True)
    print(f"Cooperative cell {cell_name!r} at object pose {report['object_pose_m_m_rad']}")
    print(f"  x_o   = {np.array(report['object_pose_m_m_rad'])}  [m, m, rad]")
    print(f"  q     = {np.array(report['joint_angles_rad'])}  [rad]")
    print(f"  loop-closure residual = {report['closure_residual']:.2e}")
    print(f"  cond(J_1), cond(J_2)  = {np.array(report['jacobian_condition_numbers'])}")
    print("  M_c [kg, kg m, kg m^2] =")
    print("   ", str(np.array(report["M_c"])).replace("\n", "\n    "))
    print(f"  G_c   = {np.array(report['G_c_N_N_Nm'])}  [N, N, N m]")
    print(f"  holding torques  = {np.array(report['holding_torques_Nm'])}  [N m]")
    print(f"  holding currents = {np.array(report['holding_currents_A'])}  [A]")


def _spatial_cell_report(pose: Sequence[float] | None, cell_name: str) -> dict[str, object]:
    """Object-space quantities of a spatial cell at ``pose`` (default: its nominal pose).

    Args:
        pose: ``(x, y, z, roll, pitch, yaw)`` [m, rad] of the object frame (URDF's rpy,
            ``R = Rz(yaw) Ry(pitch) Rx(roll)``, as in the cell files), or ``None``.
        cell_name: A shipped spatial cell name or a spatial cell file.
    """
    import pinocchio as pin

    from qbss_pin.model.spatial_cell_description import (
        load_spatial_cell_description,
        placement_from_xyz_rpy,
    )

    description = load_spatial_cell_description(cell_name)
    cell = description.build()
    if pose is None:
        placement = description.nominal_pose
    else:
        placement = placement_from_xyz_rpy(pose[:3], pose[3:])
    rpy = pin.rpy.matrixToRpy(placement.rotation)
    q = cell.ik(placement)
    M_c, C_c, G_c, _ = cell.object_space_dynamics(placement, np.zeros(cell.n_task), q)
    tau = cell.holding_torques(placement, q)
    return {
        "object_pose_xyz_rpy_m_rad": [*placement.translation.tolist(), *rpy.tolist()],
        "joint_names": [name for arm in cell.arms for name in arm.joint_names],
        "joint_angles_rad": q.tolist(),
        "closure_residual": cell.closure_residual(q, placement),
        "jacobian_condition_numbers": [float(np.linalg.cond(J)) for J in cell.arm_jacobians(q)],
        "M_c": M_c.tolist(),
        "C_c_at_rest": C_c.tolist(),
        "G_c_N_Nm": G_c.tolist(),
        "holding_torques_Nm": tau.tolist(),
        "holding_currents_A": [
            t / m.joint_torque_per_ampere for t, m in zip(tau, cell.motors or (), strict=False)
        ],
    }


def _print_spatial_cell_report(report: dict[str, object], cell_name: str) -> None:
    np.set_printoptions(precision=5, suppress=True, linewidth=100)
    pose = np.array(report["object_pose_xyz_rpy_m_rad"])
    print(f"Spatial cell {cell_name!r} at object pose {pose.tolist()}")
    print(f"  p, rpy = {pose[:3]}, {pose[3:]}  [m, rad]")
    print(f"  q     = {np.array(report['joint_angles_rad'])}  [rad]")
    print(f"  loop-closure residual = {report['closure_residual']:.2e}  [m or rad]")
    print(f"  cond(J_1), cond(J_2)  = {np.array(report['jacobian_condition_numbers'])}")
    print("  M_c [kg, kg m, kg m^2] (v_x, v_y, v_z, w_x, w_y, w_z) =")
    print("   ", str(np.array(report["M_c"])).replace("\n", "\n    "))
    print(f"  G_c   = {np.array(report['G_c_N_Nm'])}  [N, N, N, N m, N m, N m]")
    print(f"  holding torques  = {np.array(report['holding_torques_Nm'])}  [N m]")
    print(f"  holding currents = {np.array(report['holding_currents_A'])}  [A]")


def _check_cell_name(name: str) -> None:
    """Refuse a cell that is neither a file nor a shipped planar or spatial cell, naming both."""
    from qbss_pin.errors import CellDescriptionError
    from qbss_pin.model.cell_description import shipped_cells
    from qbss_pin.model.spatial_cell_description import shipped_spatial_cells

    planar, spatial = ["default", *shipped_cells()], shipped_spatial_cells()
    if not Path(name).is_file() and name not in (*planar, *spatial):
        raise CellDescriptionError(
            f"unknown cell {name!r}: not a file, and not one of the shipped planar cells "
            f"({', '.join(dict.fromkeys(planar))}) or spatial cells ({', '.join(spatial)})"
        )


def _cmd_cell(args: argparse.Namespace) -> int:
    from qbss_pin.errors import ParameterError
    from qbss_pin.studies.scenario import cell_kind

    _check_cell_name(args.cell)
    spatial = cell_kind(args.cell) == "spatial"
    n, layout = (6, "X Y Z ROLL PITCH YAW [m, rad]") if spatial else (3, "X Y PHI [m, m, rad]")
    if args.pose is not None and len(args.pose) != n:
        kind = "spatial" if spatial else "planar"
        raise ParameterError(
            f"--pose takes {n} numbers on the {kind} cell {args.cell!r}: {layout}; got "
            f"{len(args.pose)} ({' '.join(f'{v:g}' for v in args.pose)})"
        )
    if spatial:
        report = _spatial_cell_report(args.pose, args.cell)
        _print_spatial_cell_report(report, args.cell)
    else:
        report = _cell_report(PAPER_INITIAL_POSE if args.pose is None else args.pose, args.cell)
        _print_cell_report(report, args.cell)
    if args.out:
        path = write_text_atomic(Path(args.out), json.dumps(report, indent=2) + "\n")
        print(f"wrote {path}")
    return 0


def _cmd_warmup(args: argparse.Namespace) -> int:
    from qbss_pin.studies.warmup import warm_up
    from qbss_pin.utils.kernel_cache import is_warm

    if not is_warm():
        print("compiling and caching the numerical kernels (once; about 40 s on 2 cores) ...")
    report = warm_up(announce=False)
    print(report.summary())
    if report.missing:
        print(f"warning: kernels the warm-up did not reach: {', '.join(report.missing)}")
    return 0


def _cmd_basis(args: argparse.Namespace) -> int:
    from qbss_pin.approximation.basis_plot import plot_basis

    path = plot_basis(args.output, N=args.N, p=args.p, qs=args.q)
    print(f"wrote {path}")
    return 0


def _cmd_demo(args: argparse.Namespace) -> int:
    from qbss_pin.approximation.basis_plot import plot_basis

    out = Path(args.out)
    report = _cell_report(PAPER_INITIAL_POSE)
    _print_cell_report(report)
    path = write_text_atomic(out / "cell_dynamics.json", json.dumps(report, indent=2) + "\n")
    print(f"wrote {path}")
    print(f"wrote {plot_basis(out / 'qbss_basis.png')}")
    return 0


def _cmd_run(args: argparse.Namespace) -> int:
    from qbss_pin.studies.builders import CONTROLLER_SETS
    from qbss_pin.studies.outputs import check_outputs
    from qbss_pin.studies.scenario import load_scenario
    from qbss_pin.studies.study import run_study

    outputs = list(check_outputs(args.outputs))
    for flag, name in ((args.no_figures, "figures"), (args.no_html, "html")):
        if flag and name in outputs:
            outputs.remove(name)
    scenario = load_scenario(args.scenario, args.set)
    controllers = CONTROLLER_SETS[args.controller]
    out = Path(args.out) if args.out else Path("out") / scenario.name
    outcome = run_study(
        scenario, controllers, out, force=args.force, progress=args.progress, outputs=outputs
    )
    files = {"report": "report.md", "metrics": "metrics.json", "figures": "figures/",
             "html": "run.html", "results": "<controller>/"}  # fmt: skip
    written = ", ".join(files[name] for name in files if name in outputs)
    print(f"wrote {outcome.out}/ ({written or 'scenario.toml only'})")
    if outcome.diverged:
        print(f"diverged: {', '.join(outcome.diverged)} (see {outcome.out / 'report.md'})")
        return 3
    return 0


def _cmd_list(args: argparse.Namespace) -> int:
    from qbss_pin.control.trajectories import TRAJECTORIES
    from qbss_pin.studies.scenario import load_scenario, shipped_scenarios

    print("scenarios (qbss-pin show NAME prints one):")
    from qbss_pin.studies.scenario import ScenarioError

    for name in shipped_scenarios():
        try:
            description = load_scenario(name).description
        except ScenarioError as exc:  # listed all the same, with why it does not load here
            description = f"(does not load with this installation: {exc})"
        print(f"  {name:22s} {description}")
    from qbss_pin.model.cell_description import load_cell_description, shipped_cells

    print("cells (scenario key cell = NAME, or a cell .toml path):")
    for name in shipped_cells():
        print(f"  {name:22s} {load_cell_description(name).description}")
    from qbss_pin.model.spatial_cell_description import (
        load_spatial_cell_description,
        shipped_spatial_cells,
    )

    print("spatial cells (SE(3), full arms; scenario key cell = NAME):")
    for name in shipped_spatial_cells():
        print(f"  {name:22s} {load_spatial_cell_description(name).description}")
    print("trajectories:")
    for name, cls in TRAJECTORIES.items():
        print(f"  {name:22s} {(cls.__doc__ or '').strip().splitlines()[0]}")
    from qbss_pin.control.spatial_trajectories import ConstantPlacement, SpatialLemniscate

    for name, cls in (("spatial-lemniscate", SpatialLemniscate),
                      ("constant-placement", ConstantPlacement)):  # fmt: skip
        summary = (cls.__doc__ or "").strip().splitlines()[0]
        print(f"  {name:22s} (spatial cells) {summary}")
    from qbss_pin.approximation.approximators import APPROXIMATORS

    print("approximators ([approximator] name = ...):")
    for name, cls in APPROXIMATORS.items():
        summary = (cls.__doc__ or "").strip().splitlines()[0] if cls.__doc__ else ""
        print(f"  {name:22s} {summary}")
    from qbss_pin.sweeps.spec import load_sweep, shipped_sweeps

    print("sweeps (qbss-pin sweep NAME; --show prints one):")
    for name in shipped_sweeps():
        print(f"  {name:22s} {load_sweep(name).description}")
    print("controllers (--controller):")
    print("  full                   Section 3: control (11), adaptation (19)")
    print("  observer               Section 4: observer (37), control (36), adaptation (68)-(69)")
    print("  full-filtered          Section 4 controller with the velocity measured")
    print("  both                   the paper's pair: full + observer")
    print("  all                    full + observer + full-filtered")
    return 0


def _cmd_show(args: argparse.Namespace) -> int:
    from qbss_pin.studies.scenario import scenario_path

    print(scenario_path(args.scenario).read_text(), end="")
    return 0


def _cmd_plot(args: argparse.Namespace) -> int:
    from qbss_pin.studies.figures import plot_study

    target = Path(args.result)
    results = _load_results(target)
    folder = target if target.is_dir() else target.parent
    out = Path(args.out) if args.out else folder / "figures"
    for path in plot_study(results, out, formats=tuple(args.format)):
        print(f"wrote {path}")
    return 0


def _load_results(target: Path) -> dict:
    """``{controller: SimulationResult}`` of a study folder or of one result.npz."""
    from qbss_pin.simulation.result import SimulationResult

    if target.is_dir():
        files = sorted(target.glob("*/result.npz"))
        if not files:
            raise QbssPinError(f"{target} holds no <controller>/result.npz files")
        return {f.parent.name: SimulationResult.load(f) for f in files}
    result = SimulationResult.load(target)
    return {result.metadata.get("controller", target.stem): result}


def _cmd_view(args: argparse.Namespace) -> int:
    from qbss_pin.viewer.cell_viewer import open_viewer

    results = _load_results(Path(args.result))
    with open_viewer(forces=args.forces, host=args.host) as viewer:
        for name, result in results.items():
            viewer.add_run(name, result)
        print(f"open {viewer.url} in a browser; Ctrl-C stops", flush=True)
        try:
            if args.wait > 0:
                time.sleep(args.wait)  # time to open the page before playback starts
            viewer.play(speed=args.speed)
            if args.hold:
                print("playback done; Ctrl-C closes the viewer", flush=True)
                while True:
                    time.sleep(3600)
        except KeyboardInterrupt:
            print("stopped", file=sys.stderr)
    return 0


def _cmd_html(args: argparse.Namespace) -> int:
    from qbss_pin.viewer.html import write_html

    target = Path(args.result)
    results = _load_results(target)
    out = Path(args.output) if args.output else (target if target.is_dir() else target.parent)
    if out.is_dir() or not out.suffix:
        out = out / "run.html"
    path = write_html(results, out, fps=args.fps, forces=args.forces)
    print(f"wrote {path} ({path.stat().st_size / 1e6:.1f} MB)")
    return 0


def build_parser() -> argparse.ArgumentParser:
    """The argument parser of ``qbss-pin`` (all sub-commands)."""
    parser = argparse.ArgumentParser(
        prog="qbss-pin",
        description="Cooperative planar manipulators with q-BSS adaptive control (Pinocchio).",
    )
    sub = parser.add_subparsers(dest="command", required=True)

    run = sub.add_parser(
        "run",
        help="run a scenario (the paper study by default) and write results, figures, report",
        description="Run the paper's Section 5 study, or any scenario, for one or more "
        "controllers. Exit status: 0 success, 2 bad input, 3 a run diverged.",
    )
    run.add_argument(
        "scenario", nargs="?", default="paper", help="shipped scenario name or path to a .toml"
    )
    run.add_argument(
        "--controller",
        default="all",
        choices=["full", "observer", "full-filtered", "both", "all"],
        help="which controller(s): both = full + observer (the paper's pair); all = the three",
    )
    run.add_argument("--out", help="output folder (default: out/<scenario name>)")
    run.add_argument(
        "--set",
        action="append",
        default=[],
        metavar="KEY=VALUE",
        help="override a scenario field, e.g. --set gains.k_v=20 (repeatable; KEY=none unsets a "
        "numeric key)",
    )
    run.add_argument("--force", action="store_true", help="replace an existing output folder")
    run.add_argument(
        "--outputs",
        default="all",
        metavar="LIST",
        help="what to write besides scenario.toml, comma-separated from results, metrics, "
        "figures, report, html (default: all; 'none' for scenario.toml only); qbss-pin plot "
        "and qbss-pin html make figures and HTML later from the results",
    )
    run.add_argument("--no-figures", action="store_true", help="leave out the figures")
    run.add_argument("--no-html", action="store_true", help="leave out run.html")
    run.add_argument(
        "--progress",
        action=argparse.BooleanOptionalAction,
        default=None,
        help="progress bar (default: only on a terminal)",
    )
    run.set_defaults(func=_cmd_run)

    warmup = sub.add_parser(
        "warmup",
        help="compile and cache every numerical kernel now (once per install)",
        description="Compile the package's Numba kernels and keep them in Numba's cache, so "
        "that later runs start at once. make install does it; a first run on a cold cache "
        "does it too, after saying so.",
    )
    warmup.set_defaults(func=_cmd_warmup)

    lst = sub.add_parser("list", help="list shipped scenarios, trajectories, approximators")
    lst.set_defaults(func=_cmd_list)

    show = sub.add_parser("show", help="print a shipped scenario's TOML (to copy and edit)")
    show.add_argument("scenario", help="shipped scenario name")
    show.set_defaults(func=_cmd_show)

    plot = sub.add_parser("plot", help="regenerate figures from saved results")
    plot.add_argument("result", help="a study folder or one result.npz")
    plot.add_argument("--out", help="figure folder (default: <study>/figures)")
    plot.add_argument(
        "--format", nargs="+", default=["png"], choices=["png", "svg", "pdf"], help="formats"
    )
    plot.set_defaults(func=_cmd_plot)

    forces = {"choices": ["grasp", "internal"], "default": None, "help": "force arrows"}
    view = sub.add_parser("view", help="watch saved results live in a Meshcat viewer")
    view.add_argument("result", help="a study folder or one result.npz")
    view.add_argument("--speed", type=float, default=1.0, help="playback speed (1 = real time)")
    view.add_argument("--forces", **forces)
    view.add_argument(
        "--wait", type=float, default=3.0, help="seconds before playback starts (default 3)"
    )
    view.add_argument(
        "--hold",
        action=argparse.BooleanOptionalAction,
        default=True,
        help="keep the viewer open after playback until Ctrl-C (default: yes)",
    )
    view.add_argument(
        "--host",
        default="127.0.0.1",
        metavar="ADDRESS",
        help="where the viewer's web page listens (default 127.0.0.1: this machine only; "
        "0.0.0.0: every interface, reachable from the network, with a warning)",
    )
    view.set_defaults(func=_cmd_view)

    html = sub.add_parser("html", help="write a self-contained HTML animation of saved results")
    html.add_argument("result", help="a study folder or one result.npz")
    html.add_argument("-o", "--output", help="HTML file (default: <study>/run.html)")
    html.add_argument("--fps", type=float, default=30.0, help="frame rate [Hz] (default 30)")
    html.add_argument("--forces", **forces)
    html.set_defaults(func=_cmd_html)

    demo = sub.add_parser(
        "demo", help="build the default cell, print its dynamics, plot the q-BSS basis"
    )
    demo.add_argument("--out", default="out", help="output folder (default: out)")
    demo.set_defaults(func=_cmd_demo)

    cell = sub.add_parser(
        "cell", help="print a cell's object-space dynamics at a pose (default cell)"
    )
    cell.add_argument(
        "--pose",
        nargs="+",
        type=float,
        default=None,
        metavar="V",
        help="object pose: X Y PHI [m m rad] on a planar cell (default: the paper study's "
        "initial pose), X Y Z ROLL PITCH YAW [m, rad] on a spatial cell (default: its "
        "nominal pose)",
    )
    cell.add_argument("--out", help="also write the numbers to this JSON file")
    cell.add_argument(
        "--cell",
        default="default",
        help="shipped cell name or cell .toml path, planar or spatial (default: default)",
    )
    cell.set_defaults(func=_cmd_cell)

    basis = sub.add_parser("basis", help="plot the q-BSS basis functions and their derivatives")
    basis.add_argument("-o", "--output", default="out/qbss_basis.png", help="image file")
    basis.add_argument("--N", type=int, default=10, help="N (default 10)")
    basis.add_argument("--p", type=int, default=0, help="p (default 0)")
    basis.add_argument(
        "--q", type=float, nargs="+", default=[0.9, 1.0], help="q values (default 0.9 1)"
    )
    basis.set_defaults(func=_cmd_basis)
    from qbss_pin.cli.compare import register_cli as register_comparison
    from qbss_pin.cli.robots import register_cli as register_robots
    from qbss_pin.cli.serve import register_cli as register_serve
    from qbss_pin.cli.stability import register_cli as register_stability
    from qbss_pin.cli.sweep import register_cli as register_sweep

    register_comparison(sub)
    register_robots(sub)
    register_serve(sub)
    register_stability(sub)
    register_sweep(sub)
    return parser


@functools.cache
def command_parser() -> argparse.ArgumentParser:
    """The parser :func:`main` reads arguments with, built once per process.

    Building it costs about 10 ms (every sub-command's options and help); a served command
    finds it built by the server's warm-up. Parsing leaves a parser as it was.
    """
    return build_parser()


def main(argv: Sequence[str] | None = None) -> int:
    """Run ``qbss-pin`` with ``argv`` (default: the process arguments); return the status."""
    args = command_parser().parse_args(argv)

    def show(message, category, filename, lineno, file=None, line=None) -> None:
        print(f"qbss-pin: warning: {message}", file=sys.stderr, flush=True)

    try:
        with warnings.catch_warnings(), interrupts_restored():
            warnings.showwarning = show
            return int(args.func(args))
    except QbssPinError as exc:
        print(f"qbss-pin: error: {exc}", file=sys.stderr)
        return 2
    except BrokenPipeError:  # the reader left (qbss-pin list | head): nothing more to say
        import os

        os.dup2(os.open(os.devnull, os.O_WRONLY), sys.stdout.fileno())
        return 0


if __name__ == "__main__":
    sys.exit(main())
