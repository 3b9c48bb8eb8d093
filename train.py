#!/usr/bin/env python3
"""Train a crash-seat MREA controller with Stable-Baselines3, then compare it with the baselines.

Read it top to bottom: 1 configuration, 2 run directory, 3 environments,
4 model, 5 callbacks, 6 learning (Ctrl-C saves a checkpoint), 7 saving,
8 the final evaluation table (the code path of ``crashseat evaluate``).

    python train.py                                  # PPO with the defaults below
    python train.py --algo sac --total-timesteps 200000 --num-envs 32
    python train.py --config my_run.toml             # any key of DEFAULT_CONFIG
    python train.py --resume runs/ppo-seed0          # continue an interrupted run to its budget
"""
from __future__ import annotations

import argparse
import json
import os
import sys
import time
from pathlib import Path

# One thread per BLAS/OpenMP pool unless the user says otherwise: the networks are small and the simulator
# is NumPy, and threads fighting over 2 cores cost several times the speed (docs/TRAINING_STUDY.md).
for _var in ("OMP_NUM_THREADS", "OPENBLAS_NUM_THREADS", "MKL_NUM_THREADS"):
    os.environ.setdefault(_var, "1")

import numpy as np  # noqa: E402

import crashseat_env  # noqa: E402

# ----------------------------------------------------------------------------- 1. configuration
DEFAULT_CONFIG = {
    "algo": "ppo",                  # ppo | sac | td3
    "num_envs": 64,                 # systems in the one batched simulator
    "total_timesteps": 3_000_000,   # decisions over all systems (x action_repeat = system-steps of 1 ms)
    "seed": 0,
    "occupant_mass_kg": [45.0, 110.0],   # training ranges (uniform per episode)
    "dv_ftps": [27.0, 50.0],        # the evaluation pulses sit at least 3 ft/s and 3 g inside these
    "peak_g": [27.0, 51.0],
    "equipment_kg": [0.0, 20.0],
    "range_sampling": "uniform",    # uniform | arcsine (draws the ends of every range more often)
    "mr_lag_s": [0.0, 0.0],         # e.g. [0.0, 0.02] for robustness training
    "sensor_noise_std": 0.0,        # scaled observation units
    "reward_weights": {},           # any of crashseat_env.task.RewardWeights
    "action_repeat": 1,             # control steps each decision is held for (1 = decide every 1 ms)
    "normalize_obs": True,          # VecNormalize on observations (statistics saved with the model)
    "observe": "basic",             # basic (what a seat senses) | stopping (+ stop deceleration) | full (+ body state)
    "action_mapping": "absolute",   # absolute (action spans 0-15 kN) | relative (scales each crash's reference force)
    "history_lags": [2, 5, 10, 20], # also show the observations this many decisions ago ([] = memoryless)
    "net": [64, 64],                # hidden layers of policy and value networks
    "lr_schedule": "constant",      # constant | linear (learning rate decays linearly to 0 over the budget)
    "log_std_schedule": None,       # PPO: [start, end] log std of the action noise, linear over the budget
    "algo_kwargs": {},              # overrides of agents/hyperparams.py for this algorithm (e.g. gamma, use_sde)
    "policy_kwargs": {},            # extra policy arguments (e.g. log_std_init); net_arch comes from "net"
    "select_by": "validation",      # best model: validation (mean + worst peak/bound on crashes drawn from the
                                    # training ranges) | iarv (mean peak/IARV + hits on the default grid)
                                    # | oracle (mean of peak/bound + hit on the default grid)
    "validation_scenarios": 48,     # size of the validation set of select_by validation (agents/selection.py)
    "eval_condition": "training",   # grid evaluations: training (its sensor noise, mean MR lag) | nominal (neither)
    "imitation_scenarios": 0,       # > 0: clone the oracle on this many training scenarios before RL (PPO)
    "imitation_epochs": 30,         # passes over those demonstrations
    "eval_every": 100_000,          # timesteps between the evaluations that keep the best model (select_by)
    "checkpoint_every": 100_000,
    "keep_checkpoints": False,      # also keep every checkpoint as checkpoints/step<N>.zip (checkpoint studies)
    "final_eval_grid": "default",   # default (presets x 4 pulses x equipment 0/20) | paper (presets, paper pulse)
    "out": "runs",                  # parent folder of run directories
    "name": None,                   # run directory name (default: <algo>-seed<seed>)
    "device": "cpu",
    "torch_threads": 1,             # small MLPs train fastest on one thread (docs/TRAINING_STUDY.md)
}
RANGE_KEYS = ("occupant_mass_kg", "dv_ftps", "peak_g", "equipment_kg", "mr_lag_s")


def load_config(args) -> dict:
    """Defaults, then a TOML/JSON file, then command-line options; unknown keys and wrong types are errors."""
    config = json.loads(json.dumps(DEFAULT_CONFIG))
    if args.config:
        path = Path(args.config)
        if not path.is_file():
            raise ValueError(f"config file {str(path)!r} does not exist")
        if path.suffix == ".toml":
            import tomllib
            try:
                data = tomllib.loads(path.read_text())
            except tomllib.TOMLDecodeError as exc:
                raise ValueError(f"config file {str(path)!r} is not valid TOML: {exc}") from None
        else:
            try:
                data = json.loads(path.read_text())
            except json.JSONDecodeError as exc:
                raise ValueError(f"config file {str(path)!r} is not valid JSON: {exc}") from None
        config.update(_check_keys(data, str(path)))
    for key in DEFAULT_CONFIG:
        value = getattr(args, key, None)
        if value is not None:
            config[key] = value
    return validate_config(config)


def _check_keys(data: dict, where: str) -> dict:
    unknown = sorted(set(data) - set(DEFAULT_CONFIG))
    if unknown:
        raise ValueError(f"unknown config key(s) {unknown} in {where}; valid: {', '.join(DEFAULT_CONFIG)}")
    return data


def validate_config(c: dict) -> dict:
    from crashseat_env.agents.hyperparams import ALGORITHMS

    if c["algo"] not in ALGORITHMS:
        raise ValueError(f"unknown algorithm {c['algo']!r}; valid: {', '.join(ALGORITHMS)}")
    for key in ("num_envs", "total_timesteps", "seed", "eval_every", "checkpoint_every", "action_repeat",
                "torch_threads", "imitation_scenarios", "imitation_epochs", "validation_scenarios"):
        low = 0 if key in ("seed", "imitation_scenarios") else 1
        if isinstance(c[key], bool) or not isinstance(c[key], int) or c[key] < low:
            raise ValueError(f"config {key} must be a {'non-negative' if low == 0 else 'positive'} integer, "
                             f"got {c[key]!r}")
    if c["imitation_scenarios"] and (c["algo"] != "ppo" or c["action_repeat"] != 1):
        raise ValueError("config imitation_scenarios needs algo ppo and action_repeat 1 (it clones the oracle's "
                         f"1 ms commands into a PPO policy), got algo {c['algo']!r}, action_repeat {c['action_repeat']}")
    for key in RANGE_KEYS:
        v = c[key]
        if not (isinstance(v, (list, tuple)) and len(v) == 2 and all(isinstance(x, (int, float)) for x in v)):
            raise ValueError(f"config {key} must be a [low, high] pair of numbers, got {v!r}")
        c[key] = [float(v[0]), float(v[1])]
    if not isinstance(c["net"], (list, tuple)) or not c["net"] or not all(isinstance(x, int) and x > 0 for x in c["net"]):
        raise ValueError(f"config net must be a list of positive layer sizes, got {c['net']!r}")
    for key in ("normalize_obs", "keep_checkpoints"):
        if not isinstance(c[key], bool):
            raise ValueError(f"config {key} must be true or false, got {c[key]!r}")
    for key in ("algo_kwargs", "policy_kwargs"):
        if not isinstance(c[key], dict):
            raise ValueError(f"config {key} must be a table of arguments, got {c[key]!r}")
    check_algo_kwargs(c)
    if not isinstance(c["reward_weights"], dict):
        raise ValueError(f"config reward_weights must be a table of weights, got {c['reward_weights']!r}")
    from crashseat_env.task import OBSERVE_MODES

    if c["observe"] not in OBSERVE_MODES:
        raise ValueError(f"config observe must be one of {', '.join(OBSERVE_MODES)}, got {c['observe']!r}")
    from crashseat_env.agents.policy import ACTION_MAPPINGS
    from crashseat_env.agents.wrappers import check_history_lags

    if c["action_mapping"] not in ACTION_MAPPINGS:
        raise ValueError(f"config action_mapping must be one of {', '.join(ACTION_MAPPINGS)}, "
                         f"got {c['action_mapping']!r}")
    c["history_lags"] = list(check_history_lags(c["history_lags"]))
    sched = c["log_std_schedule"]
    if sched is not None:
        if not (isinstance(sched, (list, tuple)) and len(sched) == 2
                and all(isinstance(x, (int, float)) and not isinstance(x, bool) and -10 <= x <= 2 for x in sched)):
            raise ValueError(f"config log_std_schedule must be a [start, end] pair of numbers in [-10, 2], got {sched!r}")
        if c["algo"] != "ppo" or c["algo_kwargs"].get("use_sde"):
            raise ValueError("config log_std_schedule applies to PPO without gSDE only")
        c["log_std_schedule"] = [float(sched[0]), float(sched[1])]
    from crashseat_env.agents.selection import SELECT_BY
    if c["select_by"] not in SELECT_BY:
        raise ValueError(f"config select_by must be one of {', '.join(SELECT_BY)}, got {c['select_by']!r}")
    from crashseat_env.scenarios import RANDOMIZE_SAMPLINGS
    if c["range_sampling"] not in RANDOMIZE_SAMPLINGS:
        raise ValueError(f"config range_sampling must be one of {', '.join(RANDOMIZE_SAMPLINGS)}, "
                         f"got {c['range_sampling']!r}")
    if c["eval_condition"] not in ("training", "nominal"):
        raise ValueError(f"config eval_condition must be 'training' or 'nominal', got {c['eval_condition']!r}")
    if c["lr_schedule"] not in ("constant", "linear"):
        raise ValueError(f"config lr_schedule must be 'constant' or 'linear', got {c['lr_schedule']!r}")
    if c["final_eval_grid"] not in ("default", "paper"):
        raise ValueError(f"config final_eval_grid must be 'default' or 'paper', got {c['final_eval_grid']!r}")
    if c["device"] not in ("cpu", "cuda", "auto"):
        raise ValueError(f"config device must be cpu, cuda or auto, got {c['device']!r}")
    env_kwargs(c)  # raises for bad ranges, noise or weights before anything runs
    return c


def _unknown_arguments(what: str, given: dict, fn, ignore: set, algo: str) -> None:
    """ValueError naming every key of ``given`` that is not a parameter of ``fn`` (minus ``ignore``)."""
    import inspect

    valid = set(inspect.signature(fn).parameters) - ignore - {"self"}
    unknown = sorted(set(given) - valid)
    if unknown:
        raise ValueError(f"unknown {what} {unknown} for {algo}; valid: {', '.join(sorted(valid))}")


def check_algo_kwargs(c: dict) -> None:
    """Every key of algo_kwargs must be an argument of the algorithm's constructor (policy_kwargs: of its policy)."""
    import stable_baselines3 as sb3

    from crashseat_env.agents.hyperparams import hyperparams

    algo = getattr(sb3, c["algo"].upper())
    _unknown_arguments("algo_kwargs", c["algo_kwargs"], algo.__init__,
                       {"policy", "env", "policy_kwargs", "seed", "device", "verbose", "tensorboard_log",
                        "_init_setup_model"}, c["algo"])
    defaults = hyperparams(c["algo"])
    for key, value in c["algo_kwargs"].items():
        default = defaults.get(key)
        numeric = isinstance(default, (int, float)) and not isinstance(default, bool)
        if numeric and (isinstance(value, bool) or not isinstance(value, (int, float)) or not np.isfinite(value)):
            raise ValueError(f"algo_kwargs {key} must be a finite number, got {value!r}")
    _unknown_arguments("policy_kwargs", c["policy_kwargs"], algo.policy_aliases["MlpPolicy"].__init__,
                       {"observation_space", "action_space", "lr_schedule", "net_arch"}, c["algo"])


def env_kwargs(c: dict) -> dict:
    from crashseat_env.checks import finite_number
    from crashseat_env.scenarios import check_randomize

    randomize = {k: tuple(c[k]) for k in RANGE_KEYS}
    kwargs = {"randomize": randomize, "randomize_sampling": c["range_sampling"],
              "sensor_noise_std": float(c["sensor_noise_std"]),
              "reward_weights": c["reward_weights"] or None, "observe": c["observe"]}
    check_randomize(randomize)
    finite_number("sensor_noise_std", kwargs["sensor_noise_std"], non_negative=True)
    from crashseat_env.task import RewardWeights
    RewardWeights.from_dict(kwargs["reward_weights"])
    return kwargs


# ----------------------------------------------------------------------------- 2. run directory
def prepare_run_dir(c: dict, force: bool) -> Path:
    """The run's folder, ``out/name``.  The name is a plain folder name (it cannot reach outside ``out``); an
    existing run folder is an error, or with ``force`` is emptied first, so that nothing of an earlier run
    (its best model, its score) survives into the new one; a non-empty folder that is not a run is refused."""
    import shutil

    name = c["name"] or f"{c['algo']}-seed{c['seed']}"
    if not isinstance(name, str) or Path(name).name != name or name in (".", "..") or Path(name).is_absolute():
        raise ValueError(f"config name must be a plain folder name (no path), got {name!r}")
    run = Path(c["out"]) / name
    if run.exists() and any(run.iterdir()):
        if not force:
            raise ValueError(f"run directory {str(run)!r} already exists; use --force to start it again or "
                             "--resume to continue")
        if not (run / "config.json").is_file():
            raise ValueError(f"run directory {str(run)!r} is not empty and holds no train.py run (no config.json); "
                             "refusing to clear it")
        shutil.rmtree(run)
    run.mkdir(parents=True, exist_ok=True)
    if not os.access(run, os.W_OK):
        raise ValueError(f"run directory {str(run)!r} is not writable")
    return run


# ----------------------------------------------------------------------------- 3. environments
def make_env(c: dict, stats_path: Path | None = None):
    from stable_baselines3.common.vec_env import VecNormalize

    from crashseat_env import make_sb3_vec_env

    from crashseat_env.agents.wrappers import ActionRepeat, History, RelativeAction

    venv = make_sb3_vec_env(c["num_envs"], **env_kwargs(c))
    venv.seed(c["seed"])
    if c["action_mapping"] == "relative":
        venv = RelativeAction(venv)
    if c["action_repeat"] > 1:
        venv = ActionRepeat(venv, c["action_repeat"])
    if c["history_lags"]:
        venv = History(venv, c["history_lags"])
    if stats_path is not None and stats_path.is_file():
        venv = VecNormalize.load(str(stats_path), venv)
    elif c["normalize_obs"]:
        venv = VecNormalize(venv, norm_obs=True, norm_reward=False, clip_obs=10.0)
    return venv


# ----------------------------------------------------------------------------- 4. model
def make_model(c: dict, venv, run: Path):
    import stable_baselines3 as sb3

    from crashseat_env.agents.hyperparams import hyperparams

    algo = getattr(sb3, c["algo"].upper())
    kwargs = {**hyperparams(c["algo"]), **c["algo_kwargs"]}
    policy_kwargs = {**kwargs.pop("policy_kwargs", {}), **c["policy_kwargs"]}
    if c["algo"] == "ppo":
        policy_kwargs["net_arch"] = {"pi": list(c["net"]), "vf": list(c["net"])}
    else:
        policy_kwargs["net_arch"] = list(c["net"])
    kwargs["policy_kwargs"] = policy_kwargs
    if c["lr_schedule"] == "linear":
        kwargs["learning_rate"] = linear_schedule(float(kwargs["learning_rate"]))
    return algo("MlpPolicy", venv, seed=c["seed"], device=c["device"], verbose=0,
                tensorboard_log=_tensorboard_dir(run), **kwargs)


def warm_start(model, venv, c: dict, run: Path) -> dict:
    """Clone the oracle into the fresh model (agents/imitation.py); sets the observation statistics from the
    demonstrations first so the model sees them normalised as in training.  Summary in imitation.json."""
    from stable_baselines3.common.vec_env import VecNormalize

    from crashseat_env.agents.imitation import oracle_demonstrations, pretrain
    from crashseat_env.io import atomic_write_text

    t0 = time.time()
    demos = oracle_demonstrations(env_kwargs(c), c["imitation_scenarios"], seed=c["seed"] + 1_000_003,
                                  gamma=float(model.gamma), history_lags=c["history_lags"],
                                  action_mapping=c["action_mapping"])
    x = demos["obs"]
    if isinstance(venv, VecNormalize):
        venv.obs_rms.mean = x.mean(axis=0).astype(np.float64)
        venv.obs_rms.var = x.var(axis=0).astype(np.float64)
        venv.obs_rms.count = float(len(x))
        x = venv.normalize_obs(x).astype(np.float32)
    fit = pretrain(model, x, demos["actions"], demos["returns"], c["imitation_epochs"], seed=c["seed"])
    summary = {**fit, "scenarios": demos["scenarios"], "oracle_mean_peak_over_iarv": demos["oracle_mean_peak_over_iarv"],
               "wall_s": time.time() - t0}
    atomic_write_text(run / "imitation.json", json.dumps(summary, indent=2) + "\n")
    print(f"imitation: {fit['samples']} oracle steps from {demos['scenarios']} scenarios, action MSE "
          f"{fit['action_mse']:.4f}, {summary['wall_s']:.0f} s")
    return summary


def linear_schedule(start: float):
    """Learning rate falling linearly from ``start`` to 0 as SB3's progress_remaining goes from 1 to 0."""
    return lambda progress_remaining: start * progress_remaining


def _tensorboard_dir(run: Path):
    try:
        import tensorboard  # noqa: F401
    except ImportError:
        print("note: tensorboard is not installed; no TensorBoard logs", file=sys.stderr)
        return None
    return str(run / "tb")


# ----------------------------------------------------------------------------- 5. callbacks
def make_callbacks(c: dict, run: Path, total: int):
    from stable_baselines3.common.callbacks import BaseCallback
    from tqdm import tqdm

    from crashseat_env.agents import evaluation_condition
    from crashseat_env.agents.selection import selection_score, validation_grid
    from crashseat_env.io import atomic_write_text
    from crashseat_env.evaluate import make_grid, run_policy
    from crashseat_env.task import REWARD_TERMS

    class Progress(BaseCallback):
        def _on_training_start(self):
            self.bar = tqdm(total=total, initial=self.model.num_timesteps, desc="training", unit="step",
                            mininterval=1.0)

        def _on_step(self):
            self.bar.update(self.model.num_timesteps - self.bar.n)
            return True

        def _on_training_end(self):
            self.bar.close()

    class InjuryLog(BaseCallback):
        """Episode metrics to TensorBoard: peak lumbar / IARV, end-stop rate, stroke used, and each reward term."""

        def _on_step(self):
            rows = [i for i in self.locals["infos"] if "episode" in i]
            if rows:
                self.logger.record_mean("injury/peak_over_iarv", float(np.mean([i["lumbar_iarv_ratio"] for i in rows])))
                self.logger.record_mean("injury/end_stop_rate", float(np.mean([i["end_stop_hit"] for i in rows])))
                self.logger.record_mean("injury/stroke_used_m", float(np.mean([i["stroke_max_m"] for i in rows])))
                for name in REWARD_TERMS:
                    self.logger.record_mean(f"reward/{name}", float(np.mean([i["episode_reward_terms"][name]
                                                                              for i in rows])))
            return True

    class GridEvalAndCheckpoint(BaseCallback):
        """Every ``eval_every`` steps: evaluate, keep the best model by ``select_by``; checkpoint too.

        ``iarv`` and ``oracle`` evaluate on the default grid, ``validation`` on scenarios drawn from the
        run's training ranges (agents/selection.py has the scores).  The bound of ``oracle`` and
        ``validation`` is the oracle's peak, solved once per run (cached on disk).
        With ``eval_condition`` "training" a run trained with sensor noise or MR lag is evaluated with its
        noise and the middle of its lag range (a robust run is kept for how it does under what it trained
        for); "nominal" evaluates without either.
        The best score so far is kept in best_model.json, so a resumed run keeps its best model.
        """

        def __init__(self):
            super().__init__()
            self.grid = validation_grid(c) if c["select_by"] == "validation" else make_grid()
            self.best_file = run / "best_model.json"
            self.best = float("inf")
            if self.best_file.is_file() and (run / "best_model.zip").is_file():
                self.best = float(json.loads(self.best_file.read_text())["score"])
            self.bound = None
            self.env_kwargs = evaluation_condition(c)

        def _on_training_start(self):
            t = self.model.num_timesteps
            self.next_eval = (t // c["eval_every"] + 1) * c["eval_every"]
            self.next_ckpt = (t // c["checkpoint_every"] + 1) * c["checkpoint_every"]
            if c["select_by"] != "iarv":
                from crashseat_env.agents.registry import resolve_policy

                oracle = run_policy(resolve_policy("oracle"), self.grid, env_kwargs=self.env_kwargs)["records"]
                self.bound = np.array([r["peak_lumbar_N"] for r in oracle])

        def _on_step(self):
            t = self.model.num_timesteps
            if t >= self.next_ckpt:
                save_checkpoint(self.model, run, c)
                self.next_ckpt += c["checkpoint_every"]
            if t >= self.next_eval:
                policy = as_policy(self.model, c["action_repeat"], c["observe"], c["history_lags"],
                                   c["action_mapping"])
                recs = run_policy(policy, self.grid, env_kwargs=self.env_kwargs)["records"]
                result = selection_score(c["select_by"], recs, self.bound)
                for key, value in result.items():
                    if key != "score":
                        self.logger.record(f"eval/{key}", value)
                score = result["score"]
                if score < self.best:
                    self.best = score
                    save_model(self.model, run / "best_model.zip", c)
                    atomic_write_text(self.best_file, json.dumps({"score": score, "num_timesteps": int(t),
                                                                  "select_by": c["select_by"]}) + "\n")
                self.next_eval += c["eval_every"]
            return True

    class LogStdSchedule(BaseCallback):
        """Set PPO's action-noise log std from the schedule before each rollout (it is then not learned)."""

        def _on_training_start(self):
            self.model.policy.log_std.requires_grad_(False)

        def _on_rollout_start(self):
            start, end = c["log_std_schedule"]
            frac = min(1.0, self.model.num_timesteps / total)
            self.model.policy.log_std.data.fill_(start + (end - start) * frac)
            self.logger.record("train/scheduled_log_std", start + (end - start) * frac)

        def _on_step(self):
            return True

    callbacks = [Progress(), InjuryLog(), GridEvalAndCheckpoint()]
    if c["log_std_schedule"] is not None:
        callbacks.append(LogStdSchedule())
    return callbacks


def as_policy(model, action_repeat: int = 1, observe: str = "basic", history_lags=(), action_mapping="absolute"):
    """The model as a crashseat policy, with its current normalisation statistics."""
    from stable_baselines3.common.vec_env import VecNormalize

    from crashseat_env.agents.policy import SB3Policy

    env = model.get_env()
    rms = env.obs_rms if isinstance(env, VecNormalize) else None
    clip = env.clip_obs if isinstance(env, VecNormalize) else 10.0
    return SB3Policy(model, rms, clip, name="learned", action_repeat=action_repeat, observe=observe,
                     history_lags=history_lags, action_mapping=action_mapping)


# ----------------------------------------------------------------------------- 7. saving
def save_model(model, path: Path, c: dict) -> None:
    """Model, its normalisation statistics (``<stem>.vecnormalize.pkl``) and control settings
    (``<stem>.crashseat.json``), each written atomically."""
    from stable_baselines3.common.vec_env import VecNormalize

    from crashseat_env.agents.policy import settings_path
    from crashseat_env.io import atomic_write, atomic_write_text

    atomic_write(path, lambda tmp: model.save(tmp), suffix=".zip")
    env = model.get_env()
    if isinstance(env, VecNormalize):
        atomic_write(path.with_suffix(".vecnormalize.pkl"), lambda tmp: env.save(tmp))
    settings = {k: c[k] for k in ("action_repeat", "observe", "history_lags", "action_mapping")}
    atomic_write_text(settings_path(path), json.dumps(settings) + "\n")


def save_checkpoint(model, run: Path, c: dict) -> None:
    save_model(model, run / "checkpoint.zip", c)
    if c["keep_checkpoints"]:
        (run / "checkpoints").mkdir(exist_ok=True)
        save_model(model, run / "checkpoints" / f"step{int(model.num_timesteps)}.zip", c)
    from crashseat_env.io import atomic_write_text

    atomic_write_text(run / "checkpoint.json", json.dumps({"num_timesteps": int(model.num_timesteps)}) + "\n")


# ----------------------------------------------------------------------------- 8. final evaluation
def final_evaluation(model_path: Path, run: Path, grid_name: str = "default",
                     baselines=("passive", "skyhook-paper", "skyhook-tuned", "soft-landing",
                                "soft-landing-feedback", "vlea")) -> dict:
    from crashseat_env.agents.policy import load_sb3_policy
    from crashseat_env import evaluate as ev
    from crashseat_env.io import atomic_write_text
    from crashseat_env.agents.registry import resolve_policy

    grid = ev.make_grid() if grid_name == "default" else ev.make_grid(pulses=["paper"], equipment=[0.0])
    learned = load_sb3_policy(model_path)
    learned.name = "learned"
    results = {"learned": ev.run_policy(learned, grid, record=True)}
    for name in baselines:
        results[name] = ev.run_policy(resolve_policy(name), grid, record=True)
    oracle = ev.run_policy(resolve_policy("oracle"), grid, record=True)
    results["oracle"] = oracle
    bound = {(r["occupant"], r["pulse"], r["equipment_kg"]): r["peak_lumbar_N"] for r in oracle["records"]}
    records = [r for res in results.values() for r in res["records"]]
    ev.attach_bound(records, bound)
    summary = ev.summarise(records)
    print(ev.format_table(records, summary))
    atomic_write_text(run / "evaluation.json", ev.to_json(records, summary))
    (run / "plots").mkdir(exist_ok=True)
    ev.plot(results, run / "plots")
    return {"records": records, "summary": summary}


# ----------------------------------------------------------------------------- main
def parse_args(argv=None):
    from crashseat_env.agents.selection import SELECT_BY

    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("--config", help="TOML or JSON file with any keys of DEFAULT_CONFIG")
    ap.add_argument("--resume", help="run directory to continue (uses its saved config)")
    ap.add_argument("--force", action="store_true", help="overwrite an existing run directory")
    ap.add_argument("--algo", choices=("ppo", "sac", "td3"))
    ap.add_argument("--num-envs", dest="num_envs", type=int)
    ap.add_argument("--total-timesteps", dest="total_timesteps", type=int)
    ap.add_argument("--seed", type=int)
    ap.add_argument("--sensor-noise-std", dest="sensor_noise_std", type=float)
    ap.add_argument("--eval-every", dest="eval_every", type=int)
    ap.add_argument("--select-by", dest="select_by", choices=SELECT_BY,
                    help=f"which evaluation keeps best_model.zip (default: {DEFAULT_CONFIG['select_by']})")
    ap.add_argument("--checkpoint-every", dest="checkpoint_every", type=int)
    ap.add_argument("--no-normalize-obs", dest="normalize_obs", action="store_const", const=False)
    ap.add_argument("--final-eval-grid", dest="final_eval_grid", choices=("default", "paper"))
    ap.add_argument("--out")
    ap.add_argument("--name")
    ap.add_argument("--device", choices=("cpu", "cuda", "auto"))
    ap.add_argument("--no-final-eval", action="store_true", help="skip the final evaluation table")
    ap.add_argument("--export-pretrained", nargs="?", const="pretrained", choices=("pretrained", "pretrained-robust"),
                    help="copy the best model into agents/pretrained/ (or pretrained/robust/ for "
                         "pretrained-robust): how the shipped policies are made")
    return ap.parse_args(argv)


def main(argv=None) -> int:
    args = parse_args(argv)
    try:
        if args.resume:
            run = Path(args.resume)
            if not (run / "config.json").is_file() or not (run / "checkpoint.zip").is_file():
                raise ValueError(f"--resume {str(run)!r} holds no run (config.json and checkpoint.zip are needed)")
            saved = _check_keys(json.loads((run / "config.json").read_text()), str(run))
            config = validate_config({**json.loads(json.dumps(DEFAULT_CONFIG)), **saved})
        else:
            config = load_config(args)
            run = prepare_run_dir(config, args.force)
    except ValueError as exc:
        print(f"train.py: error: {exc}", file=sys.stderr)
        return 2
    import torch
    from stable_baselines3.common.utils import set_random_seed

    from crashseat_env.io import atomic_write_text

    torch.set_num_threads(config["torch_threads"])
    set_random_seed(config["seed"])
    atomic_write_text(run / "config.json", json.dumps(config, indent=2) + "\n")
    total = config["total_timesteps"]
    if args.resume:
        import stable_baselines3 as sb3

        venv = make_env(config, run / "checkpoint.vecnormalize.pkl")
        model = getattr(sb3, config["algo"].upper()).load(str(run / "checkpoint.zip"), env=venv,
                                                          device=config["device"],
                                                          tensorboard_log=_tensorboard_dir(run))
    else:
        venv = make_env(config)
        try:
            model = make_model(config, venv, run)
        except (TypeError, ValueError, AssertionError) as exc:
            print(f"train.py: error: {config['algo']} rejected the configuration (algo_kwargs "
                  f"{config['algo_kwargs']}, policy_kwargs {config['policy_kwargs']}): {exc}", file=sys.stderr)
            return 2
        if config["imitation_scenarios"]:
            warm_start(model, venv, config, run)
    remaining = max(0, total - model.num_timesteps)
    t0 = time.time()
    # ------------------------------------------------------------------------- 6. learning
    try:
        model.learn(remaining, callback=make_callbacks(config, run, total), reset_num_timesteps=False,
                    tb_log_name="run")
    except KeyboardInterrupt:
        save_checkpoint(model, run, config)
        print(f"\ninterrupted at {model.num_timesteps} steps; checkpoint saved. Continue with: "
              f"python train.py --resume {run}")
        return 130
    save_checkpoint(model, run, config)
    save_model(model, run / "final_model.zip", config)
    wall = time.time() - t0
    atomic_write_text(run / "training.json", json.dumps({"num_timesteps": int(model.num_timesteps),
                                                         "wall_s": wall}, indent=2) + "\n")
    print(f"trained {model.num_timesteps} steps in {wall:.0f} s; run directory {run}")
    best = run / "best_model.zip"
    chosen = best if best.is_file() else run / "final_model.zip"
    summary = None
    if not args.no_final_eval:
        summary = final_evaluation(chosen, run, config["final_eval_grid"])["summary"]
    if args.export_pretrained:
        export_pretrained(chosen, run, config, model.num_timesteps, wall, summary, argv, args.export_pretrained)
    return 0


def export_pretrained(model_path: Path, run: Path, config: dict, steps: int, wall: float, summary, argv,
                      name: str = "pretrained") -> None:
    """Copy ``model_path`` and its statistics to the shipped policy ``name`` with a summary of how it was made."""
    import platform
    import shutil

    from crashseat_env.io import atomic_write_text

    dest = Path(__file__).resolve().parent / "agents" / "pretrained"
    if name == "pretrained-robust":
        dest = dest / "robust"
    dest.mkdir(parents=True, exist_ok=True)
    shutil.copyfile(model_path, dest / "model.zip")
    stats = model_path.with_suffix(".vecnormalize.pkl")
    if stats.is_file():
        shutil.copyfile(stats, dest / "model.vecnormalize.pkl")
    from crashseat_env.agents.policy import settings_path

    if settings_path(model_path).is_file():
        shutil.copyfile(settings_path(model_path), settings_path(dest / "model.zip"))
    meta = {"command": "python train.py " + " ".join(argv if argv is not None else sys.argv[1:]),
            "model": model_path.name, "num_timesteps": int(steps), "wall_s": wall, "config": config,
            "machine": f"{platform.platform()}, {os.cpu_count()} CPUs", "env_id": crashseat_env.ENV_ID,
            "final_evaluation_summary": summary}
    atomic_write_text(dest / "training_summary.json", json.dumps(meta, indent=2) + "\n")
    print(f"exported {model_path} to {dest}")


if __name__ == "__main__":
    sys.exit(main())
