"""The training study of train.py (where the defaults in agents/hyperparams.py come from): its report.

The study's entries are sweep specs, ``benchmarks/sweeps/study-*.toml`` (named ``[entries.NAME]`` recipes over
each file's ``[base]``), and its searches ``benchmarks/sweeps/search*.toml``; ``crashseat sweep`` runs them
(crashseat_env/sweep.py, on Ray Tune: seeds, grids, searches, local or on a cluster, resumable; README
"Sweeps").  This module writes docs/TRAINING_STUDY.md from their results:

* the rows recorded before the sweeps, ``benchmarks/train_study_results.jsonl`` (each entry's best and final
  model scored on both grids of docs/RESULTS.md against the oracle bound; read as they are);
* the sweeps kept in ``benchmarks/sweeps/results/NAME/`` (tracked, so the report survives a fresh clone; the
  runs themselves stay in the sweep's folder): the ``results.jsonl``, ``summary.json`` (commands and wall
  times) and ``spec.json`` that ``crashseat sweep`` writes, copied there by ``--record``.

    crashseat sweep benchmarks/sweeps/search.toml --out runs/sweeps --max-concurrent 2
    python -m benchmarks.train_study --record runs/sweeps/search-lr-gamma-peak   # keep it, rewrite the report
    python -m benchmarks.train_study                      # rewrite docs/TRAINING_STUDY.md from the kept results
    python -m benchmarks.train_study --results runs/sweeps/x benchmarks/train_study_results.jsonl   # printed
    python -m benchmarks.train_study --replay runs/sweeps/search-lr-gamma-peak benchmarks/sweeps/s.toml

The document is written only by a full run from a source checkout (``crashseat_env.common.io.docs_folder``): with
``--results`` (other results than the kept ones) it is printed instead, unless ``--docs DIR`` says where.
Single runs on one seed: differences of a few per cent between entries are within seed noise (the document
shows the seed spread where an entry was repeated with other seeds).
"""
from __future__ import annotations

import argparse
import datetime
import json
import platform
import shutil
import sys
import tomllib
from pathlib import Path

import numpy as np

from crashseat_env.common.io import atomic_write_text, docs_folder
from crashseat_env.reports.results import ROBUST_MR_LAG_S, ROBUST_NOISE_STD

ROOT = Path(__file__).resolve().parents[1]
#: The rows of the study recorded before its entries became sweep specs (read, never appended to).
RESULTS_FILE = ROOT / "benchmarks" / "train_study_results.jsonl"
SPECS = ROOT / "benchmarks" / "sweeps"
#: The sweeps the report holds: one folder per sweep (``--record`` copies them here).
KEPT = SPECS / "results"
#: What ``--record`` copies of a sweep's folder (never its tune/ folder of runs and models).
SWEEP_FILES = ("results.jsonl", "summary.json", "spec.json", "results.md")


def load_results(path: Path) -> list[dict]:
    path = Path(path)
    return [json.loads(line) for line in path.read_text().splitlines() if line.strip()] if path.is_file() else []


# ----------------------------------------------------------------------------- the study's specs
#: The study's spec files in the order of the study (any other study-*.toml follows, by name).
STUDY_ORDER = ("study-1M", "study-3M", "study-10M", "study-10M-hist-edge", "study-robust", "study-offpolicy")


def study_specs(folder: Path = SPECS) -> list[Path]:
    order = {name: i for i, name in enumerate(STUDY_ORDER)}
    return sorted(Path(folder).glob("study-*.toml"), key=lambda p: (order.get(p.stem, len(order)), p.stem))


def study_entries(folder: Path = SPECS) -> dict:
    """name -> {"description", "spec" (its file), "overrides" (the file's base and the entry's keys, as written),
    "config" (the effective train.py config)} for every ``[entries.NAME]`` of the study's spec files."""
    from crashseat_env.sweep import apply_overrides, read_spec

    out = {}
    for path in study_specs(folder):
        plan = read_spec(path)
        raw = tomllib.loads(path.read_text())
        for entry in plan["entries"]:
            name = entry["label"]
            if name in out:
                raise ValueError(f"study entry {name!r} is in both {out[name]['spec'].name} and {path.name}")
            written = {k: v for k, v in raw.get("entries", {}).get(name, {}).items() if k != "description"}
            overrides = json.loads(json.dumps(raw.get("base", {})))
            for key, value in written.items():
                overrides[key] = {**overrides.get(key, {}), **value} if isinstance(value, dict) else value
            out[name] = {"description": entry["description"], "spec": path, "overrides": overrides,
                         "config": apply_overrides(plan["base"], entry["overrides"])}
    return out


# ----------------------------------------------------------------------------- sweeps
def sweep_folder(path) -> Path | None:
    """The sweep folder ``path`` names (the folder, or its results.jsonl), or None if it is not one."""
    path = Path(path)
    folder = path if path.is_dir() else path.parent if path.name == "results.jsonl" else None
    return folder if folder is not None and (folder / "results.jsonl").is_file() and (folder / "spec.json").is_file() \
        else None


def load_sweep(folder: Path) -> dict:
    folder = Path(folder)
    summary = folder / "summary.json"
    return {"folder": folder, "plan": json.loads((folder / "spec.json").read_text()),
            "summary": json.loads(summary.read_text()) if summary.is_file() else None,
            "rows": load_results(folder / "results.jsonl")}


def kept_sweeps(folder: Path = KEPT) -> list[Path]:
    return sorted(p for p in Path(folder).glob("*") if sweep_folder(p)) if Path(folder).is_dir() else []


def record(folder, kept: Path | None = None) -> Path:
    """Copy a sweep's result files (not its runs) into ``kept/NAME/`` (default: :data:`KEPT`), the results the
    report holds."""
    kept = KEPT if kept is None else kept
    src = sweep_folder(folder)
    if src is None:
        raise ValueError(f"--record: {str(folder)!r} is not a sweep folder (results.jsonl and spec.json of "
                         "crashseat sweep)")
    name = json.loads((src / "spec.json").read_text())["name"]
    dest = Path(kept) / name
    if dest.resolve() == src.resolve():
        return dest
    dest.mkdir(parents=True, exist_ok=True)
    for file in SWEEP_FILES:
        if (src / file).is_file():
            shutil.copyfile(src / file, dest / file)
    return dest


def _comparable(config: dict) -> str:
    """A trial's config without where its run went: what two sweeps' trials share when they ran the same."""
    return json.dumps({k: v for k, v in config.items() if k not in ("out", "name")}, sort_keys=True)


def toml_value(v) -> str:
    if isinstance(v, bool):
        return "true" if v else "false"
    if isinstance(v, int):
        return f"{v:_}" if abs(v) >= 10_000 else str(v)
    if isinstance(v, float):
        return repr(v)
    if isinstance(v, str):
        return json.dumps(v)
    if isinstance(v, list):
        return "[" + ", ".join(toml_value(x) for x in v) + "]"
    if isinstance(v, dict):
        return "{" + ", ".join(f"{k} = {toml_value(x)}" for k, x in v.items()) + "}"
    raise ValueError(f"no TOML value for {v!r}")


def replay_spec(folder, name: str | None = None) -> str:
    """A spec of the trials of the sweep in ``folder`` (a search, say) as named entries, ``t1``, ``t2``, ... by
    trial id: the same configs run again, e.g. one after another (--max-concurrent 1) to time them."""
    from crashseat_env.agents.config import DEFAULT_CONFIG

    sweep = load_sweep(sweep_folder(folder) or folder)
    plan, rows = sweep["plan"], sorted(sweep["rows"], key=lambda r: r["trial"])
    seeds = sorted({r["seed"] for r in rows})
    name = name or f"{plan['name']}-replay"
    base = {k: v for k, v in plan["base"].items() if v != DEFAULT_CONFIG[k] and k not in ("seed", "out", "name")}
    if len(seeds) != 1:
        raise ValueError(f"--replay: the sweep {plan['name']!r} ran seeds {seeds}; a replay takes a sweep of one seed")
    description = f"The {len(rows)} trial configs of the sweep {plan['name']} again, as named entries."
    lines = [f"# The {len(rows)} trial configs of the sweep {plan['name']!r} as named entries, by trial id",
             "# (written by python -m benchmarks.train_study --replay from its results.jsonl): the same train.py",
             "# runs again.", f"name = {json.dumps(name)}", f"description = {json.dumps(description)}",
             f"seeds = {toml_value(seeds)}", "", "[base]"]
    lines += [f"{k} = {toml_value(v)}" for k, v in base.items()]
    for i, r in enumerate(rows, 1):
        what = f"trial {r['trial']} of {plan['name']}: {r['entry']}"
        lines += ["", f"[entries.t{i}]", f"description = {json.dumps(what)}"]
        lines += [f"{json.dumps(k)} = {toml_value(v)}" for k, v in r["overrides"].items()]
    return "\n".join(lines) + "\n"


# ----------------------------------------------------------------------------- the report
def _fmt(v, fmt: str) -> str:
    return "-" if v is None else f"{v:{fmt}}"


def _value(v) -> str:
    if isinstance(v, float):
        return f"{v:.4g}"
    return v if isinstance(v, str) else json.dumps(v)


def _commands(summary: dict | None) -> list[str]:
    out = []
    for s in (summary or {}).get("segments") or []:
        cache = s.get("cache_dir")
        out.append((f"CRASHSEAT_CACHE_DIR={cache} " if cache else "") + s["command"])
    return out


def sweep_section(sweep: dict, entries: dict) -> list[str]:
    """The report's part for one sweep: what it is, the commands that made it and their wall time, one line
    per trial (a search: sorted by validation score, its sampled values in columns) and its best trial."""
    from crashseat_env.sweep import wall_line

    plan, summary, rows = sweep["plan"], sweep["summary"], sweep["rows"]
    search = plan.get("search")
    L = [f"### {plan['name']}", ""]
    if plan.get("description"):
        L += [plan["description"], ""]
    spec = (summary or {}).get("spec")
    env_ids = sorted({s.get("env_id") for s in (summary or {}).get("segments") or [] if s.get("env_id")})
    made = ", ".join([f"spec `{spec}`"] * bool(spec) + [f"on {', '.join(env_ids)}"] * bool(env_ids))
    commands = _commands(summary)
    if commands:
        L += [f"Made by ({made}):" if made else "Made by:", "", "```bash", *commands, "```", ""]
    if wall_line(summary):
        L += [wall_line(summary), ""]
    if search:
        space = list(search["space"])
        how = {"asha": "ASHA early stopping", "none": "no early stopping"}[search["scheduler"]]
        algorithm = (summary or {}).get("search_algorithm") or (
            f"algorithm {search['algorithm']!r}: Optuna's TPE when optuna is installed, its first "
            f"{search['startup_trials']} samples random")
        L += [f"A search of {search['num_samples']} samples ({algorithm}; {how}) over "
              + ", ".join(f"`{k}` {json.dumps(search['space'][k])}" for k in space)
              + f", on seed {plan['seeds'][0]}, selecting on the validation score (never on the scored grids). "
              "Trials by validation score:", ""]
        head = ["trial", *[f"`{k}`" for k in space]]
        order = sorted(rows, key=lambda r: (r["validation_score"] is None, r["validation_score"] or 0.0))
    else:
        # a spec without named entries runs its [base] alone: not the study's entry that happens to be named base
        implicit = [e["label"] for e in plan["entries"]] == ["base"] and not plan["entries"][0].get("overrides")
        described = {e["label"]: e.get("description") or ("the spec's [base]" if implicit else
                                                          entries.get(e["label"], {}).get("description", ""))
                     for e in plan["entries"]}
        head = ["entry", "what it tests", "seed"] if any(described.values()) else ["entry", "seed"]
        order = rows
    head += ["status", "validation score", "mean peak/bound", "worst peak/bound", "hits", "train s"]
    text = {"trial", "entry", "what it tests", "status"}
    L += ["| " + " | ".join(head) + " |", "|" + "|".join("---" if h in text else "---:" for h in head) + "|"]
    for r in order:
        if search:
            cells = [r["trial"], *[_value(r["overrides"].get(k)) for k in space]]
        else:
            what = [described.get(r["entry"], "")] if "what it tests" in head else []
            cells = [r["entry"], *what, str(r["seed"])]
        cells += [r["status"], _fmt(r["validation_score"], ".3f"), _fmt(r["mean_peak_over_bound"], ".3f"),
                  _fmt(r["worst_peak_over_bound"], ".3f"), _fmt(r["hits"], "d"), _fmt(r["train_s"], ".0f")]
        L.append("| " + " | ".join(cells) + " |")
    scored = [r for r in rows if r["validation_score"] is not None]
    if search and scored:
        best = min(scored, key=lambda r: r["validation_score"])
        L += ["", f"Best (lowest validation score, {best['validation_score']:.3f}): trial {best['trial']}, "
              + ", ".join(f"`{k}` = {best['overrides'][k]:.6g}" if isinstance(best["overrides"][k], float)
                          else f"`{k}` = {json.dumps(best['overrides'][k])}" for k in space)
              + f" over the spec's [base] (`{json.dumps(_base_overrides(plan))}`)."]
    return L + [""]


def _base_overrides(plan: dict) -> dict:
    from crashseat_env.agents.config import DEFAULT_CONFIG

    return {k: v for k, v in plan["base"].items() if v != DEFAULT_CONFIG.get(k) and k not in ("seed", "out", "name")}


def same_trials(sweeps: list[dict]) -> list[str]:
    """Lines comparing the wall times of sweeps that ran the same trial configs (a search and its replay)."""
    from collections import Counter

    L = []
    keyed = [(s, Counter(_comparable(r["config"]) for r in s["rows"])) for s in sweeps if s["rows"]]
    for i, (a, ca) in enumerate(keyed):
        for b, cb in keyed[i + 1:]:
            if ca != cb:
                continue
            wa, wb = ((s["summary"] or {}).get("wall_s") for s in (a, b))
            if wa is None or wb is None:
                continue
            ra = {_comparable(r["config"]): r["validation_score"] for r in a["rows"]}
            diffs = [abs(ra[_comparable(r["config"])] - r["validation_score"]) for r in b["rows"]
                     if r["validation_score"] is not None and ra.get(_comparable(r["config"])) is not None]

            def how(s):
                m = s["summary"].get("max_concurrent")
                cpus = s["summary"]["segments"][0].get("cpus")
                return (f"`{s['plan']['name']}` ({'at most ' + str(m) if m else 'one per CPU'} at a time on "
                        f"{cpus:g} CPUs)")
            L.append(f"The same {sum(ca.values())} trial configs took {wa:.0f} s of wall time as {how(a)} and "
                     f"{wb:.0f} s as {how(b)}: the second took {wb / wa:.2f} times as long"
                     + (f"; the validation scores of the same configs differ by at most {max(diffs):.3g}" if diffs
                        else "") + ".")
    return L


def _score_cells(rec: dict, models) -> list[str]:
    """Mean and worst peak/oracle, mean peak/IARV and hits of each of ``models`` in ``rec`` ('-' if missing)."""
    cells = []
    for m in models:
        s = rec.get(m)
        cells += ([f"{s['mean_oracle']:.3f}", f"{s['worst_oracle']:.3f}", f"{s['mean_iarv']:.3f}",
                   str(s["end_stop_hits"])] if s else ["-"] * 4)
    return cells


def _validation_cell(rec: dict) -> str:
    """The best model's validation score (agents.selection; lower is better) for a run selected by it, else '-'."""
    sel = rec.get("selection") or {}
    return f"{sel['score']:.3f}" if sel.get("select_by") == "validation" else "-"


#: What the study found, in words (the figures quoted are rows of the tables this report writes below them).
#: Every row was measured on CrashSeat-v0, before the physics corrections of v1 (the MR device limit).
FINDINGS = """The
PPO rollout sizes (64 systems, n_steps 128, batch 2048, 5 epochs) are the
first configuration that trained stably.  At equal experience (1M steps of
1 ms) the study then compared the exploration noise (initial std 1, e^-1.5,
gSDE), the discount and GAE horizon (gamma 0.995 / lambda 0.95 against
0.999 / 0.98: at 1 ms per step the former's credit horizon of about 20 steps
is shorter than the 30-60 ms between a command and the lumbar peak it
shapes) and holding each decision for 2 or 5 ms.  An initial std of e^-1.5
was the one large gain (std 1 saturates the command at random every
millisecond); gamma 0.999 / lambda 0.98 was a small further one; gSDE and
5 ms decisions were worse, 2 ms decisions about as good in less wall time.
At 3M steps, 256 systems, 128x128 networks, a
linear learning-rate decay, a larger peak weight and wider pulse ranges
did no better than the seed-to-seed spread (1.080-1.093 mean peak/bound
over 3 seeds); 10M steps on 256 systems did a little better (1.074 and
1.096 over 2 seeds).  The two changes that helped at 10M steps are not
hyperparameters of the algorithm but of train.py (its defaults since):
showing the policy its observations 2, 5, 10 and 20 ms ago
(``history_lags``: 1.071 and 1.066 over 2 seeds, and far fewer end-stop
touches; under sensor noise and MR lag the gain is large) and moving the
training pulse ranges out to 27-50 ft/s and 27-51 g, so that the
evaluation's mildest pulse (30 ft/s, 30 g) is no longer the corner of the
training set (1.048, 1.065 and 1.062 over 3 seeds, worst case 1.16-1.19
instead of 1.23).  Wider still (24 ft/s, 24 g), a 40-120 kg occupant range, a 40 ms
lag, an end-stop event weight of 0.3, peak_rel on top of peak, selecting
the best model by the bound, 128x128 networks and 10 PPO epochs were no
better (one or two seeds each).  Over three seeds each, a peak weight of 3,
the ``stopping`` observation and both together were no better either
(three-seed averages of mean plus worst peak/bound 2.220, 2.231 and 2.220
against 2.235; the seed-to-seed spread is about 0.02), nor, with one seed each, were 20M
steps, equipment up to 25 kg, a learning rate of 1e-4, a clip range of
0.1, gamma 1 or 512 systems, nor, over two seeds, drawing every training
range with arcsine density so that the edges and corners of the box come
up more often (``range_sampling``: 1.056/1.195 and 1.079/1.176).  For a robust run, keeping the best model by grid
evaluations under the run's own noise and mean lag (``eval_condition``,
train.py's default since) kept a better model for seed 0 (mean/worst
peak/bound under noise and lag 1.059/1.145 against 1.071/1.161) and the
same one for seed 1.  The ``stopping`` observation on top of that was no
better under noise (three-seed averages 1.060/1.146 against 1.061/1.145).
Keeping the best model on 48 validation crashes drawn from the training
ranges instead of on the default grid (``select_by`` validation, train.py's
default since, agents/selection.py) was adopted because the grids that
docs/RESULTS.md scores then stay unseen by the selection, at no measurable
cost: over three seeds the average of mean plus worst peak/bound was 2.220
against 2.235 nominal (seed 0: 1.039/1.158 against 1.048/1.186) and 2.212
against 2.206 robust, under noise and lag (seed 0: 1.064/1.154 against
1.059/1.145); the rule, set before the third seeds ran, was to adopt it
unless it was worse by more than 0.01.  Lowering the IARV exceedance weight
from 10 to 3 or 1 was worse (1.077/1.234 and 1.085/1.261, one seed each).
With validation selection, a peak weight of 3 (no better than 1 over three
seeds when the default grid selected) gave 1.046/1.180, 1.043/1.102 and
1.059/1.133 over seeds 0-2 (average of mean plus worst 2.187 against 2.220),
and lower validation scores too (2.322, 2.176, 2.240 against 2.270, 2.284,
2.298); agents/configs/pretrained.toml ships the run with the lowest
validation score of those six, peak 3 seed 1.  That recipe (256 systems,
batch 8192, peak 3, validation selection) became train.py's default, for 6M
steps: on v1, seeds 0-2 of it at 6M scored 1.049/1.148, 1.066/1.181 and
1.050/1.120 over both grids (the old 3M, 64-system default, seed 0: 1.061/1.207).
Tried and not kept: a reward paid per crash over its full-stroke
load (``peak_rel``), cloning the oracle before PPO (``imitation_scenarios``),
a scheduled or lower initial action noise, relative actions
(``action_mapping``) and observing the body's internal state; outside the
study, fine-tuning the old shipped model at a lower learning rate and an
evolution-strategies polish of it (both no better).  Figures are the best
model's mean peak/bound over both grids of docs/RESULTS.md.
Running torch, OpenMP and BLAS on one thread each is several times faster
on 2 cores than on two (train.py sets it).  SAC and TD3 use Stable-Baselines3's defaults with a larger
batch and gradient steps matched to the number of systems; SAC with them
(gamma 0.999, 1M steps) trained a worse policy than PPO in several times the
wall time, and so did TD3 (1.384 mean peak/bound against SAC's 1.244)."""




INTRO = ("Every entry is `train.py` with the overrides shown: the study's entries are named recipes of the sweep "
         "specs `benchmarks/sweeps/study-*.toml` (run by `crashseat sweep`; the list at the end gives each one's "
         "keys). Entries with '3M', '10M' or '20M' in their name "
         "train for that many steps (3M was the train.py default, 6M is, 10M the shipped policies' recipe); all others have "
         "equal experience (1M simulated system-steps of 1 ms). Each row of the first tables is scored on the 40 "
         "scenarios of docs/RESULTS.md (default grid and "
         "held-out set) against the oracle bound. 'best' is the model kept by the periodic evaluation during "
         "training: on the default grid, which is part of the scored set, except in entries with select_by "
         "validation, which select on 48 crashes drawn from the training ranges and none of the scored ones; "
         "'final' is the last one. 'validation score' is the selection score of the best model of a run selected "
         "on the validation crashes (mean plus hit rate plus worst of peak/bound there, lower is better; runs with "
         "the same training ranges share the crashes, so their scores compare). "
         "Seeds: see the second table; the seed-to-seed spread of one entry is as large as most differences "
         "between entries, so read single-seed rows with care. 'train s' is the wall time of the learning "
         "itself; entries were often trained two or three at a time on the 2 cores, so it is a rough figure. "
         "'code' is the commit an entry ran on, '+changes' when the working tree differed from it (in rows "
         "recorded before the marker learned to ignore this document, the study's own rewrite of it also set "
         "the marker).")

SWEEPS_INTRO = ("Sweeps run by `crashseat sweep` (crashseat_env/sweep.py, on Ray Tune; README \"Sweeps\"), kept in "
                "`benchmarks/sweeps/results/` by `python -m benchmarks.train_study --record`. Each trial is one "
                "train.py run on the environment of its day (the rows above are CrashSeat-v0); its figures are "
                "train.py's final evaluation of its best model (kept on the validation crashes unless its config "
                "says otherwise) on the config's `final_eval_grid` (default: the presets x the four named pulses x "
                "0 and 20 kg, 24 scenarios, without the held-out set of the tables above) against the oracle "
                "bound; 'validation score' as above; 'train s' is the learning's wall time, with trials side by "
                "side when the sweep ran several at a time. A search selects on the validation score only, and ranks "
                "settings for its own budget: a search of half a million steps says little about a 10M-step recipe.")


def report(rows: list[dict], sweeps: list[dict], entries: dict, sources: list[str]) -> str:
    """docs/TRAINING_STUDY.md: the rows recorded before the sweeps (as they always were shown), then the sweeps."""
    L = ["# Training study", "",
         f"Written by `python -m benchmarks.train_study` from {', '.join(f'`{s}`' for s in sources)}; do not edit by "
         f"hand. Last written {datetime.datetime.now(datetime.timezone.utc).isoformat(timespec='seconds')} on "
         f"{platform.platform()} (Python {platform.python_version()}).", "", INTRO, "",
         "## What the study found", "", " ".join(FINDINGS.split()), "",
         "Every row below was measured on `CrashSeat-v0`, before the physics corrections of v1 (the MR device "
         "limit and the energy book); the shipped policies, re-measured on v1, are in docs/RESULTS.md.", "",
         "## Entries", "",
         "| entry | what it tests | seed | code | train s | validation score | best: mean/oracle | worst/oracle "
         "| mean/IARV | hits | final: mean/oracle | worst/oracle | mean/IARV | hits |",
         "|---|---|---:|---|---:|---:|---:|---:|---:|---:|---:|---:|---:|---:|"]
    for r in rows:
        what = entries.get(r["name"], {}).get("description", "(entry in no study spec)")
        L.append(f"| {r['name']} | {what} | {r['seed']} | {r.get('commit', '?')} | {r['train_wall_s']:.0f} | "
                 f"{_validation_cell(r)} | " + " | ".join(_score_cells(r, ("best_model", "final_model"))) + " |")
    robust_rows = [r for r in rows if r.get("best_model_robust")]
    if robust_rows:
        L += ["", "## Under sensor noise and MR lag", "",
              f"Entries trained with noise or lag, scored again under the robustness condition of docs/RESULTS.md "
              f"(noise {ROBUST_NOISE_STD:g}, lag {ROBUST_MR_LAG_S * 1000:g} ms; the bound is the oracle re-solved "
              "with the lag).", "",
              "| entry | seed | validation score | best: mean/oracle | worst/oracle | mean/IARV | hits | "
              "final: mean/oracle | worst/oracle | mean/IARV | hits |",
              "|---|---:|---:|---:|---:|---:|---:|---:|---:|---:|---:|"]
        for r in robust_rows:
            L.append(f"| {r['name']} | {r['seed']} | {_validation_cell(r)} | "
                     + " | ".join(_score_cells(r, ("best_model_robust", "final_model_robust"))) + " |")
    L += ["", "## Across seeds", "",
          "Best models, per entry over the seeds run: the mean and the range (lowest to highest).", "",
          "| entry | seeds | mean/oracle | worst/oracle | mean/IARV | hits |", "|---|---:|---|---|---|---|"]
    for name in dict.fromkeys(r["name"] for r in rows):
        runs = [r["best_model"] for r in rows if r["name"] == name and r.get("best_model")]
        if not runs:
            continue
        cells = []
        for key, fmt in (("mean_oracle", ".3f"), ("worst_oracle", ".3f"), ("mean_iarv", ".3f"), ("end_stop_hits", ".1f")):
            v = np.array([x[key] for x in runs], dtype=float)
            cells.append(f"{v.mean():{fmt}} ({v.min():{fmt}}-{v.max():{fmt}})" if len(v) > 1 else f"{v[0]:{fmt}}")
        L.append(f"| {name} | {len(runs)} | " + " | ".join(cells) + " |")
    if sweeps:
        L += ["", "## Sweeps", "", SWEEPS_INTRO, ""]
        compare = same_trials(sweeps)
        if compare:
            L += [*compare, ""]
        for sweep in sweeps:
            L += sweep_section(sweep, entries)
    L += ["", "Overrides of each entry (layered over `train.DEFAULT_CONFIG`; its spec file's `[base]` and its own "
              "keys):", ""]
    for spec in dict.fromkeys(e["spec"] for e in entries.values()):
        L.append(f"* `{spec.relative_to(ROOT) if spec.is_relative_to(ROOT) else spec}`:")
        for name, e in entries.items():
            if e["spec"] == spec:
                L.append(f"  * `{name}`: `{json.dumps(e['overrides'])}`")
    L.append("")
    return "\n".join(L)


def write_report(results, docs: Path | None, kept=None, specs: Path = SPECS) -> tuple[str, Path | None]:
    """The report of ``results`` (the study's rows files and sweep folders; default: the recorded rows and the
    kept sweeps), written to ``docs/TRAINING_STUDY.md`` (or only returned when ``docs`` is None)."""
    if results is None:
        results = [RESULTS_FILE, *kept_sweeps(KEPT if kept is None else kept)]
    rows, sweeps, sources = [], [], []
    for path in map(Path, results):
        folder = sweep_folder(path)
        if folder is not None:
            sweeps.append(load_sweep(folder))
        elif path.is_file():
            rows += load_results(path)
        else:
            raise ValueError(f"--results: {str(path)!r} is neither a results file nor a sweep folder of crashseat "
                             "sweep (results.jsonl and spec.json)")
        sources.append(str(path.relative_to(ROOT)) if path.resolve().is_relative_to(ROOT) else str(path))
    text = report(rows, sweeps, study_entries(specs), sources)
    if docs is None:
        return text, None
    path = Path(docs) / "TRAINING_STUDY.md"
    atomic_write_text(path, text)
    return text, path


def main(argv=None) -> int:
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("--results", nargs="+", metavar="PATH",
                    help="results to report: the study's rows files (JSON lines) and sweep folders (or their "
                         "results.jsonl) of crashseat sweep; default: benchmarks/train_study_results.jsonl and "
                         "every sweep kept in benchmarks/sweeps/results/ (then the report is written to docs/)")
    ap.add_argument("--record", nargs="+", metavar="SWEEP",
                    help="first keep these sweep folders' results in benchmarks/sweeps/results/NAME/")
    ap.add_argument("--docs", help="folder to write TRAINING_STUDY.md into (default: the checkout's docs/ on a "
                                   "run over the default results; else the report is printed)")
    ap.add_argument("--replay", nargs=2, metavar=("SWEEP", "SPEC"),
                    help="write SPEC, a spec of the trial configs of the sweep SWEEP as named entries (to run them "
                         "again, e.g. one at a time), and stop")
    args = ap.parse_args(argv)
    try:
        if args.replay:
            src, dest = args.replay
            if sweep_folder(src) is None:
                raise ValueError(f"--replay: {src!r} is not a sweep folder (results.jsonl and spec.json)")
            atomic_write_text(dest, replay_spec(src, Path(dest).stem))
            print(f"wrote {dest}")
            return 0
        docs = docs_folder(args.docs, quick=args.results is not None)
        for folder in args.record or []:
            print(f"kept {folder} in {record(folder)}")
        text, path = write_report(args.results, docs)
    except ValueError as exc:
        print(f"train_study: error: {exc}", file=sys.stderr)
        return 2
    if path is None:
        print(text)
    else:
        print(f"wrote {path}")
    return 0


if __name__ == "__main__":
    sys.exit(main())
