"""Tune the causal reference (:mod:`crashseat_env.baselines.mpc_ce`): ``python -m crashseat_env.baselines.tune_mpc_ce``.

Every decision of ``mpc-ce`` is an optimiser run, so its knobs are chosen by a small documented sweep, never on
the scored grids: on the first :data:`TUNING_CRASHES` crashes of
:func:`crashseat_env.baselines.tune_feedback.tuning_crashes` (fixed-seed draws from the training randomisation
ranges, none on the scored grids), under the robust condition's sensor noise and MR lag (without noise the hedge
has nothing to hedge: only the best match is plausible), it tries the hedge (:data:`HEDGES`), then the planner's
stroke margin (:data:`MARGINS`) at the best hedge, then the first plan's start shapes (:data:`STARTS`), keeping at
each stage the value with the lowest score, the mean
peak lumbar load over IARV plus the end-stop hit rate (each hit costs one IARV), as for the other tuned laws.  The
result is written to ``mpc_ce_tuned.json`` beside this module (``--out`` elsewhere), which ``mpc-ce`` reads.
``--quick`` (2 crashes, the hedge only, fewer optimiser rounds) is for tests.  A full run took 4 minutes on two lightly
loaded cores before the regret hedge and the starts stage were added (see its ``tuning_s``).
"""
from __future__ import annotations

import argparse
import sys
import time

import numpy as np

from crashseat_env.evaluate import run_policy
from crashseat_env.suites import condition

from .mpc_ce import TUNED_FILE, MPCCE
from .tune_feedback import TUNING_SEED, staged_sweep, tuning_crashes, write_tuned

TUNING_CRASHES = 8
HEDGES = ("guard", "none", "regret")
MARGINS = (0.001, 0.003, 0.006)
#: The first plan's oracle start shapes: constant-ideal alone, or all four (crashseat_env.baselines.oracle.START_SHAPES).
STARTS = ("constant-ideal", "constant-ideal,hold-25ms,hold-45ms,spike-ramp")
#: The quick run's planner (a test of the command, not a tuning).
QUICK = dict(max_rounds=5, restarts=0, replan_rounds=2, replan_s=(0.01,))


def score(params: dict, crashes: list[dict], fixed: dict | None = None) -> dict:
    """One knob set played on every crash in one batch under the robust condition; its score and figures."""
    recs = run_policy(MPCCE(**{**params, **(fixed or {})}), crashes, env_kwargs=condition("robust"))["records"]
    ratio = np.array([r["lumbar_iarv_ratio"] for r in recs])
    hits = np.array([r["end_stop_hit"] for r in recs])
    return {"params": dict(params), "mean_iarv_ratio": float(ratio.mean()), "worst_iarv_ratio": float(ratio.max()),
            "hit_rate": float(hits.mean()), "score": float(ratio.mean() + hits.mean())}


def _resolved(params: dict) -> tuple:
    """What a knob set makes of the policy (its hedge, identification and planner settings)."""
    m = MPCCE(**params)
    return (m.hedge, m.plausible_chi2, m.dv_z, m.lags_s, m.equipment_kg, m.hold_N, m.replan_s, m.replan_rounds,
            m.settings)


def tune(quick: bool = False, log=print) -> dict:
    t0 = time.perf_counter()
    crashes = tuning_crashes(2 if quick else TUNING_CRASHES)
    stages = [("hedge", HEDGES)] + ([] if quick else [("stroke_margin_m", MARGINS), ("starts", STARTS)])
    fixed = QUICK if quick else None
    best, tried = staged_sweep(stages, lambda params: score(params, crashes, fixed), _resolved, log)
    best_params = dict(best["params"])
    return {"crashes": {"count": len(crashes), "seed": TUNING_SEED,
                        "from": "crashseat_env.baselines.tune_feedback.tuning_crashes"},
            "condition": "robust", "score": "mean peak/IARV + end-stop hit rate", "quick": quick,
            "params": best_params, "tuned": sorted(best_params),
            "mean_iarv_ratio": best["mean_iarv_ratio"], "worst_iarv_ratio": best["worst_iarv_ratio"],
            "hit_rate": best["hit_rate"], "score_value": best["score"], "sweep": tried,
            "tuning_s": time.perf_counter() - t0}


def main(argv=None) -> int:
    ap = argparse.ArgumentParser(prog="python -m crashseat_env.baselines.tune_mpc_ce",
                                 description=__doc__.split("\n")[0])
    ap.add_argument("--out", default=str(TUNED_FILE), help="file to write (default: the shipped mpc_ce_tuned.json)")
    ap.add_argument("--quick", action="store_true", help="2 crashes, the hedge only, a cheap planner (for tests)")
    args = ap.parse_args(argv)
    return write_tuned(tune(quick=args.quick), "tune_mpc_ce", args.out, TUNED_FILE, args.quick)


if __name__ == "__main__":
    sys.exit(main())
