"""The vectorised seat-occupant model: equilibrium, batch independence, Radau agreement,
non-finite handling and the energy absorbers."""
from __future__ import annotations

import dataclasses

import numpy as np
import pytest

from crashseat_env.physics import dynamics as dyn
from crashseat_env.physics.rows import update_systems
from crashseat_env.physics import injury
from crashseat_env.physics import params as P
from crashseat_env.physics import pulses as pu
from crashseat_env.physics import reference as ref
from crashseat_env.physics import rollout as ro
from crashseat_env.physics.pulses import G


def stack(outs, name):
    return np.array([getattr(o, name) for o in outs])


def zero_pulse():
    return pu.from_samples([0.0, 0.1], [0.0, 0.0])


def late_pulse():
    """Zero for the first 0.5 s (a pulse that has not started yet)."""
    return pu.from_samples([0.5, 0.501, 0.502], [0.0, 1.0, 0.0])


# ------------------------------------------------------ static equilibrium ---

def assert_at_rest(model, outs, states, equipment_on_thorax):
    p = model.params
    x = np.array([s.x for s in states])               # (T, N, 14)
    assert np.max(np.abs(x[:, :, :2 * dyn.NDOF])) < 1e-9, "positions / velocities moved"
    assert np.max(np.abs(stack(outs, "stroke_m"))) < 1e-9
    assert np.max(np.abs(stack(outs, "stroke_rate_mps"))) < 1e-9
    assert np.max(np.abs(stack(outs, "head_acc_mps2"))) < 1e-9
    assert np.max(np.abs(stack(outs, "seat_acc_mps2"))) < 1e-9
    assert np.max(np.abs(stack(outs, "dri_deflection_m"))) < 1e-9
    lumbar_expected = (p.m_head + p.m_thorax + equipment_on_thorax + p.m_abdomen) * G
    np.testing.assert_allclose(stack(outs, "lumbar_N"), np.broadcast_to(lumbar_expected, (len(outs), p.n)),
                               rtol=1e-12)
    np.testing.assert_allclose(stack(outs, "cervical_N"), np.broadcast_to(p.m_head * G, (len(outs), p.n)),
                               rtol=1e-12)
    # the absorber holds everything on the seat except the calves and feet
    held = (p.occupant_mass_kg - p.m_calf_foot + p.equipment_kg + p.seat_mass_kg) * G
    np.testing.assert_allclose(stack(outs, "ea_force_N"), np.broadcast_to(held, (len(outs), p.n)), rtol=1e-12)


@pytest.mark.parametrize("leg_name", P.LEG_NAMES)
@pytest.mark.parametrize("occ", P.PRESET_NAMES)
def test_static_equilibrium_zero_pulse(occ, leg_name, stepper):
    p = P.make_params(occupant=occ, pulse=zero_pulse(), leg=leg_name)
    model, outs, states = stepper(p, None, 100)
    assert_at_rest(model, outs, states, 0.0)


def test_static_equilibrium_with_equipment(stepper):
    # 12 kg of equipment: all on the thorax, then half on the thorax and half on the seat
    p = P.make_params(occupant=["50M", "95M"], pulse=zero_pulse(), equipment_kg=12.0,
                      equipment_thorax_fraction=[1.0, 0.5])
    model, outs, states = stepper(p, None, 100)
    assert_at_rest(model, outs, states, np.array([12.0, 6.0]))


def test_static_equilibrium_mrea_holding(stepper):
    # an MREA commanded above the static weight on the seat holds it
    p = P.make_params(occupant=["5F", "50M", "95M"], pulse=late_pulse(), absorber="mrea")
    model, outs, states = stepper(p, 5000.0, 100)
    assert_at_rest(model, outs, states, 0.0)


@pytest.mark.parametrize("leg_name", P.LEG_NAMES)
def test_static_equilibrium_before_pulse_starts(leg_name, stepper):
    p = P.make_params(occupant=list(P.PRESET_NAMES) + [63.3, 110.0], pulse=late_pulse(), leg=leg_name)
    model, outs, states = stepper(p, None, 100)
    assert_at_rest(model, outs, states, 0.0)


# ------------------------------------------------------- batch independence ---

def batch_spec():
    hs = pu.half_sine(peak_g=35.0, duration_s=0.06, name="hs35")
    rows = [
        # occupant, pulse, absorber, command, leg, equipment
        ("5F", "paper", "passive", 0.0, "coupled", 0.0),
        ("50M", "sled", "mrea", 3000.0, "small-angle", 5.0),
        ("95M", "severe", "mrea", 9000.0, "decoupled", 10.0),
        (63.3, "far27", "passive", 0.0, "coupled-table2-damping", 0.0),
        (110.0, hs, "mrea", 6000.0, "small-angle-table2-damping", 15.0),
        ("50M", "severe", "passive", 0.0, "coupled", 20.0),
        ("95M", "paper", "mrea", 12000.0, "coupled", 0.0),
        ("5F", "sled", "mrea", 20000.0, "decoupled", 3.0),
    ]
    extra = [n for n in P.LEG_NAMES if n not in {r[4] for r in rows}]
    for i, name in enumerate(extra):   # any further variants, on a mix of cases
        rows.append((("50M", "95M", "5F")[i % 3], ("paper", "sled", hs)[i % 3], ("passive", "mrea")[i % 2],
                     7000.0, name, 4.0 * i))
    return rows


def test_batch_matches_systems_run_alone():
    rows = batch_spec()
    occ, pul, ab, cmd, legs, eq = (list(c) for c in zip(*rows))
    batch = P.make_params(occupant=occ, pulse=pul, absorber=ab, leg=legs, equipment_kg=eq)
    rb = ro.rollout(batch, force_N=np.array(cmd), record=True)
    assert rb.summary.end_stop_hit.any() and not rb.summary.end_stop_hit.all()   # both branches exercised
    for i, row in enumerate(rows):
        alone = P.make_params(occupant=row[0], pulse=row[1], absorber=row[2], leg=row[4], equipment_kg=row[5])
        r1 = ro.rollout(alone, force_N=row[3], record=True)
        for name in ("lumbar_N", "stroke_m", "ea_force_N", "head_acc_mps2"):
            a, b = rb.history[name][:, i], r1.history[name][:, 0]
            scale = np.max(np.abs(b))
            assert scale > 0
            np.testing.assert_allclose(a, b, rtol=1e-12, atol=1e-12 * scale, err_msg=f"system {i} {row} {name}")
        assert rb.summary.peak_lumbar_N[i] == pytest.approx(r1.summary.peak_lumbar_N[0], rel=1e-12)


def test_step_on_selected_sub_batch_matches():
    rows = batch_spec()[:5]
    occ, pul, ab, cmd, legs, eq = (list(c) for c in zip(*rows))
    batch = P.make_params(occupant=occ, pulse=pul, absorber=ab, leg=legs, equipment_kg=eq)
    cmd = np.array(cmd)
    mb = dyn.build_model(batch)
    sub = [3, 1]
    ms = dyn.build_model(batch.select(sub))
    sb, ss = dyn.initial_state(mb), dyn.initial_state(ms)
    for _ in range(150):
        sb, ob = dyn.step(mb, sb, cmd)
        ss, os_ = dyn.step(ms, ss, cmd[sub])
        np.testing.assert_allclose(sb.x[sub], ss.x, rtol=1e-12, atol=1e-15)
        np.testing.assert_allclose(ob.lumbar_step_max_N[sub], os_.lumbar_step_max_N, rtol=1e-12)


# --------------------------------------------------------- Radau agreement ---

@pytest.mark.parametrize("occ, pulse, absorber, cmd, hits_stop", [
    ("50M", "paper", "passive", 0.0, False),
    ("5F", "sled", "mrea", 6000.0, True),
    ("95M", "far27", "passive", 0.0, False),
])
@pytest.mark.slow
def test_radau_reference_agreement(occ, pulse, absorber, cmd, hits_stop):
    p = P.make_params(occupant=occ, pulse=pulse, absorber=absorber)
    r = ro.rollout(p, force_N=cmd, horizon_s=0.25)
    rec = injury.summary_records(r.summary, p)[0]
    assert rec["end_stop_hit"] is hits_stop
    sol = ref.solve_reference(r.model, 0, force_cmd_N=cmd, t_end=0.25)
    if hits_stop:
        assert sol.stroke_max_m > P.STROKE_LIMIT_M
    assert rec["peak_lumbar_N"] == pytest.approx(sol.peak_lumbar_N, rel=5e-3)
    assert abs(rec["stroke_max_m"] - sol.stroke_max_m) < 1e-3
    assert sol.peak_lumbar_N > 4000.0 and sol.stroke_max_m > 0.1   # a real crash, not a trivial case


# ---------------------------------------------------------- non-finite state ---

def _mixed_model():
    p = P.make_params(occupant=["5F", "50M", "95M"], absorber=["passive", "mrea", "mrea"])
    model = dyn.build_model(p)
    state = dyn.initial_state(model)
    for _ in range(10):
        state, _ = dyn.step(model, state, 3000.0)
    return model, state


STATE_ARRAYS = [f.name for f in dataclasses.fields(dyn.SimState) if f.name not in ("x", "step_count")]


@pytest.mark.parametrize("col, value", [(dyn.PELVIS, np.nan), (dyn.NDOF + dyn.SEAT, np.nan),
                                        (dyn.HEAD, np.inf), (dyn.DRI_X, np.nan)])
def test_nan_in_x_raises_non_finite_with_system_index(col, value):
    model, state = _mixed_model()
    x = state.x.copy()
    x[2, col] = value
    with pytest.raises(dyn.NonFiniteStateError, match="system 2"):
        dyn.step(model, dataclasses.replace(state, x=x), 3000.0)
    x = state.x.copy()
    x[1, col] = value
    with pytest.raises(dyn.NonFiniteStateError, match="system 1"):
        dyn.step(model, dataclasses.replace(state, x=x), 3000.0)


@pytest.mark.parametrize("field", STATE_ARRAYS)
def test_nan_in_any_state_field_raises_non_finite(field):
    model, state = _mixed_model()
    v = np.array(getattr(state, field), dtype=float).copy()
    v[2] = np.nan
    with pytest.raises(dyn.NonFiniteStateError, match="system 2"):
        dyn.step(model, dataclasses.replace(state, **{field: v}), 3000.0)


def test_non_finite_error_is_a_floating_point_error():
    assert issubclass(dyn.NonFiniteStateError, FloatingPointError)


@pytest.mark.parametrize("cmd, match", [
    (np.nan, "finite"), (np.inf, "finite"), (-np.inf, "finite"),
    ([0.0, np.nan, 0.0], r"finite.*system 1"), ([0.0, 0.0, np.inf], r"finite.*system 2"),
])
def test_non_finite_command_raises(cmd, match):
    model, state = _mixed_model()
    with pytest.raises(ValueError, match=match):
        dyn.step(model, state, cmd)


@pytest.mark.parametrize("cmd", [[0.0, 0.0], [0.0, 0.0, 0.0, 0.0], []])
def test_wrong_length_command_raises(cmd):
    model, state = _mixed_model()
    with pytest.raises(ValueError, match="shape"):
        dyn.step(model, state, cmd)


def test_wrong_shape_command_of_right_size_raises():
    p = P.make_params(occupant=["5F", "50M", "95M", "50M"], absorber="mrea")
    model = dyn.build_model(p)
    state = dyn.initial_state(model)
    with pytest.raises(ValueError, match="shape"):
        dyn.step(model, state, np.full((2, 2), 3000.0))


def test_huge_finite_command_is_clipped_not_rejected():
    p = P.make_params(occupant=["50M", "50M", "50M"], absorber="mrea")
    model = dyn.build_model(p)
    _, out = dyn.step(model, dyn.initial_state(model), [1e308, 1e308, 0.0])
    np.testing.assert_array_equal(out.ea_command_N, [15000.0, 15000.0, 0.0])


# ------------------------------------------------------------- absorbers ---

@pytest.mark.parametrize("occ, pulse", [("50M", "paper"), ("5F", "paper"), ("95M", "far27"), ("5F", "sled")])
def test_passive_absorber_bounded_and_opposes_stroke(occ, pulse, stepper):
    p = P.make_params(occupant=occ, pulse=pulse)
    _, outs, _ = stepper(p, None, 250)
    ea = stack(outs, "ea_force_N")[:, 0]
    rate = stack(outs, "stroke_rate_mps")[:, 0]
    flea = p.flea_load_N[0]
    assert np.max(np.abs(ea)) <= flea * (1 + 1e-12)
    stroking = np.abs(rate) > 1e-6
    assert stroking.sum() > 10
    np.testing.assert_allclose(ea[rate > 1e-6], flea, rtol=1e-12)   # slipping down: exactly the FLEA load
    assert np.min(ea * rate) >= -1e-9


def test_passive_energy_absorbed_is_non_decreasing(stepper):
    p = P.make_params(occupant="50M", pulse="paper")
    _, outs, _ = stepper(p, None, 250)
    e = stack(outs, "ea_energy_J")[:, 0]
    s = stack(outs, "stroke_m")[:, 0]
    steps = np.diff(np.concatenate([[0.0], e]))
    k = int(np.argmin(steps))
    assert steps[k] >= -1e-9, (f"absorbed energy fell by {-steps[k]:.3e} J in step {k + 1} "
                               f"(t = {outs[k].t_s[0]:.3f} s, stroke {s[k]:.3e} m)")
    # stroke is monotone for a passive FLEA here, so the work is the FLEA load times the stroke
    assert e[-1] == pytest.approx(p.flea_load_N[0] * s.max(), rel=1e-3)
    assert e[-1] > 3000.0


def test_mrea_command_is_clipped():
    p = P.make_params(occupant=["50M"] * 5, absorber=["mrea"] * 4 + ["passive"])
    model = dyn.build_model(p)
    _, out = dyn.step(model, dyn.initial_state(model), [-500.0, 0.0, 7000.0, 20000.0, 20000.0])
    np.testing.assert_array_equal(out.ea_command_N[:4], [0.0, 0.0, 7000.0, 15000.0])
    assert out.ea_command_N[4] == pytest.approx(p.flea_load_N[4], rel=1e-15)   # passive reports its FLEA


def test_mrea_delivered_force_within_clipped_command(stepper):
    p = P.make_params(occupant=["95M", "50M"], pulse="severe", absorber="mrea")
    model, outs, _ = stepper(p, np.array([20000.0, -300.0]), 250)
    ea = stack(outs, "ea_force_N")
    rate = stack(outs, "stroke_rate_mps")
    coulomb = ea - model.mr_viscous * rate
    assert np.max(np.abs(coulomb[:, 0])) <= 15000.0 * (1 + 1e-12)
    assert np.max(np.abs(coulomb[:, 1])) <= 1e-9 * 15000.0       # negative command -> zero yield force
    np.testing.assert_array_equal(stack(outs, "ea_command_N"), np.broadcast_to([15000.0, 0.0], ea.shape))


def test_mr_lag_delays_the_yield_force(stepper):
    tau, cmd, h = 0.015, 6000.0, 1e-3
    p = P.make_params(occupant=["50M", "50M"], absorber="mrea", mr_lag_s=[0.0, tau])
    model, outs, states = stepper(p, cmd, 120)
    mr = np.array([s.mr_force_N for s in states])
    k = np.arange(1, 121)
    np.testing.assert_allclose(mr[:, 1], cmd * (1 - np.exp(-k * h / tau)), rtol=1e-12)
    np.testing.assert_allclose(mr[:, 0], cmd, rtol=1e-15)
    ea = stack(outs, "ea_force_N")
    rate = stack(outs, "stroke_rate_mps")
    coulomb = ea - model.mr_viscous * rate
    sliding = rate[:, 1] > 1e-6
    assert sliding[:30].all()   # the lagged device cannot hold the occupant at first
    # while sliding, the delivered yield force is the exact step average of cmd (1 - exp(-t / tau))
    avg = cmd * (1 - tau / h * (np.exp(-(k - 1) * h / tau) - np.exp(-k * h / tau)))
    np.testing.assert_allclose(coulomb[:30, 1], avg[:30], rtol=1e-9)
    assert coulomb[0, 1] == pytest.approx(195.6, abs=0.1)
    # the ideal device reaches the full command at step 11 (t = 11 ms), the lagged one only at ~3 tau
    assert coulomb[10, 0] == pytest.approx(cmd, rel=1e-12)
    assert coulomb[10, 1] < 0.6 * cmd
    assert np.argmax(coulomb[:, 1] > 0.95 * cmd) > 40


def test_update_systems_with_systems_resting_on_the_stop_matches_a_fresh_model():
    """The step keeps per-system batch-last propagators, swapped while a system rests on the end-stop;
    after update_systems (some updated rows resting on the stop) stepping equals a freshly built model."""
    occ, pul = ["95M", "50M", "5F", "95M", "95M", "50M"], ["severe", "severe", "paper", "sled", "paper", "far27"]
    model = dyn.build_model(P.make_params(occupant=occ, pulse=pul, absorber="passive"))
    state = dyn.initial_state(model)
    for _ in range(150):
        state, _ = dyn.step(model, state)
    resting = -state.x[:, dyn.SEAT] > model.params.stroke_limit_m
    assert resting.any() and not resting.all()
    rows = np.array([int(np.argmax(resting)), 2])
    new_occ = ["50M", "95M"]
    update_systems(model, rows, P.make_params(occupant=new_occ, pulse=[pul[i] for i in rows], absorber="passive"))
    occ2 = list(occ)
    for i, o in zip(rows, new_occ):
        occ2[i] = o
    fresh = dyn.build_model(P.make_params(occupant=occ2, pulse=pul, absorber="passive"))
    sa, sb = state, state
    for _ in range(60):
        sa, oa = dyn.step(model, sa)
        sb, ob = dyn.step(fresh, sb)
        np.testing.assert_array_equal(sa.x, sb.x)
        np.testing.assert_array_equal(oa.lumbar_step_max_N, ob.lumbar_step_max_N)
