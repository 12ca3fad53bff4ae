"""Run the paper's Section 5 study (or any scenario) for one or more controllers.

``run_study(scenario, ["full", "observer"], out)`` builds the cell, the plant and each
controller from the scenario, simulates them, and writes to ``out``::

    out/<controller>/result.npz (+ result.json)   one per controller run
    out/metrics.json                              run_metrics of every run
    out/figures/*.png                             the paper's Figs. 1-7 and more
    out/report.md                                 scenario, comparison table, figures
    out/run.html                                  Meshcat playback of every run (offline)
    out/scenario.toml                             the effective scenario

Everything is written into a temporary folder beside ``out`` and moved into place at the
end, so an interrupted study leaves an earlier ``out`` intact. An existing, non-empty ``out``
is replaced only with ``force=True``.
"""

from __future__ import annotations

import json
import os
import shutil
import tempfile
import time
import warnings
from collections.abc import Callable, Sequence
from dataclasses import dataclass
from pathlib import Path

import numpy as np

from qbss_pin.approximation.approximators import approximator_from_settings
from qbss_pin.approximation.regressor import Regressor
from qbss_pin.control.adaptive_controller import AdaptiveTaskSpaceController
from qbss_pin.control.controller import Controller
from qbss_pin.control.filtered_controller import FilteredErrorController
from qbss_pin.control.full_state_controller import FullStateController
from qbss_pin.control.gains import ControlGains
from qbss_pin.control.observer_controller import ObserverController
from qbss_pin.control.trajectories import Trajectory, trajectory_by_name
from qbss_pin.errors import QbssPinError, SimulationError, UnreachablePoseError, WorkspaceError
from qbss_pin.model.cooperative_cell import CooperativeCell
from qbss_pin.plant.cooperative_plant import CooperativePlant, SensorNoise
from qbss_pin.plant.disturbance import PaperDisturbance
from qbss_pin.simulation.engine import SimulationOptions, simulate
from qbss_pin.simulation.result import SimulationResult
from qbss_pin.studies.scenario import CONTROLLERS, Scenario, ScenarioError, scenario_to_toml
from qbss_pin.utils.atomic_io import write_text_atomic

#: Controller choices of ``qbss-pin run --controller``.
CONTROLLER_SETS: dict[str, tuple[str, ...]] = {
    "full": ("full",),
    "observer": ("observer",),
    "full-filtered": ("full-filtered",),
    "both": ("full", "observer"),
    "all": ("full", "observer", "full-filtered"),
}

_CLASSES: dict[str, type[AdaptiveTaskSpaceController]] = {
    "full": FullStateController,
    "observer": ObserverController,
    "full-filtered": FilteredErrorController,
}


class OutputExistsError(QbssPinError):
    """The output folder exists and is not empty (pass ``force=True`` / ``--force``)."""


@dataclass
class StudyOutcome:
    """What :func:`run_study` produced.

    Attributes:
        results: Simulation result of each controller run (partial for a diverged run).
        metrics: ``run_metrics`` of each run.
        out: The output folder.
        diverged: Names of the runs that stopped early.
    """

    results: dict[str, SimulationResult]
    metrics: dict[str, dict]
    out: Path
    diverged: list[str]


class NearSingularPathWarning(UserWarning):
    """The desired path passes close to a singular arm configuration."""


#: Sampling step of the workspace check along the desired path [s].
WORKSPACE_CHECK_STEP = 0.01
#: Jacobian condition number above which the workspace check warns.
CONDITION_WARNING = 1e3


def build_cell(scenario: Scenario) -> CooperativeCell:
    """The cooperative cell of the scenario (``scenario.cell``: a shipped name or a file).

    Raises:
        CellDescriptionError: The cell file is invalid.
        ModelError: A URDF of the cell is not a planar 3R arm.
    """
    from qbss_pin.model.cell_description import load_cell

    if scenario.cell == "default":
        return CooperativeCell.default()
    return load_cell(scenario.cell)


@dataclass(frozen=True)
class WorkspaceCheck:
    """Result of :func:`check_workspace`.

    Attributes:
        samples: Number of path samples checked.
        max_condition_number: Largest arm-Jacobian condition number along the path.
        worst_time: Time of that largest condition number [s].
        worst_arm: Arm (1 or 2) with that largest condition number.
    """

    samples: int
    max_condition_number: float
    worst_time: float
    worst_arm: int


def check_workspace(
    scenario: Scenario,
    cell: CooperativeCell | None = None,
    step: float = WORKSPACE_CHECK_STEP,
    condition_warning: float = CONDITION_WARNING,
) -> WorkspaceCheck:
    """Check, before a run, that both arms reach the initial pose and the whole desired path.

    The initial pose ``x_d(0) + initial_offset`` and the desired pose every ``step`` seconds
    over ``[0, horizon]`` are solved with the closed-chain IK; a
    :class:`NearSingularPathWarning` is issued if an arm Jacobian's condition number exceeds
    ``condition_warning`` at a sample.

    Args:
        scenario: The study settings (trajectory, offset, horizon, cell).
        cell: The cell (built from the scenario if omitted).
        step: Sampling step along the path [s].
        condition_warning: Condition number above which to warn.

    Raises:
        UnreachablePoseError: The initial object pose is out of reach (names the arm and the
            shortfall [m]).
        WorkspaceError: The desired path leaves a workspace; names the first unreachable
            sampled time [s], the arm and the shortfall [m].
    """
    cell = cell if cell is not None else build_cell(scenario)
    trajectory = build_trajectory(scenario)
    offset = np.array(scenario.trajectory.initial_offset)
    x0 = trajectory.evaluate(0.0)[0] + offset
    try:
        cell.ik(x0)
    except UnreachablePoseError as exc:
        raise UnreachablePoseError(
            f"initial object pose ({x0[0]:.4g}, {x0[1]:.4g}, {x0[2]:.4g}) = x_d(0) + "
            f"trajectory.initial_offset is unreachable for arm {exc.arm} by "
            f"{exc.shortfall:.3g} m; move the arm's base, change the offset or the cell "
            f"({exc})",
            arm=exc.arm,
            shortfall=exc.shortfall,
        ) from exc
    horizon = scenario.simulation.horizon
    times = np.arange(0.0, horizon + 0.5 * step, step)
    worst = (0.0, 0.0, 1)
    for t in times:
        x_d = trajectory.evaluate(float(t))[0]
        try:
            q = cell.ik(x_d)
        except UnreachablePoseError as exc:
            raise WorkspaceError(
                f"the desired path ({scenario.trajectory.name}) leaves the workspace of arm "
                f"{exc.arm} first at t = {t:.3f} s (x_d = ({x_d[0]:.4g}, {x_d[1]:.4g}, "
                f"{x_d[2]:.4g})), out of reach by {exc.shortfall:.3g} m; the cell "
                f"{scenario.cell!r} does not cover the path ({exc})",
                arm=exc.arm,
                shortfall=exc.shortfall,
                time=float(t),
            ) from exc
        kappa = cell.jacobian_condition_numbers(q)
        k = int(np.argmax(kappa))
        if kappa[k] > worst[0]:
            worst = (float(kappa[k]), float(t), k + 1)
    if worst[0] > condition_warning:
        warnings.warn(
            f"the desired path brings arm {worst[2]} close to a singular configuration: "
            f"Jacobian condition number {worst[0]:.3g} at t = {worst[1]:.3f} s (warning "
            f"above {condition_warning:g}); expect large joint rates and voltages",
            NearSingularPathWarning,
            stacklevel=2,
        )
    return WorkspaceCheck(len(times), worst[0], worst[1], worst[2])


def build_trajectory(scenario: Scenario) -> Trajectory:
    """The desired trajectory of the scenario."""
    return trajectory_by_name(scenario.trajectory.name)


def build_plant(scenario: Scenario, cell: CooperativeCell) -> CooperativePlant:
    """The electrically driven plant: disturbance (84) scaled, voltage limit, sensor noise."""
    n = scenario.plant.noise
    return CooperativePlant(
        cell,
        disturbance=PaperDisturbance(scenario.plant.disturbance_scale),
        voltage_limit=scenario.plant.voltage_limit,
        sensor_noise=SensorNoise(n.joint_angle_std, n.twist_std, n.force_std, n.rate, n.seed),
    )


def build_regressor(scenario: Scenario) -> Regressor:
    """The regressor ``Z_sigma`` (three stacked bases) of the scenario's approximator."""
    a = scenario.approximator
    basis = approximator_from_settings(a)
    return Regressor(
        basis,
        basis_input=a.basis_input,
        horizon=scenario.simulation.horizon,
        phase_period=a.phase_period,
        error_scale=a.error_scale,
    )


def build_controller(
    name: str, scenario: Scenario, cell: CooperativeCell, adaptation_sign: int = 1
) -> AdaptiveTaskSpaceController:
    """Controller ``name`` (``full``, ``observer`` or ``full-filtered``) of the scenario."""
    if name not in _CLASSES:
        raise ScenarioError(f"unknown controller {name!r}; valid: {', '.join(CONTROLLERS)}")
    g = scenario.gains
    gains = ControlGains(l_v=g.l_v, gamma=g.gamma, k_v=g.k_v, mu=g.mu, k_internal=g.k_internal)
    ad = scenario.adaptation
    gain = 1.0 / ad.learning_rate.for_controller(name) if ad.enabled else 0.0
    kwargs = {"Q": ad.Q} if name == "full" else {}
    return _CLASSES[name](
        cell,
        build_trajectory(scenario),
        build_regressor(scenario),
        gains=gains,
        adaptation_gain=gain,
        kappa=ad.kappa,
        F_Id=np.array(g.F_Id),
        adaptation_sign=adaptation_sign,
        **kwargs,
    )


def simulation_options(scenario: Scenario, progress: bool | None = None) -> SimulationOptions:
    """The engine options of the scenario."""
    s = scenario.simulation
    return SimulationOptions(
        t_final=s.horizon,
        mode=s.mode,
        rate=s.rate,
        method=s.method,
        rtol=s.rtol,
        atol=s.atol,
        max_step=s.max_step,
        substep=s.substep,
        output_rate=s.output_rate,
        progress=progress,
    )


def initial_plant_state(scenario: Scenario, plant: CooperativePlant) -> np.ndarray:
    """At rest at ``x_d(0) + initial_offset``, holding currents, zero internal force."""
    x_d0 = build_trajectory(scenario).evaluate(0.0)[0]
    return plant.initial_state(x_d0 + np.array(scenario.trajectory.initial_offset))


def run_controller(
    scenario: Scenario,
    name: str,
    progress: bool | None = None,
    controller: Controller | None = None,
    check: bool = True,
    plant_cell: CooperativeCell | None = None,
) -> SimulationResult:
    """Simulate one controller on the scenario; a diverged run returns its partial result.

    Args:
        scenario: The study settings.
        name: ``full``, ``observer`` or ``full-filtered`` (ignored if ``controller`` given).
        progress: Progress bar (``None``: on a terminal only).
        controller: Use this controller instead of building ``name`` (e.g. a flipped sign).
        check: Run :func:`check_workspace` first (raises before any simulation).
        plant_cell: The true cell of the plant, when it differs from the scenario's cell
            (a perturbed copy, see :mod:`qbss_pin.sweeps.cell_variation`); the controller keeps
            the scenario's cell as its model.
    """
    cell = build_cell(scenario)
    true_cell = cell if plant_cell is None else plant_cell
    if check:
        check_workspace(scenario, true_cell)
    plant = build_plant(scenario, true_cell)
    ctrl = controller or build_controller(name, scenario, cell)
    y0 = initial_plant_state(scenario, plant)
    meta = {
        "scenario": scenario_to_toml(scenario),
        "scenario_name": scenario.name,
        "F_Id": list(scenario.gains.F_Id),
    }
    try:
        return simulate(plant, ctrl, y0, simulation_options(scenario, progress), metadata=meta)
    except SimulationError as exc:
        if exc.result is None:  # pragma: no cover - simulate always attaches it
            raise
        return exc.result


def run_study(
    scenario: Scenario,
    controllers: Sequence[str],
    out: str | Path,
    force: bool = False,
    progress: bool | None = None,
    log: Callable[[str], None] = print,
) -> StudyOutcome:
    """Run ``controllers`` on ``scenario`` and write results, metrics, figures and report.

    Raises:
        OutputExistsError: ``out`` exists, is not empty, and ``force`` is false.
        CellDescriptionError, ModelError: The scenario's cell is invalid.
        UnreachablePoseError, WorkspaceError: The initial pose or the desired path is out
            of reach (checked before any simulation, see :func:`check_workspace`).
    """
    from qbss_pin.studies.figures import plot_study
    from qbss_pin.studies.metrics import run_metrics
    from qbss_pin.studies.report import write_report
    from qbss_pin.viewer.cell_viewer import write_html

    out = Path(out)
    if out.exists() and (not out.is_dir() or any(out.iterdir())) and not force:
        raise OutputExistsError(
            f"output folder {out} exists and is not empty; choose another --out or pass "
            "--force to replace it"
        )
    for name in controllers:
        if name not in _CLASSES:
            raise ScenarioError(f"unknown controller {name!r}; valid: {', '.join(CONTROLLERS)}")
    check_workspace(scenario, build_cell(scenario))  # before any simulation or output
    out.parent.mkdir(parents=True, exist_ok=True)
    staging = Path(tempfile.mkdtemp(prefix=f".{out.name}.", dir=out.parent))
    try:
        results: dict[str, SimulationResult] = {}
        metrics: dict[str, dict] = {}
        for name in controllers:
            mode = scenario.simulation.mode
            rate = f" at {scenario.simulation.rate:g} Hz" if mode == "sampled" else ""
            log(f"running {name} ({scenario.simulation.horizon:g} s, {mode}{rate}) ...")
            start = time.perf_counter()
            result = run_controller(scenario, name, progress, check=False)  # checked above
            results[name] = result
            metrics[name] = run_metrics(result)
            result.save(staging / name / "result.npz")
            m = metrics[name]
            if m["diverged"]:
                log(f"  DIVERGED: {result.failure['message']}")
            else:
                log(
                    f"  done in {time.perf_counter() - start:.1f} s: RMS position error over the "
                    f"last half {_format(m['rms_position_error_last_half_m'], 1e3, 'mm')}, "
                    f"peak voltage after 1 s {_format(m['peak_voltage_after_1s_V'], 1.0, 'V')}"
                )
        write_text_atomic(staging / "metrics.json", json.dumps(metrics, indent=2) + "\n")
        text = scenario_to_toml(scenario)
        write_text_atomic(staging / "scenario.toml", text)
        figures = plot_study(results, staging / "figures")
        write_html(results, staging / "run.html")  # Meshcat playback of every run, offline
        write_report(results, metrics, staging, text, figures)
        _replace_folder(staging, out)
    except BaseException:
        shutil.rmtree(staging, ignore_errors=True)
        raise
    diverged = [n for n, m in metrics.items() if m["diverged"]]
    reloaded = {n: SimulationResult.load(out / n / "result.npz") for n in results}
    return StudyOutcome(reloaded, metrics, out, diverged)


def _format(value: float | None, scale: float, unit: str) -> str:
    """``value * scale`` with its unit, or ``n/a`` (e.g. no sample after 1 s)."""
    return "n/a" if value is None else f"{value * scale:.2f} {unit}"


def _replace_folder(staging: Path, out: Path) -> None:
    """Move ``staging`` onto ``out``; the old ``out`` is removed only after the move."""
    if out.exists():
        old = out.with_name(f".{out.name}.old-{os.getpid()}")
        os.replace(out, old)
        os.replace(staging, out)
        shutil.rmtree(old, ignore_errors=True)
    else:
        os.replace(staging, out)
