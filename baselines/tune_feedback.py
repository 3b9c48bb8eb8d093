"""Tune the sensor-feedback yardsticks (:mod:`crashseat_env.baselines.feedback`):
``python -m crashseat_env.baselines.tune_feedback``.

Each law's parameters are searched on crashes drawn from the environment's randomisation ranges
(:data:`crashseat_env.tasks.scenarios.DEFAULT_RANDOMIZATION`: occupant mass, equipment, sink rate and peak g of a
triangular pulse), by a counter-based draw with a fixed seed, so the set is the same every run and none of its
crashes falls on the scored grids of docs/RESULTS.md.  The score of a parameter set is its mean peak lumbar load
over IARV plus its end-stop hit rate (each hit costs one IARV), the same kind of score as train.py's ``iarv``
model selection.  The search is a grid over each law's ranges (:data:`~crashseat_env.baselines.feedback.PARAMETERS`),
then two refinements around the best point with half the spacing each; every stage plays all its candidates on
all the crashes in one batch.  The result is written to ``feedback_tuned.json`` beside this module (``--out``
elsewhere).  ``--quick`` (a coarse grid on 8 crashes) is for tests.
"""
from __future__ import annotations

import argparse
import itertools
import json
import sys
import time

import numpy as np

from crashseat_env.common import rng
from crashseat_env.evaluation.evaluate import run_policy
from crashseat_env.common.io import atomic_write_text
from crashseat_env.physics.pulses import FT, triangle
from crashseat_env.tasks.scenarios import DEFAULT_RANDOMIZATION

from .feedback import NAMES, PARAMETERS, TUNED_FILE, FeedbackLaw

TUNING_SEED = 20261215
TUNING_CRASHES = 64


def tuning_crashes(count: int = TUNING_CRASHES, seed: int = TUNING_SEED) -> list[dict]:
    """``count`` crashes drawn uniformly from the default randomisation ranges (fixed seed, counter-based)."""
    idx = np.arange(count, dtype=np.uint64)
    seeds = np.full(count, seed, dtype=np.uint64)

    def draw(k, key):
        lo, hi = DEFAULT_RANDOMIZATION[key]
        return lo + (hi - lo) * rng.uniform(seeds, idx.astype(np.int64), rng.STREAM_SCENARIO, k)

    mass, dv, peak, eq = (draw(k, key) for k, key in
                          enumerate(("occupant_mass_kg", "dv_ftps", "peak_g", "equipment_kg")))
    return [{"occupant": float(mass[i]), "equipment_kg": float(eq[i]),
             "pulse": triangle(peak_g=float(peak[i]), dv_mps=float(dv[i]) * FT,
                               name=f"tune{peak[i]:.1f}g{dv[i]:.1f}fps")} for i in range(count)]


def score_candidates(law: str, candidates: list[dict], crashes: list[dict]) -> list[dict]:
    """Every candidate parameter set played on every crash in one batch; its score and figures."""
    keys = list(PARAMETERS[law])
    n_c, n_s = len(candidates), len(crashes)
    params = {k: np.repeat([c[k] for c in candidates], n_s) for k in keys}
    recs = run_policy(FeedbackLaw(law, **params), crashes * n_c)["records"]
    ratio = np.array([r["lumbar_iarv_ratio"] for r in recs]).reshape(n_c, n_s)
    hits = np.array([r["end_stop_hit"] for r in recs]).reshape(n_c, n_s)
    out = []
    for j, c in enumerate(candidates):
        out.append({"params": {k: float(c[k]) for k in keys}, "mean_iarv_ratio": float(ratio[j].mean()),
                    "worst_iarv_ratio": float(ratio[j].max()), "hit_rate": float(hits[j].mean()),
                    "score": float(ratio[j].mean() + hits[j].mean())})
    return out


def _grid(law: str, centre: dict | None, spacing: dict | None, points: int) -> tuple[list[dict], dict]:
    axes, new_spacing = {}, {}
    for key, (_, (lo, hi)) in PARAMETERS[law].items():
        if centre is None:
            axes[key] = np.linspace(lo, hi, points)
            new_spacing[key] = (hi - lo) / (points - 1)
        else:
            half = spacing[key]
            axes[key] = np.clip(centre[key] + np.linspace(-half, half, 5), lo, hi)
            new_spacing[key] = half / 2
    keys = list(axes)
    return [dict(zip(keys, vals)) for vals in itertools.product(*(np.unique(axes[k]) for k in keys))], new_spacing


def tune(quick: bool = False, log=print) -> dict:
    crashes = tuning_crashes(8 if quick else TUNING_CRASHES)
    points = 4 if quick else {1: 13, 2: 8, 3: 6}
    laws = {}
    for law in NAMES:
        t0 = time.perf_counter()
        dims = len(PARAMETERS[law])
        n = points if quick else points[dims]
        cands, spacing = _grid(law, None, None, n)
        best = min(score_candidates(law, cands, crashes), key=lambda r: r["score"])
        for _ in range(0 if quick else 2):
            cands, spacing = _grid(law, best["params"], spacing, n)
            best = min(score_candidates(law, cands, crashes) + [best], key=lambda r: r["score"])
        laws[law] = {**best, "tuning_s": time.perf_counter() - t0}
        log(f"{law:>22}: {best['params']}  mean/IARV {best['mean_iarv_ratio']:.3f}, worst "
            f"{best['worst_iarv_ratio']:.3f}, hit rate {best['hit_rate']:.3f} ({laws[law]['tuning_s']:.0f} s)")
    return {"crashes": {"count": len(crashes), "seed": TUNING_SEED, "ranges": DEFAULT_RANDOMIZATION},
            "score": "mean peak/IARV + end-stop hit rate", "quick": quick, "laws": laws}


def main(argv=None) -> int:
    ap = argparse.ArgumentParser(prog="python -m crashseat_env.baselines.tune_feedback",
                                 description=__doc__.split("\n")[0])
    ap.add_argument("--out", default=str(TUNED_FILE), help="file to write (default: the shipped feedback_tuned.json)")
    ap.add_argument("--quick", action="store_true", help="coarse grid on 8 crashes (seconds; for tests)")
    args = ap.parse_args(argv)
    return write_tuned(tune(quick=args.quick), "tune_feedback", args.out, TUNED_FILE, args.quick)


def staged_sweep(stages, score, resolved, log=print, width: int = 50, digits: int = 4) -> tuple[dict, list[dict]]:
    """A staged coordinate sweep (tune_mpc, tune_mpc_ce): for each ``(key, values)`` of ``stages`` in turn, every
    value on top of the best knots so far, scored by ``score(params) -> dict`` (with ``params``, ``score``,
    ``mean_iarv_ratio``, ``worst_iarv_ratio`` and ``hit_rate``), the lowest ``score`` kept; a knot set that
    ``resolved`` maps to one already played is not played again.  Returns the best result and every result played."""
    t0 = time.perf_counter()
    best_params, tried, best = {}, [], None
    for key, values in stages:
        results = []
        for v in values:
            params = {**best_params, key: v}
            hit = next((r for r in tried if resolved(r["params"]) == resolved(params)), None)
            r = hit or score(params)
            if hit is None:
                tried.append(r)
                oracle = (f"over the oracle {r['mean_oracle_ratio']:.{digits}f} / {r['worst_oracle_ratio']:.{digits}f}, "
                          if "mean_oracle_ratio" in r else "")
                log(f"{json.dumps(params):>{width}}: mean/IARV {r['mean_iarv_ratio']:.{digits}f}, worst "
                    f"{r['worst_iarv_ratio']:.{digits}f}, {oracle}hit rate {r['hit_rate']:.3f} "
                    f"({time.perf_counter() - t0:.0f} s)")
            results.append(r)
        best = min(results, key=lambda r: r["score"])
        best_params = dict(best["params"])
    return best, tried


def write_tuned(result: dict, tool: str, out, shipped, quick: bool, flags: str = "") -> int:
    """Write a tuning command's ``result`` (with the command that made it, its other ``flags`` included) to
    ``out``; 2 on a bad path."""
    result["command"] = f"python -m crashseat_env.baselines.{tool}" + (" --quick" if quick else "") + \
        (f" {flags}" if flags else "") + ("" if str(out) == str(shipped) else f" --out {out}")
    try:
        atomic_write_text(out, json.dumps(result, indent=2) + "\n")
    except ValueError as exc:
        print(f"{tool}: error: {exc}", file=sys.stderr)
        return 2
    print(f"wrote {out}")
    return 0


if __name__ == "__main__":
    sys.exit(main())
