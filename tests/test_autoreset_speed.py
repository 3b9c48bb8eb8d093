"""Functional tests of the reset path's row-wise helpers: resetting a subset of systems touches only
their rows, and each reset row is bitwise what a full recompute gives."""
import dataclasses

import numpy as np
import pytest

from crashseat_env.physics import dynamics as dyn
from crashseat_env.physics import injury
from crashseat_env.tasks import task
from crashseat_env.envs.env import CrashSeatVectorEnv


def _stepped_env(n=24, steps=60, **kw):
    env = CrashSeatVectorEnv(n, randomize=True, **kw)
    env.reset(seed=3)
    rs = np.random.default_rng(0)
    for _ in range(steps):
        env.step(rs.uniform(-1, 1, (n, 1)).astype(np.float32))
    return env


def _same(a, b):
    return a.shape == b.shape and a.dtype == b.dtype and a.tobytes() == b.tobytes()


def test_reset_summary_rows_touches_only_the_rows_and_matches_new_summary():
    env = _stepped_env()
    s = env._summary
    before = {f: getattr(s, f).copy() for f in s.__dataclass_fields__}
    idx = np.array([1, 5, 17])
    injury.reset_summary_rows(s, idx)
    fresh = injury.new_summary(env.num_envs)
    others = np.setdiff1d(np.arange(env.num_envs), idx)
    for f in s.__dataclass_fields__:
        assert _same(getattr(s, f)[others], before[f][others]), f
        assert _same(getattr(s, f)[idx], getattr(fresh, f)[idx]), f
    assert any(not _same(getattr(s, f), before[f]) for f in before)   # the test can see a change


def test_reset_summary_is_pure_and_equals_the_masked_where():
    env = _stepped_env()
    s = env._summary
    mask = np.zeros(env.num_envs, dtype=bool)
    mask[[0, 9]] = True
    copies = {f: getattr(s, f).copy() for f in s.__dataclass_fields__}
    out = injury.reset_summary(s, mask)
    fresh = injury.new_summary(env.num_envs)
    for f in s.__dataclass_fields__:
        assert _same(getattr(s, f), copies[f])
        assert _same(getattr(out, f), np.where(mask, getattr(fresh, f), copies[f]))


def test_reset_task_rows_matches_new_task_state():
    env = _stepped_env()
    ts = env.task_state
    before = {f.name: getattr(ts, f.name).copy() for f in dataclasses.fields(ts)}
    idx = np.array([2, 3, 20])
    task.reset_task_rows(ts, env.model, idx)
    fresh = task.new_task_state(env.model)
    others = np.setdiff1d(np.arange(env.num_envs), idx)
    for name in before:
        assert _same(getattr(ts, name)[others], before[name][others]), name
        assert _same(getattr(ts, name)[idx], getattr(fresh, name)[idx]), name
    mask = np.zeros(env.num_envs, dtype=bool)
    mask[idx] = True
    pure = task.reset_task_state(task.TaskState(**before), env.model, mask)
    for name in before:
        assert _same(getattr(pure, name), np.where(mask, getattr(fresh, name), before[name]))


def test_initial_outputs_rows_equal_the_full_computation():
    env = _stepped_env()
    idx = np.array([4, 0, 11])
    full = dyn.initial_outputs(env.model, env._state)
    rows = dyn.initial_outputs(env.model, env._state, rows=idx)
    for f in dataclasses.fields(dyn.StepOutputs):
        assert _same(np.asarray(getattr(rows, f.name)), np.asarray(getattr(full, f.name))[idx]), f.name


@pytest.mark.parametrize("kw", [{}, {"observe": "full"}, {"observe": "stopping", "sensor_noise_std": 0.02,
                                                         "sensor_delay_steps": 2}])
def test_observe_rows_equal_the_full_observation(kw):
    env = _stepped_env(**kw)
    idx = np.array([1, 7, 8])
    mask = np.zeros(env.num_envs, dtype=bool)
    mask[idx] = True
    started = env._reset_systems(mask, {}, first=True)
    stage = env.observation_stage
    buf = None if stage.buffer is None else stage.buffer.copy()
    rows = env._observe_rows(idx, started)
    if buf is not None:
        stage.buffer = buf
    full = env._observe(env._initial_outputs(), mask, only_fresh=True)
    assert _same(rows, full[idx])


def test_model_rows_view_gives_the_rows():
    env = _stepped_env()
    idx = np.array([3, 1])
    view = dyn.model_rows(env.model, idx)
    assert view.n == 2
    assert _same(view.params.iarv_N, env.model.params.iarv_N[idx])
    assert _same(view.static_load_N, env.model.static_load_N[idx])
    assert _same(view.leg_geometry.height0_m, env.model.leg_geometry.height0_m[idx])


def test_leg_refresh_rows_equals_full_refresh():
    env = _stepped_env()
    g = env.model.leg_geometry
    g.thigh_m[[2, 6]] *= 1.01
    g.refresh([2, 6])
    part = {k: v.copy() for k, v in g.__dict__.items() if k.startswith("_") and isinstance(v, np.ndarray)}
    g.refresh()
    for k, v in part.items():
        assert _same(v, getattr(g, k)), k


def test_unchanged_labels_keep_their_tuple():
    env = _stepped_env()
    absorber = env.model.params.absorber_name
    mask = np.zeros(env.num_envs, dtype=bool)
    mask[[0, 1]] = True
    env._reset_systems(mask, {})
    assert env.model.params.absorber_name is absorber       # not rebuilt: no system's absorber changed
