r"""The matrix exponential of the discrete EKF: scaling and squaring with Pade approximants.

The discrete EKF (:mod:`fjctl.digital.ekf`) propagates its covariance with
the transition matrix ``Phi = expm(F Ts)`` of the Jacobian ``F`` of (40),
(47) or the exact new-state Jacobian, once per sampling period.  The C
runtime (``fjctl/ccore/runtime/expm.c``) computes it once per sample of
the compiled loop; this module is its interpreted twin.  Both implement
Algorithm 3.1 of A. H. Al-Mohy and N. J. Higham, "A new scaling and
squaring algorithm for the matrix exponential", SIAM J. Matrix Anal. Appl.
31(3), 2009, pp. 970-989 (the algorithm of SciPy's ``expm``), with exact
1-norms:

* the degree ``m`` of the diagonal ``[m/m]`` Pade approximant and the
  number ``s`` of squarings are chosen from ``d_p = ||A^p||_1^(1/p)`` of
  the powers ``p = 4, 6, 8, 10`` rather than from ``||A||_1``: the smallest
  ``m`` in ``(3, 5, 7, 9)`` whose bound ``theta_m`` (Higham 2005, Table
  2.3) exceeds ``max(d_p, d_p')`` of the two powers the bound involves, or
  else ``m = 13`` with the fewest squarings that bring ``min(max(d_6,
  d_8), max(d_8, d_10))`` under ``theta_13 = 4.25``;
* each candidate must also pass the test ``ell(A, m) = 0`` of the paper's
  (3.14)-(3.15), which adds squarings where the backward-error bound would
  be loose for the matrix at hand.

The powers matter for the filter's Jacobians: the flexible joint makes
``F Ts`` badly scaled (entries of order ``K/J Ts``, around 10 at ``Ts = 0.1``
ms for the paper's arm, beside entries of order ``Ts``), so ``||F Ts||_1``
is of order 10 while its spectral radius, ``omega Ts`` for the joint
frequency ``omega = sqrt(K/J)``, is a few hundredths.  ``d_p`` tends to the
spectral radius, so the 2009 choice takes a degree-5 approximant without
squaring where the 2005 algorithm (which looks at ``||A||_1`` alone) takes
degree 13 and two squarings: half the matrix products, and less rounding
from the squarings (the "overscaling" the 2009 paper is about).

``r_m(A) = (V - U)^{-1} (V + U)`` with ``U`` the odd and ``V`` the even
part of the numerator polynomial, evaluated as in Higham (2005),
(2.9)-(2.10), from the powers already formed for the norms.

:func:`expm_numpy` is written in numpy expressions; the C the same
algorithm in loops over fixed-size arrays, which at the ``4n x 4n`` size of
an EKF are far cheaper than BLAS calls, whose fixed cost exceeds the
arithmetic.
"""

from __future__ import annotations

import math

import numpy as np

__all__ = ["PADE_COEFFICIENTS", "PADE_ERROR_CONSTANTS", "PADE_THETA", "expm_numpy",
           "pade_choice"]

#: The bounds theta_m of Higham (2005), Table 2.3, for m = 3, 5, 7, 9, and
#: theta_13 = 4.25 of Al-Mohy and Higham (2009), Table 3.1 (smaller than the
#: 2005 value 5.37, because the test ell(A, 13) now guards the degree-13
#: bound).
PADE_THETA = (
    1.495585217958292e-2,
    2.539398330063230e-1,
    9.504178996162932e-1,
    2.097847961257068e0,
    4.25,
)

#: ``|c_{2m+1}|^-1`` of the leading term of the backward error series of ``r_m``
#: (Higham 2005, (2.2) and (2.6)), for m = 3, 5, 7, 9, 13: the constants of
#: the test ell(A, m) (Al-Mohy and Higham 2009, (3.14)).
PADE_ERROR_CONSTANTS = (
    100800.0,
    10059033600.0,
    4487938430976000.0,
    5914384781877411840000.0,
    113250775606021113483283660800000000.0,
)

#: Numerator coefficients b_0 ... b_m of the [m/m] Pade approximant of exp
#: (the denominator has b_j (-1)^j), for m = 3, 5, 7, 9, 13 (Higham 2005,
#: Section 2).  Exact integers, as printed there.
PADE_COEFFICIENTS = (
    (120.0, 60.0, 12.0, 1.0),
    (30240.0, 15120.0, 3360.0, 420.0, 30.0, 1.0),
    (17297280.0, 8648640.0, 1995840.0, 277200.0, 25200.0, 1512.0, 56.0, 1.0),
    (17643225600.0, 8821612800.0, 2075673600.0, 302702400.0, 30270240.0,
     2162160.0, 110880.0, 3960.0, 90.0, 1.0),
    (64764752532480000.0, 32382376266240000.0, 7771770303897600.0,
     1187353796428800.0, 129060195264000.0, 10559470521600.0, 670442572800.0,
     33522128640.0, 1323241920.0, 40840800.0, 960960.0, 16380.0, 182.0, 1.0),
)

_DEGREES = (3, 5, 7, 9, 13)
_UNIT_ROUNDOFF = 2.0**-53


def _norm1(A: np.ndarray) -> float:
    """The 1-norm (largest absolute column sum)."""
    return float(np.abs(A).sum(axis=0).max(initial=0.0))


def _ell(A: np.ndarray, degree: int) -> int:
    """Extra squarings ``ell(A, m)`` of Al-Mohy and Higham (2009), (3.14)-(3.15).

    ``max(ceil(log2(alpha / u) / (2 m)), 0)`` with ``alpha = || |A|^(2m+1)
    ||_1 / (||A||_1 |c_{2m+1}|^-1)``, the exact 1-norm of the power of the
    non-negative ``|A|`` formed by ``2m + 1`` products with a vector.
    """
    v = np.ones(A.shape[0])
    absolute_t = np.abs(A).T
    for _ in range(2 * degree + 1):
        v = absolute_t @ v
    power_norm = float(v.max(initial=0.0))
    if power_norm == 0.0:
        return 0
    alpha = power_norm / (_norm1(A) * PADE_ERROR_CONSTANTS[_DEGREES.index(degree)])
    return max(int(math.ceil(math.log2(alpha / _UNIT_ROUNDOFF) / (2 * degree))), 0)


def _root_norm(A: np.ndarray, p: int) -> float:
    """``d_p = ||A^p||_1^(1/p)`` for ``A`` the ``p``-th power."""
    return _norm1(A) ** (1.0 / p)


def _powers(A: np.ndarray) -> tuple[int, int, list[np.ndarray]]:
    """Degree, squarings and the even powers ``A^2, A^4, ...`` formed to choose them.

    Al-Mohy and Higham (2009), Algorithm 3.1, lines 1-14, with exact norms.
    """
    A2 = A @ A
    A4 = A2 @ A2
    A6 = A4 @ A2
    powers = [A2, A4, A6]
    d4, d6 = _root_norm(A4, 4), _root_norm(A6, 6)
    eta1 = max(d4, d6)
    if eta1 <= PADE_THETA[0] and _ell(A, 3) == 0:
        return 3, 0, powers
    if eta1 <= PADE_THETA[1] and _ell(A, 5) == 0:
        return 5, 0, powers
    A8 = A6 @ A2
    powers.append(A8)
    d8 = _root_norm(A8, 8)
    eta3 = max(d6, d8)
    if eta3 <= PADE_THETA[2] and _ell(A, 7) == 0:
        return 7, 0, powers
    if eta3 <= PADE_THETA[3] and _ell(A, 9) == 0:
        return 9, 0, powers
    eta4 = max(d8, _root_norm(A4 @ A6, 10))
    eta5 = min(eta3, eta4)
    s = 0
    if eta5 > PADE_THETA[4]:
        s = int(math.ceil(math.log2(eta5 / PADE_THETA[4])))
        # log2 of a ratio just above a power of two may round down.
        while eta5 / 2.0**s > PADE_THETA[4]:
            s += 1
    s += _ell(A * 2.0**-s, 13)
    return 13, s, powers


def pade_choice(A: np.ndarray) -> tuple[int, int]:
    """Pade degree and number of squarings that :func:`expm_numpy` uses for ``A``.

    Parameters
    ----------
    A : ndarray, shape (m, m)
        A finite square float64 matrix.

    Returns
    -------
    m, s : int
        The degree ``m`` in ``(3, 5, 7, 9, 13)`` and the number of
        squarings ``s`` (zero unless ``m = 13``), Al-Mohy and Higham (2009),
        Algorithm 3.1.
    """
    degree, s, _ = _powers(np.asarray(A, dtype=float))
    return degree, s


def expm_numpy(A: np.ndarray) -> np.ndarray:
    """The matrix exponential ``exp(A)`` (Al-Mohy and Higham 2009, Algorithm 3.1), in numpy.

    Parameters
    ----------
    A : ndarray, shape (m, m)
        A finite square float64 matrix.

    Returns
    -------
    ndarray, shape (m, m)
        ``exp(A)``, to the accuracy the conditioning of ``exp`` at ``A``
        allows (the Pade degrees' bounds ``theta_m`` keep the backward
        error at the unit round-off).

    Notes
    -----
    The caller ensures ``A`` is finite (a non-finite norm would select no
    degree): the EKF's Jacobian of a finite estimate is.

    Examples
    --------
    >>> import numpy as np
    >>> from fjctl.digital.expm import expm_numpy
    >>> w = 2.0
    >>> R = expm_numpy(np.array([[0.0, -w], [w, 0.0]]))
    >>> bool(np.allclose(R, [[np.cos(w), -np.sin(w)], [np.sin(w), np.cos(w)]], atol=1e-15))
    True
    """
    m = A.shape[0]
    eye = np.eye(m)
    deg, s, powers = _powers(A)
    b: tuple[float, ...] = PADE_COEFFICIENTS[_DEGREES.index(deg)]
    if deg == 13:
        # The powers of A 2^-s, scaled exactly by powers of two.
        As = A * 2.0**-s
        A2, A4, A6 = (P * 2.0 ** (-2 * (i + 1) * s) for i, P in enumerate(powers[:3]))
        U = As @ (A6 @ (b[13] * A6 + b[11] * A4 + b[9] * A2)
                  + b[7] * A6 + b[5] * A4 + b[3] * A2 + b[1] * eye)
        V = (A6 @ (b[12] * A6 + b[10] * A4 + b[8] * A2)
             + b[6] * A6 + b[4] * A4 + b[2] * A2 + b[0] * eye)
    else:
        odd = b[1] * eye
        V = b[0] * eye
        for i in range((deg - 1) // 2):
            odd = odd + b[2 * i + 3] * powers[i]
            V = V + b[2 * i + 2] * powers[i]
        U = A @ odd
    X = np.linalg.solve(V - U, V + U)
    for _ in range(s):
        X = X @ X
    return X
