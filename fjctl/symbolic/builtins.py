"""The built-in models whose generated code ships in :mod:`fjctl._generated`."""

from __future__ import annotations

from collections.abc import Callable

import sympy as sp

from .mechanics import SymbolicArm, custom_arm, planar_arm_symbolic

__all__ = ["BUILTIN_ARMS", "paper_two_link_symbolic"]


def paper_two_link_symbolic() -> SymbolicArm:
    """The two-link arm of the paper's Section 7, with ``M``, ``C``, ``G`` exactly as printed.

    ``M = [[9.77 + 2.02 cos q2, 1.26 + 1.01 cos q2], [1.26 + 1.01 cos q2, 1.12]]``,
    ``C = [[-1.01 dq2 sin q2, -1.01 (dq2 + dq1) sin q2], [1.01 dq1 sin q2, 0]]``,
    ``G = [79.38 sin q1 + 11.074 sin(q1 + q2), 11.074 sin(q2 + q1)]``
    (the paper's ``q1, q2`` are ``q0, q1`` here).  Coefficients are exact
    rationals of the printed decimals.

    Returns
    -------
    SymbolicArm
        The arm, with its specification text for the freshness hash.
    """
    q = sp.symbols("q0:2", real=True)
    dq = sp.symbols("dq0:2", real=True)
    r = sp.Rational
    c2, s2 = sp.cos(q[1]), sp.sin(q[1])
    M = sp.Matrix(
        [
            [r("9.77") + r("2.02") * c2, r("1.26") + r("1.01") * c2],
            [r("1.26") + r("1.01") * c2, r("1.12")],
        ]
    )
    C = sp.Matrix(
        [
            [-r("1.01") * dq[1] * s2, -r("1.01") * (dq[1] + dq[0]) * s2],
            [r("1.01") * dq[0] * s2, 0],
        ]
    )
    G = sp.Matrix(
        [
            r("79.38") * sp.sin(q[0]) + r("11.074") * sp.sin(q[0] + q[1]),
            r("11.074") * sp.sin(q[1] + q[0]),
        ]
    )
    return custom_arm(M, G, q, dq, C, name="paper_two_link")


#: Builders of the arms shipped in ``fjctl/_generated`` (module name -> builder).
BUILTIN_ARMS: dict[str, Callable[[], SymbolicArm]] = {
    "paper_two_link": paper_two_link_symbolic,
    "planar_2": lambda: planar_arm_symbolic(2),
    "planar_3": lambda: planar_arm_symbolic(3),
}
