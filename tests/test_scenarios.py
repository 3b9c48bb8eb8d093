"""Scenario choice (crashseat_env.scenarios): staged next-episode builds give exactly the trajectories of
builds at reset time, and the randomisation ranges are validated when they are set."""
import numpy as np
import pytest

from crashseat_env.env import CrashSeatVectorEnv
from crashseat_env.scenarios import DEFAULT_RANDOMIZATION, check_randomize


def _trajectory(stage_batch, n=48, steps=700, seed=3, sampling="uniform"):
    env = CrashSeatVectorEnv(n, randomize=True, randomize_sampling=sampling)
    env._scenarios.stage_batch = stage_batch
    obs, _ = env.reset(seed=seed)
    actions = np.random.default_rng(0).uniform(-1, 1, (steps, n, 1)).astype(np.float32)
    out = [obs]
    for a in actions:
        obs, rew, term, trunc, info = env.step(a)
        out += [obs, rew[:, None], term[:, None].astype(np.float32)]
    return np.concatenate([o.reshape(-1) for o in out]), env._scenarios.staged_hits


@pytest.mark.parametrize("sampling", ["uniform", "arcsine"])
def test_staged_builds_give_the_same_trajectories_as_builds_at_reset(sampling):
    unstaged, hits_none = _trajectory(10 ** 9, sampling=sampling)     # never enough waiting: every build at reset
    staged, hits = _trajectory(8, sampling=sampling)
    assert hits_none == 0 and hits > 50                                # the stage did serve most autoresets
    np.testing.assert_array_equal(staged, unstaged)


def test_assigning_ranges_validates_at_once_and_applies_to_later_episodes():
    env = CrashSeatVectorEnv(4, randomize=True)
    env.reset(seed=0)
    with pytest.raises(ValueError, match="occupant_mass_kg"):
        env.randomize = {"occupant_mass_kg": (20.0, 60.0)}
    assert env.randomize == DEFAULT_RANDOMIZATION                      # unchanged by the refused assignment
    env.randomize = {"occupant_mass_kg": (100.0, 100.0)}
    env.reset(seed=1)
    np.testing.assert_allclose(env.model.params.occupant_mass_kg, 100.0)
    env.randomize = None
    assert env.randomize == {} and check_randomize(False) == {}


def test_scenario_ranges_change_through_sb3_env_method():
    import crashseat_env

    vec = crashseat_env.make_sb3_vec_env(4, randomize=True)
    vec.seed(0)
    vec.reset()
    assert vec.env_method("set_scenario_ranges", {"occupant_mass_kg": (120.0, 120.0)})[0] == {
        "occupant_mass_kg": (120.0, 120.0)}
    with pytest.raises(ValueError, match="occupant_mass_kg"):
        vec.env_method("set_scenario_ranges", {"occupant_mass_kg": (0.0, 10.0)})
    vec.reset()
    masses = [s["occupant_mass_kg"] for s in vec.get_attr("scenarios")]
    assert masses == [120.0] * 4
    names = vec.get_attr("observation_names")[0]
    assert names[0] == "stroke" and len(names) == vec.observation_space.shape[0]
