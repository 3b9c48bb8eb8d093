"""The oracle bound: never worse than constant-ideal, within the limits, cached by scenario, honest about
infeasibility, and played by ``run_policy`` exactly as ``solve`` simulated it.

Small optimiser budgets (9 knots, a few rounds) keep this file fast; the default settings are
exercised by the grid comparison in docs/MODEL.md section 11.
"""
from __future__ import annotations

import json

import numpy as np
import pytest

from crashseat_env.baselines import oracle as O
from crashseat_env.baselines.constant import ConstantIdeal
from crashseat_env.physics import dynamics as dyn
from crashseat_env.evaluation.evaluate import run_policy
from crashseat_env.physics.params import MR_MAX_FORCE_N, STROKE_LIMIT_M, make_params
from crashseat_env.evaluation.policy import ScenarioView
from crashseat_env.physics.pulses import half_sine
from crashseat_env.physics.rollout import rollout

#: Minutes of subprocesses, oracle solves or training: outside the inner loop (`pytest -m "not slow"`).
pytestmark = pytest.mark.slow

SMALL = dict(knots=9, max_rounds=8, restarts=0)
FEASIBLE = {"occupant": "5F", "pulse": "far27", "equipment_kg": 0.0}
INFEASIBLE = {"occupant": "95M", "pulse": "severe", "equipment_kg": 20.0}
SCENARIOS = [FEASIBLE, INFEASIBLE]


def _params(scenarios):
    return make_params(occupant=[s["occupant"] for s in scenarios], pulse=[s["pulse"] for s in scenarios],
                       equipment_kg=[s["equipment_kg"] for s in scenarios], absorber="mrea")


def _view(params):
    return ScenarioView(params, np.zeros(params.n), dyn.DEFAULT_DT)


@pytest.fixture(scope="module")
def solved(tmp_path_factory):
    """Both scenarios solved once through the cache (one batch), plus the cache folder."""
    cache = tmp_path_factory.mktemp("oracle_cache")
    settings = O.OracleSettings(**SMALL)
    results = O.solve_cached(_params(SCENARIOS), settings=settings, cache_dir=cache)
    return {"cache": cache, "settings": settings, "results": results}


def test_infeasible_scenario_really_is_infeasible():
    """The premise of the infeasible case: even a constant 15 kN command hits the end-stop there."""
    s = rollout(_params([INFEASIBLE]), force_N=MR_MAX_FORCE_N).summary
    assert bool(s.end_stop_hit[0]) and s.end_stop_impact_mps[0] > 1.0
    s = rollout(_params([FEASIBLE]), force_N=MR_MAX_FORCE_N).summary
    assert not bool(s.end_stop_hit[0])


def test_feasible_scenario_beats_constant_ideal(solved):
    r = solved["results"][0]
    assert r["feasible"] is True and r["constant_ideal_feasible"] is True
    assert r["end_stop_hit"] is False and r["end_stop_impact_mps"] == 0.0
    assert r["stroke_max_m"] <= STROKE_LIMIT_M
    assert r["peak_lumbar_N"] <= r["constant_ideal_peak_lumbar_N"]
    # a shaped schedule does much better than a constant one on this soft pulse
    assert r["peak_lumbar_N"] < 0.95 * r["constant_ideal_peak_lumbar_N"]
    assert not r["fell_back_to_constant_ideal"]
    assert r["iterations"] > 0 and r["evaluations"] >= r["iterations"] * (SMALL["knots"] + 1)
    assert r["settings"]["knots"] == SMALL["knots"] and r["settings"]["max_rounds"] == SMALL["max_rounds"]


def test_schedule_within_the_semi_active_limits(solved):
    for r in solved["results"]:
        f = np.array(r["schedule"]["forces_N"])
        assert f.shape == (SMALL["knots"],)
        assert np.all(f >= 0.0) and np.all(f <= MR_MAX_FORCE_N)
        assert r["schedule"]["knot_times_s"] == pytest.approx(np.linspace(0.0, r["schedule"]["span_s"], f.size))
    # the feasible scenario's schedule is shaped, not the constant start
    f = np.array(solved["results"][0]["schedule"]["forces_N"])
    assert f.max() - f.min() > 100.0


def test_reported_outcome_is_the_simulated_one(solved):
    """Re-simulating the reported schedule with a plain rollout gives the reported numbers."""
    p = _params(SCENARIOS)
    forces = np.array([r["schedule"]["forces_N"] for r in solved["results"]])
    span = solved["settings"].span_s
    out = O._simulate(dyn.build_model(p), forces, span, solved["settings"].horizon_s)
    for i, r in enumerate(solved["results"]):
        assert out["peak"][i] == pytest.approx(r["peak_lumbar_N"], rel=1e-12)
        assert out["stroke"][i] == pytest.approx(r["stroke_max_m"], rel=1e-12)
        assert bool(out["hit"][i]) == r["end_stop_hit"]


def test_infeasible_scenario_is_marked_and_minimises_impact_first(solved):
    r = solved["results"][1]
    assert r["constant_ideal_feasible"] is False
    assert r["feasible"] is False and r["end_stop_hit"] is True
    assert r["stages"][0]["stage"] == "impact"
    assert any(s["stage"] == "peak-capped" for s in r["stages"])
    # never a faster end-stop impact than constant-ideal (15 kN); no higher peak at that impact
    assert r["end_stop_impact_mps"] <= r["constant_ideal_end_stop_impact_mps"]
    if r["end_stop_impact_mps"] == r["constant_ideal_end_stop_impact_mps"]:
        assert r["peak_lumbar_N"] <= r["constant_ideal_peak_lumbar_N"]


def test_second_reset_loads_from_cache_with_identical_commands(solved, monkeypatch):
    p = _params(SCENARIOS)
    a = O.Oracle(cache_dir=solved["cache"], progress=False, **SMALL)
    a.reset(_view(p))
    assert all(r["from_cache"] for r in a.results) and a.solve_calls == 0

    def no_solving(*args, **kwargs):
        raise AssertionError("the cache should have been used")

    monkeypatch.setattr(O, "solve_batch", no_solving)
    b = O.Oracle(cache_dir=solved["cache"], progress=False, **SMALL)
    b.reset(_view(p))
    assert all(r["from_cache"] for r in b.results) and b.solve_calls == 0
    for r, ref in zip(b.results, solved["results"]):
        assert r["schedule"]["forces_N"] == ref["schedule"]["forces_N"]
        assert r["peak_lumbar_N"] == ref["peak_lumbar_N"]
    for t in (0.0, 0.0025, 0.0137, 0.08, 0.16, 0.2):
        view = ScenarioView(p, np.full(p.n, t), dyn.DEFAULT_DT)
        np.testing.assert_array_equal(a.act(None, view), b.act(None, view))


def test_cache_file_holds_its_key_and_no_temp_files(solved):
    files = sorted(solved["cache"].iterdir())
    assert len(files) == 2 and all(f.suffix == ".json" for f in files)
    p = _params(SCENARIOS)
    for i in range(2):
        row = p.select([i])
        path = O.cache_path(solved["cache"], row, solved["settings"], dyn.DEFAULT_DT)
        doc = json.loads(path.read_text())
        assert doc["key"] == O.cache_key(row, solved["settings"], dyn.DEFAULT_DT)


def _copy_cache(src, dst):
    dst.mkdir()
    for f in src.iterdir():
        (dst / f.name).write_bytes(f.read_bytes())
    return dst


def test_tampered_key_is_recomputed(solved, tmp_path):
    cache = _copy_cache(solved["cache"], tmp_path / "cache")
    p = _params([FEASIBLE])
    path = O.cache_path(cache, p, solved["settings"], dyn.DEFAULT_DT)
    doc = json.loads(path.read_text())
    good_key = doc["key"]
    doc["key"] = "0" * 64
    doc["schedule"]["forces_N"] = [1234.0] * SMALL["knots"]   # a stale schedule that must not be used
    path.write_text(json.dumps(doc))
    pol = O.Oracle(cache_dir=cache, progress=False, **SMALL)
    pol.reset(_view(p))
    assert pol.results[0]["from_cache"] is False and pol.solve_calls == 1
    assert pol.results[0]["schedule"]["forces_N"] == solved["results"][0]["schedule"]["forces_N"]
    assert json.loads(path.read_text())["key"] == good_key
    assert sorted(f.name for f in cache.iterdir()) == sorted(f.name for f in solved["cache"].iterdir())


def test_changed_physics_is_recomputed(solved, tmp_path, monkeypatch):
    cache = _copy_cache(solved["cache"], tmp_path / "cache")
    monkeypatch.setattr(O, "physics_fingerprint", lambda: "changed-physics")
    p = _params([FEASIBLE])
    pol = O.Oracle(cache_dir=cache, progress=False, **SMALL)
    pol.reset(_view(p))
    assert pol.results[0]["from_cache"] is False and pol.solve_calls == 1
    path = O.cache_path(cache, p, solved["settings"], dyn.DEFAULT_DT)
    assert json.loads(path.read_text())["physics_fingerprint"] == "changed-physics"
    # and a different budget is a different entry, not a reuse
    assert O.cache_path(cache, p, O.OracleSettings(knots=9, max_rounds=9, restarts=0), dyn.DEFAULT_DT) != path


def test_run_policy_reproduces_solve_and_beats_constant_ideal(solved, monkeypatch):
    monkeypatch.setattr(O, "solve_batch", None)  # everything must come from the cache
    pol = O.Oracle(cache_dir=solved["cache"], progress=False, **SMALL)
    rec = run_policy(pol, SCENARIOS)["records"]
    assert all(r["from_cache"] for r in pol.results)   # the env's padded batch has the same keys
    ci = run_policy(ConstantIdeal(), SCENARIOS)["records"]
    for r, ref, c in zip(rec, solved["results"], ci):
        assert r["peak_lumbar_N"] == pytest.approx(ref["peak_lumbar_N"], rel=1e-9)
        assert r["stroke_max_m"] == pytest.approx(ref["stroke_max_m"], rel=1e-9)
        assert r["end_stop_hit"] == ref["end_stop_hit"]
        assert c["peak_lumbar_N"] == pytest.approx(ref["constant_ideal_peak_lumbar_N"], rel=1e-9)
    assert not rec[0]["end_stop_hit"] and rec[0]["peak_lumbar_N"] <= ci[0]["peak_lumbar_N"]
    assert rec[1]["end_stop_impact_mps"] <= ci[1]["end_stop_impact_mps"]


def test_schedule_force_interpolates_and_holds():
    f = np.array([[0.0, 1000.0, 3000.0], [500.0, 500.0, 500.0]])
    t = np.array([0.05, 0.2])
    np.testing.assert_allclose(O.schedule_force(0.1, f, t), [1000.0, 500.0])
    np.testing.assert_allclose(O.schedule_force(0.1, f, np.array([0.075, 0.03])), [2000.0, 500.0])
    np.testing.assert_allclose(O.schedule_force(0.1, f, np.array([0.5, 0.0])), [3000.0, 500.0])
    # equal knots give exactly their value at any time (a constant schedule is constant-ideal, bit for bit)
    c = np.full((1, 5), 6682.123456789)
    for tt in np.linspace(0.0, 0.3, 37):
        assert O.schedule_force(0.16, c, np.array([tt]))[0] == c[0, 0]


def test_scenario_key_ignores_batch_padding_but_not_physics():
    a = make_params(occupant="50M", pulse="paper", absorber="mrea")
    padded = make_params(occupant=["50M", "50M"], pulse=["paper", half_sine(peak_g=30.0, duration_s=0.05)],
                         absorber="mrea").select([0])
    s = O.OracleSettings()
    assert padded.pulse_table.shape[1] > a.pulse_table.shape[1]
    assert O.cache_key(a, s, 1e-3) == O.cache_key(padded, s, 1e-3)
    assert O.cache_key(a, s, 1e-3) != O.cache_key(make_params(occupant="50M", pulse="paper", absorber="mrea",
                                                              k_lumbar=150e3), s, 1e-3)
    assert O.cache_key(a, s, 1e-3) != O.cache_key(a, s, 5e-4)
    assert O.cache_key(a, s, 1e-3) != O.cache_key(a, O.OracleSettings(knots=17), 1e-3)


def test_act_before_reset_and_bad_settings_raise():
    with pytest.raises(RuntimeError):
        O.Oracle(progress=False).act(None, _view(_params([FEASIBLE])))
    with pytest.raises(ValueError):
        O.OracleSettings(knots=1)
    with pytest.raises(ValueError):
        O.OracleSettings(fd_step=0.0)
    with pytest.raises(ValueError):
        O.solve(_params(SCENARIOS), **SMALL)


def test_bad_starts_are_refused_by_name():
    for bad in ("hold-25ms", "constant-ideal,no-such-shape", "constant-ideal,hold-25ms,hold-25ms", 3):
        with pytest.raises(ValueError, match="starts"):
            O.OracleSettings(starts=bad)


def test_every_start_is_recorded_and_the_best_kept(solved):
    feasible, infeasible = solved["results"]
    names = solved["settings"].start_names
    assert set(feasible["start_peaks_N"]) == set(names) and len(names) == 4
    assert feasible["start"] in names
    assert feasible["peak_lumbar_N"] == pytest.approx(min(feasible["start_peaks_N"].values()), rel=1e-12)
    # the end-stop scenario starts from constant-ideal alone (its first stage minimises the impact)
    assert list(infeasible["start_peaks_N"]) == ["constant-ideal"]


def test_shaped_starts_use_the_stroke_and_stay_within_the_limits():
    params = O._as_mrea(_params([FEASIBLE, {"occupant": "95M", "pulse": "paper", "equipment_kg": 20.0}]))
    settings = O.OracleSettings(**SMALL)
    for name in settings.start_names[1:]:
        forces = O._shaped_starts(params, settings, dyn.DEFAULT_DT, name)
        assert forces.min() >= 0.0 and forces.max() <= MR_MAX_FORCE_N
        out = O._simulate(dyn.build_model(params, dyn.DEFAULT_DT), forces, settings.span_s, settings.horizon_s)
        # the level's bisection leaves the stroke just inside the limit (within a few mm)
        assert np.all(out["stroke"] <= STROKE_LIMIT_M) and np.all(out["stroke"] > STROKE_LIMIT_M - 0.005), name


def test_multistart_finds_the_lower_optimum_the_constant_start_misses():
    """95M, paper pulse, 20 kg: from constant-ideal alone the optimiser stays near the constant (about 10.3 kN
    of lumbar load); the spike-and-ramp start reaches a lower one, and the multi-start keeps it."""
    params = _params([{"occupant": "95M", "pulse": "paper", "equipment_kg": 20.0}])
    single = O.solve(params, starts="constant-ideal", max_rounds=60)
    multi = O.solve(params, max_rounds=60)
    assert multi["peak_lumbar_N"] <= single["peak_lumbar_N"]
    assert multi["start_peaks_N"]["constant-ideal"] == pytest.approx(single["peak_lumbar_N"], rel=1e-12)
    assert multi["peak_lumbar_N"] < 0.98 * single["peak_lumbar_N"]
    assert multi["feasible"] and not multi["end_stop_hit"]


def test_fingerprint_covers_the_kernel_source_without_importing_it(tmp_path, monkeypatch):
    """The compiled kernel (the default backend the oracle runs) is part of the physics fingerprint: a changed
    kernel source gives another fingerprint; and reading it imports nothing heavy."""
    import importlib.util
    import subprocess
    import sys

    code = ("import sys; from crashseat_env.baselines import oracle; oracle.physics_fingerprint(); "
            "print('numba' in sys.modules)")
    out = subprocess.run([sys.executable, "-c", code], capture_output=True, text=True, check=True).stdout
    assert out.strip() == "False"
    before = O.physics_fingerprint()
    fake = tmp_path / "kernel.py"
    fake.write_text(open(importlib.util.find_spec("crashseat_env.physics.kernel").origin).read() + "\n# changed\n")
    real = importlib.util.find_spec

    def find_spec(name, *a, **kw):
        spec = real(name, *a, **kw)
        if name == "crashseat_env.physics.kernel":
            spec.origin = str(fake)
        return spec

    monkeypatch.setattr(importlib.util, "find_spec", find_spec)
    monkeypatch.setattr(O, "_FINGERPRINT", None)
    assert O.physics_fingerprint() != before
