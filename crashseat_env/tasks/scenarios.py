"""Which scenario each system of the environment runs in each episode, and its parameters, built in batches.

This module owns the scenario keys, the randomisation ranges and their validation, the draws (each a
counter-based hash of the system's seed, its episode number and the key, :mod:`crashseat_env.common.rng`, so that a
system's scenarios depend neither on the batch nor on when it resets), and :class:`ScenarioSampler`, which
turns the draws into :class:`~crashseat_env.physics.params.SimParams` rows and their propagators.

Building a system's parameters and propagators costs a few hundred microseconds of Python and matrix
exponentials, far more than a step.  With randomisation on, one or two systems reset at almost every step, so
the sampler builds the *next* episode's scenario of many systems at once (``stage``) and an autoreset only
copies its rows into the model (:func:`crashseat_env.physics.rows.update_systems` with ``source``).  The staged
rows are exactly the ones a build at reset time would give, so trajectories are unchanged.
"""
from __future__ import annotations

import math

import numpy as np

from crashseat_env.physics import dynamics as dyn
from crashseat_env.physics.rows import update_systems_from
from crashseat_env.common import rng
from crashseat_env.physics.params import ABSORBER_NAMES, LEG_NAMES, make_params
from crashseat_env.physics.pulses import FT, Pulse, make_pulse, stack_tables, triangle_tables

#: Scenario keys: fixed by constructor argument, per episode through
#: ``reset(options=...)``, or drawn when listed in ``randomize``.
SCENARIO_KEYS = ("occupant", "equipment_kg", "seat_mass_kg", "pulse", "absorber", "leg", "mr_lag_s")
#: How a randomised value is drawn within its range (``randomize_sampling``).
RANDOMIZE_SAMPLINGS = ("uniform", "arcsine")


def range_fraction(u, sampling: str = "uniform"):
    """Where in its range a value with uniform draw ``u`` in [0, 1) lies under ``sampling`` (one of
    :data:`RANDOMIZE_SAMPLINGS`): ``u`` itself, or for ``arcsine`` ``sin(pi u / 2) ** 2`` (density
    1 / (pi sqrt(x (1 - x))): more near both ends)."""
    if sampling not in RANDOMIZE_SAMPLINGS:
        raise ValueError(f"sampling must be one of {RANDOMIZE_SAMPLINGS}, got {sampling!r}")
    return np.sin(0.5 * np.pi * u) ** 2 if sampling == "arcsine" else u
#: Default randomisation ranges (uniform), used by ``randomize=True`` and as train.py's defaults (one place):
#: the scored pulses sit at least 3 ft/s and 3 g inside the pulse ranges.
DEFAULT_RANDOMIZATION = {
    "occupant_mass_kg": (45.0, 110.0),
    "dv_ftps": (27.0, 50.0),
    "peak_g": (27.0, 51.0),
    "equipment_kg": (0.0, 20.0),
}
RANDOMIZABLE = ("occupant_mass_kg", "dv_ftps", "peak_g", "equipment_kg", "seat_mass_kg", "mr_lag_s")
#: The scenario keys each randomised quantity is drawn into (a reset option for one of them would be replaced).
DRAWN_INTO = {"occupant": ("occupant_mass_kg",), "pulse": ("dv_ftps", "peak_g"), "equipment_kg": ("equipment_kg",),
              "seat_mass_kg": ("seat_mass_kg",), "mr_lag_s": ("mr_lag_s",)}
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
        pair = list(v) if isinstance(v, (list, tuple, np.ndarray)) else None
        if pair is None or len(pair) != 2 or not all(
                isinstance(x, (int, float, np.integer, np.floating)) and not isinstance(x, (bool, np.bool_))
                for x in pair):
            raise ValueError(f"randomize[{k!r}] must be a (low, high) pair of numbers, got {v!r}")
        lo, hi = float(pair[0]), float(pair[1])
        if not (math.isfinite(lo) and math.isfinite(hi)) or lo > hi:
            raise ValueError(f"randomize[{k!r}] must have finite low <= high, got {v!r}")
        vmin, vmax, strict = RANDOMIZE_LIMITS[k]
        if lo < vmin or hi > vmax or (strict and lo <= vmin):
            raise ValueError(f"randomize[{k!r}] must lie within {'(' if strict else '['}{vmin:g}, {vmax:g}], "
                             f"got {v!r}")
        out[k] = (lo, hi)
    return out


def draw(specs: list, seeds: np.ndarray, episodes: np.ndarray, randomize: dict, sampling: str,
         resolution: dict | None = None) -> dict | None:
    """Fill the randomised keys of ``specs`` (one per system, in place) from each system's own stream for
    its ``episodes``; the keys of ``resolution`` are rounded to its grid (and kept within their range).

    A drawn pulse is a triangle, set in its spec as a pulse dict (``make_pulse`` gives its :class:`Pulse`); the
    drawn pulses' episode fields (:func:`episode_fields` without ``mr_lag_s``) are returned, built as arrays for
    the whole batch, or None when no pulse is drawn."""
    drawn = {}
    counters = [k for k, key in enumerate(RANDOMIZABLE) if key in randomize]
    # every key's draws in one batch: each value the hash of its own (seed, episode, stream, counter)
    draws = rng.uniform(np.asarray(seeds)[None, :], np.asarray(episodes)[None, :], rng.STREAM_SCENARIO,
                        np.array(counters, dtype=np.uint64)[:, None]) if counters else None
    for row, k in enumerate(counters):
        key = RANDOMIZABLE[k]
        lo, hi = randomize[key]
        vals = lo + (hi - lo) * range_fraction(draws[row], sampling)
        step = (resolution or {}).get(key, 0.0)
        if step > 0:
            vals = np.clip(np.round(vals / step) * step, lo, hi)
        drawn[key] = vals
    for key, target in (("occupant_mass_kg", "occupant"), ("equipment_kg", "equipment_kg"),
                        ("seat_mass_kg", "seat_mass_kg"), ("mr_lag_s", "mr_lag_s")):
        if key in drawn:
            for spec, v in zip(specs, drawn[key].tolist()):
                spec[target] = v
    if "peak_g" not in drawn and "dv_ftps" not in drawn:
        return None
    if "peak_g" in drawn and "dv_ftps" in drawn:
        peak_g, dv_ftps = drawn["peak_g"], drawn["dv_ftps"]
    else:                           # the other one from each system's own pulse
        bases = [make_pulse(spec["pulse"]) for spec in specs]
        peak_g = drawn["peak_g"] if "peak_g" in drawn else np.array([b.peak_g for b in bases], dtype=float)
        dv_ftps = drawn["dv_ftps"] if "dv_ftps" in drawn else np.array([b.dv_mps / FT for b in bases], dtype=float)
    # triangle(peak_g=peak, dv_mps=dv) for the whole batch, without its checks: both positive by RANDOMIZE_LIMITS
    dv_mps = dv_ftps * FT
    table, table_dt_s, duration_s = triangle_tables(peak_g, dv_mps)
    names = [f"tri{g:.0f}g{v:.0f}fps" for g, v in zip(peak_g.tolist(), (dv_mps / FT).tolist())]
    for spec, name, g, v in zip(specs, names, peak_g.tolist(), dv_mps.tolist()):
        spec["pulse"] = {"shape": "triangle", "peak_g": g, "dv_mps": v, "name": name}
    return {"pulse_name": tuple(names), "pulse_table": table, "pulse_table_dt_s": table_dt_s,
            "pulse_dv_mps": dv_mps, "pulse_peak_g": peak_g, "pulse_duration_s": duration_s}


def params_for(specs: list, model_params: dict | None = None):
    """The :class:`~crashseat_env.physics.params.SimParams` of a list of scenario specs (one system each);
    ``model_params`` are further :func:`~crashseat_env.physics.params.make_params` arguments shared by every system (the
    ride task's
    suspension)."""
    pulses = [make_pulse(s["pulse"]) for s in specs]
    for s in specs:
        if s["absorber"] not in ABSORBER_NAMES:
            raise ValueError(f"unknown absorber {s['absorber']!r}; valid: {', '.join(ABSORBER_NAMES)}")
        if s["leg"] not in LEG_NAMES:
            raise ValueError(f"unknown leg {s['leg']!r}; valid: {', '.join(LEG_NAMES)}")
    return make_params(occupant=[s["occupant"] for s in specs], pulse=pulses,
                       absorber=[s["absorber"] for s in specs], equipment_kg=[s["equipment_kg"] for s in specs],
                       leg=[s["leg"] for s in specs], seat_mass_kg=[s["seat_mass_kg"] for s in specs],
                       mr_lag_s=[s["mr_lag_s"] for s in specs], **(model_params or {}))


#: Grid of the randomised quantities that shape the propagators (``randomize_resolution``): draws are rounded
#: to it, so that the systems of a training run share a finite set of built rows (:class:`ScenarioSampler`).
#: 0 draws the value continuously (every episode then builds its system).
DEFAULT_RANDOMIZE_RESOLUTION = {"occupant_mass_kg": 1.0, "equipment_kg": 1.0, "seat_mass_kg": 1.0}
#: Built rows kept by a sampler before it starts again from none (about 11 kB each).
LIBRARY_MAX_ROWS = 16384


def check_resolution(resolution) -> dict:
    """The grid ``{key: step}`` of ``randomize_resolution`` (None: the defaults; a dict over the keys of
    :data:`DEFAULT_RANDOMIZE_RESOLUTION`, each a step >= 0), or a ``ValueError`` naming the key and the value."""
    out = dict(DEFAULT_RANDOMIZE_RESOLUTION)
    if resolution is None:
        return out
    if not isinstance(resolution, dict):
        raise ValueError(f"randomize_resolution must be None or a dict of grid steps, got {resolution!r}")
    unknown = sorted(set(resolution) - set(out))
    if unknown:
        raise ValueError(f"unknown randomize_resolution key(s) {unknown}; valid: {', '.join(out)}")
    for k, v in resolution.items():
        try:
            step = float(v)
        except (TypeError, ValueError):
            raise ValueError(f"randomize_resolution[{k!r}] must be a number >= 0, got {v!r}") from None
        if not math.isfinite(step) or step < 0:
            raise ValueError(f"randomize_resolution[{k!r}] must be a finite number >= 0, got {v!r}")
        out[k] = step
    return out


def structure_key(spec: dict) -> tuple:
    """What of a scenario shapes its propagators: everything but the pulse and the MR lag
    (:data:`~crashseat_env.physics.rows.EPISODE_FIELDS`)."""
    return (spec["occupant"], spec["equipment_kg"], spec["seat_mass_kg"], spec["absorber"], spec["leg"])


def episode_fields(specs: list, pulses: dict | None = None) -> dict:
    """The per-episode parameters (:data:`~crashseat_env.physics.rows.EPISODE_FIELDS`) of scenario specs, stacked;
    ``pulses``, the pulse fields :func:`draw` returned for these specs, saves making their pulses again."""
    lag = []
    for s in specs:
        try:
            lag.append(float(s["mr_lag_s"]))
        except (TypeError, ValueError):
            raise ValueError(f"mr_lag_s must be a number, got {s['mr_lag_s']!r}") from None
    if pulses is not None:
        return {**pulses, "mr_lag_s": np.array(lag)}
    made = [make_pulse(s["pulse"]) for s in specs]
    table, dts = stack_tables(made)
    return {"pulse_name": tuple(p.name for p in made), "pulse_table": table, "pulse_table_dt_s": dts,
            "pulse_dv_mps": np.array([p.dv_mps for p in made]), "pulse_peak_g": np.array([p.peak_g for p in made]),
            "pulse_duration_s": np.array([p.duration_s for p in made]), "mr_lag_s": np.array(lag)}


class RowLibrary:
    """Built rows (parameters and propagators) shared by the systems of a sampler: one per
    :func:`structure_key`, built the first time a scenario needs it, in one batch with the others needed then,
    and kept in one model of growing capacity so that a reset copies its rows from it in one operation.
    ``generation`` changes when the library starts again from none (past :data:`LIBRARY_MAX_ROWS`)."""

    def __init__(self, dt: float, max_rows: int = LIBRARY_MAX_ROWS, model_params: dict | None = None):
        self.dt = dt
        self.model_params = model_params
        self.max_rows = max_rows
        self.model = None           # a SimModel whose first ``fill`` rows are the built ones
        self.fill = 0
        self.index = {}             # structure key -> row
        self.generation = 0
        self.builds = 0

    def rows(self, specs: list) -> np.ndarray:
        """The library row of each spec, building the missing ones in one batch."""
        keys = [structure_key(s) for s in specs]
        missing = {}
        for k, s in zip(keys, specs):
            if k not in self.index and k not in missing:
                missing[k] = s
        if missing:
            if self.fill + len(missing) > self.max_rows:
                self.model, self.fill, self.index = None, 0, {}
                self.generation += 1
                missing = dict(zip(keys, specs))
            self._append(dyn.build_model(params_for(list(missing.values()), self.model_params), self.dt))
            for r, k in enumerate(missing):
                self.index[k] = self.fill - len(missing) + r
            self.builds += len(missing)
        return np.array([self.index[k] for k in keys], dtype=np.intp)

    def _append(self, built) -> None:
        k = built.n
        if self.model is None or self.fill + k > self.model.n:
            capacity = max(64, 2 * (self.fill + k))
            # placeholder rows (copies of one built row: a single matrix exponential), then the old rows
            grown = dyn.build_model(built.params.select(np.zeros(capacity, dtype=np.intp)), self.dt)
            if self.fill:
                update_systems_from(grown, [(np.arange(self.fill), self.model, np.arange(self.fill))])
            self.model = grown
        update_systems_from(self.model, [(np.arange(self.fill, self.fill + k), built, np.arange(k))])
        self.fill += k


class ScenarioSampler:
    """The scenarios of N systems: their constructor scenarios, the ranges drawn from, the built rows they
    share, and the staged scenarios of each system's next episode.

    A system's row in the model is copied from a *library*: one built row (parameters and propagators) per
    :func:`structure_key`, built the first time a scenario needs it, in a batch with the others needed then;
    its pulse and MR lag are then set per episode.  With the draws on the grid of ``randomize_resolution``, a
    training run builds a few thousand rows once and afterwards only copies.  :meth:`prepare` chooses the
    scenarios of the systems that reset and returns what the model must take; autoresets with randomisation on
    are served from the stage, which :meth:`refill` fills in batches of ``stage_batch`` systems (a system whose
    next episode is not staged yet is drawn at its reset).  Either way, a row is bitwise the one a build of the
    scenario alone would give, so trajectories depend neither on the batch nor on when a system resets.
    """

    def __init__(self, base: list, randomize: dict, sampling: str, dt: float, stage_batch: int | None = None,
                 resolution: dict | None = None, model_params: dict | None = None):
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
        self.resolution = check_resolution(resolution)
        self.sampling = sampling
        self.dt = dt
        self.stage_batch = max(1, min(n, 64, n // 8)) if stage_batch is None else int(stage_batch)
        # the staged next episode of each system, one entry per system: its seed, episode (-2: none staged),
        # ranges key (an id of _ranges_key), library generation and row, and spec; its pulse and lag are row i of
        # ``_next``
        self._st_seed = np.zeros(n, dtype=np.uint64)
        self._st_episode = np.full(n, -2, dtype=np.int64)
        self._st_key = np.zeros(n, dtype=np.int64)
        self._st_gen = np.zeros(n, dtype=np.int64)
        self._st_row = np.zeros(n, dtype=np.intp)
        self._st_spec = [None] * n
        self._key_id = 0
        self._waiting = []           # systems whose next episode is not staged yet
        self.model_params = dict(model_params or {})    # make_params arguments shared by every system
        self.library = RowLibrary(dt, model_params=self.model_params)
        self._next = None            # the staged episodes' pulses and lags, one row per system
        self._last_key = None
        self.staged_hits = 0         # autoresets served from the stage (for benchmarks and tests)
        #: the row copy a task's episode preparation passes to ``update_systems_from`` (the env sets its
        #: backend's: :func:`crashseat_env.physics.rollout.row_copy`; None: NumPy's operations)
        self.row_copy = None

    def initial_params(self):
        return params_for([dict(s) for s in self.spec], self.model_params)

    def _ranges_key(self) -> int:
        """An id of the ranges, sampling and grid the draws come from (a new one when they change)."""
        key = (tuple(sorted(self.randomize.items())), self.sampling, tuple(sorted(self.resolution.items())))
        if key != self._last_key:
            self._last_key = key
            self._key_id += 1
        return self._key_id

    def _specs(self, idx, seeds, episodes, overrides: dict, randomize: dict) -> tuple[list, dict | None]:
        """The scenario specs of systems ``idx`` (their base, the ``overrides``, the ``randomize`` draws) and the
        drawn pulses' fields (:func:`draw`; None when no pulse is drawn)."""
        specs = []
        for i in idx:
            s = dict(self.base[i])
            for k, vals in overrides.items():
                s[k] = vals[i]
            specs.append(s)
        pulses = draw(specs, seeds, episodes, randomize, self.sampling, self.resolution) if randomize else None
        return specs, pulses

    def stage(self, idx, seeds, episodes) -> None:
        """Draw, in one batch, the randomised scenarios of systems ``idx`` for ``episodes`` (their next), and
        build the library rows they need."""
        idx = np.asarray(idx, dtype=np.intp)
        if not self.randomize or idx.size == 0:
            return
        specs, pulses = self._specs(idx, seeds, episodes, {}, self.randomize)
        rows = self.library.rows(specs)
        self._store_next(idx, episode_fields(specs, pulses))
        self._st_seed[idx] = seeds
        self._st_episode[idx] = episodes
        self._st_key[idx] = self._ranges_key()
        self._st_gen[idx] = self.library.generation
        self._st_row[idx] = rows
        for j, i in enumerate(idx.tolist()):
            self._st_spec[i] = specs[j]

    def _store_next(self, idx: np.ndarray, fields: dict) -> None:
        """Keep the staged episodes' pulses and lags in per-system rows (one update for all staged resets)."""
        n = len(self.base)
        nxt = self._next
        k = fields["pulse_table"].shape[1]
        if nxt is None:
            nxt = self._next = {"pulse_name": [""] * n, "pulse_table": np.zeros((n, k)),
                                **{name: np.zeros(n) for name in fields if name not in ("pulse_name", "pulse_table")}}
        elif k > nxt["pulse_table"].shape[1]:
            wide = np.zeros((n, k))
            wide[:, :nxt["pulse_table"].shape[1]] = nxt["pulse_table"]
            nxt["pulse_table"] = wide
        for name, values in fields.items():
            if name == "pulse_name":
                for i, v in zip(idx.tolist(), values):
                    nxt[name][i] = v
            elif name == "pulse_table":
                nxt[name][idx] = 0.0
                nxt[name][idx, :k] = values
            else:
                nxt[name][idx] = values

    def prepare(self, idx: np.ndarray, seeds: np.ndarray, episodes: np.ndarray, options: dict):
        """Choose the scenarios of systems ``idx`` (seeds and episode numbers per system) for the episode they
        start.  Returns ``(parts, episode)`` for :func:`~crashseat_env.physics.rows.update_systems_from`: the rows
        to copy from library models, ``(rows, source, source_rows)``, and the pulses and MR lags to set,
        ``(rows, fields, field_rows)``; both empty when nothing changes."""
        n = len(self.base)
        randomize = self.randomize if options.get("randomize", True) else {}
        overrides = {k: per_system(options[k], n, k) for k in SCENARIO_KEYS if k in options}
        clash = sorted(k for k in overrides if set(DRAWN_INTO.get(k, ())) & set(randomize))
        if clash:
            drawn = sorted({d for k in clash for d in DRAWN_INTO[k] if d in randomize})
            raise ValueError(f"reset option(s) {clash} would be replaced by the randomised {drawn}; pass "
                             "options={..., 'randomize': False} to set them for this reset, or change the ranges "
                             "with set_scenario_ranges(...)")
        if not randomize and not overrides and self.on_base[idx].all():
            return [], []  # fixed scenarios: nothing to rebuild
        staged = {}
        if randomize and not overrides and randomize is self.randomize:
            idx = np.asarray(idx, dtype=np.intp)
            hit = ((self._st_episode[idx] == episodes) & (self._st_seed[idx] == seeds)
                   & (self._st_key[idx] == self._ranges_key()))
            self._st_episode[idx] = -2      # taken (or out of date)
            gen = self.library.generation
            if hit.all() and (self._st_gen[idx] == gen).all():
                return self._take_staged(idx)
            for j in np.nonzero(hit)[0].tolist():
                i = int(idx[j])
                staged[j] = (None, None, None, self._st_spec[i], (int(self._st_gen[i]), int(self._st_row[i])),
                             self._next, i)
        # a staged row of an earlier library generation is drawn again (the draw is the same; its row is rebuilt)
        fresh = [j for j in range(len(idx)) if j not in staged or staged[j][4][0] != self.library.generation]
        specs, where = [None] * len(idx), [None] * len(idx)
        rows = np.empty(len(idx), dtype=np.intp)
        for j, st in staged.items():
            specs[j], rows[j], where[j] = st[3], st[4][1], (st[5], st[6])
        if fresh:
            built, pulses = self._specs(idx[fresh], seeds[fresh], episodes[fresh], overrides, randomize)
            fields = episode_fields(built, pulses)
            for r, (j, s) in enumerate(zip(fresh, built)):
                specs[j], where[j] = s, (fields, r)
            gen = self.library.generation
            rows[fresh] = self.library.rows(built)
            if self.library.generation != gen:      # the library started again: every row comes from it now
                rows[:] = self.library.rows(specs)
        self.staged_hits += len(staged) - sum(1 for j in fresh if j in staged)
        if randomize:
            self.on_base[idx] = False
        else:
            self.on_base[idx] = [spec_key(specs[j]) == spec_key(self.base[i]) for j, i in enumerate(idx)]
        if randomize and not overrides:
            self._waiting.extend(int(i) for i in idx)
        for j, i in enumerate(idx):
            self.spec[i] = specs[j]
        episode = {}
        for j in range(len(idx)):
            fields, fr = where[j]
            episode.setdefault(id(fields), (fields, [], []))
            episode[id(fields)][1].append(idx[j])
            episode[id(fields)][2].append(fr)
        return ([(np.asarray(idx, dtype=np.intp), self.library.model, rows)],
                [(np.array(ix, dtype=np.intp), fields, np.array(rs, dtype=np.intp))
                 for fields, ix, rs in episode.values()])

    def _take_staged(self, idx: np.ndarray) -> tuple[list, list]:
        """:meth:`prepare`'s result for systems ``idx`` whose next episodes are all staged (in the library's current
        generation): their library rows, and their pulses and lags, rows ``idx`` of the stage's fields."""
        rows = self._st_row[idx]
        self.staged_hits += idx.size
        self.on_base[idx] = False
        ix = idx.tolist()
        self._waiting.extend(ix)
        for i in ix:
            self.spec[i] = self._st_spec[i]
        return [(idx, self.library.model, rows)], [(idx, self._next, idx)]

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
        self._st_episode[:] = -2
        self._waiting = []
