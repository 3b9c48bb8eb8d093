"""Results of the ride-and-crash task: ride comfort in flight, crash protection, false alarms, latency.

This module owns the ride task's measurement and its section of docs/RESULTS.md (``crashseat results``), and
``crashseat ride`` (one or more controllers, a table and JSON).  Three batches per controller, each one array
step of :class:`~crashseat_env.envs.ride_env.CrashSeatRideVectorEnv`:

- **crashes**: the crash task's default grid (occupants 5F / 50M / 95M, pulses paper / sled / severe / far27,
  equipment 0 / 20 kg), each crash arriving at a random moment of a 3 s segment (onsets drawn from seed
  :data:`SCORED_SEED`), for the crash metrics: peak lumbar load over IARV and end-stop hits.  The same 24
  crashes run on the crash task (:func:`crashseat_env.evaluation.evaluate.run_policy`) for the crash-only controllers,
  so that "within 3 % of the best crash-only controller" compares like with like.
- **flight**: :data:`FLIGHT_SYSTEMS` segments of :data:`FLIGHT_SEGMENT_S` without a crash (about 10^4 flight
  seconds after the settling time), occupants cycling through the grid's, for the ride metrics (W_k a_w,
  VDV, SEAT %) and the false alarms.
- A controller **responds to a crash** at its first command of at least :data:`RESPONSE_FORCE_N` (2 kN; ride
  control needs tens of newtons): the latency is that step's time less the crash's onset, and a **false alarm**
  is such a command during a flight without a crash.  A switched controller's own detector
  (``detected_s``) is reported beside it.

The flight records start settled (:func:`flight_settle_s`), and :func:`measure` scores every controller's ride
against two references: the device's off-state (``ride-passive``) and the best passive damper (``best-passive``,
:func:`passive_damper`).  It also owns the ride yardsticks' tuning (:func:`tune_yardsticks`,
:func:`tune_clipped_optimal`), the device's design-variable sweep (:func:`device_sweep`) and docs/MODEL.md's ride
tables (``python -m crashseat_env.reports.ride_results --model-tables``: :func:`model_tables` into the marked sections
:data:`MODEL_SECTIONS`); ``env_kwargs`` choose the vibration preset and the device (``device``:
:data:`crashseat_env.physics.ride.DEVICE_PRESETS`).
"""
from __future__ import annotations

import json
import math
import time

import numpy as np
from gymnasium.vector import AutoresetMode

from crashseat_env.evaluation.evaluate import (DEFAULT_EQUIPMENT, DEFAULT_OCCUPANTS, DEFAULT_PULSES, make_grid,
                                                   run_policy)
from crashseat_env.evaluation.policy import CallablePolicy
from crashseat_env.envs.ride_env import CrashSeatRideVectorEnv
from crashseat_env.evaluation.runner import play
from crashseat_env.tasks.registry import RIDE_CRASH

SCORED_SEED = 0
FLIGHT_SEED = 1_000_000
#: The skyhook sweep's flights: drawn apart from the scored ones.
SWEEP_SEED = 2_000_000
SWEEP_GAINS_NS_PER_M = (0.0, 100.0, 300.0, 1000.0, 1633.0, 3000.0)
SWEEP_SYSTEMS = 105
FLIGHT_SEGMENT_S = 10.0
#: Flight segments of the RESULTS table: x 6.48 s of settled flight (10 s less the default grid's longest settling
#: time, 3.52 s, 95M with 20 kg of equipment; :func:`flight_settle_s`) = 10,005 s (tests/test_ride_baselines.py).
FLIGHT_SYSTEMS = 1544
#: The flight seconds the table's false-alarm target counts.
TARGET_FLIGHT_S = 10_000.0
#: The most flight segments one measurement runs: 10^5 flight seconds, about 6.5 GB of memory (0.64 MB a 10 s
#: segment) and some 15 minutes on 2 cores.
MAX_FLIGHT_SYSTEMS = 10_000
RESPONSE_FORCE_N = 2000.0
#: The controllers of the RESULTS section: the ride yardsticks, then the switched one with the shipped learned
#: crash controller as its crash part, the learned ride controller and its first version (trained on this,
#: the ``tones`` preset; versions 2 and 3 were trained on ``helicopter``).
RIDE_CONTROLLERS = ("ride-passive", "ride-flea", "ride-skyhook", "ride-switched", "ride-crash-switched",
                    "ride-crash-switched+pretrained", "pretrained-ride", "pretrained-ride-v1")
#: The second ride table of RESULTS: the controllers measured again on the ``helicopter`` vibration preset (the
#: rotor with a 1/rev tone and manoeuvre content, where semi-active control can win; docs/MODEL.md), the
#: clipped-optimal law (tuned there) and its switched controller among them, that controller's diagnostic twin
#: told each crash's onset (what detection costs), and the learned controller's current version (cloned from the
#: spring-compensated teacher) beside its third (the uncompensated teacher), both trained there on v1's segments.
HELICOPTER_CONTROLLERS = ("ride-skyhook", "ride-clipped-optimal", "ride-crash-switched-co+pretrained",
                          "ride-known-onset-co+pretrained", "pretrained-ride", "pretrained-ride-v3")
HELICOPTER_ENV = {"vibration": {"preset": "helicopter"}}
#: The third ride table of RESULTS: the helicopter spectrum again on the sourced off-state yield (the ``mr-yield``
#: device preset), for the best ride yardstick, its switched controller and the learned controller, whose gains
#: and training are the default (``ideal``) device's.
YIELD_CONTROLLERS = ("ride-clipped-optimal", "ride-crash-switched-co+pretrained", "pretrained-ride")
YIELD_ENV = {**HELICOPTER_ENV, "device": "mr-yield"}
#: The controllers whose targets a RESULTS ride table states (those it measured).
TARGET_CONTROLLERS = ("pretrained-ride", "ride-crash-switched+pretrained", "ride-crash-switched",
                      "ride-clipped-optimal", "ride-crash-switched-co+pretrained")
#: The shipped learned ride-and-crash controller (agents/pretrained/ride/), whose targets RESULTS states.
LEARNED_RIDE_POLICY = "pretrained-ride"
#: The crash task's controllers the ride controllers' crash metrics are compared with (on the same crashes).
CRASH_ONLY = ("soft-landing-feedback", "pretrained", "oracle")
#: The ride targets of the corrected task (against both references): 15 % below the device's off-state and 5 %
#: below the best passive damper.
TARGET_GAIN_VS_OFFSTATE = 0.15
TARGET_GAIN_VS_BEST_PASSIVE = 0.05
TARGET_CRASH_RATIO = 1.03


def resolve(spec):
    """A ride controller from a name of :data:`crashseat_env.baselines.ride.RIDE_POLICY_NAMES`, optionally with
    ``+CRASH`` naming the switched controllers' crash part (any crash-task policy spec), or a policy object
    with ``observe == "ride"``."""
    from crashseat_env.agents import RIDE_PRETRAINED_MODELS
    from crashseat_env.agents.registry import is_path_spec, is_user_spec, resolve_policy
    from crashseat_env.baselines.ride import RIDE_POLICY_NAMES, get_ride_policy

    if isinstance(spec, str) and (is_path_spec(spec) or is_user_spec(spec) or spec in RIDE_PRETRAINED_MODELS):
        user = is_user_spec(spec)
        spec = resolve_policy(spec)               # a model trained by train.py --task ride-crash, or file.py:name
        if user and isinstance(spec, CallablePolicy):
            spec.observe = RIDE_CRASH.default_observe     # a user function given here reads the ride observation
    if not isinstance(spec, str):
        if getattr(spec, "observe", None) not in RIDE_CRASH.observe_modes:
            raise ValueError(f"a ride controller must read the ride observation (observe='ride'), got "
                             f"{getattr(spec, 'name', spec)!r} reading {getattr(spec, 'observe', 'basic')!r}")
        return spec
    name, _, crash = spec.partition("+")
    if name not in RIDE_POLICY_NAMES:
        raise ValueError(f"unknown ride controller {spec!r}; valid: {', '.join(RIDE_POLICY_NAMES)}, optionally "
                         "with +CRASH (a crash-task policy for the switched ones' crash part), a shipped ride "
                         f"controller ({', '.join(RIDE_PRETRAINED_MODELS)}), or a model trained by train.py "
                         "--task ride-crash")
    switched = ("ride-switched", "ride-crash-switched", "ride-crash-switched-sky", "ride-crash-switched-co",
                "ride-known-onset-co")
    if crash and name not in switched:
        raise ValueError(f"only {', '.join(switched)} take a crash part (+{crash}), got {spec!r}")
    policy = get_ride_policy(name, resolve_policy(crash) if crash else None)
    policy.name = spec
    return policy


def run_ride(policy, scenarios: list[dict], *, crash_probability: float, segment_s: float, seed: int,
             env_kwargs: dict | None = None) -> dict:
    """Play ``policy`` on one segment of each scenario at once; returns per-system arrays: the episode summary
    (crash and ride keys), ``onset_s``, ``response_s`` (first command >= RESPONSE_FORCE_N after the onset;
    NaN if none), ``false_alarm`` (such a command before the onset, or anywhere without a crash) and
    ``detected_s`` (the controller's own detector, NaN without one)."""
    n = len(scenarios)
    kw = dict(env_kwargs or {})
    env = CrashSeatRideVectorEnv(
        n, occupant=[s["occupant"] for s in scenarios], pulse=[s["pulse"] for s in scenarios],
        equipment_kg=[s.get("equipment_kg", 0.0) for s in scenarios], absorber=getattr(policy, "absorber", "mrea"),
        action_space="newtons", segment_s=segment_s, crash_probability=crash_probability,
        autoreset_mode=AutoresetMode.NEXT_STEP, **kw)
    obs, _ = env.reset(seed=seed)
    onset = env.crash_onset_s
    if getattr(policy, "uses_onset", False):     # a privileged diagnostic (baselines.ride.RideKnownOnset)
        policy.onset_s = onset.copy()
    params = env.model.params
    response = np.full(n, np.nan)
    false_alarm = np.zeros(n, dtype=bool)
    passive = getattr(policy, "absorber", "mrea") == "passive"

    def watch_response(obs, force, view, live):
        nonlocal response, false_alarm
        big = (force >= RESPONSE_FORCE_N) & live & (not passive)
        after = view.t_s >= onset - 1e-12
        response = np.where(big & after & np.isnan(response), view.t_s - onset, response)
        false_alarm |= big & ~after

    summary = play(env, policy, obs, clip_to_device=True, on_command=watch_response).summary
    detected = getattr(policy, "detected_s", None)
    detected = np.full(n, np.nan) if detected is None or np.shape(detected) != (n,) else np.asarray(detected)
    return {**summary, "onset_s": onset, "response_s": response, "false_alarm": false_alarm,
            "detected_s": detected, "occupant": list(params.occupant_label), "pulse": [s["pulse"] for s in scenarios]}


def _flight_scenarios(n: int) -> list[dict]:
    occ = list(DEFAULT_OCCUPANTS)
    return [{"occupant": occ[i % len(occ)], "pulse": DEFAULT_PULSES[i % len(DEFAULT_PULSES)],
             "equipment_kg": DEFAULT_EQUIPMENT[(i // len(occ)) % len(DEFAULT_EQUIPMENT)]} for i in range(n)]


def flight_settle_s(scenarios: list[dict], env_kwargs: dict | None = None) -> float:
    """Seconds of flight before the ride records of a flight batch start: the longest settling time
    (:func:`crashseat_env.physics.ride.settle_time_s`, start-up transient down to 2 % by the suspension's mode and the
    W_k filter's) over the batch's occupants and equipment on the suspension of ``env_kwargs`` (the ride task's
    defaults), so that every record starts settled.  One value for the batch: the env takes one ``ride_settle_s``."""
    from crashseat_env.physics.ride import settle_time_s

    combos = sorted({(s["occupant"], float(s.get("equipment_kg", 0.0))) for s in scenarios})
    p = ride_model_params([{"occupant": o, "equipment_kg": e, "pulse": "paper"} for o, e in combos], env_kwargs)
    return float(np.max(settle_time_s(p)))


def ride_model_params(scenarios: list[dict], env_kwargs: dict | None = None):
    """MREA parameters of ``scenarios`` (occupant, pulse, equipment) on the ride env's seat: the flight suspension,
    seat and leg of the ride task's config and the MR device of ``env_kwargs`` (the ride task's defaults), with
    the scenarios' crash pulses at t = 0 (no vibration)."""
    from crashseat_env.physics.params import make_params
    from crashseat_env.tasks.ride_task import RideConfig

    kw = dict(env_kwargs or {})
    cfg = RideConfig(**{k: kw[k] for k in ("suspension_stiffness_N_per_m", "suspension_travel_m",
                                           "suspension_preload_fraction", "seat_mass_kg", "leg") if k in kw})
    return make_params(occupant=[s["occupant"] for s in scenarios], pulse=[s["pulse"] for s in scenarios],
                       equipment_kg=[float(s.get("equipment_kg", 0.0)) for s in scenarios], absorber="mrea",
                       seat_mass_kg=cfg.seat_mass_kg, leg=cfg.leg, **cfg.model_params(), **_device_overrides(kw))


def suspension_oracle(env_kwargs: dict | None = None, progress: bool = False) -> dict:
    """The oracle bound of the 24 crashes on the ride env's seat (:func:`ride_model_params`: its suspension and
    device), each at t = 0 from the 1 g rest on the spring: the crash known from its start and no vibration, so
    that its figures against the crash-only oracle's are what the suspension itself costs a crash.  Solved through
    the oracle's cache (:func:`crashseat_env.baselines.oracle.solve_cached`; not among the shipped bounds)."""
    from crashseat_env.baselines.oracle import solve_cached

    results = solve_cached(ride_model_params(make_grid(), env_kwargs), progress=progress)
    ratio = np.array([r["peak_lumbar_N"] / r["iarv_N"] for r in results])
    return {"crash_lumbar_iarv_mean": float(ratio.mean()), "crash_lumbar_iarv_worst": float(ratio.max()),
            "crash_lumbar_iarv": ratio.tolist(),
            "crash_end_stop_hits": int(sum(bool(r["end_stop_hit"]) for r in results))}


def _device_overrides(env_kwargs: dict) -> dict:
    """The MR device's make_params overrides in ``env_kwargs`` (its ``device``: a preset name or a dict)."""
    from crashseat_env.physics.ride import device_params
    return device_params(env_kwargs.get("device"))


def _nanmean(x) -> float:
    x = np.asarray(x, dtype=float)
    return float(np.nanmean(x)) if np.isfinite(x).any() else math.nan


def _flight_kwargs(scenarios, flight_segment_s: float, settle_s, env_kwargs) -> tuple[dict, float]:
    """The flight batch's env arguments with its ``ride_settle_s`` (given, or :func:`flight_settle_s`)."""
    kw = dict(env_kwargs or {})
    if settle_s is None:
        settle_s = kw.get("ride_settle_s")
    if settle_s is None:
        settle_s = flight_settle_s(scenarios, kw)
        if settle_s >= flight_segment_s:
            raise ValueError(f"flight_segment_s = {flight_segment_s!r} s is not longer than the settling time "
                             f"{settle_s:.2f} s of its suspension (ride.settle_time_s); give a longer segment")
    kw["ride_settle_s"] = float(settle_s)
    return kw, float(settle_s)


def measure_controller(spec, *, flight_systems: int = FLIGHT_SYSTEMS, flight_segment_s: float = FLIGHT_SEGMENT_S,
                       env_kwargs: dict | None = None, settle_s: float | None = None) -> dict:
    """One controller's ride-and-crash figures (JSON-ready).  The flight records start at ``settle_s``, by
    default :func:`flight_settle_s` (the start-up transient down to 2 %); the crash batch keeps its own
    ``env_kwargs`` (its onsets are drawn over the ride task's crash window)."""
    policy = resolve(spec)
    t0 = time.perf_counter()
    crash = run_ride(policy, make_grid(), crash_probability=1.0, segment_s=3.0, seed=SCORED_SEED,
                     env_kwargs=env_kwargs)
    scenarios = _flight_scenarios(flight_systems)
    flight_kw, settle = _flight_kwargs(scenarios, flight_segment_s, settle_s, env_kwargs)
    flight = run_ride(policy, scenarios, crash_probability=0.0,
                      segment_s=flight_segment_s, seed=FLIGHT_SEED, env_kwargs=flight_kw)
    ratio = np.asarray(crash["lumbar_iarv_ratio"], dtype=float)
    latency = np.asarray(crash["response_s"], dtype=float)
    det = np.asarray(crash["detected_s"], dtype=float) - np.asarray(crash["onset_s"], dtype=float)
    return {
        "controller": str(spec if isinstance(spec, str) else policy.name),
        "ride_aw_mps2": _nanmean(flight["ride_aw_mps2"]), "ride_vdv": _nanmean(flight["ride_vdv"]),
        "ride_seat_pct": _nanmean(flight["ride_seat_pct"]),
        "ride_travel_max_m": float(np.max(flight["ride_travel_max_m"])),
        "ride_travel_exceeded": int(np.sum(flight["ride_travel_exceeded"].astype(bool))),
        "flight_s": float(np.sum(flight["flight_s"])),
        "false_alarms": int(np.sum(flight["false_alarm"])),
        "crash_false_alarms": int(np.sum(crash["false_alarm"])),
        "crash_lumbar_iarv_mean": float(np.mean(ratio)), "crash_lumbar_iarv_worst": float(np.max(ratio)),
        "crash_lumbar_iarv": ratio.tolist(),
        "crash_end_stop_hits": int(np.sum(np.asarray(crash["end_stop_hit"]).astype(bool))),
        "latency_ms_mean": _nanmean(latency * 1e3), "latency_ms_worst": float(np.nanmax(latency) * 1e3)
        if np.isfinite(latency).any() else math.nan,
        "missed_crashes": int(np.sum(np.isnan(latency))) if getattr(policy, "absorber", "mrea") != "passive" else 0,
        "detector_latency_ms_mean": _nanmean(det * 1e3),
        "passive_absorber": getattr(policy, "absorber", "mrea") == "passive",
        "flight_settle_s": settle,
        "wall_s": time.perf_counter() - t0,
    }


def crash_only_reference(specs=CRASH_ONLY) -> dict:
    """The crash task's controllers on the same 24 crashes (each at t = 0 of a crash-only episode)."""
    from crashseat_env.agents.registry import resolve_policy

    out = {}
    for spec in specs:
        records = run_policy(resolve_policy(spec), make_grid())["records"]
        ratio = np.array([r["lumbar_iarv_ratio"] for r in records])
        out[spec] = {"crash_lumbar_iarv_mean": float(ratio.mean()), "crash_lumbar_iarv_worst": float(ratio.max()),
                     "crash_lumbar_iarv": ratio.tolist(),
                     "crash_end_stop_hits": int(sum(bool(r["end_stop_hit"]) for r in records))}
    return out


def skyhook_sweep(gains=SWEEP_GAINS_NS_PER_M, flight_systems: int = SWEEP_SYSTEMS) -> list[dict]:
    """a_w and SEAT % of ``ride-skyhook`` against its gain, on flights without a crash drawn apart from the
    scored ones (seed :data:`SWEEP_SEED`)."""
    from crashseat_env.baselines.ride import RideSkyhook

    out = []
    scenarios = _flight_scenarios(flight_systems)
    kw, _ = _flight_kwargs(scenarios, FLIGHT_SEGMENT_S, None, None)
    for gain in gains:
        f = run_ride(RideSkyhook(gain), scenarios, crash_probability=0.0,
                     segment_s=FLIGHT_SEGMENT_S, seed=SWEEP_SEED, env_kwargs=kw)
        out.append({"gain_Ns_per_m": float(gain), "ride_aw_mps2": _nanmean(f["ride_aw_mps2"]),
                    "ride_seat_pct": _nanmean(f["ride_seat_pct"])})
    return out


def passive_damper(env_kwargs: dict | None = None) -> dict:
    """The best passive damper for the spring and vibration of ``env_kwargs`` (:func:`crashseat_env.physics.ride.
    best_passive_damper`: a 1-D scan of a constant c over the grid's occupants and equipment, the expected
    steady-state a_w of the linear suspension), and the device that flies it: ``{"c_Ns_per_m", "linear_aw_mps2",
    "device"}`` (``device``: c as the viscous term, no off-state yield, for ``env_kwargs["device"]``)."""
    from crashseat_env.physics.ride import best_passive_damper

    kw = dict(env_kwargs or {})
    spring = {k: kw[k] for k in ("suspension_stiffness_N_per_m", "suspension_travel_m", "suspension_preload_fraction")
              if k in kw}
    best = best_passive_damper(occupants=DEFAULT_OCCUPANTS, equipment_kg=DEFAULT_EQUIPMENT,
                               vibration=kw.get("vibration"), **spring)
    return {"c_Ns_per_m": best["c_Ns_per_m"], "linear_aw_mps2": best["seat_aw"],
            "device": {"mr_viscous": best["c_Ns_per_m"], "mr_offstate_yield_N": 0.0},
            "scan": [{"c_Ns_per_m": c, "linear_aw_mps2": a, "linear_seat_pct": q} for c, a, q in best["scan"]]}


#: The name of the best-passive-damper row of the ride table.
BEST_PASSIVE = "best-passive"


#: The gains :func:`tune_yardsticks` tries for each ride yardstick (keyword arguments of its class).
TUNE_GRID = {
    "ride-skyhook": [{"gain_Ns_per_m": g} for g in (100.0, 200.0, 300.0, 450.0, 650.0, 1000.0, 1633.0, 3000.0)],
    "ride-skyhook-onoff": [{"force_N": f} for f in (5.0, 10.0, 20.0, 50.0, 100.0, 200.0)],
    "ride-hybrid": [{"gain_Ns_per_m": g, "alpha": a} for g in (300.0, 1000.0, 3000.0) for a in (0.0, 0.5, 0.75)],
    "ride-balance": [{"fraction": f} for f in (0.25, 0.5, 1.0, 2.0)],
}
TUNE_SYSTEMS = 24


def tune_yardsticks(env_kwargs: dict | None = None, grid: dict | None = None, flight_systems: int = TUNE_SYSTEMS,
                    progress: bool = True) -> dict:
    """Tune the ride yardsticks' gains on flights without a crash drawn apart from the scored ones (seed
    :data:`SWEEP_SEED`): for each yardstick of ``grid`` (default :data:`TUNE_GRID`) the gains with the lowest mean
    a_w over ``flight_systems`` segments of the default grid's occupants, on the spring, vibration and device of
    ``env_kwargs`` (e.g. ``{"vibration": {"preset": "helicopter"}}``).  Returns ``{name: {"best": kwargs,
    "ride_aw_mps2": its a_w, "scan": [(kwargs, a_w), ...]}}``; the command that made
    :data:`crashseat_env.baselines.ride.TUNED_RIDE_GAINS` (docs/MODEL.md, "Ride yardsticks")."""
    from crashseat_env.baselines.ride import RideBalance, RideHybrid, RideSkyhook, RideSkyhookOnOff
    from crashseat_env.common.progress import progress_bar

    classes = {"ride-skyhook": RideSkyhook, "ride-skyhook-onoff": RideSkyhookOnOff, "ride-hybrid": RideHybrid,
               "ride-balance": RideBalance}
    grid = TUNE_GRID if grid is None else grid
    unknown = sorted(set(grid) - set(classes))
    if unknown:
        raise ValueError(f"unknown yardstick(s) {unknown} to tune; valid: {', '.join(classes)}")
    scenarios = _flight_scenarios(flight_systems)
    kw, _ = _flight_kwargs(scenarios, FLIGHT_SEGMENT_S, None, env_kwargs)
    out = {}
    for name in progress_bar(list(grid), "tuning ride yardsticks", disable=not progress):
        scan = []
        for gains in grid[name]:
            f = run_ride(classes[name](**gains), scenarios, crash_probability=0.0, segment_s=FLIGHT_SEGMENT_S,
                         seed=SWEEP_SEED, env_kwargs=kw)
            scan.append((dict(gains), _nanmean(f["ride_aw_mps2"])))
        best = min(scan, key=lambda x: x[1])
        out[name] = {"best": best[0], "ride_aw_mps2": best[1], "scan": scan}
    return out


#: The staged coordinate search of :func:`tune_clipped_optimal`: each (parameter, values) in turn, every value on top
#: of the best so far; then :data:`CO_REFINE_ROUNDS` rounds around the best value of each parameter (x 0.8 and
#: x 1.25, the stiffness +- 1 kN/m, halved each round).
CO_TUNE_STAGES = (
    ("relative_Ns_per_m", (500.0, 750.0, 1000.0)),
    ("sky_Ns_per_m", (0.0, 250.0, 500.0, 750.0)),
    ("mass_kg", (0.0, 10.0, 20.0, 30.0, 50.0)),
    ("stiffness_N_per_m", (-2000.0, 0.0, 2000.0, 4000.0)),
    ("highpass_hz", (0.1, 0.3, 1.0)),
)
#: The starting point of the search (before its first stage): a point found by hand on the sweep flights.
CO_TUNE_START = {"sky_Ns_per_m": 250.0, "relative_Ns_per_m": 750.0, "mass_kg": 20.0, "stiffness_N_per_m": 0.0,
                 "highpass_hz": 0.3}
CO_REFINE_ROUNDS = 2


def tune_clipped_optimal(env_kwargs: dict | None = None, flight_systems: int = TUNE_SYSTEMS,
                         stages=CO_TUNE_STAGES, refine_rounds: int = CO_REFINE_ROUNDS, start: dict | None = None,
                         progress: bool = True, log=None) -> dict:
    """Tune ``ride-clipped-optimal`` (:class:`crashseat_env.baselines.ride.RideClippedOptimal`) by a staged
    coordinate search on flights without a crash drawn apart from the scored ones (seed :data:`SWEEP_SEED`, the
    default grid's occupants, ``flight_systems`` segments), on the spring, vibration and device of ``env_kwargs``
    (the command of :data:`crashseat_env.baselines.ride.TUNED_RIDE_GAINS`: ``tune_clipped_optimal({"vibration":
    {"preset": "helicopter"}})``).  ``stages`` (default :data:`CO_TUNE_STAGES`) are tried in turn from ``start``
    (:data:`CO_TUNE_START`), then ``refine_rounds`` rounds of neighbours around the best.  The lowest mean a_w is
    kept; a parameter set is flown once.  Returns ``{"best": kwargs, "ride_aw_mps2": its a_w, "scan": [(kwargs,
    a_w), ...] in the order flown, "flight_systems", "wall_s"}``."""
    from crashseat_env.baselines.ride import RideClippedOptimal
    from crashseat_env.common.progress import progress_bar

    if isinstance(refine_rounds, bool) or not isinstance(refine_rounds, int) or refine_rounds < 0:
        raise ValueError(f"refine_rounds must be a non-negative integer, got {refine_rounds!r}")
    known = set(RideClippedOptimal.PARAMETERS)
    best = dict(CO_TUNE_START if start is None else start)
    for key in [k for k, _ in stages] + list(best):
        if key not in known:
            raise ValueError(f"unknown clipped-optimal parameter {key!r}; valid: {', '.join(sorted(known))}")
    t0 = time.perf_counter()
    scenarios = _flight_scenarios(flight_systems)
    kw, _ = _flight_kwargs(scenarios, FLIGHT_SEGMENT_S, None, env_kwargs)
    flown: dict = {}
    scan = []

    def score(params: dict) -> float:
        key = tuple(sorted(params.items()))
        if key not in flown:
            f = run_ride(RideClippedOptimal(**params), scenarios, crash_probability=0.0,
                         segment_s=FLIGHT_SEGMENT_S, seed=SWEEP_SEED, env_kwargs=kw)
            flown[key] = _nanmean(f["ride_aw_mps2"])
            scan.append((dict(params), flown[key]))
            if log is not None:
                log(f"{json.dumps(params)}: a_w {flown[key]:.4f} m/s^2 ({time.perf_counter() - t0:.0f} s)")
        return flown[key]

    plan = [(k, list(v)) for k, v in stages]
    for r in range(refine_rounds):
        plan += [(k, None) for k, _ in stages]           # neighbours of the best, set when reached
    best_aw = score(best)
    rnd = -1
    for i, (key, values) in enumerate(progress_bar(plan, "tuning ride-clipped-optimal", disable=not progress)):
        if values is None:
            rnd = (i - len(stages)) // len(stages)
            x = best[key]
            if key == "stiffness_N_per_m":
                d = 1000.0 / 2 ** rnd
                values = [x - d, x, x + d]
            else:
                q = 1.25 ** (1.0 / 2 ** rnd)
                values = [x / q, x, x * q] if x > 0 else [x, 0.5 ** rnd * dict(stages)[key][1]]
        for v in values:
            cand = {**best, key: float(f"{float(v):.3g}")}       # 3 significant figures
            aw = score(cand)
            if aw < best_aw:
                best, best_aw = cand, aw
    return {"best": best, "ride_aw_mps2": best_aw, "scan": scan, "flight_systems": flight_systems,
            "wall_s": time.perf_counter() - t0}


DEVICE_SWEEP_C0 = (100.0, 300.0, 1000.0)
DEVICE_SWEEP_YIELD_N = (0.0, 15.0)


def device_sweep(c0s=DEVICE_SWEEP_C0, yields=DEVICE_SWEEP_YIELD_N, env_kwargs: dict | None = None,
                 flight_systems: int = TUNE_SYSTEMS, progress: bool = True) -> list[dict]:
    """The device's c0 and off-state yield as design variables: for each (c0, yield) the mean a_w of the off-state
    seat (``ride-passive``), of the continuous skyhook and of ``ride-clipped-optimal`` at their tuned gains
    (:data:`crashseat_env.baselines.ride.TUNED_RIDE_GAINS`; the clipped-optimal law clips against the device's c0),
    on ``flight_systems`` flight segments of the sweep seed (apart from the scored flights), each from its own
    settling time."""
    from crashseat_env.baselines.ride import TUNED_RIDE_GAINS, RideClippedOptimal, RideSkyhook
    from crashseat_env.common.progress import progress_bar

    kw0 = dict(env_kwargs or {})
    scenarios = _flight_scenarios(flight_systems)
    gain = TUNED_RIDE_GAINS["ride-skyhook"]["gain_Ns_per_m"]
    out = []
    for c0, y in progress_bar([(float(c), float(y)) for c in c0s for y in yields], "device sweep",
                              disable=not progress):
        kw, settle = _flight_kwargs(scenarios, FLIGHT_SEGMENT_S, None,
                                    {**kw0, "device": {"mr_viscous": c0, "mr_offstate_yield_N": y}})
        row = {"c0_Ns_per_m": c0, "offstate_yield_N": y, "flight_settle_s": settle}
        # the clipped-optimal law at its tuned gains, clipping against this device's own viscous term
        for key, policy in (("passive", resolve("ride-passive")), ("skyhook", RideSkyhook(gain)),
                            ("clipped_optimal", RideClippedOptimal(offstate_Ns_per_m=c0))):
            f = run_ride(policy, scenarios, crash_probability=0.0, segment_s=FLIGHT_SEGMENT_S, seed=SWEEP_SEED,
                         env_kwargs=kw)
            row[f"{key}_aw_mps2"] = _nanmean(f["ride_aw_mps2"])
        out.append(row)
    return out


def format_device_sweep(rows) -> str:
    """:func:`device_sweep`'s rows as a Markdown table."""
    L = ["| c0 (N s/m) | off-state yield (N) | settling (s) | off-state a_w (m/s²) | skyhook a_w (m/s²) | "
         "skyhook vs off-state | clipped-optimal a_w (m/s²) | clipped-optimal vs off-state |",
         "|---:|---:|---:|---:|---:|---:|---:|---:|"]
    for r in rows:
        co = r.get("clipped_optimal_aw_mps2")
        L.append(f"| {r['c0_Ns_per_m']:g} | {r['offstate_yield_N']:g} | {r['flight_settle_s']:.2f} | "
                 f"{r['passive_aw_mps2']:.4f} | {r['skyhook_aw_mps2']:.4f} | "
                 f"{100 * (1 - r['skyhook_aw_mps2'] / r['passive_aw_mps2']):+.1f} % | "
                 + ("n/a | n/a |" if co is None else
                    f"{co:.4f} | {100 * (1 - co / r['passive_aw_mps2']):+.1f} % |"))
    return "\n".join(L)


def measure(controllers=RIDE_CONTROLLERS, *, flight_systems: int = FLIGHT_SYSTEMS, sweep: bool = True,
            progress: bool = True, env_kwargs: dict | None = None, references: bool = True,
            crash_only=CRASH_ONLY, suspension_bound: bool = False) -> dict:
    """Every controller's figures, the crash-only reference and the skyhook sweep (JSON-ready); with
    ``suspension_bound`` also :func:`suspension_oracle` (``"suspension_oracle"``, else None).

    With ``references`` (default) the table also holds the two ride references every controller is scored
    against: ``ride-passive`` (the device's own off-state) and ``best-passive`` (:func:`passive_damper`: the
    best constant c for the same spring and vibration, flown as a device without off-state yield), and every
    row's flight records start at one settling time, the longest of the two references' (VDV grows with the
    record's length, so the rows' records must match).  ``env_kwargs`` (e.g. ``{"vibration": {"preset":
    "helicopter"}, "device": "mr-yield"}``) go to every ride env."""
    from crashseat_env.agents import RIDE_PRETRAINED_MODELS
    from crashseat_env.common.progress import progress_bar

    kw = dict(env_kwargs or {})
    controllers = [c for c in controllers if not (isinstance(c, str) and c in RIDE_PRETRAINED_MODELS
                                                  and not RIDE_PRETRAINED_MODELS[c].is_file())]
    scenarios = _flight_scenarios(flight_systems)
    settle = flight_settle_s(scenarios, kw)
    passive = None
    if references:
        if "ride-passive" not in controllers:
            controllers = ["ride-passive", *controllers]
        passive = passive_damper(kw)
        settle = max(settle, flight_settle_s(scenarios, {**kw, "device": passive["device"]}))
    rows = []
    for spec in progress_bar(controllers, "ride controllers", disable=not progress):
        rows.append(measure_controller(spec, flight_systems=flight_systems, env_kwargs=kw, settle_s=settle))
    if passive is not None:
        row = measure_controller("ride-passive", flight_systems=flight_systems,
                                 env_kwargs={**kw, "device": passive["device"]}, settle_s=settle)
        row["controller"] = BEST_PASSIVE
        rows.append(row)
    return {"controllers": rows, "crash_only": crash_only_reference(crash_only),
            "suspension_oracle": suspension_oracle(kw, progress=progress) if suspension_bound else None,
            "sweep": skyhook_sweep() if sweep else [],
            "flight_systems": flight_systems, "flight_segment_s": FLIGHT_SEGMENT_S,
            "response_force_N": RESPONSE_FORCE_N, "flight_settle_s": settle, "best_passive": passive,
            "env_kwargs": {k: v for k, v in kw.items() if k in ("vibration", "device")}}


def reference_gains(data: dict) -> list[dict]:
    """Each controller's a_w, VDV and SEAT % against both ride references (fractions below them: 0.15 is 15 %
    lower; negative is worse): ``ride-passive`` (the device's off-state) and ``best-passive``.  Empty without
    both references in ``data``."""
    rows = {r["controller"]: r for r in data["controllers"]}
    off, best = rows.get("ride-passive"), rows.get(BEST_PASSIVE)
    if off is None or best is None:
        return []
    out = []
    for r in data["controllers"]:
        g = {"controller": r["controller"]}
        for key, metric in (("aw", "ride_aw_mps2"), ("vdv", "ride_vdv"), ("seat", "ride_seat_pct")):
            g[f"{key}_vs_offstate"] = 1.0 - r[metric] / off[metric]
            g[f"{key}_vs_best_passive"] = 1.0 - r[metric] / best[metric]
        out.append(g)
    return out


def format_references(data: dict) -> str:
    """:func:`reference_gains` as a Markdown table (how far below each reference, %), with the best c."""
    gains = reference_gains(data)
    if not gains:
        return ""
    c = data["best_passive"]["c_Ns_per_m"]
    L = [f"Against the two ride references: `ride-passive` (the device's off-state) and `{BEST_PASSIVE}` (the best "
         f"constant damper for this spring and vibration, c = {c:.0f} N s/m by a 1-D scan of the linear suspension, "
         "`ride.best_passive_damper`, flown without off-state yield). Positive: that much below the reference.", "",
         "| controller | a_w vs off-state | a_w vs best passive | VDV vs off-state | VDV vs best passive | "
         "SEAT vs off-state | SEAT vs best passive |", "|---|---:|---:|---:|---:|---:|---:|"]
    for g in gains:
        L.append(f"| `{g['controller']}` | " + " | ".join(
            f"{100 * g[k]:+.1f} %" for k in ("aw_vs_offstate", "aw_vs_best_passive", "vdv_vs_offstate",
                                            "vdv_vs_best_passive", "seat_vs_offstate", "seat_vs_best_passive"))
            + " |")
    return "\n".join(L)


def _fmt(x, spec=".3f") -> str:
    return "n/a" if x is None or (isinstance(x, float) and math.isnan(x)) else format(x, spec)


def format_table(data: dict) -> str:
    """The controllers' ride and crash figures as a Markdown table."""
    L = ["| controller | a_w (m/s^2) | VDV (m/s^1.75) | SEAT % | travel max (mm) | false alarms | "
         "crash peak / IARV mean (worst) | end-stop hits | response latency ms mean (worst) | missed |",
         "|---|---:|---:|---:|---:|---:|---:|---:|---:|---:|"]
    for r in data["controllers"]:
        lat = "passive" if r["passive_absorber"] else \
            f"{_fmt(r['latency_ms_mean'], '.1f')} ({_fmt(r['latency_ms_worst'], '.1f')})"
        L.append(f"| `{r['controller']}` | {r['ride_aw_mps2']:.4f} | {r['ride_vdv']:.3f} | {r['ride_seat_pct']:.1f} | "
                 f"{1e3 * r['ride_travel_max_m']:.2f} | {r['false_alarms']} | "
                 f"{r['crash_lumbar_iarv_mean']:.3f} ({r['crash_lumbar_iarv_worst']:.3f}) | "
                 f"{r['crash_end_stop_hits']} | {lat} | {r['missed_crashes']} |")
    refs = format_references(data)
    if refs:
        L += ["", refs]
    L += ["", "The crash task's controllers on the same 24 crashes (crash-only episodes, impact at t = 0):", "",
          "| crash-only controller | peak / IARV mean (worst) | end-stop hits |", "|---|---:|---:|"]
    for spec, r in data["crash_only"].items():
        L.append(f"| `{spec}` | {r['crash_lumbar_iarv_mean']:.3f} ({r['crash_lumbar_iarv_worst']:.3f}) | "
                 f"{r['crash_end_stop_hits']} |")
    r = data.get("suspension_oracle")
    if r:
        L.append(f"| `oracle` on the flight suspension (from the 1 g rest, no vibration) | "
                 f"{r['crash_lumbar_iarv_mean']:.3f} ({r['crash_lumbar_iarv_worst']:.3f}) | {r['crash_end_stop_hits']} |")
    return "\n".join(L)


#: The switched controller and its diagnostic twin told the onset, whose crash figures split the crash target's gap.
DETECTION_PAIR = ("ride-crash-switched-co+pretrained", "ride-known-onset-co+pretrained")


def crash_gap_note(data: dict) -> list[str]:
    """Where the switched controller's crash figure loses to the crash-only controller of the same crash part
    (Markdown lines; empty unless :data:`DETECTION_PAIR`, ``pretrained`` and the suspension oracle were measured):
    the detection (the twin told the onset), the suspension itself (the oracle on it from rest) and the rest."""
    rows = {r["controller"]: r for r in data["controllers"]}
    crash_only = data["crash_only"]
    bound = data.get("suspension_oracle")
    if not (all(k in rows for k in DETECTION_PAIR) and "pretrained" in crash_only and "oracle" in crash_only
            and bound):
        return []
    switched, known = (rows[k]["crash_lumbar_iarv_mean"] for k in DETECTION_PAIR)
    alone = crash_only["pretrained"]["crash_lumbar_iarv_mean"]
    oracle, on_spring = crash_only["oracle"]["crash_lumbar_iarv_mean"], bound["crash_lumbar_iarv_mean"]
    spring = on_spring / oracle
    effect = ("lower: the spring's force, up to its preload plus k x travel, adds to the device's 15 kN"
              if spring < 1 else "higher")
    return [f"Where the crash figure of `{DETECTION_PAIR[0]}` ({switched:.3f}) loses to its own crash part alone "
            f"(`pretrained`, crash-only, {alone:.3f}; {switched / alone:.3f}x): told each onset instead of detecting "
            f"it (`{DETECTION_PAIR[1]}`, a privileged diagnostic) it scores {known:.3f}, so detection costs "
            f"{switched / known:.3f}x; the rest, {known / alone:.3f}x, is what meeting its crash on the moving, "
            "vibrating, sprung seat does to the crash part (its training's crashes start from the 1 g rest without a "
            "spring; the switched controller subtracts the spring's force from its command). "
            f"{'The seat itself allows better' if spring < 1 else 'The seat itself costs a crash too'}: the oracle "
            f"on the flight suspension from the 1 g rest scores {on_spring:.3f} "
            f"against {oracle:.3f} crash-only ({spring:.3f}x, {effect}).", ""]


#: What each column of the ride table measures, its unit and which way is better (the command's report).
COLUMN_NOTES = (
    "a_w: ISO 2631-1 W_k-weighted rms seat acceleration in flight, m/s^2 (lower is better)",
    "VDV: vibration dose value, m/s^1.75 (lower is better)",
    "SEAT %: seat effective amplitude transmissibility, seat over floor (lower is better; under 100 % the seat "
    "isolates)",
    "travel max: largest ride stroke, mm (lower is better; the ride travel is 40 mm)",
    "false alarms: crash-level commands in flights without a crash (0 is the target)",
    "crash peak / IARV: lumbar peak over its limit on the 24 crashes, each at a random moment (lower is better; "
    "under 1 is safe); end-stop hits and missed crashes: 0 is the target",
    "response latency: from the crash's onset to the first command of a crash-level force, ms (lower is better)",
)


def format_report(data: dict) -> str:
    """``crashseat ride``'s report: what the columns mean and which way is better, the table with its
    references (``ride-passive``, the best crash-only controller), then each controller's targets met or
    missed against them."""
    flight_s = data["controllers"][0]["flight_s"] if data["controllers"] else 0.0
    L = [f"Ride and crash (CrashSeatRide-v1): {data['flight_systems']} flight segments ({flight_s:.0f} s of "
         "settled flight) and the 24 crashes of the default grid, each at an unknown moment.", ""]
    L += [f"  {note}" for note in COLUMN_NOTES] + ["", format_table(data), ""]
    rows = {r["controller"] for r in data["controllers"]}
    best_name, _ = best_crash_only(data)
    L.append(f"Targets, against the references (`ride-passive`{' (measured here)' if 'ride-passive' in rows else ''}"
             f" for ride; `{best_name}`, the best causal crash-only controller, for the crash):")
    for r in data["controllers"]:
        if r["controller"] in ("ride-passive", BEST_PASSIVE):
            continue
        for target, measured, ok in targets(data, r["controller"]):
            L.append(f"  `{r['controller']}`: {target}: {measured} {'met' if ok else 'MISSED'}")
    return "\n".join(L)


def best_crash_only(data: dict) -> tuple[str, dict]:
    """The causal crash-only controller with the lowest mean peak / IARV (the oracle is a bound, not a rival)."""
    causal = {k: v for k, v in data["crash_only"].items() if k != "oracle"}
    name = min(causal, key=lambda k: causal[k]["crash_lumbar_iarv_mean"])
    return name, causal[name]


def targets(data: dict, spec: str) -> list[tuple[str, str, bool]]:
    """The ride-and-crash task's targets for controller ``spec``: (target, measured, met)."""
    rows = {r["controller"]: r for r in data["controllers"]}
    r = rows[spec]
    passive = rows.get("ride-passive")
    best_name, best = best_crash_only(data)
    out = []
    best_passive = rows.get(BEST_PASSIVE)
    if passive and best_passive and spec != BEST_PASSIVE:
        for ref, name, goal in ((passive, "the device's off-state (`ride-passive`)", TARGET_GAIN_VS_OFFSTATE),
                                (best_passive, f"the best passive damper (`{BEST_PASSIVE}`)",
                                 TARGET_GAIN_VS_BEST_PASSIVE)):
            gain = 1.0 - r["ride_aw_mps2"] / ref["ride_aw_mps2"]
            out.append((f"a_w at least {100 * goal:.0f} % below {name}",
                        f"{r['ride_aw_mps2']:.4f} vs {ref['ride_aw_mps2']:.4f} m/s^2 ({100 * gain:+.1f} %)",
                        gain >= goal))
    rel = r["crash_lumbar_iarv_mean"] / best["crash_lumbar_iarv_mean"]
    out.append((f"crash mean peak / IARV within {100 * (TARGET_CRASH_RATIO - 1):.0f} % of the best crash-only "
                f"controller (`{best_name}`)", f"{r['crash_lumbar_iarv_mean']:.3f} vs "
                f"{best['crash_lumbar_iarv_mean']:.3f} ({rel:.3f}x)", rel <= TARGET_CRASH_RATIO))
    out.append((f"no false alarm in {data['controllers'][0]['flight_s']:.0f} flight seconds without a crash",
                f"{r['false_alarms']}", r["false_alarms"] == 0))
    return out


def _device_note(data: dict) -> str:
    """The section's sentence on a non-default MR device (empty for the default one)."""
    device = (data.get("env_kwargs") or {}).get("device")
    if device is None:
        return ""
    return (f" The MR device is `{device}` (docs/MODEL.md's device presets: its off-state yield, which no command "
            "removes); the yardsticks' gains were tuned, and the learned controller trained, on the default "
            "(`ideal`) device, and are not retuned here.")


def section(data: dict, title: str = "Ride and crash") -> list[str]:
    """The RESULTS.md section (Markdown lines) of one :func:`measure` (its vibration preset named)."""
    flight_s = data["controllers"][0]["flight_s"] if data["controllers"] else 0.0
    preset = ((data.get("env_kwargs") or {}).get("vibration") or {}).get("preset", "tones")
    L = [f"## {title}", "",
         f"`CrashSeatRide-v1`: the seat on its flight suspension (16 kN/m, 40 mm ride travel), rotor vibration at "
         f"the floor (the `{preset}` preset), a crash at an unknown moment (docs/MODEL.md). Ride figures: {data['flight_systems']} flight "
         f"segments of {data['flight_segment_s']:g} s without a crash ({flight_s:.0f} s of settled flight, "
         f"occupants and equipment of the default grid). Crash figures: the crash task's default grid (24 "
         f"crashes), each arriving at a random moment of a 3 s segment. A controller responds at its first command "
         f"of at least {data['response_force_N'] / 1e3:g} kN; a false alarm is such a command in a flight without a "
         f"crash. `+pretrained`: the switched controller with the shipped learned crash policy as its crash part. "
         f"Measured by `crashseat results` (`crashseat ride` for any controller).{_device_note(data)}", "",
         format_table(data), ""]
    best_name, _ = best_crash_only(data)
    if data.get("sweep"):
        L += ["`ride-skyhook` against its gain (flights drawn apart from the scored ones; the switched controllers' "
              "ride gain is this sweep's best, `baselines/ride.py`):", "",
              "| skyhook gain (N s/m) | a_w (m/s^2) | SEAT % |", "|---:|---:|---:|"]
        L += [f"| {r['gain_Ns_per_m']:g} | {r['ride_aw_mps2']:.4f} | {r['ride_seat_pct']:.1f} |" for r in data["sweep"]]
        L.append("")
    names = {r["controller"] for r in data["controllers"]}
    L += crash_gap_note(data)
    L += _learned_note(data)
    L += [f"Targets (the issue's, for the controller trained by `train.py --task ride-crash`, `{LEARNED_RIDE_POLICY}`, "
          f"and for the yardsticks measured here, against `ride-passive` and `{best_name}`):", "",
          "| controller | target | measured | met |", "|---|---|---|---|"]
    for spec in TARGET_CONTROLLERS:
        if spec in names:
            for t, m, ok in targets(data, spec):
                L.append(f"| `{spec}` | {t} | {m} | {'yes' if ok else '**no**'} |")
    return L + [""]


def _learned_note(data: dict) -> list[str]:
    """How the shipped learned controller was made (its training_summary.json), or that it is not installed."""
    from crashseat_env.agents import RIDE_PRETRAINED_MODELS

    path = RIDE_PRETRAINED_MODELS[LEARNED_RIDE_POLICY]
    if LEARNED_RIDE_POLICY not in {r["controller"] for r in data["controllers"]}:
        return [] if path.is_file() else [f"`{LEARNED_RIDE_POLICY}` is not measured here: it is not installed "
                                          f"({path}).", ""]
    meta_path = path.with_name("training_summary.json")
    if not meta_path.is_file():
        return []
    meta = json.loads(meta_path.read_text())
    config = meta.get("config", {})
    selection = meta.get("selection") or {}
    step = selection.get("num_timesteps")
    kept = ("" if step is None else f" The model kept (by the validation return on {config.get('validation_scenarios')} "
            f"segments drawn from the training ranges) is the one after {step:,} PPO steps"
            + (": the clone itself, before any PPO update." if step == 0 else "."))
    cloned = meta.get("imitation") or {}
    vibration = (config.get("ride_env") or {}).get("vibration") or {}
    flown = f" on the `{vibration['preset']}` vibration preset" if "preset" in vibration else ""
    return [f"`{LEARNED_RIDE_POLICY}` was trained{flown} by `{meta.get('command')}` on {meta.get('machine')}: "
            f"{meta.get('num_timesteps'):,} PPO steps in {meta.get('wall_s', 0):.0f} s, after cloning "
            f"`{config.get('imitation_teacher')}` in {config.get('imitation_rounds')} DAgger rounds of "
            f"{config.get('imitation_scenarios')} segments (agents/imitation.py"
            + (f"; {cloned['wall_s']:.0f} s" if "wall_s" in cloned else "") + f").{kept}", ""]


def _strict(value):
    """``value`` with every NaN or infinity as None (null), so the JSON is strict."""
    if isinstance(value, float):
        return value if math.isfinite(value) else None
    if isinstance(value, dict):
        return {k: _strict(v) for k, v in value.items()}
    if isinstance(value, (list, tuple)):
        return [_strict(v) for v in value]
    return value


def to_json(data: dict) -> str:
    """The figures as strict JSON (a figure that does not exist, e.g. the latency of a controller that never
    responds, is null)."""
    return json.dumps(_strict(data), indent=2, allow_nan=False)


# ------------------------------------------------------------------------------ docs/MODEL.md's ride tables
#: The marked sections of docs/MODEL.md ("The ride-and-crash task") that :func:`write_model_tables` writes.
MODEL_SECTIONS = ("ride-device-presets", "ride-passive-damper", "ride-yardsticks", "ride-device-sweep")
MODEL_COMMAND = "python -m crashseat_env.reports.ride_results --model-tables"
#: Scored flight segments of the yardstick table (seed :data:`FLIGHT_SEED`) and flights of the passive-damper table.
MODEL_FLIGHTS = 48
MODEL_REFERENCE_FLIGHTS = 24
#: The crash-only controllers the switched controller's crash figures are read against in the yardstick table.
MODEL_CRASH_ONLY = ("soft-landing-feedback", "pretrained")
#: The switched controller of the yardstick table (the clipped-optimal ride part, the shipped crash part).
MODEL_SWITCHED = "ride-crash-switched-co+pretrained"
#: The switched controller with the tuned skyhook as its ride part and the shipped crash part (yardstick table).
MODEL_SWITCHED_SKY = "ride-crash-switched-sky+pretrained"
#: The yardstick table's controllers whose targets it states (:func:`targets`; the clipped-optimal law's ride
#: targets only), in this order: the learned one (:data:`LEARNED_RIDE_POLICY`, trained on ``tones``) among them.
MODEL_TARGETED = ("ride-clipped-optimal", MODEL_SWITCHED, MODEL_SWITCHED_SKY, LEARNED_RIDE_POLICY)


def model_yardsticks() -> list:
    """The ride yardsticks of MODEL.md's table: the continuous skyhook at its tuned gain, the on-off skyhook, the
    hybrid, balance logic, the clipped-optimal law, :data:`MODEL_SWITCHED`, :data:`MODEL_SWITCHED_SKY` and the
    shipped learned controller :data:`LEARNED_RIDE_POLICY` (left out by :func:`measure` where not installed)."""
    from crashseat_env.baselines.ride import TUNED_RIDE_GAINS, RideSkyhook

    gain = TUNED_RIDE_GAINS["ride-skyhook"]["gain_Ns_per_m"]
    return [RideSkyhook(gain, name=f"ride-skyhook@{gain:g}"), "ride-skyhook-onoff", "ride-hybrid", "ride-balance",
            "ride-clipped-optimal", MODEL_SWITCHED, MODEL_SWITCHED_SKY, LEARNED_RIDE_POLICY]


def format_device_presets() -> str:
    """:data:`crashseat_env.physics.ride.DEVICE_PRESETS` as MODEL.md's table (with each preset's basis)."""
    from crashseat_env.physics.ride import DEVICE_PRESET_BASIS, DEVICE_PRESETS

    L = ["| device preset | c0 (N s/m) | F_y0 (N) | basis |", "|---|---|---|---|"]
    for name, d in DEVICE_PRESETS.items():
        L.append(f"| `{name}` | {d['mr_viscous']:g} | {d['mr_offstate_yield_N']:g} | "
                 f"{DEVICE_PRESET_BASIS.get(name, '')} |")
    return "\n".join(L)


def passive_damper_rows(flight_systems: int = MODEL_REFERENCE_FLIGHTS, presets=None, progress: bool = True) -> list:
    """For each vibration preset (default: all of :data:`crashseat_env.physics.ride.VIBRATION_PRESETS`), the best
    passive damper (:func:`passive_damper`) and the device's off-state: each one's expected linear a_w
    (:func:`crashseat_env.physics.ride.best_passive_damper`, the off-state as a one-value scan at the default c0) and
    each one flown on ``flight_systems`` scored flight segments (:func:`measure`'s ``ride-passive`` and ``best-passive``
    rows)."""
    from crashseat_env.physics.params import MR_VISCOUS_NS_PER_M
    from crashseat_env.common.progress import progress_bar
    from crashseat_env.physics.ride import VIBRATION_PRESETS, best_passive_damper

    rows = []
    for name in progress_bar(list(VIBRATION_PRESETS if presets is None else presets), "passive dampers",
                             disable=not progress):
        kw = {"vibration": {"preset": name}}
        data = measure(["ride-passive"], flight_systems=flight_systems, sweep=False, progress=False, env_kwargs=kw,
                       crash_only=("soft-landing-feedback",))
        flown = {r["controller"]: r for r in data["controllers"]}
        off = best_passive_damper(occupants=DEFAULT_OCCUPANTS, equipment_kg=DEFAULT_EQUIPMENT,
                                  vibration=kw["vibration"], c_grid=(MR_VISCOUS_NS_PER_M,))
        rows.append({"preset": name, "c_Ns_per_m": data["best_passive"]["c_Ns_per_m"],
                     "linear_aw_best": data["best_passive"]["linear_aw_mps2"], "c0_Ns_per_m": MR_VISCOUS_NS_PER_M,
                     "linear_aw_offstate": off["seat_aw"], "flown_aw_best": flown[BEST_PASSIVE]["ride_aw_mps2"],
                     "flown_aw_offstate": flown["ride-passive"]["ride_aw_mps2"], "flight_systems": flight_systems,
                     "flight_s": flown["ride-passive"]["flight_s"]})
    return rows


def format_passive_damper(rows) -> str:
    """:func:`passive_damper_rows` as MODEL.md's table."""
    L = ["| vibration | best c (N s/m) | linear a_w, best c (m/s²) | linear a_w, c0 (m/s²) | flown a_w, best c "
         "(m/s²) | flown a_w, off-state (m/s²) | off-state above best (flown) |",
         "|---|---:|---:|---:|---:|---:|---:|"]
    for r in rows:
        L.append(f"| `{r['preset']}` | {r['c_Ns_per_m']:.0f} | {r['linear_aw_best']:.4f} | "
                 f"{r['linear_aw_offstate']:.4f} | {r['flown_aw_best']:.4f} | {r['flown_aw_offstate']:.4f} | "
                 f"{100 * (r['flown_aw_offstate'] / r['flown_aw_best'] - 1):+.1f} % |")
    if rows:
        L += ["", f"Linear: the expected steady-state a_w of the linear suspension (`ride.linear_ride_aw`), mean over "
                  f"the default grid's occupants and equipment; c0 = {rows[0]['c0_Ns_per_m']:g} N s/m is the device's "
                  f"off-state viscous term without yield. Flown: {rows[0]['flight_systems']} scored flight segments "
                  f"({rows[0]['flight_s']:.0f} s of settled flight) with the `ideal` device (`ride-passive`) and with "
                  "the best c as a device without yield (`best-passive`)."]
    return "\n".join(L)


def yardstick_data(flight_systems: int = MODEL_FLIGHTS, devices=("ideal", "mr-yield"), progress: bool = True,
                   controllers=None, crash_only=MODEL_CRASH_ONLY) -> dict:
    """:func:`measure` of the yardsticks (``controllers``, default :func:`model_yardsticks`) on the ``helicopter``
    vibration for each device: ``{device: data}``."""
    from crashseat_env.common.progress import progress_bar

    out = {}
    for device in progress_bar(list(devices), "yardsticks per device", disable=not progress):
        out[device] = measure(model_yardsticks() if controllers is None else list(controllers),
                              flight_systems=flight_systems, sweep=False, progress=False,
                              env_kwargs={"vibration": {"preset": "helicopter"}, "device": device},
                              crash_only=crash_only)
    return out


def format_yardsticks(by_device: dict) -> str:
    """:func:`yardstick_data` as MODEL.md's tables: a_w per device against both references, VDV and SEAT % for the
    first device, every controller's crash figures and false alarms (first device) beside the crash-only
    controllers', and the targets of :data:`MODEL_TARGETED` (those measured)."""
    devices = list(by_device)
    first = by_device[devices[0]]
    gains = {d: {g["controller"]: g for g in reference_gains(data)} for d, data in by_device.items()}
    rows = {d: {r["controller"]: r for r in data["controllers"]} for d, data in by_device.items()}
    head = "| controller | " + " | ".join(f"`{d}` device: a_w (m/s²) | vs off-state | vs best passive"
                                        for d in devices)
    L = [head + " |", "|---|" + "---:|---:|---:|" * len(devices)]
    for r in first["controllers"]:
        name = r["controller"]
        if name in ("ride-passive", BEST_PASSIVE):
            continue
        cells = []
        for d in devices:
            g, row = gains[d].get(name), rows[d].get(name)
            cells.append("n/a | n/a | n/a" if g is None else
                         f"{row['ride_aw_mps2']:.4f} | {100 * g['aw_vs_offstate']:+.1f} % | "
                         f"{100 * g['aw_vs_best_passive']:+.1f} %")
        L.append(f"| `{name}` | " + " | ".join(cells) + " |")
    refs = "; ".join(f"`{d}`: off-state {rows[d]['ride-passive']['ride_aw_mps2']:.4f}, best passive "
                     f"{rows[d][BEST_PASSIVE]['ride_aw_mps2']:.4f} m/s² (c = "
                     f"{by_device[d]['best_passive']['c_Ns_per_m']:.0f} N s/m without yield)" for d in devices)
    flight_s = first["controllers"][0]["flight_s"]
    L += ["", f"Positive: that much below the reference. {first['flight_systems']} scored flight segments "
              f"({flight_s:.0f} s of settled flight), `helicopter` vibration; the references' a_w: {refs}. The gains "
              f"were tuned for the `ideal` device and are not retuned for another.", "",
          f"VDV and SEAT % as well, `{devices[0]}` device:", "", format_references(first)]
    L += ["", f"Crash figures and false alarms, `{devices[0]}` device (the 24 crashes of the default grid, each at a "
              f"random moment; false alarms: crash-level commands in the {flight_s:.0f} s of settled flight above):",
          "", "| controller | crash peak / IARV mean (worst) | end-stop hits | false alarms |", "|---|---:|---:|---:|"]
    for r in first["controllers"]:
        if r["controller"] in ("ride-passive", BEST_PASSIVE):
            continue
        L.append(f"| `{r['controller']}` | {r['crash_lumbar_iarv_mean']:.3f} ({r['crash_lumbar_iarv_worst']:.3f}) | "
                 f"{r['crash_end_stop_hits']} | {r['false_alarms']} |")
    for spec, r in first["crash_only"].items():
        L.append(f"| `{spec}` (crash task, impact at t = 0) | {r['crash_lumbar_iarv_mean']:.3f} "
                 f"({r['crash_lumbar_iarv_worst']:.3f}) | {r['crash_end_stop_hits']} | n/a |")
    names = {r["controller"] for r in first["controllers"]}
    lines = []
    for spec in MODEL_TARGETED:
        if spec not in names:
            continue
        for t, m, ok in targets(first, spec):
            if spec == "ride-clipped-optimal" and "crash" in t:
                continue                  # a pure ride law: no crash mode, its crash figures are not a target
            lines.append(f"| `{spec}` | {t} | {m} | {'yes' if ok else '**no**'} |")
    if lines:
        L += ["", f"Targets (`{devices[0]}` device; the crash figures on the 24 crashes of the default grid, each at "
                  "a random moment, against the best causal crash-only controller on the same crashes):", "",
              "| controller | target | measured | met |", "|---|---|---|---|", *lines]
    return "\n".join(L)


def model_tables(quick: bool = False, progress: bool = True) -> dict:
    """The text of each of :data:`MODEL_SECTIONS`, measured now (some 4 to 10 minutes on 2 shared cores; ``quick``, for
    tests: 2 flights per figure, the ``helicopter`` vibration, the ``ideal`` device, ``ride-clipped-optimal``,
    :data:`MODEL_SWITCHED_SKY` and :data:`LEARNED_RIDE_POLICY` only among the yardsticks, and the off-state c0 only
    in the device sweep)."""
    n_ref = 2 if quick else MODEL_REFERENCE_FLIGHTS
    n = 2 if quick else MODEL_FLIGHTS
    yard_kw = {"devices": ("ideal",), "controllers": ["ride-clipped-optimal", MODEL_SWITCHED_SKY, LEARNED_RIDE_POLICY],
               "crash_only": ("soft-landing-feedback",)} if quick else {}
    note = f"Written by `{MODEL_COMMAND}`" + (" (quick: 2 flights per figure, not for the docs)" if quick else "")
    sweep_kw = {"c0s": (300.0,), "yields": (0.0,), "flight_systems": 2} if quick else {}
    out = {"ride-device-presets": format_device_presets() + f"\n\n{note} from `ride.DEVICE_PRESETS`.",
           "ride-passive-damper": format_passive_damper(passive_damper_rows(
               n_ref, presets=("helicopter",) if quick else None, progress=progress)) + f"\n\n{note}.",
           "ride-yardsticks": format_yardsticks(yardstick_data(n, progress=progress, **yard_kw)) + f"\n\n{note}.",
           "ride-device-sweep": format_device_sweep(device_sweep(env_kwargs={"vibration": {"preset": "helicopter"}},
                                                                 progress=progress, **sweep_kw))
           + f"\n\n{note} (`device_sweep`: {sweep_kw.get('flight_systems', TUNE_SYSTEMS)} flight segments of the "
             "sweep seed per device, each from its own settling time; both laws at their tuned gains, not retuned "
             "per device)."}
    return out


def write_model_tables(path, texts: dict) -> None:
    """Replace each marked section of ``texts`` in the Markdown file ``path`` (docs/MODEL.md), keeping the rest; a
    section whose markers are missing is refused before anything is written (``ValueError``)."""
    from pathlib import Path

    from crashseat_env.common.io import write_section

    path = Path(path)
    old = path.read_text() if path.is_file() else ""
    missing = [name for name in texts if f"<!-- begin:{name} -->" not in old or f"<!-- end:{name} -->" not in old]
    if missing:
        raise ValueError(f"{path} has no marked section {', '.join(missing)} (<!-- begin:NAME --> ... "
                         "<!-- end:NAME -->); add the markers where the table goes")
    for name, text in texts.items():
        write_section(path, name, text)


def main(argv=None) -> int:
    """``python -m crashseat_env.reports.ride_results --model-tables [--quick] [--docs DIR]``: measure docs/MODEL.md's
    ride tables and rewrite their marked sections (a quick run prints them unless ``--docs`` is given)."""
    import argparse

    from crashseat_env.common.io import docs_folder

    ap = argparse.ArgumentParser(prog="python -m crashseat_env.reports.ride_results",
                                 description="Write docs/MODEL.md's ride tables (device presets, passive damper, "
                                             "yardsticks, device sweep) into their marked sections.")
    ap.add_argument("--model-tables", action="store_true", required=True, help="measure and write the tables")
    ap.add_argument("--quick", action="store_true", help="2 flights per figure (seconds; for tests): prints them "
                                                         "unless --docs is given")
    ap.add_argument("--docs", default=None, help="the folder holding MODEL.md (default: the checkout's docs/)")
    args = ap.parse_args(argv)
    docs = docs_folder(args.docs, quick=args.quick)
    if docs is not None and not (docs / "MODEL.md").is_file():
        raise SystemExit(f"ride_results: error: --docs {docs} has no MODEL.md")
    texts = model_tables(quick=args.quick)
    if docs is None:
        for name, text in texts.items():
            print(f"<!-- begin:{name} -->\n{text}\n<!-- end:{name} -->\n")
        return 0
    write_model_tables(docs / "MODEL.md", texts)
    print(f"wrote {', '.join(texts)} in {docs / 'MODEL.md'}")
    return 0


if __name__ == "__main__":
    raise SystemExit(main())
