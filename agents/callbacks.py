"""train.py's SB3 callbacks: the periodic evaluation and checkpoint, the progress bar and the TensorBoard metrics.

This module owns :class:`GridEvalAndCheckpoint`, a thin adapter of :class:`crashseat_env.agents.selection.Selector`
to SB3 (it plays the model, saves the units the Selector's verdicts name and writes the lines), the evaluation
each ``select_by`` plays (:func:`selection_grid`, :func:`ride_validation`), the best score a resumed run starts
from (:func:`best_score`) and :func:`make_callbacks`, the list train.py's learning runs.
"""
from __future__ import annotations

import json
import shutil
import sys
import time
from pathlib import Path

import numpy as np
from gymnasium.vector import AutoresetMode
from stable_baselines3.common.callbacks import BaseCallback

from crashseat_env.evaluation import evaluate as ev
from crashseat_env.common.io import atomic_write_text
from crashseat_env.common.progress import progress_bar, write
from crashseat_env.envs.ride_env import CrashSeatRideVectorEnv
from crashseat_env.evaluation.runner import play

from . import evaluation_condition
from .checkpoints import save_checkpoint
from .config import TrainConfig
from .pipeline import copy_unit, read_unit
from .prefetch import Prefetch, oracle_peaks
from .selection import VALIDATION_SEED, Selector, Verdict, validation_grid

#: The Prefetch key of the selection bound (the final table's rows are ("final", controller name)).
BOUND_JOB = "selection bound"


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


def ride_validation(policy, c: TrainConfig, seed: int = VALIDATION_SEED) -> dict:
    """ride-crash model selection: ``policy`` played deterministically on ``validation_scenarios`` segments of
    the training env (its ranges, crash probability, noise; one segment per system, drawn from a fixed seed that
    does not follow the run's, so every evaluation and every run sees the same segments).  The score (lower is
    better) is minus the mean episode return, the training objective itself: crash terms plus the ride term.
    Played by :func:`crashseat_env.evaluation.runner.play`: the policy's calls are checked and it sees the clock, not
    the scenario's parameters (a learned policy declares no ``uses_scenario``)."""
    n = c.selection.validation_scenarios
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


def selection_grid(c: TrainConfig) -> list[dict] | None:
    """The crash scenarios that keep a run's best model (None for the ride-crash task, which has none)."""
    if not c.task_spec.starts_at_impact:
        return None
    return validation_grid(c.to_dict()) if c.selection.select_by == "validation" else ev.make_grid()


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


class GridEvalAndCheckpoint(BaseCallback):
    """Every ``eval_every`` steps: evaluate, keep the best model by ``select_by``; checkpoint too.

    ``iarv`` and ``oracle`` evaluate on the default grid, ``validation`` on scenarios drawn from the
    run's training ranges (agents/selection.py has the scores and the :class:`Selector`).  The bound of
    ``oracle`` and ``validation`` is the oracle's peak, solved once per run (cached on disk), in ``prefetch``'s
    worker process when it has one: the evaluations made before it arrives are saved as units in ``pending/``
    and held by the Selector, which scores them, in order, when it does (at the latest when training ends).
    With ``eval_condition`` "training" a run trained with sensor noise or MR lag is evaluated with its
    noise and the middle of its lag range (a robust run is kept for how it does under what it trained
    for); "nominal" evaluates without either.
    The best score is saved in the best model's manifest (and best_model.json), so a resumed run keeps it.
    ride-crash: ``validation`` is :func:`ride_validation` (no grid, no oracle).
    """

    def __init__(self, c: TrainConfig, run: Path, started: float, prefetch: Prefetch | None = None):
        super().__init__()
        self.c, self.run, self.started = c, run, started
        self.ride = not c.task_spec.starts_at_impact
        self.grid = selection_grid(c)
        self.selector = Selector(c.selection.select_by, best_score(run), needs_bound=self.grid is not None and
                                 c.selection.select_by != "iarv")
        self.env_kwargs = evaluation_condition(c.to_dict())
        self.prefetch = Prefetch(0) if prefetch is None else prefetch

    def _on_training_start(self):
        t, c = self.model.num_timesteps, self.c
        self.next_eval = (t // c.selection.eval_every + 1) * c.selection.eval_every
        self.next_ckpt = (t // c.run.checkpoint_every + 1) * c.run.checkpoint_every
        if self.selector.waiting:
            if not self.prefetch.submitted(BOUND_JOB):
                self.prefetch.submit(BOUND_JOB, oracle_peaks, self.grid, self.env_kwargs)
            # its own line before training's progress bar (a fresh cache takes a minute or two to solve)
            where = " in a background process, while training" if self.prefetch.background else ""
            write(f"oracle bound of the {c.selection.select_by} scenarios ({len(self.grid)}): reading the cache or "
                  f"solving{where}")
            if not self.prefetch.background:
                self.selector.bound_arrived(self.prefetch.result(BOUND_JOB))      # nothing is held yet
        if t == 0 and c.imitation.imitation_scenarios:
            self._evaluate(t)       # the warm-started clone itself is a candidate for the best model

    def _on_step(self):
        t, c = self.model.num_timesteps, self.c
        if t >= self.next_ckpt:
            save_checkpoint(self.model, self.run, c, time.time() - self.started)
            self.next_ckpt += c.run.checkpoint_every
        if self.selector.held and self.prefetch.ready(BOUND_JOB):
            self._bound_arrived()
        if t >= self.next_eval:
            self._evaluate(t)
            self.next_eval += c.selection.eval_every
        return True

    def _on_training_end(self):
        if self.selector.held:
            write(f"waiting for the oracle bound to score {len(self.selector.held)} evaluation(s)")
            self._bound_arrived()

    def _evaluate(self, t: int) -> None:
        policy = self.c.pipeline.policy(self.model, name="learned")
        if self.ride:
            self._keep(self.selector.scored(t, ride_validation(policy, self.c)))
            return
        recs = ev.run_policy(policy, self.grid, env_kwargs=self.env_kwargs)["records"]
        if self.selector.waiting:
            if not self.prefetch.ready(BOUND_JOB):
                # scored once the background solve ends; the model as it is now is kept until then
                unit = self.run / "pending" / f"step{int(t)}.zip"
                unit.parent.mkdir(exist_ok=True)
                self.c.pipeline.save(self.model, unit)
                self.selector.hold(t, recs, unit)
                return
            self._bound_arrived()
        self._keep(self.selector.records(t, recs))

    def _bound_arrived(self) -> None:
        """Score the evaluations made before the oracle bound was solved, in their order, with the bound."""
        for verdict in self.selector.bound_arrived(self.prefetch.result(BOUND_JOB)):
            self._keep(verdict)
        shutil.rmtree(self.run / "pending", ignore_errors=True)

    def _keep(self, verdict: Verdict) -> None:
        """Log an evaluation's verdict and keep the model if it is the best so far: the live model, or the unit
        saved at its step (an evaluation scored after the fact)."""
        result = verdict.result
        for key, value in result.items():
            if key != "score":
                self.logger.record(f"eval/{key}", value)
        headline = ", ".join(f"{k} {v:.3f}" if isinstance(v, float) else f"{k} {v}" for k, v in result.items())
        write(f"eval at {verdict.num_timesteps:,} steps: {headline}" + ("  (best so far)" if verdict.best else "")
              + ("  (scored when the oracle bound arrived)" if verdict.late else ""))
        if verdict.best:
            selection = verdict.selection
            if verdict.token is None:
                self.c.pipeline.save(self.model, self.run / "best_model.zip", {"selection": selection})
            else:
                copy_unit(verdict.token, self.run / "best_model.zip", {"selection": selection})
            atomic_write_text(self.run / "best_model.json", json.dumps(selection) + "\n")


def make_callbacks(c: TrainConfig, run: Path, total: int, started: float | None = None,
                   prefetch: Prefetch | None = None) -> list:
    """train.py's callbacks, the evaluation first: its oracle solves (a fresh cache) run before the progress bar
    starts timing."""
    callbacks = [GridEvalAndCheckpoint(c, run, time.time() if started is None else started, prefetch),
                 Progress(total), InjuryLog()]
    if c.model.log_std_schedule is not None:
        callbacks.append(LogStdSchedule(c.model.log_std_schedule, total))
    return callbacks
