"""Resuming a train.py run (``--resume RUN``): its saved config, its checkpoint's env and model.

This module owns what a resumed run restores and how.  It continues the run from its last checkpoint unit
(checkpoint.zip, its statistics and, written last, its manifest; when a kill interrupted its save, from the
previous complete unit, which a save keeps as checkpoint.prev.zip until the new manifest is written:
agents/checkpoints.py).  A run folder is locked while a run uses it (RUN/.lock, agents/runlock.py): a second
train.py on it is refused, naming the holder's pid.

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

import json
import sys
from pathlib import Path

from .checkpoints import latest_checkpoint
from .config import DEFAULT_CONFIG, TrainConfig


def resume_config(run: Path, overrides: dict, force: bool = False, config_file=None) -> TrainConfig:
    """The saved config of the run to resume.  A larger ``--total-timesteps`` in ``overrides`` (the command
    line's config keys) is honoured; any other option that differs from the saved run (``--algo``, ``--seed``,
    ...) is an error, and so are ``force`` and a ``config_file``."""
    if not (run / "config.json").is_file() or not (run / "checkpoint.zip").is_file():
        raise ValueError(f"--resume {str(run)!r} holds no run (config.json and checkpoint.zip are needed)")
    if force or config_file:
        raise ValueError(f"--resume {str(run)!r} continues the run as it was configured; it takes no "
                         f"{'--force' if force else '--config'} (start a new run for another configuration)")
    try:
        saved = json.loads((run / "config.json").read_text())
    except ValueError as exc:
        raise ValueError(f"--resume {str(run)!r}: config.json could not be read: {exc}") from None
    if not isinstance(saved, dict):
        raise ValueError(f"--resume {str(run)!r}: config.json must hold a table of config keys, got {saved!r}")
    config = TrainConfig.from_dict({**DEFAULT_CONFIG, **saved}, where=str(run / "config.json"))
    return config.resumed(overrides, where=f"--resume {str(run)!r}")


def checkpoint_env(c: TrainConfig, run: Path, make_env):
    """The unit a resume continues (agents/checkpoints.py) and the training env ``make_env(c, stats, draws)``
    continuing its statistics and scenario draws; both checked before anything in the run folder is written.
    Returns ``(venv, (checkpoint path, manifest))``."""
    ckpt, (_, stats, manifest) = latest_checkpoint(run)      # checkpoint.zip, or the last complete unit
    draws = manifest.get("draws")
    try:
        venv = make_env(c, stats, draws)
    except ValueError as exc:
        raise ValueError(f"--resume {str(run)!r}: the scenario draws of {str(ckpt)!r} do not fit the run: "
                         f"{exc}") from None
    if draws is None:
        print(f"note: {str(ckpt)!r} records no scenario draws (saved before checkpoints kept them): the "
              f"resumed run draws its scenarios again from episode 0 of seed {c.run.seed}", file=sys.stderr)
    return venv, (ckpt, manifest)


def load_model(c: TrainConfig, venv, checkpoint: tuple, tensorboard_log: str | None):
    """The checkpoint's SB3 model on ``venv`` (from :func:`checkpoint_env`) and the training time of the run's
    earlier segments."""
    import stable_baselines3 as sb3

    ckpt, manifest = checkpoint
    model = getattr(sb3, c.model.algo.upper()).load(str(ckpt), env=venv, device=c.model.device,
                                                    tensorboard_log=tensorboard_log)
    if manifest.get("draws") is not None:
        # loading seeds the env with the run's seed (SB3's set_random_seed), which would restart the draws
        # at its first reset: drop that seed so the reset continues the restored draws
        model.get_env().seed(None)
    return model, float(manifest.get("wall_s", 0.0))
