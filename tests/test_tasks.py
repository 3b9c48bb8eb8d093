"""The tasks as values (crashseat_env/tasks/registry.py): one environment runs either task, the registry is the one list
of tasks, and an env's default reward is the one a training run optimises."""
import inspect
import pickle

import gymnasium as gym
import numpy as np
import pytest

import crashseat_env
from crashseat_env.tasks import registry as tasks
from crashseat_env.agents.config import TASK_OBSERVE, TASKS, TrainConfig
from crashseat_env.tasks.config import EnvConfig
from crashseat_env.envs.env import CrashSeatEnv, CrashSeatVectorEnv
from crashseat_env.envs.ride_env import CrashSeatRideEnv, CrashSeatRideVectorEnv
from crashseat_env.tasks.ride_task import RideConfig


def _play(env, steps: int, seed: int = 5):
    """Observations, rewards, ends and infos of ``steps`` steps of a fixed action sequence."""
    obs, info = env.reset(seed=seed)
    n = env.num_envs
    rs = np.random.default_rng(1)
    rec = {"obs": [obs], "rew": [], "done": [], "info": [info]}
    for _ in range(steps):
        a = rs.uniform(env.single_action_space.low[0], env.single_action_space.high[0], (n, 1))
        obs, rew, term, trunc, info = env.step(a)
        rec["obs"].append(obs)
        rec["rew"].append(rew)
        rec["done"].append(np.stack([term, trunc]))
        rec["info"].append(info)
    return rec


def _same(a, b) -> None:
    for key in ("obs", "rew", "done"):
        assert np.array_equal(np.array(a[key]), np.array(b[key])), key
    for ia, ib in zip(a["info"], b["info"]):
        assert ia.keys() == ib.keys()
        for k in ia:
            assert np.array_equal(ia[k], ib[k], equal_nan=True), k


def test_the_registry_is_the_one_list_of_tasks():
    assert list(tasks.TASKS) == ["crash", "ride-crash"] and TASKS == tuple(tasks.TASKS)
    assert tasks.get("ride-crash") is tasks.RIDE_CRASH and tasks.get(tasks.CRASH) is tasks.CRASH
    with pytest.raises(ValueError, match=r"task must be one of \['crash', 'ride-crash'\].*'bogus'"):
        tasks.get("bogus")
    assert TASK_OBSERVE == {"crash": "basic", "ride-crash": "ride"}
    assert tasks.OBSERVE_MODES == ("basic", "full", "stopping", "ride")
    assert [tasks.for_observe(m).name for m in tasks.OBSERVE_MODES] == ["crash"] * 3 + ["ride-crash"]
    with pytest.raises(ValueError, match="observe must be one of .*'ride'.*got 'bogus'"):
        tasks.for_observe("bogus")
    assert [tasks.CRASH.observation_size(m) for m in ("basic", "stopping", "full")] == [10, 11, 27]
    assert tasks.RIDE_CRASH.observation_size() == 12
    assert tasks.CRASH.starts_at_impact and not tasks.RIDE_CRASH.starts_at_impact
    assert (tasks.CRASH.env_id, tasks.RIDE_CRASH.env_id) == (crashseat_env.ENV_ID, crashseat_env.RIDE_ENV_ID)
    for t in tasks.TASKS.values():
        assert pickle.loads(pickle.dumps(t)) is t                 # a task travels as its name
        assert gym.make(t.env_id).unwrapped.task is t
        venv = gym.make_vec(t.env_id, num_envs=2)
        assert venv.task is t and venv.observation_names == t.observation_names()
        assert venv.observation_stage.size == venv.single_observation_space.shape[0]
        assert venv.REWARD_TERMS == t.reward_terms and venv.SUMMARY_FIELDS == t.summary_fields


@pytest.mark.parametrize("kw", [pytest.param({}, marks=pytest.mark.slow),
                                {"sensor_noise_std": 0.02, "sensor_delay_steps": 2, "randomize": True}])
def test_one_env_runs_the_ride_task_as_its_named_constructor_does(kw):
    ride = dict(segment_s=0.4, ride_settle_s=0.1, crash_probability=0.8, **kw)
    named = _play(CrashSeatRideVectorEnv(3, **ride), 450)
    for task in (tasks.RIDE_CRASH, "ride-crash"):
        _same(_play(CrashSeatVectorEnv(3, task=task, **ride), 450), named)
    # the task follows the config's type when no task is named
    _same(_play(CrashSeatVectorEnv(3, RideConfig(**ride)), 450), named)
    single = CrashSeatEnv(task="ride-crash", segment_s=0.6, ride_settle_s=0.2)
    assert isinstance(CrashSeatRideEnv(), CrashSeatEnv) and single.task is tasks.RIDE_CRASH
    assert single.observation_space.shape == (12,)


def test_a_config_of_the_other_task_is_a_clear_error():
    with pytest.raises(TypeError, match="config must be a RideConfig for task 'ride-crash', got EnvConfig"):
        CrashSeatRideVectorEnv(1, EnvConfig())
    with pytest.raises(TypeError, match="config must be a EnvConfig for task 'crash', got RideConfig"):
        CrashSeatVectorEnv(1, RideConfig(), task="crash")
    with pytest.raises(ValueError, match="this env runs task 'ride-crash'"):
        CrashSeatRideVectorEnv(1, task="crash")


def test_the_ride_envs_override_nothing_of_the_crash_envs():
    for named, base in ((CrashSeatRideVectorEnv, CrashSeatVectorEnv), (CrashSeatRideEnv, CrashSeatEnv)):
        own = {k for k in vars(named) if not (k.startswith("__") and k.endswith("__"))}
        # only the task, the constants derived from it and read-outs the crash env lacks
        assert own <= {"TASK", "CONFIG", "REWARD_TERMS", "SUMMARY_FIELDS", "VECTOR_ENV", "segment_s",
                       "crash_onset_s"}, own
        methods = {k for cls in base.__mro__ for k, v in vars(cls).items()
                   if inspect.isfunction(v) or isinstance(v, property)}
        assert not own & methods, own & methods


@pytest.mark.parametrize("name", list(tasks.TASKS))
def test_the_env_default_reward_is_the_training_default(name):
    t = tasks.get(name)
    train = TrainConfig.from_flat(task=name)
    assert CrashSeatVectorEnv(1, task=t).reward_weights == t.default_weights == train.env_config().weights
    assert t.weights_type.from_dict(train.env.reward_weights) == t.default_weights
    expected_peak = {"crash": 3.0, "ride-crash": 1.0}[name]       # docs/TRAINING_STUDY.md; the ride task's own
    assert t.default_weights.peak == expected_peak
    # what the agent is paid: the default env's rewards are the training env's, step by step
    kw = {"randomize": True} if name == "crash" else {"segment_s": 0.6, "ride_settle_s": 0.2, "crash_probability": 1.0}
    default = _play(CrashSeatVectorEnv(2, task=t, **kw), 650)
    trained = _play(CrashSeatVectorEnv(2, task=t, reward_weights=train.env.reward_weights, **kw), 650)
    _same(default, trained)
