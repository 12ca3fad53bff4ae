"""Compare approximators on a scenario, and the q-BSS parameter study (issue 7).

:func:`compare_approximators` runs the scenario once per (approximator, terms per axis,
controller) and measures, per run:

- ``rms_position_error_last_half_m``: RMS of the position-error norm over the last half of
  the horizon [m] (:func:`~qbss_pin.studies.metrics.run_metrics`);
- ``peak_voltage_after_1s_V``: largest motor voltage after the first second [V];
- ``regressor_size``: length of ``Z_sigma``, ``3 n_terms`` (``6 n_terms`` on a spatial cell:
  the basis on the three translation and the three rotation errors);
- ``weights_adapted``: entries of ``W_hat``, ``3 n_terms x 3`` (spatial: ``6 n_terms x 6``);
- ``rms_rotation_error_last_half_rad`` (spatial scenarios only): RMS rotation angle over the
  last half [rad];
- ``eval_time_us``: mean wall time of one ``controller.evaluate`` call [us], by ``timeit``
  in this process on a fixed measurement, at changing times so that the regressor cache
  never hits (the basis is evaluated on every call); ``basis_eval_time_us``: the same for
  the basis ``values_and_derivatives`` of one scalar input alone;
- ``gram_condition_number``: condition number of ``int_0^1 xi xi^T ds`` (Gauss quadrature);
- ``diverged`` and ``wall_time_s`` (of the whole simulation).

It writes ``out/approximators.md`` (table), ``out/approximators.json`` (rows) and
``out/figures/approximators_rms.png``, ``out/figures/approximators_eval_time.png``, each
atomically. :func:`qbss_parameter_study` does the same for q-BSS over ``q``, ``N``, ``p``
(``qbss_parameters.md``, ``.json``, ``figures/qbss_parameters.png``).

:func:`register_cli` adds ``qbss-pin compare-approximators``.
"""

from __future__ import annotations

import json
import math
import timeit
from collections.abc import Callable, Sequence
from dataclasses import replace
from pathlib import Path
from typing import Any

import numpy as np

from qbss_pin.approximation.approximators import (
    APPROXIMATOR_NAMES,
    approximator_from_settings,
    gram_matrix,
)
from qbss_pin.errors import ParameterError, QbssPinError
from qbss_pin.studies.scenario import CONTROLLERS, Scenario
from qbss_pin.utils.arguments import checked_arguments
from qbss_pin.utils.atomic_io import atomic_path, write_text_atomic

__all__ = [
    "compare_approximators",
    "qbss_parameter_study",
    "scenario_with_approximator",
]

#: Default terms per axis of the comparison.
DEFAULT_SIZES: tuple[int, ...] = (5, 11, 21)
#: Calls per timing repeat, and repeats (the minimum over repeats is kept).
_TIMING_CALLS = 200
_TIMING_REPEATS = 5


class ComparisonOutputExistsError(QbssPinError):
    """The comparison files exist in the output folder (pass ``force=True`` / ``--force``)."""


def scenario_with_approximator(
    scenario: Scenario, name: str, n_terms: int, **params: Any
) -> Scenario:
    """A copy of ``scenario`` using approximator ``name`` with ``n_terms`` terms per axis.

    For ``qbss`` the scenario's ``p`` (or ``params["p"]``) is kept and
    ``N = n_terms - p - 1``; ``params`` may also set ``q``, ``alpha``, ``beta``, ``width``.

    Raises:
        ParameterError: Unknown name or invalid size (e.g. ``qbss`` with ``n_terms < p + 2``).
    """
    if name not in APPROXIMATOR_NAMES:
        raise ParameterError(
            f"approximator = {name!r} is unknown; valid: {', '.join(APPROXIMATOR_NAMES)}"
        )
    a = replace(scenario.approximator, name=name, n_terms=n_terms, **params)
    if name == "qbss":
        a = replace(a, N=n_terms - a.p - 1)
    approximator_from_settings(a)  # validate now, with the parameter in the message
    return replace(scenario, approximator=a)


def _time_evaluation(scenario: Scenario, controller_name: str) -> tuple[float, float]:
    """Mean time of one ``controller.evaluate`` and of one basis evaluation [s]."""
    from qbss_pin.studies.builders import (
        build_cell,
        build_controller,
        build_plant,
        initial_plant_state,
    )

    cell = build_cell(scenario)
    plant = build_plant(scenario, cell)
    controller = build_controller(controller_name, scenario, cell)
    y0 = initial_plant_state(scenario, plant)
    meas = plant.measure(0.0, y0, plant.mechanics(0.0, y0))
    z0 = np.asarray(controller.initial_state(meas), dtype=float)
    times = np.linspace(0.0, scenario.simulation.horizon, _TIMING_CALLS + 1)[1:].tolist()
    evaluate = controller.evaluate

    def run_controller_calls() -> None:
        for t in times:
            evaluate(t, z0, meas)

    basis = controller.regressor.basis
    inputs = [min(t / scenario.regressor_time_scale, 1.0) for t in times]

    def run_basis_calls() -> None:
        for s in inputs:
            basis.values_and_derivatives(s)

    ctrl = min(timeit.repeat(run_controller_calls, number=1, repeat=_TIMING_REPEATS))
    bas = min(timeit.repeat(run_basis_calls, number=1, repeat=_TIMING_REPEATS))
    return ctrl / _TIMING_CALLS, bas / _TIMING_CALLS


def _finite(value: Any) -> float | None:
    """``value`` as a float, ``None`` if missing or not finite (JSON-safe)."""
    if value is None:
        return None
    x = float(value)
    return x if math.isfinite(x) else None


def _measure_run(scenario: Scenario, controller_name: str) -> tuple[dict[str, Any], Any]:
    """Simulate and measure one run; returns the row entries and the result."""
    from qbss_pin.studies.metrics import run_metrics
    from qbss_pin.studies.study import run_controller

    result = run_controller(scenario, controller_name, progress=False, check=False)
    m = run_metrics(result)
    eval_s, basis_s = _time_evaluation(scenario, controller_name)
    n_terms = int(approximator_from_settings(scenario.approximator).n_terms)
    axes = 6 if scenario.spatial else 3  # task axes: (x, y, phi), or six on a spatial cell
    row = {
        "controller": controller_name,
        "terms_per_axis": n_terms,
        "regressor_size": axes * n_terms,
        "weights_adapted": axes * n_terms * axes,
        "rms_position_error_last_half_m": _finite(m["rms_position_error_last_half_m"]),
        "peak_voltage_after_1s_V": _finite(m["peak_voltage_after_1s_V"]),
        "diverged": bool(m["diverged"]),
        "diverged_at_s": _finite(m["diverged_at_s"]),
        "wall_time_s": _finite(m["wall_time_s"]),
        "eval_time_us": eval_s * 1e6,
        "basis_eval_time_us": basis_s * 1e6,
    }
    if scenario.spatial:  # the rotation error of the six task axes [rad]
        row["rms_rotation_error_last_half_rad"] = _finite(m["rms_rotation_error_last_half_rad"])
    return row, result


def _condition(matrix: np.ndarray) -> float | None:
    """2-norm condition number, ``None`` if infinite (singular)."""
    c = float(np.linalg.cond(matrix))
    return c if math.isfinite(c) else None


def _check_out(out: Path, stems: Sequence[str], force: bool) -> None:
    existing = [out / s for s in stems if (out / s).exists()]
    if existing and not force:
        raise ComparisonOutputExistsError(
            f"{existing[0]} exists; choose another --out or pass --force to replace it"
        )


@checked_arguments
def compare_approximators(
    scenario: Scenario,
    sizes: Sequence[int] = DEFAULT_SIZES,
    names: Sequence[str] = APPROXIMATOR_NAMES,
    controllers: Sequence[str] = ("observer",),
    out: str | Path | None = None,
    force: bool = False,
    log: Callable[[str], None] = print,
    gain_normalisation: str = "none",
) -> list[dict[str, Any]]:
    """Run ``scenario`` with each approximator at each size and controller, and measure it.

    The adaptation law feeds back ``Z^T Gamma^-1 Z`` (e.g. the ``(Z^T Gamma^-1 Z) R`` term of
    the observer controller), so with one learning rate ``Gamma`` a basis with more energy
    ``int ||xi||^2 ds`` (Fourier, Chebyshev: ~ n_terms / 2; q-BSS: < 1) gets a higher
    effective adaptation gain. ``gain_normalisation = "energy"`` multiplies each learning
    rate by ``trace(G) / trace(G_ref)``, ``G = int_0^1 xi xi^T ds`` and ``G_ref`` that of
    the scenario's own approximator, so that every basis has the same mean
    ``Z^T Gamma^-1 Z`` as the scenario's; ``"none"`` keeps the scenario's learning rates.

    Args:
        scenario: The base scenario (its approximator section is replaced per run; the
            basis input, horizon, gains and learning rates are kept).
        sizes: Terms per task axis (``qbss``: ``N = size - p - 1``).
        names: Approximator names (see
            :data:`~qbss_pin.approximation.approximators.APPROXIMATOR_NAMES`).
        controllers: Controller names (``observer``, ``full``, ``full-filtered``).
        out: Folder for ``approximators.md``, ``approximators.json`` and
            ``figures/approximators_*.png``; ``None`` writes nothing.
        force: Replace existing comparison files in ``out``.
        log: Progress messages.
        gain_normalisation: ``"none"`` or ``"energy"`` (see above).

    Returns:
        One row (a JSON-serialisable dict, see the module docstring) per run, in the order
        approximator, size, controller; ``learning_rate_scale`` is the factor applied.

    Raises:
        ParameterError: An unknown approximator or controller, or an invalid size.
        ComparisonOutputExistsError: ``out`` already holds the files and ``force`` is false.
        UnreachablePoseError, WorkspaceError: The scenario's path is out of reach.

    Examples:
        >>> import qbss_pin as qp
        >>> scenario = qp.with_horizon(qp.load_scenario("paper"), 0.05)  # [s]
        >>> rows = qp.compare_approximators(
        ...     scenario, sizes=[5], names=["qbss", "fourier"], log=lambda message: None)
        >>> [(r["approximator"], r["regressor_size"], r["diverged"]) for r in rows]
        [('qbss', 15, False), ('fourier', 15, False)]
        >>> rows[0]["params"], round(rows[1]["gram_condition_number"], 6)
        ('N=4, p=0, alpha=0, beta=0, q=0.9', 2.0)
    """
    from qbss_pin.studies.builders import build_cell
    from qbss_pin.studies.study import check_scenario_workspace

    for c in controllers:
        if c not in CONTROLLERS:
            raise ParameterError(f"controller = {c!r} is unknown; valid: {', '.join(CONTROLLERS)}")
    if not sizes or not names or not controllers:
        raise ParameterError("sizes, names and controllers must each be non-empty")
    if gain_normalisation not in ("none", "energy"):
        raise ParameterError(
            f"gain_normalisation = {gain_normalisation!r} is unknown; valid: none, energy"
        )
    variants = [(n, k, scenario_with_approximator(scenario, n, k)) for n in names for k in sizes]
    reference_energy = float(
        np.trace(gram_matrix(approximator_from_settings(scenario.approximator)))
    )
    if out is not None:
        out = Path(out)
        _check_out(out, ("approximators.md", "approximators.json"), force)
    check_scenario_workspace(scenario, build_cell(scenario))
    rows: list[dict[str, Any]] = []
    for name, _size, variant in variants:
        basis = approximator_from_settings(variant.approximator)
        gram = gram_matrix(basis)
        cond = _condition(gram)
        scale = 1.0
        if gain_normalisation == "energy":
            scale = float(np.trace(gram)) / reference_energy
            lr = variant.adaptation.learning_rate
            lr = replace(
                lr, full=lr.full * scale, observer=lr.observer * scale,
                full_filtered=lr.full_filtered * scale,
            )  # fmt: skip
            variant = replace(variant, adaptation=replace(variant.adaptation, learning_rate=lr))
        for c in controllers:
            row, _ = _measure_run(variant, c)
            row = {"approximator": name, "params": _params_text(basis), **row}
            row["gram_condition_number"] = cond
            row["learning_rate_scale"] = scale
            rows.append(row)
            log(_row_summary(row))
    if out is not None:
        _write_comparison(rows, scenario, out, sizes, names, controllers, gain_normalisation)
    return rows


def _params_text(basis: Any) -> str:
    """Short text of an approximator's parameters."""
    params = basis.params
    if not isinstance(params, dict):  # QBSSParameters
        p = params
        return f"N={p.N}, p={p.p}, alpha={p.alpha:g}, beta={p.beta:g}, q={p.q:g}"
    return ", ".join(
        f"{k}={v:.4g}" if isinstance(v, float) else f"{k}={v}" for k, v in params.items()
    )


def _row_summary(row: dict[str, Any]) -> str:
    rms = row["rms_position_error_last_half_m"]
    rms_text = "n/a" if rms is None else f"{rms * 1e3:.3f} mm"
    status = " DIVERGED" if row["diverged"] else ""
    return (
        f"{row['approximator']:>9s} {row['terms_per_axis']:3d} terms {row['controller']:>13s}: "
        f"RMS {rms_text}, eval {row['eval_time_us']:.1f} us{status}"
    )


def _fmt(value: float | None, scale: float = 1.0, spec: str = ".3f") -> str:
    return "n/a" if value is None else format(value * scale, spec)


def comparison_table(rows: Sequence[dict[str, Any]]) -> str:
    """The comparison rows as a Markdown table (with a rotation column for spatial rows)."""
    rotation = any("rms_rotation_error_last_half_rad" in r for r in rows)
    lines = [
        "| approximator | terms/axis | controller | RMS error last half [mm] | "
        + ("RMS rotation error last half [deg] | " if rotation else "")
        + "peak voltage after 1 s [V] | regressor size | weights adapted | eval time [us] | "
        "basis eval [us] | cond(Gram) | learning-rate scale | diverged |",
        "|---|---:|---|---:|"
        + ("---:|" if rotation else "")
        + "---:|---:|---:|---:|---:|---:|---:|---|",
    ]
    for r in rows:
        diverged = f"yes, at {_fmt(r['diverged_at_s'], 1, '.2f')} s" if r["diverged"] else "no"
        angle = r.get("rms_rotation_error_last_half_rad")
        lines.append(
            f"| {r['approximator']} | {r['terms_per_axis']} | {r['controller']} | "
            f"{_fmt(r['rms_position_error_last_half_m'], 1e3)} | "
            + (f"{_fmt(angle, 180.0 / math.pi, '.3f')} | " if rotation else "")
            + f"{_fmt(r['peak_voltage_after_1s_V'], 1, '.1f')} | {r['regressor_size']} | "
            f"{r['weights_adapted']} | {r['eval_time_us']:.1f} | "
            f"{r['basis_eval_time_us']:.1f} | {_fmt(r['gram_condition_number'], 1, '.3g')} | "
            f"{r.get('learning_rate_scale', 1.0):.3g} | {diverged} |"
        )
    return "\n".join(lines) + "\n"


def _write_comparison(
    rows: list[dict[str, Any]],
    scenario: Scenario,
    out: Path,
    sizes: Sequence[int],
    names: Sequence[str],
    controllers: Sequence[str],
    gain_normalisation: str = "none",
) -> None:
    normalised = (
        "learning rates scaled by each basis's energy trace(int xi xi^T ds) relative to the "
        "scenario's approximator"
        if gain_normalisation == "energy"
        else "the scenario's learning rates for every approximator"
    )
    header = (
        f"# Approximator comparison on scenario `{scenario.name}`\n\n"
        f"Horizon {scenario.simulation.horizon:g} s, basis input "
        f"`{scenario.approximator.basis_input}`, sizes {list(sizes)} terms per axis, "
        f"controllers {', '.join(controllers)}, {normalised}. RMS of the position-error "
        "norm over the last half; evaluation times are the mean of one "
        "`controller.evaluate` call (and of one basis evaluation) in this process.\n\n"
        "![RMS vs terms](figures/approximators_rms.png)\n"
        "![evaluation time vs terms](figures/approximators_eval_time.png)\n\n"
    )
    _plot_comparison(rows, out / "figures", names, controllers)
    payload = {
        "scenario": scenario.name,
        "horizon_s": scenario.simulation.horizon,
        "gain_normalisation": gain_normalisation,
        "rows": rows,
    }
    write_text_atomic(
        out / "approximators.json", json.dumps(payload, indent=2, allow_nan=False) + "\n"
    )
    write_text_atomic(out / "approximators.md", header + comparison_table(rows))


_MARKERS = ("o", "s", "^", "v", "D", "P", "X", "*")


def _plot_comparison(
    rows: Sequence[dict[str, Any]],
    folder: Path,
    names: Sequence[str],
    controllers: Sequence[str],
) -> list[Path]:
    """Write ``approximators_rms.png`` and ``approximators_eval_time.png`` to ``folder``."""
    from matplotlib.figure import Figure

    written = []
    specs = (
        ("approximators_rms.png", "rms_position_error_last_half_m", 1e3,
         "RMS position error, last half [mm]"),
        ("approximators_eval_time.png", "eval_time_us", 1.0,
         "controller.evaluate time [us]"),
    )  # fmt: skip
    for filename, key, scale, label in specs:
        fig = Figure(figsize=(4.2 * len(controllers), 3.4))
        axes = fig.subplots(1, len(controllers), squeeze=False)
        try:
            for ax, c in zip(axes[0], controllers, strict=True):
                for i, name in enumerate(names):
                    pts = [
                        (r["terms_per_axis"], r[key] * scale, r["diverged"])
                        for r in rows
                        if r["approximator"] == name and r["controller"] == c
                        and r[key] is not None
                    ]  # fmt: skip
                    if not pts:
                        continue
                    x, y, bad = zip(*pts, strict=True)
                    ax.plot(x, y, marker=_MARKERS[i % len(_MARKERS)], label=name)
                    xb = [a for a, b in zip(x, bad, strict=True) if b]
                    yb = [a for a, b in zip(y, bad, strict=True) if b]
                    if xb:
                        ax.plot(xb, yb, "x", color="k", markersize=9)
                ax.set_yscale("log")
                ax.set_xlabel("terms per axis")
                ax.set_ylabel(label)
                ax.set_title(c)
                ax.grid(True, which="both", alpha=0.3)
            axes[0][-1].legend(fontsize=7)
            fig.tight_layout()
            with atomic_path(folder / filename) as tmp:
                fig.savefig(tmp, format="png", dpi=90)
            written.append(folder / filename)
        finally:
            fig.clear()
    return written


# ---------------------------------------------------------------------- q-BSS parameters
def _run_gram(result: Any, scenario: Scenario) -> np.ndarray:
    """``mean_t xi xi^T`` of the x-axis block of ``Z`` over the recorded samples.

    One axis block (n_terms x n_terms): with the time input the three blocks of ``Z`` are the
    same basis, so the full 3 n_terms Gram matrix is singular by construction. On a spatial
    run the block is evaluated on the translation error (the rotation blocks are the same
    basis).
    """
    from qbss_pin.studies.builders import build_regressor
    from qbss_pin.studies.metrics import spatial_pose_error

    regressor = build_regressor(scenario)
    t = np.asarray(result.t, dtype=float)
    if scenario.spatial:  # the translation block of [p - p_d; log3(R R_d^T)] [m]
        error = spatial_pose_error(result)[:, :3]
    else:
        error = np.asarray(result.x_o, dtype=float) - np.asarray(result.x_d, dtype=float)
    keep = np.all(np.isfinite(error), axis=1)
    Z = np.array(
        [regressor.evaluate(float(ti), ei, np.zeros(3))[0] for ti, ei in zip(t[keep], error[keep],
                                                                             strict=True)]
    )  # fmt: skip
    Z = Z[:, : regressor.n_terms]
    return Z.T @ Z / max(len(Z), 1)


def qbss_parameter_study(
    scenario: Scenario,
    qs: Sequence[float] = (0.5, 0.7, 0.9, 0.99, 1.0),
    Ns: Sequence[int] = (5, 10, 20),
    ps: Sequence[int] = (0, 2),
    controller: str = "observer",
    out: str | Path | None = None,
    force: bool = False,
    log: Callable[[str], None] = print,
) -> list[dict[str, Any]]:
    """Effect of the q-BSS ``q``, ``N``, ``p`` on tracking and on conditioning.

    ``alpha`` and ``beta`` only move the sampling nodes ``([k]_q + alpha) / ([N]_q + beta)``
    of the operator; the basis functions (7), hence the regressor, do not depend on them, so
    they are left at the scenario's values.

    Args:
        scenario: Base scenario (its q-BSS ``alpha``, ``beta`` and basis input are kept).
        qs: Values of ``q`` in ``(0, 1]``.
        Ns: Values of ``N >= 1``.
        ps: Values of ``p >= 0``.
        controller: The controller run for each combination.
        out: Folder for ``qbss_parameters.md``, ``.json`` and ``figures/qbss_parameters.png``
            (``None``: write nothing).
        force: Replace existing files.
        log: Progress messages.

    Returns:
        One row per ``(q, N, p)``: the run measurements of :func:`compare_approximators`
        plus ``q``, ``N``, ``p``, ``gram_condition_number`` (of ``int_0^1 xi xi^T ds``) and
        ``run_gram_condition_number`` (of ``mean xi xi^T`` of one axis block of ``Z`` over the
        recorded samples).

    Raises:
        ParameterError: An invalid ``q``, ``N``, ``p`` or controller.
        ComparisonOutputExistsError: The files exist and ``force`` is false.
    """
    from qbss_pin.studies.builders import build_cell
    from qbss_pin.studies.study import check_scenario_workspace

    if controller not in CONTROLLERS:
        raise ParameterError(
            f"controller = {controller!r} is unknown; valid: {', '.join(CONTROLLERS)}"
        )
    variants = []
    for p in ps:
        for N in Ns:
            for q in qs:
                a = replace(scenario.approximator, name="qbss", N=N, p=p, q=q)
                approximator_from_settings(a)  # validate before any run
                variants.append((q, N, p, replace(scenario, approximator=a)))
    if out is not None:
        out = Path(out)
        _check_out(out, ("qbss_parameters.md", "qbss_parameters.json"), force)
    check_scenario_workspace(scenario, build_cell(scenario))
    rows = []
    for q, N, p, variant in variants:
        basis = approximator_from_settings(variant.approximator)
        row, result = _measure_run(variant, controller)
        row = {"q": q, "N": N, "p": p, **row}
        row["gram_condition_number"] = _condition(gram_matrix(basis))
        row["run_gram_condition_number"] = _condition(_run_gram(result, variant))
        rows.append(row)
        rms = row["rms_position_error_last_half_m"]
        log(
            f"q={q:g} N={N} p={p}: RMS {_fmt(rms, 1e3)} mm, "
            f"cond {_fmt(row['gram_condition_number'], 1, '.3g')}"
            + (" DIVERGED" if row["diverged"] else "")
        )
    if out is not None:
        _write_parameter_study(rows, scenario, controller, out, qs, Ns, ps)
    return rows


def parameter_table(rows: Sequence[dict[str, Any]]) -> str:
    """The q-BSS parameter-study rows as a Markdown table."""
    lines = [
        "| q | N | p | terms/axis | RMS error last half [mm] | peak voltage after 1 s [V] | "
        "cond(int xi xi^T ds) | cond(mean xi xi^T along the run) | diverged |",
        "|---:|---:|---:|---:|---:|---:|---:|---:|---|",
    ]
    for r in rows:
        lines.append(
            f"| {r['q']:g} | {r['N']} | {r['p']} | {r['terms_per_axis']} | "
            f"{_fmt(r['rms_position_error_last_half_m'], 1e3)} | "
            f"{_fmt(r['peak_voltage_after_1s_V'], 1, '.1f')} | "
            f"{_fmt(r['gram_condition_number'], 1, '.3g')} | "
            f"{_fmt(r['run_gram_condition_number'], 1, '.3g')} | "
            f"{'yes' if r['diverged'] else 'no'} |"
        )
    return "\n".join(lines) + "\n"


def _write_parameter_study(
    rows: list[dict[str, Any]],
    scenario: Scenario,
    controller: str,
    out: Path,
    qs: Sequence[float],
    Ns: Sequence[int],
    ps: Sequence[int],
) -> None:
    from matplotlib.figure import Figure

    fig = Figure(figsize=(9.0, 3.6))
    ax_rms, ax_cond = fig.subplots(1, 2)
    try:
        styles = ("-", "--", ":", "-.")
        for i, p in enumerate(ps):
            for j, N in enumerate(Ns):
                sel = [r for r in rows if r["p"] == p and r["N"] == N]
                q = [r["q"] for r in sel]
                rms = [
                    np.nan if r["rms_position_error_last_half_m"] is None
                    else r["rms_position_error_last_half_m"] * 1e3
                    for r in sel
                ]  # fmt: skip
                cond = [np.nan if r["gram_condition_number"] is None
                        else r["gram_condition_number"] for r in sel]  # fmt: skip
                kw = {"color": f"C{j}", "linestyle": styles[i % len(styles)], "marker": "o"}
                ax_rms.plot(q, rms, label=f"N={N}, p={p}", **kw)
                ax_cond.plot(q, cond, **kw)
        ax_rms.set_yscale("log")
        ax_rms.set_xlabel("q")
        ax_rms.set_ylabel(f"{controller}: RMS position error, last half [mm]")
        ax_cond.set_yscale("log")
        ax_cond.set_xlabel("q")
        ax_cond.set_ylabel("cond(int_0^1 xi xi^T ds)")
        for ax in (ax_rms, ax_cond):
            ax.grid(True, which="both", alpha=0.3)
        ax_rms.legend(fontsize=7)
        fig.tight_layout()
        with atomic_path(out / "figures" / "qbss_parameters.png") as tmp:
            fig.savefig(tmp, format="png", dpi=90)
    finally:
        fig.clear()
    payload = {"scenario": scenario.name, "controller": controller, "rows": rows}
    write_text_atomic(
        out / "qbss_parameters.json", json.dumps(payload, indent=2, allow_nan=False) + "\n"
    )
    header = (
        f"# q-BSS parameter study on scenario `{scenario.name}` ({controller})\n\n"
        f"Horizon {scenario.simulation.horizon:g} s, q in {list(qs)}, N in {list(Ns)}, "
        f"p in {list(ps)}; alpha = {scenario.approximator.alpha:g}, beta = "
        f"{scenario.approximator.beta:g} (they only move the nodes).\n\n"
        "![q-BSS parameters](figures/qbss_parameters.png)\n\n"
    )
    write_text_atomic(out / "qbss_parameters.md", header + parameter_table(rows))
