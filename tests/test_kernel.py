"""The compiled step (crashseat_env/physics/kernel.py, backend="numba") equals the NumPy reference, dynamics.step, bit
for bit.

Bitwise is tighter than the issue's relative 1e-12: every output and every final state field is compared with
``np.array_equal``.  The batches are made to take every path the kernel has or hands back: free flight and
sticking, the device limit (MR viscous term), MR lag, end-stop hits (the sub-steps of ``dynamics._fine_steps``,
with a few systems and with many), the held and the sliding leg, randomised episodes with autoreset, sensor
noise and delay, and every observation mode.
"""
from __future__ import annotations

import dataclasses
import subprocess
import sys

import numpy as np
import pytest
from gymnasium.vector import AutoresetMode

pytest.importorskip("numba")

from crashseat_env.physics import dynamics as dyn  # noqa: E402
from crashseat_env.physics.rows import update_systems
from crashseat_env.physics import kernel  # noqa: E402
from crashseat_env.envs.env import CrashSeatVectorEnv  # noqa: E402
from crashseat_env.physics.params import make_params  # noqa: E402
from crashseat_env.physics.rollout import rollout, step_function  # noqa: E402
from crashseat_env.tasks.task import OBSERVE_MODES  # noqa: E402


def _assert_same(a, b, where):
    for f in dataclasses.fields(a):
        x, y = getattr(a, f.name), getattr(b, f.name)
        assert np.array_equal(np.asarray(x), np.asarray(y)), f"{where}: {f.name} differs"


def _mixed_params(n, leg="coupled", seed=0, lag=True):
    """``n`` systems over occupants, pulses and both absorbers, MR lag on some (``lag``; else none), MR systems a
    third of each."""
    rng = np.random.default_rng(seed)
    occ = rng.choice(["5F", "50M", "95M"], n).tolist()
    pulse = rng.choice(["paper", "sled", "severe", "far27"], n).tolist()
    absorber = ["passive" if i % 3 == 0 else "mrea" for i in range(n)]
    p = make_params(occupant=occ, pulse=pulse, absorber=absorber, leg=leg)
    lag_s = np.where(rng.random(n) < 0.5, rng.uniform(0.002, 0.02, n), 0.0)
    return dataclasses.replace(p, mr_lag_s=lag_s if lag else np.zeros(n))


@pytest.mark.parametrize("n, leg, lag", [(5, "coupled", True), (97, "coupled", True), (40, "sliding", True),
                                        (64, "coupled", False)])
def test_kernel_step_equals_the_reference_on_mixed_batches(n, leg, lag):
    """Without MR lag in the batch the kernel takes its own command clip (``kernel._capacity_plain``)."""
    p = _mixed_params(n, leg, seed=n, lag=lag)
    m_ref, m_k = dyn.build_model(p), dyn.build_model(p)
    assert m_k.any_lag == lag
    s_ref, s_k = dyn.initial_state(m_ref), dyn.initial_state(m_k)
    rng = np.random.default_rng(1)
    hits = stuck = limited = 0
    for k in range(300):
        # commands from nothing (free fall to the stop) to the cap (the seat sticks), changing every 20 steps
        if k % 20 == 0:
            cmd = rng.choice([0.0, 2e3, 6e3, 15e3, 20e3], n)
        s_ref, o_ref = dyn.step(m_ref, s_ref, cmd)
        s_k, o_k = kernel.step(m_k, s_k, cmd)
        _assert_same(o_ref, o_k, f"step {k} outputs")
        _assert_same(s_ref, s_k, f"step {k} state")
        hits += int(np.count_nonzero(o_ref.end_stop_impact_mps > 0))
        stuck += int(np.count_nonzero(o_ref.stroke_rate_mps == 0.0))
        limited += int(np.count_nonzero(np.abs(o_ref.ea_force_N) >= p.mr_max_force_N * (1 - 1e-12)))
    assert hits > 0 and stuck > 0 and limited > 0, (hits, stuck, limited)     # every path was taken


def test_systems_with_their_own_free_propagator_take_the_per_system_blocks():
    """Where systems that share a unique row have different free propagators, the kernel keeps one block per
    system (kernel._propagators' check) and still equals the reference."""
    p = make_params(occupant=["50M"] * 6, pulse="severe", absorber="mrea")
    models = [dyn.build_model(p) for _ in range(2)]
    for m in models:                        # system 0's free step as if it were a 95M's (same unique row as the others)
        m.prop[0] = dyn.build_model(make_params(occupant="95M", pulse="severe", absorber="mrea")).prop[0]
    states = [dyn.initial_state(m) for m in models]
    for _ in range(200):
        states[0], o_ref = dyn.step(models[0], states[0], 5e3)
        states[1], o_k = kernel.step(models[1], states[1], 5e3)
        _assert_same(o_ref, o_k, "outputs")
        _assert_same(states[0], states[1], "state")
    assert models[1]._hot["_kernel"]["i_free"] is None               # one block per system
    assert not np.array_equal(states[1].x[0], states[1].x[1])


def test_rollout_takes_the_backend_and_gives_the_same_result():
    p = _mixed_params(12)
    a = rollout(p, force_N=4e3, horizon_s=0.2, record=True, backend="numpy")
    b = rollout(p, force_N=4e3, horizon_s=0.2, record=True)         # the default: the kernel
    _assert_same(a.final_state, b.final_state, "final state")
    _assert_same(a.summary, b.summary, "summary")
    for key in a.history:
        assert np.array_equal(a.history[key], b.history[key]), key
    assert a.summary.end_stop_hit.any()


def _assert_info_same(a, b, where):
    assert sorted(a) == sorted(b), where
    for key in a:
        if isinstance(a[key], dict):            # SAME_STEP's final_info
            _assert_info_same(a[key], b[key], f"{where}: {key}")
        else:
            np.testing.assert_array_equal(np.asarray(a[key]), np.asarray(b[key]), err_msg=f"{where}: {key}")


@pytest.mark.parametrize("observe, autoreset", [
    pytest.param(m, AutoresetMode.NEXT_STEP, marks=() if m == "basic" else pytest.mark.slow) for m in OBSERVE_MODES]
    + [pytest.param("full", AutoresetMode.SAME_STEP, marks=pytest.mark.slow)])
def test_env_with_the_kernel_equals_the_reference(observe, autoreset, monkeypatch):
    """Randomised episodes with autoreset (both modes), MR lag, sensor noise and delay, end-stop hits: every
    observation, reward, flag and info array equal, and the final state and episode summary; the resets rewrite
    rows (stale) and move the unique buffers."""
    kw = dict(randomize=True, sensor_noise_std=0.02, sensor_delay_steps=2, mr_lag_s=0.005, observe=observe,
              max_episode_steps=90, autoreset_mode=autoreset)
    seen = {"stale": 0, "moved": 0}
    gather = kernel._propagators

    def counting(model, buf, stale):
        seen["stale"] += int(stale.size > 0)
        seen["moved"] += int(buf["engaged_of"] is not None and buf["engaged_of"] is not model.prop_contact_u)
        return gather(model, buf, stale)
    monkeypatch.setattr(kernel, "_propagators", counting)
    envs = [CrashSeatVectorEnv(16, backend=b, **kw) for b in ("numpy", "numba")]
    assert [e.backend for e in envs] == ["numpy", "numba"]
    results = [e.reset(seed=7) for e in envs]
    np.testing.assert_array_equal(results[0][0], results[1][0])
    rng = np.random.default_rng(3)
    hits = resets = 0
    for k in range(720):
        a = rng.uniform(-1.0, 1.0, (16, 1)).astype(np.float32)
        a[: 4] = -1.0                           # no force: these reach the end-stop
        out = [e.step(a) for e in envs]
        for x, y, name in zip(out[0], out[1], ("obs", "reward", "terminated", "truncated")):
            np.testing.assert_array_equal(x, y, err_msg=f"step {k}: {name}")
        _assert_info_same(out[0][4], out[1][4], f"step {k}")
        hits += int(np.count_nonzero(envs[0]._out.end_stop_impact_mps > 0))
        resets += int(np.count_nonzero(out[0][2] | out[0][3]))
    assert hits > 0 and resets >= 16 and seen["stale"] > 0 and seen["moved"] > 0, (hits, resets, seen)
    assert envs[1].model._hot["_kernel"]["i_free"] is not None      # the shared blocks, kept through the resets
    _assert_same(envs[0]._state, envs[1]._state, "final state")
    _assert_same(envs[0]._summary, envs[1]._summary, "episode summary")


def test_a_suspended_model_takes_the_reference_step():
    p = dataclasses.replace(make_params(occupant=["50M"] * 3, absorber="mrea"),
                            suspension_stiffness_N_per_m=np.full(3, 40e3))
    m_ref, m_k = dyn.build_model(p), dyn.build_model(p)
    assert m_k.any_suspension
    s_ref, s_k = dyn.initial_state(m_ref), dyn.initial_state(m_k)
    for _ in range(100):
        s_ref, o_ref = dyn.step(m_ref, s_ref, 3e3)
        s_k, o_k = kernel.step(m_k, s_k, 3e3)
    _assert_same(o_ref, o_k, "outputs")
    _assert_same(s_ref, s_k, "state")


def test_a_bad_backend_is_one_line_error():
    with pytest.raises(ValueError, match=r"^backend must be one of numpy, numba, got 'jax'$"):
        step_function("jax")
    with pytest.raises(ValueError, match=r"^backend must be one of numpy, numba, got 'cuda'$"):
        CrashSeatVectorEnv(1, backend="cuda")


def test_the_kernel_is_the_default_and_the_numpy_backend_does_not_import_numba():
    """The kernel is the default of rollout, EnvConfig and the envs (which say which backend runs); the NumPy
    reference stays a choice that never imports Numba."""
    from crashseat_env.tasks.config import EnvConfig
    from crashseat_env.envs.env import CrashSeatEnv
    from crashseat_env.physics.rollout import DEFAULT_BACKEND

    assert DEFAULT_BACKEND == "numba" and EnvConfig().backend == "numba"
    assert step_function() is kernel.step
    assert CrashSeatVectorEnv(2).backend == "numba" and CrashSeatEnv()._vec.backend == "numba"
    code = ("import sys; from crashseat_env.envs.env import CrashSeatVectorEnv; "
            "e = CrashSeatVectorEnv(2, backend='numpy'); e.reset(seed=0); e.step(e.action_space.sample()); print(e.backend, 'numba' in sys.modules)")
    out = subprocess.run([sys.executable, "-c", code], capture_output=True, text=True, check=True)
    assert out.stdout.strip() == "numpy False"


@pytest.mark.parametrize("field, value", [("x", np.nan), ("x", np.inf), ("leg_force_N", np.nan), ("x", 1e306),
                                          ("x", 1.5e308), ("ea_yield_energy_J", 1.2e308)])
def test_non_finite_and_huge_states_give_the_reference_result(field, value):
    """The kernel's finiteness check (a compiled bound, the reference's sums beyond it) raises where the
    reference raises, with its message, and otherwise gives its state: NaN and inf, numbers large enough that
    the fallback runs but every sum is finite (1e306), and finite numbers whose sum overflows (two of 1.5e308)."""
    p = _mixed_params(6, seed=2)
    results = []
    for step in (dyn.step, kernel.step):
        m = dyn.build_model(p)
        s = dyn.initial_state(m)
        for _ in range(3):
            s, _ = step(m, s, 3e3)
        v = np.array(getattr(s, field), dtype=float)
        if field == "x":
            v[1:3, dyn.DRI_X] = value
        else:
            v[1:3] = value
        try:
            results.append(step(m, dataclasses.replace(s, **{field: v}), 3e3))
        except dyn.NonFiniteStateError as e:
            results.append(str(e))
    ref, got = results
    if isinstance(ref, str):
        assert got == ref
    else:
        assert not isinstance(got, str), got
        _assert_same(ref[0], got[0], "state")
        _assert_same(ref[1], got[1], "outputs")


@pytest.mark.slow          # inner-loop budget: CI runs it; a lighter sibling stays in the inner loop
def test_the_validation_checks_hold_on_the_kernel():
    """crashseat_env.reports.validate's energy balance and Radau comparison run on the kernel (the default backend):
    the same figures as on the NumPy reference, bit for bit, and within the validation's targets."""
    from crashseat_env.reports import validate

    p, force = validate.energy_cases()
    e = {b: validate.energy_balance(p, force_N=force, dt=1e-4, horizon_s=0.12, backend=b) for b in ("numpy", "numba")}
    assert e["numba"]["backend"] == "numba"
    assert e["numba"]["closure_J"] == e["numpy"]["closure_J"] and e["numba"]["max_rel_error"] < 1e-2
    assert validate.energy_balance(p, force_N=force, dt=1e-4, horizon_s=0.12)["backend"] == "numba"
    s = validate.solver_accuracy(quick=True)
    assert s["backend"] == "numba"
    assert s["peak_max_rel_error"] < 5e-3 and s["stroke_max_abs_error_m"] < 1e-3, s


def test_the_compiled_sub_steps_equal_the_reference_sub_steps():
    """kernel._fine_kernel against dynamics._fine_steps on every system of mixed batches, at every step of a
    rollout (free, engaged, sticking, at the device limit, passive and MR, with and without a viscous term),
    not only on the steps that cross the stroke limit."""
    for n, seed, lag in ((23, 4, True), (3, 5, False)):
        p = _mixed_params(n, seed=seed, lag=lag)
        m = dyn.build_model(p)
        s = dyn.initial_state(m)
        rng = np.random.default_rng(seed)
        idx = np.arange(n)
        for k in range(160):
            cmd = rng.choice([0.0, 3e3, 9e3, 15e3, 30e3], n)
            cap = dyn._capacity(m, s, cmd, m.dt)[0]
            z = np.empty((dyn.NCOL, n))
            z[:dyn.NX] = s.x.T
            z[dyn.COL_A0], z[dyn.COL_FSEAT] = s.floor_acc_mps2, 0.0
            z[dyn.COL_FLEG], z[dyn.COL_DA0] = rng.normal(0, 50, n), rng.normal(0, 5, n)
            z[dyn.COL_DFLEG] = rng.normal(0, 20, n)
            a1 = s.floor_acc_mps2 + z[dyn.COL_DA0]
            sub = idx if k % 2 else np.sort(rng.choice(n, rng.integers(1, n + 1), replace=False))
            xs, fa_mean, fa_end, work, visc, imp, maxima, eng = dyn._fine_steps(m, sub, z, a1[sub], cap[sub])
            outs = [np.full(n, np.nan) for _ in range(6)]
            xn, got_max = np.full((n, dyn.NX), np.nan), np.empty((5, sub.size))
            viscous = dyn._hot_arrays(m)["any_viscous"]
            kernel._fine_kernel(sub, np.ascontiguousarray(s.x), z, a1, cap, m.unique_index, m.prop_fine_u,
                                m.prop_fine_contact_u, dyn._row_constants(m), m.dt, viscous, s.ea_yield_energy_J,
                                s.ea_viscous_energy_J, xn, *outs, got_max)
            f_abs, f_mean, yield_new, visc_new, impact, engaged = outs
            assert np.array_equal(xn[sub], xs.T) and np.array_equal(f_mean[sub], fa_mean)
            assert np.array_equal(f_abs[sub], fa_end) and np.array_equal(impact[sub], imp)
            assert np.array_equal(yield_new[sub], s.ea_yield_energy_J[sub] + work)
            assert np.array_equal(engaged[sub], eng) and np.array_equal(got_max, maxima)
            if viscous:
                assert np.array_equal(visc_new[sub], s.ea_viscous_energy_J[sub] + visc)
            s, _ = dyn.step(m, s, cmd)


def test_the_kernel_keeps_the_step_cache_of_the_reference():
    """The kernel's compiled row updates (region changes, rows rewritten by update_systems) keep the model's
    step cache as the reference's: a model stepped by the kernel, its rows rewritten, then stepped by
    dynamics.step goes on bitwise as a model stepped by dynamics.step throughout."""
    p = _mixed_params(9, seed=8)
    other = make_params(occupant=["95M", "5F", 61.0], pulse=["severe", "sled", "paper"], absorber="mrea")
    models = [dyn.build_model(p) for _ in range(2)]
    states = [dyn.initial_state(m) for m in models]
    for k in range(240):
        if k == 120:                        # three systems get new rows mid-episode, the end-stop already hit
            for m in models:
                update_systems(m, [1, 4, 7], other)
        first = kernel.step if k < 180 else dyn.step
        states[0], o_ref = dyn.step(models[0], states[0], 2e3)
        states[1], o_k = first(models[1], states[1], 2e3)
        _assert_same(o_ref, o_k, f"step {k} outputs")
        _assert_same(states[0], states[1], f"step {k} state")
    assert states[0].x.shape == (9, dyn.NX)


def test_outputs_of_is_the_dataclass_and_needs_every_field():
    """dynamics.outputs_of (the compiled step's outputs without the frozen __init__): equal to StepOutputs(**fields),
    frozen, replaceable and picklable like it; a missing or unknown field is refused by name."""
    import pickle

    names = [f.name for f in dataclasses.fields(dyn.StepOutputs)]
    fields = {name: np.full(3, float(i)) for i, name in enumerate(names)}
    fast, ref = dyn.outputs_of(**fields), dyn.StepOutputs(**fields)
    assert type(fast) is dyn.StepOutputs
    assert all(getattr(fast, name) is getattr(ref, name) for name in names)
    with pytest.raises(dataclasses.FrozenInstanceError):
        fast.t_s = np.zeros(3)
    assert dataclasses.replace(fast, t_s=np.ones(3)).t_s.tolist() == [1.0, 1.0, 1.0]
    assert pickle.loads(pickle.dumps(fast)).lumbar_N.tolist() == fields["lumbar_N"].tolist()
    missing = dict(fields)
    del missing["lumbar_N"]
    with pytest.raises(TypeError, match="missing fields \\['lumbar_N'\\]"):
        dyn.outputs_of(**missing)
    with pytest.raises(TypeError, match="unknown fields \\['lumbar_kN'\\]"):
        dyn.outputs_of(**fields, lumbar_kN=np.zeros(3))
