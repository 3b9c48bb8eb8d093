"""Shared helpers of the env tests (tests/test_env_*.py)."""
from __future__ import annotations

import numpy as np

from crashseat_env.envs.env import CrashSeatEnv, CrashSeatVectorEnv

SUMMARY_KEYS = ("peak_lumbar_N", "iarv_N", "lumbar_iarv_ratio", "stroke_max_m", "end_stop_hit",
                "end_stop_impact_mps", "dri_seat", "dri_pelvis", "energy_absorbed_J")
TERM_KEYS = ("reward_peak", "reward_iarv", "reward_end_stop")
SHORT = 0.05  # s: an episode prefix long enough to cover the impact onset


def unwrap_vec(venv):
    while not isinstance(venv, CrashSeatVectorEnv) and hasattr(venv, "env"):
        venv = venv.env
    return venv


def run_single(env, actions, seed=None, options=None):
    """Reset ``env`` and apply ``actions`` until the episode ends; return the per-step records."""
    obs0, info0 = env.reset(seed=seed, options=options)
    rec = {"obs": [obs0], "rew": [], "term": [], "trunc": [], "info": [info0]}
    for a in actions:
        obs, r, te, tr, info = env.step(a)
        rec["obs"].append(obs)
        rec["rew"].append(r)
        rec["term"].append(te)
        rec["trunc"].append(tr)
        rec["info"].append(info)
        if te or tr:
            break
    return rec


def run_constant(action, n_max=400, **kw):
    env = CrashSeatEnv(**kw)
    return env, run_single(env, [np.array([action], dtype=np.float32)] * n_max, seed=0)


def assert_trajectories_equal(a, b):
    assert len(a["obs"]) == len(b["obs"])
    for x, y in zip(a["obs"], b["obs"]):
        np.testing.assert_array_equal(x, y)
    assert a["rew"] == b["rew"]
    assert a["term"] == b["term"]
    assert a["trunc"] == b["trunc"]


def _stack(v, mask):
    """Masked entries of an info value as one array (object arrays of arrays are stacked)."""
    v = np.asarray(v)
    sel = v[mask]
    if v.dtype == object:
        return np.stack([np.asarray(x) for x in sel]) if len(sel) else sel
    return sel


def assert_infos_match(native: dict, sync: dict, where: str):
    """Keys present in both: masks equal and values equal where the mask is set (recursing into dicts)."""
    common = sorted(k for k in native if not k.startswith("_") and k in sync)
    for k in common:
        a, b = native[k], sync[k]
        assert ("_" + k) in native and ("_" + k) in sync, f"{where}: no mask for {k!r}"
        ma, mb = np.asarray(native["_" + k]), np.asarray(sync["_" + k])
        np.testing.assert_array_equal(ma, mb, err_msg=f"{where}: mask _{k} (native vs SyncVectorEnv)")
        if isinstance(a, dict) or isinstance(b, dict):
            assert isinstance(a, dict) and isinstance(b, dict), f"{where}: {k!r} is a dict in only one"
            assert_infos_match(a, b, f"{where}.{k}")
            continue
        va, vb = _stack(a, ma), _stack(b, mb)
        assert va.shape == vb.shape, f"{where}: {k!r} shapes {va.shape} vs {vb.shape}"
        np.testing.assert_array_equal(va, vb.astype(va.dtype), err_msg=f"{where}: info {k!r}")
