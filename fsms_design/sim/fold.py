"""Repeated substeps as a loop in the sample function instead of a copy per substep.

A sample of a loop integrates the plant over ``S`` substeps.  Written out in one SX graph,
the graph, the generated C and the compiler's time grow with ``S`` (a 0.2 s sample of the
default rig, 541 substeps, was 16 MB of C that gcc did not finish in minutes).
:class:`Repeated` writes the substeps out while there are at most :data:`UNROLL_MAX` of them
(the arithmetic of the default loops stays exactly what it was) and otherwise builds one
substep as its own function, repeated by a CasADi ``mapaccum`` (a C ``for`` loop in the
generated code) and called from the sample's SX graph as one node (``never_inline``).  The
graph and the code are then the same size for any ``S``; the arithmetic of each substep is
unchanged (the substep index is a counter carried through the loop, so ``t + j h`` is
computed as before).
"""

from __future__ import annotations

from collections.abc import Callable, Sequence
from typing import Any

import casadi as ca

#: Most substeps written out one by one; more become a loop (:class:`Repeated`).
UNROLL_MAX = 8

#: ``step(y, j, consts) -> (y', flag)``: one substep from ``y`` with index ``j`` (an int when
#: written out, a symbol in a loop) and the constants of the interval.
Step = Callable[[Any, Any, Sequence[Any]], tuple[Any, Any]]


class Repeated:
    """``count`` substeps of one function, built once and called as often as needed.

    Parameters
    ----------
    step
        One substep, ``step(y, j, consts) -> (y', flag)`` (SX in, SX out).
    size
        Length of ``y``.
    const_sizes
        Lengths of the constants of the interval.
    count
        Substeps per call.
    name
        Name of the loop function (part of the generated code: keep it fixed).
    start
        Index of the first of the ``count`` substeps.
    """

    def __init__(self, step: Step, size: int, const_sizes: Sequence[int], count: int, name: str,
                 start: int = 0) -> None:
        self.step, self.count, self.start = step, int(count), int(start)
        self._loop: ca.Function | None = None
        if self.count > UNROLL_MAX:
            self._loop = _loop_function(step, size, tuple(const_sizes), self.count, name, self.start)

    def __call__(self, y: Any, consts: Sequence[Any]) -> tuple[Any, Any]:
        """``y`` after the ``count`` substeps and the sum of their flags."""
        if self._loop is None:
            total: Any = 0.0
            for j in range(self.start, self.start + self.count):
                y, flag = self.step(y, j, consts)
                total = total + flag
            return y, total
        y_end, total = self._loop(y, *consts)
        return y_end, total


def _loop_function(step: Step, size: int, const_sizes: tuple[int, ...], count: int, name: str,
                   start: int) -> ca.Function:
    """``loop(y, *consts) -> (y after count substeps, sum of flags)`` as a ``mapaccum`` (never inlined)."""
    y = ca.SX.sym("y", size)
    j = ca.SX.sym("j")
    consts = [ca.SX.sym(f"c{i}", n) for i, n in enumerate(const_sizes)]
    y_next, flag = step(y, j, consts)
    one = ca.Function(f"{name}_step", [ca.vertcat(y, j), *consts], [ca.vertcat(y_next, j + 1.0), ca.SX(flag)])
    acc = one.mapaccum(f"{name}_acc", count)
    y0 = ca.MX.sym("y0", size)
    cs = [ca.MX.sym(f"c{i}", n) for i, n in enumerate(const_sizes)]
    ys, flags = acc(ca.vertcat(y0, float(start)), *[ca.repmat(c, 1, count) for c in cs])
    return ca.Function(name, [y0, *cs], [ys[:size, -1], ca.sum2(flags)], {"never_inline": True})
