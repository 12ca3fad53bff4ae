"""Stability tools (issue 7 part 3): frozen-time eigenvalues and gain limits vs simulation."""

from __future__ import annotations

import argparse

import numpy as np
import pytest

from qbss_pin.cli.stability import register_cli
from qbss_pin.studies.scenario import load_scenario
from qbss_pin.studies.stability import (
    StabilityError,
    _short_run,
    adaptation_run_is_stable,
    dominant_eigenvalue,
    frozen_time_eigenvalues,
    initial_max_real_part,
    largest_stable_internal_gain,
    max_real_part,
    predicted_adaptation_gain_limit,
    sampled_run_is_stable,
)


@pytest.fixture(scope="module")
def paper():
    return load_scenario("paper")


@pytest.fixture(scope="module")
def observer_limit(paper):
    return predicted_adaptation_gain_limit(paper, "observer", low=1e3, high=1e5, whole_run=False)


def test_paper_gain_is_frozen_time_unstable_for_the_observer(paper):
    # DESIGN section 9: +223 +- 600j 1/s at Gamma^-1 = 1e5 (observer), +158 +- 470j (twin).
    _, ev = frozen_time_eigenvalues(paper, "observer", times=[0.0], adaptation_gain=1e5)
    lam = dominant_eigenvalue(ev[0])
    assert 180 < lam.real < 270 and 500 < abs(lam.imag) < 700
    _, ev = frozen_time_eigenvalues(paper, "full-filtered", times=[0.0], adaptation_gain=1e5)
    lam = dominant_eigenvalue(ev[0])
    assert 120 < lam.real < 200 and 380 < abs(lam.imag) < 560
    # the scenario's gain 3e3: only neutral modes (adaptive weights) on the imaginary axis,
    # every other mode well inside the left half-plane
    _, ev = frozen_time_eigenvalues(paper, "observer", times=[0.0], adaptation_gain=3e3)
    assert max_real_part(ev[0]) < 1e-6
    assert dominant_eigenvalue(ev[0]).real < -5.0


def test_frozen_time_eigenvalues_along_the_path(paper):
    times, ev = frozen_time_eigenvalues(paper, "observer", times=[0.0, 0.1, 0.3])
    assert times.tolist() == [0.0, 0.1, 0.3]
    assert ev.shape == (3, 12 + 105)
    assert np.all(max_real_part(ev) < 1e-3)
    assert ev.real.min() < -1e5  # the stiff internal-force modes (K_I = 100) are included
    # a divergent gain: states come from the stable reference run, only the gain is swapped
    _, ev_hi = frozen_time_eigenvalues(paper, "observer", times=[0.0, 0.1], adaptation_gain=3e4)
    assert max_real_part(ev_hi)[0] > 50.0
    with pytest.raises(StabilityError):
        frozen_time_eigenvalues(paper, "observer", times=[25.0])


def test_predicted_adaptation_limit_agrees_with_simulation(paper, observer_limit):
    """Acceptance: runs below the predicted limit stay bounded, runs above it diverge."""
    assert 3e3 < observer_limit < 1e4  # docs/controllers.md: stable at 3e3, divergent at 1e4
    assert initial_max_real_part(paper, "observer", 0.99 * observer_limit) <= 1e-3
    assert initial_max_real_part(paper, "observer", 1.05 * observer_limit) > 1e-3
    assert adaptation_run_is_stable(paper, "observer", 0.7 * observer_limit, horizon=1.0)
    ok, t_fail, result = _short_run(paper, "observer", 1.0, 1.5 * observer_limit)
    assert not ok and t_fail < 1.0
    assert result.failure["kind"] == "divergence"


def test_twin_limit_also_agrees(paper):
    limit = predicted_adaptation_gain_limit(
        paper, "full-filtered", low=1e3, high=1e5, tol=0.05, whole_run=False
    )
    assert 5e3 < limit < 1.2e4
    assert adaptation_run_is_stable(paper, "full-filtered", 0.7 * limit, horizon=1.0)
    assert not adaptation_run_is_stable(paper, "full-filtered", 1.5 * limit, horizon=1.0)


def test_sampled_internal_gain_limit_agrees_with_runs(paper):
    k = largest_stable_internal_gain(paper, "observer", 1000.0, low=1e-2, high=1e2, tol=0.02)
    assert 0.1 < k < 1.0  # docs/simulation.md: 0.3 stable and 1 unstable at 1 kHz (PID)
    assert sampled_run_is_stable(paper, "observer", 1000.0, 0.9 * k, horizon=0.2)
    assert not sampled_run_is_stable(paper, "observer", 1000.0, 1.1 * k, horizon=0.2)


def test_bad_brackets(paper):
    with pytest.raises(StabilityError, match="lower end"):
        predicted_adaptation_gain_limit(paper, "observer", low=2e4, high=1e5)
    with pytest.raises(StabilityError, match="low < high"):
        predicted_adaptation_gain_limit(paper, "observer", low=1e4, high=1e3)
    with pytest.raises(StabilityError, match="unknown controller"):
        predicted_adaptation_gain_limit(paper, "pid")
    # no limit inside the bracket: the upper end comes back
    assert predicted_adaptation_gain_limit(paper, "full", low=1e2, high=1e5) == 1e5


def test_register_cli_parses():
    parser = argparse.ArgumentParser()
    register_cli(parser.add_subparsers(dest="command"))
    args = parser.parse_args(
        ["stability", "paper", "--controller", "observer", "--rate", "2000", "--set", "a.b=1"]
    )
    assert (args.scenario, args.controller, args.rate, args.set) == (
        "paper",
        "observer",
        2000.0,
        ["a.b=1"],
    )
    assert callable(args.func)


def test_a_reference_gain_gives_the_path_when_the_scenarios_own_gain_diverges():
    exact = load_scenario("paper-exact")  # Gamma^-1 = 1e5 everywhere: the observer diverges
    times = [0.0, 0.05]
    with pytest.raises(StabilityError, match="pass a stable reference_gain"):
        frozen_time_eigenvalues(exact, "observer", times=times)
    t, ev = frozen_time_eigenvalues(exact, "observer", times=times, reference_gain=3e3)
    assert t.tolist() == times
    assert max_real_part(ev)[0] > 50.0  # the scenario's own gain, on the reference's path


def _stability_args(*extra: str) -> argparse.Namespace:
    parser = argparse.ArgumentParser()
    register_cli(parser.add_subparsers(dest="command"))
    return parser.parse_args(["stability", "paper-exact", *extra])


def test_the_reference_gain_option_reaches_the_report(monkeypatch, tmp_path):
    import qbss_pin.studies.stability as stability

    seen = {}

    def fake_report(scenario, out, controllers, rate, reference_gains, delay):
        seen.update(controllers=controllers, reference_gains=reference_gains, delay=delay)
        return {}

    monkeypatch.setattr(stability, "stability_report", fake_report)
    monkeypatch.setattr(stability, "print_report", lambda report: None)
    args = _stability_args("--reference-gain", "200", "--reference-gain", "full=3e5",
                           "--out", str(tmp_path))  # fmt: skip
    assert args.func(args) == 0
    assert seen["reference_gains"] == {"full": 3e5, "observer": 200.0, "full-filtered": 200.0}
    args = _stability_args("--controller", "observer", "--out", str(tmp_path))
    assert args.func(args) == 0 and seen["reference_gains"] is None  # the scenario's own
    assert seen["delay"] is None  # the scenario's simulation.delay_samples
    args = _stability_args("--delay", "1", "--out", str(tmp_path))
    assert args.func(args) == 0 and seen["delay"] == 1


@pytest.mark.parametrize(
    ("entry", "said"),
    [("abc", "positive adaptation gain"), ("-5", "positive adaptation gain"),
     ("observer=inf", "positive adaptation gain"), ("pidx=3", "'pidx' is not analysed")],
)  # fmt: skip
def test_a_bad_reference_gain_is_refused_with_what_is_valid(entry, said):
    from qbss_pin.cli.stability import reference_gains
    from qbss_pin.errors import ParameterError

    with pytest.raises(ParameterError, match=said):
        reference_gains([entry], ["full", "observer"])
