"""The report reproduced and challenged: ``crashseat reproduce`` writes docs/REPRODUCTION.md.

This module owns the comparison of ARL-TR-6892's Figures 9-11 numbers with
this project's passive seat, the skyhook law in each reading, the re-tuned
skyhook, the constant-ideal force and the oracle bound, on the report's
``paper`` pulse for the three presets.  Every number and every verdict in the
document is computed here; the prose around them only states what the
numbers show.
"""
from __future__ import annotations

import datetime
import platform

import numpy as np

from crashseat_env.physics.injury import LBF

REPORT_LBF = {  # ARL-TR-6892 section 8, figures 9-11
    "5F": {"passive": 1477.0, "mrea": 926.0, "iarv": 933.0},
    "50M": {"passive": 2248.0, "mrea": 1388.0, "iarv": 1395.0},
    "95M": {"passive": 2342.0, "mrea": 1748.0, "iarv": 1757.0},
}
POLICIES = ("passive", "skyhook-paper", "skyhook-paper-text", "skyhook-paper-remaining", "skyhook-paper-switched",
            "skyhook-paper-text-switched", "skyhook-paper-remaining-switched", "skyhook-tuned", "constant-ideal",
            "oracle")


def run(docs_dir=None) -> dict:
    """Run every controller on the report's cases; write REPRODUCTION.md and its figures into the docs folder
    (``docs_dir``, else the checkout's: :func:`crashseat_env.common.io.docs_folder`), or only return the Markdown
    (``"markdown"``; ``"document"`` is the path written or None)."""
    from crashseat_env.evaluation import evaluate as ev
    from crashseat_env.agents.registry import resolve_policy
    from crashseat_env.common.io import atomic_write_text, docs_folder

    docs = docs_folder(docs_dir)
    grid = ev.make_grid(("5F", "50M", "95M"), ("paper",), (0.0,))
    results, missing = {}, {}
    for name in POLICIES:
        try:
            pol = resolve_policy(name)
        except (ValueError, ImportError) as exc:
            missing[name] = str(exc)
            continue
        res = ev.run_policy(pol, grid, record=True)
        peak_force = np.nanmax(res["history"]["ea_force_N"], axis=0)
        for i, r in enumerate(res["records"]):
            r["ea_force_max_N"] = float(peak_force[i])
        results[name] = res
    paths = []
    if docs is not None:
        figs = docs / "figures" / "reproduction"
        figs.mkdir(parents=True, exist_ok=True)
        paths = [p.relative_to(docs) for p in ev.plot(results, figs)]
    rows = {name: res["records"] for name, res in results.items()}
    sled = section10_case()
    text = _markdown(rows, missing, paths) + _section10_markdown(sled)
    if docs is not None:
        atomic_write_text(docs / "REPRODUCTION.md", text)
    return {"results": {k: v for k, v in rows.items()}, "missing": missing, "section10": sled, "markdown": text,
            "document": None if docs is None else str(docs / "REPRODUCTION.md")}


def section10_case() -> list[dict]:
    """Report section 10: 50M, passive seat, the 51 g / 51 ms `sled` pulse, 20 kg of equipment "added to the
    seat" (the report's placement) and, for comparison, on the thorax (this project's default)."""
    from crashseat_env.physics.injury import summary_records
    from crashseat_env.physics.params import make_params
    from crashseat_env.physics.rollout import rollout

    p = make_params(occupant="50M", pulse="sled", equipment_kg=20.0, equipment_thorax_fraction=[0.0, 1.0])
    r = rollout(p)
    recs = summary_records(r.summary, p, dt=r.model.dt)
    for rec, place in zip(recs, ("seat (report)", "thorax")):
        rec["equipment_on"] = place
    return recs


def _section10_markdown(recs: list[dict]) -> str:
    L = ["", "## Report section 10: the sled case with 20 kg of equipment", "",
         "50M, passive seat (FLEA sized for 50M without equipment), the `sled` pulse (51 g, 51 ms). The report "
         "adds the 20 kg \"to the seat\" and states that the passive absorber does not stop the seat within the "
         "15 in stroke (figure 13: the seat hits the end-stop). Both placements are shown; `crashseat simulate "
         "--occupant 50M --pulse sled --equipment 20 --equipment-on seat` reproduces the first row. The second "
         "lumbar limit is the FAA's 1500 lbf (14 CFR 27.562(c)(7), 170 lb ATD).", "",
         "| equipment on | peak lumbar (N) | (lbf) | /IARV | /FAA 1500 lbf | stroke (mm) | end-stop | impact (m/s) |",
         "|---|---|---|---|---|---|---|---|"]
    for r in recs:
        L.append(f"| {r['equipment_on']} | {r['peak_lumbar_N']:.0f} | {r['peak_lumbar_lbf']:.0f} | "
                 f"{r['lumbar_iarv_ratio']:.2f} | {r['lumbar_faa_ratio']:.2f} | {1000 * r['stroke_max_m']:.0f} | "
                 f"{'HIT' if r['end_stop_hit'] else 'no'} | {r['end_stop_impact_mps']:.2f} |")
    hit = all(r["end_stop_hit"] for r in recs)
    L += ["", f"Section 10's statement that the passive seat bottoms out {'holds' if hit else 'does NOT hold'} "
          f"for {'both placements' if hit else 'every placement'} here.", ""]
    return "\n".join(L)


def _fmt_pct(x):
    return f"{100 * x:+.0f} %"


def _markdown(rows: dict, missing: dict, figures: list) -> str:
    occ = ("5F", "50M", "95M")
    L = ["# Reproducing ARL-TR-6892, section 8", "",
         f"Generated by `crashseat reproduce` on {datetime.datetime.now(datetime.timezone.utc).isoformat(timespec='seconds')} "
         f"(Python {platform.python_version()}). Every number below comes from the current code; rerun the command after "
         "any change. The model is not tuned to the report's numbers (docs/MODEL.md).", "",
         "Scenario: the `paper` pulse (48 g, 54 ms, 41.7 ft/s), no equipment, default model (leg `coupled`). "
         "Peak lumbar load in lbf (N in brackets); `/IARV` is the peak over the occupant's limit (Table 4); "
         "`50M /FAA` is the 50M peak over the FAA's 1500 lbf (14 CFR 27.562(c)(7)); HIT marks an end-stop hit. "
         "The delivered MR force never exceeds 15 kN (yield plus viscous; docs/MODEL.md section 5).",
         "", "| controller | " + " | ".join(f"{o} peak | {o} /IARV" for o in occ) + " | 50M /FAA |",
         "|---|" + "---|---|" * len(occ) + "---|"]
    faa_lbf = 1500.0
    L.append("| report: passive (fig. 9-11) | " + " | ".join(
        f"{REPORT_LBF[o]['passive']:.0f} | {REPORT_LBF[o]['passive'] / REPORT_LBF[o]['iarv']:.2f}" for o in occ)
        + f" | {REPORT_LBF['50M']['passive'] / faa_lbf:.2f} |")
    L.append("| report: MREA with control | " + " | ".join(
        f"{REPORT_LBF[o]['mrea']:.0f} | {REPORT_LBF[o]['mrea'] / REPORT_LBF[o]['iarv']:.2f}" for o in occ)
        + f" | {REPORT_LBF['50M']['mrea'] / faa_lbf:.2f} |")
    L.append("| IARV (Table 4) | " + " | ".join(f"{REPORT_LBF[o]['iarv']:.0f} | 1.00" for o in occ) + " | - |")
    for name, recs in rows.items():
        by = {r["occupant"]: r for r in recs}
        cells = []
        for o in occ:
            r = by[o]
            hit = " HIT" if r["end_stop_hit"] else ""
            cells.append(f"{r['peak_lumbar_N'] / LBF:.0f} ({r['peak_lumbar_N']:.0f}){hit} | {r['lumbar_iarv_ratio']:.2f}")
        L.append(f"| {name} | " + " | ".join(cells) + f" | {by['50M']['peak_lumbar_N'] / LBF / faa_lbf:.2f} |")
    for name, why in missing.items():
        L.append(f"| {name} | not available: {why} |" + " |" * (2 * len(occ)))
    L += ["", "## What reproduces and what does not", ""]
    if "passive" in rows:
        by = {r["occupant"]: r for r in rows["passive"]}
        errs = [by[o]["peak_lumbar_N"] / LBF / REPORT_LBF[o]["passive"] - 1 for o in occ]
        L.append(f"- **Passive seat.** Our peaks differ from the report's by {', '.join(_fmt_pct(e) for e in errs)} "
                 f"(5F, 50M, 95M). " + ("They are all lower: " if all(e < 0 for e in errs) else "")
                 + "the report's Table 2 leaves the leg's coupling open, and docs/VALIDATION.md shows that with a "
                 "physiological leg (the default) the passive peaks fall below the report's, while Table 2's joint "
                 "damping raises them at the price of a multi-kN strut. Which occupants exceed IARV: "
                 + (", ".join(o for o in occ if by[o]["lumbar_iarv_ratio"] > 1) or "none")
                 + " (report: all three).")
    safe = [name for name, recs in rows.items() if all(r["lumbar_iarv_ratio"] < 1 and not r["end_stop_hit"] for r in recs)]
    L.append(f"- **The report's claim that a controlled MREA keeps all three presets under IARV.** In this model it holds "
             f"for: {', '.join(safe) if safe else 'no controller tried'}. "
             "The report's MREA peaks sit just under each IARV (ratios 0.99-1.00), which is what a controller that "
             "uses the whole stroke achieves; compare `constant-ideal` and `oracle` above.")
    paper_names = [n for n in rows if n.startswith("skyhook-paper")]
    if paper_names:
        def rank(n, o):
            r = {x["occupant"]: x for x in rows[n]}[o]
            return (r["end_stop_hit"], r["peak_lumbar_N"])   # readings without an end-stop hit first
        best = {o: min(paper_names, key=lambda n: rank(n, o)) for o in occ}
        under = [n for n in paper_names if all(r["lumbar_iarv_ratio"] < 1 and not r["end_stop_hit"] for r in rows[n])]
        L.append("- **The skyhook law of eq. 3 with the Table 3 gains.** In none of its readings does it reproduce the "
                 "report's MREA numbers here" if not under else
                 f"- **The skyhook law of eq. 3 with the Table 3 gains.** Readings that keep all three under IARV: {', '.join(under)}")
        printed = {r["occupant"]: r for r in rows.get("skyhook-paper", [])}
        if printed:
            L[-1] += (". Best reading per preset (lowest peak without an end-stop hit, if any): "
                      + ", ".join(f"{o}: {best[o]}" for o in occ)
                      + ". As printed, the largest damper force delivered is "
                      + ", ".join(f"{o} {printed[o]['ea_force_max_N'] / 1000:.1f} kN" for o in occ)
                      + " (the delivered force, yield plus viscous, is held within 15 kN), "
                      "and the low G2 gains leave the seat nearly free in the other stroke region. The report gives "
                      "neither the MR device model, nor the signals' filtering, nor the co-simulation step; any of "
                      "them could explain the difference.")
    if "skyhook-tuned" in rows:
        by = {r["occupant"]: r for r in rows["skyhook-tuned"]}
        import json as _json

        from crashseat_env.baselines.skyhook import TUNED_GAINS_FILE
        tuned = _json.loads(TUNED_GAINS_FILE.read_text())
        L.append(f"- **Re-tuned skyhook** (eq. 3 with gains and reading searched on this model by "
                 f"`python -m crashseat_env.baselines.tune_skyhook`; stored reading: form `{tuned.get('form')}`, d_seat "
                 f"`{tuned.get('d_seat')}`): peaks / IARV "
                 + ", ".join(f"{o} {by[o]['lumbar_iarv_ratio']:.2f}" for o in occ) + ".")
    if "oracle" in rows and "constant-ideal" in rows:
        o_by = {r["occupant"]: r for r in rows["oracle"]}
        c_by = {r["occupant"]: r for r in rows["constant-ideal"]}
        L.append("- **The bound.** The oracle (optimised force history, full knowledge) reaches "
                 + ", ".join(f"{o} {o_by[o]['peak_lumbar_N'] / LBF:.0f} lbf" for o in occ)
                 + "; the constant-ideal force " + ", ".join(f"{o} {c_by[o]['peak_lumbar_N'] / LBF:.0f} lbf" for o in occ)
                 + ". The oracle is the best force history its optimiser found (a local optimum over a "
                 "piecewise-linear schedule, docs/MODEL.md section 11), so it bounds what the other controllers "
                 "reach here; a controller beating it would show that the optimiser missed a better history.")
    L += ["", "## Figures", ""]
    L += [f"![{p.stem}]({p.as_posix()})" for p in figures]
    L.append("")
    return "\n".join(L)
