"""A user's controller runs everywhere the paper's do: simulate, study, report, viewer, sweeps.

The controller below is what docs/extending.md shows; a user's trajectory and approximator
are exercised by the gallery's examples (tests/test_examples.py).
"""

from __future__ import annotations

import json

import numpy as np
import pytest

import qbss_pin as qp
from qbss_pin.sweeps import runner


class TaskSpacePD(qp.Controller):
    """u = xdd_d - K_d e_dot - K_p e, mapped to voltages by (17); no states."""

    name = "my-pd"
    n_states = 0

    def __init__(self, cell, trajectory, kp=5000.0, kd=200.0, k_internal=10.0):
        self.cell, self.trajectory = cell, trajectory
        self.kp, self.kd, self.k_internal = kp, kd, k_internal
        self.calls = 0

    def reference(self, t):
        return self.trajectory.evaluate(t)

    def evaluate(self, t, z, meas):
        self.calls += 1
        x_d, xd_d, xdd_d = self.trajectory.evaluate(t)
        u = xdd_d - self.kd * (meas.xd_o - xd_d) - self.kp * (meas.x_o - x_d)
        F_Ic = -self.k_internal * meas.F_I
        v = self.cell.task_space_voltages_from_jacobians(meas.J, meas.x_o[2], u, F_Ic)
        return v, np.zeros(0)


def my_pd(scenario, cell):
    """The factory a sweep calls for each run (module level: picklable)."""
    return TaskSpacePD(cell, qp.build_trajectory(scenario))


@pytest.fixture
def registered():
    qp.register_controller("my-pd", my_pd, replace=True)
    yield "my-pd"
    from qbss_pin.studies.builders import unregister_controller

    unregister_controller("my-pd")


def _scenario():
    return qp.load_scenario("paper")


def test_a_user_controller_runs_through_simulate_on_the_general_path():
    scenario = _scenario()
    mine = my_pd(scenario, qp.build_cell(scenario))
    result = qp.simulate_scenario(scenario, mine, horizon=0.3)
    assert result.completed and result.metadata["controller"] == "my-pd"
    assert mine.calls > len(result.t)  # its evaluate ran (the general path), at every rhs
    np.testing.assert_allclose(result.x_d[0], scenario_start(scenario))
    # it tracks: the error shrinks from the initial offset of 70.7 mm
    error = np.hypot(*result.position_error[:, :2].T)
    assert error[-1] < 0.5 * error[0]


def scenario_start(scenario):
    return qp.build_trajectory(scenario).evaluate(0.0)[0]


def test_a_user_controller_reaches_the_study_report_and_viewer(tmp_path):
    scenario = _scenario()
    mine = my_pd(scenario, qp.build_cell(scenario))
    outcome = qp.run_study(scenario, ["full", mine], tmp_path / "s", horizon=0.3,
                           log=lambda _: None)  # fmt: skip
    assert set(outcome.results) == {"full", "my-pd"}
    metrics = json.loads((tmp_path / "s" / "metrics.json").read_text())
    assert metrics["my-pd"]["status"] == "completed"
    assert "my-pd" in (tmp_path / "s" / "report.md").read_text()
    assert "my-pd" in (tmp_path / "s" / "run.html").read_text()
    assert (tmp_path / "s" / "my-pd" / "result.npz").is_file()


def test_a_registered_controller_is_known_by_name(registered):
    scenario = _scenario()
    assert registered in qp.controller_names()
    controller = qp.build_controller(registered, scenario, qp.build_cell(scenario))
    assert isinstance(controller, TaskSpacePD) and controller.name == registered
    with pytest.raises(qp.ScenarioError, match="paper's controllers"):
        qp.register_controller("observer", my_pd)
    with pytest.raises(qp.ScenarioError, match="already registered"):
        qp.register_controller(registered, lambda s, c: None)
    with pytest.raises(qp.ScenarioError, match=r"unknown controller 'nope'.*my-pd"):
        qp.build_controller("nope", scenario, qp.build_cell(scenario))


SWEEP = """
name = "user-controller"
scenario = "paper"
controllers = ["full", "my-pd"]
metrics = ["rms_position_error_last_half_m"]
[set]
"simulation.horizon" = 0.2
[grid]
"gains.k_internal" = [30.0, 100.0]
"""


@pytest.mark.parametrize("workers", [1, 2])
def test_a_registered_controller_runs_in_a_sweep(registered, tmp_path, monkeypatch, workers):
    monkeypatch.setattr(runner, "_start_method", lambda: "fork")  # a pytest process may hold
    # threads; forked workers get the factory by reference like any pickled function
    spec = qp.sweep_from_text(SWEEP)
    outcome = qp.run_sweep(spec, tmp_path / "sweep", workers=workers, progress=False)
    assert outcome.counts == {"completed": 4, "diverged": 0, "failed": 0}
    table = qp.read_sweep_table(tmp_path / "sweep")
    assert sorted(table["controller"]) == ["full", "full", "my-pd", "my-pd"]
    assert table["rms_position_error_last_half_m"].notna().all()


def test_a_sweep_refuses_a_factory_that_cannot_reach_its_workers(tmp_path):
    qp.register_controller("lambda-pd", lambda s, c: my_pd(s, c), replace=True)
    try:
        spec = qp.sweep_from_text(SWEEP.replace('"my-pd"', '"lambda-pd"'))
        with pytest.raises(qp.SweepError, match="cannot be sent to the sweep's worker"):
            qp.run_sweep(spec, tmp_path / "sweep", workers=2, progress=False)
        # one worker: this process, no pickling needed
        outcome = qp.run_sweep(spec, tmp_path / "sweep1", workers=1, progress=False)
        assert outcome.counts["completed"] == 4
    finally:
        from qbss_pin.studies.builders import unregister_controller

        unregister_controller("lambda-pd")


def test_an_unregistered_name_in_a_sweep_file_is_refused_with_the_valid_ones():
    with pytest.raises(qp.SweepError, match=r"unknown controller 'my-pd'.*register_controller"):
        qp.sweep_from_text(SWEEP)


class SampledPD(TaskSpacePD):
    """docs/extending.md: the PD with the digital internal-force law (12 states)."""

    name = "my-sampled-pd"
    n_states = 12

    def __init__(self, cell, trajectory, rate, delay=1):
        super().__init__(cell, trajectory)
        self.force_law = qp.DigitalInternalForceLaw.design(cell.motors[0], rate, delay)

    def evaluate(self, t, z, meas):
        x_d, xd_d, xdd_d = self.trajectory.evaluate(t)
        u = xdd_d - self.kd * (meas.xd_o - xd_d) - self.kp * (meas.x_o - x_d)
        F_Ic, dz = np.empty(6), np.empty(12)
        self.force_law.command(
            meas.F_I, np.zeros(6), z, F_Ic, dz, meas.x_o[2], self.cell.grasp_offsets
        )
        v = self.cell.task_space_voltages_from_jacobians(meas.J, meas.x_o[2], u, F_Ic)
        self.force_law.hold_if_saturated(v, dz)
        return v, dz


def test_a_user_controller_takes_the_digital_internal_force_law():
    scenario = qp.load_scenario("paper-sampled-1khz", ["simulation.horizon=2"])
    cell, trajectory = qp.build_cell(scenario), qp.build_trajectory(scenario)
    digital = qp.run_metrics(
        qp.simulate_scenario(scenario, SampledPD(cell, trajectory, rate=1000.0))
    )
    # the same PD with (18) at its largest stable K_I with one sample of delay, 0.217
    proportional = TaskSpacePD(cell, trajectory, k_internal=0.2)
    paper = qp.run_metrics(qp.simulate_scenario(scenario, proportional))
    assert digital["status"] == paper["status"] == "completed"
    assert digital["rms_internal_force_error_after_1s_N"] < 0.05
    assert paper["rms_internal_force_error_after_1s_N"] > 1.0
