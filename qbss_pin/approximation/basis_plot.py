"""Figure of the q-BSS basis functions (7) and their derivatives (headless, to a file)."""

from __future__ import annotations

from collections.abc import Sequence
from pathlib import Path

import numpy as np

from qbss_pin.approximation.qbss import QBSSBasis
from qbss_pin.utils.atomic_io import atomic_path


def plot_basis(
    destination: str | Path,
    N: int = 10,
    p: int = 0,
    qs: Sequence[float] = (0.9, 1.0),
) -> Path:
    """Write a figure of ``xi_k(t)`` and ``d xi_k / dt`` on [0, 1] for several ``q``.

    Args:
        destination: Image path; the format follows the suffix (``.png``, ``.svg``, ``.pdf``).
        N: Degree parameter of the operator (``m = N + p`` terms minus one).
        p: Schurer parameter.
        qs: Values of ``q`` in (0, 1], one column of panels each.

    Returns:
        The path written.
    """
    from matplotlib.figure import Figure

    t = np.linspace(0.0, 1.0, 401)
    bases = [QBSSBasis(N=N, p=p, q=q) for q in qs]  # validates before any figure exists
    fig = Figure(figsize=(5.0 * len(qs), 6.5))
    axes = fig.subplots(2, len(qs), sharex=True, squeeze=False)
    try:
        _draw(fig, axes, bases, t, N, p)
        destination = Path(destination)
        with atomic_path(destination) as tmp:
            fig.savefig(tmp, dpi=120)
    finally:
        fig.clear()
    return destination


def _draw(fig, axes, bases: list[QBSSBasis], t: np.ndarray, N: int, p: int) -> None:
    """Draw the basis panels (one column per basis)."""
    import matplotlib

    for col, basis in enumerate(bases):
        q = basis.params.q
        values, derivatives = basis.values_and_derivatives(t)
        colours = matplotlib.colormaps["viridis"](np.linspace(0.0, 1.0, basis.n_terms))
        for k in range(basis.n_terms):
            axes[0, col].plot(t, values[:, k], color=colours[k], lw=1.4, label=f"k={k}")
            axes[1, col].plot(t, derivatives[:, k], color=colours[k], lw=1.4)
        axes[0, col].plot(t, values.sum(axis=1), "k--", lw=1.0, label="sum")
        axes[0, col].set_title(f"q-BSS basis (7), N={N}, p={p}, q={q:g}")
        axes[0, col].set_ylabel(r"$\xi_k(t)$ [-]")
        axes[1, col].set_ylabel(r"$d\xi_k/dt$ [-]")
        axes[1, col].set_xlabel("basis input t [-]")
        for ax in axes[:, col]:
            ax.grid(True, alpha=0.3)
    handles, labels = axes[0, 0].get_legend_handles_labels()
    fig.legend(handles, labels, loc="lower center", ncol=min(len(labels), 12), fontsize=8)
    fig.tight_layout(rect=(0.0, 0.05, 1.0, 1.0))
