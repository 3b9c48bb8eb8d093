"""Train a crash-seat MREA controller with Stable-Baselines3, then compare it with the baselines.

``python train.py`` (the repository's script) and ``crashseat train`` (the installed command) both run
:func:`main` here, with the same flags.  Read it top to bottom: 1 configuration and the run folder,
2 environment, 3 model (fresh, warm-started or resumed), 4 learning (Ctrl-C saves a checkpoint),
5 evaluation and saving; ``main`` runs them in that order.

    python train.py                                  # PPO with the defaults of agents/config.py
    python train.py --algo sac --total-timesteps 200000 --num-envs 32
    python train.py --config my_run.toml             # any key of DEFAULT_CONFIG
    python train.py --resume runs/ppo-seed0          # continue an interrupted run to its budget (or a larger one)
    python train.py --task ride-crash --config agents/configs/ride-crash.toml   # the ride-and-crash task

The machinery is in ``crashseat_env.agents``: the config schema (``config.TrainConfig``), the stack between the
simulator and the network saved with every model (``pipeline``), the periodic evaluation and best-model selection
(``callbacks`` over ``selection.Selector``), the cloning warm start (``warmstart``), what ``--resume`` restores
and what it does not (``resume``), checkpoints, the run lock, the evaluations solved in a worker process while
the policy trains (``prefetch``) and the final table and export (``final``).
"""
from __future__ import annotations

import json
import os
import shutil
import sys
import time
import tomllib
from pathlib import Path

import stable_baselines3 as sb3
import torch
from stable_baselines3.common.utils import set_random_seed

import crashseat_env
from crashseat_env.common.io import atomic_write_text

from . import final, resume
from .arguments import parse_args
from .callbacks import make_callbacks
from .checkpoints import checkpoint_timesteps, save_checkpoint
from .config import DEFAULT_CONFIG, TrainConfig, flatten_sections
from .hyperparams import algo_arguments
from .pipeline import ObsStats
from .prefetch import MIN_BACKGROUND_TIMESTEPS, Prefetch
from .runlock import RunLock, prepare_run_dir
from .warmstart import teacher, warm_start

#: One thread per BLAS/OpenMP pool unless the user says otherwise (small networks, a NumPy simulator: threads cost).
THREAD_VARS = ("OMP_NUM_THREADS", "OPENBLAS_NUM_THREADS", "MKL_NUM_THREADS")


# ----------------------------------------------------------------------------- 1. configuration
def _config(c) -> TrainConfig:
    """``c`` as a TrainConfig (the helpers below also take the plain table of config.json)."""
    return c if isinstance(c, TrainConfig) else TrainConfig.from_dict(c)


def validate_config(c: dict) -> dict:
    """The checked, normalised table of a config (``ValueError`` naming the key and the value)."""
    return TrainConfig.from_dict(c).to_dict()


def read_config_file(path) -> dict:
    """The flat table of keys of a TOML (``.toml``) or JSON file (its sections opened: ``config.SECTIONS``)."""
    path = Path(path)
    if not path.is_file():
        raise ValueError(f"config file {str(path)!r} does not exist")
    try:
        data = tomllib.loads(path.read_text()) if path.suffix == ".toml" else json.loads(path.read_text())
    except (tomllib.TOMLDecodeError, json.JSONDecodeError, UnicodeDecodeError) as exc:
        raise ValueError(f"config file {str(path)!r} is not valid {'TOML' if path.suffix == '.toml' else 'JSON'}: "
                         f"{exc}") from None
    return flatten_sections(data, f"config file {str(path)!r}")


def cli_overrides(args) -> dict:
    """The config keys given on the command line."""
    return {key: getattr(args, key) for key in DEFAULT_CONFIG if getattr(args, key, None) is not None}


def load_config(args) -> TrainConfig:
    """Defaults, then a TOML/JSON file, then command-line options; unknown keys and wrong values are errors."""
    data, cli = {}, cli_overrides(args)
    if args.config:
        data = read_config_file(args.config)
        task = {"task": cli["task"]} if "task" in cli else {}     # --task decides which keys the file may set
        TrainConfig.from_dict({**data, **task}, where=str(args.config))      # the file's own keys, named in errors
    return TrainConfig.from_dict({**data, **cli})


def open_run(args) -> tuple[TrainConfig, Path, RunLock]:
    """The run's config, its folder and the folder's lock (agents/runlock.py), held until the run ends: the
    saved run of ``--resume``, or a new folder ``out/name`` (``--force`` empties an earlier run's)."""
    if args.resume:
        run = Path(args.resume)
        config = resume.resume_config(run, cli_overrides(args), args.force, args.config)
        return config, run, RunLock(run).acquire()
    config = load_config(args)
    want = "ride-crash" if (args.export_pretrained or "").startswith("pretrained-ride") else "crash"
    if args.export_pretrained and config.env.task != want:
        raise ValueError(f"--export-pretrained {args.export_pretrained} ships a policy of task {want!r}; "
                         f"this run's task is {config.env.task!r}" + (" (use --export-pretrained pretrained-ride)"
                                                                  if not config.task_spec.starts_at_impact else ""))
    if config.imitation.imitation_scenarios and config.imitation.imitation_teacher:
        teacher(config)         # a teacher it cannot clone is refused before the run folder is made
    lock = RunLock(Path(config.run.out) / config.run_name)
    try:
        return config, prepare_run_dir(config, args.force, lock), lock
    except ValueError:
        lock.release()
        raise


# ----------------------------------------------------------------------------- 2. environment
def make_env(c, stats: ObsStats | None = None, draws: dict | None = None):
    """The training env: one batched simulator of ``num_envs`` systems through the run's control pipeline,
    seeded with the run's seed; ``stats`` resume the observation normalisation of a checkpoint and ``draws``
    (its draw state) its scenario draws: the first reset then starts every system's next episode instead of
    episode 0 (``ValueError`` for a draw state of another number of systems), unless a model built or loaded on
    the env seeds it again, as SB3 does (agents/resume.py drops that seed)."""
    c = _config(c)
    venv = crashseat_env.make_sb3_vec_env(c.env.num_envs, step_info=False, task=c.env.task,  # PPO reads no step info
                                          **c.env_kwargs())
    if draws is None:
        venv.seed(c.run.seed)
    else:
        venv.env_method("restore_draw_state", draws)
    return c.pipeline.wrap(venv, stats)


# ----------------------------------------------------------------------------- 3. model
def make_model(c, venv, run: Path):
    c = _config(c)
    m = c.model
    kwargs = algo_arguments(m.algo, c.env.num_envs, m.algo_kwargs)
    policy_kwargs = {**kwargs.pop("policy_kwargs", {}), **m.policy_kwargs}
    policy_kwargs["net_arch"] = {"pi": list(m.net), "vf": list(m.net)} if m.algo == "ppo" else list(m.net)
    kwargs["policy_kwargs"] = policy_kwargs
    if m.lr_schedule == "linear":       # falling linearly to 0 as SB3's progress_remaining goes from 1 to 0
        start = float(kwargs["learning_rate"])
        kwargs["learning_rate"] = lambda progress_remaining: start * progress_remaining
    model = getattr(sb3, m.algo.upper())("MlpPolicy", venv, seed=c.run.seed, device=m.device, verbose=0,
                                         tensorboard_log=tensorboard_dir(run), **kwargs)
    if m.initial_action_mean is not None:
        # SB3 initialises the action layer's weights ~0.01, so its bias is the fresh policy's mean action
        with torch.no_grad():
            model.policy.action_net.bias.fill_(m.initial_action_mean)
    return model


def tensorboard_dir(run: Path):
    try:
        import tensorboard  # noqa: F401 - optional: only whether it is installed matters
    except ImportError:
        print("note: tensorboard is not installed; no TensorBoard logs", file=sys.stderr)
        return None
    return str(run / "tb")


def setup(c: TrainConfig, run: Path, resume_run: bool):
    """The env and the model: fresh (optionally warm-started, agents/warmstart.py) or from the run's checkpoint,
    whose env continues the checkpoint's scenario draws (agents/resume.py: what a resumed run still does
    differently).  Returns them and the training time of earlier segments."""
    if resume_run:      # the checkpoint's unit and its draw state are checked before anything is written
        venv, checkpoint = resume.checkpoint_env(c, run, make_env)
    torch.set_num_threads(c.model.torch_threads)
    set_random_seed(c.run.seed)
    atomic_write_text(run / "config.json", json.dumps(c.to_dict(), indent=2) + "\n")
    if resume_run:
        return venv, *resume.load_model(c, venv, checkpoint, tensorboard_dir(run))
    venv = make_env(c)
    try:
        model = make_model(c, venv, run)
    except (TypeError, ValueError, AssertionError) as exc:
        raise ValueError(f"{c.model.algo} rejected the configuration (algo_kwargs {c.model.algo_kwargs}, "
                         f"policy_kwargs {c.model.policy_kwargs}): {exc}") from None
    if c.imitation.imitation_scenarios:
        warm_start(model, venv, c, run)
    return venv, model, 0.0


# ----------------------------------------------------------------------------- 4. learning
def learn(model, c: TrainConfig, run: Path, earlier_s: float, callbacks=(), prefetch: Prefetch | None = None,
          command: str = "python train.py") -> float | None:
    """Train to the budget; the training time of all segments, or None after Ctrl-C (a checkpoint is saved).
    ``callbacks``: SB3 callbacks run after train.py's own; ``prefetch``: where the selection bound is solved;
    ``command``: the command line's name, for the note on how to resume."""
    started = time.time() - earlier_s
    remaining = max(0, c.model.total_timesteps - model.num_timesteps)
    try:
        model.learn(remaining, callback=make_callbacks(c, run, c.model.total_timesteps, started, prefetch)
                    + list(callbacks),
                    reset_num_timesteps=False, tb_log_name="run")
    except KeyboardInterrupt:
        shutil.rmtree(run / "pending", ignore_errors=True)     # evaluations not scored yet are dropped
        save_checkpoint(model, run, c, time.time() - started)
        print(f"\ninterrupted at {model.num_timesteps} steps; checkpoint saved. Continue with: "
              f"{command} --resume {run}")
        return None
    wall = time.time() - started
    save_checkpoint(model, run, c, wall)
    c.pipeline.save(model, run / "final_model.zip")
    atomic_write_text(run / "training.json", json.dumps({"num_timesteps": int(model.num_timesteps),
                                                         "wall_s": wall}, indent=2) + "\n")
    print(f"trained {model.num_timesteps} steps in {wall:.0f} s; run directory {run}")
    return wall


# ----------------------------------------------------------------------------- 5. main
def main(argv=None, callbacks=(), prog: str = "train.py") -> int:
    """One run.  ``callbacks``: extra SB3 callbacks for the learning (``crashseat sweep`` reports each evaluation
    to Ray Tune through one); ``prog``: the command's name in its help, errors and notes."""
    args = parse_args(argv, prog)
    command = "python train.py" if prog == "train.py" else prog
    try:                                                    # 1. configuration, run folder, lock
        config, run, lock = open_run(args)
    except ValueError as exc:
        print(f"{prog}: error: {exc}", file=sys.stderr)
        return 2
    # the policy-independent evaluations start first, in a worker process beside the training (agents/prefetch.py)
    to_go = config.model.total_timesteps - (checkpoint_timesteps(run) if args.resume else 0)
    workers = config.run.background_workers if to_go >= MIN_BACKGROUND_TIMESTEPS else 0
    with lock, Prefetch(workers, log=run / "background.log") as prefetch:
        final.submit_evaluations(prefetch, config, final=not args.no_final_eval)
        try:                                                # 2. environment, 3. model
            venv, model, earlier_s = setup(config, run, resume_run=bool(args.resume))
        except ValueError as exc:
            print(f"{prog}: error: {exc}", file=sys.stderr)
            return 2
        wall = learn(model, config, run, earlier_s, callbacks, prefetch, command)   # 4. learning
        if wall is None:
            return 130
        best = run / "best_model.zip"                       # 5. evaluation: the best model, else the final one
        chosen = best if best.is_file() else run / "final_model.zip"
        summary = None
        if not args.no_final_eval and not config.task_spec.starts_at_impact:
            summary = final.ride_summary(final.final_ride_evaluation(
                chosen, run, config.selection.final_eval_flight_systems, final.ride_baselines(config),
                env_kwargs=final.ride_physics(config)))
        elif not args.no_final_eval:
            summary = final.final_evaluation(chosen, run, config.selection.final_eval_grid,
                                             prefetch=prefetch)["summary"]
    if args.export_pretrained:
        final.export_pretrained(chosen, run, config, model.num_timesteps, wall, summary, argv, args.export_pretrained,
                                command)
    return 0


def run_command(argv=None, prog: str = "crashseat train") -> int:
    """``crashseat train``: :func:`main` with one thread per BLAS/OpenMP pool unless the user set the variables
    (``python train.py`` sets them before NumPy loads; here NumPy is loaded, so its BLAS is limited in place)."""
    from contextlib import nullcontext

    from threadpoolctl import threadpool_limits

    unset = [var for var in THREAD_VARS if var not in os.environ]
    for var in unset:               # torch (not imported by the command line) and the spawned workers read them
        os.environ[var] = "1"
    with threadpool_limits(limits=1, user_api="blas") if "OPENBLAS_NUM_THREADS" in unset else nullcontext():
        return main(argv, prog=prog)
