"""Injury summary and batch rollouts: record fields, end-stop flags, DRI, histories."""
from __future__ import annotations

import math

import numpy as np
import pytest

from crashseat_env.physics import dynamics as dyn
from crashseat_env.physics import injury
from crashseat_env.physics import params as P
from crashseat_env.physics import rollout as ro
from crashseat_env.physics.pulses import G

FIELDS = ("peak_lumbar_N", "iarv_N", "stroke_max_m", "end_stop_hit", "dri_seat", "dri_pelvis", "peak_lumbar_lbf",
          "lumbar_iarv_ratio", "energy_absorbed_J", "end_stop_impact_mps", "seat_acc_peak_g", "head_acc_peak_g")


@pytest.fixture(scope="module")
def cases():
    p = P.make_params(occupant=["95M", "5F", "50M", 63.3], pulse=["severe", "far27", "paper", "sled"],
                      absorber="passive")
    return p, ro.rollout(p, record=True)


def test_summary_record_fields(cases):
    p, r = cases
    recs = injury.summary_records(r.summary, p)
    assert len(recs) == p.n
    for rec in recs:
        for f in FIELDS:
            assert f in rec, f
        assert isinstance(rec["end_stop_hit"], bool)
        for f in FIELDS:
            if f != "end_stop_hit":
                assert isinstance(rec[f], float) and math.isfinite(rec[f]), f
    assert [rec["occupant"] for rec in recs] == ["95M", "5F", "50M", "63.3kg"]
    assert [rec["iarv_N"] for rec in recs] == pytest.approx([7815.0, 4150.0, 6205.0, float(P.iarv_for_mass(63.3))])
    for rec in recs:
        assert rec["lumbar_iarv_ratio"] == pytest.approx(rec["peak_lumbar_N"] / rec["iarv_N"], rel=1e-12)
        assert rec["peak_lumbar_lbf"] == pytest.approx(rec["peak_lumbar_N"] / 4.4482216152605, rel=1e-12)


def test_end_stop_flags(cases):
    p, r = cases
    recs = injury.summary_records(r.summary, p)
    severe_95m, far27_5f = recs[0], recs[1]
    assert severe_95m["end_stop_hit"] is True
    assert severe_95m["stroke_max_m"] > P.STROKE_LIMIT_M
    assert severe_95m["end_stop_impact_mps"] > 1.0
    assert severe_95m["end_stop_force_max_N"] > 0.0
    assert far27_5f["end_stop_hit"] is False
    assert far27_5f["stroke_max_m"] < P.STROKE_LIMIT_M
    assert far27_5f["end_stop_impact_mps"] == 0.0 and far27_5f["end_stop_force_max_N"] == 0.0


def test_summary_matches_recorded_history(cases):
    p, r = cases
    h = r.history
    np.testing.assert_allclose(r.summary.stroke_max_m, h["stroke_m"].max(axis=0), rtol=1e-15)
    # the peak uses the within-step maxima, so it is at least the end-of-step maximum
    assert np.all(r.summary.peak_lumbar_N >= h["lumbar_N"].max(axis=0) - 1e-9)
    np.testing.assert_allclose(r.summary.seat_acc_peak_mps2, np.abs(h["seat_acc_mps2"]).max(axis=0), rtol=1e-15)
    np.testing.assert_allclose(r.summary.head_acc_peak_mps2, np.abs(h["head_acc_mps2"]).max(axis=0), rtol=1e-15)
    assert h["t_s"].shape == (250, p.n)
    np.testing.assert_allclose(h["t_s"][:, 0], np.arange(1, 251) * 1e-3, rtol=1e-12)
    # no end-stop contact: the peak is the end-of-step maximum
    nostop = ~r.summary.end_stop_hit
    assert nostop.any()
    np.testing.assert_allclose(r.summary.peak_lumbar_N[nostop], h["lumbar_N"].max(axis=0)[nostop], rtol=1e-15)


def test_dri_positive_finite_and_defined(cases):
    p, r = cases
    dri = r.summary.dri_seat
    assert np.all(np.isfinite(dri)) and np.all(dri > 0)
    np.testing.assert_allclose(dri, dyn.DRI_OMEGA ** 2 * r.summary.dri_deflection_max_m / G, rtol=1e-15)
    # plausible range for these pulses (spinal DRI of seat accelerations of a few tens of g)
    assert np.all((dri > 5.0) & (dri < 60.0))


def test_dri_of_a_rigid_seat_follows_the_pulse():
    """With the seat locked (FLEA far above any load) the DRI oscillator is driven by the floor's
    triangle; a slow pulse gives close to the quasi-static value peak * g / g."""
    from crashseat_env.physics import pulses as pu
    slow = pu.triangle(peak_g=5.0, duration_s=1.0, name="slow")
    p = P.make_params(pulse=slow, flea_load_N=1e7)
    r = ro.rollout(p, horizon_s=1.2)
    assert r.summary.stroke_max_m[0] < 1e-6
    assert r.summary.dri_seat[0] == pytest.approx(5.0, rel=0.05)


def test_energy_absorbed_in_summary(cases):
    p, r = cases
    np.testing.assert_allclose(r.summary.energy_absorbed_J,
                               r.final_state.ea_yield_energy_J + r.final_state.ea_viscous_energy_J, rtol=1e-15)
    assert np.all(r.summary.energy_absorbed_J > 0)


def test_reset_summary_clears_masked_systems(cases):
    p, r = cases
    mask = np.array([True, False, True, False])
    s = injury.reset_summary(r.summary, mask)
    assert np.all(np.isneginf(s.peak_lumbar_N[mask]))
    np.testing.assert_array_equal(s.stroke_max_m[mask], 0.0)
    np.testing.assert_array_equal(s.end_stop_hit[mask], False)
    np.testing.assert_array_equal(s.peak_lumbar_N[~mask], r.summary.peak_lumbar_N[~mask])


def test_rollout_controller_is_called_and_its_command_used():
    p = P.make_params(occupant=["50M", "50M"], absorber="mrea")
    calls = []

    def controller(out, state):
        calls.append(float(out.t_s[0]))
        return np.array([8000.0, 2000.0])

    r = ro.rollout(p, force_N=np.array([8000.0, 0.0]), controller=controller, horizon_s=0.05, record=True)
    assert len(calls) == 50
    np.testing.assert_allclose(calls, np.arange(1, 51) * 1e-3, rtol=1e-12)
    const = ro.rollout(p, force_N=np.array([8000.0, 2000.0]), horizon_s=0.05, record=True)
    # system 0 gets 8000 N throughout in both runs; system 1 gets 0 N (the seat slips) in its first step only
    np.testing.assert_allclose(r.history["lumbar_N"][:, 0], const.history["lumbar_N"][:, 0], rtol=1e-12)
    assert not np.allclose(r.history["stroke_m"][:, 1], const.history["stroke_m"][:, 1], rtol=0, atol=1e-12)


@pytest.mark.parametrize("horizon", [0.0, -0.1, float("nan"), 11.0, "long"])
def test_rollout_rejects_bad_horizon(horizon):
    with pytest.raises(ValueError, match="horizon_s"):
        ro.rollout(P.make_params(), horizon_s=horizon)


def test_rollout_rejects_non_finite_constant_command():
    with pytest.raises(ValueError, match="finite"):
        ro.rollout(P.make_params(absorber="mrea"), force_N=float("nan"), horizon_s=0.01)
