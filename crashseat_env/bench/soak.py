"""Soak test (a command, not part of the test run): a million randomised episodes through the vector env.

This module owns ``crashseat soak``: it drives ``CrashSeatVectorEnv`` with
scenario randomisation and uniformly random actions (including bang-bang
switching between the bounds) until the requested number of episodes has
ended, and reports the count of non-finite states or outputs (must be 0),
episodes that failed to end by the time limit (must be 0), and resident
memory over the run (must stay flat).  Its figures go into the ``soak``
section of docs/RELIABILITY.md.
"""
from __future__ import annotations

import argparse
import datetime as _dt
import json
import platform
import time

import numpy as np

from crashseat_env.physics.dynamics import NonFiniteStateError
from crashseat_env.envs.env import CrashSeatVectorEnv

#: The most episodes one soak plays (10^9: about a thousand times the default million).
MAX_SOAK_EPISODES = 10 ** 9
RANDOMIZE = {"occupant_mass_kg": (40.0, 130.0), "dv_ftps": (20.0, 55.0), "peak_g": (20.0, 60.0),
             "equipment_kg": (0.0, 30.0), "seat_mass_kg": (10.0, 45.0), "mr_lag_s": (0.0, 0.03)}


def _rss_mb() -> float:
    try:
        with open("/proc/self/status") as fh:
            for line in fh:
                if line.startswith("VmRSS:"):
                    return int(line.split()[1]) / 1024.0
    except OSError:
        pass
    import resource

    return resource.getrusage(resource.RUSAGE_SELF).ru_maxrss / 1024.0


def soak(episodes: int = 1_000_000, num_envs: int = 4096, seed: int = 0, progress: bool = True) -> dict:
    from crashseat_env.common.progress import progress_bar

    env = CrashSeatVectorEnv(num_envs, randomize=RANDOMIZE, sensor_noise_std=0.02)
    obs, _ = env.reset(seed=seed)
    gen = np.random.default_rng(seed)
    max_steps = int(round(env.max_episode_s / env.dt))
    ended = non_finite = overlong = 0
    steps_in_episode = np.zeros(num_envs, dtype=np.int64)
    rss = [(0, _rss_mb())]
    t0 = time.perf_counter()
    bar = progress_bar(desc="soak episodes", total=episodes, unit="episode", disable=not progress, mininterval=2.0)
    step = 0
    while ended < episodes:
        mode = step % 3
        if mode == 0:
            action = gen.uniform(-1.0, 1.0, (num_envs, 1))
        elif mode == 1:
            action = np.where(gen.random((num_envs, 1)) < 0.5, -1.0, 1.0)     # bang-bang
        else:
            action = -action                                                  # rapid switching
        try:
            obs, rew, term, trunc, info = env.step(action)
        except NonFiniteStateError:
            non_finite += 1
            obs, _ = env.reset()
            steps_in_episode[:] = 0
            continue
        step += 1
        if not (np.isfinite(obs).all() and np.isfinite(rew).all()):
            non_finite += int((~np.isfinite(obs).all(axis=1) | ~np.isfinite(rew)).sum())
        steps_in_episode += 1
        done = term | trunc
        overlong += int((steps_in_episode > max_steps + 1).sum())
        steps_in_episode[done] = 0
        k = int(done.sum())
        ended += k
        bar.update(k)
        if step % 500 == 0:
            rss.append((ended, _rss_mb()))
    bar.close()
    rss.append((ended, _rss_mb()))
    wall = time.perf_counter() - t0
    # memory growth: compare the last quarter of samples with the second quarter (after warm-up)
    mem = np.array([m for _, m in rss])
    q = max(1, len(mem) // 4)
    growth = float(mem[-q:].mean() - mem[q:2 * q].mean()) if len(mem) >= 4 else float(mem[-1] - mem[0])
    return {"episodes": int(ended), "num_envs": num_envs, "env_steps": int(step), "system_steps": int(step * num_envs),
            "non_finite": int(non_finite), "failed_to_end": int(overlong), "wall_s": wall,
            "rss_start_mb": float(mem[0]), "rss_end_mb": float(mem[-1]), "rss_max_mb": float(mem.max()),
            "rss_growth_mb": growth, "randomize": RANDOMIZE, "seed": seed}


def render_section(r: dict, command: str) -> str:
    flat = abs(r["rss_growth_mb"]) < max(20.0, 0.05 * r["rss_end_mb"])
    return "\n".join([
        "## Soak test", "",
        f"Produced by `{command}` on {_dt.datetime.now(_dt.timezone.utc).isoformat(timespec='seconds')} "
        f"({platform.platform()}, Python {platform.python_version()}).", "",
        f"{r['episodes']:,} randomised episodes ({r['num_envs']} systems, {r['system_steps']:,} system-steps, "
        f"{r['wall_s']:.0f} s), random / bang-bang / rapidly switching actions, sensor noise on; ranges: "
        + ", ".join(f"{k} {v[0]:g}-{v[1]:g}" for k, v in r["randomize"].items()) + ".", "",
        "| check | result | required |", "|---|---|---|",
        f"| non-finite states or outputs | {r['non_finite']} | 0 |",
        f"| episodes that failed to terminate or truncate | {r['failed_to_end']} | 0 |",
        f"| resident memory start / end / max (MB) | {r['rss_start_mb']:.0f} / {r['rss_end_mb']:.0f} / "
        f"{r['rss_max_mb']:.0f} | flat |",
        f"| memory growth after warm-up (MB) | {r['rss_growth_mb']:+.1f} | flat: {'yes' if flat else 'NO'} |", ""])


def main(argv=None) -> int:
    ap = argparse.ArgumentParser(prog="crashseat soak", description=__doc__.splitlines()[0])
    ap.add_argument("--episodes", type=int, default=1_000_000)
    ap.add_argument("--num-envs", type=int, default=4096)
    ap.add_argument("--seed", type=int, default=0)
    ap.add_argument("--json", help="write the figures as JSON")
    ap.add_argument("--docs", help="docs folder whose RELIABILITY.md gets the soak section (default: the checkout's "
                                   "docs/ for a full run from a source checkout; otherwise nothing is written)")
    ap.add_argument("--no-md", action="store_true", help="do not write the Markdown section")
    args = ap.parse_args(argv)
    from crashseat_env.common.io import atomic_write_text, check_output_path, docs_folder

    from crashseat_env.envs.env import MAX_NUM_ENVS

    if args.episodes < 1 or args.num_envs < 1:
        raise ValueError(f"--episodes and --num-envs must be positive, got {args.episodes}, {args.num_envs}")
    if args.episodes > MAX_SOAK_EPISODES or args.num_envs > MAX_NUM_ENVS:
        raise ValueError(f"--episodes must be at most {MAX_SOAK_EPISODES} and --num-envs at most {MAX_NUM_ENVS}, "
                         f"got {args.episodes}, {args.num_envs}")
    if args.json:
        check_output_path(args.json)
    r = soak(args.episodes, args.num_envs, args.seed)
    print(json.dumps({k: v for k, v in r.items() if k != "randomize"}, indent=1))
    if args.json:
        atomic_write_text(args.json, json.dumps(r, indent=2) + "\n")
    # a shorter soak than the full million is a smoke run: it writes the document only when given --docs
    docs = None if args.no_md else docs_folder(args.docs, quick=args.episodes < 1_000_000)
    if docs is not None:
        from crashseat_env.common.io import write_section

        out_md = docs / "RELIABILITY.md"
        cmd = "crashseat soak" + ("" if args.episodes == 1_000_000 else f" --episodes {args.episodes}")
        write_section(out_md, "soak", render_section(r, cmd), title="# Reliability")
        print(f"wrote {out_md}")
    return 0 if r["non_finite"] == 0 and r["failed_to_end"] == 0 else 1


if __name__ == "__main__":  # pragma: no cover
    raise SystemExit(main())
