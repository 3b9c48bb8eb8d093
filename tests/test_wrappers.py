"""Tests of agents/wrappers.py's observation history: training and evaluation stack alike."""
from __future__ import annotations

import numpy as np
import pytest
from gymnasium import spaces

from agents.policy import SB3Policy
from agents.wrappers import History, ObsHistory, check_history_lags
from crashseat_env import make_sb3_vec_env
from crashseat_env.evaluate import run_policy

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
