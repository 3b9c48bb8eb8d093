"""mpc-ce (baselines/mpc_ce.py): registered, causal (scenario withheld; the future does not change the past),
identifies a default-grid crash, and (slow) plays one crash close to the oracle."""
import numpy as np
import pytest

from crashseat_env.baselines import POLICY_NAMES, SENSOR_FEEDBACK, get_policy
from crashseat_env.baselines.mpc_ce import MPCCE, identify
from crashseat_env.baselines.oracle import solve_batch
from crashseat_env.env import CrashSeatVectorEnv
from crashseat_env.evaluate import run_policy
from crashseat_env.params import PRESET_MASS_KG, make_params
from crashseat_env.pulses import G, Pulse, get_pulse

#: A planner cheap enough for the fast tests (the commands' causality does not depend on how well it plans).
CHEAP = dict(max_rounds=3, restarts=0)
DT = 1e-3


def _env(occupants, pulses, equipment):
    return CrashSeatVectorEnv(len(occupants), occupant=occupants, pulse=pulses, equipment_kg=equipment,
                              absorber="mrea", action_space="newtons", dt=DT)


def _commands(policy, env, steps):
    """Play ``policy`` through ``env`` with the scenario withheld (the clock only); its commands (steps, N)."""
    from crashseat_env.policy import policy_view
    obs, _ = env.reset(seed=0)
    policy.reset(policy_view(policy, None, env.time_s, env.dt))
    out = []
    for _ in range(steps):
        view = policy_view(policy, None, env.time_s, env.dt)
        cmd = policy.act(obs, view)
        out.append(cmd)
        obs, *_ = env.step(cmd[:, None])
    return np.array(out)


def test_registered_causal_and_not_a_sensor_feedback_law():
    pol = get_policy("mpc-ce")
    assert isinstance(pol, MPCCE) and pol.name == "mpc-ce" and "mpc-ce" in POLICY_NAMES
    assert not pol.uses_scenario and "mpc-ce" not in SENSOR_FEEDBACK
    with pytest.raises(ValueError, match="multiple of the planner's knot spacing"):
        MPCCE(identify_s=0.004)


def _far27_on_grid(change_at_s=None):
    """far27 (30 g, 30 ft/s) sampled on a 1 ms table; with ``change_at_s``, the same up to that time, then a
    steeper rise and a faster fall of the same velocity change (the latched sink rate is the same)."""
    tri = get_pulse("far27")
    a_peak, half = tri.peak_g * G, tri.duration_s / 2
    t = np.arange(0.0, tri.duration_s + DT, DT)
    acc = np.maximum(a_peak * (1.0 - np.abs(t - half) / half), 0.0)
    if change_at_s is not None:
        k = int(round(change_at_s / DT))
        a1 = acc[k]
        t_end = 0.05
        # area: rise to the change, then up to a2 over 12 ms, then down to 0 at t_end, = the same dv
        a2 = (tri.dv_mps - 0.5 * change_at_s * a1 - 0.5 * a1 * 0.012) / (0.006 + 0.5 * (t_end - change_at_s - 0.012))
        knots_t = [0.0, change_at_s, change_at_s + 0.012, t_end]
        acc = np.where(t <= change_at_s, acc, np.interp(t, knots_t, [0.0, a1, a2, 0.0]))
    acc[-1] = 0.0
    return Pulse("far27-grid" if change_at_s is None else "far27-changed", "user", acc, DT, tri.dv_mps,
                 float(acc.max() / G), float(t[-1]))


@pytest.mark.slow          # an oracle solve, worker processes or a torch import: outside the inner loop
def test_a_change_of_the_future_leaves_the_past_commands_unchanged():
    change = 0.012
    same, changed = _far27_on_grid(), _far27_on_grid(change)
    other = get_pulse("paper")          # a different past: the identification must see it
    env = _env(["50M"] * 3, [same, changed, other], [20.0] * 3)
    pol = MPCCE(**CHEAP)
    steps = 40
    cmds = _commands(pol, env, steps)
    k = int(round(change / DT))
    # the commands up to the change are the same (the plan was made at 5 ms from the past alone) ...
    np.testing.assert_array_equal(cmds[:k + 1, 0], cmds[:k + 1, 1])
    assert (cmds[:5, 0] == 0.0).all() and (cmds[6:k + 1, 0] > 0.0).all()   # the hold, then the plan played
    # ... while the floor did differ afterwards, and a different past gives different commands
    assert not np.allclose(same.accel_mps2[k + 5:k + 15], changed.accel_mps2[k + 5:k + 15])
    assert not np.allclose(cmds[6:k + 1, 0], cmds[6:k + 1, 2])
    # one planning batch; the two crashes with the same past are one identified crash, planned once
    assert len(pol.plan_seconds) == 1 and pol.plan_seconds[0][1] == 2
    # the same crash again (an autoreset) reuses its plan: no new planning batch, the same commands
    again = _commands(pol, env, 12)
    assert len(pol.plan_seconds) == 1
    np.testing.assert_array_equal(again, cmds[:12])


@pytest.mark.slow          # an oracle solve, worker processes or a torch import: outside the inner loop
def test_runs_with_the_scenario_withheld_through_evaluate():
    # run_policy hands a policy that does not declare uses_scenario the clock only (reading params raises)
    rec = run_policy(MPCCE(**CHEAP), [{"occupant": "5F", "pulse": "far27", "equipment_kg": 0.0}],
                     max_episode_s=0.02)["records"]
    assert len(rec) == 1 and np.isfinite(rec[0]["peak_lumbar_N"])


def test_identification_recovers_default_grid_crashes():
    cases = [("95M", "far27", 20.0), ("5F", "severe", 0.0), ("50M", "paper", 20.0), ("50M", "sled", 0.0)]
    env = _env([c[0] for c in cases], [c[1] for c in cases], [c[2] for c in cases])
    obs, _ = env.reset(seed=0)
    hist = [obs]
    for _ in range(5):
        obs, *_ = env.step(np.zeros((len(cases), 1)))
        hist.append(obs)
    ident = identify(np.stack(hist, axis=1), np.zeros((len(cases), 5)), DT)
    for i, (occ, pulse, eq) in enumerate(cases):
        p = get_pulse(pulse)
        assert abs(ident.peak_g[i] - p.peak_g) < 0.1          # g
        assert abs(ident.dv_mps[i] - p.dv_mps) < 0.01         # m/s
        assert abs(ident.occupant_kg[i] - PRESET_MASS_KG[occ]) < 0.05   # kg
        assert ident.equipment_kg[i] == eq


@pytest.mark.slow          # an oracle solve, worker processes or a torch import: outside the inner loop
def test_pinned_knots_stay_pinned_in_the_oracle():
    fixed = np.full((1, 33), np.nan)
    fixed[0, :2] = 0.0
    res = solve_batch(make_params(occupant="50M", pulse="far27", absorber="mrea"), dt=DT, fixed=fixed, **CHEAP)[0]
    forces = np.array(res["schedule"]["forces_N"])
    assert (forces[:2] == 0.0).all() and forces[2:].max() > 0.0
    with pytest.raises(ValueError, match="fixed must have shape"):
        solve_batch(make_params(occupant="50M", pulse="far27", absorber="mrea"), dt=DT, fixed=fixed[:, :5], **CHEAP)


@pytest.mark.slow
def test_one_crash_close_to_the_oracle(tmp_path):
    """50M far27 20 kg: mpc-ce (default planner) against the oracle solved into a fresh cache.  Measured 1.007x
    of the oracle on this crash (docs/MODEL.md); asserted within 3 %, and off the end-stop as the oracle is."""
    from crashseat_env.baselines.oracle import Oracle
    scen = [{"occupant": "50M", "pulse": "far27", "equipment_kg": 20.0}]
    ce = run_policy(MPCCE(), scen)["records"][0]
    orc = run_policy(Oracle(cache_dir=tmp_path, shipped_dir=None, progress=False), scen)["records"][0]
    assert not orc["end_stop_hit"] and not ce["end_stop_hit"]
    assert ce["peak_lumbar_N"] <= 1.03 * orc["peak_lumbar_N"]
    assert ce["peak_lumbar_N"] >= 0.99 * orc["peak_lumbar_N"]     # a causal controller cannot beat the bound
