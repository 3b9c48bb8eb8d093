"""Registration, the Gymnasium checkers, spaces, actions and bad input of the env."""
from __future__ import annotations

import math
import warnings

import gymnasium as gym
import numpy as np
import pytest
from gymnasium import spaces
from gymnasium.vector import AutoresetMode

import crashseat_env  # noqa: F401  (registers CrashSeat-v1)
from crashseat_env.envs.env import CrashSeatEnv, CrashSeatVectorEnv
from crashseat_env.physics.params import OCCUPANT_PRESETS

from envtools import SHORT, unwrap_vec, run_constant, assert_trajectories_equal


# ------------------------------------------------------------ registration --
def test_make_single_env_with_kwargs():
    env = gym.make("CrashSeat-v1", occupant="95M")
    assert isinstance(env.unwrapped, CrashSeatEnv)
    assert env.spec.id == "CrashSeat-v1"
    obs, info = env.reset(seed=0)
    assert obs.shape == (10,) and obs.dtype == np.float32
    assert env.unwrapped.scenario["occupant"] == "95M"
    assert info["iarv_N"] == 7815.0
    assert info["occupant_mass_kg"] == pytest.approx(sum(OCCUPANT_PRESETS["95M"]))
    obs, r, te, tr, info = env.step(np.zeros(1, np.float32))
    assert isinstance(r, float) and not te and not tr
    assert info["t_s"] == pytest.approx(1e-3)
    env.close()


def test_make_vec_is_native_and_steps_all_systems():
    venv = gym.make_vec("CrashSeat-v1", num_envs=8)
    native = unwrap_vec(venv)
    assert type(native) is CrashSeatVectorEnv
    assert venv.num_envs == 8
    assert venv.single_action_space == spaces.Box(-1.0, 1.0, (1,), np.float32)
    obs0, _ = venv.reset(seed=3)
    assert obs0.shape == (8, 10)
    actions = np.linspace(-1, 1, 8, dtype=np.float32).reshape(8, 1)
    for _ in range(20):
        obs2, rew, te, tr, info = venv.step(actions)
    assert obs2.shape == (8, 10) and rew.shape == (8,) and te.shape == (8,) and tr.shape == (8,)
    # every system advanced twenty control steps in the twenty calls
    np.testing.assert_allclose(info["t_s"], 20e-3, rtol=0, atol=1e-12)
    np.testing.assert_allclose(obs2[:, 7], 20e-3 / 0.25, rtol=1e-6)
    # and with its own command: the eight systems' states all differ
    assert len(np.unique(obs2, axis=0)) == 8
    venv.close()


def test_make_vec_forwards_kwargs():
    venv = gym.make_vec("CrashSeat-v1", num_envs=3, occupant="5F", max_episode_s=SHORT)
    native = unwrap_vec(venv)
    assert [s["occupant"] for s in native.scenarios] == ["5F"] * 3
    assert native.max_episode_s == SHORT                  # an explicit length wins over the registered steps
    assert unwrap_vec(gym.make_vec("CrashSeat-v1", num_envs=2))._max_steps == 250
    assert unwrap_vec(gym.make_vec("CrashSeat-v1", num_envs=2, max_episode_steps=40))._max_steps == 40
    with pytest.raises(ValueError, match="max_episode_steps must be a positive integer"):
        CrashSeatVectorEnv(2, max_episode_steps=0)


@pytest.mark.parametrize("factory", [
    lambda: gym.make("CrashSeat-v1", bogus_arg=1),
    lambda: gym.make_vec("CrashSeat-v1", num_envs=2, bogus_arg=1),
    lambda: CrashSeatEnv(bogus_arg=1),
    lambda: CrashSeatVectorEnv(2, bogus_arg=1),
])
def test_unknown_kwargs_raise_type_error_listing_valid_arguments(factory):
    with pytest.raises(TypeError) as exc:
        factory()
    msg = str(exc.value)
    assert "bogus_arg" in msg
    for name in ("occupant", "pulse", "randomize", "max_episode_s", "sensor_noise_std", "observe"):
        assert name in msg


# --------------------------------------------------------------- checkers --
def test_gymnasium_check_env_passes_without_warnings(monkeypatch):
    monkeypatch.delenv("DISPLAY", raising=False)
    from gymnasium.utils.env_checker import check_env

    env = gym.make("CrashSeat-v1", max_episode_s=SHORT)
    with warnings.catch_warnings(record=True) as caught:
        warnings.simplefilter("always")
        check_env(env.unwrapped)
    others = [str(w.message) for w in caught if "needs a display" not in str(w.message)]
    assert others == []


def test_spaces():
    env = CrashSeatEnv()
    assert env.action_space == spaces.Box(-1.0, 1.0, (1,), np.float32)
    assert env.action_space.dtype == np.float32
    obs_space = env.observation_space
    assert isinstance(obs_space, spaces.Box) and obs_space.shape == (10,) and obs_space.dtype == np.float32
    assert np.all(np.isfinite(obs_space.low)) and np.all(np.isfinite(obs_space.high))
    venv = CrashSeatVectorEnv(4)
    assert venv.single_action_space == env.action_space
    assert venv.single_observation_space == obs_space
    assert venv.action_space.shape == (4, 1) and venv.observation_space.shape == (4, 10)
    newtons = CrashSeatEnv(action_space="newtons")
    assert newtons.action_space == spaces.Box(0.0, 15000.0, (1,), np.float32)


@pytest.mark.parametrize("kw", [{}, {"randomize": True, "sensor_noise_std": 0.05},
                                {"observe": "full", "pulse": "sled"}, {"observe": "stopping", "randomize": True}])
def test_observations_stay_in_space_over_a_full_episode(kw):
    env = CrashSeatEnv(**kw)
    env.action_space.seed(7)
    obs, _ = env.reset(seed=11)
    assert env.observation_space.contains(obs)
    n = 0
    while True:
        obs, r, te, tr, info = env.step(env.action_space.sample())
        n += 1
        assert env.observation_space.contains(obs), f"step {n}: {obs}"
        assert math.isfinite(r)
        if te or tr:
            break
    assert n <= 250


# ------------------------------------------------------------------ actions --
def test_out_of_box_actions_are_clipped():
    _, r5 = run_constant(5.0, max_episode_s=SHORT)
    _, r1 = run_constant(1.0, max_episode_s=SHORT)
    assert_trajectories_equal(r5, r1)
    _, rm = run_constant(-7.0, max_episode_s=SHORT)
    _, rm1 = run_constant(-1.0, max_episode_s=SHORT)
    assert_trajectories_equal(rm, rm1)
    venv = CrashSeatVectorEnv(2, max_episode_s=SHORT)
    venv.reset(seed=0)
    o_clip = venv.step(np.array([[3.0], [-3.0]]))[0]
    venv.reset(seed=0)
    o_box = venv.step(np.array([[1.0], [-1.0]]))[0]
    np.testing.assert_array_equal(o_clip, o_box)


@pytest.mark.parametrize("bad", [np.nan, np.inf, -np.inf])
def test_non_finite_actions_raise(bad):
    env = CrashSeatEnv(max_episode_s=SHORT)
    env.reset(seed=0)
    with pytest.raises(ValueError):
        env.step(np.array([bad], dtype=np.float32))
    venv = CrashSeatVectorEnv(3, max_episode_s=SHORT)
    venv.reset(seed=0)
    with pytest.raises(ValueError):
        venv.step(np.array([[0.0], [bad], [0.0]]))


def test_wrong_action_shape_raises():
    env = CrashSeatEnv(max_episode_s=SHORT)
    env.reset(seed=0)
    for a in (np.zeros(2), np.zeros((1, 2)), np.zeros(0)):
        with pytest.raises(ValueError):
            env.step(a)
    venv = CrashSeatVectorEnv(3, max_episode_s=SHORT)
    venv.reset(seed=0)
    for a in (np.zeros((3, 2)), np.zeros((2, 1)), np.zeros((4,)), np.zeros((1, 3))):
        with pytest.raises(ValueError):
            venv.step(a)
    with pytest.raises(ValueError):
        venv.step([["a"], ["b"], ["c"]])


def test_newtons_action_space_maps_directly():
    for newtons, normalized in ((7500.0, 0.0), (0.0, -1.0), (15000.0, 1.0), (30000.0, 1.0)):
        _, rn = run_constant(newtons, action_space="newtons", max_episode_s=SHORT)
        _, rz = run_constant(normalized, max_episode_s=SHORT)
        assert_trajectories_equal(rn, rz)
    # and the mapping is affine over the whole box, not just at its ends and middle
    _, rn = run_constant(3750.0, action_space="newtons", max_episode_s=SHORT)
    _, rz = run_constant(-0.5, max_episode_s=SHORT)
    assert_trajectories_equal(rn, rz)


# ---------------------------------------------------------------- bad input --
def test_unknown_reset_option_raises_listing_valid_keys():
    for env in (CrashSeatEnv(), CrashSeatVectorEnv(2)):
        with pytest.raises(ValueError) as exc:
            env.reset(seed=0, options={"nope": 1})
        msg = str(exc.value)
        assert "nope" in msg
        for key in ("occupant", "pulse", "randomize"):
            assert key in msg


@pytest.mark.parametrize("mask", [np.ones(3, bool), np.ones((2, 1), bool), np.array([1, 0]), np.array([1.0, 0.0]),
                                  [True, False, True]])
def test_bad_reset_mask_raises(mask):
    env = CrashSeatVectorEnv(2, autoreset_mode=AutoresetMode.DISABLED, max_episode_s=SHORT)
    env.reset(seed=0)
    with pytest.raises(ValueError):
        env.reset(options={"reset_mask": mask})


def test_single_env_rejects_reset_mask():
    env = CrashSeatEnv()
    with pytest.raises(ValueError):
        env.reset(seed=0, options={"reset_mask": np.array([True])})


def test_stepping_finished_system_in_disabled_mode_raises():
    env = CrashSeatVectorEnv(2, autoreset_mode=AutoresetMode.DISABLED, max_episode_s=0.01)
    env.reset(seed=0)
    for _ in range(10):
        _, _, te, tr, _ = env.step(np.zeros((2, 1)))
    assert (te | tr).all()
    with pytest.raises(ValueError) as exc:
        env.step(np.zeros((2, 1)))
    assert "reset_mask" in str(exc.value)
    # resetting only one system is not enough
    env.reset(options={"reset_mask": np.array([True, False])})
    with pytest.raises(ValueError) as exc:
        env.step(np.zeros((2, 1)))
    assert "reset_mask" in str(exc.value) and "[1]" in str(exc.value)
    env.reset(options={"reset_mask": np.array([False, True])})
    obs, r, te, tr, info = env.step(np.zeros((2, 1)))
    np.testing.assert_allclose(info["t_s"], 1e-3)


def test_single_env_step_after_episode_end_raises():
    env = CrashSeatEnv(max_episode_s=0.005)
    env.reset(seed=0)
    for _ in range(5):
        *_, tr, _ = env.step(np.zeros(1))
    assert tr
    with pytest.raises(RuntimeError):
        env.step(np.zeros(1))


BAD_KWARGS = [
    dict(occupant="7F"), dict(occupant=300), dict(occupant=-5.0), dict(pulse="nope"), dict(equipment_kg=-1),
    dict(randomize={"occupant_mass_kg": (80, 50)}), dict(randomize={"bogus": (0, 1)}),
    dict(randomize={"occupant_mass_kg": (10, 20)}), dict(randomize="yes"),
    dict(sensor_noise_std=-1), dict(sensor_noise_std=np.nan), dict(sensor_delay_steps=-1),
    dict(sensor_delay_steps=1.5), dict(max_episode_s=0), dict(max_episode_s=-0.1), dict(action_space="bad"),
    dict(observe="bad"), dict(reward_weights={"nope": 1}), dict(reward_weights={"peak": -1}),
    dict(absorber="nope"), dict(leg="nope"), dict(seat_mass_kg=0), dict(render_mode="bad"),
    dict(pulse={"shape": "square", "peak_g": 40, "duration_s": 0.05}),
]


@pytest.mark.parametrize("kw", BAD_KWARGS, ids=[repr(k) for k in BAD_KWARGS])
@pytest.mark.parametrize("kind", ["single", "vector"])
def test_invalid_scenario_values_raise_before_stepping(kw, kind):
    with pytest.raises(ValueError):
        env = CrashSeatEnv(**kw) if kind == "single" else CrashSeatVectorEnv(3, **kw)
        env.reset(seed=0)


@pytest.mark.parametrize("opt", [{"occupant": "7F"}, {"pulse": "nope"}, {"equipment_kg": -1},
                                 {"occupant": ["50M", "5F"]}, {"randomize": "yes"}])
def test_invalid_reset_option_values_raise(opt):
    env = CrashSeatVectorEnv(3, max_episode_s=SHORT)
    with pytest.raises(ValueError):
        env.reset(seed=0, options=opt)


def test_step_before_reset_raises():
    with pytest.raises(RuntimeError):
        CrashSeatEnv().step(np.zeros(1))
    with pytest.raises(RuntimeError):
        CrashSeatVectorEnv(2).step(np.zeros((2, 1)))
