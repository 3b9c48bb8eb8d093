"""Scenario choice (crashseat_env.tasks.scenarios): staged next-episode builds give exactly the trajectories of
builds at reset time, and the randomisation ranges are validated when they are set."""
import numpy as np
import pytest

from crashseat_env.envs.env import CrashSeatVectorEnv
from crashseat_env.physics.rows import EPISODE_FIELDS, update_systems_from
from crashseat_env.tasks.scenarios import DEFAULT_RANDOMIZATION, check_randomize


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


@pytest.mark.parametrize("sampling", [pytest.param("uniform", marks=pytest.mark.slow), "arcsine"])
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


def test_library_rows_equal_fresh_builds_and_each_key_is_built_once():
    """After autoresets, every system's parameters and propagators are bitwise those of its scenario built alone."""
    from crashseat_env.physics import dynamics as dyn
    from crashseat_env.tasks.scenarios import params_for, structure_key

    env = CrashSeatVectorEnv(24, randomize=True)
    env.reset(seed=5)
    a = np.zeros((24, 1), dtype=np.float32)
    for _ in range(400):
        env.step(a)
    sampler = env._scenarios
    assert sampler.staged_hits > 24                        # autoresets happened, served from the stage
    keys = {structure_key(s) for s in sampler.spec}
    assert sampler.library.builds == sampler.library.fill >= len(keys)
    model = env.model
    for i in (0, 7, 23):
        alone = dyn.build_model(params_for([dict(sampler.spec[i])]), env.dt)
        np.testing.assert_array_equal(model.prop[i], alone.prop[0])
        u = model.unique_index[i]
        np.testing.assert_array_equal(model.prop_fine_contact_u[u], alone.prop_fine_contact_u[0])
        for name in ("k_lumbar", "occupant_mass_kg", "pulse_peak_g", "pulse_dv_mps", "flea_load_N", "mr_lag_s"):
            assert getattr(model.params, name)[i] == getattr(alone.params, name)[0], name
        np.testing.assert_array_equal(model.params.pulse_table[i, :alone.params.pulse_table.shape[1]],
                                      alone.params.pulse_table[0])
        assert model.params.pulse_name[i] == alone.params.pulse_name[0]
        assert model.params.occupant_label[i] == alone.params.occupant_label[0]


def test_a_library_that_starts_again_changes_no_trajectory():
    full, _ = _trajectory(8, n=16, steps=500)
    env_small = CrashSeatVectorEnv(16, randomize=True)
    env_small._scenarios.stage_batch = 8
    env_small._scenarios.library.max_rows = 20           # starts again from none many times
    obs, _ = env_small.reset(seed=3)
    actions = np.random.default_rng(0).uniform(-1, 1, (500, 16, 1)).astype(np.float32)
    out = [obs]
    for a in actions:
        obs, rew, term, trunc, info = env_small.step(a)
        out += [obs, rew[:, None], term[:, None].astype(np.float32)]
    assert env_small._scenarios.library.generation > 2
    np.testing.assert_array_equal(np.concatenate([o.reshape(-1) for o in out]), full)


@pytest.mark.parametrize("bad, match", [
    ({"occupant_kg": 1.0}, "unknown randomize_resolution key"),
    ({"occupant_mass_kg": -1.0}, r"randomize_resolution\['occupant_mass_kg'\].*-1"),
    ({"equipment_kg": "fine"}, r"randomize_resolution\['equipment_kg'\].*fine"),
    ({"seat_mass_kg": float("nan")}, r"randomize_resolution\['seat_mass_kg'\]"),
    ([1.0], "randomize_resolution must be None or a dict"),
])
def test_bad_resolution_is_refused_at_construction(bad, match):
    with pytest.raises(ValueError, match=match):
        CrashSeatVectorEnv(2, randomize=True, randomize_resolution=bad)


def test_resolution_rounds_draws_within_their_range():
    env = CrashSeatVectorEnv(64, randomize={"occupant_mass_kg": (60.2, 70.7), "equipment_kg": (0.0, 3.0)},
                             randomize_resolution={"occupant_mass_kg": 2.0, "equipment_kg": 0})
    env.reset(seed=0)
    m = np.array([s["occupant_mass_kg"] for s in env.scenarios])
    e = np.array([s["equipment_kg"] for s in env.scenarios])
    assert m.min() >= 60.2 and m.max() <= 70.7
    on_grid = np.isclose(m % 2.0, 0.0)
    assert on_grid.sum() >= 50 and np.all(on_grid | np.isin(m, [60.2, 70.7]))   # the ends are clipped to the range
    assert len(np.unique(e)) == 64                       # step 0: continuous


def test_matrix_exponentials_run_with_one_blas_thread(monkeypatch):
    """The propagator builds limit BLAS to one thread (threadpoolctl), so more BLAS threads cannot slow them."""
    from threadpoolctl import threadpool_info, threadpool_limits

    from crashseat_env.physics import dynamics as dyn
    from crashseat_env.physics.params import make_params

    seen = []
    real = dyn.expm

    def spy(M):
        seen.append([lib["num_threads"] for lib in threadpool_info() if lib["user_api"] == "blas"])
        return real(M)

    monkeypatch.setattr(dyn, "expm", spy)
    with threadpool_limits(limits=2, user_api="blas"):       # as a user's process may have them
        outside = [lib["num_threads"] for lib in threadpool_info() if lib["user_api"] == "blas"]
        dyn.build_model(make_params(occupant=["5F", "95M"]))
    assert outside and max(outside) == 2                   # the check below could fail
    assert seen and all(threads and max(threads) == 1 for threads in seen)


def test_episode_rows_must_hold_every_field():
    from crashseat_env.physics import dynamics as dyn
    from crashseat_env.physics.params import make_params

    model = dyn.build_model(make_params(occupant=["5F", "95M"], absorber="mrea"))
    fields = {"pulse_name": ("x",), "pulse_table": np.zeros((1, 3))}
    with pytest.raises(ValueError, match="episode fields lack"):
        update_systems_from(model, [], [(np.array([0]), fields, np.array([0]))])
    good = {name: getattr(model.params, name) for name in EPISODE_FIELDS}
    good["mr_lag_s"] = np.array([-1.0, 0.0])
    with pytest.raises(ValueError, match="mr_lag_s must be finite and non-negative"):
        update_systems_from(model, [], [(np.array([0]), good, np.array([0]))])


@pytest.mark.parametrize("n", [3, 40])         # a reset's few rows, and a batch's many (checked in NumPy)
def test_bad_episode_rows_and_indices_are_refused_for_few_and_many_systems(n):
    from crashseat_env.physics import dynamics as dyn
    from crashseat_env.physics.params import make_params

    model = dyn.build_model(make_params(occupant=["5F", "95M"] * (n // 2) + ["50M"] * (n % 2), absorber="mrea"))
    idx = np.arange(n)
    for name, bad, message in (("pulse_table_dt_s", 0.0, "pulse table step must be positive"),
                               ("pulse_table_dt_s", np.nan, "pulse table step must be positive"),
                               ("mr_lag_s", np.inf, "mr_lag_s must be finite and non-negative")):
        fields = {key: np.array(getattr(model.params, key), copy=True) if isinstance(getattr(model.params, key),
                                                                                      np.ndarray)
                  else getattr(model.params, key) for key in EPISODE_FIELDS}
        fields[name][n - 1] = bad
        with pytest.raises(ValueError, match=message):
            update_systems_from(model, [], [(idx, fields, idx)])
    with pytest.raises(ValueError, match=rf"indices must be in \[0, {n}\)"):
        update_systems_from(model, [(np.r_[idx[1:], n], model, idx)])


def test_a_reset_option_that_randomisation_would_replace_is_an_error():
    env = CrashSeatVectorEnv(3, randomize=True)
    env.reset(seed=0)
    with pytest.raises(ValueError, match=r"reset option\(s\) \['occupant'\] would be replaced by the randomised "
                                         r"\['occupant_mass_kg'\]"):
        env.reset(options={"occupant": "95M"})
    with pytest.raises(ValueError, match=r"\['dv_ftps', 'peak_g'\]"):
        env.reset(options={"pulse": "paper"})
    env.reset(options={"occupant": "95M", "randomize": False})       # this reset only, as asked
    assert all(s["occupant"] == "95M" for s in env.scenarios)
    env.reset(options={"absorber": "mrea"})                          # not randomised: no clash
    # with the occupant's range removed, the option applies under randomisation too
    env.set_scenario_ranges({"dv_ftps": (30.0, 40.0)})
    env.reset(seed=1, options={"occupant": "5F"})
    assert all(s["occupant"] == "5F" for s in env.scenarios)
