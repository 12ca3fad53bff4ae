"""Scenarios: every setting of a study, read from TOML into validated frozen dataclasses.

A scenario file has the sections below (see ``qbss-pin show paper`` for a complete, commented
example). Unknown sections or keys, wrong types and out-of-range values are refused before
any simulation starts, with the file, the section and the key in the message.

- top level: ``name``, ``description``, ``cell`` (a shipped cell name, ``default`` if
  omitted, or a cell file path relative to the scenario file; see
  :mod:`qbss_pin.model.cell_description`);
- ``[simulation]``: ``horizon`` T_f [s], ``mode`` ("continuous" | "sampled"), ``rate`` [Hz]
  (sampled mode), ``delay_samples`` (computation delay in controller periods, sampled mode),
  solver tolerances, recording rate, RK4 ``substep`` [s];
- ``[plant]``: ``disturbance_scale`` (multiplies (84)), ``voltage_limit`` [V] (omit for none);
  ``[plant.noise]``: sensor noise (standard deviations, rate, seed), ``force_bias`` [N, N m]
  (one number or six), ``encoder_counts_per_rev`` (0 = exact encoders);
- ``[trajectory]``: ``name`` ("lemniscate" | "paper-printed" | "constant"),
  ``initial_offset`` of the object from ``x_d(0)`` [m, m, rad], ``center`` of the path
  [m, m] (default the paper's (0, 1.65)) and ``scale`` of its amplitudes about it (default 1);
  on a spatial cell (see below) ``name`` is "spatial-lemniscate" | "constant-placement",
  ``initial_offset`` has six entries (position [m], then a rotation vector [rad], world
  axes), ``center`` three [m] (default the cell's nominal pose), and ``amplitude`` [m, m],
  ``plane_rpy`` [rad] and ``turns`` [rad, rad] shape the path
  (:class:`~qbss_pin.control.spatial_trajectories.SpatialLemniscate`);
- ``[gains]``: ``l_v``, ``gamma``, ``k_v``, ``mu`` (38)-(41), ``k_internal`` = K_I of (18),
  ``F_Id`` (6,) [N, N, N m] (projected onto the internal subspace; a component that would
  move the object is refused), ``observer_position_error`` ("estimate": ``K_p e_hat`` in
  (36) as printed, the default; "measured": ``K_p e``, a variant the proof does not cover),
  ``internal_force_law`` ("paper": (18) with ``k_internal``; "digital": the sampled-data law
  of :class:`~qbss_pin.control.internal_force.DigitalInternalForceLaw`, sampled mode only)
  with its gains ``internal_force_kp`` (dimensionless), ``internal_force_ki`` [1/s],
  ``internal_force_kii`` [1/s^2] (all three, or none: then designed for the rate and delay);
- ``[approximator]``: ``name`` ("qbss" | "bernstein" | "fourier" | "legendre" | "chebyshev"
  | "rbf" | "fuzzy"), ``N``, ``p``, ``alpha``, ``beta``, ``q`` (q-BSS), ``n_terms`` (the
  others), ``width`` (rbf, fuzzy; optional), the basis
  input ``basis_input`` ("time" | "phase" | "error"), ``phase_period`` [s], ``error_scale``;
- ``[adaptation]``: ``kappa`` (sigma-modification), ``Q`` (scalar c of Q = c I_6 in (22)),
  ``enabled``; ``[adaptation.learning_rate]``: the paper's ``Gamma_sigma`` (times I_33) per
  controller (``full``, ``observer``, ``full-filtered``); the adaptation gain is its inverse.

Spatial cells. A ``cell`` that names a spatial cell file (a shipped one of
:func:`~qbss_pin.model.spatial_cell_description.shipped_spatial_cells`, or a file whose arms
carry their own ``grasp``; :func:`cell_kind`) makes a spatial scenario
(:attr:`Scenario.spatial`): the builders give the spatial cell, plant, path and controllers.
Its keys besides the planar ones: ``[gains]`` ``rotation_l_v``, ``rotation_gamma``,
``rotation_k_v``, ``rotation_mu``, ``rotation_k_internal`` (the gains of the three rotation
axes; each defaults to its translation gain), ``posture_gain`` K_N [V/rad] and
``posture_damping`` D_N [V s/rad] (the posture task of redundant arms), and ``F_Id`` has
twelve entries [N, N m] (two wrenches). Spatial-only keys on a planar scenario, and planar
values on a spatial one, are refused with the key named.
"""

from __future__ import annotations

import functools
import json
import math
import sys
from dataclasses import dataclass, field, fields, is_dataclass, replace
from pathlib import Path
from typing import Any

from qbss_pin.errors import ParameterError, QbssPinError
from qbss_pin.utils.arguments import checked_arguments
from qbss_pin.utils.text_file import read_text_file

if sys.version_info >= (3, 11):
    import tomllib
else:  # pragma: no cover - Python 3.10
    import tomli as tomllib

CONTROLLERS = ("full", "observer", "full-filtered")
#: Values of ``approximator.name`` (see :mod:`qbss_pin.approximation.approximators`).
APPROXIMATOR_CHOICES = ("qbss", "bernstein", "fourier", "legendre", "chebyshev", "rbf", "fuzzy")


class ScenarioError(QbssPinError, ValueError):
    """A scenario file or override is invalid; the message names the file and the key.

    Examples:
        >>> import qbss_pin as qp
        >>> try:
        ...     qp.with_values(qp.load_scenario("paper"), {"gains.k_v": -1.0})
        ... except qp.ScenarioError as exc:
        ...     print(exc)
        <values>: gains.k_v = -1.0 is out of range: must be > 0
    """


@dataclass(frozen=True)
class SimulationSettings:
    """``[simulation]``: horizon, mode and solver settings."""

    horizon: float = 20.0
    mode: str = "continuous"
    rate: float | None = None
    delay_samples: int = 0
    rtol: float = 1e-6
    atol: float = 1e-8
    max_step: float = 0.01
    output_rate: float = 200.0
    substep: float = 1e-3
    method: str = "BDF"


@dataclass(frozen=True)
class NoiseSettings:
    """``[plant.noise]``: sensor noise (0 = off)."""

    joint_angle_std: float = 0.0
    twist_std: float = 0.0
    force_std: float = 0.0
    rate: float = 1000.0
    seed: int = 0
    force_bias: float | tuple[float, float, float, float, float, float] = 0.0
    encoder_counts_per_rev: int = 0


@dataclass(frozen=True)
class PlantSettings:
    """``[plant]``: disturbance scale, voltage limit and sensor noise."""

    disturbance_scale: float = 1.0
    voltage_limit: float | None = None
    noise: NoiseSettings = field(default_factory=NoiseSettings)


#: Centre ``(x, y)`` [m] of the paper's path (85): ``trajectory.center`` by default.
PAPER_PATH_CENTER = (0.0, 1.65)


@dataclass(frozen=True)
class TrajectorySettings:
    """``[trajectory]``: desired path, where it is, its size, the object's initial offset.

    ``center`` [m] moves the path (85) (``lemniscate``, ``paper-printed``) so that its centre
    ``(c_x, c_y)``, the paper's ``(0, 1.65)`` by default, is there; ``scale`` multiplies its
    amplitudes about that centre (``x_d = c_x + 0.5 s cos(t + 4) / (1 + sin^2 t)``, ...),
    so that the lemniscate fits arms of any size; its speed and acceleration scale with it.
    For ``constant``, ``center`` is the held position. The defaults give the paper's path.

    On a spatial cell: ``initial_offset`` is ``[dp (3) [m], dr (3) [rad]]`` (the object
    starts at ``p_d(0) + dp`` turned by ``exp(dr)`` from ``R_d(0)``, world axes, so that its
    initial pose error is exactly ``(dp, dr)``), ``center`` (3,) [m], and ``amplitude``
    ``(a_x, a_y)`` [m] (times ``scale``), ``plane_rpy`` (the plane's roll, pitch, yaw [rad])
    and ``turns`` ``(alpha_1, alpha_2)`` [rad] are the fields of
    :class:`~qbss_pin.control.spatial_trajectories.SpatialLemniscate`; they are ``None`` on a
    planar scenario.
    """

    name: str = "lemniscate"
    initial_offset: tuple[float, ...] = (0.05, -0.05, 0.0)
    center: tuple[float, ...] = PAPER_PATH_CENTER
    scale: float = 1.0
    amplitude: tuple[float, float] | None = None
    plane_rpy: tuple[float, float, float] | None = None
    turns: tuple[float, float] | None = None


@dataclass(frozen=True)
class GainSettings:
    """``[gains]``: (38)-(41), ``K_I`` and ``F_Id``.

    On spatial cells also the rotation axes' gains and the posture task (``None`` on planar
    scenarios).
    """

    l_v: float = 45.0
    gamma: float = 5.0
    k_v: float = 15.0
    mu: float = 10.0
    k_internal: float = 100.0
    F_Id: tuple[float, float, float, float, float, float] = (0.0,) * 6
    observer_position_error: str = "estimate"
    internal_force_law: str = "paper"
    internal_force_kp: float | None = None
    internal_force_ki: float | None = None
    internal_force_kii: float | None = None
    rotation_l_v: float | None = None
    rotation_gamma: float | None = None
    rotation_k_v: float | None = None
    rotation_mu: float | None = None
    rotation_k_internal: float | None = None
    posture_gain: float | None = None
    posture_damping: float | None = None

    def rotation(self, name: str) -> float:
        """The rotation axes' gain ``name`` (``k_v``, ...) of a spatial scenario.

        ``rotation_<name>``, or the translation gain ``name`` when it is not given.
        """
        value = getattr(self, f"rotation_{name}")
        return getattr(self, name) if value is None else value


@dataclass(frozen=True)
class ApproximatorSettings:
    """``[approximator]``: basis and its input.

    ``name`` is one of :data:`APPROXIMATOR_CHOICES`; ``qbss`` uses ``N``, ``p``, ``alpha``,
    ``beta``, ``q`` (``N + p + 1`` terms), the others ``n_terms`` (terms per axis), and
    ``rbf`` and ``fuzzy`` also ``width`` (``None``: the centre spacing). ``time_scale`` is the
    ``T_f`` [s] of the time input ``s = t / T_f`` (``None``: the horizon,
    :meth:`Scenario.regressor_time_scale`).
    """

    name: str = "qbss"
    n_terms: int = 11
    width: float | None = None
    N: int = 10
    p: int = 0
    alpha: float = 0.0
    beta: float = 0.0
    q: float = 0.9
    basis_input: str = "time"
    time_scale: float | None = None
    phase_period: float = 2.0 * math.pi
    error_scale: tuple[float, float, float] = (0.05, 0.05, 0.05)


@dataclass(frozen=True)
class LearningRates:
    """``[adaptation.learning_rate]``: ``Gamma_sigma`` per controller (scalar times I)."""

    full: float = 1e-5
    observer: float = 1.0 / 3000.0
    full_filtered: float = 1.0 / 3000.0

    def for_controller(self, name: str) -> float:
        """The learning rate of controller ``name``."""
        return getattr(self, name.replace("-", "_"))


@dataclass(frozen=True)
class AdaptationSettings:
    """``[adaptation]``: learning rates, sigma-modification, ``Q`` of (22)."""

    kappa: float = 0.0
    Q: float = 1.0
    enabled: bool = True
    learning_rate: LearningRates = field(default_factory=LearningRates)


@dataclass(frozen=True)
class Scenario:
    """A complete study description (see the module docstring).

    Attributes:
        name: Scenario name (results and reports carry it).
        description: One line for ``qbss-pin list``.
        cell: A shipped cell name (``default``, ...) or the absolute path of a cell file.
        simulation: ``[simulation]``: ``horizon`` [s], ``mode``, ``rate`` [Hz],
            ``delay_samples`` (controller periods), ``rtol``, ``atol``, ``max_step`` [s],
            ``output_rate`` [Hz], ``substep`` [s], ``method``.
        plant: ``[plant]``: ``disturbance_scale`` (times (84)), ``voltage_limit`` [V] or
            ``None``, ``noise`` (``joint_angle_std`` [rad], ``twist_std`` [m/s, rad/s],
            ``force_std`` [N, N m], ``rate`` [Hz], ``seed``, ``force_bias`` [N, N, N m],
            ``encoder_counts_per_rev``).
        trajectory: ``[trajectory]``: ``name``, ``initial_offset`` [m, m, rad], ``center``
            [m, m], ``scale`` (dimensionless).
        gains: ``[gains]``: ``l_v``, ``gamma``, ``k_v``, ``mu`` [1/s], ``k_internal``
            (dimensionless), ``F_Id`` [N, N, N m].
        approximator: ``[approximator]``: the basis and its input (``time_scale`` and
            ``phase_period`` [s], ``error_scale`` [m, m, rad]).
        adaptation: ``[adaptation]``: ``learning_rate`` (``Gamma_sigma`` per controller),
            ``kappa``, ``Q``, ``enabled``.
        source: The file it was read from (not compared by ``==``).

    Examples:
        >>> import qbss_pin as qp
        >>> scenario = qp.load_scenario("paper")
        >>> scenario.name, scenario.cell, scenario.simulation.horizon  # horizon [s]
        ('paper', 'default', 20.0)
        >>> scenario.gains.k_v, scenario.trajectory.initial_offset  # [1/s]; [m, m, rad]
        (15.0, (0.05, -0.05, 0.0))
        >>> scenario.regressor_time_scale  # T_f of the basis input s = t / T_f [s]
        20.0
    """

    name: str = "paper"
    description: str = ""
    cell: str = "default"
    simulation: SimulationSettings = field(default_factory=SimulationSettings)
    plant: PlantSettings = field(default_factory=PlantSettings)
    trajectory: TrajectorySettings = field(default_factory=TrajectorySettings)
    gains: GainSettings = field(default_factory=GainSettings)
    approximator: ApproximatorSettings = field(default_factory=ApproximatorSettings)
    adaptation: AdaptationSettings = field(default_factory=AdaptationSettings)
    source: str = field(default="<defaults>", compare=False)

    @property
    def regressor_time_scale(self) -> float:
        """``T_f`` [s] of the regressor's time input: ``approximator.time_scale`` or the horizon.

        A file that leaves ``time_scale`` out gets the horizon, so that a run over the whole
        horizon sweeps the basis once (the paper's ``s = t / T_f``). The shipped scenarios set
        it, so shortening their horizon keeps the controller.
        """
        ts = self.approximator.time_scale
        return self.simulation.horizon if ts is None else ts

    @property
    def spatial(self) -> bool:
        """Whether the scenario's cell is a spatial cell (:func:`cell_kind`)."""
        return cell_kind(self.cell) == "spatial"


#: Values of ``trajectory.name`` on a planar cell.
PLANAR_TRAJECTORIES = ("lemniscate", "paper-printed", "constant")
#: Values of ``trajectory.name`` on a spatial cell.
SPATIAL_TRAJECTORIES = ("spatial-lemniscate", "constant-placement")
#: Keys that only a spatial scenario takes.
SPATIAL_KEYS = (
    "trajectory.amplitude", "trajectory.plane_rpy", "trajectory.turns", "gains.rotation_l_v",
    "gains.rotation_gamma", "gains.rotation_k_v", "gains.rotation_mu",
    "gains.rotation_k_internal", "gains.posture_gain", "gains.posture_damping",
)  # fmt: skip
#: The design path's defaults (docs/spatial-cells-design.md, section 10): amplitudes [m],
#: the plane tilted 0.5 rad about x, turns of +-15 deg [rad].
SPATIAL_PATH_DEFAULTS: dict[str, tuple[float, ...]] = {
    "trajectory.amplitude": (0.15, 0.15),
    "trajectory.plane_rpy": (0.5, 0.0, 0.0),
    "trajectory.turns": (math.radians(15.0), math.radians(15.0)),
}

# ---------------------------------------------------------------------- validation rules
# (section.key) -> (kind, constraint); kinds: float, int, str, bool, vector:N, choice:...
_POSITIVE = "> 0"
_NONNEG = ">= 0"
_RULES: dict[str, tuple[str, str | tuple[str, ...] | None]] = {
    "simulation.horizon": ("float", _POSITIVE),
    "simulation.mode": ("choice", ("continuous", "sampled")),
    "simulation.rate": ("float", "in [1e-3, 1e6]"),
    "simulation.delay_samples": ("int", "in [0, 10000]"),
    "simulation.rtol": ("float", _POSITIVE),
    "simulation.atol": ("float", _POSITIVE),
    "simulation.max_step": ("float", _POSITIVE),
    "simulation.output_rate": ("float", "in [1e-3, 1e5]"),
    "simulation.substep": ("float", _POSITIVE),
    "simulation.method": ("choice", ("BDF", "scipy-BDF", "Radau", "LSODA", "RK45", "DOP853")),
    "plant.disturbance_scale": ("float", None),
    "plant.voltage_limit": ("float", _POSITIVE),
    "plant.noise.joint_angle_std": ("float", _NONNEG),
    "plant.noise.twist_std": ("float", _NONNEG),
    "plant.noise.force_std": ("float", _NONNEG),
    "plant.noise.rate": ("float", _POSITIVE),
    "plant.noise.seed": ("int", _NONNEG),
    "plant.noise.force_bias": ("float|vector:6", None),
    "plant.noise.encoder_counts_per_rev": ("int", "in [0, 1e9]"),
    "trajectory.name": ("choice", (*PLANAR_TRAJECTORIES, *SPATIAL_TRAJECTORIES)),
    "trajectory.initial_offset": ("vector:3|6", None),
    "trajectory.center": ("vector:2|3", None),
    "trajectory.scale": ("float", _POSITIVE),
    "trajectory.amplitude": ("vector:2", _NONNEG),
    "trajectory.plane_rpy": ("vector:3", None),
    "trajectory.turns": ("vector:2", None),
    "gains.l_v": ("float", _POSITIVE),
    "gains.gamma": ("float", _POSITIVE),
    "gains.k_v": ("float", _POSITIVE),
    "gains.mu": ("float", _POSITIVE),
    "gains.k_internal": ("float", _NONNEG),
    "gains.F_Id": ("vector:6|12", None),
    "gains.observer_position_error": ("choice", ("estimate", "measured")),
    "gains.internal_force_law": ("choice", ("paper", "digital")),
    "gains.internal_force_kp": ("float", _NONNEG),
    "gains.internal_force_ki": ("float", _NONNEG),
    "gains.internal_force_kii": ("float", _NONNEG),
    "gains.rotation_l_v": ("float", _POSITIVE),
    "gains.rotation_gamma": ("float", _POSITIVE),
    "gains.rotation_k_v": ("float", _POSITIVE),
    "gains.rotation_mu": ("float", _POSITIVE),
    "gains.rotation_k_internal": ("float", _NONNEG),
    "gains.posture_gain": ("float", _NONNEG),
    "gains.posture_damping": ("float", _NONNEG),
    "approximator.name": ("choice", APPROXIMATOR_CHOICES),
    "approximator.n_terms": ("int", "in [1, 500]"),
    "approximator.width": ("float", _POSITIVE),
    "approximator.N": ("int", "in [1, 500]"),
    "approximator.p": ("int", "in [0, 500]"),
    "approximator.alpha": ("float", _NONNEG),
    "approximator.beta": ("float", _NONNEG),
    "approximator.q": ("float", "in (0, 1]"),
    "approximator.basis_input": ("choice", ("time", "phase", "error")),
    "approximator.time_scale": ("float", _POSITIVE),
    "approximator.phase_period": ("float", _POSITIVE),
    "approximator.error_scale": ("vector:3", _POSITIVE),
    "adaptation.kappa": ("float", _NONNEG),
    "adaptation.Q": ("float", _POSITIVE),
    "adaptation.enabled": ("bool", None),
    "adaptation.learning_rate.full": ("float", _POSITIVE),
    "adaptation.learning_rate.observer": ("float", _POSITIVE),
    "adaptation.learning_rate.full-filtered": ("float", _POSITIVE),
}
_TOP_KEYS = ("name", "description", "cell")
_SECTIONS = ("simulation", "plant", "plant.noise", "trajectory", "gains", "approximator",
             "adaptation", "adaptation.learning_rate")  # fmt: skip


def _in_range(x: float, constraint: str | None) -> bool:
    """Whether ``x`` satisfies a rule's constraint (``"> 0"``, ``"in [1, 200]"``, ...)."""
    if constraint is None:
        return True
    fixed = {_POSITIVE: x > 0, _NONNEG: x >= 0, ">= 1": x >= 1, "in (0, 1]": 0 < x <= 1}
    if constraint in fixed:
        return fixed[constraint]
    low, high = (float(v) for v in constraint[len("in [") : -1].split(","))
    return low <= x <= high


def _check_value(where: str, key: str, value: Any) -> Any:
    """Check one value against its rule; return it normalised (tuples for vectors)."""
    kind, constraint = _RULES[key]
    bad = ScenarioError
    if kind == "choice":
        assert isinstance(constraint, tuple)
        if value not in constraint:
            raise bad(
                f"{where}: {key} = {value!r} is not valid; choose one of: {', '.join(constraint)}"
            )
        return value
    if kind == "bool":
        if not isinstance(value, bool):
            raise bad(f"{where}: {key} = {value!r} must be true or false")
        return value
    if kind == "float|vector:6":  # one number for all six components, or six
        kind = "vector:6" if isinstance(value, (list, tuple)) else "float"
    if kind.startswith("vector:") and "|" in kind:  # a planar or a spatial length
        lengths = [int(n) for n in kind[len("vector:") :].split("|")]
        size = len(value) if isinstance(value, list) else None
        if size not in lengths:
            raise bad(
                f"{where}: {key} = {value!r} must be a list of "
                f"{' or '.join(str(n) for n in lengths)} numbers ({lengths[0]} on a planar "
                f"cell, {lengths[-1]} on a spatial cell)"
            )
        kind = f"vector:{size}"
    if kind == "int":
        if isinstance(value, bool) or not isinstance(value, int):
            raise bad(f"{where}: {key} = {value!r} must be an integer")
        numbers = [float(value)]
    elif kind == "float":
        if isinstance(value, bool) or not isinstance(value, (int, float)):
            raise bad(f"{where}: {key} = {value!r} must be a number")
        numbers = [float(value)]
    else:  # vector:N
        n = int(kind.split(":")[1])
        if (
            not isinstance(value, list)
            or len(value) != n
            or any(isinstance(v, bool) or not isinstance(v, (int, float)) for v in value)
        ):
            raise bad(f"{where}: {key} = {value!r} must be a list of {n} numbers")
        numbers = [float(v) for v in value]
    for x in numbers:
        if not math.isfinite(x):
            raise bad(f"{where}: {key} = {value!r} must be finite")
        ok = _in_range(x, constraint if not isinstance(constraint, tuple) else None)
        if not ok:
            raise bad(f"{where}: {key} = {value!r} is out of range: must be {constraint}")
    if kind.startswith("vector"):
        return tuple(numbers)
    if kind == "float":
        return float(value)
    return value


def _flatten(table: dict[str, Any], where: str, prefix: str = "") -> dict[str, Any]:
    """Flatten nested TOML tables into dotted keys, refusing unknown sections and keys."""
    flat: dict[str, Any] = {}
    for key, value in table.items():
        dotted = f"{prefix}{key}"
        if isinstance(value, dict):
            if dotted not in _SECTIONS:
                valid = ", ".join(f"[{s}]" for s in _SECTIONS)
                raise ScenarioError(f"{where}: unknown section [{dotted}]; valid sections: {valid}")
            flat.update(_flatten(value, where, dotted + "."))
        elif prefix == "" and key in _TOP_KEYS:
            if not isinstance(value, str):
                raise ScenarioError(f"{where}: {key} = {value!r} must be a string")
            flat[key] = value
        elif dotted in _RULES:
            flat[dotted] = value
        else:
            section = prefix[:-1]
            if prefix:
                rest = [k[len(prefix) :] for k in _RULES if k.startswith(prefix)]
                valid_keys = sorted(k for k in rest if "." not in k)
            else:
                valid_keys = list(_TOP_KEYS)
            place = f"[{section}]" if section else "the top level"
            raise ScenarioError(
                f"{where}: unknown key {key!r} in {place}; valid keys: {', '.join(valid_keys)}"
            )
    return flat


@functools.cache  # the package does not move while it runs
def _shipped_spatial_cells() -> frozenset[str]:
    """Names of the shipped spatial cells, read from their folder without importing Pinocchio.

    The folder is :func:`~qbss_pin.model.spatial_cell_description.shipped_spatial_cells_directory`.
    """
    folder = Path(__file__).resolve().parents[1] / "model" / "spatial_cells"
    return frozenset(p.stem for p in folder.glob("*.toml"))


def cell_kind(cell: str | Path) -> str:
    """``"spatial"`` or ``"planar"``: the kind of a scenario's ``cell``, by its file.

    A shipped spatial cell name
    (:func:`~qbss_pin.model.spatial_cell_description.shipped_spatial_cells`) is spatial, a
    shipped planar one (and ``default``) planar; a file is spatial when it has no top-level
    ``[grasp]`` section and its arms carry their own ``grasp`` placement (the spatial cell
    files' layout, :mod:`~qbss_pin.model.spatial_cell_description`), else planar (a file that
    is neither is refused by the planar cell reader, with the key named).

    Examples:
        >>> from qbss_pin.studies.scenario import cell_kind
        >>> cell_kind("default"), cell_kind("ur5-pair"), cell_kind("ur5-pair-spatial")
        ('planar', 'planar', 'spatial')
    """
    text = str(cell)
    if text in _shipped_spatial_cells() and not Path(text).is_file():
        return "spatial"
    path = Path(text)
    if path.suffix != ".toml" or not path.is_file():
        return "planar"
    try:
        table = tomllib.loads(path.read_text(encoding="utf-8"))
    except (OSError, UnicodeDecodeError, tomllib.TOMLDecodeError):
        return "planar"  # the cell reader says what is wrong with it
    arms = [table.get(a) for a in ("arm1", "arm2")]
    has_grasps = any(isinstance(a, dict) and "grasp" in a for a in arms)
    return "spatial" if has_grasps and "grasp" not in table else "planar"


def _length_of(values: dict[str, Any], key: str, expected: int, kind: str, where: str) -> None:
    value = values.get(key)
    if value is not None and len(value) != expected:
        raise ScenarioError(
            f"{where}: {key} = {list(value)!r} must be a list of {expected} numbers on a {kind} "
            f"cell (cell = {values.get('cell', 'default')!r})"
        )


def _planar_values(values: dict[str, Any], where: str) -> None:
    """Refuse the spatial keys and values on a planar scenario."""
    given = [k for k in SPATIAL_KEYS if values.get(k) is not None]
    if given:
        raise ScenarioError(
            f"{where}: {given[0]} applies to spatial cells only; the cell "
            f"{values.get('cell', 'default')!r} is planar (a spatial cell: "
            'cell = "ur5-pair-spatial", "panda-pair-spatial" or a spatial cell file)'
        )
    name = values.get("trajectory.name")
    if name in SPATIAL_TRAJECTORIES:
        raise ScenarioError(
            f"{where}: trajectory.name = {name!r} is a spatial path; on a planar cell choose one "
            f"of: {', '.join(PLANAR_TRAJECTORIES)}"
        )
    _length_of(values, "trajectory.initial_offset", 3, "planar", where)
    _length_of(values, "trajectory.center", 2, "planar", where)
    _length_of(values, "gains.F_Id", 6, "planar", where)


def _spatial_values(values: dict[str, Any], where: str) -> None:
    """Fill the spatial defaults into ``values`` and refuse planar values (spatial cell)."""
    from qbss_pin.errors import CellDescriptionError
    from qbss_pin.model.spatial_cell_description import load_spatial_cell_description

    name = values.setdefault("trajectory.name", SPATIAL_TRAJECTORIES[0])
    if name not in SPATIAL_TRAJECTORIES:
        raise ScenarioError(
            f"{where}: trajectory.name = {name!r} is a planar path; on the spatial cell "
            f"{values['cell']!r} choose one of: {', '.join(SPATIAL_TRAJECTORIES)}"
        )
    if "trajectory.center" not in values:
        try:
            nominal = load_spatial_cell_description(values["cell"]).nominal_pose
        except CellDescriptionError as exc:
            raise ScenarioError(f"{where}: cell = {values['cell']!r}: {exc}") from exc
        values["trajectory.center"] = tuple(float(v) for v in nominal.translation)
    values.setdefault("trajectory.initial_offset", (0.0,) * 6)
    values.setdefault("gains.F_Id", (0.0,) * 12)
    for key, default in SPATIAL_PATH_DEFAULTS.items():
        values.setdefault(key, default)
    _length_of(values, "trajectory.initial_offset", 6, "spatial", where)
    _length_of(values, "trajectory.center", 3, "spatial", where)
    _length_of(values, "gains.F_Id", 12, "spatial", where)
    bias = values.get("plant.noise.force_bias")
    if isinstance(bias, tuple):
        raise ScenarioError(
            f"{where}: plant.noise.force_bias has {len(bias)} entries; a spatial cell takes one "
            "number for all twelve wrench components [N, N m]"
        )
    if values.get("gains.observer_position_error", "estimate") != "estimate":
        raise ScenarioError(
            f"{where}: gains.observer_position_error = "
            f"{values['gains.observer_position_error']!r}: the spatial observer controller "
            "feeds back K_p e_hat, (36) as printed; use 'estimate'"
        )
    if values.get("gains.internal_force_law") == "digital" and not _spatial_digital_law():
        raise ScenarioError(
            f"{where}: gains.internal_force_law = 'digital' is not available on a spatial cell "
            "yet (the spatial controllers take no sampled-data internal-force law); use "
            "'paper', the law (18) in 6D"
        )


def _spatial_digital_law() -> bool:
    """Whether the spatial controllers take ``internal_force_law=`` (the 6-D digital law)."""
    import inspect

    from qbss_pin.control.spatial_adaptive_controller import SpatialAdaptiveController

    return "internal_force_law" in inspect.signature(SpatialAdaptiveController).parameters


def _build(flat: dict[str, Any], where: str, source: str) -> Scenario:
    """Validated :class:`Scenario` from flat dotted keys."""
    values = {k: (v if k in _TOP_KEYS else _check_value(where, k, v)) for k, v in flat.items()}
    if cell_kind(values.get("cell", "default")) == "spatial":
        _spatial_values(values, where)
    else:
        _planar_values(values, where)

    def section(cls: type, prefix: str) -> Any:
        kwargs = {}
        for f in fields(cls):
            key = prefix + f.name.replace("full_filtered", "full-filtered")
            if is_dataclass(f.type) or f.name in ("noise", "learning_rate"):
                sub_cls = {"noise": NoiseSettings, "learning_rate": LearningRates}[f.name]
                kwargs[f.name] = section(sub_cls, key + ".")
            elif key in values:
                kwargs[f.name] = values[key]
        return cls(**kwargs)

    scenario = Scenario(
        name=values.get("name", "custom"),
        description=values.get("description", ""),
        cell=values.get("cell", "default"),
        simulation=section(SimulationSettings, "simulation."),
        plant=section(PlantSettings, "plant."),
        trajectory=section(TrajectorySettings, "trajectory."),
        gains=section(GainSettings, "gains."),
        approximator=section(ApproximatorSettings, "approximator."),
        adaptation=section(AdaptationSettings, "adaptation."),
        source=source,
    )
    _check_consistency(scenario, where)
    return scenario


def _check_consistency(s: Scenario, where: str) -> None:
    sim = s.simulation
    if sim.mode == "sampled" and sim.rate is None:
        raise ScenarioError(
            f"{where}: simulation.mode = 'sampled' needs simulation.rate, the controller rate "
            "in Hz (e.g. rate = 1000.0)"
        )
    if sim.mode == "continuous" and sim.delay_samples:
        raise ScenarioError(
            f"{where}: simulation.delay_samples = {sim.delay_samples} is set but "
            "simulation.mode is 'continuous'; a computation delay of whole controller periods "
            "needs mode = 'sampled' (and a rate), or set delay_samples = 0"
        )
    if sim.mode == "continuous" and sim.rate is not None:
        raise ScenarioError(
            f"{where}: simulation.rate = {sim.rate:g} is set but simulation.mode is "
            "'continuous'; set mode = 'sampled' or remove rate (--set simulation.rate=none)"
        )
    g = s.gains
    if g.internal_force_law == "digital" and sim.mode != "sampled":
        raise ScenarioError(
            f"{where}: gains.internal_force_law = 'digital' is a sampled-data law; it needs "
            "simulation.mode = 'sampled' (use 'paper', the law (18), in continuous time)"
        )
    given = [g.internal_force_kp, g.internal_force_ki, g.internal_force_kii]
    if any(v is not None for v in given) and not all(v is not None for v in given):
        names = ("gains.internal_force_kp", "gains.internal_force_ki", "gains.internal_force_kii")
        missing = [n for n, v in zip(names, given, strict=True) if v is None]
        set_ = [n for n, v in zip(names, given, strict=True) if v is not None]
        raise ScenarioError(
            f"{where}: {', '.join(set_)} given without {', '.join(missing)}: give all three "
            "of gains.internal_force_kp, gains.internal_force_ki and gains.internal_force_kii, "
            "or none of them (then they are designed for the rate and delay on the one-sample "
            "model)"
        )
    a = s.approximator
    if a.basis_input == "time" and a.time_scale is not None and sim.horizon > a.time_scale:
        raise ScenarioError(
            f"{where}: simulation.horizon = {sim.horizon:g} s is longer than "
            f"approximator.time_scale = {a.time_scale:g} s: with basis_input = 'time' the basis "
            f"input s = t / time_scale would leave [0, 1], where the basis is defined, for the "
            f"last {sim.horizon - a.time_scale:g} s (the regressor would stop changing); set "
            f"approximator.time_scale >= {sim.horizon:g}, shorten the horizon, or use "
            f"basis_input = 'phase'"
        )
    if a.alpha > a.beta:
        raise ScenarioError(
            f"{where}: approximator.alpha = {a.alpha:g} > approximator.beta = {a.beta:g}; "
            "the q-BSS operator needs 0 <= alpha <= beta"
        )
    from qbss_pin.approximation.approximators import approximator_from_settings

    try:
        approximator_from_settings(a)
    except ParameterError as exc:
        keys = "approximator.N, approximator.p" if a.name == "qbss" else "approximator.n_terms"
        raise ScenarioError(f"{where}: [approximator] name = {a.name!r} ({keys}): {exc}") from exc


@functools.cache  # the package does not move while it runs
def shipped_scenarios_directory() -> Path:
    """Folder of the shipped scenario files."""
    return Path(__file__).resolve().parent / "scenarios"


def shipped_scenarios() -> list[str]:
    """Names of the shipped scenarios.

    Examples:
        >>> import qbss_pin as qp
        >>> "paper" in qp.shipped_scenarios()
        True
        >>> qp.load_scenario(qp.shipped_scenarios()[0]).source.endswith(".toml")
        True
    """
    return sorted(p.stem for p in shipped_scenarios_directory().glob("*.toml"))


def scenario_path(name_or_path: str | Path) -> Path:
    """Path of a shipped scenario (by name) or of a scenario file.

    Raises:
        ScenarioError: Neither a shipped name nor an existing file (lists the shipped ones).
    """
    candidate = Path(name_or_path)
    if candidate.suffix == ".toml" or candidate.exists():
        if not candidate.is_file():
            raise ScenarioError(f"scenario file not found: {candidate}")
        return candidate
    shipped = shipped_scenarios_directory() / f"{name_or_path}.toml"
    if shipped.is_file():
        return shipped
    raise ScenarioError(
        f"unknown scenario {str(name_or_path)!r}: not a file, and not one of the shipped "
        f"scenarios: {', '.join(shipped_scenarios())}"
    )


def parse_override(text: str) -> tuple[str, Any]:
    """Parse ``KEY=VALUE`` of ``--set`` (VALUE in TOML syntax; bare words are strings)."""
    if "=" not in text:
        raise ScenarioError(f"--set {text!r}: expected KEY=VALUE, e.g. gains.k_v=20")
    key, raw = (part.strip() for part in text.split("=", 1))
    if key not in _RULES and key not in _TOP_KEYS:
        raise ScenarioError(
            f"--set {key}: unknown key; valid keys: {', '.join([*_TOP_KEYS, *_RULES])}"
        )
    try:
        value = tomllib.loads(f"v = {raw}")["v"]
    except tomllib.TOMLDecodeError:
        value = raw
    return key, value


@checked_arguments
def load_scenario(name_or_path: str | Path, overrides: list[str] | None = None) -> Scenario:
    """Read a shipped scenario or a scenario file, apply ``--set`` overrides, validate.

    Args:
        name_or_path: A shipped name (``paper``) or a path to a ``.toml`` file.
        overrides: ``KEY=VALUE`` strings with dotted keys (``gains.k_v=20``).

    Returns:
        The validated scenario.

    Raises:
        ScenarioError: The file is missing or malformed, or a key or value is invalid (the
            message names the file and the key).

    Examples:
        >>> import qbss_pin as qp
        >>> scenario = qp.load_scenario("paper", ["gains.k_v=20", "simulation.horizon=5"])
        >>> scenario.gains.k_v, scenario.simulation.horizon  # [1/s], [s]
        (20.0, 5.0)
    """
    path = scenario_path(name_or_path)
    text = read_text_file(path, ScenarioError, "scenario")
    return scenario_from_text(text, str(path), overrides, base_dir=path.parent)


def scenario_from_text(
    text: str,
    where: str = "<text>",
    overrides: list[str] | None = None,
    base_dir: str | Path | None = None,
) -> Scenario:
    """Validated :class:`Scenario` from TOML text (see :func:`load_scenario`).

    Args:
        text: The TOML document.
        where: Name of the source used in messages.
        overrides: ``KEY=VALUE`` strings (a ``cell`` path given here is relative to the
            current folder).
        base_dir: Folder a relative ``cell`` path in ``text`` resolves against (default:
            the current folder).
    """
    try:
        table = tomllib.loads(text)
    except tomllib.TOMLDecodeError as exc:
        raise ScenarioError(f"{where}: not valid TOML: {exc}") from exc
    flat = _flatten(table, where)
    if "cell" in flat:
        flat["cell"] = _resolve_cell(flat["cell"], where, Path(base_dir or "."))
    for item in overrides or []:
        key, value = parse_override(item)
        if key == "cell":
            value = _resolve_cell(value, f"{where} (--set cell)", Path("."))
        elif key in _TOP_KEYS and not isinstance(value, str):
            raise ScenarioError(f"--set {key}: {value!r} must be a string")
        if value == "none" and _numeric(key):  # KEY=none: the key as if the file had none
            flat.pop(key, None)
            continue
        flat[key] = value
    try:
        return _build(flat, where + (" (with --set overrides)" if overrides else ""), where)
    except ParameterError as exc:  # a dataclass further down refused a combination
        raise ScenarioError(f"{where}: {exc}") from exc


def _numeric(key: str) -> bool:
    """Whether ``key`` takes numbers (so ``--set KEY=none`` can only mean: not set)."""
    rule = _RULES.get(key)
    return rule is not None and rule[0] != "choice" and rule[0] != "bool"


def _resolve_cell(value: Any, where: str, base_dir: Path) -> str:
    """A shipped cell name as is, or the absolute path of a cell file (checked to exist)."""
    from qbss_pin.errors import CellDescriptionError
    from qbss_pin.model.cell_description import cell_path, shipped_cells

    spatial = sorted(_shipped_spatial_cells())
    if not isinstance(value, str) or not value:
        raise ScenarioError(
            f"{where}: cell = {value!r} must be a shipped cell name "
            f"({', '.join(shipped_cells())}; spatial: {', '.join(spatial)}) or "
            "the path of a cell .toml file"
        )
    shipped = [*shipped_cells(), *spatial]
    if value in shipped and not (base_dir / value).is_file():
        return value
    try:
        return str(cell_path(value, relative_to=base_dir).resolve())
    except CellDescriptionError as exc:
        raise ScenarioError(f"{where}: cell = {value!r}: {exc}") from exc


@checked_arguments
def scenario_to_toml(s: Scenario) -> str:
    """The scenario as TOML text (complete: every field, the effective values).

    Examples:
        >>> import pathlib, tempfile
        >>> import qbss_pin as qp
        >>> scenario = qp.load_scenario("paper")
        >>> text = qp.scenario_to_toml(scenario)
        >>> print(text.splitlines()[0])
        name = "paper"
        >>> path = pathlib.Path(tempfile.mkdtemp()) / "mine.toml"
        >>> _ = path.write_text(text)
        >>> qp.load_scenario(path) == scenario  # the text holds the whole scenario
        True
    """

    def fmt(value: Any) -> str:
        if isinstance(value, bool):
            return "true" if value else "false"
        if isinstance(value, str):
            return json.dumps(value)  # a JSON string is a valid TOML basic string
        if isinstance(value, (tuple, list)):
            return "[" + ", ".join(fmt(v) for v in value) + "]"
        return repr(float(value)) if isinstance(value, float) else str(value)

    lines = [
        f"name = {fmt(s.name)}",
        f"description = {fmt(s.description)}",
        f"cell = {fmt(s.cell)}",
        "",
    ]
    for section_name in (
        "simulation",
        "plant",
        "trajectory",
        "gains",
        "approximator",
        "adaptation",
    ):
        obj = getattr(s, section_name)
        lines.append(f"[{section_name}]")
        nested = []
        for f in fields(obj):
            value = getattr(obj, f.name)
            if is_dataclass(value):
                nested.append((f.name, value))
            elif value is not None:
                lines.append(f"{f.name} = {fmt(value)}")
        for sub_name, sub in nested:
            lines.append("")
            lines.append(f"[{section_name}.{sub_name}]")
            for f in fields(sub):
                key = f.name.replace("full_filtered", '"full-filtered"')
                lines.append(f"{key} = {fmt(getattr(sub, f.name))}")
        lines.append("")
    return "\n".join(lines)


@checked_arguments
def with_horizon(s: Scenario, horizon: float) -> Scenario:
    """A copy of ``s`` that runs for ``horizon`` [s] with the same controller.

    The regressor keeps the time scale of ``s`` (:attr:`Scenario.regressor_time_scale`), so a
    shorter run is the first part of the longer one, not a faster sweep of the basis.

    Raises:
        ScenarioError: ``horizon`` is not positive, or is longer than the time scale of the
            time input.

    Examples:
        >>> import qbss_pin as qp
        >>> short = qp.with_horizon(qp.load_scenario("paper"), 0.5)
        >>> short.simulation.horizon, short.regressor_time_scale  # [s]: the basis keeps T_f
        (0.5, 20.0)
    """
    pinned = replace(s.approximator, time_scale=s.regressor_time_scale)
    return with_values(replace(s, approximator=pinned), {"simulation.horizon": horizon},
                       where=f"{s.source} with horizon {horizon!r}")  # fmt: skip


def scenario_keys() -> tuple[str, ...]:
    """Every dotted key a scenario accepts (``simulation.horizon``, ``gains.k_v``, ...)."""
    return tuple(_RULES)


def check_scenario_value(where: str, key: str, value: Any) -> Any:
    """Validate one value of dotted ``key`` against its rule; return it normalised.

    Raises:
        ScenarioError: Unknown key, wrong type or out of range (the message names both).
    """
    if key not in _RULES:
        raise ScenarioError(f"{where}: unknown scenario key {key!r}; valid: {', '.join(_RULES)}")
    return _check_value(where, key, value)


def scenario_key_kind(key: str) -> str:
    """The kind of dotted ``key``: ``float``, ``int``, ``bool``, ``choice`` or ``vector:N``."""
    return _RULES[key][0]


@checked_arguments
def with_values(s: Scenario, values: dict[str, Any], where: str = "<values>") -> Scenario:
    """A copy of ``s`` with dotted keys set (``{"gains.k_v": 20.0}``), validated as a whole.

    Args:
        s: The base scenario.
        values: Dotted scenario keys and their values (vectors as lists or tuples).
        where: Source named in error messages.

    Returns:
        The new, validated scenario (``s`` is unchanged).

    Raises:
        ScenarioError: An unknown key, a bad value or an inconsistent combination.

    Examples:
        >>> import qbss_pin as qp
        >>> scenario = qp.load_scenario("paper")
        >>> changed = qp.with_values(scenario, {"gains.k_v": 20.0, "plant.voltage_limit": 24.0})
        >>> changed.gains.k_v, changed.plant.voltage_limit  # [1/s], [V]
        (20.0, 24.0)
        >>> scenario.gains.k_v  # the original is unchanged (scenarios are frozen)
        15.0
    """
    flat = _flatten(tomllib.loads(scenario_to_toml(s)), where)
    for key, value in values.items():
        if key not in _RULES:
            raise ScenarioError(
                f"{where}: unknown scenario key {key!r}; valid: {', '.join(_RULES)}"
            )
        flat[key] = list(value) if isinstance(value, tuple) else value
    try:
        return _build(flat, where, s.source)
    except ParameterError as exc:
        raise ScenarioError(f"{where}: {exc}") from exc
