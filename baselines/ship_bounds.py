"""The oracle bounds the package ships: ``python -m crashseat_env.baselines.ship_bounds``.

This module owns the package data in ``baselines/oracle_bounds/`` (installed as
``crashseat_env/baselines/oracle_bounds/``): the oracle's cache entries -- the very documents of the user's
cache, :mod:`crashseat_env.baselines.oracle`, as compact JSON -- of every scenario of the named suites of
:mod:`crashseat_env.evaluation.suites` (``default`` and ``held-out``) under both conditions (``nominal``; ``robust``,
whose MR lag is part of the scenario the oracle solves, so its bounds are the lag-aware ones), solved with the default
:class:`~crashseat_env.baselines.oracle.OracleSettings` on the systems
:func:`crashseat_env.evaluation.evaluate.run_policy`
builds, as ``crashseat score`` and ``crashseat evaluate`` play them; and :data:`INDEX`, which names the physics
fingerprint, the oracle settings, ``dt``, the suites' digest and every entry.

:func:`~crashseat_env.baselines.oracle.solve_cached` reads an entry on a plain miss in the user's cache, by the
same key (scenario, settings, ``dt`` and physics fingerprint), content digest and re-simulation as a cached
one, and never writes to this folder, so a fresh install evaluates and scores the suites without solving a
bound.  A physics, method or default-settings change makes the entries misses: those scenarios are solved into
the user's cache with a one-line note (:func:`~crashseat_env.baselines.oracle.note_unshipped`), and
``tests/test_shipped_bounds.py`` fails (:func:`stale`) until this command makes the entries again.  ``--check``
says whether they match, solving nothing.
"""
from __future__ import annotations

import argparse
import json
import sys
import tempfile
import time
from pathlib import Path

import numpy as np

from crashseat_env.common.io import atomic_write_text

from . import oracle as orc
from .base import Policy

#: The index of the shipped entries, beside them, and the command that makes them (named by the note, ``--check``
#: and the tests).
INDEX = orc.SHIPPED_INDEX
COMMAND = orc.SHIPPED_COMMAND


class _Rows(Policy):
    """Keeps the systems run_policy hands a scenario-aware policy (what the oracle solves); commands nothing."""

    name = "ship-bounds-rows"
    absorber = "mrea"
    uses_scenario = True

    def reset(self, scenario) -> None:
        self.rows, self.dt = scenario.params, float(scenario.dt)

    def act(self, obs, scenario):
        return np.zeros(obs.shape[0])


class _Solver(orc.Oracle):
    """The registry's oracle solving into its own folder only (no shipped entries read), keeping its systems."""

    def reset(self, scenario) -> None:
        self.rows, self.dt = scenario.params, float(scenario.dt)
        super().reset(scenario)


def _labels(sname: str, cname: str, records: list[dict]) -> list[str]:
    return [f"{sname}/{cname} {r['occupant']}, {r['pulse']}, {r['equipment_kg']:g} kg" for r in records]


def start_gains(results: list[dict], labels: list[str]) -> str:
    """One line on what the oracle's multi-start gained on these results: how many scenarios each start shape won,
    and the mean and largest fall of the bound against the constant-ideal start alone."""
    wins, gains = {}, []
    for res, label in zip(results, labels):
        wins[res.get("start", "?")] = wins.get(res.get("start", "?"), 0) + 1
        alone = (res.get("start_peaks_N") or {}).get("constant-ideal")
        if res["feasible"] and alone:
            gains.append((1.0 - res["peak_lumbar_N"] / alone, label))
    line = "starts won: " + ", ".join(f"{k} {v}" for k, v in sorted(wins.items()))
    if gains:
        top = max(gains)
        line += (f"; bound below the constant-ideal start alone by {100 * np.mean([g for g, _ in gains]):.2f} % on "
                 f"mean, at most {100 * top[0]:.2f} % ({top[1]})")
    return line


def generate(out_dir=orc.SHIPPED_DIR, progress: bool = False, log=print, workers: int = 1) -> dict:
    """Solve every named suite under every condition (in ``workers`` processes: the same bounds) and replace the
    entries in ``out_dir`` with them; returns the index written."""
    from crashseat_env.evaluation import suites as sv
    from crashseat_env.evaluation.evaluate import run_policy

    settings = orc.OracleSettings()
    out_dir = Path(out_dir)
    t_all = time.perf_counter()
    entries = {}
    with tempfile.TemporaryDirectory(prefix="crashseat-bounds-") as tmp:
        for cname in sv.CONDITIONS:
            for sname in sv.SUITE_NAMES:
                t0 = time.perf_counter()
                pol = _Solver(cache_dir=tmp, progress=progress, settings=settings, shipped_dir=None, workers=workers)
                records = run_policy(pol, sv.suite(sname), env_kwargs=sv.condition(cname) or None)["records"]
                for i, (rec, res) in enumerate(zip(records, pol.results)):
                    row = pol.rows.select([i])
                    name = orc.cache_path(tmp, row, settings, pol.dt).name
                    if name in entries:
                        raise RuntimeError(f"{_labels(sname, cname, [rec])[0]} is the same scenario as "
                                           f"{entries[name]['suite']}/{entries[name]['condition']}: the index "
                                           "keeps one suite and condition an entry")
                    entries[name] = {"suite": sname, "condition": cname, "occupant": rec["occupant"],
                                     "pulse": rec["pulse"], "equipment_kg": rec["equipment_kg"],
                                     "scenario_sha256": orc.scenario_digest(row),
                                     "peak_lumbar_N": res["peak_lumbar_N"], "feasible": res["feasible"]}
                log(f"ship_bounds: {sname} / {cname}: {len(records)} scenarios, "
                    f"{sum(not r['from_cache'] for r in pol.results)} solved, {time.perf_counter() - t0:.1f} s")
                log("ship_bounds:   " + start_gains(pol.results, _labels(sname, cname, records)))
        out_dir.mkdir(parents=True, exist_ok=True)
        for old in out_dir.glob("oracle_*.json"):
            if old.name not in entries:
                old.unlink()
        for name in sorted(entries):
            # compact JSON: the same document (and content digest) as the user's cache file, without the indent
            doc = json.loads((Path(tmp) / name).read_text())
            atomic_write_text(out_dir / name, json.dumps(doc, separators=(",", ":")) + "\n")
    index = {"about": "oracle bounds of the named suites (crashseat_env.evaluation.suites), read by oracle.solve_cached "
                      "on a miss in the user's cache; made by " + COMMAND,
             "physics_fingerprint": orc.physics_fingerprint(), "settings": settings.as_dict(),
             "method_version": orc.METHOD_VERSION, "dt": orc.played_dt(), "suite_sha256": sv.suite_digest(),
             "suite_version": sv.suite_version(), "entries": entries}
    atomic_write_text(out_dir / INDEX, json.dumps(index, indent=1, sort_keys=True) + "\n")
    log(f"ship_bounds: {len(entries)} entries in {out_dir} ({time.perf_counter() - t_all:.0f} s)")
    return index


def stale(shipped_dir=orc.SHIPPED_DIR) -> list[str]:
    """Why the entries in ``shipped_dir`` do not serve the named suites under both conditions with this physics
    and the default oracle settings (one reason a line; empty when they do).  Every scenario's entry is looked
    up, checked and re-simulated as :func:`~crashseat_env.baselines.oracle.solve_cached` would; nothing is
    solved."""
    from crashseat_env.evaluation import suites as sv
    from crashseat_env.evaluation.evaluate import run_policy

    shipped_dir = Path(shipped_dir)
    settings = orc.OracleSettings()
    try:
        index = json.loads((shipped_dir / INDEX).read_text())
        listed = set(index["entries"])
    except (OSError, ValueError, KeyError, TypeError) as exc:
        return [f"no readable {INDEX} in {str(shipped_dir)!r} ({type(exc).__name__})"]
    why = []
    if index.get("physics_fingerprint") != orc.physics_fingerprint():
        why.append(f"made for physics {str(index.get('physics_fingerprint'))[:12]}, "
                   f"this is {orc.physics_fingerprint()[:12]}")
    if index.get("settings") != settings.as_dict():
        why.append("made with other oracle settings than the defaults")
    if index.get("method_version") != orc.METHOD_VERSION or index.get("dt") != orc.played_dt():
        why.append("made with another oracle method version or dt")
    if index.get("suite_sha256") != sv.suite_digest():
        why.append("made for other suite contents")
    missing, used, total = [], set(), 0
    for cname in sv.CONDITIONS:
        for sname in sv.SUITE_NAMES:
            rows = _Rows()
            records = run_policy(rows, sv.suite(sname), env_kwargs=sv.condition(cname) or None)["records"]
            params = orc._as_mrea(rows.rows)
            labels = _labels(sname, cname, records)
            found, docs = [], []
            for i in range(params.n):
                row = params.select([i])
                path = orc.cache_path(shipped_dir, row, settings, rows.dt)
                used.add(path.name)
                doc, reason = orc._load_cached(path, orc.cache_key(row, settings, rows.dt), settings)
                if reason is not None:
                    why.append(f"{path.name} ({labels[i]}): {reason}")
                elif doc is None:
                    missing.append(labels[i])
                else:
                    found.append(i)
                    docs.append(doc)
            for i, reason in zip(found, orc.verify_cached(params.select(found), docs, settings, rows.dt)):
                if reason is not None:
                    why.append(f"{labels[i]}: {reason}")
            total += params.n
    if missing:
        why.append(f"{len(missing)} of {total} scenarios have no entry for this physics, settings and dt "
                   f"(the first: {missing[0]})")
    files = {p.name for p in shipped_dir.glob("oracle_*.json")}
    if files - used or listed != used:
        why.append(f"{len(files - used)} files and {len(listed ^ used)} index entries that no scenario uses or "
                   "that the index misses")
    return why


def main(argv=None) -> int:
    ap = argparse.ArgumentParser(prog=COMMAND, description="Solve the oracle bounds of the named suites (default "
                                 "and held-out, conditions nominal and robust) into the package data, or --check "
                                 "that the shipped ones match this physics and the oracle settings.")
    ap.add_argument("--out", default=str(orc.SHIPPED_DIR),
                    help="folder of the entries (default: the package's, %(default)s)")
    ap.add_argument("--check", action="store_true", help="solve nothing: exit 1, with the reasons, when the "
                    "entries do not match this physics, the oracle settings and the suites")
    ap.add_argument("--progress", action="store_true", help="the oracle's progress bars")
    ap.add_argument("--workers", type=int, default=1, metavar="N",
                    help="processes that solve the bounds (default 1; the bounds do not depend on it)")
    args = ap.parse_args(argv)
    if args.workers < 1:
        ap.error(f"--workers must be a positive integer, got {args.workers}")
    if args.check:
        why = stale(args.out)
        for line in why:
            print(f"stale: {line}", file=sys.stderr)
        if why:
            print(f"{COMMAND} makes them again", file=sys.stderr)
        else:
            print(f"the oracle bounds in {args.out} match this physics ({orc.physics_fingerprint()[:12]})")
        return 1 if why else 0
    generate(args.out, progress=args.progress, workers=args.workers)
    return 0


if __name__ == "__main__":
    sys.exit(main())
