"""Limits of one integration: bounds on the states, budgets of evaluations and wall time."""

from __future__ import annotations

from dataclasses import dataclass

import numpy as np

__all__ = ["COMPILED_METHODS", "IntegrationLimits", "IntegrationStopped"]


#: SciPy method names the C core integrates (fjctl.ccore, step for step as SciPy).
COMPILED_METHODS = ("RK45", "BDF")

class IntegrationStopped(RuntimeError):
    """An integration stopped by one of its :class:`IntegrationLimits`.

    Parameters
    ----------
    reason : {"bound", "non-finite", "rhs_calls", "wall_time"}
        Which limit: a state left its bound, a state is not finite, or a
        budget (right-hand-side evaluations, wall time) is exhausted.
    t : float
        Time reached (s): that of the offending state, or of the last
        accepted step when a budget ran out.
    index : int
        Index of the offending state (-1 for a budget).
    value : float
        The offending state's value (NaN for a budget).
    bound : float
        Its bound (NaN for a budget).
    used, limit : float
        Budget used and allowed (0 for a state).
    """

    def __init__(
        self, reason: str, t: float, *, index: int = -1, value: float = np.nan,
        bound: float = np.nan, used: float = 0.0, limit: float = 0.0,
    ) -> None:
        self.reason, self.t, self.index = reason, float(t), int(index)
        self.value, self.bound = float(value), float(bound)
        self.used, self.limit = used, limit
        if reason in ("bound", "non-finite"):
            text = (f"state {index} = {value:.6g} (bound {bound:.6g}) at t = {t:.6g} s")
        else:
            text = f"{reason} budget exhausted ({used:.6g} of {limit:.6g}) at t = {t:.6g} s"
        super().__init__(text)


@dataclass(frozen=True)
class IntegrationLimits:
    """Bounds on the states and budgets of one integration.

    Parameters
    ----------
    state_bound : ndarray, shape (n,), optional
        ``|y[i]| <= state_bound[i]`` for every accepted state (``inf``: no
        bound).  A non-finite state is out of bounds for any bound.  Default:
        no bounds, only the finiteness check.
    max_rhs_calls : int, optional
        Largest number of right-hand-side evaluations, those of a compiled
        BDF's finite-difference Jacobians included (default: none).
    max_wall_time : float, optional
        Largest wall time (s) of the integration (default: none).  The
        compiled loops check it each time they return to Python (after
        ``chunk`` accepted steps or a fixed number of evaluations).

    Raises
    ------
    ValueError
        If a bound or budget is not positive (or NaN).
    """

    state_bound: np.ndarray | None = None
    max_rhs_calls: int | None = None
    max_wall_time: float | None = None

    def __post_init__(self) -> None:
        if self.state_bound is not None:
            bound = np.asarray(self.state_bound, dtype=float).reshape(-1)
            if not np.all(bound > 0):
                raise ValueError(f"state_bound must be positive (inf for none), got {bound}")
            object.__setattr__(self, "state_bound", bound)
        if self.max_rhs_calls is not None and not (
            isinstance(self.max_rhs_calls, (int, np.integer))
            and not isinstance(self.max_rhs_calls, bool) and self.max_rhs_calls > 0
        ):
            raise ValueError(
                f"max_rhs_calls must be a positive integer, got {self.max_rhs_calls!r}"
            )
        if self.max_wall_time is not None and not float(self.max_wall_time) > 0:
            raise ValueError(f"max_wall_time must be positive, got {self.max_wall_time!r}")

    def bound_vector(self, n: int) -> np.ndarray:
        """``state_bound`` as a contiguous vector of ``n`` entries (``inf`` if unset)."""
        if self.state_bound is None:
            return np.full(n, np.inf)
        if self.state_bound.shape != (n,):
            raise ValueError(
                f"state_bound must have {n} entries (one per state), got {self.state_bound.size}"
            )
        return np.ascontiguousarray(self.state_bound)

    def rhs_budget(self) -> int:
        """``max_rhs_calls``, or the largest int64 when unset."""
        return int(np.iinfo(np.int64).max if self.max_rhs_calls is None else self.max_rhs_calls)

    def check_state(self, t: float, y: np.ndarray) -> None:
        """Raise :class:`IntegrationStopped` if ``y`` is out of bounds or not finite."""
        y = np.asarray(y, dtype=float)
        bound = self.bound_vector(y.size)
        bad = ~(np.abs(y) <= bound)
        if np.any(bad):
            i = int(np.argmax(bad))
            reason = "bound" if np.isfinite(y[i]) else "non-finite"
            raise IntegrationStopped(reason, t, index=i, value=float(y[i]), bound=float(bound[i]))

    def check_budgets(self, t: float, calls: int, elapsed: float) -> None:
        """Raise :class:`IntegrationStopped` if a budget is exhausted."""
        if calls >= self.rhs_budget():
            raise IntegrationStopped("rhs_calls", t, used=calls, limit=self.rhs_budget())
        if self.max_wall_time is not None and elapsed > self.max_wall_time:
            raise IntegrationStopped(
                "wall_time", t, used=elapsed, limit=float(self.max_wall_time)
            )
