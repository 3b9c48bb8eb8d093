"""Speed and accuracy benchmark of the vectorised simulator (``python -m crashseat_env.bench.simulator``).

This module owns the benchmark command and everything it writes:
``docs/BENCHMARKS.md`` (written whole from the measurements, no hand-typed
figure), ``docs/figures/batch_scaling.png`` and, with ``--json``, the raw
numbers.  It only calls the public pieces of ``crashseat_env``
(``make_params``, ``build_model``, ``initial_state``, ``step``, ``rollout``,
``solve_reference``); it changes nothing there.  Every episode takes the simulator's default step,
:data:`crashseat_env.physics.rollout.DEFAULT_BACKEND` (the compiled kernel), named in the document; the kernel
section (``crashseat_env.bench.kernel``) sets it against the NumPy reference.

What it measures:

* Speed: for each batch size N, a batch cycling over the 3 occupant presets
  x the named pulses, once with the passive absorber and once with MREA
  systems at a constant 6 kN command (many of which reach the end-stop and so
  take the slower fine-substep path).  ``build_model`` is timed on its own;
  then full 250-step episodes of ``step`` are repeated for at least
  ``min_time_s`` after a warm-up episode, which also counts the systems and
  steps that touch the end-stop.
* Accuracy: the 12 passive scenarios (3 presets x 4 pulses) against the SciPy
  Radau reference (rtol 1e-9): relative error of the peak lumbar load,
  absolute error of the maximum stroke, and the Radau wall time per episode.
"""
from __future__ import annotations

import argparse
import datetime as _dt
import json
import os
import platform
import shlex
import statistics
import subprocess
import sys
import time
from pathlib import Path

import numpy as np
import scipy

from crashseat_env.physics import dynamics as dyn
from crashseat_env.common.io import docs_folder
from crashseat_env.physics.params import PRESET_NAMES, make_params
from crashseat_env.physics.reference import solve_reference
from crashseat_env.physics.rollout import DEFAULT_BACKEND, rollout, step_function

PULSES = ("paper", "sled", "severe", "far27")
QUICK_PULSES = ("paper",)
QUICK_SIZES = (1, 64)
DEFAULT_SIZES = (1, 64, 1024, 4096, 8192)   # 8192: the batch-last step can be cheapest per system there
DT_S = 1e-3
EPISODE_STEPS = 250                  # 0.25 s at dt = 1 ms
MREA_COMMAND_N = 6.0e3
MIN_TIME_S = 1.5                     # timed episodes per (set, N), at least this long
QUICK_MIN_TIME_S = 0.25
BUILD_TIME_S = 0.3                   # build_model is repeated for this long (3 to 50 builds), best kept
BUILD_REPEATS_MIN, BUILD_REPEATS_MAX = 3, 50

TARGET_STEPS_PER_S = 3.0e6
TARGET_LUMBAR_REL = 0.005            # peak lumbar within 0.5 % of Radau
TARGET_STROKE_M = 1.0e-3             # max stroke within 1 mm of Radau

SETS = (
    {"key": "passive", "label": "passive absorber", "absorber": "passive", "command_N": None},
    {"key": "mrea_6kN", "label": "MREA at 6 kN", "absorber": "mrea", "command_N": MREA_COMMAND_N},
)


def _log(msg: str) -> None:
    print(msg, file=sys.stderr, flush=True)


# ------------------------------------------------------------------ speed ---
def scenario_batch(n: int, absorber: str, pulses=PULSES):
    """A batch of ``n`` systems cycling over (preset, pulse) pairs, one absorber for all."""
    combos = [(occ, pulse) for occ in PRESET_NAMES for pulse in pulses]
    chosen = [combos[i % len(combos)] for i in range(n)]
    return make_params(occupant=[c[0] for c in chosen], pulse=[c[1] for c in chosen], absorber=absorber)


#: the step every episode here takes (the default backend)
BACKEND = DEFAULT_BACKEND


def _run_episode(model, cmd):
    step = step_function(BACKEND)
    state = dyn.initial_state(model)
    for _ in range(EPISODE_STEPS):
        state, _ = step(model, state, cmd)
    return state


def _end_stop_census(model, cmd) -> dict:
    """One untimed episode (also the warm-up) counting end-stop systems and steps.

    A step is an end-stop step when the seat is beyond the stroke limit at its
    start or its end (close to the test by which ``step`` leaves its one-matrix
    path, which looks at the free step's end).  Steps that stay on the stop throughout take the single engaged
    step; the others (entering, leaving, bouncing) take FINE_SUBSTEPS sub-steps.
    """
    limit = model.params.stroke_limit_m
    step = step_function(BACKEND)
    state = dyn.initial_state(model)
    hit = np.zeros(model.n, dtype=bool)
    engaged = fine = 0
    for _ in range(EPISODE_STEPS):
        before = -state.x[:, dyn.SEAT] > limit
        state, out = step(model, state, cmd)
        after = -state.x[:, dyn.SEAT] > limit
        engaged += int(np.count_nonzero(before & after))
        fine += int(np.count_nonzero(before ^ after))
        hit |= (out.end_stop_N > 0) | (out.end_stop_impact_mps > 0)
    total = model.n * EPISODE_STEPS
    return {"end_stop_system_fraction": float(hit.mean()),
            "engaged_step_fraction": engaged / total,
            "fine_step_fraction": fine / total}


def measure_speed(n: int, spec: dict, pulses=PULSES, min_time_s: float = MIN_TIME_S) -> dict:
    """Build and episode timings of one batch size for one row set of :data:`SETS`."""
    t0 = time.perf_counter()
    params = scenario_batch(n, spec["absorber"], pulses)
    params_s = time.perf_counter() - t0
    build_times = []
    build_start = time.perf_counter()
    while len(build_times) < BUILD_REPEATS_MIN or (
            len(build_times) < BUILD_REPEATS_MAX and time.perf_counter() - build_start < BUILD_TIME_S):
        t0 = time.perf_counter()
        model = dyn.build_model(params, DT_S)
        build_times.append(time.perf_counter() - t0)
    cmd = np.full(n, 0.0 if spec["command_N"] is None else spec["command_N"])

    census = _end_stop_census(model, cmd)       # doubles as the warm-up episode
    episodes = []
    start = time.perf_counter()
    while not episodes or time.perf_counter() - start < min_time_s:
        t0 = time.perf_counter()
        _run_episode(model, cmd)
        episodes.append(time.perf_counter() - t0)

    median = statistics.median(episodes)
    best = min(episodes)
    steps = n * EPISODE_STEPS
    return {
        "set": spec["key"], "n": n,
        "make_params_s": params_s,
        "build_s": min(build_times),
        "build_repeats": len(build_times),
        "episodes": len(episodes),
        "timed_s": float(sum(episodes)),
        "episode_median_s": median,
        "episode_best_s": best,
        "system_steps_per_s": steps / median,
        "system_steps_per_s_best": steps / best,
        "us_per_system_step": median / steps * 1e6,
        **census,
    }


# --------------------------------------------------------------- accuracy ---
def measure_accuracy(pulses=PULSES) -> dict:
    """Default integrator against the Radau reference on the passive preset x pulse scenarios."""
    params = scenario_batch(len(PRESET_NAMES) * len(pulses), "passive", pulses)
    result = rollout(params, horizon_s=EPISODE_STEPS * DT_S, dt=DT_S, backend=BACKEND)
    summary = result.summary
    rows = []
    for i in range(params.n):
        t0 = time.perf_counter()
        ref = solve_reference(result.model, i, t_end=EPISODE_STEPS * DT_S)
        radau_s = time.perf_counter() - t0
        peak = float(summary.peak_lumbar_N[i])
        stroke = float(summary.stroke_max_m[i])
        rows.append({
            "occupant": params.occupant_label[i], "pulse": params.pulse_name[i],
            "peak_lumbar_N": peak, "ref_peak_lumbar_N": ref.peak_lumbar_N,
            "lumbar_rel_err": (peak - ref.peak_lumbar_N) / ref.peak_lumbar_N,
            "stroke_max_m": stroke, "ref_stroke_max_m": ref.stroke_max_m,
            "stroke_err_m": stroke - ref.stroke_max_m,
            "end_stop_hit": bool(summary.end_stop_hit[i]),
            "radau_s": radau_s, "radau_nfev": int(ref.nfev),
        })
    lumbar_max = max(abs(r["lumbar_rel_err"]) for r in rows)
    stroke_max = max(abs(r["stroke_err_m"]) for r in rows)
    radau = [r["radau_s"] for r in rows]
    return {
        "rows": rows,
        "max_abs_lumbar_rel_err": lumbar_max,
        "max_abs_stroke_err_m": stroke_max,
        "radau_s_mean": statistics.fmean(radau),
        "radau_s_min": min(radau),
        "radau_s_max": max(radau),
        "meets_target": lumbar_max <= TARGET_LUMBAR_REL and stroke_max <= TARGET_STROKE_M,
    }


# ------------------------------------------------------------------ output ---
def _load_average():
    try:
        return [round(x, 2) for x in os.getloadavg()]
    except OSError:
        return None


def code_version() -> str:
    """Commit of the checkout and whether ``crashseat_env`` has uncommitted changes."""
    root = Path(__file__).resolve().parents[2]
    try:
        def git(*args):
            return subprocess.run(["git", "-C", str(root), *args], capture_output=True, text=True,
                                  check=True, timeout=10).stdout.strip()
        commit = git("rev-parse", "--short", "HEAD")
        dirty = bool(git("status", "--porcelain", "--", "crashseat_env"))
    except (OSError, subprocess.SubprocessError):
        return "unknown (not a git checkout)"
    return f"{commit}" + (" with uncommitted changes in crashseat_env/" if dirty else "")


def machine_info() -> dict:
    cpu = platform.processor() or ""
    try:
        with open("/proc/cpuinfo") as fh:
            cpu = next((line.split(":", 1)[1].strip() for line in fh if line.startswith("model name")), cpu)
    except OSError:
        pass
    return {"platform": platform.platform(), "cpu": cpu or "unknown", "cpu_count": os.cpu_count(),
            "python": platform.python_version(), "numpy": np.__version__, "scipy": scipy.__version__,
            "load_average_at_start": _load_average()}


def plot_scaling(speed: dict, out_png: str | os.PathLike, machine: dict, backend: str = BACKEND) -> None:
    """Log-log plot of the per-system cost against batch size, one line per row set."""
    import matplotlib
    matplotlib.use("Agg")
    import matplotlib.pyplot as plt

    fig, ax = plt.subplots(figsize=(6.4, 4.4), dpi=120)
    styles = {"passive": ("o-", "C0"), "mrea_6kN": ("s-", "C3")}
    for spec in SETS:
        rows = speed[spec["key"]]
        ns = [r["n"] for r in rows]
        cost = [r["us_per_system_step"] for r in rows]
        marker, colour = styles[spec["key"]]
        ax.plot(ns, cost, marker, color=colour, label=spec["label"])
        # MREA labels above right of the points, passive ones below left, clear of both lines
        above = spec["command_N"] is not None
        for n, c in zip(ns, cost):
            ax.annotate(f"{c:.3g}", (n, c), textcoords="offset points", xytext=(6, 4) if above else (-6, -5),
                        ha="left" if above else "right", va="bottom" if above else "top", fontsize=8, color=colour,
                        bbox={"boxstyle": "round,pad=0.15", "fc": "white", "ec": "none", "alpha": 0.85})
    target_us = 1e6 / TARGET_STEPS_PER_S
    ax.axhline(target_us, color="0.4", ls="--", lw=1)
    ax.annotate(f"target {TARGET_STEPS_PER_S / 1e6:g} M system-steps/s ({target_us:.2g} us)",
                (0.02, target_us), xycoords=("axes fraction", "data"), xytext=(0, 3),
                textcoords="offset points", fontsize=8, color="0.3")
    ax.set_xlim(0.4, max(r["n"] for rows in speed.values() for r in rows) * 2.5)
    ax.set_xscale("log")
    ax.set_yscale("log")
    all_cost = [r["us_per_system_step"] for rows in speed.values() for r in rows]
    ax.set_ylim(min(min(all_cost), target_us) / 2.0, max(all_cost) * 2.0)
    ax.set_xlabel("batch size N (systems)")
    ax.set_ylabel("cost per system-step (us)")
    ax.set_title(f"crashseat step ({backend} backend): per-system cost vs batch size\n"
                 f"dt = {DT_S * 1e3:g} ms, {EPISODE_STEPS}-step episodes, {machine['cpu_count']} CPU(s), "
                 f"median episode", fontsize=10)
    ax.grid(True, which="both", alpha=0.3)
    ax.legend()
    fig.tight_layout()
    Path(out_png).parent.mkdir(parents=True, exist_ok=True)
    fig.savefig(out_png)
    plt.close(fig)


def _msps(x: float) -> str:
    return f"{x / 1e6:.3g} M"


def _speed_table(rows: list[dict], baseline: dict | None) -> list[str]:
    head = ("| N | make_params (ms) | build_model (ms) | episodes timed | median episode (ms) "
            "| system-steps/s (median) | system-steps/s (best) | us per system-step "
            "| systems hitting end-stop | steps on end-stop (engaged / fine) |")
    sep = "|---:" * 10 + "|"
    if baseline is not None:
        head += " cost vs passive |"
        sep += "---:|"
    lines = [head, sep]
    for r in rows:
        line = (f"| {r['n']} | {r['make_params_s'] * 1e3:.3g} | {r['build_s'] * 1e3:.3g} | {r['episodes']} "
                f"| {r['episode_median_s'] * 1e3:.4g} | {_msps(r['system_steps_per_s'])} "
                f"| {_msps(r['system_steps_per_s_best'])} | {r['us_per_system_step']:.3g} "
                f"| {r['end_stop_system_fraction']:.0%} "
                f"| {r['engaged_step_fraction']:.1%} / {r['fine_step_fraction']:.1%} |")
        if baseline is not None:
            line += f" {r['us_per_system_step'] / baseline[r['n']]:.2f}x |"
        lines.append(line)
    return lines


def verdict(results: dict) -> dict:
    """The headline target, judged from the passive set (whose accuracy is checked)."""
    best = max(results["speed"]["passive"], key=lambda r: r["system_steps_per_s"])
    acc = results["accuracy"]
    rate = best["system_steps_per_s"]
    speed_ok = rate >= TARGET_STEPS_PER_S
    return {"best_n": best["n"], "best_system_steps_per_s": rate, "speed_ok": speed_ok,
            "speed_shortfall_fraction": max(0.0, 1.0 - rate / TARGET_STEPS_PER_S),
            "speed_factor_needed": TARGET_STEPS_PER_S / rate,
            "accuracy_ok": acc["meets_target"], "met": speed_ok and acc["meets_target"]}


def render_markdown(results: dict, out_md: str | os.PathLike, out_png: str | os.PathLike | None) -> str:
    m = results["machine"]
    acc = results["accuracy"]
    v = results["verdict"]
    radau = results["radau_comparison"]
    pulses = ", ".join(results["pulses"])
    L = [
        "## Simulator",
        "",
        "This section is written by `crashseat_env/bench/simulator.py` (`crashseat bench`); do not edit it by hand. Rerun:",
        "",
        "```",
        results["command"],
        "```",
        "",
        f"* Date: {results['date']}",
        f"* Machine: {m['platform']}; CPU: {m['cpu']}; {m['cpu_count']} CPU(s) visible; "
        f"load average (1, 5, 15 min) {m['load_average_at_start']} at start, "
        f"{m.get('load_average_at_end')} at end",
        f"* Code: commit {results['code']}",
        f"* Simulator step: backend `{results.get('backend', 'numpy')}`"
        + (" (the compiled kernel, `crashseat_env/physics/kernel.py`; the kernel section below sets it against the "
           "NumPy reference)" if results.get("backend") == "numba" else " (the NumPy reference, `dynamics.step`)"),
        f"* Python {m['python']}, NumPy {m['numpy']}, SciPy {m['scipy']}",
        f"* Control step dt = {DT_S * 1e3:g} ms, episodes of {EPISODE_STEPS} steps ({EPISODE_STEPS * DT_S:g} s); "
        f"batches cycle over the presets {', '.join(PRESET_NAMES)} x the pulses {pulses}"
        + (" (quick mode)" if results["quick"] else ""),
        "",
        "The machine is shared and noisy: absolute rates move between runs, so compare ratios within one run "
        "(batch sizes, passive vs MREA, default integrator vs Radau). Rates use the median episode; "
        "the best episode is shown beside it.",
        "",
        "## Target",
        "",
        f"Target: at least {TARGET_STEPS_PER_S / 1e6:g} million system-steps per second at the best N while "
        f"meeting the accuracy target (peak lumbar within {TARGET_LUMBAR_REL:.1%}, stroke within "
        f"{TARGET_STROKE_M * 1e3:g} mm of Radau).",
        "",
    ]
    speed_line = (f"* Speed: best N = {v['best_n']} (passive set) gives {_msps(v['best_system_steps_per_s'])} "
                  f"system-steps/s: ")
    if v["speed_ok"]:
        speed_line += "**met**."
    else:
        speed_line += (f"**missed** by {v['speed_shortfall_fraction']:.0%} "
                       f"(needs {v['speed_factor_needed']:.2f}x faster).")
    acc_line = (f"* Accuracy: max |peak lumbar error| {acc['max_abs_lumbar_rel_err']:.3%}, max |stroke error| "
                f"{acc['max_abs_stroke_err_m'] * 1e3:.3f} mm over {len(acc['rows'])} passive scenarios: "
                + ("**met**." if acc["meets_target"] else "**missed**."))
    overall = "**Target met.**" if v["met"] else "**Target not met.**"
    L += [speed_line, acc_line, f"* Overall: {overall}", ""]

    baseline = {r["n"]: r["us_per_system_step"] for r in results["speed"]["passive"]}
    for spec in SETS:
        L += [f"## Speed: {spec['label']}", ""]
        if spec["command_N"] is not None:
            L += [f"Every system is an MREA at a constant {spec['command_N'] / 1e3:g} kN command. Systems that reach "
                  "the end-stop take the slower paths of `step` on the steps that touch it: an engaged step "
                  "while resting on the stop, FINE_SUBSTEPS sub-steps when entering or leaving it. "
                  "'cost vs passive' is this set's cost per system-step over the passive set's at the same N.", ""]
        L += _speed_table(results["speed"][spec["key"]], baseline if spec["command_N"] is not None else None)
        L.append("")
    largest = max(results["speed"]["passive"], key=lambda r: r["n"])
    L += [f"Neither set is free of the end-stop: at N = {largest['n']}, {largest['end_stop_system_fraction']:.0%} "
          f"of the passive systems reach it too (the fixed-load absorber is sized for the 50M occupant).", ""]
    L += [f"Columns: `build_model` is the best of {BUILD_REPEATS_MIN} to {BUILD_REPEATS_MAX} builds repeated for "
          f"{BUILD_TIME_S:g} s (propagators for every system); system-steps/s = "
          "N x steps / episode seconds; 'systems hitting end-stop' is the share of systems with any end-stop "
          "contact in the episode; 'steps on end-stop' is the share of all system-steps that start and end on "
          "the stop (engaged step) or cross the stroke limit (fine sub-steps), counted from the start and end "
          "state of each step in one untimed warm-up episode.", ""]

    if out_png is not None:
        rel = os.path.relpath(Path(out_png).resolve(), Path(out_md).resolve().parent)
        L += ["## Scaling", "", f"![Per-system cost against batch size]({Path(rel).as_posix()})", "",
              "Cost per system-step (us, median episode) against batch size N, log-log.", ""]

    L += ["## Accuracy against Radau", "",
          "Each passive scenario run by `crashseat_env.physics.rollout.rollout` (default integrator, dt = "
          f"{DT_S * 1e3:g} ms) and by `crashseat_env.physics.reference.solve_reference` (SciPy Radau, rtol 1e-9, "
          "event-located stick/slip and end-stop switches).", "",
          "| occupant | pulse | peak lumbar (N) | Radau (N) | error | max stroke (mm) | Radau (mm) | error (mm) "
          "| end-stop | Radau wall (s) |",
          "|---|---|---:|---:|---:|---:|---:|---:|---|---:|"]
    for r in acc["rows"]:
        L.append(f"| {r['occupant']} | {r['pulse']} | {r['peak_lumbar_N']:.1f} | {r['ref_peak_lumbar_N']:.1f} "
                 f"| {r['lumbar_rel_err']:+.3%} | {r['stroke_max_m'] * 1e3:.2f} | {r['ref_stroke_max_m'] * 1e3:.2f} "
                 f"| {r['stroke_err_m'] * 1e3:+.3f} | {'yes' if r['end_stop_hit'] else 'no'} "
                 f"| {r['radau_s']:.2f} |")
    L += ["", f"Maxima: |peak lumbar error| {acc['max_abs_lumbar_rel_err']:.3%} (target {TARGET_LUMBAR_REL:.1%}), "
          f"|stroke error| {acc['max_abs_stroke_err_m'] * 1e3:.3f} mm (target {TARGET_STROKE_M * 1e3:g} mm).", "",
          "## Default integrator against Radau, per episode", "",
          f"* Radau: {radau['radau_s_mean']:.2f} s per episode on average "
          f"({radau['radau_s_min']:.2f} to {radau['radau_s_max']:.2f} s over the {len(acc['rows'])} scenarios).",
          f"* Default integrator, one system (N = 1, passive): {radau['single_episode_s'] * 1e3:.3g} ms per "
          f"episode, **{radau['speedup_single']:.0f}x** faster than Radau "
          f"(plus {radau['single_build_s'] * 1e3:.2g} ms for `build_model`).",
          f"* Default integrator, batched (N = {radau['batched_n']}, passive): "
          f"{radau['batched_episode_per_system_s'] * 1e6:.3g} us per system-episode, "
          f"**{radau['speedup_batched']:.0f}x** faster than Radau per episode.", ""]
    text = "\n".join(L)
    from .environment import write_section

    Path(out_md).parent.mkdir(parents=True, exist_ok=True)
    write_section(out_md, "simulator", text)
    return text


# --------------------------------------------------------------- driver ---
def run_benchmark(sizes=DEFAULT_SIZES, quick=False, out_md=None, out_png=None, *, min_time_s=None,
                  command=None) -> dict:
    """Measure speed and accuracy, write ``out_md`` and ``out_png`` (skip either with None) and return
    the numbers as a JSON-ready dict.

    ``quick`` uses only the paper pulse and sizes (1, 64) and a shorter timing
    window.  ``min_time_s`` is the least timed time per (row set, N);
    ``command`` is the command line recorded in the Markdown.
    """
    pulses = QUICK_PULSES if quick else PULSES
    sizes = QUICK_SIZES if quick else tuple(int(n) for n in sizes)
    if not sizes or min(sizes) < 1:
        raise ValueError(f"sizes must be positive integers, got {sizes!r}")
    if min_time_s is None:
        min_time_s = QUICK_MIN_TIME_S if quick else MIN_TIME_S
    if command is None:
        command = (f"python -c 'from crashseat_env.bench.simulator import run_benchmark; "
                   f"run_benchmark(sizes={sizes!r}, quick={quick!r})'")
    machine = machine_info()
    results = {"command": command, "date": _dt.datetime.now().astimezone().isoformat(timespec="seconds"),
               "code": code_version(), "machine": machine, "quick": bool(quick), "sizes": list(sizes), "pulses": list(pulses),
               "dt_s": DT_S, "episode_steps": EPISODE_STEPS, "min_time_s": min_time_s,
               "mrea_command_N": MREA_COMMAND_N, "backend": BACKEND, "speed": {}}

    for spec in SETS:
        rows = []
        for n in sizes:
            r = measure_speed(n, spec, pulses, min_time_s)
            _log(f"[speed] {spec['key']:>8} N={n:<5} {_msps(r['system_steps_per_s'])} system-steps/s, "
                 f"{r['us_per_system_step']:.3g} us/system-step, end-stop {r['end_stop_system_fraction']:.0%}")
            rows.append(r)
        results["speed"][spec["key"]] = rows

    _log(f"[accuracy] Radau on {len(PRESET_NAMES) * len(pulses)} passive scenarios ...")
    acc = measure_accuracy(pulses)
    results["accuracy"] = acc
    _log(f"[accuracy] max lumbar {acc['max_abs_lumbar_rel_err']:.3%}, "
         f"max stroke {acc['max_abs_stroke_err_m'] * 1e3:.3f} mm, Radau {acc['radau_s_mean']:.2f} s/episode")

    passive = results["speed"]["passive"]
    single = min(passive, key=lambda r: r["n"])
    batched = max(passive, key=lambda r: r["system_steps_per_s"])
    per_system_episode = batched["us_per_system_step"] * 1e-6 * EPISODE_STEPS
    results["radau_comparison"] = {
        "radau_s_mean": acc["radau_s_mean"], "radau_s_min": acc["radau_s_min"], "radau_s_max": acc["radau_s_max"],
        "single_n": single["n"], "single_episode_s": single["episode_median_s"], "single_build_s": single["build_s"],
        "speedup_single": acc["radau_s_mean"] / single["episode_median_s"],
        "batched_n": batched["n"], "batched_episode_per_system_s": per_system_episode,
        "speedup_batched": acc["radau_s_mean"] / per_system_episode,
    }
    results["verdict"] = verdict(results)
    machine["load_average_at_end"] = _load_average()

    if out_png is not None:
        plot_scaling(results["speed"], out_png, machine, results.get("backend", BACKEND))
    if out_md is not None:
        render_markdown(results, out_md, out_png)
    return results


def main(argv=None) -> int:
    argv = list(sys.argv[1:] if argv is None else argv)
    ap = argparse.ArgumentParser(prog="python -m crashseat_env.bench.simulator", description=__doc__.split("\n")[0])
    ap.add_argument("--sizes", type=int, nargs="+", metavar="N", help=f"batch sizes (default {DEFAULT_SIZES})")
    ap.add_argument("--quick", action="store_true", help="paper pulse only, sizes 1 and 64, short timing")
    ap.add_argument("--min-time", type=float, metavar="S", help=f"least timed seconds per row (default {MIN_TIME_S})")
    ap.add_argument("--docs", help="docs folder to write BENCHMARKS.md and figures/batch_scaling.png into (default: "
                                   "the checkout's docs/ for a full run from a source checkout; otherwise nothing "
                                   "is written)")
    ap.add_argument("--out-md", help="Markdown report to write (overrides --docs)")
    ap.add_argument("--out-png", help="scaling figure to write (overrides --docs)")
    ap.add_argument("--json", metavar="FILE", help="also write the measured numbers as JSON")
    args = ap.parse_args(argv)
    if args.quick and args.sizes:
        ap.error("--quick fixes the sizes to 1 and 64; drop --sizes")
    if args.sizes and min(args.sizes) < 1:
        ap.error("--sizes must be positive")
    if args.min_time is not None and not args.min_time > 0:
        ap.error("--min-time must be positive")
    docs = docs_folder(args.docs, quick=args.quick) if args.out_md is None or args.out_png is None else None
    out_md = args.out_md or (docs / "BENCHMARKS.md" if docs else None)
    out_png = args.out_png or (docs / "figures" / "batch_scaling.png" if docs else None)
    results = run_benchmark(sizes=tuple(args.sizes or DEFAULT_SIZES), quick=args.quick, out_md=out_md,
                            out_png=out_png, min_time_s=args.min_time,
                            command=shlex.join(["python", "-m", "crashseat_env.bench.simulator", *argv]))
    if args.json:
        from crashseat_env.common.io import atomic_write_text

        atomic_write_text(args.json, json.dumps(results, indent=2) + "\n")
    v = results["verdict"]
    _log(f"target {'met' if v['met'] else 'NOT met'}: best {_msps(v['best_system_steps_per_s'])} system-steps/s "
         f"at N={v['best_n']}; " + (f"wrote {out_md}" if out_md else "no document written (pass --docs DIR)"))
    return 0


if __name__ == "__main__":
    sys.exit(main())
