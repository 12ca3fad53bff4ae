"""A run's pieces built from a scenario: the cell, the plant, the trajectory, the controller.

Each ``build_*`` function turns the scenario's sections into the object the engine takes; the
study, the sweeps, the stability tools and the approximator comparison all build through
them, so a scenario means the same run everywhere.
"""

from __future__ import annotations

from collections.abc import Callable, Sequence
from dataclasses import replace

import numpy as np

from qbss_pin.approximation.approximators import approximator_from_settings
from qbss_pin.approximation.regressor import Regressor
from qbss_pin.control.adaptive_controller import AdaptiveTaskSpaceController
from qbss_pin.control.controller import Controller
from qbss_pin.control.filtered_controller import FilteredErrorController
from qbss_pin.control.full_state_controller import FullStateController
from qbss_pin.control.gains import ControlGains
from qbss_pin.control.internal_force import DigitalInternalForceLaw, DigitalInternalWrenchLaw
from qbss_pin.control.observer_controller import ObserverController
from qbss_pin.control.trajectories import ConstantPose, Trajectory, trajectory_by_name
from qbss_pin.model.cooperative_cell import CooperativeCell
from qbss_pin.model.spatial_cell import SpatialCell
from qbss_pin.plant.cooperative_plant import CooperativePlant
from qbss_pin.plant.disturbance import PaperDisturbance
from qbss_pin.plant.measurements import SensorNoise
from qbss_pin.simulation.options import SimulationOptions
from qbss_pin.studies.scenario import CONTROLLERS, Scenario, ScenarioError
from qbss_pin.utils.arguments import checked_arguments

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

#: ``factory(scenario, cell) -> Controller``: how a controller registered by name is built.
ControllerFactory = Callable[[Scenario, CooperativeCell], Controller]

#: Controllers registered with :func:`register_controller`, by name.
_FACTORIES: dict[str, ControllerFactory] = {}


@checked_arguments
def register_controller(name: str, factory: ControllerFactory, replace: bool = False) -> None:
    """Make a controller of your own known by ``name`` to studies, sweeps and the builders.

    Once registered, ``name`` works wherever the paper's controller names do:
    :func:`build_controller`, :func:`~qbss_pin.studies.study.simulate_scenario`,
    :func:`~qbss_pin.studies.study.run_study`, and the ``controllers`` of a sweep file
    (load the sweep after registering). The factory is sent to a sweep's worker processes,
    so for ``workers > 1`` or Dask it must be picklable: a function or class defined at the
    top level of a module (or of the script being run), not a lambda.

    Args:
        name: The controller's name in results, tables and figures (not one of the paper's
            ``full``, ``observer``, ``full-filtered``).
        factory: ``factory(scenario, cell)`` returns the controller for a scenario and the
            cell it controls (the scenario's cell: the controller's model of it).
        replace: Replace an earlier registration of ``name`` (else it is an error).

    Raises:
        ScenarioError: ``name`` is empty, one of the paper's controllers, or already
            registered (without ``replace``), or ``factory`` is not callable.

    Examples:
        >>> import qbss_pin as qp
        >>> def pid(scenario, cell):
        ...     return qp.TaskSpacePID(cell, qp.build_trajectory(scenario))
        >>> qp.register_controller("my-pid", pid, replace=True)
        >>> "my-pid" in qp.controller_names()
        True
    """
    if not isinstance(name, str) or not name.strip() or "," in name:
        raise ScenarioError(f"controller name {name!r} must be a non-empty string without commas")
    if name in _CLASSES:
        raise ScenarioError(
            f"controller name {name!r} is one of the paper's controllers "
            f"({', '.join(CONTROLLERS)}); choose another name"
        )
    if not callable(factory):
        raise ScenarioError(f"the factory of controller {name!r} is not callable: {factory!r}")
    if name in _FACTORIES and not replace and _FACTORIES[name] is not factory:
        raise ScenarioError(
            f"controller {name!r} is already registered; pass replace=True to replace it"
        )
    _FACTORIES[name] = factory


def unregister_controller(name: str) -> None:
    """Forget a controller registered with :func:`register_controller` (no error if unknown)."""
    _FACTORIES.pop(name, None)


def controller_names() -> tuple[str, ...]:
    """The paper's controllers (``full``, ``observer``, ``full-filtered``), then the registered.

    Examples:
        >>> import qbss_pin as qp
        >>> qp.controller_names()[:3]
        ('full', 'observer', 'full-filtered')
    """
    return (*CONTROLLERS, *_FACTORIES)


def registered_factories(names: Sequence[str]) -> tuple[tuple[str, ControllerFactory], ...]:
    """``(name, factory)`` of the registered controllers among ``names`` (for workers)."""
    return tuple((n, _FACTORIES[n]) for n in names if n in _FACTORIES)


@checked_arguments
def build_cell(scenario: Scenario) -> CooperativeCell:
    """The cooperative cell of the scenario (``scenario.cell``: a shipped name or a file).

    Returns:
        The cell, with its motors.

    Raises:
        CellDescriptionError: The cell file is invalid.
        ModelError: A URDF of the cell is not a planar 3R arm.

    Examples:
        >>> import numpy as np
        >>> import qbss_pin as qp
        >>> cell = qp.build_cell(qp.load_scenario("paper"))
        >>> q = cell.ik([0.0, 1.65, 0.0])  # joint angles [rad] holding the object at (0, 1.65) m
        >>> q.shape, bool(np.allclose(cell.object_pose(q), [0.0, 1.65, 0.0]))
        ((6,), True)
    """
    from qbss_pin.model.cell_description import load_cell

    if scenario.cell == "default":
        return CooperativeCell.default()
    return load_cell(scenario.cell)


@checked_arguments
def build_trajectory(scenario: Scenario) -> Trajectory:
    """The desired trajectory of the scenario, moved to ``center`` and scaled by ``scale``.

    The paper's path (85) has its centre at (0, 1.65) m and amplitudes (0.5, 0.5) m; the
    scenario's ``trajectory.center`` [m] and ``trajectory.scale`` move it and multiply the
    amplitudes. With the defaults the path is the paper's, unchanged.

    Examples:
        >>> import qbss_pin as qp
        >>> trajectory = qp.build_trajectory(qp.load_scenario("paper"))
        >>> trajectory.name
        'lemniscate'
        >>> x_d, xd_d, xdd_d = trajectory.evaluate(0.0)  # [m, m, rad], [m/s, ...], [m/s^2, ...]
        >>> x_d.round(4).tolist()
        [-0.3268, 1.65, 0.0]
    """
    settings = scenario.trajectory
    shipped = trajectory_by_name(settings.name)
    if isinstance(shipped, ConstantPose):
        return replace(shipped, pose=(*settings.center, shipped.pose[2]))
    if settings.center == tuple(shipped.center) and settings.scale == 1.0:
        return shipped
    amplitude = (settings.scale * shipped.amplitude[0], settings.scale * shipped.amplitude[1])
    return replace(shipped, center=tuple(settings.center), amplitude=amplitude)


@checked_arguments
def build_plant(scenario: Scenario, cell: CooperativeCell) -> CooperativePlant:
    """The electrically driven plant: disturbance (84) scaled, voltage limit, sensor noise.

    The motors' current limits (``[motors] current_limit`` [A] of the cell file) come with
    the cell's motors.

    Args:
        scenario: Gives ``plant.disturbance_scale`` (times (84)), ``plant.voltage_limit`` [V]
            and ``plant.noise`` (noise, force bias, encoder counts).
        cell: The cell the six motors drive (the plant's true cell).

    Examples:
        >>> import qbss_pin as qp
        >>> scenario = qp.load_scenario("paper")
        >>> plant = qp.build_plant(scenario, qp.build_cell(scenario))
        >>> plant.disturbance, plant.voltage_limit
        (PaperDisturbance(scale=1.0), None)
        >>> plant.disturbance(0.0).tolist()  # tau_d(0) of (84) [N m], arm 1 then arm 2
        [0.4, 1.0, 0.0, 0.4, 1.0, 0.0]
    """
    n = scenario.plant.noise
    return CooperativePlant(
        cell,
        disturbance=PaperDisturbance(scenario.plant.disturbance_scale),
        voltage_limit=scenario.plant.voltage_limit,
        sensor_noise=SensorNoise(
            n.joint_angle_std,
            n.twist_std,
            n.force_std,
            n.rate,
            n.seed,
            force_bias=n.force_bias,
            encoder_counts_per_rev=n.encoder_counts_per_rev,
        ),
    )


@checked_arguments
def build_regressor(scenario: Scenario) -> Regressor:
    """The regressor ``Z_sigma`` (three stacked bases) of the scenario's approximator.

    Examples:
        >>> import numpy as np
        >>> import qbss_pin as qp
        >>> regressor = qp.build_regressor(qp.load_scenario("paper"))
        >>> regressor.basis, regressor.basis_input, regressor.time_scale  # T_f [s]
        (QBSSBasis(N=10, p=0, alpha=0.0, beta=0.0, q=0.9), 'time', 20.0)
        >>> Z, Z_dot = regressor.evaluate(1.0, np.zeros(3), np.zeros(3))  # at t = 1 s
        >>> Z.shape, round(float(Z[:11].sum()), 12)  # 3 axes x 11 terms; each axis sums to 1
        ((33,), 1.0)
    """
    a = scenario.approximator
    basis = approximator_from_settings(a)
    return Regressor(
        basis,
        basis_input=a.basis_input,
        time_scale=scenario.regressor_time_scale,
        phase_period=a.phase_period,
        error_scale=a.error_scale,
    )


@checked_arguments
def build_controller(
    name: str,
    scenario: Scenario,
    cell: CooperativeCell,
    adaptation_sign: int = 1,
    trajectory: Trajectory | None = None,
    regressor: Regressor | None = None,
) -> Controller:
    """Controller ``name`` of the scenario, for ``cell`` (its model of the plant).

    Args:
        name: ``full``, ``observer``, ``full-filtered`` (the paper's, with the scenario's
            gains, regressor and learning rates), or a name given to
            :func:`register_controller`.
        scenario: The study settings.
        cell: The cell the controller controls (kinematics; its dynamics are never read).
        adaptation_sign: +1, or -1 to flip the paper controllers' adaptation laws.
        trajectory: The desired path of a paper controller instead of the scenario's (a
            trajectory of your own: anything with ``evaluate(t) -> (x_d, xd_d, xdd_d)``).
        regressor: The regressor of a paper controller instead of the scenario's (for an
            approximator of your own: ``Regressor(MyBasis(...), time_scale=...)``).

    Raises:
        ScenarioError: An unknown name (the message lists the valid ones), or a factory that
            does not return a :class:`~qbss_pin.control.controller.Controller`.

    Examples:
        >>> import qbss_pin as qp
        >>> scenario = qp.load_scenario("paper")
        >>> controller = qp.build_controller("observer", scenario, qp.build_cell(scenario))
        >>> controller.name, controller.n_states
        ('observer', 105)
    """
    if name in _FACTORIES:
        made = _FACTORIES[name](scenario, cell)
        if not isinstance(made, Controller):
            raise ScenarioError(
                f"the factory of controller {name!r} returned {type(made).__name__}, not a "
                "qbss_pin Controller"
            )
        if made.name != name:  # results, tables and figures name the run by the controller
            made.name = name
        return made
    if name not in _CLASSES:
        raise ScenarioError(
            f"unknown controller {name!r}; valid: {', '.join(controller_names())} (register "
            "your own with register_controller)"
        )
    g = scenario.gains
    gains = ControlGains(l_v=g.l_v, gamma=g.gamma, k_v=g.k_v, mu=g.mu, k_internal=g.k_internal)
    ad = scenario.adaptation
    gain = 1.0 / ad.learning_rate.for_controller(name) if ad.enabled else 0.0
    kwargs: dict[str, object] = {"Q": ad.Q} if name == "full" else {}
    if name == "observer":
        kwargs["position_error"] = g.observer_position_error
    law = build_internal_force_law(scenario, cell)
    if law is not None:
        kwargs["internal_force_law"] = law
    return _CLASSES[name](
        cell,
        trajectory if trajectory is not None else build_trajectory(scenario),
        regressor if regressor is not None else build_regressor(scenario),
        gains=gains,
        adaptation_gain=gain,
        kappa=ad.kappa,
        F_Id=np.array(g.F_Id),
        adaptation_sign=adaptation_sign,
        **kwargs,
    )


@checked_arguments
def build_internal_force_law(
    scenario: Scenario, cell: CooperativeCell | SpatialCell
) -> DigitalInternalForceLaw | DigitalInternalWrenchLaw | None:
    """The scenario's digital internal-force law, or ``None`` for the paper's (18).

    With ``gains.internal_force_law = "digital"``: the given gains, or (none given) the
    design of :meth:`DigitalInternalForceLaw.design` for the scenario's rate, its
    ``simulation.delay_samples`` and the cell's first motor; anti-windup at
    ``plant.voltage_limit``. For a spatial cell the 6-D law
    (:class:`~qbss_pin.control.internal_force.DigitalInternalWrenchLaw`): the given gains on
    both blocks, or its design from the cell's motors.

    Examples:
        >>> import qbss_pin as qp
        >>> scenario = qp.load_scenario("paper-sampled-1khz")
        >>> law = qp.build_internal_force_law(scenario, qp.build_cell(scenario))
        >>> type(law).__name__, law.rate, law.delay  # [Hz], [samples]
        ('DigitalInternalForceLaw', 1000.0, 1)
    """
    g = scenario.gains
    if g.internal_force_law != "digital":
        return None
    limit = scenario.plant.voltage_limit
    delay = int(getattr(scenario.simulation, "delay_samples", 0) or 0)
    if isinstance(cell, SpatialCell):
        if g.internal_force_kp is None:
            return DigitalInternalWrenchLaw.design(
                cell, scenario.simulation.rate, delay, voltage_limit=limit
            )
        given = (g.internal_force_kp, g.internal_force_ki, g.internal_force_kii)
        law = DigitalInternalWrenchLaw(given, given, limit)
        law.rate, law.delay = scenario.simulation.rate, delay
        return law
    if g.internal_force_kp is not None:
        law = DigitalInternalForceLaw(
            g.internal_force_kp, g.internal_force_ki, g.internal_force_kii, limit
        )
        law.rate, law.delay = scenario.simulation.rate, delay
        return law
    if cell.motors is None:
        raise ScenarioError(
            "gains.internal_force_law = 'digital' designs its gains from the motors, and this "
            "cell has none; give gains.internal_force_kp, internal_force_ki, internal_force_kii"
        )
    return DigitalInternalForceLaw.design(
        cell.motors[0], scenario.simulation.rate, delay, voltage_limit=limit
    )


@checked_arguments
def simulation_options(scenario: Scenario, progress: bool | None = None) -> SimulationOptions:
    """The engine options of the scenario.

    Args:
        scenario: Gives ``[simulation]``: horizon [s], mode, rate [Hz], ``delay_samples``,
            solver settings.
        progress: Progress bar on stderr (``None``: on a terminal, for runs over 2 s).

    Examples:
        >>> import qbss_pin as qp
        >>> options = qp.simulation_options(qp.load_scenario("paper"))
        >>> options.t_final, options.mode, options.method, options.max_step  # [s], -, -, [s]
        (20.0, 'continuous', 'BDF', 0.01)
    """
    s = scenario.simulation
    return SimulationOptions(
        t_final=s.horizon,
        mode=s.mode,
        rate=s.rate,
        delay_samples=s.delay_samples,
        method=s.method,
        rtol=s.rtol,
        atol=s.atol,
        max_step=s.max_step,
        substep=s.substep,
        output_rate=s.output_rate,
        progress=progress,
    )


@checked_arguments
def initial_plant_state(
    scenario: Scenario, plant: CooperativePlant, trajectory: Trajectory | None = None
) -> np.ndarray:
    """At rest at ``x_d(0) + initial_offset``, holding currents, zero internal force.

    Args:
        scenario: Gives ``trajectory.initial_offset`` [m, m, rad] (and the path, unless
            ``trajectory`` is given).
        plant: The plant (its cell solves the initial joint angles, its motors the currents).
        trajectory: The desired path whose ``x_d(0)`` [m, m, rad] the object starts near,
            instead of the scenario's.

    Returns:
        The plant state ``[x_o, xd_o, I]`` (12,) [m, m, rad, m/s, m/s, rad/s, A].

    Examples:
        >>> import qbss_pin as qp
        >>> scenario = qp.load_scenario("paper")
        >>> plant = qp.build_plant(scenario, qp.build_cell(scenario))
        >>> y0 = qp.initial_plant_state(scenario, plant)
        >>> y0[:3].round(4).tolist()  # x_d(0) + initial_offset [m, m, rad]
        [-0.2768, 1.6, 0.0]
        >>> y0[3:6].tolist()  # at rest [m/s, m/s, rad/s]
        [0.0, 0.0, 0.0]
        >>> y0[6:].round(2).tolist()  # holding currents [A]
        [-1.42, 1.25, 0.15, 0.42, -1.4, -0.15]
    """
    path = trajectory if trajectory is not None else build_trajectory(scenario)
    x_d0 = path.evaluate(0.0)[0]
    return plant.initial_state(x_d0 + np.array(scenario.trajectory.initial_offset))
