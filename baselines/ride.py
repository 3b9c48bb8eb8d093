"""Yardsticks of the ride-and-crash task: the seat suspension's passive, skyhook and switched controllers.

Every controller here reads the ride observation (``observe = "ride"``, :data:`crashseat_env.tasks.ride_task.RIDE_OBS`)
and nothing else: not the scenario, not the crash's onset (but the diagnostic ``ride-known-onset-co``).  The switched ones keep their own clock (control
steps since the episode's start) and latch their crash mode.

``ride-passive``
    The passive suspension: the MREA held at 0 command, so the spring works against the device's off-state
    viscous term only (300 N s/m, about 13 % of critical with the 50th-percentile male).  The softest seat the
    hardware allows; in a crash it has no authority and strokes to the end-stop.
``ride-flea``
    The crash task's passive seat on the same suspension: the fixed-load absorber (14.5 g for 50M, eq. 4),
    which holds the seat to the floor in flight (a rigid mount through the cushion) and strokes in a crash.
``ride-skyhook``
    Semi-active (continuous) skyhook for ride (Karnopp, Crosby & Harwood, ASME J. Eng. Ind. 96(2), 1974): the damper
    is asked for ``c_sky |v|`` while it can push against the seat's absolute motion ``v`` (``v``, z up, and the
    stroke rate, positive down, of opposite signs), else 0.  ``v`` is the seat's velocity about the
    segment's descent (index 2 minus index 8), what an integrated seat accelerometer gives in flight.  In a
    crash it only damps, so it bottoms out.
``ride-switched``
    The report's switched idea (ARL-TR-6892 eq. 3: soft damping for low transmissibility, hard once the
    stroke passes ``d_L``): soft while the stroke stays within ``d_L`` (the 40 mm ride travel), then, latched,
    the crash task's ``vlea`` law (the tuned per-occupant fixed load) for the rest of the episode, its command as
    it is (the spring not subtracted: detected only once the stroke is past the ride travel, the fixed load with
    the spring subtracted hit the end-stop in 18 of RESULTS' 24 tones crashes, against 8 with it kept).  "Soft" is
    the skyhook at :data:`SWITCHED_RIDE_GAIN_NS_PER_M`, 0 by its sweep: the off-state seat.
``ride-crash-switched``
    Soft (as ``ride-switched``) with a crash detector: crash mode, latched, once the floor's sensed upward acceleration
    exceeds ``detect_floor_g`` (4 g: rotor vibration at the floor stays well under 1 g) for ``detect_samples``
    consecutive decisions, or the stroke passes ``d_L`` (a backup).  In crash mode it hands the decision to a
    crash-task controller (default ``soft-landing-feedback``, the best causal sensor-feedback law of the crash
    task), fed the crash task's basic observation rebuilt from the ride observation, its clock reading the time
    since detection, and commands its force less the flight suspension's spring force (:class:`SeatSpring`: the
    crash task's seat has no spring, so its controller asks for the seat's whole support; the spring gives part
    of it).  ``detected_s`` holds each system's detection time (NaN until it detects), for the false alarm rate
    and the detection latency.

``ride-skyhook-onoff``, ``ride-hybrid``, ``ride-balance``
    The classical semi-active ride laws: on-off skyhook (a fixed on-force while the device can oppose the seat's
    motion), the hybrid skyhook-groundhook (continuous skyhook at ``alpha`` 1), and balance logic (cancel part
    of the spring's force while the seat returns to its ride position).  Pure ride laws: no crash mode.  Their
    gains (:data:`TUNED_RIDE_GAINS`) are tuned by :func:`crashseat_env.reports.ride_results.tune_yardsticks`.

``ride-clipped-optimal``
    Clipped-optimal semi-active ride control (Dyke, Spencer, Sain & Carlson, Smart Mater. Struct. 5(5), 1996; the
    clipping as Karnopp's semi-active skyhook): a desired force from a linear law on the ride observation, a
    skyhook term on the seat's absolute velocity (high-passed, as an integrated accelerometer's would be), a
    passive damping term on the stroke rate, an acceleration-feedback term (a virtual mass) and a stiffness term
    on the stroke, then clipped to what the device can deliver: a force that opposes the stroke rate and is no
    less than the device's off-state viscous force.  Gains tuned by
    :func:`crashseat_env.reports.ride_results.tune_clipped_optimal` (:data:`TUNED_RIDE_GAINS`).  A pure ride law: no
    crash mode.

``ride-crash-switched-co``
    ``ride-crash-switched`` with ``ride-clipped-optimal`` as its ride part.

``ride-known-onset-co``
    Not a controller but a diagnostic: ``ride-crash-switched-co`` told each crash's onset instead of detecting it
    (privileged, as the oracle is; ``uses_onset``), so that what detection costs in a crash can be measured.

``ride-crash-switched-sky``
    ``ride-crash-switched`` with the tuned continuous skyhook (:data:`TUNED_RIDE_GAINS`, 450 N s/m) as its ride part
    instead of 0 N: the switched controller for a vibration where damping helps (the ``helicopter`` preset).

``ride-skyhook``'s gain is the textbook one for the suspension's nominal mode, ``c_sky = 2 zeta sqrt(k m)`` with
``zeta`` = 0.7 and the 50M stroking mass on the suggested 16 kN/m spring (1.63 kN s/m);
:func:`crashseat_env.reports.ride_results.skyhook_sweep` measures a_w against the gain on flight segments drawn apart
from the scored ones.
"""
from __future__ import annotations

import math
from dataclasses import dataclass

import numpy as np

from crashseat_env.physics.params import (DEFAULT_SEAT_MASS_KG, MR_MAX_FORCE_N, MR_VISCOUS_NS_PER_M,
                                              SUGGESTED_SUSPENSION_STIFFNESS_N_PER_M, SUSPENSION_TRAVEL_M)
from crashseat_env.physics.pulses import G
from crashseat_env.tasks.ride_task import RIDE_OBS
from crashseat_env.tasks.task import BASIC_OBS

from .base import Policy

RIDE_POLICY_NAMES = ("ride-passive", "ride-flea", "ride-skyhook", "ride-switched", "ride-crash-switched",
                     "ride-skyhook-onoff", "ride-hybrid", "ride-balance", "ride-crash-switched-sky",
                     "ride-clipped-optimal", "ride-crash-switched-co", "ride-known-onset-co")
#: The classical ride yardsticks and their gains, tuned by :func:`crashseat_env.reports.ride_results.tune_yardsticks` on
#: the ``helicopter`` vibration with the ``ideal`` device, on flights drawn apart from the scored ones (docs/MODEL.md,
#: "Ride yardsticks"): the on-off skyhook's on-force (N), the hybrid's gain (N s/m) and skyhook share, the balance
#: logic's share of the spring force; the clipped-optimal law's gains by
#: :func:`crashseat_env.reports.ride_results.tune_clipped_optimal` (same flights and device).
#: ``ride-skyhook``'s entry is its tuned gain there (its default stays the textbook 1.63 kN s/m of RESULTS.md).
TUNED_RIDE_GAINS = {"ride-skyhook": {"gain_Ns_per_m": 450.0},
                    "ride-skyhook-onoff": {"force_N": 20.0},
                    "ride-hybrid": {"gain_Ns_per_m": 300.0, "alpha": 0.75},
                    "ride-balance": {"fraction": 1.0},
                    # tune_clipped_optimal({"vibration": {"preset": "helicopter"}}): a_w 0.2796 m/s^2 on its flights
                    "ride-clipped-optimal": {"sky_Ns_per_m": 349.0, "relative_Ns_per_m": 1120.0, "mass_kg": 41.9,
                                             "stiffness_N_per_m": 1500.0, "highpass_hz": 0.0716}}
#: The nominal stroking mass of the skyhook's default gain (50M: seat and body above the foot, about 85 kg).
NOMINAL_STROKING_MASS_KG = 85.0
DEFAULT_SKY_ZETA = 0.7
DEFAULT_SKY_GAIN_NS_PER_M = 2.0 * DEFAULT_SKY_ZETA * math.sqrt(SUGGESTED_SUSPENSION_STIFFNESS_N_PER_M
                                                               * NOMINAL_STROKING_MASS_KG)
#: The switched controllers' ride gain: 0, the off-state seat.  On the default flight vibration every skyhook
#: gain above 0 raises a_w (the sweep of ``crashseat results``, docs/RESULTS.md, "Ride and crash"): the 4/rev
#: tone sits an octave above the suspension's mode, where damping transmits, and on-off switching adds content
#: in the W_k band.
SWITCHED_RIDE_GAIN_NS_PER_M = 0.0
DEFAULT_DETECT_FLOOR_G = 4.0
DEFAULT_DETECT_SAMPLES = 2
_RIDE_SCALE = {name: scale for name, scale in RIDE_OBS}
_RIDE_INDEX = {name: j for j, (name, _) in enumerate(RIDE_OBS)}
_CLOCK_SCALE = dict(BASIC_OBS)["time_since_impact"]


def decode_ride(obs: np.ndarray) -> dict:
    """The ride observation in SI units, by name (:data:`crashseat_env.tasks.ride_task.RIDE_OBS`)."""
    obs = np.asarray(obs, dtype=np.float64)
    return {name: obs[:, j] * scale for j, (name, scale) in enumerate(RIDE_OBS)}


def crash_observation(ride_obs: np.ndarray, clock_s: np.ndarray) -> np.ndarray:
    """The crash task's basic observation (n, 10) rebuilt from the ride observation, its clock (index 7) reading
    ``clock_s``: indices 0-6 are the same sensors, 8 the seat-pan weight and 9 the descent velocity."""
    o = np.asarray(ride_obs, dtype=np.float64)
    clock = np.clip(np.asarray(clock_s, dtype=np.float64) / _CLOCK_SCALE, -10.0, 10.0)
    return np.column_stack([o[:, :7], clock, o[:, _RIDE_INDEX["seat_pan_weight"]],
                            o[:, _RIDE_INDEX["descent_velocity"]]])


def skyhook_command(o: dict, gain_Ns_per_m) -> np.ndarray:
    """The semi-active (continuous) skyhook command (N) from a decoded ride observation: c_sky |v| where the
    device can oppose v, else 0 (``ride-skyhook-onoff`` is the on-off law)."""
    v = o["seat_velocity"] - o["descent_velocity"]        # the seat's velocity about the descent
    # the device pushes the seat up while it strokes down (rate > 0) and down while it extends: it can oppose
    # v when v and the stroke rate have opposite signs (v z up, the rate positive down)
    can_oppose = v * o["stroke_rate"] < 0.0
    return np.where(can_oppose, np.clip(gain_Ns_per_m * np.abs(v), 0.0, MR_MAX_FORCE_N), 0.0)


def _vibration_velocities(o: dict) -> tuple[np.ndarray, np.ndarray]:
    """The seat's and the floor's velocity about the descent (m/s, z up)."""
    return o["seat_velocity"] - o["descent_velocity"], o["floor_velocity"] - o["descent_velocity"]


def onoff_skyhook_command(o: dict, force_N) -> np.ndarray:
    """On-off skyhook: ``force_N`` while the device can oppose the seat's absolute motion, else 0."""
    v, _ = _vibration_velocities(o)
    return np.where(v * o["stroke_rate"] < 0.0, float(force_N), 0.0)


def hybrid_command(o: dict, gain_Ns_per_m, alpha) -> np.ndarray:
    """Semi-active hybrid skyhook-groundhook (Ahmadian's hybrid control): ``alpha`` of a skyhook term
    ``gain |v_seat|``, where the device can oppose the seat's motion, plus ``1 - alpha`` of a groundhook term
    ``gain |v_floor|``, where it can oppose the floor's (the device pushes the floor down while the seat strokes
    down: v_floor and the stroke rate of the same sign)."""
    v, vf = _vibration_velocities(o)
    r = o["stroke_rate"]
    sky = np.where(v * r < 0.0, np.abs(v), 0.0)
    ground = np.where(vf * r > 0.0, np.abs(vf), 0.0)
    return np.clip(gain_Ns_per_m * (alpha * sky + (1.0 - alpha) * ground), 0.0, MR_MAX_FORCE_N)


def balance_command(o: dict, fraction, stiffness_N_per_m=SUGGESTED_SUSPENSION_STIFFNESS_N_PER_M) -> np.ndarray:
    """Balance logic (Rakheja & Sankar 1985): while the seat returns towards its ride position (stroke and
    stroke rate of opposite signs) the spring pushes it the way it moves and the device, which opposes the
    stroke rate, can cancel ``fraction`` of the spring's force, ``fraction x k x |stroke|``; else 0 (off)."""
    s = o["stroke"]
    return np.where(s * o["stroke_rate"] < 0.0,
                    np.clip(fraction * stiffness_N_per_m * np.abs(s), 0.0, MR_MAX_FORCE_N), 0.0)


#: The corner of the clipped-optimal law's low pass on the seat acceleration (:class:`RideClippedOptimal`).
CO_ACCEL_LOWPASS_HZ = 20.0


def clipped_optimal_desired(o: dict, v_seat, *, sky_Ns_per_m, relative_Ns_per_m, mass_kg,
                            stiffness_N_per_m) -> np.ndarray:
    """The clipped-optimal law's desired force on the seat (N, upward) from a decoded ride observation ``o`` and
    the seat's (filtered) absolute velocity ``v_seat`` (m/s, z up): ``-sky v_seat + relative x stroke_rate -
    mass x seat_acceleration + stiffness x stroke`` (the stroke and its rate positive down, so the relative term is
    a damper and a positive stiffness a spring; a negative stiffness cancels part of the suspension's)."""
    return (-sky_Ns_per_m * v_seat + relative_Ns_per_m * o["stroke_rate"] - mass_kg * o["seat_acceleration"]
            + stiffness_N_per_m * o["stroke"])


def clip_to_semiactive(desired_N, stroke_rate, offstate_Ns_per_m=MR_VISCOUS_NS_PER_M) -> np.ndarray:
    """The command (yield force, N, in [0, MR_MAX_FORCE_N]) that brings the device's force closest to
    ``desired_N`` (upward on the seat): the device pushes the seat up while it strokes down (``stroke_rate`` > 0)
    and down while it extends, with its off-state viscous force ``offstate_Ns_per_m x stroke_rate`` always there,
    so it delivers ``desired_N`` where that has the stroke rate's sign and exceeds the viscous force, else only the
    viscous force (command 0).  At a stroke rate of 0 the command is 0 (a yield force there would lock the mount)."""
    r = np.asarray(stroke_rate, dtype=np.float64)
    extra = np.sign(r) * np.asarray(desired_N, dtype=np.float64) - offstate_Ns_per_m * np.abs(r)
    return np.where(r != 0.0, np.clip(extra, 0.0, MR_MAX_FORCE_N), 0.0)


class RidePassive(Policy):
    """``ride-passive``: the MREA at 0 command (the off-state viscous term only)."""

    name = "ride-passive"
    observe = "ride"

    def act(self, obs, scenario):
        return np.zeros(np.asarray(obs).shape[0])


class RideFlea(RidePassive):
    """``ride-flea``: the fixed-load absorber on the suspension (commands are ignored)."""

    name = "ride-flea"
    absorber = "passive"


class RideSkyhook(Policy):
    """``ride-skyhook``: semi-active (continuous) skyhook on the seat's velocity about the descent."""

    observe = "ride"

    def __init__(self, gain_Ns_per_m: float = DEFAULT_SKY_GAIN_NS_PER_M, name: str = "ride-skyhook"):
        gain = float(gain_Ns_per_m)
        if not (math.isfinite(gain) and gain >= 0):
            raise ValueError(f"gain_Ns_per_m must be a finite number >= 0, got {gain_Ns_per_m!r}")
        self.gain_Ns_per_m = gain
        self.name = name

    def act(self, obs, scenario):
        return skyhook_command(decode_ride(obs), self.gain_Ns_per_m)


class RideSkyhookOnOff(Policy):
    """``ride-skyhook-onoff``: the on-off skyhook (:func:`onoff_skyhook_command`)."""

    observe = "ride"

    def __init__(self, force_N: float = TUNED_RIDE_GAINS["ride-skyhook-onoff"]["force_N"],
                 name: str = "ride-skyhook-onoff"):
        f = float(force_N)
        if not (math.isfinite(f) and 0 <= f <= MR_MAX_FORCE_N):
            raise ValueError(f"force_N must be a number in [0, {MR_MAX_FORCE_N:g}], got {force_N!r}")
        self.force_N, self.name = f, name

    def act(self, obs, scenario):
        return onoff_skyhook_command(decode_ride(obs), self.force_N)


class RideHybrid(Policy):
    """``ride-hybrid``: semi-active hybrid skyhook-groundhook (:func:`hybrid_command`); ``alpha`` 1 is the
    continuous skyhook, 0 the groundhook."""

    observe = "ride"

    def __init__(self, gain_Ns_per_m: float = TUNED_RIDE_GAINS["ride-hybrid"]["gain_Ns_per_m"],
                 alpha: float = TUNED_RIDE_GAINS["ride-hybrid"]["alpha"], name: str = "ride-hybrid"):
        g, a = float(gain_Ns_per_m), float(alpha)
        if not (math.isfinite(g) and g >= 0):
            raise ValueError(f"gain_Ns_per_m must be a finite number >= 0, got {gain_Ns_per_m!r}")
        if not (math.isfinite(a) and 0 <= a <= 1):
            raise ValueError(f"alpha must be a number in [0, 1], got {alpha!r}")
        self.gain_Ns_per_m, self.alpha, self.name = g, a, name

    def act(self, obs, scenario):
        return hybrid_command(decode_ride(obs), self.gain_Ns_per_m, self.alpha)


class RideBalance(Policy):
    """``ride-balance``: balance logic (:func:`balance_command`)."""

    observe = "ride"

    def __init__(self, fraction: float = TUNED_RIDE_GAINS["ride-balance"]["fraction"], name: str = "ride-balance"):
        fr = float(fraction)
        if not (math.isfinite(fr) and fr >= 0):
            raise ValueError(f"fraction must be a finite number >= 0, got {fraction!r}")
        self.fraction, self.name = fr, name

    def act(self, obs, scenario):
        return balance_command(decode_ride(obs), self.fraction)


class RideClippedOptimal(Policy):
    """``ride-clipped-optimal``: a linear desired force (:func:`clipped_optimal_desired`) clipped to the
    semi-active device (:func:`clip_to_semiactive`).  The skyhook term reads the seat's velocity about the
    descent through a first-order high pass at ``highpass_hz`` (0: none), the causal filter an integrated seat
    accelerometer needs against drift; the filter starts at each reset from the first observation.  The mass
    term reads the seat's acceleration through a first-order low pass at ``accel_lowpass_hz``
    (:data:`CO_ACCEL_LOWPASS_HZ`, 20 Hz; 0: none): the acceleration fed back one control step late makes a
    virtual mass above the seat's own (20 kg) a limit cycle at the control rate, far above W_k's band (so a_w
    would not see it: unfiltered, the first tuning's 28 kg gave more than 20 times the passive seat's seat
    acceleration above 100 Hz, tests/test_ride_baselines.py);
    the low pass keeps that loop's gain below 1 there.  ``offstate_Ns_per_m`` is the device's off-state viscous
    term (the ride task's default device, 300 N s/m)."""

    observe = "ride"
    PARAMETERS = ("sky_Ns_per_m", "relative_Ns_per_m", "mass_kg", "stiffness_N_per_m", "highpass_hz",
                  "accel_lowpass_hz")

    def __init__(self, sky_Ns_per_m: float = TUNED_RIDE_GAINS["ride-clipped-optimal"]["sky_Ns_per_m"],
                 relative_Ns_per_m: float = TUNED_RIDE_GAINS["ride-clipped-optimal"]["relative_Ns_per_m"],
                 mass_kg: float = TUNED_RIDE_GAINS["ride-clipped-optimal"]["mass_kg"],
                 stiffness_N_per_m: float = TUNED_RIDE_GAINS["ride-clipped-optimal"]["stiffness_N_per_m"],
                 highpass_hz: float = TUNED_RIDE_GAINS["ride-clipped-optimal"]["highpass_hz"],
                 accel_lowpass_hz: float = CO_ACCEL_LOWPASS_HZ, offstate_Ns_per_m: float = MR_VISCOUS_NS_PER_M,
                 name: str = "ride-clipped-optimal"):
        values = {"sky_Ns_per_m": sky_Ns_per_m, "relative_Ns_per_m": relative_Ns_per_m, "mass_kg": mass_kg,
                  "stiffness_N_per_m": stiffness_N_per_m, "highpass_hz": highpass_hz,
                  "accel_lowpass_hz": accel_lowpass_hz, "offstate_Ns_per_m": offstate_Ns_per_m}
        for label, value in values.items():
            try:
                x = float(value)
            except (TypeError, ValueError):
                raise ValueError(f"{label} must be a number, got {value!r}") from None
            if not math.isfinite(x) or (label != "stiffness_N_per_m" and x < 0):
                raise ValueError(f"{label} must be a finite number{'' if label == 'stiffness_N_per_m' else ' >= 0'}"
                                 f", got {value!r}")
            values[label] = x
        self.gains = {k: values[k] for k in ("sky_Ns_per_m", "relative_Ns_per_m", "mass_kg", "stiffness_N_per_m")}
        self.highpass_hz = values["highpass_hz"]
        self.accel_lowpass_hz = values["accel_lowpass_hz"]
        self.offstate_Ns_per_m = values["offstate_Ns_per_m"]
        self.name = name
        self._dt = None
        self._v_in = self._v_out = self._acc = None

    def reset(self, scenario) -> None:
        self._dt = float(scenario.dt)
        self._v_in = self._v_out = self._acc = None

    def _seat_acceleration(self, a: np.ndarray) -> np.ndarray:
        if self.accel_lowpass_hz == 0.0:
            return a
        if self._acc is None or self._acc.shape != a.shape:
            self._acc = np.zeros_like(a)                 # the seat at rest (1 g equilibrium) before the first step
        # first-order low pass, exact for a held input: y += (1 - e^(-w dt)) (x - y)
        self._acc = self._acc + (1.0 - math.exp(-2.0 * math.pi * self.accel_lowpass_hz * self._dt)) * (a - self._acc)
        return self._acc

    def _seat_velocity(self, v: np.ndarray) -> np.ndarray:
        if self.highpass_hz == 0.0:
            return v
        if self._v_in is None or self._v_in.shape != v.shape:
            self._v_in, self._v_out = v.copy(), np.zeros_like(v)
        # first-order high pass, backward Euler: y[n] = a (y[n-1] + x[n] - x[n-1]), a = 1 / (1 + w dt)
        a = 1.0 / (1.0 + 2.0 * math.pi * self.highpass_hz * self._dt)
        self._v_out = a * (self._v_out + v - self._v_in)
        self._v_in = v.copy()
        return self._v_out

    def act(self, obs, scenario):
        if self._dt is None:
            self.reset(scenario)
        o = decode_ride(obs)
        v, _ = _vibration_velocities(o)
        o = {**o, "seat_acceleration": self._seat_acceleration(o["seat_acceleration"])}
        desired = clipped_optimal_desired(o, self._seat_velocity(v), **self.gains)
        return clip_to_semiactive(desired, o["stroke_rate"], self.offstate_Ns_per_m)


@dataclass(frozen=True)
class SeatSpring:
    """The flight suspension a switched controller's seat is built with (its settings, not sensed): the spring's
    force on the seat at the sensed stroke, preload plus stiffness x stroke within the ride travel and held beyond
    it (docs/MODEL.md, "Seat suspension for flight"), with the preload the weight the spring is set to carry: a
    share ``preload_fraction`` of the stroking weight, the seat-pan weight sensed at 1 g plus the seat's own."""

    stiffness_N_per_m: float = SUGGESTED_SUSPENSION_STIFFNESS_N_PER_M
    travel_m: float = SUSPENSION_TRAVEL_M
    preload_fraction: float = 1.0
    seat_mass_kg: float = DEFAULT_SEAT_MASS_KG

    def force_N(self, o: dict) -> np.ndarray:
        """The spring's force (N, upward) from the decoded ride observation ``o``."""
        preload = self.preload_fraction * (o["seat_pan_weight"] + G * self.seat_mass_kg)
        return preload + self.stiffness_N_per_m * np.minimum(o["stroke"], self.travel_m)


#: The ride task's default seat (its RideConfig's suspension and seat mass).
DEFAULT_SEAT_SPRING = SeatSpring()


class RideCrashSwitched(Policy):
    """Ride skyhook (or ``ride_policy``, a ride law) until a crash is detected, then a crash-task controller
    (latched), its command less the seat spring's force (``spring``, the seat's settings; None: the crash part's
    command as it is); see the module docstring.

    ``detect_floor_g`` None turns the acceleration detector off (``ride-switched`` detects by stroke only);
    ``detect_stroke_m`` None turns the stroke detector off."""

    observe = "ride"

    def __init__(self, crash_policy: Policy, gain_Ns_per_m: float = SWITCHED_RIDE_GAIN_NS_PER_M,
                 detect_floor_g: float | None = DEFAULT_DETECT_FLOOR_G, detect_samples: int = DEFAULT_DETECT_SAMPLES,
                 detect_stroke_m: float | None = SUSPENSION_TRAVEL_M, name: str = "ride-crash-switched",
                 ride_policy: Policy | None = None, spring: SeatSpring | None = DEFAULT_SEAT_SPRING):
        if getattr(crash_policy, "uses_scenario", False) or getattr(crash_policy, "observe", "basic") != "basic":
            raise ValueError(f"the crash controller must be causal and read the basic observation, got "
                             f"{getattr(crash_policy, 'name', crash_policy)!r}")
        if detect_floor_g is None and detect_stroke_m is None:
            raise ValueError("a switched controller needs a detector: give detect_floor_g or detect_stroke_m")
        for label, value in (("detect_floor_g", detect_floor_g), ("detect_stroke_m", detect_stroke_m)):
            if value is not None and not (math.isfinite(float(value)) and float(value) > 0):
                raise ValueError(f"{label} must be a positive number or None, got {value!r}")
        if isinstance(detect_samples, bool) or not isinstance(detect_samples, (int, np.integer)) or detect_samples < 1:
            raise ValueError(f"detect_samples must be a positive integer, got {detect_samples!r}")
        self.crash_policy = crash_policy
        if ride_policy is not None and (getattr(ride_policy, "observe", None) != "ride"
                                        or getattr(ride_policy, "uses_scenario", False)):
            raise ValueError(f"the ride part must be causal and read the ride observation, got "
                             f"{getattr(ride_policy, 'name', ride_policy)!r}")
        self.ride = RideSkyhook(gain_Ns_per_m) if ride_policy is None else ride_policy
        self.detect_floor_g = detect_floor_g
        self.detect_samples = int(detect_samples)
        self.detect_stroke_m = detect_stroke_m
        self.absorber = getattr(crash_policy, "absorber", "mrea")
        if spring is not None and not isinstance(spring, SeatSpring):
            raise ValueError(f"spring must be a SeatSpring or None, got {spring!r}")
        self.spring = spring
        self.name = name
        self.detected_s = np.zeros(0)
        self._steps = np.zeros(0, dtype=np.int64)
        self._above = np.zeros(0, dtype=np.int64)

    def reset(self, scenario) -> None:
        n = scenario.n
        self.detected_s = np.full(n, np.nan)
        self._steps = np.zeros(n, dtype=np.int64)
        self._above = np.zeros(n, dtype=np.int64)
        self._dt = float(scenario.dt)
        self.crash_policy.reset(scenario)
        self.ride.reset(scenario)

    def act(self, obs, scenario):
        o = decode_ride(obs)
        n = o["stroke"].shape[0]
        if self.detected_s.shape != (n,):
            self.reset(scenario)
        t = self._steps * self._dt
        fresh = self._triggered(o, t) & np.isnan(self.detected_s)
        self.detected_s = np.where(fresh, t, self.detected_s)
        crash = ~np.isnan(self.detected_s)
        clock = np.where(crash, t - np.nan_to_num(self.detected_s), 0.0)
        # the crash controller sees every decision (a controller with memory keeps its history)
        crash_force = np.asarray(self.crash_policy.act(crash_observation(obs, clock), scenario),
                                 dtype=np.float64).reshape(n)
        if self.spring is not None:     # the crash part asks for the seat's whole support: the spring gives part
            crash_force = np.clip(crash_force - self.spring.force_N(o), 0.0, MR_MAX_FORCE_N)
        self._steps += 1
        return np.where(crash, crash_force, self.ride.act(obs, scenario))

    def _triggered(self, o: dict, t: np.ndarray) -> np.ndarray:
        """The detector: which systems see a crash at this decision (time ``t`` since the episode's start)."""
        trigger = np.zeros(t.shape, dtype=bool)
        if self.detect_floor_g is not None:
            self._above = np.where(o["floor_acceleration"] > self.detect_floor_g * G, self._above + 1, 0)
            trigger |= self._above >= self.detect_samples
        if self.detect_stroke_m is not None:
            trigger |= o["stroke"] > self.detect_stroke_m
        return trigger


class RideKnownOnset(RideCrashSwitched):
    """A privileged diagnostic, not a controller: ``ride-crash-switched-co`` told each crash's onset.

    It switches to its crash part at the first decision at or after the onset, with the crash part's clock
    reading the time since the onset exactly, so its crash figures against ``ride-crash-switched-co``'s (the
    same parts, with the detector) are what detection costs, and against the crash-only controller's what is
    left: the crash met on the moving, vibrating suspension.  ``uses_onset``: the ride runner
    (:func:`crashseat_env.reports.ride_results.run_ride`) gives it ``onset_s`` (s from the segment's start; inf
    without a crash) after the env's reset; it refuses to act without them."""

    uses_onset = True

    def __init__(self, crash_policy: Policy, name: str = "ride-known-onset-co", ride_policy: Policy | None = None):
        super().__init__(crash_policy, name=name,
                         ride_policy=RideClippedOptimal() if ride_policy is None else ride_policy)
        self.onset_s = None

    def _triggered(self, o: dict, t: np.ndarray) -> np.ndarray:
        onset = None if self.onset_s is None else np.asarray(self.onset_s, dtype=np.float64)
        if onset is None or onset.shape != t.shape:
            raise ValueError(f"{self.name} needs each system's crash onset (onset_s, shape {t.shape}): a privileged "
                             "diagnostic, it runs only through crashseat_env.reports.ride_results.run_ride")
        return t >= onset - 1e-9 * self._dt


def get_ride_policy(name: str, crash_policy: Policy | None = None) -> Policy:
    """A ride-and-crash yardstick by name (:data:`RIDE_POLICY_NAMES`); ``crash_policy`` replaces the switched
    controllers' crash part."""
    from .feedback import tuned

    if name == "ride-passive":
        return RidePassive()
    if name == "ride-flea":
        return RideFlea()
    if name == "ride-skyhook":
        return RideSkyhook()
    if name == "ride-switched":     # the command as it is: detected past the ride travel, a fixed load brakes late
        return RideCrashSwitched(crash_policy or tuned("vlea"), detect_floor_g=None, name="ride-switched", spring=None)
    if name == "ride-crash-switched":
        return RideCrashSwitched(crash_policy or tuned("soft-landing-feedback"))
    if name == "ride-skyhook-onoff":
        return RideSkyhookOnOff()
    if name == "ride-hybrid":
        return RideHybrid()
    if name == "ride-balance":
        return RideBalance()
    if name == "ride-clipped-optimal":
        return RideClippedOptimal()
    if name == "ride-crash-switched-sky":
        return RideCrashSwitched(crash_policy or tuned("soft-landing-feedback"),
                                 gain_Ns_per_m=TUNED_RIDE_GAINS["ride-skyhook"]["gain_Ns_per_m"],
                                 name="ride-crash-switched-sky")
    if name == "ride-known-onset-co":
        return RideKnownOnset(crash_policy or tuned("soft-landing-feedback"))
    if name == "ride-crash-switched-co":
        return RideCrashSwitched(crash_policy or tuned("soft-landing-feedback"), ride_policy=RideClippedOptimal(),
                                 name="ride-crash-switched-co")
    raise ValueError(f"unknown ride policy {name!r}; valid: {', '.join(RIDE_POLICY_NAMES)}")
