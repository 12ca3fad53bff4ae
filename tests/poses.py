"""Shared by the dynamics tests: random object poses both arms reach, well conditioned."""

from __future__ import annotations

import numpy as np

from qbss_pin.errors import UnreachablePoseError


def reachable_poses(cell, n: int, seed: int) -> list[tuple[np.ndarray, np.ndarray]]:
    """``n`` object poses ``(x_o, q)`` in the box of the brief, reachable, cond(J) <= 1e3."""
    rng = np.random.default_rng(seed)
    out = []
    while len(out) < n:
        x = np.array([rng.uniform(-0.5, 0.5), rng.uniform(1.45, 1.85), rng.uniform(-0.3, 0.3)])
        try:
            q = cell.ik(x)
        except UnreachablePoseError:
            continue
        if cell.jacobian_condition_numbers(q).max() > 1e3:
            continue
        out.append((x, q))
    return out
