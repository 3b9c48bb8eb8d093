"""Property-based tests (hypothesis) over the scenario space and arbitrary action sequences."""
import numpy as np
import pytest
from hypothesis import HealthCheck, given, settings
from hypothesis import strategies as st

from crashseat_env.physics import dynamics as dyn
from crashseat_env.physics.params import make_params
from crashseat_env.physics.pulses import half_sine, trapezoid, triangle
from crashseat_env.reports.validate import energy_balance

SETTINGS = settings(max_examples=25, deadline=None, suppress_health_check=[HealthCheck.too_slow])


@st.composite
def scenarios(draw):
    # the survivable-crash envelope: up to 80 g and 60 ft/s (18.3 m/s)
    shape = draw(st.sampled_from(["triangle", "half_sine", "trapezoid"]))
    peak = draw(st.floats(5.0, 80.0))
    dv = draw(st.floats(1.0, 18.3))
    maker = {"triangle": triangle, "half_sine": half_sine, "trapezoid": trapezoid}[shape]
    return dict(
        occupant=draw(st.floats(40.0, 130.0)),
        equipment_kg=draw(st.floats(0.0, 40.0)),
        seat_mass_kg=draw(st.floats(5.0, 60.0)),
        pulse=maker(peak_g=peak, dv_mps=dv),
        absorber=draw(st.sampled_from(["passive", "mrea"])),
        leg=draw(st.sampled_from(["coupled", "sliding", "decoupled", "coupled-table2-damping"])),
        mr_lag_s=draw(st.floats(0.0, 0.05)),
    )


@pytest.mark.slow          # inner-loop budget: CI runs it; a lighter sibling stays in the inner loop
@SETTINGS
@given(scen=scenarios(), actions=st.lists(st.floats(-1e5, 1e5, allow_nan=False), min_size=1, max_size=40),
       bang_bang=st.booleans())
def test_state_stays_finite_and_physical(scen, actions, bang_bang):
    p = make_params(**scen)
    model = dyn.build_model(p)
    state = dyn.initial_state(model)
    total_mass = p.occupant_mass_kg[0] + p.equipment_kg[0] + p.seat_mass_kg[0]
    # a generous physical ceiling: every body's weight times a 2000 g deceleration
    lumbar_cap = total_mass * 9.81 * 2000.0
    for k in range(250):
        cmd = actions[k % len(actions)]
        if bang_bang:
            cmd = 15000.0 if k % 2 else 0.0
        state, out = dyn.step(model, state, np.array([cmd]))
        assert np.isfinite(state.x).all()
        assert abs(out.lumbar_N[0]) < lumbar_cap
        # the seat cannot go far past the stop, nor far above its start
        assert -0.2 < out.stroke_m[0] < p.stroke_limit_m[0] + 0.15
        # the absorber never pushes the stroke along
        assert out.ea_force_N[0] * out.stroke_rate_mps[0] >= -1e-6
        # an MREA delivers at most its limit, yield plus viscous, whatever it is commanded
        if scen["absorber"] == "mrea":
            assert abs(out.ea_force_N[0]) <= p.mr_max_force_N[0] * (1 + 1e-12)


@settings(max_examples=5, deadline=None, suppress_health_check=[HealthCheck.too_slow])
@given(scen=scenarios(), force=st.floats(0.0, 15000.0))
@pytest.mark.slow
def test_energy_balance_closes(scen, force):
    p = make_params(**{**scen, "mr_lag_s": 0.0})
    # a fine step: the bookkeeping's trapezoid rule is first order across end-stop contact switches
    e = energy_balance(p, force_N=force, dt=5e-5, horizon_s=0.12)
    absorbed = e["ea_energy_J"][0]
    if absorbed > 50.0:
        assert abs(e["closure_J"][0]) < 0.01 * absorbed + 2.0
