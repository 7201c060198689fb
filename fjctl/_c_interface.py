"""The C interface of a robot model: every function and its arguments.

Plain data, importable without SymPy or a compiler: the code generator
(:mod:`fjctl.symbolic.ccode`) prints these signatures, and callers of the C
(:mod:`fjctl.ccore.models`, generated diagram code) read them.
"""

from __future__ import annotations

__all__ = ["C_INTERFACE", "c_parameters"]

# Arguments of every function of a model's C source, in order: (C type, name,
# length).  Lengths are expressions in n (links), np (parameters) and m (the
# columns argument); "" for a scalar.  Outputs are the non-const pointers.
_PIECES: dict[str, tuple[tuple[str, str, str], ...]] = {
    "mass_matrix": (("const double *", "q", "n"), ("const double *", "p", "np"),
                    ("double *", "out", "n*n")),
    "coriolis_matrix": (("const double *", "q", "n"), ("const double *", "dq", "n"),
                        ("const double *", "p", "np"), ("double *", "out", "n*n")),
    "gravity": (("const double *", "q", "n"), ("const double *", "p", "np"),
                ("double *", "out", "n")),
    "coriolis_vector": (("const double *", "q", "n"), ("const double *", "dq", "n"),
                        ("const double *", "p", "np"), ("double *", "out", "n")),
    "d_mass_a_dq": (("const double *", "q", "n"), ("const double *", "a", "n"),
                    ("const double *", "p", "np"), ("double *", "out", "n*n")),
    "d_coriolis_dq": (("const double *", "q", "n"), ("const double *", "dq", "n"),
                      ("const double *", "p", "np"), ("double *", "out", "n*n")),
    "d_coriolis_ddq": (("const double *", "q", "n"), ("const double *", "dq", "n"),
                       ("const double *", "p", "np"), ("double *", "out", "n*n")),
    "d_gravity_dq": (("const double *", "q", "n"), ("const double *", "p", "np"),
                     ("double *", "out", "n*n")),
    "potential_energy": (("const double *", "q", "n"), ("const double *", "p", "np"),
                         ("double *", "out", "1")),
}

_X = (("const double *", "x", "4*n"), ("const double *", "u", "n"),
      ("const double *", "p", "np"), ("const double *", "k", "n"),
      ("const double *", "j", "n"), ("const double *", "scale", "3"))

_COMPOSITION: dict[str, tuple[tuple[str, str, str], ...]] = {
    "lu_factor_in_place": (("double *", "a", "n*n"), ("int *", "piv", "n")),
    "lu_factor": (("const double *", "a", "n*n"), ("double *", "lu", "n*n"),
                  ("int *", "piv", "n")),
    "lu_solve_vector": (("const double *", "lu", "n*n"), ("const int *", "piv", "n"),
                        ("const double *", "b", "n"), ("double *", "out", "n")),
    "lu_solve_columns_in_place": (("const double *", "lu", "n*n"),
                                  ("const int *", "piv", "n"),
                                  ("double *", "b", "n*m"), ("int", "m", "")),
    "solve": (("const double *", "a", "n*n"), ("const double *", "b", "n"),
              ("double *", "out", "n")),
    "solve_owned": (("double *", "a", "n*n"), ("const double *", "b", "n"),
                    ("double *", "out", "n")),
    "inverse_owned": (("double *", "a", "n*n"), ("double *", "out", "n*n")),
    "matvec": (("const double *", "a", "n*n"), ("const double *", "x", "n"),
               ("double *", "out", "n")),
    "scaled_mass_matrix": (("const double *", "q", "n"), ("const double *", "p", "np"),
                           ("const double *", "scale", "3"), ("double *", "out", "n*n")),
    "bias": (("const double *", "q", "n"), ("const double *", "dq", "n"),
             ("const double *", "p", "np"), ("const double *", "scale", "3"),
             ("double *", "out", "n")),
    "link_acceleration": (("const double *", "q", "n"), ("const double *", "dq", "n"),
                          ("const double *", "z", "n"), ("const double *", "p", "np"),
                          ("const double *", "scale", "3"), ("double *", "out", "n")),
    "link_acceleration_partials": (("const double *", "q", "n"), ("const double *", "dq", "n"),
                                   ("const double *", "ddq", "n"),
                                   ("const double *", "p", "np"),
                                   ("const double *", "scale", "3"),
                                   ("double *", "out_q", "n*n"), ("double *", "out_dq", "n*n"),
                                   ("double *", "out_m", "n*n")),
    "dynamics_conventional": (*_X, ("double *", "out", "4*n")),
    "dynamics_new": (*_X, ("double *", "out", "4*n")),
    "jacobian_conventional": (*_X, ("double *", "out", "16*n*n")),
    "jacobian_new_exact": (*_X, ("double *", "out", "16*n*n")),
    "jacobian_new_paper": (*_X, ("double *", "out", "16*n*n")),
    "slow_manifold": (("const double *", "q", "n"), ("const double *", "dq", "n"),
                      ("const double *", "u_s", "n"), ("const double *", "p", "np"),
                      ("const double *", "j", "n"), ("const double *", "scale", "3"),
                      ("double *", "out", "n")),
}

#: Every function of a model's C source (without its prefix): a tuple of
#: ``(C type, argument name, length)`` per argument, in order.  Lengths are
#: expressions in ``n`` (links), ``np`` (parameters) and ``m`` (the columns
#: argument of ``lu_solve_columns_in_place``), ``""`` for a scalar.  Every
#: function returns ``void``; ``potential_energy`` exists only for a model
#: with a potential (``<PREFIX>HAS_POTENTIAL``), ``coriolis_vector`` only for
#: a Newton-Euler arm (``<prefix>HAS_CORIOLIS_VECTOR``).
C_INTERFACE: dict[str, tuple[tuple[str, str, str], ...]] = {**_PIECES, **_COMPOSITION}


def c_parameters(name: str) -> str:
    """The parameter list of function ``name`` as C, e.g. ``"const double *q, double *out"``.

    Parameters
    ----------
    name : str
        A key of :data:`C_INTERFACE`.

    Returns
    -------
    str
    """
    return ", ".join(ctype + ("" if ctype.endswith("*") else " ") + arg
                     for ctype, arg, _ in C_INTERFACE[name])
