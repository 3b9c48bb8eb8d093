"""The crash task on top of the simulator: episode preparation, observation and its sensor noise, reward,
termination, episode summary.

This module owns what an agent of the crash task sees and is paid, as pure functions of the
simulator's outputs on batches (shared by the single and the vector
environment, so they agree by construction); :data:`crashseat_env.tasks.registry.CRASH` is the task made of them, and
the ride-and-crash task (:mod:`crashseat_env.tasks.ride_task`) builds on them.  It knows nothing of Gymnasium.

Observation (``observe="basic"``), each value divided by its scale:

====  ==========================  ========  ==================================
idx   quantity                    scale     unit
====  ==========================  ========  ==================================
0     seat stroke                 0.381     m (1 = full stroke)
1     stroke rate                 10        m/s (positive downward stroke)
2     seat absolute velocity      15        m/s (z up)
3     seat absolute acceleration  490.3     m/s^2 (50 g)
4     floor absolute velocity     15        m/s
5     floor absolute acceleration 490.3     m/s^2
6     delivered damper force      15 kN     N (the device limit, ``MR_MAX_FORCE_N``)
7     time since impact           0.25      s
8     seat-pan weight (at 1 g)    1500      N (measured before impact)
9     floor velocity at impact    15        m/s (z up; latched at t = 0)
====  ==========================  ========  ==================================

Index 9 is the descent rate the crash sensor latches at impact (the floor's
velocity at t = 0, i.e. minus the pulse's velocity change).  A memoryless
policy cannot otherwise recover it once the pulse has begun, and the force
that uses the whole stroke depends on it.

``observe="full"`` appends the 14 internal states (6 positions / 0.1 m,
6 velocities / 10 m/s, DRI deflection / 0.05 m and rate / 5 m/s), the lumbar
load over IARV, the leg force / 5 kN and the end-stop force / 50 kN.
``observe="stopping"`` appends one value a seat can compute from its own
stroke sensor: the relative deceleration that would stop the stroke exactly
at the end-stop, ``max(stroke rate, 0)**2 / (2 * max(stroke left, 1 mm))``,
over 10 g.  It is a function of indices 0 and 1, given so that the policy
need not learn the quotient near the end of the stroke; with sensor noise it
is computed from the noisy indices 0 and 1 (:func:`recompute_stopping`).
Observations are clipped to [-OBS_BOUND, OBS_BOUND].
"""
from __future__ import annotations

from dataclasses import dataclass, fields

import numpy as np

from crashseat_env.physics import dynamics as dyn
from crashseat_env.physics.rows import update_systems_from
from crashseat_env.common import rng
from crashseat_env.common.checks import finite_number
from crashseat_env.physics.params import MR_MAX_FORCE_N, STROKE_LIMIT_M
from crashseat_env.physics.pulses import G

OBS_BOUND = 10.0
BASIC_OBS = (
    ("stroke", STROKE_LIMIT_M), ("stroke_rate", 10.0), ("seat_velocity", 15.0), ("seat_acceleration", 50 * G),
    ("floor_velocity", 15.0), ("floor_acceleration", 50 * G), ("damper_force", MR_MAX_FORCE_N),
    ("time_since_impact", 0.25), ("seat_pan_weight", 1500.0), ("impact_floor_velocity", 15.0),
)
FULL_EXTRA_OBS = tuple([(f"y_{i}", 0.1) for i in range(dyn.NDOF)] + [(f"v_{i}", 10.0) for i in range(dyn.NDOF)]
                       + [("dri_deflection", 0.05), ("dri_rate", 5.0), ("lumbar_over_iarv", 1.0),
                          ("leg_force", 5000.0), ("end_stop_force", 50000.0)])
STOPPING_OBS = (("stopping_deceleration", 10 * G),)
OBSERVE_MODES = ("basic", "full", "stopping")
_MIN_STROKE_LEFT_M = 1e-3


def action_to_force_N(action) -> np.ndarray:
    """The normalised action in [-1, 1] (clipped) as the MREA command in newtons, [0, MR_MAX_FORCE_N]."""
    return (np.clip(action, -1.0, 1.0) + 1.0) * (0.5 * MR_MAX_FORCE_N)


def force_to_action(force_N) -> np.ndarray:
    """The inverse of :func:`action_to_force_N` (not clipped)."""
    return np.asarray(force_N, dtype=np.float64) / (0.5 * MR_MAX_FORCE_N) - 1.0


def observation_names(mode: str) -> tuple[str, ...]:
    names = tuple(n for n, _ in BASIC_OBS)
    extra = {"full": FULL_EXTRA_OBS, "stopping": STOPPING_OBS}.get(mode, ())
    return names + tuple(n for n, _ in extra)


def observation_size(mode: str) -> int:
    return len(observation_names(mode))


_BASIC_SCALE = np.array([s for _, s in BASIC_OBS])
_FULL_SCALE = np.array([s for _, s in FULL_EXTRA_OBS])


def observe(model: dyn.SimModel, state: dyn.SimState, out: dyn.StepOutputs, mode: str) -> np.ndarray:
    """Noise-free observation (N, d), float64, scaled and clipped."""
    weight = model.static_load_N[:, 3]
    cols = [out.stroke_m, out.stroke_rate_mps, out.seat_vel_mps, out.seat_acc_mps2, out.floor_vel_mps,
            out.floor_acc_mps2, out.ea_force_N, out.t_s, weight, -model.params.pulse_dv_mps]
    rows = np.empty((len(cols), model.n))       # built (d, N): contiguous rows, returned transposed
    for j, col in enumerate(cols):
        np.divide(col, _BASIC_SCALE[j], out=rows[j])
    obs = rows.T
    if mode == "full":
        extra = np.concatenate([state.x[:, :dyn.DRI_V + 1], (out.lumbar_N / model.params.iarv_N)[:, None], out.leg_N[:, None],
                                out.end_stop_N[:, None]], axis=1) / _FULL_SCALE
        obs = np.concatenate([obs, extra], axis=1)
    elif mode == "stopping":
        obs = np.concatenate([obs, stopping_deceleration_mps2(model, out)[:, None] / STOPPING_OBS[0][1]], axis=1)
    return np.clip(obs, -OBS_BOUND, OBS_BOUND, out=obs)


def stopping_deceleration_mps2(model: dyn.SimModel, out: dyn.StepOutputs) -> np.ndarray:
    """The constant relative deceleration (N,) that stops the stroke exactly at the end-stop (0 when not closing)."""
    return _stopping(model.params.stroke_limit_m, out.stroke_m, out.stroke_rate_mps)


def _stopping(stroke_limit_m, stroke_m, rate_mps):
    left = np.maximum(stroke_limit_m - stroke_m, _MIN_STROKE_LEFT_M)
    closing = np.maximum(rate_mps, 0.0)
    return closing * closing / (2.0 * left)


def recompute_stopping(model: dyn.SimModel, obs: np.ndarray) -> None:
    """Rewrite the stopping column of (N, 11) observations from their (noisy) stroke and rate columns, in place.

    With sensor noise the seat computes the value from its own noisy stroke sensor, so its error grows as
    the stroke left shrinks, as it would on a real seat.
    """
    stroke_m = obs[:, 0] * BASIC_OBS[0][1]
    rate_mps = obs[:, 1] * BASIC_OBS[1][1]
    value = _stopping(model.params.stroke_limit_m, stroke_m, rate_mps) / STOPPING_OBS[0][1]
    obs[:, len(BASIC_OBS)] = np.clip(value, -OBS_BOUND, OBS_BOUND)


def add_sensor_noise(model: dyn.SimModel, obs: np.ndarray, std: float, seeds: np.ndarray, episodes: np.ndarray,
                     steps: np.ndarray, mode: str) -> np.ndarray:
    """``obs`` (n, d) of the systems with these ``seeds``, ``episodes`` and step counts ``steps`` plus Gaussian
    noise of ``std`` (scaled units) on every value, clipped to the bound; the ``stopping`` value is recomputed
    from the noisy stroke and rate.  Each value's draw is the counter-based hash of (seed, episode, noise
    stream, step x d + index), so a system's noise depends neither on the batch nor on the other systems."""
    d = obs.shape[1]
    counter = steps[:, None].astype(np.uint64) * np.uint64(d) + np.arange(d, dtype=np.uint64)
    noisy = obs + std * rng.normal(seeds[:, None], episodes[:, None], rng.STREAM_NOISE, counter)
    noisy = np.clip(noisy, -OBS_BOUND, OBS_BOUND)
    if mode == "stopping":
        recompute_stopping(model, noisy)
    return noisy


@dataclass(frozen=True)
class RewardWeights:
    """Weights of the reward terms (see :func:`reward`).  All non-negative."""

    peak: float = 3.0              # per unit rise of the running peak lumbar load over IARV (3: mild crashes
    #                                weigh more; the training default too, docs/TRAINING_STUDY.md, peak3)
    peak_rel: float = 0.0          # per unit rise of the running peak lumbar load over the full-stroke load
    iarv: float = 10.0             # per unit rise of the running exceedance max(0, peak/IARV - 1)
    iarv_event: float = 1.0        # once, when the peak first exceeds IARV
    end_stop_event: float = 1.0    # once, at the first end-stop hit
    end_stop_energy: float = 1.0   # per kJ of impact kinetic energy at each end-stop entry

    @classmethod
    def from_dict(cls, d) -> "RewardWeights":
        if d is None:
            return cls()
        if isinstance(d, cls):
            return d
        valid = [f.name for f in fields(cls)]
        if not isinstance(d, dict):
            raise ValueError(f"reward_weights must be a dict with keys from {valid}, got {d!r}")
        unknown = sorted(set(d) - set(valid))
        if unknown:
            raise ValueError(f"unknown reward weight(s) {unknown}; valid: {', '.join(valid)}")
        return cls(**{k: finite_number(f"reward weight {k}", v, non_negative=True) for k, v in d.items()})


REWARD_TERMS = ("reward_peak", "reward_iarv", "reward_end_stop")


def full_stroke_lumbar_N(model: dyn.SimModel) -> np.ndarray:
    """A per-system scale of the best achievable peak lumbar load (N,), for the ``peak_rel`` reward term.

    The seat stops from the pulse's velocity change ``dv`` at the constant
    deceleration that uses the whole stroke ``S`` while the floor moves
    ``dv * T / 2`` (exact for a symmetric triangle of duration ``T``):
    ``a = dv**2 / (2 (S + dv T / 2))``; the load is the static lumbar load
    scaled to ``1 + a / g``.  It ignores the body's dynamics, so it is a
    scale (within tens of per cent of the oracle bound), not a bound.
    """
    p = model.params
    return _full_stroke_lumbar(model.static_load_N[:, 2], p.pulse_dv_mps, p.stroke_limit_m, p.pulse_duration_s)


def _full_stroke_lumbar(static_lumbar_N, pulse_dv_mps, stroke_limit_m, pulse_duration_s) -> np.ndarray:
    """:func:`full_stroke_lumbar_N` of its arrays (a batch's, or some systems' rows: the same arithmetic)."""
    dv = np.abs(pulse_dv_mps)
    decel = dv ** 2 / (2.0 * (stroke_limit_m + 0.5 * dv * pulse_duration_s))
    return static_lumbar_N * (1.0 + decel / G)


@dataclass
class TaskState:
    """Per-system running quantities of the task (N,).  Not frozen: the env owns the arrays, and
    :func:`reset_task_rows` rewrites the rows of systems that start an episode in place; :func:`reward` and
    :func:`termination` return a new state (new arrays for what they change) and leave theirs as they were."""

    peak_ratio: np.ndarray      # running peak lumbar / IARV
    iarv_over_ref: np.ndarray   # IARV / full_stroke_lumbar_N (fixed per episode)
    exceeded: np.ndarray        # bool: peak went over IARV
    hit: np.ndarray             # bool: end-stop hit
    rest_steps: np.ndarray      # consecutive steps at rest after the pulse


def prepare_episode(ts, cfg, model: dyn.SimModel, sampler, idx: np.ndarray, seeds, episodes, options) -> bool:
    """Choose the scenarios of systems ``idx`` for their next episode (``sampler``: the env's
    :class:`~crashseat_env.tasks.scenarios.ScenarioSampler`, given their seeds and episode numbers and the reset
    ``options``) and rebuild what changed in ``model``; True if any system's rows changed.  The crash task
    keeps nothing of it in its state ``ts``."""
    parts, episode = sampler.prepare(idx, seeds, episodes, options)
    update_systems_from(model, parts, episode, copy=getattr(sampler, "row_copy", None))
    return bool(parts or episode)


def new_task_state(model: dyn.SimModel) -> TaskState:
    n = model.n
    start = model.static_load_N[:, 2] / model.params.iarv_N
    scale = model.params.iarv_N / full_stroke_lumbar_N(model)
    return TaskState(start.copy(), scale, np.zeros(n, bool), np.zeros(n, bool), np.zeros(n, np.int64))


def reset_task_state(ts: TaskState, model: dyn.SimModel, mask: np.ndarray) -> TaskState:
    """``ts`` with the systems in ``mask`` at the start of an episode (pure: ``ts`` is left as it is)."""
    out = TaskState(*(getattr(ts, f.name).copy() for f in fields(TaskState)))
    reset_task_rows(out, model, np.nonzero(mask)[0])
    return out


def reset_task_rows(ts: TaskState, model: dyn.SimModel, idx: np.ndarray) -> None:
    """Put systems ``idx`` of ``ts`` at the start of an episode, **in place** (the other rows are not touched);
    the rows are bitwise those of :func:`new_task_state`, computed for those systems only."""
    idx = np.asarray(idx, dtype=np.intp)
    if idx.size == 0:
        return
    p = model.params
    static, iarv = model.static_load_N[idx, 2], p.iarv_N[idx]
    ts.peak_ratio[idx] = static / iarv
    ts.iarv_over_ref[idx] = iarv / _full_stroke_lumbar(static, p.pulse_dv_mps[idx], p.stroke_limit_m[idx],
                                                       p.pulse_duration_s[idx])
    ts.exceeded[idx] = False
    ts.hit[idx] = False
    ts.rest_steps[idx] = 0


def reward(w: RewardWeights, model: dyn.SimModel, ts: TaskState, out: dyn.StepOutputs):
    """Per-step reward (N,), its terms, and the new task state.

    Terms telescope, so over an episode: ``reward_peak`` sums to
    ``-peak * (peak lumbar - static lumbar) / IARV``; ``reward_iarv`` to
    ``-iarv * max(0, peak/IARV - 1) - iarv_event`` if IARV was exceeded; and
    ``reward_end_stop`` to ``-end_stop_event`` on a hit minus
    ``end_stop_energy`` per kJ of impact energy (seat + body above the foot).
    An episode under IARV with no hit therefore scores in (-peak, 0], and
    any other scores below -min(iarv_event, end_stop_event) - (peak reached).
    An episode over IARV always ranks below every safe one (its peak's rise
    alone costs at least ``peak * (1 - static/IARV)``).  An end-stop hit ranks
    below every safe episode only while ``peak * (1 - static/IARV)`` stays
    below ``end_stop_event``: true for ``peak`` 1, not for the default 3 (the
    training default), under which a low-energy hit on a mild crash can
    outscore a safe episode with a high peak; the scores count hits apart.
    ``peak_rel`` (default 0) pays every scenario in proportion to its own
    achievable load, as the ratio-to-oracle measure does, instead of in units
    of IARV, which weights mild crashes little; with it the ranking above
    holds only while ``peak_rel * IARV / full_stroke_lumbar_N`` stays below
    ``min(iarv_event, end_stop_event)``.
    """
    ratio = out.lumbar_step_max_N / model.params.iarv_N
    new_peak = np.maximum(ts.peak_ratio, ratio)
    coef = w.peak + w.peak_rel * ts.iarv_over_ref if w.peak_rel else w.peak
    r_peak = -coef * (new_peak - ts.peak_ratio)
    over_old = np.maximum(ts.peak_ratio - 1.0, 0.0)
    over_new = np.maximum(new_peak - 1.0, 0.0)
    exceeded = ts.exceeded | (new_peak > 1.0)
    r_iarv = -w.iarv * (over_new - over_old) - w.iarv_event * (exceeded & ~ts.exceeded)
    impact = out.end_stop_impact_mps
    hit_now = (impact > 0) | (out.end_stop_N > 0)
    hit = ts.hit | hit_now
    stroking_mass = model.absorber_static_N / G  # seat + every body above the foot
    energy_kJ = 0.5 * stroking_mass * impact ** 2 / 1000.0
    r_es = -w.end_stop_event * (hit & ~ts.hit) - w.end_stop_energy * energy_kJ
    total = r_peak + r_iarv + r_es
    terms = {"reward_peak": r_peak, "reward_iarv": r_iarv, "reward_end_stop": r_es}
    return total, terms, TaskState(new_peak, ts.iarv_over_ref, exceeded, hit, ts.rest_steps)


#: Rest test: after the pulse has ended, the stroke rate is exactly 0 (the
#: absorber sticks, or the seat rests on the end-stop) and the lumbar load sets
#: no new episode peak, for this many consecutive control steps.
REST_STEPS = 10


def termination(model: dyn.SimModel, ts: TaskState, out: dyn.StepOutputs, end_stop_limit_mps=None):
    """Terminated (N,) bool and the updated task state (rest counter).  ``ts`` is the state after this
    step's :func:`reward` (its running peak includes this step)."""
    after_pulse = out.t_s >= model.params.pulse_duration_s
    # a body still loading the stopped seat (lumbar load at a new peak) is not at rest
    still_loading = out.lumbar_step_max_N / model.params.iarv_N >= ts.peak_ratio
    resting = after_pulse & (out.stroke_rate_mps == 0.0) & ~still_loading
    rest = np.where(resting, ts.rest_steps + 1, 0)
    terminated = rest >= REST_STEPS
    if end_stop_limit_mps is not None:
        terminated |= out.end_stop_impact_mps > end_stop_limit_mps
    return terminated, TaskState(ts.peak_ratio, ts.iarv_over_ref, ts.exceeded, ts.hit, rest)


SUMMARY_FIELDS = ("peak_lumbar_N", "iarv_N", "lumbar_iarv_ratio", "stroke_max_m", "end_stop_hit",
                  "end_stop_impact_mps", "dri_seat", "dri_pelvis", "energy_absorbed_J", "ea_force_max_N",
                  "leg_over_centre")


def summary_arrays(summary, model: dyn.SimModel) -> dict:
    """The episode summary as arrays (N,), named as in the JSON outputs."""
    iarv = model.params.iarv_N
    return {
        "peak_lumbar_N": summary.peak_lumbar_N.copy(),
        "iarv_N": iarv.copy(),
        "lumbar_iarv_ratio": summary.peak_lumbar_N / iarv,
        "stroke_max_m": summary.stroke_max_m.copy(),
        "end_stop_hit": summary.end_stop_hit.copy(),
        "end_stop_impact_mps": summary.end_stop_impact_mps.copy(),
        "dri_seat": summary.dri_seat,
        "dri_pelvis": summary.dri_pelvis,
        "energy_absorbed_J": summary.energy_absorbed_J.copy(),
        "ea_force_max_N": summary.ea_force_max_N.copy(),
        "leg_over_centre": summary.leg_over_centre.copy(),
    }
