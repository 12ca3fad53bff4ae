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
from collections.abc import Callable, Sequence
from dataclasses import dataclass
from pathlib import Path

from qbss_pin.control.controller import Controller
from qbss_pin.errors import QbssPinError, SimulationError
from qbss_pin.model.cooperative_cell import CooperativeCell
from qbss_pin.simulation.engine import simulate
from qbss_pin.simulation.result import SimulationResult
from qbss_pin.studies.builders import (
    _CLASSES,
    build_cell,
    build_controller,
    build_plant,
    initial_plant_state,
    simulation_options,
)
from qbss_pin.studies.scenario import CONTROLLERS, Scenario, ScenarioError, scenario_to_toml
from qbss_pin.studies.workspace_check import check_workspace
from qbss_pin.utils.atomic_io import write_text_atomic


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
    from qbss_pin.viewer.html import write_html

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
