"""Speed planner's solve policy: a solve stopped at the iteration cap is retried only when an LP finds it feasible."""

from __future__ import annotations

import numpy as np
import pytest

from gcpgp_opt.opt.speed_plan import _solve_retry
from solvers.speed_qp import SpeedQP, SpeedQPProblem, stop_line_upper_bound
from solvers.status import SolveStatus

N, DT = 81, 0.1
T = DT * np.arange(N)


def _stop(stop_m: float) -> SpeedQPProblem:
    return SpeedQPProblem(
        v_max=np.full(N, 20.0),
        s_hi=stop_line_upper_bound(T, stop_m, 0.0),
        s_lo=np.full(N, -np.inf),
        s_ref=15.0 * T,
        v_ref=np.full(N, 15.0),
        init=(0.0, 15.0, 0.0),
    )


class _Counting(SpeedQP):
    """A speed QP that stops after 2 ADMM iterations (no certificate either way) and counts its solves."""

    def __init__(self) -> None:
        super().__init__(osqp_settings={"max_iter": 2})
        self.tolerances: list[float] = []

    def solve(self, prob: SpeedQPProblem, tolerance_scale: float = 1.0):  # type: ignore[override]
        self.tolerances.append(tolerance_scale)
        return super().solve(prob, tolerance_scale)


@pytest.mark.parametrize(("stop_m", "retried"), [(10.0, False), (200.0, True)])
def test_iteration_cap_retries_only_a_feasible_problem(stop_m, retried):
    qp = _Counting()
    res = _solve_retry(qp, _stop(stop_m))
    assert len(qp.tolerances) == (2 if retried else 1)
    if not retried:
        assert res.status is SolveStatus.INFEASIBLE and "infeasible (LP)" in res.message
    else:
        assert qp.tolerances[1] > 1.0
