"""The ride-and-crash task: crashseat_env/tasks/ride_task.py and crashseat_env/envs/ride_env.py.

Streaming W_k against scipy, the ride summary and reward against the offline metrics of crashseat_env/physics/ride.py,
seeding and auto-reset, the crash pulse in the floor history, the crash part against the crash task, bad input,
registration and the SB3 adapter."""
import math

import gymnasium as gym
import numpy as np
import pytest
from scipy import signal

import crashseat_env
from crashseat_env.physics import ride
from crashseat_env.tasks import ride_task, task
from crashseat_env.envs.env import CrashSeatVectorEnv
from crashseat_env.physics.pulses import G
from crashseat_env.envs.ride_env import CrashSeatRideEnv, CrashSeatRideVectorEnv
from crashseat_env.tasks.ride_task import RideConfig

DT = 1e-3
FS = 1.0 / DT
NO_VIBRATION = {"harmonic_g": (0.0,), "broadband_g_rms": 0.0}
A_9KN = float(task.force_to_action(9000.0))


def _episode(env, actions, max_steps=5000):
    """Step ``env`` (NEXT_STEP autoreset) with ``actions(k)`` (N,) until every system has finished its first
    episode.  Returns the per-step records (steps, N) up to the last system's end, each system's end step and
    the info of that step, and the first observation."""
    n = env.num_envs
    rec = {k: [] for k in ("t", "seat", "floor", "floor_vel", "stroke", "obs", "rew", "term", "trunc")}
    terms = {k: [] for k in env.REWARD_TERMS}
    end = np.full(n, -1)
    final = [None] * n
    for k in range(max_steps):
        obs, rew, term, trunc, info = env.step(np.asarray(actions(k), dtype=np.float64).reshape(n, 1))
        out = env._out
        for key, val in (("t", out.t_s), ("seat", out.seat_acc_mps2), ("floor", out.floor_acc_mps2),
                         ("floor_vel", out.floor_vel_mps), ("stroke", out.stroke_m), ("obs", obs), ("rew", rew),
                         ("term", term), ("trunc", trunc)):
            rec[key].append(np.array(val, copy=True))
        for key in terms:
            terms[key].append(info[key].copy())
        for i in np.nonzero((term | trunc) & (end < 0))[0]:
            end[i] = k
            final[i] = {key: v[i] for key, v in info.items() if not key.startswith("_") and info["_" + key][i]}
        if (end >= 0).all():
            break
    else:
        raise AssertionError("the episodes did not end")
    rec = {k: np.array(v) for k, v in rec.items()}
    rec.update({k: np.array(v) for k, v in terms.items()})
    return rec, end, final


def _flight_slice(onset_s, end_k, settle_s):
    """Rows (step indices) of the flight: record j is the output at t = (j + 1) dt; flight is
    settle_s <= t <= onset (or the episode's end)."""
    j0 = int(round(settle_s / DT)) - 1
    j1 = int(round(onset_s / DT)) - 1 if math.isfinite(onset_s) else end_k
    return slice(j0, min(j1, end_k) + 1)


# ------------------------------------------------------------------------------------- 1. streaming W_k
def test_wk_stream_equals_sosfilt_sample_by_sample():
    rs = np.random.default_rng(19)
    m, t = 5, 2500
    x = rs.normal(size=(m, t)) * np.array([0.1, 1.0, 10.0, 100.0, 3.0])[:, None]
    x[3] += 50.0                       # a DC offset (a 1 g bias) runs through the high pass too
    ref = signal.sosfilt(ride.wk_sos(FS), x, axis=-1)
    wk = ride_task.WkStream(m, FS)
    got = np.array([wk.step(x[:, k]) for k in range(t)]).T
    np.testing.assert_allclose(got, ref, rtol=1e-12, atol=1e-12 * np.max(np.abs(ref)))
    # reset(cols) restarts those columns from rest and leaves the others alone
    wk.reset([1, 3])
    cont = signal.sosfilt(ride.wk_sos(FS), np.concatenate([x, x[:, :200]], axis=1), axis=-1)[:, t:]
    fresh = signal.sosfilt(ride.wk_sos(FS), x[:, :200], axis=-1)
    got2 = np.array([wk.step(x[:, k]) for k in range(200)]).T
    scale = np.max(np.abs(ref))
    np.testing.assert_allclose(got2[[1, 3]], fresh[[1, 3]], rtol=1e-12, atol=1e-12 * scale)
    np.testing.assert_allclose(got2[[0, 2, 4]], cont[[0, 2, 4]], rtol=1e-12, atol=1e-12 * scale)


# ------------------------------------------------------------------------------ 2. ride summary = offline
ACTIONS_3 = np.array([-1.0, -0.6, A_9KN])       # MR at 0 N (seat free on its spring), 3 kN, 9 kN


@pytest.mark.parametrize("crash_probability", [0.0, 1.0])
def test_ride_summary_equals_offline_metrics(crash_probability):
    settle = 0.3
    env = CrashSeatRideVectorEnv(3, segment_s=1.2, crash_probability=crash_probability, ride_settle_s=settle)
    env.reset(seed=123)
    onset = env.crash_onset_s
    rec, end, final = _episode(env, lambda k: ACTIONS_3)
    for i in range(3):
        fl = _flight_slice(onset[i], end[i], settle)
        upto = slice(0, fl.stop)
        seat, floor = rec["seat"][upto, i], rec["floor"][upto, i]
        # the stream starts from rest at the first step's output: so does weight() of the record from step 1
        disc = settle - DT
        f = final[i]
        n_flight = fl.stop - fl.start
        assert f["flight_s"] == pytest.approx(n_flight * DT, rel=1e-12)
        assert np.all(rec["t"][fl, i] >= settle - 1e-12)
        if crash_probability:
            assert rec["t"][fl.stop - 1, i] == pytest.approx(onset[i], abs=1e-12)
        assert f["ride_aw_mps2"] == pytest.approx(float(ride.weighted_rms(seat, FS, discard_s=disc)), rel=1e-11)
        assert f["ride_vdv"] == pytest.approx(float(ride.vdv(seat, FS, discard_s=disc)), rel=1e-11)
        assert f["ride_floor_aw_mps2"] == pytest.approx(float(ride.weighted_rms(floor, FS, discard_s=disc)),
                                                        rel=1e-11)
        assert f["ride_seat_pct"] == pytest.approx(
            float(ride.seat_transmissibility(seat, floor, FS, discard_s=disc)), rel=1e-11)
        assert f["ride_travel_max_m"] == pytest.approx(np.max(np.abs(rec["stroke"][fl, i])), rel=1e-12, abs=0)
        assert f["ride_travel_exceeded"] == bool(np.any(rec["stroke"][fl, i] > ride_task.SUSPENSION_TRAVEL_M))
        assert f["crash"] == bool(crash_probability)
    # the three commands give three distinct, plausible rides: the free suspension isolates (SEAT % well under
    # 100), a 9 kN command locks the seat to the floor (SEAT % about 100 at the seat pan)
    pct = [final[i]["ride_seat_pct"] for i in range(3)]
    assert pct[0] < 60.0, pct
    assert 90.0 < pct[2] < 110.0, pct
    assert final[0]["ride_travel_max_m"] > 1e-4 and final[2]["ride_travel_max_m"] < 1e-6


def test_ride_summary_of_a_crash_before_the_settled_flight_is_nan():
    env = CrashSeatRideVectorEnv(1, segment_s=0.6, crash_probability=1.0, ride_settle_s=0.3,
                                 crash_time_range_s=(0.1, 0.1))
    env.reset(seed=1)
    assert env.crash_onset_s[0] == pytest.approx(0.1)
    _, _, final = _episode(env, lambda k: [A_9KN])
    f = final[0]
    assert f["crash"] and f["flight_s"] == 0.0
    for key in ("ride_aw_mps2", "ride_vdv", "ride_floor_aw_mps2", "ride_seat_pct"):
        assert math.isnan(f[key]), key


# ----------------------------------------------------------------------------------------------- 3. reward
def test_ride_reward_is_minus_weight_aw2_dt_over_the_flight_and_zero_after_the_crash():
    settle = 0.3
    kw = dict(segment_s=1.0, crash_probability=1.0, ride_settle_s=settle)
    env = CrashSeatRideVectorEnv(3, **kw)
    env.reset(seed=5)
    onset = env.crash_onset_s
    rec, end, final = _episode(env, lambda k: ACTIONS_3)
    env2 = CrashSeatRideVectorEnv(3, reward_weights={"ride": 2.0}, **kw)
    env2.reset(seed=5)
    rec2, end2, final2 = _episode(env2, lambda k: ACTIONS_3)
    assert np.array_equal(end, end2)
    for i in range(3):
        fl = _flight_slice(onset[i], end[i], settle)
        r = rec["reward_ride"][: end[i] + 1, i]
        aw = ride.weight(rec["seat"][: fl.stop, i], FS)[fl]
        assert np.sum(r) == pytest.approx(-np.sum(aw ** 2) * DT, rel=1e-11)
        f = final[i]
        assert np.sum(r) == pytest.approx(-f["flight_s"] * f["ride_aw_mps2"] ** 2, rel=1e-11)
        assert np.all(r[: fl.start] == 0.0) and np.all(r[fl.stop:] == 0.0)      # settle, and after the onset
        assert np.all(r[fl] <= 0.0) and np.any(r[fl] < 0.0)
        # double the weight, double the term (bitwise: x 2 is exact); the rest of the episode is the same
        assert np.array_equal(rec2["reward_ride"][: end[i] + 1, i], 2.0 * r)
        for key in task.REWARD_TERMS:
            assert np.array_equal(rec2[key][: end[i] + 1, i], rec[key][: end[i] + 1, i]), key
        assert final2[i]["peak_lumbar_N"] == final[i]["peak_lumbar_N"]
    # the step reward is the sum of the four terms
    total = sum(rec[k] for k in env.REWARD_TERMS)
    np.testing.assert_allclose(rec["rew"], total, rtol=0, atol=1e-15)


def test_crash_terms_are_the_crash_tasks():
    """Without a spring or vibration, a ride crash is the crash task's crash shifted to the onset: the peak,
    IARV and end-stop reward terms and the crash summary are the crash task's, and the ride term is 0 in the
    flight (the seat sticks on its absorber; its weighted acceleration is 0 to round-off)."""
    ride_env = CrashSeatRideVectorEnv(2, segment_s=0.8, crash_probability=1.0, ride_settle_s=0.2,
                                      vibration=NO_VIBRATION, suspension_stiffness_N_per_m=0.0)
    # the ride task's own peak weight (1; the crash task's default is 3)
    crash_env = CrashSeatVectorEnv(2, reward_weights={"peak": ride_task.RideRewardWeights().peak})
    actions = np.array([A_9KN, float(task.force_to_action(5000.0))])
    ride_env.reset(seed=2)
    crash_env.reset(seed=0)
    onset_k = np.round(ride_env.crash_onset_s / DT).astype(int)     # before an autoreset draws the next one
    r_rec, r_end, r_fin = _episode(ride_env, lambda k: actions)
    c_rec, c_end, c_fin = _episode(crash_env, lambda k: actions)
    for i in range(2):
        assert r_end[i] - onset_k[i] == c_end[i]
        for key in task.REWARD_TERMS:
            got = r_rec[key][onset_k[i]: r_end[i] + 1, i]
            # not bitwise: the ride system's clock is shifted by the onset (t = k dt rounds differently)
            np.testing.assert_allclose(got, c_rec[key][: c_end[i] + 1, i], rtol=1e-9, atol=1e-12, err_msg=key)
            assert np.all(np.abs(r_rec[key][: onset_k[i], i]) < 1e-12)     # round-off of the static load
        assert np.all(np.abs(r_rec["reward_ride"][:, i]) < 1e-20)      # measured 2e-32: round-off
        for key in task.SUMMARY_FIELDS:
            assert r_fin[i][key] == pytest.approx(c_fin[i][key], rel=1e-12, abs=1e-12), key


# ---------------------------------------------------------------------------------------------- 4. seeding
def _actions(k, n):
    return np.full(n, math.sin(k / 17.0) * 0.9)


def test_vector_system_i_is_the_single_env_with_seed_s_plus_i():
    kw = dict(segment_s=0.6, ride_settle_s=0.2, crash_probability=0.5)
    s, n, steps = 40, 4, 610
    vec = CrashSeatRideVectorEnv(n, **kw)
    v_obs, _ = vec.reset(seed=s)
    singles = [CrashSeatRideEnv(**kw) for _ in range(n)]
    s_obs = [e.reset(seed=s + i)[0] for i, e in enumerate(singles)]
    for i in range(n):
        assert np.array_equal(v_obs[i], s_obs[i])
    crashes = set()
    live = np.ones(n, bool)
    for k in range(steps):
        a = _actions(k, n)
        obs, rew, term, trunc, info = vec.step(a.reshape(n, 1))
        for i in np.nonzero(live)[0]:
            o, r, te, tr, inf = singles[i].step(np.array([a[i]]))
            assert np.array_equal(obs[i], o), (k, i)
            assert rew[i] == r and term[i] == te and trunc[i] == tr, (k, i)
            assert inf["reward_ride"] == info["reward_ride"][i]
            if te or tr:
                live[i] = False
                crashes.add(bool(inf["crash"]))
        if not live.any():
            break
    assert not live.any()
    assert crashes == {True, False}          # the seeds chosen give both kinds of segment


def test_trajectories_do_not_depend_on_the_batch_across_autoresets():
    """System i of N = 5 (seed s) equals system i - 3 of N = 2 (seed s + 3) bitwise over two episodes each
    (NEXT_STEP autoreset), and each second episode equals a fresh env resumed into it (restore_draw_state)."""
    kw = dict(segment_s=0.6, ride_settle_s=0.2, crash_probability=0.5)
    s, steps = 7, 800
    big, small = CrashSeatRideVectorEnv(5, **kw), CrashSeatRideVectorEnv(2, **kw)
    ob, _ = big.reset(seed=s)
    osm, _ = small.reset(seed=s + 3)
    assert np.array_equal(ob[3:], osm)
    obs_b, rew_b, done_b = [ob], [], []
    for k in range(steps):
        a = _actions(k, 5)
        o1, r1, t1, u1, i1 = big.step(a.reshape(5, 1))
        o2, r2, t2, u2, i2 = small.step(a[3:].reshape(2, 1))
        assert np.array_equal(o1[3:], o2), k
        assert np.array_equal(r1[3:], r2) and np.array_equal(t1[3:], t2) and np.array_equal(u1[3:], u2), k
        assert np.array_equal(i1["reward_ride"][3:], i2["reward_ride"]), k
        obs_b.append(o1)
        rew_b.append(r1)
        done_b.append(t1 | u1)
    obs_b, rew_b, done_b = np.array(obs_b), np.array(rew_b), np.array(done_b)
    assert np.all(big._episode >= 1)          # every system is in its second episode (or later)
    # a system's second episode, replayed by a fresh single-system env resumed into it
    for i in (0, 3):
        j = int(np.nonzero(done_b[:, i])[0][0])          # step call j ended episode 0; call j+1 autoresets
        fresh = CrashSeatRideVectorEnv(1, **kw)
        fresh.restore_draw_state({"seeds": [s + i], "episodes": [0]})
        o, _ = fresh.reset()
        assert np.array_equal(o[0], obs_b[j + 2, i])          # obs_b[m] is after call m - 1
        assert rew_b[j + 1, i] == 0.0
        for m in range(150):
            a = _actions(j + 2 + m, 1)
            o, r, _, _, _ = fresh.step(a.reshape(1, 1))
            assert np.array_equal(o[0], obs_b[j + 3 + m, i]), (i, m)
            assert r[0] == rew_b[j + 2 + m, i]


def test_crash_draws_are_counter_based():
    cfg = RideConfig(segment_s=2.0, ride_settle_s=0.4, crash_probability=0.5)
    seeds = np.arange(1000, 1300, dtype=np.uint64)
    eps = np.arange(300) % 4
    crash, onset = ride_task.crash_draws(seeds, eps, cfg)
    # one system at a time, and in another order, gives the same draws
    for i in (0, 17, 299):
        c1, k1 = ride_task.crash_draws(seeds[i:i + 1], eps[i:i + 1], cfg)
        assert c1[0] == crash[i] and k1[0] == onset[i]
    perm = np.random.default_rng(0).permutation(300)
    cp, kp = ride_task.crash_draws(seeds[perm], eps[perm], cfg)
    assert np.array_equal(cp, crash[perm]) and np.array_equal(kp, onset[perm])
    # another episode is another draw
    c2, k2 = ride_task.crash_draws(seeds, eps + 1, cfg)
    assert not np.array_equal(k2, onset)
    # the distribution: about half crash, onsets on the grid within the window, covering it
    assert 0.4 < crash.mean() < 0.6
    assert np.all(onset[~crash] == -1)
    k = onset[crash]
    lo, hi = cfg.crash_window()
    assert (lo, hi) == (0.4, 1.75)
    assert k.min() >= 400 and k.max() <= 1750
    assert k.min() < 450 and k.max() > 1700
    # the env's onsets are these draws
    env = CrashSeatRideVectorEnv(6, segment_s=2.0, ride_settle_s=0.4, crash_probability=0.5)
    env.reset(seed=1000)
    c, k = ride_task.crash_draws(np.arange(1000, 1006), np.zeros(6, int), cfg)
    assert np.array_equal(env.crash_onset_s, np.where(c, k * DT, np.inf))
    assert RideConfig(crash_probability=1.0).crash_probability == 1.0
    assert ride_task.crash_draws(seeds, eps, cfg.replace(crash_probability=1.0))[0].all()
    assert not ride_task.crash_draws(seeds, eps, cfg.replace(crash_probability=0.0))[0].any()


# ------------------------------------------------------------------------------------------------ 5. crash
def test_crash_pulse_starts_at_the_onset_on_the_control_grid():
    n, s = 3, 11
    env = CrashSeatRideVectorEnv(n, segment_s=1.0, crash_probability=1.0, ride_settle_s=0.3)
    obs0, info0 = env.reset(seed=s)
    onset = env.crash_onset_s
    onset_k = np.round(onset / DT).astype(int)
    assert np.allclose(onset_k * DT, onset, rtol=0, atol=1e-15)
    # the start: floor at minus the descent rate, the reset info's pulse_dv_mps
    dv = env.model.params.pulse_dv_mps
    assert np.array_equal(env._out.floor_vel_mps, -dv) and np.array_equal(info0["pulse_dv_mps"], dv)
    assert np.allclose(obs0[:, 8], -dv / 15.0, rtol=1e-6)
    rec, end, _ = _episode(env, lambda k: np.full(n, A_9KN))
    # the crash task's floor acceleration of this pulse, at t = j dt
    crash_env = CrashSeatVectorEnv(1)
    crash_env.reset(seed=0)
    crash_floor = [crash_env._out.floor_acc_mps2[0]]
    for _ in range(100):                      # the episode ends at step 115; the pulse at 54 ms
        crash_env.step(np.array([[A_9KN]]))
        crash_floor.append(crash_env._out.floor_acc_mps2[0])
    crash_floor = np.array(crash_floor)
    assert crash_floor[0] == 0.0 and crash_floor[1] > 0.0 and np.all(crash_floor[60:] == 0.0)
    for i in range(n):
        m = end[i] + 1
        vib = ride.rotor_vibration((m + 1) * DT, FS, seed=np.uint64(s + i), episode=0)[0, 1:m + 1]   # t = (j+1) dt
        crash_part = rec["floor"][:m, i] - vib
        k0 = onset_k[i]                        # record k0 - 1 is the output at the onset
        assert np.max(np.abs(crash_part[:k0])) < 1e-9            # vibration alone up to the onset, inclusive
        assert 0.05 * G < np.max(np.abs(rec["floor"][:k0, i])) < 0.3 * G       # and there is vibration
        expected = np.zeros(m)
        j = np.arange(m) + 1 - k0                                # steps since the onset
        inside = (j >= 0) & (j < crash_floor.size)
        expected[inside] = crash_floor[j[inside]]
        np.testing.assert_allclose(crash_part, expected, rtol=0, atol=1e-9)
        assert crash_part[k0] > 0.0                              # the first step after the onset feels it
        # the observation carries it (index 5 at 50 g, index 10 at 1 g; float32)
        np.testing.assert_allclose(rec["obs"][:m, i, 5] * 50.0 * G, rec["floor"][:m, i], rtol=1e-6, atol=1e-5)
        np.testing.assert_allclose(rec["obs"][:k0, i, 10] * G, rec["floor"][:k0, i], rtol=1e-6, atol=1e-6)
        # before the crash the floor descends at about the descent rate; after the pulse it is near rest
        assert np.all(np.abs(rec["floor_vel"][:k0, i] + dv[i]) < 0.1)
        assert abs(rec["floor_vel"][end[i], i]) < 0.1


def test_no_crash_means_a_truncated_flight():
    env = CrashSeatRideVectorEnv(2, segment_s=0.6, crash_probability=0.0, ride_settle_s=0.2)
    env.reset(seed=3)
    assert np.all(np.isinf(env.crash_onset_s))
    rec, end, final = _episode(env, lambda k: np.array([-1.0, A_9KN]))
    assert np.all(end == 599)
    assert not rec["term"].any() and rec["trunc"][599].all()
    dv = env.model.params.pulse_dv_mps
    for i in range(2):
        f = final[i]
        assert f["crash"] is False or f["crash"] == np.False_
        assert math.isnan(f["crash_time_s"])
        assert f["flight_s"] == pytest.approx(0.401)
        assert np.all(np.abs(rec["floor"][:, i]) < 0.3 * G)
        assert np.all(np.abs(rec["floor_vel"][:, i] + dv[i]) < 0.1)


# ------------------------------------------------------------------------------ 6. crash against crash task
@pytest.mark.parametrize("stiffness", [0.0, ride_task.SUGGESTED_SUSPENSION_STIFFNESS_N_PER_M])
def test_peak_lumbar_of_a_ride_crash_against_the_crash_task(stiffness):
    """A 9 kN command on the `paper` pulse, vibration off.  Without the spring (stiffness 0, which RideConfig
    accepts) the ride crash is the crash task's to the bit.  With the suggested 16 kN/m spring the spring's held
    force (static weight + 640 N, about 1.5 kN for 50M, docs/MODEL.md) acts on top of the 9 kN absorber: the
    peak is ~11.7 % above the crash task's, and equal (1e-9) to ride.suspension_sensitivity's, the crash model
    with the same spring started at impact."""
    env = CrashSeatRideVectorEnv(1, segment_s=1.0, crash_probability=1.0, ride_settle_s=0.3,
                                 vibration=NO_VIBRATION, suspension_stiffness_N_per_m=stiffness)
    env.reset(seed=0)
    _, _, rfin = _episode(env, lambda k: [A_9KN])
    crash_env = CrashSeatVectorEnv(1)
    crash_env.reset(seed=0)
    _, _, cfin = _episode(crash_env, lambda k: [A_9KN])
    got, ref = rfin[0]["peak_lumbar_N"], cfin[0]["peak_lumbar_N"]
    if stiffness == 0.0:
        # measured: equal to 1e-15 (the shifted clock rounds differently); not bitwise
        assert got == pytest.approx(ref, rel=1e-12)
        assert rfin[0]["stroke_max_m"] == pytest.approx(cfin[0]["stroke_max_m"], rel=1e-12)
    else:
        row = ride.suspension_sensitivity((stiffness,), absorber="mrea", force_N=9000.0)[0]
        assert got == pytest.approx(row["peak_lumbar_N"], rel=1e-9)
        assert 1.08 < got / ref < 1.15, got / ref


# --------------------------------------------------------------------------------------------- 7. bad input
@pytest.mark.parametrize("kw, name", [
    (dict(segment_s=0), "segment_s"), (dict(segment_s=-1), "segment_s"), (dict(segment_s=20), "segment_s"),
    (dict(segment_s=float("nan")), "segment_s"),
    (dict(crash_probability=-0.1), "crash_probability"), (dict(crash_probability=1.5), "crash_probability"),
    (dict(crash_probability=True), "crash_probability"), (dict(crash_probability="half"), "crash_probability"),
    (dict(crash_time_range_s=(2, 1)), "crash_time_range_s"), (dict(crash_time_range_s=(0, 99)), "crash_time_range_s"),
    (dict(crash_time_range_s="x"), "crash_time_range_s"), (dict(crash_time_range_s=(0.5, math.inf)), "crash_time_range_s"),
    (dict(ride_settle_s=6.0), "ride_settle_s"), (dict(segment_s=1.0, ride_settle_s=1.5), "ride_settle_s"),
    (dict(ride_settle_s=-0.1), "ride_settle_s"), (dict(ride_settle_s="settled"), "ride_settle_s"),
    (dict(ride_settle_s=None), "ride_settle_s"),
    (dict(segment_s=2.0), "ride_settle_s = 'auto' settles no system before 2.20 s"),   # no settled flight
    (dict(vibration={"bogus": 1}), "bogus"), (dict(vibration=[1]), "vibration"),
    (dict(vibration={"harmonic_g": (-1.0,)}), "harmonic_g"),
    (dict(suspension_stiffness_N_per_m=-5), "suspension_stiffness_N_per_m"),
    (dict(suspension_travel_m=0.5), "suspension_travel_m"),
    (dict(reward_weights={"peak_rel": 1.0}), "peak_rel"), (dict(reward_weights={"ride": -1.0}), "ride"),
    (dict(observe="basic"), "observe"),
])
def test_bad_arguments_are_value_errors_naming_the_parameter(kw, name):
    with pytest.raises(ValueError, match=name):
        RideConfig(**kw)
    with pytest.raises(ValueError, match=name):
        CrashSeatRideVectorEnv(1, **kw)


def test_accepted_edge_values():
    assert RideConfig(suspension_stiffness_N_per_m=0.0).suspension_stiffness_N_per_m == 0.0
    assert RideConfig(ride_settle_s=0.0).crash_window() == (0.0, 5.75)
    assert RideConfig().crash_window() == (ride_task.AUTO_CRASH_EARLIEST_S, 5.75)     # "auto": from 0.5 s
    assert RideConfig(crash_time_range_s=(1.0, 1.0)).crash_window() == (1.0, 1.0)
    with pytest.raises(ValueError, match="ride_settle_s"):       # a settle of 0.5 s >= segment 0.2 s
        RideConfig(segment_s=0.2, ride_settle_s=0.5)
    with pytest.raises(TypeError, match="bogus"):
        CrashSeatRideVectorEnv(1, bogus=1)


def test_crash_window_without_a_grid_point_is_refused():
    with pytest.raises(ValueError, match="crash_time_range_s .* holds no control step"):
        RideConfig(segment_s=1.0, ride_settle_s=0.3, crash_probability=1.0, crash_time_range_s=(0.5004, 0.5008))
    cfg = RideConfig(segment_s=1.0, ride_settle_s=0.3, crash_probability=1.0, crash_time_range_s=(0.5004, 0.5018))
    _, k = ride_task.crash_draws(np.arange(50, dtype=np.uint64), np.zeros(50, int), cfg)
    assert np.all(k == 501)                  # the one step in the window


def test_gym_make_and_check_env():
    from gymnasium.utils.env_checker import check_env

    env = gym.make("CrashSeatRide-v1")
    assert env.spec.max_episode_steps == crashseat_env.RIDE_MAX_EPISODE_STEPS == 6000
    assert env.unwrapped.config.episode_s == 6.0 and env.unwrapped.config.ride_settle_s == "auto"
    obs, info = env.reset(seed=0)
    assert obs.shape == (12,) and obs.dtype == np.float32 and env.observation_space.contains(obs)
    obs, r, te, tr, info = env.step(env.action_space.sample())
    assert "reward_ride" in info and env.observation_space.contains(obs)
    env.close()
    check_env(CrashSeatRideEnv(segment_s=0.6, ride_settle_s=0.2), skip_render_check=True)
    assert CrashSeatRideVectorEnv(1).observation_names == ride_task.RIDE_OBS_NAMES


def test_make_vec_honours_segment_s():
    envs = gym.make_vec("CrashSeatRide-v1", num_envs=2, segment_s=1.0, ride_settle_s=0.3)
    assert envs.config.episode_s == 1.0
    with pytest.warns(DeprecationWarning, match="upgrading to version `v1`"):   # Gymnasium says v1 exists
        old = gym.make_vec("CrashSeatRide-v0", num_envs=2)      # the previous version keeps its defaults
        assert gym.make("CrashSeatRide-v0").spec.max_episode_steps == 3000
    assert (old.config.episode_s, old.config.ride_settle_s) == (3.0, 0.5)
    # max_episode_steps only cuts a segment short; max_episode_s wins over both
    assert RideConfig(segment_s=2.0, ride_settle_s=0.3, max_episode_steps=500).episode_s == 0.5
    assert RideConfig(segment_s=2.0, ride_settle_s=0.3, max_episode_steps=500, max_episode_s=1.5).episode_s == 1.5


@pytest.mark.slow          # ~6 s, most of it importing stable_baselines3 (torch)
def test_sb3_ride_crash_reports_episode_and_ride_summary():
    vec = crashseat_env.make_sb3_vec_env(4, task="ride-crash", segment_s=0.6, ride_settle_s=0.2)
    assert vec.observation_space.shape == (12,)
    vec.seed(9)
    vec.reset()
    finished = []
    for _ in range(700):
        _, rew, done, infos = vec.step(np.zeros((4, 1), np.float32))
        finished += [infos[i] for i in np.nonzero(done)[0]]
        if len(finished) >= 4:
            break
    assert len(finished) >= 4
    for d in finished:
        assert {"r", "l", "t"} <= set(d["episode"])
        assert "reward_ride" in d["episode_reward_terms"]
        for key in CrashSeatRideVectorEnv.SUMMARY_FIELDS:
            assert key in d, key
        assert d["episode"]["l"] <= 600
        assert d["episode"]["r"] == pytest.approx(sum(d["episode_reward_terms"].values()), rel=1e-9, abs=1e-12)
    with pytest.raises(ValueError, match="task"):
        crashseat_env.make_sb3_vec_env(2, task="bogus")


# ------------------------------------------------------------------------------------- 8. summary keys
def test_summary_fields_appear_in_the_final_info():
    fields = CrashSeatRideVectorEnv.SUMMARY_FIELDS
    assert set(task.SUMMARY_FIELDS) <= set(fields) and set(ride_task.RIDE_SUMMARY_FIELDS) <= set(fields)
    env = CrashSeatRideVectorEnv(2, segment_s=0.6, ride_settle_s=0.2, crash_probability=0.5)
    env.reset(seed=40)
    _, _, final = _episode(env, lambda k: np.zeros(2))
    for f in final:
        assert set(fields) <= set(f), set(fields) - set(f)
    # the docstring's list of ride summary keys is RIDE_SUMMARY_FIELDS
    doc = CrashSeatRideVectorEnv.__doc__
    for key in ride_task.RIDE_SUMMARY_FIELDS:
        assert f"``{key}``" in doc, key
    assert "reward_ride" in CrashSeatRideVectorEnv.REWARD_TERMS


def test_auto_settle_starts_each_record_at_its_systems_settling_time():
    """``ride_settle_s="auto"`` (the v1 default): each system's records start at ride.settle_time_s of its own
    suspension, occupant and equipment (made here from make_params, apart from the env), and the summary's
    figures are the offline metrics of the record from there."""
    from crashseat_env.physics.params import make_params

    occupants, equipment = ["5F", "95M"], [0.0, 20.0]
    cfg = RideConfig(segment_s=4.0, crash_probability=0.0)
    assert cfg.ride_settle_s == "auto"
    env = CrashSeatRideVectorEnv(2, config=cfg, occupant=occupants, equipment_kg=equipment)
    env.reset(seed=7)
    rec, end, final = _episode(env, lambda k: np.full(2, -1.0))
    p = make_params(occupant=occupants, equipment_kg=equipment, pulse="paper", absorber="mrea",
                    seat_mass_kg=cfg.seat_mass_kg, leg=cfg.leg, **cfg.model_params())
    expected = ride.settle_time_s(p)
    assert expected[1] > expected[0] + 1.0          # the heavier system's mode is slower, lighter damped
    for i in range(2):
        f = final[i]
        assert f["ride_settle_s"] == pytest.approx(expected[i], rel=1e-9)
        fl = _flight_slice(math.inf, end[i], math.ceil(expected[i] / DT - 1e-9) * DT)
        assert f["flight_s"] == pytest.approx((fl.stop - fl.start) * DT, rel=1e-12)
        assert np.all(rec["t"][fl, i] >= expected[i] - 1e-12) and rec["t"][fl.start - 1, i] < expected[i]
        disc = rec["t"][fl.start - 1, i]
        seat = rec["seat"][:fl.stop, i]
        assert f["ride_aw_mps2"] == pytest.approx(float(ride.weighted_rms(seat, FS, discard_s=disc)), rel=1e-11)
    # a fixed number keeps its meaning, and a system without a spring settles by the W_k filter alone
    fixed = CrashSeatRideVectorEnv(1, segment_s=1.0, ride_settle_s=0.3, crash_probability=0.0)
    fixed.reset(seed=1)
    assert fixed.task_state.settle_s[0] == 0.3
    free = CrashSeatRideVectorEnv(1, segment_s=3.0, suspension_stiffness_N_per_m=0.0, crash_probability=0.0)
    free.reset(seed=1)
    assert free.task_state.settle_s[0] == pytest.approx(math.log(50.0) / ride.wk_decay_rate(), rel=1e-12)
