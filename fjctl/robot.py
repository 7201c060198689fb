"""The numeric flexible-joint robot model (1)-(3).

A :class:`FlexibleJointRobot` couples a generated arm module (``M``, ``C``,
``G`` and their derivatives, see :mod:`fjctl.symbolic.codegen`) with the
joint stiffness ``K`` and motor inertia ``J``.  Every block of fjctl takes
one; :mod:`fjctl.models` builds them.
"""

from __future__ import annotations

import importlib
import os
import sys
from pathlib import Path
from types import ModuleType
from typing import Any, Literal

import numpy as np

from ._validate import as_float, as_positive_vector, as_vector

__all__ = ["FlexibleJointRobot"]

State = Literal["conventional", "new"]
Form = Literal["exact", "paper"]

#: Configurations at which :class:`FlexibleJointRobot` checks that ``M(q)``
#: is positive definite (``q = 0`` and this many seeded random ones).
INERTIA_SAMPLES = 64
#: Smallest accepted ratio of the extreme eigenvalues of ``M(q)``.
INERTIA_CONDITION = 1.0e-12

_MODULE_ATTRIBUTES = ("N", "PARAMETERS", "MODEL_NAME", "mass_matrix", "gravity")


def _check_builtin_parameters(model: str, names: tuple[str, ...], values: np.ndarray) -> None:
    """Physical ranges of the parameters of a built-in arm model.

    The planar arms' ``(m, l, lc, I, g)`` (:func:`_check_planar_parameters`)
    and the payload mass ``m_p >= 0`` of ``paper_two_link_payload``.  A
    negative payload small enough to leave ``M(q)`` positive definite
    would pass the inertia check of :class:`FlexibleJointRobot` and
    describe no physical arm.  Derived models have no known ranges.
    """
    if model.startswith("planar_"):
        _check_planar_parameters(names, values)
    elif model == "paper_two_link_payload":
        for key, val in zip(names, values, strict=True):
            if key == "m_p" and not val >= 0:
                raise ValueError(f"parameters: payload mass m_p must be non-negative, got {val}")


def _check_planar_parameters(names: tuple[str, ...], values: np.ndarray) -> None:
    """Physical ranges of a planar arm's ``(m, l, lc, I, g)`` parameters.

    Masses are positive, lengths, centre-of-mass distances and inertias
    non-negative (a point mass has ``I = 0``), ``lc <= l``, and gravity
    non-negative.
    """
    by_name = dict(zip(names, values, strict=True))
    for key, val in by_name.items():
        kind = key.rstrip("0123456789")
        if kind == "m" and not val > 0:
            raise ValueError(f"parameters: link mass {key} must be positive, got {val}")
        if kind in ("l", "lc", "I") and not val >= 0:
            label = {"l": "link length", "lc": "centre-of-mass distance", "I": "link inertia"}
            raise ValueError(f"parameters: {label[kind]} {key} must be non-negative, got {val}")
        if kind == "g" and not val >= 0:
            raise ValueError(f"parameters: gravity g must be non-negative, got {val}")
        if kind == "lc":
            length = by_name.get("l" + key[2:])
            if length is not None and val > length:
                raise ValueError(
                    f"parameters: centre-of-mass distance {key} = {val} exceeds the link "
                    f"length l{key[2:]} = {length}"
                )


class FlexibleJointRobot:
    """An n-link flexible-joint robot, (1)-(3) of the paper.

    Parameters
    ----------
    module : module
        Generated arm module (from :mod:`fjctl._generated` or the cache).
    K : float or array_like, shape (n,)
        Joint stiffness diagonal (N m/rad), positive.
    J : float or array_like, shape (n,)
        Motor inertia diagonal (kg m^2), positive.
    parameters : array_like, optional
        Values of the module's ``PARAMETERS`` (physical link parameters);
        empty for models with numeric coefficients.
    name : str, optional
        Display name.
    scale : array_like, shape (3,), optional
        Factors on ``M``, ``C``, ``G`` (see :meth:`perturbed`); default ones.

    Attributes
    ----------
    n : int
        Number of links.
    K, J : ndarray, shape (n,)
        Diagonals of the stiffness and motor-inertia matrices.
    parameters : ndarray
        Arm parameter vector ``p`` passed to the generated code.
    scale : ndarray, shape (3,)
        ``[s_M, s_C, s_G]``.
    """

    def __init__(
        self,
        module: ModuleType,
        K: Any,
        J: Any,
        parameters: Any = (),
        *,
        name: str | None = None,
        scale: Any = (1.0, 1.0, 1.0),
    ) -> None:
        missing = [a for a in _MODULE_ATTRIBUTES if not hasattr(module, a)]
        if not isinstance(module, ModuleType) or missing:
            raise TypeError(
                "module must be a generated arm module (fjctl._generated.* or from "
                f"fjctl.derive), got {type(module).__name__} {module!r}"
            )
        if name is not None and not isinstance(name, str):
            raise TypeError(f"name must be a string or None, got {type(name).__name__}")
        self.module = module
        self.n: int = int(module.N)
        self.K = as_positive_vector(K, self.n, "K")
        self.J = as_positive_vector(J, self.n, "J")
        n_par = len(module.PARAMETERS)
        self.parameters = as_vector(parameters, n_par, "parameters")
        self.scale = as_positive_vector(scale, 3, "scale")
        self.name = name or str(module.MODEL_NAME)
        _check_builtin_parameters(str(module.MODEL_NAME), tuple(module.PARAMETERS),
                                  self.parameters)
        self._check_inertia()
        for arr in (self.K, self.J, self.parameters, self.scale):
            arr.setflags(write=False)

    def _check_inertia(self) -> None:
        """ValueError unless ``M(q)`` is symmetric positive definite where sampled.

        ``M`` is checked (finite, symmetric, and the ratio of its extreme
        eigenvalues above :data:`INERTIA_CONDITION`) at ``q = 0``
        and at :data:`INERTIA_SAMPLES` configurations drawn uniformly from
        ``[-pi, pi]^n`` by ``numpy.random.default_rng(0)``.  An inertia matrix
        of a revolute arm is ``2 pi``-periodic in each joint, so this box
        covers every configuration; non-physical parameters (a negative mass
        or inertia, an indefinite user ``M``) make ``M`` indefinite on a
        whole region, not at isolated points, and a region covering a
        tenth of the box is missed by 64 samples with probability
        ``0.9 ** 64 < 0.2 %``.  A sampled check is not a proof of definiteness
        everywhere; it costs a few milliseconds once per robot, and the
        seed makes it deterministic.  ``G(q)`` must be finite at the same
        configurations.
        """
        rng = np.random.default_rng(0)
        samples = rng.uniform(-np.pi, np.pi, (INERTIA_SAMPLES, self.n))
        configs = np.vstack([np.zeros(self.n), samples])
        for q in configs:
            with np.errstate(all="ignore"):
                Mq = self.scale[0] * np.asarray(self.module.mass_matrix(q, self.parameters), float)
                Gq = np.asarray(self.module.gravity(q, self.parameters), float)
            eig = np.linalg.eigvalsh(Mq) if Mq.shape == (self.n, self.n) and np.all(
                np.isfinite(Mq)) else None
            if (eig is not None and np.all(np.isfinite(Gq)) and eig[0] > INERTIA_CONDITION * eig[-1]
                    and np.allclose(Mq, Mq.T, rtol=1e-10, atol=0.0)):
                continue  # the common case: no message to format
            where = f"at q = {np.array2string(q, precision=3)}"
            if eig is None:
                raise ValueError(f"{self.name}: the inertia matrix M(q) is not finite {where}")
            if not np.all(np.isfinite(Gq)):
                raise ValueError(f"{self.name}: the gravity torque G(q) is not finite {where}")
            if not np.allclose(Mq, Mq.T, rtol=1e-10, atol=0.0):
                raise ValueError(f"{self.name}: the inertia matrix M(q) is not symmetric {where}")
            # eig[0] <= eig[-1], so this also fails for eig[-1] <= 0
            if not eig[0] > INERTIA_CONDITION * eig[-1]:
                raise ValueError(
                    f"{self.name}: the inertia matrix M(q) must be positive definite, but "
                    f"{where} its eigenvalues are {eig}; check the masses, inertias and "
                    "lengths (parameters) or the symbolic M"
                )

    # -- construction helpers ---------------------------------------------------
    def perturbed(
        self, mass: float = 1.0, coriolis: float = 1.0, gravity: float = 1.0
    ) -> FlexibleJointRobot:
        """A copy whose ``M``, ``C``, ``G`` are multiplied by the given factors.

        The paper's Section 7 sets the uncertainties ``Delta M``, ``Delta C``,
        ``Delta G`` to 20 % of ``M``, ``C``, ``G``: ``perturbed(1.2, 1.2, 1.2)``
        is that plant (a physically consistent arm, 20 % heavier), while
        controllers and estimators keep the nominal robot.

        Parameters
        ----------
        mass, coriolis, gravity : float
            Positive factors, composed with any existing scale.

        Returns
        -------
        FlexibleJointRobot
        """
        factors = np.array([
            as_float(mass, "mass", positive=True),
            as_float(coriolis, "coriolis", positive=True),
            as_float(gravity, "gravity", positive=True),
        ])
        return FlexibleJointRobot(
            self.module,
            self.K,
            self.J,
            self.parameters,
            name=f"{self.name} (perturbed)",
            scale=self.scale * factors,
        )

    def with_joints(self, K: Any = None, J: Any = None) -> FlexibleJointRobot:
        """A copy with other joint stiffness ``K`` and/or motor inertia ``J``."""
        return FlexibleJointRobot(
            self.module,
            self.K if K is None else K,
            self.J if J is None else J,
            self.parameters,
            name=self.name,
            scale=self.scale,
        )

    def kernels(self) -> ModuleType:
        """The kernel functions of this robot's arm: its generated module.

        The generated pieces (``M``, ``C``, ``G`` and their partial
        derivatives) and their composition into the dynamics (39), (46),
        the Jacobians (40), (47) and the exact new-state Jacobian, and the
        slow manifold (11), on plain float64 arrays with the trailing
        arguments ``(p, k, j, scale)`` (:attr:`kernel_args`).  These are the
        raw kernels: they do not check the shapes of their arguments (the
        methods of this class do).
        """
        return self.module

    @property
    def kernel_args(self) -> tuple[np.ndarray, np.ndarray, np.ndarray, np.ndarray]:
        """``(p, k, j, scale)``, the trailing arguments of every kernel."""
        return self.parameters, self.K, self.J, self.scale

    def __repr__(self) -> str:
        return f"FlexibleJointRobot(name={self.name!r}, n={self.n}, K={self.K}, J={self.J})"

    def __reduce__(self) -> tuple[Any, ...]:
        # A module object does not pickle: the robot pickles as its model's
        # module name and file (a built-in arm, or a derived one in the
        # cache) and its numbers, and is rebuilt (and checked) on loading.
        return (
            _restore_robot,
            (self.module.__name__, getattr(self.module, "__file__", None), self.K.copy(),
             self.J.copy(), self.parameters.copy(), self.name, self.scale.copy()),
        )

    # -- link-side dynamics -------------------------------------------------------
    def M(self, q: Any) -> np.ndarray:
        """Inertia matrix ``M(q)``, shape (n, n)."""
        q = as_vector(q, self.n, "q")
        return self.scale[0] * self.module.mass_matrix(q, self.parameters)

    def C(self, q: Any, dq: Any) -> np.ndarray:
        """Coriolis matrix ``C(q, dq)``, shape (n, n)."""
        q, dq = as_vector(q, self.n, "q"), as_vector(dq, self.n, "dq")
        return self.scale[1] * self.module.coriolis_matrix(q, dq, self.parameters)

    def G(self, q: Any) -> np.ndarray:
        """Gravity torque ``G(q)``, shape (n,)."""
        q = as_vector(q, self.n, "q")
        return self.scale[2] * self.module.gravity(q, self.parameters)

    def potential_energy(self, q: Any) -> float:
        """Gravitational potential ``V(q)`` with ``dV/dq = G``.

        Raises
        ------
        NotImplementedError
            If the model's ``G`` is not a gradient.
        """
        if not self.module.HAS_POTENTIAL:
            raise NotImplementedError(f"{self.name}: G is not a gradient; no potential energy")
        q = as_vector(q, self.n, "q")
        return float(self.scale[2] * self.module.potential_energy(q, self.parameters))

    def total_energy(self, x: Any) -> float:
        """Links + motors + springs + gravity, for the conventional state (38)."""
        x = self._state(x)
        n = self.n
        q, dq, th, dth = x[:n], x[n : 2 * n], x[2 * n : 3 * n], x[3 * n :]
        kinetic = 0.5 * dq @ self.M(q) @ dq + 0.5 * dth @ (self.J * dth)
        spring = 0.5 * (q - th) @ (self.K * (q - th))
        return float(kinetic + spring + self.potential_energy(q))

    # -- flexible-joint dynamics ----------------------------------------------------
    def _state(self, x: Any) -> np.ndarray:
        return as_vector(x, 4 * self.n, "x")

    @staticmethod
    def _check_state_name(state: str) -> None:
        if not isinstance(state, str) or state not in ("conventional", "new"):
            raise ValueError(f"state must be 'conventional' or 'new', got {state!r}")

    def dynamics(self, x: Any, u: Any, state: State = "conventional") -> np.ndarray:
        """``dx/dt`` of (39) (``state="conventional"``) or (46) (``state="new"``).

        Parameters
        ----------
        x : array_like, shape (4n,)
            ``[q, dq, theta, dtheta]`` (38) or ``[Z, dZ, theta, dtheta]`` (45).
        u : array_like, shape (n,)
            Motor torque of (2).
        state : {"conventional", "new"}

        Returns
        -------
        ndarray, shape (4n,)

        Raises
        ------
        OverflowError
            If ``dx/dt`` overflows float64 (a state or torque far outside
            any physical range, e.g. ``x = 1e200``): never an ``inf``.
        """
        self._check_state_name(state)
        x, u = self._state(x), as_vector(u, self.n, "u")
        ker = self.kernels()
        f = ker.dynamics_conventional if state == "conventional" else ker.dynamics_new
        with np.errstate(over="ignore", invalid="ignore"):
            out = f(x, u, *self.kernel_args)
        return _finite_result(out, "FlexibleJointRobot.dynamics", x, u)

    def jacobian(
        self, x: Any, u: Any, state: State = "conventional", form: Form = "exact"
    ) -> np.ndarray:
        """The 4n x 4n Jacobian ``df/dx`` used by the EKFs (42)-(44).

        Parameters
        ----------
        x : array_like, shape (4n,)
            State in the chosen coordinates.
        u : array_like, shape (n,)
            Motor torque.
        state : {"conventional", "new"}
        form : {"exact", "paper"}
            ``"exact"`` differentiates (39) or (46) exactly.  ``"paper"`` is
            (47) for the new state, which holds ``M^{-1}``, ``C``, ``G``
            constant although ``q = theta + Z/K``; for the conventional state
            it is (40), which *is* the exact derivative of (39) (the printed
            ``F1``, ``F3`` carry notational slips: ``(dM/dq) dq`` stands for
            ``(dM/dq) ddq`` and ``F3 = +M^{-1} K``), so it equals ``"exact"``.

        Returns
        -------
        ndarray, shape (4n, 4n)

        Raises
        ------
        OverflowError
            If the Jacobian overflows float64 (as :meth:`dynamics`).
        """
        self._check_state_name(state)
        if not isinstance(form, str) or form not in ("exact", "paper"):
            raise ValueError(f"form must be 'exact' or 'paper', got {form!r}")
        x, u = self._state(x), as_vector(u, self.n, "u")
        ker = self.kernels()
        if state == "conventional":
            f = ker.jacobian_conventional
        else:
            f = ker.jacobian_new_exact if form == "exact" else ker.jacobian_new_paper
        with np.errstate(over="ignore", invalid="ignore"):
            out = f(x, u, *self.kernel_args)
        return _finite_result(out, "FlexibleJointRobot.jacobian", x, u)

    def slow_manifold(self, q: Any, dq: Any, u_s: Any) -> np.ndarray:
        """``h_s`` of (11): the elastic torque on the slow manifold."""
        q, dq = as_vector(q, self.n, "q"), as_vector(dq, self.n, "dq")
        u_s = as_vector(u_s, self.n, "u_s")
        return self.kernels().slow_manifold(q, dq, u_s, self.parameters, self.J, self.scale)

    # -- state maps (3) ---------------------------------------------------------------
    def conventional_to_new(self, x: Any) -> np.ndarray:
        """Map ``[q, dq, theta, dtheta]`` to ``[Z, dZ, theta, dtheta]``, ``Z = K (q - theta)``."""
        x = self._state(x)
        n = self.n
        out = x.copy()
        out[:n] = self.K * (x[:n] - x[2 * n : 3 * n])
        out[n : 2 * n] = self.K * (x[n : 2 * n] - x[3 * n :])
        return out

    def new_to_conventional(self, x: Any) -> np.ndarray:
        """Map ``[Z, dZ, theta, dtheta]`` to ``[q, dq, theta, dtheta]``, ``q = theta + Z/K``."""
        x = self._state(x)
        n = self.n
        out = x.copy()
        out[:n] = x[2 * n : 3 * n] + x[:n] / self.K
        out[n : 2 * n] = x[3 * n :] + x[n : 2 * n] / self.K
        return out


def _finite_result(out: np.ndarray, what: str, x: np.ndarray, u: np.ndarray) -> np.ndarray:
    """``out``, or OverflowError if an entry is not finite (``x`` and ``u`` are finite)."""
    out = np.asarray(out)
    if not np.all(np.isfinite(out)):
        bad = int(np.count_nonzero(~np.isfinite(out)))
        raise OverflowError(
            f"{what}: the result overflows float64 ({bad} of {out.size} entries inf or NaN) "
            f"for finite x (largest |x| = {float(np.max(np.abs(x))):.3g}) and u (largest "
            f"|u| = {float(np.max(np.abs(u), initial=0.0)):.3g}): the state or torque is far "
            "outside the range the model is evaluated in")
    return out


def _model_module(name: str, path: str | None) -> ModuleType:
    """The arm module ``name``: already imported, a built-in one, or the cached file ``path``."""
    module = sys.modules.get(name)
    if module is not None:
        return module
    if name.startswith("fjctl._generated."):
        return importlib.import_module(name)
    if path is None or not os.path.isfile(path):
        raise ValueError(
            f"cannot restore a robot of model module {name!r}: its file {path!r} does not "
            "exist (a derived model is cached per machine; derive it again with "
            "fjctl.models or fjctl.derive)"
        )
    from ._cache import import_file

    return import_file(name, Path(path))


def _restore_robot(
    module_name: str, path: str | None, K: np.ndarray, J: np.ndarray, parameters: np.ndarray,
    name: str, scale: np.ndarray,
) -> FlexibleJointRobot:
    """Rebuild a pickled :class:`FlexibleJointRobot` (see its ``__reduce__``)."""
    return FlexibleJointRobot(_model_module(module_name, path), K, J, parameters, name=name,
                              scale=scale)
