"""Speed of the compiled step against the NumPy reference (``python -m crashseat_env.bench.kernel``).

This module owns the kernel benchmark and the ``kernel`` section of ``docs/BENCHMARKS.md`` it writes (through
:func:`crashseat_env.common.io.write_section`; no hand-typed figure).  It measures, in one run:

* system-steps per second of ``dynamics.step`` (``backend="numpy"``) and ``kernel.step`` (``"numba"``) on the
  simulator benchmark's fixed-scenario batches (``bench.simulator.scenario_batch``: the passive set, and MREA
  systems at a constant 6 kN, many of which reach the end-stop, whose steps the kernel hands back to NumPy), the
  two backends' 250-step episodes interleaved round by round so that the machine's load falls on both alike;
  rates use the median episode (the best beside it), and the ratio, numba over numpy in speed, is the median over
  the rounds of each round's own ratio;
* the JIT's first-use cost: a fresh interpreter with an empty ``NUMBA_CACHE_DIR`` (cold: compile and write
  the cache) and a second one on the same folder (warm: load it), each timing ``import crashseat_env.physics.kernel``
  (Numba's own import included) and the first episode of a two-system model beyond a second one (an env's
  autoreset, its compiled row copy and restart, and 250 steps that reach the end-stop: every compiled function of
  the step and the reset runs, so each is compiled or loaded).
"""
from __future__ import annotations

import argparse
import json
import os
import shlex
import statistics
import subprocess
import sys
import tempfile
import time

import numpy as np

from crashseat_env.physics import dynamics as dyn
from crashseat_env.common.io import docs_folder

from .simulator import EPISODE_STEPS, MREA_COMMAND_N, code_version, machine_info, scenario_batch

SECTION = "kernel"
DEFAULT_SIZES = (256, 4096)
QUICK_SIZES = (64,)
QUICK_MIN_TIME_S = 0.3
MIN_ROUNDS = 3
MIN_TIME_S = 4.0                    # per (set, N): rounds of one episode per backend until this long
#: the compiled step issue's targets for the JIT's first use, with an empty disk cache and with it (s)
JIT_COLD_TARGET_S, JIT_WARM_TARGET_S = 10.0, 1.0
SETS = (("passive", "passive absorber", None), ("mrea_6kN", "MREA at 6 kN", MREA_COMMAND_N))

_JIT_PROBE = r"""
import json, time
t0 = time.perf_counter()
from crashseat_env.physics import dynamics as dyn, kernel
from crashseat_env.physics.rows import update_systems_from
t1 = time.perf_counter()
from crashseat_env.physics.params import make_params
m = dyn.build_model(make_params(occupant=["50M", "95M"], absorber=["mrea", "passive"]))
source = dyn.build_model(make_params(occupant="5F", absorber="passive"))
def episode():
    # an env's autoreset (a row copied from a built model, compiled; the state rows and first outputs of the
    # restarted system), then 250 steps at 0 N: both systems reach the end-stop (its sub-steps, its rows)
    update_systems_from(m, [([1], source, [0])], copy=kernel.ROW_COPY)
    s = dyn.initial_state(m)
    kernel.restart_rows(m, s, [1])
    for _ in range(250):
        s, _ = kernel.step(m, s, 0.0)
t2 = time.perf_counter()
episode()
t3 = time.perf_counter()
episode()
t4 = time.perf_counter()
print(json.dumps({"import_s": t1 - t0, "first_episode_s": t3 - t2, "second_episode_s": t4 - t3}))
"""


def _log(msg: str) -> None:
    print(msg, file=sys.stderr, flush=True)


def _episode(step, model, cmd) -> float:
    state = dyn.initial_state(model)
    t0 = time.perf_counter()
    for _ in range(EPISODE_STEPS):
        state, _ = step(model, state, cmd)
    return time.perf_counter() - t0


def measure_throughput(n: int, command_N, min_time_s: float = MIN_TIME_S) -> dict:
    """Median system-steps/s of each backend on one fixed-scenario batch, episodes interleaved."""
    from crashseat_env.physics import kernel

    absorber = "passive" if command_N is None else "mrea"
    params = scenario_batch(n, absorber)
    steps = {"numpy": dyn.step, "numba": kernel.step}
    models = {b: dyn.build_model(params) for b in steps}
    cmd = np.full(n, 0.0 if command_N is None else command_N)
    times = {b: [] for b in steps}
    for b, step in steps.items():               # warm-up: first steps, the hot arrays, the JIT
        _episode(step, models[b], cmd)
    start = time.perf_counter()
    while len(times["numpy"]) < MIN_ROUNDS or time.perf_counter() - start < min_time_s:
        for b, step in steps.items():
            times[b].append(_episode(step, models[b], cmd))
    rate = {b: n * EPISODE_STEPS / statistics.median(t) for b, t in times.items()}
    best = {b: n * EPISODE_STEPS / min(t) for b, t in times.items()}
    # each round's two episodes ran back to back, under much the same load: the median of their ratios
    ratio = statistics.median(a / b for a, b in zip(times["numpy"], times["numba"]))
    return {"n": n, "rounds": len(times["numpy"]), "numpy_system_steps_per_s": rate["numpy"],
            "numba_system_steps_per_s": rate["numba"], "numpy_best_system_steps_per_s": best["numpy"],
            "numba_best_system_steps_per_s": best["numba"], "ratio": ratio}


def measure_jit() -> dict:
    """The kernel's import and first-call seconds with an empty disk cache (cold) and then with it (warm)."""
    out = {}
    with tempfile.TemporaryDirectory(prefix="numba-cache-") as cache:
        env = {**os.environ, "NUMBA_CACHE_DIR": cache}
        for key in ("cold", "warm"):
            res = subprocess.run([sys.executable, "-c", _JIT_PROBE], env=env, capture_output=True, text=True,
                                 check=True, timeout=600)
            r = json.loads(res.stdout.strip().splitlines()[-1])
            r["first_call_s"] = r["first_episode_s"] - r["second_episode_s"]
            out[key] = r
    return out


def _m(x: float) -> str:
    return f"{x / 1e6:.2f} M"


def render_section(results: dict) -> str:
    m, jit = results["machine"], results["jit"]
    L = ["## Compiled step (Numba kernel) against the NumPy reference", "",
         "This section is written by `crashseat_env/bench/kernel.py`; do not edit it by hand. Rerun:", "",
         "```", results["command"], "```", "",
         f"* Date: {results['date']}",
         f"* Machine: {m['platform']}; CPU: {m['cpu']}; {m['cpu_count']} CPU(s) visible; load average "
         f"(1, 5, 15 min) {m['load_average_at_start']} at start",
         f"* Code: commit {results['code']}; NumPy {m['numpy']}, Numba {results['numba']}; the kernel runs on one "
         "thread",
         f"* Fixed-scenario batches of the simulator section, episodes of {EPISODE_STEPS} steps; the two backends' "
         "episodes interleaved round by round, rates from the median episode (best in brackets); the ratio is "
         "numba / numpy in speed, the median over the rounds of each round's ratio, measured in this one run",
         "* Equality: the kernel's outputs and states are bitwise those of `dynamics.step` (tests/test_kernel.py)",
         "", "| set | N | rounds | numpy system-steps/s | numba system-steps/s | numba / numpy |",
         "|---|---:|---:|---:|---:|---:|"]
    for key, label, _ in SETS:
        for r in results["throughput"][key]:
            L.append(f"| {label} | {r['n']} | {r['rounds']} | {_m(r['numpy_system_steps_per_s'])} "
                     f"({_m(r['numpy_best_system_steps_per_s'])}) | {_m(r['numba_system_steps_per_s'])} "
                     f"({_m(r['numba_best_system_steps_per_s'])}) | {r['ratio']:.2f} |")
    L += ["", "JIT (a fresh interpreter, a two-system model: its first episode's cost beyond a second episode, an "
          "env's autoreset (the compiled row copy and restart) and 250 steps reaching the end-stop, so that every "
          "compiled function of the step and the reset runs):", "",
          "| disk cache | import crashseat_env.physics.kernel (s) | first use (s) |", "|---|---:|---:|"]
    for key, label in (("cold", "cold (empty NUMBA_CACHE_DIR)"), ("warm", "warm (the same folder again)")):
        L.append(f"| {label} | {jit[key]['import_s']:.2f} | {jit[key]['first_call_s']:.2f} |")
    cold, warm = jit["cold"]["first_call_s"], jit["warm"]["first_call_s"]
    L += ["", f"Target: the JIT's warm-up at most {JIT_COLD_TARGET_S:g} s on first use (cold: {cold:.2f} s: "
          f"**{'met' if cold <= JIT_COLD_TARGET_S else 'MISSED'}**) and at most {JIT_WARM_TARGET_S:g} s when cached "
          f"(warm: {warm:.2f} s: **{'met' if warm <= JIT_WARM_TARGET_S else 'MISSED'}**)."]
    at = [r for r in results["throughput"]["passive"] if r["n"] == 4096]
    verdict = (f"passive, N = 4096: {_m(at[0]['numba_system_steps_per_s'])}: "
               f"**{'met' if at[0]['numba_system_steps_per_s'] >= 10e6 else 'missed'}**" if at else
               "N = 4096 not measured in this run")
    L += ["", f"Target: at least 10 M system-steps/s at N = 4096 on fixed scenarios; {verdict}. "
          "The kernel compiles the propagation, the "
          "Coulomb/stick solve, the device limit, the pulse, the energies, the end-stop sub-steps, the rows of the "
          "step cache, the held leg's arithmetic, the finiteness check and the outputs; the leg's arccos, arctan2 "
          "and expm1 (NumPy's), the sliding leg and the MR lag still run in NumPy (docs/MODEL.md, 'The compiled "
          "step')."]
    return "\n".join(L) + "\n"


def run_benchmark(sizes=DEFAULT_SIZES, min_time_s: float = MIN_TIME_S, command: str = "") -> dict:
    import numba

    machine = machine_info()
    results = {"command": command, "date": time.strftime("%Y-%m-%dT%H:%M:%S%z"), "code": code_version(),
               "machine": machine, "numba": numba.__version__, "sizes": list(sizes), "throughput": {}}
    _log("[jit] cold and warm disk cache ...")
    results["jit"] = measure_jit()
    _log(f"[jit] cold first call {results['jit']['cold']['first_call_s']:.2f} s, "
         f"warm {results['jit']['warm']['first_call_s']:.3f} s")
    for key, _, command_N in SETS:
        rows = []
        for n in sizes:
            r = measure_throughput(n, command_N, min_time_s)
            _log(f"[speed] {key:>8} N={n:<5} numpy {_m(r['numpy_system_steps_per_s'])}, numba "
                 f"{_m(r['numba_system_steps_per_s'])} system-steps/s: ratio {r['ratio']:.2f}")
            rows.append(r)
        results["throughput"][key] = rows
    return results


def main(argv=None) -> int:
    argv = list(sys.argv[1:] if argv is None else argv)
    ap = argparse.ArgumentParser(prog="python -m crashseat_env.bench.kernel", description=__doc__.split("\n")[0])
    ap.add_argument("--sizes", type=int, nargs="+", metavar="N", help=f"batch sizes (default {DEFAULT_SIZES})")
    ap.add_argument("--min-time", type=float, metavar="S", help=f"least timed seconds per row (default {MIN_TIME_S})")
    ap.add_argument("--docs", help="docs folder whose BENCHMARKS.md gets the kernel section (default: the checkout's "
                                   "docs/ from a source checkout; otherwise the section is printed)")
    ap.add_argument("--json", metavar="FILE", help="also write the measured numbers as JSON")
    ap.add_argument("--quick", action="store_true", help=f"N = {QUICK_SIZES[0]} only, short timing (a smoke run: "
                                                         "writes no document unless --docs is given)")
    args = ap.parse_args(argv)
    if args.quick and args.sizes:
        ap.error(f"--quick fixes the sizes to {QUICK_SIZES}; drop --sizes")
    if args.sizes and min(args.sizes) < 1:
        ap.error("--sizes must be positive")
    if args.min_time is not None and not args.min_time > 0:
        ap.error("--min-time must be positive")
    docs = docs_folder(args.docs, quick=args.quick)     # checked before the run
    sizes = QUICK_SIZES if args.quick else tuple(args.sizes or DEFAULT_SIZES)
    results = run_benchmark(sizes, args.min_time or (QUICK_MIN_TIME_S if args.quick else MIN_TIME_S),
                            shlex.join(["python", "-m", "crashseat_env.bench.kernel", *argv]))
    from .environment import emit_section
    emit_section(docs, SECTION, render_section(results), results, args.json)
    return 0


if __name__ == "__main__":
    sys.exit(main())
