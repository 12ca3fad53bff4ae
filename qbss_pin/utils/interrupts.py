"""Telling a Ctrl-C apart from an error when it lands in a compiled kernel's call.

Python raises ``KeyboardInterrupt`` in whatever Python code runs when the signal is
handled, and a Numba kernel that returns arrays runs some (it looks up the ``ndarray``
class through ``numba.core.serialize._numba_unpickle`` to box each array). A Ctrl-C handled
there does not come out as ``KeyboardInterrupt``: the kernel returns its arrays with the
exception still set, and Python raises ``SystemError: CPUDispatcher(<function ...>) returned
a result with an exception set`` with the ``KeyboardInterrupt`` as its cause, sometimes one
``SystemError`` deeper. Numba 0.68 does so for about a third of the Ctrl-C that land in
such calls. Code that records a failing run as a result (a sweep's ``status = "failed"``)
would then record the interrupt as a failure and go on.

:func:`reraise_interrupt` turns such an exception back into the interrupt it stands for.
The places that catch broad exceptions (a sweep's run) call it first; the entry points of a
run (:func:`~qbss_pin.simulation.engine.simulate`, the studies' ``run_controller`` and
``run_study``, the command line) run within :func:`interrupts_restored` (a context manager
that also decorates, ``@interrupts_restored()``), so that a script's or a terminal's Ctrl-C
comes out as ``KeyboardInterrupt``.

Foundation layer: imports nothing of the package.
"""

from __future__ import annotations

import contextlib
from collections.abc import Iterator


def interrupt_behind(exc: BaseException) -> KeyboardInterrupt | None:
    """The ``KeyboardInterrupt`` that ``exc`` stands for, or ``None`` if it is an error.

    ``exc`` itself when it is one; else the one ``exc`` was raised from or while handling,
    directly or through ``SystemError`` (a Ctrl-C caught by compiled code, see the module).
    """
    seen: set[int] = set()
    current: BaseException | None = exc
    while current is not None and id(current) not in seen:
        if isinstance(current, KeyboardInterrupt):
            return current
        if current is not exc and not isinstance(current, SystemError):
            return None  # an error of its own that a SystemError wraps: not an interrupt
        seen.add(id(current))
        current = current.__cause__ or current.__context__
    return None


def reraise_interrupt(exc: BaseException) -> None:
    """Raise the ``KeyboardInterrupt`` behind ``exc`` (:func:`interrupt_behind`), if any.

    Returns (and the caller handles ``exc`` as before) when ``exc`` is an error. The
    interrupt is raised as it was first raised: its traceback shows where Ctrl-C landed.
    """
    interrupt = interrupt_behind(exc)
    if interrupt is not None and interrupt is not exc:
        raise interrupt from None


@contextlib.contextmanager
def interrupts_restored() -> Iterator[None]:
    """Within the block, a ``SystemError`` that stands for a Ctrl-C is raised as that Ctrl-C.

    Also a decorator (``@interrupts_restored()``): the whole function runs within it.
    """
    try:
        yield
    except SystemError as exc:
        reraise_interrupt(exc)
        raise


__all__ = ["interrupt_behind", "interrupts_restored", "reraise_interrupt"]
