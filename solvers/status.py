"""Solver status enum shared by every solver in this package.

Error-handling convention (all solvers):

* **Programming errors** -- wrong array shapes, non-positive knot counts or step sizes, bad constructor
  parameters -- raise ``ValueError`` immediately (they cannot be fixed at run time).
* **Per-cycle data problems** -- NaN/inf in the data, crossed bounds (``lo > hi``), a solver that cannot find
  a solution -- never raise: the solver returns its result dataclass with an explicit, non-OK
  :class:`SolveStatus` and a human-readable ``message``. Crossed bounds are reported as ``INFEASIBLE`` (the
  feasible set is empty), non-finite data as ``INVALID_INPUT``.
"""

from __future__ import annotations

import enum


class SolveStatus(enum.Enum):
    """Outcome of one solve.

    OPTIMAL: converged to the requested tolerances.
    INACCURATE: a solution is returned but only to loose tolerances (OSQP ``solved inaccurate``); check
        ``max_violation`` before using it.
    INFEASIBLE: the problem has no feasible point (solver certificate, or crossed bounds detected up front).
    MAX_ITER: iteration or time limit hit without convergence.
    INVALID_INPUT: non-finite data; nothing was solved.
    FAILED: any other solver failure (dual infeasible, non-convex, exception).
    FALLBACK: the primary method failed and a documented fallback produced the result (see the result's
        ``fallback`` field).
    """

    OPTIMAL = "optimal"
    INACCURATE = "inaccurate"
    INFEASIBLE = "infeasible"
    MAX_ITER = "max_iter"
    INVALID_INPUT = "invalid_input"
    FAILED = "failed"
    FALLBACK = "fallback"

    @property
    def has_solution(self) -> bool:
        """True when the result carries usable (finite) arrays: OPTIMAL, INACCURATE or FALLBACK."""
        return self in (SolveStatus.OPTIMAL, SolveStatus.INACCURATE, SolveStatus.FALLBACK)


def from_osqp_status(status_val: int) -> SolveStatus:
    """Map an OSQP 1.x ``info.status_val`` (``osqp.SolverStatus`` codes) to :class:`SolveStatus`.

    Compares against the ``osqp.SolverStatus`` enum, never against literal 0.6-era codes.
    """
    import osqp  # local import: keep ``import solvers`` free of solver libraries

    st = osqp.SolverStatus
    if status_val == st.OSQP_SOLVED:
        return SolveStatus.OPTIMAL
    if status_val == st.OSQP_SOLVED_INACCURATE:
        return SolveStatus.INACCURATE
    if status_val in (st.OSQP_PRIMAL_INFEASIBLE, st.OSQP_PRIMAL_INFEASIBLE_INACCURATE):
        return SolveStatus.INFEASIBLE
    if status_val in (st.OSQP_MAX_ITER_REACHED, st.OSQP_TIME_LIMIT_REACHED):
        return SolveStatus.MAX_ITER
    return SolveStatus.FAILED
