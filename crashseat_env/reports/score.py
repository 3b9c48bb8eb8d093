"""The project's benchmark score of a controller: ``crashseat score POLICY``.

This module owns the measurement of a controller on the named, versioned suites of
:mod:`crashseat_env.evaluation.suites`, beside the ``oracle`` bound (which knows the whole future pulse and the
occupant, what no causal controller can), the causal sensor-feedback laws of the field (the best of them named), the
model-predictive yardstick where it is installed, and the report's ``passive`` and ``skyhook-paper``; its table
and its JSON, which carry the identity of what was measured (:mod:`crashseat_env.reports.provenance`: the policy's
digest, the code, physics, oracle and suite digests, the date and the machine).  A causal score more than the
oracle's stated tolerance below the bound is refused (:func:`crashseat_env.evaluation.evaluate.check_bound`); a policy
that reads the scenario is marked non-causal.  ``crashseat results``
(docs/RESULTS.md) is built on :func:`measure`.
"""
from __future__ import annotations

import math

import numpy as np

#: Measured beside every scored policy (the causal laws of baselines.SENSOR_FEEDBACK are added to these).
REFERENCE_POLICIES = ("passive", "skyhook-paper")
#: The model-predictive yardstick, measured where the baselines provide it.
MPC_POLICY = "mpc"


def yardsticks() -> tuple[str, ...]:
    """The causal yardsticks measured beside a policy: the sensor-feedback laws, then the MPC if present."""
    from crashseat_env.baselines import POLICY_NAMES, SENSOR_FEEDBACK

    return tuple(SENSOR_FEEDBACK) + ((MPC_POLICY,) if MPC_POLICY in POLICY_NAMES else ())


def measure(policy_spec, policies=(), env_kwargs=None, suites=None) -> dict:
    """Every policy on every suite (default: all) beside the reference policies, the yardsticks and the oracle,
    under ``env_kwargs`` (e.g. noise and lag).  Returns ``{suite: {"records": [...], "summary": [...]}}``;
    each record carries ``oracle_ratio``, its peak over the oracle's on the same scenario."""
    from crashseat_env.evaluation import evaluate as ev
    from crashseat_env.evaluation import suites as sv
    from crashseat_env.agents.registry import resolve_policy
    from crashseat_env.baselines.oracle import BOUND_TOLERANCE

    out = {}
    names = tuple(dict.fromkeys((policy_spec,) + tuple(policies) + REFERENCE_POLICIES + yardsticks()))
    for sname in (suites or sv.SUITE_NAMES):
        grid = sv.suite(sname)
        recs = []
        for name in names:          # the scored policy first: a failing one stops before the oracle's solves
            rows = ev.run_policy(resolve_policy(name), grid, env_kwargs=env_kwargs)["records"]
            for r in rows:
                r["policy"] = name
            recs += rows
        oracle = ev.run_policy(resolve_policy("oracle"), grid, env_kwargs=env_kwargs)["records"]
        for o in oracle:                  # the bound against itself
            o["policy"] = "oracle"
            o["oracle_peak_lumbar_N"] = o["peak_lumbar_N"]
            o["oracle_ratio"] = 1.0
            o["oracle_under_iarv"] = o["lumbar_iarv_ratio"] < 1 and not o["end_stop_hit"]
        for r, o in zip(recs, oracle * len(names)):
            r["oracle_peak_lumbar_N"] = o["peak_lumbar_N"]
            r["oracle_ratio"] = r["peak_lumbar_N"] / o["peak_lumbar_N"]
            r["oracle_under_iarv"] = o["lumbar_iarv_ratio"] < 1 and not o["end_stop_hit"]
        ev.check_bound(recs, BOUND_TOLERANCE)
        out[sname] = {"records": recs + oracle, "summary": ev.summarise(recs)}
    return out


def metrics(records: list[dict]) -> dict:
    """Mean and worst peak over the oracle and over the IARV, and end-stop hits, of a policy's records."""
    ratio = np.array([r.get("oracle_ratio", math.nan) for r in records], dtype=float)
    iarv = np.array([r["lumbar_iarv_ratio"] for r in records], dtype=float)
    return {"scenarios": len(records), "causal": all(r.get("causal", True) for r in records),
            "mean_peak_over_oracle": float(ratio.mean()) if records else math.nan,
            "worst_peak_over_oracle": float(ratio.max()) if records else math.nan,
            "mean_peak_over_iarv": float(iarv.mean()) if records else math.nan,
            "worst_peak_over_iarv": float(iarv.max()) if records else math.nan,
            "end_stop_hits": int(sum(bool(r["end_stop_hit"]) for r in records))}


def best_sensor_feedback(data: dict) -> tuple[str, float]:
    """The causal sensor-feedback law with the lowest mean peak / oracle over every suite in ``data``."""
    from crashseat_env.baselines import SENSOR_FEEDBACK

    means = {}
    for name in SENSOR_FEEDBACK:
        recs = [r for d in data.values() for r in d["records"] if r["policy"] == name]
        if recs:
            means[name] = float(np.mean([r["oracle_ratio"] for r in recs]))
    best = min(means, key=means.get)
    return best, means[best]


def score(policy_spec, conditions=("nominal", "robust"), suites=None) -> dict:
    """The score of ``policy_spec`` (a name, model path or ``file.py:function``) as plain data: per condition,
    per suite and over all suites together, the metrics of the policy, the best sensor-feedback law, the MPC
    (where present), the reference policies and the oracle."""
    from crashseat_env import ENV_ID, __version__
    from crashseat_env.evaluation import suites as sv
    from crashseat_env.agents.registry import resolve_policy
    from .provenance import identity

    suites = tuple(suites or sv.SUITE_NAMES)
    for s in suites:
        sv.suite(s)                       # an unknown suite is an error before anything runs
    resolve_policy(policy_spec)           # so is an unknown policy (the oracle's solves come first otherwise)
    env_conditions = {c: sv.condition(c) for c in conditions}
    payload = {"command": "score", "policy": str(policy_spec), "package_version": __version__, "env_id": ENV_ID,
               "suite_version": sv.suite_version(), "suites": list(suites), "conditions": {}}
    bounds = {}
    for cname, env_kwargs in env_conditions.items():
        data = measure(policy_spec, env_kwargs=env_kwargs or None, suites=suites)
        payload["conditions"][cname] = condition_block(data, policy_spec, env_kwargs)
        for sname, d in data.items():
            bounds[f"{cname}/{sname}"] = [r["peak_lumbar_N"] for r in d["records"] if r["policy"] == "oracle"]
    payload["identity"] = identity("score", [policy_spec], bounds=bounds)
    return payload


def condition_block(data: dict, policy_spec, env_kwargs: dict) -> dict:
    """One condition's part of a score from the records of :func:`measure`."""
    best, _ = best_sensor_feedback(data)
    shown = tuple(dict.fromkeys((str(policy_spec), best) + yardsticks() + REFERENCE_POLICIES + ("oracle",)))
    per_suite = {s: {p: metrics([r for r in d["records"] if r["policy"] == p]) for p in shown}
                 for s, d in data.items()}
    every = {p: metrics([r for d in data.values() for r in d["records"] if r["policy"] == p]) for p in shown}
    return {"env_kwargs": dict(env_kwargs or {}), "best_sensor_feedback": best, "suites": per_suite,
            "all_suites": every}


def format_score(payload: dict) -> str:
    """The score as a text table: one block per condition, one row per (policy, suite)."""
    from crashseat_env.evaluation.evaluate import NON_CAUSAL_MARK, NON_CAUSAL_NOTE

    lines = [f"crashseat score of {payload['policy']}: suites v{payload['suite_version']} "
             f"({', '.join(payload['suites'])}), {payload['env_id']}, crashseat-env {payload['package_version']}"]
    w = max([28] + [len(p) + 2 for c in payload["conditions"].values() for p in c["all_suites"]])
    head = (f"{'policy':>{w}} {'suite':>10} {'n':>3} {'mean/oracle':>11} {'worst/oracle':>12} {'mean/IARV':>9} "
            f"{'hits':>4}")
    for cname, c in payload["conditions"].items():
        kw = ", ".join(f"{k}={v:g}" for k, v in c["env_kwargs"].items()) or "no noise, no lag"
        lines += ["", f"condition {cname} ({kw}); * the best sensor-feedback law: {c['best_sensor_feedback']}",
                  head, "-" * len(head)]
        for p, m in c["all_suites"].items():
            label = ("* " if p == c["best_sensor_feedback"] else "") + p + ("" if m["causal"] else NON_CAUSAL_MARK)
            rows = [(sname, row[p]) for sname, row in c["suites"].items()]
            if len(rows) > 1:
                rows.append(("all", m))
            for sname, r in rows:
                lines.append(f"{label:>{w}} {sname:>10} {r['scenarios']:>3d} {r['mean_peak_over_oracle']:>11.3f} "
                             f"{r['worst_peak_over_oracle']:>12.3f} {r['mean_peak_over_iarv']:>9.3f} "
                             f"{r['end_stop_hits']:>4d}")
                label = ""
    ident = payload.get("identity")
    if ident:
        git = ident.get("git")
        code = f"commit {git['commit'][:12]}{' (dirty)' if git['dirty'] else ''}" if git else \
            f"source {ident['source_sha256'][:12]}"
        lines += ["", NON_CAUSAL_NOTE,
                  f"measured {ident['date_utc']} on {code}, physics {ident['physics_fingerprint'][:12]}, "
                  f"suites {ident['suite_sha256'][:12]}; the policy's files: "
                  + (", ".join(f"{k} {v[:12]}" for pol in ident["policies"] for k, v in pol["files"].items())
                     or "none (defined by the package source)")]
    return "\n".join(lines)


def decision_cost(policy_spec, batch=(1, 24), decisions: int = 60, pulse: str = "paper") -> dict:
    """Wall-clock seconds of one decision (``act``) of a policy, per system, for each batch size in ``batch``:
    the mean over ``decisions`` decisions of a crash (the first, which may build internal models, left out)
    and the worst one.  Measured on this machine, so compare policies measured in one run."""
    import time

    from crashseat_env.agents.registry import resolve_policy
    from crashseat_env.envs.env import CrashSeatVectorEnv
    from crashseat_env.evaluation.policy import call_policy, call_reset, policy_view, readonly_params

    out = {}
    for n in batch:
        pol = resolve_policy(policy_spec)
        env = CrashSeatVectorEnv(n, occupant=[("5F", "50M", "95M")[i % 3] for i in range(n)], pulse=pulse,
                                 absorber=getattr(pol, "absorber", "mrea"), action_space="newtons",
                                 observe=getattr(pol, "observe", "basic"))
        obs, _ = env.reset(seed=0)
        shown = readonly_params(env.model.params) if getattr(pol, "uses_scenario", False) else None
        call_reset(pol, policy_view(pol, shown, env.time_s, env.dt))
        times = []
        for _ in range(decisions + 1):
            view = policy_view(pol, shown, env.time_s, env.dt)
            t0 = time.perf_counter()
            force = call_policy(pol, obs, view, n)
            times.append(time.perf_counter() - t0)
            obs, *_ = env.step(force.reshape(n, 1))
        t = np.array(times[1:])
        out[n] = {"mean_s_per_decision_per_system": float(t.mean() / n),
                  "worst_s_per_decision_per_system": float(t.max() / n), "control_step_s": float(env.dt)}
    return out
