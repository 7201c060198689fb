r"""The matrix exponential of the discrete EKF: scaling and squaring with Pade approximants.

The discrete EKF (:mod:`fjctl.digital.ekf`) propagates its covariance with
the transition matrix ``Phi = expm(F Ts)`` of the Jacobian ``F`` of (40),
(47) or the exact new-state Jacobian, once per sampling period.  The C
runtime (``fjctl/ccore/runtime/expm.c``) computes it once per sample of
the compiled loop; this module is its interpreted twin.  Both implement
Algorithm 2.3 of N. J. Higham, "The scaling and squaring method for the
matrix exponential revisited", SIAM J. Matrix Anal. Appl. 26(4), 2005,
pp. 1179-1193:

* with ``||A||_1 <= theta_m`` for the smallest ``m`` in ``(3, 5, 7, 9)``,
  the diagonal ``[m/m]`` Pade approximant ``r_m(A)`` is used directly;
* otherwise ``A`` is scaled by ``2^-s``, ``s = max(0, ceil(log2(||A||_1 /
  theta_13)))``, ``r_13(A / 2^s)`` is formed and squared ``s`` times.

The bounds ``theta_m`` (Higham's Table 2.3) are the largest 1-norms for
which the backward error of ``r_m`` is at most the unit round-off
``2^-53`` in exact arithmetic, so the result is as accurate as the
conditioning of ``exp`` at ``A`` allows.  ``r_m(A) = (V - U)^{-1} (V + U)``
with ``U`` the odd and ``V`` the even part of the numerator polynomial,
evaluated as in Higham's equations (2.9)-(2.10) (degree 13 with six
matrix products: ``A^2, A^4, A^6`` and two more).

:func:`expm_numpy` is written in numpy expressions; the C the same
algorithm in loops over fixed-size arrays, which at the ``4n x 4n`` size of
an EKF are far cheaper than BLAS calls, whose fixed cost exceeds the
arithmetic.
"""

from __future__ import annotations

import math

import numpy as np

__all__ = ["PADE_COEFFICIENTS", "PADE_THETA", "expm_numpy", "pade_degree"]

#: The bounds theta_m of Higham (2005), Table 2.3, for m = 3, 5, 7, 9, 13.
PADE_THETA = (
    1.495585217958292e-2,
    2.539398330063230e-1,
    9.504178996162932e-1,
    2.097847961257068e0,
    5.371920351148152e0,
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

# The same tables as numpy arrays.
_THETA = np.array(PADE_THETA)
_B3 = np.array(PADE_COEFFICIENTS[0])
_B5 = np.array(PADE_COEFFICIENTS[1])
_B7 = np.array(PADE_COEFFICIENTS[2])
_B9 = np.array(PADE_COEFFICIENTS[3])
_B13 = np.array(PADE_COEFFICIENTS[4])
def pade_degree(norm):
    """Pade degree and number of squarings for a matrix of 1-norm ``norm``.

    Parameters
    ----------
    norm : float
        ``||A||_1`` (finite, non-negative).

    Returns
    -------
    m, s : int
        The degree ``m`` in ``(3, 5, 7, 9, 13)`` and the number of
        squarings ``s`` (zero unless ``m = 13``), Higham (2005), Algorithm 2.3.
    """
    if norm <= _THETA[0]:
        return 3, 0
    if norm <= _THETA[1]:
        return 5, 0
    if norm <= _THETA[2]:
        return 7, 0
    if norm <= _THETA[3]:
        return 9, 0
    s = 0
    if norm > _THETA[4]:
        s = int(math.ceil(math.log2(norm / _THETA[4])))
        # log2 of a ratio just above a power of two may round down.
        while norm / 2.0**s > _THETA[4]:
            s += 1
    return 13, s
def expm_numpy(A: np.ndarray) -> np.ndarray:
    """The matrix exponential ``exp(A)`` (Higham 2005, Algorithm 2.3), in numpy.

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
    deg, s = pade_degree(float(np.abs(A).sum(axis=0).max(initial=0.0)))
    As = A * 2.0 ** (-s) if s > 0 else A
    eye = np.eye(m)
    A2 = As @ As
    if deg == 13:
        b = _B13
        A4 = A2 @ A2
        A6 = A4 @ A2
        U = As @ (A6 @ (b[13] * A6 + b[11] * A4 + b[9] * A2)
                  + b[7] * A6 + b[5] * A4 + b[3] * A2 + b[1] * eye)
        V = (A6 @ (b[12] * A6 + b[10] * A4 + b[8] * A2)
             + b[6] * A6 + b[4] * A4 + b[2] * A2 + b[0] * eye)
    else:
        b = {3: _B3, 5: _B5, 7: _B7, 9: _B9}[deg]
        power = eye
        odd = b[1] * eye
        V = b[0] * eye
        for i in range((deg - 1) // 2):
            power = power @ A2 if i else A2
            odd = odd + b[2 * i + 3] * power
            V = V + b[2 * i + 2] * power
        U = As @ odd
    X = np.linalg.solve(V - U, V + U)
    for _ in range(s):
        X = X @ X
    return X
