"""Sweep and Monte Carlo descriptions: a TOML file expanded into a list of runs.

A sweep file names a scenario, fixes some of its keys, varies others over a grid and by
random draws, and lists the metrics to record (``qbss-pin sweep-template`` prints a complete,
commented example)::

    name = "robustness"
    scenario = "paper"                  # shipped name or path relative to this file
    controllers = ["full", "observer"]  # default: all three
    seed = 2026                         # one seed makes the whole sweep reproducible
    samples = 16                        # random draws per grid point (default 1)
    metrics = ["rms_position_error_last_half_m", "peak_voltage_after_1s_V"]
    tracking_bound = 0.02               # [m] success: stable and last-half RMS error <= bound
    rotation_bound = 0.0436             # optional [rad]: and last-half RMS rotation error <= it

    [set]                               # fixed for every run (scenario keys)
    "simulation.horizon" = 5.0

    [grid]                              # Cartesian product of the lists
    "gains.k_v" = [10.0, 15.0, 20.0]

    [random]                            # one draw per sample
    "cell.object_mass" = { uniform = [0.5, 2.0] }           # [kg]
    "cell.motor_resistance_spread" = { uniform = [0.0, 0.2] }
    "plant.disturbance_scale" = { normal = [1.0, 0.25] }
    "gains.mu" = { loguniform = [2.0, 50.0] }
    "approximator.N" = { integers = [6, 14] }               # inclusive
    "approximator.name" = { choice = ["qbss", "bernstein"] }

Parameters are scenario keys (any key of ``qbss-pin show paper``, e.g. ``gains.k_v``,
``approximator.q``, ``plant.noise.twist_std``) or cell keys (``cell.object_mass``,
``cell.link_mass_scale``, ``cell.link_length_scale``, ``cell.motor_resistance_spread``,
``cell.motor_inductance_spread``, ``cell.motor_torque_constant_spread``; see
:mod:`qbss_pin.sweeps.cell_variation`). Cell keys perturb the plant only: the controller keeps
the nominal cell, as a controller designed on a nominal model would.

A spatial base scenario (``ur5-pair-spatial``, ...) takes its spatial keys too
(``gains.rotation_k_v``, ``trajectory.turns``, ...), the cell keys perturb its spatial cell,
and the spatial metrics (:data:`SPATIAL_SWEEP_METRICS`: rotation error [rad], internal moment
[N m], path extent [m]) can be recorded; they are its default besides
:data:`DEFAULT_METRICS` (:data:`DEFAULT_SPATIAL_METRICS`) and are refused on a planar one.

Runs are numbered grid point (outer), sample, controller (inner). Sample ``s`` draws its
random values from ``SeedSequence(seed, spawn_key=(s,))``: the same draws for every grid
point and every controller (common random numbers, so controllers are compared on the same
perturbed plants), and the same draws on any number of workers. With sensor noise on and
``plant.noise.seed`` not set by the file, each sample gets its own noise seed from the same
sequence.
"""

from __future__ import annotations

import functools
import hashlib
import json
import math
import sys
import warnings
from dataclasses import dataclass, field
from pathlib import Path
from typing import Any

import numpy as np

from qbss_pin.errors import ParameterError, QbssPinError
from qbss_pin.studies.metrics import METRIC_KEYS, SPATIAL_METRIC_KEYS
from qbss_pin.studies.scenario import (
    CONTROLLERS,
    Scenario,
    ScenarioError,
    check_scenario_value,
    load_scenario,
    scenario_key_kind,
    scenario_keys,
    scenario_to_toml,
    with_values,
)
from qbss_pin.sweeps.cell_variation import CELL_PARAMETERS, check_cell_value
from qbss_pin.utils.arguments import checked_arguments
from qbss_pin.utils.text_file import read_text_file

if sys.version_info >= (3, 11):
    import tomllib
else:  # pragma: no cover - Python 3.10
    import tomli as tomllib

#: Metrics a sweep can record: the scalar numbers of :func:`~qbss_pin.studies.metrics.run_metrics`.
SWEEP_METRICS: tuple[str, ...] = tuple(
    k
    for k in METRIC_KEYS
    if k
    not in {
        "controller",
        "status",
        "n_samples",
        "t_final_s",
        "wall_time_s",
        "diverged",
        "failure_kind",
        "failure_message",
        "rms_error_last_half_per_axis",
        "rms_error_whole_per_axis",
        "max_error_per_axis",
        "max_error_last_half_per_axis",
        "peak_joint_rate_fraction_per_joint",
        "peak_joint_rate_fraction_per_arm",
        "peak_joint_torque_fraction_per_joint",
        "peak_joint_torque_fraction_per_arm",
        "peak_joint_rate_fraction_after_1s_per_arm",
        "peak_joint_torque_fraction_after_1s_per_arm",
        "joint_limit_margin_rad_per_joint",
        "joint_limit_margin_rad_per_arm",
        "joints_within_limits",
        "joint_limit_violation",
    }
) + tuple(SPATIAL_METRIC_KEYS)
#: The metrics of :data:`SWEEP_METRICS` that only a spatial run has (rotation error [rad],
#: internal moment [N m], the path's extent [m]): a sweep on a planar scenario refuses them.
SPATIAL_SWEEP_METRICS: tuple[str, ...] = tuple(SPATIAL_METRIC_KEYS)
_PLANAR_SWEEP_METRICS = tuple(m for m in SWEEP_METRICS if m not in SPATIAL_SWEEP_METRICS)
#: Recorded when the file has no ``metrics`` list.
DEFAULT_METRICS: tuple[str, ...] = (
    "rms_position_error_last_half_m",
    "max_position_error_m",
    "peak_voltage_after_1s_V",
    "rms_internal_force_error_N",
)
#: Recorded when the file has no ``metrics`` list and its scenario is spatial: the planar
#: defaults and the rotation error [rad] and internal moment [N m] of the six task axes.
DEFAULT_SPATIAL_METRICS: tuple[str, ...] = (
    *DEFAULT_METRICS,
    "rms_rotation_error_last_half_rad",
    "rms_internal_moment_error_Nm",
)
#: The metric the success criterion reads (always recorded).
TRACKING_METRIC = "rms_position_error_last_half_m"
#: The metric an optional ``rotation_bound`` reads (recorded when the file sets one): the
#: last-half RMS orientation error, the angle ``|log3(R_d^T R)|`` on a spatial cell [rad].
ROTATION_METRIC = "rms_orientation_error_last_half_rad"
#: Distributions of ``[random]`` and their arguments.
DISTRIBUTIONS: dict[str, str] = {
    "uniform": "[low, high]",
    "loguniform": "[low, high], 0 < low",
    "normal": "[mean, std], std >= 0",
    "integers": "[low, high], inclusive integers",
    "choice": "[value, ...]",
}
#: Most runs one sweep file may describe: a typo in ``samples`` should not fill a disk, and
#: the table of a running sweep is also held in memory (about 1 kB a row) to be sorted at
#: the end. Split a larger study into several files.
MAX_RUNS = 100_000

_TOP_KEYS = {
    "name": "a string",
    "description": "a string",
    "scenario": "a shipped scenario name or a .toml path",
    "controllers": f"a list of {', '.join(CONTROLLERS)}",
    "seed": "an integer >= 0",
    "samples": "an integer >= 1",
    "metrics": "a list of metric names",
    "tracking_bound": "a number > 0 [m]",
    "rotation_bound": "a number > 0 [rad]",
    "set": "a table of scenario keys",
    "grid": "a table of parameter lists",
    "random": "a table of parameter distributions",
}


class SweepError(QbssPinError, ValueError):
    """A sweep file, its table or its options are invalid; the message names what and where.

    Examples:
        >>> import qbss_pin as qp
        >>> try:
        ...     qp.sweep_from_text("sampels = 4")
        ... except qp.SweepError as exc:
        ...     print(exc)
        <text>: unknown key 'sampels'; valid keys: name, description, scenario, ...
    """


class SweepWarning(UserWarning):
    """A sweep file is valid but will run far slower or differently than it probably means."""


_NOISE_KEYS = ("plant.noise.joint_angle_std", "plant.noise.twist_std", "plant.noise.force_std")


def _warn_noise_in_continuous_time(spec: SweepSpec) -> None:
    """Sensor noise is held on 1/rate intervals: BDF must stop at every change."""
    if spec.scenario.simulation.mode != "continuous":
        return
    noise = spec.scenario.plant.noise
    fixed = any(getattr(noise, k.rsplit(".", 1)[1]) > 0 for k in _NOISE_KEYS)
    varied = [k for k in spec.parameters if k in _NOISE_KEYS]
    if fixed or varied:
        warnings.warn(
            SweepWarning(
                f"{spec.source}: sensor noise ({', '.join(varied) or 'in the scenario'}) in "
                "continuous time: each noise value is held for 1/plant.noise.rate s, so the "
                "stiff solver has to step across every change and a run takes minutes instead "
                "of about a second; sample the controller (scenario paper-sampled-1khz, or "
                'simulation.mode = "sampled") to study noise'
            ),
            stacklevel=3,
        )


@dataclass(frozen=True)
class Distribution:
    """One ``[random]`` entry: ``kind`` of :data:`DISTRIBUTIONS` and its arguments."""

    kind: str
    args: tuple[Any, ...]

    def draw(self, rng: np.random.Generator) -> Any:
        """One value (a Python float, int, str or bool)."""
        a = self.args
        if self.kind == "uniform":
            return float(rng.uniform(a[0], a[1]))
        if self.kind == "loguniform":
            return float(math.exp(rng.uniform(math.log(a[0]), math.log(a[1]))))
        if self.kind == "normal":
            return float(rng.normal(a[0], a[1]))
        if self.kind == "integers":
            return int(rng.integers(a[0], a[1], endpoint=True))
        value = a[int(rng.integers(len(a)))]
        return value.item() if isinstance(value, np.generic) else value

    def describe(self) -> str:
        """``uniform[0.5, 2]`` and the like."""
        return f"{self.kind}[{', '.join(str(v) for v in self.args)}]"


@dataclass(frozen=True)
class RunTask:
    """One run of a sweep: everything a worker needs, picklable.

    Attributes:
        run_id: Index of the run in the sweep (grid point, sample, controller order).
        controller: ``full``, ``observer`` or ``full-filtered``.
        grid_index: Index of the grid point.
        sample: Index of the random sample.
        sample_seed: Integer identifying the sample's random stream (recorded in the table).
        values: Parameter name -> value, in the sweep's column order.
        scenario: The base scenario with ``[set]`` applied (parameters not yet applied).
        seed_key: ``(seed, sample)``: entropy of the sample's streams.
        noise_seed: ``plant.noise.seed`` of this sample, or ``None`` where the file fixes it.
    """

    run_id: int
    controller: str
    grid_index: int
    sample: int
    sample_seed: int
    values: tuple[tuple[str, Any], ...]
    scenario: Scenario
    seed_key: tuple[int, int]
    noise_seed: int | None = None


@dataclass(frozen=True)
class SweepSpec:
    """A validated sweep file (see the module docstring).

    Attributes:
        name: Sweep name (default output folder ``out/sweeps/NAME``).
        description: One line.
        scenario: The base scenario with ``[set]`` applied.
        controllers: Controllers run at every point.
        seed: Seed of every random draw.
        samples: Random draws per grid point.
        grid: ``(name, values)`` per grid parameter, in file order.
        random: ``(name, distribution)`` per random parameter, in file order.
        metrics: Recorded metrics (always including :data:`TRACKING_METRIC`).
        tracking_bound: Success threshold on :data:`TRACKING_METRIC` [m].
        rotation_bound: Success threshold on :data:`ROTATION_METRIC` [rad] as well, or
            ``None`` (position only).
        source: The file it was read from.
        text: The file's text (copied next to the table).

    Examples:
        >>> import qbss_pin as qp
        >>> spec = qp.sweep_from_text('''
        ... scenario = "paper"
        ... controllers = ["full", "observer"]
        ... samples = 2
        ... [random]
        ... "cell.object_mass" = { uniform = [0.5, 2.0] }  # [kg]
        ... ''')
        >>> spec.n_runs  # grid points x samples x controllers
        4
        >>> [(t.run_id, t.controller, t.sample) for t in spec.tasks()]
        [(0, 'full', 0), (1, 'observer', 0), (2, 'full', 1), (3, 'observer', 1)]
        >>> tasks = spec.tasks()  # both controllers see the same random plant of a sample
        >>> tasks[0].values == tasks[1].values != tasks[2].values
        True
    """

    name: str
    description: str
    scenario: Scenario
    controllers: tuple[str, ...]
    seed: int
    samples: int
    grid: tuple[tuple[str, tuple[Any, ...]], ...]
    random: tuple[tuple[str, Distribution], ...]
    metrics: tuple[str, ...]
    tracking_bound: float
    source: str = "<text>"
    text: str = field(default="", compare=False)
    noise_seed_fixed: bool = False
    rotation_bound: float | None = None

    @property
    def parameters(self) -> tuple[str, ...]:
        """Parameter names, grid ones first, in file order (the table's columns)."""
        return tuple(n for n, _ in self.grid) + tuple(n for n, _ in self.random)

    @property
    def n_grid_points(self) -> int:
        """Size of the Cartesian product of the grid (1 without a grid)."""
        return math.prod(len(v) for _, v in self.grid)

    @property
    def n_runs(self) -> int:
        """Grid points x samples x controllers."""
        return self.n_grid_points * self.samples * len(self.controllers)

    def fingerprint(self) -> str:
        """SHA-256 of everything that decides the runs (not the name or the description)."""
        design = {
            "scenario": scenario_to_toml(self.scenario),
            "controllers": self.controllers,
            "seed": self.seed,
            "samples": self.samples,
            "grid": [[n, list(v)] for n, v in self.grid],
            "random": [[n, d.kind, list(d.args)] for n, d in self.random],
            "metrics": self.metrics,
            "tracking_bound": self.tracking_bound,
            "noise_seed_fixed": self.noise_seed_fixed,
        }
        if self.rotation_bound is not None:  # only then: older sweeps keep their fingerprint
            design["rotation_bound"] = self.rotation_bound
        return hashlib.sha256(json.dumps(design, sort_keys=True).encode()).hexdigest()

    def sample_values(self, sample: int) -> tuple[dict[str, Any], int]:
        """The random values of sample ``sample`` and its integer seed."""
        sequence = np.random.SeedSequence(self.seed, spawn_key=(sample,))
        rng = np.random.default_rng(sequence)
        values = {name: dist.draw(rng) for name, dist in self.random}
        return values, int(sequence.generate_state(1)[0])

    def noise_seed(self, sample: int) -> int | None:
        """``plant.noise.seed`` of sample ``sample`` (``None``: the file fixes it)."""
        if self.noise_seed_fixed or "plant.noise.seed" in self.parameters:
            return None
        sequence = np.random.SeedSequence(self.seed, spawn_key=(sample, 1))
        return int(sequence.generate_state(1)[0] % 2**31)

    def tasks(self) -> list[RunTask]:
        """Every run, in ``run_id`` order."""
        grid_points = [{}] if not self.grid else _product(self.grid)
        samples = [self.sample_values(s) for s in range(self.samples)]
        tasks = []
        for g, point in enumerate(grid_points):
            for s, (drawn, sample_seed) in enumerate(samples):
                values = {**point, **drawn}
                ordered = tuple((n, values[n]) for n in self.parameters)
                for controller in self.controllers:
                    tasks.append(
                        RunTask(
                            run_id=len(tasks),
                            controller=controller,
                            grid_index=g,
                            sample=s,
                            sample_seed=sample_seed,
                            values=ordered,
                            scenario=self.scenario,
                            seed_key=(self.seed, s),
                            noise_seed=self.noise_seed(s),
                        )
                    )
        return tasks


def _product(grid: tuple[tuple[str, tuple[Any, ...]], ...]) -> list[dict[str, Any]]:
    """Cartesian product of the grid, the first parameter varying slowest."""
    points: list[dict[str, Any]] = [{}]
    for name, values in grid:
        points = [{**p, name: v} for p in points for v in values]
    return points


# ---------------------------------------------------------------------- reading
@functools.cache  # the package does not move while it runs
def shipped_sweeps_directory() -> Path:
    """Folder of the sweep files shipped with the package."""
    return Path(__file__).resolve().parent / "specs"


def shipped_sweeps() -> list[str]:
    """Names of the shipped sweep files."""
    return sorted(p.stem for p in shipped_sweeps_directory().glob("*.toml"))


def sweep_path(name_or_path: str | Path) -> Path:
    """A shipped sweep's file, or the given path (checked to exist)."""
    text = str(name_or_path)
    shipped = shipped_sweeps_directory() / f"{text}.toml"
    if text in shipped_sweeps() and not Path(text).is_file():
        return shipped
    path = Path(text)
    if not path.is_file():
        raise SweepError(
            f"sweep file {text!r} not found; shipped sweeps: {', '.join(shipped_sweeps())}, "
            "or give the path of a .toml file"
        )
    return path


@checked_arguments
def load_sweep(name_or_path: str | Path) -> SweepSpec:
    """Read and validate a sweep file (shipped name or path).

    Args:
        name_or_path: A shipped sweep name (``robustness``, ...) or a ``.toml`` path.

    Returns:
        The validated sweep.

    Raises:
        SweepError: Missing file, bad TOML, unknown key, bad value or distribution (the
            message names the file and the key).

    Examples:
        >>> import qbss_pin as qp
        >>> spec = qp.load_sweep("robustness")  # a shipped sweep, or the path of a .toml file
        >>> spec.n_runs, spec.samples, spec.controllers
        (96, 32, ('full', 'observer', 'full-filtered'))
        >>> spec.scenario.simulation.horizon, spec.tracking_bound  # [s], [m]
        (10.0, 0.02)
    """
    path = sweep_path(name_or_path)
    text = read_text_file(path, SweepError, "sweep")
    return sweep_from_text(text, str(path), base_dir=path.parent)


@checked_arguments
def sweep_from_text(text: str, where: str = "<text>", base_dir: str | Path = ".") -> SweepSpec:
    """Validated :class:`SweepSpec` from TOML text (see :func:`load_sweep`).

    Args:
        text: The sweep file's TOML text.
        where: Name of the source used in messages.
        base_dir: Folder a relative ``scenario`` path resolves against.

    Raises:
        SweepError: As :func:`load_sweep`.

    Examples:
        >>> import qbss_pin as qp
        >>> spec = qp.sweep_from_text('''
        ... name = "k_v"
        ... scenario = "paper"
        ... controllers = ["observer"]
        ... [set]
        ... "simulation.horizon" = 0.05
        ... [grid]
        ... "gains.k_v" = [10.0, 20.0]
        ... ''')
        >>> spec.name, spec.n_runs, spec.parameters
        ('k_v', 2, ('gains.k_v',))
    """
    try:
        table = tomllib.loads(text)
    except tomllib.TOMLDecodeError as exc:
        raise SweepError(f"{where}: not valid TOML: {exc}") from exc
    for key in table:
        if key not in _TOP_KEYS:
            raise SweepError(f"{where}: unknown key {key!r}; valid keys: {', '.join(_TOP_KEYS)}")
    name = _string(table, "name", where, Path(where).stem if where != "<text>" else "sweep")
    description = _string(table, "description", where, "")
    scenario = _base_scenario(table, where, Path(base_dir))
    controllers = _controllers(table.get("controllers", list(CONTROLLERS)), where)
    seed = _integer(table, "seed", where, 0, minimum=0)
    samples = _integer(table, "samples", where, 1, minimum=1)
    defaults = DEFAULT_SPATIAL_METRICS if scenario.spatial else DEFAULT_METRICS
    metrics = _metrics(table.get("metrics", list(defaults)), where, scenario)
    bound = _bound(table, "tracking_bound", where, 0.02, "m")
    rotation_bound = _bound(table, "rotation_bound", where, None, "rad")
    if rotation_bound is not None:
        metrics = tuple(dict.fromkeys([*metrics, ROTATION_METRIC]))
    grid = tuple(_grid_entry(where, k, v, scenario) for k, v in _section(table, "grid", where))
    random = tuple(
        _random_entry(where, k, v, scenario) for k, v in _section(table, "random", where)
    )
    names = [n for n, _ in grid] + [n for n, _ in random]
    for n in set(names):
        if names.count(n) > 1:
            raise SweepError(f"{where}: parameter {n!r} is both in [grid] and in [random]")
    spec = SweepSpec(
        name=name,
        description=description,
        scenario=scenario,
        controllers=controllers,
        seed=seed,
        samples=samples,
        grid=grid,
        random=random,
        metrics=metrics,
        tracking_bound=bound,
        source=where,
        text=text,
        noise_seed_fixed="plant.noise.seed" in dict(_section(table, "set", where)),
        rotation_bound=rotation_bound,
    )
    _warn_noise_in_continuous_time(spec)
    if spec.n_runs > MAX_RUNS:
        raise SweepError(
            f"{where}: the sweep has {spec.n_runs} runs (grid {spec.n_grid_points} x samples "
            f"{samples} x controllers {len(controllers)}); at most {MAX_RUNS} are allowed"
        )
    return spec


def _string(table: dict[str, Any], key: str, where: str, default: str) -> str:
    value = table.get(key, default)
    if not isinstance(value, str):
        raise SweepError(f"{where}: {key} = {value!r} must be a string")
    return value


def _bound(
    table: dict[str, Any], key: str, where: str, default: float | None, unit: str
) -> float | None:
    """A success threshold: a finite number > 0 [unit], or ``default`` when absent."""
    if key not in table:
        return default
    value = table[key]
    if isinstance(value, bool) or not isinstance(value, (int, float)) or not value > 0:
        raise SweepError(f"{where}: {key} = {value!r} must be a number > 0 [{unit}]")
    if not math.isfinite(value):
        raise SweepError(f"{where}: {key} = {value!r} must be finite")
    return float(value)


def _integer(table: dict[str, Any], key: str, where: str, default: int, minimum: int) -> int:
    value = table.get(key, default)
    if isinstance(value, bool) or not isinstance(value, int) or value < minimum:
        raise SweepError(f"{where}: {key} = {value!r} must be an integer >= {minimum}")
    return value


def _base_scenario(table: dict[str, Any], where: str, base_dir: Path) -> Scenario:
    """The named scenario with ``[set]`` applied."""
    name = table.get("scenario", "paper")
    if not isinstance(name, str):
        raise SweepError(f"{where}: scenario = {name!r} must be a scenario name or path")
    candidate = base_dir / name
    try:
        scenario = load_scenario(candidate if candidate.is_file() else name)
    except ScenarioError as exc:
        raise SweepError(f"{where}: scenario = {name!r}: {exc}") from exc
    fixed = dict(_section(table, "set", where))
    for key in fixed:
        if key.startswith("cell."):
            raise SweepError(
                f"{where}: [set] {key}: cell parameters go in [grid] (one value: [x]) or "
                "[random]; [set] takes scenario keys"
            )
    try:
        return with_values(scenario, fixed, f"{where} [set]")
    except ScenarioError as exc:
        raise SweepError(str(exc)) from exc


def _section(table: dict[str, Any], section: str, where: str) -> list[tuple[str, Any]]:
    """Entries of ``[section]`` as dotted keys (quoted ``"gains.k_v"`` or nested tables)."""
    value = table.get(section, {})
    if not isinstance(value, dict):
        raise SweepError(f"{where}: {section} must be a table ([{section}])")
    out: list[tuple[str, Any]] = []

    def walk(sub: dict[str, Any], prefix: str) -> None:
        for key, item in sub.items():
            dotted = prefix + key
            leaf = not isinstance(item, dict) or (section == "random" and _is_distribution(item))
            if leaf:
                out.append((dotted, item))
            else:
                walk(item, dotted + ".")

    walk(value, "")
    return out


def _is_distribution(item: dict[str, Any]) -> bool:
    return len(item) == 1 and next(iter(item)) in DISTRIBUTIONS


def _check_parameter(where: str, name: str, value: Any) -> Any:
    """Validate one value of a parameter (scenario or cell key); return it normalised."""
    try:
        if name.startswith("cell."):
            return check_cell_value(where, name[len("cell.") :], value)
        if name not in scenario_keys():
            cells = ", ".join(f"cell.{k}" for k in CELL_PARAMETERS)
            raise SweepError(
                f"{where}: unknown parameter {name!r}; valid: the scenario keys "
                f"({', '.join(scenario_keys())}) and the cell keys ({cells})"
            )
        checked = check_scenario_value(where, name, value)
        return list(checked) if isinstance(checked, tuple) else checked
    except (ScenarioError, ParameterError) as exc:
        raise SweepError(str(exc)) from exc


def _grid_entry(
    where: str, name: str, values: Any, scenario: Scenario
) -> tuple[str, tuple[Any, ...]]:
    place = f"{where} [grid] {name}"
    if not isinstance(values, list) or not values:
        raise SweepError(f"{place}: expected a non-empty list of values, got {values!r}")
    checked = tuple(_check_parameter(place, name, v) for v in values)
    if not name.startswith("cell."):
        for v in checked:  # each value alone must give a consistent scenario
            try:
                with_values(scenario, {name: v}, place)
            except ScenarioError as exc:
                raise SweepError(str(exc)) from exc
    return name, checked


def _random_entry(
    where: str, name: str, value: Any, scenario: Scenario
) -> tuple[str, Distribution]:
    place = f"{where} [random] {name}"
    valid = "; ".join(f"{{ {k} = {v} }}" for k, v in DISTRIBUTIONS.items())
    if not isinstance(value, dict) or not _is_distribution(value):
        raise SweepError(f"{place}: {value!r} is not a distribution; valid: {valid}")
    kind, args = next(iter(value.items()))
    if not isinstance(args, list):
        raise SweepError(f"{place}: {kind} takes a list {DISTRIBUTIONS[kind]}, got {args!r}")
    numeric = kind != "choice"
    if numeric and (
        len(args) != 2 or any(isinstance(a, bool) or not isinstance(a, (int, float)) for a in args)
    ):
        raise SweepError(f"{place}: {kind} takes two numbers {DISTRIBUTIONS[kind]}, got {args!r}")
    if numeric and not all(math.isfinite(a) for a in args):
        raise SweepError(f"{place}: {kind} arguments must be finite, got {args!r}")
    kind_of_key = "float" if name.startswith("cell.") else scenario_key_kind(_known(place, name))
    if kind in ("uniform", "loguniform", "normal") and kind_of_key != "float":
        raise SweepError(
            f"{place}: {kind} draws real numbers but {name} is {kind_of_key}; use integers or "
            "choice"
        )
    if kind == "integers" and kind_of_key not in ("int", "float"):
        raise SweepError(f"{place}: integers draws numbers but {name} is {kind_of_key}")
    if kind in ("uniform", "loguniform", "integers"):
        low, high = args
        if not low < high and not (kind == "integers" and low == high):
            raise SweepError(f"{place}: {kind} needs low < high, got {args!r}")
        if kind == "loguniform" and low <= 0:
            raise SweepError(f"{place}: loguniform needs 0 < low, got {args!r}")
        if kind == "integers" and not all(float(a).is_integer() for a in args):
            raise SweepError(f"{place}: integers needs integer bounds, got {args!r}")
        for bound in args:  # both ends inside the key's valid range
            _check_parameter(place, name, int(bound) if kind == "integers" else float(bound))
        if kind == "integers":
            args = [int(a) for a in args]
    elif kind == "normal":
        if args[1] < 0:
            raise SweepError(f"{place}: normal needs std >= 0, got {args!r}")
        _check_parameter(place, name, float(args[0]))
    else:  # choice
        if not args:
            raise SweepError(f"{place}: choice needs at least one value")
        args = [_check_parameter(place, name, v) for v in args]
    if not name.startswith("cell."):  # as a grid value: each end (or choice) must fit the
        # scenario, e.g. a spatial-only key is refused on a planar one before anything runs
        ends = args[:1] if kind == "normal" else args
        for v in ends:
            try:
                with_values(scenario, {name: _check_parameter(place, name, v)}, place)
            except ScenarioError as exc:
                raise SweepError(str(exc)) from exc
    return name, Distribution(kind, tuple(args))


def _known(place: str, name: str) -> str:
    if name not in scenario_keys():
        _check_parameter(place, name, 0.0)  # raises with the list of valid names
    return name


def _controllers(value: Any, where: str) -> tuple[str, ...]:
    if isinstance(value, str):
        value = list(CONTROLLERS) if value == "all" else [value]
    if not isinstance(value, list) or not value:
        raise SweepError(f"{where}: controllers = {value!r} must be a non-empty list")
    from qbss_pin.studies.builders import controller_names

    valid = controller_names()
    for c in value:
        if c not in valid:
            raise SweepError(
                f"{where}: controllers: unknown controller {c!r}; valid: {', '.join(valid)} "
                "(register your own with qbss_pin.register_controller before loading the sweep)"
            )
    if len(set(value)) != len(value):
        raise SweepError(f"{where}: controllers = {value!r} lists a controller twice")
    return tuple(value)


def _planar_counterpart(metric: str) -> str:
    """What a planar sweep records instead of the spatial ``metric`` (for the message)."""
    if "rotation" in metric:
        return "its orientation error: rms_orientation_error_last_half_rad and the like"
    if "moment" in metric:
        return "its internal force has no moment part: rms_internal_force_error_N and the like"
    return "its path's width: path_width_x_m, rms_position_error_last_half_per_path_width"


def _metrics(value: Any, where: str, scenario: Scenario) -> tuple[str, ...]:
    if not isinstance(value, list) or not all(isinstance(m, str) for m in value):
        raise SweepError(f"{where}: metrics = {value!r} must be a list of metric names")
    valid = SWEEP_METRICS if scenario.spatial else _PLANAR_SWEEP_METRICS
    for m in value:
        if m in SPATIAL_SWEEP_METRICS and not scenario.spatial:
            raise SweepError(
                f"{where}: metrics: {m!r} is a metric of spatial runs (six task axes); the "
                f"scenario {scenario.name!r} (cell {scenario.cell!r}) is planar "
                f"({_planar_counterpart(m)}); a spatial scenario: ur5-pair-spatial, "
                "panda-pair-spatial or a file naming a spatial cell"
            )
        if m not in valid:
            raise SweepError(f"{where}: metrics: unknown metric {m!r}; valid: {', '.join(valid)}")
    ordered = [TRACKING_METRIC] + [m for m in value if m != TRACKING_METRIC]
    return tuple(dict.fromkeys(ordered))


__all__ = [
    "DEFAULT_METRICS", "DEFAULT_SPATIAL_METRICS", "DISTRIBUTIONS", "ROTATION_METRIC",
    "SPATIAL_SWEEP_METRICS", "SWEEP_METRICS", "TRACKING_METRIC", "Distribution",
    "RunTask", "SweepError", "SweepSpec", "SweepWarning", "load_sweep", "shipped_sweeps",
    "sweep_from_text", "sweep_path",
]  # fmt: skip
