"""``mpc``: a receding-horizon (model-predictive) controller on the project's own model, and its diagnostic twin.

**Causal.**  ``mpc`` reads only the basic observation (seat stroke, stroke rate, seat acceleration, delivered
damper force, floor velocity and acceleration, the seat-pan weight measured before impact and the sink rate
latched at impact), never the scenario (``uses_scenario = False``).  At each system's first decision it builds
its internal model with the project's own :func:`~crashseat_env.physics.params.make_params` and
:func:`~crashseat_env.physics.dynamics.build_model` (no second simulator): the occupant is the one whose seat-pan weight
at 1 g equals the measured one, given an assumed equipment mass on the thorax (``equipment_kg``, default 0 kg:
whatever the pan carries is taken as occupant; the equipment is not separable from the occupant by that sensor),
on the nominal 20 kg seat, with the default leg and an ideal (lag-free) MREA.  These are its documented model
assumptions; the true occupant, equipment split, MR lag and sensor noise are model errors it must live with.

**Observer** (a steady-state Kalman filter on the linear part).  The internal state (the 16 states of the
simulator: six relative positions and velocities and the two DRI oscillators, plus the leg's force) is
propagated one control step by :func:`~crashseat_env.physics.dynamics.step` of the internal model, driven by the floor
acceleration the seat senses (the two samples at the step's ends, so the floor input is exact to the sensor) and
by the command the controller gave.  It is then corrected from three measurements, ``y = C x``: the stroke, the
stroke rate, and the buttocks force the seat-pan acceleration implies
(``f_butt = F_damper - W_abs - m_seat a_seat``, the seat's own equation of motion, with the measured damper force
and acceleration).  The gain ``L`` is the steady-state Kalman gain of the free (slipping) discrete propagator of
the internal model (``scipy.linalg.solve_discrete_are``), with process noise on the body velocities
(:data:`PROCESS_STD_MPS` per step) and measurement noise at the sensor levels of the robust condition
(:data:`MEASUREMENT_STD`); one gain per system, computed when its internal model is built.

**Pulse forecast** from the sensed floor motion.  The pulse is assumed to be a symmetric triangle that starts at
impact.  While it rises, its slope ``r`` is the least-squares fit through the origin of the sensed floor
acceleration against time, with a prior (a triangle of ``prior_duration_s`` with the latched sink rate) worth
``prior_weight_s`` seconds of data; the forecast keeps rising at ``r`` and then falls at ``r`` so that its area
is exactly the floor velocity still to be lost (the sensed floor velocity).  Once that area can be lost by
falling from the present level, or the sensed acceleration has fallen below 80 % of its peak, the forecast is a
linear fall from the present level whose area is the velocity still to be lost (``forecast="triangle"``).
``forecast="hold"`` holds the present deceleration until the floor stops (a floor that stops sooner: more
stroke needed, a conservative forecast).  Other pulse shapes are forecast as if triangular.

**Optimisation** (vectorised shooting).  Every ``replan_every`` control steps, each system plans over
``horizon_s`` on a second internal model with step ``plan_dt_s`` (the same ``build_model``/``step``, every
system times every candidate one system of one batch, no loop over systems).  The candidates are ramps from the
present command to one of ``levels`` targets equally spaced over 0-15 kN, each reached over one of the ``ramps_s``
times (0: at once), and to nine targets refined around the system's previous best one (from an eighth to half
of the levels' spacing either side), so ``(levels + 9) x len(ramps_s)`` profiles per system.  A candidate's cost is the
predicted peak lumbar load (the larger of the one already estimated and the predicted future one), in units of the
estimated
static lumbar load, plus ``penalty`` per full stroke (381 mm) by which the predicted stroke (at the end of the
horizon plus the stopping distance at the candidate's final force) exceeds the stroke less ``margin_m``, plus a
tie-break of 0.001 per full stroke used.  The first step of the best profile is commanded and held until the
next plan (between plans the profile's later values are followed).  Commands are always within 0-15 kN.

**Cost per decision.**  A plan is ``horizon_s / plan_dt_s`` calls of the simulator's step on ``(levels + 9) x
len(ramps_s)`` systems per system; :func:`timing` measures the wall-clock of :meth:`MPC.act` per decision per
system (``python -m crashseat_env.baselines.tune_mpc --timing``).  In this NumPy implementation a decision with a
plan costs milliseconds for one system (the step's fixed Python overhead dominates), so it does **not** run in
real time at the 1 kHz control rate on one core; see docs/MODEL.md section 12 for the measured figures and what a
compiled implementation would need.

``mpc-true-state`` is a **diagnostic**, not a causal yardstick: the same controller, but it reads the body's
true internal state from the ``full`` observation (``observe = "full"``) in place of the observer's estimate
(the seat-pan weight, pulse forecast and internal model stay as in ``mpc``), so that the gap between the two
is what the observer costs.  Measured: without equipment the two agree to within 0.5 %; with 20 kg of equipment
the true state, which the internal model's wrong mass distribution does not fit, does worse than the observer's
estimate, which fits that model (docs/MODEL.md section 12): the mass model, not the observer, limits ``mpc``.

The tuned values live in ``mpc_tuned.json`` (``python -m crashseat_env.baselines.tune_mpc``).
"""
from __future__ import annotations

import dataclasses
import json
import time
from pathlib import Path

import numpy as np
from scipy.linalg import solve_discrete_are

from crashseat_env.physics import dynamics as dyn
from crashseat_env.physics.rows import update_systems
from crashseat_env.physics import leg as leg_mod
from crashseat_env.physics.params import (DEFAULT_SEAT_MASS_KG, MR_MAX_FORCE_N, OCCUPANT_MASS_RANGE_KG,
                                              STROKE_LIMIT_M, make_params, segment_masses)
from crashseat_env.physics.pulses import G, Pulse
from crashseat_env.tasks.task import BASIC_OBS, FULL_EXTRA_OBS

from .base import Policy, decode

TUNED_FILE = Path(__file__).with_name("mpc_tuned.json")
NAMES = ("mpc", "mpc-true-state")
FORECASTS = ("triangle", "hold")
#: Parameters, defaults and admissible ranges (numbers), checked by :class:`MPC`.
PARAMETERS = {
    "horizon_s": (0.12, (0.005, 0.25)),
    "plan_dt_s": (0.005, (1e-3, 0.01)),
    "replan_every": (1, (1, 50)),
    "levels": (7, (2, 61)),
    "margin_m": (0.005, (0.0, 0.15)),
    "penalty": (100.0, (0.0, 1e6)),
    "prior_duration_s": (0.06, (0.01, 0.5)),
    "prior_weight_s": (0.003, (0.0, 1.0)),
    "equipment_kg": (0.0, (0.0, 100.0)),
}
INTEGER_PARAMETERS = ("replan_every", "levels")
DEFAULT_RAMPS_S = (0.0, 0.01, 0.03)
DEFAULT_SLOPES_NPS = (0.0, 40e3, 80e3)
#: Observer noise model: process noise on each body velocity per control step (m/s), measurement noise of
#: stroke (m), stroke rate (m/s) and the buttocks force (N): the robust condition's sensor noise (1 % of each
#: observation's scale), the force from the acceleration's and the damper force's noise together.
PROCESS_STD_MPS = 0.02
MEASUREMENT_STD = (0.01 * BASIC_OBS[0][1], 0.01 * BASIC_OBS[1][1], 300.0)
#: The targets refined around each system's previous best one, in units of the spacing of the ``levels``.
LOCAL_STEPS = np.array([-0.5, -0.25, -0.125, -0.0625, 0.0, 0.0625, 0.125, 0.25, 0.5])
_FALL_FRACTION = 0.8
_TIEBREAK = 1e-3
_FULL_SCALE = np.array([s for _, s in FULL_EXTRA_OBS])
_NB = len(BASIC_OBS)


def occupant_from_weight(seat_pan_weight_N, equipment_kg: float = 0.0) -> np.ndarray:
    """The occupant mass (kg) whose seat-pan weight at 1 g (head to pelvis and thighs, plus the equipment on the
    thorax) is the measured one, clipped to the model's occupant range."""
    lo, hi = OCCUPANT_MASS_RANGE_KG
    masses = np.linspace(lo, hi, 181)
    carried = np.array([m - segment_masses(m)[2][5] for m in masses])   # all but calf + foot
    w = np.asarray(seat_pan_weight_N, dtype=np.float64) / G - equipment_kg
    return np.interp(w, carried, masses)


def _check(params: dict) -> dict:
    valid = list(PARAMETERS) + ["ramps_s", "slopes_Nps", "forecast"]
    unknown = sorted(set(params) - set(valid))
    if unknown:
        raise ValueError(f"unknown MPC parameter(s) {unknown}; valid: {', '.join(valid)}")
    out = {}
    for key, (default, (lo, hi)) in PARAMETERS.items():
        v = params.get(key, default)
        if isinstance(v, bool) or not isinstance(v, (int, float, np.integer, np.floating)) or not np.isfinite(v):
            raise ValueError(f"MPC parameter {key} must be a finite number, got {v!r}")
        if key in INTEGER_PARAMETERS:
            if float(v) != int(v):
                raise ValueError(f"MPC parameter {key} must be an integer, got {v!r}")
            v = int(v)
        else:
            v = float(v)
        if not lo <= v <= hi:
            raise ValueError(f"MPC parameter {key} must be in [{lo:g}, {hi:g}], got {v!r}")
        out[key] = v
    if out["plan_dt_s"] > out["horizon_s"]:
        raise ValueError(f"MPC parameter horizon_s ({out['horizon_s']:g} s) must be at least plan_dt_s "
                         f"({out['plan_dt_s']:g} s)")
    if out["margin_m"] >= STROKE_LIMIT_M:
        raise ValueError(f"MPC parameter margin_m must be below the {STROKE_LIMIT_M} m stroke")
    ramps = params.get("ramps_s", DEFAULT_RAMPS_S)
    try:
        ramps = tuple(float(r) for r in ramps)
    except (TypeError, ValueError):
        raise ValueError(f"MPC parameter ramps_s must be a sequence of times (s), got {ramps!r}") from None
    if not ramps or len(ramps) > 8 or not all(np.isfinite(r) and 0 <= r <= 0.25 for r in ramps):
        raise ValueError(f"MPC parameter ramps_s must hold 1 to 8 times in [0, 0.25] s, got {ramps!r}")
    out["ramps_s"] = ramps
    slopes = params.get("slopes_Nps", DEFAULT_SLOPES_NPS)
    try:
        slopes = tuple(float(r) for r in slopes)
    except (TypeError, ValueError):
        raise ValueError(f"MPC parameter slopes_Nps must be a sequence of force rates (N/s), got {slopes!r}") from None
    if not slopes or len(slopes) > 8 or not all(np.isfinite(r) and abs(r) <= 1e6 for r in slopes):
        raise ValueError(f"MPC parameter slopes_Nps must hold 1 to 8 rates within +-1e6 N/s, got {slopes!r}")
    out["slopes_Nps"] = slopes
    forecast = params.get("forecast", "triangle")
    if forecast not in FORECASTS:
        raise ValueError(f"MPC parameter forecast must be one of {FORECASTS}, got {forecast!r}")
    out["forecast"] = forecast
    return out


class MPC(Policy):
    """The receding-horizon controller (see the module docstring); ``true_state`` makes the diagnostic variant."""

    uses_scenario = False

    def __init__(self, true_state: bool = False, dt_s: float = dyn.DEFAULT_DT, name: str | None = None, **params):
        self.params = _check(params)
        if not isinstance(true_state, bool):
            raise ValueError(f"true_state must be a bool, got {true_state!r}")
        dt_s = float(dt_s)
        if not np.isfinite(dt_s) or not 1e-6 <= dt_s <= 0.01:
            raise ValueError(f"MPC dt_s (the control period) must be in [1e-6, 0.01] s, got {dt_s!r}")
        self.true_state = true_state
        self.observe = "full" if true_state else "basic"
        self.name = name or ("mpc-true-state" if true_state else "mpc")
        self.dt_s = dt_s
        p = self.params
        self._h = max(1, int(round(p["horizon_s"] / p["plan_dt_s"])))
        self._levels = np.linspace(0.0, MR_MAX_FORCE_N, p["levels"])
        self._local = LOCAL_STEPS * (MR_MAX_FORCE_N / (p["levels"] - 1))
        self._ramps = np.array(p["ramps_s"])
        self._slopes = np.array(p["slopes_Nps"])
        self._nt = self._levels.size + self._local.size
        self._k = self._nt * self._ramps.size * self._slopes.size
        self._n = None

    # ------------------------------------------------------------------ set-up ---
    def reset(self, scenario=None) -> None:
        """Forget every system's internal state (the next :meth:`act` starts them afresh)."""
        self._n = None

    def _params_for(self, weight_N):
        occ = occupant_from_weight(weight_N, self.params["equipment_kg"])
        n = occ.size
        obs_pulse = Pulse("mpc-observer", "forecast", np.zeros(2), self.dt_s, 1.0, 1.0, 1.0)
        plan_pulse = Pulse("mpc-forecast", "forecast", np.zeros(self._h + 1), self.params["plan_dt_s"], 1.0, 1.0, 1.0)
        common = dict(occupant=list(occ), absorber="mrea", equipment_kg=self.params["equipment_kg"],
                      seat_mass_kg=DEFAULT_SEAT_MASS_KG)
        p_obs = make_params(pulse=[obs_pulse] * n, **common)
        p_plan = make_params(pulse=[plan_pulse] * n, **common)
        return p_obs, p_plan

    def _start(self, n: int, weight_N: np.ndarray) -> None:
        """Build the internal models of all ``n`` systems."""
        p_obs, p_plan = self._params_for(weight_N)
        self._obs_model = dyn.build_model(p_obs, self.dt_s)
        self._plan_model = dyn.build_model(p_plan.select(np.repeat(np.arange(n), self._k)), self.params["plan_dt_s"])
        self._n = n
        self._gain = _kalman_gain(self._obs_model)
        self._state = dyn.initial_state(self._obs_model)
        z = np.zeros(n)
        self._clock = z.copy()
        self._cmd = z.copy()
        self._acc_prev = z.copy()
        self._peak = self._obs_model.static_load_N[:, 2].copy()
        self._sum_at, self._sum_tt = z.copy(), z.copy()
        self._acc_peak = z.copy()
        self._falling = np.zeros(n, dtype=bool)
        self._plan = np.zeros((n, self._h))
        self._plan_age = np.full(n, 10 ** 9)
        self._best_target = np.full(n, MR_MAX_FORCE_N / 2)

    def _restart(self, idx: np.ndarray, weight_N: np.ndarray) -> None:
        """Start the systems ``idx`` afresh (a new episode), rebuilding only their rows."""
        p_obs, p_plan = self._params_for(weight_N)
        update_systems(self._obs_model, idx, p_obs)
        src = dyn.build_model(p_plan, self.params["plan_dt_s"])
        rows = (idx[:, None] * self._k + np.arange(self._k)).ravel()
        update_systems(self._plan_model, rows, source=src, source_rows=np.repeat(np.arange(idx.size), self._k))
        self._gain[idx] = _kalman_gain(self._obs_model, idx)
        mask = np.zeros(self._n, dtype=bool)
        mask[idx] = True
        self._state = dyn.reset_systems(self._obs_model, self._state, mask)
        for name in ("_clock", "_cmd", "_acc_prev", "_sum_at", "_sum_tt", "_acc_peak"):
            getattr(self, name)[idx] = 0.0
        self._peak[idx] = self._obs_model.static_load_N[idx, 2]
        self._falling[idx] = False
        self._plan[idx] = 0.0
        self._plan_age[idx] = 10 ** 9
        self._best_target[idx] = MR_MAX_FORCE_N / 2

    # ---------------------------------------------------------------- decision ---
    def act(self, obs, scenario=None):
        obs = np.asarray(obs, dtype=np.float64)
        if obs.ndim != 2 or obs.shape[1] < _NB:
            raise ValueError(f"{self.name} needs observations of shape (N, >= {_NB}), got {obs.shape}")
        if self.true_state and obs.shape[1] < _NB + len(FULL_EXTRA_OBS):
            raise ValueError(f"{self.name} reads the body's true state: it needs the 'full' observation "
                             f"(observe='full'), got {obs.shape[1]} columns")
        o = decode(obs[:, :_NB])
        n = obs.shape[0]
        t_obs = o["time_s"]
        if self._n != n:
            self._start(n, o["seat_pan_weight_N"])
            fresh = np.ones(n, dtype=bool)
        else:
            # a new episode: the time since impact falls back (by more than sensor noise could make it)
            fresh = t_obs + 0.02 < self._clock
            if fresh.any():
                idx = np.nonzero(fresh)[0]
                self._restart(idx, o["seat_pan_weight_N"][idx])
        acc = o["floor_acceleration_mps2"]
        if not fresh.all():
            self._observe(o, obs, ~fresh)
        if self.true_state:
            self._set_true_state(obs)
        self._acc_prev = acc.copy()
        self._update_forecast_data(o, fresh)
        replan = self._plan_age >= self.params["replan_every"]
        if replan.any():
            idx = np.nonzero(replan)[0] if not replan.all() else None
            self._optimise(o, idx)
        cmd = self._plan[np.arange(n), np.minimum(self._plan_age * self.dt_s / self.params["plan_dt_s"],
                                                  self._h - 1).astype(np.intp)]
        cmd = np.clip(cmd, 0.0, MR_MAX_FORCE_N)
        self._plan_age += 1
        self._cmd = cmd
        self._clock = self._clock + self.dt_s
        self._clock[fresh] = self.dt_s
        return cmd.copy()

    def _observe(self, o: dict, obs: np.ndarray, live: np.ndarray) -> None:
        """Predict every system one step with the internal model, then correct it from the seat's sensors."""
        m = self._obs_model
        n = self._n
        table = np.zeros((n, 3))
        table[:, 0] = self._acc_prev
        table[:, 1] = o["floor_acceleration_mps2"]
        _write_pulse(m, table)
        s = self._state
        s = dataclasses.replace(s, t=np.zeros(n), floor_acc_mps2=self._acc_prev.copy(), mr_force_N=self._cmd.copy())
        new, _ = dyn.step(m, s, self._cmd)
        x = np.array(new.x.T)                                    # (NX, N)
        y = np.stack([o["stroke_m"], o["stroke_rate_mps"],
                      o["damper_force_N"] - m.absorber_static_N - m.masses[:, dyn.SEAT] * o["seat_acceleration_mps2"]])
        innov = y - _measure(m, x)
        x += np.einsum("nij,jn->in", self._gain, innov)
        x = np.where(live, x, np.array(s.x.T))
        lumbar = m.static_load_N[:, 2] + m.params.k_lumbar * (x[dyn.PELVIS] - x[dyn.ABDOMEN]) + \
            m.params.c_lumbar * (x[dyn.NDOF + dyn.PELVIS] - x[dyn.NDOF + dyn.ABDOMEN])
        self._peak = np.where(live, np.maximum(self._peak, lumbar), self._peak)
        keep = lambda a, b: np.where(live, a, b)   # noqa: E731
        self._state = dataclasses.replace(
            new, x=np.ascontiguousarray(x).T, t=keep(new.t, s.t), leg_force_N=keep(new.leg_force_N, s.leg_force_N),
            leg_residual_prev_N=keep(new.leg_residual_prev_N, s.leg_residual_prev_N),
            foot_x_m=keep(new.foot_x_m, s.foot_x_m), floor_acc_mps2=o["floor_acceleration_mps2"].copy(),
            floor_vel_mps=o["floor_velocity_mps"].copy())

    def _set_true_state(self, obs: np.ndarray) -> None:
        """The diagnostic: the body's true state from the full observation replaces the estimate."""
        m = self._obs_model
        extra = obs[:, _NB:_NB + len(FULL_EXTRA_OBS)] * _FULL_SCALE
        x = np.array(self._state.x.T)
        x[:dyn.DRI_V + 1] = extra[:, :dyn.DRI_V + 1].T
        # the leg's force is the internal model's for that state (its geometry is the estimated occupant's), with
        # its nonlinear remainder held over the next step
        delta, ddelta = x[dyn.FOOT] - x[dyn.PELVIS], x[dyn.NDOF + dyn.FOOT] - x[dyn.NDOF + dyn.PELVIS]
        leg = leg_mod.response(m.leg_geometry, delta, ddelta, self._state.foot_x_m, energy=False).force_N
        residual = leg - (m.leg_k0 * delta + m.leg_c0 * ddelta)
        lumbar = m.static_load_N[:, 2] + m.params.k_lumbar * (x[dyn.PELVIS] - x[dyn.ABDOMEN]) + \
            m.params.c_lumbar * (x[dyn.NDOF + dyn.PELVIS] - x[dyn.NDOF + dyn.ABDOMEN])
        self._peak = np.maximum(self._peak, lumbar)
        self._state = dataclasses.replace(self._state, x=np.ascontiguousarray(x).T, leg_force_N=leg,
                                          leg_residual_prev_N=residual)

    def _update_forecast_data(self, o: dict, fresh: np.ndarray) -> None:
        t = np.where(fresh, 0.0, self._clock)
        a = o["floor_acceleration_mps2"]
        rising = ~self._falling
        self._sum_at = np.where(rising, self._sum_at + a * t, self._sum_at)
        self._sum_tt = np.where(rising, self._sum_tt + t * t, self._sum_tt)
        self._acc_peak = np.maximum(self._acc_peak, a)
        self._falling |= (self._acc_peak > G) & (a < _FALL_FRACTION * self._acc_peak)
        self._t_now = t

    def forecast(self, o: dict, idx=None) -> np.ndarray:
        """The forecast floor acceleration (n, H + 1) at the plan's sample times from now (see the docstring)."""
        sel = slice(None) if idx is None else idx
        p = self.params
        t = self._t_now[sel]
        a_now = np.maximum(o["floor_acceleration_mps2"][sel], 0.0)
        left = np.maximum(-o["floor_velocity_mps"][sel], 0.0)            # velocity still to be lost
        s = np.arange(self._h + 1) * p["plan_dt_s"]
        if p["forecast"] == "hold":
            # hold the present deceleration until the floor stops; before the pulse is sensed, the prior triangle
            on = a_now > 1.0
            hold = np.where(s[None, :] < (left / np.maximum(a_now, 1.0))[:, None], a_now[:, None], 0.0)
            return np.where(on[:, None], hold, self._prior(o, sel, s))
        sink = np.maximum(-o["impact_floor_velocity_mps"][sel], 1e-3)
        r0 = 4.0 * sink / p["prior_duration_s"] ** 2                     # the prior triangle's slope
        w0 = p["prior_weight_s"] ** 3 / (3.0 * self.dt_s)                 # worth prior_weight_s of samples
        r = np.maximum((self._sum_at[sel] + w0 * r0) / (self._sum_tt[sel] + w0), 1.0)
        a_fit = r * t
        disc = 0.5 * a_fit ** 2 + r * left
        u = (np.sqrt(disc) - a_fit) / r                                   # time still rising
        falling = self._falling[sel] | (u <= 0.0)
        # rising: up at r for u, then down at r (area = left)
        rise = np.where(s[None, :] <= u[:, None], a_fit[:, None] + r[:, None] * s[None, :],
                        a_fit[:, None] + r[:, None] * (2 * u[:, None] - s[None, :]))
        # falling: a linear fall from the present level whose area is what is left
        tau = 2.0 * left / np.maximum(a_now, 1.0)
        fall = a_now[:, None] * np.maximum(1.0 - s[None, :] / np.maximum(tau[:, None], 1e-9), 0.0)
        out = np.where(falling[:, None], fall, np.maximum(rise, 0.0))
        return np.where((left > 1e-3)[:, None], out, 0.0)

    def _prior(self, o, sel, s):
        sink = np.maximum(-o["floor_velocity_mps"][sel], 0.0)
        T = self.params["prior_duration_s"]
        peak = 2.0 * sink / T
        return np.maximum(peak[:, None] * (1.0 - np.abs(2.0 * s[None, :] / T - 1.0)), 0.0)

    def _optimise(self, o: dict, idx=None) -> None:
        """Shoot every candidate profile of every planning system over the horizon in one batch; keep the best."""
        p = self.params
        k, h, hp = self._k, self._h, p["plan_dt_s"]
        if idx is None:
            sel = np.arange(self._n)
        else:
            sel = idx
        ns = sel.size
        rows = (sel[:, None] * k + np.arange(k)).ravel()
        m = self._plan_model
        fc = self.forecast(o, sel)                                        # (ns, H + 1)
        table = np.zeros((m.n, h + 2))
        table[rows, :h + 1] = np.repeat(fc, k, axis=0)
        _write_pulse(m, table)
        # candidate profiles (ns, K, H): ramps from the present command to each target
        f0 = self._cmd[sel]
        targets = np.concatenate([np.broadcast_to(self._levels, (ns, self._levels.size)),
                                  self._best_target[sel][:, None] + self._local[None, :]], axis=1)
        targets = np.clip(targets, 0.0, MR_MAX_FORCE_N)
        shapes = self._ramps.size * self._slopes.size
        tgt = np.repeat(targets, shapes, axis=1)                         # (ns, K)
        tau = np.tile(np.repeat(self._ramps, self._slopes.size), self._nt)
        slope = np.tile(self._slopes, self._ramps.size * self._nt)
        tj = self.dt_s + np.arange(h) * hp
        frac = np.where(tau[:, None] > 0, np.minimum(tj[None, :] / np.where(tau > 0, tau, 1.0)[:, None], 1.0), 1.0)
        rise = slope[:, None] * np.maximum(tj[None, :] - tau[:, None], 0.0)
        prof = f0[:, None, None] + (tgt[:, :, None] - f0[:, None, None]) * frac[None] + rise[None]
        prof = np.clip(prof, 0.0, MR_MAX_FORCE_N)
        # the planning batch: every system's estimate repeated for its candidates (other rows: at rest)
        st = self._state
        x = np.zeros((dyn.NX, m.n))
        x[:, rows] = np.repeat(np.asarray(st.x)[sel], k, axis=0).T
        full = np.zeros(m.n)

        def rep(v):
            out = full.copy()
            out[rows] = np.repeat(v[sel], k)
            return out

        zero = np.zeros(m.n)
        plan_state = dyn.SimState(x.T, zero.copy(), zero.copy(), rep(st.leg_force_N), rep(st.leg_residual_prev_N),
                                  zero.copy(), zero.copy(), table[:, 0].copy(), rep(st.floor_vel_mps),
                                  rep(st.foot_x_m), 0)
        cmd_all = np.zeros((m.n, h))
        cmd_all[rows] = prof.reshape(ns * k, h)
        try:
            peak, stroke, out = _shoot(m, plan_state, cmd_all, retire=False)
        except dyn.NonFiniteStateError:
            # a candidate that bottoms the seat hard can take its forecast outside what the model holds while the
            # plant, which never follows it, stays finite: shoot again, retiring such candidates (they are
            # penalised for the stroke they have used) instead of letting one of them abort the decision
            peak, stroke, out = _shoot(m, plan_state, cmd_all, retire=True)
        rate = np.maximum(out.stroke_rate_mps, 0.0)
        ms = m.absorber_static_N / G
        decel = np.maximum(cmd_all[:, -1] / ms - G, 0.5 * G)
        stroke_end = out.stroke_m + rate ** 2 / (2.0 * decel)
        used = np.maximum(stroke, stroke_end)[rows].reshape(ns, k)
        over = np.maximum(used - (STROKE_LIMIT_M - p["margin_m"]), 0.0)
        ref = self._obs_model.static_load_N[sel, 2]
        pk = np.maximum(peak[rows].reshape(ns, k), self._peak[sel][:, None]) / ref[:, None]
        cost = pk + p["penalty"] * over / STROKE_LIMIT_M + _TIEBREAK * used / STROKE_LIMIT_M
        best = np.argmin(cost, axis=1)
        self._plan[sel] = prof[np.arange(ns), best]
        self._best_target[sel] = tgt[np.arange(ns), best]
        self._plan_age[sel] = 0
        self.last_cost = cost


#: A candidate whose forecast strokes this far beyond the stroke limit (into the end-stop) is retired when a
#: plan has to be shot again (:func:`_shoot`): it is already penalised, and is held at rest from then on.
RETIRE_BEYOND_LIMIT_M = 0.01


def _shoot(m: dyn.SimModel, plan_state: dyn.SimState, cmd_all: np.ndarray, retire: bool):
    """Step the planning batch through its horizon under ``cmd_all`` (N, H); the peak lumbar load, peak stroke and
    last outputs of every row.  With ``retire``, a row that strokes :data:`RETIRE_BEYOND_LIMIT_M` past the limit
    is put back at rest (its peaks so far kept), so that no candidate can take the batch non-finite."""
    peak = np.zeros(m.n)
    stroke = np.zeros(m.n)
    gone = np.zeros(m.n, dtype=bool)
    for j in range(cmd_all.shape[1]):
        plan_state, out = dyn.step(m, plan_state, cmd_all[:, j])
        np.maximum(peak, np.where(gone, 0.0, out.lumbar_step_max_N), out=peak)
        np.maximum(stroke, np.where(gone, 0.0, out.stroke_m), out=stroke)
        if retire:
            gone |= out.stroke_m > m.params.stroke_limit_m + RETIRE_BEYOND_LIMIT_M
            if gone.any():
                x = plan_state.x.copy()
                x[gone] = 0.0
                rest = np.where(gone, 0.0, plan_state.leg_force_N)
                plan_state = dataclasses.replace(plan_state, x=x, leg_force_N=rest,
                                                 leg_residual_prev_N=np.where(gone, 0.0, plan_state.leg_residual_prev_N))
    return peak, stroke, out


def _write_pulse(model: dyn.SimModel, table: np.ndarray) -> None:
    """Write the forecast floor acceleration into this controller's own internal model (its pulse table)."""
    model.params.pulse_table[:, :table.shape[1]] = table
    model.pulse_flat[:] = model.params.pulse_table.ravel()


def _measure(m: dyn.SimModel, x: np.ndarray) -> np.ndarray:
    """``C x`` (3, N) for states ``x`` (NX, N): stroke, stroke rate, buttocks force (deviation from 1 g)."""
    p = m.params
    f_butt = p.k_buttocks * (x[dyn.SEAT] - x[dyn.PELVIS]) + p.c_buttocks * (x[dyn.VS] - x[dyn.NDOF + dyn.PELVIS])
    return np.stack([-x[dyn.SEAT], -x[dyn.VS], f_butt])


def _kalman_gain(m: dyn.SimModel, idx=None) -> np.ndarray:
    """Steady-state Kalman gains (n, NX, 3) of the free discrete propagator of the internal model's systems."""
    idx = np.arange(m.n) if idx is None else np.asarray(idx)
    p = m.params
    q = np.zeros(dyn.NX)
    q[dyn.NDOF:2 * dyn.NDOF] = PROCESS_STD_MPS ** 2
    q[:dyn.NDOF] = (PROCESS_STD_MPS * m.dt) ** 2
    q[dyn.NX - 4:] = 1e-12
    R = np.diag(np.square(MEASUREMENT_STD))
    gains = np.empty((idx.size, dyn.NX, 3))
    cache = {}
    for out_i, i in enumerate(idx):
        key = m.unique_index[i]
        if key not in cache:
            A = m.prop[i, :, :dyn.NX]
            C = np.zeros((3, dyn.NX))
            C[0, dyn.SEAT] = -1.0
            C[1, dyn.VS] = -1.0
            C[2, dyn.SEAT] = p.k_buttocks[i]
            C[2, dyn.PELVIS] = -p.k_buttocks[i]
            C[2, dyn.VS] = p.c_buttocks[i]
            C[2, dyn.NDOF + dyn.PELVIS] = -p.c_buttocks[i]
            P = solve_discrete_are(A.T, C.T, np.diag(q), R)
            S = C @ P @ C.T + R
            cache[key] = P @ C.T @ np.linalg.inv(S)
        gains[out_i] = cache[key]
    return gains


def tuned(name: str = "mpc", path=TUNED_FILE, **overrides) -> MPC:
    """``mpc`` or ``mpc-true-state`` with the parameters found by ``python -m crashseat_env.baselines.tune_mpc``."""
    if name not in NAMES:
        raise ValueError(f"unknown MPC variant {name!r}; valid: {', '.join(NAMES)}")
    path = Path(path)
    if not path.is_file():
        raise ValueError(f"tuned MPC parameters {str(path)!r} not found; run `python -m crashseat_env.baselines.tune_mpc`")
    try:
        params = dict(json.loads(path.read_text())["params"])
    except (ValueError, KeyError, TypeError) as exc:
        raise ValueError(f"tuned MPC file {str(path)!r} is malformed: {exc}") from None
    params.update(overrides)
    return MPC(true_state=(name == "mpc-true-state"), name=name, **params)


def timing(policy: MPC | None = None, batch=(1, 24), decisions: int = 60, pulse="paper") -> dict:
    """Wall-clock seconds of :meth:`MPC.act` per decision per system, for each batch size in ``batch``: the
    mean over ``decisions`` decisions of a crash (occupants cycled through the presets) and the worst decision."""
    from crashseat_env.envs.env import CrashSeatVectorEnv

    out = {}
    for n in batch:
        pol = policy or tuned("mpc")
        pol.reset()
        env = CrashSeatVectorEnv(n, occupant=[("5F", "50M", "95M")[i % 3] for i in range(n)], pulse=pulse,
                                 action_space="newtons", observe=pol.observe)
        obs, _ = env.reset(seed=0)
        times = []
        for _ in range(decisions):
            t0 = time.perf_counter()
            a = pol.act(obs, None)
            times.append(time.perf_counter() - t0)
            obs, *_ = env.step(a[:, None])
        times = np.array(times[1:])                       # the first decision builds the internal models
        out[n] = {"mean_s_per_decision_per_system": float(times.mean() / n),
                  "worst_s_per_decision_per_system": float(times.max() / n),
                  "mean_s_per_decision": float(times.mean())}
    return out
