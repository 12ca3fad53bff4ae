"""Scalar metrics of a run and of a study, read from its :class:`~qbss_pin.SimulationResult`.

Every metric is a plain float in SI units ([m], [rad], [V], [N], [m/s]) or ``None`` where it
does not apply (no samples in the window, no such signal, a non-finite value), so that a
metrics dictionary is JSON-serialisable as is (``json.dumps(..., allow_nan=False)`` works).

Windows:

- "whole run": every recorded sample;
- "last half": samples with ``t >= t_final / 2``, ``t_final`` being the planned horizon
  ``metadata["options"]["t_final"]`` (falling back to the last sample time);
- "after 1 s": samples with ``t >= 1`` s (the first second holds the transient of the
  initial error and of the adaptation);
- "first second": samples with ``0 <= t <= 1`` s.

Spatial runs (``metadata["task_dimension"] == 6``, poses ``[p, quaternion]``) keep the keys
whose quantity is the same (position errors are norms of the three position components, the
per-axis lists have six entries ``[x, y, z, r_x, r_y, r_z]`` [m, rad] of ``[p - p_d;
log3(R R_d^T)]``, the internal-force keys read the force part of ``F_I``) and add
:data:`SPATIAL_METRIC_KEYS` (rotation error [rad], internal moment [N m], the path's extent
[m]); see :func:`run_metrics`.

A diverged run (``metadata["status"] == "failed"``) is measured over the samples it has, and
says so with ``diverged = True`` and ``diverged_at_s``; a window it never reached gives ``None``.
Non-finite samples (NaN desired pose without a reference, the last samples of a blow-up) are
left out of every reduction; a reduction with no finite sample gives ``None``.
"""

from __future__ import annotations

from collections.abc import Mapping
from typing import Any

import numpy as np
from numpy.typing import NDArray

from qbss_pin.simulation.result import SimulationResult, as_result, named_results
from qbss_pin.utils.arguments import checked_arguments

Array = NDArray[np.float64]

#: Time after which voltages are measured (past the initial transient) [s].
VOLTAGE_WINDOW_START_S = 1.0
#: End of the window of the observer's initial convergence [s].
OBSERVER_FIRST_WINDOW_S = 1.0

#: Keys :func:`run_metrics` always returns.
METRIC_KEYS: tuple[str, ...] = (
    "controller",
    "status",
    "n_samples",
    "t_final_s",
    "simulated_time_s",
    "wall_time_s",
    "diverged",
    "diverged_at_s",
    "failure_kind",
    "failure_message",
    "rms_position_error_last_half_m",
    "rms_position_error_whole_m",
    "max_position_error_m",
    "max_position_error_last_half_m",
    "rms_orientation_error_last_half_rad",
    "rms_orientation_error_whole_rad",
    "rms_error_last_half_per_axis",
    "rms_error_whole_per_axis",
    "max_error_per_axis",
    "max_error_last_half_per_axis",
    "peak_voltage_after_1s_V",
    "rms_voltage_V",
    "rms_internal_force_error_N",
    "max_internal_force_error_N",
    "rms_internal_force_error_after_1s_N",
    "max_internal_force_error_after_1s_N",
    "observer_velocity_error_rms_first_s",
    "observer_velocity_error_rms_last_half",
    "final_weight_norm",
    "path_width_x_m",
    "rms_position_error_last_half_per_path_width",
    "peak_joint_rate_fraction",
    "peak_joint_torque_fraction",
    "joint_limit_margin_rad",
    "peak_joint_rate_fraction_per_joint",
    "peak_joint_rate_fraction_per_arm",
    "peak_joint_torque_fraction_per_joint",
    "peak_joint_torque_fraction_per_arm",
    "peak_joint_rate_fraction_after_1s_per_arm",
    "peak_joint_torque_fraction_after_1s_per_arm",
    "joint_limit_margin_rad_per_joint",
    "joint_limit_margin_rad_per_arm",
    "joints_within_limits",
    "joint_limit_violation",
)

#: Keys :func:`run_metrics` adds for a spatial run (six task axes).
SPATIAL_METRIC_KEYS: tuple[str, ...] = (
    "rms_rotation_error_last_half_rad",
    "max_rotation_error_last_half_rad",
    "rms_rotation_error_whole_rad",
    "max_rotation_error_rad",
    "rms_internal_moment_error_Nm",
    "max_internal_moment_error_Nm",
    "rms_internal_moment_error_after_1s_Nm",
    "max_internal_moment_error_after_1s_Nm",
    "path_extent_m",
    "rms_position_error_last_half_per_path_extent",
)


def is_spatial_result(result: SimulationResult) -> bool:
    """Whether ``result`` is a spatial run (poses ``[p, quaternion]`` (7,), six task axes)."""
    if result.metadata.get("task_dimension") == 6:
        return True
    x_o = np.asarray(result.x_o)
    return x_o.ndim == 2 and x_o.shape[1] == 7


def spatial_pose_error(result: SimulationResult) -> Array:
    """``[p - p_d; log3(R R_d^T)]`` (n, 6) [m, rad] of a spatial run, from ``x_o`` and ``x_d``.

    The rotation error in world axes, as :meth:`~qbss_pin.model.spatial_cell.SpatialCell.
    pose_error` computes it; its norm is the angle of ``R_d^T R`` [rad]. Rows whose desired
    pose is not finite are NaN.
    """
    import pinocchio as pin

    x_o = np.asarray(result.x_o, dtype=float)
    x_d = np.asarray(result.x_d, dtype=float)
    out = np.full((len(x_o), 6), np.nan)
    for k in range(len(x_o)):
        if not (np.all(np.isfinite(x_o[k])) and np.all(np.isfinite(x_d[k]))):
            continue
        R = pin.Quaternion(*_wxyz(x_o[k, 3:])).toRotationMatrix()
        R_d = pin.Quaternion(*_wxyz(x_d[k, 3:])).toRotationMatrix()
        out[k, :3] = x_o[k, :3] - x_d[k, :3]
        out[k, 3:] = pin.log3(R @ R_d.T)
    return out


def _wxyz(quaternion: Array) -> tuple[float, float, float, float]:
    """``(w, x, y, z)`` of a stored ``(x, y, z, w)`` quaternion, normalised."""
    x, y, z, w = np.asarray(quaternion, dtype=float) / np.linalg.norm(quaternion)
    return float(w), float(x), float(y), float(z)


def wrap_angle(angle: Array) -> Array:
    """Wrap angles to [-pi, pi) [rad]."""
    return (np.asarray(angle, dtype=float) + np.pi) % (2.0 * np.pi) - np.pi


def tracking_error(result: SimulationResult) -> Array:
    """Tracking error ``x_o - x_d`` (n, 3) [m, m, rad], the orientation error wrapped."""
    error = np.array(result.x_o, dtype=float) - np.asarray(result.x_d, dtype=float)
    if error.size:
        error[:, 2] = wrap_angle(error[:, 2])
    return error


def velocity_error(result: SimulationResult) -> Array:
    """True tracking-error rate ``e_dot = xd_o - xd_d`` (n, 3) [m/s, m/s, rad/s]."""
    return np.asarray(result.xd_o, dtype=float) - np.asarray(result.xd_d, dtype=float)


def signal_array(result: SimulationResult, name: str) -> Array | None:
    """Controller signal ``name`` as an (n, k) float array, or ``None``.

    ``None`` when the run has no such signal or its length differs from the run's.
    """
    value = result.signals.get(name)
    if value is None:
        return None
    value = np.asarray(value, dtype=float)
    n = len(result.t)
    if value.ndim == 1:
        value = value[:, None]
    if value.ndim != 2 or value.shape[0] != n or value.shape[1] == 0:
        return None
    return value


def velocity_estimation_error(result: SimulationResult) -> Array | None:
    """Observer error ``e_hat_dot - e_dot`` (n, 3) [m/s, m/s, rad/s], or ``None``.

    ``None`` when the run has no ``"velocity_estimate"`` signal (full-state controllers).
    """
    estimate = signal_array(result, "velocity_estimate")
    if estimate is None or estimate.shape != np.shape(result.xd_o):
        return None
    return estimate - velocity_error(result)


def true_uncertainty(result: SimulationResult) -> Array | None:
    """True lumped uncertainty ``sigma = xdd_o - u`` of (9)-(10) (n, 3) [m/s^2, m/s^2, rad/s^2].

    From the closed loop ``xdd_o = u + sigma``. ``None`` if the result lacks the true object
    acceleration ``xdd_o`` (older files) or the task-space input signal ``"u"``.
    """
    xdd_o = getattr(result, "xdd_o", None)
    u = signal_array(result, "u")
    if xdd_o is None or u is None:
        return None
    xdd_o = np.asarray(xdd_o, dtype=float)
    if xdd_o.ndim != 2 or xdd_o.shape != u.shape or xdd_o.shape[0] != len(result.t):
        return None
    return xdd_o - u


def horizon(result: SimulationResult) -> float | None:
    """Planned horizon ``t_final`` [s]: ``metadata["options"]["t_final"]``, else the last time."""
    options = result.metadata.get("options") or {}
    t_final = options.get("t_final") if isinstance(options, Mapping) else None
    if t_final is not None:
        return float(t_final)
    t = np.asarray(result.t, dtype=float)
    return float(t[-1]) if t.size else None


def last_half_mask(result: SimulationResult) -> NDArray[np.bool_]:
    """Samples with ``t >= t_final / 2`` (n,)."""
    t = np.asarray(result.t, dtype=float)
    t_final = horizon(result)
    if t_final is None:
        return np.zeros(t.shape, dtype=bool)
    return t >= 0.5 * t_final


def desired_internal_force(result: SimulationResult) -> Array:
    """Desired internal force ``F_Id`` (6,) [N, N, N m]: ``metadata["F_Id"]`` if given, else 0.

    For a spatial run, the desired internal wrench (12,) [N, N m] (the width of ``F_I``).
    """
    width = np.shape(result.F_I)[1] if np.ndim(result.F_I) == 2 else 6
    value = result.metadata.get("F_Id")
    if value is None:
        return np.zeros(width)
    F_Id = np.asarray(value, dtype=float).reshape(-1)
    if F_Id.size in (1, width):
        return np.broadcast_to(F_Id, (width,)).astype(float)
    return np.zeros(width)


@checked_arguments
def run_metrics(result: SimulationResult) -> dict[str, Any]:
    """Scalar metrics of one run (see the module docstring for windows and conventions).

    Position errors are Euclidean norms of the xy error ``|(x, y) - (x_d, y_d)|`` [m];
    per-axis lists are ``[x, y, phi]`` of absolute errors [m, m, rad] (orientation wrapped to
    [-pi, pi)). Voltages are the applied ones (after saturation). The observer velocity error
    is the RMS of the Euclidean norm of ``e_hat_dot - e_dot`` over its three components
    [m/s, m/s, rad/s mixed, as in the paper's Fig. 6].

    A spatial run (:func:`is_spatial_result`) has the same keys where the quantity is the
    same, read from ``e = [p - p_d; log3(R R_d^T)]`` (:func:`spatial_pose_error`):

    - position errors: the norm of the three position components ``|p - p_d|`` [m];
    - ``*_per_axis``: six entries ``[x, y, z, r_x, r_y, r_z]`` [m, rad] (absolute values);
    - ``rms_orientation_error_*_rad``: the rotation angle ``|log3(R_d^T R)|`` [rad], the
      same as the new ``rms_rotation_error_*_rad``;
    - the internal-force keys [N]: the force part ``f_1`` (3,) of the internal wrench error
      ``F_I - F_Id`` (12,) (an internal wrench has ``f_2 = -f_1``; docs/spatial-cells-design.md,
      section 4), RMS over time of its norm ``|f_1 - f_1d|``; the internal moment [N m] from
      its moment part ``m_1`` the same way;
    - ``path_width_x_m``: the desired path's width in world x;

    and adds :data:`SPATIAL_METRIC_KEYS`: ``rms_rotation_error_last_half_rad``,
    ``max_rotation_error_last_half_rad``, ``rms_rotation_error_whole_rad``,
    ``max_rotation_error_rad`` [rad]; ``rms_internal_moment_error_Nm``,
    ``max_internal_moment_error_Nm`` and their ``_after_1s_`` variants [N m];
    ``path_extent_m``, the largest edge of the desired positions' bounding box in world axes
    [m], and ``rms_position_error_last_half_per_path_extent``. The joint-limit keys cover every
    joint (per-joint lists of ``n`` entries, per-arm lists of two).

    Args:
        result: A completed or partial (failed) run (one
            :class:`~qbss_pin.simulation.result.SimulationResult`; for several, see
            :func:`study_metrics`).

    Returns:
        Dictionary with the keys of :data:`METRIC_KEYS` (and, for a spatial run,
        :data:`SPATIAL_METRIC_KEYS`): floats [SI], ``None`` where not applicable, booleans,
        strings; JSON-serialisable.

    Raises:
        ResultTypeError: ``result`` is not a ``SimulationResult`` (a ``TypeError``).

    Examples:
        >>> import qbss_pin as qp
        >>> metrics = qp.run_metrics(qp.simulate_scenario("paper", "observer", horizon=0.05))
        >>> metrics["status"], metrics["diverged"], metrics["n_samples"]
        ('completed', False, 11)
        >>> round(metrics["max_position_error_m"], 3)  # [m]: the initial offset of 7 cm
        0.071
        >>> metrics["peak_voltage_after_1s_V"] is None  # [V]; no sample after 1 s in this run
        True
    """
    result = as_result(result)
    meta = result.metadata
    t = np.asarray(result.t, dtype=float)
    n = int(t.size)
    failure = result.failure or {}
    status = meta.get("status")
    diverged = status == "failed"
    last = last_half_mask(result)
    whole = np.ones(n, dtype=bool)
    spatial = is_spatial_result(result)

    after_1s = t >= VOLTAGE_WINDOW_START_S
    voltages = np.asarray(result.voltages, dtype=float)
    F_I_error = np.asarray(result.F_I, dtype=float) - desired_internal_force(result)
    if spatial:
        error = spatial_pose_error(result) if n else np.zeros((0, 6))
        xy_norm = np.linalg.norm(error[:, :3], axis=1)  # |p - p_d| [m]
        angle = np.linalg.norm(error[:, 3:], axis=1)  # |log3(R_d^T R)| [rad]
        orientation = angle
        k = F_I_error.shape[1] // 2 if F_I_error.ndim == 2 else 6
        force = np.linalg.norm(F_I_error[:, :3], axis=1) if n else np.zeros(0)  # f_1 [N]
        moment = np.linalg.norm(F_I_error[:, 3:k], axis=1) if n else np.zeros(0)  # m_1 [N m]
    else:
        error = tracking_error(result) if n else np.zeros((0, 3))
        xy_norm = np.hypot(error[:, 0], error[:, 1])
        orientation = error[:, 2]
        force = F_I_error

    out: dict[str, Any] = {
        "controller": meta.get("controller"),
        "status": status,
        "n_samples": n,
        "t_final_s": _float(horizon(result)),
        "simulated_time_s": _float(t[-1]) if n else None,
        "wall_time_s": _float(meta.get("wall_time_s")),
        "diverged": bool(diverged),
        "diverged_at_s": _float(failure.get("time_s")) if diverged else None,
        "failure_kind": failure.get("kind") if diverged else None,
        "failure_message": failure.get("message") if diverged else None,
        "rms_position_error_last_half_m": _rms(xy_norm[last]),
        "rms_position_error_whole_m": _rms(xy_norm),
        "max_position_error_m": _max_abs(xy_norm),
        "max_position_error_last_half_m": _max_abs(xy_norm[last]),
        "rms_orientation_error_last_half_rad": _rms(orientation[last]),
        "rms_orientation_error_whole_rad": _rms(orientation),
        "rms_error_last_half_per_axis": _per_axis(_rms, error, last),
        "rms_error_whole_per_axis": _per_axis(_rms, error, whole),
        "max_error_per_axis": _per_axis(_max_abs, error, whole),
        "max_error_last_half_per_axis": _per_axis(_max_abs, error, last),
        "peak_voltage_after_1s_V": _max_abs(voltages[after_1s]),
        "rms_voltage_V": _rms(voltages[after_1s]),
        "rms_internal_force_error_N": _rms(force),
        "max_internal_force_error_N": _max_abs(force),
        # without the first second, which holds the initial transient
        "rms_internal_force_error_after_1s_N": _rms(force[after_1s]),
        "max_internal_force_error_after_1s_N": _max_abs(force[after_1s]),
        "observer_velocity_error_rms_first_s": None,
        "observer_velocity_error_rms_last_half": None,
        "final_weight_norm": None,
    }

    observer_error = velocity_estimation_error(result) if n else None
    if observer_error is not None:
        norm = np.linalg.norm(observer_error, axis=1)
        first_s = (t >= 0.0) & (t <= OBSERVER_FIRST_WINDOW_S)
        out["observer_velocity_error_rms_first_s"] = _rms(norm[first_s])
        out["observer_velocity_error_rms_last_half"] = _rms(norm[last])

    weight_norm = result.signals.get("weight_norm")
    if weight_norm is not None and n and np.size(weight_norm):
        out["final_weight_norm"] = _float(
            np.asarray(weight_norm, dtype=float).reshape(n, -1)[-1, 0]
        )
    out.update(_path_metrics(result, out["rms_position_error_last_half_m"]))
    out.update(joint_limit_metrics(result))
    if spatial:
        x_d = np.asarray(result.x_d, dtype=float)
        positions = x_d[:, :3][np.all(np.isfinite(x_d[:, :3]), axis=1)] if n else x_d
        extent = _float(np.ptp(positions, axis=0).max()) if len(positions) else None
        out.update({
            "rms_rotation_error_last_half_rad": _rms(angle[last]),
            "max_rotation_error_last_half_rad": _max_abs(angle[last]),
            "rms_rotation_error_whole_rad": _rms(angle),
            "max_rotation_error_rad": _max_abs(angle),
            "rms_internal_moment_error_Nm": _rms(moment),
            "max_internal_moment_error_Nm": _max_abs(moment),
            "rms_internal_moment_error_after_1s_Nm": _rms(moment[after_1s]),
            "max_internal_moment_error_after_1s_Nm": _max_abs(moment[after_1s]),
            "path_extent_m": extent,
            "rms_position_error_last_half_per_path_extent": ratio(
                out["rms_position_error_last_half_m"], extent
            ),
        })  # fmt: skip
    return out


def _path_metrics(result: SimulationResult, rms_last_half: float | None) -> dict[str, Any]:
    """The desired path's width in x over the run [m] and the RMS error as a fraction of it."""
    x_d = np.asarray(result.x_d, dtype=float)
    xs = _finite(x_d[:, 0]) if x_d.ndim == 2 and len(x_d) else np.zeros(0)
    width = _float(xs.max() - xs.min()) if xs.size else None
    return {
        "path_width_x_m": width,
        "rms_position_error_last_half_per_path_width": ratio(rms_last_half, width),
    }


def joint_limit_metrics(result: SimulationResult) -> dict[str, Any]:
    """Peak joint rate and torque as fractions of the URDF limits; margins to position limits.

    Over the whole run, from ``metadata["joint_limits"]`` (the limits the engine stored,
    :mod:`~qbss_pin.simulation.joint_limits`) and the recorded ``qd`` [rad/s], ``tau``
    (the motor torque ``K_t I`` at each joint [N m]) and unwrapped ``q`` [rad]:

    - ``peak_joint_rate_fraction_per_joint`` (6,) (``n`` on a spatial cell):
      ``max_t |qd_k| / v_max,k``; ``..._per_arm`` (2,): the largest of each arm's joints;
    - ``peak_joint_torque_fraction_per_joint`` / ``..._per_arm``: the same for ``|tau_k| /
      tau_max,k``;
    - ``peak_joint_rate_fraction_after_1s_per_arm``, ``..._torque_...``: the per-arm peaks
      over ``t >= 1`` s, the window of the peak voltage (the start's transient, where the
      initial error meets the gains, left out);
    - ``joint_limit_margin_rad_per_joint`` (6,) (``n``): ``min_t min(q_k - lower_k, upper_k - q_k)``
      [rad], negative if the joint left its limits; ``..._per_arm`` (2,);
    - ``peak_joint_rate_fraction``, ``peak_joint_torque_fraction``,
      ``joint_limit_margin_rad``: the largest fraction and the smallest margin over all
      joints (scalars, for sweeps);
    - ``joints_within_limits``: every margin >= 0; ``joint_limit_violation``: the first
      recorded violation (time, arm, joint, value, limit) or ``None``.

    Every value is ``None`` for a result without stored limits (older files) and for a limit
    the URDF does not give.
    """
    table = result.metadata.get("joint_limits")
    keys = (
        "peak_joint_rate_fraction", "peak_joint_torque_fraction", "joint_limit_margin_rad",
        "peak_joint_rate_fraction_per_joint", "peak_joint_rate_fraction_per_arm",
        "peak_joint_torque_fraction_per_joint", "peak_joint_torque_fraction_per_arm",
        "peak_joint_rate_fraction_after_1s_per_arm", "peak_joint_torque_fraction_after_1s_per_arm",
        "joint_limit_margin_rad_per_joint", "joint_limit_margin_rad_per_arm",
        "joints_within_limits", "joint_limit_violation",
    )  # fmt: skip
    out: dict[str, Any] = dict.fromkeys(keys)
    n = len(result.t)
    if not isinstance(table, Mapping) or n == 0:
        return out

    def limits(name: str) -> Array:
        return np.array([np.nan if v is None else float(v) for v in table[name]])

    n_joints = len(table["lower"])
    arm_of = np.array([int(j[0]) for j in table["joints"]]) if "joints" in table else None
    if arm_of is None or len(arm_of) != n_joints:  # older tables: three joints per arm
        arm_of = np.repeat([1, 2], n_joints // 2)

    def per_arm(values: list[float | None], reduce: Any) -> list[float | None]:
        return [reduce([v for v, a in zip(values, arm_of, strict=True) if a == i]) for i in (1, 2)]

    def peaks(values: Array, bound: Array, window: Any = slice(None)) -> list[float | None]:
        values = np.abs(np.asarray(values, dtype=float))[window]
        if not len(values):
            return [None] * n_joints
        return [
            _float(np.nanmax(values[:, k]) / bound[k]) if bound[k] > 0 else None
            for k in range(n_joints)
        ]

    rate = peaks(result.qd, limits("velocity"))
    torque = peaks(result.tau, limits("effort"))
    q = np.asarray(result.q, dtype=float)
    lower, upper = limits("lower"), limits("upper")
    margin: list[float | None] = []
    for k in range(n_joints):
        column = _finite(q[:, k])
        sides = [
            column.min() - lower[k] if np.isfinite(lower[k]) else np.inf,
            upper[k] - column.max() if np.isfinite(upper[k]) else np.inf,
        ]
        margin.append(_float(min(sides)) if column.size else None)
    after = np.asarray(result.t, dtype=float) >= VOLTAGE_WINDOW_START_S
    rate_after = peaks(result.qd, limits("velocity"), after)
    torque_after = peaks(result.tau, limits("effort"), after)
    out["peak_joint_rate_fraction_after_1s_per_arm"] = per_arm(rate_after, _max_of)
    out["peak_joint_torque_fraction_after_1s_per_arm"] = per_arm(torque_after, _max_of)
    out["peak_joint_rate_fraction"] = _max_of(rate)
    out["peak_joint_torque_fraction"] = _max_of(torque)
    out["joint_limit_margin_rad"] = _min_of(margin)
    out["peak_joint_rate_fraction_per_joint"] = rate
    out["peak_joint_rate_fraction_per_arm"] = per_arm(rate, _max_of)
    out["peak_joint_torque_fraction_per_joint"] = torque
    out["peak_joint_torque_fraction_per_arm"] = per_arm(torque, _max_of)
    out["joint_limit_margin_rad_per_joint"] = margin
    out["joint_limit_margin_rad_per_arm"] = per_arm(margin, _min_of)
    violation = result.metadata.get("joint_limit_violation")
    known = [m for m in margin if m is not None]
    out["joints_within_limits"] = violation is None and all(m >= 0.0 for m in known)
    out["joint_limit_violation"] = violation
    return out


def _max_of(values: list[float | None]) -> float | None:
    known = [v for v in values if v is not None]
    return max(known) if known else None


def _min_of(values: list[float | None]) -> float | None:
    known = [v for v in values if v is not None]
    return min(known) if known else None


def study_metrics(results: Any) -> dict[str, dict[str, Any]]:
    """Metrics of every run of a study, keyed by controller name (the study's keys, in order).

    Args:
        results: The runs: one result, ``{name: SimulationResult}`` (a study's) or a
            sequence of results (named by their controllers, made unique when repeated).

    Returns:
        ``{controller_name: run_metrics(result)}``.
    """
    return {name: run_metrics(result) for name, result in named_results(results).items()}


def ratio(numerator: float | None, denominator: float | None) -> float | None:
    """``numerator / denominator``, or ``None`` if either is missing or the denominator is 0."""
    if numerator is None or denominator is None or denominator == 0.0:
        return None
    return _float(numerator / denominator)


# ---------------------------------------------------------------------- helpers
def _float(value: Any) -> float | None:
    """A finite Python float, or ``None`` (missing, NaN or infinite)."""
    if value is None:
        return None
    value = float(value)
    return value if np.isfinite(value) else None


def _finite(values: Array) -> Array:
    """The finite entries of ``values``, flattened."""
    values = np.asarray(values, dtype=float).reshape(-1)
    return values[np.isfinite(values)]


def _rms(values: Array) -> float | None:
    values = _finite(values)
    if values.size == 0:
        return None
    return _float(np.sqrt(np.mean(np.square(values))))


def _max_abs(values: Array) -> float | None:
    values = _finite(values)
    if values.size == 0:
        return None
    return _float(np.max(np.abs(values)))


def _per_axis(reduce: Any, error: Array, mask: NDArray[np.bool_]) -> list[float | None]:
    return [reduce(error[mask, k]) for k in range(error.shape[1])]
