"""A Ctrl-C that lands in a compiled kernel's call stays a Ctrl-C (utils.interrupts).

Numba boxes each array a kernel returns after looking up the ``ndarray`` class in Python
(``numba.core.serialize._numba_unpickle``); a ``KeyboardInterrupt`` raised there comes out of
the kernel as ``SystemError: CPUDispatcher(...) returned a result with an exception set``.
A sweep recorded such a Ctrl-C as a failed run and went on to the end (exit 0): the fault
behind a red CI run of ``test_serve.py``'s served-sweep test, and of about one Ctrl-C in 25
given to ``qbss-pin sweep gains``. The fixture below raises the interrupt at exactly that
point, on every call, so the tests do not depend on when a signal arrives.
"""

from __future__ import annotations

import itertools

import numpy as np
import pytest

from qbss_pin.cli.commands import main
from qbss_pin.model.kernels import closed_chain_ik
from qbss_pin.studies.builders import build_cell
from qbss_pin.studies.scenario import load_scenario, with_horizon
from qbss_pin.studies.study import run_controller
from qbss_pin.sweeps.runner import execute_run
from qbss_pin.sweeps.spec import sweep_from_text
from qbss_pin.utils.interrupts import interrupt_behind, interrupts_restored, reraise_interrupt


@pytest.fixture
def ctrl_c_inside_kernels():
    """Every array a Numba kernel returns from now on meets a Ctrl-C while it is boxed."""
    import numba.core.serialize as serialize

    function = serialize._numba_unpickle  # the compiled code holds this very object
    original = function.__code__

    def interrupted(address, bytedata, hashed):
        raise KeyboardInterrupt

    function.__code__ = interrupted.__code__
    try:
        yield
    finally:
        function.__code__ = original


@pytest.fixture(scope="module")
def paper_cell():
    return build_cell(load_scenario("paper"))


def _chained(*chain: BaseException) -> BaseException:
    """``chain[0]`` raised from ``chain[1]``, raised from ``chain[2]``, ... (as Python does)."""
    for outer, inner in itertools.pairwise(chain):
        outer.__cause__ = inner
        outer.__context__ = inner
    return chain[0]


def test_numba_turns_such_a_ctrl_c_into_a_system_error(ctrl_c_inside_kernels, paper_cell):
    # what the rest guards against; if a Numba release fixes it, the interrupt comes out as is
    with pytest.raises(BaseException) as caught:
        closed_chain_ik(np.array([0.0, 0.5, 0.0]), paper_cell._ik_table)
    assert isinstance(caught.value, (SystemError, KeyboardInterrupt))
    assert isinstance(interrupt_behind(caught.value), KeyboardInterrupt)


def test_the_interrupt_behind_an_exception_is_found_through_system_errors_only():
    interrupt = KeyboardInterrupt()
    assert interrupt_behind(interrupt) is interrupt
    assert interrupt_behind(_chained(SystemError("a"), interrupt)) is interrupt
    assert interrupt_behind(_chained(SystemError("a"), SystemError("b"), interrupt)) is interrupt
    # an error raised while a Ctrl-C unwound (in a finally block) stands for that Ctrl-C
    assert interrupt_behind(_chained(RuntimeError("cleanup"), interrupt)) is interrupt
    # errors of their own
    assert interrupt_behind(ValueError("bad gain")) is None
    assert interrupt_behind(SystemError("a real one")) is None
    assert interrupt_behind(_chained(SystemError("a"), ValueError("b"), interrupt)) is None
    loop = _chained(SystemError("a"), SystemError("b"))
    loop.__cause__.__cause__ = loop  # a cycle ends the search
    assert interrupt_behind(loop) is None


def test_reraise_raises_the_interrupt_itself_and_leaves_errors_alone():
    try:
        raise KeyboardInterrupt
    except KeyboardInterrupt as exc:
        interrupt = exc
    with pytest.raises(KeyboardInterrupt) as caught:
        reraise_interrupt(_chained(SystemError("kernel"), interrupt))
    assert caught.value is interrupt
    reraise_interrupt(ValueError("an error"))  # returns
    with pytest.raises(SystemError, match="a real one"), interrupts_restored():
        raise SystemError("a real one")


def test_a_sweep_run_interrupted_in_a_kernel_raises_instead_of_recording_a_failure(
    ctrl_c_inside_kernels,
):
    spec = sweep_from_text(
        'name = "one"\nscenario = "paper"\ncontrollers = ["full"]\n'
        '[set]\n"simulation.horizon" = 0.05\n[grid]\n"gains.k_v" = [10.0]\n',
        "one.toml",
    )
    with pytest.raises(KeyboardInterrupt):  # before the fix: a row with status "failed"
        execute_run(spec.tasks()[0], spec.metrics, spec.tracking_bound)


def test_a_simulation_interrupted_in_a_kernel_raises_keyboard_interrupt(ctrl_c_inside_kernels):
    scenario = with_horizon(load_scenario("paper"), 0.05)
    with pytest.raises(KeyboardInterrupt):
        run_controller(scenario, "full", progress=False)


def test_a_command_interrupted_in_a_kernel_raises_keyboard_interrupt(
    ctrl_c_inside_kernels, tmp_path
):
    argv = ["run", "paper", "--controller", "full", "--set", "simulation.horizon=0.05"]
    with pytest.raises(KeyboardInterrupt):  # Python then ends with the Ctrl-C status
        main([*argv, "--outputs", "metrics", "--out", str(tmp_path / "out")])
    assert not (tmp_path / "out").exists()
