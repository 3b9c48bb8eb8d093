"""Model selection for train.py: which of a run's periodic evaluations keeps ``best_model.zip``.

This module owns the validation set (scenarios drawn from the run's own
training ranges, none of them on the default grid or the held-out set that
docs/RESULTS.md scores) and the selection scores of every ``select_by``
mode.  It knows nothing of SB3: train.py plays the model on the scenarios
and hands the records here.

``select_by``:

* ``iarv``: on the default grid, mean peak lumbar / IARV plus one per end-stop hit.
* ``oracle``: on the default grid, the mean of peak / bound plus one for a hit.
* ``validation``: on the validation set, the mean of peak / bound plus one
  for a hit, plus the worst peak / bound, so the mean and the worst case of
  the training targets both count and the scored grids stay unseen.

:class:`Selector` keeps the best of a run's evaluations and bounds the wait for the oracle: an evaluation made
before the bound is solved (in a worker process, agents/prefetch.py) is held with a token (the adapter's saved
unit of the model as it was) and scored, in order, when the bound arrives, so the kept model is the one an
in-process solve would have kept.  Plain Python and NumPy; the SB3 callback of agents/callbacks.py drives it.
"""
from __future__ import annotations

from dataclasses import dataclass

import numpy as np

from crashseat_env.tasks.scenarios import RANDOMIZE_SAMPLINGS, range_fraction

SELECT_BY = ("iarv", "oracle", "validation")
#: The validation draw is the same for every run with the same ranges (it does not follow the run's seed),
#: so runs of different seeds are selected on the same scenarios.
VALIDATION_SEED = 20261215
#: The train.py config keys of the four ranges the validation set spans, in the order they are drawn.
VALIDATION_RANGES = ("occupant_mass_kg", "equipment_kg", "dv_ftps", "peak_g")


def validation_grid(config: dict, n: int | None = None, seed: int = VALIDATION_SEED,
                    sampling: str = "uniform") -> list[dict]:
    """``n`` scenarios (default ``config["validation_scenarios"]``) on a Latin hypercube over the run's
    occupant mass, equipment, velocity-change and peak-g ranges: every range is cut into ``n`` equal strata
    and each stratum is used once, so the edges of the training box are always represented.  With
    ``sampling="arcsine"`` each coordinate is mapped through the arcsine law (``sin(pi u / 2) ** 2``, as the
    env's ``range_sampling``): the strata crowd near both ends of every range, the corners of the box."""
    from crashseat_env.physics.pulses import FT, triangle

    n = int(config["validation_scenarios"] if n is None else n)
    if n < 1:
        raise ValueError(f"validation_scenarios must be a positive integer, got {n!r}")
    if sampling not in RANDOMIZE_SAMPLINGS:
        raise ValueError(f"sampling must be one of {RANDOMIZE_SAMPLINGS}, got {sampling!r}")
    rng = np.random.default_rng(seed)
    lo = np.array([config[k][0] for k in VALIDATION_RANGES], dtype=float)
    hi = np.array([config[k][1] for k in VALIDATION_RANGES], dtype=float)
    u = range_fraction(np.stack([(rng.permutation(n) + rng.random(n)) / n for _ in VALIDATION_RANGES], axis=1),
                       sampling)
    grid = []
    for mass_kg, equipment_kg, dv_ftps, peak_g in lo + u * (hi - lo):
        mass_kg, equipment_kg = round(float(mass_kg), 1), round(float(equipment_kg), 1)
        dv_ftps, peak_g = round(float(dv_ftps), 2), round(float(peak_g), 2)
        grid.append({"occupant": mass_kg, "equipment_kg": equipment_kg,
                     "pulse": triangle(peak_g=peak_g, dv_mps=dv_ftps * FT, name=f"tri{peak_g:g}g{dv_ftps:g}fps")})
    return grid


def selection_score(select_by: str, records: list[dict], bound_N: np.ndarray | None = None) -> dict:
    """The score (lower is better) of one evaluation and the figures it is made of.

    ``records`` are :func:`crashseat_env.evaluation.evaluate.run_policy` records; ``bound_N`` the oracle's peak lumbar
    load of each scenario (needed by ``oracle`` and ``validation``).
    """
    if select_by not in SELECT_BY:
        raise ValueError(f"select_by must be one of {', '.join(SELECT_BY)}, got {select_by!r}")
    iarv = float(np.mean([r["lumbar_iarv_ratio"] for r in records]))
    hit = np.array([r["end_stop_hit"] for r in records], dtype=float)
    out = {"mean_peak_over_iarv": iarv, "end_stop_hits": int(hit.sum())}
    if select_by == "iarv":
        out["score"] = iarv + float(hit.sum())          # an end-stop hit costs as much as a whole IARV
        return out
    if bound_N is None or len(bound_N) != len(records):
        raise ValueError(f"select_by {select_by!r} needs the bound of each of the {len(records)} scenarios")
    over = np.array([r["peak_lumbar_N"] for r in records]) / np.asarray(bound_N, dtype=float)
    out["mean_peak_over_bound"] = float(over.mean())
    out["worst_peak_over_bound"] = float(over.max())
    out["score"] = float(np.mean(over + hit)) + (float(over.max()) if select_by == "validation" else 0.0)
    return out


@dataclass(frozen=True)
class Verdict:
    """One scored evaluation: at ``num_timesteps``, its ``result`` (figures and ``score``), whether it is the best so
    far (``best``), the ``token`` it was held with (None: the live model) and whether it was scored ``late``."""

    num_timesteps: int
    result: dict
    best: bool
    select_by: str
    token: object = None
    late: bool = False

    @property
    def selection(self) -> dict:
        """What the best model's manifest and best_model.json record of how it was kept."""
        return {"score": self.result["score"], "num_timesteps": int(self.num_timesteps), "select_by": self.select_by}


class Selector:
    """The best of a run's evaluations by ``select_by`` (lowest score), from ``best`` (a resumed run's score).

    ``needs_bound``: the scores need the oracle bound of the scenarios (``oracle``, ``validation``; not ``iarv``,
    nor a ride-crash run, whose evaluations come scored).  Until :meth:`bound_arrived`, :meth:`records` of such a
    run return None and the evaluation is held (:meth:`hold`); :meth:`bound_arrived` scores the held ones in
    their order, so the verdicts are those of a run that had the bound from its start.
    """

    def __init__(self, select_by: str, best: float = float("inf"), needs_bound: bool | None = None):
        if select_by not in SELECT_BY:
            raise ValueError(f"select_by must be one of {', '.join(SELECT_BY)}, got {select_by!r}")
        self.select_by, self.best = select_by, float(best)
        self.needs_bound = select_by != "iarv" if needs_bound is None else bool(needs_bound)
        self.bound = None
        self.held: list[tuple[int, list[dict], object]] = []

    @property
    def waiting(self) -> bool:
        """Whether an evaluation's records cannot be scored yet (the bound has not arrived)."""
        return self.needs_bound and self.bound is None

    def scored(self, num_timesteps: int, result: dict, token=None, late: bool = False) -> Verdict:
        """The verdict on an evaluation already scored (``result["score"]``, lower is better)."""
        best = result["score"] < self.best
        if best:
            self.best = float(result["score"])
        return Verdict(int(num_timesteps), result, best, self.select_by, token, late)

    def records(self, num_timesteps: int, records: list[dict]) -> Verdict:
        """The verdict on an evaluation's :func:`crashseat_env.evaluation.evaluate.run_policy` records (``ValueError``
        while
        :attr:`waiting`: :meth:`hold` them)."""
        if self.waiting:
            raise ValueError(f"select_by {self.select_by!r} scores an evaluation with the oracle bound, which has "
                             "not arrived: hold it")
        return self.scored(num_timesteps, selection_score(self.select_by, records, self.bound))

    def hold(self, num_timesteps: int, records: list[dict], token) -> None:
        """Keep an evaluation made before the bound, with the ``token`` its verdict will carry."""
        self.held.append((int(num_timesteps), records, token))

    def bound_arrived(self, bound_N) -> list[Verdict]:
        """Take the oracle bound; the verdicts on the held evaluations, in the order they were made."""
        self.bound = np.asarray(bound_N, dtype=float)
        held, self.held = self.held, []
        return [self.scored(t, selection_score(self.select_by, recs, self.bound), token, late=True)
                for t, recs, token in held]
