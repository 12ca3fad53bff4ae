"""Exceptions raised by qbss_pin.

Every error the package raises on purpose derives from :class:`QbssPinError`, so a
caller can catch the package's own failures without catching programming errors.
Messages name the culprit (parameter, file, arm, time) and, where there is one, the
valid range or the valid choices.
"""

from __future__ import annotations


class QbssPinError(Exception):
    """Base class of every error raised on purpose by qbss_pin.

    Examples:
        >>> import qbss_pin as qp
        >>> try:  # one except clause for every error the package raises on purpose
        ...     qp.load_scenario("no-such-scenario")
        ... except qp.QbssPinError as exc:
        ...     print(type(exc).__name__, isinstance(exc, ValueError))
        ScenarioError True
    """


class ParameterError(QbssPinError, ValueError):
    """A parameter is out of its valid range or of the wrong type.

    The message names the parameter, the value received and the valid range.

    Examples:
        >>> import qbss_pin as qp
        >>> try:
        ...     qp.make_approximator("fourier", n_terms=5, width=0.1)
        ... except qp.ParameterError as exc:
        ...     print(exc)
        fourier approximator: unknown parameter(s) width; valid: n_terms
    """


class ArgumentTypeError(ParameterError, TypeError):
    """An argument of a public call is of a type its parameter does not take.

    The message names the call, the parameter, what it takes and what it got (see
    :func:`~qbss_pin.utils.arguments.checked_arguments`). Also a ``TypeError``.
    """


class ModelError(QbssPinError):
    """A robot description (URDF) cannot be used as a planar 3-DOF arm.

    Examples:
        >>> import qbss_pin as qp
        >>> try:
        ...     qp.PlanarArm("missing.urdf")
        ... except qp.ModelError as exc:
        ...     print(exc)
        URDF file not found: missing.urdf
    """


class UnreachablePoseError(QbssPinError, ValueError):
    """An object or end-effector pose lies outside an arm's workspace.

    Attributes:
        arm: The arm (1 or 2) that cannot reach the pose.
        shortfall: How far the pose lies outside the reachable annulus [m].

    Examples:
        >>> import qbss_pin as qp
        >>> cell = qp.build_cell(qp.load_scenario("paper"))
        >>> try:
        ...     cell.ik([0.0, 4.0, 0.0])  # object pose [m, m, rad] far above both arms
        ... except qp.UnreachablePoseError as exc:
        ...     print(exc.arm, round(exc.shortfall, 2))  # shortfall [m]
        1 0.9
    """

    def __init__(self, message: str, arm: int, shortfall: float) -> None:
        super().__init__(message)
        self.arm = arm
        self.shortfall = shortfall


class CellDescriptionError(QbssPinError, ValueError):
    """A cell description file (TOML) is missing, malformed, or has an invalid entry.

    The message names the file, the key and the valid keys or values.

    Examples:
        >>> import qbss_pin as qp
        >>> try:
        ...     qp.load_cell("my-cell")
        ... except qp.CellDescriptionError as exc:
        ...     print(exc)
        unknown cell 'my-cell': not a file, and not one of the shipped cells: ...
    """


class WorkspaceError(UnreachablePoseError):
    """The desired path leaves an arm's workspace (checked before a run starts).

    Attributes:
        arm: The arm (1 or 2) that cannot follow the path.
        shortfall: How far the first unreachable pose lies outside the annulus [m].
        time: The first sampled time at which the path is unreachable [s].

    Examples:
        >>> import qbss_pin as qp
        >>> scenario = qp.load_scenario("paper", ["cell=light", "trajectory.name=paper-printed"])
        >>> try:
        ...     qp.check_workspace(scenario)  # the printed path (85) climbs to y = 2.84 m
        ... except qp.WorkspaceError as exc:
        ...     print(exc.arm, round(exc.time, 2), round(exc.shortfall, 4))  # [s], [m]
        1 0.84 0.0028
    """

    def __init__(self, message: str, arm: int, shortfall: float, time: float) -> None:
        super().__init__(message, arm=arm, shortfall=shortfall)
        self.time = time


class SingularConfigurationError(QbssPinError):
    """An arm Jacobian is singular (or numerically so) where it must be inverted.

    Attributes:
        arm: The arm (1 or 2) whose Jacobian is singular.
        condition_number: The 2-norm condition number found (dimensionless).

    Examples:
        >>> import numpy as np
        >>> import qbss_pin as qp
        >>> cell = qp.build_cell(qp.load_scenario("paper"))
        >>> try:  # every joint at 0 rad: both arms stretched straight
        ...     cell.forward_dynamics([0.0, 1.65, 0.0], np.zeros(3), np.zeros(6), q=np.zeros(6))
        ... except qp.SingularConfigurationError as exc:
        ...     print(exc.arm, exc.condition_number > 1e12)
        1 True
    """

    def __init__(self, message: str, arm: int, condition_number: float) -> None:
        super().__init__(message)
        self.arm = arm
        self.condition_number = condition_number


class SimulationError(QbssPinError):
    """A simulation stopped before its final time.

    The message says what went wrong and when.

    Attributes:
        time: Simulated time at which the failure was detected [s] (a plain ``float``, never
            later than where the solver stopped).
        quantity: The quantity that failed (e.g. ``"currents"``, ``"object twist"``).
        result: The partial :class:`~qbss_pin.simulation.result.SimulationResult` up to the failure
            (saveable), or ``None`` if nothing was recorded.

    Examples:
        >>> import qbss_pin as qp
        >>> scenario = qp.load_scenario("paper")
        >>> cell = qp.build_cell(scenario)
        >>> plant = qp.build_plant(scenario, cell)
        >>> controller = qp.build_controller("observer", scenario, cell)
        >>> y0 = qp.initial_plant_state(scenario, plant)
        >>> slow = qp.DivergenceLimits(max_object_speed=0.05)  # [m/s]
        >>> options = qp.SimulationOptions(t_final=0.5, limits=slow)
        >>> try:
        ...     qp.simulate(plant, controller, y0, options)
        ... except qp.SimulationError as exc:  # any of its subclasses
        ...     error = exc
        >>> type(error).__name__, error.quantity, round(float(error.time), 4)  # time [s]
        ('DivergenceError', 'object speed', 0.0035)
        >>> partial = error.result  # the run up to the failure, saveable
        >>> partial.completed, partial.failure["kind"]
        (False, 'divergence')
    """

    kind = "simulation"

    def __init__(self, message: str, time: float, quantity: str, result: object = None) -> None:
        super().__init__(message)
        self.time = float(time)  # a plain float, whatever the solver's scalar type
        self.quantity = quantity
        self.result = result


class NonFiniteStateError(SimulationError):
    """A state or a derivative became NaN or infinite.

    Examples:
        >>> import numpy as np
        >>> import qbss_pin as qp
        >>> scenario = qp.load_scenario("paper")
        >>> cell = qp.build_cell(scenario)
        >>> plant = qp.build_plant(scenario, cell)
        >>> controller = qp.build_controller("observer", scenario, cell)
        >>> y0 = qp.initial_plant_state(scenario, plant)
        >>> class Broken(qp.Controller):
        ...     name = "broken"
        ...
        ...     def evaluate(self, t, z, meas):
        ...         return np.full(6, np.nan), np.zeros(0)  # NaN voltages
        >>> try:
        ...     qp.simulate(plant, Broken(), y0, qp.SimulationOptions(t_final=0.05))
        ... except qp.NonFiniteStateError as exc:
        ...     print(exc.quantity, exc.time)
        voltages (controller output) 0.0
    """

    kind = "non-finite"


class DivergenceError(SimulationError):
    """A state left the bounds of :class:`~qbss_pin.simulation.options.DivergenceLimits`.

    Examples:
        >>> import qbss_pin as qp
        >>> scenario = qp.load_scenario("paper")
        >>> cell = qp.build_cell(scenario)
        >>> plant = qp.build_plant(scenario, cell)
        >>> controller = qp.build_controller("observer", scenario, cell)
        >>> y0 = qp.initial_plant_state(scenario, plant)
        >>> options = qp.SimulationOptions(t_final=0.5, limits=qp.DivergenceLimits(max_current=1.5))
        >>> try:
        ...     qp.simulate(plant, controller, y0, options)
        ... except qp.DivergenceError as exc:
        ...     print(exc.quantity, exc.result.failure["kind"])
        currents divergence
    """

    kind = "divergence"


class LoopClosureError(SimulationError):
    """The closed chain could not be kept closed (pose unreachable or closure residual lost).

    Examples:
        >>> import qbss_pin as qp
        >>> scenario = qp.load_scenario("paper")
        >>> cell = qp.build_cell(scenario)
        >>> plant = qp.build_plant(scenario, cell)
        >>> controller = qp.build_controller("observer", scenario, cell)
        >>> y0 = qp.initial_plant_state(scenario, plant)
        >>> strict = qp.DivergenceLimits(max_closure_residual=1e-30)  # [m or rad]: below rounding
        >>> options = qp.SimulationOptions(t_final=0.05, limits=strict)
        >>> try:
        ...     qp.simulate(plant, controller, y0, options)
        ... except qp.LoopClosureError as exc:
        ...     print(exc.quantity, exc.time)
        closure residual 0.0
    """

    kind = "loop-closure"


class SingularityError(SimulationError):
    """An arm came too close to a singular configuration.

    Examples:
        >>> import numpy as np
        >>> import qbss_pin as qp
        >>> scenario = qp.load_scenario("paper")
        >>> cell = qp.build_cell(scenario)
        >>> plant = qp.build_plant(scenario, cell)
        >>> controller = qp.build_controller("observer", scenario, cell)
        >>> y0 = qp.initial_plant_state(scenario, plant)
        >>> class FullVoltage(qp.Controller):
        ...     name = "50V"
        ...
        ...     def evaluate(self, t, z, meas):
        ...         return np.full(6, 50.0), np.zeros(0)  # every motor at 50 V, open loop
        >>> try:
        ...     qp.simulate(plant, FullVoltage(), y0, qp.SimulationOptions(t_final=2.0))
        ... except qp.SingularityError as exc:
        ...     print(exc.quantity, round(exc.time, 2))  # time [s]
        arm 1 Jacobian 1.06
    """

    kind = "singularity"


class IntegrationError(SimulationError):
    """The ODE solver gave up (step size underflow, too many failed steps).

    Examples:
        >>> import qbss_pin as qp
        >>> scenario = qp.load_scenario("paper")
        >>> cell = qp.build_cell(scenario)
        >>> plant = qp.build_plant(scenario, cell)
        >>> controller = qp.build_controller("observer", scenario, cell)
        >>> y0 = qp.initial_plant_state(scenario, plant)
        >>> stall = qp.SimulationOptions(t_final=1.0, min_step=0.5)  # every step counts as stalled
        >>> try:
        ...     qp.simulate(plant, controller, y0, stall)
        ... except qp.IntegrationError as exc:
        ...     print(exc.quantity, exc.result.failure["kind"])
        solver integration
    """

    kind = "integration"


class ViewerError(QbssPinError):
    """The Meshcat viewer could not be started or used.

    Examples:
        >>> import pathlib, tempfile
        >>> import qbss_pin as qp
        >>> try:
        ...     qp.write_html({}, pathlib.Path(tempfile.mkdtemp()) / "run.html")
        ... except qp.ViewerError as exc:
        ...     print(exc)
        no results to animate
    """


class UnknownRobotError(ModelError, ValueError):
    """A robot short name is not an installed example-robot-data robot (or the data is missing).

    The message lists the available names.
    """


class SubchainError(ModelError, ValueError):
    """A planar sub-chain of a spatial robot cannot be built as requested.

    Subclasses say why; every message names the robot, the joints, frames or values involved
    and what would be valid.
    """


class UnknownJointError(SubchainError):
    """A joint name is not in the robot (the message lists the robot's joints)."""


class NotRevoluteError(SubchainError):
    """A kept joint is not a one-DoF revolute joint."""


class NotSerialError(SubchainError):
    """The kept joints are not on one serial chain, base to tip."""


class NonParallelAxesError(SubchainError):
    """The kept joints' axes are not parallel or antiparallel (the message gives the angle)."""


class LockOutOfLimitsError(SubchainError):
    """A lock value lies outside the locked joint's position limits."""


class EndEffectorError(SubchainError):
    """The end-effector frame is missing or not moved by the third kept joint."""


class MountError(SubchainError):
    """A sub-chain cannot be mounted in the cell as requested."""


class JointLimitError(QbssPinError, ValueError):
    """A pose needs a joint angle outside the joint's position limits.

    Attributes:
        arm: The arm (1 or 2).
        joint: The joint's name in its URDF.
        value: The angle the pose needs [rad] (the equivalent nearest to the limits).
        lower: The joint's lower position limit [rad].
        upper: The joint's upper position limit [rad].
        time: The first sampled time of the desired path that needs it [s], or ``None``.
    """

    def __init__(
        self,
        message: str,
        arm: int,
        joint: str,
        value: float,
        lower: float,
        upper: float,
        time: float | None = None,
    ) -> None:
        super().__init__(message)
        self.arm = arm
        self.joint = joint
        self.value = value
        self.lower = lower
        self.upper = upper
        self.time = time
