"""The flexible-joint (Spong) model (1)-(3) in both state choices, symbolically.

Two state vectors are used by the paper's EKFs:

* the conventional state (38) ``x = [q, dq, theta, dtheta]`` with ``f`` of (39);
* the new state (45) ``x = [Z, dZ, theta, dtheta]``, ``Z = K (q - theta)``,
  with ``f`` of (46).

The map between them is linear: ``Z = K (q - theta)``, ``dZ = K (dq - dtheta)``,
and back ``q = theta + K^{-1} Z``, ``dq = dtheta + K^{-1} dZ`` (from (3)).

Jacobians provided:

* :meth:`FlexibleJointModel.jacobian_conventional` -- ``F`` of (40), the exact
  derivative of (39);
* :meth:`FlexibleJointModel.jacobian_new_paper` -- (47) exactly as printed,
  which treats ``M^{-1}``, ``C`` and ``G`` as constants;
* :meth:`FlexibleJointModel.jacobian_new_exact` -- the exact derivative of (46),
  in which ``M``, ``C``, ``G`` depend on ``q = theta + Z / K``;
* :meth:`FlexibleJointModel.measurement_jacobian` -- ``H = dh/dx`` of the
  measurement models of :mod:`fjctl.sensors` (motor encoders (41), plus
  joint-torque sensors or link encoders), in either state.

Each dynamics and Jacobian takes ``disturbance=True`` for the state
augmented with ``n`` link-side torques ``d`` (a random walk, ``dd/dt =
0`` in the model): ``M ddq + C dq + G + Z = d`` in (1).
"""

from __future__ import annotations

from dataclasses import dataclass

import sympy as sp

from .mechanics import SymbolicArm

__all__ = ["FlexibleJointModel", "flexible_joint_model"]


@dataclass(frozen=True)
class FlexibleJointModel:
    """Symbolic flexible-joint robot: a rigid arm plus joint springs and rotors.

    Parameters
    ----------
    arm : SymbolicArm
        The link-side dynamics ``M, C, G`` of (1).
    k : tuple of sympy.Symbol, length n
        Diagonal of the stiffness ``K`` of (3) (all equal when ``K = k I``).
    j : tuple of sympy.Symbol, length n
        Diagonal of the motor inertia ``J`` of (2).
    """

    arm: SymbolicArm
    k: tuple[sp.Symbol, ...]
    j: tuple[sp.Symbol, ...]

    @property
    def n(self) -> int:
        """Number of links."""
        return self.arm.n

    # -- symbols ------------------------------------------------------------
    @property
    def q(self) -> sp.Matrix:
        """Link positions ``q`` (column)."""
        return sp.Matrix(self.arm.q)

    @property
    def dq(self) -> sp.Matrix:
        """Link velocities ``dq`` (column)."""
        return sp.Matrix(self.arm.dq)

    @property
    def theta(self) -> sp.Matrix:
        """Motor positions ``theta`` (column)."""
        return sp.Matrix(sp.symbols(f"theta0:{self.n}", real=True))

    @property
    def dtheta(self) -> sp.Matrix:
        """Motor velocities ``dtheta`` (column)."""
        return sp.Matrix(sp.symbols(f"dtheta0:{self.n}", real=True))

    @property
    def Z(self) -> sp.Matrix:
        """Elastic torques ``Z`` of (3) (column)."""
        return sp.Matrix(sp.symbols(f"Z0:{self.n}", real=True))

    @property
    def dZ(self) -> sp.Matrix:
        """Elastic torque rates ``dZ`` (column)."""
        return sp.Matrix(sp.symbols(f"dZ0:{self.n}", real=True))

    @property
    def u(self) -> sp.Matrix:
        """Motor torques ``u`` of (2) (column)."""
        return sp.Matrix(sp.symbols(f"u0:{self.n}", real=True))

    @property
    def K(self) -> sp.Matrix:
        """Stiffness matrix ``K = diag(k)``."""
        return sp.diag(*self.k)

    @property
    def J(self) -> sp.Matrix:
        """Motor inertia matrix ``J = diag(j)``."""
        return sp.diag(*self.j)

    @property
    def d(self) -> sp.Matrix:
        """Link-side disturbance torques ``d`` of the augmented state (column)."""
        return sp.Matrix(sp.symbols(f"d0:{self.n}", real=True))

    def x_conventional(self, disturbance: bool = False) -> sp.Matrix:
        """Conventional state (38) ``[q, dq, theta, dtheta]`` (then ``d``)."""
        x = sp.Matrix.vstack(self.q, self.dq, self.theta, self.dtheta)
        return sp.Matrix.vstack(x, self.d) if disturbance else x

    def x_new(self, disturbance: bool = False) -> sp.Matrix:
        """New state (45) ``[Z, dZ, theta, dtheta]`` (then ``d``)."""
        x = sp.Matrix.vstack(self.Z, self.dZ, self.theta, self.dtheta)
        return sp.Matrix.vstack(x, self.d) if disturbance else x

    # -- state maps -----------------------------------------------------------
    def link_from_new(self) -> dict[sp.Symbol, sp.Expr]:
        """Substitution ``q = theta + K^{-1} Z``, ``dq = dtheta + K^{-1} dZ`` (3)."""
        Kinv = self.K.inv()
        qn = self.theta + Kinv * self.Z
        dqn = self.dtheta + Kinv * self.dZ
        return {
            **dict(zip(self.arm.q, qn, strict=True)),
            **dict(zip(self.arm.dq, dqn, strict=True)),
        }

    def new_from_conventional(self) -> sp.Matrix:
        """``[Z, dZ, theta, dtheta]`` expressed in the conventional state."""
        return sp.Matrix.vstack(
            self.K * (self.q - self.theta),
            self.K * (self.dq - self.dtheta),
            self.theta,
            self.dtheta,
        )

    def conventional_from_new(self) -> sp.Matrix:
        """``[q, dq, theta, dtheta]`` expressed in the new state."""
        sub = self.link_from_new()
        return sp.Matrix.vstack(
            self.q.subs(sub, simultaneous=True),
            self.dq.subs(sub, simultaneous=True),
            self.theta,
            self.dtheta,
        )

    # -- dynamics -----------------------------------------------------------------
    def link_acceleration(self, Z: sp.Matrix | None = None) -> sp.Matrix:
        """``ddq = -M^{-1} (C dq + G + Z)`` from (1), in ``q, dq`` and ``Z``."""
        arm = self.arm
        if Z is None:
            Z = self.K * (self.q - self.theta)
        rhs = -(arm.C * self.dq + arm.G + Z)
        return arm.M.LUsolve(rhs)

    def f_conventional(self, disturbance: bool = False) -> sp.Matrix:
        """``f(x)`` of (39) for the conventional state (38) (augmented with ``d``)."""
        Zc = self.K * (self.q - self.theta)
        ddq = self.link_acceleration(Zc - self.d if disturbance else Zc)
        ddtheta = self.J.inv() * (self.u + Zc)
        f = sp.Matrix.vstack(self.dq, ddq, self.dtheta, ddtheta)
        return sp.Matrix.vstack(f, sp.zeros(self.n, 1)) if disturbance else f

    def f_new(self, disturbance: bool = False) -> sp.Matrix:
        """``f(x)`` of (46) for the new state (45), ``q = theta + Z/K`` (augmented with ``d``)."""
        arm = self.arm
        Minv_b = arm.M.LUsolve(arm.C * self.dq + arm.G)
        Minv_Z = arm.M.LUsolve(self.Z - self.d if disturbance else self.Z)
        Jinv = self.J.inv()
        ddZ = -self.K * (Minv_Z + Jinv * self.Z + Minv_b + Jinv * self.u)
        ddZ = ddZ.subs(self.link_from_new(), simultaneous=True)
        ddtheta = Jinv * (self.u + self.Z)
        f = sp.Matrix.vstack(self.dZ, ddZ, self.dtheta, ddtheta)
        return sp.Matrix.vstack(f, sp.zeros(self.n, 1)) if disturbance else f

    # -- Jacobians ----------------------------------------------------------------
    def jacobian_conventional(self, disturbance: bool = False) -> sp.Matrix:
        """``F = df/dx`` of (40), exactly, by differentiating (39) (augmented with ``d``)."""
        return self.f_conventional(disturbance).jacobian(self.x_conventional(disturbance))

    def jacobian_new_exact(self, disturbance: bool = False) -> sp.Matrix:
        """Exact ``df/dx`` of (46), including ``dM/dq`` etc. through ``q = theta + Z/K``."""
        return self.f_new(disturbance).jacobian(self.x_new(disturbance))

    def jacobian_new_paper(self, disturbance: bool = False) -> sp.Matrix:
        """The new-state Jacobian (47) exactly as printed.

        ``[[0, I, 0, 0], [-K (M^{-1} + J^{-1}), 0, 0, 0], [0, 0, 0, I], [J^{-1}, 0, 0, 0]]``
        with ``M`` evaluated at ``q = theta + Z/K``; with the disturbance
        state, the column ``[0; K M^{-1}; 0; 0; 0]`` of ``d`` (``M^{-1}``
        held constant, as (47) holds it) and a zero row.
        """
        n = self.n
        I_n, O_n = sp.eye(n), sp.zeros(n, n)
        Minv = self.arm.M.inv().subs(self.link_from_new(), simultaneous=True)
        Jinv = self.J.inv()
        F = sp.Matrix.vstack(
            sp.Matrix.hstack(O_n, I_n, O_n, O_n),
            sp.Matrix.hstack(-self.K * (Minv + Jinv), O_n, O_n, O_n),
            sp.Matrix.hstack(O_n, O_n, O_n, I_n),
            sp.Matrix.hstack(Jinv, O_n, O_n, O_n),
        )
        if not disturbance:
            return F
        column = sp.Matrix.vstack(O_n, self.K * Minv, O_n, O_n)
        return sp.Matrix.vstack(sp.Matrix.hstack(F, column), sp.zeros(n, 5 * n))

    def measurement(self, sensors: str = "motor", state: str = "conventional") -> sp.Matrix:
        """The measurement ``y = h(x)`` of a model of :mod:`fjctl.sensors`.

        ``[theta, dtheta]`` (41), then for ``"motor+torque"`` the torque the
        joint transmits to the link, ``tau_J = K (theta - q)``, and for
        ``"motor+link"`` the link angle ``q``; in the new state ``q = theta
        + K^{-1} Z`` (3), so ``tau_J = -Z``.

        Parameters
        ----------
        sensors : {"motor", "motor+torque", "motor+link"}
        state : {"conventional", "new"}

        Returns
        -------
        sympy.Matrix
            A column of ``2n`` or ``3n`` expressions in the state's symbols.
        """
        if sensors not in ("motor", "motor+torque", "motor+link"):
            raise ValueError(f"sensors must be 'motor', 'motor+torque' or 'motor+link', "
                             f"got {sensors!r}")
        if state not in ("conventional", "new"):
            raise ValueError(f"state must be 'conventional' or 'new', got {state!r}")
        y = sp.Matrix.vstack(self.theta, self.dtheta)
        if sensors == "motor+torque":
            y = sp.Matrix.vstack(y, self.K * (self.theta - self.q))
        elif sensors == "motor+link":
            y = sp.Matrix.vstack(y, self.q)
        if state == "new":
            y = y.subs(self.link_from_new(), simultaneous=True).applyfunc(sp.expand)
        return y

    def measurement_jacobian(self, sensors: str = "motor", state: str = "conventional",
                             disturbance: bool = False) -> sp.Matrix:
        """``H = dh/dx`` of :meth:`measurement`; for ``"motor"`` the ``H`` of (41).

        Parameters
        ----------
        sensors : {"motor", "motor+torque", "motor+link"}
        state : {"conventional", "new"}
        disturbance : bool
            Differentiate with respect to the state augmented with ``d``
            (zero columns: no sensor reads ``d``).

        Returns
        -------
        sympy.Matrix
            ``(ny, m)``.  The default, ``y = [theta, dtheta]``, is the same
            in both states.
        """
        x = self.x_new(disturbance) if state == "new" else self.x_conventional(disturbance)
        return self.measurement(sensors, state).jacobian(x)

    # -- energy -------------------------------------------------------------------
    def total_energy(self) -> sp.Expr:
        """Links + motors + springs + gravity: the conserved quantity for ``u = 0``."""
        arm = self.arm
        if arm.V is None:
            raise ValueError("the arm's G is not a gradient, so it has no potential energy")
        e = self.q - self.theta
        springs = (e.T * self.K * e)[0, 0] / 2
        motors = (self.dtheta.T * self.J * self.dtheta)[0, 0] / 2
        return arm.kinetic_energy() + motors + springs + arm.V


def flexible_joint_model(arm: SymbolicArm, stiffness: str = "diagonal") -> FlexibleJointModel:
    """Attach joint springs and rotors to a rigid arm.

    Parameters
    ----------
    arm : SymbolicArm
        Link-side dynamics.
    stiffness : {"diagonal", "scalar"}
        ``"scalar"`` gives ``K = k I`` with one symbol ``k`` (the paper's
        assumption in Section 2, ``mu = 1/k``); ``"diagonal"`` gives
        ``K = diag(k0, ..., k_{n-1})``.  ``J`` is always diagonal.

    Returns
    -------
    FlexibleJointModel
    """
    if not isinstance(arm, SymbolicArm):
        raise TypeError(f"arm must be a SymbolicArm, got {type(arm).__name__}")
    n = arm.n
    if stiffness == "scalar":
        k = (sp.Symbol("k", positive=True),) * n
    elif stiffness == "diagonal":
        k = tuple(sp.symbols(f"k0:{n}", positive=True))
    else:
        raise ValueError(f"stiffness must be 'diagonal' or 'scalar', got {stiffness!r}")
    j = tuple(sp.symbols(f"j0:{n}", positive=True))
    return FlexibleJointModel(arm=arm, k=k, j=j)
