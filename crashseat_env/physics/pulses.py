"""Crash pulses: the floor's vertical deceleration time history.

This module owns the pulse shapes (symmetric triangle, half-sine, trapezoid,
user time histories), the named pulses of ARL-TR-6892 and the conversions
between peak, duration and velocity change.  Every pulse is stored as an
acceleration table on a uniform time grid, so that a batch of different pulses
is one ``(N, K)`` array evaluated in O(N) per call (see :func:`pulse_accel`).

Sign convention: the returned acceleration is the floor's *upward*
acceleration in m/s^2 (a deceleration of a floor moving down).  The floor
moves down at ``dv_mps`` at t = 0 and is at rest once the pulse is over, so
``dv_mps`` is the integral of the acceleration.
"""
from __future__ import annotations

import csv
import math
from dataclasses import dataclass
from pathlib import Path

import numpy as np

from crashseat_env.common.checks import did_you_mean, finite_number

G = 9.80665  # standard gravity, m/s^2
FT = 0.3048  # m per ft

#: Samples used for curved shapes (half-sine) and user histories.
CURVE_SAMPLES = 257


@dataclass(frozen=True)
class Pulse:
    """One crash pulse as a uniform acceleration table.

    ``accel_mps2[k]`` is the floor's upward acceleration at ``k * table_dt_s``;
    the last entry is 0 and the pulse is 0 after the table.
    """

    name: str
    shape: str
    accel_mps2: np.ndarray
    table_dt_s: float
    dv_mps: float
    peak_g: float
    duration_s: float

    @property
    def dv_ftps(self) -> float:
        return self.dv_mps / FT


def _check_positive(name: str, value) -> float:
    return finite_number(name, value, strictly_positive=True)


def _resolve_two_of_three(peak_g, duration_s, dv_mps, area_factor: float):
    """Return (peak_g, duration_s, dv_mps) from any two; dv = area_factor*peak*g*T."""
    given = [x is not None for x in (peak_g, duration_s, dv_mps)]
    if sum(given) != 2:
        raise ValueError(
            "give exactly two of peak_g, duration_s, dv_mps; got "
            f"peak_g={peak_g!r}, duration_s={duration_s!r}, dv_mps={dv_mps!r}"
        )
    if peak_g is None:
        T = _check_positive("duration_s", duration_s)
        dv = _check_positive("dv_mps", dv_mps)
        peak_g = dv / (area_factor * G * T)
    elif duration_s is None:
        peak_g = _check_positive("peak_g", peak_g)
        dv = _check_positive("dv_mps", dv_mps)
        duration_s = dv / (area_factor * G * peak_g)
    else:
        peak_g = _check_positive("peak_g", peak_g)
        duration_s = _check_positive("duration_s", duration_s)
        dv_mps = area_factor * G * peak_g * duration_s
    return float(peak_g), float(duration_s), float(dv_mps if dv_mps is not None else area_factor * G * peak_g * duration_s)


def triangle(peak_g=None, duration_s=None, dv_mps=None, name="triangle") -> Pulse:
    """Symmetric triangular pulse (report fig. 7) from any two of peak, duration, dv."""
    peak_g, duration_s, dv = _resolve_two_of_three(peak_g, duration_s, dv_mps, 0.5)
    a = np.array([0.0, peak_g * G, 0.0])
    return Pulse(name, "triangle", a, duration_s / 2.0, dv, peak_g, duration_s)


def half_sine(peak_g=None, duration_s=None, dv_mps=None, name="half_sine") -> Pulse:
    """Half-sine pulse a = A sin(pi t / T); dv = 2 A T / pi."""
    peak_g, duration_s, dv = _resolve_two_of_three(peak_g, duration_s, dv_mps, 2.0 / math.pi)
    t = np.linspace(0.0, duration_s, CURVE_SAMPLES)
    a = peak_g * G * np.sin(np.pi * t / duration_s)
    a[-1] = 0.0
    dv_table = float(np.trapezoid(a, t))
    return Pulse(name, "half_sine", a, duration_s / (CURVE_SAMPLES - 1), dv_table, peak_g, duration_s)


def trapezoid(peak_g=None, duration_s=None, dv_mps=None, rise_fraction=0.25, name="trapezoid") -> Pulse:
    """Symmetric trapezoid: linear rise over ``rise_fraction*T``, plateau, linear fall."""
    rf = _check_positive("rise_fraction", rise_fraction)
    if rf > 0.5:
        raise ValueError(f"rise_fraction must be in (0, 0.5], got {rise_fraction!r}")
    peak_g, duration_s, dv = _resolve_two_of_three(peak_g, duration_s, dv_mps, 1.0 - rf)
    # uniform grid with knots at multiples of rise time when possible
    n_rise = max(1, round(rf * 64))
    n_total = max(2 * n_rise, round(n_rise / rf))
    t = np.linspace(0.0, duration_s, n_total + 1)
    t_r = rf * duration_s
    a = peak_g * G * np.clip(np.minimum(t, duration_s - t) / t_r, 0.0, 1.0)
    a[-1] = 0.0
    dv_table = float(np.trapezoid(a, t))
    return Pulse(name, "trapezoid", a, duration_s / n_total, dv_table, peak_g, duration_s)


def from_samples(t_s, accel_mps2, name="user", dt_s: float | None = None) -> Pulse:
    """A user acceleration history (upward floor acceleration, m/s^2), resampled uniformly.

    ``t_s`` must be strictly increasing, finite and start at >= 0; accelerations
    must be finite.  The history is resampled linearly onto ``dt_s`` (default:
    the smallest sample spacing, at least 1e-5 s) and closed with a zero.
    """
    t = np.asarray(t_s, dtype=float).ravel()
    a = np.asarray(accel_mps2, dtype=float).ravel()
    if t.size < 2 or a.size != t.size:
        raise ValueError(
            f"pulse history {name!r} needs at least 2 samples of equal length (t has {t.size}, a has {a.size})"
        )
    if not np.all(np.isfinite(t)) or not np.all(np.isfinite(a)):
        raise ValueError(f"pulse history {name!r} contains NaN or inf")
    if t[0] < 0.0:
        raise ValueError(f"pulse history {name!r} starts at negative time t={t[0]!r}")
    if np.any(np.diff(t) <= 0.0):
        k = int(np.argmax(np.diff(t) <= 0.0))
        raise ValueError(f"pulse history {name!r} times must be strictly increasing (t[{k}]={t[k]!r}, t[{k+1}]={t[k+1]!r})")
    if dt_s is None:
        dt_s = max(float(np.min(np.diff(t))), 1e-5)
    dt_s = _check_positive("dt_s", dt_s)
    t_end = float(t[-1])
    n = int(math.ceil(t_end / dt_s)) + 1
    if n > 200_000:
        raise ValueError(f"pulse history {name!r} would need {n} samples at dt_s={dt_s}; give a coarser dt_s")
    grid = np.arange(n + 1) * dt_s
    table = np.interp(grid, t, a, left=0.0, right=0.0)
    table[-1] = 0.0
    dv = float(np.trapezoid(table, grid))
    peak = float(np.max(np.abs(table))) / G
    return Pulse(name, "samples", table, dt_s, dv, peak, float(grid[-1]))


#: The most data rows a pulse CSV may hold (a crash pulse sampled at 10 kHz for 100 s).
MAX_CSV_ROWS = 1_000_000
_TIME_UNITS = {"s": 1.0, "ms": 1e-3}
_ACCEL_UNITS = {"mps2": 1.0, "m/s^2": 1.0, "m/s2": 1.0, "g": G}


def _header_unit(cell: str, units: dict, bare: tuple) -> float | None:
    """The scale of a header cell naming its unit (``t_ms``, ``accel (g)``, ``a [m/s^2]``), or None."""
    c = cell.strip().lower()
    if c in bare:
        return 1.0
    for unit, scale in units.items():
        if c == unit or c.endswith("_" + unit) or c.endswith(f"({unit})") or c.endswith(f"[{unit}]"):
            return scale
    return None


def _is_number(cell: str) -> bool:
    try:
        float(cell)
    except ValueError:
        return False
    return True


def from_csv(path, name=None, dt_s: float | None = None) -> Pulse:
    """Read a CSV of ``t, accel`` rows: time in s and acceleration in m/s^2 unless a header names the units
    (``t_s`` / ``t_ms``, ``a_mps2`` / ``a_g``, or ``(unit)`` / ``[unit]`` suffixes).

    A first row is a header only when none of its cells is a number; a header whose units cannot be read is an
    error, as is a file of more than :data:`MAX_CSV_ROWS` rows.  A UTF-8 byte-order mark is ignored."""
    p = Path(path)
    if not p.is_file():
        raise ValueError(f"pulse CSV {str(path)!r} does not exist")
    t_scale, a_scale = 1.0, 1.0
    rows = []
    try:
        with p.open(newline="", encoding="utf-8-sig") as fh:
            for i, row in enumerate(csv.reader(fh)):
                if not row or all(not c.strip() for c in row):
                    continue
                if not rows and i == 0 and len(row) >= 2 and not any(_is_number(c) for c in row):
                    t_unit = _header_unit(row[0], _TIME_UNITS, ("t", "time")) if row else None
                    a_unit = (_header_unit(row[1], _ACCEL_UNITS, ("a", "accel", "acceleration"))
                              if len(row) > 1 else None)
                    if t_unit is None or a_unit is None:
                        raise ValueError(f"pulse CSV {str(path)!r}: cannot tell the units from the header {row!r}; "
                                         "name the columns t_s or t_ms, and a_mps2 or a_g")
                    t_scale, a_scale = t_unit, a_unit
                    continue
                if len(rows) >= MAX_CSV_ROWS:
                    raise ValueError(f"pulse CSV {str(path)!r} has more than {MAX_CSV_ROWS:,} rows")
                try:
                    rows.append((float(row[0]), float(row[1])))
                except (ValueError, IndexError):
                    raise ValueError(f"pulse CSV {str(path)!r} line {i + 1} is not two numbers: {row!r}") from None
    except (UnicodeDecodeError, csv.Error) as exc:
        raise ValueError(f"pulse CSV {str(path)!r} is not a readable text CSV ({type(exc).__name__})") from None
    if not rows:
        raise ValueError(f"pulse CSV {str(path)!r} has no data rows")
    arr = np.array(rows)
    try:
        return from_samples(arr[:, 0] * t_scale, arr[:, 1] * a_scale, name=name or p.stem, dt_s=dt_s)
    except ValueError as exc:
        raise ValueError(f"pulse CSV {str(path)!r}: {exc}") from None


#: The held-out triangles (name, peak g, sink speed ft/s) of the scoring suite ``held-out``.
HELD_OUT_TRIANGLES = (("tri40g35fps", 40.0, 35.0), ("tri45g45fps", 45.0, 45.0))


def _named():
    return {
        # Report fig. 7: Gm = 48 g, 2 tm = 54 ms -> dv = 12.71 m/s = 41.7 ft/s (the report rounds to 42).
        "paper": lambda: triangle(peak_g=48.0, duration_s=0.054, name="paper"),
        # Report section 10 sled case: 51 g, 51 ms.
        "sled": lambda: triangle(peak_g=51.0, duration_s=0.051, name="sled"),
        # A more severe sink rate at the same peak: 50 ft/s at 48 g (64.7 ms).
        "severe": lambda: triangle(peak_g=48.0, dv_mps=50.0 * FT, name="severe"),
        # A milder, longer pulse: 30 ft/s at 30 g (62.1 ms).
        "far27": lambda: triangle(peak_g=30.0, dv_mps=30.0 * FT, name="far27"),
        # The held-out scoring suite's pulses (crashseat_env.evaluation.suites), inside the training ranges.
        **{name: (lambda g=g, v=v, name=name: triangle(peak_g=g, dv_mps=v * FT, name=name))
           for name, g, v in HELD_OUT_TRIANGLES},
    }


NAMED_PULSES = tuple(_named())


def get_pulse(spec) -> Pulse:
    """A :class:`Pulse` from a name (:data:`NAMED_PULSES`: ``paper``, ``sled``, ``severe``, ``far27`` and the
    held-out ``tri40g35fps``, ``tri45g45fps``), a CSV path or a Pulse."""
    if isinstance(spec, Pulse):
        return spec
    if isinstance(spec, str):
        table = _named()
        if spec in table:
            return table[spec]()
        if spec.lower().endswith(".csv"):
            return from_csv(spec)
        raise ValueError(f"unknown pulse {spec!r}{did_you_mean(spec, NAMED_PULSES)}; valid names: "
                         f"{', '.join(NAMED_PULSES)} (or a path to a .csv)")
    raise ValueError(f"pulse must be a name, a CSV path or a Pulse, got {spec!r}")


def stack_tables(pulses) -> tuple[np.ndarray, np.ndarray]:
    """Pad the pulses' tables into one ``(N, K)`` array and their grid steps ``(N,)``."""
    k = max(p.accel_mps2.size for p in pulses) + 1
    table = np.zeros((len(pulses), k))
    for i, p in enumerate(pulses):
        table[i, : p.accel_mps2.size] = p.accel_mps2
    return table, np.array([p.table_dt_s for p in pulses], dtype=float)


def triangle_tables(peak_g: np.ndarray, dv_mps: np.ndarray) -> tuple[np.ndarray, np.ndarray, np.ndarray]:
    """A batch of symmetric triangles (peaks ``peak_g`` in g and velocity changes ``dv_mps`` in m/s, positive
    arrays (N,), not checked) in one array operation: their padded tables (N, 4), grid steps and durations (s),
    bitwise those of ``stack_tables([triangle(peak_g=g, dv_mps=v) for ...])`` and each pulse's ``duration_s``."""
    duration_s = dv_mps / (0.5 * G * peak_g)
    table = np.zeros((peak_g.size, 4))
    table[:, 1] = peak_g * G
    return table, duration_s / 2.0, duration_s


def pulse_accel(t_s: np.ndarray, table: np.ndarray, table_dt_s: np.ndarray, flat=None,
                row_offset=None) -> np.ndarray:
    """Floor upward acceleration at per-system times ``t_s`` (N,), linear between samples, 0 outside.

    ``flat`` (``table.ravel()``) and ``row_offset`` (``arange(N) * K``) may be passed precomputed
    (the simulator's hot path does).
    """
    pos = t_s / table_dt_s
    k_last = table.shape[1] - 1
    if flat is None:
        flat = np.ascontiguousarray(table).ravel()
        row_offset = np.arange(table.shape[0]) * table.shape[1]
    i0 = np.minimum(np.maximum(pos, 0.0), k_last - 1).astype(np.intp)
    frac = pos - i0
    at = i0 + row_offset
    a = flat[at] * (1.0 - frac) + flat[at + 1] * frac
    return np.where((pos >= 0) & (pos < k_last), a, 0.0)


def make_pulse(spec) -> Pulse:
    """A pulse from a name, CSV path, :class:`Pulse`, or a dict
    ``{"shape": "triangle"|"half_sine"|"trapezoid", "peak_g", "duration_s", "dv_mps" or "dv_ftps", ...}``."""
    if isinstance(spec, dict):
        d = dict(spec)
        shape = d.pop("shape", "triangle")
        for key in ("peak_g", "duration_s", "dv_mps", "dv_ftps", "rise_fraction"):
            if key in d:
                d[key] = finite_number(f"pulse parameter {key}", d[key])
        if "dv_ftps" in d:
            d["dv_mps"] = d.pop("dv_ftps") * FT
        makers = {"triangle": triangle, "half_sine": half_sine, "trapezoid": trapezoid}
        if shape not in makers:
            raise ValueError(f"unknown pulse shape {shape!r}; valid: {', '.join(makers)}")
        allowed = {"peak_g", "duration_s", "dv_mps", "name"} | ({"rise_fraction"} if shape == "trapezoid" else set())
        unknown = sorted(set(d) - allowed)
        if unknown:
            raise ValueError(f"unknown pulse parameter(s) {unknown} for shape {shape!r}; valid: {sorted(allowed)}")
        return makers[shape](**d)
    return get_pulse(spec)
