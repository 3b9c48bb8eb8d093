"""The oracle's LP solve (crashseat_env.baselines.lp): linprog's answers, bit for bit, whichever path runs."""
import numpy as np
import pytest
import scipy.optimize

from crashseat_env.baselines import lp, oracle
from crashseat_env.physics.params import make_params


@pytest.fixture(scope="module")
def oracle_lps():
    """The LPs of a short oracle solve (two scenarios, a few rounds), as the optimiser builds them."""
    recorded = []
    solve = lp.solve_lp

    def record(c, A, b, lb, ub, direct=True):
        recorded.append(tuple(np.array(v, dtype=np.float64) for v in (c, A, b, lb, ub)))
        return solve(c, A, b, lb, ub, direct)

    oracle.solve_lp = record
    try:
        params = make_params(occupant=["50M", "95M"], pulse=["paper", "severe"], absorber="mrea",
                             equipment_kg=[0.0, 20.0])
        oracle.solve_batch(params, max_rounds=6, restarts=0, starts="constant-ideal,hold-25ms")
    finally:
        oracle.solve_lp = solve
    assert len(recorded) >= 10
    return recorded


def _linprog(c, A, b, lb, ub):
    res = scipy.optimize.linprog(c, A_ub=A, b_ub=b, bounds=list(zip(lb, ub)), method="highs")
    return (res.x, res.fun) if res.status == 0 else None


def test_the_oracles_lps_get_linprogs_solutions_bit_for_bit(oracle_lps):
    for c, A, b, lb, ub in oracle_lps:
        want, got = _linprog(c, A, b, lb, ub), lp.solve_lp(c, A, b, lb, ub)
        assert want is not None and got is not None
        assert got[1] == want[1]
        np.testing.assert_array_equal(got[0], want[0])


def test_an_infeasible_lp_has_no_solution():
    c = np.array([0.0, 1.0])
    A = np.array([[1.0, -1.0]])                 # x - z <= -1 with x >= 0 and z <= -5: infeasible
    b = np.array([-1.0])
    lb, ub = np.array([0.0, -np.inf]), np.array([1.0, -5.0])
    assert _linprog(c, A, b, lb, ub) is None
    assert lp.solve_lp(c, A, b, lb, ub) is None
    assert lp.solve_lp(c, A, b, lb, ub, direct=False) is None


def test_the_direct_path_runs_where_scipy_bundles_highs():
    pytest.importorskip("scipy.optimize._highspy._core")
    assert lp.backend() == "highs-direct"


def test_a_direct_path_that_answers_otherwise_is_not_used(monkeypatch):
    monkeypatch.setattr(lp, "_SOLVER", [])
    monkeypatch.setattr(lp.DirectHighs, "solve", lambda self, c, A, b, lb, ub: (np.zeros(len(c)), 0.0))
    assert lp.backend() == "linprog"
    c, A, b, lb, ub = lp._check_lps()[0]
    got, want = lp.solve_lp(c, A, b, lb, ub), _linprog(c, A, b, lb, ub)
    assert got[1] == want[1] and np.array_equal(got[0], want[0])
