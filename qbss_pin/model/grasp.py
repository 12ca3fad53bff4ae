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
    axes = list(task_axes)
    blocks = [grasp_jacobian_block(rho)[np.ix_(axes, axes)] for rho in np.asarray(rhos)]
    return np.vstack(blocks)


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
    axes = list(task_axes)
    w = np.asarray(angular_velocity, dtype=float)
    blocks = []
    for rho in np.asarray(rhos):
        block = np.zeros((6, 6))
        block[:3, 3:] = -skew(np.cross(w, rho))
        blocks.append(block[np.ix_(axes, axes)])
    return np.vstack(blocks)
