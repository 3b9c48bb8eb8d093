"""The task: the telescoping rewards, their terms and weights, and the episode's end."""
from __future__ import annotations

import numpy as np
import pytest
from gymnasium.vector import AutoresetMode

import crashseat_env  # noqa: F401  (registers CrashSeat-v1)
from crashseat_env.envs.env import CrashSeatVectorEnv
from crashseat_env.physics.params import DEFAULT_SEAT_MASS_KG, OCCUPANT_PRESETS
from crashseat_env.physics.pulses import G
from crashseat_env.tasks.task import RewardWeights

from envtools import SUMMARY_KEYS, TERM_KEYS, run_constant


# --------------------------------------------------------- task semantics --
def _expected_episode_return(info, occupant="50M", seat=DEFAULT_SEAT_MASS_KG, equipment=0.0):
    """The telescoped episode return of task.reward's docstring, from the episode summary."""
    head, thorax, abdomen, pelvis, thigh, _calf_foot = OCCUPANT_PRESETS[occupant]
    static_lumbar = (head + thorax + abdomen + equipment) * G
    peak, iarv = info["peak_lumbar_N"], info["iarv_N"]
    r = -RewardWeights().peak * (peak - static_lumbar) / iarv
    if peak > iarv:
        r += -10.0 * (peak / iarv - 1.0) - 1.0
    if info["end_stop_hit"]:
        stroking = head + thorax + abdomen + pelvis + thigh + seat + equipment
        r += -1.0 - 0.5 * stroking * info["end_stop_impact_mps"] ** 2 / 1000.0
    return r


@pytest.mark.parametrize("action", [0.0, 0.3, 1.0])
def test_episode_terminates_at_rest_and_return_telescopes(action):
    env, rec = run_constant(action, occupant="50M", pulse="paper")
    n = len(rec["rew"])
    assert rec["term"][-1] is True and rec["trunc"][-1] is False
    assert not any(rec["term"][:-1]) and not any(rec["trunc"])
    assert n < 250  # ended before max_episode_s = 0.25 s
    last = rec["info"][-1]
    for k in SUMMARY_KEYS:
        assert k in last, k
        assert k not in rec["info"][-2], k  # the summary only comes with the last step
    assert last["iarv_N"] == 6205.0
    assert last["lumbar_iarv_ratio"] == pytest.approx(last["peak_lumbar_N"] / 6205.0, rel=1e-12)
    assert 0 < last["stroke_max_m"] <= 0.45
    assert last["t_s"] > env.scenario["pulse_duration_s"]
    # the seat is at rest relative to the floor at the end: stroke rate observation 0
    assert rec["obs"][-1][1] == 0.0
    # the end-stop reward is paid in one step at most here (single entry), so the summary gives the formula
    es_steps = sum(1 for i in rec["info"][1:] if i["reward_end_stop"] != 0.0)
    assert es_steps == (1 if last["end_stop_hit"] else 0)
    assert sum(rec["rew"]) == pytest.approx(_expected_episode_return(last), abs=1e-9)


def test_return_telescopes_with_equipment_and_truncation():
    env, rec = run_constant(0.4, occupant="95M", pulse="paper", equipment_kg=10.0, max_episode_s=0.06)
    assert rec["trunc"][-1] and len(rec["rew"]) == 60
    last = rec["info"][-1]
    assert not last["end_stop_hit"]
    assert sum(rec["rew"]) == pytest.approx(_expected_episode_return(last, "95M", equipment=10.0), abs=1e-9)


@pytest.mark.parametrize("occupant,pulse", [("5F", "far27"), ("95M", "paper")])
def test_peak_rel_reward_telescopes_over_the_full_stroke_load(occupant, pulse):
    """With peak 0 and peak_rel 1 the peak term sums to -(peak - static) over the full-stroke load of task.py."""
    env, rec = run_constant(0.3, occupant=occupant, pulse=pulse, reward_weights={"peak": 0.0, "peak_rel": 1.0})
    last = rec["info"][-1]
    head, thorax, abdomen = OCCUPANT_PRESETS[occupant][:3]
    static_lumbar = (head + thorax + abdomen) * G
    dv, duration = env.scenario["pulse_dv_mps"], env.scenario["pulse_duration_s"]
    decel = dv ** 2 / (2 * (0.381 + dv * duration / 2))
    reference = static_lumbar * (1 + decel / G)
    peak_sum = sum(i["reward_peak"] for i in rec["info"][1:])
    assert peak_sum == pytest.approx(-(last["peak_lumbar_N"] - static_lumbar) / reference, rel=1e-9)
    assert peak_sum < -0.3       # a real penalty: the 0.3 command is far from the best peak


def test_reward_ranks_safe_controller_above_unsafe_ones():
    returns, summaries = {}, {}
    for a in (-1.0, 0.3, 1.0):
        _, rec = run_constant(a, occupant="50M", pulse="paper")
        returns[a] = sum(rec["rew"])
        summaries[a] = rec["info"][-1]
    safe, zero, full = summaries[0.3], summaries[-1.0], summaries[1.0]
    assert safe["peak_lumbar_N"] < safe["iarv_N"] and not safe["end_stop_hit"]
    assert zero["end_stop_hit"]
    assert full["peak_lumbar_N"] > full["iarv_N"] and not full["end_stop_hit"]
    assert returns[0.3] > returns[-1.0]
    assert returns[0.3] > returns[1.0]
    # the documented bands (default peak weight 3): a safe episode in (-3, 0], 3 per unit rise of its peak over
    # IARV; every other pays at least 1 more than its own peak's rise costs
    w = RewardWeights().peak
    assert w == 3.0
    assert -w < returns[0.3] <= 0.0
    static = sum(OCCUPANT_PRESETS["50M"][:3]) * G / 6205.0
    for a in (-1.0, 1.0):
        peak_cost = w * (summaries[a]["lumbar_iarv_ratio"] - static)
        assert returns[a] <= -peak_cost - 1.0


def test_reward_terms_sum_to_reward_every_step():
    env = CrashSeatVectorEnv(3, randomize=True, autoreset_mode=AutoresetMode.SAME_STEP, max_episode_s=0.1,
                             reward_weights={"iarv": 3.0, "end_stop_energy": 2.0})
    env.reset(seed=21)
    gen = np.random.default_rng(0)
    nonzero = {k: False for k in TERM_KEYS}
    for _ in range(120):
        _, r, term, trunc, info = env.step(gen.uniform(-1, 0.2, (3, 1)))
        done = term | trunc
        # SAME_STEP: a finished system's step data is in final_info (as with SyncVectorEnv)
        final = info.get("final_info", {})
        terms = {k: np.where(done, final[k] if k in final else 0.0, info[k]) for k in TERM_KEYS}
        total = terms["reward_peak"] + terms["reward_iarv"] + terms["reward_end_stop"]
        np.testing.assert_allclose(r, total, rtol=0, atol=1e-12)
        for k in TERM_KEYS:
            assert np.all(info["_" + k] == ~done)
            if done.any():
                assert np.all(final["_" + k] == done)
            assert np.all(terms[k] <= 0.0)
            nonzero[k] |= bool(np.any(terms[k] != 0))
    assert all(nonzero.values()), nonzero


def test_reward_weights_scale_terms():
    _, base = run_constant(0.0, occupant="50M", max_episode_s=0.08, reward_weights={"peak": 1.0})
    _, double = run_constant(0.0, occupant="50M", max_episode_s=0.08,
                             reward_weights={"peak": 2.0, "iarv": 20.0, "iarv_event": 2.0, "end_stop_event": 2.0,
                                             "end_stop_energy": 2.0})
    np.testing.assert_allclose(double["rew"], 2 * np.array(base["rew"]), rtol=1e-12, atol=1e-15)


def test_terminate_on_end_stop_speed():
    limit = 1.0
    _, rec = run_constant(-1.0, occupant="50M", pulse="paper", terminate_on_end_stop_mps=limit)
    assert rec["term"][-1] and len(rec["rew"]) < 250
    last = rec["info"][-1]
    assert last["end_stop_hit"] and last["end_stop_impact_mps"] > limit
    # without the option the same run goes on after the end-stop hit
    _, rec2 = run_constant(-1.0, occupant="50M", pulse="paper")
    assert len(rec2["rew"]) > len(rec["rew"])
    for x, y in zip(rec["obs"], rec2["obs"]):
        np.testing.assert_array_equal(x, y)
