"""Joint limits during a run: which the arms have, and whether a recorded run left them.

The URDF's position, velocity and effort limits of the six joints go into every result's
metadata (``metadata["joint_limits"]``), so that the metrics can give the peak joint rate
and torque as fractions of the limits and the margin to the position limits
(:mod:`qbss_pin.studies.metrics`).

A joint that leaves its position limits during a run is reported, not stopped: a
:class:`JointLimitWarning` names the arm, the joint, the first recorded time, the value and
the limit, and ``metadata["joint_limit_violation"]`` keeps them. Why a warning and not a
stop: the planar model has no joint stops, so the motion past the limit is still the
model's and every metric of the run stays well defined; a run is a comparison of
controllers, and one excursion (a transient of the initial error) should not erase the rest
of it; and the desired path itself is checked before the run
(:func:`~qbss_pin.studies.workspace_check.check_workspace` refuses a path that needs a joint
outside its limits), so a violation during a run is a tracking excursion, which the metrics
(``joints_within_limits``, ``joint_limit_violation``) and the report flag. A real robot's
drive would stop there: treat such a run as failed on hardware.
"""

from __future__ import annotations

import math
from typing import Any

import numpy as np
from numpy.typing import NDArray

Array = NDArray[np.float64]

#: Rounding margin of the position-limit check [rad].
LIMIT_TOLERANCE = 1e-9


class JointLimitWarning(UserWarning):
    """A joint left its position limits during a run (the run went on; see the module doc)."""


def joint_limit_table(cell: Any) -> dict[str, list[Any]]:
    """The six joints' names and limits, arm-major, JSON-serialisable.

    Args:
        cell: A :class:`~qbss_pin.model.cooperative_cell.CooperativeCell`.

    Returns:
        ``{"joints": [(arm, name), ...], "lower": [...], "upper": [...], "velocity": [...],
        "effort": [...]}``: position limits [rad], velocity limits [rad/s], effort limits
        [N m]; an infinite limit is ``None``.
    """
    out: dict[str, list[Any]] = {
        "joints": [],
        "lower": [],
        "upper": [],
        "velocity": [],
        "effort": [],
    }
    for i, arm in enumerate(cell.arms):
        for k in range(3):
            out["joints"].append([i + 1, str(arm.joint_names[k])])
            out["lower"].append(_finite(arm.lower[k]))
            out["upper"].append(_finite(arm.upper[k]))
            out["velocity"].append(_finite(arm.velocity_limit[k]))
            out["effort"].append(_finite(arm.effort_limit[k]))
    return out


def first_violation(t: Array, q: Array, table: dict[str, list[Any]]) -> dict[str, Any] | None:
    """The first recorded sample at which a joint is outside its position limits.

    Args:
        t: Sample times (n,) [s].
        q: Joint angles (n, joints) [rad], unwrapped (as recorded); one column per row of
            ``table`` (six for a planar cell).
        table: From :func:`joint_limit_table`.

    Returns:
        ``None``, or ``{"time_s", "arm", "joint", "value_rad", "limit_rad", "lower_rad",
        "upper_rad"}`` of the earliest violation (the first joint at that time).
    """
    q = np.asarray(q, dtype=float)
    if q.ndim != 2 or q.shape[1] != len(table["lower"]) or len(t) == 0:
        return None
    lower = np.array([-math.inf if v is None else v for v in table["lower"]])
    upper = np.array([math.inf if v is None else v for v in table["upper"]])
    outside = (q < lower - LIMIT_TOLERANCE) | (q > upper + LIMIT_TOLERANCE)
    rows = np.flatnonzero(outside.any(axis=1))
    if rows.size == 0:
        return None
    row = int(rows[0])
    k = int(np.flatnonzero(outside[row])[0])
    value = float(q[row, k])
    limit = float(lower[k] if value < lower[k] else upper[k])
    arm, name = table["joints"][k]
    return {
        "time_s": float(t[row]),
        "arm": int(arm),
        "joint": str(name),
        "value_rad": value,
        "limit_rad": limit,
        "lower_rad": float(lower[k]),
        "upper_rad": float(upper[k]),
    }


def violation_message(violation: dict[str, Any]) -> str:
    """The warning text for a violation of :func:`first_violation`."""
    return (
        f"arm {violation['arm']}: joint {violation['joint']!r} left its position limits "
        f"[{violation['lower_rad']:.6g}, {violation['upper_rad']:.6g}] rad at "
        f"t = {violation['time_s']:.6g} s ({violation['value_rad']:.6g} rad, limit "
        f"{violation['limit_rad']:.6g} rad); the run went on (the model has no joint stops), "
        "a real robot's drive would have stopped"
    )


def _finite(value: float) -> float | None:
    value = float(value)
    return value if math.isfinite(value) else None
