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
