"""The native vector env against Gymnasium's SyncVectorEnv in every autoreset mode, with and without noise and delay:
the same step data and infos; masked resets."""
from __future__ import annotations

import numpy as np
import pytest
from gymnasium.vector import AutoresetMode, SyncVectorEnv

import crashseat_env  # noqa: F401  (registers CrashSeat-v1)
from crashseat_env.envs.env import CrashSeatEnv, CrashSeatVectorEnv

from envtools import SUMMARY_KEYS, _stack, assert_infos_match


# ------------------------------------------------ native vs SyncVectorEnv --
N_EQ = 4
EQ_CONFIGS = {
    # every system truncates at the same step, several episodes in 100 steps
    "sync_ends": (dict(randomize=True, max_episode_s=0.03), (-1.0, 1.0), 100),
    # systems end at different steps (end-stop termination and truncation), so resets are staggered
    "staggered_ends": (dict(randomize=True, max_episode_s=0.1, terminate_on_end_stop_mps=0.5), (-1.0, 0.0), 160),
}
NOISE = {"clean": {}, "noise_delay": dict(sensor_noise_std=0.05, sensor_delay_steps=2)}


def _lockstep(mode, config, noise):
    """Run the native env and a SyncVectorEnv of single envs side by side; yield per-step results of both."""
    base, (lo, hi), n_steps = EQ_CONFIGS[config]
    kw = {**base, **NOISE[noise]}
    native = CrashSeatVectorEnv(N_EQ, autoreset_mode=mode, **kw)
    sync = SyncVectorEnv([lambda: CrashSeatEnv(**kw)] * N_EQ, autoreset_mode=mode)
    gen = np.random.default_rng(2024)
    yield "reset", native.reset(seed=123), sync.reset(seed=123)
    for t in range(n_steps):
        a = gen.uniform(lo, hi, (N_EQ, 1)).astype(np.float32)
        r1, r2 = native.step(a), sync.step(a)
        yield f"step {t}", r1, r2
        done = r1[2] | r1[3]
        if mode == AutoresetMode.DISABLED and done.any():
            # DISABLED: the caller resets the finished systems itself
            yield (f"step {t} masked reset", native.reset(options={"reset_mask": done.copy()}),
                   sync.reset(options={"reset_mask": done.copy()}))


MODES = [AutoresetMode.NEXT_STEP, AutoresetMode.SAME_STEP, AutoresetMode.DISABLED]


@pytest.mark.parametrize("noise", list(NOISE))
@pytest.mark.parametrize("config", list(EQ_CONFIGS))
@pytest.mark.parametrize("mode", MODES)
def test_native_vector_env_step_data_equals_sync_vector_env(mode, config, noise):
    """Observations (incl. SAME_STEP final_obs), rewards, terminations and truncations agree exactly."""
    ended = 0
    for where, nat, syn in _lockstep(mode, config, noise):
        np.testing.assert_array_equal(nat[0], syn[0], err_msg=f"{where}: observations")
        if len(nat) == 2:  # a reset
            continue
        _, r1, te1, tr1, i1 = nat
        _, r2, te2, tr2, i2 = syn
        np.testing.assert_array_equal(r1, r2, err_msg=f"{where}: rewards")
        np.testing.assert_array_equal(te1, te2, err_msg=f"{where}: terminations")
        np.testing.assert_array_equal(tr1, tr2, err_msg=f"{where}: truncations")
        done = te1 | tr1
        ended += int(done.sum())
        if mode == AutoresetMode.SAME_STEP and done.any():
            np.testing.assert_array_equal(i1["_final_obs"], done, err_msg=where)
            np.testing.assert_array_equal(i2["_final_obs"], done, err_msg=where)
            np.testing.assert_array_equal(_stack(i1["final_obs"], done), _stack(i2["final_obs"], done),
                                          err_msg=f"{where}: final_obs")
        else:
            assert "final_obs" not in i1, where
    assert ended >= N_EQ + 2  # several episodes ended within the run


@pytest.mark.parametrize("noise", list(NOISE))
@pytest.mark.parametrize("config", list(EQ_CONFIGS))
@pytest.mark.parametrize("mode", MODES)
def test_native_vector_env_infos_equal_sync_vector_env(mode, config, noise):
    """Infos (reset, step, SAME_STEP final_info): for keys present in both, masks and masked values agree."""
    for where, nat, syn in _lockstep(mode, config, noise):
        if len(nat) == 5 and mode == AutoresetMode.SAME_STEP:
            done = nat[2] | nat[3]
            if done.any():
                assert "final_info" in nat[-1] and "final_info" in syn[-1], where
                np.testing.assert_array_equal(nat[-1]["_final_info"], done, err_msg=where)
                for k in SUMMARY_KEYS:
                    np.testing.assert_array_equal(nat[-1]["final_info"]["_" + k], done, err_msg=f"{where}: {k}")
                # final_info first, so that a top-level difference below is known to be the only one
                assert_infos_match(nat[-1]["final_info"], syn[-1]["final_info"], f"{where} final_info")
        assert_infos_match(nat[-1], syn[-1], where)


@pytest.mark.parametrize("delay,noise", [(0, 0.0), (0, 0.05), (1, 0.0), (2, 0.05)])
def test_masked_reset_leaves_other_systems_observations_untouched(delay, noise):
    """Resetting system 0 alone must not change what system 1 observes (sensor delay buffer included)."""
    kw = dict(sensor_delay_steps=delay, sensor_noise_std=noise, max_episode_s=0.1)
    venv = CrashSeatVectorEnv(2, autoreset_mode=AutoresetMode.DISABLED, **kw)
    venv.reset(seed=10)
    single = CrashSeatEnv(**kw)
    single.reset(seed=11)  # = system 1 of the vector env
    a = np.array([[0.2], [0.2]], dtype=np.float32)
    for t in range(30):
        if t == 20:
            obs, _ = venv.reset(options={"reset_mask": np.array([True, False])})
        o, r, te, tr, _ = venv.step(a)
        o_s, r_s, te_s, tr_s, _ = single.step(a[1])
        np.testing.assert_array_equal(o[1], o_s, err_msg=f"step {t}: system 1 observation")
        assert r[1] == r_s and te[1] == te_s and tr[1] == tr_s
