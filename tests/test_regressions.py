"""Deterministic regression tests for falsifying examples that hypothesis found in test_properties.py.

Each test replays one example exactly (hypothesis draws at random, so CI would otherwise catch these only
by chance) and checks what the property test checks, plus the mechanism behind the fix.
"""
import numpy as np
import pytest

from crashseat_env.physics import dynamics as dyn
from crashseat_env.physics.params import make_params
from crashseat_env.physics.pulses import half_sine, trapezoid, triangle
from crashseat_env.reports.validate import energy_balance


def _run(p, actions, n_steps=250):
    model = dyn.build_model(p)
    state = dyn.initial_state(model)
    outs = []
    for k in range(n_steps):
        state, out = dyn.step(model, state, np.array([actions[k % len(actions)]]))
        outs.append(out)
    return model, outs


def _fine_step_forces(p, actions, k):
    """The Coulomb force of every sub-step of step ``k`` (0-based), which must be re-run in sub-steps."""
    model = dyn.build_model(p)
    state = dyn.initial_state(model)
    for j in range(k):
        state, _ = dyn.step(model, state, np.array([actions[j % len(actions)]]))
    forces = []
    advance = dyn._exact_step

    def spy(*args):
        xn, f = advance(*args)
        forces.append(float(f[0]))
        return xn, f

    dyn._exact_step = spy
    try:
        state, out = dyn.step(model, state, np.array([actions[k % len(actions)]]))
    finally:
        dyn._exact_step = advance
    return out, forces


# test_state_stays_finite_and_physical: MREA with a 15.6 ms lag and the decoupled leg.  The seat rebounds
# off the end-stop; at step 196 (k = 195) it leaves the stop, so the step is re-run in sub-steps, and the
# stroke rate reverses within it (-0.22 m/s -> +0.017 m/s).  The step used to report the sub-steps' mean
# Coulomb force (-1293 N, mostly from the upward part) beside the end-of-step rate.
LAG_REBOUND = dict(occupant=85.0, equipment_kg=0.0, seat_mass_kg=38.0, pulse=triangle(peak_g=7.0, dv_mps=5.5),
                   absorber="mrea", leg="decoupled", mr_lag_s=0.015625)
LAG_REBOUND_ACTIONS = [0.0, 0.0, 0.0, 14678.0, 0.0, 43.0, 20.0]

# the same defect without any lag (found by a random search over the property test's scenario space; the
# earlier example stopped reversing within a sub-stepped step once the device limit held its 72 kN command
# to 15 kN delivered)
NO_LAG_REVERSAL = dict(occupant=109.58692200885149, equipment_kg=31.334929167056778, seat_mass_kg=47.38676375529316,
                       pulse=trapezoid(peak_g=19.25738108574889, dv_mps=17.782344283484647), absorber="mrea",
                       leg="coupled", mr_lag_s=0.0)
NO_LAG_REVERSAL_ACTIONS = [0.0, -62056.74793262275, 10368.47289255177, 31378.064109329105, 0.0, 51146.00379076428,
                           9402.033005500216]


def test_lag_rebound_example_is_the_one_hypothesis_found():
    p = make_params(**LAG_REBOUND)
    np.testing.assert_allclose(p.pulse_table[0, :3], [0.0, 68.64655, 0.0], rtol=1e-6)
    assert p.pulse_table_dt_s[0] == pytest.approx(0.08012055959112295, rel=1e-12)


@pytest.mark.parametrize("scen, actions", [(LAG_REBOUND, LAG_REBOUND_ACTIONS),
                                           (NO_LAG_REVERSAL, NO_LAG_REVERSAL_ACTIONS)], ids=["lag", "no-lag"])
def test_absorber_force_opposes_stroke_rate_on_end_stop_reversal(scen, actions):
    model, outs = _run(make_params(**scen), actions)
    ea = np.array([o.ea_force_N[0] for o in outs])
    rate = np.array([o.stroke_rate_mps[0] for o in outs])
    assert np.all(ea * rate >= -1e-6)
    mean = np.array([o.ea_coulomb_mean_N[0] for o in outs])
    coulomb = ea - model.mr_viscous[0] * rate
    # the step mean differs from the force at the end of the step only in steps re-run in sub-steps ...
    differs = np.abs(mean - coulomb) > 1e-9 * (1.0 + np.abs(coulomb))
    assert differs.any()
    engaged = np.array([o.end_stop_engaged_s[0] for o in outs])
    sub = model.dt / dyn.FINE_SUBSTEPS
    np.testing.assert_allclose(engaged, np.round(engaged / sub) * sub, atol=1e-15)
    stroke = np.concatenate([[0.0], [o.stroke_m[0] for o in outs]])
    near_stop = np.minimum(np.abs(stroke[:-1] - model.params.stroke_limit_m[0]),
                           np.abs(stroke[1:] - model.params.stroke_limit_m[0])) < 5e-3
    assert np.all(near_stop[differs])
    # ... and that mean may oppose the end-of-step rate (a reversal within the step), the force at the end may not
    assert np.any(mean * rate < -1e-6)


def test_lag_rebound_step_reports_the_last_sub_step_force():
    p = make_params(**LAG_REBOUND)
    out, forces = _fine_step_forces(p, LAG_REBOUND_ACTIONS, 195)
    rate = out.stroke_rate_mps[0]
    assert rate > 0.01                              # slipping down again at the end of the step
    # the free sub-steps (one call each; a call on the engaged propagator comes first only while on the stop)
    assert len(forces) >= dyn.FINE_SUBSTEPS
    coulomb = out.ea_force_N[0] - dyn.build_model(p).mr_viscous[0] * rate
    assert coulomb == pytest.approx(forces[-1], rel=1e-12)
    assert coulomb > 2000.0                         # the lagged yield force, against the downward stroke
    assert out.ea_coulomb_mean_N[0] == pytest.approx(np.mean(forces[-dyn.FINE_SUBSTEPS:]), rel=1e-12)
    assert out.ea_coulomb_mean_N[0] < -1000.0      # the mean over the step: mostly the upward part


# test_energy_balance_closes: the sliding leg, MREA at a constant 134 N.  The seat enters the end-stop at
# 5.2 m/s in the last sub-step of a step (t = 118.95 ms), so the integrator engages the stop only from the next
# step; the energy tally's trapezoid rule booked half a step of the stop damper's full power c_es v^2 = 137 kW
# (3.44 J) that was never dissipated.
SLIDING_ENTRY = dict(occupant=40.0, equipment_kg=2.0, seat_mass_kg=35.0,
                     pulse=half_sine(peak_g=9.0, dv_mps=6.0), absorber="mrea", leg="sliding",
                     mr_lag_s=0.0)


def test_sliding_entry_example_is_the_one_hypothesis_found():
    p = make_params(**SLIDING_ENTRY)
    assert p.pulse_table_dt_s[0] == pytest.approx(0.00041712668794763856, rel=1e-12)
    assert p.pulse_table[0].max() == pytest.approx(88.25985, rel=1e-6)


def test_energy_balance_closes_across_end_stop_entry():
    p = make_params(**SLIDING_ENTRY)
    e = energy_balance(p, force_N=134.0, dt=5e-5, horizon_s=0.12)
    absorbed = e["ea_energy_J"][0]
    assert absorbed > 50.0
    assert abs(e["closure_J"][0]) < 0.01 * absorbed + 2.0      # the property test's criterion
    assert abs(e["closure_J"][0]) < 0.25                        # it was -3.48 J


@pytest.mark.parametrize("leg", ["decoupled", "sliding"])
@pytest.mark.parametrize("dt", [1e-4, 5e-5])
def test_energy_balance_entry_is_not_first_order_in_the_tally(leg, dt):
    # the same scenario with both legs that reach the stop: the old tally's error jumped with dt
    # (decoupled +5.3 J at 1e-4 s, +2.7 J at 5e-5 s; sliding -0.04 J, -3.5 J)
    p = make_params(**{**SLIDING_ENTRY, "leg": leg})
    e = energy_balance(p, force_N=134.0, dt=dt, horizon_s=0.12)
    assert abs(e["closure_J"][0]) < 0.25


def test_end_stop_engaged_time_and_mean_force_outside_sub_steps():
    p = make_params(occupant=["95M", "50M"], pulse="severe")       # the 95M hits and rests on the stop
    model = dyn.build_model(p)
    state = dyn.initial_state(model)
    seen_rest = seen_free = False
    for _ in range(200):
        before = -state.x[:, dyn.SEAT] > p.stroke_limit_m
        state, out = dyn.step(model, state)
        after = out.stroke_m > p.stroke_limit_m
        rest, free = before & after, ~before & ~after
        np.testing.assert_array_equal(out.end_stop_engaged_s[rest], model.dt)
        np.testing.assert_array_equal(out.end_stop_engaged_s[free], 0.0)
        coulomb = out.ea_force_N - model.mr_viscous * out.stroke_rate_mps
        np.testing.assert_allclose(out.ea_coulomb_mean_N[rest | free], coulomb[rest | free], rtol=0, atol=1e-9)
        seen_rest |= rest.any()
        seen_free |= free.any()
    assert seen_rest and seen_free
