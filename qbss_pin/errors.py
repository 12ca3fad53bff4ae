"""Exceptions raised by qbss_pin.

Every error the package raises on purpose derives from :class:`QbssPinError`, so a
caller can catch the package's own failures without catching programming errors.
Messages name the culprit (parameter, file, arm, time) and, where there is one, the
valid range or the valid choices.
"""

from __future__ import annotations


class QbssPinError(Exception):
    """Base class of every error raised on purpose by qbss_pin."""


class ParameterError(QbssPinError, ValueError):
    """A parameter is out of its valid range or of the wrong type.

    The message names the parameter, the value received and the valid range.
    """


class ModelError(QbssPinError):
    """A robot description (URDF) cannot be used as a planar 3-DOF arm."""


class UnreachablePoseError(QbssPinError, ValueError):
    """An object or end-effector pose lies outside an arm's workspace.

    Attributes:
        arm: The arm (1 or 2) that cannot reach the pose.
        shortfall: How far the pose lies outside the reachable annulus [m].
    """

    def __init__(self, message: str, arm: int, shortfall: float) -> None:
        super().__init__(message)
        self.arm = arm
        self.shortfall = shortfall


class CellDescriptionError(QbssPinError, ValueError):
    """A cell description file (TOML) is missing, malformed, or has an invalid entry.

    The message names the file, the key and the valid keys or values.
    """


class WorkspaceError(UnreachablePoseError):
    """The desired path leaves an arm's workspace (checked before a run starts).

    Attributes:
        arm: The arm (1 or 2) that cannot follow the path.
        shortfall: How far the first unreachable pose lies outside the annulus [m].
        time: The first sampled time at which the path is unreachable [s].
    """

    def __init__(self, message: str, arm: int, shortfall: float, time: float) -> None:
        super().__init__(message, arm=arm, shortfall=shortfall)
        self.time = time


class SingularConfigurationError(QbssPinError):
    """An arm Jacobian is singular (or numerically so) where it must be inverted.

    Attributes:
        arm: The arm (1 or 2) whose Jacobian is singular.
        condition_number: The 2-norm condition number found.
    """

    def __init__(self, message: str, arm: int, condition_number: float) -> None:
        super().__init__(message)
        self.arm = arm
        self.condition_number = condition_number


class SimulationError(QbssPinError):
    """A simulation stopped before its final time.

    The message says what went wrong and when. Attributes:

    Attributes:
        time: Simulated time at which the failure was detected [s].
        quantity: The quantity that failed (e.g. ``"currents"``, ``"object twist"``).
        result: The partial :class:`~qbss_pin.simulation.result.SimulationResult` up to the failure
            (saveable), or ``None`` if nothing was recorded.
    """

    kind = "simulation"

    def __init__(self, message: str, time: float, quantity: str, result: object = None) -> None:
        super().__init__(message)
        self.time = time
        self.quantity = quantity
        self.result = result


class NonFiniteStateError(SimulationError):
    """A state or a derivative became NaN or infinite."""

    kind = "non-finite"


class DivergenceError(SimulationError):
    """A state left the bounds of :class:`~qbss_pin.simulation.options.DivergenceLimits`."""

    kind = "divergence"


class LoopClosureError(SimulationError):
    """The closed chain could not be kept closed (pose unreachable or closure residual lost)."""

    kind = "loop-closure"


class SingularityError(SimulationError):
    """An arm came too close to a singular configuration."""

    kind = "singularity"


class IntegrationError(SimulationError):
    """The ODE solver gave up (step size underflow, too many failed steps)."""

    kind = "integration"


class ViewerError(QbssPinError):
    """The Meshcat viewer could not be started or used."""
