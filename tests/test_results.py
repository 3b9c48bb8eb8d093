"""docs/RESULTS.md's generator: how it describes the robust policy's model selection."""
from crashseat_env.reports.results import _selection_note


def test_selection_note_names_the_evaluation_condition_of_the_robust_run():
    robust = {"sensor_noise_std": 0.01, "mr_lag_s": [0.0, 0.02]}
    assert "noise 0.01 and a 10 ms lag" in _selection_note({**robust, "eval_condition": "training"})
    # runs from before eval_condition existed, and runs that asked for it, were evaluated noise-free
    assert "without noise or lag" in _selection_note(robust)
    assert "without noise or lag" in _selection_note({**robust, "eval_condition": "nominal"})


def test_selection_note_says_which_scenarios_the_best_model_was_kept_on():
    grid = _selection_note({"select_by": "iarv"})
    assert "on the default grid (`select_by` iarv)" in grid and "the held-out set is" in grid
    assert "on the default grid (`select_by` iarv)" in _selection_note({})     # older runs: the default then
    val = _selection_note({"select_by": "validation", "validation_scenarios": 48})
    assert "on 48 validation scenarios drawn from its training ranges" in val and "both are unseen" in val


def test_the_causal_reference_section_names_the_knobs_it_was_measured_with():
    from crashseat_env.baselines.mpc_ce import tuned_params
    from crashseat_env.reports.results import knobs_note

    note = knobs_note()
    knobs = tuned_params()
    assert f"hedge `{knobs.get('hedge', 'guard')}`" in note
    assert f"{1e3 * knobs.get('stroke_margin_m', 0.003):g} mm" in note
    for start in knobs.get("starts", "constant-ideal").split(","):
        assert start in note
