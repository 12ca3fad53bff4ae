"""The simulation engine: accuracy, sampled data, failure reporting, options, progress.

Scenario of every run: the default cell with the paper's disturbance (84), the lemniscate,
the object starting at rest at ``x_d(0) + (0.05, -0.05, 0)`` with holding currents, and the
task-space PID baseline (a model-free loop, not a controller of the paper).
"""

from __future__ import annotations

import json
import math
import re
import signal
import sys
import warnings

import numpy as np
import pytest

from qbss_pin.control.controller import Controller
from qbss_pin.control.pd_controller import TaskSpacePID
from qbss_pin.control.trajectories import Lemniscate
from qbss_pin.errors import (
    DivergenceError,
    LoopClosureError,
    NonFiniteStateError,
    ParameterError,
    SimulationError,
    SingularityError,
)
from qbss_pin.model.cooperative_cell import CooperativeCell
from qbss_pin.plant.cooperative_plant import CooperativePlant
from qbss_pin.plant.disturbance import PaperDisturbance
from qbss_pin.plant.measurements import Measurements, SensorNoise
from qbss_pin.simulation import continuous as continuous_module
from qbss_pin.simulation.engine import simulate
from qbss_pin.simulation.loop import _Loop
from qbss_pin.simulation.options import SampledDataWarning, SensorNoiseWarning, SimulationOptions
from qbss_pin.simulation.progress import _Progress
from qbss_pin.simulation.result import ARRAY_FIELDS, SimulationResult
from qbss_pin.simulation.sampled import sampled_data_warnings, sampled_loop_spectral_radius

PLANT_QUANTITIES = ("object pose", "object twist", "currents")
#: What a NaN controller output may be reported as (its own name, or the plant state it spoiled).
NAN_QUANTITIES = ("voltages (controller output)", *PLANT_QUANTITIES)


@pytest.fixture(scope="module")
def cell() -> CooperativeCell:
    return CooperativeCell.default()


@pytest.fixture(scope="module")
def plant(cell) -> CooperativePlant:
    return CooperativePlant(cell, PaperDisturbance())


@pytest.fixture(scope="module")
def y0(plant) -> np.ndarray:
    return plant.initial_state(Lemniscate().evaluate(0.0)[0] + np.array([0.05, -0.05, 0.0]))


def pid(cell, k_internal: float = 10.0, **gains) -> TaskSpacePID:
    return TaskSpacePID(cell, Lemniscate(), k_internal=k_internal, **gains)


# ---------------------------------------------------------------------- accuracy


def test_loop_closure_holds_along_a_driven_run(cell, plant, y0):
    r = simulate(plant, pid(cell), y0, SimulationOptions(t_final=10.0))
    assert r.completed
    assert len(r) == 2001 and r.t[-1] == pytest.approx(10.0)
    assert r.closure_residual.max() < 1e-10, r.closure_residual.max()
    # sanity: it is a driven run that tracks (DESIGN: about 4 mm with the default PID)
    assert np.abs(r.position_error[r.t > 5.0, :2]).max() < 1e-2
    assert np.abs(r.xd_o[:, :2]).max() > 0.3


def test_default_tolerances_agree_with_tight_tolerances(cell, plant, y0):
    """Measured: 4.3e-8 m in x_o and in the tracking error over 2.5 s."""
    default = simulate(plant, pid(cell), y0, SimulationOptions(t_final=2.5))
    tight = simulate(plant, pid(cell), y0, SimulationOptions(t_final=2.5, rtol=1e-10, atol=1e-12))
    np.testing.assert_array_equal(default.t, tight.t)
    assert np.abs(default.x_o - tight.x_o).max() < 1e-6
    assert np.abs(default.position_error - tight.position_error).max() < 1e-6
    assert np.abs(default.F_I - tight.F_I).max() < 1e-3  # [N]


@pytest.mark.parametrize("structured_jacobian", [True, False])
def test_compiled_bdf_agrees_with_scipys_bdf(cell, plant, y0, structured_jacobian):
    """method "BDF" (CompiledBDF) against "scipy-BDF" (SciPy's class) on a driven run: the
    same samples and, to rounding, the same solution (measured: 2e-13 m and 4e-11 A with
    the structured Jacobian, 4e-11 m and 1e-8 A with SciPy's finite differences)."""
    runs = [
        simulate(plant, pid(cell), y0, SimulationOptions(
            t_final=1.0, method=method, structured_jacobian=structured_jacobian))
        for method in ("BDF", "scipy-BDF")
    ]  # fmt: skip
    compiled, scipy = runs
    assert compiled.completed and scipy.completed
    assert compiled.metadata["options"]["method"] == "BDF"
    np.testing.assert_array_equal(compiled.t, scipy.t)
    assert np.abs(compiled.x_o - scipy.x_o).max() < 1e-9
    assert np.abs(compiled.currents - scipy.currents).max() < 1e-6
    # the step sequences differ by rounding only: within a few percent in the counts
    n_c, n_s = compiled.metadata["rhs_evaluations"], scipy.metadata["rhs_evaluations"]
    assert abs(n_c - n_s) <= 0.05 * n_s


def test_sampled_data_converges_to_continuous_at_first_order(cell, plant, y0):
    """Zero-order hold: the error halves per doubling of the rate (6.8e-4, 3.3e-4, 1.6e-4 m)."""
    t_final = 1.0
    reference = simulate(
        plant, pid(cell, 0.3), y0, SimulationOptions(t_final=t_final, rtol=1e-9, atol=1e-11)
    )
    differences = []
    for rate in (1000.0, 2000.0, 4000.0):
        with warnings.catch_warnings():
            warnings.simplefilter("error", SampledDataWarning)  # stable gains: no warning
            r = simulate(
                plant, pid(cell, 0.3), y0, SimulationOptions(t_final, mode="sampled", rate=rate)
            )
        assert r.completed and r.metadata["warnings"] == []
        np.testing.assert_allclose(r.t, reference.t, atol=1e-12)
        differences.append(np.abs(r.x_o - reference.x_o).max())
    d1, d2, d4 = differences
    assert d1 < 2e-3, differences
    assert d1 > d2 > d4, differences
    for ratio in (d1 / d2, d2 / d4):
        assert 1.7 < ratio < 2.4, differences


@pytest.mark.parametrize(
    ("k_internal", "rate", "stable"),
    [
        (0.3, 250.0, False),
        (0.3, 500.0, False),
        (0.3, 1000.0, True),
        (0.3, 4000.0, True),
        (1.0, 1000.0, False),
        (1.0, 2000.0, False),
        (1.0, 4000.0, True),
    ],
)
def test_sampled_loop_spectral_radius_predicts_stability(cell, y0, plant, k_internal, rate, stable):
    Y0 = np.concatenate([y0, np.zeros(3)])
    radius = sampled_loop_spectral_radius(plant, pid(cell, k_internal), Y0, rate)
    assert (radius < 1.0) == stable, radius


def test_sensor_noise_in_continuous_time_is_announced_with_its_cost(cell, y0):
    noisy = CooperativePlant(
        cell, PaperDisturbance(), sensor_noise=SensorNoise(force_std=0.1, rate=500.0)
    )
    with pytest.warns(SensorNoiseWarning) as caught:
        result = simulate(noisy, pid(cell, 0.3), y0, SimulationOptions(t_final=0.02))
    (text,) = [str(w.message) for w in caught if issubclass(w.category, SensorNoiseWarning)]
    assert "jump 10 times" in text and "every 2 ms" in text and "rate = 500" in text
    assert result.metadata["warnings"] == [text]
    # sampled data, or no noise: nothing to announce
    with warnings.catch_warnings():
        warnings.simplefilter("error", SensorNoiseWarning)
        sampled = SimulationOptions(t_final=0.02, mode="sampled", rate=1000.0)
        assert simulate(noisy, pid(cell, 0.3), y0, sampled).metadata["warnings"] == []
        clean = CooperativePlant(cell, PaperDisturbance())
        assert (
            simulate(clean, pid(cell, 0.3), y0, SimulationOptions(t_final=0.02)).metadata[
                "warnings"
            ]
            == []
        )


def test_sampled_data_instability_is_reported_before_the_run(cell, plant, y0):
    options = SimulationOptions(t_final=1.0, mode="sampled", rate=1000.0)
    Y0 = np.concatenate([y0, np.zeros(3)])
    messages = sampled_data_warnings(plant, pid(cell, 1.0), Y0, options)
    assert len(messages) == 1
    # before the run: turned into an error, the warning stops simulate before any step
    with warnings.catch_warnings():
        warnings.simplefilter("error", SampledDataWarning)
        with pytest.raises(SampledDataWarning):
            simulate(plant, pid(cell, 1.0), y0, options)
    with pytest.warns(SampledDataWarning) as caught, pytest.raises(DivergenceError) as info:
        simulate(plant, pid(cell, 1.0), y0, options)
    texts = [str(w.message) for w in caught if issubclass(w.category, SampledDataWarning)]
    assert texts == messages
    assert "1000 Hz" in texts[0] and "unstable" in texts[0]
    err = info.value
    assert err.kind == "divergence"
    assert err.time > 0.0
    assert err.quantity == "currents"
    assert err.result.metadata["warnings"] == texts
    assert err.result.metadata["status"] == "failed"
    assert sampled_loop_spectral_radius(plant, pid(cell, 1.0), Y0, 1000.0) > 1.0
    assert sampled_loop_spectral_radius(plant, pid(cell, 0.3), Y0, 1000.0) < 1.0


# ---------------------------------------------------------------------- failures


class NaNAfter(TaskSpacePID):
    """The PID, returning NaN voltages after ``t_nan``."""

    name = "nan-after"
    t_nan = 0.05

    def evaluate(self, t, z, meas):
        v, dz = super().evaluate(t, z, meas)
        if t > self.t_nan:
            v = np.full(6, np.nan)
        return v, dz


class NegativeDamping(TaskSpacePID):
    """The PID with a negative derivative gain (bypassing the gain validation)."""

    name = "negative-damping"

    def __init__(self, cell, kd: float):
        super().__init__(cell, Lemniscate(), k_internal=10.0)
        self.kd = np.full(3, kd)


class Push(Controller):
    """Holds the object's weight, cancels the back-EMF and pushes it along a constant wrench.

    A test device (it reads the cell's statics), not a controller: the object accelerates to
    the right until arm 1 (the left arm, whose wrist is farther from its base) stretches out.
    """

    name = "push"

    def __init__(self, plant: CooperativePlant, wrench):
        self.plant = plant
        self.wrench = np.asarray(wrench, dtype=float)

    def evaluate(self, t, z, meas: Measurements):
        cell, plant = self.plant.cell, self.plant
        push = cell.grasp_matrix_transpose_pinv(meas.x_o) @ self.wrench
        tau = cell.holding_torques(meas.x_o, meas.q) + cell.jacobian_ee_in_world(meas.q).T @ push
        v = plant.resistance * tau / plant.torque_per_ampere + plant.back_emf * meas.qd
        return v, np.zeros(0)


class WatchdogExpired(BaseException):
    """Raised by the watchdog of :func:`run_to_failure` (BaseException: nothing swallows it)."""


def run_to_failure(plant, controller, y0, options, cpu_limit: float = 120.0) -> SimulationError:
    """Run, expecting a SimulationError; any other outcome fails the test with a clear text.

    A watchdog (SIGPROF) stops a run that neither fails nor finishes after ``cpu_limit``
    seconds of this process's CPU time, so a hang in the engine fails the test instead of the
    suite. It counts CPU time, not wall time, so other processes loading the machine do not
    count; and the limit is far above what these runs cost (0.1-0.5 s, up to about 20 s when
    the kernels compile with a cold Numba cache, as in a fresh clone or after a kernel edit),
    so only a run that does not end reaches it.
    """

    def alarm(signum, frame):
        raise WatchdogExpired

    last_t = [math.nan]
    evaluate = controller.evaluate

    def tracking(t, z, meas):
        last_t[0] = t
        return evaluate(t, z, meas)

    controller.evaluate = tracking  # remembers how far the run got
    previous = signal.signal(signal.SIGPROF, alarm)
    signal.setitimer(signal.ITIMER_PROF, cpu_limit)
    try:
        simulate(plant, controller, y0, options)
    except SimulationError as exc:
        return exc
    except WatchdogExpired:
        pytest.fail(
            f"simulate neither failed nor finished within {cpu_limit:g} s of CPU time "
            f"(a {options.t_final:g} s {options.mode} run; expected a SimulationError); "
            f"it was still evaluating the controller at t = {last_t[0]:.10g} s"
        )
    except Exception as exc:  # the bug this helper reports
        pytest.fail(
            f"simulate raised {type(exc).__name__}: {exc!s} instead of a SimulationError "
            f"(so no failure time, no quantity and no partial result reach the caller)"
        )
    finally:
        signal.setitimer(signal.ITIMER_PROF, 0.0)
        signal.signal(signal.SIGPROF, previous)
    pytest.fail("the run completed; expected it to fail")


def check_failure(err: SimulationError, tmp_path, *, last_sample_strictly_before=True):
    """The failure contract of simulate: message, attributes, partial saveable result."""
    message = str(err)
    assert err.quantity, "the error must name the failing quantity"
    assert math.isfinite(err.time) and err.time >= 0.0
    assert f"t = {err.time:.6g} s" in message, message
    assert err.kind == type(err).kind
    result = err.result
    assert isinstance(result, SimulationResult)
    assert not result.completed
    meta = result.metadata
    assert meta["status"] == "failed"
    assert meta["failure"] == {
        "kind": err.kind,
        "message": message,
        "time_s": err.time,
        "quantity": err.quantity,
    }
    assert result.failure == meta["failure"]
    assert len(result) >= 1
    if last_sample_strictly_before:
        assert result.t[-1] < err.time
    else:  # the failure happened inside the period that starts at err.time
        assert result.t[-1] <= err.time
    for name in ARRAY_FIELDS:
        assert len(getattr(result, name)) == len(result), name
    path = result.save(tmp_path / "failed")
    loaded = SimulationResult.load(path)
    for name in ("t", *ARRAY_FIELDS, "controller_states"):
        a, b = getattr(result, name), getattr(loaded, name)
        assert a.shape == b.shape, name
        np.testing.assert_array_equal(a, b, err_msg=name)
    assert loaded.metadata == json.loads(json.dumps(meta))
    assert loaded.failure == meta["failure"]


def test_nan_voltages_continuous(cell, plant, y0, tmp_path):
    options = SimulationOptions(t_final=0.5)
    err = run_to_failure(plant, NaNAfter(cell, Lemniscate()), y0, options)
    assert isinstance(err, NonFiniteStateError), repr(err)
    assert err.quantity in NAN_QUANTITIES
    assert err.quantity in str(err)
    # the time is where the solver stopped: at most one step before the NaN (met in a trial
    # step that the solver did not accept), never later than the stop time in the message
    assert NaNAfter.t_nan - options.max_step < err.time < NaNAfter.t_nan + 0.01
    stopped = float(re.search(r"solver stopped at t = ([0-9.e+-]+) s", str(err)).group(1))
    assert f"{err.time:.6g}" == f"{stopped:.6g}"  # the message gives 6 digits
    check_failure(err, tmp_path)


@pytest.mark.filterwarnings("ignore::qbss_pin.simulation.engine.SampledDataWarning")
def test_nan_voltages_sampled(cell, plant, y0, tmp_path):
    options = SimulationOptions(t_final=0.5, mode="sampled", rate=1000.0)
    err = run_to_failure(plant, NaNAfter(cell, Lemniscate(), k_internal=0.3), y0, options)
    assert isinstance(err, NonFiniteStateError), repr(err)
    assert err.kind == "non-finite"
    assert err.quantity in NAN_QUANTITIES
    assert err.quantity in str(err)
    assert NaNAfter.t_nan < err.time < NaNAfter.t_nan + 0.01
    check_failure(err, tmp_path)


@pytest.mark.filterwarnings("ignore::qbss_pin.simulation.engine.SampledDataWarning")
@pytest.mark.parametrize(
    ("mode", "disturbed"),
    [("sampled", True), ("sampled", False), ("continuous", False), ("continuous", True)],
)
def test_stretched_arm_is_reported_with_the_arm(cell, y0, tmp_path, mode, disturbed):
    """Pushing the object right with 200 N: arm 1 runs out of reach at about 0.94-0.96 s."""
    plant = CooperativePlant(cell, PaperDisturbance() if disturbed else None)
    rate = 1000.0 if mode == "sampled" else None
    options = SimulationOptions(t_final=3.0, mode=mode, rate=rate)
    err = run_to_failure(plant, Push(plant, [200.0, 0.0, 0.0]), y0, options)
    assert isinstance(err, (LoopClosureError, SingularityError)), repr(err)
    assert err.quantity.startswith("arm 1"), err.quantity
    assert "arm 1" in str(err)
    assert 0.5 < err.time < 1.5
    check_failure(err, tmp_path, last_sample_strictly_before=mode == "continuous")


def test_negative_derivative_gain_diverges(cell, plant, y0, tmp_path):
    err = run_to_failure(plant, NegativeDamping(cell, -200.0), y0, SimulationOptions(t_final=1.0))
    assert isinstance(err, DivergenceError), repr(err)
    assert err.kind == "divergence"
    assert err.quantity == "object speed"  # measured: 20.6 m/s at 0.0195 s
    assert "object speed" in str(err) and "20 m/s" in str(err)
    assert 0.005 < err.time < 0.1
    check_failure(err, tmp_path)


def test_absurd_gain_diverges_in_the_currents(cell, plant, y0, tmp_path):
    err = run_to_failure(plant, pid(cell, kp=1e7, kd=0.0, ki=0.0), y0, SimulationOptions(0.5))
    assert isinstance(err, DivergenceError), repr(err)
    assert err.quantity == "currents"
    assert "currents" in str(err) and "1000 A" in str(err)
    assert 0.0 < err.time < 0.01
    check_failure(err, tmp_path)


def test_batched_records_equal_records_taken_one_at_a_time(cell, plant, y0, monkeypatch):
    """Continuous mode records its samples in batches; each is still its own (t, Y)."""
    options = SimulationOptions(t_final=0.6)  # 121 samples: a full batch and a partial one
    batched = simulate(plant, pid(cell), y0, options)
    monkeypatch.setattr(continuous_module, "_BATCH", 1)
    single = simulate(plant, pid(cell), y0, options)
    assert len(batched) == len(single) == 121
    for name in ("t", *ARRAY_FIELDS, "controller_states"):
        np.testing.assert_array_equal(getattr(batched, name), getattr(single, name), err_msg=name)


@pytest.mark.parametrize("batch", [1, 100], ids=["one-at-a-time", "batched"])
def test_a_failure_at_a_recorded_sample_stops_the_run_there(cell, plant, y0, monkeypatch, batch):
    """Even when a solver step fails later, before the batch of samples is recorded."""
    monkeypatch.setattr(continuous_module, "_BATCH", batch)
    loop_class = _Loop
    record, check_reach = loop_class.record, loop_class.check_reach

    def failing_record(self, t, Y):
        if t >= 0.1:
            raise LoopClosureError(f"a test failure at t = {t:.6g} s", t, "closure residual")
        record(self, t, Y)

    def failing_check_reach(self, t, Y):
        if t > 0.2:
            raise SingularityError(f"a later failure at t = {t:.6g} s", t, "arm 1 Jacobian")
        check_reach(self, t, Y)

    monkeypatch.setattr(loop_class, "record", failing_record)
    monkeypatch.setattr(loop_class, "check_reach", failing_check_reach)
    with pytest.raises(LoopClosureError) as info:
        simulate(plant, pid(cell), y0, SimulationOptions(t_final=1.0))
    err = info.value
    assert err.time == pytest.approx(0.1) and err.quantity == "closure residual"
    assert len(err.result) == 20  # 0, 5 ms, ..., 95 ms: every sample before the failure
    assert err.result.t[-1] == pytest.approx(0.095)
    assert err.result.metadata["failure"]["time_s"] == err.time


# ---------------------------------------------------------------------- options


@pytest.mark.parametrize(
    ("kwargs", "fragments"),
    [
        ({"mode": "sampled"}, ["rate"]),
        ({"mode": "sampled", "rate": -1000.0}, ["rate", "> 0"]),
        ({"t_final": -1.0}, ["t_final", "> 0"]),
        ({"t_final": 0.0}, ["t_final"]),
        ({"t_final": math.nan}, ["t_final"]),
        ({"method": "Euler"}, ["method", "'Euler'", "BDF", "Radau", "LSODA", "RK45", "DOP853"]),
        ({"mode": "discrete"}, ["mode", "'discrete'", "continuous", "sampled"]),
        ({"rtol": 0.0}, ["rtol"]),
        ({"substep": -1e-4}, ["substep"]),
    ],
)
def test_simulation_options_validation(kwargs, fragments):
    with pytest.raises(ParameterError) as info:
        SimulationOptions(**kwargs)
    message = str(info.value)
    for fragment in fragments:
        assert fragment in message, (fragment, message)


def test_default_options_are_valid():
    options = SimulationOptions()
    assert options.mode == "continuous" and options.method == "BDF"
    SimulationOptions(mode="sampled", rate=500)  # an int rate is fine


# ---------------------------------------------------------------------- progress


def test_no_progress_output_off_a_terminal(cell, plant, y0, capsys):
    assert not sys.stderr.isatty()
    r = simulate(plant, pid(cell), y0, SimulationOptions(t_final=0.2, progress=None))
    assert r.completed
    captured = capsys.readouterr()
    assert captured.err == ""
    assert captured.out == ""
    assert _Progress(SimulationOptions(progress=None)).bar is None


def test_progress_default_follows_the_terminal(monkeypatch):
    monkeypatch.setattr(sys.stderr, "isatty", lambda: True)
    progress = _Progress(SimulationOptions(progress=None))
    try:
        assert progress.bar is not None
    finally:
        progress.close()
    assert _Progress(SimulationOptions(progress=False)).bar is None


def test_progress_bar_when_asked(cell, plant, y0, capsys, monkeypatch):
    monkeypatch.setattr(_Progress, "DELAY", 0.0)
    simulate(plant, pid(cell), y0, SimulationOptions(t_final=0.3, progress=True))
    err = capsys.readouterr().err
    assert "simulating" in err and "s simulated" in err
