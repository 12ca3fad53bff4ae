"""One simulation run: time series, controller signals and metadata; saved and loaded whole.

A :class:`SimulationResult` is written as two files side by side: ``NAME.npz`` (the arrays;
those that compress are compressed, on every core: :mod:`~qbss_pin.simulation.npz_writer`)
and ``NAME.json`` (the metadata: scenario, options, package versions, status and, for a
failed run, what failed and when). Both are written atomically, the JSON last, so a reader
that finds the JSON finds a complete pair.
"""

from __future__ import annotations

import json
import platform
import zipfile
from collections.abc import Iterator, Mapping
from dataclasses import dataclass, field, fields
from pathlib import Path
from typing import Any

import numpy as np
from numpy.typing import NDArray

from qbss_pin.errors import ArgumentTypeError, QbssPinError
from qbss_pin.simulation.npz_writer import write_npz
from qbss_pin.utils.arguments import checked_arguments
from qbss_pin.utils.atomic_io import atomic_path, write_text_atomic

Array = NDArray[np.float64]

#: Array fields and their shape per sample (excluding the time axis).
ARRAY_FIELDS: dict[str, tuple[int, ...]] = {
    "x_o": (3,),  # object pose [m, m, rad]
    "xd_o": (3,),  # object twist [m/s, m/s, rad/s]
    "xdd_o": (3,),  # object acceleration [m/s^2, m/s^2, rad/s^2]
    "x_d": (3,),  # desired pose (NaN without a reference)
    "xd_d": (3,),  # desired twist
    "xdd_d": (3,),  # desired acceleration
    "q": (6,),  # joint angles [rad] (unwrapped)
    "qd": (6,),  # joint rates [rad/s]
    "currents": (6,),  # armature currents [A]
    "voltages": (6,),  # applied voltages after saturation [V]
    "voltage_commands": (6,),  # controller output before saturation [V]
    "tau": (6,),  # motor torques at the joints K_t I [N m]
    "tau_d": (6,),  # disturbance torques [N m]
    "F": (6,),  # grasp wrenches on the object [N, N, N m]
    "F_I": (6,),  # internal force (true, not measured) [N, N, N m]
    "closure_residual": (),  # loop-closure residual by Pinocchio forward kinematics [m | rad]
}


class ResultFileError(QbssPinError):
    """A result file is missing, incomplete or not a qbss_pin result."""


class ResultNotFoundError(ResultFileError, FileNotFoundError):
    """There is no result file at the path given (nor at the path with ``.npz``)."""


class ResultTypeError(ArgumentTypeError):
    """An argument that should hold results holds something else (the message says what)."""


def package_versions() -> dict[str, str]:
    """Versions of qbss_pin and of the libraries that shape a result."""
    import numba
    import pinocchio
    import scipy

    from qbss_pin._version import __version__

    return {
        "qbss_pin": __version__,
        "pinocchio": pinocchio.__version__,
        "numpy": np.__version__,
        "scipy": scipy.__version__,
        "numba": numba.__version__,
        "python": platform.python_version(),
    }


@dataclass
class SimulationResult:
    """Recorded run of a plant and a controller.

    Attributes:
        t: Sample times (n,) [s].
        x_o ... closure_residual: see :data:`ARRAY_FIELDS` (each ``(n,) + shape``).
        controller_states: Controller state at each sample (n, n_states).
        signals: Controller signals by name, each (n, k) (e.g. ``sigma_hat``).
        metadata: JSON-serialisable description: ``controller``, ``mode``, ``options``,
            ``status`` ("completed" or "failed"), ``failure`` (``kind``, ``message``,
            ``time_s``, ``quantity``) for a failed run, ``warnings``, ``versions``,
            ``scenario`` (filled by the study), ``wall_time_s``.

    Examples:
        >>> import numpy as np
        >>> import qbss_pin as qp
        >>> result = qp.simulate_scenario("paper", "observer", horizon=0.05)
        >>> len(result), round(float(result.t[-1]), 3), result.completed  # samples, [s]
        (11, 0.05, True)
        >>> error = np.hypot(*result.position_error[:, :2].T)  # |(x, y) - (x_d, y_d)| [m]
        >>> round(float(error[0]), 4)  # the initial offset (0.05, -0.05) m
        0.0707
        >>> result.currents.shape, result.metadata["controller"]  # (n, 6) [A]
        ((11, 6), 'observer')
    """

    t: Array
    x_o: Array
    xd_o: Array
    xdd_o: Array
    x_d: Array
    xd_d: Array
    xdd_d: Array
    q: Array
    qd: Array
    currents: Array
    voltages: Array
    voltage_commands: Array
    tau: Array
    tau_d: Array
    F: Array
    F_I: Array
    closure_residual: Array
    controller_states: Array
    signals: dict[str, Array] = field(default_factory=dict)
    metadata: dict[str, Any] = field(default_factory=dict)

    # ------------------------------------------------------------------ convenience
    @property
    def completed(self) -> bool:
        """Whether the run reached its final time."""
        return self.metadata.get("status") == "completed"

    @property
    def failure(self) -> dict[str, Any] | None:
        """What stopped a failed run (``kind``, ``message``, ``time_s``, ``quantity``)."""
        return self.metadata.get("failure")

    @property
    def position_error(self) -> Array:
        """Tracking error ``x_o - x_d`` (n, 3) [m, m, rad].

        Of a spatial run (``x_o`` is ``[p, quaternion]``, (n, 7)): the recorded pose error
        ``[p - p_d; log3(R R_d^T)]`` (n, k) [m, rad] (the signal ``pose_error``), since a
        difference of quaternions is no error.
        """
        if self.x_o.ndim == 2 and self.x_o.shape[1] == 7:
            if "pose_error" not in self.signals:
                raise ResultFileError(
                    "this spatial result has no 'pose_error' signal (recorded by qp.simulate "
                    "on a SpatialPlant): the error of [p, quaternion] poses is not x_o - x_d"
                )
            return self.signals["pose_error"]
        return self.x_o - self.x_d

    def __len__(self) -> int:
        """Number of samples."""
        return len(self.t)

    # ------------------------------------------------------------------ persistence
    def save(self, path: str | Path) -> Path:
        """Write ``path`` (``.npz``) and its ``.json`` metadata atomically; return the npz path.

        Args:
            path: Destination; the suffix ``.npz`` is added if missing.
        """
        npz = Path(path)
        if npz.suffix != ".npz":
            npz = npz.with_suffix(".npz")
        arrays = {
            f.name: getattr(self, f.name)
            for f in fields(self)
            if f.name not in ("signals", "metadata")
        }
        for name, value in self.signals.items():
            arrays[f"signal__{name}"] = value
        # Serialise the metadata first: a failure here must not touch an earlier result.
        meta_text = json.dumps(self.metadata, indent=2, default=_json_default) + "\n"
        with atomic_path(npz) as tmp:
            write_npz(tmp, arrays)
        write_text_atomic(npz.with_suffix(".json"), meta_text)
        return npz

    @classmethod
    def load(cls, path: str | Path) -> SimulationResult:
        """Read a result written by :meth:`save`.

        Args:
            path: The ``.npz`` file, its ``.json`` sibling, or the path without a suffix
                (``.npz`` is added only to a path that does not exist).

        Raises:
            ResultNotFoundError: Nothing at ``path`` (nor at ``path`` with ``.npz``); also a
                ``FileNotFoundError``.
            ResultFileError: ``path`` exists but is not a qbss_pin result (another kind of
                file, a folder, a damaged archive), or its ``.json`` metadata is missing.
        """
        npz = _result_npz(path)
        meta_path = npz.with_suffix(".json")
        if not meta_path.is_file():
            raise ResultFileError(
                f"{npz} has no metadata beside it: {meta_path} is missing "
                "(a result is the pair NAME.npz + NAME.json written by SimulationResult.save)"
            )
        try:
            metadata = json.loads(meta_path.read_text())
        except (OSError, ValueError) as exc:
            raise ResultFileError(f"cannot read result {npz}: {meta_path}: {exc}") from exc
        if not isinstance(metadata, dict):
            raise ResultFileError(
                f"{npz} is not a qbss_pin result: {meta_path} holds a JSON "
                f"{type(metadata).__name__}, not an object"
            )
        if not zipfile.is_zipfile(npz):  # np.load would try other formats (even a pickle)
            raise ResultFileError(f"{npz} is not a qbss_pin result: not an npz archive")
        try:
            with np.load(npz, allow_pickle=False) as data:
                arrays = {k: data[k] for k in data.files}
        except (OSError, ValueError, EOFError, KeyError, zipfile.BadZipFile) as exc:
            raise ResultFileError(f"cannot read result {npz}: {exc}") from exc
        names = [f.name for f in fields(cls) if f.name not in ("signals", "metadata")]
        if "xdd_o" not in arrays and "x_o" in arrays:  # results written before 0.1 recorded it
            arrays["xdd_o"] = np.full_like(arrays["x_o"], np.nan)
        missing = [n for n in names if n not in arrays]
        if missing:
            raise ResultFileError(f"{npz} is not a qbss_pin result: missing {', '.join(missing)}")
        signals = {k[len("signal__") :]: v for k, v in arrays.items() if k.startswith("signal__")}
        return cls(**{n: arrays[n] for n in names}, signals=signals, metadata=metadata)


def _result_npz(path: str | Path) -> Path:
    """The ``.npz`` file of a result at ``path`` (see :meth:`SimulationResult.load`).

    Raises:
        ResultTypeError: ``path`` is not a path.
        ResultNotFoundError: Nothing there.
        ResultFileError: Something there that is not a result's npz file.
    """
    if not isinstance(path, (str, Path)) or isinstance(path, bool):
        raise ResultTypeError(
            f"path must be a str or pathlib.Path of a result's .npz file, got {_describe(path)}"
        )
    given = Path(path)
    if given.is_dir():
        found = sorted(str(p.relative_to(given)) for p in given.glob("*/result.npz"))
        inside = f"; it holds {', '.join(found)}" if found else ""
        raise ResultFileError(
            f"{given} is a folder, not a result file (a study folder holds "
            f"<controller>/result.npz{inside})"
        )
    if given.exists():
        if given.suffix == ".npz":
            return given
        if given.suffix == ".json" and given.with_suffix(".npz").is_file():
            return given.with_suffix(".npz")  # the metadata half of a pair
        raise ResultFileError(
            f"{given} is not a qbss_pin result: a result is a .npz file "
            "(with its .json metadata beside it) written by SimulationResult.save"
        )
    npz = given if given.suffix == ".npz" else given.with_suffix(".npz")
    if npz != given and npz.is_file():
        return npz
    tried = f" (nor {npz})" if npz != given else ""
    raise ResultNotFoundError(f"result file not found: {given}{tried}")


def _json_default(value: Any) -> Any:
    if isinstance(value, np.ndarray):
        return value.tolist()
    if isinstance(value, (np.floating, np.integer)):
        return value.item()
    if isinstance(value, Path):
        return str(value)
    raise TypeError(f"not JSON serialisable: {type(value).__name__}")


@checked_arguments
def load_result(path: str | Path) -> SimulationResult:
    """Load a run saved by :meth:`SimulationResult.save` (``result.npz`` + ``result.json``).

    Args:
        path: The ``.npz`` file (its ``.json`` sibling holds the metadata), e.g.
            ``out/paper/observer/result.npz`` of a study; or that ``.json``, or the path
            without its suffix (``.npz`` is added only to a path that does not exist).

    Returns:
        The run, with every recorded signal and its metadata.

    Raises:
        ResultNotFoundError: No file at ``path`` (nor at ``path`` with ``.npz``); also a
            ``FileNotFoundError``.
        ResultFileError: ``path`` exists but is not a qbss_pin result (another kind of file, a
            folder, a damaged archive, no ``.json`` beside it); the message says which.

    Examples:
        >>> import tempfile, pathlib
        >>> import qbss_pin as qp
        >>> run = qp.simulate_scenario("paper", "full", horizon=0.05)
        >>> path = run.save(pathlib.Path(tempfile.mkdtemp()) / "full.npz")
        >>> again = qp.load_result(path)
        >>> bool((again.x_o == run.x_o).all()), again.metadata["controller"]
        (True, 'full')
    """
    return SimulationResult.load(path)


#: The forms a function that takes several results accepts (quoted in error messages).
RESULT_FORMS = (
    "one SimulationResult, a mapping {name: SimulationResult} or a sequence of SimulationResults"
)


def _describe(value: Any) -> str:
    """``type 'repr'`` of a value, the repr cut to 60 characters."""
    text = repr(value)
    if len(text) > 60:
        text = text[:57] + "..."
    return f"{type(value).__name__} {text}"


def _hint(value: Any) -> str:
    if isinstance(value, (str, Path)):
        return " (a path or a name: read a saved run with qp.load_result(path) first)"
    return ""


def as_result(result: Any, parameter: str = "result") -> SimulationResult:
    """``result`` itself if it is a :class:`SimulationResult`, else a clear error.

    Args:
        result: What the caller passed.
        parameter: The caller's parameter name, quoted in the error.

    Raises:
        ResultTypeError: ``result`` is not a :class:`SimulationResult` (a ``TypeError``).
    """
    if isinstance(result, SimulationResult):
        return result
    raise ResultTypeError(
        f"{parameter} must be a SimulationResult, got {_describe(result)}{_hint(result)}"
    )


def named_results(results: Any, parameter: str = "results") -> Mapping[str, SimulationResult]:
    """Results in any accepted form as one mapping ``{name: SimulationResult}``, in order.

    Accepted forms:

    - one :class:`SimulationResult`: named by its controller (``metadata["controller"]``,
      ``"run"`` without one);
    - a mapping ``{name: SimulationResult}`` (e.g. :attr:`StudyOutcome.results`): kept as
      it is; a value is checked when it is read, so a study folder's lazily read runs stay
      unread until used;
    - a sequence (list, tuple) of results: each named by its controller, made unique when
      repeated (``"observer"``, ``"observer-2"``, ...).

    Args:
        results: What the caller passed.
        parameter: The caller's parameter name, quoted in the error.

    Returns:
        The runs by name (possibly empty).

    Raises:
        ResultTypeError: ``results`` is none of these forms, a key is not a string, or an
            element is not a :class:`SimulationResult` (a ``TypeError``); the message names
            ``parameter`` and says what it got.

    Examples:
        >>> import qbss_pin as qp
        >>> from qbss_pin.simulation.result import named_results
        >>> run = qp.simulate_scenario("paper", "observer", horizon=0.02)
        >>> list(named_results([run, run]))
        ['observer', 'observer-2']
        >>> list(named_results(run)), list(named_results({"mine": run}))
        (['observer'], ['mine'])
    """
    if isinstance(results, SimulationResult):
        return {_controller_name(results): results}
    if isinstance(results, Mapping):
        for key in results:
            if not isinstance(key, str):
                raise ResultTypeError(
                    f"{parameter}: a mapping's keys must be run names (str), got {_describe(key)}"
                )
        return _CheckedResults(results, parameter)
    if isinstance(results, (list, tuple)):
        out: dict[str, SimulationResult] = {}
        for i, item in enumerate(results):
            as_result(item, f"{parameter}[{i}]")
            base = _controller_name(item)
            name, k = base, 2
            while name in out:
                name, k = f"{base}-{k}", k + 1
            out[name] = item
        return out
    raise ResultTypeError(
        f"{parameter} must be {RESULT_FORMS}; got {_describe(results)}{_hint(results)}"
    )


def _controller_name(result: SimulationResult) -> str:
    name = result.metadata.get("controller") if isinstance(result.metadata, dict) else None
    return name if isinstance(name, str) and name else "run"


class _CheckedResults(Mapping[str, SimulationResult]):
    """A mapping of runs whose values are checked as they are read."""

    def __init__(self, results: Mapping[str, Any], parameter: str) -> None:
        self._results = results
        self._parameter = parameter

    def __getitem__(self, name: str) -> SimulationResult:
        return as_result(self._results[name], f"{self._parameter}[{name!r}]")

    def __contains__(self, name: object) -> bool:
        return name in self._results

    def __iter__(self) -> Iterator[str]:
        return iter(self._results)

    def __len__(self) -> int:
        return len(self._results)

    def __repr__(self) -> str:
        return repr(self._results)
