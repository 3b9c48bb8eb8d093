"""The ride task's yardsticks (baselines/ride.py) and its measurement (crashseat_env/reports/ride_results.py)."""
import json

import numpy as np
import pytest

from crashseat_env.reports import ride_results as rr
from crashseat_env.baselines.feedback import tuned
from crashseat_env.baselines.ride import (RIDE_POLICY_NAMES, RideCrashSwitched, RideSkyhook, crash_observation,
                                          decode_ride, get_ride_policy, skyhook_command)
from crashseat_env.cli import main
from crashseat_env.physics.params import make_params
from crashseat_env.evaluation.policy import ScenarioView
from crashseat_env.tasks.ride_task import RIDE_OBS
from crashseat_env.tasks.task import BASIC_OBS

SCENARIOS = [{"occupant": o, "pulse": p} for o in ("5F", "95M") for p in ("paper", "far27")]


def _obs(rng, n, **si):
    """A random ride observation batch (scaled), with some values set in SI units."""
    obs = rng.uniform(-1, 1, (n, len(RIDE_OBS)))
    names = [name for name, _ in RIDE_OBS]
    for key, value in si.items():
        obs[:, names.index(key)] = np.asarray(value) / dict(RIDE_OBS)[key]
    return obs


def test_crash_observation_is_the_crash_tasks_basic_layout():
    rng = np.random.default_rng(0)
    obs = _obs(rng, 5, seat_pan_weight=700.0, descent_velocity=-12.8)
    crash = crash_observation(obs, np.full(5, 0.05))
    basic = dict(BASIC_OBS)
    assert crash.shape == (5, len(BASIC_OBS))
    np.testing.assert_array_equal(crash[:, :7], obs[:, :7])
    np.testing.assert_allclose(crash[:, 7] * basic["time_since_impact"], 0.05)
    np.testing.assert_allclose(crash[:, 8] * basic["seat_pan_weight"], 700.0)
    np.testing.assert_allclose(crash[:, 9] * basic["impact_floor_velocity"], -12.8)


def test_skyhook_pushes_against_the_seats_motion_only():
    # seat moving down (about the descent) while stroking down: the device can push it up
    o = {"seat_velocity": np.array([-12.9, -12.7, -12.9, -12.7]), "descent_velocity": np.full(4, -12.8),
         "stroke_rate": np.array([0.01, 0.01, -0.01, -0.01])}
    f = skyhook_command(o, 1000.0)
    np.testing.assert_allclose(f, [100.0, 0.0, 0.0, 100.0], rtol=1e-9)
    assert np.all(skyhook_command(o, 0.0) == 0.0)
    with pytest.raises(ValueError, match="gain_Ns_per_m"):
        RideSkyhook(-1.0)


@pytest.mark.parametrize("name", [n for n in RIDE_POLICY_NAMES if n != "ride-known-onset-co"])   # the diagnostic
def test_ride_baselines_are_causal(name):
    """The same observations give the same commands whatever the scenario behind them says."""
    rng = np.random.default_rng(1)
    obs_seq = [_obs(rng, 4, floor_acceleration=a, stroke=s)
               for a, s in ((0.0, 0.0), (50.0, 0.01), (60.0, 0.02), (80.0, 0.05), (10.0, 0.1))]
    outs = []
    for params in (make_params(occupant=["5F"] * 4, pulse="paper"), make_params(occupant=["95M"] * 4, pulse="severe")):
        policy = get_ride_policy(name)
        policy.reset(ScenarioView(params, np.zeros(4), 1e-3))
        outs.append([policy.act(o, ScenarioView(params, np.zeros(4), 1e-3)) for o in obs_seq])
    np.testing.assert_array_equal(np.array(outs[0]), np.array(outs[1]))


def test_switched_detector_latches_and_needs_consecutive_samples():
    params = make_params(occupant=["50M"] * 3)
    view = ScenarioView(params, np.zeros(3), 1e-3)
    policy = RideCrashSwitched(tuned("vlea"), detect_floor_g=4.0, detect_samples=2, detect_stroke_m=None)
    policy.reset(view)
    rng = np.random.default_rng(2)
    g = 9.80665
    # system 0: one sample above 4 g (a spike, no detection); 1: two in a row; 2: never
    floor = [(5 * g, 5 * g, 0.0), (0.0, 5 * g, 0.0), (0.0, 0.0, 0.0), (0.0, 0.0, 0.0)]
    forces = [policy.act(_obs(rng, 3, floor_acceleration=np.array(a), stroke=np.zeros(3), seat_pan_weight=700.0),
                         view) for a in floor]
    np.testing.assert_array_equal(np.isnan(policy.detected_s), [True, False, True])
    assert policy.detected_s[1] == pytest.approx(1e-3)          # the second decision (t = 1 ms)
    assert forces[-1][1] > 5000.0 and forces[-1][0] < 2000.0 and forces[-1][2] < 2000.0
    with pytest.raises(ValueError, match="needs a detector"):
        RideCrashSwitched(tuned("vlea"), detect_floor_g=None, detect_stroke_m=None)
    with pytest.raises(ValueError, match="detect_samples"):
        RideCrashSwitched(tuned("vlea"), detect_samples=0)
    with pytest.raises(ValueError, match="causal"):
        RideCrashSwitched(get_ride_policy("ride-skyhook"))


def test_decode_ride_round_trips_si_units():
    rng = np.random.default_rng(3)
    obs = _obs(rng, 2, stroke=0.02, seat_pan_weight=650.0)
    o = decode_ride(obs)
    np.testing.assert_allclose(o["stroke"], 0.02)
    np.testing.assert_allclose(o["seat_pan_weight"], 650.0)


@pytest.mark.slow          # inner-loop budget: CI runs it; a lighter sibling stays in the inner loop
def test_run_ride_measures_response_and_false_alarms():
    policy = rr.resolve("ride-crash-switched")
    crash = rr.run_ride(policy, SCENARIOS, crash_probability=1.0, segment_s=1.2, seed=3,
                        env_kwargs={"ride_settle_s": 0.2})
    assert np.all(np.isfinite(crash["onset_s"]))
    latency_ms = 1e3 * crash["response_s"]
    assert np.all((latency_ms >= 0) & (latency_ms < 10.0)), latency_ms   # a 4 g detector on 27-48 g pulses
    detector_ms = 1e3 * (crash["detected_s"] - crash["onset_s"])
    assert np.all(detector_ms <= latency_ms + 1e-9)
    assert not crash["false_alarm"].any()
    flight = rr.run_ride(policy, SCENARIOS, crash_probability=0.0, segment_s=1.2, seed=4,
                         env_kwargs={"ride_settle_s": 0.2})
    assert not flight["false_alarm"].any() and np.all(np.isnan(flight["detected_s"]))
    # a controller that commands 3 kN throughout: every flight step is a false alarm by the definition
    from crashseat_env.evaluation.policy import CallablePolicy

    stiff = CallablePolicy(lambda obs: np.full(obs.shape[0], 3000.0), name="stiff")
    stiff.observe = "ride"
    stiff_flight = rr.run_ride(stiff, SCENARIOS, crash_probability=0.0, segment_s=1.2, seed=4,
                               env_kwargs={"ride_settle_s": 0.2})
    assert stiff_flight["false_alarm"].all()


@pytest.mark.slow          # ~8 s: two controllers on the 24 crashes and three flights
def test_measure_controller_and_table():
    row = rr.measure_controller("ride-passive", flight_systems=3, flight_segment_s=1.5, settle_s=0.5)
    assert row["controller"] == "ride-passive" and row["false_alarms"] == 0
    assert row["crash_end_stop_hits"] == 24 and row["missed_crashes"] == 24    # 0 N never responds
    assert 0.0 < row["ride_aw_mps2"] < 0.2 and 0.0 < row["ride_seat_pct"] < 40.0
    flea = rr.measure_controller("ride-flea", flight_systems=3, flight_segment_s=1.5, settle_s=0.5)
    assert flea["passive_absorber"] and flea["ride_seat_pct"] > 80.0          # the FLEA locks the suspension
    data = {"controllers": [row, flea, {**row, "controller": rr.BEST_PASSIVE}], "crash_only": {"soft-landing-feedback": {
        "crash_lumbar_iarv_mean": 1.1, "crash_lumbar_iarv_worst": 1.5, "crash_end_stop_hits": 1}},
        "flight_systems": 3, "flight_segment_s": 1.5, "response_force_N": 2000.0, "sweep": [],
        "best_passive": {"c_Ns_per_m": 181.0}}
    table = rr.format_table(data)
    assert "`ride-passive`" in table and "passive" in table
    verdicts = rr.targets(data, "ride-flea")
    assert [t.split(" below ")[-1] for t, _, _ in verdicts[:2]] == [
        "the device's off-state (`ride-passive`)", f"the best passive damper (`{rr.BEST_PASSIVE}`)"]
    assert verdicts[0][2] is False and verdicts[1][2] is False        # the FLEA locks the suspension: worse ride
    assert verdicts[-1][0].startswith("no false alarm") and verdicts[-1][2] is True
    text = rr.to_json(data)
    assert "NaN" not in text and json.loads(text)["controllers"][0]["latency_ms_mean"] is None
    # the command's report: the columns' units and direction, the table, each controller's targets
    report = rr.format_report(data)
    assert "a_w: ISO 2631-1 W_k-weighted rms seat acceleration in flight, m/s^2 (lower is better)" in report
    assert table in report
    flea_lines = [line for line in report.splitlines() if line.startswith("  `ride-flea`: ")]
    assert len(flea_lines) == len(verdicts) == 4 and flea_lines[0].endswith("MISSED") and flea_lines[-1].endswith("met")
    assert not any(line.startswith("  `ride-passive`: ") for line in report.splitlines())   # the reference


def test_resolve_refuses_unknown_and_crash_only_specs():
    with pytest.raises(ValueError, match="unknown ride controller"):
        rr.resolve("bogus")
    with pytest.raises(ValueError, match="only ride-switched, ride-crash-switched, ride-crash-switched-sky, "
                                         "ride-crash-switched-co, ride-known-onset-co take a crash part"):
        rr.resolve("ride-passive+vlea")
    with pytest.raises(ValueError, match="ride observation"):
        rr.resolve(tuned("vlea"))
    assert rr.resolve("ride-crash-switched+vlea").crash_policy.name == "vlea"


def test_cli_ride_refuses_bad_input_before_running(capsys):
    assert main(["ride", "--policy", "bogus"]) == 2
    assert "unknown ride controller 'bogus'" in capsys.readouterr().err
    assert main(["ride", "--flight-systems", "0"]) == 2
    assert "--flight-systems" in capsys.readouterr().err


def test_user_function_reads_the_ride_observation(tmp_path):
    path = tmp_path / "soft.py"
    path.write_text("import numpy as np\ndef zero(obs):\n    return np.zeros(obs.shape[0])\n")
    policy = rr.resolve(f"{path}:zero")
    assert policy.observe == "ride"


def test_the_crash_tasks_evaluation_refuses_a_ride_controller():
    from crashseat_env.evaluation.evaluate import make_grid, run_policy

    with pytest.raises(ValueError, match="crashseat ride"):
        run_policy(get_ride_policy("ride-passive"), make_grid(["50M"], ["paper"], [0.0]))


def test_flight_records_start_settled_and_the_table_counts_ten_thousand_seconds():
    """The flight batch's settling time is its slowest system's (ride.settle_time_s); the RESULTS table's
    FLIGHT_SYSTEMS segments then hold at least the target's 10^4 settled flight seconds."""
    from crashseat_env.physics import ride
    from crashseat_env.physics.params import make_params

    scenarios = rr._flight_scenarios(rr.FLIGHT_SYSTEMS)
    settle = rr.flight_settle_s(scenarios)
    p = make_params(occupant=["5F", "50M", "95M"], equipment_kg=[0.0, 0.0, 20.0], absorber="mrea",
                    suspension_stiffness_N_per_m=16e3)
    assert settle == pytest.approx(float(np.max(ride.settle_time_s(p))))
    assert settle > 2.0                          # the issue's "about 2 s", not the task's fixed 0.5 s
    assert rr.FLIGHT_SYSTEMS * (rr.FLIGHT_SEGMENT_S - settle) >= rr.TARGET_FLIGHT_S
    with pytest.raises(ValueError, match="flight_segment_s"):
        rr._flight_kwargs(scenarios[:3], 1.5, None, None)
    kw, s = rr._flight_kwargs(scenarios[:3], 1.5, 0.4, {"ride_settle_s": 0.9})
    assert s == 0.4 and kw["ride_settle_s"] == 0.4          # an explicit settle_s wins


def test_scores_against_both_ride_references():
    """Every controller's a_w, VDV and SEAT against the device's off-state and the best passive damper, and the
    corrected task's targets (15 % and 5 % below them)."""
    def row(name, aw, vdv, seat):
        return {"controller": name, "ride_aw_mps2": aw, "ride_vdv": vdv, "ride_seat_pct": seat,
                "crash_lumbar_iarv_mean": 1.0, "crash_lumbar_iarv_worst": 1.2, "crash_end_stop_hits": 0,
                "false_alarms": 0, "flight_s": 10_000.0, "ride_travel_max_m": 0.001, "passive_absorber": False,
                "latency_ms_mean": 5.0, "latency_ms_worst": 6.0, "missed_crashes": 0}
    data = {"controllers": [row("ride-passive", 0.40, 0.80, 60.0), row("semi", 0.30, 0.66, 45.0),
                            row(rr.BEST_PASSIVE, 0.32, 0.60, 48.0)],
            "crash_only": {"soft-landing-feedback": {"crash_lumbar_iarv_mean": 1.0, "crash_lumbar_iarv_worst": 1.2,
                                                     "crash_end_stop_hits": 0}},
            "best_passive": {"c_Ns_per_m": 977.0}, "flight_systems": 3, "flight_segment_s": 10.0,
            "response_force_N": 2000.0, "sweep": []}
    gains = {g["controller"]: g for g in rr.reference_gains(data)}
    assert gains["semi"]["aw_vs_offstate"] == pytest.approx(0.25)
    assert gains["semi"]["aw_vs_best_passive"] == pytest.approx(1 - 0.30 / 0.32)
    assert gains["semi"]["vdv_vs_best_passive"] == pytest.approx(1 - 0.66 / 0.60)      # worse: negative
    assert gains["semi"]["seat_vs_offstate"] == pytest.approx(0.25)
    text = rr.format_table(data)
    assert "c = 977 N s/m" in text and "| `semi` | +25.0 % | +6.2 % |" in text
    verdicts = {t: ok for t, _, ok in rr.targets(data, "semi")}
    assert verdicts["a_w at least 15 % below the device's off-state (`ride-passive`)"] is True
    assert verdicts[f"a_w at least 5 % below the best passive damper (`{rr.BEST_PASSIVE}`)"] is True
    data["controllers"][1]["ride_aw_mps2"] = 0.31                                      # 3.1 % below: missed
    verdicts = {t: ok for t, _, ok in rr.targets(data, "semi")}
    assert verdicts[f"a_w at least 5 % below the best passive damper (`{rr.BEST_PASSIVE}`)"] is False
    assert not any(line.startswith(f"  `{rr.BEST_PASSIVE}`: ") for line in rr.format_report(data).splitlines())


def test_classical_ride_laws_command_only_where_the_device_can_do_what_they_ask():
    from crashseat_env.baselines.ride import (RideBalance, RideHybrid, RideSkyhookOnOff, balance_command,
                                              hybrid_command, onoff_skyhook_command)
    from crashseat_env.physics.params import SUGGESTED_SUSPENSION_STIFFNESS_N_PER_M as K

    d = np.full(4, -12.8)                                  # the descent
    o = {"seat_velocity": d + [-0.1, 0.1, -0.1, 0.1], "floor_velocity": d + [0.2, 0.2, -0.2, -0.2],
         "descent_velocity": d, "stroke_rate": np.array([0.01, 0.01, -0.01, -0.01]),
         "stroke": np.array([-0.002, 0.002, 0.002, -0.002])}
    np.testing.assert_array_equal(onoff_skyhook_command(o, 30.0), [30.0, 0.0, 0.0, 30.0])
    np.testing.assert_allclose(hybrid_command(o, 1000.0, 1.0), skyhook_command(o, 1000.0))   # alpha 1: skyhook
    # groundhook: the device pushes the floor down while the seat strokes down (floor moving up, rate > 0)
    np.testing.assert_allclose(hybrid_command(o, 1000.0, 0.0), [200.0, 200.0, 200.0, 200.0])
    np.testing.assert_allclose(hybrid_command(o, 1000.0, 0.5), [150.0, 100.0, 100.0, 150.0])
    # balance: only while the seat returns to its ride position (stroke and rate of opposite signs)
    np.testing.assert_allclose(balance_command(o, 0.5), [0.5 * K * 0.002, 0.0, 0.5 * K * 0.002, 0.0])
    for bad in (lambda: RideSkyhookOnOff(-1.0), lambda: RideHybrid(alpha=1.5), lambda: RideBalance(-0.1)):
        with pytest.raises(ValueError):
            bad()


@pytest.mark.slow          # ~8 s: four flights of two segments
def test_tune_yardsticks_picks_the_lowest_a_w_on_the_sweep_flights():
    grid = {"ride-balance": [{"fraction": 0.0}, {"fraction": 1.0}],
            "ride-skyhook-onoff": [{"force_N": 0.0}, {"force_N": 2000.0}]}
    out = rr.tune_yardsticks({"vibration": {"preset": "helicopter"}}, grid=grid, flight_systems=2, progress=False)
    for name, res in out.items():
        assert res["ride_aw_mps2"] == min(a for _, a in res["scan"])
    assert out["ride-skyhook-onoff"]["best"] == {"force_N": 0.0}          # 2 kN locks the mount
    with pytest.raises(ValueError, match="unknown yardstick"):
        rr.tune_yardsticks(grid={"ride-flea": []})


@pytest.mark.slow          # ~8 s: two flights of two segments
def test_device_sweep_rows():
    rows = rr.device_sweep(c0s=(300.0,), yields=(0.0, 200.0), flight_systems=2, progress=False)
    assert [(r["c0_Ns_per_m"], r["offstate_yield_N"]) for r in rows] == [(300.0, 0.0), (300.0, 200.0)]
    assert rows[1]["passive_aw_mps2"] > 3 * rows[0]["passive_aw_mps2"]        # 200 N holds the mount
    assert "| 300 | 200 |" in rr.format_device_sweep(rows)


def test_crash_switched_sky_is_the_switched_controller_with_the_tuned_skyhook():
    from crashseat_env.baselines.ride import TUNED_RIDE_GAINS

    p = rr.resolve("ride-crash-switched-sky+pretrained")
    assert p.name == "ride-crash-switched-sky+pretrained" and p.crash_policy.name == "pretrained"
    assert p.ride.gain_Ns_per_m == TUNED_RIDE_GAINS["ride-skyhook"]["gain_Ns_per_m"]
    assert rr.resolve("ride-crash-switched").ride.gain_Ns_per_m == 0.0        # unchanged


def test_crash_switched_co_flies_the_clipped_optimal_law_until_it_detects_a_crash():
    from crashseat_env.baselines.ride import RideClippedOptimal, RideCrashSwitched

    p = rr.resolve("ride-crash-switched-co+vlea")
    assert isinstance(p.ride, RideClippedOptimal) and p.crash_policy.name == "vlea"
    params = make_params(occupant=["50M"] * 3, pulse="paper")
    view = ScenarioView(params, np.zeros(3), 1e-3)
    p.reset(view)
    alone = RideClippedOptimal()
    alone.reset(view)
    rng = np.random.default_rng(3)
    for _ in range(5):                                     # flight: the ride law's commands, step for step
        obs = _obs(rng, 3, floor_acceleration=0.0, stroke=0.001)
        np.testing.assert_array_equal(p.act(obs, view), alone.act(obs, view))
    with pytest.raises(ValueError, match="ride part"):
        RideCrashSwitched(tuned("vlea"), ride_policy=tuned("vlea"))


def test_clipping_delivers_the_desired_force_where_the_device_can():
    from crashseat_env.baselines.ride import clip_to_semiactive
    from crashseat_env.physics.params import MR_MAX_FORCE_N

    c0 = 300.0
    r = np.array([0.01, 0.01, 0.01, -0.01, -0.01, 0.0, 1.0])       # stroke rate, positive down
    desired = np.array([50.0, 2.0, -50.0, -50.0, 50.0, 80.0, 1e6])  # upward on the seat
    u = clip_to_semiactive(desired, r, c0)
    delivered = np.sign(r) * u + c0 * r                             # the device's force, yield plus viscous
    # realisable (the stroke rate's sign, above the viscous force): delivered exactly; else the viscous force only
    np.testing.assert_allclose(delivered[[0, 3]], desired[[0, 3]])
    np.testing.assert_array_equal(u[[1, 2, 4, 5]], 0.0)            # below viscous, wrong sign twice, rate 0
    assert u[6] == MR_MAX_FORCE_N
    assert np.all((u >= 0.0) & (u <= MR_MAX_FORCE_N))


def test_clipped_optimal_terms_and_bad_gains():
    from crashseat_env.baselines.ride import RideClippedOptimal, clipped_optimal_desired

    d = np.full(2, -12.8)
    o = {"seat_velocity": d + [-0.1, 0.1], "descent_velocity": d, "floor_velocity": d,
         "stroke_rate": np.array([0.02, -0.02]), "stroke": np.array([0.001, -0.001]),
         "seat_acceleration": np.array([2.0, -2.0])}
    z = {"sky_Ns_per_m": 0.0, "relative_Ns_per_m": 0.0, "mass_kg": 0.0, "stiffness_N_per_m": 0.0}
    v = o["seat_velocity"] - d
    # skyhook pushes against the seat's absolute motion, the relative term is a damper, the mass term opposes the
    # acceleration, a positive stiffness pushes the seat back up to its ride position
    np.testing.assert_allclose(clipped_optimal_desired(o, v, **{**z, "sky_Ns_per_m": 1000.0}), [100.0, -100.0])
    np.testing.assert_allclose(clipped_optimal_desired(o, v, **{**z, "relative_Ns_per_m": 1000.0}), [20.0, -20.0])
    np.testing.assert_allclose(clipped_optimal_desired(o, v, **{**z, "mass_kg": 10.0}), [-20.0, 20.0])
    np.testing.assert_allclose(clipped_optimal_desired(o, v, **{**z, "stiffness_N_per_m": 1e4}), [10.0, -10.0])
    for bad in ({"sky_Ns_per_m": -1.0}, {"mass_kg": float("nan")}, {"highpass_hz": "x"}):
        with pytest.raises(ValueError, match=next(iter(bad))):
            RideClippedOptimal(**bad)
    RideClippedOptimal(stiffness_N_per_m=-4000.0)                   # a negative stiffness is allowed


def test_clipped_optimal_emulates_a_viscous_damper_and_high_passes_its_skyhook():
    from crashseat_env.baselines.ride import RideClippedOptimal

    params = make_params(occupant=["50M"] * 2, pulse="paper")
    view = ScenarioView(params, np.zeros(2), 1e-3)
    names = [n for n, _ in RIDE_OBS]
    obs = np.zeros((2, len(RIDE_OBS)))
    obs[:, names.index("stroke_rate")] = np.array([0.02, -0.02]) / dict(RIDE_OBS)["stroke_rate"]
    # the relative term alone: the device (300 N s/m viscous) becomes a 1000 N s/m damper
    p = RideClippedOptimal(sky_Ns_per_m=0.0, relative_Ns_per_m=1000.0, mass_kg=0.0, stiffness_N_per_m=0.0)
    p.reset(view)
    np.testing.assert_allclose(p.act(obs, view), [14.0, 14.0], rtol=1e-6)   # (1000 - 300) x 0.02 m/s
    # a constant seat velocity (a drift of the integrated accelerometer) fades from the skyhook term
    obs[:, names.index("seat_velocity")] = np.array([-0.1, 0.1]) / dict(RIDE_OBS)["seat_velocity"]
    p = RideClippedOptimal(sky_Ns_per_m=1000.0, relative_Ns_per_m=0.0, mass_kg=0.0, stiffness_N_per_m=0.0,
                           highpass_hz=1.0, offstate_Ns_per_m=0.0)
    p.reset(view)
    first = p.act(obs, view)
    np.testing.assert_array_equal(first, 0.0)            # the filter starts from the first observation: no step
    obs[:, names.index("seat_velocity")] = np.array([-0.2, 0.2]) / dict(RIDE_OBS)["seat_velocity"]
    step = p.act(obs, view)
    np.testing.assert_allclose(step, [100.0 / (1 + 2e-3 * np.pi)] * 2, rtol=1e-5)    # the change passes
    for _ in range(3000):                                  # 3 s at 1 Hz: e^-18.8 of it is left
        late = p.act(obs, view)
    assert np.all(late < 1e-3 * step)
    unfiltered = RideClippedOptimal(sky_Ns_per_m=1000.0, relative_Ns_per_m=0.0, mass_kg=0.0,
                                    stiffness_N_per_m=0.0, highpass_hz=0.0, offstate_Ns_per_m=0.0)
    np.testing.assert_allclose(unfiltered.act(obs, view), [200.0, 200.0], rtol=1e-6)


@pytest.mark.slow          # ~10 s: three parameter sets on two flights
def test_tune_clipped_optimal_quick_mode():
    stages = (("mass_kg", (0.0, 20.0)),)
    start = {"sky_Ns_per_m": 250.0, "relative_Ns_per_m": 750.0, "mass_kg": 20.0, "stiffness_N_per_m": 0.0,
             "highpass_hz": 0.3}
    out = rr.tune_clipped_optimal({"vibration": {"preset": "helicopter"}}, flight_systems=2, stages=stages,
                                  refine_rounds=0, start=start, progress=False)
    assert len(out["scan"]) == 2                                  # the start is one of the stage's sets: flown once
    assert out["ride_aw_mps2"] == min(a for _, a in out["scan"])
    assert out["best"] in [p for p, _ in out["scan"]]
    with pytest.raises(ValueError, match="unknown clipped-optimal parameter 'gain'"):
        rr.tune_clipped_optimal(stages=(("gain", (1.0,)),), progress=False)
    with pytest.raises(ValueError, match="refine_rounds"):
        rr.tune_clipped_optimal(refine_rounds=-1, progress=False)


def _seat_hf_rms(policy, seconds=2.5, skip_s=1.0):
    """RMS (m/s^2) above 100 Hz of the seat's acceleration on three helicopter flights (5F, 50M, 95M)."""
    from crashseat_env.envs.ride_env import CrashSeatRideVectorEnv

    env = CrashSeatRideVectorEnv(3, occupant=["5F", "50M", "95M"], pulse="paper", action_space="newtons",
                                 segment_s=seconds + 0.1, crash_probability=0.0, vibration={"preset": "helicopter"})
    obs, _ = env.reset(seed=1)
    policy.reset(ScenarioView(env.model.params, np.zeros(3), env.dt))
    acc = []
    for _ in range(int(round(seconds / env.dt))):
        obs, *_ = env.step(policy.act(obs, None)[:, None])
        acc.append(decode_ride(obs)["seat_acceleration"])
    a = np.array(acc)[int(round(skip_s / env.dt)):]
    spec = np.fft.rfft(a - a.mean(0), axis=0)
    f = np.fft.rfftfreq(a.shape[0], env.dt)
    return np.sqrt(2.0 * np.sum(np.abs(spec[f > 100.0]) ** 2, axis=0)) / a.shape[0]


@pytest.mark.slow          # ~10 s: four policies on three 2.5 s flights
def test_clipped_optimal_acceleration_feedback_does_not_limit_cycle():
    """The mass term's low pass: without it a virtual mass above the seat's own (20 kg) chatters at the control
    rate, where W_k (and so a_w) does not look."""
    from crashseat_env.baselines.ride import RideClippedOptimal, RidePassive

    gains = {"sky_Ns_per_m": 450.0, "relative_Ns_per_m": 800.0, "mass_kg": 28.0, "stiffness_N_per_m": 3500.0}
    passive = _seat_hf_rms(RidePassive())
    filtered = _seat_hf_rms(RideClippedOptimal(**gains))
    unfiltered = _seat_hf_rms(RideClippedOptimal(**gains, accel_lowpass_hz=0.0))
    tuned_law = _seat_hf_rms(RideClippedOptimal())
    assert np.all(unfiltered > 20.0 * passive)
    assert np.all(filtered < 0.2 * unfiltered)
    assert np.all(tuned_law < 0.2 * unfiltered)


def test_model_tables_replace_only_their_marked_sections(tmp_path):
    doc = tmp_path / "MODEL.md"
    doc.write_text("# Model\n\nprose before\n\n<!-- begin:ride-device-presets -->\nold table\n"
                   "<!-- end:ride-device-presets -->\n\nprose after\n")
    rr.write_model_tables(doc, {"ride-device-presets": rr.format_device_presets()})
    text = doc.read_text()
    assert "old table" not in text and "prose before" in text and "prose after" in text
    assert "| `mr-yield` | 300 | 15 |" in text                       # from ride.DEVICE_PRESETS
    with pytest.raises(ValueError, match="no marked section ride-yardsticks"):
        rr.write_model_tables(doc, {"ride-yardsticks": "x"})
    assert doc.read_text() == text                                   # refused before anything was written


def _yardstick_row(name, aw, crash=1.0, hits=0, alarms=0):
    return {"controller": name, "ride_aw_mps2": aw, "ride_vdv": aw, "ride_seat_pct": 100 * aw, "flight_s": 300.0,
            "false_alarms": alarms, "crash_lumbar_iarv_mean": crash, "crash_lumbar_iarv_worst": 2 * crash,
            "crash_end_stop_hits": hits}


def test_yardstick_table_reads_both_references():
    data = {"controllers": [_yardstick_row("ride-passive", 0.4), _yardstick_row("law", 0.304),
                            _yardstick_row(rr.BEST_PASSIVE, 0.32)],
            "best_passive": {"c_Ns_per_m": 977.0}, "flight_systems": 48,
            "crash_only": {"pretrained": {"crash_lumbar_iarv_mean": 1.0, "crash_lumbar_iarv_worst": 2.0,
                                          "crash_end_stop_hits": 5}}}
    text = rr.format_yardsticks({"ideal": data})
    assert "| `law` | 0.3040 | +24.0 % | +5.0 % |" in text
    assert "off-state 0.4000, best passive 0.3200 m/s² (c = 977 N s/m without yield)" in text


def test_yardstick_table_states_the_switched_and_learned_controllers_crash_figures_and_targets():
    """The skyhook-switched and the learned controller get a_w rows, a crash row (mean and worst peak / IARV,
    end-stop hits, false alarms) beside the crash-only controllers', and their targets against the best one."""
    sky, learned = rr.MODEL_SWITCHED_SKY, rr.LEARNED_RIDE_POLICY
    assert sky in rr.model_yardsticks() and learned in rr.model_yardsticks()
    data = {"controllers": [_yardstick_row("ride-passive", 0.4, crash=2.5, hits=24),
                            _yardstick_row(sky, 0.304, crash=1.12, hits=1),
                            _yardstick_row(learned, 0.464, crash=1.05, hits=2, alarms=29),
                            _yardstick_row(rr.BEST_PASSIVE, 0.32, crash=2.5, hits=24)],
            "best_passive": {"c_Ns_per_m": 977.0}, "flight_systems": 48,
            "crash_only": {"soft-landing-feedback": {"crash_lumbar_iarv_mean": 1.2, "crash_lumbar_iarv_worst": 2.0,
                                                     "crash_end_stop_hits": 5},
                           "pretrained": {"crash_lumbar_iarv_mean": 1.1, "crash_lumbar_iarv_worst": 1.9,
                                          "crash_end_stop_hits": 4}}}
    text = rr.format_yardsticks({"ideal": data})
    assert f"| `{sky}` | 0.3040 | +24.0 % | +5.0 % |" in text
    assert f"| `{learned}` | 0.4640 | -16.0 % | -45.0 % |" in text
    assert f"| `{sky}` | 1.120 (2.240) | 1 | 0 |" in text
    assert f"| `{learned}` | 1.050 (2.100) | 2 | 29 |" in text
    assert "| `pretrained` (crash task, impact at t = 0) | 1.100 (1.900) | 4 | n/a |" in text
    assert (f"| `{sky}` | crash mean peak / IARV within 3 % of the best crash-only controller (`pretrained`) | "
            "1.120 vs 1.100 (1.018x) | yes |") in text
    assert f"| `{learned}` | no false alarm in 300 flight seconds without a crash | 29 | **no** |" in text
    assert (f"| `{learned}` | a_w at least 15 % below the device's off-state (`ride-passive`) | "
            "0.4640 vs 0.4000 m/s^2 (-16.0 %) | **no** |") in text
    assert "| `ride-passive` | 2.500" not in text                 # the references have no crash row


@pytest.mark.slow          # 1-8 min: every table on 2 flights (torch policies are slow on a loaded machine)
def test_model_tables_command_quick(tmp_path, capsys):
    doc = tmp_path / "MODEL.md"
    doc.write_text("".join(f"<!-- begin:{n} -->\n<!-- end:{n} -->\n" for n in rr.MODEL_SECTIONS))
    assert rr.main(["--model-tables", "--quick", "--docs", str(tmp_path)]) == 0
    text = doc.read_text()
    for name in rr.MODEL_SECTIONS:
        assert f"<!-- begin:{name} -->\n|" in text
    assert "`ride-clipped-optimal`" in text and "quick: 2 flights" in text
    yardsticks = text.split("<!-- begin:ride-yardsticks -->")[1].split("<!-- end:ride-yardsticks -->")[0]
    for spec in (rr.MODEL_SWITCHED_SKY, rr.LEARNED_RIDE_POLICY):     # an a_w row, a crash row, its targets
        assert yardsticks.count(f"| `{spec}` |") >= 3 + 4


def test_clipped_optimal_commands_stay_in_the_devices_range():
    from crashseat_env.baselines.ride import RideClippedOptimal
    from crashseat_env.physics.params import MR_MAX_FORCE_N

    rng = np.random.default_rng(7)
    params = make_params(occupant=["50M"] * 64, pulse="paper")
    view = ScenarioView(params, np.zeros(64), 1e-3)
    p = RideClippedOptimal()
    p.reset(view)
    for _ in range(20):                                  # random observations, large ones included
        obs = rng.uniform(-10, 10, (64, len(RIDE_OBS))) * (10.0 ** rng.uniform(-4, 0, (64, 1)))
        obs[:8, 1] = 0.0                                 # stroke rate 0: no yield force (it would lock the mount)
        u = p.act(obs, view)
        assert u.shape == (64,) and np.all(np.isfinite(u))
        assert np.all((u >= 0.0) & (u <= MR_MAX_FORCE_N))
        np.testing.assert_array_equal(u[:8], 0.0)


def test_the_known_onset_diagnostic_switches_at_each_onset_and_only_through_the_ride_runner():
    p = rr.resolve("ride-known-onset-co+vlea")
    assert p.uses_onset and p.crash_policy.name == "vlea"
    view = ScenarioView(make_params(occupant=["50M"] * 2, pulse="paper"), np.zeros(2), 1e-3)
    p.reset(view)
    with pytest.raises(ValueError, match="onset_s"):                  # a privileged diagnostic, not a controller
        p.act(_obs(np.random.default_rng(0), 2), view)
    crash = rr.run_ride(p, SCENARIOS, crash_probability=1.0, segment_s=1.2, seed=3,
                        env_kwargs={"ride_settle_s": 0.2})
    np.testing.assert_allclose(crash["detected_s"], crash["onset_s"], atol=1e-12)    # told, not detected
    assert not crash["false_alarm"].any() and np.all(1e3 * crash["response_s"] < 2.0)
    detector = rr.run_ride(rr.resolve("ride-crash-switched-co+vlea"), SCENARIOS, crash_probability=1.0,
                           segment_s=1.2, seed=3, env_kwargs={"ride_settle_s": 0.2})
    np.testing.assert_array_equal(detector["onset_s"], crash["onset_s"])           # the same crashes
    assert np.all(detector["detected_s"] > crash["detected_s"])                       # the detector comes later


def test_ride_model_params_put_the_crash_on_the_ride_seat():
    from crashseat_env.physics.params import SUGGESTED_SUSPENSION_STIFFNESS_N_PER_M
    from crashseat_env.tasks.ride_task import RideConfig

    p = rr.ride_model_params(SCENARIOS[:2], {"device": "mr-yield"})
    assert np.all(p.suspension_stiffness_N_per_m == SUGGESTED_SUSPENSION_STIFFNESS_N_PER_M)
    assert np.all(p.seat_mass_kg == RideConfig().seat_mass_kg) and np.all(p.mr_offstate_yield_N > 0)
    assert list(p.occupant_label) == ["5F", "5F"] and list(p.absorber_name) == ["mrea", "mrea"]


def test_the_crash_gap_note_splits_the_switched_controllers_loss():
    def row(name, crash):
        return {"controller": name, "crash_lumbar_iarv_mean": crash}

    data = {"controllers": [row(rr.DETECTION_PAIR[0], 1.14), row(rr.DETECTION_PAIR[1], 1.12)],
            "crash_only": {"pretrained": {"crash_lumbar_iarv_mean": 1.07}, "oracle": {"crash_lumbar_iarv_mean": 1.05}},
            "suspension_oracle": {"crash_lumbar_iarv_mean": 1.06}}
    text = "".join(rr.crash_gap_note(data))
    assert "(1.140) loses to" in text and "1.065x" in text            # 1.14 / 1.07
    assert "detection costs 1.018x" in text and "the rest, 1.047x" in text and "(1.010x, higher)" in text
    lower = "".join(rr.crash_gap_note({**data, "suspension_oracle": {"crash_lumbar_iarv_mean": 1.02}}))
    assert "(0.971x, lower: the spring's force" in lower
    assert rr.crash_gap_note({**data, "suspension_oracle": None}) == []


def test_the_seat_spring_is_the_ride_tasks_and_the_models_own():
    from crashseat_env.baselines.ride import DEFAULT_SEAT_SPRING
    from crashseat_env.physics import dynamics as dyn
    from crashseat_env.tasks.ride_task import RideConfig

    cfg = RideConfig()
    assert (DEFAULT_SEAT_SPRING.stiffness_N_per_m, DEFAULT_SEAT_SPRING.travel_m, DEFAULT_SEAT_SPRING.preload_fraction,
            DEFAULT_SEAT_SPRING.seat_mass_kg) == (cfg.suspension_stiffness_N_per_m, cfg.suspension_travel_m,
                                                   cfg.suspension_preload_fraction, cfg.seat_mass_kg)
    model = dyn.build_model(rr.ride_model_params(SCENARIOS))
    stroke = np.array([-0.01, 0.0, 0.02, 0.2])                    # above the ride position, in and beyond the travel
    o = {"stroke": stroke, "seat_pan_weight": model.static_load_N[:, 3]}       # the sensed weight at 1 g
    np.testing.assert_allclose(DEFAULT_SEAT_SPRING.force_N(o), dyn.suspension_force_N(model, stroke), rtol=1e-12)


def test_a_switched_controller_commands_its_crash_part_less_the_spring():
    from crashseat_env.baselines.ride import DEFAULT_SEAT_SPRING, RideCrashSwitched
    from crashseat_env.evaluation.policy import CallablePolicy

    params = make_params(occupant=["50M"] * 3, pulse="paper")
    view = ScenarioView(params, np.zeros(3), 1e-3)
    crash_part = CallablePolicy(lambda o: np.full(o.shape[0], 6000.0), name="6 kN")
    compensated, plain = RideCrashSwitched(crash_part), RideCrashSwitched(crash_part, spring=None)
    obs = _obs(np.random.default_rng(2), 3, floor_acceleration=80.0, stroke=[0.0, 0.03, 0.3], seat_pan_weight=700.0)
    for p in (compensated, plain):
        p.reset(view)
        p.act(obs, view)                                          # the detector's first sample above 4 g
    f_plain, f_comp = plain.act(obs, view), compensated.act(obs, view)
    np.testing.assert_array_equal(f_plain, 6000.0)
    np.testing.assert_allclose(f_comp, 6000.0 - DEFAULT_SEAT_SPRING.force_N(decode_ride(obs)), rtol=1e-12)
    with pytest.raises(ValueError, match="spring must be a SeatSpring"):
        RideCrashSwitched(crash_part, spring=16e3)


def test_only_the_stroke_detected_switch_keeps_its_crash_parts_command():
    assert get_ride_policy("ride-switched").spring is None
    for name in ("ride-crash-switched", "ride-crash-switched-co", "ride-crash-switched-sky", "ride-known-onset-co"):
        assert get_ride_policy(name).spring is not None, name


def test_a_section_on_another_device_says_which_and_that_nothing_was_retuned():
    assert rr._device_note({"env_kwargs": {"vibration": {"preset": "helicopter"}}}) == ""
    note = rr._device_note({"env_kwargs": rr.YIELD_ENV})
    assert "`mr-yield`" in note and "not retuned" in note
