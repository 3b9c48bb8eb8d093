"""The physics corrections of CrashSeat-v1: the MREA's delivered force limit, the absorber's energy book, the two DRIs,
the thigh split, equipment placement, the FAA lumbar limit, the leg's over-centre flag and the sub-step peaks."""
import numpy as np
import pytest

from crashseat_env.physics import dynamics as dyn
from crashseat_env.physics import params as P
from crashseat_env.physics.injury import summary_records
from crashseat_env.physics.pulses import G, triangle
from crashseat_env.physics.reference import solve_reference
from crashseat_env.physics.rollout import rollout

SHIPPED = ("paper", "sled", "severe", "far27")


def _grid(absorber="mrea"):
    occ = [o for o in P.PRESET_NAMES for _ in SHIPPED for _ in (0.0, 20.0)]
    pul = [pu for _ in P.PRESET_NAMES for pu in SHIPPED for _ in (0.0, 20.0)]
    eqp = [e for _ in P.PRESET_NAMES for _ in SHIPPED for e in (0.0, 20.0)]
    return P.make_params(occupant=occ, pulse=pul, equipment_kg=eqp, absorber=absorber)


@pytest.mark.parametrize("cmd", [15000.0, 40000.0])
def test_delivered_mrea_force_never_exceeds_the_limit_on_the_fastest_strokes(cmd):
    p = _grid()
    r = rollout(p, force_N=cmd, record=True)
    ea = r.history["ea_force_N"]
    assert np.abs(ea).max() <= P.MR_MAX_FORCE_N * (1 + 1e-12)
    # the limit is what binds: while stroking fast, a full command delivers the cap, less at most what the
    # viscous term loses as the stroke rate falls within the step (the limit holds at both ends of a step)
    rate = r.history["stroke_rate_mps"]
    fast = rate[1:] > 1.0
    assert fast.any()
    slack = P.MR_VISCOUS_NS_PER_M * np.abs(np.diff(rate, axis=0))
    assert np.all(ea[1:][fast] >= P.MR_MAX_FORCE_N - slack[fast] - 1e-6)
    assert ea[1:][fast].max() == pytest.approx(P.MR_MAX_FORCE_N, rel=1e-12)
    assert r.summary.ea_force_max_N.max() <= P.MR_MAX_FORCE_N * (1 + 1e-12)


def test_delivered_mrea_force_limit_under_random_commands_and_lag():
    rng = np.random.default_rng(3)
    p = P.make_params(occupant=[o for o in P.PRESET_NAMES for _ in SHIPPED],
                      pulse=[pu for _ in P.PRESET_NAMES for pu in SHIPPED], absorber="mrea",
                      mr_lag_s=[0.0, 0.01] * 6)
    model = dyn.build_model(p)
    state = dyn.initial_state(model)
    worst = 0.0
    for _ in range(250):
        state, out = dyn.step(model, state, rng.uniform(-5e3, 4e4, p.n))
        worst = max(worst, float(np.abs(out.ea_force_N).max()))
    assert worst <= P.MR_MAX_FORCE_N * (1 + 1e-12)
    assert worst > 0.99 * P.MR_MAX_FORCE_N           # the random commands did reach the limit


def test_viscous_term_alone_over_the_limit_delivers_the_cap():
    # a device whose viscous coefficient alone exceeds the cap at crash stroke rates
    p = P.make_params(occupant="95M", pulse="severe", absorber="mrea", mr_viscous=5000.0)
    r = rollout(p, force_N=0.0, record=True)
    rate, ea = r.history["stroke_rate_mps"][:, 0], r.history["ea_force_N"][:, 0]
    over = 5000.0 * rate[1:] > P.MR_MAX_FORCE_N * 1.01
    assert over.any()
    slack = 5000.0 * np.abs(np.diff(rate))
    assert np.all(ea[1:][over] <= P.MR_MAX_FORCE_N * (1 + 1e-12))
    assert np.all(ea[1:][over] >= P.MR_MAX_FORCE_N - slack[over] - 1e-6)
    assert np.all(ea * rate >= -1e-6)


def test_passive_absorber_is_not_held_to_the_mr_limit():
    p = P.make_params(occupant="95M", pulse="severe", flea_load_N=20000.0)
    r = rollout(p, record=True)
    assert r.history["ea_force_N"].max() == pytest.approx(20000.0)


@pytest.mark.slow
def test_radau_reference_agrees_at_the_device_limit():
    p = P.make_params(occupant="95M", pulse="severe", absorber="mrea")
    r = rollout(p, force_N=15000.0)
    ref = solve_reference(r.model, 0, force_cmd_N=15000.0)
    assert r.summary.peak_lumbar_N[0] == pytest.approx(ref.peak_lumbar_N, rel=5e-3)
    assert abs(r.summary.stroke_max_m[0] - ref.stroke_max_m) < 1e-3


@pytest.mark.slow
@pytest.mark.parametrize("absorber, cmd", [("mrea", 0.0), ("mrea", 15000.0), ("passive", 0.0)])
def test_energy_absorbed_is_the_integral_of_the_delivered_force(absorber, cmd):
    # a 40 kg occupant with 50 kg of equipment on `severe`: at 0 N the viscous term does all the work
    p = P.make_params(occupant=40.0, equipment_kg=50.0, pulse="severe", absorber=absorber)
    r = rollout(p, force_N=cmd, dt=1e-5, record=True)
    f, s = r.history["ea_force_N"][:, 0], r.history["stroke_m"][:, 0]
    work = float(np.sum(0.5 * (f[1:] + f[:-1]) * np.diff(s)))
    summary = r.summary
    assert summary.energy_absorbed_J[0] == pytest.approx(work, rel=2e-3)
    assert summary.energy_absorbed_J[0] == pytest.approx(summary.energy_yield_J[0] + summary.energy_viscous_J[0])
    if absorber == "mrea":
        assert summary.energy_viscous_J[0] > 100.0
    else:
        assert summary.energy_viscous_J[0] == 0.0
    if cmd == 0.0 and absorber == "mrea":
        assert summary.energy_yield_J[0] == pytest.approx(0.0, abs=1e-6 * work)


def test_pelvis_dri_quasi_static_and_differs_from_the_seat_dri():
    slow = triangle(peak_g=5.0, duration_s=1.0, name="slow")
    r = rollout(P.make_params(pulse=slow, flea_load_N=1e7), horizon_s=1.2)
    assert r.summary.dri_pelvis[0] == pytest.approx(5.0, rel=0.05)
    r = rollout(P.make_params(occupant=list(P.PRESET_NAMES)))
    assert np.all(r.summary.dri_pelvis > 5) and np.all(np.abs(r.summary.dri_pelvis - r.summary.dri_seat) > 0.1)
    rec = summary_records(r.summary, r.model.params)[0]
    assert {"dri_seat", "dri_pelvis"} <= set(rec) and "dri" not in rec


def test_thigh_split_moves_mass_and_changes_the_lumbar_peak():
    p = P.make_params(occupant=list(P.PRESET_NAMES) * 2, thigh_pelvis_fraction=[1.0] * 3 + [0.5] * 3)
    m = dyn.masses(p)
    np.testing.assert_allclose(m[:3].sum(1), m[3:].sum(1))
    np.testing.assert_allclose(m[3:, dyn.PELVIS] - m[:3, dyn.PELVIS], -0.5 * p.m_thigh[:3])
    peak = rollout(p).summary.peak_lumbar_N
    change = peak[3:] / peak[:3] - 1
    assert np.all(np.abs(change) > 0.05)            # +9 / +10 / -13 % (5F / 50M / 95M), not "no effect"
    with pytest.raises(ValueError, match="thigh_pelvis_fraction"):
        P.make_params(thigh_pelvis_fraction=1.5)


def test_thigh_split_keeps_the_static_equilibrium():
    from crashseat_env.physics.pulses import from_samples
    still = from_samples([0.0, 0.1], [0.0, 0.0], name="still")
    r = rollout(P.make_params(occupant=list(P.PRESET_NAMES), pulse=still, thigh_pelvis_fraction=0.5),
                horizon_s=0.1, record=True)
    assert np.abs(r.history["seat_acc_mps2"]).max() < 1e-9
    assert np.abs(r.history["stroke_m"]).max() < 1e-12


def test_equipment_on_the_seat_against_the_thorax_section_10():
    p = P.make_params(occupant="50M", pulse="sled", equipment_kg=20.0, equipment_thorax_fraction=[0.0, 1.0])
    s = rollout(p).summary
    assert s.peak_lumbar_N[0] < 0.9 * s.peak_lumbar_N[1]     # 8278 N on the seat, 10205 N on the thorax
    assert s.end_stop_hit.all()                               # both bottom out, as section 10 says


def test_faa_lumbar_limit_only_for_50M():
    p = P.make_params(occupant=list(P.PRESET_NAMES))
    recs = summary_records(rollout(p).summary, p)
    assert recs[1]["faa_lumbar_limit_N"] == pytest.approx(1500 * 4.4482216152605)
    assert recs[1]["lumbar_faa_ratio"] == pytest.approx(recs[1]["peak_lumbar_N"] / recs[1]["faa_lumbar_limit_N"])
    assert recs[0]["faa_lumbar_limit_N"] is None and recs[2]["faa_lumbar_limit_N"] is None


def test_leg_over_centre_flag():
    p = P.make_params(occupant=["5F", "5F"], pulse=["severe", "far27"])
    r = rollout(p, record=True)
    h0 = r.model.leg_geometry.height0_m
    assert r.summary.stroke_max_m[0] > h0[0] and r.summary.leg_over_centre[0]
    assert r.summary.stroke_max_m[1] < h0[1] and not r.summary.leg_over_centre[1]


def test_peaks_include_the_end_stop_sub_steps():
    # seat acceleration peaks taken over the re-run sub-steps are at least the control-step samples
    p = P.make_params(occupant=list(P.PRESET_NAMES), pulse="severe", equipment_kg=20.0)
    r = rollout(p, record=True)
    sampled = np.abs(r.history["seat_acc_mps2"]).max(0)
    assert np.all(r.summary.seat_acc_peak_mps2 >= sampled)
    assert r.summary.end_stop_hit.all()
    recs = summary_records(r.summary, p, dt=r.model.dt)
    assert all(rec["peak_sample_dt_s"] == r.model.dt for rec in recs)
    assert recs[0]["seat_acc_peak_g"] == pytest.approx(r.summary.seat_acc_peak_mps2[0] / G)
