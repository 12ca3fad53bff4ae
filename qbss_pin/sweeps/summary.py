"""Summary of a sweep's table: success rates, metric distributions, metric vs parameter.

``write_summary(out)`` (``qbss-pin sweep-summary OUT``; also written by ``qbss-pin sweep``
when the last run is recorded) reads ``OUT/results.csv`` and ``OUT/sweep.json`` and writes,
in ``OUT/summary/``:

- ``success.csv`` and ``success.md``: per controller, overall and per level of each
  parameter (each grid value; quartile bins of a random numeric parameter; each value of a
  random choice), the number of runs, how many stayed stable (completed with a finite
  tracking metric), how many succeeded (stable and last-half RMS position error within the
  sweep's ``tracking_bound``), the success rate and the median tracking error of the stable
  runs (with a ``rotation_bound`` in the sweep file, success also needs the last-half RMS
  rotation error within it);
- ``distributions.png``: a histogram of every recorded metric per controller (stable runs);
- ``metric_vs_<parameter>.png``: every metric against one parameter, per controller;
  diverged and failed runs are drawn as crosses on the top edge of each panel.
"""

from __future__ import annotations

import json
import math
import re
from collections.abc import Sequence
from pathlib import Path
from typing import Any

import numpy as np

from qbss_pin.sweeps.spec import SweepError
from qbss_pin.sweeps.table import csv_line, format_value, parse_float, read_rows
from qbss_pin.utils.arguments import checked_arguments
from qbss_pin.utils.atomic_io import atomic_path, write_text_atomic

#: Quantile bins of a random numeric parameter in the success table.
N_BINS = 4


def load_table(out: str | Path) -> tuple[dict[str, Any], list[dict[str, str]]]:
    """The manifest and the rows of a sweep folder.

    Raises:
        SweepError: ``out`` is not a sweep folder (no readable ``sweep.json``/``results.csv``).
    """
    out = Path(out)
    try:
        manifest = json.loads((out / "sweep.json").read_text(encoding="utf-8"))
        rows = read_rows(out / "results.csv", manifest["columns"])
    except (OSError, ValueError, KeyError) as exc:
        raise SweepError(
            f"{out} is not a sweep folder (needs sweep.json and results.csv from "
            f"'qbss-pin sweep'): {exc}"
        ) from exc
    return manifest, rows


def _levels(manifest: dict[str, Any], rows: Sequence[dict[str, str]], name: str) -> list[Any]:
    """Groups of one parameter: ``(label, predicate)`` pairs."""
    texts = [r[name] for r in rows]
    numbers = [parse_float(t) for t in texts]
    distinct = list(dict.fromkeys(texts))
    is_grid = name in manifest.get("grid_parameters", [])
    if is_grid or len(distinct) <= N_BINS or any(n is None for n in numbers):
        order = sorted(distinct, key=lambda t: (parse_float(t) is None, parse_float(t) or 0, t))
        return [(t, lambda r, t=t: r[name] == t) for t in order]
    edges = np.quantile(np.array(numbers, dtype=float), np.linspace(0, 1, N_BINS + 1))
    groups = []
    for k in range(N_BINS):
        low, high = float(edges[k]), float(edges[k + 1])
        last = k == N_BINS - 1

        def inside(r: dict[str, str], low: float = low, high: float = high, last: bool = last):
            x = float(r[name])
            return low <= x <= high if last else low <= x < high

        groups.append((f"[{low:.4g}, {high:.4g}{']' if last else ')'}", inside))
    return groups


def success_table(manifest: dict[str, Any], rows: Sequence[dict[str, str]]) -> list[dict[str, Any]]:
    """Success-rate rows: per controller, overall then per level of each parameter."""
    metric = manifest["tracking_metric"]
    table = []
    for controller in manifest["controllers"]:
        mine = [r for r in rows if r["controller"] == controller]
        groups: list[tuple[str, str, Sequence[dict[str, str]]]] = [("all", "all", mine)]
        for name in manifest["parameters"]:
            for label, member in _levels(manifest, mine, name):
                groups.append((name, label, [r for r in mine if member(r)]))
        for parameter, level, members in groups:
            stable = [r for r in members if r["stable"] == "true"]
            errors = [parse_float(r[metric]) for r in stable]
            finite = [e for e in errors if e is not None]
            n = len(members)
            successes = sum(r["success"] == "true" for r in members)
            table.append(
                {
                    "controller": controller,
                    "parameter": parameter,
                    "level": level,
                    "runs": n,
                    "stable": len(stable),
                    "successes": successes,
                    "success_rate": successes / n if n else None,
                    f"median_{metric}": float(np.median(finite)) if finite else None,
                }
            )
    return table


def _markdown(manifest: dict[str, Any], table: Sequence[dict[str, Any]]) -> str:
    metric = manifest["tracking_metric"]
    counts = manifest.get("counts", {})
    lines = [
        f"# Sweep {manifest['name']}: success rates",
        "",
        f"{manifest.get('recorded', '?')} of {manifest['n_runs']} runs recorded "
        f"({', '.join(f'{k} {v}' for k, v in counts.items())}). Success: the run completed "
        f"(stable) and `{metric}` <= {manifest['tracking_bound_m']:g} m"
        + (
            f" and `{manifest['rotation_metric']}` <= {manifest['rotation_bound_rad']:g} rad "
            f"({math.degrees(manifest['rotation_bound_rad']):.3g} deg)."
            if manifest.get("rotation_bound_rad") is not None
            else "."
        ),
        "",
        f"| controller | parameter | level | runs | stable | successes | success rate | "
        f"median {metric} [mm] |",
        "|---|---|---|---:|---:|---:|---:|---:|",
    ]
    for row in table:
        rate = row["success_rate"]
        median = row[f"median_{metric}"]
        lines.append(
            f"| {row['controller']} | {row['parameter']} | {row['level']} | {row['runs']} | "
            f"{row['stable']} | {row['successes']} | "
            f"{'-' if rate is None else f'{100 * rate:.0f} %'} | "
            f"{'-' if median is None else f'{1e3 * median:.3g}'} |"
        )
    return "\n".join(lines) + "\n"


def _csv(table: Sequence[dict[str, Any]]) -> str:
    if not table:
        return ""
    header = list(table[0])
    return csv_line(header) + "".join(csv_line([format_value(r[c]) for c in header]) for r in table)


def _safe(name: str) -> str:
    return re.sub(r"[^A-Za-z0-9_.-]+", "_", name)


def _log_if_wide(ax: Any, values: Sequence[float | None]) -> None:
    """Logarithmic y axis when the positive values span more than a factor of 20."""
    finite = [v for v in values if v is not None and v > 0]
    if finite and len(finite) == sum(v is not None for v in values):
        if max(finite) > 20 * min(finite):
            ax.set_yscale("log")


def _figures(manifest: dict[str, Any], rows: Sequence[dict[str, str]], folder: Path) -> list[Path]:
    from matplotlib.figure import Figure

    metrics, controllers = manifest["metrics"], manifest["controllers"]
    colours = {c: f"C{k}" for k, c in enumerate(controllers)}
    written = []

    n = len(metrics)
    cols = min(3, n)
    nrows = math.ceil(n / cols)
    fig = Figure(figsize=(4.2 * cols, 3.2 * nrows))
    axes = fig.subplots(nrows, cols, squeeze=False)
    for ax, metric in zip(axes.flat, metrics, strict=False):
        for c in controllers:
            values = [
                parse_float(r[metric])
                for r in rows
                if r["controller"] == c and r["stable"] == "true"
            ]
            values = [v for v in values if v is not None]
            if values:
                ax.hist(values, bins=min(30, max(5, len(values) // 3)), alpha=0.55,
                        color=colours[c], label=f"{c} ({len(values)})")  # fmt: skip
        ax.set_xlabel(metric)
        ax.set_ylabel("runs")
        ax.grid(alpha=0.3)
        if ax.has_data():
            ax.legend(fontsize=7)
    for ax in list(axes.flat)[n:]:
        ax.set_visible(False)
    fig.suptitle(f"sweep {manifest['name']}: metric distributions (stable runs)")
    fig.tight_layout()
    path = folder / "distributions.png"
    with atomic_path(path) as tmp:
        fig.savefig(tmp, dpi=110)
    fig.clear()
    written.append(path)

    for name in manifest["parameters"]:
        numbers = [parse_float(r[name]) for r in rows]
        categorical = any(x is None for x in numbers)
        categories = list(dict.fromkeys(r[name] for r in rows)) if categorical else []
        fig = Figure(figsize=(4.2 * cols, 3.4 * nrows))
        axes = fig.subplots(nrows, cols, squeeze=False)
        for ax in list(axes.flat)[n:]:
            ax.set_visible(False)
        for ax, metric in zip(axes.flat, metrics, strict=False):
            for k, c in enumerate(controllers):
                mine = [r for r in rows if r["controller"] == c]
                x = [
                    categories.index(r[name]) + 0.08 * (k - (len(controllers) - 1) / 2)
                    if categorical
                    else float(r[name])
                    for r in mine
                ]
                y = [parse_float(r[metric]) for r in mine]
                good = [(a, b) for a, b, r in zip(x, y, mine, strict=True)
                        if r["stable"] == "true" and b is not None]  # fmt: skip
                bad = [a for a, r in zip(x, mine, strict=True) if r["stable"] != "true"]
                if good:
                    ax.scatter(*zip(*good, strict=True), s=12, color=colours[c], label=c)
                if bad:
                    ax.scatter(bad, [1.0] * len(bad), s=30, marker="x", color=colours[c],
                               transform=ax.get_xaxis_transform(), clip_on=False,
                               label=f"{c} unstable/failed")  # fmt: skip
            if categorical:
                ax.set_xticks(range(len(categories)), categories, rotation=20, fontsize=7)
            if metric == manifest["tracking_metric"]:
                ax.axhline(manifest["tracking_bound_m"], color="k", ls="--", lw=0.8,
                           label="tracking bound")  # fmt: skip
            if metric == manifest.get("rotation_metric"):
                ax.axhline(manifest["rotation_bound_rad"], color="k", ls=":", lw=0.8,
                           label="rotation bound")  # fmt: skip
            _log_if_wide(ax, [parse_float(r[metric]) for r in rows])
            ax.set_xlabel(name)
            ax.set_ylabel(metric)
            ax.grid(alpha=0.3)
        if axes.flat[0].has_data():
            axes.flat[0].legend(fontsize=7)
        fig.suptitle(f"sweep {manifest['name']}: metrics vs {name}")
        fig.tight_layout()
        path = folder / f"metric_vs_{_safe(name)}.png"
        with atomic_path(path) as tmp:
            fig.savefig(tmp, dpi=110)
        fig.clear()
        written.append(path)
    return written


@checked_arguments
def write_summary(out: str | Path) -> list[Path]:
    """Write ``OUT/summary/`` (see the module docstring); return the files written.

    Args:
        out: The sweep's output folder.

    Returns:
        The files written (``success.csv``, ``success.md`` and, with rows, the figures).

    Raises:
        SweepError: ``out`` is not a sweep folder.

    Examples:
        >>> import pathlib, tempfile
        >>> import qbss_pin as qp
        >>> spec = qp.sweep_from_text('''
        ... scenario = "paper"
        ... controllers = ["observer"]
        ... tracking_bound = 0.1  # [m]
        ... [set]
        ... "simulation.horizon" = 0.05  # [s]
        ... [grid]
        ... "gains.k_v" = [10.0, 20.0]  # [1/s]
        ... ''')
        >>> out = pathlib.Path(tempfile.mkdtemp()) / "sweep"
        >>> _ = qp.run_sweep(spec, out, summary=False, progress=False)
        >>> [p.name for p in qp.write_summary(out)]
        ['success.csv', 'success.md', 'distributions.png', 'metric_vs_gains.k_v.png']
    """
    out = Path(out)
    manifest, rows = load_table(out)
    folder = out / "summary"
    table = success_table(manifest, rows)
    written = [
        write_text_atomic(folder / "success.csv", _csv(table)),
        write_text_atomic(folder / "success.md", _markdown(manifest, table)),
    ]
    if rows:
        written += _figures(manifest, rows, folder)
    return written


__all__ = ["load_table", "success_table", "write_summary"]
