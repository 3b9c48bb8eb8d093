"""Environment benchmark: native ``CrashSeatVectorEnv`` against ``SyncVectorEnv`` of the single env.

This module owns the env-steps-per-second benchmark (``crashseat bench``):
for each N it measures, in one run and side by side, the bare simulator step
(:func:`crashseat_env.dynamics.step`), the native vector env step, and
Gymnasium's ``SyncVectorEnv`` over N single envs, all on the same scenario
mix (occupant presets x named pulses, MREA at a constant mid-range action,
auto-reset on).  It writes its section of docs/BENCHMARKS.md and, with
``--json``, ``{"results": [{"num_envs", "native_steps_per_s",
"sync_steps_per_s", "simulator_steps_per_s", ...}]}``.
"""
from __future__ import annotations

import argparse
import datetime as _dt
import json
import platform
import time

import numpy as np

from crashseat_env import dynamics as dyn
from crashseat_env.env import CrashSeatEnv, CrashSeatVectorEnv
from crashseat_env.params import PRESET_NAMES

DEFAULT_SIZES = (1, 64, 1024, 4096)
PULSES = ("paper", "sled", "severe", "far27")
SECTION = "env"


def _mix(n: int) -> dict:
    combos = [(o, p) for o in PRESET_NAMES for p in PULSES]
    return {"occupant": [combos[i % len(combos)][0] for i in range(n)],
            "pulse": [combos[i % len(combos)][1] for i in range(n)]}


def _rate(fn, n: int, min_time_s: float, max_steps: int) -> float:
    fn()  # warm up
    steps, t0 = 0, time.perf_counter()
    while True:
        fn()
        steps += 1
        elapsed = time.perf_counter() - t0
        if elapsed >= min_time_s or steps >= max_steps:
            return n * steps / elapsed


def measure(n: int, min_time_s: float = 1.0, sync_max_steps: int = 200) -> dict:
    import gymnasium as gym

    mix = _mix(n)
    action = np.zeros((n, 1), dtype=np.float32)           # 7.5 kN command
    native = CrashSeatVectorEnv(n, **mix)
    native.reset(seed=0)
    model, state = native.model, dyn.initial_state(native.model)
    force = np.full(n, 7500.0)
    holder = {"s": state}

    def sim_step():
        holder["s"], _ = dyn.step(model, holder["s"], force)
        if holder["s"].t[0] > 0.2:
            holder["s"] = dyn.initial_state(model)

    sim = _rate(sim_step, n, min_time_s, 10 ** 9)
    nat = _rate(lambda: native.step(action), n, min_time_s, 10 ** 9)
    t0 = time.perf_counter()
    sync = gym.vector.SyncVectorEnv([(lambda o=o, p=p: CrashSeatEnv(occupant=o, pulse=p))
                                     for o, p in zip(mix["occupant"], mix["pulse"])])
    sync_build = time.perf_counter() - t0
    sync.reset(seed=0)
    syn = _rate(lambda: sync.step(action), n, min_time_s, sync_max_steps)
    sync.close()
    return {"num_envs": n, "simulator_steps_per_s": sim, "native_steps_per_s": nat, "sync_steps_per_s": syn,
            "native_over_sync": nat / syn, "native_cost_over_simulator": sim / nat, "sync_build_s": sync_build}


def render_section(rows: list[dict], command: str) -> str:
    lines = [
        "## Environment: native vector env against SyncVectorEnv",
        "",
        f"Produced by `{command}` on {_dt.datetime.now(_dt.timezone.utc).isoformat(timespec='seconds')} "
        f"({platform.platform()}, {platform.python_version()}). Scenario mix: 3 presets x 4 named pulses, MREA at "
        "a constant 7.5 kN (action 0), auto-reset on. All three columns are measured in the same run, side by side; "
        "the machine is shared, so compare the ratios.",
        "",
        "| N | simulator steps/s | native env steps/s | SyncVectorEnv steps/s | native / sync | env cost / simulator cost |",
        "|---|---|---|---|---|---|",
    ]
    for r in rows:
        lines.append(f"| {r['num_envs']} | {r['simulator_steps_per_s']:,.0f} | {r['native_steps_per_s']:,.0f} | "
                     f"{r['sync_steps_per_s']:,.0f} | {r['native_over_sync']:.0f}x | "
                     f"{r['native_cost_over_simulator']:.2f} |")
    big = [r for r in rows if r["num_envs"] == max(x["num_envs"] for x in rows)][0]
    lines += [
        "",
        f"Targets at N = {big['num_envs']}: native at least 100x SyncVectorEnv: "
        f"**{'met' if big['native_over_sync'] >= 100 else 'MISSED'}** ({big['native_over_sync']:.0f}x); "
        f"env step within 1.5x of the bare simulator step: "
        f"**{'met' if big['native_cost_over_simulator'] <= 1.5 else 'MISSED'}** "
        f"({big['native_cost_over_simulator']:.2f}x).",
        "",
    ]
    return "\n".join(lines)


def write_section(path, name: str, text: str) -> None:
    """This benchmark's section of docs/BENCHMARKS.md (see :func:`crashseat_env.io.write_section`)."""
    from crashseat_env.io import write_section as _write

    _write(path, name, text, title="# Benchmarks")


def main(argv=None) -> int:
    ap = argparse.ArgumentParser(prog="crashseat bench", description=__doc__.splitlines()[0])
    ap.add_argument("--sizes", type=int, nargs="+", default=list(DEFAULT_SIZES))
    ap.add_argument("--min-time", type=float, default=1.0, help="seconds per measurement")
    ap.add_argument("--json", help="write the results as JSON")
    ap.add_argument("--docs", help="docs folder whose BENCHMARKS.md gets this section (default: the checkout's "
                                   "docs/ from a source checkout; otherwise nothing is written)")
    ap.add_argument("--quick", action="store_true", help="a smoke run: writes no document unless --docs is given")
    ap.add_argument("--no-md", action="store_true", help="do not write the Markdown section")
    args = ap.parse_args(argv)
    from crashseat_env.io import atomic_write_text, check_output_path, docs_folder

    if args.json:
        check_output_path(args.json)
    if any(n < 1 for n in args.sizes):
        raise ValueError(f"--sizes must be positive, got {args.sizes}")
    rows = []
    for n in args.sizes:
        r = measure(n, args.min_time)
        rows.append(r)
        print(f"N={n:5d}  simulator {r['simulator_steps_per_s']:12,.0f}  native {r['native_steps_per_s']:12,.0f}  "
              f"sync {r['sync_steps_per_s']:10,.0f}  native/sync {r['native_over_sync']:6.0f}x  "
              f"env/sim cost {r['native_cost_over_simulator']:.2f}", flush=True)
    if args.json:
        atomic_write_text(args.json, json.dumps({"results": rows}, indent=2) + "\n")
    docs = None if args.no_md else docs_folder(args.docs, quick=args.quick)
    if docs is not None:
        out_md = docs / "BENCHMARKS.md"
        cmd = "crashseat bench" + ("" if args.sizes == list(DEFAULT_SIZES) else " --sizes " + " ".join(map(str, args.sizes)))
        write_section(out_md, SECTION, render_section(rows, cmd))
        print(f"wrote {out_md}")
    return 0


if __name__ == "__main__":  # pragma: no cover
    raise SystemExit(main())
