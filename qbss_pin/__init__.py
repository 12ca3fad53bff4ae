"""qbss_pin: cooperative planar manipulators on Pinocchio, controlled with q-BSS adaptation.

The package implements Izadbakhsh, Deylami and Khorashadizadeh, "Observer-based versus
non-observer based adaptive control of electrically driven cooperative manipulators using
the q-analogue of the Bernstein-Schurer-Stancu operator as uncertainty approximator".

Main entry points:

- :class:`CooperativeCell`: two planar 3R arms from URDF holding one rigid object; closed-
  chain kinematics, grasp matrix, internal forces, object-space dynamics, forward dynamics.
- :class:`QBSSBasis`: the q-BSS basis (7), its exact derivative and the operator (1).
- :class:`DCMotor`, :class:`RigidObject`: validated parameter records.
"""

from __future__ import annotations

from qbss_pin._version import __version__
from qbss_pin.approximation.qbss import QBSSBasis, QBSSParameters
from qbss_pin.errors import (
    ModelError,
    ParameterError,
    QbssPinError,
    SingularConfigurationError,
    UnreachablePoseError,
)
from qbss_pin.model.cooperative_cell import CooperativeCell, ObjectSpaceDynamics
from qbss_pin.model.motor import DCMotor
from qbss_pin.model.rigid_object import RigidObject

__all__ = [
    "CooperativeCell",
    "DCMotor",
    "ModelError",
    "ObjectSpaceDynamics",
    "ParameterError",
    "QBSSBasis",
    "QBSSParameters",
    "QbssPinError",
    "RigidObject",
    "SingularConfigurationError",
    "UnreachablePoseError",
    "__version__",
]
