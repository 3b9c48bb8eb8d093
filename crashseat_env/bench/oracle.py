"""Speed of the oracle bound (``python -m crashseat_env.bench.oracle``).

This module owns the oracle benchmark and the ``oracle`` section of ``docs/BENCHMARKS.md`` it writes (through
:func:`crashseat_env.common.io.write_section`; no hand-typed figure).  It measures, in one run, the seconds per
crash of :func:`crashseat_env.baselines.oracle.solve_batch` (the default settings: four starts, 33 knots) on the
48 validation crashes a training run selects by (``agents.selection.validation_grid`` of train.py's defaults),
solved from nothing (a cold cache: ``solve_batch`` neither reads nor writes one), in three configurations
(:data:`RUNS`: the schedule rollouts' simulator backend and the LPs' path):

* ``numba`` and ``highs-direct``, the default: the compiled kernel's lean loop (``kernel.rollout_loads``) and the
  LPs handed to SciPy's HiGHS directly (:mod:`crashseat_env.baselines.lp`);
* ``numba`` and ``linprog``: the LPs through ``scipy.optimize.linprog`` itself, as before the direct path;
* ``numpy`` and ``linprog``: every rollout on the NumPy reference step too (``rollout.rollout_loads(...,
  backend="numpy")``), the oracle as it ran before the compiled step.

On a machine with more than one CPU it also solves the crashes in as many spawned processes
(``solve_batch(..., workers=N)``, the default backend and LP path; the LPs are not timed there).

The substitutions hold for that measurement only.  Every run gives the same bounds bit for bit
(tests/test_oracle_fast.py, tests/test_oracle_lp.py); the run checks it again on its own crashes.  Each solve is
timed whole, and the time inside the LP solves (one per scenario per round) beside it, so the section says what
the rest of the time is.  The JIT is warmed on two crashes first (its cost is the kernel section's).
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
#: The measured configurations: (rollouts' simulator backend, LP path); the first is the default, the last the
#: oracle before the compiled step.
RUNS = (("numba", "highs-direct"), ("numba", "linprog"), ("numpy", "linprog"))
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
def _lps_on(path: str, totals: dict):
    """The oracle's LPs through ``path`` (``highs-direct``: :func:`crashseat_env.baselines.lp.solve_lp`'s
    default; ``linprog``: ``scipy.optimize.linprog`` itself), every solve timed into ``totals``."""
    from crashseat_env.baselines import lp, oracle

    def timed(c, A, b, lb, ub):
        t0 = time.perf_counter()
        try:
            return lp.solve_lp(c, A, b, lb, ub, direct=path == "highs-direct")
        finally:
            totals["lp_s"] += time.perf_counter() - t0
            totals["lp_calls"] += 1

    with mock.patch.object(oracle, "solve_lp", timed):
        yield


def measure(params, backend: str, lp_path: str = "highs-direct", **settings) -> dict:
    """One cold solve of every crash of ``params`` with the rollouts on ``backend`` and the LPs through
    ``lp_path``: seconds, LP seconds, bounds."""
    from crashseat_env.baselines import oracle

    totals = {"lp_s": 0.0, "lp_calls": 0}
    with _rollouts_on(backend), _lps_on(lp_path, totals):
        t0 = time.perf_counter()
        results = oracle.solve_batch(params, **settings)
        seconds = time.perf_counter() - t0
    return {"backend": backend, "lp_path": lp_path, "crashes": params.n, "seconds": seconds,
            "seconds_per_crash": seconds / params.n, "lp_seconds": totals["lp_s"], "lp_calls": totals["lp_calls"],
            "rounds": int(sum(r["iterations"] for r in results)),
            "peaks_N": [float(r["peak_lumbar_N"]) for r in results]}


def measure_processes(params, workers: int, **settings) -> dict:
    """One cold solve of every crash of ``params`` in ``workers`` processes (the default backend and LP path; the
    LPs are not timed there): seconds, bounds."""
    from crashseat_env.baselines import oracle

    t0 = time.perf_counter()
    results = oracle.solve_batch(params, workers=workers, **settings)
    seconds = time.perf_counter() - t0
    return {"workers": workers, "crashes": params.n, "seconds": seconds, "seconds_per_crash": seconds / params.n,
            "rounds": int(sum(r["iterations"] for r in results)),
            "peaks_N": [float(r["peak_lumbar_N"]) for r in results]}


def default_workers() -> int:
    """The processes of the multi-process row: every CPU this process may use."""
    import os

    return len(os.sched_getaffinity(0)) if hasattr(os, "sched_getaffinity") else (os.cpu_count() or 1)


def run_benchmark(crashes: int = DEFAULT_CRASHES, max_rounds: int | None = None, command: str = "") -> dict:
    from crashseat_env.baselines import lp, oracle

    settings = {} if max_rounds is None else {"max_rounds": max_rounds}
    params = validation_params(crashes)
    results = {"command": command, "date": time.strftime("%Y-%m-%dT%H:%M:%S%z"), "code": code_version(),
               "machine": machine_info(), "crashes": crashes, "settings": oracle.OracleSettings(**settings).as_dict(),
               "lp_backend": lp.backend(), "runs": []}
    _log("[oracle] warm-up: two crashes (the JIT) ...")
    oracle.solve_batch(params.select(np.arange(min(2, params.n))), max_rounds=2)
    for backend, lp_path in RUNS:
        _log(f"[oracle] {crashes} crashes, rollouts on {backend}, LPs through {lp_path} ...")
        r = measure(params, backend, lp_path, **settings)
        _log(f"[oracle] {backend} + {lp_path}: {r['seconds']:.1f} s, {r['seconds_per_crash']:.2f} s per crash, "
             f"LP {r['lp_seconds'] / r['seconds']:.0%}")
        results["runs"].append(r)
    workers = default_workers()
    if workers > 1:
        _log(f"[oracle] {crashes} crashes in {workers} processes ...")
        r = measure_processes(params, workers, **settings)
        _log(f"[oracle] {workers} processes: {r['seconds']:.1f} s, {r['seconds_per_crash']:.2f} s per crash")
        results["processes"] = r
    peaks = [r["peaks_N"] for r in results["runs"]] + ([results["processes"]["peaks_N"]] if workers > 1 else [])
    results["same_bounds"] = all(p == peaks[0] for p in peaks)
    return results


def render_section(results: dict) -> str:
    runs = {(r["backend"], r["lp_path"]): r for r in results["runs"]}
    m = results["machine"]
    s = results["settings"]
    L = ["## Oracle bound", "",
         "This section is written by `crashseat_env/bench/oracle.py`; do not edit it by hand. Rerun:", "", "```",
         results["command"] or "python -m crashseat_env.bench.oracle", "```", "",
         f"* Date: {results['date']}",
         f"* Machine: {m['platform']}; CPU: {m['cpu']}; {m['cpu_count']} CPU(s) visible; load average (1, 5, 15 "
         f"min) {m['load_average_at_start']} at start",
         f"* Code: commit {results['code']}; NumPy {m['numpy']}, SciPy {m['scipy']}; the LP solve's path in this "
         f"process: `{results['lp_backend']}` (`crashseat_env.baselines.lp.backend()`)",
         f"* `oracle.solve_batch` from nothing (no cache read or written) on the first {results['crashes']} crashes of "
         "a training run's validation set (train.py's defaults: Latin hypercube over the training ranges), one "
         f"batch; settings: {s['knots']} knots, starts {s['starts']}, at most {s['max_rounds']} rounds per stage, "
         f"{s['restarts']} restarts. The JIT was warmed first (its cost: the kernel section). One solve per "
         "configuration, one after the other, in this run: the rollouts' simulator backend, and the LPs handed to "
         "SciPy's HiGHS directly (`highs-direct`, the default) or through `scipy.optimize.linprog`.",
         "", "| rollouts on | LPs through | seconds | seconds per crash | optimiser rounds | LPs | time in the LPs "
         "| ms per LP |", "|---|---|---:|---:|---:|---:|---:|---:|"]
    for key in RUNS:
        r = runs[key]
        L.append(f"| `{key[0]}` | `{key[1]}` | {r['seconds']:.1f} | {r['seconds_per_crash']:.2f} | {r['rounds']:,} "
                 f"| {r['lp_calls']:,} | {r['lp_seconds']:.1f} s ({r['lp_seconds'] / r['seconds']:.0%}) "
                 f"| {r['lp_seconds'] / max(r['lp_calls'], 1) * 1e3:.2f} |")
    procs = results.get("processes")
    if procs:
        L.append(f"| `numba`, {procs['workers']} processes (`workers={procs['workers']}`) | `highs-direct` "
                 f"| {procs['seconds']:.1f} | {procs['seconds_per_crash']:.2f} | {procs['rounds']:,} | | | |")
    new, linprog, before = (runs[key] for key in RUNS)
    ratio = before["seconds"] / new["seconds"]
    rest = {key: runs[key]["seconds"] - runs[key]["lp_seconds"] for key in RUNS}
    L += ["", f"The bounds of the {len(RUNS) + bool(procs)} runs are "
          f"{'identical, bit for bit' if results['same_bounds'] else 'NOT identical'}. Against the oracle before the "
          f"compiled step (the `numpy` row) a solve in one process is {ratio:.2f}x faster: the compiled rollouts make "
          f"the time outside the LPs {rest[RUNS[2]] / rest[RUNS[1]]:.2f}x shorter ({rest[RUNS[1]]:.1f} s against "
          f"{rest[RUNS[2]]:.1f} s), and the direct path makes an LP "
          f"{(linprog['lp_seconds'] / linprog['lp_calls']) / (new['lp_seconds'] / new['lp_calls']):.2f}x faster "
          f"(the same HiGHS, options and model; `linprog`'s input checks, sparse conversion and per-call option "
          f"validation are what it skips). The LPs still take {new['lp_seconds'] / new['seconds']:.0%} of the "
          "default run: HiGHS's own solve of each dense LP (about 110 rows of 35 columns), with presolve, as "
          "`linprog` sets it; another solver or option would return another optimal vertex of these degenerate "
          "LPs and move the bounds."]
    if procs:
        L[-1] += (f" `oracle.solve_batch(..., workers={procs['workers']})` (also `Oracle(workers=...)` and "
                  f"`ship_bounds --workers`) spreads the crashes over {procs['workers']} spawned processes (crash i to "
                  f"process i mod {procs['workers']}) for the same bounds: {new['seconds'] / procs['seconds']:.2f}x the "
                  "one-process solve, start-up included.")
    L.append("")
    best = min([new] + ([procs] if procs else []), key=lambda r: r["seconds"])
    speedups = f"{ratio:.2f}x in one process" + (f", {before['seconds'] / procs['seconds']:.2f}x in "
                                                  f"{procs['workers']}" if procs else "")
    if before["seconds"] / best["seconds"] < SPEEDUP_TARGET:
        L.append(f"Target: at least {SPEEDUP_TARGET:g}x fewer seconds per crash than before the compiled step. The "
                 "code of that time is not in this run; its rollouts and LPs are the `numpy` row, so this run "
                 f"measures {speedups}: **MISSED** ({best['seconds_per_crash']:.2f} s per crash at best against "
                 f"{before['seconds_per_crash']:.2f} s).")
    else:
        L.append(f"Target: at least {SPEEDUP_TARGET:g}x fewer seconds per crash than before the compiled step: "
                 f"{speedups} against the `numpy` row: **met**.")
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
