"""The torch twin of the crash step (agents/twin.py) against the real simulator, and its gradient."""
import numpy as np
import pytest

torch = pytest.importorskip("torch")

from gymnasium.vector import AutoresetMode  # noqa: E402

from crashseat_env.agents import twin as tw  # noqa: E402
from crashseat_env.envs.env import CrashSeatVectorEnv  # noqa: E402
from crashseat_env.physics.params import make_params  # noqa: E402
from crashseat_env.physics.pulses import FT, triangle  # noqa: E402

SCENARIOS = [("5F", "paper", 0.0), ("50M", "severe", 20.0), ("95M", "far27", 10.0),
             (70.0, triangle(peak_g=40, dv_mps=40 * FT, name="t40"), 5.0)]
STEPS = 150


def _played(**env_kwargs):
    """The real (compiled) env under a fixed command sequence: observations, lumbar loads, strokes, and where
    each system's episode is still running off the end-stop."""
    n = len(SCENARIOS)
    env = CrashSeatVectorEnv(n, occupant=[s[0] for s in SCENARIOS], pulse=[s[1] for s in SCENARIOS],
                             equipment_kg=[s[2] for s in SCENARIOS], absorber="mrea", action_space="newtons",
                             max_episode_s=0.25, autoreset_mode=AutoresetMode.NEXT_STEP, **env_kwargs)
    obs, _ = env.reset(seed=0)
    rng = np.random.default_rng(0)
    cmds = 9000 + 3000 * np.sin(np.arange(STEPS)[:, None] * 0.05 + np.arange(n)) + 1500 * rng.standard_normal((STEPS, n))
    cmds[:5] = 15000
    obs_l, loads, strokes, valid = [obs.astype(np.float64)], [], [], []
    live = np.ones(n, dtype=bool)
    for k in range(STEPS):
        obs, _, term, trunc, _ = env.step(cmds[k])
        out = env._out
        live &= (out.stroke_m <= env.model.params.stroke_limit_m) & (out.end_stop_N == 0)
        valid.append(live.copy())
        live &= ~(term | trunc)
        obs_l.append(obs.astype(np.float64))
        loads.append(out.lumbar_N.copy())
        strokes.append(out.stroke_m.copy())
    return env.model.params, cmds, np.array(obs_l), np.array(loads), np.array(strokes), np.array(valid)


@pytest.mark.parametrize("lag_s", [0.0, 0.01])
def test_twin_matches_the_simulator_off_the_end_stop(lag_s):
    params, cmds, obs, loads, strokes, valid = _played(mr_lag_s=lag_s)
    assert np.all(params.mr_lag_s == lag_s)
    batch = tw.TwinBatch.from_params(params, STEPS)
    state, o = tw.initial(batch)
    t_obs, t_loads, t_strokes = [o.numpy()], [], []
    for k in range(STEPS):
        state, _, o = tw.twin_step(batch, state, k, torch.as_tensor(cmds[k]))
        t_obs.append(o.numpy())
        t_loads.append(tw.lumbar(batch, state.x).numpy())
        t_strokes.append(-state.x[:, tw.SEAT].numpy())
    t_obs, t_loads, t_strokes = np.array(t_obs), np.array(t_loads), np.array(t_strokes)
    assert valid[:75].all() and valid.sum() > 400          # most of the run is compared, every system's first 75 ms
    err_load = np.abs(t_loads - loads)[valid].max() / np.abs(loads).max()
    err_stroke = np.abs(t_strokes - strokes)[valid].max()
    assert err_load < 1e-9 and err_stroke < 1e-9, (err_load, err_stroke)
    # the env hands float32 observations: agreement to their resolution
    v_obs = np.concatenate([np.ones((1, len(SCENARIOS)), bool), valid])
    assert np.abs(t_obs - obs)[v_obs].max() < 1e-6


def test_twin_gradient_matches_finite_differences():
    batch = tw.TwinBatch.from_params(make_params(occupant=[60.0, 90.0], pulse=["paper", "severe"], absorber="mrea",
                                                 equipment_kg=[0.0, 10.0]), 60)
    base = torch.full((60, 2), 8000.0, dtype=torch.float64)

    def load_at_end(cmds):
        state, _ = tw.initial(batch)
        for k in range(60):
            state, _, _ = tw.twin_step(batch, state, k, cmds[k])
        return tw.lumbar(batch, state.x).sum()

    cmds = base.clone().requires_grad_(True)
    load_at_end(cmds).backward()
    k, h = 30, 1.0
    bumped = base.clone()
    bumped[k] += h
    with torch.no_grad():
        fd = (load_at_end(bumped) - load_at_end(base)) / h
    assert float(cmds.grad[k].sum()) == pytest.approx(float(fd), rel=1e-4)
    assert float(cmds.grad[k].abs().sum()) > 0


def test_twin_refuses_what_it_does_not_model():
    with pytest.raises(ValueError, match="absorber"):
        tw.TwinBatch.from_params(make_params(occupant="50M", pulse="paper", absorber="passive"), 10)
    with pytest.raises(ValueError, match="leg_sliding"):
        tw.TwinBatch.from_params(make_params(occupant="50M", pulse="paper", absorber="mrea", leg="sliding"), 10)
    with pytest.raises(ValueError, match="steps"):
        tw.TwinBatch.from_params(make_params(occupant="50M", pulse="paper", absorber="mrea"), 0)


@pytest.mark.slow
def test_exported_unit_plays_the_twin_policy(tmp_path):
    """The trained network exported as an SB3 PPO unit gives the commands the twin's policy gives."""
    pytest.importorskip("stable_baselines3")
    from crashseat_env.agents import twin_train as tt
    from crashseat_env.agents.policy import load_sb3_policy

    pol = tt.pretrained_policy()
    with torch.no_grad():
        for prm in pol.parameters():
            prm.add_(0.05 * torch.randn(prm.shape, generator=torch.Generator().manual_seed(3), dtype=prm.dtype))
    unit = tt.export(pol, tmp_path / "model.zip")
    loaded = load_sb3_policy(unit)
    assert loaded.history_lags == tt.HISTORY_LAGS
    batch = tw.TwinBatch.from_params(tt.scenario_params(tt.draw_crashes(5, seed=1)), 40)
    with torch.no_grad():
        _, _, cmds = tt.rollout(pol, batch)
    # the same observations through the loaded unit's own pipeline (its history, normalisation, action mapping)
    state, obs = tw.initial(batch)
    hist = [obs]
    played = []
    for k in range(40):
        stacked = torch.cat([hist[k]] + [hist[max(k - lag, 0)] for lag in tt.HISTORY_LAGS], dim=1).numpy()
        played.append(loaded._decide(stacked))
        with torch.no_grad():
            state, _, obs = tw.twin_step(batch, state, k, cmds[k])
        hist.append(obs)
    assert np.abs(np.array(played) - cmds.numpy()).max() < 1.0     # newtons: float32 against float64


@pytest.mark.slow
def test_training_keeps_the_best_evaluated_weights():
    from crashseat_env.agents import twin_train as tt

    scen = tt.draw_crashes(6, seed=2)
    doc = {"scenarios": scen, "bound_N": np.full(6, 6000.0), "hit": np.zeros(6, bool)}
    pol, history = tt.train(doc, iterations=4, batch_size=3, steps=40, lr=1e-3, eval_every=2, eval_size=4,
                            log_every=100)
    evals = [h for h in history if "eval_score" in h]
    assert [h["it"] for h in evals] == [0, 2, 4]
    best = min(evals, key=lambda h: h["eval_score"])
    batch = tw.TwinBatch.from_params(tt.scenario_params(scen[:4]), 40)
    with torch.no_grad():
        loads, strokes, _ = tt.rollout(pol, batch)
    peak = (loads / 6000.0).max(dim=0).values
    past = (strokes.max(dim=0).values > batch.stroke_limit).double()
    assert float((peak + past).mean() + peak.max()) == pytest.approx(best["eval_score"], rel=1e-12)
    assert all(np.isfinite(h["loss"]) for h in history if "loss" in h)


@pytest.mark.slow
@pytest.mark.parametrize("folder", ["twin-edge", "twin", "twin-robust", "twin-stage5"])
def test_shipped_twin_unit_loads_and_plays(folder):
    """agents/pretrained/twin/ (the BPTT-trained network) is a loadable unit: its manifest, statistics and
    weights check, and it plays a crash in the real simulator."""
    pytest.importorskip("stable_baselines3")
    from pathlib import Path

    from crashseat_env.evaluation import evaluate as ev
    from crashseat_env.agents.policy import load_sb3_policy

    unit = Path(tw.__file__).with_name("pretrained") / folder / "model.zip"
    pol = load_sb3_policy(unit)
    rec = ev.run_policy(pol, [{"occupant": "50M", "pulse": "paper", "equipment_kg": 0.0}])["records"][0]
    assert np.isfinite(rec["peak_lumbar_N"]) and 0 < rec["stroke_max_m"]


@pytest.mark.slow
def test_edge_crashes_lie_in_their_band_of_constant_forces():
    """The edge pool's crashes are those a constant MREA command keeps off the end-stop only near the device limit."""
    from crashseat_env.agents import twin_train as tt
    from crashseat_env.physics.rollout import full_stroke_constant_force

    band = (12e3, 14.95e3)
    scen = tt.draw_edge_crashes(5, band_N=band)
    force, _, ok = full_stroke_constant_force(tt.scenario_params(scen), "mrea", dt=1e-3)
    assert len(scen) == 5 and np.all(ok)
    assert np.all((np.asarray(force) >= band[0]) & (np.asarray(force) < band[1]))
    with pytest.raises(ValueError, match="band_N"):
        tt.draw_edge_crashes(5, band_N=(15e3, 14e3))


@pytest.mark.slow
def test_training_scores_the_kept_iterate_on_the_edge_crashes_too():
    """With a merged pool the evaluation crashes are the main pool's first ``eval_size`` and the edge pool's first
    ``eval_edge``: the recorded score is the one of exactly those crashes."""
    from crashseat_env.agents import twin_train as tt

    main = {"scenarios": tt.draw_crashes(4, seed=2), "bound_N": np.full(4, 6000.0), "hit": np.zeros(4, bool)}
    edge = {"scenarios": tt.draw_crashes(3, seed=5), "bound_N": np.full(3, 7000.0), "hit": np.zeros(3, bool)}
    doc = tt.merge_pools(main, edge)
    pol, history = tt.train(doc, iterations=2, batch_size=3, steps=30, lr=1e-3, eval_every=2, eval_size=2,
                            eval_edge=2, log_every=100)
    scen = main["scenarios"][:2] + edge["scenarios"][:2]
    bound = torch.tensor([6000.0, 6000.0, 7000.0, 7000.0], dtype=torch.float64)
    batch = tw.TwinBatch.from_params(tt.scenario_params(scen), 30)
    with torch.no_grad():
        loads, strokes, _ = tt.rollout(pol, batch)
    peak = (loads / bound[None]).max(dim=0).values
    past = (strokes.max(dim=0).values > batch.stroke_limit).double()
    best = min(h["eval_score"] for h in history if "eval_score" in h)
    assert float((peak + past).mean() + peak.max()) == pytest.approx(best, rel=1e-12)
    with pytest.raises(ValueError, match="eval_edge"):
        tt.train(doc, iterations=1, batch_size=2, steps=10, eval_edge=4)
