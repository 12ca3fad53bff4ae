"""Acceptance of the paper's Section 5 study and of the control laws it runs.

The 20 s ``paper`` study (continuous time, disturbance on) is run once per session for each
of the three controllers (module-level cache) and every acceptance check reads the cached
results. The other tests pin down the laws themselves (19), (68)-(69) and the analytic
Jacobians, the ``paper-exact`` divergence report, the adaptation sign, and sampled data.

Reference numbers on the default cell (2026-12): RMS xy error over the last 10 s 3.66 mm
(``full-filtered``), 3.73 mm (``observer``), 23.9 mm (``full``); peak voltage after 1 s
17.8-19.1 V; RMS internal-force error 0.042-0.044 N; observer velocity error RMS 0.11 m/s
in the first second and 6.3e-4 m/s over the last 10 s (norm of the three components).
"""

from __future__ import annotations

import dataclasses
import functools
import json
import math
import re
from pathlib import Path

import numpy as np
import pytest

from qbss_pin.cli.commands import main
from qbss_pin.control.adaptive_controller import INPUT_MATRIX
from qbss_pin.plant.measurements import Measurements
from qbss_pin.simulation.options import SampledDataWarning
from qbss_pin.simulation.result import SimulationResult
from qbss_pin.studies.builders import build_cell, build_controller, build_plant
from qbss_pin.studies.metrics import run_metrics
from qbss_pin.studies.scenario import Scenario, load_scenario, with_horizon
from qbss_pin.studies.study import run_controller

CONTROLLERS = ("full", "observer", "full-filtered")
MM = 1e-3


# ---------------------------------------------------------------------- the cached study
@functools.cache
def paper_scenario() -> Scenario:
    return load_scenario("paper")


@functools.cache
def paper_run(name: str) -> tuple[SimulationResult, dict]:
    """The 20 s paper study of controller ``name`` (run once per session) and its metrics."""
    result = run_controller(paper_scenario(), name, progress=False)
    return result, run_metrics(result)


@pytest.fixture(scope="module", params=CONTROLLERS)
def study(request) -> tuple[str, SimulationResult, dict]:
    result, metrics = paper_run(request.param)
    return request.param, result, metrics


def test_paper_study_runs_to_the_horizon(study) -> None:
    _, result, m = study
    assert m["status"] == "completed", m["failure_message"]
    assert not m["diverged"]
    assert result.t[-1] == pytest.approx(20.0)
    assert m["simulated_time_s"] == pytest.approx(20.0)


def test_observer_and_full_filtered_track_within_6_mm() -> None:
    rms = {n: paper_run(n)[1]["rms_position_error_last_half_m"] for n in CONTROLLERS}
    assert rms["observer"] <= 6 * MM, rms
    assert rms["full-filtered"] <= 6 * MM, rms
    # what the observer costs: at most 30 % more error than the measured-velocity twin
    assert rms["observer"] <= 1.3 * rms["full-filtered"], rms


def test_full_stays_stable_within_40_mm() -> None:
    _, m = paper_run("full")
    assert m["status"] == "completed"
    assert m["rms_position_error_last_half_m"] <= 40 * MM, m["rms_position_error_last_half_m"]


def test_internal_force_stays_near_its_setpoint(study) -> None:
    name, _, m = study
    assert m["rms_internal_force_error_N"] <= 0.5, (name, m["rms_internal_force_error_N"])


def test_voltages_stay_reasonable_after_the_transient(study) -> None:
    name, _, m = study
    assert m["peak_voltage_after_1s_V"] <= 40.0, (name, m["peak_voltage_after_1s_V"])


def test_weights_stay_bounded(study) -> None:
    """The weight norm does not drift: over the last 10 s its peak stays below 2.5 times its
    peak over [1, 10) s (measured: 1.5 for ``full``, 1.9 for the other two; the norm swings
    with the path's period, so a single-instant reference would be arbitrary)."""
    name, result, m = study
    assert m["final_weight_norm"] is not None and math.isfinite(m["final_weight_norm"])
    norm = np.asarray(result.signals["weight_norm"], dtype=float)[:, 0]
    t = result.t
    assert np.all(np.isfinite(norm))
    first = norm[(t >= 1.0) & (t < 10.0)].max()
    last = norm[t >= 10.0].max()
    assert first > 0, name  # the weights did adapt
    assert last <= 2.5 * first, (name, first, last)


def test_closure_holds_along_every_run(study) -> None:
    name, result, _ = study
    assert np.max(result.closure_residual) <= 1e-10, name


def test_observer_velocity_estimate_converges() -> None:
    _, m = paper_run("observer")
    first, last = (
        m["observer_velocity_error_rms_first_s"],
        m["observer_velocity_error_rms_last_half"],
    )
    assert first is not None and last is not None
    assert last <= 0.1 * first, (first, last)
    for name in ("full", "full-filtered"):  # no observer there
        assert paper_run(name)[1]["observer_velocity_error_rms_first_s"] is None


# ---------------------------------------------------------------------- helpers
def realistic_measurements(cell, scenario: Scenario, t: float, seed: int = 0) -> Measurements:
    """Sensor readings near the desired path at ``t``, consistent with the cell's kinematics."""
    rng = np.random.default_rng(seed)
    controller = build_controller("full", scenario, cell)
    x_d, xd_d, _ = controller.trajectory.evaluate(t)
    x_o = x_d + rng.normal(scale=[5e-3, 5e-3, 3e-3])
    xd_o = xd_d + rng.normal(scale=[3e-2, 3e-2, 1e-2])
    q = cell.ik(x_o)
    qd = cell.joint_velocities(x_o, xd_o, q)
    F_I = cell.internal_force(x_o, rng.normal(scale=0.5, size=6))
    plant = build_plant(scenario, cell)
    currents = plant.holding_currents(x_o) + rng.normal(scale=0.05, size=6)
    J = cell.planar_jacobians(q)
    return Measurements(t, x_o, xd_o, q, qd, F_I, currents, J)


# ---------------------------------------------------------------------- law (19)
def test_full_runs_law_19_with_the_lyapunov_solution() -> None:
    scenario = paper_scenario()
    cell = build_cell(scenario)
    ctrl = build_controller("full", scenario, cell)
    g = scenario.gains
    K_v = g.k_v + g.gamma
    K_p = g.mu * K_v
    A = np.block([[np.zeros((3, 3)), np.eye(3)], [-K_p * np.eye(3), -K_v * np.eye(3)]])
    Q = scenario.adaptation.Q * np.eye(6)
    E = ctrl.E
    np.testing.assert_allclose(A.T @ E + E @ A + Q, 0.0, atol=1e-12)
    np.testing.assert_allclose(E, E.T, atol=1e-15)
    assert np.all(np.linalg.eigvalsh(E) > 0)

    B = np.vstack([np.zeros((3, 3)), np.eye(3)])
    np.testing.assert_array_equal(INPUT_MATRIX, B)
    # per axis (E B)^T x = 0.0025 e + 0.025125 e_dot for the paper's gains and Q = I
    EB = E @ B
    np.testing.assert_allclose(EB[:3], 0.0025 * np.eye(3), rtol=1e-10, atol=1e-15)
    np.testing.assert_allclose(EB[3:], 0.025125 * np.eye(3), rtol=1e-10, atol=1e-15)

    gain = 1.0 / scenario.adaptation.learning_rate.full
    assert gain == pytest.approx(1e5)
    rng = np.random.default_rng(7)
    for t in (0.0, 3.7, 12.25):
        meas = realistic_measurements(cell, scenario, t, seed=int(10 * t))
        z = rng.normal(scale=2.0, size=ctrl.n_states)
        v, dz = ctrl.evaluate(t, z, meas)
        x_d, xd_d, xdd_d = ctrl.trajectory.evaluate(t)
        e, e_dot = meas.x_o - x_d, meas.xd_o - xd_d
        x = np.concatenate([e, e_dot])
        Z, _ = ctrl.regressor.evaluate(t, e, e_dot)
        assert Z.shape == (33,)
        expected = gain * np.outer(Z, x @ E @ B)  # Gamma^-1 Z x^T E B (kappa = 0)
        np.testing.assert_allclose(dz.reshape(33, 3), expected, rtol=1e-12, atol=1e-9)
        # per-axis weighting of the printed constants
        np.testing.assert_allclose(x @ E @ B, 0.0025 * e + 0.025125 * e_dot, rtol=1e-9)
        # control (11) through the voltage map (17)-(18)
        W = z.reshape(33, 3)
        u = xdd_d - K_v * e_dot - K_p * e - W.T @ Z
        F_Ic = g.k_internal * (np.array(g.F_Id) - meas.F_I) + np.array(g.F_Id)
        v_expected = cell.task_space_voltages(meas.q, meas.x_o[2], u, F_Ic)
        np.testing.assert_allclose(v, v_expected, rtol=1e-10, atol=1e-9)


# ---------------------------------------------------------------------- law (68)-(69)
def synthetic_error(t: float) -> tuple[np.ndarray, np.ndarray]:
    """A smooth prescribed tracking error e(t) and its exact rate [m, m, rad]."""
    amp = np.array([0.02, -0.015, 0.01])
    w = np.array([3.0, 5.0, 7.0])
    ph = np.array([0.3, 1.1, -0.4])
    return amp * np.sin(w * t + ph) + 0.005, amp * w * np.cos(w * t + ph)


def test_observer_law_equals_the_velocity_form_of_68() -> None:
    """Integrating the observer's own states (e_hat, rho, W_2) along a prescribed e(t) gives
    W_hat = Gamma^-1 Z R^T + W_2 equal to W_hat integrated from Gamma^-1 Z (R_dot + mu R)^T."""
    # a 1 s horizon makes Z_dot (the term the rearrangement moves) large
    scenario = with_horizon(paper_scenario(), 1.0)
    cell = build_cell(scenario)
    ctrl = build_controller("observer", scenario, cell)
    traj = ctrl.trajectory
    gain = ctrl.adaptation_gain[:, None]
    mu = scenario.gains.mu
    x_ref = traj.evaluate(0.0)[0]
    q_ref = cell.ik(x_ref)
    J_ref = cell.planar_jacobians(q_ref)  # the voltages are not used here

    def meas_at(t: float) -> Measurements:
        x_d, xd_d, _ = traj.evaluate(t)
        e, e_dot = synthetic_error(t)
        zeros = np.zeros(6)
        return Measurements(t, x_d + e, xd_d + e_dot, q_ref, zeros, zeros, zeros, J_ref)

    def rhs(t: float, state: np.ndarray, missing_zdot: bool = False) -> np.ndarray:
        z = state[: ctrl.n_states]
        _, dz = ctrl.evaluate(t, z, meas_at(t))
        e, e_dot = synthetic_error(t)
        e_hat, e_hat_dot = z[:3], dz[:3]
        R = 2.0 * e - e_hat  # e + x_tilde
        R_dot = 2.0 * e_dot - e_hat_dot
        Z, Z_dot = ctrl.regressor.evaluate(t, e, e_hat_dot)
        W_dot = gain * np.outer(Z, R_dot + mu * R)
        if missing_zdot:  # what W_2 = .. - Gamma^-1 Z_dot R^T would give without that term
            W_dot = W_dot + gain * np.outer(Z_dot, R)
        return np.concatenate([dz, W_dot.reshape(-1)])

    def reconstructed(t: float, z: np.ndarray) -> np.ndarray:
        e, _ = synthetic_error(t)
        R = 2.0 * e - z[:3]
        Z, _ = ctrl.regressor.evaluate(t, e, np.zeros(3))
        return gain * np.outer(Z, R) + z[6:].reshape(-1, 3)

    t0, t1, h = 0.05, 0.45, 2.5e-4
    z0 = ctrl.initial_state(meas_at(t0))
    np.testing.assert_allclose(reconstructed(t0, z0), 0.0, atol=1e-12)  # W_hat(0) = 0

    def integrate(missing_zdot: bool) -> tuple[float, np.ndarray, np.ndarray]:
        state = np.concatenate([z0, np.zeros(ctrl.n_weights)])
        t = t0
        for _ in range(round((t1 - t0) / h)):
            k1 = rhs(t, state, missing_zdot)
            k2 = rhs(t + h / 2, state + h / 2 * k1, missing_zdot)
            k3 = rhs(t + h / 2, state + h / 2 * k2, missing_zdot)
            k4 = rhs(t + h, state + h * k3, missing_zdot)
            state = state + h / 6 * (k1 + 2 * k2 + 2 * k3 + k4)
            t += h
        return t, state[: ctrl.n_states], state[ctrl.n_states :].reshape(-1, 3)

    t, z, W_direct = integrate(missing_zdot=False)
    W_obs = reconstructed(t, z)
    scale = np.max(np.abs(W_direct))
    assert scale > 1.0  # the weights moved
    np.testing.assert_allclose(W_obs, W_direct, rtol=0, atol=1e-8 * scale)
    # the check discriminates: a W_2 law lacking the -Z_dot R^T term would be far off
    _, _, W_naive = integrate(missing_zdot=True)
    assert np.max(np.abs(W_naive - W_direct)) > 1e-2 * scale
    # the signal the observer-based controller feeds back is the same W_hat
    sig = ctrl.signals(t, z, meas_at(t))
    assert sig["weight_norm"][0] == pytest.approx(np.linalg.norm(W_direct), rel=1e-8)


# ---------------------------------------------------------------------- analytic Jacobians
@pytest.mark.parametrize("kappa", [0.0, 0.7])
@pytest.mark.parametrize("sign", [1, -1])
@pytest.mark.parametrize("name", CONTROLLERS)
def test_state_jacobian_matches_finite_differences(name: str, sign: int, kappa: float) -> None:
    scenario = paper_scenario()
    scenario = dataclasses.replace(
        scenario, adaptation=dataclasses.replace(scenario.adaptation, kappa=kappa)
    )
    cell = build_cell(scenario)
    ctrl = build_controller(name, scenario, cell, adaptation_sign=sign)
    t = 4.3
    meas = realistic_measurements(cell, scenario, t, seed=3)
    rng = np.random.default_rng(11)
    z = rng.normal(scale=0.5, size=ctrl.n_states)
    if name == "observer":
        z[:3] = meas.x_o - ctrl.trajectory.evaluate(t)[0] + rng.normal(scale=1e-3, size=3)
    analytic = ctrl.state_jacobian(t, z, meas)
    assert analytic is not None
    dv_dz, dzdot_dz = analytic
    n = ctrl.n_states
    assert dv_dz.shape == (6, n) and dzdot_dz.shape == (n, n)
    fd_v, fd_z = np.empty((6, n)), np.empty((n, n))
    for k in range(n):
        h = 1e-4 * max(1.0, abs(z[k]))
        zp, zm = z.copy(), z.copy()
        zp[k] += h
        zm[k] -= h
        vp, dp = ctrl.evaluate(t, zp, meas)
        vm, dm = ctrl.evaluate(t, zm, meas)
        fd_v[:, k] = (vp - vm) / (2 * h)
        fd_z[:, k] = (dp - dm) / (2 * h)
    for fd, an in ((fd_v, dv_dz), (fd_z, dzdot_dz)):
        scale = max(np.max(np.abs(an)), np.max(np.abs(fd)), 1e-300)
        np.testing.assert_allclose(an, fd, rtol=1e-6, atol=1e-6 * scale)


# ---------------------------------------------------------------------- paper-exact
def test_paper_exact_reports_the_divergence_cleanly(tmp_path: Path, capsys) -> None:
    out = tmp_path / "exact"
    status = main(
        [
            "run", "paper-exact", "--controller", "all", "--out", str(out),
            "--set", "simulation.horizon=1.0", "--no-progress",
        ]
    )  # fmt: skip
    captured = capsys.readouterr()
    assert status == 3, captured.err
    assert "Traceback" not in captured.err + captured.out
    metrics = json.loads((out / "metrics.json").read_text())

    obs = metrics["observer"]
    assert obs["diverged"] is True
    assert 0.005 <= obs["diverged_at_s"] <= 0.1, obs["diverged_at_s"]
    meta = json.loads((out / "observer" / "result.json").read_text())
    assert (out / "observer" / "result.npz").is_file()
    assert meta["status"] == "failed"
    failure = meta["failure"]
    assert failure["quantity"] in failure["message"]
    assert f"t = {failure['time_s']:.6g} s" in failure["message"]
    assert failure["time_s"] == pytest.approx(obs["diverged_at_s"])
    partial = SimulationResult.load(out / "observer" / "result.npz")
    assert len(partial) >= 2 and partial.t[-1] <= obs["diverged_at_s"]

    assert metrics["full"]["diverged"] is False
    assert metrics["full"]["status"] == "completed"
    assert metrics["full"]["simulated_time_s"] == pytest.approx(1.0)
    assert metrics["full-filtered"]["diverged"] is True

    report = (out / "report.md").read_text()
    line = next(ln for ln in report.splitlines() if ln.startswith("- **observer**"))
    assert re.search(r"diverged at t = 0\.0\d+ s", line), line
    assert "observer" in captured.out and "diverged" in captured.out


# ---------------------------------------------------------------------- adaptation sign
def test_flipped_adaptation_sign_is_worse_than_no_adaptation() -> None:
    """On 6 s: derived sign ~3.0 mm, no adaptation ~101 mm, flipped diverges at ~0.054 s."""
    scenario = with_horizon(paper_scenario(), 6.0)
    name = "full-filtered"
    derived = run_metrics(run_controller(scenario, name, progress=False))
    off = dataclasses.replace(
        scenario, adaptation=dataclasses.replace(scenario.adaptation, enabled=False)
    )
    no_adaptation = run_metrics(run_controller(off, name, progress=False))
    flipped_ctrl = build_controller(name, scenario, build_cell(scenario), adaptation_sign=-1)
    flipped = run_metrics(run_controller(scenario, name, controller=flipped_ctrl, progress=False))

    assert derived["status"] == "completed" and no_adaptation["status"] == "completed"
    rms_derived = derived["rms_position_error_last_half_m"]
    rms_off = no_adaptation["rms_position_error_last_half_m"]
    assert rms_off > 5.0 * rms_derived, (rms_off, rms_derived)
    if not flipped["diverged"]:
        assert flipped["rms_position_error_last_half_m"] > rms_off, flipped
    else:
        assert flipped["diverged_at_s"] < 1.0, flipped


# ---------------------------------------------------------------------- sampled data
@functools.cache
def sampled_run(name: str) -> dict:
    scenario = with_horizon(load_scenario("paper-sampled-1khz"), 8.0)
    return run_metrics(run_controller(scenario, name, progress=False))


def test_sampled_scenario_is_stable_at_1_khz() -> None:
    scenario = load_scenario("paper-sampled-1khz")
    assert scenario.simulation.mode == "sampled" and scenario.simulation.rate == 1000.0
    assert scenario.gains.internal_force_law == "digital"
    import warnings

    with warnings.catch_warnings():
        warnings.simplefilter("error", SampledDataWarning)  # the scenario's gains must not warn
        metrics = {n: sampled_run(n) for n in ("observer", "full-filtered")}
    for name, m in metrics.items():
        assert m["status"] == "completed", (name, m["failure_message"])
        assert m["rms_position_error_last_half_m"] <= 8 * MM, (name, m)
        # the digital internal-force law at 1 kHz with one sample of delay (issue 26)
        assert m["rms_internal_force_error_after_1s_N"] <= 0.5, (name, m)
        assert m["max_internal_force_error_after_1s_N"] <= 5.0, (name, m)


def test_sampled_with_k_i_100_warns_before_the_run_and_diverges() -> None:
    scenario = load_scenario(
        "paper-sampled-1khz",
        ["gains.internal_force_law=paper", "gains.k_internal=100.0", "simulation.horizon=0.2"],
    )
    cell = build_cell(scenario)
    ctrl = build_controller("observer", scenario, cell)
    calls: list[tuple[float, int]] = []
    evaluate = ctrl.evaluate

    with pytest.warns(SampledDataWarning) as record:

        def probe(t, z, meas):
            calls.append((t, len(record)))  # how many warnings were out at this call
            return evaluate(t, z, meas)

        ctrl.evaluate = probe
        result = run_controller(scenario, "observer", controller=ctrl, progress=False)

    messages = [str(w.message) for w in record if issubclass(w.category, SampledDataWarning)]
    assert any("1000 Hz" in msg and "K_I" in msg for msg in messages), messages
    # every evaluation past t = 0 (the run itself) came after the warnings
    assert calls and all(n >= 1 for t, n in calls if t > 0), calls[:5]
    assert result.metadata["warnings"] == messages
    m = run_metrics(result)
    assert m["diverged"], m
    assert m["diverged_at_s"] <= 0.05, m["diverged_at_s"]


def test_cli_prints_the_sampled_data_warning(tmp_path: Path, capsys) -> None:
    status = main(
        [
            "run", "paper-sampled-1khz", "--controller", "observer", "--out",
            str(tmp_path / "s"), "--set", "gains.k_internal=100.0",
            "--set", "gains.internal_force_law=paper",
            "--set", "simulation.horizon=0.05", "--no-progress",
        ]
    )  # fmt: skip
    err = capsys.readouterr().err
    assert status == 3
    assert "qbss-pin: warning:" in err and "1000 Hz" in err and "K_I" in err
    assert "Traceback" not in err


def _same_run(a: SimulationResult, b: SimulationResult) -> None:
    """Bit for bit the same recorded run."""
    for field in dataclasses.fields(SimulationResult):
        if field.name not in ("signals", "metadata"):
            np.testing.assert_array_equal(getattr(a, field.name), getattr(b, field.name))
    assert a.signals.keys() == b.signals.keys()
    for name in a.signals:
        np.testing.assert_array_equal(a.signals[name], b.signals[name])


@pytest.mark.parametrize("scenario_name", ["paper", "ur5-panda"])
def test_a_cell_that_was_checked_and_ran_gives_the_runs_of_a_new_one(scenario_name) -> None:
    """What run_study relies on to build the cell once: a cell keeps nothing of its use."""
    from qbss_pin.studies.workspace_check import check_workspace

    scenario = with_horizon(load_scenario(scenario_name), 0.3)
    used = build_cell(scenario)
    check_workspace(scenario, used)
    for name in ("full", "observer", "full-filtered"):  # one after the other on the one cell
        again = run_controller(scenario, name, progress=False, check=False, cell=used)
        _same_run(again, run_controller(scenario, name, progress=False, check=False))


def _readme_study_table() -> dict[str, list[str]]:
    """The README's paper-study table: controller -> its cells (strings, with units)."""
    readme = (Path(__file__).resolve().parents[1] / "README.md").read_text(encoding="utf-8")
    rows = {}
    for line in readme.splitlines():
        match = re.match(r"\| `(full|observer|full-filtered)` \|(.*)\|\s*$", line)
        if match and "mm" in match.group(2):
            rows[match.group(1)] = [c.strip() for c in match.group(2).split("|")]
    return rows


def test_the_readme_table_is_a_fresh_paper_study() -> None:
    """README.md's paper-study numbers, to their printed digits, are this run's metrics."""
    rows = _readme_study_table()
    assert sorted(rows) == sorted(CONTROLLERS), rows
    for name in CONTROLLERS:
        m = paper_run(name)[1]
        cells = rows[name]
        assert cells[0] == f"{m['rms_position_error_last_half_m'] / MM:.2f} mm", (name, cells)
        assert cells[1] == f"{m['max_position_error_m'] / MM:.1f} mm", (name, cells)
        assert cells[2] == f"{m['peak_voltage_after_1s_V']:.1f} V", (name, cells)
        assert cells[3] == f"{m['rms_internal_force_error_N']:.3f} N", (name, cells)
        if name == "observer":
            first = m["observer_velocity_error_rms_first_s"]
            last = m["observer_velocity_error_rms_last_half"]
            assert cells[4] == f"{first:.3f} / {last:.1e}", (name, cells)
