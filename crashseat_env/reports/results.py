"""Training results against their targets: ``crashseat results`` writes docs/RESULTS.md.

This module owns the verdict on each target of the training issues for a learned controller (default: the
shipped ``pretrained`` policy) and the document that states them.  The measurement is the project's score
(:func:`crashseat_env.reports.score.measure` on the suites of :mod:`crashseat_env.evaluation.suites`: the default grid
and the held-out continuous occupants with pulses inside the training ranges), beside ``passive``, ``skyhook-paper``,
the causal sensor-feedback laws, the MPC where present, the causal reference ``mpc-ce`` (identify-and-plan: its
own section, with its cost per plan) and the ``oracle`` bound.  Every number in the document is computed from it.
"""
from __future__ import annotations

import datetime
import json
import platform

import numpy as np

from crashseat_env.physics.params import STROKE_LIMIT_M
from crashseat_env.physics.pulses import HELD_OUT_TRIANGLES

from .score import best_sensor_feedback, measure
from crashseat_env.evaluation.suites import (CONDITIONS, HELD_OUT_OCCUPANTS, ROBUST_MR_LAG_S, ROBUST_NOISE_STD,
                                                 suite)

HELD_OUT_PULSES = HELD_OUT_TRIANGLES
#: The robustness condition as environment arguments (crashseat_env.evaluation.suites, condition ``robust``).
ROBUST_CONDITION = CONDITIONS["robust"]
ROBUST_POLICY = "pretrained-robust"
#: The causal reference measured beside the oracle in both conditions (baselines/mpc_ce.py).
CAUSAL_REFERENCE = "mpc-ce"
#: Its targets: nominal mean peak / oracle and end-stop hits over the oracle's; robust mean and worst.
REFERENCE_NOMINAL_MEAN, REFERENCE_ROBUST_MEAN, REFERENCE_ROBUST_WORST = 1.02, 1.03, 1.12
REFERENCE_NOTE = ("The oracle knows the future: the whole pulse, the occupant and the equipment. `mpc-ce` knows "
                  "only the past: it identifies the crash from the seat's own sensors as it unfolds and plans the "
                  "rest with the oracle's optimiser (docs/MODEL.md, the causal reference). The gap between them is "
                  "what that information costs; it is a yardstick, not a real-time controller.")
PICK_NOTE = ("Which study run each shipped policy is, and why: agents/pretrained/README.md; how the other seeds of "
             "its recipe measure: docs/TRAINING_STUDY.md (the table across seeds).")


def scored_grids() -> dict:
    """The two scored suites by name (crashseat_env.evaluation.suites): ``default`` and ``held-out``."""
    return {name: suite(name) for name in ("default", "held-out")}


def _records(data: dict, name: str) -> list[dict]:
    """The records of policy ``name`` on both grids (default, then held-out)."""
    return [r for g in ("default", "held-out") for r in data[g]["records"] if r["policy"] == name]


def _ratio_rows(ratios: np.ndarray, mean_max: float, worst_max: float, mean_label: str = "mean peak / oracle",
                prefix: str = "") -> list[tuple[str, str, bool]]:
    """The two target rows: the mean and the worst of ``ratios`` (peak / oracle) within their limits."""
    return [(f"{prefix}{mean_label} <= {mean_max:.2f}", f"{ratios.mean():.3f}", bool(ratios.mean() <= mean_max)),
            (f"{prefix}worst peak / oracle <= {worst_max:.2f}", f"{ratios.max():.3f}", bool(ratios.max() <= worst_max))]


def _targets(data: dict, name: str) -> list[tuple[str, str, bool]]:
    rows = []
    default = [r for r in data["default"]["records"] if r["policy"] == name]
    paper = [r for r in default if r["pulse"] == "paper" and r["equipment_kg"] == 0]
    for r in paper:
        if r["oracle_under_iarv"]:
            ok = r["lumbar_iarv_ratio"] < 1 and not r["end_stop_hit"]
            rows.append((f"paper pulse, {r['occupant']}: below IARV, no end-stop hit",
                         f"{r['lumbar_iarv_ratio']:.3f} of IARV, {'HIT' if r['end_stop_hit'] else 'no hit'}", ok))
        else:
            rows.append((f"paper pulse, {r['occupant']}: the oracle cannot get under IARV, so the oracle ratio "
                         "targets apply", f"{r['oracle_ratio']:.3f} of the bound", r["oracle_ratio"] <= 1.15))
    both = _records(data, name)
    ratios = np.array([r["oracle_ratio"] for r in both])
    rows += _ratio_rows(ratios, 1.05, 1.15, "mean peak / oracle over default grid and held-out set")
    tuned = _records(data, "skyhook-tuned")
    m_l = float(np.mean([r["lumbar_iarv_ratio"] for r in both]))
    m_t = float(np.mean([r["lumbar_iarv_ratio"] for r in tuned]))
    rows.append(("mean peak / IARV at least 10 % better than skyhook-tuned",
                 f"{m_l:.3f} vs {m_t:.3f} ({100 * (1 - m_l / m_t):+.1f} %)", bool(m_l <= 0.9 * m_t)))
    return rows


def yardstick_targets(data: dict, name: str, ratio_limits: tuple | None = (1.03, 1.10)) -> list[tuple[str, str, bool]]:
    """The targets against the yardsticks: mean and worst peak / oracle within ``ratio_limits`` (None
    leaves them out, where :func:`_targets` already states them), at least 5 % below the best sensor-feedback
    law, no more than 1 % above the MPC's (where it was measured), and end-stop hits at most one more than the
    oracle's."""
    ratios = np.array([r["oracle_ratio"] for r in _records(data, name)])
    rows = [] if ratio_limits is None else _ratio_rows(ratios, *ratio_limits)
    best, best_mean = best_sensor_feedback(data)
    rows.append((f"mean peak / oracle at least 5 % lower than the best sensor-feedback law ({best})",
                 f"{ratios.mean():.3f} vs {best_mean:.3f} ({100 * (1 - ratios.mean() / best_mean):+.1f} %)",
                 bool(ratios.mean() <= 0.95 * best_mean)))
    mpc = [r["oracle_ratio"] for r in _records(data, "mpc")]
    if mpc and name != "mpc":
        mpc_mean = float(np.mean(mpc))
        rows.append(("mean peak / oracle no more than 1 % above the MPC's (`mpc`)",
                     f"{ratios.mean():.3f} vs {mpc_mean:.3f} ({100 * (ratios.mean() / mpc_mean - 1):+.1f} %)",
                     bool(ratios.mean() <= 1.01 * mpc_mean)))
    for g in ("default", "held-out"):
        hits = sum(r["end_stop_hit"] for r in data[g]["records"] if r["policy"] == name)
        oracle_hits = sum(r["end_stop_hit"] for r in data[g]["records"] if r["policy"] == "oracle")
        rows.append((f"end-stop hits on the {g} grid at most one more than the oracle's", f"{hits} vs {oracle_hits}",
                     bool(hits <= oracle_hits + 1)))
    return rows


def write(docs_dir=None, policy_spec: str = "pretrained") -> dict:
    """Measure ``policy_spec`` and write RESULTS.md into the docs folder (``docs_dir``, else the checkout's:
    :func:`crashseat_env.common.io.docs_folder`); the returned data carries the Markdown (``"markdown"``) and the path
    written (``"document"``, None when nothing was)."""
    from crashseat_env.agents import PRETRAINED_MODELS
    from crashseat_env.evaluation.evaluate import format_table
    from crashseat_env.common.io import atomic_write_text, docs_folder

    docs = docs_folder(docs_dir)
    data = measure(policy_spec)
    meta = {}
    meta_path = PRETRAINED_MODELS["pretrained"].with_name("training_summary.json")
    if policy_spec == "pretrained" and meta_path.is_file():
        meta = json.loads(meta_path.read_text())
    L = ["# Training results", "",
         f"Generated by `crashseat results` on {datetime.datetime.now(datetime.timezone.utc).isoformat(timespec='seconds')} "
         f"(Python {platform.python_version()}) for the policy `{policy_spec}`. Rerun after retraining.", ""]
    if meta:
        L += [training_note(meta, "It was"), ""]
    L += ["## Targets", "", "| target | measured | met |", "|---|---|---|"]
    for t, m, ok in _targets(data, policy_spec):
        L.append(f"| {t} | {m} | {'yes' if ok else '**no**'} |")
    L += ["", "## Against the sensor-feedback yardsticks", "",
          "The causal laws of the field (`skyhook-tuned`, `soft-landing`, `soft-landing-feedback`, `vlea`; "
          "docs/MODEL.md section 12), each tuned by its command on crashes drawn from the training ranges, read only "
          "the seat's sensors, and so does the model-predictive controller `mpc` (an observer on the project's model, "
          "a forecast of the rest of the pulse and a receding-horizon search at every decision; tuned by "
          "`python -m crashseat_env.baselines.tune_mpc`). The oracle knows what none of them can: the whole future "
          "pulse and the occupant.", "",
          "| target | measured | met |", "|---|---|---|"]
    for t, m, ok in yardstick_targets(data, policy_spec):
        L.append(f"| {t} | {m} | {'yes' if ok else '**no**'} |")
    L += [""] + cost_section(policy_spec)
    L += reference_section(robust=False, learned=(data, policy_spec))
    L += ["", "Held-out set: occupants " + ", ".join(f"{m:g} kg" for m in HELD_OUT_OCCUPANTS)
          + "; pulses " + ", ".join(f"{g:g} g / {v:g} ft/s triangle" for _, g, v in HELD_OUT_PULSES)
          + "; equipment 0 and 10 kg; all inside the training ranges.", "",
          (_selection_note(meta.get("config", {})).strip() + " " if meta.get("config") else "") + PICK_NOTE
          + " Where the training defaults come from: docs/TRAINING_STUDY.md (`python -m benchmarks.train_study`).",
          ""]
    L += robustness_section(policy_spec)
    from . import ride_results

    data["ride"] = ride_results.measure()
    L += ride_results.section(data["ride"])
    data["ride_helicopter"] = ride_results.measure(ride_results.HELICOPTER_CONTROLLERS, sweep=False,
                                                   env_kwargs=ride_results.HELICOPTER_ENV, suspension_bound=True)
    L += ride_results.section(data["ride_helicopter"], title="Ride and crash on the helicopter spectrum")
    data["ride_yield"] = ride_results.measure(ride_results.YIELD_CONTROLLERS, sweep=False,
                                              env_kwargs=ride_results.YIELD_ENV)
    L += ride_results.section(data["ride_yield"],
                              title="Ride and crash on the helicopter spectrum with the sourced off-state yield")
    for gname in ("default", "held-out"):
        d = data[gname]
        L += [f"## {gname} grid", "", "```", format_table(d["records"], d["summary"]), "```", ""]
    text = "\n".join(L)
    if docs is not None:
        atomic_write_text(docs / "RESULTS.md", text)
    data["markdown"] = text
    data["document"] = None if docs is None else str(docs / "RESULTS.md")
    return data


def cost_section(policy_spec: str) -> list[str]:
    """Each controller's computation per decision, measured here in one run (``score.decision_cost``)."""
    from .score import decision_cost, yardsticks

    names = tuple(dict.fromkeys((policy_spec,) + yardsticks()))
    L = ["### Cost per decision", "",
         "Wall-clock time of one `act` call per system, on this machine, measured in one run (the control step is "
         "1 ms: a controller that needs more than that per decision for one system could not run in real time as "
         "written here).", "",
         "| controller | one system: mean ms (worst) | batch of 24: mean ms per system |", "|---|---|---|"]
    for name in names:
        c = decision_cost(name, batch=(1, 24), decisions=30)
        L.append(f"| `{name}` | {1e3 * c[1]['mean_s_per_decision_per_system']:.3f} "
                 f"({1e3 * c[1]['worst_s_per_decision_per_system']:.3f}) | "
                 f"{1e3 * c[24]['mean_s_per_decision_per_system']:.4f} |")
    return L + [""]


def reference_rows(measured: dict, robust: bool) -> list[tuple[str, str, bool]]:
    """The causal reference's targets on each grid of ``measured`` (``{grid: mpc_ce.measure(...)}``): nominal,
    mean peak / oracle <= 1.02 and end-stop hits at most the oracle's + 1; robust, mean <= 1.03 and worst <= 1.12."""
    rows = []
    for g, m in measured.items():
        mean, worst = m["mean_peak_over_oracle"], m["worst_peak_over_oracle"]
        hits, oracle_hits = m["end_stop_hits"], m["oracle_end_stop_hits"]
        if robust:
            rows += [(f"{g}: mean peak / oracle <= {REFERENCE_ROBUST_MEAN:.2f}", f"{mean:.3f}",
                      bool(mean <= REFERENCE_ROBUST_MEAN)),
                     (f"{g}: worst peak / oracle <= {REFERENCE_ROBUST_WORST:.2f}", f"{worst:.3f}",
                      bool(worst <= REFERENCE_ROBUST_WORST))]
        else:
            rows.append((f"{g}: mean peak / oracle <= {REFERENCE_NOMINAL_MEAN:.2f}", f"{mean:.3f} (worst {worst:.3f})",
                         bool(mean <= REFERENCE_NOMINAL_MEAN)))
        rows.append((f"{g}: end-stop hits at most the oracle's + 1", f"{hits} vs {oracle_hits}",
                     bool(hits <= oracle_hits + 1)))
    return rows


def below_bound(measured: dict) -> list[str]:
    """The crashes of ``measured`` where the causal reference stayed off the end-stop more than the bound's tolerance
    below the oracle (what ``crashseat evaluate`` refuses): the bound is loose there."""
    from crashseat_env.baselines.oracle import BOUND_TOLERANCE

    out = []
    for g, m in measured.items():
        for c in m["crashes"]:
            if not c["end_stop_hit"] and c["peak_over_oracle"] < 1.0 - BOUND_TOLERANCE:
                occ = c["occupant"] if isinstance(c["occupant"], str) else f"{c['occupant']:g} kg"
                out.append(f"{g} {occ} {c['pulse']} {c['equipment_kg']:g} kg: {c['peak_over_oracle']:.3f}")
    return out


#: The learned controller's targets against the causal reference (issue 30): mean and worst peak / oracle over
#: both grids, and how far above `mpc-ce`'s mean it may be; nominal, then with noise and lag.
LEARNED_REFERENCE_LIMITS = {False: (1.02, 1.06, 0.01), True: (1.04, 1.10, 0.02)}


def learned_reference_rows(data: dict, name: str, measured: dict, robust: bool) -> list[tuple[str, str, bool]]:
    """The learned controller ``name`` (its records in ``data``) against the limits of
    :data:`LEARNED_REFERENCE_LIMITS` and `mpc-ce`'s mean over both grids (``measured``: its measure per grid)."""
    mean_max, worst_max, above = LEARNED_REFERENCE_LIMITS[robust]
    ratios = np.array([r["oracle_ratio"] for r in _records(data, name)])
    ref = float(np.mean([c["peak_over_oracle"] for g in ("default", "held-out") for c in measured[g]["crashes"]]))
    return _ratio_rows(ratios, mean_max, worst_max, "mean peak / oracle over both grids", prefix=f"`{name}`: ") + [
            (f"`{name}`: mean peak / oracle no more than {100 * above:.0f} % above `mpc-ce`'s",
             f"{ratios.mean():.3f} vs {ref:.3f} ({100 * (ratios.mean() / ref - 1):+.1f} %)",
             bool(ratios.mean() <= (1 + above) * ref))]


def knobs_note() -> str:
    """The knobs ``mpc-ce`` was measured with (its tuned file's, the constructor's defaults for the rest)."""
    from crashseat_env.baselines.mpc_ce import TUNED_FILE, tuned

    pol = tuned()
    starts = ", ".join(pol.settings.start_names)
    return (f"Measured with the knobs of `baselines/{TUNED_FILE.name}` (`python -m crashseat_env.baselines.tune_mpc_ce`): "
            f"hedge `{pol.hedge}`, stroke margin {1e3 * pol.settings.stroke_margin_m:g} mm, first plan from "
            f"{starts}; decisions at {', '.join(f'{1e3 * t:g}' for t in (pol.identify_s,) + tuple(pol.replan_s))} ms.")


def reference_section(robust: bool, learned: tuple | None = None) -> list[str]:
    """``mpc-ce`` beside the oracle on both grids (``python -m crashseat_env.baselines.mpc_ce --measure``, which
    reports a peak below the bound instead of refusing it), with ``learned`` (``(data, policy name)``) the learned
    controller's targets against it, and, nominal, its cost per plan, measured here."""
    from crashseat_env.baselines.mpc_ce import format_timing, measure as measure_reference, timing

    measured = {g: measure_reference(g, "robust" if robust else "nominal") for g in ("default", "held-out")}
    head = "### The causal reference with noise and lag" if robust else "## The causal reference: `mpc-ce`"
    L = [head, "", REFERENCE_NOTE, "", knobs_note(), "", "| target (`mpc-ce`) | measured | met |", "|---|---|---|"]
    for t, m, ok in reference_rows(measured, robust):
        L.append(f"| {t} | {m} | {'yes' if ok else '**no**'} |")
    if learned is not None:
        for t, m, ok in learned_reference_rows(*learned, measured, robust):
            L.append(f"| {t} | {m} | {'yes' if ok else '**no**'} |")
    L.append("")
    low = below_bound(measured)
    if low:
        L += ["Below the oracle's bound by more than its tolerance, off the end-stop (`crashseat evaluate` refuses "
              "these; the bound is a local optimum that the same optimiser beats there from another start): "
              + "; ".join(low) + ".", ""]
    if not robust:
        L += ["Its cost (`python -m crashseat_env.baselines.mpc_ce --timing`, measured here): "
              + format_timing(timing()) + ".", ""]
    return L


def training_note(meta: dict, subject: str) -> str:
    """How a shipped model was made, from its training_summary.json: a train.py run (``command``) or the stages of
    backpropagation through the torch twin (``commands``, agents/twin_train.py)."""
    if "commands" in meta:
        stages = "; ".join(f"`{c}`" for c in meta["commands"])
        return (f"{subject} trained by backpropagation through time through the torch twin of the simulator "
                f"(agents/twin.py, agents/twin_train.py) on crashes drawn from the training ranges, in "
                f"{len(meta['commands'])} stages ({stages}), {meta.get('wall_s', 0):.0f} s in all on "
                f"{meta.get('machine')}; kept: {meta.get('model')}. The stages, their validation scores and the "
                "reproduction are in its training_summary.json. ")
    return (f"{subject} trained by `{meta.get('command')}`: {meta.get('num_timesteps')} steps in "
            f"{meta.get('wall_s', 0):.0f} s on {meta.get('machine')}. " + trained_on_note(meta))


def trained_on_note(meta: dict) -> str:
    """Which task version a shipped model was trained on (its training_summary.json) against the one it is
    measured on here."""
    from crashseat_env import ENV_ID

    trained = meta.get("env_id") or "CrashSeat-v0 (the summary predates env ids)"
    if trained == ENV_ID:
        return f"Trained and measured on {ENV_ID}."
    return (f"Trained on {trained}, measured here on {ENV_ID}: the physics changed in between (the MR device "
            "limit and the rest of the v1 corrections, see the env's version history); the model was not retrained for it. ")


def _selection_note(config: dict) -> str:
    """How a run kept its best model (train.py's select_by and eval_condition; older runs lack the keys)."""
    from crashseat_env.agents import evaluation_condition

    cond = evaluation_condition(config)
    how = (f"with noise {cond['sensor_noise_std']:g} and a {cond['mr_lag_s'] * 1000:g} ms lag (`eval_condition` "
           "training)" if cond else "without noise or lag")
    select_by = config.get("select_by", "iarv")
    if select_by == "validation":
        where = (f"on {config.get('validation_scenarios', 48)} validation scenarios drawn from its training ranges "
                 "(`select_by` validation: mean plus worst peak over the bound), none of them on the default grid "
                 "or the held-out set, so both are unseen by the selection")
    else:
        where = (f"on the default grid (`select_by` {select_by}), so the default grid is not unseen by the "
                 "selection; the held-out set is")
    return f" Its best model was kept by train.py's periodic evaluations {how}, {where}."


def robustness_section(nominal_spec: str = "pretrained") -> list[str]:
    """The targets and summaries again with sensor noise and MR lag on, for the policy trained with them."""
    from crashseat_env.agents import PRETRAINED_MODELS

    from crashseat_env.evaluation.evaluate import format_summary

    L = ["## Robustness: sensor noise and MR lag", "",
         f"Every observation carries Gaussian noise of standard deviation {ROBUST_NOISE_STD:g} (scaled units: "
         f"{ROBUST_NOISE_STD * STROKE_LIMIT_M * 1000:.1f} mm of stroke, {ROBUST_NOISE_STD * 50:.1f} g of acceleration, "
         f"{ROBUST_NOISE_STD * 15:.2f} m/s of velocity) and the MR yield force follows its command with a "
         f"first-order lag of {ROBUST_MR_LAG_S * 1000:g} ms, for every controller; the oracle is re-solved "
         "with the lag (it plans open loop, so the noise does not reach it).", ""]
    robust_path = PRETRAINED_MODELS[ROBUST_POLICY]
    if not robust_path.is_file():
        return L + [f"Not measured: no `{ROBUST_POLICY}` policy is installed ({robust_path}).", ""]
    meta_path = robust_path.with_name("training_summary.json")
    if meta_path.is_file():
        meta = json.loads(meta_path.read_text())
        L += [training_note(meta, f"`{ROBUST_POLICY}` was")
              + (_selection_note(meta["config"]) if meta.get("config") else "") + " " + PICK_NOTE, ""]
    data = measure(ROBUST_POLICY, policies=(nominal_spec,), env_kwargs=ROBUST_CONDITION)
    L += ["| target | measured | met |", "|---|---|---|"]
    for t, m, ok in _targets(data, ROBUST_POLICY) + yardstick_targets(data, ROBUST_POLICY, ratio_limits=None):
        L.append(f"| {t} | {m} | {'yes' if ok else '**no**'} |")
    L.append("")
    L += reference_section(robust=True, learned=(data, ROBUST_POLICY))
    for gname in ("default", "held-out"):
        L += [f"### {gname} grid, with noise and lag", "", "```", format_summary(data[gname]["summary"]), "```", ""]
    return L
