"""The regressor's time scale: shortening a run keeps the controller (issue: T_f vs horizon)."""

from __future__ import annotations

import numpy as np
import pytest

from qbss_pin.approximation.qbss import QBSSBasis
from qbss_pin.approximation.regressor import Regressor, TimeScaleWarning
from qbss_pin.cli import main
from qbss_pin.studies.builders import build_cell, build_controller
from qbss_pin.studies.scenario import (
    ScenarioError,
    load_scenario,
    scenario_from_text,
    scenario_to_toml,
    with_horizon,
)
from qbss_pin.studies.study import run_controller

#: Adaptation gain at which the observer-based law diverges on the default cell (the
#: frozen-time limit is about 4.1e3, docs/stability.md).
UNSTABLE_GAIN = 6.5e3


@pytest.fixture(scope="module")
def full_study():
    return run_controller(load_scenario("paper"), "observer", progress=False)


def _first_part(long, short):
    """The long run's samples at the short run's times (both record at 200 Hz from 0)."""
    n = len(short.t)
    np.testing.assert_array_equal(long.t[:n], short.t)
    return long.x_o[:n], short.x_o


def test_a_shortened_paper_run_is_the_first_part_of_the_20_s_study(full_study):
    short = run_controller(load_scenario("paper", ["simulation.horizon=4"]), "observer")
    assert short.t[-1] == pytest.approx(4.0)
    expected, got = _first_part(full_study, short)
    # the same controller and the same solver: equal to the solver's tolerance (atol 1e-8)
    assert np.max(np.abs(got - expected)) < 1e-6


def test_the_time_scale_is_what_changes_the_controller(full_study):
    scenario = load_scenario("paper", ["simulation.horizon=4", "approximator.time_scale=4"])
    short = run_controller(scenario, "observer")
    expected, got = _first_part(full_study, short)
    assert np.max(np.abs(got - expected)) > 1e-4  # a basis swept five times faster


def _run(tmp_path, name, *settings):
    out = tmp_path / name
    argv = ["run", "paper", "--controller", "observer", "--out", str(out), "--no-progress",
            "--set", f"adaptation.learning_rate.observer={1.0 / UNSTABLE_GAIN!r}"]  # fmt: skip
    for setting in settings:
        argv += ["--set", setting]
    return main(argv), out


def test_the_unstable_observer_diverges_with_a_4_s_horizon_as_with_20_s(tmp_path, capsys):
    import json

    status_20, out_20 = _run(tmp_path, "h20")
    status_4, out_4 = _run(tmp_path, "h4", "simulation.horizon=4")
    capsys.readouterr()
    assert status_20 == 3 and status_4 == 3  # diverged: exit 3, report still written
    times = [
        json.loads((out / "metrics.json").read_text())["observer"]["diverged_at_s"]
        for out in (out_20, out_4)
    ]
    assert times[0] == pytest.approx(times[1], rel=1e-9) and times[0] < 1.0
    # what the coupling did before: the same run with T_f = 4 s is stable over its 4 s
    status, _ = _run(tmp_path, "ts4", "simulation.horizon=4", "approximator.time_scale=4")
    assert status == 0


def test_a_horizon_past_the_time_scale_is_refused_with_both_keys():
    with pytest.raises(ScenarioError) as info:
        load_scenario("paper", ["simulation.horizon=30"])
    message = str(info.value)
    assert "simulation.horizon = 30 s" in message and "approximator.time_scale = 20 s" in message
    assert "basis_input = 'phase'" in message
    # the phase input has no end: a long run is fine there
    long = load_scenario("paper", ["simulation.horizon=30", "approximator.basis_input=phase"])
    assert long.simulation.horizon == 30.0


def test_a_file_without_time_scale_takes_the_horizon():
    text = scenario_to_toml(load_scenario("paper")).replace("time_scale = 20.0\n", "")
    scenario = scenario_from_text(text, "<no time scale>")
    assert scenario.approximator.time_scale is None
    assert scenario.regressor_time_scale == 20.0
    shorter = scenario_from_text(text.replace("horizon = 20.0", "horizon = 5.0"), "<short>")
    assert shorter.regressor_time_scale == 5.0  # the file's horizon: today's behaviour
    # with_horizon shortens a run and keeps its controller, even for such a file
    assert with_horizon(scenario, 5.0).regressor_time_scale == 20.0
    with pytest.raises(ScenarioError, match=r"longer than approximator\.time_scale"):
        with_horizon(load_scenario("paper"), 25.0)


def test_the_controller_is_built_with_the_scenario_time_scale():
    scenario = load_scenario("paper", ["simulation.horizon=4"])
    controller = build_controller("full", scenario, build_cell(scenario))
    assert controller.regressor.time_scale == 20.0
    assert "time_scale = 20.0" in scenario_to_toml(scenario)


@pytest.mark.parametrize("value", ["0", "-1.0", "inf", "'long'"])
def test_bad_time_scales_are_refused_by_name(value):
    with pytest.raises(ScenarioError, match=r"approximator\.time_scale"):
        load_scenario("paper", [f"approximator.time_scale={value}"])


def test_the_regressor_says_once_when_time_passes_its_scale():
    regressor = Regressor(QBSSBasis(), time_scale=2.0)
    regressor.evaluate(2.0, np.zeros(3), np.zeros(3))  # the end of the scale: no warning
    with pytest.warns(TimeScaleWarning, match="T_f = 2 s"):
        Z, Z_dot = regressor.evaluate(2.5, np.zeros(3), np.zeros(3))
    np.testing.assert_array_equal(Z_dot, 0.0)  # held at s = 1
    np.testing.assert_allclose(Z[[10, 21, 32]], 1.0)  # xi_m(1) = 1 on each axis
    import warnings

    with warnings.catch_warnings():
        warnings.simplefilter("error")
        regressor.evaluate(3.0, np.zeros(3), np.zeros(3))  # said once
