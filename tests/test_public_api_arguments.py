"""Every public call refuses a wrong argument with a clear error, before any work starts.

The test walks ``qbss_pin.__all__``. For each public function and each class a user builds,
it starts from a valid call (:data:`VALID`, cheap: a scenario shortened to 10 ms, files in
a temporary folder) and replaces one parameter at a time with values that are wrong for
its annotation (an ``object()``, ``None`` where ``None`` is not allowed, a complex number,
bytes, a list holding an object, a mapping, text where a number belongs), drawn by
hypothesis from the signature. Every such call must raise a
:class:`~qbss_pin.errors.QbssPinError` or a ``TypeError``/``ValueError`` whose message names
the parameter; an ``AttributeError``, ``IndexError`` or ``KeyError`` (or anything else)
from inside the package fails the test, as does a call that accepts the value.

Names that are not walked are listed in :data:`NOT_WALKED` with the reason (records the
package fills in, abstract bases, a live viewer), so that a new public name is walked
unless someone says why not.
"""

from __future__ import annotations

import functools
import inspect
import math
import re
from collections.abc import Callable
from pathlib import Path
from typing import Any

import pytest
from hypothesis import HealthCheck, given, settings
from hypothesis import strategies as st

import qbss_pin as qp

#: Public names not walked, and why.
NOT_WALKED: dict[str, str] = {
    "Approximator": "abstract base class (users subclass it)",
    "AdaptiveTaskSpaceController": "abstract base of the three walked adaptive controllers",
    "Controller": "abstract base class (users subclass it)",
    "Trajectory": "a protocol (anything with evaluate(t))",
    "CellViewer": "needs a live Meshcat visualizer; open_viewer is walked",
    "Measurements": "a record the plant fills in for a controller",
    "ObjectSpaceDynamics": "a record the cell returns",
    "SimulationResult": "a record the engine fills in (load_result is walked)",
    "StudyOutcome": "a record run_study returns",
    "SweepOutcome": "a record run_sweep returns",
    "SweepSpec": "a record load_sweep/sweep_from_text build (both walked)",
    "CellDescription": "a record load_cell_description builds (walked)",
    "Scenario": "built by load_scenario/with_values (both walked, validated by one table)",
    "controller_names": "takes no argument",
    "shipped_cells": "takes no argument",
    "shipped_scenarios": "takes no argument",
    "NoDisturbance": "takes no argument",
    "SpatialMeasurements": "a record the spatial plant fills in for a controller",
    "shipped_spatial_cells": "takes no argument",
}

#: Parameters not walked, and why (the value is passed on untouched by design).
NOT_WALKED_PARAMETERS: dict[tuple[str, str], str] = {
    ("make_approximator", "params"): "**params: the approximator's own keywords",
    ("run_study", "log"): "any callable taking a line; called only once runs start",
    ("compare_approximators", "log"): "any callable taking a line",
    ("open_viewer", "zmq_url"): "connects to a server (not started here)",
    ("open_viewer", "host"): "starts a server (checked by tests/test_viewer_server.py)",
    ("open_viewer", "forces"): "checked by CellViewer once a server runs",
    ("open_viewer", "cell"): "checked by CellViewer once a server runs",
}

#: Walked parameters whose checks are still to be written (none now: issue 27's spatial names
#: are checked). Strict expected failures, so that a mark goes as soon as its check arrives:
#: `@checked_arguments` on the class or function, and the call's own range checks.
ARGUMENT_CHECKS_PENDING: frozenset[tuple[str, str]] = frozenset()
#: The same for the malformed values (NaN, -inf).
MALFORMED_CHECKS_PENDING: frozenset[tuple[str, str]] = frozenset()


def _case(name: str, parameter: str, pending: frozenset[tuple[str, str]]):
    marks = (
        [pytest.mark.xfail(strict=True, reason="argument check pending")]
        if (name, parameter) in pending
        else []
    )
    return pytest.param(name, parameter, id=f"{name}-{parameter}", marks=marks)


#: Exceptions a wrong argument may end in.
ACCEPTED = (qp.QbssPinError, TypeError, ValueError)


class _Context:
    """Valid arguments, built once: a 10 ms scenario, its cell, plant, a short result."""

    def __init__(self, folder: Path) -> None:
        self.folder = folder
        self.scenario = qp.with_horizon(qp.load_scenario("paper"), 0.01)
        self.cell = qp.build_cell(self.scenario)
        self.plant = qp.build_plant(self.scenario, self.cell)
        self.trajectory = qp.build_trajectory(self.scenario)
        self.regressor = qp.build_regressor(self.scenario)
        self.controller = qp.build_controller("observer", self.scenario, self.cell)
        self.y0 = qp.initial_plant_state(self.scenario, self.plant)
        self.result = qp.simulate_scenario(self.scenario, "observer", progress=False)
        self.result_path = self.result.save(folder / "run.npz")
        self.sweep = qp.sweep_from_text(
            'name = "tiny"\nscenario = "paper"\ncontrollers = ["full"]\n'
            '[grid]\n"gains.k_v" = [15.0]\n'
        )
        self.urdf = Path(qp.CooperativeCell.default().arms[0].urdf_path)

    def out(self, name: str) -> Path:
        return self.folder / name

    # the spatial cell, built on first use (only the spatial names' walks need it)
    @functools.cached_property
    def spatial_described(self):
        return qp.load_spatial_cell_description("ur5-pair-spatial")

    @functools.cached_property
    def spatial_cell(self) -> qp.SpatialCell:
        return self.spatial_described.build()

    @functools.cached_property
    def spatial_path(self) -> qp.SpatialLemniscate:
        return qp.SpatialLemniscate(center=tuple(self.spatial_described.nominal_pose.translation))


#: A valid call of each walked name: ``(args, kwargs)`` from the context.
VALID: dict[str, Callable[[_Context], tuple[tuple, dict]]] = {
    "FilteredErrorController": lambda c: ((c.cell, c.trajectory, c.regressor), {}),
    "FullStateController": lambda c: ((c.cell, c.trajectory, c.regressor), {}),
    "ObserverController": lambda c: ((c.cell, c.trajectory, c.regressor), {}),  # as keywords
    "TaskSpacePID": lambda c: ((c.cell, c.trajectory), {}),
    "SpatialFullStateController": lambda c: ((c.spatial_cell, c.spatial_path, c.regressor), {}),
    "SpatialFilteredErrorController": lambda c: (
        (c.spatial_cell, c.spatial_path, c.regressor),
        {},
    ),
    "SpatialObserverController": lambda c: ((c.spatial_cell, c.spatial_path, c.regressor), {}),
    "SpatialLemniscate": lambda c: ((), {}),
    "SpatialArm": lambda c: (("ur5",), {}),
    "SpatialCell": lambda c: (
        (c.spatial_cell.arms, qp.SpatialObject(), c.spatial_cell.grasps),
        {},
    ),
    "SpatialObject": lambda c: ((), {}),
    "SpatialPlant": lambda c: ((c.spatial_cell,), {}),
    "check_spatial_path": lambda c: ((c.spatial_cell, c.spatial_path, 0.1), {"step": 0.1}),
    "load_spatial_cell": lambda c: (("ur5-pair-spatial",), {}),
    "load_spatial_cell_description": lambda c: (("ur5-pair-spatial",), {}),
    "ConstantPose": lambda c: ((), {}),
    "ControlGains": lambda c: ((), {}),
    "Lemniscate": lambda c: ((), {}),
    "PaperPrintedPath": lambda c: ((), {}),
    "CooperativeCell": lambda c: (
        ((c.urdf, c.urdf), ((-0.7, 0.5, 0.0), (0.7, 0.5, 0.0)), qp.RigidObject()),
        {},
    ),
    "CooperativePlant": lambda c: ((c.cell,), {}),
    "DCMotor": lambda c: ((), {}),
    "DigitalInternalForceLaw": lambda c: ((0.1, 10.0, 100.0), {}),
    "DivergenceLimits": lambda c: ((), {}),
    "PaperDisturbance": lambda c: ((), {}),
    "PlanarArm": lambda c: ((c.urdf,), {}),
    "QBSSBasis": lambda c: ((), {}),
    "QBSSParameters": lambda c: ((), {}),
    "Regressor": lambda c: ((qp.QBSSBasis(),), {}),
    "RigidObject": lambda c: ((), {}),
    "SensorNoise": lambda c: ((), {}),
    "SimulationOptions": lambda c: ((), {}),
    "box_object_urdf": lambda c: (("box", (0.5, 0.1, 0.05), 1.0), {}),
    "planar_arm_urdf": lambda c: (("arm", (1.4, 1.2, 0.4), (3.0, 2.5, 1.0)), {}),
    "build_cell": lambda c: ((c.scenario,), {}),
    "build_controller": lambda c: (("observer", c.scenario, c.cell), {}),
    "build_internal_force_law": lambda c: ((c.scenario, c.cell), {}),
    "build_plant": lambda c: ((c.scenario, c.cell), {}),
    "build_regressor": lambda c: ((c.scenario,), {}),
    "build_trajectory": lambda c: ((c.scenario,), {}),
    "check_workspace": lambda c: ((c.scenario,), {}),
    "compare_approximators": lambda c: (
        (c.scenario,),
        {"sizes": (3,), "names": ("qbss",), "out": c.out("compare"), "log": lambda _: None},
    ),
    "initial_plant_state": lambda c: ((c.scenario, c.plant), {}),
    "internal_force_sample_bound": lambda c: ((qp.DCMotor(), 1000.0), {}),
    "inline_html": lambda c: ((c.result,), {"fps": 10.0}),
    "load_cell": lambda c: (("default",), {}),
    "load_cell_description": lambda c: (("default",), {}),
    "load_result": lambda c: ((c.result_path,), {}),
    "load_scenario": lambda c: (("paper",), {}),
    "load_sweep": lambda c: (("gains",), {}),
    "make_approximator": lambda c: (("qbss",), {}),
    "open_viewer": lambda c: ((), {"results": c.result}),
    "plot_study": lambda c: ((c.result, c.out("figures")), {"only": ["fig1_xy_path"]}),
    "read_sweep_table": lambda c: ((c.out("no-sweep"),), {}),
    "register_controller": lambda c: (("walk-test", lambda *a: c.controller), {"replace": True}),
    "run_metrics": lambda c: ((c.result,), {}),
    "run_study": lambda c: (
        (c.scenario, ["full"], c.out("study")),
        {"force": True, "progress": False, "log": lambda _: None, "outputs": "metrics"},
    ),
    "run_sweep": lambda c: (
        (c.sweep,),
        {"out": c.out("sweep"), "force": True, "progress": False, "max_runs": 1},
    ),
    "scenario_to_toml": lambda c: ((c.scenario,), {}),
    "simulate": lambda c: (
        (c.plant, c.controller, c.y0, qp.SimulationOptions(t_final=0.01, progress=False)),
        {},
    ),
    "simulate_scenario": lambda c: ((c.scenario, "observer"), {"progress": False}),
    "simulation_options": lambda c: ((c.scenario,), {}),
    "stability_report": lambda c: (
        (c.scenario, c.out("stability")),
        {
            "controllers": ["observer"],
            "gains": [3000.0],
            "low": 2e3,
            "high": 2.2e3,
            "horizon": 0.01,
        },
    ),
    "sweep_from_text": lambda c: (
        ('name = "t"\nscenario = "paper"\ncontrollers = ["full"]\n',),
        {},
    ),
    "with_horizon": lambda c: ((c.scenario, 0.02), {}),
    "with_values": lambda c: ((c.scenario, {"gains.k_v": 20.0}), {}),
    "write_html": lambda c: ((c.result, c.out("run.html")), {"fps": 10.0}),
    "write_report": lambda c: ((c.result, None, c.out("report"), None, []), {}),
    "write_summary": lambda c: ((c.out("no-sweep"),), {}),
}


def _walked() -> list[str]:
    names = []
    for name in qp.__all__:
        value = getattr(qp, name, None)
        if not callable(value) or name in NOT_WALKED:
            continue
        if inspect.isclass(value) and issubclass(value, BaseException):
            continue  # the errors themselves
        names.append(name)
    return sorted(names)


WALKED = _walked()


def test_every_public_callable_is_walked_or_says_why_not() -> None:
    assert set(NOT_WALKED) <= set(qp.__all__)
    assert set(WALKED) == set(VALID), "a public callable without a valid call in VALID"


# ---------------------------------------------------------------------- wrong values
class _Opaque:
    """A value of no type any parameter takes."""

    def __repr__(self) -> str:
        return "<opaque>"


def _wrong_values(annotation: str) -> list[tuple[str, Any]]:
    """Values of types ``annotation`` (a string: the package uses postponed annotations)
    does not allow, each with a label."""
    a = annotation.replace(" ", "")
    allows_any = a in ("", "Any") or a.startswith("Any|") or a.endswith("|Any")
    if allows_any:
        return []
    numeric = any(k in a for k in ("float", "int", "ArrayLike", "Array", "Pose2"))
    textual = any(k in a for k in ("str", "Path"))
    sequence = any(k in a for k in ("Sequence", "tuple", "list", "Collection", "Array"))
    mapping = any(k in a for k in ("Mapping", "dict"))
    values: list[tuple[str, Any]] = [("an object", _Opaque()), ("bytes", b"\x00raw")]
    if "None" not in a.split("|"):
        values.append(("None", None))
    if not ("ArrayLike" in a or a in ("Array", "np.ndarray")):
        values.append(("a complex number", 1 + 2j))
    if not mapping:
        values.append(("a mapping", {"key": _Opaque()}))
    if sequence or mapping:
        values.append(("a list holding an object", [_Opaque()]))
    elif not textual:
        values.append(("a list", [1.0, 2.0]))
    if numeric and not textual:
        values.append(("text", "1.0 m"))
    if "Callable" in a or "Factory" in a:
        values = [v for v in values if v[0] != "None" or "None" not in a]
    return values


def _signature(name: str) -> inspect.Signature:
    """The call's signature; a class that passes ``*args, **kwargs`` on to its base gets the
    base's parameters too (the three adaptive controllers)."""
    value = getattr(qp, name)
    own = inspect.signature(value)
    kinds = {p.kind for p in own.parameters.values()}
    if not inspect.isclass(value) or inspect.Parameter.VAR_POSITIONAL not in kinds:
        return own
    named = [p for p in own.parameters.values() if p.kind is p.KEYWORD_ONLY]
    base = inspect.signature(value.__mro__[1])
    merged = [p.replace(kind=p.KEYWORD_ONLY) for p in base.parameters.values()]
    merged += [p for p in named if p.name not in base.parameters]
    return inspect.Signature(merged)


def _parameters(name: str) -> list[inspect.Parameter]:
    skipped = {p for (n, p) in NOT_WALKED_PARAMETERS if n == name}
    return [p for p in _signature(name).parameters.values() if p.name not in skipped]


CASES = [
    _case(name, p.name, ARGUMENT_CHECKS_PENDING)
    for name in WALKED
    for p in _parameters(name)
    if _wrong_values(str(p.annotation))
]


@pytest.fixture(scope="module")
def context(tmp_path_factory) -> _Context:
    return _Context(tmp_path_factory.mktemp("walk"))


def _call_with(
    context: _Context, name: str, parameter: str, value: Any
) -> tuple[Callable, tuple, dict]:
    args, kwargs = VALID[name](context)
    function = getattr(qp, name)
    signature = _signature(name)
    positional = [
        p.name
        for p in signature.parameters.values()
        if p.kind in (p.POSITIONAL_ONLY, p.POSITIONAL_OR_KEYWORD, p.KEYWORD_ONLY)
    ]
    arguments = dict(zip(positional, args, strict=False)) | dict(kwargs)
    arguments[parameter] = value
    params = signature.parameters
    call_args, call_kwargs = [], {}
    for p in params.values():
        if p.name not in arguments:
            continue
        if p.kind is p.POSITIONAL_ONLY:
            call_args.append(arguments[p.name])
        elif p.kind is p.VAR_POSITIONAL:
            call_args.extend(arguments[p.name])
        elif p.kind is p.VAR_KEYWORD:
            call_kwargs.update(arguments[p.name])
        else:
            call_kwargs[p.name] = arguments[p.name]
    return function, tuple(call_args), call_kwargs


def _names_the_parameter(message: str, parameter: str) -> bool:
    words = {parameter, parameter.replace("_", " "), parameter.replace("_", "-")}
    return any(
        re.search(rf"(?<![A-Za-z0-9_]){re.escape(w)}(?![A-Za-z0-9_])", message) for w in words
    )


@pytest.mark.parametrize(("name", "parameter"), CASES)
def test_a_wrong_argument_is_a_clear_error(context, name: str, parameter: str) -> None:
    annotation = str(_signature(name).parameters[parameter].annotation)
    candidates = _wrong_values(annotation)

    @settings(
        max_examples=len(candidates),
        deadline=None,
        derandomize=True,
        database=None,
        suppress_health_check=[HealthCheck.function_scoped_fixture, HealthCheck.too_slow],
    )
    @given(st.sampled_from(candidates))
    def check(case: tuple[str, Any]) -> None:
        label, value = case
        function, args, kwargs = _call_with(context, name, parameter, value)
        try:
            function(*args, **kwargs)
        except ACCEPTED as exc:
            message = str(exc)
            if not isinstance(exc, qp.QbssPinError):
                assert _names_the_parameter(message, parameter), (
                    f"{name}({parameter}={label}) raised {type(exc).__name__} without naming "
                    f"{parameter!r}: {message}"
                )
            assert message.strip(), f"{name}({parameter}={label}): an empty message"
        except Exception as exc:
            pytest.fail(
                f"{name}({parameter}={label}) raised {type(exc).__name__}: {exc}", pytrace=False
            )
        else:
            pytest.fail(f"{name}({parameter}={label}) accepted it", pytrace=False)

    check()


def _malformed_values(annotation: str) -> list[tuple[str, Any]]:
    """Values of the right type but impossible: NaN and -inf for a number, one item too
    many for a fixed-length tuple of numbers."""
    a = annotation.replace(" ", "")
    values: list[tuple[str, Any]] = []
    if a == "float" or a.startswith("float|"):
        values += [("NaN", math.nan), ("-inf", -math.inf)]
    if re.fullmatch(r"tuple\[(float|int)(,(float|int))+\]", a):
        values.append(("one item too many", (0.0,) * (a.count(",") + 2)))
    return values


MALFORMED = [
    _case(name, p.name, MALFORMED_CHECKS_PENDING)
    for name in WALKED
    for p in _parameters(name)
    if _malformed_values(str(p.annotation))
]


@pytest.mark.parametrize(("name", "parameter"), MALFORMED)
def test_a_malformed_argument_is_a_clear_error(context, name: str, parameter: str) -> None:
    annotation = str(_signature(name).parameters[parameter].annotation)
    for label, value in _malformed_values(annotation):
        function, args, kwargs = _call_with(context, name, parameter, value)
        try:
            function(*args, **kwargs)
        except ACCEPTED as exc:
            assert isinstance(exc, qp.QbssPinError) or _names_the_parameter(str(exc), parameter), (
                f"{name}({parameter}={label}) raised {type(exc).__name__}: {exc}"
            )
        except Exception as exc:
            pytest.fail(f"{name}({parameter}={label}) raised {type(exc).__name__}: {exc}")
        else:
            pytest.fail(f"{name}({parameter}={label}) accepted it")


def test_a_nan_number_is_refused_where_a_physical_number_belongs(context) -> None:
    for name in ("DCMotor", "RigidObject", "ControlGains", "SimulationOptions"):
        for p in _parameters(name):
            if str(p.annotation) != "float":
                continue
            with pytest.raises(ACCEPTED) as info:
                getattr(qp, name)(**{p.name: math.nan})
            assert _names_the_parameter(str(info.value), p.name) or isinstance(
                info.value, qp.QbssPinError
            )
