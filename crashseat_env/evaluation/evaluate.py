"""Evaluation of any controller across occupants and crash pulses, one batch per policy.

This module owns the evaluation grid, its run (:func:`run_policy` builds the
native vector env with every scenario of the grid one system of one batch,
and plays the :class:`~crashseat_env.evaluation.policy.Policy` on it with
:func:`crashseat_env.evaluation.runner.play`), the records and the tables, JSON, CSV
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

from crashseat_env.envs.env import CrashSeatVectorEnv
from crashseat_env.physics.injury import LBF, faa_lumbar_limit_N
from crashseat_env.physics.params import MR_MAX_FORCE_N
from .policy import policy_name
from .runner import play
from crashseat_env.tasks.task import SUMMARY_FIELDS
from crashseat_env.tasks.registry import RIDE_CRASH

DEFAULT_OCCUPANTS = ("5F", "50M", "95M")
DEFAULT_PULSES = ("paper", "sled", "severe", "far27")
DEFAULT_EQUIPMENT = (0.0, 20.0)
HISTORY_KEYS = ("lumbar_N", "stroke_m", "ea_force_N")


#: The most scenarios one evaluation plays (one batch of systems: about 20 kB each with time histories).
MAX_GRID_SCENARIOS = 100_000


def make_grid(occupants=DEFAULT_OCCUPANTS, pulses=DEFAULT_PULSES, equipment=DEFAULT_EQUIPMENT) -> list[dict]:
    """Every (occupant, pulse, equipment) combination, in that nesting order."""
    occupants, pulses, equipment = list(occupants), list(pulses), list(equipment)
    for name, vals in (("occupants", occupants), ("pulses", pulses), ("equipment", equipment)):
        if not vals:
            raise ValueError(f"the evaluation grid needs at least one entry in {name}")
    size = len(occupants) * len(pulses) * len(equipment)
    if size > MAX_GRID_SCENARIOS:
        raise ValueError(f"the evaluation grid has {size} scenarios ({len(occupants)} occupants x {len(pulses)} "
                         f"pulses x {len(equipment)} equipment masses), more than {MAX_GRID_SCENARIOS}")
    try:
        equipment = [float(e) for e in equipment]
    except (TypeError, ValueError):
        raise ValueError(f"equipment must be numbers (kg), got {equipment!r}") from None
    return [{"occupant": o, "pulse": p, "equipment_kg": e} for o in occupants for p in pulses for e in equipment]


def run_policy(policy, scenarios: list[dict], record: bool = False, dt: float = 1e-3,
               max_episode_s: float = 0.25, env_kwargs: dict | None = None, observer=None) -> dict:
    """Play ``policy`` on every scenario at once; returns ``{"records": [...], "history": {...}}``.

    Each record is the scenario plus the episode summary (``peak_lumbar_N``,
    ``iarv_N``, ``stroke_max_m``, ``end_stop_hit``, ``dri_seat``, ``dri_pelvis``,
    ``faa_lumbar_limit_N`` (50M only) ...).  With
    ``record``, ``history`` holds (T, N) arrays of lumbar load, stroke and
    delivered damper force (NaN after a system's episode ended) and ``t_s``.
    ``observer(env, ended)``, when given, is called after every step with the env and the systems whose episode
    has ended by then (``crashseat play`` takes its frames so).
    """
    if not scenarios:
        raise ValueError("no scenarios to evaluate")
    for i, s in enumerate(scenarios):
        if not isinstance(s, dict) or "occupant" not in s or "pulse" not in s:
            raise ValueError(f"scenario {i} must be a dict with 'occupant' and 'pulse' (and optionally "
                             f"'equipment_kg'), got {s!r}")
    if getattr(policy, "observe", "basic") in RIDE_CRASH.observe_modes:
        raise ValueError(f"policy {getattr(policy, 'name', 'policy')!r} reads the ride-and-crash task's observation "
                         f"({RIDE_CRASH.env_id}); measure it with `crashseat ride --policy ...` "
                         "(crashseat_env.reports.ride_results)")
    n = len(scenarios)
    env = CrashSeatVectorEnv(
        n, occupant=[s["occupant"] for s in scenarios], pulse=[s["pulse"] for s in scenarios],
        equipment_kg=[s.get("equipment_kg", 0.0) for s in scenarios], absorber=getattr(policy, "absorber", "mrea"),
        action_space="newtons", dt=dt, max_episode_s=max_episode_s, autoreset_mode=AutoresetMode.NEXT_STEP,
        **{"observe": getattr(policy, "observe", "basic"), **(env_kwargs or {})})
    obs, _ = env.reset(seed=0)
    params = env.model.params
    name = policy_name(policy)
    causal = not getattr(policy, "uses_scenario", False)
    units = {"largest": 0.0, "outside": None}       # the live systems' largest command, the first outside 0-15 kN

    def watch_units(obs, force, view, live):
        sent = force[live]
        if sent.size:
            units["largest"] = max(units["largest"], float(np.abs(sent).max()))
            bad = (sent < -1e-9) | (sent > MR_MAX_FORCE_N * (1 + 1e-9))
            if units["outside"] is None and bad.any():
                units["outside"] = float(sent[np.argmax(bad)])

    played = play(env, policy, obs, fields=SUMMARY_FIELDS, history=HISTORY_KEYS + ("t_s",) if record else (),
                  on_command=watch_units, observer=observer)
    summary = played.summary
    _warn_units(name, units["largest"], units["outside"])
    records = []
    for i, s in enumerate(scenarios):
        rec = {"policy": name, "causal": causal, "occupant": params.occupant_label[i], "occupant_mass_kg": float(params.occupant_mass_kg[i]),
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
    return {"records": records, "history": played.history}


def _warn_units(name: str, largest: float, outside: float | None) -> None:
    """Warn once per evaluation when a policy's commands cannot be meant in newtons, the interface's unit."""
    import warnings

    if outside is not None:
        warnings.warn(f"policy {name!r} commanded {outside:g} N, outside the MREA's 0-{MR_MAX_FORCE_N:g} N: "
                      "commands are in newtons and are clipped to that range", stacklevel=3)
    elif 0.0 < largest <= 1.0:
        warnings.warn(f"policy {name!r} never commanded more than {largest:g} N: the policy interface takes "
                      f"newtons (0-{MR_MAX_FORCE_N:g}), not the env's normalised action in [-1, 1]", stacklevel=3)


class BoundViolation(ValueError):
    """A causal policy scored below the oracle bound by more than the oracle's stated tolerance."""


def attach_bound(records: list[dict], bound: dict, tolerance: float | None = None) -> None:
    """Add ``oracle_peak_lumbar_N`` and ``oracle_ratio`` (peak over the bound) from ``bound[(occ, pulse, eq)]``;
    with ``tolerance``, then :func:`check_bound`."""
    for r in records:
        b = bound.get((r["occupant"], r["pulse"], r["equipment_kg"]))
        r["oracle_peak_lumbar_N"] = float("nan") if b is None else float(b)
        r["oracle_ratio"] = r["peak_lumbar_N"] / b if b else float("nan")
    if tolerance is not None:
        check_bound(records, tolerance)


def check_bound(records: list[dict], tolerance: float) -> None:
    """Refuse a causal policy's record that beats the oracle by more than ``tolerance`` (a fraction of its peak)
    while staying off the end-stop, as the oracle does: the bound is a local optimum, good to that tolerance, and
    a causal controller below it means a broken bound or a controller that reached what it must not.  A record
    that hits the end-stop may sit below the bound (it used the stroke the oracle keeps); a non-causal policy
    (``causal`` False) is marked, not refused."""
    for r in records:
        ratio = r.get("oracle_ratio", float("nan"))
        if r.get("causal", True) and not r["end_stop_hit"] and ratio < 1.0 - tolerance:
            raise BoundViolation(
                f"policy {r['policy']!r} scored {ratio:.3f} of the oracle bound on {r['occupant']}, {r['pulse']}, "
                f"{r['equipment_kg']:g} kg without an end-stop hit, below the bound's tolerance "
                f"({1.0 - tolerance:.3f}): a causal controller cannot beat the oracle; refusing to report it "
                "(a tampered simulator or bound, or a controller that reads what it must not)")


NON_CAUSAL_MARK = "\u2020"
NON_CAUSAL_NOTE = (f"{NON_CAUSAL_MARK} non-causal: reads the scenario (uses_scenario), the future pulse and the occupant, "
                   "which no real controller knows")
BELOW_BOUND_NOTE = ("a peak/oracle ratio below 1 comes only with an end-stop hit (marked <): that row used the stroke "
                    "the oracle keeps, so it is not better than the bound")


def _label(r: dict) -> str:
    return r["policy"] + ("" if r.get("causal", True) else NON_CAUSAL_MARK)


def summarise(records: list[dict]) -> list[dict]:
    """One row per policy: scenarios under IARV, mean and worst ratio to IARV and to the bound."""
    out = []
    for name in dict.fromkeys(r["policy"] for r in records):
        rows = [r for r in records if r["policy"] == name]
        ratio = np.array([r["lumbar_iarv_ratio"] for r in rows])
        bound = np.array([r.get("oracle_ratio", float("nan")) for r in rows])
        has_bound = np.isfinite(bound)
        out.append({"policy": name, "causal": all(r.get("causal", True) for r in rows), "scenarios": len(rows),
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
        below = "<" if r["end_stop_hit"] and orc < 1.0 else " "
        lines.append(f"{_label(r):>24} {r['occupant']:>8} {r['pulse']:>7} {r['equipment_kg']:>5.0f} "
                     f"{r['peak_lumbar_N']:>7.0f} {r['peak_lumbar_lbf']:>6.0f} {r['iarv_N']:>6.0f} "
                     f"{r['lumbar_iarv_ratio']:>6.3f} {('-' if faa is None else f'{faa:.3f}'):>6} "
                     f"{('-' if math.isnan(orc) else f'{orc:.3f}'):>6}{below}"
                     f"{1000 * r['stroke_max_m']:>9.1f} {('HIT' if r['end_stop_hit'] else 'no'):>8} "
                     f"{r['dri_seat']:>7.1f} {r['dri_pelvis']:>7.1f}")
    below = any(r.get("oracle_ratio", 1.0) < 1.0 and r["end_stop_hit"] for r in records)
    return "\n".join(lines + ["", format_summary(summary)] + ([BELOW_BOUND_NOTE] if below else []))


def format_summary(summary: list[dict]) -> str:
    """One line per policy: scenarios under IARV without a hit, hits, mean and worst ratios to IARV and oracle."""
    lines = [f"{'policy':>24} {'under IARV, no hit':>18} {'hits':>5} {'mean/IARV':>9} {'worst/IARV':>10} "
             f"{'mean/oracle':>11} {'worst/oracle':>12}"]
    for s in summary:
        mo = "-" if math.isnan(s["mean_oracle_ratio"]) else f"{s['mean_oracle_ratio']:.3f}"
        wo = "-" if math.isnan(s["worst_oracle_ratio"]) else f"{s['worst_oracle_ratio']:.3f}"
        lines.append(f"{_label(s):>24} {s['under_iarv']:>10d} of {s['scenarios']:<5d} {s['end_stop_hits']:>5d} "
                     f"{s['mean_iarv_ratio']:>9.3f} {s['worst_iarv_ratio']:>10.3f} {mo:>11} {wo:>12}")
    return "\n".join(lines + ([NON_CAUSAL_NOTE] if any(not s.get("causal", True) for s in summary) else []))


def to_json(records: list[dict], summary: list[dict], identity: dict | None = None) -> str:
    """The evaluation as JSON: ``identity`` (:func:`crashseat_env.reports.provenance.identity`), ``results`` (one record
    per policy and scenario) and ``summary`` (one row per policy)."""
    def clean(v):
        return None if isinstance(v, float) and math.isnan(v) else v
    doc = {"identity": identity} if identity is not None else {}
    doc.update({"results": [{k: clean(v) for k, v in r.items()} for r in records],
                "summary": [{k: clean(v) for k, v in s.items()} for s in summary]})
    return json.dumps(doc, indent=2) + "\n"


def identity_columns(identity: dict) -> dict:
    """The identity as flat CSV columns (each row carries them, so a row cut from the file still says where it
    came from); ``policy_sha256`` is per policy, filled by :func:`to_csv`."""
    git = identity.get("git") or {}
    return {"package_version": identity["package_version"], "source_sha256": identity["source_sha256"],
            "git_commit": git.get("commit", "") + ("+dirty" if git.get("dirty") else ""),
            "physics_fingerprint": identity["physics_fingerprint"], "env_id": identity["env_id"],
            "oracle_settings_sha256": _digest(identity["oracle"]["settings"]),
            "bound_sha256": _digest(identity["oracle"].get("bound_sha256")),
            "scenarios_sha256": identity.get("scenarios_sha256", ""), "date_utc": identity["date_utc"]}


def _digest(data) -> str:
    from crashseat_env.common.io import sha256_json

    return "" if data is None else sha256_json(data)


def to_csv(records: list[dict], identity: dict | None = None) -> str:
    """One row per record; with ``identity``, its columns (:func:`identity_columns`) and each row's
    ``policy_sha256`` (the digest of the files that define that row's policy) after the record's."""
    buf = io.StringIO()
    extra = identity_columns(identity) if identity is not None else {}
    digests = {}
    if identity is not None:
        for pol in identity["policies"]:
            digests[pol.get("name", pol["spec"])] = _digest(pol["files"]) if pol["files"] else ""
        extra = {"policy_sha256": "", **extra}
    fields = list(records[0].keys()) + list(extra)
    w = csv.DictWriter(buf, fieldnames=fields)
    w.writeheader()
    for r in records:
        row = {**r, **extra}
        if identity is not None:
            row["policy_sha256"] = digests.get(r["policy"], "")
        w.writerow(row)
    return buf.getvalue()


#: ``--format`` choices of the figures.
FIGURE_FORMATS = ("png", "pdf", "svg")
#: ``--units`` choices: the unit of the forces (lumbar load, absorber force) on the figures, and its factor from N.
#: The tables and JSON stay in newtons (with a ``peak_lumbar_lbf`` column).
FORCE_UNITS = {"kN": 1e-3, "lbf": 1.0 / LBF}
#: Default resolution of the raster figures, dots per inch (the vector formats ignore it).
DEFAULT_DPI = 200
#: Figure widths, inches: one column and the full text width of a two-column paper.
COLUMN_WIDTH_IN = 3.5
TEXT_WIDTH_IN = 7.16


def check_figure_options(fmt: str = "png", dpi: float = DEFAULT_DPI, units: str = "kN") -> None:
    """Raise ``ValueError`` (naming the option and the value) unless the figure options are valid."""
    if fmt not in FIGURE_FORMATS:
        raise ValueError(f"--format must be one of {', '.join(FIGURE_FORMATS)}, got {fmt!r}")
    try:
        ok = 50 <= float(dpi) <= 1200
    except (TypeError, ValueError):
        ok = False
    if not ok:
        raise ValueError(f"--dpi must be a number between 50 and 1200, got {dpi!r}")
    if units not in FORCE_UNITS:
        raise ValueError(f"--units must be one of {', '.join(FORCE_UNITS)}, got {units!r}")


def format_force(value_N: float, units: str = "kN") -> str:
    """``6205`` N -> ``'6.21 kN'`` or ``'1395 lbf'``."""
    v = value_N * FORCE_UNITS[units]
    return f"{v:.3g} kN" if units == "kN" else f"{v:.0f} lbf"


def figure_style():
    """A ``matplotlib.rc_context`` for the project's paper figures: 8 pt text, embedded TrueType fonts."""
    import matplotlib

    return matplotlib.rc_context({
        "font.size": 8, "axes.titlesize": 8.5, "axes.labelsize": 8, "xtick.labelsize": 7.5,
        "ytick.labelsize": 7.5, "legend.fontsize": 7.5, "figure.titlesize": 9, "lines.linewidth": 1.2,
        "axes.grid": True, "grid.alpha": 0.3, "grid.linewidth": 0.5, "legend.frameon": False,
        "pdf.fonttype": 42, "ps.fonttype": 42, "svg.fonttype": "none", "savefig.pad_inches": 0.03})


def save_figure(fig, path, dpi: float = DEFAULT_DPI) -> None:
    """Save ``fig`` atomically (``crashseat_env.common.io``'s temporary file and rename) in the format of ``path``'s
    suffix, at ``dpi``, trimmed to its content; PDF and SVG carry no date, so reruns give the same file."""
    from crashseat_env.common.io import atomic_write

    suffix = Path(path).suffix.lower() or ".png"
    meta = {".pdf": {"CreationDate": None}, ".svg": {"Date": None}}.get(suffix)
    atomic_write(path, lambda tmp: fig.savefig(tmp, dpi=float(dpi), bbox_inches="tight",
                                               **({"metadata": meta} if meta else {})), suffix=suffix)


def plot_cases(records: list[dict]) -> list[tuple[str, float]]:
    """The (pulse, equipment kg) cases of an evaluation, in grid order (the choices of ``plot(case=...)``)."""
    return list(dict.fromkeys((r["pulse"], float(r["equipment_kg"])) for r in records))


def _resolve_case(records: list[dict], case) -> tuple[str, float]:
    cases = plot_cases(records)
    if case is None:
        return cases[0]
    pulse, eq = (case, None) if isinstance(case, str) else tuple(case)
    for p, e in cases:
        if p == pulse and (eq is None or e == float(eq)):
            return p, e
    raise ValueError(f"plot case {pulse}" + ("" if eq is None else f",{float(eq):g}") + " is not in the "
                     f"evaluation grid; its cases: {', '.join(f'{p},{e:g}' for p, e in cases)}")


def _top(*values) -> float:
    """A y-limit above every value given (the data and the reference lines), 10 % headroom."""
    finite = [float(v) for v in values if v is not None and np.isfinite(v)]
    return 1.1 * max(finite) if finite else 1.0


def plot(results: dict, folder, *, case=None, units: str = "kN", fmt: str = "png",
         dpi: float = DEFAULT_DPI) -> list[Path]:
    """Write the evaluation's figures into ``folder``; returns their paths.

    * ``time_<occupant>.<fmt>``, one per occupant: lumbar load, stroke and delivered absorber force against
      time for every policy, in one (pulse, equipment) ``case`` -- ``(pulse_name, equipment_kg)``, the
      equipment optional; ``None``, the default, is the first case of the grid (like the report's figures
      9-11).  The IARV, the 381 mm stroke limit and the 15 kN MR force limit are drawn as reference lines;
      the legend sits below the axes and every y-range reaches above its reference line.
    * ``peak_over_iarv.<fmt>``: peak lumbar load over IARV for every scenario and policy, one row of bars per
      occupant, end-stop hits hatched, IARV (ratio 1) dashed.

    Forces are in ``units`` (``"kN"``, the default, or ``"lbf"``); ``fmt`` is ``png``, ``pdf`` or ``svg``;
    ``dpi`` sets the PNG resolution.  The figures are sized for a two-column paper (3.5 in for the time
    plots, 7.16 in for the bar chart) with 8 pt text.
    """
    import matplotlib

    matplotlib.use("Agg")

    check_figure_options(fmt, dpi, units)
    folder = Path(folder)
    if not folder.is_dir():
        raise ValueError(f"plots folder {str(folder)!r} does not exist")
    if not results:
        raise ValueError("no results to plot")
    first = next(iter(results.values()))["records"]
    pulse, eq = _resolve_case(first, case)
    colours = {name: f"C{j % 10}" for j, name in enumerate(results)}
    written = []
    with figure_style():
        for occ in dict.fromkeys(r["occupant"] for r in first):
            path = folder / f"time_{occ}.{fmt}"
            if _plot_time(results, occ, pulse, eq, units, colours, path, dpi):
                written.append(path)
        path = folder / f"peak_over_iarv.{fmt}"
        _plot_bars(results, colours, path, dpi)
        written.append(path)
    return written


def _plot_time(results, occ, pulse, eq, units, colours, path, dpi) -> bool:
    import matplotlib.pyplot as plt

    from crashseat_env.physics.params import STROKE_LIMIT_M

    scale = FORCE_UNITS[units]
    fig, axes = plt.subplots(3, 1, figsize=(COLUMN_WIDTH_IN, 5.4), sharex=True, layout="constrained")
    iarv, peaks = None, {"lumbar": [], "stroke": [], "force": [], "force_min": []}
    for name, res in results.items():
        recs, h = res["records"], res["history"]
        idx = [i for i, r in enumerate(recs) if r["occupant"] == occ and r["pulse"] == pulse
               and r["equipment_kg"] == eq]
        if not idx or not h:
            continue
        i = idx[0]
        t = 1000 * h["t_s"][:, i]
        lumbar, stroke, force = scale * h["lumbar_N"][:, i], 1000 * h["stroke_m"][:, i], scale * h["ea_force_N"][:, i]
        axes[0].plot(t, lumbar, color=colours[name], label=name)
        axes[1].plot(t, stroke, color=colours[name])
        axes[2].plot(t, force, color=colours[name])
        peaks["lumbar"].append(np.nanmax(lumbar))
        peaks["stroke"].append(np.nanmax(stroke))
        peaks["force"].append(np.nanmax(force))
        peaks["force_min"].append(np.nanmin(force))
        iarv = recs[i]["iarv_N"]
    if iarv is None:
        plt.close(fig)
        return False
    limit = MR_MAX_FORCE_N * scale
    axes[0].axhline(iarv * scale, color="k", ls="--", lw=1, label=f"IARV ({format_force(iarv, units)})")
    axes[1].axhline(1000 * STROKE_LIMIT_M, color="k", ls=":", lw=1,
                    label=f"stroke limit ({1000 * STROKE_LIMIT_M:.0f} mm)")
    axes[2].axhline(limit, color="0.45", ls="--", lw=1, label=f"MR force limit ({format_force(MR_MAX_FORCE_N, units)})")
    if min(peaks["force_min"]) < -0.25 * limit:
        axes[2].axhline(-limit, color="0.45", ls="--", lw=1)
    axes[0].set_ylim(top=_top(iarv * scale, *peaks["lumbar"]))
    axes[1].set_ylim(top=_top(1000 * STROKE_LIMIT_M, *peaks["stroke"]))
    axes[2].set_ylim(top=_top(limit, *peaks["force"]))
    axes[0].set_ylabel(f"lumbar load ({units})")
    axes[1].set_ylabel("stroke (mm)")
    axes[2].set_ylabel(f"absorber force ({units})")
    axes[2].set_xlabel("time (ms)")
    axes[0].set_title(f"{occ}, {pulse} pulse, {eq:g} kg equipment")
    handles = [h for a in axes for h in a.get_legend_handles_labels()[0]]
    fig.legend(handles=handles, loc="outside lower center", ncol=2)
    save_figure(fig, path, dpi)
    plt.close(fig)
    return True


def _plot_bars(results, colours, path, dpi) -> None:
    import matplotlib.pyplot as plt
    from matplotlib.patches import Patch

    names = list(results)
    first = next(iter(results.values()))["records"]
    occupants = list(dict.fromkeys(r["occupant"] for r in first))
    cases = plot_cases(first)
    width_in = max(TEXT_WIDTH_IN, 0.8 + 0.45 * len(cases))
    # two-line tick labels (pulse over mass) stay level while they fit their group (7.5 pt: ~0.057 in a character)
    label_in = max(max(len(p), len(f"{e:g} kg")) for p, e in cases) * 0.057
    crowded = label_in > 0.9 * (width_in - 0.8) / len(cases)
    fig, axes = plt.subplots(len(occupants), 1, figsize=(width_in, 0.9 + 1.55 * len(occupants)), sharex=True,
                             sharey=True, layout="constrained", squeeze=False)
    axes = axes[:, 0]
    x = np.arange(len(cases))
    width = 0.8 / len(names)
    top = 1.0
    for ax, occ in zip(axes, occupants):
        for j, name in enumerate(names):
            by_case = {(r["pulse"], float(r["equipment_kg"])): r for r in results[name]["records"]
                       if r["occupant"] == occ}
            rows = [by_case.get(c) for c in cases]
            vals = np.array([np.nan if r is None else r["lumbar_iarv_ratio"] for r in rows])
            bars = ax.bar(x - 0.4 + width * (j + 0.5), vals, width, color=colours[name], label=name)
            for b, r in zip(bars, rows):
                if r is not None and r["end_stop_hit"]:
                    b.set_hatch("////")
                    b.set_edgecolor("white")
                    b.set_linewidth(0)
            if np.isfinite(vals).any():
                top = max(top, float(np.nanmax(vals)))
        ax.axhline(1.0, color="k", ls="--", lw=1, label="IARV (ratio 1)")
        ax.set_title(occ, loc="left", fontweight="bold")
        ax.grid(axis="x", visible=False)
        ax.set_axisbelow(True)
    axes[0].set_ylim(0, 1.08 * top)
    if crowded:   # one line each, lightly rotated
        axes[-1].set_xticks(x, [f"{p}, {e:g} kg" for p, e in cases], rotation=30, ha="right", rotation_mode="anchor")
    else:
        axes[-1].set_xticks(x, [f"{p}\n{e:g} kg" for p, e in cases])
    axes[-1].set_xlabel("crash pulse, equipment mass")
    fig.supylabel("peak lumbar load / IARV", fontsize=8)
    fig.suptitle("Peak lumbar load over IARV by occupant, crash pulse and equipment")
    handles, labels = axes[0].get_legend_handles_labels()
    order = [labels.index(name) for name in names if name in labels] + [labels.index("IARV (ratio 1)")]
    handles = [handles[k] for k in order]
    handles.append(Patch(facecolor="0.6", hatch="////", edgecolor="white", label="end-stop hit"))
    fig.legend(handles=handles, loc="outside lower center", ncol=min(4, len(handles)))
    save_figure(fig, path, dpi)
    plt.close(fig)
