"""Linearisations of fjctl blocks that keep their signal names.

python-control's :meth:`control.NonlinearIOSystem.linearize` (and so
:func:`control.linearize`) names the states, inputs and outputs of the
resulting :class:`control.StateSpace` generically (``x[i]``, ``u[i]``,
``y[i]``) unless ``copy_names=True`` is passed.  For a block whose signals
are ``q[0]``, ``dq[0]``, ``theta[0]`` ... that loses what the rows and
columns of ``A, B, C, D`` mean, and a linearised block could no longer be
wired by signal name.  :class:`NamedLinearization` makes copying the names
the default for fjctl's blocks; every other argument is python-control's.
"""

from __future__ import annotations

from typing import Any

import control as ct

__all__ = ["NamedLinearization"]


class NamedLinearization(ct.NonlinearIOSystem):
    """Mixin: ``linearize`` copies the system's signal names by default.

    Put it before :class:`control.NonlinearIOSystem` in the bases of a
    system class (``class KernelSystem(NamedLinearization,
    ct.NonlinearIOSystem)``); it defines no constructor and no state.

    The linearised system is named by python-control's convention for
    copied names: ``config.defaults['iosys.linearized_system_name_prefix']``
    + name + ``config.defaults['iosys.linearized_system_name_suffix']``
    (``"plant$linearized"`` with the defaults).  An explicit ``name=``,
    ``states=``, ``inputs=`` or ``outputs=`` still overrides the copied
    names, and ``copy_names=False`` gives python-control's generic names.
    """

    def linearize(
        self,
        x0: Any,
        u0: Any = None,
        t: float = 0,
        params: dict[str, Any] | None = None,
        eps: float = 1e-6,
        copy_names: bool = True,
        **kwargs: Any,
    ) -> ct.StateSpace:
        """Linearise at a state and input; the result keeps this system's signal names.

        Parameters
        ----------
        x0 : array_like or control.OperatingPoint
            State (or operating point) at which to linearise; it need not be
            an equilibrium.
        u0 : array_like, optional
            Input at which to linearise (default zero, or the operating
            point's inputs).
        t : float
            Time of the linearisation.
        params : dict, optional
            Parameter values (the block's prefixed keys, e.g. ``"plant.K"``).
        eps : float
            Step of python-control's forward differences of ``_rhs`` and
            ``_out``.
        copy_names : bool
            Copy the state, input and output names and derive the system
            name (default True; python-control's default is False).
        **kwargs
            ``name``, ``states``, ``inputs``, ``outputs`` for the result, as
            in :func:`control.linearize`.

        Returns
        -------
        control.StateSpace
            ``A, B, C, D`` with rows and columns labelled as this system's
            states, inputs and outputs.
        """
        if not isinstance(copy_names, bool):
            raise TypeError(f"copy_names must be a bool, got {type(copy_names).__name__}")
        return super().linearize(
            x0, u0, t=t, params=params, eps=eps, copy_names=copy_names, **kwargs
        )
