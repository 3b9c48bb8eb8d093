"""The end of a train.py run: the final evaluation table, its report, and the export of a shipped policy.

This module owns what a run evaluates after training: the crash task's table of the learned model beside
:data:`FINAL_BASELINES` and the oracle on the final grid (the code path of ``crashseat evaluate``; evaluation.txt,
evaluation.json, plots/), the report that ends the run (:data:`FINAL_TARGETS` met or missed), the ride-crash
task's reduced table (``crashseat_env.reports.ride_results``), the policy-independent rows submitted to the run's
:class:`~crashseat_env.agents.prefetch.Prefetch` before training (:func:`submit_evaluations`) and
``--export-pretrained`` (:func:`export_pretrained`).  It sits above ``crashseat_env.reports.ride_results``.
"""
from __future__ import annotations

import json
import os
import platform
import sys
from pathlib import Path

from crashseat_env.evaluation import evaluate as ev
from crashseat_env.reports import ride_results
from crashseat_env.common.io import atomic_write_text

from . import PRETRAINED_MODELS, RIDE_PRETRAINED_MODELS, evaluation_condition, load_sb3_policy
from .callbacks import BOUND_JOB, selection_grid
from .config import TrainConfig
from .pipeline import copy_unit
from .prefetch import Prefetch, oracle_peaks, policy_results

#: The controllers of the final table beside the learned one (and the oracle, its bound).
FINAL_BASELINES = ("passive", "skyhook-paper", "skyhook-tuned", "soft-landing", "soft-landing-feedback", "vlea", "mpc")
#: The training targets the final report shows (docs/RESULTS.md judges them over both grids, default and
#: held-out; the report over the run's final grid only): mean and worst peak over the oracle bound.
FINAL_TARGETS = {"mean_oracle_ratio": 1.05, "worst_oracle_ratio": 1.15}


def final_grid(grid_name: str) -> list[dict]:
    return ev.make_grid() if grid_name == "default" else ev.make_grid(pulses=["paper"], equipment=[0.0])


def submit_evaluations(prefetch: Prefetch, c: TrainConfig, final: bool) -> None:
    """Submit a crash-task run's policy-independent evaluations: its selection bound (not for select_by iarv)
    and, with ``final``, the final table's baseline and oracle rows (agents/prefetch.py)."""
    if not c.task_spec.starts_at_impact:
        return
    if c.selection.select_by != "iarv":
        prefetch.submit(BOUND_JOB, oracle_peaks, selection_grid(c), evaluation_condition(c.to_dict()))
    if final:
        for name in (*FINAL_BASELINES, "oracle"):
            prefetch.submit(("final", name), policy_results, name, final_grid(c.selection.final_eval_grid))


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


def shipped_recipe_note() -> list[str]:
    """Which shipped recipe is better than a PPO run of train.py, and how long it takes (from the shipped
    ``pretrained``'s training_summary.json, when it was made by the torch twin)."""
    path = PRETRAINED_MODELS["pretrained"].with_name("training_summary.json")
    if not path.is_file():
        return []
    meta = json.loads(path.read_text())
    if "commands" not in meta:
        return []
    score = meta.get("score_nominal", {})
    grids = ", ".join(f"{g} {s['mean_peak_over_oracle']:.3f} / {s['worst_peak_over_oracle']:.3f}" for g, s in score.items())
    return ["", f"the shipped `pretrained` is a better recipe than PPO: backpropagation through the torch twin "
                f"(agents/twin_train.py), {len(meta['commands'])} stages, "
                f"{meta.get('wall_s', 0) / 60:.0f} min on one core; mean / worst peak over the oracle: {grids} "
                f"(the commands: {path})"]


def final_report(model_path: Path, run: Path, grid_name: str, crashes: int, summary: list[dict]) -> str:
    """The end of a run, summary first: which model 'learned' is, its row beside every yardstick, the targets
    met or missed, and where the per-scenario table, the JSON, the plots and the TensorBoard logs are."""
    sel = selection_of(model_path, run)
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
    lines += shipped_recipe_note()
    tb = run / "tb"
    lines += ["", f"per-scenario table: {run / 'evaluation.txt'}", f"results as JSON: {run / 'evaluation.json'}",
              f"plots: {run / 'plots'}/"]
    if tb.is_dir():
        lines.append(f"TensorBoard: tensorboard --logdir {tb}")
    return "\n".join(lines)


#: The ride_env keys of a run that make its flight physics (the vibration, the suspension, the device): the final
#: table flies these; the crash window and the settling are the evaluation's own (crashseat_env.reports.ride_results).
RIDE_PHYSICS_KEYS = ("vibration", "suspension_stiffness_N_per_m", "suspension_travel_m", "suspension_preload_fraction",
                     "device")
RIDE_BASELINES = ("ride-passive", "ride-crash-switched", "ride-crash-switched+pretrained")


def ride_physics(config: TrainConfig) -> dict:
    """The run's ride physics (:data:`RIDE_PHYSICS_KEYS` of its ``ride_env``), for the final table's envs."""
    return {k: v for k, v in config.env.ride_env.items() if k in RIDE_PHYSICS_KEYS}


def ride_baselines(config: TrainConfig) -> tuple:
    """The final ride table's baselines: :data:`RIDE_BASELINES` and the run's imitation teacher, if it has one."""
    teacher = config.imitation.imitation_teacher
    return RIDE_BASELINES + ((teacher,) if teacher and teacher not in RIDE_BASELINES else ())


def final_ride_evaluation(model_path: Path, run: Path, flight_systems: int, baselines=RIDE_BASELINES,
                          crash_only=("soft-landing-feedback", "pretrained"), env_kwargs: dict | None = None) -> dict:
    """ride-crash: the trained controller beside the ride baselines (crashseat_env.reports.ride_results), on the 24
    crashes of the default grid (each at a random moment of a 3 s segment) and a REDUCED flight set of
    ``flight_systems``
    10 s segments (docs/RESULTS.md: 1053), so that it takes a minute, not half an hour, flown with ``env_kwargs``
    (the run's vibration and device, :func:`ride_physics`; None: the task's defaults).  Written to
    evaluation_ride.json."""
    learned = load_sb3_policy(model_path)
    learned.name = "learned"
    where = f", {env_kwargs}" if env_kwargs else ""
    print(f"ride-and-crash evaluation: {flight_systems} flight segments of {ride_results.FLIGHT_SEGMENT_S:g} s (a "
          f"REDUCED set: docs/RESULTS.md uses {ride_results.FLIGHT_SYSTEMS}), 24 crashes at random moments of 3 s "
          f"segments{where}")
    rows = [ride_results.measure_controller(spec, flight_systems=flight_systems, env_kwargs=env_kwargs)
            for spec in (learned, *baselines)]
    data = {"controllers": rows, "crash_only": ride_results.crash_only_reference(crash_only),
            "flight_systems": flight_systems, "flight_segment_s": ride_results.FLIGHT_SEGMENT_S,
            "response_force_N": ride_results.RESPONSE_FORCE_N, "reduced_flight_set": True,
            "env_kwargs": dict(env_kwargs or {})}
    print(ride_results.format_table(data))
    print(f"(ride figures over {rows[0]['flight_s']:.0f} s of settled flight: the reduced set, not the RESULTS.md one)")
    atomic_write_text(run / "evaluation_ride.json", ride_results.to_json(data) + "\n")
    return data


def ride_summary(data: dict) -> dict:
    """The learned controller's row of :func:`final_ride_evaluation`'s data, as its JSON writes it."""
    return json.loads(ride_results.to_json({"controllers": data["controllers"][:1]}))["controllers"][0]


def selection_of(model_path: Path, run: Path) -> dict | None:
    """How the run's best model was kept (best_model.json), if ``model_path`` is it."""
    kept = run / "best_model.json"
    return json.loads(kept.read_text()) if model_path.name == "best_model.zip" and kept.is_file() else None


def export_pretrained(model_path: Path, run: Path, config: TrainConfig, steps: int, wall: float, summary, argv,
                      name: str = "pretrained", command: str = "python train.py") -> None:
    """Copy ``model_path``'s unit to the shipped policy ``name`` (the folder of its current version under
    agents/pretrained/, :data:`crashseat_env.agents.PRETRAINED_MODELS`) with a summary of how it was made
    (``command`` and ``argv``: the command line that made it)."""
    dest = {**PRETRAINED_MODELS, **RIDE_PRETRAINED_MODELS}[name].parent.resolve()    # the name's current version
    dest.mkdir(parents=True, exist_ok=True)
    copy_unit(model_path, dest / "model.zip")
    meta = {"command": f"{command} " + " ".join(argv if argv is not None else sys.argv[1:]),
            "model": model_path.name, "num_timesteps": int(steps), "wall_s": wall,
            "config": config.to_dict(), "machine": f"{platform.platform()}, {os.cpu_count()} CPUs",
            "env_id": config.task_spec.env_id,
            "final_evaluation_summary": summary, "selection": selection_of(model_path, run)}
    if (run / "imitation.json").is_file():      # the warm start's own wall time is not in wall_s
        meta["imitation"] = json.loads((run / "imitation.json").read_text())
    atomic_write_text(dest / "training_summary.json", json.dumps(meta, indent=2) + "\n")
    print(f"exported {model_path} to {dest}")
