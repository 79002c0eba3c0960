"""The optimizer: Algorithm 1 of MODEL.md and the paper's benchmark schemes.

``optimize(scenario, scheme)`` returns a :class:`~mavplan.solution.Solution`
whose throughput is the true worst-case objective of mavplan.model.  Radius
scaling ("No error exists") and "No angle" are applied by the caller with
``scenario.with_radius_scale(s)`` / ``scenario.without_angle_limits()``.
"""

from __future__ import annotations

from collections.abc import Callable

from mavplan.errors import InputError, Problem
from mavplan.scenario import Scenario
from mavplan.solution import IterationRecord, Solution

SCHEMES = ("joint", "no-opt", "only-traj")


def optimize(
    scenario: Scenario,
    scheme: str = "joint",
    *,
    on_iteration: Callable[[IterationRecord], None] | None = None,
) -> Solution:
    """Plan ``scenario`` with ``scheme`` in {"joint", "no-opt", "only-traj"}; raises JobError if no feasible start exists."""
    if scheme not in SCHEMES:
        raise InputError(Problem("--scheme", scheme, "one of " + ", ".join(SCHEMES)))
    from mavplan.optimize.bcd import run_scheme  # cvxpy is imported only when planning

    return run_scheme(scenario, scheme, on_iteration=on_iteration)


__all__ = ["optimize", "SCHEMES", "IterationRecord"]
