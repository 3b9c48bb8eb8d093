"""Model parameters: Table 1 presets, continuous occupants, IARV, FLEA sizing and input validation."""
from __future__ import annotations

import math

import numpy as np
import pytest
from hypothesis import given, settings
from hypothesis import strategies as st

from crashseat_env.physics import dynamics as dyn
from crashseat_env.physics import params as P
from crashseat_env.physics.pulses import G

SEGMENTS = ("m_head", "m_thorax", "m_abdomen", "m_pelvis", "m_thigh", "m_calf_foot")


def segment_sum(p):
    return sum(getattr(p, s) for s in SEGMENTS)


# ---------------------------------------------------------------- presets ---

@pytest.mark.parametrize("occ, total, seg", [
    ("5F", 48.22, (4.30, 17.50, 1.61, 6.98, 11.83, 6.00)),
    ("50M", 76.56, (5.10, 28.79, 2.37, 11.41, 17.23, 11.66)),
    ("95M", 102.46, (5.68, 37.90, 2.95, 16.04, 21.65, 18.24)),
])
def test_preset_masses_are_table1(occ, total, seg):
    p = P.make_params(occupant=occ)
    assert p.occupant_label == (occ,)
    assert p.occupant_mass_kg[0] == pytest.approx(total, abs=1e-9)
    assert segment_sum(p)[0] == pytest.approx(total, abs=1e-9)
    np.testing.assert_allclose([getattr(p, s)[0] for s in SEGMENTS], seg, rtol=0, atol=1e-12)
    assert P.PRESET_MASS_KG[occ] == pytest.approx(total, abs=1e-9)


@settings(max_examples=60, deadline=None)
@given(mass=st.floats(40.0, 130.0))
def test_continuous_occupant_segments_sum_to_mass(mass):
    label, total, seg = P.segment_masses(mass)
    assert total == mass
    assert seg.shape == (6,) and np.all(seg > 0)
    assert float(seg.sum()) == pytest.approx(mass, rel=1e-12)


def test_continuous_occupants_in_a_batch():
    masses = [40.0, 63.3, 90.0, 110.0, 130.0]
    p = P.make_params(occupant=masses)
    np.testing.assert_allclose(p.occupant_mass_kg, masses, rtol=1e-15)
    np.testing.assert_allclose(segment_sum(p), masses, rtol=1e-12)
    assert p.occupant_label == ("40kg", "63.3kg", "90kg", "110kg", "130kg")


@pytest.mark.parametrize("occ", P.PRESET_NAMES)
def test_continuous_occupant_at_preset_mass_matches_preset(occ):
    preset = P.make_params(occupant=occ)
    cont = P.make_params(occupant=P.PRESET_MASS_KG[occ])
    for s in SEGMENTS:
        np.testing.assert_allclose(getattr(cont, s), getattr(preset, s), rtol=1e-12)


def test_iarv_at_presets_and_between():
    np.testing.assert_allclose(P.iarv_for_mass([48.22, 76.56, 102.46]), [4150.0, 6205.0, 7815.0], rtol=1e-12)
    mid_lo = 0.5 * (48.22 + 76.56)
    mid_hi = 0.5 * (76.56 + 102.46)
    np.testing.assert_allclose(P.iarv_for_mass([mid_lo, mid_hi]), [0.5 * (4150 + 6205), 0.5 * (6205 + 7815)],
                               rtol=1e-12)
    # 63.3 kg: linear between 5F and 50M
    w = (63.3 - 48.22) / (76.56 - 48.22)
    assert float(P.iarv_for_mass(63.3)) == pytest.approx(4150 + w * (6205 - 4150), rel=1e-12)
    # below 5F proportional to mass; above 95M held
    assert float(P.iarv_for_mass(40.0)) == pytest.approx(4150.0 * 40.0 / 48.22, rel=1e-12)
    assert float(P.iarv_for_mass(130.0)) == pytest.approx(7815.0, rel=1e-12)


def test_iarv_field_in_params():
    p = P.make_params(occupant=["5F", "50M", "95M", 63.3, 120.0])
    w = (63.3 - 48.22) / (76.56 - 48.22)
    np.testing.assert_allclose(p.iarv_N, [4150.0, 6205.0, 7815.0, 4150 + w * 2055, 7815.0], rtol=1e-12)


@settings(max_examples=40, deadline=None)
@given(a=st.floats(40.0, 130.0), b=st.floats(40.0, 130.0))
def test_iarv_is_monotone_in_mass(a, b):
    lo, hi = sorted((a, b))
    assert float(P.iarv_for_mass(lo)) <= float(P.iarv_for_mass(hi))


# ------------------------------------------------------------------- FLEA ---

def test_flea_load_sized_for_50m_for_every_occupant():
    expected = 14.5 * G * (20.0 + 0.8 * 76.56)
    assert expected == pytest.approx(11553.175, abs=1e-3)
    p = P.make_params(occupant=["5F", "50M", "95M", 63.3, 110.0], equipment_kg=[0, 0, 0, 0, 15])
    np.testing.assert_allclose(p.flea_load_N, expected, rtol=1e-12)
    assert P.flea_load_for() == pytest.approx(expected, rel=1e-12)


def test_flea_load_follows_seat_mass_and_explicit_value():
    p = P.make_params(seat_mass_kg=[20.0, 25.0])
    np.testing.assert_allclose(p.flea_load_N, 14.5 * G * (np.array([20.0, 25.0]) + 0.8 * 76.56), rtol=1e-12)
    q = P.make_params(flea_load_N=9000.0)
    assert q.flea_load_N[0] == 9000.0
    r = P.make_params(flea_sizing_occupant="95M")
    assert r.flea_load_N[0] == pytest.approx(14.5 * G * (20.0 + 0.8 * 102.46), rel=1e-12)


# ------------------------------------------------------- name validation ---

def test_unknown_occupant_lists_presets():
    with pytest.raises(ValueError, match="'6F'") as e:
        P.make_params(occupant="6F")
    for name in P.PRESET_NAMES:
        assert name in str(e.value)


def test_unknown_absorber_lists_valid():
    with pytest.raises(ValueError, match="'hydraulic'") as e:
        P.make_params(absorber="hydraulic")
    for name in P.ABSORBER_NAMES:
        assert name in str(e.value)


def test_unknown_leg_lists_valid():
    with pytest.raises(ValueError, match="'stiff'") as e:
        P.make_params(leg="stiff")
    for name in P.LEG_NAMES:
        assert name in str(e.value)


@pytest.mark.parametrize("mass", [39.0, 131.0, float("nan"), float("inf"), -50.0, "39"])
def test_occupant_mass_out_of_range(mass):
    with pytest.raises(ValueError, match="occupant"):
        P.make_params(occupant=mass)


def test_occupant_of_wrong_type():
    with pytest.raises(ValueError, match="occupant"):
        P.make_params(occupant=[None])


# ------------------------------------------------------ value validation ---

@pytest.mark.parametrize("field, value", [
    ("k_lumbar", -1.0), ("k_lumbar", 0.0), ("k_cervical", float("inf")), ("k_thoracic", float("nan")),
    ("k_buttocks", -90e3), ("k_boot", float("-inf")),
    ("c_lumbar", -1.0), ("c_cervical", float("nan")),
    ("m_head", float("nan")), ("m_thorax", -2.0), ("m_pelvis", 0.0), ("m_calf_foot", float("inf")),
    ("mr_lag_s", -0.01), ("stroke_limit_m", 0.0), ("end_stop_k", float("nan")), ("mr_max_force_N", -1.0),
    ("equipment_thorax_fraction", 1.5), ("leg_count", -1.0), ("thigh_length_m", -0.4),
    ("knee_angle_rad", 3.5), ("iarv_N", 0.0),
])
def test_bad_override_names_the_field(field, value):
    with pytest.raises(ValueError, match=field):
        P.make_params(**{field: value})


@pytest.mark.parametrize("kw, field", [
    (dict(seat_mass_kg=-3.0), "seat_mass_kg"),
    (dict(seat_mass_kg=float("nan")), "seat_mass_kg"),
    (dict(seat_mass_kg=-3.0, flea_load_N=9000.0), "seat_mass_kg"),
    (dict(equipment_kg=-1.0), "equipment_kg"),
    (dict(equipment_kg=float("inf")), "equipment_kg"),
    (dict(flea_load_N=-5.0), "flea_load_N"),
    (dict(flea_load_N=float("nan")), "flea_load_N"),
    (dict(equipment_kg="heavy"), "equipment_kg"),
    (dict(k_lumbar="stiff"), "k_lumbar"),
])
def test_bad_named_argument_names_the_field(kw, field):
    with pytest.raises(ValueError, match=field):
        P.make_params(**kw)


def test_non_numeric_flea_load_names_the_field():
    with pytest.raises(ValueError, match="flea_load_N"):
        P.make_params(flea_load_N="strong")


def test_bad_value_in_a_batch_names_the_system():
    with pytest.raises(ValueError, match=r"k_lumbar.*system 2"):
        P.make_params(occupant=["5F", "50M", "95M"], k_lumbar=[162.8e3, 150e3, -1.0])


def test_unknown_override_keyword():
    with pytest.raises(ValueError, match="k_lumbr") as e:
        P.make_params(k_lumbr=1.0)
    assert "k_lumbar" in str(e.value)   # the message lists the valid overrides


def test_mismatched_sequence_lengths():
    with pytest.raises(ValueError, match="one length"):
        P.make_params(occupant=["5F", "50M"], pulse=["paper", "sled", "far27"])
    with pytest.raises(ValueError, match="one length"):
        P.make_params(occupant=["5F", "50M"], k_lumbar=[1e5, 1e5, 1e5])


def test_empty_batch_rejected():
    with pytest.raises(ValueError, match="at least one"):
        P.make_params(occupant=[])


def test_scalars_broadcast_and_overrides_apply():
    p = P.make_params(occupant=["5F", "50M", "95M"], k_lumbar=150e3, mr_lag_s=[0.0, 0.01, 0.02])
    assert p.n == 3
    np.testing.assert_array_equal(p.k_lumbar, 150e3)
    np.testing.assert_array_equal(p.mr_lag_s, [0.0, 0.01, 0.02])
    np.testing.assert_array_equal(p.c_lumbar, 4585.0)


def test_select_and_concat_round_trip():
    p = P.make_params(occupant=["5F", "50M", "95M"], pulse=["paper", "sled", "far27"])
    q = P.concat_params([p.select([2]), p.select([0, 1])])
    assert q.occupant_label == ("95M", "5F", "50M")
    assert q.pulse_name == ("far27", "paper", "sled")
    np.testing.assert_array_equal(q.m_thorax, p.m_thorax[[2, 0, 1]])


# -------------------------------------------------------------------- dt ---

@pytest.mark.parametrize("dt", [0.0, -1e-3, float("nan"), float("inf"), 1.0, "fast", None])
def test_build_model_rejects_bad_dt(dt):
    with pytest.raises(ValueError, match="dt"):
        dyn.build_model(P.make_params(), dt)


def test_build_model_accepts_small_dt():
    m = dyn.build_model(P.make_params(), 1e-4)
    assert m.dt == 1e-4
    assert math.isfinite(float(m.prop.sum()))
