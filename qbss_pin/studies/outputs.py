"""What a study writes besides its results, and writing it in parallel where that is safe.

A study's outputs are named (:data:`STUDY_OUTPUTS`) so that ``run_study(outputs=...)`` and
``qbss-pin run --outputs`` can leave some out while iterating on gains: the results, the
metrics, the figures, the report and the HTML playback. ``qbss-pin plot`` and ``qbss-pin
html`` make the figures and the HTML later from the saved results.

The figures (one task each) and the HTML file are drawn by forked children when this process
may fork (:func:`qbss_pin.utils.forking.fork_is_safe`), one per core, longest first; else
here, one after the other. A study forks a helper before it simulates
(:func:`start_drawing_helper`): it imports Matplotlib and Meshcat on an idle core while the
runs go on, and the drawing children are forked from it. The files are the same either way
(each task draws the same data into the same file).
"""

from __future__ import annotations

import functools
from collections.abc import Callable, Collection, Mapping, Sequence
from pathlib import Path
from typing import Any

from qbss_pin.simulation.result import SimulationResult
from qbss_pin.studies.scenario import ScenarioError
from qbss_pin.utils.forking import WarmHelper, fork_is_safe, run_forked

#: What a study can write: ``results`` (each run's ``result.npz`` and ``.json``), ``metrics``
#: (``metrics.json``), ``figures`` (``figures/*.png``), ``report`` (``report.md``) and
#: ``html`` (``run.html``). ``scenario.toml`` is always written.
STUDY_OUTPUTS = ("results", "metrics", "figures", "report", "html")


def check_outputs(outputs: Collection[str] | str) -> tuple[str, ...]:
    """``outputs`` as a tuple of known names, in :data:`STUDY_OUTPUTS` order.

    Args:
        outputs: Names from :data:`STUDY_OUTPUTS`, as a collection or one comma-separated
            string (``"results,metrics,report"``); ``"all"`` for every one, ``"none"`` for
            only ``scenario.toml``.

    Raises:
        ScenarioError: An unknown name (the message lists the valid ones).
    """
    if isinstance(outputs, str):
        text = outputs.strip()
        if text == "all":
            return STUDY_OUTPUTS
        names = [] if text in ("", "none") else [n.strip() for n in text.split(",")]
    else:
        names = list(outputs)
    unknown = [n for n in names if n not in STUDY_OUTPUTS]
    if unknown:
        raise ScenarioError(
            f"unknown study output(s) {unknown}; valid: {', '.join(STUDY_OUTPUTS)} (or all, none)"
        )
    return tuple(n for n in STUDY_OUTPUTS if n in names)


def start_drawing_helper(figures: bool, html: bool, runs: int = 3) -> WarmHelper | None:
    """A forked helper that imports the drawing libraries now, while the study simulates.

    The figures and ``run.html`` are drawn later by children of this helper, which start
    with Matplotlib and Meshcat loaded (about a second each that a child forked from here
    would spend importing them, after the simulations). ``None`` when there is nothing to
    draw or this process may not fork (:func:`qbss_pin.utils.forking.fork_is_safe`); the
    drawing then happens as without it.

    Args:
        figures: The study will draw figures (the helper also prepares an empty figure of
            each layout, :func:`qbss_pin.studies.figures.warm_up`).
        html: The study will write ``run.html``.
        runs: The study's runs (Fig. 7 has a column each).
    """
    if not (figures or html) or not fork_is_safe():
        return None
    from qbss_pin.studies.figures import is_prepared
    from qbss_pin.viewer.html import is_warm

    if (not figures or is_prepared(runs)) and (not html or is_warm()):
        return None  # this process is warm already (qbss-pin serve): draw in its children
    return WarmHelper(warm=functools.partial(_warm_up, figures, html, runs))


def _warm_up(figures: bool, html: bool, runs: int) -> list[Callable[[], None]]:
    """Load what the drawing tasks use (run in the helper, see :func:`start_drawing_helper`).

    Returns the optional steps: an empty figure of each layout, which the helper prepares
    while the runs go on (:func:`qbss_pin.studies.figures.preparation_steps`).
    """
    steps: list[Callable[[], None]] = []
    if figures:
        from qbss_pin.studies.figures import load_matplotlib, preparation_steps

        load_matplotlib()
        steps = preparation_steps(runs)
    if html:
        from qbss_pin.viewer.html import warm_up as warm_up_html

        warm_up_html()
    return steps


def save_task(result: SimulationResult, path: Path) -> Callable[[], list[Path]]:
    """A task of :func:`draw_figures_and_html` that saves ``result`` to ``path`` (``.npz``).

    A study that draws saves the runs it made in its own process this way: while the other
    drawing tasks run, instead of before them all (0.05 s for a 20 s run).
    """
    return functools.partial(_save, result, path)


def _save(result: SimulationResult, path: Path) -> list[Path]:
    result.save(path)
    return []  # no figure


def draw_figures_and_html(
    results: Mapping[str, SimulationResult],
    folder: Path,
    figures: bool,
    html: bool,
    helper: WarmHelper | None = None,
    first: Sequence[Callable[[], list[Path]]] = (),
) -> list[Path]:
    """Draw the study's figures into ``folder/figures`` and its playback into ``folder/run.html``.

    Args:
        results: The study's runs by name.
        folder: The study folder.
        figures: Draw the figures.
        html: Write ``run.html``.
        helper: Draw in the children of this helper (:func:`start_drawing_helper`), which
            receives ``results`` pickled; else in children forked from here, or here.
        first: Tasks of the same batch, handed out before the drawing (such as
            :func:`save_task`); picklable, like the drawing tasks, when there is a helper.
            They run even when nothing is drawn.

    Returns:
        The figure files written, in :data:`~qbss_pin.studies.figures.FIGURE_CAPTIONS` order.
    """
    if not (figures or html or first):
        return []
    from qbss_pin.studies.figures import FIGURE_CAPTIONS, plot_study

    results = dict(results)
    tasks: list[Callable[[], Any]] = list(first)
    drawing: list[tuple[str, Callable[[], Any]]] = []
    if html:  # the longest task first
        drawing.append(("run.html", functools.partial(_write_html, results, folder / "run.html")))
    if figures:
        for stem in FIGURE_CAPTIONS:
            task = functools.partial(plot_study, results, folder / "figures", only=[stem])
            drawing.append((f"figure {stem}", task))
    if _any_spatial(results):  # the drawing may not know spatial runs yet: skip, not crash
        drawing = [(what, functools.partial(_or_skipped, what, task)) for what, task in drawing]
    tasks += [task for _, task in drawing]
    written = helper.run(tasks) if helper is not None else run_forked(tasks)
    paths = [path for paths in written for path in paths]
    order = {stem: k for k, stem in enumerate(FIGURE_CAPTIONS)}
    return sorted(paths, key=lambda p: order.get(p.stem, len(order)))


def _any_spatial(results: Mapping[str, SimulationResult]) -> bool:
    """Whether a run of ``results`` is spatial (six task axes, poses ``[p, quaternion]``)."""
    from qbss_pin.studies.metrics import is_spatial_result

    return any(is_spatial_result(r) for r in results.values())


def _or_skipped(what: str, task: Callable[[], list[Path]]) -> list[Path]:
    """Run a drawing task of a spatial study; if it fails, say so and skip it.

    The figures and ``run.html`` are drawn by the planar study's entry points
    (:func:`~qbss_pin.studies.figures.plot_study`, :func:`~qbss_pin.viewer.html.write_html`);
    one that cannot draw a spatial run yet is left out with a printed note, so that the
    study's results, metrics and report are still written.
    """
    try:
        return task()
    except Exception as exc:  # any failure of the drawing is reported and skipped
        print(
            f"note: {what} skipped for this spatial study: the drawing does not take spatial "
            f"runs yet ({type(exc).__name__}: {exc})",
            flush=True,
        )
        return []


def _write_html(results: Mapping[str, SimulationResult], path: Path) -> list[Path]:
    """Meshcat playback of every run, offline (a drawing task: returns no figure)."""
    from qbss_pin.viewer.html import write_html

    write_html(results, path)
    return []
