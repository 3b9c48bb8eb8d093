"""ISO 2631-1 W_k weighting, ride metrics and rotor-harmonic floor vibration (crashseat_env/physics/ride.py)."""
import math

import numpy as np
import pytest

from crashseat_env.physics import ride
from crashseat_env.common.rng import system_keys

# ISO 2631-1:1997 Table 3, W_k (x 1000) at the nominal one-third-octave centres 0.5-400 Hz, as transcribed in
# two independent public codes (0.5-80 Hz and 2.5-400 Hz; docs/SOURCES.md section 8); the two agree where they
# overlap, and 6.3 Hz = 1.054 is also ISO 8041-1:2017 Table B.8 (6.31 Hz, 4 significant figures).
TABLE3_WK = {
    0.5: 418, 0.63: 459, 0.8: 477, 1.0: 482, 1.25: 484, 1.6: 494, 2.0: 531, 2.5: 631, 3.15: 804, 4.0: 967,
    5.0: 1039, 6.3: 1054, 8.0: 1036, 10.0: 988, 12.5: 902, 16.0: 768, 20.0: 636, 25.0: 513, 31.5: 405,
    40.0: 314, 50.0: 246, 63.0: 186, 80.0: 132, 100.0: 88.7, 125.0: 54.0, 160.0: 28.5, 200.0: 15.2,
    250.0: 7.9, 315.0: 3.98, 400.0: 1.95,
}
FREQS = np.array(sorted(TABLE3_WK))
TABLE = np.array([TABLE3_WK[f] for f in FREQS]) / 1000.0


def _last_digit(x):
    """One unit in the third significant figure of a table entry (the table's printed resolution)."""
    return 10.0 ** (np.floor(np.log10(x)) - 2)


def test_wk_constants_are_the_standards():
    p = ride.WK_PARAMS
    assert (p["f1"], p["f2"], p["f3"], p["f4"], p["q4"]) == (0.4, 100.0, 12.5, 12.5, 0.63)
    assert (p["f5"], p["q5"], p["f6"], p["q6"], p["k"]) == (2.37, 0.91, 3.35, 0.91, 1.0)
    assert p["q1"] == p["q2"] == pytest.approx(1 / math.sqrt(2))


def test_analogue_wk_matches_iso_2631_table_3_to_its_printed_digits():
    """Within one unit of the table's third significant figure (the table is the formula rounded; the largest
    gap, 0.7 units, is at 16 Hz: 768.7 against 768)."""
    got = np.abs(ride.wk_response(FREQS))
    err_units = np.abs(got - TABLE) / _last_digit(TABLE)
    assert np.max(err_units) <= 1.0, dict(zip(FREQS, np.round(err_units, 2)))
    assert np.max(np.abs(got / TABLE - 1)) < 0.003                  # measured 0.28 % (80 Hz: 132.4 vs 132)
    assert abs(got[FREQS == 6.3][0] - 1.054) < 0.0005               # the peak, ISO 8041-1 Table B.8
    assert abs(abs(ride.wk_response(10 ** 0.8)) - 1.054) < 0.0005        # at the exact centre 6.31 Hz


@pytest.mark.parametrize("fs, tol_low, tol_high", [(1000.0, 0.005, 0.015), (500.0, 0.015, 0.06)])
def test_digital_wk_matches_table_3(fs, tol_low, tol_high):
    """The discretised filter against the table over the ISO 2631-1 band 0.5-80 Hz: at the simulator's 1 kHz
    within 0.5 % to 40 Hz (measured 0.29 %) and 1.5 % to 80 Hz (measured 1.1 %); at the lowest accepted
    500 Hz within 1.5 % (1.4 %) and 6 % (5.4 %)."""
    band = (FREQS >= 0.5) & (FREQS <= 80.0)
    f, tab = FREQS[band], TABLE[band]
    err = np.abs(np.abs(ride.wk_digital_response(f, fs)) / tab - 1)
    assert np.max(err[f <= 40.0]) <= tol_low, dict(zip(f, np.round(100 * err, 3)))
    assert np.max(err) <= tol_high, dict(zip(f, np.round(100 * err, 3)))


def _sine(freq, amp, fs, seconds, n=1):
    t = np.arange(int(round(seconds * fs))) / fs
    return np.tile(amp * np.sin(2 * np.pi * freq * t), (n, 1))


@pytest.mark.parametrize("freq", [1.0, 4.0, 6.3, 17.2, 31.5])
def test_weighted_rms_of_a_sine_is_the_analytic_value(freq):
    fs, amp, settle = 1000.0, 2.0, 10.0
    x = _sine(freq, amp, fs, 40.0 + settle)
    got = ride.weighted_rms(x, fs, discard_s=settle)
    expect = abs(ride.wk_digital_response(freq, fs)) * amp / math.sqrt(2)
    np.testing.assert_allclose(got, expect, rtol=2e-3)
    analogue = abs(ride.wk_response(freq)) * amp / math.sqrt(2)
    np.testing.assert_allclose(got, analogue, rtol=5e-3)


def test_vdv_of_a_sine_is_the_analytic_value():
    """VDV of a weighted sine of amplitude A_w over T s (whole cycles): A_w (3T/8)^(1/4)."""
    fs, amp, freq, settle, seconds = 1000.0, 1.5, 5.0, 10.0, 30.0
    x = _sine(freq, amp, fs, seconds + settle)
    got = ride.vdv(x, fs, discard_s=settle)
    a_w = abs(ride.wk_digital_response(freq, fs)) * amp
    np.testing.assert_allclose(got, a_w * (3 * seconds / 8) ** 0.25, rtol=2e-3)


def test_metrics_are_vectorised_and_per_system():
    fs = 1000.0
    x = np.vstack([_sine(f, a, fs, 20.0) for f, a in ((2.0, 1.0), (8.0, 0.5), (20.0, 3.0))])
    batch = ride.weighted_rms(x, fs)
    single = np.array([ride.weighted_rms(row, fs) for row in x])
    np.testing.assert_allclose(batch, single, rtol=1e-12)
    assert batch.shape == (3,) and ride.vdv(x, fs).shape == (3,)
    assert np.ndim(ride.weighted_rms(x[0], fs)) == 0


def test_seat_of_identical_signals_is_100_percent_and_scales():
    fs = 1000.0
    floor = ride.rotor_vibration(10.0, fs, seed=system_keys(5, 3))
    np.testing.assert_allclose(ride.seat_transmissibility(floor, floor, fs), 100.0, rtol=1e-12)
    np.testing.assert_allclose(ride.seat_transmissibility(0.5 * floor, floor, fs), 50.0, rtol=1e-12)


@pytest.mark.parametrize("call, match", [
    (lambda: ride.weighted_rms(np.array([[0.0, np.nan, 1.0]]), 1000.0), r"accel must be finite; accel\[0, 1\] = nan"),
    (lambda: ride.weighted_rms(np.array([0.0, np.inf]), 1000.0), r"accel\[1\] = inf"),
    (lambda: ride.weighted_rms(np.zeros((2, 100)), 200.0), r"fs must be at least 500 Hz .* f2 = 100 Hz, got 200.0"),
    (lambda: ride.weighted_rms(np.zeros((2, 100)), float("nan")), r"fs must be finite, got nan"),
    (lambda: ride.vdv(np.zeros((2, 100)), -1000.0), r"fs must be positive"),
    (lambda: ride.weighted_rms(np.zeros((2, 3, 100)), 1000.0), r"accel must have shape \(T,\) or \(N, T\).*\(2, 3, 100\)"),
    (lambda: ride.weighted_rms(np.zeros((2, 1)), 1000.0), r"at least 2 samples.*\(2, 1\)"),
    (lambda: ride.weighted_rms("x", 1000.0), r"accel must be an array of numbers"),
    (lambda: ride.weighted_rms(np.zeros((1, 100)), 1000.0, discard_s=1.0), r"discard_s = 1.0 leaves fewer"),
    (lambda: ride.seat_transmissibility(np.ones((2, 100)), np.ones((3, 100)), 1000.0), r"same shape.*\(2, 100\).*\(3, 100\)"),
    (lambda: ride.seat_transmissibility(np.ones((1, 100)), np.zeros((1, 100)), 1000.0), r"floor_accel has zero weighted RMS"),
    (lambda: ride.seat_transmissibility(np.ones((1, 100)), np.full((1, 100), np.nan), 1000.0), r"floor_accel must be finite"),
])
def test_bad_inputs_are_clear_errors(call, match):
    with pytest.raises(ValueError, match=match):
        call()


# ---------------------------------------------------------------------------------------------- vibration
def _tone_amplitude(x, freq, fs):
    """Least-squares amplitude of the tone at ``freq`` (record of whole cycles)."""
    t = np.arange(x.shape[-1]) / fs
    c = 2 * np.mean(x * np.cos(2 * np.pi * freq * t), axis=-1)
    s = 2 * np.mean(x * np.sin(2 * np.pi * freq * t), axis=-1)
    return np.hypot(c, s)


def test_default_rotor_is_a_four_blade_4_per_rev_tone_near_17_hz():
    f = ride.DEFAULT_N_BLADES * ride.DEFAULT_ROTOR_RPM / 60.0
    assert ride.DEFAULT_N_BLADES == 4 and 17.0 <= f <= 17.5


def test_tone_levels_equal_the_configured_amplitudes():
    fs, seconds, rpm = 1000.0, 15.0, 258.0            # 4.3 Hz per rev: 64.5 revolutions, whole cycles
    levels = (0.10, 0.03, 0.01)
    x = ride.rotor_vibration(seconds, fs, seed=system_keys(3, 4), rotor_rpm=rpm, harmonic_g=levels,
                             broadband_g_rms=0.0)
    for k, a in enumerate(levels):
        f = (k + 1) * 4 * rpm / 60.0
        np.testing.assert_allclose(_tone_amplitude(x, f, fs), a * ride.G, rtol=1e-9)
    # the RMS of the whole (tones only) is the analytic sqrt(sum A_k^2 / 2)
    np.testing.assert_allclose(np.sqrt(np.mean(x ** 2, axis=-1)),
                               ride.G * math.sqrt(sum(a * a for a in levels) / 2), rtol=1e-9)


def test_broadband_level_and_band():
    fs, seconds = 1000.0, 120.0
    x = ride.rotor_vibration(seconds, fs, seed=system_keys(11, 4), harmonic_g=(), broadband_g_rms=0.02)
    rms = np.sqrt(np.mean(x ** 2, axis=-1)) / ride.G
    np.testing.assert_allclose(rms, 0.02, rtol=0.05)                 # expected level, sampling error ~1 %
    assert abs(float(np.mean(x))) < 0.01 * 0.02 * ride.G * 10
    spec = np.abs(np.fft.rfft(x, axis=-1)) ** 2
    f = np.fft.rfftfreq(x.shape[-1], 1 / fs)
    inside = spec[:, (f > 2.0) & (f < 60.0)].mean()
    above = spec[:, f > 300.0].mean()
    assert above < 0.01 * inside                                    # band-limited


def test_tones_add_to_broadband_with_their_levels():
    fs, seconds = 1000.0, 60.0
    x = ride.rotor_vibration(seconds, fs, seed=system_keys(2, 2), harmonic_g=(0.1,), broadband_g_rms=0.02)
    f = 4 * 258.0 / 60.0
    np.testing.assert_allclose(_tone_amplitude(x, f, fs), 0.1 * ride.G, rtol=0.03)


def test_reproducible_per_seed_and_independent_of_the_batch():
    fs, seconds = 1000.0, 3.0
    keys = system_keys(42, 8)
    big = ride.rotor_vibration(seconds, fs, seed=keys)
    again = ride.rotor_vibration(seconds, fs, seed=keys)
    np.testing.assert_array_equal(big, again)
    alone = ride.rotor_vibration(seconds, fs, seed=keys[5:6])
    np.testing.assert_array_equal(alone[0], big[5])
    pair = ride.rotor_vibration(seconds, fs, seed=keys[[6, 1]])
    np.testing.assert_array_equal(pair, big[[6, 1]])
    assert not np.allclose(big[0], big[1])                          # systems differ
    other_episode = ride.rotor_vibration(seconds, fs, seed=keys, episode=1)
    assert not np.allclose(other_episode[0], big[0])
    longer = ride.rotor_vibration(2 * seconds, fs, seed=keys)
    np.testing.assert_array_equal(longer[:, :big.shape[1]], big)   # a longer record starts with the shorter


def test_per_system_levels_and_rpm():
    fs = 1000.0
    keys = system_keys(0, 2)
    x = ride.rotor_vibration(15.0, fs, seed=keys, rotor_rpm=[258.0, 300.0],
                             harmonic_g=[[0.1], [0.2]], broadband_g_rms=0.0)
    assert _tone_amplitude(x[:1], 4 * 258.0 / 60, fs)[0] == pytest.approx(0.1 * ride.G, rel=1e-9)
    assert _tone_amplitude(x[1:], 4 * 300.0 / 60, fs)[0] == pytest.approx(0.2 * ride.G, rel=1e-9)


def test_user_time_history_array_pair_and_csv(tmp_path):
    fs = 1000.0
    hist = np.sin(np.arange(3000) / 50.0)
    x = ride.rotor_vibration(2.0, fs, seed=system_keys(0, 3), time_history=hist)
    assert x.shape == (3, 2000)
    np.testing.assert_array_equal(x[2], hist[:2000])
    t = np.arange(0, 3.0, 0.002)
    y = np.cos(2 * np.pi * 2.0 * t)
    xp = ride.rotor_vibration(2.0, fs, time_history=(t, y))
    np.testing.assert_allclose(xp[0], np.cos(2 * np.pi * 2.0 * np.arange(2000) / fs), atol=2e-4)
    csv = tmp_path / "flight.csv"
    csv.write_text("t_ms,a_g\n" + "\n".join(f"{1000 * ti:.6f},{yi / ride.G:.12f}" for ti, yi in zip(t, y)))
    xc = ride.rotor_vibration(2.0, fs, time_history=csv)
    np.testing.assert_allclose(xc, xp, atol=1e-6)


@pytest.mark.parametrize("kwargs, match", [
    (dict(duration_s=0.0), r"duration_s must be positive"),
    (dict(duration_s=float("inf")), r"duration_s must be finite"),
    (dict(fs=30.0, broadband_g_rms=0.0), r"rotor harmonics reach .* above fs/2 = 15 Hz"),
    (dict(seed=-1), r"seed must be non-negative"),
    (dict(seed=1.5), r"seed must be an integer"),
    (dict(n_blades=0), r"n_blades must be an integer from 1 to 12, got 0"),
    (dict(rotor_rpm=float("nan")), r"rotor_rpm must be finite"),
    (dict(rotor_rpm=[258.0, 258.0]), r"rotor_rpm must be a number or one per system, shape \(1,\)"),
    (dict(harmonic_g=(0.1, -0.2)), r"harmonic_g must be non-negative"),
    (dict(broadband_g_rms=-0.1), r"broadband_g_rms must be non-negative"),
    (dict(broadband_band_hz=(80.0, 10.0)), r"broadband_band_hz must satisfy"),
    (dict(time_history=np.zeros(10)), r"time_history has 10 samples at fs = 1000 Hz; 1000 are needed"),
    (dict(time_history=np.array([0.0, np.nan] * 600)), r"time_history must be finite; time_history\[1\] = nan"),
])
def test_bad_vibration_inputs_are_clear_errors(kwargs, match):
    args = dict(duration_s=1.0, fs=1000.0)
    args.update(kwargs)
    with pytest.raises(ValueError, match=match):
        ride.rotor_vibration(args.pop("duration_s"), args.pop("fs"), **args)


def test_default_flight_vibration_is_a_little_to_fairly_uncomfortable():
    """The defaults' weighted RMS at the floor sits in the ISO 2631-1 comfort band that measured HH-60M level
    flight reached ("a little uncomfortable" to "uncomfortable", 0.315-1.6 m/s^2; docs/MODEL.md)."""
    fs = 1000.0
    x = ride.rotor_vibration(30.0, fs, seed=system_keys(1, 4))
    a_w = ride.weighted_rms(x, fs, discard_s=5.0)
    assert np.all((a_w > 0.315) & (a_w < 1.0)), a_w


# ------------------------------------------------------------------------------------------ settling
def test_settle_time_is_ln50_over_the_modes_decay_rate_and_the_transient_is_down_to_2_percent():
    from scipy.linalg import expm

    from crashseat_env.physics.params import make_params

    p = make_params(occupant=["5F", "50M", "95M"], absorber="mrea", suspension_stiffness_N_per_m=16e3)
    modes = ride.suspension_modes(p)
    mount = ride.settle_time_s(p, weighting=False)
    np.testing.assert_allclose(mount, math.log(50.0) / (modes["zeta"] * 2 * math.pi * modes["f_n_hz"]), rtol=1e-12)
    assert np.all(ride.settle_time_s(p) >= mount)
    assert np.all(ride.settle_time_s(p) >= math.log(50.0) / ride.wk_decay_rate() - 1e-12)
    assert ride.wk_decay_rate() == pytest.approx(2 * math.pi * 0.4 / (2 / math.sqrt(2.0)), rel=1e-9)
    # behaviour: the linear model's free response, started in the suspension mode (the real part of its
    # eigenvector), stays within 2 % of its start-up swing over 1 s after the settling time, and not at half of it
    A, _ = ride._suspension_linear(p)
    t = np.linspace(0.0, 8.0, 1601)
    for i in range(p.n):
        lam, vec = np.linalg.eig(A[i])
        j = int(np.argmin(np.where(lam.imag > 1e-9, np.abs(lam), np.inf)))
        x0 = vec[:, j].real
        k = int(np.argmax(np.abs(vec[:, j])))          # the state that moves most in the mode
        step = expm(A[i] * (t[1] - t[0]))
        xs = [x0]
        for _ in t[1:]:
            xs.append(step @ xs[-1])
        z = np.array(xs)[:, k]
        after = (t >= mount[i]) & (t <= mount[i] + 1.0)
        assert np.max(np.abs(z[after])) <= 0.02 * np.max(np.abs(z)) * 1.02
        half = (t >= 0.5 * mount[i]) & (t <= 0.5 * mount[i] + 1.0)
        assert np.max(np.abs(z[half])) > 0.1 * np.max(np.abs(z))            # sqrt(2 %) = 14 % at half the time


def test_wk_start_up_is_down_to_2_percent_after_its_settling_time():
    fs = 1000.0
    t = np.arange(int(6 * fs)) / fs
    y = ride.weight(np.ones_like(t), fs)                 # a step from rest: the weighted signal's transient
    t_wk = math.log(50.0) / ride.wk_decay_rate()
    assert np.max(np.abs(y[t >= t_wk])) <= 0.02 * np.max(np.abs(y))


def test_settle_time_refuses_a_seat_without_a_spring_and_bad_fractions():
    from crashseat_env.physics.params import make_params

    with pytest.raises(ValueError, match="suspension_stiffness_N_per_m"):
        ride.settle_time_s(make_params(absorber="mrea"))
    p = make_params(absorber="mrea", suspension_stiffness_N_per_m=16e3)
    for bad in (0.0, 1.0, float("nan")):
        with pytest.raises(ValueError, match="fraction"):
            ride.settle_time_s(p, fraction=bad)


# ------------------------------------------------------------------------------------ vibration presets
def test_tones_preset_is_the_default_vibration_bit_for_bit():
    keys = system_keys(5, 3)
    np.testing.assert_array_equal(ride.rotor_vibration(3.0, 1000.0, seed=keys),
                                  ride.rotor_vibration(3.0, 1000.0, seed=keys, preset="tones"))
    assert ride.DEFAULT_VIBRATION_PRESET == "tones"


def test_helicopter_preset_adds_a_one_per_rev_tone_and_low_frequency_content():
    fs, seconds = 1000.0, 60.0
    keys = system_keys(7, 4)
    tones = ride.rotor_vibration(seconds, fs, seed=keys)
    heli = ride.rotor_vibration(seconds, fs, seed=keys, preset="helicopter")
    extra = heli - tones                                   # the other parts are the tones preset's, unchanged
    one_rev = ride.rotor_vibration(seconds, fs, seed=keys, harmonic_g=(), broadband_g_rms=0.0,
                                   one_per_rev_g=ride.VIBRATION_PRESETS["helicopter"]["one_per_rev_g"])
    np.testing.assert_allclose(_tone_amplitude(one_rev, ride.DEFAULT_ROTOR_RPM / 60.0, fs),
                               ride.VIBRATION_PRESETS["helicopter"]["one_per_rev_g"] * ride.G, rtol=1e-6)
    low = extra - one_rev
    rms = np.sqrt(np.mean(low ** 2, axis=-1)) / ride.G
    np.testing.assert_allclose(rms, ride.VIBRATION_PRESETS["helicopter"]["low_band_g_rms"], rtol=0.15)
    spec = np.abs(np.fft.rfft(low, axis=-1)) ** 2
    f = np.fft.rfftfreq(low.shape[-1], 1 / fs)
    assert spec[:, f > 30.0].mean() < 0.01 * spec[:, (f > 0.7) & (f < 4.0)].mean()
    # the floor's a_w stays in the measured helicopters' "a little uncomfortable" to "uncomfortable" range
    aw = ride.weighted_rms(heli, fs, discard_s=3.0)
    assert np.all((aw > 0.315) & (aw < 1.6)) and np.all(aw > ride.weighted_rms(tones, fs, discard_s=3.0))
    # a given argument overrides the preset's value
    quiet = ride.rotor_vibration(seconds, fs, seed=keys, preset="helicopter", low_band_g_rms=0.01)
    assert np.all(np.std(quiet - tones - one_rev, axis=-1) < 0.3 * np.std(low, axis=-1))


def test_vibration_presets_refuse_unknown_names():
    with pytest.raises(ValueError, match="unknown vibration preset 'storm'"):
        ride.rotor_vibration(1.0, 1000.0, preset="storm")
    with pytest.raises(ValueError, match="low_band_hz"):
        ride.rotor_vibration(1.0, 1000.0, low_band_g_rms=0.05, low_band_hz=(5.0, 0.5))
    with pytest.raises(ValueError, match="one_per_rev_g"):
        ride.rotor_vibration(1.0, 1000.0, one_per_rev_g=-0.1)


# ---------------------------------------------------------------------------- the best passive damper
def test_floor_spectrum_integrates_to_the_set_levels():
    for vib, random_g in ((None, [0.02]), ({"preset": "helicopter"}, [0.02, 0.05])):
        spec = ride.floor_spectrum(vib)
        ms = np.trapezoid(spec["psd"], spec["freq_hz"])
        np.testing.assert_allclose(ms, sum(g * g for g in random_g) * ride.G ** 2, rtol=0.01)
    heli = ride.floor_spectrum({"preset": "helicopter"})
    np.testing.assert_allclose(sorted(heli["tone_hz"]), [4.3, 17.2, 34.4, 51.6])
    with pytest.raises(ValueError, match="unknown vibration key"):
        ride.floor_spectrum({"rpm": 300})


@pytest.mark.slow          # ~8 s each: 8 s of flight for four systems
@pytest.mark.parametrize("c", [300.0, 977.0])
def test_linear_ride_aw_is_the_simulated_passive_seat(c):
    """The frequency-domain a_w of the linear suspension equals the env's measured a_w of the passive seat (a
    device of viscous term c, 0 command) on a deterministic floor (the tones alone), in steady state."""
    from crashseat_env.reports import ride_results as rr
    from crashseat_env.physics.params import make_params

    scen = [{"occupant": o, "pulse": "paper", "equipment_kg": e} for o in ("5F", "95M") for e in (0.0, 20.0)]
    vib = {"broadband_g_rms": 0.0}
    f = rr.run_ride(rr.resolve("ride-passive"), scen, crash_probability=0.0, segment_s=8.0, seed=5,
                    env_kwargs={"ride_settle_s": 4.0, "vibration": vib, "device": {"mr_viscous": c}})
    p = make_params(occupant=[s["occupant"] for s in scen], equipment_kg=[s["equipment_kg"] for s in scen],
                    absorber="mrea", suspension_stiffness_N_per_m=16e3, mr_viscous=c)
    lin = ride.linear_ride_aw(p, vib)
    np.testing.assert_allclose(np.asarray(f["ride_aw_mps2"]), lin["seat_aw"], rtol=0.015)
    np.testing.assert_allclose(np.asarray(f["ride_floor_aw_mps2"]), lin["floor_aw"], rtol=0.005)


def test_best_passive_damper_is_the_scans_minimum_and_beats_the_devices_300():
    grid = (0.0, 50.0, 100.0, 200.0, 400.0, 800.0, 1600.0, 3200.0)
    for vib in ({"preset": "helicopter"},):      # (the tones' optimum, 181 N s/m, is in docs/MODEL.md)
        best = ride.best_passive_damper(occupants=("50M",), equipment_kg=(0.0,), vibration=vib, c_grid=grid)
        scan_aw = [a for _, a, _ in best["scan"]]
        assert best["seat_aw"] <= min(scan_aw) + 1e-12
        assert 0.0 < best["c_Ns_per_m"] < 3200.0                     # an interior optimum
        at_300 = ride.best_passive_damper(occupants=("50M",), equipment_kg=(0.0,), vibration=vib,
                                          c_grid=(300.0,))["seat_aw"]
        assert best["seat_aw"] < at_300
    with pytest.raises(ValueError, match="c_grid"):
        ride.best_passive_damper(c_grid=(-1.0,))
