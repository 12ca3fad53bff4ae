"""Rigid two-arm grasps in SE(3): the grasp matrix, its pseudo-inverse and the internal wrenches.

Grasp ``i`` is the end-effector frame of arm ``i`` welded to the object at the fixed offset
``o_M_gi`` (a ``pin.SE3`` in the object frame); ``rho_i = R r_i`` is the grasp point relative
to the object origin in world axes (``r_i`` the offset's translation). Twists and wrenches are
world-aligned (Pinocchio's ``LOCAL_WORLD_ALIGNED``): an end-effector twist ``[v_ei; w_ei]`` is
taken at its grasp point, a grasp wrench ``F_i = [f_i; m_i]`` is the wrench end effector ``i``
applies ON the object at its grasp point.

- Grasp Jacobian (the planar cell's ``J_o``): ``J_oi = [[I, -[rho_i]x], [0, I]]`` maps the
  object twist to end-effector twist ``i``; ``J_o = [J_o1; J_o2]`` (12x6).
- Grasp matrix ``G = J_o^T`` (6x12): the object wrench at its origin is
  ``G F = sum_i (f_i, m_i + rho_i x f_i)``.
- ``Jdot_oi V = (w x (w x rho_i), 0)``: the centripetal acceleration of the grasp points.
- External / internal decomposition: Moore-Penrose, ``F = G^+ G F + (I_12 - G^+ G) F`` with
  ``G^+ = G^T (G G^T)^-1`` (12x6); ``F_I = (I_12 - G^+ G) F`` lies in the 6-dimensional null
  space of ``G`` (docs/spatial-cells-design.md says why this one and not the virtual linkage).

With ``task_axes`` (a subset of the six world-aligned axes) every map is restricted to those
axes: the planar cell in a vertical plane is the case ``(0, 2, 4)`` (v_x, v_z, w_y).
"""

from __future__ import annotations

import numpy as np
from numpy.typing import ArrayLike, NDArray

from qbss_pin.errors import ParameterError
from qbss_pin.model.spatial_object import skew

Array = NDArray[np.float64]

#: All six world-aligned twist axes (v_x, v_y, v_z, w_x, w_y, w_z).
ALL_AXES = (0, 1, 2, 3, 4, 5)


def grasp_jacobian_block(rho: ArrayLike) -> Array:
    """``J_oi = [[I, -[rho]x], [0, I]]`` (6x6): object twist -> twist of the grasp point ``rho``.

    Args:
        rho: Grasp point relative to the object origin, world axes (3,) [m].
    """
    out = np.eye(6)
    out[:3, 3:] = -skew(rho)
    return out


def grasp_jacobian(rhos: ArrayLike, task_axes: tuple[int, ...] = ALL_AXES) -> Array:
    """``J_o`` (2k x k) on ``k = len(task_axes)`` axes: the object twist to both grasp twists.

    Args:
        rhos: The two grasp points relative to the object origin, world axes (2, 3) [m].
        task_axes: World-aligned axes kept (indices into ``(v_x, v_y, v_z, w_x, w_y, w_z)``).
    """
    rhos = np.asarray(rhos, dtype=float)
    rows: list[list[float]] = []
    for a0, a1, a2 in rhos.tolist():  # grasp_jacobian_block of each grasp point, stacked
        rows += (  # [[I, -[rho]x], [0, I]]: -skew(rho)'s entries (their -0.0 too)
            [1.0, 0.0, 0.0, -0.0, a2, -a1],
            [0.0, 1.0, 0.0, -a2, -0.0, a0],
            [0.0, 0.0, 1.0, a1, -a0, -0.0],
            [0.0, 0.0, 0.0, 1.0, 0.0, 0.0],
            [0.0, 0.0, 0.0, 0.0, 1.0, 0.0],
            [0.0, 0.0, 0.0, 0.0, 0.0, 1.0],
        )
    if len(rows) != 12:
        raise ParameterError(f"rhos must be two grasp points (2, 3) [m], got shape {rhos.shape}")
    out = np.array(rows)
    return out if tuple(task_axes) == ALL_AXES else _restricted(out, task_axes)


def grasp_matrix(rhos: ArrayLike, task_axes: tuple[int, ...] = ALL_AXES) -> Array:
    """``G = J_o^T`` (k x 2k): the two grasp wrenches to the object wrench at its origin."""
    return grasp_jacobian(rhos, task_axes).T


def grasp_matrix_pinv(G: ArrayLike) -> Array:
    """Moore-Penrose ``G^+ = G^T (G G^T)^-1`` (2k x k), the load-sharing map of (17)."""
    G = np.asarray(G, dtype=float)
    return G.T @ np.linalg.inv(G @ G.T)


def internal_wrench_projector(G: ArrayLike) -> Array:
    """``I - G^+ G`` (2k x 2k): the orthogonal projector onto the internal wrenches (null(G))."""
    G = np.asarray(G, dtype=float)
    return np.eye(G.shape[1]) - G.T @ np.linalg.solve(G @ G.T, G)


def grasp_jacobian_dot(
    rhos: ArrayLike, angular_velocity: ArrayLike, task_axes: tuple[int, ...] = ALL_AXES
) -> Array:
    """``Jdot_o`` (2k x k) for the object angular velocity ``w`` [rad/s], world axes.

    Block ``i`` is ``[[0, -[w x rho_i]x], [0, 0]]``, so ``Jdot_oi V = (w x (w x rho_i), 0)``.
    """
    w = np.asarray(angular_velocity, dtype=float)
    out = np.zeros((12, 6))
    for i, rho in enumerate(np.asarray(rhos, dtype=float)):
        a0, a1, a2 = cross3(w, rho).tolist()
        out[6 * i : 6 * i + 3, 3:] = ((-0.0, a2, -a1), (-a2, -0.0, a0), (a1, -a0, -0.0))
    return out if tuple(task_axes) == ALL_AXES else _restricted(out, task_axes)


def cross3(a: Array, b: Array) -> Array:
    """``a x b`` (3,) of two 3-vectors: ``numpy.cross``'s products and differences, in Python."""
    a0, a1, a2 = a.tolist()
    b0, b1, b2 = b.tolist()
    return np.array([a1 * b2 - a2 * b1, a2 * b0 - a0 * b2, a0 * b1 - a1 * b0])


_ROWS_AND_COLUMNS: dict[tuple[int, ...], tuple[Array, Array]] = {}


def _restricted(stacked: Array, task_axes: tuple[int, ...]) -> Array:
    """Rows ``axes`` of each 6-row block of ``stacked`` (12, 6) and columns ``axes``: (2k, k).

    What ``block[np.ix_(axes, axes)]`` of each block, stacked, gives; the index arrays are
    made once per set of axes.
    """
    key = tuple(task_axes)
    index = _ROWS_AND_COLUMNS.get(key)
    if index is None:
        axes = np.array(key, dtype=int)
        index = _ROWS_AND_COLUMNS[key] = (np.concatenate([axes, axes + 6])[:, None], axes)
    return stacked[index]
