"""A run's pieces built from a scenario: the cell, the plant, the trajectory, the controller.

Each ``build_*`` function turns the scenario's sections into the object the engine takes; the
study, the sweeps, the stability tools and the approximator comparison all build through
them, so a scenario means the same run everywhere.

A spatial scenario (:attr:`~qbss_pin.studies.scenario.Scenario.spatial`: its ``cell`` is a
spatial cell file) gets the spatial siblings behind the same functions:
:class:`~qbss_pin.model.spatial_cell.SpatialCell`,
:class:`~qbss_pin.plant.spatial_plant.SpatialPlant` (the disturbance (84) on every joint),
:class:`~qbss_pin.control.spatial_trajectories.SpatialLemniscate` and the spatial ``full``,
``observer`` and ``full-filtered`` controllers.
"""

from __future__ import annotations

from collections.abc import Callable, Sequence
from dataclasses import replace

import numpy as np
import pinocchio as pin

from qbss_pin.approximation.approximators import approximator_from_settings
from qbss_pin.approximation.regressor import Regressor
from qbss_pin.control.adaptive_controller import AdaptiveTaskSpaceController
from qbss_pin.control.controller import Controller
from qbss_pin.control.filtered_controller import FilteredErrorController
from qbss_pin.control.full_state_controller import FullStateController
from qbss_pin.control.gains import ControlGains
from qbss_pin.control.internal_force import DigitalInternalForceLaw, DigitalInternalWrenchLaw
from qbss_pin.control.observer_controller import ObserverController
from qbss_pin.control.spatial_adaptive_controller import (
    SpatialAdaptiveController,
    SpatialFilteredErrorController,
    SpatialFullStateController,
    SpatialObserverController,
)
from qbss_pin.control.spatial_trajectories import ConstantPlacement, SpatialLemniscate
from qbss_pin.control.trajectories import ConstantPose, Trajectory, trajectory_by_name
from qbss_pin.model.cooperative_cell import CooperativeCell
from qbss_pin.model.spatial_arm import placement_pose, pose_placement
from qbss_pin.model.spatial_cell import SpatialCell
from qbss_pin.plant.cooperative_plant import CooperativePlant
from qbss_pin.plant.disturbance import PaperDisturbance
from qbss_pin.plant.measurements import SensorNoise
from qbss_pin.plant.spatial_plant import SpatialPlant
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
#: The spatial siblings (six task axes), for a spatial scenario.
_SPATIAL_CLASSES: dict[str, type[SpatialAdaptiveController]] = {
    "full": SpatialFullStateController,
    "observer": SpatialObserverController,
    "full-filtered": SpatialFilteredErrorController,
}

#: A planar or a spatial cell (what :func:`build_cell` returns).
Cell = CooperativeCell | SpatialCell
#: ``factory(scenario, cell) -> Controller``: how a controller registered by name is built.
ControllerFactory = Callable[[Scenario, Cell], Controller]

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
def build_cell(scenario: Scenario) -> CooperativeCell | SpatialCell:
    """The cooperative cell of the scenario (``scenario.cell``: a shipped name or a file).

    A spatial cell file (:func:`~qbss_pin.studies.scenario.cell_kind`) gives a
    :class:`~qbss_pin.model.spatial_cell.SpatialCell`
    (:func:`~qbss_pin.model.spatial_cell_description.load_spatial_cell`), a planar one a
    :class:`~qbss_pin.model.cooperative_cell.CooperativeCell`.

    Returns:
        The cell, with its motors.

    Raises:
        CellDescriptionError: The cell file is invalid.
        ModelError: A URDF of the cell is not a planar 3R arm (planar cell files).

    Examples:
        >>> import numpy as np
        >>> import qbss_pin as qp
        >>> cell = qp.build_cell(qp.load_scenario("paper"))
        >>> q = cell.ik([0.0, 1.65, 0.0])  # joint angles [rad] holding the object at (0, 1.65) m
        >>> q.shape, bool(np.allclose(cell.object_pose(q), [0.0, 1.65, 0.0]))
        ((6,), True)
    """
    from qbss_pin.model.cell_description import load_cell
    from qbss_pin.model.spatial_cell_description import load_spatial_cell

    if scenario.spatial:
        return load_spatial_cell(scenario.cell)
    if scenario.cell == "default":
        return CooperativeCell.default()
    return load_cell(scenario.cell)


@checked_arguments
def build_trajectory(scenario: Scenario) -> Trajectory | SpatialLemniscate | ConstantPlacement:
    """The desired trajectory of the scenario, moved to ``center`` and scaled by ``scale``.

    On a spatial scenario: :class:`~qbss_pin.control.spatial_trajectories.SpatialLemniscate`
    (``spatial-lemniscate``) with ``center`` [m], ``amplitude`` times ``scale`` [m], the
    plane's ``plane_rpy`` [rad], ``turns`` [rad] and the orientation ``R_0`` of the cell's
    nominal pose; or that pose held at ``center``
    (:class:`~qbss_pin.control.spatial_trajectories.ConstantPlacement`,
    ``constant-placement``).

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
    if scenario.spatial:
        return _spatial_trajectory(scenario)
    shipped = trajectory_by_name(settings.name)
    if isinstance(shipped, ConstantPose):
        return replace(shipped, pose=(*settings.center, shipped.pose[2]))
    if settings.center == tuple(shipped.center) and settings.scale == 1.0:
        return shipped
    amplitude = (settings.scale * shipped.amplitude[0], settings.scale * shipped.amplitude[1])
    return replace(shipped, center=tuple(settings.center), amplitude=amplitude)


def _spatial_trajectory(scenario: Scenario) -> SpatialLemniscate | ConstantPlacement:
    """The SE(3) path of a spatial scenario (see :func:`build_trajectory`)."""
    from qbss_pin.model.spatial_cell_description import load_spatial_cell_description

    settings = scenario.trajectory
    rotation = np.array(load_spatial_cell_description(scenario.cell).nominal_pose.rotation)
    center = np.array(settings.center, dtype=float)
    if settings.name == "constant-placement":
        return ConstantPlacement(pin.SE3(rotation, center))
    assert settings.amplitude is not None and settings.plane_rpy is not None
    assert settings.turns is not None  # filled in by the scenario for a spatial cell
    amplitude = tuple(settings.scale * a for a in settings.amplitude)
    return SpatialLemniscate(
        center=tuple(float(c) for c in center),
        amplitude=amplitude,
        plane_rotation=tuple(settings.plane_rpy),
        rotation=rotation,
        angles=tuple(settings.turns),
    )


@checked_arguments
def build_plant(
    scenario: Scenario, cell: CooperativeCell | SpatialCell
) -> CooperativePlant | SpatialPlant:
    """The electrically driven plant: disturbance (84) scaled, voltage limit, sensor noise.

    A spatial cell gets a :class:`~qbss_pin.plant.spatial_plant.SpatialPlant` with (84) on
    every joint (``PaperDisturbance(scale, arm_joints=cell.arm_sizes)``: the pattern repeats
    along each arm, docs/spatial-cells-design.md section 7).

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
    noise = SensorNoise(
        n.joint_angle_std,
        n.twist_std,
        n.force_std,
        n.rate,
        n.seed,
        force_bias=n.force_bias,
        encoder_counts_per_rev=n.encoder_counts_per_rev,
    )
    if isinstance(cell, SpatialCell):
        return SpatialPlant(
            cell,
            disturbance=PaperDisturbance(
                scenario.plant.disturbance_scale, arm_joints=cell.arm_sizes
            ),
            voltage_limit=scenario.plant.voltage_limit,
            sensor_noise=noise,
        )
    return CooperativePlant(
        cell,
        disturbance=PaperDisturbance(scenario.plant.disturbance_scale),
        voltage_limit=scenario.plant.voltage_limit,
        sensor_noise=noise,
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
    cell: CooperativeCell | SpatialCell,
    adaptation_sign: int = 1,
    trajectory: Trajectory | SpatialLemniscate | ConstantPlacement | None = None,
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

    On a spatial cell the paper's names give their six-axis siblings
    (:class:`~qbss_pin.control.spatial_adaptive_controller.SpatialFullStateController`,
    ``SpatialObserverController``, ``SpatialFilteredErrorController``) with the translation
    gains on the linear axes, the ``rotation_*`` gains on the angular ones and the posture
    task's ``posture_gain``, ``posture_damping``; a registered controller must declare
    ``task_dimensions`` including 6 to run there.

    Raises:
        ScenarioError: An unknown name (the message lists the valid ones), a factory that
            does not return a :class:`~qbss_pin.control.controller.Controller`, or a
            registered controller that cannot drive the scenario's kind of cell (the message
            says why).

    Examples:
        >>> import qbss_pin as qp
        >>> scenario = qp.load_scenario("paper")
        >>> controller = qp.build_controller("observer", scenario, qp.build_cell(scenario))
        >>> controller.name, controller.n_states
        ('observer', 105)
    """
    if name in _FACTORIES:
        return _registered_controller(name, scenario, cell)
    if name not in _CLASSES:
        raise ScenarioError(
            f"unknown controller {name!r}; valid: {', '.join(controller_names())} (register "
            "your own with register_controller)"
        )
    if isinstance(cell, SpatialCell):
        return _spatial_controller(name, scenario, cell, adaptation_sign, trajectory, regressor)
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


def _registered_controller(name: str, scenario: Scenario, cell: Cell) -> Controller:
    """The controller of a registered factory, checked against the scenario's kind of cell."""
    spatial = isinstance(cell, SpatialCell)
    try:
        made = _FACTORIES[name](scenario, cell)
    except Exception as exc:  # a factory written for planar cells may fail in any way here
        if not spatial:
            raise
        raise ScenarioError(
            f"controller {name!r} (registered) could not be built for the spatial cell "
            f"{scenario.cell!r}: {exc}. Its factory receives a SpatialCell (6 task axes, "
            f"{cell.nq} joints); a controller written for planar cells runs on planar "
            "scenarios only (write one for SpatialMeasurements and declare task_dimensions = "
            "(6,), or use full, observer, full-filtered)"
        ) from exc
    if not isinstance(made, Controller):
        raise ScenarioError(
            f"the factory of controller {name!r} returned {type(made).__name__}, not a "
            "qbss_pin Controller"
        )
    if made.name != name:  # results, tables and figures name the run by the controller
        made.name = name
    check_controller_kind(made, scenario, cell)
    return made


def check_controller_kind(
    controller: Controller, scenario: Scenario, cell: CooperativeCell | SpatialCell
) -> None:
    """Refuse a controller written for the other kind of cell than the scenario's.

    A planar cell takes controllers with 3 in ``task_dimensions`` (the default), a spatial
    cell controllers with 6 (they read
    :class:`~qbss_pin.plant.measurements.SpatialMeasurements`).

    Raises:
        ScenarioError: The controller's ``task_dimensions`` do not include the cell's; the
            message names the controller, the cell and what to do.
    """
    spatial = isinstance(cell, SpatialCell)
    needed = 6 if spatial else 3
    dims = tuple(getattr(controller, "task_dimensions", (3,)))
    if needed in dims:
        return
    kind = "spatial" if spatial else "planar"
    advice = (
        "a spatial cell's plant reads SpatialMeasurements (pose [p, quaternion], twist (6,), "
        "wrenches (12,), one voltage per joint); write the controller for them and declare "
        "task_dimensions = (6,), use full, observer or full-filtered, or run it on a planar "
        "scenario"
        if spatial
        else "a planar cell takes controllers with 3 in task_dimensions"
    )
    raise ScenarioError(
        f"controller {controller.name!r} ({type(controller).__name__}) declares task_dimensions "
        f"{dims} and cannot drive the {kind} cell {scenario.cell!r} of scenario "
        f"{scenario.name!r} ({needed} task axes): {advice}"
    )


def _spatial_controller(
    name: str,
    scenario: Scenario,
    cell: SpatialCell,
    adaptation_sign: int,
    trajectory: object | None,
    regressor: Regressor | None,
) -> Controller:
    """The paper's controller ``name`` on the six task axes of a spatial cell."""
    g = scenario.gains
    if adaptation_sign != 1:
        raise ScenarioError(
            f"adaptation_sign = {adaptation_sign}: the spatial controllers have no flipped "
            "adaptation law; use +1"
        )
    gains = ControlGains(l_v=g.l_v, gamma=g.gamma, k_v=g.k_v, mu=g.mu, k_internal=g.k_internal)
    names = ("l_v", "gamma", "k_v", "mu", "k_internal")
    rotation_gains = None  # the translation gains on the rotation axes too
    if any(getattr(g, f"rotation_{k}") is not None for k in names):
        rotation_gains = ControlGains(**{k: g.rotation(k) for k in names})
    ad = scenario.adaptation
    gain = 1.0 / ad.learning_rate.for_controller(name) if ad.enabled else 0.0
    cls = _SPATIAL_CLASSES[name]
    kwargs: dict[str, object] = {"Q": ad.Q} if name == "full" else {}
    law = build_internal_force_law(scenario, cell)
    if law is not None:  # the scenario refuses "digital" until the controllers take it
        kwargs["internal_force_law"] = law
    return cls(
        cell,
        trajectory if trajectory is not None else build_trajectory(scenario),
        regressor if regressor is not None else build_regressor(scenario),
        gains=gains,
        rotation_gains=rotation_gains,
        adaptation_gain=gain,
        kappa=ad.kappa,
        F_Id=np.array(g.F_Id),
        posture_gain=g.posture_gain or 0.0,
        posture_damping=g.posture_damping or 0.0,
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
    scenario: Scenario,
    plant: CooperativePlant | SpatialPlant,
    trajectory: Trajectory | SpatialLemniscate | ConstantPlacement | None = None,
) -> np.ndarray:
    """At rest at ``x_d(0) + initial_offset``, holding currents, zero internal force.

    On a spatial plant the offset is ``[dp (3) [m], dr (3) [rad]]``: the object starts at
    ``p_d(0) + dp`` with the orientation ``exp(dr) R_d(0)`` (``dr`` in world axes), so its
    initial pose error ``[p - p_d; log3(R R_d^T)]`` is ``(dp, dr)``
    (:func:`offset_pose`); the state is ``SpatialPlant.initial_state`` of that pose.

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
    return plant.initial_state(offset_pose(scenario, path.evaluate(0.0)[0]))


def offset_pose(scenario: Scenario, pose_d: np.ndarray) -> np.ndarray:
    """``pose_d`` moved by the scenario's ``trajectory.initial_offset``.

    Planar: ``x_d + offset`` (3,) [m, m, rad]. Spatial: ``pose_d`` is ``[p, quaternion (x, y,
    z, w)]`` (7,) and the result the pose ``(exp(dr) R_d, p_d + dp)`` (7,) for the offset
    ``[dp, dr]`` (6,) [m, rad].

    Examples:
        >>> import numpy as np
        >>> import qbss_pin as qp
        >>> from qbss_pin.studies.builders import offset_pose
        >>> scenario = qp.load_scenario("ur5-pair-spatial")
        >>> pose_d = qp.build_trajectory(scenario).evaluate(0.0)[0]
        >>> pose = offset_pose(scenario, pose_d)
        >>> cell = qp.build_cell(scenario)
        >>> from qbss_pin.model.spatial_arm import pose_placement
        >>> e = cell.pose_error(pose_placement(pose), pose_placement(pose_d))
        >>> bool(np.allclose(e, scenario.trajectory.initial_offset))  # [m, rad]
        True
    """
    offset = np.array(scenario.trajectory.initial_offset, dtype=float)
    pose_d = np.asarray(pose_d, dtype=float)
    if pose_d.shape != (7,):
        return pose_d + offset
    oMd = pose_placement(pose_d)
    rotation = pin.exp3(offset[3:]) @ oMd.rotation
    return placement_pose(pin.SE3(rotation, oMd.translation + offset[:3]))
