"""Environment benchmark: native ``CrashSeatVectorEnv`` against ``SyncVectorEnv`` of the single env.

This module owns the env-steps-per-second benchmark (``crashseat bench``):
for each N it measures, in one run and side by side, the bare simulator step
(the env's backend: :func:`crashseat_env.physics.rollout.step_function`, the compiled kernel by default), the native
vector env step, and
Gymnasium's ``SyncVectorEnv`` over N single envs, all on the same scenario
mix (occupant presets x named pulses, MREA at a constant mid-range action,
auto-reset on), and the native env with scenario randomisation on
(``randomize=True``, as every training run uses it), both as it runs after 300 warm-up steps (its row
library still filling) and once the library has stopped growing (:func:`fill_library`), and, at the target's
sizes, where the fixed and the randomised env's steps spend their time (:func:`split_step`).  It also measures training
throughput: ``train.py``'s default PPO run for a
few rollouts, with the share of its wall time spent inside the env.  It
writes its section of docs/BENCHMARKS.md and, with ``--json``,
``{"results": [{"num_envs", "randomize", "native_steps_per_s", ...}], "training": {...}}`` (one row per N and
``randomize``; the randomised rows also carry ``library_filled_steps_per_s``, ``library_rows``,
``library_fill_steps`` and ``library_filled``).
"""
from __future__ import annotations

import argparse
import datetime as _dt
import json
import os
import platform
import sys
import time

import numpy as np

from crashseat_env.physics import dynamics as dyn
from crashseat_env.envs.env import CrashSeatEnv, CrashSeatVectorEnv
from crashseat_env.physics.params import PRESET_NAMES
from crashseat_env.physics.rollout import DEFAULT_BACKEND, step_function

DEFAULT_SIZES = (1, 64, 256, 1024, 4096)
#: Randomised env at least this fraction of the fixed-scenario env's speed, at these N (the compiled step's issue).
RANDOMIZED_TARGET, RANDOMIZED_TARGET_SIZES = 0.9, (256, 4096)
#: The env at most this share of PPO's wall time at train.py's defaults.
TRAINING_ENV_SHARE_TARGET = 0.10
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


#: The randomised env's rate is measured in this many rounds, each beside the fixed env's (the machine is shared).
PAIRED_ROUNDS = 5


def _paired(fixed, randomised, n: int, min_time_s: float, rounds: int = PAIRED_ROUNDS) -> tuple[float, float]:
    """The randomised env's rate and its ratio to the fixed env's, measured in ``rounds`` rounds of the two side by
    side (``min_time_s / rounds`` each): the median rate, and the median of the rounds' ratios, so that a change
    of the shared machine's load between two measurements moves the ratio less."""
    rates, ratios = [], []
    for _ in range(rounds):
        f = _rate(fixed, n, min_time_s / rounds, 10 ** 9)
        r = _rate(randomised, n, min_time_s / rounds, 10 ** 9)
        rates.append(r)
        ratios.append(r / f)
    return float(np.median(rates)), float(np.median(ratios))


#: The row library counts as filled once no row was built during the last this many steps and episode starts.
FILL_QUIET_STEPS, FILL_QUIET_EPISODES = 300, 2000


def fill_library(env, action, max_s: float, quiet_steps: int = FILL_QUIET_STEPS,
                 quiet_episodes: int = FILL_QUIET_EPISODES) -> dict:
    """Step the randomised ``env`` until its row library (``env._scenarios.library``) has stopped growing: no
    row built during the last ``quiet_steps`` steps and the last ``quiet_episodes`` episode starts, or
    ``max_s`` seconds (wall) have passed.  Returns the steps taken, the rows built and whether it stopped."""
    library = env._scenarios.library
    builds, steps, quiet, episodes0 = library.builds, 0, 0, int(env._episode.sum())
    t0 = time.perf_counter()
    while True:
        env.step(action)
        steps += 1
        quiet += 1
        if library.builds != builds:
            builds, quiet, episodes0 = library.builds, 0, int(env._episode.sum())
        if quiet >= quiet_steps and int(env._episode.sum()) - episodes0 >= quiet_episodes:
            return {"steps": steps, "rows": builds, "filled": True}
        if time.perf_counter() - t0 >= max_s:
            return {"steps": steps, "rows": builds, "filled": False}


#: What :func:`split_step` times inside an env step: the env's attribute and its label.
SPLIT_PARTS = (("_sim_step", "simulator step"), ("_autoreset_systems", "autoreset"),
               ("_reset_systems", "system resets"), ("_observe_rows", "first observations"))


def split_step(env, action, steps: int) -> dict:
    """Where ``steps`` steps of ``env`` spend their time: seconds per step in total and in the parts of
    :data:`SPLIT_PARTS` (the autoreset includes the system resets, that is the task's episode preparation, the
    scenario rows, the state rows with their first outputs (one compiled call), the summary and task rows; and the
    first observations from those outputs), each part timed by
    a wrapper around the env's own attribute for these steps only (restored afterwards)."""
    spent = {label: 0.0 for _, label in SPLIT_PARTS}
    saved = {attr: env.__dict__.get(attr) for attr, _ in SPLIT_PARTS}

    def timed(label, fn):
        def wrapper(*args, **kwargs):
            t0 = time.perf_counter()
            try:
                return fn(*args, **kwargs)
            finally:
                spent[label] += time.perf_counter() - t0
        return wrapper

    for attr, label in SPLIT_PARTS:
        setattr(env, attr, timed(label, getattr(env, attr)))
    try:
        t0 = time.perf_counter()
        for _ in range(steps):
            env.step(action)
        total = time.perf_counter() - t0
    finally:
        for attr, _ in SPLIT_PARTS:
            if saved[attr] is None:
                delattr(env, attr)
            else:
                setattr(env, attr, saved[attr])
    # the distinct unique rows in use: the propagator blocks a step of the compiled kernel reads (2.7 kB each)
    blocks = int(np.unique(env.model.unique_index).size)
    return {"steps": steps, "step_s": total / steps, "blocks": blocks,
            **{label: v / steps for label, v in spent.items()}}


def measure(n: int, min_time_s: float = 1.0, sync_max_steps: int = 200, fill_max_s: float = 60.0,
            backend: str = DEFAULT_BACKEND) -> dict:
    """One row: every column on the simulator step of ``backend`` (the bare step, the native env, the single
    envs of SyncVectorEnv, the randomised env)."""
    import gymnasium as gym

    mix = _mix(n)
    action = np.zeros((n, 1), dtype=np.float32)           # 7.5 kN command
    native = CrashSeatVectorEnv(n, backend=backend, **mix)
    native.reset(seed=0)
    model, state = native.model, dyn.initial_state(native.model)
    force = np.full(n, 7500.0)
    holder = {"s": state}
    step = step_function(backend)

    def sim_step():
        holder["s"], _ = step(model, holder["s"], force)
        if holder["s"].t[0] > 0.2:
            holder["s"] = dyn.initial_state(model)

    sim = _rate(sim_step, n, min_time_s, 10 ** 9)
    nat = _rate(lambda: native.step(action), n, min_time_s, 10 ** 9)
    t0 = time.perf_counter()
    sync = gym.vector.SyncVectorEnv([(lambda o=o, p=p: CrashSeatEnv(occupant=o, pulse=p, backend=backend))
                                     for o, p in zip(mix["occupant"], mix["pulse"])])
    sync_build = time.perf_counter() - t0
    sync.reset(seed=0)
    syn = _rate(lambda: sync.step(action), n, min_time_s, sync_max_steps)
    sync.close()
    randomized = CrashSeatVectorEnv(n, randomize=True, backend=backend)
    randomized.reset(seed=0)
    for _ in range(300):                     # past the first episodes, into the autoreset regime
        randomized.step(action)
    rnd, rnd_ratio = _paired(lambda: native.step(action), lambda: randomized.step(action), n, min_time_s)
    # the steady state: the same env once its row library has stopped growing (the one-off fill is over)
    fill = fill_library(randomized, action, fill_max_s)
    filled, filled_ratio = _paired(lambda: native.step(action), lambda: randomized.step(action), n, min_time_s)
    split = None
    if n in RANDOMIZED_TARGET_SIZES:         # where the two envs' steps spend their time (the target's sizes)
        steps = max(50, int(2e5 // n))
        split = {"fixed": split_step(native, action, steps), "randomised": split_step(randomized, action, steps)}
    return {"num_envs": n, "randomize": False, "backend": backend, "simulator_steps_per_s": sim, "native_steps_per_s": nat,
            "sync_steps_per_s": syn, "native_over_sync": nat / syn, "native_cost_over_simulator": sim / nat,
            "sync_build_s": sync_build, "randomized_steps_per_s": rnd, "randomized_over_fixed": rnd_ratio,
            "randomized_filled_steps_per_s": filled, "randomized_filled_over_fixed": filled_ratio,
            "randomized_library_rows": fill["rows"], "randomized_fill_steps": fill["steps"],
            "randomized_library_filled": fill["filled"], "split": split}


def measure_training(rollouts: int = 10) -> dict:
    """train.py's default run (its DEFAULT_CONFIG: PPO, 256 systems, history, normalisation) for ``rollouts``
    PPO rollouts: steps per second and the share of the wall time spent stepping the env (the installed
    training code, ``crashseat_env.agents.train``, which ``python train.py`` runs)."""
    import torch

    from crashseat_env.agents import train
    from crashseat_env.agents.config import DEFAULT_CONFIG
    from crashseat_env.agents.hyperparams import algo_arguments

    config = train.validate_config(json.loads(json.dumps(DEFAULT_CONFIG)))
    kwargs = algo_arguments(config["algo"], config["num_envs"], config["algo_kwargs"])
    total_timesteps = rollouts * config["num_envs"] * kwargs["n_steps"]
    torch.set_num_threads(config["torch_threads"])
    venv = train.make_env(config)
    from crashseat_env.envs.sb3 import CrashSeatSB3VecEnv

    base = venv                              # the adapter under SB3's wrappers: its step is the env's work
    while not isinstance(base, CrashSeatSB3VecEnv):
        base = base.venv
    spent = {"env_s": 0.0}
    inner = base.step_wait

    def timed_step_wait():
        t0 = time.perf_counter()
        out = inner()
        spent["env_s"] += time.perf_counter() - t0
        return out

    base.step_wait = timed_step_wait
    import stable_baselines3 as sb3

    policy_kwargs = {**kwargs.pop("policy_kwargs", {}), **config["policy_kwargs"],
                     "net_arch": {"pi": list(config["net"]), "vf": list(config["net"])}}
    model = getattr(sb3, config["algo"].upper())("MlpPolicy", venv, seed=0, device="cpu", verbose=0,
                                                 policy_kwargs=policy_kwargs, **kwargs)
    t0 = time.perf_counter()
    model.learn(total_timesteps)
    wall = time.perf_counter() - t0
    venv.close()
    return {"algo": config["algo"], "num_envs": config["num_envs"], "backend": base.venv.backend,
            "timesteps": int(model.num_timesteps),
            "wall_s": wall, "steps_per_s": model.num_timesteps / wall, "env_s": spent["env_s"],
            "env_share": spent["env_s"] / wall}


_BACKEND_WORDS = {"numba": "the compiled kernel, `crashseat_env/physics/kernel.py`", "numpy": "the NumPy reference, "
                  "`dynamics.step`"}


def _load_average():
    try:
        return [round(x, 2) for x in os.getloadavg()]
    except OSError:
        return None


def render_section(rows: list[dict], command: str, training: dict | None = None, load: dict | None = None) -> str:
    lines = [
        "## Environment: native vector env against SyncVectorEnv",
        "",
        f"Produced by `{command}` on {_dt.datetime.now(_dt.timezone.utc).isoformat(timespec='seconds')} "
        f"({platform.platform()}, {platform.python_version()}). Simulator step: backend `{rows[0]['backend']}` "
        f"({_BACKEND_WORDS.get(rows[0]['backend'], '')}) in every column and row. Scenario mix: 3 presets x 4 "
        "named pulses, MREA at a constant 7.5 kN (action 0), auto-reset on. All three columns are measured in the "
        "same run, side by side; the machine is shared, so compare the ratios"
        + (f" (load average, 1, 5, 15 min: {load['start']} at start, {load.get('end')} at end)." if load else "."),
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
        "### With scenario randomisation (`randomize=True`, as in training)",
        "",
        "The same env with every episode's occupant mass, equipment and pulse drawn (the default ranges), after "
        "300 warm-up steps so that systems autoreset at their own times; each autoreset takes its parameters and "
        "propagators from a batch staged ahead (`crashseat_env.tasks.scenarios`). **The first randomised column "
        "includes the row library's one-off fill**: a scenario whose structure (1 kg occupant x 1 kg equipment grid) no "
        "episode has drawn yet builds its propagators, which a training run does during its first few thousand "
        "episodes only. The *library filled* columns measure the same env afterwards, once its library has "
        f"stopped growing (no row built during the last {FILL_QUIET_STEPS} steps and {FILL_QUIET_EPISODES:,} "
        "episode starts; *still growing*: the warm-up's time limit came first): the steady state of a long run. "
        f"Each randomised rate is measured in {PAIRED_ROUNDS} rounds, each beside the fixed env's: the median rate, "
        "and as its ratio the median of the rounds' ratios (so a ratio need not be the two rates' quotient).",
        "",
        "| N | fixed scenarios, steps/s | randomised, steps/s | randomised / fixed | randomised, library filled, "
        "steps/s | library filled / fixed | library rows built (further warm-up steps) |",
        "|---|---|---|---|---|---|---|",
    ]
    for r in rows:
        state = "" if r["randomized_library_filled"] else ", still growing"
        lines.append(f"| {r['num_envs']} | {r['native_steps_per_s']:,.0f} | {r['randomized_steps_per_s']:,.0f} | "
                     f"{r['randomized_over_fixed']:.2f} | {r['randomized_filled_steps_per_s']:,.0f} | "
                     f"{r['randomized_filled_over_fixed']:.2f} | {r['randomized_library_rows']:,} "
                     f"({r['randomized_fill_steps']:,}{state}) |")
    checked = [r for r in rows if r["num_envs"] in RANDOMIZED_TARGET_SIZES]
    if checked:
        verdicts = "; ".join(
            f"N = {r['num_envs']}: " + ", ".join(
                f"{name} {r[key]:.2f} ({'met' if r[key] >= RANDOMIZED_TARGET else 'MISSED'})"
                for name, key in (("with the fill", "randomized_over_fixed"),
                                  ("library filled", "randomized_filled_over_fixed")))
            for r in checked)
        lines += ["", f"Target: randomised at least {RANDOMIZED_TARGET:g}x the fixed-scenario env. {verdicts}."]
    splits = [r for r in rows if r.get("split")]
    if splits:
        lines += ["", "Where a step's time goes, in the same run (the two envs above, the randomised one after its "
                  "library fill; ms per env step, each part timed by a wrapper around the env's own method for "
                  "these steps only; the autoreset includes the system resets (the task's episode preparation with the "
                  "scenario rows, the state rows with their first outputs, and the summary and task rows) and the first "
                  "observations from those outputs; *rest*: "
                  "the env's own work beside the simulator step and the autoreset):", "",
                  "| N | env | steps | step (ms) | simulator step | autoreset | system resets | first observations | "
                  "rest |", "|---|---|---|---|---|---|---|---|---|"]
        for r in splits:
            for kind, sp in r["split"].items():
                rest = sp["step_s"] - sp["simulator step"] - sp["autoreset"]
                lines.append(f"| {r['num_envs']} | {kind} | {sp['steps']} | {1e3 * sp['step_s']:.3f} | "
                             f"{1e3 * sp['simulator step']:.3f} | {1e3 * sp['autoreset']:.3f} | "
                             f"{1e3 * sp['system resets']:.3f} | {1e3 * sp['first observations']:.3f} | "
                             f"{1e3 * rest:.3f} |")
        lines += ["", excess_sentence(splits)]
    lines += ["", "### Training throughput", ""]
    if training is None:
        lines += ["Not measured (`--no-training`).", ""]
    else:
        lines += [f"`train.py`'s default run ({training['algo'].upper()}, {training['num_envs']} systems, history "
                  f"and normalisation, backend `{training.get('backend', '?')}`) for {training['timesteps']:,} steps: {training['steps_per_s']:,.0f} steps/s, "
                  f"{training['wall_s']:.1f} s, of which {training['env_s']:.1f} s inside the env "
                  f"(**{100 * training['env_share']:.0f} %** of the wall time; target at most "
                  f"{100 * TRAINING_ENV_SHARE_TARGET:.0f} %: "
                  f"{'met' if training['env_share'] <= TRAINING_ENV_SHARE_TARGET else 'MISSED'}).", ""]
    return "\n".join(lines)


def excess_sentence(rows: list[dict]) -> str:
    """What the split says of the randomised step's extra time over the fixed one, per N: the simulator step's,
    the autoreset's and the rest's, the propagator blocks each batch reads, and the ratio the randomised env
    would reach with its autoreset and rest at the fixed env's cost (its simulator step as measured)."""
    parts = []
    for r in rows:
        fx, rd = r["split"]["fixed"], r["split"]["randomised"]
        rest = {k: sp["step_s"] - sp["simulator step"] - sp["autoreset"] for k, sp in (("f", fx), ("r", rd))}
        sim_only = fx["step_s"] / (fx["step_s"] + rd["simulator step"] - fx["simulator step"])
        blocks = (f" (its batch reads {rd['blocks']:,} distinct propagator blocks a step, the fixed mix "
                  f"{fx['blocks']:,})" if "blocks" in rd and "blocks" in fx else "")
        parts.append(f"N = {r['num_envs']}: {1e3 * (rd['step_s'] - fx['step_s']):+.3f} ms, of which the simulator "
                     f"step {1e3 * (rd['simulator step'] - fx['simulator step']):+.3f}{blocks}, the autoreset "
                     f"{1e3 * (rd['autoreset'] - fx['autoreset']):+.3f} and the rest "
                     f"{1e3 * (rest['r'] - rest['f']):+.3f}; with the autoreset and the rest at the fixed env's "
                     f"cost the ratio would be {sim_only:.2f}")
    return ("The randomised step's extra time over the fixed one, from the rows above: " + "; ".join(parts) + ". "
            "The simulator step's part is mostly the batch's propagators: a randomised batch's systems have their "
            "own (2.7 kB a block, read every step), a fixed mix shares the few of its presets, which stay in cache; "
            "the rest of it is the resets' rows of the step cache and the end-stop sub-steps. The autoreset's and "
            "the rest's are Python per reset and per finished episode (the episode summary and info of a step in "
            "which some system ends, which a randomised batch has at almost every step).")


def write_section(path, name: str, text: str) -> None:
    """This benchmark's section of docs/BENCHMARKS.md (see :func:`crashseat_env.common.io.write_section`)."""
    from crashseat_env.common.io import write_section as _write

    _write(path, name, text, title="# Benchmarks")


def emit_section(docs, name: str, text: str, results: dict, json_path=None) -> None:
    """A benchmark's end: its section printed (``docs`` None) or written to ``docs``/BENCHMARKS.md, and its
    measured numbers to ``json_path`` when given."""
    if docs is None:
        print(text)
    else:
        write_section(docs / "BENCHMARKS.md", name, text)
        print(f"wrote the {name} section of {docs / 'BENCHMARKS.md'}", file=sys.stderr, flush=True)
    if json_path:
        from crashseat_env.common.io import atomic_write_text
        atomic_write_text(json_path, json.dumps(results, indent=2) + "\n")


def main(argv=None) -> int:
    ap = argparse.ArgumentParser(prog="crashseat bench", description=__doc__.splitlines()[0])
    ap.add_argument("--sizes", type=int, nargs="+", default=list(DEFAULT_SIZES))
    ap.add_argument("--min-time", type=float, default=1.0, help="seconds per measurement")
    ap.add_argument("--json", help="write the results as JSON")
    ap.add_argument("--docs", help="docs folder whose BENCHMARKS.md gets this section (default: the checkout's "
                                   "docs/ from a source checkout; otherwise nothing is written)")
    ap.add_argument("--quick", action="store_true", help="a smoke run: writes no document unless --docs is given")
    ap.add_argument("--no-md", action="store_true", help="do not write the Markdown section")
    ap.add_argument("--no-training", action="store_true", help="skip the training-throughput measurement")
    ap.add_argument("--backend", choices=("numpy", "numba"), default=DEFAULT_BACKEND,
                    help=f"the simulator step of every measurement (default {DEFAULT_BACKEND}, the compiled kernel; "
                         "the training run uses train.py's env, the default)")
    ap.add_argument("--fill-max-time", type=float, default=None,
                    help="seconds (wall) at most of the randomised env's warm-up until its row library stops growing, "
                         "per N (default 60; 5 with --quick)")
    args = ap.parse_args(argv)
    from crashseat_env.common.io import atomic_write_text, check_output_path, docs_folder

    if args.json:
        check_output_path(args.json)
    if any(n < 1 for n in args.sizes):
        raise ValueError(f"--sizes must be positive, got {args.sizes}")
    load = {"start": _load_average()}
    rows = []
    for n in args.sizes:
        r = measure(n, args.min_time, fill_max_s=args.fill_max_time if args.fill_max_time is not None
                    else (5.0 if args.quick else 60.0), backend=args.backend)
        rows.append(r)
        print(f"N={n:5d}  simulator {r['simulator_steps_per_s']:12,.0f}  native {r['native_steps_per_s']:12,.0f}  "
              f"sync {r['sync_steps_per_s']:10,.0f}  native/sync {r['native_over_sync']:6.0f}x  "
              f"env/sim cost {r['native_cost_over_simulator']:.2f}", flush=True)
        print(f"N={n:5d}  randomised {r['randomized_steps_per_s']:12,.0f}  randomised/fixed "
              f"{r['randomized_over_fixed']:.2f}  library filled {r['randomized_filled_steps_per_s']:12,.0f}  "
              f"filled/fixed {r['randomized_filled_over_fixed']:.2f}  ({r['randomized_library_rows']} rows after "
              f"{r['randomized_fill_steps']} more steps{'' if r['randomized_library_filled'] else ', still growing'})",
              flush=True)
    training = None if args.no_training or args.quick else measure_training()
    load["end"] = _load_average()
    if training is not None:
        print(f"training: {training['steps_per_s']:,.0f} steps/s, env {100 * training['env_share']:.0f} % of "
              f"{training['wall_s']:.1f} s", flush=True)
    if args.json:
        flat = []
        for r in rows:
            flat.append({k: v for k, v in r.items() if not k.startswith("randomized_")})
            flat.append({"num_envs": r["num_envs"], "randomize": True, "backend": r["backend"],
                         "native_steps_per_s": r["randomized_steps_per_s"],
                         "library_filled_steps_per_s": r["randomized_filled_steps_per_s"],
                         "library_rows": r["randomized_library_rows"], "library_fill_steps": r["randomized_fill_steps"],
                         "library_filled": r["randomized_library_filled"]})
        atomic_write_text(args.json, json.dumps({"results": flat, "training": training}, indent=2) + "\n")
    docs = None if args.no_md else docs_folder(args.docs, quick=args.quick)
    if docs is not None:
        out_md = docs / "BENCHMARKS.md"
        cmd = "crashseat bench" + ("" if args.sizes == list(DEFAULT_SIZES) else " --sizes " + " ".join(map(str, args.sizes)))
        cmd += "" if args.backend == DEFAULT_BACKEND else f" --backend {args.backend}"
        write_section(out_md, SECTION, render_section(rows, cmd, training, load))
        print(f"wrote {out_md}")
    return 0


if __name__ == "__main__":  # pragma: no cover
    raise SystemExit(main())
