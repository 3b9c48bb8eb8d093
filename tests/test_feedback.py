"""The sensor-feedback yardsticks (baselines/feedback.py): causal, tuned by their command, valid parameters."""
import json

import numpy as np
import pytest

from crashseat_env.baselines import SENSOR_FEEDBACK, get_policy
from crashseat_env.baselines import feedback as fb
from crashseat_env.baselines import tune_feedback as tf
from crashseat_env.envs.env import CrashSeatVectorEnv
from crashseat_env.physics.params import MR_MAX_FORCE_N
from crashseat_env.reports.results import scored_grids


@pytest.mark.parametrize("name", fb.NAMES)
def test_laws_are_causal_they_act_on_observations_alone(name):
    """With the scenario withheld (None) the law acts as it does with it: it never reads the scenario."""
    env = CrashSeatVectorEnv(6, occupant=["5F", "50M", "95M"] * 2, pulse=["paper", "severe"] * 3)
    obs, _ = env.reset(seed=0)
    law = get_policy(name)
    assert not law.uses_scenario
    from crashseat_env.evaluation.policy import ScenarioView

    view = ScenarioView(env.model.params, env.time_s, env.dt)
    for _ in range(60):
        a = law.act(obs, None)
        np.testing.assert_array_equal(a, law.act(obs, view))
        assert np.all((a >= 0) & (a <= MR_MAX_FORCE_N))
        obs, *_ = env.step(a[:, None] / (0.5 * MR_MAX_FORCE_N) - 1.0)


@pytest.mark.parametrize("name", ["vlea", "soft-landing"])
def test_static_laws_hold_one_force_per_crash_set_by_the_occupant(name):
    law = get_policy(name)
    env = CrashSeatVectorEnv(3, occupant=["5F", "50M", "95M"], pulse="far27")
    obs, _ = env.reset(seed=0)
    first = law.act(obs, None)
    assert first[0] < first[1] < first[2]                    # heavier occupant, higher stroking load
    for _ in range(40):
        obs, *_ = env.step(first[:, None] / (0.5 * MR_MAX_FORCE_N) - 1.0)
        np.testing.assert_allclose(law.act(obs, None), first)


def test_bad_parameters_are_refused():
    with pytest.raises(ValueError, match="margin_m"):
        fb.FeedbackLaw("soft-landing", margin_m=0.5)
    with pytest.raises(ValueError, match="gain"):
        fb.FeedbackLaw("soft-landing", gain=-1.0)
    with pytest.raises(ValueError, match="unknown parameter"):
        fb.FeedbackLaw("vlea", gain=1.0)
    with pytest.raises(ValueError, match="unknown feedback law"):
        fb.FeedbackLaw("bang-bang")


def test_tuning_crashes_are_fixed_and_off_the_scored_grids():
    a, b = tf.tuning_crashes(16), tf.tuning_crashes(16)
    assert [c["occupant"] for c in a] == [c["occupant"] for c in b]
    scored = {(s["occupant"], s["equipment_kg"]) for g in scored_grids().values() for s in g}
    assert not any((c["occupant"], c["equipment_kg"]) in scored for c in tf.tuning_crashes())


def test_shipped_parameters_come_from_the_command_and_load():
    data = json.loads(fb.TUNED_FILE.read_text())
    assert data["command"] == "python -m crashseat_env.baselines.tune_feedback" and not data["quick"]
    assert data["crashes"]["count"] == tf.TUNING_CRASHES
    for name in fb.NAMES:
        law = fb.tuned(name)
        for key, value in data["laws"][name]["params"].items():
            assert float(law.params[key]) == value
    assert set(fb.NAMES) < set(SENSOR_FEEDBACK)


@pytest.mark.slow
def test_quick_tuning_writes_a_file_that_loads(tmp_path):
    out = tmp_path / "tuned.json"
    assert tf.main(["--quick", "--out", str(out)]) == 0
    data = json.loads(out.read_text())
    assert data["quick"] is True and set(data["laws"]) == set(fb.NAMES)
    for name in fb.NAMES:
        assert data["laws"][name]["score"] >= data["laws"][name]["mean_iarv_ratio"]
        fb.tuned(name, out)


def test_yardstick_targets_name_the_best_law_and_judge_each_row():
    from crashseat_env.reports.results import yardstick_targets

    def recs(pol, ratios, hits):
        return [{"policy": pol, "oracle_ratio": v, "end_stop_hit": h} for v, h in zip(ratios, hits)]

    data = {g: {"records": recs("learned", [1.0, 1.2], [0, 1]) + recs("soft-landing-feedback", [1.1, 1.3], [0, 0])
                + recs("vlea", [1.4, 1.5], [0, 0]) + recs("oracle", [1.0, 1.0], [0, 0])}
            for g in ("default", "held-out")}
    rows = yardstick_targets(data, "learned")
    assert [ok for _, _, ok in rows] == [False, False, True, True, True]
    assert "(soft-landing-feedback)" in rows[2][0] and rows[2][1] == "1.100 vs 1.200 (+8.3 %)"
    assert len(yardstick_targets(data, "learned", ratio_limits=None)) == 3   # the robust section's rows
