"""Model selection: the validation set spans the training ranges and stays off the scored grids; the scores."""
import numpy as np
import pytest

from crashseat_env.agents.selection import VALIDATION_RANGES, Selector, selection_score, validation_grid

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


def test_the_arcsine_validation_grid_is_the_latin_hypercube_mapped_to_the_corners():
    """Each coordinate's k-th smallest lies in the arcsine image of the k-th stratum, so the strata crowd near both
    ends of every range: a quarter of the points within 5 % of an end on each axis, against 10 % uniformly."""
    x = _values(validation_grid(CONFIG, sampling="arcsine"))
    k = np.arange(48)
    for j, (key, rounding) in enumerate(zip(VALIDATION_RANGES, (0.05, 0.05, 0.005, 0.005))):
        lo, hi = CONFIG[key]
        ordered = np.sort(x[:, j])
        edges = lo + (hi - lo) * np.sin(0.5 * np.pi * np.arange(49) / 48) ** 2
        assert np.all(ordered >= edges[k] - rounding - 1e-9) and np.all(ordered <= edges[k + 1] + rounding + 1e-9), key
        near = np.mean((ordered - lo < 0.05 * (hi - lo)) | (hi - ordered < 0.05 * (hi - lo)))
        assert near >= 0.25, key
    with pytest.raises(ValueError, match="sampling"):
        validation_grid(CONFIG, sampling="corners")


def test_validation_grid_is_fixed_and_follows_the_ranges_not_the_seed():
    a, b = validation_grid(CONFIG), validation_grid({**CONFIG, "seed": 7})
    assert [(s["occupant"], s["equipment_kg"], s["pulse"].name) for s in a] == \
        [(s["occupant"], s["equipment_kg"], s["pulse"].name) for s in b]
    narrow = validation_grid({**CONFIG, "occupant_mass_kg": [80.0, 90.0]}, n=8)
    assert all(80.0 <= s["occupant"] <= 90.0 for s in narrow) and len(narrow) == 8


def test_validation_scenarios_are_not_on_the_scored_grids():
    from crashseat_env.reports.results import scored_grids

    scored = {(s["occupant"], s["equipment_kg"]) for g in scored_grids().values() for s in g}
    assert not any((s["occupant"], s["equipment_kg"]) in scored for s in validation_grid(CONFIG))


def test_validation_pulse_has_the_drawn_peak_and_velocity_change():
    from crashseat_env.physics.pulses import FT, G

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


def _evaluation(peaks, hits=None):
    hits = [False] * len(peaks) if hits is None else hits
    return [{"peak_lumbar_N": p, "lumbar_iarv_ratio": p / 6672.0, "end_stop_hit": h} for p, h in zip(peaks, hits)]


#: Five evaluations of a 3-crash grid (step, peaks, hits) and the bound the oracle solves for those crashes.
EVALUATIONS = [(1024, [9000.0, 8000.0, 7000.0], None), (2048, [7000.0, 6500.0, 6000.0], None),
               (3072, [7200.0, 6000.0, 6100.0], [False, True, False]), (4096, [6500.0, 6000.0, 5900.0], None),
               (5120, [6600.0, 6100.0, 6000.0], None)]
BOUND = np.array([6000.0, 5500.0, 5400.0])


def _verdicts(selector, arrive_after):
    """Play EVALUATIONS through ``selector`` with the bound arriving after the first ``arrive_after`` of them
    (0: from the start, as an in-process solve); evaluations before it are held with their step as token."""
    out = []
    if arrive_after == 0:
        out += selector.bound_arrived(BOUND)
    for i, (t, peaks, hits) in enumerate(EVALUATIONS):
        if selector.waiting:
            selector.hold(t, _evaluation(peaks, hits), token=f"pending/step{t}.zip")
        else:
            out.append(selector.records(t, _evaluation(peaks, hits)))
        if i + 1 == arrive_after:
            out += selector.bound_arrived(BOUND)
    if selector.held:          # training ended before the bound: it is waited for
        out += selector.bound_arrived(BOUND)
    return out


@pytest.mark.parametrize("select_by", ["oracle", "validation"])
@pytest.mark.parametrize("arrive_after", [1, 3, 5])
def test_evaluations_held_for_the_bound_keep_the_model_an_in_process_bound_keeps(select_by, arrive_after):
    now = _verdicts(Selector(select_by), 0)
    late = _verdicts(Selector(select_by), arrive_after)
    assert [v.num_timesteps for v in late] == [t for t, _, _ in EVALUATIONS]      # every evaluation, in order
    assert [(v.num_timesteps, v.result, v.best) for v in late] == [(v.num_timesteps, v.result, v.best) for v in now]
    for v in late:               # the held ones name the unit saved when they were made, and say they were late
        held = v.num_timesteps <= EVALUATIONS[arrive_after - 1][0]
        assert v.late == held and v.token == (f"pending/step{v.num_timesteps}.zip" if held else None)
    kept = [v for v in late if v.best][-1]
    assert kept.num_timesteps == 4096 and kept.selection == {"score": kept.result["score"], "num_timesteps": 4096,
                                                              "select_by": select_by}


def test_a_resumed_selector_keeps_its_best_score_and_iarv_needs_no_bound():
    selector = Selector("iarv", best=0.9)
    assert not selector.waiting
    worse = selector.records(1024, _evaluation([7000.0, 6500.0, 6000.0]))     # mean peak / IARV about 0.97
    assert not worse.best and selector.best == 0.9
    better = selector.records(2048, _evaluation([5000.0, 5000.0, 5000.0]))
    assert better.best and selector.best == better.result["score"] < 0.9
    ride = Selector("validation", needs_bound=False)                        # ride-crash: results come scored
    assert not ride.waiting and ride.scored(0, {"mean_return": 2.0, "score": -2.0}).best


def test_a_selector_refuses_to_score_without_the_bound_and_a_bad_mode():
    selector = Selector("oracle")
    assert selector.waiting
    with pytest.raises(ValueError, match="has not arrived: hold it"):
        selector.records(1024, _evaluation([7000.0, 6500.0, 6000.0]))
    with pytest.raises(ValueError, match="select_by must be one of iarv, oracle, validation, got 'peak'"):
        Selector("peak")
