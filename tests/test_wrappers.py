"""Tests of agents/wrappers.py's observation history: training and evaluation stack alike."""
from __future__ import annotations

import numpy as np
import pytest
from gymnasium import spaces

from crashseat_env.agents.policy import SB3Policy
from crashseat_env.agents.wrappers import (RELATIVE_CENTER, RELATIVE_SPAN, History, ObsHistory, RelativeAction,
                             check_history_lags, reference_force_N)
from crashseat_env import make_sb3_vec_env
from crashseat_env.evaluation.evaluate import run_policy

LAGS = [2, 5]


def test_obs_history_stacks_now_and_lagged_observations_padded_with_the_first():
    h = ObsHistory(LAGS)
    h.start(np.array([[0.0], [100.0]]))
    rows = [h.stacked()]
    for t in range(1, 8):
        h.push(np.array([[float(t)], [100.0 + t]]))
        rows.append(h.stacked())
    for t, row in enumerate(rows):
        want = [[t, max(t - 2, 0), max(t - 5, 0)], [100 + t, 100 + max(t - 2, 0), 100 + max(t - 5, 0)]]
        np.testing.assert_array_equal(row, want)


def test_obs_history_restarts_only_the_masked_systems_and_pushes_only_masked_rows():
    h = ObsHistory([1])
    h.start(np.array([[1.0], [1.0]]))
    h.push(np.array([[2.0], [2.0]]))
    h.start(np.array([[9.0], [9.0]]), mask=np.array([True, False]))
    np.testing.assert_array_equal(h.stacked(), [[9.0, 9.0], [2.0, 1.0]])
    h.push(np.array([[5.0], [5.0]]), mask=np.array([False, True]))
    np.testing.assert_array_equal(h.stacked(), [[9.0, 9.0], [5.0, 2.0]])


@pytest.mark.parametrize("lags", [[0], [3, 3], "5", [2.5], [True]])
def test_bad_history_lags_are_refused(lags):
    with pytest.raises(ValueError, match="history_lags"):
        check_history_lags(lags)


class Recorder:
    """A stand-in model that commands 0 N and records what it was shown."""

    action_space = spaces.Box(-1.0, 1.0, (1,), np.float32)

    def __init__(self):
        self.seen = []

    def predict(self, x, deterministic=True):
        self.seen.append(np.array(x))
        return -np.ones((len(x), 1), np.float32), None


def test_training_wrapper_and_evaluation_policy_see_the_same_stacked_observations():
    scen = {"occupant": ["5F", "95M"], "pulse": ["paper", "far27"], "equipment_kg": [0.0, 10.0]}
    venv = History(make_sb3_vec_env(2, **scen), LAGS)
    assert venv.observation_space.shape == (30,)
    train_obs = [venv.reset()]
    for _ in range(40):
        venv.step_async(-np.ones((2, 1), np.float32))
        obs, _, done, _ = venv.step_wait()
        assert not done.any()
        train_obs.append(obs)
    model = Recorder()
    pol = SB3Policy(model, history_lags=LAGS)
    run_policy(pol, [{"occupant": o, "pulse": p, "equipment_kg": e} for o, p, e in zip(*scen.values())])
    for t in range(41):
        np.testing.assert_allclose(model.seen[t], train_obs[t], rtol=0, atol=1e-6)
    # the lagged blocks really are the earlier observations
    np.testing.assert_array_equal(train_obs[20][:, 10:20], train_obs[18][:, :10])
    np.testing.assert_array_equal(train_obs[20][:, 20:], train_obs[15][:, :10])


def test_terminal_observation_carries_its_history():
    venv = History(make_sb3_vec_env(2, occupant="50M", pulse="paper", max_episode_s=0.01), [3])
    venv.reset()
    before = []
    for _ in range(10):
        venv.step_async(np.zeros((2, 1), np.float32))
        obs, _, done, infos = venv.step_wait()
        before.append(obs)
    assert done.all()
    term = infos[0]["terminal_observation"]
    assert term.shape == (20,)
    np.testing.assert_array_equal(term[10:], before[-4][0, :10])   # 3 decisions before the last one
    np.testing.assert_array_equal(obs[0, 10:], obs[0, :10])         # the new episode starts with no past


def test_reference_force_is_the_latched_weight_and_descent_rate_formula():
    from crashseat_env.physics.pulses import G

    obs = np.zeros((2, 10))
    obs[:, 8] = [600.0 / 1500.0, 900.0 / 1500.0]
    obs[:, 9] = [-12.0 / 15.0, -9.0 / 15.0]
    np.testing.assert_allclose(reference_force_N(obs), [600.0 * (1 + 144 / (2 * G * 0.7)),
                                                       900.0 * (1 + 81 / (2 * G * 0.7))])


def test_relative_action_training_and_evaluation_command_the_same_forces():
    """The wrapper and SB3Policy turn one action sequence into one force sequence: the documented multiple of
    the reference force latched at the first observation."""
    scen = {"occupant": ["5F", "95M"], "pulse": ["paper", "far27"], "equipment_kg": [0.0, 20.0]}
    actions = np.linspace(-0.8, 0.9, 30).astype(np.float32)
    inner = make_sb3_vec_env(2, **scen)
    sent = []
    real_step_async = inner.step_async
    inner.step_async = lambda a: (sent.append((np.asarray(a)[:, 0] + 1.0) * 7500.0), real_step_async(a))[1]
    venv = RelativeAction(inner)
    ref = reference_force_N(venv.reset())
    for a in actions:
        venv.step_async(np.full((2, 1), a, np.float32))
        venv.step_wait()

    class Scripted(Recorder):
        def predict(self, x, deterministic=True):
            self.seen.append(np.array(x))
            return np.full((len(x), 1), actions[min(len(self.seen), len(actions)) - 1], np.float32), None

    pol = SB3Policy(Scripted(), action_mapping="relative")
    commanded = []
    real_act = pol.act
    pol.act = lambda obs, sc: commanded.append(real_act(obs, sc)) or commanded[-1]
    run_policy(pol, [{"occupant": o, "pulse": p, "equipment_kg": e} for o, p, e in zip(*scen.values())])
    want = np.clip(ref[None, :] * (RELATIVE_CENTER + RELATIVE_SPAN * actions[:, None].astype(np.float64)), 0, 15e3)
    np.testing.assert_allclose(np.array(sent), want, rtol=1e-5)
    np.testing.assert_allclose(np.array(commanded[:30]), want, rtol=1e-5)
    assert want.min() < 0.5 * want.max()      # the sequence spans a real range of forces
