"""A run's checkpoint: saved so that a kill at any moment of the save leaves a complete unit to resume from.

This module owns the save sequence of ``RUN/checkpoint.zip`` and the choice of the unit ``train.py --resume``
continues from.  A checkpoint is a unit (agents/pipeline.py: the model, its statistics and, written last, its
manifest); a save

1. copies the current ``checkpoint.*`` unit, when it is complete, to ``checkpoint.prev.*`` (its manifest last);
2. writes the new unit over ``checkpoint.*`` (its manifest last);
3. with ``keep_checkpoints``, writes it again as ``checkpoints/step<N>.*``.

Every write is atomic (crashseat_env/common/io.py), and at every moment one unit is complete: during 1,
``checkpoint.*`` is untouched; during 2, ``checkpoint.prev.*`` holds the previous checkpoint.  A unit is
complete when its manifest hashes its model and every file matches it (:func:`complete_unit`).
:func:`latest_checkpoint` is the unit a resume continues from: ``checkpoint.zip`` when complete, else the
complete unit with the most timesteps among ``checkpoint.prev.zip`` and ``checkpoints/step<N>.zip``, said in
a one-line note.  A run saved before ``checkpoint.prev`` existed resumes from its ``checkpoint.zip`` as before;
a ``checkpoint.zip`` without a manifest (a first save killed before its manifest, or a train.py older than
manifests) is not complete, and with no other unit the resume is refused, saying so.  :func:`save_checkpoint`
is train.py's save of a checkpoint (its manifest with the env's scenario draws, :func:`draw_state`).
"""
from __future__ import annotations

import json
import sys
from pathlib import Path

from crashseat_env.common.io import atomic_write_text

from .pipeline import ControlPipeline, ObsStats, copy_unit, read_unit, settings_path

CHECKPOINT = "checkpoint.zip"
PREVIOUS = "checkpoint.prev.zip"


def complete_unit(path: Path) -> tuple[ControlPipeline, ObsStats | None, dict]:
    """The unit at ``path`` if it is complete: a manifest that hashes the model, and every file matching it
    (``ValueError`` saying what is wrong otherwise)."""
    path = Path(path)
    if not path.is_file():
        raise ValueError(f"{str(path)!r} does not exist")
    if not settings_path(path).is_file():
        raise ValueError(f"{str(path)!r} has no manifest {str(settings_path(path))!r} (a save interrupted before "
                         "its manifest was written)")
    unit = read_unit(path)
    if path.name not in (unit[2].get("sha256") or {}):
        raise ValueError(f"the manifest {str(settings_path(path))!r} does not hash {path.name!r}")
    return unit


def save_checkpoint_unit(pipeline: ControlPipeline, model, run: Path, extra: dict, keep: bool = False) -> None:
    """Save ``model`` as the run's checkpoint (the module docstring's sequence); ``extra``: its manifest's
    progress fields; ``keep``: also as ``checkpoints/step<N>.zip``."""
    run = Path(run)
    try:
        complete_unit(run / CHECKPOINT)
    except ValueError:
        pass                # nothing complete to keep: checkpoint.prev (if any) stays the fallback
    else:
        copy_unit(run / CHECKPOINT, run / PREVIOUS)
    pipeline.save(model, run / CHECKPOINT, extra)
    if keep:
        (run / "checkpoints").mkdir(exist_ok=True)
        pipeline.save(model, run / "checkpoints" / f"step{int(model.num_timesteps)}.zip", extra)


def latest_checkpoint(run: Path) -> tuple[Path, tuple[ControlPipeline, ObsStats | None, dict]]:
    """The unit a resume continues from and its (pipeline, statistics, manifest): ``checkpoint.zip`` when it is
    complete, else the complete unit with the most timesteps among ``checkpoint.prev.zip`` and
    ``checkpoints/step<N>.zip`` (with a one-line note on stderr); ``ValueError`` when none is complete."""
    run = Path(run)
    try:
        return run / CHECKPOINT, complete_unit(run / CHECKPOINT)
    except ValueError as exc:
        reason = str(exc)
    found = []
    for path in [run / PREVIOUS, *sorted((run / "checkpoints").glob("step*.zip"))]:
        try:
            unit = complete_unit(path)
        except ValueError:
            continue
        found.append((int(unit[2].get("num_timesteps", 0)), path, unit))
    if not found:
        raise ValueError(f"--resume {str(run)!r} has no complete checkpoint to continue from: {reason}")
    steps, path, unit = max(found, key=lambda item: item[0])
    print(f"note: {str(run / CHECKPOINT)!r} is incomplete (a save interrupted by a kill?); resuming from the "
          f"previous complete checkpoint {str(path)!r} at {steps} steps", file=sys.stderr)
    return path, unit


def draw_state(venv) -> dict | None:
    """Where the training env's scenario draws stand: every system's seed and current episode
    (``CrashSeatVectorEnv.draw_state``, reached through the pipeline's wrappers), or None for an env that has
    not been reset yet or is not a crash-seat env."""
    try:
        state = venv.env_method("draw_state")[0]
    except AttributeError:
        return None
    return state if state["seeds"] else None


def save_checkpoint(model, run: Path, config, wall_s: float = 0.0) -> None:
    """checkpoint.zip, the previous one kept as checkpoint.prev.zip until the new manifest is written (and
    checkpoints/step<N>.zip with keep_checkpoints: the module docstring); ``wall_s``: training time so far,
    over every segment of a resumed run.  The unit's manifest (written last) also holds the training env's
    scenario draws, ``draws`` (:func:`draw_state`), which ``--resume`` continues; checkpoint.json repeats the
    progress without them.  ``config``: the run's TrainConfig."""
    progress = {"num_timesteps": int(model.num_timesteps), "wall_s": float(wall_s)}
    draws = draw_state(model.get_env())
    extra = {**progress, "draws": draws} if draws is not None else progress
    save_checkpoint_unit(config.pipeline, model, run, extra, keep=config.run.keep_checkpoints)
    atomic_write_text(Path(run) / "checkpoint.json", json.dumps(progress) + "\n")


def checkpoint_timesteps(run: Path) -> int:
    """The timesteps of a run's last checkpoint (0 without checkpoint.json)."""
    try:
        return int(json.loads((Path(run) / "checkpoint.json").read_text())["num_timesteps"])
    except (OSError, ValueError, KeyError, TypeError):
        return 0
