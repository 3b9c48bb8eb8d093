"""EnvConfig: one typed, validated home for the env's arguments; the docstring's info keys are the info."""
from __future__ import annotations

import dataclasses
import inspect
import re

import gymnasium as gym
import numpy as np
import pytest

import crashseat_env
from crashseat_env.tasks.config import EnvConfig
from crashseat_env.envs.env import VALID_ENV_KWARGS, CrashSeatEnv, CrashSeatVectorEnv

from envtools import SHORT, assert_trajectories_equal, run_single


def test_the_env_takes_a_config_or_the_same_keywords_with_one_result():
    cfg = EnvConfig(occupant="95M", pulse="severe", max_episode_s=SHORT)
    by_config = CrashSeatEnv(cfg)
    by_kwargs = CrashSeatEnv(occupant="95M", pulse="severe", max_episode_s=SHORT)
    assert by_config.config == by_kwargs.config == cfg
    actions = [np.array([0.2], dtype=np.float32)] * 100
    assert_trajectories_equal(run_single(by_config, actions, seed=3), run_single(by_kwargs, actions, seed=3))


def test_keywords_change_a_given_config_and_the_config_is_frozen():
    cfg = EnvConfig(occupant="5F", sensor_noise_std=0.01)
    env = CrashSeatVectorEnv(1, cfg, occupant="95M")
    assert env.config.occupant == "95M" and env.config.sensor_noise_std == 0.01
    assert cfg.occupant == "5F"                                   # the given config is untouched
    with pytest.raises(dataclasses.FrozenInstanceError):
        cfg.occupant = "50M"
    assert CrashSeatEnv(cfg).config == cfg


def test_the_config_is_the_one_list_of_arguments():
    assert VALID_ENV_KWARGS == EnvConfig.names()
    assert crashseat_env.EnvConfig is EnvConfig
    for name in EnvConfig.names():                                 # every argument is documented in the env
        assert f"``{name}``" in CrashSeatVectorEnv.__doc__, name
    with pytest.raises(TypeError, match=r"unknown argument\(s\) \['occupants'\]; valid: occupant"):
        CrashSeatVectorEnv(1, occupants="95M")
    with pytest.raises(TypeError, match="unknown argument"):
        EnvConfig().replace(sensor_noise=0.1)
    with pytest.raises(TypeError, match="config must be an EnvConfig, got dict"):
        CrashSeatVectorEnv(1, {"occupant": "95M"}, occupant="5F")


def test_the_package_face_names_the_objects_of_their_modules():
    from crashseat_env.envs import env, ride_env
    from crashseat_env.evaluation.policy import Policy
    from crashseat_env.physics.params import make_params

    assert crashseat_env.CrashSeatVectorEnv is env.CrashSeatVectorEnv and crashseat_env.CrashSeatEnv is env.CrashSeatEnv
    assert crashseat_env.CrashSeatRideVectorEnv is ride_env.CrashSeatRideVectorEnv
    assert crashseat_env.CrashSeatRideEnv is ride_env.CrashSeatRideEnv
    assert crashseat_env.Policy is Policy and crashseat_env.make_params is make_params
    assert set(crashseat_env._LAZY_NAMES) <= set(dir(crashseat_env))
    with pytest.raises(AttributeError, match="no attribute 'dynamics_step'"):
        crashseat_env.dynamics_step


@pytest.mark.parametrize("kwargs, message", [
    ({"observe": "everything"}, "observe must be one of"),
    ({"action_space": "volts"}, "action_space must be one of"),
    ({"dt": 0.0}, "dt must be"),
    ({"dt": float("nan")}, "dt must be"),
    ({"max_episode_s": 20.0}, "max_episode_s must be at most 10 s"),
    ({"max_episode_steps": 0}, "max_episode_steps must be a positive integer"),
    ({"sensor_noise_std": -0.1}, "sensor_noise_std must be"),
    ({"sensor_delay_steps": 2.5}, r"sensor_delay_steps must be an integer in \[0, 1000\]"),
    ({"render_speed": 0}, r"render_speed must be a number in \(0, 100\]"),
    ({"render_mode": "ascii"}, "render_mode must be one of"),
    ({"randomize": {"equipment_kg": "12"}}, r"randomize\['equipment_kg'\] must be a \(low, high\) pair"),
    ({"randomize": {"equipment_kg": [False, True]}}, r"randomize\['equipment_kg'\] must be a \(low, high\) pair"),
    ({"randomize": {"equipment_kg": (0, 5, 10)}}, r"randomize\['equipment_kg'\] must be a \(low, high\) pair"),
    ({"randomize_sampling": "sobol"}, "randomize_sampling must be one of"),
    ({"terminate_on_end_stop_mps": -1}, "terminate_on_end_stop_mps must be"),
    ({"reward_weights": {"peak": float("inf")}}, "peak"),
])
def test_a_bad_value_fails_when_the_config_is_made(kwargs, message):
    with pytest.raises(ValueError, match=message):
        EnvConfig(**kwargs)


def test_the_episode_length_comes_from_seconds_then_steps_then_the_default():
    assert EnvConfig().episode_s == 0.25
    assert EnvConfig(max_episode_steps=40).episode_s == pytest.approx(0.04)
    assert EnvConfig(max_episode_steps=40, max_episode_s=0.1).episode_s == 0.1
    assert EnvConfig(max_episode_steps=40, dt=5e-4).episode_s == pytest.approx(0.02)


def test_gym_make_passes_keywords_into_the_config():
    env = gym.make("CrashSeat-v1", occupant="5F", observe="stopping")
    assert env.unwrapped.config.occupant == "5F" and env.unwrapped.config.observe == "stopping"
    assert env.observation_space.shape == (11,)


def test_the_docstring_lists_every_info_key():
    """The env docstring's *Info* section names every reset, step and episode-end info key, and no other."""
    doc = inspect.getdoc(CrashSeatVectorEnv)
    info_section = doc.split("## Info", 1)[1].split("## Arguments", 1)[0]
    end_section = doc.split("## Episode end", 1)[1].split("## Info", 1)[0]
    documented = set(re.findall(r"``(\w+)``", info_section)) | set(re.findall(r"``(\w+)``", end_section))
    env = CrashSeatVectorEnv(2, pulse="severe", occupant="95M")
    _, info = env.reset(seed=0)
    seen = {k for k in info if not k.startswith("_")}
    for _ in range(400):
        _, _, term, trunc, step_info = env.step(np.zeros((2, 1)))
        seen |= {k for k in step_info if not k.startswith("_")}
        if (term | trunc).any():
            break
    assert (term | trunc).any()
    assert seen - documented == set(), f"info keys missing from the docstring: {sorted(seen - documented)}"
    info_only = set(re.findall(r"``(\w+)``", info_section)) - {"final_info", "final_obs", "SAME_STEP", "SyncVectorEnv"}
    assert info_only <= seen, f"documented but never given: {sorted(info_only - seen)}"
