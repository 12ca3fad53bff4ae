"""Figures of a spatial study (object pose in SE(3)), drawn by ``plot_study``.

:func:`~qbss_pin.studies.figures.plot_study` draws these for a spatial study.

A spatial run (``metadata["task_dimension"] == 6``) records ``x_o``, ``x_d`` as
``[p (3) [m], quaternion (x, y, z, w)]``, ``F_I`` as ``[f_1, m_1, f_2, m_2]`` (12,) [N, N m]
(the internal wrench each end effector applies on the object, world axes) and ``n`` joints'
voltages and currents. Figures (file stem, what it shows):

- ``spatial_path_3d``: the object's path in 3D (position of its origin), desired and each
  controller, equal axes;
- ``spatial_pose_errors``: the per-axis pose error ``[p - p_d; log3(R R_d^T)]``, position
  [mm] and rotation [deg] in world axes (the error map of
  :meth:`~qbss_pin.model.spatial_cell.SpatialCell.pose_error`, whose norm is the rotation
  angle between ``R`` and ``R_d``);
- ``spatial_internal_wrench_arm1``, ``spatial_internal_wrench_arm2``: the internal force
  [N] and moment [N m] of each arm, against the desired ``F_Id`` (``metadata["F_Id"]``
  (12,), zero if absent);
- ``spatial_voltages``, ``spatial_currents``: every joint's applied voltage [V] and motor
  current [A], one column per arm.

The planar figures' helpers (styles, diverged-run marks and clipping, fixed margins) are
shared with :mod:`~qbss_pin.studies.figures`.
"""

from __future__ import annotations

from collections.abc import Mapping, Sequence
from typing import Any

import numpy as np
import pinocchio as pin
from numpy.typing import NDArray

from qbss_pin.simulation.result import SimulationResult
from qbss_pin.studies import figures as _f

Array = NDArray[np.float64]

_AXES = ("x", "y", "z")


def is_spatial(result: SimulationResult) -> bool:
    """Whether ``result`` is a spatial run (``task_dimension`` 6, or 7-column poses)."""
    metadata = result.metadata if isinstance(result.metadata, dict) else {}
    if metadata.get("task_dimension") is not None:
        return int(metadata["task_dimension"]) == 6
    return np.ndim(result.x_o) == 2 and np.shape(result.x_o)[1] == 7


def pose_errors(result: SimulationResult) -> Array:
    """Pose error ``[p - p_d; log3(R R_d^T)]`` (n, 6) [m, rad] of every sample, world axes.

    From the recorded poses ``x_o`` and ``x_d`` (quaternions normalised); NaN where either
    is not finite. The rotation part is the rotation vector carrying ``R_d`` onto ``R``
    (:meth:`~qbss_pin.model.spatial_cell.SpatialCell.pose_error`).
    """
    x_o = np.asarray(result.x_o, dtype=float)
    x_d = np.asarray(result.x_d, dtype=float)
    out = np.full((len(x_o), 6), np.nan)
    for k in range(len(x_o)):
        a, b = x_o[k], x_d[k]
        if not (np.all(np.isfinite(a)) and np.all(np.isfinite(b))):
            continue
        R = pin.Quaternion(*(a[3:] / np.linalg.norm(a[3:]))[[3, 0, 1, 2]]).matrix()
        R_d = pin.Quaternion(*(b[3:] / np.linalg.norm(b[3:]))[[3, 0, 1, 2]]).matrix()
        out[k, :3] = a[:3] - b[:3]
        out[k, 3:] = pin.log3(R @ R_d.T)
    return out


def desired_internal_wrench(result: SimulationResult) -> Array:
    """Desired internal wrench ``F_Id`` (12,) [N, N m]: ``metadata["F_Id"]`` (12 values), else 0."""
    value = result.metadata.get("F_Id") if isinstance(result.metadata, dict) else None
    if value is None:
        return np.zeros(12)
    F_Id = np.asarray(value, dtype=float).reshape(-1)
    return F_Id.copy() if F_Id.size == 12 else np.zeros(12)


def arm_sizes(result: SimulationResult) -> tuple[int, int]:
    """Joints per arm ``(n_1, n_2)``.

    From ``metadata["joint_limits"]["joints"]`` (the arm of each joint), else ``q`` split in
    halves.
    """
    n = int(np.shape(result.q)[1])
    limits = result.metadata.get("joint_limits") if isinstance(result.metadata, dict) else None
    joints = limits.get("joints") if isinstance(limits, dict) else None
    if isinstance(joints, list) and len(joints) == n:
        try:
            first = sum(1 for arm, _ in joints if int(arm) == 1)
        except (TypeError, ValueError):
            first = -1
        if 0 < first < n:
            return first, n - first
    return n - n // 2, n // 2


def drawers() -> dict[str, Any]:
    """The drawing function of each spatial stem: ``(runs, names) -> Figure | None``."""
    return {
        "spatial_path_3d": fig_path_3d,
        "spatial_pose_errors": fig_pose_errors,
        "spatial_internal_wrench_arm1": lambda r, n: fig_internal_wrench(r, n, arm=1),
        "spatial_internal_wrench_arm2": lambda r, n: fig_internal_wrench(r, n, arm=2),
        "spatial_voltages": lambda r, n: fig_joint_signals(r, n, "voltages"),
        "spatial_currents": lambda r, n: fig_joint_signals(r, n, "currents"),
    }


# ---------------------------------------------------------------------- figures
def fig_path_3d(runs: Mapping[str, SimulationResult], names: Sequence[str]) -> Any:
    """The object's position in 3D: desired (dotted) and each run, equal axes [m]."""
    from matplotlib.figure import Figure

    fig = Figure(figsize=(7.0, 6.5))
    _f._agg_canvas_class()(fig)
    ax = fig.add_subplot(projection="3d")
    points = []
    reference = _desired_run(runs)
    if reference is not None:
        x_d = _f._finite(reference.x_d)
        ax.plot(x_d[:, 0], x_d[:, 1], x_d[:, 2], label="desired", **_f._DESIRED_STYLE)
        points.append(x_d[:, :3])
    for name, result in runs.items():
        x_o = _f._finite(result.x_o)
        style = _f.controller_style(name, names)
        ax.plot(x_o[:, 0], x_o[:, 1], x_o[:, 2], label=_f._label(name, result), linewidth=1.3,
                **style)  # fmt: skip
        ax.plot(*x_o[:1, :3].T, "o", color=style["color"], markersize=5, mfc="none")
        if _f._failure_time(result) is not None:
            finite = np.flatnonzero(np.all(np.isfinite(x_o[:, :3]), axis=1))
            if finite.size:
                ax.plot(*x_o[finite[-1] : finite[-1] + 1, :3].T, "x", color=style["color"],
                        markersize=9, mew=2)  # fmt: skip
        points.append(x_o[:, :3])
    _equal_axes(ax, np.vstack(points))
    ax.set_xlabel("x [m]")
    ax.set_ylabel("y [m]")
    ax.set_zlabel("z [m]")
    ax.set_title("Object path in 3D (world axes, z up)")
    ax.legend(fontsize=7, loc="upper left")
    return fig


def _equal_axes(ax: Any, points: Array) -> None:
    """Limits with the same span on x, y and z around the points' centre (a cube)."""
    finite = points[np.all(np.isfinite(points), axis=1)]
    if not finite.size:
        return
    lo, hi = finite.min(axis=0), finite.max(axis=0)
    centre, half = (lo + hi) / 2.0, max(float((hi - lo).max()) / 2.0, 1e-3) * 1.05
    ax.set_xlim(centre[0] - half, centre[0] + half)
    ax.set_ylim(centre[1] - half, centre[1] + half)
    ax.set_zlim(centre[2] - half, centre[2] + half)
    ax.set_box_aspect((1.0, 1.0, 1.0))


def _desired_run(runs: Mapping[str, SimulationResult]) -> SimulationResult | None:
    best, best_n = None, 0
    for result in runs.values():
        n = int(np.sum(np.all(np.isfinite(result.x_d[:, :3]), axis=1)))
        if n > best_n:
            best, best_n = result, n
    return best


def fig_pose_errors(runs: Mapping[str, SimulationResult], names: Sequence[str]) -> Any:
    """Six rows: position error x, y, z [mm], then rotation error about x, y, z [deg]."""
    fig, axes = _f._subplots(6, 1, width=8.0, height=1.9)
    errors = {n: pose_errors(r) for n, r in runs.items()}
    for k in range(6):
        ax = axes[k, 0]
        scale = 1e3 if k < 3 else float(np.degrees(1.0))
        values = {}
        for name, result in runs.items():
            values[name] = errors[name][:, k] * scale
            _f._plot_run(ax, name, names, result, result.t, values[name])
        _f._limit_to_completed(ax, runs, values)
        ylabel = f"$e_{{{_AXES[k]}}}$ [mm]" if k < 3 else rf"$e_{{\theta,{_AXES[k - 3]}}}$ [deg]"
        _f._finish_axes(ax, "time t [s]" if k == 5 else None, ylabel, k == 0)
    axes[0, 0].set_title(r"Pose error: $p - p_d$ and $\log(R R_d^T)$ (world axes)")
    return fig


def fig_internal_wrench(
    runs: Mapping[str, SimulationResult], names: Sequence[str], arm: int
) -> Any:
    """Six rows: internal force f_x, f_y, f_z [N] and moment m_x, m_y, m_z [N m] of one arm."""
    fig, axes = _f._subplots(6, 1, width=8.0, height=1.9)
    t_end = max(float(r.t[-1]) for r in runs.values())
    t_start = min(float(r.t[0]) for r in runs.values())
    for k in range(6):
        ax = axes[k, 0]
        column = 6 * (arm - 1) + k
        desired = {float(desired_internal_wrench(r)[column]) for r in runs.values()}
        for value in sorted(desired):
            ax.plot([t_start, t_end], [value, value],
                    label=r"desired $F_{Id}$" if len(desired) == 1 else f"desired {value:g}",
                    **_f._DESIRED_STYLE)  # fmt: skip
        values = {}
        for name, result in runs.items():
            values[name] = np.asarray(result.F_I, dtype=float)[:, column]
            _f._plot_run(ax, name, names, result, result.t, values[name])
        _f._limit_to_completed(ax, runs, values)
        symbol, unit = ("f", "N") if k < 3 else ("m", "N m")
        ylabel = f"$F_{{I,{arm}}}$ ${symbol}_{{{_AXES[k % 3]}}}$ [{unit}]"
        _f._finish_axes(ax, "time t [s]" if k == 5 else None, ylabel, k == 0)
    axes[0, 0].set_title(f"Internal wrench of arm {arm} (desired $F_{{Id}}$), world axes")
    return fig


def fig_joint_signals(
    runs: Mapping[str, SimulationResult], names: Sequence[str], field: str
) -> Any:
    """One row per joint, one column per arm: ``voltages`` [V] or ``currents`` [A]."""
    sizes = arm_sizes(next(iter(runs.values())))
    rows = max(sizes)
    fig, axes = _f._subplots(rows, 2, width=6.0, height=1.5)
    symbol, unit = ("v", "V") if field == "voltages" else ("I", "A")
    for arm in range(2):
        offset = sizes[0] if arm == 1 else 0
        for j in range(rows):
            ax = axes[j, arm]
            if j >= sizes[arm]:
                ax.set_visible(False)
                continue
            values = {}
            for name, result in runs.items():
                values[name] = np.asarray(getattr(result, field), dtype=float)[:, offset + j]
                _f._plot_run(ax, name, names, result, result.t, values[name])
            _f._limit_to_completed(ax, runs, values)
            last = j == sizes[arm] - 1
            ylabel = f"${symbol}_{{{arm + 1},{j + 1}}}$ [{unit}]"
            _f._finish_axes(ax, "time t [s]" if last else None, ylabel, j == 0 and arm == 0)
        what = "voltages" if field == "voltages" else "currents"
        axes[0, arm].set_title(f"Motor {what} of arm {arm + 1}")
    return fig
