"""Figures of a study (the paper's Figs. 1-7 and two more), headless, written atomically.

A study is a dictionary ``{controller_name: SimulationResult}``. :func:`plot_study` draws every
figure the study has data for and writes each one, in each requested format, to
``folder/<name>.<format>`` through :func:`~qbss_pin.utils.atomic_io.atomic_path` (an interrupted
write leaves no partial file and keeps an earlier figure intact).

Figures (file stem, what it shows, the paper's figure it regenerates):

- ``fig1_xy_path``: object path in the XY plane, desired and each controller (Fig. 1);
- ``fig2_voltages_arm1``, ``fig3_voltages_arm2``: motor voltages of each arm (Figs. 2, 3);
- ``fig4_internal_force_arm1``, ``fig5_internal_force_arm2``: internal force ``F_I`` of each
  arm against ``F_Id`` (Figs. 4, 5);
- ``fig6_velocity_estimation_error``: observer error ``e_hat_dot - e_dot`` (Fig. 6; only for
  runs with a ``"velocity_estimate"`` signal);
- ``fig7_uncertainty_estimate``: ``sigma_hat`` against the true ``sigma = xdd_o - u`` (Fig. 7;
  only for runs with ``xdd_o`` and the signals ``"u"``, ``"sigma_hat"``);
- ``tracking_error``: tracking-error norm (log scale) and per-axis errors (not in the paper);
- ``weights``: Frobenius norm of the adaptive weights (not in the paper).

A spatial study (object pose in SE(3), ``metadata["task_dimension"] == 6``) draws the figures
of :mod:`~qbss_pin.studies.spatial_figures` instead (``spatial_path_3d``,
``spatial_pose_errors``, ``spatial_internal_wrench_arm1``/``_arm2``, ``spatial_voltages``,
``spatial_currents``) and ``weights``; the planar figures it has no data for are skipped, as
the spatial figures are for a planar study (:data:`PLANAR_FIGURES`, :data:`SPATIAL_FIGURES`).

Each controller keeps its colour and line style across figures (:data:`CONTROLLER_STYLES`).
A diverged run is drawn up to its failure, its last sample marked with a cross and its
legend entry ending in "(diverged at t = ... s)"; when its values dwarf the completed runs',
the y-range follows the completed runs and the axis says that the diverged run is clipped.
"""

from __future__ import annotations

import functools
import io
import os
from collections.abc import Callable, Mapping, Sequence
from pathlib import Path
from typing import Any

import numpy as np
from numpy.typing import NDArray

from qbss_pin.errors import ParameterError
from qbss_pin.simulation.result import SimulationResult, named_results
from qbss_pin.studies.metrics import (
    desired_internal_force,
    signal_array,
    tracking_error,
    true_uncertainty,
    velocity_estimation_error,
)
from qbss_pin.utils.arguments import checked_arguments
from qbss_pin.utils.atomic_io import atomic_path

Array = NDArray[np.float64]

#: Image formats :func:`plot_study` writes (by file suffix).
FORMATS: tuple[str, ...] = ("png", "svg", "pdf")

#: Figure stems in drawing order, with the caption used in reports.
FIGURE_CAPTIONS: dict[str, str] = {
    "fig1_xy_path": "Fig. 1: object trajectory tracking in the XY plane",
    "fig2_voltages_arm1": "Fig. 2: motor voltages (control signals) of arm 1",
    "fig3_voltages_arm2": "Fig. 3: motor voltages (control signals) of arm 2",
    "fig4_internal_force_arm1": "Fig. 4: internal force of arm 1",
    "fig5_internal_force_arm2": "Fig. 5: internal force of arm 2",
    "fig6_velocity_estimation_error": "Fig. 6: velocity estimation error of the observer",
    "fig7_uncertainty_estimate": "Fig. 7: estimate of the lumped uncertainty sigma(t)",
    "tracking_error": "Tracking error (norm and per axis)",
    "weights": "Norm of the adaptive weights",
    # spatial studies (qbss_pin.studies.spatial_figures)
    "spatial_path_3d": "Object path in 3D (desired and each controller)",
    "spatial_pose_errors": "Pose error per axis: position [mm] and rotation [deg], world axes",
    "spatial_internal_wrench_arm1": "Internal wrench of arm 1: force [N] and moment [N m]",
    "spatial_internal_wrench_arm2": "Internal wrench of arm 2: force [N] and moment [N m]",
    "spatial_voltages": "Motor voltages of every joint (both arms)",
    "spatial_currents": "Motor currents of every joint (both arms)",
}

#: The stems a spatial study draws (when it has their data), in drawing order.
SPATIAL_FIGURES: tuple[str, ...] = tuple(
    s for s in FIGURE_CAPTIONS if s.startswith("spatial_") or s == "weights"
)
#: The stems a planar study draws (when it has their data), in drawing order.
PLANAR_FIGURES: tuple[str, ...] = tuple(s for s in FIGURE_CAPTIONS if not s.startswith("spatial_"))

#: Colour and line style of each known controller; others cycle through :data:`_EXTRA_STYLES`.
CONTROLLER_STYLES: dict[str, dict[str, str]] = {
    "full": {"color": "tab:blue", "linestyle": "-"},
    "observer": {"color": "tab:red", "linestyle": "--"},
    "full-filtered": {"color": "tab:green", "linestyle": "-."},
}
_EXTRA_STYLES: tuple[dict[str, str], ...] = (
    {"color": "tab:orange", "linestyle": ":"},
    {"color": "tab:purple", "linestyle": "-"},
    {"color": "tab:brown", "linestyle": "--"},
    {"color": "tab:pink", "linestyle": "-."},
    {"color": "tab:gray", "linestyle": ":"},
    {"color": "tab:olive", "linestyle": "-"},
    {"color": "tab:cyan", "linestyle": "--"},
)
_DESIRED_STYLE: dict[str, Any] = {"color": "black", "linestyle": ":", "linewidth": 1.6}
#: A diverged run is clipped when its range exceeds the completed runs' by this factor.
_CLIP_FACTOR = 3.0
_DPI = 120

_POSE_AXES = ("x", "y", r"\phi")
_TWIST_UNITS = ("m/s", "m/s", "rad/s")
_ACCEL_UNITS = ("m/s$^2$", "m/s$^2$", "rad/s$^2$")
_WRENCH = (("f_x", "N"), ("f_y", "N"), ("m_z", "N m"))


def controller_style(name: str, names: Sequence[str] = ()) -> dict[str, str]:
    """Colour and line style of controller ``name`` (stable across figures of one study).

    Args:
        name: Controller name (the study key).
        names: All names of the study, in order; an unknown name gets the extra style at its
            index among the unknown ones, so two unknown controllers never share a style.
    """
    if name in CONTROLLER_STYLES:
        return dict(CONTROLLER_STYLES[name])
    unknown = [n for n in names if n not in CONTROLLER_STYLES]
    index = unknown.index(name) if name in unknown else 0
    return dict(_EXTRA_STYLES[index % len(_EXTRA_STYLES)])


@checked_arguments
def plot_study(
    results: Mapping[str, SimulationResult] | Sequence[SimulationResult] | SimulationResult,
    folder: str | Path,
    formats: Sequence[str] = ("png",),
    only: Sequence[str] | None = None,
) -> list[Path]:
    """Draw every figure of a study and write it in each format.

    Figures without data are skipped: ``fig6`` without a run with a velocity estimate,
    ``fig7`` without a run with ``xdd_o``, ``u`` and ``sigma_hat``, ``weights`` without a run
    with ``weight_norm``; runs without samples are left out of every figure. A planar study
    draws :data:`PLANAR_FIGURES`, a spatial one (object pose in SE(3))
    :data:`SPATIAL_FIGURES` (:mod:`~qbss_pin.studies.spatial_figures`).

    Args:
        results: The runs (completed or failed): one result, ``{name: SimulationResult}``
            (a study's) or a sequence of results (named by their controllers, made unique
            when repeated: ``observer``, ``observer-2``).
        folder: Output folder (created if missing).
        formats: Image formats, from :data:`FORMATS`.
        only: Figure stems to draw (keys of :data:`FIGURE_CAPTIONS`); all by default.

    Returns:
        The paths written, figure by figure (in :data:`FIGURE_CAPTIONS` order), format by
        format.

    Raises:
        ParameterError: An unknown format or figure name, or planar and spatial runs in
            one study.
        ResultTypeError: ``results`` is not in one of these forms (a ``TypeError``).

    Examples:
        >>> import tempfile
        >>> import qbss_pin as qp
        >>> results = {"observer": qp.simulate_scenario("paper", "observer", horizon=0.05)}
        >>> folder = tempfile.mkdtemp()
        >>> paths = qp.plot_study(results, folder, formats=["png", "svg"], only=["fig1_xy_path"])
        >>> [p.name for p in paths]
        ['fig1_xy_path.png', 'fig1_xy_path.svg']
    """
    formats = tuple(str(f).lower().lstrip(".") for f in formats)
    bad = [f for f in formats if f not in FORMATS]
    if bad or not formats:
        raise ParameterError(
            f"unknown figure format(s) {bad or list(formats)}; valid: {', '.join(FORMATS)}"
        )
    wanted = list(FIGURE_CAPTIONS) if only is None else list(only)
    unknown = [stem for stem in wanted if stem not in FIGURE_CAPTIONS]
    if unknown:
        raise ParameterError(f"unknown figure(s) {unknown}; valid: {', '.join(FIGURE_CAPTIONS)}")
    results = named_results(results)
    folder = Path(folder)
    runs = {name: r for name, r in results.items() if len(r.t) > 0}
    names = list(results)
    drawers: dict[str, Callable[[Mapping[str, SimulationResult], Sequence[str]], Any]] = {
        "fig1_xy_path": _fig_xy_path,
        "fig2_voltages_arm1": lambda r, n: _fig_arm_voltages(r, n, arm=1),
        "fig3_voltages_arm2": lambda r, n: _fig_arm_voltages(r, n, arm=2),
        "fig4_internal_force_arm1": lambda r, n: _fig_internal_force(r, n, arm=1),
        "fig5_internal_force_arm2": lambda r, n: _fig_internal_force(r, n, arm=2),
        "fig6_velocity_estimation_error": _fig_velocity_estimation_error,
        "fig7_uncertainty_estimate": _fig_uncertainty_estimate,
        "tracking_error": _fig_tracking_error,
        "weights": _fig_weights,
    }
    written: list[Path] = []
    if not runs:
        return written
    from qbss_pin.studies import spatial_figures

    spatial = {name: spatial_figures.is_spatial(r) for name, r in runs.items()}
    if any(spatial.values()):
        if not all(spatial.values()):
            kinds = ", ".join(f"{n} ({'spatial' if s else 'planar'})" for n, s in spatial.items())
            raise ParameterError(
                f"one study's runs must all be planar or all spatial; got {kinds}: "
                "plot them separately"
            )
        spatial_drawers = {**spatial_figures.drawers(), "weights": _fig_weights}
        drawers = {stem: spatial_drawers[stem] for stem in SPATIAL_FIGURES}
    for stem, draw in drawers.items():
        if stem not in wanted:
            continue
        fig = draw(runs, names)  # no pyplot: nothing else holds the figure once it is saved
        if fig is None:
            continue
        for fmt in formats:
            written.append(_save(fig, folder / f"{stem}.{fmt}", fmt))
    return written


def warm_up(runs: int = 3) -> None:
    """Load what every figure needs, and prepare an empty figure of each layout, in memory.

    Matplotlib, its Agg backend and PNG writer, the fonts and the mathtext parser are loaded
    by drawing one small figure. Then one figure of each layout the study's figures use
    (:data:`_LAYOUTS`; Fig. 7 with 1 to ``runs`` columns) is made and drawn once, empty,
    into memory (:func:`preparation_steps`), which creates its axes, ticks and renderer; the
    three-row layout, which five figures use, has five copies. A process forked afterwards
    (a study's drawing children, see :mod:`qbss_pin.studies.outputs`) starts with them:
    each figure takes a prepared one (:func:`_subplots`) and is drawn in about three
    quarters of the time, to the same bytes. Calling it again prepares nothing twice.

    Args:
        runs: The most runs a study of this process will draw (Fig. 7 has a column each).
    """
    load_matplotlib()
    for step in preparation_steps(runs):
        step()


def load_matplotlib() -> None:
    """Import Matplotlib and draw one small figure: fonts, mathtext parser, PNG writer."""
    fig, axes = _new_subplots(1, 1, width=2.0, height=1.5)
    ax = axes[0, 0]
    ax.plot([0.0, 1.0], [1e-3, 1.0], label=r"$\hat\sigma$", **_DESIRED_STYLE)
    ax.set_yscale("log")  # log tick labels are mathtext
    ax.set_title(r"$F_{Id}$ warm-up")
    _finish_axes(ax, "time t [s]", r"$e_{x}$ [m/s$^2$]")
    fig.savefig(io.BytesIO(), format="png", dpi=_DPI)
    global _loaded
    _loaded = True


_loaded = False


def is_prepared(runs: int = 3) -> bool:
    """Whether this process has done all of :func:`warm_up` for studies of ``runs`` runs.

    Args:
        runs: The runs of the study to draw (Fig. 7 has a column each).
    """
    return _loaded and not preparation_steps(runs)


def preparation_steps(runs: int = 3) -> list[Callable[[], None]]:
    """One step per prepared figure still to make: an empty figure of a layout, drawn once.

    A figure of each layout first, in the order of their use, then a copy more of the
    three-row layout for each of the other figures that use it (Figs. 2-6): a drawing
    child draws several figures, and each takes a prepared figure of its own.

    Args:
        runs: The most runs a study will draw (Fig. 7 has a column each).
    """
    wanted = [_LAYOUTS["three_rows"], _LAYOUTS["four_rows"]]
    wanted += [(3, n, 6.0, 2.4) for n in range(runs, 0, -1)]
    wanted += [_LAYOUTS["xy_path"], _LAYOUTS["one_row"]]
    wanted += [_LAYOUTS["three_rows"]] * (_THREE_ROW_FIGURES - 1)
    steps, seen = [], dict.fromkeys(wanted, 0)
    for layout in wanted:
        seen[layout] += 1
        if len(_PREPARED.get(layout, ())) < seen[layout]:
            steps.append(functools.partial(_prepare, layout, seen[layout]))
    return steps


#: The figures drawn on the three-row layout: Figs. 2-6.
_THREE_ROW_FIGURES = 5
#: Major ticks made ahead on each axis of a prepared figure: a figure's axes need up to
#: about ten, and making a tick (two lines, a grid line, two labels) is most of an axis's
#: drawing time; an axis draws only the ticks its locator asks for.
_TICK_POOL = 12
#: Minor ticks made ahead, by layout and axes: the logarithmic y axis of the tracking
#: error's first row draws about 40 (eight per decade).
_MINOR_TICK_POOLS: dict[str, dict[tuple[int, int], int]] = {"four_rows": {(0, 0): 48}}


def _prepare(layout: tuple[int, int, float, float], copies: int = 1) -> None:
    kept = _PREPARED.setdefault(layout, [])
    while len(kept) < copies:
        fig, axes = _new_subplots(*layout)
        fig.savefig(io.BytesIO(), format="png", dpi=_DPI)  # axes, ticks, the Agg renderer
        for ax in axes.flat:
            ax.xaxis.get_major_ticks(_TICK_POOL)
            ax.yaxis.get_major_ticks(_TICK_POOL)
        minor = next((p for n, p in _MINOR_TICK_POOLS.items() if _LAYOUTS[n] == layout), {})
        for (row, col), count in minor.items():
            axes[row, col].yaxis.get_minor_ticks(count)
        kept.append((fig, axes))


# ---------------------------------------------------------------------- plumbing
#: Pillow's PNG options: zlib level 1 writes a figure in 60 % of the default level's time
#: (6), for a file about 13 % larger; the pixels are the same.
_PNG_OPTIONS: dict[str, Any] = {"compress_level": 1}


def _save(fig: Any, destination: Path, fmt: str) -> Path:
    options = {"pil_kwargs": dict(_PNG_OPTIONS)} if fmt == "png" else {}
    with atomic_path(destination) as tmp:
        fig.savefig(tmp, format=fmt, dpi=_DPI, **options)
    return destination


@functools.cache
def _agg_canvas_class() -> type:
    """The Agg canvas of these figures, whose renderers share their mathtext parses.

    A figure made without pyplot has a blank canvas, and each PNG it saves is drawn by a
    new Agg canvas and renderer; each renderer has its own mathtext parser, and Matplotlib
    caches a parsed label per parser (50 labels in all, fewer than one study draws), so
    every ``$F_{I,1}$ $f_x$ [N]`` was parsed again for every figure, 8 ms each, a sixth of a
    figure's time. These figures keep an Agg canvas of this class: its renderer is kept
    from one drawing to the next (a prepared figure's, too) and parses mathtext with
    :func:`_kept_parser`, whose parses last for the process and serve its forked children
    (with their own fonts). The pixels are the same (the same parser, once).
    """
    from matplotlib.backends.backend_agg import FigureCanvasAgg

    class StudyCanvas(FigureCanvasAgg):
        def get_renderer(self) -> Any:
            renderer = super().get_renderer()
            renderer.mathtext_parser = _kept_parser(renderer.mathtext_parser)
            return renderer

    return StudyCanvas


#: The kept mathtext parsers, by the settings of the parser each stands for.
_KEPT_PARSERS: dict[tuple[tuple[str, Any], ...], Any] = {}
#: The kept parses: ``(parser, label, dpi, font, ...) -> (pid, parse)``, the process whose
#: fonts the parse draws with first (see :func:`_in_this_process`).
_KEPT_PARSES: dict[tuple[Any, ...], tuple[int, Any]] = {}
#: At most this many kept parses (a study draws about 40 labels).
_KEPT_PARSE_LIMIT = 1024


def _kept_parser(parser: Any) -> Any:
    """A parser like ``parser`` (same settings) whose parsed labels are kept for the process.

    It caches by label, dpi, font and hinting, as Matplotlib's parser does (its private
    ``_parse_cached``), with room for :data:`_KEPT_PARSE_LIMIT` labels, and its parses
    serve the processes forked from this one too (:func:`_in_this_process`). Should a
    Matplotlib release change that method, ``parser`` itself is returned: the figures draw
    the same, a little slower.
    """
    settings = tuple(sorted(vars(parser).items()))
    kept = _KEPT_PARSERS.get(settings)
    if kept is None:
        kept_class = _kept_parser_class(type(parser))
        if kept_class is None:
            return parser
        kept = object.__new__(kept_class)
        vars(kept).update(vars(parser))
        _KEPT_PARSERS[settings] = kept
    return kept


def _kept_parse_count() -> int:
    """How many parsed labels this process keeps."""
    return len(_KEPT_PARSES)


@functools.cache
def _kept_parser_class(parser_class: type) -> type | None:
    parse = getattr(getattr(parser_class, "_parse_cached", None), "__wrapped__", None)
    if parse is None:
        return None

    class KeptMathTextParser(parser_class):  # type: ignore[misc, valid-type]
        def _parse_cached(self, *key: Any) -> Any:
            pid = os.getpid()
            entry = _KEPT_PARSES.get((self, *key))
            if entry is not None:
                made_in, kept = entry
                if made_in != pid:  # parsed before this process was forked
                    kept = _in_this_process(kept)
                if kept is not None:
                    _KEPT_PARSES[(self, *key)] = (pid, kept)
                    return kept
            result = parse(self, *key)
            if len(_KEPT_PARSES) < _KEPT_PARSE_LIMIT:
                _KEPT_PARSES[(self, *key)] = (pid, result)
            return result

    return KeptMathTextParser


def _in_this_process(parse: Any) -> Any | None:
    """A parse made in the process this one was forked from, drawing with this one's fonts.

    Agg's parses (Matplotlib's ``VectorParse``) list their glyphs as ``(font, size, char,
    glyph index, x, y)``; the fonts are FreeType faces that read their file on demand, and
    a face inherited through a fork shares its file offset with its copies in the other
    processes: two children drawing at once read each other's glyph data (``FT_Load_Glyph
    ... invalid outline``). Matplotlib opens its faces again in a forked child (it empties
    its font cache there); this gives the parse the child's face of each file, so that no
    inherited face is read. The glyph indices, sizes and positions stay: the pixels are
    those of the child's own parse. ``None`` for a parse of another shape (another
    Matplotlib): the child then parses the label itself.
    """
    from matplotlib.font_manager import get_font
    from matplotlib.ft2font import FT2Font

    glyphs = getattr(parse, "glyphs", None)
    if not hasattr(parse, "_replace") or not isinstance(glyphs, list):
        return None
    if not all(isinstance(glyph[0], FT2Font) for glyph in glyphs):
        return None
    if any(isinstance(value, FT2Font) for value in parse if value is not glyphs):
        return None
    return parse._replace(glyphs=[(get_font(g[0].fname), *g[1:]) for g in glyphs])


def _failure_time(result: SimulationResult) -> float | None:
    """Time of a failed run's failure [s] (the last sample if not recorded), else ``None``."""
    if result.metadata.get("status") != "failed":
        return None
    failure = result.failure or {}
    time_s = failure.get("time_s")
    return float(time_s) if time_s is not None else float(result.t[-1])


def _label(name: str, result: SimulationResult) -> str:
    time_s = _failure_time(result)
    return name if time_s is None else f"{name} (diverged at t = {time_s:.3g} s)"


def _finite(values: Array) -> Array:
    values = np.array(values, dtype=float)
    values[~np.isfinite(values)] = np.nan
    return values


def _plot_run(
    ax: Any,
    name: str,
    names: Sequence[str],
    result: SimulationResult,
    x: Array,
    y: Array,
    label: str | None = None,
    **kwargs: Any,
) -> None:
    """Plot one run's curve in its style; mark a diverged run's last sample with a cross.

    The legend entry is ``label``, by default the run's name (with its divergence time).
    """
    style = controller_style(name, names)
    style.update(kwargs)
    x, y = _finite(x), _finite(y)
    ax.plot(x, y, label=_label(name, result) if label is None else label, linewidth=1.3, **style)
    if _failure_time(result) is not None:
        finite = np.flatnonzero(np.isfinite(x) & np.isfinite(y))
        if finite.size:
            k = finite[-1]
            ax.plot(x[k], y[k], marker="x", markersize=9, mew=2, color=style["color"])


def _limit_to_completed(
    ax: Any, runs: Mapping[str, SimulationResult], values: Mapping[str, Array], log: bool = False
) -> None:
    """Keep the y-range on the completed runs when a diverged run would dwarf it."""
    done = [_finite(v) for n, v in values.items() if _failure_time(runs[n]) is None]
    failed = [_finite(v) for n, v in values.items() if _failure_time(runs[n]) is not None]
    done = [v[np.isfinite(v)] for v in done]
    failed = [v[np.isfinite(v)] for v in failed]
    done = [v for v in done if v.size]
    failed = [v for v in failed if v.size]
    if not done or not failed:
        return
    lo = min(float(v.min()) for v in done)
    hi = max(float(v.max()) for v in done)
    f_lo = min(float(v.min()) for v in failed)
    f_hi = max(float(v.max()) for v in failed)
    if log:
        lo, hi = max(lo, 1e-300), max(hi, 1e-300)
        if f_hi <= hi * _CLIP_FACTOR:
            return
        ax.set_ylim(lo / 2.0, hi * 2.0)
    else:
        span = max(hi - lo, 1e-12 * max(abs(hi), abs(lo), 1.0))
        if f_hi <= hi + _CLIP_FACTOR * span and f_lo >= lo - _CLIP_FACTOR * span:
            return
        ax.set_ylim(lo - 0.1 * span, hi + 0.1 * span)
    ax.text(
        0.01,
        0.98,
        "diverged run clipped",
        transform=ax.transAxes,
        va="top",
        fontsize=7,
        color="0.35",
    )


def _finish_axes(ax: Any, xlabel: str | None, ylabel: str, legend: bool = True) -> None:
    if xlabel:
        ax.set_xlabel(xlabel)
    ax.set_ylabel(ylabel)
    ax.grid(True, alpha=0.3)
    if legend and ax.get_legend_handles_labels()[0]:
        ax.legend(fontsize=7, loc="best")


#: Fixed figure margins [in]: left (tick labels and the y label), right, top (the title),
#: bottom (tick labels and the x label), and the gaps between rows and between columns.
_MARGINS = {"left": 1.05, "right": 0.2, "top": 0.4, "bottom": 0.55, "row_gap": 0.18, "col_gap": 1.1}


#: The figures' layouts ``(rows, cols, width, height)`` [-, -, in, in] (Fig. 7: 3 rows and
#: a column per run, 6 in wide each).
_LAYOUTS: dict[str, tuple[int, int, float, float]] = {
    "xy_path": (1, 1, 7.0, 6.0),  # Fig. 1
    "three_rows": (3, 1, 8.0, 2.4),  # Figs. 2-6
    "four_rows": (4, 1, 8.0, 2.4),  # tracking error
    "one_row": (1, 1, 8.0, 3.6),  # weights
}
#: Empty figures drawn once, by layout, each for one figure of that layout (see warm_up).
_PREPARED: dict[tuple[int, int, float, float], list[tuple[Any, Any]]] = {}


def _subplots(rows: int, cols: int = 1, width: float = 8.0, height: float = 2.4) -> Any:
    """A figure and its axes: a prepared one of this layout if one is left, else new.

    A prepared figure (:func:`warm_up`) is taken once: a forked child has its own copies.
    """
    prepared = _PREPARED.get((rows, cols, float(width), float(height)))
    return prepared.pop() if prepared else _new_subplots(rows, cols, width, height)


def _new_subplots(rows: int, cols: int = 1, width: float = 8.0, height: float = 2.4) -> Any:
    """A new figure and its axes, without pyplot (no global backend, no figure registry).

    Each axes is ``width`` x ``height`` inches with its margins; the axes sit at fixed
    margins (:data:`_MARGINS`, in inches) wide enough for the labels of these figures,
    instead of a tight layout: that measures every text once more before the drawing and
    cost a third of a figure's time. Rows share their time axis.
    """
    from matplotlib.figure import Figure

    fig_w, fig_h = width * cols, height * rows + 0.6
    m = _MARGINS
    fig = Figure(figsize=(fig_w, fig_h))
    _agg_canvas_class()(fig)  # kept: PNGs are drawn by its renderer (see _agg_canvas_class)
    axes_w = (fig_w - m["left"] - m["right"] - (cols - 1) * m["col_gap"]) / cols
    axes_h = (fig_h - m["top"] - m["bottom"] - (rows - 1) * m["row_gap"]) / rows
    fig.subplots_adjust(
        left=m["left"] / fig_w,
        right=1.0 - m["right"] / fig_w,
        bottom=m["bottom"] / fig_h,
        top=1.0 - m["top"] / fig_h,
        wspace=m["col_gap"] / axes_w,
        hspace=m["row_gap"] / axes_h,
    )
    return fig, fig.subplots(rows, cols, sharex=True, squeeze=False)


def _desired_run(runs: Mapping[str, SimulationResult]) -> SimulationResult | None:
    """The run with the longest finite desired path (the reference all runs share)."""
    best, best_n = None, 0
    for result in runs.values():
        n = int(np.sum(np.all(np.isfinite(result.x_d[:, :2]), axis=1)))
        if n > best_n or (n == best_n and best is not None and result.t[-1] > best.t[-1]):
            best, best_n = result, n
    return best


# ---------------------------------------------------------------------- figures
def _fig_xy_path(runs: Mapping[str, SimulationResult], names: Sequence[str]) -> Any:
    fig, axes = _subplots(*_LAYOUTS["xy_path"])
    ax = axes[0, 0]
    reference = _desired_run(runs)
    if reference is not None:
        x_d = _finite(reference.x_d)
        ax.plot(x_d[:, 0], x_d[:, 1], label="desired (85)", **_DESIRED_STYLE)
        start = np.flatnonzero(np.all(np.isfinite(x_d[:, :2]), axis=1))
        if start.size:
            ax.plot(*x_d[start[0], :2], "k*", markersize=11, label="desired start")
    for name, result in runs.items():
        x_o = result.x_o
        _plot_run(ax, name, names, result, x_o[:, 0], x_o[:, 1])
        style = controller_style(name, names)
        ax.plot(x_o[0, 0], x_o[0, 1], "o", color=style["color"], markersize=6, mfc="none")
    ax.plot([], [], "o", color="0.3", mfc="none", label="start of each run")
    ax.set_aspect("equal", adjustable="datalim")
    ax.set_title("Fig. 1: object trajectory tracking in the XY plane")
    _finish_axes(ax, "x [m]", "y [m]")
    return fig


def _fig_arm_voltages(runs: Mapping[str, SimulationResult], names: Sequence[str], arm: int) -> Any:
    fig, axes = _subplots(*_LAYOUTS["three_rows"])
    for j in range(3):
        ax = axes[j, 0]
        column = 3 * (arm - 1) + j
        values = {}
        for name, result in runs.items():
            _plot_run(ax, name, names, result, result.t, result.voltages[:, column])
            values[name] = result.voltages[:, column]
        _limit_to_completed(ax, runs, values)
        _finish_axes(ax, "time t [s]" if j == 2 else None, f"$v_{{{arm},{j + 1}}}$ [V]", j == 0)
    number = 1 + arm
    axes[0, 0].set_title(f"Fig. {number}: motor voltages (control signals) of arm {arm}")
    return fig


def _fig_internal_force(
    runs: Mapping[str, SimulationResult], names: Sequence[str], arm: int
) -> Any:
    fig, axes = _subplots(*_LAYOUTS["three_rows"])
    t_end = max(float(r.t[-1]) for r in runs.values())
    t_start = min(float(r.t[0]) for r in runs.values())
    for k, (symbol, unit) in enumerate(_WRENCH):
        ax = axes[k, 0]
        column = 3 * (arm - 1) + k
        desired = {float(desired_internal_force(r)[column]) for r in runs.values()}
        for value in sorted(desired):
            ax.plot(
                [t_start, t_end],
                [value, value],
                label=r"desired $F_{Id}$" if len(desired) == 1 else f"desired {value:g}",
                **_DESIRED_STYLE,
            )
        values = {}
        for name, result in runs.items():
            _plot_run(ax, name, names, result, result.t, result.F_I[:, column])
            values[name] = result.F_I[:, column]
        _limit_to_completed(ax, runs, values)
        ylabel = f"$F_{{I,{arm}}}$ ${symbol}$ [{unit}]"
        _finish_axes(ax, "time t [s]" if k == 2 else None, ylabel, k == 0)
    number = 3 + arm
    axes[0, 0].set_title(f"Fig. {number}: internal force of arm {arm} (desired $F_{{Id}}$)")
    return fig


def _fig_velocity_estimation_error(
    runs: Mapping[str, SimulationResult], names: Sequence[str]
) -> Any:
    errors = {n: velocity_estimation_error(r) for n, r in runs.items()}
    errors = {n: e for n, e in errors.items() if e is not None}
    if not errors:
        return None
    fig, axes = _subplots(*_LAYOUTS["three_rows"])
    for k in range(3):
        ax = axes[k, 0]
        for name, error in errors.items():
            _plot_run(ax, name, names, runs[name], runs[name].t, error[:, k])
        _limit_to_completed(ax, runs, {n: e[:, k] for n, e in errors.items()})
        axis = _POSE_AXES[k]
        ylabel = rf"$\hat{{\dot e}}_{{{axis}}} - \dot e_{{{axis}}}$ [{_TWIST_UNITS[k]}]"
        _finish_axes(ax, "time t [s]" if k == 2 else None, ylabel, k == 0)
    axes[0, 0].set_title("Fig. 6: velocity estimation error of the observer-based controller")
    return fig


def _fig_uncertainty_estimate(runs: Mapping[str, SimulationResult], names: Sequence[str]) -> Any:
    pairs: dict[str, tuple[Array, Array]] = {}
    for name, result in runs.items():
        sigma = true_uncertainty(result)
        sigma_hat = signal_array(result, "sigma_hat")
        if sigma is None or sigma_hat is None or sigma_hat.shape != sigma.shape:
            continue
        pairs[name] = (sigma, sigma_hat)
    if not pairs:
        return None
    fig, axes = _subplots(3, len(pairs), width=6.0)
    for col, (name, (sigma, sigma_hat)) in enumerate(pairs.items()):
        result = runs[name]
        for k in range(3):
            ax = axes[k, col]
            ax.plot(
                result.t,
                _finite(sigma[:, k]),
                color="black",
                linewidth=0.9,
                alpha=0.6,
                label=r"true $\sigma = \ddot x_o - u$",
            )
            label = rf"$\hat\sigma$ ({_label(name, result)})"
            _plot_run(ax, name, names, result, result.t, sigma_hat[:, k], label=label)
            ylabel = rf"$\sigma_{{{_POSE_AXES[k]}}}$ [{_ACCEL_UNITS[k]}]"
            _finish_axes(ax, "time t [s]" if k == 2 else None, ylabel, k == 0)
        axes[0, col].set_title(f"Fig. 7: estimate of $\\sigma(t)$, {name}")
    return fig


def _fig_tracking_error(runs: Mapping[str, SimulationResult], names: Sequence[str]) -> Any:
    fig, axes = _subplots(*_LAYOUTS["four_rows"])
    errors = {n: tracking_error(r) for n, r in runs.items()}
    ax = axes[0, 0]
    norms = {}
    for name, result in runs.items():
        norm = np.hypot(errors[name][:, 0], errors[name][:, 1]) * 1e3
        norm = np.where(norm > 0.0, norm, np.nan)  # log scale: leave exact zeros out
        _plot_run(ax, name, names, result, result.t, norm)
        norms[name] = norm
    ax.set_yscale("log")
    _limit_to_completed(ax, runs, norms, log=True)
    _finish_axes(ax, None, r"$|(e_x, e_y)|$ [mm]")
    ax.set_title("Tracking error: xy norm (log scale) and per axis (supports Fig. 1)")
    scales = (1e3, 1e3, 1e3)
    units = ("mm", "mm", "mrad")
    for k in range(3):
        ax = axes[k + 1, 0]
        values = {}
        for name, result in runs.items():
            values[name] = errors[name][:, k] * scales[k]
            _plot_run(ax, name, names, result, result.t, values[name])
        _limit_to_completed(ax, runs, values)
        ylabel = f"$e_{{{_POSE_AXES[k]}}}$ [{units[k]}]"
        _finish_axes(ax, "time t [s]" if k == 2 else None, ylabel, legend=False)
    return fig


def _fig_weights(runs: Mapping[str, SimulationResult], names: Sequence[str]) -> Any:
    norms = {}
    for name, result in runs.items():
        value = signal_array(result, "weight_norm")
        if value is not None:
            norms[name] = value[:, 0]
    if not norms:
        return None
    fig, axes = _subplots(*_LAYOUTS["one_row"])
    ax = axes[0, 0]
    for name, norm in norms.items():
        _plot_run(ax, name, names, runs[name], runs[name].t, norm)
    _limit_to_completed(ax, runs, norms)
    ax.set_title(r"Adaptive weights: Frobenius norm $\|\hat W\|_F$ (not in the paper)")
    _finish_axes(ax, "time t [s]", r"$\|\hat W\|_F$ [m/s$^2$ | rad/s$^2$]")
    return fig
