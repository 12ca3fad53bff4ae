"""What a controller may read: encoders, wrist force sensors, a velocity sensor, with noise.

A controller never calls the plant's dynamics: it reads :class:`Measurements`, which the
plant makes from its true state and, optionally, :class:`SensorNoise`.
"""

from __future__ import annotations

import math
from dataclasses import dataclass
from typing import NamedTuple

import numpy as np
from numpy.typing import NDArray

from qbss_pin.errors import ParameterError
from qbss_pin.utils.arguments import checked_arguments

Array = NDArray[np.float64]


@checked_arguments
@dataclass(frozen=True)
class SensorNoise:
    """Sensor imperfections: Gaussian noise at ``rate``, a force bias, encoder quantisation.

    The noise sample ``k`` applies on ``[k / rate, (k + 1) / rate)`` and is drawn from a
    generator seeded with ``seed``, so a run is repeatable and the ODE right-hand side stays a
    deterministic function of time.

    The wrist force/torque reading is ``F_I + n_F + force_bias``: the true internal force,
    the noise (``force_std``) and a constant bias, both in the components of ``F_I``
    (arm 1 ``f_x, f_y, m_z``, then arm 2). The encoders read
    ``round((q + n_q) / delta) delta`` with ``delta = 2 pi / encoder_counts_per_rev``: the
    noisy joint angle (``joint_angle_std``) rounded to the nearest count of an encoder that
    counts ``encoder_counts_per_rev`` per **joint** revolution (a motor-side encoder of ``c``
    counts behind a gear ``q = r theta_m`` gives ``c / r`` counts per joint revolution). The
    measured object pose and the Jacobians are then the forward kinematics of the quantised
    angles, as with encoder noise.

    Attributes:
        joint_angle_std: Encoder noise [rad] (the measured object pose is the forward
            kinematics of the noisy encoders).
        twist_std: Object-twist sensor noise [m/s, rad/s].
        force_std: Wrist force/torque sensor noise [N, N m].
        rate: Rate at which a new noise sample is drawn [Hz].
        seed: Seed of the noise generator.
        force_bias: Constant bias of the wrist force/torque readings (6,) [N, N, N m] (arm 1,
            then arm 2), or one number for all six components; zero for none.
        encoder_counts_per_rev: Encoder counts per joint revolution (an integer); 0 for
            exact encoders.

    Examples:
        >>> import qbss_pin as qp
        >>> noise = qp.SensorNoise(force_std=0.1, rate=1000.0, seed=1)  # [N, N m], [Hz]
        >>> noise.enabled
        True
        >>> cell = qp.build_cell(qp.load_scenario("paper"))
        >>> plant = qp.CooperativePlant(cell, sensor_noise=noise)
        >>> y = plant.initial_state([0.0, 1.65, 0.0])
        >>> mech = plant.mechanics(0.0, y)
        >>> a = plant.measure(0.0, y, mech).F_I  # true F_I = 0 plus noise [N, N, N m]
        >>> b = plant.measure(0.0005, y, mech).F_I  # within the same 1 ms sample
        >>> c = plant.measure(0.0015, y, mech).F_I  # the next sample
        >>> bool((a == b).all()), bool((a == c).any()), bool(abs(a).max() > 0)
        (True, False, True)
    """

    joint_angle_std: float = 0.0
    twist_std: float = 0.0
    force_std: float = 0.0
    rate: float = 1000.0
    seed: int = 0
    force_bias: float | tuple[float, ...] = 0.0
    encoder_counts_per_rev: int = 0

    def __post_init__(self) -> None:
        """Validate the standard deviations, the rate, the bias and the encoder counts."""
        for name in ("joint_angle_std", "twist_std", "force_std"):
            value = getattr(self, name)
            if not (isinstance(value, (int, float)) and math.isfinite(value) and value >= 0):
                raise ParameterError(f"SensorNoise.{name} = {value!r}: must be finite and >= 0")
        if not (isinstance(self.rate, (int, float)) and math.isfinite(self.rate) and self.rate > 0):
            raise ParameterError(f"SensorNoise.rate = {self.rate!r} [Hz]: must be finite and > 0")
        bias = self.force_bias
        numbers = list(bias) if isinstance(bias, (tuple, list, np.ndarray)) else [bias]
        if (
            len(numbers) not in (1, 6)
            or any(isinstance(b, bool) or not isinstance(b, (int, float, np.floating))
                   for b in numbers)
            or not all(math.isfinite(b) for b in numbers)
        ):  # fmt: skip
            raise ParameterError(
                f"SensorNoise.force_bias = {bias!r} [N, N, N m]: must be one finite number or "
                "six (arm 1 f_x, f_y, m_z, then arm 2)"
            )
        if len(numbers) == 6:  # frozen: normalise a list or an array to a tuple of floats
            object.__setattr__(self, "force_bias", tuple(float(b) for b in numbers))
        counts = self.encoder_counts_per_rev
        if isinstance(counts, bool) or not isinstance(counts, (int, np.integer)) or counts < 0:
            raise ParameterError(
                f"SensorNoise.encoder_counts_per_rev = {counts!r}: must be an integer >= 0 "
                "(counts per joint revolution; 0 for exact encoders)"
            )

    @property
    def random(self) -> bool:
        """Whether random noise (a nonzero standard deviation) is applied."""
        return self.joint_angle_std > 0 or self.twist_std > 0 or self.force_std > 0

    @property
    def enabled(self) -> bool:
        """Whether the measurements differ from the true state (noise, bias or quantisation)."""
        return self.random or self.biased or self.encoder_counts_per_rev > 0

    @property
    def biased(self) -> bool:
        """Whether the force readings carry a nonzero bias."""
        return bool(np.any(self.force_bias_vector != 0.0))

    @property
    def force_bias_vector(self) -> Array:
        """The bias (6,) [N, N, N m] added to the internal-force reading ``F_I``."""
        return np.broadcast_to(np.asarray(self.force_bias, dtype=float), (6,)).copy()

    @property
    def encoder_resolution(self) -> float:
        """One encoder count [rad] (``2 pi / encoder_counts_per_rev``); 0 for exact encoders."""
        counts = self.encoder_counts_per_rev
        return 2.0 * math.pi / counts if counts > 0 else 0.0

    def quantise(self, q: Array) -> Array:
        """Joint angles ``q`` [rad] rounded to the nearest encoder count (unchanged if exact)."""
        delta = self.encoder_resolution
        return q if delta == 0.0 else np.round(q / delta) * delta


class Measurements(NamedTuple):
    """What a controller may read at time ``t``.

    Attributes:
        t: Time [s].
        x_o: Object pose from the forward kinematics of the encoders [m, m, rad].
        xd_o: Object twist [m/s, m/s, rad/s] (only full-state controllers may use it).
        q: Joint angles from the encoders [rad] (6,).
        qd: Joint rates [rad/s] (6,).
        F_I: Internal force from the wrist force sensors [N, N, N m] (6,).
        currents: Armature currents [A] (6,).
        J: Planar end-effector Jacobian blocks (2, 3, 3) at the measured joint angles (the
            kinematics a controller computes from its encoders) [m/rad in the position
            rows, dimensionless in the orientation row].

    Examples:
        >>> import numpy as np
        >>> import qbss_pin as qp
        >>> plant = qp.CooperativePlant(qp.build_cell(qp.load_scenario("paper")))
        >>> y = plant.initial_state([0.0, 1.65, 0.0])
        >>> meas = plant.measure(0.0, y, plant.mechanics(0.0, y))
        >>> meas.x_o.tolist(), meas.q.shape, meas.J.shape  # [m, m, rad]; [rad]; two arm Jacobians
        ([0.0, 1.65, 0.0], (6,), (2, 3, 3))
        >>> bool(np.allclose(meas.F_I, 0.0))  # holding currents: no internal force [N, N, N m]
        True
    """

    t: float
    x_o: Array
    xd_o: Array
    q: Array
    qd: Array
    F_I: Array
    currents: Array
    J: Array


class SpatialMeasurements(NamedTuple):
    """What a controller of a spatial cell may read at time ``t`` (``k`` task axes, ``n`` joints).

    Attributes:
        t: Time [s].
        pose: Object pose ``[p (3), quaternion (x, y, z, w)]`` (7,) [m, 1], from the forward
            kinematics of the encoders (through arm 1).
        twist: Object twist ``[v; w]`` (k,) [m/s, rad/s], world axes (only full-state
            controllers may use it).
        q: Joint angles from the encoders (n,) [rad], arm-major.
        qd: Joint rates (n,) [rad/s].
        F: Grasp wrenches from the wrist force/torque sensors (2k,) [N, N m], world axes.
        F_I: Their internal part ``(I - G^+ G) F`` (2k,) [N, N m] (Moore-Penrose,
            docs/spatial-cells-design.md section 4).
        currents: Armature currents (n,) [A].
        J: The arms' end-effector Jacobians ``(J_1 (k x n_1), J_2 (k x n_2))`` at the
            measured angles, world-aligned [m/rad in the linear rows, 1 in the angular ones].

    Examples:
        >>> import numpy as np
        >>> from qbss_pin.model.spatial_cell_description import load_spatial_cell_description
        >>> from qbss_pin.plant.spatial_plant import SpatialPlant
        >>> described = load_spatial_cell_description("ur5-pair-spatial")
        >>> plant = SpatialPlant(described.build())
        >>> y = plant.initial_state(described.nominal_pose)  # at rest, holding currents
        >>> meas = plant.measure(0.0, y, plant.mechanics(0.0, y))
        >>> meas.pose.shape, meas.F_I.shape, [J.shape for J in meas.J]  # [m, 1], [N, N m]
        ((7,), (12,), [(6, 6), (6, 6)])
        >>> bool(np.abs(meas.F_I).max() < 1e-9)  # held without squeezing [N, N m]
        True
    """

    t: float
    pose: Array
    twist: Array
    q: Array
    qd: Array
    F: Array
    F_I: Array
    currents: Array
    J: tuple[Array, Array]
