"""Model parameters: the report's tables, our documented choices, and validation.

This module owns every number of the seat-occupant model.  ``docs/MODEL.md``
describes the same numbers; the tables here are its single source.

* Tables 1, 2, 3 and 4 of ARL-TR-6892 (segment masses, element stiffness and
  damping, skyhook gains, lumbar IARV).
* The gaps the report leaves (leg geometry, seat mass, effective weight,
  end-stop, MR device, leg variants), each a named field with its source.
* :class:`SimParams`: one frozen dataclass of per-system arrays (batch axis
  N), built by :func:`make_params` from presets, continuous masses and
  overrides.  Every value is checked here, before any stepping.
"""
from __future__ import annotations

import dataclasses
import math
from dataclasses import dataclass

import numpy as np

from crashseat_env.common.checks import did_you_mean
from .pulses import G, Pulse, get_pulse, stack_tables

# ---------------------------------------------------------------- Table 1 ---
#: Segment masses (kg) of ARL-TR-6892 Table 1: head, thorax, abdomen, pelvis,
#: thigh (both), calf + foot (both).
SEGMENT_NAMES = ("head", "thorax", "abdomen", "pelvis", "thigh", "calf_foot")
OCCUPANT_PRESETS = {
    "5F": (4.30, 17.50, 1.61, 6.98, 11.83, 6.00),
    "50M": (5.10, 28.79, 2.37, 11.41, 17.23, 11.66),
    "95M": (5.68, 37.90, 2.95, 16.04, 21.65, 18.24),
}
PRESET_NAMES = tuple(OCCUPANT_PRESETS)
PRESET_MASS_KG = {k: float(sum(v)) for k, v in OCCUPANT_PRESETS.items()}  # 48.22, 76.56, 102.46

#: Lumbar IARV (N), Table 4 (933 / 1395 / 1757 lbf).
IARV_N = {"5F": 4150.0, "50M": 6205.0, "95M": 7815.0}

#: Skyhook gains of Table 3 (kept here so presets live in one module):
#: G1, G2 in N/(m/s) as printed "kN/(m/s)", d_L in m.
SKYHOOK_TABLE3 = {
    "5F": {"G1": 1000.0, "G2": 10.0, "d_L": 0.335},
    "50M": {"G1": 2000.0, "G2": 50.0, "d_L": 0.335},
    "95M": {"G1": 3000.0, "G2": 300.0, "d_L": 0.335},
}

OCCUPANT_MASS_RANGE_KG = (40.0, 130.0)

#: Share of the thigh mass m5 carried with the pelvis; the rest rides with the calf + foot
#: (docs/MODEL.md section 2; its sensitivity is in docs/VALIDATION.md).
THIGH_PELVIS_FRACTION = 1.0

#: Second lumbar limit for the 50th-percentile occupant: 14 CFR 27.562(c)(7), the FAA's civil rotorcraft
#: dynamic test, limits the pelvis-lumbar compressive load to 1500 lbf for its 170 lb (77 kg) ATD.
FAA_27_562_LUMBAR_LIMIT_N = 1500.0 * 4.4482216152605

#: DRI limits, each for its own input: MIL-S-9479 (ejection seats) drives the DRI with the seat's acceleration,
#: limit 18; STANAG 4569 / AEP-55 vol. 2 drives it with the pelvis acceleration, limit 17.7.
DRI_SEAT_LIMIT = 18.0
DRI_PELVIS_LIMIT = 17.7

# ---------------------------------------------------------------- Table 2 ---
# Linear elements (N/m, N s/m).  The table's layout is garbled; the lumbar
# damping is 4585 N s/m and the thoracic 4750 N s/m (see docs/MODEL.md).
TABLE2 = {
    "k_cervical": 310.0e3, "c_cervical": 400.0,
    "k_thoracic": 183.0e3, "c_thoracic": 4750.0,
    "k_lumbar": 162.8e3, "c_lumbar": 4585.0,
    "k_buttocks": 90.0e3, "c_buttocks": 2064.0,
    "k_boot": 300.47e3, "c_boot": 200.0,
}
#: How the Table 2 body elements (cervical, thoracic, lumbar, buttocks; not the boot, which is footwear, nor the
#: joint laws) follow the occupant's size, with lambda = occupant mass / the 50M preset's (docs/MODEL.md, "Occupant
#: size and the body elements"): ``report`` (the default) uses Table 2 for every size, as the report does;
#: ``mass`` multiplies stiffness and damping by lambda, so every size has the 50M's natural frequencies and
#: damping ratios; ``mertz`` is geometric similarity at equal density and modulus (Mertz, Irwin & Prasad 2003,
#: the scaling of injury reference values between dummy sizes): length lambda^(1/3), stiffness lambda^(1/3) and
#: damping lambda^(2/3) (the damping ratio kept).
ELEMENT_SCALINGS = {"report": (0.0, 0.0), "mass": (1.0, 1.0), "mertz": (1.0 / 3.0, 2.0 / 3.0)}
DEFAULT_ELEMENT_SCALING = "report"
SCALED_ELEMENTS = ("cervical", "thoracic", "lumbar", "buttocks")


def element_values(mass_kg: float, scaling: str = DEFAULT_ELEMENT_SCALING) -> dict:
    """The Table 2 element values (``k_*`` N/m, ``c_*`` N s/m) for an occupant of ``mass_kg`` under the element
    ``scaling`` (:data:`ELEMENT_SCALINGS`)."""
    if scaling not in ELEMENT_SCALINGS:
        raise ValueError(f"element_scaling must be one of {', '.join(ELEMENT_SCALINGS)}, got {scaling!r}")
    k_exp, c_exp = ELEMENT_SCALINGS[scaling]
    ratio = float(mass_kg) / PRESET_MASS_KG["50M"]
    out = dict(TABLE2)
    if k_exp or c_exp:
        for name in SCALED_ELEMENTS:
            out[f"k_{name}"] = TABLE2[f"k_{name}"] * ratio ** k_exp
            out[f"c_{name}"] = TABLE2[f"c_{name}"] * ratio ** c_exp
    return out


#: Table 2 joint laws (N m / rad, angle in rad; flexion positive):
#: hip flexion 53.2(exp(0.98 th)-1), hip extension 68.8 th;
#: knee flexion 95.0(exp(4.32 th)-1), knee extension 90.5(exp(2.0 |th|)-1).
HIP_FLEX = (53.2, 0.98)
HIP_EXT_LINEAR = 68.8
KNEE_FLEX = (95.0, 4.32)
KNEE_EXT = (90.5, 2.0)
TABLE2_HIP_DAMPING = 100.0   # N m s/rad
TABLE2_KNEE_DAMPING = 500.0  # N m s/rad

# ------------------------------------------------------- our leg geometry ---
#: Seated leg geometry per preset: thigh link (hip joint centre to knee joint
#: centre, m), shank link (knee to ankle, m), thigh inclination below the
#: horizontal from hip to knee at the 1 g posture (rad, negative = knee above
#: hip), knee included angle at 1 g (rad).  Sources in docs/MODEL.md.
LEG_GEOMETRY = {
    "5F": {"thigh_length_m": 0.37, "shank_length_m": 0.37},
    "50M": {"thigh_length_m": 0.43, "shank_length_m": 0.43},
    "95M": {"thigh_length_m": 0.46, "shank_length_m": 0.46},
}
DEFAULT_THIGH_ANGLE_RAD = math.radians(-10.0)
DEFAULT_KNEE_ANGLE_RAD = math.radians(110.0)

#: Named leg variants: (coupled, exact kinematics, hip damping, knee damping, foot sliding).
#: Default "coupled": exact two-link kinematics, foot held on the floor, Table 2
#: stiffness laws, and a physiological passive joint damping instead of Table
#: 2's 100/500 N m s/rad.  "sliding*": the foot slides freely (frictionless,
#: massless horizontally); "decoupled": no torsion at all (the leg carries nothing).
PHYSIOLOGICAL_HIP_DAMPING = 1.0   # N m s/rad, see docs/MODEL.md
PHYSIOLOGICAL_KNEE_DAMPING = 0.3  # N m s/rad
LEG_VARIANTS = {
    "coupled": (1.0, 1.0, PHYSIOLOGICAL_HIP_DAMPING, PHYSIOLOGICAL_KNEE_DAMPING, 0.0),
    "coupled-table2-damping": (1.0, 1.0, TABLE2_HIP_DAMPING, TABLE2_KNEE_DAMPING, 0.0),
    "small-angle": (1.0, 0.0, PHYSIOLOGICAL_HIP_DAMPING, PHYSIOLOGICAL_KNEE_DAMPING, 0.0),
    "small-angle-table2-damping": (1.0, 0.0, TABLE2_HIP_DAMPING, TABLE2_KNEE_DAMPING, 0.0),
    "sliding": (1.0, 1.0, PHYSIOLOGICAL_HIP_DAMPING, PHYSIOLOGICAL_KNEE_DAMPING, 1.0),
    "sliding-table2-damping": (1.0, 1.0, TABLE2_HIP_DAMPING, TABLE2_KNEE_DAMPING, 1.0),
    "decoupled": (0.0, 1.0, 0.0, 0.0, 0.0),
}
LEG_NAMES = tuple(LEG_VARIANTS)
DEFAULT_LEG = "coupled"

# ----------------------------------------------------- seat and absorbers ---
DEFAULT_SEAT_MASS_KG = 20.0          # stroking bucket, see docs/MODEL.md
STROKE_LIMIT_M = 0.381               # 15 in (report section 10)
END_STOP_STIFFNESS_N_PER_M = 5.0e6   # stiff stop, ~1 cm at 50 kN
END_STOP_DAMPING_NS_PER_M = 5.0e3
LIMIT_LOAD_G = 14.5                  # report eq. 4
EFFECTIVE_OCCUPANT_FRACTION = 0.8    # W_eff = seat + 0.8 occupant + equipment
FLEA_SIZING_OCCUPANT = "50M"
MR_MAX_FORCE_N = 15.0e3              # report: saturation block at 15 kN
MR_VISCOUS_NS_PER_M = 300.0          # off-state viscous term, see docs/MODEL.md
MR_LAG_S = 0.0                       # first-order lag of the yield force (0 = ideal)
#: Off-state yield force (N): the least Coulomb (yield) force the MREA delivers at 0 command, the field-off yield
#: stress of the fluid (and seal friction).  0 by default, so the crash task is what it was; the ride task's
#: device presets choose a sourced value (crashseat_env.physics.ride.DEVICE_PRESETS; docs/MODEL.md, "The device at ride
#: speeds").
MR_OFFSTATE_YIELD_N = 0.0

# ------------------------------------------------- flight suspension ---
#: Seat suspension for flight (docs/MODEL.md, "Seat suspension for flight"): a linear spring between seat
#: and floor in parallel with the absorber, preloaded to carry ``SUSPENSION_PRELOAD_FRACTION`` of the static
#: weight at the ride position (stroke 0), linear over the ride travel below it and held at its value there over
#: the rest of the crash stroke.  Off by default (stiffness 0): the crash-only model is unchanged.
SUSPENSION_STIFFNESS_N_PER_M = 0.0
SUSPENSION_TRAVEL_M = 0.04           # ride travel below the ride position (+-40 mm class seat-suspension stroke)
SUSPENSION_PRELOAD_FRACTION = 1.0    # share of the static weight the spring carries at the ride position
#: A ride setting the documentation suggests: f_n about 2 Hz for the 50M occupant on the 20 kg seat.
SUGGESTED_SUSPENSION_STIFFNESS_N_PER_M = 16.0e3

ABSORBER_KINDS = {"passive": 0, "mrea": 1}
ABSORBER_NAMES = tuple(ABSORBER_KINDS)


def iarv_for_mass(mass_kg):
    """Lumbar IARV (N) for total occupant mass: linear between the presets,
    proportional to mass below 5F, held at the 95M value above it."""
    m = np.asarray(mass_kg, dtype=float)
    xs = np.array([PRESET_MASS_KG[k] for k in PRESET_NAMES])
    ys = np.array([IARV_N[k] for k in PRESET_NAMES])
    out = np.interp(m, xs, ys)
    return np.where(m < xs[0], ys[0] * m / xs[0], out)


def _interp_preset_table(mass_kg: float, table: dict) -> dict:
    xs = [PRESET_MASS_KG[k] for k in PRESET_NAMES]
    keys = table[PRESET_NAMES[0]].keys()
    return {key: float(np.interp(mass_kg, xs, [table[p][key] for p in PRESET_NAMES])) for key in keys}


def segment_masses(occupant) -> tuple[str, float, np.ndarray]:
    """(label, total mass, six segment masses) for a preset name or a total mass in kg.

    Continuous occupants take the segment *fractions* interpolated linearly in
    total mass between the presets (held at the end presets outside them) and
    scale them to the requested total, so the total is exact.
    """
    if isinstance(occupant, str):
        key = occupant.strip()
        if key in OCCUPANT_PRESETS:
            seg = np.array(OCCUPANT_PRESETS[key], dtype=float)
            return key, float(seg.sum()), seg
        try:
            occupant = float(key)
        except ValueError:
            raise ValueError(
                f"unknown occupant {occupant!r}{did_you_mean(key, PRESET_NAMES)}; valid presets: {', '.join(PRESET_NAMES)}, "
                f"or a total mass in kg between {OCCUPANT_MASS_RANGE_KG[0]:g} and {OCCUPANT_MASS_RANGE_KG[1]:g}"
            ) from None
    try:
        m = float(occupant)
    except (TypeError, ValueError):
        raise ValueError(f"occupant must be a preset name or a mass in kg, got {occupant!r}") from None
    lo, hi = OCCUPANT_MASS_RANGE_KG
    if not math.isfinite(m) or not lo <= m <= hi:
        raise ValueError(f"occupant mass must be between {lo:g} and {hi:g} kg, got {occupant!r}")
    xs = np.array([PRESET_MASS_KG[k] for k in PRESET_NAMES])
    fracs = np.array([np.array(OCCUPANT_PRESETS[k]) / PRESET_MASS_KG[k] for k in PRESET_NAMES])
    frac = np.array([np.interp(m, xs, fracs[:, j]) for j in range(6)])
    frac /= frac.sum()
    return f"{m:g}kg", m, frac * m


@dataclass(frozen=True)
class SimParams:
    """Per-system parameters of a batch of N seat-occupant systems.

    Every numeric field is a float64 array of shape (N,) (the pulse table is
    (N, K)).  Build with :func:`make_params`; combine with :func:`concat_params`.
    """

    occupant_label: tuple
    pulse_name: tuple
    absorber_name: tuple
    leg_name: tuple
    occupant_mass_kg: np.ndarray
    m_head: np.ndarray
    m_thorax: np.ndarray
    m_abdomen: np.ndarray
    m_pelvis: np.ndarray
    m_thigh: np.ndarray
    m_calf_foot: np.ndarray
    equipment_kg: np.ndarray
    equipment_thorax_fraction: np.ndarray
    thigh_pelvis_fraction: np.ndarray
    iarv_N: np.ndarray
    k_cervical: np.ndarray
    c_cervical: np.ndarray
    k_thoracic: np.ndarray
    c_thoracic: np.ndarray
    k_lumbar: np.ndarray
    c_lumbar: np.ndarray
    k_buttocks: np.ndarray
    c_buttocks: np.ndarray
    k_boot: np.ndarray
    c_boot: np.ndarray
    leg_coupled: np.ndarray
    leg_exact: np.ndarray
    leg_sliding: np.ndarray
    leg_count: np.ndarray
    thigh_length_m: np.ndarray
    shank_length_m: np.ndarray
    thigh_angle_rad: np.ndarray
    knee_angle_rad: np.ndarray
    hip_damping: np.ndarray
    knee_damping: np.ndarray
    seat_mass_kg: np.ndarray
    stroke_limit_m: np.ndarray
    end_stop_k: np.ndarray
    end_stop_c: np.ndarray
    absorber_kind: np.ndarray
    flea_load_N: np.ndarray
    mr_max_force_N: np.ndarray
    mr_viscous: np.ndarray
    mr_lag_s: np.ndarray
    mr_offstate_yield_N: np.ndarray
    suspension_stiffness_N_per_m: np.ndarray
    suspension_travel_m: np.ndarray
    suspension_preload_fraction: np.ndarray
    pulse_table: np.ndarray
    pulse_table_dt_s: np.ndarray
    pulse_dv_mps: np.ndarray
    pulse_peak_g: np.ndarray
    pulse_duration_s: np.ndarray

    @property
    def n(self) -> int:
        return int(self.m_head.shape[0])

    def select(self, idx) -> "SimParams":
        """The sub-batch at integer indices ``idx``."""
        idx = np.atleast_1d(np.asarray(idx, dtype=np.intp))
        kw = {}
        for f in dataclasses.fields(self):
            v = getattr(self, f.name)
            kw[f.name] = tuple(v[i] for i in idx) if isinstance(v, tuple) else v[idx]
        return SimParams(**kw)

    def scenario(self, i: int) -> dict:
        """Scalar description of system i (for errors, reports and JSON)."""
        return {
            "occupant": self.occupant_label[i],
            "occupant_mass_kg": float(self.occupant_mass_kg[i]),
            "equipment_kg": float(self.equipment_kg[i]),
            "pulse": self.pulse_name[i],
            "absorber": self.absorber_name[i],
            "leg": self.leg_name[i],
            "seat_mass_kg": float(self.seat_mass_kg[i]),
        }


#: Fields that :func:`make_params` accepts as overrides (per-system scalars or sequences).
OVERRIDABLE = tuple(
    f.name
    for f in dataclasses.fields(SimParams)
    if f.name not in ("occupant_label", "pulse_name", "absorber_name", "leg_name", "pulse_table",
                      "pulse_table_dt_s", "pulse_dv_mps", "pulse_peak_g", "pulse_duration_s",
                      "absorber_kind", "occupant_mass_kg", "iarv_N")
) + ("iarv_N",)

_NONNEGATIVE = {
    "equipment_kg", "c_cervical", "c_thoracic", "c_lumbar", "c_buttocks", "c_boot", "hip_damping",
    "knee_damping", "end_stop_c", "mr_viscous", "mr_lag_s", "pulse_dv_mps", "pulse_peak_g",
    "suspension_stiffness_N_per_m", "mr_offstate_yield_N",
}
_UNIT_INTERVAL = {"equipment_thorax_fraction", "thigh_pelvis_fraction", "suspension_preload_fraction"}
#: Switches: exactly 0 or 1 (a value in between would be read as one or the other without a word).
_SWITCHES = {"leg_coupled", "leg_exact", "leg_sliding"}
#: Upper bounds beyond which a value is plainly a mistake or far outside a survivable crash (docs/MODEL.md
#: section 6).  They refuse the inputs that used to blow up at step 37 (80 g with 150 ft/s, 300 g with 100 ft/s);
#: every corner inside them simulates finitely (the leg saturates short of full extension, docs/MODEL.md section 4).
UPPER_BOUNDS = {"equipment_kg": 100.0, "seat_mass_kg": 200.0, "flea_load_N": 1e7, "mr_max_force_N": 1e6,
                "pulse_peak_g": 100.0, "pulse_dv_mps": 100.0 * 0.3048,
                # a suspension far stiffer than a cushion (f_n of 17 Hz for 100 kg), or a ride travel of a metre,
                # is no flight suspension
                "suspension_stiffness_N_per_m": 1.2e6, "suspension_travel_m": 1.0}
_ANGLES = {"thigh_angle_rad": (-1.2, 1.2), "knee_angle_rad": (math.radians(30), math.radians(175))}


def effective_weight_N(occupant_mass_kg, seat_mass_kg, equipment_kg=0.0,
                       occupant_fraction=EFFECTIVE_OCCUPANT_FRACTION):
    """Effective weight of the stroking system (report eq. 4): seat + 80 % occupant + equipment."""
    return G * (np.asarray(seat_mass_kg) + occupant_fraction * np.asarray(occupant_mass_kg) + np.asarray(equipment_kg))


def flea_load_for(occupant=FLEA_SIZING_OCCUPANT, seat_mass_kg=DEFAULT_SEAT_MASS_KG, equipment_kg=0.0,
                  limit_load_g=LIMIT_LOAD_G, occupant_fraction=EFFECTIVE_OCCUPANT_FRACTION) -> float:
    """Fixed-load EA stroking load L_L = 14.5 x W_eff (eq. 4), default sized for 50M, no equipment."""
    _, mass, _ = segment_masses(occupant)
    return float(limit_load_g * effective_weight_N(mass, seat_mass_kg, equipment_kg, occupant_fraction))


def _as_list(value):
    if isinstance(value, (str, Pulse)) or np.ndim(value) == 0:
        return [value]
    return list(value)


def _check_field(name: str, arr: np.ndarray) -> None:
    if not np.all(np.isfinite(arr)):
        i = int(np.argmax(~np.isfinite(arr)))
        raise ValueError(f"{name} must be finite, got {float(arr[i])!r} (system {i})")
    if name in _NONNEGATIVE:
        bad = arr < 0
        what = "non-negative"
    elif name in _UNIT_INTERVAL:
        bad = (arr < 0) | (arr > 1)
        what = "in [0, 1]"
    elif name in _SWITCHES:
        bad = (arr != 0) & (arr != 1)
        what = "0 or 1"
    elif name == "leg_count":
        bad = (arr != 1) & (arr != 2)
        what = "1 or 2 (legs)"
    elif name in _ANGLES:
        lo, hi = _ANGLES[name]
        bad = (arr < lo) | (arr > hi)
        what = f"in [{lo:.3g}, {hi:.3g}] rad"
    else:
        bad = arr <= 0
        what = "positive"
    if np.any(bad):
        i = int(np.argmax(bad))
        raise ValueError(f"{name} must be {what}, got {float(arr[i])!r} (system {i})")
    if name in UPPER_BOUNDS and np.any(arr > UPPER_BOUNDS[name]):
        i = int(np.argmax(arr > UPPER_BOUNDS[name]))
        raise ValueError(f"{name} must be at most {UPPER_BOUNDS[name]:g}, got {float(arr[i])!r} (system {i})")


def make_params(occupant="50M", pulse="paper", absorber="passive", equipment_kg=0.0, leg=DEFAULT_LEG,
                seat_mass_kg=DEFAULT_SEAT_MASS_KG, flea_sizing_occupant=FLEA_SIZING_OCCUPANT,
                flea_load_N=None, element_scaling=DEFAULT_ELEMENT_SCALING, **overrides) -> SimParams:
    """Build a batch of systems.

    Each argument is a scalar (shared) or a sequence (one per system); sequences
    must share one length N, scalars broadcast.  ``occupant`` is a preset name
    (``5F``, ``50M``, ``95M``) or a total mass in kg (40-130); ``pulse`` a
    name, CSV path or :class:`~crashseat_env.physics.pulses.Pulse`; ``absorber`` is
    ``passive`` (fixed-load EA sized by eq. 4 for ``flea_sizing_occupant``,
    unless ``flea_load_N`` is given) or ``mrea``; ``leg`` a name of
    :data:`LEG_VARIANTS`; ``element_scaling`` how the Table 2 body elements
    follow the occupant's mass (:data:`ELEMENT_SCALINGS`; default ``report``,
    Table 2 for every size; an override of a ``k_*``/``c_*`` field wins).  ``overrides`` set any other field of
    :class:`SimParams` by name (e.g. ``k_lumbar=150e3``, ``mr_lag_s=0.01``).
    """
    unknown = sorted(set(overrides) - set(OVERRIDABLE))
    if unknown:
        raise ValueError(f"unknown parameter(s) {unknown}; valid overrides: {', '.join(OVERRIDABLE)}")
    columns = {
        "occupant": _as_list(occupant), "pulse": _as_list(pulse), "absorber": _as_list(absorber),
        "equipment_kg": _as_list(equipment_kg), "leg": _as_list(leg), "seat_mass_kg": _as_list(seat_mass_kg),
        "flea_load_N": _as_list(flea_load_N), "element_scaling": _as_list(element_scaling),
    }
    for k, v in overrides.items():
        columns[k] = _as_list(v)
    lengths = {k: len(v) for k, v in columns.items() if len(v) != 1}
    if len(set(lengths.values())) > 1:
        raise ValueError(f"per-system sequences must have one length, got {lengths}")
    n = next(iter(lengths.values()), 1)
    if n == 0:
        raise ValueError("a batch needs at least one system (got empty sequences)")
    col = {k: (v * n if len(v) == 1 else v) for k, v in columns.items()}

    rec: dict[str, list] = {f.name: [] for f in dataclasses.fields(SimParams)}
    pulse_objs = []
    sizing_cache: dict = {}
    for i in range(n):
        label, mass, seg = segment_masses(col["occupant"][i])
        for name, m in zip(("m_head", "m_thorax", "m_abdomen", "m_pelvis", "m_thigh", "m_calf_foot"), seg):
            rec[name].append(m)
        rec["occupant_label"].append(label)
        rec["occupant_mass_kg"].append(mass)
        rec["iarv_N"].append(float(iarv_for_mass(mass)) if label not in IARV_N else IARV_N[label])
        p = get_pulse(col["pulse"][i])
        pulse_objs.append(p)
        rec["pulse_name"].append(p.name)
        ab = col["absorber"][i]
        if ab not in ABSORBER_KINDS:
            raise ValueError(f"unknown absorber {ab!r}; valid: {', '.join(ABSORBER_NAMES)}")
        rec["absorber_name"].append(ab)
        rec["absorber_kind"].append(float(ABSORBER_KINDS[ab]))
        lg = col["leg"][i]
        if lg not in LEG_VARIANTS:
            raise ValueError(f"unknown leg {lg!r}; valid: {', '.join(LEG_NAMES)}")
        rec["leg_name"].append(lg)
        coupled, exact, c_hip, c_knee, sliding = LEG_VARIANTS[lg]
        rec["leg_coupled"].append(coupled)
        rec["leg_exact"].append(exact)
        rec["leg_sliding"].append(sliding)
        rec["hip_damping"].append(c_hip)
        rec["knee_damping"].append(c_knee)
        geo = _interp_preset_table(mass, LEG_GEOMETRY)
        rec["thigh_length_m"].append(geo["thigh_length_m"])
        rec["shank_length_m"].append(geo["shank_length_m"])
        rec["thigh_angle_rad"].append(DEFAULT_THIGH_ANGLE_RAD)
        rec["knee_angle_rad"].append(DEFAULT_KNEE_ANGLE_RAD)
        rec["leg_count"].append(2.0)
        for key, val in element_values(mass, col["element_scaling"][i]).items():
            rec[key].append(val)
        for key in ("equipment_kg", "seat_mass_kg"):
            try:
                rec[key].append(float(col[key][i]))
            except (TypeError, ValueError):
                raise ValueError(f"{key} must be a number, got {col[key][i]!r}") from None
        rec["equipment_thorax_fraction"].append(1.0)
        rec["thigh_pelvis_fraction"].append(THIGH_PELVIS_FRACTION)
        rec["stroke_limit_m"].append(STROKE_LIMIT_M)
        rec["end_stop_k"].append(END_STOP_STIFFNESS_N_PER_M)
        rec["end_stop_c"].append(END_STOP_DAMPING_NS_PER_M)
        if col["flea_load_N"][i] is None:
            seat_i = rec["seat_mass_kg"][-1]
            key = (flea_sizing_occupant, seat_i)
            if key not in sizing_cache:
                _check_field("seat_mass_kg", np.array([seat_i]))
                sizing_cache[key] = flea_load_for(flea_sizing_occupant, seat_mass_kg=seat_i)
            rec["flea_load_N"].append(sizing_cache[key])
        else:
            try:
                rec["flea_load_N"].append(float(col["flea_load_N"][i]))
            except (TypeError, ValueError):
                raise ValueError(f"flea_load_N must be a number, got {col['flea_load_N'][i]!r}") from None
        rec["mr_max_force_N"].append(MR_MAX_FORCE_N)
        rec["mr_viscous"].append(MR_VISCOUS_NS_PER_M)
        rec["mr_lag_s"].append(MR_LAG_S)
        rec["mr_offstate_yield_N"].append(MR_OFFSTATE_YIELD_N)
        rec["suspension_stiffness_N_per_m"].append(SUSPENSION_STIFFNESS_N_PER_M)
        rec["suspension_travel_m"].append(SUSPENSION_TRAVEL_M)
        rec["suspension_preload_fraction"].append(SUSPENSION_PRELOAD_FRACTION)
        rec["pulse_dv_mps"].append(p.dv_mps)
        rec["pulse_peak_g"].append(p.peak_g)
        rec["pulse_duration_s"].append(p.duration_s)
    for k, v in overrides.items():
        vals = col[k]
        try:
            rec[k] = [float(x) for x in vals]
        except (TypeError, ValueError):
            raise ValueError(f"{k} must be numeric, got {vals!r}") from None
    segment_fields = ("m_head", "m_thorax", "m_abdomen", "m_pelvis", "m_thigh", "m_calf_foot")
    if any(k in overrides for k in segment_fields):
        totals = [float(sum(rec[k][i] for k in segment_fields)) for i in range(n)]
        lo, hi = OCCUPANT_MASS_RANGE_KG
        for i, t in enumerate(totals):
            # a non-finite or negative segment value is reported under its own name below
            if math.isfinite(t) and all(rec[k][i] > 0 for k in segment_fields) and not lo <= t <= hi:
                given = {k: rec[k][i] for k in segment_fields if k in overrides}
                raise ValueError(f"segment masses {given} make an occupant of {t:g} kg (system {i}); the model "
                                 f"holds {lo:g} to {hi:g} kg")
        rec["occupant_mass_kg"] = [t if math.isfinite(t) else m for t, m in zip(totals, rec["occupant_mass_kg"])]
        if "iarv_N" not in overrides:      # the limit follows the occupant the segments make
            rec["iarv_N"] = [float(iarv_for_mass(m)) for m in rec["occupant_mass_kg"]]
    table, dts = stack_tables(pulse_objs)
    kw = {}
    for f in dataclasses.fields(SimParams):
        if f.name in ("occupant_label", "pulse_name", "absorber_name", "leg_name"):
            kw[f.name] = tuple(rec[f.name])
        elif f.name == "pulse_table":
            kw[f.name] = table
        elif f.name == "pulse_table_dt_s":
            kw[f.name] = dts
        else:
            arr = np.asarray(rec[f.name], dtype=float)
            if f.name not in ("absorber_kind",):
                _check_field(f.name, arr)
            kw[f.name] = arr
    _check_suspension(kw)
    bad = kw["mr_offstate_yield_N"] > kw["mr_max_force_N"]
    if bad.any():
        i = int(np.argmax(bad))
        raise ValueError(f"mr_offstate_yield_N must be at most mr_max_force_N ({float(kw['mr_max_force_N'][i])!r} N), "
                         f"got {float(kw['mr_offstate_yield_N'][i])!r} (system {i})")
    return SimParams(**kw)


def _check_suspension(kw: dict) -> None:
    """The suspension's ride travel must end before the crash stroke's limit (where the spring is on)."""
    on = kw["suspension_stiffness_N_per_m"] > 0
    bad = on & (kw["suspension_travel_m"] >= kw["stroke_limit_m"])
    if np.any(bad):
        i = int(np.argmax(bad))
        raise ValueError(f"suspension_travel_m must be less than stroke_limit_m "
                         f"({float(kw['stroke_limit_m'][i])!r} m), got {float(kw['suspension_travel_m'][i])!r} "
                         f"(system {i})")


def concat_params(batches) -> SimParams:
    """Concatenate several :class:`SimParams` along the batch axis."""
    batches = list(batches)
    if not batches:
        raise ValueError("concat_params needs at least one SimParams")
    kmax = max(b.pulse_table.shape[1] for b in batches)
    kw = {}
    for f in dataclasses.fields(SimParams):
        vals = [getattr(b, f.name) for b in batches]
        if isinstance(vals[0], tuple):
            kw[f.name] = tuple(x for v in vals for x in v)
        elif f.name == "pulse_table":
            kw[f.name] = np.concatenate([np.pad(v, ((0, 0), (0, kmax - v.shape[1]))) for v in vals])
        else:
            kw[f.name] = np.concatenate(vals)
    return SimParams(**kw)
