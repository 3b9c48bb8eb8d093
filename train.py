#!/usr/bin/env python3
"""Train a crash-seat MREA controller with Stable-Baselines3, then compare it with the baselines.

Read it top to bottom: 1 configuration, 2 run directory, 3 environment, 4 model, 5 callbacks,
6 saving, 7 learning (Ctrl-C saves a checkpoint), 8 the final evaluation table (the code path of
``crashseat evaluate``), then ``main``, which runs them in that order.

    python train.py                                  # PPO with the defaults of agents/config.py
    python train.py --algo sac --total-timesteps 200000 --num-envs 32
    python train.py --config my_run.toml             # any key of DEFAULT_CONFIG
    python train.py --resume runs/ppo-seed0          # continue an interrupted run to its budget (or a larger one)
    python train.py --task ride-crash --config agents/configs/ride-crash.toml   # the ride-and-crash task

``--task ride-crash`` trains on ``CrashSeatRide-v0`` (flight on the seat suspension, then maybe a crash; the
12-value ``ride`` observation).  Its best model is kept by the mean deterministic return on validation segments
(:func:`ride_validation`: the training objective itself, a few seconds per evaluation, no oracle solve), and
its final table is :func:`crashseat_env.ride_results.measure_controller` on a reduced flight set beside the
ride baselines (:func:`final_ride_evaluation`), not the crash task's grids.  Its shipped config warm-starts the
model by cloning a causal teacher in DAgger rounds (:func:`warm_start`, ``imitation_teacher``), and the clone
itself is evaluated at step 0 as a candidate for the best model.

The config is one typed schema, :class:`crashseat_env.agents.config.TrainConfig`; the stack between the
simulator and the network (relative action, action repeat, history, normalisation) is one object,
:class:`crashseat_env.agents.pipeline.ControlPipeline`, which builds the training env here, the evaluation
policy everywhere, and is saved with every model.  What a run evaluates that does not depend on its policy (the
oracle bound of its selection crashes, the final table's baseline and oracle rows) is submitted first and solved
in a worker process while the policy trains (``background_workers``, :mod:`crashseat_env.agents.prefetch`).

Resuming (``--resume RUN``) continues the run from its last checkpoint unit (checkpoint.zip, its statistics and,
written last, its manifest; when a kill interrupted its save, from the previous complete unit, which a save keeps
as checkpoint.prev.zip until the new manifest is written: agents/checkpoints.py).  A run folder is locked while
a run uses it (RUN/.lock, agents/runlock.py): a second train.py on it is refused, naming the holder's pid.
What is restored: the SB3 model as SB3 saves it (network weights, optimiser state, PPO's log std, SAC's
entropy coefficient, ``num_timesteps``, the update count, the episode-info buffer and the schedules, which
follow ``num_timesteps`` over the budget), the observation normalisation's running statistics (mean,
variance, count, from the unit's obs_stats.json, not a pickle), the best model's score (its manifest), the
evaluation and checkpoint schedule, the training wall time, the TensorBoard curve (it goes on
in the same ``tb/run_N`` folder) and the training env's scenario draws: the manifest records every system's
seed and current episode ``e`` (``draws``, ``CrashSeatVectorEnv.draw_state``), and the resumed env's first
reset starts episode ``e + 1`` of each system's seed, so the resumed run trains on the scenarios (and sensor
noise, keyed the same way) that the uninterrupted run would have drawn next, not on episode 0 again.  What
still differs from an uninterrupted run:

* the episodes in progress at the checkpoint are abandoned: SB3 saves no env state and discards its last
  observation on load, so it resets the env and every system starts its next episode at once (the steps left
  in those episodes are never simulated, and from there on every step falls at another point of its episode;
  the observation history and action-repeat clocks restart with the new episodes);
* the transitions collected since the last update are lost: SB3 does not save PPO's rollout buffer (steps of
  a partly collected rollout are counted in ``num_timesteps`` but never trained on, and later updates fall at
  other step counts) nor SAC's / TD3's replay buffer (the resumed run starts with an empty buffer and, past
  ``learning_starts``, trains on it at once, without a new warm-up of random actions);
* the random number generators restart: loading re-seeds Python, NumPy and torch (and the action space) with
  the run's seed, so the action noise the policy samples repeats the stream of the run's start instead of
  continuing where it stood;
* a larger ``--total-timesteps`` changes the budget the learning-rate and log-std schedules run over: from
  the checkpoint on they are where the new budget puts them at that step (a jump from where they stood).

A checkpoint saved before the draws were recorded still resumes, with a note that its draws restart from
episode 0 of the run's seed.
"""
from __future__ import annotations

import argparse
import json
import os
import platform
import shutil
import sys
import time
import tomllib
from pathlib import Path

# One thread per BLAS/OpenMP pool unless the user says otherwise: the networks are small and the simulator
# is NumPy, and threads fighting over 2 cores cost several times the speed (docs/TRAINING_STUDY.md).
for _var in ("OMP_NUM_THREADS", "OPENBLAS_NUM_THREADS", "MKL_NUM_THREADS"):
    os.environ.setdefault(_var, "1")

import numpy as np  # noqa: E402
import stable_baselines3 as sb3  # noqa: E402
import torch  # noqa: E402
from stable_baselines3.common.callbacks import BaseCallback  # noqa: E402
from stable_baselines3.common.utils import set_random_seed  # noqa: E402
from gymnasium.vector import AutoresetMode  # noqa: E402
from stable_baselines3.common.vec_env import VecNormalize  # noqa: E402

import crashseat_env  # noqa: E402
from crashseat_env import evaluate as ev  # noqa: E402
from crashseat_env import ride_results  # noqa: E402
from crashseat_env.agents import evaluation_condition, imitation, load_sb3_policy  # noqa: E402
from crashseat_env.agents.checkpoints import latest_checkpoint, save_checkpoint_unit  # noqa: E402
from crashseat_env.agents.config import DEFAULT_CONFIG, TASKS, TrainConfig  # noqa: E402
from crashseat_env.agents.hyperparams import ALGORITHMS, algo_arguments  # noqa: E402
from crashseat_env.agents.pipeline import ACTION_MAPPINGS, ObsStats, copy_unit, read_unit  # noqa: E402
from crashseat_env.agents.prefetch import MIN_BACKGROUND_TIMESTEPS, Prefetch, oracle_peaks, policy_results  # noqa: E402
from crashseat_env.agents.registry import resolve_policy  # noqa: E402
from crashseat_env.agents.runlock import LOCK_NAME, RunLock, empty_run_dir  # noqa: E402
from crashseat_env.agents.selection import SELECT_BY, VALIDATION_SEED, selection_score, validation_grid  # noqa: E402
from crashseat_env.io import atomic_write_text  # noqa: E402
from crashseat_env.progress import progress_bar, write  # noqa: E402
from crashseat_env.ride_env import CrashSeatRideVectorEnv  # noqa: E402
from crashseat_env.runner import play  # noqa: E402


# ----------------------------------------------------------------------------- 1. configuration
def _config(c) -> TrainConfig:
    """``c`` as a TrainConfig (the helpers below also take the plain table of config.json)."""
    return c if isinstance(c, TrainConfig) else TrainConfig.from_dict(c)


def validate_config(c: dict) -> dict:
    """The checked, normalised table of a config (``ValueError`` naming the key and the value)."""
    return TrainConfig.from_dict(c).to_dict()


def read_config_file(path) -> dict:
    """The table of keys of a TOML (``.toml``) or JSON file."""
    path = Path(path)
    if not path.is_file():
        raise ValueError(f"config file {str(path)!r} does not exist")
    try:
        return tomllib.loads(path.read_text()) if path.suffix == ".toml" else json.loads(path.read_text())
    except (tomllib.TOMLDecodeError, json.JSONDecodeError, UnicodeDecodeError) as exc:
        raise ValueError(f"config file {str(path)!r} is not valid {'TOML' if path.suffix == '.toml' else 'JSON'}: "
                         f"{exc}") from None


def cli_overrides(args) -> dict:
    """The config keys given on the command line."""
    return {key: getattr(args, key) for key in DEFAULT_CONFIG if getattr(args, key, None) is not None}


def load_config(args) -> TrainConfig:
    """Defaults, then a TOML/JSON file, then command-line options; unknown keys and wrong values are errors."""
    data, cli = {}, cli_overrides(args)
    if args.config:
        data = read_config_file(args.config)
        if not isinstance(data, dict):
            raise ValueError(f"config file {args.config!r} must hold a table of config keys, got {data!r}")
        task = {"task": cli["task"]} if "task" in cli else {}     # --task decides which keys the file may set
        TrainConfig.from_dict({**data, **task}, where=str(args.config))      # the file's own keys, named in errors
    return TrainConfig.from_dict({**data, **cli})


# ----------------------------------------------------------------------------- 2. run directory
def prepare_run_dir(c: TrainConfig, force: bool, lock: RunLock | None = None) -> Path:
    """The run's folder, ``out/name``.  The name is a plain folder name (it cannot reach outside ``out``); an
    existing run folder is an error, or with ``force`` is emptied first, so that nothing of an earlier run
    (its best model, its score) survives into the new one; a non-empty folder that is not a run is refused.
    ``lock`` (agents/runlock.py) is taken before anything in the folder changes: a folder another run holds
    is refused, naming its pid."""
    run = Path(c.out) / c.run_name
    if lock is not None and (run / LOCK_NAME).is_file():
        lock.acquire()          # a folder in use is refused first, whatever else it holds
    if run.exists() and any(p.name != LOCK_NAME for p in run.iterdir()):
        if not force:
            raise ValueError(f"run directory {str(run)!r} already exists; use --force to start it again or "
                             "--resume to continue")
        if not (run / "config.json").is_file():
            raise ValueError(f"run directory {str(run)!r} is not empty and holds no train.py run (no config.json); "
                             "refusing to clear it")
        if lock is not None:
            lock.acquire()
        empty_run_dir(run)      # all but the lock
    run.mkdir(parents=True, exist_ok=True)
    if not os.access(run, os.W_OK):
        raise ValueError(f"run directory {str(run)!r} is not writable")
    if lock is not None:
        lock.acquire()
    return run


def resume_config(run: Path, args) -> TrainConfig:
    """The saved config of the run to resume.  A larger ``--total-timesteps`` is honoured; any other option
    that differs from the saved run (``--algo``, ``--seed``, a ``--config`` file, ...) is an error."""
    if not (run / "config.json").is_file() or not (run / "checkpoint.zip").is_file():
        raise ValueError(f"--resume {str(run)!r} holds no run (config.json and checkpoint.zip are needed)")
    if args.force or args.config:
        raise ValueError(f"--resume {str(run)!r} continues the run as it was configured; it takes no "
                         f"{'--force' if args.force else '--config'} (start a new run for another configuration)")
    try:
        saved = json.loads((run / "config.json").read_text())
    except ValueError as exc:
        raise ValueError(f"--resume {str(run)!r}: config.json could not be read: {exc}") from None
    if not isinstance(saved, dict):
        raise ValueError(f"--resume {str(run)!r}: config.json must hold a table of config keys, got {saved!r}")
    config = TrainConfig.from_dict({**DEFAULT_CONFIG, **saved}, where=str(run / "config.json"))
    return config.resumed(cli_overrides(args), where=f"--resume {str(run)!r}")


# ----------------------------------------------------------------------------- 3. environment
def make_env(c, stats: ObsStats | None = None, draws: dict | None = None):
    """The training env: one batched simulator of ``num_envs`` systems through the run's control pipeline,
    seeded with the run's seed; ``stats`` resume the observation normalisation of a checkpoint and ``draws``
    (its :func:`draw_state`) its scenario draws: the first reset then starts every system's next episode
    instead of episode 0 (``ValueError`` for a draw state of another number of systems), unless a model built
    or loaded on the env seeds it again, as SB3 does (:func:`setup` drops that seed)."""
    c = _config(c)
    venv = crashseat_env.make_sb3_vec_env(c.num_envs, step_info=False, task=c.task,      # PPO reads no step info
                                          **c.env_kwargs())
    if draws is None:
        venv.seed(c.seed)
    else:
        venv.env_method("restore_draw_state", draws)
    return c.pipeline.wrap(venv, stats)


def draw_state(venv) -> dict | None:
    """Where the training env's scenario draws stand: every system's seed and current episode
    (``CrashSeatVectorEnv.draw_state``, reached through the pipeline's wrappers), or None for an env that has
    not been reset yet or is not a crash-seat env."""
    try:
        state = venv.env_method("draw_state")[0]
    except AttributeError:
        return None
    return state if state["seeds"] else None


# ----------------------------------------------------------------------------- 4. model
def make_model(c, venv, run: Path):
    c = _config(c)
    kwargs = algo_arguments(c.algo, c.num_envs, c.algo_kwargs)
    policy_kwargs = {**kwargs.pop("policy_kwargs", {}), **c.policy_kwargs}
    policy_kwargs["net_arch"] = {"pi": list(c.net), "vf": list(c.net)} if c.algo == "ppo" else list(c.net)
    kwargs["policy_kwargs"] = policy_kwargs
    if c.lr_schedule == "linear":
        kwargs["learning_rate"] = linear_schedule(float(kwargs["learning_rate"]))
    model = getattr(sb3, c.algo.upper())("MlpPolicy", venv, seed=c.seed, device=c.device, verbose=0,
                                         tensorboard_log=_tensorboard_dir(run), **kwargs)
    if c.initial_action_mean is not None:
        # SB3 initialises the action layer's weights ~0.01, so its bias is the fresh policy's mean action
        with torch.no_grad():
            model.policy.action_net.bias.fill_(c.initial_action_mean)
    return model


def warm_start(model, venv, c: TrainConfig, run: Path) -> dict:
    """Clone the oracle, or ``imitation_teacher`` in ``imitation_rounds`` DAgger rounds, into the fresh model
    (agents/imitation.py); sets the observation statistics from the first round's demonstrations so the model
    sees them normalised as in training.  Summary in imitation.json."""
    if c.imitation_teacher:
        return _clone_teacher(model, venv, c, run)
    t0 = time.time()
    demos = imitation.oracle_demonstrations(c.env_kwargs(), c.imitation_scenarios, seed=c.seed + 1_000_003,
                                            gamma=float(model.gamma), history_lags=c.history_lags,
                                            action_mapping=c.action_mapping)
    x = demos["obs"]
    stats = _set_obs_stats(venv, x.mean(axis=0), x.var(axis=0), len(x))
    x = x if stats is None else stats.normalize(x)
    fit = imitation.pretrain(model, x, demos["actions"], demos["returns"], c.imitation_epochs, seed=c.seed)
    summary = {**fit, "scenarios": demos["scenarios"],
               "oracle_mean_peak_over_iarv": demos["oracle_mean_peak_over_iarv"], "wall_s": time.time() - t0}
    atomic_write_text(run / "imitation.json", json.dumps(summary, indent=2) + "\n")
    print(f"imitation: {fit['samples']} oracle steps from {demos['scenarios']} scenarios, action MSE "
          f"{fit['action_mse']:.4f}, {summary['wall_s']:.0f} s")
    return summary


def _set_obs_stats(venv, mean, var, count: float) -> ObsStats | None:
    """Set a ``VecNormalize``'s statistics (the warm start's demonstrations') and return them (None without one)."""
    if not isinstance(venv, VecNormalize):
        return None
    stats = ObsStats(np.array(mean, dtype=np.float64), np.array(var, dtype=np.float64), float(count),
                     float(venv.clip_obs), float(venv.epsilon))
    stats.apply(venv)
    return stats


def _teacher(c: TrainConfig):
    """The run's imitation teacher as a policy: causal, reading the observation the run's policy reads."""
    spec = c.imitation_teacher
    if c.task == "ride-crash":
        from crashseat_env.ride_results import resolve
        teacher = resolve(spec)
    else:
        teacher = resolve_policy(spec)
    if getattr(teacher, "uses_scenario", False):
        raise ValueError(f"config imitation_teacher {spec!r} reads the scenario (not causal); DAgger labels the "
                         "clone's own states, which only a causal controller can (the oracle: imitation_teacher \"\")")
    if getattr(teacher, "observe", "basic") != c.observe:
        raise ValueError(f"config imitation_teacher {spec!r} reads the {getattr(teacher, 'observe', 'basic')!r} "
                         f"observation; this run's policy reads {c.observe!r}")
    if getattr(teacher, "absorber", "mrea") != "mrea":
        raise ValueError(f"config imitation_teacher {spec!r} drives a {teacher.absorber!r} absorber, not the MREA")
    return teacher


def _clone_teacher(model, venv, c: TrainConfig, run: Path) -> dict:
    t0 = time.time()
    teacher = _teacher(c)
    data, rounds, stats = [], [], None
    for r in range(c.imitation_rounds):
        student = None if r == 0 else c.pipeline.policy(model, stats, name="clone")
        demos = imitation.teacher_demonstrations(
            teacher, c.env_kwargs(), c.imitation_scenarios, seed=c.seed + 1_000_003 + r, gamma=float(model.gamma),
            task=c.task, history_lags=c.history_lags, action_mapping=c.action_mapping, student=student,
            flight_stride=imitation.FLIGHT_STRIDE)
        if r == 0:      # the statistics of every step the teacher flew, not of the thinned samples
            stats = _set_obs_stats(venv, demos["obs_mean"], demos["obs_var"], demos["obs_count"])
        data.append(demos)
        joined = {k: np.concatenate([d[k] for d in data]) for k in ("obs", "actions", "returns", "phase")}
        x = joined["obs"] if stats is None else stats.normalize(joined["obs"])
        fit = imitation.pretrain(model, x, joined["actions"], joined["returns"], c.imitation_epochs,
                                 seed=c.seed + r, weights=imitation.phase_weights(joined["phase"]))
        rounds.append({**fit, "round": r, "flown_by": "teacher" if r == 0 else "clone",
                       "mean_return": demos["mean_return"], "teacher_phase_share": float(demos["phase"].mean()),
                       "wall_s": time.time() - t0})
        print(f"imitation round {r} ({rounds[-1]['flown_by']} flew, mean return {demos['mean_return']:.3f}): "
              f"{fit['samples']} samples, action MSE {fit['action_mse']:.4f}, {time.time() - t0:.0f} s")
    summary = {"teacher": c.imitation_teacher, "scenarios_per_round": c.imitation_scenarios,
               "rounds": rounds, "wall_s": time.time() - t0}
    atomic_write_text(run / "imitation.json", json.dumps(summary, indent=2) + "\n")
    return summary


def linear_schedule(start: float):
    """Learning rate falling linearly from ``start`` to 0 as SB3's progress_remaining goes from 1 to 0."""
    return lambda progress_remaining: start * progress_remaining


def _tensorboard_dir(run: Path):
    try:
        import tensorboard  # noqa: F401 - optional: only whether it is installed matters
    except ImportError:
        print("note: tensorboard is not installed; no TensorBoard logs", file=sys.stderr)
        return None
    return str(run / "tb")


# ----------------------------------------------------------------------------- 5. callbacks
class Progress(BaseCallback):
    def __init__(self, total: int):
        super().__init__()
        self.total = total

    def _on_training_start(self):
        self.bar = progress_bar(desc="training", total=self.total, initial=self.model.num_timesteps, unit="step",
                                mininterval=1.0)

    def _on_step(self):
        self.bar.update(self.model.num_timesteps - self.bar.n)
        return True

    def _on_training_end(self):
        self.bar.close()


class InjuryLog(BaseCallback):
    """Episode metrics to TensorBoard: peak lumbar / IARV, end-stop rate, stroke used, and each reward term;
    ride-crash: the injury figures of the episodes with a crash, and the flight's weighted RMS a_w."""

    def _on_step(self):
        rows = [i for i in self.locals["infos"] if "episode" in i]
        crashes = [i for i in rows if i.get("crash", True)]     # every crash-task episode is a crash
        if crashes:
            self.logger.record_mean("injury/peak_over_iarv", float(np.mean([i["lumbar_iarv_ratio"] for i in crashes])))
            self.logger.record_mean("injury/end_stop_rate", float(np.mean([i["end_stop_hit"] for i in crashes])))
            self.logger.record_mean("injury/stroke_used_m", float(np.mean([i["stroke_max_m"] for i in crashes])))
        aw = [i["ride_aw_mps2"] for i in rows if np.isfinite(i.get("ride_aw_mps2", np.nan))]
        if aw:
            self.logger.record_mean("ride/aw_mps2", float(np.mean(aw)))
        if rows:
            for name in rows[0]["episode_reward_terms"]:        # the task's terms (REWARD_TERMS, + reward_ride)
                self.logger.record_mean(f"reward/{name}", float(np.mean([i["episode_reward_terms"][name]
                                                                          for i in rows])))
        return True


def ride_validation(policy, c: TrainConfig, seed: int = VALIDATION_SEED) -> dict:
    """ride-crash model selection: ``policy`` played deterministically on ``validation_scenarios`` segments of
    the training env (its ranges, crash probability, noise; one segment per system, drawn from a fixed seed that
    does not follow the run's, so every evaluation and every run sees the same segments).  The score (lower is
    better) is minus the mean episode return, the training objective itself: crash terms plus the ride term.
    Played by :func:`crashseat_env.runner.play`: the policy's calls are checked and it sees the clock, not the
    scenario's parameters (a learned policy declares no ``uses_scenario``)."""
    n = c.validation_scenarios
    env = CrashSeatRideVectorEnv(n, action_space="newtons", autoreset_mode=AutoresetMode.NEXT_STEP, **c.env_kwargs())
    obs, _ = env.reset(seed=seed)
    played = play(env, policy, obs, fields=("crash", "lumbar_iarv_ratio", "end_stop_hit", "ride_aw_mps2"),
                  clip_to_device=True)
    ret, end = played.returns, played.summary
    crash = end["crash"].astype(bool)
    return {"mean_return": float(ret.mean()),
            "crash_peak_over_iarv": float(end["lumbar_iarv_ratio"][crash].mean()) if crash.any() else float("nan"),
            "end_stop_hits": int(end["end_stop_hit"][crash].astype(bool).sum()),
            "ride_aw_mps2": float(np.nanmean(end["ride_aw_mps2"])), "score": -float(ret.mean())}


#: The Prefetch key of the selection bound (the final table's rows are ("final", controller name)).
BOUND_JOB = "selection bound"


def selection_grid(c: TrainConfig) -> list[dict] | None:
    """The crash scenarios that keep a run's best model (None for the ride-crash task, which has none)."""
    if c.task == "ride-crash":
        return None
    return validation_grid(c.to_dict()) if c.select_by == "validation" else ev.make_grid()


class GridEvalAndCheckpoint(BaseCallback):
    """Every ``eval_every`` steps: evaluate, keep the best model by ``select_by``; checkpoint too.

    ``iarv`` and ``oracle`` evaluate on the default grid, ``validation`` on scenarios drawn from the
    run's training ranges (agents/selection.py has the scores).  The bound of ``oracle`` and
    ``validation`` is the oracle's peak, solved once per run (cached on disk), in ``prefetch``'s worker
    process when it has one: the evaluations made before it arrives are saved as units in ``pending/`` and
    scored, in order, when it does (at the latest when training ends), so the best model is the one an
    in-process solve would have kept.
    With ``eval_condition`` "training" a run trained with sensor noise or MR lag is evaluated with its
    noise and the middle of its lag range (a robust run is kept for how it does under what it trained
    for); "nominal" evaluates without either.
    The best score is saved in the best model's manifest (and best_model.json), so a resumed run keeps it.
    ride-crash: ``validation`` is :func:`ride_validation` (no grid, no oracle).
    """

    def __init__(self, c: TrainConfig, run: Path, started: float, prefetch: Prefetch | None = None):
        super().__init__()
        self.c, self.run, self.started = c, run, started
        self.ride = c.task == "ride-crash"
        self.grid = selection_grid(c)
        self.best = best_score(run)
        self.bound = None
        self.env_kwargs = evaluation_condition(c.to_dict())
        self.prefetch = Prefetch(0) if prefetch is None else prefetch
        self.pending = []       # (timesteps, records, saved unit) of evaluations made before the bound was solved

    def _on_training_start(self):
        t, c = self.model.num_timesteps, self.c
        self.next_eval = (t // c.eval_every + 1) * c.eval_every
        self.next_ckpt = (t // c.checkpoint_every + 1) * c.checkpoint_every
        if self.grid is not None and c.select_by != "iarv" and self.bound is None:
            if not self.prefetch.submitted(BOUND_JOB):
                self.prefetch.submit(BOUND_JOB, oracle_peaks, self.grid, self.env_kwargs)
            # its own line before training's progress bar (a fresh cache takes a minute or two to solve)
            where = " in a background process, while training" if self.prefetch.background else ""
            write(f"oracle bound of the {c.select_by} scenarios ({len(self.grid)}): reading the cache or "
                  f"solving{where}")
            if not self.prefetch.background:
                self.bound = self.prefetch.result(BOUND_JOB)
        if t == 0 and c.imitation_scenarios:
            self._evaluate(t)       # the warm-started clone itself is a candidate for the best model

    def _on_step(self):
        t, c = self.model.num_timesteps, self.c
        if t >= self.next_ckpt:
            save_checkpoint(self.model, self.run, c, time.time() - self.started)
            self.next_ckpt += c.checkpoint_every
        if self.pending and self.prefetch.ready(BOUND_JOB):
            self._score_pending()
        if t >= self.next_eval:
            self._evaluate(t)
            self.next_eval += c.eval_every
        return True

    def _on_training_end(self):
        if self.pending:
            write(f"waiting for the oracle bound to score {len(self.pending)} evaluation(s)")
            self._score_pending()

    def _evaluate(self, t: int) -> None:
        c = self.c
        policy = c.pipeline.policy(self.model, name="learned")
        if self.ride:
            self._keep(t, ride_validation(policy, c))
            return
        recs = ev.run_policy(policy, self.grid, env_kwargs=self.env_kwargs)["records"]
        if c.select_by != "iarv" and self.bound is None:
            if not self.prefetch.ready(BOUND_JOB):
                # scored once the background solve ends; the model as it is now is kept until then
                unit = self.run / "pending" / f"step{int(t)}.zip"
                unit.parent.mkdir(exist_ok=True)
                save_model(self.model, unit, c)
                self.pending.append((int(t), recs, unit))
                return
            self._score_pending()
        self._keep(t, selection_score(c.select_by, recs, self.bound))

    def _score_pending(self) -> None:
        """Score the evaluations made before the oracle bound was solved, in their order, with the bound."""
        self.bound = self.prefetch.result(BOUND_JOB)
        for t, recs, unit in self.pending:
            self._keep(t, selection_score(self.c.select_by, recs, self.bound), unit, late=True)
        self.pending = []
        shutil.rmtree(self.run / "pending", ignore_errors=True)

    def _keep(self, t: int, result: dict, unit: Path | None = None, late: bool = False) -> None:
        """Log evaluation ``result`` of step ``t`` and keep the model as the best if it scores lowest so far:
        the live model, or the ``unit`` saved at step ``t`` (an evaluation scored after the fact, ``late``)."""
        for key, value in result.items():
            if key != "score":
                self.logger.record(f"eval/{key}", value)
        headline = ", ".join(f"{k} {v:.3f}" if isinstance(v, float) else f"{k} {v}" for k, v in result.items())
        write(f"eval at {t:,} steps: {headline}" + ("  (best so far)" if result["score"] < self.best else "")
              + ("  (scored when the oracle bound arrived)" if late else ""))
        if result["score"] < self.best:
            self.best = result["score"]
            selection = {"score": self.best, "num_timesteps": int(t), "select_by": self.c.select_by}
            if unit is None:
                save_model(self.model, self.run / "best_model.zip", self.c, {"selection": selection})
            else:
                copy_unit(unit, self.run / "best_model.zip", {"selection": selection})
            atomic_write_text(self.run / "best_model.json", json.dumps(selection) + "\n")


class LogStdSchedule(BaseCallback):
    """Set PPO's action-noise log std from the schedule before each rollout (it is then not learned)."""

    def __init__(self, schedule, total: int):
        super().__init__()
        self.schedule, self.total = schedule, total

    def _on_training_start(self):
        self.model.policy.log_std.requires_grad_(False)

    def _on_rollout_start(self):
        start, end = self.schedule
        frac = min(1.0, self.model.num_timesteps / self.total)
        self.model.policy.log_std.data.fill_(start + (end - start) * frac)
        self.logger.record("train/scheduled_log_std", start + (end - start) * frac)

    def _on_step(self):
        return True


def make_callbacks(c, run: Path, total: int, started: float | None = None, prefetch: Prefetch | None = None) -> list:
    c = _config(c)
    # the evaluation callback first: its oracle solves (a fresh cache) run before the progress bar starts timing
    callbacks = [GridEvalAndCheckpoint(c, run, time.time() if started is None else started, prefetch),
                 Progress(total), InjuryLog()]
    if c.log_std_schedule is not None:
        callbacks.append(LogStdSchedule(c.log_std_schedule, total))
    return callbacks


def best_score(run: Path) -> float:
    """The selection score of the run's best model (inf if it has none, or its unit does not match its
    manifest); best_model.json for a run saved before manifests."""
    best = run / "best_model.zip"
    if not best.is_file():
        return float("inf")
    try:
        _, _, manifest = read_unit(best)
    except ValueError as exc:
        print(f"note: the best model is not used ({exc})", file=sys.stderr)
        return float("inf")
    if "selection" in manifest:
        return float(manifest["selection"]["score"])
    if (run / "best_model.json").is_file():
        return float(json.loads((run / "best_model.json").read_text())["score"])
    return float("inf")


# ----------------------------------------------------------------------------- 6. saving
def save_model(model, path: Path, c, extra: dict | None = None) -> None:
    """The model as a unit (agents/pipeline.py): ``<stem>.zip``, its normalisation statistics
    ``<stem>.obs_stats.json`` and, written last, its manifest ``<stem>.crashseat.json``."""
    _config(c).pipeline.save(model, path, extra)


def save_checkpoint(model, run: Path, c, wall_s: float = 0.0) -> None:
    """checkpoint.zip, the previous one kept as checkpoint.prev.zip until the new manifest is written (and
    checkpoints/step<N>.zip with keep_checkpoints: agents/checkpoints.py); ``wall_s``: training time so far,
    over every segment of a resumed run.  The unit's manifest (written last) also holds the training env's
    scenario draws, ``draws`` (:func:`draw_state`), which ``--resume`` continues; checkpoint.json repeats the
    progress without them."""
    c = _config(c)
    progress = {"num_timesteps": int(model.num_timesteps), "wall_s": float(wall_s)}
    draws = draw_state(model.get_env())
    extra = {**progress, "draws": draws} if draws is not None else progress
    save_checkpoint_unit(c.pipeline, model, run, extra, keep=c.keep_checkpoints)     # kill-safe: agents/checkpoints.py
    atomic_write_text(run / "checkpoint.json", json.dumps(progress) + "\n")


# ----------------------------------------------------------------------------- 7. learning
def setup(c: TrainConfig, run: Path, resume: bool):
    """The env and the model: fresh (optionally warm-started on the oracle) or from the run's checkpoint, whose
    env continues the checkpoint's scenario draws (module docstring: what a resumed run still does differently).
    Returns them and the training time of earlier segments."""
    if resume:      # the checkpoint's unit and its draw state are checked before anything is written
        ckpt, (_, stats, manifest) = latest_checkpoint(run)      # checkpoint.zip, or the last complete unit
        draws = manifest.get("draws")
        try:
            venv = make_env(c, stats, draws)
        except ValueError as exc:
            raise ValueError(f"--resume {str(run)!r}: the scenario draws of {str(ckpt)!r} do not fit the run: "
                             f"{exc}") from None
        if draws is None:
            print(f"note: {str(ckpt)!r} records no scenario draws (saved before checkpoints kept them): the "
                  f"resumed run draws its scenarios again from episode 0 of seed {c.seed}", file=sys.stderr)
    torch.set_num_threads(c.torch_threads)
    set_random_seed(c.seed)
    atomic_write_text(run / "config.json", json.dumps(c.to_dict(), indent=2) + "\n")
    if resume:
        model = getattr(sb3, c.algo.upper()).load(str(ckpt), env=venv, device=c.device,
                                                  tensorboard_log=_tensorboard_dir(run))
        if draws is not None:
            # loading seeds the env with the run's seed (SB3's set_random_seed), which would restart the draws
            # at its first reset: drop that seed so the reset continues the restored draws
            model.get_env().seed(None)
        return venv, model, float(manifest.get("wall_s", 0.0))
    venv = make_env(c)
    try:
        model = make_model(c, venv, run)
    except (TypeError, ValueError, AssertionError) as exc:
        raise ValueError(f"{c.algo} rejected the configuration (algo_kwargs {c.algo_kwargs}, policy_kwargs "
                         f"{c.policy_kwargs}): {exc}") from None
    if c.imitation_scenarios:
        warm_start(model, venv, c, run)
    return venv, model, 0.0


def learn(model, c: TrainConfig, run: Path, earlier_s: float, callbacks=(), prefetch: Prefetch | None = None
          ) -> float | None:
    """Train to the budget; the training time of all segments, or None after Ctrl-C (a checkpoint is saved).
    ``callbacks``: SB3 callbacks run after train.py's own; ``prefetch``: where the selection bound is solved
    (:func:`submit_evaluations`)."""
    t0 = time.time()
    started = t0 - earlier_s
    remaining = max(0, c.total_timesteps - model.num_timesteps)
    try:
        model.learn(remaining, callback=make_callbacks(c, run, c.total_timesteps, started, prefetch) + list(callbacks),
                    reset_num_timesteps=False, tb_log_name="run")
    except KeyboardInterrupt:
        shutil.rmtree(run / "pending", ignore_errors=True)     # evaluations not scored yet are dropped
        save_checkpoint(model, run, c, time.time() - started)
        print(f"\ninterrupted at {model.num_timesteps} steps; checkpoint saved. Continue with: "
              f"python train.py --resume {run}")
        return None
    wall = time.time() - started
    save_checkpoint(model, run, c, wall)
    save_model(model, run / "final_model.zip", c)
    atomic_write_text(run / "training.json", json.dumps({"num_timesteps": int(model.num_timesteps),
                                                         "wall_s": wall}, indent=2) + "\n")
    print(f"trained {model.num_timesteps} steps in {wall:.0f} s; run directory {run}")
    return wall


# ----------------------------------------------------------------------------- 8. final evaluation
#: The controllers of the final table beside the learned one (and the oracle, its bound).
FINAL_BASELINES = ("passive", "skyhook-paper", "skyhook-tuned", "soft-landing", "soft-landing-feedback", "vlea", "mpc")


def final_grid(grid_name: str) -> list[dict]:
    return ev.make_grid() if grid_name == "default" else ev.make_grid(pulses=["paper"], equipment=[0.0])


def submit_evaluations(prefetch: Prefetch, c: TrainConfig, final: bool) -> None:
    """Submit a crash-task run's policy-independent evaluations: its selection bound (not for select_by iarv)
    and, with ``final``, the final table's baseline and oracle rows (agents/prefetch.py)."""
    if c.task == "ride-crash":
        return
    if c.select_by != "iarv":
        prefetch.submit(BOUND_JOB, oracle_peaks, selection_grid(c), evaluation_condition(c.to_dict()))
    if final:
        for name in (*FINAL_BASELINES, "oracle"):
            prefetch.submit(("final", name), policy_results, name, final_grid(c.final_eval_grid))


def final_evaluation(model_path: Path, run: Path, grid_name: str = "default", baselines=FINAL_BASELINES,
                     prefetch: Prefetch | None = None) -> dict:
    """The learned model beside ``baselines`` and the oracle on the final grid: the table printed, evaluation.json
    and plots/.  Rows submitted to ``prefetch`` (:func:`submit_evaluations`) are taken from it."""
    grid = final_grid(grid_name)
    learned = load_sb3_policy(model_path)
    learned.name = "learned"
    results = {"learned": ev.run_policy(learned, grid, record=True)}
    for name in (*baselines, "oracle"):
        key = ("final", name)
        results[name] = prefetch.result(key) if prefetch is not None and prefetch.submitted(key) \
            else policy_results(name, grid)
    oracle = results["oracle"]
    bound = {(r["occupant"], r["pulse"], r["equipment_kg"]): r["peak_lumbar_N"] for r in oracle["records"]}
    records = [r for res in results.values() for r in res["records"]]
    ev.attach_bound(records, bound)
    summary = ev.summarise(records)
    atomic_write_text(run / "evaluation.txt", ev.format_table(records, summary) + "\n")
    atomic_write_text(run / "evaluation.json", ev.to_json(records, summary))
    (run / "plots").mkdir(exist_ok=True)
    ev.plot(results, run / "plots")
    print(final_report(model_path, run, grid_name, len(grid), summary))
    return {"records": records, "summary": summary}


#: The training targets the final report shows (docs/RESULTS.md judges them over both grids, default and
#: held-out; the report over the run's final grid only): mean and worst peak over the oracle bound.
FINAL_TARGETS = {"mean_oracle_ratio": 1.05, "worst_oracle_ratio": 1.15}


def final_report(model_path: Path, run: Path, grid_name: str, crashes: int, summary: list[dict]) -> str:
    """The end of a run, summary first: which model 'learned' is, its row beside every yardstick, the targets
    met or missed, and where the per-scenario table, the JSON, the plots and the TensorBoard logs are."""
    sel = _selection(model_path, run)
    which = (f"{model_path} (kept at {sel['num_timesteps']:,} steps by select_by {sel['select_by']}, score "
             f"{sel['score']:.3f})" if sel else f"{model_path} (no best model was kept: the final model)")
    lines = [f"\nfinal evaluation, {grid_name} grid ({crashes} crashes): 'learned' is {which}", "",
             ev.format_summary(summary), ""]
    learned = next(s for s in summary if s["policy"] == "learned")
    lines.append(f"targets (docs/RESULTS.md judges them over both grids; here the {grid_name} grid only):")
    for key, limit in FINAL_TARGETS.items():
        value = learned[key]
        lines.append(f"  {key.replace('_', ' ')} <= {limit:.2f}: {value:.4f} "
                     f"{'met' if value <= limit else 'MISSED'}")
    tuned = next((s for s in summary if s["policy"] == "skyhook-tuned"), None)
    if tuned is not None:
        gain = 1 - learned["mean_iarv_ratio"] / tuned["mean_iarv_ratio"]
        lines.append(f"  mean peak / IARV at least 10 % below skyhook-tuned: {100 * gain:+.1f} % "
                     f"{'met' if gain >= 0.10 else 'MISSED'}")
    tb = run / "tb"
    lines += ["", f"per-scenario table: {run / 'evaluation.txt'}", f"results as JSON: {run / 'evaluation.json'}",
              f"plots: {run / 'plots'}/"]
    if tb.is_dir():
        lines.append(f"TensorBoard: tensorboard --logdir {tb}")
    return "\n".join(lines)


def final_ride_evaluation(model_path: Path, run: Path, flight_systems: int,
                          baselines=("ride-passive", "ride-crash-switched", "ride-crash-switched+pretrained"),
                          crash_only=("soft-landing-feedback", "pretrained")) -> dict:
    """ride-crash: the trained controller beside the ride baselines (crashseat_env.ride_results), on the 24 crashes
    of the default grid (each at a random moment of a 3 s segment) and a REDUCED flight set of ``flight_systems``
    10 s segments (docs/RESULTS.md: 1053), so that it takes a minute, not half an hour.  Written to
    evaluation_ride.json."""
    learned = load_sb3_policy(model_path)
    learned.name = "learned"
    print(f"ride-and-crash evaluation: {flight_systems} flight segments of {ride_results.FLIGHT_SEGMENT_S:g} s (a "
          f"REDUCED set: docs/RESULTS.md uses {ride_results.FLIGHT_SYSTEMS}), 24 crashes at random moments of 3 s "
          "segments")
    rows = [ride_results.measure_controller(spec, flight_systems=flight_systems) for spec in (learned, *baselines)]
    data = {"controllers": rows, "crash_only": ride_results.crash_only_reference(crash_only),
            "flight_systems": flight_systems, "flight_segment_s": ride_results.FLIGHT_SEGMENT_S,
            "response_force_N": ride_results.RESPONSE_FORCE_N, "reduced_flight_set": True}
    print(ride_results.format_table(data))
    print(f"(ride figures over {rows[0]['flight_s']:.0f} s of settled flight: the reduced set, not the RESULTS.md one)")
    atomic_write_text(run / "evaluation_ride.json", ride_results.to_json(data) + "\n")
    return data


def _selection(model_path: Path, run: Path) -> dict | None:
    """How the run's best model was kept (best_model.json), if ``model_path`` is it."""
    kept = run / "best_model.json"
    return json.loads(kept.read_text()) if model_path.name == "best_model.zip" and kept.is_file() else None


def export_pretrained(model_path: Path, run: Path, config, steps: int, wall: float, summary, argv,
                      name: str = "pretrained") -> None:
    """Copy ``model_path``'s unit to the shipped policy ``name`` with a summary of how it was made."""
    dest = Path(__file__).resolve().parent / "agents" / "pretrained"
    if name in ("pretrained-robust", "pretrained-ride"):
        dest = dest / name.removeprefix("pretrained-")
    dest.mkdir(parents=True, exist_ok=True)
    copy_unit(model_path, dest / "model.zip")
    meta = {"command": "python train.py " + " ".join(argv if argv is not None else sys.argv[1:]),
            "model": model_path.name, "num_timesteps": int(steps), "wall_s": wall,
            "config": _config(config).to_dict(), "machine": f"{platform.platform()}, {os.cpu_count()} CPUs",
            "env_id": crashseat_env.RIDE_ENV_ID if _config(config).task == "ride-crash" else crashseat_env.ENV_ID,
            "final_evaluation_summary": summary, "selection": _selection(model_path, run)}
    if (run / "imitation.json").is_file():      # the warm start's own wall time is not in wall_s
        meta["imitation"] = json.loads((run / "imitation.json").read_text())
    atomic_write_text(dest / "training_summary.json", json.dumps(meta, indent=2) + "\n")
    print(f"exported {model_path} to {dest}")


# ----------------------------------------------------------------------------- main
def parse_args(argv=None):
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("--config", help="TOML or JSON file with any keys of DEFAULT_CONFIG")
    ap.add_argument("--resume", help="run directory to continue from its checkpoint (uses its saved config; a "
                                     "larger --total-timesteps extends it, other options must agree with it). "
                                     "Model, optimiser, normalisation statistics and the env's scenario draws "
                                     "are restored; the episodes in progress, PPO's partial rollout (SAC/TD3: "
                                     "the replay buffer) and the RNG state are not (train.py's docstring)")
    ap.add_argument("--force", action="store_true", help="start an existing run directory again (it is emptied)")
    ap.add_argument("--task", choices=TASKS, help=f"crash (CrashSeat-v1) or ride-crash (CrashSeatRide-v0); "
                                                  f"default: {DEFAULT_CONFIG['task']}")
    ap.add_argument("--algo", choices=ALGORITHMS)
    ap.add_argument("--num-envs", dest="num_envs", type=int)
    ap.add_argument("--total-timesteps", dest="total_timesteps", type=int)
    ap.add_argument("--seed", type=int)
    ap.add_argument("--sensor-noise-std", dest="sensor_noise_std", type=float)
    ap.add_argument("--eval-every", dest="eval_every", type=int)
    ap.add_argument("--select-by", dest="select_by", choices=SELECT_BY,
                    help=f"which evaluation keeps best_model.zip (default: {DEFAULT_CONFIG['select_by']})")
    ap.add_argument("--checkpoint-every", dest="checkpoint_every", type=int)
    ap.add_argument("--action-mapping", dest="action_mapping", choices=ACTION_MAPPINGS,
                    help="how the network's action in [-1, 1] becomes the force: absolute (0-15 kN, linear), "
                         "relative (crash task: a multiple of a reference force) or cubic (15 kN * ((a + 1) / 2)^3, "
                         f"fine near 0 N); default: {DEFAULT_CONFIG['action_mapping']}")
    ap.add_argument("--no-normalize-obs", dest="normalize_obs", action="store_const", const=False)
    ap.add_argument("--final-eval-grid", dest="final_eval_grid", choices=("default", "paper"))
    ap.add_argument("--final-eval-flight-systems", dest="final_eval_flight_systems", type=int,
                    help="ride-crash: 10 s flight segments in the final table (default "
                         f"{DEFAULT_CONFIG['final_eval_flight_systems']}, a reduced set)")
    ap.add_argument("--background-workers", dest="background_workers", type=int,
                    help="processes that solve the oracle bounds and the final table's baselines while the policy "
                         f"trains (0: in this process; default {DEFAULT_CONFIG['background_workers']})")
    ap.add_argument("--out")
    ap.add_argument("--name")
    ap.add_argument("--device", choices=("cpu", "cuda", "auto"))
    ap.add_argument("--no-final-eval", action="store_true", help="skip the final evaluation table")
    ap.add_argument("--export-pretrained", nargs="?", const="pretrained",
                    choices=("pretrained", "pretrained-robust", "pretrained-ride"),
                    help="copy the best model into agents/pretrained/ (or pretrained/robust/ for "
                         "pretrained-robust, pretrained/ride/ for pretrained-ride, a ride-crash run): how the "
                         "shipped policies are made")
    return ap.parse_args(argv)


def _checkpoint_timesteps(run: Path) -> int:
    """The timesteps of a run's last checkpoint (0 without checkpoint.json)."""
    try:
        return int(json.loads((run / "checkpoint.json").read_text())["num_timesteps"])
    except (OSError, ValueError, KeyError, TypeError):
        return 0


def main(argv=None, callbacks=()) -> int:
    """One run.  ``callbacks``: extra SB3 callbacks for the learning (``crashseat sweep`` reports each evaluation
    to Ray Tune through one)."""
    args = parse_args(argv)
    lock = None             # one run per folder (agents/runlock.py), held until the run ends
    try:
        if args.resume:
            run = Path(args.resume)
            config = resume_config(run, args)
            lock = RunLock(run).acquire()
        else:
            config = load_config(args)
            want = "ride-crash" if args.export_pretrained == "pretrained-ride" else "crash"
            if args.export_pretrained and config.task != want:
                raise ValueError(f"--export-pretrained {args.export_pretrained} ships a policy of task {want!r}; "
                                 f"this run's task is {config.task!r}" + (" (use --export-pretrained pretrained-ride)"
                                                                          if config.task == "ride-crash" else ""))
            if config.imitation_scenarios and config.imitation_teacher:
                _teacher(config)        # a teacher it cannot clone is refused before the run folder is made
            lock = RunLock(Path(config.out) / config.run_name)
            run = prepare_run_dir(config, args.force, lock)
    except ValueError as exc:
        if lock is not None:
            lock.release()
        print(f"train.py: error: {exc}", file=sys.stderr)
        return 2
    # the policy-independent evaluations start first, in a worker process beside the training (agents/prefetch.py)
    to_go = config.total_timesteps - _checkpoint_timesteps(run) if args.resume else config.total_timesteps
    workers = config.background_workers if to_go >= MIN_BACKGROUND_TIMESTEPS else 0
    with lock, Prefetch(workers, log=run / "background.log") as prefetch:
        submit_evaluations(prefetch, config, final=not args.no_final_eval)
        try:
            venv, model, earlier_s = setup(config, run, resume=bool(args.resume))
        except ValueError as exc:
            print(f"train.py: error: {exc}", file=sys.stderr)
            return 2
        wall = learn(model, config, run, earlier_s, callbacks, prefetch)
        if wall is None:
            return 130
        best = run / "best_model.zip"
        chosen = best if best.is_file() else run / "final_model.zip"
        summary = None
        if not args.no_final_eval and config.task == "ride-crash":
            data = final_ride_evaluation(chosen, run, config.final_eval_flight_systems)
            summary = json.loads(ride_results.to_json({"controllers": data["controllers"][:1]}))["controllers"][0]
        elif not args.no_final_eval:
            summary = final_evaluation(chosen, run, config.final_eval_grid, prefetch=prefetch)["summary"]
    if args.export_pretrained:
        export_pretrained(chosen, run, config, model.num_timesteps, wall, summary, argv, args.export_pretrained)
    return 0


if __name__ == "__main__":
    sys.exit(main())
