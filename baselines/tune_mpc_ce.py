"""Tune the causal reference (:mod:`crashseat_env.baselines.mpc_ce`): ``python -m crashseat_env.baselines.tune_mpc_ce``.

Every decision of ``mpc-ce`` is an optimiser run, so its knobs are chosen by a small documented sweep, never on
the scored grids: on the first :data:`TUNING_CRASHES` (64) crashes of
:func:`crashseat_env.baselines.tune_feedback.tuning_crashes` (fixed-seed draws from the training randomisation
ranges, none on the scored grids), under the robust condition's sensor noise and MR lag (without noise the hedge
has nothing to hedge: only the best match is plausible), it tries the hedge (:data:`HEDGES`), then the planner's
stroke margin (:data:`MARGINS`) at the best hedge, then the first plan's start shapes (:data:`STARTS`), keeping at
each stage the value with the lowest score: the mean plus the worst peak lumbar load over the crash's lag-aware
oracle bound (the oracle played under the same condition) plus the end-stop hit rate, the learned policies'
selection score and the two figures issue 30's targets are stated in.  (Before the light hedge the score was the
mean peak over IARV plus the hit rate on 8 crashes, as for the other tuned laws: a figure blind to the worst crash,
whose hit rate could not tell two margins apart; on 16 crashes with this score one grazing end-stop hit, 1/16,
decided the starts stage; on 32, one hit of 32 did, and 64 crashes chose the same knobs at every stage, so 64 is
the default.)  The result is written to ``mpc_ce_tuned.json`` beside this module
(``--out`` elsewhere), which ``mpc-ce`` reads.  ``--quick`` (2 crashes, the hedge only, fewer optimiser rounds) is
for tests.  A full run's wall-clock is its ``tuning_s``.
"""
from __future__ import annotations

import argparse
import sys
import time

import numpy as np

from crashseat_env.evaluation.evaluate import run_policy
from crashseat_env.evaluation.suites import condition

from .mpc_ce import TUNED_FILE, MPCCE
from .tune_feedback import TUNING_SEED, staged_sweep, tuning_crashes, write_tuned

TUNING_CRASHES = 64
HEDGES = ("guard", "none", "regret", "light")
MARGINS = (0.001, 0.003, 0.006)
#: The first plan's oracle start shapes: constant-ideal alone, or all four
#: (crashseat_env.baselines.oracle.START_SHAPES).
STARTS = ("constant-ideal", "constant-ideal,hold-25ms,hold-45ms,spike-ramp")
#: The quick run's planner (a test of the command, not a tuning).
QUICK = dict(max_rounds=5, restarts=0, replan_rounds=2, replan_s=(0.01,))
#: The quick run's oracle rounds.
QUICK_ORACLE_ROUNDS = 5


def oracle_bounds(crashes: list[dict], quick: bool = False) -> np.ndarray:
    """The lag-aware oracle's peak lumbar load (N) of each crash under the robust condition (its MR lag; the oracle
    plans open loop, so the sensor noise does not reach it)."""
    from .oracle import Oracle

    oracle = Oracle(progress=False, **({"max_rounds": QUICK_ORACLE_ROUNDS, "restarts": 0} if quick else {}))
    recs = run_policy(oracle, crashes, env_kwargs=condition("robust"))["records"]
    return np.array([r["peak_lumbar_N"] for r in recs])


def score(params: dict, crashes: list[dict], bounds: np.ndarray, fixed: dict | None = None) -> dict:
    """One knob set played on every crash in one batch under the robust condition; its score (mean + worst peak
    over ``bounds`` + hit rate) and figures."""
    recs = run_policy(MPCCE(**{**params, **(fixed or {})}), crashes, env_kwargs=condition("robust"))["records"]
    ratio = np.array([r["lumbar_iarv_ratio"] for r in recs])
    over = np.array([r["peak_lumbar_N"] for r in recs]) / np.asarray(bounds, dtype=np.float64)
    hits = np.array([r["end_stop_hit"] for r in recs])
    return {"params": dict(params), "mean_iarv_ratio": float(ratio.mean()), "worst_iarv_ratio": float(ratio.max()),
            "mean_oracle_ratio": float(over.mean()), "worst_oracle_ratio": float(over.max()),
            "hit_rate": float(hits.mean()), "score": float(over.mean() + over.max() + hits.mean())}


def _resolved(params: dict) -> tuple:
    """What a knob set makes of the policy (its hedge, identification and planner settings)."""
    m = MPCCE(**params)
    return (m.hedge, m.plausible_chi2, m.dv_z, m.lags_s, m.equipment_kg, m.hold_N, m.replan_s, m.replan_rounds,
            m.settings)


def tune(quick: bool = False, log=print, count: int = TUNING_CRASHES) -> dict:
    t0 = time.perf_counter()
    crashes = tuning_crashes(2 if quick else count)
    stages = [("hedge", HEDGES)] + ([] if quick else [("stroke_margin_m", MARGINS), ("starts", STARTS)])
    fixed = QUICK if quick else None
    bounds = oracle_bounds(crashes, quick)
    best, tried = staged_sweep(stages, lambda params: score(params, crashes, bounds, fixed), _resolved, log)
    best_params = dict(best["params"])
    return {"crashes": {"count": len(crashes), "seed": TUNING_SEED,
                        "from": "crashseat_env.baselines.tune_feedback.tuning_crashes"},
            "condition": "robust", "score": "mean + worst peak / lag-aware oracle + end-stop hit rate", "quick": quick,
            "oracle_peak_lumbar_N": [float(b) for b in bounds],
            "params": best_params, "tuned": sorted(best_params),
            "mean_iarv_ratio": best["mean_iarv_ratio"], "worst_iarv_ratio": best["worst_iarv_ratio"],
            "mean_oracle_ratio": best["mean_oracle_ratio"], "worst_oracle_ratio": best["worst_oracle_ratio"],
            "hit_rate": best["hit_rate"], "score_value": best["score"], "sweep": tried,
            "tuning_s": time.perf_counter() - t0}


def main(argv=None) -> int:
    ap = argparse.ArgumentParser(prog="python -m crashseat_env.baselines.tune_mpc_ce",
                                 description=__doc__.split("\n")[0])
    ap.add_argument("--out", default=str(TUNED_FILE), help="file to write (default: the shipped mpc_ce_tuned.json)")
    ap.add_argument("--quick", action="store_true", help="2 crashes, the hedge only, a cheap planner (for tests)")
    ap.add_argument("--crashes", type=int, default=TUNING_CRASHES,
                    help=f"tuning crashes (default {TUNING_CRASHES}; --quick: 2)")
    args = ap.parse_args(argv)
    if args.crashes < 1:
        ap.error(f"--crashes must be at least 1, got {args.crashes}")
    flags = "" if args.quick or args.crashes == TUNING_CRASHES else f"--crashes {args.crashes}"
    return write_tuned(tune(quick=args.quick, count=args.crashes), "tune_mpc_ce", args.out, TUNED_FILE, args.quick,
                       flags)


if __name__ == "__main__":
    sys.exit(main())
