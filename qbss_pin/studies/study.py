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

import functools
import json
import os
import shutil
import tempfile
import time
from collections.abc import Callable, Collection, Iterator, Mapping, Sequence
from dataclasses import dataclass
from pathlib import Path

import numpy as np

from qbss_pin.control.controller import Controller
from qbss_pin.errors import QbssPinError, SimulationError
from qbss_pin.model.cooperative_cell import CooperativeCell
from qbss_pin.model.spatial_cell import SpatialCell
from qbss_pin.simulation.engine import simulate
from qbss_pin.simulation.progress import set_bar_slot
from qbss_pin.simulation.result import SimulationResult
from qbss_pin.studies.builders import (
    build_cell,
    build_controller,
    build_plant,
    build_trajectory,
    check_controller_kind,
    controller_names,
    initial_plant_state,
    offset_pose,
    simulation_options,
)
from qbss_pin.studies.outputs import STUDY_OUTPUTS
from qbss_pin.studies.scenario import CONTROLLERS, Scenario, ScenarioError, scenario_to_toml
from qbss_pin.studies.workspace_check import check_workspace
from qbss_pin.utils.arguments import checked_arguments
from qbss_pin.utils.atomic_io import write_text_atomic
from qbss_pin.utils.forking import fork_is_safe, run_forked, usable_cores
from qbss_pin.utils.interrupts import interrupts_restored


class OutputExistsError(QbssPinError):
    """The output folder exists and is not empty (pass ``force=True`` / ``--force``)."""


class SavedResults(Mapping[str, SimulationResult]):
    """The runs of a study folder by name, each read from its ``result.npz`` on first use.

    What :func:`run_study` returns as :attr:`StudyOutcome.results`: the runs as the folder
    holds them, as a later :func:`~qbss_pin.simulation.result.load_result` reads them, at
    no cost to a caller that does not look (``qbss-pin run``). A run is read once.

    Args:
        folder: The study folder (``<folder>/<name>/result.npz``).
        names: The runs, in study order.
    """

    def __init__(self, folder: Path, names: Sequence[str]) -> None:
        self._folder = Path(folder)
        self._names = list(names)
        self._loaded: dict[str, SimulationResult] = {}

    def __getitem__(self, name: str) -> SimulationResult:
        """The run ``name``, read from the folder the first time.

        Raises:
            KeyError: No such run in the study.
            ResultFileError: Its files are gone or unreadable.
        """
        if name not in self._loaded:
            if name not in self._names:
                raise KeyError(name)
            self._loaded[name] = SimulationResult.load(self._folder / name / "result.npz")
        return self._loaded[name]

    def __contains__(self, name: object) -> bool:
        """Whether the study has a run ``name`` (without reading it)."""
        return name in self._names

    def __iter__(self) -> Iterator[str]:
        """The run names, in study order."""
        return iter(self._names)

    def __len__(self) -> int:
        """The number of runs."""
        return len(self._names)

    def __repr__(self) -> str:
        """The folder and the run names."""
        return f"SavedResults({str(self._folder)!r}, {self._names!r})"


@dataclass
class StudyOutcome:
    """What :func:`run_study` produced.

    Attributes:
        results: Simulation result of each controller run (partial for a diverged run);
            from :func:`run_study`, a :class:`SavedResults` that reads each run from the
            folder on first use (in memory when the results were not written).
        metrics: ``run_metrics`` of each run.
        out: The output folder.
        diverged: Names of the runs that stopped early.

    Examples:
        >>> import pathlib
        >>> import qbss_pin as qp
        >>> result = qp.simulate_scenario("paper", "observer", horizon=0.05)
        >>> outcome = qp.StudyOutcome(  # what run_study returns, here assembled by hand
        ...     results={"observer": result}, metrics={"observer": qp.run_metrics(result)},
        ...     out=pathlib.Path("out/paper"), diverged=[])
        >>> for name, m in outcome.metrics.items():
        ...     print(name, m["status"], round(m["max_position_error_m"], 3))  # [m]
        observer completed 0.071
    """

    results: Mapping[str, SimulationResult]
    metrics: dict[str, dict]
    out: Path
    diverged: list[str]


@interrupts_restored()  # a Ctrl-C caught in a kernel's call stays a Ctrl-C
def run_controller(
    scenario: Scenario,
    name: str,
    progress: bool | None = None,
    controller: Controller | None = None,
    check: bool = True,
    plant_cell: CooperativeCell | SpatialCell | None = None,
    cell: CooperativeCell | SpatialCell | None = None,
) -> SimulationResult:
    """Simulate one controller on the scenario; a diverged run returns its partial result.

    Args:
        scenario: The study settings.
        name: ``full``, ``observer`` or ``full-filtered`` (ignored if ``controller`` given).
        progress: Progress bar (``None``: on a terminal only).
        controller: Use this controller instead of building ``name`` (e.g. a flipped sign,
            or one of your own). The object starts at rest at ``x_d(0) + initial_offset``
            of the controller's ``reference(0)`` when it has one, else of the scenario's path.
        check: Run :func:`check_workspace` first (raises before any simulation).
        plant_cell: The true cell of the plant, when it differs from the scenario's cell
            (a perturbed copy, see :mod:`qbss_pin.sweeps.cell_variation`); the controller keeps
            the scenario's cell as its model.
        cell: The scenario's cell, built already (by :func:`build_cell`); built here if
            omitted. A cell keeps nothing of a run: the results are the same.
    """
    cell = cell if cell is not None else build_cell(scenario)
    true_cell = cell if plant_cell is None else plant_cell
    if check:
        check_scenario_workspace(scenario, true_cell)
    plant = build_plant(scenario, true_cell)
    ctrl = controller or build_controller(name, scenario, cell)
    check_controller_kind(ctrl, scenario, cell)  # before its reference is read
    from qbss_pin.studies.warmup import ensure_warm

    ensure_warm()  # checked input, cold cache: one line, then every kernel compiled once
    reference = ctrl.reference(0.0)  # a controller's own path: the object starts near it
    if reference is None:
        y0 = initial_plant_state(scenario, plant)
    else:
        y0 = plant.initial_state(offset_pose(scenario, np.asarray(reference[0], dtype=float)))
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


def check_scenario_workspace(scenario: Scenario, cell: CooperativeCell | SpatialCell) -> None:
    """Before a run: both arms reach the initial pose and the desired path (either kind of cell).

    A planar cell: :func:`~qbss_pin.studies.workspace_check.check_workspace`. A spatial cell:
    the initial pose (``x_d(0)`` with the offset) by the closed-chain IK, then
    :func:`~qbss_pin.studies.spatial_workspace_check.check_spatial_path` every 0.05 s over the
    horizon, at most one period ``2 pi`` s of the path (the path repeats).

    Raises:
        UnreachablePoseError: The initial pose is out of reach.
        WorkspaceError: The path leaves a workspace (names the arm and the time [s]).
    """
    if not isinstance(cell, SpatialCell):
        check_workspace(scenario, cell)
        return
    import math

    from qbss_pin.errors import UnreachablePoseError
    from qbss_pin.model.spatial_arm import pose_placement
    from qbss_pin.studies.spatial_workspace_check import check_spatial_path

    path = build_trajectory(scenario)
    start = offset_pose(scenario, path.evaluate(0.0)[0])
    try:
        cell.ik(pose_placement(start))
    except UnreachablePoseError as exc:
        raise UnreachablePoseError(
            f"initial object pose x_d(0) + trajectory.initial_offset "
            f"{scenario.trajectory.initial_offset} is out of reach: {exc}",
            arm=exc.arm,
            shortfall=exc.shortfall,
        ) from exc
    horizon = min(scenario.simulation.horizon, 2.0 * math.pi)
    check_spatial_path(cell, path, horizon, step=min(0.05, horizon))


@checked_arguments
def simulate_scenario(
    scenario: Scenario | str,
    controller: str | Controller = "observer",
    horizon: float | None = None,
    progress: bool | None = None,
    check: bool = True,
) -> SimulationResult:
    """Simulate one controller on a scenario: the quickest way from a scenario to a result.

    Builds the cell, the plant (disturbance (84), voltage limit, sensor noise), the
    trajectory and the controller from the scenario, checks that both arms reach the path,
    and runs the engine in the scenario's mode (continuous or sampled).

    Args:
        scenario: A :class:`~qbss_pin.studies.scenario.Scenario`, or the name or path of a
            scenario file (:func:`~qbss_pin.studies.scenario.load_scenario`).
        controller: ``full``, ``observer``, ``full-filtered``, a name given to
            :func:`~qbss_pin.studies.builders.register_controller`, or a controller
            object of your own (a :class:`~qbss_pin.control.controller.Controller`).
        horizon: Simulated time [s] instead of the scenario's; the regressor keeps the
            scenario's time scale, so a shorter run is the first part of the full one
            (:func:`~qbss_pin.studies.scenario.with_horizon`).
        progress: Progress bar on stderr (``None``: on a terminal, for runs over 2 s).
        check: Check first that the arms reach the initial pose and the path.

    Returns:
        The recorded run. A run that diverged is returned too, cut at the failure:
        ``result.completed`` is false and ``result.failure`` says what and when.

    Raises:
        ScenarioError: Unknown controller or bad scenario values.
        UnreachablePoseError, WorkspaceError: The path is out of reach (with ``check``).

    Examples:
        >>> import qbss_pin as qp
        >>> result = qp.simulate_scenario("paper", "observer", horizon=0.05)
        >>> result.completed, round(float(result.t[-1]), 3)
        (True, 0.05)
    """
    from qbss_pin.studies.scenario import load_scenario, with_horizon

    if isinstance(scenario, (str, Path)):
        scenario = load_scenario(scenario)
    if horizon is not None:
        scenario = with_horizon(scenario, horizon)
    if isinstance(controller, Controller):
        return run_controller(scenario, controller.name, progress, controller, check)
    if not isinstance(controller, str):
        raise ScenarioError(
            f"controller = {controller!r}: give a controller name ({', '.join(controller_names())})"
            " or a qbss_pin Controller"
        )
    return run_controller(scenario, controller, progress, check=check)


def _study_controllers(
    controllers: Sequence[str | Controller],
) -> list[tuple[str, Controller | None]]:
    """``(name, controller or None)`` of each entry of :func:`run_study`'s ``controllers``."""
    if isinstance(controllers, (str, Controller)):
        controllers = [controllers]
    entries: list[tuple[str, Controller | None]] = []
    for item in controllers:
        if isinstance(item, Controller):
            entries.append((item.name, item))
        elif isinstance(item, str) and item in controller_names():
            entries.append((item, None))
        else:
            raise ScenarioError(
                f"unknown controller {item!r}; valid: {', '.join(controller_names())}, or a "
                "qbss_pin Controller object"
            )
    names = [name for name, _ in entries]
    twice = sorted({n for n in names if names.count(n) > 1})
    if twice:
        raise ScenarioError(
            f"controllers {twice} appear twice in the study; give each run its own name "
            "(a controller object's .name)"
        )
    return entries


@checked_arguments
@interrupts_restored()
def run_study(
    scenario: Scenario | str,
    controllers: Sequence[str | Controller],
    out: str | Path,
    force: bool = False,
    progress: bool | None = None,
    log: Callable[[str], None] = print,
    horizon: float | None = None,
    outputs: Collection[str] | str = STUDY_OUTPUTS,
) -> StudyOutcome:
    """Run ``controllers`` on ``scenario`` and write results, metrics, figures and report.

    Args:
        scenario: The study settings, or the name or path of a scenario file.
        controllers: Controller names (``full``, ``observer``, ``full-filtered``, or
            registered with :func:`~qbss_pin.studies.builders.register_controller`) and
            controller objects of your own, in any mix; each run is named by its
            controller's name. Named controllers run side by side, one per core, where
            this process may fork (Linux, one thread); with a controller object among
            them, the runs go one after the other, here.
        out: Output folder (see the module docstring for what it holds).
        force: Replace an existing, non-empty ``out``.
        progress: Progress bars on stderr (``None``: on a terminal only).
        log: Where the one-line progress messages go (``print`` by default).
        horizon: Simulated time [s] instead of the scenario's (the regressor keeps the
            scenario's time scale: the first part of the full study).
        outputs: What to write besides ``scenario.toml``: names of
            :data:`~qbss_pin.studies.outputs.STUDY_OUTPUTS` (``results``, ``metrics``,
            ``figures``, ``report``, ``html``), or one comma-separated string; all by
            default. ``qbss-pin plot`` and ``qbss-pin html`` make figures and HTML later.

    Returns:
        The results (read from ``out`` on first use, :class:`SavedResults`), their
        metrics, ``out`` and the diverged runs.

    Raises:
        OutputExistsError: ``out`` exists, is not empty, and ``force`` is false.
        CellDescriptionError, ModelError: The scenario's cell is invalid.
        UnreachablePoseError, WorkspaceError: The initial pose or the desired path is out
            of reach (checked before any simulation, see :func:`check_workspace`).

    Examples:
        >>> import pathlib, tempfile
        >>> import qbss_pin as qp
        >>> out = pathlib.Path(tempfile.mkdtemp()) / "study"
        >>> outcome = qp.run_study("paper", ["observer"], out, horizon=0.05)  # doctest: +SKIP
        running observer (0.05 s, continuous) ...
          done in 0.3 s: RMS position error over the last half 57.19 mm, peak voltage after 1 s n/a
        >>> sorted(p.name for p in out.iterdir())  # doctest: +SKIP
        ['figures', 'metrics.json', 'observer', 'report.md', 'run.html', 'scenario.toml']
        >>> outcome.diverged, outcome.results["observer"].completed  # doctest: +SKIP
        ([], True)
    """
    from qbss_pin.studies.outputs import (
        check_outputs,
        draw_figures_and_html,
        save_task,
        start_drawing_helper,
    )
    from qbss_pin.studies.report import write_report
    from qbss_pin.studies.scenario import load_scenario, with_horizon

    wanted = check_outputs(outputs)
    if isinstance(scenario, (str, Path)):
        scenario = load_scenario(scenario)
    if horizon is not None:
        scenario = with_horizon(scenario, horizon)
    out = Path(out)
    if out.exists() and (not out.is_dir() or any(out.iterdir())) and not force:
        raise OutputExistsError(
            f"output folder {out} exists and is not empty; choose another --out or pass "
            "--force to replace it"
        )
    entries = _study_controllers(controllers)
    cell = build_cell(scenario)
    check_scenario_workspace(scenario, cell)  # before any simulation or output
    if isinstance(cell, SpatialCell):  # a planar controller says why, here, before any run
        for name, controller in entries:
            if controller is not None:
                check_controller_kind(controller, scenario, cell)
            elif name not in CONTROLLERS:
                build_controller(name, scenario, cell)
    out.parent.mkdir(parents=True, exist_ok=True)
    staging = Path(tempfile.mkdtemp(prefix=f".{out.name}.", dir=out.parent))
    draw = {"figures": "figures" in wanted, "html": "html" in wanted}
    helper = start_drawing_helper(**draw, runs=len(entries))  # Matplotlib, during the runs
    try:
        save_to = staging if "results" in wanted else None
        drawing = draw["figures"] or draw["html"]  # a batch of tasks the saving can join
        results, metrics, unsaved = _simulate_all(
            scenario, entries, progress, log, save_to, save_here=not drawing, cell=cell
        )
        if "metrics" in wanted:
            write_text_atomic(staging / "metrics.json", json.dumps(metrics, indent=2) + "\n")
        text = scenario_to_toml(scenario)
        write_text_atomic(staging / "scenario.toml", text)
        saving = [save_task(results[name], staging / name / "result.npz") for name in unsaved]
        figures = draw_figures_and_html(results, staging, helper=helper, first=saving, **draw)
        if "report" in wanted:
            write_report(results, metrics, staging, text, figures)
        _replace_folder(staging, out)
    except BaseException:
        shutil.rmtree(staging, ignore_errors=True)
        raise
    finally:
        if helper is not None:
            helper.close()
    diverged = [n for n, m in metrics.items() if m["diverged"]]
    if "results" in wanted:  # what the folder holds, as a later reader will see it
        return StudyOutcome(SavedResults(out, list(results)), metrics, out, diverged)
    return StudyOutcome(results, metrics, out, diverged)


def _simulate_all(
    scenario: Scenario,
    entries: Sequence[tuple[str, Controller | None]],
    progress: bool | None,
    log: Callable[[str], None],
    save_to: Path | None,
    save_here: bool = True,
    cell: CooperativeCell | SpatialCell | None = None,
) -> tuple[dict[str, SimulationResult], dict[str, dict], list[str]]:
    """Run every controller of a study; side by side, one per core, when this process may fork.

    Each run is the same computation wherever it happens (a forked child starts as a copy
    of this process), so the results do not depend on how many run at a time. Controller
    objects of your own run here, one after the other, as they always did: a run in a child
    would leave the object you passed as it was before the run.

    Args:
        scenario: The study settings.
        entries: ``(name, controller or None)`` of each run (see :func:`_study_controllers`).
        progress: Progress bars on stderr (``None``: on a terminal only), one line per run.
        log: Where the one-line messages go.
        save_to: Folder in which each run writes ``<name>/result.npz`` (``None``: not saved).
        save_here: Save the runs made in this process too; ``False`` leaves them to the
            caller (runs made side by side always save in their own process).
        cell: The scenario's cell, built already (each run builds it if omitted).

    Returns:
        ``(results, metrics, unsaved)``: results and metrics by run name, in the order of
        ``entries``, and the runs of ``save_to`` left to the caller to save.
    """
    from qbss_pin.studies.warmup import ensure_warm

    mode = scenario.simulation.mode
    rate = f" at {scenario.simulation.rate:g} Hz" if mode == "sampled" else ""
    what = f"({scenario.simulation.horizon:g} s, {mode}{rate})"
    workers = min(len(entries), usable_cores())
    names = [name for name, _ in entries]
    ensure_warm()  # a cold cache compiles here, once, not in every child
    by_name = all(controller is None for _, controller in entries)
    if workers > 1 and by_name and fork_is_safe():
        log(f"running {', '.join(names)} {what}, {workers} at a time ...")
        tasks = [
            functools.partial(_run_entry, scenario, name, controller, progress, save_to, k, cell)
            for k, (name, controller) in enumerate(entries)
        ]

        def report(k: int, outcome: tuple[SimulationResult, dict, float]) -> None:
            log(f"  {names[k]} {_summary(*outcome)}")

        outcomes = run_forked(tasks, workers, on_result=report)
        unsaved = []
    else:
        outcomes = []
        here_to = save_to if save_here else None
        for name, controller in entries:
            log(f"running {name} {what} ...")
            outcomes.append(_run_entry(scenario, name, controller, progress, here_to, None, cell))
            log(f"  {_summary(*outcomes[-1])}")
        unsaved = names if save_to is not None and not save_here else []
    results = {name: outcome[0] for name, outcome in zip(names, outcomes, strict=True)}
    metrics = {name: outcome[1] for name, outcome in zip(names, outcomes, strict=True)}
    return results, metrics, unsaved


def _run_entry(
    scenario: Scenario,
    name: str,
    controller: Controller | None,
    progress: bool | None,
    save_to: Path | None,
    bar_line: int | None = None,
    cell: CooperativeCell | SpatialCell | None = None,
) -> tuple[SimulationResult, dict, float]:
    """One run of a study: ``(result, run_metrics, wall time [s])``, its result saved.

    ``bar_line``: the line of its progress bar (runs side by side each have their own);
    ``cell``: the scenario's cell, built already.
    """
    from qbss_pin.studies.metrics import run_metrics

    if bar_line is not None:
        set_bar_slot(bar_line, name)
    start = time.perf_counter()
    result = run_controller(scenario, name, progress, controller, check=False, cell=cell)
    metrics = run_metrics(result)
    if save_to is not None:
        result.save(save_to / name / "result.npz")
    return result, metrics, time.perf_counter() - start


def _summary(result: SimulationResult, m: dict, seconds: float) -> str:
    """The one-line outcome of a run: its errors and voltage, or why it diverged."""
    if m["diverged"]:
        return f"DIVERGED: {result.failure['message']}"
    rotation = ""
    if "rms_rotation_error_last_half_rad" in m:  # a spatial run
        rotation = (
            f", rotation error {_format(m['rms_rotation_error_last_half_rad'], 180 / np.pi, 'deg')}"
        )
    return (
        f"done in {seconds:.1f} s: RMS position error over the last half "
        f"{_format(m['rms_position_error_last_half_m'], 1e3, 'mm')}{rotation}, "
        f"peak voltage after 1 s {_format(m['peak_voltage_after_1s_V'], 1.0, 'V')}"
    )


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
