"""Stability tools: frozen-time eigenvalues, adaptation-gain and sampled-data ``K_I`` limits.

Three questions about a scenario's closed loop (plant + adaptive controller), each answered
twice, once by a cheap linear prediction and once by short simulations:

1. **Frozen-time eigenvalues** (:func:`frozen_time_eigenvalues`): the eigenvalues of the
   structured Jacobian of the continuous-time loop
   (:meth:`qbss_pin.simulation.loop._Loop.jacobian`,
   12 plant states + the controller's states) at states along the simulated path, time frozen.
   A pair in the right half-plane means the loop is locally unstable there.
2. **Largest stable adaptation gain** ``Gamma_sigma^-1`` (:func:`predicted_adaptation_gain_limit`,
   by bisection on the frozen-time eigenvalues at ``t = 0`` and at the end of the horizon,
   and :func:`largest_stable_adaptation_gain`, by bisection on short simulated runs). With the
   basis input ``s = t / T_f`` the regressor is a unit vector of the basis at both ends of the
   run (the first function at ``t = 0``, the last at ``t = T_f``): ``|Z|^2 = 3`` for the three
   stacked copies, its largest value, against ``|Z|^2`` down to about 0.5 in between. So the
   two ends are where the adaptation is most aggressive and the frozen-time test most
   demanding. (For the time and phase inputs the three stacked copies are equal, so the
   effective gain of each basis function is 3 times ``Gamma_sigma^-1``; docs/fidelity.md.)
3. **Largest stable internal-force gain** ``K_I`` of the sampled-data loop at a rate
   (:func:`largest_stable_internal_gain`, by bisection on the spectral radius of the
   linearised one-sample map, :func:`~qbss_pin.simulation.sampled.sampled_loop_spectral_radius`;
   :func:`sampled_run_is_stable` confirms with a short sampled run). For a spatial cell
   the internal-wrench loop's closed-form one-sample map instead
   (:func:`spatial_sampled_verdict`, :func:`spatial_largest_stable_internal_gain`,
   :func:`spatial_largest_stable_force_gain_scale`).

Short runs keep the scenario's horizon ``T_f`` in the regressor (the basis input
``s = t / T_f`` must not change with the run length): the controller is built from the full
scenario and only the simulated horizon is shortened.

:func:`stability_report` gathers all of it for ``qbss-pin stability`` (registered by
:func:`register_cli`) and draws ``stability.png``. ``docs/stability.md`` explains the numbers
on the default cell (why the paper's ``Gamma_sigma = 1e-5 I`` fails there: the motor
inductance).
"""

from __future__ import annotations

import json
import math
import warnings
from collections.abc import Callable, Mapping, Sequence
from dataclasses import replace
from pathlib import Path
from typing import Any

import numpy as np
from numpy.typing import ArrayLike, NDArray

from qbss_pin.control.controller import Controller
from qbss_pin.control.gains import GainConditionWarning
from qbss_pin.control.internal_force import (
    DigitalInternalWrenchLaw,
    internal_wrench_sample_matrix,
    spectral_radius,
)
from qbss_pin.errors import QbssPinError, SimulationError
from qbss_pin.model.cooperative_cell import CooperativeCell
from qbss_pin.model.spatial_arm import pose_placement
from qbss_pin.plant.cooperative_plant import N_STATES, CooperativePlant
from qbss_pin.simulation.engine import simulate
from qbss_pin.simulation.loop import _Loop
from qbss_pin.simulation.options import SampledDataWarning, SimulationOptions
from qbss_pin.simulation.sampled import UNSTABLE_GROWTH_RATE, sampled_loop_spectral_radius
from qbss_pin.studies.builders import (
    build_cell,
    build_controller,
    build_internal_force_law,
    build_plant,
    build_trajectory,
    initial_plant_state,
    simulation_options,
)
from qbss_pin.studies.scenario import CONTROLLERS, Scenario, with_horizon, with_values
from qbss_pin.studies.study import simulate_scenario
from qbss_pin.utils.arguments import checked_arguments
from qbss_pin.utils.atomic_io import atomic_path, write_text_atomic

Array = NDArray[np.float64]
ComplexArray = NDArray[np.complex128]

#: Max real part [1/s] of the frozen-time eigenvalues above which the loop counts as
#: unstable. The adaptive weights give many neutral eigenvalues (real parts ~1e-14 1/s);
#: the instability of section 9 of DESIGN.md grows at tens to hundreds of 1/s.
GROWTH_THRESHOLD = 1e-3
#: Eigenvalues with modulus below this [1/s] are neutral (adaptive weights) in summaries.
NEUTRAL_MODULUS = 1e-6
#: Default peak armature current [A] above which a completed short run counts as unbounded.
CURRENT_BOUND = 200.0
#: Default adaptation gains of the report's eigenvalue plots and tables.
REPORT_GAINS = (1e3, 3e3, 1e4, 3e4, 1e5)


class StabilityError(QbssPinError):
    """A stability question cannot be answered (bad bracket, no stable reference run)."""


# ---------------------------------------------------------------------- building blocks
def _set_learning_rate(scenario: Scenario, name: str, gain: float) -> Scenario:
    """``scenario`` with the adaptation gain (``1 / learning_rate``) of ``name`` set."""
    if not (math.isfinite(gain) and gain > 0):
        raise StabilityError(f"adaptation gain {gain!r} must be finite and > 0")
    rates = replace(scenario.adaptation.learning_rate, **{name.replace("-", "_"): 1.0 / gain})
    return replace(scenario, adaptation=replace(scenario.adaptation, learning_rate=rates))


def _check_name(name: str) -> None:
    if name not in CONTROLLERS:
        raise StabilityError(f"unknown controller {name!r}; valid: {', '.join(CONTROLLERS)}")


def scenario_adaptation_gain(scenario: Scenario, name: str) -> float:
    """The adaptation gain ``Gamma_sigma^-1`` of controller ``name`` in ``scenario``."""
    _check_name(name)
    return 1.0 / scenario.adaptation.learning_rate.for_controller(name)


def closed_loop(
    scenario: Scenario,
    name: str,
    adaptation_gain: float | None = None,
    k_internal: float | None = None,
    cell: CooperativeCell | None = None,
) -> tuple[CooperativePlant, Controller, Array]:
    """Plant, controller and initial loop state ``Y0`` (plant + controller) of a scenario.

    Args:
        scenario: The study settings (its horizon sets the regressor's ``T_f``).
        name: ``full``, ``observer`` or ``full-filtered``.
        adaptation_gain: ``Gamma_sigma^-1`` (default: the scenario's).
        k_internal: ``K_I`` (default: the scenario's).
        cell: Use this cell instead of the scenario's (e.g. modified motors).

    Returns:
        ``(plant, controller, Y0)``.
    """
    _check_name(name)
    if adaptation_gain is not None:
        scenario = _set_learning_rate(scenario, name, adaptation_gain)
    if k_internal is not None:
        scenario = replace(scenario, gains=replace(scenario.gains, k_internal=float(k_internal)))
    cell = cell if cell is not None else build_cell(scenario)
    plant = build_plant(scenario, cell)
    controller = build_controller(name, scenario, cell)
    y0 = initial_plant_state(scenario, plant)
    z0 = np.asarray(controller.initial_state(plant.measure(0.0, y0, plant.mechanics(0.0, y0))))
    return plant, controller, np.concatenate([y0, z0])


def _short_run(
    scenario: Scenario,
    name: str,
    horizon: float,
    adaptation_gain: float | None = None,
    k_internal: float | None = None,
    cell: CooperativeCell | None = None,
    rate: float | None = None,
) -> tuple[bool, float | None, Any]:
    """Simulate ``horizon`` seconds (continuous, or sampled at ``rate``); keep ``T_f``.

    Returns:
        ``(completed, failure_time, result)``; ``failure_time`` [s] is ``None`` if completed.
    """
    plant, controller, Y0 = closed_loop(scenario, name, adaptation_gain, k_internal, cell)
    options = replace(simulation_options(scenario, progress=False), t_final=horizon)
    if rate is not None:
        options = replace(options, mode="sampled", rate=float(rate))
    try:
        with warnings.catch_warnings():
            warnings.simplefilter("ignore", SampledDataWarning)
            result = simulate(plant, controller, Y0[:N_STATES], options)
    except SimulationError as exc:
        return False, float(exc.time), exc.result
    return True, None, result


def max_real_part(eigenvalues: ArrayLike) -> Array | float:
    """Largest real part [1/s] over the last axis (one value per frozen time)."""
    ev = np.asarray(eigenvalues)
    out = ev.real.max(axis=-1)
    return float(out) if np.ndim(out) == 0 else out


def dominant_eigenvalue(eigenvalues: ArrayLike, neutral: float = NEUTRAL_MODULUS) -> complex:
    """The non-neutral eigenvalue (modulus > ``neutral`` [1/s]) with the largest real part."""
    ev = np.ravel(np.asarray(eigenvalues))
    ev = ev[np.abs(ev) > neutral]
    if ev.size == 0:
        return 0j
    return complex(ev[np.argmax(ev.real)])


def _jacobian_eigenvalues(plant: CooperativePlant, controller: Controller, t: float, Y: Array):
    loop = _Loop(plant, controller, SimulationOptions())
    return np.linalg.eigvals(loop.jacobian(float(t), np.asarray(Y, dtype=float)))


# ---------------------------------------------------------------------- frozen time
def frozen_time_eigenvalues(
    scenario: Scenario,
    controller_name: str,
    times: ArrayLike | None = None,
    adaptation_gain: float | None = None,
    reference_gain: float | None = None,
    cell: CooperativeCell | None = None,
) -> tuple[Array, ComplexArray]:
    """Frozen-time eigenvalues of the continuous-time closed loop along the simulated path.

    The loop (12 plant states + controller states) is linearised with its structured
    Jacobian at ``(t_k, Y(t_k))``, time frozen. The states ``Y(t_k)`` come from a
    simulation of the scenario at ``adaptation_gain`` up to ``max(times)``: the loop is
    linearised where it actually goes, not at a made-up state on the desired path (the
    object starts off the path, with a transient). At ``t = 0`` the state is the scenario's
    initial state (at rest, holding currents) whatever the gain.

    When the run at ``adaptation_gain`` diverges before ``max(times)`` there is no state to
    linearise at; the states then come from a run at ``reference_gain`` (default: the
    scenario's gain for this controller) along the same path, and only the gain in the
    Jacobian is swapped to ``adaptation_gain``. That answers "is the loop at this gain
    stable near the path the stable loop follows", which is the frozen-time question; the
    weights of the reference run differ from those the divergent run would have had, a
    second-order effect next to the gain.

    Args:
        scenario: The study settings.
        controller_name: ``full``, ``observer`` or ``full-filtered``.
        times: Frozen times [s] (default: 0, 0.1, ..., 1 s, clipped to the horizon).
        adaptation_gain: ``Gamma_sigma^-1`` (default: the scenario's).
        reference_gain: Gain of the fallback run (default: the scenario's).
        cell: Use this cell instead of the scenario's.

    Returns:
        ``(times, eigenvalues)``: times (n,) [s] and all eigenvalues (n, n_states) [1/s]
        (including the fast internal-force modes near ``-5e5 1/s`` and the neutral weights).

    Raises:
        StabilityError: Neither run reaches ``max(times)``.
    """
    _check_name(controller_name)
    horizon = scenario.simulation.horizon
    if times is None:
        times = np.linspace(0.0, min(1.0, horizon), 11)
    t = np.atleast_1d(np.asarray(times, dtype=float))
    if t.size == 0 or np.any(t < 0) or np.any(t > horizon):
        raise StabilityError(f"times must lie in [0, {horizon:g}] s (the scenario's horizon)")
    gain = scenario_adaptation_gain(scenario, controller_name)
    gain = gain if adaptation_gain is None else float(adaptation_gain)
    plant, controller, Y0 = closed_loop(scenario, controller_name, gain, cell=cell)
    t_end = float(t.max())
    states = np.tile(Y0, (t.size, 1))
    if t_end > 0:
        gains = [gain, reference_gain or scenario_adaptation_gain(scenario, controller_name)]
        for g in gains:
            ok, _, result = _short_run(scenario, controller_name, t_end, g, cell=cell)
            if ok:
                break
        else:
            raise StabilityError(
                f"{controller_name}: neither the run at gain {gains[0]:g} nor the reference "
                f"run at {gains[1]:g} reaches t = {t_end:g} s; pass a stable reference_gain"
            )
        recorded = np.hstack([result.x_o, result.xd_o, result.currents, result.controller_states])
        for j in range(recorded.shape[1]):
            states[:, j] = np.interp(t, result.t, recorded[:, j])
    eigenvalues = np.array(
        [_jacobian_eigenvalues(plant, controller, tk, Yk) for tk, Yk in zip(t, states, strict=True)]
    )
    return t, eigenvalues


def initial_max_real_part(
    scenario: Scenario,
    controller_name: str,
    adaptation_gain: float,
    cell: CooperativeCell | None = None,
) -> float:
    """Max real part [1/s] of the frozen-time eigenvalues at ``t = 0`` (no simulation)."""
    plant, controller, Y0 = closed_loop(scenario, controller_name, adaptation_gain, cell=cell)
    return float(max_real_part(_jacobian_eigenvalues(plant, controller, 0.0, Y0)))


# ---------------------------------------------------------------------- bisection
def _log_bisect(is_stable: Callable[[float], bool], low: float, high: float, tol: float, what: str):
    """Largest stable value in ``[low, high]`` by bisection on a log scale.

    Returns ``high`` when it is stable (no limit in the bracket); raises when ``low`` is not.
    Stops when ``high / low < 1 + tol`` and returns the stable end.
    """
    if not (0 < low < high and math.isfinite(high)):
        raise StabilityError(f"{what}: need 0 < low < high, got low = {low!r}, high = {high!r}")
    if not is_stable(low):
        raise StabilityError(f"{what}: already unstable at the lower end {low:g}; lower it")
    if is_stable(high):
        return float(high)
    while high / low > 1.0 + tol:
        mid = math.sqrt(low * high)
        if is_stable(mid):
            low = mid
        else:
            high = mid
    return float(low)


def end_of_run_state(
    scenario: Scenario,
    controller_name: str,
    reference_gain: float | None = None,
    cell: CooperativeCell | None = None,
) -> tuple[float, Array]:
    """``(T, Y(T))`` at the end of the scenario's horizon, from a run at ``reference_gain``.

    The loop state (12 plant states + the controller's) where the frozen-time test at the
    end of the run linearises. With the time input the regressor returns at ``t = T_f`` to a
    unit vector of the basis (its last function, ``|Z|^2 = 3`` for the three stacked bases,
    as at ``t = 0``), so the end of the horizon is as demanding as the start.

    Raises:
        StabilityError: The reference run (default: the scenario's gain) diverges.
    """
    gain = reference_gain or scenario_adaptation_gain(scenario, controller_name)
    horizon = scenario.simulation.horizon
    ok, failure, result = _short_run(scenario, controller_name, horizon, gain, cell=cell)
    if not ok:
        raise StabilityError(
            f"{controller_name}: the reference run at gain {gain:g} diverges at "
            f"{failure:g} s, before the end of the horizon {horizon:g} s; pass a stable "
            "reference_gain"
        )
    last = np.hstack(
        [result.x_o[-1], result.xd_o[-1], result.currents[-1], result.controller_states[-1]]
    )
    return float(result.t[-1]), last


def end_max_real_part(
    scenario: Scenario,
    controller_name: str,
    adaptation_gain: float,
    end_state: tuple[float, Array],
    cell: CooperativeCell | None = None,
) -> float:
    """Max real part [1/s] of the frozen-time eigenvalues at ``end_state`` with this gain.

    Args:
        scenario: The study settings.
        controller_name: ``full``, ``observer`` or ``full-filtered``.
        adaptation_gain: ``Gamma_sigma^-1`` of the Jacobian.
        end_state: ``(T, Y(T))`` of :func:`end_of_run_state`.
        cell: Use this cell instead of the scenario's.
    """
    plant, controller, _ = closed_loop(scenario, controller_name, adaptation_gain, cell=cell)
    t_end, Y_end = end_state
    return float(max_real_part(_jacobian_eigenvalues(plant, controller, t_end, Y_end)))


def predicted_adaptation_gain_limit(
    scenario: Scenario,
    controller_name: str,
    low: float = 1e2,
    high: float = 1e6,
    tol: float = 0.01,
    threshold: float = GROWTH_THRESHOLD,
    cell: CooperativeCell | None = None,
    whole_run: bool = True,
    reference_gain: float | None = None,
) -> float:
    """Adaptation gain where the frozen-time eigenvalues leave the left half-plane.

    Bisection (log scale) on ``max Re lambda(J(t, Y(t); gain)) > threshold`` at the two
    times where the time input's regressor is a unit vector of the basis, and the adaptation
    at its most aggressive: ``t = 0`` (the initial state) and, with ``whole_run``, the end of
    the horizon ``t = T_f`` (the state of a run at ``reference_gain``,
    :func:`end_of_run_state`; one simulation, then one Jacobian per step).

    Args:
        scenario: The study settings.
        controller_name: ``full``, ``observer`` or ``full-filtered``.
        low: Lower end of the bracket (must be stable).
        high: Upper end; returned when it is still stable.
        tol: Relative width of the final bracket.
        threshold: Growth rate [1/s] counted as unstable.
        cell: Use this cell instead of the scenario's.
        whole_run: Also test the end of the horizon (``False``: ``t = 0`` only).
        reference_gain: Gain of the run that gives the end state (default: the scenario's).

    Returns:
        The largest gain found stable.
    """
    end = end_of_run_state(scenario, controller_name, reference_gain, cell) if whole_run else None

    def is_stable(g: float) -> bool:
        if initial_max_real_part(scenario, controller_name, g, cell) > threshold:
            return False
        return (
            end is None or end_max_real_part(scenario, controller_name, g, end, cell) <= threshold
        )

    return _log_bisect(is_stable, low, high, tol, f"frozen-time prediction for {controller_name}")


def adaptation_run_is_stable(
    scenario: Scenario,
    controller_name: str,
    adaptation_gain: float,
    horizon: float = 1.0,
    current_bound: float = CURRENT_BOUND,
    cell: CooperativeCell | None = None,
) -> bool:
    """A short continuous run completes (no :class:`SimulationError`) with currents bounded.

    Args:
        scenario: The study settings (``T_f`` of the regressor kept).
        controller_name: ``full``, ``observer`` or ``full-filtered``.
        adaptation_gain: ``Gamma_sigma^-1``.
        horizon: Simulated time [s].
        current_bound: Largest peak armature current [A] of a bounded run.
        cell: Use this cell instead of the scenario's.
    """
    ok, _, result = _short_run(scenario, controller_name, horizon, adaptation_gain, cell=cell)
    return ok and float(np.max(np.abs(result.currents))) <= current_bound


def largest_stable_adaptation_gain(
    scenario: Scenario,
    controller_name: str,
    low: float = 1e2,
    high: float = 1e6,
    horizon: float = 1.0,
    tol: float = 0.05,
    current_bound: float = CURRENT_BOUND,
    cell: CooperativeCell | None = None,
) -> float:
    """Largest adaptation gain whose short run stays bounded, by bisection (log scale).

    "Stable" is :func:`adaptation_run_is_stable`: the run of ``horizon`` seconds completes
    without a :class:`~qbss_pin.errors.SimulationError` and its peak current stays below
    ``current_bound``. Compare with :func:`predicted_adaptation_gain_limit` (frozen time).

    Args:
        scenario: The study settings.
        controller_name: ``full``, ``observer`` or ``full-filtered``.
        low: Lower end of the bracket (must be stable).
        high: Upper end; returned when it is still stable.
        horizon: Length of each run [s].
        tol: Relative width of the final bracket.
        current_bound: Peak current [A] of a bounded run.
        cell: Use this cell instead of the scenario's.

    Returns:
        The largest gain found stable.
    """
    return _log_bisect(
        lambda g: adaptation_run_is_stable(
            scenario, controller_name, g, horizon, current_bound, cell
        ),
        low,
        high,
        tol,
        f"simulated limit for {controller_name}",
    )


# ---------------------------------------------------------------------- sampled data
def continuous_twin(scenario: Scenario) -> Scenario:
    """The scenario in continuous time: no rate, no delay, the paper's (18).

    A sampled scenario's continuous-time questions (frozen-time eigenvalues, the adaptation
    gain limits of the continuous loop) are asked of this twin. With the digital
    internal-force law, whose gains are designed for a rate, the twin takes (18) at the
    continuous study's ``K_I = 100``; with the paper's law it keeps the scenario's ``K_I``.
    A continuous scenario is returned as it is.
    """
    sim, g = scenario.simulation, scenario.gains
    if sim.mode == "continuous":
        return scenario
    k_internal = 100.0 if g.internal_force_law == "digital" else g.k_internal
    return replace(
        scenario,
        simulation=replace(sim, mode="continuous", rate=None, delay_samples=0),
        gains=replace(
            g,
            internal_force_law="paper",
            k_internal=k_internal,
            internal_force_kp=None,
            internal_force_ki=None,
            internal_force_kii=None,
        ),
    )


def _sampled_scenario(
    scenario: Scenario,
    rate: float | None = None,
    delay: int | None = None,
    force_gain_scale: float | None = None,
) -> Scenario:
    """``scenario`` sampled at ``rate`` [Hz] with ``delay`` samples; digital gains scaled.

    ``force_gain_scale`` multiplies the digital internal-force law's gains (those of the file,
    or the design for this rate and delay) and writes them into the scenario.
    """
    sim = scenario.simulation
    rate = sim.rate if rate is None else float(rate)
    if rate is None:
        raise StabilityError("a sampled-data question needs a rate; pass rate (Hz)")
    delay = sim.delay_samples if delay is None else int(delay)
    values: dict[str, Any] = {
        "simulation.mode": "sampled",
        "simulation.rate": rate,
        "simulation.delay_samples": delay,
    }
    out = with_values(scenario, values)
    if force_gain_scale is not None:
        if out.gains.internal_force_law != "digital":
            raise StabilityError(
                "force_gain_scale needs gains.internal_force_law = 'digital' in the scenario"
            )
        law = build_internal_force_law(out, build_cell(out))
        assert law is not None
        c = float(force_gain_scale)
        out = with_values(
            out,
            {
                "gains.internal_force_kp": c * law.k_p,
                "gains.internal_force_ki": c * law.k_i,
                "gains.internal_force_kii": c * law.k_ii,
            },
        )
    return out


def sampled_growth_rate(
    scenario: Scenario,
    controller_name: str,
    rate: float,
    k_internal: float | None = None,
    substep: float = 2.5e-4,
    delay: int | None = None,
    adaptation_gain: float | None = None,
    force_gain_scale: float | None = None,
) -> float:
    """Growth rate ``rate * ln(rho)`` [1/s] of the linearised one-sample map at the start.

    Args:
        scenario: The study settings (continuous or sampled).
        controller_name: ``full``, ``observer`` or ``full-filtered``.
        rate: Controller rate [Hz].
        k_internal: ``K_I`` of the paper's law (18) (default: the scenario's).
        substep: RK4 plant step in the one-sample map [s].
        delay: Samples of computation delay (default: the scenario's ``delay_samples``).
        adaptation_gain: ``Gamma_sigma^-1`` (default: the scenario's).
        force_gain_scale: Scale of the digital internal-force law's gains (default 1).
    """
    if delay is not None or force_gain_scale is not None or scenario.simulation.rate:
        scenario = _sampled_scenario(scenario, rate, delay, force_gain_scale)
    plant, controller, Y0 = closed_loop(scenario, controller_name, adaptation_gain, k_internal)
    d = scenario.simulation.delay_samples
    radius = sampled_loop_spectral_radius(plant, controller, Y0, rate, substep, delay_samples=d)
    return float(rate * math.log(radius))


def largest_stable_internal_gain(
    scenario: Scenario,
    controller_name: str,
    rate: float,
    low: float = 1e-2,
    high: float = 1e3,
    tol: float = 0.02,
    substep: float = 2.5e-4,
    delay: int | None = None,
) -> float:
    """Largest ``K_I`` of the paper's (18) for which the sampled-data loop is predicted stable.

    Bisection (log scale) on the spectral radius ``rho`` of the linearised one-sample map
    (zero-order hold, RK4 plant, Euler controller, ``delay`` samples of computation delay)
    at the initial state: unstable when ``rate * ln(rho)`` exceeds
    :data:`~qbss_pin.simulation.sampled.UNSTABLE_GROWTH_RATE` (the threshold of the
    simulator's pre-run warning). Confirm with :func:`sampled_run_is_stable`.

    Args:
        scenario: The study settings (adaptation gain as in the scenario; a digital law is
            replaced by (18) here).
        controller_name: ``full``, ``observer`` or ``full-filtered``.
        rate: Controller rate [Hz].
        low: Lower end of the ``K_I`` bracket (must be stable).
        high: Upper end; returned when it is still stable.
        tol: Relative width of the final bracket.
        substep: RK4 plant step in the one-sample map [s].
        delay: Samples of computation delay (default: the scenario's).

    Returns:
        The largest ``K_I`` found stable.
    """
    paper_law = with_values(scenario, {"gains.internal_force_law": "paper"})
    return _log_bisect(
        lambda k: (
            sampled_growth_rate(paper_law, controller_name, rate, k, substep, delay)
            <= UNSTABLE_GROWTH_RATE
        ),
        low,
        high,
        tol,
        f"sampled-data K_I limit for {controller_name} at {rate:g} Hz",
    )


def _largest_stable_sampled(
    scenario: Scenario,
    controller_name: str,
    rate: float | None,
    delay: int | None,
    substep: float,
    parameter: str,
    low: float,
    high: float,
    tol: float,
    what: str,
) -> float:
    """Largest ``parameter`` (a keyword of :func:`sampled_growth_rate`) of a stable sampled loop."""
    rate = float(rate if rate is not None else scenario.simulation.rate or 0.0)
    if not rate > 0:
        raise StabilityError("a sampled-data question needs a rate; pass rate (Hz)")

    def stable(value: float) -> bool:
        growth = sampled_growth_rate(
            scenario, controller_name, rate, substep=substep, delay=delay, **{parameter: value}
        )
        return growth <= UNSTABLE_GROWTH_RATE

    return _log_bisect(stable, low, high, tol, f"{what} for {controller_name} at {rate:g} Hz")


def largest_stable_force_gain_scale(
    scenario: Scenario,
    controller_name: str,
    rate: float | None = None,
    delay: int | None = None,
    low: float = 0.05,
    high: float = 20.0,
    tol: float = 0.02,
    substep: float = 2.5e-4,
) -> float:
    """Largest factor on the digital internal-force law's gains that keeps the loop stable.

    The gains are the scenario's (or the one-sample design for ``rate`` and ``delay``), all
    three multiplied by the factor; bisection (log scale) on the spectral radius of the
    linearised one-sample map of the whole loop, as :func:`largest_stable_internal_gain`.
    A factor of 1 is the design; the margin to the limit is its gain margin.

    Args:
        scenario: The study settings, with ``gains.internal_force_law = "digital"``.
        controller_name: ``full``, ``observer`` or ``full-filtered``.
        rate: Controller rate [Hz] (default: the scenario's).
        delay: Samples of computation delay (default: the scenario's).
        low: Lower end of the bracket (must be stable).
        high: Upper end; returned when it is still stable.
        tol: Relative width of the final bracket.
        substep: RK4 plant step in the one-sample map [s].

    Returns:
        The largest stable factor found.
    """
    return _largest_stable_sampled(
        scenario, controller_name, rate, delay, substep, "force_gain_scale", low, high, tol,
        "digital internal-force gain limit",
    )  # fmt: skip


def lowest_stable_rate(
    scenario: Scenario,
    controller_name: str,
    delay: int | None = None,
    low: float = 50.0,
    high: float = 1e4,
    tol: float = 0.02,
    substep: float = 2.5e-4,
) -> float:
    """Lowest controller rate [Hz] at which the scenario's gains are predicted stable.

    The gains are kept as they are at the scenario's own rate (a digital law's designed gains
    are fixed there, not redesigned per rate); bisection (log scale) on the spectral radius of
    the linearised one-sample map. Raises when even ``high`` is unstable.

    Args:
        scenario: The study settings (sampled, with its rate).
        controller_name: ``full``, ``observer`` or ``full-filtered``.
        delay: Samples of computation delay (default: the scenario's).
        low: Lower end of the rate bracket [Hz]; returned when it is still stable.
        high: Upper end [Hz] (must be stable).
        tol: Relative width of the final bracket.
        substep: RK4 plant step in the one-sample map [s].
    """
    fixed = scenario
    if scenario.gains.internal_force_law == "digital":
        fixed = _sampled_scenario(scenario, delay=delay, force_gain_scale=1.0)

    def unstable(inverse_rate: float) -> bool:
        rate = 1.0 / inverse_rate
        growth = sampled_growth_rate(fixed, controller_name, rate, substep=substep, delay=delay)
        return growth > UNSTABLE_GROWTH_RATE

    # the longest stable period by bisection on 1 / rate
    return 1.0 / _log_bisect(
        lambda period: not unstable(period),
        1.0 / high,
        1.0 / low,
        tol,
        f"lowest stable rate for {controller_name}",
    )


def largest_stable_sampled_adaptation_gain(
    scenario: Scenario,
    controller_name: str,
    rate: float | None = None,
    delay: int | None = None,
    low: float = 1e2,
    high: float = 1e7,
    tol: float = 0.02,
    substep: float = 2.5e-4,
) -> float:
    """Largest adaptation gain ``Gamma_sigma^-1`` whose sampled-data loop is predicted stable.

    Bisection (log scale) on the spectral radius of the linearised one-sample map at the
    initial state, at ``rate`` [Hz] and ``delay`` samples (defaults: the scenario's). A
    computation delay lowers the limit of the filtered laws well below the continuous one.
    """
    return _largest_stable_sampled(
        scenario, controller_name, rate, delay, substep, "adaptation_gain", low, high, tol,
        "sampled adaptation-gain limit",
    )  # fmt: skip


def sampled_run_is_stable(
    scenario: Scenario,
    controller_name: str,
    rate: float,
    k_internal: float,
    horizon: float = 0.2,
    current_bound: float = CURRENT_BOUND,
) -> bool:
    """A short sampled-data run at ``rate`` [Hz] with ``K_I = k_internal`` stays bounded.

    Bounded: completes without a :class:`~qbss_pin.errors.SimulationError` over ``horizon``
    [s] and the peak current stays below ``current_bound`` [A].
    """
    ok, _, result = _short_run(scenario, controller_name, horizon, k_internal=k_internal, rate=rate)
    return ok and float(np.max(np.abs(result.currents))) <= current_bound


def force_gain_run_is_stable(
    scenario: Scenario,
    controller_name: str,
    force_gain_scale: float,
    rate: float | None = None,
    delay: int | None = None,
    horizon: float = 0.3,
    current_bound: float = CURRENT_BOUND,
) -> bool:
    """A short sampled run with the digital law's gains times ``force_gain_scale`` stays bounded.

    Bounded as :func:`sampled_run_is_stable`: completes over ``horizon`` [s] without a
    :class:`~qbss_pin.errors.SimulationError`, peak current below ``current_bound`` [A].
    """
    sampled = _sampled_scenario(scenario, rate, delay, force_gain_scale)
    ok, _, result = _short_run(sampled, controller_name, horizon)
    return ok and float(np.max(np.abs(result.currents))) <= current_bound


def simulated_force_gain_scale_limit(
    scenario: Scenario,
    controller_name: str,
    rate: float | None = None,
    delay: int | None = None,
    low: float = 0.5,
    high: float = 20.0,
    tol: float = 0.05,
    horizon: float = 0.3,
) -> float:
    """:func:`largest_stable_force_gain_scale` found by bisection on short runs instead."""
    return _log_bisect(
        lambda c: force_gain_run_is_stable(scenario, controller_name, c, rate, delay, horizon),
        low,
        high,
        tol,
        f"simulated digital internal-force gain limit for {controller_name}",
    )


# ---------------------------------------------------------------------- report
# ---------------------------------------------------------------------- spatial cells
def _spatial_radius(
    controller: Any,
    rate: float,
    delay: int,
    pose: Any,
    q: ArrayLike | None,
    law: DigitalInternalWrenchLaw | None,
    k_internal: ArrayLike,
) -> float:
    """Spectral radius of the closed-form internal-wrench map of a spatial controller's cell."""
    if pose is None:
        pose = pose_placement(controller.trajectory.evaluate(0.0)[0])
    M = internal_wrench_sample_matrix(controller.cell, pose, rate, delay, law, k_internal, q)
    return spectral_radius(M)


def spatial_sampled_verdict(
    controller: Any,
    rate: float,
    delay: int = 0,
    pose: Any | None = None,
    q: ArrayLike | None = None,
) -> dict[str, Any]:
    """The sampled-data verdict of a spatial controller's internal-wrench loop.

    From the closed-form one-sample map of
    :func:`~qbss_pin.control.internal_force.internal_wrench_sample_matrix` (motor lag, the
    cell's exact torque-to-wrench sensitivity at ``pose``, the law, ``delay`` queued
    voltages): the spectral radius, the growth rate ``rate ln(radius)`` [1/s] and the verdict
    with the threshold of the simulator's pre-run warning
    (:data:`~qbss_pin.simulation.sampled.UNSTABLE_GROWTH_RATE`), and the margin: for (18) the
    largest stable ``K_I`` (both blocks together, :func:`spatial_largest_stable_internal_gain`),
    for the digital law the largest stable factor on its gains
    (:func:`spatial_largest_stable_force_gain_scale`).

    Args:
        controller: A spatial adaptive controller
            (:class:`~qbss_pin.control.spatial_adaptive_controller.SpatialAdaptiveController`).
        rate: Controller rate [Hz].
        delay: Samples of computation delay.
        pose: Where to linearise (default: the desired pose at ``t = 0``).
        q: Joint angles there [rad] (default: the cell's IK).

    Returns:
        ``law`` (``"paper"`` / ``"digital"``), ``rate``, ``delay``, ``spectral_radius``,
        ``growth_rate`` [1/s], ``stable``, and ``largest_stable_k_internal`` or
        ``largest_stable_force_gain_scale``.

    Examples:
        >>> import qbss_pin as qp
        >>> from qbss_pin.control.internal_force import DigitalInternalWrenchLaw
        >>> from qbss_pin.control.spatial_adaptive_controller import SpatialFullStateController
        >>> from qbss_pin.control.spatial_trajectories import ConstantPlacement
        >>> from qbss_pin.model.spatial_cell_description import load_spatial_cell_description
        >>> from qbss_pin.studies.stability import spatial_sampled_verdict
        >>> described = load_spatial_cell_description("ur5-pair-spatial")
        >>> cell, path = described.build(), ConstantPlacement(described.nominal_pose)
        >>> regressor = qp.Regressor(qp.QBSSBasis(N=10), time_scale=20.0)
        >>> paper = SpatialFullStateController(cell, path, regressor)  # K_I = 100
        >>> verdict = spatial_sampled_verdict(paper, 1000.0, delay=1)
        >>> verdict["stable"], round(verdict["largest_stable_k_internal"], 3)
        (False, 0.217)
        >>> law = DigitalInternalWrenchLaw.design(cell, 1000.0, 1)
        >>> digital = SpatialFullStateController(cell, path, regressor, internal_force_law=law)
        >>> verdict = spatial_sampled_verdict(digital, 1000.0, delay=1)
        >>> verdict["stable"], round(verdict["largest_stable_force_gain_scale"], 1)
        (True, 2.9)
    """
    law = controller.internal_force_law
    k = (controller.gains.k_internal, controller.rotation_gains.k_internal)
    radius = _spatial_radius(controller, rate, delay, pose, q, law, k)
    growth = math.log(radius) * rate
    out: dict[str, Any] = {
        "law": "paper" if law is None else "digital",
        "rate": float(rate),
        "delay": int(delay),
        "spectral_radius": radius,
        "growth_rate": growth,
        "stable": bool(growth <= UNSTABLE_GROWTH_RATE),
    }
    if law is None:
        out["largest_stable_k_internal"] = spatial_largest_stable_internal_gain(
            controller, rate, delay, pose, q
        )
    else:
        out["largest_stable_force_gain_scale"] = spatial_largest_stable_force_gain_scale(
            controller, rate, delay, pose, q
        )
    return out


def spatial_largest_stable_internal_gain(
    controller: Any,
    rate: float,
    delay: int = 0,
    pose: Any | None = None,
    q: ArrayLike | None = None,
    low: float = 1e-3,
    high: float = 1e3,
    tol: float = 1e-3,
) -> float:
    """Largest ``K_I`` of (18), on forces and moments alike, with a stable sampled loop.

    Bisection (log scale) on the closed-form internal-wrench map's growth rate (see
    :func:`spatial_sampled_verdict`). With one motor on every joint the map is the planar
    channel's per internal coordinate, so this is ``(1 + a) / ((1 - a) b)`` without delay
    and ``1 / ((1 - a) b)`` with one sample (``b = K_m / (r R)``, a test checks it).
    """

    def stable(k: float) -> bool:
        radius = _spatial_radius(controller, rate, delay, pose, q, None, k)
        return math.log(radius) * rate <= UNSTABLE_GROWTH_RATE

    return _log_bisect(stable, low, high, tol, f"spatial K_I limit at {rate:g} Hz")


def spatial_largest_stable_force_gain_scale(
    controller: Any,
    rate: float,
    delay: int = 0,
    pose: Any | None = None,
    q: ArrayLike | None = None,
    low: float = 0.05,
    high: float = 20.0,
    tol: float = 1e-3,
) -> float:
    """Largest factor on the digital law's six gains (both blocks) with a stable sampled loop.

    Bisection (log scale) on the closed-form internal-wrench map's growth rate; 1 is the
    design, the factor its gain margin.

    Raises:
        StabilityError: The controller has no digital internal-force law.
    """
    law = controller.internal_force_law
    if law is None:
        raise StabilityError("the controller has the paper's (18): no digital law to scale")

    def stable(scale: float) -> bool:
        scaled = DigitalInternalWrenchLaw(
            tuple(scale * g for g in law.force_gains), tuple(scale * g for g in law.moment_gains)
        )
        radius = _spatial_radius(controller, rate, delay, pose, q, scaled, 0.0)
        return math.log(radius) * rate <= UNSTABLE_GROWTH_RATE

    return _log_bisect(stable, low, high, tol, f"spatial digital gain limit at {rate:g} Hz")


def spatial_task_input_gain(cell: Any, pose: Any, q: ArrayLike | None = None) -> Array:
    """``B`` (6 x 6): the steady response of the object's acceleration to the command ``u``.

    The tracking command ``u`` of (11)/(36) goes through (17), ``v = J_e^T G^+ u``, to steady
    torques ``tau = diag(b_j) v`` (``b_j = K_m / (r R)`` of joint ``j``, the currents settled,
    the joints at rest) and through the closed chain to ``Vdot = dVdot/dtau tau``
    (:meth:`~qbss_pin.model.spatial_cell.SpatialCell.torque_sensitivity`, exact). The paper's
    laws treat ``u`` as the object's acceleration and leave the rest to the approximator; on a
    real cell ``B`` is far from ``I``, and differently per block: on the UR5 pair the
    translation axes' gains are 0.3-0.44, the rotation axes' 2.2-8.2, so the same gains on
    both blocks make the rotation loop 5-20 times faster, which at a robot's rate (one sample
    of delay, the motors' lag) it does not survive. Scale each block's gains by it.

    Args:
        cell: A :class:`~qbss_pin.model.spatial_cell.SpatialCell` with motors.
        pose: Object pose (``pin.SE3`` or 4x4), e.g. the path's at ``t = 0``.
        q: Joint angles (n,) [rad] closing the chain at ``pose`` (default: ``cell.ik(pose)``).

    Returns:
        ``dVdot/du`` [m/s^2 or rad/s^2 per unit of ``u``], rows and columns on the task axes
        (translation, then rotation).
    """
    motors = getattr(cell, "motors", None)
    if motors is None:
        raise StabilityError("the task input gain is taken through the motors; the cell has none")
    b = np.array([m.joint_torque_per_ampere / m.resistance for m in motors])
    q = cell.ik(pose) if q is None else np.asarray(q, dtype=float)
    dV, _ = cell.torque_sensitivity(pose, q)
    return dV @ (b[:, None] * (cell.jacobian_ee_in_world(q).T @ cell.grasp_matrix_pinv(pose)))


#: Horizon [s] of the short sampled runs that find a spatial loop's adaptation-gain limit.
SPATIAL_RUN_HORIZON = 0.5


def spatial_run_holds(
    scenario: Scenario,
    controller_name: str,
    adaptation_gain: float | None = None,
    horizon: float = SPATIAL_RUN_HORIZON,
    current_bound: float = CURRENT_BOUND,
) -> bool:
    """A short run of a sampled spatial scenario stays in its linear regime.

    The whole spatial loop (tracking, observer, adaptation and internal-wrench law under the
    zero-order hold and the delay) at the adaptation gain ``Gamma_sigma^-1``: it holds when
    the run of ``horizon`` seconds completes and, over its second half, no commanded voltage
    reaches the plant's limit (without a limit: the peak current stays below
    ``current_bound`` [A]). Sampled at a robot's rate, an adaptation or tracking loop that is
    too fast for the rate grows into the voltage limit within tens of milliseconds and then
    squeezes the object with hundreds of newtons (docs/digital-control.md, "The tracking
    loop at the robot's rate"); a loop that holds stays far below it. (The one-sample map by
    finite differences, the planar cells' :func:`largest_stable_sampled_adaptation_gain`, is
    noise-limited through the spatial plant's IK; short runs are the spatial check.)

    Args:
        scenario: A spatial scenario (sampled; its regressor's ``T_f`` is kept).
        controller_name: ``full``, ``observer`` or ``full-filtered``.
        adaptation_gain: ``Gamma_sigma^-1`` (default: the scenario's).
        horizon: Simulated time [s].
        current_bound: Peak current [A] of a bounded run without a voltage limit.
    """
    _check_name(controller_name)
    if not scenario.spatial or scenario.simulation.mode != "sampled":
        raise StabilityError(
            f"spatial_run_holds needs a sampled spatial scenario; {scenario.name!r} is "
            f"{'spatial' if scenario.spatial else 'planar'} and {scenario.simulation.mode}"
        )
    if adaptation_gain is not None:
        scenario = _set_learning_rate(scenario, controller_name, adaptation_gain)
    with warnings.catch_warnings():
        warnings.simplefilter("ignore", SampledDataWarning)
        warnings.simplefilter("ignore", GainConditionWarning)
        result = simulate_scenario(
            with_horizon(scenario, horizon), controller_name, progress=False, check=False
        )
    if not result.completed:
        return False
    late = result.t >= 0.5 * horizon
    limit = scenario.plant.voltage_limit
    if limit is None:
        return float(np.max(np.abs(result.currents[late]))) <= current_bound
    return float(np.max(np.abs(result.voltage_commands[late]))) < limit


def spatial_largest_stable_adaptation_gain(
    scenario: Scenario,
    controller_name: str,
    low: float = 10.0,
    high: float = 1e7,
    horizon: float = SPATIAL_RUN_HORIZON,
    tol: float = 0.1,
) -> float:
    """Largest adaptation gain ``Gamma_sigma^-1`` whose short sampled spatial run holds.

    Bisection (log scale) on :func:`spatial_run_holds`; the scenario's gains, rate, delay and
    internal-force law are kept. With the stacked regressor (``|Z|^2 = 3`` at the ends of the
    horizon) and the rotation axes' larger input gain, this limit at a robot's rate is far
    below the continuous loop's.

    Args:
        scenario: A sampled spatial scenario.
        controller_name: ``full``, ``observer`` or ``full-filtered``.
        low: Lower end of the bracket (must hold).
        high: Upper end; returned when it still holds.
        horizon: Length of each run [s].
        tol: Relative width of the final bracket.

    Returns:
        The largest gain found to hold.
    """
    return _log_bisect(
        lambda g: spatial_run_holds(scenario, controller_name, g, horizon),
        low,
        high,
        tol,
        f"spatial sampled adaptation-gain limit for {controller_name}",
    )


def _gain_grid(low: float, high: float, n: int = 41) -> Array:
    return np.geomspace(low, high, n)


@checked_arguments
def stability_report(
    scenario: Scenario,
    out_dir: str | Path,
    controllers: Sequence[str] = CONTROLLERS,
    rate: float = 1000.0,
    gains: Sequence[float] = REPORT_GAINS,
    low: float = 1e2,
    high: float = 1e6,
    horizon: float = 1.0,
    sampled_controller: str | None = None,
    delay: int | None = None,
    reference_gains: Mapping[str, float] | float | None = None,
) -> dict[str, Any]:
    """All stability numbers of a scenario; writes ``stability.json`` and ``stability.png``.

    Args:
        scenario: The study settings.
        out_dir: Output folder (created).
        controllers: Controllers to analyse.
        rate: Controller rate [Hz] of the sampled-data ``K_I`` limit.
        gains: Adaptation gains ``1 / Gamma_sigma`` of the eigenvalue table and the
            complex-plane plot.
        low: Lower end of the adaptation-gain brackets.
        high: Upper end of the adaptation-gain brackets.
        horizon: Length of the short runs [s].
        sampled_controller: Controller of the sampled-data analysis (default: the first).
        delay: Samples of computation delay of the sampled-data analysis (default: the
            scenario's ``simulation.delay_samples``).
        reference_gains: Adaptation gain of the run whose path the frozen-time eigenvalues
            follow when the run at the scenario's own gain diverges (see
            :func:`frozen_time_eigenvalues`): one gain for every controller, or
            ``{controller: gain}``; default (and for a controller not named): the
            scenario's own gain, which must then be stable.

    Returns:
        A JSON-serialisable dict: per controller the scenario gain, the dominant frozen-time
        eigenvalue at ``t = 0`` for each of ``gains``, the max real part along the first
        second at the scenario gain, the predicted and simulated gain limits; and the
        sampled-data ``K_I`` limit of (18) at ``rate`` and ``delay`` with its two confirming
        runs; and the digital internal-force law (the scenario's, or designed for ``rate`` and
        ``delay``): its gains, the loop's growth rate, its largest stable gain factor
        (predicted and by short runs), the lowest stable rate of its gains, and the largest
        stable adaptation gain of the sampled loop.

    Examples:
        >>> import tempfile
        >>> import qbss_pin as qp
        >>> report = qp.stability_report(  # doctest: +SKIP
        ...     qp.load_scenario("paper"), tempfile.mkdtemp(), controllers=["observer"],
        ...     gains=[3000.0], low=1e3, high=1e4, horizon=0.05)  # short runs of 0.05 s
        >>> c = report["controllers"]["observer"]  # doctest: +SKIP
        >>> round(c["scenario_gain"]), c["scenario_gain_predicted_stable"]  # doctest: +SKIP
        (3000, True)
        >>> round(report["sampled"]["predicted_k_internal_limit"], 2)  # doctest: +SKIP
        0.37
    """
    for label, value in (("rate", rate), ("low", low), ("high", high), ("horizon", horizon)):
        if not (math.isfinite(value) and value > 0):  # before any run starts
            raise StabilityError(f"{label} = {value!r}: give a finite number > 0")
    out = Path(out_dir)
    if scenario.spatial:
        return _spatial_stability_report(scenario, out, controllers, rate, delay, horizon)
    sampled_scenario = scenario
    scenario = continuous_twin(scenario)  # the continuous-time questions
    report: dict[str, Any] = {
        "scenario": scenario.name,
        "continuous_twin": scenario is not sampled_scenario,
        "growth_threshold_per_s": GROWTH_THRESHOLD,
        "short_run_horizon_s": horizon,
        "current_bound_A": CURRENT_BOUND,
        "controllers": {},
    }
    curves: dict[str, tuple[Array, Array]] = {}
    spectra: dict[str, dict[float, ComplexArray]] = {}
    for name in controllers:
        _check_name(name)
        own = scenario_adaptation_gain(scenario, name)
        table = {}
        spectra[name] = {}
        for g in gains:
            plant, controller, Y0 = closed_loop(scenario, name, g)
            ev = _jacobian_eigenvalues(plant, controller, 0.0, Y0)
            spectra[name][float(g)] = ev
            lam = dominant_eigenvalue(ev)
            table[f"{g:g}"] = {"real_per_s": lam.real, "imag_per_s": abs(lam.imag)}
        grid = _gain_grid(low, high)
        curve = np.array([initial_max_real_part(scenario, name, g) for g in grid])
        curves[name] = (grid, curve)
        reference = (
            reference_gains.get(name) if isinstance(reference_gains, Mapping) else reference_gains
        )
        times, ev_path = frozen_time_eigenvalues(scenario, name, reference_gain=reference)
        predicted_start = predicted_adaptation_gain_limit(
            scenario, name, low, high, whole_run=False
        )
        predicted = predicted_adaptation_gain_limit(
            scenario, name, low, high, reference_gain=reference
        )
        simulated = largest_stable_adaptation_gain(scenario, name, low, high, horizon)
        report["controllers"][name] = {
            "scenario_gain": own,
            "predicted_gain_limit_at_t0": predicted_start,
            "reference_gain": own if reference is None else float(reference),
            "dominant_eigenvalue_at_t0": table,
            "path_times_s": times.tolist(),
            "path_max_real_part_per_s": np.asarray(max_real_part(ev_path)).tolist(),
            "predicted_gain_limit": predicted,
            "simulated_gain_limit": simulated,
            "simulated_over_predicted": simulated / predicted_start,
            "scenario_gain_predicted_stable": own <= predicted,
        }
    sampled = sampled_controller or controllers[0]
    scenario = sampled_scenario
    d = scenario.simulation.delay_samples if delay is None else int(delay)
    paper_law = with_values(
        _sampled_scenario(scenario, rate, d), {"gains.internal_force_law": "paper"}
    )
    k_pred = largest_stable_internal_gain(paper_law, sampled, rate, delay=d)
    report["sampled"] = {
        "controller": sampled,
        "rate_hz": rate,
        "delay_samples": d,
        "scenario_k_internal": scenario.gains.k_internal,
        "predicted_k_internal_limit": k_pred,
        "run_at_0.8x_stable": sampled_run_is_stable(paper_law, sampled, rate, 0.8 * k_pred),
        "run_at_1.25x_stable": sampled_run_is_stable(paper_law, sampled, rate, 1.25 * k_pred),
        "digital": digital_law_report(scenario, sampled, rate, d),
    }
    out.mkdir(parents=True, exist_ok=True)
    write_text_atomic(out / "stability.json", json.dumps(report, indent=2) + "\n")
    report["figure"] = str(_plot(out / "stability.png", spectra, curves, report))
    return report


def digital_law_report(
    scenario: Scenario, controller_name: str, rate: float, delay: int
) -> dict[str, Any]:
    """The digital internal-force law at ``rate`` [Hz] and ``delay``: gains and stability.

    The scenario's digital law when it has one at this rate and delay, else the one-sample
    design for them (:meth:`~qbss_pin.control.internal_force.DigitalInternalForceLaw.design`).
    """
    own = (
        scenario.gains.internal_force_law == "digital"
        and scenario.simulation.rate == rate
        and scenario.simulation.delay_samples == delay
    )
    digital = scenario if own else _digital_design_scenario(scenario, rate, delay)
    cell = build_cell(digital)
    law = build_internal_force_law(digital, cell)
    assert law is not None and cell.motors is not None
    growth = sampled_growth_rate(digital, controller_name, rate, delay=delay)
    scale = largest_stable_force_gain_scale(digital, controller_name, rate, delay)
    return {
        "gains": {"k_p": law.k_p, "k_i_per_s": law.k_i, "k_ii_per_s2": law.k_ii},
        "designed_here": not own or scenario.gains.internal_force_kp is None,
        "nominal_spectral_radius": law.nominal_spectral_radius(cell.motors[0], rate, delay),
        "loop_growth_rate_per_s": growth,
        "stable": growth <= UNSTABLE_GROWTH_RATE,
        "predicted_gain_scale_limit": scale,
        "simulated_gain_scale_limit": simulated_force_gain_scale_limit(
            digital, controller_name, rate, delay
        ),
        "lowest_stable_rate_hz": lowest_stable_rate(digital, controller_name, delay),
        "sampled_adaptation_gain_limit": largest_stable_sampled_adaptation_gain(
            digital, controller_name, rate, delay
        ),
    }


def _digital_design_scenario(scenario: Scenario, rate: float, delay: int) -> Scenario:
    """``scenario`` with the digital law designed for ``rate`` and ``delay`` (no own gains)."""
    values: dict[str, Any] = {
        "simulation.mode": "sampled",
        "simulation.rate": float(rate),
        "simulation.delay_samples": int(delay),
        "gains.internal_force_law": "digital",
    }
    base = replace(
        scenario,
        gains=replace(
            scenario.gains,
            internal_force_kp=None,
            internal_force_ki=None,
            internal_force_kii=None,
        ),
    )
    return with_values(base, values)


def _plot(
    destination: Path,
    spectra: dict[str, dict[float, ComplexArray]],
    curves: dict[str, tuple[Array, Array]],
    report: dict[str, Any],
) -> Path:
    """Complex-plane eigenvalues at t = 0 per gain, and max real part vs gain."""
    import matplotlib
    from matplotlib.figure import Figure

    names = list(spectra)
    fig = Figure(figsize=(4.2 * (len(names) + 1), 3.8))
    axes = fig.subplots(1, len(names) + 1)
    axes = np.atleast_1d(axes)
    cmap = matplotlib.colormaps["viridis"]
    for ax, name in zip(axes, names, strict=False):
        gains = sorted(spectra[name])
        for i, g in enumerate(gains):
            ev = spectra[name][g]
            ev = ev[(np.abs(ev) > NEUTRAL_MODULUS) & (np.abs(ev) < 2e3)]
            color = cmap(i / max(1, len(gains) - 1))
            ax.scatter(ev.real, ev.imag, s=12, color=color, label=f"{g:g}")
        ax.axvline(0.0, color="k", lw=0.8)
        ax.set_title(f"{name}: eigenvalues at t = 0")
        ax.set_xlabel("Re [1/s]")
        ax.set_ylabel("Im [1/s]")
        ax.legend(title="1/Gamma", fontsize=7, title_fontsize=7, loc="lower left")
    ax = axes[-1]
    for name in names:
        grid, curve = curves[name]
        (line,) = ax.semilogx(grid, curve, label=name)
        c = report["controllers"][name]
        ax.axvline(c["predicted_gain_limit"], color=line.get_color(), ls="--", lw=0.8)
        ax.axvline(c["simulated_gain_limit"], color=line.get_color(), ls=":", lw=1.2)
    ax.axhline(0.0, color="k", lw=0.8)
    ax.set_xlabel("adaptation gain 1/Gamma_sigma")
    ax.set_ylabel("max Re lambda at t = 0 [1/s]")
    ax.set_title("-- predicted, .. simulated limit")
    ax.legend(fontsize=8)
    fig.tight_layout()
    with atomic_path(destination) as tmp:
        fig.savefig(tmp, dpi=80)
    fig.clear()
    return destination


def _spatial_stability_report(
    scenario: Scenario,
    out: Path,
    controllers: Sequence[str],
    rate: float,
    delay: int | None,
    horizon: float = SPATIAL_RUN_HORIZON,
) -> dict[str, Any]:
    """:func:`stability_report` of a spatial scenario: what is analysed on six axes.

    Per controller: the proof conditions its gains break (both blocks), the sampled-data
    verdict of its internal-wrench loop (:func:`spatial_sampled_verdict`) at the scenario's
    rate and delay (a sampled scenario) or at ``rate`` and ``delay`` (a continuous one), and,
    for a sampled scenario, the whole loop's adaptation-gain limit by short runs of
    ``min(horizon, SPATIAL_RUN_HORIZON)`` seconds
    (:func:`spatial_largest_stable_adaptation_gain`) beside the scenario's gain. The
    frozen-time eigenvalues are of the planar loop only (the whole spatial loop's Jacobian is
    noise-limited through the plant's IK); the report says so. Writes ``stability.json``.
    """
    cell = build_cell(scenario)
    sim = scenario.simulation
    sampled = sim.mode == "sampled"
    at_rate = float(sim.rate) if sampled and sim.rate else float(rate)
    at_delay = int(sim.delay_samples if delay is None and sampled else (delay or 0))
    report: dict[str, Any] = {
        "scenario": scenario.name,
        "spatial": True,
        "mode": sim.mode,
        "rate": at_rate,
        "delay": at_delay,
        "not_analysed": "frozen-time eigenvalues (planar cells only)"
        + ("" if sampled else "; adaptation-gain limits (sampled spatial scenarios only)"),
        "controllers": {},
    }
    run_horizon = min(float(horizon), SPATIAL_RUN_HORIZON)
    if cell.motors is not None:
        gain = np.diag(spatial_task_input_gain(cell, _start_pose(scenario)))
        report["task_input_gain_diagonal"] = gain.tolist()
    for name in controllers:
        _check_name(name)
        with warnings.catch_warnings():
            warnings.simplefilter("ignore", GainConditionWarning)
            controller = build_controller(name, scenario, cell)
        broken = controller.gains.proof_conditions() + [
            f"rotation block: {c}" for c in controller.rotation_gains.proof_conditions()
        ]
        verdict = spatial_sampled_verdict(controller, at_rate, at_delay)
        report["controllers"][name] = {"proof_conditions_broken": broken, "sampled": verdict}
        if sampled:
            report["controllers"][name]["adaptation"] = _spatial_adaptation_entry(
                scenario, name, verdict, run_horizon
            )
    out.mkdir(parents=True, exist_ok=True)
    write_text_atomic(out / "stability.json", json.dumps(report, indent=2) + "\n")
    return report


def _start_pose(scenario: Scenario) -> Any:
    """The desired pose of a spatial scenario's path at ``t = 0``."""
    return pose_placement(build_trajectory(scenario).evaluate(0.0)[0])


def _spatial_adaptation_entry(
    scenario: Scenario, name: str, verdict: dict[str, Any], horizon: float
) -> dict[str, Any]:
    """The report's adaptation-gain limit of a sampled spatial loop, or why there is none."""
    entry: dict[str, Any] = {
        "scenario_gain": scenario_adaptation_gain(scenario, name),
        "sampled_adaptation_gain_limit": None,
        "short_run_horizon_s": horizon,
        "scenario_gain_within_limit": None,
    }
    if not verdict["stable"]:
        entry["not_found"] = (
            "the internal-wrench loop is unstable at this rate and delay: no adaptation gain holds"
        )
        return entry
    try:
        limit = spatial_largest_stable_adaptation_gain(scenario, name, horizon=horizon)
    except StabilityError as exc:
        entry["not_found"] = str(exc)
        return entry
    entry["sampled_adaptation_gain_limit"] = limit
    entry["scenario_gain_within_limit"] = bool(entry["scenario_gain"] <= limit)
    return entry


def _print_spatial_report(report: dict[str, Any]) -> None:
    print(
        f"Stability of spatial scenario {report['scenario']!r}: the internal-wrench loop sampled "
        f"at {report['rate']:g} Hz with {report['delay']} sample(s) of delay (not analysed on "
        f"six axes: {report['not_analysed']})"
    )
    gain = report.get("task_input_gain_diagonal")
    if gain is not None:
        print(
            f"  task input gain du -> dVdot (steady, at the path's start): translation "
            f"{min(gain[:3]):.3g}-{max(gain[:3]):.3g}, rotation {min(gain[3:]):.3g}-"
            f"{max(gain[3:]):.3g} (scale each block's gains by it)"
        )
    for name, c in report["controllers"].items():
        v = c["sampled"]
        margin = (
            f"largest stable K_I {v['largest_stable_k_internal']:.4g}"
            if v["law"] == "paper"
            else f"largest stable gain factor {v['largest_stable_force_gain_scale']:.3g}"
        )
        verdict = "stable" if v["stable"] else "UNSTABLE"
        print(
            f"  {name}: {v['law']} law {verdict} (spectral radius {v['spectral_radius']:.3f}, "
            f"growth {v['growth_rate']:+.3g} 1/s), {margin}"
        )
        adaptation = c.get("adaptation")
        if adaptation is not None and adaptation["sampled_adaptation_gain_limit"] is None:
            print(f"    adaptation-gain limit not found: {adaptation['not_found']}")
        elif adaptation is not None:
            within = "within" if adaptation["scenario_gain_within_limit"] else "ABOVE"
            print(
                f"    adaptation gain 1/Gamma_sigma {adaptation['scenario_gain']:.4g}: {within} "
                f"the sampled loop's limit {adaptation['sampled_adaptation_gain_limit']:.4g} "
                f"(short runs of {adaptation['short_run_horizon_s']:g} s)"
            )
        for broken in c["proof_conditions_broken"]:
            print(f"    breaks the proof's condition {broken}")


def print_report(report: dict[str, Any]) -> None:
    """Print :func:`stability_report`'s numbers."""
    if report.get("spatial"):
        _print_spatial_report(report)
        return
    if report.get("continuous_twin"):
        print(
            "  (the continuous-time numbers are of the scenario's continuous twin: no rate, no "
            "delay, the paper's (18))"
        )
    print(
        f"Stability of scenario {report['scenario']!r} (frozen-time threshold "
        f"{report['growth_threshold_per_s']:g} 1/s, short runs "
        f"{report['short_run_horizon_s']:g} s, current bound {report['current_bound_A']:g} A)"
    )
    for name, c in report["controllers"].items():
        print(f"  {name}: scenario gain {c['scenario_gain']:.4g}")
        for g, lam in c["dominant_eigenvalue_at_t0"].items():
            print(
                f"    gain {g:>7}: dominant eigenvalue at t = 0: "
                f"{lam['real_per_s']:+.1f} +- {lam['imag_per_s']:.1f}j 1/s"
            )
        path = np.array(c["path_max_real_part_per_s"])
        print(
            f"    at the scenario gain, max Re over t in [0, {c['path_times_s'][-1]:g}] s: "
            f"{path.max():+.3g} 1/s"
        )
        print(
            f"    largest stable gain: predicted {c['predicted_gain_limit']:.4g} over the whole "
            f"run ({c['predicted_gain_limit_at_t0']:.4g} at t = 0); simulated "
            f"{c['simulated_gain_limit']:.4g} in {report['short_run_horizon_s']:g} s runs "
            f"(ratio to the t = 0 prediction {c['simulated_over_predicted']:.2f})"
        )
    s = report["sampled"]
    low = "bounded" if s["run_at_0.8x_stable"] else "DIVERGED"
    high = "bounded" if s["run_at_1.25x_stable"] else "diverged"
    delay = s.get("delay_samples", 0)
    print(
        f"  sampled data, {s['controller']} at {s['rate_hz']:g} Hz, {delay} sample(s) of "
        f"delay: largest stable K_I of (18) predicted {s['predicted_k_internal_limit']:.4g} "
        f"(scenario {s['scenario_k_internal']:g}); run at 0.8x {low}, at 1.25x {high}"
    )
    dig = s.get("digital")
    if dig:
        g = dig["gains"]
        verdict = "stable" if dig["stable"] else "UNSTABLE"
        print(
            f"    digital internal-force law (k_p {g['k_p']:.4g}, k_i {g['k_i_per_s']:.4g} 1/s, "
            f"k_ii {g['k_ii_per_s2']:.4g} 1/s^2{', designed here' if dig['designed_here'] else ''}"
            f"): {verdict} (growth {dig['loop_growth_rate_per_s']:+.3g} 1/s, nominal radius "
            f"{dig['nominal_spectral_radius']:.3f}); largest stable gain factor predicted "
            f"{dig['predicted_gain_scale_limit']:.3g}, by short runs "
            f"{dig['simulated_gain_scale_limit']:.3g}; these gains are stable down to "
            f"{dig['lowest_stable_rate_hz']:.4g} Hz; largest stable adaptation gain of the "
            f"sampled loop {dig['sampled_adaptation_gain_limit']:.4g}"
        )
    if "figure" in report:
        print(f"wrote {report['figure']}")


__all__ = [
    "GROWTH_THRESHOLD",
    "StabilityError",
    "adaptation_run_is_stable",
    "closed_loop",
    "continuous_twin",
    "digital_law_report",
    "dominant_eigenvalue",
    "end_max_real_part",
    "end_of_run_state",
    "force_gain_run_is_stable",
    "frozen_time_eigenvalues",
    "initial_max_real_part",
    "largest_stable_adaptation_gain",
    "largest_stable_force_gain_scale",
    "largest_stable_internal_gain",
    "largest_stable_sampled_adaptation_gain",
    "lowest_stable_rate",
    "max_real_part",
    "predicted_adaptation_gain_limit",
    "print_report",
    "sampled_growth_rate",
    "sampled_run_is_stable",
    "scenario_adaptation_gain",
    "simulated_force_gain_scale_limit",
    "stability_report",
]  # fmt: skip
