"""The flight suspension: off by default and then bitwise the crash-only model; with the spring on, its
free and forced responses match the linear model's, a crash matches Radau, and bad values are refused."""
import dataclasses

import numpy as np
import pytest

from crashseat_env.physics import dynamics as dyn
from crashseat_env.physics.rows import update_systems
from crashseat_env.physics import params as P
from crashseat_env.physics import pulses, ride
from crashseat_env.physics import reference as ref
from crashseat_env.physics import rollout as ro

K = P.SUGGESTED_SUSPENSION_STIFFNESS_N_PER_M


def _run(params, cmd, steps, model=None):
    """Every output of every step, stacked (steps, fields, N), and the model."""
    model = dyn.build_model(params) if model is None else model
    state = dyn.initial_state(model)
    outs = [dyn.initial_outputs(model, state)]
    for _ in range(steps):
        state, out = dyn.step(model, state, cmd)
        outs.append(out)
    return np.array([[np.asarray(getattr(o, f.name), dtype=float) for f in dataclasses.fields(o)] for o in outs])


def test_off_by_default_and_bitwise_the_crash_only_model():
    p = P.make_params(occupant=["5F", "95M"], pulse=["paper", "severe"], absorber="mrea")
    assert np.all(p.suspension_stiffness_N_per_m == 0.0)
    model = dyn.build_model(p)
    assert model.any_suspension is False and model.prop_ride_u is None
    # the other suspension fields do nothing while the stiffness is 0
    q = P.make_params(occupant=["5F", "95M"], pulse=["paper", "severe"], absorber="mrea",
                      suspension_travel_m=0.1, suspension_preload_fraction=0.3)
    a, b = _run(p, 4000.0, 300), _run(q, 4000.0, 300)
    assert a.tobytes() == b.tobytes()
    assert np.max(a[:, [f.name for f in dataclasses.fields(dyn.StepOutputs)].index("end_stop_N")]) > 0  # hits stop


def test_systems_without_a_spring_are_bitwise_unchanged_in_a_suspended_batch():
    occ, pulse = ["5F", "50M", "95M"], ["sled", "paper", "severe"]
    mixed = P.make_params(occupant=occ, pulse=pulse, absorber="mrea", suspension_stiffness_N_per_m=[0.0, K, 0.0])
    assert dyn.build_model(mixed).any_suspension
    both = _run(mixed, 5000.0, 300)
    for i in (0, 2):
        alone = _run(P.make_params(occupant=occ[i], pulse=pulse[i], absorber="mrea"), 5000.0, 300)
        assert both[:, :, i].tobytes() == alone[:, :, 0].tobytes()


def test_a_reset_copying_a_suspended_row_matches_a_fresh_model():
    off = P.make_params(occupant=["50M", "95M"], absorber="mrea")
    on = P.make_params(occupant="5F", absorber="mrea", pulse="sled", suspension_stiffness_N_per_m=K)
    model = dyn.build_model(off)
    update_systems(model, [1], on)
    assert model.any_suspension
    fresh = P.concat_params([off.select([0]), on])
    assert _run(None, 3000.0, 250, model=model).tobytes() == _run(fresh, 3000.0, 250).tobytes()


@pytest.mark.parametrize("leg, tol", [("decoupled", 1e-4), ("coupled", 3e-2)])
def test_free_response_matches_the_linear_models_eigenvalues(leg, tol):
    # a small floor bump, then the seat-occupant system rings on the spring (MR at 0 N, its viscous term kept).
    # The linear model takes the leg linearised at 1 g; the coupled leg's hip and knee laws change slope there
    # (flexion against extension), so its small free response lies within a few per cent of that model's
    bump = pulses.half_sine(peak_g=0.05, duration_s=0.02, name="bump")
    p = P.make_params(occupant="50M", pulse=bump, absorber="mrea", suspension_stiffness_N_per_m=K, leg=leg)
    r = ro.rollout(p, force_N=0.0, horizon_s=3.0, record=True)
    s, t = r.history["stroke_m"][:, 0], r.history["t_s"][:, 0]
    assert np.max(np.abs(s)) < p.suspension_travel_m[0]                 # within the ride travel throughout
    late = t > 0.1
    x, tt = s[late], t[late]
    k = np.nonzero(np.diff(np.sign(x)) != 0)[0]
    crossings = tt[k] - x[k] * (tt[k + 1] - tt[k]) / (x[k + 1] - x[k])   # linear interpolation
    f_measured = 0.5 / np.mean(np.diff(crossings[:8]))
    modes = ride.suspension_modes(p)
    assert f_measured == pytest.approx(modes["f_d_hz"][0], rel=tol)
    # the single-degree estimate sqrt(k / m) over the stroking mass (seat and body above the foot) is within 10 %:
    # the body's compliance lowers the mode (decoupled leg: -6 %), the leg's path to the floor raises it (+3 %)
    m = dyn.build_model(p).absorber_static_N[0] / pulses.G
    assert modes["f_n_hz"][0] == pytest.approx(np.sqrt(K / m) / (2 * np.pi), rel=0.1)


@pytest.mark.parametrize("f_hz, leg, tol, duration_s", [
    pytest.param(3.0, "decoupled", 2e-3, 6.0, marks=pytest.mark.slow), (8.0, "decoupled", 2e-3, 3.0),
    pytest.param(17.2, "decoupled", 5e-3, 3.0, marks=pytest.mark.slow),
    pytest.param(17.2, "coupled", 3e-2, 3.0, marks=pytest.mark.slow)])
def test_forced_transmissibility_matches_the_frequency_response(f_hz, leg, tol, duration_s):
    # the start's transient (the 2 Hz mode, zeta 0.12) has decayed when the last second is fitted
    amp = 0.1 * pulses.G
    cycles = int(f_hz * duration_s) + 0.5            # ends half a cycle on, so the velocity change is positive
    t = np.arange(0.0, cycles / f_hz, 1e-4)
    sine = pulses.from_samples(t, amp * np.sin(2 * np.pi * f_hz * t), name="sine", dt_s=1e-4)
    p = P.make_params(occupant="50M", pulse=sine, absorber="mrea", suspension_stiffness_N_per_m=K, leg=leg)
    r = ro.rollout(p, force_N=0.0, horizon_s=float(t[-1]) - 0.01, record=True)
    tt = r.history["t_s"][:, 0]
    fit = tt > tt[-1] - 1.0
    basis = np.stack([np.sin(2 * np.pi * f_hz * tt[fit]), np.cos(2 * np.pi * f_hz * tt[fit])], axis=1)
    amp_of = lambda y: np.hypot(*np.linalg.lstsq(basis, y[fit], rcond=None)[0])
    measured = amp_of(r.history["seat_acc_mps2"][:, 0]) / amp_of(r.history["floor_acc_mps2"][:, 0])
    assert measured == pytest.approx(ride.suspension_transmissibility(p, [f_hz])[0, 0], rel=tol)


@pytest.mark.parametrize("occ, pulse, absorber, cmd, hits_stop", [
    ("50M", "paper", "passive", 0.0, False),
    ("50M", "paper", "mrea", 8000.0, True),
])
@pytest.mark.slow
def test_radau_reference_agreement_with_the_spring_on(occ, pulse, absorber, cmd, hits_stop):
    p = P.make_params(occupant=occ, pulse=pulse, absorber=absorber, suspension_stiffness_N_per_m=K)
    r = ro.rollout(p, force_N=cmd, horizon_s=0.25)
    sol = ref.solve_reference(r.model, 0, force_cmd_N=cmd, t_end=0.25)
    assert (sol.stroke_max_m > P.STROKE_LIMIT_M) is hits_stop
    assert sol.stroke_max_m > p.suspension_travel_m[0]                 # through the ride travel into the stroke
    assert r.summary.peak_lumbar_N[0] == pytest.approx(sol.peak_lumbar_N, rel=5e-3)
    assert abs(r.summary.stroke_max_m[0] - sol.stroke_max_m) < 1e-3
    # the spring changes the crash: the same case without it differs by far more than the tolerance
    r0 = ro.rollout(P.make_params(occupant=occ, pulse=pulse, absorber=absorber), force_N=cmd, horizon_s=0.25)
    assert abs(r0.summary.peak_lumbar_N[0] / sol.peak_lumbar_N - 1) > 0.03


@pytest.mark.parametrize("kw, name", [
    ({"suspension_stiffness_N_per_m": -1.0}, "suspension_stiffness_N_per_m"),
    ({"suspension_stiffness_N_per_m": float("nan")}, "suspension_stiffness_N_per_m"),
    ({"suspension_stiffness_N_per_m": 5e6}, "suspension_stiffness_N_per_m"),
    ({"suspension_travel_m": 0.0}, "suspension_travel_m"),
    ({"suspension_travel_m": -0.01}, "suspension_travel_m"),
    ({"suspension_stiffness_N_per_m": K, "suspension_travel_m": 0.381}, "suspension_travel_m"),
    ({"suspension_preload_fraction": 1.5}, "suspension_preload_fraction"),
    ({"suspension_preload_fraction": -0.1}, "suspension_preload_fraction"),
])
def test_bad_suspension_values_are_refused_by_name(kw, name):
    with pytest.raises(ValueError, match=name):
        P.make_params(**kw)


def test_sensitivity_table_comes_from_the_model():
    rows = ride.suspension_sensitivity((0.0, K, 4 * K))
    zero, soft, stiff = rows
    assert zero["lumbar_change_pct"] == 0.0 and zero["seat_pct_tones"] == 100.0
    assert 1.5 < soft["f_n_hz"] < 3.0 < stiff["f_n_hz"] < 5.0
    assert soft["seat_pct_tones"] < stiff["seat_pct_tones"] < 50.0          # isolation at the rotor tones
    assert 0.0 < soft["lumbar_change_pct"] < stiff["lumbar_change_pct"]   # the spring's held force adds to the crash
    assert soft["static_deflection_mm"] == pytest.approx(4 * stiff["static_deflection_mm"])
    table = ride.format_sensitivity(rows)
    assert table.count("\n") == 4 and "| 16 |" in table
