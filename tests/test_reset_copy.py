"""A reset at full speed: the compiled row copy (``kernel.ROW_COPY`` through ``update_systems_from``'s ``copy``),
the in-place state reset (``dynamics.reset_system_rows``), the compiled restart (``kernel.restart_rows``: the state
rows reset and their first outputs in one call) and the stage served in one vectorised check each give what the NumPy paths give, bit for bit.

Bitwise equality (``np.array_equal`` / ``tobytes``) is the check: a copy and an elementwise computation of the same
operations have no rounding to allow for.  The env-level comparison of a randomised rollout (observations, rewards,
flags, every info array) against the NumPy backend is tests/test_kernel.py's
``test_env_with_the_kernel_equals_the_reference``; here the parts, and a rollout with lag, seat and continuous draws.
"""
from __future__ import annotations

import dataclasses

import numpy as np
import pytest

pytest.importorskip("numba")

from crashseat_env.physics import dynamics as dyn  # noqa: E402
from crashseat_env.physics import rows as sim_rows
from crashseat_env.physics.rows import update_systems_from
from crashseat_env.physics import kernel  # noqa: E402
from crashseat_env.envs.env import CrashSeatVectorEnv  # noqa: E402
from crashseat_env.physics.params import make_params  # noqa: E402
from crashseat_env.tasks.scenarios import episode_fields  # noqa: E402


def _model_arrays(model) -> dict:
    """Every per-system array a reset writes (parameters, model rows, leg, row constants, unique buffers) and the
    batch-wide flags, by name."""
    out = {f"params.{f.name}": getattr(model.params, f.name) for f in dataclasses.fields(model.params)}
    for name in dyn._MODEL_ROW_FIELDS + ("unique_index",):
        out[name] = getattr(model, name)
    for name in ("prop_contact_u", "prop_fine_u", "prop_fine_contact_u"):   # the rows in use (the others are free)
        out[name] = getattr(model, name)[model.unique_index]
    g = model.leg_geometry
    out.update({f"leg.{name}": getattr(g, name) for name in dyn._LEG_FIELDS + sim_rows._LEG_CONSTANTS})
    out["row_constants"] = dyn._row_constants(model)
    out["flags"] = (model.any_lag, model.any_suspension, model.any_offstate, g._all_exact_held)
    return out


def _assert_models_same(a, b, where):
    x, y = _model_arrays(a), _model_arrays(b)
    assert x.keys() == y.keys()
    for name in x:
        if isinstance(x[name], tuple):
            assert x[name] == y[name], f"{where}: {name}"
        else:
            assert np.asarray(x[name]).tobytes() == np.asarray(y[name]).tobytes(), f"{where}: {name}"


def test_the_compiled_row_copy_writes_what_numpy_writes(monkeypatch):
    """Rows from a source of other occupants, absorbers, legs and MR lags (a wider pulse table too), then pulses
    and lags from episode fields: every array of the two models equal after each update, and their steps too."""
    calls = []
    copy = kernel.RowCopy()
    monkeypatch.setattr(copy, "batch_last", lambda *a: (calls.append(1), kernel.RowCopy.batch_last(*a)))
    base = make_params(occupant=["50M"] * 6, pulse="paper")
    source = make_params(occupant=["95M", "5F", 61.5, 88.0], pulse=["sled", "severe", "far27", "paper"],
                         absorber=["mrea", "passive", "mrea", "mrea"], leg=["coupled", "coupled", "sliding", "coupled"])
    source = dataclasses.replace(source, mr_lag_s=np.array([0.0, 0.0, 0.004, 0.01]))
    src = dyn.build_model(source)
    models = [dyn.build_model(base) for _ in range(2)]
    states = [dyn.initial_state(m) for m in models]
    fields = episode_fields([{"pulse": p, "mr_lag_s": lag} for p, lag in
                             (("severe", 0.0), ("far27", 0.002), ("sled", 0.0))])
    for k, (idx, rows, ep) in enumerate([([1, 4], [2, 0], None), ([0, 5, 3], [3, 1, 2], [0, 1, 2]),
                                         ([2], [0], [1]), ([1, 4], [2, 0], None)]):
        for m, c in zip(models, (None, copy)):
            episode = [] if ep is None else [(np.array(idx), fields, np.array(ep))]
            update_systems_from(m, [(np.array(idx), src, np.array(rows))], episode, copy=c)
        _assert_models_same(models[0], models[1], f"update {k}")
        for _ in range(30):
            states = [dyn.step(m, s, 4e3)[0] for m, s in zip(models, states)]
        assert states[0].x.tobytes() == states[1].x.tobytes(), f"update {k}: state"
    assert models[1].any_lag and not models[1].leg_geometry._all_exact_held   # the flags followed the rows
    assert len(calls) >= 4                  # the compiled copy wrote rows (after the wider table's NumPy path)


def test_reset_system_rows_equals_reset_systems():
    model = dyn.build_model(make_params(occupant=["5F", "50M", "95M", 70.0, 55.0], pulse=["paper", "sled", "severe",
                                                                                         "far27", "paper"]))
    state = dyn.initial_state(model)
    for _ in range(40):
        state, _ = dyn.step(model, state, 6e3)
    mask = np.array([False, True, False, True, True])
    ref = dyn.reset_systems(model, state, mask)
    dyn.reset_system_rows(model, state, np.nonzero(mask)[0])          # in place
    for f in dataclasses.fields(dyn.SimState):
        assert np.asarray(getattr(state, f.name)).tobytes() == np.asarray(getattr(ref, f.name)).tobytes(), f.name


def _bytes_of(obj) -> dict:
    return {f.name: np.asarray(getattr(obj, f.name)).tobytes() for f in dataclasses.fields(obj)}


@pytest.mark.parametrize("kw", [{}, {"mr_lag_s": 0.003, "observe": "full"}, {"leg": "sliding"}])
def test_the_compiled_restart_equals_the_reference(kw):
    """kernel.restart_rows: the state rows put back in place, and the rows' state and first outputs, bit for bit
    dynamics.restart_rows (systems stepped into different states first, some at the end-stop)."""
    envs = []
    for _ in range(2):
        env = CrashSeatVectorEnv(12, randomize=True, max_episode_steps=40, **kw)
        env.reset(seed=4)
        action = np.linspace(-1, 1, 12, dtype=np.float32)[:, None]
        for _ in range(57):
            env.step(action)
        envs.append(env)
    idx = np.array([0, 3, 7, 11])
    ref_state, ref_out = dyn.restart_rows(envs[0].model, envs[0]._state, idx)
    state, out = kernel.restart_rows(envs[1].model, envs[1]._state, idx)
    assert _bytes_of(state) == _bytes_of(ref_state)
    assert _bytes_of(out) == _bytes_of(ref_out)
    assert _bytes_of(envs[1]._state) == _bytes_of(envs[0]._state)      # the whole state, the rows reset in place
    assert np.all(envs[1]._state.t[idx] == 0.0) and np.any(envs[1]._state.t != 0.0)


def test_the_compiled_restart_refuses_rows_outside_the_batch():
    env = CrashSeatVectorEnv(3)
    env.reset(seed=0)
    with pytest.raises(ValueError, match="indices must be in"):
        kernel.restart_rows(env.model, env._state, np.array([3]))


def _rollout(backend, steps=360, n=20):
    """A randomised rollout over every randomisable key, continuous occupant and seat draws, arcsine sampling,
    MR lag: observations, rewards, flags and the info of each step."""
    ranges = {"occupant_mass_kg": (45.0, 110.0), "dv_ftps": (27.0, 50.0), "peak_g": (27.0, 51.0),
              "equipment_kg": (0.0, 20.0), "seat_mass_kg": (10.0, 20.0), "mr_lag_s": (0.0, 0.01)}
    env = CrashSeatVectorEnv(n, randomize=ranges, randomize_sampling="arcsine", max_episode_steps=60,
                             randomize_resolution={"occupant_mass_kg": 0, "seat_mass_kg": 0}, backend=backend)
    env._scenarios.stage_batch = 4
    obs, _ = env.reset(seed=21)
    rng = np.random.default_rng(2)
    out = [obs]
    for _ in range(steps):
        a = rng.uniform(-1, 1, (n, 1)).astype(np.float32)
        a[:3] = -1.0                        # these reach the end-stop
        obs, rew, term, trunc, info = env.step(a)
        out.append((obs, rew, term, trunc, {k: np.asarray(v) for k, v in info.items()}))
    return out, env


def test_a_randomised_rollout_with_the_fast_resets_equals_the_numpy_backend():
    (ref, ref_env), (got, env) = _rollout("numpy"), _rollout("numba")
    assert env._scenarios.staged_hits > 40                            # the stage served the autoresets
    np.testing.assert_array_equal(ref[0], got[0])
    for k, (a, b) in enumerate(zip(ref[1:], got[1:])):
        for x, y, name in zip(a[:4], b[:4], ("obs", "reward", "terminated", "truncated")):
            np.testing.assert_array_equal(x, y, err_msg=f"step {k}: {name}")
        assert a[4].keys() == b[4].keys(), f"step {k}"
        for key in a[4]:
            np.testing.assert_array_equal(a[4][key], b[4][key], err_msg=f"step {k}: info {key}")
    _assert_models_same(ref_env.model, env.model, "final model")


def test_a_suspended_model_restarts_through_the_reference():
    """A model with a flight suspension (whose first outputs carry the spring's preload) takes dynamics.restart_rows:
    the same state rows and outputs as the reference, the rows reset in place."""
    p = dataclasses.replace(make_params(occupant=["50M", "5F", "95M"], absorber="mrea"),
                            suspension_stiffness_N_per_m=np.full(3, 40e3))
    models = [dyn.build_model(p), dyn.build_model(p)]
    states = []
    for m in models:
        s = dyn.initial_state(m)
        for _ in range(30):
            s, _ = dyn.step(m, s, 3e3)
        states.append(s)
    idx = np.array([2, 0])
    ref_state, ref_out = dyn.restart_rows(models[0], states[0], idx)
    state, out = kernel.restart_rows(models[1], states[1], idx)
    assert _bytes_of(state) == _bytes_of(ref_state)
    assert _bytes_of(out) == _bytes_of(ref_out)
    assert _bytes_of(states[1]) == _bytes_of(states[0])
    assert np.all(states[1].t[idx] == 0.0) and states[1].t[1] > 0.0
