"""Planar (SE(2)) helpers shared by the arm and cell modules.

A planar pose is ``(x, y, phi)`` [m, m, rad], world-aligned; a planar Jacobian is rows
0, 1, 5 of a Pinocchio frame Jacobian in ``LOCAL_WORLD_ALIGNED`` (DESIGN section 2).
"""

from __future__ import annotations

import math

import numpy as np
from numpy.typing import NDArray

#: Rows of a 6D Pinocchio twist/Jacobian that form the planar twist (v_x, v_y, omega_z).
PLANAR_ROWS = np.array([0, 1, 5])


def wrap_angle(angle: float) -> float:
    """Return ``angle`` wrapped to ``(-pi, pi]`` [rad]."""
    wrapped = math.remainder(angle, 2.0 * math.pi)
    return math.pi if wrapped == -math.pi else wrapped


def rotation(phi: float) -> NDArray[np.float64]:
    """Return the 2x2 rotation matrix of angle ``phi`` [rad]."""
    c, s = math.cos(phi), math.sin(phi)
    return np.array([[c, -s], [s, c]])


def compose(
    a: tuple[float, float, float], b: tuple[float, float, float]
) -> tuple[float, float, float]:
    """Compose two planar poses ``a * b`` (``b`` expressed in the frame of ``a``)."""
    ca, sa = math.cos(a[2]), math.sin(a[2])
    return (a[0] + ca * b[0] - sa * b[1], a[1] + sa * b[0] + ca * b[1], a[2] + b[2])


def inverse(a: tuple[float, float, float]) -> tuple[float, float, float]:
    """Return the inverse of the planar pose ``a``."""
    ca, sa = math.cos(a[2]), math.sin(a[2])
    return (-(ca * a[0] + sa * a[1]), sa * a[0] - ca * a[1], -a[2])


def pose_of_se3(
    rotation_matrix: NDArray[np.float64], translation: NDArray[np.float64]
) -> tuple[float, float, float]:
    """Return the planar pose ``(x, y, phi)`` of a placement whose rotation is about z."""
    return (
        float(translation[0]),
        float(translation[1]),
        math.atan2(rotation_matrix[1, 0], rotation_matrix[0, 0]),
    )
