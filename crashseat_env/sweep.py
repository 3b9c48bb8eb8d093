"""Sweeps of ``train.py`` runs on Ray Tune: the engine of ``crashseat sweep SPEC.toml``.

This module owns the sweep spec (read and checked here, before Ray starts: a bad key or value is one line
naming it), the trials (each one ``train.main`` of ``crashseat_env.agents.train``, the function ``python train.py`` and
``crashseat train`` call, in-process in a Ray worker, with its run folder inside the trial's folder) and the
results of a sweep, ``DIR/NAME/``:

* ``results.jsonl``: one row per trial (``trial``, ``entry``, ``seed``, ``status``, ``validation_score``, the
  scored-grid figures of train.py's final evaluation ``mean_peak_over_bound``, ``worst_peak_over_bound`` and
  ``hits``, ``train_s``, the trial's ``overrides`` of the base and its effective ``config``), rewritten
  atomically as trials end;
* ``results.md``: one line per entry across its seeds (mean and range), and the sweep's wall time;
* ``summary.json``: the spec file, ``--max-concurrent``, and per run of the command (``segments``: the first and
  each ``--resume``) the command line, its start, its wall time (``wall_s``; null when it was cut off), the Ray
  cluster's CPUs and the machine;
* ``tune/``: Ray Tune's experiment (its state, one folder per trial with Tune's TensorBoard logs, the trial's
  train.py run folder ``run/`` with its own TensorBoard logs, and ``train.log``), which ``--resume`` restores
  without rerunning finished trials (through Tune's public ``Tuner.restore``: the resumed sweep keeps the settings
  it started with, ``--max-concurrent`` included); an interrupted trial continues from its train.py checkpoint.

The spec (TOML)::

    name = "lr-gamma"                  # the sweep's folder under --out
    seeds = [0, 1, 2]                  # every entry runs with each seed
    [base]                             # train.py config keys (agents/config.py TrainConfig)
    total_timesteps = 1_000_000
    [entries.lowstd]                   # optional: named recipes over the base (each one an entry, or with a
    description = "initial std e^-1.5" # [grid], each one times every grid point); a description for reports
    policy_kwargs = {log_std_init = -1.5}
    [entries.g999]
    algo_kwargs = {gamma = 0.999, gae_lambda = 0.98}
    [grid]                             # optional: the cartesian product of these values
    "algo_kwargs.gamma" = [0.995, 0.999]
    net = [[64, 64], [128, 128]]
    [search]                           # optional, instead of [grid] and [entries], with one seed
    num_samples = 8
    metric = "validation_score"        # the only one: a search never selects on the scored grids
    scheduler = "asha"                 # or "none" (the default); ASHA's grace_period (evaluations, default 1)
    reduction_factor = 2               # and reduction_factor (default 2) may be set too
    algorithm = "auto"                 # Optuna TPE when optuna is installed (else random), "optuna", "random"
    startup_trials = 4                 # TPE's random samples first (default: half of num_samples, at most 10)
    [search.space]
    "algo_kwargs.learning_rate" = {loguniform = [1e-4, 1e-3]}
    "reward_weights.peak" = {uniform = [1.0, 5.0]}
    "algo_kwargs.n_epochs" = {randint = [3, 10]}      # both ends included
    observe = {choice = ["basic", "stopping"]}

Keys of a table-valued config key (``algo_kwargs``, ``policy_kwargs``, ``reward_weights``) are set one by one
as ``"table.key"`` and merged into the base's table.  A key set twice is an error naming both places, never a
silent choice: quoted ``"table.key"`` beside the nested ``table = {key = ...}`` (or inside a whole table's value),
a [grid] key that an entry sets too (the grid would replace the entry's value), and two entries (or grid points)
that run the same train.py config.  Ray (``pip install ".[sweep]"``) is imported only when a
sweep runs; the trials run the installed training code (or the train.py file given by ``--train``).
"""
from __future__ import annotations

import itertools
import json
import math
import os
import platform
import shutil
import sys
import time
import tomllib
from pathlib import Path

from .agents.config import DEFAULT_CONFIG, MAX_SEED, TrainConfig, flatten_sections
from crashseat_env.common.io import atomic_write_text

SPEC_KEYS = ("name", "description", "base", "entries", "grid", "seeds", "search")
SEARCH_KEYS = ("space", "num_samples", "metric", "scheduler", "algorithm", "grace_period", "reduction_factor",
               "startup_trials")
#: Config keys holding a table; their keys are swept one by one as "table.key".
TABLE_KEYS = ("algo_kwargs", "policy_kwargs", "reward_weights")
#: Config keys the sweep sets itself (seeds = [...]; the run folder inside the trial's folder).
SWEEP_SET = {"seed": "give the seeds as seeds = [...]", "out": "the sweep puts each run in its trial's folder",
             "name": "the sweep puts each run in its trial's folder"}
DISTRIBUTIONS = ("uniform", "loguniform", "randint", "choice")
METRIC = "validation_score"
#: The figures of train.py's final evaluation, on the scored grids: reported, never searched on.
SCORED = ("mean_peak_over_bound", "worst_peak_over_bound", "hits", "mean_peak_over_iarv")
THREAD_VARS = ("OMP_NUM_THREADS", "OPENBLAS_NUM_THREADS", "MKL_NUM_THREADS")
#: ``FILE.py:function`` called in each trial's worker before train.py is loaded (the tests put a cheap oracle
#: there through it); passed on to the workers with the thread settings and ``CRASHSEAT_CACHE_DIR``.
TRIAL_SETUP_VAR = "CRASHSEAT_SWEEP_TRIAL_SETUP"
TUNE_FOLDER = "tune"
#: The most trials one sweep runs at once (a cluster's worth; a machine runs one per core).
MAX_CONCURRENT = 1024
RUN_FOLDER = "run"
SUMMARY = "summary.json"
#: Written into a trial's folder when Tune ends it (completed or stopped early): what tells "stopped" (by the
#: scheduler) from "interrupted" (Ctrl-C, a lost machine) on disk, for the callback Tune restores on --resume too.
ENDED_MARKER = "tune_ended"
INSTALL_HINT = 'pip install ".[sweep]" in the checkout (ray[tune] and optuna)'


# ----------------------------------------------------------------------------- the spec
def _plain_name(name, where: str) -> str:
    if not isinstance(name, str) or not name or "/" in name or "\\" in name or name in (".", "..") \
            or name.startswith("."):
        raise ValueError(f"{where}: name must be a plain folder name (no path), got {name!r}")
    return name


def _written_keys(key: str, values) -> set:
    """The "table.key" config keys that setting ``key`` to any of ``values`` writes: a whole table
    (``algo_kwargs = {...}``, merged into the base's) writes each of its keys; any other key itself."""
    top, _, sub = key.partition(".")
    if sub or top not in TABLE_KEYS:
        return {key}
    return {f"{top}.{k}" for v in values if isinstance(v, dict) for k in v}


def _flatten(table: dict, what: str, where: str, leaf, values=lambda v: [v]) -> dict:
    """``{"algo_kwargs": {"gamma": v}}`` (TOML's dotted keys) as ``{"algo_kwargs.gamma": v}``; ``leaf(value)``
    says whether a table is itself a value (a distribution) rather than a table of keys; ``values(value)`` lists
    the values a key may take (a grid's list, a choice's options).  A key given twice (quoted ``"table.key"`` and
    nested, or inside a whole table's value too) is an error: only one of them would run."""
    out, spelled = {}, {}
    for key, value in table.items():
        if key in TABLE_KEYS and isinstance(value, dict) and not leaf(value):
            items = [(f"{key}.{sub}", v, f"{sub} inside the table {key} ({key}.{sub} = ..., {key} = "
                                         f"{{{sub} = ...}} or {what[:-1]}.{key}])") for sub, v in value.items()]
        else:
            items = [(key, value, f'"{key}"' if "." in key else key)]
        for flat, v, spelling in items:
            if flat in out:
                raise ValueError(f"{where}: {what} key {flat!r} is given twice, as {spelled[flat]} and as "
                                 f"{spelling}; only one would run: keep one")
            out[flat], spelled[flat] = v, spelling
    for key, value in out.items():
        if "." not in key and key in TABLE_KEYS:         # a whole table as the value: its keys are set too
            for flat in sorted(_written_keys(key, values(value)) & set(out)):
                raise ValueError(f"{where}: {what} key {flat!r} is given twice, as {spelled[flat]} and inside "
                                 f"a value of the whole table {key}; only one would run: keep one")
    for key in out:
        top, _, sub = key.partition(".")
        if sub and top not in TABLE_KEYS:
            raise ValueError(f"{where}: {what} key {key!r}: only the tables {', '.join(TABLE_KEYS)} take "
                             "'table.key' names")
        if top not in DEFAULT_CONFIG:
            raise ValueError(f"{where}: unknown config key {key!r} in {what}; valid: {', '.join(DEFAULT_CONFIG)}")
        if top in SWEEP_SET:
            raise ValueError(f"{where}: {what} may not set {top!r} ({SWEEP_SET[top]})")
    return out


def apply_overrides(config: dict, overrides: dict) -> dict:
    """``config`` with ``overrides`` (flat "table.key" names; a whole table is merged into the table)."""
    out = json.loads(json.dumps(config))
    for key, value in overrides.items():
        top, _, sub = key.partition(".")
        if sub:
            out[top] = {**(out.get(top) or {}), sub: value}
        elif top in TABLE_KEYS and isinstance(value, dict):
            out[top] = {**(out.get(top) or {}), **value}
        else:
            out[top] = value
    return out


def _check(config: dict, where: str) -> dict:
    try:
        return TrainConfig.from_dict(config, where=where).to_dict()
    except ValueError as exc:
        raise ValueError(f"{where}: {exc}") from None


def _label(overrides: dict, none: str = "base") -> str:
    """An entry's name: its overrides (``none`` for none), numbers to 4 significant figures."""
    def show(v):
        if isinstance(v, float):
            return f"{v:.4g}"
        return v if isinstance(v, str) else json.dumps(v, separators=(",", ":"))
    return " ".join(f"{k}={show(v)}" for k, v in overrides.items()) if overrides else none


def _is_distribution(v) -> bool:
    return isinstance(v, dict) and len(v) == 1 and next(iter(v)) in DISTRIBUTIONS


def _number(x) -> bool:
    return isinstance(x, (int, float)) and not isinstance(x, bool) and math.isfinite(x)


def _integer(x) -> bool:
    return isinstance(x, int) and not isinstance(x, bool)


def _search(search, base: dict, seeds: list, grid: dict, where: str) -> dict:
    if not isinstance(search, dict):
        raise ValueError(f"{where}: [search] must be a table, got {search!r}")
    unknown = sorted(set(search) - set(SEARCH_KEYS))
    if unknown:
        raise ValueError(f"{where}: unknown [search] key(s) {unknown}; valid: {', '.join(SEARCH_KEYS)}")
    if grid:
        raise ValueError(f"{where}: a [search] takes no [grid] (put the keys it holds fixed in [base])")
    if len(seeds) != 1:
        raise ValueError(f"{where}: a [search] runs on one seed (seeds = [{seeds[0]}]); rerun its best samples over "
                         f"seeds as a [grid] sweep, got seeds {seeds}")
    metric = search.get("metric", METRIC)
    if metric in SCORED:
        raise ValueError(f"{where}: [search] metric {metric!r} is measured on the scored grids; a search selects on "
                         f"the validation crashes only ({METRIC!r})")
    if metric != METRIC:
        raise ValueError(f"{where}: [search] metric must be {METRIC!r} (the validation score, lower is better), "
                         f"got {metric!r}")
    if base["select_by"] != "validation":
        raise ValueError(f"{where}: a [search] selects on the validation score: [base] select_by must be "
                         f"'validation' (the default), got {base['select_by']!r}")
    n = search.get("num_samples", 8)
    if not _integer(n) or not 1 <= n <= 100_000:
        raise ValueError(f"{where}: [search] num_samples must be a positive integer, got {n!r}")
    scheduler = search.get("scheduler", "none")
    if scheduler not in ("asha", "none"):
        raise ValueError(f"{where}: [search] scheduler must be 'asha' or 'none', got {scheduler!r}")
    algorithm = search.get("algorithm", "auto")
    if algorithm not in ("auto", "optuna", "random"):
        raise ValueError(f"{where}: [search] algorithm must be 'auto', 'optuna' or 'random', got {algorithm!r}")
    grace = search.get("grace_period", 1)
    if not _integer(grace) or grace < 1:
        raise ValueError(f"{where}: [search] grace_period (evaluations before ASHA may stop a trial) must be a "
                         f"positive integer, got {grace!r}")
    factor = search.get("reduction_factor", 2)
    if not _number(factor) or factor <= 1:
        raise ValueError(f"{where}: [search] reduction_factor must be a number above 1, got {factor!r}")
    startup = search.get("startup_trials", max(1, min(10, n // 2)))
    if not _integer(startup) or startup < 1:
        raise ValueError(f"{where}: [search] startup_trials must be a positive integer, got {startup!r}")
    space = search.get("space")
    if not isinstance(space, dict) or not space:
        raise ValueError(f"{where}: [search] needs a [search.space] table of parameters, e.g. "
                         "\"algo_kwargs.learning_rate\" = {loguniform = [1e-4, 1e-3]}")
    space = _flatten(space, "[search.space]", where, _is_distribution,
                     lambda d: d["choice"] if _is_distribution(d) and isinstance(d.get("choice"), list) else [])
    if "select_by" in space:
        raise ValueError(f"{where}: [search.space] may not vary select_by (the search selects on the validation score)")
    for key, dist in space.items():
        w = f"{where} [search.space] {key}"
        if not _is_distribution(dist):
            raise ValueError(f"{w}: must be one of {{uniform = [low, high]}}, {{loguniform = [low, high]}}, "
                             f"{{randint = [low, high]}} or {{choice = [values]}}, got {dist!r}")
        (kind, args), = dist.items()
        if kind == "choice":
            if not isinstance(args, list) or not args:
                raise ValueError(f"{w}: choice needs a non-empty list of values, got {args!r}")
            values = args
        else:
            ok = _integer if kind == "randint" else _number
            if not (isinstance(args, list) and len(args) == 2 and all(ok(x) for x in args) and args[0] < args[1]):
                raise ValueError(f"{w}: {kind} needs [low, high] {'integers' if kind == 'randint' else 'numbers'} "
                                 f"with low < high, got {args!r}")
            if kind == "loguniform" and args[0] <= 0:
                raise ValueError(f"{w}: loguniform needs low > 0, got {args!r}")
            values = args
        for v in values:
            _check(apply_overrides(base, {key: v}), f"{w} value {v!r}")
    return {"space": space, "num_samples": n, "metric": metric, "scheduler": scheduler, "algorithm": algorithm,
            "grace_period": grace, "reduction_factor": float(factor), "startup_trials": startup}


def _named_entries(table, base: dict, where: str) -> list[dict]:
    """The ``[entries.NAME]`` recipes of a spec (each a table of config overrides and an optional
    ``description``), checked over the base; one unnamed recipe without overrides when there are none."""
    if table is None:
        return [{"label": "", "overrides": {}, "description": ""}]
    if not isinstance(table, dict) or not table:
        raise ValueError(f"{where}: [entries] must be a table of named recipes ([entries.NAME] tables of config "
                         f"keys), got {table!r}")
    out = []
    for name, recipe in table.items():
        w = f"{where} [entries.{name}]"
        _plain_name(name, w)
        if " " in name or "=" in name:
            raise ValueError(f"{w}: an entry's name may not hold spaces or '=', got {name!r}")
        if not isinstance(recipe, dict):
            raise ValueError(f"{w}: must be a table of config keys, got {recipe!r}")
        recipe = dict(recipe)
        description = recipe.pop("description", "")
        if not isinstance(description, str):
            raise ValueError(f"{w}: description must be a string, got {description!r}")
        overrides = _flatten(recipe, f"[entries.{name}]", where, lambda v: False)
        config = _check(apply_overrides(base, overrides), w)
        for other in out:                   # two entries that run the same train.py config
            if other["config"] == config:
                same = ("the same overrides" if other["overrides"] == overrides else
                        f"overrides that differ only by [base]'s values: {_label(other['overrides'], 'none')} and "
                        f"{_label(overrides, 'none')}")
                raise ValueError(f"{where}: entries {other['label']!r} and {name!r} run the same train.py config "
                                 f"({same}); both would train identical trials: remove one or make them differ")
        out.append({"label": name, "overrides": overrides, "description": description, "config": config})
    for entry in out:
        del entry["config"]
    return out


def load_spec(data, where: str = "spec") -> dict:
    """The checked plan of a sweep spec (plain data): name, base config, entries (named recipes x grid points),
    seeds, search.
    Every grid point and search bound is validated through TrainConfig; errors are one line naming the key."""
    if not isinstance(data, dict):
        raise ValueError(f"{where} must hold a table, got {data!r}")
    unknown = sorted(set(data) - set(SPEC_KEYS))
    if unknown:
        raise ValueError(f"{where}: unknown key(s) {unknown}; valid: {', '.join(SPEC_KEYS)}")
    if "name" not in data:
        raise ValueError(f"{where}: needs a name (the sweep's folder under --out)")
    name = _plain_name(data["name"], where)
    description = data.get("description", "")
    if not isinstance(description, str):
        raise ValueError(f"{where}: description must be a string, got {description!r}")
    base = data.get("base", {})
    if not isinstance(base, dict):
        raise ValueError(f"{where}: [base] must be a table of train.py config keys, got {base!r}")
    base = flatten_sections(base, f"{where}: [base]")       # [base.env], [base.model], ...: the flat names
    for key in base:
        if key in SWEEP_SET:
            raise ValueError(f"{where}: [base] may not set {key!r} ({SWEEP_SET[key]})")
    base = _check({**DEFAULT_CONFIG, **base}, f"{where} [base]")
    if "seeds" not in data:
        raise ValueError(f"{where}: needs seeds = [...] (every entry runs with each seed)")
    seeds = data["seeds"]
    if not (isinstance(seeds, list) and seeds and all(_integer(s) and 0 <= s <= MAX_SEED for s in seeds)):
        raise ValueError(f"{where}: seeds must be a non-empty list of integers from 0 to {MAX_SEED}, got {seeds!r}")
    if len(set(seeds)) != len(seeds):
        raise ValueError(f"{where}: seeds must be distinct, got {seeds!r}")
    named = _named_entries(data.get("entries"), base, where)
    grid = data.get("grid", {})
    if not isinstance(grid, dict):
        raise ValueError(f"{where}: [grid] must be a table of key = [values], got {grid!r}")
    grid = _flatten(grid, "[grid]", where, lambda v: False, lambda v: v if isinstance(v, list) else [])
    for key, values in grid.items():
        if not isinstance(values, list) or not values:
            raise ValueError(f"{where}: [grid] {key} must be a non-empty list of values, got {values!r}")
        for v in values:
            _check(apply_overrides(base, {key: v}), f"{where} [grid] {key} value {v!r}")
    for recipe in named:                    # a grid key replaces an entry's value of it, which would never run
        written = set().union(*(_written_keys(k, [v]) for k, v in recipe["overrides"].items()))
        for key, values in grid.items():
            for flat in sorted(_written_keys(key, values) & written):
                raise ValueError(f"{where}: key {flat!r} is set by entry {recipe['label']!r} and by [grid]"
                                 f"{'' if flat == key else f' (inside its whole table {key})'}; the grid's "
                                 "values would replace the entry's, which would never run: set it in one place")
    entries, configs = [], {}
    for recipe in named:
        for combo in itertools.product(*grid.values()):
            point = dict(zip(grid, combo))
            overrides = {**recipe["overrides"], **point}
            label = " ".join(x for x in (recipe["label"], _label(point) if point else "") if x) or "base"
            config = json.dumps(_check(apply_overrides(base, overrides), f"{where} entry {label}"), sort_keys=True)
            entries.append({"label": label, "overrides": overrides, "description": recipe["description"]})
            configs.setdefault(config, []).append(label)
    labels = [e["label"] for e in entries]
    if len(set(labels)) != len(labels):
        repeated = sorted({label for label in labels if labels.count(label) > 1})
        raise ValueError(f"{where}: [grid] has repeated values (entries {repeated})")
    for same in configs.values():           # e.g. a grid's whole-table value holding only [base]'s values
        if len(same) > 1:
            raise ValueError(f"{where}: entries {same[0]!r} and {same[1]!r} run the same train.py config; both "
                             "would train identical trials: remove one of the [grid] values or make them differ")
    if "search" in data and data.get("entries"):
        raise ValueError(f"{where}: a [search] takes no [entries] (put the keys it holds fixed in [base])")
    search = None if "search" not in data else _search(data["search"], base, seeds, grid, where)
    return {"name": name, "description": description, "base": base, "entries": entries, "seeds": list(seeds),
            "search": search}


def read_spec(path) -> dict:
    """The checked plan of the spec file ``path`` (TOML)."""
    path = Path(path)
    if not path.is_file():
        raise ValueError(f"sweep spec {str(path)!r} does not exist")
    try:
        data = tomllib.loads(path.read_text())
    except (tomllib.TOMLDecodeError, UnicodeDecodeError) as exc:
        raise ValueError(f"sweep spec {str(path)!r} is not valid TOML: {exc}") from None
    return load_spec(data, where=str(path))


def trial_overrides(plan: dict, tune_config: dict) -> dict:
    """The overrides of one trial: its grid point, then its sampled search values."""
    entry = plan["entries"][tune_config.get("entry", 0)]["overrides"]
    sampled = {k: tune_config[k] for k in (plan["search"] or {}).get("space", {})}
    return {**entry, **sampled}


def effective_config(plan: dict, tune_config: dict, trial_dir) -> dict:
    """The checked train.py config of one trial (its run folder is ``trial_dir/run``)."""
    config = apply_overrides(plan["base"], trial_overrides(plan, tune_config))
    config.update(seed=int(tune_config["seed"]), out=str(trial_dir), name=RUN_FOLDER)
    return _check(config, f"trial {tune_config}")


def entry_label(plan: dict, tune_config: dict) -> str:
    if plan["search"]:
        return _label({k: tune_config[k] for k in plan["search"]["space"]})
    return plan["entries"][tune_config.get("entry", 0)]["label"]


# ----------------------------------------------------------------------------- train.py
def find_train(path=None) -> Path | None:
    """The train.py file ``path`` (``--train``), checked; None (no ``path``) for the installed training code,
    ``crashseat_env.agents.train``."""
    if path is None:
        return None
    path = Path(path)
    if not path.is_file() or path.suffix != ".py":
        raise ValueError(f"--train {str(path)!r} is not a train.py file")
    return path.resolve()


def _load_train(path: Path | None):
    """The training module: the installed one (``path`` None), or the train.py file at ``path``, imported once
    per process (as ``train``)."""
    import importlib.util

    if path is None:
        from .agents import train

        return train
    module = sys.modules.get("train")
    if module is not None and Path(getattr(module, "__file__", "")).resolve() == Path(path):
        return module
    spec = importlib.util.spec_from_file_location("train", path)
    module = importlib.util.module_from_spec(spec)
    sys.modules["train"] = module
    spec.loader.exec_module(module)
    return module


def run_metrics(run: Path) -> dict:
    """What a finished train.py run reports: the best model's validation score (select_by validation), the
    scored-grid figures of its final evaluation (evaluation.json, the learned policy's summary line), its
    training time and steps.  Missing figures are left out."""
    out = {}
    if (run / "best_model.json").is_file():
        sel = json.loads((run / "best_model.json").read_text())
        if sel.get("select_by") == "validation":
            out["validation_score"] = float(sel["score"])
    if (run / "evaluation.json").is_file():
        summary = json.loads((run / "evaluation.json").read_text())["summary"]
        learned = next((s for s in summary if s["policy"] == "learned"), None)
        if learned:
            for key, src in (("mean_peak_over_bound", "mean_oracle_ratio"),
                             ("worst_peak_over_bound", "worst_oracle_ratio"), ("hits", "end_stop_hits"),
                             ("mean_peak_over_iarv", "mean_iarv_ratio")):
                if learned.get(src) is not None:
                    out[key] = learned[src]
    if (run / "training.json").is_file():
        training = json.loads((run / "training.json").read_text())
        out["train_s"] = float(training["wall_s"])
        out["timesteps"] = int(training["num_timesteps"])
    return out


def _reporter(run: Path, eval_every: int, report):
    """An SB3 callback (run after train.py's own) that reports the best validation score so far to Tune after
    each of train.py's evaluations: what ASHA compares trials on."""
    from stable_baselines3.common.callbacks import BaseCallback

    class ReportEvaluations(BaseCallback):
        def _on_training_start(self):
            self.next = (self.model.num_timesteps // eval_every + 1) * eval_every

        def _on_step(self):
            t = self.model.num_timesteps
            if t >= self.next:
                self.next += eval_every
                score = run_metrics(run).get("validation_score")
                if score is not None:
                    report({"validation_score": score, "timesteps": int(t), "final": False})
            return True

    return ReportEvaluations()


def trial_dirname(trial) -> str:
    return f"trial_{trial.trial_id}"


def _trial(tune_config: dict, plan: dict, train_path: str | None, tune_dir: str) -> None:
    """One Tune trial: one train.py run (``train.main``) in this worker, then its figures to Tune.  A trial
    restarted after an interruption continues its run from the train.py checkpoint."""
    from contextlib import redirect_stderr, redirect_stdout

    from ray import tune

    for var in THREAD_VARS:
        os.environ[var] = "1"
    if os.environ.get(TRIAL_SETUP_VAR):
        import importlib.util

        file, _, function = os.environ[TRIAL_SETUP_VAR].rpartition(":")
        spec = importlib.util.spec_from_file_location("crashseat_sweep_trial_setup", file)
        module = importlib.util.module_from_spec(spec)
        spec.loader.exec_module(module)
        getattr(module, function)()
    trial_dir = Path(tune_dir) / f"trial_{tune.get_context().get_trial_id()}"
    trial_dir.mkdir(parents=True, exist_ok=True)
    config = effective_config(plan, tune_config, trial_dir)
    run = trial_dir / RUN_FOLDER
    saved = run / "config.json"
    final = trial_dir / "final_result.json"
    log = trial_dir / "train.log"
    if final.is_file() and saved.is_file() and json.loads(saved.read_text()) == config:
        # finished before Tune's state recorded it (the sweep was killed in between): report it, run nothing
        with open(log, "a") as fh:
            print(f"\n--- {time.strftime('%Y-%m-%d %H:%M:%S')} finished before: its figures reported again", file=fh)
        tune.report(json.loads(final.read_text()))
        return
    if (run / "checkpoint.zip").is_file() and saved.is_file() and json.loads(saved.read_text()) == config:
        argv = ["--resume", str(run)]
    else:
        if run.exists():
            shutil.rmtree(run)
        atomic_write_text(trial_dir / "config.json", json.dumps(config, indent=2) + "\n")
        argv = ["--config", str(trial_dir / "config.json")]
    from threadpoolctl import threadpool_limits

    train = _load_train(None if train_path is None else Path(train_path))
    # the worker's BLAS/OpenMP pools get the trial's torch_threads (its CPUs; 1 unless the spec says otherwise)
    with open(log, "a") as fh, redirect_stdout(fh), redirect_stderr(fh), threadpool_limits(config["torch_threads"]):
        print(f"\n--- {time.strftime('%Y-%m-%d %H:%M:%S')} train.main({argv}) of {train.__file__}, crashseat_env "
              f"{Path(__file__).resolve().parent}", flush=True)
        rc = train.main(argv, callbacks=[_reporter(run, config["eval_every"], tune.report)])
    if rc != 0:
        tail = log.read_text()[-2000:]
        raise RuntimeError(f"train.py exited with status {rc} (log: {log}):\n{tail}")
    metrics = {**run_metrics(run), "final": True}
    atomic_write_text(final, json.dumps(metrics) + "\n")
    tune.report(metrics)


# ----------------------------------------------------------------------------- results
ROW_FIELDS = ("validation_score", "mean_peak_over_bound", "worst_peak_over_bound", "hits", "mean_peak_over_iarv",
              "train_s", "timesteps")


def trial_status(tune_status: str, metrics: dict | None, completed=()) -> str:
    """finished (train.py's final evaluation reported), stopped (ended early by the scheduler: ``completed``
    holds the trials Tune saw end, :func:`ended_trials`), interrupted (Ctrl-C or a lost machine: continue with
    --resume), error, or
    Tune's state of a trial still to run (pending, running, paused)."""
    tune_status = tune_status.lower()
    if tune_status != "terminated":
        return tune_status
    if (metrics or {}).get("final"):
        return "finished"
    return "stopped" if (metrics or {}).get("trial_id") in completed else "interrupted"


def result_row(plan: dict, tune_dir: Path, trial_id: str, tune_config: dict, metrics: dict | None,
               status: str) -> dict:
    """One line of results.jsonl (``status`` as :func:`trial_status` says)."""
    metrics = metrics or {}
    trial_dir = tune_dir / f"trial_{trial_id}"
    row = {"trial": trial_id, "entry": entry_label(plan, tune_config), "seed": int(tune_config["seed"]),
           "status": status}
    row.update({k: metrics.get(k) for k in ROW_FIELDS})
    row["overrides"] = trial_overrides(plan, tune_config)
    row["config"] = effective_config(plan, tune_config, trial_dir)
    row["run"] = str(trial_dir / RUN_FOLDER)
    return row


def _spread(values: list, fmt: str) -> str:
    values = [v for v in values if v is not None]
    if not values:
        return "-"
    mean = sum(values) / len(values)
    return f"{mean:{fmt}}" if len(values) == 1 else f"{mean:{fmt}} ({min(values):{fmt}}-{max(values):{fmt}})"


def wall_line(summary: dict | None) -> str:
    """The sweep's wall time in words, from its summary.json (:func:`write_summary`); '' when there is none."""
    segments = (summary or {}).get("segments") or []
    if not segments:
        return ""
    done = [s for s in segments if s.get("wall_s") is not None]
    parts = [f"{s['wall_s']:.0f} s" if s.get("wall_s") is not None else "cut off" for s in segments]
    first = segments[0]
    cpus = first.get("cpus")
    runs = f" over {len(segments)} runs of the command ({', '.join(parts)})" if len(segments) > 1 else ""
    at_once = (f"at most {summary['max_concurrent']} at a time" if summary.get("max_concurrent")
               else "one per CPU at a time")
    return (f"Wall time: {sum(s['wall_s'] for s in done):.0f} s{runs} for {summary.get('trials', '?')} trial(s), "
            f"{at_once}, on {f'{cpus:g}' if isinstance(cpus, (int, float)) else '?'} CPU(s) "
            f"({first.get('machine', '?')}); with Ray's start {sum(s.get('command_s') or 0 for s in done):.0f} s.")


def markdown(plan: dict, rows: list[dict], command: str, summary: dict | None = None) -> str:
    """The per-entry table of a sweep: each figure's mean over the entry's finished seeds and its range."""
    lines = [f"# Sweep {plan['name']}", ""]
    if plan["description"]:
        lines += [plan["description"], ""]
    if wall_line(summary):
        lines += [wall_line(summary), ""]
    lines += [f"Written by `{command}` from results.jsonl (one row per trial). Per entry: the mean over its "
              "finished seeds and, in brackets, the lowest and highest. The validation score is the best model's "
              "(mean plus hit rate plus worst peak/bound on crashes drawn from the training ranges; lower is "
              "better); peak/bound and hits are train.py's final evaluation on its scored grid "
              f"(`final_eval_grid` {plan['base']['final_eval_grid']!r} of [base]). 'train s' is the wall time of "
              "the learning (trials ran side by side, so it is a rough figure); '(stopped)': the best validation "
              "score of a trial ended early by the scheduler.", "",
              "| entry | seeds | finished | validation score | mean peak/bound | worst peak/bound | hits | train s |",
              "|---|---|---:|---:|---:|---:|---:|---:|"]
    entries = {}
    for r in rows:
        entries.setdefault(r["entry"], []).append(r)
    order = list(entries)
    if plan["search"]:
        def best(name):
            v = [r["validation_score"] for r in entries[name] if r["validation_score"] is not None]
            return min(v) if v else math.inf
        order.sort(key=best)
    for name in order:
        done = [r for r in entries[name] if r["status"] == "finished"]
        seeds = ", ".join(str(r["seed"]) for r in entries[name])
        cells = [_spread([r[k] for r in done], fmt) for k, fmt in
                 (("validation_score", ".3f"), ("mean_peak_over_bound", ".3f"), ("worst_peak_over_bound", ".3f"),
                  ("hits", ".1f"), ("train_s", ".0f"))]
        stopped = [r["validation_score"] for r in entries[name]
                   if r["status"] == "stopped" and r["validation_score"] is not None]
        if not done and stopped:        # ended early by ASHA: its best validation score when it was stopped
            cells[0] = f"{min(stopped):.3f} (stopped)"
        lines.append(f"| {name} | {seeds} | {len(done)}/{len(entries[name])} | " + " | ".join(cells) + " |")
    return "\n".join(lines) + "\n"


def write_results(sweep_dir: Path, plan: dict, rows: list[dict], command: str) -> None:
    rows = sorted(rows, key=lambda r: r["trial"])
    atomic_write_text(sweep_dir / "results.jsonl", "".join(json.dumps(r) + "\n" for r in rows))
    atomic_write_text(sweep_dir / "results.md", markdown(plan, rows, command, load_summary(sweep_dir)))


def load_results(sweep_dir) -> list[dict]:
    path = Path(sweep_dir) / "results.jsonl"
    return [json.loads(line) for line in path.read_text().splitlines() if line.strip()] if path.is_file() else []


def load_summary(sweep_dir) -> dict | None:
    path = Path(sweep_dir) / SUMMARY
    return json.loads(path.read_text()) if path.is_file() else None


def write_summary(sweep_dir: Path, summary: dict) -> None:
    """summary.json: the sweep's spec file, its --max-concurrent and --address, and one segment per run of the
    command (``command``, ``started``, ``wall_s`` of Tune's fit, ``command_s`` with Ray's start, ``cpus`` of the
    Ray cluster, ``machine``, ``trials`` and how many ended ``finished``); ``wall_s`` stays null in a segment that
    was cut off (the process killed)."""
    done = [s["wall_s"] for s in summary["segments"] if s.get("wall_s") is not None]
    summary["wall_s"] = sum(done) if done else None
    atomic_write_text(sweep_dir / SUMMARY, json.dumps(summary, indent=2) + "\n")


def ended_trials(tune_dir) -> set:
    """The trials Tune ended (finished, or stopped by the scheduler), as the rows callback marked them."""
    return {p.parent.name[len("trial_"):] for p in Path(tune_dir).glob(f"trial_*/{ENDED_MARKER}")}


# ----------------------------------------------------------------------------- Ray Tune
def _import_ray():
    try:
        import ray
        from ray import tune
    except ImportError:
        raise ValueError(f"crashseat sweep needs Ray Tune, which is not installed: {INSTALL_HINT}") from None
    return ray, tune


def _search_alg(search: dict, seed: int):
    """Optuna's TPE (through Tune's OptunaSearch) when optuna is installed, or when asked for; else random."""
    if search["algorithm"] == "random":
        return None, "random search (Tune's BasicVariantGenerator)"
    try:
        import optuna
        from ray.tune.search.optuna import OptunaSearch
    except ImportError:
        if search["algorithm"] == "optuna":
            raise ValueError(f"[search] algorithm 'optuna' needs optuna, which is not installed: {INSTALL_HINT}") \
                from None
        return None, "random search (optuna is not installed; pip install optuna for Optuna's TPE)"
    sampler = optuna.samplers.TPESampler(seed=seed, n_startup_trials=search["startup_trials"])
    return OptunaSearch(sampler=sampler), (f"Optuna TPE (through ray.tune.search.optuna.OptunaSearch; the first "
                                           f"{search['startup_trials']} samples random)")


def _param_space(plan: dict, tune):
    space = {"seed": tune.grid_search(plan["seeds"]) if not plan["search"] else plan["seeds"][0],
             "entry": tune.grid_search(list(range(len(plan["entries"])))) if len(plan["entries"]) > 1 else 0}
    for key, dist in ((plan["search"] or {}).get("space") or {}).items():
        (kind, args), = dist.items()
        space[key] = {"uniform": lambda: tune.uniform(*args), "loguniform": lambda: tune.loguniform(*args),
                      "randint": lambda: tune.randint(args[0], args[1] + 1),
                      "choice": lambda: tune.choice(args)}[kind]()
    return space


def _rows_callback(plan: dict, command: str):
    """A Tune callback that rewrites results.jsonl and results.md whenever a trial ends.  It keeps no state of
    its own (the sweep's folder is the trials' parent, the trials Tune ended are marked on disk), so the copy
    that Tune pickles with the experiment and restores on ``--resume`` (``Tuner.restore``) writes the same rows."""
    from ray import tune

    class Rows(tune.Callback):
        def _write(self, trials, ended, status):     # Tune sets the ended trial's status after its callbacks
            tune_dir = Path(ended.path).parent
            done = ended_trials(tune_dir)
            rows = [result_row(plan, tune_dir, t.trial_id, t.config, t.last_result,
                               trial_status(status if t is ended else t.status, t.last_result, done))
                    for t in trials]
            write_results(tune_dir.parent, plan, rows, command)

        def on_trial_complete(self, iteration, trials, trial, **info):
            marker = Path(trial.path) / ENDED_MARKER
            marker.parent.mkdir(parents=True, exist_ok=True)
            atomic_write_text(marker, "")
            self._write(trials, trial, "terminated")

        def on_trial_error(self, iteration, trials, trial, **info):
            self._write(trials, trial, "error")

    return Rows()


def _resources(plan: dict, tune):
    """Each trial's CPUs: its torch_threads (train.py's threads; the sweep limits the worker's pools to it)."""
    def cpus(tune_config):
        threads = apply_overrides(plan["base"], trial_overrides(plan, tune_config))["torch_threads"]
        return tune.PlacementGroupFactory([{"CPU": threads}])
    return cpus


def rows_of(plan: dict, tune_dir: Path, result_grid) -> list[dict]:
    """The rows of every trial of a finished (or interrupted) ``Tuner.fit``, from Tune's public ``ResultGrid``."""
    done = ended_trials(tune_dir)
    rows = []
    for result in result_grid:
        trial_id = Path(result.path).name[len("trial_"):]
        metrics = {**(result.metrics or {}), "trial_id": trial_id}
        status = "error" if result.error is not None else trial_status("terminated", metrics, done)
        rows.append(result_row(plan, tune_dir, trial_id, result.config, result.metrics, status))
    return rows


def _env_id() -> str:
    from . import ENV_ID

    return ENV_ID


def run_sweep(spec, out="sweeps", address=None, max_concurrent=None, resume=False, train=None) -> dict:
    """Run (or with ``resume``, continue) the sweep of the spec file ``spec``; returns its rows, folder and the
    wall time of this run of it."""
    t_command = time.time()
    plan = read_spec(spec)
    train_path = find_train(train)
    if max_concurrent is not None and (not _integer(max_concurrent) or not 1 <= max_concurrent <= MAX_CONCURRENT):
        raise ValueError(f"--max-concurrent must be an integer from 1 to {MAX_CONCURRENT}, got {max_concurrent!r}")
    sweep_dir = Path(out).resolve() / plan["name"]
    tune_dir = sweep_dir / TUNE_FOLDER
    saved = sweep_dir / "spec.json"
    if resume:
        if not (tune_dir.is_dir() and saved.is_file()):
            raise ValueError(f"--resume: there is no sweep to continue in {str(sweep_dir)!r}")
        if json.loads(saved.read_text()) != json.loads(json.dumps(plan)):
            raise ValueError(f"--resume: {str(spec)!r} differs from the spec the sweep in {str(sweep_dir)!r} started "
                             "with; a resumed sweep runs as it was planned (start a new sweep: another name or --out)")
        summary = load_summary(sweep_dir) or {"name": plan["name"], "spec": str(spec), "segments": [],
                                              "max_concurrent": None, "address": address}
        if max_concurrent is not None and max_concurrent != summary.get("max_concurrent"):
            raise ValueError(f"--resume: the sweep in {str(sweep_dir)!r} runs with --max-concurrent "
                             f"{summary.get('max_concurrent') or '(one trial per CPU)'} as it started (Tune restores "
                             f"its settings); leave --max-concurrent out to continue it, got {max_concurrent}")
    elif tune_dir.exists() or saved.exists():
        raise ValueError(f"sweep folder {str(sweep_dir)!r} already holds a sweep; use --resume to continue it, or "
                         "another name or --out")
    else:
        summary = {"name": plan["name"], "spec": str(spec), "max_concurrent": max_concurrent, "address": address,
                   "segments": []}
    ray, tune = _import_ray()
    os.environ.setdefault("TUNE_GLOBAL_CHECKPOINT_S", "2")      # Tune saves its state at most every 2 s
    if resume and not tune.Tuner.can_restore(str(tune_dir)):
        raise ValueError(f"--resume: Ray Tune saved no experiment state in {str(tune_dir)!r} (the sweep was stopped "
                         "before its first save); remove the folder and start the sweep again")
    search = plan["search"]
    algorithm, how = (None, None) if not search else _search_alg(search, plan["seeds"][0])
    sweep_dir.mkdir(parents=True, exist_ok=True)
    if not resume:
        atomic_write_text(saved, json.dumps(plan, indent=2) + "\n")
    command = "crashseat sweep " + " ".join(
        [str(spec)] + (["--out", str(out)] if str(out) != "sweeps" else [])
        + (["--max-concurrent", str(max_concurrent)] if max_concurrent is not None else [])
        + (["--address", str(address)] if address else []) + (["--resume"] if resume else []))
    env_vars = {var: "1" for var in THREAD_VARS}
    for var in ("CRASHSEAT_CACHE_DIR", TRIAL_SETUP_VAR):
        if os.environ.get(var):
            env_vars[var] = os.environ[var]
    if address:
        ray.init(address=address, runtime_env={"env_vars": env_vars}, log_to_driver=False)
    else:
        ray.init(address="local", num_cpus=os.cpu_count(), include_dashboard=False,
                 runtime_env={"env_vars": env_vars}, log_to_driver=False)
    try:
        cpus = float(ray.cluster_resources().get("CPU", 0))
        trainable = tune.with_resources(
            tune.with_parameters(_trial, plan=plan, train_path=None if train_path is None else str(train_path),
                                 tune_dir=str(tune_dir)),
            _resources(plan, tune))
        n_trials = (search["num_samples"] if search else len(plan["entries"]) * len(plan["seeds"]))
        print(f"sweep {plan['name']}: {n_trials} trial(s) of {train_path or 'the installed training code'}, on "
              f"{'the Ray cluster at ' + address if address else 'a local Ray'} with {cpus:g} CPUs"
              + (f"; {how}" + (", ASHA early stopping" if search["scheduler"] == "asha" else "") if search else "")
              + f"; results in {sweep_dir}", flush=True)
        segment = {"command": command, "started": time.strftime("%Y-%m-%dT%H:%M:%S%z"), "wall_s": None,
                   "command_s": None, "cpus": cpus, "machine": f"{platform.platform()}, {os.cpu_count()} CPUs",
                   "trials": n_trials, "cache_dir": os.environ.get("CRASHSEAT_CACHE_DIR"), "env_id": _env_id()}
        summary["segments"].append(segment)
        summary["trials"] = n_trials
        if search:
            summary.setdefault("search_algorithm", how)
        write_summary(sweep_dir, summary)
        if resume:      # Tune restores the experiment as it was saved: its settings and the rows callback
            tuner = tune.Tuner.restore(str(tune_dir), trainable, resume_unfinished=True, resume_errored=True)
        else:
            scheduler = None
            if search and search["scheduler"] == "asha":
                from ray.tune.schedulers import ASHAScheduler

                evals = max(1, math.ceil(plan["base"]["total_timesteps"] / plan["base"]["eval_every"]))
                scheduler = ASHAScheduler(time_attr="training_iteration", max_t=evals + 1,
                                          grace_period=search["grace_period"],
                                          reduction_factor=search["reduction_factor"])
            tune_config = tune.TuneConfig(
                num_samples=search["num_samples"] if search else 1, max_concurrent_trials=max_concurrent,
                search_alg=algorithm, scheduler=scheduler, trial_name_creator=trial_dirname,
                trial_dirname_creator=trial_dirname, **({"metric": METRIC, "mode": "min"} if search else {}))
            tuner = tune.Tuner(trainable, param_space=_param_space(plan, tune), tune_config=tune_config,
                               run_config=tune.RunConfig(name=TUNE_FOLDER, storage_path=str(sweep_dir),
                                                         callbacks=[_rows_callback(plan, command)], verbose=1))
        t0 = time.time()
        result_grid = tuner.fit()
        wall = time.time() - t0
        rows = rows_of(plan, tune_dir, result_grid)
        segment.update(wall_s=round(wall, 1), command_s=round(time.time() - t_command, 1),
                       finished=sum(r["status"] == "finished" for r in rows))
        write_summary(sweep_dir, summary)
        write_results(sweep_dir, plan, rows, command)
    finally:
        ray.shutdown()
    print(markdown(plan, sorted(rows, key=lambda r: r["trial"]), command, summary))
    print(f"wrote {sweep_dir / 'results.jsonl'}, results.md and {SUMMARY} ({len(rows)} trials, {wall:.0f} s); "
          f"TensorBoard: tensorboard --logdir {tune_dir}")
    return {"rows": rows, "folder": sweep_dir, "wall_s": wall, "summary": summary}


def main_args(args) -> int:
    """``crashseat sweep`` (crashseat_env/cli.py parses the options): 0 when every trial finished or was stopped
    by the scheduler, 1 when any failed or is left to run (continue with --resume)."""
    out = run_sweep(args.spec, out=args.out, address=args.address, max_concurrent=args.max_concurrent,
                    resume=args.resume, train=args.train)
    left = [r for r in out["rows"] if r["status"] not in ("finished", "stopped")]
    if left:
        print(f"{len(left)} trial(s) did not finish ({', '.join(sorted({r['status'] for r in left}))}); see "
              f"results.jsonl and each trial's train.log; continue with: crashseat sweep {args.spec}"
              + (f" --out {args.out}" if args.out != "sweeps" else "") + " --resume", file=sys.stderr)
        return 1
    return 0
