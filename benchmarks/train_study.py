"""Hyperparameter study of train.py: where the defaults in agents/hyperparams.py come from.

Each entry of :data:`STUDY` is a train.py config (the keys of ``train.DEFAULT_CONFIG``) layered over the
defaults; every entry is trained with the same seed and then scored, best and final model alike, on the
default grid and the held-out set of docs/RESULTS.md against the oracle bound.  Results are appended to
``<out>/study.jsonl`` as they finish (a study can be interrupted and continued: finished entries are
skipped), and docs/TRAINING_STUDY.md is rewritten from that file after every entry.

    python -m benchmarks.train_study                    # every entry (tens of minutes on 2 cores)
    python -m benchmarks.train_study --only ar5 base    # some entries
    python -m benchmarks.train_study --report           # rewrite the document from the results so far

Single runs on one seed: differences of a few per cent between entries are within seed noise (the
document shows the seed spread where an entry was repeated with other seeds).
"""
from __future__ import annotations

import argparse
import datetime
import json
import platform
import subprocess
import sys
import time
from pathlib import Path

import numpy as np

ROOT = Path(__file__).resolve().parents[1]

#: name -> (what it tests, config overrides).  Budgets are in simulated milliseconds of experience alike
#: (total_timesteps x action_repeat = 1M system-steps), so entries compare at equal experience.
STUDY = {
    "base": ("the defaults before this study: decide every 1 ms, initial policy std 1", {"action_repeat": 1}),
    "sde": ("1 ms, generalised state-dependent exploration (gSDE), std e^-2",
            {"action_repeat": 1, "algo_kwargs": {"use_sde": True, "sde_sample_freq": 4},
             "policy_kwargs": {"log_std_init": -2.0}}),
    "lowstd": ("1 ms, initial policy std e^-1.5 = 0.22", {"action_repeat": 1, "policy_kwargs": {"log_std_init": -1.5}}),
    "lowstd-g999": ("as lowstd, gamma 0.999, GAE lambda 0.98",
                    {"action_repeat": 1, "algo_kwargs": {"gamma": 0.999, "gae_lambda": 0.98},
                     "policy_kwargs": {"log_std_init": -1.5}}),
    "ar2": ("as lowstd, decide every 2 ms", {"action_repeat": 2, "total_timesteps": 500_000, "eval_every": 50_000,
                                             "checkpoint_every": 50_000, "policy_kwargs": {"log_std_init": -1.5}}),
    "ar5": ("as lowstd, decide every 5 ms, gamma 0.99",
            {"action_repeat": 5, "total_timesteps": 200_000, "eval_every": 20_000, "checkpoint_every": 20_000,
             "algo_kwargs": {"gamma": 0.99}, "policy_kwargs": {"log_std_init": -1.5}}),
    "ar5-256env": ("as ar5 with 256 systems, n_steps 64, batch 4096",
                   {"action_repeat": 5, "total_timesteps": 200_000, "eval_every": 20_000, "checkpoint_every": 20_000,
                    "num_envs": 256, "algo_kwargs": {"gamma": 0.99, "n_steps": 64, "batch_size": 4096},
                    "policy_kwargs": {"log_std_init": -1.5}}),
}


def score(model_path: Path) -> dict:
    """Mean and worst peak / oracle, mean peak / IARV and end-stop hits over both grids of docs/RESULTS.md."""
    from agents import load_sb3_policy
    from crashseat_env import evaluate as ev
    from crashseat_env.cli import resolve_policy
    from crashseat_env.results import _grids

    policy = load_sb3_policy(model_path)
    ratios, iarv, hits, paper = [], [], 0, {}
    for gname, grid in _grids().items():
        oracle = ev.run_policy(resolve_policy("oracle"), grid)["records"]
        for r, o in zip(ev.run_policy(policy, grid)["records"], oracle):
            ratios.append(r["peak_lumbar_N"] / o["peak_lumbar_N"])
            iarv.append(r["lumbar_iarv_ratio"])
            hits += bool(r["end_stop_hit"])
            if gname == "default" and r["pulse"] == "paper" and r["equipment_kg"] == 0:
                paper[r["occupant"]] = round(r["lumbar_iarv_ratio"], 3)
    return {"mean_oracle": float(np.mean(ratios)), "worst_oracle": float(np.max(ratios)),
            "mean_iarv": float(np.mean(iarv)), "end_stop_hits": hits, "scenarios": len(ratios),
            "paper_iarv": paper}


def run_entry(name: str, overrides: dict, out: Path, seed: int) -> dict:
    cfg = out / "configs" / f"{name}-seed{seed}.json"
    cfg.parent.mkdir(parents=True, exist_ok=True)
    cfg.write_text(json.dumps({**overrides, "seed": seed}, indent=2) + "\n")
    t0 = time.time()
    proc = subprocess.run([sys.executable, str(ROOT / "train.py"), "--config", str(cfg), "--out", str(out / "runs"),
                           "--name", f"{name}-seed{seed}", "--force", "--no-final-eval"],
                          stdout=subprocess.DEVNULL, stderr=subprocess.PIPE, text=True)
    wall = time.time() - t0
    if proc.returncode:
        raise RuntimeError(f"study entry {name!r} failed:\n{proc.stderr[-3000:]}")
    run = out / "runs" / f"{name}-seed{seed}"
    rec = {"name": name, "seed": seed, "overrides": overrides, "wall_s": wall,
           "train_wall_s": json.loads((run / "training.json").read_text())["wall_s"]}
    for model in ("best_model", "final_model"):
        if (run / f"{model}.zip").is_file():
            rec[model] = score(run / f"{model}.zip")
    return rec


def load_results(out: Path) -> list[dict]:
    path = out / "study.jsonl"
    return [json.loads(line) for line in path.read_text().splitlines() if line.strip()] if path.is_file() else []


def write_report(out: Path, docs: Path) -> Path:
    from crashseat_env.cli import atomic_write_text

    rows = load_results(out)
    L = ["# Training study", "",
         "Written by `python -m benchmarks.train_study` from its results file; do not edit by hand. "
         f"Last written {datetime.datetime.now(datetime.timezone.utc).isoformat(timespec='seconds')} on "
         f"{platform.platform()} (Python {platform.python_version()}).", "",
         "Every entry is `train.py` with its defaults and the overrides shown, at equal experience "
         "(1M simulated system-steps of 1 ms), scored on the 40 scenarios of docs/RESULTS.md (default grid and "
         "held-out set) against the oracle bound. 'best' is the model kept by the grid evaluation during "
         "training (it selects on the default grid, which is part of the scored set); 'final' is the last one. "
         "One seed per entry unless stated: differences of a few per cent are within seed noise.", "",
         "| entry | what it tests | seed | train s | best: mean/oracle | worst/oracle | mean/IARV | hits "
         "| final: mean/oracle | worst/oracle | mean/IARV | hits |",
         "|---|---|---:|---:|---:|---:|---:|---:|---:|---:|---:|---:|"]
    for r in rows:
        what = STUDY.get(r["name"], ("(entry no longer in STUDY)", {}))[0]
        cells = []
        for m in ("best_model", "final_model"):
            s = r.get(m)
            cells += ([f"{s['mean_oracle']:.3f}", f"{s['worst_oracle']:.3f}", f"{s['mean_iarv']:.3f}",
                       str(s["end_stop_hits"])] if s else ["-"] * 4)
        L.append(f"| {r['name']} | {what} | {r['seed']} | {r['train_wall_s']:.0f} | " + " | ".join(cells) + " |")
    L += ["", "Overrides of each entry (layered over `train.DEFAULT_CONFIG`):", ""]
    for name, (what, over) in STUDY.items():
        L.append(f"* `{name}`: `{json.dumps(over)}`")
    L.append("")
    path = docs / "TRAINING_STUDY.md"
    atomic_write_text(path, "\n".join(L))
    return path


def main(argv=None) -> int:
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("--only", nargs="+", metavar="NAME", help=f"entries to run (default: all of {', '.join(STUDY)})")
    ap.add_argument("--seeds", nargs="+", type=int, default=[0], help="seeds to run each entry with (default: 0)")
    ap.add_argument("--out", default=str(ROOT / "runs" / "study"), help="folder for runs and study.jsonl")
    ap.add_argument("--docs", default=str(ROOT / "docs"))
    ap.add_argument("--report", action="store_true", help="only rewrite the document from the results so far")
    args = ap.parse_args(argv)
    names = args.only or list(STUDY)
    unknown = [n for n in names if n not in STUDY]
    if unknown:
        print(f"train_study: error: unknown entries {unknown}; valid: {', '.join(STUDY)}", file=sys.stderr)
        return 2
    out, docs = Path(args.out), Path(args.docs)
    if not docs.is_dir():
        print(f"train_study: error: docs folder {str(docs)!r} does not exist", file=sys.stderr)
        return 2
    out.mkdir(parents=True, exist_ok=True)
    if not args.report:
        done = {(r["name"], r["seed"]) for r in load_results(out)}
        for seed in args.seeds:
            for name in names:
                if (name, seed) in done:
                    print(f"{name} seed {seed}: already in {out / 'study.jsonl'}, skipped")
                    continue
                print(f"{name} seed {seed}: training ...", flush=True)
                rec = run_entry(name, STUDY[name][1], out, seed)
                with open(out / "study.jsonl", "a") as fh:
                    fh.write(json.dumps(rec) + "\n")
                best = rec.get("best_model", {})
                print(f"{name} seed {seed}: {rec['train_wall_s']:.0f} s, best mean/oracle "
                      f"{best.get('mean_oracle', float('nan')):.3f}", flush=True)
                write_report(out, docs)
    print(f"wrote {write_report(out, docs)}")
    return 0


if __name__ == "__main__":
    sys.exit(main())
