"""Speed of the oracle bound (``python -m crashseat_env.bench.oracle``).

This module owns the oracle benchmark and the ``oracle`` section of ``docs/BENCHMARKS.md`` it writes (through
:func:`crashseat_env.common.io.write_section`; no hand-typed figure).  It measures, in one run, the seconds per
crash of :func:`crashseat_env.baselines.oracle.solve_batch` (the default settings: four starts, 33 knots) on the
48 validation crashes a training run selects by (``agents.selection.validation_grid`` of train.py's defaults),
solved from nothing (a cold cache: ``solve_batch`` neither reads nor writes one), with the schedule rollouts on
each simulator backend:

* ``numba``, the default: the compiled kernel's lean loop (``kernel.rollout_loads``);
* ``numpy``: the same optimiser with every rollout on the NumPy reference step (``rollout.rollout_loads(...,
  backend="numpy")``, substituted for this measurement only), the oracle as it ran before the compiled step.

Both backends give the same bounds bit for bit (tests/test_oracle_fast.py); the run checks it again on its own
crashes.  Each solve is timed whole, and the time inside ``scipy.optimize.linprog`` (the trust-region LPs, one per
scenario per round) beside it, so the section says what the rest of the time is.  The JIT is warmed on two crashes
first (its cost is the kernel section's).
"""
from __future__ import annotations

import argparse
import contextlib
import functools
import shlex
import sys
import time
from unittest import mock

import numpy as np

from crashseat_env.common.io import docs_folder

from .simulator import code_version, machine_info

SECTION = "oracle"
DEFAULT_CRASHES = 48
QUICK_CRASHES, QUICK_MAX_ROUNDS = 4, 5
BACKENDS = ("numba", "numpy")
#: the compiled step issue's target: seconds per crash at least this many times fewer than before the kernel
SPEEDUP_TARGET = 10.0


def _log(msg: str) -> None:
    print(msg, file=sys.stderr, flush=True)


def validation_params(n: int = DEFAULT_CRASHES):
    """The first ``n`` crashes of a training run's validation set (train.py's defaults) as MREA parameters."""
    from crashseat_env.agents.config import TrainConfig
    from crashseat_env.agents.selection import validation_grid
    from crashseat_env.physics.params import make_params

    grid = validation_grid(TrainConfig.from_flat().to_dict(), n=n)
    return make_params(occupant=[g["occupant"] for g in grid], equipment_kg=[g["equipment_kg"] for g in grid],
                       pulse=[g["pulse"] for g in grid], absorber="mrea")


@contextlib.contextmanager
def _rollouts_on(backend: str):
    """The oracle's rollouts (its schedules and the constant-ideal bisection) on ``backend``."""
    from crashseat_env.baselines import oracle
    from crashseat_env.physics import rollout

    if backend == "numba":
        yield
        return
    lean = functools.partial(rollout.rollout_loads, backend=backend)
    with mock.patch.object(oracle, "rollout_loads", lean), mock.patch.object(rollout, "rollout_loads", lean):
        yield


@contextlib.contextmanager
def _lp_timer(totals: dict):
    """Time every ``scipy.optimize.linprog`` call into ``totals`` (seconds and calls)."""
    import scipy.optimize

    real = scipy.optimize.linprog

    def timed(*args, **kwargs):
        t0 = time.perf_counter()
        try:
            return real(*args, **kwargs)
        finally:
            totals["lp_s"] += time.perf_counter() - t0
            totals["lp_calls"] += 1

    with mock.patch.object(scipy.optimize, "linprog", timed):
        yield


def measure(params, backend: str, **settings) -> dict:
    """One cold solve of every crash of ``params`` with the rollouts on ``backend``: seconds, LP seconds, bounds."""
    from crashseat_env.baselines import oracle

    totals = {"lp_s": 0.0, "lp_calls": 0}
    with _rollouts_on(backend), _lp_timer(totals):
        t0 = time.perf_counter()
        results = oracle.solve_batch(params, **settings)
        seconds = time.perf_counter() - t0
    return {"backend": backend, "crashes": params.n, "seconds": seconds, "seconds_per_crash": seconds / params.n,
            "lp_seconds": totals["lp_s"], "lp_calls": totals["lp_calls"],
            "rounds": int(sum(r["iterations"] for r in results)),
            "peaks_N": [float(r["peak_lumbar_N"]) for r in results]}


def run_benchmark(crashes: int = DEFAULT_CRASHES, max_rounds: int | None = None, command: str = "") -> dict:
    from crashseat_env.baselines import oracle

    settings = {} if max_rounds is None else {"max_rounds": max_rounds}
    params = validation_params(crashes)
    results = {"command": command, "date": time.strftime("%Y-%m-%dT%H:%M:%S%z"), "code": code_version(),
               "machine": machine_info(), "crashes": crashes, "settings": oracle.OracleSettings(**settings).as_dict(),
               "runs": []}
    _log("[oracle] warm-up: two crashes (the JIT) ...")
    oracle.solve_batch(params.select(np.arange(min(2, params.n))), max_rounds=2)
    for backend in BACKENDS:
        _log(f"[oracle] {crashes} crashes, rollouts on {backend} ...")
        r = measure(params, backend, **settings)
        _log(f"[oracle] {backend}: {r['seconds']:.1f} s, {r['seconds_per_crash']:.2f} s per crash, "
             f"LP {r['lp_seconds'] / r['seconds']:.0%}")
        results["runs"].append(r)
    peaks = [r["peaks_N"] for r in results["runs"]]
    results["same_bounds"] = all(p == peaks[0] for p in peaks)
    return results


def render_section(results: dict) -> str:
    runs = {r["backend"]: r for r in results["runs"]}
    m = results["machine"]
    s = results["settings"]
    L = ["## Oracle bound", "",
         "This section is written by `crashseat_env/bench/oracle.py`; do not edit it by hand. Rerun:", "", "```",
         results["command"] or "python -m crashseat_env.bench.oracle", "```", "",
         f"* Date: {results['date']}",
         f"* Machine: {m['platform']}; CPU: {m['cpu']}; {m['cpu_count']} CPU(s) visible; load average (1, 5, 15 "
         f"min) {m['load_average_at_start']} at start",
         f"* Code: commit {results['code']}; NumPy {m['numpy']}, SciPy {m['scipy']}",
         f"* `oracle.solve_batch` from nothing (no cache read or written) on the first {results['crashes']} crashes of "
         "a training run's validation set (train.py's defaults: Latin hypercube over the training ranges), one "
         f"batch; settings: {s['knots']} knots, starts {s['starts']}, at most {s['max_rounds']} rounds per stage, "
         f"{s['restarts']} restarts. The JIT was warmed first (its cost: the kernel section). One solve per backend, "
         "one after the other, in this run.",
         "", "| rollouts on | seconds | seconds per crash | optimiser rounds | LPs | time in the LPs |",
         "|---|---:|---:|---:|---:|---:|"]
    for b in BACKENDS:
        r = runs[b]
        L.append(f"| `{b}` | {r['seconds']:.1f} | {r['seconds_per_crash']:.2f} | {r['rounds']:,} | {r['lp_calls']:,} "
                 f"| {r['lp_seconds']:.1f} s ({r['lp_seconds'] / r['seconds']:.0%}) |")
    nb, npy = runs["numba"], runs["numpy"]
    ratio = npy["seconds"] / nb["seconds"]
    rest = {b: runs[b]["seconds"] - runs[b]["lp_seconds"] for b in BACKENDS}
    L += ["", f"The bounds of the two runs are {'identical, bit for bit' if results['same_bounds'] else 'NOT identical'}."
          f" The compiled rollouts make a solve {ratio:.2f}x faster; outside the LPs, {rest['numpy']:.1f} s against "
          f"{rest['numba']:.1f} s ({rest['numpy'] / rest['numba']:.2f}x). The LPs (`scipy.optimize.linprog`, HiGHS, "
          f"one per scenario and round: {nb['lp_seconds'] / nb['lp_calls'] * 1e3:.2f} ms each) take "
          f"{nb['lp_seconds'] / nb['seconds']:.0%} of the compiled run and are the same work on both.", "",
          f"Target: at least {SPEEDUP_TARGET:g}x fewer seconds per crash than before the compiled step. The code of "
          "that time is not in this run; its rollouts are the `numpy` row, so this run measures "
          f"{ratio:.2f}x: **MISSED** ({nb['seconds_per_crash']:.2f} s per crash against "
          f"{npy['seconds_per_crash']:.2f} s)." if ratio < SPEEDUP_TARGET else
          f"Target: at least {SPEEDUP_TARGET:g}x fewer seconds per crash than before the compiled step: {ratio:.2f}x "
          "against the `numpy` row: **met**."]
    return "\n".join(L) + "\n"


def main(argv=None) -> int:
    argv = list(sys.argv[1:] if argv is None else argv)
    ap = argparse.ArgumentParser(prog="python -m crashseat_env.bench.oracle", description=__doc__.split("\n")[0])
    ap.add_argument("--crashes", type=int, metavar="N", help=f"validation crashes solved (default {DEFAULT_CRASHES})")
    ap.add_argument("--docs", help="docs folder whose BENCHMARKS.md gets the oracle section (default: the checkout's "
                                   "docs/ from a source checkout; otherwise the section is printed)")
    ap.add_argument("--json", metavar="FILE", help="also write the measured numbers as JSON")
    ap.add_argument("--quick", action="store_true", help=f"{QUICK_CRASHES} crashes, at most {QUICK_MAX_ROUNDS} "
                                                         "rounds per stage (a smoke run: writes no document unless "
                                                         "--docs is given)")
    args = ap.parse_args(argv)
    if args.quick and args.crashes:
        ap.error(f"--quick fixes the crashes to {QUICK_CRASHES}; drop --crashes")
    if args.crashes is not None and args.crashes < 1:
        ap.error(f"--crashes must be a positive integer, got {args.crashes}")
    if args.json:
        from crashseat_env.common.io import check_output_path
        check_output_path(args.json)
    docs = docs_folder(args.docs, quick=args.quick)     # checked before the run
    results = run_benchmark(QUICK_CRASHES if args.quick else (args.crashes or DEFAULT_CRASHES),
                            QUICK_MAX_ROUNDS if args.quick else None,
                            shlex.join(["python", "-m", "crashseat_env.bench.oracle", *argv]))
    from .environment import emit_section
    emit_section(docs, SECTION, render_section(results), results, args.json)
    return 0


if __name__ == "__main__":
    sys.exit(main())
