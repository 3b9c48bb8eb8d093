"""Ride comfort in flight: the ISO 2631-1 W_k weighting, its metrics, and rotor-harmonic floor vibration.

Groundwork for the ride-and-crash task.  Nothing here touches the crash-only model or env.

**The weighting.**  W_k (vertical, seated, whole body) is the analogue filter of ISO 2631-1:1997 Annex A, whose
parameters ISO 8041 tabulates (Larson Davis HVM200 Reference Manual, Table 3.1, "source: ISO 8041",
https://manualshive.com/en/manual/larson-davis/hvm200/3698114?page=33):

- band limiting: a second-order Butterworth high pass at f1 = 0.4 Hz and low pass at f2 = 100 Hz,
  Q1 = Q2 = 1/sqrt(2);
- acceleration-velocity transition: H_t(s) = (1 + s/w3) / (1 + s/(Q4 w4) + s^2/w4^2), f3 = f4 = 12.5 Hz,
  Q4 = 0.63;
- upward step: H_s(s) = (w5/w6)^2 (1 + s/(Q5 w5) + s^2/w5^2) / (1 + s/(Q6 w6) + s^2/w6^2), f5 = 2.37 Hz,
  Q5 = 0.91, f6 = 3.35 Hz, Q6 = 0.91 (gain (f5/f6)^2 = 0.50 below the step, 1 above it);
- gain K = 1.

Note f6 = 3.35 Hz, not 2.37 Hz: with f5 = f6 the upward step would vanish.  The response reproduces the
standard's one-third-octave table (ISO 2631-1 Table 3; e.g. 1 Hz 0.482, 6.3 Hz 1.054, 16 Hz 0.768) to the
table's rounding (``tests/test_ride.py``; sources in docs/SOURCES.md section 8).

Each of the four second-order sections is discretised by the bilinear transform pre-warped at its own corner
(f1, f2, f4 and sqrt(f5 f6)), so the corners land exactly; the sections run as one ``scipy.signal.sosfilt``
along the time axis of an ``(N, T)`` batch (no Python loop over systems).  At fs = 1000 Hz (the simulator's
1 ms step) the digital response is within 0.3 % of the table from 0.5 to 40 Hz and 1.2 % at 80 Hz; at the
lowest accepted rate, :data:`MIN_FS_HZ` = 500 Hz, within 1.4 % to 40 Hz and 5.5 % at 80 Hz.

**The metrics.**  :func:`weighted_rms` (a_w, m/s^2), :func:`vdv` (the fourth-power vibration dose value,
m/s^1.75) and :func:`seat_transmissibility` (SEAT %, 100 x a_w(seat) / a_w(floor); a rigid seat is 100 %).

**Flight vibration.**  :func:`rotor_vibration` makes the floor's vertical acceleration in flight: the main
rotor's N/rev tone and its harmonics (random phases) plus band-limited Gaussian broadband content, every draw
counter-based (:mod:`crashseat_env.common.rng`) so a system's history depends only on its seed and episode, never on
the batch.  A user time history (array, or a CSV read with the pulse reader's conventions) replaces the
synthetic one.  Levels and their sources: docs/MODEL.md, "Ride comfort metrics and flight vibration".  Presets
(:data:`VIBRATION_PRESETS`): ``tones`` (the default) and ``helicopter`` (adds a 1/rev tone and 0.5-5 Hz manoeuvre
and gust content).

**The seat suspension's ride analysis.**  Its mode (:func:`suspension_modes`), transmissibility, the settling time
of a ride record (:func:`settle_time_s`: the start-up transient down to 2 %), the expected spectrum of the floor
(:func:`floor_spectrum`) and the steady-state a_w of the linear suspension on it (:func:`linear_ride_aw`), and the
best passive damper for a spring and spectrum (:func:`best_passive_damper`), the reference a semi-active seat is
scored against.  The MR device's ride presets (:data:`DEVICE_PRESETS`: its viscous term and off-state yield).
"""
from __future__ import annotations

import functools
import math

import numpy as np
from scipy import signal

from crashseat_env.common import rng
from crashseat_env.common.checks import finite_number
from .pulses import G  # standard gravity, m/s^2

#: W_k's analogue parameters (ISO 2631-1:1997 Annex A; ISO 8041 Table 3.1 as reproduced by the HVM200 manual).
WK_PARAMS = {
    "f1": 0.4, "q1": 1.0 / math.sqrt(2.0),      # band-limiting high pass (Butterworth)
    "f2": 100.0, "q2": 1.0 / math.sqrt(2.0),    # band-limiting low pass (Butterworth)
    "f3": 12.5, "f4": 12.5, "q4": 0.63,         # acceleration-velocity transition
    "f5": 2.37, "q5": 0.91, "f6": 3.35, "q6": 0.91,   # upward step
    "k": 1.0,                                    # gain
}

#: The lowest sampling rate the weighting accepts: 5 x f2, so that the 100 Hz band limit sits well inside the
#: Nyquist band (the response error at 80 Hz is then 5.5 %; see the module docstring).
MIN_FS_HZ = 5.0 * WK_PARAMS["f2"]

#: Stream id of the flight-vibration draws (counter-based, registered in :mod:`crashseat_env.common.rng`).
STREAM_VIBRATION = rng.STREAM_VIBRATION

#: Default rotor: four blades at 258 rpm, i.e. 4.3 Hz once per revolution and a 4/rev tone of 17.2 Hz
#: (the HH-60M's measured blade-passage peak is 17-17.5 Hz; docs/SOURCES.md section 8).
DEFAULT_N_BLADES = 4
DEFAULT_ROTOR_RPM = 258.0
#: Peak amplitude (g) of the N/rev, 2N/rev and 3N/rev tones at the floor (an estimate; docs/MODEL.md).
DEFAULT_HARMONIC_G = (0.10, 0.03, 0.01)
#: RMS (g) of the broadband part and its band (Hz).
DEFAULT_BROADBAND_G_RMS = 0.02
DEFAULT_BROADBAND_BAND_HZ = (0.5, 80.0)
#: Seconds of broadband noise run through the band filter before t = 0, so the record starts settled.
BROADBAND_BURN_IN_S = 4.0
#: Counter offsets of the draws added for the ``helicopter`` preset (1/rev phase, low-frequency noise samples):
#: apart from the tones' phases (0..H-1) and the broadband samples (from 1024), so the ``tones`` preset's draws are
#: what they were.
_ONE_REV_COUNTER = 512
_LOW_BAND_COUNTER = 1 << 40

#: The arguments of :func:`rotor_vibration` that a preset or a ride config's ``vibration`` may set.
VIBRATION_ARGS = ("n_blades", "rotor_rpm", "harmonic_g", "broadband_g_rms", "broadband_band_hz", "one_per_rev_g",
                  "low_band_g_rms", "low_band_hz", "time_history", "preset")

#: Selectable floor-vibration presets (docs/MODEL.md, "Ride comfort metrics and flight vibration"; sources in
#: docs/SOURCES.md section 8c).  ``tones``: the rotor's N/rev tone and two harmonics plus broadband content, the
#: default (what ``pretrained-ride`` and RESULTS.md's ride table were made on).  ``helicopter``: the same rotor
#: with a 1/rev tone (rotor imbalance and blade track, 4-7 Hz on today's helicopters; here 4.3 Hz) and the
#: low-frequency manoeuvre and gust content of 0.5-5 Hz, a band-limited random level between the FAA's
#: "almost imperceptible" and "heavy" buffet (1e-6 and 1e-3 g^2/Hz).  Frequencies and bounds are sourced; the
#: levels inside them are estimates, stated in SOURCES.md.
VIBRATION_PRESETS = {
    "tones": {},
    "helicopter": {"one_per_rev_g": 0.02, "low_band_g_rms": 0.05, "low_band_hz": (0.5, 5.0)},
}
DEFAULT_VIBRATION_PRESET = "tones"


# ----------------------------------------------------------------------------------------------- weighting
def _sections():
    """The four analogue sections as (b, a, prewarp frequency in Hz), polynomials in descending powers of s."""
    p = WK_PARAMS
    w1, w2, w3, w4, w5, w6 = (2.0 * math.pi * p[k] for k in ("f1", "f2", "f3", "f4", "f5", "f6"))
    step = (w5 / w6) ** 2
    return (
        ((1.0, 0.0, 0.0), (1.0, w1 / p["q1"], w1 ** 2), p["f1"]),
        ((0.0, 0.0, w2 ** 2), (1.0, w2 / p["q2"], w2 ** 2), p["f2"]),
        ((0.0, 1.0 / w3, 1.0), (1.0 / w4 ** 2, 1.0 / (p["q4"] * w4), 1.0), p["f4"]),
        ((step / w5 ** 2, step / (p["q5"] * w5), step), (1.0 / w6 ** 2, 1.0 / (p["q6"] * w6), 1.0),
         math.sqrt(p["f5"] * p["f6"])),
    )


def wk_response(freq_hz) -> np.ndarray:
    """The complex analogue W_k response at ``freq_hz`` (any shape); ``abs()`` of it is the weighting factor."""
    f = np.asarray(freq_hz, dtype=float)
    if not np.all(np.isfinite(f)) or np.any(f < 0.0):
        raise ValueError(f"freq_hz must be finite and non-negative, got {freq_hz!r}")
    s = 2j * math.pi * f
    h = np.full(f.shape, WK_PARAMS["k"], dtype=complex)
    for b, a, _ in _sections():
        h = h * np.polyval(b, s) / np.polyval(a, s)
    return h


def _check_fs(fs) -> float:
    fs = finite_number("fs", fs, strictly_positive=True)
    if fs < MIN_FS_HZ:
        raise ValueError(f"fs must be at least {MIN_FS_HZ:g} Hz for the W_k band limit f2 = "
                         f"{WK_PARAMS['f2']:g} Hz, got {fs!r}")
    return fs


def wk_sos(fs) -> np.ndarray:
    """The digital W_k filter at ``fs`` Hz as second-order sections ``(4, 6)`` for ``scipy.signal.sosfilt``:
    each analogue section through the bilinear transform pre-warped at its own corner frequency."""
    fs = _check_fs(fs)
    rows = []
    for b, a, f_warp in _sections():
        wc = 2.0 * math.pi * f_warp
        fs_warp = wc / (2.0 * math.tan(wc / (2.0 * fs)))   # maps the analogue corner onto the digital one
        bz, az = signal.bilinear(np.trim_zeros(np.array(b), "f"), np.array(a), fs=fs_warp)
        bz = np.concatenate([np.zeros(3 - bz.size), bz])
        rows.append(np.concatenate([bz / az[0], az / az[0]]))
    sos = np.array(rows)
    sos[0, :3] *= WK_PARAMS["k"]
    return sos


def wk_digital_response(freq_hz, fs) -> np.ndarray:
    """The complex response of :func:`wk_sos` at ``freq_hz`` (below fs/2)."""
    f = np.atleast_1d(np.asarray(freq_hz, dtype=float))
    _, h = signal.sosfreqz(wk_sos(fs), worN=f, fs=float(fs))
    return h.reshape(np.shape(freq_hz))


def _check_accel(name: str, accel) -> np.ndarray:
    try:
        a = np.asarray(accel, dtype=float)
    except (TypeError, ValueError):
        raise ValueError(f"{name} must be an array of numbers (m/s^2), got {type(accel).__name__}") from None
    if a.ndim not in (1, 2):
        raise ValueError(f"{name} must have shape (T,) or (N, T) (systems x samples), got shape {a.shape}")
    if a.shape[-1] < 2 or a.size == 0:
        raise ValueError(f"{name} needs at least 2 samples per system, got shape {a.shape}")
    bad = ~np.isfinite(a)
    if bad.any():
        idx = tuple(int(i) for i in np.argwhere(bad)[0])
        raise ValueError(f"{name} must be finite; {name}[{', '.join(map(str, idx))}] = {float(a[idx])!r}")
    return a


def _discard(name: str, discard_s, fs: float, n: int) -> int:
    d = finite_number("discard_s", discard_s, non_negative=True)
    k = int(round(d * fs))
    if k > n - 2:
        raise ValueError(f"discard_s = {discard_s!r} leaves fewer than 2 of the {n} samples of {name}")
    return k


def weight(accel, fs) -> np.ndarray:
    """The W_k-weighted acceleration (same shape as ``accel``, m/s^2), filtered from rest along the last axis."""
    fs = _check_fs(fs)
    a = _check_accel("accel", accel)
    return signal.sosfilt(wk_sos(fs), a, axis=-1)


def weighted_rms(accel, fs, *, discard_s: float = 0.0) -> np.ndarray:
    """ISO 2631-1 frequency-weighted RMS a_w (m/s^2) of each system: shape ``accel.shape[:-1]``.

    ``discard_s`` seconds at the start of the weighted record are left out (the filter's start-up)."""
    aw = weight(accel, fs)
    k = _discard("accel", discard_s, float(fs), aw.shape[-1])
    return np.sqrt(np.mean(aw[..., k:] ** 2, axis=-1))


def vdv(accel, fs, *, discard_s: float = 0.0) -> np.ndarray:
    """Vibration dose value (ISO 2631-1 6.3.2): (integral of a_w^4 dt)^(1/4), m/s^1.75, per system."""
    aw = weight(accel, fs)
    fs = float(fs)
    k = _discard("accel", discard_s, fs, aw.shape[-1])
    return (np.sum(aw[..., k:] ** 4, axis=-1) / fs) ** 0.25


def seat_transmissibility(seat_accel, floor_accel, fs, *, discard_s: float = 0.0) -> np.ndarray:
    """SEAT % = 100 x a_w(seat) / a_w(floor) per system (a rigid seat, seat = floor, is 100 %)."""
    seat = _check_accel("seat_accel", seat_accel)
    floor = _check_accel("floor_accel", floor_accel)
    if seat.shape != floor.shape:
        raise ValueError(f"seat_accel and floor_accel must have the same shape, got {seat.shape} and "
                         f"{floor.shape}")
    num = weighted_rms(seat, fs, discard_s=discard_s)
    den = weighted_rms(floor, fs, discard_s=discard_s)
    if np.any(den <= 0.0):
        i = int(np.argmax(np.ravel(den) <= 0.0))
        raise ValueError(f"floor_accel has zero weighted RMS (system {i}); SEAT is undefined")
    return 100.0 * num / den


# ------------------------------------------------------------------------------------------ flight vibration
def _per_system(name: str, value, n: int, *, non_negative: bool = True, strictly_positive: bool = False):
    v = np.asarray(value, dtype=float)
    if v.ndim == 0:
        finite_number(name, float(v), non_negative=non_negative, strictly_positive=strictly_positive)
        return np.full(n, float(v))
    if v.shape != (n,):
        raise ValueError(f"{name} must be a number or one per system, shape ({n},), got shape {v.shape}")
    bad = ~np.isfinite(v) | (v <= 0.0 if strictly_positive else (v < 0.0 if non_negative else False))
    if bad.any():
        i = int(np.argmax(bad))
        raise ValueError(f"{name}[{i}] must be {'positive' if strictly_positive else 'non-negative'} and "
                         f"finite, got {v[i]!r}")
    return v


def _keys(seed) -> np.ndarray:
    s = np.atleast_1d(np.asarray(seed))
    if s.ndim != 1 or s.size == 0 or s.dtype.kind not in "ui":
        raise ValueError(f"seed must be an integer or a 1-D array of integer seeds (one per system), got {seed!r}")
    if s.dtype.kind == "i" and np.any(s < 0):
        raise ValueError(f"seed must be non-negative, got {seed!r}")
    return s.astype(np.uint64)


def _history(time_history, fs: float, n_samples: int, n: int) -> np.ndarray:
    """A user floor-acceleration history (m/s^2) as ``(n, n_samples)``: an array sampled at ``fs``, or a
    ``(t, a)`` pair, or a CSV path read with :func:`crashseat_env.physics.pulses.from_csv`'s conventions."""
    if isinstance(time_history, (str,)) or hasattr(time_history, "__fspath__"):
        from .pulses import from_csv

        pulse = from_csv(time_history, dt_s=1.0 / fs)
        a = np.asarray(pulse.accel_mps2[:-1])            # from_csv closes the table with a zero: drop it
        a = a[None, :]
        label = f"time_history {str(time_history)!r}"
    elif isinstance(time_history, tuple) and len(time_history) == 2:
        t = np.asarray(time_history[0], dtype=float).ravel()
        y = np.asarray(time_history[1], dtype=float).ravel()
        if t.size < 2 or t.size != y.size or not (np.all(np.isfinite(t)) and np.all(np.isfinite(y))):
            raise ValueError("time_history (t, a) needs two finite arrays of equal length >= 2")
        if np.any(np.diff(t) <= 0.0):
            raise ValueError("time_history times must be strictly increasing")
        grid = t[0] + np.arange(int(math.floor((t[-1] - t[0]) * fs + 1e-9)) + 1) / fs
        a = np.interp(grid, t, y)[None, :]
        label = "time_history"
    else:
        a = _check_accel("time_history", time_history)
        a = a[None, :] if a.ndim == 1 else a
        label = "time_history"
    if a.shape[0] not in (1, n):
        raise ValueError(f"{label} must hold one history or one per system ({n}), got {a.shape[0]}")
    if a.shape[1] < n_samples:
        raise ValueError(f"{label} has {a.shape[1]} samples at fs = {fs:g} Hz; {n_samples} are needed")
    return np.broadcast_to(a[:, :n_samples], (n, n_samples)).copy()


def _broadband_scale(fs: float, band) -> tuple[np.ndarray, float]:
    """The band-pass sections and the gain that makes unit white noise come out with unit RMS."""
    lo, hi = band
    sos = signal.butter(2, [lo, hi], btype="bandpass", fs=fs, output="sos")
    n = int(20.0 * fs / lo)                               # the impulse response has died out well before
    imp = np.zeros(n)
    imp[0] = 1.0
    energy = float(np.sum(signal.sosfilt(sos, imp) ** 2))
    return sos, 1.0 / math.sqrt(energy)


def _noise_band(keys, ep, counter0: int, n_samples: int, fs: float, band, level_g) -> np.ndarray:
    """Counter-based Gaussian white noise from ``counter0`` through a second-order Butterworth band pass, scaled to
    an expected RMS of ``level_g`` g (N,), burnt in for :data:`BROADBAND_BURN_IN_S` (or 4 periods of the band's
    low edge, if longer) so that the record starts settled: (N, n_samples) m/s^2."""
    sos, gain = _broadband_scale(fs, band)
    burn = int(round(max(BROADBAND_BURN_IN_S, 4.0 / band[0]) * fs))
    c = np.uint64(counter0) + np.arange(burn + n_samples, dtype=np.uint64)
    white = rng.normal(keys[:, None], ep[:, None], STREAM_VIBRATION, c[None, :])
    noise = signal.sosfilt(sos, white, axis=-1)[:, burn:]
    return (level_g * G * gain)[:, None] * noise


def _band(name: str, value, fs: float) -> tuple[float, float]:
    try:
        lo, hi = (float(x) for x in value)
    except (TypeError, ValueError):
        raise ValueError(f"{name} must be (low, high) in Hz, got {value!r}") from None
    if not (math.isfinite(lo) and math.isfinite(hi) and 0.0 < lo < hi < fs / 2.0):
        raise ValueError(f"{name} must satisfy 0 < low < high < fs/2 = {fs / 2:g} Hz, got {value!r}")
    return lo, hi


def vibration_preset(name: str) -> dict:
    """The :func:`rotor_vibration` arguments of preset ``name`` (:data:`VIBRATION_PRESETS`), a copy."""
    if name not in VIBRATION_PRESETS:
        raise ValueError(f"unknown vibration preset {name!r}; valid: {', '.join(VIBRATION_PRESETS)}")
    return dict(VIBRATION_PRESETS[name])


class _Unset:
    """The default of :func:`rotor_vibration`'s spectrum arguments: not given (the preset's value, else the
    :data:`_VIB_DEFAULTS` one)."""

    def __repr__(self):
        return "<preset or default>"


_UNSET = _Unset()


def rotor_vibration(duration_s, fs, *, seed=0, episode=0, n_blades=_UNSET, rotor_rpm=_UNSET, harmonic_g=_UNSET,
                    broadband_g_rms=_UNSET, broadband_band_hz=_UNSET, one_per_rev_g=_UNSET, low_band_g_rms=_UNSET,
                    low_band_hz=_UNSET, time_history=None, preset=None) -> np.ndarray:
    """Vertical floor acceleration in flight (m/s^2, upward), shape ``(N, T)`` with ``T = round(duration_s*fs)``.

    ``seed`` is an integer or one integer key per system (N of them; ``rng.system_keys`` makes them as the env
    does), ``episode`` an integer or one per system.  System i's history is

        sum_k harmonic_g[k] * g * sin(2 pi (k+1) n_blades (rotor_rpm/60) t + phi_ik)  +  broadband_i(t),

    with phases phi_ik uniform in [0, 2 pi) and the broadband part Gaussian white noise through a second-order
    Butterworth band pass (``broadband_band_hz``), scaled to an expected RMS of ``broadband_g_rms`` g.  Every
    draw is counter-based on (seed_i, episode_i), so a system's history does not depend on the batch, and a
    longer record starts with the shorter one.  ``rotor_rpm``, ``broadband_g_rms`` and each harmonic level may be
    one value or one per system (``harmonic_g`` then ``(N, H)``).

    ``one_per_rev_g`` adds the 1/rev tone (peak g, at ``rotor_rpm / 60``, its own random phase) and
    ``low_band_g_rms`` a second band-limited random part over ``low_band_hz`` (manoeuvre and gust content near
    the mount's mode), each drawn from counters of its own so that the other parts are unchanged.

    ``preset`` (a name of :data:`VIBRATION_PRESETS`) sets the defaults of the other arguments; an argument given
    with it overrides the preset's value.  Without a preset the defaults are the ``tones`` preset's:
    :data:`DEFAULT_N_BLADES`, :data:`DEFAULT_ROTOR_RPM`, :data:`DEFAULT_HARMONIC_G`, :data:`DEFAULT_BROADBAND_G_RMS`
    over :data:`DEFAULT_BROADBAND_BAND_HZ`, no 1/rev tone and no low band (0.5-5 Hz when given a level).

    ``time_history`` replaces the synthetic vibration: an array at ``fs`` (``(T',)`` or ``(N, T')``), a
    ``(t_s, accel_mps2)`` pair resampled linearly onto ``fs``, or a CSV path (``t, accel`` rows with the units
    conventions of :func:`crashseat_env.physics.pulses.from_csv`); its first ``T`` samples are used.
    """
    given = {k: v for k, v in dict(n_blades=n_blades, rotor_rpm=rotor_rpm, harmonic_g=harmonic_g,
                                     broadband_g_rms=broadband_g_rms, broadband_band_hz=broadband_band_hz,
                                     one_per_rev_g=one_per_rev_g, low_band_g_rms=low_band_g_rms,
                                     low_band_hz=low_band_hz).items() if v is not _UNSET}
    a = {**_VIB_DEFAULTS, **(vibration_preset(preset) if preset is not None else {}), **given}
    n_blades, rotor_rpm, harmonic_g = a["n_blades"], a["rotor_rpm"], a["harmonic_g"]
    broadband_g_rms, broadband_band_hz = a["broadband_g_rms"], a["broadband_band_hz"]
    one_per_rev_g, low_band_g_rms, low_band_hz = a["one_per_rev_g"], a["low_band_g_rms"], a["low_band_hz"]
    duration_s = finite_number("duration_s", duration_s, strictly_positive=True)
    fs = finite_number("fs", fs, strictly_positive=True)
    n_samples = int(round(duration_s * fs))
    if n_samples < 2:
        raise ValueError(f"duration_s * fs must give at least 2 samples, got {duration_s!r} s at {fs!r} Hz")
    keys = _keys(seed)
    n = keys.size
    if time_history is not None:
        return _history(time_history, fs, n_samples, n)

    ep = np.broadcast_to(np.asarray(episode), (n,))
    if ep.dtype.kind not in "ui" or np.any(ep < 0):
        raise ValueError(f"episode must be a non-negative integer or one per system, got {episode!r}")
    ep = ep.astype(np.uint64)
    if isinstance(n_blades, bool) or not isinstance(n_blades, (int, np.integer)) or not 1 <= n_blades <= 12:
        raise ValueError(f"n_blades must be an integer from 1 to 12, got {n_blades!r}")
    rpm = _per_system("rotor_rpm", rotor_rpm, n, strictly_positive=True)
    amp = np.asarray(harmonic_g, dtype=float)
    if amp.ndim == 1:
        amp = np.broadcast_to(amp, (n, amp.size))
    if amp.ndim != 2 or amp.shape[0] != n or not np.all(np.isfinite(amp)) or np.any(amp < 0.0):
        raise ValueError(f"harmonic_g must be non-negative finite levels (g), one per harmonic or (N, H), "
                         f"got {harmonic_g!r}")
    f_tone = (np.arange(1, amp.shape[1] + 1)[None, :] * n_blades * rpm[:, None] / 60.0)   # (N, H)
    if amp.shape[1] and np.any(f_tone[amp > 0.0] >= fs / 2.0):
        raise ValueError(f"the rotor harmonics reach {float(np.max(f_tone)):g} Hz, above fs/2 = {fs / 2:g} Hz")
    bb = _per_system("broadband_g_rms", broadband_g_rms, n)
    lo, hi = _band("broadband_band_hz", broadband_band_hz, fs)
    one_rev = _per_system("one_per_rev_g", one_per_rev_g, n)
    low = _per_system("low_band_g_rms", low_band_g_rms, n)
    low_band = _band("low_band_hz", low_band_hz, fs)

    t = np.arange(n_samples) / fs
    out = np.zeros((n, n_samples))
    if amp.shape[1]:
        h = np.arange(amp.shape[1], dtype=np.uint64)
        phase = 2.0 * math.pi * rng.uniform(keys[:, None], ep[:, None], STREAM_VIBRATION, h[None, :])   # (N, H)
        for k in range(amp.shape[1]):                    # a loop over harmonics (a handful), not systems
            out += (amp[:, k:k + 1] * G) * np.sin(2.0 * math.pi * f_tone[:, k:k + 1] * t[None, :]
                                                  + phase[:, k:k + 1])
    if np.any(bb > 0.0):
        sos, gain = _broadband_scale(fs, (lo, hi))
        burn = int(round(BROADBAND_BURN_IN_S * fs))
        # counters 0..H-1 are the phases; the noise samples start at 1024 (room for harmonics)
        c = np.uint64(1024) + np.arange(burn + n_samples, dtype=np.uint64)
        white = rng.normal(keys[:, None], ep[:, None], STREAM_VIBRATION, c[None, :])
        noise = signal.sosfilt(sos, white, axis=-1)[:, burn:]
        out += (bb * G * gain)[:, None] * noise
    if np.any(one_rev > 0.0):
        phase = 2.0 * math.pi * rng.uniform(keys, ep, STREAM_VIBRATION, np.uint64(_ONE_REV_COUNTER))
        out += (one_rev * G)[:, None] * np.sin(2.0 * math.pi * (rpm / 60.0)[:, None] * t[None, :] + phase[:, None])
    if np.any(low > 0.0):
        out += _noise_band(keys, ep, _LOW_BAND_COUNTER, n_samples, fs, low_band, low)
    return out


_VIB_DEFAULTS = {"n_blades": DEFAULT_N_BLADES, "rotor_rpm": DEFAULT_ROTOR_RPM, "harmonic_g": DEFAULT_HARMONIC_G,
                 "broadband_g_rms": DEFAULT_BROADBAND_G_RMS, "broadband_band_hz": DEFAULT_BROADBAND_BAND_HZ,
                 "one_per_rev_g": 0.0, "low_band_g_rms": 0.0, "low_band_hz": (0.5, 5.0)}


# ------------------------------------------------------------------------------ the device at ride speeds
#: The MR device's make_params arguments that a device preset may set.
DEVICE_ARGS = ("mr_viscous", "mr_offstate_yield_N")
#: Off-state yield stress over on-state yield stress of an MR fluid: "from less than 0.1 kPa to roughly 100 kPa"
#: (Gavin, Hoagg & Dobossy 2001; docs/SOURCES.md section 3a).
MR_OFF_ON_YIELD_RATIO = 0.1 / 100.0
#: Device presets for the ride task (docs/MODEL.md, "The device at ride speeds").  ``ideal``: today's model, no
#: off-state yield, c0 = 300 N s/m (sized from crash speeds).  ``mr-yield``: the same c0 with the off-state yield
#: of the fluid, the on-state capacity (15 kN) times the off/on yield-stress ratio, 15 N (an upper bound: the
#: source gives "less than" 0.1 kPa; seal friction, not retrieved, would add to it).
DEVICE_PRESETS = {
    "ideal": {"mr_viscous": 300.0, "mr_offstate_yield_N": 0.0},
    "mr-yield": {"mr_viscous": 300.0, "mr_offstate_yield_N": 15.0e3 * MR_OFF_ON_YIELD_RATIO},
}
#: Why each device preset has its values (the basis column of docs/MODEL.md's preset table, which
#: ``python -m crashseat_env.reports.ride_results --model-tables`` writes).
DEVICE_PRESET_BASIS = {
    "ideal": "today's model: c0 sized from crash speeds (1–3 kN at 6–9 m/s), no yield",
    "mr-yield": "the fluid's field-off yield stress: below 0.1 kPa against about 100 kPa on, so 15 kN × 10⁻³ (an "
                "upper bound on the fluid's part; seal friction would add to it)",
}


def device_params(device) -> dict:
    """The make_params overrides of a device: None (the model's defaults: none), a preset name of
    :data:`DEVICE_PRESETS`, or a dict of :data:`DEVICE_ARGS` (``{"preset": NAME, ...}`` starts from a preset)."""
    if device is None:
        return {}
    if isinstance(device, str):
        device = {"preset": device}
    if not isinstance(device, dict):
        raise ValueError(f"device must be None, a preset name ({', '.join(DEVICE_PRESETS)}) or a dict of "
                         f"{', '.join(DEVICE_ARGS)}, got {device!r}")
    out = {}
    name = device.get("preset")
    if name is not None:
        if name not in DEVICE_PRESETS:
            raise ValueError(f"unknown device preset {name!r}; valid: {', '.join(DEVICE_PRESETS)}")
        out.update(DEVICE_PRESETS[name])
    unknown = sorted(set(device) - set(DEVICE_ARGS) - {"preset"})
    if unknown:
        raise ValueError(f"unknown device key(s) {unknown}; valid: preset, {', '.join(DEVICE_ARGS)}")
    for k in DEVICE_ARGS:
        if k in device:
            out[k] = finite_number(k, device[k], non_negative=True)
    return out


# ------------------------------------------------------------------------------ the seat suspension
def _suspension_linear(params, model=None, rows=None):
    """The linear model within the ride travel (the suspension's spring in it, the absorber free: MR at 0 N, its
    viscous term kept), of every system of ``params``: (A (N, 12, 12), b (N, 12)) of the mechanical states
    (positions, velocities) and the floor acceleration's input.  With ``model`` (a built
    :class:`~crashseat_env.physics.dynamics.SimModel`, ``params`` then unused), of its systems ``rows`` (default all),
    from the model's own leg and device constants, without building another model."""
    # imported here: the ride metrics alone need no simulator
    from . import dynamics as dyn
    if model is None:
        model = dyn.build_model(params)
        p, k0, c0, visc = model.params, model.leg_k0, model.leg_c0, model.mr_viscous
    else:
        rows = np.arange(model.n) if rows is None else np.atleast_1d(np.asarray(rows, dtype=np.intp))
        p, k0, c0, visc = model.params.select(rows), model.leg_k0[rows], model.leg_c0[rows], model.mr_viscous[rows]
    A, B = dyn.linear_system(p, k0, c0, visc, False, ride=True)
    m = 2 * dyn.NDOF
    return A[:, :m, :m], B[:, :m, 0]


def _stiffness(params, model=None, rows=None) -> np.ndarray:
    """The suspension stiffness (N/m) of the systems :func:`_suspension_linear` takes."""
    k = np.asarray((params if model is None else model.params).suspension_stiffness_N_per_m)
    return k if model is None or rows is None else k[np.atleast_1d(np.asarray(rows, dtype=np.intp))]


def suspension_modes(params, *, model=None, rows=None) -> dict:
    """The flight suspension's mode of each system of ``params`` (a :class:`~crashseat_env.physics.params.SimParams`),
    from the eigenvalues of the linear model within the ride travel (MR at 0 N, its viscous term kept; the leg
    linearised at 1 g): its undamped and damped natural frequencies (Hz) and damping ratio, each (N,), those of
    the lowest oscillatory mode.  Without a spring (stiffness 0) the seat has no mode of its own: NaN.  With
    ``model`` (``params`` None): of the built model's systems ``rows`` (default all)."""
    A, _ = _suspension_linear(params, model, rows)
    stiffness = _stiffness(params, model, rows)
    lam = np.linalg.eigvals(A)                                    # (N, 12)
    lam = np.where(lam.imag > 1e-9, lam, np.nan + 0j)             # one of each oscillatory pair
    i = np.nanargmin(np.abs(lam), axis=1)
    low = lam[np.arange(lam.shape[0]), i]
    has = stiffness > 0
    wn = np.abs(low)
    return {"f_n_hz": np.where(has, wn / (2 * math.pi), np.nan),
            "f_d_hz": np.where(has, low.imag / (2 * math.pi), np.nan),
            "zeta": np.where(has, -low.real / wn, np.nan)}


#: The start-up transient's share left when a ride record starts (:func:`settle_time_s`): 2 %.
SETTLE_FRACTION = 0.02


@functools.lru_cache(maxsize=None)
def wk_decay_rate() -> float:
    """The slowest decay rate (1/s) of the W_k filter's own start-up: min over its analogue poles of -Re(p)
    (the 0.4 Hz band-limiting high pass, zeta w = w1 / (2 Q1) = 1.78 /s); a constant, computed once (the ride
    task's settling reads it at every reset)."""
    rates = []
    for _, a, _ in _sections():
        rates.extend(-np.roots(np.trim_zeros(np.array(a, dtype=float), "f")).real)
    return float(min(rates))


def settle_time_s(params, fraction: float = SETTLE_FRACTION, *, weighting: bool = True, model=None,
                  rows=None, strict: bool = True) -> np.ndarray:
    """Seconds after the 1 g start at which the start-up transient has decayed to ``fraction`` (2 %) of its
    initial amplitude, per system of ``params`` (N,): ``ln(1/fraction) / (zeta w_n)`` of the suspension's
    mode (:func:`suspension_modes`: the lowest oscillatory mode of the linear model within the ride travel, the
    device at 0 N with its viscous term), and with ``weighting`` (default) at least the W_k filter's own
    start-up, ``ln(1/fraction) / ``:func:`wk_decay_rate`, since the metrics are taken on the weighted signal
    from a filter started at rest.  2 % gives ``ln(50) / (zeta w_n)``.

    The linear mode ignores an off-state yield (friction), which only shortens the decay (to a stop), so the
    time is an upper bound there.  A system without a spring has no mode: ``ValueError``, or with ``strict``
    False the W_k filter's time alone (0 without ``weighting``).  With ``model`` (``params`` None): of the built
    model's systems ``rows`` (default all; the ride task's per-episode settling, ``ride_settle_s="auto"``)."""
    frac = finite_number("fraction", fraction, strictly_positive=True)
    if frac >= 1.0:
        raise ValueError(f"fraction must be in (0, 1), got {fraction!r}")
    modes = suspension_modes(params, model=model, rows=rows)
    rate = modes["zeta"] * 2.0 * math.pi * modes["f_n_hz"]
    no_mode = ~np.isfinite(rate) | (rate <= 0.0)
    if strict and np.any(no_mode):
        i = int(np.argmax(no_mode))
        stiffness = _stiffness(params, model, rows)
        raise ValueError(f"system {i} has no damped suspension mode (suspension_stiffness_N_per_m = "
                         f"{float(stiffness[i])!r}); its settling time is undefined")
    with np.errstate(divide="ignore", invalid="ignore"):
        t = np.where(no_mode, 0.0, math.log(1.0 / frac) / np.where(no_mode, 1.0, rate))
    if weighting:
        t = np.maximum(t, math.log(1.0 / frac) / wk_decay_rate())
    return t


def suspension_transmissibility(params, freq_hz) -> np.ndarray:
    """The seat's absolute vertical acceleration over the floor's, |H(f)| (N, F), of the linear model within the
    ride travel (:func:`suspension_modes`' model) at frequencies ``freq_hz`` (F,): a rigid seat is 1."""
    from . import dynamics as dyn
    A, b = _suspension_linear(params)
    f = np.atleast_1d(np.asarray(freq_hz, dtype=float))
    if f.ndim != 1 or not np.all(np.isfinite(f)) or np.any(f <= 0):
        raise ValueError(f"freq_hz must be positive finite frequencies, got {freq_hz!r}")
    n, m = b.shape
    vs = dyn.NDOF + dyn.SEAT
    out = np.empty((n, f.size))
    eye = np.eye(m)
    for j, fj in enumerate(f):                    # a loop over frequencies, not systems
        s = 2j * math.pi * fj
        x = np.linalg.solve(s * eye[None] - A, b[..., None])[..., 0]     # (N, 12) per unit floor acceleration
        # the seat's absolute acceleration: the floor's plus its relative one, A[vs] x + b[vs] (b[vs] = -1)
        out[:, j] = np.abs(np.einsum("ni,ni->n", A[:, vs], x) + b[:, vs] + 1.0)
    return out


def _transmissibility_modal(params, freq_hz) -> np.ndarray:
    """:func:`suspension_transmissibility` through the modal decomposition A = V diag(lam) V^-1, every frequency
    at once ((N, F); equal to it to rounding, tests/test_ride.py)."""
    from . import dynamics as dyn
    A, b = _suspension_linear(params)
    f = np.atleast_1d(np.asarray(freq_hz, dtype=float))
    lam, V = np.linalg.eig(A)                                    # (N, 12), (N, 12, 12)
    vs = dyn.NDOF + dyn.SEAT
    beta = np.linalg.solve(V, b[..., None].astype(complex))[..., 0]          # V^-1 b, (N, 12)
    row = np.einsum("ni,nij->nj", A[:, vs].astype(complex), V)               # A[vs] V, (N, 12)
    s = 2j * math.pi * f
    resp = np.einsum("nj,nf j->nf".replace(" ", ""), row * beta, 1.0 / (s[None, :, None] - lam[:, None, :]))
    return np.abs(resp + b[:, vs][:, None] + 1.0)


def tone_seat_transmissibility(params, n_blades: int = DEFAULT_N_BLADES, rotor_rpm: float = DEFAULT_ROTOR_RPM,
                               harmonic_g=DEFAULT_HARMONIC_G) -> np.ndarray:
    """SEAT % (100 a_w(seat) / a_w(floor), W_k weighted) of the rotor tones alone (N, 2N, 3N/rev at
    ``harmonic_g``, no broadband), from the linear frequency response: (N,), per system of ``params``."""
    amp = np.asarray(harmonic_g, dtype=float)
    f = np.arange(1, amp.size + 1) * n_blades * rotor_rpm / 60.0
    w = np.abs(wk_response(f))
    h = suspension_transmissibility(params, f)
    return 100.0 * np.sqrt(np.sum((w * amp * h) ** 2, axis=1) / np.sum((w * amp) ** 2))


def floor_spectrum(vibration=None, fs: float = 1000.0, freq_hz=None) -> dict:
    """The expected floor-acceleration spectrum of :func:`rotor_vibration` with arguments ``vibration`` (a dict,
    e.g. ``{"preset": "helicopter"}``; None: the defaults), as generated at ``fs``: the tones as
    ``{"tone_hz": (K,), "tone_ms": (K,)}`` (each tone's mean square, (A g)^2 / 2, m^2/s^4) and the random parts as a
    one-sided PSD ``psd`` (m^2/s^4/Hz) on ``freq_hz`` (default: 6000 log-spaced points, 0.05 Hz to fs/2).  The PSD is
    that of the generator's own digital band passes, so its integral is each part's set mean square."""
    kw = dict(vibration or {})
    if "time_history" in kw and kw["time_history"] is not None:
        raise ValueError("floor_spectrum needs a synthetic vibration; a time_history has no set spectrum")
    name = kw.pop("preset", None)
    if name is not None:
        kw = {**vibration_preset(name), **kw}
    unknown = sorted(set(kw) - set(_VIB_DEFAULTS))
    if unknown:
        raise ValueError(f"unknown vibration key(s) {unknown}; valid: {', '.join(VIBRATION_ARGS)}")
    a = {**_VIB_DEFAULTS, **kw}
    fs = _check_fs(fs)
    f = np.geomspace(0.05, fs / 2.0 * 0.999, 6000) if freq_hz is None else np.asarray(freq_hz, dtype=float)
    rev = float(a["rotor_rpm"]) / 60.0
    amps = list(np.atleast_1d(np.asarray(a["harmonic_g"], dtype=float)))
    tone_hz = [(k + 1) * int(a["n_blades"]) * rev for k in range(len(amps))]
    if float(a["one_per_rev_g"]) > 0.0:
        tone_hz.append(rev)
        amps.append(float(a["one_per_rev_g"]))
    psd = np.zeros_like(f)
    for level, band in ((a["broadband_g_rms"], a["broadband_band_hz"]), (a["low_band_g_rms"], a["low_band_hz"])):
        if float(level) > 0.0:
            sos, gain = _broadband_scale(fs, tuple(float(x) for x in band))
            _, h = signal.sosfreqz(sos, worN=f, fs=fs)
            psd += (float(level) * G * gain) ** 2 * np.abs(h) ** 2 * 2.0 / fs
    return {"freq_hz": f, "psd": psd, "tone_hz": np.array(tone_hz),
            "tone_ms": (np.array(amps) * G) ** 2 / 2.0}


def linear_ride_aw(params, vibration=None, fs: float = 1000.0) -> dict:
    """The expected steady-state ride metrics of the linear suspension of each system of ``params`` (the device
    at 0 N with its viscous term ``mr_viscous``, no off-state yield: :func:`suspension_transmissibility`'s model)
    on the floor spectrum of ``vibration`` (:func:`floor_spectrum`), W_k weighted by the digital filter at ``fs``
    as the measurements are: ``seat_aw`` and ``floor_aw`` (m/s^2) and ``seat_pct`` (SEAT %), each (N,).  Exact for
    that linear model in steady state (no settling), whatever its damping; a passive damper of constant c is this
    model with ``mr_viscous = c``."""
    spec = floor_spectrum(vibration, fs)
    f, psd = spec["freq_hz"], spec["psd"]
    w2 = np.abs(wk_digital_response(f, fs)) ** 2
    h2 = _transmissibility_modal(params, f) ** 2                          # (N, F)
    seat = np.trapezoid(psd * w2 * h2, f, axis=1)
    floor = float(np.trapezoid(psd * w2, f))
    if spec["tone_hz"].size:
        wt2 = np.abs(wk_digital_response(spec["tone_hz"], fs)) ** 2
        ht2 = _transmissibility_modal(params, spec["tone_hz"]) ** 2
        seat = seat + np.sum(spec["tone_ms"] * wt2 * ht2, axis=1)
        floor = floor + float(np.sum(spec["tone_ms"] * wt2))
    seat_aw = np.sqrt(seat)
    return {"seat_aw": seat_aw, "floor_aw": np.full(seat_aw.shape, math.sqrt(floor)),
            "seat_pct": 100.0 * seat_aw / math.sqrt(floor)}


#: The passive damping constants :func:`best_passive_damper` scans (N s/m): 0 and 10 N s/m to 20 kN s/m, log-spaced.
PASSIVE_SCAN_NS_PER_M = tuple([0.0] + [float(x) for x in np.round(np.geomspace(10.0, 20e3, 34), 1)])


def best_passive_damper(occupants=("5F", "50M", "95M"), equipment_kg=(0.0, 20.0), vibration=None,
                        c_grid=PASSIVE_SCAN_NS_PER_M, **params_kw) -> dict:
    """The best passive seat for a spring and spectrum: a 1-D scan of a constant damping coefficient c (N s/m,
    ``c_grid``) in parallel with the suspension's spring, scored by the mean over the occupant x equipment grid of
    the expected steady-state seat a_w (:func:`linear_ride_aw`).  ``params_kw`` go to
    :func:`~crashseat_env.physics.params.make_params` (default: the suggested 16 kN/m spring, 40 mm travel).  Returns
    ``{"c_Ns_per_m": best c, "seat_aw": its mean a_w, "scan": [(c, mean a_w, mean SEAT %), ...]}``; the
    best c is refined by a golden-section search on log c between its grid neighbours."""
    from .params import SUGGESTED_SUSPENSION_STIFFNESS_N_PER_M, make_params

    grid = sorted(float(c) for c in c_grid)
    if not grid or any(not math.isfinite(c) or c < 0 for c in grid):
        raise ValueError(f"c_grid must be non-negative finite damping values, got {c_grid!r}")
    occ = [o for o in occupants for _ in equipment_kg]
    eq = [float(e) for _ in occupants for e in equipment_kg]
    kw = {"suspension_stiffness_N_per_m": SUGGESTED_SUSPENSION_STIFFNESS_N_PER_M, **params_kw}
    kw.pop("mr_viscous", None)

    def score(c):
        p = make_params(occupant=occ, equipment_kg=eq, pulse="paper", absorber="mrea", mr_viscous=c, **kw)
        r = linear_ride_aw(p, vibration)
        return float(np.mean(r["seat_aw"])), float(np.mean(r["seat_pct"]))

    scan = [(c, *score(c)) for c in grid]
    i = int(np.argmin([s[1] for s in scan]))
    best_c, best_aw = scan[i][0], scan[i][1]
    lo = grid[max(i - 1, 0)]
    hi = grid[min(i + 1, len(grid) - 1)]
    if lo > 0 and hi > lo:                       # refine on log c between the neighbours
        a, b = math.log(lo), math.log(hi)
        g = (math.sqrt(5.0) - 1.0) / 2.0
        for _ in range(12):                      # 0.618^12: 0.3 % of the log interval
            x1, x2 = b - g * (b - a), a + g * (b - a)
            if score(math.exp(x1))[0] < score(math.exp(x2))[0]:
                b = x2
            else:
                a = x1
        c_ref = math.exp(0.5 * (a + b))
        aw_ref = score(c_ref)[0]
        if aw_ref < best_aw:
            best_c, best_aw = c_ref, aw_ref
    return {"c_Ns_per_m": best_c, "seat_aw": best_aw, "scan": scan}


def suspension_sensitivity(stiffnesses_N_per_m=(0.0, 8e3, 16e3, 32e3, 63e3), occupant="50M", pulse="paper",
                           absorber="passive", force_N=None, **params_kw) -> list[dict]:
    """The sensitivity of ride and crash to the suspension's stiffness (docs/MODEL.md, "Seat suspension for
    flight"): one row per stiffness with the natural frequency and damping of the suspension mode (MREA at
    0 N, its viscous term kept), the spring's static deflection preload / k, |H| at the 4/rev tone, the tones'
    SEAT % (W_k), and, on the crash ``pulse`` with ``absorber`` (at ``force_N`` for an MREA), the peak lumbar
    load, its change against stiffness 0 and the maximum stroke.  Stiffness 0 is the crash-only seat, held on
    the floor by its absorber in flight (it sticks): |H| = 1 and SEAT % = 100 at the seat.  ``params_kw`` go to
    :func:`~crashseat_env.physics.params.make_params` (e.g. ``suspension_travel_m``)."""
    from . import dynamics as dyn
    from . import params as P
    from . import rollout as ro
    ks = [float(k) for k in stiffnesses_N_per_m]
    if not ks or any(not math.isfinite(k) or k < 0 for k in ks):
        raise ValueError(f"stiffnesses_N_per_m must be non-negative finite values, got {stiffnesses_N_per_m!r}")
    p = P.make_params(occupant=occupant, pulse=pulse, absorber="mrea", suspension_stiffness_N_per_m=ks,
                      **params_kw)
    ks_all = [0.0] + ks                           # the crash-only reference first
    p_crash = P.make_params(occupant=occupant, pulse=pulse, absorber=absorber, suspension_stiffness_N_per_m=ks_all,
                            **params_kw)
    r = ro.rollout(p_crash, force_N=force_N)
    lumbar, stroke = r.summary.peak_lumbar_N, r.summary.stroke_max_m
    modes = suspension_modes(p)
    f4 = DEFAULT_N_BLADES * DEFAULT_ROTOR_RPM / 60.0
    h4 = suspension_transmissibility(p, [f4])[:, 0]
    seat = tone_seat_transmissibility(p)
    _, preload, _ = dyn.suspension_forces(dyn.build_model(p))
    rows = []
    for i, k in enumerate(ks):
        rows.append({
            "k_N_per_m": k,
            "f_n_hz": float(modes["f_n_hz"][i]),
            "zeta": float(modes["zeta"][i]),
            "static_deflection_mm": float(1e3 * preload[i] / k) if k > 0 else float("nan"),
            "H_4rev": float(h4[i]) if k > 0 else 1.0,
            "seat_pct_tones": float(seat[i]) if k > 0 else 100.0,
            "peak_lumbar_N": float(lumbar[i + 1]),
            "lumbar_change_pct": float(100.0 * (lumbar[i + 1] / lumbar[0] - 1.0)),
            "stroke_max_mm": float(1e3 * stroke[i + 1]),
        })
    return rows


def format_sensitivity(rows) -> str:
    """:func:`suspension_sensitivity`'s rows as a Markdown table."""
    head = ("| k (kN/m) | f_n (Hz) | ζ | preload/k (mm) | \\|H\\| at 4/rev | tones' SEAT % | peak lumbar (N) "
            "| change | max stroke (mm) |\n|---|---|---|---|---|---|---|---|---|")
    lines = [head]
    for r in rows:
        ride = (f"{r['f_n_hz']:.2f} | {r['zeta']:.2f} | {r['static_deflection_mm']:.0f}" if r["k_N_per_m"] > 0
                else "– | – | –")
        lines.append(f"| {r['k_N_per_m'] / 1e3:g} | {ride} | {r['H_4rev']:.3f} | {r['seat_pct_tones']:.1f} | "
                     f"{r['peak_lumbar_N']:.0f} | {r['lumbar_change_pct']:+.1f} % | {r['stroke_max_mm']:.0f} |")
    return "\n".join(lines)
