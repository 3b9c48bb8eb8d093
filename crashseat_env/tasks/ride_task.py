"""The ride-and-crash task on the simulator: flight segments, the ride observation, reward and summary.

This module owns what the ride-and-crash task adds to the crash task (:mod:`crashseat_env.tasks.task`), as pure
functions on batches, one small streaming filter and the task's per-system state (:class:`RideTaskState`); the
task's functions at the end (``new_state``, ``prepare_episode``, ``reset_rows``, ``reward``, ``terminate``,
``summary``) make :data:`crashseat_env.tasks.registry.RIDE_CRASH`, and :mod:`crashseat_env.envs.ride_env` names its
Gymnasium env.  It knows nothing of Gymnasium, and imports :mod:`crashseat_env.physics.ride` (SciPy's signal module)
only when a ride config, segment or filter is made.

**A flight segment** (:func:`flight_fields`) is ``segment_s`` seconds of flight on the seat suspension
(docs/MODEL.md, "Seat suspension for flight"), the floor carrying rotor-harmonic vibration
(:func:`crashseat_env.physics.ride.rotor_vibration`).  With probability ``crash_probability`` the crash pulse of the
system's scenario arrives at a random control step in ``crash_time_range_s``; the controller is not told when.
Every segment is flown at a descent rate, the sink rate of the scenario's pulse, whether or not the crash comes,
so the sensed descent rate does not reveal the crash.  The floor history is put in the simulator's pulse-table
form, sampled at the control step: the vibration plus the crash pulse shifted to its start.  The crash starts on
the control grid, so the simulator sees the crash task's samples of the pulse, shifted.  In the simulator's
fields of a ride system, ``pulse_dv_mps`` is the segment's descent rate, ``pulse_peak_g`` the crash's peak (0
without a crash) and ``pulse_duration_s`` the time the crash pulse ends (after the segment without one).

**The ride metrics** of ISO 2631-1 (:mod:`crashseat_env.physics.ride`) are taken over the segment's flight, from
``ride_settle_s`` (by default ``"auto"``: each system's own settling time, :func:`episode_settle_s`, once the
start-up transient from the 1 g rest is down to 2 %) to the crash's onset or the segment's end:
the W_k-weighted RMS seat acceleration ``ride_aw_mps2``, the vibration dose value ``ride_vdv``, SEAT %
``ride_seat_pct`` (seat over floor, both weighted), the largest suspension travel ``ride_travel_max_m`` and
whether the stroke left the ride travel in flight (``ride_travel_exceeded``).  The weighting runs as a causal
filter step by step (:class:`WkStream`), bitwise the sections of :func:`crashseat_env.physics.ride.wk_sos`, so the
figures equal :func:`crashseat_env.physics.ride.weighted_rms` of the recorded flight (tests/test_ride_env.py).

**The ride observation** (``observe="ride"``), each value in SI units over its scale (:data:`RIDE_OBS`): the
crash task's seat and floor sensors without its clock (there is no "time since impact" before a crash is
detected), the seat-pan weight and the descent rate, then the seat and floor accelerations at ride scale (1 g)
and the stroke over the ride travel.
"""
from __future__ import annotations

import dataclasses
import math
from dataclasses import dataclass
from typing import Any, ClassVar

import numpy as np

from crashseat_env.physics import dynamics as dyn
from crashseat_env.physics.rows import update_systems_from
from crashseat_env.common import rng
from . import task
from crashseat_env.common.checks import finite_number
from .config import EnvConfig
from crashseat_env.physics.params import (MR_MAX_FORCE_N, SUGGESTED_SUSPENSION_STIFFNESS_N_PER_M,
                                              SUSPENSION_TRAVEL_M, make_params)
from crashseat_env.physics.pulses import G, pulse_accel

#: Stream id of the segment draws (whether and when the crash comes; registered in :mod:`crashseat_env.common.rng`).
STREAM_FLIGHT = rng.STREAM_FLIGHT
#: The segment (episode) length of CrashSeatRide-v1, s: long enough for every system of the default ranges to
#: settle (``ride_settle_s="auto"``: up to about 3.7 s, 110 kg with 20 kg of equipment) and fly 2 s or more.
DEFAULT_SEGMENT_S = 6.0
DEFAULT_CRASH_PROBABILITY = 0.5
#: When the ride metrics and the ride reward start: ``"auto"``, per system and episode, once the start-up
#: transient from the 1 g rest has decayed to 2 % (:func:`crashseat_env.physics.ride.settle_time_s`: the suspension's
#: mode and the W_k filter's own start-up, 2.2-3.7 s over the default ranges), or a number of seconds.
DEFAULT_RIDE_SETTLE_S = "auto"
#: The earliest crash onset (s) of the default crash window when the settling is ``"auto"``.
AUTO_CRASH_EARLIEST_S = 0.5
#: Seconds the segment keeps after the latest crash onset (the crash task's 0.25 s episode).
CRASH_TAIL_S = 0.25

#: The ride observation: (name, scale).  Indices 0-6 are the crash task's, 7 and 8 its seat-pan weight and
#: the descent rate (its index 9, here latched at the segment's start, before any crash).
RIDE_OBS = (
    ("stroke", 0.381), ("stroke_rate", 10.0), ("seat_velocity", 15.0), ("seat_acceleration", 50.0 * G),
    ("floor_velocity", 15.0), ("floor_acceleration", 50.0 * G), ("damper_force", MR_MAX_FORCE_N),
    ("seat_pan_weight", 1500.0), ("descent_velocity", 15.0),
    ("seat_acceleration_ride", G), ("floor_acceleration_ride", G), ("stroke_ride", SUSPENSION_TRAVEL_M),
)
RIDE_OBS_NAMES = tuple(name for name, _ in RIDE_OBS)
_RIDE_SCALE = np.array([s for _, s in RIDE_OBS])
#: The reward term the ride task adds to the crash task's (task.REWARD_TERMS).
RIDE_REWARD_TERMS = ("reward_ride",)
#: The ride summary keys added to the crash task's (task.SUMMARY_FIELDS) at an episode's end.
RIDE_SUMMARY_FIELDS = ("crash", "crash_time_s", "ride_settle_s", "flight_s", "ride_aw_mps2", "ride_vdv",
                       "ride_floor_aw_mps2", "ride_seat_pct", "ride_travel_max_m", "ride_travel_exceeded")


# ------------------------------------------------------------------------------------------ configuration
@dataclass(frozen=True)
class RideRewardWeights(task.RewardWeights):
    """The crash task's weights plus ``ride``: per (m/s^2)^2 s of W_k-weighted seat acceleration in flight; its
    ``peak`` stays 1, the weight the ride task was built and trained with."""

    peak: float = 1.0
    ride: float = 1.0


@dataclass(frozen=True)
class RideConfig(EnvConfig):
    """The arguments of :class:`~crashseat_env.envs.ride_env.CrashSeatRideVectorEnv`: every
    :class:`~crashseat_env.tasks.config.EnvConfig` field (with ``observe="ride"``) plus the flight segment's.

    The episode lasts ``segment_s`` unless ``max_episode_s`` or ``max_episode_steps`` says otherwise (a crash
    episode may end sooner, at the crash task's rest test)."""

    OBSERVE_MODES: ClassVar[tuple] = ("ride",)
    WEIGHTS: ClassVar[type] = RideRewardWeights

    observe: str = "ride"
    segment_s: float = DEFAULT_SEGMENT_S
    crash_probability: float = DEFAULT_CRASH_PROBABILITY
    crash_time_range_s: Any = None          # (earliest, latest) onset; None: (settle or 0.5 s, segment_s - 0.25)
    ride_settle_s: Any = DEFAULT_RIDE_SETTLE_S   # "auto" (per system: ride.settle_time_s) or seconds
    vibration: Any = None                   # dict of rotor_vibration arguments (ride.VIBRATION_ARGS)
    suspension_stiffness_N_per_m: float = SUGGESTED_SUSPENSION_STIFFNESS_N_PER_M
    suspension_travel_m: float = SUSPENSION_TRAVEL_M
    suspension_preload_fraction: float = 1.0
    device: Any = None                      # the MR device at ride speeds: None, a ride.DEVICE_PRESETS name or a dict

    def __post_init__(self):
        from .config import MAX_EPISODE_S_LIMIT

        seg = finite_number("segment_s", self.segment_s, strictly_positive=True)
        if seg > MAX_EPISODE_S_LIMIT:
            raise ValueError(f"segment_s must be at most {MAX_EPISODE_S_LIMIT:g} s, got {self.segment_s!r}")
        super().__post_init__()
        p = self.crash_probability
        if isinstance(p, bool) or finite_number("crash_probability", p) < 0 or p > 1:
            raise ValueError(f"crash_probability must be a number in [0, 1], got {p!r}")
        if isinstance(self.ride_settle_s, str):
            if self.ride_settle_s != "auto":
                raise ValueError(f"ride_settle_s must be 'auto' or a number of seconds, got {self.ride_settle_s!r}")
            # scipy.signal: imported by the ride task alone
            from crashseat_env.physics.ride import SETTLE_FRACTION, wk_decay_rate
            least = math.log(1.0 / SETTLE_FRACTION) / wk_decay_rate()
            if seg <= least:
                raise ValueError(f"ride_settle_s = 'auto' settles no system before {least:.2f} s (the W_k filter's "
                                 f"start-up), so segment_s = {seg:g} s holds no settled flight: give a longer "
                                 "segment_s, or ride_settle_s in seconds")
        else:
            settle = finite_number("ride_settle_s", self.ride_settle_s, non_negative=True)
            if settle >= seg:
                raise ValueError(f"ride_settle_s must be shorter than segment_s = {seg:g} s, got {settle!r}")
        lo, hi = self.crash_window()
        if not (0.0 <= lo <= hi <= seg):
            raise ValueError(f"crash_time_range_s must be (earliest, latest) with 0 <= earliest <= latest <= "
                             f"segment_s = {seg:g}, got {self.crash_time_range_s!r}")
        k_lo, k_hi = _window_steps(lo, hi, float(self.dt))
        if k_lo > k_hi:
            raise ValueError(f"crash_time_range_s {self.crash_time_range_s!r} holds no control step (dt = "
                             f"{float(self.dt):g} s); a crash starts on the control grid")
        if self.weights.peak_rel:
            raise ValueError("reward weight peak_rel is not defined for the ride task (its pulse duration is the "
                             "crash's end in the segment); leave it at 0")
        vib = self.vibration
        if vib is not None:
            from crashseat_env.physics import ride          # scipy.signal: imported by the ride task alone
            if not isinstance(vib, dict):
                raise ValueError(f"vibration must be None or a dict of {', '.join(ride.VIBRATION_ARGS)}, "
                                 f"got {vib!r}")
            unknown = sorted(set(vib) - set(ride.VIBRATION_ARGS))
            if unknown:
                raise ValueError(f"unknown vibration key(s) {unknown}; valid: {', '.join(ride.VIBRATION_ARGS)}")

            # the same checks a segment's draw makes, now
            ride.rotor_vibration(min(seg, 0.1), 1.0 / float(self.dt), **vib)
        make_params(**self.model_params())        # the suspension's checks, with the parameter's name

    @property
    def episode_s(self) -> float:
        """The episode length (s): ``max_episode_s`` if given, else the segment, cut to ``max_episode_steps``
        x ``dt`` if that is shorter (``gym.make_vec`` passes the registered 3000 steps every time)."""
        if self.max_episode_s is not None:
            return self.max_episode_s
        if self.max_episode_steps is not None:
            return min(float(self.segment_s), int(self.max_episode_steps) * float(self.dt))
        return float(self.segment_s)

    @property
    def auto_settle(self) -> bool:
        """Whether each system's records start at its own settling time (``ride_settle_s="auto"``)."""
        return isinstance(self.ride_settle_s, str)

    def crash_window(self) -> tuple[float, float]:
        """The (earliest, latest) crash onset (s from the segment's start); by default from the settling (a
        number) or :data:`AUTO_CRASH_EARLIEST_S` (``"auto"``) to :data:`CRASH_TAIL_S` before the segment's end."""
        r = self.crash_time_range_s
        if r is None:
            lo = AUTO_CRASH_EARLIEST_S if self.auto_settle else float(self.ride_settle_s)
            return lo, max(lo, float(self.segment_s) - CRASH_TAIL_S)
        try:
            lo, hi = (float(x) for x in r)
        except (TypeError, ValueError):
            raise ValueError(f"crash_time_range_s must be None or a pair (earliest, latest) in s, "
                             f"got {r!r}") from None
        if not (math.isfinite(lo) and math.isfinite(hi)):
            raise ValueError(f"crash_time_range_s must be finite, got {r!r}")
        return lo, hi

    def model_params(self) -> dict:
        """The suspension's and the device's (``device``, :func:`crashseat_env.physics.ride.device_params`)
        :func:`~crashseat_env.physics.params.make_params` arguments, shared by every system."""
        device = {}
        if self.device is not None:
            from crashseat_env.physics.ride import device_params     # scipy.signal: imported by the ride task alone
            device = device_params(self.device)
        return {"suspension_stiffness_N_per_m": self.suspension_stiffness_N_per_m,
                "suspension_travel_m": self.suspension_travel_m,
                "suspension_preload_fraction": self.suspension_preload_fraction, **device}


# ----------------------------------------------------------------------------------------- flight segments
def _window_steps(lo: float, hi: float, dt: float) -> tuple[int, int]:
    """The first and last control step in the crash window [lo, hi] (s)."""
    return int(math.ceil(lo / dt - 1e-9)), int(math.floor(hi / dt + 1e-9))


def crash_draws(seeds, episodes, cfg: RideConfig) -> tuple[np.ndarray, np.ndarray]:
    """Whether each system's segment ends in a crash (bool (n,)) and its onset step (int (n,); -1 without one),
    counter-based on (seed, episode), so independent of the batch and of when the system reset."""
    seeds = np.asarray(seeds, dtype=np.uint64)
    episodes = np.asarray(episodes).astype(np.uint64)
    crash = rng.uniform(seeds, episodes, STREAM_FLIGHT, 0) < float(cfg.crash_probability)
    dt = float(cfg.dt)
    k_lo, k_hi = _window_steps(*cfg.crash_window(), dt)
    u = rng.uniform(seeds, episodes, STREAM_FLIGHT, 1)
    k = k_lo + np.minimum((u * (k_hi - k_lo + 1)).astype(np.int64), k_hi - k_lo)
    return crash, np.where(crash, k, -1)


def _crash_on_grid(table: np.ndarray, table_dt: np.ndarray, onset_step: np.ndarray, n_samples: int,
                   dt: float) -> np.ndarray:
    """The crash pulses (rows of ``table`` at ``table_dt``) sampled at ``(k - onset_step) * dt`` for
    k = 0..n_samples-1 by :func:`crashseat_env.physics.pulses.pulse_accel` itself, one call for every sample (0 before
    the onset and without a crash, ``onset_step`` -1)."""
    n, k_tab = table.shape
    out = np.zeros((n, n_samples))
    rows = np.nonzero(onset_step >= 0)[0]
    if rows.size == 0:
        return out
    tab = np.ascontiguousarray(table[rows])
    t_rel = (np.arange(n_samples)[None, :] - onset_step[rows, None]) * dt          # the crash task's t = k dt
    # every sample as one "system" of pulse_accel: its row's table through the flat buffer and row offsets
    offsets = np.repeat(np.arange(rows.size) * k_tab, n_samples)
    out[rows] = pulse_accel(t_rel.ravel(), tab, np.repeat(table_dt[rows], n_samples), tab.ravel(),
                            offsets).reshape(rows.size, n_samples)
    return out


def flight_fields(crash_pulses: dict, seeds, episodes, cfg: RideConfig) -> tuple[dict, np.ndarray]:
    """The simulator's per-episode fields (:data:`~crashseat_env.physics.rows.EPISODE_FIELDS`) of the flight
    segments of n systems, and their crash onset times (s; inf without a crash).

    ``crash_pulses`` holds the systems' crash pulses in the simulator's fields (``pulse_name``,
    ``pulse_table``, ``pulse_table_dt_s``, ``pulse_dv_mps``, ``pulse_peak_g``, ``pulse_duration_s``,
    ``mr_lag_s``), one row each."""
    from crashseat_env.physics import ride

    dt = float(cfg.dt)
    seg_steps = int(round(cfg.episode_s / dt))
    n_samples = seg_steps + 2                    # the last step's end and one more sample for its hold
    seeds = np.asarray(seeds, dtype=np.uint64)
    crash, onset = crash_draws(seeds, episodes, cfg)
    vib = ride.rotor_vibration(n_samples * dt, 1.0 / dt, seed=seeds, episode=np.asarray(episodes).astype(np.uint64),
                               **(cfg.vibration or {}))[:, :n_samples]
    table = vib + _crash_on_grid(np.asarray(crash_pulses["pulse_table"], dtype=np.float64),
                                 np.asarray(crash_pulses["pulse_table_dt_s"], dtype=np.float64), onset, n_samples, dt)
    table[:, -1] = 0.0                           # a table ends in 0 (the simulator's convention)
    onset_s = np.where(crash, onset * dt, np.inf)
    duration = np.asarray(crash_pulses["pulse_duration_s"], dtype=np.float64)
    names = tuple(("flight+" + str(name)) if c else "flight" for name, c in zip(crash_pulses["pulse_name"], crash))
    fields = {"pulse_name": names, "pulse_table": table, "pulse_table_dt_s": np.full(len(seeds), dt),
              "pulse_dv_mps": np.asarray(crash_pulses["pulse_dv_mps"], dtype=np.float64).copy(),
              "pulse_peak_g": np.where(crash, crash_pulses["pulse_peak_g"], 0.0),
              "pulse_duration_s": np.where(crash, onset * dt + duration, seg_steps * dt + 1.0),
              "mr_lag_s": np.asarray(crash_pulses["mr_lag_s"], dtype=np.float64).copy()}
    return fields, onset_s


def crash_pulse_fields(params, idx) -> dict:
    """The crash pulses of systems ``idx`` of a :class:`~crashseat_env.physics.params.SimParams`, as the fields of
    :func:`flight_fields` (copies)."""
    idx = np.asarray(idx, dtype=np.intp)
    return {"pulse_name": tuple(params.pulse_name[i] for i in idx), "pulse_table": params.pulse_table[idx].copy(),
            **{name: np.asarray(getattr(params, name))[idx].copy() for name in
               ("pulse_table_dt_s", "pulse_dv_mps", "pulse_peak_g", "pulse_duration_s", "mr_lag_s")}}


# --------------------------------------------------------------------------------------- the W_k weighting
class WkStream:
    """The W_k weighting (:func:`crashseat_env.physics.ride.wk_sos`) as a causal filter of m signals, one sample per
    call: the transposed direct form II that ``scipy.signal.sosfilt`` uses, section by section, from rest."""

    def __init__(self, m: int, fs: float):
        from crashseat_env.physics import ride

        self.sos = ride.wk_sos(fs)
        self.z = np.zeros((self.sos.shape[0], 2, m))

    def reset(self, cols) -> None:
        self.z[:, :, cols] = 0.0

    def step(self, x: np.ndarray) -> np.ndarray:
        y = np.asarray(x, dtype=np.float64)
        for j, (b0, b1, b2, _, a1, a2) in enumerate(self.sos):      # four sections, not systems
            z = self.z[j]
            out = b0 * y + z[0]
            z[0] = b1 * y - a1 * out + z[1]
            z[1] = b2 * y - a2 * out
            y = out
        return y


# ------------------------------------------------------------------------------------------ observation
def observe(model: dyn.SimModel, out: dyn.StepOutputs) -> np.ndarray:
    """The noise-free ride observation (n, 12), float64, scaled and clipped (:data:`RIDE_OBS`)."""
    p = model.params
    cols = [out.stroke_m, out.stroke_rate_mps, out.seat_vel_mps, out.seat_acc_mps2, out.floor_vel_mps,
            out.floor_acc_mps2, out.ea_force_N, model.static_load_N[:, 3], -p.pulse_dv_mps, out.seat_acc_mps2,
            out.floor_acc_mps2, out.stroke_m * (SUSPENSION_TRAVEL_M / p.suspension_travel_m)]
    obs = np.empty((model.n, len(cols)))
    for j, col in enumerate(cols):
        np.divide(col, _RIDE_SCALE[j], out=obs[:, j])
    return np.clip(obs, -task.OBS_BOUND, task.OBS_BOUND, out=obs)


# ------------------------------------------------------------------------------- flight accumulators
@dataclass
class RideState:
    """Per-system running quantities of a segment's flight (n,), owned and updated in place by the env."""

    onset_s: np.ndarray          # crash onset (s; inf without a crash)
    settle_s: np.ndarray         # when the records start (s)
    aw2_sum: np.ndarray          # sum of weighted seat acceleration^2 over the flight steps
    aw4_sum: np.ndarray
    floor_aw2_sum: np.ndarray
    flight_steps: np.ndarray
    travel_max_m: np.ndarray     # largest |stroke| in flight
    travel_exceeded: np.ndarray  # the stroke left the ride travel in flight

    @classmethod
    def new(cls, n: int) -> "RideState":
        z = np.zeros(n)
        return cls(np.full(n, np.inf), z.copy(), z.copy(), z.copy(), z.copy(), np.zeros(n, np.int64), z.copy(),
                   np.zeros(n, bool))

    def reset_rows(self, idx, onset_s, settle_s) -> None:
        for f in dataclasses.fields(self):
            getattr(self, f.name)[idx] = 0
        self.onset_s[idx] = onset_s
        self.settle_s[idx] = settle_s


def ride_step(rs: RideState, wk: WkStream, model: dyn.SimModel, out: dyn.StepOutputs):
    """Weight this step's seat and floor accelerations, fold the flight steps into ``rs`` (in place) and return
    the weighted seat acceleration (n,) and the flight mask (n,) (settled, from ``rs.settle_s``, and before the
    crash's onset)."""
    n = model.n
    aw = wk.step(np.concatenate([out.seat_acc_mps2, out.floor_acc_mps2]))
    seat_aw, floor_aw = aw[:n], aw[n:]
    flight = (out.t_s >= rs.settle_s - 1e-12) & (out.t_s <= rs.onset_s + 1e-12)
    sq = seat_aw * seat_aw
    rs.aw2_sum += np.where(flight, sq, 0.0)
    rs.aw4_sum += np.where(flight, sq * sq, 0.0)
    rs.floor_aw2_sum += np.where(flight, floor_aw * floor_aw, 0.0)
    rs.flight_steps += flight
    travel = np.abs(out.stroke_m)
    rs.travel_max_m[:] = np.where(flight, np.maximum(rs.travel_max_m, travel), rs.travel_max_m)
    rs.travel_exceeded |= flight & ((out.stroke_m > model.params.suspension_travel_m) | (out.end_stop_N > 0))
    return seat_aw, flight


def ride_summary(rs: RideState, dt: float) -> dict:
    """The flight's ride metrics, arrays (n,): NaN where the segment had no settled flight."""
    steps = rs.flight_steps
    some = steps > 0
    safe = np.maximum(steps, 1)
    aw = np.where(some, np.sqrt(rs.aw2_sum / safe), np.nan)
    floor_aw = np.where(some, np.sqrt(rs.floor_aw2_sum / safe), np.nan)
    with np.errstate(divide="ignore", invalid="ignore"):
        seat_pct = np.where(some & (floor_aw > 0), 100.0 * aw / floor_aw, np.nan)
    crash = np.isfinite(rs.onset_s)
    return {"crash": crash, "crash_time_s": np.where(crash, rs.onset_s, np.nan), "ride_settle_s": rs.settle_s.copy(),
            "flight_s": steps * dt,
            "ride_aw_mps2": aw, "ride_vdv": np.where(some, (rs.aw4_sum * dt) ** 0.25, np.nan),
            "ride_floor_aw_mps2": floor_aw, "ride_seat_pct": seat_pct,
            "ride_travel_max_m": rs.travel_max_m.copy(), "ride_travel_exceeded": rs.travel_exceeded.copy()}


# ------------------------------------------------------------------------ the task's functions (tasks.py)
@dataclass
class RideTaskState:
    """The ride task's per-system state (n,), owned by the env and updated in place: the crash task's
    :class:`~crashseat_env.tasks.task.TaskState` (replaced every step, as the crash task's is), the flight's
    accumulators, the W_k filter of the seat and floor accelerations, each segment's crash onset and the crash
    pulses of the systems' scenarios (the simulator's pulse fields hold the flight segment instead)."""

    crash: task.TaskState
    ride: RideState
    wk: WkStream
    onset_s: np.ndarray          # crash onset in the current segment (s; inf without a crash)
    settle_s: np.ndarray         # when the current segment's records start (s)
    crash_pulses: dict           # the scenarios' crash pulses, as crash_pulse_fields gives them


def new_state(cfg: RideConfig, model: dyn.SimModel) -> RideTaskState:
    n = model.n
    return RideTaskState(task.new_task_state(model), RideState.new(n), WkStream(2 * n, 1.0 / model.dt),
                         np.full(n, np.inf), np.zeros(n), crash_pulse_fields(model.params, np.arange(n)))


def keep_crash_pulses(st: RideTaskState, fields, idx: np.ndarray, rows: np.ndarray) -> None:
    """Keep, in ``st.crash_pulses``, the crash pulses that systems ``idx`` draw for their next episode: rows
    ``rows`` of ``fields`` (the episode fields of a scenario draw, a mapping or a SimParams holding the
    simulator's pulse fields)."""
    get = fields.__getitem__ if isinstance(fields, dict) else (lambda name: getattr(fields, name))
    old = st.crash_pulses
    table = np.asarray(get("pulse_table"), dtype=np.float64)
    k_old, k_new = old["pulse_table"].shape[1], table.shape[1]
    if k_new > k_old:
        wide = np.zeros((old["pulse_table"].shape[0], k_new))
        wide[:, :k_old] = old["pulse_table"]
        old["pulse_table"] = wide
    old["pulse_table"][idx] = 0.0
    old["pulse_table"][idx, :k_new] = table[rows]
    names = list(old["pulse_name"])
    labels = get("pulse_name")
    for i, r in zip(idx.tolist(), rows.tolist()):
        names[i] = labels[r]
    old["pulse_name"] = tuple(names)
    for name in ("pulse_table_dt_s", "pulse_dv_mps", "pulse_peak_g", "pulse_duration_s", "mr_lag_s"):
        old[name][idx] = np.asarray(get(name), dtype=np.float64)[rows]


def prepare_episode(st: RideTaskState, cfg: RideConfig, model: dyn.SimModel, sampler, idx: np.ndarray, seeds,
                    episodes, options) -> bool:
    """The next episode of systems ``idx``: their scenarios drawn (``sampler``: the env's
    :class:`~crashseat_env.tasks.scenarios.ScenarioSampler`) with the crash pulses the draw gives kept in ``st``, and
    the simulator given the scenarios' rows and the flight segments (:func:`flight_fields`) in one update.
    True if the scenario draw changed any system's rows."""
    parts, episode = sampler.prepare(idx, seeds, episodes, options)
    for ix, fields, rows in episode:
        keep_crash_pulses(st, fields, np.asarray(ix, dtype=np.intp), np.asarray(rows, dtype=np.intp))
    crash = {k: (tuple(v[i] for i in idx) if k == "pulse_name" else v[idx]) for k, v in st.crash_pulses.items()}
    fields, onset_s = flight_fields(crash, seeds, episodes, cfg)
    update_systems_from(model, parts, [(idx, fields, np.arange(idx.size))], copy=getattr(sampler, "row_copy", None))
    st.onset_s[idx] = onset_s
    st.settle_s[idx] = episode_settle_s(cfg, model, idx)
    return bool(parts or episode)


def episode_settle_s(cfg: RideConfig, model: dyn.SimModel, idx: np.ndarray) -> np.ndarray:
    """When the records of systems ``idx`` start (s, (len(idx),)): ``ride_settle_s``, or with ``"auto"`` each
    system's :func:`crashseat_env.physics.ride.settle_time_s` (its suspension's mode and the W_k filter's start-up down
    to 2 %; a system without a spring, the W_k filter's alone), from the model's rows of this episode."""
    if not cfg.auto_settle:
        return np.full(np.size(idx), float(cfg.ride_settle_s))
    from crashseat_env.physics import ride
    return ride.settle_time_s(None, model=model, rows=idx, strict=False)


def reset_rows(st: RideTaskState, cfg: RideConfig, model: dyn.SimModel, idx: np.ndarray) -> None:
    """Put systems ``idx`` of ``st`` at the start of their segment, in place."""
    task.reset_task_rows(st.crash, model, idx)
    st.ride.reset_rows(idx, st.onset_s[idx], st.settle_s[idx])
    st.wk.reset(np.concatenate([idx, idx + model.n]))


def observe_ride(model: dyn.SimModel, state, out: dyn.StepOutputs, mode: str = "ride") -> np.ndarray:
    """:func:`observe` with the signature of a task's observation (the simulator state is not read)."""
    return observe(model, out)


def reward(st: RideTaskState, weights: RideRewardWeights, cfg: RideConfig, model: dyn.SimModel,
           out: dyn.StepOutputs):
    """This step's reward (n,): the crash task's terms (:func:`crashseat_env.tasks.task.reward`) plus
    ``reward_ride``, ``-ride * a_w^2 * dt`` in the flight steps; its terms; and ``st`` advanced."""
    rew, terms, st.crash = task.reward(weights, model, st.crash, out)
    seat_aw, flight = ride_step(st.ride, st.wk, model, out)
    r_ride = np.where(flight, -weights.ride * seat_aw * seat_aw * model.dt, 0.0)
    terms["reward_ride"] = r_ride
    return rew + r_ride, terms, st


def terminate(st: RideTaskState, cfg: RideConfig, model: dyn.SimModel, out: dyn.StepOutputs,
              end_stop_limit_mps=None):
    """The crash task's termination (its rest test once the crash pulse is over; the fast end-stop entry)."""
    terminated, st.crash = task.termination(model, st.crash, out, end_stop_limit_mps)
    return terminated, st


def summary(st: RideTaskState, cfg: RideConfig, model: dyn.SimModel, injury_summary) -> dict:
    """The crash task's summary (over the whole segment) and the flight's ride metrics, arrays (n,)."""
    return {**task.summary_arrays(injury_summary, model), **ride_summary(st.ride, model.dt)}
