"""Model selection: the validation set spans the training ranges and stays off the scored grids; the scores."""
import numpy as np
import pytest

from crashseat_env.agents.selection import VALIDATION_RANGES, selection_score, validation_grid

CONFIG = {"occupant_mass_kg": [45.0, 110.0], "equipment_kg": [0.0, 20.0], "dv_ftps": [27.0, 50.0],
          "peak_g": [27.0, 51.0], "validation_scenarios": 48}


def _values(grid):
    return np.array([[s["occupant"], s["equipment_kg"], s["pulse"].dv_ftps, s["pulse"].peak_g] for s in grid])


def test_validation_grid_is_a_latin_hypercube_of_the_training_ranges():
    grid = validation_grid(CONFIG)
    x = _values(grid)
    assert x.shape == (48, 4)
    k = np.arange(48)
    for j, (key, rounding) in enumerate(zip(VALIDATION_RANGES, (0.05, 0.05, 0.005, 0.005))):
        lo, hi = CONFIG[key]
        width = (hi - lo) / 48
        ordered = np.sort(x[:, j])                         # the k-th smallest lies in the k-th stratum
        assert np.all(ordered >= lo + k * width - rounding - 1e-9), key
        assert np.all(ordered <= lo + (k + 1) * width + rounding + 1e-9), key
        assert lo <= ordered[0] and ordered[-1] <= hi, key


def test_validation_grid_is_fixed_and_follows_the_ranges_not_the_seed():
    a, b = validation_grid(CONFIG), validation_grid({**CONFIG, "seed": 7})
    assert [(s["occupant"], s["equipment_kg"], s["pulse"].name) for s in a] == \
        [(s["occupant"], s["equipment_kg"], s["pulse"].name) for s in b]
    narrow = validation_grid({**CONFIG, "occupant_mass_kg": [80.0, 90.0]}, n=8)
    assert all(80.0 <= s["occupant"] <= 90.0 for s in narrow) and len(narrow) == 8


def test_validation_scenarios_are_not_on_the_scored_grids():
    from crashseat_env.results import scored_grids

    scored = {(s["occupant"], s["equipment_kg"]) for g in scored_grids().values() for s in g}
    assert not any((s["occupant"], s["equipment_kg"]) in scored for s in validation_grid(CONFIG))


def test_validation_pulse_has_the_drawn_peak_and_velocity_change():
    from crashseat_env.pulses import FT, G

    for s in validation_grid(CONFIG, n=3):
        p = s["pulse"]
        assert p.shape == "triangle" and p.name == f"tri{p.peak_g:g}g{p.dv_ftps:g}fps"
        assert abs(np.max(p.accel_mps2) / G - p.peak_g) < 0.02 * p.peak_g
        assert abs(np.sum(p.accel_mps2) * p.table_dt_s / FT - p.dv_ftps) < 0.02 * p.dv_ftps


def _records(peaks, hits, iarv=4000.0):
    return [{"peak_lumbar_N": p, "lumbar_iarv_ratio": p / iarv, "end_stop_hit": h} for p, h in zip(peaks, hits)]


def test_selection_scores():
    recs = _records([2000.0, 3000.0, 5000.0], [False, True, False])
    bound = np.array([2000.0, 2500.0, 4000.0])
    iarv = selection_score("iarv", recs)
    assert iarv["score"] == pytest.approx((0.5 + 0.75 + 1.25) / 3 + 1) and iarv["end_stop_hits"] == 1
    oracle = selection_score("oracle", recs, bound)
    assert oracle["score"] == pytest.approx((1.0 + 1.2 + 1.25) / 3 + 1 / 3)
    val = selection_score("validation", recs, bound)
    assert val["score"] == pytest.approx(oracle["score"] + 1.25)
    assert val["worst_peak_over_bound"] == pytest.approx(1.25)


def test_selection_score_bad_input():
    with pytest.raises(ValueError, match="select_by must be one of iarv, oracle, validation, got 'best'"):
        selection_score("best", _records([1.0], [False]))
    with pytest.raises(ValueError, match="needs the bound of each of the 2 scenarios"):
        selection_score("validation", _records([1.0, 2.0], [False, False]), np.array([1.0]))
    with pytest.raises(ValueError, match="validation_scenarios must be a positive integer, got 0"):
        validation_grid(CONFIG, n=0)
