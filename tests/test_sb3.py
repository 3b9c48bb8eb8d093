"""Tests of the Stable-Baselines3 adapter (``crashseat_env.make_sb3_vec_env`` / ``CrashSeatSB3VecEnv``)."""
from __future__ import annotations

import warnings

import numpy as np
import pytest

pytest.importorskip("stable_baselines3")

from gymnasium.vector import AutoresetMode  # noqa: E402
from stable_baselines3.common.vec_env import VecEnv  # noqa: E402

import crashseat_env  # noqa: E402
from crashseat_env.envs.env import CrashSeatEnv, CrashSeatVectorEnv  # noqa: E402
from crashseat_env.envs.sb3 import CrashSeatSB3VecEnv  # noqa: E402

SUMMARY_KEYS = ("peak_lumbar_N", "iarv_N", "lumbar_iarv_ratio", "stroke_max_m", "end_stop_hit",
                "end_stop_impact_mps", "dri_seat", "dri_pelvis", "energy_absorbed_J")


def _rollout(vec, actions):
    """Step ``vec`` through ``actions`` (T, N, 1); return obs, rewards, dones, infos per step."""
    out = {"obs": [], "rew": [], "done": [], "infos": []}
    for a in actions:
        o, r, d, infos = vec.step(a)
        out["obs"].append(o)
        out["rew"].append(r)
        out["done"].append(d)
        out["infos"].append(infos)
    return out


def test_sb3_check_env_passes_without_warnings():
    from stable_baselines3.common.env_checker import check_env

    with warnings.catch_warnings(record=True) as caught:
        warnings.simplefilter("always")
        check_env(CrashSeatEnv(max_episode_s=0.05), warn=True)
    assert [str(w.message) for w in caught] == []


def test_make_sb3_vec_env_reset_shapes():
    vec = crashseat_env.make_sb3_vec_env(8, max_episode_s=0.03)
    assert isinstance(vec, CrashSeatSB3VecEnv) and isinstance(vec, VecEnv)
    assert vec.num_envs == 8
    assert vec.observation_space.shape == (10,) and vec.action_space.shape == (1,)
    obs = vec.reset()
    assert obs.shape == (8, 10) and obs.dtype == np.float32
    with pytest.raises(TypeError):
        crashseat_env.make_sb3_vec_env(2, autoreset_mode=AutoresetMode.NEXT_STEP)
    with pytest.raises(TypeError):
        crashseat_env.make_sb3_vec_env(2, bogus_arg=1)


def test_truncated_episode_ends_match_native_env():
    """30-step episodes: dones, terminal observations and episode stats, against the native SAME_STEP env."""
    kw = dict(max_episode_s=0.03, randomize=True, sensor_noise_std=0.05)
    vec = crashseat_env.make_sb3_vec_env(8, **kw)
    native = CrashSeatVectorEnv(8, autoreset_mode=AutoresetMode.SAME_STEP, **kw)
    vec.seed(31)
    obs = vec.reset()
    nobs, _ = native.reset(seed=31)
    np.testing.assert_array_equal(obs, nobs)
    actions = np.random.default_rng(0).uniform(-1, 1, (75, 8, 1)).astype(np.float32)
    ret = np.zeros(8)
    length = np.zeros(8, dtype=int)
    episodes = 0
    for t, a in enumerate(actions):
        o, r, d, infos = vec.step(a)
        no, nr, nte, ntr, ninfo = native.step(a)
        np.testing.assert_array_equal(o, no)
        assert r.dtype == np.float32 and r.shape == (8,)
        np.testing.assert_array_equal(r, nr.astype(np.float32))
        np.testing.assert_array_equal(d, nte | ntr)
        assert isinstance(infos, list) and len(infos) == 8
        ret += nr
        length += 1
        expect_done = (t + 1) % 30 == 0
        assert d.tolist() == [expect_done] * 8, t
        for i in range(8):
            if d[i]:
                info = infos[i]
                assert info["terminal_observation"].shape == (10,)
                np.testing.assert_array_equal(info["terminal_observation"], ninfo["final_obs"][i])
                assert info["TimeLimit.truncated"] is True
                assert info["episode"]["l"] == length[i] == 30
                assert info["episode"]["r"] == float(ret[i])  # float64 sum of the native rewards
                for k in SUMMARY_KEYS:
                    assert k in info
                    assert info[k] == ninfo["final_info"][k][i].item()
                episodes += 1
                ret[i] = 0.0
                length[i] = 0
            else:
                assert "terminal_observation" not in infos[i] and "episode" not in infos[i]
    assert episodes == 16


def test_episode_return_equals_sum_of_returned_rewards():
    vec = crashseat_env.make_sb3_vec_env(4, max_episode_s=0.03)
    vec.seed(2)
    vec.reset()
    acc = np.zeros(4)
    steps = 0
    while True:
        _, r, d, infos = vec.step(np.full((4, 1), 0.1, np.float32))
        acc += r.astype(np.float64)
        steps += 1
        if d.any():
            break
    assert d.all() and steps == 30
    for i in range(4):
        # r is float32 per step; the adapter sums in float64 before the cast
        assert infos[i]["episode"]["r"] == pytest.approx(acc[i], rel=1e-6)
        assert infos[i]["episode"]["l"] == 30


def test_terminated_vs_truncated_flag():
    """Systems 0-3 hold 7.5 kN (end at rest, terminated); 4-7 zero force (truncated at 0.25 s)."""
    vec = crashseat_env.make_sb3_vec_env(8, occupant="50M", pulse="paper")
    vec.seed(0)
    vec.reset()
    a = np.array([[0.0]] * 4 + [[-1.0]] * 4, dtype=np.float32)
    ends = {}
    for t in range(250):
        _, _, d, infos = vec.step(a)
        for i in np.nonzero(d)[0]:
            if i not in ends:
                ends[int(i)] = (t + 1, infos[i])
        if len(ends) == 8:
            break
    assert sorted(ends) == list(range(8))
    for i in range(4):
        t, info = ends[i]
        assert t < 250
        assert info["TimeLimit.truncated"] is False
        assert info["episode"]["l"] == t
    for i in range(4, 8):
        t, info = ends[i]
        assert t == 250
        assert info["TimeLimit.truncated"] is True
        assert info["episode"]["l"] == 250


def test_seed_then_reset_reproduces_trajectories():
    kw = dict(max_episode_s=0.03, randomize=True, sensor_noise_std=0.05, sensor_delay_steps=1)
    actions = np.random.default_rng(4).uniform(-1, 1, (65, 6, 1)).astype(np.float32)
    vec = crashseat_env.make_sb3_vec_env(6, **kw)
    seeds = vec.seed(5)
    assert seeds == [5, 6, 7, 8, 9, 10]
    first_obs = vec.reset()
    first = _rollout(vec, actions)
    first_scen = vec.get_attr("scenarios")
    vec.seed(5)
    again_obs = vec.reset()
    again = _rollout(vec, actions)
    np.testing.assert_array_equal(first_obs, again_obs)
    for k in ("obs", "rew", "done"):
        np.testing.assert_array_equal(np.stack(first[k]), np.stack(again[k]))
    assert vec.get_attr("scenarios") == first_scen
    # a second adapter seeded alike gives the same, a different seed does not
    other = crashseat_env.make_sb3_vec_env(6, **kw)
    other.seed(5)
    np.testing.assert_array_equal(other.reset(), first_obs)
    other.seed(6)
    assert not np.array_equal(other.reset(), first_obs)


def test_get_attr_scenarios_one_dict_per_env():
    vec = crashseat_env.make_sb3_vec_env(5, randomize=True, max_episode_s=0.03)
    vec.seed(1)
    vec.reset()
    scen = vec.get_attr("scenarios")
    assert isinstance(scen, list) and len(scen) == 5
    for s in scen:
        assert isinstance(s, dict)
        assert isinstance(s["occupant"], str)
        assert 45.0 <= s["occupant_mass_kg"] <= 110.0
        assert "iarv_N" in s and "pulse" in s
    # five systems, five scenarios (masses are drawn on a 1 kg grid and may coincide; the pulses do not)
    assert len({(s["occupant_mass_kg"], s["pulse_dv_mps"], s["pulse_peak_g"]) for s in scen}) == 5
    assert vec.get_attr("scenarios", indices=[1, 3]) == [scen[1], scen[3]]
    assert vec.get_attr("scenarios", indices=2) == [scen[2]]
    assert vec.get_attr("num_envs") == [5] * 5
    assert vec.env_is_wrapped(object) == [False] * 5


def test_env_method_reset():
    """``env_method('reset')`` either works (one result per env, the adapter stays consistent) or raises clearly."""
    vec = crashseat_env.make_sb3_vec_env(3, max_episode_s=0.03)
    vec.seed(0)
    vec.reset()
    for _ in range(10):
        vec.step(np.zeros((3, 1), np.float32))
    try:
        res = vec.env_method("reset")
    except (TypeError, ValueError, NotImplementedError, RuntimeError) as exc:
        assert "reset" in str(exc)
        return
    assert isinstance(res, list) and len(res) == 3
    # the systems restarted: the next step is step 1 of an episode, and the episode ends 30 steps later
    lengths = None
    for t in range(30):
        o, r, d, infos = vec.step(np.zeros((3, 1), np.float32))
        assert o.shape == (3, 10)
        if t == 0:
            np.testing.assert_allclose(o[:, 7], 1e-3 / 0.25, rtol=1e-6)
        if d.any():
            lengths = [infos[i]["episode"]["l"] for i in range(3)]
            break
    assert lengths == [30, 30, 30]


def test_set_options_and_set_attr():
    vec = crashseat_env.make_sb3_vec_env(2, max_episode_s=0.03)
    vec.set_options({"occupant": "95M"})
    vec.reset()
    assert [s["occupant"] for s in vec.get_attr("scenarios")] == ["95M", "95M"]
    with pytest.raises(ValueError):
        vec.set_attr("max_episode_s", 0.02, indices=[0])


def test_ppo_smoke():
    from stable_baselines3 import PPO

    vec = crashseat_env.make_sb3_vec_env(8, max_episode_s=0.03, randomize=True)
    vec.seed(0)
    model = PPO("MlpPolicy", vec, n_steps=64, batch_size=128, n_epochs=2, seed=0, device="cpu", verbose=0)
    model.learn(total_timesteps=2048)
    assert model.num_timesteps >= 2048
    assert len(model.ep_info_buffer) > 0
    for ep in model.ep_info_buffer:
        assert ep["l"] == 30
        assert np.isfinite(ep["r"]) and ep["r"] <= 0.0
    action, _ = model.predict(vec.reset(), deterministic=True)
    assert action.shape == (8, 1)
    assert np.all(np.abs(action) <= 1.0)


def test_episode_reward_terms_sum_to_the_episode_return():
    """The adapter reports each reward term's episode sum; together they are the episode return."""
    vec = crashseat_env.make_sb3_vec_env(3, pulse=["paper", "far27", "severe"], equipment_kg=[0.0, 0.0, 20.0],
                                         max_episode_s=0.12)
    vec.seed(4)
    vec.reset()
    acts = np.random.default_rng(0).uniform(-1, 1, (400, 3, 1)).astype(np.float32)
    ended = []
    for a in acts:
        _, _, _, infos = vec.step(a)
        ended += [i for i in infos if "episode" in i]
        if len(ended) >= 6:
            break
    assert len(ended) >= 6
    for i in ended:
        terms = i["episode_reward_terms"]
        assert set(terms) == {"reward_peak", "reward_iarv", "reward_end_stop"}
        assert terms["reward_peak"] < 0
        assert abs(sum(terms.values()) - i["episode"]["r"]) < 1e-4 * max(1.0, abs(i["episode"]["r"]))
    assert any(i["episode_reward_terms"]["reward_iarv"] < 0 for i in ended)


def test_per_step_info_passes_through_and_can_be_turned_off():
    from crashseat_env.envs.sb3 import STEP_INFO_KEYS

    vec = crashseat_env.make_sb3_vec_env(3, max_episode_s=0.01)
    vec.seed(0)
    vec.reset()
    vec.step_async(np.zeros((3, 1), dtype=np.float32))
    _, _, done, infos = vec.step_wait()
    assert not done.any()
    native = vec.venv._out
    for i, d in enumerate(infos):
        assert set(STEP_INFO_KEYS) <= set(d)
        assert d["lumbar_N"] == native.lumbar_N[i] and d["t_s"] == native.t_s[i] > 0
    for _ in range(30):                       # through an episode end: the finished step's values, not the reset's
        vec.step_async(np.zeros((3, 1), dtype=np.float32))
        _, _, done, infos = vec.step_wait()
        if done.any():
            break
    assert done.all() and all(d["t_s"] > 0.009 and "terminal_observation" in d for d in infos)
    quiet = crashseat_env.make_sb3_vec_env(2, step_info=False)
    quiet.reset()
    quiet.step_async(np.zeros((2, 1), dtype=np.float32))
    assert quiet.step_wait()[3] == [{}, {}]
    with pytest.raises(ValueError, match="step_info must be True or False"):
        crashseat_env.make_sb3_vec_env(2, step_info="yes")


def test_registered_spec_states_the_episode_length_the_env_truncates_at():
    import gymnasium as gym

    from crashseat_env.envs.env import DEFAULT_MAX_EPISODE_S

    env = gym.make(crashseat_env.ENV_ID)
    assert env.spec.max_episode_steps == crashseat_env.MAX_EPISODE_STEPS == round(DEFAULT_MAX_EPISODE_S / 1e-3)
    assert CrashSeatVectorEnv(1)._max_steps == crashseat_env.MAX_EPISODE_STEPS
    env.reset(seed=0)
    steps, trunc, term = 0, False, False
    while not (trunc or term):
        _, _, term, trunc, _ = env.step(np.array([1.0], dtype=np.float32))
        steps += 1
    assert steps <= crashseat_env.MAX_EPISODE_STEPS


def test_get_images_gives_one_frame_per_env():
    vec = crashseat_env.make_sb3_vec_env(2, render_mode="rgb_array")
    vec.reset()
    vec.step_async(np.zeros((2, 1), dtype=np.float32))
    vec.step_wait()
    frames = vec.get_images()
    assert len(frames) == 2 and all(isinstance(f, np.ndarray) and f.ndim == 3 for f in frames)
    assert crashseat_env.make_sb3_vec_env(2).get_images() == [None, None]
