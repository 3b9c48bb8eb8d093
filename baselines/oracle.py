"""``oracle``: the lower bound -- per scenario, an MREA force history optimised with full knowledge.

The oracle knows the pulse and the occupant (the whole :class:`~crashseat_env.physics.params.SimParams`
row) and searches, by numerical optimisation on the simulator itself, the force history that
minimises the peak lumbar load subject to the stroke limit (381 mm, no end-stop contact) and the
semi-active limits (0-15 kN command).  Every controller's quality is stated against it.

Method (documented in docs/MODEL.md, section 11):

* **Schedule.**  A piecewise-linear command through ``knots`` (33) equally spaced knots on
  ``[0, span_s]`` (0-160 ms, 5 ms apart, which covers the stroking phase of every shipped
  scenario), held at the last knot value afterwards; each knot force is bounded to
  [0, ``mr_max_force_N``] (15 kN).  The command applied over the step that starts at time ``t`` is
  the schedule at ``t`` (:func:`schedule_force`), in the optimiser and in :meth:`Oracle.act` alike.
* **Starts.**  The minimax problem has local optima, so every feasible scenario is optimised from each
  start shape of ``starts`` (:data:`START_SHAPES`) and the lowest peak is kept (``start_peaks_N`` records
  each start's).  ``constant-ideal`` is the constant-ideal command
  (:func:`~crashseat_env.physics.rollout.full_stroke_constant_force`, all knots equal), so the result is never
  worse than ``constant-ideal``: the best admissible candidate ever simulated is kept and returned, and the
  start is one of them.  The others are shapes with one free level ``c``, set by bisection so the free
  stroke just fits (as constant-ideal's): ``hold-25ms`` and ``hold-45ms`` command the MR limit up to 25 or
  45 ms and ``c`` after, ``spike-ramp`` the limit to 25 ms, ``0.6 c`` at 35 ms, then a ramp to ``1.25 c``
  at 120 ms (the shape the optimiser reaches on mid-size occupants).  From constant-ideal alone the bound
  stayed up to 3.3 % above the best of these on the default grid (95M, paper pulse, 20 kg), and a causal
  planner scored below it; ``python -m crashseat_env.baselines.ship_bounds`` prints what each start gains.
  Scenarios where constant-ideal reaches the end-stop start from it alone (their first stage minimises the
  impact); pinned knots (``fixed``) override every start's.
* **Optimiser.**  Sequential linear programming with an infinity-norm trust region on the
  epigraph form of the minimax problem (``min z`` subject to ``lumbar(t_j) <= z`` for every
  1 ms sample, stroke within the limit), i.e. the classic SL1QP/SLP scheme for minimax problems:
  each round linearises the per-sample lumbar loads and the peak stroke by forward finite
  differences (step ``fd_step`` of the 15 kN range), solves the LP (HiGHS as
  ``linprog`` calls it: :mod:`crashseat_env.baselines.lp`) with the stroke constraint as an exact
  l1 penalty (weight ``penalty``), and accepts the
  step when the actual merit ``max_j lumbar_j + penalty * violation`` falls by at least
  ``accept_ratio`` of the predicted fall; the trust region halves on poor steps and doubles on
  good ones.  It stops when the radius drops below ``tr_min``, the predicted fall below
  ``pred_tol`` (relative), or after ``max_rounds`` rounds; it then restarts ``restarts`` (2) times
  from the best schedule with a fresh trust region and fresh gradients.  While a feasible scenario
  is optimised the systems are simulated without the end-stop (:data:`FREE_STROKE_LIMIT_M`), so
  the peak stroke stays smooth beyond the limit; a schedule whose stroke stays within the limit
  has exactly the same trajectory either way, and the returned schedule is simulated once more
  with the end-stop in place (the reported numbers are that simulation's).
* **Batching.**  A round simulates, for every scenario still being optimised, the candidate and
  its ``knots`` finite-difference perturbations -- all scenarios in one batch of systems, one
  :func:`~crashseat_env.physics.rollout.rollout_loads` under each system's own schedule, evaluated once for
  the whole horizon at the step times (the same numbers as :func:`~crashseat_env.physics.rollout.rollout`
  with a controller evaluating the schedule each step; tests/test_oracle_fast.py).
* **Infeasible scenarios.**  Where even constant-ideal (then 15 kN) hits the end-stop, the same
  scheme first minimises the end-stop impact velocity (stage ``impact``), then the peak lumbar
  load subject to an impact no faster than that (stage ``peak-capped``); the result is marked
  ``feasible = False``.  If a candidate without end-stop contact turns up, the scenario is
  feasible after all and is optimised as such.

Results are cached on disk, one JSON file per scenario (see :func:`cache_path`), keyed by a SHA-256
of the scenario's numeric parameters and pulse table, the optimiser settings, ``dt`` and
``horizon_s``, and a fingerprint of the physics source; an entry whose stored key does not match
is recomputed, and files are written atomically.  On a miss there, :func:`solve_cached` reads the package's
shipped entries (:data:`SHIPPED_DIR`: the bounds of the named suites under both conditions, made by
``python -m crashseat_env.baselines.ship_bounds``) by the same checks -- key, content digest, re-simulation -- and
never writes to them; a shipped scenario whose entry does not serve this physics, method or default settings is
solved into the user's cache with a one-line note (:func:`note_unshipped`).
"""
from __future__ import annotations

import dataclasses
import hashlib
import json
import math
import os
import sys
import time
import warnings
from dataclasses import dataclass
from pathlib import Path

import numpy as np

from crashseat_env.physics import dynamics as dyn
from crashseat_env.common.io import atomic_write_text, sha256_json
from crashseat_env.physics.params import SimParams
from crashseat_env.physics.rollout import DEFAULT_HORIZON_S, full_stroke_constant_force, rollout_loads

from .base import Policy, ScenarioView
from .lp import solve_lp

#: Bump when the method changes in a way the settings do not show (part of every cache key).
METHOD_VERSION = 2

#: Modules whose source text is the physics fingerprint of a cache key (the simulator, its compiled kernel -- the
#: default backend, which the oracle runs --, the parameter tables, the pulses, the injury summary, the rollout loop,
#: this module and its LP solve, :mod:`crashseat_env.baselines.lp`).
PHYSICS_MODULES = ("crashseat_env.physics.dynamics", "crashseat_env.physics.kernel", "crashseat_env.physics.leg",
                   "crashseat_env.physics.params", "crashseat_env.physics.pulses", "crashseat_env.physics.injury",
                   "crashseat_env.physics.rollout", "crashseat_env.baselines.oracle",
                   "crashseat_env.baselines.lp")

#: How far below the bound a causal controller may score (a fraction of the oracle's peak) before the score is
#: refused as broken: the bound is a local optimum, and refining its schedule class moved single scenarios by at
#: most 0.6 percentage points (docs/MODEL.md, section 11); 1 % leaves room for that and nothing more.
BOUND_TOLERANCE = 0.01

CACHE_ENV_VAR = "CRASHSEAT_CACHE_DIR"
#: The package's shipped cache entries, read-only (package data, made by :data:`SHIPPED_COMMAND`), and their index.
SHIPPED_DIR = Path(__file__).resolve().parent / "oracle_bounds"
SHIPPED_INDEX = "index.json"
SHIPPED_COMMAND = "python -m crashseat_env.baselines.ship_bounds"
METHOD = ("piecewise-linear schedule; SLP trust region on the epigraph (minimax) form, batched forward differences; "
          "best of several start shapes")


def default_cache_dir() -> Path:
    """``$CRASHSEAT_CACHE_DIR`` if set, else ``~/.cache/crashseat_env/oracle``."""
    env = os.environ.get(CACHE_ENV_VAR)
    return Path(env).expanduser() if env else Path.home() / ".cache" / "crashseat_env" / "oracle"


@dataclass(frozen=True)
class OracleSettings:
    """Every setting of the optimiser (all part of the cache key)."""

    knots: int = 33              # knots of the piecewise-linear schedule (5 ms apart)
    span_s: float = 0.16         # knots equally spaced on [0, span_s]; the last value is held after
    max_rounds: int = 200        # optimiser rounds per stage (each: one batched rollout)
    restarts: int = 2            # restarts of the last stage from its best schedule (fresh trust region)
    fd_step: float = 2e-4        # forward-difference step, fraction of the force range (3 N of 15 kN)
    tr_init: float = 0.05        # initial trust-region radius (infinity norm), fraction of the range
    tr_min: float = 1e-5         # stop when the radius falls below this
    tr_max: float = 0.5
    pred_tol: float = 1e-7       # stop when the LP predicts a relative merit fall below this
    accept_ratio: float = 0.05   # accept a step when actual fall >= this x predicted fall
    penalty: float = 10.0        # l1 penalty on relative stroke (or impact) violation, per relative peak
    stroke_margin_m: float = 1e-5  # the LP aims at stroke_limit - margin
    lp_window: float = 0.4       # lumbar samples within this fraction of the peak enter the LP
    horizon_s: float = DEFAULT_HORIZON_S
    ci_iterations: int = 40      # bisection halvings of the constant-ideal start
    starts: str = "constant-ideal,hold-25ms,hold-45ms,spike-ramp"   # start shapes (START_SHAPES), comma-separated
    level_iterations: int = 24   # bisection halvings of a shaped start's level

    def __post_init__(self):
        if not isinstance(self.knots, (int, np.integer)) or isinstance(self.knots, bool) or self.knots < 2:
            raise ValueError(f"knots must be an integer >= 2, got {self.knots!r}")
        if not isinstance(self.max_rounds, (int, np.integer)) or isinstance(self.max_rounds, bool) \
                or self.max_rounds < 0:
            raise ValueError(f"max_rounds must be a non-negative integer, got {self.max_rounds!r}")
        for name in ("span_s", "fd_step", "tr_init", "tr_min", "tr_max", "pred_tol", "accept_ratio", "penalty",
                     "lp_window", "horizon_s"):
            v = getattr(self, name)
            if not isinstance(v, (int, float)) or not math.isfinite(v) or v <= 0:
                raise ValueError(f"{name} must be a positive number, got {v!r}")
        names = self.start_names if isinstance(self.starts, str) else None
        if not names or len(set(names)) != len(names) or any(n not in START_SHAPES for n in names) \
                or names[0] != "constant-ideal":
            raise ValueError(f"starts must be distinct names of {list(START_SHAPES)}, comma-separated, the first "
                             f"'constant-ideal', got {self.starts!r}")
        for name, lo in (("restarts", 0), ("ci_iterations", 1), ("level_iterations", 1)):
            v = getattr(self, name)
            if not isinstance(v, (int, np.integer)) or isinstance(v, bool) or v < lo:
                raise ValueError(f"{name} must be an integer >= {lo}, got {v!r}")
        if not 0 <= self.stroke_margin_m < 0.01:
            raise ValueError(f"stroke_margin_m must be in [0, 0.01) m, got {self.stroke_margin_m!r}")
        if not self.tr_min <= self.tr_init <= self.tr_max <= 1.0:
            raise ValueError("need tr_min <= tr_init <= tr_max <= 1")

    @property
    def start_names(self) -> tuple:
        return tuple(n.strip() for n in str(self.starts).split(",")) if isinstance(self.starts, str) else ()

    def as_dict(self) -> dict:
        return {f.name: getattr(self, f.name) for f in dataclasses.fields(self)}


# ------------------------------------------------------------------ schedules --

def knot_times(settings: OracleSettings) -> np.ndarray:
    return np.linspace(0.0, settings.span_s, settings.knots)


def schedule_force(span_s, forces: np.ndarray, t: np.ndarray) -> np.ndarray:
    """Each system's piecewise-linear schedule (knots equally spaced on [0, span_s], held after)
    at time ``t`` (N,).  ``forces`` is (N, K).  Equal neighbouring knots give exactly their value."""
    forces = np.asarray(forces, dtype=np.float64)
    n, k = forces.shape
    u = np.asarray(t, dtype=np.float64) * ((k - 1) / np.asarray(span_s, dtype=np.float64))
    i = np.clip(np.floor(u), 0, k - 2).astype(np.intp)
    w = np.clip(u - i, 0.0, 1.0)
    rows = np.arange(n)
    f0 = forces[rows, i]
    return f0 + (forces[rows, i + 1] - f0) * w


def _hold(until_s):
    def shape(tk, fmax, level):
        return np.where(tk[None, :] <= until_s + 1e-9, fmax[:, None], np.minimum(level, fmax)[:, None])
    return shape


def _spike_ramp(tk, fmax, level):
    at = [0.0, 0.025, 0.035, 0.12, 1.0]
    limit_part = np.interp(tk, at, [1.0, 1.0, 0.0, 0.0, 0.0])
    level_part = np.interp(tk, at, [0.0, 0.0, 0.6, 1.25, 1.25])
    return np.minimum(limit_part[None, :] * fmax[:, None] + level_part[None, :] * level[:, None], fmax[:, None])


#: Start shapes of the optimiser: ``(knot_times (K,), mr_max_force_N (n,), level (n,)) -> forces (n, K)``,
#: each rising in its level and within [0, MR limit], and the limit everywhere at twice the limit; the level is set
#: so the free stroke just fits (:func:`_shaped_starts`).
#: ``constant-ideal`` is the constant command itself (solved by :func:`_constant_ideal`).
START_SHAPES = {
    "constant-ideal": lambda tk, fmax, level: np.repeat(np.minimum(level, fmax)[:, None], len(tk), axis=1),
    "hold-25ms": _hold(0.025),
    "hold-45ms": _hold(0.045),
    "spike-ramp": _spike_ramp,
}


def _step_times(model: dyn.SimModel, horizon_s: float) -> np.ndarray:
    """The times at which :func:`crashseat_env.physics.rollout.rollout` asks a controller for each step's command: 0,
    then each step's end time ``t + dt`` summed in sequence as the step sums it (every system starts at 0)."""
    n_steps = int(round(horizon_s / model.dt))
    times = np.empty(n_steps)
    t = np.zeros(1)
    times[0] = 0.0
    for k in range(1, n_steps):
        t = t + model.dt
        times[k] = t[0]
    return times


def _schedule_commands(span_s, forces: np.ndarray, times: np.ndarray) -> np.ndarray:
    """:func:`schedule_force` of every system at each of ``times`` (T,), as a (T, N) array: the same elementwise
    operations (the times shared by all systems), so each entry equals ``schedule_force`` at that time."""
    forces = np.asarray(forces, dtype=np.float64)
    k = forces.shape[1]
    u = np.asarray(times, dtype=np.float64) * ((k - 1) / np.asarray(span_s, dtype=np.float64))
    i = np.clip(np.floor(u), 0, k - 2).astype(np.intp)
    w = np.clip(u - i, 0.0, 1.0)
    f0 = forces[:, i].T                                  # (T, N)
    return f0 + (forces[:, i + 1].T - f0) * w[:, None]


def _simulate(model: dyn.SimModel, forces: np.ndarray, span_s: float, horizon_s: float) -> dict:
    """Run every system of ``model`` under its own schedule (row of ``forces``); per-step lumbar loads.

    The schedules are evaluated once for the whole horizon (:func:`_schedule_commands`) and run by
    :func:`crashseat_env.physics.rollout.rollout_loads` (no Python controller, only the outputs read here): the same
    numbers as :func:`crashseat_env.physics.rollout.rollout` with a controller evaluating :func:`schedule_force` each
    step (tests/test_oracle_fast.py)."""
    horizon_s = float(horizon_s)
    if not 0 < horizon_s <= 10.0 or horizon_s < model.dt * (1 - 1e-9):
        raise ValueError(f"horizon_s must be in [{model.dt:g}, 10] s, got {horizon_s!r}")
    return rollout_loads(model, _schedule_commands(span_s, forces, _step_times(model, horizon_s)))


# ------------------------------------------------------------------ cache keys --

_FINGERPRINT: str | None = None


def physics_fingerprint() -> str:
    """SHA-256 of the source text of :data:`PHYSICS_MODULES` (the files Python would import)."""
    global _FINGERPRINT
    if _FINGERPRINT is None:
        import importlib.util

        h = hashlib.sha256()
        for name in PHYSICS_MODULES:
            # the source file, found without importing it (the kernel would import Numba)
            path = __file__ if name == "crashseat_env.baselines.oracle" else importlib.util.find_spec(name).origin
            h.update(name.encode() + b"\0")
            h.update(Path(path).read_bytes())
            h.update(b"\0")
        _FINGERPRINT = h.hexdigest()
    return _FINGERPRINT


def _as_mrea(params: SimParams) -> SimParams:
    n = params.n
    return dataclasses.replace(params, absorber_kind=np.ones(n), absorber_name=("mrea",) * n)


def scenario_description(row: SimParams) -> dict:
    """The numbers that define one system (n == 1): every numeric field, and the pulse table
    without the zero padding a batch adds (the pulse is 0 after its table either way)."""
    if row.n != 1:
        raise ValueError(f"expected one system, got {row.n}")
    out = {}
    for f in dataclasses.fields(SimParams):
        v = getattr(row, f.name)
        if isinstance(v, tuple):
            continue
        if f.name == "pulse_table":
            table = np.asarray(v[0], dtype=np.float64)
            nz = np.nonzero(table)[0]
            end = min(table.size, (int(nz[-1]) + 2) if nz.size else 1)
            out[f.name] = [float(x).hex() for x in table[:end]]
        elif f.name == "absorber_kind":
            continue  # the oracle always drives the MREA
        else:
            out[f.name] = float(v[0]).hex()
    return out


def scenario_digest(row: SimParams) -> str:
    """SHA-256 of :func:`scenario_description` alone (no settings, dt or physics): which scenario a row is,
    whatever its cache entry was made with (the shipped index names its scenarios so)."""
    return sha256_json(scenario_description(row))


def scenario_id(row: SimParams, settings: OracleSettings, dt: float) -> str:
    """SHA-256 of the scenario, the settings and dt: names the cache file."""
    doc = {"scenario": scenario_description(row), "settings": settings.as_dict(), "dt": float(dt).hex(),
           "method_version": METHOD_VERSION}
    return hashlib.sha256(json.dumps(doc, sort_keys=True).encode()).hexdigest()


def cache_key(row: SimParams, settings: OracleSettings, dt: float) -> str:
    """The key stored in the cache file: the scenario id plus the physics fingerprint."""
    return hashlib.sha256((scenario_id(row, settings, dt) + ":" + physics_fingerprint()).encode()).hexdigest()


def cache_path(cache_dir, row: SimParams, settings: OracleSettings, dt: float) -> Path:
    return Path(cache_dir) / f"oracle_{scenario_id(row, settings, dt)[:32]}.json"


def _atomic_write_json(path: Path, doc: dict) -> None:
    path.parent.mkdir(parents=True, exist_ok=True)
    atomic_write_text(path, json.dumps(doc, indent=1) + "\n")


class OracleCacheWarning(UserWarning):
    """A cached oracle solve failed its check and is recomputed."""


def content_digest(doc: dict) -> str:
    """SHA-256 of a cache entry's contents (everything but the digest itself and ``from_cache``)."""
    return sha256_json({k: v for k, v in doc.items() if k not in ("content_sha256", "from_cache")})


def _load_cached(path: Path, key: str, settings: OracleSettings):
    """``(doc, None)`` for an entry that exists, parses, carries exactly ``key`` and its own content digest;
    ``(None, None)`` when there is no entry for ``key`` (a plain miss); ``(None, reason)`` for a bad entry."""
    try:
        doc = json.loads(path.read_text())
    except FileNotFoundError:
        return None, None
    except (OSError, ValueError) as exc:
        return None, f"unreadable ({type(exc).__name__})"
    if not isinstance(doc, dict) or doc.get("key") != key:
        return None, None       # another scenario's, settings' or physics' entry: a miss, not a fault
    if doc.get("content_sha256") != content_digest(doc):
        return None, "its contents do not match their digest"
    try:
        forces = np.asarray(doc["schedule"]["forces_N"], dtype=np.float64)
        span = float(doc["schedule"]["span_s"])
        for name in ("peak_lumbar_N", "stroke_max_m", "constant_ideal_force_N", "constant_ideal_peak_lumbar_N"):
            float(doc[name])
    except (KeyError, TypeError, ValueError):
        return None, "fields are missing or not numbers"
    if forces.shape != (settings.knots,) or not np.isfinite(forces).all() or span != settings.span_s:
        return None, "its schedule does not fit the settings"
    doc["from_cache"] = True
    return doc, None


#: Relative agreement a re-simulated cache entry must show with its stored outcome (the same code on the same
#: numbers; the slack covers only a batch of another size), and how close constant-ideal's stroke must come to
#: the limit when it avoids the end-stop (it is the constant that just uses the stroke).
VERIFY_RTOL = 1e-6
CONSTANT_IDEAL_STROKE_SLACK_M = 1e-4


def verify_cached(params: SimParams, docs: list[dict], settings: OracleSettings, dt: float) -> list[str | None]:
    """Check cached solves against the simulator, all in one batch: the stored schedule re-simulated gives the
    stored peak, stroke and end-stop outcome; the stored constant-ideal force gives the stored constant-ideal
    peak and just uses the stroke (or is the MR limit, where even that hits); and a feasible scenario's peak is
    no higher than constant-ideal's.  Returns, per entry, None or the reason it fails."""
    n = params.n
    if n == 0:
        return []
    forces = np.array([d["schedule"]["forces_N"] for d in docs], dtype=np.float64)
    ci_force = np.array([float(d["constant_ideal_force_N"]) for d in docs])
    both = params.select(np.concatenate([np.arange(n), np.arange(n)]))
    rows = np.concatenate([forces, np.repeat(ci_force[:, None], settings.knots, axis=1)])
    with np.errstate(all="ignore"):
        out = _simulate(dyn.build_model(both, dt), rows, settings.span_s, settings.horizon_s)
    reasons = []
    for i, d in enumerate(docs):
        j = n + i
        limit = float(params.stroke_limit_m[i])

        def close(a, b):
            return math.isfinite(a) and abs(a - b) <= VERIFY_RTOL * max(abs(b), 1.0)
        ci_peak, ci_stroke, ci_hit = float(out["peak"][j]), float(out["stroke"][j]), bool(out["hit"][j])
        if not (close(float(out["peak"][i]), float(d["peak_lumbar_N"]))
                and close(float(out["stroke"][i]), float(d["stroke_max_m"]))
                and bool(out["hit"][i]) == bool(d["end_stop_hit"])):
            reasons.append(f"its schedule re-simulates to a peak of {float(out['peak'][i]):.1f} N, not the stored "
                           f"{float(d['peak_lumbar_N']):.1f} N")
        elif not close(ci_peak, float(d["constant_ideal_peak_lumbar_N"])):
            reasons.append(f"its constant-ideal force re-simulates to a peak of {ci_peak:.1f} N, not the stored "
                           f"{float(d['constant_ideal_peak_lumbar_N']):.1f} N")
        elif not ci_hit and ci_force[i] > 1e-6 and ci_stroke < limit - CONSTANT_IDEAL_STROKE_SLACK_M:
            reasons.append(f"its constant-ideal force {ci_force[i]:.1f} N leaves {1000 * (limit - ci_stroke):.2f} mm "
                           "of stroke unused: it is not the force that just uses the stroke")
        elif ci_hit and not close(ci_force[i], float(params.mr_max_force_N[i])):
            reasons.append(f"its constant-ideal force {ci_force[i]:.1f} N hits the end-stop below the MR limit")
        elif not ci_hit and float(d["peak_lumbar_N"]) > ci_peak * (1 + VERIFY_RTOL):
            reasons.append(f"its peak {float(d['peak_lumbar_N']):.1f} N is above constant-ideal's {ci_peak:.1f} N")
        else:
            reasons.append(None)
    return reasons


# ------------------------------------------------------------------ optimiser --

class _Problem:
    """The optimisation state of one scenario (one SimParams row)."""

    def __init__(self, index, row, settings, ci_force, ci, start=None, fixed=None):
        self.index = index
        # knots pinned to given forces (a causal planner's elapsed commands), NaN where free; None: all free
        self.fixed = None if fixed is None or not np.isfinite(fixed).any() else np.asarray(fixed, dtype=np.float64)
        self.row = row
        self.s = settings
        self.k = settings.knots
        self.fmax = float(row.mr_max_force_N[0])
        self.limit = float(row.stroke_limit_m[0])
        self.ci_force = float(ci_force)
        self.ci = ci                          # constant-ideal outcome (dict of floats)
        self.p0 = max(ci["peak"], 1.0)        # normalisation of the lumbar load
        self.v0 = max(ci["impact"], 1e-3)     # normalisation of the impact velocity
        self.mode = "feasible" if ci["feasible"] else "impact"
        self.restarts_left = settings.restarts
        self.stages = []
        self.impact_cap = None
        self.best = None                      # (value, forces (K,), outcome dict)
        self.best_feasible = None
        self.rounds = 0
        self.total_rounds = 0
        self.evaluations = 0
        self.done = False
        self.converged = False
        self.message = ""
        if self.mode == "feasible" and self.fixed is None:
            # the constant-ideal outcome (simulated with the end-stop in place) is the first best
            self.best = (ci["peak"], np.full(self.k, self.ci_force), {k: ci[k] for k in ("peak", "stroke", "hit", "impact")})
        x0 = np.full(self.k, self.ci_force / self.fmax) if start is None else np.asarray(start) / self.fmax
        if self.fixed is not None:
            x0 = np.where(np.isfinite(self.fixed), self.fixed / self.fmax, x0)
        self._start_stage(x0)

    # -- stage management --
    def _start_stage(self, x0):
        self.x = np.clip(np.asarray(x0, dtype=np.float64), 0.0, 1.0)
        self.cand = self.x.copy()
        self.base = None                      # (phi, fvec, cval) at self.x
        self.jac = None
        self.radius = self.s.tr_init
        self.rounds = 0
        self.pred = None

    def _finish_stage(self, converged, message):
        self.stages.append({"stage": self.mode, "rounds": self.rounds, "converged": bool(converged),
                            "message": message})
        if self.mode == "impact":
            # stage 2: the lowest peak with an impact no faster than the best found
            value, forces, o = self.best
            self.impact_cap = o["impact"]
            self.mode = "peak-capped"
            self.best = (o["peak"], forces, o)
            self._start_stage(forces / self.fmax)
            return
        if self.restarts_left > 0 and self.best is not None:
            # restart from the best schedule with a fresh trust region and fresh gradients
            self.restarts_left -= 1
            self._start_stage(self.best[1] / self.fmax)
            return
        self.done = True
        self.converged = converged
        self.message = message

    # -- functions of a simulated row --
    def _fvec_con(self, out, j):
        """Objective samples (to be max-ed) and the scalar constraint (<= 0) of row j, normalised (of rows j, a
        slice: one row of samples and one constraint per row)."""
        if self.mode == "impact":
            v = out["impact"][j] / self.v0
            return (np.array([v]) if np.ndim(v) == 0 else v[:, None]), None
        fvec = out["lumbar"][j] / self.p0
        if self.mode == "feasible":
            con = (out["stroke"][j] - (self.limit - self.s.stroke_margin_m)) / self.limit
        else:
            con = (out["impact"][j] - self.impact_cap) / self.v0
        return fvec, con

    def _phi(self, fvec, con):
        return float(fvec.max()) + (self.s.penalty * max(con, 0.0) if con is not None else 0.0)

    def _offer(self, forces, out, j):
        """Keep the best admissible candidate ever simulated."""
        o = {"peak": float(out["peak"][j]), "stroke": float(out["stroke"][j]), "hit": bool(out["hit"][j]),
             "impact": float(out["impact"][j])}
        feasible = (not o["hit"]) and o["stroke"] <= self.limit
        if feasible and (self.best_feasible is None or o["peak"] < self.best_feasible[0]):
            self.best_feasible = (o["peak"], forces.copy(), o)
        if self.mode == "feasible":
            if feasible and (self.best is None or o["peak"] < self.best[0]):
                self.best = (o["peak"], forces.copy(), o)
        elif self.mode == "impact":
            if self.best is None or o["impact"] < self.best[0]:
                self.best = (o["impact"], forces.copy(), o)
        else:
            if o["impact"] <= self.impact_cap and (self.best is None or o["peak"] < self.best[0]):
                self.best = (o["peak"], forces.copy(), o)

    # -- one round --
    def rows(self) -> np.ndarray:
        """Forces (K+1, K) to simulate: the candidate, then its forward-difference perturbations."""
        h = self.s.fd_step
        x = self.cand
        step = np.where(x + h <= 1.0, h, -h)
        xs = np.repeat(x[None, :], self.k + 1, axis=0)
        xs[1 + np.arange(self.k), np.arange(self.k)] += step
        self._fd = step
        return xs * self.fmax

    def update(self, forces, out, offset):
        """Digest this problem's rows of a batched simulation, then plan the next candidate."""
        k = self.k
        self.evaluations += k + 1
        for j in range(k + 1):
            if j == 0 or self.fixed is None or not np.isfinite(self.fixed[j - 1]):   # a pin's perturbation breaks it
                self._offer(forces[j], out, offset + j)
        if self.mode != "feasible" and self.best_feasible is not None:
            # a candidate avoided the end-stop: the scenario is feasible after all
            self.stages.append({"stage": self.mode, "rounds": self.rounds, "converged": False,
                                "message": "found a schedule without end-stop contact"})
            self.mode = "feasible"
            self.best = self.best_feasible
            self._start_stage(self.best[1] / self.fmax)
            return
        fvec, con = self._fvec_con(out, offset)
        phi = self._phi(fvec, con)
        self.rounds += 1
        self.total_rounds += 1
        if self.base is None:
            accept = True
        else:
            actual = self.base[0] - phi
            accept = actual >= self.s.accept_ratio * self.pred
            ratio = actual / self.pred if self.pred > 0 else 0.0
            dnorm = float(np.abs(self.cand - self.x).max())
            if not accept:
                self.radius = 0.5 * dnorm
            elif ratio < 0.25:
                self.radius = 0.5 * dnorm
            elif ratio > 0.75 and dnorm >= 0.9 * self.radius:
                self.radius = min(2.0 * self.radius, self.s.tr_max)
        if accept:
            self.x = self.cand.copy()
            self.base = (phi, fvec, con)
            fi, ci = self._fvec_con(out, slice(offset + 1, offset + 1 + k))    # the k perturbations
            self.jac = (((fi - fvec) / self._fd[:, None]).T, None if con is None else (ci - con) / self._fd)
        if self.radius < self.s.tr_min:
            return self._finish_stage(True, "trust region below tr_min")
        if self.rounds >= self.s.max_rounds:
            return self._finish_stage(False, "max_rounds reached")
        d, pred_phi = self._lp_step()
        if d is None:
            return self._finish_stage(False, "LP failed")
        self.pred = self.base[0] - pred_phi
        if self.pred <= self.s.pred_tol * max(abs(self.base[0]), 1e-12):
            return self._finish_stage(True, "predicted decrease below pred_tol")
        self.cand = np.clip(self.x + d, 0.0, 1.0)

    def _lp_step(self):
        k = self.k
        phi, fvec, con = self.base
        gf, gc = self.jac
        top = float(fvec.max())
        sel = np.nonzero(fvec >= top - self.s.lp_window * max(abs(top), 1e-12))[0]
        # variables: d (k), z, v; a row per selected sample (g.d - z <= -f), and the constraint's (gc.d - v <= -con)
        m = len(sel)
        A = np.zeros((m + (con is not None), k + 2))
        A[:m, :k] = gf[sel]
        A[:m, k] = -1.0
        b = np.empty(len(A))
        b[:m] = -fvec[sel]
        if con is not None:
            A[m, :k] = gc
            A[m, k + 1] = -1.0
            b[m] = -con
        c = np.zeros(k + 2)
        c[k] = 1.0
        c[k + 1] = self.s.penalty if con is not None else 0.0
        r = self.radius
        lb = np.r_[np.maximum(-r, -self.x), -np.inf, 0.0]
        ub = np.r_[np.minimum(r, 1.0 - self.x), np.inf, np.inf if con is not None else 0.0]
        if self.fixed is not None:
            pinned = np.nonzero(np.isfinite(self.fixed))[0]
            lb[pinned] = ub[pinned] = 0.0
        res = solve_lp(c, A, b, lb, ub)
        if res is None:
            return None, None
        return res[0][:k], res[1]

    def result(self) -> dict:
        best = self.best if self.best is not None else self.best_feasible
        if best is None:        # pinned knots and no admissible candidate: the last accepted schedule
            return {"forces_N": self.x * self.fmax, "outcome": None, "feasible": False}
        peak, forces, o = best
        feasible = (not o["hit"]) and o["stroke"] <= self.limit
        return {"forces_N": forces, "outcome": o, "feasible": bool(feasible)}


#: Stroke limit of the systems simulated while optimising a feasible scenario: far beyond any stroke, so
#: the end-stop never engages and the peak stroke stays a smooth function of the schedule.  Until the
#: stroke passes the real limit the trajectory is the real one, step for step (the limit enters the
#: step only through the contact test), so a candidate whose free stroke stays within the real limit
#: is feasible and has exactly the peak it would have with the end-stop in place.
FREE_STROKE_LIMIT_M = 1.0e3


def _batch_model(params: SimParams, active, reps: int, dt: float) -> dyn.SimModel:
    idx = np.repeat(np.array([p.index for p in active]), reps)
    q = params.select(idx)
    free = np.repeat(np.array([p.mode == "feasible" for p in active]), reps)
    q = dataclasses.replace(q, stroke_limit_m=np.where(free, FREE_STROKE_LIMIT_M, q.stroke_limit_m))
    return dyn.build_model(q, dt)


def _constant_ideal(params: SimParams, settings: OracleSettings, dt: float) -> list[dict]:
    force, s, ok = full_stroke_constant_force(params, "mrea", iterations=settings.ci_iterations,
                                              horizon_s=settings.horizon_s, dt=dt)
    return [{"force": float(force[i]), "peak": float(s.peak_lumbar_N[i]), "stroke": float(s.stroke_max_m[i]),
             "hit": bool(s.end_stop_hit[i]), "impact": float(s.end_stop_impact_mps[i]),
             "feasible": bool(ok[i]) and float(s.stroke_max_m[i]) <= float(params.stroke_limit_m[i])}
            for i in range(params.n)]


def _better(problem: _Problem, o: dict, ref: dict) -> bool:
    """Whether outcome ``o`` is at least as good as ``ref`` by the problem's final criterion."""
    if problem.ci["feasible"]:
        return (not o["hit"]) and o["stroke"] <= problem.limit and o["peak"] <= ref["peak"]
    if (not o["hit"]) and o["stroke"] <= problem.limit:
        return True
    return o["impact"] < ref["impact"] or (o["impact"] == ref["impact"] and o["peak"] <= ref["peak"])


def _shaped_starts(params: SimParams, settings: OracleSettings, dt: float, name: str) -> np.ndarray:
    """Start schedule ``name`` (:data:`START_SHAPES`) of every system, (n, K) in newtons: its level bisected on
    [0, twice the MR limit] to the smallest that keeps the free stroke within ``stroke_limit - stroke_margin_m``
    (so it fits wherever the constant limit does)."""
    n = params.n
    shape, tk = START_SHAPES[name], knot_times(settings)
    fmax = np.asarray(params.mr_max_force_N, dtype=np.float64)
    model = dyn.build_model(dataclasses.replace(params, stroke_limit_m=np.full(n, FREE_STROKE_LIMIT_M)), dt)
    room = np.asarray(params.stroke_limit_m, dtype=np.float64) - settings.stroke_margin_m
    lo, hi = np.zeros(n), 2.0 * fmax
    for _ in range(settings.level_iterations):
        mid = 0.5 * (lo + hi)
        fits = _simulate(model, shape(tk, fmax, mid), settings.span_s, settings.horizon_s)["stroke"] <= room
        hi, lo = np.where(fits, mid, hi), np.where(fits, lo, mid)
    return shape(tk, fmax, hi)


def _rank(problem: _Problem, res: dict) -> tuple:
    """Sort key of a problem's result among a scenario's starts (lower is better): feasible first, then the
    peak (or the impact velocity, then the peak, where no start avoids the end-stop)."""
    o = res["outcome"]
    if o is None:
        return (2, math.inf, math.inf)
    if res["feasible"]:
        return (0, o["peak"], 0.0)
    return (1, o["impact"], o["peak"])


def run_rounds(problems: list, model_for, settings: OracleSettings, copies=None, combine=None, bar=None) -> None:
    """The optimiser's rounds for every problem in lockstep, until all are done: each round simulates every active
    problem's rows (:meth:`_Problem.rows`) in one batch, ``copies(p)`` times each (default once: one copy per
    candidate crash the problem's schedule is played on), on ``model_for(active)`` (built again only when the active
    set or a stage's mode changes), then feeds each problem its block, through ``combine(p, block)`` when given
    (several crashes made one outcome, :func:`crashseat_env.baselines.mpc_ce.solve_hedged`)."""
    model, model_ids = None, None
    while True:
        active = [p for p in problems if not p.done]
        if not active:
            break
        ids = tuple((p.index, p.mode == "feasible") for p in active)
        if ids != model_ids:
            model, model_ids = model_for(active), ids
        forces = [p.rows() for p in active]
        reps = [1 if copies is None else copies(p) for p in active]
        out = _simulate(model, np.concatenate([np.tile(f, (r, 1)) for f, r in zip(forces, reps)]),
                        settings.span_s, settings.horizon_s)
        at = 0
        for p, f, r in zip(active, forces, reps):
            size = r * len(f)
            if combine is None:
                p.update(f, out, at)
            else:
                p.update(f, combine(p, {key: v[at:at + size] for key, v in out.items()}), 0)
            at += size
        if bar is not None:
            bar.update(1)
            bar.set_postfix(active=sum(not p.done for p in problems))


def _solve_chunk(params: SimParams, settings: OracleSettings, dt: float, start, bar, fixed=None) -> list[dict]:
    n = params.n
    k = settings.knots
    ci = _constant_ideal(params, settings, dt)
    problems = [_Problem(i, params.select([i]), settings, ci[i]["force"], ci[i],
                         None if start is None else start[i], None if fixed is None else fixed[i]) for i in range(n)]
    names = ("given",) if start is not None else settings.start_names[:1]
    shaped = [i for i in range(n) if ci[i]["feasible"]] if start is None else []
    if shaped:          # every other start shape, for the scenarios constant-ideal keeps off the end-stop
        names = settings.start_names
        for name in names[1:]:
            forces0 = _shaped_starts(params.select(shaped), settings, dt, name)
            problems += [_Problem(i, params.select([i]), settings, ci[i]["force"], ci[i], forces0[j],
                                  None if fixed is None else fixed[i]) for j, i in enumerate(shaped)]
    starts_of = {i: [] for i in range(n)}
    for j, p in enumerate(problems):
        starts_of[p.index].append((names[0] if j < n else names[1 + (j - n) // len(shaped)], p))
    run_rounds(problems, lambda active: _batch_model(params, active, k + 1, dt), settings, bar=bar)
    # each scenario's best start; verification: its schedule once more, with the end-stop in place; constant-ideal
    # as the fallback
    chosen, start_peaks = [], []
    for i in range(n):
        ranked = [(_rank(p, p.result()), name, p) for name, p in starts_of[i]]
        start_peaks.append({name: (None if p.result()["outcome"] is None else p.result()["outcome"]["peak"])
                            for _, name, p in ranked})
        chosen.append(min(ranked, key=lambda r: r[0])[1:])
    best = np.array([p.result()["forces_N"] for _, p in chosen])
    ver = _simulate(dyn.build_model(params, dt), best, settings.span_s, settings.horizon_s)
    results = []
    tk = knot_times(settings)
    for start_name, p in chosen:
        i = p.index
        o = {"peak": float(ver["peak"][i]), "stroke": float(ver["stroke"][i]), "hit": bool(ver["hit"][i]),
             "impact": float(ver["impact"][i])}
        forces = best[i]
        fallback = p.fixed is None and not _better(p, o, ci[i])     # pinned knots: never the unpinned constant
        if fallback:
            forces = np.full(k, ci[i]["force"])
            o = {key: ci[i][key] for key in ("peak", "stroke", "hit", "impact")}
        feasible = (not o["hit"]) and o["stroke"] <= p.limit
        results.append({
            "scenario": params.scenario(i),
            "schedule": {"knot_times_s": tk.tolist(), "forces_N": [float(f) for f in forces],
                         "span_s": settings.span_s, "hold": "last knot value after span_s"},
            "peak_lumbar_N": o["peak"], "iarv_N": float(params.iarv_N[i]),
            "stroke_max_m": o["stroke"], "end_stop_hit": o["hit"], "end_stop_impact_mps": o["impact"],
            "feasible": bool(feasible),
            "constant_ideal_force_N": ci[i]["force"], "constant_ideal_peak_lumbar_N": ci[i]["peak"],
            "constant_ideal_feasible": ci[i]["feasible"],
            "constant_ideal_end_stop_impact_mps": ci[i]["impact"],
            "improvement_over_constant_ideal": 1.0 - o["peak"] / ci[i]["peak"],
            "settings": settings.as_dict(), "dt": float(dt), "method": METHOD,
            "method_version": METHOD_VERSION,
            "start": start_name, "start_peaks_N": start_peaks[i],
            "iterations": sum(q.total_rounds for _, q in starts_of[i]),
            "evaluations": sum(q.evaluations for _, q in starts_of[i]), "stages": p.stages,
            "converged": p.converged, "message": p.message, "fell_back_to_constant_ideal": bool(fallback),
            "from_cache": False,
        })
    return results


def solve_batch(params: SimParams, dt: float = dyn.DEFAULT_DT, settings: OracleSettings | None = None,
                progress: bool = False, start=None, chunk: int = 64, fixed=None, workers: int = 1,
                **overrides) -> list[dict]:
    """Optimise every system of ``params`` (one scenario each), up to ``chunk`` scenarios in lockstep
    (results do not depend on the chunking); one result dict each, as :func:`solve`.  ``overrides``
    are :class:`OracleSettings` fields; ``start`` optional (N, knots) starting schedules in newtons
    (default: the constant-ideal command); ``fixed`` optional (N, knots) forces in newtons pinning knots (NaN:
    free), for a causal planner whose elapsed commands are played (no fallback to constant-ideal then).
    ``workers`` > 1 solves the scenarios in that many spawned processes (:func:`_solve_in_processes`), each
    on one thread: the same results, since no scenario's depends on the others in its batch."""
    settings = dataclasses.replace(settings or OracleSettings(), **overrides)
    params = _as_mrea(params)
    n = params.n
    if start is not None:
        start = np.asarray(start, dtype=np.float64)
        if start.shape != (n, settings.knots):
            raise ValueError(f"start must have shape ({n}, {settings.knots}), got {start.shape}")
    if fixed is not None:
        fixed = np.asarray(fixed, dtype=np.float64)
        if fixed.shape != (n, settings.knots):
            raise ValueError(f"fixed must have shape ({n}, {settings.knots}), got {fixed.shape}")
    if not isinstance(chunk, (int, np.integer)) or chunk < 1:
        raise ValueError(f"chunk must be a positive integer, got {chunk!r}")
    workers = check_workers(workers)
    if workers > 1 and n > 1:
        return _solve_in_processes(params, dt, settings, progress, start, chunk, fixed, workers)
    bar = None
    if progress:        # a tqdm bar on a terminal, else a plain line every few seconds
        from crashseat_env.common.progress import progress_bar

        bar = progress_bar(desc=f"oracle: {n} scenario{'s' if n != 1 else ''}", unit="round", leave=False)
    t0 = time.perf_counter()
    results = []
    try:
        for lo in range(0, n, chunk):
            idx = np.arange(lo, min(n, lo + chunk))
            results += _solve_chunk(params.select(idx), settings, dt, None if start is None else start[idx], bar,
                                    None if fixed is None else fixed[idx])
    finally:
        if bar is not None:
            bar.close()
    elapsed = time.perf_counter() - t0
    for r in results:
        r["batch_seconds"] = elapsed
    return results


def check_workers(workers) -> int:
    """``workers`` as an int, or a ``ValueError`` naming it (a positive integer: the processes of a solve)."""
    if isinstance(workers, bool) or not isinstance(workers, (int, np.integer)) or workers < 1:
        raise ValueError(f"workers must be a positive integer, got {workers!r}")
    return int(workers)


def _one_thread() -> None:
    """A worker's initialiser: BLAS and OpenMP on one thread for the worker's life (the kernel is serial)."""
    from threadpoolctl import threadpool_limits

    global _WORKER_LIMITS
    _WORKER_LIMITS = threadpool_limits(1)


_WORKER_LIMITS = None


def _solve_in_processes(params: SimParams, dt: float, settings: OracleSettings, progress: bool, start, chunk: int,
                        fixed, workers: int) -> list[dict]:
    """:func:`solve_batch` of ``params`` split over ``workers`` spawned processes: every ``workers``-th scenario
    to one (neighbouring scenarios of a grid differ in effort), each part solved as :func:`solve_batch` solves
    it, the results put back in order.  ``batch_seconds`` is the whole solve's."""
    import concurrent.futures as cf
    import multiprocessing

    n = params.n
    parts = [np.arange(k, n, workers) for k in range(min(workers, n))]
    if progress:
        print(f"oracle: {n} scenarios in {len(parts)} processes ...", file=sys.stderr, flush=True)
    t0 = time.perf_counter()
    results: list = [None] * n
    with cf.ProcessPoolExecutor(len(parts), mp_context=multiprocessing.get_context("spawn"),
                                initializer=_one_thread) as pool:
        futures = {pool.submit(solve_batch, params.select(idx), dt, settings, False,
                               None if start is None else start[idx], chunk,
                               None if fixed is None else fixed[idx]): idx for idx in parts}
        for future in cf.as_completed(futures):
            for i, res in zip(futures[future], future.result()):
                results[i] = res
    elapsed = time.perf_counter() - t0
    for r in results:
        r["batch_seconds"] = elapsed
    return results


def solve(params: SimParams, dt: float = dyn.DEFAULT_DT, settings: OracleSettings | None = None,
          progress: bool = False, **overrides) -> dict:
    """The oracle schedule of one scenario (``params.n == 1``), computed (no cache).

    Returns a dict: ``schedule`` (``knot_times_s``, ``forces_N``, ``span_s``), ``peak_lumbar_N``,
    ``stroke_max_m``, ``end_stop_hit``, ``end_stop_impact_mps``, ``feasible``,
    ``constant_ideal_peak_lumbar_N`` (and the constant-ideal force, feasibility and impact),
    ``settings``, ``iterations`` (optimiser rounds), ``evaluations`` (simulated candidates),
    ``stages``, ``converged`` and ``message``.  All outcomes are those of the schedule simulated
    with the end-stop in place, as :func:`crashseat_env.evaluation.evaluate.run_policy` plays it.
    """
    if params.n != 1:
        raise ValueError(f"solve takes one system, got {params.n}; use solve_batch")
    return solve_batch(params, dt=dt, settings=settings, progress=progress, **overrides)[0]


def played_dt() -> float:
    """The control step ``crashseat score`` and ``crashseat evaluate`` play (run_policy's default), the one
    the shipped bounds are solved at."""
    import inspect

    from crashseat_env.evaluation.evaluate import run_policy

    return float(inspect.signature(run_policy).parameters["dt"].default)


def note_unshipped(shipped_dir, params: SimParams, settings: OracleSettings, dt: float) -> None:
    """Say, in one line on stderr, that scenarios of ``params`` (plain misses there, about to be solved) are
    scenarios ``shipped_dir`` ships whose entries do not serve this physics, method or settings; silent for
    scenarios it does not ship, and for settings or a ``dt`` other than the ones it ships (the defaults, the
    played step): a caller who chose those expects a solve."""
    try:
        if settings != OracleSettings() or float(dt) != played_dt():
            return
        index = json.loads((Path(shipped_dir) / SHIPPED_INDEX).read_text())
        known = {e["scenario_sha256"] for e in index["entries"].values()}
        n = sum(scenario_digest(params.select([i])) in known for i in range(params.n))
    except (OSError, ValueError, KeyError, TypeError, AttributeError):
        return
    if not n:
        return
    why, fingerprint = [], physics_fingerprint()
    if index.get("physics_fingerprint") != fingerprint:
        why.append(f"physics {str(index.get('physics_fingerprint'))[:12]} (this is {fingerprint[:12]})")
    shipped = index.get("settings") if isinstance(index.get("settings"), dict) else {}
    changed = [k for k, v in settings.as_dict().items() if shipped.get(k) != v]
    if changed:
        why.append("other oracle settings (" + ", ".join(changed) + ")")
    if index.get("dt") != float(dt):
        why.append(f"dt {index.get('dt')} s (this is {float(dt):g} s)")
    if index.get("method_version") != METHOD_VERSION:
        why.append(f"method version {index.get('method_version')} (this is {METHOD_VERSION})")
    reason = ("were made for " + ", ".join(why)) if why else "are missing"
    print(f"note: the shipped oracle bounds of {n} of these scenario{'s' if n != 1 else ''} {reason}; solving "
          f"{'them' if n != 1 else 'it'} into the cache ({SHIPPED_COMMAND} makes the shipped ones again)",
          file=sys.stderr)


def solve_cached(params: SimParams, dt: float = dyn.DEFAULT_DT, settings: OracleSettings | None = None,
                 cache_dir=None, progress: bool = False, chunk: int = 64, shipped_dir=SHIPPED_DIR,
                 workers: int = 1) -> list[dict]:
    """:func:`solve_batch` through the on-disk cache: every system of ``params`` is loaded from its file
    when the stored key matches (``from_cache = True``), from ``cache_dir`` or, on a plain miss there, from
    the read-only ``shipped_dir`` (``None``: none), and verified either way; the others are solved together
    (identical scenarios once, in ``workers`` processes) and written to ``cache_dir``, one chunk at a time."""
    settings = settings or OracleSettings()
    params = _as_mrea(params)
    cache_dir = Path(cache_dir) if cache_dir is not None else default_cache_dir()
    out: list = [None] * params.n
    keys, paths, todo = {}, {}, {}
    bad, where, unshipped = {}, {}, []
    for i in range(params.n):
        row = params.select([i])
        keys[i] = cache_key(row, settings, dt)
        paths[i] = where[i] = cache_path(cache_dir, row, settings, dt)
        hit, reason = _load_cached(paths[i], keys[i], settings)
        if hit is None and reason is None and shipped_dir is not None:   # a plain miss: the shipped entry, if any
            where[i] = Path(shipped_dir) / paths[i].name
            hit, reason = _load_cached(where[i], keys[i], settings)
            if hit is None and reason is None:
                unshipped.append(i)
        if reason is not None:
            bad[i] = reason
        if hit is None:
            todo.setdefault(keys[i], []).append(i)
        else:
            out[i] = hit
    hits = [i for i in range(params.n) if out[i] is not None]
    for i, reason in zip(hits, verify_cached(params.select(hits), [out[i] for i in hits], settings, dt)):
        if reason is not None:
            bad[i], out[i] = reason, None
            todo.setdefault(keys[i], []).append(i)
    for i, reason in bad.items():
        what = "oracle cache entry" if where[i] == paths[i] else "shipped oracle bound"
        warnings.warn(f"{what} {str(where[i])!r} failed its check ({reason}); recomputing it into the cache",
                      OracleCacheWarning, stacklevel=2)
    if unshipped:
        note_unshipped(shipped_dir, params.select(unshipped), settings, dt)
    first = [ids[0] for ids in todo.values()]
    for lo in range(0, len(first), chunk):
        part = first[lo:lo + chunk]
        solved = solve_batch(params.select(part), dt=dt, settings=settings, progress=progress, chunk=chunk,
                             workers=workers)
        for i, res in zip(part, solved):
            res["key"] = keys[i]
            res["physics_fingerprint"] = physics_fingerprint()
            res["content_sha256"] = content_digest(res)
            _atomic_write_json(paths[i], res)
            for j in todo[keys[i]]:
                out[j] = dict(res)
    return out


class Oracle(Policy):
    """The lower bound: per scenario, the optimised force schedule of :func:`solve` (cached on disk).

    ``reset`` loads every system's schedule from ``cache_dir`` (default :func:`default_cache_dir`) or
    the package's shipped bounds (``shipped_dir``, default :data:`SHIPPED_DIR`; ``None``: none),
    or computes the missing ones together (progress with ``progress``:
    :func:`crashseat_env.common.progress.progress_bar`; in ``workers`` processes, the same bounds); ``act`` returns
    each system's schedule at ``scenario.t_s``.  ``knots``, ``max_rounds`` and any other
    :class:`OracleSettings` field may be given as keywords.  After ``reset``, ``results`` holds one
    :func:`solve` dict per system (with ``from_cache``) and ``feasible`` their flags.
    """

    name = "oracle"
    absorber = "mrea"
    uses_scenario = True

    def __init__(self, cache_dir=None, knots: int | None = None, max_rounds: int | None = None,
                 progress: bool = True, settings: OracleSettings | None = None, shipped_dir=SHIPPED_DIR,
                 workers: int = 1, **setting_overrides):
        self.workers = check_workers(workers)
        kw = dict(setting_overrides)
        if knots is not None:
            kw["knots"] = knots
        if max_rounds is not None:
            kw["max_rounds"] = max_rounds
        self.settings = dataclasses.replace(settings or OracleSettings(), **kw)
        self.cache_dir = Path(cache_dir) if cache_dir is not None else default_cache_dir()
        self.progress = bool(progress)
        self.shipped_dir = Path(shipped_dir) if shipped_dir is not None else None
        self.results: list[dict] = []
        self._forces = None
        self.solve_calls = 0

    def reset(self, scenario: ScenarioView) -> None:
        self.results = solve_cached(scenario.params, dt=scenario.dt, settings=self.settings,
                                    cache_dir=self.cache_dir, progress=self.progress, shipped_dir=self.shipped_dir,
                                    workers=self.workers)
        self.solve_calls += sum(not r["from_cache"] for r in self.results)
        self._forces = np.array([r["schedule"]["forces_N"] for r in self.results], dtype=np.float64)

    @property
    def feasible(self) -> np.ndarray:
        return np.array([r["feasible"] for r in self.results], dtype=bool)

    def act(self, obs, scenario):
        if self._forces is None:
            raise RuntimeError("Oracle.act called before reset")
        t = np.asarray(scenario.t_s, dtype=np.float64)
        if t.shape != (self._forces.shape[0],):
            raise ValueError(f"Oracle was reset for {self._forces.shape[0]} systems, got times of shape {t.shape}")
        return schedule_force(self.settings.span_s, self._forces, t)
