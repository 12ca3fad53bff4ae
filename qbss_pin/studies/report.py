"""Markdown report of a study: scenario, run status, comparison table, figures, notes.

:func:`write_report` writes ``folder/report.md`` atomically. The table has one row per
controller; tracking errors are in [mm] (x, y) and [mrad] (phi), voltages in [V], the
internal-force error in [N] (all six components, N m for the moments), the observer velocity
error in [m/s] (Euclidean norm of the three components), wall time in [s]. Figures are linked
relative to the report, so the folder can be moved or shared whole.

A spatial study (its metrics have the rotation-error keys) gets the spatial table instead:
per-axis errors ``x / y / z`` [mm] and ``r_x / r_y / r_z`` [mrad], the position error [mm] and
as a fraction of the path's extent [%], the rotation error [deg], the internal force [N] and
internal moment [N m], the joints' limits.
"""

from __future__ import annotations

import math
import os
from collections.abc import Mapping, Sequence
from pathlib import Path
from typing import Any

from qbss_pin.simulation.result import SimulationResult, named_results
from qbss_pin.studies.figures import FIGURE_CAPTIONS
from qbss_pin.studies.metrics import ratio, study_metrics
from qbss_pin.utils.arguments import checked_arguments
from qbss_pin.utils.atomic_io import write_text_atomic

#: Image suffixes a Markdown viewer shows inline; other formats are linked.
_INLINE_SUFFIXES = (".png", ".svg")
#: The paper's pair and the like-for-like pair: (title, reference, compared).
COMPARISONS: tuple[tuple[str, str, str, str], ...] = (
    (
        "The paper's pair (full vs observer)",
        "full",
        "observer",
        "The paper compares its Section 3 full-state controller (law (19)) with its Section 4 "
        "observer-based controller (law (68)). The two differ in more than the observer: law "
        "(19) weights the error through `x^T E B` (about `0.0025 e + 0.025 e_dot` per axis with "
        "Q = I), law (68) through `R_dot + mu R` (about `e_dot + 10 e`), and the scenario may "
        "give them different adaptation gains.",
    ),
    (
        "Like for like (full-filtered vs observer)",
        "full-filtered",
        "observer",
        "`full-filtered` is the Section 4 controller with the object velocity measured "
        "(`x_tilde = 0`); with the same adaptation gain as the observer-based one (as in the "
        "default scenario), this ratio isolates what estimating the velocity costs.",
    ),
)


@checked_arguments
def write_report(
    results: Mapping[str, SimulationResult] | Sequence[SimulationResult] | SimulationResult,
    metrics: Mapping[str, Mapping[str, Any]] | None,
    folder: str | Path,
    scenario_text: str | None,
    figure_paths: Sequence[str | Path],
    notes: list[str] | None = None,
) -> Path:
    """Write ``folder/report.md`` and return its path.

    Args:
        results: The runs: one result, ``{name: SimulationResult}`` (a study's) or a
            sequence of results (named by their controllers, made unique when repeated).
        metrics: ``{controller_name: run_metrics(...)}`` as from
            :func:`~qbss_pin.studies.metrics.study_metrics`; computed from ``results`` if ``None``.
        folder: Folder of the report (created if missing); figure links are relative to it.
        scenario_text: The scenario (TOML text) shown in a fenced block, or ``None``.
        figure_paths: Figure files (e.g. from :func:`~qbss_pin.studies.figures.plot_study`); files
            that do not exist are listed as missing, not linked.
        notes: Free-text notes appended as a list.

    Returns:
        The path of the report.

    Examples:
        >>> import tempfile
        >>> import qbss_pin as qp
        >>> results = {"observer": qp.simulate_scenario("paper", "observer", horizon=0.05)}
        >>> path = qp.write_report(results, None, tempfile.mkdtemp(), None, figure_paths=[])
        >>> path.name, path.read_text().splitlines()[0]
        ('report.md', '# qbss_pin study report')
    """
    results = named_results(results)
    folder = Path(folder)
    if metrics is None:
        metrics = study_metrics(results)
    names = list(results) + [n for n in metrics if n not in results]
    lines: list[str] = ["# qbss_pin study report", ""]
    lines += _scenario_section(scenario_text)
    lines += _status_section(names, metrics)
    lines += _table_section(names, metrics)
    for title, reference, compared, explanation in COMPARISONS:
        lines += _comparison_section(title, reference, compared, explanation, metrics)
    lines += _figures_section(folder, figure_paths)
    if notes:
        lines += ["## Notes", ""]
        lines += [f"- {note}" for note in notes]
        lines.append("")
    return write_text_atomic(folder / "report.md", "\n".join(lines).rstrip("\n") + "\n")


def format_number(value: float | None) -> str:
    """Three significant figures in fixed notation (``"n/a"`` for ``None``).

    Values in [1e-3, 1e5) are written in fixed notation (``3.00``, ``12.0``, ``123``,
    ``0.0123``, ``12345``), others in scientific notation (``1.23e-05``).
    """
    if value is None or not math.isfinite(value):
        return "n/a"
    if value == 0.0:
        return "0"
    magnitude = abs(value)
    if 1e-3 <= magnitude < 1e5:
        decimals = max(0, 2 - math.floor(math.log10(magnitude)))
        text = f"{value:.{decimals}f}"
        # rounding may add a digit (9.995 -> 10.00): keep three significant figures
        if decimals and abs(float(text)) >= 10 ** (3 - decimals):
            text = f"{value:.{decimals - 1}f}"
        return text
    return f"{value:.2e}"


# ---------------------------------------------------------------------- sections
def _scenario_section(scenario_text: str | None) -> list[str]:
    lines = ["## Scenario", ""]
    if scenario_text:
        fence = "````" if "```" in scenario_text else "```"
        lines += [f"{fence}toml", scenario_text.rstrip("\n"), fence, ""]
    else:
        lines += ["No scenario text was given.", ""]
    return lines


def _status_text(m: Mapping[str, Any]) -> str:
    if m.get("diverged"):
        at = m.get("diverged_at_s")
        when = f"t = {format_number(at)} s" if at is not None else "an unknown time"
        message = m.get("failure_message") or "no message recorded"
        return f"diverged at {when}: {message}"
    status = m.get("status") or "unknown status"
    simulated = m.get("simulated_time_s")
    if simulated is not None:
        return f"{status} ({format_number(simulated)} s simulated)"
    return str(status)


def _status_section(names: Sequence[str], metrics: Mapping[str, Mapping[str, Any]]) -> list[str]:
    lines = ["## Runs", ""]
    for name in names:
        m = metrics.get(name, {})
        lines.append(f"- **{name}**: {_status_text(m)}")
    lines.append("")
    return lines


def _mm(value: float | None) -> float | None:
    return None if value is None else 1e3 * value


def _triple(values: Sequence[float | None] | None) -> str:
    """``x / y / phi`` in [mm, mm, mrad]."""
    values = list(values) if values is not None else [None, None, None]
    if all(v is None for v in values):
        return "n/a"
    return " / ".join(format_number(_mm(v)) for v in values)


#: Table columns after the status: (header, metric key, conversion: "xyphi" [m, m, rad] to
#: "x / y / phi" in [mm, mm, mrad], "mm" [m] to [mm], "" as is).
_COLUMNS: tuple[tuple[str, str, str], ...] = (
    ("RMS error, whole run, x / y / phi [mm / mm / mrad]", "rms_error_whole_per_axis", "xyphi"),
    ("max error, whole run, x / y / phi [mm / mm / mrad]", "max_error_per_axis", "xyphi"),
    ("RMS error, last half, x / y / phi [mm / mm / mrad]", "rms_error_last_half_per_axis", "xyphi"),
    ("max error, last half, x / y / phi [mm / mm / mrad]", "max_error_last_half_per_axis", "xyphi"),
    ("RMS xy error, last half [mm]", "rms_position_error_last_half_m", "mm"),
    ("peak voltage, t >= 1 s [V]", "peak_voltage_after_1s_V", ""),
    ("RMS voltage, t >= 1 s [V]", "rms_voltage_V", ""),
    ("RMS internal-force error [N]", "rms_internal_force_error_N", ""),
    ("RMS internal-force error, t >= 1 s [N]", "rms_internal_force_error_after_1s_N", ""),
    ("max internal-force error, t >= 1 s [N]", "max_internal_force_error_after_1s_N", ""),
    ("observer velocity error RMS, first s [m/s]", "observer_velocity_error_rms_first_s", ""),
    ("observer velocity error RMS, last half [m/s]", "observer_velocity_error_rms_last_half", ""),
    ("final weight norm", "final_weight_norm", ""),
    ("wall time [s]", "wall_time_s", ""),
)


#: The table of a spatial study: the per-axis lists have six entries [m, m, m, rad, rad, rad]
#: ("xyphi" writes them in [mm] and [mrad]), "deg" converts [rad] to [deg], "pct" a fraction
#: to [%], "bool" writes yes / no.
_SPATIAL_COLUMNS: tuple[tuple[str, str, str], ...] = (
    ("RMS error, whole run, x / y / z / r_x / r_y / r_z [mm, mrad]", "rms_error_whole_per_axis",
     "xyphi"),
    ("RMS error, last half, x / y / z / r_x / r_y / r_z [mm, mrad]",
     "rms_error_last_half_per_axis", "xyphi"),
    ("max error, last half, x / y / z / r_x / r_y / r_z [mm, mrad]",
     "max_error_last_half_per_axis", "xyphi"),
    ("RMS position error, last half [mm]", "rms_position_error_last_half_m", "mm"),
    ("RMS position error / path extent, last half [%]",
     "rms_position_error_last_half_per_path_extent", "pct"),
    ("RMS rotation error, last half [deg]", "rms_rotation_error_last_half_rad", "deg"),
    ("max rotation error, last half [deg]", "max_rotation_error_last_half_rad", "deg"),
    ("peak voltage, t >= 1 s [V]", "peak_voltage_after_1s_V", ""),
    ("RMS voltage, t >= 1 s [V]", "rms_voltage_V", ""),
    ("RMS internal-force error [N]", "rms_internal_force_error_N", ""),
    ("RMS internal-force error, t >= 1 s [N]", "rms_internal_force_error_after_1s_N", ""),
    ("RMS internal-moment error [N m]", "rms_internal_moment_error_Nm", ""),
    ("RMS internal-moment error, t >= 1 s [N m]", "rms_internal_moment_error_after_1s_Nm", ""),
    ("joints within limits", "joints_within_limits", "bool"),
    ("smallest joint-limit margin [rad]", "joint_limit_margin_rad", ""),
    ("wall time [s]", "wall_time_s", ""),
)  # fmt: skip


def _column_text(m: Mapping[str, Any], key: str, conversion: str) -> str:
    value = m.get(key)
    if conversion == "xyphi":
        return _triple(value)
    if conversion == "mm":
        return format_number(_mm(value))
    if conversion == "deg":
        return format_number(None if value is None else math.degrees(value))
    if conversion == "pct":
        return format_number(None if value is None else 100.0 * value)
    if conversion == "bool":
        return "n/a" if value is None else ("yes" if value else "no")
    return format_number(value)


def _is_spatial(metrics: Mapping[str, Mapping[str, Any]]) -> bool:
    """Whether the study's runs are spatial (their metrics have the rotation-error keys)."""
    return any("rms_rotation_error_last_half_rad" in m for m in metrics.values())


def _status_cell(m: Mapping[str, Any]) -> str:
    if m.get("diverged"):
        return f"diverged at {format_number(m.get('diverged_at_s'))} s"
    return str(m.get("status") or "n/a")


def _cell(text: str) -> str:
    return text.replace("|", "\\|").replace("\n", " ")


def _table_section(names: Sequence[str], metrics: Mapping[str, Mapping[str, Any]]) -> list[str]:
    spatial = _is_spatial(metrics)
    columns = _SPATIAL_COLUMNS if spatial else _COLUMNS
    header = ["controller", "status"] + [title for title, _, _ in columns]
    lines = [
        "## Comparison",
        "",
        "| " + " | ".join(header) + " |",
        "|" + "|".join(["---", "---"] + ["---:"] * len(columns)) + "|",
    ]
    for name in names:
        m = metrics.get(name, {})
        cells = [_cell(name), _cell(_status_cell(m))]
        cells += [_cell(_column_text(m, key, conversion)) for _, key, conversion in columns]
        lines.append("| " + " | ".join(cells) + " |")
    lines.append("")
    if spatial:
        lines.append(
            "Last half: t >= t_final / 2. Errors are e = [p - p_d; log3(R R_d^T)] (world axes); "
            "the position error is the norm of its three position components, the rotation "
            "error the angle |log3(R_d^T R)|; per-axis errors are absolute values. The path "
            "extent is the largest edge of the desired positions' bounding box. Voltages are "
            "the applied ones over every motor. The internal force and moment are the force "
            "and moment parts of arm 1's share of F_I - F_Id (an internal wrench has f_2 = "
            "-f_1), RMS over time of their norms. n/a: not applicable or no sample in the window."
        )
    else:
        lines.append(
            "Last half: t >= t_final / 2. The xy error is the Euclidean norm of the position "
            "error; per-axis errors are absolute values (phi wrapped). Voltages are the applied "
            "ones over all six motors. The internal-force error is the RMS of F_I - F_Id over "
            "all six components (N and N m). The observer velocity error is the RMS of the norm "
            "of e_hat_dot - e_dot; first s: 0 <= t <= 1 s. n/a: not applicable or no sample in "
            "the window."
        )
    if any(metrics.get(n, {}).get("diverged") for n in names):
        lines.append("")
        lines.append(
            "A diverged run is measured over the samples recorded before its failure only."
        )
    lines.append("")
    return lines


def _comparison_section(
    title: str,
    reference: str,
    compared: str,
    explanation: str,
    metrics: Mapping[str, Mapping[str, Any]],
) -> list[str]:
    lines = [f"## {title}", "", explanation, ""]
    missing = [n for n in (reference, compared) if n not in metrics]
    if missing:
        lines += [f"Not available: the study has no `{'` or `'.join(missing)}` run.", ""]
        return lines
    ref, cmp_ = metrics[reference], metrics[compared]
    error = "position" if _is_spatial(metrics) else "xy"  # the norm of p - p_d, or of (x, y)
    for name, m in ((reference, ref), (compared, cmp_)):
        value = m.get("rms_position_error_last_half_m")
        suffix = " (diverged)" if m.get("diverged") else ""
        text = (
            "n/a (no sample in the last half)"
            if value is None
            else f"{format_number(_mm(value))} mm"
        )
        lines.append(f"- `{name}`{suffix}: RMS {error} tracking error over the last half {text}")
    lines.append("")
    diverged = [n for n, m in ((reference, ref), (compared, cmp_)) if m.get("diverged")]
    value = ratio(
        cmp_.get("rms_position_error_last_half_m"), ref.get("rms_position_error_last_half_m")
    )
    if diverged:
        runs = " and ".join(f"`{n}`" for n in diverged)
        lines.append(
            f"No ratio: {runs} diverged, so the last-half errors do not compare like with like."
        )
    elif value is None:
        lines.append("No ratio: a last-half RMS error is missing or zero.")
    else:
        lines.append(
            f"Ratio of last-half RMS {error} errors `{compared}` / `{reference}` = "
            f"**{format_number(value)}** "
            + (
                f"(`{compared}` tracks better)"
                if value < 1.0
                else f"(`{reference}` tracks better)"
                if value > 1.0
                else "(equal)"
            )
            + "."
        )
    lines.append("")
    return lines


def _figures_section(folder: Path, figure_paths: Sequence[str | Path]) -> list[str]:
    lines = ["## Figures", ""]
    if not figure_paths:
        return [*lines, "No figures were written.", ""]
    by_stem: dict[str, list[Path]] = {}
    for path in figure_paths:
        path = Path(path)
        by_stem.setdefault(path.stem, []).append(path)
    missing: list[str] = []
    for stem, paths in by_stem.items():
        caption = FIGURE_CAPTIONS.get(stem, stem)
        existing = [p for p in paths if p.is_file()]
        missing += [_relative(p, folder) for p in paths if not p.is_file()]
        if not existing:
            continue
        inline = [p for p in existing if p.suffix.lower() in _INLINE_SUFFIXES]
        others = [p for p in existing if p not in inline[:1]]
        if inline:
            lines.append(f"![{caption}]({_relative(inline[0], folder)})")
        else:
            lines.append(f"**{caption}**")
        if others:
            links = ", ".join(
                f"[{p.suffix.lstrip('.').upper()}]({_relative(p, folder)})" for p in others
            )
            lines.append(f"Also as: {links}")
        lines.append("")
    if missing:
        lines += ["Missing figure files: " + ", ".join(f"`{m}`" for m in missing), ""]
    return lines


def _relative(path: Path, folder: Path) -> str:
    """``path`` relative to ``folder``, with forward slashes (Markdown links)."""
    try:
        rel = os.path.relpath(Path(path).resolve(), Path(folder).resolve())
    except ValueError:  # another drive on Windows
        rel = str(Path(path).resolve())
    return rel.replace(os.sep, "/")
