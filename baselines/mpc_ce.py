"""``mpc-ce``: the certainty-equivalent causal reference -- identify the crash from the seat's own sensors, then plan
the rest of it with the oracle's optimiser.

This module owns the identification of a crash from the first milliseconds of the basic observation
(:func:`identify`) and the :class:`MPCCE` policy that plays the plan made for the identified crash.

**What it knows.**  Only the past: the basic observation (stroke, stroke rate, seat acceleration, floor
acceleration, damper force, the seat-pan weight measured before impact and the sink rate latched at impact) and
the clock.  It does not declare ``uses_scenario``, so the scenario's parameters are withheld from it
(:mod:`crashseat_env.policy`); the oracle knows the future, ``mpc-ce`` knows only the past, and the gap between
them is what that information costs.

**Hold.**  For the first ``identify_s`` (5 ms, one knot spacing of the oracle's schedule) it commands ``hold_N``
(0 N: the MR damper off, so the early response is that of the masses alone).

**Identification** at ``identify_s``, within a stated family:

* *Pulse:* a symmetric triangle that starts at impact (the family of every shipped and every training pulse).
  Its velocity change is the latched sink rate (``-impact_floor_velocity``, averaged over the window, as is the
  seat-pan weight: both are constants the seat reports at every step); its rising slope ``r`` (m/s^3) is the
  least-squares fit through the origin of the sensed floor acceleration against time over the hold; the peak
  follows from ``dv = a_peak**2 / r`` (the triangle's area ``a_peak * T / 2`` with ``T / 2 = a_peak / r``).
* *Occupant:* for each equipment candidate, the occupant mass whose seat-pan weight at 1 g plus that equipment is
  the measured weight (:func:`occupant_mass_kg`: ``mpc``'s :func:`~crashseat_env.baselines.mpc.occupant_from_weight`
  solved exactly by bisection; its 0.01 kg table error let a plan that uses the stroke to the last 10 um graze
  the end-stop).
* *Equipment:* the candidate of :data:`EQUIPMENT_CANDIDATES_KG` (0, 2.5, ..., 20 kg: the training range in steps
  of 2.5 kg) whose simulated hold (the project's own simulator, nominal 20 kg seat, default leg, lag-free MREA, the
  identified pulse, the commands actually played) best matches the sensed stroke, stroke rate, seat acceleration
  and damper force (sum of squared differences in the observation's scaled units).

**Planning.**  :func:`crashseat_env.baselines.oracle.solve_batch` on the identified crash, with the same objective
and settings as the oracle, and the knots at or before ``identify_s`` pinned to the command already played
(``fixed``), so the plan is consistent with the elapsed commands; every system whose hold ends at the same
decision is planned in one batch.  The plan is then played open loop (no re-planning in this version: the issue's
study found that re-planning every 5 ms changed nothing inside the triangle family).

**Nominal only.**  Its internal model is lag-free and its plan is made once, from a 5 ms window, and played open
loop: under sensor noise and MR lag (the robust condition) nothing corrects a wrong identification or the lag
(docs/MODEL.md gives the figure).  Re-planning and hedging over the equipment are the next steps (issue 30).

**Cost.**  A plan is a full oracle solve (seconds to tens of seconds per crash on one core; ``plan_seconds``
holds each batch's wall-clock), so this is a yardstick, not a real-time controller.
"""
from __future__ import annotations

import dataclasses
import time

import numpy as np

from crashseat_env import dynamics as dyn
from crashseat_env.params import (DEFAULT_SEAT_MASS_KG, MR_MAX_FORCE_N, OCCUPANT_MASS_RANGE_KG, make_params,
                                  segment_masses)
from crashseat_env.pulses import G, triangle
from crashseat_env.task import BASIC_OBS

from .base import Policy, decode
from .oracle import OracleSettings, knot_times, scenario_digest, schedule_force, solve_batch

#: The equipment masses the identification chooses from (kg): the training range (0-20 kg) in 2.5 kg steps.
EQUIPMENT_CANDIDATES_KG = tuple(np.arange(0.0, 20.0 + 1e-9, 2.5))
#: The observation columns the equipment match compares (stroke, stroke rate, seat acceleration, damper force).
MATCH_COLUMNS = (0, 1, 3, 6)
_SCALE = np.array([s for _, s in BASIC_OBS])
_NB = len(BASIC_OBS)


@dataclasses.dataclass(frozen=True)
class Identification:
    """The crash :func:`identify` found, per system (arrays (N,)), and the model rows built for it."""

    peak_g: np.ndarray
    dv_mps: np.ndarray
    equipment_kg: np.ndarray
    occupant_kg: np.ndarray
    match_cost: np.ndarray      # (N, candidates): the equipment match's squared error, scaled units
    params: object              # SimParams of the identified crashes (MREA)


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


def _candidate_params(weight_N, peak_g, dv_mps, equipment):
    """SimParams rows, one per (system, equipment candidate) pair, systems outer."""
    n, c = weight_N.size, len(equipment)
    occ, pulses, eq = [], [], []
    for i in range(n):
        pulse = triangle(peak_g=float(peak_g[i]), dv_mps=float(dv_mps[i]), name="mpc-ce-identified")
        for e in equipment:
            occ.append(occupant_mass_kg(weight_N[i], e))
            pulses.append(pulse)
            eq.append(float(e))
    return make_params(occupant=occ, pulse=pulses, equipment_kg=eq, absorber="mrea",
                       seat_mass_kg=DEFAULT_SEAT_MASS_KG), n, c


def identify(obs_history: np.ndarray, commands_N: np.ndarray, dt: float,
             equipment=EQUIPMENT_CANDIDATES_KG) -> Identification:
    """The crash of each system from its basic observations ``obs_history`` (N, S + 1, >= 10: the observations at
    t = 0, dt, ..., S dt, in the observation's scaled units) and the commands ``commands_N`` (N, S) it played over
    the S steps between them (see the module docstring for the family and the estimators)."""
    obs = np.asarray(obs_history, dtype=np.float64)[:, :, :_NB]
    cmds = np.asarray(commands_N, dtype=np.float64)
    n, s1, _ = obs.shape
    steps = s1 - 1
    if steps < 1 or cmds.shape != (n, steps):
        raise ValueError(f"identify needs observations (N, S + 1, 10) and commands (N, S) with S >= 1, got "
                         f"{obs.shape} and {cmds.shape}")
    t = np.arange(1, s1) * dt
    acc = obs[:, 1:, 5] * _SCALE[5]
    slope = np.maximum((acc * t).sum(axis=1) / (t * t).sum(), 1.0)        # m/s^3, through the origin
    # the latched sink rate and the seat-pan weight are constants the seat reports at every step: their mean over
    # the window (under sensor noise, its noise falls as 1 / sqrt(S + 1))
    dv = np.maximum(-obs[:, :, 9].mean(axis=1) * _SCALE[9], 0.1)           # m/s
    peak_g = np.sqrt(slope * dv) / G
    weight = obs[:, :, 8].mean(axis=1) * _SCALE[8]
    rows, _, c = _candidate_params(weight, peak_g, dv, equipment)
    model = dyn.build_model(rows, dt)
    state = dyn.initial_state(model)
    err = np.zeros(n * c)
    sensed = obs[:, 1:, list(MATCH_COLUMNS)]                              # (N, S, 4)
    for j in range(steps):
        state, out = dyn.step(model, state, np.repeat(cmds[:, j], c))
        sim = np.stack([out.stroke_m, out.stroke_rate_mps, out.seat_acc_mps2, out.ea_force_N], axis=1)
        sim = sim / _SCALE[list(MATCH_COLUMNS)]
        err += ((sim - np.repeat(sensed[:, j], c, axis=0)) ** 2).sum(axis=1)
    err = err.reshape(n, c)
    best = np.argmin(err, axis=1)
    pick = np.arange(n) * c + best
    params = rows.select(pick)
    return Identification(peak_g=peak_g, dv_mps=dv, equipment_kg=np.asarray(equipment, dtype=np.float64)[best],
                          occupant_kg=np.asarray(params.occupant_mass_kg, dtype=np.float64).copy(), match_cost=err,
                          params=params)


class MPCCE(Policy):
    """The certainty-equivalent causal reference (see the module docstring).

    ``identify_s`` (a multiple of the oracle's knot spacing, 5 ms by default) is how long it holds ``hold_N``
    before it identifies and plans; ``settings`` (default the oracle's) and ``setting_overrides`` are the
    planner's :class:`~crashseat_env.baselines.oracle.OracleSettings`.  After each plan, ``identifications``
    holds the :class:`Identification` of every system and ``plan_seconds`` the wall-clock of each planning batch
    (with the number of crashes planned in it).  A crash identified as one planned before (the same identified
    scenario: an episode played again after an autoreset) reuses that plan; the plan depends on the identified
    crash alone, so this changes no command.
    """

    name = "mpc-ce"
    absorber = "mrea"
    uses_scenario = False
    observe = "basic"

    def __init__(self, identify_s: float = 0.005, hold_N: float = 0.0, settings: OracleSettings | None = None,
                 dt_s: float = dyn.DEFAULT_DT, **setting_overrides):
        self.settings = dataclasses.replace(settings or OracleSettings(), **setting_overrides)
        spacing = self.settings.span_s / (self.settings.knots - 1)
        identify_s = float(identify_s)
        if not np.isfinite(identify_s) or identify_s <= 0 or identify_s > self.settings.span_s \
                or abs(identify_s / spacing - round(identify_s / spacing)) > 1e-9:
            raise ValueError(f"identify_s must be a positive multiple of the planner's knot spacing "
                             f"({spacing * 1e3:g} ms) within its span, got {identify_s!r}")
        hold_N = float(hold_N)
        if not np.isfinite(hold_N) or not 0.0 <= hold_N <= MR_MAX_FORCE_N:
            raise ValueError(f"hold_N must be in [0, {MR_MAX_FORCE_N:g}] N, got {hold_N!r}")
        self.identify_s = identify_s
        self.hold_N = hold_N
        self.dt_s = float(dt_s)
        self.identifications: list[Identification] = []
        self.plan_seconds: list[tuple[float, int]] = []
        self._memo: dict = {}       # the plan of every crash identified so far, by the identified crash
        self._n = None

    def reset(self, scenario=None) -> None:
        """Forget every system (the next :meth:`act` starts them afresh)."""
        self._n = None

    def _begin(self, idx: np.ndarray) -> None:
        self._step[idx] = 0
        self._hist[idx] = 0.0
        self._forces[idx] = self.hold_N
        self._planned[idx] = False

    def act(self, obs, scenario=None):
        obs = np.asarray(obs, dtype=np.float64)
        if obs.ndim != 2 or obs.shape[1] < _NB:
            raise ValueError(f"{self.name} needs basic observations of shape (N, >= {_NB}), got {obs.shape}")
        n = obs.shape[0]
        dt = float(scenario.dt) if scenario is not None else self.dt_s
        hold_steps = int(round(self.identify_s / dt))
        clock = np.asarray(scenario.t_s, dtype=np.float64) if scenario is not None else decode(obs)["time_s"]
        if self._n != n or self._hist.shape[1] != hold_steps + 1:
            self._n = n
            self._step = np.zeros(n, dtype=np.intp)
            self._hist = np.zeros((n, hold_steps + 1, _NB))
            self._forces = np.zeros((n, self.settings.knots))
            self._planned = np.zeros(n, dtype=bool)
            self._begin(np.arange(n))
        fresh = clock < 0.5 * dt                   # a new episode's first observation (t = 0)
        if fresh.any():
            self._begin(np.nonzero(fresh)[0])
        k = self._step
        early = k <= hold_steps
        rows = np.nonzero(early)[0]
        self._hist[rows, k[rows]] = obs[rows, :_NB]
        due = np.nonzero((k == hold_steps) & ~self._planned)[0]
        if due.size:
            self._plan(due, hold_steps, dt)
        t = k * dt
        cmd = np.where(self._planned, schedule_force(self.settings.span_s, self._forces, t), self.hold_N)
        self._step = k + 1
        return np.clip(cmd, 0.0, MR_MAX_FORCE_N)

    def _plan(self, idx: np.ndarray, hold_steps: int, dt: float) -> None:
        """Identify the systems ``idx`` from their hold and plan the rest of their crash in one batch."""
        t0 = time.perf_counter()
        ident = identify(self._hist[idx], np.full((idx.size, hold_steps), self.hold_N), dt)
        keys = [(scenario_digest(ident.params.select([j])), dt) for j in range(idx.size)]
        new = [j for j in range(idx.size) if keys[j] not in self._memo]
        first = list({keys[j]: j for j in reversed(new)}.values())      # identical crashes planned once
        if first:
            fixed = np.full((len(first), self.settings.knots), np.nan)
            fixed[:, knot_times(self.settings) <= self.identify_s + 1e-12] = self.hold_N
            results = solve_batch(ident.params.select(first), dt=dt, settings=self.settings, fixed=fixed)
            for j, r in zip(first, results):
                self._memo[keys[j]] = np.array(r["schedule"]["forces_N"], dtype=np.float64)
            self.plan_seconds.append((time.perf_counter() - t0, len(first)))
        self._forces[idx] = np.array([self._memo[key] for key in keys])
        self._planned[idx] = True
        self.identifications.append(ident)


def timing(scenarios=None, single=None) -> dict:
    """Wall-clock of the plans: ``scenarios`` (default: the ``default`` suite) played at once through
    :func:`crashseat_env.evaluate.run_policy` (one planning batch), and the ``single`` crash (default: its first
    scenario) played alone."""
    from crashseat_env.evaluate import run_policy
    from crashseat_env.suites import suite

    scenarios = list(scenarios or suite("default"))
    single = single or scenarios[0]
    out = {}
    for label, scen in (("batch", scenarios), ("single", [single])):
        pol = MPCCE()
        t0 = time.perf_counter()
        run_policy(pol, scen)
        wall = time.perf_counter() - t0
        plan_s, planned = pol.plan_seconds[0]
        out[label] = {"crashes": len(scen), "plan_s": plan_s, "plan_s_per_crash": plan_s / planned,
                      "episode_wall_s": wall}
    return out


def main(argv=None) -> int:
    import argparse

    ap = argparse.ArgumentParser(prog="python -m crashseat_env.baselines.mpc_ce",
                                 description="Time mpc-ce's plans on the default suite (one batch) and one "
                                             "crash alone.")
    ap.add_argument("--timing", action="store_true", help="measure and print the plans' wall-clock")
    args = ap.parse_args(argv)
    if not args.timing:
        ap.print_help()
        return 0
    for label, r in timing().items():
        print(f"{label}: {r['crashes']} crash{'es' if r['crashes'] != 1 else ''}: plan {r['plan_s']:.1f} s "
              f"({r['plan_s_per_crash']:.2f} s per crash), episode with plan {r['episode_wall_s']:.1f} s")
    return 0


if __name__ == "__main__":
    raise SystemExit(main())
