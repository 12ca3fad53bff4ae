"""Benchmark: the cell's dynamics and the simulation right-hand sides against Pinocchio.

Prints the time per call and its ratio to the bare Pinocchio calls each function makes,
timed in the same run, interleaved (the "Pinocchio-call floor", :mod:`pinocchio_floor`). Targets:
forward_dynamics given q within 2x its floor and object_space_dynamics within 3x of its own
(issue 17: the public calls through the engine's compiled algebra); the plant right-hand side
(``CooperativePlant.state_derivative``) and the closed-loop right-hand sides (``_Loop.rhs``:
plant + task-space PID, and plant + each of the paper's controllers) within 2x the floor of
``chain_terms`` (issue 8). The closed loop adds the controller law, the voltage map (17) and
the armature circuits to the plant; the shipped controllers run it as one compiled call
(:mod:`qbss_pin.simulation.kernels.loop`), and the general path through ``evaluate`` is printed
beside it.
The targets are for one evaluation at a time the run has seen (how about three quarters of a
paper run's evaluations come: Newton iterations and Jacobian columns repeat a time); the cost
at a new time, where the reference, the regressor and the disturbance are evaluated as well,
is printed after them.

Run: ``python benchmarks/bench_cell.py`` (or ``make bench``).
"""

from __future__ import annotations

import itertools

import numpy as np
import pinocchio as pin
from pinocchio_floor import forward_dynamics_floor, interleaved_best_times

from qbss_pin import CooperativeCell
from qbss_pin.control.pd_controller import TaskSpacePID
from qbss_pin.control.trajectories import Lemniscate
from qbss_pin.plant.cooperative_plant import CooperativePlant
from qbss_pin.plant.disturbance import PaperDisturbance
from qbss_pin.simulation.loop import _Loop
from qbss_pin.simulation.options import SimulationOptions
from qbss_pin.studies.builders import build_controller
from qbss_pin.studies.scenario import load_scenario

LWA = pin.ReferenceFrame.LOCAL_WORLD_ALIGNED
PAPER_CONTROLLERS = ("full", "observer", "full-filtered")


def main() -> dict[str, float]:
    cell = CooperativeCell.default()
    model, data = cell.model, cell.data
    f1, f2 = cell.ee_frame_ids
    x = np.array([-0.2768, 1.60, 0.05])
    xd = np.array([0.3, -0.2, 0.4])
    q = cell.ik(x)
    qd = cell.joint_velocities(x, xd, q)
    tau = cell.holding_torques(x, q)

    floor_forward_dynamics = forward_dynamics_floor(cell, q, qd)

    def floor_object_space_dynamics() -> None:
        pin.computeJointJacobians(model, data, q)
        pin.getFrameJacobian(model, data, f1, LWA)
        pin.getFrameJacobian(model, data, f2, LWA)
        pin.crba(model, data, q)
        pin.computeCoriolisMatrix(model, data, q, qd)
        pin.computeGeneralizedGravity(model, data, q)
        pin.computeJointJacobiansTimeVariation(model, data, q, qd)
        pin.getFrameJacobianTimeVariation(model, data, f1, LWA)
        pin.getFrameJacobianTimeVariation(model, data, f2, LWA)

    # the right-hand sides of the simulation (same state, PID baseline with K_I = 100)
    plant = CooperativePlant(cell, PaperDisturbance())
    controller = TaskSpacePID(cell, Lemniscate(), k_internal=100.0)
    loop = _Loop(plant, controller, SimulationOptions())
    Y = np.concatenate([plant.initial_state(x), np.zeros(controller.n_states)])
    Y[3:6] = xd
    v = plant.resistance * Y[6:12]

    # the paper's controllers (paper scenario) at the same plant state, weights off zero
    paper_loops = {}
    rng = np.random.default_rng(0)
    for name in PAPER_CONTROLLERS:
        adaptive = build_controller(name, load_scenario("paper"), cell)
        Y_a = np.concatenate([Y[:12], rng.normal(scale=0.05, size=adaptive.n_states)])
        paper_loops[name] = (_Loop(plant, adaptive, SimulationOptions()), Y_a)
    loop_functions = {
        f"loop_rhs_{name}_us": (lambda lp=lp, Ya=Ya: lp.rhs(0.3, Ya))
        for name, (lp, Ya) in paper_loops.items()
    }
    # at a new time the reference, the regressor and the disturbance are evaluated too
    # (26-28 % of the evaluations of a paper run; the others repeat a time)
    new_times = itertools.count()
    lp_full, Y_full = paper_loops["full"]
    loop_functions["loop_rhs_full_new_time_us"] = lambda: lp_full.rhs(
        0.3 + 1e-9 * next(new_times), Y_full
    )
    loop_functions["loop_rhs_new_time_us"] = lambda: loop.rhs(0.3 + 1e-9 * next(new_times), Y)

    times = interleaved_best_times(
        {
            "plant_rhs_us": lambda: plant.state_derivative(0.3, Y[:12], v),
            "loop_rhs_us": lambda: loop.rhs(0.3, Y),
            "loop_rhs_general_us": lambda: loop._evaluated_rate(0.3, Y),
            **loop_functions,
            "forward_dynamics_us": lambda: cell.forward_dynamics(x, xd, tau, q=q),
            "forward_dynamics_floor_us": floor_forward_dynamics,
            "object_space_dynamics_us": lambda: cell.object_space_dynamics(x, xd, q),
            "object_space_dynamics_floor_us": floor_object_space_dynamics,
            "ik_us": lambda: cell.ik(x),
        }
    )
    results = {name: seconds * 1e6 for name, seconds in times.items()}
    fd_ratio = results["forward_dynamics_us"] / results["forward_dynamics_floor_us"]
    osd_ratio = results["object_space_dynamics_us"] / results["object_space_dynamics_floor_us"]
    print("cell benchmark (default cell, motors on, one state, best of 9 interleaved rounds)")
    print(
        f"  forward_dynamics (given q) : {results['forward_dynamics_us']:7.2f} us/call, "
        f"floor {results['forward_dynamics_floor_us']:6.2f} us, ratio {fd_ratio:4.2f}x "
        f"(target <= 2x: {'met' if fd_ratio <= 2 else 'NOT met'})"
    )
    print(
        f"  object_space_dynamics      : {results['object_space_dynamics_us']:7.2f} us/call, "
        f"floor {results['object_space_dynamics_floor_us']:6.2f} us, ratio {osd_ratio:4.2f}x "
        f"(target <= 3x: {'met' if osd_ratio <= 3 else 'NOT met'})"
    )
    print(f"  ik (both arms, closed form): {results['ik_us']:7.2f} us/call")
    floor = results["forward_dynamics_floor_us"]
    rows = [
        ("plant_rhs_us", "plant right-hand side", True),
        ("loop_rhs_us", "plant + PID right-hand side", True),
        ("loop_rhs_general_us", "plant + PID, general path", False),
    ]
    rows += [(f"loop_rhs_{n}_us", f"plant + {n} right-hand side", True) for n in paper_loops]
    rows += [
        ("loop_rhs_new_time_us", "plant + PID, at a new time", False),
        ("loop_rhs_full_new_time_us", "plant + full, at a new time", False),
    ]
    for key, label, targeted in rows:
        ratio = results[key] / floor
        results[key.replace("_us", "_ratio")] = ratio
        verdict = f" (target <= 2x: {'met' if ratio <= 2 else 'NOT met'})" if targeted else ""
        print(
            f"  {label:38s}: {results[key]:7.2f} us/call, floor {floor:6.2f} us, ratio "
            f"{ratio:4.2f}x{verdict}"
        )
    compiled = all(lp._rate is not None for lp, _ in paper_loops.values()) and loop._rate
    print(f"  (compiled loop laws in use: {'yes' if compiled else 'NO'})")
    return results


if __name__ == "__main__":
    main()
