import pytest
"""The step's propagator cache: rows rewritten by a reset are marked stale and set by the
next step together with the rows whose region changed, so that the cache always holds each system's propagator
for the region it starts the step in; the bench's library-filled column."""
import dataclasses

import numpy as np

from crashseat_env.physics import dynamics as dyn
from crashseat_env.physics.rows import _replace_fields
from crashseat_env.bench import environment as bench_env
from crashseat_env.envs.env import CrashSeatVectorEnv
from crashseat_env.envs.ride_env import CrashSeatRideVectorEnv


def _expected_hot(model, contact, ride):
    """Each system's propagator (batch last), stroke-rate response and constant seat force for its region."""
    u = model.unique_index
    P = np.where(contact[:, None, None], model.prop_contact_u[u], model.prop)
    if model.prop_ride_u is not None:
        P = np.where(ride[:, None, None], model.prop_ride_u[u], P)
    rc = dyn._row_constants(model)
    if model.any_suspension:
        force = np.where(ride, rc[dyn._R_RIDE + 4], np.where(contact, rc[dyn._R_ENGAGED + 4], rc[dyn._R_FREE + 4]))
    else:
        p, w = model.params, -model.absorber_static_N
        force = np.where(contact, w - p.end_stop_k * p.stroke_limit_m, w)
    return P.transpose(2, 1, 0), P[:, dyn.VS, dyn.COL_FSEAT], force


def _check_cache(model):
    hot = model._hot
    fresh = ~hot["stale"]
    A, bvs, force = _expected_hot(model, hot["contact"], hot["ride"])
    assert hot["A"].flags.c_contiguous
    # the compiled step does not read A: the rows it changed are marked behind there (the reference sets them)
    current = fresh & ~hot["behind"]
    assert hot["A"][:, :, current].tobytes() == A[:, :, current].tobytes()
    assert hot["bvs"][fresh].tobytes() == bvs[fresh].tobytes()
    assert hot["fconst"][fresh].tobytes() == force[fresh].tobytes()


def _run(env, steps, n):
    actions = np.where(np.arange(n) % 3 == 0, -1.0, 0.3)[:, None].astype(np.float32)   # some hit the end-stop
    env.reset(seed=5)
    stale_seen = ride_seen = 0
    for k in range(steps):
        env.step(actions * (1 if k % 50 < 40 else -1))
        hot = env.model._hot
        stale_seen += int(hot["stale"].sum())
        ride_seen += int(hot["ride"].sum())
        _check_cache(env.model)
    return stale_seen, ride_seen


def test_randomised_resets_leave_stale_rows_that_the_next_step_sets():
    n = 24
    env = CrashSeatVectorEnv(n, randomize=True)
    assert _run(env, 400, n)[0] > 0                    # resets happened, and left their rows to the next step
    # a stale row of the cache is set by the step, whatever region it starts in
    model = env.model
    model._hot["stale"][:] = True
    model._hot["A"][:] = np.nan
    state, _ = dyn.step(model, env._state, np.zeros(n))
    assert not model._hot["stale"].any()
    _check_cache(model)


def test_ride_batch_cache_holds_the_region_propagators():
    env = CrashSeatRideVectorEnv(8, segment_s=1.0, ride_settle_s=0.2, crash_probability=1.0)
    stale_seen, ride_seen = _run(env, 600, 8)
    assert stale_seen > 0 and ride_seen > 0             # systems reset, and steps started within the ride travel


def test_replace_fields_equals_dataclasses_replace():
    env = CrashSeatVectorEnv(4, randomize=True)
    env.reset(seed=1)
    p = env.model.params
    changes = {"pulse_name": tuple(reversed(p.pulse_name)), "occupant_label": tuple("x" for _ in range(4))}
    a, b = dataclasses.replace(p, **changes), _replace_fields(p, changes)
    assert type(a) is type(b) and a.__dict__.keys() == b.__dict__.keys()
    assert all(a.__dict__[k] is b.__dict__[k] or a.__dict__[k] == b.__dict__[k] for k in a.__dict__)
    assert p.pulse_name != b.pulse_name                 # the original is left as it was


@pytest.mark.slow          # inner-loop budget: CI runs it; a lighter sibling stays in the inner loop
def test_fill_library_stops_once_no_row_is_built():
    env = CrashSeatVectorEnv(16, randomize=True)
    env.reset(seed=0)
    action = np.zeros((16, 1), dtype=np.float32)
    out = bench_env.fill_library(env, action, max_s=60.0, quiet_steps=20, quiet_episodes=5)
    assert out["filled"] and out["steps"] >= 20 and out["rows"] == env._scenarios.library.builds
    out = bench_env.fill_library(env, action, max_s=0.0)
    assert not out["filled"] and out["steps"] == 1


def test_bench_table_has_the_library_filled_column():
    row = {"num_envs": 256, "backend": "numba", "simulator_steps_per_s": 1e6, "native_steps_per_s": 4e5, "sync_steps_per_s": 2e3,
           "native_over_sync": 200.0, "native_cost_over_simulator": 1.2, "randomized_steps_per_s": 2e5,
           "randomized_over_fixed": 0.5, "randomized_filled_steps_per_s": 3.4e5, "randomized_filled_over_fixed": 0.92,
           "randomized_library_rows": 1386, "randomized_fill_steps": 5000, "randomized_library_filled": True}
    text = bench_env.render_section([row, {**row, "num_envs": 64, "randomized_library_filled": False}], "crashseat bench")
    assert "randomised, library filled, steps/s" in text and "includes the row library's one-off fill" in text
    assert "| 256 | 400,000 | 200,000 | 0.50 | 340,000 | 0.92 | 1,386 (5,000) |" in text
    assert "Simulator step: backend `numba` (the compiled kernel" in text
    assert "(5,000, still growing)" in text
    assert "with the fill 0.50 (MISSED), library filled 0.92 (met)" in text     # the target: 0.9


def test_split_step_times_each_part_of_a_randomised_step_and_restores_the_env():
    """The env benchmark's breakdown wraps the env's own methods: every part it names exists on the env, the
    parts fit inside the step, the autoreset path is taken, and the env is left as it was."""
    env = CrashSeatVectorEnv(8, randomize=True)
    env.reset(seed=1)
    action = np.full((8, 1), 0.5, dtype=np.float32)
    before = dict(env.__dict__)
    split = bench_env.split_step(env, action, 300)          # 300 ms: every 250-step episode autoresets once
    parts = [label for _, label in bench_env.SPLIT_PARTS]
    assert split["steps"] == 300 and all(split[p] >= 0 for p in parts)
    assert split["simulator step"] + split["autoreset"] <= split["step_s"]
    assert 0 < split["system resets"] <= split["autoreset"]
    assert all(env.__dict__.get(attr) is before.get(attr) for attr, _ in bench_env.SPLIT_PARTS)
    env.step(action)


def test_bench_section_says_where_the_randomised_step_spends_its_extra_time():
    def part(step, sim, auto, blocks):
        return {"steps": 10, "step_s": step, "simulator step": sim, "autoreset": auto, "system resets": auto / 2,
                "first observations": auto / 4, "blocks": blocks}
    row = {"num_envs": 256, "backend": "numba", "simulator_steps_per_s": 1e6, "native_steps_per_s": 4e5,
           "sync_steps_per_s": 2e3, "native_over_sync": 200.0, "native_cost_over_simulator": 1.2,
           "randomized_steps_per_s": 2e5, "randomized_over_fixed": 0.5, "randomized_filled_steps_per_s": 3.4e5,
           "randomized_filled_over_fixed": 0.92, "randomized_library_rows": 1386, "randomized_fill_steps": 5000,
           "randomized_library_filled": True,
           "split": {"fixed": part(2e-4, 1e-4, 1e-5, 12), "randomised": part(5e-4, 1.5e-4, 2e-4, 250)}}
    text = bench_env.render_section([row], "crashseat bench")
    assert ("N = 256: +0.300 ms, of which the simulator step +0.050 (its batch reads 250 distinct propagator blocks "
            "a step, the fixed mix 12), the autoreset +0.190 and the rest +0.060; with the autoreset and the rest at "
            "the fixed env's cost the ratio would be 0.80") in text


def test_paired_rates_give_the_median_rate_and_the_median_of_the_rounds_ratios(monkeypatch):
    rates = iter([10.0, 5.0, 20.0, 4.0, 10.0, 9.0])          # fixed, randomised, per round: ratios 0.5, 0.2, 0.9
    monkeypatch.setattr(bench_env, "_rate", lambda fn, n, min_time_s, max_steps: next(rates))
    rate, ratio = bench_env._paired(None, None, 8, 0.3, rounds=3)
    assert (rate, ratio) == (5.0, 0.5)
