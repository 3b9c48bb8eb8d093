"""mpc-ce (baselines/mpc_ce.py): registered, causal (scenario withheld; the future does not change the past),
identifies default-grid crashes (pulse, occupant, equipment, MR lag), its hedged planner, and (slow) plays one
crash close to the oracle."""
import numpy as np
import pytest

from crashseat_env.baselines import POLICY_NAMES, SENSOR_FEEDBACK, get_policy
from crashseat_env.baselines.mpc_ce import MPCCE, fit_triangle_peak, identify, solve_hedged
from crashseat_env.baselines.oracle import OracleSettings, solve_batch
from crashseat_env.envs.env import CrashSeatVectorEnv
from crashseat_env.evaluation.evaluate import run_policy
from crashseat_env.physics.params import PRESET_MASS_KG, make_params
from crashseat_env.physics.pulses import G, Pulse, get_pulse

#: A planner cheap enough for the fast tests (the commands' causality does not depend on how well it plans).
CHEAP_ORACLE = dict(max_rounds=3, restarts=0)
CHEAP = dict(CHEAP_ORACLE, replan_rounds=2)
DT = 1e-3


def _env(occupants, pulses, equipment, **kwargs):
    return CrashSeatVectorEnv(len(occupants), occupant=occupants, pulse=pulses, equipment_kg=equipment,
                              absorber="mrea", action_space="newtons", dt=DT, **kwargs)


def _held_window(env, steps, force_N):
    """The observations (N, steps + 1, d) of ``env`` from reset under a constant command, and the commands (N,
    steps)."""
    obs, _ = env.reset(seed=0)
    hist = [obs]
    for _ in range(steps):
        obs, *_ = env.step(np.full((env.num_envs, 1), force_N))
        hist.append(obs)
    return np.stack(hist, axis=1), np.full((env.num_envs, steps), float(force_N))


def _commands(policy, env, steps):
    """Play ``policy`` through ``env`` with the scenario withheld (the clock only); its commands (steps, N)."""
    from crashseat_env.evaluation.policy import policy_view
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
    with pytest.raises(ValueError, match="replan_s must rise"):
        MPCCE(replan_s=(0.02, 0.01))
    with pytest.raises(ValueError, match="hedge must be one of"):
        MPCCE(hedge="minimax")
    with pytest.raises(ValueError, match="hold_N must be in"):
        MPCCE(hold_N=-1.0)
    with pytest.raises(ValueError, match="lags_s must be"):
        MPCCE(lags_s=())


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
    # the commands up to the change are the same (the plans at 5 and 10 ms were made from the past alone) ...
    np.testing.assert_array_equal(cmds[:k + 1, 0], cmds[:k + 1, 1])
    assert (cmds[:5, 0] == pol.hold_N).all() and (cmds[6:k + 1, 0] > 0.0).all()   # the hold, then the plan
    # ... while the floor did differ afterwards, and the re-plans after the change saw it
    assert not np.allclose(same.accel_mps2[k + 5:k + 15], changed.accel_mps2[k + 5:k + 15])
    assert not np.array_equal(cmds[20:, 0], cmds[20:, 1])
    # a different past gives different commands
    assert not np.allclose(cmds[6:k + 1, 0], cmds[6:k + 1, 2])
    # one planning batch per decision (5, 10, 20, 30 ms); the two crashes with the same past are one decision
    # while their pasts agree (5 and 10 ms), two after
    assert [(round(t, 3), m) for _, m, t in pol.plan_seconds] == [(0.005, 2), (0.01, 2), (0.02, 3), (0.03, 3)]
    # the same crash again (an autoreset) reuses its plans: no new planning batch, the same commands
    again = _commands(pol, env, 12)
    assert len(pol.plan_seconds) == 4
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
    ident = identify(*_held_window(env, 5, 0.0), DT)
    for i, (occ, pulse, eq) in enumerate(cases):
        p = get_pulse(pulse)
        assert abs(ident.peak_g[i] - p.peak_g) < 0.1          # g
        assert abs(ident.dv_mps[i] - p.dv_mps) < 0.01         # m/s
        assert abs(ident.occupant_kg[i] - PRESET_MASS_KG[occ]) < 0.05   # kg
        assert ident.equipment_kg[i] == eq


def test_identification_finds_the_lag_and_the_equipment_under_a_held_command():
    """The 15 kN hold makes the damper force tell the MR lag: 0 and 10 ms found, with the equipment, noise-free."""
    cases = [("50M", "far27", 20.0, 0.0), ("5F", "severe", 0.0, 0.01), ("95M", "paper", 10.0, 0.01)]
    env = _env([c[0] for c in cases], [c[1] for c in cases], [c[2] for c in cases], mr_lag_s=[c[3] for c in cases])
    ident = identify(*_held_window(env, 5, 15e3), DT, lags=(0.0, 0.005, 0.01, 0.02))
    np.testing.assert_array_equal(ident.lag_s, [c[3] for c in cases])
    np.testing.assert_array_equal(ident.equipment_kg, [c[2] for c in cases])
    # without noise only the best match (and exact ties) is plausible, so the guard is the best match
    np.testing.assert_array_equal(ident.guard_equipment_kg, ident.equipment_kg)


def test_triangle_fit_past_the_apex():
    """The whole-window fit of the peak: exact (to its 0.005 g grid) on a noise-free triangle seen past its apex,
    and the closed-form rise fit while the window is on the rise."""
    p = get_pulse("far27")
    t = np.arange(1, 41) * DT                         # 40 ms: past far27's apex
    half = p.duration_s / 2
    acc = p.peak_g * G * np.clip(1 - np.abs(t / half - 1), 0, None)
    peak = fit_triangle_peak(np.stack([acc, acc[:]]), t, np.array([p.dv_mps, p.dv_mps]))
    assert np.all(np.abs(peak / G - p.peak_g) < 0.006)
    rise = fit_triangle_peak(acc[None, :5], t[:5], np.array([p.dv_mps]))
    assert abs(rise[0] / G - p.peak_g) < 1e-9


@pytest.mark.slow          # an oracle solve, worker processes or a torch import: outside the inner loop
def test_hedged_planner_without_a_distinct_guard_is_the_oracles_optimiser():
    params = make_params(occupant="50M", pulse="far27", absorber="mrea")
    fixed = np.full((1, 33), np.nan)
    fixed[0, :2] = 15e3
    settings = OracleSettings(max_rounds=2, restarts=0)
    ours = solve_hedged(params, params, DT, settings, fixed)
    theirs = solve_batch(params, dt=DT, settings=settings, fixed=fixed)[0]["schedule"]["forces_N"]
    np.testing.assert_array_equal(ours[0], theirs)
    assert (ours[0, :2] == 15e3).all()


@pytest.mark.slow          # an oracle solve, worker processes or a torch import: outside the inner loop
def test_pinned_knots_stay_pinned_in_the_oracle():
    fixed = np.full((1, 33), np.nan)
    fixed[0, :2] = 0.0
    res = solve_batch(make_params(occupant="50M", pulse="far27", absorber="mrea"), dt=DT, fixed=fixed, **CHEAP_ORACLE)[0]
    forces = np.array(res["schedule"]["forces_N"])
    assert (forces[:2] == 0.0).all() and forces[2:].max() > 0.0
    with pytest.raises(ValueError, match="fixed must have shape"):
        solve_batch(make_params(occupant="50M", pulse="far27", absorber="mrea"), dt=DT, fixed=fixed[:, :5], **CHEAP_ORACLE)


@pytest.mark.slow
def test_one_crash_close_to_the_oracle(tmp_path):
    """50M far27 20 kg: mpc-ce (its tuned knobs) against the oracle solved into a fresh cache.  Measured 0.998x
    of the oracle on this crash in the default grid's nominal run (docs/MODEL.md); asserted within 3 %, not more
    than the bound's tolerance below it, and off the end-stop as the oracle is."""
    from crashseat_env.baselines.mpc_ce import tuned
    from crashseat_env.baselines.oracle import Oracle
    scen = [{"occupant": "50M", "pulse": "far27", "equipment_kg": 20.0}]
    ce = run_policy(tuned(), scen)["records"][0]
    orc = run_policy(Oracle(cache_dir=tmp_path, shipped_dir=None, progress=False), scen)["records"][0]
    assert not orc["end_stop_hit"] and not ce["end_stop_hit"]
    assert ce["peak_lumbar_N"] <= 1.03 * orc["peak_lumbar_N"]
    assert ce["peak_lumbar_N"] >= 0.99 * orc["peak_lumbar_N"]     # the bound, to its tolerance


def test_results_reference_rows_state_the_targets():
    """crashseat results' causal-reference rows and its below-the-bound list (plumbing: synthetic measurements)."""
    from crashseat_env.reports.results import below_bound, reference_rows

    def m(mean, worst, hits, oracle_hits, crashes=()):
        return {"mean_peak_over_oracle": mean, "worst_peak_over_oracle": worst, "end_stop_hits": hits,
                "oracle_end_stop_hits": oracle_hits, "crashes": list(crashes)}
    low = {"occupant": "95M", "pulse": "paper", "equipment_kg": 20.0, "peak_over_oracle": 0.981, "end_stop_hit": False}
    hit = {**low, "occupant": 105.0, "end_stop_hit": True}
    data = {"default": m(1.015, 1.02, 1, 1, [low, hit]), "held-out": m(1.125, 1.2, 2, 0)}
    nominal = {t: (v, ok) for t, v, ok in reference_rows(data, robust=False)}
    assert nominal["default: mean peak / oracle <= 1.02"] == ("1.015 (worst 1.020)", True)
    assert nominal["default: end-stop hits at most the oracle's + 1"] == ("1 vs 1", True)
    assert nominal["held-out: end-stop hits at most the oracle's + 1"] == ("2 vs 0", False)
    robust = {t: (v, ok) for t, v, ok in reference_rows(data, robust=True)}
    assert robust["held-out: mean peak / oracle <= 1.03"] == ("1.125", False)
    assert robust["default: worst peak / oracle <= 1.12"] == ("1.020", True)
    assert below_bound(data) == ["default 95M paper 20 kg: 0.981"]      # the end-stop hit below it is not listed


@pytest.mark.slow          # an oracle solve, worker processes or a torch import: outside the inner loop
def test_measure_command_reports_against_the_oracle(monkeypatch, capsys):
    """python -m crashseat_env.baselines.mpc_ce --measure: one crash (the suite cut), a cheap planner."""
    import crashseat_env.evaluation.suites as sv
    from crashseat_env.baselines import mpc_ce

    monkeypatch.setattr(sv, "suite", lambda name: [{"occupant": "50M", "pulse": "far27", "equipment_kg": 20.0}])
    m = mpc_ce.measure("default", "robust", max_rounds=3, restarts=0, replan_rounds=2, replan_s=(0.01,))
    (c,) = m["crashes"]
    assert c["peak_over_oracle"] > 0.99 and m["worst_peak_over_oracle"] == c["peak_over_oracle"]
    assert [round(t, 3) for t, *_ in c["decisions"]] == [0.005, 0.01]
    assert "mean peak/oracle" in mpc_ce.format_measure(m)


def test_tuned_knobs_and_the_unhedged_variant():
    """get_policy('mpc-ce') plays the tuning command's knobs; the Unhedged variant the same but no hedge."""
    from crashseat_env.baselines.mpc_ce import Unhedged, tuned_params

    knobs = tuned_params()
    pol, plain = get_policy("mpc-ce"), Unhedged()
    assert pol.hedge == knobs.get("hedge", "guard") and plain.hedge == "none" and plain.name == "mpc-ce-unhedged"
    margin = knobs.get("stroke_margin_m", MPCCE().settings.stroke_margin_m)
    assert pol.settings.stroke_margin_m == plain.settings.stroke_margin_m == margin


def test_weighted_objective_is_the_largest_weighted_peak():
    from crashseat_env.baselines.mpc_ce import _combine
    lumbar = np.array([[1.0, 3.0], [2.0, 2.0], [5.0, 1.0]])      # three members, one row each, two samples
    out = {"lumbar": lumbar, "peak": lumbar.max(axis=1), "stroke": np.array([0.30, 0.40, 0.50]),
           "hit": np.array([False, False, True]), "impact": np.array([0.0, 0.0, 2.0])}
    limits = np.full(3, 0.381)
    plain = _combine(out, 1, [0, 1, 2], limits)
    assert plain["peak"][0] == 3.0 and plain["hit"][0] and plain["stroke"][0] == pytest.approx(0.50)
    mixed = _combine(out, 1, [0, 1, 2], limits, weights=[1.0, 2.0, None], constrained=[True, True, False])
    assert mixed["peak"][0] == 4.0 and mixed["lumbar"].shape == (1, 4)
    assert not mixed["hit"][0] and mixed["stroke"][0] == pytest.approx(0.40)   # the third is not held


@pytest.mark.slow
def test_regret_weights_are_each_candidates_bound_over_the_best_matchs():
    from crashseat_env.baselines.mpc_ce import _regret_weights
    rows = [make_params(occupant="50M", pulse="far27", equipment_kg=kg, absorber="mrea") for kg in (10.0, 0.0, 20.0)]
    fixed = np.full((1, 33), np.nan)
    fixed[0, :2] = 15e3
    settings = OracleSettings(max_rounds=4, restarts=0)
    w = _regret_weights(rows, DT, settings, fixed)
    assert w.shape == (1, 3) and w[0, 0] == 1.0
    assert w[0, 1] > 1.0 > w[0, 2]          # the lighter crash has the lower bound, the heavier the higher
    np.testing.assert_array_equal(_regret_weights([rows[0], rows[0]], DT, settings, fixed), np.ones((1, 2)))


def test_first_plan_starts_default_to_constant_ideal_and_the_tuned_knobs_name_theirs():
    from crashseat_env.baselines.mpc_ce import tuned_params
    assert MPCCE().settings.start_names == ("constant-ideal",)
    tuned = tuned_params().get("starts", "constant-ideal").split(",")
    assert get_policy("mpc-ce").settings.start_names == tuple(tuned)
    four = MPCCE(starts="constant-ideal,hold-25ms,hold-45ms,spike-ramp")
    assert four.settings.start_names[1:] == ("hold-25ms", "hold-45ms", "spike-ramp")
    with pytest.raises(ValueError, match="starts"):
        MPCCE(starts="spike-ramp")


@pytest.mark.slow
@pytest.mark.parametrize("hedge", ["regret", "light"])
def test_hedges_without_noise_plan_as_certainty_equivalence(hedge):
    """Without noise only the best match is plausible, so the lightest and heaviest candidates are the best match
    and the min-max-regret plan and the lightest candidate's plan are the certainty-equivalent one, command for
    command."""
    env = _env(["50M", "5F"], ["far27", "paper"], [0.0, 20.0])
    hedged = _commands(MPCCE(hedge=hedge, **CHEAP), env, 40)
    plain = _commands(MPCCE(hedge="none", **CHEAP), env, 40)
    np.testing.assert_array_equal(hedged, plain)


def test_the_light_candidate_is_the_lightest_plausible_equipment():
    """Under sensor noise the plausible set spans several equipment masses early on; the light hedge's candidate is
    its lightest, the guard its heaviest, and the best match lies between them."""
    cases = [("5F", "far27", 0.0), ("50M", "paper", 20.0), ("95M", "sled", 10.0)]
    env = _env([c[0] for c in cases], [c[1] for c in cases], [c[2] for c in cases], sensor_noise_std=0.01)
    ident = identify(*_held_window(env, 10, 15e3), DT)
    plausible_kg = [ident.candidates[ident.plausible[i], 0] for i in range(len(cases))]
    np.testing.assert_array_equal(ident.light_equipment_kg, [p.min() for p in plausible_kg])
    np.testing.assert_array_equal(ident.guard_equipment_kg, [p.max() for p in plausible_kg])
    assert np.all(ident.light_equipment_kg <= ident.equipment_kg)
    assert np.all(ident.equipment_kg <= ident.guard_equipment_kg)
    assert any(p.size > 1 for p in plausible_kg)          # the noise leaves more than one candidate plausible

# ----------------------------------------------------------------------------- as a DAgger teacher
def _labelled(teacher, env, steps, flown=None, alive=None):
    """Play ``flown`` (a function of the step: the forces (N,) played; None: the teacher's own commands) through
    ``env`` with ``teacher`` labelling and told what was played (its ``played`` hook, as agents/imitation.py
    tells it); the teacher's labels (steps, N)."""
    from crashseat_env.evaluation.policy import policy_view
    obs, _ = env.reset(seed=0)
    teacher.reset(policy_view(teacher, None, env.time_s, env.dt))
    out = []
    for j in range(steps):
        cmd = teacher.act(obs, policy_view(teacher, None, env.time_s, env.dt))
        play = cmd if flown is None else flown(j)
        teacher.played(play, None if alive is None else alive(j))
        out.append(cmd)
        obs, *_ = env.step(np.asarray(play, dtype=np.float64)[:, None])
    return np.array(out)


@pytest.mark.slow          # two plans of a crash, or a torch import: outside the inner loop
def test_told_its_own_commands_a_teacher_plays_as_it_flies():
    occ, pulses, eq = [PRESET_MASS_KG["5F"], PRESET_MASS_KG["95M"]], ["far27", "tri45g45fps"], [0.0, 20.0]
    own = _commands(MPCCE(replan_s=(0.01,), **CHEAP), _env(occ, pulses, eq), 14)
    told = _labelled(MPCCE(replan_s=(0.01,), **CHEAP), _env(occ, pulses, eq), 14)
    np.testing.assert_array_equal(told, own)


def test_a_teacher_plans_from_the_commands_another_policy_played():
    occ, pulses, eq = [PRESET_MASS_KG["50M"]] * 2, ["far27"] * 2, [0.0, 0.0]
    teacher = MPCCE(replan_s=(0.01,), **CHEAP)
    flown = np.array([1000.0, 15000.0])        # system 0 leaves the teacher's 15 kN hold; system 1 follows it
    labels = _labelled(teacher, _env(occ, pulses, eq), 11, flown=lambda j: flown)
    np.testing.assert_array_equal(labels[:5], 15000.0)                 # the hold, whatever was played
    # the first plan (at 5 ms) pinned the knots at 0 and 5 ms to what was played: system 0 commands the 1 kN it
    # played at 5 ms, system 1 its own 15 kN hold; the windows they identified from held those commands, so both
    # found the crash (read with the teacher's 15 kN in place of the 1 kN played, system 0's window matches 20 kg
    # of equipment and a 51 kg occupant instead of 0 kg and 77 kg)
    np.testing.assert_allclose(labels[5], flown, rtol=1e-9)
    first = [ident for now, idx, ident in teacher.identifications if abs(now - 0.005) < 1e-9][0]
    np.testing.assert_allclose(first.equipment_kg, [0.0, 0.0])
    np.testing.assert_allclose(first.occupant_kg, PRESET_MASS_KG["50M"], rtol=1e-3)
    np.testing.assert_allclose(first.peak_g, get_pulse("far27").peak_g, rtol=1e-3)


def test_a_teacher_plans_no_system_that_left_its_labelled_episode():
    occ, pulses, eq = [PRESET_MASS_KG["50M"]] * 3, ["far27"] * 3, [0.0, 10.0, 20.0]
    teacher = MPCCE(replan_s=(0.01,), **CHEAP)
    alive = np.array([True, False, True])
    _labelled(teacher, _env(occ, pulses, eq), 12, alive=lambda j: alive)
    assert [m for _, m, _ in teacher.plan_seconds] == [2, 2]         # the first plan and the re-plan: 0 and 2
    assert all(list(idx) == [0, 2] for _, idx, _ in teacher.identifications)
    with pytest.raises(ValueError, match="played needs 3 finite forces"):
        teacher.played(np.zeros(2))


@pytest.mark.slow          # two plans of a crash, or a torch import: outside the inner loop
def test_the_labeller_replans_late_from_the_crash_it_identified_by_then():
    from crashseat_env.agents.config import TrainConfig
    from crashseat_env.agents.warmstart import teacher
    from crashseat_env.baselines.mpc_ce import Labeller

    occ, pulses, eq = [PRESET_MASS_KG["50M"]] * 2, ["far27"] * 2, [0.0, 20.0]
    lab = Labeller(identify_until_s=0.01, replan_s=(0.01, 0.015), **CHEAP)
    assert lab.settings.stroke_margin_m == pytest.approx(0.009)
    _labelled(lab, _env(occ, pulses, eq), 17)
    assert [now for now, _, _ in lab.identifications] == pytest.approx([0.005, 0.01])    # none at 15 ms
    assert [now for _, _, now in lab.plan_seconds] == pytest.approx([0.005, 0.01, 0.015])  # but a plan there
    spec = "crashseat_env.baselines.mpc_ce:Labeller"
    assert teacher(TrainConfig.from_flat(imitation_teacher=spec, imitation_scenarios=2)).name == "mpc-ce-labeller"


def test_results_state_the_learned_targets_against_the_reference():
    from crashseat_env.reports.results import learned_reference_rows

    def rows(learned, reference, robust):
        data = {g: {"records": [{"policy": "p", "oracle_ratio": x} for x in learned]} for g in ("default", "held-out")}
        measured = {g: {"crashes": [{"peak_over_oracle": x} for x in reference]} for g in ("default", "held-out")}
        return [(t, v, ok) for t, v, ok in learned_reference_rows(data, "p", measured, robust)]

    near = rows([1.01, 1.02], [1.0, 1.01], robust=False)      # mean 1.015 against 1.005: within 1 %
    assert [ok for *_, ok in near] == [True, True, True] and "+1.0 %" in near[2][1]
    far = rows([1.00, 1.07], [1.0, 1.0], robust=False)        # mean 1.035, worst 1.07, 3.5 % above
    assert [ok for *_, ok in far] == [False, False, False]
    assert [ok for *_, ok in rows([1.00, 1.07], [1.0, 1.0], robust=True)] == [True, True, False]


@pytest.mark.slow          # two planner runs per hedge (about 15 s)
def test_tuning_command_quick_scores_against_the_oracle(tmp_path):
    """``tune_mpc_ce --quick`` writes its choice and every run's figures; each score is the mean plus the worst peak
    over the lag-aware oracle bound plus the hit rate, and the choice is the lowest."""
    import json

    from crashseat_env.baselines import tune_mpc_ce

    out = tmp_path / "tuned.json"
    assert tune_mpc_ce.main(["--quick", "--out", str(out)]) == 0
    doc = json.loads(out.read_text())
    assert doc["quick"] and doc["crashes"]["count"] == 2 and len(doc["oracle_peak_lumbar_N"]) == 2
    runs = doc["sweep"]
    assert {r["params"]["hedge"] for r in runs} == set(tune_mpc_ce.HEDGES)
    for r in runs:
        assert r["score"] == pytest.approx(r["mean_oracle_ratio"] + r["worst_oracle_ratio"] + r["hit_rate"])
        assert r["worst_oracle_ratio"] >= r["mean_oracle_ratio"] > 0
    assert doc["score_value"] == min(r["score"] for r in runs)
    assert doc["params"]["hedge"] in tune_mpc_ce.HEDGES
    with pytest.raises(SystemExit):
        tune_mpc_ce.main(["--crashes", "0", "--out", str(out)])


def test_the_shipped_knobs_come_from_a_full_tuning_on_the_default_set():
    """mpc_ce_tuned.json is a full run of the documented command on its default crashes (not --quick), so
    ``python -m crashseat_env.baselines.tune_mpc_ce`` reproduces it; its choice is its sweep's lowest score."""
    import json

    from crashseat_env.baselines import tune_mpc_ce
    from crashseat_env.baselines.mpc_ce import TUNED_FILE

    doc = json.loads(TUNED_FILE.read_text())
    assert not doc["quick"] and doc["crashes"]["count"] == tune_mpc_ce.TUNING_CRASHES
    assert len(doc["oracle_peak_lumbar_N"]) == tune_mpc_ce.TUNING_CRASHES
    assert doc["score_value"] == min(r["score"] for r in doc["sweep"])
