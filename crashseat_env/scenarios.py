"""Which scenario each system of the environment runs in each episode, and its parameters, built in batches.

This module owns the scenario keys, the randomisation ranges and their validation, the draws (each a
counter-based hash of the system's seed, its episode number and the key, :mod:`crashseat_env.rng`, so that a
system's scenarios depend neither on the batch nor on when it resets), and :class:`ScenarioSampler`, which
turns the draws into :class:`~crashseat_env.params.SimParams` rows and their propagators.

Building a system's parameters and propagators costs a few hundred microseconds of Python and matrix
exponentials, far more than a step.  With randomisation on, one or two systems reset at almost every step, so
the sampler builds the *next* episode's scenario of many systems at once (``stage``) and an autoreset only
copies its rows into the model (:func:`crashseat_env.dynamics.update_systems` with ``source``).  The staged
rows are exactly the ones a build at reset time would give, so trajectories are unchanged.
"""
from __future__ import annotations

import math

import numpy as np

from . import dynamics as dyn
from . import rng
from .params import ABSORBER_NAMES, LEG_NAMES, make_params
from .pulses import FT, Pulse, make_pulse, triangle

#: Scenario keys: fixed by constructor argument, per episode through
#: ``reset(options=...)``, or drawn when listed in ``randomize``.
SCENARIO_KEYS = ("occupant", "equipment_kg", "seat_mass_kg", "pulse", "absorber", "leg", "mr_lag_s")
#: How a randomised value is drawn within its range (``randomize_sampling``).
RANDOMIZE_SAMPLINGS = ("uniform", "arcsine")
#: Default randomisation ranges (uniform), used by ``randomize=True``.
DEFAULT_RANDOMIZATION = {
    "occupant_mass_kg": (45.0, 110.0),
    "dv_ftps": (30.0, 50.0),
    "peak_g": (30.0, 51.0),
    "equipment_kg": (0.0, 20.0),
}
RANDOMIZABLE = ("occupant_mass_kg", "dv_ftps", "peak_g", "equipment_kg", "seat_mass_kg", "mr_lag_s")
#: Allowed range of each randomised quantity: (min, max, min excluded).
RANDOMIZE_LIMITS = {"occupant_mass_kg": (40.0, 130.0, False), "dv_ftps": (0.0, 100.0, True),
                    "peak_g": (0.0, 100.0, True), "equipment_kg": (0.0, 100.0, False),
                    "seat_mass_kg": (0.0, 200.0, True), "mr_lag_s": (0.0, 1.0, False)}   # params.UPPER_BOUNDS


def per_system(value, n: int, name: str) -> list:
    """A scalar applies to every system; a list/tuple/array must have one entry per system."""
    if isinstance(value, (list, tuple, np.ndarray)) and not (name == "pulse" and isinstance(value, tuple)):
        vals = list(value)
        if len(vals) != n:
            raise ValueError(f"{name} has {len(vals)} entries for {n} systems")
        return vals
    return [value] * n


def spec_key(spec: dict) -> tuple:
    """A comparable key of a scenario spec (pulses compared by their tables)."""
    out = []
    for k in SCENARIO_KEYS:
        v = spec[k]
        if isinstance(v, Pulse):
            v = ("pulse", v.name, v.table_dt_s, v.accel_mps2.tobytes())
        elif isinstance(v, dict):
            v = tuple(sorted(v.items()))
        out.append(v)
    return tuple(out)


def check_randomize(r) -> dict:
    """The randomisation ranges ``{key: (low, high)}`` of ``randomize`` (None / False: none; True: the
    defaults; a dict over :data:`RANDOMIZABLE`), or a ``ValueError`` naming the key and the value."""
    if r is None or r is False:
        return {}
    if r is True:
        return dict(DEFAULT_RANDOMIZATION)
    if not isinstance(r, dict):
        raise ValueError(f"randomize must be None, True or a dict of (low, high) ranges, got {r!r}")
    unknown = sorted(set(r) - set(RANDOMIZABLE))
    if unknown:
        raise ValueError(f"unknown randomize key(s) {unknown}; valid: {', '.join(RANDOMIZABLE)}")
    out = {}
    for k, v in r.items():
        try:
            lo, hi = (float(x) for x in v)
        except (TypeError, ValueError):
            raise ValueError(f"randomize[{k!r}] must be a (low, high) pair, got {v!r}") from None
        if not (math.isfinite(lo) and math.isfinite(hi)) or lo > hi:
            raise ValueError(f"randomize[{k!r}] must have finite low <= high, got {v!r}")
        vmin, vmax, strict = RANDOMIZE_LIMITS[k]
        if lo < vmin or hi > vmax or (strict and lo <= vmin):
            raise ValueError(f"randomize[{k!r}] must lie within {'(' if strict else '['}{vmin:g}, {vmax:g}], "
                             f"got {v!r}")
        out[k] = (lo, hi)
    return out


def draw(specs: list, seeds: np.ndarray, episodes: np.ndarray, randomize: dict, sampling: str) -> None:
    """Fill the randomised keys of ``specs`` (one per system, in place) from each system's own stream for
    its ``episodes``."""
    for k, key in enumerate(RANDOMIZABLE):
        if key not in randomize:
            continue
        lo, hi = randomize[key]
        u = rng.uniform(seeds, episodes, rng.STREAM_SCENARIO, k)
        if sampling == "arcsine":     # density 1 / (pi sqrt(x (1 - x))): more near both ends
            u = np.sin(0.5 * np.pi * u) ** 2
        vals = lo + (hi - lo) * u
        for j, s in enumerate(specs):
            v = float(vals[j])
            if key == "occupant_mass_kg":
                s["occupant"] = v
            elif key in ("dv_ftps", "peak_g"):
                s.setdefault("_pulse_draw", {})[key] = v
            else:
                s[key] = v
    for s in specs:
        pulse_draw = s.pop("_pulse_draw", None)
        if pulse_draw:
            base = make_pulse(s["pulse"])
            peak = pulse_draw.get("peak_g", base.peak_g)
            dv = pulse_draw.get("dv_ftps", base.dv_mps / FT) * FT
            s["pulse"] = triangle(peak_g=peak, dv_mps=dv, name=f"tri{peak:.0f}g{dv / FT:.0f}fps")


def params_for(specs: list):
    """The :class:`~crashseat_env.params.SimParams` of a list of scenario specs (one system each)."""
    pulses = [make_pulse(s["pulse"]) for s in specs]
    for s in specs:
        if s["absorber"] not in ABSORBER_NAMES:
            raise ValueError(f"unknown absorber {s['absorber']!r}; valid: {', '.join(ABSORBER_NAMES)}")
        if s["leg"] not in LEG_NAMES:
            raise ValueError(f"unknown leg {s['leg']!r}; valid: {', '.join(LEG_NAMES)}")
    return make_params(occupant=[s["occupant"] for s in specs], pulse=pulses,
                       absorber=[s["absorber"] for s in specs], equipment_kg=[s["equipment_kg"] for s in specs],
                       leg=[s["leg"] for s in specs], seat_mass_kg=[s["seat_mass_kg"] for s in specs],
                       mr_lag_s=[s["mr_lag_s"] for s in specs])


class ScenarioSampler:
    """The scenarios of N systems: their constructor scenarios, the ranges drawn from, and the staged
    parameters of each system's next episode.

    :meth:`prepare` chooses the scenarios of the systems that reset and returns what the model must take;
    autoresets with randomisation on are served from the stage, which :meth:`prepare` refills in batches of
    ``stage_batch`` systems (a system whose next episode is not staged yet is built at its reset, as before).
    """

    def __init__(self, base: list, randomize: dict, sampling: str, dt: float, stage_batch: int | None = None):
        n = len(base)
        # every pulse given by name, CSV path or dict is made once, here: a CSV is read once, not at every
        # reset (a file edited or deleted during a run changes nothing)
        made = {}
        for spec in base:
            pulse = spec["pulse"]
            if isinstance(pulse, str):
                if pulse not in made:
                    made[pulse] = make_pulse(pulse)
                spec["pulse"] = made[pulse]
            elif isinstance(pulse, dict):
                spec["pulse"] = make_pulse(pulse)
        self.base = base
        self.spec = [dict(b) for b in base]
        self.on_base = np.ones(n, dtype=bool)        # system's scenario is its constructor scenario
        self.randomize = randomize
        self.sampling = sampling
        self.dt = dt
        self.stage_batch = max(1, min(n, 64, n // 8)) if stage_batch is None else int(stage_batch)
        self._staged = {}            # system -> (seed, episode, ranges key, batch model, row in it, spec)
        self._waiting = []           # systems whose next episode is not staged yet
        self.staged_hits = 0         # autoresets served from the stage (for benchmarks and tests)

    def initial_params(self):
        return params_for([dict(s) for s in self.spec])

    def _ranges_key(self):
        return (tuple(sorted(self.randomize.items())), self.sampling)

    def _specs(self, idx, seeds, episodes, overrides: dict, randomize: dict) -> list:
        specs = []
        for i in idx:
            s = dict(self.base[i])
            for k, vals in overrides.items():
                s[k] = vals[i]
            specs.append(s)
        if randomize:
            draw(specs, seeds, episodes, randomize, self.sampling)
        return specs

    def stage(self, idx, seeds, episodes) -> None:
        """Build, in one batch, the randomised scenarios of systems ``idx`` for ``episodes`` (their next)."""
        idx = np.asarray(idx, dtype=np.intp)
        if not self.randomize or idx.size == 0:
            return
        specs = self._specs(idx, seeds, episodes, {}, self.randomize)
        batch = dyn.build_model(params_for(specs), self.dt)
        key = self._ranges_key()
        for j, i in enumerate(idx):
            self._staged[int(i)] = (int(seeds[j]), int(episodes[j]), key, batch, j, specs[j])

    def prepare(self, idx: np.ndarray, seeds: np.ndarray, episodes: np.ndarray, options: dict):
        """Choose the scenarios of systems ``idx`` (seeds and episode numbers per system) for the episode they
        start.  Returns the updates the model must take, a list of ``(rows, params, source, source_rows)``
        for :func:`~crashseat_env.dynamics.update_systems`: systems whose parameters change and either their
        new :class:`~crashseat_env.params.SimParams` (built now) or the staged batch model and their rows in
        it; empty when nothing changes."""
        n = len(self.base)
        randomize = self.randomize if options.get("randomize", True) else {}
        overrides = {k: per_system(options[k], n, k) for k in SCENARIO_KEYS if k in options}
        if not randomize and not overrides and self.on_base[idx].all():
            return []  # fixed scenarios: nothing to rebuild
        staged = {}
        if randomize and not overrides and randomize is self.randomize:
            key = self._ranges_key()
            for j, i in enumerate(idx):
                st = self._staged.pop(int(i), None)
                if st is not None and st[:3] == (int(seeds[j]), int(episodes[j]), key):
                    staged[j] = st
        fresh = [j for j in range(len(idx)) if j not in staged]
        specs = [None] * len(idx)
        if fresh:
            built = self._specs(idx[fresh], seeds[fresh], episodes[fresh], overrides, randomize)
            for j, s in zip(fresh, built):
                specs[j] = s
        for j, st in staged.items():
            specs[j] = st[5]
        changed = [j for j, i in enumerate(idx) if spec_key(specs[j]) != spec_key(self.spec[i])]
        self.on_base[idx] = [spec_key(specs[j]) == spec_key(self.base[i]) for j, i in enumerate(idx)]
        if randomize and not overrides:
            self._waiting.extend(int(i) for i in idx)
        for j in changed:
            self.spec[idx[j]] = specs[j]
        groups = []
        built = [j for j in changed if j not in staged]
        if built:
            groups.append((idx[built], params_for([specs[j] for j in built]), None, None))
        by_batch = {}
        for j in changed:
            if j in staged:
                by_batch.setdefault(id(staged[j][3]), []).append(j)
        for js in by_batch.values():
            groups.append((idx[js], None, staged[js[0]][3], [staged[j][4] for j in js]))
            self.staged_hits += len(js)
        return groups

    def refill(self, seeds_of, episodes_of) -> None:
        """Stage the next episode of the systems waiting for one, once a batch of them has gathered.
        ``seeds_of`` and ``episodes_of`` are the env's per-system seed and (current) episode arrays."""
        if len(self._waiting) < self.stage_batch:
            return
        idx = np.unique(np.array(self._waiting, dtype=np.intp))
        self._waiting = []
        self.stage(idx, seeds_of[idx], episodes_of[idx] + 1)

    def clear_stage(self) -> None:
        """Forget every staged scenario (the ranges or the seeds changed)."""
        self._staged.clear()
        self._waiting = []
