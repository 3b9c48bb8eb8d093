"""Crash pulses: shapes, the named pulses of ARL-TR-6892, evaluation and input checks."""
from __future__ import annotations

import math

import numpy as np
import pytest
from hypothesis import given, settings
from hypothesis import strategies as st

from crashseat_env.physics import pulses as pu
from crashseat_env.physics.pulses import FT, G


def accel(pulse, t):
    """pulse_accel of one pulse at the times ``t`` (one system per time)."""
    t = np.atleast_1d(np.asarray(t, dtype=float))
    table, dts = pu.stack_tables([pulse] * t.size)
    return pu.pulse_accel(t, table, dts)


def table_integral(pulse):
    """Exact integral of the piecewise-linear table that pulse_accel evaluates."""
    return float(np.trapezoid(pulse.accel_mps2, dx=pulse.table_dt_s))


# ------------------------------------------------------------- triangle ---

def test_paper_triangle_dv_is_41_7_ftps():
    p = pu.triangle(peak_g=48.0, duration_s=0.054)
    assert p.dv_mps == pytest.approx(0.5 * 48.0 * G * 0.054, rel=1e-12)
    assert p.dv_mps == pytest.approx(12.7094, abs=1e-4)
    assert p.dv_ftps == pytest.approx(41.70, abs=0.005)
    assert p.peak_g == 48.0 and p.duration_s == 0.054


def test_triangle_any_two_give_the_third():
    dv = 0.5 * 48.0 * G * 0.054
    from_t_dv = pu.triangle(duration_s=0.054, dv_mps=dv)
    from_p_dv = pu.triangle(peak_g=48.0, dv_mps=dv)
    assert from_t_dv.peak_g == pytest.approx(48.0, rel=1e-12)
    assert from_t_dv.dv_mps == pytest.approx(dv, rel=1e-12)
    assert from_p_dv.duration_s == pytest.approx(0.054, rel=1e-12)
    assert from_p_dv.dv_mps == pytest.approx(dv, rel=1e-12)


@settings(max_examples=60, deadline=None)
@given(peak=st.floats(1.0, 200.0), dur=st.floats(0.005, 0.3))
def test_triangle_round_trip(peak, dur):
    p = pu.triangle(peak_g=peak, duration_s=dur)
    assert table_integral(p) == pytest.approx(p.dv_mps, rel=1e-12)
    q = pu.triangle(peak_g=peak, dv_mps=p.dv_mps)
    r = pu.triangle(duration_s=dur, dv_mps=p.dv_mps)
    assert q.duration_s == pytest.approx(dur, rel=1e-12)
    assert r.peak_g == pytest.approx(peak, rel=1e-12)


@pytest.mark.parametrize("name, dv_mps, peak_g, duration_s", [
    ("paper", 0.5 * 48 * G * 0.054, 48.0, 0.054),
    ("sled", 0.5 * 51 * G * 0.051, 51.0, 0.051),
    ("severe", 50.0 * FT, 48.0, 2 * 50.0 * FT / (48 * G)),
    ("far27", 30.0 * FT, 30.0, 2 * 30.0 * FT / (30 * G)),
])
def test_named_pulses(name, dv_mps, peak_g, duration_s):
    p = pu.get_pulse(name)
    assert p.name == name
    assert p.dv_mps == pytest.approx(dv_mps, rel=1e-12)
    assert p.peak_g == pytest.approx(peak_g, rel=1e-12)
    assert p.duration_s == pytest.approx(duration_s, rel=1e-12)
    assert table_integral(p) == pytest.approx(dv_mps, rel=1e-12)


def test_named_pulse_values_in_ftps():
    assert pu.get_pulse("severe").dv_ftps == pytest.approx(50.0, rel=1e-12)
    assert pu.get_pulse("far27").dv_ftps == pytest.approx(30.0, rel=1e-12)
    assert pu.get_pulse("severe").duration_s == pytest.approx(0.06475, abs=1e-5)
    assert pu.get_pulse("far27").duration_s == pytest.approx(0.06216, abs=1e-5)


# ------------------------------------------------- half-sine, trapezoid ---

@pytest.mark.parametrize("kw", [dict(peak_g=30.0, duration_s=0.05), dict(dv_mps=10.0, duration_s=0.05),
                                dict(dv_mps=10.0, peak_g=30.0)])
def test_half_sine_table_integrates_to_dv(kw):
    p = pu.half_sine(**kw)
    analytic = 2.0 * p.peak_g * G * p.duration_s / math.pi
    assert table_integral(p) == pytest.approx(p.dv_mps, rel=1e-12)
    # 257-sample trapezoid rule on a half-sine: relative error (pi/256)^2/12 = 1.3e-5
    assert p.dv_mps == pytest.approx(analytic, rel=1e-4)
    if "dv_mps" in kw:
        assert p.dv_mps == pytest.approx(kw["dv_mps"], rel=1e-4)
    assert np.max(p.accel_mps2) == pytest.approx(p.peak_g * G, rel=1e-12)
    assert p.accel_mps2[0] == 0.0 and p.accel_mps2[-1] == 0.0


@pytest.mark.parametrize("rf", [0.1, 0.2, 0.25, 0.5])
def test_trapezoid_on_grid_integrates_exactly(rf):
    p = pu.trapezoid(peak_g=20.0, duration_s=0.08, rise_fraction=rf)
    assert table_integral(p) == pytest.approx(p.dv_mps, rel=1e-12)
    assert p.dv_mps == pytest.approx((1.0 - rf) * 20.0 * G * 0.08, rel=1e-12)
    q = pu.trapezoid(dv_mps=10.0, duration_s=0.08, rise_fraction=rf)
    assert q.dv_mps == pytest.approx(10.0, rel=1e-12)
    assert q.peak_g == pytest.approx(10.0 / ((1.0 - rf) * G * 0.08), rel=1e-12)


@pytest.mark.parametrize("rf", [0.3, 0.37])
def test_trapezoid_off_grid_rise_is_close(rf):
    # rise time not on a table knot: the table is an approximation of the shape
    p = pu.trapezoid(dv_mps=10.0, duration_s=0.08, rise_fraction=rf)
    assert table_integral(p) == pytest.approx(p.dv_mps, rel=1e-12)
    assert p.dv_mps == pytest.approx(10.0, rel=1e-3)


def test_trapezoid_rejects_bad_rise_fraction():
    with pytest.raises(ValueError, match="rise_fraction"):
        pu.trapezoid(peak_g=20.0, duration_s=0.08, rise_fraction=0.6)
    with pytest.raises(ValueError, match="rise_fraction"):
        pu.trapezoid(peak_g=20.0, duration_s=0.08, rise_fraction=0.0)


# ---------------------------------------------------------- pulse_accel ---

def test_pulse_accel_triangle_values():
    p = pu.get_pulse("paper")       # 48 g peak at 27 ms, over at 54 ms
    a = accel(p, [-1e-3, 0.0, 0.0135, 0.027, 0.0405, 0.026, 0.054, 0.0541, 0.2, 5.0])
    A = 48.0 * G
    expected = [0.0, 0.0, A / 2, A, A / 2, A * 26 / 27, 0.0, 0.0, 0.0, 0.0]
    np.testing.assert_allclose(a, expected, rtol=1e-12, atol=1e-9)


def test_pulse_accel_half_sine_peak_and_outside():
    p = pu.half_sine(peak_g=30.0, duration_s=0.05)
    a = accel(p, [0.025, 0.0125, -0.01, 0.05, 0.06])
    np.testing.assert_allclose(a[0], 30.0 * G, rtol=1e-12)
    # mid-ramp sits on a table knot (256 intervals): sin(pi/4)
    np.testing.assert_allclose(a[1], 30.0 * G * math.sin(math.pi / 4), rtol=1e-12)
    np.testing.assert_array_equal(a[2:], 0.0)


def test_pulse_accel_per_system_tables():
    pulses = [pu.get_pulse("paper"), pu.get_pulse("far27"), pu.half_sine(peak_g=10.0, duration_s=0.1)]
    table, dts = pu.stack_tables(pulses)
    t = np.array([0.027, pulses[1].duration_s / 2, 0.05])
    np.testing.assert_allclose(pu.pulse_accel(t, table, dts), [48 * G, 30 * G, 10 * G], rtol=1e-12)


@pytest.mark.parametrize("pulse", [pu.get_pulse("sled"), pu.half_sine(peak_g=25.0, duration_s=0.07),
                                   pu.trapezoid(peak_g=20.0, duration_s=0.08)], ids=["sled", "half_sine", "trap"])
def test_pulse_accel_integrates_to_dv(pulse):
    t = np.arange(0.0, pulse.duration_s + 0.01, 1e-6)
    a = accel(pulse, t)
    assert float(np.trapezoid(a, t)) == pytest.approx(pulse.dv_mps, rel=1e-6)


# ---------------------------------------------------------- from_samples ---

def test_from_samples_uniform_history():
    t = [0.0, 0.01, 0.02, 0.03]
    a = [0.0, 100.0, 50.0, 0.0]
    p = pu.from_samples(t, a, name="user")
    np.testing.assert_allclose(accel(p, [0.0, 0.005, 0.01, 0.015, 0.025, 0.04]),
                               [0.0, 50.0, 100.0, 75.0, 25.0, 0.0], rtol=1e-12, atol=1e-12)
    assert p.dv_mps == pytest.approx(np.trapezoid(a, t), rel=1e-12)
    assert p.peak_g == pytest.approx(100.0 / G, rel=1e-12)


def test_zero_pulse_from_samples():
    p = pu.from_samples([0.0, 0.1], [0.0, 0.0])
    assert p.dv_mps == 0.0
    np.testing.assert_array_equal(accel(p, [0.0, 0.05, 0.1, 0.3]), 0.0)


@pytest.mark.parametrize("t, a, match", [
    ([0.0, 0.02, 0.01], [0.0, 1.0, 0.0], "strictly increasing"),
    ([0.0, 0.01, 0.01], [0.0, 1.0, 0.0], "strictly increasing"),
    ([0.0, float("nan")], [0.0, 1.0], "NaN"),
    ([0.0, 0.01], [0.0, float("nan")], "NaN"),
    ([0.0, 0.01], [0.0, float("inf")], "inf"),
    ([-0.01, 0.0], [0.0, 1.0], "negative time"),
    ([0.0], [0.0], "at least 2"),
    ([0.0, 0.01], [0.0, 1.0, 2.0], "equal length"),
])
def test_from_samples_rejects(t, a, match):
    with pytest.raises(ValueError, match=match):
        pu.from_samples(t, a)


def test_from_samples_unsorted_message_names_times():
    with pytest.raises(ValueError, match=r"t\[1\].*0\.02.*t\[2\].*0\.01"):
        pu.from_samples([0.0, 0.02, 0.01], [0.0, 1.0, 0.0])


# --------------------------------------------------------------- from_csv ---

def test_from_csv_with_header_in_mps2(tmp_path):
    f = tmp_path / "drop.csv"
    f.write_text("t_s,accel_mps2\n0.0,0.0\n0.01,200.0\n0.02,0.0\n")
    p = pu.from_csv(f)
    assert p.name == "drop"
    assert p.dv_mps == pytest.approx(2.0, rel=1e-12)
    np.testing.assert_allclose(accel(p, [0.005, 0.01, 0.03]), [100.0, 200.0, 0.0], rtol=1e-12, atol=1e-12)


@pytest.mark.parametrize("unit", ["g", "accel_g", " G "])
def test_from_csv_g_header_scales_by_g(tmp_path, unit):
    f = tmp_path / "in_g.csv"
    f.write_text(f"t_s,{unit}\n0.0,0.0\n0.01,20.0\n0.02,0.0\n")
    p = pu.from_csv(f)
    assert p.peak_g == pytest.approx(20.0, rel=1e-12)
    assert p.dv_mps == pytest.approx(0.5 * 20.0 * G * 0.02, rel=1e-12)


def test_from_csv_without_header(tmp_path):
    f = tmp_path / "raw.csv"
    f.write_text("0.0,0.0\n0.01,50.0\n\n0.02,0.0\n")
    assert pu.from_csv(f).dv_mps == pytest.approx(0.5, rel=1e-12)


def test_get_pulse_reads_csv_path(tmp_path):
    f = tmp_path / "by_name.csv"
    f.write_text("t,a\n0,0\n0.01,100\n0.02,0\n")
    p = pu.get_pulse(str(f))
    assert p.name == "by_name" and p.dv_mps == pytest.approx(1.0, rel=1e-12)


def test_from_csv_empty(tmp_path):
    f = tmp_path / "empty.csv"
    f.write_text("")
    with pytest.raises(ValueError, match="no data rows"):
        pu.from_csv(f)
    g = tmp_path / "header_only.csv"
    g.write_text("t_s,accel_g\n")
    with pytest.raises(ValueError, match="no data rows"):
        pu.from_csv(g)


def test_from_csv_missing_file(tmp_path):
    missing = tmp_path / "nope.csv"
    with pytest.raises(ValueError, match="nope.csv.*does not exist"):
        pu.from_csv(missing)


@pytest.mark.parametrize("text, line", [
    ("t,a\n0,0\n0.01,abc\n0.02,0\n", "line 3"),
    # a first row with a number in it is data, not a header: "0x0,0" used to be dropped as one
    ("0x0,0\n0.01,200\n0.02,0\n", "line 1"),
])
def test_from_csv_bad_row_names_line(tmp_path, text, line):
    f = tmp_path / "bad.csv"
    f.write_text(text)
    with pytest.raises(ValueError, match=line):
        pu.from_csv(f)


def test_from_csv_unsorted_times(tmp_path):
    f = tmp_path / "unsorted.csv"
    f.write_text("0,0\n0.02,10\n0.01,0\n")
    with pytest.raises(ValueError, match="strictly increasing"):
        pu.from_csv(f)


# ---------------------------------------------------- bad shape arguments ---

@pytest.mark.parametrize("kw, match", [
    (dict(peak_g=-1.0, duration_s=0.05), r"peak_g.*-1"),
    (dict(peak_g=10.0, duration_s=0.0), r"duration_s.*0"),
    (dict(peak_g=float("nan"), duration_s=0.05), r"peak_g.*nan"),
    (dict(duration_s=0.05, dv_mps=-3.0), r"dv_mps.*-3"),
    (dict(peak_g=10.0, duration_s=float("inf")), r"duration_s.*inf"),
    (dict(peak_g=10.0), "exactly two"),
    (dict(peak_g=10.0, duration_s=0.05, dv_mps=2.0), "exactly two"),
    (dict(), "exactly two"),
])
@pytest.mark.parametrize("shape", [pu.triangle, pu.half_sine, pu.trapezoid])
def test_shape_rejects_bad_values(shape, kw, match):
    with pytest.raises(ValueError, match=match):
        shape(**kw)


def test_unknown_pulse_name_lists_valid_names():
    with pytest.raises(ValueError, match="'bump'") as e:
        pu.get_pulse("bump")
    for name in ("paper", "sled", "severe", "far27"):
        assert name in str(e.value)


def test_pulse_spec_of_wrong_type():
    with pytest.raises(ValueError, match="pulse"):
        pu.get_pulse(3.5)
