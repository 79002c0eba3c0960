"""Clarabel through CVXPY, with an O(nnz) restructuring of the parametrised cone program.

Used only by the CVXPY reference backend of the trajectory step
(``TrajectoryProblem(s, backend="cvxpy")``); the planning path assembles
Clarabel's data directly (:mod:`mavplan.optimize.conic`).

CVXPY's ``ConicSolver.format_constraints`` reorders the rows of the DPP problem
data tensor by multiplying it, reshaped to ``(rows, (variables + 1) *
(parameters + 1))`` columns, with sparse 0/1 spacing matrices.  SciPy's sparse
product costs O(columns) per cone group, which made the first solve of the
trajectory subproblem take ~1.5 s for a few thousand rows.  Every spacing
matrix has exactly one entry per column, so the product is a signed row
permutation: this solver builds the same matrices (with CVXPY's own
``get_spacing_matrix``) and applies them as an index map.  Everything else is
CVXPY's Clarabel interface unchanged; the result is checked against CVXPY's
own formatting in the tests.
"""

from __future__ import annotations

import time

import numpy as np
import scipy.sparse as sp
from cvxpy.constraints import SOC, ExpCone, NonNeg, Zero
from cvxpy.reductions.cone2cone.affine2direct import Dualize  # noqa: F401  (import order as in cvxpy)
from cvxpy.reductions.dcp2cone.cone_matrix_stuffing import ParamConeProg
from cvxpy.reductions.solvers.conic_solvers.clarabel_conif import CLARABEL
from cvxpy.reductions.solvers.conic_solvers.conic_solver import ConicSolver


def _block_rows(constr, exp_cone_order) -> tuple[np.ndarray, np.ndarray, int]:
    """For one constraint: new row of each old row, its sign, and the block's height."""
    size = constr.size
    if type(constr) is Zero:
        return np.arange(size), -np.ones(size), size
    if type(constr) is NonNeg:
        return np.arange(size), np.ones(size), size
    total_height = sum(arg.size for arg in constr.args)
    if type(constr) is SOC:
        x_dim = constr.args[1].shape[0] if constr.args[1].shape else 1
        t_spacer = ConicSolver.get_spacing_matrix(
            shape=(total_height, constr.args[0].size), spacing=x_dim, streak=1, num_blocks=constr.args[0].size, offset=0
        )
        x_spacer = ConicSolver.get_spacing_matrix(
            shape=(total_height, constr.args[1].size), spacing=1, streak=x_dim, num_blocks=constr.args[0].size, offset=1
        )
        block = sp.hstack([t_spacer, x_spacer])
    else:  # ExpCone
        block = sp.hstack(
            [
                ConicSolver.get_spacing_matrix(
                    shape=(total_height, arg.size),
                    spacing=len(exp_cone_order) - 1,
                    streak=1,
                    num_blocks=arg.size,
                    offset=exp_cone_order[i],
                )
                for i, arg in enumerate(constr.args)
            ]
        )
    block = sp.csc_matrix(block)
    if not np.all(np.diff(block.indptr) == 1):
        raise AssertionError("spacing matrix is not a row map")
    return block.indices.astype(np.int64), block.data.astype(float), block.shape[0]


class FastClarabel(CLARABEL):
    """CVXPY's Clarabel interface with the index-map restructuring (see module docstring)."""

    def __init__(self):
        super().__init__()
        self.seconds = 0.0  # wall time spent inside Clarabel (setup + solve), summed over calls

    def name(self):
        return "CLARABEL_FASTFORMAT"

    def solve_via_data(self, *args, **kwargs):
        t0 = time.perf_counter()
        try:
            return super().solve_via_data(*args, **kwargs)
        finally:
            self.seconds += time.perf_counter() - t0

    @classmethod
    def format_constraints(cls, problem, exp_cone_order):
        if any(type(c) not in (Zero, NonNeg, SOC, ExpCone) for c in problem.constraints):
            return super().format_constraints(problem, exp_cone_order)
        new_rows, signs = [], []
        height = 0
        for constr in problem.constraints:
            rows, sign, h = _block_rows(constr, exp_cone_order)
            new_rows.append(rows + height)
            signs.append(sign)
            height += h
        perm = np.concatenate(new_rows) if new_rows else np.zeros(0, dtype=np.int64)
        sign = np.concatenate(signs) if signs else np.zeros(0)
        m_old = perm.size
        tensor = problem.A.tocoo()
        row = tensor.row.astype(np.int64)
        var, old = np.divmod(row, m_old)
        restructured = sp.coo_matrix(
            (tensor.data * sign[old], (perm[old] + var * height, tensor.col.astype(np.int64))),
            shape=(height * (np.int64(problem.x.size) + 1), problem.A.shape[1]),
        ).tocsc()
        return ParamConeProg(
            problem.q,
            problem.x,
            restructured,
            problem.variables,
            problem.var_id_to_col,
            problem.constraints,
            problem.parameters,
            problem.param_id_to_col,
            P=problem.P,
            formatted=True,
            lower_bounds=problem.lower_bounds,
            upper_bounds=problem.upper_bounds,
            lb_tensor=problem.lb_tensor,
            ub_tensor=problem.ub_tensor,
            dir_cones=problem.dir_cones,
        )
