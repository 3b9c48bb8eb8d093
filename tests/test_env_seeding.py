"""Seeding and randomised scenarios: counter-based streams, a system's trajectory independent of the batch, the drawn
ranges and samplings."""
from __future__ import annotations

import numpy as np
import pytest
from gymnasium.vector import AutoresetMode

import crashseat_env  # noqa: F401  (registers CrashSeat-v1)
from crashseat_env.envs.env import CrashSeatEnv, CrashSeatVectorEnv
from crashseat_env.physics.pulses import FT

from envtools import SHORT, run_single


# ------------------------------------------------------------------ seeding --
def _vec_rollout(n, seed, steps, actions8, **kw):
    env = CrashSeatVectorEnv(n, autoreset_mode=AutoresetMode.NEXT_STEP, **kw)
    obs0, _ = env.reset(seed=seed)
    obs, rews = [obs0], []
    for t in range(steps):
        o, r, te, tr, info = env.step(actions8[t, :n])
        obs.append(o)
        rews.append(r)
    return env, np.stack(obs), np.stack(rews)


NOISY_RANDOM = dict(randomize=True, sensor_noise_std=0.05, sensor_delay_steps=1, max_episode_s=0.03)


def test_same_seed_same_trajectory():
    acts = np.random.default_rng(1).uniform(-1, 1, (70, 8, 1))
    e1, obs1, r1 = _vec_rollout(3, 42, 70, acts, **NOISY_RANDOM)
    e2, obs2, r2 = _vec_rollout(3, 42, 70, acts, **NOISY_RANDOM)
    np.testing.assert_array_equal(obs1, obs2)
    np.testing.assert_array_equal(r1, r2)
    assert e1.scenarios == e2.scenarios
    _, obs3, _ = _vec_rollout(3, 43, 70, acts, **NOISY_RANDOM)
    assert not np.array_equal(obs1, obs3)


def test_vector_system_i_equals_single_env_seeded_s_plus_i():
    kw = dict(randomize=True, sensor_noise_std=0.05, max_episode_s=SHORT)
    n, s = 3, 1000
    gen = np.random.default_rng(5)
    acts = gen.uniform(-1, 1, (50, n, 1)).astype(np.float32)
    venv = CrashSeatVectorEnv(n, autoreset_mode=AutoresetMode.DISABLED, **kw)
    vobs, vinfo = venv.reset(seed=s)
    vrec = [[vobs[i]] for i in range(n)]
    vrew = [[] for _ in range(n)]
    for t in range(50):
        o, r, te, tr, _ = venv.step(acts[t])
        for i in range(n):
            vrec[i].append(o[i])
            vrew[i].append(float(r[i]))
        if (te | tr).any():
            assert (te | tr).all()
            break
    for i in range(n):
        single = CrashSeatEnv(**kw)
        rec = run_single(single, [acts[t, i] for t in range(50)], seed=s + i)
        assert single.scenario == venv.scenarios[i]
        assert len(rec["obs"]) == len(vrec[i])
        for x, y in zip(rec["obs"], vrec[i]):
            np.testing.assert_array_equal(x, y)
        assert rec["rew"] == vrew[i]
        assert rec["info"][0]["occupant_mass_kg"] == vinfo["occupant_mass_kg"][i]


def test_system_results_do_not_depend_on_batch_size():
    acts = np.random.default_rng(9).uniform(-1, 1, (70, 8, 1))
    runs = {n: _vec_rollout(n, 77, 70, acts, **NOISY_RANDOM) for n in (1, 3, 8)}
    for n in (3, 8):
        np.testing.assert_array_equal(runs[n][1][:, 0], runs[1][1][:, 0])
        np.testing.assert_array_equal(runs[n][2][:, 0], runs[1][2][:, 0])
        assert runs[n][0].scenarios[0] == runs[1][0].scenarios[0]
    np.testing.assert_array_equal(runs[8][1][:, :3], runs[3][1])
    np.testing.assert_array_equal(runs[8][2][:, :3], runs[3][2])
    assert runs[8][0].scenarios[:3] == runs[3][0].scenarios


def test_randomized_scenarios_differ_by_seed_and_lie_in_documented_ranges():
    env = CrashSeatVectorEnv(16, randomize=True, max_episode_s=SHORT)
    seen = []
    for seed in (0, 1, 2**40):
        env.reset(seed=seed)
        scen = env.scenarios
        seen.append(scen)
        for s in scen:
            assert 45.0 <= s["occupant_mass_kg"] <= 110.0
            assert 0.0 <= s["equipment_kg"] <= 20.0
            assert 27.0 * FT - 1e-9 <= s["pulse_dv_mps"] <= 50.0 * FT + 1e-9
            assert 27.0 - 1e-9 <= s["pulse_peak_g"] <= 51.0 + 1e-9
        masses = np.array([s["occupant_mass_kg"] for s in scen])
        equipment = np.array([s["equipment_kg"] for s in scen])
        # the masses lie on the 0.5 kg grid of randomize_resolution; systems of one batch differ too
        np.testing.assert_array_equal(masses, np.round(masses * 2) / 2)
        np.testing.assert_array_equal(equipment, np.round(equipment * 2) / 2)
        assert len(set(masses.tolist())) >= 12
    assert seen[0] != seen[1] and seen[1] != seen[2] and seen[0] != seen[2]
    # without the grid every draw is its own
    env = CrashSeatVectorEnv(16, randomize=True, max_episode_s=SHORT,
                             randomize_resolution={"occupant_mass_kg": 0, "equipment_kg": 0})
    env.reset(seed=0)
    masses = [s["occupant_mass_kg"] for s in env.scenarios]
    assert len(set(masses)) == 16 and any(m != round(m * 2) / 2 for m in masses)
    # a custom range is honoured
    env = CrashSeatVectorEnv(8, randomize={"occupant_mass_kg": (60.0, 62.0)}, max_episode_s=SHORT)
    env.reset(seed=4)
    for s in env.scenarios:
        assert 60.0 <= s["occupant_mass_kg"] <= 62.0
        assert s["pulse"] == "paper" and s["equipment_kg"] == 0.0


@pytest.mark.slow          # inner-loop budget: CI runs it; a lighter sibling stays in the inner loop
def test_arcsine_sampling_draws_the_ends_of_each_range_more_often():
    """randomize_sampling="arcsine" maps each uniform draw u to sin(pi u / 2)^2: same seeds, same range, but
    the outer tenths of the range get 2 * (1 - 2 asin(sqrt(0.9)) / pi) = 41 % of draws instead of 20 %."""
    n = 2000
    ranges = {"occupant_mass_kg": (45.0, 110.0)}
    exact = {"occupant_mass_kg": 0}          # continuous draws: the transform itself is compared
    uni = CrashSeatVectorEnv(n, randomize=ranges, max_episode_s=SHORT, randomize_resolution=exact)
    arc = CrashSeatVectorEnv(n, randomize=ranges, randomize_sampling="arcsine", max_episode_s=SHORT,
                             randomize_resolution=exact)
    uni.reset(seed=3)
    arc.reset(seed=3)
    x_uni = (np.array([s["occupant_mass_kg"] for s in uni.scenarios]) - 45.0) / 65.0
    x_arc = (np.array([s["occupant_mass_kg"] for s in arc.scenarios]) - 45.0) / 65.0
    np.testing.assert_allclose(x_arc, np.sin(0.5 * np.pi * x_uni) ** 2, atol=1e-9)
    assert 0.0 <= x_arc.min() and x_arc.max() <= 1.0
    outer = lambda x: np.mean((x < 0.1) | (x > 0.9))
    assert abs(outer(x_uni) - 0.20) < 0.03 and abs(outer(x_arc) - 0.41) < 0.03
    with pytest.raises(ValueError, match="randomize_sampling must be one of"):
        CrashSeatVectorEnv(2, randomize=True, randomize_sampling="edges")


def test_episode_count_changes_the_drawn_scenario():
    env = CrashSeatVectorEnv(2, randomize=True, max_episode_s=SHORT)
    env.reset(seed=8)
    first = env.scenarios
    env.reset()
    second = env.scenarios
    env.reset()
    third = env.scenarios
    assert first != second and second != third and first != third
    env.reset(seed=8)
    assert env.scenarios == first
    env.reset()
    assert env.scenarios == second
    # the single env the same way
    single = CrashSeatEnv(randomize=True, max_episode_s=SHORT)
    single.reset(seed=8)
    assert single.scenario == first[0]
    single.reset()
    assert single.scenario == second[0]


def test_randomize_false_in_reset_options_uses_base_scenario():
    env = CrashSeatEnv(randomize=True, occupant="95M", max_episode_s=SHORT)
    env.reset(seed=3)
    assert env.scenario["occupant"] != "95M"
    env.reset(seed=3, options={"randomize": False})
    assert env.scenario["occupant"] == "95M"


def test_unseeded_first_reset_draws_fresh_entropy():
    a = CrashSeatVectorEnv(4, randomize=True, max_episode_s=SHORT)
    b = CrashSeatVectorEnv(4, randomize=True, max_episode_s=SHORT)
    a.reset()
    b.reset()
    assert a.scenarios != b.scenarios
