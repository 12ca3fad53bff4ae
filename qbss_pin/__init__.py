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

from importlib.metadata import PackageNotFoundError, version

from .cooperative_cell import CooperativeCell, ObjectSpaceDynamics
from .errors import (
    ModelError,
    ParameterError,
    QbssPinError,
    SingularConfigurationError,
    UnreachablePoseError,
)
from .motor import DCMotor
from .qbss import QBSSBasis, QBSSParameters
from .rigid_object import RigidObject

try:
    __version__ = version("qbss_pin")
except PackageNotFoundError:  # running from a source tree without installation
    __version__ = "0.0.0+source"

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
