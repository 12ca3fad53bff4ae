"""The simulation engine's entry point: :func:`simulate` runs plant + controller.

Continuous time (the paper's setting, :mod:`~qbss_pin.simulation.continuous`): the controller
sits inside the ODE right-hand side and its states are integrated with the plant's by a stiff
solver. Sampled data (what a real robot runs, :mod:`~qbss_pin.simulation.sampled`): the
controller runs at a fixed rate with a zero-order hold on the voltages.

Either way the run is stepped by hand, so that a failure (NaN, divergence, loss of loop
closure, singular arm) stops it with a specific :class:`~qbss_pin.errors.SimulationError`
that says what and when, and carries the partial
:class:`~qbss_pin.simulation.result.SimulationResult`.
"""

from __future__ import annotations

import math
import time as _time
import warnings
from collections.abc import Callable
from dataclasses import asdict
from typing import Any

import numpy as np
from numpy.typing import NDArray

from qbss_pin.control.controller import Controller
from qbss_pin.errors import (
    ParameterError,
    SimulationError,
)
from qbss_pin.plant.cooperative_plant import (
    N_STATES,
    CooperativePlant,
)
from qbss_pin.plant.spatial_plant import SpatialPlant
from qbss_pin.simulation.continuous import _run_continuous, continuous_noise_warning
from qbss_pin.simulation.joint_limits import (
    JointLimitWarning,
    first_violation,
    joint_limit_table,
    violation_message,
)
from qbss_pin.simulation.loop import (
    _Loop,
)
from qbss_pin.simulation.options import (
    SampledDataWarning,
    SensorNoiseWarning,
    SimulationOptions,
)
from qbss_pin.simulation.progress import _Progress
from qbss_pin.simulation.result import SimulationResult, package_versions
from qbss_pin.simulation.sampled import (
    _run_sampled,
    sampled_data_warnings,
)
from qbss_pin.simulation.spatial_loop import (
    POSE_LAYOUT,
    _SpatialLoop,
    check_task_dimensions,
    run_spatial_sampled,
    spatial_joint_limit_table,
    spatial_sampled_data_warnings,
)
from qbss_pin.utils import kernel_cache
from qbss_pin.utils.arguments import checked_arguments
from qbss_pin.utils.interrupts import interrupts_restored

Array = NDArray[np.float64]


@checked_arguments
@interrupts_restored()  # a Ctrl-C caught in a kernel's call stays a Ctrl-C
def simulate(
    plant: CooperativePlant | SpatialPlant,
    controller: Controller,
    y0: Array,
    options: SimulationOptions | None = None,
    metadata: dict[str, Any] | None = None,
) -> SimulationResult:
    """Run ``plant`` under ``controller`` from the plant state ``y0``.

    Args:
        plant: The electrically driven cell: planar (:class:`CooperativePlant`) or spatial
            (:class:`~qbss_pin.plant.spatial_plant.SpatialPlant`, the general path of
            :mod:`~qbss_pin.simulation.spatial_loop`, whose module docstring gives the
            recorded fields' layout: ``x_o`` is ``[p, quaternion (x, y, z, w)]`` (7,)).
        controller: The controller (its initial state comes from the first measurements);
            its ``task_dimensions`` must include the plant's task axes (3 planar, 6 spatial).
        y0: Initial plant state ``[x_o, xd_o, I]`` (12,) [m, m, rad, m/s, m/s, rad/s, A]
            (see :meth:`CooperativePlant.initial_state`); for a spatial plant its
            ``plant.n_states`` state (:meth:`SpatialPlant.initial_state`).
        options: How to run (continuous by default).
        metadata: Extra JSON-serialisable metadata stored with the result (e.g. the scenario).

    Returns:
        The recorded run (``metadata["status"] == "completed"``).

    Raises:
        ParameterError: ``y0`` of the wrong shape, or a controller whose ``task_dimensions``
            do not include the plant's (a planar controller on a spatial plant).
        SimulationError: A specific subclass (non-finite state, divergence, loop closure,
            singularity, integrator failure) whose ``.result`` is the partial run, saveable,
            with ``metadata["status"] == "failed"`` and ``metadata["failure"]``.

    Examples:
        >>> import qbss_pin as qp
        >>> scenario = qp.load_scenario("paper")
        >>> cell = qp.build_cell(scenario)
        >>> plant = qp.build_plant(scenario, cell)
        >>> controller = qp.build_controller("observer", scenario, cell)
        >>> y0 = qp.initial_plant_state(scenario, plant)
        >>> options = qp.SimulationOptions(t_final=0.05, output_rate=1000.0)  # [s], [Hz]
        >>> result = qp.simulate(plant, controller, y0, options, metadata={"note": "first try"})
        >>> result.completed, len(result), result.metadata["note"]
        (True, 51, 'first try')
        >>> result.x_o.shape, result.voltages.shape  # [m, m, rad] and [V] per sample
        ((51, 3), (51, 6))
    """
    options = options or SimulationOptions()
    kernel_cache.announce_if_cold()  # one line on stderr before a first compilation
    y0 = np.asarray(y0, dtype=float)
    check_task_dimensions(plant, controller)
    if isinstance(plant, SpatialPlant):
        return _simulate_spatial(plant, controller, y0, options, metadata)
    if y0.shape != (N_STATES,):
        raise ParameterError(f"y0 must be the plant state of shape ({N_STATES},), got {y0.shape}")
    loop = _Loop(plant, controller, options)
    Y0 = _loop_state(plant, controller, loop.nz, y0)
    meta: dict[str, Any] = {
        "controller": controller.name,
        "mode": options.mode,
        "options": asdict(options),
        "versions": package_versions(),
        "warnings": [],
        "joint_limits": joint_limit_table(plant.cell),
        **(metadata or {}),
    }
    if options.mode == "sampled":
        assert options.rate is not None
        for message in sampled_data_warnings(plant, controller, Y0, options):
            meta["warnings"].append(message)
            warnings.warn(message, SampledDataWarning, stacklevel=2)
    elif plant.sensor_noise.random:  # (a bias is smooth; quantisation: docs/simulation.md)
        message = continuous_noise_warning(plant.sensor_noise.rate, options.t_final)
        meta["warnings"].append(message)
        warnings.warn(message, SensorNoiseWarning, stacklevel=2)
    return _run(loop, Y0, options, meta, _run_sampled)


def _simulate_spatial(
    plant: SpatialPlant,
    controller: Controller,
    y0: Array,
    options: SimulationOptions,
    metadata: dict[str, Any] | None,
) -> SimulationResult:
    """:func:`simulate` of a spatial plant: the general path (no compiled kernels).

    The same failure handling, progress and joint-limit check as the planar run; the
    sampled-data stability warning from the internal-wrench loop's closed-form one-sample map
    (:func:`~qbss_pin.simulation.spatial_loop.spatial_sampled_data_warnings`).
    """
    if y0.shape != (plant.n_states,):
        raise ParameterError(
            f"y0 must be the spatial plant state of shape ({plant.n_states},) "
            "([p, quaternion, twist, self-motion, self-motion rates, currents], "
            f"SpatialPlant.initial_state), got {y0.shape}"
        )
    loop = _SpatialLoop(plant, controller, options)
    Y0 = _loop_state(plant, controller, loop.nz, y0)
    meta: dict[str, Any] = {
        "controller": controller.name,
        "mode": options.mode,
        "options": asdict(options),
        "versions": package_versions(),
        "warnings": [],
        "joint_limits": spatial_joint_limit_table(plant.cell),
        "task_dimension": plant.n_task,
        "pose_layout": POSE_LAYOUT,
        **(metadata or {}),
    }
    if options.mode == "sampled":
        assert options.rate is not None
        for message in spatial_sampled_data_warnings(plant, controller, Y0, options):
            meta["warnings"].append(message)
            warnings.warn(message, SampledDataWarning, stacklevel=3)
    elif plant.sensor_noise.random:
        message = continuous_noise_warning(plant.sensor_noise.rate, options.t_final)
        meta["warnings"].append(message)
        warnings.warn(message, SensorNoiseWarning, stacklevel=3)
    return _run(loop, Y0, options, meta, run_spatial_sampled)


def _loop_state(plant: Any, controller: Controller, nz: int, y0: Array) -> Array:
    """``[y0, z0]``: the plant state and the controller's initial state from the first readings.

    Raises:
        ParameterError: The controller's initial state is not of shape ``(nz,)``.
    """
    mech0 = plant.mechanics(0.0, y0)
    z0 = np.asarray(controller.initial_state(plant.measure(0.0, y0, mech0)), dtype=float)
    if z0.shape != (nz,):
        raise ParameterError(
            f"controller {controller.name!r} returned an initial state of shape {z0.shape}, "
            f"expected ({nz},)"
        )
    return np.concatenate([y0, z0])


def _run(
    loop: Any,
    Y0: Array,
    options: SimulationOptions,
    meta: dict[str, Any],
    run_sampled: Callable[..., None],
) -> SimulationResult:
    """Integrate ``loop`` (planar or spatial) from ``Y0``; the result, or the failure with it.

    Continuous time through the solver, sampled data through ``run_sampled``; a
    :class:`SimulationError` gets the partial run as its ``.result`` (with
    ``meta["failure"]``) and is raised again.
    """
    start = _time.perf_counter()
    progress = _Progress(options)
    try:
        if options.mode == "continuous":
            _run_continuous(loop, Y0, options, progress)
        else:
            run_sampled(loop, Y0, options, progress)
    except SimulationError as exc:
        progress.close()
        meta.update(_finish(loop, start, "failed"))
        meta["failure"] = {
            "kind": exc.kind,
            "message": str(exc),
            "time_s": float(exc.time),
            "quantity": exc.quantity,
        }
        exc.result = _with_limit_check(loop.result(meta))
        raise
    progress.close()
    meta.update(_finish(loop, start, "completed"))
    return _with_limit_check(loop.result(meta))


def _with_limit_check(result: SimulationResult) -> SimulationResult:
    """``result`` with ``metadata["joint_limit_violation"]`` set; warn if a joint left its limits.

    See :mod:`~qbss_pin.simulation.joint_limits` for why a violation warns and does not stop.
    """
    violation = first_violation(result.t, result.q, result.metadata["joint_limits"])
    result.metadata["joint_limit_violation"] = violation
    if violation is not None:
        message = violation_message(violation)
        result.metadata["warnings"].append(message)
        warnings.warn(message, JointLimitWarning, stacklevel=4)  # past _run
    return result


def _finish(loop: _Loop, start: float, status: str) -> dict[str, Any]:
    return {
        "status": status,
        "wall_time_s": _time.perf_counter() - start,
        "rhs_evaluations": loop.n_rhs,
        "smallest_step_s": loop.smallest_step if math.isfinite(loop.smallest_step) else None,
        "jacobian_evaluations": loop.n_jac,
    }

    # samples already include t_final when it is a multiple of the period
