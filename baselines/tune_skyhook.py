"""Re-tune the eq. 3 skyhook law's gains on this project's model: ``python -m crashseat_env.baselines.tune_skyhook``.

For every occupant preset separately the search minimises the peak lumbar
load on the ``paper`` pulse (no equipment) subject to no end-stop hit, over
the law's parameters G1, G2 (N/(m/s)) and d_L (m), for each reading of the
law (``form`` x ``d_seat``, see :mod:`crashseat_env.baselines.skyhook`).  The result is
written to ``baselines/skyhook_tuned.json``, which
:func:`crashseat_env.baselines.skyhook.skyhook_tuned` loads as the ``skyhook-tuned``
baseline.

The search is deterministic (no random numbers), and every stage plays many
candidates at once: one :func:`crashseat_env.evaluation.evaluate.run_policy` batch holds
N copies of each preset's scenario, and :class:`BatchedSkyhook` (the law of
:class:`~crashseat_env.baselines.skyhook.Skyhook`, with per-system gains taken from the
candidate list instead of interpolated from the seat-pan weight) drives them.

1. Coarse grid: G1, G2 log-spaced over [10, 1e5] N/(m/s), d_L linear over
   [0.05, 0.381] m, plus Table 3's gains; one batch per reading.
2. Refinement: around each of the best few feasible coarse points (each
   more than ``start_separation`` coarse steps from the better ones, so that
   they lie in different basins) a small grid in (log G1, log G2, d_L) whose
   half-width starts at one coarse step and halves every iteration; each
   start moves to its grid's best feasible point (the centre is in the grid,
   so a start never gets worse).
3. Reading: the one with the lowest mean peak/IARV over the presets among
   those where every preset has a feasible candidate no worse than
   ``skyhook-paper`` (eq. 3 as printed with Table 3's gains).  Ties keep the
   earlier reading, the default (printed, stroke) first.
4. Check: the stored gains are played by the real ``Skyhook`` (which
   interpolates the gains from the observed seat-pan weight); the numbers in
   the JSON are that run's.  If that run hits the end stop (the interpolation
   of a float32 observation can differ from the preset gains by ~1e-7), the
   next best candidate is tried.

``--quick`` runs a smaller grid and fewer iterations (seconds; for tests).
"""
from __future__ import annotations

import argparse
import json
import sys
import time
from pathlib import Path

import numpy as np

from crashseat_env.evaluation.evaluate import run_policy
from crashseat_env.common.io import atomic_write_text
from crashseat_env.physics.params import IARV_N, PRESET_NAMES, SKYHOOK_TABLE3, STROKE_LIMIT_M

from .base import Passive
from .skyhook import D_SEAT_READINGS, FORMS, TUNED_GAINS_FILE, Skyhook, skyhook_paper

PULSE = "paper"
EQUIPMENT_KG = 0.0
G_RANGE = (1.0e1, 1.0e5)
D_L_RANGE = (0.05, STROKE_LIMIT_M)
DEFAULT_READING = ("printed", "stroke")
#: Readings in the order tried; the default first so that it wins ties.
READINGS = (DEFAULT_READING,) + tuple((f, d) for f in FORMS for d in D_SEAT_READINGS if (f, d) != DEFAULT_READING)

FULL = {"coarse_g_points": 17, "coarse_d_L_points": 9, "starts": 4, "start_separation": 2.0, "refine_points": 7,
        "refine_iterations": 8}
QUICK = {"coarse_g_points": 7, "coarse_d_L_points": 4, "starts": 1, "start_separation": 2.0, "refine_points": 5,
         "refine_iterations": 2}
KEYS = ("G1", "G2", "d_L")


class BatchedSkyhook(Skyhook):
    """The law of :class:`Skyhook` with system ``i`` using gains ``G1[i], G2[i], d_L[i]`` (the candidates)."""

    def __init__(self, G1, G2, d_L, form: str = "printed", d_seat: str = "stroke"):
        super().__init__(SKYHOOK_TABLE3, form=form, d_seat=d_seat, name="skyhook-candidates")
        self.candidates = {"G1": np.asarray(G1, dtype=np.float64), "G2": np.asarray(G2, dtype=np.float64),
                           "d_L": np.asarray(d_L, dtype=np.float64)}

    def _interp(self, weight_N, key):
        c = self.candidates[key]
        if c.shape != np.shape(weight_N):
            raise ValueError(f"{c.shape[0]} candidates for a batch of {np.shape(weight_N)[0]} systems")
        return c


def scenario(preset: str) -> dict:
    return {"occupant": preset, "pulse": PULSE, "equipment_kg": EQUIPMENT_KG}


def evaluate_candidates(cands: dict, reading: tuple) -> dict:
    """Play every preset's candidates (``cands[preset]`` = (M, 3) array of G1, G2, d_L) in one batch.

    Returns ``{preset: (peak_N (M,), stroke_max_m (M,), hit (M,))}``.
    """
    order = [p for p in PRESET_NAMES if len(cands.get(p, ())) > 0]
    if not order:
        return {}
    x = np.concatenate([cands[p] for p in order])
    scen = [scenario(p) for p in order for _ in range(len(cands[p]))]
    recs = run_policy(BatchedSkyhook(x[:, 0], x[:, 1], x[:, 2], form=reading[0], d_seat=reading[1]), scen)["records"]
    out, k = {}, 0
    for p in order:
        r = recs[k:k + len(cands[p])]
        k += len(cands[p])
        out[p] = (np.array([q["peak_lumbar_N"] for q in r]), np.array([q["stroke_max_m"] for q in r]),
                  np.array([q["end_stop_hit"] for q in r], dtype=bool))
    return out


def _to_u(x):
    """(M, 3) gains -> search coordinates (log10 G1, log10 G2, d_L)."""
    return np.column_stack([np.log10(x[:, 0]), np.log10(x[:, 1]), x[:, 2]])


def _from_u(u):
    return np.column_stack([10.0 ** u[:, 0], 10.0 ** u[:, 1], u[:, 2]])


class Archive:
    """Every candidate evaluated for one preset and reading, for ranking and the fallback of the final check."""

    def __init__(self):
        self.x, self.peak, self.stroke, self.hit = [], [], [], []

    def add(self, x, res):
        self.x.append(x)
        self.peak.append(res[0])
        self.stroke.append(res[1])
        self.hit.append(res[2])

    def ranked(self):
        """Feasible candidates (gains (K, 3), peak (K,)) best first, duplicates removed; stable order."""
        x, peak, hit = np.concatenate(self.x), np.concatenate(self.peak), np.concatenate(self.hit)
        keep = ~hit
        x, peak = x[keep], peak[keep]
        order = np.argsort(peak, kind="stable")
        x, peak = x[order], peak[order]
        _, first = np.unique(x, axis=0, return_index=True)
        first = np.sort(first)
        return x[first], peak[first]


def distinct_starts(u, step, k, sep):
    """The first ``k`` rows of ``u`` (ranked best first) that lie more than two coarse steps apart from every
    row already taken (in some coordinate), so that the refinement starts in different basins."""
    taken = []
    for row in u:
        if all(np.any(np.abs(row - t) > sep * step + 1e-12) for t in taken):
            taken.append(row)
            if len(taken) == k:
                break
    return np.array(taken).reshape(-1, 3)


def search_reading(reading: tuple, s: dict, log=print) -> dict:
    """Coarse grid then zooming grids for every preset under one reading; returns ``{preset: Archive}``."""
    g = np.logspace(np.log10(G_RANGE[0]), np.log10(G_RANGE[1]), s["coarse_g_points"])
    dl = np.linspace(D_L_RANGE[0], D_L_RANGE[1], s["coarse_d_L_points"])
    grid = np.array(np.meshgrid(g, g, dl, indexing="ij")).reshape(3, -1).T
    archives = {p: Archive() for p in PRESET_NAMES}
    cands = {p: np.vstack([grid, [[SKYHOOK_TABLE3[p][k] for k in KEYS]]]) for p in PRESET_NAMES}
    for p, res in evaluate_candidates(cands, reading).items():
        archives[p].add(cands[p], res)
    # refinement: half-widths start at one coarse step and halve each iteration
    lo = np.array([np.log10(G_RANGE[0]), np.log10(G_RANGE[0]), D_L_RANGE[0]])
    hi = np.array([np.log10(G_RANGE[1]), np.log10(G_RANGE[1]), D_L_RANGE[1]])
    h = np.array([np.diff(np.log10(g))[0], np.diff(np.log10(g))[0], np.diff(dl)[0]])
    offs = np.linspace(-1.0, 1.0, s["refine_points"])
    stencil = np.array(np.meshgrid(offs, offs, offs, indexing="ij")).reshape(3, -1).T
    centres = {p: distinct_starts(_to_u(archives[p].ranked()[0]), h, s["starts"], s["start_separation"])
               for p in PRESET_NAMES}
    for _ in range(s["refine_iterations"]):
        cands = {}
        for p in PRESET_NAMES:
            if len(centres[p]) == 0:
                continue
            u = np.clip((centres[p][:, None, :] + stencil[None] * h).reshape(-1, 3), lo, hi)
            cands[p] = _from_u(u)
        for p, res in evaluate_candidates(cands, reading).items():
            archives[p].add(cands[p], res)
            # each start moves to the best feasible point of its own stencil (or stays)
            m = len(stencil)
            peak = np.where(res[2], np.inf, res[0]).reshape(-1, m)
            u = _to_u(cands[p]).reshape(-1, m, 3)
            j = np.argmin(peak, axis=1)
            moved = np.isfinite(peak[np.arange(len(j)), j])
            centres[p] = np.where(moved[:, None], u[np.arange(len(j)), j], centres[p])
        h = h / 2.0
    best = {p: (archives[p].ranked()[1][:1].tolist() or [float("inf")])[0] for p in PRESET_NAMES}
    log(f"  {reading[0]:>8} / {reading[1]:<9} best peak lumbar: "
        + ", ".join(f"{p} {best[p]:.0f} N" for p in PRESET_NAMES))
    return archives


def play(policy) -> dict:
    """``{preset: record}`` of ``policy`` on the paper pulse, all presets in one batch."""
    recs = run_policy(policy, [scenario(p) for p in PRESET_NAMES])["records"]
    return {r["occupant"]: r for r in recs}


def tune(quick: bool = False, log=print) -> dict:
    """Run the search; returns the JSON payload (without ``command``)."""
    s = QUICK if quick else FULL
    paper = play(skyhook_paper())
    passive = play(Passive())
    summary, archives = {}, {}
    for reading in READINGS:
        archives[reading] = search_reading(reading, s, log=log)
        best = {}
        for p in PRESET_NAMES:
            x, peak = archives[reading][p].ranked()
            best[p] = (dict(zip(KEYS, (float(v) for v in x[0])), peak_lumbar_N=float(peak[0])) if len(x) else None)
        ok = all(b is not None and b["peak_lumbar_N"] <= paper[p]["peak_lumbar_N"] for p, b in best.items())
        score = float(np.mean([b["peak_lumbar_N"] / IARV_N[p] for p, b in best.items()])) if ok else None
        summary[f"{reading[0]}/{reading[1]}"] = {"form": reading[0], "d_seat": reading[1], "eligible": ok,
                                                 "mean_peak_over_iarv": score, "best": best}
    eligible = [r for r in READINGS if summary[f"{r[0]}/{r[1]}"]["eligible"]]
    if not eligible:
        raise RuntimeError("no reading of the skyhook law has a feasible candidate for every preset")
    form, d_seat = min(eligible, key=lambda r: summary[f"{r[0]}/{r[1]}"]["mean_peak_over_iarv"])
    ranked = {p: archives[(form, d_seat)][p].ranked()[0] for p in PRESET_NAMES}

    # final check with the real policy; fall back down a preset's ranking if the real run hits the end stop
    pick = {p: 0 for p in PRESET_NAMES}
    for _ in range(50):
        gains = {p: dict(zip(KEYS, (float(v) for v in ranked[p][pick[p]]))) for p in PRESET_NAMES}
        real = play(Skyhook(gains, form=form, d_seat=d_seat, name="skyhook-tuned"))
        bad = [p for p in PRESET_NAMES
               if real[p]["end_stop_hit"] or real[p]["peak_lumbar_N"] > paper[p]["peak_lumbar_N"]]
        if not bad:
            break
        for p in bad:
            if pick[p] + 1 >= len(ranked[p]):
                raise RuntimeError(f"no candidate for {p} passes the check with the real policy")
            pick[p] += 1
    else:
        raise RuntimeError("the final check with the real policy did not settle")
    per_preset = {p: {"peak_lumbar_N": real[p]["peak_lumbar_N"], "stroke_max_m": real[p]["stroke_max_m"],
                      "end_stop_hit": real[p]["end_stop_hit"], "iarv_N": IARV_N[p],
                      "lumbar_iarv_ratio": real[p]["peak_lumbar_N"] / IARV_N[p],
                      "paper_gains_peak_lumbar_N": paper[p]["peak_lumbar_N"],
                      "paper_gains_end_stop_hit": paper[p]["end_stop_hit"],
                      "passive_peak_lumbar_N": passive[p]["peak_lumbar_N"],
                      "passive_end_stop_hit": passive[p]["end_stop_hit"]}
                  for p in PRESET_NAMES}
    return {
        "gains": gains, "form": form, "d_seat": d_seat,
        "objective": (f"per preset: minimise peak lumbar load (N) on the '{PULSE}' pulse, equipment "
                      f"{EQUIPMENT_KG:g} kg, subject to no end-stop hit; reading (form, d_seat): lowest mean "
                      "peak/IARV over the presets among readings no worse than skyhook-paper for every preset"),
        "per_preset": per_preset,
        "search": {"quick": quick, "method": "coarse grid, then zooming grids (half-width halved per iteration) "
                   "around the best feasible coarse points; deterministic", **s,
                   "G_range_N_per_mps": list(G_RANGE), "G_spacing": "log", "d_L_range_m": list(D_L_RANGE),
                   "d_L_spacing": "linear", "extra_candidates": "Table 3 gains of the preset",
                   "refine_coordinates": ["log10 G1", "log10 G2", "d_L"],
                   "readings_tried": [f"{f}/{d}" for f, d in READINGS], "readings": summary,
                   "candidates_evaluated": int(sum(sum(len(x) for x in a[p].x) for a in archives.values()
                                                   for p in PRESET_NAMES)),
                   "fallbacks": pick},
    }


def write_json(payload: dict, out) -> Path:
    """Write ``payload`` to ``out`` atomically (:func:`crashseat_env.common.io.atomic_write_text`)."""
    atomic_write_text(out, json.dumps(payload, indent=2) + "\n")
    return Path(out)


def main(argv=None) -> int:
    ap = argparse.ArgumentParser(prog="python -m crashseat_env.baselines.tune_skyhook", description=__doc__.split("\n")[0])
    ap.add_argument("--out", default=str(TUNED_GAINS_FILE), help="JSON file to write (default: %(default)s)")
    ap.add_argument("--quick", action="store_true", help="small grid, few iterations (seconds; for tests)")
    args = ap.parse_args(argv)
    t0 = time.perf_counter()
    print(f"tuning skyhook gains on the '{PULSE}' pulse ({'quick' if args.quick else 'full'} search)")
    payload = tune(quick=args.quick)
    default_out = Path(args.out).resolve() == TUNED_GAINS_FILE.resolve()
    payload["command"] = ("python -m crashseat_env.baselines.tune_skyhook" + ("" if default_out else f" --out {args.out}")
                          + (" --quick" if args.quick else ""))
    out = write_json(payload, args.out)
    print(f"reading: form={payload['form']}, d_seat={payload['d_seat']}")
    for p, r in payload["per_preset"].items():
        g = payload["gains"][p]
        print(f"  {p:>3}: G1={g['G1']:.4g} G2={g['G2']:.4g} N/(m/s) d_L={g['d_L']:.4f} m  "
              f"peak {r['peak_lumbar_N']:.0f} N "
              f"(skyhook-paper {r['paper_gains_peak_lumbar_N']:.0f}, passive {r['passive_peak_lumbar_N']:.0f}, "
              f"IARV {r['iarv_N']:.0f}), stroke {1000 * r['stroke_max_m']:.1f} mm")
    print(f"wrote {out} in {time.perf_counter() - t0:.1f} s")
    return 0


if __name__ == "__main__":
    sys.exit(main())
