"""Evaluation of any controller across occupants and crash pulses, one batch per policy.

This module owns the evaluation grid, the runner that plays a
:class:`~crashseat_env.policy.Policy` on the native vector env (every
scenario of the grid is one system of one batch), and the tables, JSON, CSV
and plots of ``crashseat evaluate``.  Policies come in as objects; turning
names and model files into policies is the caller's job (the CLI).
"""
from __future__ import annotations

import csv
import io
import json
import math
from pathlib import Path

import numpy as np
from gymnasium.vector import AutoresetMode

from .env import CrashSeatVectorEnv
from .injury import LBF, faa_lumbar_limit_N
from .params import MR_MAX_FORCE_N
from .policy import ScenarioView
from .task import SUMMARY_FIELDS

DEFAULT_OCCUPANTS = ("5F", "50M", "95M")
DEFAULT_PULSES = ("paper", "sled", "severe", "far27")
DEFAULT_EQUIPMENT = (0.0, 20.0)
HISTORY_KEYS = ("lumbar_N", "stroke_m", "ea_force_N")


def make_grid(occupants=DEFAULT_OCCUPANTS, pulses=DEFAULT_PULSES, equipment=DEFAULT_EQUIPMENT) -> list[dict]:
    """Every (occupant, pulse, equipment) combination, in that nesting order."""
    occupants, pulses, equipment = list(occupants), list(pulses), list(equipment)
    for name, vals in (("occupants", occupants), ("pulses", pulses), ("equipment", equipment)):
        if not vals:
            raise ValueError(f"the evaluation grid needs at least one entry in {name}")
    try:
        equipment = [float(e) for e in equipment]
    except (TypeError, ValueError):
        raise ValueError(f"equipment must be numbers (kg), got {equipment!r}") from None
    return [{"occupant": o, "pulse": p, "equipment_kg": e} for o in occupants for p in pulses for e in equipment]


def run_policy(policy, scenarios: list[dict], record: bool = False, dt: float = 1e-3,
               max_episode_s: float = 0.25, env_kwargs: dict | None = None) -> dict:
    """Play ``policy`` on every scenario at once; returns ``{"records": [...], "history": {...}}``.

    Each record is the scenario plus the episode summary (``peak_lumbar_N``,
    ``iarv_N``, ``stroke_max_m``, ``end_stop_hit``, ``dri_seat``, ``dri_pelvis``,
    ``faa_lumbar_limit_N`` (50M only) ...).  With
    ``record``, ``history`` holds (T, N) arrays of lumbar load, stroke and
    delivered damper force (NaN after a system's episode ended) and ``t_s``.
    """
    if not scenarios:
        raise ValueError("no scenarios to evaluate")
    for i, s in enumerate(scenarios):
        if not isinstance(s, dict) or "occupant" not in s or "pulse" not in s:
            raise ValueError(f"scenario {i} must be a dict with 'occupant' and 'pulse' (and optionally "
                             f"'equipment_kg'), got {s!r}")
    n = len(scenarios)
    env = CrashSeatVectorEnv(
        n, occupant=[s["occupant"] for s in scenarios], pulse=[s["pulse"] for s in scenarios],
        equipment_kg=[s.get("equipment_kg", 0.0) for s in scenarios], absorber=getattr(policy, "absorber", "mrea"),
        action_space="newtons", dt=dt, max_episode_s=max_episode_s, autoreset_mode=AutoresetMode.NEXT_STEP,
        **{"observe": getattr(policy, "observe", "basic"), **(env_kwargs or {})})
    obs, _ = env.reset(seed=0)
    params = env.model.params
    policy.reset(ScenarioView(params, env.time_s, env.dt))
    done = np.zeros(n, dtype=bool)
    summary = {k: np.zeros(n) for k in SUMMARY_FIELDS}
    hist = {k: [] for k in HISTORY_KEYS + ("t_s",)}
    name = getattr(policy, "name", "policy")
    largest, outside = 0.0, None
    while not done.all():
        force = np.asarray(policy.act(obs, ScenarioView(params, env.time_s, env.dt)), dtype=np.float64)
        if force.shape != (n,):
            force = force.reshape(-1) if force.size == n else force
            if force.shape != (n,):
                raise ValueError(f"policy {name!r} returned shape {np.shape(force)}, expected ({n},)")
        if not np.isfinite(force).all():
            raise ValueError(f"policy {name!r} returned a non-finite force for system {int(np.argmax(~np.isfinite(force)))}")
        live = force[~done]
        if live.size:
            largest = max(largest, float(np.abs(live).max()))
            bad = (live < -1e-9) | (live > MR_MAX_FORCE_N * (1 + 1e-9))
            if outside is None and bad.any():
                outside = float(live[np.argmax(bad)])
        obs, _, term, trunc, info = env.step(force[:, None])
        ended = (term | trunc) & ~done
        for k in SUMMARY_FIELDS:
            if ended.any():
                summary[k] = np.where(ended, info[k], summary[k])
        if record:
            for k in HISTORY_KEYS + ("t_s",):
                hist[k].append(np.where(done, np.nan, info[k]))
        done |= ended
    _warn_units(name, largest, outside)
    records = []
    for i, s in enumerate(scenarios):
        rec = {"policy": name, "occupant": params.occupant_label[i], "occupant_mass_kg": float(params.occupant_mass_kg[i]),
               "pulse": params.pulse_name[i], "equipment_kg": float(params.equipment_kg[i])}
        for k in SUMMARY_FIELDS:
            v = summary[k][i]
            rec[k] = bool(v) if k in ("end_stop_hit", "leg_over_centre") else float(v)
        rec["peak_lumbar_lbf"] = rec["peak_lumbar_N"] / LBF
        faa = faa_lumbar_limit_N(params, i)
        rec["faa_lumbar_limit_N"] = faa
        rec["lumbar_faa_ratio"] = None if faa is None else rec["peak_lumbar_N"] / faa
        rec["peak_sample_dt_s"] = float(dt)
        records.append(rec)
    history = {k: np.array(v) for k, v in hist.items()} if record else {}
    return {"records": records, "history": history}


def _warn_units(name: str, largest: float, outside: float | None) -> None:
    """Warn once per evaluation when a policy's commands cannot be meant in newtons, the interface's unit."""
    import warnings

    if outside is not None:
        warnings.warn(f"policy {name!r} commanded {outside:g} N, outside the MREA's 0-{MR_MAX_FORCE_N:g} N: "
                      "commands are in newtons and are clipped to that range", stacklevel=3)
    elif 0.0 < largest <= 1.0:
        warnings.warn(f"policy {name!r} never commanded more than {largest:g} N: the policy interface takes "
                      "newtons (0-15000), not the env's normalised action in [-1, 1]", stacklevel=3)


def attach_bound(records: list[dict], bound: dict) -> None:
    """Add ``oracle_peak_lumbar_N`` and ``oracle_ratio`` (peak over the bound) from ``bound[(occ, pulse, eq)]``."""
    for r in records:
        b = bound.get((r["occupant"], r["pulse"], r["equipment_kg"]))
        r["oracle_peak_lumbar_N"] = float("nan") if b is None else float(b)
        r["oracle_ratio"] = r["peak_lumbar_N"] / b if b else float("nan")


def summarise(records: list[dict]) -> list[dict]:
    """One row per policy: scenarios under IARV, mean and worst ratio to IARV and to the bound."""
    out = []
    for name in dict.fromkeys(r["policy"] for r in records):
        rows = [r for r in records if r["policy"] == name]
        ratio = np.array([r["lumbar_iarv_ratio"] for r in rows])
        bound = np.array([r.get("oracle_ratio", float("nan")) for r in rows])
        has_bound = np.isfinite(bound)
        out.append({"policy": name, "scenarios": len(rows),
                    "under_iarv": int(sum((r["lumbar_iarv_ratio"] < 1) and not r["end_stop_hit"] for r in rows)),
                    "end_stop_hits": int(sum(r["end_stop_hit"] for r in rows)),
                    "mean_iarv_ratio": float(ratio.mean()), "worst_iarv_ratio": float(ratio.max()),
                    "mean_oracle_ratio": float(bound[has_bound].mean()) if has_bound.any() else float("nan"),
                    "worst_oracle_ratio": float(bound[has_bound].max()) if has_bound.any() else float("nan")})
    return out


def format_table(records: list[dict], summary: list[dict]) -> str:
    head = (f"{'policy':>24} {'occupant':>8} {'pulse':>7} {'eq kg':>5} {'peak N':>7} {'lbf':>6} {'IARV N':>6} "
            f"{'/IARV':>6} {'/FAA':>6} {'/oracle':>7} {'stroke mm':>9} {'end-stop':>8} {'DRIseat':>7} {'DRIpelv':>7}")
    lines = [head, "-" * len(head)]
    key = (lambda r: (r["occupant_mass_kg"], r["pulse"], r["equipment_kg"]))
    for r in sorted(records, key=key):
        orc = r.get("oracle_ratio", float("nan"))
        faa = r.get("lumbar_faa_ratio")
        lines.append(f"{r['policy']:>24} {r['occupant']:>8} {r['pulse']:>7} {r['equipment_kg']:>5.0f} "
                     f"{r['peak_lumbar_N']:>7.0f} {r['peak_lumbar_lbf']:>6.0f} {r['iarv_N']:>6.0f} "
                     f"{r['lumbar_iarv_ratio']:>6.3f} {('-' if faa is None else f'{faa:.3f}'):>6} "
                     f"{('-' if math.isnan(orc) else f'{orc:.3f}'):>7} "
                     f"{1000 * r['stroke_max_m']:>9.1f} {('HIT' if r['end_stop_hit'] else 'no'):>8} "
                     f"{r['dri_seat']:>7.1f} {r['dri_pelvis']:>7.1f}")
    return "\n".join(lines + ["", format_summary(summary)])


def format_summary(summary: list[dict]) -> str:
    """One line per policy: scenarios under IARV without a hit, hits, mean and worst ratios to IARV and oracle."""
    lines = [f"{'policy':>24} {'under IARV, no hit':>18} {'hits':>5} {'mean/IARV':>9} {'worst/IARV':>10} "
             f"{'mean/oracle':>11} {'worst/oracle':>12}"]
    for s in summary:
        mo = "-" if math.isnan(s["mean_oracle_ratio"]) else f"{s['mean_oracle_ratio']:.3f}"
        wo = "-" if math.isnan(s["worst_oracle_ratio"]) else f"{s['worst_oracle_ratio']:.3f}"
        lines.append(f"{s['policy']:>24} {s['under_iarv']:>10d} of {s['scenarios']:<5d} {s['end_stop_hits']:>5d} "
                     f"{s['mean_iarv_ratio']:>9.3f} {s['worst_iarv_ratio']:>10.3f} {mo:>11} {wo:>12}")
    return "\n".join(lines)


def to_json(records: list[dict], summary: list[dict]) -> str:
    def clean(v):
        return None if isinstance(v, float) and math.isnan(v) else v
    return json.dumps({"results": [{k: clean(v) for k, v in r.items()} for r in records],
                       "summary": [{k: clean(v) for k, v in s.items()} for s in summary]}, indent=2) + "\n"


def to_csv(records: list[dict]) -> str:
    buf = io.StringIO()
    fields = list(records[0].keys())
    w = csv.DictWriter(buf, fieldnames=fields)
    w.writeheader()
    for r in records:
        w.writerow(r)
    return buf.getvalue()


def plot(results: dict, folder) -> list[Path]:
    """Per occupant: lumbar load, stroke and damper force against time for every policy (first pulse and
    equipment of the grid, like the report's figures 9-11); one bar chart of peak/IARV per scenario and policy."""
    import matplotlib

    matplotlib.use("Agg")
    import matplotlib.pyplot as plt

    from .io import atomic_savefig

    folder = Path(folder)
    if not folder.is_dir():
        raise ValueError(f"plots folder {str(folder)!r} does not exist")
    written = []
    first = next(iter(results.values()))["records"]
    pulse0, eq0 = first[0]["pulse"], first[0]["equipment_kg"]
    occupants = list(dict.fromkeys(r["occupant"] for r in first))
    for occ in occupants:
        fig, axes = plt.subplots(3, 1, figsize=(8, 9), sharex=True)
        for name, res in results.items():
            recs, h = res["records"], res["history"]
            idx = [i for i, r in enumerate(recs) if r["occupant"] == occ and r["pulse"] == pulse0
                   and r["equipment_kg"] == eq0]
            if not idx or not h:
                continue
            i = idx[0]
            t = 1000 * h["t_s"][:, i]
            axes[0].plot(t, h["lumbar_N"][:, i] / LBF, label=name)
            axes[1].plot(t, 1000 * h["stroke_m"][:, i], label=name)
            axes[2].plot(t, h["ea_force_N"][:, i] / 1000, label=name)
            iarv = recs[i]["iarv_N"]
        axes[0].axhline(iarv / LBF, color="r", ls="--", label="IARV")
        axes[1].axhline(381, color="k", ls=":", label="stroke limit")
        axes[0].set_ylabel("lumbar load (lbf)")
        axes[1].set_ylabel("stroke (mm)")
        axes[2].axhline(MR_MAX_FORCE_N / 1000, color="k", ls=":", lw=1, label="MR force limit")
        axes[2].set_ylabel("damper force (kN)")
        axes[2].set_xlabel("time (ms)")
        for a in axes:
            a.grid(alpha=0.3)
        axes[0].legend(fontsize=7)
        axes[0].set_title(f"{occ}, pulse {pulse0}, equipment {eq0:g} kg")
        fig.tight_layout()
        path = folder / f"time_{occ}.png"
        atomic_savefig(fig, path)
        plt.close(fig)
        written.append(path)
    names = list(results)
    labels = [f"{r['occupant']}/{r['pulse']}/{r['equipment_kg']:g}" for r in first]
    fig, ax = plt.subplots(figsize=(max(8, 0.45 * len(labels) * max(1, len(names)) / 2), 4.5))
    width = 0.8 / len(names)
    x = np.arange(len(labels))
    for j, name in enumerate(names):
        vals = [r["lumbar_iarv_ratio"] for r in results[name]["records"]]
        ax.bar(x - 0.4 + width * (j + 0.5), vals, width, label=name)
    ax.axhline(1.0, color="r", ls="--")
    ax.set_xticks(x, labels, rotation=70, fontsize=7)
    ax.set_ylabel("peak lumbar / IARV")
    ax.legend(fontsize=7)
    ax.grid(alpha=0.3, axis="y")
    fig.tight_layout()
    path = folder / "peak_over_iarv.png"
    atomic_savefig(fig, path)
    plt.close(fig)
    written.append(path)
    return written
