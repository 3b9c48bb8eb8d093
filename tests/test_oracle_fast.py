"""The oracle's batched simulation (``oracle._simulate``: schedules precomputed for the horizon, run by
``rollout.rollout_loads`` / ``kernel.step_loads``) against the loop it replaced: ``rollout.rollout`` with a
controller evaluating ``oracle.schedule_force`` each step.  Every number the oracle reads must be the same, bit
for bit, on schedules that hit the end-stop and schedules that do not, on both backends."""
import numpy as np
import pytest

from crashseat_env.physics import dynamics as dyn
from crashseat_env.baselines import oracle as orc
from crashseat_env.physics.params import make_params
from crashseat_env.physics.rollout import rollout, rollout_loads

KEYS = ("lumbar", "peak", "stroke", "hit", "impact")


def _reference(model, forces, span_s, horizon_s, backend):
    lumbar = []

    def controller(out, state):
        lumbar.append(out.lumbar_step_max_N)
        return orc.schedule_force(span_s, forces, state.t)

    start = orc.schedule_force(span_s, forces, np.zeros(model.n))
    s = rollout(model.params, force_N=start, controller=controller, horizon_s=horizon_s, model=model,
                backend=backend).summary
    return {"lumbar": np.array(lumbar).T, "peak": s.peak_lumbar_N, "stroke": s.stroke_max_m,
            "hit": s.end_stop_hit, "impact": s.end_stop_impact_mps}


def _params():
    return make_params(occupant=["5F", "50M", "95M", "50M", "5F", "95M"],
                       pulse=["paper", "paper", "severe", "sled", "severe", "far27"],
                       equipment_kg=[0.0, 10.0, 20.0, 0.0, 5.0, 0.0], absorber="mrea")


def test_commands_equal_schedule_force_at_the_step_times():
    st = orc.OracleSettings()
    model = dyn.build_model(_params(), dyn.DEFAULT_DT)
    forces = np.random.default_rng(1).uniform(0, 12e3, (model.n, st.knots))
    times = orc._step_times(model, st.horizon_s)
    cmds = orc._schedule_commands(st.span_s, forces, times)
    state = dyn.initial_state(model)
    for k, t in enumerate(times):          # the times a controller sees: the state's own clock
        np.testing.assert_array_equal(state.t, np.full(model.n, t))
        assert cmds[k].tobytes() == orc.schedule_force(st.span_s, forces, state.t).tobytes()
        state, _ = dyn.step(model, state, cmds[k])


@pytest.mark.parametrize("backend", ["numba", "numpy"])
def test_simulate_equals_the_controller_rollout_bit_for_bit(backend):
    st = orc.OracleSettings()
    p = _params()
    rng = np.random.default_rng(7)
    fmax = p.mr_max_force_N[:, None]
    # low schedules (end-stop hits, sub-steps) and high ones (no hit), knots varying within a schedule
    forces = np.concatenate([rng.uniform(0.0, 0.3, (p.n, st.knots)), rng.uniform(0.5, 1.0, (p.n, st.knots))]) \
        * np.concatenate([fmax, fmax])
    both = p.select(list(range(p.n)) * 2)
    horizon = 0.12 if backend == "numpy" else st.horizon_s
    ref = _reference(dyn.build_model(both, dyn.DEFAULT_DT), forces, st.span_s, horizon, backend)
    if backend == "numba":
        got = orc._simulate(dyn.build_model(both, dyn.DEFAULT_DT), forces, st.span_s, horizon)
    else:
        model = dyn.build_model(both, dyn.DEFAULT_DT)
        cmds = orc._schedule_commands(st.span_s, forces, orc._step_times(model, horizon))
        got = rollout_loads(model, cmds, backend="numpy")
    assert ref["hit"].any() and not ref["hit"].all()
    for k in KEYS:
        assert got[k].dtype == ref[k].dtype and got[k].shape == ref[k].shape, k
        assert np.ascontiguousarray(got[k]).tobytes() == np.ascontiguousarray(ref[k]).tobytes(), k


def test_rollout_loads_rejects_bad_commands():
    model = dyn.build_model(_params(), dyn.DEFAULT_DT)
    with pytest.raises(ValueError, match=r"commands must be a real array \(T, 6\)"):
        rollout_loads(model, np.zeros((5, 4)))
    with pytest.raises(ValueError, match=r"commands must be a real array"):
        rollout_loads(model, np.zeros(6))
    bad = np.zeros((5, 6))
    bad[3, 2] = np.nan
    with pytest.raises(ValueError, match=r"commands must be finite, got nan \(step 3, system 2\)"):
        rollout_loads(model, bad)


@pytest.mark.parametrize("device", ["mrea", "coulomb"])
def test_full_stroke_bisection_equals_one_read_off_full_rollouts(device):
    """full_stroke_constant_force probes with rollout_loads; the same bisection over rollout's summaries gives
    the same force and summary, bit for bit."""
    import dataclasses

    from crashseat_env.physics.rollout import full_stroke_constant_force
    p = _params()
    n, iters = p.n, 12
    force, summ, ok = full_stroke_constant_force(p, device, iterations=iters)
    kind = 1.0 if device == "mrea" else 0.0
    hi_N = min(60e3, float(p.mr_max_force_N.min())) if device == "mrea" else 60e3
    q = dataclasses.replace(p, absorber_kind=np.full(n, kind), absorber_name=(("mrea",) if kind else ("passive",)) * n)
    model = dyn.build_model(q, dyn.DEFAULT_DT)

    def run(f):
        if device == "mrea":
            return rollout(q, force_N=f, model=model).summary
        return rollout(dataclasses.replace(q, flea_load_N=f)).summary
    lo, hi = np.zeros(n), np.full(n, hi_N)
    for _ in range(iters):
        mid = 0.5 * (lo + hi)
        s = run(mid)
        good = ~s.end_stop_hit & (s.stroke_max_m <= p.stroke_limit_m)
        hi, lo = np.where(good, mid, hi), np.where(good, lo, mid)
    s = run(hi)
    assert force.tobytes() == hi.tobytes() and ok.tobytes() == (~s.end_stop_hit).tobytes()
    for f in s.__dataclass_fields__:
        assert getattr(summ, f).tobytes() == getattr(s, f).tobytes(), f


def test_a_model_with_mr_lag_steps_unfused_and_gives_the_same_numbers():
    """A model the fused loop does not take (MR lag) is stepped by kernel.step_loads: still the controller
    rollout's numbers, bit for bit."""
    from crashseat_env.physics import kernel
    st = orc.OracleSettings()
    p = make_params(occupant=["5F", "95M", "50M"], pulse=["paper", "severe", "sled"], absorber="mrea",
                    mr_lag_s=0.01)
    model = dyn.build_model(p, dyn.DEFAULT_DT)
    assert not kernel.fused_loads_ok(model)
    forces = np.random.default_rng(3).uniform(0.1, 0.9, (p.n, st.knots)) * p.mr_max_force_N[:, None]
    ref = _reference(dyn.build_model(p, dyn.DEFAULT_DT), forces, st.span_s, 0.1, "numba")
    got = orc._simulate(model, forces, st.span_s, 0.1)
    for k in KEYS:
        assert np.ascontiguousarray(got[k]).tobytes() == np.ascontiguousarray(ref[k]).tobytes(), k


def test_the_oracle_benchmark_times_every_configuration_to_the_same_bounds():
    from crashseat_env.bench import oracle as bench

    params = bench.validation_params(1)
    runs = [bench.measure(params, backend, lp_path, max_rounds=2, starts="constant-ideal")
            for backend, lp_path in bench.RUNS]
    assert all(r["peaks_N"] == runs[0]["peaks_N"] for r in runs)     # the substitutions change no number
    assert all(r["lp_calls"] > 0 and 0 < r["lp_seconds"] < r["seconds"] for r in runs)
    from crashseat_env.physics import rollout
    from crashseat_env.baselines import lp, oracle

    assert oracle.rollout_loads is rollout.rollout_loads              # the substitutions end with the measurement
    assert oracle.solve_lp is lp.solve_lp


def test_the_oracle_benchmark_section_reports_its_verdicts():
    from crashseat_env.bench import oracle as bench
    from crashseat_env.baselines.oracle import OracleSettings

    def results(before_s, same=True):
        run = {"crashes": 48, "rounds": 900, "lp_calls": 800, "peaks_N": [1.0]}
        return {"command": "", "date": "d", "code": "c", "crashes": 48, "same_bounds": same,
                "settings": OracleSettings().as_dict(), "lp_backend": "highs-direct",
                "machine": {"platform": "p", "cpu": "x", "cpu_count": 2, "load_average_at_start": [0, 0, 0],
                            "numpy": "n", "scipy": "s"},
                "runs": [dict(run, backend="numba", lp_path="highs-direct", seconds=10.0, seconds_per_crash=10 / 48,
                              lp_seconds=6.0),
                         dict(run, backend="numba", lp_path="linprog", seconds=16.0, seconds_per_crash=16 / 48,
                              lp_seconds=12.0),
                         dict(run, backend="numpy", lp_path="linprog", seconds=before_s,
                              seconds_per_crash=before_s / 48, lp_seconds=12.0)]}

    text = bench.render_section(results(30.0))
    assert "3.00x in one process: **MISSED**" in text and "identical, bit for bit" in text
    assert "60% of the default run" in text and "an LP 2.00x faster" in text and "4.50x shorter" in text
    assert "**met**" in bench.render_section(results(150.0))
    assert "NOT identical" in bench.render_section(results(30.0, same=False))
    two = dict(results(60.0), processes={"workers": 2, "crashes": 48, "seconds": 5.0, "seconds_per_crash": 5 / 48,
                                         "rounds": 900, "peaks_N": [1.0]})
    text = bench.render_section(two)
    assert "The bounds of the 4 runs" in text and "| `numba`, 2 processes (`workers=2`) |" in text
    assert "2.00x the one-process solve" in text
    assert "6.00x in one process, 12.00x in 2 against the `numpy` row: **met**" in text   # the best decides


@pytest.mark.slow
def test_the_oracle_in_two_processes_gives_the_same_bounds():
    import json

    params = make_params(occupant=["50M", "95M", "5F"], pulse=["paper", "severe", "far27"], absorber="mrea",
                         equipment_kg=[0.0, 20.0, 0.0])
    settings = {"max_rounds": 4, "starts": "constant-ideal,hold-25ms"}
    one, two = orc.solve_batch(params, **settings), orc.solve_batch(params, workers=2, **settings)

    def text(results):
        return [json.dumps({k: v for k, v in r.items() if k != "batch_seconds"}, sort_keys=True,
                           default=lambda o: o.tolist()) for r in results]

    assert text(two) == text(one)
    assert len({r["batch_seconds"] for r in two}) == 1


@pytest.mark.parametrize("bad", [0, -2, 1.5, True, "2"])
def test_the_oracles_workers_must_be_a_positive_integer(bad):
    params = make_params(occupant=["50M", "95M"], absorber="mrea")
    with pytest.raises(ValueError, match="workers must be a positive integer"):
        orc.solve_batch(params, workers=bad)
    with pytest.raises(ValueError, match="workers must be a positive integer"):
        orc.Oracle(workers=bad)


def test_ship_bounds_refuses_a_worker_count_below_one(capsys):
    from crashseat_env.baselines import ship_bounds

    with pytest.raises(SystemExit):
        ship_bounds.main(["--workers", "0"])
    assert "--workers must be a positive integer, got 0" in capsys.readouterr().err
