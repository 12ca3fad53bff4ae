"""How to run a simulation: :class:`SimulationOptions`, the divergence bounds, the warnings.

Continuous-mode solvers: ``BDF`` (default) is :class:`~qbss_pin.simulation.bdf.CompiledBDF`,
SciPy's BDF with its step arithmetic compiled (same algorithm, agrees to rounding);
``scipy-BDF`` is SciPy's own class; ``Radau`` and ``LSODA`` are SciPy's other implicit
solvers and ``RK45``/``DOP853`` its explicit ones, for non-stiff loops.
"""

from __future__ import annotations

import math
from dataclasses import dataclass, field, fields

import numpy as np
from numpy.typing import NDArray

from qbss_pin.errors import (
    ParameterError,
)
from qbss_pin.utils.arguments import checked_arguments

Array = NDArray[np.float64]
#: Continuous-mode solvers: ``BDF`` is qbss_pin's compiled port of SciPy's BDF, the others
#: are SciPy's classes (``scipy-BDF`` its BDF).
_METHODS = ("BDF", "scipy-BDF", "Radau", "LSODA", "RK45", "DOP853")


_IMPLICIT = ("BDF", "scipy-BDF", "Radau", "LSODA")


class SampledDataWarning(UserWarning):
    """The sampled-data loop is predicted to be unstable at the chosen rate."""


class SensorNoiseWarning(UserWarning):
    """Sensor noise in continuous time: correct, but the solver crawls through its jumps."""


class CompiledLawWarning(UserWarning):
    """A controller's compiled right-hand side disagreed with its ``evaluate``; not used."""


@checked_arguments
@dataclass(frozen=True)
class DivergenceLimits:
    """Bounds beyond which a run is declared diverged.

    Attributes:
        max_object_speed: Largest object speed [m/s].
        max_angular_rate: Largest object angular rate [rad/s].
        max_current: Largest armature current [A].
        max_condition_number: Largest arm-Jacobian condition number (dimensionless;
            singularity guard).
        max_closure_residual: Largest loop-closure residual [m or rad].
        max_controller_state: Largest absolute controller state (in the controller's own
            units).

    Examples:
        >>> import qbss_pin as qp
        >>> scenario = qp.load_scenario("paper")
        >>> cell = qp.build_cell(scenario)
        >>> plant = qp.build_plant(scenario, cell)
        >>> controller = qp.build_controller("observer", scenario, cell)
        >>> y0 = qp.initial_plant_state(scenario, plant)
        >>> qp.DivergenceLimits().max_current  # the default bound [A]
        1000.0
        >>> tight = qp.SimulationOptions(t_final=0.05, limits=qp.DivergenceLimits(max_current=1.0))
        >>> try:  # the paper's initial state already needs 1.4 A of holding current
        ...     qp.simulate(plant, controller, y0, tight)
        ... except qp.DivergenceError as exc:
        ...     print(exc)
        diverged at t = 0 s: currents reached 1.423 A, beyond the limit 1 A
    """

    max_object_speed: float = 20.0
    max_angular_rate: float = 50.0
    max_current: float = 1000.0
    max_condition_number: float = 1e4
    max_closure_residual: float = 1e-9
    max_controller_state: float = 1e9

    def __post_init__(self) -> None:
        """Every bound is a number > 0 (``math.inf``: no bound); NaN is refused."""
        for f in fields(self):
            value = getattr(self, f.name)
            if isinstance(value, bool) or not isinstance(value, (int, float)) or not value > 0:
                raise ParameterError(
                    f"DivergenceLimits.{f.name} = {value!r}: must be a number > 0 "
                    "(math.inf for no limit)"
                )


@checked_arguments
@dataclass(frozen=True)
class SimulationOptions:
    """How to run a simulation.

    Attributes:
        t_final: Horizon [s], > 0.
        mode: ``"continuous"`` or ``"sampled"``.
        rate: Controller rate [Hz] (sampled mode only, required there).
        delay_samples: Computation delay in controller periods (an integer >= 0, sampled mode
            only): the voltages computed from the samples at step ``k`` are applied from
            step ``k + delay_samples`` on; until the first of them arrives the plant gets the
            voltages that hold its initial currents (``R I_0 + K_e qd_0``, within the
            voltage limit). 0 (the default) applies each sample's voltages at once.
        method: Solver for continuous mode: ``BDF`` (default; SciPy's BDF with compiled
            step arithmetic, :mod:`qbss_pin.simulation.bdf`), ``scipy-BDF`` (SciPy's own),
            ``Radau``, ``LSODA``, or the explicit ``RK45``/``DOP853`` for non-stiff loops.
        rtol: Relative tolerance (continuous mode; dimensionless).
        atol: Absolute tolerance (continuous mode), in the units of each state.
        max_step: Largest solver step [s] (continuous mode).
        min_step: Step size [s] below which the continuous-mode solver counts as stalled when
            it stays there for 50 accepted steps in a row (near a workspace boundary the
            steps would otherwise shrink without end); the run then stops with the reason.
        substep: Largest RK4 plant step between samples [s] (sampled mode).
        output_rate: Recording rate [Hz]; in sampled mode every k-th sample is recorded with
            k the nearest integer to ``rate / output_rate`` (at least 1).
        structured_jacobian: Give the implicit solvers the structured Jacobian (else SciPy
            estimates it by finite differences over every state).
        progress: Show a progress bar: ``None`` = only on a terminal and only for runs that
            last more than two seconds.
        limits: Divergence bounds.

    Examples:
        >>> import qbss_pin as qp
        >>> scenario = qp.load_scenario("paper-sampled-1khz")  # K_I = 0.3: stable at 1 kHz
        >>> cell = qp.build_cell(scenario)
        >>> plant = qp.build_plant(scenario, cell)
        >>> controller = qp.build_controller("observer", scenario, cell)
        >>> y0 = qp.initial_plant_state(scenario, plant)
        >>> options = qp.SimulationOptions(t_final=0.05, mode="sampled", rate=1000.0)  # [s], [Hz]
        >>> result = qp.simulate(plant, controller, y0, options)
        >>> result.metadata["mode"], len(result)  # recorded at output_rate = 200 Hz
        ('sampled', 11)
        >>> try:
        ...     qp.SimulationOptions(mode="fast")
        ... except qp.ParameterError as exc:
        ...     print(exc)
        SimulationOptions.mode = 'fast': valid modes are 'continuous', 'sampled'
    """

    t_final: float = 20.0
    mode: str = "continuous"
    rate: float | None = None
    delay_samples: int = 0
    method: str = "BDF"
    rtol: float = 1e-6
    atol: float = 1e-8
    max_step: float = 0.01
    min_step: float = 1e-10
    substep: float = 1e-3
    output_rate: float = 200.0
    structured_jacobian: bool = True
    progress: bool | None = None
    limits: DivergenceLimits = field(default_factory=DivergenceLimits)

    def __post_init__(self) -> None:
        """Validate the options (one place)."""

        def positive(name: str) -> None:
            value = getattr(self, name)
            if (
                isinstance(value, bool)
                or not isinstance(value, (int, float))
                or not (math.isfinite(value) and value > 0)
            ):
                raise ParameterError(
                    f"SimulationOptions.{name} = {value!r}: must be finite and > 0"
                )

        for name in ("t_final", "rtol", "atol", "max_step", "min_step", "substep", "output_rate"):
            positive(name)
        if self.mode not in ("continuous", "sampled"):
            raise ParameterError(
                f"SimulationOptions.mode = {self.mode!r}: valid modes are 'continuous', 'sampled'"
            )
        if self.rate is not None:  # (ignored in continuous mode, but never a bad number)
            positive("rate")
        if self.mode == "sampled":
            if self.rate is None:
                raise ParameterError(
                    "SimulationOptions.rate is missing: sampled-data mode needs the controller "
                    "rate in Hz (e.g. rate=1000)"
                )
            positive("rate")
        delay = self.delay_samples
        if isinstance(delay, bool) or not isinstance(delay, int) or delay < 0:
            raise ParameterError(
                f"SimulationOptions.delay_samples = {delay!r}: must be an integer >= 0 "
                "(controller periods of computation delay)"
            )
        if delay and self.mode != "sampled":
            raise ParameterError(
                f"SimulationOptions.delay_samples = {delay}: a computation delay of whole "
                "controller periods needs mode='sampled' (continuous mode has no sampling "
                "period); set delay_samples=0 or mode='sampled'"
            )
        if self.method not in _METHODS:
            raise ParameterError(
                f"SimulationOptions.method = {self.method!r}: valid methods are "
                f"{', '.join(_METHODS)}"
            )
