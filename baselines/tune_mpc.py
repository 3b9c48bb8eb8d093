"""Tune the model-predictive yardstick (:mod:`crashseat_env.baselines.mpc`):
``python -m crashseat_env.baselines.tune_mpc`` (``--timing`` prints its cost per decision per system).

The MPC costs far more per evaluation than a feedback law (every decision shoots some 150 force profiles per system
over the horizon), so its few parameters are chosen by a small documented sweep, not a grid search: on the first
:data:`TUNING_CRASHES` crashes of :func:`crashseat_env.baselines.tune_feedback.tuning_crashes` (the same fixed-seed
draws from the training randomisation ranges, none on the scored grids), it tries the stroke margin
(:data:`MARGINS`), then the end-stop penalty (:data:`PENALTIES`) at the best margin, then the pulse forecast
(:data:`FORECASTS`), then the equipment mass the internal model assumes on the thorax (:data:`EQUIPMENT_KG`: the
seat-pan weight cannot tell equipment from occupant), keeping at each stage the value with the lowest score, the mean
peak lumbar load over IARV
plus the end-stop hit rate (each hit costs one IARV), as for the feedback laws.  The horizon, planning step,
candidate set and observer are fixed design choices (docs/MODEL.md section 12), not tuned.  The result is written
to ``mpc_tuned.json`` beside this module (``--out`` elsewhere).  ``--quick`` (4 crashes, two margins) is for
tests.  A full run takes a few minutes on one core.
"""
from __future__ import annotations

import argparse
import sys
import time

import numpy as np

from crashseat_env.evaluation.evaluate import run_policy

from .mpc import MPC, PARAMETERS, TUNED_FILE, timing
from .tune_feedback import TUNING_SEED, staged_sweep, tuning_crashes, write_tuned

TUNING_CRASHES = 16
MARGINS = (0.003, 0.01, 0.02)
PENALTIES = (30.0, 100.0, 300.0)
FORECASTS = ("triangle", "hold")
EQUIPMENT_KG = (0.0, 10.0)


def score(params: dict, crashes: list[dict]) -> dict:
    """One parameter set played on every crash in one batch; its score and figures."""
    recs = run_policy(MPC(**params), crashes)["records"]
    ratio = np.array([r["lumbar_iarv_ratio"] for r in recs])
    hits = np.array([r["end_stop_hit"] for r in recs])
    return {"params": dict(params), "mean_iarv_ratio": float(ratio.mean()), "worst_iarv_ratio": float(ratio.max()),
            "hit_rate": float(hits.mean()), "score": float(ratio.mean() + hits.mean())}


def tune(quick: bool = False, log=print) -> dict:
    t0 = time.perf_counter()
    crashes = tuning_crashes(4 if quick else TUNING_CRASHES)
    stages = [("margin_m", MARGINS[:2] if quick else MARGINS)]
    if not quick:
        stages += [("penalty", PENALTIES), ("forecast", FORECASTS), ("equipment_kg", EQUIPMENT_KG)]
    best, tried = staged_sweep(stages, lambda params: score(params, crashes),
                               lambda params: MPC(**params).params, log, width=70, digits=3)
    best_params = dict(best["params"])
    defaults = {k: d for k, (d, _) in PARAMETERS.items()}
    final = MPC(**best_params).params
    return {"crashes": {"count": len(crashes), "seed": TUNING_SEED,
                        "from": "crashseat_env.baselines.tune_feedback.tuning_crashes"},
            "score": "mean peak/IARV + end-stop hit rate", "quick": quick,
            "params": {k: (list(v) if isinstance(v, tuple) else v) for k, v in final.items()},
            "tuned": sorted(best_params), "defaults": defaults,
            "mean_iarv_ratio": best["mean_iarv_ratio"], "worst_iarv_ratio": best["worst_iarv_ratio"],
            "hit_rate": best["hit_rate"], "score_value": best["score"], "sweep": tried,
            "tuning_s": time.perf_counter() - t0}


def print_timing(log=print, batch=(1, 24)) -> dict:
    from crashseat_env.physics import dynamics as dyn

    res = timing(batch=batch)
    for n, r in res.items():
        log(f"mpc, batch of {n:>3}: {1e3 * r['mean_s_per_decision_per_system']:.3f} ms per decision per system "
            f"(worst {1e3 * r['worst_s_per_decision_per_system']:.3f} ms; {1e3 * r['mean_s_per_decision']:.1f} ms "
            f"per decision of the batch); control period {1e3 * dyn.DEFAULT_DT:g} ms")
    return res


def main(argv=None) -> int:
    ap = argparse.ArgumentParser(prog="python -m crashseat_env.baselines.tune_mpc", description=__doc__.split("\n")[0])
    ap.add_argument("--out", default=str(TUNED_FILE), help="file to write (default: the shipped mpc_tuned.json)")
    ap.add_argument("--quick", action="store_true", help="4 crashes, two margins (for tests)")
    ap.add_argument("--timing", action="store_true",
                    help="only measure the shipped MPC's computation time per decision per system (writes nothing)")
    args = ap.parse_args(argv)
    if args.timing:
        try:
            print_timing()
        except ValueError as exc:
            print(f"tune_mpc: error: {exc}", file=sys.stderr)
            return 2
        return 0
    return write_tuned(tune(quick=args.quick), "tune_mpc", args.out, TUNED_FILE, args.quick)


if __name__ == "__main__":
    sys.exit(main())
