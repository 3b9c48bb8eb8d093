"""The command line of a training run (``python train.py``, ``crashseat train``): its flags and their help.

This module owns :func:`parse_args`.  It reads the config schema's defaults and choices
(:mod:`crashseat_env.agents.config`) and nothing of SB3 or torch, so ``--help`` and a mistyped flag answer at
once; :func:`crashseat_env.agents.train.main` parses the same flags and runs.
"""
from __future__ import annotations

import argparse

from .config import DEFAULT_CONFIG, TASKS
from .hyperparams import ALGORITHMS
from .selection import SELECT_BY
from .pipeline import ACTION_MAPPINGS

#: The description of the command's help: the first line of crashseat_env.agents.train's docstring.
DESCRIPTION = "Train a crash-seat MREA controller with Stable-Baselines3, then compare it with the baselines."


def parse_args(argv=None, prog: str | None = None):
    ap = argparse.ArgumentParser(prog=prog, description=DESCRIPTION)
    ap.add_argument("--config", help="TOML or JSON file with any keys of DEFAULT_CONFIG")
    ap.add_argument("--resume", help="run directory to continue from its checkpoint (uses its saved config; a "
                                     "larger --total-timesteps extends it, other options must agree with it). "
                                     "Model, optimiser, normalisation statistics and the env's scenario draws "
                                     "are restored; the episodes in progress, PPO's partial rollout (SAC/TD3: "
                                     "the replay buffer) and the RNG state are not (agents/resume.py)")
    ap.add_argument("--force", action="store_true", help="start an existing run directory again (it is emptied)")
    ap.add_argument("--task", choices=TASKS, help=f"crash (CrashSeat-v1) or ride-crash (CrashSeatRide-v1); "
                                                  f"default: {DEFAULT_CONFIG['task']}")
    ap.add_argument("--algo", choices=ALGORITHMS)
    for flag, kind in (("num-envs", int), ("total-timesteps", int), ("seed", int), ("sensor-noise-std", float),
                       ("eval-every", int)):
        ap.add_argument(f"--{flag}", dest=flag.replace("-", "_"), type=kind)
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
                    choices=("pretrained", "pretrained-robust", "pretrained-ride", "pretrained-v2", "pretrained-v1",
                             "pretrained-robust-v1", "pretrained-ride-v3", "pretrained-ride-v2", "pretrained-ride-v1"),
                    help="copy the best model into the folder of that shipped policy under agents/pretrained/ (a "
                         "plain name: its current version; pretrained-ride and its versions take a "
                         "ride-crash run): how the shipped policies are made")
    return ap.parse_args(argv)
