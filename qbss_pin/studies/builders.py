"""A run's pieces built from a scenario: the cell, the plant, the trajectory, the controller.

Each ``build_*`` function turns the scenario's sections into the object the engine takes; the
study, the sweeps, the stability tools and the approximator comparison all build through
them, so a scenario means the same run everywhere.
"""

from __future__ import annotations

import numpy as np

from qbss_pin.approximation.approximators import approximator_from_settings
from qbss_pin.approximation.regressor import Regressor
from qbss_pin.control.adaptive_controller import AdaptiveTaskSpaceController
from qbss_pin.control.filtered_controller import FilteredErrorController
from qbss_pin.control.full_state_controller import FullStateController
from qbss_pin.control.gains import ControlGains
from qbss_pin.control.observer_controller import ObserverController
from qbss_pin.control.trajectories import Trajectory, trajectory_by_name
from qbss_pin.model.cooperative_cell import CooperativeCell
from qbss_pin.plant.cooperative_plant import CooperativePlant
from qbss_pin.plant.disturbance import PaperDisturbance
from qbss_pin.plant.measurements import SensorNoise
from qbss_pin.simulation.options import SimulationOptions
from qbss_pin.studies.scenario import CONTROLLERS, Scenario, ScenarioError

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
        time_scale=scenario.regressor_time_scale,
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
