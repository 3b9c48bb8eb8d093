"""``mpc-ce``: the causal reference -- identify the crash from the seat's own sensors, plan the rest of it with the
oracle's optimiser, and re-identify and re-plan as the crash unfolds, hedging over the candidates still plausible
(the tuned knobs: the plan of the lightest plausible equipment, the first plan from the oracle's four starts).

This module owns the identification of a crash from the basic observation so far (:func:`identify`), the hedged
planner (:func:`solve_hedged`), the :class:`MPCCE` policy that plays its plans, its tuned knobs
(:func:`tuned`, ``mpc_ce_tuned.json``), its timing command, and :class:`Labeller`, mpc-ce as a DAgger teacher (told
what a clone played by :meth:`MPCCE.played`).

**What it knows.**  Only the past: the basic observation (stroke, stroke rate, seat acceleration, floor
acceleration, damper force, the seat-pan weight measured before impact and the sink rate latched at impact), the
commands it played and the clock.  It does not declare ``uses_scenario``, so the scenario's parameters are
withheld from it (:mod:`crashseat_env.evaluation.policy`); the oracle knows the future, ``mpc-ce`` knows only the past,
and the gap between them is what that information costs.

**Hold.**  For the first ``identify_s`` (5 ms, one knot spacing of the oracle's schedule) it commands ``hold_N``
(15 kN, the MR limit: without lag the seat then rides the floor until the load passes what the occupant
transmits, which costs the nominal plan nothing; with an MR lag the yield force is on its way up, and the damper
force it reads tells the lag).

**Identification** at every decision, from the whole window so far, within a stated family:

* *Pulse:* a symmetric triangle that starts at impact (the family of every shipped and every training pulse).
  Its velocity change is the latched sink rate (``-impact_floor_velocity``, averaged over the window, as is the
  seat-pan weight: both are constants the seat reports at every step, so their sample spread is the sensor's
  noise); its peak is the least-squares fit of the triangle to the sensed floor acceleration
  (:func:`fit_triangle_peak`: the rise's slope through the origin in closed form while the window is on the
  rise, ``a_peak = sqrt(slope dv)``; past the apex a grid over the peak).
* *Occupant:* for each equipment candidate, the occupant mass whose seat-pan weight at 1 g plus that equipment is
  the measured weight (:func:`occupant_mass_kg`, bisection on the model's own segment masses).
* *Equipment and MR lag:* every candidate of :data:`EQUIPMENT_CANDIDATES_KG` (0, 2.5, ..., 20 kg: the training
  range) x :data:`LAG_CANDIDATES_S` (0, 5, 10, 20 ms: a first-order yield-force lag) is simulated over the window
  (the project's own simulator, nominal 20 kg seat, default leg, the identified pulse, the commands actually
  played) and scored by its squared difference from the sensed stroke, stroke rate, seat acceleration and damper
  force (observation's scaled units).  The best is the certainty-equivalent estimate.  The noise level is
  estimated from the best candidate's residual per value (model error counts as noise; never below
  :data:`NOISE_FLOOR`), and a candidate is *plausible* when its excess squared error is within
  ``plausible_chi2`` (6: about the 95 % level of a chi-square with two degrees of freedom) noise variances of the
  best: a likelihood-ratio test under Gaussian noise.  The *guard* is the heaviest plausible equipment (the most
  energy to absorb) at its best-matching lag, with the sink rate's upper quantile ``mean + dv_z x its standard
  error`` (``dv_z`` 0 by default).

**Planning** (:func:`solve_hedged`): the oracle's optimiser (:class:`~crashseat_env.baselines.oracle._Problem`:
its SLP trust-region rounds, stages, acceptance and objective, unchanged; a first plan from the constant-ideal
start, or from each of the oracle's start shapes with the best kept when ``starts`` names them: the tuned knobs do,
the constructor does not, see :data:`FIRST_PLAN_STARTS`), with the knots at or before the decision pinned to the
commands already played (``fixed``).  With ``hedge`` =
``"guard"`` (the constructor's default) it minimises the best match's peak lumbar load while keeping the best
match *and* the guard within the stroke limit less ``stroke_margin_m`` (3 mm by default; tuned: 6 mm);
``"none"`` plans for the best match alone (certainty equivalence); ``"median-guard"`` and
``"light-guard"`` put the median or the lightest plausible equipment in the objective (the guard kept off the
end-stop); ``"heaviest"`` plans for the guard alone; ``"regret"`` minimises the largest ratio, over the best match
and the lightest and heaviest plausible equipment, of that candidate's peak to its own certainty-equivalent plan's
(:func:`_regret_weights`: a min-max-regret plan, the best match held to the stroke limit), ``"regret-guard"`` the
same with the heaviest held too; ``"light"`` plans for the lightest plausible equipment alone, held to the stroke
limit: braking too hard early makes a peak no later decision can take back, braking too little early is corrected
by the next decision while the stroke is still unused (the tuned choice: docs/MODEL.md).  Without noise only the best
match is plausible, so every hedge plans the same.

**Closed loop.**  The first plan (at ``identify_s``) runs the oracle's settings (its start: :data:`FIRST_PLAN_STARTS`);
at each later decision of
``replan_s`` (10, 20, 30 and 45 ms) the crash is identified again from the longer window and the plan is
re-optimised from the last one (``replan_rounds`` = 10 rounds, no restart), the elapsed knots pinned.  The past the
planner simulates is the identified model's fit to the measured past (the fitted triangle, not the raw noisy
floor samples).  After the last decision the plan is played open loop.  Every system due at one decision is
planned in one batch; a decision identical to one made before (the same identified crash, pinned past and warm
start: a noise-free episode played again after an autoreset) reuses its plan.

**Cost.**  A plan is an optimiser run (about a second per crash in a batch, and each re-plan a fraction of that,
on one core; ``plan_seconds`` holds each batch's wall-clock): a yardstick, not a real-time controller.

The tuned knobs (:func:`tuned` reads ``mpc_ce_tuned.json``, written by ``python -m crashseat_env.baselines.tune_mpc_ce``
on crashes drawn from the training ranges; the constructor's defaults where it has none) and the measured
figures are in docs/MODEL.md.
"""
from __future__ import annotations

import dataclasses
import hashlib
import json
import sys
import time
from pathlib import Path

import numpy as np

from crashseat_env.physics import dynamics as dyn
from crashseat_env.physics.params import (DEFAULT_SEAT_MASS_KG, MR_MAX_FORCE_N, OCCUPANT_MASS_RANGE_KG,
                                              SimParams, concat_params, make_params, segment_masses)
from crashseat_env.physics.pulses import G, triangle
from crashseat_env.tasks.task import BASIC_OBS

from .base import Policy, decode
from .oracle import (FREE_STROKE_LIMIT_M, START_SHAPES, OracleSettings, _as_mrea, _constant_ideal, _Problem, _rank,
                     _shaped_starts, _simulate, knot_times, run_rounds,
                     scenario_digest, schedule_force)

#: The equipment masses the identification chooses from (kg): the training range (0-20 kg) in 2.5 kg steps.
EQUIPMENT_CANDIDATES_KG = tuple(np.arange(0.0, 20.0 + 1e-9, 2.5))
#: The MR yield-force time constants the identification chooses from (s): ideal, then 5, 10 and 20 ms.
LAG_CANDIDATES_S = (0.0, 0.005, 0.01, 0.02)
#: The observation columns the equipment match compares (stroke, stroke rate, seat acceleration, damper force).
MATCH_COLUMNS = (0, 1, 3, 6)
#: The default decision times (s) after the first plan at ``identify_s``: re-identify and re-plan there.
REPLAN_S = (0.01, 0.02, 0.03, 0.045)
#: The oracle start shapes of a first plan for the constructor (``starts`` of its OracleSettings): constant-ideal alone,
#: the cheap planner.  The tuned knobs (``mpc_ce_tuned.json``, which ``mpc-ce`` plays) name all four of the oracle's:
#: ``tune_mpc_ce`` chose them on its training-range crashes (docs/MODEL.md), at about five times a first plan's cost.
FIRST_PLAN_STARTS = "constant-ideal"
#: How a plan hedges over the plausible candidates: ``none`` plans for the best match alone (certainty
#: equivalence); ``guard`` minimises the best match's peak while keeping the heaviest plausible candidate off the
#: end-stop too; ``median-guard`` the same with the median plausible equipment in the objective; ``heaviest`` plans
#: for the heaviest plausible candidate alone; ``light-guard`` puts the lightest plausible equipment in the objective
#: and keeps the heaviest off the end-stop; ``regret`` minimises the largest ratio, over the best match and the
#: lightest and heaviest plausible equipment, of that candidate's peak to its own certainty-equivalent plan's (a
#: min-max-regret plan), the best match held to the stroke limit; ``regret-guard`` the same with the heaviest held too.
#: ``light`` plans for the lightest plausible equipment alone (at its best-matching lag): over-braking early is
#: irreversible (the peak it makes stays), braking too little early is not (a later decision, with the longer window,
#: brakes harder while the stroke is unused), so it plans for the least energy the window still allows.
HEDGES = ("none", "guard", "median-guard", "light-guard", "heaviest", "regret", "regret-guard", "light")
#: The floor of the noise level the plausibility test assumes (scaled units): far below any sensor's, so that
#: without noise only the best-matching candidates (and exact ties) are plausible.
NOISE_FLOOR = 1e-6
_SCALE = np.array([s for _, s in BASIC_OBS])
_NB = len(BASIC_OBS)


@dataclasses.dataclass(frozen=True)
class Identification:
    """The crash :func:`identify` found, per system (arrays (N,)), and the model rows built for it.

    ``equipment_kg``, ``lag_s`` and ``occupant_kg`` are the best-matching candidate's (certainty equivalence),
    ``params`` its model rows (the sink rate's mean); ``guard_equipment_kg`` and ``guard_lag_s`` the heaviest
    plausible candidate's (at its best-matching lag), ``guard_params`` its rows (the sink rate's upper quantile
    ``dv_z``).  ``match_cost`` (N, C) is each candidate's squared error (scaled units), ``plausible`` (N, C) which
    candidates pass the likelihood-ratio test, ``noise_std`` the noise level estimated from the window (scaled
    units), ``candidates`` the (C, 2) grid of (equipment kg, lag s)."""

    peak_g: np.ndarray
    dv_mps: np.ndarray
    dv_se_mps: np.ndarray
    equipment_kg: np.ndarray
    lag_s: np.ndarray
    occupant_kg: np.ndarray
    guard_equipment_kg: np.ndarray
    guard_lag_s: np.ndarray
    median_equipment_kg: np.ndarray
    light_equipment_kg: np.ndarray
    match_cost: np.ndarray
    plausible: np.ndarray
    noise_std: np.ndarray
    candidates: np.ndarray
    params: object              # SimParams of the best-matching crashes (MREA)
    guard_params: object        # SimParams of the guard crashes (MREA)
    median_params: object       # SimParams of the median plausible equipment at its best lag (the sink rate's mean)
    light_params: object        # SimParams of the lightest plausible equipment at its best lag (the sink rate's mean)


def occupant_mass_kg(seat_pan_weight_N: float, equipment_kg: float, iterations: int = 60) -> float:
    """The occupant mass (kg) whose seat-pan weight at 1 g (all but calf and foot, plus the equipment) is
    ``seat_pan_weight_N``, by bisection on the model's own segment masses (exact to float rounding, where
    :func:`~crashseat_env.baselines.mpc.occupant_from_weight`'s table is within about 0.01 kg), in the model's range."""
    lo, hi = OCCUPANT_MASS_RANGE_KG
    target = float(seat_pan_weight_N) / G - float(equipment_kg)

    def carried(m):
        return m - segment_masses(m)[2][5]
    if target <= carried(lo):
        return float(lo)
    if target >= carried(hi):
        return float(hi)
    for _ in range(iterations):
        mid = 0.5 * (lo + hi)
        if carried(mid) < target:
            lo = mid
        else:
            hi = mid
    return 0.5 * (lo + hi)


def fit_triangle_peak(acc_mps2: np.ndarray, t_s: np.ndarray, dv_mps: np.ndarray) -> np.ndarray:
    """The peak (m/s^2) of the symmetric triangle of velocity change ``dv_mps`` (N,) that starts at t = 0 and
    best fits (least squares) the sensed floor accelerations ``acc_mps2`` (N, S) at times ``t_s`` (S,).

    While the window lies on the rise the model is ``a = r t`` with ``r = a_peak**2 / dv``: the fit through the
    origin, in closed form.  Once the window may reach past the apex, a grid over the peak (0.25 g, then
    0.005 g around the best) on the whole triangle."""
    acc = np.asarray(acc_mps2, dtype=np.float64)
    t = np.asarray(t_s, dtype=np.float64)
    dv = np.asarray(dv_mps, dtype=np.float64)
    slope = np.maximum((acc * t).sum(axis=1) / (t * t).sum(), 1.0)
    peak = np.sqrt(slope * dv)
    past_apex = t[-1] > dv / peak            # the window reaches past the fitted apex (T / 2 = dv / a_peak)
    if past_apex.any():
        rows = np.nonzero(past_apex)[0]
        a, d = acc[rows], dv[rows, None]

        def sse(grid):                      # grid (R, M) peaks; the triangle at every t
            half = d / grid                 # (R, M)
            shape = np.clip(1.0 - np.abs(t[None, None, :] / half[:, :, None] - 1.0), 0.0, None)
            return ((a[:, None, :] - grid[:, :, None] * shape) ** 2).sum(axis=2)
        coarse = np.tile(np.arange(3.0, 120.0, 0.25) * G, (rows.size, 1))
        best = coarse[np.arange(rows.size), np.argmin(sse(coarse), axis=1)]
        fine = best[:, None] + np.arange(-0.25, 0.25 + 1e-9, 0.005)[None, :] * G
        peak[rows] = fine[np.arange(rows.size), np.argmin(sse(fine), axis=1)]
    return peak


def _candidate_params(weight_N, peak_g, dv_mps, candidates):
    """SimParams rows, one per (system, candidate (equipment, lag)) pair, systems outer."""
    n = weight_N.size
    occ, pulses, eq, lag = [], [], [], []
    for i in range(n):
        pulse = triangle(peak_g=float(peak_g[i]), dv_mps=float(dv_mps[i]), name="mpc-ce-identified")
        occ_of = {}
        for e, tau in candidates:
            if e not in occ_of:
                occ_of[e] = occupant_mass_kg(weight_N[i], e)
            occ.append(occ_of[e])
            pulses.append(pulse)
            eq.append(float(e))
            lag.append(float(tau))
    return make_params(occupant=occ, pulse=pulses, equipment_kg=eq, absorber="mrea",
                       seat_mass_kg=DEFAULT_SEAT_MASS_KG, mr_lag_s=lag)


def identify(obs_history: np.ndarray, commands_N: np.ndarray, dt: float, equipment=EQUIPMENT_CANDIDATES_KG,
             lags=(0.0,), plausible_chi2: float = 6.0, dv_z: float = 0.0) -> Identification:
    """The crash of each system from its basic observations ``obs_history`` (N, S + 1, >= 10: the observations at
    t = 0, dt, ..., S dt, in the observation's scaled units) and the commands ``commands_N`` (N, S) it played over
    the S steps between them (see the module docstring for the family, the estimators and the guard)."""
    obs = np.asarray(obs_history, dtype=np.float64)[:, :, :_NB]
    cmds = np.asarray(commands_N, dtype=np.float64)
    n, s1, _ = obs.shape
    steps = s1 - 1
    if steps < 1 or cmds.shape != (n, steps):
        raise ValueError(f"identify needs observations (N, S + 1, 10) and commands (N, S) with S >= 1, got "
                         f"{obs.shape} and {cmds.shape}")
    t = np.arange(1, s1) * dt
    # the latched sink rate and the seat-pan weight are constants the seat reports at every step: their mean over
    # the window (under sensor noise, its noise falls as 1 / sqrt(S + 1)); the sink rate's sample spread is the
    # sensor's noise, so its standard error is known too
    sink = -obs[:, :, 9] * _SCALE[9]
    dv = np.maximum(sink.mean(axis=1), 0.1)                               # m/s
    dv_se = sink.std(axis=1) / np.sqrt(s1)
    peak_g = fit_triangle_peak(obs[:, 1:, 5] * _SCALE[5], t, dv) / G
    weight = obs[:, :, 8].mean(axis=1) * _SCALE[8]
    cand = np.array([(float(e), float(tau)) for e in equipment for tau in lags])
    c = len(cand)
    rows = _candidate_params(weight, peak_g, dv, cand)
    model = dyn.build_model(rows, dt)
    state = dyn.initial_state(model)
    err = np.zeros(n * c)
    cols = list(MATCH_COLUMNS)
    sensed = obs[:, 1:, cols]                              # (N, S, 4)
    for j in range(steps):
        state, out = dyn.step(model, state, np.repeat(cmds[:, j], c))
        sim = np.stack([out.stroke_m, out.stroke_rate_mps, out.seat_acc_mps2, out.ea_force_N], axis=1)
        err += ((sim / _SCALE[cols] - np.repeat(sensed[:, j], c, axis=0)) ** 2).sum(axis=1)
    err = err.reshape(n, c)
    best = np.argmin(err, axis=1)
    low = err[np.arange(n), best]
    # the noise level of the window: the best candidate's residual per value (model error counts as noise)
    noise = np.maximum(np.sqrt(low / (len(cols) * steps)), NOISE_FLOOR)
    plausible = err - low[:, None] <= plausible_chi2 * noise[:, None] ** 2
    # the guard: the heaviest plausible equipment (the most energy to absorb), at its best-matching lag
    heavy = np.where(plausible, cand[None, :, 0], -np.inf).max(axis=1)
    guard = np.argmin(np.where(plausible & (cand[None, :, 0] == heavy[:, None]), err, np.inf), axis=1)
    # the median plausible equipment (the lower of two middles), at its best-matching lag
    eqs = np.where(plausible, cand[None, :, 0], np.nan)
    mid = np.array([np.unique(e[np.isfinite(e)])[(np.unique(e[np.isfinite(e)]).size - 1) // 2] for e in eqs])
    median = np.argmin(np.where(plausible & (cand[None, :, 0] == mid[:, None]), err, np.inf), axis=1)
    light_kg = np.where(plausible, cand[None, :, 0], np.inf).min(axis=1)
    light = np.argmin(np.where(plausible & (cand[None, :, 0] == light_kg[:, None]), err, np.inf), axis=1)
    params = rows.select(np.arange(n) * c + best)
    median_params = rows.select(np.arange(n) * c + median)
    light_params = rows.select(np.arange(n) * c + light)
    dv_guard = dv + dv_z * dv_se
    guard_params = params if dv_z == 0 and (guard == best).all() else _candidate_rows(
        weight, peak_g, dv, dv_guard, cand[guard])
    return Identification(peak_g=peak_g, dv_mps=dv, dv_se_mps=dv_se, equipment_kg=cand[best, 0],
                          lag_s=cand[best, 1], occupant_kg=np.asarray(params.occupant_mass_kg, dtype=np.float64).copy(),
                          guard_equipment_kg=cand[guard, 0], guard_lag_s=cand[guard, 1],
                          median_equipment_kg=cand[median, 0], light_equipment_kg=cand[light, 0], match_cost=err,
                          plausible=plausible, noise_std=noise, candidates=cand, params=params,
                          guard_params=guard_params, median_params=median_params,
                          light_params=light_params)


def _candidate_rows(weight_N, peak_g, dv_fit, dv_mps, candidates):
    """One SimParams row per system: its candidate (equipment, lag) with a triangle of velocity change ``dv_mps``
    and the rising slope fitted (``peak_g**2 / dv_fit``, so the peak is ``peak_g * sqrt(dv / dv_fit)``)."""
    peak = peak_g * np.sqrt(dv_mps / dv_fit)
    pulses = [triangle(peak_g=float(peak[i]), dv_mps=float(dv_mps[i]), name="mpc-ce-guard") for i in range(len(peak))]
    return make_params(occupant=[occupant_mass_kg(weight_N[i], candidates[i, 0]) for i in range(len(peak))],
                       pulse=pulses, equipment_kg=candidates[:, 0].tolist(), absorber="mrea",
                       seat_mass_kg=DEFAULT_SEAT_MASS_KG, mr_lag_s=candidates[:, 1].tolist())


# ------------------------------------------------------------------ the hedged planner --

def _combine(out: dict, reps: int, members: list[int], limits: np.ndarray, weights=None, constrained=None) -> dict:
    """One problem's rows of a batched simulation, its candidates combined: the objective's lumbar loads (the
    first member's; with ``weights``, every weighted member's loads times its weight, side by side, so the peak is
    the largest weighted peak), the worst stroke over the ``constrained`` members (default all; as the first
    member's stroke plus the largest excess of any of them over its own limit), their end-stop hits and the
    fastest impact."""
    first = members[0]
    sl = lambda m: slice(m * reps, (m + 1) * reps)           # noqa: E731
    held = [m for j, m in enumerate(members) if constrained is None or constrained[j]]
    excess = np.max([out["stroke"][sl(m)] - limits[m] for m in held], axis=0)
    if weights is None:
        lumbar, peak = out["lumbar"][sl(first)], out["peak"][sl(first)]
    else:
        scored = [(m, w) for m, w in zip(members, weights) if w is not None]
        lumbar = np.concatenate([w * out["lumbar"][sl(m)] for m, w in scored], axis=1)
        peak = np.max([w * out["peak"][sl(m)] for m, w in scored], axis=0)
    return {"lumbar": lumbar, "peak": peak, "stroke": limits[first] + excess,
            "hit": np.any([out["hit"][sl(m)] for m in held], axis=0),
            "impact": np.max([out["impact"][sl(m)] for m in held], axis=0)}


def solve_hedged(objective: SimParams, guard: SimParams, dt: float, settings: OracleSettings, fixed: np.ndarray,
                 start=None, others=(), weights=None) -> np.ndarray:
    """Knot forces (N, K) that minimise the peak lumbar load of each ``objective`` row while keeping it and its
    ``guard`` row (the same schedule) within the stroke limit: the oracle's optimiser
    (:class:`~crashseat_env.baselines.oracle._Problem`, its SLP rounds, stages and acceptance unchanged) fed the
    objective's lumbar samples and the worst stroke over the two.  With ``others`` (more candidate rows, each
    N rows) and ``weights`` (N, 1 + len(others)), the objective is the largest weighted peak over the objective and
    the others (a min-max over candidates; the others are not held to the stroke limit unless identical to the
    guard).  ``fixed`` pins knots (NaN: free); ``start`` (N, K) is the first schedule (default: the largest
    constant-ideal force of the rows held to the limit).  Identical candidates of a row are simulated once."""
    n, k = objective.n, settings.knots
    cands = [_as_mrea(objective)] + [_as_mrea(o) for o in others] + [_as_mrea(guard)]
    if weights is not None:
        weights = np.asarray(weights, dtype=np.float64)
        if weights.shape != (n, len(cands) - 1):
            raise ValueError(f"weights must have shape ({n}, {len(cands) - 1}), got {weights.shape}")
    digests = [[scenario_digest(c.select([i])) for i in range(n)] for c in cands]
    stacked, member, role = [], {}, {}
    for i in range(n):
        seen = {}
        for ci, c in enumerate(cands):
            d = digests[ci][i]
            w = None if ci == len(cands) - 1 else (1.0 if weights is None and ci == 0 else
                                                   None if weights is None else float(weights[i, ci]))
            held = ci == 0 or ci == len(cands) - 1
            if d in seen:         # the same crash: one member, weighted by the larger weight, held if either is
                j = seen[d]
                ww, hh = role[i][j]
                role[i][j] = (w if ww is None else ww if w is None else max(w, ww), hh or held)
                continue
            seen[d] = len(member.setdefault(i, []))
            member[i].append(len(stacked))
            stacked.append((ci, i))
            role.setdefault(i, []).append((w, held))
    rows = concat_params([cands[ci].select([i]) for ci, i in stacked])
    limits = np.asarray(rows.stroke_limit_m, dtype=np.float64)
    plain = weights is None
    # the constant that keeps every held member off the end-stop: the largest of their constant-ideal forces
    ci_rows = _constant_ideal(rows, settings, dt)
    problems, combine_args, cis = [], {}, []
    for i in range(n):
        ms = member[i]
        ws = None if plain else [w for w, _ in role[i]]
        hs = [h for _, h in role[i]]
        combine_args[i] = (ws, hs)
        force = max(ci_rows[m]["force"] for m, h in zip(ms, hs) if h)
        sim = _simulate(dyn.build_model(rows.select(ms), dt), np.full((len(ms), k), force), settings.span_s,
                        settings.horizon_s)
        o = _combine(sim, 1, list(range(len(ms))), limits[ms], ws, hs)
        ci = {"force": force, "peak": float(o["peak"][0]), "stroke": float(o["stroke"][0]),
              "hit": bool(o["hit"][0]), "impact": float(o["impact"][0])}
        ci["feasible"] = (not ci["hit"]) and ci["stroke"] <= limits[ms[0]]
        problems.append(_Problem(i, cands[0].select([i]), settings, force, ci,
                                 None if start is None else start[i], fixed[i]))
        cis.append((force, ci))
    if start is None:       # a first plan: the oracle's other start shapes too (the pinned knots override them),
        #                     where the constant keeps the crash off the end-stop (as the oracle's)
        for name in settings.start_names[1:]:
            shaped = _shaped_starts(cands[0], settings, dt, name)
            problems += [_Problem(i, cands[0].select([i]), settings, cis[i][0], cis[i][1], shaped[i], fixed[i])
                         for i in range(n) if cis[i][1]["feasible"]]

    def model_for(active):
        idx = np.concatenate([np.repeat(member[p.index], k + 1) for p in active])
        free = np.concatenate([np.full(len(member[p.index]) * (k + 1), p.mode == "feasible") for p in active])
        q = rows.select(idx)
        return dyn.build_model(dataclasses.replace(q, stroke_limit_m=np.where(free, FREE_STROKE_LIMIT_M,
                                                                               q.stroke_limit_m)), dt)

    run_rounds(problems, model_for, settings, copies=lambda p: len(member[p.index]),
               combine=lambda p, block: _combine(block, k + 1, list(range(len(member[p.index]))),
                                                 limits[member[p.index]], *combine_args[p.index]))
    best = {}
    for p in problems:      # each row's best start (ties: the first)
        if p.index not in best or _rank(p, p.result()) < _rank(best[p.index], best[p.index].result()):
            best[p.index] = p
    return np.array([best[i].result()["forces_N"] for i in range(n)])


def _regret_weights(candidates: list, dt: float, settings: OracleSettings, fixed: np.ndarray, start=None) -> np.ndarray:
    """Weights (N, C) of the min-max-regret objective: for each of the ``candidates`` (C SimParams of N rows, the
    first the best match) the first's own bound over that candidate's (the peak of the candidate's own
    certainty-equivalent plan from the same pinned past, simulated with the end-stop), so the weighted peaks are
    ratios to each candidate's bound, in the best match's newtons.  Candidates identical to the best match weigh 1
    without a plan."""
    n, c = candidates[0].n, len(candidates)
    digests = [[scenario_digest(x.select([i])) for i in range(n)] for x in candidates]
    todo = [(j, i) for j in range(c) for i in range(n) if j == 0 or digests[j][i] != digests[0][i]]
    if all(j == 0 for j, _ in todo):
        return np.ones((n, c))
    rows = concat_params([candidates[j].select([i]) for j, i in todo])
    pick = np.array([i for _, i in todo])
    plans = solve_hedged(rows, rows, dt, settings, fixed[pick], None if start is None else start[pick])
    peaks = _simulate(dyn.build_model(_as_mrea(rows), dt), plans, settings.span_s, settings.horizon_s)["peak"]
    bound = np.full((n, c), np.nan)
    for (j, i), b in zip(todo, peaks):
        bound[i, j] = b
    bound = np.where(np.isnan(bound), bound[:, :1], bound)
    return bound[:, :1] / bound


def _knot_multiple(name, value, spacing, span):
    value = float(value)
    if not np.isfinite(value) or value <= 0 or value > span or abs(value / spacing - round(value / spacing)) > 1e-9:
        raise ValueError(f"{name} must be a positive multiple of the planner's knot spacing "
                         f"({spacing * 1e3:g} ms) within its span, got {value!r}")
    return value


class MPCCE(Policy):
    """The causal reference (see the module docstring).

    ``identify_s`` (a multiple of the oracle's knot spacing, 5 ms by default) is how long it holds ``hold_N``
    before it identifies and plans; ``replan_s`` the later decision times (multiples of the knot spacing, after
    ``identify_s``; ``()``: plan once) at which it re-identifies from the whole window and re-plans with the
    elapsed knots pinned, warm-started from its plan, with ``replan_rounds`` rounds of the optimiser and no
    restart.  ``hedge`` (one of :data:`HEDGES`) chooses the crash planned for and the guard kept off the
    end-stop; ``plausible_chi2``, ``dv_z``, ``lags_s`` and ``equipment_kg`` (the candidates) are the
    identification's (:func:`identify`); ``stroke_margin_m`` the planner's stroke margin.  ``settings``
    (default the oracle's) and ``setting_overrides`` are the planner's
    :class:`~crashseat_env.baselines.oracle.OracleSettings`.  After a run, ``identifications`` holds
    ``(decision time s, system indices, Identification)`` of every decision and ``plan_seconds``
    ``(wall-clock s, crashes planned, decision time s)`` of each planning batch.  A decision identical to one
    made before (the same identified crash and pinned past: an episode played again after an autoreset without
    noise) reuses that plan; the plan depends on these alone, so this changes no command.
    """

    name = "mpc-ce"
    absorber = "mrea"
    uses_scenario = False
    observe = "basic"

    def __init__(self, identify_s: float = 0.005, hold_N: float = MR_MAX_FORCE_N, replan_s=REPLAN_S, hedge: str = "guard",
                 plausible_chi2: float = 6.0, dv_z: float = 0.0, lags_s=LAG_CANDIDATES_S,
                 equipment_kg=EQUIPMENT_CANDIDATES_KG, replan_rounds: int = 10,
                 stroke_margin_m: float | None = 0.003, settings: OracleSettings | None = None,
                 dt_s: float = dyn.DEFAULT_DT, **setting_overrides):
        if stroke_margin_m is not None:
            setting_overrides["stroke_margin_m"] = float(stroke_margin_m)
        if settings is None:        # the constructor's start: constant-ideal alone (FIRST_PLAN_STARTS)
            setting_overrides.setdefault("starts", FIRST_PLAN_STARTS)
        self.settings = dataclasses.replace(settings or OracleSettings(), **setting_overrides)
        spacing = self.settings.span_s / (self.settings.knots - 1)
        span = self.settings.span_s
        self.identify_s = _knot_multiple("identify_s", identify_s, spacing, span)
        replan = tuple(_knot_multiple("replan_s", v, spacing, span) for v in replan_s)
        if any(b <= a for a, b in zip((self.identify_s,) + replan, replan)):
            raise ValueError(f"replan_s must rise strictly after identify_s ({self.identify_s:g} s), got {replan_s!r}")
        self.replan_s = replan
        hold_N = float(hold_N)
        if not np.isfinite(hold_N) or not 0.0 <= hold_N <= MR_MAX_FORCE_N:
            raise ValueError(f"hold_N must be in [0, {MR_MAX_FORCE_N:g}] N, got {hold_N!r}")
        if hedge not in HEDGES:
            raise ValueError(f"hedge must be one of {HEDGES}, got {hedge!r}")
        for name, v in (("plausible_chi2", plausible_chi2), ("dv_z", dv_z)):
            if not np.isfinite(v) or v < 0:
                raise ValueError(f"{name} must be a finite number >= 0, got {v!r}")
        lags = tuple(float(v) for v in lags_s)
        if not lags or not all(np.isfinite(v) and 0 <= v <= 0.1 for v in lags):
            raise ValueError(f"lags_s must be a non-empty sequence of time constants in [0, 0.1] s, got {lags_s!r}")
        if not isinstance(replan_rounds, (int, np.integer)) or isinstance(replan_rounds, bool) or replan_rounds < 1:
            raise ValueError(f"replan_rounds must be a positive integer, got {replan_rounds!r}")
        self.hold_N, self.hedge, self.plausible_chi2, self.dv_z = hold_N, hedge, float(plausible_chi2), float(dv_z)
        self.lags_s = lags
        eq = tuple(float(v) for v in equipment_kg)
        if not eq or not all(np.isfinite(v) and v >= 0 for v in eq):
            raise ValueError(f"equipment_kg must be a non-empty sequence of masses >= 0 kg, got {equipment_kg!r}")
        self.equipment_kg = eq
        self.replan_rounds = int(replan_rounds)
        self.replan_settings = dataclasses.replace(self.settings, max_rounds=self.replan_rounds, restarts=0)
        self.dt_s = float(dt_s)
        self.identifications: list = []
        self.plan_seconds: list[tuple[float, int, float]] = []
        self._memo: dict = {}       # the plan of every decision made so far, by the identified crash and the past
        self._n = None

    def reset(self, scenario=None) -> None:
        """Forget every system (the next :meth:`act` starts them afresh)."""
        self._n = None

    def played(self, force_N, alive=None) -> None:
        """The labelling hook of a DAgger teacher (agents/imitation.py): after an :meth:`act`, the commands
        ``force_N`` (N,) the flown policy (another one than this) actually played at that step, and ``alive``
        (N,) the systems still in their first episode.  The played commands replace this policy's own in the
        window it identifies from, and a system whose played commands left its plan (by more than 1 N) is
        planned from the pinned knots that best fit (least squares) what was played, so that the planner's past
        is the flown one, not its own plan's; a system no longer alive is not planned again until
        :meth:`reset` (its episodes after an autoreset are not labelled).  Without calls to it (this policy
        flying) nothing changes."""
        if self._n is None:
            raise ValueError(f"{self.name}.played needs an act first")
        force = np.asarray(force_N, dtype=np.float64).reshape(-1)
        if force.shape != (self._n,) or not np.isfinite(force).all():
            raise ValueError(f"{self.name}.played needs {self._n} finite forces, got shape {force.shape}")
        k = self._step - 1                          # the step the last act commanded
        last = self._cmds.shape[1]
        rows = np.nonzero((k >= 0) & (k < last))[0]
        own = self._cmds[rows, k[rows]]
        self._deviated[rows] |= np.abs(force[rows] - own) > 1.0
        self._cmds[rows, k[rows]] = np.clip(force[rows], 0.0, MR_MAX_FORCE_N)
        if alive is not None:
            alive = np.asarray(alive, dtype=bool).reshape(-1)
            if alive.shape != (self._n,):
                raise ValueError(f"{self.name}.played needs alive of shape ({self._n},), got {alive.shape}")
            self._retired |= ~alive

    def _fitted_knots(self, idx: np.ndarray, step: int, dt: float, pinned: np.ndarray) -> np.ndarray:
        """The pinned knot values (len(idx), pinned.sum()) whose piecewise-linear schedule best fits (least
        squares, within the device's range) the commands played by the systems ``idx`` over their first
        ``step`` steps."""
        t = np.arange(step) * dt
        basis = np.eye(self.settings.knots)[np.nonzero(pinned)[0]]           # (P, K): one pinned knot at 1
        design = np.stack([schedule_force(self.settings.span_s, np.tile(b, (t.size, 1)), t) for b in basis],
                          axis=1)                                             # (S, P): each knot's hat at t
        sol, *_ = np.linalg.lstsq(design, self._cmds[idx, :step].T, rcond=None)
        return np.clip(sol.T, 0.0, MR_MAX_FORCE_N)

    def _begin(self, idx: np.ndarray) -> None:
        self._step[idx] = 0
        self._hist[idx] = 0.0
        self._cmds[idx] = 0.0
        self._forces[idx] = self.hold_N
        self._planned[idx] = False
        self._deviated[idx] = False

    def act(self, obs, scenario=None):
        obs = np.asarray(obs, dtype=np.float64)
        if obs.ndim != 2 or obs.shape[1] < _NB:
            raise ValueError(f"{self.name} needs basic observations of shape (N, >= {_NB}), got {obs.shape}")
        n = obs.shape[0]
        dt = float(scenario.dt) if scenario is not None else self.dt_s
        decisions = [int(round(s / dt)) for s in (self.identify_s,) + self.replan_s]
        last = decisions[-1]
        clock = np.asarray(scenario.t_s, dtype=np.float64) if scenario is not None else decode(obs)["time_s"]
        if self._n != n or self._hist.shape[1] != last + 1:
            self._n = n
            self._step = np.zeros(n, dtype=np.intp)
            self._hist = np.zeros((n, last + 1, _NB))
            self._cmds = np.zeros((n, last))
            self._forces = np.zeros((n, self.settings.knots))
            self._planned = np.zeros(n, dtype=bool)
            self._deviated = np.zeros(n, dtype=bool)
            self._retired = np.zeros(n, dtype=bool)
            self._begin(np.arange(n))
        fresh = clock < 0.5 * dt                   # a new episode's first observation (t = 0)
        if fresh.any():
            self._begin(np.nonzero(fresh)[0])
        k = self._step
        rows = np.nonzero(k <= last)[0]
        self._hist[rows, k[rows]] = obs[rows, :_NB]
        for d in decisions:
            due = np.nonzero((k == d) & ~self._retired)[0]
            if due.size:
                self._plan(due, d, dt)
        cmd = np.clip(np.where(self._planned, schedule_force(self.settings.span_s, self._forces, k * dt),
                               self.hold_N), 0.0, MR_MAX_FORCE_N)
        rows = np.nonzero(k < last)[0]
        self._cmds[rows, k[rows]] = cmd[rows]
        self._step = k + 1
        return cmd

    def _plan(self, idx: np.ndarray, step: int, dt: float) -> None:
        """Identify the systems ``idx`` from their window of ``step`` steps and plan the rest of their crash in
        one batch, the knots up to now pinned to what was played."""
        t0 = time.perf_counter()
        now = step * dt
        first = step == int(round(self.identify_s / dt))
        ident, objective, guard, others = self._identify(idx, step, dt)
        pinned = knot_times(self.settings) <= now + 1e-12
        fixed = np.full((idx.size, self.settings.knots), np.nan)
        fixed[:, pinned] = self._forces[idx][:, pinned]
        off = np.nonzero(self._deviated[idx])[0]
        if off.size:                    # the flown policy left the plan: pin the knots that fit what it played
            fixed[off[:, None], np.nonzero(pinned)[0][None, :]] = self._fitted_knots(idx[off], step, dt, pinned)
        start = None if first else self._forces[idx]
        keys = []
        for j in range(idx.size):
            h = hashlib.sha256(scenario_digest(objective.select([j])).encode())
            h.update(scenario_digest(guard.select([j])).encode())
            for o in others:
                h.update(scenario_digest(o.select([j])).encode())
            h.update(np.ascontiguousarray(fixed[j]).tobytes())
            if start is not None:
                h.update(np.ascontiguousarray(start[j]).tobytes())
            keys.append((h.hexdigest(), dt, first))
        new = [j for j in range(idx.size) if keys[j] not in self._memo]
        todo = list({keys[j]: j for j in reversed(new)}.values())      # identical decisions planned once
        if todo:
            settings = self.settings if first else self.replan_settings
            sel = lambda rows: rows.select(todo)        # noqa: E731
            weights = None
            if others:
                weights = _regret_weights([sel(objective)] + [sel(o) for o in others], dt, settings, fixed[todo],
                                          None if start is None else start[todo])
            forces = solve_hedged(sel(objective), sel(guard), dt, settings, fixed[todo],
                                  None if start is None else start[todo], others=[sel(o) for o in others],
                                  weights=weights)
            for j, f in zip(todo, forces):
                self._memo[keys[j]] = np.array(f, dtype=np.float64)
            self.plan_seconds.append((time.perf_counter() - t0, len(todo), now))
        self._forces[idx] = np.array([self._memo[key] for key in keys])
        self._planned[idx] = True
        if ident is not None:
            self.identifications.append((now, idx.copy(), ident))

    def _identify(self, idx: np.ndarray, step: int, dt: float):
        """The identification of the systems ``idx`` from their window of ``step`` steps, and the crashes the
        plan is for (the objective's and the guard's model rows, and the regret hedges' other candidates: the
        lightest and heaviest plausible, by the hedge)."""
        ident = identify(self._hist[idx, :step + 1], self._cmds[idx, :step], dt, equipment=self.equipment_kg,
                         lags=self.lags_s, plausible_chi2=self.plausible_chi2, dv_z=self.dv_z)
        objective = {"heaviest": ident.guard_params, "median-guard": ident.median_params,
                     "light-guard": ident.light_params, "light": ident.light_params}.get(self.hedge, ident.params)
        guard = objective if self.hedge in ("none", "heaviest", "regret", "light") else ident.guard_params
        others = (ident.light_params, ident.guard_params) if self.hedge.startswith("regret") else ()
        return ident, objective, guard, others


#: The knobs ``python -m crashseat_env.baselines.tune_mpc_ce`` chose (on crashes drawn from the training ranges).
TUNED_FILE = Path(__file__).resolve().parent / "mpc_ce_tuned.json"


def tuned_params(path=TUNED_FILE) -> dict:
    """The knobs of ``path`` (default the shipped :data:`TUNED_FILE`; none where it is absent)."""
    path = Path(path)
    if not path.is_file():
        return {}
    try:
        return dict(json.loads(path.read_text())["params"])
    except (ValueError, KeyError, TypeError) as exc:
        raise ValueError(f"tuned mpc-ce file {str(path)!r} is malformed: {exc}") from None


def tuned(path=TUNED_FILE, **overrides) -> MPCCE:
    """``mpc-ce`` with the knobs of ``path`` (:func:`tuned_params`; the constructor's defaults for the others),
    then ``overrides``."""
    return MPCCE(**{**tuned_params(path), **overrides})


class Unhedged(MPCCE):
    """``mpc-ce`` with its tuned knobs but no hedge (certainty equivalence at every decision), for the comparison
    ``crashseat evaluate --policy crashseat_env.baselines.mpc_ce:Unhedged``: what the hedge gains."""

    name = "mpc-ce-unhedged"

    def __init__(self, **overrides):
        super().__init__(**{**tuned_params(), **overrides, "hedge": "none"})


def timing(scenarios=None, env_kwargs=None) -> dict:
    """Wall-clock of the plans of ``scenarios`` (default: every fourth crash of the ``default`` suite, 6) played at
    once through :func:`crashseat_env.evaluation.evaluate.run_policy` under ``env_kwargs``: the first plan and the mean
    re-plan, each per crash of its batch, the decisions per crash and the planning time per crash in all (the
    episodes of systems that ended early and started again are left out)."""
    from crashseat_env.evaluation.evaluate import run_policy
    from crashseat_env.evaluation.suites import suite

    scenarios = list(scenarios or suite("default")[::4])
    pol = tuned()
    t0 = time.perf_counter()
    run_policy(pol, scenarios, env_kwargs=env_kwargs)
    wall = time.perf_counter() - t0
    n = len(scenarios)
    full = [(s, m, t) for s, m, t in pol.plan_seconds if m == n]   # the batches of the first episodes
    first = [s / m for s, m, t in full if abs(t - pol.identify_s) < 1e-9]
    replans = [s / m for s, m, t in full if abs(t - pol.identify_s) >= 1e-9]
    return {"crashes": n, "first_plan_s_per_crash": float(np.mean(first)) if first else float("nan"),
            "replan_s_per_crash": float(np.mean(replans)) if replans else float("nan"),
            "decisions_per_crash": 1 + len(pol.replan_s),
            "plan_s_per_crash": float(sum(s for s, _, _ in full) / n), "episode_wall_s": wall}


def measure(suite_name: str = "default", condition_name: str = "nominal", **knobs) -> dict:
    """``mpc-ce`` (its tuned knobs, then ``knobs``) and the oracle on the suite ``suite_name`` under the condition
    ``condition_name`` (:mod:`crashseat_env.evaluation.suites`), through
    :func:`crashseat_env.evaluation.evaluate.run_policy` as
    ``crashseat evaluate`` plays them, without refusing a peak below the bound: per crash the peak over the
    oracle's, both end-stop outcomes and the identification at each decision, and the summary."""
    from crashseat_env.baselines.oracle import Oracle
    from crashseat_env.evaluation.evaluate import run_policy
    from crashseat_env.evaluation.suites import condition, suite

    grid = suite(suite_name)
    env_kwargs = condition(condition_name) or None
    pol = tuned(**knobs)
    t0 = time.perf_counter()
    ce = run_policy(pol, grid, env_kwargs=env_kwargs)["records"]
    wall = time.perf_counter() - t0
    orc = run_policy(Oracle(progress=False), grid, env_kwargs=env_kwargs)["records"]
    ratio = np.array([c["peak_lumbar_N"] / o["peak_lumbar_N"] for c, o in zip(ce, orc)])
    decided = {}
    for now, idx, ident in pol.identifications:
        for j, i in enumerate(idx):
            decided.setdefault((round(now, 6), int(i)), (float(ident.equipment_kg[j]),
                                                         float(ident.guard_equipment_kg[j]), float(ident.lag_s[j])))
    crashes = []
    for i, (sc, c, o) in enumerate(zip(grid, ce, orc)):
        crashes.append({**{k: sc[k] for k in ("occupant", "pulse", "equipment_kg")}, "peak_over_oracle": float(ratio[i]),
                        "end_stop_hit": bool(c["end_stop_hit"]), "oracle_end_stop_hit": bool(o["end_stop_hit"]),
                        "stroke_max_m": float(c["stroke_max_m"]),
                        "decisions": [(t, *decided[(t, i)]) for t in sorted({k[0] for k in decided}) if (t, i) in decided]})
    return {"suite": suite_name, "condition": condition_name, "knobs": knobs, "crashes": crashes,
            "mean_peak_over_oracle": float(ratio.mean()), "worst_peak_over_oracle": float(ratio.max()),
            "end_stop_hits": int(sum(c["end_stop_hit"] for c in crashes)),
            "oracle_end_stop_hits": int(sum(c["oracle_end_stop_hit"] for c in crashes)),
            "plan_s": float(sum(x for x, _, _ in pol.plan_seconds)), "plan_batches": list(pol.plan_seconds),
            "wall_s": wall}


def format_measure(m: dict) -> str:
    lines = []
    for c in m["crashes"]:
        occ = c["occupant"] if isinstance(c["occupant"], str) else f"{c['occupant']:g} kg"
        steps = " ".join(f"{1e3 * t:g}ms:{e:g}/{g:g}kg/{1e3 * lag:g}ms" for t, e, g, lag in c["decisions"])
        lines.append(f"{occ:>7} {c['pulse']:>11} {c['equipment_kg']:>4g} kg: peak/oracle {c['peak_over_oracle']:.3f}, "
                     f"hit {int(c['end_stop_hit'])} (oracle {int(c['oracle_end_stop_hit'])}), stroke "
                     f"{1e3 * c['stroke_max_m']:.1f} mm | best/guard equipment, lag: {steps}")
    lines.append(f"mpc-ce {m['knobs'] or ''} on {m['suite']}, {m['condition']}: mean peak/oracle "
                 f"{m['mean_peak_over_oracle']:.3f}, worst {m['worst_peak_over_oracle']:.3f}, end-stop hits "
                 f"{m['end_stop_hits']} (oracle {m['oracle_end_stop_hits']}); planning {m['plan_s']:.0f} s")
    full = [(x, k, t) for x, k, t in m["plan_batches"] if k == len(m["crashes"])]
    lines.append("planning batches of every crash (decision ms: s per crash): "
                 + ", ".join(f"{1e3 * t:g}: {x / k:.2f}" for x, k, t in full)
                 + f"; {len(m['plan_batches']) - len(full)} smaller batches (episodes after an autoreset)")
    return "\n".join(lines)


#: The decision times (s) of :class:`Labeller`: mpc-ce's, then every 15 ms from 60 to 120 ms, re-planned from
#: the crash identified at 45 ms.
LABEL_REPLAN_S = REPLAN_S + (0.06, 0.075, 0.09, 0.105, 0.12)


class Labeller(MPCCE):
    """``mpc-ce`` with its tuned knobs as a DAgger teacher (``imitation_teacher =
    "crashseat_env.baselines.mpc_ce:Labeller"``).  It keeps ``stroke_margin_m`` (default 9 mm against mpc-ce's
    tuned 6 mm; the planner allows under 10 mm) off the end-stop, room for a clone's error, and re-plans also at
    the decisions of :data:`LABEL_REPLAN_S` past ``identify_until_s`` (45 ms) from the crash identified then (not
    identified again), the knots up to now fitted to what was played (:meth:`MPCCE.played`): so a clone that
    drifts late in the stroke gets labels that answer its drift instead of mpc-ce's 45 ms plan played open loop.

    On the 48 validation crashes of agents/configs/dagger-mpc-ce.toml (the training ranges), flying itself with
    mpc-ce's decision times, it scored 1.006 mean / 1.013 worst peak over the oracle with 2 end-stop hits (the
    oracle's 2), against mpc-ce's 1.002 / 1.009 and 2 hits.  Identifying again at the late decisions (mpc-ce's
    re-identification) made it hit the end-stop in 37 of those 48 crashes (1.16 mean, 1.66 worst) with decisions
    every 15 ms from 60 to 120 ms, and in 5 (worst 1.70) with one more at 60 ms: the late windows' identification
    is what fails there."""

    name = "mpc-ce-labeller"

    def __init__(self, identify_until_s: float = 0.045, **overrides):
        super().__init__(**{**tuned_params(), "stroke_margin_m": 0.009, "replan_s": LABEL_REPLAN_S, **overrides})
        self.identify_until_s = float(identify_until_s)
        self._rows: dict = {}

    def _identify(self, idx, step, dt):
        if step * dt <= self.identify_until_s + 1e-12 or not all(int(i) in self._rows for i in idx):
            ident, objective, guard, others = super()._identify(idx, step, dt)
            for j, i in enumerate(idx):
                self._rows[int(i)] = (objective.select([j]), guard.select([j])) + tuple(o.select([j]) for o in others)
            return ident, objective, guard, others
        rows = [self._rows[int(i)] for i in idx]
        stacked = [concat_params([r[m] for r in rows]) for m in range(len(rows[0]))]
        return None, stacked[0], stacked[1], tuple(stacked[2:])


def main(argv=None) -> int:
    import argparse

    ap = argparse.ArgumentParser(prog="python -m crashseat_env.baselines.mpc_ce",
                                 description="Measure mpc-ce against the oracle on a suite, or time its plans.")
    ap.add_argument("--timing", action="store_true", help="time the plans on every fourth crash of the default suite")
    ap.add_argument("--measure", metavar="SUITE", help="measure on this suite (default or held-out) against the oracle, "
                    "without refusing a peak below the bound (crashseat evaluate refuses one)")
    ap.add_argument("--condition", default="nominal", help="nominal or robust (default nominal)")
    ap.add_argument("--hedge", choices=HEDGES, help="override the tuned hedge (one of %(choices)s)")
    ap.add_argument("--starts", help=f"the first plan's oracle start shapes, comma-separated (default "
                    f"{FIRST_PLAN_STARTS!r}; all: {','.join(START_SHAPES)!r})")
    args = ap.parse_args(argv)
    from crashseat_env.evaluation.suites import condition

    if args.measure:
        knobs = {"hedge": args.hedge} if args.hedge else {}
        if args.starts:
            knobs["starts"] = args.starts
        try:
            print(format_measure(measure(args.measure, args.condition, **knobs)))
        except ValueError as exc:
            print(f"mpc_ce: error: {exc}", file=sys.stderr)
            return 2
        return 0
    if not args.timing:
        ap.print_help()
        return 0
    r = timing(env_kwargs=condition(args.condition) or None)
    print(format_timing(r))
    return 0


def format_timing(r: dict) -> str:
    return (f"{r['crashes']} crashes in one batch: first plan {r['first_plan_s_per_crash']:.2f} s per crash, "
            f"re-plan {r['replan_s_per_crash']:.2f} s per crash, {r['decisions_per_crash']} decisions, "
            f"{r['plan_s_per_crash']:.1f} s of planning per crash (episodes with plans {r['episode_wall_s']:.0f} s); "
            f"the control step is 1 ms: not real-time")


if __name__ == "__main__":
    raise SystemExit(main())
