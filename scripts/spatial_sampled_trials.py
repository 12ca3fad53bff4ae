"""Spatial laws sampled at a robot's rate: the tracking gains the 6-D internal-wrench law holds.

Run: ``python scripts/spatial_sampled_trials.py [--cell ur5-pair-spatial] [--controller observer]
[--rate 1000] [--gains 45 80 90] [--horizon 20]`` (one 20 s run of the UR5 pair at 1 kHz takes
about 3-6 minutes on a 2-core machine; the table of docs/digital-control.md, "The tracking loop
at the robot's rate", is these runs). Prints one JSON line per run and appends it to
``--log`` (default ``out/spatial-sampled-trials.jsonl``).

Each run: the cell's design path (the lemniscate (85), amplitudes 0.15 m, in the plane tilted
0.5 rad about x, +-15 deg turns about the box's x and y axes), started at rest on it; the
disturbance (84) on every joint times ``--disturbance``; 48 V drives; sampled at ``--rate`` with
one sample of computation delay, RK4 plant substeps of at most 1 ms (and at most the period);
the 6-D digital internal-force law designed for the rate and delay; the translation and
rotation blocks with the same gains ``(k_v, mu, l_v)`` and ``gamma = 5``; the q-BSS regressor
(N = 10) on the time input with ``T_f`` the horizon; learning rates ``Gamma_sigma`` of the
planar ``ur5-pair`` scenario (full 1.6e-6, observer and full-filtered 6.5e-4).

Reported: RMS position error over the last half [mm] and as a fraction of the path's largest
extent [%], RMS rotation error (angle of the log map) over the last half [deg], RMS over the
samples after 1 s of the norm of the internal force's six force coordinates [N] and of its six
moment coordinates [N m], the peak voltage after 1 s [V].
"""

from __future__ import annotations

import argparse
import json
import time
import warnings
from pathlib import Path

import numpy as np

import qbss_pin as qp
from qbss_pin.control.internal_force import DigitalInternalWrenchLaw
from qbss_pin.model.spatial_arm import pose_placement

CLASSES = {
    "full": qp.SpatialFullStateController,
    "observer": qp.SpatialObserverController,
    "full-filtered": qp.SpatialFilteredErrorController,
}
LEARNING_RATES = {"full": 1.6e-6, "observer": 6.5e-4, "full-filtered": 6.5e-4}


def trial(
    cell_name: str,
    controller: str,
    rate: float,
    gains: tuple[float, float, float],
    horizon: float,
    disturbance: float,
) -> dict:
    """One sampled run; its figures as a dictionary (units in the key names)."""
    described = qp.load_spatial_cell_description(cell_name)
    cell = described.build()
    nominal = described.nominal_pose
    path = qp.SpatialLemniscate(
        center=tuple(nominal.translation), plane_rotation=(0.5, 0, 0), rotation=nominal.rotation
    )
    plant = qp.SpatialPlant(
        cell, qp.PaperDisturbance(disturbance, arm_joints=cell.arm_sizes), voltage_limit=48.0
    )
    k_v, mu, l_v = gains
    with warnings.catch_warnings():
        warnings.simplefilter("ignore", qp.GainConditionWarning)
        control_gains = qp.ControlGains(l_v=l_v, gamma=5.0, k_v=k_v, mu=mu)
    law = DigitalInternalWrenchLaw.design(cell, rate, 1, voltage_limit=48.0)
    law_object = CLASSES[controller](
        cell,
        path,
        qp.Regressor(qp.QBSSBasis(N=10), time_scale=horizon),
        gains=control_gains,
        adaptation_gain=1.0 / LEARNING_RATES[controller],
        internal_force_law=law,
    )
    y0 = plant.initial_state(pose_placement(path.evaluate(0.0)[0]))
    options = qp.SimulationOptions(
        t_final=horizon,
        mode="sampled",
        rate=rate,
        delay_samples=1,
        substep=min(1e-3, 1.0 / rate),
        output_rate=50.0,
    )
    start = time.perf_counter()
    with warnings.catch_warnings():
        warnings.simplefilter("ignore", qp.GainConditionWarning)
        result = qp.simulate(plant, law_object, y0, options)
    wall = time.perf_counter() - start
    t = result.t
    last, after_1s = t >= t[-1] / 2, t >= 1.0
    error = result.signals["pose_error"]
    position = np.linalg.norm(error[:, :3], axis=1)
    rotation = np.linalg.norm(error[:, 3:], axis=1)
    forces = result.F_I[:, [0, 1, 2, 6, 7, 8]]
    moments = result.F_I[:, [3, 4, 5, 9, 10, 11]]
    desired = result.x_d[:, :3]
    extent = float(np.max(desired.max(axis=0) - desired.min(axis=0)))
    rms_position = float(np.sqrt(np.mean(position[last] ** 2)))
    rms_rotation = float(np.sqrt(np.mean(rotation[last] ** 2)))
    rms_force = float(np.sqrt(np.mean(np.sum(forces[after_1s] ** 2, axis=1))))
    rms_moment = float(np.sqrt(np.mean(np.sum(moments[after_1s] ** 2, axis=1))))
    return {
        "cell": cell_name, "controller": controller, "rate_Hz": rate, "gains": list(gains),
        "horizon_s": horizon, "completed": bool(result.completed), "wall_s": round(wall, 1),
        "rms_position_error_last_half_mm": 1e3 * rms_position,
        "position_error_per_extent_pct": 100.0 * rms_position / extent,
        "rms_rotation_error_last_half_deg": float(np.degrees(rms_rotation)),
        "rms_internal_force_after_1s_N": rms_force,
        "rms_internal_moment_after_1s_Nm": rms_moment,
        "peak_voltage_after_1s_V": float(np.abs(result.voltages[after_1s]).max()),
    }  # fmt: skip


def main() -> None:
    """Run one trial from the command line and log it."""
    parser = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    parser.add_argument("--cell", default="ur5-pair-spatial")
    parser.add_argument("--controller", default="observer", choices=sorted(CLASSES))
    parser.add_argument("--rate", type=float, default=1000.0, help="controller rate [Hz]")
    parser.add_argument(
        "--gains",
        type=float,
        nargs=3,
        default=(45.0, 80.0, 90.0),
        metavar=("K_V", "MU", "L_V"),
        help="tracking gains of both blocks",
    )
    parser.add_argument("--horizon", type=float, default=20.0, help="simulated time [s]")
    parser.add_argument("--disturbance", type=float, default=0.7, help="scale of (84)")
    parser.add_argument("--log", type=Path, default=Path("out/spatial-sampled-trials.jsonl"))
    args = parser.parse_args()
    row = trial(
        args.cell, args.controller, args.rate, tuple(args.gains), args.horizon, args.disturbance
    )
    line = json.dumps(row)
    print(line)
    args.log.parent.mkdir(parents=True, exist_ok=True)
    with args.log.open("a") as log:
        log.write(line + "\n")


if __name__ == "__main__":
    main()
