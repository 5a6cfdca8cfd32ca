"""OMPL's state validity checks straight into the exact filter's compiled kernel: no Python per state.

With the Python checker every state OMPL checks costs a call through the bindings' trampoline into Python,
NumPy views and a numba dispatch (~3.9 µs of a check's ~6.4 µs on LBKPIECE1). Here the extension
``_ompl_state_check`` (built at ``pip install``, setup.py) hands OMPL a C++ functor through the wheel's exported
``SpaceInformation::setStateValidityChecker(const std::function<bool(const State*)>&)``. The functor counts the
call, reads the state's joint values in place and calls :func:`~binpick_core.collision.state_kernel.check_state`
(a numba ``@cfunc`` over :func:`~binpick_core.collision.kernels.check_packed`); only when pairs are left for coal
(or certificate cells unknown) does it take the GIL and call :meth:`FilteredChecker._finish
<binpick_core.collision.exact_filter.FilteredChecker>` with coal, as the Python checker does. So the verdicts are
the same, state by state, and an exception there surfaces from ``solve`` as before.

Guards, all checked when a :class:`~binpick_core.planning.planner.PathPlanner` is built (:func:`compiled_check`):
the extension is built, ``ompl`` is the version whose ABI they check (:data:`OMPL_VERSION`, pinned in
pyproject.toml), the extension shares the ompl module's nanobind internals (else it cannot read ompl's objects),
libompl exports the setter (:data:`SETTER`), a state's values sit where the functor reads them
(:data:`VALUES_OFFSET`: written through ompl's Python API, read back through the layout; a compound state of
``planning.continuous=so2`` gathered through its components, :mod:`binpick_core.collision.joint_space`), and the installed check
gives the Python checker's verdicts on a few states, counting each. Any failure: the Python checker (same
results) and one warning line saying why and what it costs.

It applies where the filter's kernel decides states alone: a :class:`FilteredChecker` with compiled FK (the
exact checker, or the filter without the cell's certificate tables, stays the Python checker, by design and
without a warning).
"""

from __future__ import annotations

import os

import numpy as np

from .. import BinpickError
from ..log import warn
from .joint_space import JointSpace

OMPL_VERSION = "2.0.1"  # the wheel whose symbol, nanobind ABI and state layout the guards check
SETTER = "_ZN4ompl4base16SpaceInformation23setStateValidityCheckerERKSt8functionIFbPKNS0_5StateEEE"
VALUES_OFFSET = 8  # RealVectorStateSpace::StateType: the vtable pointer, then double* values (OMPL 2.0.1)
SELF_TEST_STATES = 24
COST = "~1.3x the CPU per attempt on the thesis_bin mix (docs/performance.md)"

_warned = False


class CompiledCheck:
    """The compiled state check of one :class:`FilteredChecker`, installed on any number of SpaceInformations.
    ``calls``: the state validity checks OMPL made through it so far (all installs; a plain C counter, cheap to
    read at any time, also while OMPL plans)."""

    def __init__(self, ext, checker):
        from .state_kernel import ARRAYS, check_state
        self._ext, self.checker = ext, checker
        q, out = np.zeros(checker.model.nq), np.zeros(2, np.int64)  # the state and (flagged, unknown) of a finish
        arrays = checker.packed_arrays()
        assert len(arrays) == len(ARRAYS)
        tables = arrays[-1]

        def finish():  # (holds the checker, whose arrays the functor reads, and nothing that holds the functor)
            if checker.certs.kernel is not tables:  # (the kernel must read the arrays the functor was given)
                raise BinpickError("compiled check: the certificate tables were replaced while planning")
            return checker._finish(q, int(out[0]), int(out[1]))

        ext.bind(check_state.address, [a.ctypes.data for a in arrays], [len(a) for a in arrays], out.ctypes.data,
                 q.ctypes.data, len(q), finish)

    @property
    def calls(self) -> int:
        return self._ext.calls

    def install(self, si) -> None:
        """``si``'s state validity checker becomes the compiled check (before ``si.setup()``). Afterwards
        ``si.getStateValidityChecker()`` is OMPL's wrapper, whose ``clearance`` is 0: keep the Python checker
        for clearances."""
        self._ext.install(si)


def compiled_check(checker, space: JointSpace | None = None) -> CompiledCheck | None:
    """The compiled check for ``checker`` on the states of ``space`` (default: the cell's joints in one
    RealVectorStateSpace) if it applies and every guard passes; else None (the Python checker), with one warning
    line (once per process) when it applies but a guard failed."""
    from .exact_filter import FilteredChecker
    if not isinstance(checker, FilteredChecker) or checker._chain is None:
        return None
    try:
        return _guarded(checker, space or JointSpace(checker.cell))
    except _Off as e:
        global _warned
        if not _warned:
            warn(f"compiled state check off ({e}): planning with the Python checker, same results, {COST}")
            _warned = True
        return None


class _Off(Exception):
    pass


def _guarded(checker, space: JointSpace) -> CompiledCheck:
    try:
        from . import _ompl_state_check as ext
    except ImportError as e:
        raise _Off(f"extension not built: {e}; `pip install -e .` builds it with g++") from None
    from importlib.metadata import version
    import ompl
    from ompl import base as ob
    if version("ompl") != OMPL_VERSION:
        raise _Off(f"ompl {version('ompl')} installed, the guards know the ABI of {OMPL_VERSION}")
    try:
        sc = ext.StateCheck(os.path.join(os.path.dirname(ompl.__file__), "libompl.so"), SETTER, VALUES_OFFSET)
    except RuntimeError as e:
        raise _Off(str(e)) from None
    cell, nq = checker.cell, checker.model.nq
    if space.layout is not None:  # (one (component, index) per joint: the functor gathers q)
        sc.set_layout([c for c, _ in space.layout], [i for _, i in space.layout])
    si = ob.SpaceInformation(space.space)
    if not ext.owns(si):
        raise _Off("nanobind internals not shared with ompl's (another nanobind ABI or libstdc++ string ABI)")
    Q = np.vstack([cell.scan(), np.random.default_rng(0).uniform(cell.lower, cell.upper, (SELF_TEST_STATES, nq))])
    Q = np.array([space.wrapped(q) for q in Q])  # (an SO2 holds its angle in [-π, π))
    states = []
    for q in Q:
        s = si.allocState()
        space.write(s, q)
        states.append(s)
    try:
        layout_ok = all(np.array_equal(sc.read_values(s, nq), q) for s, q in zip(states, Q))
    except RuntimeError as e:
        raise _Off(f"state layout: {e}") from None
    if not layout_ok:
        raise _Off(f"state layout: values not at byte {VALUES_OFFSET} of a "
                   f"{'RealVector' if space.layout is None else 'compound'} state")
    check = CompiledCheck(sc, checker)
    try:
        check.install(si)
    except RuntimeError as e:
        raise _Off(f"install: {e}") from None
    si.setup()
    before = check.calls
    same = all(si.isValid(s) == (not checker.in_collision(q)) for s, q in zip(states, Q))
    if not same or check.calls - before != len(Q):
        raise _Off(f"self-test: {'verdicts differ from the Python checker' if not same else 'calls not counted'}")
    return check
