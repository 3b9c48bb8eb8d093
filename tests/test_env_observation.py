"""Observation modes, rendering and per-system scenarios of the env."""
from __future__ import annotations

import warnings

import gymnasium as gym
import numpy as np
import pytest
from gymnasium.vector import AutoresetMode

import crashseat_env  # noqa: F401  (registers CrashSeat-v1)
from crashseat_env.envs.env import CrashSeatEnv, CrashSeatVectorEnv
from crashseat_env.physics.pulses import G

from envtools import SHORT, run_single


# ------------------------------------------------- observation / rendering --
def test_full_observation_is_26_dim():
    """The CrashSeatVectorEnv docstring: observe="full" is Box(-10, 10, (27,)): 10 basic + 14 states + 3."""
    full = CrashSeatEnv(observe="full", max_episode_s=SHORT)
    assert full.observation_space.shape == (27,)
    obs, _ = full.reset(seed=0)
    assert obs.shape == (27,)
    venv = CrashSeatVectorEnv(2, observe="full")
    assert venv.single_observation_space.shape == (27,)
    assert venv.reset(seed=0)[0].shape == (2, 27)


def test_full_observation_extends_basic():
    full = CrashSeatEnv(observe="full", max_episode_s=SHORT)
    basic = CrashSeatEnv(max_episode_s=SHORT)
    d = full.observation_space.shape[0]
    nb = basic.observation_space.shape[0]
    assert nb == 10 and d == nb + 17
    acts = [np.array([a], np.float32) for a in np.random.default_rng(3).uniform(-1, 1, 60)]
    rf = run_single(full, acts, seed=2)
    rb = run_single(basic, acts, seed=2)
    assert len(rf["obs"]) == len(rb["obs"])
    for of, ob in zip(rf["obs"], rb["obs"]):
        assert of.shape == (d,) and of.dtype == np.float32
        assert full.observation_space.contains(of)
        np.testing.assert_array_equal(of[:nb], ob)
    assert rf["rew"] == rb["rew"]
    # the extra entries carry state: they move during the episode
    assert np.any(rf["obs"][-1][nb:] != rf["obs"][0][nb:])


@pytest.mark.parametrize("noise", [0.0, 0.02])
def test_stopping_observation_is_the_deceleration_that_uses_the_stroke_left(noise):
    """observe="stopping" appends max(rate, 0)^2 / (2 (stroke left)) / 10 g, computed from indices 0 and 1
    (the noisy ones when there is sensor noise)."""
    kw = dict(occupant=["5F", "50M", "95M"], pulse=["paper", "far27", "severe"], action_space="newtons",
              sensor_noise_std=noise)
    env = CrashSeatVectorEnv(3, observe="stopping", **kw)
    basic = CrashSeatVectorEnv(3, **kw)
    assert env.single_observation_space.shape == (11,)
    obs, _ = env.reset(seed=0)
    ob, _ = basic.reset(seed=0)
    seen_closing = False
    for _ in range(120):
        if noise == 0:
            np.testing.assert_array_equal(obs[:, :10], ob)
        stroke_m, rate_mps = obs[:, 0].astype(float) * 0.381, obs[:, 1].astype(float) * 10.0
        expected = np.maximum(rate_mps, 0) ** 2 / (2 * np.maximum(0.381 - stroke_m, 1e-3)) / (10 * G)
        np.testing.assert_allclose(obs[:, 10], np.minimum(expected, 10.0), rtol=1e-4, atol=1e-6)
        seen_closing |= bool((obs[:, 10] > 0.05).any())
        obs, *_ = env.step(np.full((3, 1), 6000.0))
        ob, *_ = basic.step(np.full((3, 1), 6000.0))
    assert seen_closing


def test_rgb_array_render_changes_over_the_episode():
    env = gym.make("CrashSeat-v1", render_mode="rgb_array", max_episode_s=0.08)
    env.reset(seed=0)
    first = env.render()
    assert isinstance(first, np.ndarray) and first.dtype == np.uint8
    assert first.ndim == 3 and first.shape[2] == 3 and first.shape[0] > 50 and first.shape[1] > 50
    done = False
    while not done:
        _, _, te, tr, _ = env.step(np.zeros(1, np.float32))
        done = te or tr
    last = env.render()
    assert last.shape == first.shape and last.dtype == np.uint8
    assert np.count_nonzero(np.any(first != last, axis=2)) > 100
    env.close()


def test_render_without_mode_returns_none():
    env = CrashSeatEnv(max_episode_s=SHORT)
    env.reset(seed=0)
    with warnings.catch_warnings(record=True):
        warnings.simplefilter("always")
        assert env.render() is None


# ------------------------------------------------------- other arguments --
def test_per_system_reset_options_last_one_episode():
    env = CrashSeatVectorEnv(3, autoreset_mode=AutoresetMode.NEXT_STEP, max_episode_s=0.005)
    _, info = env.reset(seed=0, options={"occupant": ["5F", "50M", "95M"], "equipment_kg": 5.0})
    assert [s["occupant"] for s in env.scenarios] == ["5F", "50M", "95M"]
    assert [s["equipment_kg"] for s in env.scenarios] == [5.0] * 3
    np.testing.assert_array_equal(info["iarv_N"], [4150.0, 6205.0, 7815.0])
    for _ in range(6):  # 5 steps to truncation, the 6th starts the next episode
        env.step(np.zeros((3, 1)))
    assert [s["occupant"] for s in env.scenarios] == ["50M"] * 3
    assert [s["equipment_kg"] for s in env.scenarios] == [0.0] * 3


def test_per_system_constructor_scenarios():
    env = CrashSeatVectorEnv(2, occupant=["5F", 90.0], pulse=["paper", "sled"], max_episode_s=SHORT)
    env.reset(seed=0)
    scen = env.scenarios
    assert scen[0]["occupant"] == "5F" and scen[1]["occupant_mass_kg"] == 90.0
    assert scen[0]["pulse"] == "paper" and scen[1]["pulse"] == "sled"
    with pytest.raises(ValueError):
        CrashSeatVectorEnv(3, occupant=["5F", "50M"])


def test_dict_pulse_and_dt_set_the_episode_length():
    env = CrashSeatEnv(pulse={"shape": "half_sine", "peak_g": 40.0, "duration_s": 0.05}, dt=5e-4,
                       max_episode_s=0.02)
    assert env.scenario["pulse_peak_g"] == pytest.approx(40.0)
    assert env.scenario["pulse_duration_s"] == pytest.approx(0.05)
    rec = run_single(env, [np.zeros(1, np.float32)] * 100, seed=0)
    assert len(rec["rew"]) == 40 and rec["trunc"][-1]
    assert rec["info"][-1]["t_s"] == pytest.approx(0.02)


def test_impact_velocity_observation_is_latched_at_impact():
    """Basic observation 9 is the floor velocity at t = 0 (minus the pulse's velocity change), held all episode."""
    from crashseat_env.physics.pulses import FT

    env = CrashSeatVectorEnv(2, pulse=["paper", "far27"], max_episode_s=SHORT)
    obs, _ = env.reset(seed=0)
    dv = env.model.params.pulse_dv_mps
    np.testing.assert_allclose(obs[:, 9] * 15.0, -dv, rtol=1e-6)
    np.testing.assert_allclose(obs[:, 4], obs[:, 9], rtol=1e-6)  # the floor's velocity at t = 0
    assert abs(dv[1] - 30 * FT) < 1e-9
    for _ in range(30):
        obs, *_ = env.step(np.zeros((2, 1), np.float32))
    np.testing.assert_allclose(obs[:, 9] * 15.0, -dv, rtol=1e-6)
    assert np.all(obs[:, 4] > obs[:, 9])  # the floor has slowed since


def test_the_docstring_observation_table_is_the_observation():
    """The env docstring's table lists every basic observation index with its name and scale (task.BASIC_OBS)."""
    import re

    from crashseat_env.tasks.task import BASIC_OBS

    rows = re.findall(r"^\s+(\d)\s+(\w+)\s+.*?\s{2,}([\d.]+) (m/s|m|g|N|s)\s*$", CrashSeatVectorEnv.__doc__, re.M)
    assert [int(i) for i, *_ in rows] == list(range(len(BASIC_OBS)))
    assert [name for _, name, *_ in rows] == [name for name, _ in BASIC_OBS]
    for (_, _, value, unit), (_, scale) in zip(rows, BASIC_OBS):
        assert float(value) * (9.80665 if unit == "g" else 1.0) == pytest.approx(scale)
