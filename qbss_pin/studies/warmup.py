"""Compile every numerical kernel once, ahead of the first run (``qbss-pin warmup``).

It also byte-compiles the package's modules where their ``.pyc`` are missing
(:mod:`qbss_pin.utils.bytecode`: an editable install has none).

``make install`` runs it; a pip user runs ``qbss-pin warmup`` once, or lets the first study
do it: :func:`ensure_warm` (called by ``qbss-pin run``, :func:`~qbss_pin.studies.study.
simulate_scenario`, :func:`~qbss_pin.studies.study.run_study` and the sweeps) prints one
line and warms up when the cache is cold (:mod:`qbss_pin.utils.kernel_cache`), and costs a
file lookup when it is warm.

The workload is short runs that take every compiled path the package has: each paper
controller and the PID in continuous time (compiled BDF, the fused plant + law rates, the
recorded rows) and as a sampled-data loop at 1 kHz (RK4 stages, the Euler update), two
milliseconds of the spatial study with ``full`` and ``observer`` (the spatial laws), and the
cell's public calls (inverse kinematics, forward and object-space dynamics, Jacobians,
condition numbers, the internal force). Afterwards every kernel of the kernel modules must
have been compiled (or loaded from the cache); :class:`WarmupReport` says how many of each.
"""

from __future__ import annotations

import time
import warnings
from dataclasses import dataclass
from importlib import import_module
from pathlib import Path

import numpy as np
from numpy.typing import NDArray

from qbss_pin.approximation.qbss import QBSSBasis
from qbss_pin.control.pd_controller import TaskSpacePID
from qbss_pin.model.spatial_cell_description import load_spatial_cell_description
from qbss_pin.plant.measurements import Measurements
from qbss_pin.plant.spatial_plant import SpatialPlant
from qbss_pin.simulation.engine import simulate
from qbss_pin.simulation.options import SimulationOptions
from qbss_pin.simulation.sampled import _rk4_plant
from qbss_pin.studies.builders import (
    build_cell,
    build_plant,
    build_trajectory,
    initial_plant_state,
)
from qbss_pin.studies.scenario import CONTROLLERS, load_scenario, with_horizon
from qbss_pin.studies.study import run_controller
from qbss_pin.utils import kernel_cache
from qbss_pin.utils.bytecode import compile_package

Array = NDArray[np.float64]

#: Kernels that no run of the package calls from Python or from another kernel; a kernel
#: missing from the warm-up and not listed here is a warm-up to extend.
NOT_WARMED: frozenset[str] = frozenset()


@dataclass(frozen=True)
class WarmupReport:
    """What :func:`warm_up` did.

    Attributes:
        kernels: Compiled kernels of the package (Numba dispatchers in the kernel modules).
        compiled: Specialisations compiled in this process (0 on a warm cache).
        loaded: Specialisations loaded from Numba's cache.
        seconds: Wall time of the warm-up [s].
        cache_folder: Where the compiled kernels are kept.
        missing: Kernels the workload did not reach (should be empty).
        byte_compiled: The package's modules byte-compiled now (their ``.pyc`` were
            missing or stale, :func:`~qbss_pin.utils.bytecode.compile_package`).
    """

    kernels: int
    compiled: int
    loaded: int
    seconds: float
    cache_folder: Path
    missing: tuple[str, ...]
    byte_compiled: int = 0

    def summary(self) -> str:
        """One line for the command line."""
        if self.compiled:
            how = f"{self.compiled} compiled and cached, {self.loaded} loaded from the cache"
        else:
            how = "loaded from the cache"
        if self.byte_compiled:
            how += f"; {self.byte_compiled} modules byte-compiled"
        return (
            f"{self.kernels} numerical kernels ready in {self.seconds:.1f} s ({how}; cache: "
            f"{self.cache_folder})"
        )


def kernel_dispatchers() -> dict[str, object]:
    """Every Numba dispatcher of the kernel modules, by ``module.function``."""
    from numba.core.registry import CPUDispatcher

    found: dict[str, object] = {}
    for relative in kernel_cache.KERNEL_MODULES:
        name = "qbss_pin." + relative.removesuffix(".py").replace("/", ".")
        module = import_module(name)
        for attr, value in vars(module).items():
            if isinstance(value, CPUDispatcher) and value.__module__ == name:
                found[f"{name}.{attr}"] = value
    return found


def _callees(dispatchers: dict[str, object]) -> set[str]:
    """Names of the kernels that other kernels call (compiled into them, not on their own).

    A kernel called only from other kernels gets no signature of its own when its callers
    come from the cache: its code is inside theirs.
    """
    called: set[str] = set()
    for dispatcher in dispatchers.values():
        called.update(dispatcher.py_func.__code__.co_names)  # type: ignore[attr-defined]
    return called


def _not_reached(dispatchers: dict[str, object]) -> tuple[str, ...]:
    """Kernels neither compiled nor loaded by the workload nor called by another kernel."""
    callees = _callees(dispatchers)
    return tuple(
        sorted(
            name
            for name, d in dispatchers.items()
            if not d.signatures  # type: ignore[attr-defined]
            and name.rsplit(".", 1)[-1] not in callees | NOT_WARMED
        )
    )


def _counts(dispatchers: dict[str, object]) -> tuple[int, int]:
    """(compiled, loaded) specialisations of ``dispatchers`` so far in this process."""
    compiled = loaded = 0
    for dispatcher in dispatchers.values():
        stats = dispatcher.stats  # type: ignore[attr-defined]
        loaded += sum(stats.cache_hits.values())
        compiled += sum(stats.cache_misses.values())
    return compiled, loaded


class _GeneralPID(TaskSpacePID):
    """The PID through its own ``evaluate`` (an override), as a user's controller runs."""

    def evaluate(self, t: float, z: Array, meas: Measurements) -> tuple[Array, Array]:
        """The PID's voltages and integrator rates, on the general path."""
        return super().evaluate(t, z, meas)


def _workload() -> None:
    """Short runs through every compiled path (see the module docstring)."""
    continuous = with_horizon(load_scenario("paper"), 0.02)
    sampled = with_horizon(load_scenario("paper-sampled-1khz"), 0.006)
    for scenario in (continuous, sampled):
        for name in CONTROLLERS:
            run_controller(scenario, name, progress=False)
    cell = build_cell(continuous)
    plant = build_plant(continuous, cell)
    y0 = initial_plant_state(continuous, plant)
    pid = TaskSpacePID(cell, build_trajectory(continuous))
    simulate(plant, pid, y0, SimulationOptions(t_final=0.02, progress=False))
    sampled_options = SimulationOptions(t_final=0.006, mode="sampled", rate=1000.0,
                                        progress=False)  # fmt: skip
    pid = TaskSpacePID(cell, build_trajectory(continuous), k_internal=0.3)  # stable at 1 kHz
    simulate(plant, pid, y0, sampled_options)
    simulate(plant, _GeneralPID(cell, build_trajectory(continuous), k_internal=0.3), y0,
             sampled_options)  # a user's controller: the general path  # fmt: skip
    # the plain RK4 of the sampled loop, for plants with motor current limits or dynamics of
    # their own (the shipped plant takes the fused stepper, sampled._PlantRK4)
    _rk4_plant(plant, 0.0, y0, plant.holding_voltages(y0), 1e-3, 1)
    x_o = y0[:3]
    q = cell.ik(x_o)
    tau = cell.holding_torques(x_o, q)
    _, F = cell.forward_dynamics(x_o, np.zeros(3), tau, q=q)
    cell.forward_dynamics(x_o, np.zeros(3), tau)
    cell.object_space_dynamics(x_o, np.zeros(3), q)
    cell.object_space_dynamics(x_o, np.zeros(3))
    cell.internal_force(x_o, F)
    cell.closure_residual(q, x_o)
    cell.jacobian_condition_numbers(q)
    basis = QBSSBasis()
    basis.values_and_derivatives(np.linspace(0.0, 1.0, 5))
    basis.values_and_derivatives_at(0.25)
    # the spatial laws' kernels (control/spatial_kernels.py): full's serves full-filtered
    spatial = with_horizon(load_scenario("ur5-pair-spatial"), 0.002)
    for name in ("full", "observer"):
        run_controller(spatial, name, progress=False)
    _spatial_workload()


def _spatial_workload() -> None:
    """The spatial plant's compiled evaluation (model/spatial_kernels.py) on a shipped cell."""
    described = load_spatial_cell_description("ur5-pair-spatial")
    plant = SpatialPlant(described.build())
    y = plant.initial_state(described.nominal_pose)
    y[plant.TWIST] = 0.01  # a moving state
    plant.derivatives(0.0, y, plant.holding_voltages(y))


def warm_up(announce: bool = True) -> WarmupReport:
    """Compile (or load from the cache) every kernel of the package, and mark the cache warm.

    Args:
        announce: Print the one-line cold-cache message on stderr first, if it is cold.

    Returns:
        How many kernels, how many compiled now and loaded from the cache, how long it took
        [s] and where the cache is.

    Examples:
        >>> import qbss_pin as qp
        >>> from qbss_pin.studies.warmup import warm_up
        >>> report = warm_up(announce=False)
        >>> report.missing, report.kernels > 40
        ((), True)
    """
    kernel_cache.announce_if_cold(show=announce)  # once: not again from the runs below
    start = time.perf_counter()
    byte_compiled = compile_package()  # later processes import without compiling
    dispatchers = kernel_dispatchers()
    before = _counts(dispatchers)
    with warnings.catch_warnings():
        warnings.simplefilter("ignore")  # a warm-up, not a study: nothing to report
        _workload()
    after = _counts(dispatchers)
    missing = _not_reached(dispatchers)
    seconds = time.perf_counter() - start
    if not missing:
        kernel_cache.mark_warm(seconds)
    return WarmupReport(
        kernels=len(dispatchers),
        compiled=after[0] - before[0],
        loaded=after[1] - before[1],
        seconds=seconds,
        cache_folder=kernel_cache.cache_folder(),
        missing=missing,
        byte_compiled=byte_compiled,
    )


_warm_in_process = False


def ensure_warm() -> None:
    """Warm up once per process if the kernels' cache is cold (one line on stderr first).

    A file lookup when the cache is warm; otherwise :func:`warm_up`, which compiles every
    kernel once for all later processes.
    """
    global _warm_in_process
    if _warm_in_process:
        return
    _warm_in_process = True
    if kernel_cache.is_warm():
        return
    warm_up(announce=True)
