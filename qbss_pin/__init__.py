"""qbss_pin: cooperative planar manipulators on Pinocchio, controlled with q-BSS adaptation.

The package implements, reproduces and extends Izadbakhsh, Deylami and Khorashadizadeh,
"Observer-based versus non-observer based adaptive control of electrically driven cooperative
manipulators using the q-analogue of the Bernstein-Schurer-Stancu operator as uncertainty
approximator". Two planar 3-DOF arms, loaded from URDF, hold one rigid object and are driven
by DC motors through their voltages.

The whole workflow is here, at the top level (``import qbss_pin as qp``):

- scenarios: :func:`load_scenario`, :func:`with_values`, :func:`with_horizon`;
- the pieces of a run: :class:`CooperativeCell`, :class:`CooperativePlant`, the trajectories
  (:class:`Lemniscate`, ...), the controllers (:class:`Controller` and the paper's three),
  the approximators (:class:`QBSSBasis`, :class:`Regressor`, ...), or all of them built from
  a scenario (:func:`build_cell`, :func:`build_plant`, :func:`build_controller`, ...);
- running: :func:`simulate` (any plant and controller), :func:`simulate_scenario` (one
  controller on a scenario), :func:`run_study` (results, metrics, figures, report, HTML);
- results: :class:`SimulationResult`, :func:`load_result`, :func:`run_metrics`,
  :func:`plot_study`;
- spatial cells (two full arms in SE(3), docs/spatial-cells.md): :class:`SpatialCell`
  (:class:`SpatialArm`, :class:`SpatialObject`, :func:`load_spatial_cell`), :class:`SpatialPlant`,
  the paper's three laws on six axes (:class:`SpatialFullStateController`, ...), the path
  :class:`SpatialLemniscate` and its check :func:`check_spatial_path`;
- Meshcat: :class:`CellViewer`, :func:`open_viewer`, :func:`write_html`;
- sweeps: :func:`load_sweep`, :func:`run_sweep`, :func:`read_sweep_table` (a DataFrame).

The layers below (``qbss_pin.model``, ``qbss_pin.control``, ``qbss_pin.simulation``, ...)
hold everything else; the names here are loaded on first use, so ``import qbss_pin`` is
quick and a command that needs only part of the package loads only that part.

Examples:
    >>> import qbss_pin as qp
    >>> scenario = qp.load_scenario("paper")
    >>> result = qp.simulate_scenario(scenario, "observer", horizon=0.05)
    >>> result.completed
    True
"""

from __future__ import annotations

import importlib

TYPE_CHECKING = False  # typing.TYPE_CHECKING, without importing typing (4 ms of each command)

#: The installed version (read from the package metadata on first access, like the names below).
__version__: str

#: Every public name and the module that defines it (loaded on first access).
_EXPORTS: dict[str, str] = {
    # scenarios
    "Scenario": "qbss_pin.studies.scenario",
    "ScenarioError": "qbss_pin.studies.scenario",
    "load_scenario": "qbss_pin.studies.scenario",
    "scenario_to_toml": "qbss_pin.studies.scenario",
    "shipped_scenarios": "qbss_pin.studies.scenario",
    "with_horizon": "qbss_pin.studies.scenario",
    "with_values": "qbss_pin.studies.scenario",
    # building a run from a scenario
    "build_cell": "qbss_pin.studies.builders",
    "build_controller": "qbss_pin.studies.builders",
    "build_plant": "qbss_pin.studies.builders",
    "build_regressor": "qbss_pin.studies.builders",
    "build_trajectory": "qbss_pin.studies.builders",
    "controller_names": "qbss_pin.studies.builders",
    "initial_plant_state": "qbss_pin.studies.builders",
    "register_controller": "qbss_pin.studies.builders",
    "simulation_options": "qbss_pin.studies.builders",
    "check_workspace": "qbss_pin.studies.workspace_check",
    # the cell
    "CellDescription": "qbss_pin.model.cell_description",
    "CooperativeCell": "qbss_pin.model.cooperative_cell",
    "DCMotor": "qbss_pin.model.motor",
    "ObjectSpaceDynamics": "qbss_pin.model.cooperative_cell",
    "PlanarArm": "qbss_pin.model.planar_arm",
    "RigidObject": "qbss_pin.model.rigid_object",
    "load_cell": "qbss_pin.model.cell_description",
    "load_cell_description": "qbss_pin.model.cell_description",
    "shipped_cells": "qbss_pin.model.cell_description",
    "box_object_urdf": "qbss_pin.model.urdf_writer",
    "planar_arm_urdf": "qbss_pin.model.urdf_writer",
    # the plant
    "CooperativePlant": "qbss_pin.plant.cooperative_plant",
    "Measurements": "qbss_pin.plant.measurements",
    "NoDisturbance": "qbss_pin.plant.disturbance",
    "PaperDisturbance": "qbss_pin.plant.disturbance",
    "SensorNoise": "qbss_pin.plant.measurements",
    # approximators
    "Approximator": "qbss_pin.approximation.approximators",
    "QBSSBasis": "qbss_pin.approximation.qbss",
    "QBSSParameters": "qbss_pin.approximation.qbss",
    "Regressor": "qbss_pin.approximation.regressor",
    "TimeScaleWarning": "qbss_pin.approximation.regressor",
    "make_approximator": "qbss_pin.approximation.approximators",
    # controllers and trajectories
    "AdaptiveTaskSpaceController": "qbss_pin.control.adaptive_controller",
    "ConstantPose": "qbss_pin.control.trajectories",
    "ControlGains": "qbss_pin.control.gains",
    "GainConditionWarning": "qbss_pin.control.gains",
    "internal_force_sample_bound": "qbss_pin.control.internal_force",
    "DigitalInternalForceLaw": "qbss_pin.control.internal_force",
    "build_internal_force_law": "qbss_pin.studies.builders",
    "Controller": "qbss_pin.control.controller",
    "FilteredErrorController": "qbss_pin.control.filtered_controller",
    "FullStateController": "qbss_pin.control.full_state_controller",
    "Lemniscate": "qbss_pin.control.trajectories",
    "ObserverController": "qbss_pin.control.observer_controller",
    "PaperPrintedPath": "qbss_pin.control.trajectories",
    "TaskSpacePID": "qbss_pin.control.pd_controller",
    "Trajectory": "qbss_pin.control.trajectories",
    # spatial cells (two full arms in SE(3), docs/spatial-cells.md)
    "SpatialArm": "qbss_pin.model.spatial_arm",
    "SpatialCell": "qbss_pin.model.spatial_cell",
    "SpatialObject": "qbss_pin.model.spatial_object",
    "load_spatial_cell": "qbss_pin.model.spatial_cell_description",
    "load_spatial_cell_description": "qbss_pin.model.spatial_cell_description",
    "shipped_spatial_cells": "qbss_pin.model.spatial_cell_description",
    "SpatialPlant": "qbss_pin.plant.spatial_plant",
    "SpatialMeasurements": "qbss_pin.plant.measurements",
    "SpatialFilteredErrorController": "qbss_pin.control.spatial_adaptive_controller",
    "SpatialFullStateController": "qbss_pin.control.spatial_adaptive_controller",
    "SpatialObserverController": "qbss_pin.control.spatial_adaptive_controller",
    "SpatialLemniscate": "qbss_pin.control.spatial_trajectories",
    "check_spatial_path": "qbss_pin.studies.spatial_workspace_check",
    # simulation
    "DivergenceLimits": "qbss_pin.simulation.options",
    "SimulationOptions": "qbss_pin.simulation.options",
    "SimulationResult": "qbss_pin.simulation.result",
    "load_result": "qbss_pin.simulation.result",
    "simulate": "qbss_pin.simulation.engine",
    # studies
    "StudyOutcome": "qbss_pin.studies.study",
    "compare_approximators": "qbss_pin.studies.approximator_comparison",
    "plot_study": "qbss_pin.studies.figures",
    "run_metrics": "qbss_pin.studies.metrics",
    "run_study": "qbss_pin.studies.study",
    "simulate_scenario": "qbss_pin.studies.study",
    "stability_report": "qbss_pin.studies.stability",
    "write_report": "qbss_pin.studies.report",
    # Meshcat
    "CellViewer": "qbss_pin.viewer.cell_viewer",
    "inline_html": "qbss_pin.viewer.html",
    "open_viewer": "qbss_pin.viewer.cell_viewer",
    "write_html": "qbss_pin.viewer.html",
    # sweeps
    "SweepOutcome": "qbss_pin.sweeps.runner",
    "SweepSpec": "qbss_pin.sweeps.spec",
    "load_sweep": "qbss_pin.sweeps.spec",
    "read_sweep_table": "qbss_pin.sweeps.frame",
    "run_sweep": "qbss_pin.sweeps.runner",
    "sweep_from_text": "qbss_pin.sweeps.spec",
    "write_summary": "qbss_pin.sweeps.summary",
    # errors
    "CellDescriptionError": "qbss_pin.errors",
    "DivergenceError": "qbss_pin.errors",
    "IntegrationError": "qbss_pin.errors",
    "LoopClosureError": "qbss_pin.errors",
    "ModelError": "qbss_pin.errors",
    "NonFiniteStateError": "qbss_pin.errors",
    "ParameterError": "qbss_pin.errors",
    "QbssPinError": "qbss_pin.errors",
    "SimulationError": "qbss_pin.errors",
    "SingularConfigurationError": "qbss_pin.errors",
    "SingularityError": "qbss_pin.errors",
    "SweepError": "qbss_pin.sweeps.spec",
    "UnreachablePoseError": "qbss_pin.errors",
    "ViewerError": "qbss_pin.errors",
    "WorkspaceError": "qbss_pin.errors",
}

__all__ = [
    "AdaptiveTaskSpaceController",
    "Approximator",
    "CellDescription",
    "CellDescriptionError",
    "CellViewer",
    "ConstantPose",
    "ControlGains",
    "Controller",
    "CooperativeCell",
    "CooperativePlant",
    "DCMotor",
    "DigitalInternalForceLaw",
    "DivergenceError",
    "DivergenceLimits",
    "FilteredErrorController",
    "FullStateController",
    "GainConditionWarning",
    "IntegrationError",
    "Lemniscate",
    "LoopClosureError",
    "Measurements",
    "ModelError",
    "NoDisturbance",
    "NonFiniteStateError",
    "ObjectSpaceDynamics",
    "ObserverController",
    "PaperDisturbance",
    "PaperPrintedPath",
    "ParameterError",
    "PlanarArm",
    "QBSSBasis",
    "QBSSParameters",
    "QbssPinError",
    "Regressor",
    "RigidObject",
    "Scenario",
    "ScenarioError",
    "SensorNoise",
    "SimulationError",
    "SimulationOptions",
    "SimulationResult",
    "SingularConfigurationError",
    "SingularityError",
    "SpatialArm",
    "SpatialCell",
    "SpatialFilteredErrorController",
    "SpatialFullStateController",
    "SpatialLemniscate",
    "SpatialMeasurements",
    "SpatialObject",
    "SpatialObserverController",
    "SpatialPlant",
    "StudyOutcome",
    "SweepError",
    "SweepOutcome",
    "SweepSpec",
    "TaskSpacePID",
    "TimeScaleWarning",
    "Trajectory",
    "UnreachablePoseError",
    "ViewerError",
    "WorkspaceError",
    "__version__",
    "box_object_urdf",
    "build_cell",
    "build_controller",
    "build_internal_force_law",
    "build_plant",
    "build_regressor",
    "build_trajectory",
    "check_spatial_path",
    "check_workspace",
    "compare_approximators",
    "controller_names",
    "initial_plant_state",
    "inline_html",
    "internal_force_sample_bound",
    "load_cell",
    "load_cell_description",
    "load_result",
    "load_scenario",
    "load_spatial_cell",
    "load_spatial_cell_description",
    "load_sweep",
    "make_approximator",
    "open_viewer",
    "planar_arm_urdf",
    "plot_study",
    "read_sweep_table",
    "register_controller",
    "run_metrics",
    "run_study",
    "run_sweep",
    "scenario_to_toml",
    "shipped_cells",
    "shipped_scenarios",
    "shipped_spatial_cells",
    "simulate",
    "simulate_scenario",
    "simulation_options",
    "stability_report",
    "sweep_from_text",
    "with_horizon",
    "with_values",
    "write_html",
    "write_report",
    "write_summary",
]


def __getattr__(name: str) -> object:
    """Load a public name from its module on first access (PEP 562)."""
    module = "qbss_pin._version" if name == "__version__" else _EXPORTS.get(name)
    if module is None:
        raise AttributeError(f"module 'qbss_pin' has no attribute {name!r}")
    value = getattr(importlib.import_module(module), name)
    globals()[name] = value  # later accesses are plain attribute lookups
    return value


def __dir__() -> list[str]:
    """The module's attributes, with the public names not loaded yet."""
    return sorted(set(globals()) | set(__all__))


if TYPE_CHECKING:  # the same names, for type checkers and the API reference (mkdocstrings)
    from qbss_pin.approximation.approximators import Approximator, make_approximator
    from qbss_pin.approximation.qbss import QBSSBasis, QBSSParameters
    from qbss_pin.approximation.regressor import Regressor, TimeScaleWarning
    from qbss_pin.control.adaptive_controller import AdaptiveTaskSpaceController
    from qbss_pin.control.controller import Controller
    from qbss_pin.control.filtered_controller import FilteredErrorController
    from qbss_pin.control.full_state_controller import FullStateController
    from qbss_pin.control.gains import ControlGains, GainConditionWarning
    from qbss_pin.control.internal_force import (
        DigitalInternalForceLaw,
        internal_force_sample_bound,
    )
    from qbss_pin.control.observer_controller import ObserverController
    from qbss_pin.control.pd_controller import TaskSpacePID
    from qbss_pin.control.spatial_adaptive_controller import (
        SpatialFilteredErrorController,
        SpatialFullStateController,
        SpatialObserverController,
    )
    from qbss_pin.control.spatial_trajectories import SpatialLemniscate
    from qbss_pin.control.trajectories import (
        ConstantPose,
        Lemniscate,
        PaperPrintedPath,
        Trajectory,
    )
    from qbss_pin.errors import (
        CellDescriptionError,
        DivergenceError,
        IntegrationError,
        LoopClosureError,
        ModelError,
        NonFiniteStateError,
        ParameterError,
        QbssPinError,
        SimulationError,
        SingularConfigurationError,
        SingularityError,
        UnreachablePoseError,
        ViewerError,
        WorkspaceError,
    )
    from qbss_pin.model.cell_description import (
        CellDescription,
        load_cell,
        load_cell_description,
        shipped_cells,
    )
    from qbss_pin.model.cooperative_cell import CooperativeCell, ObjectSpaceDynamics
    from qbss_pin.model.motor import DCMotor
    from qbss_pin.model.planar_arm import PlanarArm
    from qbss_pin.model.rigid_object import RigidObject
    from qbss_pin.model.spatial_arm import SpatialArm
    from qbss_pin.model.spatial_cell import SpatialCell
    from qbss_pin.model.spatial_cell_description import (
        load_spatial_cell,
        load_spatial_cell_description,
        shipped_spatial_cells,
    )
    from qbss_pin.model.spatial_object import SpatialObject
    from qbss_pin.model.urdf_writer import box_object_urdf, planar_arm_urdf
    from qbss_pin.plant.cooperative_plant import CooperativePlant
    from qbss_pin.plant.disturbance import NoDisturbance, PaperDisturbance
    from qbss_pin.plant.measurements import Measurements, SensorNoise, SpatialMeasurements
    from qbss_pin.plant.spatial_plant import SpatialPlant
    from qbss_pin.simulation.engine import simulate
    from qbss_pin.simulation.options import DivergenceLimits, SimulationOptions
    from qbss_pin.simulation.result import SimulationResult, load_result
    from qbss_pin.studies.approximator_comparison import compare_approximators
    from qbss_pin.studies.builders import (
        build_cell,
        build_controller,
        build_internal_force_law,
        build_plant,
        build_regressor,
        build_trajectory,
        controller_names,
        initial_plant_state,
        register_controller,
        simulation_options,
    )
    from qbss_pin.studies.figures import plot_study
    from qbss_pin.studies.metrics import run_metrics
    from qbss_pin.studies.report import write_report
    from qbss_pin.studies.scenario import (
        Scenario,
        ScenarioError,
        load_scenario,
        scenario_to_toml,
        shipped_scenarios,
        with_horizon,
        with_values,
    )
    from qbss_pin.studies.spatial_workspace_check import check_spatial_path
    from qbss_pin.studies.stability import stability_report
    from qbss_pin.studies.study import StudyOutcome, run_study, simulate_scenario
    from qbss_pin.studies.workspace_check import check_workspace
    from qbss_pin.sweeps.frame import read_sweep_table
    from qbss_pin.sweeps.runner import SweepOutcome, run_sweep
    from qbss_pin.sweeps.spec import SweepError, SweepSpec, load_sweep, sweep_from_text
    from qbss_pin.sweeps.summary import write_summary
    from qbss_pin.viewer.cell_viewer import CellViewer, open_viewer
    from qbss_pin.viewer.html import inline_html, write_html
