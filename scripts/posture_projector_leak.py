"""The posture projector's leak (docs/spatial-cells-design.md, section 10): kinematic vs dynamic.

Run: ``python scripts/posture_projector_leak.py [--horizon 0.3]`` (about 1-2 minutes on a
2-core machine).

The Panda pair (`panda-pair-spatial`, seven joints per arm) follows the design's path (the
lemniscate (85), amplitudes 0.15 m, in the plane tilted 0.5 rad about x, +-15 deg turns),
sampled at 1 kHz with one sample of delay, the disturbance (84) on every joint, the digital
internal-wrench law and ``full-filtered`` (adaptation off, to compare the projectors alone),
from self-motion joints 0.3 and -0.2 rad off their home so that the posture task works. Twice:
with the controller's kinematic posture projector ``N_i = I - pinv(J_i) J_i`` (computable from
the encoders), and with the dynamically consistent ``I - Jbar_i J_i``,
``Jbar_i = Mbar_i^-1 J_i^T (J_i Mbar_i^-1 J_i^T)^-1`` from the model's inertia (what a
controller cannot compute without the plant's ``M``; here only to measure against). For each
posture gain ``(K_N [V/rad], D_N [V s/rad])`` it prints, along the kinematic run:

- the object wrench of the posture voltages, ``||J_o^T Jbar_e^T v_posture||``, against the
  commanded task wrench ``||u||`` (``J_o^T Jbar_e^T J_e^T G^+ u = u``);
- the same against task voltages of the same norm (the static measure of section 10);
- the internal wrench the posture voltages would hold in steady state,
  ``b ||E P dF/dtau v_posture||`` [N, N m] (the force loop absorbs it);

and for both runs the RMS position and rotation errors after 0.1 s, the largest internal
force and moment after 0.1 s, the self-motion joints' distance to home at the end, and the
largest gap in the object position between the two runs.
"""

from __future__ import annotations

import argparse
import warnings

import numpy as np

import qbss_pin as qp
from qbss_pin.control.internal_force import DigitalInternalWrenchLaw
from qbss_pin.control.spatial_adaptive_controller import SpatialFilteredErrorController
from qbss_pin.control.spatial_trajectories import SpatialLemniscate
from qbss_pin.model.spatial_arm import pose_placement
from qbss_pin.model.spatial_cell_description import load_spatial_cell_description
from qbss_pin.plant.spatial_plant import SpatialPlant

RATE = 1000.0  # [Hz]
GAINS = ((5.0, 1.0), (50.0, 5.0))  # (K_N [V/rad], D_N [V s/rad])


class DynamicallyConsistentPosture(SpatialFilteredErrorController):
    """``full-filtered`` with the posture term through ``I - Jbar_i J_i`` (the model's inertia)."""

    def posture_voltages(self, meas):
        """``blkdiag(N_1, N_2)^T v_0`` with ``N_i = I - Jbar_i J_i`` [V]."""
        out = np.zeros(self.cell.nq)
        v0 = -self.posture_gain * (meas.q - self._home) - self.posture_damping * meas.qd
        M_inv = self.cell._terms(meas.q, np.zeros(self.cell.nq)).M_inv
        for J, s in zip(meas.J, self.cell.arm_slices, strict=True):
            Minv = M_inv[s, s]
            J_bar = Minv @ J.T @ np.linalg.inv(J @ Minv @ J.T)
            out[s] = (np.eye(J.shape[1]) - J_bar @ J).T @ v0[s]
        return out


def run(cls, described, cell, path, horizon, K_N, D_N):
    """One sampled run; returns the result and the controller."""
    plant = SpatialPlant(
        cell, disturbance=qp.PaperDisturbance(arm_joints=cell.arm_sizes), voltage_limit=48.0
    )
    with warnings.catch_warnings():
        warnings.simplefilter("ignore", qp.GainConditionWarning)
        gains = qp.ControlGains(k_v=45.0, mu=80.0)
    law = DigitalInternalWrenchLaw.design(cell, RATE, 1, voltage_limit=48.0)
    controller = cls(
        cell, path, qp.Regressor(qp.QBSSBasis(N=10), time_scale=20.0), gains=gains,
        adaptation_gain=0.0, internal_force_law=law, posture_gain=K_N, posture_damping=D_N,
    )  # fmt: skip
    p0 = pose_placement(path.evaluate(0.0)[0])
    home = plant.initial_state(p0)[plant.SELF_MOTION]
    y0 = plant.initial_state(p0, self_motion=home + np.array([0.3, -0.2]))
    options = qp.SimulationOptions(
        t_final=horizon, mode="sampled", rate=RATE, delay_samples=1, substep=1e-3,
        output_rate=200.0,
    )  # fmt: skip
    return qp.simulate(plant, controller, y0, options), controller


def leaks(cell, result):
    """Per record: posture wrench / ||u||, the same-norm ratio, the steady internal wrench."""
    b = cell.motors[0].joint_torque_per_ampere / cell.motors[0].resistance
    out = []
    for k in range(len(result)):
        q, pose = result.q[k], pose_placement(result.x_o[k])
        J_e = cell.jacobian_ee_in_world(q)
        u, F_Ic = result.signals["u"][k], result.signals["F_Ic"][k]
        v_task = J_e.T @ cell.grasp_matrix_pinv(pose) @ u
        v_posture = result.voltage_commands[k] - J_e.T @ F_Ic - v_task  # (17) taken off
        wrench = np.linalg.norm(cell.object_wrench_of_torques(q, v_posture, pose))
        same_norm = (wrench / max(np.linalg.norm(v_posture), 1e-300)) / (
            np.linalg.norm(u) / np.linalg.norm(v_task)
        )
        _, dF = cell.torque_sensitivity(pose, q)
        internal = b * np.linalg.norm((cell.internal_wrench_projector(pose) @ dF @ v_posture)[:6])
        out.append((wrench / np.linalg.norm(u), same_norm, internal))
    return np.array(out)


def summary(cell, result, controller):
    """RMS errors and internal wrench after 0.1 s, self-motion distance to home at the end."""
    late = result.t >= 0.1
    e = result.signals["pose_error"][late]
    joints = [s.start + j for s, j in zip(cell.arm_slices, cell.self_motion_joints, strict=True)]
    return (
        f"RMS position error {1e3 * np.sqrt(np.mean(np.sum(e[:, :3] ** 2, 1))):.3f} mm, "
        f"rotation {np.degrees(np.sqrt(np.mean(np.sum(e[:, 3:] ** 2, 1)))):.4f} deg, "
        f"max |f_1| {np.abs(result.F_I[late, :3]).max():.3f} N, "
        f"|m_1| {np.abs(result.F_I[late, 3:6]).max():.4f} N m, self-motion joints off home "
        f"at the end {np.round(result.q[-1][joints] - controller._home[joints], 4).tolist()} rad"
    )


def main() -> None:
    """Both runs for each posture gain, and the figures."""
    parser = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    parser.add_argument("--horizon", type=float, default=0.3, help="simulated time [s]")
    args = parser.parse_args()
    described = load_spatial_cell_description("panda-pair-spatial")
    cell = described.build()
    path = SpatialLemniscate(
        center=tuple(described.nominal_pose.translation), amplitude=(0.15, 0.15),
        plane_rotation=(0.5, 0.0, 0.0), rotation=described.nominal_pose.rotation,
    )  # fmt: skip
    for K_N, D_N in GAINS:
        kinematic, c1 = run(SpatialFilteredErrorController, described, cell, path,
                            args.horizon, K_N, D_N)  # fmt: skip
        dynamic, c2 = run(DynamicallyConsistentPosture, described, cell, path,
                          args.horizon, K_N, D_N)  # fmt: skip
        ratio, same, internal = leaks(cell, kinematic).T
        gap = 1e3 * np.abs(kinematic.x_o[:, :3] - dynamic.x_o[:, :3]).max()
        print(f"K_N = {K_N:g} V/rad, D_N = {D_N:g} V s/rad:")
        print(f"  kinematic projector: object wrench of the posture voltages / ||u||: median "
              f"{np.median(ratio):.2%}, max {ratio.max():.2%}; against task voltages of the "
              f"same norm: median {np.median(same):.2%}, max {same.max():.2%}; steady internal "
              f"wrench up to {internal.max():.3g} N")  # fmt: skip
        print(f"  kinematic: {summary(cell, kinematic, c1)}")
        print(f"  dynamic:   {summary(cell, dynamic, c2)}")
        print(f"  largest gap in the object position between the runs: {gap:.3f} mm")


if __name__ == "__main__":
    main()
