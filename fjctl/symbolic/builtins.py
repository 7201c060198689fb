"""The built-in models whose generated code ships in :mod:`fjctl._generated`."""

from __future__ import annotations

from collections.abc import Callable

import sympy as sp

from .mechanics import (
    SymbolicArm,
    christoffel_coriolis,
    custom_arm,
    gravity_from_potential,
    planar_arm_symbolic,
)

__all__ = ["BUILTIN_ARMS", "PAPER_GRAVITY", "paper_link_lengths", "paper_two_link_payload_symbolic",
           "paper_two_link_symbolic"]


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


#: Gravitational acceleration (m/s^2) used to read lengths off the paper's ``G``:
#: standard gravity, exactly (the value of :data:`fjctl.models.STANDARD_GRAVITY`).
PAPER_GRAVITY = sp.Rational("9.80665")


def paper_link_lengths() -> tuple[sp.Rational, sp.Rational, sp.Rational]:
    """Link lengths of the paper's arm, read off the printed coefficients.

    The paper prints ``M``, ``C``, ``G`` of Section 7 with numeric
    coefficients and gives no link lengths.  For a planar two-link arm with
    link 2 of mass ``m2`` and centre of mass at ``lc2`` from joint 2, angles
    from the downward vertical (as ``G = ... sin q`` implies) and gravity
    :data:`PAPER_GRAVITY`:

    * the coefficient of ``sin(q1 + q2)`` in ``G`` is ``m2 lc2 g = 11.074``,
      so link 2's first moment is ``m2 lc2 = 11.074 / g``;
    * the coupling coefficient of ``cos q2`` in ``M12`` (and of ``sin q2`` in
      ``C``) is ``m2 l1 lc2 = 1.01``, so ``l1 = 1.01 / (m2 lc2)``;
    * reading link 2 as a uniform rod (``lc2 = l2 / 2``,
      ``I2 = m2 l2^2 / 12``), ``M22 = m2 lc2^2 + I2 = m2 l2^2 / 3 = 1.12``
      gives ``l2 = 3 * 1.12 / (2 m2 lc2)``.

    The printed model is not exactly that of a planar arm (the constant of
    ``M12``, 1.26, would equal ``M22`` = 1.12), so these lengths are one
    reading of it, the one that keeps ``G`` and the coupling terms exact.

    Returns
    -------
    l1, l2 : sympy.Rational
        Lengths of links 1 and 2 (m), about 0.8944 and 1.4877.
    first_moment : sympy.Rational
        ``m2 lc2`` (kg m), about 1.1292.
    """
    r = sp.Rational
    first_moment = r("11.074") / PAPER_GRAVITY
    l1 = r("1.01") / first_moment
    l2 = 3 * r("1.12") / (2 * first_moment)
    return l1, l2, first_moment


def paper_two_link_payload_symbolic() -> SymbolicArm:
    """The paper's arm with a point mass ``m_p`` at the tip of link 2.

    ``m_p`` is a parameter of the generated code (``PARAMETERS = ('m_p',)``),
    so one module serves every payload.  With the tip position
    ``x = l1 sin q0 + l2 sin(q0 + q1)``, ``y = -l1 cos q0 - l2 cos(q0 + q1)``
    (angles from the downward vertical, lengths from
    :func:`paper_link_lengths`) and its Jacobian ``Jt = d(x, y)/dq``:

    * ``M = M_paper + m_p Jt^T Jt``;
    * ``C = C_paper + C_p``, ``C_p`` from the Christoffel symbols of
      ``m_p Jt^T Jt``.  The printed ``C`` is itself the Christoffel
      factorisation of the printed ``M``, so ``dM/dt - 2 C`` stays
      skew-symmetric for the total (the property Lemma 1 / (4) of the
      paper relies on);
    * ``G = G_paper + dV_p/dq`` with ``V_p = m_p g y``, i.e.
      ``-m_p g (l1 cos q0 + l2 cos(q0 + q1))``.

    ``M``, ``C``, ``G`` of (1) at ``m_p = 0`` are those of
    :func:`paper_two_link_symbolic`.

    Returns
    -------
    SymbolicArm
        Named ``paper_two_link_payload``, with the one parameter ``m_p``
        (kg, non-negative).
    """
    base = paper_two_link_symbolic()
    q, dq = base.q, base.dq
    m_p = sp.Symbol("m_p", nonnegative=True)
    l1, l2, _ = paper_link_lengths()
    tip = sp.Matrix(
        [
            l1 * sp.sin(q[0]) + l2 * sp.sin(q[0] + q[1]),
            -l1 * sp.cos(q[0]) - l2 * sp.cos(q[0] + q[1]),
        ]
    )
    jac = tip.jacobian(sp.Matrix(q))
    # Jt^T Jt depends on q1 only; trigsimp folds cos q0 cos(q0 + q1) + ... into cos q1.
    M_p = (jac.T * jac).applyfunc(lambda e: sp.expand(sp.trigsimp(sp.expand(e))))
    if q[0] in M_p.free_symbols:  # pragma: no cover - a SymPy regression would land here
        raise RuntimeError(f"payload inertia did not simplify to a function of q1: {M_p}")
    C_p = christoffel_coriolis(M_p, q, dq)
    V_p = PAPER_GRAVITY * tip[1]
    G_p = gravity_from_potential(V_p, q)
    M = (base.M + m_p * M_p).applyfunc(sp.expand)
    C = (base.C + m_p * C_p).applyfunc(sp.expand)
    G = (base.G + m_p * G_p).applyfunc(sp.expand)
    return custom_arm(M, G, q, dq, C, name="paper_two_link_payload", parameters=(m_p,))


#: Builders of the arms shipped in ``fjctl/_generated`` (module name -> builder).
BUILTIN_ARMS: dict[str, Callable[[], SymbolicArm]] = {
    "paper_two_link": paper_two_link_symbolic,
    "paper_two_link_payload": paper_two_link_payload_symbolic,
    "planar_2": lambda: planar_arm_symbolic(2),
    "planar_3": lambda: planar_arm_symbolic(3),
}
