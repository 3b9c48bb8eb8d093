"""The oracle's linear programs: HiGHS called as ``scipy.optimize.linprog(method="highs")`` calls it.

This module owns :func:`solve_lp`, the one LP solve of the oracle's optimiser (``min c.x`` subject to
``A x <= b`` and bounds).  ``linprog`` spends more time around HiGHS than HiGHS spends solving these small
dense LPs: it cleans and checks its inputs, builds a sparse matrix, and, per call, validates every solver
option through a new options manager.  :class:`DirectHighs` hands the same model to the same HiGHS (the
build bundled in SciPy, ``scipy.optimize._highspy``) with the same options, once validated, and applies
``linprog``'s own acceptance test; so it returns ``linprog``'s solution bit for bit (the LPs are degenerate,
and another solver or option would pick another optimal vertex: ``baselines/oracle.py``'s bounds would move).

The bundled module is private to SciPy.  The direct path is therefore checked against ``linprog`` on a few
degenerate LPs the first time it is used in a process; if the module is missing, or any answer differs, every
solve goes through ``linprog`` (:func:`backend` says which ran).  ``tests/test_oracle_lp.py`` compares the two
on the oracle's own LPs.
"""
from __future__ import annotations

import math

import numpy as np

#: ``linprog``'s feasibility check of a HiGHS solution (``_linprog_util._check_result``: ``sqrt(tol) * 10`` with
#: its default ``tol`` 1e-9).
_FEASIBILITY_TOL = math.sqrt(1e-9) * 10


def _linprog(c, A, b, lb, ub):
    from scipy.optimize import linprog

    res = linprog(c, A_ub=A, b_ub=b, bounds=list(zip(lb, ub)), method="highs")
    return (res.x, float(res.fun)) if res.status == 0 else None


class DirectHighs:
    """HiGHS with ``linprog(method="highs")``'s default options, validated once: one fresh solver per LP (as
    ``linprog`` makes one), so that no basis carries over from one LP to the next."""

    def __init__(self):
        from scipy.optimize._highspy import _core        # the HiGHS build linprog uses (private to SciPy)

        self._h = _core
        options = _core.HighsOptions()
        # linprog's options that are not None (``_linprog_highs``); "sense" is the model's, minimise
        options.presolve = "on"
        options.highs_debug_level = _core.HighsDebugLevel.kHighsDebugLevelNone
        options.log_to_console = False
        options.output_flag = False
        options.simplex_strategy = _core.simplex_constants.SimplexStrategy.kSimplexStrategyDual
        self._options = options

    def solve(self, c, A, b, lb, ub):
        """``(x, objective)`` of ``min c.x`` s.t. ``A x <= b``, ``lb <= x <= ub`` (dense ``A``; infinite bounds
        allowed), or None where ``linprog`` reports a status other than 0."""
        h = self._h
        A = np.asarray(A, dtype=np.float64)
        m, n = A.shape
        # the matrix as linprog passes it: compressed columns of the nonzero entries, rows in order
        cols, rows = np.nonzero(A.T)
        lp = h.HighsLp()
        lp.num_col_ = n
        lp.num_row_ = m
        lp.a_matrix_.num_col_ = n
        lp.a_matrix_.num_row_ = m
        lp.a_matrix_.format_ = h.MatrixFormat.kColwise
        lp.col_cost_ = np.asarray(c, dtype=np.float64)
        lp.col_lower_ = np.asarray(lb, dtype=np.float64)
        lp.col_upper_ = np.asarray(ub, dtype=np.float64)
        lp.row_lower_ = np.full(m, -np.inf)
        lp.row_upper_ = np.asarray(b, dtype=np.float64)
        lp.a_matrix_.start_ = np.concatenate(([0], np.cumsum(np.bincount(cols, minlength=n)))).astype(np.int32)
        lp.a_matrix_.index_ = rows.astype(np.int32)
        lp.a_matrix_.value_ = A.T[cols, rows]
        highs = h._Highs()
        if highs.passOptions(self._options) == h.HighsStatus.kError or highs.passModel(lp) == h.HighsStatus.kError \
                or highs.run() == h.HighsStatus.kError or highs.getModelStatus() != h.HighsModelStatus.kOptimal:
            return None
        x = np.array(highs.getSolution().col_value)
        fun = highs.getInfo().objective_function_value
        slack = np.asarray(b, dtype=np.float64) - np.array(highs.getSolution().row_value)
        tol = _FEASIBILITY_TOL
        if (np.isnan(x).any() or math.isnan(fun) or np.isnan(slack).any() or not np.all(
                (x >= np.asarray(lb) - tol) & (x <= np.asarray(ub) + tol)) or (slack < -tol).any()):
            return None                          # linprog's status 4: "does not satisfy the constraints"
        return x, float(fun)


def _check_lps() -> list:
    """Small degenerate LPs shaped like the oracle's (a peak over samples, free knots, a penalised
    constraint), one infeasible: the direct path must answer each as linprog does."""
    rng = np.random.default_rng(20261225)
    lps = []
    for k, m, con in ((6, 5, True), (9, 12, False), (4, 3, True)):
        A = np.zeros((m + con, k + 2))
        A[:m, :k] = rng.normal(size=(m, k)) * (rng.random((m, k)) < 0.6)
        A[:m, k] = -1.0
        b = -rng.random(m + con)
        if con:
            A[m, :k] = rng.normal(size=k)
            A[m, k + 1] = -1.0
        c = np.zeros(k + 2)
        c[k], c[k + 1] = 1.0, (10.0 if con else 0.0)
        lb = np.r_[np.full(k, -0.05), -np.inf, 0.0]
        ub = np.r_[np.full(k, 0.05), np.inf, np.inf if con else 0.0]
        lb[1] = ub[1] = 0.0                      # a pinned knot
        lps.append((c, A, b, lb, ub))
    c, A, b, lb, ub = lps[1]
    lps.append((c, A, np.r_[b[:-1], -1e3], lb, np.r_[ub[:-2], -1e9, 0.0]))   # infeasible: z bounded far below
    return lps


_SOLVER: list = []       # [DirectHighs or None], once per process


def _same(a, b) -> bool:
    if a is None or b is None:
        return a is None and b is None
    return a[1] == b[1] and a[0].shape == b[0].shape and bool(np.all(a[0] == b[0]))


def _direct_solver():
    if not _SOLVER:
        try:
            solver = DirectHighs()
            ok = all(_same(solver.solve(*lp), _linprog(*lp)) for lp in _check_lps())
        except Exception:                        # any change of SciPy's private module: linprog itself
            ok = False
        _SOLVER.append(solver if ok else None)
    return _SOLVER[0]


def backend() -> str:
    """Which solve :func:`solve_lp` uses in this process: ``"highs-direct"`` or ``"linprog"``."""
    return "highs-direct" if _direct_solver() is not None else "linprog"


def solve_lp(c, A, b, lb, ub, direct: bool = True):
    """``(x, objective)`` of ``min c.x`` s.t. ``A x <= b``, ``lb <= x <= ub``, or None where
    ``linprog(method="highs")`` gives a status other than 0; ``linprog``'s solution, bit for bit, through
    :class:`DirectHighs` where it passed its check (``direct=False``: through ``linprog`` itself)."""
    solver = _direct_solver() if direct else None
    return solver.solve(c, A, b, lb, ub) if solver is not None else _linprog(c, A, b, lb, ub)
