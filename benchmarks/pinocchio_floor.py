"""The Pinocchio-call floor of the closed-chain dynamics, shared by the benchmarks.

The nine bare Pinocchio calls :meth:`CooperativeCell.chain_terms` made per evaluation before
round 14 of docs/performance.md (it makes six on the planar cells now: the end effectors'
drifts are in closed form), at one state; the unit stays these nine calls, so that figures of
every round compare. A benchmark times them in the same run as the code it compares with
them, interleaved (:func:`interleaved_best_times`), so that a slow spell of the shared host
hits both.
"""

from __future__ import annotations

import timeit
from collections.abc import Callable

import numpy as np
import pinocchio as pin

from qbss_pin import CooperativeCell

LWA = pin.ReferenceFrame.LOCAL_WORLD_ALIGNED


def forward_dynamics_floor(
    cell: CooperativeCell, q: np.ndarray, qd: np.ndarray
) -> Callable[[], None]:
    """A callable making the bare Pinocchio calls of one closed-chain evaluation."""
    model, data = cell.model, cell.data
    f1, f2 = cell.ee_frame_ids
    zeros = np.zeros(6)

    def floor() -> None:
        pin.computeJointJacobians(model, data, q)
        pin.getFrameJacobian(model, data, f1, LWA)
        pin.getFrameJacobian(model, data, f2, LWA)
        pin.forwardKinematics(model, data, q, qd, zeros)
        _ = pin.getFrameClassicalAcceleration(model, data, f1, LWA).vector
        _ = pin.getFrameClassicalAcceleration(model, data, f2, LWA).vector
        pin.crba(model, data, q)
        pin.nonLinearEffects(model, data, q, qd)

    return floor


def interleaved_best_times(
    functions: dict[str, Callable[[], object]], number: int = 2000, rounds: int = 9
) -> dict[str, float]:
    """Best mean time per call [s] of each function, timed in alternation.

    Each round times every function once (``number`` calls); the best round of each is kept.
    A ratio of two of them is then measured under the same conditions of the host.
    """
    for fn in functions.values():
        fn()  # warm-up
    best = dict.fromkeys(functions, float("inf"))
    for _ in range(rounds):
        for name, fn in functions.items():
            best[name] = min(best[name], timeit.timeit(fn, number=number) / number)
    return best


#: The floor on the day of docs/performance.md's round-3 ``make bench`` (2026-12-13) [us].
REFERENCE_FLOOR_US = 5.0


def host_floor_us() -> float:
    """The floor on this host now [us]: best of 9 rounds at the default cell's start pose.

    The real-time factors of a run scale about inversely with it, so a benchmark prints it
    beside them to tell a slower host from slower code.
    """
    cell = CooperativeCell.default()
    q = cell.ik(np.array([0.0, 1.65, 0.0]))
    floor = forward_dynamics_floor(cell, q, np.full(6, 0.1))
    return interleaved_best_times({"floor": floor})["floor"] * 1e6
