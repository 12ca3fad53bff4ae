"""Benchmark: 20 s runs of the plant under the task-space PID baseline.

Prints wall time and real-time factor (simulated seconds per wall second) of a continuous-
time run (BDF, structured Jacobian, K_I = 100: the stiff internal-force loop of the paper)
and of a 1 kHz sampled-data run (K_I = 0.3, stable at that rate), and the cost of one
right-hand side against the Pinocchio-call floor of ``bench_cell.py``.

Targets (this 2-core machine): real-time factor >= 5 continuous, >= 3 sampled at 1 kHz
(issue 3); right-hand sides within 2x the floor (issue 8; ``bench_cell.py`` prints the same
ratios).

Run: ``python benchmarks/bench_simulation.py`` (or ``make bench``).
"""

from __future__ import annotations

import numpy as np
from pinocchio_floor import forward_dynamics_floor, interleaved_best_times

from qbss_pin import CooperativeCell
from qbss_pin.control.pd_controller import TaskSpacePID
from qbss_pin.control.trajectories import Lemniscate
from qbss_pin.plant.cooperative_plant import CooperativePlant
from qbss_pin.plant.disturbance import PaperDisturbance
from qbss_pin.simulation.engine import simulate
from qbss_pin.simulation.loop import _Loop
from qbss_pin.simulation.options import SimulationOptions

HORIZON = 20.0


def main() -> dict[str, float]:
    cell = CooperativeCell.default()
    plant = CooperativePlant(cell, PaperDisturbance())
    trajectory = Lemniscate()
    x0 = trajectory.evaluate(0.0)[0] + np.array([0.05, -0.05, 0.0])
    y0 = plant.initial_state(x0)

    results: dict[str, float] = {}
    runs = (
        (
            "continuous",
            TaskSpacePID(cell, trajectory, k_internal=100.0),
            SimulationOptions(t_final=HORIZON),
        ),
        (
            "sampled_1khz",
            TaskSpacePID(cell, trajectory, k_internal=0.3),
            SimulationOptions(t_final=HORIZON, mode="sampled", rate=1000.0),
        ),
    )
    print(f"simulation benchmark (default cell, PID baseline, {HORIZON:g} s, paper disturbance)")
    for label, controller, options in runs:
        simulate(
            plant,
            controller,
            y0,
            SimulationOptions(t_final=0.05, mode=options.mode, rate=options.rate),
        )
        result = simulate(plant, controller, y0, options)
        wall = result.metadata["wall_time_s"]
        rtf = HORIZON / wall
        error = result.position_error[len(result.t) // 2 :, :2]
        rms = float(np.sqrt(np.mean(np.sum(error**2, axis=1))))
        target = 5.0 if label == "continuous" else 3.0
        print(
            f"  {label:13s}: wall {wall:6.2f} s, real-time factor {rtf:5.1f}x "
            f"(target >= {target:g}x: {'met' if rtf >= target else 'NOT met'}), "
            f"{result.metadata['rhs_evaluations']} right-hand sides, "
            f"RMS error last half {rms * 1e3:.2f} mm, "
            f"closure <= {result.closure_residual.max():.1e}"
        )
        results[f"{label}_wall_s"] = wall
        results[f"{label}_real_time_factor"] = rtf

    # Right-hand side against the Pinocchio-call floor (same state, same process).
    controller = runs[0][1]
    loop = _Loop(plant, controller, SimulationOptions())
    Y = np.concatenate([y0, np.zeros(controller.n_states)])
    Y[3:6] = [0.2, -0.1, 0.3]
    q = cell.ik(Y[:3])
    qd = cell.joint_velocities(Y[:3], Y[3:6], q)
    v = plant.resistance * y0[6:12]

    times = interleaved_best_times(
        {
            "floor": forward_dynamics_floor(cell, q, qd),
            "plant": lambda: plant.state_derivative(0.3, Y[:12], v),
            "loop": lambda: loop.rhs(0.3, Y),
        }
    )
    t_floor, t_plant, t_loop = times["floor"], times["plant"], times["loop"]
    print(f"  Pinocchio-call floor            : {t_floor * 1e6:6.2f} us")
    print(
        f"  plant right-hand side           : {t_plant * 1e6:6.2f} us = "
        f"{t_plant / t_floor:4.2f}x floor "
        f"(target <= 2x: {'met' if t_plant <= 2 * t_floor else 'NOT met'})"
    )
    print(
        f"  plant + PID loop right-hand side: {t_loop * 1e6:6.2f} us = "
        f"{t_loop / t_floor:4.2f}x floor "
        f"(target <= 2x: {'met' if t_loop <= 2 * t_floor else 'NOT met'})"
    )
    results.update(floor_us=t_floor * 1e6, plant_rhs_us=t_plant * 1e6, loop_rhs_us=t_loop * 1e6)
    return results


if __name__ == "__main__":
    main()
